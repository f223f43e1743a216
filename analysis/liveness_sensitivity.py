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
# # Liveness sensitivity: ℓ_thresh × ζ
#
# Success, collision and deadlock rates, the slower robot's arrival time and the smoothness
# (`region_dspeed`, |ΔV| per step in the constrained region) over a grid of the liveness threshold
# ℓ_thresh [rad] and the speed ratio ζ, for both games (doorway, intersection) and both presets
# (`fidelity=paper`, `fidelity=reference`): the study `sweeps/liveness_phase.args`.
#
# The paper's Theorem 1 says a symmetric game needs ζ ≥ 2 and sets ℓ_thresh = π/4 − atan(1/ζ)
# (0.32 rad at ζ = 2). The phase diagrams below carry that curve and the line ζ = 2; the points on the
# curve itself (ℓ_thresh following ζ) are run as well, and the text printed at the end says where
# success breaks in the data. Every statement about the results is computed by the code.

# %% tags=["parameters"]
RUNS = None  # perturbed runs per point (+1 nominal); None: the study's mc.runs
CHANGES = {}  # study key -> override value text, e.g. {"liveness.zeta": "1.5,3"} (the test size)
STEPS = None  # control steps per run (None: the study's / the default 400)
SUCCESS_LEVEL = 50.0  # [%] a point "works" when its success rate is at least this
OUT = "outputs/liveness_sensitivity"

# %%
import functools
import math
import os
import time

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

import lpjax
from lpjax.figures import plots
from lpjax.studies import named as studies
from lpjax.liveness.pairwise import threshold_from_zeta

os.makedirs(OUT, exist_ok=True)
overrides = studies.overrides("liveness_phase", CHANGES, runs=RUNS, steps=STEPS)
print("study:", " ".join(overrides))
started = time.perf_counter()
grid = lpjax.run(overrides)
print(f"{len(grid.runs)} runs at {len(grid.points)} points in {time.perf_counter() - started:.0f} s")


# %% [markdown]
# ## Rates over the grid
#
# `lpjax.figures.plots.heatmap_figure`: each cell a rate with its Wilson 95 % interval; a row of panels per
# game and preset.

# %%
show = functools.partial(plots.save_and_show, directory=OUT)  # save a figure into OUT and display it


show(plots.heatmap_figure(grid, x_key="liveness.zeta", y_key="liveness.thresh"), "rates_heatmap.png")

# %% [markdown]
# ## Time and smoothness
#
# Per point: the slower robot's arrival time [s] (the later of the two robots' `arrival_time_<i>`),
# averaged over the successful runs, and `region_dspeed` [m/s per step] averaged over robots and runs.

# %%
runs = grid.runs.copy()
arrivals = runs.filter(regex=r"^arrival_time_\d+$")
runs["slower_arrival_time"] = arrivals.max(axis=1).where(runs.status == "success")
runs["dspeed"] = runs.filter(regex=r"^region_dspeed_\d+$").mean(axis=1)
panels = ["scenario", "fidelity"]
keys = panels + ["liveness.thresh", "liveness.zeta"]
per_point = grid.summary[keys + ["success_pct", "collision_pct", "deadlock_pct"]].merge(
    runs.groupby(keys)[["slower_arrival_time", "dspeed"]].mean().reset_index(), on=keys)
per_point.to_csv(os.path.join(OUT, "per_point.csv"), index=False)
combos = per_point[panels].drop_duplicates().values.tolist()
zetas = sorted(per_point["liveness.zeta"].unique())
threshes = sorted(per_point["liveness.thresh"].unique())


def edges(values):
    values = np.asarray(values, float)
    if len(values) == 1:
        return np.array([values[0] - 0.5, values[0] + 0.5])
    mid = (values[1:] + values[:-1]) / 2
    return np.concatenate([[2 * values[0] - mid[0]], mid, [2 * values[-1] - mid[-1]]])


