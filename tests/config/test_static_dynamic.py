"""Static vs dynamic, checked key by key against the trees the simulator takes.

A sweep groups its grid points by their static keys and builds one group's Scenario, SimConfig and
host inputs from the group's first point, stacking only the SimParams of every point (and each
run's seed and start-jitter std: lpjax.sweep.executor). So a key the schema declares ``dynamic``
must leave SimConfig and the Scenario exactly as they are and change a traced leaf (SimParams, or
the runs' initial conditions for mc.*); a static key that feeds the simulator must change SimConfig
or the Scenario (its shapes, dtypes or static data) and no SimParams leaf except the derived ones
named below. Keys that feed neither tree are classified here, each with its reason; every key of
the schema is in exactly one class (a new key fails until it is classified)."""

import dataclasses
import math

import jax
import numpy as np
import pytest
from omegaconf import OmegaConf

from helpers import compose_config
from lpjax.config import schema
from lpjax.sim.from_config import scenario_from_config, sim_config_from_config, sim_params_from_config
from lpjax.sim.types import CONFIG_SECTIONS, PARAMS_SECTIONS
from lpjax.sweep.executor import GridPoint, plan_groups

#: key -> (the overrides it needs to be valid or to matter, the other value, as on the command line).
#: Keys absent here take the default context (their method's for orca.*, mpc.*, mpnet.*: METHOD_CONTEXT) and
#: a value derived from their declaration (:func:`other_value`).
CASES = {
    "controller.method": (["controller.liveness=false"], "lol"),
    "controller.replayed_robot": (["controller=single"], "1"),
    "orca.polygon_sides": (["controller=orca"], "8"),  # the scenario's polygons exist under ORCA only
    "cbf.multi_order": (["cbf.barrier=multi"], "urgency"),
    "cbf.sampling_margin": (["cbf.barrier=multi"], "cover"),
    "cbf.robot_rows": (["cbf.barrier=body"], "2"),
    "cbf.infeasible": (["cbf.neighbor_motion=reciprocal"], "braking_split"),
    "liveness.thresh": ([], "0.3"),
    "sim.steps": ([], "7"),  # (its default follows the scenario: the schema alone cannot resolve it)
    "liveness.release_thresh": ([], "1.0"),
    "sensor.model": ([], "lidar"),
    "sensor.noise": (["sensor=lidar"], "0.01"),
    "sensor.dropout": (["sensor=lidar"], "0.1"),
    "sensor.range": (["sensor=lidar"], "3.0"),
    "sim.dtype": ([], "float64"),
    "plant.inertia": ([], "0.003"),
    "scenario.starts": ([], "[[0.3,0.0],[0.75,0.0]]"),
    "scenario.goals": ([], "[[0.4,3.0],[0.5,3.0]]"),
    "scenario.obstacles.centers": ([], "[[-0.9,2.0],[-0.4,2.0],[0.1,2.0],[0.9,2.0],[1.4,2.0],[2.0,2.0]]"),
    "scenario.obstacles.radii": ([], "0.3"),
    "scenario.region.lower": ([], "[-inf,1.5,-inf]"),
    "scenario.region.upper": ([], "[inf,2.5,inf]"),
    "sensor.point_budget": ([], "5000"),  # (10001 samples the doorway's spheres as 10000 does)
    "scenario.family": (["scenario=circle_swap", "scenario.count=2", "scenario.obstacle_count=null"], "hallway_swap"),
    "scenario.count": (["scenario=circle_swap"], "6"),
    "scenario.extent": (["scenario=circle_swap"], "2.5"),
    "scenario.gap": (["scenario=doorway_k"], "0.4"),
    "scenario.obstacle_count": (["scenario=circle_swap"], "2"),
    "scenario.layout_seed": (["scenario=random_field"], "1"),
}

#: Static keys that also enter a traced leaf, derived with a dynamic value: key -> the SimParams leaves
#: (paths) that move with it. The group still compiles per value of the key (it is static).
DERIVED_LEAVES = {
    "sim.substeps": {"plant.substep_dt"},  # substep_dt = sim.control_dt / sim.substeps
}

#: Dynamic keys that also move a static value, a derived default's input: key -> the SimConfig fields
#: (paths) that move with it while that default is left unset (sim.steps: ceil(sim.horizon_multiple T_line /
#: sim.control_dt), T_line = the farthest |goal - start| / nominal.preferred_speed). Set, nothing static
#: moves; the sweep's static groups split by the resolved value (lpjax.sweep.keys.group_signature).
MOVES_DERIVED_STATIC = {
    "nominal.preferred_speed": {"sim.steps"},
    "sim.control_dt": {"sim.steps"},
}

#: A method's own keys reach the trees only under that method (its controller's hooks build them):
#: their context, unless CASES gives one.
METHOD_CONTEXT = {"orca": ["controller=orca"], "mpc": ["controller=mpc_cbf"], "mpnet": ["controller=mpnet"]}

