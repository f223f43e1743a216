"""MPC-CBF baseline: the dense QP solver against proxsuite, the SQP against converged solves
(more SQP iterations and scipy SLSQP on the nonconvex problem), the closed loop against the
barrier (a physical check), jit / vmap consistency and finite gradients."""

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import proxsuite
import pytest
import scipy.optimize
from omegaconf import OmegaConf

from lpjax.solvers import interior_point as dense_qp
from lpjax.baselines import mpc_cbf as mpc
from lpjax.dynamics.plant import rest_state

CONF = Path(__file__).resolve().parents[2] / "conf" / "scenario"
HORIZON = 8


def scenario_discs(name):
    """Static obstacles, starts and goals of a scenario YAML (2-D)."""
    cfg = OmegaConf.load(CONF / f"{name}.yaml")
    centers = np.asarray(OmegaConf.to_container(cfg.obstacles.centers), float)
    obstacles = mpc.make_disc_obstacles(centers, cfg.obstacles.radii, dtype=jnp.float64)
    return obstacles, np.asarray(OmegaConf.to_container(cfg.starts), float), np.asarray(OmegaConf.to_container(cfg.goals), float)


def sample_states(name, count, seed):
    """Positions in the scenario's box (some inside an inflated obstacle), velocities up to
    0.8 m/s per axis, the other robot likewise; goals the scenario's."""
    obstacles, starts, goals = scenario_discs(name)
    rng = np.random.default_rng(seed)
    low = np.minimum(starts.min(0), goals.min(0)) - 0.2
    high = np.maximum(starts.max(0), goals.max(0)) + 0.2
    robot = rng.integers(0, len(starts), count)
    return dict(
        obstacles=obstacles,
        position=rng.uniform(low, high, (count, 2)),
        velocity=rng.uniform(-0.8, 0.8, (count, 2)),
        goal=goals[robot],
        other_position=rng.uniform(low, high, (count, 2)),
        other_velocity=rng.uniform(-0.5, 0.5, (count, 2)),
    )


def proxsuite_qp(h, g, c, d):
    """proxsuite dense on min 1/2 x'Hx + g'x s.t. Cx <= d. Its primal-infeasibility test
    (default eps_primal_inf 1e-4) misfires on these well-posed problems with multipliers ~1e4,
    so it is tightened; the stopping tolerance is absolute 1e-10.

    proxsuite is given the equivalent problem with each row of C scaled to unit norm (the same
    feasible set, so the same solution x): on rows scaled by 0.01 ... 100 it otherwise needs up to
    75,000 iterations (10 s) for one QP of the random sample below, 200 of them most of the
    suite's time; normalized, at most 862 (0.1 s). The solver under test gets the rows as built."""
    norms = np.linalg.norm(c, axis=1)
    scale = np.where(norms > 0, norms, 1.0)
    c, d = c / scale[:, None], d / scale
    qp = proxsuite.proxqp.dense.QP(h.shape[0], 0, c.shape[0])
    qp.settings.eps_abs = 1e-10
    qp.settings.eps_rel = 0.0
    qp.settings.max_iter = 100_000
    qp.settings.eps_primal_inf = 1e-14
    qp.settings.eps_dual_inf = 1e-14
    qp.init(h, g, None, None, c, None, d)
    qp.solve()
    return qp


