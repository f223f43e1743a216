"""``python -m lpjax.bench [WORKLOAD ...] [--runs N] [--chunk N] [--devices N] [overrides ...]``.

Named workloads, each run the way a sweep runs it: the config composed by lpjax's own
composition (:func:`lpjax.sweep.executor.compose_points`), the runs' seeds and parameters built as the
sweep builds them, and the chunks streamed through :func:`lpjax.engine.batching.iterate_chunks` on the
devices :func:`lpjax.engine.runtime.configure` set up. A workload is a list of Hydra overrides
(:data:`WORKLOADS`); extra ``key=value`` arguments are added to every workload (e.g.
``sim.nearest=direct`` for the straightforward search).

Prints one table row per workload, then one JSON object per workload, one per line (the last
line is the last workload's object) with: workload, overrides, runs, steps, robots, chunk, devices, wall_s (compile
included), compile_s (wall time spent tracing, lowering and compiling, from JAX's own timers;
small on a persistent-cache hit), run_s, runs_per_s, mean_steps_run (control steps a run was
simulated for: with ``sim.early_exit`` a batch stops when all its runs have ended, so this can be
below ``steps``), robot_steps_per_s (simulated robot-steps: runs x mean_steps_run x robots, per
second of wall time), lockstep_robot_steps_per_s (the robot-steps the devices computed: a batch
steps all its runs, ended ones masked, until its last run ends -- or ``steps`` times without
early exit), peak_rss_mb (the process's peak
resident memory), statuses, device, device_kind, num_devices, jax_version, jaxlib_version,
compile_cache, cpu_s (user + system CPU time of the process: on a shared machine a steadier
measure of the work than wall time).
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
import time

from lpjax.engine import batching, runtime
from lpjax.engine.runtime import shard_devices
from lpjax.scenarios.scene import run_seed
from lpjax.sim.from_config import ConfigError, run_inputs_from_config, scenario_from_config, sim_config_from_config
from lpjax.sim.from_config import sim_params_from_config
from lpjax.sim.metrics import STATUS_NAMES
from lpjax.sweep import executor as sweep

#: Workloads: name -> Hydra overrides. Adding one is one line.
WORKLOADS: dict[str, list[str]] = {
    "doorway": ["scenario=doorway", "controller=livepoint", "fidelity=paper"],
    "doorway-reference": ["scenario=doorway", "controller=livepoint", "fidelity=reference"],
    "intersection": ["scenario=intersection", "controller=livepoint", "fidelity=paper"],
    "intersection-reference": ["scenario=intersection", "controller=livepoint", "fidelity=reference"],
    "forest": ["scenario=forest", "controller=livepoint", "fidelity=paper"],
    "crowd": ["scenario=crowd", "controller=livepoint", "fidelity=paper"],  # 8 robots swap across a circle
    "doorway-mpc": ["scenario=doorway", "controller=mpc_cbf", "fidelity=paper"],
    # work in which the robots keep flying: every doorway run ends in contact near step 118, so the
    # plain doorway stops early; here runs go on after contact until both robots arrive (~190 steps)
    "doorway-flying": ["scenario=doorway", "controller=livepoint", "fidelity=paper", "fidelity.stop_at_collision=false"],
    # k robots swap across a circle (scenario families, docs/scenarios.md), flying on after contact: robot-steps against k
    **{f"circle_swap-{k}": ["scenario=circle_swap", f"scenario.count={k}", "controller=livepoint", "fidelity=paper",
                            "fidelity.stop_at_collision=false"] for k in (4, 8, 16, 32)},
}

#: What runs without a workload named: the two games with the robots flying until they arrive.
DEFAULT_WORKLOADS = ("intersection", "doorway-flying")

def _cpu_seconds() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def peak_rss_mb() -> float:
    """Peak resident set size of this process [MiB] (``ru_maxrss`` is KiB on Linux)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def run_workload(name: str, runs: int, chunk: int | None, devices: int | None, extra: list[str]) -> dict | None:
    """Run one workload; returns its figures, or None (with a message) when its config does not compose."""
    import jax
    import jaxlib
    import numpy as np

    overrides = WORKLOADS[name] + list(extra) + [f"mc.runs={runs - 1}"] + ([f"mc.chunk={chunk}"] if chunk else [])
    try:
        (cfg, _), = sweep.compose_points([sweep.GridPoint(overrides, {})])
    except ConfigError as error:
        print(f"lpjax.bench: skipping {name}: its config does not compose here ({error})", file=sys.stderr)
        return None
    # the sweep's own set-up of one grid point (lpjax.sweep.executor.run_group): nominal run 0, then perturbed runs
    scenario = scenario_from_config(cfg)
    config = sim_config_from_config(cfg)
    params = batching.stack_params([sim_params_from_config(cfg)], [runs])
    seeds = np.array([run_seed(cfg.mc.seed, i) for i in range(runs)], np.uint32)
    noises = np.full(runs, float(cfg.mc.init_noise))
    nominal = np.arange(runs) == 0
    width = len(shard_devices(devices))
    counts = np.zeros(len(STATUS_NAMES), np.int64)  # only these are kept per chunk: memory does not grow with runs
    steps_run = 0
    lockstep_steps = 0  # what the devices computed: each share's loop runs as long as its longest run
    chunk_size, share = batching.device_shares(int(cfg.mc.chunk), runs, width)
    compile_before = len(sweep._compile_intervals)
    cpu_before = _cpu_seconds()
    started = time.perf_counter()
    # host-side inputs (MPNet's plans) as the sweep makes them, inside the timed loop as a user waits for them
    run_inputs = run_inputs_from_config(cfg, scenario)
    for _, _, (metrics, _) in batching.iterate_chunks(seeds, noises, nominal, params, scenario, config,
                                                      int(cfg.mc.chunk), devices=devices, run_inputs=run_inputs):
        counts += np.bincount(metrics.status, minlength=len(STATUS_NAMES))
        steps_run += int(np.sum(metrics.steps_run))
        for first in range(0, len(metrics.steps_run), share):
            part = metrics.steps_run[first:first + share]
            lockstep_steps += len(part) * (int(np.max(part)) if config.sim.early_exit else config.sim.steps)
    wall = time.perf_counter() - started
    cpu = _cpu_seconds() - cpu_before
    compile_s = sweep.compile_seconds(compile_before)
    device = jax.devices()[0]
    robot_steps = steps_run * config.num_robots
    return {
        "workload": name,
        "overrides": overrides,
        "runs": runs,
        "steps": config.sim.steps,
        "mean_steps_run": round(steps_run / runs, 1),
        "early_exit": config.sim.early_exit,
        "substeps": config.sim.substeps,
        "robots": config.num_robots,
        "chunk": min(int(cfg.mc.chunk), runs),  # runs per chunk
        "compiled_batch": chunk_size,  # the chunk padded: each device's share a multiple of batching.LANES
        "devices": width,
        "nearest": config.sim.nearest,
        "wall_s": round(wall, 3),
        "compile_s": round(compile_s, 3),
        "run_s": round(wall - compile_s, 3),
        "cpu_s": round(cpu, 3),
        "runs_per_s": round(runs / wall, 2),
        "robot_steps_per_s": round(robot_steps / wall, 1),
        # the headline rate: robot-steps simulated while their runs were running, per second of run time
        "active_robot_steps_per_run_s": round(robot_steps / max(wall - compile_s, 1e-9), 1),
        "lockstep_robot_steps_per_s": round(lockstep_steps * config.num_robots / wall, 1),
        "peak_rss_mb": round(peak_rss_mb(), 1),
        "statuses": {s: int(c) for s, c in zip(STATUS_NAMES, counts) if c},
        "device": str(device),
        "device_kind": device.device_kind,
        "platform": device.platform,
        "num_devices": jax.device_count(),
        "jax_version": jax.__version__,
        "jaxlib_version": jaxlib.__version__,
        "compile_cache": jax.config.jax_compilation_cache_dir,
    }


