"""Invalid command lines: each is refused before anything compiles, with one line naming the key
and the value, exit code 2, and no output directory. And the schema covers the config tree."""

import os
import subprocess
import sys

import pytest
from hydra import compose, initialize_config_module
from omegaconf import OmegaConf

from helpers import compose_config
from lpjax.engine import batching
from lpjax.config import schema
from lpjax import sweep  # the package: the command (main) and the sweep's work (execute, ...)

# (command line, key the message must name, value text the message must show)
INVALID = [
    (["liveness.thresh=0.1,-1"], "liveness.thresh", "-1"),
    (["liveness.thresh=4"], "liveness.thresh", "4"),
    (["liveness.thresh=choice(0.2,high)"], "liveness.thresh", "high"),
    (["liveness.thresh="], "liveness.thresh", "''"),
    (["liveness.zeta=0.5"], "liveness.zeta", "0.5"),
    (["liveness.epsilon=0"], "liveness.epsilon", "0"),
    (["cbf.delta=0"], "cbf.delta", "0"),
    (["cbf.delta=-0.1"], "cbf.delta", "-0.1"),
    (["cbf.delta=nan"], "cbf.delta", "nan"),
    (["cbf.delta=inf"], "cbf.delta", "inf"),
    (["cbf.alpha0=range(-2,3,2)"], "cbf.alpha0", "-2"),
    (["cbf.delat=0.1"], "cbf.delat", "0.1"),
    (["+cbf.delat=0.1"], "cbf.delat", "0.1"),
    (["+sim.stepz=10"], "sim.stepz", "10"),
    (["cfb.delta=0.1"], "cfb", "0.1"),
    (["scenario.obstacle.radii=3"], "scenario.obstacle", "3"),
    (["~cbf.delta"], "cbf.delta", "~cbf.delta"),
    (["~cbf"], "cbf", "~cbf"),
    (["~foo.bar"], "foo", "~foo.bar"),
    (["cbf=3"], "cbf", "3"),
    (["mc=3"], "mc", "3"),
    (["mc.runs=0"], "mc.runs", "0"),
    (["mc.runs=2.5"], "mc.runs", "2.5"),
    (["mc.runs=abc"], "mc.runs", "abc"),
    (["mc.seed=-1"], "mc.seed", "-1"),
    (["mc.seed=4294967296"], "mc.seed", "4294967296"),
    (["mc.init_noise=-0.01"], "mc.init_noise", "-0.01"),
    (["mc.chunk=0"], "mc.chunk", "0"),
    (["mc.shard=2/2"], "mc.shard", "2/2"),
    (["mc.shard=half"], "mc.shard", "half"),
    (["mc.devices=-1"], "mc.devices", "-1"),
    (["mc.compile_cache=5"], "mc.compile_cache", "5"),
    (["sim.steps=0"], "sim.steps", "0"),
    (["sim.steps=true"], "sim.steps", "true"),
    (["sim.substeps=-3"], "sim.substeps", "-3"),
    (["sim.control_dt=0"], "sim.control_dt", "0"),
    (["sim.order=diagonal"], "sim.order", "diagonal"),
    (["sim.dtype=float16"], "sim.dtype", "float16"),
    (["sim.nearest=kdtree"], "sim.nearest", "kdtree"),
    (["scenario=nowhere"], "scenario", "nowhere"),
    (["scenario=doorway,nowhere"], "scenario", "nowhere"),
    (["controller=mpc"], "controller", "mpc"),
    (["fidelity=exact"], "fidelity", "exact"),
    (["fidelity.derivatives=spline"], "fidelity.derivatives", "spline"),
    (["fidelity.hessian=none"], "fidelity.hessian", "none"),
    (["fidelity.planar_clamp=maybe"], "fidelity.planar_clamp", "maybe"),
    (["fidelity.reference_trajectory=spline"], "fidelity.reference_trajectory", "spline"),
    (["fidelity.perturbation=position"], "fidelity.perturbation", "position"),
    (["fidelity.yielding_robot=middle"], "fidelity.yielding_robot", "middle"),
    (["fidelity.stop_at_collision=sometimes"], "fidelity.stop_at_collision", "sometimes"),
    (["fidelity=reference", "fidelity.divide_by_mass=0"], "fidelity.divide_by_mass", "0"),
    (["nominal.reference_horizon_divisor=0"], "nominal.reference_horizon_divisor", "0"),
    (["nominal.reference_end_time=inf"], "nominal.reference_end_time", "inf"),
    (["controller.liveness=2"], "controller.liveness", "2"),
    (["plant.mass=0"], "plant.mass", "0"),
    (["plant.inertia=[1,2]"], "plant.inertia", "[1, 2]"),
    (["nominal.preferred_speed=-1"], "nominal.preferred_speed", "-1"),
    (["sensor.point_budget=0"], "sensor.point_budget", "0"),
    (["metrics.arrival_radius=0"], "metrics.arrival_radius", "0"),
    (["scenario=forest", "scenario.starts=[[0,0,0,0]]"], "scenario.starts", "[[0, 0, 0, 0]]"),
    (["scenario=forest", "scenario.goals=[[0,1],[1,1]]"], "scenario.goals", "[[0, 1], [1, 1]]"),
    (["scenario=forest", "scenario.obstacles.radii=[0.25,0.25]"], "scenario.obstacles.radii", "[0.25, 0.25]"),
    (["mc.runs=3", "record=[0,9]"], "record", "[0, 9]"),
    (["liveness.thresh=[0.1"], "liveness.thresh", "[0.1"),
    # values must fit sim.dtype (float32 by default): within the key's range, but inf or 0 in the run
    (["liveness.zeta=1e308"], "liveness.zeta", "1e+308"),
    (["nominal.reference_end_time=-1e39"], "nominal.reference_end_time", "-1e+39"),
    (["cbf.delta=1e-40"], "cbf.delta", "1e-40"),
    (["liveness.release_distance=1e39"], "liveness.release_distance", "1e+39"),
    # valid values that scipy's Riccati solver cannot take (the nominal LQR gains)
    (["plant.mass=1e30"], "plant.mass", "1e+30"),
    (["plant.mass=1e-30", "nominal.input_weight=2"], "plant.mass", "1e-30"),
    # sensors (lpjax.sensing.sensors)
    (["sensor=sonar"], "sensor", "sonar"),
    (["sensor.model=sonar"], "sensor.model", "sonar"),
    (["sensor.noise=0.01"], "sensor.noise", "0.01"),
    (["sensor=exact", "sensor.range=3"], "sensor.range", "3"),
    (["sensor=lidar", "sensor.noise=-0.01"], "sensor.noise", "-0.01"),
    (["sensor=lidar", "sensor.dropout=1.5"], "sensor.dropout", "1.5"),
    (["sensor=lidar", "sensor.range=0"], "sensor.range", "0"),
    (["sensor.delay=-1"], "sensor.delay", "-1"),
    (["sensor=lidar", "sensor.horizontal_beams=0"], "sensor.horizontal_beams", "0"),
    (["sensor=depth_camera", "sensor.fov=180"], "sensor.fov", "180"),
    (["sensor=lidar", "controller=orca"], "sensor.model", "lidar"),
    (["sensor=lidar", "cbf.barrier=multi", "cbf.sampling_margin=cover"], "cbf.sampling_margin", "cover"),
    (["sensor.delay=1", "sensitivity.relax=true"], "sensitivity.relax", "true"),
]


