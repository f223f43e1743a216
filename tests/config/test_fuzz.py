"""Command lines drawn from the key declarations (Hypothesis): every valid one composes and runs with
finite outputs or is refused in one line, every invalid one exits 2 naming its key, nothing written,
never a traceback.

Values come from each key's declaration in lpjax.config.schema (KEYS: type, bounds, choices,
``infinite``): valid values inside the declared range or choices, invalid ones outside it, of the
wrong type, or beyond what ``sim.dtype`` holds, and combinations of valid values that the schema's
rules forbid. The refusals never compile, so they run many examples; the running property draws
only dynamic keys near their defaults (within a factor 4), so its examples share one compiled
program (a run of 2 runs x 20 steps each); a wider running property, static keys included (a
compile each), is marked slow. The extremes of a declared range compose (or are refused in one
line) but are not run: some are valid and diverge (cbf.delta=1e30, tracking.rate_gain=1e30 end in
status numerical_failure, which the sweep reports as such; tests/sim/test_faults.py).
Examples are derandomized: the default suite is reproducible. A failing example's command line is
in the assertion message."""

import contextlib
import io
import math
import os
import tempfile

import numpy as np
import pytest
from hypothesis import HealthCheck, currently_in_test_context, event, given, settings
from hypothesis import strategies as st
from omegaconf import OmegaConf

import lpjax
import lpjax.conf
from lpjax.config import schema
from lpjax.config.compose import compose_points, expand_overrides
from lpjax.sim.from_config import scenario_from_config, sim_config_from_config, sim_params_from_config
from lpjax.sim.metrics import STATUS_NAMES
from lpjax import sweep  # the package: the command (main) and the sweep's work (execute, ...)

KEYS = schema.KEYS
#: (sim.steps' default follows the scenario's starts and goals, which the schema alone leaves unset: None)
DEFAULTS = {k: OmegaConf.select(OmegaConf.structured(schema.ConfigSchema), k, throw_on_resolution_failure=False)
            for k in KEYS}
CONF = os.path.dirname(os.path.abspath(lpjax.conf.__file__))
#: Each config group's options: the presets in conf/<group>/.
GROUP_OPTIONS = {group: sorted(name[:-5] for name in os.listdir(os.path.join(CONF, group)) if name.endswith(".yaml"))
                 for group in schema.GROUPS}
#: The refusals' examples: many (nothing compiles); the running property's: few (a run each).
REFUSALS = settings(max_examples=200, derandomize=True, deadline=None, database=None,
                    suppress_health_check=[HealthCheck.too_slow])
COMBINATIONS = settings(REFUSALS, max_examples=100)
COMPOSITIONS = settings(REFUSALS, max_examples=100)
RUNS = settings(REFUSALS, max_examples=4)
SLOW_RUNS = settings(REFUSALS, max_examples=30)
#: Float32's largest finite value (schema.FLOAT_RANGES's).
FLOAT32_MAX = schema.FLOAT_RANGES["float32"][1]


