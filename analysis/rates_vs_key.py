"""Plot success / collision / deadlock rates in % (Wilson 95% intervals) against one swept key.

Usage: python analysis/rates_vs_key.py OUTPUT_DIR KEY
"""

import os
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import pandas as pd

from lpjax.sweep.results import wilson_interval


def main(output_dir: str, key: str) -> str:
    runs = pd.read_parquet(os.path.join(output_dir, "runs.parquet"))
    if key not in runs.columns:
        raise SystemExit(f"{key}: not a swept key of {output_dir} (columns: {', '.join(runs.columns)})")
    others = [c for c in runs.columns if "." in c and c != key] + [c for c in ("scenario", "controller", "fidelity")
                                                                    if c in runs and c != key]
    fig, ax = plt.subplots(figsize=(6, 4))
    for label, frame in runs.groupby(others) if others else [("", runs)]:
        for status, marker in (("success", "o"), ("collision", "x"), ("deadlock", "s")):
            rows = []
            for value, group in frame.groupby(key):
                k, n = int((group.status == status).sum()), len(group)
                low, high = wilson_interval(k, n)  # percent, as summary.csv
                rows.append((value, 100 * k / n, 100 * (k / n - low), 100 * (high - k / n)))
            values, rate, below, above = zip(*rows)
            ax.errorbar(values, rate, yerr=[below, above], marker=marker, capsize=3, label=f"{label} {status}")
    ax.set_xlabel(key)
    ax.set_ylabel("rate [%]")
    ax.legend(fontsize=7)
    path = os.path.join(output_dir, f"rates_{key}.png")
    fig.savefig(path, dpi=120, bbox_inches="tight")
    return path


if __name__ == "__main__":
    print(main(sys.argv[1], sys.argv[2]))