@pytest.mark.parametrize("argv,key,value", INVALID, ids=[" ".join(a) for a, _, _ in INVALID])
def test_invalid_command_line(argv, key, value, tmp_path, capsys):
    out = tmp_path / "out"
    traces = dict(batching.TRACE_COUNT)
    code = sweep.main([*argv, f"hydra.run.dir={out}"])
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert code == 2, captured
    assert len(lines) == 1, captured.err
    assert lines[0].startswith("lpjax.sweep: error: ") and key in lines[0] and value in lines[0], lines[0]
    assert not out.exists() and list(tmp_path.iterdir()) == []
    assert batching.TRACE_COUNT == traces  # nothing was traced, let alone compiled
    print(" ".join(argv), "->", lines[0], file=sys.__stdout__)


def test_at_least_thirty_invalid_lines():
    assert len(INVALID) >= 30


def test_multirun_bad_value_stops_before_hydra_creates_a_sweep_dir(tmp_path):
    """-m in a real subprocess: refused before the launcher starts, no sweep directory."""
    out = tmp_path / "multi"
    result = subprocess.run([sys.executable, "-m", "lpjax.sweep", "-m", "liveness.thresh=0.1,-1", "hydra/launcher=joblib",
                             f"hydra.sweep.dir={out}"], capture_output=True, text=True, timeout=300,
                            env={**os.environ, "JAX_PLATFORMS": "cpu"}, cwd=tmp_path)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "liveness.thresh=-1" in lines[0], result.stderr
    assert list(tmp_path.iterdir()) == []


