# @package _global_
# LoL: LivePoint without liveness (the paper's ablation).
controller:
  name: lol
  method: livepoint
  liveness: false
