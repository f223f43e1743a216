"""A dense convex QP with inequality constraints, solved by a fixed-iteration interior-point method.

    x* = argmin_x  1/2 x^T H x + g^T x   s.t.  C x <= d          H (n, n) PSD, C (m, n), d (m,)

Primal-dual interior point with Mehrotra's predictor-corrector (Nocedal & Wright, Numerical
Optimization, 2nd ed., s16.6): slacks s = d - C x > 0 and multipliers z > 0 follow the central
path s o z = sigma mu; each iteration solves the reduced Newton system

    (H + C^T diag(z / s) C) dx = rhs

once by Cholesky and reuses the factor for the predictor and the corrector. The iteration count
is static (``iterations``) so that a vmapped batch stays in lockstep; a problem that meets the
tolerance is frozen there (later iterations leave it unchanged), which keeps the converged
iterate exact and NaN-free while the rest of the batch goes on.

Numerics: the cost is scaled to O(1) by max(|H|, |g|); z / s is capped at 1e-2 / eps in the
reduced matrix so the Cholesky factor stays finite near the solution. After the last iteration
an active-set polish (rows with s < z taken as equalities, a few method-of-multipliers solves
started at the interior-point multipliers) replaces the iterate when the polished point passes
the KKT test (feasible, multipliers >= 0, stationary to ``tolerance``); this removes the
interior-point offset of weakly active rows.

Rows of C are scaled to unit norm inside (the feasible set and x* are unchanged; the returned
multipliers are those of the rows as given). ``mask`` drops rows (a dropped row is replaced by
the trivially satisfied 0 . x <= 1). Status after the last iteration:

- ``SOLVED``: relative primal and dual residuals below ``tolerance`` and the relative duality
  gap s^T z below ``gap_tolerance``;
- ``PRIMAL_INFEASIBLE``: not solved, and the scaled multipliers z / |z|_1 are a Farkas
  certificate (C^T z ~ 0, d^T z < 0) to ``infeasibility_tolerance``;
- ``MAX_ITERATIONS``: neither (e.g. too few iterations, or an unbounded problem);
- ``NON_FINITE``: a step was not finite (the last finite iterate is returned, flagged).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import Array

from lpjax.solvers import linear_solve  # not LAPACK: its batched kernels can hang two CPU devices (lpjax.solvers.linear_solve)

SOLVED = 0
MAX_ITERATIONS = 1
PRIMAL_INFEASIBLE = 2
NON_FINITE = 3
STATUS_NAMES = ("solved", "max_iterations", "primal_infeasible", "non_finite")

# fraction of the distance to the boundary s, z > 0 that a step may cover
_STEP_TO_BOUNDARY = 0.99
# method-of-multipliers iterations of the final polish
_POLISH_ITERATIONS = 4


class QPSolution(NamedTuple):
    """solution x (n,); multipliers z (m,) >= 0 of C x <= d (zero on masked rows); status () int
    (see the module doc); iterations () int: iterations taken before the problem froze (the
    static count if it never did); primal_residual, dual_residual, complementarity (): the
    final relative residuals of the scaled problem."""

    solution: Array
    multipliers: Array
    status: Array
    iterations: Array
    primal_residual: Array
    dual_residual: Array
    complementarity: Array


class _Iterate(NamedTuple):
    x: Array
    s: Array
    z: Array
    done: Array
    failed: Array
    iterations: Array


def default_tolerance(dtype) -> float:
    """Relative primal/dual residual tolerance: 1e-10 in float64, about 1e-4 in float32."""
    return max(1e-10, 1e3 * float(jnp.finfo(dtype).eps))


def default_gap_tolerance(dtype) -> float:
    """Relative duality-gap tolerance: 1e-12 in float64, about 1e-6 in float32. Tighter than the
    residuals: a weakly active row (small multiplier) keeps a slack of gap / multiplier, which
    is what the solution's accuracy depends on."""
    return max(1e-12, 10.0 * float(jnp.finfo(dtype).eps))


def _max_step(value: Array, step: Array) -> Array:
    """Largest alpha in [0, 1] with value + alpha * step >= 0 (value > 0)."""
    ratio = jnp.where(step < 0, -value / jnp.where(step < 0, step, -1.0), jnp.inf)
    return jnp.minimum(1.0, jnp.min(ratio, initial=jnp.inf))


