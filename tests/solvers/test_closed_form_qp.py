"""The closed-form CBF-QP against proxsuite (solutions and backward pass), optax, and properties."""

import jax
import jax.numpy as jnp
import numpy as np
import optax
import proxsuite
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lpjax.solvers.closed_form import solve_halfspace_qp

NUM_PROBLEMS = 10_000


def random_problems(count, dim, seed):
    """Random (k, a, b) with about half the constraints active, in float64."""
    rng = np.random.default_rng(seed)
    k = rng.normal(size=(count, dim)) * rng.choice([0.1, 1.0, 10.0], size=(count, 1))
    a = rng.normal(size=(count, dim)) * rng.choice([0.01, 1.0, 100.0], size=(count, 1))
    margin = rng.normal(size=count) * np.linalg.norm(a, axis=1)
    b = -np.einsum("ij,ij->i", a, k) + margin  # active where margin < 0
    return k, a, b


def proxsuite_solve(k, a, b, normalize=False):
    """proxsuite on H = I, g = -k, l = -b <= a.x. ``normalize`` passes the equivalent row a/|a|,
    b/|a|: proxsuite's stopping test is on the constraint value, so a short row a would
    otherwise loosen the solution accuracy by 1/|a|."""
    if normalize:
        norm = np.linalg.norm(a)
        a, b = a / norm, b / norm
    qp = proxsuite.proxqp.dense.QP(k.size, 0, 1)
    qp.settings.eps_abs = 1e-12
    qp.settings.eps_rel = 1e-14
    qp.settings.max_iter = 10_000
    qp.init(np.eye(k.size), -k, None, None, a[None, :], np.array([-b]), np.array([1e20]))
    qp.solve()
    assert qp.results.info.status == proxsuite.proxqp.QPSolverOutput.PROXQP_SOLVED
    return qp


@pytest.mark.parametrize("dim", [2, 3])
def test_solution_matches_proxsuite(dim):
    k, a, b = random_problems(NUM_PROBLEMS, dim, seed=dim)
    ours = jax.jit(jax.vmap(solve_halfspace_qp))(k, a, b)
    solutions = np.asarray(ours.solution)
    multipliers = np.asarray(ours.multiplier)
    worst = 0.0
    for i in range(NUM_PROBLEMS):
        qp = proxsuite_solve(k[i], a[i], b[i], normalize=True)
        scale = max(1.0, np.abs(k[i]).max())
        worst = max(worst, np.abs(qp.results.x - solutions[i]).max() / scale)
        # proxsuite reports the multiplier of l <= Cx as -z (here of the row scaled by 1/|a|)
        np.testing.assert_allclose(
            -qp.results.z[0] / np.linalg.norm(a[i]), multipliers[i], rtol=1e-7, atol=1e-9
        )
    assert worst < 1e-9, worst
    assert 0.3 < np.mean(np.asarray(ours.active)) < 0.7


def test_gradients_match_proxsuite_backward():
    dim = 3
    k, a, b = random_problems(2_000, dim, seed=11)
    rng = np.random.default_rng(12)
    weights = rng.normal(size=(k.shape[0], dim))

    def loss(k_, a_, b_, w_):
        return w_ @ solve_halfspace_qp(k_, a_, b_).solution

    grads = jax.jit(jax.vmap(jax.grad(loss, argnums=(0, 1, 2))))(k, a, b, weights)
    margins = np.abs(np.einsum("ij,ij->i", a, k) + b) / np.linalg.norm(a, axis=1)
    checked = 0
    for i in range(k.shape[0]):
        if margins[i] < 1e-6:  # at the kink the two one-sided gradients differ; skip exact ties
            continue
        qp = proxsuite_solve(k[i], a[i], b[i])
        proxsuite.proxqp.dense.compute_backward(qp, np.concatenate([weights[i], [0.0]]), 1e-13, 1e-12, 1e-12)
        data = qp.model.backward_data
        scale = max(1.0, np.abs(weights[i]).max())
        # L(x(g = -k, C = a, l = -b)): dL/dk = -dL/dg, dL/da = dL/dC, dL/db = -dL/dl
        np.testing.assert_allclose(grads[0][i], -data.dL_dg, atol=1e-6 * scale, rtol=1e-6)
        np.testing.assert_allclose(grads[1][i], data.dL_dC[0], atol=1e-6 * scale, rtol=1e-6)
        np.testing.assert_allclose(grads[2][i], -data.dL_dl[0], atol=1e-6 * scale, rtol=1e-6)
        checked += 1
    assert checked > 1_900


