"""liveness.hold (lpjax.liveness.hold): hand-computed holds and releases, hold=none equal to the
paper's step, k = 3 with masks, the joint-stage carry threaded through the rollout, the config checks.

Hand values (zeta = 2, liveness.thresh = pi/4 - atan(1/2) = 0.3218, release_thresh = pi/4): the
projection of (s_lead, s_yield) on {s_lead >= 2 s_yield} moves it by m = (2 s_yield - s_lead) / 5
along (1, -2) when outside the cone.
"""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from helpers import compose_config
from lpjax.sim import from_config as config_lib
from lpjax.liveness import hold as liveness_hold
from lpjax.sim import rollout
from lpjax.sim.from_config import ConfigError
from lpjax.controllers import livepoint
from lpjax.controllers.base import StepView
from lpjax.liveness.pairwise import liveness_angle
from lpjax.dynamics.plant import QuadState
from lpjax.sim.types import replaced

THRESH = math.pi / 4 - math.atan(0.5)


def states_of(positions, velocities) -> QuadState:
    """Planar states (k, 3) from (x, y) positions [m] and velocities [m/s], level attitude."""
    p = jnp.asarray([[*x, 0.0] for x in positions], jnp.float64)
    v = jnp.asarray([[*x, 0.0] for x in velocities], jnp.float64)
    k = p.shape[0]
    return QuadState(p, v, jnp.broadcast_to(jnp.eye(3), (k, 3, 3)), jnp.zeros((k, 3)))


def setup(hold, *overrides):
    cfg = compose_config("sim.dtype=float64", f"liveness.hold={hold}", *overrides)
    return config_lib.sim_config_from_config(cfg), config_lib.sim_params_from_config(cfg)


def joint(states, carry, params, sim, moving=None):
    moving = jnp.ones((states.position.shape[0],), bool) if moving is None else jnp.asarray(moving)
    return livepoint.joint(StepView(states, moving, moving, jnp.asarray(True), jnp.asarray(0), carry), None, params,
                           sim)


def ell(p_i, v_i, p_j, v_j):
    dp = jnp.asarray([p_j[0] - p_i[0], p_j[1] - p_i[1], 0.0])
    dv = jnp.asarray([v_j[0] - v_i[0], v_j[1] - v_i[1], 0.0])
    return float(liveness_angle(dp, dv, 1e-8, True))


# Two robots crossing at right angles, states chosen step by step (robot 0 from the south, robot 1
# from the west); the comments give each step's hand values.
STEPS = [
    # 0: equidistant, speeds 0.9 / 1.0: ell = 0.053 -> flagged; robot 0 slower -> yields;
    #    m = (1.8 - 1.0) / 5 = 0.16: s1' = 1.16, s0' = 0.9 - 0.32 = 0.58
    ([(0.0, -1.0), (-1.0, 0.0)], [(0.0, 0.9), (1.0, 0.0)]),
    # 1: robot 0 slowed, robot 1 nearer: ell = 0.575, above thresh, below pi/4 -> the paper drops
    #    the flag; held: ratio 1/0.6 < 2, m = (1.2 - 1.0) / 5 = 0.04: s1' = 1.04, s0' = 0.52
    ([(0.0, -1.0), (-0.5, 0.0)], [(0.0, 0.6), (1.0, 0.0)]),
    # 2: robot 1 past the crossing: ell = 1.494 > pi/4 (angle releases), <dp, dv> = 0.3 - 0.36 < 0
    #    (still closing: passed holds, same factors as step 1)
    ([(0.0, -0.6), (0.3, 0.0)], [(0.0, 0.6), (1.0, 0.0)]),
    # 3: <dp, dv> = 0.5 - 0.3 = 0.2 > 0: separating -> passed releases
    ([(0.0, -0.5), (0.5, 0.0)], [(0.0, 0.6), (1.0, 0.0)]),
]