def _residuals(h, g, c, d, it: _Iterate):
    """Dual r_d = Hx + g + C^T z, primal r_p = Cx + s - d, and their relative sizes and mu."""
    hx = h @ it.x
    ctz = c.T @ it.z
    cx = c @ it.x
    r_dual = hx + g + ctz
    r_primal = cx + it.s - d
    dual_scale = 1.0 + jnp.maximum(jnp.maximum(jnp.max(jnp.abs(hx)), jnp.max(jnp.abs(g))), jnp.max(jnp.abs(ctz)))
    primal_scale = 1.0 + jnp.maximum(jnp.max(jnp.abs(cx)), jnp.max(jnp.abs(d)))
    gap = jnp.sum(it.s * it.z)  # the duality gap when the residuals vanish
    objective_scale = 1.0 + jnp.abs(it.x @ (0.5 * hx + g))
    return (
        r_dual,
        r_primal,
        jnp.max(jnp.abs(r_primal)) / primal_scale,
        jnp.max(jnp.abs(r_dual)) / dual_scale,
        gap / objective_scale,
        gap / it.s.shape[0],
    )


class _ScaledProblem(NamedTuple):
    """The QP with unit-norm rows and an O(1) cost (x* unchanged): H (n, n), g (n,), C (m, n), d (m,);
    ``row_scale`` (m,) and ``cost_scale`` () turn its multipliers back into the original problem's."""

    h: Array
    g: Array
    c: Array
    d: Array
    row_scale: Array
    cost_scale: Array


def _scaled_problem(hessian, linear, constraint_matrix, constraint_bound, mask) -> _ScaledProblem:
    h = jnp.asarray(hessian)
    dtype = h.dtype
    g = jnp.asarray(linear, dtype)
    c = jnp.asarray(constraint_matrix, dtype)
    d = jnp.asarray(constraint_bound, dtype)
    # unit-norm rows; dropped rows and rows without any x-dependence (whose d is >= 0)
    # become 0 . x <= 1, which the slack s = 1 satisfies with z -> 0
    row_norm = jnp.linalg.norm(c, axis=1)
    tiny = jnp.finfo(dtype).tiny ** 0.5
    usable = mask & (row_norm > tiny)
    scale = jnp.where(usable, 1.0 / jnp.where(usable, row_norm, 1.0), 1.0)
    c = jnp.where(mask[:, None], c * scale[:, None], 0.0)
    d = jnp.where(mask, d * scale, 1.0)
    # a zero row with d < 0 stays (it is infeasible and the certificate will say so)
    d = jnp.where(mask & ~usable & (d >= 0), 1.0, d)

    # the cost scaled to O(1) (x* unchanged; multipliers scaled back on return)
    cost_scale = jnp.maximum(1.0, jnp.maximum(jnp.max(jnp.abs(h)), jnp.max(jnp.abs(g))))
    return _ScaledProblem(h / cost_scale, g / cost_scale, c, d, scale, cost_scale)


def _regularization(h: Array) -> Array:
    """A tiny proximal term that keeps the reduced matrix positive definite for PSD H and
    rank-deficient C; it only changes the Newton direction, never the residuals that define the solution."""
    h_scale = 1.0 + jnp.max(jnp.abs(h))
    return 1e3 * jnp.finfo(h.dtype).eps * h_scale


