"""lpjax.studies.tuning: the objective's gradient against central differences of the objective itself, the
Adam loop on an analytic problem with a known minimiser (inside and outside the box), the box
respected, the one-line errors; then one short loop on the simulator (the loss goes down)."""

import numpy as np
import pytest

from lpjax.studies import tuning
from lpjax.config.schema import ConfigError

KEYS = ["liveness.zeta", "cbf.delta", "cbf.alpha0", "cbf.alpha1"]


def synthetic(target, robot_slope=0.0):
    """An analytic evaluate(): per run r (3 runs, offsets o_r), T = 3 + sum_k ((x_k - c_k - o_r) / w_k)^2,
    D = 0.25 + robot_slope * (x_delta - 0.1), C = 0.3; its exact Jacobian."""
    width = np.array([hi - lo for lo, hi in tuning.DEFAULT_BOUNDS.values()])
    offsets = np.array([-0.01, 0.0, 0.01])[:, None] * width

    def evaluate(overrides, keys):
        x = np.array([float(dict(o.split("=") for o in overrides)[k]) for k in keys])
        z = (x - target - offsets) / width  # (3, K)
        t = 3 + (z ** 2).sum(axis=1)
        d = np.full(3, 0.25 + robot_slope * (x[1] - 0.1))
        values = np.stack([t, d, np.full(3, 0.3)], axis=1)
        jac = np.zeros((3, 3, len(keys)))
        jac[:, 0] = 2 * z / width
        jac[:, 1, 1] = robot_slope
        return values, jac

    return evaluate


def test_objective_gradient_matches_central_differences():
    rng = np.random.default_rng(0)
    r, k = 5, 4
    a = rng.normal(size=(r, 3, k))
    b = np.array([3.0, 0.21, 0.11])[None, :] + rng.normal(scale=0.02, size=(r, 3))

    def outcomes(x):  # a smooth nonlinear map x -> outcomes per run, and its Jacobian
        values = b + np.tanh(a @ x)
        jac = (1 - np.tanh(a @ x) ** 2)[:, :, None] * a
        return values, jac

    x0 = rng.normal(scale=0.1, size=k)
    loss, grad, parts = tuning.objective(*outcomes(x0), weight=50.0, robot_margin=0.22, obstacle_margin=0.12)
    assert parts["penalty"] > 0  # some runs are inside the margins: the penalty term is exercised
    assert loss == pytest.approx(parts["time"] + parts["penalty"])
    h = 1e-6
    quotient = [(tuning.objective(*outcomes(x0 + h * e), 50.0, 0.22, 0.12)[0]
                 - tuning.objective(*outcomes(x0 - h * e), 50.0, 0.22, 0.12)[0]) / (2 * h) for e in np.eye(k)]
    np.testing.assert_allclose(grad, quotient, rtol=1e-6, atol=1e-8)


def test_adam_finds_an_interior_minimiser():
    target = np.array([2.5, 0.12, 6.0, 3.0])  # inside DEFAULT_BOUNDS
    start = {"liveness.zeta": 4.0, "cbf.delta": 0.08, "cbf.alpha0": 10.0, "cbf.alpha1": 8.0}
    result = tuning.tune([], initial=start, iterations=150, learning_rate=0.03, evaluate=synthetic(target))
    history = result.history
    assert len(history) == 151 and history["loss"].iloc[-1] < history["loss"].iloc[0] - 0.3
    assert history["penalty"].max() == 0  # D = 0.25 m, C = 0.3 m: above both margins
    width = np.array([hi - lo for lo, hi in tuning.DEFAULT_BOUNDS.values()])
    error = np.abs(np.array([result.best[k] for k in KEYS]) - target) / width
    assert error.max() < 0.01, error  # within 1 % of each box's width of the minimiser
    assert result.initial == start and result.overrides()[1].startswith("cbf.delta=0.1")


