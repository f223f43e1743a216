"""Gradient-based tuning of LivePoint's parameters: Adam (optax) on a smooth objective of the rollout.

The objective of a parameter vector x (the values of ``keys``) over a batch of perturbed runs r
(:func:`lpjax.sensitivity.jacobian`'s runs: run 0 the nominal, ``runs`` jittered ones, fixed seeds):

    L(x) = mean_r [ T_r(x) + weight * ( relu(robot_margin - D_r(x))^2 + relu(obstacle_margin - C_r(x))^2 ) ]

with T_r the slower robot's ``arrival_time_surrogate`` [s], D_r the ``soft_min_robot_distance`` [m]
and C_r the ``soft_min_obstacle_clearance`` [m] (docs/sensitivity.md); ``weight`` [s/m^2]. Its
gradient is the chain rule on the host over the per-run Jacobian of the three outcomes (one reverse
pass per outcome through the rollout, every key at once: :func:`objective`).

Adam runs in normalized coordinates u = (x - low) / (high - low) in [0, 1]^K (so one learning rate
suits keys of different scales: ``cbf.delta`` ~0.1 m, ``cbf.alpha0`` ~4 1/s^2), and after every step
u is clipped to [0, 1]: every iterate lies in the box, and the box lies within the schema's allowed
range of each key (:func:`check_bounds`). Every step reuses one compiled program (the keys are
dynamic).

- :func:`check_bounds` -- the box, checked;
- :func:`objective` -- L and dL/dx from outcomes and their per-run Jacobian (pure numpy);
- :func:`tune` -- the loop; returns a :class:`Tuning` (the history, the best point).

Note: while ``liveness.thresh`` is not set in the overrides it follows ``liveness.zeta``
(pi/4 - atan(1/zeta), the paper's interpolation), and the derivative in ``liveness.zeta`` includes
that.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Mapping, Sequence

import numpy as np
import pandas as pd

from lpjax.config.compose import override_key
from lpjax.api import override_value
from lpjax.config.schema import ConfigError, KEYS, check_box
from lpjax.studies import sensitivity
from lpjax.studies.sensitivity import differentiable_keys

#: The keys tuned by default and their box (key -> (low, high), key units).
DEFAULT_BOUNDS: dict[str, tuple[float, float]] = {
    "liveness.zeta": (1.0, 6.0),  # [1]
    "cbf.delta": (0.05, 0.2),  # [m]
    "cbf.alpha0": (0.5, 16.0),  # [1/s^2]
    "cbf.alpha1": (0.5, 16.0),  # [1/s]
}

#: The outcomes the objective reads, in this order.
OUTCOMES = ("arrival_time_surrogate", "soft_min_robot_distance", "soft_min_obstacle_clearance")


def check_bounds(bounds: Mapping[str, Sequence[float]]) -> dict[str, tuple[float, float]]:
    """The box (key -> (low, high)) checked: each key one :func:`lpjax.sensitivity.gradient` can
    differentiate (a dynamic number key), low < high, both allowed values of the key. Raises
    :class:`~lpjax.config.schema.ConfigError` with one line naming the key, the value and what is allowed."""

    allowed = [k for k in differentiable_keys() if KEYS[k].kind == "float" and k != "mc.init_noise"]

    def refusal(key: str) -> str:
        what = "not a config key" if key not in KEYS else "not a tunable key (a dynamic number key of the controller)"
        return f"{key!r} is {what}; tunable: {', '.join(allowed)}"

    return check_box(bounds, allowed, "tuning", refusal)


def objective(values: np.ndarray, jacobian: np.ndarray, weight: float, robot_margin: float,
              obstacle_margin: float) -> tuple[float, np.ndarray, dict]:
    """L and dL/dx (module docstring) from per-run outcomes and their Jacobian.

    ``values``: (R, 3) -- per run, :data:`OUTCOMES` in order ([s], [m], [m]); ``jacobian``: (R, 3, K)
    -- d outcome / d key per run (outcome units per key unit). ``weight`` [s/m^2], margins [m].
    Returns (L [s], dL/dx (K,) [s per key unit], parts: the mean time [s] and mean penalty [s])."""
    values = np.asarray(values, float)
    jacobian = np.asarray(jacobian, float)
    time, robot, obstacle = values[:, 0], values[:, 1], values[:, 2]
    short_robot = np.maximum(robot_margin - robot, 0.0)
    short_obstacle = np.maximum(obstacle_margin - obstacle, 0.0)
    penalty = weight * (short_robot ** 2 + short_obstacle ** 2)
    loss = float(np.mean(time + penalty))
    # d/dx per run: dT - 2 w relu(m - D) dD - 2 w relu(m_o - C) dC
    per_run = jacobian[:, 0] - 2 * weight * (short_robot[:, None] * jacobian[:, 1]
                                             + short_obstacle[:, None] * jacobian[:, 2])
    return loss, per_run.mean(axis=0), {"time": float(np.mean(time)), "penalty": float(np.mean(penalty))}


def simulated(overrides: Sequence[str], keys: Sequence[str], runs: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """:data:`OUTCOMES` per run, (R, 3) [s, m, m], and their Jacobian in ``keys``, (R, 3, K), by
    :func:`lpjax.sensitivity.jacobian` (R = runs + 1; one reverse pass per outcome)."""

    jac = sensitivity.jacobian(list(overrides), list(OUTCOMES), list(keys), runs=runs, seed=seed)
    per_run = jac.attrs["per_run"]
    values = jac.attrs["values"][list(OUTCOMES)].to_numpy(float)
    jacobian = np.stack([per_run[name][list(keys)].to_numpy(float) for name in OUTCOMES], axis=1)
    return values, jacobian


def defaults(base: Sequence[str], keys: Sequence[str]) -> dict:
    """Each key's value in the config ``base`` composes to (key -> float, key units)."""
    from omegaconf import OmegaConf

    setup = sensitivity._one_point(list(base), None, None)
    return {k: float(OmegaConf.select(setup.cfg, k)) for k in keys}


