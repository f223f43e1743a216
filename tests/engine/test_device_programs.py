"""One compile for all devices (lpjax.engine.batching.device_programs): the chunk program compiled for the
first device, its executable loaded on the others and kept beside the persistent compile cache.

Each case runs as a user's process does (two CPU devices set before JAX starts, a compile cache
directory of its own), in a subprocess: the rows of a later process that loads the kept executable,
and of one whose kept file is damaged, equal those of the process that compiled it."""

import json
import subprocess
import sys

import pandas as pd
from pandas.testing import assert_frame_equal

SCRIPT = """
import json, sys
from lpjax import runtime
runtime.configure(devices=2, compile_cache=sys.argv[1])
import jax
from lpjax import batching, sweep
assert jax.device_count() == 2, jax.devices()
events = []
jax.monitoring.register_event_duration_secs_listener(lambda event, duration, **_: events.append(event))
_, points = sweep.expand_overrides(["scenario=forest", "sim.steps=20", "mc.init_noise=0.1", "mc.runs=31",
                                    f"mc.compile_cache={sys.argv[1]}"])
sweep.execute(points, output_dir=sys.argv[2], quiet=True)["runs"].to_parquet(sys.argv[3])
print(json.dumps({"loads": events.count(runtime.LOAD_EVENT), "programs": len(batching._PROGRAMS)}))
"""


def run(cache, tmp_path, name):
    result = subprocess.run([sys.executable, "-c", SCRIPT, str(cache), str(tmp_path / name), str(tmp_path / f"{name}.parquet")],
                            capture_output=True, text=True, timeout=900)
    assert result.returncode == 0, result.stderr[-3000:]
    return json.loads(result.stdout.strip().splitlines()[-1]), pd.read_parquet(tmp_path / f"{name}.parquet")


def test_kept_executable_loads_on_every_device_with_the_same_rows(tmp_path):
    cache = tmp_path / "cache"
    compiled, rows = run(cache, tmp_path, "compiled")
    kept = list((cache / "lpjax-chunk-programs").iterdir())
    assert len(kept) == 1 and compiled == {"loads": 1, "programs": 1}  # compiled once, loaded on the second device
    assert rows.min_obstacle_clearance.nunique() > 10  # the runs differ: equal rows mean something

    loaded, again = run(cache, tmp_path, "loaded")
    assert loaded["loads"] == 1
    assert_frame_equal(again, rows)

    kept[0].write_bytes(kept[0].read_bytes()[:1000])  # damaged: compiled again, rows unchanged
    _, recompiled = run(cache, tmp_path, "damaged")
    assert_frame_equal(recompiled, rows)
