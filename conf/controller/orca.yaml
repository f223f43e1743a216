# @package _global_
# ORCA exactly as RVO2 computes it (lpjax.baselines.orca): all robots compute their ORCA velocity
# from the step-start states (static spheres as RVO2 polygon obstacles), then each flies it with
# the nominal velocity law F = Kd (v_orca - v) + m g e3 and the same force tracking.
controller:
  name: orca
  method: orca
  liveness: false
