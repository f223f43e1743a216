"""ORCA on dense crowds: fuzz against RVO2 (``pyrvo``), and the speed-disc property.

Crowds: k = 2..16 agents uniform in a square of half-width 0.4 + 0.1 k [m], velocities uniform
in the speed disc, preferred velocities uniform in a disc of 1.5 max_speed (so some are
clipped); radius 0.3 m, neighbor_dist 5 m, max_neighbors 10 (crowds of 12 or more have more
agents in range than slots), time_horizon 2 s, max_speed 1 m/s, time_step 0.1 s, no obstacles.
Many pairs overlap, so colliding-pair lines and linearProgram3 are common. Each crowd is padded
to 16 agents with ``agent_mask``, so every step runs one compiled program per dtype and
``rvo2_bisectors``.

Oracles. ``pyrvo`` is RVO2 itself, in float32. :func:`rvo2_step` below is RVO2's agent step
written out scalar by scalar in a chosen number type: in float32 it reproduces pyrvo bit for
bit (asserted on every crowd, so it is RVO2's algorithm, checked against RVO2), and in 50-digit
mpmath it is the same algorithm without rounding ("exact").

Why an exact reference: RVO2's linearProgram3 passes each bisector line through the point X
where two agent lines cross; for nearly anti-parallel lines X is far away (|X| / max_speed up
to 6e3 here) while the bisector passes near the speed disc, and linearProgram1's discriminant
(p.d)^2 + r^2 - |p|^2 then cancels terms of size |X|^2. So RVO2's own float32 velocity is off
by up to ~50 eps32 max(1, cond) [m/s], cond = max |X|^2 / max_speed^2 over the bisectors the
agent's linearProgram3 builds (up to 0.05 m/s, and speeds up to 1.05 max_speed, in the slow
sample; 0.5 m/s and 1.22 in other seeds); agreement with pyrvo is only as good as pyrvo's own
error, which the exact run gives.

Tolerances (eps = the dtype's machine epsilon; at max_speed = 1 m/s). Line points are float32
or float64 roundings of values up to ~10 m/s, and linearProgram1 intersects lines at angles
down to EPSILON, so there is no small a-priori bound on the rounding of a velocity; the bounds
below are twice the largest deviation measured over the slow sample (32,400 agents, max_neighbors
10 and 16) and far below what a wrong line or branch gives.

* float64 (default: bisectors through their point nearest the origin): within 1e-12 m/s of
  the exact run (measured 49 eps64 = 1.1e-14); so within pyrvo's own error + 1e-12 of pyrvo.
* float32 (default): within 128 eps32 = 1.5e-5 m/s of exact (measured 64).
* float32 with ``rvo2_bisectors=True`` (RVO2's bisectors and rounding, but XLA contracts
  a*b + c into fused multiply-adds and RVO2 does not, so single roundings differ): within
  128 eps32 max(1, cond) of exact, like pyrvo itself (measured 64 and 46), so within twice that
  of pyrvo (measured 91). Without FMA it is pyrvo bit for bit (the slow subprocess test).
* Speed: |v| <= max_speed (1 + 128 eps), derived: the result is either the clipped preferred
  velocity (two roundings) or linearProgram1's end point p + t d on the circle, whose |.|^2 is
  r^2 plus the discriminant's rounding, a few eps |p|^2; line points here have |p| <= 8 m/s
  (|v| <= 1, |u| <= 2 r / time_step + |w| <= 14), so |v| - r <= 2 eps |p|^2 / r <= 128 eps r
  (measured: 2 eps64, 3.2 eps32), for both default paths. RVO2's bisectors break it: pyrvo
  reaches 1.05 max_speed and the float32 path with ``rvo2_bisectors=True`` (and FMA) 1.73 in
  the slow sample (0.64 m/s from exact).
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import time

import jax
import mpmath
import numpy as np
import pyrvo
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from lpjax.baselines import orca

RADIUS, NEIGHBOR_DIST, MAX_NEIGHBORS, TIME_HORIZON, MAX_SPEED, TIME_STEP = 0.3, 5.0, 10, 2.0, 1.0, 0.1
PAD = 16  # every crowd padded to this many agents (one compiled program per dtype)
EXACT_DIGITS = 50
EPS32, EPS64 = float(np.finfo(np.float32).eps), float(np.finfo(np.float64).eps)

F64_TOLERANCE = 1e-12 * MAX_SPEED
F32_TOLERANCE = 128 * EPS32 * MAX_SPEED
F32_RVO2_FACTOR = 128 * EPS32 * MAX_SPEED  # times max(1, cond); twice that between two float32 runs
SPEED_SLACK = 128  # eps of the dtype, relative to max_speed


# ---------------------------------------------------------------------------------------------
# crowds


def crowd(rng: np.random.Generator, k: int):
    """positions (k, 2) [m], velocities and preferred velocities (k, 2) [m/s], float32."""
    half_width = 0.4 + 0.1 * k
    positions = rng.uniform(-half_width, half_width, (k, 2))

    def in_disc(radius):
        angle = rng.uniform(0, 2 * np.pi, k)
        length = radius * np.sqrt(rng.uniform(0, 1, k))
        return np.stack([length * np.cos(angle), length * np.sin(angle)], axis=1)

    velocities, prefs = in_disc(MAX_SPEED), in_disc(1.5 * MAX_SPEED)
    return tuple(np.asarray(x, np.float32) for x in (positions, velocities, prefs))


def crowds(seed: int, count: int, max_agents: int = PAD):
    rng = np.random.default_rng(seed)
    return [crowd(rng, 2 + s % (max_agents - 1)) for s in range(count)]


def padded(scene):
    """The crowd padded to PAD agents (the extra ones far away and masked out), and the mask."""
    positions, velocities, prefs = scene
    k = positions.shape[0]
    far = 1e3 + 10.0 * np.arange(PAD - k, dtype=np.float32)[:, None] * np.ones(2, np.float32)
    pad = lambda x, fill: np.concatenate([x, np.broadcast_to(fill, (PAD - k, 2)).astype(np.float32)])
    mask = np.arange(PAD) < k
    return pad(positions, far), pad(velocities, 0.0), pad(prefs, 0.0), mask


# ---------------------------------------------------------------------------------------------
# oracles


def pyrvo_step(scene, max_neighbors: int = MAX_NEIGHBORS) -> np.ndarray:
    """RVO2's new velocities (k, 2) [m/s] (float32 values, as float64)."""
    positions, velocities, prefs = scene
    sim = pyrvo.RVOSimulator(TIME_STEP, NEIGHBOR_DIST, max_neighbors, TIME_HORIZON, TIME_HORIZON, RADIUS, MAX_SPEED)
    for i in range(positions.shape[0]):
        sim.add_agent(tuple(map(float, positions[i])))
        sim.set_agent_velocity(i, tuple(map(float, velocities[i])))
        sim.set_agent_pref_velocity(i, tuple(map(float, prefs[i])))
    sim.do_step()
    return np.array([sim.get_agent_velocity(i).to_tuple() for i in range(positions.shape[0])])


