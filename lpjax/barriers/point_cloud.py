"""The point-cloud barrier h(q) = min_p |q - p|^2 - delta^2 and its derivatives.

Two ways to get the gradient and Hessian:

- :func:`barrier_analytic` -- from the nearest point p*: grad h = 2 (q - p*), hess h = 2 I
  (exact wherever the nearest point is unique);
- :func:`barrier_quadratic_fit` -- the released code's: h evaluated at 216 offsets
  {+-0.003, +-0.009, +-0.015}^3 around q (each with its own nearest point), a quadratic
  fitted by least squares in q-centred coordinates, grad h and hess h read off the fit; h itself
  stays the exact nearest-point value.

:func:`force_cbf_constraint` turns a barrier into the force-level second-order CBF constraint
a . F + b >= 0 of the double integrator, and :func:`velocity_cbf_constraint` into the
relative-degree-1 constraint of a velocity-controlled robot (paper eq. QP).
"""

from __future__ import annotations

import itertools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from lpjax.config.choices import (  # noqa: F401 (the choices of fidelity.hessian and cbf.*, declared there)
    BARRIERS, HESSIANS, MULTI_COUNTS, MULTI_ORDERS, NEIGHBOR_MOTIONS, ROW_BARRIERS, SAMPLING_MARGINS,
    SOFTMIN_CURVATURES,
)
from lpjax.sensing.cloud import PointCloud

#: Squared distance reported for an empty cloud [m^2]: large but finite so nothing overflows.
EMPTY_CLOUD_SQUARED_DISTANCE = 1e12

#: The released code's per-axis offsets of the fitting grid [m].
FIT_AXIS_OFFSETS = (-0.015, -0.009, -0.003, 0.003, 0.009, 0.015)


class BarrierInfo(NamedTuple):
    """Barrier at one query point. value h [m^2], gradient (3,) [m], hessian (3, 3) [-],
    nearest_point (3,) [m], clearance |q - p*| [m]."""

    value: Array
    gradient: Array
    hessian: Array
    nearest_point: Array
    clearance: Array


def check_barrier_derivatives(barrier: str, derivatives: str) -> None:
    """The composite barriers' rows are analytic: a ``cbf.barrier`` other than ``nearest`` needs
    ``fidelity.derivatives=analytic`` (the quadratic fit is the nearest-point barrier's). Raises ValueError;
    the one check behind :class:`lpjax.sim.types.SimConfig` and :class:`lpjax.sensing.perception.PerceptionSettings`
    (the command line's one-line message is the schema's rule)."""
    if barrier != "nearest" and derivatives != "analytic":
        raise ValueError(f"cbf.barrier={barrier}: needs fidelity.derivatives=analytic (the quadratic fit "
                         "is the nearest-point barrier's)")


def sum_of_squares(diff: Array) -> Array:
    """(x^2 + y^2) + z^2 over the last axis (3), in this fixed order whatever XLA fuses it with
    (a reduction's order may depend on the fusion), so every nearest-point search rounds alike."""
    x, y, z = diff[..., 0], diff[..., 1], diff[..., 2]
    return (x * x + y * y) + z * z


def squared_distances(query: Array, cloud: PointCloud) -> Array:
    """|q - p|^2 for every slot (N,), with masked slots at ``EMPTY_CLOUD_SQUARED_DISTANCE``."""
    d2 = sum_of_squares(cloud.points - query)
    return jnp.where(cloud.mask, d2, jnp.asarray(EMPTY_CLOUD_SQUARED_DISTANCE, d2.dtype))


def nearest_point(query: Array, cloud: PointCloud, d2: Array | None = None) -> tuple[Array, Array]:
    """Nearest valid point (3,) of ``cloud`` to ``query`` (3,) and its squared distance.

    Ties go to the lowest index. For an empty cloud the point is ``query`` itself and the
    squared distance is ``EMPTY_CLOUD_SQUARED_DISTANCE``. ``d2``: the
    :func:`squared_distances` of ``query``, when the caller already has them.
    """
    d2 = squared_distances(query, cloud) if d2 is None else d2
    index = jnp.argmin(d2)
    empty = ~jnp.any(cloud.mask)
    point = jnp.where(empty, query, cloud.points[index])
    return point, d2[index]


def barrier_value(query: Array, cloud: PointCloud, delta: Array) -> Array:
    """h(q) = min_p |q - p|^2 - delta^2 [m^2] over the valid points of ``cloud``."""
    return jnp.min(squared_distances(query, cloud)) - delta**2




