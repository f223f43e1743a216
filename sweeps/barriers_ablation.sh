#!/usr/bin/env bash
# Issue 16's ablation: LivePoint (the paper's nearest-point barrier, no hold, neighbours static over
# a step), each component alone, and the combinations measured so far, on both games and both
# presets. Extra arguments (e.g. mc.runs=999) are appended to every sweep.
# Usage: bash sweeps/barriers_ablation.sh OUT_DIR [overrides...]
# The barriers need analytic derivatives: under fidelity=reference they run with
# fidelity.derivatives=analytic (the released code's quadratic fit is the nearest-point barrier's).
set -euo pipefail
out=${1:?usage: barriers_ablation.sh OUT_DIR [overrides...]}; shift
games=scenario=doorway,intersection
run() { name=$1; shift; python -m lpjax.sweep "$games" "$@" "hydra.run.dir=$out/$name"; }
for preset in paper reference; do
  derivatives=""
  [ "$preset" = reference ] && derivatives=fidelity.derivatives=analytic
  run "$preset/livepoint" fidelity=$preset controller=livepoint "$@"
  run "$preset/softmin" fidelity=$preset $derivatives cbf.barrier=softmin "$@"
  run "$preset/multi" fidelity=$preset $derivatives cbf.barrier=multi "$@"
  run "$preset/hold" fidelity=$preset liveness.hold=passed "$@"
  run "$preset/neighbor_motion" fidelity=$preset cbf.neighbor_motion=velocity "$@"
  run "$preset/multi3_velocity" fidelity=$preset $derivatives cbf.barrier=multi cbf.multi_count=3 \
      cbf.neighbor_motion=velocity "$@"
  run "$preset/multi3_velocity_hold" fidelity=$preset $derivatives cbf.barrier=multi cbf.multi_count=3 \
      cbf.neighbor_motion=velocity liveness.hold=passed,angle "$@"
done
