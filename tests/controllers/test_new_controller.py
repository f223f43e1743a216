"""Adding a control method needs no edit of the shared types, the config builders, the schema's rules,
the rollout or the report: a method defined entirely here ("goal_cap": fly straight to the goal at
a capped speed, slower near the static spheres), with its own static config (:class:`CapConfig`),
dynamic parameters (:class:`CapParams`, one key), scenario data (:class:`CapScene`), a rule and
capability flags, registered at test time (``lpjax.controllers.register``) and run through the
batched rollout as the sweep runs it.

Its key ``goal_cap.speed_cap`` is set on the composed config here; a packaged method declares its
keys in lpjax/config/schema.py's table, which is not the schema's rules.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd
import pytest
from hydra import compose, initialize_config_module
from jax import Array
from omegaconf import OmegaConf, open_dict

from lpjax import controllers
from lpjax.config import schema
from lpjax.config.schema import ConfigError, error_line
from lpjax.controllers.base import Command, Controller
from lpjax.engine import batching
from lpjax.sim import from_config
from lpjax.sweep import report

NAME = "goal_cap"
#: [1/s] the velocity loop's gain: F = m GAIN (v_desired - v) + m g e3.
GAIN = 1.5


@dataclasses.dataclass(frozen=True)
class CapConfig:
    """Static: ``axes``, how many world axes the method steers in (2: x and y, the plane; 3: all)."""

    axes: int = 2


class CapParams(NamedTuple):
    """Dynamic: ``speed_cap`` () [m/s], the fastest the method asks a robot to fly."""

    speed_cap: Array


class CapScene(NamedTuple):
    """The method's view of the scenario: the static spheres' ``centers`` (M, 3) and ``radii`` (M,) [m]."""

    centers: Array
    radii: Array


def static_config(cfg) -> CapConfig:
    return CapConfig(axes=int(cfg.goal_cap.axes))


def dynamic_params(cfg, dtype) -> CapParams:
    return CapParams(speed_cap=jnp.asarray(float(cfg.goal_cap.speed_cap), dtype))


def scenario_setup(cfg, scenario, centers, radii, dtype) -> CapScene:
    return CapScene(jnp.asarray(centers, dtype), jnp.asarray(radii, dtype))


def validate(data: dict) -> None:
    if data["sensor"]["delay"] != 0:
        raise ConfigError(error_line("sensor.delay", data["sensor"]["delay"],
                                     f"0 with controller.method={NAME} (it reads no sensor)"))


def command(view, seen, plan, carry, scenario, params, config, inputs=None) -> Command:
    """Toward the goal at min(speed cap, distance to the goal, clearance to the nearest sphere) per
    second: the robot slows within a second of its goal or of a sphere."""
    state = view.state
    steered = jnp.arange(3) < config.method_config.axes
    to_goal = jnp.where(steered, scenario.goals[view.robot] - state.position, 0.0)
    distance = jnp.linalg.norm(to_goal)
    spheres = scenario.method
    clearance = jnp.min(jnp.linalg.norm(spheres.centers - state.position, axis=-1) - spheres.radii, initial=jnp.inf)
    speed = jnp.minimum(params.method_params.speed_cap, jnp.maximum(jnp.minimum(distance, clearance), 0.0))
    desired = speed * to_goal / jnp.maximum(distance, 1e-9)
    mass, gravity = params.plant.mass, params.plant.gravity
    force = mass * GAIN * (desired - state.velocity) + mass * gravity * jnp.array([0.0, 0.0, 1.0], state.position.dtype)
    return Command(force, jnp.asarray(False), jnp.asarray(True), carry)


CONTROLLER = Controller(name=NAME, command=command, static_config=static_config, dynamic_params=dynamic_params,
                        scenario_setup=scenario_setup, validate=validate, planar_only=True,
                        doc="straight to the goal at a capped speed")


@pytest.fixture(autouse=True)
def registered():
    controllers.register(CONTROLLER)
    yield
    controllers.unregister(NAME)


def composed(*overrides: str, speed_cap: float = 0.5, axes: int = 2):
    """The packaged config of ``overrides`` with the method switched to goal_cap and its keys set."""
    with initialize_config_module("lpjax.conf", version_base=None):
        cfg = compose("config", overrides=["controller=lol", *overrides])
    with open_dict(cfg):
        cfg.controller.name = NAME
        cfg.controller.method = NAME
        cfg.goal_cap = {"speed_cap": speed_cap, "axes": axes}
    return cfg


def rules(cfg) -> None:
    schema.check_rules(OmegaConf.to_container(cfg, resolve=True))


def test_registered_at_run_time_and_forgotten_after():
    assert controllers.get(NAME) is CONTROLLER and NAME in controllers.names() and NAME not in controllers.METHODS
    controllers.unregister(NAME)
    with pytest.raises(ValueError, match="goal_cap"):
        controllers.get(NAME)
    with pytest.raises(ValueError, match="method of the package"):
        controllers.register(dataclasses.replace(CONTROLLER, name="lol"))


def test_the_schema_rules_ask_the_new_method():
    """Its own rule (the validate hook) and its flags (planar only, no point cloud, no liveness step) act
    through the shared rules, which name it only as the config does."""
    rules(composed("scenario=intersection"))  # nothing refused
    with pytest.raises(ConfigError) as own:
        rules(composed("sensor.delay=2"))
    assert str(own.value) == "sensor.delay=2: must be 0 with controller.method=goal_cap (it reads no sensor)"
    with pytest.raises(ConfigError) as liveness:
        rules(composed("controller.liveness=true"))
    assert str(liveness.value) == ("controller.liveness=true: must be false with controller.method=goal_cap "
                                   "(only livepoint has a liveness step)")
    with pytest.raises(ConfigError) as plane:
        rules(composed("scenario=window_3d", "fidelity.planar_clamp=false"))
    assert str(plane.value) == ("controller.method='goal_cap': must be one of [livepoint, lol, single] with "
                                "scenario=window_3d (its scenario.starts leave the plane z = 0; goal_cap plans in "
                                "that plane)")
    with pytest.raises(ConfigError) as sensor:
        rules(composed("sensor=lidar"))
    assert str(sensor.value).startswith("sensor.model='lidar': must be exact with controller.method=goal_cap (it plans")
    # a flag changes what the shared rule says: a 3-D variant is offered beside the CBF methods
    controllers.register(dataclasses.replace(CONTROLLER, planar_only=False))
    rules(composed("scenario=window_3d", "fidelity.planar_clamp=false"))


def test_the_config_builders_fill_the_generic_slots_from_its_hooks():
    cfg = composed("scenario=forest", speed_cap=0.4)
    scenario = from_config.scenario_from_config(cfg)
    config = from_config.sim_config_from_config(cfg)
    params = from_config.sim_params_from_config(cfg)
    assert config.method == NAME and config.method_config == CapConfig(axes=2)
    assert isinstance(params.method_params, CapParams)
    assert params.method_params.speed_cap.dtype == np.float32 and params.method_params.speed_cap == np.float32(0.4)
    assert isinstance(scenario.method, CapScene) and scenario.method.centers.shape == (8, 3)
    np.testing.assert_array_equal(np.asarray(scenario.method.radii), np.full(8, 0.25, np.float32))
    # the static subtree is part of the compile key, the dynamic one is not
    other = from_config.sim_config_from_config(composed("scenario=forest", axes=3))
    assert other != config and hash(other) != hash(config)
    assert from_config.sim_config_from_config(composed("scenario=forest", speed_cap=0.9)) == config
    assert from_config.run_inputs_from_config(cfg, scenario) is None and not CONTROLLER.host_plans


def test_it_flies_through_the_batched_rollout_and_its_key_sweeps_without_a_recompile():
    """Two runs each at speed caps 0.3 and 0.6 m/s, 60 steps (1.2 s) of the forest: one trace for both
    (the cap is a traced leaf); each flies toward its goal, no faster than its cap (the velocity loop
    approaches it from below; measured: 0.28 and 0.55 m/s at most), the faster one farther (0.17 and
    0.33 m measured)."""
    cfg = composed("scenario=forest", "sim.steps=60")
    scenario = from_config.scenario_from_config(cfg)
    config = dataclasses.replace(from_config.sim_config_from_config(cfg), record=True)
    seeds = np.arange(2, dtype=np.uint32)
    noises = np.full(2, 0.02, np.float32)
    nominal = np.array([True, False])
    traces = batching.TRACE_COUNT["rollout"]
    flown = {}
    for cap in (0.3, 0.6):
        params = from_config.sim_params_from_config(composed("scenario=forest", "sim.steps=60", speed_cap=cap))
        stacked = batching.stack_params([params], [2])
        metrics, records = jax.tree.map(np.asarray, batching.simulate_chunk(seeds, noises, nominal, scenario, stacked,
                                                                            config))
        speed = np.linalg.norm(records.velocity[..., :2], axis=-1)  # (run, step, robot)
        start = np.linalg.norm(records.position[:, 0, 0, :2] - np.asarray(scenario.goals)[0, :2], axis=-1)
        end = np.linalg.norm(records.position[:, -1, 0, :2] - np.asarray(scenario.goals)[0, :2], axis=-1)
        assert np.all(np.isfinite(records.position)) and np.all(metrics.status != 4)  # no numerical failure
        assert 0.8 * cap < speed.max() <= cap, (cap, speed.max())
        assert np.all(start - end > 0.4 * cap), (cap, start - end)
        flown[cap] = start - end
    assert batching.TRACE_COUNT["rollout"] == traces + 1
    assert np.all(flown[0.6] > 1.5 * flown[0.3]), flown


def test_the_report_explains_its_runs_by_its_flags():
    """Not a point-cloud CBF method, no liveness step: contacts are not set against cbf.delta, no
    liveness paragraph, and the baselines' note."""
    frame = pd.DataFrame({
        "status": ["collision", "deadlock"], "obstacle_collision": [True, False], "robot_collision": [False, False],
        "min_obstacle_clearance": [0.09, 0.4], "h_negative_steps": [2, 0], "min_robot_distance": [np.inf, np.inf],
        "arrival_time_0": [np.nan, np.nan], "liveness_activations": [4, 1], "event_step": [10, -1]})
    text = " ".join(report.explain(frame, composed("scenario=forest")))
    assert "Obstacle contacts" in text and "How the baselines fail, measured" in text
    assert "cbf.delta" not in text and "liveness step" not in text
