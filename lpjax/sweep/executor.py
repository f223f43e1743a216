"""A sweep's work: plan its grid points into static groups, compute each group chunk by chunk through
the engine (:mod:`lpjax.engine.batching`), store the chunks (:mod:`lpjax.sweep.store`), tabulate
(:mod:`lpjax.sweep.results`), write the run directory and report (:mod:`lpjax.sweep.report`).

:func:`execute` is the whole sweep for a list of grid points (the API's and the command's);
``python -m lpjax.sweep`` is :mod:`lpjax.sweep.command`, which calls it.
"""

from __future__ import annotations

import dataclasses
import os
import socket
import sys
import time
from typing import Any

import numpy as np

from lpjax.engine import runtime
from lpjax.config.compose import GridPoint, check_overrides, compose_points, expand_overrides  # noqa: F401 (re-exported)
from lpjax.config.schema import ConfigError, parse_shard
from lpjax.engine.runtime import configure_from_config
from lpjax.sweep.store import ChunkStore, FORMAT, MemoryStore, StoreError, atomic_write, file_sha256, fingerprints
from lpjax.sweep.store import write_json
from lpjax.version import __version__
from lpjax.engine import batching
from lpjax.figures.plots import plot_trajectories, save_records, write_figures
from lpjax.scenarios.scene import initial_positions, run_seed
from lpjax.sim.from_config import DYNAMIC_KEYS, check_host_maps, run_inputs_from_config, scenario_from_config
from lpjax.sim.from_config import sim_config_from_config, sim_params_from_config
from lpjax.sweep import report as report_lib
from lpjax.sweep.keys import derived_columns, group_signature
from lpjax.sweep.report import summary_table, sweep_report
from lpjax.sweep.results import IDENTITY_COLUMNS, Results, records_from_sweep, run_rows, summarize


def static_signature(point: GridPoint) -> tuple:

    return tuple(sorted((k, v) for k, v in point.values.items() if k not in DYNAMIC_KEYS))


def grid_value(cfg, key: str) -> Any:
    """The value that ran for swept ``key``: the group choice name or the resolved leaf."""
    from omegaconf import OmegaConf

    value = OmegaConf.select(cfg, key)
    if OmegaConf.is_config(value):
        name = value.get("name")
        return name if name is not None else OmegaConf.to_yaml(value)
    return value


@dataclasses.dataclass
class GroupPlan:
    """The runs of one static group, flattened: point-major, run index ascending within a point.

    ``members``: [(point index, cfg)]; ``point``, ``run``, ``seed`` (uint32), ``noise``,
    ``nominal``: one entry per run; ``chunk``: runs per compiled chunk; ``blocks``: the
    (start, stop) of each chunk file over the flattened runs.
    """

    index: int
    members: list
    point: np.ndarray
    run: np.ndarray
    seed: np.ndarray
    noise: np.ndarray
    nominal: np.ndarray
    chunk: int
    blocks: list

    def block_name(self, start: int) -> str:
        return f"g{self.index:03d}-{start:08d}"


def plan_groups(points: list[GridPoint], configs) -> list[GroupPlan]:
    """Group grid points by static signature (:func:`lpjax.sweep.keys.group_signature`: the swept static
    keys and the resolved derived ``sim.steps``); a shard ``i/n`` keeps the runs with index % n == i."""

    by_signature: dict[tuple, list] = {}
    for index, (point, (cfg, _)) in enumerate(zip(points, configs)):
        by_signature.setdefault(group_signature(point, cfg), []).append((index, cfg))
    plans = []
    for g, members in enumerate(by_signature.values()):
        point_ids, runs, seeds, noises = [], [], [], []
        for index, cfg in members:
            shard, shards = parse_shard(cfg.mc.shard)
            mine = np.arange(int(cfg.mc.runs) + 1)
            mine = mine[mine % shards == shard]
            point_ids.append(np.full(len(mine), index))
            runs.append(mine)
            seeds.append([run_seed(cfg.mc.seed, int(r)) for r in mine])
            noises.append(np.full(len(mine), float(cfg.mc.init_noise)))
        run = np.concatenate(runs)
        total = len(run)
        chunk = max(1, min(int(members[0][1].mc.chunk), total))
        blocks = [(start, min(start + chunk, total)) for start in range(0, total, chunk)]
        plans.append(GroupPlan(g, members, np.concatenate(point_ids), run, np.asarray(np.concatenate(seeds), np.uint32),
                               np.concatenate(noises), run == 0, chunk, blocks))
    return plans


