"""The quadratic fit's 216 samples: min over a perceived cloud of |q + o - p|^2 for every fitting offset.

The cloud is the one :func:`lpjax.rollout.perceived_cloud` builds: the static points, then the
sampled spheres p = c + r u of the other robots (``u`` the shared unit pattern). For a query q (3,)
and the offsets o of :func:`lpjax.barrier.fit_offsets`, :func:`fit_minima` returns
m[o] = min_p sum_of_squares(p - fl(q + o)) (masked slots count as ``EMPTY_CLOUD_SQUARED_DISTANCE``),
the values :func:`lpjax.barrier.barrier_quadratic_fit` fits. ``search="direct"`` computes them as
that function does; ``"matmul"`` prunes under ``vmap`` and returns the same values bit for bit.

Pruning. With an anchor a (any point; the nearest point of q gives the fewest candidates), a
point p can be the nearest of some X = fl(q + o), |X - q| <= rho', only if
|X - p|^2 <= |X - a|^2, i.e. |q - p|^2 - |q - a|^2 <= 2 (X - q) . (p - a) <= 2 rho' |p - a|. So for
each query only blocks of cloud slots that may hold such a point are kept:

1. the shared tables (static points, sphere pattern) are put in a spatial (Morton) order once per
   batch -- the minimum does not depend on the order -- and cut into blocks of ``BLOCK`` slots,
   each with a bounding ball;
2. a lower bound of |q - p|^2 over a block comes from :func:`lpjax.nearest.screen` (the matrix
   product screen, minus its rounding bound), an upper bound of |p - a| from the block's ball; a
   block is dropped when lower - |q - a|^2 > 2 rho' upper + a rounding margin (32 eps times the
   squared scale |q| + |a| + the table's reach + rho');
3. the kept blocks (at most ``static_blocks`` and ``sphere_blocks``, taken by
   :func:`lpjax.nearest.first_blocks`) are gathered and every offset evaluated on them with the
   straightforward arithmetic (per axis: fl(q_i + o_i), the differences and squares, then
   (x^2 + y^2) + z^2 -- the same operations on the same numbers); the result is checked to be
   <= the anchor's own value (plus the anchor's rounding), which makes it exact whatever the anchor.

A query is *complete* when neither part kept more blocks than it may gather, the check holds and the
inputs are finite. Incomplete queries (a robot that reached into a wall, or close to another
robot's sphere) are redone as a compacted sub-batch (the smallest of :data:`SUBSET_FRACTIONS` of
the batch that holds them) with twice the blocks; those still incomplete (typically a query inside
another robot's sphere, where much of that sphere can be nearest to some offset) once more with
every sphere block gathered; if any is still incomplete, the whole batch takes the straightforward
evaluation (``lax.cond``), so the result never differs.
As in :mod:`lpjax.nearest`, under a second, outer ``vmap`` the conditions become selects.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from lpjax import nearest as nearest_lib
from lpjax.barrier import (
    EMPTY_CLOUD_SQUARED_DISTANCE,
    FIT_AXIS_OFFSETS,
    fit_offsets,
    squared_distances,
    sum_of_squares,
)
from lpjax.cloud import PointCloud, concatenate

SEARCHES = nearest_lib.SEARCHES

#: Slots per block of the spatially ordered tables.
BLOCK = 8
#: Blocks a query may keep (static table, spheres) on the first pass and on the second; the third
#: keeps the second's static blocks and every sphere block.
STATIC_BLOCKS, SPHERE_BLOCKS = 16, 16
SECOND_STATIC_BLOCKS, SECOND_SPHERE_BLOCKS = 32, 32
#: Sizes (fractions of the batch) of the compacted sub-batches incomplete queries are redone in:
#: with more blocks, then (still incomplete) with every sphere whole.
SUBSET_FRACTIONS = (1 / 16, 1 / 8, 1 / 4, 1 / 2, 1.0)
WHOLE_SPHERE_FRACTIONS = (1 / 8, 1 / 2, 1.0)
#: Queries evaluated at a time (bounds the intermediates' memory; with both cores busy 16 measured
#: fastest here: 2,048 doorway-reference runs, 54 s against 58 s for 8 or 32 and 65 s for 64).
ROWS_PER_SLICE = 16
#: Queries the straightforward fallback evaluates at a time (its (216, N) distances are large).
DIRECT_ROWS = 8
#: Rounding margin of the block test, in units of eps times the squared scale.
MARGIN_EPS = 32.0


def _cloud(static_points, static_mask, unit, centers, radius, sphere_mask) -> PointCloud:
    """The cloud as :func:`lpjax.rollout.perceived_cloud` builds it: the static points, then the spheres."""
    spheres = centers[:, None, :] + radius * unit[None]
    sphere_slots = jnp.repeat(sphere_mask, unit.shape[0], total_repeat_length=centers.shape[0] * unit.shape[0])
    return concatenate(PointCloud(static_points, static_mask), PointCloud(spheres.reshape(-1, 3), sphere_slots))


def _direct(query, anchor, static_points, static_mask, unit, centers, radius, sphere_mask) -> Array:
    """The straightforward minima (216,): every offset against every slot."""
    del anchor
    cloud = _cloud(static_points, static_mask, unit, centers, radius, sphere_mask)
    offsets = jnp.asarray(fit_offsets(), query.dtype)
    return jax.vmap(lambda x: jnp.min(squared_distances(x, cloud)))(query + offsets)


def _spread_bits(x: Array) -> Array:
    """Spread the low 10 bits of x (uint32) to every third bit (Morton interleaving)."""
    x = (x | (x << 16)) & 0x030000FF
    x = (x | (x << 8)) & 0x0300F00F
    x = (x | (x << 4)) & 0x030C30C3
    return (x | (x << 2)) & 0x09249249


def spatial_order(points: Array, mask: Array) -> Array:
    """A permutation (N,) that puts nearby valid points next to each other (Morton order on a
    1024^3 grid over their bounding box; masked and non-finite slots last)."""
    finite = mask & jnp.all(jnp.isfinite(points), axis=-1)
    low = jnp.min(jnp.where(finite[:, None], points, jnp.inf), axis=0)
    high = jnp.max(jnp.where(finite[:, None], points, -jnp.inf), axis=0)
    low = jnp.where(jnp.isfinite(low), low, 0.0)
    extent = jnp.max(jnp.where(jnp.isfinite(high - low), high - low, 0.0))
    scaled = (jnp.where(finite[:, None], points, low) - low) / jnp.where(extent > 0, extent, 1.0)
    cell = jnp.clip(scaled * 1023.0, 0.0, 1023.0).astype(jnp.uint32)
    key = _spread_bits(cell[:, 0]) | (_spread_bits(cell[:, 1]) << 1) | (_spread_bits(cell[:, 2]) << 2)
    key = jnp.where(finite, key, jnp.uint32(0xFFFFFFFF))
    return jnp.argsort(key, stable=True)


def _block_balls(table: Array, slot_ok: Array, block: int) -> tuple[Array, Array]:
    """Bounding ball of each block's valid slots: centres (n, 3), radii (n,) (with a rounding margin)."""
    points = table.reshape(-1, block, 3)
    ok = slot_ok.reshape(-1, block) & jnp.all(jnp.isfinite(points), axis=-1)
    low = jnp.min(jnp.where(ok[..., None], points, jnp.inf), axis=1)
    high = jnp.max(jnp.where(ok[..., None], points, -jnp.inf), axis=1)
    centre = jnp.where(jnp.any(ok, axis=1)[:, None], 0.5 * (low + high), 0.0)
    spread = jnp.sqrt(sum_of_squares(points - centre[:, None]))
    eps = jnp.finfo(table.dtype).eps
    radius = jnp.max(jnp.where(ok, spread, 0.0), axis=1) * (1 + 8 * eps) + 8 * eps * jnp.sqrt(sum_of_squares(centre))
    return centre, radius


