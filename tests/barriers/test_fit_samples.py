"""The pruned quadratic-fit samples (lpjax.barriers.fit_samples, ``sim.nearest=matmul``) equal the
straightforward 216 x cloud evaluation bit for bit: on random queries near the doorway and
intersection clouds (window pass, first pass, second pass, whole spheres, batch fallback), under vmap and jit, and in
``fidelity=reference`` rollouts. Run in a fresh process with FMA contraction off
(``xla_cpu_max_isa=AVX``), as tests/test_speed.py explains: with it on, XLA may contract
(x^2 + y^2) + z^2 or c + r u into FMAs in one program and not in the other."""

import json
import os
import subprocess
import sys
import textwrap

import pytest

ENV = {**os.environ, "JAX_PLATFORMS": "cpu",
       "XLA_FLAGS": (os.environ.get("XLA_FLAGS", "") + " --xla_cpu_max_isa=AVX").strip()}

SAMPLES_SCRIPT = textwrap.dedent("""
    import json, sys
    import numpy as np, jax, jax.numpy as jnp
    from lpjax import barrier, fit_samples, sweep
    from lpjax.sensing.cloud import PointCloud
    from lpjax.config import scenario_from_config
    from lpjax.sensing.perception import perceived_cloud, perceived_nearest

    report = {}
    count = int(sys.argv[1])
    for name in sys.argv[2:]:
        (cfg, _), = sweep.compose_points([sweep.GridPoint([f"scenario={name}", "fidelity=reference"], {})])
        scenario = scenario_from_config(cfg)
        k = scenario.starts.shape[0]
        rng = np.random.default_rng(3)
        # robots near the obstacles and each other: the nearest point anywhere from the surfaces to
        # inside the other robot's sphere (where the first pass cannot decide)
        centres = np.asarray(scenario.static_cloud.points)[rng.integers(0, scenario.static_cloud.points.shape[0], count)]
        query = centres + rng.normal(scale=0.3, size=(count, 3)) * [1, 1, 0.1]
        other = query + rng.normal(size=(count, 3)) * rng.choice([0.01, 0.08, 0.3, 1.0], size=(count, 1))
        views = np.stack([query, other], axis=1)[:, :k]
        robot = np.zeros(count, np.int32)
        present = rng.uniform(size=(count, k)) > 0.1
        present[:, 0] = True
        radius = rng.choice([0.1, 0.15], size=count)
        query, views, radius = (jnp.asarray(x, jnp.float32) for x in (query, views, radius))

        def full(q, v, p, r, rb):
            cloud = perceived_cloud(rb, v, p, scenario, r)
            info = barrier.barrier_quadratic_fit(q, cloud, 0.1)
            return info.gradient, info.hessian, jax.vmap(lambda x: barrier.barrier_value(x, cloud, 0.1))(q + jnp.asarray(barrier.fit_offsets(), q.dtype))

        def pruned(q, v, p, r, rb, shift, spheres):
            point, d2, _ = perceived_nearest(rb, q, v, p, scenario, r)
            others = p & (jnp.arange(k) != rb)
            # the static points as a table, or (as lpjax.sim.rollout passes them) as spheres on the pattern
            static = ({"static_sphere_centers": scenario.static_sphere_centers,
                       "static_sphere_radius": scenario.static_sphere_radius} if spheres else {})
            minima = fit_samples.fit_minima(q, point + shift, scenario.static_cloud.points,
                                            scenario.static_cloud.mask, scenario.robot_sphere_unit, v, r, others,
                                            cover_cos=scenario.robot_sphere_cover_cos, **static)
            info = barrier.barrier_from_fit_samples(point, d2, 0.1, minima - 0.1 ** 2)
            return info.gradient, info.hessian, minima - 0.1 ** 2

        full_batch = jax.jit(jax.vmap(full))
        pruned_batches = [jax.jit(jax.vmap(lambda *a, s=spheres: pruned(*a, s))) for spheres in (False, True)]
        args = (query, views, jnp.asarray(present), radius, jnp.asarray(robot))
        anchors = jax.jit(jax.vmap(lambda *a: perceived_nearest(a[4], a[0], a[1], a[2], scenario, a[3])[0]))(*args)
        others = jnp.asarray(present) & (jnp.arange(k)[None] != robot[:, None])
        cover_cos = scenario.robot_sphere_cover_cos
        _, complete, _ = fit_samples._pruned_batch(query, anchors, scenario.static_cloud.points, scenario.static_cloud.mask,
                                                   scenario.robot_sphere_unit, views, radius, others,
                                                   fit_samples.STATIC_BLOCKS, fit_samples.SPHERE_BLOCKS,
                                                   cover_cos=cover_cos)
        complete = np.asarray(complete)
        second = {}
        for name_, cap in (("cap", cover_cos), ("no_cap", None)):
            second[name_] = np.asarray(fit_samples._pruned_batch(
                query, anchors, scenario.static_cloud.points, scenario.static_cloud.mask, scenario.robot_sphere_unit,
                views, radius, others, fit_samples.SECOND_STATIC_BLOCKS, fit_samples.SECOND_SPHERE_BLOCKS,
                cover_cos=cap)[1])
        deep = np.asarray(fit_samples.deep_queries(query, views, radius, others, scenario.robot_sphere_unit, cover_cos))
        grid = int(round(scenario.robot_sphere_unit.shape[0] ** 0.5))
        window_complete = np.asarray(fit_samples._window_batch(
            query, anchors, scenario.static_cloud.points, scenario.static_cloud.mask, scenario.robot_sphere_unit,
            views, radius, others, cover_cos, (scenario.static_sphere_centers, scenario.static_sphere_radius), grid,
            fit_samples.WINDOW_ROWS, fit_samples.WINDOW_COLUMNS)[1])
        no_shift = jnp.zeros((count, 3), jnp.float32)
        # a mixed batch (second pass for the undecided), an all-decided one (first pass only), one
        # whose anchors are 5 m off (the check rejects them: the whole batch falls back)
        easy = np.resize(np.flatnonzero(complete), count)
        # (and one whose size is not a whole number of slices: the last slice is padded)
        for rows, shift in ((np.arange(count), no_shift), (easy, no_shift), (np.arange(count), no_shift + 5.0),
                            (np.arange(count - 5), no_shift[5:])):
            batch = [jnp.asarray(np.asarray(a)[rows]) for a in args]
            expected = full_batch(*batch)
            for pruned_batch in pruned_batches:
                for e, g in zip(expected, pruned_batch(*batch, shift)):
                    np.testing.assert_array_equal(np.asarray(g), np.asarray(e))
        # no static points (as in the crowd scenario): the windows hold every candidate, with the
        # static table masked out and no sphere structure given
        empty = scenario._replace(static_cloud=PointCloud(scenario.static_cloud.points,
                                                          jnp.zeros_like(scenario.static_cloud.mask)),
                                  static_sphere_centers=None, static_sphere_radius=None)

        def empty_full(q, v, p, r, rb):
            cloud = perceived_cloud(rb, v, p, empty, r)
            offsets = jnp.asarray(barrier.fit_offsets(), q.dtype)
            return jax.vmap(lambda x: barrier.barrier_value(x, cloud, 0.1))(q + offsets)

        def empty_pruned(q, v, p, r, rb):
            point, _, _ = perceived_nearest(rb, q, v, p, empty, r)
            others = p & (jnp.arange(k) != rb)
            return fit_samples.fit_minima(q, point, empty.static_cloud.points, empty.static_cloud.mask,
                                          empty.robot_sphere_unit, v, r, others,
                                          cover_cos=empty.robot_sphere_cover_cos) - 0.1 ** 2

        np.testing.assert_array_equal(np.asarray(jax.jit(jax.vmap(empty_pruned))(*args)),
                                      np.asarray(jax.jit(jax.vmap(empty_full))(*args)))
        # unbatched: the straightforward evaluation
        one = fit_samples.fit_minima(query[0], anchors[0], scenario.static_cloud.points, scenario.static_cloud.mask,
                                     scenario.robot_sphere_unit, views[0], radius[0], others[0])
        np.testing.assert_array_equal(np.asarray(one - 0.1 ** 2), np.asarray(full_batch(*args)[2][0]))
        report[name] = {"first_pass_complete": int(complete.sum()), "second_pass_complete": int(np.sum(second["cap"])),
                        "second_pass_complete_without_cap": int(np.sum(second["no_cap"])),
                        "deep": int(deep.sum()), "window_complete": int(window_complete.sum()),
                        "queries": count}
    print(json.dumps(report))
""")


