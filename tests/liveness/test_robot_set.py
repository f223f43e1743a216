"""liveness.rule=set (lpjax.liveness.robot_set): the two-robot rule at k = 2, the liveness set and a
brute-force projection over all orientations at k = 3..8, masks and padding at k = 32, one cone
against proxsuite and scipy's NNLS, derivatives against difference quotients, LivePoint's step on
a hand case, a rollout, the config checks.

References are independent of the module: scipy.optimize.nnls on the dual of each cone (x = s +
G^T mu, mu = argmin_{mu >= 0} |G^T mu + s|), proxsuite's QP, enumeration of every acyclic
orientation of the conflicting pairs, hand-solved KKT systems.
"""

import dataclasses
import itertools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import nnls

from helpers import compose_config
from lpjax.sim import from_config as config_lib
from lpjax.liveness import robot_set as liveness_set
from lpjax.sim.from_config import ConfigError
from lpjax.controllers import livepoint
from lpjax.liveness.pairwise import project_to_liveness_set
from lpjax.dynamics.plant import QuadState
from lpjax.sim.types import replaced

project = jax.jit(liveness_set.project, static_argnames="by")
project_onto_cone = jax.jit(liveness_set.project_onto_cone)


def cone_rows(edges: np.ndarray, zeta: float) -> np.ndarray:
    """G of {x : G x >= 0}: e_a - zeta e_b for edges[a, b], then e_i for every robot."""
    k = edges.shape[0]
    rows = []
    for a, b in zip(*np.nonzero(edges)):
        row = np.zeros(k)
        row[a], row[b] = 1.0, -zeta
        rows.append(row)
    return np.vstack(rows + [np.eye(k)])


def nnls_projection(s: np.ndarray, edges: np.ndarray, zeta: float) -> np.ndarray:
    """The nearest point of the cone to s (Moreau: s + G^T mu with mu the dual NNLS solution)."""
    rows = cone_rows(edges, zeta)
    mu, _ = nnls(rows.T, -s, maxiter=100 * rows.shape[0])
    return s + rows.T @ mu


def proxsuite_projection(s: np.ndarray, edges: np.ndarray, zeta: float) -> np.ndarray:
    import proxsuite

    k = s.shape[0]
    rows = cone_rows(edges, zeta)
    qp = proxsuite.proxqp.dense.QP(k, 0, rows.shape[0])
    qp.settings.eps_abs = 1e-14
    qp.settings.eps_rel = 0.0
    qp.settings.max_iter = 100_000
    qp.init(np.eye(k), -s, None, None, rows, np.zeros(rows.shape[0]), np.full(rows.shape[0], 1e30))
    qp.solve()
    return qp.results.x


def random_conflict(rng, k: int, density: float, max_edges: int | None = None) -> np.ndarray:
    upper = np.triu(rng.uniform(size=(k, k)) < density, 1)
    if max_edges is not None:
        pairs = np.argwhere(upper)
        rng.shuffle(pairs)
        upper[:] = False
        for a, b in pairs[:max_edges]:
            upper[a, b] = True
    return upper | upper.T


def is_acyclic(edges: np.ndarray) -> bool:
    """Kahn's test: repeatedly remove the robots no remaining edge points to."""
    remaining = np.ones(edges.shape[0], bool)
    while remaining.any():
        indegree = edges[np.ix_(remaining, remaining)].sum(axis=0)
        if not (indegree == 0).any():
            return False
        remaining[np.flatnonzero(remaining)[indegree == 0]] = False
    return True


def brute_force(s: np.ndarray, conflict: np.ndarray, zeta: float) -> float:
    """The distance from s to the liveness set: the nearest of every acyclic orientation's cone."""
    pairs = np.argwhere(np.triu(conflict, 1))
    best = math.inf
    for signs in itertools.product((False, True), repeat=len(pairs)):
        edges = np.zeros_like(conflict)
        for (a, b), flip in zip(pairs, signs):
            edges[(b, a) if flip else (a, b)] = True
        if is_acyclic(edges):
            best = min(best, float(np.linalg.norm(nnls_projection(s, edges, zeta) - s)))
    return best