def _leaves(tree, prefix=""):
    if isinstance(tree, dict):
        for name, value in tree.items():
            yield from _leaves(value, f"{prefix}.{name}" if prefix else name)
    else:
        yield prefix


@pytest.mark.parametrize("group_choice", ["scenario=doorway", "scenario=forest", "scenario=intersection",
                                          "controller=lol", "fidelity=paper", "fidelity=reference"])
def test_schema_is_the_config_tree(group_choice):
    """Every key composed from conf/ is a schema key and every schema key is composed; the
    shipped configs validate."""
    with initialize_config_module("lpjax.conf", version_base=None):
        cfg = compose("config", overrides=[group_choice])
    schema.validate(cfg)
    composed = set(_leaves(OmegaConf.to_container(cfg, resolve=True)))
    assert composed == set(schema.KEYS)


def test_messages_name_the_allowed_values():
    with pytest.raises(schema.ConfigError, match=r"^liveness.thresh=-1: must be a finite number in \[0, pi\]$"):
        schema.check_override("liveness.thresh", [0.1, -1])
    with pytest.raises(schema.ConfigError, match=r"did you mean cbf.delta\?"):
        schema.check_override("cbf.delat", [0.1])
    with pytest.raises(schema.ConfigError, match=r"^sim.order='diagonal': must be one of \[sequential, simultaneous\]$"):
        schema.check_override("sim.order", ["diagonal"])
    with pytest.raises(schema.ConfigError, match=r"^scenario='doorwy': must be one of \[crowd, doorway\] "
                                                  r"\(did you mean doorway\?\)$"):
        schema.check_override("scenario", ["doorwy"], {"scenario": ["crowd", "doorway"]})
    with pytest.raises(schema.ConfigError, match=r"\(did you mean sequential\?\)$"):
        schema.check_override("sim.order", ["sequentail"])
    schema.check_override("mc.compile_cache", [None])
    schema.check_override("mc.shard", ["1/3"])
    schema.check_override("hydra.run.dir", ["anything"])


def test_values_must_fit_the_dtype():
    """float32 holds 3.4e38 at most and flushes nonzero magnitudes below 1.2e-38 to 0; float64 holds
    1e308; +-inf only where the key allows it."""
    with pytest.raises(schema.ConfigError, match=r"^liveness.zeta=1e\+308: must be a finite number >= 1 that "
                                                 r"float32 holds \(sim.dtype=float32: \|x\| in "
                                                 r"\[1.17549e-38, 3.40282e\+38\], 0\)$"):
        compose_config("liveness.zeta=1e308")
    compose_config("liveness.zeta=1e308", "sim.dtype=float64")
    compose_config("liveness.zeta=3e38", "cbf.delta=2e-38")
    with pytest.raises(schema.ConfigError, match=r"^scenario.starts=.*1e\+39.*float32 holds"):
        compose_config("scenario=forest", "scenario.starts=[[1e39,0]]")
    compose_config("sensor=lidar", "sensor.range=inf", "liveness.release_distance=inf")
