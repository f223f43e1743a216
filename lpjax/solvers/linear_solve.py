"""Small dense linear solves in plain JAX operations (no LAPACK custom call).

Why not ``jnp.linalg.solve``: on the CPU, XLA's LAPACK kernels (``lapack_sgetrf_ffi`` and the
like) split a batch over the intra-op thread pool and block until its tasks finish. The devices'
programs run on that same pool, so with two devices whose programs are both inside such a kernel
at once, each waits for a thread the other holds and neither returns (seen here, 2026-12-18, on
two CPU devices: the k-robot liveness set's batched solve in its ``lax.while_loop``, circle_swap
with 16 robots, and MPC-CBF's interior-point Cholesky, doorway 32 runs x 60 steps — both killed
after 300 s with the CPU idle, both threads waiting in ``jax::ParallelBatchMap``). Gaussian
elimination and Cholesky written as ``lax.fori_loop`` s of elementwise operations have no such
call; for the systems here (n <= 64) they cost O(n^3) flops per solve, as LAPACK does, and
differentiate like any loop of fixed length.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax import Array


def solve(matrix: Array, rhs: Array) -> Array:
    """x (n,) with ``matrix`` (n, n) x = ``rhs`` (n,): Gaussian elimination with partial pivoting
    (the largest remaining entry of each column), then back substitution. A singular matrix gives
    non-finite entries, as a zero pivot divides."""
    n = matrix.shape[-1]
    index = jnp.arange(n)

    def eliminate(column, state):
        a, b = state
        candidates = jnp.where(index >= column, jnp.abs(a[:, column]), -1.0)
        pivot_row = jnp.argmax(candidates)
        order = index.at[column].set(pivot_row).at[pivot_row].set(column)  # swap the two rows
        a, b = a[order], b[order]
        factors = jnp.where(index > column, a[:, column] / a[column, column], 0.0)
        return a - factors[:, None] * a[column][None, :], b - factors * b[column]

    upper, reduced = jax.lax.fori_loop(0, n, eliminate, (matrix, rhs))

    def substitute(step, x):
        row = n - 1 - step  # x's entries below ``row`` are solved, the others still 0
        return x.at[row].set((reduced[row] - upper[row] @ x) / upper[row, row])

    return jax.lax.fori_loop(0, n, substitute, jnp.zeros_like(rhs))


def cholesky(matrix: Array) -> Array:
    """The lower Cholesky factor L (n, n) of a symmetric positive definite ``matrix``, L L^T = matrix
    (column by column; a matrix that is not positive definite gives non-finite entries)."""
    n = matrix.shape[-1]
    index = jnp.arange(n)

    def column(j, factor):
        remainder = matrix[:, j] - factor @ factor[j]  # factor's columns >= j are still 0
        diagonal = jnp.sqrt(remainder[j])
        return factor.at[:, j].set(jnp.where(index > j, remainder / diagonal, jnp.where(index == j, diagonal, 0.0)))

    return jax.lax.fori_loop(0, n, column, jnp.zeros_like(matrix))


def cholesky_solve(factor: Array, rhs: Array) -> Array:
    """x (n,) with L L^T x = ``rhs`` for the lower factor L = ``factor`` (n, n) of :func:`cholesky`."""
    n = factor.shape[-1]

    def forward(row, y):  # L y = rhs; y's entries from ``row`` on still 0
        return y.at[row].set((rhs[row] - factor[row] @ y) / factor[row, row])

    y = jax.lax.fori_loop(0, n, forward, jnp.zeros_like(rhs))

    def backward(step, x):  # L^T x = y
        row = n - 1 - step
        return x.at[row].set((y[row] - factor[:, row] @ x) / factor[row, row])

    return jax.lax.fori_loop(0, n, backward, jnp.zeros_like(rhs))
