"""Figures (lpjax.figures.plots, python -m lpjax.plot, plots=true): what each figure plots is the source's
numbers -- the recorded states, runs.parquet's rows, summary.csv's rates and Wilson intervals -- and
the quantities the record does not hold (the liveness angle, the static clearance) are lpjax's.

One small sweep through the API is the source of every test: the intersection, 120 steps, a
2 x 2 grid of two dynamic keys (liveness.zeta x cbf.delta, one compiled program), 2 runs per point,
run 0 of each point recorded, plots=true. Its batch shapes are tests/test_api.py's (8 runs in one
chunk, 4 recorded runs), so after that module the programs come from the persistent compile cache.
"""

import math
import os
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
from matplotlib.collections import PathCollection, PolyCollection
from PIL import Image

import lpjax
from lpjax.figures import plots

ENV = {**os.environ, "JAX_PLATFORMS": "cpu"}
OVERRIDES = ["scenario=intersection", "sim.steps=120", "liveness.zeta=2,3", "cbf.delta=0.08,0.1", "plots=true"]
FIGURES = {"trajectories.png", "distances.png", "liveness.png", "speeds.png", "animation.gif", "arrival_times.png",
           "rates_liveness.zeta.png", "rates_cbf.delta.png", "heatmap.png"}


@pytest.fixture(scope="module")
def source(tmp_path_factory):
    out = tmp_path_factory.mktemp("plots") / "out"
    results = lpjax.run(OVERRIDES, runs=1, record=[0], out_dir=str(out))
    return results, out


def lines_of(ax, n_points):
    """The axes' lines with n_points samples (the per-step series, not the markers or thresholds)."""
    return [line for line in ax.get_lines() if len(line.get_xdata()) == n_points]


def test_plots_true_writes_every_figure_beside_the_results_and_lists_them(source):
    results, out = source
    assert FIGURES <= set(os.listdir(out))
    assert FIGURES <= set(results.meta["outputs"])
    assert not (out / "animation.mp4").exists() or plots.ffmpeg_available()
    for name in FIGURES - {"animation.gif"}:
        width, height = Image.open(out / name).size
        assert width > 500 and height > 300, name


def test_a_run_directory_reads_back_as_the_apis_results(source):
    results, out = source
    loaded = plots.load_run(out)
    pd.testing.assert_frame_equal(loaded.runs, results.runs, check_exact=True)
    assert list(loaded.points.columns) == ["liveness.zeta", "cbf.delta"]
    assert loaded.points.to_numpy().tolist() == results.points.to_numpy().tolist()
    assert loaded.config == results.config
    (mine,), (theirs,) = loaded.records, results.records
    for name in ("point", "run", "seed", "time", "robot", "position", "velocity", "barrier_value", "liveness_flag",
                 "arrived", "status"):
        assert np.array_equal(np.asarray(getattr(mine, name)), np.asarray(getattr(theirs, name))), name
    pd.testing.assert_frame_equal(mine.rows, theirs.rows, check_exact=True)


def test_an_npz_without_points_gets_them_from_the_plan(source, tmp_path):
    """trajectories.npz written before group<g>_point existed: the points are rebuilt as the sweep plans them."""
    results, out = source
    for name in ("runs.parquet", "summary.csv", "config.yaml"):
        (tmp_path / name).write_bytes((out / name).read_bytes())
    with np.load(out / "trajectories.npz") as npz:
        np.savez(tmp_path / "trajectories.npz", **{k: npz[k] for k in npz.files if not k.endswith("_point")})
    (records,) = plots.load_run(tmp_path).records
    assert records.point.tolist() == [0, 1, 2, 3] and records.run.tolist() == [0, 0, 0, 0]
    assert np.array_equal(records.position, results.records[0].position)


