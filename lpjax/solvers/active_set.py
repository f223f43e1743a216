"""A small QP solved exactly by enumerating active sets (the multi-row CBF-QP on the force).

    u* = argmin_u  1/2 |u - k|^2   s.t.  A u + b >= 0,      A (m, n), b (m,), m small (<= 4)

Why enumeration is exact. u* is the Euclidean projection of k onto the polyhedron P = {A u + b >= 0}.
By the KKT conditions u* - k = A_S^T lam with lam >= 0 on its active set S; by Caratheodory's theorem
for cones the same vector is a nonnegative combination of a linearly independent subset S' of S, so
u* is also the projection of k onto the affine set {A_S' u + b_S' = 0}, |S'| <= min(m, n). For every
subset S of at most min(m, n) rows whose rows are independent, the candidate

    u_S = k + A_S^T lam_S,   (A_S A_S^T) lam_S = -(A_S k + b_S)

is computed in closed form (a Gram-Schmidt QR of the <= 3 rows: A_S^T = Q R, u_S = k - Q z,
R^T z = A_S k + b_S, lam_S = -R^{-1} z). Every primal-feasible candidate lies in P, so its cost is at
least the optimum, and u_{S'} attains it: u* is the primal-feasible candidate of least cost (no test
of the multipliers' signs is needed, which keeps degenerate problems -- duplicate, parallel or zero
rows, several multiplier vectors for one u* -- exact). Subsets of more than n rows are dependent and
are not enumerated; with n = 3 and m = 4 that drops 1 of the 2^4 subsets.

Numerical thresholds (``dtype``'s eps): a row counts as dependent on the previous rows of its subset
when its component orthogonal to them is below eps^(1/3) of its length (the solve then has at most
eps^(2/3) relative error); a candidate is primal feasible when every row holds within
16 eps^(2/3) (|a_r| (|u| + |k|) + |b_r|). When no candidate is feasible the problem is reported
infeasible and the candidate with the least total relative violation (the sum over rows, each relative
to that scale) is returned -- the documented fallback; an exactly infeasible problem (e.g. a zero row with b < 0, or two
opposite rows that cannot both hold) always takes it. A problem whose optimum needs two rows closer to
parallel than eps^(1/3) also takes it, then within that angle of the optimum, and is still reported
feasible when the violation is below eps^(1/3) of the scale.

Everything is fixed-shape and branch-free: vmap and jit friendly, and differentiable (the gradient is
the chosen candidate's; every candidate's arithmetic is guarded so that none produces NaN).
"""

from __future__ import annotations

import functools
import itertools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array


class ActiveSetQPSolution(NamedTuple):
    """solution u* (n,); multiplier (m,) >= 0 up to rounding (the chosen active set's, zero off it);
    active () bool: some row binds; feasible () bool: some u satisfies every row (else ``solution`` is
    the least-violating candidate); active_rows (m,) bool: the chosen active set."""

    solution: Array
    multiplier: Array
    active: Array
    feasible: Array
    active_rows: Array


