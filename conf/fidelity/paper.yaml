# @package _global_
# The paper's method with consistent physics (architecture.md). Each flag below is one place
# where the paper and its released code differ; `fidelity=reference` sets all of them (and
# liveness.zeta / liveness.thresh) to the code's behaviour. Any flag can be overridden or swept.
fidelity:
  name: paper
  divide_by_mass: true               # plant v' = (f R e3 - m g e3) / m (code: no 1/m)
  reference_trajectory: goal_velocity  # goal_velocity | rebuilt_cosine (code)
  derivatives: analytic              # barrier gradient/Hessian: analytic | quadratic_fit (code)
  hessian: plane                     # analytic Hessian: plane (2 n n^T, conservative) | point (2 I)
  normalize_desired_y: true          # normalise y_d in the attitude target (code: false)
  planar_clamp: true                 # z position reset to 0 after every sub-step (code: true)
  stale_neighbors: false             # each robot sees the others one move late (code: true)
  liveness_fold: true                # ell = min(theta, pi - theta) (code: true; paper text: false)
  liveness_approaching_only: true    # flag only pairs that close in (code: false)
  perturbation: speed_reference      # speed_reference (through the input) | velocity_state (code)
  yielding_robot: slower             # slower (nearest cone) | lower_index (code: robot 0 always)
  stop_at_collision: true            # end a run at its first collision (code: judged afterwards)
