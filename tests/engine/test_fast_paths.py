"""The fast paths equal the straightforward ones: the pruned nearest-point search, the rollout with
it, the batch sharded over 2 CPU devices; the bench's output; the compile cache."""

import json
import os
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from lpjax.sensing import nearest
from lpjax.sensing.cloud import unit_sphere_grid

ENV = {**os.environ, "JAX_PLATFORMS": "cpu"}


def sphere_cloud(rng, spheres=5, grid=21, dtype=jnp.float32):
    centres = rng.uniform(-2, 2, size=(spheres, 3))
    unit = unit_sphere_grid(grid)
    points = (centres[:, None] + rng.uniform(0.1, 0.4, size=(spheres, 1, 1)) * unit[None]).reshape(-1, 3)
    return jnp.asarray(points, dtype), centres


def assert_same(a, b):
    for x, y, name in zip(a, b, a._fields):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y), err_msg=name)


def batched_search(search, points, mask):
    return jax.jit(jax.vmap(lambda q: nearest.nearest_in_cloud(q, points, mask, search)))


@pytest.mark.parametrize("dtype", [jnp.float32, jnp.float64])
def test_pruned_cloud_search_equals_direct_and_uses_the_screen(dtype):
    rng = np.random.default_rng(0)
    points, _ = sphere_cloud(rng, dtype=dtype)
    mask = jnp.asarray(rng.uniform(size=points.shape[0]) > 0.1)
    queries = jnp.asarray(rng.uniform(-3, 3, size=(96, 3)), dtype)
    direct = batched_search("direct", points, mask)(queries)
    assert_same(direct, batched_search("matmul", points, mask)(queries))
    # the batch took the pruned path (no fallback), which is what the equality above exercised
    count = queries.shape[0]
    _, complete = nearest._pruned_batch(queries, points, mask, jnp.zeros((count, 1, 3), dtype),
                                        jnp.ones((count,), dtype), jnp.ones((count, 1), bool), False,
                                        nearest.BLOCK, nearest.CANDIDATES)
    assert bool(jnp.all(complete))
    # unbatched: the straightforward search itself
    assert_same(nearest.nearest_in_cloud(queries[3], points, mask, "matmul"),
                nearest.nearest_in_cloud(queries[3], points, mask, "direct"))


@pytest.mark.parametrize("count", [8, 16, 32])
def test_first_blocks_by_top_k_equal_the_passes(count):
    """The blocks the pruned searches gather: one top_k gives the passes' blocks, order and filling
    (rows with none, fewer than ``count``, exactly ``count`` and more near blocks)."""
    rng = np.random.default_rng(count)
    rows = [rng.uniform(size=1027) < p for p in (0.0, 0.002, 0.01, 0.05, 0.5)]
    exact = np.zeros(1027, bool)
    exact[rng.choice(1027, count, replace=False)] = True
    near = jnp.asarray(np.stack(rows + [exact, np.ones(1027, bool)]))
    fast = jax.jit(lambda x: nearest.first_blocks(x, count))(near)
    slow = jax.jit(lambda x: nearest._first_blocks_passes(x, count))(near)
    np.testing.assert_array_equal(np.asarray(fast), np.asarray(slow))
    assert np.asarray(fast)[0].tolist() == [0] * count  # none near: block 0
    np.testing.assert_array_equal(np.asarray(fast)[5], np.flatnonzero(exact))
    small = jnp.asarray(rng.uniform(size=(4, 12)) < 0.3)  # fewer blocks than count
    np.testing.assert_array_equal(np.asarray(nearest.first_blocks(small, count)),
                                  np.asarray(nearest._first_blocks_passes(small, count)))


