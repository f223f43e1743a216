"""The pruned quadratic-fit samples (lpjax.fit_samples, ``sim.nearest=matmul``) equal the
straightforward 216 x cloud evaluation bit for bit: on random queries near the doorway and
intersection clouds (first pass, second pass, whole spheres, batch fallback), under vmap and jit, and in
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
    from lpjax.config import scenario_from_config
    from lpjax.rollout import perceived_cloud, perceived_nearest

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
            # the static points as a table, or (as lpjax.rollout passes them) as spheres on the pattern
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
        deep, robots_only, one_static_only = (np.asarray(x) for x in fit_samples.routes(
            query, anchors, views, radius, others, scenario.robot_sphere_unit, cover_cos,
            (scenario.static_sphere_centers, scenario.static_sphere_radius)))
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
        # unbatched: the straightforward evaluation
        one = fit_samples.fit_minima(query[0], anchors[0], scenario.static_cloud.points, scenario.static_cloud.mask,
                                     scenario.robot_sphere_unit, views[0], radius[0], others[0])
        np.testing.assert_array_equal(np.asarray(one - 0.1 ** 2), np.asarray(full_batch(*args)[2][0]))
        report[name] = {"first_pass_complete": int(complete.sum()), "second_pass_complete": int(np.sum(second["cap"])),
                        "second_pass_complete_without_cap": int(np.sum(second["no_cap"])),
                        "deep": int(deep.sum()), "robots_only": int(robots_only.sum()),
                        "one_static_only": int(one_static_only.sum()), "queries": count}
    print(json.dumps(report))
""")


def check_samples(count, scenarios):
    result = subprocess.run([sys.executable, "-c", SAMPLES_SCRIPT, str(count), *scenarios], capture_output=True,
                            text=True, env=ENV, timeout=900, check=False)
    assert result.returncode == 0, result.stderr[-3000:]
    report = json.loads(result.stdout.strip().splitlines()[-1])
    for name, row in report.items():
        # every pass was exercised: some queries decided on the first pass, some on the second (more
        # blocks), the others only with whole spheres
        assert 0 < row["first_pass_complete"] < row["second_pass_complete"] < row["queries"], (name, row)
        # the cap test decides queries the block test alone cannot (a robot inside another's sphere),
        # and some queries are deep enough to go straight to whole spheres
        assert row["second_pass_complete_without_cap"] < row["second_pass_complete"], (name, row)
        # every first pass has rows (the static points as spheres)
        for route in ("deep", "robots_only", "one_static_only"):
            assert 0 < row[route] < row["queries"], (name, row)


def test_unit_sphere_grid_cover_bound_holds_and_is_tight():
    """Every direction is within the bound's angle of a pattern point's direction (checked on random
    directions, an independent sampling), and the bound is not far above the worst one found."""
    import numpy as np

    from lpjax.cloud import unit_sphere_grid, unit_sphere_grid_cover_cos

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


def test_pass_writes_each_needed_row_once_with_padded_slices():
    """fit_samples._pass on 21 rows in slices of 8 (the last slice padded with a repeat of the
    first needed row): every needed row gets its evaluated values, every other row keeps its own."""
    import jax.numpy as jnp
    import numpy as np

    from lpjax import fit_samples

    count = 21
    needed = np.zeros(count, bool)
    needed[[0, 3, 4, 9, 20]] = True

    def evaluate(rows):  # row r -> values r + 1000, complete, fits_second
        return (jnp.broadcast_to((rows + 1000.0).astype(jnp.float32)[:, None], (rows.shape[0], 2)), jnp.ones(rows.shape, bool),
                jnp.ones(rows.shape, bool))

    values = jnp.asarray(np.arange(count, dtype=np.float32)[:, None].repeat(2, axis=1))
    zeros = jnp.zeros((count,), bool)
    for needed_rows in (needed, np.ones(count, bool)):
        got, complete, fits = fit_samples._pass(evaluate, jnp.asarray(needed_rows), values, zeros, zeros, 8)
        expected = np.where(needed_rows[:, None], np.arange(count)[:, None] + 1000.0, np.asarray(values))
        np.testing.assert_array_equal(np.asarray(got), expected)
        np.testing.assert_array_equal(np.asarray(complete), needed_rows)
        np.testing.assert_array_equal(np.asarray(fits), needed_rows)


def test_pruned_fit_samples_equal_the_full_evaluation():
    check_samples(96, ["doorway"])


@pytest.mark.slow
def test_pruned_fit_samples_equal_the_full_evaluation_more_queries_and_scenarios():
    check_samples(384, ["doorway", "intersection"])


ROLLOUT_SCRIPT = textwrap.dedent("""
    import numpy as np, pandas as pd, jax
    from lpjax import batching, sweep
    from lpjax.config import scenario_from_config, sim_config_from_config, sim_params_from_config
    from lpjax.results import run_rows
    from lpjax.scenario import run_seed

    def rows(overrides, runs=8):
        (cfg, _), = sweep.compose_points([sweep.GridPoint(overrides, {})])
        scenario, config = scenario_from_config(cfg), sim_config_from_config(cfg)
        params = batching.stack_params([sim_params_from_config(cfg)], [runs])
        seeds = np.array([run_seed(0, i) for i in range(runs)], np.uint32)
        metrics, _ = batching.simulate_chunk(seeds, np.full(runs, 0.02), np.arange(runs) == 0, scenario, params, config)
        return run_rows(jax.tree.map(np.asarray, metrics), np.asarray(params.control_dt))

    base = ["scenario=doorway", "fidelity=reference", "sim.steps=160"]  # collisions from step ~116: overlapping robots
    direct, fast = rows(base + ["sim.nearest=direct", "sim.early_exit=false"]), rows(base + ["sim.nearest=matmul"])
    pd.testing.assert_frame_equal(direct, fast, check_exact=True)
    assert (direct.status == "collision").any(), direct.status.value_counts()
""")


def test_reference_rollout_rows_equal_the_straightforward_fit():
    result = subprocess.run([sys.executable, "-c", ROLLOUT_SCRIPT], capture_output=True, text=True, env=ENV,
                            timeout=900, check=False)
    assert result.returncode == 0, result.stderr[-3000:]
