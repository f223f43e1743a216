"""A newcomer's first hour (issue 19): Hydra's flags (--cfg, --help, --info, completion), did-you-mean
for group choices, self-describing tables (what ran, each run's start positions), meta.json's
provenance, measured compile and run times, and a report that says how the runs ended and why."""

import itertools
import json
import math
import os
import subprocess

import jax
import numpy as np
import pandas as pd
import pytest
import yaml

import lpjax
from lpjax.engine import batching
from lpjax.config import cli
from lpjax import sweep  # the package: the command (main) and the sweep's work (execute, ...)
from lpjax.sweep import report
from lpjax.sweep.executor import report as sweep_report  # the package's attribute 'report' is the module
from lpjax.liveness.pairwise import threshold_from_zeta
from lpjax.sweep.results import summarize
from lpjax.config.schema import KEYS

TINY = ["sim.steps=5", "mc.runs=1"]
ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def run_sweep(out, *overrides):
    _, points = sweep.expand_overrides([*TINY, *overrides, f"hydra.run.dir={out}"])
    return sweep.execute(points, quiet=True)


@pytest.fixture(scope="module")
def doorway(tmp_path_factory):
    """The main job, tiny and with a seed of its own: nothing swept. JAX's in-memory caches are
    cleared first: a program another test compiled in this process would be reused, and the
    compile time this module checks would then rightly be 0."""
    jax.clear_caches()
    batching.clear_cache()
    return run_sweep(tmp_path_factory.mktemp("doorway") / "out", "mc.seed=7")


@pytest.fixture(scope="module")
def intersection_lol(tmp_path_factory):
    return run_sweep(tmp_path_factory.mktemp("lol") / "out", "scenario=intersection", "controller=lol")


def test_cfg_job_prints_the_composed_config_and_runs_nothing(tmp_path, capsys):
    out = tmp_path / "out"
    traces = dict(batching.TRACE_COUNT)
    assert sweep.main(["--cfg", "job", "liveness.thresh=0.2", "scenario=intersection", f"hydra.run.dir={out}"]) == 0
    cfg = yaml.safe_load(capsys.readouterr().out)
    assert cfg["liveness"]["thresh"] == 0.2 and cfg["scenario"]["name"] == "intersection"
    assert cfg["mc"]["runs"] == 255 and "hydra" not in cfg
    assert batching.TRACE_COUNT == traces and not out.exists()
    # a bare-comma sweep: one YAML document per grid point; interpolations as written unless --resolve
    assert sweep.main(["liveness.zeta=2,3", "--cfg=job", f"hydra.run.dir={out}"]) == 0
    documents = list(yaml.safe_load_all(capsys.readouterr().out))
    assert [d["liveness"]["zeta"] for d in documents] == [2, 3]
    assert documents[0]["liveness"]["thresh"].startswith("${lpjax.thresh_from_zeta")
    assert sweep.main(["-c", "job", "--resolve", "-p", "liveness", "liveness.zeta=3"]) == 0
    assert yaml.safe_load(capsys.readouterr().out)["thresh"] == pytest.approx(threshold_from_zeta(3.0))
    assert sweep.main(["--cfg", "hydra", f"hydra.run.dir={out}"]) == 0
    assert yaml.safe_load(capsys.readouterr().out)["hydra"]["run"]["dir"] == str(out)
    assert not out.exists()


def test_cfg_errors_are_one_line(capsys):
    for argv, text in ((["--cfg", "jobs"], "--cfg='jobs': must be one of [job, hydra, all] (did you mean job?)"),
                       (["--cfg"], "--cfg: needs a value, one of [job, hydra, all]"),
                       (["--cgf", "job"], "(did you mean --cfg?)"),
                       (["--cfg", "job", "cbf.delta=-1"], "cbf.delta=-1: must be a finite number > 0"),
                       (["--config-dir", "x"], "--config-dir: not supported")):
        assert sweep.main(argv) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("lpjax.sweep: error: ") and text in err[0], (argv, err)