def test_distances_are_the_recorded_positions_and_the_scenarios_cloud(source):
    results, _ = source
    records = results.records[0]
    fig = plots.distances_figure(results)
    pair_ax, clearance_ax = fig.axes[:2]
    steps = len(records.time)
    pair_lines = lines_of(pair_ax, steps)
    assert len(pair_lines) == 4  # one pair, 4 recorded runs
    for j, line in enumerate(pair_lines):
        expected = np.linalg.norm(records.position[j, :, 0].astype(float) - records.position[j, :, 1], axis=-1)
        shown = np.asarray(line.get_ydata(), float)
        valid = np.isfinite(shown)
        assert valid[0] and np.allclose(shown[valid], expected[valid], rtol=0, atol=1e-12)
        # the line stops once a robot has arrived before the step (it is removed) or the run ended
        arrived_before = np.concatenate([[False], np.any(records.arrived[j, :-1], axis=-1)])
        ended_before = np.concatenate([[False], records.status[j, :-1] != "running"])
        assert np.array_equal(~valid, arrived_before | ended_before)
        assert np.array_equal(line.get_xdata(), records.time)
    # the boundary: delta + robot radius (= the collision distance at cbf.delta=0.1; two lines where they differ)
    levels = {round(line.get_ydata()[0], 9) for line in pair_ax.get_lines() if len(line.get_xdata()) == 2}
    assert levels == {0.18, 0.2}
    # clearance: the nearest point of the static cloud, brute force
    from omegaconf import OmegaConf

    cloud = plots.static_cloud(OmegaConf.create(results.config[0]))
    assert len(cloud) > 1000
    clearance_lines = lines_of(clearance_ax, steps)
    assert len(clearance_lines) == 8  # 4 runs x 2 robots, in run-major order
    for n, line in enumerate(clearance_lines):
        j, i = divmod(n, 2)
        p = records.position[j, :, i].astype(float)
        brute = np.sqrt(((p[:, None, :] - cloud[None]) ** 2).sum(-1)).min(axis=1)
        shown = np.asarray(line.get_ydata(), float)
        valid = np.isfinite(shown)
        assert valid.sum() > 50 and np.allclose(shown[valid], brute[valid], atol=1e-9)
        # the run's closest approach (runs.parquet's metric, from the positions the rollout scored) is
        # within one step's motion of the plotted minimum
    for j in range(4):
        shown = np.nanmin(np.stack([np.asarray(clearance_lines[2 * j + i].get_ydata(), float) for i in range(2)]))
        assert abs(shown - records.rows.min_obstacle_clearance.iloc[j]) < 0.025
    # one colour per run, the same as in the other figures
    colors = plots.run_colors(4)
    assert [line.get_color() for line in pair_lines] == colors


def test_liveness_angle_is_lpjaxs_and_its_activations_are_the_records(source):
    results, _ = source
    records = results.records[0]
    fig = plots.liveness_figure(results)
    ax = fig.axes[0]
    steps = len(records.time)
    _, ell = plots.liveness_angles(plots._group(results, 0))
    position, velocity = plots.start_states(records)
    eps = 1e-8
    for j, line in enumerate(lines_of(ax, steps)):
        # ell = min(theta, pi - theta) of dp = p1 - p0, dv = v1 - v0 at the start of each step
        dp = (position[j, :, 1] - position[j, :, 0]).astype(float)
        dv = (velocity[j, :, 1] - velocity[j, :, 0]).astype(float)
        cosine = np.clip((dp * dv).sum(-1) / (np.linalg.norm(dp, axis=-1) * np.linalg.norm(dv, axis=-1) + eps), -1, 1)
        theta = np.arccos(cosine)
        expected = np.minimum(theta, np.pi - theta)
        shown = np.asarray(line.get_ydata(), float)
        valid = np.isfinite(shown)
        assert shown[0] == pytest.approx(np.pi / 2)  # at rest
        assert np.allclose(shown[valid], expected[valid], atol=2e-3)
        assert np.array_equal(line.get_xdata(), np.arange(steps) * 0.02)
        # the paper's step (hold none, approaching pairs only): it acted exactly where ell <= thresh
        thresh = results.config[int(records.point[j])]["liveness"]["thresh"]
        flagged = valid & (ell[j, :, 0] <= thresh) & ((dp * dv).sum(-1) < 0)
        assert records.liveness_flag[j].sum() > 10
        assert np.array_equal(flagged, records.liveness_flag[j]), np.flatnonzero(flagged != records.liveness_flag[j])
        assert int(records.liveness_flag[j].sum()) == records.rows.liveness_activations.iloc[j]
    # the markers sit on the activations; the threshold lines are each point's liveness.thresh
    markers = [line for line in ax.get_lines() if line.get_marker() == "v" and len(line.get_xdata())]
    assert [len(m.get_xdata()) for m in markers] == records.liveness_flag.sum(axis=1).tolist()
    thresholds = {round(line.get_ydata()[0], 9) for line in ax.get_lines() if len(line.get_xdata()) == 2}
    assert thresholds == {round(math.pi / 4 - math.atan(1 / z), 9) for z in (2, 3)}