def components_are_cliques(conflict: np.ndarray) -> bool:
    k = conflict.shape[0]
    seen = np.zeros(k, bool)
    for start in range(k):
        if seen[start]:
            continue
        component, frontier = {start}, [start]
        while frontier:
            node = frontier.pop()
            for other in np.flatnonzero(conflict[node]):
                if other not in component:
                    component.add(int(other))
                    frontier.append(int(other))
        seen[list(component)] = True
        members = sorted(component)
        block = conflict[np.ix_(members, members)]
        if not np.all(block | np.eye(len(members), dtype=bool)):
            return False
    return True


def in_set(x: np.ndarray, conflict: np.ndarray, zeta: float, tol: float) -> bool:
    lead = x[:, None] - zeta * x[None, :] >= -tol
    return bool(np.all(lead | lead.T | ~conflict) and np.all(x >= -tol))


# ---------------------------------------------------------------------------------------------
# k = 2: the two-robot rule


def test_two_robots_equal_the_pairwise_rule():
    rng = np.random.default_rng(0)
    conflict = jnp.asarray([[False, True], [True, False]])
    for _ in range(200):
        s = rng.uniform(0, 2, 2)
        zeta = rng.uniform(1, 4)
        got = project(jnp.asarray(s), conflict, zeta)
        want = project_to_liveness_set(s[0], s[1], zeta)
        np.testing.assert_allclose(got.speeds, want.speeds, rtol=1e-12, atol=1e-15)
        # the same robot yields: the pairwise rule's yielding index is the one after the other
        assert bool(got.leads[1 - int(want.yielding), int(want.yielding)])
        assert bool(got.converged) and float(got.violation) <= 1e-15


@pytest.mark.parametrize("speed", [0.0, 0.7])
def test_two_robot_ties_the_lower_index_yields(speed):
    """Equal speeds s: both rules make robot 0 (the lower index) yield; zeta = 2, m = (2 s - s) / 5:
    robot 1 goes to s + m, robot 0 to s - 2 m (and at s = 0 nothing moves). By index the lower
    index yields whatever the speeds."""
    conflict = jnp.asarray([[False, True], [True, False]])
    got = project(jnp.asarray([speed, speed]), conflict, 2.0)
    m = (2.0 * speed - speed) / 5.0
    np.testing.assert_allclose(got.speeds, [speed - 2 * m, speed + m], rtol=1e-14, atol=0)
    want = project_to_liveness_set(speed, speed, 2.0)
    np.testing.assert_allclose(got.speeds, want.speeds, rtol=1e-14, atol=0)
    assert bool(got.leads[1, 0]) and not bool(got.leads[0, 1])
    by_index = project(jnp.asarray([1.0, 0.4]), conflict, 2.0, by="index")  # the faster robot 0 still yields
    assert bool(by_index.leads[1, 0])


def head_on_states(rng, k=2):
    """k robots on the x axis, even ones heading +x, odd ones -x, random speeds (a few equal)."""
    x = np.sort(rng.uniform(-2, 2, k))
    speeds = rng.uniform(0.2, 1.2, k)
    if rng.uniform() < 0.3:
        speeds[:] = speeds[0]
    direction = np.where(np.arange(k) % 2 == 0, 1.0, -1.0)
    p = np.stack([x, rng.normal(0, 0.01, k), np.zeros(k)], 1)
    v = np.stack([direction * speeds, np.zeros(k), np.zeros(k)], 1)
    return QuadState(jnp.asarray(p), jnp.asarray(v), jnp.broadcast_to(jnp.eye(3), (k, 3, 3)), jnp.zeros((k, 3)))


