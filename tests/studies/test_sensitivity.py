"""lpjax.sensitivity: reverse-mode gradients through the rollout against central finite differences of
the same outcomes, the outcomes' and keys' errors, the pieces (the indexed nearest search, the relaxed
liveness step, the arrival-time interpolation, the host-side config map's derivative).

Tolerance of the finite-difference checks (float64, h = 1e-6 max(|x|, 1e-2)): the central quotient's
truncation error is h^2 |f'''| / 6 and its rounding error about eps_f / h, eps_f the outcome's
evaluation noise. Measured on these runs, the quotients with h and 10 h agree to < 1e-7 relative
(the curvature term is below that), and eps_f ~ 1e-14 gives ~1e-8 relative; so rtol = 1e-4 with an
absolute floor of 1e-6 (outcome unit per key unit, against gradients of 1e-4 to 3) leaves a margin
of 100 or more while a missing term (the LQR gains' dependence on the mass: ~0.3 relative; a
threshold interpolated from zeta left out) fails it. Run 0, the nominal run of the symmetric
intersection, sits on the yielder's tie (both robots' speeds equal to rounding before they meet), so
its outcome jumps within any step in a key that changes the approach speeds (nominal.preferred_speed,
plant.mass; docs/sensitivity.md): the checks compare the jittered runs 1..N.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from helpers import compose_config
from lpjax.sim import from_config as config_lib
from lpjax.sensing import nearest as nearest_lib
from lpjax.sim import relax
from lpjax.studies import sensitivity
from lpjax.controllers import livepoint
from lpjax.liveness.pairwise import liveness_angle, threshold_from_zeta
from lpjax.dynamics.plant import QuadState
from lpjax.config.schema import ConfigError
from lpjax.sim.types import replaced

KEYS = ["liveness.zeta", "cbf.delta", "cbf.alpha0", "cbf.alpha1", "nominal.preferred_speed", "plant.mass",
        "mc.init_noise"]
RTOL, ATOL = 1e-4, 1e-6


# -- names and keys -----------------------------------------------------------------------------------


def test_outcome_names_and_their_errors():
    assert sensitivity.outcome_names() == ["soft_min_robot_distance", "soft_min_obstacle_clearance",
                                           "arrival_time_surrogate", "region_speed", "region_dspeed"]
    with pytest.raises(ConfigError, match=r"^outcome: 'arrival_time' is not an outcome \(did you mean "
                                          r"arrival_time_surrogate\?\); outcomes: soft_min_robot_distance, ") as error:
        sensitivity.outcome(["scenario=intersection"], "arrival_time", runs=1)
    assert "\n" not in str(error.value) and "region_dspeed" in str(error.value)
    with pytest.raises(ConfigError, match=r"^outcome: 'x' is not an outcome; outcomes: "):
        sensitivity.gradient(["scenario=intersection"], "x", ["cbf.delta"], runs=1)


@pytest.mark.parametrize("key, message", [
    ("cbf.delat", r"^wrt: 'cbf.delat' is not a config key \(did you mean cbf.delta\?\); wrt takes the dynamic "
                  r"number keys: .*cbf.alpha0, cbf.alpha1, cbf.braking_rate, cbf.delta.*liveness.zeta.*mc.init_noise"),
    ("sim.steps", r"^wrt: sim.steps is static \(it selects the compiled program's code or shapes\), not "
                  r"differentiable; wrt takes the dynamic number keys: "),
    ("cbf.barrier", r"^wrt: cbf.barrier is static "),
    ("mc.seed", r"^wrt: mc.seed is dynamic but takes int values, not differentiable; wrt takes "),
    ("fidelity.divide_by_mass", r"^wrt: fidelity.divide_by_mass is dynamic but takes bool values"),
])
def test_wrt_names_the_key_and_what_is_allowed(key, message):
    with pytest.raises(ConfigError, match=message) as error:
        sensitivity.gradient(["scenario=intersection"], "region_speed", ["cbf.delta", key], runs=1)
    assert "\n" not in str(error.value)


def test_other_errors_are_one_line():
    for call, message in (
        (lambda: sensitivity.gradient(["scenario=intersection"], "region_speed", ["cbf.delta", "cbf.delta"], runs=1),
         r"^wrt: cbf.delta given twice$"),
        (lambda: sensitivity.outcome(["cbf.delta=0.1,0.2"], "region_speed", runs=1),
         r"^cbf.delta: swept; lpjax.sensitivity takes one point"),
        (lambda: sensitivity.outcome(["liveness.hold=angle"], "region_speed", runs=1),
         r"^sensitivity.relax=true: liveness.hold=angle is not relaxed"),
        (lambda: sensitivity.outcome(["cbf.delta=-1"], "region_speed", runs=1),
         r"^cbf.delta=-1: must be a finite number > 0$"),
        (lambda: sensitivity.outcome(["mc.runs=3"], "region_speed", runs=1), r"^mc.runs: given twice"),
    ):
        with pytest.raises(ConfigError, match=message):
            call()
    keys = sensitivity.differentiable_keys()
    assert set(KEYS) <= set(keys) and "sim.steps" not in keys and "mc.seed" not in keys
    assert "sensitivity.liveness_temperature" in keys and "plant.inertia" in keys


# -- the config map's derivative (host side) ------------------------------------------------------------


def test_tangents_follow_the_config_map():
    """d SimParams / d key by the host's central differences: the LQR gain Kd = sqrt(1 + 2 m) (Q = R = I)
    moves with the mass, liveness.thresh = pi/4 - atan(1/zeta) with zeta unless it is set, the
    start jitter's std with mc.init_noise, and nothing else moves."""
    setup = sensitivity._compose([sensitivity._full_overrides(["sim.dtype=float64"], 1, None)])[0]
    keys = ("plant.mass", "liveness.zeta", "mc.init_noise", "cbf.delta")
    params, noise, settings = sensitivity.tangents(setup.raw, keys, np.float64)
    m, zeta = 0.92, 2.0
    np.testing.assert_allclose(params.nominal_gains.velocity_gain[0], np.eye(3) / math.sqrt(1 + 2 * m), rtol=1e-8)
    np.testing.assert_allclose(params.nominal_gains.position_gain[0], 0.0, atol=1e-8)
    assert params.plant.mass[0] == pytest.approx(1.0, rel=1e-8)
    assert params.plant.acceleration_divisor[0] == pytest.approx(1.0, rel=1e-8)
    assert params.liveness.thresh[1] == pytest.approx(1 / (1 + zeta ** 2), rel=1e-7)
    assert params.liveness.zeta[1] == pytest.approx(1.0, rel=1e-8)
    assert noise.tolist() == pytest.approx([0.0, 0.0, 1.0, 0.0], rel=1e-8)
    assert params.cbf.delta.tolist() == pytest.approx([0.0, 0.0, 0.0, 1.0], rel=1e-8)
    moved = [path for path, leaf in jax.tree_util.tree_leaves_with_path(params) if np.any(leaf[3] != 0)]
    assert len(moved) == 1, moved  # cbf.delta moves delta alone
    assert np.all(np.isfinite(np.concatenate([np.ravel(x) for x in jax.tree.leaves(params)])))  # inf leaves stay 0
    fixed = sensitivity._compose([sensitivity._full_overrides(["sim.dtype=float64", "liveness.thresh=0.3"], 1,
                                                              None)])[0]
    assert sensitivity.tangents(fixed.raw, ("liveness.zeta",), np.float64)[0].liveness.thresh[0] == 0.0
    assert settings.distance_temperature.tolist() == [0.0] * 4


