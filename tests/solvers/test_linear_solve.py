"""lpjax.solvers.linear_solve: Gaussian elimination in plain JAX ops against numpy's LAPACK solve and the
implicit derivative of the solution."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from lpjax.solvers import linear_solve


@pytest.mark.parametrize("n", [1, 2, 5, 16, 64])
def test_solve_matches_numpy_on_random_and_pivot_needing_systems(n):
    rng = np.random.default_rng(n)
    for trial in range(20):
        a = rng.normal(size=(n, n))
        if trial % 2 and n > 1:  # a zero leading entry: needs the row swap
            a[0, 0] = 0.0
        b = rng.normal(size=n)
        x = np.asarray(jax.jit(linear_solve.solve)(jnp.asarray(a), jnp.asarray(b)))
        expected = np.linalg.solve(a, b)
        np.testing.assert_allclose(x, expected, rtol=1e-9 * np.linalg.cond(a), atol=1e-12 * np.linalg.cond(a))


def test_solve_gradient_matches_the_implicit_derivative():
    rng = np.random.default_rng(3)
    a, b, w = (jnp.asarray(v) for v in (rng.normal(size=(6, 6)) + 3 * np.eye(6), rng.normal(size=6), rng.normal(size=6)))
    grad_a, grad_b = jax.grad(lambda a, b: w @ linear_solve.solve(a, b), argnums=(0, 1))(a, b)
    # d(w.x) = lambda . (db - dA x), lambda = A^-T w
    lam = np.linalg.solve(np.asarray(a).T, np.asarray(w))
    x = np.linalg.solve(np.asarray(a), np.asarray(b))
    np.testing.assert_allclose(np.asarray(grad_b), lam, rtol=1e-10)
    np.testing.assert_allclose(np.asarray(grad_a), -np.outer(lam, x), rtol=1e-10)


@pytest.mark.parametrize("n", [1, 3, 12, 40])
def test_cholesky_matches_numpy_and_solves(n):
    rng = np.random.default_rng(10 + n)
    for _ in range(10):
        m = rng.normal(size=(n, n))
        a = m @ m.T + 1e-2 * np.eye(n)
        b = rng.normal(size=n)
        factor = np.asarray(jax.jit(linear_solve.cholesky)(jnp.asarray(a)))
        np.testing.assert_allclose(factor, np.linalg.cholesky(a), rtol=1e-9, atol=1e-9 * np.abs(a).max())
        x = np.asarray(jax.jit(linear_solve.cholesky_solve)(jnp.asarray(factor), jnp.asarray(b)))
        np.testing.assert_allclose(x, np.linalg.solve(a, b), rtol=1e-8 * np.linalg.cond(a), atol=1e-10 * np.linalg.cond(a))
