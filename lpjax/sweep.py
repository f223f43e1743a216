"""``python -m lpjax.sweep [overrides...]`` -- the Monte-Carlo sweep entry point.

Sweep overrides (``key=a,b,c``, ``range(...)``, ``choice(...)``; several swept keys form a
Cartesian grid) are expanded by lpjax itself with Hydra's own override grammar, so no ``-m`` is
needed. Grid points that differ only in dynamic keys (``lpjax.config.DYNAMIC_KEYS``) share one
compiled, vmapped program; each combination of static values (scenario, controller, fidelity,
steps, ...) is a group compiled once. ``-m``/``--multirun`` keeps its Hydra meaning: one job per
value through any Hydra launcher, each job a batch of its own.

Outputs, in Hydra's run directory (``hydra.run.dir=...``): ``runs.parquet`` (one row per run),
``summary.csv`` (one row per grid point), ``config.yaml`` (the resolved config of each grid
point), ``meta.json`` (versions, device, timings) and, with ``record=[...]``, the recorded
trajectories (``trajectories.npz``) and a top-down plot (``trajectories.png``).
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import os
import sys
import time
from typing import Any

import numpy as np

SUMMARY_COLUMNS_SHOWN = ("runs", "success", "collision", "deadlock", "numerical_failure", "success_pct",
                         "success_ci_low", "success_ci_high")


@dataclasses.dataclass
class GridPoint:
    overrides: list[str]  # full override list for compose
    values: dict[str, str]  # swept key -> value as written


def expand_overrides(overrides: list[str]) -> tuple[list[str], list[GridPoint]]:
    """Split Hydra overrides into the fixed ones and the grid of swept values (Cartesian product)."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    parsed = OverridesParser.create().parse_overrides(overrides)
    fixed, swept = [], []
    for override in parsed:
        if override.is_sweep_override():
            values = list(override.sweep_string_iterator())
            swept.append((override.get_key_element(), override.key_or_group, values))
        else:
            fixed.append(override.input_line)
    points = []
    for combination in itertools.product(*[values for _, _, values in swept]) if swept else [()]:
        point_overrides = [f"{element}={value}" for (element, _, _), value in zip(swept, combination)]
        values = {key: value for (_, key, _), value in zip(swept, combination)}
        points.append(GridPoint(fixed + point_overrides, values))
    return fixed, points


def compose_points(points: list[GridPoint]):
    """Compose and validate every grid point's config before anything compiles."""
    from contextlib import nullcontext

    from hydra import compose, initialize_config_module
    from hydra.core.global_hydra import GlobalHydra
    from hydra.errors import HydraException
    from omegaconf import OmegaConf
    from omegaconf.errors import OmegaConfBaseException

    from lpjax.config import ConfigError, validate

    configs = []
    # inside a Hydra app (``-m`` jobs) the config search path is already set up
    context = nullcontext() if GlobalHydra.instance().is_initialized() else initialize_config_module(
        "lpjax.conf", version_base=None)
    with context:
        for point in points:
            try:
                composed = compose("config", overrides=point.overrides, return_hydra_config=True)
                hydra_cfg = composed.hydra
                cfg = OmegaConf.masked_copy(composed, [k for k in composed.keys() if k != "hydra"])
                OmegaConf.resolve(cfg)
            except (HydraException, OmegaConfBaseException) as error:
                raise ConfigError(str(error).strip().splitlines()[0]) from None
            validate(cfg)
            configs.append((cfg, hydra_cfg))
    return configs


def static_signature(point: GridPoint) -> tuple:
    from lpjax.config import DYNAMIC_KEYS

    return tuple(sorted((k, v) for k, v in point.values.items() if k not in DYNAMIC_KEYS))


def grid_value(cfg, key: str) -> Any:
    """The value that ran for swept ``key``: the group choice name or the resolved leaf."""
    from omegaconf import OmegaConf

    value = OmegaConf.select(cfg, key)
    if OmegaConf.is_config(value):
        name = value.get("name")
        return name if name is not None else OmegaConf.to_yaml(value)
    return value