def _ordered(points: Array, mask: Array | None = None) -> tuple[Array, Array]:
    """``points`` (N, 3) and ``mask`` (N,) (default all valid) in :func:`spatial_order`."""
    mask = jnp.ones(points.shape[:1], bool) if mask is None else mask
    order = spatial_order(points, mask)
    return points[order], mask[order]


def _norm(x: Array) -> Array:
    return jnp.sqrt(sum_of_squares(x))


def _kept_points(query, anchor, rho, table, slot_mask, base, scale, group_mask, affine: bool, capacity: int,
                 whole_groups: int = 0):
    """One part of the cloud (``table`` in :func:`spatial_order`): the candidate points (C, K, 3) (non-candidates' slots at +inf) and
    whether each query kept no more blocks than it gathered (C,). ``whole_groups`` > 0: gather every
    block of the first ``whole_groups`` unmasked groups instead (no test)."""
    dtype = query.dtype
    eps = jnp.finfo(dtype).eps
    count = query.shape[0]
    screened = nearest_lib.screen(query, table, slot_mask, base, scale, group_mask, affine, BLOCK)
    blocks_per_group = screened.blocks_per_group
    if whole_groups:
        groups = nearest_lib.first_blocks(group_mask, whole_groups)  # (C, G')
        chosen = (groups[:, :, None] * blocks_per_group + jnp.arange(blocks_per_group)).reshape(count, -1)
        fits = jnp.sum(group_mask, axis=-1) <= whole_groups
    else:
        centre, radius = _block_balls(screened.table, screened.slot_ok, BLOCK)
        if affine:  # the pattern's balls, placed on each sphere (a rounding margin for fl(c + r u))
            reach = jnp.max(_norm(centre) + radius)
            centre = (base[:, :, None, :] + scale[:, None, None, None] * centre).reshape(count, -1, 3)
            radius = (jnp.abs(scale)[:, None, None] * radius
                      + 8 * eps * (_norm(base)[..., None] + jnp.abs(scale)[:, None, None])).reshape(count, -1)
            reach = jnp.max(_norm(base), axis=-1) + jnp.abs(scale) * reach * (1 + 8 * eps)  # >= |centre| + radius
        else:
            reach = jnp.max(_norm(centre) + radius)
            centre, radius = centre[None], radius[None]
        lower_sq = screened.block_min - nearest_lib.screen_tolerance(screened, screened.block_min)
        anchor_reach = _norm(anchor[:, None, :] - centre) + radius  # >= |p - a| over the block
        anchor_sq = sum_of_squares(query - anchor)
        # the scale of every number in the test: |q|, |a|, |centre| + radius, |p - a|, |q - p|, rho
        size = _norm(query) + _norm(anchor) + reach + rho
        margin = MARGIN_EPS * eps * size * size
        dropped = lower_sq > (anchor_sq + margin)[:, None] + 2.0 * rho[:, None] * anchor_reach
        kept = ~dropped
        total = kept.shape[1]
        chosen = (jnp.broadcast_to(jnp.arange(total), kept.shape) if capacity >= total
                  else nearest_lib.first_blocks(kept, capacity))
        fits = jnp.sum(kept, axis=-1) <= min(capacity, total)
    points, valid, _, real = nearest_lib.block_points(screened, chosen, base, scale, group_mask, affine)
    points = jnp.where((valid & real)[..., None], points, jnp.inf)
    return points.reshape(count, -1, 3), fits


