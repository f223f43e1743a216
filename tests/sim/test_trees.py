"""The simulator's section trees are the schema's sections: each field of ``SimParams.<section>`` is a
dynamic key ``<section>.<field>`` and each field of ``SimConfig.<section>`` a static one, in the
schema's order, and every key that reaches the simulator is one of them or is named below with the
tree it reaches instead. So a key added to the schema without its tree field (or a field without
its key) fails here."""

import dataclasses

import numpy as np

from helpers import compose_config
from lpjax.config import schema
from lpjax.sim.from_config import sim_config_from_config, sim_params_from_config
from lpjax.sim.types import CONFIG_SECTIONS, PARAMS_SECTIONS, SimConfig, SimParams, replaced

#: Dynamic keys that reach the simulator through a tree derived from several keys (or not at all),
#: not as a leaf of their own name: section (all its keys) or key -> where they go.
DYNAMIC_ELSEWHERE = {
    "plant": "SimParams.plant (make_plant_params)",
    "fidelity.divide_by_mass": "SimParams.plant",
    "tracking": "SimParams.tracking_gains",
    "nominal.state_weight": "SimParams.nominal_gains (the LQR gains)",
    "nominal.input_weight": "SimParams.nominal_gains (the LQR gains)",
    "orca": "SimParams.method_params (the controller's dynamic_params)",
    "mpc": "SimParams.method_params",
    "mpnet": "SimParams.method_params",
    "mc": "each run's initial conditions (the plan's seeds and jitter)",
    "sensitivity.distance_temperature": "the gradient mode's outcomes (lpjax.studies.sensitivity)",
    "sensitivity.region_temperature": "the gradient mode's outcomes",
}

#: Static keys that are not a field of a SimConfig section: key or section -> where they go.
STATIC_ELSEWHERE = {
    "scenario": "the Scenario (and SimConfig.num_robots from scenario.starts)",
    "sensor.point_budget": "the Scenario's cloud",
    "controller.method": "SimConfig.method (picks the controller)",
    "controller.replayed_robot": "SimConfig.replayed_robot (a scripted robot of the rollout)",
    "sensitivity.relax": "SimConfig.relax (the gradient mode's switch)",
    "sim.dtype": "every array's dtype",
    "sim.horizon_multiple": "SimConfig.sim.steps (the default it sets, ceil(multiple T_line / control_dt))",
    "orca": "SimConfig.method_config (the controller's static_config) or the Scenario",
    "mpc": "SimConfig.method_config",
    "mpnet": "the controller's host inputs",
    "mc": "the sweep's plan and process",
    "record": "the sweep's recording program (SimConfig.record)",
    "plots": "figures after the sweep",
    "controller.name": "a label", "fidelity.name": "a label", "sensor.name": "a label",
}


def elsewhere(key: str, table: dict) -> bool:
    return key in table or key.split(".")[0] in table


def schema_keys(section: str, dynamic: bool) -> tuple:
    """The keys ``<section>.<name>`` (names only) of ``section``, dynamic or static, in the schema's order."""
    return tuple(k.split(".", 1)[1] for k, spec in schema.KEYS.items()
                 if k.split(".")[0] == section and k.count(".") == 1 and bool(spec.meta.get("dynamic")) == dynamic)


def test_each_params_section_is_its_dynamic_keys():
    for section, cls in PARAMS_SECTIONS.items():
        assert section in SimParams._fields, section
        keys = tuple(k for k in schema_keys(section, True) if not elsewhere(f"{section}.{k}", DYNAMIC_ELSEWHERE))
        assert cls._fields == keys, f"SimParams.{section} ({cls.__name__}): {cls._fields} != the schema's {keys}"


def test_each_config_section_is_its_static_keys():
    config_fields = {f.name for f in dataclasses.fields(SimConfig)}
    for section, cls in CONFIG_SECTIONS.items():
        assert section in config_fields, section
        fields = tuple(f.name for f in dataclasses.fields(cls))
        keys = tuple(k for k in schema_keys(section, False) if not elsewhere(f"{section}.{k}", STATIC_ELSEWHERE))
        assert fields == keys, f"SimConfig.{section} ({cls.__name__}): {fields} != the schema's {keys}"


def test_every_key_has_its_tree_or_its_reason():
    """Every dynamic key is a SimParams section's leaf or in DYNAMIC_ELSEWHERE, every static key a
    SimConfig section's field or in STATIC_ELSEWHERE, never both; and every reason names a real key or
    section (a stale entry fails too)."""
    for key, spec in schema.KEYS.items():
        section, _, name = key.partition(".")
        dynamic = bool(spec.meta.get("dynamic"))
        sections, table = (PARAMS_SECTIONS, DYNAMIC_ELSEWHERE) if dynamic else (CONFIG_SECTIONS, STATIC_ELSEWHERE)
        in_tree = section in sections and name in _names(sections[section])
        assert in_tree != elsewhere(key, table), f"{key} ({'dynamic' if dynamic else 'static'}): in its tree " \
                                                 f"{in_tree}, named elsewhere {elsewhere(key, table)}"
    for entry in (*DYNAMIC_ELSEWHERE, *STATIC_ELSEWHERE):
        assert entry in schema.KEYS or entry in schema.NODES, entry


def _names(cls) -> tuple:
    return cls._fields if hasattr(cls, "_fields") else tuple(f.name for f in dataclasses.fields(cls))


def test_the_trees_hold_the_configured_values():
    """Built from a composed config, each section leaf is its key's value (not a neighbour's)."""
    overrides = {"cbf.delta": 0.123, "cbf.alpha1": 3.5, "liveness.thresh": 0.31, "liveness.release_thresh": 0.9,
                 "nominal.taper_distance": 0.7, "metrics.contact_tolerance": 0.01, "sensor.robot_radius": 0.11,
                 "sim.control_dt": 0.025, "sensitivity.fade_time": 0.2}
    cfg = compose_config(*(f"{k}={v}" for k, v in overrides.items()), "sim.steps=7", "cbf.barrier=multi",
                         "fidelity.planar_clamp=false", "liveness.hold=angle")
    params, config = sim_params_from_config(cfg), sim_config_from_config(cfg)
    for key, value in overrides.items():
        section, name = key.split(".")
        assert np.isclose(float(getattr(getattr(params, section), name)), value), key
    assert (config.sim.steps, config.cbf.barrier, config.fidelity.planar_clamp, config.liveness.hold) == \
        (7, "multi", False, "angle")
    hash(config)


def test_replaced_reaches_a_key_by_its_path_and_checks_it():
    cfg = compose_config()
    config, params = sim_config_from_config(cfg), sim_params_from_config(cfg)
    changed = replaced(config, {"cbf.barrier": "softmin", "sim.steps": 9, "record": True})
    assert (changed.cbf.barrier, changed.sim.steps, changed.record, changed.cbf.multi_count) == ("softmin", 9, True, 2)
    assert replaced(params, {"liveness.zeta": 3.0}).liveness.zeta == 3.0
    for bad in ({"cbf.barrier": "nearst"}, {"cbf.multi_count": 9}, {"fidelity.planar_clamp": "yes"}):
        try:
            replaced(config, bad)
        except ValueError as error:
            assert next(iter(bad)) in str(error)
        else:
            raise AssertionError(f"{bad}: accepted")
