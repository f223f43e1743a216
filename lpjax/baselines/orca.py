"""RVO2's ORCA (the RVO2 library 2.0.x, ``snape/RVO2``) in JAX; plus the paper's adapted "ORCA".

RVO2's algorithm, step for step (below); one representation differs by default: linearProgram3's
bisector lines (step 4), for precision. ``rvo2_bisectors=True`` restores RVO2's own.

One ORCA step, for every agent A at once (``jax.vmap`` over agents; all agents use the
step-start states, as RVO2's ``doStep`` does):

1. Neighbours. Agents: up to ``max_neighbors`` others with |p_B - p_A|^2 < neighbor_dist^2,
   nearest first (RVO2's k-D tree keeps the nearest ones in an insertion-sorted list; equal
   distances keep the index order here, RVO2's tree-traversal order there -- they differ only
   for exactly equal distances). Obstacle edges: every edge whose line has the agent strictly on
   its right (outside of a counter-clockwise polygon) and whose segment is nearer than
   ``time_horizon_obst * max_speed + radius``, ordered by squared distance and, for equal
   distances (common: two edges meeting at the nearest vertex), by the in-order position in
   RVO2's obstacle BSP tree as the agent's query walks it. That order decides which lines the
   "already covered" test drops, so it is reproduced exactly (the tree is built once, in numpy,
   by :func:`process_obstacles`, splitting edges as RVO2's ``processObstacles`` does).
2. Obstacle ORCA lines (non-reciprocal, horizon ``time_horizon_obst``): collision with a vertex
   or an edge, legs from convex vertices, non-convex vertices extending the cut-off line, the
   "foreign leg" and "already covered" rules, projection on cut-off circle / cut-off line / leg.
3. Agent ORCA lines (horizon ``time_horizon``; colliding pairs use the cut-off centre p / dt
   instead, so that they separate within one step); each agent takes half of the change u.
4. linearProgram2 from the preferred velocity (clipped to the speed disc) over the lines in
   order (obstacle lines first); if it fails at line i, linearProgram3 from i: minimise the
   largest penetration of the agent lines with bisector lines, the obstacle lines kept hard.
   The bisectors are RVO2's lines, but RVO2 passes each through the point X where its two
   lines cross, which for nearly anti-parallel lines (an agent squeezed between neighbours on
   opposite sides) is far away (|X| / max_speed up to ~6e3 in dense overlapping crowds) and
   costs linearProgram1 all its float32 precision: RVO2's own velocity then errs by
   ~eps |X|^2 / max_speed and may leave the speed disc (pyrvo, measured on the dense crowds of
   ``tests/test_orca_fuzz.py``: up to 0.05 m/s from the exact-arithmetic result and 1.05
   max_speed). Here each bisector is given by its point nearest the origin instead, computed
   without X (:func:`_linear_program3`): the same line, so the same program and result in
   exact arithmetic, well-conditioned in floating point. ``rvo2_bisectors=True`` (static) uses
   RVO2's crossing point.

Lines are points and unit directions; the permitted half-plane is on the left of each directed
line (line i is violated by v when det(d_i, p_i - v) > 0). RVO2's epsilon (1e-5) and its
comparisons (strict or not), branch order and tie-breaking are kept, and its vector arithmetic
is mimicked (a vector divided by a scalar is multiplied by the reciprocal, as RVO2's ``Vector2``
does), so that float32 inputs reproduce RVO2's float computation of the lines and of
linearProgram1/2 (and, with ``rvo2_bisectors=True``, of linearProgram3).

Shapes are fixed: agent lines occupy ``max_neighbors`` slots, obstacle lines one slot per
(processed) obstacle edge; the lines actually built sit compacted in the first ``count`` slots
(obstacle lines first), the rest are zero and ignored. The incremental programs are
``lax.while_loop`` s whose trip count is the number of lines, so a batch costs what its busiest
member costs, and linearProgram3 costs nothing unless some member needs it.

Dtype: everything is computed in the dtype of ``positions`` (parameters are cast to it).
Accuracy, measured against RVO2's algorithm in exact arithmetic on dense overlapping crowds
(``tests/test_orca_fuzz.py``, max_speed 1 m/s): float32 velocities within 7.6e-6 m/s of it
and speeds at most max_speed (1 + 2.3e-7); float64 (with ``jax_enable_x64``) within 1.1e-14
m/s. RVO2 itself (float32, its bisectors) is off by up to 0.05 m/s there, so agreement with
pyrvo where linearProgram3 runs with far crossing points is RVO2's error, not ours; lines and
linearProgram2 velocities agree with RVO2 to float32 rounding (~1e-6 relative) in either dtype.

RVO2's rounding (``rvo2_bisectors=True``): float32 inputs then follow RVO2's float arithmetic
operation for operation, bit for bit where XLA does not contract a*b + c into fused
multiply-adds (``XLA_FLAGS=--xla_cpu_max_isa=AVX`` on x86; ``tests/test_orca.py`` and
``tests/test_orca_fuzz.py`` check it). With XLA's default flags its CPU backend does contract,
so single roundings differ from RVO2's, and the far crossing points amplify them differently:
measured up to 0.64 m/s from exact and speeds up to 1.73 max_speed (neither RVO2's bits nor
its speed bound); use it only to reproduce RVO2 bit for bit, with the flag.

The public step and command functions are jitted (``max_neighbors`` and ``rvo2_bisectors``
static); :func:`process_obstacles` and :func:`disc_polygons` are numpy, run once per scene.

In the simulator (:func:`orca_velocity_command`), the scenarios' static spheres enter as RVO2
polygon obstacles: regular 16-gons circumscribing each disc (:func:`disc_polygons`). This is
what an RVO2 user does (RVO2 has no disc obstacles), keeps RVO2's obstacle semantics --
non-reciprocal lines with their own horizon, kept hard in linearProgram3, no agent-neighbour
slot used up by a wall -- and lets the whole command be checked against RVO2 itself on the
scenario geometry. Discs as static zero-velocity agents would need a line rule RVO2 does not
have (full responsibility) and would be soft in linearProgram3. The polygons are conservative
(each contains its disc) and, with edges centred on the axes, exact in the doorway gap and
the corridor widths. The ORCA velocity is flown by the same force tracking as every method,
through :func:`velocity_tracking_force`.

Units: positions [m], velocities [m/s], times [s]; shapes are given per function.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array, lax

from lpjax.dynamics.nominal import NominalGains, nominal_force

EPSILON = 1e-5
"""RVO2's ``RVO_EPSILON``: parallel-line and obstacle-classification tolerance."""


# ---------------------------------------------------------------------------------------------
# data


class ORCAParams(NamedTuple):
    """Dynamic ORCA parameters (RVO2's agent parameters; all traced).

    radius (n,) [m] and max_speed (n,) [m/s] per agent; neighbor_dist [m], time_horizon [s]
    (agents), time_horizon_obst [s] (obstacles), time_step [s] (the colliding-pair horizon).
    """

    radius: Array
    max_speed: Array
    neighbor_dist: Array
    time_horizon: Array
    time_horizon_obst: Array
    time_step: Array