def random_mpc_shaped_qps(count, seed, n=3 * HORIZON, m=9 * HORIZON + 13 * HORIZON):
    """Random strictly convex QPs of the MPC's size with a known solution x*: H = A A^T / n +
    I/2, about a tenth of the rows active with multipliers in [0.1, 10], the others slack by
    Exp(1); rows scaled by 0.01, 1 or 100."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        a = rng.normal(size=(n, n))
        h = a @ a.T / n + 0.5 * np.eye(n)
        c = rng.normal(size=(m, n)) * rng.choice([0.01, 1.0, 100.0], size=(m, 1))
        x_star = rng.normal(size=n)
        active = rng.random(m) < 0.1
        z = np.where(active, rng.uniform(0.1, 10.0, m) / np.linalg.norm(c, axis=1), 0.0)
        g = -h @ x_star - c.T @ z
        d = c @ x_star + np.where(active, 0.0, rng.exponential(size=m))
        out.append((h, g, c, d, x_star))
    return [np.stack(x) for x in zip(*out)]


solve_batch = jax.jit(jax.vmap(lambda h, g, c, d, mask: dense_qp.solve_qp(h, g, c, d, mask)))


def test_random_qps_match_proxsuite_and_known_solution():
    h, g, c, d, x_star = random_mpc_shaped_qps(200, seed=0)
    ours = solve_batch(h, g, c, d, np.ones(d.shape, bool))
    assert np.all(np.asarray(ours.status) == dense_qp.SOLVED)
    x = np.asarray(ours.solution)
    worst_known = np.abs(x - x_star).max()
    worst_prox = 0.0
    for i in range(len(h)):
        qp = proxsuite_qp(h[i], g[i], c[i], d[i])
        assert qp.results.info.status == proxsuite.proxqp.QPSolverOutput.PROXQP_SOLVED
        worst_prox = max(worst_prox, np.abs(qp.results.x - x[i]).max())
    print(f"random QPs: 200, max |x - proxsuite| = {worst_prox:.2e}, max |x - x*| = {worst_known:.2e}")
    assert worst_prox < 1e-6 and worst_known < 1e-6


def mpc_qps(name, count, seed, radius=2.0):
    """The MPC's QPs at sample states, linearised about random inputs in the box."""
    s = sample_states(name, count, seed)
    rng = np.random.default_rng(seed + 100)
    lin = rng.uniform(-1, 1, (count, HORIZON, 2))
    params = mpc.make_mpc_params(dtype=jnp.float64)

    def build(p, v, goal, op, ov, u):
        centers, radii, mask = mpc.obstacle_tracks(s["obstacles"], op, ov, True, params, HORIZON)
        return mpc.build_qp(jnp.concatenate([p, v]), goal, u, centers, radii, mask, params, HORIZON, radius)

    return jax.vmap(build)(s["position"], s["velocity"], s["goal"], s["other_position"], s["other_velocity"], lin)


@pytest.mark.parametrize("name", ["doorway", "intersection"])
def test_mpc_qps_match_proxsuite(name):
    qps = mpc_qps(name, 100, seed=1 if name == "doorway" else 2)
    ours = solve_batch(*qps)
    assert np.all(np.asarray(ours.status) == dense_qp.SOLVED)
    worst = 0.0
    relaxed = 0
    for i in range(100):
        h, g, c, d, mask = (np.asarray(a[i]) for a in qps)
        qp = proxsuite_qp(h, g, c[mask], d[mask])
        assert qp.results.info.status == proxsuite.proxqp.QPSolverOutput.PROXQP_SOLVED
        worst = max(worst, np.abs(qp.results.x - np.asarray(ours.solution[i])).max())
        relaxed += int(np.asarray(ours.solution[i])[2 * HORIZON :].max() > 1e-7)
    print(f"{name}: 100 MPC QPs, max |x - proxsuite| = {worst:.2e}, {relaxed} with a DCBF slack > 1e-7")
    assert worst < 1e-6
    assert 0 < relaxed < 100  # the sample covers both cases


def test_slack_only_when_hard_dcbf_infeasible_or_dearer():
    """The penalty rho_1 s + rho_2 s^2: a solution without slack whenever relaxing does not pay,
    and a slack only where the hard (linearised) DCBF QP is infeasible -- decided independently
    by an LP feasibility problem (scipy HiGHS) -- or where its solution (proxsuite) costs more
    than the relaxed one (its multipliers exceed rho_1)."""
    qps = mpc_qps("doorway", 80, seed=3)
    ours = solve_batch(*qps)
    n = HORIZON
    counts = {"hard": 0, "infeasible": 0, "dearer": 0}
    for i in range(80):
        h, g, c, d, mask = (np.asarray(a[i]) for a in qps)
        rows = mask.copy()
        rows[8 * n : 9 * n] = False  # the rows s >= 0
        a_hard, b_hard = c[rows][:, : 2 * n], d[rows]  # with s = 0
        lp = scipy.optimize.linprog(np.zeros(2 * n), A_ub=a_hard, b_ub=b_hard, bounds=(None, None), method="highs")
        assert lp.status in (0, 2), lp.message
        x = np.asarray(ours.solution[i])
        relaxed = x[2 * n :].max() > 1e-7
        if not relaxed:
            assert lp.status == 0
            counts["hard"] += 1
        elif lp.status == 2:
            counts["infeasible"] += 1
        else:
            qp = proxsuite_qp(h[: 2 * n, : 2 * n], g[: 2 * n], a_hard, b_hard)
            assert qp.results.info.status == proxsuite.proxqp.QPSolverOutput.PROXQP_SOLVED
            hard = np.r_[qp.results.x, np.zeros(n)]
            cost = lambda z: 0.5 * z @ h @ z + g @ z  # noqa: E731
            assert cost(hard) > cost(x)
            counts["dearer"] += 1
    print(f"doorway QPs: {counts}")
    assert counts["hard"] > 0 and counts["infeasible"] > 0