def test_pruned_search_falls_back_where_the_screen_cannot_decide():
    """A query at a sphere's centre is equidistant from all its points: the batch falls back to the
    straightforward search (and gets its lowest-index tie). Masked, empty and non-finite too."""
    rng = np.random.default_rng(1)
    points, centres = sphere_cloud(rng, spheres=2, grid=15)
    mask = jnp.ones(points.shape[0], bool)
    queries = jnp.asarray(np.concatenate([centres[:1], rng.uniform(-3, 3, size=(7, 3))]), jnp.float32)
    count = queries.shape[0]
    _, complete = nearest._pruned_batch(queries, points, mask, jnp.zeros((count, 1, 3)), jnp.ones((count,)),
                                        jnp.ones((count, 1), bool), False, nearest.BLOCK, nearest.CANDIDATES)
    assert not bool(complete[0]) and bool(jnp.all(complete[1:]))
    assert_same(batched_search("direct", points, mask)(queries), batched_search("matmul", points, mask)(queries))
    empty = jnp.zeros_like(mask)
    assert_same(batched_search("direct", points, empty)(queries), batched_search("matmul", points, empty)(queries))
    bad = queries.at[2, 0].set(jnp.nan)
    assert_same(batched_search("direct", points, mask)(bad), batched_search("matmul", points, mask)(bad))


def test_pruned_sphere_search_equals_direct():
    """Other robots' spheres c + r u: per-run centres, radii and masks against the shared pattern."""
    rng = np.random.default_rng(2)
    unit = jnp.asarray(unit_sphere_grid(37), jnp.float32)
    count, spheres = 64, 3
    queries = jnp.asarray(rng.uniform(-2, 2, size=(count, 3)), jnp.float32)
    centres = jnp.asarray(rng.uniform(-2, 2, size=(count, spheres, 3)), jnp.float32)
    radius = jnp.asarray(rng.uniform(0.05, 0.3, size=count), jnp.float32)
    masks = jnp.asarray(rng.uniform(size=(count, spheres)) > 0.3)

    def run(search):
        return jax.jit(jax.vmap(lambda q, c, r, m: nearest.nearest_on_spheres(q, unit, c, r, m, search)))(
            queries, centres, radius, masks)

    assert_same(run("direct"), run("matmul"))


def test_static_sphere_search_equals_the_whole_cloud_and_falls_back():
    """Static spheres of one radius (the scenarios' clouds): screening only the nearest spheres gives
    the slot, distance and point of the straightforward search of the whole cloud, for random queries
    (the fast path decides all of them) and for queries at sphere centres (it cannot: the batch
    takes the whole-table search)."""
    rng = np.random.default_rng(3)
    unit_np = unit_sphere_grid(21)
    centres = rng.uniform(-2, 2, size=(6, 3))
    unit = jnp.asarray(unit_np, jnp.float32)
    points = (jnp.asarray(centres, jnp.float32)[:, None] + jnp.float32(0.25) * unit[None]).reshape(-1, 3)
    mask = jnp.ones(points.shape[0], bool)
    centres32 = jnp.asarray(centres, jnp.float32)
    queries = jnp.asarray(rng.uniform(-3, 3, size=(256, 3)), jnp.float32)

    def run(search, q):
        return jax.jit(jax.vmap(lambda x: nearest.nearest_on_static_spheres(
            x, points, mask, centres32, jnp.float32(0.25), unit, search)))(q)

    direct = batched_search("direct", points, mask)
    assert_same(direct(queries), run("matmul", queries))
    _, complete = nearest._static_spheres_batch(queries, points, mask, centres32, jnp.float32(0.25), unit,
                                                nearest.SPHERE_CANDIDATES, nearest.BLOCK, nearest.CANDIDATES)
    assert bool(jnp.all(complete))
    at_centres = jnp.concatenate([centres32[:2], queries[:30]])
    _, complete = nearest._static_spheres_batch(at_centres, points, mask, centres32, jnp.float32(0.25), unit,
                                                nearest.SPHERE_CANDIDATES, nearest.BLOCK, nearest.CANDIDATES)
    assert not bool(jnp.all(complete))
    assert_same(direct(at_centres), run("matmul", at_centres))
    assert_same(direct(queries[:5]), run("direct", queries[:5]))


