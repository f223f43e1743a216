"""Barriers over a ray sensor's cloud (:class:`lpjax.sensing.sensors.SensedCloud`): the general cloud path.

A sensed cloud has no sampling pattern to screen (its points are wherever the rays hit), so every
search here is the direct one over its R slots (a few hundred to a few thousand): the nearest point
(:func:`lpjax.barriers.point_cloud.nearest_point`), the quadratic fit's 216 samples
(:func:`lpjax.barriers.point_cloud.barrier_quadratic_fit`), and, for ``cbf.barrier=softmin|multi``, the points
grouped by what they lie on (each point's obstacle label: robot j, or static sphere s), the grouping
that the exact sensor takes from its sampled spheres (:mod:`lpjax.barriers.composite`):

- :func:`nearest_rows`: the nearest point's row, naming its owner (``cbf.neighbor_motion``);
- :func:`multi_rows`: one nearest-point row per distinct obstacle seen, the ``count`` nearest;
- :func:`softmin_rows`: the soft-min h = -(1/kappa) log sum_j exp(-kappa h_j) over every return,
  with the same Hessian choices as the exact sensor's (each obstacle's own curvature, or exact).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax import Array

from lpjax.barriers import point_cloud as barrier_lib
from lpjax.barriers.point_cloud import EMPTY_CLOUD_SQUARED_DISTANCE, BarrierInfo, BarrierRows
from lpjax.sensing.cloud import PointCloud
from lpjax.sensing.sensors import SensedCloud, owners


def as_cloud(sensed: SensedCloud) -> PointCloud:
    return PointCloud(sensed.points, sensed.mask)


def nearest_barrier(query: Array, sensed: SensedCloud, delta: Array, derivatives: str, hessian: str,
                    d2: Array) -> tuple[BarrierInfo, Array]:
    """The nearest-point barrier at ``query`` (3,) and its slot () int: ``derivatives`` (static)
    ``"analytic"`` (``hessian`` as :func:`lpjax.barriers.point_cloud.barrier_from_nearest`) or ``"quadratic_fit"``
    (216 samples, each searched over the whole cloud). ``d2``: the slots' squared distances (R,)."""
    cloud = as_cloud(sensed)
    slot = jnp.argmin(d2)
    if derivatives == "analytic":
        point, nearest_d2 = barrier_lib.nearest_point(query, cloud, d2)
        return barrier_lib.barrier_from_nearest(query, point, nearest_d2, delta, hessian), slot
    if derivatives == "quadratic_fit":
        return barrier_lib.barrier_quadratic_fit(query, cloud, delta, d2), slot
    raise ValueError(f"fidelity.derivatives: {derivatives!r} is not one of ('analytic', 'quadratic_fit')")


def slot_owner(sensed: SensedCloud, slot: Array, num_robots: int) -> Array:
    """Whose point slot ``slot`` is: the robot's index, or ``num_robots`` (static, or an empty cloud)."""
    owner = owners(sensed.obstacle[slot], num_robots)
    return jnp.where(jnp.any(sensed.mask), owner, jnp.int32(num_robots))


def nearest_rows(info: BarrierInfo, owner: Array, num_robots: int) -> BarrierRows:
    """One row, the nearest point's, owned by ``owner`` ()."""
    return barrier_lib.rows_from_barriers(jax.tree.map(lambda x: x[None], info), owner[None], num_robots + 1)


def _by_obstacle(sensed: SensedCloud, d2: Array, num_obstacles: int) -> tuple[Array, Array]:
    """Per obstacle label (num_obstacles,): the smallest squared distance of its returns (inf: none) and
    that return's slot."""
    member = sensed.mask[:, None] & (sensed.obstacle[:, None] == jnp.arange(num_obstacles)[None, :])  # (R, O)
    table = jnp.where(member, d2[:, None], jnp.inf)
    return jnp.min(table, axis=0), jnp.argmin(table, axis=0)


def multi_rows(query: Array, sensed: SensedCloud, d2: Array, num_robots: int, num_obstacles: int, delta: Array,
               count: int, hessian: str) -> BarrierRows:
    """``count`` (static) nearest-point rows, one per distinct obstacle seen (the nearest first); fewer
    obstacles seen: the rest invalid. ``num_obstacles``: the labels, k robots + S static spheres."""
    nearest_d2, slot = _by_obstacle(sensed, d2, num_obstacles)
    order = jnp.argsort(nearest_d2)[:count] if num_obstacles >= count else jnp.concatenate(
        [jnp.argsort(nearest_d2), jnp.zeros((count - num_obstacles,), jnp.int32)])
    seen = jnp.isfinite(nearest_d2[order]) & (jnp.arange(count) < num_obstacles)
    points = jnp.where(seen[:, None], sensed.points[slot[order]], query[None, :])
    row_d2 = jnp.where(seen, nearest_d2[order], EMPTY_CLOUD_SQUARED_DISTANCE)
    info = jax.vmap(lambda p, d: barrier_lib.barrier_from_nearest(query, p, d, delta, hessian))(points, row_d2)
    owner = owners(jnp.where(seen, order, num_robots), num_robots)
    return barrier_lib.rows_from_barriers(info, owner, num_robots + 1, seen)


def softmin_rows(query: Array, sensed: SensedCloud, d2: Array, num_robots: int, num_obstacles: int, delta: Array,
                 kappa: Array, curvature: str = "obstacle") -> BarrierRows:
    """The soft-min barrier over every return as one row, split by owner; each point's Hessian 2 I (as
    the exact sensor's row, :func:`lpjax.barriers.composite.softmin_rows`, whose docstring derives the
    Hessian split: ``curvature`` ``"obstacle"`` drops the transfer of weight between obstacles,
    ``"exact"`` keeps it)."""
    dtype = query.dtype
    valid = sensed.mask
    d2_min = jnp.min(jnp.where(valid, d2, EMPTY_CLOUD_SQUARED_DISTANCE))
    e = jnp.where(valid, jnp.exp(-kappa * (jnp.where(valid, d2, d2_min) - d2_min)), 0.0)  # (R,)
    g = 2.0 * (query - sensed.points)  # (R, 3)
    label = jax.nn.one_hot(jnp.where(valid, sensed.obstacle, num_obstacles), num_obstacles + 1, dtype=dtype)[:, :-1]
    e0 = e @ label  # (O,)
    first = jnp.einsum("r,ro,ri->oi", e, label, g)
    second = jnp.einsum("r,ro,ri,rj->oij", e, label, g, g)
    own = 2.0 * e0[:, None, None] * jnp.eye(3, dtype=dtype)
    owner = jax.nn.one_hot(owners(jnp.arange(num_obstacles), num_robots), num_robots + 1, dtype=dtype)  # (O, k + 1)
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
    else:
        safe = jnp.where(e0 > 0, e0, 1.0)
        spread = second - first[:, :, None] * first[:, None, :] / safe[:, None, None]
        by_owner_hessian = jnp.einsum("so,sij->oij", owner, own - kappa * spread) / norm
        by_owner_moment = jnp.zeros_like(by_owner_hessian)
        hess = jnp.sum(by_owner_hessian, axis=0)
        row_kappa = jnp.zeros((), dtype)
    empty = total <= 0
    value = jnp.where(empty, EMPTY_CLOUD_SQUARED_DISTANCE - delta**2,
                      d2_min - delta**2 - jnp.log(jnp.where(empty, 1.0, total)) / kappa)
    return BarrierRows(value[None], gradient[None], hess[None], by_owner_gradient[None], by_owner_hessian[None],
                       by_owner_moment[None], row_kappa, (total > 0)[None])