def text(value) -> str:
    """A Python value as command-line text (Hydra's grammar)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if value is None:
        return "null"
    if isinstance(value, float):
        return "nan" if math.isnan(value) else ("inf" if value == math.inf else "-inf" if value == -math.inf
                                                 else repr(value))
    if isinstance(value, list):
        return "[" + ",".join(text(v) for v in value) + "]"
    return str(value)


def bounds(key: str) -> tuple:
    """(low, high, low excluded, high excluded) of a number key (None: unbounded)."""
    m = KEYS[key].meta
    low = m["ge"] if m.get("ge") is not None else m.get("gt")
    high = m["le"] if m.get("le") is not None else m.get("lt")
    return low, high, m.get("gt") is not None, m.get("lt") is not None


def near_default(key: str) -> tuple:
    """A band of allowed values near the default: a factor 4 either side (clipped to the range)."""
    default = DEFAULTS[key]
    low, high, _, _ = bounds(key)
    if isinstance(default, str) or default is None:  # an interpolation (liveness.thresh) or none
        default = 0.3 if key == "liveness.thresh" else 1.0
    if math.isinf(default):
        band = (1.0, 10.0)
    elif default == 0:
        band = (0.0, 0.05)
    else:
        band = (abs(default) / 4, abs(default) * 4) if default > 0 else (default * 4, default / 4)
    band = (band[0] if low is None else max(band[0], low), band[1] if high is None else min(band[1], high))
    return band


def number_values(key: str, near: bool):
    """Valid numbers of a float or int key: near the default, or anywhere in the declared range."""
    spec = KEYS[key]
    low, high, open_low, open_high = bounds(key)
    if spec.kind == "int":
        band = near_default(key)
        return st.integers(int(math.ceil(band[0])) + (1 if open_low and band[0] == low else 0), int(band[1]))
    if near:
        lo, hi = near_default(key)
        return st.floats(lo, hi, exclude_min=open_low and lo == low, exclude_max=open_high and hi == high)
    return st.floats(low, high, exclude_min=open_low, exclude_max=open_high, allow_nan=False,
                     allow_infinity=bool(spec.meta.get("infinite")))


def valid_values(key: str, near: bool = True):
    """A strategy of valid values of ``key`` (alone: a rule may still refuse a combination)."""
    spec = KEYS[key]
    if key == "plant.inertia":
        return number_values("plant.mass", near).map(lambda m: m * DEFAULTS["plant.inertia"] / DEFAULTS["plant.mass"])
    if spec.kind == "bool":
        return st.booleans()
    if spec.kind == "str":
        if spec.meta.get("choices"):
            return st.sampled_from(spec.meta["choices"])
        return st.from_regex(r"[a-z][a-z0-9_]{0,11}", fullmatch=True)
    if spec.kind in ("int", "float"):
        values = number_values(key, near)
        return st.one_of(st.none(), values) if spec.optional else values
    raise AssertionError(key)


#: Keys whose valid values the drawn command lines set (the others need structure: points, a shard,
#: a cache directory, a weights file; they are covered by the invalid and the rule properties).
DRAWN = sorted(k for k, s in KEYS.items() if s.kind in ("bool", "str", "int", "float") or k == "plant.inertia")
DRAWN = [k for k in DRAWN if k not in ("mc.compile_cache", "mc.shard", "mpnet.weights", "mc.devices",
                                       "mc.chunk", "mc.runs", "sim.dtype", "sim.steps")]
#: The running property's keys: dynamic ones whose other values every controller and sensor takes
#: (sensor.noise/dropout/range need a ray sensor: a rule; liveness.thresh moves the flag).
RUNNING = [k for k in sorted(schema.DYNAMIC_KEYS) if k in DRAWN and k not in
           ("sensor.noise", "sensor.dropout", "sensor.range")]


def invalid_values(key: str):
    """A strategy of values ``key`` refuses on its own: out of range, the wrong type, beyond float32."""
    spec = KEYS[key]
    wrong_type = st.sampled_from(["abc", "[1,2]"]) if spec.kind in ("int", "float", "bool") else st.just(None)
    if key == "plant.inertia":
        return st.sampled_from([0, -1.0, [1, 2], "heavy", [[1, 0, 0], [0, 1, 0], [0, 0, -1]], 1e39])
    if key in ("scenario.starts", "scenario.goals", "scenario.obstacles.centers"):
        return st.sampled_from([[[0, 0, 0, 0]], [[0, "a"]], [[0, math.nan]], 3, [[1e39, 0]]])
    if key == "scenario.obstacles.radii":
        return st.sampled_from([0, -0.25, [0.25, -1.0], "wide", math.inf])
    if key.startswith("scenario.region."):
        return st.sampled_from([[1, 2], [0, 0, math.nan], "box", 5])
    if key == "record":
        return st.sampled_from([[-1], [1.5], "all", [[0]]])
    if key == "mc.shard":
        return st.sampled_from(["2/2", "half", "1/0", 3])
    if key == "scenario.paper_labels":
        return st.sampled_from([5, [1, 2], "R1"])
    if spec.kind == "bool":
        return st.one_of(st.integers(-3, 3), st.sampled_from(["maybe", "yes_no"]), st.floats(0.1, 2.0))
    if spec.kind == "str":
        choices = spec.meta.get("choices")
        if choices:
            strings = st.from_regex(r"[a-z][a-z_]{0,11}", fullmatch=True).filter(
                lambda s: s not in choices and s not in ("true", "false", "null", "inf", "nan"))
            return st.one_of(strings, st.integers(-5, 5), st.booleans())
        return st.one_of(st.integers(-5, 5), st.floats(0.5, 2.0), st.just([1, 2]))  # names take strings only
    low, high, open_low, open_high = bounds(key)
    options = [wrong_type, st.just(math.nan) if spec.kind == "float" else st.floats(0.25, 0.75).map(lambda x: 2 + x)]
    if spec.kind == "float" and not spec.meta.get("infinite"):
        options.append(st.sampled_from([math.inf, -math.inf]))
    if low is not None:
        below = st.floats(low - 1e3, low, exclude_max=not open_low, allow_nan=False) if spec.kind == "float" \
            else st.integers(int(low) - 1000, int(low) - (0 if open_low else 1))
        options.append(below)
    if high is not None:
        above = st.floats(high, high + 1e3, exclude_min=not open_high, allow_nan=False) if spec.kind == "float" \
            else st.integers(int(high) + (0 if open_high else 1), int(high) + 1000)
        options.append(above)
    if spec.kind == "float" and (high is None or high > FLOAT32_MAX):
        options.append(st.floats(1e39, 1e300).map(lambda x: x if low is None or low >= 0 else -x))  # inf in float32
    if spec.kind == "float" and (low is None or low <= 0) and (high is None or high > 0):
        options.append(st.floats(1e-300, 1e-39))  # in range, but 0 in float32 (a subnormal, flushed)
    if spec.optional:
        return st.one_of(*options).filter(lambda v: v is not None)
    return st.one_of(*options)


def refused(argv: list[str]) -> str:
    """Run ``python -m lpjax.sweep argv`` in this process, in a fresh directory; assert it exited 2 with
    one line on stderr and wrote nothing. Returns the line."""
    command = "python -m lpjax.sweep " + " ".join(argv)
    with tempfile.TemporaryDirectory() as tmp:
        out, err = io.StringIO(), io.StringIO()
        try:
            with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
                code = sweep.main([*argv, f"hydra.run.dir={tmp}/out"])
        except BaseException as error:  # noqa: BLE001 (any escape is a traceback on the command line)
            pytest.fail(f"{command}: raised {type(error).__name__}: {error}")
        lines = err.getvalue().strip().splitlines()
        assert code == 2, f"{command}: exit {code}, stderr {err.getvalue()!r}"
        assert len(lines) == 1 and lines[0].startswith("lpjax.sweep: error: "), f"{command}: {err.getvalue()!r}"
        assert "Traceback" not in err.getvalue() + out.getvalue(), command
        assert os.listdir(tmp) == [], f"{command}: wrote {os.listdir(tmp)}"
    return lines[0]


# --- invalid values: exit 2, one line naming the key, nothing written -------------------------------

@REFUSALS
@given(st.data())
def test_an_invalid_value_exits_2_naming_its_key(data):
    key = data.draw(st.sampled_from(sorted(KEYS)), label="key")
    value = data.draw(invalid_values(key), label="value")
    argv = [f"{key}={text(value)}"]
    line = refused(argv)
    assert key in line, f"python -m lpjax.sweep {argv[0]}: the message does not name {key}: {line}"


#: Combinations of valid values that a rule of the schema forbids: (draw) -> (overrides, the keys one of
#: which the message names).
def _rules():
    def hold(draw):
        value = draw(st.sampled_from(["angle", "passed"]))
        other = draw(st.sampled_from(["controller=lol", "controller=orca", "controller.liveness=false"]))
        return [other, f"liveness.hold={value}"], ["liveness.hold"]

    def release(draw):
        thresh = draw(st.floats(0.2, 1.0))
        release = draw(st.floats(0.0, thresh, exclude_max=True))
        return ["liveness.hold=angle", f"liveness.thresh={thresh!r}", f"liveness.release_thresh={release!r}"], \
            ["liveness.release_thresh"]

    def set_rule(draw):
        other = draw(st.sampled_from(["liveness.hold=angle", "liveness.hold=passed", "fidelity=reference",
                                      "fidelity.perturbation=velocity_state", "sensitivity.relax=true",
                                      "controller=lol", "controller.liveness=false"]))
        return [other, "liveness.rule=set"], ["liveness.rule", "liveness.hold"]

    def multi_only(draw):
        key, value = draw(st.sampled_from([("cbf.multi_order", "urgency"), ("cbf.sampling_margin", "cover")]))
        barrier = draw(st.sampled_from(["nearest", "softmin"]))
        return [f"cbf.barrier={barrier}", f"{key}={value}"], [key]

    def barrier_fit(draw):
        barrier = draw(st.sampled_from(["softmin", "multi"]))
        return ["fidelity.derivatives=quadratic_fit", f"cbf.barrier={barrier}"], ["cbf.barrier"]

    def in_plane(draw):
        return ["fidelity.planar_clamp=false", "cbf.in_plane=true"], ["cbf.in_plane"]

    def softmin_motion(draw):
        motion = draw(st.sampled_from(["reciprocal", "margin"]))
        return ["cbf.barrier=softmin", f"cbf.neighbor_motion={motion}"], ["cbf.neighbor_motion"]

    def exact_sensor(draw):
        key = draw(st.sampled_from(["sensor.noise", "sensor.dropout", "sensor.range"]))
        value = draw(st.floats(0.01, 0.9) if key != "sensor.range" else st.floats(0.5, 50.0))
        return ["sensor=exact", f"{key}={value!r}"], [key]

    def ray_sensor_controller(draw):
        sensor = draw(st.sampled_from(["lidar", "depth_camera"]))
        controller = draw(st.sampled_from(["orca", "mpc_cbf", "mpnet"]))
        return [f"sensor={sensor}", f"controller={controller}"], ["sensor.model"]

    def relax_sensor(draw):
        other = draw(st.sampled_from(["sensor=lidar", "sensor=depth_camera", "sensor.delay=1", "sensor.delay=3"]))
        return [other, "sensitivity.relax=true"], ["sensitivity.relax"]

    def cover_ray(draw):
        sensor = draw(st.sampled_from(["lidar", "depth_camera"]))
        return [f"sensor={sensor}", "cbf.barrier=multi", "cbf.sampling_margin=cover"], ["cbf.sampling_margin"]

    def liveness_switch(draw):
        controller = draw(st.sampled_from(["lol", "single", "orca", "mpc_cbf", "mpnet"]))
        return [f"controller={controller}", "controller.liveness=true"], ["controller.liveness"]

    def replay(draw):
        case = draw(st.sampled_from(["other_method", "out_of_range", "single_without"]))
        if case == "other_method":
            return ["controller=lol", f"controller.replayed_robot={draw(st.integers(0, 1))}"], \
                ["controller.replayed_robot"]
        if case == "out_of_range":
            return ["controller=single", f"controller.replayed_robot={draw(st.integers(2, 9))}"], \
                ["controller.replayed_robot"]
        return ["controller=single", "controller.replayed_robot=-1"], ["controller.replayed_robot"]

    def record(draw):
        runs = draw(st.integers(1, 5))
        index = draw(st.integers(runs + 1, runs + 10))
        return [f"mc.runs={runs}", f"record=[0,{index}]"], ["record"]

    def family_numbers(draw):
        key = draw(st.sampled_from(["count", "extent", "gap", "obstacle_count"]))
        value = {"count": 3, "extent": 2.0, "gap": 0.4, "obstacle_count": 2}[key]
        scenario = draw(st.sampled_from(["doorway", "intersection", "forest"]))
        return [f"scenario={scenario}", f"scenario.{key}={value}"], [f"scenario.{key}"]

    def layout_seed(draw):
        scenario = draw(st.sampled_from(["circle_swap", "doorway_k", "doorway"]))
        return [f"scenario={scenario}", f"scenario.layout_seed={draw(st.integers(1, 100))}"], ["scenario.layout_seed"]

    def family_range(draw):
        scenario, count = draw(st.sampled_from([("circle_swap", 65), ("circle_swap", 1), ("doorway_k", 9),
                                                ("intersection_4", 3), ("random_field", 17)]))
        return [f"scenario={scenario}", f"scenario.count={count}"], ["scenario.count"]

    def off_plane(draw):
        case = draw(st.sampled_from(["clamp", "method"]))
        if case == "clamp":
            return ["scenario=window_3d", "fidelity.planar_clamp=true"], ["fidelity.planar_clamp"]
        controller = draw(st.sampled_from(["orca", "mpc_cbf", "mpnet"]))
        return ["scenario=window_3d", "fidelity.planar_clamp=false", f"controller={controller}"], \
            ["controller.method", "fidelity.planar_clamp"]

    def sweep_element(draw):
        key = draw(st.sampled_from(["cbf.delta", "liveness.zeta", "mc.init_noise", "sim.steps"]))
        good = "400" if key == "sim.steps" else text(DEFAULTS[key])  # (sim.steps' default is derived)
        bad = {"cbf.delta": "-0.1", "liveness.zeta": "0.5", "mc.init_noise": "-1", "sim.steps": "0"}[key]
        return [f"{key}={good},{bad}"], [key]

    def shards(draw):
        return ["mc.shard=0/2,1/2"], ["mc.shard"]

    return [hold, release, set_rule, multi_only, barrier_fit, in_plane, softmin_motion, exact_sensor,
            ray_sensor_controller, relax_sensor, cover_ray, liveness_switch, replay, record, family_numbers,
            layout_seed, family_range, off_plane, sweep_element, shards]


RULES = _rules()


@COMBINATIONS
@given(st.data())
def test_a_forbidden_combination_exits_2_naming_a_key_of_it(data):
    rule = data.draw(st.sampled_from(RULES), label="rule")
    overrides, keys = rule(data.draw)
    argv = ["mc.runs=1", "sim.steps=2", *overrides] if not any(o.startswith("mc.runs=") for o in overrides) \
        else ["sim.steps=2", *overrides]
    line = refused(argv)
    assert any(key in line for key in keys), f"python -m lpjax.sweep {' '.join(argv)}: names none of {keys}: {line}"


# --- valid values: compose (and build the simulator's trees) or a one-line refusal ------------------

@st.composite
def valid_command_lines(draw, keys=tuple(DRAWN), near=True, groups=True, most=3):
    """Group choices and 1 to ``most`` keys set to valid values (a rule may still refuse the combination)."""
    argv = []
    if groups:
        for group, options in GROUP_OPTIONS.items():
            if draw(st.booleans()):
                argv.append(f"{group}={draw(st.sampled_from(options))}")
    chosen = draw(st.lists(st.sampled_from(sorted(keys)), min_size=1, max_size=most, unique=True))
    for key in chosen:
        argv.append(f"{key}={text(draw(valid_values(key, near)))}")
    return argv


def _count(outcome: str) -> None:
    """How many examples composed, in Hypothesis's statistics (--hypothesis-show-statistics)."""
    if currently_in_test_context():
        event(outcome)