def rvo2_step(scene, number: str, max_neighbors: int = MAX_NEIGHBORS):
    """RVO2's agent-only step, one scalar operation at a time, in ``number`` arithmetic.

    ``number``: "float32" (numpy float32 scalars, RVO2's own arithmetic) or "exact" (mpmath
    with EXACT_DIGITS digits). Returns (velocities (k, 2) [m/s] as float64, cond (k,)): cond is
    the largest |X|^2 / max_speed^2 over the bisector crossing points X the agent's
    linearProgram3 builds (0 without linearProgram3). Vectors are (x, y) tuples; operation
    order follows RVO2 (a vector over a scalar is a product with the reciprocal).
    """
    if number == "float32":
        num, sqrt = np.float32, np.sqrt
        epsilon = np.float32(orca.EPSILON)
    else:
        num, sqrt = mpmath.mpf, mpmath.sqrt
        epsilon = mpmath.mpf(orca.EPSILON)
    zero, half, one = num(0.0), num(0.5), num(1.0)

    def add(a, b):
        return (a[0] + b[0], a[1] + b[1])

    def sub(a, b):
        return (a[0] - b[0], a[1] - b[1])

    def scale(s, a):
        return (s * a[0], s * a[1])

    def dot(a, b):
        return a[0] * b[0] + a[1] * b[1]

    def det(a, b):
        return a[0] * b[1] - a[1] * b[0]

    def unit(a):
        return scale(one / sqrt(dot(a, a)), a)

    def on_line(lines, index, radius, target, along):
        """Best point of line ``index`` within the disc and the earlier lines, or None."""
        point, direction = lines[index]
        projection = dot(point, direction)
        discriminant = projection * projection + radius * radius - dot(point, point)
        if discriminant < zero:
            return None
        root = sqrt(discriminant)
        low, high = -projection - root, -projection + root
        for other_point, other_direction in lines[:index]:
            denominator = det(direction, other_direction)
            numerator = det(other_direction, sub(point, other_point))
            if abs(denominator) <= epsilon:
                if numerator < zero:
                    return None
                continue
            t = numerator / denominator
            if denominator >= zero:
                high = min(high, t)
            else:
                low = max(low, t)
            if low > high:
                return None
        if along:
            t = high if dot(target, direction) > zero else low
        else:
            t = dot(direction, sub(target, point))
            t = low if t < low else (high if t > high else t)
        return add(point, scale(t, direction))

    def incremental(lines, radius, target, along):
        """(index of the line it fails at, or len(lines); the result so far)."""
        if along:
            result = scale(radius, target)
        elif dot(target, target) > radius * radius:
            result = scale(radius, unit(target))
        else:
            result = target
        for index, (point, direction) in enumerate(lines):
            if det(direction, sub(point, result)) > zero:
                better = on_line(lines, index, radius, target, along)
                if better is None:
                    return index, result
                result = better
        return len(lines), result

    def least_penetration(lines, begin, radius, result, cond):
        penetration = zero
        for i in range(begin, len(lines)):
            point_i, direction_i = lines[i]
            if det(direction_i, sub(point_i, result)) <= penetration:
                continue
            bisectors = []
            for point_j, direction_j in lines[:i]:
                crossing = det(direction_i, direction_j)
                if abs(crossing) <= epsilon:
                    if dot(direction_i, direction_j) > zero:
                        continue  # same side: no bisector
                    through = scale(half, add(point_i, point_j))
                else:
                    t = det(direction_j, sub(point_i, point_j)) / crossing
                    through = add(point_i, scale(t, direction_i))
                    cond[0] = max(cond[0], float(dot(through, through) / (radius * radius)))
                bisectors.append((through, unit(sub(direction_j, direction_i))))
            failed, candidate = incremental(bisectors, radius, (-direction_i[1], direction_i[0]), True)
            if failed == len(bisectors):
                result = candidate  # else round-off: RVO2 keeps the current result
            penetration = det(direction_i, sub(point_i, result))
        return result

    def agent_velocity(a, positions, velocities, prefs):
        position, velocity = positions[a], velocities[a]
        range_sq = num(NEIGHBOR_DIST) * num(NEIGHBOR_DIST)
        near = []
        for b in range(len(positions)):
            if b != a:
                gap = sub(position, positions[b])
                if dot(gap, gap) < range_sq:
                    near.append((dot(gap, gap), b))
        near = sorted(near, key=lambda item: item[0])[:max_neighbors]  # stable: index order on ties
        combined = num(RADIUS) + num(RADIUS)
        combined_sq = combined * combined
        inv_horizon, inv_step = one / num(TIME_HORIZON), one / num(TIME_STEP)
        lines = []
        for dist_sq, b in near:
            relative_position = sub(positions[b], position)
            relative_velocity = sub(velocity, velocities[b])
            if dist_sq > combined_sq:
                w = sub(relative_velocity, scale(inv_horizon, relative_position))
                w_sq = dot(w, w)
                along = dot(w, relative_position)
                if along < zero and along * along > combined_sq * w_sq:  # cut-off circle
                    length = sqrt(w_sq)
                    w_unit = scale(one / length, w)
                    direction = (w_unit[1], -w_unit[0])
                    u = scale(combined * inv_horizon - length, w_unit)
                else:  # a leg
                    leg = sqrt(dist_sq - combined_sq)
                    px, py = relative_position
                    if det(relative_position, w) > zero:
                        direction = scale(one / dist_sq, (px * leg - py * combined, px * combined + py * leg))
                    else:
                        d = scale(one / dist_sq, (px * leg + py * combined, -px * combined + py * leg))
                        direction = (-d[0], -d[1])
                    u = sub(scale(dot(relative_velocity, direction), direction), relative_velocity)
            else:  # overlapping: separate within one time step
                w = sub(relative_velocity, scale(inv_step, relative_position))
                length = sqrt(dot(w, w))
                w_unit = scale(one / length, w)
                direction = (w_unit[1], -w_unit[0])
                u = scale(combined * inv_step - length, w_unit)
            lines.append((add(velocity, scale(half, u)), direction))
        max_speed = num(MAX_SPEED)
        failed, result = incremental(lines, max_speed, prefs[a], False)
        cond = [0.0]
        if failed < len(lines):
            result = least_penetration(lines, failed, max_speed, result, cond)
        return [float(result[0]), float(result[1])], cond[0]

    def run():
        positions, velocities, prefs = (
            [(num(float(x)), num(float(y))) for x, y in np.asarray(array, np.float64)] for array in scene
        )
        rows = [agent_velocity(a, positions, velocities, prefs) for a in range(len(positions))]
        return np.array([r[0] for r in rows]), np.array([r[1] for r in rows])

    if number == "float32":
        return run()
    with mpmath.workdps(EXACT_DIGITS):
        return run()