#: Keys that feed neither tree, each with where it is read instead.
SWEEP_SIDE = {  # the run plan, outputs and process set-up (lpjax.sweep, lpjax.engine.runtime)
    "mc.runs": "runs per grid point (the plan's run indices)",
    "mc.chunk": "runs per compiled batch (shapes of the batch, not of a run; one compile per value)",
    "mc.shard": "which runs this process computes",
    "mc.devices": "devices a chunk is split over",
    "mc.compile_cache": "JAX's persistent compile cache directory",
    "record": "which runs are re-run with trajectories kept (SimConfig.record of the recording program)",
    "plots": "figures written after the sweep",
}
LABELS = {  # names shown in tables and figures
    "scenario.name": "the scenario's name", "scenario.paper_labels": "the robots' names in the paper",
    "controller.name": "the preset's name", "fidelity.name": "the preset's name", "sensor.name": "the preset's name",
}
HOST_SIDE = {  # static: read on the host once per static group by controller=mpnet's host_inputs (checked under it)
    "mpnet.weights": "the planner's weights", "mpnet.growth_steps": "states per growth",
    "mpnet.replan_rounds": "replanning rounds", "mpnet.margin": "the planner's clearance",
    "mpnet.max_states": "the planned paths' padded length",
}
STUDY_SIDE = {  # dynamic: the gradient mode's outcomes (lpjax.studies.sensitivity), not the rollout
    "sensitivity.distance_temperature": "the distance outcomes' soft minimum over time",
    "sensitivity.region_temperature": "the region weight's smooth edge",
}
#: Dynamic keys whose traced value is each run's initial condition (the plan's seeds and jitter std).
INITIAL_CONDITIONS = ("mc.seed", "mc.init_noise")

NEITHER = {**SWEEP_SIDE, **LABELS, **HOST_SIDE, **STUDY_SIDE}


def other_value(key: str) -> str:
    """Another allowed value of ``key``, as command-line text, from its declaration and default."""
    spec = schema.KEYS[key]
    default = OmegaConf.select(OmegaConf.structured(schema.ConfigSchema), key)
    m = spec.meta
    if spec.kind == "bool":
        return "false" if default else "true"
    if spec.kind == "str":
        return next(c for c in m["choices"] if c != default) if m.get("choices") else "another_name"
    if spec.kind == "int":
        value = default + 1
        return str(value if m.get("le") is None or value <= m["le"] else default - 1)
    if spec.kind == "float":
        value = 5.0 if math.isinf(default) else (default * 1.5 if default else 0.5)
        high = m.get("le") if m.get("le") is not None else m.get("lt")
        return repr(value if high is None or value < high else (default + (m.get("ge") or m.get("gt") or 0)) / 2)
    raise AssertionError(f"{key}: no value derived for a {spec.kind} key; give one in CASES")


def leaves(tree) -> dict:
    """Path -> leaf (numpy) of a pytree: ``orca.radius``, ``plant.substep_dt``, ..."""
    flat, _ = jax.tree_util.tree_flatten_with_path(tree)
    return {".".join(str(getattr(k, "name", getattr(k, "idx", k))) for k in path): np.asarray(leaf)
            for path, leaf in flat}


def differing(a: dict, b: dict) -> set:
    """The paths whose leaves differ in shape, dtype or value (NaN equal to NaN)."""
    return {path for path in a.keys() | b.keys()
            if path not in a or path not in b or a[path].shape != b[path].shape or a[path].dtype != b[path].dtype
            or not np.array_equal(a[path], b[path], equal_nan=a[path].dtype.kind == "f")}


def trees(overrides: list[str]):
    cfg = compose_config(*overrides)
    plan = plan_groups([GridPoint(list(overrides), {})], [(cfg, None)])[0]
    return (sim_config_from_config(cfg), leaves(scenario_from_config(cfg)), leaves(sim_params_from_config(cfg)),
            (plan.seed, plan.noise))


_BASES: dict = {}


def base_trees(context: tuple):
    if context not in _BASES:
        _BASES[context] = trees(list(context))
    return _BASES[context]


def changed(key: str):
    """(what changed, the overrides): SimConfig changed, Scenario paths, SimParams paths, initial conditions."""
    context, value = CASES.get(key, (METHOD_CONTEXT.get(key.split(".")[0], []), None))
    value = other_value(key) if value is None else value
    config0, scenario0, params0, initial0 = base_trees(tuple(context))
    overrides = [*context, f"{key}={value}"]
    config1, scenario1, params1, initial1 = trees(overrides)
    assert (config0 == config1) == (hash(config0) == hash(config1)), overrides
    initial = not (np.array_equal(initial0[0], initial1[0]) and np.array_equal(initial0[1], initial1[1]))
    return config0 != config1, differing(scenario0, scenario1), differing(params0, params1), initial, overrides


