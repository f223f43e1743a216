"""Scenario families: one geometry per name, sized by a few numbers (pure numpy, no JAX).

A family turns (``count`` robots, ``extent``, ``gap``, ``obstacle_count``, obstacle ``radius``,
``seed``) into a :class:`Layout`: starts and goals (k, 3) [m], the static spheres' centres (M, 3)
[m] (one radius) and the constrained region (an axis-aligned box). A scenario YAML names its family
(``scenario.family``) and its numbers; its ``starts``, ``goals``, ``obstacles.centers`` and
``region`` are the interpolation ``${lpjax.layout:<part>}`` (registered by :mod:`lpjax.config.schema`),
so ``scenario=circle_swap scenario.count=4,8,16`` sweeps k like any static key and everything
downstream sees a plain scenario. docs/scenarios.md draws each family.

``extent`` is always the distance [m] from a start to the scenario's centre (the door, the crossing,
the window, the circle's centre, the hallway's middle, the field's middle); ``gap`` the free width
[m] of the constriction where there is one. Units: m throughout.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

#: Family name -> its robot counts (inclusive) and defaults (None: the family does not read the number).
FAMILIES = {
    "doorway_k": dict(count=(1, 8), extent=2.5, gap=0.30, obstacle_count=None),
    "intersection_4": dict(count=(4, 4), extent=1.5, gap=0.8, obstacle_count=None),
    "circle_swap": dict(count=(2, 64), extent=2.0, gap=None, obstacle_count=0),
    "hallway_swap": dict(count=(2, 2), extent=2.0, gap=0.5, obstacle_count=None),
    "random_field": dict(count=(1, 16), extent=2.5, gap=None, obstacle_count=8),
    "window_3d": dict(count=(1, 8), extent=2.0, gap=0.6, obstacle_count=None),
}

#: [m] the robots' centre distance below which they collide (metrics.collision_distance's default)
#: plus a margin: neighbouring starts are never closer than this.
MIN_START_SPACING = 0.3
#: [m] free space every random_field sphere keeps from every other one (a robot, 0.2 m wide, with the
#: CBF's 0.1 m on each side, fits between any two).
FIELD_PASSAGE = 0.4
#: Draws random_field makes before it gives up placing its spheres.
FIELD_DRAWS = 20_000
#: [m] free space a random_field sphere keeps from every start and goal (surface to robot centre).
FIELD_CLEARANCE = 0.5
#: Height [m] of window_3d's window centre: every robot flies off the plane z = 0.
WINDOW_HEIGHT = 1.0
#: Radius [m] of the ring (in the wall's plane, about the window's axis) window_3d's robots start on.
WINDOW_RING = 0.6
#: Lateral spacing [m] of doorway_k's starts along their arc, random_field's lanes.
DOOR_SPACING = 0.3
FIELD_LANE = 0.5


class LayoutError(ValueError):
    """A family's numbers that make no geometry; the message is one line naming key, value, what is allowed."""


class Layout(NamedTuple):
    """One family's geometry: starts, goals (k, 3) [m]; centers (M, 3) [m] of spheres of ``radius`` [m];
    region_lower, region_upper (3,) [m] (+-inf for an unbounded axis)."""

    starts: np.ndarray
    goals: np.ndarray
    centers: np.ndarray
    radius: float
    region_lower: np.ndarray
    region_upper: np.ndarray


def _need(key: str, value, allowed: str, family: str) -> LayoutError:
    return LayoutError(f"scenario.{key}={value}: must be {allowed} with scenario.family={family}")


def _xy(points) -> np.ndarray:
    """(n, 2) or (n, 3) -> (n, 3) float64 with z = 0 where absent."""
    points = np.asarray(points, np.float64).reshape(len(points), -1)
    if points.shape[1] == 2:
        points = np.concatenate([points, np.zeros((len(points), 1))], axis=1)
    return points


def _row(start: float, stop: float, spacing: float) -> np.ndarray:
    """Points from ``start`` to at least ``stop`` every ``spacing`` (start included)."""
    count = int(math.floor((stop - start) / spacing + 1e-9)) + 1
    return start + spacing * np.arange(max(count, 1))


