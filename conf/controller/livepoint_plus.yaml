# @package _global_
# LivePoint+ (lpjax's variant, not the paper's): LivePoint with one CBF row for each of the three
# most urgent of the five nearest distinct obstacles (each robot, each static sphere; the exact
# active-set QP) and a liveness yield held until the pair has passed. The combination chosen from the
# barrier ablation (sweeps/barriers_ablation.sh, docs/barriers.md); one preset for every scenario.
controller:
  name: livepoint_plus
  method: livepoint
  liveness: true
cbf:
  barrier: multi
  multi_count: 3
  multi_order: urgency
liveness:
  hold: passed
