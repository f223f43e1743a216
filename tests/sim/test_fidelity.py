"""Each fidelity flag does what reference-code.md says the released code (or the paper) does."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import yaml

from helpers import compose_config, robot_command
from lpjax.sim import from_config as config_lib
from lpjax.sim import metrics
from lpjax.sensing.cloud import PointCloud
from lpjax.dynamics.geometry import hat
from lpjax.liveness.pairwise import velocity_state_perturbation
from lpjax.dynamics.nominal import rebuilt_cosine_reference
from lpjax.dynamics.plant import QuadState, advance, make_plant_params, state_derivative
from lpjax.controllers.livepoint import liveness_decision
from lpjax.sim.rollout import initial_carry, rollout, view_positions
from lpjax.scenarios.scene import make_scenario
from lpjax.sim.types import replaced

FIDELITY_DIR = __import__("pathlib").Path(__file__).resolve().parents[2] / "conf" / "fidelity"


def random_state(rng) -> QuadState:
    axis = rng.normal(size=3)
    rotation = np.asarray(jax.scipy.linalg.expm(jnp.asarray(hat(jnp.asarray(axis)))))
    return QuadState(*(jnp.asarray(x) for x in (rng.normal(size=3), rng.normal(size=3), rotation, rng.normal(size=3))))


def test_plant_without_division_by_mass_accelerates_m_times_the_consistent_plant():
    rng = np.random.default_rng(0)
    for mass in (0.92, 0.5, 2.0):
        consistent = make_plant_params(mass=mass, dtype=jnp.float64)
        code = make_plant_params(mass=mass, dtype=jnp.float64, divide_by_mass=False)
        for _ in range(20):
            state, thrust, moment = random_state(rng), jnp.asarray(abs(rng.normal()) * 20), jnp.asarray(rng.normal(size=3))
            a_consistent = state_derivative(state, thrust, moment, consistent).velocity
            a_code = state_derivative(state, thrust, moment, code).velocity
            np.testing.assert_allclose(a_code, mass * a_consistent, rtol=1e-12, atol=1e-12)
            # and the released code's formula, written out: f R e3 - m g e3
            expected = thrust * state.rotation[:, 2] - mass * 9.81 * jnp.array([0.0, 0.0, 1.0])
            np.testing.assert_allclose(a_code, expected, rtol=1e-12, atol=1e-12)
        # hover still balances at f = m g in both
        level = QuadState(jnp.zeros(3), jnp.zeros(3), jnp.eye(3), jnp.zeros(3))
        for params in (consistent, code):
            np.testing.assert_allclose(state_derivative(level, mass * 9.81, jnp.zeros(3), params).velocity, 0, atol=1e-12)


@pytest.mark.parametrize("start_speed,partner_speed", [(0.9, 0.6), (0.05, 0.6), (1.5, 1.5)])
def test_velocity_state_perturbation_drives_speed_to_partner_over_zeta_within_a_step(start_speed, partner_speed):
    """Applied after each of the 20 sub-steps (level hover: no other acceleration) the yielding
    robot's speed goes to s_partner / zeta (the code's 0.33 s_partner), its direction kept."""
    zeta = 1 / 0.33
    params = make_plant_params(dtype=jnp.float64, divide_by_mass=False)
    direction = np.array([0.6, 0.8, 0.0])
    state = QuadState(jnp.zeros(3), jnp.asarray(start_speed * direction), jnp.eye(3), jnp.zeros(3))

    def perturb(s):
        return s._replace(velocity=velocity_state_perturbation(s.velocity, jnp.asarray(partner_speed), zeta))

    final = advance(state, params.mass * params.gravity, jnp.zeros(3), params, 20, planar=True, after_substep=perturb)
    speed = float(jnp.linalg.norm(final.velocity))
    # the fixed point of the code's map |v| <- (|v| + zeta s) / (1 + zeta^2) * |v| / (|v| + 1e-6)
    np.testing.assert_allclose(speed, partner_speed / zeta, rtol=1e-4)
    np.testing.assert_allclose(np.asarray(final.velocity) / speed, direction, atol=1e-12)
    # one application is the code's formula written out
    v = jnp.asarray(start_speed * direction)
    c = np.array([start_speed, partner_speed])
    d = np.array([0.33, 1.0]) / np.hypot(0.33, 1.0)
    expected = np.asarray(v) * ((c @ d) * d)[0] / (start_speed + 1e-6)
    np.testing.assert_allclose(velocity_state_perturbation(v, jnp.asarray(partner_speed), zeta), expected, rtol=1e-12)


def test_rebuilt_cosine_reference_follows_the_code_formula_and_becomes_a_set_point():
    start, goal = jnp.array([0.25, 0.0, 0.0]), jnp.array([0.5, 3.0, 0.0])
    for t in (0.0, 0.7, 2.0, 3.9):
        ts = (20 - t) / 4
        phase = math.pi * t / ts
        x, v, a = rebuilt_cosine_reference(jnp.asarray(t), start, goal, 20.0, 4.0)
        span = np.asarray(goal - start)
        np.testing.assert_allclose(x, np.asarray(start) + span * (1 - math.cos(phase)) / 2, rtol=1e-6)
        np.testing.assert_allclose(v, span * math.pi / (2 * ts) * math.sin(phase), rtol=1e-6, atol=1e-7)
        np.testing.assert_allclose(a, span * (math.pi / ts) ** 2 * math.cos(phase) / 2, rtol=1e-6, atol=1e-7)
    for t in (4.01, 7.0, 25.0):  # t > Ts = (20 - t) / 4 from t = 4 on: the goal as a set-point
        x, v, a = rebuilt_cosine_reference(jnp.asarray(t), start, goal, 20.0, 4.0)
        np.testing.assert_array_equal(x, goal)
        np.testing.assert_array_equal(v, 0.0)
        np.testing.assert_array_equal(a, 0.0)


def three_robot_carry():
    from lpjax.sim.from_config import sim_config_from_config

    positions = jnp.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    cfg = compose_config("fidelity=reference")
    sim = sim_config_from_config(cfg)
    carry = initial_carry(positions, sim.__class__(**{**sim.__dict__, "num_robots": 3}))
    previous = positions - 0.1
    return carry._replace(previous_positions=previous), sim


@pytest.mark.parametrize("order", ["sequential", "simultaneous"])
def test_stale_views_see_each_other_robot_one_move_late(order):
    import dataclasses

    carry, sim = three_robot_carry()
    start = carry.states.position
    loop = start + 0.5  # the positions after the robots before have moved (sequential)
    stale = replaced(sim, {"num_robots": 3, "sim.order": order, "fidelity.stale_neighbors": True})
    fresh = replaced(stale, {"fidelity.stale_neighbors": False})
    for robot in range(3):
        np.testing.assert_array_equal(view_positions(robot, loop, carry, fresh), loop)
        seen = np.asarray(view_positions(robot, loop, carry, stale))
        for other in range(3):
            if other == robot:
                continue
            if order == "sequential" and other < robot:  # moved this step: seen from before that move
                np.testing.assert_array_equal(seen[other], start[other])
            else:  # moves after it (or simultaneous): seen from before its previous move
                np.testing.assert_array_equal(seen[other], carry.previous_positions[other])


@pytest.mark.parametrize("rule,yielder", [("lower_index", 0), ("slower", 1)])
def test_yielding_robot_rule(rule, yielder):
    """Head-on pair, robot 0 faster: the code perturbs robot 0 anyway; the paper's projection
    slows the slower robot 1."""
    import dataclasses

    cfg = compose_config("fidelity=reference", f"fidelity.yielding_robot={rule}")
    sim, params = config_lib.sim_config_from_config(cfg), config_lib.sim_params_from_config(cfg)
    states = QuadState(
        jnp.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]], jnp.float32),
        jnp.array([[0.8, 0.0, 0.0], [-0.5, 0.0, 0.0]], jnp.float32),
        jnp.broadcast_to(jnp.eye(3), (2, 3, 3)),
        jnp.zeros((2, 3)),
    )
    decision = liveness_decision(states, jnp.array([True, True]), params, dataclasses.replace(sim, num_robots=2))
    assert bool(decision.flagged)
    np.testing.assert_array_equal(decision.yields, [yielder == 0, yielder == 1])
    assert int(decision.partner[yielder]) == 1 - yielder
    assert float(decision.speed_factor[yielder]) < 1.0


def test_quadratic_fit_derivatives_reach_the_controller():
    """A one-point cloud makes h exactly quadratic, so the 216-offset fit gives the analytic
    derivatives (2(q - p), 2I) and the controller's command equals the analytic-Hessian one."""
    import dataclasses

    cfg = compose_config("scenario=forest", "sim.dtype=float64", "fidelity=reference",
                         "fidelity.reference_trajectory=goal_velocity")
    sim, params = config_lib.sim_config_from_config(cfg), config_lib.sim_params_from_config(cfg)
    one_point = make_scenario(starts=[[0.0, 0.0]], goals=[[2.0, 0.2]], obstacle_centers=[[0.6, 0.2]],
                              obstacle_radii=0.0, point_budget=1, dtype=jnp.float64)
    one_point = one_point._replace(static_cloud=PointCloud(one_point.static_cloud.points[:1], one_point.static_cloud.mask[:1]))
    state = QuadState(jnp.array([0.45, 0.2, 0.0]), jnp.array([0.3, 0.0, 0.0]), jnp.eye(3), jnp.zeros(3))
    args = (0, state, state.position[None], jnp.array([True]), 1.0, 0.5, state.position, one_point, params)
    fitted = robot_command(*args, sim)
    analytic = robot_command(*args, replaced(sim, {"fidelity.derivatives": "analytic", "fidelity.hessian": "point"}))
    assert bool(fitted[2].constraint_active)  # the constraint shapes the command
    for a, b in zip(jax.tree.leaves(fitted), jax.tree.leaves(analytic)):
        np.testing.assert_allclose(a, b, rtol=1e-8, atol=1e-10)


