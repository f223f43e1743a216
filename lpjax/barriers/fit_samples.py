"""The quadratic fit's 216 samples: min over a perceived cloud of |q + o - p|^2 for every fitting offset.

The cloud is the one :func:`lpjax.sensing.perception.perceived_cloud` builds: the static points, then the
sampled spheres p = c + r u of the other robots (``u`` the shared unit pattern). For a query q (3,)
and the offsets o of :func:`lpjax.barriers.point_cloud.fit_offsets`, :func:`fit_minima` returns
m[o] = min_p sum_of_squares(p - fl(q + o)) (masked slots count as ``EMPTY_CLOUD_SQUARED_DISTANCE``),
the values :func:`lpjax.barriers.point_cloud.barrier_quadratic_fit` fits. ``search="direct"`` computes them as
that function does; ``"matmul"`` prunes under ``vmap`` and returns the same values bit for bit.

Pruning. With an anchor a (any point; the nearest point of q gives the fewest candidates), a
point p can be the nearest of some X = fl(q + o), |X - q| <= rho', only if
|X - p|^2 <= |X - a|^2, i.e. |q - p|^2 - |q - a|^2 <= 2 (X - q) . (p - a) <= 2 rho' |p - a|. So for
each query only blocks of cloud slots that may hold such a point are kept:

1. the shared tables (static points, sphere pattern) are put in a spatial (Morton) order once per
   batch -- the minimum does not depend on the order -- and cut into blocks of ``BLOCK`` slots,
   each with a bounding ball;
2. a lower bound of |q - p|^2 over a block comes from :func:`lpjax.sensing.nearest.screen` (the matrix
   product screen, minus its rounding bound), an upper bound of |p - a| from the block's ball; a
   block is dropped when lower - |q - a|^2 > 2 rho' upper + a rounding margin (32 eps times the
   squared scale |q| + |a| + the table's reach + rho');
3. on a sampled sphere c + r u there is a second test, the *cap* (:func:`_cap_cos`): a point
   nearest to some X lies within beta + asin(rho' / |q - c|) of the direction of q - c, beta a
   little over the pattern's covering angle (:func:`lpjax.sensing.cloud.unit_sphere_grid_cover_cos`); a
   block whose ball lies outside the cap is dropped too. It decides queries inside another
   robot's sphere, where the anchor test keeps most of it;
4. static points made of spheres on the pattern (sphere-major, as a scenario with one obstacle
   radius keeps them) are screened as patterns placed on the 2-3 spheres with the smallest
   lower bound (the others are shown to hold no candidate), and read from the stored table;
5. the kept blocks (at most ``static_blocks`` and ``sphere_blocks``, taken by
   :func:`lpjax.sensing.nearest.first_blocks`) are gathered (on the first pass their slots are tested one
   by one, and at most ``FIRST_POINTS`` kept) and every offset evaluated on them with the
   straightforward arithmetic (per axis: fl(q_i + o_i), the differences and squares, then
   (x^2 + y^2) + z^2 -- the same operations on the same numbers); the result is checked to be
   <= the anchor's own value (plus the anchor's rounding), which makes it exact whatever the anchor.

A query is *complete* when no part kept more blocks (or slots) than it may gather, the check holds
and the inputs are finite.

Grid windows. When the pattern is the released code's (theta, phi) grid and the static points are
spheres on it (or there are none), a cap is a few grid rows and columns: every point of a sphere
nearest to some offset lies in the cap around q - c, and :func:`lpjax.sensing.cloud.unit_sphere_grid_window`
gives the grid cells that hold it (3 x 3 per cover of the grid). The *window pass* reads those
cells on the other robots' spheres and the ``STATIC_SPHERES`` nearest static ones, with no
screening, for the whole batch at once; it decides nearly every query (about 94 % of a
doorway-reference rollout's). A query near or inside another robot's sphere, whose one cap for
all offsets is wide, gets per-offset windows there (each offset's cap around X - c alone).

The passes for the undecided (:func:`_undecided_passes`: a loop over slices of
``ROWS_PER_SLICE`` undecided rows, so decided rows cost nothing; in a slice a pass runs only if
one of its rows needs it): the per-offset windows; without grid windows, the block passes: the
first (16 + 16 blocks), then those whose kept blocks fit twice as many, again with 32 + 32; then
every sphere whole (queries deep in another robot's sphere, whose cap is most of it, skip the block
passes), first with few static blocks, then with 32; then, for any row still undecided, the
straightforward evaluation of that row, so the result never differs.
As in :mod:`lpjax.sensing.nearest`, under a second, outer ``vmap`` the conditions become selects.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from lpjax.sensing import nearest as nearest_lib
from lpjax.barriers.point_cloud import (
    EMPTY_CLOUD_SQUARED_DISTANCE, FIT_AXIS_OFFSETS, fit_offsets, squared_distances, sum_of_squares,
)
from lpjax.sensing.cloud import PointCloud, concatenate, unit_sphere_grid, unit_sphere_grid_window

SEARCHES = nearest_lib.SEARCHES

#: Slots per block of the spatially ordered tables.
BLOCK = 8
#: Blocks a query may keep (static part, spheres) on the first passes and on the second (the
#: whole-sphere passes keep every sphere block, and WHOLE_STATIC_BLOCKS, then the second's, static ones).
STATIC_BLOCKS, SPHERE_BLOCKS = 16, 16
SECOND_STATIC_BLOCKS, SECOND_SPHERE_BLOCKS = 32, 32
#: Slots the first pass evaluates at the 216 offsets, of those its blocks gathered (tested one by one).
FIRST_POINTS = 48
#: Static blocks gathered with whole spheres (a query deep in another robot's sphere is seldom
#: near a wall too); those that need more get them in one more pass.
WHOLE_STATIC_BLOCKS = 8
#: Static spheres screened per query (when the static points are spheres on the shared pattern)
#: on the first pass and on the later ones.
STATIC_SPHERES, SECOND_STATIC_SPHERES = 2, 3
#: ... and on the whole-sphere passes (e.g. four walls meet at a crossing).
WHOLE_STATIC_SPHERES = 4
#: Undecided queries the later passes evaluate at a time. A slice runs a few hundred small XLA
#: operations whatever its size; the undecided are few, so small slices make few rows cost little.
ROWS_PER_SLICE = 16
#: Queries the straightforward fallback evaluates at a time (its (216, N) distances are large).
DIRECT_ROWS = 8
#: Rounding margin of the block test, in units of eps times the squared scale.
MARGIN_EPS = 32.0


def _cloud(static_points, static_mask, unit, centers, radius, sphere_mask) -> PointCloud:
    """The cloud as :func:`lpjax.sensing.perception.perceived_cloud` builds it: the static points, then the spheres."""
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


def _ordered(points: Array, mask: Array | None = None) -> tuple[Array, Array, Array]:
    """``points`` (N, 3) and ``mask`` (N,) (default all valid) in :func:`spatial_order`, and that order (N,)."""
    mask = jnp.ones(points.shape[:1], bool) if mask is None else mask
    order = spatial_order(points, mask)
    return points[order], mask[order], order


def _ordered_pattern(pattern: Array) -> tuple[Array, Array]:
    """The sphere pattern (M, 3) in :func:`spatial_order`, and that order (M,)."""
    ordered, _, order = _ordered(pattern)
    return ordered, order


def _norm(x: Array) -> Array:
    return jnp.sqrt(sum_of_squares(x))


#: Slack of the cap test in cosine units: covers |u| != 1, the normalisations and the float
#: arithmetic of the bound itself (each below 1e-6), so only the geometry decides.
CAP_SLACK = 1e-4


def _cap_half_angle(query, rho, base, scale, pattern, cover_cos):
    """cos of the cap half-angle, and the half-angle [rad] (each (C, S)), around the direction
    q - c of each sphere c + r u (u the shared ``pattern``) that holds, for every X with
    |X - q| <= rho, each point of that sphere nearest to X in the straightforward arithmetic
    (cos -1 and angle pi: no cap, the whole sphere).

    Why: let i be the pattern point nearest in direction to W = X - c, so w . u_i >= cover_cos |u_i|
    (w = W / |W|). The straightforward value v_j = fl|fl(c + r u_j) - X|^2 is within E of
    f_j = |W|^2 + r^2 |u_j|^2 - 2 r W . u_j, so a minimiser j* has f_j* <= f_i + 2 E, i.e.
    w . u_j* >= w . u_i - (2 E + r^2 (max|u|^2 - min|u|^2)) / (2 r |W|): u_j* lies within
    beta of w, and w within asin(rho / |q - c|) of the direction of q - c.
    E = 8 eps D^2 + 2 dp D + dp^2 bounds the rounding of v (8 eps |p - X|^2) and of the point itself
    (|fl(c + r u) - (c + r u)| <= dp = 4 eps (|c| + r)), with D >= |p - X|.
    """
    dtype = query.dtype
    eps = jnp.finfo(dtype).eps
    offset = query[:, None, :] - base  # (C, S, 3): q - c
    distance = _norm(offset)
    r = jnp.abs(scale)[:, None]
    length = _norm(pattern)
    unit_error = jnp.max(jnp.abs(length - 1.0))
    length_spread = jnp.max(length * length) - jnp.min(length * length)
    point_error = 4 * eps * (_norm(base) + r)
    reach = distance + rho[:, None] + (1 + unit_error) * r + point_error  # >= |p - X|
    value_error = 8 * eps * reach * reach + 2 * point_error * reach + point_error * point_error
    nearest_x = distance - rho[:, None]  # <= |X - c|
    usable = (nearest_x > 0) & (r > 0) & jnp.isfinite(distance) & (cover_cos > 0)
    slack = (2 * value_error + r * r * length_spread) / (2 * r * jnp.where(usable, nearest_x, 1.0))
    bound = (1 - unit_error) * cover_cos - slack  # <= w . u_j*
    cos_beta = jnp.clip(jnp.where(bound >= 0, bound / (1 + unit_error), bound / (1 - unit_error)), -1.0, 1.0)
    spread = jnp.arcsin(jnp.clip(rho[:, None] / jnp.where(usable, distance, 1.0), 0.0, 1.0))
    half_angle = jnp.where(usable, jnp.arccos(cos_beta) + spread, jnp.pi)
    return jnp.where(half_angle < jnp.pi, jnp.cos(half_angle), -1.0), half_angle


def _cap_cos(query, rho, base, scale, pattern, cover_cos):
    """cos of :func:`_cap_half_angle` (C, S) (-1: no cap, the whole sphere)."""
    return _cap_half_angle(query, rho, base, scale, pattern, cover_cos)[0]


def _kept_points(query, anchor, rho, table, slot_mask, base, scale, group_mask, affine: bool, capacity: int,
                 whole_groups: int = 0, cover_cos=None, stored=None):
    """One part of the cloud (``table`` in :func:`spatial_order`): the candidate points (C, K, 3)
    (non-candidates' slots at +inf), whether each query kept no more blocks than it gathered (C,),
    and how many blocks it kept (C,). ``whole_groups`` > 0: gather every block of the first
    ``whole_groups`` unmasked groups instead (no test). ``cover_cos`` (affine only): the pattern's
    :func:`lpjax.sensing.cloud.unit_sphere_grid_cover_cos`; a block must then also meet the cap test.
    ``stored`` (affine only): (points (S M, 3), order (M,), spheres (C, G)): the groups are the
    stored spheres ``spheres`` of a sphere-major table of fl(c + r unit[order^-1]) (``table`` =
    the pattern in :func:`spatial_order`, ``order`` that permutation); the candidates are then
    gathered from the stored points, as the straightforward evaluation reads them."""
    dtype = query.dtype
    eps = jnp.finfo(dtype).eps
    count = query.shape[0]
    screened = nearest_lib.screen(query, table, slot_mask, base, scale, group_mask, affine, BLOCK)
    blocks_per_group = screened.blocks_per_group
    if whole_groups:
        groups = nearest_lib.first_blocks(group_mask, whole_groups)  # (C, G')
        chosen = (groups[:, :, None] * blocks_per_group + jnp.arange(blocks_per_group)).reshape(count, -1)
        kept_count = jnp.sum(group_mask, axis=-1) * blocks_per_group
        fits = jnp.sum(group_mask, axis=-1) <= whole_groups
    else:
        centre, radius = _block_balls(screened.table, screened.slot_ok, BLOCK)
        outside_cap = False
        if affine and cover_cos is not None:
            # a block can hold a point within the cap only if m . w + R >= cos(half-angle), m and R
            # its ball (pattern units), w the unit direction of q - c
            cap = _cap_cos(query, rho, base, scale, table, cover_cos)  # (C, S)
            offset = query[:, None, :] - base
            direction = offset / jnp.maximum(_norm(offset), jnp.finfo(dtype).tiny)[..., None]
            reach_cos = jnp.einsum("csk,bk->csb", direction, centre) + radius  # (C, S, blocks_per_group)
            outside_cap = (reach_cos + CAP_SLACK < cap[..., None] - CAP_SLACK).reshape(count, -1)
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
        kept = ~(dropped | outside_cap)
        total = kept.shape[1]
        chosen = (jnp.broadcast_to(jnp.arange(total), kept.shape) if capacity >= total
                  else nearest_lib.first_blocks(kept, capacity))
        kept_count = jnp.sum(kept, axis=-1)
        fits = kept_count <= min(capacity, total)
    points, valid, flat_index, real = nearest_lib.block_points(screened, chosen, base, scale, group_mask, affine)
    if stored is not None:
        stored_points, order, spheres = stored
        slots = screened.slots
        group = jnp.minimum(flat_index // slots, spheres.shape[1] - 1)  # (padding slots are not real)
        slot = order[jnp.where(real, flat_index % slots, 0)]
        sphere = jnp.take_along_axis(spheres, group.reshape(count, -1), axis=1).reshape(group.shape)
        points = nearest_lib.gather_rows(stored_points, sphere * slots + slot)
    points = jnp.where((valid & real)[..., None], points, jnp.inf)
    return points.reshape(count, -1, 3), fits, kept_count


def _point_candidates(query, anchor, rho, points, capacity: int):
    """The block test slot by slot: of the gathered slots (C, K, 3) (+inf: none), the first
    ``capacity`` (C, capacity, 3) that may be nearest to some X with |X - q| <= rho
    (|q - p|^2 - |q - a|^2 <= 2 rho |p - a| + the rounding margin), and whether there were no more (C,)."""
    eps = jnp.finfo(query.dtype).eps
    finite = jnp.all(jnp.isfinite(points), axis=-1)
    safe = jnp.where(finite[..., None], points, 0.0)
    to_query = sum_of_squares(safe - query[:, None, :])
    to_anchor = _norm(safe - anchor[:, None, :])
    size = (_norm(query) + _norm(anchor) + rho)[:, None] + _norm(safe)
    margin = MARGIN_EPS * eps * size * size
    candidate = finite & (to_query - sum_of_squares(query - anchor)[:, None]
                          <= margin + 2.0 * rho[:, None] * to_anchor * (1 + 8 * eps))
    chosen = nearest_lib.first_blocks(candidate, capacity)  # (C, capacity), the last repeated
    picked = jnp.stack([jnp.take_along_axis(points[..., axis], chosen, axis=1) for axis in range(3)], axis=-1)
    any_candidate = jnp.any(candidate, axis=-1)
    picked = jnp.where(any_candidate[:, None, None], picked, jnp.inf)
    return picked, jnp.sum(candidate, axis=-1) <= capacity


def _relevant_spheres(query, anchor, rho, centers, radius) -> tuple[Array, Array]:
    """Which sampled spheres may hold a candidate (C, S), and a lower bound of |q - p| over each
    (C, S). centers (S, 3) or (C, S, 3) [m], radius () or (C,) [m]. A sphere holds none when for
    each of its points |q - p|^2 - |q - a|^2 > 2 rho' |p - a| (the block test, with
    |q - p| >= ||q - c| - r| and |p - a| <= |a - c| + r, less the points' rounding)."""
    dtype = query.dtype
    eps = jnp.finfo(dtype).eps
    centers = jnp.broadcast_to(centers, query.shape[:1] + centers.shape[-2:])
    radius = jnp.abs(jnp.broadcast_to(radius, query.shape[:1]))[:, None]
    point_error = 4 * eps * (_norm(centers) + radius)  # (C, S)
    distance = _norm(query[:, None, :] - centers)
    lower = jnp.maximum(jnp.abs(distance - radius) - point_error, 0.0)
    upper = _norm(anchor[:, None, :] - centers) + radius + point_error
    anchor_sq = sum_of_squares(query - anchor)
    size = _norm(query) + _norm(anchor) + jnp.max(_norm(centers) + radius, axis=1) + rho
    margin = MARGIN_EPS * eps * size * size
    irrelevant = lower * lower > (anchor_sq + margin)[:, None] + 2.0 * rho[:, None] * upper
    return ~irrelevant | ~jnp.isfinite(distance), jnp.where(jnp.isfinite(lower), lower, -1.0)


def _static_spheres(query, anchor, rho, centers, radius, spheres: int):
    """The ``spheres`` static spheres (C, spheres) with the smallest lower bound of |q - p| (index
    order), and whether every other one provably holds no candidate (C,) (:func:`_relevant_spheres`)."""
    relevant, lower = _relevant_spheres(query, anchor, rho, centers, radius)
    take = min(spheres, centers.shape[0])
    _, chosen = jax.lax.top_k(-lower, take)
    chosen = jnp.sort(chosen, axis=1)
    is_chosen = jnp.zeros(lower.shape, bool).at[jnp.arange(lower.shape[0])[:, None], chosen].set(True)
    fits = jnp.all(~relevant | is_chosen, axis=1) & jnp.all(lower >= 0, axis=1)
    return chosen, fits


def _offset_minima(query: Array, points: Array) -> Array:
    """min over candidates (C, K, 3) of sum_of_squares(p - fl(q + o)) for the 216 offsets (C, 216),
    by axis: the same operations on the same numbers as the straightforward evaluation."""
    axis = jnp.asarray(FIT_AXIS_OFFSETS, query.dtype)
    shifted = query[:, None, :] + axis[:, None]  # (C, 6, 3): fl(q_i + o_i)
    diff = points[:, None, :, :] - shifted[:, :, None, :]  # (C, 6, K, 3)
    square = diff * diff
    xy = square[:, :, None, :, 0] + square[:, None, :, :, 1]  # (C, 6, 6, K)
    total = xy[:, :, :, None, :] + square[:, None, None, :, :, 2]  # (C, 6, 6, 6, K)
    return jnp.min(total, axis=-1, initial=jnp.inf).reshape(query.shape[0], -1)


#: Number of fitting offsets.
FIT_OFFSETS = len(fit_offsets())
#: Queries whose cap (:func:`_cap_cos`) around some other robot's sphere is wider than this cosine
#: (about 60 degrees: a quarter of the sphere, more blocks than the second pass gathers) skip to
#: the whole spheres.
DEEP_CAP_COS = 0.5


def _rho(query: Array) -> Array:
    """rho' (C,) [m]: a bound of |fl(q + o) - q| over the fitting offsets."""
    dtype = query.dtype
    eps = jnp.finfo(dtype).eps
    rho0 = float(np.max(np.linalg.norm(fit_offsets(), axis=1)))
    return jnp.asarray(rho0, dtype) * (1 + 4 * eps) + 4 * eps * (_norm(query) + rho0)


def _checked_minima(query, anchor, rho, minima, static_mask, sphere_mask) -> tuple[Array, Array]:
    """The minima (C, 216) over some candidates, the masked slots' value applied, and whether they
    are exact (C,): the inputs are finite and no minimum exceeds the anchor's own value (plus its
    rounding), so every dropped slot, farther than the anchor from every offset, could not have
    been nearer."""
    eps = jnp.finfo(query.dtype).eps
    anchor_value = _offset_minima(query, anchor[:, None, :])
    scale = _norm(query) + _norm(anchor) + rho
    checked = jnp.all(minima <= anchor_value + 8 * eps * (scale * scale)[:, None], axis=-1)
    has_masked = ~(jnp.all(static_mask) & jnp.all(sphere_mask, axis=-1))
    minima = jnp.where(has_masked[:, None], jnp.minimum(minima, EMPTY_CLOUD_SQUARED_DISTANCE), minima)
    finite = jnp.all(jnp.isfinite(query), axis=-1) & jnp.all(jnp.isfinite(anchor), axis=-1)
    return minima, finite & checked


#: Polar rows and azimuth columns of the grid windows (:func:`lpjax.sensing.cloud.unit_sphere_grid_window`)
#: the window pass reads on each sphere, per cover of the (theta, phi) grid.
WINDOW_ROWS, WINDOW_COLUMNS = 3, 3


def _window_batch(query, anchor, static_points, static_mask, pattern, centers, radius, sphere_mask, cover_cos,
                  static_spheres, grid_size: int, rows: int, columns: int) -> tuple[Array, Array, Array]:
    """The minima of C queries from windows of the (theta, phi) grid: (minima (C, 216), complete
    (C,), fits_second (C,) all False). ``pattern`` (M, 3) is :func:`lpjax.sensing.cloud.unit_sphere_grid`
    (``grid_size``) in its own order (the caller checks); the static points are the spheres
    ``static_spheres`` on it, sphere-major (``static_points`` the stored table).

    On each sphere c + r u that may hold a candidate (the other robots' and the
    ``STATIC_SPHERES`` nearest static ones; every other is shown to hold none), every point nearest
    to some fitting offset lies in the cap of :func:`_cap_half_angle` around q - c; a window of
    ``rows`` x ``columns`` grid cells per cover holds that cap (when it fits), so its points, read
    as the straightforward evaluation reads them, are the candidates. No screening of the tables."""
    count = query.shape[0]
    rho = _rho(query)
    radius = jnp.broadcast_to(radius, (count,))
    robot_index, robots_fit = _sphere_windows(query, anchor, rho, centers, radius, sphere_mask, pattern, cover_cos,
                                              grid_size, rows, columns)
    robot_points = centers[:, :, None, :] + radius[:, None, None, None] * nearest_lib.gather_rows(pattern, robot_index)
    robot_points = jnp.where(sphere_mask[:, :, None, None], robot_points, jnp.inf).reshape(count, -1, 3)
    static_candidates, statics_fit = _static_windows(query, anchor, rho, static_points, static_mask, pattern, cover_cos,
                                                     static_spheres, grid_size, rows, columns, STATIC_SPHERES)
    candidates = jnp.concatenate([static_candidates, robot_points], axis=1)
    minima, checked = _checked_minima(query, anchor, rho, _offset_minima(query, candidates), static_mask, sphere_mask)
    return minima, checked & robots_fit & statics_fit, jnp.zeros((count,), bool)


def _sphere_windows(query, anchor, rho, centers, radius, spheres_mask, pattern, cover_cos, grid_size: int,
                    rows: int, columns: int):
    """Grid windows (C, S, n) on spheres c + r u (centers (C, S, 3), radius (C,)) holding every
    point of each that may be nearest to some offset (the cap of :func:`_cap_half_angle`), and
    whether each query's windows hold them on every sphere that may hold a candidate (C,)."""
    relevant, _ = _relevant_spheres(query, anchor, rho, centers, radius)
    _, half_angle = _cap_half_angle(query, rho, centers, radius, pattern, cover_cos)
    # the pattern direction of q - c is (q - c) / r: flipped for a negative radius
    direction = (query[:, None, :] - centers) * jnp.where(radius < 0, -1.0, 1.0).astype(query.dtype)[:, None, None]
    index, fits = unit_sphere_grid_window(direction, half_angle, grid_size, rows, columns)
    return index, jnp.all(~(relevant & spheres_mask) | fits, axis=1)


def _static_windows(query, anchor, rho, static_points, static_mask, pattern, cover_cos, static_spheres,
                    grid_size: int, rows: int, columns: int, spheres: int):
    """The candidates (C, K, 3) of the ``spheres`` static spheres nearest each query, read
    from the stored table ``static_points`` (sphere-major on ``pattern``) in their grid windows,
    and whether they hold every candidate of the static points (C,) (every other sphere shown to
    hold none)."""
    count = query.shape[0]
    if static_spheres is None:
        return jnp.zeros((count, 0, 3), query.dtype), jnp.broadcast_to(~jnp.any(static_mask), (count,))
    sphere_centers, sphere_radius = static_spheres
    chosen, others_clear = _static_spheres(query, anchor, rho, sphere_centers, sphere_radius, spheres)
    index, fits = _sphere_windows(query, anchor, rho, sphere_centers[chosen], jnp.broadcast_to(sphere_radius, (count,)),
                                  jnp.ones(chosen.shape, bool), pattern, cover_cos, grid_size,
                                  rows, columns)
    points = nearest_lib.gather_rows(static_points, chosen[..., None] * pattern.shape[0] + index)
    return points.reshape(count, -1, 3), fits & others_clear & jnp.all(static_mask)


#: Polar rows and azimuth columns of the per-offset windows (:func:`_offset_window_batch`).
OFFSET_WINDOW_ROWS, OFFSET_WINDOW_COLUMNS = 2, 3
#: Static spheres the per-offset pass reads (the nearest).
OFFSET_STATIC_SPHERES = WHOLE_STATIC_SPHERES


def _offset_window_batch(query, anchor, static_points, static_mask, pattern, centers, radius, sphere_mask,
                         cover_cos, static_spheres, grid_size: int, rows: int, columns: int):
    """As :func:`_window_batch`, but each of the 216 offsets X = fl(q + o) gets its own windows on
    the other robots' spheres: the cap of :func:`_cap_half_angle` around X - c alone (no spread
    over the offsets), which stays narrow when q is near or inside another robot's sphere, where
    one cap for all offsets is most of it. The static spheres keep the query's windows."""
    count = query.shape[0]
    rho = _rho(query)
    radius = jnp.broadcast_to(radius, (count,))
    sphere_count = centers.shape[1]
    offsets = jnp.asarray(fit_offsets(), query.dtype)
    shifted = (query[:, None, :] + offsets).reshape(-1, 3)  # (C 216, 3): fl(q + o), as the direct evaluation
    repeated = lambda x: jnp.repeat(x, FIT_OFFSETS, axis=0, total_repeat_length=count * FIT_OFFSETS)  # noqa: E731
    base, scale = repeated(centers), repeated(radius)
    _, half_angle = _cap_half_angle(shifted, jnp.zeros((count * FIT_OFFSETS,), query.dtype), base, scale, pattern,
                                    cover_cos)
    direction = (shifted[:, None, :] - base) * jnp.where(scale < 0, -1.0, 1.0).astype(query.dtype)[:, None, None]
    index, fits = unit_sphere_grid_window(direction, half_angle, grid_size, rows, columns)  # (C 216, S, n)
    points = base[:, :, None, :] + scale[:, None, None, None] * nearest_lib.gather_rows(pattern, index)
    values = sum_of_squares(points - shifted[:, None, None, :])  # (C 216, S, n)
    values = jnp.where(repeated(sphere_mask)[..., None], values, jnp.inf)
    robot_minima = jnp.min(values.reshape(count, FIT_OFFSETS, -1), axis=-1, initial=jnp.inf)
    relevant, _ = _relevant_spheres(query, anchor, rho, centers, radius)
    robots_fit = jnp.all(~(relevant & sphere_mask) | jnp.all(fits.reshape(count, FIT_OFFSETS, sphere_count), axis=1),
                         axis=1)
    static_candidates, statics_fit = _static_windows(query, anchor, rho, static_points, static_mask, pattern, cover_cos,
                                                     static_spheres, grid_size, WINDOW_ROWS, WINDOW_COLUMNS,
                                                     OFFSET_STATIC_SPHERES)
    minima = jnp.minimum(_offset_minima(query, static_candidates), robot_minima)
    minima, checked = _checked_minima(query, anchor, rho, minima, static_mask, sphere_mask)
    return minima, checked & robots_fit & statics_fit, jnp.zeros((count,), bool)


def _pruned_batch(query, anchor, static_points, static_mask, unit, centers, radius, sphere_mask,
                  static_blocks: int, sphere_blocks: int, whole_groups: int = 0,
                  ordered: bool = False, cover_cos=None, static_spheres=None,
                  static_sphere_count: int = 2, point_capacity: int = 0) -> tuple[Array, Array, Array]:
    """The pruned minima of C queries (tables shared): (minima (C, 216), complete (C,), whether the
    kept blocks fit the second pass's capacities (C,)). ``ordered``: the tables are already in
    :func:`spatial_order` (see :func:`_ordered`) and ``unit`` is (ordered pattern, its order);
    ``cover_cos``: see :func:`_kept_points`. ``static_spheres`` (centres (S, 3), radius ()): the
    static points are those spheres on ``unit``, sphere-major (then ``static_points`` is the stored
    table in its own order): only the ``static_sphere_count`` nearest are screened.
    ``point_capacity`` > 0: the gathered slots are tested one by one (:func:`_point_candidates`) and
    at most that many evaluated at the 216 offsets."""
    if not ordered:
        unit = _ordered_pattern(unit)
        if static_spheres is None:
            static_points, static_mask, _ = _ordered(static_points, static_mask)
    unit, unit_order = unit
    dtype = query.dtype
    count = query.shape[0]
    rho = _rho(query)
    if static_spheres is None:
        static_points_kept, static_fits, static_kept = _kept_points(
            query, anchor, rho, static_points, static_mask, jnp.zeros((count, 1, 3), dtype),
            jnp.ones((count,), dtype), jnp.ones((count, 1), bool), False, static_blocks)
    else:  # the nearest static spheres only, as patterns placed on them; points read from the table
        sphere_centers, sphere_radius = static_spheres
        chosen, others_clear = _static_spheres(query, anchor, rho, sphere_centers, sphere_radius, static_sphere_count)
        static_points_kept, static_fits, static_kept = _kept_points(
            query, anchor, rho, unit, jnp.ones(unit.shape[:1], bool), sphere_centers[chosen],
            jnp.broadcast_to(sphere_radius, (count,)), jnp.ones(chosen.shape, bool), True, static_blocks,
            cover_cos=cover_cos, stored=(static_points, unit_order, chosen))
        static_fits = static_fits & others_clear & jnp.all(static_mask)
    sphere_points_kept, sphere_fits, sphere_kept = _kept_points(
        query, anchor, rho, unit, jnp.ones(unit.shape[:1], bool), centers, radius, sphere_mask, True,
        sphere_blocks, whole_groups, cover_cos)
    candidates = jnp.concatenate([static_points_kept, sphere_points_kept], axis=1)  # (C, K, 3)
    points_fit = True
    if point_capacity:
        candidates, points_fit = _point_candidates(query, anchor, rho, candidates, point_capacity)
    minima, checked = _checked_minima(query, anchor, rho, _offset_minima(query, candidates), static_mask, sphere_mask)
    complete = checked & static_fits & sphere_fits & points_fit
    # a pass with more blocks keeps the same blocks: it can decide the query only if they fit
    fits_second = (static_kept <= SECOND_STATIC_BLOCKS) & (sphere_kept <= SECOND_SPHERE_BLOCKS)
    return minima, complete, fits_second


def _undecided_passes(passes, values, complete, slice_rows: int):
    """The later passes, over the undecided rows only: those rows are put first (stable order) and
    taken ``slice_rows`` at a time (a loop of as many slices as they fill, so the decided rows
    cost nothing); in each slice the ``passes`` run in turn, each ``(evaluate(rows) -> (minima,
    complete, fits_second), needed(complete, fits_second, rows) -> (slice_rows,) bool)`` only if
    one of its rows needs it (``lax.cond``); a row takes the minima of the pass that decides it,
    and the fits_second of the last pass it needed. values (C,
    216), complete (C,): the window pass's. Returns the updated (values, complete)."""
    count = complete.shape[0]
    # undecided first; the padding is an index past the end: read as the last row, never written
    order = jnp.concatenate([jnp.argsort(complete, stable=True).astype(jnp.int32),
                             jnp.full((slice_rows,), count, jnp.int32)])
    slices = (count - jnp.sum(complete, dtype=jnp.int32) + slice_rows - 1) // slice_rows

    def one_slice(index, carry):
        values, complete = carry
        rows = jax.lax.dynamic_slice(order, (index * slice_rows,), (slice_rows,))
        real = rows < count
        safe = jnp.minimum(rows, count - 1)
        state = (values[safe], complete[safe], jnp.zeros((slice_rows,), bool))
        for evaluate, needed in passes:
            need = needed(state[1], state[2], safe) & real

            def run(state=state, need=need, evaluate=evaluate):
                minima, done, fits = evaluate(safe)
                take = need & done  # a row keeps its values unless this pass decided it
                return (jnp.where(take[:, None], minima, state[0]), state[1] | take, jnp.where(need, fits, state[2]))

            state = jax.lax.cond(jnp.any(need), run, lambda state=state: state)
        return (values.at[rows].set(state[0], mode="drop"), complete.at[rows].set(state[1], mode="drop"))

    return jax.lax.fori_loop(0, slices, one_slice, (values, complete))


def deep_queries(query, centers, radius, sphere_mask, pattern, cover_cos=None):
    """Which of C queries (C,) bool are *deep*: inside another robot's sphere so deep that its cap
    (:func:`_cap_cos`) is most of the sphere (more blocks than the second pass gathers); they go
    straight to the whole spheres. query (C, 3); centers (C, S, 3), radius (C,), sphere_mask (C, S):
    the other robots' spheres; pattern (M, 3)."""
    cap = _cap_cos(query, _rho(query), centers, radius, pattern, -1.0 if cover_cos is None else cover_cos)
    return jnp.any(sphere_mask & (cap < DEEP_CAP_COS), axis=1)


@jax.custom_batching.custom_vmap
def _search(query, anchor, static_points, static_mask, unit, centers, radius, sphere_mask, cover_cos,
            static_centers, static_radius):
    del cover_cos, static_centers, static_radius
    return _direct(query, anchor, static_points, static_mask, unit, centers, radius, sphere_mask)


@_search.def_vmap
def _rule(axis_size, in_batched, *args):
    args, (cover_cos, static_centers, static_radius) = args[:8], args[8:]
    cover_cos = None if in_batched[8] else cover_cos
    batched = [x if b else jnp.broadcast_to(x, (axis_size,) + jnp.shape(x)) for x, b in zip(args, in_batched)]
    direct = jax.vmap(_direct)
    if in_batched[2] or in_batched[3] or in_batched[4]:  # per-run tables: nothing shared to order and screen
        return direct(*batched), True
    query, anchor, _, _, _, centers, radius, sphere_mask = batched
    # the shared tables in spatial order, once per batch; static points made of spheres on the
    # pattern (sphere-major) stay as they are: only the nearest spheres are screened
    pattern = args[4]
    unit = _ordered_pattern(pattern)
    on_spheres = (not any(in_batched[9:]) and static_centers.shape[0] > 0
                  and static_centers.shape[0] * pattern.shape[0] == args[2].shape[0])
    static_spheres = (static_centers, static_radius) if on_spheres else None
    static_points, static_mask = args[2:4] if on_spheres else _ordered(*args[2:4])[:2]
    operands = (query, anchor, centers, radius, sphere_mask)

    def rows_of(rows):  # the per-query operands of some rows
        return tuple(x[rows] for x in operands)

    def pruned(static_blocks, sphere_blocks, whole_groups, static_sphere_count, point_capacity=0):
        def evaluate(rows):
            q, a, c, r, m = rows_of(rows)
            return _pruned_batch(q, a, static_points, static_mask, unit, c, r, m, static_blocks, sphere_blocks,
                                 whole_groups, ordered=True, cover_cos=cover_cos, static_spheres=static_spheres,
                                 static_sphere_count=static_sphere_count, point_capacity=point_capacity)
        return evaluate

    values = jnp.zeros((axis_size, FIT_OFFSETS), query.dtype)
    complete = jnp.zeros((axis_size,), bool)
    grid_size = int(round(pattern.shape[0] ** 0.5))
    # the window passes need the pattern to be the (theta, phi) grid, in its own order, and the
    # static points to be spheres on it (or none)
    windows = (cover_cos is not None and grid_size * grid_size == pattern.shape[0]
               and (on_spheres or static_centers.shape[0] == 0))
    window_passes = ()
    if windows:
        is_grid = jnp.all(pattern == jnp.asarray(unit_sphere_grid(grid_size), pattern.dtype))

        def windowed(batch, window_batch, rows, columns):
            q, a, c, r, m = batch
            minima, done, fits = window_batch(q, a, static_points, static_mask, pattern, c, r, m, cover_cos,
                                              static_spheres, grid_size, rows, columns)
            return minima, done & is_grid, fits

        # the query's windows, on every row at once (nearly every row is decided there); static
        # points that are not spheres on the pattern: only if there are none
        def window_pass():
            return windowed(operands, _window_batch, WINDOW_ROWS, WINDOW_COLUMNS)[:2]

        windows_hold_statics = True if on_spheres else ~jnp.any(static_mask)
        if on_spheres:
            values, complete = window_pass()
        else:
            values, complete = jax.lax.cond(windows_hold_statics, window_pass, lambda: (values, complete))
        window_passes = ((lambda rows: windowed(rows_of(rows), _offset_window_batch,
                                                OFFSET_WINDOW_ROWS, OFFSET_WINDOW_COLUMNS),
                          lambda done, fits, rows: ~done & windows_hold_statics),)
    # then, for the undecided: the per-offset windows; the block passes (when the windows do not
    # hold the static points): the first pass, the undecided again with more blocks (only those
    # whose kept blocks fit them: the test, and so the kept blocks, are the same); then every
    # sphere whole (lpjax.sim.rollout passes only the other robots' spheres). Every pass gives the
    # exact minima of the rows it decides
    block_passes = ()
    if not (windows and on_spheres):
        deep = deep_queries(query, centers, radius, sphere_mask, pattern, cover_cos)
        block_passes = (
            (pruned(STATIC_BLOCKS, SPHERE_BLOCKS, 0, STATIC_SPHERES, FIRST_POINTS),
             lambda done, fits, rows: ~done & ~deep[rows]),
            (pruned(SECOND_STATIC_BLOCKS, SECOND_SPHERE_BLOCKS, 0, SECOND_STATIC_SPHERES),
             lambda done, fits, rows: ~done & fits & ~deep[rows]))
    passes = window_passes + block_passes + (
        (pruned(WHOLE_STATIC_BLOCKS, 0, centers.shape[1], WHOLE_STATIC_SPHERES), lambda done, fits, rows: ~done),
        (pruned(SECOND_STATIC_BLOCKS, 0, centers.shape[1], WHOLE_STATIC_SPHERES), lambda done, fits, rows: ~done))
    # and for any row still undecided, the straightforward evaluation, a few rows at a time (its
    # (216, N) distances are large)
    shared = args[2:5]

    def straightforward(rows):
        def one(row):
            q, a, c, r, m = row
            return _direct(q, a, *shared, c, r, m)
        minima = jax.lax.map(one, rows_of(rows), batch_size=DIRECT_ROWS)
        return minima, jnp.ones(rows.shape, bool), jnp.zeros(rows.shape, bool)

    passes = passes + ((straightforward, lambda done, fits, rows: ~done),)
    values, _ = _undecided_passes(passes, values, complete, ROWS_PER_SLICE)
    return values, True


def fit_minima(query: Array, anchor: Array, static_points: Array, static_mask: Array, unit: Array, centers: Array,
               radius: Array, sphere_mask: Array, search: str = "matmul", cover_cos: Array | None = None,
               static_sphere_centers: Array | None = None, static_sphere_radius: Array | None = None) -> Array:
    """min over the cloud [static points; spheres centers[s] + radius * unit] of the squared distance
    to fl(query + o) for the 216 fitting offsets o (216,) [m^2], masked slots at ``EMPTY_CLOUD_SQUARED_DISTANCE``.

    query, anchor (3,) [m]: the robot's position and a point near its nearest cloud point (any point
    gives the same result; the nearest gives the fastest); static_points (N, 3), static_mask (N,);
    unit (M, 3) the spheres' shared pattern; centers (S, 3) [m]; radius () [m]; sphere_mask (S,).
    ``search`` (static): ``"direct"`` or ``"matmul"`` (pruned under vmap; same values).
    ``cover_cos`` (): :func:`lpjax.sensing.cloud.unit_sphere_grid_cover_cos` of ``unit`` (the pruning's cap
    test, :func:`_cap_cos`; None: not known, no cap test; the values are the same either way).
    ``static_sphere_centers`` (S, 3), ``static_sphere_radius`` (): when ``static_points`` are
    those spheres on ``unit`` (sphere-major, as :class:`lpjax.scenarios.scene.Scenario` keeps them), the
    pruning screens only the nearest few (same values; None: the whole static table).
    """
    if search not in SEARCHES:
        raise ValueError(f"sim.nearest: {search!r} is not one of {SEARCHES}")
    radius = jnp.asarray(radius, query.dtype)
    args = (query, anchor, static_points, static_mask, unit, centers, radius, sphere_mask)
    if search == "direct":
        return _direct(*args)
    # -1: no direction is known to be near a pattern point, so no cap prunes anything
    if static_sphere_centers is None:
        static_sphere_centers, static_sphere_radius = jnp.zeros((0, 3), query.dtype), 0.0
    return _search(*args, jnp.asarray(-1.0 if cover_cos is None else cover_cos, query.dtype),
                   jnp.asarray(static_sphere_centers, query.dtype), jnp.asarray(static_sphere_radius, query.dtype))
