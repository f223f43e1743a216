#!/usr/bin/env bash
# GPU benchmark, prepared to run in one call on a GPU machine:  bash scripts/gpu_bench.sh [RUNS...]
# Runs `python -m lpjax.bench intersection doorway-flying` (the robots fly until they arrive) at
# 100,000 and 1,000,000 runs (or the RUNS given) and prints one table. Nothing CPU-specific is forced: on a GPU machine JAX's default backend is the GPU and
# --devices 0 uses all of them; on a CPU-only machine the same command runs on the CPU cores.
# CHUNK (default 65536) sets the runs per compiled batch; extra Hydra overrides go in BENCH_ARGS.
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON="${PYTHON:-python}"
CHUNK="${CHUNK:-65536}"
RUNS=("$@")
[ ${#RUNS[@]} -gt 0 ] || RUNS=(100000 1000000)
OUT="$(mktemp -d)"
"$PYTHON" -c "import jax, jaxlib; print('jax', jax.__version__, 'jaxlib', jaxlib.__version__, jax.devices())"
for runs in "${RUNS[@]}"; do
  "$PYTHON" -m lpjax.bench intersection doorway-flying --runs "$runs" --chunk "$CHUNK" --devices 0 ${BENCH_ARGS:-} \
    | grep '^{' > "$OUT/$runs.json"
done
"$PYTHON" - "$OUT"/*.json <<'PY'
import json, sys
rows = [json.loads(line) for p in sys.argv[1:] for line in open(p) if line.strip()]
rows.sort(key=lambda r: (r["workload"], r["runs"]))
for r in rows:
    r["statuses"] = ",".join(f"{k}:{v}" for k, v in r["statuses"].items())
cols = ["workload", "runs", "statuses", "mean_steps_run", "chunk", "devices", "wall_s", "compile_s", "run_s",
        "active_robot_steps_per_run_s", "peak_rss_mb", "device_kind", "jax_version"]
cells = [[str(r[c]) for c in cols] for r in rows]
w = [max(len(c), *(len(x[i]) for x in cells)) for i, c in enumerate(cols)]
print("  ".join(c.rjust(n) for c, n in zip(cols, w)))
for x in cells:
    print("  ".join(v.rjust(n) for v, n in zip(x, w)))
print(json.dumps(rows))
PY