def test_matches_optax_halfspace_projection():
    k, a, b = random_problems(1_000, 3, seed=5)
    ours = jax.vmap(solve_halfspace_qp)(k, a, b).solution
    # optax projects onto <c, y> <= d; a.u + b >= 0  <=>  <-a, u> <= b
    theirs = jax.vmap(optax.projections.projection_halfspace)(k, -a, b)
    np.testing.assert_allclose(ours, theirs, rtol=1e-12, atol=1e-12)


# XLA on CPU flushes subnormals to zero, so they are left out of the inputs
finite = st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False, allow_subnormal=False)


@settings(max_examples=300, deadline=None)
@given(st.lists(finite, min_size=3, max_size=3), st.lists(finite, min_size=3, max_size=3), finite)
def test_constraint_holds_whenever_feasible(k, a, b):
    k, a = np.array(k), np.array(a)
    sol = solve_halfspace_qp(jnp.asarray(k), jnp.asarray(a), jnp.asarray(b))
    if bool(sol.feasible):
        u = np.asarray(sol.solution)
        scale = np.abs(a).max() * max(1.0, np.abs(k).max()) + abs(b) + 1.0
        assert a @ u + b >= -1e-12 * scale
        # and it is the nearest such point: the correction is along a, never larger than needed
        assert float(sol.multiplier) >= 0.0
    else:
        assert np.all(np.asarray(sol.solution) == k)


@pytest.mark.parametrize("dtype", [jnp.float32, jnp.float64])
def test_gradients_finite_at_degenerate_and_boundary(dtype):
    def loss(k, a, b):
        return jnp.sum(solve_halfspace_qp(k, a, b).solution ** 2)

    grad = jax.grad(loss, argnums=(0, 1, 2))
    k = jnp.array([1.0, -2.0, 0.5], dtype)
    cases = [
        (k, jnp.zeros(3, dtype), jnp.asarray(-1.0, dtype)),  # |a| = 0, infeasible
        (k, jnp.zeros(3, dtype), jnp.asarray(1.0, dtype)),  # |a| = 0, feasible
        (k, jnp.full(3, 1e-30, dtype), jnp.asarray(-1.0, dtype)),  # |a| -> 0
        (k, jnp.full(3, 1e-6, dtype), jnp.asarray(-1.0, dtype)),
        (k, jnp.array([1.0, 0.0, 0.0], dtype), jnp.asarray(-1.0, dtype)),  # exactly on the boundary
    ]
    for args in cases:
        for g in grad(*args):
            assert np.all(np.isfinite(np.asarray(g))), args
        assert np.all(np.isfinite(np.asarray(solve_halfspace_qp(*args).solution)))


def test_gradient_matches_finite_differences():
    k, a, b = random_problems(50, 3, seed=7)

    def loss(k_, a_, b_):
        return jnp.sum(jnp.sin(solve_halfspace_qp(k_, a_, b_).solution))

    for i in range(50):
        g = jax.grad(loss, argnums=(0, 1, 2))(k[i], a[i], b[i])
        eps = 1e-6
        for j in range(3):
            e = np.zeros(3)
            e[j] = eps
            fd_k = (loss(k[i] + e, a[i], b[i]) - loss(k[i] - e, a[i], b[i])) / (2 * eps)
            fd_a = (loss(k[i], a[i] + e, b[i]) - loss(k[i], a[i] - e, b[i])) / (2 * eps)
            np.testing.assert_allclose(g[0][j], fd_k, rtol=1e-5, atol=1e-6)
            np.testing.assert_allclose(g[1][j], fd_a, rtol=1e-5, atol=1e-6 * (1 + abs(float(g[1][j]))))