FLAGGED = (0.58 / 0.9, 1.16)
HELD = (0.52 / 0.6, 1.04)
FREE = (1.0, 1.0)
EXPECTED = {  # hold -> per step: (acting, factors, robot 0 yields to 1 in the carry)
    "none": [(True, FLAGGED, None), (False, FREE, None), (False, FREE, None), (False, FREE, None)],
    "angle": [(True, FLAGGED, True), (True, HELD, True), (False, FREE, False), (False, FREE, False)],
    "passed": [(True, FLAGGED, True), (True, HELD, True), (True, HELD, True), (False, FREE, False)],
}


def test_hand_case_angles_are_where_the_comments_say():
    for positions, velocities in STEPS:
        assert 0 <= ell(positions[0], velocities[0], positions[1], velocities[1]) <= math.pi / 2
    values = [ell(p[0], v[0], p[1], v[1]) for p, v in STEPS]
    assert values[0] < THRESH < values[1] < math.pi / 4 < values[2]
    assert values[1] == pytest.approx(math.pi - math.acos(-1.1 / (math.hypot(0.5, 1) * math.hypot(1, 0.6))), abs=1e-6)


@pytest.mark.parametrize("hold", ["none", "angle", "passed"])
def test_hold_rule_step_by_step(hold):
    """Flag at step 0; at step 1 ell is above thresh but below release_thresh: the paper's step
    lets go, both holds keep robot 0 yielding to robot 1 (factors recomputed with those roles);
    angle releases at step 2, passed at step 3 (the closest approach has passed)."""
    sim, params = setup(hold, "scenario=intersection")
    carry = livepoint.joint_init(sim, jnp.float64)
    assert carry == () if hold == "none" else not bool(jnp.any(carry.yields))
    for step, ((positions, velocities), (acting, factors, held)) in enumerate(zip(STEPS, EXPECTED[hold])):
        plan = joint(states_of(positions, velocities), carry, params, sim)
        decision = plan.data
        assert bool(plan.activated) == acting, step
        np.testing.assert_allclose(decision.speed_factor, factors, rtol=1e-12, atol=0, err_msg=f"step {step}")
        np.testing.assert_array_equal(decision.yields, [acting, False], err_msg=f"step {step}")
        if acting:
            assert int(decision.partner[0]) == 1
        carry = plan.carry
        if hold == "none":
            assert carry == ()
        else:
            np.testing.assert_array_equal(carry.yields, [[False, held], [False, False]], err_msg=f"step {step}")


def test_held_roles_win_over_a_fresh_flag_with_other_roles():
    """Held: robot 0 yields to 1. Now robot 1 is the slower one of a head-on pair: the paper's
    step would make robot 1 yield; the hold keeps robot 0 yielding (0.8 / 0.5 < 2:
    m = (1.6 - 0.5) / 5 = 0.22, s1' = 0.72, s0' = 0.8 - 0.44 = 0.36)."""
    states = states_of([(0.0, 0.0), (1.0, 0.0)], [(0.8, 0.0), (-0.5, 0.0)])
    sim, params = setup("angle")
    paper = livepoint.liveness_decision(states, jnp.ones((2,), bool), params, sim)
    np.testing.assert_array_equal(paper.yields, [False, True])
    held = liveness_hold.HoldState(jnp.asarray([[False, True], [False, False]]))
    plan = joint(states, held, params, sim)
    np.testing.assert_array_equal(plan.data.yields, [True, False])
    np.testing.assert_allclose(plan.data.speed_factor, [0.36 / 0.8, 0.72 / 0.5], rtol=1e-12)
    np.testing.assert_array_equal(plan.carry.yields, held.yields)


def random_states(seed, k):
    rng = np.random.default_rng(seed)
    positions = rng.uniform(-1, 1, (k, 2))
    # velocities towards a point near the centroid, so that several pairs are flagged
    target = positions.mean(0) + rng.normal(0, 0.05, 2)
    velocities = (target - positions) * rng.uniform(0.3, 1.5, (k, 1))
    return states_of(positions, velocities)