def _offset_minima(query: Array, points: Array) -> Array:
    """min over candidates (C, K, 3) of sum_of_squares(p - fl(q + o)) for the 216 offsets (C, 216),
    by axis: the same operations on the same numbers as the straightforward evaluation."""
    axis = jnp.asarray(FIT_AXIS_OFFSETS, query.dtype)
    shifted = query[:, None, :] + axis[:, None]  # (C, 6, 3): fl(q_i + o_i)
    diff = points[:, None, :, :] - shifted[:, :, None, :]  # (C, 6, K, 3)
    square = diff * diff
    xy = square[:, :, None, :, 0] + square[:, None, :, :, 1]  # (C, 6, 6, K)
    total = xy[:, :, :, None, :] + square[:, None, None, :, :, 2]  # (C, 6, 6, 6, K)
    return jnp.min(total, axis=-1).reshape(query.shape[0], -1)


def _pruned_batch(query, anchor, static_points, static_mask, unit, centers, radius, sphere_mask,
                  static_blocks: int, sphere_blocks: int, whole_groups: int = 0,
                  ordered: bool = False) -> tuple[Array, Array]:
    """The pruned minima of C queries (tables shared): (minima (C, 216), complete (C,)).
    ``ordered``: the tables are already in :func:`spatial_order` (see :func:`_ordered`)."""
    if not ordered:
        (static_points, static_mask), unit = _ordered(static_points, static_mask), _ordered(unit)[0]
    dtype = query.dtype
    eps = jnp.finfo(dtype).eps
    count = query.shape[0]
    offsets = fit_offsets()
    rho0 = float(np.max(np.linalg.norm(offsets, axis=1)))
    # |fl(q + o) - q| <= rho'
    rho = jnp.asarray(rho0, dtype) * (1 + 4 * eps) + 4 * eps * (_norm(query) + rho0)
    static_points_kept, static_fits = _kept_points(
        query, anchor, rho, static_points, static_mask, jnp.zeros((count, 1, 3), dtype), jnp.ones((count,), dtype),
        jnp.ones((count, 1), bool), False, static_blocks)
    sphere_points_kept, sphere_fits = _kept_points(
        query, anchor, rho, unit, jnp.ones(unit.shape[:1], bool), centers, radius, sphere_mask, True, sphere_blocks,
        whole_groups)
    minima = _offset_minima(query, jnp.concatenate([static_points_kept, sphere_points_kept], axis=1))
    # exact whatever the anchor: every dropped slot is farther than the anchor from every offset
    anchor_value = _offset_minima(query, anchor[:, None, :])
    scale = _norm(query) + _norm(anchor) + rho
    checked = jnp.all(minima <= anchor_value + 8 * eps * (scale * scale)[:, None], axis=-1)
    has_masked = ~(jnp.all(static_mask) & jnp.all(sphere_mask, axis=-1))
    minima = jnp.where(has_masked[:, None], jnp.minimum(minima, EMPTY_CLOUD_SQUARED_DISTANCE), minima)
    finite = jnp.all(jnp.isfinite(query), axis=-1) & jnp.all(jnp.isfinite(anchor), axis=-1)
    complete = finite & checked & static_fits & sphere_fits
    return minima, complete


