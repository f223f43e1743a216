"""Plots: the top-down view of recorded runs."""

from __future__ import annotations

import numpy as np


def save_records(path: str, records: list[dict]) -> None:
    """Write recorded trajectories as plain arrays (npz, no pickle)."""
    arrays = {}
    for g, record in enumerate(records):
        r = record["records"]
        arrays[f"group{g}_run"] = np.asarray(record["run"])
        for name in r._fields:
            arrays[f"group{g}_{name}"] = np.asarray(getattr(r, name))
    np.savez_compressed(path, **arrays)


def plot_trajectories(path: str, records: list[dict], cfg) -> None:
    """Top-down (x, y) paths of every recorded run over the obstacle spheres."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 6))
    centers = np.asarray(cfg.scenario.obstacles.centers, dtype=float)
    radii = np.broadcast_to(np.asarray(cfg.scenario.obstacles.radii, dtype=float), (len(centers),))
    for c, r in zip(centers, radii):
        ax.add_patch(plt.Circle((c[0], c[1]), r, color="0.6"))
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for record in records:
        positions = record["records"].position  # (runs, T, k, 3)
        for j, run in enumerate(record["run"]):
            for i in range(positions.shape[2]):
                ax.plot(positions[j, :, i, 0], positions[j, :, i, 1], color=colors[i % len(colors)], lw=1,
                        label=f"robot {i}" if j == 0 else None)
    goals = np.asarray(cfg.scenario.goals, dtype=float)
    ax.scatter(goals[:, 0], goals[:, 1], marker="*", color="k", label="goal", zorder=3)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"{cfg.scenario.name}: {cfg.controller.name}")
    ax.legend(loc="best", fontsize=8)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)
