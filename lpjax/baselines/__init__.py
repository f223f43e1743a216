"""Baseline controllers of the paper's comparison, each a set of pure, jittable functions.

- :mod:`lpjax.baselines.orca` -- ORCA exactly as the RVO2 library computes it (agent and
  polygon-obstacle ORCA lines, linearProgram1/2/3), the velocity command and force that fly it
  on the quadrotor plant, and the paper's adapted "ORCA" (reference-code.md s7).
- :mod:`lpjax.baselines.mpc_cbf` -- the discrete-time CBF MPC of Zeng et al. (2021), solved by a
  fixed number of SQP iterations over the batched interior-point QP of :mod:`lpjax.solvers.interior_point`.
- :mod:`lpjax.baselines.mpnet` -- MPNet: generated disc maps, an RRT* expert, the point-cloud
  encoder and planner network trained with optax (weights in ``weights/``), bidirectional
  planning with collision checks and replanning, and a path-following velocity reference.

``controller=orca`` flies ORCA in the rollout (``SimConfig.method``); MPC-CBF and MPNet are not yet
wired into the rollout as ``controller=...`` choices.
"""
