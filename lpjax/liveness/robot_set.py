"""The k-robot liveness set (``liveness.rule=set``): one ordering of the conflicting robots and the
exact projection of their joint speed onto that ordering's convex cone.

The paper's liveness set for k robots is the set of joint speeds s' in R^k, s' >= 0, with
s'_a >= zeta s'_b or s'_b >= zeta s'_a for every conflicting pair {a, b} (zeta >= 1). Orienting
every conflicting pair picks one of the two; an orientation with a directed cycle forces the
speeds on the cycle to 0 (zeta^len > 1), so the useful pieces are the acyclic orientations, each
induced by an ordering of the robots. The set is the union over orderings of the convex cones

    C(order) = {s' >= 0 : s'_a - zeta s'_b >= 0 for each conflicting pair with a before b}.

The minimally invasive perturbation projects the joint speed s onto the union; this module takes
ONE ordering instead of k! of them (:func:`precedence`), then projects s exactly onto its cone
(:func:`project_onto_cone`).

**The ordering** (``by="speed"``): a before b iff s_a > s_b, or s_a == s_b and a > b; every
conflicting pair is oriented from the faster robot to the slower one, which is exactly the pair's
nearer cone in the two-robot rule, with its tie-break (equal speeds: the lower index yields). So
the set rule keeps the pairwise rule's roles and only changes the amounts: the joint speed is
projected onto the intersection of all the pairs' chosen cones instead of each robot taking the
smallest factor of its separate pair projections. (``by="index"``: a before b iff a > b, the
lower index always yields, ``fidelity.yielding_robot=lower_index``.)

When the speed ordering is optimal (its cone is a nearest piece of the liveness set):

- always when s is already in the liveness set (each conflicting pair then has s_a >= zeta s_b
  with the faster robot first, so s lies in the speed ordering's cone and is left unchanged);
- whenever every connected component of the conflict graph is a clique (k = 2 included). In a
  clique an ordering's cone is the chain y_1 >= zeta y_2 >= ... >= zeta^{k-1} y_k >= 0 (the other
  pairs' constraints follow from it), whose points are sorted decreasingly; by the rearrangement
  inequality <P s, y> is largest, hence |P s - y| smallest, when P s is sorted decreasingly too,
  so for every point of every ordering's cone the speed ordering has a point at least as near.
  The projection separates over connected components (their variables share no constraint).

It is not optimal in general: on a path a - b - c with s_a > s_b > s_c the speed ordering asks
s'_a >= zeta s'_b >= zeta^2 s'_c, while making b the slowest of both pairs (s'_a, s'_c >= zeta s'_b)
can be nearer. ``tests/test_liveness_set.py`` measures the ratio to the best ordering.

**The projection** onto C(order) = {x : G x >= 0} (rows of G: e_a - zeta e_b per oriented pair
and e_i per robot): by Moreau's decomposition x* = s + G^T mu*, mu* = argmin_{mu >= 0} |s + G^T mu|^2,
a non-negative least-squares problem solved by Lawson and Hanson's active-set method: add the most
violated constraint, solve the equality-constrained projection onto the null space of the active
rows, step back (and drop) while a multiplier would turn negative. It ends after finitely many
steps with the exact solution (up to rounding); the active rows stay linearly independent, so at
most k are active and the subproblem is one linear solve over k slots (the augmented system of the
equality-constrained projection, 2k x 2k: the normal equations would square the condition number
of the active rows, which reaches ~1e9 on a long chain, and make the method cycle). Fixed shapes:
k slots, k^2 + k candidate constraints masked by the orientation, a ``lax.while_loop`` capped at
:func:`max_iterations`; the result reports its iterations, whether the method ended within the
cap and the largest constraint violation left.

**Derivatives**: the active set is found on stop-gradient copies of s and zeta; the returned speeds
are the equality-constrained projection on that final active set, recomputed outside the loop
(the same augmented solve, with s and zeta traced): the projection's derivative where its active
set is locally constant (everywhere but on measure-zero switching surfaces), and reverse-mode
differentiable (no gradient goes through the loop).

Everything is over (k,) speeds [m/s] and (k, k) bool matrices with masks; robots in no conflicting
pair keep their speed exactly.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import Array

from lpjax.config.choices import RULES  # noqa: F401 (liveness.rule's choices, declared there)
from lpjax.solvers import linear_solve

#: The orderings :func:`precedence` knows.
ORDERINGS = ("speed", "index")


class SetProjection(NamedTuple):
    """speeds (k,) [m/s]: the projected joint speed; leads (k, k) bool, [a, b]: conflicting pair with
    a before b (s'_a >= zeta s'_b); violation () [m/s]: the largest constraint violation left (0 if
    exact); iterations () int: active-set steps taken; converged () bool: ended within the cap."""

    speeds: Array
    leads: Array
    violation: Array
    iterations: Array
    converged: Array


def precedence(speed: Array, by: str = "speed") -> Array:
    """(k, k) bool, [a, b]: robot a comes before robot b in the ordering (a total order).

    ``by="speed"``: faster first, equal speeds: higher index first (the lower index yields, as in
    the two-robot rule); ``"index"``: higher index first (the lower index always yields)."""
    index = jnp.arange(speed.shape[0])
    higher = index[:, None] > index[None, :]
    if by == "index":
        return higher
    if by == "speed":
        return (speed[:, None] > speed[None, :]) | ((speed[:, None] == speed[None, :]) & higher)
    raise ValueError(f"liveness_set.precedence: by={by!r} is not one of {ORDERINGS}")


def leader_edges(conflict: Array, speed: Array, by: str = "speed") -> Array:
    """(k, k) bool, [a, b]: the conflicting pair {a, b} (``conflict`` symmetric) with a before b."""
    return conflict & precedence(speed, by)


def max_iterations(k: int) -> int:
    """The active-set method's cap: each step adds or drops one of at most k active rows; the
    cases measured take at most 2k steps (tests/test_liveness_set.py, scripts/liveness_set_timing.py)."""
    return 8 * k + 16


def _rows(slots: Array, filled: Array, zeta: Array, k: int) -> Array:
    """N (k, k): the constraint row of each slot (zero where empty). Constraint r < k^2 is the pair
    (a, b) = (r // k, r % k), e_a - zeta e_b; r >= k^2 is robot r - k^2's s' >= 0, e_i."""
    eye = jnp.eye(k, dtype=zeta.dtype)
    pair = slots < k * k
    a = jnp.where(pair, slots // k, slots - k * k)
    b = jnp.where(pair, slots % k, 0)
    rows = eye[a] - jnp.where(pair, zeta, 0.0)[:, None] * eye[b]
    return jnp.where(filled[:, None], rows, 0.0)


def _values(x: Array, edges: Array, zeta: Array) -> Array:
    """g_r . x of every candidate constraint (k^2 + k,) [m/s]; +inf where the constraint is absent."""
    pair = jnp.where(edges, x[:, None] - zeta * x[None, :], jnp.inf).reshape(-1)
    return jnp.concatenate([pair, x])


def _equality_projection(s: Array, slots: Array, filled: Array, zeta: Array) -> tuple[Array, Array]:
    """The nearest point to s of the null space of the filled slots' rows: (x (k,), z (k,)), x = s + N^T z.

    Solved as the augmented system [[I, N^T], [N, -E]] [x; -z] = [s; 0] (E: the empty slots, whose
    z is then 0) rather than the normal equations N N^T z = -N s, which square N's condition
    number: the rows of a long chain with a nearly dependent extra row reach cond(N) ~ 1e9 (the
    chain's speeds span zeta^(k-1))."""
    k = s.shape[0]
    rows = _rows(slots, filled, zeta, k)
    empty = jnp.diag(jnp.where(filled, 0.0, 1.0).astype(s.dtype))
    system = jnp.block([[jnp.eye(k, dtype=s.dtype), rows.T], [rows, -empty]])
    # lpjax.solvers.linear_solve, not jnp.linalg.solve: LAPACK's batched kernels can hang two CPU devices
    solution = linear_solve.solve(system, jnp.concatenate([s, jnp.zeros_like(s)]))
    z = -solution[k:] * filled
    return s + rows.T @ z, z


def _tolerance(s: Array, zeta: Array) -> Array:
    """A violation below this is rounding [m/s]: a few ulps of the constraint values' scale."""
    return 16 * jnp.finfo(s.dtype).eps * (1 + zeta) * jnp.max(jnp.abs(s))


def project_onto_cone(s: Array, edges: Array, zeta: Array) -> tuple[Array, Array, Array, Array]:
    """Nearest point of {x >= 0 : x_a - zeta x_b >= 0 where edges[a, b]} to s (k,) [m/s].

    ``edges`` (k, k) bool (any orientation; an acyclic one for the liveness set). Returns (x (k,),
    violation (), iterations (), converged ()). Lawson-Hanson NNLS on the dual (module docstring).
    """
    k = s.shape[0]
    zeta = jnp.asarray(zeta, s.dtype)
    s_fixed, zeta_fixed = jax.lax.stop_gradient(s), jax.lax.stop_gradient(zeta)
    tolerance = _tolerance(s_fixed, zeta_fixed)
    cap = max_iterations(k)
    n_constraints = k * k + k

    def cond(state):
        *_, iteration, done = state
        return ~done & (iteration < cap)

    def body(state):
        slots, filled, mu, need_add, iteration, done = state
        # 1. with the multipliers optimal on the active slots: add the most violated constraint
        rows = _rows(slots, filled, zeta_fixed, k)
        x = s_fixed + rows.T @ mu
        violation = -_values(x, edges, zeta_fixed)
        in_slot = jnp.zeros((n_constraints,), bool).at[slots].max(filled)
        violation = jnp.where(in_slot, -jnp.inf, violation)
        candidate = jnp.argmax(violation).astype(jnp.int32)
        free = jnp.argmin(filled)  # first empty slot
        add = need_add & (violation[candidate] > tolerance) & ~jnp.all(filled)
        finished = need_add & ~add
        slots = jnp.where(add, slots.at[free].set(candidate), slots)
        mu = jnp.where(add, mu.at[free].set(0.0), mu)
        filled = jnp.where(add, filled.at[free].set(True), filled)
        # 2. the equality-constrained projection on the active slots
        _, z = _equality_projection(s_fixed, slots, filled, zeta_fixed)
        positive = jnp.all(~filled | (z > 0))
        # 3. a multiplier would turn <= 0: step from mu toward z until the first one reaches 0, drop it
        blocking = filled & (z <= 0)
        gap = jnp.where(blocking, mu - z, 1.0)  # >= 0; 0 only for a multiplier at 0 going nowhere: drop it
        ratio = jnp.where(blocking, jnp.where(gap > 0, mu / jnp.where(gap > 0, gap, 1.0), 0.0), jnp.inf)
        alpha = jnp.min(ratio)
        stepped = jnp.where(filled, mu + alpha * (z - mu), 0.0)
        kept = filled & (stepped > 0) & (jnp.arange(k) != jnp.argmin(ratio))
        new_mu = jnp.where(positive, z, jnp.where(kept, stepped, 0.0))
        new_filled = jnp.where(positive, filled, kept)
        # a finished state is left as it is
        mu = jnp.where(finished, mu, new_mu)
        filled = jnp.where(finished, filled, new_filled)
        need_add = jnp.where(finished, need_add, positive)
        return slots, filled, mu, need_add, iteration + jnp.where(finished, 0, 1), done | finished

    init = (jnp.full((k,), n_constraints - 1, jnp.int32), jnp.zeros((k,), bool), jnp.zeros((k,), s.dtype),
            jnp.asarray(True), jnp.asarray(0, jnp.int32), jnp.asarray(False))
    slots, filled, _, _, iterations, done = jax.lax.while_loop(cond, body, init)
    x, _ = _equality_projection(s, slots, filled, zeta)
    x = jnp.maximum(x, 0.0)  # a rounding-level negative speed would reverse a robot's reference
    values = _values(jax.lax.stop_gradient(x), edges, zeta_fixed)
    violation = jnp.maximum(-jnp.min(values), 0.0)
    return x, violation, iterations, done


def project(speed: Array, conflict: Array, zeta: Array, by: str = "speed") -> SetProjection:
    """The set rule: order the robots (:func:`precedence`), project the joint speed (k,) [m/s] onto
    that ordering's cone of the conflicting pairs (``conflict`` (k, k) bool, symmetric, False on the
    diagonal and for masked robots). Robots in no conflicting pair keep their speed exactly."""
    leads = leader_edges(conflict, speed, by)
    x, violation, iterations, converged = project_onto_cone(speed, leads, zeta)
    involved = jnp.any(conflict, axis=1)
    return SetProjection(jnp.where(involved, x, speed), leads, violation, iterations, converged)


def in_liveness_set(speeds: Array, conflict: Array, zeta: Array, tolerance: Array) -> Array:
    """() bool: every conflicting pair has s_a >= zeta s_b - tol or s_b >= zeta s_a - tol, speeds >= -tol."""
    a_leads = speeds[:, None] - zeta * speeds[None, :] >= -tolerance
    live = a_leads | a_leads.T | ~conflict
    return jnp.all(live) & jnp.all(speeds >= -tolerance)