def _subset_sizes(count: int, fractions) -> list[int]:
    return sorted({max(1, min(count, int(np.ceil(f * count)))) for f in fractions})


def _redo(pruned, values, complete, static_blocks: int, sphere_blocks: int, whole_groups: int, sizes: list[int]):
    """Redo the incomplete rows of ``values`` (C, 216) with ``pruned(rows, ...)`` as one compacted
    sub-batch of the smallest of ``sizes`` that holds them all (none: nothing is done); returns the
    values and which rows are complete now."""
    hard = ~complete

    def redo(size):
        def branch():
            rows = jnp.nonzero(hard, size=size, fill_value=0)[0]  # filler rows redo row 0: the same values
            again, ok = pruned(rows, static_blocks, sphere_blocks, whole_groups)
            return values.at[rows].set(again), complete.at[rows].set(ok)
        return branch

    level = jnp.sum(jnp.sum(hard) > jnp.asarray([0] + sizes[:-1]))
    return jax.lax.switch(level, [lambda: (values, complete)] + [redo(size) for size in sizes])


@jax.custom_batching.custom_vmap
def _search(query, anchor, static_points, static_mask, unit, centers, radius, sphere_mask):
    return _direct(query, anchor, static_points, static_mask, unit, centers, radius, sphere_mask)


