"""From a composed Hydra config to the simulator's pytrees: static vs dynamic, and validation.

``DYNAMIC_KEYS`` are the dotted keys that only change traced arrays (initial conditions or
:class:`~lpjax.rollout.SimParams`): grid points that differ only in them share one compiled
program. Every other key is static: each distinct combination is its own group, compiled once.
"""

from __future__ import annotations

import math
from typing import Any

import jax.numpy as jnp
import numpy as np
from omegaconf import DictConfig, OmegaConf

from lpjax.liveness import threshold_from_zeta
from lpjax.nominal import make_nominal_gains
from lpjax.plant import make_plant_params
from lpjax.rollout import SimConfig, SimParams
from lpjax.scenario import Scenario, make_scenario
from lpjax.tracking import make_tracking_gains

if not OmegaConf.has_resolver("lpjax.thresh_from_zeta"):
    OmegaConf.register_new_resolver("lpjax.thresh_from_zeta", lambda zeta: threshold_from_zeta(float(zeta)))

DYNAMIC_KEYS = frozenset(
    {
        "plant.mass",
        "plant.inertia",
        "plant.gravity",
        "nominal.preferred_speed",
        "nominal.taper_distance",
        "nominal.state_weight",
        "nominal.input_weight",
        "tracking.attitude_gain",
        "tracking.rate_gain",
        "cbf.delta",
        "cbf.alpha0",
        "cbf.alpha1",
        "liveness.zeta",
        "liveness.thresh",
        "liveness.epsilon",
        "liveness.speed_floor",
        "metrics.arrival_radius",
        "metrics.collision_distance",
        "sensor.robot_radius",
        "mc.seed",
        "mc.init_noise",
    }
)

DTYPES = {"float32": jnp.float32, "float64": jnp.float64}


class ConfigError(ValueError):
    """A bad configuration value; its message is the one line shown to the user."""


def _require(condition: bool, key: str, value: Any, allowed: str) -> None:
    if not condition:
        raise ConfigError(f"{key}={value!r}: must be {allowed}")


def dtype_of(cfg: DictConfig):
    name = cfg.sim.dtype
    _require(name in DTYPES, "sim.dtype", name, f"one of {sorted(DTYPES)}")
    return DTYPES[name]


def validate(cfg: DictConfig) -> None:
    """Check types and ranges of the keys the simulator reads; raises :class:`ConfigError`."""
    def number(key):
        value = OmegaConf.select(cfg, key)
        _require(isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value),
                 key, value, "a finite number")
        return float(value)

    def integer(key, low):
        value = OmegaConf.select(cfg, key)
        _require(isinstance(value, int) and not isinstance(value, bool) and value >= low, key, value,
                 f"an integer >= {low}")

    for key in ("sim.steps", "sim.substeps", "mc.runs", "mc.chunk", "sensor.point_budget"):
        integer(key, 1)
    integer("mc.seed", 0)
    if OmegaConf.select(cfg, "mc.devices") is not None:
        integer("mc.devices", 0)
    cache = OmegaConf.select(cfg, "mc.compile_cache")
    _require(cache is None or isinstance(cache, str), "mc.compile_cache", cache, "a directory path, or null / '' (off)")
    for key in ("sim.control_dt", "plant.mass", "plant.inertia", "cbf.delta", "nominal.taper_distance",
                "nominal.state_weight", "nominal.input_weight", "metrics.arrival_radius",
                "sensor.robot_radius", "liveness.epsilon"):
        _require(number(key) > 0, key, OmegaConf.select(cfg, key), "> 0")
    for key in ("plant.gravity", "nominal.preferred_speed", "tracking.attitude_gain", "tracking.rate_gain",
                "cbf.alpha0", "cbf.alpha1", "metrics.collision_distance", "mc.init_noise", "liveness.speed_floor"):
        _require(number(key) >= 0, key, OmegaConf.select(cfg, key), ">= 0")
    _require(number("liveness.zeta") >= 1, "liveness.zeta", cfg.liveness.zeta, ">= 1")
    _require(0 <= number("liveness.thresh") <= math.pi, "liveness.thresh", cfg.liveness.thresh, "in [0, pi]")
    _require(cfg.sim.order in ("sequential", "simultaneous"), "sim.order", cfg.sim.order,
             "one of ['sequential', 'simultaneous']")
    _require(cfg.fidelity.derivatives in ("analytic", "quadratic_fit"), "fidelity.derivatives",
             cfg.fidelity.derivatives, "one of ['analytic', 'quadratic_fit']")
    _require(cfg.fidelity.hessian in ("point", "plane"), "fidelity.hessian", cfg.fidelity.hessian,
             "one of ['point', 'plane']")
    _require(cfg.sim.get("nearest", "matmul") in ("direct", "matmul"), "sim.nearest", cfg.sim.get("nearest"),
             "one of ['direct', 'matmul']")
    dtype_of(cfg)
    record = OmegaConf.to_container(cfg.record) if OmegaConf.is_list(cfg.record) else cfg.record
    _require(isinstance(record, list) and all(isinstance(r, int) and 0 <= r <= cfg.mc.runs for r in record),
             "record", record, f"a list of run indices in [0, mc.runs={cfg.mc.runs}]")


