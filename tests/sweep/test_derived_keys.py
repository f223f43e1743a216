"""The derived keys in a sweep's output (issue 26, item 3): their resolved values as columns of
runs.parquet and summary.csv, one console line when a swept key moves one, one line for a swept key the
controller does not read. All but one test compose configs: nothing compiles."""

import math

import numpy as np
import pandas as pd
from lpjax.config.compose import compose_points, expand_overrides
from lpjax.sweep import keys


def composed(*overrides):
    _, points = expand_overrides(list(overrides))
    return points, compose_points(points), list(points[0].values)


def paper_thresh(zeta: float) -> float:
    return math.pi / 4 - math.atan2(1.0, zeta)  # the paper's ell_thresh, written apart from lpjax


def test_a_swept_zeta_says_that_thresh_follows_it_with_its_values():
    points, configs, grid = composed("liveness.zeta=1.5,3")
    text = " ".join(" ".join(keys.derived_lines(points, configs, grid)).split())
    assert text.startswith("note liveness.thresh follows liveness.zeta")
    for zeta in (1.5, 3.0):
        assert f"{paper_thresh(zeta):.4g} at liveness.zeta={zeta:g}" in text
    assert f"{paper_thresh(1.5):.4g}" == "0.1974" and f"{paper_thresh(3):.4g}" == "0.4636"  # issue 26's figures
    assert keys.derived_columns(points) == ["liveness.thresh", "sim.steps"]


def test_no_line_when_thresh_is_set_or_nothing_moves():
    points, configs, grid = composed("liveness.zeta=1.5,3", "liveness.thresh=0.3")
    assert keys.derived_lines(points, configs, grid) == []
    assert keys.derived_columns(points) == ["sim.steps"]
    points, configs, grid = composed("cbf.delta=0.08,0.1")
    assert keys.derived_lines(points, configs, grid) == []


def test_a_swept_scenario_or_speed_moves_the_horizon():
    points, configs, grid = composed("scenario=doorway,intersection")
    text = " ".join(" ".join(keys.derived_lines(points, configs, grid)).split())
    assert "sim.steps follows scenario" in text and "452 at scenario=doorway; 300 at scenario=intersection" in text
    assert "compiles on its own" not in text  # a static key: one program per value anyway
    points, configs, grid = composed("nominal.preferred_speed=0.5,1")
    text = " ".join(" ".join(keys.derived_lines(points, configs, grid)).split())
    assert "904 at nominal.preferred_speed=0.5; 452 at nominal.preferred_speed=1" in text
    assert "each of its values compiles on its own" in text
    points, configs, grid = composed("nominal.preferred_speed=0.5,1", "sim.steps=400")
    assert keys.derived_lines(points, configs, grid) == []


def test_a_key_the_controller_does_not_read_gets_one_line():
    _, configs, grid = composed("controller=orca", "liveness.zeta=1.5,3")
    lines = keys.ignored_lines(configs, grid)
    text = " ".join(" ".join(lines).split())
    assert text.startswith("note liveness.zeta is swept, but controller.method=orca does not read it")
    assert "no liveness step" in text and text.count("note") == 1
    _, configs, grid = composed("controller=orca", "cbf.delta=0.08,0.1")
    text = " ".join(" ".join(keys.ignored_lines(configs, grid)).split())
    assert "cbf.delta is swept, but controller.method=orca" in text and "h_negative_steps" in text
    _, configs, grid = composed("controller=livepoint", "orca.radius=0.1,0.2")
    text = " ".join(" ".join(keys.ignored_lines(configs, grid)).split())
    assert "orca.radius is swept, but controller.method=livepoint does not read it" in text
    _, configs, grid = composed("controller=livepoint", "controller.liveness=false", "liveness.zeta=1.5,3")
    assert "liveness step is off" in " ".join(" ".join(keys.ignored_lines(configs, grid)).split())
    # read: no line
    for overrides in (["controller=livepoint", "liveness.zeta=1.5,3", "cbf.delta=0.08,0.1"],
                      ["controller=orca", "orca.radius=0.1,0.2"], ["controller=mpc_cbf", "mpc.gamma=0.2,0.4"]):
        _, configs, grid = composed(*overrides)
        assert keys.ignored_lines(configs, grid) == [], overrides


def test_a_tiny_sweep_writes_the_derived_values_as_columns_and_says_so(tmp_path):
    """One sweep (intersection, 2 runs per point, sim.horizon_multiple=0.1: 10 steps): liveness.thresh and
    sim.steps are columns of runs.parquet and summary.csv with the values that ran, and the console says
    that thresh follows the swept zeta."""
    from lpjax.sweep import executor

    _, points = expand_overrides(["scenario=intersection", "liveness.zeta=1.5,3", "sim.horizon_multiple=0.1",
                                  "mc.runs=1", "mc.compile_cache=null", "mc.devices=1"])
    result = executor.execute(points, output_dir=str(tmp_path), quiet=True)
    steps = math.ceil(round(0.1 * 2.0 / 1.0 / 0.02, 9))  # 0.1 x (2 m at 1 m/s) in 0.02 s steps
    assert steps == 10
    runs, summary = pd.read_parquet(tmp_path / "runs.parquet"), pd.read_csv(tmp_path / "summary.csv")
    for table in (runs, summary, result["runs"], result["summary"]):
        assert list(table.columns[:4]) == ["scenario", "controller", "fidelity", "liveness.zeta"]
        assert list(table.columns[4:6]) == ["liveness.thresh", "sim.steps"]
        np.testing.assert_allclose(table["liveness.thresh"], [paper_thresh(z) for z in table["liveness.zeta"]],
                                   rtol=1e-12)
        assert (table["sim.steps"] == steps).all()
    assert len(runs) == 4 and len(summary) == 2 and (runs.steps_run <= steps).all()
    text = " ".join(executor.report(result).split())
    assert f"liveness.thresh follows liveness.zeta (left unset" in text
    assert f"{paper_thresh(1.5):.4g} at liveness.zeta=1.5; {paper_thresh(3):.4g} at liveness.zeta=3" in text