# -- the pieces ---------------------------------------------------------------------------------------


def test_indexed_search_is_matmul_with_a_gradient():
    """sim.nearest's "indexed" (the gradient mode's): matmul's slot, the point and distance recomputed,
    so a gradient flows through the chosen point; it equals the direct search's; matmul's blocks reverse mode."""
    rng = np.random.default_rng(0)
    unit = jnp.asarray(rng.normal(size=(200, 3)))
    unit = unit / jnp.linalg.norm(unit, axis=1, keepdims=True)
    centers = jnp.asarray(rng.normal(size=(3, 3)))
    queries = jnp.asarray(rng.normal(size=(24, 3)) * 1.5)
    mask = jnp.asarray([True, False, True])
    points = (centers[:, None] + 0.3 * unit[None]).reshape(-1, 3)
    slots = jnp.ones(points.shape[0], bool)

    def spheres(search):
        def total(q, c, r):
            found = jax.vmap(lambda x: nearest_lib.nearest_on_spheres(x, unit, c, r, mask, search))(q)
            return jnp.sum(found.squared_distance), found
        return total

    def static(search):
        def total(q):
            return jnp.sum(jax.vmap(lambda x: nearest_lib.nearest_on_static_spheres(x, points, slots, centers, 0.3,
                                                                                  unit, search).squared_distance)(q))
        return total

    @jax.jit
    def both(q, c, r):
        out = {}
        for search in ("direct", "indexed"):
            (_, found), grads = jax.value_and_grad(spheres(search), argnums=(0, 1, 2), has_aux=True)(q, c, r)
            out[search] = found, grads, jax.grad(static(search))(q)
        return out

    out = both(queries, centers, jnp.asarray(0.3))
    (found, grads, static_grad), (want, want_grads, want_static) = out["indexed"], out["direct"]
    matmul = jax.jit(jax.vmap(lambda x: nearest_lib.nearest_on_spheres(x, unit, centers, 0.3, mask, "matmul")))(queries)
    for got in (found, matmul):
        np.testing.assert_array_equal(got.index, want.index)
        np.testing.assert_allclose(got.squared_distance, want.squared_distance, rtol=1e-14)
        np.testing.assert_allclose(got.point, want.point, rtol=1e-14, atol=1e-15)
    for got, expected in zip(grads + (static_grad,), want_grads + (want_static,)):
        np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-14)
    assert float(jnp.abs(grads[1]).sum()) > 0 and float(jnp.abs(grads[2])) > 0  # through the centres and radius
    with pytest.raises(ValueError, match="Linearization failed"):  # traced (jit, scan): the custom_vmap rule
        jax.jit(jax.grad(lambda q: spheres("matmul")(q, centers, 0.3)[0]))(queries)


