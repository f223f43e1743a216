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
# # Gradients through the simulator
#
# `lpjax.sensitivity.jacobian` (reverse mode through the rollout, docs/sensitivity.md) of the slower
# robot's `arrival_time_surrogate` [s], `soft_min_robot_distance` and `soft_min_obstacle_clearance`
# [m] in ζ, δ [m], α0 [1/s²], α1 [1/s], against `lpjax.sensitivity.finite_difference` (central
# quotients of the same runs), at several ζ (ℓ_thresh following π/4 − atan(1/ζ), so d/dζ includes the
# threshold's move), float64, the gradient mode's relaxations on. Then what the derivatives say about
# the paper's choice ζ = 2.

# %% tags=["parameters"]
RUNS = 15  # perturbed runs (+1 nominal)
STEPS = 400  # control steps
ZETAS = [1.5, 1.75, 2.0, 2.5, 3.0, 4.0]  # the ζ values to differentiate at
SCENARIOS = ["intersection", "doorway"]
OUT = "outputs/gradients"

# %%
import functools
import os
import time

import matplotlib
import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from lpjax.figures import plots
from lpjax.studies import sensitivity
from lpjax.studies import tuning

os.makedirs(OUT, exist_ok=True)
OUTCOMES = list(tuning.OUTCOMES)  # the tuning notebook's outcomes and keys: one compiled program for both
KEYS = list(tuning.DEFAULT_BOUNDS)
UNITS = {"arrival_time_surrogate": "s", "soft_min_robot_distance": "m", "soft_min_obstacle_clearance": "m"}
KEY_UNITS = {"liveness.zeta": "1", "cbf.delta": "m", "cbf.alpha0": "1/s²", "cbf.alpha1": "1/s"}


show = functools.partial(plots.save_and_show, directory=OUT)  # save a figure into OUT and display it


rows, per_run = [], {}
started = time.perf_counter()
for scenario in SCENARIOS:
    base = [f"scenario={scenario}", "sim.dtype=float64", f"sim.steps={STEPS}"]
    start = tuning.defaults(base, KEYS)  # every key set explicitly, as tune() sets them
    for zeta in ZETAS:
        overrides = base + tuning.point_overrides({**start, "liveness.zeta": zeta})
        jac = sensitivity.jacobian(overrides, OUTCOMES, KEYS, runs=RUNS)
        fd = sensitivity.finite_difference(overrides, OUTCOMES, KEYS, runs=RUNS)
        per_run[scenario, zeta] = (jac.attrs["per_run"], fd)
        values = jac.attrs["values"]
        for outcome in OUTCOMES:
            for key in KEYS:
                g = jac.loc[(outcome, key)]
                q = fd[(outcome, key)]
                rows.append({"scenario": scenario, "zeta": zeta, "outcome": outcome, "key": key,
                             "value": values[outcome].mean(), "value_sem": values[outcome].sem(),
                             "gradient": g["mean"], "gradient_sem": g["sem"], "quotient": q.mean(),
                             "relative_error": abs(g["mean"] - q.mean()) / max(abs(q.mean()), 1e-12)})
