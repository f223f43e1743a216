# @package _global_
# MPNet (Qureshi et al., T-RO 2020; lpjax.baselines.mpnet): each robot plans a path at t = 0 on the
# host (bidirectional neural growth, lazy contraction, replanning; the other robots as static discs
# at their starts) with the committed weights, then flies it by pure pursuit through the nominal
# velocity law and the same force tracking. A robot without a path ends the run as planning_failure.
controller:
  name: mpnet
  method: mpnet
  liveness: false
