"""From a composed Hydra config to the simulator's pytrees: static vs dynamic, and validation.

The keys, their types and ranges are :mod:`lpjax.config.schema`'s. The method's own subtrees (its
static config, dynamic parameters, scenario data and host-side inputs) come from its controller's
hooks (:class:`lpjax.controllers.base.Controller`): nothing here names a method.
``DYNAMIC_KEYS`` are the dotted keys that only change traced arrays (initial conditions or
:class:`~lpjax.sim.types.SimParams`): grid points that differ only in them share one compiled
program. Every other key is static: each distinct combination is its own group, compiled once.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np
from omegaconf import DictConfig, OmegaConf

from lpjax.config import choices, schema
from lpjax.dynamics.nominal import NominalGains, lqr_gains
from lpjax.dynamics.plant import make_plant_params
from lpjax import controllers
from lpjax.scenarios.scene import Scenario, make_scenario, obstacle_spheres
from lpjax.sensing.sensors import SensorConfig
from lpjax.config.schema import DYNAMIC_KEYS, ConfigError  # noqa: F401 (re-exported)
from lpjax.dynamics.tracking import make_tracking_gains
from lpjax.sim.types import CONFIG_SECTIONS, PARAMS_SECTIONS, SimConfig, SimParams

#: ``sim.dtype`` (its choices: :data:`lpjax.config.choices.DTYPES`) -> the JAX float type.
DTYPES = {name: getattr(jnp, name) for name in choices.DTYPES}


def dtype_of(cfg: DictConfig):
    name = cfg.sim.dtype
    if name not in DTYPES:
        raise ConfigError(f"sim.dtype={name!r}: must be one of [{', '.join(DTYPES)}]")
    return DTYPES[name]


def validate(cfg: DictConfig) -> None:
    """Check a composed config against :mod:`lpjax.config.schema`; raises :class:`ConfigError`."""
    schema.validate(cfg)


def _obstacle_lists(cfg: DictConfig) -> tuple[list, object]:
    """The configured obstacle centres (a list) and radii (a number or a list), as plain Python."""
    o = cfg.scenario.obstacles
    return OmegaConf.to_container(o.centers), OmegaConf.to_container(o.radii) if OmegaConf.is_list(o.radii) else o.radii


def scenario_spheres(cfg: DictConfig) -> tuple[np.ndarray, np.ndarray]:
    """The static spheres of a composed config: centres (M, 3) [m] and radii (M,) [m]."""
    return obstacle_spheres(*_obstacle_lists(cfg))


def scenario_from_config(cfg: DictConfig) -> Scenario:
    s = cfg.scenario
    region = s.get("region", {}) or {}
    centers, radii = _obstacle_lists(cfg)
    try:
        scenario = make_scenario(
            starts=OmegaConf.to_container(s.starts),
            goals=OmegaConf.to_container(s.goals),
            obstacle_centers=centers,
            obstacle_radii=radii,
            region_lower=region.get("lower", [-np.inf] * 3),
            region_upper=region.get("upper", [np.inf] * 3),
            point_budget=cfg.sensor.point_budget,
            dtype=dtype_of(cfg),
        )
    except ValueError as error:
        raise ConfigError(str(error)) from None
    sphere_centers, sphere_radii = obstacle_spheres(centers, radii)
    if sensor_config(cfg).casts_rays:  # a ray sensor casts against the spheres themselves
        scenario = scenario._replace(sensor_spheres=(jnp.asarray(sphere_centers, dtype_of(cfg)),
                                                     jnp.asarray(sphere_radii, dtype_of(cfg))))
    # the method's own view of the scenario (ORCA's polygons, the MPC's discs; () for most)
    return scenario._replace(method=controller_of(cfg).scenario_setup(cfg, scenario, sphere_centers, sphere_radii,
                                                                      dtype_of(cfg)))


def controller_of(cfg: DictConfig) -> controllers.Controller:
    """The controller of a composed config (``controller.method``)."""
    return controllers.get(str(cfg.controller.method))


#: A static key's value as its declared type (:attr:`lpjax.config.schema.KeySpec.kind`).
_STATIC_TYPES = {"int": int, "float": float, "bool": bool, "str": str}


def static_section(cfg: DictConfig, section: str, cls):
    """The static tree ``cls`` (a frozen dataclass) of config section ``section``: each field the
    key ``<section>.<field>``'s value, as the schema declares its type."""
    return cls(**{f.name: _STATIC_TYPES[schema.KEYS[f"{section}.{f.name}"].kind](cfg[section][f.name])
                  for f in dataclasses.fields(cls)})


