"""lpjax: a JAX-vectorized batch simulator for LivePoint quadrotor navigation.

The Python API (:mod:`lpjax.api`, for notebooks and scripts; the same sweeps as
``python -m lpjax.sweep``):

- :func:`lpjax.run` -- overrides as on the command line (bare-comma sweeps too) -> :class:`Results`;
- :func:`lpjax.run_points` -- an arbitrary set of points (a DataFrame of dotted keys) -> :class:`Results`;
- :mod:`lpjax.sensitivity` -- outcomes of a rollout and their gradients in dynamic keys (docs/sensitivity.md).

One module per concept, each a set of pure functions on small pytrees:

- :mod:`lpjax.geometry`  -- SO(3) helpers (hat, vee) and guarded norms.
- :mod:`lpjax.plant`     -- quadrotor rigid-body dynamics and the RK4 integrator.
- :mod:`lpjax.nominal`   -- LQR gains, reference trajectories, the nominal force.
- :mod:`lpjax.tracking`  -- geometric force tracking (force -> thrust, moment).
- :mod:`lpjax.cloud`     -- point clouds (fixed size + mask) and sensor models.
- :mod:`lpjax.barrier`   -- nearest point, barrier value and its derivatives.
- :mod:`lpjax.qp`        -- the closed-form single-constraint CBF-QP.
"""

from typing import TYPE_CHECKING

from lpjax.version import __version__

if TYPE_CHECKING:  # imported on first use (below): ``import lpjax.<module>`` stays light
    from lpjax.api import Records, Results, run, run_points

__all__ = ["Records", "Results", "__version__", "run", "run_points"]
_API = ("Records", "Results", "run", "run_points")


def __getattr__(name: str):
    if name in _API:
        from lpjax import api

        return getattr(api, name)
    if name == "sensitivity":  # a submodule, imported on first use
        import importlib

        return importlib.import_module("lpjax.sensitivity")
    raise AttributeError(f"module 'lpjax' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_API) | {"sensitivity"})
