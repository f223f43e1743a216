# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # Tuning ζ, δ, α0, α1 by gradient descent
#
# `lpjax.studies.tuning.tune`: Adam (optax) over (ζ, δ [m], α0 [1/s²], α1 [1/s]) in their box
# (`lpjax.studies.tuning.DEFAULT_BOUNDS`), minimising the mean over a batch of perturbed runs of the slower
# robot's `arrival_time_surrogate` [s] plus `WEIGHT` × the squared shortfall of
# `soft_min_robot_distance` below `ROBOT_MARGIN` and of `soft_min_obstacle_clearance` below
# `OBSTACLE_MARGIN` [m]; the gradient by reverse mode through the rollout (`lpjax.sensitivity`,
# relaxed gradient mode, float64). Then the tuned values and the defaults on **fresh seeds**
# (`mc.seed = FRESH_SEED`, not the tuning's), the simulator as `lpjax.run` runs it (unrelaxed, the
# default float32): success with Wilson 95 % intervals and arrival times.

# %% tags=["parameters"]
SCENARIO = "intersection"
STEPS = 400  # control steps
RUNS = 15  # perturbed runs in the tuning batch (+1 nominal), with mc.seed SEED
SEED = 0
ITERATIONS = 20  # Adam steps
LEARNING_RATE = 0.05  # in box widths per step
WEIGHT = 100.0  # [s/m^2]
ROBOT_MARGIN = 0.22  # [m] (contact: 0.2 m between centres)
OBSTACLE_MARGIN = 0.12  # [m] (contact: 0.1 m from a centre)
MC_RUNS = 1023  # the check: perturbed runs per setting (+1 nominal)
FRESH_SEED = 1
OUT = "outputs/tuning"

# %%
import functools
import os

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

import lpjax
from lpjax.figures import plots
from lpjax.studies import tuning
from lpjax.sweep.results import wilson_interval

os.makedirs(OUT, exist_ok=True)
base = [f"scenario={SCENARIO}", "sim.dtype=float64", f"sim.steps={STEPS}"]
result = tuning.tune(base, runs=RUNS, seed=SEED, iterations=ITERATIONS, learning_rate=LEARNING_RATE, weight=WEIGHT,
                     robot_margin=ROBOT_MARGIN, obstacle_margin=OBSTACLE_MARGIN,
                     callback=lambda row: print(f"step {row['step']:3d}: loss {row['loss']:.4f} s (time {row['time']:.4f}, "
                                                f"penalty {row['penalty']:.4f})"))
history = result.history
history.to_csv(os.path.join(OUT, "history.csv"), index=False)
print(f"{len(history)} evaluations in {result.seconds:.0f} s; initial {result.initial}; best {result.best}")


show = functools.partial(plots.save_and_show, directory=OUT)  # save a figure into OUT and display it


# %% [markdown]
# ## The descent
#
# The loss and its two parts, the mean soft minima against their margins, and each key (in its box)
# per Adam step.

# %%
keys = list(result.bounds)
fig = Figure(figsize=(13, 6.5), layout="constrained")
axes = fig.subplots(2, 3)
ax = axes[0, 0]
ax.plot(history.step, history.loss, "k-o", ms=3, label="loss")
ax.plot(history.step, history.time, "-", color="tab:blue", label="mean time surrogate")
ax.set_xlabel("Adam step")
ax.set_ylabel("[s]")
ax.legend(fontsize=7)
ax2 = axes[0, 1]
ax2.plot(history.step, history.penalty, "-o", color="tab:red", ms=3)
ax2.set_xlabel("Adam step")
ax2.set_ylabel("mean penalty [s]")
ax3 = axes[0, 2]
ax3.plot(history.step, history.robot_distance, "-", color="tab:green", label="soft min robot distance")
ax3.plot(history.step, history.obstacle_clearance, "-", color="tab:brown", label="soft min obstacle clearance")
ax3.axhline(ROBOT_MARGIN, color="tab:green", ls=":", lw=1)
ax3.axhline(OBSTACLE_MARGIN, color="tab:brown", ls=":", lw=1)
ax3.set_xlabel("Adam step")
ax3.set_ylabel("mean over runs [m] (dotted: margins)")
ax3.legend(fontsize=7)
for ax, key in zip(axes[1], [keys[:1], keys[1:2], keys[2:]]):
    for k in key:
        lo, hi = result.bounds[k]
        ax.plot(history.step, history[k], "-o", ms=3, label=f"{k} (box {lo:g}…{hi:g})")
    ax.set_xlabel("Adam step")
    ax.legend(fontsize=7)