def scenario_from_config(cfg: DictConfig) -> Scenario:
    s = cfg.scenario
    region = s.get("region", {}) or {}
    try:
        return make_scenario(
            starts=OmegaConf.to_container(s.starts),
            goals=OmegaConf.to_container(s.goals),
            obstacle_centers=OmegaConf.to_container(s.obstacles.centers),
            obstacle_radii=s.obstacles.radii if not OmegaConf.is_list(s.obstacles.radii)
            else OmegaConf.to_container(s.obstacles.radii),
            region_lower=region.get("lower", [-np.inf] * 3),
            region_upper=region.get("upper", [np.inf] * 3),
            point_budget=cfg.sensor.point_budget,
            dtype=dtype_of(cfg),
        )
    except ValueError as error:
        raise ConfigError(str(error)) from None


def sim_config_from_config(cfg: DictConfig, record: bool = False) -> SimConfig:
    return SimConfig(
        num_robots=len(cfg.scenario.starts),
        steps=int(cfg.sim.steps),
        substeps=int(cfg.sim.substeps),
        planar=bool(cfg.fidelity.planar_clamp),
        order=str(cfg.sim.order),
        derivatives=str(cfg.fidelity.derivatives),
        hessian=str(cfg.fidelity.hessian),
        liveness=bool(cfg.controller.liveness),
        liveness_fold=bool(cfg.fidelity.liveness_fold),
        liveness_approaching_only=bool(cfg.fidelity.liveness_approaching_only),
        normalize_y=bool(cfg.fidelity.normalize_desired_y),
        record=record,
        nearest=str(cfg.sim.get("nearest", "matmul")),
    )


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
    )
    return SimParams(
        plant=plant,
        nominal_gains=make_nominal_gains(cfg.plant.mass, cfg.nominal.state_weight, cfg.nominal.input_weight, dtype),
        tracking_gains=make_tracking_gains(cfg.tracking.attitude_gain, cfg.tracking.rate_gain, dtype),
        delta=scalar(cfg.cbf.delta),
        alpha0=scalar(cfg.cbf.alpha0),
        alpha1=scalar(cfg.cbf.alpha1),
        liveness_threshold=scalar(cfg.liveness.thresh),
        liveness_zeta=scalar(cfg.liveness.zeta),
        liveness_epsilon=scalar(cfg.liveness.epsilon),
        speed_floor=scalar(cfg.liveness.speed_floor),
        preferred_speed=scalar(cfg.nominal.preferred_speed),
        taper_distance=scalar(cfg.nominal.taper_distance),
        control_dt=scalar(cfg.sim.control_dt),
        arrival_radius=scalar(cfg.metrics.arrival_radius),
        collision_distance=scalar(cfg.metrics.collision_distance),
        robot_radius=scalar(cfg.sensor.robot_radius),
    )