class Obstacles(NamedTuple):
    """RVO2's processed obstacle vertices (edges after BSP splitting), padded to E slots.

    Vertex e is the start of the edge e -> next[e]: point (E, 2) [m], direction (E, 2) (unit,
    along the edge), next, previous (E,) int32, convex (E,) bool, mask (E,) bool (real slot).
    The BSP tree over edges: left_size, right_size (E,) int32 (sizes of each node's subtrees),
    in_left, in_right (E, E) bool ([a, n]: node n lies in node a's left / right subtree).
    Build with :func:`process_obstacles`; :func:`no_obstacles` gives an empty set.
    """

    point: Array
    direction: Array
    next: Array
    previous: Array
    convex: Array
    mask: Array
    left_size: Array
    right_size: Array
    in_left: Array
    in_right: Array


class ORCALines(NamedTuple):
    """The ORCA lines of one agent (a batch adds leading axes).

    point, direction (L, 2): the lines in RVO2's order, compacted in slots [0, count) (the
    obstacle lines in [0, num_obstacle_lines)), zeros elsewhere; L = E + max_neighbors.
    """

    point: Array
    direction: Array
    count: Array
    num_obstacle_lines: Array


class ORCAResult(NamedTuple):
    """One ORCA step for n agents.

    velocity (n, 2) [m/s]: the new velocities; lines: :class:`ORCALines` with leading axis n;
    lp2_fail_line (n,) int32: the line at which linearProgram2 failed (== count when it
    succeeded); used_lp3 (n,) bool: linearProgram3 ran; num_agent_neighbors,
    num_obstacle_neighbors (n,) int32.
    """

    velocity: Array
    lines: ORCALines
    lp2_fail_line: Array
    used_lp3: Array
    num_agent_neighbors: Array
    num_obstacle_neighbors: Array


def make_params(
    num_agents: int,
    *,
    radius,
    max_speed,
    neighbor_dist,
    time_horizon,
    time_step,
    time_horizon_obst=None,
    dtype=jnp.float32,
) -> ORCAParams:
    """:class:`ORCAParams` with radius and max_speed broadcast to (num_agents,); the obstacle
    horizon defaults to ``time_horizon``."""
    if time_horizon_obst is None:
        time_horizon_obst = time_horizon
    return ORCAParams(
        radius=jnp.broadcast_to(jnp.asarray(radius, dtype), (num_agents,)),
        max_speed=jnp.broadcast_to(jnp.asarray(max_speed, dtype), (num_agents,)),
        neighbor_dist=jnp.asarray(neighbor_dist, dtype),
        time_horizon=jnp.asarray(time_horizon, dtype),
        time_horizon_obst=jnp.asarray(time_horizon_obst, dtype),
        time_step=jnp.asarray(time_step, dtype),
    )


# ---------------------------------------------------------------------------------------------
# obstacle preprocessing (numpy, once per scene): RVO2's addObstacle + processObstacles


class _Vertex:
    __slots__ = ("convex", "direction", "next", "point", "previous")

    def __init__(self, point, direction, convex):
        self.point = point
        self.direction = direction
        self.convex = convex
        self.next = -1
        self.previous = -1


def _np_det(a, b):
    return a[0] * b[1] - a[1] * b[0]


def _np_left_of(a, b, c):
    return _np_det(a - c, b - a)


def _np_normalize(v, one):
    return v * (one / np.sqrt(v[0] * v[0] + v[1] * v[1]))


def _polygon_vertices(polygons: Sequence, dtype: np.dtype) -> list["_Vertex"]:
    """Every polygon's vertices in order, linked into rings, with their edge directions and convexity
    (``RVOSimulator.addObstacle``)."""
    one = dtype.type(1.0)
    vertices: list[_Vertex] = []
    for index, polygon in enumerate(polygons):
        poly = np.asarray(polygon, dtype=dtype)
        if poly.ndim != 2 or poly.shape[1] != 2 or poly.shape[0] < 2:
            raise ValueError(f"obstacles[{index}]: shape {poly.shape} is not (m, 2) with m >= 2 vertices")
        if not np.all(np.isfinite(poly)):
            raise ValueError(f"obstacles[{index}]: vertices are not all finite")
        m = poly.shape[0]
        base = len(vertices)
        for i in range(m):
            following = poly[(i + 1) % m]
            convex = True if m == 2 else bool(_np_left_of(poly[i - 1], poly[i], following) >= 0)
            vertex = _Vertex(poly[i].copy(), _np_normalize(following - poly[i], one), convex)
            vertex.next = base + (i + 1) % m
            vertex.previous = base + (i - 1) % m
            vertices.append(vertex)
    return vertices


def _split_tree(vertices: list["_Vertex"], dtype: np.dtype) -> tuple[dict[int, int], dict[int, int]]:
    """RVO2's obstacle BSP tree over ``vertices`` (each an edge to its next vertex): the left and right
    child of every node (-1: none). Edges that cross a split line are split there: the new vertices are
    appended to ``vertices``."""
    left_child: dict[int, int] = {}
    right_child: dict[int, int] = {}
    eps = dtype.type(EPSILON)
    zero = dtype.type(0.0)

    def build(ids: list[int]) -> int:
        if not ids:
            return -1
        # choose the split edge minimising (max(left, right), min(left, right)) as RVO2 does
        optimal, min_left, min_right = 0, len(ids), len(ids)
        for i, id_i in enumerate(ids):
            left_size = right_size = 0
            a, b = vertices[id_i].point, vertices[vertices[id_i].next].point
            for j, id_j in enumerate(ids):
                if i == j:
                    continue
                j1 = _np_left_of(a, b, vertices[id_j].point)
                j2 = _np_left_of(a, b, vertices[vertices[id_j].next].point)
                if j1 >= -eps and j2 >= -eps:
                    left_size += 1
                elif j1 <= eps and j2 <= eps:
                    right_size += 1
                else:
                    left_size += 1
                    right_size += 1
                if (max(left_size, right_size), min(left_size, right_size)) >= (
                    max(min_left, min_right),
                    min(min_left, min_right),
                ):
                    break
            if (max(left_size, right_size), min(left_size, right_size)) < (
                max(min_left, min_right),
                min(min_left, min_right),
            ):
                optimal, min_left, min_right = i, left_size, right_size
        node = ids[optimal]
        a, b = vertices[node].point, vertices[vertices[node].next].point
        left_ids: list[int] = []
        right_ids: list[int] = []
        for j, id_j in enumerate(ids):
            if j == optimal:
                continue
            vj1 = vertices[id_j]
            id_j2 = vj1.next
            vj2 = vertices[id_j2]
            j1 = _np_left_of(a, b, vj1.point)
            j2 = _np_left_of(a, b, vj2.point)
            if j1 >= -eps and j2 >= -eps:
                left_ids.append(id_j)
            elif j1 <= eps and j2 <= eps:
                right_ids.append(id_j)
            else:  # the edge crosses the split line: split it there
                t = _np_det(b - a, vj1.point - a) / _np_det(b - a, vj1.point - vj2.point)
                split = vj1.point + t * (vj2.point - vj1.point)
                new = _Vertex(split, vj1.direction.copy(), True)
                new.next = id_j2
                new.previous = id_j
                new_id = len(vertices)
                vertices.append(new)
                vj1.next = new_id
                vj2.previous = new_id
                if j1 > zero:
                    left_ids.append(id_j)
                    right_ids.append(new_id)
                else:
                    right_ids.append(id_j)
                    left_ids.append(new_id)
        left_child[node] = build(left_ids)
        right_child[node] = build(right_ids)
        return node

    build(list(range(len(vertices))))
    return left_child, right_child