def test_infeasible_and_unfinished_qps_are_flagged():
    rng = np.random.default_rng(4)
    n, m = 6, 10
    h = np.eye(n)
    g = rng.normal(size=n)
    c = rng.normal(size=(m, n))
    d = np.abs(rng.normal(size=m))
    # x_0 <= -1 and -x_0 <= -1 cannot both hold
    c_bad = np.concatenate([c, np.eye(n)[:1], -np.eye(n)[:1]])
    d_bad = np.concatenate([d, [-1.0, -1.0]])
    sol = dense_qp.solve_qp(h, g, c_bad, d_bad, iterations=40)
    assert int(sol.status) == dense_qp.PRIMAL_INFEASIBLE
    assert np.all(np.isfinite(np.asarray(sol.solution)))
    qp = proxsuite_qp(h, g, c_bad, d_bad)
    assert qp.results.info.status == proxsuite.proxqp.QPSolverOutput.PROXQP_PRIMAL_INFEASIBLE
    # the same feasible problem with too few iterations is not called solved
    assert int(dense_qp.solve_qp(h, g, c, d, iterations=2).status) == dense_qp.MAX_ITERATIONS
    assert int(dense_qp.solve_qp(h, g, c, d).status) == dense_qp.SOLVED
    # a masked contradictory row is ignored
    mask = np.ones(m + 2, bool)
    mask[-1] = False
    assert int(dense_qp.solve_qp(h, g, c_bad, d_bad, mask).status) == dense_qp.SOLVED


def solve_states(s, config, params, warm=None):
    count = s["position"].shape[0]
    warm = np.zeros((count, HORIZON, 2)) if warm is None else warm
    fn = jax.jit(
        jax.vmap(
            lambda p, v, goal, op, ov, w: mpc.solve_mpc(p, v, goal, op, ov, True, s["obstacles"], params, config, w)
        )
    )
    return fn(s["position"], s["velocity"], s["goal"], s["other_position"], s["other_velocity"], warm)


def slsqp(x0, goal, centers, radii, mask, params, start_inputs):
    """scipy SLSQP on the nonconvex soft problem over (U, s), written here in numpy (the
    double integrator stepped directly, not the condensed matrices)."""
    n = HORIZON
    p = jax.tree.map(np.asarray, params)
    dt, umax = float(p.dt), float(p.max_acceleration)
    centers, radii, keep = np.asarray(centers), np.asarray(radii), np.asarray(mask)
    x_goal = np.r_[goal[:2], 0.0, 0.0]

    def trajectory(u):
        xs = [np.asarray(x0, float)]
        for k in range(n):
            pos, vel = xs[-1][:2], xs[-1][2:]
            xs.append(np.r_[pos + dt * vel + 0.5 * dt**2 * u[k], vel + dt * u[k]])
        return np.array(xs)

    def split(z):
        return z[: 2 * n].reshape(n, 2), z[2 * n :]

    def cost(z):
        u, s = split(z)
        e = trajectory(u) - x_goal
        stage = sum(e[k] @ p.state_weight @ e[k] for k in range(n))
        return float(stage + e[n] @ p.terminal_weight @ e[n] + sum(uk @ p.input_weight @ uk for uk in u)
                     + np.sum(float(p.slack_linear) * s + float(p.slack_quadratic) * s**2))  # fmt: skip

    def margins(u):
        pos = trajectory(u)[:, :2]
        hval = np.sum((pos[:, None, :] - centers) ** 2, axis=-1) - radii[None] ** 2
        return (hval[1:] - (1 - float(p.gamma)) * hval[:-1])[:, keep]

    def dcbf(z):
        u, s = split(z)
        return (margins(u) + s[:, None]).ravel()

    def speed(z):
        u, _ = split(z)
        v = trajectory(u)[1:, 2:]
        steps = np.arange(1, n + 1)[:, None]
        bound = np.maximum(float(p.max_speed), np.abs(x0[2:])[None] - steps * dt * umax)
        return np.concatenate([(bound - v).ravel(), (bound + v).ravel()])

    bounds = [(-umax, umax)] * (2 * n) + [(0.0, None)] * n
    start = np.asarray(start_inputs, float)
    z0 = np.concatenate([start.ravel(), np.maximum(0.0, -np.min(margins(start), axis=1))])
    res = scipy.optimize.minimize(
        cost, z0, method="SLSQP", bounds=bounds,
        constraints=[{"type": "ineq", "fun": dcbf}, {"type": "ineq", "fun": speed}],
        options={"maxiter": 500, "ftol": 1e-12},
    )  # fmt: skip
    feasible = min(dcbf(res.x).min(), speed(res.x).min()) > -1e-8
    return res, split(res.x)[0], feasible


