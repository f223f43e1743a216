"""The Python API: sweeps from notebooks and scripts, run as ``python -m lpjax.sweep`` runs them.

- :func:`run` -- the command line's overrides (bare-comma sweeps included: a Cartesian grid);
- :func:`run_points` -- an arbitrary set of points (a DataFrame: a column per dotted config key, a
  row per point), not only a grid;

both returning :class:`Results`: the per-run rows (``runs.parquet``'s frame), the per-point summary
(``summary.csv``'s), the recorded trajectories as labelled arrays (:class:`Records`), the points and
their resolved configs.

Both go through the sweep's own functions (:func:`lpjax.sweep.executor`): the overrides are composed
and validated by :mod:`lpjax.config.compose` and :mod:`lpjax.config.schema` exactly as on the command line (a bad
value raises :class:`~lpjax.config.schema.ConfigError` whose message is the line the command prints after
``lpjax.sweep: error:``), grid points are grouped by static signature (each group one compiled
program, :func:`lpjax.sweep.executor.plan_groups`), runs are seeded, chunked and padded the same way, and
the rows are those the command writes, bit for bit. Nothing is written to disk unless ``out_dir``
is given; then the command's files are written there (and a rerun resumes, as the command does).

Precision is the command's: JAX's ``jax_enable_x64`` is off while a float32 sweep runs and on for
``sim.dtype=float64`` (as ``python -m lpjax.sweep`` starts), whatever this process had set; it is
restored afterwards. As the command does, the first call also sets JAX's device count (when JAX has
not started yet) and its persistent compile cache (``mc.devices``, ``mc.compile_cache``,
:mod:`lpjax.engine.runtime`).
"""

from __future__ import annotations

import contextlib
import re
from typing import Sequence

import numpy as np
import pandas as pd

from lpjax.sweep.results import Records, Results  # noqa: F401 (the API's types, re-exported)
from lpjax.config.compose import GridPoint, expand_overrides
from lpjax.config.schema import ConfigError
from lpjax.sweep import executor as sweep
from lpjax.sweep.executor import make_results

#: Keys a column of :func:`run_points`' ``points`` may not be, and why.
NOT_PER_POINT = {
    "mc.runs": "the runs per point are run_points' runs argument",
    "mc.shard": "a shard is one value per process (give it in base)",
    "mc.devices": "one value per process (give it in base)",
    "mc.compile_cache": "one value per process (give it in base)",
    "record": "the recorded runs are run_points' record argument",
}

_PLAIN = re.compile(r"[A-Za-z_][A-Za-z0-9_\-./]*\Z")


def override_value(value) -> str:
    """A Python value as the override grammar writes it: None -> null, booleans -> true/false,
    integers and floats (numpy's too) as Python prints them (floats round-trip exactly; inf, nan),
    strings as they are when plain (else quoted), lists and dicts element by element."""
    if value is None:
        return "null"
    if isinstance(value, (bool, np.bool_)):
        return "true" if value else "false"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    if isinstance(value, str):
        if _PLAIN.match(value):
            return value
        return "'" + value.replace("\\", "\\\\").replace("'", "\\'") + "'"
    if isinstance(value, (list, tuple, range, np.ndarray)):
        return "[" + ",".join(override_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ",".join(f"{k}:{override_value(v)}" for k, v in value.items()) + "}"
    raise TypeError(f"{value!r}: not a value an override can hold (numbers, strings, booleans, None, lists, dicts)")


def _set_keys(overrides: list[str]) -> set[str]:
    """The keys (or groups) the overrides set."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    return {override.key_or_group for override in OverridesParser.create().parse_overrides(overrides)}


def _argument_overrides(overrides: list[str], runs, seed, record) -> list[str]:
    """``runs``, ``seed`` and ``record`` as the overrides mc.runs=, mc.seed=, record= (validated with
    the others, with the same messages); each may be given once, as an argument or an override."""

    given = _set_keys(overrides)
    extra = []
    for key, name, value in (("mc.runs", "runs", runs), ("mc.seed", "seed", seed), ("record", "record", record)):
        if value is None:
            continue
        if key in given:
            raise ConfigError(f"{key}: given twice, as an override and as {name}={value!r}; give one of them")
        extra.append(f"{key}={override_value(value)}")
    return extra


def _check_list(name: str, overrides) -> list[str]:
    if isinstance(overrides, str) or not all(isinstance(o, str) for o in overrides):
        raise TypeError(f"{name}: a list of override strings, e.g. ['scenario=intersection', 'cbf.delta=0.08,0.1']")
    return list(overrides)


@contextlib.contextmanager
def x64(on: bool):
    """JAX's x64 set to ``on`` for the duration; the process's setting is restored afterwards."""
    import jax

    before = bool(jax.config.jax_enable_x64)
    jax.config.update("jax_enable_x64", on)
    try:
        yield
    finally:
        jax.config.update("jax_enable_x64", before)


def cli_precision():
    """JAX's x64 switched off for the duration, as a fresh ``python -m lpjax.sweep`` starts (the
    sweep turns it on for sim.dtype=float64); the process's setting is restored afterwards."""
    return x64(False)


def _execute(points, out_dir, progress: bool, command: str) -> Results:

    with cli_precision():
        result = sweep.execute(points, output_dir=None if out_dir is None else str(out_dir), quiet=not progress,
                               write=out_dir is not None, command=command)
    return _results(result)


def _results(result: dict) -> Results:

    return make_results(result["runs"], result["summary"], result["records"], result["configs"], result["grid_keys"],
                        result["meta"], result["output_dir"])