def theorem_curve(ax):
    z = np.linspace(min(zetas), max(zetas), 200)
    ax.plot(z, [threshold_from_zeta(v) for v in z], "w-", lw=2.2)
    ax.plot(z, [threshold_from_zeta(v) for v in z], "k--", lw=1.2, label="Theorem 1: π/4 − atan(1/ζ)")
    if min(zetas) <= 2 <= max(zetas):
        ax.axvline(2.0, color="k", lw=1, ls=":", label="ζ = 2")


def phase_figure(column, label, cmap, vmin=None, vmax=None):
    fig = Figure(figsize=(4.6 * len(combos), 3.8), layout="constrained")
    axes = fig.subplots(1, len(combos), squeeze=False)[0]
    for ax, (scenario, fidelity) in zip(axes, combos):
        frame = per_point[(per_point.scenario == scenario) & (per_point.fidelity == fidelity)]
        table = frame.pivot(index="liveness.thresh", columns="liveness.zeta", values=column)
        table = table.reindex(index=threshes, columns=zetas).to_numpy(float)
        image = ax.pcolormesh(edges(zetas), edges(threshes), np.ma.masked_invalid(table), cmap=cmap, vmin=vmin,
                              vmax=vmax)
        if not np.isfinite(table).any():
            ax.text(0.5, 0.5, "no value at any point\n(no successful run)", ha="center", va="center",
                    transform=ax.transAxes, fontsize=9)
        theorem_curve(ax)
        ax.set_xlabel("ζ")
        ax.set_ylabel("ℓ_thresh [rad]")
        ax.set_title(f"{scenario}, fidelity={fidelity}", fontsize=10)
        fig.colorbar(image, ax=ax, label=label, shrink=0.9)
    axes[0].legend(fontsize=7, loc="upper left")
    fig.suptitle(f"{label} over ℓ_thresh × ζ (white cells: no value)", fontsize=11)
    return fig


show(phase_figure("success_pct", "success [%]", "Greens", 0, 100), "phase_success.png")
show(phase_figure("slower_arrival_time", "slower robot's arrival [s] (successful runs)", "viridis"),
     "phase_time.png")
show(phase_figure("dspeed", "region_dspeed [m/s per step]", "magma"), "phase_dspeed.png")

# %% [markdown]
# ## On the theorem's curve
#
# The same ζ values with ℓ_thresh = π/4 − atan(1/ζ) set explicitly (so the `reference` preset, whose
# own threshold is 0.3, follows the curve too): `lpjax.run_points`, one compiled program per game and
# preset.

# %%
curve = pd.DataFrame([(s, f, threshold_from_zeta(z), z) for s, f in combos for z in zetas],
                     columns=["scenario", "fidelity", "liveness.thresh", "liveness.zeta"])
base = [o for o in overrides if studies.key_of(o) not in ("scenario", "fidelity", "liveness.thresh", "liveness.zeta")
        and studies.key_of(o) != "mc.runs"]
on_curve = lpjax.run_points(base, curve, runs=int(grid.config[0]["mc"]["runs"]))
curve_summary = on_curve.summary
curve_summary.to_csv(os.path.join(OUT, "on_curve_summary.csv"), index=False)
# rates against ζ, a line per game and preset, Wilson 95 % bands (ℓ_thresh moves with ζ here, so
# lpjax.figures.plots.rates_figure would treat it as a second swept key)
statuses = ["success", "collision", "deadlock"]
fig = Figure(figsize=(4.3 * len(statuses) + 2.8, 3.8), layout="constrained")
axes = fig.subplots(1, len(statuses), sharey=True)
for c, (scenario, fidelity) in enumerate(combos):
    frame = curve_summary[(curve_summary.scenario == scenario) & (curve_summary.fidelity == fidelity)]
    frame = frame.sort_values("liveness.zeta")
    for ax, status in zip(axes, statuses):
        color = plots.ROBOT_COLORS[c % len(plots.ROBOT_COLORS)]
        ax.plot(frame["liveness.zeta"], frame[f"{status}_pct"], "o-", color=color, ms=4,
                label=f"{scenario}, fidelity={fidelity}")
        ax.fill_between(frame["liveness.zeta"], frame[f"{status}_ci_low"], frame[f"{status}_ci_high"], color=color,
                        alpha=0.2, lw=0)