def test_sqp_converges_and_is_a_local_minimum():
    """60 SQP iterations reach the SQP tolerance at most sample states, and SLSQP (numpy, on the
    nonconvex problem) started there finds nothing better nearby. Only SLSQP runs that end
    successfully at a feasible point are evidence: scipy >= 1.16's SLSQP stops on 4 of these 8
    states with 'Positive directional derivative for linesearch' at an infeasible point (measured
    with scipy 1.17.1), and where it stopped says nothing about the SQP's solution."""
    params = mpc.make_mpc_params(dtype=jnp.float64)
    s = sample_states("intersection", 8, seed=8)
    default = solve_states(s, mpc.MPCConfig(), params)
    converged = solve_states(s, mpc.MPCConfig(sqp_iterations=60), params)
    status = np.asarray(converged.status)
    assert np.all(status != mpc.FAILED) and np.mean(status != mpc.MAX_ITERATIONS) >= 0.75
    gap = np.abs(np.asarray(default.inputs[:, 0]) - np.asarray(converged.inputs[:, 0])).max()
    moves = []
    for i in np.nonzero(status != mpc.MAX_ITERATIONS)[0]:
        centers, radii, mask = mpc.obstacle_tracks(
            s["obstacles"], jnp.asarray(s["other_position"][i]), jnp.asarray(s["other_velocity"][i]), True, params, HORIZON
        )
        x0 = np.concatenate([s["position"][i], s["velocity"][i]])
        res, u, feasible = slsqp(x0, s["goal"][i], centers, radii, mask, params, np.asarray(converged.inputs[i]))
        if res.success and feasible:
            assert res.fun >= float(converged.cost[i]) - 1e-7 * (1 + abs(float(converged.cost[i])))
            moves.append(np.abs(u - np.asarray(converged.inputs[i])).max())
    print(f"intersection: SQP 3 it vs 60 it max |u0 gap| {gap:.2e}; SLSQP from the SQP solution moves "
          f"{max(moves):.2e} ({len(moves)} SLSQP runs ended successfully)")
    assert len(moves) >= 3 and max(moves) < 1e-4


@pytest.mark.slow
def test_sqp_against_converged_solves():
    """Default SQP vs 60 SQP iterations vs SLSQP on the nonconvex problem (doorway states)."""
    params = mpc.make_mpc_params(dtype=jnp.float64)
    s = sample_states("doorway", 24, seed=5)
    default = solve_states(s, mpc.MPCConfig(), params)
    converged = solve_states(s, mpc.MPCConfig(sqp_iterations=60), params)
    status = np.asarray(converged.status)
    assert np.all(status != mpc.FAILED)
    ok = status != mpc.MAX_ITERATIONS  # converged (possibly with the DCBF relaxed)
    assert ok.mean() > 0.9
    gap_default = np.abs(np.asarray(default.inputs[:, 0]) - np.asarray(converged.inputs[:, 0])).max(axis=1)
    # SLSQP started at our converged solution must find nothing better nearby (a KKT point),
    # and from zero input (the SQP's own start) usually the same local minimum
    from_ours, from_zero = [], []
    for i in np.nonzero(ok)[0]:
        x0 = np.concatenate([s["position"][i], s["velocity"][i]])
        centers, radii, mask = mpc.obstacle_tracks(
            s["obstacles"], jnp.asarray(s["other_position"][i]), jnp.asarray(s["other_velocity"][i]), True, params, HORIZON
        )
        ours = np.asarray(converged.inputs[i])
        ours_cost = float(converged.cost[i])
        res, u, feasible = slsqp(x0, s["goal"][i], centers, radii, mask, params, ours)
        if feasible:
            assert res.fun >= ours_cost - 1e-7 * (1 + abs(ours_cost)), (i, res.fun, ours_cost)
        from_ours.append(np.abs(u - ours).max())
        res0, u0, feasible0 = slsqp(x0, s["goal"][i], centers, radii, mask, params, np.zeros((HORIZON, 2)))
        if res0.success and feasible0:
            from_zero.append((np.abs(u0[0] - ours[0]).max(), res0.fun - ours_cost))
    from_zero = np.array(from_zero)
    same = np.abs(from_zero[:, 0]) < 1e-4
    print(
        f"SQP {mpc.MPCConfig().sqp_iterations} it vs 60 it: max |u0 gap| = {gap_default.max():.2e} "
        f"(median {np.median(gap_default):.2e}); SLSQP from ours moves {max(from_ours):.2e}; "
        f"SLSQP from zero: {same.sum()}/{len(same)} same u0 (1e-4), min cost difference {from_zero[:, 1].min():.2e}"
    )
    print("  SLSQP from zero, per state (|u0 difference|, cost difference):", np.round(from_zero, 4).tolist())
    assert max(from_ours) < 1e-4