table = pd.DataFrame(rows)
table.to_csv(os.path.join(OUT, "gradient_vs_quotient.csv"), index=False)
print(f"{len(SCENARIOS) * len(ZETAS)} points, {RUNS + 1} runs each, in {time.perf_counter() - started:.0f} s")
reference_zeta = 2.0 if 2.0 in ZETAS else ZETAS[len(ZETAS) // 2]
with pd.option_context("display.width", 160, "display.precision", 4):
    print(table[table.zeta == reference_zeta].drop(columns=["zeta"]).to_string(index=False))

# %% [markdown]
# ## Gradient against difference quotient, run by run
#
# At the reference ζ: each run's reverse-mode derivative against its own central quotient, a panel per
# outcome, a colour per key (symmetric-log axes; the diagonal is agreement).

# %%
colors = dict(zip(KEYS, matplotlib.colormaps["tab10"](np.arange(len(KEYS)))))
fig = Figure(figsize=(4.2 * len(OUTCOMES), 3.8 * len(SCENARIOS)), layout="constrained")
axes = fig.subplots(len(SCENARIOS), len(OUTCOMES), squeeze=False)
for r, scenario in enumerate(SCENARIOS):
    grads, fd = per_run[scenario, reference_zeta]
    for c, outcome in enumerate(OUTCOMES):
        ax = axes[r, c]
        spread = []
        for key in KEYS:
            x, y = fd[(outcome, key)].to_numpy(), grads[(outcome, key)].to_numpy()
            ax.scatter(x, y, s=12, color=colors[key], label=key)
            spread += [x, y]
        spread = np.concatenate(spread)
        lim = max(np.abs(spread).max(), 1e-9) * 1.3
        ax.plot([-lim, lim], [-lim, lim], "k-", lw=0.6)
        ax.set_xscale("symlog", linthresh=lim * 1e-3)
        ax.set_yscale("symlog", linthresh=lim * 1e-3)
        ax.set_xlabel("central difference quotient")
        ax.set_ylabel("reverse-mode gradient")
        ax.set_title(f"{scenario}: d {outcome} [{UNITS[outcome]} per key unit]", fontsize=9)
axes[0, 0].legend(fontsize=7)
fig.suptitle(f"Per-run derivatives at ζ = {reference_zeta:g} ({RUNS + 1} runs, {STEPS} steps, float64)", fontsize=11)
show(fig, "gradient_vs_quotient.png")

# %% [markdown]
# ## Along ζ
#
# Top: each outcome's mean over the runs against ζ, with the tangent the mean gradient gives at every
# ζ. Bottom: d outcome / dζ from the gradient (± its standard error over the runs), from the central
# quotients, and the secant slope between neighbouring ζ of the means (an independent, coarse check
# of the derivative's sign and size).

# %%
fig = Figure(figsize=(4.3 * len(OUTCOMES), 6.4 * len(SCENARIOS)), layout="constrained")
axes = fig.subplots(2 * len(SCENARIOS), len(OUTCOMES), squeeze=False)
for s, scenario in enumerate(SCENARIOS):
    for c, outcome in enumerate(OUTCOMES):
        sub = table[(table.scenario == scenario) & (table.outcome == outcome) & (table.key == "liveness.zeta")]
        sub = sub.sort_values("zeta")
        top, bottom = axes[2 * s, c], axes[2 * s + 1, c]
        top.errorbar(sub.zeta, sub.value, yerr=sub.value_sem, fmt="o-", color="k", ms=4, lw=1, capsize=2)
        span = 0.12 * (max(ZETAS) - min(ZETAS)) if len(ZETAS) > 1 else 0.2
        for z, v, g in zip(sub.zeta, sub.value, sub.gradient):
            top.plot([z - span, z + span], [v - g * span, v + g * span], color="tab:red", lw=1.4)
        top.axvline(2.0, color="0.5", ls=":", lw=1)
        top.set_ylabel(f"{outcome} [{UNITS[outcome]}]", fontsize=8)
        top.set_title(f"{scenario}: mean ± sem, red: gradient tangents", fontsize=9)
        bottom.errorbar(sub.zeta, sub.gradient, yerr=sub.gradient_sem, fmt="o-", color="tab:red", ms=4, lw=1.2,
                        capsize=2, label="gradient ± sem")
        bottom.plot(sub.zeta, sub.quotient, "x", color="k", ms=7, label="central quotient")
        if len(sub) > 1:
            z = sub.zeta.to_numpy()
            secant = np.diff(sub.value.to_numpy()) / np.diff(z)
            bottom.plot((z[1:] + z[:-1]) / 2, secant, "s--", color="tab:blue", ms=4, lw=0.8, label="secant of means")
        bottom.axhline(0, color="0.5", lw=0.6)
        bottom.axvline(2.0, color="0.5", ls=":", lw=1)
        bottom.set_xlabel("ζ")
        bottom.set_ylabel(f"d {outcome} / dζ [{UNITS[outcome]}]", fontsize=8)
axes[1, 0].legend(fontsize=7)
show(fig, "along_zeta.png")

# %% [markdown]
# ## What the derivatives say about ζ = 2
#
# Printed from the table: the derivatives at the reference ζ, their agreement with the quotients, and
# the first-order change of each outcome if ζ were raised by 0.5.

# %%
lines = []
for scenario in SCENARIOS:
    at = table[(table.scenario == scenario) & (table.zeta == reference_zeta)]
    worst = at.relative_error.max()
    lines.append(f"{scenario}, ζ={reference_zeta:g}: gradient and quotient means agree to a relative "
                 f"{worst:.1e} at worst over {len(at)} (outcome, key) pairs.")
    for outcome in OUTCOMES:
        row = at[(at.outcome == outcome) & (at.key == "liveness.zeta")].iloc[0]
        sign = "significantly " if abs(row.gradient) > 2 * row.gradient_sem else "not significantly (|mean| < 2 sem) "
        direction = "up" if row.gradient > 0 else "down"
        lines.append(f"    d {outcome}/dζ = {row.gradient:+.4g} ± {row.gradient_sem:.2g} {UNITS[outcome]} per unit ζ "
                     f"({sign}{direction}); +0.5 in ζ: {0.5 * row.gradient:+.3g} {UNITS[outcome]} to first order "
                     f"(mean {row.value:.4g} {UNITS[outcome]}).")
    for key in KEYS[1:]:
        row = at[(at.outcome == "arrival_time_surrogate") & (at.key == key)].iloc[0]
        lines.append(f"    d arrival_time_surrogate/d {key} = {row.gradient:+.4g} ± {row.gradient_sem:.2g} "
                     f"s per {KEY_UNITS[key]}")
# the pathwise derivative (the mean of each run's gradient) against the slope of the mean itself
# between neighbouring ζ (the same runs at every ζ): the two can differ where a run's outcome jumps
# between the grid's ζ values, as a pathwise derivative does not see a jump, or where the outcome
# curves between them
for scenario in SCENARIOS:
    for outcome in OUTCOMES:
        sub = table[(table.scenario == scenario) & (table.outcome == outcome) & (table.key == "liveness.zeta")]
        sub = sub.sort_values("zeta")
        if len(sub) < 2:
            continue
        z, v, g, e = (sub[c].to_numpy() for c in ("zeta", "value", "gradient", "gradient_sem"))
        secant = np.diff(v) / np.diff(z)
        ends = (g[1:] + g[:-1]) / 2
        spread = np.maximum(np.hypot(e[1:], e[:-1]) / 2, 1e-12)
        far = int((np.abs(secant - ends) > 3 * spread).sum())
        lines.append(f"{scenario} / d {outcome}/dζ: secant of the means vs the mean gradient at the interval's ends "
                     + ", ".join(f"[{a:g},{b:g}]: {sc:+.3g} vs {en:+.3g}" for a, b, sc, en in zip(z[:-1], z[1:], secant, ends))
                     + f" {UNITS[outcome]}; {far} of {len(secant)} intervals differ by more than 3 standard errors of the "
                     "mean gradient (the secant's own scatter not counted).")
print("\n".join(lines))
with open(os.path.join(OUT, "findings.txt"), "w") as handle:
    handle.write("\n".join(lines) + "\n")
