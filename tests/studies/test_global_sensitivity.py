"""lpjax.studies.global_sensitivity: the Saltelli design and the SALib glue against functions whose Sobol
indices are known in closed form (Ishigami, a linear model), the reduction of per-run rows to
per-point outcomes against hand-computed values, and the one-line errors. No simulation runs here
(the notebook test runs the whole chain on the simulator)."""

import math

import numpy as np
import pandas as pd
import pytest

from lpjax.studies import global_sensitivity as gs
from lpjax.config.schema import ConfigError

PI = math.pi


def ishigami(x, a=7.0, b=0.1):
    return np.sin(x[:, 0]) + a * np.sin(x[:, 1]) ** 2 + b * x[:, 2] ** 4 * np.sin(x[:, 0])


def ishigami_indices(a=7.0, b=0.1):
    """Closed-form first- and total-order indices of the Ishigami function on [-pi, pi]^3."""
    v1 = 0.5 * (1 + b * PI ** 4 / 5) ** 2
    v2 = a ** 2 / 8
    v13 = 8 * b ** 2 * PI ** 8 / 225
    v = v1 + v2 + v13
    return np.array([v1, v2, 0.0]) / v, np.array([v1 + v13, v2, v13]) / v


def test_ishigami_indices_match_the_closed_form():
    bounds = {"x1": (-PI, PI), "x2": (-PI, PI), "x3": (-PI, PI)}
    rows = gs.design(bounds, 4096, seed=3)
    assert rows.shape == (4096 * 5, 3) and list(rows.columns) == ["x1", "x2", "x3"]
    y = pd.DataFrame({"f": ishigami(rows.to_numpy())})
    table = gs.indices(bounds, y, num_resamples=200, seed=1).loc["f"]
    s1, st = ishigami_indices()
    # SALib's Saltelli/Jansen estimators at n = 4096 scatter by ~0.01 (the bootstrap half-widths say ~0.02)
    np.testing.assert_allclose(table["S1"].to_numpy(), s1, atol=0.03)
    np.testing.assert_allclose(table["ST"].to_numpy(), st, atol=0.03)
    assert (table["S1_conf"] > 0).all() and (table["S1_conf"] < 0.1).all()
    assert table["variance"].iloc[0] == pytest.approx(np.var(y["f"]))


def test_linear_model_indices_are_the_variance_shares():
    # y = sum a_i x_i, x_i ~ U(low_i, high_i): S1_i = ST_i = a_i^2 w_i^2 / sum_j a_j^2 w_j^2 (w = width)
    bounds = {"liveness.zeta": (1.0, 3.0), "cbf.delta": (0.05, 0.15), "cbf.alpha0": (1.0, 8.0)}
    a = np.array([2.0, 30.0, 0.0])
    width = np.array([hi - lo for lo, hi in bounds.values()])
    share = (a * width) ** 2 / ((a * width) ** 2).sum()
    rows = gs.design(bounds, 1024, seed=0)
    assert rows.min().to_numpy() == pytest.approx([1.0, 0.05, 1.0], abs=0.01)
    for j, (lo, hi) in enumerate(bounds.values()):
        assert lo <= rows.iloc[:, j].min() and rows.iloc[:, j].max() <= hi
    table = gs.indices(bounds, rows.to_numpy() @ a, num_resamples=100).loc[0]
    np.testing.assert_allclose(table["S1"].to_numpy(), share, atol=0.02)
    np.testing.assert_allclose(table["ST"].to_numpy(), share, atol=0.02)


def test_constant_output_has_no_indices():
    bounds = {"a": (0.0, 1.0), "b": (0.0, 1.0)}
    rows = gs.design(bounds, 8)
    table = gs.indices(bounds, pd.DataFrame({"c": np.zeros(len(rows))}))
    assert table["S1"].isna().all() and table["ST"].isna().all() and (table["variance"] == 0).all()


def test_point_outcomes_from_rows():
    # three points, runs listed out of order; robot 1 of point 2's run 1 never arrives (-> time limit 8 s)
    runs = pd.DataFrame({
        "point": [2, 0, 1, 0, 2, 1],
        "status": ["success", "success", "collision", "deadlock", "deadlock", "success"],
        "arrival_time_0": [5.0, 4.0, np.nan, 3.0, 6.0, 2.0],
        "arrival_time_1": [5.5, 3.0, np.nan, np.nan, np.nan, 7.0],
        "min_robot_distance": [0.3, 0.25, 0.15, 0.4, 0.5, 0.35],
    })
    out = gs.point_outcomes(runs, steps=400, control_dt=0.02)
    assert out.index.tolist() == [0, 1, 2] and list(out.columns) == list(gs.OUTPUTS)
    np.testing.assert_allclose(out["success_probability"], [0.5, 0.5, 0.5])
    np.testing.assert_allclose(out["slower_arrival_time"], [(4.0 + 8.0) / 2, (8.0 + 7.0) / 2, (5.5 + 8.0) / 2])
    np.testing.assert_allclose(out["min_robot_distance"], [0.325, 0.25, 0.4])


def test_default_box_is_allowed_and_errors_are_one_line():
    assert gs.check_bounds(gs.DEFAULT_BOUNDS) == gs.DEFAULT_BOUNDS
    cases = [
        ({"cbf.dleta": (0.1, 0.2)}, "cbf.dleta"),
        ({"sim.steps": (100, 200)}, "sim.steps"),
        ({"cbf.delta": (0.2, 0.1)}, "low < high"),
        ({"cbf.delta": (-0.1, 0.1)}, "cbf.delta=-0.1: must be a finite number > 0"),
        ({"liveness.zeta": (0.5, 2.0)}, "liveness.zeta=0.5: must be a finite number >= 1"),
        ({"cbf.delta": "wide"}, "cbf.delta"),
    ]
    for bounds, text in cases:
        with pytest.raises(ConfigError) as info:
            gs.check_bounds(bounds)
        assert text in str(info.value) and "\n" not in str(info.value), str(info.value)
    for n in (3, 0, 1, 6.0):
        with pytest.raises(ConfigError, match="power of 2"):
            gs.design({"a": (0, 1)}, n)
    with pytest.raises(ConfigError, match="multiple of 4"):
        gs.indices({"a": (0, 1), "b": (0, 1)}, np.zeros(7))
    with pytest.raises(ConfigError, match="non-finite"):
        gs.indices({"a": (0, 1), "b": (0, 1)}, np.full(8, np.nan))