for ax, status in zip(axes, statuses):
    ax.axvline(2.0, color="k", ls=":", lw=1)
    ax.set_title(status, fontsize=10)
    ax.set_xlabel("ζ (ℓ_thresh = π/4 − atan(1/ζ))")
    ax.set_ylim(-3, 103)
    ax.grid(True, lw=0.3, alpha=0.5)
axes[0].set_ylabel("% of runs (Wilson 95 % band)")
axes[-1].legend(fontsize=7, loc="center left", bbox_to_anchor=(1.02, 0.5))
fig.suptitle(f"On Theorem 1's curve ({int(curve_summary.runs.iloc[0])} runs per point)", fontsize=11)
show(fig, "on_curve_rates.png")

# %% [markdown]
# ## Where does success break?
#
# For each game and preset, computed from the tables above (a point works when its success rate is
# at least `SUCCESS_LEVEL`):
#
# - on the curve: the smallest ζ from which every larger ζ on the grid works, against the theorem's 2;
# - on the grid, per ζ: the range of ℓ_thresh that works, and whether the theorem's ℓ_thresh(ζ) lies in it;
# - the paper's point (ζ = 2, ℓ_thresh = 0.32 rad) on the curve.

# %%
def smallest_working_tail(frame, key):
    """The smallest value v of key such that every point with key >= v works (None if the largest fails)."""
    frame = frame.sort_values(key)
    works = (frame["success_pct"] >= SUCCESS_LEVEL).to_numpy()
    if not works[-1]:
        return None
    last_fail = np.flatnonzero(~works)
    return float(frame[key].iloc[last_fail[-1] + 1]) if len(last_fail) else float(frame[key].iloc[0])


findings = []
for scenario, fidelity in combos:
    name = f"{scenario}, fidelity={fidelity}"
    c = curve_summary[(curve_summary.scenario == scenario) & (curve_summary.fidelity == fidelity)]
    tail = smallest_working_tail(c, "liveness.zeta")
    rates = ", ".join(f"ζ={z:g}: {p:.0f} %" for z, p in zip(c["liveness.zeta"], c["success_pct"]))
    if tail is None:
        findings.append(f"{name}: on the curve the largest ζ ({max(zetas):g}) does not reach {SUCCESS_LEVEL:.0f} % "
                        f"success ({rates}); success never holds on this grid.")
    else:
        relation = "below" if tail < 2 else ("at" if tail == 2 else "above")
        findings.append(f"{name}: on the curve success ≥ {SUCCESS_LEVEL:.0f} % for every ζ ≥ {tail:g} "
                        f"({relation} the theorem's 2; {rates}).")
    frame = per_point[(per_point.scenario == scenario) & (per_point.fidelity == fidelity)]
    for z in zetas:
        col = frame[frame["liveness.zeta"] == z].sort_values("liveness.thresh")
        ok = col.loc[col.success_pct >= SUCCESS_LEVEL, "liveness.thresh"]
        theorem = threshold_from_zeta(z)
        if len(ok):
            inside = ok.min() <= theorem <= ok.max()
            findings.append(f"    ζ={z:g}: ℓ_thresh working on the grid: {ok.min():.2f} … {ok.max():.2f} rad "
                            f"({len(ok)} of {len(col)} values); theorem's {theorem:.3f} rad is "
                            f"{'inside' if inside else 'outside'} that range.")
        else:
            findings.append(f"    ζ={z:g}: no ℓ_thresh on the grid works (best {col.success_pct.max():.0f} %).")
    paper = c[np.isclose(c["liveness.zeta"], 2.0)]
    if len(paper):
        row = paper.iloc[0]
        findings.append(f"    paper's point ζ=2, ℓ_thresh={threshold_from_zeta(2.0):.3f}: success {row.success_pct:.0f} % "
                        f"[{row.success_ci_low:.0f}, {row.success_ci_high:.0f}], collision {row.collision_pct:.0f} %, "
                        f"deadlock {row.deadlock_pct:.0f} % ({int(row.runs)} runs).")
print("\n".join(findings))
with open(os.path.join(OUT, "findings.txt"), "w") as handle:
    handle.write("\n".join(findings) + "\n")
