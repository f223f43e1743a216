# @package _global_
# MPC-CBF (Zeng, Zhang, Sreenath, ACC 2021; lpjax.baselines.mpc_cbf): each robot solves a DCBF MPC
# on the planar double integrator (horizon mpc.horizon x mpc.dt, static spheres and the other robots
# as discs, the others predicted at constant velocity) by a fixed number of SQP iterations, in
# lockstep over the batch; u_0 is flown as the force F = m (u_0, 0) + m g e3 by the same force tracking.
controller:
  name: mpc_cbf
  method: mpc_cbf
  liveness: false