def head_on_pair(stop: bool):
    cfg = compose_config("controller=lol", "sim.steps=250", "cbf.delta=0.01", f"fidelity.stop_at_collision={stop}")
    free = make_scenario(starts=[[0.0, 0.0], [2.0, 0.02]], goals=[[2.0, 0.0], [0.0, 0.02]],
                         obstacle_centers=[], obstacle_radii=0.25, dtype=jnp.float32)
    sim, params = config_lib.sim_config_from_config(cfg), config_lib.sim_params_from_config(cfg)
    return jax.jit(lambda p: rollout(p, free, params, sim)[0])(free.starts)


def test_without_stop_at_collision_the_run_goes_on_and_is_still_a_collision():
    """delta = 0.01 lets two robots swapping places touch (centre distance < 0.2)."""
    stopped, continued = head_on_pair(True), head_on_pair(False)
    for m in (stopped, continued):
        assert int(m.status) == metrics.COLLISION and bool(m.robot_collision)
    assert int(stopped.event_step) == int(continued.event_step)  # the first collision
    assert np.all(np.asarray(stopped.arrival_step) == -1)  # frozen at the collision
    assert np.all(np.asarray(continued.arrival_step) > int(continued.event_step))  # flew on and arrived
    assert float(continued.min_robot_distance) <= float(stopped.min_robot_distance)