@pytest.mark.parametrize("rule", ["slower", "lower_index"])
def test_hold_none_is_the_paper_step_and_a_first_hold_step_equals_it(rule):
    """hold=none: joint's decision is liveness_decision's, exactly, and nothing is carried. With a
    hold and nothing held yet the decision is the same (the hold only adds pairs)."""
    flagged = 0
    base, params = setup("none", f"fidelity.yielding_robot={rule}")
    for seed in range(10):
        k = 3  # one shape: eager ops compile once per shape
        states = random_states(seed, k)
        moving = jnp.asarray(np.random.default_rng(seed).uniform(size=k) > 0.15)
        sim = dataclasses.replace(base, num_robots=k)
        paper = livepoint.liveness_decision(states, moving, params, sim)
        plan = joint(states, (), params, sim, moving)
        assert plan.carry == ()
        for got, want in zip(plan.data, paper):
            np.testing.assert_array_equal(got, want)
        flagged += int(paper.flagged)
        for hold in ("angle", "passed"):
            held_sim = replaced(sim, {"liveness.hold": hold})
            first = joint(states, liveness_hold.initial_state(k), params, held_sim, moving)
            np.testing.assert_array_equal(first.data.flagged, paper.flagged)
            np.testing.assert_array_equal(first.data.yields, paper.yields)
            np.testing.assert_allclose(first.data.speed_factor, paper.speed_factor, rtol=1e-14)
            yielding = np.asarray(paper.yields)
            np.testing.assert_array_equal(np.asarray(first.data.partner)[yielding], np.asarray(paper.partner)[yielding])
    assert flagged >= 3  # the comparison covered flagged steps


# k = 3: robot 0 and 1 as at step 1 above (held, not flagged now); robots 1 and 2 head-on on y = 0
# (ell = 0 -> flagged; s1 = 1.0 < s2 = 1.2: robot 1 yields; m = (2.0 - 1.2) / 5 = 0.16:
# s2' = 1.36, s1' = 0.68); pair (0, 2): ell = pi - acos(-0.8) = 0.644 > thresh, not flagged.
THREE = states_of([(0.0, -1.0), (-0.5, 0.0), (0.5, 0.0)], [(0.0, 0.6), (1.0, 0.0), (-1.2, 0.0)])


def test_three_robots_held_and_fresh_pairs():
    sim, params = setup("angle")
    sim = dataclasses.replace(sim, num_robots=3)
    held = liveness_hold.HoldState(jnp.zeros((3, 3), bool).at[0, 1].set(True))
    plan = joint(THREE, held, params, sim)
    # robot 1 leads in (0, 1) (factor 1.04) and yields in (1, 2) (0.68): the smaller wins
    np.testing.assert_allclose(plan.data.speed_factor, [0.52 / 0.6, 0.68, 1.36 / 1.2], rtol=1e-12)
    np.testing.assert_array_equal(plan.data.yields, [True, True, False])
    np.testing.assert_array_equal(plan.data.partner[:2], [1, 2])
    expected = np.zeros((3, 3), bool)
    expected[0, 1] = expected[1, 2] = True
    np.testing.assert_array_equal(plan.carry.yields, expected)
    # the paper's step sees only the fresh pair
    paper = joint(THREE, (), params, replaced(sim, {"liveness.hold": "none"}))
    np.testing.assert_allclose(paper.data.speed_factor, [1.0, 0.68, 1.36 / 1.2], rtol=1e-12)


