# @package _global_
# LivePoint: point-cloud CBF-QP with the liveness step.
controller:
  name: livepoint
  method: livepoint
  liveness: true