_START_POSITIONS = None


def start_positions(scenario, seeds: np.ndarray, noises: np.ndarray, nominal: np.ndarray) -> np.ndarray:
    """Each run's initial positions (B, k, 3) [m]: :func:`lpjax.scenarios.scene.initial_positions` with the
    inputs and dtype ``batching.simulate_chunk`` gives it (the run's seed, its jitter std, nominal)."""
    global _START_POSITIONS
    import jax

    if _START_POSITIONS is None:
        _START_POSITIONS = jax.jit(jax.vmap(
            lambda starts, seed, noise, is_nominal: initial_positions(starts, seed, noise.astype(starts.dtype),
                                                                      is_nominal),
            in_axes=(None, 0, 0, 0)))
    return np.asarray(_START_POSITIONS(scenario.starts, seeds, noises, nominal))


def start_columns(positions: np.ndarray) -> dict:
    """``start_x_<i>``, ``start_y_<i>``, ``start_z_<i>`` (float64) from positions (B, k, 3)."""
    return {f"start_{axis}_{i}": positions[:, i, a].astype(np.float64)
            for i in range(positions.shape[1]) for a, axis in enumerate("xyz")}


def chunk_frame(plan: GroupPlan, start: int, stop: int, metrics, control_dt, grid_keys, configs, positions):
    """The per-run rows of runs [start, stop) of a group; ``positions`` (stop - start, k, 3): their
    initial positions; ``grid_keys``: the swept keys, then the derived keys that followed their inputs
    (:attr:`SweepSetup.columns`), each a column of the value that ran."""
    import pandas as pd

    point = plan.point[start:stop]
    rows = run_rows(metrics, control_dt)
    # what ran, named in every table (scenario, controller, fidelity), then the other swept keys
    names = {key: [grid_value(configs[p][0], key) for p in point] for key in IDENTITY_COLUMNS}
    grid = pd.DataFrame({**names, **{key: [grid_value(configs[p][0], key) for p in point]
                                     for key in grid_keys if key not in IDENTITY_COLUMNS}})
    meta = pd.DataFrame({"point": point.astype(np.int64), "run": plan.run[start:stop].astype(np.int64),
                         "seed": plan.seed[start:stop].astype(np.int64), "nominal": plan.nominal[start:stop],
                         **start_columns(positions)})
    return pd.concat([grid, meta, rows], axis=1)


_compile_intervals: list[tuple[float, float]] = []
_cache_hits = [0, 0]  # persistent compile cache: hits, requests
_listening = [False]


def _on_duration(event: str, duration: float, **_) -> None:
    if event in runtime.COMPILE_EVENTS:
        end = time.perf_counter()
        _compile_intervals.append((end - duration, end))


def _on_event(event: str, **_) -> None:
    if event == "/jax/compilation_cache/cache_hits":
        _cache_hits[0] += 1
    elif event == "/jax/compilation_cache/compile_requests_use_cache":
        _cache_hits[1] += 1


def listen_to_compiles() -> None:
    """Register the compile-time listeners once per process (JAX's own timers)."""
    if not _listening[0]:
        import jax

        jax.monitoring.register_event_duration_secs_listener(_on_duration)
        jax.monitoring.register_event_listener(_on_event)
        _listening[0] = True


def compile_seconds(since: int) -> float:
    """Wall time covered by the compile intervals recorded after the first ``since`` (their union:
    per-device compilations in threads overlap)."""
    total, reach = 0.0, -float("inf")
    for begin, end in sorted(_compile_intervals[since:]):
        if end > reach:
            total += end - max(begin, reach)
            reach = end
    return total


