"""Nearest point of a point cloud to a query: the straightforward search and a pruned one.

Both find, for a query q (3,), the valid cloud slot with the smallest |q - p|^2 (ties to the
lowest index; masked slots count as ``EMPTY_CLOUD_SQUARED_DISTANCE``, as in
:func:`lpjax.barriers.point_cloud.squared_distances`) and return the same three values bit for bit.

The clouds robots see are tables shared by every run of a batch: the static obstacles' points,
and the unit-sphere pattern that another robot's sampled sphere is made of (p = c + r u). The
pruned search uses that under ``vmap``: for a batch of C queries,

1. a *screen*: |q - p|^2 - |w|^2 = r (r |u|^2 - 2 w . u) with w = q - c for every slot, as one
   matrix product [w, r] (C S, 4) @ [-2 U^T; |u|^2] (4, M) against the shared table -- a real
   GEMM, about 10x faster here than the vmapped difference-and-norm -- and the minimum of each
   block of ``block`` consecutive slots;
2. the screen's rounding error is bounded (``SCREEN_TOLERANCE_EPS`` eps (|w| + r max|u|)^2, with
   a wide margin), so the exact minimiser and all its ties lie in blocks whose screened minimum is
   within that bound of the smallest; when there are at most ``candidates`` such blocks (almost
   always one or two), they are gathered and their exact squared distances recomputed with the
   straightforward arithmetic, and the result is the straightforward one. If any query of the batch fails that check (many
   near-equidistant points, e.g. a query at a sphere's centre, or non-finite input), the whole
   batch takes the straightforward search instead (``lax.cond``), so the result never differs.

Under a second, outer ``vmap`` (e.g. over robots in the ``simultaneous`` order) the check's
``lax.cond`` becomes a select and both branches run: correct, but no faster.

Reverse mode. The pruned search is a ``custom_vmap`` rule, which JAX cannot linearize, so a
gradient through ``"matmul"`` fails. ``"indexed"`` (the gradient mode's, :mod:`lpjax.sensitivity`)
runs the same search on its inputs under ``stop_gradient`` for the slot only, and recomputes that
slot's point and squared distance from the inputs with plain arithmetic: the same slot, a
derivative through the chosen point (the slot itself, an argmin, has none: where the nearest slot
switches the derivative jumps), values equal up to the last place.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import Array
from jax.ad_checkpoint import checkpoint_name

from lpjax.barriers.point_cloud import sum_of_squares
from lpjax.config.choices import SEARCHES  # noqa: F401 (direct, matmul and the gradient mode's indexed; declared there)

#: Squared distance of a masked slot [m^2] (the value :mod:`lpjax.barriers.point_cloud` uses).
EMPTY_CLOUD_SQUARED_DISTANCE = 1e12

#: Screen tolerance in units of eps (|w| + r max|u|)^2 + eps d2_min: the screen's rounding error
#: (a 4-term dot product plus one addition) is below 6 eps (|w| + r |u|)^2 for each of the two slots
#: compared, and the straightforward d2's below 4 eps d2, so 16 leaves a margin (a wider one only
#: costs a fallback now and then).
SCREEN_TOLERANCE_EPS = 16.0

#: Defaults of the pruned search: slots per block and candidate blocks per query.
BLOCK = 32
CANDIDATES = 2



class Nearest(NamedTuple):
    """Nearest slot: squared_distance () [m^2], index () int32 (flat, group-major), point (3,) [m]."""

    squared_distance: Array
    index: Array
    point: Array


def _points(table: Array, base: Array, scale: Array, affine: bool) -> Array:
    """Slot positions (S, M, 3): base[s] + scale * table[m] (affine) or the table itself (S = 1)."""
    if affine:
        return base[:, None, :] + scale * table[None]
    return table[None]


def _direct(query, table, slot_mask, base, scale, group_mask, affine: bool) -> Nearest:
    points = _points(table, base, scale, affine)
    diff = points - query
    d2 = sum_of_squares(diff)
    mask = group_mask[:, None] & slot_mask[None, :]
    d2 = jnp.where(mask, d2, jnp.asarray(EMPTY_CLOUD_SQUARED_DISTANCE, d2.dtype)).reshape(-1)
    index = jnp.argmin(d2)
    return Nearest(d2[index], index.astype(jnp.int32), points.reshape(-1, 3)[index])


#: Screen value of a masked or padding slot (any value >= MASKED_SCREEN / 10 means "masked").
MASKED_SCREEN = 1e30


class Screen(NamedTuple):
    """The matrix-product screen of C queries against a shared table split into blocks.

    block_min (C, G * blocks_per_group): per block, min over its slots of the screened |q - p|^2
    (masked slots and groups pushed up by ``MASKED_SCREEN``); table (padded, 3) and slot_ok
    (padded,): the table padded to whole blocks; reach, magnitude (C,): the scales of the screen's
    rounding bound (:func:`screen_tolerance`); block, blocks_per_group, slots: the layout.
    """

    block_min: Array
    table: Array
    slot_ok: Array
    reach: Array
    magnitude: Array
    block: int
    blocks_per_group: int
    slots: int


def screen(query, table, slot_mask, base, scale, group_mask, affine: bool, block: int) -> Screen:
    """Screen C queries (C, 3) against the shared ``table`` (M, 3) (see the module docstring):
    base (C, S, 3), scale (C,), group_mask (C, S) for sampled spheres (``affine``), else unused."""
    dtype = query.dtype
    count, groups, slots = query.shape[0], group_mask.shape[1], table.shape[0]
    blocks_per_group = -(-slots // block)
    padded = blocks_per_group * block
    table_padded = jnp.pad(table, ((0, padded - slots), (0, 0)))
    real_slot = jnp.arange(padded) < slots
    slot_ok = jnp.pad(slot_mask, (0, padded - slots))  # padding slots are masked
    screen_table = table_padded
    if not affine:
        # screen in coordinates centred on the table (smaller |w|: a tighter rounding bound); the
        # exact recompute uses the table itself
        centre = 0.5 * (jnp.max(jnp.where(slot_mask[:, None], table, -jnp.inf), axis=0)
                        + jnp.min(jnp.where(slot_mask[:, None], table, jnp.inf), axis=0))
        centre = jnp.where(jnp.isfinite(centre), centre, 0.0)
        screen_table = jnp.where(real_slot[:, None], table_padded - centre, 0.0)
        base = jnp.broadcast_to(centre, (count, 1, 3))
        scale = jnp.ones((count,), dtype)
    # |w - s u|^2 - |w|^2 = [-2 s w, s^2] . [u, |u|^2 + slot penalty]: one K = 4 GEMM against the
    # shared table (masked and padding slots pushed up by a large penalty), block minima, then the
    # per-row constant |w|^2 (+ a penalty for masked groups) added to the few block minima
    offset = query[:, None, :] - base  # w, (C, S, 3)
    offset_sq = jnp.sum(offset * offset, axis=-1)  # (C, S)
    big = jnp.asarray(MASKED_SCREEN, dtype)
    lhs = jnp.concatenate([-2.0 * scale[:, None, None] * offset,
                           jnp.broadcast_to((scale * scale)[:, None, None], (count, groups, 1))], axis=-1)
    rhs = jnp.concatenate([screen_table.T,
                           (jnp.sum(screen_table * screen_table, axis=-1) + jnp.where(slot_ok, 0.0, big))[None]], axis=0)
    values = lhs.reshape(count * groups, 4) @ rhs  # (C S, padded)
    block_min = jax.lax.reduce_window(values, jnp.asarray(jnp.inf, dtype), jax.lax.min, (1, block), (1, block), "VALID")
    row_offset = offset_sq + jnp.where(group_mask, 0.0, big)
    block_min = (block_min.reshape(count, groups, blocks_per_group) + row_offset[..., None]).reshape(count, -1)
    table_reach = jnp.sqrt(jnp.max(jnp.where(slot_ok, jnp.sum(screen_table * screen_table, -1), 0.0)))
    reach = jnp.sqrt(jnp.max(offset_sq, axis=-1)) + jnp.abs(scale) * table_reach
    # the straightforward d2 is to the rounded point fl(c + r u): its rounding, 2 d eps |c + r u|
    magnitude = (jnp.sqrt(jnp.max(jnp.sum(base * base, -1), axis=-1)) + jnp.abs(scale) * table_reach
                 if affine else jnp.zeros_like(reach))
    return Screen(block_min, table_padded, slot_ok, reach, magnitude, block, blocks_per_group, slots)


def screen_tolerance(screened: Screen, value: Array) -> Array:
    """Bound on |screened - straightforward| squared distance [m^2] near ``value`` (C,) or (C, n)."""
    dtype = screened.block_min.dtype
    distance = jnp.sqrt(jnp.clip(value, 0.0, EMPTY_CLOUD_SQUARED_DISTANCE))
    reach, magnitude = screened.reach, screened.magnitude
    if jnp.ndim(value) == 2:
        reach, magnitude = reach[:, None], magnitude[:, None]
    return SCREEN_TOLERANCE_EPS * jnp.finfo(dtype).eps * (reach * reach + value + 2.0 * distance * magnitude)


def first_blocks(near: Array, count: int) -> Array:
    """The ``count`` lowest block indices (C, count) where ``near`` (C, n) holds, in increasing order
    (fewer: the last one repeated; none: 0)."""
    if min(count, near.shape[1]) >= TOP_K_FROM:
        return _first_blocks_top_k(near, min(count, near.shape[1]))
    return _first_blocks_passes(near, count)


def _first_blocks_passes(near: Array, count: int) -> Array:
    """:func:`first_blocks` by ``count`` passes, each taking the next block (the straightforward way)."""
    total = near.shape[1]
    block_ids = jnp.arange(total)
    chosen, previous = [], jnp.full(near.shape[:1], -1)
    for _ in range(min(count, total)):
        pick = jnp.min(jnp.where(near & (block_ids > previous[:, None]), block_ids, total), axis=-1)
        pick = jnp.where(pick < total, pick, jnp.maximum(previous, 0))  # fewer: repeat one (harmless)
        chosen.append(pick)
        previous = pick
    return jnp.stack(chosen, axis=1)


#: From this many blocks on, :func:`first_blocks` takes them with one ``top_k`` instead of one pass each.
TOP_K_FROM = 8


def _first_blocks_top_k(near: Array, count: int) -> Array:
    """:func:`first_blocks` by one ``lax.top_k`` of -index over the ``near`` blocks (the same blocks,
    the same order, the same filling: measured 2-3x faster than ``count`` passes for 16 of 1,027)."""
    block_ids = jnp.arange(near.shape[1])
    # -index is exact in float32 for fewer than 2^24 blocks; blocks not near sort last
    key = jnp.where(near, -block_ids.astype(jnp.float32), -jnp.inf)
    values, chosen = jax.lax.top_k(key, count)  # increasing block index
    found = values > -jnp.inf
    last = jnp.take_along_axis(chosen, jnp.maximum(jnp.sum(found, axis=1) - 1, 0)[:, None], axis=1)
    return jnp.where(found, chosen, jnp.where(found[:, :1], last, 0))


def gather_rows(table: Array, index: Array) -> Array:
    """``table[index]`` for a table of points (N, 3): the same values, gathered one coordinate at a
    time (XLA's CPU gather of 3-float rows measured about 5x slower than three scalar gathers)."""
    return jnp.stack([table[:, axis][index] for axis in range(table.shape[-1])], axis=-1)


def block_points(screened: Screen, chosen: Array, base, scale, group_mask, affine: bool):
    """Slots of the ``chosen`` blocks (C, K): points (C, K, B, 3) computed as the straightforward
    search does, valid (C, K, B) (slot and group unmasked), flat index (C, K, B) and real (C, K, B)
    (not padding)."""
    block, blocks_per_group, slots = screened.block, screened.blocks_per_group, screened.slots
    group, block_in_group = chosen // blocks_per_group, chosen % blocks_per_group
    slot = block_in_group[..., None] * block + jnp.arange(block)  # (C, K, B)
    unit = gather_rows(screened.table, slot)  # (C, K, B, 3)
    rows = jnp.arange(chosen.shape[0])[:, None]
    if affine:
        points = base[rows, group][:, :, None, :] + scale[:, None, None, None] * unit
    else:
        points = unit
    valid = group_mask[rows, group][..., None] & screened.slot_ok[slot]
    flat_index = (group[..., None] * slots + slot).astype(jnp.int32)
    return points, valid, flat_index, slot < slots


def candidate_blocks(screened: Screen, candidates: int) -> tuple[Array, Array, Array]:
    """The blocks that may hold the nearest slot: every block whose minimum screens within the
    rounding bound of the best. Returns (the first ``candidates`` of them (C, K), whether there are
    at most ``candidates`` (C,), the bound best + tolerance (C,))."""
    best = jnp.min(screened.block_min, axis=-1)
    bound = best + screen_tolerance(screened, best)
    near = screened.block_min <= bound[:, None]
    return first_blocks(near, candidates), jnp.sum(near, axis=-1) <= candidates, bound


def exact_nearest(query: Array, points: Array, valid: Array, flat_index: Array, real: Array) -> Nearest:
    """The nearest of candidate slots (C, K, B) with the straightforward arithmetic: points
    (C, K, B, 3), valid (unmasked: else ``EMPTY_CLOUD_SQUARED_DISTANCE``), flat_index (ties to the
    lowest), real (not padding: else never chosen)."""
    count = query.shape[0]
    d2 = sum_of_squares(points - query[:, None, None, :])
    d2 = jnp.where(valid, d2, jnp.asarray(EMPTY_CLOUD_SQUARED_DISTANCE, d2.dtype))
    d2 = jnp.where(real, d2, jnp.inf)
    d2, flat_index, points = d2.reshape(count, -1), flat_index.reshape(count, -1), points.reshape(count, -1, 3)
    minimum = jnp.min(d2, axis=-1, keepdims=True)
    key = jnp.where(d2 == minimum, flat_index, jnp.iinfo(jnp.int32).max)
    position = jnp.argmin(key, axis=-1)
    take = lambda x: jnp.take_along_axis(x, position[:, None], axis=1)[:, 0]
    point = jnp.take_along_axis(points, position[:, None, None], axis=1)[:, 0]
    return Nearest(take(d2), take(key), point)


def _pruned_batch(query, table, slot_mask, base, scale, group_mask, affine: bool, block: int,
                  candidates: int) -> tuple[Nearest, Array]:
    """The screen-and-recompute search for C queries (table, slot_mask shared); returns (result, complete (C,))."""
    screened = screen(query, table, slot_mask, base, scale, group_mask, affine, block)
    # candidates: complete when there are at most `candidates` blocks within the bound (almost
    # always one or two) and no block outside them screens within it
    chosen, decided, bound = candidate_blocks(screened, candidates)  # (C, K)
    all_masked = ~(jnp.any(group_mask, axis=1) & jnp.any(slot_mask))
    complete = all_masked | (decided & (bound < EMPTY_CLOUD_SQUARED_DISTANCE))
    # exact squared distances of the candidates, with the straightforward arithmetic
    points, valid, flat_index, real = block_points(screened, chosen, base, scale, group_mask, affine)
    return exact_nearest(query, points, valid, flat_index, real), complete


@functools.lru_cache(maxsize=None)
def _search(affine: bool, block: int, candidates: int):
    """The custom-vmapped search for one static setting (cached: one primitive per setting)."""

    @jax.custom_batching.custom_vmap
    def search(query, table, slot_mask, base, scale, group_mask):
        return _direct(query, table, slot_mask, base, scale, group_mask, affine)

    @search.def_vmap
    def rule(axis_size, in_batched, query, table, slot_mask, base, scale, group_mask):
        def batched(x, is_batched):
            return x if is_batched else jnp.broadcast_to(x, (axis_size,) + x.shape)

        args = [batched(x, b) for x, b in zip((query, table, slot_mask, base, scale, group_mask), in_batched)]
        direct = jax.vmap(functools.partial(_direct, affine=affine))
        if in_batched[1] or in_batched[2]:  # per-run tables: nothing shared to screen against
            return direct(*args), Nearest(True, True, True)
        query, _, _, base, scale, group_mask = args
        fast, complete = _pruned_batch(query, table, slot_mask, base, scale, group_mask, affine, block, candidates)
        fallback = jax.vmap(lambda q, b, s, g: _direct(q, table, slot_mask, b, s, g, affine))
        out = jax.lax.cond(jnp.all(complete), lambda: fast, lambda: fallback(query, base, scale, group_mask))
        return out, Nearest(True, True, True)

    return search


def nearest_in_cloud(query: Array, points: Array, mask: Array, search: str = "matmul",
                     block: int = BLOCK, candidates: int = CANDIDATES) -> Nearest:
    """Nearest valid slot of the cloud ``points`` (N, 3), ``mask`` (N,) to ``query`` (3,).

    ``search`` (static): ``"direct"`` or ``"matmul"`` (pruned; equal results, faster under vmap
    when ``points`` and ``mask`` are shared by the batch). Index in [0, N); for an empty cloud
    index 0, point ``points[0]``, squared distance ``EMPTY_CLOUD_SQUARED_DISTANCE``.
    """
    _check(search)
    args = (query, points, mask, jnp.zeros((1, 3), points.dtype), jnp.ones((), points.dtype), jnp.ones((1,), bool))
    if search == "direct":
        return _direct(*args, affine=False)
    if search == "indexed":
        found = _search(False, block, candidates)(*jax.lax.stop_gradient(args))
        return _recomputed(found.index, *args, affine=False)
    return _search(False, block, candidates)(*args)


def nearest_on_spheres(query: Array, unit: Array, centers: Array, radius: Array, sphere_mask: Array,
                       search: str = "matmul", block: int = BLOCK, candidates: int = CANDIDATES) -> Nearest:
    """Nearest point of sampled spheres p[s, m] = centers[s] + radius * unit[m] to ``query`` (3,).

    unit (M, 3) the shared sample pattern; centers (S, 3) [m]; radius () [m]; sphere_mask (S,)
    drops whole spheres. Index s * M + m (the order of ``(centers[:, None] + radius * unit).reshape(-1, 3)``).
    """
    _check(search)
    args = (query, unit, jnp.ones(unit.shape[:1], bool), centers, jnp.asarray(radius, unit.dtype), sphere_mask)
    if search == "direct":
        return _direct(*args, affine=True)
    if search == "indexed":
        found = _search(True, block, candidates)(*jax.lax.stop_gradient(args))
        return _recomputed(found.index, *args, affine=True)
    return _search(True, block, candidates)(*args)


#: The name (``jax.ad_checkpoint.checkpoint_name``) of the slot ``"indexed"`` chose.
SLOT_NAME = "lpjax_nearest_slot"


def _recomputed(index, query, table, slot_mask, base, scale, group_mask, affine: bool) -> Nearest:
    """The slot ``index`` (flat, group-major, as the searches return it) with its point and squared
    distance recomputed from the inputs (``"indexed"``): reverse mode flows through the query, the
    group bases and the scale, never through the slot's choice."""
    # named, so that a checkpointed step can keep the slot instead of searching again (lpjax.sensitivity)
    index = checkpoint_name(jax.lax.stop_gradient(index), SLOT_NAME)
    slots = table.shape[0]
    group, slot = index // slots, index % slots
    point = base[group] + scale * table[slot] if affine else table[slot]
    d2 = sum_of_squares(point - query)
    d2 = jnp.where(group_mask[group] & slot_mask[slot], d2, jnp.asarray(EMPTY_CLOUD_SQUARED_DISTANCE, d2.dtype))
    return Nearest(d2, index, point)


def _check(search: str) -> None:
    if search not in SEARCHES:
        raise ValueError(f"sim.nearest: {search!r} is not one of {SEARCHES}")



#: Static spheres screened per query by :func:`nearest_on_static_spheres`.
SPHERE_CANDIDATES = 2


def _static_spheres_batch(query, points, mask, centers, radius, unit, sphere_candidates: int, block: int,
                          candidates: int) -> tuple[Nearest, Array]:
    """The search of :func:`nearest_on_static_spheres` for C queries; returns (result, complete (C,))."""
    dtype = query.dtype
    count, spheres, per_sphere = query.shape[0], centers.shape[0], unit.shape[0]
    # every stored point of sphere j lies at least |q - c_j| - r from q (up to its own rounding)
    offset = query[:, None, :] - centers[None]
    lower = jnp.sqrt(sum_of_squares(offset)) - radius  # (C, S)
    chosen_spheres = jnp.sort(jnp.argsort(lower, axis=1)[:, :sphere_candidates], axis=1)  # (C, Ks), index order
    base = centers[chosen_spheres]
    group_mask = jnp.ones(chosen_spheres.shape, bool)
    scale = jnp.broadcast_to(radius, (count,))
    screened = screen(query, unit, jnp.ones((per_sphere,), bool), base, scale, group_mask, True, block)
    chosen, decided, bound = candidate_blocks(screened, candidates)
    complete = decided & jnp.isfinite(bound)
    # the exact squared distances of the chosen blocks, to the stored points (as the straightforward search)
    _, _, local_index, real = block_points(screened, chosen, base, scale, group_mask, True)
    group, slot = local_index // per_sphere, local_index % per_sphere
    flat_index = (jnp.take_along_axis(chosen_spheres, group.reshape(count, -1), axis=1).reshape(group.shape)
                  * per_sphere + slot).astype(jnp.int32)
    flat_index = jnp.where(real, flat_index, 0)
    result = exact_nearest(query, points[flat_index], mask[flat_index], flat_index, real)
    # complete only if no other sphere can hold a point as near: its lower bound, less the stored
    # points' rounding (a few eps of |c| + r), stays above the distance found
    margin = SCREEN_TOLERANCE_EPS * jnp.finfo(dtype).eps * (jnp.sqrt(sum_of_squares(centers)) + radius)  # (S,)
    others = jnp.ones((count, spheres), bool).at[jnp.arange(count)[:, None], chosen_spheres].set(False)
    found = jnp.sqrt(result.squared_distance)
    clear = jnp.where(others, lower - margin[None] > found[:, None] * (1 + 4 * jnp.finfo(dtype).eps), True)
    complete = complete & jnp.all(clear, axis=1) & jnp.all(mask)
    return result, complete


@functools.lru_cache(maxsize=None)
def _static_search(sphere_candidates: int, block: int, candidates: int):
    """The custom-vmapped static-sphere search (cached: one primitive per setting)."""

    @jax.custom_batching.custom_vmap
    def search(query, points, mask, centers, radius, unit):
        ones = jnp.ones((1,), bool)
        return _direct(query, points, mask, jnp.zeros((1, 3), points.dtype), jnp.ones((), points.dtype), ones, False)

    @search.def_vmap
    def rule(axis_size, in_batched, query, points, mask, centers, radius, unit):
        if any(in_batched[1:]):  # per-run geometry: nothing shared to screen against
            batched = [x if b else jnp.broadcast_to(x, (axis_size,) + x.shape)
                       for x, b in zip((query, points, mask, centers, radius, unit), in_batched)]
            return jax.vmap(search)(*batched), Nearest(True, True, True)
        fast, complete = _static_spheres_batch(query, points, mask, centers, radius, unit, sphere_candidates, block,
                                               candidates)
        # otherwise the whole static table, screened (itself exact, with its own fallback)
        table_search = _search(False, block, candidates)
        fallback = lambda: jax.vmap(lambda q: table_search(q, points, mask, jnp.zeros((1, 3), points.dtype),
                                                           jnp.ones((), points.dtype), jnp.ones((1,), bool)))(query)
        out = jax.lax.cond(jnp.all(complete), lambda: fast, fallback)
        return out, Nearest(True, True, True)

    return search


def nearest_on_static_spheres(query: Array, points: Array, mask: Array, centers: Array, radius: Array, unit: Array,
                              search: str = "matmul", sphere_candidates: int = SPHERE_CANDIDATES,
                              block: int = BLOCK, candidates: int = CANDIDATES) -> Nearest:
    """:func:`nearest_in_cloud` of a static cloud made of sampled spheres of one radius: ``points``
    (S M, 3) sphere-major, the stored fl(centers[s] + radius * unit[m]); ``mask`` (S M,); centers
    (S, 3) [m]; radius () [m]; unit (M, 3) the shared pattern. The same slot, squared distance and
    point as :func:`nearest_in_cloud` on (points, mask).

    ``"matmul"`` under ``vmap`` screens only the ``sphere_candidates`` spheres with the smallest
    lower bound |q - c| - r (one shared matrix product against the unit pattern) and recomputes the
    chosen blocks' distances to the stored points; the batch takes the whole-table search
    (:func:`nearest_in_cloud`) when some query's nearest point could lie on another sphere.
    """
    _check(search)
    if search == "direct":
        return nearest_in_cloud(query, points, mask, "direct")
    args = (query, points, mask, centers, jnp.asarray(radius, points.dtype), unit)
    if search == "indexed":  # the stored points: the derivative flows through the query only
        found = _static_search(sphere_candidates, block, candidates)(*jax.lax.stop_gradient(args))
        return _recomputed(found.index, query, points, mask, jnp.zeros((1, 3), points.dtype),
                           jnp.ones((), points.dtype), jnp.ones((1,), bool), affine=False)
    return _static_search(sphere_candidates, block, candidates)(*args)
