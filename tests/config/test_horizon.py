"""sim.steps' default: ceil(sim.horizon_multiple x T_line / sim.control_dt), T_line the farthest robot's
|goal - start| / nominal.preferred_speed, resolved while a config is composed (like liveness.thresh from
liveness.zeta); an explicit sim.steps wins. Config level only: nothing compiles."""

import glob
import math
import os

import numpy as np
import pytest

from helpers import compose_config
from lpjax.config import schema
from lpjax.config.compose import GridPoint, compose_points
from lpjax.sweep.executor import plan_groups

SCENARIOS = sorted(os.path.splitext(os.path.basename(p))[0]
                   for p in glob.glob(os.path.join(os.path.dirname(schema.__file__), "..", "..", "conf", "scenario",
                                                   "*.yaml")))

#: Every scenario's default horizon [control steps] at the defaults (3x, 1 m/s, 0.02 s), as docs/scenarios.md
#: lists it: (robots, farthest straight line [m]) beside it in the docs.
HORIZONS = {"circle_swap": 600, "circle_swap_obstacles": 600, "crowd": 600, "doorway": 452, "doorway_k": 750,
            "forest": 601, "hallway_swap": 600, "intersection": 300, "intersection_4": 450, "random_field": 750,
            "window_3d": 627}


def expected_steps(cfg, multiple=3.0, speed=1.0, dt=0.02) -> int:
    """The formula, computed apart from lpjax.config.derived: numpy norms, the smallest whole number of
    steps whose time reaches multiple x T_line (within 1e-9 s)."""
    starts = np.array([list(p) + [0.0] * (3 - len(p)) for p in cfg.scenario.starts], float)
    goals = np.array([list(p) + [0.0] * (3 - len(p)) for p in cfg.scenario.goals], float)
    needed = multiple * np.linalg.norm(goals - starts, axis=1).max() / speed
    steps = int(np.floor(needed / dt))
    while steps * dt < needed - 1e-9:
        steps += 1
    return max(1, steps)


def test_the_scenarios_are_all_listed():
    assert SCENARIOS == sorted(HORIZONS)


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_every_scenario_s_default_horizon_is_three_straight_line_times(scenario):
    overrides = [f"scenario={scenario}"] + (["fidelity.planar_clamp=false"] if scenario == "window_3d" else [])
    cfg = compose_config(*overrides)
    assert cfg.sim.steps == expected_steps(cfg) == HORIZONS[scenario]
    assert isinstance(cfg.sim.steps, int)


def test_the_horizon_follows_its_inputs_and_an_explicit_value_wins():
    for overrides, kwargs in ((["sim.horizon_multiple=2"], dict(multiple=2.0)),
                              (["nominal.preferred_speed=0.7"], dict(speed=0.7)),
                              (["sim.control_dt=0.01"], dict(dt=0.01)),
                              (["scenario=circle_swap", "scenario.count=4", "scenario.extent=3"], {})):
        cfg = compose_config(*overrides)
        assert cfg.sim.steps == expected_steps(cfg, **kwargs), overrides
    assert compose_config("scenario=circle_swap", "scenario.extent=3").sim.steps == 900
    assert compose_config("sim.steps=400").sim.steps == 400
    assert compose_config("sim.steps=400", "nominal.preferred_speed=0.5").sim.steps == 400


def test_a_zero_preferred_speed_needs_an_explicit_horizon():
    with pytest.raises(schema.ConfigError, match=r"^sim.steps: its default .* needs nominal.preferred_speed > 0"):
        compose_points([GridPoint(["nominal.preferred_speed=0"], {})])
    (cfg, _), = compose_points([GridPoint(["nominal.preferred_speed=0", "sim.steps=100"], {})])
    assert cfg.sim.steps == 100


def test_compose_points_says_which_derived_keys_followed_their_inputs():
    points = [GridPoint([], {}), GridPoint(["sim.steps=400", "liveness.thresh=0.3"], {}),
              GridPoint(["fidelity=reference"], {})]
    compose_points(points)
    assert points[0].derived == {"liveness.thresh": True, "sim.steps": True}
    assert points[1].derived == {"liveness.thresh": False, "sim.steps": False}
    assert points[2].derived == {"liveness.thresh": False, "sim.steps": True}  # the preset sets thresh: 0.3


def test_points_apart_in_a_derived_horizon_do_not_share_a_program():
    """nominal.preferred_speed is dynamic, but it moves the derived sim.steps (static): two groups; with
    sim.steps set, one."""
    for fixed, groups in (([], [[0], [1]]), (["sim.steps=400"], [[0, 1]])):
        points = [GridPoint(fixed + [f"nominal.preferred_speed={v}"], {"nominal.preferred_speed": v})
                  for v in ("0.5", "1.0")]
        configs = compose_points(points)
        plans = plan_groups(points, configs)
        assert [[i for i, _ in plan.members] for plan in plans] == groups, fixed
        assert [int(plan.members[0][1].sim.steps) for plan in plans] == \
            ([904, 452] if not fixed else [400])