def run_group(configs, grid_keys, progress, record_dir=None):
    """Run all grid points of one static group through one compiled program.

    ``configs``: list of (cfg, swept values). Returns (runs DataFrame, timing dict, records).
    """
    import jax
    import pandas as pd

    from lpjax import batching
    from lpjax.config import scenario_from_config, sim_config_from_config, sim_params_from_config
    from lpjax.results import run_rows
    from lpjax.scenario import run_seed

    first = configs[0][0]
    scenario = scenario_from_config(first)
    config = sim_config_from_config(first)
    runs_per_point = int(first.mc.runs) + 1
    params, seeds, noises, nominal = [], [], [], []
    for cfg, _ in configs:
        params.append(sim_params_from_config(cfg))
        seeds.append([run_seed(cfg.mc.seed, i) for i in range(runs_per_point)])
        noises.append(np.full(runs_per_point, float(cfg.mc.init_noise)))
        nominal.append(np.arange(runs_per_point) == 0)
    stacked = batching.stack_params(params, [runs_per_point] * len(configs))
    seeds = np.concatenate(seeds).astype(np.uint32)
    noises = np.concatenate(noises)
    nominal = np.concatenate(nominal)
    outputs, chunk_s = [], []
    started = last = time.perf_counter()
    for _, _, (metrics, _) in batching.iterate_chunks(
        seeds, noises, nominal, stacked, scenario, config, int(first.mc.chunk), progress
    ):
        outputs.append(metrics)
        now = time.perf_counter()
        chunk_s.append(now - last)
        last = now
    metrics = jax.tree.map(lambda *x: np.concatenate(x), *outputs)
    control_dt = np.asarray(stacked.control_dt)
    rows = run_rows(metrics, control_dt)
    meta = pd.DataFrame(
        {
            "run": np.tile(np.arange(runs_per_point), len(configs)),
            "seed": seeds.astype(np.int64),
            "nominal": nominal,
        }
    )
    grid = pd.DataFrame(
        {key: np.repeat([grid_value(cfg, key) for cfg, _ in configs], runs_per_point) for key in grid_keys}
    )
    frame = pd.concat([grid, meta, rows], axis=1)
    # the first chunk pays the compile: estimate it as the first chunk's excess over the others
    compile_s = chunk_s[0] - float(np.mean(chunk_s[1:])) if len(chunk_s) > 1 else None
    timing = {"wall_s": time.perf_counter() - started, "chunk_s": chunk_s, "compile_s_estimate": compile_s,
              "runs": len(seeds), "steps": int(first.sim.steps), "robots": config.num_robots}
    records = None
    if record_dir is not None and len(first.record):
        records = record_runs(configs, scenario, config, stacked, seeds, noises, nominal, runs_per_point)
    return frame, timing, records


def record_runs(configs, scenario, config, stacked, seeds, noises, nominal, runs_per_point):
    """Re-run the runs listed in ``record`` with trajectories kept (same inputs, same results)."""
    import jax

    from lpjax import batching

    wanted = [int(r) for r in configs[0][0].record]
    index = np.array([g * runs_per_point + r for g in range(len(configs)) for r in wanted])
    recorded_config = dataclasses.replace(config, record=True)
    params = jax.tree.map(lambda x: x[index], stacked)
    _, records = batching.simulate_chunk(seeds[index], noises[index], nominal[index], scenario, params,
                                         recorded_config)
    return {"index": index, "run": np.tile(wanted, len(configs)), "scenario": scenario,
            "records": jax.tree.map(np.asarray, records)}


