# @package _global_
# The paper's method with consistent physics (architecture.md): the flags below are where the
# paper and its released code differ; `fidelity=reference` sets them to the code's behaviour.
fidelity:
  name: paper
  derivatives: analytic        # barrier gradient/Hessian: analytic | quadratic_fit (released code)
  hessian: plane                # analytic Hessian: plane (2 n n^T, conservative) | point (2 I)
  normalize_desired_y: true    # normalise y_d in the attitude target (code: false)
  planar_clamp: true           # z position reset to 0 after every sub-step (code: true)
  liveness_fold: true          # ell = min(theta, pi - theta) (code: true; paper text: false)
  liveness_approaching_only: true  # flag only pairs that close in (code: false)
