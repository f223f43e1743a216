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
# # Safety margin: δ, α0, α1
#
# The barrier's safety distance δ [m] and its class-K gains α0 [1/s²], α1 [1/s] against collisions,
# the minimum distances (`min_robot_distance`: closest centre distance between the robots;
# `min_obstacle_clearance`: closest centre distance to a static point, both [m]) and the slower
# robot's arrival time [s]: the study `sweeps/cbf_margins.args`, both games, `fidelity=paper`.
# A robot body has radius 0.1 m (`metrics.collision_distance` = 0.2 m between centres).

# %% tags=["parameters"]
RUNS = None  # perturbed runs per point (+1 nominal); None: the study's mc.runs
CHANGES = {}  # study key -> override value text (the test size), e.g. {"cbf.delta": "0.08,0.12"}
STEPS = None  # control steps (None: the study's / the default)
OUT = "outputs/safety_margin"

# %%
import functools
import os
import time

import matplotlib
import numpy as np
from matplotlib.figure import Figure

import lpjax
from lpjax.figures import plots
from lpjax.studies import named as studies

os.makedirs(OUT, exist_ok=True)
overrides = studies.overrides("cbf_margins", CHANGES, runs=RUNS, steps=STEPS)
print("study:", " ".join(overrides))
started = time.perf_counter()
grid = lpjax.run(overrides)
print(f"{len(grid.runs)} runs at {len(grid.points)} points in {time.perf_counter() - started:.0f} s")


show = functools.partial(plots.save_and_show, directory=OUT)  # save a figure into OUT and display it


# %% [markdown]
# ## Collisions over α0 × α1, one panel row per δ and game

# %%
show(plots.heatmap_figure(grid, x_key="cbf.alpha0", y_key="cbf.alpha1", statuses=["success", "collision"]),
     "rates_alpha_heatmap.png")

# %% [markdown]
# ## Collisions, minimum distances and time against δ
#
# Per point, over its runs: the collision rate [%], the smallest `min_robot_distance` and `min_obstacle_clearance` (the worst
# run) and their means, and the slower robot's arrival time over the successful runs; against δ,
# a line per (α0, α1), a column per game. Dotted: the contact distances (0.2 m between robot centres,
# 0.1 m from a robot centre to an obstacle).

# %%
runs = grid.runs.copy()
runs["slower_arrival_time"] = runs.filter(regex=r"^arrival_time_\d+$").max(axis=1).where(runs.status == "success")
keys = ["scenario", "cbf.delta", "cbf.alpha0", "cbf.alpha1"]
per_point = runs.groupby(keys).agg(
    runs=("status", "size"),
    collisions=("status", lambda s: int((s == "collision").sum())),
    worst_robot_distance=("min_robot_distance", "min"), mean_robot_distance=("min_robot_distance", "mean"),
    worst_obstacle_clearance=("min_obstacle_clearance", "min"),
    mean_obstacle_clearance=("min_obstacle_clearance", "mean"),
    slower_arrival_time=("slower_arrival_time", "mean")).reset_index()
per_point.to_csv(os.path.join(OUT, "per_point.csv"), index=False)
scenarios = list(per_point.scenario.unique())
gains = per_point[["cbf.alpha0", "cbf.alpha1"]].drop_duplicates().sort_values(["cbf.alpha0", "cbf.alpha1"])
per_point["collision_pct"] = 100.0 * per_point.collisions / per_point.runs
columns = [("collision_pct", "collisions [% of runs]", None),
           ("worst_robot_distance", "worst min robot distance [m]", 0.2),
           ("worst_obstacle_clearance", "worst min obstacle clearance [m]", 0.1),
           ("slower_arrival_time", "slower robot's arrival [s] (successes)", None)]
fig = Figure(figsize=(4.2 * len(scenarios) + 2.5, 3.2 * len(columns)), layout="constrained")
axes = fig.subplots(len(columns), len(scenarios), squeeze=False)
colors = matplotlib.colormaps["viridis"](np.linspace(0, 0.9, len(gains)))
for c, scenario in enumerate(scenarios):
    frame = per_point[per_point.scenario == scenario]
    for r, (column, label, contact) in enumerate(columns):
        ax = axes[r, c]
        for color, (a0, a1) in zip(colors, gains.itertuples(index=False)):
            line = frame[(frame["cbf.alpha0"] == a0) & (frame["cbf.alpha1"] == a1)].sort_values("cbf.delta")
            ax.plot(line["cbf.delta"], line[column], "o-", color=color, ms=3, lw=1, label=f"α0={a0:g}, α1={a1:g}")
        if contact is not None:
            ax.axhline(contact, color="k", ls=":", lw=1)
        if frame[column].isna().all():
            ax.text(0.5, 0.5, "no successful run", ha="center", va="center", transform=ax.transAxes)
        ax.set_xlabel("δ [m]")
        ax.set_ylabel(label)
        ax.set_title(scenario, fontsize=10)
        ax.grid(True, lw=0.3, alpha=0.5)
axes[0, -1].legend(fontsize=6, ncol=2, loc="center left", bbox_to_anchor=(1.02, 0.5))
fig.suptitle("Collisions, minimum distances (worst run per point) and time against δ", fontsize=11)
show(fig, "distances_time.png")

# %% [markdown]
# ## What the grid says
#
# Computed per game: the collision-free points (no collision in any run) and, among them, the fastest;
# the correlation of δ with the worst robot distance.

# %%
lines = []
for scenario in scenarios:
    frame = per_point[per_point.scenario == scenario]
    free = frame[frame.collisions == 0]
    lines.append(f"{scenario}: {len(free)} of {len(frame)} points without a collision in {int(frame.runs.iloc[0])} runs"
                 f"; collisions per point {frame.collisions.min()}…{frame.collisions.max()}.")
    fewest = frame.loc[frame.collisions.idxmin()]
    lines.append(f"    fewest collisions: δ={fewest['cbf.delta']:g}, α0={fewest['cbf.alpha0']:g}, α1={fewest['cbf.alpha1']:g}: "
                 f"{int(fewest.collisions)} of {int(fewest.runs)} runs, worst robot distance "
                 f"{fewest.worst_robot_distance:.3f} m, worst obstacle clearance {fewest.worst_obstacle_clearance:.3f} m, "
                 f"slower robot {fewest.slower_arrival_time:.2f} s over its successes.")
    if len(free) and free.slower_arrival_time.notna().any():
        best = free.loc[free.slower_arrival_time.idxmin()]
        lines.append(f"    fastest collision-free point: δ={best['cbf.delta']:g}, α0={best['cbf.alpha0']:g}, "
                     f"α1={best['cbf.alpha1']:g}: slower robot {best.slower_arrival_time:.2f} s, worst robot distance "
                     f"{best.worst_robot_distance:.3f} m, worst obstacle clearance {best.worst_obstacle_clearance:.3f} m.")
    if frame["cbf.delta"].nunique() > 1:
        corr = np.corrcoef(frame["cbf.delta"], frame.worst_robot_distance)[0, 1]
        lines.append(f"    correlation of δ with the worst robot distance over the grid: {corr:+.2f}.")
print("\n".join(lines))
with open(os.path.join(OUT, "findings.txt"), "w") as handle:
    handle.write("\n".join(lines) + "\n")