@pytest.mark.parametrize("yielding", ["slower", "lower_index"])
def test_two_robot_decision_equals_the_paper_step(yielding):
    cfg = compose_config("sim.dtype=float64", f"fidelity.yielding_robot={yielding}", "liveness.rule=set")
    sim, params = config_lib.sim_config_from_config(cfg), config_lib.sim_params_from_config(cfg)
    sim = dataclasses.replace(sim, num_robots=2)
    pairwise = jax.jit(lambda st, m: livepoint.liveness_decision(st, m, params, sim))
    setwise = jax.jit(lambda st, m: livepoint.set_liveness_decision(st, m, params, sim))
    rng = np.random.default_rng(1)
    flagged = 0
    for _ in range(40):
        states = head_on_states(rng)
        moving = jnp.asarray(rng.uniform(size=2) > 0.1)
        want, got = pairwise(states, moving), setwise(states, moving)
        np.testing.assert_array_equal(got.flagged, want.flagged)
        np.testing.assert_array_equal(got.yields, want.yields)
        np.testing.assert_allclose(got.speed_factor, want.speed_factor, rtol=1e-12)
        np.testing.assert_array_equal(np.asarray(got.partner)[np.asarray(want.yields)],
                                      np.asarray(want.partner)[np.asarray(want.yields)])
        flagged += int(want.flagged)
    assert flagged >= 20


# ---------------------------------------------------------------------------------------------
# k = 3..8: in the liveness set, against the brute force


def cases(seed: int, count: int):
    rng = np.random.default_rng(seed)
    for n in range(count):
        k = 3 + n % 6
        if n % 5 == 0 and k <= 5:
            conflict = ~np.eye(k, dtype=bool)  # a clique: the rule is optimal
        else:
            conflict = random_conflict(rng, k, rng.uniform(0.3, 0.9), max_edges=9)
        s = rng.uniform(0.1, 1.5, k)
        if n % 7 == 0:
            s[1] = s[0]  # a tie
        zeta = float(rng.choice([1.5, 2.0, 3.0]))
        yield s, conflict, zeta


def ratio_distribution(seed=0, count=120):
    """Distance of the set rule / distance of the best ordering, over :func:`cases` with s outside
    the set (1 where the rule is optimal)."""
    ratios, optimal_flags = [], []
    for s, conflict, zeta in cases(seed, count):
        got = project(jnp.asarray(s), jnp.asarray(conflict), zeta)
        best = brute_force(s, conflict, zeta)
        if best > 1e-12:
            ratios.append(float(np.linalg.norm(np.asarray(got.speeds) - s)) / best)
            optimal_flags.append(components_are_cliques(conflict))
    return np.asarray(ratios), np.asarray(optimal_flags)


def test_k3_to_8_land_in_the_set_and_are_never_nearer_than_the_best_ordering():
    checked_optimal = checked_other = 0
    for s, conflict, zeta in cases(0, 60):
        got = project(jnp.asarray(s), jnp.asarray(conflict), zeta)
        x = np.asarray(got.speeds)
        assert bool(got.converged)
        assert in_set(x, conflict, zeta, tol=1e-12)
        # the ordering's own cone, exactly (the brute force's projection for this orientation)
        np.testing.assert_allclose(x, nnls_projection(s, np.asarray(got.leads), zeta), atol=1e-12)
        distance, best = float(np.linalg.norm(x - s)), brute_force(s, conflict, zeta)
        assert distance >= best - 1e-12
        if components_are_cliques(conflict) or in_set(s, conflict, zeta, 0.0):
            assert distance == pytest.approx(best, abs=1e-12)
            checked_optimal += 1
        else:
            checked_other += 1
    assert checked_optimal >= 8 and checked_other >= 30


