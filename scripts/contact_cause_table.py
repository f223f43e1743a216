"""The first contacts by cause (docs/barriers.md, "Why contacts happen") from the sweeps of
sweeps/contact_causes.sh.

Usage: ``python scripts/contact_cause_table.py OUT_DIR``. One row per sweep (``GAME-VARIANT`` directory):
runs, runs with a contact (robot-robot / obstacle), the first contacts by cause (lpjax.sim.contact's
rule, recomputed from the runs' ``contact_*`` columns), successes, deadlocks, the closest centres [m], and
the runs with an infeasible QP step.
"""

import pathlib
import sys

import pandas as pd

from lpjax.sim.contact import CAUSES, contact_cause


def causes(runs: pd.DataFrame) -> pd.Series:
    return pd.Series(contact_cause(runs.contact_robot, runs.contact_partner, runs.contact_infeasible_age,
                                   runs.contact_tracking_gap, runs.contact_partner_approach,
                                   runs.contact_breach_steps, runs.get("contact_sensed_excess")), index=runs.index)


def rows(out_dir: pathlib.Path):
    for path in sorted(out_dir.glob("*/runs.parquet")):
        runs = pd.read_parquet(path)
        game, variant = path.parent.name.split("-", 1)
        collided = runs.robot_collision | runs.obstacle_collision
        cause = causes(runs).value_counts()
        yield {"game": game, "variant": variant, "runs": len(runs), "contact": int(collided.sum()),
               "robot": int(runs.robot_collision.sum()), "obstacle": int(runs.obstacle_collision.sum()),
               **{c: int(cause.get(c, 0)) for c in CAUSES if c != "none"},
               "success": int((runs.status == "success").sum()), "deadlock": int((runs.status == "deadlock").sum()),
               "closest_m": round(float(runs.min_robot_distance.min()), 4),
               "qp_infeasible_runs": int((runs.qp_infeasible_steps > 0).sum())}


def main(argv: list[str]) -> None:
    if len(argv) != 1:
        raise SystemExit("usage: python scripts/contact_cause_table.py OUT_DIR")
    table = pd.DataFrame(list(rows(pathlib.Path(argv[0]))))
    if table.empty:
        raise SystemExit(f"{argv[0]}: no */runs.parquet (run sweeps/contact_causes.sh first)")
    print("| " + " | ".join(table.columns) + " |")
    print("|" + "---|" * len(table.columns))
    for row in table.itertuples(index=False):
        print("| " + " | ".join(str(v) for v in row) + " |")


if __name__ == "__main__":
    main(sys.argv[1:])