def _states(positions, velocities):
    p = jnp.asarray([[*x, 0.0] for x in positions], jnp.float64)
    v = jnp.asarray([[*x, 0.0] for x in velocities], jnp.float64)
    return QuadState(p, v, jnp.broadcast_to(jnp.eye(3), (2, 3, 3)), jnp.zeros((2, 3)))


def test_relaxed_liveness_step():
    """The sigmoid threshold: at a small temperature the hard step's factors; its derivative in
    liveness.thresh (zero for the hard step) equals the difference quotient; presence fades a pair."""
    cfg = compose_config("sim.dtype=float64", "sensitivity.relax=true")
    config, params = config_lib.sim_config_from_config(cfg), config_lib.sim_params_from_config(cfg)
    moving = jnp.ones((2,), bool)
    hard_step = jax.jit(lambda st: livepoint.liveness_decision(st, moving, params, config))
    relaxed_step = jax.jit(lambda st, p, presence=None: livepoint.relaxed_liveness_decision(st, moving, presence, p,
                                                                                            config))
    # crossing at right angles, speeds 0.9 and 1.0: ell = 0.053 < thresh (flagged); later ell = 0.575
    for positions, velocities in (([(0.0, -1.0), (-1.0, 0.0)], [(0.0, 0.9), (1.0, 0.0)]),
                                  ([(0.0, -0.4), (-0.9, 0.0)], [(0.0, 0.58), (1.16, 0.0)])):
        states = _states(positions, velocities)
        hard = hard_step(states)
        sharp = relaxed_step(states, replaced(params, {"sensitivity.liveness_temperature": jnp.asarray(1e-4)}))
        np.testing.assert_allclose(sharp.speed_factor, hard.speed_factor, rtol=1e-12)
        assert bool(sharp.flagged) == bool(hard.flagged)
    states = _states([(0.0, -1.0), (-1.0, 0.0)], [(0.0, 0.9), (1.0, 0.0)])
    dp = states.position[1] - states.position[0]
    dv = states.velocity[1] - states.velocity[0]
    near = replaced(params, {"liveness.thresh": liveness_angle(dp, dv, 1e-8, True) + 0.01})  # on the sigmoid's slope

    def factor(thresh):
        return livepoint.relaxed_liveness_decision(states, moving, None, replaced(near, {"liveness.thresh": thresh}),
                                                   config).speed_factor[0]

    t, h = near.liveness.thresh, 1e-6
    slope, value = jax.jit(jax.grad(factor)), jax.jit(factor)
    assert float(slope(t)) == pytest.approx(float((value(t + h) - value(t - h)) / (2 * h)), rel=1e-6)
    assert float(slope(t)) < 0  # a lower threshold flags less: the slower robot slows less
    faded = relaxed_step(states, params, jnp.asarray([1.0, 1e-9]))
    np.testing.assert_allclose(faded.speed_factor, 1.0, atol=1e-8)


