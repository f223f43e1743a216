"""MPNet (Qureshi et al., T-RO 2020) for the planar scenarios: maps, expert data, networks, planner.

Modules, one concept each:

- :mod:`~lpjax.baselines.mpnet.maps` -- the planar workspace, disc maps (procedural generators and
  the scenarios' geometry) and the fixed-size obstacle point cloud the encoder reads;
- :mod:`~lpjax.baselines.mpnet.collision` -- exact point / segment vs disc checks (JAX and NumPy);
- :mod:`~lpjax.baselines.mpnet.rrt_star` -- the expert: a batched k-nearest RRT* in JAX;
- :mod:`~lpjax.baselines.mpnet.data` -- expert paths and training pairs;
- :mod:`~lpjax.baselines.mpnet.networks` -- the contractive autoencoder and the planner MLP;
- :mod:`~lpjax.baselines.mpnet.train` -- ``python -m lpjax.baselines.mpnet.train``;
- :mod:`~lpjax.baselines.mpnet.planner` -- bidirectional neural planning, lazy states contraction,
  replanning, many problems in lockstep; :func:`~lpjax.baselines.mpnet.planner.plan_for_robot` for the scenarios;
- :mod:`~lpjax.baselines.mpnet.run_plans` -- plans for a batch of rollout runs (padded, masked);
- :mod:`~lpjax.baselines.mpnet.reference` -- a planned path -> a velocity reference (pure pursuit);
- :mod:`~lpjax.baselines.mpnet.evaluate` -- ``python -m lpjax.baselines.mpnet.evaluate``.

Collision model (everywhere): a robot is a disc of radius 0.1 m; it collides with an obstacle disc
of radius r when its centre is closer than r + 0.1 to the disc centre.
"""
