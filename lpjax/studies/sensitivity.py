"""Gradients through the simulator: smooth outcomes of a rollout and their derivatives by reverse mode.

- :func:`outcome` / :func:`outcomes` -- per-run values of named smooth functionals of the trajectory
  (:data:`OUTCOMES`), for the overrides the command line takes;
- :func:`gradient` / :func:`jacobian` -- d outcome / d key for dynamic config keys (``wrt``), the
  mean and its standard error over the runs, by ``jax.grad`` (``jax.jacrev`` for several outcomes)
  through the fixed-length ``lax.scan`` rollout, each control step under ``jax.checkpoint`` (the
  backward pass keeps one carry per step and recomputes the step's inside, so memory grows with
  the steps by the carry's size only).

**Runs.** ``runs`` means what ``mc.runs`` (and :func:`lpjax.run`'s ``runs``) means: the perturbed
runs; run 0, the nominal run (unjittered starts), is added, so ``runs=N`` gives N + 1 values, in
run order (None: the overrides' or the default mc.runs=255). Run i of seed s has the seed and the
start jitter of run i of :func:`lpjax.run`; with ``sensitivity.relax=false`` it flies the same
trajectory (to rounding: the indexed search recomputes the chosen point). The batch is padded to a
multiple of :data:`lpjax.engine.batching.LANES` runs as a sweep's is, so a run's value does not depend on
``runs``. ``seed``: ``mc.seed``. Each is given once, as the argument or as an override.

**Gradient mode.** Whatever the overrides say, the rollout here is the fixed-length scan
(``sim.early_exit`` off: an ended run's state is masked, not cut), with a reverse-differentiable
nearest-point search (``sim.nearest=matmul`` becomes ``"indexed"``, :mod:`lpjax.sensing.nearest`: the same
slot, the derivative through the chosen point; with ``fidelity.derivatives=quadratic_fit`` the
straightforward ``direct`` search, as the pruned fit samples are a ``custom_vmap`` rule too). The
relaxations of :mod:`lpjax.sim.relax` (``sensitivity.relax``) are on unless the overrides set
``sensitivity.relax=false``; then the gradient is the exact simulator's pathwise one. What the
gradient is at each step of the simulator: docs/sensitivity.md.

**Keys.** ``wrt`` takes the dynamic number keys (:func:`differentiable_keys`): SimParams leaves,
``mc.init_noise`` (the start jitter's scale) and the outcomes' own ``sensitivity.*`` settings. A
key reaches the simulator through the config's own map (``sim_params_from_config``: the LQR gains
from ``plant.mass`` by scipy's Riccati solver, the inverse inertia, ``liveness.thresh`` interpolated
from ``liveness.zeta`` unless set, ...): that map's derivative is taken by central differences in
float64 on the host (step 1e-6 of the value, about 1e-10 relative error on these smooth maps), the
rollout's by reverse mode.

Shapes: per-run values (runs + 1,); units those of each outcome (:data:`OUTCOMES`), gradients in
outcome units per key unit.
"""

from __future__ import annotations

import copy
import dataclasses
import difflib
import functools
import math
from typing import Callable, NamedTuple, Sequence

import numpy as np
import pandas as pd

from lpjax import api
from lpjax.api import cli_precision, x64
from lpjax.config.compose import compose_points, expand_overrides
from lpjax.config.schema import ConfigError, DYNAMIC_KEYS, KEYS, validate
from lpjax.dynamics.geometry import safe_norm
from lpjax.engine.batching import LANES
from lpjax.engine.runtime import configure_from_config
from lpjax.scenarios.scene import initial_positions, run_seed
from lpjax.sensing import nearest as nearest_lib
from lpjax.sim import metrics as metrics_lib, relax as relax_lib, rollout as rollout_lib
from lpjax.sim.from_config import dtype_of, run_inputs_from_config, scenario_from_config, sim_config_from_config
from lpjax.sim.from_config import sim_params_from_config

#: The config keys of the outcomes' settings (read here, never by the simulator).
OUTCOME_SETTINGS = ("sensitivity.distance_temperature", "sensitivity.region_temperature")

#: Relative step of the host-side central difference of the config -> SimParams map.
HOST_STEP = 1e-6


# --------------------------------------------------------------------------------------------------
# outcomes


class Trace(NamedTuple):
    """Per control step t of one run (leading axis T = sim.steps), after the step: position,
    velocity (T, k, 3) [m, m/s]; weight (T, k) in [0, 1]: the robot took part in the step (hard mode:
    1 while it is on its way and the run is running, else 0; relaxed: its presence, 1 until it crosses
    its arrival radius, then fading, :func:`lpjax.sim.relax.presence`); clearance (T, k) [m]: centre to
    the nearest static point (only for outcomes that need it, else None). ``start`` (k, 3) [m]: the
    start positions."""

    position: object
    velocity: object
    weight: object
    clearance: object
    start: object