def test_a_joint_speed_already_live_is_left_alone():
    rng = np.random.default_rng(3)
    for _ in range(20):
        k = int(rng.integers(3, 9))
        conflict = random_conflict(rng, k, 0.6)
        s = 2.5 ** -rng.permutation(k).astype(float)  # every pair's ratio >= 2.5 >= zeta
        got = project(jnp.asarray(s), jnp.asarray(conflict), 2.0)
        np.testing.assert_array_equal(got.speeds, s)
        assert int(got.iterations) == 0


def test_a_path_where_the_speed_ordering_is_not_the_nearest():
    """a - b - c, speeds 1, 0.95, 0.9: the speed ordering chains 1 >= 2 x_b >= 4 x_c; making b the
    slowest of both pairs (x_a, x_c >= 2 x_b) is nearer: the documented non-optimal case."""
    s = np.asarray([1.0, 0.95, 0.9])
    conflict = np.asarray([[0, 1, 0], [1, 0, 1], [0, 1, 0]], bool)
    got = project(jnp.asarray(s), jnp.asarray(conflict), 2.0)
    other = nnls_projection(s, np.asarray([[0, 1, 0], [0, 0, 0], [0, 1, 0]], bool), 2.0)
    assert np.linalg.norm(other - s) < np.linalg.norm(np.asarray(got.speeds) - s)
    assert np.linalg.norm(other - s) == pytest.approx(brute_force(s, conflict, 2.0), abs=1e-12)


# ---------------------------------------------------------------------------------------------
# masks and padding, one cone against the solvers, derivatives


def test_k32_with_most_robots_masked_equals_the_small_problem():
    rng = np.random.default_rng(4)
    for _ in range(5):
        small_k = int(rng.integers(3, 7))
        conflict_small = random_conflict(rng, small_k, 0.7)
        s_small = rng.uniform(0.1, 1.5, small_k)
        slots = rng.choice(32, small_k, replace=False)
        s = rng.uniform(0, 1.5, 32)
        s[slots] = s_small
        conflict = np.zeros((32, 32), bool)
        conflict[np.ix_(slots, slots)] = conflict_small
        small = project(jnp.asarray(s_small), jnp.asarray(conflict_small), 2.0)
        big = project(jnp.asarray(s), jnp.asarray(conflict), 2.0)
        others = np.setdiff1d(np.arange(32), slots)
        np.testing.assert_array_equal(np.asarray(big.speeds)[others], s[others])
        # the same problem up to the order of the slots (ties in s apart, the ordering is the same)
        np.testing.assert_allclose(np.asarray(big.speeds)[slots], small.speeds, rtol=1e-13, atol=1e-15)


def test_a_masked_robot_in_livepoints_step_keeps_factor_one():
    """LivePoint's set step with robot 2 not moving: the others' factors are the two-robot problem's."""
    cfg = compose_config("sim.dtype=float64", "liveness.rule=set")
    sim, params = config_lib.sim_config_from_config(cfg), config_lib.sim_params_from_config(cfg)
    sim3 = dataclasses.replace(sim, num_robots=3)
    states = QuadState(jnp.asarray([[0.0, 0, 0], [1.0, 0, 0], [0.5, 0.01, 0]]),
                       jnp.asarray([[1.0, 0, 0], [-0.8, 0, 0], [0.0, -1.0, 0]]),
                       jnp.broadcast_to(jnp.eye(3), (3, 3, 3)), jnp.zeros((3, 3)))
    got = jax.jit(lambda st: livepoint.set_liveness_decision(st, jnp.asarray([True, True, False]), params, sim3))(states)
    want = project_to_liveness_set(1.0, 0.8, 2.0)
    np.testing.assert_allclose(got.speed_factor, [want.speeds[0] / 1.0, want.speeds[1] / 0.8, 1.0], rtol=1e-13)