def test_every_key_is_classified_once():
    dynamic, static = schema.DYNAMIC_KEYS, set(schema.KEYS) - schema.DYNAMIC_KEYS
    assert set(NEITHER) <= set(schema.KEYS) and set(CASES) <= set(schema.KEYS) and set(DERIVED_LEAVES) <= static
    assert set(STUDY_SIDE) | set(INITIAL_CONDITIONS) <= dynamic
    assert not (set(SWEEP_SIDE) | set(LABELS) | set(HOST_SIDE)) & dynamic  # a dynamic one must reach a traced leaf
    classes = [set(SWEEP_SIDE), set(LABELS), set(HOST_SIDE), set(STUDY_SIDE)]
    assert sum(len(c) for c in classes) == len(NEITHER)


DYNAMIC = sorted(schema.DYNAMIC_KEYS - set(STUDY_SIDE))
STATIC = sorted(set(schema.KEYS) - schema.DYNAMIC_KEYS - set(NEITHER))


def config_differences(key: str) -> set:
    """The SimConfig section fields (``sim.steps``, ...) that differ between the base and ``key``'s other value."""
    context, value = CASES.get(key, (METHOD_CONTEXT.get(key.split(".")[0], []), None))
    value = other_value(key) if value is None else value
    config0, config1 = base_trees(tuple(context))[0], trees([*context, f"{key}={value}"])[0]
    return {f"{section}.{f.name}" for section in CONFIG_SECTIONS for f in dataclasses.fields(getattr(config0, section))
            if getattr(getattr(config0, section), f.name) != getattr(getattr(config1, section), f.name)}


@pytest.mark.parametrize("key", DYNAMIC)
def test_a_dynamic_key_moves_only_traced_leaves(key):
    if key in MOVES_DERIVED_STATIC:  # with the derived default left unset: exactly those static fields move
        assert config_differences(key) == MOVES_DERIVED_STATIC[key], key
        CASES.setdefault(key, (["sim.steps=400"], None))  # set: nothing static moves
    config_changed, scenario_paths, param_paths, initial, overrides = changed(key)
    assert not config_changed, f"{' '.join(overrides)}: SimConfig changed (a dynamic key must not)"
    assert not scenario_paths, f"{' '.join(overrides)}: the Scenario changed at {sorted(scenario_paths)}"
    if key in INITIAL_CONDITIONS:
        assert initial and not param_paths, f"{' '.join(overrides)}: initial conditions {initial}, {param_paths}"
    else:
        assert param_paths, f"{' '.join(overrides)}: no SimParams leaf changed"
        assert not initial, overrides
    section, _, name = key.partition(".")
    if name in getattr(PARAMS_SECTIONS.get(section), "_fields", ()):  # a leaf of the key's own name: it moves
        assert key in param_paths, f"{' '.join(overrides)}: its own leaf params.{key} did not move ({param_paths})"


@pytest.mark.parametrize("key", STATIC)
def test_a_static_key_moves_the_static_trees(key):
    config_changed, scenario_paths, param_paths, initial, overrides = changed(key)
    assert config_changed or scenario_paths, f"{' '.join(overrides)}: neither SimConfig nor the Scenario changed"
    assert not initial, overrides
    if key == "sim.dtype":  # every array's dtype, values as they were
        _, _, params0, _ = base_trees(())
        _, _, params1, _ = trees(overrides)
        assert all(params1[p].dtype == np.float64 for p in param_paths) and param_paths
        return
    assert param_paths == DERIVED_LEAVES.get(key, set()), \
        f"{' '.join(overrides)}: SimParams leaves {sorted(param_paths)} moved with a static key"


@pytest.mark.parametrize("key", sorted(NEITHER))
def test_keys_of_neither_tree_leave_both(key):
    """Hydra-side, label, host-side and study keys: SimConfig, the Scenario and SimParams as they were."""
    if key in ("mc.compile_cache", "mc.shard", "mpnet.weights", "record", "scenario.paper_labels"):
        value = {"mc.compile_cache": "null", "mc.shard": "0/2", "mpnet.weights": "other.npz", "record": "[0]",
                 "scenario.paper_labels": "[a,b]"}[key]
        CASES.setdefault(key, (METHOD_CONTEXT.get(key.split(".")[0], []), value))
    config_changed, scenario_paths, param_paths, _, overrides = changed(key)
    assert not (config_changed or scenario_paths or param_paths), \
        f"{' '.join(overrides)}: {config_changed}, {sorted(scenario_paths)}, {sorted(param_paths)}"


def test_the_checks_can_fail():
    """A static key seen through the dynamic test, and a dynamic one through the static test, fail."""
    config_changed, _, _, _, _ = changed("sim.steps")
    assert config_changed
    _, _, param_paths, _, _ = changed("cbf.delta")
    assert param_paths == {"cbf.delta"}
