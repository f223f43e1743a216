"""ORCA baseline: RVO2 itself (the ``pyrvo`` bindings of RVO2 2.0.3) is the oracle.

Random seeded scenes -- sparse, dense (overlapping agents), slow (max speed far below the
preferred speed, infeasible programs), with random convex and non-convex polygon obstacles and
segments -- are stepped once by pyrvo and by ``lpjax.baselines.orca``; the ORCA lines (count,
order, point, direction), the obstacle processing and the new velocities are compared.

Float32 agreement: XLA on CPU contracts a*b + c into fused multiply-adds, RVO2's build does
not, so in this process values differ by float32 rounding (lines to ~1e-6). Where
linearProgram3 runs, RVO2's own float32 velocity carries the error of its bisector
representation (crossing points far away), and the optimum may move along its optimal face:
the default path (well-conditioned bisectors) is compared by its objective, the largest
penetration, to within twice RVO2's own error of it (RVO2's against our float64 optimum). With contraction off (``--xla_cpu_max_isa=AVX``,
x86 only) the same comparison is run in a subprocess with ``rvo2_bisectors=True`` (RVO2's
bisectors and rounding) and must be bit-exact.
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pyrvo
import pytest
from scipy.optimize import linprog
from scipy.spatial import ConvexHull

from lpjax.baselines import orca
from lpjax.dynamics.nominal import make_nominal_gains

MAX_NEIGHBORS = 5
NUM_AGENTS = 8
OBSTACLE_CAPACITY = 96


# ---------------------------------------------------------------------------------------------
# random scenes


def agent_scenes(seed: int, batch: int, n: int = NUM_AGENTS) -> dict:
    """float32 scenes in three regimes (sparse, dense, slow), parameters varying per scene."""
    rng = np.random.default_rng(seed)
    regime = np.arange(batch) % 3
    half_width = np.where(regime == 1, 0.9, 3.0)
    positions = rng.uniform(-1, 1, (batch, n, 2)) * half_width[:, None, None]
    velocities = rng.normal(0, 0.8, (batch, n, 2))
    prefs = rng.normal(0, 1.0, (batch, n, 2))
    radius = rng.uniform(0.15, 0.4, (batch, n))
    max_speed = np.where(regime[:, None] == 2, rng.uniform(0.05, 0.3, (batch, n)), rng.uniform(0.8, 2.0, (batch, n)))
    f32 = lambda x: np.asarray(x, np.float32)
    return dict(
        positions=f32(positions),
        velocities=f32(velocities),
        prefs=f32(prefs),
        radius=f32(radius),
        max_speed=f32(max_speed),
        neighbor_dist=f32(rng.uniform(1.5, 5.0, batch)),
        time_horizon=f32(rng.uniform(0.5, 5.0, batch)),
        time_horizon_obst=f32(rng.uniform(0.5, 3.0, batch)),
        time_step=f32(rng.uniform(0.05, 0.3, batch)),
        polygons=[[] for _ in range(batch)],
    )


def _convex_polygon(rng, centre, size):
    points = rng.uniform(-1, 1, (8, 2)) * size
    return points[ConvexHull(points).vertices] + centre  # counter-clockwise


def _star_polygon(rng, centre, size):  # simple, generally non-convex
    m = int(rng.integers(5, 9))
    angles = np.sort(rng.uniform(0, 2 * np.pi, m))
    radii = size * rng.uniform(0.3, 1.0, m)
    return centre + np.stack([radii * np.cos(angles), radii * np.sin(angles)], axis=1)


def obstacle_scenes(seed: int, batch: int, n: int = NUM_AGENTS) -> dict:
    scenes = agent_scenes(seed, batch, n)
    rng = np.random.default_rng(seed + 1)
    scenes["positions"] = np.asarray(rng.uniform(-3, 3, (batch, n, 2)), np.float32)
    polygons = []
    for _ in range(batch):
        polys = []
        for _ in range(3):
            centre, size = rng.uniform(-2.5, 2.5, 2), rng.uniform(0.3, 1.0)
            maker = _convex_polygon if rng.uniform() < 0.5 else _star_polygon
            polys.append(np.asarray(maker(rng, centre, size), np.float32))
        if rng.uniform() < 0.3:
            polys.append(np.asarray(rng.uniform(-2.5, 2.5, (2, 2)), np.float32))  # a two-sided segment
        polygons.append(polys)
    scenes["polygons"] = polygons
    return scenes


def combined_scenes(agent_batch: int, obstacle_batch: int):
    """Agent-only scenes then obstacle scenes in one batch (one compiled program serves both)."""
    agents, obstacles = agent_scenes(0, agent_batch), obstacle_scenes(10, obstacle_batch)
    scenes = {k: np.concatenate([agents[k], obstacles[k]]) for k in agents if k != "polygons"}
    scenes["polygons"] = agents["polygons"] + obstacles["polygons"]
    groups = {"agents": range(agent_batch), "obstacles": range(agent_batch, agent_batch + obstacle_batch)}
    return scenes, groups


def pyrvo_step(scenes: dict, b: int, max_neighbors: int):
    """One RVO2 step of scene b: (simulator, new velocities (n, 2), lines per agent (k, 4))."""
    positions = scenes["positions"][b]
    sim = pyrvo.RVOSimulator(
        float(scenes["time_step"][b]),
        float(scenes["neighbor_dist"][b]),
        max_neighbors,
        float(scenes["time_horizon"][b]),
        float(scenes["time_horizon_obst"][b]),
        0.3,
        1.0,
    )
    for i, p in enumerate(positions):
        sim.add_agent(tuple(map(float, p)))
        sim.set_agent_radius(i, float(scenes["radius"][b, i]))
        sim.set_agent_max_speed(i, float(scenes["max_speed"][b, i]))
        sim.set_agent_velocity(i, tuple(map(float, scenes["velocities"][b, i])))
        sim.set_agent_pref_velocity(i, tuple(map(float, scenes["prefs"][b, i])))
    for polygon in scenes["polygons"][b]:
        sim.add_obstacle([tuple(map(float, v)) for v in polygon])
    sim.process_obstacles()
    sim.do_step()
    lines = []
    for i in range(len(positions)):
        rows = [sim.get_agent_orca_line(i, k) for k in range(sim.get_agent_num_orca_lines(i))]
        lines.append(np.array([[d[0], d[1], p[0], p[1]] for d, p in rows], np.float64).reshape(-1, 4))
    velocities = np.array([sim.get_agent_velocity(i).to_tuple() for i in range(len(positions))])
    return sim, velocities, lines


def jax_step(scenes: dict, max_neighbors: int, dtype, rvo2_bisectors: bool = False):
    """The batch through jit(vmap(orca_step)) in ``dtype``; returns (ORCAResult, Obstacles)."""
    capacity = OBSTACLE_CAPACITY if any(scenes["polygons"]) else 1
    obstacle_sets = [orca.process_obstacles(p, capacity=capacity, dtype=dtype) for p in scenes["polygons"]]
    obstacles = jax.tree.map(lambda *x: jnp.stack(x), *obstacle_sets)
    params = orca.ORCAParams(
        radius=scenes["radius"],
        max_speed=scenes["max_speed"],
        neighbor_dist=scenes["neighbor_dist"],
        time_horizon=scenes["time_horizon"],
        time_horizon_obst=scenes["time_horizon_obst"],
        time_step=scenes["time_step"],
    )
    params = jax.tree.map(lambda x: jnp.asarray(x, dtype), params)
    step = jax.jit(jax.vmap(
        lambda p, v, q, o, prm: orca.orca_step(p, v, q, o, prm, max_neighbors, rvo2_bisectors=rvo2_bisectors)
    ))
    cast = lambda x: jnp.asarray(x, dtype)
    result = step(cast(scenes["positions"]), cast(scenes["velocities"]), cast(scenes["prefs"]), obstacles, params)
    return jax.device_get(result), obstacle_sets


def penetration(lines: np.ndarray, velocity, first: int = 0) -> float:
    """Largest det(d_i, p_i - v) over lines[first:] (rows [dx, dy, px, py]); > 0 is a violation."""
    d, p = lines[first:, :2], lines[first:, 2:]
    if not len(d):
        return -np.inf
    return float(np.max(d[:, 0] * (p[:, 1] - velocity[1]) - d[:, 1] * (p[:, 0] - velocity[0])))


def compare(scenes: dict, groups: dict, max_neighbors: int, dtype, rvo2_bisectors: bool = False) -> dict:
    """The batch through JAX and pyrvo: a report per group of scenes, and the JAX result."""
    result, obstacle_sets = jax_step(scenes, max_neighbors, dtype, rvo2_bisectors)
    reports = {name: group_report(scenes, indices, result, obstacle_sets, max_neighbors) for name, indices in groups.items()}
    reports["result"] = result
    return reports


def group_report(scenes: dict, indices, result, obstacle_sets, max_neighbors: int) -> dict:
    """Deviations of the JAX step from pyrvo over scenes ``indices``, and what they exercised."""
    n = scenes["positions"].shape[1]
    batch = len(indices)
    out = dict(
        count_mismatch=0,
        neighbor_mismatch=0,
        vertex_mismatch=0,
        line_dev=0.0,
        line_rel_dev=0.0,
        lp2_velocity_dev=0.0,
        lp3_velocity_dev=0.0,
        lp3_objective_dev=0.0,
        agents=0,
        lp3=0,
        lp3_pyrvo_violates_own_lines=0,
        lp3_unflagged=0,
        colliding_pairs=0,
        obstacle_lines=0,
        obstacle_collision_lines=0,
        nonconvex_vertices=0,
        split_vertices=0,
    )
    # per agent, for linearProgram3 cases: the largest agent-line penetration of this
    # velocity and of RVO2's, both on RVO2's lines (NaN elsewhere)
    objective_mine = np.full((batch, n), np.nan)
    objective_rvo = np.full((batch, n), np.nan)
    obstacle_penetration_mine = np.full((batch, n), np.nan)
    obstacle_penetration_rvo = np.full((batch, n), np.nan)
    for row, b in enumerate(indices):
        sim, velocities, lines = pyrvo_step(scenes, b, max_neighbors)
        processed = obstacle_sets[b]
        num_vertices = int(np.sum(processed.mask))
        out["nonconvex_vertices"] += int(np.sum(np.asarray(processed.mask) & ~np.asarray(processed.convex)))
        out["split_vertices"] += num_vertices - sum(len(p) for p in scenes["polygons"][b])
        if sim.get_num_obstacle_vertices() != num_vertices:
            out["vertex_mismatch"] += 1
        elif num_vertices:
            points = np.array([sim.get_obstacle_vertex(k).to_tuple() for k in range(num_vertices)])
            nxt = np.array([sim.get_next_obstacle_vertex(k) for k in range(num_vertices)])
            prv = np.array([sim.get_prev_obstacle_vertex(k) for k in range(num_vertices)])
            if (
                np.any(points != np.asarray(processed.point[:num_vertices], np.float64))
                or np.any(nxt != np.asarray(processed.next[:num_vertices]))
                or np.any(prv != np.asarray(processed.previous[:num_vertices]))
            ):
                out["vertex_mismatch"] += 1
        positions = scenes["positions"][b].astype(np.float64)
        radius = scenes["radius"][b].astype(np.float64)
        gap = np.linalg.norm(positions[:, None] - positions[None], axis=-1) - (radius[:, None] + radius[None])
        out["colliding_pairs"] += int(np.sum(np.triu(gap <= 0, 1)))
        for i in range(n):
            out["agents"] += 1
            count = int(result.lines.count[b, i])
            num_obstacle_lines = int(result.lines.num_obstacle_lines[b, i])
            reference = lines[i]
            if sim.get_agent_num_agent_neighbors(i) != int(result.num_agent_neighbors[b, i]) or (
                sim.get_agent_num_obstacle_neighbors(i) != int(result.num_obstacle_neighbors[b, i])
            ):
                out["neighbor_mismatch"] += 1
            if count != len(reference):
                out["count_mismatch"] += 1
                continue
            mine = np.concatenate(
                [np.asarray(result.lines.direction[b, i, :count]), np.asarray(result.lines.point[b, i, :count])], 1
            ).astype(np.float64)
            if count:
                deviation = np.abs(mine - reference)
                out["line_dev"] = max(out["line_dev"], float(deviation.max()))
                out["line_rel_dev"] = max(out["line_rel_dev"], float((deviation / np.maximum(1, np.abs(reference))).max()))
            out["obstacle_lines"] += num_obstacle_lines
            out["obstacle_collision_lines"] += int(np.sum(np.all(reference[:num_obstacle_lines, 2:] == 0, axis=1)))
            mine_velocity = np.asarray(result.velocity[b, i], np.float64)
            velocity_dev = float(np.abs(mine_velocity - velocities[i]).max())
            if bool(result.used_lp3[b, i]):
                out["lp3"] += 1
                out["lp3_velocity_dev"] = max(out["lp3_velocity_dev"], velocity_dev)
                objective_dev = abs(
                    penetration(reference, mine_velocity, num_obstacle_lines)
                    - penetration(reference, velocities[i], num_obstacle_lines)
                )
                out["lp3_objective_dev"] = max(out["lp3_objective_dev"], objective_dev)
                objective_mine[row, i] = penetration(reference, mine_velocity, num_obstacle_lines)
                objective_rvo[row, i] = penetration(reference, velocities[i], num_obstacle_lines)
                obstacle_penetration_mine[row, i] = penetration(reference[:num_obstacle_lines], mine_velocity)
                obstacle_penetration_rvo[row, i] = penetration(reference[:num_obstacle_lines], velocities[i])
            else:
                out["lp2_velocity_dev"] = max(out["lp2_velocity_dev"], velocity_dev)
            # RVO2's own velocity breaking its own lines clearly means it needed linearProgram3
            if penetration(reference, velocities[i]) > 1e-3:
                out["lp3_pyrvo_violates_own_lines"] += 1
                out["lp3_unflagged"] += int(not bool(result.used_lp3[b, i]))
    out["objectives"] = (objective_mine, objective_rvo, obstacle_penetration_mine, obstacle_penetration_rvo)
    return out


def lp3_objective_check(report32: dict, report64: dict) -> int:
    """linearProgram3 in float32 with FMA vs RVO2, calibrated by RVO2's own float32 error.

    Where RVO2's velocity keeps its (hard) obstacle lines, the float64 optimum (checked against
    scipy in test_velocity_properties_and_lp3_optimality) is the reference: RVO2's float32
    objective misses it by ``oracle_error`` (this includes float32 rounding of the lines
    themselves); ours must not be farther from RVO2 than twice that (max and 99th percentile).
    Where RVO2's velocity breaks an obstacle line, the obstacle lines alone are infeasible for
    it: truly (the speed disc misses them), or by float32 rounding in degenerate collision
    cases (collision lines through the origin pinching the feasible set to about v = 0, so
    linearProgram2 fails at an obstacle line); our float32 path is in the same round-off regime,
    and our float64 path must break the obstacle lines no more than RVO2 does. Returns the
    number of such cases.
    """
    mine32, rvo, _, obstacle_rvo = report32["objectives"]
    mine64, rvo_again, obstacle_mine64, _ = report64["objectives"]
    both = np.isfinite(mine32) & np.isfinite(mine64)
    assert both.sum() > 100
    np.testing.assert_array_equal(rvo[both], rvo_again[both])
    fallback = both & (obstacle_rvo > 1e-4)
    regular = both & ~fallback
    oracle_error = np.abs(rvo - mine64)[regular]
    deviation = np.abs(mine32 - rvo)[regular]
    assert deviation.max() <= 2 * oracle_error.max() + 1e-6, (deviation.max(), oracle_error.max())
    assert np.percentile(deviation, 99) <= 2 * np.percentile(oracle_error, 99) + 1e-6
    assert np.all(obstacle_mine64[fallback] <= obstacle_rvo[fallback] + 1e-5), (obstacle_mine64, obstacle_rvo)
    return int(fallback.sum())


# the samples (module-level caches: each comparison is computed once per process)
_CACHE: dict = {}


def cached(name, fn):
    if name not in _CACHE:
        _CACHE[name] = fn()
    return _CACHE[name]


SAMPLE = (300, 200)  # agent-only scenes, obstacle scenes


def sample(dtype):
    """The oracle sample, compared once per dtype and process."""
    return cached(np.dtype(dtype).name, lambda: compare(*combined_scenes(*SAMPLE), MAX_NEIGHBORS, dtype))


def agents_f32():
    return sample(np.float32)["agents"]


def obstacles_f32():
    return sample(np.float32)["obstacles"]


def agents_f64():
    return sample(np.float64)["agents"]


def obstacles_f64():
    return sample(np.float64)["obstacles"]


# ---------------------------------------------------------------------------------------------
# oracle comparisons


def test_obstacle_processing_matches_rvo2():
    report = obstacles_f32()
    assert report["vertex_mismatch"] == 0
    assert report["nonconvex_vertices"] > 50 and report["split_vertices"] > 20, report


def test_agent_lines_and_velocities_match_pyrvo_float32():
    report = agents_f32()
    assert report["agents"] == SAMPLE[0] * NUM_AGENTS
    assert report["count_mismatch"] == 0 and report["neighbor_mismatch"] == 0, report
    assert report["line_rel_dev"] < 1e-5, report
    assert report["lp2_velocity_dev"] < 1e-5, report
    assert lp3_objective_check(report, agents_f64()) == 0
    # the sample exercises colliding pairs and infeasible programs
    assert report["colliding_pairs"] > 100, report
    assert report["lp3"] > 300, report
    assert report["lp3_pyrvo_violates_own_lines"] > 100 and report["lp3_unflagged"] == 0, report


def test_obstacle_lines_and_velocities_match_pyrvo_float32():
    report = obstacles_f32()
    assert report["agents"] == SAMPLE[1] * NUM_AGENTS
    assert report["count_mismatch"] == 0 and report["neighbor_mismatch"] == 0, report
    assert report["line_rel_dev"] < 1e-5, report
    assert report["lp2_velocity_dev"] < 1e-5, report
    assert lp3_objective_check(report, obstacles_f64()) <= 5  # 3 in this sample
    assert report["obstacle_lines"] > 1000 and report["obstacle_collision_lines"] > 20, report
    assert report["lp3"] > 50 and report["lp3_unflagged"] == 0, report


def test_float64_path_agrees_with_pyrvo_to_float32_rounding():
    for report in (agents_f64(), obstacles_f64()):
        assert report["count_mismatch"] == 0 and report["neighbor_mismatch"] == 0, report
        assert report["line_rel_dev"] < 1e-5, report
        assert report["lp2_velocity_dev"] < 1e-5, report


EXACT_FLAG = "--xla_cpu_max_isa=AVX"


@pytest.mark.skipif(platform.machine().lower() not in ("x86_64", "amd64"), reason="XLA ISA flag is x86-only")
def test_bit_exact_with_rvo2_without_fused_multiply_add():
    """Without FMA contraction the float32 path with ``rvo2_bisectors=True`` reproduces RVO2
    exactly: lines and velocities (the subprocess passes the flag: this checks RVO2's bits)."""
    env = dict(os.environ, XLA_FLAGS=(os.environ.get("XLA_FLAGS", "") + " " + EXACT_FLAG).strip(), JAX_PLATFORMS="cpu")
    completed = subprocess.run(
        [sys.executable, __file__, "--exact"], env=env, capture_output=True, text=True, timeout=600, check=False
    )
    assert completed.returncode == 0, completed.stderr[-3000:]
    reports = json.loads(completed.stdout.strip().splitlines()[-1])
    for report in reports:
        assert report["count_mismatch"] == 0 and report["vertex_mismatch"] == 0, report
        assert report["line_dev"] == 0.0, report
        assert report["lp2_velocity_dev"] == 0.0 and report["lp3_velocity_dev"] == 0.0, report
    assert reports[0]["lp3"] > 50 and reports[1]["obstacle_lines"] > 200, reports


# ---------------------------------------------------------------------------------------------
# properties (the float64 path; float32 speeds)


def _lines_of(result, b, i):
    """Rows [dx, dy, px, py] of agent i's lines in scene b (b None: an unbatched result)."""
    index = (i,) if b is None else (b, i)
    count = int(result.lines.count[index])
    return np.concatenate([result.lines.direction[index][:count], result.lines.point[index][:count]], 1)


def test_velocity_properties_and_lp3_optimality():
    """LP2 results satisfy every line; speeds stay in the disc; LP3 keeps obstacle lines and
    attains the minimax penetration of an independent LP (scipy) over polygonal discs."""
    scenes, _ = combined_scenes(*SAMPLE)
    result = sample(np.float64)["result"]
    sides = 720
    angles = 2 * np.pi * np.arange(sides) / sides
    normals = np.stack([np.cos(angles), np.sin(angles), np.zeros(sides)], axis=1)
    checked = 0
    for b in range(scenes["positions"].shape[0]):
        for i in range(scenes["positions"].shape[1]):
            lines = _lines_of(result, b, i)
            velocity = np.asarray(result.velocity[b, i])
            max_speed = float(scenes["max_speed"][b, i])
            assert np.linalg.norm(velocity) <= max_speed * (1 + 1e-9)
            num_obstacle = int(result.lines.num_obstacle_lines[b, i])
            if not bool(result.used_lp3[b, i]):
                assert penetration(lines, velocity) <= 1e-9
                continue
            if int(result.lp2_fail_line[b, i]) < num_obstacle:
                continue  # obstacle lines alone are infeasible: no minimax over agent lines
            assert penetration(lines[:num_obstacle], velocity) <= 1e-9
            d, p = lines[:, :2], lines[:, 2:]
            offset = d[:, 0] * p[:, 1] - d[:, 1] * p[:, 0]
            # det(d, p - v) = d_y v_x - d_x v_y + offset <= t (agent lines), <= 0 (obstacle lines)
            rows = np.stack([d[:, 1], -d[:, 0], -(np.arange(len(d)) >= num_obstacle).astype(float)], axis=1)

            def minimax(disc_radius, rows=rows, offset=offset):
                a = np.concatenate([rows, normals])
                ub = np.concatenate([-offset, np.full(sides, disc_radius)])
                solution = linprog([0, 0, 1], A_ub=a, b_ub=ub, bounds=[(None, None)] * 3)
                assert solution.status == 0
                return solution.fun

            if checked >= 120:
                continue
            objective = penetration(lines, velocity, num_obstacle)
            inner, outer = minimax(max_speed * np.cos(np.pi / sides)), minimax(max_speed)
            assert outer - 1e-9 <= objective <= inner + 1e-9
            checked += 1
    assert checked >= 50


def test_float32_speeds_stay_in_the_disc_to_rounding():
    """The default float32 path keeps |v| <= max_speed up to linearProgram1's rounding: the
    result is the clipped preferred velocity (a few roundings of r) or a point p + t d on the
    circle of a line given by (p, d), whose |.|^2 is r^2 plus the discriminant's rounding, a few
    eps max(|p|^2, r^2): p is one of the agent's line points, or a bisector's point nearest the
    origin (|p| <= r where it meets the disc). So |v| <= r (1 + 4 eps) + 2 eps max |p|^2 / r over
    the agent's lines (here |p| / r reaches 6, at max_speed down to 0.05: RVO2's own float32
    speed exceeds r by 5e-5 r there). With RVO2's bisectors (through crossing points far away)
    this fails for 14 agents of the sample, by up to 260 times the margin."""
    result = sample(np.float32)["result"]
    eps = float(np.finfo(np.float32).eps)
    scenes, _ = combined_scenes(*SAMPLE)
    max_speed = scenes["max_speed"].astype(np.float64)
    speed = np.linalg.norm(np.asarray(result.velocity, np.float64), axis=-1)
    point = np.asarray(result.lines.point, np.float64)
    built = np.arange(point.shape[2]) < np.asarray(result.lines.count)[..., None]
    point_sq = np.where(built, np.sum(point**2, axis=-1), 0.0).max(axis=-1)
    bound = max_speed * (1 + 4 * eps) + 2 * eps * point_sq / max_speed
    assert np.all(speed <= bound), np.max((speed - max_speed) / (bound - max_speed))


# ---------------------------------------------------------------------------------------------
# public API, jit / vmap


def test_step_velocities_api_dtypes_jit_and_vmap():
    """The issue's signature on float64 and float32 inputs: equal to the batched orca_step
    results (and so to RVO2), under jit and under vmap."""
    scenes, _ = combined_scenes(*SAMPLE)
    result64, result32 = sample(np.float64)["result"], sample(np.float32)["result"]

    def velocities(p, v, q, radius, max_speed, neighbor_dist, time_horizon, time_step):
        return orca.step_velocities(
            p,
            v,
            q,
            radius=radius,
            neighbor_dist=neighbor_dist,
            max_neighbors=MAX_NEIGHBORS,
            time_horizon=time_horizon,
            max_speed=max_speed,
            time_step=time_step,
        )

    keys = ("positions", "velocities", "prefs", "radius", "max_speed", "neighbor_dist", "time_horizon", "time_step")
    single = jax.jit(velocities)
    picks = [0, 1, 2, 5]  # sparse, dense, slow, slow
    for b in picks:
        out = single(*(np.asarray(scenes[k][b], np.float64) for k in keys))
        assert out.dtype == np.float64 and out.shape == (NUM_AGENTS, 2)
        np.testing.assert_allclose(out, result64.velocity[b], atol=1e-9)
    shape32 = jax.eval_shape(velocities, *(np.asarray(scenes[k][0], np.float32) for k in keys))
    assert shape32.dtype == np.float32 and result32.velocity.dtype == np.float32
    batch = jax.jit(jax.vmap(velocities))(*(np.asarray(scenes[k][picks], np.float64) for k in keys))
    for row, b in enumerate(picks):
        np.testing.assert_allclose(batch[row], single(*(np.asarray(scenes[k][b], np.float64) for k in keys)), atol=1e-9)
        _, expected, _ = pyrvo_step(scenes, b, MAX_NEIGHBORS)
        decided_by_lp2 = ~np.asarray(result64.used_lp3[b])
        np.testing.assert_allclose(np.asarray(batch[row])[decided_by_lp2], expected[decided_by_lp2], atol=1e-5)


single_step = jax.jit(lambda p, v, q, o, prm: orca.orca_step(p, v, q, o, prm, MAX_NEIGHBORS))


def scene_arguments(scenes, b, dtype=np.float64, obstacles=None):
    if obstacles is None:
        obstacles = orca.process_obstacles(scenes["polygons"][b], capacity=OBSTACLE_CAPACITY, dtype=dtype)
    params = orca.ORCAParams(*(jnp.asarray(scenes[k][b], dtype) for k in orca.ORCAParams._fields))
    args = [jnp.asarray(scenes[k][b], dtype) for k in ("positions", "velocities", "prefs")]
    return (*args, obstacles, params)


def test_obstacle_ties_follow_rvo2s_tree_order():
    """Edges at equal distance (meeting at the nearest vertex) are taken in RVO2's BSP-query
    order; in these two scenes (found by search: about 1 agent in 7,000) index order would
    give other lines than RVO2's."""
    for seed, b, agent in ((44, 66, 4), (57, 49, 4)):
        scenes = obstacle_scenes(seed, 100)
        scenes["positions"] = np.asarray(
            np.random.default_rng(seed).uniform(-3, 3, scenes["positions"].shape), np.float32
        )
        _, _, lines = pyrvo_step(scenes, b, MAX_NEIGHBORS)
        obstacles = orca.process_obstacles(scenes["polygons"][b], capacity=OBSTACLE_CAPACITY, dtype=np.float64)
        no_tree = jnp.zeros_like(obstacles.in_left)
        index_order = obstacles._replace(
            in_left=no_tree, in_right=no_tree, left_size=0 * obstacles.left_size, right_size=0 * obstacles.right_size
        )
        for obstacle_set, should_match in ((obstacles, True), (index_order, False)):
            result = single_step(*scene_arguments(scenes, b, obstacles=obstacle_set))
            mine = _lines_of(jax.device_get(result), None, agent)
            matches = mine.shape == lines[agent].shape and np.allclose(mine, lines[agent], rtol=1e-5, atol=1e-5)
            assert matches == should_match


def test_orca_step_equal_under_jit_and_vmap():
    """orca_step on single scenes (jit) equals the batched jit(vmap) run of the oracle tests."""
    scenes, groups = combined_scenes(*SAMPLE)
    batched = sample(np.float64)["result"]
    single = single_step
    for b in (groups["obstacles"][0], groups["obstacles"][3], groups["obstacles"][7]):
        one = single(*scene_arguments(scenes, b))
        other = jax.tree.map(lambda x, b=b: x[b], batched)
        np.testing.assert_array_equal(other.lines.count, one.lines.count)
        np.testing.assert_array_equal(other.lines.num_obstacle_lines, one.lines.num_obstacle_lines)
        np.testing.assert_array_equal(other.used_lp3, one.used_lp3)
        np.testing.assert_allclose(other.lines.point, one.lines.point, atol=1e-12)
        np.testing.assert_allclose(other.lines.direction, one.lines.direction, atol=1e-12)
        np.testing.assert_allclose(other.velocity, one.velocity, atol=1e-9)
    # the obstacle-aware velocity API is the same computation
    b = groups["obstacles"][3]
    p, v, q, obstacles, params = scene_arguments(scenes, b)
    velocities = jax.jit(
        lambda p, v, q, o, prm: orca.step_velocities_with_obstacles(
            p,
            v,
            q,
            o,
            radius=prm.radius,
            neighbor_dist=prm.neighbor_dist,
            max_neighbors=MAX_NEIGHBORS,
            time_horizon=prm.time_horizon,
            time_horizon_obst=prm.time_horizon_obst,
            max_speed=prm.max_speed,
            time_step=prm.time_step,
        )
    )(p, v, q, obstacles, params)
    np.testing.assert_allclose(velocities, batched.velocity[b], atol=1e-9)


# ---------------------------------------------------------------------------------------------
# ORCA in the simulator


def test_disc_polygons_circumscribe_and_keep_axis_widths():
    centres, radius, sides = np.array([[0.1, 2.0], [0.9, 2.0]]), 0.25, 16
    for centre, polygon in zip(centres, orca.disc_polygons(centres, radius, sides)):
        edges = np.roll(polygon, -1, axis=0) - polygon
        following = np.roll(edges, -1, axis=0)
        assert np.all(edges[:, 0] * following[:, 1] - edges[:, 1] * following[:, 0] > 0)  # convex, counter-clockwise
        normals = np.stack([edges[:, 1], -edges[:, 0]], 1) / np.linalg.norm(edges, axis=1)[:, None]
        apothem = np.sum((polygon - centre) * normals, axis=1)
        np.testing.assert_allclose(apothem, radius, rtol=1e-12)  # every edge tangent: contains the disc
        extent = polygon - centre
        np.testing.assert_allclose([extent[:, 0].max(), -extent[:, 0].min()], radius, rtol=1e-12)
    with pytest.raises(ValueError, match="obstacle_sides"):
        orca.disc_polygons(centres, radius, 2)


def test_orca_velocity_command_matches_pyrvo_in_the_doorway():
    """The doorway's spheres as 16-gons: the command for two robots agrees with RVO2 stepping
    the same polygons and preferred velocities (float32), and absent robots are ignored."""
    centres = np.array([[-0.9, 2.0], [-0.4, 2.0], [0.1, 2.0], [0.9, 2.0], [1.4, 2.0], [1.9, 2.0]])
    polygons = [np.asarray(p, np.float32) for p in orca.disc_polygons(centres, 0.25, 16)]
    obstacles = orca.process_obstacles(polygons, capacity=160)
    goals = np.array([[0.5, 3.0, 0.0], [0.5, 3.0, 0.0]], np.float32)
    params = orca.make_params(2, radius=0.1, max_speed=1.0, neighbor_dist=10.0, time_horizon=5.0, time_step=0.02)
    command = jax.jit(
        lambda p, v, present: orca.orca_velocity_command(p, v, goals, present, obstacles, params, 0.8, 0.5, 10)
    )
    preferred = jax.jit(jax.vmap(lambda p, g: orca.preferred_velocity(p, g, 0.8, 0.5, 0.02)))
    rng = np.random.default_rng(5)
    for _ in range(40):
        positions = np.concatenate([rng.uniform([0.0, 1.0], [1.0, 2.6], (2, 2)), np.zeros((2, 1))], 1).astype(np.float32)
        velocities = np.concatenate([rng.normal(0, 0.5, (2, 2)), np.zeros((2, 1))], 1).astype(np.float32)
        result = command(positions, velocities, np.array([True, True]))
        prefs = np.asarray(preferred(positions, goals))
        sim = pyrvo.RVOSimulator(0.02, 10.0, 10, 5.0, 5.0, 0.1, 1.0)
        for i in range(2):
            sim.add_agent(tuple(map(float, positions[i, :2])))
            sim.set_agent_velocity(i, tuple(map(float, velocities[i, :2])))
            sim.set_agent_pref_velocity(i, tuple(map(float, prefs[i])))
        for polygon in polygons:
            sim.add_obstacle([tuple(map(float, v)) for v in polygon])
        sim.process_obstacles()
        sim.do_step()
        expected = np.array([sim.get_agent_velocity(i).to_tuple() for i in range(2)])
        for i in range(2):
            assert int(result.lines.count[i]) == sim.get_agent_num_orca_lines(i)
            if not bool(result.used_lp3[i]):
                np.testing.assert_allclose(result.velocity[i], expected[i], atol=1e-5)
        # robot 1 absent: robot 0 sees only obstacles, robot 1 gets a zero command
        alone = command(positions, velocities, np.array([True, False]))
        assert int(alone.num_agent_neighbors[0]) == 0
        np.testing.assert_array_equal(alone.velocity[1], 0.0)


def test_preferred_velocity():
    goal = jnp.array([3.0, 4.0, 0.0])
    far = orca.preferred_velocity(jnp.zeros(3), goal, 0.8, 0.5, 0.02)
    np.testing.assert_allclose(far, [0.48, 0.64], rtol=1e-12)  # preferred speed toward the goal
    near = orca.preferred_velocity(jnp.array([2.94, 3.92, 0.0]), goal, 0.8, 0.5, 0.02)
    np.testing.assert_allclose(near, 0.8 * (0.1 / 0.5) * np.array([0.6, 0.8]), rtol=1e-9)  # taper
    capped = orca.preferred_velocity(jnp.array([2.994, 3.992, 0.0]), goal, 0.8, 0.0, 0.02)
    np.testing.assert_allclose(capped, np.array([0.006, 0.008]) / 0.02, rtol=1e-9)  # reach it in one step
    np.testing.assert_array_equal(orca.preferred_velocity(goal, goal, 0.8, 0.5, 0.02), [0.0, 0.0])


def test_velocity_tracking_force():
    gains = make_nominal_gains(0.92, dtype=jnp.float64)
    kd = np.asarray(gains.velocity_gain)
    velocity = jnp.array([0.3, -0.2, 0.05])
    command = jnp.array([0.5, 0.4])
    force = orca.velocity_tracking_force(command, velocity, gains, 0.92, 9.81)
    expected = kd @ (np.array([0.5, 0.4, 0.0]) - np.asarray(velocity)) + 0.92 * 9.81 * np.array([0, 0, 1])
    np.testing.assert_allclose(force, expected, rtol=1e-12)
    np.testing.assert_allclose(kd, np.sqrt(1 + 2 * 0.92) * np.eye(3), rtol=1e-9)  # the LQR Kd
    hover = orca.velocity_tracking_force(jnp.zeros(2), jnp.zeros(3), gains, 0.92, 9.81)
    np.testing.assert_allclose(hover, [0.0, 0.0, 0.92 * 9.81], rtol=1e-12)
    batched = jax.jit(jax.vmap(lambda c, v: orca.velocity_tracking_force(c, v, gains, 0.92, 9.81)))
    np.testing.assert_allclose(batched(command[None], velocity[None])[0], force, rtol=1e-12)


# ---------------------------------------------------------------------------------------------
# the paper's adapted "ORCA"


def _adapted(position, velocity, others, radii, mask=None):
    others = jnp.asarray(others, jnp.float64)
    mask = jnp.ones(others.shape[0], bool) if mask is None else jnp.asarray(mask)
    return orca.adapted_orca_velocity(
        jnp.asarray(position, jnp.float64), jnp.asarray(velocity, jnp.float64), 0.1, others, jnp.asarray(radii), mask
    )


def test_adapted_orca_no_line_without_overlap():
    result = _adapted([0.0, 0.0], [0.0, 1.0], [[0.2001, 0.0]], [0.1])  # 0.2001 > 0.1 + 0.1
    assert int(result.num_lines) == 0
    np.testing.assert_array_equal(result.velocity, [0.0, 1.0])
    assert not bool(result.overwrite)


def test_adapted_orca_projection_rule():
    # other body at dp = (0.15, 0): unit (1, 0), dir = (0, 1), point = (0.15 + 0.2) / 10 = (0.035, 0)
    result = _adapted([0.0, 0.0], [0.5, -0.5], [[0.15, 0.0]], [0.1])
    assert int(result.num_lines) == 1
    expected = np.array([0.035, np.hypot(0.5 - 0.035, -0.5)])  # point + dir * |v - point|
    np.testing.assert_allclose(result.velocity, expected, rtol=1e-12)
    # (v - point) . dir >= 0: unchanged
    kept = _adapted([0.0, 0.0], [0.5, 0.25], [[0.15, 0.0]], [0.1])
    np.testing.assert_array_equal(kept.velocity, [0.5, 0.25])
    # a z component is carried along untouched
    with_z = _adapted([0.0, 0.0, 0.0], [0.5, -0.5, 0.3], [[0.15, 0.0, 0.0]], [0.1])
    np.testing.assert_allclose(with_z.velocity, [*expected, 0.3], rtol=1e-12)


def test_adapted_orca_lines_apply_one_at_a_time_in_order():
    others = [[0.15, 0.0], [0.0, 0.15]]
    result = _adapted([0.0, 0.0], [0.5, -0.5], others, [0.1, 0.1])
    # first line as above, then line 2: unit (0, 1), dir = (-1, 0), point = (0, 0.035)
    v1 = np.array([0.035, np.hypot(0.465, 0.5)])
    point2, dir2 = np.array([0.0, 0.035]), np.array([-1.0, 0.0])
    v2 = point2 + dir2 * np.linalg.norm(v1 - point2) if np.dot(v1 - point2, dir2) < 0 else v1
    np.testing.assert_allclose(result.velocity, v2, rtol=1e-12)
    assert int(result.num_lines) == 2
    masked = _adapted([0.0, 0.0], [0.5, -0.5], others, [0.1, 0.1], mask=[True, False])
    np.testing.assert_allclose(masked.velocity, v1, rtol=1e-12)


def test_adapted_orca_overwrite_below_1e3():
    # v - point = (0, -6e-4) with dir (0, 1): projected to point + dir * 6e-4 = (0.035, 6e-4): |.| > 1e-3
    big = _adapted([0.0, 0.0], [0.035, -6e-4], [[0.15, 0.0]], [0.1])
    assert not bool(big.overwrite)
    # a tiny overlap (radii 1e-4) keeps the projected velocity small
    tiny = orca.adapted_orca_velocity(
        jnp.zeros(2), jnp.array([2e-4, -3e-4]), 1e-4, jnp.array([[1e-4, 0.0]]), jnp.array([1e-4]), jnp.array([True])
    )
    # unit (1, 0), point = (1e-4 + 2e-4) / 10 = (3e-5, 0); v - point = (1.7e-4, -3e-4): dot with (0, 1) < 0
    expected = np.array([3e-5, np.hypot(1.7e-4, 3e-4)])
    np.testing.assert_allclose(tiny.velocity, expected, rtol=1e-9)
    assert bool(tiny.overwrite)  # |expected| = 3.5e-4 < 1e-3
    unchanged_small = _adapted([0.0, 0.0], [5e-4, 0.0], [[1.0, 0.0]], [0.1])
    assert bool(unchanged_small.overwrite) and int(unchanged_small.num_lines) == 0


def test_adapted_orca_equal_under_jit_and_vmap():
    rng = np.random.default_rng(7)
    positions = rng.uniform(-0.2, 0.2, (8, 2))
    velocities = rng.normal(0, 0.5, (8, 2))
    others = rng.uniform(-0.2, 0.2, (8, 3, 2))
    radii = np.full(3, 0.1)

    def fn(p, v, o):
        return orca.adapted_orca_velocity(p, v, 0.1, o, jnp.asarray(radii), jnp.ones(3, bool))

    eager = [fn(jnp.asarray(positions[b]), jnp.asarray(velocities[b]), jnp.asarray(others[b])) for b in range(8)]
    batched = jax.jit(jax.vmap(fn))(jnp.asarray(positions), jnp.asarray(velocities), jnp.asarray(others))
    for b in range(8):
        np.testing.assert_allclose(batched.velocity[b], eager[b].velocity, rtol=1e-12, atol=1e-15)
        assert bool(batched.overwrite[b]) == bool(eager[b].overwrite)
    assert sum(int(e.num_lines) for e in eager) > 3


# ---------------------------------------------------------------------------------------------
# input errors


def test_bad_obstacles_raise_clear_errors():
    with pytest.raises(ValueError, match=r"obstacles\[1\]: shape \(1, 2\)"):
        orca.process_obstacles([np.zeros((3, 2)) + [[0, 0], [1, 0], [0, 1]], np.zeros((1, 2))])
    with pytest.raises(ValueError, match="obstacles.capacity: 2"):
        orca.process_obstacles([[[0, 0], [1, 0], [0, 1]]], capacity=2)
    with pytest.raises(ValueError, match="positions: shape"):
        orca.step_velocities(
            np.zeros((3, 3)),
            np.zeros((3, 3)),
            np.zeros((3, 3)),
            radius=0.3,
            neighbor_dist=1.0,
            max_neighbors=2,
            time_horizon=1.0,
            max_speed=1.0,
            time_step=0.1,
        )


if __name__ == "__main__" and "--exact" in sys.argv:
    # run by test_bit_exact_with_rvo2_without_fused_multiply_add in a process with FMA off
    jax.config.update("jax_enable_x64", True)
    reports = compare(*combined_scenes(150, 100), MAX_NEIGHBORS, np.float32, rvo2_bisectors=True)
    reports = [reports["agents"], reports["obstacles"]]
    for report in reports:
        report.pop("objectives")
    print(json.dumps(reports))