def test_three_robots_a_robot_that_stops_moving_leaves_its_held_pairs():
    """Robot 2 has arrived (not moving): its held pair with robot 1 is dropped and the fresh flag
    (1, 2) no longer counts; the held pair (0, 1) goes on."""
    sim, params = setup("passed")
    sim = dataclasses.replace(sim, num_robots=3)
    held = liveness_hold.HoldState(jnp.zeros((3, 3), bool).at[0, 1].set(True).at[2, 1].set(True))
    plan = joint(THREE, held, params, sim, moving=[True, True, False])
    np.testing.assert_allclose(plan.data.speed_factor, [0.52 / 0.6, 1.04, 1.0], rtol=1e-12)
    np.testing.assert_array_equal(plan.data.yields, [True, False, False])
    expected = np.zeros((3, 3), bool)
    expected[0, 1] = True
    np.testing.assert_array_equal(plan.carry.yields, expected)
    # and with robot 0 gone too nothing is held
    plan = joint(THREE, held, params, sim, moving=[False, True, False])
    assert not bool(plan.activated) and not bool(jnp.any(plan.carry.yields))


def test_release_rules_on_pair_arrays():
    """released() on hand geometry: angle (with and without approaching_only) and passed (with the
    distance clause)."""
    geometry = liveness_hold.PairGeometry(angle=jnp.asarray([0.2, 0.9, 0.2, 0.2]),
                                          approach=jnp.asarray([-1.0, -1.0, 0.5, -1.0]),
                                          distance=jnp.asarray([1.0, 1.0, 1.0, 3.0]))
    angle = liveness_hold.released("angle", geometry, math.pi / 4, 2.0, approaching_only=True)
    np.testing.assert_array_equal(angle, [False, True, True, False])
    angle = liveness_hold.released("angle", geometry, math.pi / 4, 2.0, approaching_only=False)
    np.testing.assert_array_equal(angle, [False, True, False, False])
    passed = liveness_hold.released("passed", geometry, math.pi / 4, 2.0, approaching_only=True)
    np.testing.assert_array_equal(passed, [False, False, True, True])
    with pytest.raises(ValueError):
        liveness_hold.released("none", geometry, 0.0, 0.0, True)


def test_rollout_threads_the_joint_carry():
    """Two control steps of the doorway: with hold=passed the joint carry holds the pair flagged
    in the second step (both robots start at rest: nothing is flagged in the first); with none the
    carry is ()."""
    for hold in ("passed", "none"):
        cfg = compose_config(f"liveness.hold={hold}", "mc.init_noise=0")
        sim, params = config_lib.sim_config_from_config(cfg), config_lib.sim_params_from_config(cfg)
        scenario = config_lib.scenario_from_config(cfg)
        step = jax.jit(lambda c: rollout.control_step(c, scenario, params, sim)[0])
        carry = rollout.initial_carry(scenario.starts, sim)
        carry = step(step(carry))
        assert int(carry.metrics.liveness_activations) == 1
        if hold == "none":
            assert carry.joint == ()
        else:
            yields = np.asarray(carry.joint.yields)
            assert yields.sum() == 1 and yields[0, 1] != yields[1, 0]


def test_config_checks():
    with pytest.raises(ConfigError, match="liveness.hold"):
        compose_config("liveness.hold=angle", "controller=lol")
    with pytest.raises(ConfigError, match="liveness.hold"):
        compose_config("liveness.hold=passed", "controller.liveness=false")
    with pytest.raises(ConfigError, match="release_thresh"):
        compose_config("liveness.hold=angle", "liveness.release_thresh=0.3")
    compose_config("liveness.hold=passed", "liveness.release_thresh=0.3")  # read only by angle
    with pytest.raises(ConfigError, match="did you mean angle"):
        compose_config("liveness.hold=angel")
    with pytest.raises(ConfigError, match="release_distance"):
        compose_config("liveness.hold=passed", "liveness.release_distance=0")
    sim, params = setup("passed", "liveness.release_distance=1.5")
    assert sim.liveness.hold == "passed" and float(params.liveness.release_distance) == 1.5
    assert float(setup("none")[1].liveness.release_thresh) == pytest.approx(math.pi / 4)
    from lpjax.config.schema import DYNAMIC_KEYS

    assert {"liveness.release_thresh", "liveness.release_distance"} <= DYNAMIC_KEYS
    assert "liveness.hold" not in DYNAMIC_KEYS