def run_group(plan: GroupPlan, configs, grid_keys, store, progress):
    """Load the finished chunks of one group and compute the others through one compiled program.

    Returns (list of chunk frames in order, timing dict).
    """
    import jax

    # the simulator (JAX) only where a sweep computes: --help, --cfg and validation stay JAX-free

    frames = {}
    for start, stop in plan.blocks:
        frame = store.load(plan.block_name(start), stop - start)
        if frame is not None:
            frames[start] = frame
            progress(stop - start)
    missing = [(start, stop) for start, stop in plan.blocks if start not in frames]
    chunk_s = []
    listen_to_compiles()
    compiles_before, hits_before, requests_before = len(_compile_intervals), _cache_hits[0], _cache_hits[1]
    started = time.perf_counter()
    first = plan.members[0][1]
    run_inputs = None
    if missing:
        scenario = scenario_from_config(first)
        config = sim_config_from_config(first)
        run_inputs = run_inputs_from_config(first, scenario)
        counts = [int((plan.point == index).sum()) for index, _ in plan.members]
        stacked = batching.stack_params([sim_params_from_config(cfg) for _, cfg in plan.members], counts)
        stacked = jax.tree.map(np.asarray, stacked)  # host copies: cheap to index per block
        control_dt = stacked.sim.control_dt
        last = time.perf_counter()
        for start, stop in missing:
            # one block = one batch of exactly one chunk, padded to the full chunk (repeating its last
            # run) so that every block runs the same compiled program; how iterate_chunks splits a
            # chunk (e.g. over devices) stays its own business
            index = np.minimum(np.arange(start, start + plan.chunk), stop - 1)
            (_, _, (metrics, _)), = batching.iterate_chunks(
                plan.seed[index], plan.noise[index], plan.nominal[index], jax.tree.map(lambda x: x[index], stacked),
                scenario, config, plan.chunk, run_inputs=run_inputs)
            n = stop - start
            metrics = jax.tree.map(lambda x: x[:n], metrics)
            positions = start_positions(scenario, plan.seed[start:stop], plan.noise[start:stop],
                                        plan.nominal[start:stop])
            frame = chunk_frame(plan, start, stop, metrics, control_dt[start:stop], grid_keys, configs, positions)
            frames[start] = store.save(plan.block_name(start), frame)
            progress(n)
            now = time.perf_counter()
            chunk_s.append(now - last)
            last = now
    wall_s = time.perf_counter() - started
    # measured by JAX's own timers: tracing, lowering and compiling (or loading from the persistent
    # compile cache); the rest of the group's wall time is running (and writing its chunks)
    compile_s = compile_seconds(compiles_before)
    timing = {"wall_s": wall_s, "chunk_s": chunk_s, "compile_s": compile_s, "run_s": max(0.0, wall_s - compile_s),
              "compile_s_estimate": compile_s,  # older name of compile_s (it is measured now)
              "compile_cache_hits": _cache_hits[0] - hits_before,
              "compile_cache_requests": _cache_hits[1] - requests_before,
              "runs": len(plan.run), "chunk": plan.chunk, "steps": int(first.sim.steps),
              "robots": len(first.scenario.starts),
              "chunks_computed": len(missing), "chunks_reused": len(plan.blocks) - len(missing)}
    if run_inputs is not None:  # host-side planning (MPNet), outside the chunk's compute time
        timing["planning"] = dict(run_inputs.stats)
    return [frames[start] for start, _ in plan.blocks], timing


def record_runs(plan: GroupPlan, configs):
    """Re-run the runs listed in ``record`` (those of this shard) with trajectories kept (same inputs,
    same results)."""
    import jax

    # the simulator (JAX) only where a sweep computes: --help, --cfg and validation stay JAX-free

    first = plan.members[0][1]
    wanted = {int(r) for r in first.record}
    index = np.array([i for i in range(len(plan.run)) if int(plan.run[i]) in wanted], dtype=np.int64)
    if not len(index):
        return None
    scenario = scenario_from_config(first)
    config = dataclasses.replace(sim_config_from_config(first), record=True)
    counts = [int((plan.point == p).sum()) for p, _ in plan.members]
    stacked = batching.stack_params([sim_params_from_config(cfg) for _, cfg in plan.members], counts)
    params = jax.tree.map(lambda x: x[index], stacked)
    run_inputs = run_inputs_from_config(first, scenario)
    inputs = None if run_inputs is None else run_inputs(plan.seed[index], plan.noise[index], plan.nominal[index])
    _, records = batching.simulate_chunk(plan.seed[index], plan.noise[index], plan.nominal[index], scenario, params,
                                         config, inputs)
    return {"index": index, "run": plan.run[index], "scenario": scenario, "records": jax.tree.map(np.asarray, records),
            "cfg": first}