def test_speeds_and_the_region_are_the_records_and_runs_parquets(source):
    results, _ = source
    records = results.records[0]
    fig = plots.speeds_figure(results)
    steps = len(records.time)
    dt = 0.02
    for i, ax in enumerate(fig.axes[:2]):
        series = lines_of(ax, steps)
        segments = [line for line in ax.get_lines() if len(line.get_xdata()) == 2 and line.get_linestyle() != ":"]
        spans = ax.patches
        assert len(series) == 4
        entered = 0
        for j, line in enumerate(series):
            speed = np.linalg.norm(records.velocity[j, :, i].astype(float), axis=-1)
            shown = np.asarray(line.get_ydata(), float)
            valid = np.isfinite(shown)
            assert np.allclose(shown[valid], speed[valid], atol=1e-12)
            mean = records.rows[f"region_speed_{i}"].iloc[j]
            if np.isfinite(mean):  # the dashed segment is runs.parquet's mean over the shaded samples
                segment = segments[entered]
                entered += 1
                assert segment.get_ydata()[0] == pytest.approx(mean)
                p = records.position[j, :, i]
                inside = (np.abs(p[:, 0]) <= 0.25) & (np.abs(p[:, 1]) <= 0.25) & valid
                assert np.mean(speed[inside]) == pytest.approx(mean, rel=1e-5)
                # the shaded spans cover exactly those samples
                covered = np.zeros(steps, bool)
                for patch in spans:  # the run's bar (the grey shading is every run's)
                    if patch.get_facecolor()[:3] == pytest.approx(plots.run_colors(4)[j][:3]):
                        x = patch.get_x()
                        covered |= (records.time > x) & (records.time < x + patch.get_width())
                assert np.array_equal(covered, inside)
        assert entered >= 1, "some recorded robot passed the intersection's central square"


def test_rate_bands_are_the_summarys_wilson_intervals(source):
    results, out = source
    summary = pd.read_csv(out / "summary.csv")
    fig = plots.rates_figure(out, "liveness.zeta")
    axes = fig.axes[:3]
    assert [ax.get_title() for ax in axes] == ["success", "collision", "deadlock"]
    assert axes[0].get_xlabel() == "liveness.zeta [-]" and axes[0].get_ylabel() == "% of runs"
    for ax, status in zip(axes, ("success", "collision", "deadlock")):
        bands = [c for c in ax.collections if isinstance(c, PolyCollection)]
        assert len(bands) == 2  # one per cbf.delta
        for band, delta in zip(bands, (0.08, 0.1)):
            frame = summary[summary["cbf.delta"] == delta].sort_values("liveness.zeta")
            vertices = band.get_paths()[0].vertices
            for zeta, low, high in zip(frame["liveness.zeta"], frame[f"{status}_ci_low"], frame[f"{status}_ci_high"]):
                at = {round(y, 9) for x, y in vertices if x == zeta}
                assert at == {round(low, 9), round(high, 9)}, (status, zeta, at)
        lines = [line for line in ax.get_lines() if len(line.get_xdata()) == 2]
        for line, delta in zip(lines, (0.08, 0.1)):
            frame = summary[summary["cbf.delta"] == delta].sort_values("liveness.zeta")
            assert line.get_ydata().tolist() == frame[f"{status}_pct"].tolist()