def _packed(vertices: list["_Vertex"], left_child: dict[int, int], right_child: dict[int, int],
            capacity: int | None, dtype: np.dtype) -> "Obstacles":
    """The processed edges as fixed-shape arrays padded to ``capacity`` slots, with each node's subtrees as masks."""
    num = len(vertices)
    if capacity is None:
        capacity = max(num, 1)
    if capacity < num:
        raise ValueError(f"obstacles.capacity: {capacity} is below the {num} processed edges (raise it)")

    point = np.zeros((capacity, 2), dtype)
    direction = np.zeros((capacity, 2), dtype)
    nxt = np.arange(capacity, dtype=np.int32)
    prev = np.arange(capacity, dtype=np.int32)
    convex = np.zeros(capacity, bool)
    mask = np.zeros(capacity, bool)
    in_left = np.zeros((capacity, capacity), bool)
    in_right = np.zeros((capacity, capacity), bool)
    for e, vertex in enumerate(vertices):
        point[e], direction[e] = vertex.point, vertex.direction
        nxt[e], prev[e], convex[e], mask[e] = vertex.next, vertex.previous, vertex.convex, True

    def subtree(node: int) -> list[int]:
        out, stack = [], [node]
        while stack:
            current = stack.pop()
            if current < 0:
                continue
            out.append(current)
            stack.extend((left_child[current], right_child[current]))
        return out

    for node in range(num):
        in_left[node, subtree(left_child[node])] = True
        in_right[node, subtree(right_child[node])] = True
    return Obstacles(
        point=jnp.asarray(point),
        direction=jnp.asarray(direction),
        next=jnp.asarray(nxt),
        previous=jnp.asarray(prev),
        convex=jnp.asarray(convex),
        mask=jnp.asarray(mask),
        left_size=jnp.asarray(in_left.sum(axis=1).astype(np.int32)),
        right_size=jnp.asarray(in_right.sum(axis=1).astype(np.int32)),
        in_left=jnp.asarray(in_left),
        in_right=jnp.asarray(in_right),
    )


def process_obstacles(polygons: Sequence, capacity: int | None = None, dtype=np.float32) -> Obstacles:
    """RVO2's obstacle set from polygons: vertices, convexity, and the BSP tree with split edges.

    ``polygons``: a sequence of (m_i, 2) vertex lists (m_i >= 2; counter-clockwise for an
    obstacle, clockwise for an enclosing boundary; a 2-vertex polygon is a two-sided segment),
    added in order as ``RVOSimulator.addObstacle`` does. Arithmetic is done in ``dtype``
    (float32 reproduces RVO2's split points bit for bit). ``capacity`` pads to that many edge
    slots (default: exactly the number of processed edges); too small a capacity is an error.
    Runs in numpy (not traceable): build it once per scene.
    """
    dtype = np.dtype(dtype)
    vertices = _polygon_vertices(polygons, dtype)
    left_child, right_child = _split_tree(vertices, dtype)
    return _packed(vertices, left_child, right_child, capacity, dtype)


def no_obstacles(dtype=np.float32) -> Obstacles:
    """An empty obstacle set (one masked slot)."""
    return process_obstacles([], capacity=1, dtype=dtype)


def disc_polygons(centers, radii, sides: int = 16) -> list[np.ndarray]:
    """Counter-clockwise regular polygons circumscribing discs (conservative: each contains its disc).

    centers (S, 2) [m], radii (S,) or scalar [m]; vertices at angles (2k + 1) pi / sides and
    circumradius r / cos(pi / sides), so that for ``sides`` divisible by 4 an edge is tangent to
    the disc at the +-x and +-y extremes (corridor and doorway widths along the axes are exact;
    elsewhere the polygon bulges out by at most r (1 / cos(pi / sides) - 1): 4.9 mm for r = 0.25,
    16 sides). Returns float64 (sides, 2) arrays; feed them to :func:`process_obstacles`.
    """
    if sides < 3:
        raise ValueError(f"orca.obstacle_sides: {sides} is not >= 3")
    centers = np.asarray(centers, dtype=np.float64).reshape(-1, 2)
    radii = np.broadcast_to(np.asarray(radii, dtype=np.float64), (centers.shape[0],))
    if np.any(radii <= 0):
        raise ValueError(f"obstacle radii: {radii.tolist()} must all be > 0")
    angles = (2 * np.arange(sides) + 1) * np.pi / sides
    unit = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    return [c + (r / np.cos(np.pi / sides)) * unit for c, r in zip(centers, radii)]


# ---------------------------------------------------------------------------------------------
# vector helpers in RVO2's operation order (trailing axis 2)


def _dot(a, b):
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1]


def _det(a, b):
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def _scale(s, v):
    return s[..., None] * v


def _divide(v, s):
    # RVO2's Vector2::operator/ multiplies by the reciprocal. The barrier keeps XLA from
    # rewriting 1 / sqrt(x) into rsqrt(x), which is not correctly rounded.
    return v * (1.0 / lax.optimization_barrier(s))[..., None]


def _normalize(v):
    return _divide(v, jnp.sqrt(_dot(v, v)))


def _perp_left(v):  # Vector2(-v.y, v.x)
    return jnp.stack([-v[..., 1], v[..., 0]], axis=-1)


def _perp_right(v):  # Vector2(v.y, -v.x)
    return jnp.stack([v[..., 1], -v[..., 0]], axis=-1)


def _where(c, a, b):
    c = jnp.asarray(c)
    if jnp.ndim(a) > c.ndim or jnp.ndim(b) > c.ndim:
        c = c[..., None]
    return jnp.where(c, a, b)


# ---------------------------------------------------------------------------------------------
# linear programs (one agent; lines (L, 2) with a validity mask)


def _linear_program1(point, direction, valid, line, radius, opt, direction_opt: bool):
    """Optimum on line ``line`` subject to the earlier valid lines and the speed disc.

    Returns (ok, result). RVO2 stops at the first earlier line that empties the interval; as
    tLeft only grows and tRight only shrinks, checking once after all lines is the same test.
    """
    p, d = point[line], direction[line]
    dot_pd = _dot(p, d)
    discriminant = dot_pd * dot_pd + radius * radius - _dot(p, p)
    ok = discriminant >= 0.0
    root = jnp.sqrt(jnp.where(ok, discriminant, 0.0))
    t_left = -dot_pd - root
    t_right = -dot_pd + root
    earlier = valid & (jnp.arange(point.shape[0]) < line)
    denominator = _det(d, direction)
    numerator = _det(direction, p - point)
    parallel = jnp.abs(denominator) <= EPSILON
    ok = ok & ~jnp.any(earlier & parallel & (numerator < 0.0))
    t = numerator / jnp.where(parallel, 1.0, denominator)
    bounding = earlier & ~parallel
    t_right = jnp.minimum(t_right, jnp.min(jnp.where(bounding & (denominator >= 0.0), t, jnp.inf)))
    t_left = jnp.maximum(t_left, jnp.max(jnp.where(bounding & (denominator < 0.0), t, -jnp.inf)))
    ok = ok & ~(t_left > t_right)
    if direction_opt:
        t_opt = jnp.where(_dot(opt, d) > 0.0, t_right, t_left)
    else:
        t_free = _dot(d, opt - p)
        t_opt = jnp.where(t_free < t_left, t_left, jnp.where(t_free > t_right, t_right, t_free))
    return ok, p + t_opt * d