@functools.lru_cache(maxsize=None)
def subsets(m: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Every subset of at most min(m, n) of m rows, in order of size: indices (C, s) padded with 0 and
    their mask (C, s), s = min(m, n); the empty set first."""
    size = min(m, n)
    rows, masks = [], []
    for count in range(size + 1):
        for chosen in itertools.combinations(range(m), count):
            rows.append(list(chosen) + [0] * (size - count))
            masks.append([True] * count + [False] * (size - count))
    return np.asarray(rows, np.int32).reshape(-1, size), np.asarray(masks, bool).reshape(-1, size)


def _candidate(nominal: Array, rows: Array, offsets: Array, mask: Array, dependent_tol) -> tuple[Array, Array, Array]:
    """The projection of ``nominal`` (n,) onto {rows u + offsets = 0} over the unmasked rows (s, n),
    (s,); returns (u (n,), lam (s,), independent ()). Padded rows (mask False) sit at the end."""
    s = rows.shape[0]
    dtype = nominal.dtype
    residual = rows @ nominal + offsets  # A_S k + b_S
    q = []  # orthonormal directions (zero for padded rows)
    r = [[jnp.zeros((), dtype) for _ in range(s)] for _ in range(s)]
    independent = jnp.asarray(True)
    for i in range(s):
        v = rows[i]
        for j in range(i):  # modified Gram-Schmidt: project out each previous direction in turn
            r[j][i] = q[j] @ v
            v = v - r[j][i] * q[j]
        norm_sq = v @ v
        ok = norm_sq > dependent_tol**2 * (rows[i] @ rows[i])  # a zero row is never independent
        independent = independent & (ok | ~mask[i])
        use = ok & mask[i]
        safe = jnp.sqrt(jnp.where(use, norm_sq, 1.0))  # guarded before the root: no NaN in the gradient
        r[i][i] = safe
        q.append(jnp.where(use, v / safe, 0.0))
    # R^T z = A_S k + b_S (forward), lam = -R^{-1} z (backward); padded rows have z = lam = 0
    z = []
    for i in range(s):
        acc = residual[i] - sum((r[j][i] * z[j] for j in range(i)), jnp.zeros((), dtype))
        z.append(jnp.where(mask[i], acc / r[i][i], 0.0))
    lam = [None] * s
    for i in reversed(range(s)):
        acc = -z[i] - sum((r[i][j] * lam[j] for j in range(i + 1, s)), jnp.zeros((), dtype))
        lam[i] = jnp.where(mask[i], acc / r[i][i], 0.0)
    u = nominal - sum((z[i] * q[i] for i in range(s)), jnp.zeros_like(nominal))
    return u, jnp.stack(lam) if s else jnp.zeros((0,), dtype), independent


def solve_active_set_qp(nominal: Array, normals: Array, offsets: Array) -> ActiveSetQPSolution:
    """Solve min 1/2 |u - nominal|^2 s.t. normals u + offsets >= 0 exactly (module docstring).
    Shapes: nominal (n,), normals (m, n), offsets (m,); m >= 1."""
    m, n = normals.shape
    dtype = nominal.dtype
    eps = float(jnp.finfo(dtype).eps)
    dependent_tol = eps ** (1.0 / 3.0)
    feasible_tol = 16.0 * eps ** (2.0 / 3.0)
    index, mask = subsets(m, n)
    index, mask = jnp.asarray(index), jnp.asarray(mask)

    def one(idx, msk):
        rows = jnp.where(msk[:, None], normals[idx], 0.0)
        offs = jnp.where(msk, offsets[idx], 0.0)
        return _candidate(nominal, rows, offs, msk, dependent_tol)

    u, lam, independent = jax.vmap(one)(index, mask)  # (C, n), (C, s), (C,)
    # the choice of candidate is not differentiated (only the chosen candidate is)
    su, snormals, soffsets, snominal = (jax.lax.stop_gradient(x) for x in (u, normals, offsets, nominal))
    row_norm = jnp.sqrt(jnp.sum(snormals * snormals, axis=1))  # (m,)
    scale = (row_norm[None, :] * (jnp.sqrt(jnp.sum(su * su, axis=1))[:, None] + jnp.sqrt(snominal @ snominal))
             + jnp.abs(soffsets)[None, :])  # (C, m)
    tiny = jnp.finfo(dtype).tiny
    violation = jnp.maximum(-(su @ snormals.T + soffsets[None, :]), 0.0) / (scale + tiny)  # (C, m), relative
    worst = jnp.max(violation, axis=1)
    cost = jnp.sum((su - snominal) ** 2, axis=1)
    usable = independent & jnp.all(jnp.isfinite(su), axis=1)
    feasible_candidate = usable & (worst <= feasible_tol)
    # least cost among the feasible candidates; with none, the least total relative violation
    big = jnp.asarray(jnp.finfo(dtype).max, dtype)
    key_feasible = jnp.where(feasible_candidate, cost, big)
    key_fallback = jnp.where(usable, jnp.sum(violation, axis=1), big)
    any_feasible = jnp.any(feasible_candidate)
    choice = jnp.where(any_feasible, jnp.argmin(key_feasible), jnp.argmin(key_fallback))
    pick = (jnp.arange(index.shape[0]) == choice).astype(dtype)  # one-hot: the gradient is the chosen one's
    solution = pick @ u
    chosen_lam = pick @ lam  # (s,)
    chosen_rows, chosen_mask = index[choice], mask[choice]
    multiplier = jnp.zeros((m,), dtype).at[chosen_rows].add(jnp.where(chosen_mask, chosen_lam, 0.0))
    active_rows = jnp.zeros((m,), bool).at[chosen_rows].max(chosen_mask)
    # loose feasibility: the fallback within eps^(1/3) (two nearly parallel rows both needed)
    feasible = any_feasible | (jnp.min(jnp.where(usable, worst, big)) <= dependent_tol)
    active = jnp.any(active_rows & (multiplier > 0))
    return ActiveSetQPSolution(solution, multiplier, active, feasible, active_rows)