def sweep_manifest(points: list[GridPoint], configs, grid_keys: list[str], plans: list[GroupPlan]) -> dict:
    """What identifies this sweep's results: resolved configs, grid, fingerprints, chunk plan."""
    from omegaconf import OmegaConf

    resolved = [{"values": p.values, "config": OmegaConf.to_container(c)} for p, (c, _) in zip(points, configs)]
    first = configs[0][0]
    labels = list(first.scenario.get("paper_labels") or []) or None
    num_robots = len(first.scenario.starts)
    return {
        "format": FORMAT,
        "fingerprint": fingerprints(resolved, grid_keys),
        "grid_keys": grid_keys,
        "shard": first.mc.shard,
        "num_robots": num_robots,
        "paper_labels": labels if labels and len(labels) == num_robots else None,
        # the unsharded row order: grid points in group order (lpjax.merge sorts by it, then run)
        "point_order": [int(index) for plan in plans for index, _ in plan.members],
        "chunks": [plan.block_name(start) for plan in plans for start, _ in plan.blocks],
        "points": resolved,
    }


@dataclasses.dataclass
class SweepSetup:
    """A sweep composed, validated and planned, nothing computed (JAX's backend not started):
    ``configs`` [(cfg, hydra_cfg)] per grid point, the swept ``grid_keys``, the static groups'
    ``plans`` and the ``manifest`` that identifies its results (:func:`sweep_manifest`)."""

    points: list
    configs: list
    grid_keys: list
    plans: list
    manifest: dict

    @property
    def columns(self) -> list:
        """The per-point columns of runs.parquet: the swept keys, then each derived key that followed its
        inputs at some point (:func:`lpjax.sweep.keys.derived_columns`) with its resolved value."""
        return self.grid_keys + [k for k in derived_columns(self.points) if k not in self.grid_keys]


def plan_sweep(points: list[GridPoint]) -> SweepSetup:
    """Compose and validate every grid point (:func:`compose_points`), refuse several shards in one
    process, check the host-side maps to the simulator's trees (the nominal LQR gains), group the points
    by static signature (:func:`plan_groups`). Raises ConfigError before anything compiles or is written."""
    # (imported here: it imports JAX, which the help path of this module must not; it starts no backend)

    configs = compose_points(points)
    for cfg, _ in configs:
        check_host_maps(cfg)
    shards = {cfg.mc.shard for cfg, _ in configs}
    if len(shards) > 1:
        raise ConfigError(f"mc.shard={','.join(sorted(map(str, shards)))}: must be one value per process; "
                          "run the shards as jobs with -m (hydra/launcher=joblib or submitit_slurm)")
    grid_keys = list(points[0].values) if points else []
    plans = plan_groups(points, configs)
    return SweepSetup(points, configs, grid_keys, plans, sweep_manifest(points, configs, grid_keys, plans))


def compute(setup: SweepSetup, store, quiet: bool = False) -> dict:
    """Every static group of a planned sweep through one compiled program each (the chunks ``store``
    holds are reused, the others computed and saved to it), then each group's recorded runs.

    JAX's devices, compile cache and precision must be set up before (:mod:`lpjax.engine.runtime`). Returns
    ``runs`` (the per-run rows, as ``store`` reads them back), ``summary`` (one row per grid point),
    ``timings`` (per group), ``records`` (per recorded group: the records of
    :func:`record_runs` with their ``rows``), ``started_utc`` and ``wall_s``.
    """
    import pandas as pd
    from tqdm.auto import tqdm

    points, configs, grid_keys, plans = setup.points, setup.configs, setup.grid_keys, setup.plans
    total_runs = sum(len(plan.run) for plan in plans)
    frames, timings, records = [], [], []
    started_utc = utc_now()
    started = time.perf_counter()
    with tqdm(total=total_runs, desc="runs", unit="run", disable=quiet or None, file=sys.stderr) as bar:
        for plan in plans:
            group_frames, timing = run_group(plan, configs, setup.columns, store, bar.update)
            timing["group"] = dict(static_signature(points[plan.members[0][0]]))
            if [static_signature(points[p.members[0][0]]) for p in plans].count(static_signature(
                    points[plan.members[0][0]])) > 1:  # groups apart only by a derived sim.steps: say it
                timing["group"]["sim.steps"] = int(plan.members[0][1].sim.steps)
            frames.extend(group_frames)
            timings.append(timing)
            if len(plan.members[0][1].record):
                compiles_before, record_started = len(_compile_intervals), time.perf_counter()
                record = record_runs(plan, configs)
                timing["record_s"] = time.perf_counter() - record_started
                timing["record_compile_s"] = compile_seconds(compiles_before)
                if record is not None:
                    record["rows"] = pd.concat(group_frames, ignore_index=True).iloc[record["index"]]
                    records.append(record)
    wall_s = time.perf_counter() - started
    runs = pd.concat(frames, ignore_index=True)
    summary = summarize(runs, grid_keys, setup.manifest["num_robots"], setup.manifest["paper_labels"])
    return {"runs": runs, "summary": summary, "timings": timings, "records": records, "started_utc": started_utc,
            "wall_s": wall_s}


