"""MPC with discrete-time control barrier functions (Zeng, Zhang, Sreenath, ACC 2021), in lockstep.

The model is the planar double integrator, state x = (p, v) in R^4 (p, v in R^2), input the
acceleration u in R^2, with the exact zero-order-hold discretisation for the step dt:

    p+ = p + dt v + dt^2 / 2 u,      v+ = v + dt u.

At each control step one robot solves, over the inputs u_0 .. u_{N-1} and the predicted states
x_1 .. x_N (x_0 the measured state, x_g = (goal, 0)):

    min  sum_{k<N} (x_k - x_g)^T Q (x_k - x_g) + u_k^T R u_k  +  (x_N - x_g)^T P (x_N - x_g)
         + sum_k (rho_1 s_k + rho_2 s_k^2)                                        (CBF slacks)
    s.t. |u_k|_inf <= u_max                           (per axis: the choice for "|u| <= 1")
         |v_k|_inf <= max(v_max, |v_0|_inf - k dt u_max) per axis, k = 1..N      (speed bound)
         h_j(x_{k+1}) >= (1 - gamma) h_j(x_k) - s_k,  s_k >= 0,  k = 0..N-1, every obstacle j

with h_j(x) = |p - c_j|^2 - r_j^2. Obstacles are discs: the scenario's static spheres with
their radius inflated by the robot's radius (0.25 + 0.1), and every other robot (radius 0.1 +
0.1) predicted at constant velocity over the horizon, c(k) = p_other + k dt v_other.

Choices the paper leaves open, stated:

- The input bound is the box |u_i| <= u_max (so the condensed problem stays a QP).
- The speed bound is relaxed where it cannot be met: a robot faster than v_max can only brake
  by dt u_max per step, so the bound at step k is max(v_max, |v_0,i| - k dt u_max). With it,
  the input and speed constraints are always jointly feasible (full braking meets them).
- The DCBF rows of each predicted step k share one slack s_k >= 0 with the exact-penalty
  weight rho_1 (1e4) plus rho_2 s_k^2 (1e2; keeps the QP strictly convex). Whenever the
  linearised hard DCBF is feasible and rho_1 exceeds its multipliers, s = 0 and the
  solution is the hard one; s > 0 means the hard problem (as linearised) had no solution and is
  reported as ``CBF_RELAXED``. So every QP is feasible and the solver never returns garbage
  for an infeasible problem.

Solution method: sequential QP in lockstep. ``MPCConfig.sqp_iterations`` (static) times, the
DCBF constraint function is linearised about the predicted trajectory of the current inputs
(first: the warm start, e.g. the previous control step's solution shifted, or zero input),
and the condensed convex QP in (u_0..u_{N-1}, s_0..s_{N-1}) -- 3N variables, dense -- is
solved by :func:`lpjax.solvers.interior_point.solve_qp` (Mehrotra interior point, ``qp_iterations``).
The full QP step is taken (no line search), the step size of the last iteration is reported.
A fixed point of the iteration is a KKT point of the nonconvex problem above.

Relation to the simulator: the prediction step dt = 0.2 s is ten control steps (0.02 s). The
MPC is re-solved at every control step from the measured state (receding horizon); only u_0
is applied, held for one control step, through the same force tracking as every other
controller: F = m (u_0, 0) + m g e3 (:func:`mpc_force_command`).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from lpjax.solvers import interior_point as dense_qp
from lpjax.dynamics.plant import QuadState

# per-solve status, worst first wins: FAILED > CBF_RELAXED > MAX_ITERATIONS > OK
OK = 0
MAX_ITERATIONS = 1  # the last QP missed its tolerance or the SQP step was still above tolerance
CBF_RELAXED = 2  # the hard DCBF (linearised) was infeasible: some slack s_k > 0
FAILED = 3  # the solve was not finite: the braking fallback input is returned
STATUS_NAMES = ("ok", "max_iterations", "cbf_relaxed", "failed")


@dataclasses.dataclass(frozen=True)
class MPCConfig:
    """Static settings: horizon N, SQP iterations, interior-point iterations per QP."""

    horizon: int = 8
    sqp_iterations: int = 3
    qp_iterations: int = 20

    def __post_init__(self):
        for key, value, low in (
            ("mpc.horizon", self.horizon, 1),
            ("mpc.sqp_iterations", self.sqp_iterations, 1),
            ("mpc.qp_iterations", self.qp_iterations, 1),
        ):
            if not isinstance(value, int) or value < low:
                raise ValueError(f"{key}: {value!r} is not an integer >= {low}")


class MPCParams(NamedTuple):
    """Dynamic MPC parameters (traced arrays).

    dt [s]: prediction step; gamma: DCBF decay rate in (0, 1]; state_weight Q (4, 4) and
    terminal_weight P (4, 4) on (p - goal, v); input_weight R (2, 2); max_acceleration u_max
    [m/s^2] (per axis); max_speed v_max [m/s] (per axis); robot_radius [m]: the inflation of
    every obstacle disc; other_radius [m]: the other robot's radius; slack_linear rho_1 and
    slack_quadratic rho_2: the penalty on the DCBF slacks [cost / m^2, cost / m^4];
    sqp_tolerance [m/s^2]: the SQP counts as converged when its last step is below it;
    slack_tolerance [m^2]: a slack above it reports ``CBF_RELAXED``.
    """

    dt: Array
    gamma: Array
    state_weight: Array
    terminal_weight: Array
    input_weight: Array
    max_acceleration: Array
    max_speed: Array
    robot_radius: Array
    other_radius: Array
    slack_linear: Array
    slack_quadratic: Array
    sqp_tolerance: Array
    slack_tolerance: Array


def make_mpc_params(
    dt: float = 0.2,
    gamma: float = 0.4,
    state_weight: float = 10.0,
    terminal_weight: float = 100.0,
    input_weight: float = 1.0,
    max_acceleration: float = 1.0,
    max_speed: float = 1.0,
    robot_radius: float = 0.1,
    other_radius: float = 0.1,
    slack_linear: float = 1e4,
    slack_quadratic: float = 1e2,
    sqp_tolerance: float | None = None,
    slack_tolerance: float | None = None,
    dtype=jnp.float32,
) -> MPCParams:
    """Reference values of the spec (dt 0.2, gamma 0.4, Q = 10 I, P = 100 I, R = I, u_max 1);
    a scalar weight w means w I. Tolerances default to 1e-6 (float64) / 1e-3 (float32)."""
    if not 0.0 < gamma <= 1.0:
        raise ValueError(f"mpc.gamma: {gamma!r} is not in (0, 1]")
    for key, value in (("mpc.dt", dt), ("mpc.max_acceleration", max_acceleration), ("mpc.max_speed", max_speed)):
        if not value > 0:
            raise ValueError(f"{key}: {value!r} is not > 0")
    low_precision = jnp.finfo(dtype).eps > 1e-10
    sqp_tolerance = (1e-3 if low_precision else 1e-6) if sqp_tolerance is None else sqp_tolerance
    slack_tolerance = (1e-4 if low_precision else 1e-7) if slack_tolerance is None else slack_tolerance

    def matrix(value, size, key):
        array = np.asarray(value, dtype=np.float64)
        array = array * np.eye(size) if array.ndim == 0 else array
        if array.shape != (size, size):
            raise ValueError(f"{key}: shape {array.shape} is not a scalar or ({size}, {size})")
        return jnp.asarray(array, dtype)

    def scalar(value):
        return jnp.asarray(value, dtype)

    return MPCParams(
        dt=scalar(dt),
        gamma=scalar(gamma),
        state_weight=matrix(state_weight, 4, "mpc.state_weight"),
        terminal_weight=matrix(terminal_weight, 4, "mpc.terminal_weight"),
        input_weight=matrix(input_weight, 2, "mpc.input_weight"),
        max_acceleration=scalar(max_acceleration),
        max_speed=scalar(max_speed),
        robot_radius=scalar(robot_radius),
        other_radius=scalar(other_radius),
        slack_linear=scalar(slack_linear),
        slack_quadratic=scalar(slack_quadratic),
        sqp_tolerance=scalar(sqp_tolerance),
        slack_tolerance=scalar(slack_tolerance),
    )


class DiscObstacles(NamedTuple):
    """Static disc obstacles in fixed-size padded slots: centers (M, 2) [m], radii (M,) [m]
    (not inflated), mask (M,) bool (True: the slot holds an obstacle)."""

    centers: Array
    radii: Array
    mask: Array


def make_disc_obstacles(centers, radii, num_slots: int | None = None, dtype=jnp.float32) -> DiscObstacles:
    """Padded :class:`DiscObstacles` from lists: ``centers`` (n, 2) or (n, 3) (z is dropped),
    ``radii`` a scalar or (n,); ``num_slots`` >= n (default n, at least 1)."""
    centers = np.asarray(centers, dtype=np.float64).reshape(-1, np.shape(centers)[-1] if np.size(centers) else 2)
    if centers.shape[1] not in (2, 3):
        raise ValueError(f"obstacles.centers: shape {centers.shape} is not (n, 2) or (n, 3)")
    count = centers.shape[0]
    radii = np.broadcast_to(np.asarray(radii, dtype=np.float64), (count,))
    if np.any(radii <= 0):
        raise ValueError(f"obstacles.radii: {radii.tolist()} are not all > 0")
    slots = max(count, 1) if num_slots is None else num_slots
    if slots < count:
        raise ValueError(f"num_slots: {slots} is fewer than the {count} obstacles")
    padded_centers = np.zeros((slots, 2))
    padded_centers[:count] = centers[:, :2]
    padded_radii = np.ones((slots,))
    padded_radii[:count] = radii
    return DiscObstacles(
        jnp.asarray(padded_centers, dtype), jnp.asarray(padded_radii, dtype), jnp.asarray(np.arange(slots) < count)
    )


class MPCSolution(NamedTuple):
    """One MPC solve. inputs (N, 2) [m/s^2]; states (N + 1, 4): the predicted (p, v) under them;
    slacks (N,) [m^2]; status () int (see STATUS_NAMES); qp_status () int
    (:data:`lpjax.solvers.interior_point.STATUS_NAMES`, of the last QP); qp_iterations () int (of the last
    QP); sqp_step () [m/s^2]: max |change of the inputs| in the last SQP iteration; cost ():
    the objective (with the slack penalty) at the solution; min_barrier (): the smallest h_j
    at the measured state [m^2] (negative: inside an inflated obstacle)."""

    inputs: Array
    states: Array
    slacks: Array
    status: Array
    qp_status: Array
    qp_iterations: Array
    sqp_step: Array
    cost: Array
    min_barrier: Array


def transition(dt: Array, dtype) -> tuple[Array, Array]:
    """Exact ZOH matrices A (4, 4), B (4, 2) of the planar double integrator, state (p, v)."""
    eye = jnp.eye(2, dtype=dtype)
    zero = jnp.zeros((2, 2), dtype)
    a = jnp.block([[eye, dt * eye], [zero, eye]])
    b = jnp.concatenate([0.5 * dt**2 * eye, dt * eye], axis=0)
    return a, b


def prediction_matrices(dt: Array, horizon: int, dtype) -> tuple[Array, Array]:
    """Phi (N + 1, 4, 4) and Gamma (N + 1, 4, 2N) with x_k = Phi_k x_0 + Gamma_k U,
    U = (u_0, .., u_{N-1}) flattened."""
    a, b = transition(dt, dtype)
    phi = [jnp.eye(4, dtype=dtype)]
    gamma = [jnp.zeros((4, 2 * horizon), dtype)]
    for k in range(horizon):
        phi.append(a @ phi[-1])
        gamma.append((a @ gamma[-1]).at[:, 2 * k : 2 * k + 2].set(b))
    return jnp.stack(phi), jnp.stack(gamma)


def obstacle_tracks(
    obstacles: DiscObstacles,
    other_position: Array,
    other_velocity: Array,
    other_present: Array,
    params: MPCParams,
    horizon: int,
) -> tuple[Array, Array, Array]:
    """Centres (N + 1, M + J, 2) over the horizon, inflated radii (M + J,) and mask (M + J,): the
    static discs, then the J other robots at constant velocity (last slots). ``other_position``,
    ``other_velocity``: (2,) / (3,) for one other robot or (J, 2) / (J, 3); ``other_present``: ()
    or (J,) bool."""
    dtype = obstacles.centers.dtype
    other_position = jnp.atleast_2d(other_position)[:, :2]
    other_velocity = jnp.atleast_2d(other_velocity)[:, :2]
    other_present = jnp.atleast_1d(jnp.asarray(other_present, bool))
    steps = jnp.arange(horizon + 1, dtype=dtype)[:, None, None] * params.dt
    others = other_position[None] + steps * other_velocity[None]  # (N + 1, J, 2)
    static = jnp.broadcast_to(obstacles.centers[None], (horizon + 1,) + obstacles.centers.shape)
    centers = jnp.concatenate([static, others], axis=1)
    other_radii = jnp.broadcast_to(params.other_radius + params.robot_radius, other_present.shape)
    radii = jnp.concatenate([obstacles.radii + params.robot_radius, other_radii])
    mask = jnp.concatenate([obstacles.mask, other_present])
    return centers, radii, mask


class QPData(NamedTuple):
    """A condensed MPC QP: min 1/2 z^T H z + g^T z s.t. C z <= d (rows with mask), z = (U, s)."""

    hessian: Array
    linear: Array
    constraint_matrix: Array
    constraint_bound: Array
    mask: Array


def barrier_values(positions: Array, centers: Array, radii: Array) -> Array:
    """h_j(p_k) = |p_k - c_j(k)|^2 - r_j^2 for positions (T, 2), centres (T, M, 2) -> (T, M)."""
    diff = positions[:, None, :] - centers
    return jnp.sum(diff * diff, axis=-1) - radii[None, :] ** 2


def build_qp(
    x0: Array,
    goal: Array,
    linearization_inputs: Array,
    centers: Array,
    radii: Array,
    mask: Array,
    params: MPCParams,
    horizon: int,
    trust_radius: Array | None = None,
) -> QPData:
    """The QP of one SQP iteration, the DCBF linearised about the trajectory of
    ``linearization_inputs`` (N, 2). Rows: input box (4N; intersected with the trust region
    |U - Ubar|_inf <= ``trust_radius`` when given), speed box (4N), s >= 0 (N), DCBF
    (N (M + 1), step-major)."""
    n = horizon
    dtype = x0.dtype
    phi, gam = prediction_matrices(params.dt, n, dtype)
    x_goal = jnp.concatenate([goal[:2], jnp.zeros((2,), dtype)])
    free = jnp.einsum("kij,j->ki", phi, x0)  # (N + 1, 4): the zero-input prediction
    weights = jnp.concatenate(
        [jnp.zeros((1, 4, 4), dtype), jnp.broadcast_to(params.state_weight, (n - 1, 4, 4)), params.terminal_weight[None]]
    )
    weighted = jnp.einsum("kij,kjl->kil", weights, gam)  # W_k Gamma_k
    h_u = 2.0 * jnp.einsum("kij,kil->jl", gam, weighted) + 2.0 * jnp.kron(jnp.eye(n, dtype=dtype), params.input_weight)
    g_u = 2.0 * jnp.einsum("kil,ki->l", weighted, free - x_goal)
    hessian = jnp.zeros((3 * n, 3 * n), dtype)
    hessian = hessian.at[: 2 * n, : 2 * n].set(h_u).at[2 * n :, 2 * n :].set(2.0 * params.slack_quadratic * jnp.eye(n, dtype=dtype))
    linear = jnp.concatenate([g_u, jnp.full((n,), params.slack_linear, dtype)])

    eye_u = jnp.eye(2 * n, dtype=dtype)
    zeros_s = jnp.zeros((2 * n, n), dtype)
    input_rows = jnp.concatenate([jnp.concatenate([eye_u, zeros_s], 1), jnp.concatenate([-eye_u, zeros_s], 1)])
    u_flat = linearization_inputs.reshape(2 * n)
    upper = jnp.full((2 * n,), params.max_acceleration, dtype)
    lower = -upper
    if trust_radius is not None:
        upper = jnp.minimum(upper, u_flat + trust_radius)
        lower = jnp.maximum(lower, u_flat - trust_radius)
    input_bound = jnp.concatenate([upper, -lower])

    velocity_map = gam[1:, 2:, :].reshape(2 * n, 2 * n)  # v_1..v_N (flattened) = free + map @ U
    velocity_free = free[1:, 2:].reshape(2 * n)
    steps = jnp.repeat(jnp.arange(1, n + 1, dtype=dtype), 2)
    reachable = jnp.abs(jnp.tile(x0[2:], n)) - steps * params.dt * params.max_acceleration
    speed_bound = jnp.maximum(params.max_speed, reachable)
    speed_rows = jnp.concatenate(
        [jnp.concatenate([velocity_map, zeros_s], 1), jnp.concatenate([-velocity_map, zeros_s], 1)]
    )
    speed_rhs = jnp.concatenate([speed_bound - velocity_free, speed_bound + velocity_free])

    slack_rows = jnp.concatenate([jnp.zeros((n, 2 * n), dtype), -jnp.eye(n, dtype=dtype)], 1)
    slack_rhs = jnp.zeros((n,), dtype)

    # DCBF: h(p_{k+1}) - (1 - gamma) h(p_k) + s_k >= 0, each h linearised about the
    # predicted positions pbar_k of the linearization inputs: h ~ hbar + grad^T (p - pbar)
    pbar = (free + jnp.einsum("kij,j->ki", gam, u_flat))[:, :2]  # (N + 1, 2)
    hbar = barrier_values(pbar, centers, radii)  # (N + 1, M)
    grad = 2.0 * (pbar[:, None, :] - centers)  # (N + 1, M, 2)
    pos_map = gam[:, :2, :]  # (N + 1, 2, 2N)
    row_u = jnp.einsum("kmi,kil->kml", grad, pos_map)  # d h_j(p_k) / dU
    row_c = hbar + jnp.einsum("kmi,ki->km", grad, free[:, :2] - pbar)  # its value at U = 0
    decay = 1.0 - params.gamma
    cbf_u = row_u[1:] - decay * row_u[:-1]  # (N, M, 2N)
    cbf_c = row_c[1:] - decay * row_c[:-1]  # (N, M)
    num_obstacles = centers.shape[1]
    slack_part = jnp.broadcast_to(jnp.eye(n, dtype=dtype)[:, None, :], (n, num_obstacles, n))
    # as C z <= d:  -(cbf_u U) - s_k <= cbf_c
    cbf_rows = -jnp.concatenate([cbf_u, slack_part], axis=-1).reshape(n * num_obstacles, 3 * n)
    cbf_rhs = cbf_c.reshape(n * num_obstacles)
    cbf_mask = jnp.broadcast_to(mask[None, :], (n, num_obstacles)).reshape(-1)

    constraint_matrix = jnp.concatenate([input_rows, speed_rows, slack_rows, cbf_rows])
    constraint_bound = jnp.concatenate([input_bound, speed_rhs, slack_rhs, cbf_rhs])
    row_mask = jnp.concatenate([jnp.ones((9 * n,), bool), cbf_mask])
    return QPData(hessian, linear, constraint_matrix, constraint_bound, row_mask)


def predicted_states(x0: Array, inputs: Array, params: MPCParams) -> Array:
    """States (N + 1, 4) of the double integrator from x0 (4,) under inputs (N, 2)."""
    a, b = transition(params.dt, x0.dtype)

    def step(x, u):
        nxt = a @ x + b @ u
        return nxt, nxt

    _, states = jax.lax.scan(step, x0, inputs)
    return jnp.concatenate([x0[None], states])


def objective(x0: Array, goal: Array, inputs: Array, slacks: Array, params: MPCParams) -> Array:
    """The MPC cost of (inputs (N, 2), slacks (N,)) from x0, with the slack penalty (x_0's
    stage cost included; it does not depend on the inputs)."""
    states = predicted_states(x0, inputs, params)
    error = states - jnp.concatenate([goal[:2], jnp.zeros((2,), x0.dtype)])
    stage = jnp.einsum("ki,ij,kj->", error[:-1], params.state_weight, error[:-1])
    terminal = error[-1] @ params.terminal_weight @ error[-1]
    effort = jnp.einsum("ki,ij,kj->", inputs, params.input_weight, inputs)
    penalty = jnp.sum(params.slack_linear * slacks + params.slack_quadratic * slacks**2)
    return stage + terminal + effort + penalty


def dcbf_margins(x0: Array, inputs: Array, centers: Array, radii: Array, params: MPCParams) -> Array:
    """The nonlinear DCBF constraint values h_j(x_{k+1}) - (1 - gamma) h_j(x_k), (N, M)."""
    positions = predicted_states(x0, inputs, params)[:, :2]
    h = barrier_values(positions, centers, radii)
    return h[1:] - (1.0 - params.gamma) * h[:-1]


def braking_inputs(velocity: Array, params: MPCParams, horizon: int) -> Array:
    """The fallback: brake each axis toward rest within the input bound, (N, 2)."""
    u = jnp.clip(-velocity[:2] / params.dt, -params.max_acceleration, params.max_acceleration)
    u = jnp.where(jnp.isfinite(u), u, 0.0)
    return jnp.broadcast_to(u, (horizon, 2))


def dcbf_violation(x0: Array, inputs: Array, centers: Array, radii: Array, mask: Array, params: MPCParams) -> Array:
    """sigma_k = max(0, -min_j (h_j(x_{k+1}) - (1 - gamma) h_j(x_k))) over the unmasked
    obstacles, (N,) [m^2]: the smallest slacks that make ``inputs`` feasible."""
    margins = dcbf_margins(x0, inputs, centers, radii, params)
    return jnp.maximum(0.0, -jnp.min(jnp.where(mask[None, :], margins, jnp.inf), axis=1))


def merit(x0: Array, goal: Array, inputs: Array, centers, radii, mask, params: MPCParams) -> Array:
    """The exact-penalty merit: the objective with the slacks at their smallest feasible value."""
    return objective(x0, goal, inputs, dcbf_violation(x0, inputs, centers, radii, mask, params), params)


class _SQPCarry(NamedTuple):
    inputs: Array
    merit: Array
    radius: Array
    qp: dense_qp.QPSolution
    step: Array


def solve_mpc(
    position: Array,
    velocity: Array,
    goal: Array,
    other_position: Array,
    other_velocity: Array,
    other_present: Array,
    obstacles: DiscObstacles,
    params: MPCParams,
    config: MPCConfig,
    warm_start: Array,
) -> MPCSolution:
    """Solve the MPC of one robot at (position, velocity) (2,) or (3,) (x, y used) toward
    ``goal``; ``warm_start`` (N, 2): the inputs about which the first SQP iteration linearises.

    SQP globalised by a trust region on the inputs: the first QP step (from the warm start) is
    always taken; later steps are accepted when the exact-penalty :func:`merit` falls by at
    least a tenth of the QP model's predicted decrease, else the radius shrinks to a quarter of
    the step; a good step at the radius doubles it. Converged: the last QP solved, and its step
    is below ``params.sqp_tolerance`` and inside the trust region.
    """
    n = config.horizon
    dtype = params.dt.dtype
    x0 = jnp.concatenate([jnp.asarray(position, dtype)[:2], jnp.asarray(velocity, dtype)[:2]])
    goal = jnp.asarray(goal, dtype)
    centers, radii, mask = obstacle_tracks(
        obstacles, jnp.asarray(other_position, dtype), jnp.asarray(other_velocity, dtype), other_present, params, n
    )
    start = jnp.where(jnp.isfinite(warm_start), jnp.asarray(warm_start, dtype), 0.0)
    start = jnp.clip(start, -params.max_acceleration, params.max_acceleration)
    full_radius = 2.0 * params.max_acceleration  # the whole input box
    min_radius = 1e-6 * params.max_acceleration

    def sqp_iteration(i, carry: _SQPCarry) -> _SQPCarry:
        current = carry.inputs
        qp = build_qp(x0, goal, current, centers, radii, mask, params, n, carry.radius)
        sol = dense_qp.solve_qp(*qp, iterations=config.qp_iterations)
        proposal = jnp.clip(sol.solution[: 2 * n].reshape(n, 2), -params.max_acceleration, params.max_acceleration)
        step = jnp.max(jnp.abs(proposal - current))
        proposal_merit = merit(x0, goal, proposal, centers, radii, mask, params)
        model = objective(x0, goal, proposal, jnp.maximum(sol.solution[2 * n :], 0.0), params)
        predicted = carry.merit - model
        actual = carry.merit - proposal_merit
        usable = (sol.status == dense_qp.SOLVED) & jnp.isfinite(proposal_merit) & jnp.all(jnp.isfinite(proposal))
        scale = 1.0 + jnp.abs(carry.merit)
        good = actual >= 0.1 * predicted - 1e3 * jnp.finfo(dtype).eps * scale
        accept = (i == 0) | (usable & good)
        very_good = actual >= 0.75 * predicted
        radius = jnp.where(
            accept,
            jnp.where(very_good & (step >= 0.99 * carry.radius), jnp.minimum(2.0 * carry.radius, full_radius), carry.radius),
            jnp.maximum(0.25 * jnp.minimum(step, carry.radius), min_radius),
        )
        inputs = jnp.where(accept & jnp.all(jnp.isfinite(proposal)), proposal, current)
        new_merit = jnp.where(accept & jnp.all(jnp.isfinite(proposal)), proposal_merit, carry.merit)
        # the tolerance test reads the proposed step and the radius it was taken in
        inside = step < 0.5 * carry.radius
        return _SQPCarry(inputs, new_merit, radius, sol, jnp.where(inside, step, jnp.inf))

    empty = dense_qp.QPSolution(
        jnp.zeros((3 * n,), dtype),
        jnp.zeros((9 * n + n * centers.shape[1],), dtype),
        jnp.asarray(dense_qp.MAX_ITERATIONS, jnp.int32),
        jnp.asarray(0, jnp.int32),
        jnp.asarray(0, dtype),
        jnp.asarray(0, dtype),
        jnp.asarray(0, dtype),
    )
    first = _SQPCarry(
        start, merit(x0, goal, start, centers, radii, mask, params), full_radius, empty, jnp.asarray(jnp.inf, dtype)
    )
    final = jax.lax.fori_loop(0, config.sqp_iterations, sqp_iteration, first)
    inputs = final.inputs
    finite = jnp.all(jnp.isfinite(inputs)) & jnp.isfinite(final.merit)
    inputs = jnp.where(finite, inputs, braking_inputs(x0[2:], params, n))
    slacks = dcbf_violation(x0, inputs, centers, radii, mask, params)
    slacks = jnp.where(jnp.isfinite(slacks), slacks, 0.0)
    converged = (final.qp.status == dense_qp.SOLVED) & (final.step <= params.sqp_tolerance)
    relaxed = jnp.max(slacks) > params.slack_tolerance
    status = jnp.where(~finite, FAILED, jnp.where(relaxed, CBF_RELAXED, jnp.where(converged, OK, MAX_ITERATIONS)))
    min_barrier = jnp.min(jnp.where(mask, barrier_values(x0[None, :2], centers[:1], radii)[0], jnp.inf))
    return MPCSolution(
        inputs=inputs,
        states=predicted_states(x0, inputs, params),
        slacks=slacks,
        status=status.astype(jnp.int32),
        qp_status=final.qp.status,
        qp_iterations=final.qp.iterations,
        sqp_step=final.step,
        cost=objective(x0, goal, inputs, slacks, params),
        min_barrier=min_barrier,
    )


def shift_inputs(inputs: Array, fraction: Array) -> Array:
    """The warm start for a solve ``fraction`` of a prediction step later (control_dt / dt):
    the input sequence (N, 2) advanced by linear interpolation, the last input held."""
    following = jnp.concatenate([inputs[1:], inputs[-1:]])
    return (1.0 - fraction) * inputs + fraction * following


def initial_warm_start(config: MPCConfig, dtype=jnp.float32) -> Array:
    """Zero input (N, 2): the first SQP iteration linearises about the coasting trajectory."""
    return jnp.zeros((config.horizon, 2), dtype)


def mpc_force_command(
    state: QuadState,
    goal: Array,
    other_position: Array,
    other_velocity: Array,
    other_present: Array,
    obstacles: DiscObstacles,
    params: MPCParams,
    config: MPCConfig,
    warm_start: Array,
    mass: Array,
    gravity: Array,
    control_dt: Array,
) -> tuple[Array, Array, MPCSolution]:
    """One robot's desired force (3,) [N] for :func:`lpjax.dynamics.tracking.force_tracking`.

    Solves the MPC at the robot's (x, y) position and velocity, applies u_0 in the plane z = 0:
    F = m (u_0, 0) + m g e3. Returns (force, next warm start (N, 2): this solution shifted by
    control_dt / dt, the solve's :class:`MPCSolution`). Carry the warm start in the rollout,
    starting from :func:`initial_warm_start`.
    """
    solution = solve_mpc(
        state.position,
        state.velocity,
        goal,
        other_position,
        other_velocity,
        other_present,
        obstacles,
        params,
        config,
        warm_start,
    )
    dtype = params.dt.dtype
    u0 = solution.inputs[0]
    force = mass * jnp.concatenate([u0, jnp.zeros((1,), dtype)]) + mass * gravity * jnp.array([0.0, 0.0, 1.0], dtype)
    return force, shift_inputs(solution.inputs, control_dt / params.dt), solution