PAPER_TO_CODE = {  # reference-code.md: flag -> (paper preset, reference preset)
    "divide_by_mass": (True, False),
    "reference_trajectory": ("goal_velocity", "rebuilt_cosine"),
    "derivatives": ("analytic", "quadratic_fit"),
    "normalize_desired_y": (True, False),
    "planar_clamp": (True, True),
    "stale_neighbors": (False, True),
    "liveness_fold": (True, True),
    "liveness_approaching_only": (True, False),
    "perturbation": ("speed_reference", "velocity_state"),
    "yielding_robot": ("slower", "lower_index"),
    "stop_at_collision": (True, False),
}


def test_presets_set_every_flag_and_the_readme_table_documents_each():
    paper = yaml.safe_load((FIDELITY_DIR / "paper.yaml").read_text())["fidelity"]
    reference = yaml.safe_load((FIDELITY_DIR / "reference.yaml").read_text())
    assert set(paper) == set(reference["fidelity"])
    for flag, (in_paper, in_code) in PAPER_TO_CODE.items():
        assert paper[flag] == in_paper and reference["fidelity"][flag] == in_code, flag
    assert math.isclose(1 / reference["liveness"]["zeta"], 0.33) and reference["liveness"]["thresh"] == 0.3
    readme = (FIDELITY_DIR.parents[1] / "docs" / "fidelity.md").read_text()  # the presets table
    for flag in paper:
        if flag != "name":
            assert f"`fidelity.{flag}`" in readme, flag
    # composed, the reference preset reaches the simulator's static and dynamic settings
    cfg = compose_config("fidelity=reference")
    sim, params = config_lib.sim_config_from_config(cfg), config_lib.sim_params_from_config(cfg)
    fidelity = sim.fidelity
    assert (fidelity.reference_trajectory, fidelity.perturbation, fidelity.yielding_robot) == \
        ("rebuilt_cosine", "velocity_state", "lower_index")
    assert fidelity.stale_neighbors and not fidelity.stop_at_collision and not fidelity.normalize_desired_y
    assert fidelity.derivatives == "quadratic_fit"
    assert float(params.plant.acceleration_divisor) == 1.0
    np.testing.assert_allclose(float(params.liveness.thresh), 0.3)