def execute(points: list[GridPoint], output_dir: str | None = None, quiet: bool = False, write: bool = True,
            command: str | None = None) -> dict:
    """Run a whole sweep, resuming from the finished chunks in ``output_dir``; returns paths and
    tables. Raises ConfigError / StoreError before any compile.

    ``write=False`` (the Python API, :mod:`lpjax.api`): nothing is read from or written to disk (the
    chunks are kept in memory, as Parquet would read them back); ``output_dir`` is then unused.
    ``command``: what meta.json names as the command (default: this process's command line).
    """
    import jax

    setup = plan_sweep(points)
    configs, grid_keys, manifest = setup.configs, setup.grid_keys, setup.manifest
    if not write:
        output_dir = None
    elif output_dir is None:
        output_dir = str(configs[0][1].run.dir)
    store = ChunkStore(output_dir, manifest) if write else MemoryStore()
    store.open()
    # nothing above starts JAX's backend: set up devices and the compile cache (mc.devices,
    # mc.compile_cache) before the first computation below

    configure_from_config(configs[0][0], x64=any(cfg.sim.dtype == "float64" for cfg, _ in configs))
    try:
        computed = compute(setup, store, quiet)
        runs, summary, timings, records = computed["runs"], computed["summary"], computed["timings"], computed["records"]
        first = configs[0][0]
        written, outputs = {}, {}
        if write:
            outputs = write_tables(output_dir, runs, summary, {"grid_keys": grid_keys, "points": manifest["points"]})
            written.update(outputs)
            if records:

                written["trajectories.npz"] = os.path.join(output_dir, "trajectories.npz")
                save_records(written["trajectories.npz"], records)
                if not first.plots:  # plots=true writes it with the other figures
                    written["trajectories.png"] = os.path.join(output_dir, "trajectories.png")
                    plot_trajectories(written["trajectories.png"], records)
            if first.plots:  # every figure the results support (lpjax.figures.plots, docs/figures.md)

                figures, _ = write_figures(make_results(runs, summary, records, configs, grid_keys, {}, output_dir),
                                           output_dir)
                written.update(figures)
            written["meta.json"] = os.path.join(output_dir, "meta.json")
        seeds = sorted({int(cfg.mc.seed) for cfg, _ in configs})
        meta = {
            **provenance(command),
            "started_utc": computed["started_utc"],
            "finished_utc": utc_now(),
            "mc_seed": seeds[0] if len(seeds) == 1 else seeds,
            "device": str(jax.devices()[0]),
            "device_kind": jax.devices()[0].device_kind,
            "num_devices": jax.device_count(),
            "host": socket.gethostname(),
            "pid": os.getpid(),
            "wall_s": computed["wall_s"],
            "compile_s": sum(t["compile_s"] + t.get("record_compile_s", 0.0) for t in timings),
            "run_s": sum(t["run_s"] for t in timings),
            "record_s": sum(t.get("record_s", 0.0) for t in timings),
            "groups": timings,
            "total_runs": int(len(runs)),
            "shard": first.mc.shard,
            "chunks_computed": sum(t["chunks_computed"] for t in timings),
            "chunks_reused": sum(t["chunks_reused"] for t in timings),
            "outputs": sorted(written),
        }
        if write:
            write_json(written["meta.json"], meta)
            # the shard's finished tables, for lpjax.merge
            write_json(os.path.join(output_dir, "complete.json"),
                       {"fingerprint": manifest["fingerprint"], "outputs": {name: file_sha256(path)
                                                                            for name, path in outputs.items()}})
    finally:
        store.close()
    return {"output_dir": output_dir, "runs": runs, "summary": summary, "meta": meta, "configs": configs,
            "written": written, "grid_keys": grid_keys, "records": records, "points": setup.points}


