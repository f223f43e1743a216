"""Expert data: maps, their point clouds, start/goal problems and RRT* expert paths; training pairs.

Everything is a pure function of a seed: map ``i`` of seed ``s`` comes from
``maps.map_rng(s, i)`` (its problems from the same generator, after the map), and the RRT* of
problem ``j`` of map ``i`` uses ``fold_in(fold_in(key(s), i), j)``.

An expert path is the RRT* path after lazy states contraction (MPNet's redundant-waypoint removal)
and resampling to segments of at most ``max_segment`` metres. The expert keeps ``EXPERT_MARGIN``
of clearance beyond the collision radius, so that a slightly wrong prediction near a disc is still
free; the planner itself only requires zero clearance.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import numpy as np

from lpjax.baselines.mpnet.collision import segments_clearance_np
from lpjax.baselines.mpnet.maps import (
    CLOUD_POINTS,
    ROBOT_RADIUS,
    WORKSPACE_LOWER,
    WORKSPACE_UPPER,
    DiscMap,
    boundary_cloud,
    generate_map,
    inflated_radii,  # noqa: F401 (used here and re-exported: it lived here)
    map_rng,
)
from lpjax.baselines.mpnet.rrt_star import (
    RRTStarConfig,
    RRTStarTree,
    batched_rrt_star,
    extract_path,
    lazy_states_contraction,
    resample,
)

EXPERT_MARGIN = 0.02  # [m] extra clearance of the expert paths
MIN_START_GOAL_DISTANCE = 1.5  # [m]


class Problem(NamedTuple):
    map_index: int
    start: np.ndarray  # (2,) [m]
    goal: np.ndarray  # (2,) [m]


class ExpertData(NamedTuple):
    """maps: list of DiscMap; clouds (M, CLOUD_POINTS, 2); paths: list of (map_index, (n, 2) path);
    attempted: number of RRT* problems run (the rest failed to connect and were dropped)."""

    maps: list
    clouds: np.ndarray
    paths: list
    attempted: int


def sample_free_point(rng: np.random.Generator, disc_map: DiscMap, margin: float) -> np.ndarray:
    centers = disc_map.centers[disc_map.mask]
    radii = inflated_radii(disc_map, margin)[disc_map.mask]
    for _ in range(10_000):
        point = rng.uniform(WORKSPACE_LOWER, WORKSPACE_UPPER)
        if segments_clearance_np(point[None], point[None], centers, radii)[0] >= 0:
            return point
    raise RuntimeError("sample_free_point: no free point found in 10000 draws")


def sample_problems(
    rng: np.random.Generator, disc_map: DiscMap, count: int, map_index: int, margin: float = EXPERT_MARGIN
) -> list[Problem]:
    """``count`` start/goal pairs in free space at least ``MIN_START_GOAL_DISTANCE`` apart."""
    problems = []
    while len(problems) < count:
        start = sample_free_point(rng, disc_map, margin)
        goal = sample_free_point(rng, disc_map, margin)
        if np.linalg.norm(goal - start) >= MIN_START_GOAL_DISTANCE:
            problems.append(Problem(map_index, start, goal))
    return problems


def make_maps_and_problems(seed: int, maps: int, problems_per_map: int, first_map: int = 0):
    """Maps ``first_map .. first_map + maps - 1`` of ``seed`` and their problems."""
    disc_maps, problems = [], []
    for i in range(first_map, first_map + maps):
        rng = map_rng(seed, i)
        disc_map = generate_map(rng)
        disc_maps.append(disc_map)
        problems.extend(sample_problems(rng, disc_map, problems_per_map, i - first_map))
    return disc_maps, problems


def solve_with_rrt_star(
    seed: int,
    disc_maps: list,
    problems: list,
    config: RRTStarConfig,
    margin: float = EXPERT_MARGIN,
    batch: int = 128,
    progress=None,
) -> list:
    """RRT* paths (start -> goal, (n, 2), raw tree paths) or None, one per problem."""
    solve = batched_rrt_star(config)
    base = jax.random.key(seed)
    out = []
    batch = min(batch, len(problems))
    for first in range(0, len(problems), batch):
        chunk = problems[first : first + batch]
        pad = batch - len(chunk)  # keep one compiled shape
        chunk_padded = chunk + [chunk[-1]] * pad
        keys = jax.vmap(lambda i, j: jax.random.fold_in(jax.random.fold_in(base, i), j))(
            np.array([p.map_index for p in chunk_padded]), np.arange(first, first + batch)
        )
        starts = np.stack([p.start for p in chunk_padded]).astype(np.float32)
        goals = np.stack([p.goal for p in chunk_padded]).astype(np.float32)
        centers = np.stack([disc_maps[p.map_index].centers for p in chunk_padded]).astype(np.float32)
        radii = np.stack([inflated_radii(disc_maps[p.map_index], margin) for p in chunk_padded]).astype(np.float32)
        masks = np.stack([disc_maps[p.map_index].mask for p in chunk_padded])
        trees = jax.device_get(solve(keys, starts, goals, centers, radii, masks))
        for b, problem in enumerate(chunk):
            tree = RRTStarTree(*(leaf[b] for leaf in trees))
            out.append(extract_path(tree, problem.start, problem.goal))
        if progress is not None:
            progress(min(first + batch, len(problems)), len(problems))
    return out


def expert_path(
    raw: np.ndarray, disc_map: DiscMap, margin: float = EXPERT_MARGIN, max_segment: float = 0.5
) -> np.ndarray | None:
    """Contract and resample a raw RRT* path; None if any segment is not free (float64 re-check)."""
    centers = disc_map.centers[disc_map.mask]
    radii = inflated_radii(disc_map, margin)[disc_map.mask]
    if np.any(segments_clearance_np(raw[:-1], raw[1:], centers, radii) < 0):
        return None  # float32 tree edge grazing a disc in float64: drop rather than keep
    return resample(lazy_states_contraction(raw, centers, radii), max_segment)


def expert_data(
    seed: int,
    maps: int,
    paths_per_map: int,
    config: RRTStarConfig,
    margin: float = EXPERT_MARGIN,
    max_segment: float = 0.5,
    progress=None,
) -> ExpertData:
    """Generate maps, problems and expert paths (problems whose RRT* fails are dropped)."""
    disc_maps, problems = make_maps_and_problems(seed, maps, paths_per_map)
    raw_paths = solve_with_rrt_star(seed, disc_maps, problems, config, margin, progress=progress)
    paths = []
    for problem, raw in zip(problems, raw_paths):
        if raw is None:
            continue
        path = expert_path(raw, disc_maps[problem.map_index], margin, max_segment)
        if path is not None:
            paths.append((problem.map_index, path))
    clouds = np.stack([boundary_cloud(m, CLOUD_POINTS) for m in disc_maps])
    return ExpertData(disc_maps, clouds, paths, len(problems))


def training_pairs(paths: list) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(map_index (P,), current (P, 2), target (P, 2), next (P, 2)) from expert paths.

    Every path is used in both directions (a reversed expert path is an expert path of the reversed
    problem) and with every later state as the target (sub-paths of a shortest path are shortest):
    the planner net sees (state i, target j > i) -> state i + 1, which covers its bidirectional use,
    where the target is the other tree's last state.
    """
    index, current, target, following = [], [], [], []
    for map_index, path in paths:
        for oriented in (path, path[::-1]):
            n = oriented.shape[0]
            for i in range(n - 1):
                for j in range(i + 1, n):
                    index.append(map_index)
                    current.append(oriented[i])
                    target.append(oriented[j])
                    following.append(oriented[i + 1])
    return (
        np.asarray(index, np.int32),
        np.asarray(current, np.float32).reshape(-1, 2),
        np.asarray(target, np.float32).reshape(-1, 2),
        np.asarray(following, np.float32).reshape(-1, 2),
    )
