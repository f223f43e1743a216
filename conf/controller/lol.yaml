# @package _global_
# LoL: LivePoint without liveness (the paper's ablation).
controller:
  name: lol
  method: lol
  liveness: false