class Settings(NamedTuple):
    """The outcomes' settings: distance_temperature [m], region_temperature [m] (traced scalars)."""

    distance_temperature: object
    region_temperature: object


@dataclasses.dataclass(frozen=True)
class Outcome:
    """A named smooth functional of one run's :class:`Trace`: ``fn(trace, params, scenario, settings,
    config) -> ()``; ``units``; ``clearance``: it needs the per-step static clearance; ``min_robots``."""

    name: str
    fn: Callable
    units: str
    doc: str
    clearance: bool = False
    min_robots: int = 1


def _soft_min(values, weights, temperature):
    """-T log sum_n w_n exp(-x_n / T) over all entries: within [min - T log N, min] of the minimum of
    the entries with w = 1 (entries with w = 0 do not count; inf when none counts)."""
    import jax.numpy as jnp
    from jax.scipy.special import logsumexp

    return -temperature * logsumexp(-values / temperature, b=weights)


def soft_min_robot_distance(trace: Trace, params, scenario, settings: Settings, config):
    """Soft minimum over steps and pairs of the robots' centre distance [m], each pair weighted by
    w_i w_j (the metric min_robot_distance is its hard minimum over the steps both were present)."""
    import jax.numpy as jnp

    k = trace.position.shape[1]
    i, j = np.triu_indices(k, 1)
    diff = trace.position[:, i] - trace.position[:, j]
    distance = jnp.sqrt(jnp.sum(diff * diff, axis=-1))
    return _soft_min(distance, trace.weight[:, i] * trace.weight[:, j], settings.distance_temperature)


def soft_min_obstacle_clearance(trace: Trace, params, scenario, settings: Settings, config):
    """Soft minimum over steps and robots of the distance [m] from a robot's centre to the nearest
    static point (the metric min_obstacle_clearance's, at each step's end), weighted by w_i."""
    return _soft_min(trace.clearance, trace.weight, settings.distance_temperature)


def arrival_times(trace: Trace, params, scenario, config):
    """Each robot's arrival time t* (k,) [s], continuous in the parameters: the first step whose end
    is within the arrival radius r of the goal, the crossing interpolated linearly over that step,
    t* = dt (n + (d_n - r) / (d_n - d_{n+1})) with d_n the goal distance at the step's start (the
    runs table's arrival_time = (step + 1) dt is t* rounded up to the step's end). A robot that never
    arrives gets T dt + (d_T - r) / v, the time its remaining distance would take at
    nominal.preferred_speed v (continuous where the crossing leaves the horizon)."""
    import jax
    import jax.numpy as jnp

    goals = scenario.goals
    distance = jnp.sqrt(jnp.sum((trace.position - goals) ** 2, axis=-1))  # (T, k)
    start = jnp.sqrt(jnp.sum((trace.start - goals) ** 2, axis=-1))  # (k,)
    previous = jnp.concatenate([start[None], distance[:-1]], axis=0)
    radius = params.metrics.arrival_radius
    crossed = distance <= radius
    first = jax.lax.stop_gradient(jnp.argmax(crossed, axis=0))  # (k,) the step (0 if never)
    columns = jnp.arange(distance.shape[1])
    before, after = previous[first, columns], distance[first, columns]
    drop = before - after
    fraction = jnp.clip((before - radius) / jnp.where(drop > 0, drop, 1.0), 0.0, 1.0)
    dt = params.sim.control_dt
    arrived = jnp.any(crossed, axis=0)
    steps = distance.shape[0]
    never = steps * dt + (distance[-1] - radius) / jnp.maximum(params.nominal.preferred_speed, 1e-3)
    return jnp.where(arrived, dt * (first + fraction), never)


def arrival_time_surrogate(trace: Trace, params, scenario, settings: Settings, config):
    """The slower robot's arrival time [s]: the largest :func:`arrival_times` (over the robots the
    method flies; a replayed robot is scripted)."""
    import jax.numpy as jnp

    times = arrival_times(trace, params, scenario, config)
    if config.replayed_robot >= 0:
        times = jnp.where(jnp.arange(times.shape[0]) == config.replayed_robot, -jnp.inf, times)
    return jnp.max(times)


def region_weight(position, lower, upper, temperature):
    """Smooth indicator (...) in (0, 1) of the box [lower, upper] (3,) [m]: the product over the
    bounded sides of sigmoid(signed distance inside / temperature) (an unbounded side counts 1)."""
    import jax
    import jax.numpy as jnp

    weight = jnp.ones(position.shape[:-1], position.dtype)
    for bound, sign in ((lower, 1.0), (upper, -1.0)):
        finite = jnp.isfinite(bound)
        inside = sign * (position - jnp.where(finite, bound, 0.0))
        weight = weight * jnp.prod(jnp.where(finite, jax.nn.sigmoid(inside / temperature), 1.0), axis=-1)
    return weight


