"""The single-constraint CBF-QP in closed form.

    u* = argmin_u  1/2 |u - k|^2   s.t.  a . u + b >= 0

has the exact solution u* = k + lam a with lam = max(0, -(a . k + b)) / |a|^2 (the Euclidean
projection of k onto the half-space). No solver loop: exact to rounding and differentiable.

Guards keep values and gradients finite everywhere: for |a|^2 below a tiny threshold the
constraint no longer depends on u; then u* = k, and the problem is reported infeasible when
b < 0. At the active/inactive boundary the gradient is the one-sided one JAX picks for max.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
from jax import Array


class HalfspaceQPSolution(NamedTuple):
    """solution u* (n,); multiplier lam >= 0 (the KKT multiplier of the constraint);
    active: the constraint binds; feasible: some u satisfies it."""

    solution: Array
    multiplier: Array
    active: Array
    feasible: Array


def degenerate_normal_threshold(dtype) -> float:
    """|a|^2 below which the constraint is treated as independent of u (eps**3 of ``dtype``)."""
    return float(jnp.finfo(dtype).eps) ** 3


def solve_halfspace_qp(nominal: Array, normal: Array, offset: Array) -> HalfspaceQPSolution:
    """Solve min 1/2 |u - nominal|^2 s.t. normal . u + offset >= 0 exactly. Shapes (n,), (n,), ()."""
    normal_sq = normal @ normal
    usable = normal_sq > degenerate_normal_threshold(normal.dtype)
    safe_normal_sq = jnp.where(usable, normal_sq, 1.0)
    violation = -(normal @ nominal + offset)
    multiplier = jnp.where(usable, jnp.maximum(violation, 0.0) / safe_normal_sq, 0.0)
    solution = nominal + multiplier * normal
    return HalfspaceQPSolution(
        solution=solution,
        multiplier=multiplier,
        active=usable & (violation > 0),
        feasible=usable | (offset >= 0),
    )
