"""The choices of the config's string (and counted) keys, declared once, without JAX.

The schema (:mod:`lpjax.config.schema`) names these tuples as its keys' ``choices``; the code modules
that implement each choice import their tuple from here (``lpjax.barriers.point_cloud.BARRIERS`` is
this module's :data:`BARRIERS`), so the set of allowed values and the code that dispatches on them
cannot drift apart, and validating a config never starts JAX.

``scenario.family``'s choices are the families' (:data:`lpjax.scenarios.families.FAMILIES`, numpy
only): a new family is declared where its geometry is.
"""

from __future__ import annotations

# --- controller.* --------------------------------------------------------------------------------

#: ``controller.method``: the control methods, each the module of that name under lpjax/controllers/
#: (:data:`lpjax.controllers.MODULES`; adding a method: lpjax/controllers/__init__.py's docstring).
METHODS = ("livepoint", "lol", "single", "orca", "mpc_cbf", "mpnet")

# --- sim.* ---------------------------------------------------------------------------------------

#: ``sim.order``: sequential (the paper's: robot i sees the robots before it already moved this step)
#: or simultaneous (every robot sees the step-start states).
ORDERS = ("sequential", "simultaneous")
#: ``sim.dtype``: the float type of every traced array (lpjax.sim.from_config.DTYPES maps them).
DTYPES = ("float32", "float64")
#: ``sim.nearest``: the nearest-point search and quadratic-fit samples, direct (straightforward) or
#: matmul (matrix-product screened and pruned); the same results.
NEAREST_SEARCHES = ("direct", "matmul")
#: Every search lpjax.sensing.nearest implements: ``sim.nearest``'s, and ``indexed``, matmul's slot with
#: the point and distance recomputed differentiably (the gradient mode's, lpjax.studies.sensitivity; not
#: a value of the key).
SEARCHES = NEAREST_SEARCHES + ("indexed",)

# --- plant.* -------------------------------------------------------------------------------------

#: ``plant.model``: the quadrotor rigid body, its force tracked through the attitude loop (the paper's),
#: or a point mass whose acceleration is the commanded force over the mass (the double integrator the
#: force-level CBF assumes: the tracking loop removed; lpjax.dynamics.plant.point_mass_advance).
PLANTS = ("quadrotor", "point_mass")

# --- fidelity.* (where the paper and its released code differ) ------------------------------------

#: ``fidelity.reference_trajectory``: the goal-velocity reference, or the released code's cosine
#: rebuilt from a stale start.
REFERENCE_TRAJECTORIES = ("goal_velocity", "rebuilt_cosine")
#: ``fidelity.derivatives``: the barrier's gradient and Hessian, analytic or the released code's
#: 216-offset least-squares quadratic fit.
DERIVATIVES = ("analytic", "quadratic_fit")
#: ``fidelity.hessian``: the analytic Hessian of h, 2 I (point) or 2 n n^T (plane, conservative).
HESSIANS = ("point", "plane")
#: ``fidelity.perturbation``: the liveness speed change through the reference speed, or the released
#: code's rescaling of the velocity state after every sub-step.
PERTURBATIONS = ("speed_reference", "velocity_state")
#: ``fidelity.yielding_robot``: the slower robot of a flagged pair yields (nearest cone), or robot 0
#: always (the released code's).
YIELDING_ROBOTS = ("slower", "lower_index")

# --- cbf.* ---------------------------------------------------------------------------------------

#: ``cbf.barrier``: the nearest point's (the paper's), the composite soft-min over the cloud, one row per
#: nearest obstacle on its samples (multi), or one row per nearest obstacle on the known body itself,
#: h = |q - c|^2 - (r + delta)^2 (body; lpjax.barriers.composite.multi_rows), or one first-order row per
#: obstacle on the pair's stopping segment, which braking always satisfies (braking; lpjax.barriers.braking).
BARRIERS = ("nearest", "softmin", "multi", "body", "braking")
#: The barriers with one row per obstacle (multi_count, multi_order, neighbor motion per owner).
ROW_BARRIERS = ("multi", "body")
#: ``cbf.neighbor_motion``: the other robots' points fixed over the step (the paper's), moving at their
#: velocity, or moving at their velocity with each robot of a pair taking half of the pair's condition
#: (reciprocal; lpjax.barriers.point_cloud.force_cbf_rows), or fixed but with delta grown by how far the
#: other robot comes towards this one in a control step (margin; neighbor_margin_rows), or reciprocal with the
#: pair's condition split so that braking at rate alpha1 meets every row (reciprocal_braking).
NEIGHBOR_MOTIONS = ("none", "velocity", "reciprocal", "margin", "reciprocal_braking")
#: ``cbf.infeasible``: what a robot does when no force meets its rows -- the solver's least-violating
#: candidate (least_violation), or the same rows with the braking split of reciprocal_braking, then braking
#: (braking_split; cbf.neighbor_motion=reciprocal).
INFEASIBLE = ("least_violation", "braking_split")
#: ``cbf.softmin_hessian``: the soft-min row's Hessian -- each obstacle's own soft-min curvature without
#: the transfer of weight between obstacles (default), or the exact one (lpjax.barriers.composite).
SOFTMIN_CURVATURES = ("obstacle", "exact")
#: ``cbf.multi_count``: rows of the multi and body barriers (the active-set QP enumerates the subsets of at
#: most 3 rows: 15 at m = 4, 93 at m = 8).
MULTI_COUNTS = (2, 3, 4, 5, 6, 7, 8)
#: ``cbf.multi_order``: which obstacles get multi's m rows -- the m nearest (distance), or the m whose
#: first-order condition h' + (alpha1 / 2) h is smallest among the nearest m + 2 candidates (urgency: an
#: obstacle approached fast enters the constraint before it is among the nearest).
MULTI_ORDERS = ("distance", "urgency")
#: ``cbf.sampling_margin``: multi's rows keep delta from the samples (none) or from the sampled spheres
#: (cover: lpjax.barriers.composite.cover_delta).
SAMPLING_MARGINS = ("none", "cover")

# --- liveness.* ----------------------------------------------------------------------------------

#: ``liveness.hold``: the paper's per-step flag (none), or a flagged pair held until released by the
#: angle or once it has passed (lpjax.liveness.hold).
HOLDS = ("none", "angle", "passed")
#: ``liveness.detour``: the reference velocity as the nominal controller has it (none), or turned to the
#: right as a robot ahead comes near (right; lpjax.liveness.detour).
DETOURS = ("none", "right")
#: ``liveness.rule``: the pairwise rule (each robot the smallest factor of its flagged pairs, the paper's
#: step as lpjax has it) and the k-robot set rule (lpjax.liveness.robot_set).
RULES = ("pairwise", "set")

# --- sensor.* ------------------------------------------------------------------------------------

#: ``sensor.model``: every sphere sampled on a grid (exact, the paper's), a ray-cast lidar, a ray-cast
#: depth camera (lpjax.sensing.sensors).
SENSORS = ("exact", "lidar", "depth_camera")