def test_heat_map_is_the_summary_pivoted(source):
    results, _ = source
    fig = plots.heatmap_figure(results, "liveness.zeta", "cbf.delta")
    for ax, status in zip([a for a in fig.axes if a.images], ("success", "collision", "deadlock")):
        expected = results.summary.pivot(index="cbf.delta", columns="liveness.zeta", values=f"{status}_pct")
        assert np.array_equal(np.asarray(ax.images[0].get_array()), expected.sort_index().sort_index(axis=1).to_numpy())
        assert ax.get_xlabel() == "liveness.zeta [-]" and ax.get_ylabel() == "cbf.delta [m]"
        assert len(ax.texts) == 4
    with pytest.raises(plots.PlotError):
        plots.heatmap_figure(results, "liveness.zeta", "no.such_key")


def test_arrival_times_are_runs_parquets(source):
    results, _ = source
    fig = plots.arrival_times_figure(results)
    ax = fig.axes[0]
    dots = [c for c in ax.collections if isinstance(c, PathCollection)]
    shown = sorted(float(y) for c in dots for y in c.get_offsets()[:, 1])
    times = results.runs[["arrival_time_0", "arrival_time_1"]].to_numpy().ravel()
    assert shown == sorted(times[np.isfinite(times)].tolist()) and len(shown) > 0
    assert ax.get_ylabel() == "arrival time [s]"


def test_gif_has_one_frame_per_shown_step(source, tmp_path):
    results, _ = source
    records = results.records[0]
    movie = plots.animation(results, max_frames=12)
    # every stride-th step up to the last step any run was running in, and that step
    running = np.concatenate([np.ones((4, 1), bool), records.status[:, :-1] == "running"], axis=1)
    last = int(np.flatnonzero(running.any(axis=0))[-1])
    stride = math.ceil((last + 1) / 12)
    expected = list(range(0, last + 1, stride))
    expected += [] if expected[-1] == last else [last]
    assert movie.frame_steps.tolist() == expected
    path = plots.save_animation(movie, str(tmp_path / "a.gif"))
    image = Image.open(path)
    assert image.n_frames == len(expected) and image.format == "GIF"


def test_mp4_is_skipped_cleanly_without_ffmpeg(source, tmp_path, monkeypatch):
    results, _ = source
    monkeypatch.setattr(plots, "ffmpeg_available", lambda: False)
    written, skipped = plots.write_figures(results, tmp_path, max_frames=3, only=["animation"])
    assert set(written) == {"animation.gif"}
    assert "animation.gif" in written and "animation.mp4" not in written
    assert any(line.startswith("animation.mp4: no ffmpeg") for line in skipped)
    assert not (tmp_path / "animation.mp4").exists()
    with pytest.raises(plots.PlotError, match="ffmpeg"):
        plots.save_animation(plots.animation(results, max_frames=2), str(tmp_path / "a.mp4"))


def test_plot_command_writes_the_figures_and_lists_them(source, tmp_path):
    _, out = source
    figures = tmp_path / "figures"
    result = subprocess.run([sys.executable, "-m", "lpjax.plot", str(out), "--out", str(figures), "--frames", "4"],
                            capture_output=True, text=True, env=ENV, timeout=600)
    assert result.returncode == 0, result.stderr
    assert FIGURES <= set(os.listdir(figures))
    for name in FIGURES:
        assert name in result.stdout
    assert f"wrote {figures}" in result.stdout


def test_plot_command_on_a_directory_without_results_is_one_line(tmp_path):
    for where in (tmp_path, tmp_path / "missing"):
        result = subprocess.run([sys.executable, "-m", "lpjax.plot", str(where)], capture_output=True, text=True,
                                env=ENV, timeout=300)
        assert result.returncode == 2
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("lpjax.plot: error: ") and str(where) in lines[0], result.stderr
        assert result.stdout == ""