def _interior_point(qp: _ScaledProblem, iterations: int, tol, gap_tol) -> _Iterate:
    """Mehrotra predictor-corrector iterations (a fixed count, frozen once converged or non-finite)."""
    h, g, c, d = qp.h, qp.g, qp.c, qp.d
    dtype = h.dtype
    n, m = h.shape[0], c.shape[0]
    eye = jnp.eye(n, dtype=dtype)
    regularization = _regularization(h)
    weight_cap = 1e-2 / float(jnp.finfo(dtype).eps)

    # start: the minimiser of 1/2 x^T H x + g^T x + 1/2 |C x - d|^2, slacks and multipliers
    # pushed to at least 1 (rows have unit norm, so 1 is on the scale of x)
    x0 = linear_solve.solve(h + c.T @ c + regularization * eye, -g + c.T @ d)
    s0 = jnp.maximum(d - c @ x0, 1.0)
    z0 = jnp.ones((m,), dtype)
    start = _Iterate(x0, s0, z0, jnp.asarray(False), jnp.asarray(False), jnp.asarray(0, jnp.int32))

    def newton(factor, w, s, r_dual, r_primal, r_complementarity):
        """Direction for  H dx + C^T dz = -r_d,  C dx + ds = -r_p,  Z ds + S dz = -r_c."""
        rhs = -r_dual + c.T @ ((r_complementarity - w * s * r_primal) / s)
        dx = linear_solve.cholesky_solve(factor, rhs)
        c_dx = c @ dx
        dz = w * (c_dx + r_primal) - r_complementarity / s
        ds = -r_primal - c_dx
        return dx, ds, dz

    def step(_, it: _Iterate) -> _Iterate:
        r_dual, r_primal, primal_rel, dual_rel, mu_rel, mu = _residuals(h, g, c, d, it)
        converged = (primal_rel < tol) & (dual_rel < tol) & (mu_rel < gap_tol)
        # z / s of the active rows grows without bound; capped, the Cholesky factor stays
        # finite near the solution (the direction is then slightly inexact, the residuals not)
        w = jnp.minimum(it.z / it.s, weight_cap)
        reduced = h + (c.T * w) @ c + regularization * eye
        factor = linear_solve.cholesky(reduced)
        # predictor (affine scaling): aim at s o z = 0
        dx_a, ds_a, dz_a = newton(factor, w, it.s, r_dual, r_primal, it.s * it.z)
        alpha_a = jnp.minimum(_max_step(it.s, ds_a), _max_step(it.z, dz_a))
        mu_affine = jnp.mean((it.s + alpha_a * ds_a) * (it.z + alpha_a * dz_a))
        sigma = jnp.clip((mu_affine / mu) ** 3, 0.0, 1.0)
        # corrector: centring sigma mu and the second-order term ds_a o dz_a
        dx, ds, dz = newton(factor, w, it.s, r_dual, r_primal, it.s * it.z + ds_a * dz_a - sigma * mu)
        alpha = _STEP_TO_BOUNDARY * jnp.minimum(_max_step(it.s, ds), _max_step(it.z, dz))
        proposal = _Iterate(
            it.x + alpha * dx, it.s + alpha * ds, it.z + alpha * dz, it.done, it.failed, it.iterations + 1
        )
        finite = jnp.all(jnp.isfinite(proposal.x)) & jnp.all(jnp.isfinite(proposal.s)) & jnp.all(
            jnp.isfinite(proposal.z)
        )
        finite = finite & jnp.all(proposal.s > 0) & jnp.all(proposal.z > 0)
        frozen = it.done | converged | ~finite
        new = jax.tree.map(lambda old, prop: jnp.where(frozen, old, prop), it, proposal)
        return new._replace(done=frozen, failed=it.failed | (~it.done & ~converged & ~finite))

    return jax.lax.fori_loop(0, iterations, step, start)


class _Polished(NamedTuple):
    """The polish's candidate: x (n,), z (m,), its relative primal and dual residuals, and whether it
    passed the KKT test."""

    x: Array
    z: Array
    primal: Array
    dual: Array
    ok: Array


