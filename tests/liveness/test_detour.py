"""liveness.detour=right (lpjax.liveness.detour): the reference turns clockwise around robots ahead."""

import jax.numpy as jnp
import numpy as np
import pytest

from lpjax.liveness import detour


def angle(others, present=None, reference=(1.0, 0.0, 0.0), distance=1.0, max_angle=0.8):
    positions = jnp.asarray([[0.0, 0.0, 0.0]] + [list(o) + [0.0] for o in others])
    present = jnp.ones(len(positions), bool) if present is None else jnp.asarray([True] + list(present))
    return float(detour.detour_angle(0, positions[0], jnp.asarray(reference), positions, present, distance,
                                     max_angle))


def test_only_near_robots_ahead_turn_the_reference():
    assert angle([(2.0, 0.0)]) == 0.0  # beyond the distance
    assert angle([(-0.5, 0.0)]) == 0.0  # behind
    assert angle([(0.0, 0.5)]) == pytest.approx(0.0, abs=1e-12)  # beside: not ahead
    assert angle([(0.5, 0.0)], present=[False]) == 0.0  # arrived robots do not count
    # straight ahead at half the distance: half the largest turn; the nearest-ahead robot decides
    assert angle([(0.5, 0.0)]) == pytest.approx(0.4)
    assert angle([(0.5, 0.0), (0.25, 0.0)]) == pytest.approx(0.8 * 0.75)
    # at 45 degrees ahead: weighted by the cosine
    assert angle([(0.3, 0.3)]) == pytest.approx(0.8 * (1 - np.hypot(0.3, 0.3)) * np.cos(np.pi / 4))


def test_turn_right_is_clockwise_seen_from_above_and_keeps_speed_and_z():
    turned = np.asarray(detour.turn_right(jnp.asarray([1.0, 0.0, 0.3]), jnp.asarray(np.pi / 2)))
    np.testing.assert_allclose(turned, [0.0, -1.0, 0.3], atol=1e-7)
    v = jnp.asarray([0.6, -0.8, 0.0])
    np.testing.assert_allclose(np.linalg.norm(np.asarray(detour.turn_right(v, jnp.asarray(0.37)))), 1.0, rtol=1e-6)