def test_iterates_stay_in_the_box_and_the_penalty_pushes_back():
    # the minimiser of the time lies below every key's box: the iterates end on the lower bounds
    target = np.array([0.0, 0.0, 0.0, 0.0])
    result = tuning.tune([], initial={"liveness.zeta": 2.0, "cbf.delta": 0.1, "cbf.alpha0": 4.0, "cbf.alpha1": 4.0},
                         iterations=60, learning_rate=0.1, evaluate=synthetic(target), weight=0.0)
    for key, (lo, hi) in tuning.DEFAULT_BOUNDS.items():
        assert (result.history[key] >= lo).all() and (result.history[key] <= hi).all(), key
        assert result.best[key] == pytest.approx(lo, abs=1e-9), key
    # with the robot distance falling as delta falls (D = 0.25 + 2 (delta - 0.1)) and a heavy penalty
    # below 0.25 m, delta settles where the penalty's pull balances the time's (0.0999 m), far above
    # its lower bound 0.05 m
    penalized = tuning.tune([], initial={"liveness.zeta": 2.0, "cbf.delta": 0.1, "cbf.alpha0": 4.0, "cbf.alpha1": 4.0},
                            iterations=200, learning_rate=0.05, weight=1e4, robot_margin=0.25,
                            evaluate=synthetic(target, robot_slope=2.0))
    assert penalized.history["cbf.delta"].iloc[-1] == pytest.approx(0.0999, abs=0.003)
    assert penalized.best["cbf.alpha0"] == pytest.approx(0.5, abs=1e-6)  # the others still go to their bounds


def test_errors_are_one_line():
    evaluate = synthetic(np.zeros(4))
    cases = [
        (dict(bounds={"cbf.dleta": (0.05, 0.2)}), "cbf.dleta"),
        (dict(bounds={"sim.steps": (100, 200)}), "'sim.steps' is not a tunable key"),
        (dict(bounds={"mc.init_noise": (0.0, 0.1)}), "mc.init_noise"),
        (dict(bounds={"cbf.delta": (0.2, 0.05)}), "low < high"),
        (dict(bounds={"cbf.delta": (-0.1, 0.2)}), "cbf.delta=-0.1: must be a finite number > 0"),
        (dict(bounds={"cbf.delta": (0.05, 0.2)}, initial={"cbf.delta": 0.5}), "cbf.delta=0.5 to start from"),
        (dict(bounds={"cbf.delta": (0.05, 0.2)}, initial={"cbf.alpha0": 1.0}), "cbf.alpha0"),
        (dict(iterations=-1), "iterations=-1"),
        (dict(learning_rate=float("nan")), "learning_rate=nan"),
    ]
    for kwargs, text in cases:
        kwargs.setdefault("initial", {"liveness.zeta": 2.0, "cbf.delta": 0.1, "cbf.alpha0": 4.0, "cbf.alpha1": 4.0}
                          if "bounds" not in kwargs else None)
        with pytest.raises(ConfigError) as info:
            tuning.tune([], evaluate=evaluate, **kwargs)
        assert text in str(info.value) and "\n" not in str(info.value), str(info.value)
    with pytest.raises(ConfigError, match="cbf.delta is set in base"):
        tuning.tune(["cbf.delta=0.1"], evaluate=evaluate)


def test_a_short_loop_on_the_simulator_lowers_the_loss():
    """Three Adam steps on the intersection (150 steps, 4 runs, float64): the loss goes down and the
    iterates stay in the box (one compile of the Jacobian program, about 50 s on 2 cores)."""
    result = tuning.tune(["scenario=intersection", "sim.dtype=float64", "sim.steps=150"], runs=3, iterations=3,
                         learning_rate=0.05)
    history = result.history
    assert len(history) == 4 and np.isfinite(history["loss"]).all()
    assert history["loss"].min() < history["loss"].iloc[0]
    for key, (lo, hi) in tuning.DEFAULT_BOUNDS.items():
        assert history[key].between(lo, hi).all(), key
    assert result.initial == {"liveness.zeta": 2.0, "cbf.delta": 0.1, "cbf.alpha0": 4.0, "cbf.alpha1": 4.0}
