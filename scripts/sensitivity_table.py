"""Gradients against difference quotients at a realistic size, and what a gradient costs.

``python scripts/sensitivity_table.py [--runs 15] [--steps 400] [--scenarios intersection doorway]
[--memory] [overrides...]`` prints, per scenario (float64, the gradient mode's defaults: relaxed,
indexed search):

- a Markdown table: key, outcome, the mean over the runs of the gradient (lpjax.sensitivity.jacobian),
  of the central difference quotient (lpjax.sensitivity.finite_difference, h = 1e-6 max(|x|, 1e-2)),
  the relative error of the means, the median per-run relative error, and how many runs differ by
  more than 1e-3 relative (a jump of the simulator inside the difference's interval, docs/sensitivity.md);
- the cost: wall time of one forward batch (the gradient mode's program: every outcome), one
  gradient (one outcome, every key, one jax.grad), the jacobian (every outcome, every key) and the
  default forward run of the same runs (lpjax.run: sim.nearest=matmul, early exit), each the second
  of two calls (the first compiles), and their ratios;
- with ``--memory``: the compiled gradient program's temporary memory at 100 and ``--steps`` steps,
  with and without jax.checkpoint on the control step.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

KEYS = ["liveness.zeta", "cbf.delta", "cbf.alpha0", "cbf.alpha1", "nominal.preferred_speed", "plant.mass",
        "mc.init_noise"]


def timed(call, repeat: int = 2):
    """(result, wall seconds of the last of ``repeat`` calls)."""
    for _ in range(repeat):
        started = time.perf_counter()
        result = call()
        seconds = time.perf_counter() - started
    return result, seconds


def table(overrides, runs: int) -> str:
    from lpjax.studies import sensitivity

    jacobian = sensitivity.jacobian(overrides, None, KEYS, runs=runs)
    quotient = sensitivity.finite_difference(overrides, None, KEYS, runs=runs)
    gradient = jacobian.attrs["per_run"]
    lines = ["| key | outcome | gradient (mean) | difference quotient (mean) | relative error | median per-run "
             "relative error | runs > 1e-3 (which) |", "|---|---|---|---|---|---|---|"]
    for name in gradient.columns.levels[0]:
        for key in KEYS:
            g, q = gradient[(name, key)].to_numpy(), quotient[(name, key)].to_numpy()
            per_run = np.abs(g - q) / np.maximum(np.abs(q), 1e-12)
            error = abs(g.mean() - q.mean()) / max(abs(q.mean()), 1e-12)
            lines.append(f"| {key} | {name} | {g.mean():.6g} | {q.mean():.6g} | {error:.1e} | "
                         f"{np.median(per_run):.1e} | {int(np.sum(per_run > 1e-3))} of {len(g)} "
                         f"{list(gradient.index[per_run > 1e-3]) or ''} |")
    values = jacobian.attrs["values"]
    lines.append("")
    lines.append("outcomes (mean over runs): " + ", ".join(f"{c} = {values[c].mean():.4g}" for c in values.columns))
    return "\n".join(lines)


def cost(overrides, runs: int) -> str:
    import lpjax
    from lpjax.studies import sensitivity

    forward, forward_s = timed(lambda: sensitivity.outcomes(overrides, runs=runs).attrs["seconds"])
    setup = sensitivity._one_point(overrides, runs, None)
    single, _ = timed(lambda: sensitivity._evaluate([setup], ("arrival_time_surrogate",), exact=True)[2])
    grad, grad_s = timed(lambda: sensitivity.gradient(overrides, "arrival_time_surrogate", KEYS, runs=runs)
                         .attrs["seconds"])
    jac, jac_s = timed(lambda: sensitivity.jacobian(overrides, None, KEYS, runs=runs).attrs["seconds"])
    plain = [o for o in overrides if not o.startswith("sensitivity.")] + ["mc.devices=1"]  # one device, as here
    results, run_s = timed(lambda: lpjax.run(plain, runs=runs))
    full, full_s = timed(lambda: lpjax.run(plain + ["sim.early_exit=false"], runs=runs))
    statuses = results.runs["status"].value_counts().to_dict()
    return "\n".join([
        f"| program ({runs + 1} runs) | wall s (program) | / forward |", "|---|---|---|",
        f"| forward, gradient mode (arrival_time_surrogate) | {single:.2f} | 1 |",
        f"| forward, gradient mode (every outcome) | {forward:.2f} | {forward / single:.2f} |",
        f"| gradient (arrival_time_surrogate, {len(KEYS)} keys, one jax.grad) | {grad:.2f} | {grad / single:.2f} |",
        f"| jacobian (5 outcomes x {len(KEYS)} keys) | {jac:.2f} | {jac / single:.2f} |",
        f"| lpjax.run forward (matmul, early exit, one device; whole call {run_s:.2f} s) | "
        f"{results.meta['run_s']:.2f} | {results.meta['run_s'] / single:.2f} |",
        f"| lpjax.run forward (matmul, sim.early_exit=false, one device; whole call {full_s:.2f} s) | "
        f"{full.meta['run_s']:.2f} | {full.meta['run_s'] / single:.2f} |",
        "", f"lpjax.run statuses (the simulator unrelaxed): {statuses}"])


def memory(overrides, runs: int, steps: int) -> str:
    from lpjax.studies import sensitivity

    lines = ["| steps | jax.checkpoint | temporary MiB |", "|---|---|---|"]
    try:
        sensitivity._LOWER_ONLY = True
        for count in (100, steps):
            for checkpoint in (True, False):
                sensitivity.CHECKPOINT = checkpoint
                sensitivity._program.cache_clear()
                setup = sensitivity._one_point(overrides + [f"sim.steps={count}"], runs, None)
                lowered = sensitivity._evaluate([setup], ("arrival_time_surrogate",), tuple(KEYS), (1.0,))
                analysis = lowered.compile().memory_analysis()
                lines.append(f"| {count} | {checkpoint} | {analysis.temp_size_in_bytes / 2 ** 20:.1f} |")
    finally:
        sensitivity._LOWER_ONLY = False
        sensitivity.CHECKPOINT = True
        sensitivity._program.cache_clear()
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=15)
    parser.add_argument("--steps", type=int, default=400)
    parser.add_argument("--scenarios", nargs="*", default=["intersection", "doorway"])
    parser.add_argument("--memory", action="store_true")
    parser.add_argument("--no-table", action="store_true")
    parser.add_argument("overrides", nargs="*")
    args = parser.parse_args()
    for scenario in args.scenarios:
        overrides = [f"scenario={scenario}", "sim.dtype=float64", f"sim.steps={args.steps}", *args.overrides]
        print(f"## {' '.join(overrides)}, runs={args.runs}\n", flush=True)
        if not args.no_table:
            print(table(overrides, args.runs) + "\n", flush=True)
        print(cost(overrides, args.runs) + "\n", flush=True)
        if args.memory:
            print(memory(overrides, args.runs, args.steps) + "\n", flush=True)


if __name__ == "__main__":
    main()