def _linear_program2(point, direction, valid, end, radius, opt, direction_opt: bool):
    """RVO2's linearProgram2 over the valid lines in slots [0, end).

    Returns (result (2,), fail): ``fail`` is the slot where it failed (result then is the last
    feasible one), or ``end`` on success.
    """
    if direction_opt:
        start = opt * radius
    else:
        outside = _dot(opt, opt) > radius * radius
        start = jnp.where(outside, _normalize(opt) * radius, opt)

    def cond(carry):
        i, _, failed = carry
        return (i < end) & ~failed

    def body(carry):
        i, result, _ = carry
        violated = valid[i] & (_det(direction[i], point[i] - result) > 0.0)
        ok, candidate = _linear_program1(point, direction, valid, i, radius, opt, direction_opt)
        result = jnp.where(violated & ok, candidate, result)
        failed = violated & ~ok
        return jnp.where(failed, i, i + 1), result, failed

    i, result, _ = lax.while_loop(cond, body, (jnp.asarray(0, jnp.int32), start, jnp.asarray(False)))
    return result, jnp.minimum(i, end)


def _linear_program3(point, direction, count, num_obstacle_lines, begin, radius, result, rvo2_bisectors: bool):
    """RVO2's linearProgram3 from line ``begin``: least-penetration velocity, obstacle lines hard.

    The bisector of agent lines i and j (the velocities penetrating both equally) enters the
    2-D program as a point and a direction. RVO2 takes the point where lines i and j cross.
    For nearly anti-parallel lines (an agent squeezed between neighbours on opposite sides)
    that point lies up to |p| / EPSILON away although the bisector itself passes near the
    speed disc, and linearProgram1's discriminant (p.d)^2 + r^2 - |p|^2 then cancels terms of
    size |p|^2: an error of eps |p|^2 [m^2/s^2] (float32: 1e-7 |p|^2), which can move the
    result anywhere along the bisector and out of the disc. ``rvo2_bisectors`` (static) keeps
    RVO2's crossing point (bit-exact with RVO2 in float32 without FMA, and its error with it);
    otherwise (the public functions' default) the bisector is given by its point nearest the
    origin, computed without the crossing point: the same line, so the same program in exact
    arithmetic.
    """
    slots = jnp.arange(point.shape[0])
    is_obstacle = slots < num_obstacle_lines

    def body(carry):
        i, result, distance = carry
        d_i, p_i = direction[i], point[i]
        violated = _det(d_i, p_i - result) > distance
        determinant = _det(d_i, direction)
        parallel = jnp.abs(determinant) <= EPSILON
        same_way = _dot(d_i, direction) > 0.0
        difference = direction - d_i
        if rvo2_bisectors:
            through = p_i + _scale(_det(direction, p_i - point) / jnp.where(parallel, 1.0, determinant), d_i[None, :])
        else:
            # equal penetration, det(d_i, p_i - v) = det(d_j, p_j - v), is the line
            # det(d_j - d_i, v) = det(d_j, p_j) - det(d_i, p_i); its foot is offset * perp / |.|^2
            offset = _det(direction, point) - _det(d_i, p_i)
            difference_sq = _dot(difference, difference)
            through = _scale(offset / jnp.where(difference_sq > 0.0, difference_sq, 1.0), _perp_left(difference))
        bisector_point = _where(parallel, 0.5 * (p_i + point), through)
        bisector_direction = _normalize(difference)
        bisector = ~is_obstacle & (slots < i) & ~(parallel & same_way)
        proj_valid = is_obstacle | bisector
        proj_point = jnp.where(bisector[:, None], bisector_point, point)
        proj_direction = jnp.where(bisector[:, None], bisector_direction, direction)
        proj_point = jnp.where(proj_valid[:, None], proj_point, 0.0)
        proj_direction = jnp.where(proj_valid[:, None], proj_direction, 0.0)
        end = jnp.where(violated, jnp.maximum(i, num_obstacle_lines), 0)
        opt = _perp_left(d_i)
        candidate, fail = _linear_program2(proj_point, proj_direction, proj_valid, end, radius, opt, True)
        # a failure here is float round-off (the current result is feasible by construction):
        # RVO2 then keeps the current result
        result = jnp.where(violated & (fail >= end), candidate, result)
        distance = jnp.where(violated, _det(d_i, p_i - result), distance)
        return i + 1, result, distance

    def cond(carry):
        return carry[0] < count

    zero = jnp.zeros((), result.dtype)
    _, result, _ = lax.while_loop(cond, body, (begin, result, zero))
    return result


# ---------------------------------------------------------------------------------------------
# ORCA lines of one agent


def _agent_neighbors(agent, positions, agent_mask, neighbor_dist, max_neighbors: int):
    """Indices (K,) of the nearest eligible agents (valid first) and their count."""
    n = positions.shape[0]
    offset = positions[agent] - positions
    dist_sq = _dot(offset, offset)
    eligible = agent_mask & (jnp.arange(n) != agent) & (dist_sq < neighbor_dist * neighbor_dist)
    order = jnp.argsort(jnp.where(eligible, dist_sq, jnp.inf), stable=True)
    slots = min(max_neighbors, n - 1) if n > 1 else 0
    count = jnp.minimum(jnp.sum(eligible), slots).astype(jnp.int32)
    return order[:slots], count