def execute(points: list[GridPoint], output_dir: str | None = None, quiet: bool = False) -> dict:
    """Run a whole sweep; returns paths and tables. Raises ConfigError before any compile."""
    import jax
    import pandas as pd
    from omegaconf import OmegaConf
    from tqdm.auto import tqdm

    from lpjax.config import scenario_from_config
    from lpjax.results import atomic_write, summarize

    configs = compose_points(points)
    grid_keys = list(points[0].values) if points else []
    if output_dir is None:
        output_dir = str(configs[0][1].run.dir)
    for cfg, _ in configs:  # scenarios are checked before compiling too
        scenario_from_config(cfg)
    groups: dict[tuple, list] = {}
    for point, (cfg, _) in zip(points, configs):
        groups.setdefault(static_signature(point), []).append((cfg, point.values))
    total_runs = sum(int(cfg.mc.runs) + 1 for cfg, _ in configs)
    frames, timings, records = [], [], []
    started = time.perf_counter()
    with tqdm(total=total_runs, desc="runs", unit="run", disable=quiet or None, file=sys.stderr) as bar:
        for signature, members in groups.items():
            frame, timing, record = run_group(members, grid_keys, bar.update, record_dir=output_dir)
            timing["group"] = dict(signature)
            frames.append(frame)
            timings.append(timing)
            if record is not None:
                records.append(record)
    wall_s = time.perf_counter() - started
    runs = pd.concat(frames, ignore_index=True)
    first = configs[0][0]
    labels = list(first.scenario.get("paper_labels", [])) or None
    num_robots = len(first.scenario.starts)
    summary = summarize(runs, grid_keys, num_robots, labels if labels and len(labels) == num_robots else None)

    os.makedirs(output_dir, exist_ok=True)
    runs_path = os.path.join(output_dir, "runs.parquet")
    summary_path = os.path.join(output_dir, "summary.csv")
    atomic_write(runs_path, lambda p: runs.to_parquet(p, index=False))
    atomic_write(summary_path, lambda p: summary.to_csv(p, index=False))
    resolved = {"grid_keys": grid_keys,
                "points": [{"values": p.values, "config": OmegaConf.to_container(c)} for p, (c, _) in zip(points, configs)]}
    atomic_write(os.path.join(output_dir, "config.yaml"), lambda p: OmegaConf.save(OmegaConf.create(resolved), p))
    import jaxlib

    meta = {
        "jax_version": jax.__version__,
        "jaxlib_version": jaxlib.__version__,
        "device": str(jax.devices()[0]),
        "device_kind": jax.devices()[0].device_kind,
        "num_devices": jax.device_count(),
        "argv": sys.argv,
        "wall_s": wall_s,
        "groups": timings,
        "total_runs": int(len(runs)),
    }
    atomic_write(os.path.join(output_dir, "meta.json"), lambda p: open(p, "w").write(json.dumps(meta, indent=2, default=str)))
    if records:
        from lpjax.plots import plot_trajectories, save_records

        save_records(os.path.join(output_dir, "trajectories.npz"), records)
        plot_trajectories(os.path.join(output_dir, "trajectories.png"), records, first)
    return {"output_dir": output_dir, "runs": runs, "summary": summary, "meta": meta}


def format_summary(summary) -> str:
    import pandas as pd

    shown = [c for c in summary.columns if c not in ("success_ci_low", "success_ci_high") and not c.endswith(("_rate", "_ci_low", "_ci_high"))]
    table = summary[shown].copy()
    table.insert(shown.index("success_pct") + 1, "success_95ci",
                 [f"[{lo:.1f}, {hi:.1f}]" for lo, hi in zip(summary.success_ci_low, summary.success_ci_high)])
    with pd.option_context("display.width", 250, "display.max_columns", 60, "display.float_format", "{:.4g}".format):
        return table.to_string(index=False)


def _multirun(argv: list[str]) -> None:
    """``-m``: Hydra's own multirun; each job runs its (single) grid point as one batch."""
    import hydra
    from hydra.core.hydra_config import HydraConfig

    @hydra.main(config_path="pkg://lpjax.conf", config_name="config", version_base=None)
    def job(cfg) -> None:
        task = list(HydraConfig.get().overrides.task)
        result = execute([GridPoint(task, {})], output_dir=HydraConfig.get().runtime.output_dir, quiet=True)
        print(format_summary(result["summary"]))

    sys.argv = [sys.argv[0]] + argv
    job()


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if any(a in ("-m", "--multirun") for a in argv):
        from lpjax.runtime import configure_from_overrides
        configure_from_overrides([a for a in argv if a not in ("-m", "--multirun")])
        _multirun(argv)
        return 0
    if any(a in ("-h", "--help") for a in argv):
        print(__doc__)
        return 0
    from lpjax.config import ConfigError

    try:
        _, points = expand_overrides(argv)
        from lpjax.runtime import configure_from_overrides
        configure_from_overrides(points[0].overrides)  # devices and compile cache, before JAX starts
        result = execute(points)
    except ConfigError as error:
        print(f"lpjax.sweep: error: {error}", file=sys.stderr)
        return 2
    except Exception as error:  # override grammar errors
        from hydra.errors import HydraException

        if isinstance(error, HydraException):
            print(f"lpjax.sweep: error: {str(error).strip().splitlines()[0]}", file=sys.stderr)
            return 2
        raise
    summary = result["summary"]
    failures = int(summary.numerical_failure.sum())
    print(format_summary(summary))
    print(f"\n{len(result['runs'])} runs in {result['meta']['wall_s']:.1f} s; results in {result['output_dir']}")
    if failures:
        print(f"{failures} run(s) ended in numerical failure (status numerical_failure)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
