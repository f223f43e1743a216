"""lpjax: a JAX-vectorized batch simulator for LivePoint quadrotor navigation.

One module per concept, each a set of pure functions on small pytrees:

- :mod:`lpjax.geometry`  -- SO(3) helpers (hat, vee) and guarded norms.
- :mod:`lpjax.plant`     -- quadrotor rigid-body dynamics and the RK4 integrator.
- :mod:`lpjax.nominal`   -- LQR gains, reference trajectories, the nominal force.
- :mod:`lpjax.tracking`  -- geometric force tracking (force -> thrust, moment).
- :mod:`lpjax.cloud`     -- point clouds (fixed size + mask) and sensor models.
- :mod:`lpjax.barrier`   -- nearest point, barrier value and its derivatives.
- :mod:`lpjax.qp`        -- the closed-form single-constraint CBF-QP.
"""

from lpjax.version import __version__  # noqa: F401 (the package's version)