def _agent_lines(agent, neighbors, positions, velocities, params: ORCAParams):
    """ORCA lines (K, 2) point, direction against the agents ``neighbors`` (reciprocal: half of u)."""
    position, velocity = positions[agent], velocities[agent]
    relative_position = positions[neighbors] - position
    relative_velocity = velocity - velocities[neighbors]
    dist_sq = _dot(relative_position, relative_position)
    combined_radius = params.radius[agent] + params.radius[neighbors]
    combined_radius_sq = combined_radius * combined_radius
    inv_time_horizon = 1.0 / params.time_horizon

    # not colliding: cut-off circle or legs
    w = relative_velocity - inv_time_horizon * relative_position
    w_length_sq = _dot(w, w)
    dot_product = _dot(w, relative_position)
    on_cutoff = (dot_product < 0.0) & (dot_product * dot_product > combined_radius_sq * w_length_sq)
    w_length = jnp.sqrt(w_length_sq)
    unit_w = _divide(w, w_length)
    cutoff_direction = _perp_right(unit_w)
    cutoff_u = _scale(combined_radius * inv_time_horizon - w_length, unit_w)

    colliding = ~(dist_sq > combined_radius_sq)
    leg = jnp.sqrt(jnp.where(colliding, 0.0, dist_sq - combined_radius_sq))
    px, py = relative_position[:, 0], relative_position[:, 1]
    left_leg = _divide(jnp.stack([px * leg - py * combined_radius, px * combined_radius + py * leg], -1), dist_sq)
    right_leg = -_divide(jnp.stack([px * leg + py * combined_radius, -px * combined_radius + py * leg], -1), dist_sq)
    leg_direction = _where(_det(relative_position, w) > 0.0, left_leg, right_leg)
    leg_u = _scale(_dot(relative_velocity, leg_direction), leg_direction) - relative_velocity

    # colliding: cut-off circle of the time step
    inv_time_step = 1.0 / params.time_step
    w_step = relative_velocity - inv_time_step * relative_position
    w_step_length = jnp.sqrt(_dot(w_step, w_step))
    unit_w_step = _divide(w_step, w_step_length)
    step_direction = _perp_right(unit_w_step)
    step_u = _scale(combined_radius * inv_time_step - w_step_length, unit_w_step)

    direction = _where(colliding, step_direction, _where(on_cutoff, cutoff_direction, leg_direction))
    u = _where(colliding, step_u, _where(on_cutoff, cutoff_u, leg_u))
    return velocity + 0.5 * u, direction


def _obstacle_order(position, obstacles: Obstacles, range_sq):
    """Edges an agent at ``position`` takes as obstacle neighbours, in RVO2's order.

    Returns (order (E,), count): order[:count] are the neighbour edges, nearest first, equal
    distances in the in-order position of RVO2's BSP-tree query.
    """
    p1 = obstacles.point
    p2 = obstacles.point[obstacles.next]
    edge = p2 - p1
    edge_sq = _dot(edge, edge)
    edge_sq_safe = jnp.where(obstacles.mask, edge_sq, 1.0)
    left_of_line = _det(p1 - position, edge)
    line_ok = left_of_line * left_of_line / edge_sq_safe < range_sq
    near_left = left_of_line >= 0.0
    # far[a, n]: n lies in the subtree of a the query visits second (only if a's line is in range)
    far = jnp.where(near_left[:, None], obstacles.in_right, obstacles.in_left)
    reached = jnp.all(~far | line_ok[:, None], axis=0)
    near_size = jnp.where(near_left, obstacles.left_size, obstacles.right_size)
    rank = near_size + jnp.sum(jnp.where(far, near_size[:, None] + 1, 0), axis=0)
    r = _dot(position - p1, edge) / edge_sq_safe
    closest = p1 + _scale(r, edge)
    dist_sq = jnp.where(
        r < 0.0,
        _dot(position - p1, position - p1),
        jnp.where(r > 1.0, _dot(position - p2, position - p2), _dot(position - closest, position - closest)),
    )
    eligible = obstacles.mask & reached & line_ok & (left_of_line < 0.0) & (dist_sq < range_sq)
    order = jnp.lexsort((rank, jnp.where(eligible, dist_sq, jnp.inf)))
    return order, jnp.sum(eligible).astype(jnp.int32)


def _obstacle_line(edge, position, velocity, radius, inv_time_horizon_obst, obstacles, line_point, line_direction, count):
    """RVO2's obstacle ORCA line for edge ``edge`` given the lines built so far.

    Returns (add, point (2,), direction (2,)).
    """
    slots = jnp.arange(line_point.shape[0])
    o1 = edge
    o2 = obstacles.next[edge]
    point1, point2 = obstacles.point[o1], obstacles.point[o2]
    relative1 = point1 - position
    relative2 = point2 - position
    scaled_radius = inv_time_horizon_obst * radius

    covered_1 = _det(inv_time_horizon_obst * relative1 - line_point, line_direction) - scaled_radius >= -EPSILON
    covered_2 = _det(inv_time_horizon_obst * relative2 - line_point, line_direction) - scaled_radius >= -EPSILON
    already_covered = jnp.any((slots < count) & covered_1 & covered_2)

    dist_sq1 = _dot(relative1, relative1)
    dist_sq2 = _dot(relative2, relative2)
    radius_sq = radius * radius
    obstacle_vector = point2 - point1
    s = _dot(-relative1, obstacle_vector) / _dot(obstacle_vector, obstacle_vector)
    off_line = -relative1 - s * obstacle_vector
    dist_sq_line = _dot(off_line, off_line)
    convex1, convex2 = obstacles.convex[o1], obstacles.convex[o2]
    zero = jnp.zeros(2, position.dtype)

    # collisions (RVO2 tests them in this order; each one ends the edge)
    hit_left = (s < 0.0) & (dist_sq1 <= radius_sq)
    hit_right = ~hit_left & (s > 1.0) & (dist_sq2 <= radius_sq)
    hit_segment = ~hit_left & ~hit_right & (s >= 0.0) & (s <= 1.0) & (dist_sq_line <= radius_sq)
    add_left = hit_left & convex1
    add_right = hit_right & convex2 & (_det(relative2, obstacles.direction[o2]) >= 0.0)
    collision_direction = jnp.where(
        hit_left,
        _normalize(_perp_left(relative1)),
        jnp.where(hit_right, _normalize(_perp_left(relative2)), -obstacles.direction[o1]),
    )
    collided = hit_left | hit_right | hit_segment
    collision_add = add_left | add_right | hit_segment

    # no collision: legs
    oblique_left = (s < 0.0) & (dist_sq_line <= radius_sq)
    oblique_right = ~oblique_left & (s > 1.0) & (dist_sq_line <= radius_sq)
    ignored = (oblique_left & ~convex1) | (oblique_right & ~convex2)
    leg1 = jnp.sqrt(jnp.maximum(dist_sq1 - radius_sq, 0.0))
    leg2 = jnp.sqrt(jnp.maximum(dist_sq2 - radius_sq, 0.0))

    def left_leg_of(rel, leg, dist_sq):
        return _divide(jnp.stack([rel[0] * leg - rel[1] * radius, rel[0] * radius + rel[1] * leg]), dist_sq)

    def right_leg_of(rel, leg, dist_sq):
        return _divide(jnp.stack([rel[0] * leg + rel[1] * radius, -rel[0] * radius + rel[1] * leg]), dist_sq)

    usual_left = jnp.where(convex1, left_leg_of(relative1, leg1, dist_sq1), -obstacles.direction[o1])
    usual_right = jnp.where(convex2, right_leg_of(relative2, leg2, dist_sq2), obstacles.direction[o1])
    left_leg = jnp.where(
        oblique_left,
        left_leg_of(relative1, leg1, dist_sq1),
        jnp.where(oblique_right, left_leg_of(relative2, leg2, dist_sq2), usual_left),
    )
    right_leg = jnp.where(
        oblique_left,
        right_leg_of(relative1, leg1, dist_sq1),
        jnp.where(oblique_right, right_leg_of(relative2, leg2, dist_sq2), usual_right),
    )
    # obliquely viewed, one vertex defines both legs
    v1 = jnp.where(oblique_right, o2, o1)
    v2 = jnp.where(oblique_left, o1, o2)
    same_vertex = v1 == v2

    # legs pointing into the neighbouring edge are replaced by it ("foreign" legs)
    left_neighbor_direction = obstacles.direction[obstacles.previous[v1]]
    left_foreign = obstacles.convex[v1] & (_det(left_leg, -left_neighbor_direction) >= 0.0)
    left_leg = jnp.where(left_foreign, -left_neighbor_direction, left_leg)
    right_foreign = obstacles.convex[v2] & (_det(right_leg, obstacles.direction[v2]) <= 0.0)
    right_leg = jnp.where(right_foreign, obstacles.direction[v2], right_leg)

    left_cutoff = inv_time_horizon_obst * (obstacles.point[v1] - position)
    right_cutoff = inv_time_horizon_obst * (obstacles.point[v2] - position)
    cutoff_vector = right_cutoff - left_cutoff
    cutoff_sq = _dot(cutoff_vector, cutoff_vector)
    t = jnp.where(same_vertex, 0.5, _dot(velocity - left_cutoff, cutoff_vector) / jnp.where(same_vertex, 1.0, cutoff_sq))
    t_left = _dot(velocity - left_cutoff, left_leg)
    t_right = _dot(velocity - right_cutoff, right_leg)

    on_left_circle = ((t < 0.0) & (t_left < 0.0)) | (same_vertex & (t_left < 0.0) & (t_right < 0.0))
    on_right_circle = ~on_left_circle & (t > 1.0) & (t_right < 0.0)
    circle_centre = jnp.where(on_left_circle, left_cutoff, right_cutoff)
    unit_w = _normalize(velocity - circle_centre)
    circle_direction = _perp_right(unit_w)
    circle_point = circle_centre + scaled_radius * unit_w

    inf = jnp.asarray(jnp.inf, position.dtype)
    to_cutoff = velocity - (left_cutoff + t * cutoff_vector)
    to_left = velocity - (left_cutoff + t_left * left_leg)
    to_right = velocity - (right_cutoff + t_right * right_leg)
    dist_sq_cutoff = jnp.where((t < 0.0) | (t > 1.0) | same_vertex, inf, _dot(to_cutoff, to_cutoff))
    dist_sq_left = jnp.where(t_left < 0.0, inf, _dot(to_left, to_left))
    dist_sq_right = jnp.where(t_right < 0.0, inf, _dot(to_right, to_right))
    on_cutoff_line = (dist_sq_cutoff <= dist_sq_left) & (dist_sq_cutoff <= dist_sq_right)
    on_left_leg = ~on_cutoff_line & (dist_sq_left <= dist_sq_right)
    on_right_leg = ~on_cutoff_line & ~on_left_leg
    projected_direction = jnp.where(
        on_cutoff_line, -obstacles.direction[v1], jnp.where(on_left_leg, left_leg, -right_leg)
    )
    projected_base = jnp.where(on_right_leg, right_cutoff, left_cutoff)
    projected_point = projected_base + scaled_radius * _perp_left(projected_direction)
    projected_add = ~(on_left_leg & left_foreign) & ~(on_right_leg & right_foreign)

    on_circle = on_left_circle | on_right_circle
    leg_direction = jnp.where(on_circle, circle_direction, projected_direction)
    leg_point = jnp.where(on_circle, circle_point, projected_point)
    leg_add = ~ignored & (on_circle | projected_add)

    add = ~already_covered & jnp.where(collided, collision_add, leg_add)
    point = jnp.where(collided, zero, leg_point)
    direction = jnp.where(collided, collision_direction, leg_direction)
    return add, point, direction