def make_results(runs, summary, records, configs, grid_keys, meta, output_dir):
    """The sweep's tables and recorded groups as :class:`lpjax.sweep.results.Results` (the API's type):
    ``points`` a column per swept key with the value that ran, ``config`` each point's resolved
    config as a plain dict, ``records`` each recorded group's :class:`~lpjax.sweep.results.Records`."""
    import pandas as pd
    from omegaconf import OmegaConf

    points = pd.DataFrame({key: [grid_value(cfg, key) for cfg, _ in configs] for key in grid_keys},
                          index=pd.RangeIndex(len(configs), name="point"))
    return Results(runs=runs, summary=summary, records=tuple(records_from_sweep(record) for record in records),
                   points=points, config=tuple(OmegaConf.to_container(cfg) for cfg, _ in configs), meta=meta,
                   output_dir=output_dir)


def utc_now() -> str:
    """The current UTC time, ISO 8601 to the second (``2024-05-01T12:00:00Z``)."""
    import datetime

    return datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


def git_commit(directory: str) -> tuple[str | None, bool | None]:
    """(commit, dirty) of the git checkout whose top is ``directory``, or (None, None) when it is not
    one (an installed package) or git cannot say."""
    import subprocess

    if not os.path.exists(os.path.join(directory, ".git")):
        return None, None
    try:
        head = subprocess.run(["git", "-C", directory, "rev-parse", "HEAD"], capture_output=True, text=True,
                              timeout=10)
        status = subprocess.run(["git", "-C", directory, "status", "--porcelain", "--untracked-files=no"],
                                capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None, None
    if head.returncode != 0:
        return None, None
    return head.stdout.strip(), (bool(status.stdout.strip()) if status.returncode == 0 else None)


def provenance(command: str | None = None) -> dict:
    """What produced a result: lpjax's version and git commit (when run from a checkout), Python,
    JAX, and the command line (``command``: what to name as the command instead, e.g. an API call)."""
    import platform
    import shlex

    import jax
    import jaxlib

    # this module's directory is lpjax/sweep/: two levels up is the checkout's top
    commit, dirty = git_commit(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))
    argv = list(sys.argv)
    program = "python -m lpjax.sweep" if argv and argv[0].endswith(os.path.join("lpjax", "sweep", "__main__.py")) else \
        (argv[0] if argv else "")
    return {
        "lpjax_version": __version__,
        "git_commit": commit,
        "git_dirty": dirty,
        "python_version": platform.python_version(),
        "jax_version": jax.__version__,
        "jaxlib_version": jaxlib.__version__,
        "command": command if command is not None else " ".join([program] + [shlex.quote(a) for a in argv[1:]]),
        "argv": argv,
    }


def write_tables(output_dir: str, runs, summary, resolved: dict) -> dict:
    """runs.parquet, summary.csv and config.yaml, each atomically; returns name -> path."""
    from omegaconf import OmegaConf

    paths = {name: os.path.join(output_dir, name) for name in ("runs.parquet", "summary.csv", "config.yaml")}
    atomic_write(paths["runs.parquet"], lambda p: runs.to_parquet(p, index=False))
    atomic_write(paths["summary.csv"], lambda p: summary.to_csv(p, index=False))
    atomic_write(paths["config.yaml"], lambda p: OmegaConf.save(OmegaConf.create(resolved), p))
    return paths


def report(result) -> str:
    """What is printed after a sweep (:func:`lpjax.sweep.report.sweep_report`)."""
    return sweep_report(result)


def failure_lines(summary) -> list[str]:
    """One line per kind of failed run (:func:`lpjax.sweep.report.failure_lines`)."""
    return report_lib.failure_lines(summary)


def format_summary(summary, grid_keys: list[str] | None = None) -> str:
    """The summary as a table of one line per grid point, within 100 columns."""

    if grid_keys is None:
        grid_keys = [c for c in summary.columns if "." in c or c in IDENTITY_COLUMNS]
    return "\n".join(summary_table(summary, grid_keys))