def barrier_analytic(
    query: Array, cloud: PointCloud, delta: Array, hessian: str = "point", d2: Array | None = None
) -> BarrierInfo:
    """h and grad h = 2 (q - p*) from the nearest point p*, with one of two Hessians (static choice):

    - ``"point"``: 2 I, the exact Hessian of |q - p*|^2 for a fixed nearest point. Along a densely
      sampled surface the nearest point slides, and the min over points curves less than this
      (a convex surface at distance d with radius r curves as 2 d / (d + r) tangentially), so a
      CBF built on it over-predicts h'' and lets a robot sliding past an obstacle cut into it;
    - ``"plane"``: 2 n n^T with n = (q - p*)/|q - p*|, the Hessian of the squared distance to the
      tangent plane at p*: a lower bound for convex obstacles, hence conservative there.

    ``d2``: the :func:`squared_distances` of ``query``, when the caller already has them.
    """
    point, d2 = nearest_point(query, cloud, d2)
    return barrier_from_nearest(query, point, d2, delta, hessian)


def barrier_from_nearest(query: Array, point: Array, d2: Array, delta: Array, hessian: str = "point") -> BarrierInfo:
    """:func:`barrier_analytic` from a nearest point (3,) already found and its squared distance d2 ()."""
    dtype = query.dtype
    offset = query - point
    if hessian == "point":
        hess = 2.0 * jnp.eye(3, dtype=dtype)
    elif hessian == "plane":
        safe_d2 = jnp.where(d2 > 0, d2, 1.0)
        hess = jnp.where(d2 > 0, 2.0 * jnp.outer(offset, offset) / safe_d2, 2.0 * jnp.eye(3, dtype=dtype))
    else:
        raise ValueError(f"cbf.hessian: {hessian!r} is not one of {HESSIANS}")
    return BarrierInfo(
        value=d2 - delta**2,
        gradient=2.0 * offset,
        hessian=hess,
        nearest_point=point,
        clearance=jnp.sqrt(d2),
    )


def fit_offsets() -> np.ndarray:
    """The 216 offsets (216, 3) of the released code's fitting grid, float64."""
    return np.array(list(itertools.product(FIT_AXIS_OFFSETS, repeat=3)), dtype=np.float64)


def quadratic_features(offsets: np.ndarray) -> np.ndarray:
    """Design matrix (n, 10) of a full quadratic in 3-D: x^2, y^2, z^2, xy, xz, yz, x, y, z, 1."""
    x, y, z = offsets[:, 0], offsets[:, 1], offsets[:, 2]
    return np.stack([x * x, y * y, z * z, x * y, x * z, y * z, x, y, z, np.ones_like(x)], axis=1)


def quadratic_fit_operator(offsets: np.ndarray | None = None) -> np.ndarray:
    """Least-squares operator (10, n): coefficients = operator @ h(q + offsets)."""
    offsets = fit_offsets() if offsets is None else offsets
    return np.linalg.pinv(quadratic_features(offsets))


def quadratic_derivatives(coefficients: Array) -> tuple[Array, Array]:
    """Gradient (3,) and Hessian (3, 3) at the centre of the fitted quadratic (10 coefficients)."""
    c = coefficients
    hessian = jnp.stack(
        [
            jnp.stack([2 * c[0], c[3], c[4]]),
            jnp.stack([c[3], 2 * c[1], c[5]]),
            jnp.stack([c[4], c[5], 2 * c[2]]),
        ]
    )
    return c[6:9], hessian


def barrier_quadratic_fit(query: Array, cloud: PointCloud, delta: Array, d2: Array | None = None) -> BarrierInfo:
    """h exact, grad h and hess h from the released code's 216-point local quadratic fit.

    ``d2``: the :func:`squared_distances` of ``query``, when the caller already has them."""
    offsets = jnp.asarray(fit_offsets(), query.dtype)
    samples = jax.vmap(lambda q: barrier_value(q, cloud, delta))(query + offsets)
    point, d2 = nearest_point(query, cloud, d2)
    return barrier_from_fit_samples(point, d2, delta, samples)


def barrier_from_fit_samples(point: Array, d2: Array, delta: Array, samples: Array) -> BarrierInfo:
    """:func:`barrier_quadratic_fit` from the nearest point (3,), its squared distance d2 () and the
    216 samples h(q + o) (216,) [m^2] (e.g. from :func:`lpjax.barriers.fit_samples.fit_minima` - delta^2)."""
    operator = jnp.asarray(quadratic_fit_operator(), samples.dtype)
    gradient, hessian = quadratic_derivatives(operator @ samples)
    return BarrierInfo(
        value=d2 - delta**2, gradient=gradient, hessian=hessian, nearest_point=point, clearance=jnp.sqrt(d2)
    )


