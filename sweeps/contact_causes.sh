#!/usr/bin/env bash
# The first contacts by cause (lpjax.sim.contact) and the counterfactuals that remove a cause
# (docs/barriers.md, "Why contacts happen"): each game under LivePoint, LivePoint+, ORCA and MPC-CBF,
# and LivePoint+ with one cause taken away -- the point-mass plant (no tracking loop), a 4x faster
# control rate (same 1 ms physics), exact neighbour motion (reciprocal rows), a barrier on the known
# body instead of its samples -- and two of them together. Runs fly on after a contact.
#   bash sweeps/contact_causes.sh OUT_DIR [overrides...]        e.g. mc.runs=31
#   GAMES="intersection" VARIANTS="livepoint_plus point_mass" bash sweeps/contact_causes.sh OUT_DIR ...
#   python scripts/contact_cause_table.py OUT_DIR                the table of docs/barriers.md
set -euo pipefail
out=${1:?OUT_DIR}; shift
games=${GAMES:-"intersection doorway circle_swap_4 intersection_4 hallway_swap doorway_k circle_swap_8"}
variants=${VARIANTS:-"livepoint livepoint_plus orca mpc_cbf point_mass fast_control reciprocal body body_reciprocal body_reciprocal_point_mass candidate"}
game_overrides() {
  case $1 in
    circle_swap_[0-9]*) echo "scenario=circle_swap scenario.count=${1#circle_swap_}" ;;
    *) echo "scenario=$1" ;;
  esac
}
variant_overrides() {
  local plus="controller=livepoint_plus"
  case $1 in
    livepoint|livepoint_plus|orca|mpc_cbf) echo "controller=$1" ;;
    point_mass) echo "$plus plant.model=point_mass" ;;
    fast_control) echo "$plus sim.control_dt=0.005 sim.substeps=5" ;;
    reciprocal) echo "$plus cbf.neighbor_motion=reciprocal" ;;
    body) echo "$plus cbf.barrier=body" ;;
    body_reciprocal) echo "$plus cbf.barrier=body cbf.neighbor_motion=reciprocal" ;;
    body_reciprocal_point_mass) echo "$plus cbf.barrier=body cbf.neighbor_motion=reciprocal plant.model=point_mass" ;;
    # the best candidate found (docs/barriers.md): each cause above taken away that a preset can take away
    candidate) echo "$plus cbf.barrier=body cbf.neighbor_motion=reciprocal cbf.delta=0.12 cbf.robot_rows=4" ;;
    *) echo "unknown variant '$1'" >&2; exit 2 ;;
  esac
}
for game in $games; do
  for variant in $variants; do
    # shellcheck disable=SC2046  # the overrides are words
    python -m lpjax.sweep $(game_overrides "$game") $(variant_overrides "$variant") fidelity=paper \
      fidelity.stop_at_collision=false "$@" hydra.run.dir="$out/$game-$variant"
  done
done