def _lines_of_agent(
    agent, positions, velocities, agent_mask, obstacles: Obstacles | None, params: ORCAParams, max_neighbors: int
):
    """All ORCA lines of agent ``agent`` (obstacle lines first), plus neighbour counts.

    ``obstacles`` None: no obstacles, and their code is not traced (it is most of the compile
    time of an agent-only step); the lines then have no obstacle slots.
    """
    dtype = positions.dtype
    position, velocity = positions[agent], velocities[agent]
    radius, max_speed = params.radius[agent], params.max_speed[agent]
    neighbors, num_agent_neighbors = _agent_neighbors(agent, positions, agent_mask, params.neighbor_dist, max_neighbors)

    if obstacles is None:
        capacity = 0 if neighbors.shape[0] else 1  # at least one (empty) line slot
        obstacle_point = obstacle_direction = jnp.zeros((capacity, 2), dtype)
        num_obstacle_lines = num_obstacle_neighbors = jnp.asarray(0, jnp.int32)
    else:
        capacity = obstacles.point.shape[0]
        obstacle_range = params.time_horizon_obst * max_speed + radius
        order, num_obstacle_neighbors = _obstacle_order(position, obstacles, obstacle_range * obstacle_range)
        inv_time_horizon_obst = 1.0 / params.time_horizon_obst

        def obstacle_body(m, carry):
            line_point, line_direction, count = carry
            add, point, direction = _obstacle_line(
                order[m], position, velocity, radius, inv_time_horizon_obst, obstacles, line_point, line_direction,
                count,
            )
            slot = jnp.minimum(count, capacity - 1)
            line_point = line_point.at[slot].set(jnp.where(add, point, line_point[slot]))
            line_direction = line_direction.at[slot].set(jnp.where(add, direction, line_direction[slot]))
            return line_point, line_direction, count + add.astype(jnp.int32)

        empty = jnp.zeros((capacity, 2), dtype)
        obstacle_point, obstacle_direction, num_obstacle_lines = lax.fori_loop(
            0, num_obstacle_neighbors, obstacle_body, (empty, empty, jnp.asarray(0, jnp.int32))
        )

    agent_point, agent_direction = _agent_lines(agent, neighbors, positions, velocities, params)

    # compact: obstacle lines in [0, n_obst), then the agent lines
    index = jnp.arange(capacity + neighbors.shape[0])
    is_obstacle_line = index < num_obstacle_lines
    keep = is_obstacle_line | (index - num_obstacle_lines < num_agent_neighbors)
    source = jnp.clip(jnp.where(is_obstacle_line, index, capacity + index - num_obstacle_lines), 0, index.shape[0] - 1)
    point = jnp.concatenate([obstacle_point, agent_point])[source]
    direction = jnp.concatenate([obstacle_direction, agent_direction])[source]
    keep = keep[:, None]
    lines = ORCALines(
        point=jnp.where(keep, point, 0.0),
        direction=jnp.where(keep, direction, 0.0),
        count=num_obstacle_lines + num_agent_neighbors,
        num_obstacle_lines=num_obstacle_lines,
    )
    return lines, num_agent_neighbors, num_obstacle_neighbors


def _solve(lines: ORCALines, pref_velocity, max_speed, rvo2_bisectors: bool):
    """linearProgram2, and linearProgram3 if it fails: (velocity (2,), fail line, used_lp3)."""
    valid = jnp.arange(lines.point.shape[0]) < lines.count
    result, fail = _linear_program2(lines.point, lines.direction, valid, lines.count, max_speed, pref_velocity, False)
    used_lp3 = fail < lines.count
    result = _linear_program3(
        lines.point, lines.direction, lines.count, lines.num_obstacle_lines, fail, max_speed, result, rvo2_bisectors
    )
    return result, fail, used_lp3