def test_help_lists_groups_and_every_key_with_its_default(capsys):
    assert sweep.main(["--help"]) == 0
    text = capsys.readouterr().out
    lines = text.splitlines()
    assert max(len(line) for line in lines) <= report.WIDTH
    thresh = next(line for line in lines if line.strip().startswith("liveness.thresh ="))
    assert f"= {threshold_from_zeta(2.0):.6g} (= ${{lpjax.thresh_from_zeta:${{liveness.zeta}}}})" in thresh
    assert "a finite number in [0," in text.split("liveness.thresh =")[1][:200]
    # the doorway's horizon: 3 x its farthest straight line, |(0.5, 3) - (0.25, 0)| / 1 m/s, in 0.02 s steps
    steps = math.ceil(3 * math.hypot(0.25, 3.0) / 1.0 / 0.02)
    assert any(line.strip().startswith(f"sim.steps = {steps} (=") for line in lines), steps
    assert "${lpjax.horizon:${sim.horizon_multiple},${nominal.preferred_speed},${sim.control_dt}}" in text
    # each group's line with its wrapped continuation lines (indented past the group's name)
    groups = {line.split()[0]: " ".join([line] + list(itertools.takewhile(lambda l: l.startswith(" " * 4),
                                                                           lines[n + 1:])))
              for n, line in enumerate(lines) if line.startswith("  ") and line.split()[0] in
              ("scenario", "controller", "fidelity")}
    assert "doorway*" in groups["scenario"] and "intersection" in groups["scenario"]
    assert "livepoint*" in groups["controller"] and "mpc_cbf" in groups["controller"]
    assert "paper*" in groups["fidelity"] and "reference" in groups["fidelity"]
    for key in KEYS:
        assert f"  {key} = " in text, key
    for flag in ("--cfg", "--info", "--multirun", "--shell-completion"):
        assert flag in text