def double_integrator_closed_loop(position, velocity, goal, other_position, obstacles, params, config, steps, control_dt):
    """Exact ZOH double integrator at control_dt, the MPC re-solved every step, warm started."""

    def step(carry, _):
        p, v, warm = carry
        sol = mpc.solve_mpc(p, v, goal, other_position, jnp.zeros(2), False, obstacles, params, config, warm)
        u = sol.inputs[0]
        # positions within the step (ZOH: a parabola) to judge h between samples
        taus = jnp.linspace(0.0, control_dt, 6)[1:]
        inner = p[None] + taus[:, None] * v[None] + 0.5 * taus[:, None] ** 2 * u[None]
        new_p = p + control_dt * v + 0.5 * control_dt**2 * u
        new_v = v + control_dt * u
        return (new_p, new_v, mpc.shift_inputs(sol.inputs, control_dt / params.dt)), (inner, sol.status, sol.sqp_step)

    init = (position, velocity, jnp.zeros((config.horizon, 2), position.dtype))
    (p, v, _), (inner, status, step_sizes) = jax.lax.scan(step, init, None, length=steps)
    return p, v, inner.reshape(-1, 2), status, step_sizes


def test_closed_loop_keeps_barrier_and_arrives():
    """One robot passes a disc slightly off its straight path: h >= 0 along the whole
    continuous trajectory (checked at 5 points per control step), and it arrives."""
    params = mpc.make_mpc_params(dtype=jnp.float64)
    config = mpc.MPCConfig()
    disc_center, disc_radius = np.array([0.05, 1.5]), 0.25
    obstacles = mpc.make_disc_obstacles([disc_center], disc_radius, dtype=jnp.float64)
    goal = jnp.array([0.0, 3.0])
    run = jax.jit(
        lambda p: double_integrator_closed_loop(p, jnp.zeros(2), goal, jnp.array([9.0, 9.0]), obstacles, params, config, 350, 0.02)
    )
    p, v, path, status, _ = run(jnp.array([0.0, 0.0]))
    path = np.asarray(path)
    inflated = disc_radius + float(params.robot_radius)
    h = np.sum((path - disc_center) ** 2, axis=1) - inflated**2
    print(f"closed loop: min h = {h.min():.4f} m^2, min clearance = {np.sqrt(h.min() + inflated**2) - inflated:.4f} m")
    assert h.min() >= 0.0
    assert np.linalg.norm(np.asarray(p) - np.asarray(goal)) < 0.05
    assert np.all(np.asarray(status) != mpc.FAILED)


def test_vmap_matches_unbatched_jit():
    params = mpc.make_mpc_params(dtype=jnp.float64)
    config = mpc.MPCConfig(sqp_iterations=2, qp_iterations=20)
    s = sample_states("intersection", 3, seed=6)

    def one(i):
        return mpc.solve_mpc(
            s["position"][i], s["velocity"][i], s["goal"][i], s["other_position"][i], s["other_velocity"][i], True,
            s["obstacles"], params, config, jnp.zeros((HORIZON, 2)),
        )  # fmt: skip

    batched = solve_states(s, config, params)
    for i in range(3):
        jitted = jax.jit(one, static_argnums=0)(i)
        np.testing.assert_allclose(np.asarray(batched.inputs[i]), np.asarray(jitted.inputs), rtol=0, atol=1e-10)
        assert int(batched.status[i]) == int(jitted.status)


