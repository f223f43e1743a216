"""Baseline controllers of the paper's comparison, each a set of pure, jittable functions.

- :mod:`lpjax.baselines.orca` -- ORCA exactly as the RVO2 library computes it (agent and
  polygon-obstacle ORCA lines, linearProgram1/2/3), the velocity command and force that fly it
  on the quadrotor plant, and the paper's adapted "ORCA" (reference-code.md s7).
"""
