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
# # Global sensitivity: Sobol indices
#
# First- and total-order Sobol indices (with bootstrap 95 % confidence half-widths) of the success
# probability, the slower robot's arrival time [s] (a robot that did not arrive counted at the time
# limit) and the mean minimum robot distance [m], over the box `lpjax.studies.global_sensitivity.DEFAULT_BOUNDS`
# of (ℓ_thresh, ζ, δ, α0, α1, start noise). The design is SALib's Saltelli sampling (scrambled Sobol'
# sequence, N (D + 2) samples); every sample is one point of dynamic keys, so `lpjax.run_points` runs a
# game's whole design as one compiled program. The analysis is `lpjax.studies.global_sensitivity`; this
# notebook only calls it and draws the table.

# %% tags=["parameters"]
N = 64  # base sample size, a power of 2 (8 N points per game: N (D + 2), D the 6 keys)
RUNS = 15  # perturbed runs per point (+1 nominal)
STEPS = None  # control steps (None: the default 400)
SCENARIOS = ["intersection", "doorway"]
FIDELITY = "paper"
NUM_RESAMPLES = 1000  # bootstrap resamples of the confidence intervals
OUT = "outputs/global_sensitivity"

# %%
import functools
import os

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from lpjax.studies import global_sensitivity as gs
from lpjax.figures import plots

os.makedirs(OUT, exist_ok=True)
print("box:", gs.DEFAULT_BOUNDS)
tables, designs = {}, {}
for scenario in SCENARIOS:
    base = [f"scenario={scenario}", f"fidelity={FIDELITY}"] + ([f"sim.steps={STEPS}"] if STEPS else [])
    result = gs.sobol(base, n=N, runs=RUNS, num_resamples=NUM_RESAMPLES)
    # the results' points are the design's rows, in order
    assert np.allclose(result["results"].points[list(gs.DEFAULT_BOUNDS)].to_numpy(), result["design"].to_numpy())
    tables[scenario], designs[scenario] = result["indices"], result
    print(f"{scenario}: {len(result['design'])} points x {RUNS + 1} runs in {result['seconds']:.0f} s; "
          f"outputs over the design: " + ", ".join(f"{c} {result['outputs'][c].min():.3g}…{result['outputs'][c].max():.3g}"
                                                   for c in gs.OUTPUTS))
table = pd.concat(tables, names=["scenario"])
table.to_csv(os.path.join(OUT, "sobol_indices.csv"))
with pd.option_context("display.width", 160, "display.precision", 3):
    print(table.drop(columns="variance").to_string())


show = functools.partial(plots.save_and_show, directory=OUT)  # save a figure into OUT and display it


# %% [markdown]
# ## The indices
#
# A bar per key: first order S1 (filled) and total order ST (hatched) with their confidence
# half-widths; a panel per output and game. An output that is constant over the design has no
# variance to apportion (no bars, said in the panel).

# %%
keys = list(gs.DEFAULT_BOUNDS)
fig = Figure(figsize=(4.6 * len(gs.OUTPUTS), 3.4 * len(SCENARIOS)), layout="constrained")
axes = fig.subplots(len(SCENARIOS), len(gs.OUTPUTS), squeeze=False)
x = np.arange(len(keys))
for r, scenario in enumerate(SCENARIOS):
    for c, output in enumerate(gs.OUTPUTS):
        ax, t = axes[r, c], tables[scenario].loc[output].reindex(keys)
        if t["S1"].isna().all():
            ax.text(0.5, 0.5, f"constant over the design\n(variance {t['variance'].iloc[0]:.2g})", ha="center",
                    va="center", transform=ax.transAxes)
        else:
            ax.bar(x - 0.2, t["S1"], 0.4, yerr=t["S1_conf"], capsize=2, color="tab:blue", label="S1")
            ax.bar(x + 0.2, t["ST"], 0.4, yerr=t["ST_conf"], capsize=2, color="tab:orange", hatch="//", label="ST")
        ax.axhline(0, color="k", lw=0.5)
        ax.set_xticks(x, [k.split(".")[-1] for k in keys], rotation=30, fontsize=8)
        ax.set_title(f"{scenario}: {output}", fontsize=9)
        ax.set_ylim(-0.2, 1.1)
axes[0, 0].legend(fontsize=7)
fig.suptitle(f"Sobol indices (N = {N}, {RUNS + 1} runs per point, bars: 95 % bootstrap half-widths)", fontsize=11)
show(fig, "sobol_indices.png")

# %% [markdown]
# ## Ranking
#
# Per game and output, the keys by total-order index, and those whose ST interval lies above zero.

# %%
lines = []
for scenario in SCENARIOS:
    for output in gs.OUTPUTS:
        t = tables[scenario].loc[output]
        if t["ST"].isna().all():
            lines.append(f"{scenario} / {output}: constant over the design; no indices.")
            continue
        order = t.sort_values("ST", ascending=False)
        clear = [k for k, row in order.iterrows() if row.ST - row.ST_conf > 0]
        lines.append(f"{scenario} / {output}: by ST " + ", ".join(f"{k} {row.ST:.2f}±{row.ST_conf:.2f}"
                                                                   for k, row in order.iterrows())
                     + f"; ST above 0 beyond its interval: {', '.join(clear) or 'none'}; sum S1 = {t.S1.sum():.2f}.")
print("\n".join(lines))
with open(os.path.join(OUT, "findings.txt"), "w") as handle:
    handle.write("\n".join(lines) + "\n")