def _speed(velocity):

    return safe_norm(velocity)


def region_speed(trace: Trace, params, scenario, settings: Settings, config):
    """Mean speed [m/s] in the constrained region, pooled over robots and steps, each robot-step
    weighted by w_i times :func:`region_weight` of its position (edge ``sensitivity.region_temperature``)."""
    import jax.numpy as jnp

    g = trace.weight * region_weight(trace.position, scenario.region_lower, scenario.region_upper,
                                     settings.region_temperature)
    return jnp.sum(g * _speed(trace.velocity)) / jnp.sum(g)


def region_dspeed(trace: Trace, params, scenario, settings: Settings, config):
    """Mean |change of speed| between consecutive steps [m/s per control step] in the constrained
    region (the metric region_dspeed's), pooled, each pair of steps weighted by both steps' weights."""
    import jax.numpy as jnp

    g = trace.weight * region_weight(trace.position, scenario.region_lower, scenario.region_upper,
                                     settings.region_temperature)
    speed = _speed(trace.velocity)
    pair = g[1:] * g[:-1]
    return jnp.sum(pair * jnp.abs(speed[1:] - speed[:-1])) / jnp.sum(pair)


#: The outcomes by name.
OUTCOMES: dict[str, Outcome] = {o.name: o for o in (
    Outcome("soft_min_robot_distance", soft_min_robot_distance, "m",
            "log-sum-exp soft minimum over time of the centre distance of every pair", min_robots=2),
    Outcome("soft_min_obstacle_clearance", soft_min_obstacle_clearance, "m",
            "log-sum-exp soft minimum over time of each robot's distance to the nearest static point",
            clearance=True),
    Outcome("arrival_time_surrogate", arrival_time_surrogate, "s",
            "the slower robot's arrival time, the crossing of the arrival radius interpolated within its step"),
    Outcome("region_speed", region_speed, "m/s", "mean speed in the constrained region (smooth region weight)"),
    Outcome("region_dspeed", region_dspeed, "m/s per step",
            "mean |speed change| between steps in the constrained region (smooth region weight)"),
)}


def outcome_names() -> list[str]:
    """The names :func:`outcome` and :func:`gradient` take."""
    return list(OUTCOMES)


def _check_names(names) -> tuple[str, ...]:

    if isinstance(names, str):
        names = [names]
    names = tuple(names)
    if not names:
        raise ConfigError(f"outcome: none given; outcomes: {', '.join(OUTCOMES)}")
    for name in names:
        if name not in OUTCOMES:
            close = difflib.get_close_matches(str(name), list(OUTCOMES), n=1)
            hint = f" (did you mean {close[0]}?)" if close else ""
            raise ConfigError(f"outcome: {name!r} is not an outcome{hint}; outcomes: {', '.join(OUTCOMES)}")
    if len(set(names)) != len(names):
        raise ConfigError(f"outcome: {next(n for n in names if names.count(n) > 1)} given twice")
    return names


# --------------------------------------------------------------------------------------------------
# keys


def differentiable_keys() -> list[str]:
    """The keys ``wrt`` takes: every dynamic config key whose value is a number (plant.inertia when
    it is one), sorted."""

    return sorted(k for k in DYNAMIC_KEYS if KEYS[k].kind == "float" or k == "plant.inertia")


def _check_wrt(wrt, cfg) -> tuple[str, ...]:
    """The ``wrt`` keys, checked: each a differentiable key with a number value here."""
    from omegaconf import OmegaConf

    if isinstance(wrt, str):
        wrt = [wrt]
    wrt = tuple(wrt)
    allowed = differentiable_keys()
    allowed_text = f"wrt takes the dynamic number keys: {', '.join(allowed)}"
    if not wrt:
        raise ConfigError(f"wrt: no key given; {allowed_text}")
    for key in wrt:
        if not isinstance(key, str) or key not in KEYS:
            close = difflib.get_close_matches(str(key), allowed, n=1)
            hint = f" (did you mean {close[0]}?)" if close else ""
            raise ConfigError(f"wrt: {key!r} is not a config key{hint}; {allowed_text}")
        if key not in DYNAMIC_KEYS:
            raise ConfigError(f"wrt: {key} is static (it selects the compiled program's code or shapes), not "
                              f"differentiable; {allowed_text}")
        if key not in allowed:
            raise ConfigError(f"wrt: {key} is dynamic but takes {KEYS[key].kind} values, not differentiable; "
                              f"{allowed_text}")
        value = OmegaConf.select(cfg, key)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ConfigError(f"wrt: {key}={value!r} here; only a finite number can be differentiated")
    if len(set(wrt)) != len(wrt):
        raise ConfigError(f"wrt: {next(k for k in wrt if wrt.count(k) > 1)} given twice")
    return wrt