def check_samples(count, scenarios):
    result = subprocess.run([sys.executable, "-c", SAMPLES_SCRIPT, str(count), *scenarios], capture_output=True,
                            text=True, env=ENV, timeout=900, check=False)
    assert result.returncode == 0, result.stderr[-3000:]
    report = json.loads(result.stdout.strip().splitlines()[-1])
    print(report)
    for name, row in report.items():
        # every pass was exercised: some queries decided on the first pass, some on the second (more
        # blocks), the others only with whole spheres
        assert 0 < row["first_pass_complete"] < row["second_pass_complete"] < row["queries"], (name, row)
        # the cap test decides queries the block test alone cannot (a robot inside another's sphere),
        # and some queries are deep enough to go straight to whole spheres
        assert row["second_pass_complete_without_cap"] < row["second_pass_complete"], (name, row)
        # the window pass (the static points as spheres) decides some queries, not all; some are
        # deep enough to skip the block passes for whole spheres
        assert 0 < row["window_complete"] < row["queries"], (name, row)
        assert 0 < row["deep"] < row["queries"], (name, row)


def test_unit_sphere_grid_cover_bound_holds_and_is_tight():
    """Every direction is within the bound's angle of a pattern point's direction (checked on random
    directions, an independent sampling), and the bound is not far above the worst one found."""
    import numpy as np

    from lpjax.sensing.cloud import unit_sphere_grid, unit_sphere_grid_cover_cos

    rng = np.random.default_rng(7)
    directions = rng.normal(size=(60_000, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    assert unit_sphere_grid_cover_cos(1) == unit_sphere_grid_cover_cos(2) == -1.0
    for grid in (5, 12, 37, 41):
        pattern = unit_sphere_grid(grid).astype(np.float32).astype(np.float64)
        pattern /= np.linalg.norm(pattern, axis=1, keepdims=True)
        best = np.concatenate([np.max(chunk @ pattern.T, axis=1) for chunk in np.array_split(directions, 12)])
        bound = unit_sphere_grid_cover_cos(grid)
        assert np.min(best) >= bound, (grid, np.min(best), bound)
        assert np.arccos(bound) <= 1.6 * np.arccos(np.min(best)), (grid, np.arccos(bound), np.arccos(np.min(best)))


def test_undecided_passes_run_in_turn_on_the_undecided_rows_only():
    """fit_samples._undecided_passes on 21 rows in slices of 8: the decided rows keep their values;
    each undecided row gets the values of the first pass that decides it; a pass runs on a row
    only while the row is undecided (and, for the second, its first pass said it fits); the
    padding of the last slice writes nothing."""
    import jax.numpy as jnp
    import numpy as np

    from lpjax.barriers import fit_samples

    count = 21
    first_decides = np.zeros(count, bool)
    first_decides[[3, 9]] = True

    def first(rows):  # decides rows 3 and 9 (values r + 1000); says rows 4 and 20 fit the second
        return (jnp.broadcast_to((rows + 1000.0).astype(jnp.float32)[:, None], (rows.shape[0], 2)),
                jnp.asarray(first_decides)[rows], (rows == 4) | (rows == 20))

    def second(rows):  # decides every row it is run on (values r + 2000)
        return (jnp.broadcast_to((rows + 2000.0).astype(jnp.float32)[:, None], (rows.shape[0], 2)),
                jnp.ones(rows.shape, bool), jnp.zeros(rows.shape, bool))

    passes = ((first, lambda done, fits, rows: ~done), (second, lambda done, fits, rows: ~done & fits))
    values = jnp.asarray(np.arange(count, dtype=np.float32)[:, None].repeat(2, axis=1))
    for undecided in ([0, 3, 4, 9, 20], list(range(count)), []):
        decided = np.ones(count, bool)
        decided[undecided] = False
        got, complete = fit_samples._undecided_passes(passes, values, jnp.asarray(decided), 8)
        rows = np.arange(count)
        expected = np.where(decided, rows, np.where(first_decides, rows + 1000.0,
                                                    np.where((rows == 4) | (rows == 20), rows + 2000.0, rows)))
        np.testing.assert_array_equal(np.asarray(got), np.repeat(expected[:, None], 2, axis=1))
        np.testing.assert_array_equal(np.asarray(complete), decided | first_decides | (rows == 4) | (rows == 20))


def test_grid_windows_hold_every_grid_point_of_the_cap():
    """lpjax.sensing.cloud.unit_sphere_grid_window against brute force: for random directions (half near
    the equator, as in planar scenarios) and half-angles, every grid point (its float32 direction)
    within the half-angle is in the window whenever the window says it fits; and it fits for most
    small caps clear of the poles."""
    import jax.numpy as jnp
    import numpy as np

    from lpjax.sensing.cloud import unit_sphere_grid, unit_sphere_grid_window

    rng = np.random.default_rng(11)
    for grid, rows, columns in ((37, 4, 5), (37, 3, 3), (12, 2, 3), (41, 5, 6)):
        pattern = unit_sphere_grid(grid).astype(np.float32).astype(np.float64)
        pattern /= np.linalg.norm(pattern, axis=1, keepdims=True)
        count = 6000
        direction = rng.normal(size=(count, 3)) * rng.uniform(0.01, 2.0, size=(count, 1))
        direction[: count // 2, 2] *= rng.uniform(0.0, 0.2, size=count // 2)
        half_angle = rng.uniform(0.0, 0.5, size=count)
        index, fits = (np.asarray(x) for x in unit_sphere_grid_window(
            jnp.asarray(direction, jnp.float32), jnp.asarray(half_angle, jnp.float32), grid, rows, columns))
        unit = direction / np.linalg.norm(direction, axis=1, keepdims=True)
        angle = np.arccos(np.clip(unit @ pattern.T, -1.0, 1.0))
        inside = angle <= half_angle[:, None]
        in_window = np.zeros_like(inside)
        np.put_along_axis(in_window, index, True, axis=1)
        missed = inside & ~in_window & fits[:, None]
        assert not missed.any(), (grid, rows, columns, np.argwhere(missed)[:5])
        assert np.all((index >= 0) & (index < grid * grid))
        # not vacuous: many windows fit and hold grid points of their caps
        small = (half_angle < 0.1) & (np.abs(unit[:, 2]) < 0.5)
        assert fits[small].mean() > 0.9 and inside[fits].sum() > fits.sum() > count // 10, (grid, fits[small].mean())


@pytest.mark.slow
def test_pruned_fit_samples_equal_the_full_evaluation():
    """Slow (344 s of a cold suite on 2 busy cores): the same equality at rollout level is
    test_reference_rollout_rows_equal_the_straightforward_fit, in the default suite."""
    check_samples(96, ["doorway"])


@pytest.mark.slow
def test_pruned_fit_samples_equal_the_full_evaluation_more_queries_and_scenarios():
    check_samples(384, ["doorway", "intersection"])


ROLLOUT_SCRIPT = textwrap.dedent("""
    import sys
    import numpy as np, pandas as pd, jax
    from lpjax import batching, sweep
    from lpjax.config import scenario_from_config, sim_config_from_config, sim_params_from_config
    from lpjax.sweep.results import run_rows
    from lpjax.scenarios.scene import run_seed

    def rows(overrides, runs=8):
        (cfg, _), = sweep.compose_points([sweep.GridPoint(overrides, {})])
        scenario, config = scenario_from_config(cfg), sim_config_from_config(cfg)
        params = batching.stack_params([sim_params_from_config(cfg)], [runs])
        seeds = np.array([run_seed(0, i) for i in range(runs)], np.uint32)
        metrics, _ = batching.simulate_chunk(seeds, np.full(runs, 0.02), np.arange(runs) == 0, scenario, params, config)
        return run_rows(jax.tree.map(np.asarray, metrics), np.asarray(params.sim.control_dt))

    base = sys.argv[1:] + ["fidelity=reference"]
    direct, fast = rows(base + ["sim.nearest=direct", "sim.early_exit=false"]), rows(base + ["sim.nearest=matmul"])
    pd.testing.assert_frame_equal(direct, fast, check_exact=True)
    if "scenario=doorway" in base:  # the robots overlap after their collision
        assert (direct.status == "collision").any(), direct.status.value_counts()
""")


def check_rollout(*overrides):
    result = subprocess.run([sys.executable, "-c", ROLLOUT_SCRIPT, *overrides], capture_output=True, text=True,
                            env=ENV, timeout=1200, check=False)
    assert result.returncode == 0, result.stderr[-3000:]


def test_reference_rollout_rows_equal_the_straightforward_fit():
    check_rollout("scenario=doorway", "sim.steps=160")  # collisions from step ~116: overlapping robots


@pytest.mark.slow
def test_reference_rollout_rows_equal_the_straightforward_fit_crowd_and_intersection():
    # 8 robots and no static points (the windows alone); a crossing where four walls are near
    check_rollout("scenario=crowd", "sim.steps=160")
    check_rollout("scenario=intersection", "sim.steps=200")