def test_arrival_time_is_the_interpolated_crossing():
    """A robot moving at 0.5 m/s straight to its goal from 1 m away crosses r = 0.1 at t* = 1.8 s,
    whatever the step grid; t* is continuous where the crossing moves from one step to the next; a
    robot that never arrives gets the horizon plus its remaining distance at the preferred speed."""
    cfg = compose_config("sim.dtype=float64", "sim.steps=150")
    config, params = config_lib.sim_config_from_config(cfg), config_lib.sim_params_from_config(cfg)

    class Scene:
        goals = jnp.asarray([[1.0, 0.0, 0.0], [0.0, 5.0, 0.0]])

    def trace(start_x, speed=0.5):
        t = (jnp.arange(150) + 1) * 0.02
        x = jnp.minimum(start_x + speed * t, 0.95)
        first = jnp.stack([x, 0 * x, 0 * x], -1)
        second = jnp.broadcast_to(jnp.asarray([0.0, 0.0, 0.0]), first.shape)  # stays 5 m away
        position = jnp.stack([first, second], 1)
        return sensitivity.Trace(position, None, None, None, jnp.asarray([[start_x, 0.0, 0.0], [0.0, 0.0, 0.0]]))

    arrival = jax.jit(lambda start: sensitivity.arrival_times(trace(start), params, Scene, config))
    times = arrival(0.0)
    assert float(times[0]) == pytest.approx(1.8, abs=1e-12)
    assert float(times[1]) == pytest.approx(150 * 0.02 + 4.9 / 1.0, abs=1e-12)
    # start 1e-9 either side of the crossing landing on a step's end: no jump
    edge = 0.9 - 0.5 * 0.02 * 90
    below, above = (float(arrival(edge + s)[0]) for s in (-1e-9, 1e-9))
    assert abs(below - above) < 1e-8
    assert float(jax.jit(jax.grad(lambda s: arrival(s)[0]))(0.0)) == pytest.approx(-2.0, rel=1e-9)


def test_soft_min_bounds_and_region_weight():
    values = jnp.asarray([0.3, 0.2, 0.25, 0.9])
    weights = jnp.asarray([1.0, 1.0, 1.0, 0.0])
    soft = float(sensitivity._soft_min(values, weights, 0.01))
    assert 0.2 - 0.01 * math.log(3) <= soft <= 0.2
    assert float(sensitivity._soft_min(jnp.asarray([0.1, 0.5]), jnp.asarray([0.0, 1.0]), 0.01)) == pytest.approx(0.5)
    box = sensitivity.region_weight(jnp.asarray([[0.0, 0.0, 0.0], [0.25, 0.0, 0.0], [1.0, 0.0, 0.0]]),
                                    jnp.asarray([-0.25, -0.25, -jnp.inf]), jnp.asarray([0.25, 0.25, jnp.inf]), 0.02)
    assert float(box[0]) == pytest.approx(1.0, abs=1e-4) and float(box[1]) == pytest.approx(0.5, abs=1e-4)
    assert float(box[2]) < 1e-15
    # an unbounded side gives no nan in the temperature's gradient
    assert np.isfinite(float(jax.grad(lambda t: sensitivity.region_weight(
        jnp.asarray([0.1, 0.0, 0.0]), jnp.asarray([-0.25, -jnp.inf, -jnp.inf]), jnp.asarray([0.25, jnp.inf, jnp.inf]),
        t))(0.02)))


def test_relax_crossing_and_fade():
    crossing = relax.update_crossing(relax.initial_crossing(2, jnp.float64), jnp.asarray([0.12, 0.5]),
                                     jnp.asarray([0.08, 0.45]), 0.1, 1.0, 0.02)
    assert float(crossing[0]) == pytest.approx(1.01) and float(crossing[1]) == relax.NOT_CROSSED
    seen = relax.seen_positions(jnp.asarray([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]), jnp.asarray([0.0, 0.0, 0.0]),
                                jnp.asarray([relax.NOT_CROSSED, 1.0]), 1.1, 0.1, 0.2)
    np.testing.assert_allclose(seen, [[0.0, 0.0, 0.0], [1.2, 0.0, 0.0]])  # 0.2 m per 0.1 s, away from the viewer
    assert relax.presence(jnp.asarray([1.0]), 1.2, 0.1).tolist() == pytest.approx([math.exp(-2)])


# -- gradients through the rollout against finite differences -----------------------------------------


#: An objective that weighs every outcome to a similar size (distances ~0.2 m, times ~3 s, speeds ~1 m/s,
#: speed changes ~0.005 m/s per step): a wrong term in any of them moves the sum beyond the tolerance.
WEIGHTS = {"soft_min_robot_distance": 1.0, "soft_min_obstacle_clearance": 1.0, "arrival_time_surrogate": 0.1,
           "region_speed": 0.3, "region_dspeed": 30.0}