def run(overrides: Sequence[str], runs: int | None = None, seed: int | None = None, record=None, *,
        out_dir: str | None = None, progress: bool = False) -> Results:
    """Run a sweep as ``python -m lpjax.sweep OVERRIDES...`` does; return its :class:`Results`.

    ``overrides``: the command line's strings (``key=value``, ``group=option``, bare-comma sweeps
    ``key=a,b``, ``range()``, ``choice()``: several swept keys form a Cartesian grid of points).
    ``runs``: what ``mc.runs`` means -- the perturbed runs per grid point; run 0, the nominal run
    (unjittered starts), is added, so ``runs=N`` gives N + 1 runs per point (None: the overrides'
    or the default mc.runs=255). ``seed``: ``mc.seed`` (None: the overrides' or 0); run i of a seed is
    the same run whatever ``runs`` is. ``record``: ``record=`` -- run indices (e.g. ``[0, 1]``) whose
    trajectories are kept, in :attr:`Results.records`. Each of ``runs``, ``seed``, ``record`` is
    given once: as the argument or as an override. ``out_dir``: write the command's files there
    (runs.parquet, summary.csv, config.yaml, meta.json, trajectories.npz/png; a rerun resumes);
    None: nothing is written. ``progress``: show the command's progress bar (on stderr).

    Raises :class:`~lpjax.config.schema.ConfigError` (or its subclass :class:`~lpjax.sweep.store.StoreError`)
    with the command's one-line message on a bad value, before anything compiles.
    """

    overrides = _check_list("overrides", overrides)
    expand_overrides(overrides)  # the grammar's errors first, as on the command line
    full = overrides + _argument_overrides(overrides, runs, seed, record)
    _, points = expand_overrides(full)
    command = f"lpjax.run({overrides!r}, runs={runs!r}, seed={seed!r}, record={record!r})"
    return _execute(points, out_dir, progress, command)


def run_points(base: Sequence[str], points: pd.DataFrame, runs: int, seed: int | None = None, record=None, *,
               out_dir: str | None = None, progress: bool = False) -> Results:
    """Run an arbitrary set of points: ``base`` overrides, then each row of ``points``.

    ``points``: a DataFrame, each column a dotted config key (``cbf.delta``, ``liveness.zeta``, or a
    group such as ``scenario``), each row one point (any set of rows, not only a grid; row i is grid
    point i of the results, its values as written by :func:`override_value` after ``base``, so a
    column overrides a key base sets). Points that differ only in dynamic keys
    (:data:`lpjax.config.schema.DYNAMIC_KEYS`) share one static signature and run through one compiled
    program; a column of a static key (``scenario``, ``sim.steps``, ...) is allowed: each distinct
    combination of its values is a static group compiled once, as in a sweep. ``runs``, ``seed``,
    ``record``, ``out_dir``, ``progress``: as :func:`run` (``runs=N``: N + 1 runs per point, run 0
    the nominal; the same seed gives every point the same runs' seeds). ``base`` holds no sweep
    (its values belong in ``points``).

    Raises :class:`~lpjax.config.schema.ConfigError`: a bad value with the command's message, or a column
    that cannot vary per point (:data:`NOT_PER_POINT`), a duplicated column, two equal rows, an
    empty frame.
    """

    base = _check_list("base", base)
    if not isinstance(points, pd.DataFrame):
        raise TypeError("points: a pandas DataFrame, a column per dotted config key, a row per point")
    fixed, grid = expand_overrides(base)
    if grid and grid[0].values:
        key = next(iter(grid[0].values))
        raise ConfigError(f"{key}: swept in run_points' base; give its values as a column of points")
    columns = list(points.columns)
    if not len(points) or not columns:
        raise ConfigError(f"points: {len(points)} rows x {len(columns)} columns; run_points needs at least one "
                          "row and one column (lpjax.run runs base alone)")
    if len(set(columns)) != len(columns):
        raise ConfigError(f"points: column {next(c for c in columns if columns.count(c) > 1)!r} appears twice")
    for column in columns:
        if not isinstance(column, str):
            raise ConfigError(f"points: column {column!r} is not a dotted config key")
        if column in NOT_PER_POINT:
            raise ConfigError(f"points: column {column} cannot vary per point ({NOT_PER_POINT[column]})")
        if column == "hydra" or column.startswith(("hydra.", "hydra/")):
            raise ConfigError(f"points: column {column} is Hydra's, not a config key of lpjax")
        if column == "mc.seed" and seed is not None:
            raise ConfigError(f"mc.seed: given twice, as a column of points and as seed={seed!r}; give one of them")
    fixed = fixed + _argument_overrides(fixed, runs, seed, record)
    texts = {column: [override_value(value) for value in points[column].tolist()] for column in columns}
    grid_points, seen = [], {}
    for i in range(len(points)):
        values = {column: texts[column][i] for column in columns}
        signature = tuple(values.items())
        if signature in seen:
            raise ConfigError(f"points: rows {seen[signature]} and {i} are the same point "
                              f"({', '.join(f'{k}={v}' for k, v in values.items())})")
        seen[signature] = i
        grid_points.append(GridPoint(fixed + [f"{k}={v}" for k, v in values.items()], values))
    command = (f"lpjax.run_points({base!r}, <{len(points)} points of {', '.join(columns)}>, runs={runs!r}, "
               f"seed={seed!r}, record={record!r})")
    return _execute(grid_points, out_dir, progress, command)
