# @package _global_
# The paper's released code, step for step (shared/spec/reference-code.md): every flag set to
# the code's behaviour. Flip any one of them on the command line to see what it changes, e.g.
#   python -m lpjax.sweep fidelity=reference fidelity.divide_by_mass=true,false
fidelity:
  name: reference
  divide_by_mass: false              # s1: v' = f R e3 - m g e3
  reference_trajectory: rebuilt_cosine  # s2: cosine from a stale start, Ts = (20 - t) / 4
  derivatives: quadratic_fit         # s3: 216-offset least-squares quadratic
  hessian: plane                     # (unused with quadratic_fit)
  normalize_desired_y: false         # s2.4: y_d = z_d x b1d not normalised
  planar_clamp: true                 # s1: z position reset after every sub-step
  stale_neighbors: true              # s4: each robot sees the other one move late
  liveness_fold: true                # s5: ell = min(theta, pi - theta)
  liveness_approaching_only: false   # s5: receding pairs are flagged too
  perturbation: velocity_state       # s5: v0 rescaled after every sub-step
  yielding_robot: lower_index        # s5: only robot 0 is ever perturbed
  stop_at_collision: false           # s4: no collision check; collisions judged afterwards
liveness:
  zeta: 3.0303030303030303           # s5: the code's 0.33 = 1 / zeta (lpjax: fast / slow >= 1)
  thresh: 0.3                        # s5: the code's threshold (not pi/4 - atan(1/zeta))