def point_overrides(values: Mapping[str, float]) -> list[str]:
    """``key=value`` overrides of a parameter point, formatted as :func:`tune` passes them (a call with
    the same keys set reuses tune's compiled program: JAX's persistent cache keys on the inputs' types)."""

    return [f"{k}={override_value(float(v))}" for k, v in values.items()]


@dataclasses.dataclass(frozen=True)
class Tuning:
    """What :func:`tune` did: ``history`` (a row per evaluated iterate: ``step``, ``loss`` [s], ``time``
    [s], ``penalty`` [s], the mean soft minima ``robot_distance`` and ``obstacle_clearance`` [m], each
    key's value and its gradient ``d_<key>``), ``best`` (key -> value of the lowest loss seen),
    ``initial`` (key -> starting value), ``bounds``, ``seconds`` (wall time)."""

    history: pd.DataFrame
    best: dict
    initial: dict
    bounds: dict
    seconds: float

    def overrides(self, which: str = "best") -> list[str]:
        """``key=value`` overrides of the best (or initial) values, for :func:`lpjax.run`."""
        return point_overrides(self.best if which == "best" else self.initial)


def tune(base: Sequence[str], bounds: Mapping[str, Sequence[float]] | None = None, *, initial: Mapping | None = None,
         runs: int = 15, seed: int = 0, iterations: int = 20, learning_rate: float = 0.05, weight: float = 100.0,
         robot_margin: float = 0.22, obstacle_margin: float = 0.12, callback=None, evaluate=None) -> Tuning:
    """Adam (optax) over the keys of ``bounds`` (default :data:`DEFAULT_BOUNDS`) minimising
    :func:`objective` over the runs of ``base`` (the command line's overrides, no sweep; ``runs`` + 1
    runs, mc.seed ``seed``, the same runs at every step).

    ``initial``: starting values (default: the config's own, from ``base``), each inside its box.
    ``iterations``: Adam steps (``iterations`` + 1 objective evaluations). ``learning_rate``: Adam's,
    in the normalized coordinates (fractions of each box's width per step). ``weight`` [s/m^2],
    ``robot_margin`` and ``obstacle_margin`` [m]: the penalty. ``callback(row)``: called with each
    history row (a dict). ``evaluate(overrides, keys) -> (values (R, 3), jacobian (R, 3, K))``: the
    outcomes and their Jacobian at the overrides (default: :func:`simulated`; a test passes an
    analytic one). Raises :class:`~lpjax.config.schema.ConfigError` (one line) for a bad key, bound
    or starting value."""
    import time as clock

    import optax

    bounds = check_bounds(DEFAULT_BOUNDS if bounds is None else bounds)
    keys = list(bounds)
    if evaluate is None:
        def evaluate(overrides, keys):
            return simulated(overrides, keys, runs, seed)
    for name, value, allowed in (("iterations", iterations, "an integer >= 0"), ("runs", runs, "an integer >= 1")):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < (0 if name == "iterations" else 1):
            raise ConfigError(f"tuning: {name}={value!r}; must be {allowed}")
    for name, value in (("learning_rate", learning_rate), ("weight", weight), ("robot_margin", robot_margin),
                        ("obstacle_margin", obstacle_margin)):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
            raise ConfigError(f"tuning: {name}={value!r}; must be a finite number >= 0")
    base = list(base)
    for key in keys:
        if any(override_key(o) == key for o in base):
            raise ConfigError(f"tuning: {key} is set in base; give its starting value as initial={{'{key}': ...}}")
    if initial is None:
        initial = defaults(base, keys)
    else:
        unknown = [k for k in initial if k not in bounds]
        if unknown:
            raise ConfigError(f"tuning: initial value for {unknown[0]!r}, which is not tuned; tuned: {', '.join(keys)}")
        initial = {k: float(initial.get(k)) if k in initial else None for k in keys}
        if any(v is None for v in initial.values()):
            config_values = defaults(base, keys)
            initial = {k: config_values[k] if v is None else v for k, v in initial.items()}
    for k, v in initial.items():
        low, high = bounds[k]
        if not low <= v <= high:
            raise ConfigError(f"tuning: {k}={v:g} to start from; must lie in its box [{low:g}, {high:g}]")
    low = np.array([bounds[k][0] for k in keys])
    width = np.array([bounds[k][1] - bounds[k][0] for k in keys])
    u = (np.array([initial[k] for k in keys]) - low) / width

    optimizer = optax.adam(learning_rate)
    # the optimizer's state is made after the first evaluation: that call sets JAX's runtime up as a
    # sweep does (devices, compile cache: lpjax.engine.runtime), which must come before JAX first runs, so
    # that the compiled programs are the ones other processes cache
    state = None
    rows, started = [], clock.perf_counter()
    for step in range(iterations + 1):
        x = low + width * u
        overrides = base + point_overrides(dict(zip(keys, x)))
        values, jacobian = evaluate(overrides, keys)
        loss, grad, parts = objective(values, jacobian, weight, robot_margin, obstacle_margin)
        row = {"step": step, "loss": loss, **parts, "robot_distance": float(values[:, 1].mean()),
               "obstacle_clearance": float(values[:, 2].mean()), **dict(zip(keys, map(float, x))),
               **{f"d_{k}": float(g) for k, g in zip(keys, grad)}}
        rows.append(row)
        if callback is not None:
            callback(row)
        if step == iterations:
            break
        if not np.all(np.isfinite(grad)):
            raise FloatingPointError(f"tuning: non-finite gradient at step {step}: {dict(zip(keys, grad))}")
        if state is None:
            state = optimizer.init(u)
        updates, state = optimizer.update(grad * width, state, u)  # dL/du = dL/dx * width
        u = np.clip(np.asarray(optax.apply_updates(u, updates)), 0.0, 1.0)
    history = pd.DataFrame(rows)
    best_row = history.loc[history["loss"].idxmin()]
    best = {k: float(best_row[k]) for k in keys}
    return Tuning(history, best, dict(initial), dict(bounds), clock.perf_counter() - started)