def format_table(rows: list[dict]) -> str:
    """One line per workload: how its runs ended beside every timing (a batch whose runs all end
    early is fast for that reason), and the active robot-steps per second of run time."""
    columns = ("workload", "runs", "statuses", "mean_steps_run", "wall_s", "compile_s", "run_s",
               "active_robot_steps_per_run_s", "cpu_s", "chunk", "devices", "peak_rss_mb", "device")
    titles = {"active_robot_steps_per_run_s": "robot_steps/run_s"}

    def cell(row, column):
        if column == "statuses":
            return ",".join(f"{name}:{count}" for name, count in row["statuses"].items())
        return str(row[column])

    cells = [[cell(r, c) for c in columns] for r in rows]
    columns = tuple(titles.get(c, c) for c in columns)
    widths = [max(len(c), *(len(row[i]) for row in cells)) for i, c in enumerate(columns)]
    lines = ["  ".join(c.rjust(w) for c, w in zip(columns, widths))]
    lines += ["  ".join(v.rjust(w) for v, w in zip(row, widths)) for row in cells]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m lpjax.bench", description=__doc__.splitlines()[0])
    parser.add_argument("items", nargs="*", metavar="WORKLOAD|key=value",
                        help=f"workloads ({', '.join(WORKLOADS)}; default {' '.join(DEFAULT_WORKLOADS)}) and extra Hydra overrides")
    parser.add_argument("--runs", type=int, default=1024, help="runs per workload (the first is the nominal run)")
    parser.add_argument("--chunk", type=int, default=None, help="runs per compiled batch (default: mc.chunk)")
    parser.add_argument("--devices", type=int, default=None,
                        help="devices to shard each chunk over (CPU: cores exposed as devices); default mc.devices, 0 = all")
    parser.add_argument("--compile-cache", default=None,
                        help="persistent compilation cache directory; 'off' disables (default: mc.compile_cache)")
    args = parser.parse_intermixed_args(argv)
    names = [i for i in args.items if "=" not in i] or list(DEFAULT_WORKLOADS)
    extra = [i for i in args.items if "=" in i]
    unknown = [n for n in names if n not in WORKLOADS]
    if unknown or args.runs < 1 or (args.chunk is not None and args.chunk < 1) or (args.devices is not None and args.devices < 0):
        bad = (f"workload={unknown[0]!r}: must be one of {list(WORKLOADS)}" if unknown else
               f"--runs={args.runs}: must be >= 1" if args.runs < 1 else
               f"--chunk={args.chunk}: must be >= 1" if args.chunk is not None and args.chunk < 1 else
               f"--devices={args.devices}: must be >= 0 (0 = all)")
        print(f"lpjax.bench: error: {bad}", file=sys.stderr)
        return 2

    # devices and the compile cache must be set before JAX starts: take them from the first
    # workload's composed config, then let the command line win
    setup = runtime.configure_from_overrides(WORKLOADS[names[0]] + extra)
    devices = args.devices if args.devices is not None else (setup.devices if setup else 0)
    cache = args.compile_cache if args.compile_cache is not None else (setup.compile_cache if setup else runtime.DEFAULT)
    runtime.configure(devices, None if cache in ("off", "") else cache)

    sweep.listen_to_compiles()
    rows = []
    for name in names:
        row = run_workload(name, args.runs, args.chunk, devices, extra)
        if row is not None:
            rows.append(row)
    if not rows:
        print("lpjax.bench: error: no workload ran", file=sys.stderr)
        return 2
    print(format_table(rows))
    for row in rows:  # one JSON object per workload, one per line: the last line is an object
        print(json.dumps(row))
    return 0


if __name__ == "__main__":
    sys.exit(main())