EQUALITY_SCRIPT = textwrap.dedent("""
    import json, sys
    import numpy as np, pandas as pd
    from lpjax import runtime
    runtime.configure(devices=2, compile_cache=None)
    import jax
    from lpjax import batching, sweep
    from lpjax.config import scenario_from_config, sim_config_from_config, sim_params_from_config
    from lpjax.sweep.results import run_rows
    from lpjax.scenarios.scene import run_seed
    assert jax.device_count() == 2, jax.devices()

    def rows(overrides, runs, devices):
        (cfg, _), = sweep.compose_points([sweep.GridPoint(overrides, {})])
        scenario, config = scenario_from_config(cfg), sim_config_from_config(cfg)
        params = batching.stack_params([sim_params_from_config(cfg)], [runs])
        seeds = np.array([run_seed(0, i) for i in range(runs)], np.uint32)
        out = [m for _, _, (m, _) in batching.iterate_chunks(
            seeds, np.full(runs, float(cfg.mc.init_noise)), np.arange(runs) == 0, params, scenario, config,
            int(cfg.mc.chunk), devices=devices)]
        metrics = jax.tree.map(lambda *x: np.concatenate(x), *out)
        return run_rows(metrics, np.asarray(params.sim.control_dt))

    report = {}
    for name, overrides, runs in json.loads(sys.argv[1]):
        # the straightforward program: the whole cloud searched, every run stepped sim.steps times
        direct = rows(overrides + ["sim.nearest=direct", "sim.early_exit=false"], runs, 1)
        fast = rows(overrides + ["sim.nearest=matmul"], runs, 1)
        sharded = rows(overrides + ["sim.nearest=matmul"], runs, 2)
        pd.testing.assert_frame_equal(direct, fast, check_exact=True)
        pd.testing.assert_frame_equal(fast, sharded, check_exact=True)
        report[name] = {"statuses": direct.status.value_counts().to_dict(), "max_steps_run": int(direct.steps_run.max())}
    print(json.dumps(report))
""")


def test_rollout_rows_equal_direct_search_and_any_device_count():
    """Per-run rows of the pruned search stopped at the batch's end (``sim.early_exit``) equal the
    straightforward program's (the whole cloud searched, ``sim.steps`` steps), bit for bit, and a chunk
    split over 2 CPU devices equals one device (a fresh process: the device count is fixed when
    JAX starts). FMA contraction is switched off here (``xla_cpu_max_isa=AVX``): with it on, XLA
    contracts a * b + c differently depending on what it fuses, so two programs that compute the
    same formulas in different fusions can differ in the last bit, and the dynamics amplify that.
    """
    cases = [["doorway", ["scenario=doorway", "sim.steps=160", "mc.chunk=11"], 21],  # collisions from step ~116
             ["forest", ["scenario=forest", "sim.steps=150", "mc.chunk=8"], 8]]
    env = {**ENV, "XLA_FLAGS": (os.environ.get("XLA_FLAGS", "") + " --xla_cpu_max_isa=AVX").strip()}
    result = subprocess.run([sys.executable, "-c", EQUALITY_SCRIPT, json.dumps(cases)], capture_output=True,
                            text=True, env=env, timeout=900)
    assert result.returncode == 0, result.stderr[-3000:]
    counts = json.loads(result.stdout.strip().splitlines()[-1])
    assert sum(counts["doorway"]["statuses"].values()) == 21 and sum(counts["forest"]["statuses"].values()) == 8
    # every doorway run ended before step 160, so the early-exit loop stopped before the scan did
    assert counts["doorway"]["statuses"] == {"collision": 21} and counts["doorway"]["max_steps_run"] < 160