# ---------------------------------------------------------------------------------------------
# the JAX step through the public API, padded (one compiled program per dtype and flag)


def jax_velocities(scene, dtype, rvo2_bisectors: bool = False, max_neighbors: int = MAX_NEIGHBORS) -> np.ndarray:
    """orca.step_velocities on the padded crowd: (k, 2) [m/s] as float64."""
    positions, velocities, prefs, mask = padded(scene)
    out = orca.step_velocities(
        *(np.asarray(x, dtype) for x in (positions, velocities, prefs)),
        radius=RADIUS,
        neighbor_dist=NEIGHBOR_DIST,
        max_neighbors=max_neighbors,
        time_horizon=TIME_HORIZON,
        max_speed=MAX_SPEED,
        time_step=TIME_STEP,
        agent_mask=mask,
        rvo2_bisectors=rvo2_bisectors,
    )
    assert out.dtype == dtype
    return np.asarray(out, np.float64)[: scene[0].shape[0]]


_CACHE: dict = {}


def fuzz(seed: int, count: int, max_neighbors: int = MAX_NEIGHBORS) -> dict:
    """Every crowd through pyrvo, the float32 and exact oracles and the three JAX paths (the two
    defaults, float64 and float32, and float32 with RVO2's bisectors)."""
    key = (seed, count, max_neighbors)
    if key in _CACHE:
        return _CACHE[key]
    rows = []
    for scene in crowds(seed, count):
        positions = scene[0].astype(np.float64)
        gaps = np.linalg.norm(positions[:, None] - positions[None], axis=-1)
        exact, cond = rvo2_step(scene, "exact", max_neighbors)
        rows.append(
            dict(
                k=positions.shape[0],
                overlapping=int(np.sum(np.triu(gaps <= 2 * RADIUS, 1))),
                pyrvo=pyrvo_step(scene, max_neighbors),
                float32_oracle=rvo2_step(scene, "float32", max_neighbors)[0],
                exact=exact,
                cond=cond,
                jax64=jax_velocities(scene, np.float64, max_neighbors=max_neighbors),
                jax32=jax_velocities(scene, np.float32, max_neighbors=max_neighbors),
                jax32_rvo2=jax_velocities(scene, np.float32, rvo2_bisectors=True, max_neighbors=max_neighbors),
            )
        )
    _CACHE[key] = rows
    return rows


