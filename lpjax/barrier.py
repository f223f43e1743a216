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

from lpjax.cloud import PointCloud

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


HESSIANS = ("point", "plane")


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
    216 samples h(q + o) (216,) [m^2] (e.g. from :func:`lpjax.fit_samples.fit_minima` - delta^2)."""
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
