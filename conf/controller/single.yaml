# @package _global_
# Single-agent Depth-CBF (the paper's "Single"): robot 1 (the paper's R1) runs the point-cloud
# CBF-QP without liveness; robot 0 is a pre-programmed moving sphere that replays its own
# trajectory from the same run under LoL (simulated on after a collision). Only robot 1 is scored
# (arrival, speeds, obstacle contact); contact with the replayed sphere is a collision.
controller:
  name: single
  method: single
  liveness: false
  replayed_robot: 0
