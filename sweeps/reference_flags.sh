#!/usr/bin/env bash
# Which of the released code's choices matter? Start from fidelity=reference and flip one flag
# at a time back to the paper preset's setting, on both scenarios (LivePoint), plus the two
# presets themselves with LivePoint and LoL. Extra arguments (e.g. mc.runs=49) are appended.
# Usage: bash sweeps/reference_flags.sh OUT_DIR [overrides...]
set -euo pipefail
out=${1:?usage: reference_flags.sh OUT_DIR [overrides...]}; shift
scenarios=scenario=doorway,intersection
run() { name=${1//=/-}; shift; python -m lpjax.sweep "$scenarios" "$@" "hydra.run.dir=$out/$name"; }
if [ -z "${FLIPS_ONLY:-}" ]; then
  run reference fidelity=reference controller=livepoint,lol "$@"
  run paper fidelity=paper controller=livepoint,lol "$@"
fi
for flip in fidelity.divide_by_mass=true fidelity.reference_trajectory=goal_velocity \
            fidelity.derivatives=analytic fidelity.normalize_desired_y=true fidelity.stale_neighbors=false \
            fidelity.liveness_approaching_only=true fidelity.liveness_fold=false \
            fidelity.perturbation=speed_reference fidelity.yielding_robot=slower \
            fidelity.stop_at_collision=true fidelity.planar_clamp=false; do
  run "flip-${flip#fidelity.}" fidelity=reference "$flip" "$@"
done
run flip-liveness_params fidelity=reference liveness.zeta=2 liveness.thresh=0.3217505543966422 "$@"