def _polish(qp: _ScaledProblem, mask: Array, final: _Iterate, tol) -> _Polished:
    """Guess the active set (s < z), solve the equality-constrained QP on it by the method of
    multipliers started at the interior-point multipliers, and test the result for KKT (feasible,
    multipliers >= 0, stationary; complementarity holds by construction). This removes the last
    interior-point offset of weakly active rows."""
    h, g, c, d = qp.h, qp.g, qp.c, qp.d
    eye = jnp.eye(h.shape[0], dtype=h.dtype)
    active = mask & (final.s < final.z)
    penalty = 1e3
    polish_factor = linear_solve.cholesky(h + penalty * (c.T * active) @ c + _regularization(h) * eye)
    polished_x, polished_z = final.x, jnp.where(active, final.z, 0.0)
    for _ in range(_POLISH_ITERATIONS):
        rhs = -g - c.T @ polished_z + penalty * c.T @ jnp.where(active, d, 0.0)
        polished_x = linear_solve.cholesky_solve(polish_factor, rhs)
        polished_z = jnp.where(active, polished_z + penalty * (c @ polished_x - d), 0.0)
    hx = h @ polished_x
    dual_scale = 1.0 + jnp.maximum(jnp.max(jnp.abs(hx)), jnp.max(jnp.abs(g)))
    polished_dual = jnp.max(jnp.abs(hx + g + c.T @ polished_z)) / dual_scale
    primal_scale = 1.0 + jnp.maximum(jnp.max(jnp.abs(c @ polished_x)), jnp.max(jnp.abs(d)))
    polished_primal = jnp.max(jnp.where(mask, c @ polished_x - d, 0.0)) / primal_scale
    polished_ok = (
        (polished_primal < tol)
        & (polished_dual < tol)
        & (jnp.min(polished_z) > -tol * (1.0 + jnp.max(jnp.abs(polished_z))))
        & jnp.all(jnp.isfinite(polished_x))
        & jnp.all(jnp.isfinite(polished_z))
    )
    return _Polished(polished_x, polished_z, polished_primal, polished_dual, polished_ok)


def solve_qp(
    hessian: Array,
    linear: Array,
    constraint_matrix: Array,
    constraint_bound: Array,
    mask: Array | None = None,
    *,
    iterations: int = 30,
    tolerance: float | None = None,
    gap_tolerance: float | None = None,
    infeasibility_tolerance: float = 1e-6,
) -> QPSolution:
    """Solve min 1/2 x^T H x + g^T x s.t. C x <= d. Shapes H (n, n), g (n,), C (m, n), d (m,),
    mask (m,) bool (True: the row counts). ``iterations`` (static): IPM iterations;
    ``tolerance``, ``gap_tolerance``: relative residual and duality-gap tolerances (defaults
    :func:`default_tolerance`, :func:`default_gap_tolerance`)."""
    dtype = jnp.asarray(hessian).dtype
    m = jnp.shape(constraint_matrix)[0]
    tol = default_tolerance(dtype) if tolerance is None else tolerance
    gap_tol = default_gap_tolerance(dtype) if gap_tolerance is None else gap_tolerance
    if mask is None:
        mask = jnp.ones((m,), bool)
    qp = _scaled_problem(hessian, linear, constraint_matrix, constraint_bound, mask)
    h, g, c, d = qp.h, qp.g, qp.c, qp.d

    final = _interior_point(qp, iterations, tol, gap_tol)
    _, _, primal_rel, dual_rel, mu_rel, _ = _residuals(h, g, c, d, final)
    solved = (primal_rel < tol) & (dual_rel < tol) & (mu_rel < gap_tol)

    polished = _polish(qp, mask, final, tol)
    use_polish = polished.ok & ~final.failed
    final = final._replace(
        x=jnp.where(use_polish, polished.x, final.x), z=jnp.where(use_polish, jnp.maximum(polished.z, 0.0), final.z)
    )
    solved = solved | use_polish
    primal_rel = jnp.where(use_polish, jnp.maximum(polished.primal, 0.0), primal_rel)
    dual_rel = jnp.where(use_polish, polished.dual, dual_rel)
    mu_rel = jnp.where(use_polish, 0.0, mu_rel)
    finite = ~final.failed & jnp.all(jnp.isfinite(final.x)) & jnp.all(jnp.isfinite(final.z))
    # Farkas: z >= 0 with C^T z = 0 and d^T z < 0 proves C x <= d empty
    z_unit = final.z / jnp.sum(final.z)
    certificate = (jnp.max(jnp.abs(c.T @ z_unit)) < infeasibility_tolerance) & (d @ z_unit < -infeasibility_tolerance)
    status = jnp.where(
        ~finite,
        NON_FINITE,
        jnp.where(solved, SOLVED, jnp.where(certificate, PRIMAL_INFEASIBLE, MAX_ITERATIONS)),
    ).astype(jnp.int32)
    multipliers = jnp.where(mask, final.z * qp.row_scale * qp.cost_scale, 0.0)
    return QPSolution(
        solution=final.x,
        multipliers=multipliers,
        status=status,
        iterations=final.iterations,
        primal_residual=primal_rel,
        dual_residual=dual_rel,
        complementarity=mu_rel,
    )