# ---------------------------------------------------------------------------------------------
# public API


# Jitted at the API (static: the integer and flag arguments), so that a per-step call from
# Python costs one dispatch after the first call per shape and dtype.
@functools.partial(jax.jit, static_argnames=("max_neighbors", "rvo2_bisectors"))
def orca_step(
    positions: Array,
    velocities: Array,
    pref_velocities: Array,
    obstacles: Obstacles | None,
    params: ORCAParams,
    max_neighbors: int,
    agent_mask: Array | None = None,
    *,
    rvo2_bisectors: bool = False,
) -> ORCAResult:
    """One RVO2 step for n agents: lines, new velocities, diagnostics (see :class:`ORCAResult`).

    positions [m], velocities, pref_velocities [m/s], each (n, 2); ``obstacles`` from
    :func:`process_obstacles` (or :func:`no_obstacles`; None: no obstacles, not traced, and the lines
    have min(max_neighbors, n - 1) slots, at least one); ``params`` from :func:`make_params`;
    ``max_neighbors`` (static int); ``agent_mask`` (n,) bool: agents that exist (others are
    nobody's neighbour; their own result is computed but meaningless). Computed in the dtype of
    ``positions``. ``rvo2_bisectors`` (static): how linearProgram3 places its bisector lines
    (see :func:`_linear_program3`): False (default) by their point nearest the origin (the
    same lines, without RVO2's cancellation: velocities within ~1e-5 m/s (float32) / 1e-14
    m/s (float64) of the algorithm's exact result, and in the speed disc to rounding); True
    through the crossing point of their two lines, as RVO2 does (RVO2's float arithmetic, bit
    for bit in float32 without FMA contraction, and its error with it).
    """
    positions = jnp.asarray(positions)
    dtype = positions.dtype if jnp.issubdtype(positions.dtype, jnp.floating) else jnp.float32
    positions = positions.astype(dtype)
    velocities = jnp.asarray(velocities, dtype)
    pref_velocities = jnp.asarray(pref_velocities, dtype)
    n = positions.shape[0]
    if positions.ndim != 2 or positions.shape[1] != 2:
        raise ValueError(f"positions: shape {positions.shape} is not (n, 2)")
    if velocities.shape != positions.shape or pref_velocities.shape != positions.shape:
        raise ValueError(
            f"velocities {velocities.shape} / pref_velocities {pref_velocities.shape}: must match positions {positions.shape}"
        )
    if int(max_neighbors) < 0:
        raise ValueError(f"max_neighbors: {max_neighbors} is not >= 0")
    params = jax.tree.map(lambda x: jnp.asarray(x, dtype), params)
    params = params._replace(
        radius=jnp.broadcast_to(params.radius, (n,)), max_speed=jnp.broadcast_to(params.max_speed, (n,))
    )
    if obstacles is not None:
        obstacles = obstacles._replace(
            point=jnp.asarray(obstacles.point, dtype), direction=jnp.asarray(obstacles.direction, dtype)
        )
    agent_mask = jnp.ones((n,), bool) if agent_mask is None else jnp.asarray(agent_mask, bool)
    bisectors = bool(rvo2_bisectors)

    def one(agent):
        lines, num_agents, num_obstacles = _lines_of_agent(
            agent, positions, velocities, agent_mask, obstacles, params, int(max_neighbors)
        )
        velocity, fail, used_lp3 = _solve(lines, pref_velocities[agent], params.max_speed[agent], bisectors)
        return velocity, lines, fail, used_lp3, num_agents, num_obstacles

    velocity, lines, fail, used_lp3, num_agents, num_obstacles = jax.vmap(one)(jnp.arange(n))
    return ORCAResult(velocity, lines, fail, used_lp3, num_agents, num_obstacles)


@functools.partial(jax.jit, static_argnames=("max_neighbors", "rvo2_bisectors"))
def step_velocities(
    positions: Array,
    velocities: Array,
    pref_velocities: Array,
    *,
    radius,
    neighbor_dist,
    max_neighbors: int,
    time_horizon,
    max_speed,
    time_step,
    agent_mask: Array | None = None,
    rvo2_bisectors: bool = False,
) -> Array:
    """RVO2's new velocities (n, 2) [m/s] for agents without obstacles (jitted).

    positions [m], velocities and pref_velocities [m/s], each (n, 2); radius [m] and max_speed
    [m/s] scalars or (n,); neighbor_dist [m]; max_neighbors (static int); time_horizon and
    time_step [s]; agent_mask (n,) bool, optional: agents that exist (to pad crowds of varying
    size to one shape; rows of absent agents are meaningless); rvo2_bisectors (static): see
    :func:`orca_step`. Computed in the input dtype (float64 accepted when x64 is enabled).
    """
    return step_velocities_with_obstacles(
        positions, velocities, pref_velocities, None, radius=radius, neighbor_dist=neighbor_dist,
        max_neighbors=max_neighbors, time_horizon=time_horizon, time_horizon_obst=time_horizon, max_speed=max_speed,
        time_step=time_step, agent_mask=agent_mask, rvo2_bisectors=rvo2_bisectors,
    )


@functools.partial(jax.jit, static_argnames=("max_neighbors", "rvo2_bisectors"))
def step_velocities_with_obstacles(
    positions: Array,
    velocities: Array,
    pref_velocities: Array,
    obstacles: Obstacles | None,
    *,
    radius,
    neighbor_dist,
    max_neighbors: int,
    time_horizon,
    time_horizon_obst,
    max_speed,
    time_step,
    agent_mask: Array | None = None,
    rvo2_bisectors: bool = False,
) -> Array:
    """:func:`step_velocities` with RVO2 polygon obstacles (from :func:`process_obstacles`; None:
    none); time_horizon_obst [s] is the obstacles' horizon. Jitted."""
    positions = jnp.asarray(positions)
    dtype = positions.dtype if jnp.issubdtype(positions.dtype, jnp.floating) else jnp.float32
    params = make_params(
        positions.shape[0],
        radius=radius,
        max_speed=max_speed,
        neighbor_dist=neighbor_dist,
        time_horizon=time_horizon,
        time_step=time_step,
        time_horizon_obst=time_horizon_obst,
        dtype=dtype,
    )
    return orca_step(
        positions, velocities, pref_velocities, obstacles, params, max_neighbors, agent_mask,
        rvo2_bisectors=rvo2_bisectors,
    ).velocity


# ---------------------------------------------------------------------------------------------
# ORCA in the simulator: preferred velocity, command for k robots, force


@jax.jit
def preferred_velocity(position: Array, goal: Array, preferred_speed, taper_distance, time_step) -> Array:
    """Preferred velocity (2,) [m/s] toward ``goal`` (planar x, y of (2,) or (3,) inputs).

    Speed min(preferred_speed * min(1, d / taper_distance), d / time_step) with d the distance
    to the goal: the project's goal-velocity reference (``lpjax.dynamics.nominal.goal_velocity_reference``,
    the same one LivePoint's nominal controller tracks), never overshooting the goal within one
    ORCA step (the RVO2 examples' cap). ``taper_distance`` <= 0 disables the taper.
    """
    offset = goal[:2] - position[:2]
    distance_sq = _dot(offset, offset)
    distance = jnp.sqrt(distance_sq)
    safe = jnp.where(distance > 0, distance, 1.0)
    taper = jnp.where(taper_distance > 0, jnp.minimum(1.0, distance / jnp.where(taper_distance > 0, taper_distance, 1.0)), 1.0)
    speed = jnp.minimum(preferred_speed * taper, distance / time_step)
    return jnp.where(distance > 0, offset * (speed / safe), jnp.zeros_like(offset))