# --------------------------------------------------------------------------------------------------
# set-up: composition as the command line's, the gradient-mode program


@dataclasses.dataclass
class Setup:
    """One composed point: ``cfg`` (resolved), ``raw`` (interpolations kept, for the host-side
    differences), ``overrides`` (as composed), its run indices (runs + 1,), their seeds (uint32) and
    nominal flags."""

    cfg: object
    raw: object
    overrides: list
    run: np.ndarray
    seed: np.ndarray
    nominal: np.ndarray


def _full_overrides(overrides: Sequence[str], runs, seed) -> list[str]:
    """The overrides with ``runs`` and ``seed`` as mc.runs=, mc.seed= (each given once) and
    sensitivity.relax=true unless they set it; checked for the grammar's errors first."""

    overrides = api._check_list("overrides", overrides)
    expand_overrides(overrides)  # the grammar's errors first, as on the command line
    full = overrides + api._argument_overrides(overrides, runs, seed, None)
    if "sensitivity.relax" not in api._set_keys(full):
        full.append("sensitivity.relax=true")
    return full


def _compose(point_overrides: list[list[str]]) -> list[Setup]:
    """Compose and validate each point's overrides as the command line does (no sweep in any)."""
    from omegaconf import OmegaConf

    points = []
    for overrides in point_overrides:
        _, grid = expand_overrides(overrides)
        if len(grid) != 1:
            key = next(iter(grid[0].values))
            raise ConfigError(f"{key}: swept; lpjax.sensitivity takes one point (call it once per value)")
        points.append(grid[0])
    setups = []
    for overrides, (raw, _) in zip(point_overrides, compose_points(points, resolve=False)):
        cfg = copy.deepcopy(raw)
        OmegaConf.resolve(cfg)
        validate(cfg)
        if cfg.mc.shard is not None:
            raise ConfigError(f"mc.shard={cfg.mc.shard}: lpjax.sensitivity runs every run of its point (leave it "
                              "null)")
        if cfg.sensitivity.relax and cfg.controller.liveness and cfg.liveness.hold != "none":
            raise ConfigError(f"sensitivity.relax=true: liveness.hold={cfg.liveness.hold} is not relaxed (its held "
                              "pairs are discrete); use liveness.hold=none or sensitivity.relax=false")
        run = np.arange(int(cfg.mc.runs) + 1)
        seeds = np.asarray([run_seed(cfg.mc.seed, int(r)) for r in run], np.uint32)
        setups.append(Setup(cfg, raw, list(overrides), run, seeds, run == 0))
    return setups


def gradient_config(cfg):
    """The :class:`~lpjax.sim.types.SimConfig` of the gradient mode for a composed config: the scan over
    all sim.steps (no early exit, nothing recorded) and a reverse-differentiable nearest-point search."""

    config = sim_config_from_config(cfg)
    if config.fidelity.derivatives == "quadratic_fit":
        nearest = "direct"  # the pruned fit samples (lpjax.barriers.fit_samples) are a custom_vmap rule
    else:
        nearest = "indexed" if config.sim.nearest == "matmul" else config.sim.nearest
    return dataclasses.replace(config, record=False,
                               sim=dataclasses.replace(config.sim, early_exit=False, nearest=nearest))


def _inputs(cfg):
    """(SimParams, the start jitter's std, :class:`Settings`) of a resolved config, in its sim.dtype."""
    import jax.numpy as jnp

    dtype = dtype_of(cfg)
    settings = Settings(*(jnp.asarray(float(cfg.sensitivity[k.split(".")[1]]), dtype) for k in OUTCOME_SETTINGS))
    return sim_params_from_config(cfg), jnp.asarray(float(cfg.mc.init_noise), dtype), settings


def _is_float(x) -> bool:
    dtype = getattr(x, "dtype", None)
    return np.issubdtype(np.dtype(dtype) if dtype is not None else np.asarray(x).dtype, np.floating)


def _difference(plus, minus, step):
    """(plus - minus) / (2 step), zero where the two are equal (an unchanged inf stays put)."""
    if not _is_float(plus):
        return np.zeros_like(plus)
    with np.errstate(invalid="ignore"):
        return np.where(plus == minus, 0.0, (plus - minus) / (2 * step))


