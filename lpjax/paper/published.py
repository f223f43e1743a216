"""The published values of the paper's Table I (livepoint-paper.tex, ``table_combined``).

Averages over the paper's 50 runs per cell (which, per reference-code.md s6, were 50 identical
deterministic runs). ``None`` is the paper's "N/A". Times are the shared clock [s]; Vel and
|dV| [u/s] are the speed and the change of speed in the constrained region. R1 is the robot the
released code does not perturb (lpjax robot 1), R2 the perturbed one (lpjax robot 0).
"""

from __future__ import annotations

COLUMNS = ("collisions", "deadlocks", "success_pct", "time_R1", "time_R2", "vel_R1", "vel_R2", "dv_R1", "dv_R2")

#: Paper method names as printed in Table I, keyed by lpjax controller name.
METHOD_NAMES = {
    "orca": "ORCA",
    "mpc_cbf": "MPC-CBF",
    "mpnet": "MPNet",
    "single": "Single",
    "lol": "LivePoint w/o Liveness",
    "livepoint": "LivePoint",
}

_NA = None

#: (scenario, controller) -> the row's values in the order of ``COLUMNS``.
TABLE_I = {
    ("doorway", "orca"): (50, 0, 0, _NA, _NA, 1.4178, 1.419, 1.971e-02, 1.975e-02),
    ("doorway", "mpc_cbf"): (50, 0, 0, _NA, _NA, _NA, _NA, _NA, _NA),
    ("doorway", "mpnet"): (50, 0, 0, _NA, _NA, _NA, _NA, _NA, _NA),
    ("doorway", "single"): (50, 0, 0, _NA, _NA, 1.248, _NA, 2.294e-02, _NA),
    ("doorway", "lol"): (50, 0, 0, _NA, _NA, 1.1209, 1.0953, 2.356e-02, 2.279e-02),
    ("doorway", "livepoint"): (0, 0, 100, 9.12, 11.68, 1.0332, 0.3143, 2.446e-02, 1.424e-02),
    ("intersection", "orca"): (50, 0, 0, _NA, _NA, 3.8008, 3.2846, 1.255e-01, 5.035e-01),
    ("intersection", "mpc_cbf"): (0, 50, 0, _NA, _NA, _NA, _NA, _NA, _NA),
    ("intersection", "mpnet"): (50, 0, 0, _NA, _NA, _NA, _NA, _NA, _NA),
    ("intersection", "single"): (50, 0, 0, _NA, _NA, 2.5753, _NA, 1.207e-01, _NA),
    ("intersection", "lol"): (50, 0, 0, _NA, _NA, 0.9032, 0.7801, 8.2195e-03, 1.1649e-02),
    ("intersection", "livepoint"): (0, 0, 100, 6.56, 9.84, 2.6699, 2.7831, 2.808e-01, 9.7697e-02),
}

#: Runs per cell in the paper.
PAPER_RUNS = 50


def paper_row(scenario: str, controller: str) -> dict | None:
    """The paper's values for one cell as a dict over ``COLUMNS`` (None if the paper has no row)."""
    values = TABLE_I.get((scenario, controller))
    return None if values is None else dict(zip(COLUMNS, values))