@pytest.mark.parametrize("k", [4, 12, 32])
def test_one_cone_against_proxsuite_and_nnls(k):
    rng = np.random.default_rng(k)
    for _ in range(6):
        conflict = random_conflict(rng, k, rng.uniform(0.1, 0.8))
        s = rng.uniform(0, 1.5, k)
        edges = np.asarray(liveness_set.leader_edges(jnp.asarray(conflict), jnp.asarray(s)))
        x, violation, _, converged = project_onto_cone(jnp.asarray(s), jnp.asarray(edges), 2.0)
        assert bool(converged) and float(violation) <= 1e-14
        np.testing.assert_allclose(x, proxsuite_projection(s, edges, 2.0), atol=1e-8, rtol=0)
        np.testing.assert_allclose(x, nnls_projection(s, edges, 2.0), atol=1e-12, rtol=0)


def near_tie_crowd(rng, k=32):
    """The circle swap's joint speed after 40 steps, in kind: three faster robots, the rest within
    2e-6 m/s of each other (mirror images tie exactly), nearly every pair flagged. The speed
    ordering's cone then forces a chain spanning zeta^(k-1) ~ 2e9 (the normal equations of its
    active rows are singular in float64 and the active-set method cycles; the augmented system
    is not)."""
    s = 0.52 + 1e-7 * rng.integers(0, 20, k)
    s[:3] = [0.89, 0.62, 0.535]
    conflict = ~np.eye(k, dtype=bool)
    for a, b in rng.integers(0, k, (10, 2)):
        conflict[a, b] = conflict[b, a] = False
    np.fill_diagonal(conflict, False)
    return s, conflict


def test_near_ties_in_a_nearly_complete_conflict_graph_converge():
    rng = np.random.default_rng(7)
    for _ in range(4):
        s, conflict = near_tie_crowd(rng)
        got = project(jnp.asarray(s), jnp.asarray(conflict), 2.0)
        assert bool(got.converged) and int(got.iterations) <= 2 * 32
        np.testing.assert_allclose(got.speeds, nnls_projection(s, np.asarray(got.leads), 2.0), atol=1e-12, rtol=0)
        with jax.enable_x64(False):
            single = project(jnp.asarray(s, jnp.float32), jnp.asarray(conflict), jnp.float32(2.0))
            assert single.speeds.dtype == jnp.float32
            assert bool(single.converged) and float(single.violation) <= 1e-5
            assert np.all(np.asarray(single.speeds) >= 0)


def test_float32_projection_converges_near_the_float64_one():
    rng = np.random.default_rng(5)
    conflict = random_conflict(rng, 32, 0.5)
    s = rng.uniform(0.2, 1.2, 32)
    with jax.enable_x64(False):
        got = liveness_set.project(jnp.asarray(s, jnp.float32), jnp.asarray(conflict), jnp.float32(2.0))
        assert got.speeds.dtype == jnp.float32 and bool(got.converged)
        speeds = np.asarray(got.speeds, float)
    want = nnls_projection(s, np.asarray(liveness_set.leader_edges(jnp.asarray(conflict), jnp.asarray(s))), 2.0)
    np.testing.assert_allclose(speeds, want, atol=1e-5)


def test_derivatives_match_difference_quotients():
    rng = np.random.default_rng(6)
    conflict = jnp.asarray(random_conflict(rng, 6, 0.7))
    s = jnp.asarray(rng.uniform(0.3, 1.3, 6))
    weights = jnp.asarray(rng.normal(size=6))

    @jax.jit
    def outcome(speeds, zeta):
        return weights @ liveness_set.project(speeds, conflict, zeta).speeds

    grad_s, grad_zeta = jax.jit(jax.grad(outcome, argnums=(0, 1)))(s, 2.0)
    step = 1e-6
    for i in range(6):
        e = jnp.zeros(6).at[i].set(step)
        fd = (outcome(s + e, 2.0) - outcome(s - e, 2.0)) / (2 * step)
        assert float(grad_s[i]) == pytest.approx(float(fd), abs=1e-7)
    fd = (outcome(s, 2.0 + step) - outcome(s, 2.0 - step)) / (2 * step)
    assert float(grad_zeta) == pytest.approx(float(fd), abs=1e-7)
    assert abs(float(grad_zeta)) > 1e-3  # some constraint is active