def force_cbf_constraint(
    barrier: BarrierInfo, velocity: Array, mass: Array, gravity: Array, alpha0: Array, alpha1: Array
) -> tuple[Array, Array]:
    """Second-order CBF on the force F of v' = F / m - g e3: returns (a (3,), b) of a . F + b >= 0.

    Lf h = grad h . v, Lf^2 h = v^T hess h v - g grad h . e3, Lg Lf h = grad h / m, and
    h'' + alpha1 h' + alpha0 h >= 0 reads  (grad h / m) . F + Lf^2 h + alpha1 Lf h + alpha0 h >= 0.
    """
    grad = barrier.gradient
    lf_h = grad @ velocity
    lf2_h = velocity @ barrier.hessian @ velocity - gravity * grad[2]
    return grad / mass, lf2_h + alpha1 * lf_h + alpha0 * barrier.value


def velocity_cbf_constraint(barrier: BarrierInfo, alpha: Array) -> tuple[Array, Array]:
    """First-order CBF on a commanded velocity u (q' = u): returns (grad h, alpha h) of grad h . u + alpha h >= 0."""
    return barrier.gradient, alpha * barrier.value


class BarrierRows(NamedTuple):
    """m barrier rows for the force-level CBF (``cbf.barrier=softmin`` or ``multi``, or any barrier with
    ``cbf.neighbor_motion=velocity``), each split by the owner of its points so that the owners'
    velocities can enter h': O = k + 1 owners, the robots by index, then the static obstacles (index k).

    value (m,) [m^2]; gradient (m, 3) [m]; hessian (m, 3, 3) [-]; owner_gradient (m, O, 3) [m]: the
    part of the gradient from each owner's points (sum_j w_j g_j over them, g_j = 2 (q - p_j));
    owner_hessian (m, O, 3, 3): their sum_j w_j H_j; owner_moment (m, O, 3, 3) [m^2]: their
    sum_j w_j g_j g_j^T; kappa () [1/m^2]: the soft-min sharpness (0 for rows of single points, whose
    hessian is then the one owner's); valid (m,) bool (an invalid row is always satisfied)."""

    value: Array
    gradient: Array
    hessian: Array
    owner_gradient: Array
    owner_hessian: Array
    owner_moment: Array
    kappa: Array
    valid: Array


def rows_from_barriers(info: BarrierInfo, owner: Array, owners: int, valid: Array | None = None) -> BarrierRows:
    """Rows of nearest-point barriers (``info`` with leading axis m) whose point belongs to ``owner``
    (m,) int (of ``owners`` = k + 1)."""
    onehot = jax.nn.one_hot(owner, owners, dtype=info.value.dtype)  # (m, O)
    g = info.gradient
    m = g.shape[0]
    valid = jnp.ones((m,), bool) if valid is None else valid
    return BarrierRows(
        value=info.value,
        gradient=g,
        hessian=info.hessian,
        owner_gradient=onehot[:, :, None] * g[:, None, :],
        owner_hessian=onehot[:, :, None, None] * info.hessian[:, None],
        owner_moment=onehot[:, :, None, None] * (g[:, :, None] * g[:, None, :])[:, None],
        kappa=jnp.zeros((), g.dtype),
        valid=valid,
    )


#: The plane z = 0 of fidelity.planar_clamp: P = diag(1, 1, 0).
_IN_PLANE = np.array([1.0, 1.0, 0.0])


def barrier_in_plane(barrier: BarrierInfo) -> BarrierInfo:
    """The derivatives of h restricted to the plane z = 0 (``cbf.in_plane``): P grad h, P hess h P.

    Why: the planar clamp resets z after every sub-step but keeps v_z, so a constraint whose gradient
    has a z part (the nearest sample of a sphere grid lies off z = 0 unless the grid has an equator
    ring) counts on a vertical escape the plant never makes. For z held at 0 these are the exact
    derivatives of h(x, y, 0)."""
    plane = jnp.asarray(_IN_PLANE, barrier.gradient.dtype)
    return barrier._replace(gradient=barrier.gradient * plane, hessian=barrier.hessian * plane[:, None] * plane)


def rows_in_plane(rows: BarrierRows) -> BarrierRows:
    """:func:`barrier_in_plane` for every row and owner part of ``rows``."""
    plane = jnp.asarray(_IN_PLANE, rows.gradient.dtype)
    square = plane[:, None] * plane
    return rows._replace(gradient=rows.gradient * plane, hessian=rows.hessian * square,
                         owner_gradient=rows.owner_gradient * plane, owner_hessian=rows.owner_hessian * square,
                         owner_moment=rows.owner_moment * square)


