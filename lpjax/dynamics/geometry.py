"""Small geometric helpers shared by the plant and the controllers.

All functions act on the trailing axes and broadcast over nothing else: call them on a single
vector / matrix and batch with ``jax.vmap``.
"""

from __future__ import annotations

import jax.numpy as jnp
from jax import Array

#: A distance that stands for none [m]: the initial value of running minima, the clearance of a robot
#: with no static obstacle; reported as empty (NaN) when never updated.
NO_DISTANCE = 1e9


def hat(vector: Array) -> Array:
    """Skew-symmetric matrix of a 3-vector, ``hat(x) @ y == cross(x, y)``. Shape (3,) -> (3, 3)."""
    x, y, z = vector[0], vector[1], vector[2]
    zero = jnp.zeros_like(x)
    return jnp.stack(
        [jnp.stack([zero, -z, y]), jnp.stack([z, zero, -x]), jnp.stack([-y, x, zero])]
    )


def vee(matrix: Array) -> Array:
    """Inverse of :func:`hat` on the skew part of a (3, 3) matrix. Shape (3, 3) -> (3,)."""
    return jnp.stack([matrix[2, 1], matrix[0, 2], matrix[1, 0]])


def safe_norm(vector: Array, axis: int = -1) -> Array:
    """Euclidean norm whose gradient is finite (zero) at the zero vector."""
    squared = jnp.sum(vector * vector, axis=axis)
    positive = squared > 0
    return jnp.where(positive, jnp.sqrt(jnp.where(positive, squared, 1.0)), 0.0)


def orthonormality_error(rotation: Array) -> Array:
    """Frobenius norm of ``R^T R - I`` for a (3, 3) matrix: zero for a rotation."""
    gram = rotation.T @ rotation
    return jnp.linalg.norm(gram - jnp.eye(3, dtype=rotation.dtype))
