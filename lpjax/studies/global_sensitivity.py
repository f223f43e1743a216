"""Global (variance-based) sensitivity of a sweep's outcomes: Sobol indices by Saltelli sampling.

The pieces, each a pure function (the notebook ``analysis/global_sensitivity.py`` chains them):

- :func:`check_bounds` -- a box of dynamic config keys, checked against the schema;
- :func:`problem` -- the box as SALib's problem dict;
- :func:`design` -- the Saltelli design (SALib's ``sobol.sample``): a DataFrame, a row per sample,
  a column per key, which :func:`lpjax.run_points` runs as one point per row (the keys are all
  dynamic, so the whole design of a scenario is one compiled program);
- :func:`point_outcomes` -- the per-run rows of :attr:`lpjax.Results.runs` reduced to one value per
  point and outcome (:data:`OUTPUTS`), in the design's row order;
- :func:`indices` -- SALib's ``sobol.analyze`` per outcome: first- and total-order indices with
  their bootstrap confidence intervals, as one table;
- :func:`sobol` -- all of it for one set of base overrides.

Shapes: a box of D keys and base sample size N gives N (D + 2) rows (first and total order only;
``second_order=True``: N (2 D + 2)). Units: the keys' own (``liveness.thresh`` [rad],
``liveness.zeta`` [1], ``cbf.delta`` [m], ``cbf.alpha0`` [1/s^2], ``cbf.alpha1`` [1/s],
``mc.init_noise`` [m]); the outcomes' as :data:`OUTPUTS` says. Indices are fractions of the
outcome's variance over the box (uniform, independent inputs), dimensionless.

Note: ``liveness.thresh`` in the box is set explicitly for every sample, so ``liveness.zeta`` then
acts only as the liveness speed ratio (the default interpolation thresh = pi/4 - atan(1/zeta) is
overridden).
"""

from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np
import pandas as pd

from lpjax.config.schema import ConfigError, DYNAMIC_KEYS, KEYS, check_box
import lpjax

#: The default box: the paper's six parameters around their defaults (key -> (low, high), key units).
DEFAULT_BOUNDS: dict[str, tuple[float, float]] = {
    "liveness.thresh": (0.05, 0.75),  # [rad]
    "liveness.zeta": (1.2, 4.0),  # [1]
    "cbf.delta": (0.08, 0.16),  # [m]
    "cbf.alpha0": (1.0, 8.0),  # [1/s^2]
    "cbf.alpha1": (1.0, 8.0),  # [1/s]
    "mc.init_noise": (0.0, 0.05),  # [m]
}

#: The per-point outcomes :func:`point_outcomes` computes: name -> description (units).
OUTPUTS: dict[str, str] = {
    "success_probability": "fraction of the point's runs whose status is success [1]",
    "slower_arrival_time": "mean over the point's runs of the slower robot's arrival time, a robot that did not "
                           "arrive counted at the time limit sim.steps * sim.control_dt [s]",
    "min_robot_distance": "mean over the point's runs of the run's minimum centre distance between robots [m]",
}


def check_bounds(bounds: Mapping[str, Sequence[float]]) -> dict[str, tuple[float, float]]:
    """``bounds`` (key -> (low, high)) checked: each key a dynamic number key of the schema, low < high,
    both finite and allowed values of the key. Returns a plain dict of float pairs, in the given order.
    Raises :class:`~lpjax.config.schema.ConfigError` with one line naming the key, the value and what is allowed."""

    allowed = sorted(k for k in DYNAMIC_KEYS if KEYS[k].kind == "float")

    def refusal(key: str) -> str:
        if key not in KEYS:
            return f"{key!r} is not a config key; a box takes the dynamic number keys: {', '.join(allowed)}"
        return (f"{key} is not a dynamic number key (it would compile a program per sample or is not a number); "
                f"a box takes: {', '.join(allowed)}")

    return check_box(bounds, allowed, "bounds", refusal)


def problem(bounds: Mapping[str, Sequence[float]]) -> dict:
    """SALib's problem dict for a box {name: (low, high)} (any names: no schema check here):
    ``num_vars``, ``names``, ``bounds`` (a list of [low, high])."""
    names = list(bounds)
    return {"num_vars": len(names), "names": names, "bounds": [[float(a), float(b)] for a, b in bounds.values()]}


def _check_base_size(n: int) -> int:

    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 2 or (int(n) & (int(n) - 1)):
        raise ConfigError(f"n={n!r}: the base sample size must be a power of 2 >= 2 (Sobol' sequences are "
                          "balanced at powers of 2)")
    return int(n)


def design(bounds: Mapping[str, Sequence[float]], n: int, seed: int = 0, second_order: bool = False) -> pd.DataFrame:
    """The Saltelli design over the box (SALib ``sample.sobol.sample``, scrambled Sobol' sequence):
    a DataFrame of shape (n (D + 2), D) -- n (2 D + 2) with ``second_order`` -- a column per name, in
    the box's units, rows in SALib's order (what :func:`indices` expects). ``n``: base sample size, a
    power of 2. ``seed``: the scrambling's seed."""
    from SALib.sample import sobol as sobol_sample

    n = _check_base_size(n)
    spec = problem(bounds)
    rows = sobol_sample.sample(spec, n, calc_second_order=second_order, scramble=True, seed=seed)
    frame = pd.DataFrame(rows, columns=spec["names"])
    frame.index.name = "point"
    return frame