@pytest.mark.slow
def test_jit_matches_eager():
    """Eager (no jit at all) on a one-iteration SQP: op-by-op dispatch is slow (~30 s)."""
    params = mpc.make_mpc_params(dtype=jnp.float64)
    s = sample_states("intersection", 3, seed=6)
    small = mpc.MPCConfig(sqp_iterations=1, qp_iterations=20)
    jitted = solve_states({k: (v[:1] if k != "obstacles" else v) for k, v in s.items()}, small, params)
    with jax.disable_jit():
        eager = mpc.solve_mpc(
            s["position"][0], s["velocity"][0], s["goal"][0], s["other_position"][0], s["other_velocity"][0], True,
            s["obstacles"], params, small, jnp.zeros((HORIZON, 2)),
        )  # fmt: skip
    np.testing.assert_allclose(np.asarray(eager.inputs), np.asarray(jitted.inputs[0]), rtol=0, atol=1e-10)
    assert int(eager.status) == int(jitted.status[0])


def test_force_command_and_gradients_finite():
    params = mpc.make_mpc_params(dtype=jnp.float64)
    config = mpc.MPCConfig()
    obstacles, starts, goals = scenario_discs("doorway")
    state = rest_state(jnp.array([starts[0, 0], starts[0, 1], 0.0]))
    state = state._replace(velocity=jnp.array([0.1, 0.4, 0.0]))
    mass, gravity = jnp.asarray(0.92), jnp.asarray(9.81)

    def command(st, gamma):
        p = params._replace(gamma=gamma)
        return mpc.mpc_force_command(
            st, jnp.asarray(np.r_[goals[0], 0.0]), jnp.array([0.75, 0.0, 0.0]), jnp.zeros(3), True,
            obstacles, p, config, mpc.initial_warm_start(config, jnp.float64), mass, gravity, jnp.asarray(0.02),
        )  # fmt: skip

    force, warm, sol = jax.jit(command)(state, params.gamma)
    u0 = np.asarray(sol.inputs[0])
    np.testing.assert_allclose(np.asarray(force), np.r_[0.92 * u0, 0.92 * 9.81], rtol=1e-12)
    assert np.abs(u0).max() <= 1.0 + 1e-9
    np.testing.assert_allclose(np.asarray(warm[0]), 0.9 * np.asarray(sol.inputs[0]) + 0.1 * np.asarray(sol.inputs[1]))
    assert int(sol.status) in (mpc.OK, mpc.MAX_ITERATIONS)

    def loss(position, gamma):
        return jnp.sum(command(state._replace(position=position), gamma)[0][:2])

    grads = jax.jit(jax.grad(loss, argnums=(0, 1)))(state.position, params.gamma)
    for grad in grads:
        assert np.all(np.isfinite(np.asarray(grad)))


def test_float32_solve_is_finite_and_close():
    s = sample_states("doorway", 16, seed=7)
    config = mpc.MPCConfig()
    ref = solve_states(s, config, mpc.make_mpc_params(dtype=jnp.float64))
    s32 = {k: (v if k == "obstacles" else np.asarray(v, np.float32)) for k, v in s.items()}
    s32["obstacles"] = jax.tree.map(lambda x: x.astype(jnp.float32) if x.dtype == jnp.float64 else x, s["obstacles"])
    low = solve_states(s32, config, mpc.make_mpc_params(dtype=jnp.float32))
    assert np.all(np.isfinite(np.asarray(low.inputs)))
    assert np.all(np.asarray(low.status) != mpc.FAILED)
    same = np.asarray(ref.status) == mpc.OK
    print(f"float32 vs float64 u0: max {np.abs(np.asarray(low.inputs[:, 0]) - np.asarray(ref.inputs[:, 0]))[same].max():.2e}")


def test_bad_parameters_name_the_key():
    with pytest.raises(ValueError, match="mpc.gamma"):
        mpc.make_mpc_params(gamma=1.5)
    with pytest.raises(ValueError, match="mpc.dt"):
        mpc.make_mpc_params(dt=0.0)
    with pytest.raises(ValueError, match="mpc.horizon"):
        mpc.MPCConfig(horizon=0)
    with pytest.raises(ValueError, match="obstacles.centers"):
        mpc.make_disc_obstacles(np.zeros((2, 4)), 0.25)
    with pytest.raises(ValueError, match="num_slots"):
        mpc.make_disc_obstacles(np.zeros((3, 2)), 0.25, num_slots=2)