def row_rates(rows: BarrierRows, velocity: Array, owner_velocities: Array | None) -> Array:
    """h' (m,) [m^2/s] of each row: grad h . v with every point fixed (``owner_velocities`` None), else
    sum_o G_o . (v - v_o), each point moving with its owner (see :func:`force_cbf_rows`)."""
    if owner_velocities is None:
        return rows.gradient @ velocity
    return jnp.einsum("moi,oi->m", rows.owner_gradient, velocity[None, :] - owner_velocities)


def neighbor_margin_rows(rows: BarrierRows, robot_velocities: Array, delta: Array, control_dt: Array) -> BarrierRows:
    """Rows whose points are another robot's with delta grown by that robot's approach over one control
    step (``cbf.neighbor_motion=margin``); rows of one owner each (nearest or multi), others unchanged.

    For a row of robot j's sphere, nearest point p, n = (q - p) / |q - p| and margin
    m = max(0, v_j . n) control_dt [m] (how far robot j comes towards this robot in a step at its
    velocity), h = |q - p|^2 - (delta + m)^2 = value - (2 delta m + m^2). The gradient and Hessian are
    unchanged (m is held over the step: the points are fixed, as with ``none``).

    Why: with the neighbour's points fixed for the step, its move carries a contact up to one step of
    its motion inside the boundary; growing delta by that move closes the gap without the neighbour's
    velocity in h' and h'' (``velocity``), which makes both robots brake for the whole closing speed and
    push each other into the walls. robot_velocities (k, 3) [m/s]; delta [m]; control_dt [s]."""
    robots = robot_velocities.shape[0]
    owner_norm = jnp.linalg.norm(rows.owner_gradient, axis=-1)  # (m, O): one owner's part is nonzero
    owner = jnp.argmax(owner_norm, axis=-1)
    robot_row = rows.valid & (owner < robots) & (jnp.max(owner_norm, axis=-1) > 0)
    gradient = jnp.take_along_axis(rows.owner_gradient, owner[:, None, None], axis=1)[:, 0]  # 2 (q - p)
    normal = gradient / jnp.maximum(jnp.linalg.norm(gradient, axis=-1, keepdims=True), 1e-12)
    approach = jnp.sum(robot_velocities[jnp.minimum(owner, robots - 1)] * normal, axis=-1)
    margin = jnp.where(robot_row, jnp.maximum(approach, 0.0) * control_dt, 0.0)
    return rows._replace(value=rows.value - margin * (2.0 * delta + margin))


def most_urgent_rows(rows: BarrierRows, velocity: Array, owner_velocities: Array | None, alpha1: Array,
                     count: int) -> BarrierRows:
    """The ``count`` rows (static) of smallest first-order condition psi = h' + (alpha1 / 2) h
    (``cbf.multi_order=urgency``), most urgent first; invalid rows last.

    Why this order: the force-level condition h'' + alpha1 h' + alpha0 h >= 0 keeps h >= 0 only from
    states where psi_1 = h' + p h >= 0 (p a root of s^2 + alpha1 s + alpha0; alpha1 / 2 for the
    paper's double root alpha1^2 = 4 alpha0). A row that enters the constraint with psi_1 < 0 -- an
    obstacle approached fast that was not yet among the nearest -- can no longer be kept safe, which
    is how the nearest-m choice loses a wall the robot is pushed towards. Ranking by psi lets such an
    obstacle in while its psi is still positive, as long as fewer than ``count`` others are more urgent."""
    psi = row_rates(rows, velocity, owner_velocities) + 0.5 * alpha1 * rows.value
    psi = jnp.where(rows.valid, psi, jnp.inf)
    order = jnp.argsort(psi)[:count]
    return jax.tree.map(lambda x: x if x.ndim == 0 else x[order], rows)


