"""Property-based tests (hypothesis) of the safety core, float64, on the forest's real point cloud:

- a robot that starts safe, with a clearance margin covering the distance its speed carries it in
  one control step, keeps h >= 0 at every RK4 sub-step of that step (consistent plant, full
  controller: nominal, CBF-QP, force tracking);
- (xfail, a known limitation with a pinned counterexample) a robot starting at rest anywhere safe
  (1 mm clearance margin) and driven towards any goal keeps h >= 0 for 50 control steps (1 s);
- liveness is symmetric in the pair and invariant to rotating and translating the scene.
(The QP's barrier condition whenever feasible is tests/test_qp.py::test_constraint_holds_whenever_feasible.)
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st

from helpers import compose_config, robot_command, simulation_inputs
from lpjax.sim import from_config as config_lib
from lpjax.barriers.point_cloud import barrier_value
from lpjax.dynamics.geometry import hat
from lpjax.dynamics.plant import QuadState, advance, rest_state
from lpjax.controllers.livepoint import liveness_decision

SETTINGS = settings(max_examples=40, deadline=None)
#: From rest the attitude loop needs ~0.3 s to tilt the body: over 1 s the robot gets up to speed
#: and the CBF must brake it (a controller told delta = 1 mm fails this within 1 s, not within 0.2 s).
REST_STEPS = 50


@pytest.fixture(scope="module")
def forest():
    cfg, scenario, sim, params = simulation_inputs("scenario=forest", "sim.dtype=float64")
    assert scenario.starts.dtype == jnp.float64 and sim.fidelity.planar_clamp

    def control_step(state, goal):
        """One control step from ``state`` towards ``goal``: the state after it and h at every sub-step."""
        sc = scenario._replace(goals=goal[None])
        thrust, moment, _ = robot_command(0, state, state.position[None], jnp.ones((1,), bool), 1.0, 0.0,
                                          state.position, sc, params, sim)
        final, substeps = advance(state, thrust, moment, params.plant, sim.sim.substeps, sim.fidelity.planar_clamp,
                                  record_substeps=True)
        h = jax.vmap(lambda q: barrier_value(q, scenario.static_cloud, params.cbf.delta))(substeps.position)
        return final, h

    def steps(state, goal, count):
        return jax.lax.scan(lambda s, _: control_step(s, goal), state, None, length=count)

    clearance = jax.jit(lambda q: jnp.sqrt(jnp.min(jnp.sum((scenario.static_cloud.points - q) ** 2, axis=-1))))
    centers = np.asarray(cfg.scenario.obstacles.centers, float)
    return {"centers": np.concatenate([centers, np.zeros((len(centers), 1))], axis=1),
            "radii": np.full(len(centers), float(cfg.scenario.obstacles.radii)), "one": jax.jit(control_step), "rest": jax.jit(lambda s, g: steps(s, g, REST_STEPS)), "clearance": clearance,
            "delta": float(params.cbf.delta), "dt": float(params.sim.control_dt)}


coordinate_x = st.floats(-1.3, 1.6)
angle = st.floats(0.0, 2 * math.pi)
goal = st.tuples(coordinate_x, st.floats(0.0, 4.5))
sphere = st.integers(0, 7)  # the forest's eight spheres


def near_sphere(forest, index, bearing, gap):
    """A point at clearance delta + ``gap`` from sphere ``index``'s sampled surface, outside every
    sphere (a point inside one is not safe, whatever its distance to the sampled surface)."""
    center, radius = forest["centers"][index], forest["radii"][index]
    position = center + (radius + forest["delta"] + gap) * np.array([math.cos(bearing), math.sin(bearing), 0.0])
    inside = np.linalg.norm(forest["centers"] - position, axis=1) <= forest["radii"]
    assume(not inside.any())
    return jnp.asarray(position), float(forest["clearance"](jnp.asarray(position))) - forest["delta"]


@SETTINGS
@given(index=sphere, bearing=angle, extra=st.floats(0.0, 0.3), speed=st.floats(0.0, 1.0), heading=angle, target=goal)
def test_h_stays_nonnegative_over_a_step_with_a_speed_margin(forest, index, bearing, extra, speed, heading, target):
    # the distance covered in one step at this speed, plus 1 mm for what the body's acceleration adds
    # in 0.02 s from a level attitude (1/2 a dt^2 at a = 5 m/s^2)
    margin = speed * forest["dt"] + 1e-3
    position, gap = near_sphere(forest, index, bearing, margin + extra)
    assume(gap >= margin)  # another sphere may be nearer
    velocity = speed * jnp.array([math.cos(heading), math.sin(heading), 0.0])
    state = rest_state(position)._replace(velocity=velocity)
    _, h = forest["one"](state, jnp.array([*target, 0.0]))
    assert float(jnp.min(h)) >= 0.0, (float(jnp.min(h)), gap)


@pytest.mark.xfail(strict=True, reason=(
    "known limitation, measured: the barrier sees only the single nearest point, so an obstacle ahead "
    "is ignored until it becomes the nearest; at that switch psi1 = h' + 2h < 0 and the robot cuts in "
    "(docs/known-behaviour.md). Pinned: from rest 1 mm outside sphere 4, goal (0, 0): h = -0.0031 after "
    "0.98 s, and the robot passes through sphere 1 (also with the QP force applied exactly to a double "
    "integrator, so not the tracking lag). Turn this into a plain test when the barrier handles switches."))
@SETTINGS
@given(index=sphere, bearing=angle, extra=st.floats(0.0, 0.3), target=goal)
@example(index=4, bearing=4.0, extra=0.0, target=(0.0, 0.0))
def test_h_stays_nonnegative_from_rest_for_a_second(forest, index, bearing, extra, target):
    position, gap = near_sphere(forest, index, bearing, 1e-3 + extra)
    assume(gap >= 1e-3)
    _, h = forest["rest"](rest_state(position), jnp.array([*target, 0.0]))
    assert float(jnp.min(h)) >= 0.0, (float(jnp.min(h)), gap)


# ----- liveness -----

@pytest.fixture(scope="module")
def liveness():
    cfg = compose_config("scenario=doorway", "sim.dtype=float64")
    sim = config_lib.sim_config_from_config(cfg)
    params = config_lib.sim_params_from_config(cfg)

    @jax.jit
    def factors(position, velocity):
        states = QuadState(position, velocity, jnp.broadcast_to(jnp.eye(3), (2, 3, 3)), jnp.zeros((2, 3)))
        decision = liveness_decision(states, jnp.ones((2,), bool), params, sim)
        return decision.speed_factor, decision.flagged

    return factors, float(params.liveness.thresh)


vector = st.lists(st.floats(-2.0, 2.0), min_size=3, max_size=3)


def _rotation(axis, angle_):
    axis = np.asarray(axis, float)
    axis = axis / np.linalg.norm(axis)
    k = np.asarray(hat(jnp.asarray(axis)))
    return np.eye(3) + math.sin(angle_) * k + (1 - math.cos(angle_)) * k @ k  # Rodrigues


def _angle(dp, dv):
    return math.acos(max(-1.0, min(1.0, float(dp @ dv) / (np.linalg.norm(dp) * np.linalg.norm(dv)))))


@SETTINGS
@given(p0=vector, p1=vector, v0=vector, v1=vector)
def test_liveness_is_symmetric_in_the_pair(liveness, p0, p1, v0, v1):
    factors, _ = liveness
    p, v = np.array([p0, p1]), np.array([v0, v1])
    assume(np.linalg.norm(p[1] - p[0]) > 1e-3)
    speeds = np.linalg.norm(v, axis=1)
    assume(abs(speeds[0] - speeds[1]) > 1e-6)  # an exact tie is broken by index, on purpose
    f, flagged = factors(jnp.asarray(p), jnp.asarray(v))
    g, flagged_swapped = factors(jnp.asarray(p[::-1].copy()), jnp.asarray(v[::-1].copy()))
    assert bool(flagged) == bool(flagged_swapped)
    np.testing.assert_array_equal(np.asarray(f), np.asarray(g)[::-1])


@SETTINGS
@given(p0=vector, p1=vector, v0=vector, v1=vector, axis=vector, turn=angle, shift=vector)
def test_liveness_is_invariant_to_rotating_and_translating_the_scene(liveness, p0, p1, v0, v1, axis, turn, shift):
    factors, threshold = liveness
    p, v = np.array([p0, p1]), np.array([v0, v1])
    assume(np.linalg.norm(axis) > 1e-3 and np.linalg.norm(p[1] - p[0]) > 1e-3)
    assume(np.linalg.norm(v[1] - v[0]) > 1e-3)
    # away from the threshold, where a rounding-level change of the angle cannot flip the flag
    folded = min(_angle(p[1] - p[0], v[1] - v[0]), math.pi - _angle(p[1] - p[0], v[1] - v[0]))
    assume(abs(folded - threshold) > 1e-6)
    rotation = _rotation(axis, turn)
    f, flagged = factors(jnp.asarray(p), jnp.asarray(v))
    g, flagged_moved = factors(jnp.asarray(p @ rotation.T + np.asarray(shift)), jnp.asarray(v @ rotation.T))
    assert bool(flagged) == bool(flagged_moved)
    np.testing.assert_allclose(np.asarray(g), np.asarray(f), rtol=1e-9, atol=1e-12)
