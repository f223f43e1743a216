"""The planar workspace, disc maps and the obstacle point cloud that MPNet's encoder reads.

A map is a fixed number ``MAX_DISCS`` of disc slots (centres, radii, mask). Obstacles are discs of
radius 0.25 m, like the scenarios' spheres cut by the flight plane; a map may also hold discs of
radius 0.1 m, the other robot seen as a static obstacle. Maps are generated with NumPy from a
``numpy.random.Generator`` (seeded per map), so a data set is a pure function of its seed.

Generators (``MAP_KINDS``), chosen uniformly:

- ``scattered``: 6..16 discs placed uniformly;
- ``wall``: a straight wall of touching discs (0.5 m apart, like the doorway's) across all or part
  of the workspace, horizontal or vertical, with one gap of 0.25..0.7 m between disc surfaces
  (the doorway's is 0.30 m), plus 0..5 scattered discs;
- ``crossing``: two corridors crossing at right angles, lined by discs 0.5 m apart, of width
  0.45..0.8 m between surfaces (the intersection's is 0.5 m), 1..3 discs per arm, plus 0..4
  scattered discs.

With probability one half a map also holds one robot disc (radius 0.1 m).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

WORKSPACE_LOWER = np.array([-1.5, -1.5])  # [m]; covers the doorway and intersection scenarios
WORKSPACE_UPPER = np.array([3.5, 3.5])  # [m]
OBSTACLE_RADIUS = 0.25  # [m]
ROBOT_RADIUS = 0.1  # [m]: collision = robot centre closer than r_disc + ROBOT_RADIUS to a disc centre
MAX_DISCS = 40
CLOUD_POINTS = 400  # 2-D points on the disc boundaries (MPNet: 1400)
MAP_KINDS = ("scattered", "wall", "crossing")
_DISC_SPACING = 2 * OBSTACLE_RADIUS  # touching discs, as in the scenarios' walls


class DiscMap(NamedTuple):
    """centers (MAX_DISCS, 2) [m], radii (MAX_DISCS,) [m], mask (MAX_DISCS,) bool (real slots)."""

    centers: np.ndarray
    radii: np.ndarray
    mask: np.ndarray


def make_map(centers, radii) -> DiscMap:
    """Pad discs ``centers`` (n, 2), ``radii`` (n,) or scalar into a :class:`DiscMap`.

    Discs are put in a canonical order (by x, then y) so that the point cloud of a map does not
    depend on the order in which its discs were listed.
    """
    centers = np.asarray(centers, dtype=np.float64).reshape(-1, 2)
    radii = np.broadcast_to(np.asarray(radii, dtype=np.float64), (centers.shape[0],))
    if centers.shape[0] > MAX_DISCS:
        raise ValueError(f"discs: {centers.shape[0]} discs, at most MAX_DISCS={MAX_DISCS} allowed")
    if np.any(radii <= 0):
        raise ValueError(f"radii: {radii.min()} is not > 0")
    order = np.lexsort((np.round(centers[:, 1], 6), np.round(centers[:, 0], 6)))
    padded_centers = np.zeros((MAX_DISCS, 2))
    padded_radii = np.ones(MAX_DISCS)
    mask = np.zeros(MAX_DISCS, dtype=bool)
    count = centers.shape[0]
    padded_centers[:count] = centers[order]
    padded_radii[:count] = radii[order]
    mask[:count] = True
    return DiscMap(padded_centers, padded_radii, mask)


def inflated_radii(disc_map: DiscMap, margin: float = 0.0) -> np.ndarray:
    """Collision radii (MAX_DISCS,): disc radius + robot radius + margin (padding slots: unused)."""
    return disc_map.radii + ROBOT_RADIUS + margin


def with_robot_discs(disc_map: DiscMap, robot_positions, robot_radius: float = ROBOT_RADIUS) -> DiscMap:
    """``disc_map`` plus a disc of ``robot_radius`` at each of ``robot_positions`` (k, 2) [m]."""
    robots = np.asarray(robot_positions, dtype=np.float64).reshape(-1, 2)
    centers = np.concatenate([disc_map.centers[disc_map.mask], robots])
    radii = np.concatenate([disc_map.radii[disc_map.mask], np.full(robots.shape[0], robot_radius)])
    return make_map(centers, radii)


def _uniform_points(rng: np.random.Generator, count: int) -> np.ndarray:
    return rng.uniform(WORKSPACE_LOWER, WORKSPACE_UPPER, size=(count, 2))


def _wall(rng: np.random.Generator) -> list[np.ndarray]:
    vertical = rng.random() < 0.5
    across = rng.uniform(-0.5, 2.5)  # the wall's line
    gap_center = rng.uniform(-0.5, 2.5)
    gap = rng.uniform(0.25, 0.7)  # between the surfaces of the two discs beside the gap
    first = gap / 2 + OBSTACLE_RADIUS
    extent_low = rng.uniform(WORKSPACE_LOWER[0], gap_center - first) if rng.random() < 0.5 else WORKSPACE_LOWER[0]
    extent_high = rng.uniform(gap_center + first, WORKSPACE_UPPER[0]) if rng.random() < 0.5 else WORKSPACE_UPPER[0]
    along = []
    position = gap_center - first
    while position >= extent_low:
        along.append(position)
        position -= _DISC_SPACING
    position = gap_center + first
    while position <= extent_high:
        along.append(position)
        position += _DISC_SPACING
    along = np.asarray(along)
    if vertical:
        return [np.stack([np.full_like(along, across), along], axis=1)]
    return [np.stack([along, np.full_like(along, across)], axis=1)]


def _crossing(rng: np.random.Generator) -> list[np.ndarray]:
    center = rng.uniform(0.0, 2.0, size=2)
    width = rng.uniform(0.45, 0.8)  # between facing disc surfaces
    offset = width / 2 + OBSTACLE_RADIUS
    discs = []
    for sx in (-1.0, 1.0):
        for sy in (-1.0, 1.0):
            corner = center + offset * np.array([sx, sy])
            discs.append(corner)
            for k in range(1, int(rng.integers(1, 4))):  # along the vertical arm
                discs.append(corner + np.array([0.0, sy * k * _DISC_SPACING]))
            for k in range(1, int(rng.integers(1, 4))):  # along the horizontal arm
                discs.append(corner + np.array([sx * k * _DISC_SPACING, 0.0]))
    return [np.asarray(discs)]


def generate_map(rng: np.random.Generator, kind: str | None = None) -> DiscMap:
    """One random map (kind drawn uniformly from ``MAP_KINDS`` unless given)."""
    if kind is None:
        kind = MAP_KINDS[int(rng.integers(len(MAP_KINDS)))]
    if kind == "scattered":
        parts = [_uniform_points(rng, int(rng.integers(6, 17)))]
    elif kind == "wall":
        parts = _wall(rng) + [_uniform_points(rng, int(rng.integers(0, 6)))]
    elif kind == "crossing":
        parts = _crossing(rng) + [_uniform_points(rng, int(rng.integers(0, 5)))]
    else:
        raise ValueError(f"kind: {kind!r} is not one of {MAP_KINDS}")
    centers = np.concatenate(parts)
    radii = np.full(centers.shape[0], OBSTACLE_RADIUS)
    if rng.random() < 0.5:  # the other robot, as a static obstacle
        centers = np.concatenate([centers, _uniform_points(rng, 1)])
        radii = np.concatenate([radii, [ROBOT_RADIUS]])
    return make_map(centers[:MAX_DISCS], radii[:MAX_DISCS])


def map_rng(seed: int, index: int) -> np.random.Generator:
    """The generator of map ``index`` of data set ``seed`` (independent of how many maps are made)."""
    return np.random.default_rng(np.random.SeedSequence([int(seed), int(index)]))


def boundary_cloud(disc_map: DiscMap, points: int = CLOUD_POINTS) -> np.ndarray:
    """The obstacle point cloud (points, 2) [m]: points on the disc boundaries, in disc order.

    Points are shared among the discs in proportion to their circumference (largest remainder, at
    least one per disc) and equally spaced in angle from angle 0 on each disc. A map without discs
    gives points all at the workspace's lower corner (a fixed 'empty' input).
    """
    centers = disc_map.centers[disc_map.mask]
    radii = disc_map.radii[disc_map.mask]
    if centers.shape[0] == 0:
        return np.tile(WORKSPACE_LOWER, (points, 1))
    if centers.shape[0] > points:
        raise ValueError(f"points: {points} is fewer than the {centers.shape[0]} discs")
    share = radii / radii.sum() * (points - centers.shape[0])
    counts = 1 + np.floor(share).astype(int)
    remainder = points - counts.sum()
    counts[np.argsort(-(share - np.floor(share)), kind="stable")[:remainder]] += 1
    cloud = []
    for center, radius, count in zip(centers, radii, counts):
        angles = 2 * np.pi * np.arange(count) / count
        cloud.append(center + radius * np.stack([np.cos(angles), np.sin(angles)], axis=1))
    return np.concatenate(cloud)


def scenario_map(name: str) -> tuple[DiscMap, np.ndarray, np.ndarray]:
    """A scenario's static discs and its robots' planar starts and goals, read from its YAML.

    Returns (map, starts (k, 2), goals (k, 2)); ``name`` is a file in ``conf/scenario/``.
    """
    from importlib import resources

    import yaml

    path = resources.files("lpjax.conf").joinpath("scenario", f"{name}.yaml")
    if not path.is_file():
        raise ValueError(f"scenario: {name!r} has no file conf/scenario/{name}.yaml")
    config = yaml.safe_load(path.read_text())
    centers = np.asarray(config["obstacles"]["centers"], dtype=np.float64)[:, :2]
    starts = np.asarray(config["starts"], dtype=np.float64)[:, :2]
    goals = np.asarray(config["goals"], dtype=np.float64)[:, :2]
    return make_map(centers, config["obstacles"]["radii"]), starts, goals
