"""Side views of a recorded 3-D run (window_3d): ``python scripts/window_side_view.py RUN_DIR OUT.png``.

lpjax.plot draws runs from above (x-y), where window_3d's wall is a line; this draws the first
recorded run in the wall's plane (x-z, seen along y) and from the side (y-z), with the spheres as
circles of their radius, the starts (rings) and the goals (stars). docs/scenarios.md shows it.
"""

import sys

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from lpjax.figures.plots import load_run  # noqa: E402


def main(run_dir: str, out: str) -> None:
    results = load_run(run_dir)
    record = results.records[0]
    scenario = results.config[0]["scenario"]
    centers, radius = np.asarray(scenario["obstacles"]["centers"]), scenario["obstacles"]["radii"]
    starts, goals = np.asarray(scenario["starts"]), np.asarray(scenario["goals"])
    position = record.position[0]  # (step, robot, xyz) [m]
    fig, axes = plt.subplots(1, 2, figsize=(11, 5))
    for ax, (a, b, title) in zip(axes, [(0, 2, "x-z (the wall's plane y = 0, seen along y)"), (1, 2, "y-z (side)")]):
        for centre in centers:
            ax.add_patch(plt.Circle((centre[a], centre[b]), radius, color="0.8", ec="0.5"))
        for i in range(position.shape[1]):
            ax.plot(position[:, i, a], position[:, i, b], color=f"C{i}", label=f"robot {i}")
            ax.plot(*starts[i, [a, b]], "o", mfc="none", color=f"C{i}")
            ax.plot(*goals[i, [a, b]], "*", ms=12, color=f"C{i}")
        ax.set_aspect("equal")
        ax.set_title(title)
        ax.set_xlabel("xyz"[a] + " [m]")
        ax.set_ylabel("z [m]")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle(f"{scenario['name']}: run {int(record.run[0])} ({record.rows.status.iloc[0]})")
    fig.savefig(out, dpi=80, bbox_inches="tight")


if __name__ == "__main__":
    main(*sys.argv[1:3])