def doorway_k(count: int, extent: float, gap: float, radius: float) -> Layout:
    """k robots through one door: a wall of touching spheres along y = 0 with a free gap ``gap`` centred
    at x = 0; starts on an arc of radius ``extent`` below it (neighbours ``DOOR_SPACING`` apart along
    the arc), each goal the start's reflection through the door's centre, so every straight line
    crosses the door's centre. Region: the wall's band |y| <= radius."""
    step = DOOR_SPACING / extent  # [rad] between neighbouring starts
    angles = (np.arange(count) - (count - 1) / 2) * step
    starts = _xy(np.stack([extent * np.sin(angles), -extent * np.cos(angles)], axis=1))
    # the wall reaches past every start's lateral offset by 1 m (no way round it)
    reach = max(float(np.max(np.abs(starts[:, 0]))) + 1.0, gap / 2 + 2 * radius)
    side = _row(gap / 2 + radius, reach, 2 * radius)
    centers = _xy(np.stack([np.concatenate([-side[::-1], side]), np.zeros(2 * len(side))], axis=1))
    return Layout(starts, -starts, centers, radius, np.array([-np.inf, -radius, -np.inf]),
                  np.array([np.inf, radius, np.inf]))


def intersection_4(count: int, extent: float, gap: float, radius: float) -> Layout:
    """Four robots on a four-way crossing: corridors of free width ``gap`` along x and y walled by
    touching spheres (the four corners' L-shaped walls); each robot keeps to its right-hand lane
    (``gap``/4 off the axis) from ``extent`` before the centre to ``extent`` past it, so the four
    paths cross pairwise in the middle. Region: the central square |x|, |y| <= gap/2."""
    lane, wall = gap / 4, gap / 2 + radius
    # heading +y, +x, -y, -x; the right-hand lane of heading (dx, dy) is offset by (dy, -dx) * lane
    headings = np.array([[0.0, 1.0], [1.0, 0.0], [0.0, -1.0], [-1.0, 0.0]])
    right = np.stack([headings[:, 1], -headings[:, 0]], axis=1)
    starts = _xy(-extent * headings + lane * right)
    goals = _xy(extent * headings + lane * right)
    arm = _row(wall, extent + 0.5, 2 * radius)  # from the corner sphere to past the starts
    quarter = [(a, wall) for a in arm] + [(wall, a) for a in arm[1:]]
    centers = _xy([(sx * x, sy * y) for sx in (1, -1) for sy in (1, -1) for x, y in quarter])
    half = gap / 2
    return Layout(starts, goals, centers, radius, np.array([-half, -half, -np.inf]), np.array([half, half, np.inf]))


def circle_swap(count: int, extent: float, obstacle_count: int, radius: float) -> Layout:
    """k robots evenly on a circle of radius ``extent`` (robot i at angle 2 pi i / k), each to the
    antipodal point. ``obstacle_count`` spheres in the middle: one at the centre, or evenly on a ring
    of radius extent / 3 turned by pi / (2k) off the robots' lines (no straight line runs exactly into
    a sphere's centre). Region: the central box |x|, |y| <= extent / 4."""
    angles = 2 * np.pi * np.arange(count) / count
    starts = _xy(extent * np.stack([np.cos(angles), np.sin(angles)], axis=1))
    if obstacle_count == 0:
        centers = np.zeros((0, 3))
    elif obstacle_count == 1:
        centers = np.zeros((1, 3))
    else:
        ring = 2 * np.pi * np.arange(obstacle_count) / obstacle_count + np.pi / (2 * count)
        centers = _xy(extent / 3 * np.stack([np.cos(ring), np.sin(ring)], axis=1))
    box = extent / 4
    return Layout(starts, -starts, centers, radius, np.array([-box, -box, -np.inf]), np.array([box, box, np.inf]))


def hallway_swap(count: int, extent: float, gap: float, radius: float) -> Layout:
    """Two robots head-on along the centre line of a straight corridor of free width ``gap`` (walls of
    spheres overlapping at spacing ``radius``, so the wall's ripple is under 0.14 radius), from
    x = -extent and x = +extent to each other's start. Region: the corridor's middle half,
    |x| <= extent / 2, |y| <= gap / 2."""
    starts = _xy([[-extent, 0.0], [extent, 0.0]])
    along = _row(-(extent + 0.5), extent + 0.5, radius)
    wall = gap / 2 + radius
    centers = _xy(np.concatenate([np.stack([along, np.full_like(along, s * wall)], axis=1) for s in (1, -1)]))
    return Layout(starts, starts[::-1].copy(), centers, radius, np.array([-extent / 2, -gap / 2, -np.inf]),
                  np.array([extent / 2, gap / 2, np.inf]))