@functools.partial(jax.jit, static_argnames=("max_neighbors", "rvo2_bisectors"))
def orca_velocity_command(
    positions: Array,
    velocities: Array,
    goals: Array,
    present: Array,
    obstacles: Obstacles,
    params: ORCAParams,
    preferred_speed,
    taper_distance,
    max_neighbors: int = 10,
    *,
    rvo2_bisectors: bool = False,
) -> ORCAResult:
    """ORCA velocity commands for the k robots of one run (an :class:`ORCAResult`; use ``.velocity``).

    positions, velocities, goals (k, 3) or (k, 2) [m, m/s]: only x, y enter (the motion is
    planar); present (k,) bool: robots still flying (arrived robots are frozen and are nobody's
    neighbour, as they leave the others' point clouds in the rollout). ``obstacles``: the
    scenario's static spheres as RVO2 polygon obstacles, i.e.
    ``process_obstacles(disc_polygons(centers, radii, sides))`` built once per scenario.
    Each robot's velocity input is its measured planar velocity (what RVO2 calls the agent's
    current velocity); its preferred velocity is :func:`preferred_velocity` with
    ``params.time_step`` (the control period). Robots not present get a zero command.
    ``rvo2_bisectors`` (static): see :func:`orca_step`; with two robots no agent has two agent
    lines, so linearProgram3 builds no bisector and the choice does not change the command.

    ORCA assumes each new velocity is reached within the step; flown through
    :func:`velocity_tracking_force` it is reached with the velocity loop's lag (m / Kd, 0.55 s
    for the nominal gains), so robots that ORCA drives to exact contact overshoot into it. Once
    a robot's centre is inside a convex polygon, RVO2 sees none of its edges (it only looks at
    edges with the agent outside). Pick the ORCA radius (a margin over the body radius) with
    that in mind, and score collisions with a stated tolerance.
    """
    dtype = jnp.asarray(positions).dtype
    xy = jnp.asarray(positions)[:, :2]
    vxy = jnp.asarray(velocities, dtype)[:, :2]
    goals_xy = jnp.asarray(goals, dtype)[:, :2]
    pref = jax.vmap(lambda p, g: preferred_velocity(p, g, preferred_speed, taper_distance, params.time_step))(
        xy, goals_xy
    )
    result = orca_step(xy, vxy, pref, obstacles, params, max_neighbors, present, rvo2_bisectors=rvo2_bisectors)
    velocity = jnp.where(present[:, None], result.velocity, 0.0)
    return result._replace(velocity=velocity)


@jax.jit
def velocity_tracking_force(
    velocity_command: Array,
    velocity: Array,
    gains: NominalGains,
    mass: Array,
    gravity: Array,
) -> Array:
    """Desired force (3,) [N] that tracks a planar velocity command with the project's nominal law.

    F = Kd (v_cmd - v) + m g e3 with v_cmd = (v_x, v_y, 0) from the (2,) command: exactly
    :func:`lpjax.dynamics.nominal.nominal_force` with the reference position at the robot (no position
    term) and no feed-forward acceleration -- the same velocity tracking LivePoint's nominal
    controller does (Kd the LQR gain, 1.685 N s/m for m = 0.92, i.e. a 1/(Kd/m) = 0.55 s time
    constant). Fly it with ``lpjax.dynamics.tracking.force_tracking``.
    """
    velocity = jnp.asarray(velocity)
    command = jnp.concatenate([jnp.asarray(velocity_command, velocity.dtype), jnp.zeros((1,), velocity.dtype)])
    position = jnp.zeros((3,), velocity.dtype)
    return nominal_force(position, velocity, position, command, jnp.zeros_like(command), gains, mass, gravity)


# ---------------------------------------------------------------------------------------------
# the paper's adapted "ORCA" (reference-code.md s7) -- not the ORCA algorithm

ADAPTED_TIME_HORIZON = 10.0
ADAPTED_OVERWRITE_SPEED = 1e-3


class AdaptedORCAResult(NamedTuple):
    """velocity (d,): the projected velocity; overwrite (): whether it replaces the robot's
    velocity state (its norm is below 1e-3); num_lines (): how many lines were active."""

    velocity: Array
    overwrite: Array
    num_lines: Array


@jax.jit
def adapted_orca_velocity(
    position: Array,
    velocity: Array,
    radius,
    other_positions: Array,
    other_radii: Array,
    other_mask: Array,
    time_horizon=ADAPTED_TIME_HORIZON,
) -> AdaptedORCAResult:
    """The paper's adapted "ORCA" for one robot (labelled so; it is not RVO2's ORCA).

    As the released code does (reference-code.md s7): a line exists only for a body j that
    already overlaps the robot (|dp| < r + r_j, dp = p_j - p), with direction
    perp(unit(dp)) = (-u_y, u_x) and point (dp + (r + r_j) unit(dp)) / tau, tau = 10; the lines
    are applied one at a time in order: if (v - point) . dir < 0 then v <- point + dir |v - point|.
    The result overwrites the robot's velocity state only when its norm is below 1e-3
    (``overwrite``). Planar x, y carry the geometry; extra components of ``velocity`` (z) are
    kept. position, velocity (2,) or (3,); other_positions (J, 2|3), other_radii (J,),
    other_mask (J,) bool. The sign of dp and of perp are this module's reading of the code's
    description (the spec gives no more).
    """
    position = jnp.asarray(position)
    velocity = jnp.asarray(velocity, position.dtype)
    others = jnp.asarray(other_positions, position.dtype)[:, :2]
    offset = others - position[:2]
    distance = jnp.sqrt(_dot(offset, offset))
    radius_sum = radius + jnp.asarray(other_radii, position.dtype)
    active = jnp.asarray(other_mask, bool) & (distance < radius_sum) & (distance > 0)
    unit = offset / jnp.where(distance > 0, distance, 1.0)[:, None]
    line_direction = _perp_left(unit)
    line_point = (offset + radius_sum[:, None] * unit) / time_horizon

    def project(planar, line):
        on, point, direction = line
        relative = planar - point
        outside = on & (_dot(relative, direction) < 0.0)
        projected = point + direction * jnp.sqrt(_dot(relative, relative))
        return jnp.where(outside, projected, planar), None

    planar, _ = lax.scan(project, velocity[:2], (active, line_point, line_direction))
    new_velocity = velocity.at[:2].set(planar)
    overwrite = jnp.sqrt(_dot(planar, planar) + jnp.sum(new_velocity[2:] ** 2)) < ADAPTED_OVERWRITE_SPEED
    return AdaptedORCAResult(new_velocity, overwrite, jnp.sum(active).astype(jnp.int32))