def deviation(rows, a: str, b: str) -> np.ndarray:
    """Per agent, max |a - b| over x, y [m/s], all crowds concatenated."""
    return np.concatenate([np.abs(r[a] - r[b]).max(axis=1) for r in rows])


def speeds(rows, a: str) -> np.ndarray:
    return np.concatenate([np.linalg.norm(r[a], axis=1) for r in rows])


def check(rows, max_neighbors: int):
    """The assertions of the module docstring over ``rows``; returns a summary."""
    cond = np.concatenate([r["cond"] for r in rows])
    # the float32 transcription is RVO2: bit for bit, every crowd
    assert all(np.array_equal(r["float32_oracle"], r["pyrvo"]) for r in rows)
    # the sample is in the regime of the issue: dense, more agents than slots, linearProgram3
    # with far crossing points, and pyrvo's own float32 error well above rounding
    if max_neighbors + 1 < PAD:  # (max_neighbors = 16 in the slow test: every agent in range fits)
        assert sum(r["k"] > max_neighbors + 1 for r in rows) >= len(rows) // 5
    assert max(r["overlapping"] for r in rows) >= 6
    assert np.sum(cond > 0) >= len(rows) and np.sum(cond > 1e3) >= 3, np.sort(cond)[-5:]
    pyrvo_error = deviation(rows, "pyrvo", "exact")
    assert pyrvo_error.max() > 1e-3
    bound = F32_RVO2_FACTOR * np.maximum(1.0, cond)
    assert np.all(pyrvo_error <= bound), (pyrvo_error / bound).max()  # RVO2's error is its bisectors'

    jax64_error = deviation(rows, "jax64", "exact")
    assert jax64_error.max() <= F64_TOLERANCE, jax64_error.max()
    assert np.all(deviation(rows, "jax64", "pyrvo") <= pyrvo_error + F64_TOLERANCE)
    jax32_error = deviation(rows, "jax32", "exact")
    assert jax32_error.max() <= F32_TOLERANCE, jax32_error.max()
    # with RVO2's bisectors: RVO2's rounding (its error bound), not the exact result
    rvo2_32 = deviation(rows, "jax32_rvo2", "exact")
    assert np.all(rvo2_32 <= bound), (rvo2_32 / bound).max()
    against_pyrvo = deviation(rows, "jax32_rvo2", "pyrvo")
    assert np.all(against_pyrvo <= 2 * bound), (against_pyrvo / bound).max()
    for name, eps in (("jax64", EPS64), ("jax32", EPS32), ("exact", EPS64)):
        assert speeds(rows, name).max() <= MAX_SPEED * (1 + SPEED_SLACK * eps), name
    paths = ("jax32_rvo2", "jax32", "jax64")
    matched = lambda a: sum(bool(np.all(np.abs(r[a] - r["pyrvo"]) <= 1e-5)) for r in rows)
    return dict(
        crowds=len(rows),
        matched_1e5={a: matched(a) for a in paths},
        max_dev_vs_pyrvo={a: float(deviation(rows, a, "pyrvo").max()) for a in paths},
        max_dev_vs_exact={a: float(deviation(rows, a, "exact").max()) for a in ("pyrvo", *paths)},
        max_speed={a: float(speeds(rows, a).max()) for a in ("pyrvo", *paths, "exact")},
    )


