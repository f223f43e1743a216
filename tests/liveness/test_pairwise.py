"""Liveness angle on hand-computed cases, detection, and the liveness-set projection."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lpjax.liveness.pairwise import (
    deadlock_flag, liveness_angle, project_to_liveness_set, speed_scale, threshold_from_zeta,
)
from lpjax.dynamics.nominal import goal_velocity_reference

EPS = 1e-8


def with_eps(dot, norms):
    """The hand value arccos(dot / (norms + eps)) -- eps = 1e-8 moves collinear cases by ~1e-4 rad."""
    return math.acos(dot / (norms + EPS))


def pair(p_i, v_i, p_j, v_j):
    return jnp.asarray(p_j, float) - jnp.asarray(p_i, float), jnp.asarray(v_j, float) - jnp.asarray(v_i, float)


def test_head_on():
    dp, dv = pair([0, 0, 0], [1, 0, 0], [1, 0, 0], [-1, 0, 0])
    theta = with_eps(-2.0, 2.0)  # |dp| = 1, |dv| = 2, <dp, dv> = -2
    assert float(liveness_angle(dp, dv, EPS, fold=False)) == pytest.approx(theta, abs=1e-12)
    assert float(liveness_angle(dp, dv, EPS, fold=True)) == pytest.approx(math.pi - theta, abs=1e-12)
    assert bool(deadlock_flag(dp, dv, 0.3, EPS, fold=True, approaching_only=True))
    assert not bool(deadlock_flag(dp, dv, 0.3, EPS, fold=False))  # the paper's text, unfolded


def test_symmetric_right_angle_approach_reads_zero():
    # intersection: one robot from the south, one from the west, same speed, same distance
    dp, dv = pair([0, -1, 0], [0, 1, 0], [-1, 0, 0], [1, 0, 0])  # dp = (-1, 1), dv = (1, -1)
    # |dp||dv| = sqrt(2) sqrt(2) rounds to 2 + 4e-16: arccos near -1 amplifies it to ~2e-12 rad
    assert float(liveness_angle(dp, dv, EPS)) == pytest.approx(math.pi - with_eps(-2.0, 2.0), abs=1e-10)


def test_perpendicular_relative_motion_reads_half_pi():
    dp, dv = pair([0, 0, 0], [0, 0, 0], [1, 0, 0], [0, 1, 0])
    assert float(liveness_angle(dp, dv, EPS)) == pytest.approx(math.pi / 2)
    dp, dv = pair([0, 0, 0], [0, 0, 0], [1, 0, 0], [-1, 1, 0])  # 135 degrees -> folded 45
    assert float(liveness_angle(dp, dv, EPS, fold=False)) == pytest.approx(3 * math.pi / 4)
    assert float(liveness_angle(dp, dv, EPS)) == pytest.approx(math.pi / 4)


def test_receding_pair_is_flagged_only_without_approaching_only():
    dp, dv = pair([0, 0, 0], [-1, 0, 0], [1, 0, 0], [1, 0, 0])
    assert float(liveness_angle(dp, dv, EPS, fold=False)) == pytest.approx(with_eps(2.0, 2.0), abs=1e-12)
    assert bool(deadlock_flag(dp, dv, 0.3, EPS, fold=True, approaching_only=False))
    assert not bool(deadlock_flag(dp, dv, 0.3, EPS, fold=True, approaching_only=True))


@pytest.mark.parametrize("dtype", [jnp.float32, jnp.float64])
def test_zero_relative_speed_is_not_flagged_and_has_finite_gradient(dtype):
    dp = jnp.array([0.5, 0.0, 0.0], dtype)
    dv = jnp.zeros(3, dtype)
    assert float(liveness_angle(dp, dv, EPS)) == pytest.approx(math.pi / 2)
    assert not bool(deadlock_flag(dp, dv, 0.3, EPS))
    grads = jax.grad(lambda p, v: liveness_angle(p, v, EPS), argnums=(0, 1))(dp, dv)
    assert all(np.all(np.isfinite(np.asarray(g))) for g in grads)
    # exactly collinear: arccos at -1; gradient finite
    g = jax.grad(lambda v: liveness_angle(dp, v, EPS))(jnp.array([-1.0, 0.0, 0.0], dtype))
    assert np.all(np.isfinite(np.asarray(g)))


def test_threshold_from_zeta():
    assert threshold_from_zeta(2.0) == pytest.approx(0.3217505544)


def brute_force_nearest(s_i, s_j, zeta):
    """Nearest point of the liveness set by dense sampling of its two boundary rays."""
    t = np.linspace(0, 10, 400_001)
    rays = np.concatenate([np.stack([zeta * t, t], 1), np.stack([t, zeta * t], 1)])
    if s_i >= zeta * s_j or s_j >= zeta * s_i:
        return np.array([s_i, s_j])
    d = np.linalg.norm(rays - np.array([s_i, s_j]), axis=1)
    return rays[np.argmin(d)]


@settings(max_examples=60, deadline=None)
@given(st.floats(0, 3), st.floats(0, 3), st.floats(1, 4))
def test_projection_is_the_nearest_point_of_the_liveness_set(s_i, s_j, zeta):
    projection = project_to_liveness_set(jnp.asarray(s_i), jnp.asarray(s_j), jnp.asarray(zeta))
    new = np.asarray(projection.speeds)
    assert new[0] >= zeta * new[1] - 1e-9 or new[1] >= zeta * new[0] - 1e-9  # in the set
    assert np.all(new >= -1e-12)
    expected = brute_force_nearest(s_i, s_j, zeta)
    assert np.linalg.norm(new - [s_i, s_j]) <= np.linalg.norm(expected - [s_i, s_j]) + 1e-4


def test_projection_tie_lower_index_yields_and_equal_speeds_give_ratio_zeta():
    projection = project_to_liveness_set(jnp.asarray(1.0), jnp.asarray(1.0), jnp.asarray(2.0))
    np.testing.assert_allclose(projection.speeds, [0.6, 1.2])
    assert int(projection.yielding) == 0
    projection = project_to_liveness_set(jnp.asarray(1.0), jnp.asarray(1.1), jnp.asarray(2.0))
    assert int(projection.yielding) == 0  # the slower one yields: the smaller change
    projection = project_to_liveness_set(jnp.asarray(1.1), jnp.asarray(1.0), jnp.asarray(2.0))
    assert int(projection.yielding) == 1


def test_scaling_the_reference_speed_never_changes_heading():
    rng = np.random.default_rng(0)
    for _ in range(20):
        p, g = jnp.asarray(rng.normal(size=3)), jnp.asarray(rng.normal(size=3))
        base = goal_velocity_reference(p, g, 1.0, 0.5)
        for factor in (0.3, 0.6, 1.2):
            scaled = goal_velocity_reference(p, g, 1.0 * factor, 0.5)
            np.testing.assert_allclose(scaled, factor * base, rtol=1e-12)
    assert float(speed_scale(jnp.asarray(0.6), jnp.asarray(1.0), 1e-3)) == pytest.approx(0.6)
    assert float(speed_scale(jnp.asarray(0.6), jnp.asarray(0.0), 1e-3)) == 1.0