# ---------------------------------------------------------------------------------------------
# LivePoint's step, a rollout, the config


def test_livepoint_step_three_robots_by_hand():
    """Robot 0 at x = 0 heading +x at 1.0; robots 1 and 2 at x = 1, 2 heading -x at 0.9 and 0.8:
    pairs (0, 1), (0, 2) approach head-on (flagged), (1, 2) separate (not flagged, approaching
    only). Pairwise: m_j = (2 s_j - 1) / 5 = 0.16, 0.12 -> s0 1 + 0.12 (its smaller factor),
    s1 0.58, s2 0.56, and s0'/s1' = 1.93 < 2: outside the set. Set: both cones' faces active,
    x0 = 2 x1 = 2 x2 = 2t, d/dt [(2t - 1)^2 + (t - 0.9)^2 + (t - 0.8)^2] = 12 t - 7.4 = 0 -> t = 37/60;
    multipliers x - s = l1 (1, -2, 0) + l2 (1, 0, -2): l1 = 0.85/6, l2 = 0.55/6 > 0 (so this is the
    projection)."""
    cfg = compose_config("sim.dtype=float64", "liveness.rule=set")
    sim, params = config_lib.sim_config_from_config(cfg), config_lib.sim_params_from_config(cfg)
    sim = dataclasses.replace(sim, num_robots=3)
    states = QuadState(jnp.asarray([[0.0, 0, 0], [1.0, 0, 0], [2.0, 0, 0]]),
                       jnp.asarray([[1.0, 0, 0], [-0.9, 0, 0], [-0.8, 0, 0]]),
                       jnp.broadcast_to(jnp.eye(3), (3, 3, 3)), jnp.zeros((3, 3)))
    moving = jnp.ones(3, bool)
    pairwise = jax.jit(lambda st: livepoint.liveness_decision(st, moving, params, sim))(states)
    np.testing.assert_allclose(pairwise.speed_factor, [1.12, 0.58 / 0.9, 0.56 / 0.8], rtol=1e-12)
    setwise = livepoint.set_liveness_decision(states, moving, params, sim)
    t = 37 / 60
    np.testing.assert_allclose(setwise.speed_factor, [2 * t, t / 0.9, t / 0.8], rtol=1e-12)
    np.testing.assert_array_equal(setwise.yields, [False, True, True])
    np.testing.assert_array_equal(setwise.partner[1:], [0, 0])
    # through the joint stage
    from lpjax.controllers.base import StepView

    plan = jax.jit(lambda st: livepoint.joint(StepView(st, moving, moving, jnp.asarray(True), jnp.asarray(0), ()),
                                              None, params, replaced(sim, {"liveness.rule": "set"})))(states)
    np.testing.assert_allclose(plan.data.speed_factor, setwise.speed_factor, rtol=0)


def test_crowd_rollout_steps_keep_the_commanded_speeds_in_the_set():
    """The first 60 control steps of the crowd (8 robots) with rule=set: every step's commanded joint
    speed (speed x factor) lies in the liveness set of that step's flagged pairs."""
    from lpjax.sim import rollout
    from lpjax.controllers.base import StepView

    cfg = compose_config("scenario=crowd", "liveness.rule=set", "sensor.point_budget=800", "mc.init_noise=0")
    scenario = config_lib.scenario_from_config(cfg)
    sim, params = config_lib.sim_config_from_config(cfg), config_lib.sim_params_from_config(cfg)

    def step(carry, _):
        moving = jnp.ones(8, bool)
        flag = livepoint._flags_and_roles(carry.states, moving, params, sim)[0]
        decision = livepoint.set_liveness_decision(carry.states, moving, params, sim)
        speed = jnp.linalg.norm(carry.states.velocity, axis=-1)
        return rollout.control_step(carry, scenario, params, sim)[0], (flag, speed, decision.speed_factor)

    carry = rollout.initial_carry(scenario.starts, sim)
    _, (flags, speeds, factors) = jax.jit(lambda c: jax.lax.scan(step, c, None, length=60))(carry)
    flags, speeds, factors = map(np.asarray, (flags, speeds, factors))
    assert flags.any(axis=(1, 2)).sum() >= 10  # the crowd's pairs were flagged
    assert flags[-1].sum() >= 2 * 3  # several pairs at once
    for flag, speed, factor in zip(flags, speeds, factors):
        commanded = speed * factor
        assert in_set(commanded, flag & (speed > 1e-3)[:, None] & (speed > 1e-3)[None, :], 2.0, tol=1e-5)