def sim_config_from_config(cfg: DictConfig, record: bool = False) -> SimConfig:
    """The static tree of a composed config: each section's (:data:`~lpjax.sim.types.CONFIG_SECTIONS`)
    from its keys, and what is derived or picks what runs."""
    return SimConfig(
        num_robots=len(cfg.scenario.starts),
        **{section: static_section(cfg, section, cls) for section, cls in CONFIG_SECTIONS.items()},
        record=record,
        method=str(cfg.controller.method),
        method_config=controller_of(cfg).static_config(cfg),
        replayed_robot=int(cfg.controller.replayed_robot),
        relax=bool(cfg.sensitivity.relax),
    )


def sensor_config(cfg: DictConfig) -> SensorConfig:
    """The sensor's static settings (``sensor.*``, lpjax.sensing.sensors)."""
    return static_section(cfg, "sensor", SensorConfig)


def _lqr_gains(cfg: DictConfig) -> tuple[np.ndarray, np.ndarray]:
    """The nominal LQR gains (Kp, Kd) of ``plant.mass``, ``nominal.state_weight`` and ``nominal.input_weight``
    (lpjax.dynamics.nominal.lqr_gains). Values the schema allows can be too extreme for scipy's Riccati solver
    (plant.mass=1e30): a :class:`ConfigError`, one line naming the three keys, instead of its traceback."""
    mass, q, r = float(cfg.plant.mass), float(cfg.nominal.state_weight), float(cfg.nominal.input_weight)
    try:
        kp, kd = lqr_gains(mass, q, r)
    except ValueError as error:  # numpy's LinAlgError is one
        raised = error
    else:
        if np.isfinite(kp).all() and np.isfinite(kd).all():
            return kp, kd
        raised = ValueError("non-finite gains")
    reason = (str(raised).strip().splitlines() or [type(raised).__name__])[0]
    raise ConfigError(f"plant.mass={mass:g}, nominal.state_weight={q:g}, nominal.input_weight={r:g}: must have finite "
                      f"nominal LQR gains (scipy's Riccati solver: {reason})")


def nominal_gains(cfg: DictConfig, dtype) -> NominalGains:
    """The nominal controller's LQR gains in ``dtype`` (:func:`_lqr_gains`; raises :class:`ConfigError`)."""
    kp, kd = _lqr_gains(cfg)
    return NominalGains(jnp.asarray(kp, dtype), jnp.asarray(kd, dtype))


def check_host_maps(cfg: DictConfig) -> None:
    """Refuse, before anything is written or compiled, a validated config whose host-side maps to the
    simulator's trees have no finite result (the nominal LQR gains); raises :class:`ConfigError`.
    Starts no JAX backend (numpy and scipy only)."""
    _lqr_gains(cfg)


def sim_params_from_config(cfg: DictConfig) -> SimParams:
    dtype = dtype_of(cfg)

    def scalar(value):
        return jnp.asarray(float(value), dtype)

    plant = make_plant_params(
        mass=cfg.plant.mass,
        inertia=cfg.plant.inertia,
        gravity=cfg.plant.gravity,
        substep_dt=cfg.sim.control_dt / cfg.sim.substeps,
        dtype=dtype,
        divide_by_mass=bool(cfg.fidelity.divide_by_mass),
    )
    return SimParams(
        plant=plant,
        nominal_gains=nominal_gains(cfg, dtype),
        tracking_gains=make_tracking_gains(cfg.tracking.attitude_gain, cfg.tracking.rate_gain, dtype),
        # each section's tree from its keys (PARAMS_SECTIONS): params.cbf.delta is cbf.delta
        **{section: cls(**{name: scalar(cfg[section][name]) for name in cls._fields})
           for section, cls in PARAMS_SECTIONS.items()},
        method_params=controller_of(cfg).dynamic_params(cfg, dtype),
    )


def run_inputs_from_config(cfg: DictConfig, scenario: Scenario):
    """The host-side per-chunk inputs a controller needs before its rollout, or None: a callable
    (seeds, noises, nominal) -> :class:`~lpjax.sim.types.RunInputs` from the controller's
    ``host_inputs`` hook (MPNet's: every robot of every run planned), with a
    ``stats`` dict of what it did (reported in ``meta.json``)."""
    controller = controller_of(cfg)
    if not controller.host_plans:
        return None
    centers, radii = scenario_spheres(cfg)
    return controller.host_inputs(cfg, scenario, centers, radii)