# ---------------------------------------------------------------------------------------------
# tests


def test_dense_crowds_against_pyrvo_and_exact_arithmetic():
    check(fuzz(seed=1, count=60), MAX_NEIGHBORS)


@pytest.mark.slow
def test_dense_crowds_against_pyrvo_and_exact_arithmetic_large():
    for max_neighbors in (MAX_NEIGHBORS, PAD):
        summary = check(fuzz(seed=2, count=1200, max_neighbors=max_neighbors), max_neighbors)
        print(max_neighbors, json.dumps(summary))


def test_float32_fidelity_needs_the_exact_reference():
    """pyrvo itself leaves the speed disc on these crowds (so a plain speed or closeness check
    against it would be wrong), and where it does, the exact run stays in the disc."""
    rows = fuzz(seed=1, count=60)
    pyrvo_speed, exact_speed = speeds(rows, "pyrvo"), speeds(rows, "exact")
    outside = pyrvo_speed > MAX_SPEED * (1 + SPEED_SLACK * EPS32)
    assert outside.any()
    assert np.all(exact_speed[outside] <= MAX_SPEED * (1 + 4 * EPS64))  # its float64 rounding


@pytest.mark.skipif(platform.machine().lower() not in ("x86_64", "amd64"), reason="XLA ISA flag is x86-only")
@pytest.mark.slow
def test_float32_with_rvo2_bisectors_is_pyrvo_bit_for_bit_without_fma():
    """Without FMA contraction the float32 path with ``rvo2_bisectors=True`` is RVO2's
    arithmetic on these crowds."""
    env = dict(os.environ, XLA_FLAGS=(os.environ.get("XLA_FLAGS", "") + " --xla_cpu_max_isa=AVX").strip(),
               JAX_PLATFORMS="cpu")
    completed = subprocess.run(
        [sys.executable, __file__, "--exact"], env=env, capture_output=True, text=True, timeout=900, check=False
    )
    assert completed.returncode == 0, completed.stderr[-3000:]
    assert json.loads(completed.stdout.strip().splitlines()[-1]) == {"crowds": 300, "bit_exact": 300}