@_search.def_vmap
def _rule(axis_size, in_batched, *args):
    batched = [x if b else jnp.broadcast_to(x, (axis_size,) + jnp.shape(x)) for x, b in zip(args, in_batched)]
    direct = jax.vmap(_direct)
    if in_batched[2] or in_batched[3] or in_batched[4]:  # per-run tables: nothing shared to order and screen
        return direct(*batched), True
    query, anchor, _, _, _, centers, radius, sphere_mask = batched
    # the shared tables in spatial order, once per batch
    (static_points, static_mask), unit = _ordered(*args[2:4]), _ordered(args[4])[0]

    def pruned(rows, static_blocks, sphere_blocks, whole_groups=0):
        parts = [query, anchor, centers, radius, sphere_mask]
        if rows is not None:
            parts = [x[rows] for x in parts]
        # in slices of ROWS_PER_SLICE queries: the (rows, 216, K) intermediates stay small
        size = parts[0].shape[0]
        step = ROWS_PER_SLICE if size % ROWS_PER_SLICE == 0 else size
        sliced = [x.reshape((size // step, step) + x.shape[1:]) for x in parts]

        def one(p):
            q, a, c, r, m = p
            return _pruned_batch(q, a, static_points, static_mask, unit, c, r, m, static_blocks, sphere_blocks,
                                 whole_groups, ordered=True)

        minima, complete = jax.lax.map(one, sliced)
        return minima.reshape(size, -1), complete.reshape(size)

    values, complete = pruned(None, STATIC_BLOCKS, SPHERE_BLOCKS)
    # the undecided queries again, compacted, with more blocks; then with every sphere whole
    # (lpjax.rollout passes only the other robots' spheres). A later pass gathers a superset of
    # an earlier one's candidates, so a query decided before is decided again, with the same values
    for static_blocks, sphere_blocks, whole_groups, fractions in (
            (SECOND_STATIC_BLOCKS, SECOND_SPHERE_BLOCKS, 0, SUBSET_FRACTIONS),
            (SECOND_STATIC_BLOCKS, 0, centers.shape[1], WHOLE_SPHERE_FRACTIONS)):
        values, complete = _redo(pruned, values, complete, static_blocks, sphere_blocks, whole_groups,
                                 _subset_sizes(axis_size, fractions))
    # the straightforward evaluation a few queries at a time (its (216, N) distances are large). Only
    # the per-query operands are mapped over: the shared tables broadcast to the batch would be
    # materialized as the cond's operands on every call, taken or not (about 25 MB for 256 queries)
    shared = args[2:5]

    def fallback():
        def one(row):
            q, a, c, r, m = row
            return _direct(q, a, *shared, c, r, m)
        return jax.lax.map(one, (query, anchor, centers, radius, sphere_mask), batch_size=DIRECT_ROWS)

    return jax.lax.cond(jnp.all(complete), lambda: values, fallback), True


def fit_minima(query: Array, anchor: Array, static_points: Array, static_mask: Array, unit: Array, centers: Array,
               radius: Array, sphere_mask: Array, search: str = "matmul") -> Array:
    """min over the cloud [static points; spheres centers[s] + radius * unit] of the squared distance
    to fl(query + o) for the 216 fitting offsets o (216,) [m^2], masked slots at ``EMPTY_CLOUD_SQUARED_DISTANCE``.

    query, anchor (3,) [m]: the robot's position and a point near its nearest cloud point (any point
    gives the same result; the nearest gives the fastest); static_points (N, 3), static_mask (N,);
    unit (M, 3) the spheres' shared pattern; centers (S, 3) [m]; radius () [m]; sphere_mask (S,).
    ``search`` (static): ``"direct"`` or ``"matmul"`` (pruned under vmap; same values).
    """
    if search not in SEARCHES:
        raise ValueError(f"sim.nearest: {search!r} is not one of {SEARCHES}")
    radius = jnp.asarray(radius, query.dtype)
    args = (query, anchor, static_points, static_mask, unit, centers, radius, sphere_mask)
    if search == "direct":
        return _direct(*args)
    return _search(*args)