def test_group_choice_did_you_mean(tmp_path, capsys):
    out = tmp_path / "out"
    for argv, text in ((["scenario=doorwy"], "scenario='doorwy': must be one of [circle_swap, circle_swap_obstacles, "
                                             "crowd, doorway, doorway_k, forest, hallway_swap, intersection, "
                                             "intersection_4, random_field, window_3d] (did you mean doorway?)"),
                       (["scenario=doorway,intersecton"], "(did you mean intersection?)"),
                       (["controller=mpc"], "(did you mean mpc_cbf?)"),
                       (["sim.order=sequentail"], "(did you mean sequential?)")):
        assert sweep.main([*argv, f"hydra.run.dir={out}"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and text in err[0], err
    assert not out.exists()
    # no suggestion where nothing is close
    assert sweep.main(["scenario=nowhere", f"hydra.run.dir={out}"]) == 2
    assert "did you mean" not in capsys.readouterr().err


def test_info_is_hydras_report(capsys):
    assert sweep.main(["--info", "defaults-tree", "scenario=intersection"]) == 0
    assert "scenario: intersection" in capsys.readouterr().out


def test_shell_completion_completes_keys_groups_and_flags():
    assert cli.completions("python -m lpjax.sweep liveness.th") == ["liveness.thresh="]
    assert cli.completions("python -m lpjax.sweep scenario=") == [
        f"scenario={name}" for name in ("circle_swap", "circle_swap_obstacles", "crowd", "doorway", "doorway_k", "forest",
                                        "hallway_swap", "intersection", "intersection_4", "random_field", "window_3d")]
    # a sweep earlier on the line does not stop the completion
    assert cli.completions("python -m lpjax.sweep liveness.zeta=2,3 cbf.de") == ["cbf.delta="]
    assert cli.completions("python -m lpjax.sweep --cf") == ["--cfg"]


def test_a_run_that_sweeps_nothing_names_what_ran_and_its_starts(doorway):
    runs = pd.read_parquet(os.path.join(doorway["output_dir"], "runs.parquet"))
    assert list(runs.columns[:3]) == ["scenario", "controller", "fidelity"]
    assert set(runs.scenario) == {"doorway"} and set(runs.controller) == {"livepoint"} and set(runs.fidelity) == {"paper"}
    starts = np.array([[0.25, 0.0, 0.0], [0.75, 0.0, 0.0]])  # conf/scenario/doorway.yaml
    columns = [f"start_{a}_{i}" for i in range(2) for a in "xyz"]
    assert all(runs[c].dtype == np.float64 for c in columns)
    got = runs[columns].to_numpy().reshape(len(runs), 2, 3)
    nominal = runs.nominal.to_numpy()
    np.testing.assert_array_equal(got[nominal][0], starts.astype(np.float32))
    jitter = got[~nominal] - starts
    assert np.all(jitter[..., 2] == 0) and np.all(np.abs(jitter[..., :2]) > 1e-5)  # planar, perturbed
    # the same draw as lpjax.scenarios.scene.initial_positions for the run's own seed
    import jax.numpy as jnp

    from lpjax.scenarios.scene import initial_positions

    for row, positions in zip(runs.itertuples(), got):
        expected = initial_positions(jnp.asarray(starts, jnp.float32), np.uint32(row.seed), jnp.float32(0.02),
                                     bool(row.nominal))
        np.testing.assert_allclose(positions, np.asarray(expected), rtol=0, atol=1e-7)
    summary = pd.read_csv(os.path.join(doorway["output_dir"], "summary.csv"))
    assert list(summary.columns[:3]) == ["scenario", "controller", "fidelity"] and summary.scenario[0] == "doorway"


def test_meta_json_says_what_produced_the_results(doorway, tmp_path):
    meta = json.loads(open(os.path.join(doorway["output_dir"], "meta.json")).read())
    assert meta["lpjax_version"] == lpjax.__version__
    assert meta["python_version"].count(".") == 2 and meta["jax_version"]
    assert meta["mc_seed"] == 7
    started = pd.Timestamp(meta["started_utc"])
    assert started.tzinfo is not None and started <= pd.Timestamp(meta["finished_utc"])
    if os.path.exists(os.path.join(ROOT, ".git")):
        head = subprocess.run(["git", "-C", ROOT, "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip()
        assert meta["git_commit"] == head and isinstance(meta["git_dirty"], bool)
    assert sweep.git_commit(str(tmp_path)) == (None, None)  # not a checkout (an installed package): no crash
    (group,) = meta["groups"]  # one chunk: the compile time is measured all the same
    assert group["chunks_computed"] == 1 and group["compile_s"] > 0 and group["run_s"] > 0
    assert group["compile_s_estimate"] == group["compile_s"]
    assert meta["compile_s"] == pytest.approx(group["compile_s"]) and meta["command"]
    assert set(meta["outputs"]) == {"runs.parquet", "summary.csv", "config.yaml", "meta.json"}


def test_two_sweeps_tables_concatenate_without_their_configs(doorway, intersection_lol):
    frames = [pd.read_parquet(os.path.join(r["output_dir"], "runs.parquet")) for r in (doorway, intersection_lol)]
    assert list(frames[0].columns) == list(frames[1].columns)
    assert dict(frames[0].dtypes) == dict(frames[1].dtypes)
    both = pd.concat(frames, ignore_index=True)
    assert dict(both.dtypes) == dict(frames[0].dtypes)  # nothing upcast to object or float
    counts = both.groupby(["scenario", "controller", "fidelity"]).size().to_dict()
    assert counts == {("doorway", "livepoint", "paper"): 2, ("intersection", "lol", "paper"): 2}
    summaries = pd.concat([pd.read_csv(os.path.join(r["output_dir"], "summary.csv"))
                           for r in (doorway, intersection_lol)], ignore_index=True)
    assert summaries[["scenario", "controller"]].values.tolist() == [["doorway", "livepoint"], ["intersection", "lol"]]


def test_one_vocabulary_robots_by_index_rates_in_percent(doorway):
    runs, summary = doorway["runs"], doorway["summary"]
    assert not [c for c in list(runs.columns) + list(summary.columns) if "R1" in c or "R2" in c]
    row = summary.iloc[0]
    assert (row.paper_label_0, row.paper_label_1) == ("R2", "R1")  # the paper's labels, as values
    for status in ("success", "collision", "deadlock", "numerical_failure", "planning_failure"):
        assert row[f"{status}_pct"] == pytest.approx(100.0 * row[status] / row.runs)
        assert 0 <= row[f"{status}_ci_low"] <= row[f"{status}_pct"] <= row[f"{status}_ci_high"] <= 100
    assert not [c for c in summary.columns if c.endswith("_rate")]
    times = [c for c in runs.columns if c.startswith(("arrival_time_", "arrival_clock_"))]
    assert len(times) == 4 and all(runs[c].dtype == np.float64 for c in times)
    assert {f"mean_arrival_time_{i}" for i in range(2)} <= set(summary.columns)


def test_report_explains_itself_within_100_columns(doorway):
    text = sweep_report(doorway)
    lines = text.splitlines()
    assert max(len(line) for line in lines) <= report.WIDTH
    assert "2 runs, run 0 nominal + run 1 perturbed (mc.runs=1)" in " ".join(text.split())
    # 5 steps: every run times out, and the report says why from the numbers
    assert "2 of 2 runs timed out" in " ".join(text.split()) and "raise sim.steps" in text
    timing = next(line for line in lines if line.startswith("time"))
    assert "compile" in timing and " run " in timing
    for name in ("runs.parquet", "summary.csv", "config.yaml", "meta.json"):
        assert any(line.strip().startswith(name) for line in lines), name
    assert os.path.abspath(doorway["output_dir"]) in text


def _frame(statuses, clearance, robot_distance, obstacle, robot, h_negative, arrived=None):
    n = len(statuses)
    arrived = arrived if arrived is not None else [math.nan] * n
    return pd.DataFrame({"status": statuses, "nominal": [True] + [False] * (n - 1), "event_step": [100] * n,
                         "obstacle_collision": obstacle, "robot_collision": robot,
                         "min_obstacle_clearance": clearance, "min_robot_distance": robot_distance,
                         "h_negative_steps": h_negative, "liveness_activations": [11] * n,
                         "arrival_time_0": arrived, "arrival_time_1": arrived})


def _cfg(**changes):
    from omegaconf import OmegaConf

    from lpjax.config.compose import GridPoint, compose_points

    (cfg, _), = compose_points([GridPoint([f"{k}={v}" for k, v in changes.items()], {})])
    return OmegaConf.to_container(cfg)


def test_explanation_is_computed_from_the_runs():
    contacts = _frame(["collision"] * 4, [0.095, 0.090, 0.083, 0.099], [0.3] * 4, [True] * 4, [False] * 4, [3, 0, 5, 1])
    paragraphs = report.explain(contacts, _cfg())
    assert paragraphs[0] == "4 of 4 runs ended in obstacle contact."
    text = " ".join(paragraphs)
    assert "1.0 mm to 17.0 mm deep (median 7.5 mm)" in text and "came to an obstacle is 0.083 m" in text
    assert "(h < 0 in 3 of these 4 runs)" in text
    assert "boundary is contact itself, and a contact of a few millimetres" in text and "docs/known-behaviour.md" in text
    # the same runs with a thicker body are deeper contacts; with a wider safety distance the barrier's
    # boundary is no longer contact itself
    thicker = " ".join(report.explain(contacts, _cfg(**{"sensor.robot_radius": 0.11})))
    assert "11.0 mm to 27.0 mm deep (median 17.5 mm)" in thicker and "a few millimetres" not in thicker
    wider = " ".join(report.explain(contacts, _cfg(**{"cbf.delta": 0.12})))
    assert "20.0 mm more than the body radius" in wider and "boundary is contact itself" not in wider
    # robot-robot contacts are told apart from obstacle contacts
    bumps = _frame(["collision", "collision", "success"], [0.3] * 3, [0.195, 0.199, 0.25], [False] * 3,
                   [True, True, False], [1, 1, 0], [math.nan, math.nan, 2.0])
    text = " ".join(report.explain(bumps, _cfg(scenario="intersection")))
    assert text.startswith("2 of 3 runs ended in robot-robot contact; 1 reached their goals.")
    assert "centres 0.195 m apart" in text and "1.0 mm to 5.0 mm of overlap" in text
    # timeouts: too few steps for the distance, or no way through
    short = _frame(["deadlock"] * 2, [1.3] * 2, [0.4] * 2, [False] * 2, [False] * 2, [0, 0])
    assert "raise sim.steps" in " ".join(report.explain(short, _cfg(**{"sim.steps": 50})))
    stuck = " ".join(report.explain(short, _cfg(**{"sim.steps": 400})))
    assert "raise sim.steps" not in stuck and "Timeouts: in 2 of the 2 timed-out runs no robot arrived" in stuck


def test_summary_table_fits_100_columns():
    runs = pd.DataFrame({"liveness.thresh": [0.1, 0.1, 0.3, 0.3], "scenario": ["doorway"] * 4,
                         "status": ["success", "collision", "deadlock", "success"], "nominal": [True, False] * 2,
                         "robot_collision": [False, True, False, False], "obstacle_collision": [False] * 4,
                         "arrival_time_0": [1.0, math.nan, math.nan, 2.0], "arrival_clock_0": [1.0, math.nan, math.nan, 2.0],
                         "region_speed_0": [0.5] * 4, "region_dspeed_0": [0.1] * 4, "min_robot_distance": [0.3] * 4,
                         "min_obstacle_clearance": [0.3] * 4, "h_negative_steps": [0] * 4, "liveness_activations": [0] * 4})
    summary = summarize(runs, ["liveness.thresh"], 1, None)
    lines = report.summary_table(summary, ["scenario", "liveness.thresh"])
    assert len(lines) == 4 and max(map(len, lines)) <= report.WIDTH
    assert lines[0] == " all points: scenario=doorway"  # what is the same everywhere is said once
    assert lines[2].split()[:3] == ["0", "0.1", "2"] and "1 (0/1)" in lines[2]
    wide = summary.assign(**{"a.very.long.swept.key.name": ["x" * 40, "y" * 40]})
    lines = report.summary_table(wide, ["liveness.thresh", "a.very.long.swept.key.name"])
    assert max(map(len, lines)) <= report.WIDTH and any("a.very.long.swept.key.name=" + "x" * 40 in l for l in lines)


def test_collision_geometry_names_the_robot_and_the_obstacle():
    from lpjax.figures.plots import collision_geometry

    centers, radii = np.array([[0.0, 2.0, 0.0], [1.0, 2.0, 0.0]]), np.array([0.25, 0.25])
    position = np.array([[0.5, 1.0, 0.0], [0.9, 1.68, 0.0]])  # robot 1 is 0.085 from obstacle 1's surface
    found = collision_geometry(position, centers, radii, 0.1, obstacle=True, robot=True)
    assert found["obstacle"][:2] == (1, 1) and found["obstacle"][2] < 0
    assert found["robot"][:2] == (0, 1) and found["robot"][2] == pytest.approx(np.hypot(0.4, 0.68))
    # a replayed robot is not the one that hit
    assert collision_geometry(position, centers, radii, 0.1, True, False, exclude=1)["obstacle"][0] == 0


def test_plot_tells_runs_apart_and_marks_how_each_ended(tmp_path):
    """Two recorded runs: each its own colour, robots by line style, the collision and the touched
    obstacle marked, the legend saying how each run ended."""
    import collections

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from lpjax.figures import plots

    cfg = _cfg()  # the doorway: spheres of 0.25 at y = 2, obstacle 3 at x = 0.9
    steps = 6
    position = np.zeros((2, steps, 2, 3))
    position[:, :, 0, 0] = 0.25
    position[:, :, 1, 0] = np.linspace(0.75, 0.75, steps)
    position[:, :, 1, 1] = np.linspace(0.0, 1.70, steps)  # run 0: robot 1 ends 0.07 m from obstacle 3's surface
    position[1, :, 1, 1] = np.linspace(0.0, 3.0, steps)
    position[1, :, 0, 1] = np.linspace(0.0, 3.0, steps)
    arrived = np.zeros((2, steps, 2), bool)
    arrived[1, -1] = True
    Record = collections.namedtuple("Record", "position arrived status")
    record = {"records": Record(position, arrived, np.zeros((2, steps), np.int32)), "run": np.array([0, 1]),
              "cfg": __import__("omegaconf").OmegaConf.create(cfg),
              "rows": pd.DataFrame({"run": [0, 1], "point": [0, 0], "nominal": [True, False],
                                    "status": ["collision", "success"], "event_step": [steps - 1, steps - 1],
                                    "obstacle_collision": [True, False], "robot_collision": [False, False],
                                    "arrival_time_0": [math.nan, 0.12], "arrival_time_1": [math.nan, 0.12]})}
    fig, ax = plt.subplots()
    plots._panel(ax, record, record["cfg"], [c for i, c in enumerate(plt.get_cmap("tab10").colors) if i != 3], False)
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels[0] == "run 0 (nominal): collision at 0.12 s: robot 1 (R1) into obstacle 3"
    assert labels[1] == "run 1: success at 0.12 s (robot 0 0.12 s, robot 1 0.12 s)"
    assert {"robot 0 (R2)", "robot 1 (R1)", "start", "goal"} <= set(labels) and "timed out (last position)" not in labels
    lines = ax.get_lines()
    assert len({line.get_color() for line in lines if line.get_linestyle() == "-" and len(line.get_xdata()) == steps}) == 2
    assert any(t.get_text() == "obstacle 3" for t in ax.texts)  # the touched obstacle is named
    plt.close(fig)
    plots.plot_trajectories(str(tmp_path / "t.png"), [record])
    assert (tmp_path / "t.png").stat().st_size > 10_000