def test_gradient_matches_finite_differences(monkeypatch):
    """Every key named in issue 18, intersection, 150 steps (the robots meet, the liveness step acts,
    both arrive at about 2.8 s), float64, relaxed (the default): the gradient of a weighted sum of every outcome (one jax.grad)
    against the sum of their difference quotients. The direct search and XLA's -O1 (the least compile
    plus run time measured here, about 55 s on 2 cores with a cold cache; the indexed search is checked
    against direct above, through the rollout and per outcome in the slow tests)."""
    monkeypatch.setattr(sensitivity, "COMPILER_OPTIONS", {"xla_backend_optimization_level": 1})
    overrides = ["scenario=intersection", "sim.dtype=float64", "sim.steps=150", "sim.nearest=direct"]
    frame = sensitivity.gradient(overrides, WEIGHTS, KEYS, runs=3)
    quotient = sensitivity.finite_difference(overrides, None, KEYS, runs=3)
    per_run = frame.attrs["per_run"]
    fd = sum(weight * quotient[name] for name, weight in WEIGHTS.items())
    runs = [1, 2, 3]
    bad = (per_run.loc[runs] - fd.loc[runs]).abs() > RTOL * fd.loc[runs].abs() + ATOL
    assert not bad.to_numpy().any(), f"gradient:\n{per_run[bad]}\ndifference quotient:\n{fd[bad]}"
    assert (per_run.loc[0, "mc.init_noise"] == 0)  # the nominal run has no jitter
    for name in WEIGHTS:  # every outcome moves with the keys (each term counts in the check)
        assert (quotient[name].loc[runs].abs() > 1e-3 * quotient[name].abs().max().max()).to_numpy().sum() > 10
    # gradient(): indexed by key, the mean and its standard error over the 4 runs
    assert list(frame.columns) == ["mean", "sem"] and list(frame.index) == KEYS and frame.index.name == "key"
    np.testing.assert_allclose(frame["mean"], per_run.mean(), rtol=1e-12)
    np.testing.assert_allclose(frame["sem"], per_run.std(ddof=1) / 2.0, rtol=1e-12)  # / sqrt(4 runs)
    # outcome(): the values the gradient differentiates (from the program finite_difference compiled)
    values = sensitivity.outcome(overrides, WEIGHTS, runs=3)
    assert values.shape == (4,)
    np.testing.assert_allclose(values, frame.attrs["values"], rtol=1e-12)
    time = sensitivity.outcome(overrides, "arrival_time_surrogate", runs=3)
    assert np.all((time > 2.3) & (time < 150 * 0.02))  # 1.9 m at about 1 m/s, one robot yielding: arrived


def _compare(jacobian, quotient, runs):
    gradient, fd = jacobian.attrs["per_run"].loc[runs], quotient.loc[runs]
    bad = (gradient - fd).abs() > RTOL * fd.abs() + ATOL
    assert not bad.to_numpy().any(), f"gradient:\n{gradient[bad]}\ndifference quotient:\n{fd[bad]}"


@pytest.mark.slow
@pytest.mark.parametrize("scenario, relaxed", [("intersection", "true"), ("doorway", "true"),
                                               ("intersection", "false"), ("doorway", "false")])
def test_gradients_match_finite_differences_indexed(scenario, relaxed):
    """Each outcome's gradient (jacobian(): one reverse pass per outcome) with the gradient mode's default
    search (indexed), 120 steps, both games, relaxed and the exact simulator's pathwise gradient
    (sensitivity.relax=false)."""
    overrides = [f"scenario={scenario}", "sim.dtype=float64", "sim.steps=120", f"sensitivity.relax={relaxed}"]
    runs = [1, 2, 3] if scenario == "intersection" else [0, 1, 2, 3]
    jacobian = sensitivity.jacobian(overrides, None, KEYS, runs=3)
    _compare(jacobian, sensitivity.finite_difference(overrides, None, KEYS, runs=3), runs)


@pytest.mark.slow
def test_same_runs_as_lpjax_run():
    """Unrelaxed, run i is run i of lpjax.run: the slower robot's interpolated arrival time lies within
    the step before the rows' arrival time (the doorway: the robots collide, the table has no time)."""
    import lpjax

    overrides = ["scenario=intersection", "sim.dtype=float64", "sim.steps=300", "sensitivity.relax=false"]
    surrogate = sensitivity.outcome(overrides, "arrival_time_surrogate", runs=7)
    rows = lpjax.run(overrides, runs=7).runs
    slower = rows[["arrival_time_0", "arrival_time_1"]].max(axis=1).to_numpy()
    success = (rows["status"] == "success").to_numpy()
    assert success.sum() >= 4
    assert np.all((surrogate[success] > slower[success] - 0.02 - 1e-9) & (surrogate[success] <= slower[success] + 1e-9))