@pytest.mark.slow
def test_crowd_monte_carlo_set_deadlocks_only_where_pairwise_does():
    """Whole crowd runs (8 robots, 8 runs per rule, the default config): the set rule runs, and no
    run deadlocks under it that does not under the pairwise rule. True here because every run of
    both rules ends in robot contact (docs/liveness.md); with cbf.neighbor_motion=velocity and
    nominal.preferred_speed=0.5 it is not (10 of 64 set runs time out where pairwise collides)."""
    import lpjax

    results = lpjax.run(["scenario=crowd", "liveness.rule=pairwise,set"], runs=7)
    status = results.runs.pivot(index="run", columns="liveness.rule", values="status")
    assert len(status) == 8 and status.notna().all().all()
    assert not ((status["set"] == "deadlock") & (status["pairwise"] != "deadlock")).any()


def test_the_gradient_mode_refuses_the_relaxed_set_rule():
    from lpjax.studies import sensitivity

    with pytest.raises(ConfigError, match="liveness.rule='set': must be pairwise with sensitivity.relax=true"):
        sensitivity.gradient(["liveness.rule=set"], "soft_min_robot_distance", ["liveness.zeta"], runs=1)


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["doorway", "crowd"])
def test_the_gradient_mode_takes_the_set_rule_unrelaxed(scenario):
    """lpjax.sensitivity with sensitivity.relax=false: a reverse-mode gradient in liveness.zeta
    through 40 control steps with the set rule acting is finite (the doorway: 2 robots, flagged
    from step 2; the crowd: 8 robots; 66-75 s each on a loaded machine, so slow: the fast test
    below differentiates the set rule's step itself)."""
    from lpjax.studies import sensitivity

    overrides = [f"scenario={scenario}", "liveness.rule=set", "sim.steps=40", "sensor.point_budget=800",
                 "sim.dtype=float64", "sensitivity.relax=false"]
    gradient = sensitivity.gradient(overrides, "soft_min_robot_distance", ["liveness.zeta"], runs=1)
    assert np.isfinite(gradient.loc["liveness.zeta", "mean"])


def test_livepoint_set_step_derivatives_match_difference_quotients():
    """d (weights . speed_factor) / d (velocities, zeta) through LivePoint's set step (flags fixed
    nearby) at the three-robot hand case, reverse mode against central differences."""
    cfg = compose_config("sim.dtype=float64", "liveness.rule=set")
    sim = dataclasses.replace(config_lib.sim_config_from_config(cfg), num_robots=3)
    params = config_lib.sim_params_from_config(cfg)
    position = jnp.asarray([[0.0, 0, 0], [1.0, 0, 0], [2.0, 0, 0]])
    velocity = jnp.asarray([[1.0, 0.02, 0], [-0.9, 0, 0], [-0.8, 0.01, 0]])
    weights = jnp.asarray([0.3, -1.0, 0.7])

    @jax.jit
    def outcome(velocity, zeta):
        states = QuadState(position, velocity, jnp.broadcast_to(jnp.eye(3), (3, 3, 3)), jnp.zeros((3, 3)))
        zeta_params = replaced(params, {"liveness.zeta": zeta})
        decision = livepoint.set_liveness_decision(states, jnp.ones(3, bool), zeta_params, sim)
        return weights @ decision.speed_factor

    grad_v, grad_zeta = jax.jit(jax.grad(outcome, argnums=(0, 1)))(velocity, jnp.asarray(2.0))
    step = 1e-6
    for index in [(0, 0), (0, 1), (1, 0), (2, 0), (2, 1)]:
        e = jnp.zeros((3, 3)).at[index].set(step)
        fd = (outcome(velocity + e, 2.0) - outcome(velocity - e, 2.0)) / (2 * step)
        assert float(grad_v[index]) == pytest.approx(float(fd), abs=1e-6)
    fd = (outcome(velocity, 2.0 + step) - outcome(velocity, 2.0 - step)) / (2 * step)
    assert float(grad_zeta) == pytest.approx(float(fd), abs=1e-6) and abs(float(grad_zeta)) > 1e-2