def tangents(raw, keys: Sequence[str], dtype):
    """d (SimParams, noise, Settings) / d key for each key, by central differences of the config's own
    map in float64 on the host (step :data:`HOST_STEP` times max(|value|, 1e-2)): a pytree like
    :func:`_inputs`' whose float leaves have a leading axis len(keys), in ``dtype``."""
    import jax
    from omegaconf import OmegaConf

    rows = []
    with x64(True):
        for key in keys:
            value = float(OmegaConf.select(raw, key))
            step = HOST_STEP * max(abs(value), 1e-2)
            sides = []
            for shifted in (value + step, value - step):
                cfg = copy.deepcopy(raw)
                OmegaConf.update(cfg, key, shifted, merge=False)
                cfg.sim.dtype = "float64"
                OmegaConf.resolve(cfg)
                sides.append(jax.tree.map(np.asarray, _inputs(cfg)))
            rows.append(jax.tree.map(lambda a, b: _difference(a, b, step), *sides))
    return jax.tree.map(lambda *x: np.stack(x).astype(dtype) if _is_float(x[0]) else np.stack(x), *rows)


# --------------------------------------------------------------------------------------------------
# the traced run


def static_clearance(position, scenario, search: str):
    """Distance [m] from each robot's position (k, 3) to the nearest static point (k,), as perception
    measures it (NO_DISTANCE without static obstacles), by ``search`` (differentiable: "indexed", "direct")."""
    import jax
    import jax.numpy as jnp

    cloud = scenario.static_cloud

    def one(q):
        if scenario.static_sphere_centers is not None:
            found = nearest_lib.nearest_on_static_spheres(q, cloud.points, cloud.mask, scenario.static_sphere_centers,
                                                          scenario.static_sphere_radius, scenario.robot_sphere_unit,
                                                          search)
        else:
            found = nearest_lib.nearest_in_cloud(q, cloud.points, cloud.mask, search)
        return jnp.sqrt(found.squared_distance)

    # one robot at a time: under a vmap over robots too, the pruned search's lax.cond would become a
    # select that runs its whole-table fallback every time (lpjax.sensing.nearest)
    clearance = jnp.stack([one(q) for q in position])
    return jnp.where(jnp.any(cloud.mask), clearance, jnp.asarray(metrics_lib.NO_DISTANCE, clearance.dtype))


#: Each control step under ``jax.checkpoint`` (False only to measure what it saves: scripts/sensitivity_table.py).
CHECKPOINT = True


def traced_rollout(positions, scenario, params, config, inputs=None, clearance: bool = False) -> Trace:
    """One run from rest at ``positions`` (k, 3) for ``config.sim.steps`` steps as a :class:`Trace`: the
    rollout's loop (:func:`lpjax.sim.rollout.drive`, the fixed-length scan of
    :func:`lpjax.sim.rollout.control_step`) with each step under ``jax.checkpoint`` (the backward pass
    stores one carry per step and recomputes the step's inside from it) and the trace kept per step."""
    import jax

    inputs = rollout_lib.prepared_inputs(positions, scenario, params, config, inputs)
    dtype = positions.dtype

    def step(carry):
        return rollout_lib.control_step(carry, scenario, params, config, inputs)

    def trace(before, after):
        """The step's row of the Trace: the robots' states after it and their weight."""
        if config.relax:
            weight = relax_lib.presence(after.crossing, after.step.astype(dtype) * params.sim.control_dt,
                                        params.sensitivity.fade_time)
        else:  # 1 while the robot was on its way at the step's start and the run running
            weight = (~before.arrived & (before.metrics.status == metrics_lib.RUNNING)).astype(dtype)
        extra = static_clearance(after.states.position, scenario, config.sim.nearest) if clearance else None
        return after.states.position, after.states.velocity, weight, extra

    # the backward pass recomputes the step from its carry, but keeps the nearest slots the indexed
    # search chose (a few integers per step) instead of searching again
    policy = jax.checkpoint_policies.save_only_these_names(nearest_lib.SLOT_NAME) if CHECKPOINT else None
    _, (position, velocity, weight, extra) = rollout_lib.drive(rollout_lib.initial_carry(positions, config), step,
                                                               config, per_step=trace, checkpoint_policy=policy)
    return Trace(position, velocity, weight, extra, positions)


def _combine(base, tangent, e):
    """base + sum_k e_k tangent[k] over the float leaves (e (K,); base itself when K = 0)."""
    import jax
    import jax.numpy as jnp

    if e.shape[0] == 0:
        return base
    return jax.tree.map(lambda b, t: b + jnp.tensordot(e, t, 1) if _is_float(b) else b, base, tangent)