def test_bench_prints_a_table_and_json_and_fills_the_compile_cache(tmp_path):
    cache = tmp_path / "cache"
    result = subprocess.run([sys.executable, "-m", "lpjax.bench", "forest", "doorway", "--runs", "3",
                             "--chunk", "2", "--devices", "2", "sim.steps=5", "--compile-cache", str(cache)],
                            capture_output=True, text=True, env=ENV, timeout=600)
    assert result.returncode == 0, result.stderr
    lines = result.stdout.strip().splitlines()
    objects = [json.loads(line) for line in lines if line.startswith("{")]
    assert lines[-1].startswith("{") and all(isinstance(o, dict) for o in objects)
    row = objects[0]
    assert len(objects) == 2 and objects[1]["workload"] == "doorway" and objects[1]["runs"] == 3
    for key in ("workload", "runs", "steps", "wall_s", "compile_s", "runs_per_s", "robot_steps_per_s",
                "peak_rss_mb", "device", "jax_version", "jaxlib_version", "num_devices", "chunk"):
        assert key in row, key
    assert row["workload"] == "forest" and row["runs"] == 3 and row["steps"] == 5 and row["devices"] == 2
    assert row["chunk"] == 2 and row["num_devices"] == 2 and sum(row["statuses"].values()) == 3
    assert lines[0].split()[0] == "workload" and "forest" in lines[1]
    assert any(cache.iterdir()), "the persistent compilation cache stayed empty"


def test_bench_runs_mpnet_with_its_plans():
    """MPNet's per-run plans come from the host (lpjax.sim.from_config.run_inputs_from_config); the bench makes
    them as the sweep does (without them every run's path was empty and the bench raised)."""
    result = subprocess.run([sys.executable, "-m", "lpjax.bench", "doorway", "controller=mpnet", "--runs", "3",
                             "--chunk", "2", "sim.steps=5", "--compile-cache", "off"],
                            capture_output=True, text=True, env=ENV, timeout=600)
    assert result.returncode == 0, result.stderr[-2000:]
    row = json.loads(result.stdout.strip().splitlines()[-1])
    assert row["runs"] == 3 and sum(row["statuses"].values()) == 3


def test_bench_rejects_an_unknown_workload_in_one_line():
    result = subprocess.run([sys.executable, "-m", "lpjax.bench", "nowhere", "--runs", "2"], capture_output=True,
                            text=True, env=ENV, timeout=300)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "nowhere" in lines[0] and "doorway" in lines[0]


def test_runtime_rejects_a_bad_device_count():
    from lpjax.engine import runtime

    with pytest.raises(ValueError, match="mc.devices"):
        runtime.configure(devices=-1)


def _cloud_args(rng):
    return [jnp.asarray(rng.normal(size=3)), jnp.asarray(rng.normal(size=(64, 3))),
            jnp.asarray(rng.uniform(size=64) > 0.2)]


TRANSFORM_CASES = {
    "nearest.nearest_in_cloud": lambda q, p, m: nearest.nearest_in_cloud(q, p, m, "matmul"),
    "nearest.nearest_on_spheres": lambda q, p, m: nearest.nearest_on_spheres(q, p[:20], p[20:23], 0.2, m[:3], "matmul"),
    "barrier.barrier_from_nearest": lambda q, p, m: __import__("lpjax.barriers.point_cloud").barrier.barrier_from_nearest(
        q, p[0], jnp.sum((q - p[0]) ** 2), 0.1, "plane"),
}


@pytest.mark.parametrize("name", sorted(TRANSFORM_CASES))
def test_new_functions_jit_and_batch_consistency(name):
    """The discipline of test_transforms.py for this module's new public functions (float64):
    jitted = not, batch dims (2, 1) = unbatched (to rounding; the index exactly)."""
    fn = TRANSFORM_CASES[name]
    rng = np.random.default_rng(7)
    samples = [_cloud_args(rng) for _ in range(2)]
    expected = [fn(*args) for args in samples]
    for x, y in zip(jax.tree.leaves(jax.jit(fn)(*samples[0])), jax.tree.leaves(expected[0])):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-12, atol=1e-12)
    stacked = [jnp.stack([a, b])[:, None] for a, b in zip(*samples)]
    batched = jax.jit(jax.vmap(jax.vmap(fn)))(*stacked)
    for i in range(2):
        for x, y in zip(jax.tree.leaves(jax.tree.map(lambda v: v[i, 0], batched)), jax.tree.leaves(expected[i])):
            np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-12, atol=1e-12)