def point_outcomes(runs: pd.DataFrame, steps: int, control_dt: float, num_robots: int | None = None) -> pd.DataFrame:
    """One value per point and outcome (:data:`OUTPUTS`) from per-run rows (:attr:`lpjax.Results.runs`:
    columns ``point``, ``status``, ``arrival_time_<i>`` [s], ``min_robot_distance`` [m]).

    ``steps`` and ``control_dt`` [s]: the time limit steps * control_dt at which a robot that did not
    arrive is counted. ``num_robots``: robots per run (default: the ``arrival_time_<i>`` columns).
    Returns a DataFrame indexed by ``point`` (ascending: the design's row order) with a column per
    outcome, float64; shape (points, 3)."""

    missing = [c for c in ("point", "status", "min_robot_distance") if c not in runs]
    if missing:
        raise ConfigError(f"runs: columns {missing} missing; expected lpjax.Results.runs")
    if num_robots is None:
        num_robots = sum(1 for c in runs.columns if c.startswith("arrival_time_"))
    if num_robots < 1:
        raise ConfigError("runs: no arrival_time_<i> columns; expected lpjax.Results.runs")
    limit = float(steps) * float(control_dt)
    arrivals = np.stack([runs[f"arrival_time_{i}"].to_numpy(float) for i in range(num_robots)], axis=1)
    slower = np.where(np.isfinite(arrivals), arrivals, limit).max(axis=1)
    distance = runs["min_robot_distance"].to_numpy(float)
    per_run = pd.DataFrame({
        "point": runs["point"].to_numpy(),
        "success_probability": (runs["status"].to_numpy() == "success").astype(float),
        "slower_arrival_time": slower,
        "min_robot_distance": np.where(np.isfinite(distance), distance, np.nan),
    })
    return per_run.groupby("point", sort=True).mean()


def indices(bounds: Mapping[str, Sequence[float]], outputs: pd.DataFrame | np.ndarray, *, second_order: bool = False,
            num_resamples: int = 1000, conf_level: float = 0.95, seed: int = 0) -> pd.DataFrame:
    """Sobol first-order (``S1``) and total-order (``ST``) indices with the half-widths of their
    bootstrap confidence intervals (``S1_conf``, ``ST_conf``, at ``conf_level``) by SALib
    ``analyze.sobol.analyze``, for each output column.

    ``outputs``: shape (n (D + 2),) or (n (D + 2), M), rows in :func:`design`'s order (a DataFrame's
    columns name the outputs). Returns a DataFrame indexed by (output, key), columns ``S1``,
    ``S1_conf``, ``ST``, ``ST_conf``, ``variance`` (the output's variance over the rows; indices are
    NaN where it is 0: a constant output has no variance to apportion)."""
    from SALib.analyze import sobol as sobol_analyze

    spec = problem(bounds)
    d = spec["num_vars"]
    frame = outputs if isinstance(outputs, pd.DataFrame) else pd.DataFrame(
        np.asarray(outputs, float).reshape(len(outputs), -1))
    per_base = 2 * d + 2 if second_order else d + 2
    if len(frame) % per_base or len(frame) == 0:
        raise ConfigError(f"outputs: {len(frame)} rows; a design over {d} keys has a multiple of {per_base} rows")
    rows = []
    for column in frame.columns:
        y = frame[column].to_numpy(float)
        if not np.all(np.isfinite(y)):
            raise ConfigError(f"outputs: column {column!r} has {int((~np.isfinite(y)).sum())} non-finite values")
        variance = float(np.var(y))
        if variance == 0.0:
            result = {name: np.full(d, np.nan) for name in ("S1", "S1_conf", "ST", "ST_conf")}
        else:
            result = sobol_analyze.analyze(spec, y, calc_second_order=second_order, num_resamples=num_resamples,
                                           conf_level=conf_level, print_to_console=False, seed=seed)
        for i, key in enumerate(spec["names"]):
            rows.append({"output": column, "key": key, "S1": float(result["S1"][i]),
                         "S1_conf": float(result["S1_conf"][i]), "ST": float(result["ST"][i]),
                         "ST_conf": float(result["ST_conf"][i]), "variance": variance})
    return pd.DataFrame(rows).set_index(["output", "key"])


def sobol(base: Sequence[str], bounds: Mapping[str, Sequence[float]] | None = None, n: int = 64, runs: int = 15,
          seed: int = 0, design_seed: int = 0, num_resamples: int = 1000) -> dict:
    """Sobol indices of :data:`OUTPUTS` over a box of dynamic keys for one set of base overrides
    (``scenario=...``, ``fidelity=...``, ``sim.steps=...``; no sweep): the design (:func:`design`,
    ``n`` a power of 2, scrambled with ``design_seed``) run by :func:`lpjax.run_points` with
    ``runs`` (+ 1 nominal) runs per point and ``seed`` (mc.seed), reduced by :func:`point_outcomes`
    and analysed by :func:`indices`.

    Returns a dict: ``design`` (rows, keys), ``outputs`` (rows, 3), ``indices`` (as :func:`indices`),
    ``results`` (the :class:`lpjax.Results`), ``seconds`` (wall time of the run)."""
    import time

    bounds = check_bounds(DEFAULT_BOUNDS if bounds is None else bounds)
    rows = design(bounds, n, design_seed)
    started = time.perf_counter()
    results = lpjax.run_points(list(base), rows, runs=runs, seed=seed)
    seconds = time.perf_counter() - started
    cfg = results.config[0]
    outputs = point_outcomes(results.runs, int(cfg["sim"]["steps"]), float(cfg["sim"]["control_dt"]),
                             len(cfg["scenario"]["starts"]))
    table = indices(bounds, outputs, num_resamples=num_resamples, seed=design_seed)
    return {"design": rows, "outputs": outputs, "indices": table, "results": results, "seconds": seconds}