SPEED_EXAMPLES = settings(max_examples=80, deadline=None, derandomize=True, database=None)


@st.composite
def crowd_strategy(draw):
    k = draw(st.integers(2, PAD))
    squeeze = draw(st.sampled_from([1.0, 0.5, 0.25]))  # the density, and denser
    unit = st.floats(-1.0, 1.0, width=32)
    positions = draw(hnp.arrays(np.float32, (k, 2), elements=unit)) * np.float32(squeeze * (0.4 + 0.1 * k))
    velocities = draw(hnp.arrays(np.float32, (k, 2), elements=unit))
    velocities = velocities / np.maximum(1.0, np.linalg.norm(velocities, axis=1, keepdims=True)).astype(np.float32)
    prefs = draw(hnp.arrays(np.float32, (k, 2), elements=unit)) * np.float32(1.5)
    # RVO2 is undefined (0 / 0) for overlapping agents with w = v_rel - p_rel / time_step = 0
    # (e.g. coincident agents with equal velocities): keep |w| >= 1e-3 m/s
    relative_position = (positions[None] - positions[:, None]).astype(np.float64)
    relative_velocity = (velocities[:, None] - velocities[None]).astype(np.float64)
    w = np.linalg.norm(relative_velocity - relative_position / TIME_STEP, axis=-1)
    overlapping = np.linalg.norm(relative_position, axis=-1) <= 2 * RADIUS
    assume(np.all(w[overlapping & ~np.eye(k, dtype=bool)] >= 1e-3))
    return positions, velocities.astype(np.float32), prefs


@SPEED_EXAMPLES
@given(crowd_strategy())
def test_speed_stays_in_the_disc_float64(scene):
    speed = np.linalg.norm(jax_velocities(scene, np.float64), axis=1)
    assert speed.max() <= MAX_SPEED * (1 + SPEED_SLACK * EPS64), speed.max() - MAX_SPEED


@SPEED_EXAMPLES
@given(crowd_strategy())
def test_speed_stays_in_the_disc_float32(scene):
    speed = np.linalg.norm(jax_velocities(scene, np.float32), axis=1)
    assert speed.max() <= MAX_SPEED * (1 + SPEED_SLACK * EPS32), speed.max() - MAX_SPEED


def test_step_velocities_is_jitted_at_the_api():
    """A per-step call from Python costs a dispatch, not a trace (was ~5 s a call)."""
    scene = crowds(seed=3, count=1)[0]
    jax_velocities(scene, np.float64)  # compiled once per dtype (shared with the tests above)
    start = time.perf_counter()
    for _ in range(5):
        jax_velocities(scene, np.float64)
    assert (time.perf_counter() - start) / 5 < 0.5
    for fn in (orca.orca_step, orca.step_velocities, orca.step_velocities_with_obstacles, orca.orca_velocity_command,
               orca.preferred_velocity, orca.velocity_tracking_force, orca.adapted_orca_velocity):
        assert hasattr(fn, "lower"), fn  # a jax.jit-wrapped function


if __name__ == "__main__" and "--exact" in sys.argv:
    # run by test_float32_with_rvo2_bisectors_is_pyrvo_bit_for_bit_without_fma with FMA contraction off
    jax.config.update("jax_enable_x64", True)
    sample = crowds(seed=4, count=300)
    exact = sum(
        bool(np.array_equal(jax_velocities(s, np.float32, rvo2_bisectors=True), pyrvo_step(s))) for s in sample
    )
    print(json.dumps({"crowds": len(sample), "bit_exact": exact}))