#: XLA compiler options of the programs here (None: JAX's defaults). A short check may trade run
#: time for compile time, e.g. {"xla_backend_optimization_level": 1} (measured on 2 shared CPU cores,
#: a 150-step gradient of 16 runs: compile plus run 40 s; 47 s at level 0, whose code runs 3x slower;
#: the default level compiles longer; tests/test_sensitivity.py uses level 1).
COMPILER_OPTIONS: dict | None = None
_LOWER_ONLY = False


@functools.lru_cache(maxsize=None)
def _program(config, names: tuple, differentiate: bool, options: tuple | None, weights: tuple | None = None):
    """The jitted batch program: (e (K,), seeds (B,), nominal (B,), base inputs (leading axis B),
    tangents (K, ...), scenario, run inputs) -> values (B, M) and, when ``differentiate``,
    d values / d e (B, M, K); with ``weights`` (M,) the one value sum_m w_m value_m (B, 1) and its
    gradient (B, 1, K) by one ``jax.grad``. Each run's inputs are base + sum_k e_k tangent_k, evaluated
    at e = 0 (the base itself: 0 * t adds exact zeros)."""
    import jax
    import jax.numpy as jnp

    outcomes = [OUTCOMES[n] for n in names]
    clearance = any(o.clearance for o in outcomes)

    def one(e, seed, is_nominal, base, tangent, scenario, run_inputs):
        params, noise, settings = _combine(base, tangent, e)  # noise: mc.init_noise, the start jitter's std [m]
        positions = initial_positions(scenario.starts, seed, noise.astype(scenario.starts.dtype), is_nominal)
        trace = traced_rollout(positions, scenario, params, config, run_inputs, clearance)
        values = jnp.stack([o.fn(trace, params, scenario, settings, config) for o in outcomes])
        return values if weights is None else jnp.asarray(weights, values.dtype) @ values

    if differentiate and weights is not None:
        def run(e, *args):
            value, grad = jax.value_and_grad(lambda x: one(x, *args))(e)
            return value[None], grad[None]
    elif differentiate:
        def run(e, *args):
            values, vjp = jax.vjp(lambda x: one(x, *args), e)  # one reverse pass per outcome: jax.jacrev
            return values, jax.vmap(vjp)(jnp.eye(len(names), dtype=values.dtype))[0]
    else:
        run = one

    batched = jax.vmap(run, in_axes=(None, 0, 0, 0, None, None, 0))
    return jax.jit(batched, compiler_options=None if options is None else dict(options))


# --------------------------------------------------------------------------------------------------
# the API