def field_box(count: int, extent: float) -> tuple[np.ndarray, np.ndarray]:
    """random_field's obstacle box (x, y lower and upper corners) [m]: as wide as the lanes plus 1 m
    each side (at least 3 m), 1 m short of the start and goal rows."""
    half_width = max((count - 1) * FIELD_LANE / 2 + 1.0, 1.5)
    depth = extent - 1.0
    return np.array([-half_width, -depth]), np.array([half_width, depth])


def random_field(count: int, extent: float, obstacle_count: int, radius: float, seed: int) -> Layout:
    """k robots crossing a seeded random field of spheres: lanes ``FIELD_LANE`` apart, robot i from
    y = -extent to y = +extent for even i and the other way for odd i (counter-flows); the spheres
    drawn uniformly in :func:`field_box` by ``seed`` (rejection sampling, in order: the same seed
    gives the same field, and a larger count the same first spheres), each ``FIELD_PASSAGE`` clear of
    the others and ``FIELD_CLEARANCE`` of every start and goal. Region: the field's box."""
    x = (np.arange(count) - (count - 1) / 2) * FIELD_LANE
    side = np.where(np.arange(count) % 2 == 0, -1.0, 1.0)
    starts = _xy(np.stack([x, side * extent], axis=1))
    goals = _xy(np.stack([x, -side * extent], axis=1))
    lower, upper = field_box(count, extent)
    rng = np.random.default_rng(seed)
    placed = np.zeros((obstacle_count, 2))
    ends = np.concatenate([starts, goals])[:, :2]
    found, tries = 0, 0
    # the spheres' exclusion discs (radius r + passage / 2) cannot cover more than the box (+ a margin)
    room = int(np.prod(upper - lower + 2 * radius + FIELD_PASSAGE) // (np.pi * (radius + FIELD_PASSAGE / 2) ** 2))
    fits = obstacle_count <= room
    while fits and found < obstacle_count and tries < FIELD_DRAWS:
        tries += 1
        centre = rng.uniform(lower, upper)
        if found and np.min(np.linalg.norm(placed[:found] - centre, axis=1)) < 2 * radius + FIELD_PASSAGE:
            continue
        if np.min(np.linalg.norm(ends - centre, axis=1)) < radius + FIELD_CLEARANCE:
            continue
        placed[found] = centre
        found += 1
    placed = list(placed[:found])
    if len(placed) < obstacle_count:
        why = (f"sphere {len(placed) + 1} found no room in {tries} draws of scenario.layout_seed={seed}" if fits
               else f"the spheres' {FIELD_PASSAGE / 2:g} m margins would cover the field")
        raise LayoutError(f"scenario.obstacle_count={obstacle_count}: must be at most {len(placed) if fits else room} "
                          f"with scenario.family=random_field, scenario.count={count}, scenario.extent={extent:g}, "
                          f"radius {radius:g} ({why})")
    centers = _xy(np.asarray(placed).reshape(-1, 2))
    return Layout(starts, goals, centers, radius, np.array([lower[0], lower[1], -np.inf]),
                  np.array([upper[0], upper[1], np.inf]))


def window_3d(count: int, extent: float, gap: float, radius: float) -> Layout:
    """k robots at different heights converging on a square window of side ``gap`` in a wall: the wall
    is spheres on a lattice in the plane y = 0 (spacing at most 1.8 radius, |x| and |z - WINDOW_HEIGHT|
    up to 1.25 m past the window's edge) with the window's square free; starts evenly on a ring of
    radius ``WINDOW_RING`` about the window's axis at y = -extent (robot i at angle
    pi/2 + pi/(2k) + 2 pi i / k in the x-z plane: every robot at its own height), each goal the start's reflection through the window's centre
    (off the plane z = 0, at y = +extent). Region: the wall's band |y| <= radius."""
    centre = np.array([0.0, 0.0, WINDOW_HEIGHT])
    # turned by pi / (2k): no two robots at one height (sin a_i = sin a_j would need a_i + a_j = pi mod 2 pi)
    angles = np.pi / 2 + np.pi / (2 * count) + 2 * np.pi * np.arange(count) / count
    offsets = np.stack([WINDOW_RING * np.cos(angles), np.full(count, -extent), WINDOW_RING * np.sin(angles)], axis=1)
    inner = gap / 2 + radius  # the centre of a sphere just touching the window's edge
    # spacing 1.8 radius: the hole at each lattice square's centre (1.27 radius from its four spheres)
    # is too small for a robot's centre to keep the CBF's 0.1 m (radius 0.25: 0.07 m)
    spacing = 1.8 * radius
    outer = _row(inner, inner + 1.25, spacing)
    fill = np.linspace(-inner, inner, int(math.ceil(2 * inner / spacing)) + 1)
    across = np.unique(np.round(np.concatenate([-outer, fill, outer]), 12))
    centers = np.array([(x, 0.0, WINDOW_HEIGHT + z) for x in across for z in across
                        if not (abs(x) < inner - 1e-9 and abs(z) < inner - 1e-9)])
    return Layout(centre + offsets, centre - offsets, centers, radius, np.array([-np.inf, -radius, -np.inf]),
                  np.array([np.inf, radius, np.inf]))


def layout(family: str, count: int | None = None, extent: float | None = None, gap: float | None = None,
           obstacle_count: int | None = None, radius: float = 0.25, seed: int = 0) -> Layout:
    """The :class:`Layout` of ``family`` (one of :data:`FAMILIES`); a number left None takes the family's
    default. Raises :class:`LayoutError` (one line) for numbers the family does not take."""
    if family not in FAMILIES:
        raise LayoutError(f"scenario.family={family}: must be one of [{', '.join(FAMILIES)}]")
    spec = FAMILIES[family]
    low, high = spec["count"]
    count = low if count is None and low == high else count
    if count is None:
        raise LayoutError(f"scenario.count=null: must be an integer in [{low}, {high}] with scenario.family={family}")
    if not (isinstance(count, int) and low <= count <= high):
        raise _need("count", count, f"{low}" if low == high else f"an integer in [{low}, {high}]", family)
    for key, value in (("gap", gap), ("obstacle_count", obstacle_count)):
        if spec[key] is None and value is not None:
            raise _need(key, value, "null (the family has no such number)", family)
    extent = spec["extent"] if extent is None else float(extent)
    gap = spec["gap"] if gap is None and spec["gap"] is not None else gap
    obstacle_count = spec["obstacle_count"] if obstacle_count is None and spec["obstacle_count"] is not None \
        else obstacle_count
    if not (isinstance(radius, (int, float)) and math.isfinite(radius) and radius > 0):
        raise _need("obstacles.radii", radius, "one number > 0", family)
    if not (math.isfinite(extent) and extent > 0):
        raise _need("extent", extent, "a finite number > 0", family)
    if gap is not None and not (math.isfinite(gap) and gap > 0):
        raise _need("gap", gap, "a finite number > 0", family)
    if family == "doorway_k":
        return doorway_k(count, extent, float(gap), float(radius))
    if family == "intersection_4":
        if extent < gap / 2 + 2 * radius:
            raise _need("extent", extent, f">= {gap / 2 + 2 * radius:g} (starts outside the crossing)", family)
        return intersection_4(count, extent, float(gap), float(radius))
    if family == "circle_swap":
        spacing = 2 * extent * math.sin(math.pi / count)
        if count > 1 and spacing < MIN_START_SPACING:
            least = MIN_START_SPACING / (2 * math.sin(math.pi / count))
            raise _need("extent", extent, f">= {least:.3g} for scenario.count={count} (neighbours "
                        f"{MIN_START_SPACING} m apart on the circle)", family)
        if obstacle_count > 1:
            ring = extent / 3
            if 2 * ring * math.sin(math.pi / obstacle_count) < 2 * radius or ring + radius > extent - 0.5:
                raise _need("obstacle_count", obstacle_count, "a count whose spheres fit apart on the ring of radius "
                            f"extent/3={ring:g} m", family)
        elif obstacle_count == 1 and radius > extent - 0.5:
            raise _need("obstacles.radii", radius, f"< extent - 0.5 = {extent - 0.5:g}", family)
        return circle_swap(count, extent, int(obstacle_count), float(radius))
    if family == "hallway_swap":
        return hallway_swap(count, extent, float(gap), float(radius))
    if family == "random_field":
        if extent <= 1.0 + radius:
            raise _need("extent", extent, f"> {1.0 + radius:g} (the field stops 1 m short of the starts)", family)
        return random_field(count, extent, int(obstacle_count), float(radius), int(seed))
    if extent < 2 * radius + 0.5:
        raise _need("extent", extent, f">= {2 * radius + 0.5:g} (starts clear of the wall)", family)
    return window_3d(count, extent, float(gap), float(radius))


PARTS = ("starts", "goals", "centers", "region_lower", "region_upper")


def layout_part(layout_: Layout, part: str) -> list:
    """One part of a layout as plain Python floats (what a YAML interpolation returns)."""
    if part not in PARTS:
        raise LayoutError(f"${{lpjax.layout:{part}}}: the part must be one of [{', '.join(PARTS)}]")
    return np.asarray(getattr(layout_, part), np.float64).tolist()