def force_cbf_rows(rows: BarrierRows, velocity: Array, owner_velocities: Array | None, mass: Array, gravity: Array,
                   alpha0: Array, alpha1: Array, reciprocal: bool = False, braking_split: bool = False
                   ) -> tuple[Array, Array]:
    """:func:`force_cbf_constraint` for each row: (A (m, 3), b (m,)) of A F + b >= 0.

    ``owner_velocities`` None (``cbf.neighbor_motion=none``): every point is treated as fixed, so
    h' = grad h . v and h'' = v^T hess h v + grad h . (F / m - g e3), as :func:`force_cbf_constraint`.

    ``owner_velocities`` (O, 3) [m/s] (``velocity``; the static owner's is zero): each point moves with
    its owner at constant velocity over the step (the owner's acceleration is unknown to this robot
    and taken as zero). With u_o = v - v_o the velocity relative to owner o, for each row

        h'  = sum_o G_o . u_o                                           (G_o: owner_gradient)
        h'' = sum_o u_o^T P_o u_o - kappa (sum_o u_o^T M_o u_o - h'^2) + grad h . (F / m - g e3)

    (P_o: owner_hessian, M_o: owner_moment) -- for a nearest-point row of robot j's sphere simply
    h' = 2 (q - p) . (v - v_j), h'' = (v - v_j)^T H (v - v_j) + 2 (q - p) . (F / m - g e3); for the
    soft-min the exact second derivative of -(1/kappa) log sum exp(-kappa h_j) when each p_j moves at
    its owner's velocity. The constraint is  (grad h / m) . F + [h'' - grad h . F / m] + alpha1 h'
    + alpha0 h >= 0. Invalid rows are (0, 1): always satisfied.

    Why relative velocity: with the other robot fixed (``none``) a robot brakes only for its own
    approach, and the neighbour's move over the step carries contacts about one step inside the
    boundary. With it, each robot of a pair brakes for the whole closing speed; what neither can
    know is the other's acceleration over the step (taken as zero): when the drift
    h''|_{F=mg e3} + alpha1 h' + alpha0 h is positive both may still accelerate towards each other
    by up to that drift, so the pair's joint condition holds only up to it.

    ``reciprocal`` (static, ``cbf.neighbor_motion=reciprocal``; rows of one owner each: nearest or
    multi): a row of another robot's sphere keeps half of the pair's drift,
    (grad h / m) . F - grad h . g e3 + (1/2) [u^T H u + alpha1 h' + alpha0 h] >= 0. For two robots that
    both run it, the sum of their two rows (grad h_ji = -grad h_ij for the pair's nearest points) is
    the pair's condition on the relative acceleration, grad h . (a_i - a_j) + u^T H u + alpha1 h' +
    alpha0 h >= 0, so neither needs the other's acceleration, and neither brakes for the whole closing
    speed (with ``velocity`` both do, twice what the pair needs, and push each other sideways into
    the walls). Static rows keep the whole drift.

    ``braking_split`` (static, ``cbf.neighbor_motion=reciprocal_braking``): the same pair condition split
    otherwise -- each robot keeps the damping term of its own velocity and half of the rest,

        (grad h / m) . F - grad h . g e3 + alpha1 grad h . v_i + (1/2) [u^T H u + alpha0 h] >= 0,

    the two rows again adding up to the pair's condition (alpha1 grad h . (v_i - v_j) is alpha1 h'). Why:
    with this split braking at rate alpha1, a_i = -alpha1 v_i, meets every row at once -- the robot rows
    read (1/2) [u^T H u + alpha0 h], the static rows v^T H v + alpha0 h, both >= 0 while h >= 0 and H is
    positive semidefinite (2 I, 2 n n^T) -- so a robot squeezed between neighbours, or pushed towards a
    wall, always has a force that meets all its rows (the half split does not: circle_swap with 8 robots,
    2,000 infeasible steps in 32 runs). When some h < 0 already the rows can conflict; the command then
    brakes (:func:`lpjax.barriers.braking.braking_force` at rate alpha1).
    """
    grad = rows.gradient
    lf_h = row_rates(rows, velocity, owner_velocities)
    if owner_velocities is None:
        lf2_h = jnp.einsum("i,mij,j->m", velocity, rows.hessian, velocity)
    else:
        relative = velocity[None, :] - owner_velocities  # (O, 3)
        curvature = jnp.einsum("oi,moij,oj->m", relative, rows.owner_hessian, relative)
        spread = jnp.einsum("oi,moij,oj->m", relative, rows.owner_moment, relative) - lf_h**2
        lf2_h = curvature - rows.kappa * spread
    drift = lf2_h + alpha1 * lf_h + alpha0 * rows.value
    if reciprocal or braking_split:  # a row of another robot keeps its share (the owners: robots, then static)
        robot_row = jnp.any(rows.owner_gradient[:, :-1] != 0, axis=(1, 2))
        # braking_split: the damping of its own velocity, half of the rest (braking at alpha1 meets it)
        share = (0.5 * (lf2_h + alpha0 * rows.value) + alpha1 * (grad @ velocity)) if braking_split else 0.5 * drift
        drift = jnp.where(robot_row, share, drift)
    normals = jnp.where(rows.valid[:, None], grad / mass, 0.0)
    offsets = jnp.where(rows.valid, drift - gravity * grad[:, 2], 1.0)
    return normals, offsets