fig.suptitle(f"Adam on {SCENARIO}: {RUNS + 1} runs, {STEPS} steps, lr {LEARNING_RATE} box widths", fontsize=11)
show(fig, "descent.png")

# %% [markdown]
# ## Check on fresh seeds
#
# The defaults and the tuned values, `MC_RUNS` + 1 runs each with `mc.seed = FRESH_SEED`, through
# `lpjax.run_points` (one compiled program for both rows).

# %%
points = pd.DataFrame([result.initial, result.best], index=["default", "tuned"])
check = lpjax.run_points([f"scenario={SCENARIO}", f"sim.steps={STEPS}"], points.reset_index(drop=True), runs=MC_RUNS,
                         seed=FRESH_SEED)
runs = check.runs.copy()
runs["slower_arrival_time"] = runs.filter(regex=r"^arrival_time_\d+$").max(axis=1)
rows = []
for point, label in enumerate(points.index):
    r = runs[runs.point == point]
    ok = r[r.status == "success"]
    low, high = wilson_interval(len(ok), len(r))
    rows.append({"setting": label, **points.loc[label].to_dict(), "runs": len(r), "successes": len(ok),
                 "success_pct": 100 * len(ok) / len(r), "success_ci_low": 100 * low, "success_ci_high": 100 * high,
                 "collisions": int((r.status == "collision").sum()), "deadlocks": int((r.status == "deadlock").sum()),
                 "slower_arrival_mean": ok.slower_arrival_time.mean(),
                 "slower_arrival_median": ok.slower_arrival_time.median(),
                 "min_robot_distance": r.min_robot_distance.min(),
                 "min_obstacle_clearance": r.min_obstacle_clearance.min()})
check_table = pd.DataFrame(rows).set_index("setting")
check_table.to_csv(os.path.join(OUT, "fresh_seed_check.csv"))
with pd.option_context("display.width", 200, "display.precision", 4):
    print(check_table.T.to_string())

# %%
fig = Figure(figsize=(11, 3.8), layout="constrained")
ax1, ax2 = fig.subplots(1, 2)
for i, label in enumerate(check_table.index):
    row = check_table.loc[label]
    ax1.errorbar([i], [row.success_pct], yerr=[[row.success_pct - row.success_ci_low],
                                              [row.success_ci_high - row.success_pct]], fmt="o", capsize=6, ms=8)
    ok = runs[(runs.point == i) & (runs.status == "success")].slower_arrival_time
    if len(ok):
        ax2.hist(ok, bins=30, alpha=0.5, label=f"{label} ({len(ok)} successes)")
ax1.set_xticks(range(len(check_table)), check_table.index)
ax1.set_ylabel("success [%] (Wilson 95 %)")
ax1.set_xlim(-0.5, len(check_table) - 0.5)
ax2.set_xlabel("slower robot's arrival time [s] (successful runs)")
ax2.set_ylabel("runs")
ax2.legend(fontsize=8)
fig.suptitle(f"Fresh seeds (mc.seed={FRESH_SEED}), {MC_RUNS + 1} runs per setting, {SCENARIO}", fontsize=11)
show(fig, "fresh_seed_check.png")

d, t = check_table.loc["default"], check_table.loc["tuned"]
overlap = not (t.success_ci_low > d.success_ci_high or d.success_ci_low > t.success_ci_high)
finding = (f"tuned {result.best} vs default {result.initial}: success {t.success_pct:.1f} % "
           f"[{t.success_ci_low:.1f}, {t.success_ci_high:.1f}] vs {d.success_pct:.1f} % "
           f"[{d.success_ci_low:.1f}, {d.success_ci_high:.1f}] (intervals {'overlap' if overlap else 'do not overlap'}); "
           f"slower robot's mean arrival over successes {t.slower_arrival_mean:.3f} s vs {d.slower_arrival_mean:.3f} s.")
print(finding)
with open(os.path.join(OUT, "findings.txt"), "w") as handle:
    handle.write(finding + "\n")