def _evaluate(setups: list[Setup], names, keys: tuple = (), weights: tuple | None = None, exact: bool = False):
    """Every run of every point (one static signature) through one program: (values (n, M),
    d values / d keys (n, M, K) or None, seconds of the program's call), n the runs of all points in
    order, float64; with ``weights`` and keys, the weighted sum's (n, 1) and (n, 1, K). The batch is
    padded to a multiple of :data:`lpjax.engine.batching.LANES` runs. Values alone are computed for every
    outcome the scenario allows (one program for all), unless ``exact`` (only ``names``: for timings)."""
    import time

    import jax
    import jax.numpy as jnp

    first = setups[0].cfg
    k = len(first.scenario.starts)
    for name in names:
        if k < OUTCOMES[name].min_robots:
            raise ConfigError(f"outcome: {name} needs at least {OUTCOMES[name].min_robots} robots; "
                              f"scenario={first.scenario.name} has {k}")
    with cli_precision():
        configure_from_config(first)
        dtype = dtype_of(first)
        scenario = scenario_from_config(first)
        config = gradient_config(first)
        for setup in setups[1:]:
            if gradient_config(setup.cfg) != config:
                raise ConfigError("points: not one static signature (each static group is its own call)")
        if keys:
            tangent = tangents(setups[0].raw, keys, np.dtype(dtype))
        else:
            tangent = jax.tree.map(lambda x: np.zeros((0,) + np.shape(x), np.asarray(x).dtype), _inputs(first))
        counts = [len(setup.run) for setup in setups]
        total = sum(counts)
        index = np.minimum(np.arange(-(-total // LANES) * LANES), total - 1)  # padded with the last run
        bases = [jax.tree.map(np.asarray, _inputs(setup.cfg)) for setup in setups]
        base = jax.tree.map(lambda *x: np.concatenate([np.broadcast_to(v, (c,) + v.shape) for v, c in zip(x, counts)])[
            index], *bases)
        seeds = np.concatenate([setup.seed for setup in setups])[index]
        nominal = np.concatenate([setup.nominal for setup in setups])[index]
        host = run_inputs_from_config(first, scenario)
        inputs = None if host is None else host(seeds, np.asarray(base[1]), nominal)
        if _LOWER_ONLY:  # scripts/sensitivity_table.py: the program's memory, nothing run
            computed = tuple(names)
            program = _program(config, computed, bool(keys), None, weights if keys else None)
            return program.lower(jnp.zeros((len(keys),), dtype), seeds, nominal, base, tangent, scenario, inputs)
        options = None if COMPILER_OPTIONS is None else tuple(sorted(COMPILER_OPTIONS.items()))
        # values alone: every outcome the scenario allows, in one program whatever is asked (they share
        # the rollout), so outcome(), outcomes() and finite_difference() compile it once per static config
        computed = tuple(names) if keys or exact else tuple(n for n, o in OUTCOMES.items() if k >= o.min_robots)
        program = _program(config, computed, bool(keys), options, weights if keys else None)
        started = time.perf_counter()
        out = program(jnp.zeros((len(keys),), dtype), seeds, nominal, base, tangent, scenario, inputs)
        out = jax.tree.map(lambda x: np.asarray(x)[:total].astype(np.float64), out)
        seconds = time.perf_counter() - started
    if keys:
        return out[0], out[1], seconds
    return out[:, [computed.index(n) for n in names]], None, seconds


def _one_point(overrides, runs, seed) -> Setup:
    return _compose([_full_overrides(overrides, runs, seed)])[0]


def _names_for(setup: Setup, names) -> tuple:
    if names is None:
        k = len(setup.cfg.scenario.starts)
        return tuple(n for n, o in OUTCOMES.items() if k >= o.min_robots)
    return _check_names(names)


def outcomes(overrides: Sequence[str], names: Sequence[str] | None = None, runs: int | None = None,
             seed: int | None = None) -> pd.DataFrame:
    """Per-run values of several outcomes in one program: a DataFrame indexed by run (0 the nominal),
    a column per name (default: every outcome the scenario allows), in each outcome's units;
    ``attrs["seconds"]``: the program's wall time (compilation included on its first call)."""
    if names is not None:
        names = _check_names(names)
    setup = _one_point(overrides, runs, seed)
    names = _names_for(setup, names)
    values, _, seconds = _evaluate([setup], names)
    frame = pd.DataFrame(values, columns=list(names), index=pd.Index(setup.run, name="run"))
    frame.attrs["seconds"] = seconds
    return frame


def outcome(overrides: Sequence[str], name, runs: int | None = None, seed: int | None = None) -> np.ndarray:
    """The outcome ``name`` (:data:`OUTCOMES`; or a mapping {name: weight}, their weighted sum, as
    :func:`gradient` takes it) of every run, shape (runs + 1,) in run order (run 0 the nominal;
    ``runs`` and ``seed`` as mc.runs and mc.seed), float64, in the outcome's units.

    ``overrides``: the command line's (``scenario=``, ``sim.dtype=``, ``sim.steps=``, ``cbf.delta=``,
    ``sensitivity.relax=false``, ...; no sweep). The gradient mode's program (module docstring): the
    values :func:`gradient` differentiates. Raises :class:`~lpjax.config.schema.ConfigError` with a one-line
    message on a bad override or an unknown name.
    """
    names, weights = _objective(name)
    return outcomes(overrides, list(names), runs, seed).to_numpy() @ np.asarray(weights)


def _per_run_frame(setup: Setup, names, keys, array) -> pd.DataFrame:
    n = array.shape[0]
    columns = pd.MultiIndex.from_product([list(names), list(keys)], names=["outcome", "key"])
    return pd.DataFrame(array.reshape(n, -1), columns=columns, index=pd.Index(setup.run, name="run"))


def _summary(per_run: pd.DataFrame) -> pd.DataFrame:
    n = len(per_run)
    sem = per_run.std(ddof=1) / math.sqrt(n) if n > 1 else per_run.mean() * np.nan
    return pd.DataFrame({"mean": per_run.mean(), "sem": sem})


def jacobian(overrides: Sequence[str], names: Sequence[str] | None, wrt: Sequence[str], runs: int | None = None,
             seed: int | None = None) -> pd.DataFrame:
    """d outcome / d key for several outcomes (None: every outcome the scenario allows) in one program,
    one reverse pass per outcome (``jax.vjp`` over the basis: ``jax.jacrev``), every key at once: a
    DataFrame indexed by (outcome, key) with columns ``mean`` and ``sem`` (the standard error over the
    runs + 1 runs: std with ddof=1 / sqrt(runs + 1)). ``attrs``: ``per_run`` (a row per run, columns
    (outcome, key)), ``values`` (the outcomes per run, as :func:`outcomes`), ``seconds`` (the
    program's wall time, compilation included on its first call)."""
    if names is not None:
        names = _check_names(names)
    setup = _one_point(overrides, runs, seed)
    names = _names_for(setup, names)
    keys = _check_wrt(wrt, setup.cfg)
    values, jac, seconds = _evaluate([setup], names, keys)
    per_run = _per_run_frame(setup, names, keys, jac)
    frame = _summary(per_run)
    frame.attrs.update(per_run=per_run, values=pd.DataFrame(values, columns=list(names),
                                                            index=pd.Index(setup.run, name="run")), seconds=seconds)
    return frame


def _objective(name) -> tuple[tuple, tuple]:
    """An outcome name, or a mapping {name: weight} (a weighted sum), as (names, weights)."""

    if isinstance(name, str):
        return _check_names([name]), (1.0,)
    if not hasattr(name, "items"):
        raise TypeError("name: an outcome name or a mapping {name: weight} (jacobian() takes several)")
    names = _check_names(list(name))
    weights = tuple(float(name[n]) for n in names)
    if not all(math.isfinite(w) for w in weights):
        raise ConfigError(f"outcome: weights {dict(zip(names, weights))} are not all finite")
    return names, weights


def gradient(overrides: Sequence[str], name, wrt: Sequence[str], runs: int | None = None,
             seed: int | None = None) -> pd.DataFrame:
    """d ``name`` / d key for each key of ``wrt``: a DataFrame indexed by key with columns ``mean`` (over
    the runs + 1 runs) and ``sem`` (its standard error), in the outcome's units per the key's unit.

    ``name``: an outcome (:data:`OUTCOMES`), or a mapping {name: weight}, the objective
    sum_m weight_m outcome_m (e.g. {"arrival_time_surrogate": 1.0, "soft_min_robot_distance": -10.0}).
    ``wrt``: dynamic number keys (:func:`differentiable_keys`: ``liveness.zeta``, ``cbf.delta``,
    ``cbf.alpha0``, ``cbf.alpha1``, ``nominal.preferred_speed``, ``plant.mass``, ``mc.init_noise``, ...);
    a static, unknown or non-number key raises :class:`~lpjax.config.schema.ConfigError` naming it and what is
    allowed. One ``jax.grad`` through the gradient mode's rollout (module docstring) gives every key's
    derivative at once. ``attrs``: ``per_run`` (a row per run, a column per key), ``values`` (the
    outcome or objective per run, as :func:`outcome`), ``seconds`` (the program's wall time,
    compilation included on its first call).
    """
    names, weights = _objective(name)
    setup = _one_point(overrides, runs, seed)
    keys = _check_wrt(wrt, setup.cfg)
    values, jac, seconds = _evaluate([setup], names, keys, weights)
    per_run = pd.DataFrame(jac[:, 0], columns=pd.Index(list(keys), name="key"), index=pd.Index(setup.run, name="run"))
    frame = _summary(per_run)
    frame.index.name = "key"
    frame.attrs.update(per_run=per_run, values=values[:, 0], seconds=seconds)
    return frame


def finite_difference(overrides: Sequence[str], names: Sequence[str] | None, wrt: Sequence[str],
                      runs: int | None = None, seed: int | None = None, step: float = 1e-6) -> pd.DataFrame:
    """Central difference quotients (f(x + h) - f(x - h)) / (2 h) of the outcomes, h = ``step`` times
    max(|x|, 1e-2) for each key's value x: the same outcomes as :func:`outcomes` of the overrides with
    ``key=x+h`` and ``key=x-h`` appended (composed as the command line would, interpolations such as
    liveness.thresh from liveness.zeta following), every shifted point's runs in one batched program.
    A DataFrame like :func:`jacobian`'s ``attrs["per_run"]`` (a row per run, columns (outcome, key));
    ``attrs``: ``steps`` (h per key), ``seconds``."""
    from omegaconf import OmegaConf

    if names is not None:
        names = _check_names(names)
    full = _full_overrides(overrides, runs, seed)
    setup = _compose([full])[0]
    names = _names_for(setup, names)
    keys = _check_wrt(wrt, setup.cfg)
    steps, shifted = {}, []
    for key in keys:
        value = float(OmegaConf.select(setup.cfg, key))
        steps[key] = step * max(abs(value), 1e-2)
        shifted += [full + [f"{key}={value + steps[key]!r}"], full + [f"{key}={value - steps[key]!r}"]]
    points = _compose(shifted)
    values, _, seconds = _evaluate(points, names)
    n = len(setup.run)
    values = values.reshape(len(keys), 2, n, len(names))
    quotient = np.stack([(values[i, 0] - values[i, 1]) / (2 * steps[key]) for i, key in enumerate(keys)], axis=-1)
    frame = _per_run_frame(setup, names, keys, quotient)
    frame.attrs.update(steps=steps, seconds=seconds)
    return frame
