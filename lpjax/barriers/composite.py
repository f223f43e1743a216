"""Barriers over the whole perceived cloud: the composite soft-min barrier and one row per obstacle.

The nearest-point barrier h = min_j h_j, h_j = |q - p_j|^2 - delta^2, sees one point: an obstacle
ahead enters the constraint only once it is the nearest, and at that switch h' jumps (the pinned
counterexample of tests/test_safety_properties.py). Two remedies, both selected by ``cbf.barrier``:

- ``softmin`` -- the composite barrier (the log-sum-exp smooth minimum, as in the composite control
  barrier functions of Molnar & Ames, "Composing control barrier functions for complex safety
  specifications", and the composite CBFs built from LiDAR points for multirotors of Harms et al.):

      h = -(1/kappa) log sum_j exp(-kappa h_j)          [m^2], kappa [1/m^2]

  It is smooth, and min_j h_j - log(N)/kappa <= h <= min_j h_j: a lower bound of the nearest-point
  barrier, so its safe set lies inside the nearest-point one (conservative). With weights
  w_j = softmax(-kappa h_j) and g_j = 2 (q - p_j):

      grad h = sum_j w_j g_j,
      hess h = sum_j w_j H_j - kappa (sum_j w_j g_j g_j^T - grad h grad h^T),

  exact with H_j = 2 I (:func:`softmin_barrier`, the reference, also offers each point's tangent-plane
  2 n_j n_j^T <= 2 I, the nearest-point barrier's ``plane``, giving a Hessian below the exact one).
  The constraint's row (:func:`softmin_rows`) takes H_j = 2 I -- the weights' sliding along a
  surface is already in the covariance term, so the plane Hessian would count it twice (measured,
  with it: robots flung at ~100 m/s at the intersection's corridor entrance, 3 numerical failures in
  64 doorway runs) -- and by default leaves out the covariance's transfer of weight between
  obstacles (``cbf.softmin_hessian=obstacle``): at the ridge between two obstacles grad h vanishes
  while that term grows with kappa, so the CBF asks for a large force along a vanishing normal
  (measured on 64 intersection runs: 33 successes with ``exact``, 58 with ``obstacle``). What this
  gives up: the row over-predicts h'' by the dropped (negative semidefinite) term where the nearest
  obstacle changes.
  Still one constraint, so the closed-form QP stays. The composite gives up some room: in the
  doorway's gap centre h = 0.0082 m^2 at kappa = 500 against the nearest point's 0.0127 m^2.

- ``multi`` -- one nearest-point row per obstacle for the m nearest distinct obstacles (each other
  robot's sphere, each static sphere), solved by :mod:`lpjax.solvers.active_set`.

Candidates (fixed shapes, vmap-friendly). Every obstacle the scenario builds is a sampled sphere:
the static ones (``scenario.static_sphere_centers``, radius ``static_sphere_radius``) and the other
robots (radius ``robot_radius``), all on the shared unit pattern ``robot_sphere_unit`` (M points).
No point of sphere s lies nearer than its lower bound |q - c_s| - r_s, so the ``count`` spheres with
the smallest bounds are the candidates; their points' squared distances are one matrix product
against the shared pattern (as in :mod:`lpjax.sensing.nearest`). A static cloud without one radius has no
stored centres: its points are then all kept and searched directly.

The pruning bound (softmin, proved in :func:`softmin_rows`). Let K be the kept points with minimum
h_K,min and D the N_D dropped ones, each with h_j >= L (the smallest dropped sphere's bound). Then

    0 <= h_K - h <= (1/kappa) log(1 + eps_w),            eps_w = N_D exp(-kappa (L - h_K,min)),
    |grad h - grad h_K| <= eps_w (2 max(d_L, 1/sqrt(2 kappa)) + |grad h_K|),  d_L = sqrt(L + delta^2),

where h_K, grad h_K are the kept points' soft-min and gradient: eps_w bounds the dropped points'
share of the weights, and 2 d exp(-kappa d^2) decreases for d >= 1/sqrt(2 kappa).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import Array

from lpjax.barriers import point_cloud as barrier_lib
from lpjax.barriers.point_cloud import EMPTY_CLOUD_SQUARED_DISTANCE, SOFTMIN_CURVATURES, BarrierRows, sum_of_squares
from lpjax.sensing.cloud import PointCloud

#: Candidate spheres the soft-min keeps per query (static): the nearest obstacles by lower bound. Four
#: covers a robot in the intersection's centre (four corner spheres) or a doorway's gap (two wall
#: spheres and the other robot); what the rest can change is bounded (module docstring).
SOFTMIN_SPHERES = 4

#: Candidate spheres beyond cbf.multi_count that the multi barrier searches (static).
MULTI_EXTRA_SPHERES = 2

#: Rounding margin of the lower bound |q - c| - r, in eps (|c| + r): the stored static points are
#: fl(c + r u) (the margin of :mod:`lpjax.sensing.nearest`).
BOUND_MARGIN_EPS = 16.0


class SoftminInfo(NamedTuple):
    """The soft-min barrier at one query: value h [m^2], gradient (3,) [m], hessian (3, 3) [-]."""

    value: Array
    gradient: Array
    hessian: Array


class PruningBound(NamedTuple):
    """What the dropped points can change (module docstring): value [m^2], gradient [m] (norm),
    weight: the bound eps_w on their share of the soft-min weights, dropped: how many were dropped."""

    value: Array
    gradient: Array
    weight: Array
    dropped: Array


def softmin_barrier(query: Array, cloud: PointCloud, delta: Array, kappa: Array, hessian: str = "point") -> SoftminInfo:
    """The soft-min barrier over every valid point of ``cloud`` (no pruning): the reference.

    ``hessian`` (static, :data:`lpjax.barriers.point_cloud.HESSIANS`): ``"point"`` is the exact Hessian of h;
    ``"plane"`` replaces each point's 2 I by 2 n_j n_j^T (module docstring). Empty cloud: h is
    ``EMPTY_CLOUD_SQUARED_DISTANCE - delta^2``, gradient and Hessian zero."""
    diff = query - cloud.points  # (N, 3)
    d2 = barrier_lib.squared_distances(query, cloud)
    weights, d2_min, total = _weights(d2, cloud.mask, kappa)
    g = 2.0 * diff
    gradient = weights @ g
    moment = jnp.einsum("n,ni,nj->ij", weights, g, g)
    point_hessian = _point_hessians(weights, g, d2, hessian, query.dtype)
    hess = point_hessian - kappa * (moment - jnp.outer(gradient, gradient))
    value = _value(d2_min, total, delta, kappa)
    return SoftminInfo(value, gradient, hess)


def _weights(d2: Array, valid: Array, kappa: Array):
    """Soft-min weights (N,) of squared distances d2 (N,) over ``valid``, the smallest d2 and the
    sum of the unnormalised weights exp(-kappa (d2 - d2_min)) (0 when nothing is valid)."""
    d2_min = jnp.min(jnp.where(valid, d2, EMPTY_CLOUD_SQUARED_DISTANCE))
    unnormalised = jnp.where(valid, jnp.exp(-kappa * (jnp.where(valid, d2, d2_min) - d2_min)), 0.0)
    total = jnp.sum(unnormalised)
    return unnormalised / jnp.where(total > 0, total, 1.0), d2_min, total


def _value(d2_min: Array, total: Array, delta: Array, kappa: Array) -> Array:
    """h = d2_min - delta^2 - log(total) / kappa (the empty cloud's placeholder when total = 0)."""
    empty = total <= 0
    return jnp.where(empty, EMPTY_CLOUD_SQUARED_DISTANCE - delta**2,
                     d2_min - delta**2 - jnp.log(jnp.where(empty, 1.0, total)) / kappa)


def _point_hessians(weights: Array, g: Array, d2: Array, hessian: str, dtype) -> Array:
    """sum_j w_j H_j with H_j = 2 I (``point``) or 2 n_j n_j^T = g_j g_j^T / (2 d_j^2) (``plane``; 2 I at d = 0)."""
    total = jnp.sum(weights)
    if hessian == "point":
        return 2.0 * total * jnp.eye(3, dtype=dtype)
    if hessian != "plane":
        raise ValueError(f"fidelity.hessian: {hessian!r} is not one of {barrier_lib.HESSIANS}")
    positive = d2 > 0
    scaled = jnp.where(positive, weights / jnp.where(positive, 2.0 * d2, 1.0), 0.0)
    at_point = jnp.sum(jnp.where(positive, 0.0, weights))
    return jnp.einsum("n,ni,nj->ij", scaled, g, g) + 2.0 * at_point * jnp.eye(3, dtype=dtype)


# ----- the perceived obstacles as spheres -----


class Spheres(NamedTuple):
    """Sampled spheres p = center + radius * unit[m]: center (S, 3) [m], radius (S,) [m], valid (S,)
    bool, owner (S,) int32 (a robot's index, or k for the static obstacles), static_index (S,) int32
    (a static sphere's index in ``scenario.static_sphere_centers``, -1 for a robot)."""

    center: Array
    radius: Array
    valid: Array
    owner: Array
    static_index: Array


def perceived_spheres(robot: Array, positions: Array, present: Array, scenario, robot_radius: Array) -> tuple[
        Spheres, PointCloud | None]:
    """The spheres robot ``robot`` perceives: the static spheres (when the scenario stores their
    centres) then the other robots, in index order; and the static points that are not spheres of
    one radius (their own cloud, searched directly), or None."""
    k = positions.shape[0]
    dtype = positions.dtype
    others = jnp.arange(k) != robot
    centers = [positions]
    radii = [jnp.broadcast_to(jnp.asarray(robot_radius, dtype), (k,))]
    valid = [present & others]
    owner = [jnp.arange(k, dtype=jnp.int32)]
    static_index = [jnp.full((k,), -1, jnp.int32)]
    loose = None
    if scenario.static_sphere_centers is not None:
        s = scenario.static_sphere_centers.shape[0]
        centers.insert(0, scenario.static_sphere_centers)
        radii.insert(0, jnp.broadcast_to(scenario.static_sphere_radius, (s,)).astype(dtype))
        valid.insert(0, jnp.ones((s,), bool))
        owner.insert(0, jnp.full((s,), k, jnp.int32))
        static_index.insert(0, jnp.arange(s, dtype=jnp.int32))
    elif scenario.static_cloud.points.shape[0]:
        loose = scenario.static_cloud
    spheres = Spheres(jnp.concatenate(centers), jnp.concatenate(radii), jnp.concatenate(valid),
                      jnp.concatenate(owner), jnp.concatenate(static_index))
    return spheres, loose


def distance_bounds(query: Array, spheres: Spheres) -> Array:
    """Lower bound (S,) [m] on the distance from ``query`` to any stored point of each sphere
    (inf for an invalid sphere): max(|q - c| - r - rounding margin, 0)."""
    eps = jnp.finfo(query.dtype).eps
    centre_distance = jnp.sqrt(sum_of_squares(query - spheres.center))
    margin = BOUND_MARGIN_EPS * eps * (jnp.sqrt(sum_of_squares(spheres.center)) + spheres.radius)
    lower = jnp.maximum(centre_distance - spheres.radius - margin, 0.0)
    return jnp.where(spheres.valid, lower, jnp.inf)


def select_spheres(query: Array, spheres: Spheres, count: int) -> tuple[Spheres, Array, Array]:
    """The ``count`` spheres with the smallest :func:`distance_bounds` (all of them when there are
    fewer), the smallest bound of those dropped [m] (inf: none) and how many valid were dropped."""
    lower = distance_bounds(query, spheres)
    total = lower.shape[0]
    count = min(count, total)
    order = jnp.argsort(lower)
    kept, rest = order[:count], order[count:]
    chosen = Spheres(*(x[kept] for x in spheres))
    dropped_lower = jnp.min(lower[rest]) if total > count else jnp.asarray(jnp.inf, query.dtype)
    dropped = jnp.sum(jnp.isfinite(lower[rest])) if total > count else jnp.asarray(0)
    return chosen, dropped_lower, dropped


def sphere_squared_distances(query: Array, spheres: Spheres, unit: Array) -> tuple[Array, Array]:
    """|q - c - r u_m|^2 (S, M) = |w|^2 - 2 r w . u_m + r^2 |u_m|^2 with w = q - c (one product with
    the shared pattern ``unit`` (M, 3), a GEMM under vmap) and w (S, 3)."""
    w = query - spheres.center
    r = spheres.radius
    unit_sq = jnp.sum(unit * unit, axis=-1)
    d2 = (sum_of_squares(w)[:, None] - 2.0 * r[:, None] * (w @ unit.T) + (r * r)[:, None] * unit_sq[None])
    return jnp.maximum(d2, 0.0), w


def _unit_table(unit: Array) -> Array:
    """[1, u, vec(u u^T)] (M, 13): the moments a weight vector needs, one GEMM against it."""
    outer = (unit[:, :, None] * unit[:, None, :]).reshape(unit.shape[0], 9)
    return jnp.concatenate([jnp.ones((unit.shape[0], 1), unit.dtype), unit, outer], axis=1)


def _sphere_moments(moments: Array, w: Array, r: Array) -> tuple[Array, Array, Array]:
    """From E = sum_m e_m [1, u_m, u_m u_m^T] (S, 13) of each sphere: sum e, sum e g, sum e g g^T with
    g = 2 (w - r u) -- shapes (S,), (S, 3), (S, 3, 3)."""
    e0, e1, e2 = moments[:, 0], moments[:, 1:4], moments[:, 4:].reshape(-1, 3, 3)
    first = 2.0 * (w * e0[:, None] - r[:, None] * e1)
    cross = w[:, :, None] * e1[:, None, :]
    second = 4.0 * (e0[:, None, None] * w[:, :, None] * w[:, None, :] - r[:, None, None] * (cross + jnp.swapaxes(cross, 1, 2))
                    + (r * r)[:, None, None] * e2)
    return e0, first, second


def softmin_rows(robot: Array, query: Array, positions: Array, present: Array, scenario, delta: Array,
                 robot_radius: Array, kappa: Array, hessian: str = "point", count: int = SOFTMIN_SPHERES,
                 curvature: str = "obstacle") -> tuple[BarrierRows, PruningBound]:
    """The soft-min barrier of robot ``robot``'s cloud at ``query`` (3,) as one
    :class:`~lpjax.barriers.point_cloud.BarrierRows` row, split by owner (for ``cbf.neighbor_motion``), over the
    ``count`` candidate spheres (static), with the :class:`PruningBound` of what the rest can change.

    ``hessian`` (static): each point's own Hessian H_j, ``"point"`` (2 I, exact) or ``"plane"``.
    ``curvature`` (static, :data:`SOFTMIN_CURVATURES`, ``cbf.softmin_hessian``): the Hessian the row
    carries. Split the weights by obstacle g (a sampled sphere; W_g its share, gbar_g its mean
    gradient): the exact Hessian is

        hess h = sum_g W_g (Hbar_g - kappa Cov_g(g_j)) - kappa sum_g W_g (gbar_g - grad h)(gbar_g - grad h)^T,

    each obstacle's own soft-min curvature (the sliding of the weights along its surface), then the
    transfer of weight between obstacles. ``"exact"`` keeps both. ``"obstacle"`` drops the transfer
    term: where two obstacles' gradients oppose (the ridge between the doorway's wall spheres, a
    corridor's entrance) grad h vanishes while the transfer term grows with kappa |gbar_a - gbar_b|^2
    (about -45 v_x^2 across the doorway's gap at kappa = 500), so the CBF asks for a large force along
    a vanishing normal (64 intersection runs: 33 successes with ``"exact"``, 58 with ``"obstacle"``).
    The dropped term is negative semidefinite: ``"obstacle"`` over-predicts h'' by it (not conservative
    where the nearest obstacle changes). The owner split then carries kappa = 0 (every owner's
    curvature is in owner_hessian), for ``"exact"`` the raw moments (``force_cbf_rows``).

    Proof of the bound. Write Z_K = sum_K exp(-kappa h_j), Z_D = sum_D exp(-kappa h_j). Every dropped
    point has h_j >= L, so Z_D <= N_D exp(-kappa L), and Z_K >= exp(-kappa h_K,min); hence
    rho := Z_D / (Z_K + Z_D) <= Z_D / Z_K <= eps_w. Value: h_K - h = (1/kappa) log(1 + Z_D / Z_K) in
    [0, (1/kappa) log(1 + eps_w)]. Gradient: grad h = (1 - rho) grad h_K + sum_D w_j g_j, so
    |grad h - grad h_K| <= rho |grad h_K| + sum_D w_j |g_j|, and each dropped term is
    2 d_j exp(-kappa (d_j^2 - delta^2)) / (Z_K + Z_D) with d_j >= d_L; as 2 d exp(-kappa d^2) falls for
    d >= d* = 1/sqrt(2 kappa) and rises below, the term is at most 2 max(d_L, d*) exp(-kappa L) / Z_K
    (for d_L < d*: at most its value at d*, and exp(-kappa (d*^2 - delta^2)) <= exp(-kappa L)).
    Summing the N_D terms gives eps_w 2 max(d_L, d*).
    """
    if curvature not in SOFTMIN_CURVATURES:
        raise ValueError(f"cbf.softmin_hessian: {curvature!r} is not one of {SOFTMIN_CURVATURES}")
    k = positions.shape[0]
    dtype = query.dtype
    unit = scenario.robot_sphere_unit
    spheres, loose = perceived_spheres(robot, positions, present, scenario, robot_radius)
    chosen, dropped_lower, dropped_spheres = select_spheres(query, spheres, count)
    d2, w = sphere_squared_distances(query, chosen, unit)  # (S, M)
    valid = jnp.broadcast_to(chosen.valid[:, None], d2.shape)
    d2_min = jnp.min(jnp.where(valid, d2, EMPTY_CLOUD_SQUARED_DISTANCE))
    if loose is not None:
        loose_d2 = barrier_lib.squared_distances(query, loose)
        d2_min = jnp.minimum(d2_min, jnp.min(loose_d2))
    # unnormalised weights, shifted by the smallest squared distance (no overflow)
    e = jnp.where(valid, jnp.exp(-kappa * (jnp.where(valid, d2, d2_min) - d2_min)), 0.0)
    table = _unit_table(unit)
    # per obstacle: sum e, sum e g, sum e g g^T, sum e H_j  (S,), (S, 3), (S, 3, 3), (S, 3, 3)
    e0, first, second = _sphere_moments(e @ table, w, chosen.radius)
    if hessian == "point":
        own = 2.0 * e0[:, None, None] * jnp.eye(3, dtype=dtype)
    elif hessian == "plane":  # g g^T / (2 d^2) per point: the same moments with weights e / (2 d^2)
        positive = d2 > 0
        scaled = jnp.where(positive, e / jnp.where(positive, 2.0 * d2, 1.0), 0.0)
        _, _, own = _sphere_moments(scaled @ table, w, chosen.radius)
        at_point = jnp.sum(jnp.where(positive, 0.0, e), axis=1)
        own = own + 2.0 * at_point[:, None, None] * jnp.eye(3, dtype=dtype)
    else:
        raise ValueError(f"fidelity.hessian: {hessian!r} is not one of {barrier_lib.HESSIANS}")
    owner = jax.nn.one_hot(chosen.owner, k + 1, dtype=dtype)  # (S, k + 1)
    if loose is not None:  # the static points without sphere centres: one more obstacle (owner k), all its points
        le = jnp.where(loose.mask, jnp.exp(-kappa * (jnp.where(loose.mask, loose_d2, d2_min) - d2_min)), 0.0)
        lg = 2.0 * (query - loose.points)
        e0 = jnp.concatenate([e0, jnp.sum(le)[None]])
        first = jnp.concatenate([first, (le @ lg)[None]])
        second = jnp.concatenate([second, jnp.einsum("n,ni,nj->ij", le, lg, lg)[None]])
        own = jnp.concatenate([own, _point_hessians(le, lg, loose_d2, hessian, dtype)[None]])
        owner = jnp.concatenate([owner, jax.nn.one_hot(k, k + 1, dtype=dtype)[None]])
    total = jnp.sum(e0)
    norm = jnp.where(total > 0, total, 1.0)
    by_owner_gradient = jnp.einsum("so,si->oi", owner, first) / norm
    gradient = jnp.sum(by_owner_gradient, axis=0)
    if curvature == "exact":
        by_owner_hessian = jnp.einsum("so,sij->oij", owner, own) / norm
        by_owner_moment = jnp.einsum("so,sij->oij", owner, second) / norm
        hess = (jnp.sum(by_owner_hessian, axis=0)
                - kappa * (jnp.sum(by_owner_moment, axis=0) - jnp.outer(gradient, gradient)))
        row_kappa = jnp.asarray(kappa, dtype)
    else:  # each obstacle's own: sum e (H_j) - kappa (sum e g g^T - (sum e g)(sum e g)^T / sum e)
        safe = jnp.where(e0 > 0, e0, 1.0)
        spread = second - first[:, :, None] * first[:, None, :] / safe[:, None, None]
        by_owner_hessian = jnp.einsum("so,sij->oij", owner, own - kappa * spread) / norm
        by_owner_moment = jnp.zeros_like(by_owner_hessian)
        hess = jnp.sum(by_owner_hessian, axis=0)
        row_kappa = jnp.zeros((), dtype)
    value = _value(d2_min, total, delta, kappa)
    rows = BarrierRows(value[None], gradient[None], hess[None], by_owner_gradient[None], by_owner_hessian[None],
                       by_owner_moment[None], row_kappa, (total > 0)[None])
    # the bound on the dropped spheres' points
    points_dropped = dropped_spheres * unit.shape[0]
    gap = jnp.where(jnp.isfinite(dropped_lower), dropped_lower**2 - d2_min, jnp.inf)
    weight = jnp.where(points_dropped > 0, points_dropped * jnp.exp(-kappa * gap), 0.0)
    value_bound = jnp.log1p(weight) / kappa
    d_star = 1.0 / jnp.sqrt(2.0 * kappa)
    reach = jnp.where(jnp.isfinite(dropped_lower), jnp.maximum(dropped_lower, d_star), d_star)
    gradient_bound = weight * (2.0 * reach + jnp.sqrt(gradient @ gradient))
    return rows, PruningBound(value_bound, gradient_bound, weight, points_dropped)


def cover_delta(delta: Array, radius: Array, cover_cos: Array) -> Array:
    """The safety distance [m] on a sphere's samples that keeps ``delta`` from the sphere itself
    (``cbf.sampling_margin=cover``): delta_s^2 = delta^2 + 2 R (R + delta) (1 - c), for a sphere of
    ``radius`` R sampled so that every direction is within angle acos(c) of a sample's (``cover_cos``
    c, :func:`lpjax.sensing.cloud.unit_sphere_grid_cover_cos`).

    Why it holds: at distance D >= R c from the centre the nearest sample is at most
    sqrt(D^2 + R^2 - 2 D R c) away, which increases with D and equals delta_s at D = R + delta. A query
    at a clearance D - R in [0, delta) therefore has a sample closer than delta_s (h < 0 with delta_s),
    so a trajectory that starts at clearance >= delta and keeps h >= 0 never comes within delta of the
    sphere. (With c = 1, a sample in every direction, delta_s = delta.)"""
    return jnp.sqrt(delta**2 + 2.0 * radius * (radius + delta) * (1.0 - cover_cos))


def multi_rows(robot: Array, query: Array, positions: Array, present: Array, scenario, delta: Array,
               robot_radius: Array, count: int, hessian: str = "plane", sampling_margin: str = "none",
               surface: str = "samples", robot_rows: int = 0) -> BarrierRows:
    """One nearest-point barrier row per obstacle for the ``count`` nearest distinct obstacles
    (static): each other robot's sphere and each static sphere; a static cloud without stored
    sphere centres counts as one obstacle. Row r: h_r = |q - p_r|^2 - delta^2 with p_r the obstacle's
    nearest stored point, gradient 2 (q - p_r), Hessian per ``hessian``; rows in increasing h, padded
    rows (fewer obstacles than ``count``) invalid.

    The obstacles' nearest points come from the ``count + MULTI_EXTRA_SPHERES`` spheres with the
    smallest distance bounds; an obstacle outside those has a bound beyond theirs, so it could only
    replace the last rows when the sampled surfaces sit within their sampling gap of the bound.

    ``sampling_margin`` (static, ``cbf.sampling_margin``): ``"none"`` (delta on the samples) or
    ``"cover"``: each sphere's row keeps :func:`cover_delta` from its samples, so that h >= 0 keeps
    delta from the sphere between its samples too (the strict contact test measures the sphere); a
    static cloud without sphere centres keeps delta.

    ``surface`` (static): ``"samples"`` (``cbf.barrier=multi``: the nearest stored point of each sphere)
    or ``"body"`` (``cbf.barrier=body``): each sphere's row is on the known body itself,
    h_r = |q - c_r|^2 - (r_r + delta)^2, gradient 2 (q - c_r), Hessian 2 I (exact; ``hessian`` and
    ``sampling_margin`` are the samples' choices), rows in increasing clearance |q - c_r| - r_r.

    Why the body: on the samples, once a body is breached (|q - c| < r) the nearest sample lies on the
    near side, so grad h = 2 (q - p*) points towards the centre, where h climbs back to 0 -- the
    constraint pulls a breached pair together -- and h is bounded below by -delta^2, so the deepest
    overlap reads no worse than touching. On the body, grad h = 2 (q - c) points away from the centre
    at every distance and h = d^2 - (r + delta)^2 falls monotonically with the overlap.

    ``robot_rows`` (static, ``cbf.robot_rows``): 0 -- the robots and the static obstacles share the
    ``count`` rows; R > 0 -- the ``count`` rows are the static obstacles' and R more rows follow, one for
    each of the R other robots of least clearance (``count`` + R rows in all). Why: in a corridor the
    nearest few spheres are all wall, so a robot approaching head-on enters shared rows only once it is
    among the nearest -- too late to brake (hallway_swap: 32 of 32 runs in contact with shared rows). With
    R at least the number of robots within reach, each robot of a pair has the other's row, which the
    reciprocal split (``cbf.neighbor_motion=reciprocal``) needs."""
    if sampling_margin not in barrier_lib.SAMPLING_MARGINS:
        raise ValueError(f"cbf.sampling_margin: {sampling_margin!r} is not one of {barrier_lib.SAMPLING_MARGINS}")
    k = positions.shape[0]
    spheres, loose = perceived_spheres(robot, positions, present, scenario, robot_radius)
    if robot_rows == 0:
        return _obstacle_rows(query, spheres, loose, scenario, k, delta, count, hessian, sampling_margin, surface)
    static = _obstacle_rows(query, spheres._replace(valid=spheres.valid & (spheres.owner == k)), loose, scenario, k,
                            delta, count, hessian, sampling_margin, surface)
    robots = _obstacle_rows(query, spheres._replace(valid=spheres.valid & (spheres.owner < k)), None, scenario, k,
                            delta, robot_rows, hessian, sampling_margin, surface)
    return concatenate_rows(static, robots)


def concatenate_rows(first: BarrierRows, second: BarrierRows) -> BarrierRows:
    """The rows of ``first`` then ``second`` (one soft-min sharpness: rows of single points have 0)."""
    return jax.tree.map(lambda a, b: a if a.ndim == 0 else jnp.concatenate([a, b]), first, second)


def slice_rows(rows: BarrierRows, start: int, stop: int) -> BarrierRows:
    """Rows ``start:stop`` of ``rows`` (static bounds)."""
    return jax.tree.map(lambda x: x if x.ndim == 0 else x[start:stop], rows)


def _obstacle_rows(query: Array, spheres: Spheres, loose: PointCloud | None, scenario, k: int, delta: Array,
                   count: int, hessian: str, sampling_margin: str, surface: str) -> BarrierRows:
    """:func:`multi_rows`' ``count`` rows over ``spheres`` (the valid ones) and the ``loose`` static points."""
    dtype = query.dtype
    unit = scenario.robot_sphere_unit
    chosen, _, _ = select_spheres(query, spheres, count + MULTI_EXTRA_SPHERES)
    valid = chosen.valid
    owner = chosen.owner
    row_delta = jnp.broadcast_to(jnp.asarray(delta, dtype), valid.shape)
    if surface == "body":  # the sphere itself: its centre, kept r + delta away
        point = chosen.center
        row_delta = row_delta + chosen.radius
    else:
        d2, _ = sphere_squared_distances(query, chosen, unit)
        slot = jnp.argmin(d2, axis=1)  # (S,)
        point = chosen.center + chosen.radius[:, None] * unit[slot]
        if scenario.static_sphere_centers is not None:  # a static sphere's stored point, fl(c + r u), as the cloud has it
            stored = scenario.static_cloud.points[jnp.maximum(chosen.static_index, 0) * unit.shape[0] + slot]
            point = jnp.where((chosen.static_index >= 0)[:, None], stored, point)
        if sampling_margin == "cover":
            row_delta = cover_delta(row_delta, chosen.radius, scenario.robot_sphere_cover_cos)
    if loose is not None:
        loose_d2 = barrier_lib.squared_distances(query, loose)
        index = jnp.argmin(loose_d2)
        point = jnp.concatenate([point, loose.points[index][None]])
        valid = jnp.concatenate([valid, jnp.any(loose.mask)[None]])
        owner = jnp.concatenate([owner, jnp.full((1,), k, jnp.int32)])
        row_delta = jnp.concatenate([row_delta, jnp.asarray(delta, dtype)[None]])
    exact = sum_of_squares(query - point)
    exact = jnp.where(valid, exact, EMPTY_CLOUD_SQUARED_DISTANCE)
    total = exact.shape[0]
    # the samples' rows by distance to the nearest point; the bodies' by clearance (radii differ)
    rank = exact if surface != "body" else jnp.sqrt(exact) - (row_delta - delta)
    order = jnp.argsort(rank)[:min(count, total)]
    point, exact, valid, owner, row_delta = point[order], exact[order], valid[order], owner[order], row_delta[order]
    if total < count:  # pad: fewer obstacles than rows
        pad = count - total
        row_delta = jnp.concatenate([row_delta, jnp.full((pad,), delta, dtype)])
        point = jnp.concatenate([point, jnp.broadcast_to(query, (pad, 3))])
        exact = jnp.concatenate([exact, jnp.full((pad,), EMPTY_CLOUD_SQUARED_DISTANCE, dtype)])
        valid = jnp.concatenate([valid, jnp.zeros((pad,), bool)])
        owner = jnp.concatenate([owner, jnp.full((pad,), k, jnp.int32)])
    row_hessian = "point" if surface == "body" else hessian  # |q - c|^2 has the Hessian 2 I
    info = jax.vmap(lambda p, d, s: barrier_lib.barrier_from_nearest(query, p, d, s, row_hessian))(point, exact,
                                                                                                   row_delta)
    return barrier_lib.rows_from_barriers(info, owner, k + 1, valid)