def composed_or_refused(argv: list[str]):
    """The composed config of ``argv`` and the simulator's trees built from it, or None when a one-line
    ConfigError refused it; any other exception fails the test with the command line."""
    command = "python -m lpjax.sweep " + " ".join(argv)
    try:
        _, points = expand_overrides(argv)
        cfg = compose_points(points)[0][0]
        trees = sim_config_from_config(cfg), scenario_from_config(cfg), sim_params_from_config(cfg)
    except schema.ConfigError as error:
        assert len(str(error).splitlines()) == 1 and str(error), f"{command}: refused in {str(error)!r}"
        _count("refused in one line")
        return None
    except Exception as error:  # noqa: BLE001
        pytest.fail(f"{command}: valid values raised {type(error).__name__}: {error}")
    _count("composed")
    return cfg, trees


@COMPOSITIONS
@given(valid_command_lines(near=False))
def test_valid_values_compose_or_are_refused_in_one_line(argv):
    """Any key near its default, any float anywhere in its declared range, under any presets."""
    composed_or_refused(argv)


def _assert_finite_outputs(argv, cfg, results):
    """Every run ended in a status other than numerical failure; no float column holds +-inf; the columns
    every run defines are finite (the others are NaN where their event did not happen: an arrival, a
    region crossing; min_robot_distance with one robot, min_obstacle_clearance without obstacles; the
    distances of a run that never stepped: MPNet's planning_failure at step 0)."""
    command = "lpjax.run(" + repr(argv) + ")"
    runs = results.runs
    assert len(runs) == 2 * len(results.points), command
    assert set(runs.status) <= set(STATUS_NAMES) - {"numerical_failure", "running"}, \
        f"{command}: statuses {sorted(set(runs.status))}"
    floats = runs.select_dtypes("float")
    assert not np.isinf(floats.to_numpy()).any(), f"{command}: inf in {list(floats.columns[np.isinf(floats).any()])}"
    defined = [c for c in floats.columns if c.startswith(("start_", "path_length_"))
               or (c == "min_robot_distance" and len(cfg.scenario.starts) > 1)
               or (c == "min_obstacle_clearance" and len(cfg.scenario.obstacles.centers))]
    stepped = runs.steps_run.to_numpy() > 0
    bad = [c for c in defined if not np.isfinite(runs[c].to_numpy()[stepped if "distance" in c or "clearance" in c
                                                                    else slice(None)]).all()]
    assert not bad, f"{command}: non-finite {bad}"