def test_config_checks():
    sim = config_lib.sim_config_from_config(compose_config("liveness.rule=set"))
    assert sim.liveness.rule == "set"
    assert config_lib.sim_config_from_config(compose_config()).liveness.rule == "pairwise"
    for overrides, text in [
        (["liveness.rule=sets"], "did you mean set"),
        (["liveness.rule=set", "liveness.hold=angle"], "liveness.rule='set': must be pairwise with liveness.hold=angle"),
        (["liveness.rule=set", "fidelity=reference"],
         "liveness.rule='set': must be pairwise with fidelity.perturbation=velocity_state"),
        (["liveness.rule=set", "sensitivity.relax=true"], "liveness.rule='set': must be pairwise with sensitivity.relax=true"),
        (["liveness.rule=set", "controller=lol"], "liveness.rule='set': must be pairwise with controller.method=lol"),
        (["liveness.rule=set", "controller.liveness=false"], "pairwise with controller.liveness=false"),
    ]:
        with pytest.raises(ConfigError, match=text) as error:
            compose_config(*overrides)
        assert len(str(error.value).splitlines()) == 1
    with pytest.raises(ValueError, match="liveness.rule=set: needs liveness.hold=none"):
        replaced(sim, {"liveness.hold": "passed"})
    from lpjax.config.schema import DYNAMIC_KEYS

    assert "liveness.rule" not in DYNAMIC_KEYS


if __name__ == "__main__":  # the measured ratio distribution (docs/liveness.md)
    jax.config.update("jax_enable_x64", True)
    ratios, optimal = ratio_distribution(seed=0, count=300)
    print(f"{len(ratios)} cases with s outside the set; rule optimal by the clique argument in {optimal.sum()}")
    print(f"ratio = 1 (to 1e-9) in {np.mean(np.abs(ratios - 1) < 1e-9):.1%}; "
          f"quantiles 50/90/99/max: {np.quantile(ratios, [0.5, 0.9, 0.99]).round(4)} {ratios.max():.4f}")
    print(f"cliques: max |ratio - 1| = {np.abs(ratios[optimal] - 1).max():.2e}")


@pytest.mark.slow
def test_the_set_rule_on_two_cpu_devices_finishes(tmp_path):
    """The 16-robot circle swap with the set rule on two CPU devices, as a user runs it. With
    jnp.linalg.solve in the projection (LAPACK's batched kernel on the intra-op pool) this sweep
    hung for good (measured 2026-12-18: killed after 300 s with 7.8 s of CPU); lpjax.solvers.linear_solve
    has no such call."""
    import subprocess
    import sys

    command = [sys.executable, "-m", "lpjax.sweep", "scenario=circle_swap", "scenario.count=16", "liveness.rule=set",
               "mc.runs=31", "sim.steps=1000", "mc.devices=2", "mc.compile_cache=null", f"hydra.run.dir={tmp_path}"]
    result = subprocess.run(command, capture_output=True, text=True, timeout=900)
    assert result.returncode == 0, result.stderr[-2000:]