@RUNS
@given(valid_command_lines(keys=tuple(RUNNING), groups=False, most=8))
def test_valid_dynamic_values_run_with_finite_outputs(argv):
    """2 runs x 20 steps of the default game with dynamic keys near their defaults: one compiled program
    for every example (the same static configuration), finite outputs, or a one-line refusal."""
    full = ["sim.steps=20", *argv]
    composed = composed_or_refused(full)
    if composed is not None:
        _assert_finite_outputs(full, composed[0], lpjax.run(full, runs=1))


@pytest.mark.slow
@SLOW_RUNS
@given(valid_command_lines())
def test_valid_command_lines_run_with_finite_outputs(argv):
    """Any presets and any keys near their defaults, static ones included (a compile each)."""
    full = ["sim.steps=20", "sensor.point_budget=2000", *argv] if not any(a.startswith("sensor.point_budget=")
                                                                           for a in argv) else ["sim.steps=20", *argv]
    composed = composed_or_refused(full)
    if composed is not None:
        _assert_finite_outputs(full, composed[0], lpjax.run(full, runs=1))


def test_the_properties_can_fail():
    """A valid value is not refused, and an exit code other than 2 is caught."""
    with pytest.raises(AssertionError, match="exit 0"):
        refused(["--cfg", "job", "cbf.delta=0.12"])
    assert composed_or_refused(["cbf.delta=0.12"]) is not None
    assert composed_or_refused(["liveness.zeta=1e308"]) is None
