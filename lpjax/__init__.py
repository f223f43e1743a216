"""lpjax: a JAX-vectorized batch simulator for LivePoint quadrotor navigation.

The Python API (:mod:`lpjax.api`, for notebooks and scripts; the same sweeps as
``python -m lpjax.sweep``):

- :func:`lpjax.run` -- overrides as on the command line (bare-comma sweeps too) -> :class:`Results`;
- :func:`lpjax.run_points` -- an arbitrary set of points (a DataFrame of dotted keys) -> :class:`Results`;
- :mod:`lpjax.sensitivity` -- outcomes of a rollout and their gradients in dynamic keys
  (:mod:`lpjax.studies.sensitivity`, docs/sensitivity.md).

The packages, one subsystem each (docs/architecture.md has a module for every concept):

- :mod:`lpjax.config`      -- the key declarations, validation, command-line composition (no JAX).
- :mod:`lpjax.dynamics`    -- the quadrotor plant, RK4, the LQR nominal force, force tracking.
- :mod:`lpjax.scenarios`   -- the scene pytree and the scenario families' geometry.
- :mod:`lpjax.sensing`     -- point clouds, nearest-point searches, sensor models, perception.
- :mod:`lpjax.barriers`    -- the point-cloud CBF, its derivatives, composite and sensed barriers.
- :mod:`lpjax.solvers`     -- the closed-form, active-set and interior-point QPs, small dense solves.
- :mod:`lpjax.liveness`    -- the liveness angle, detection, projection, holds, the k-robot set.
- :mod:`lpjax.controllers` -- the controller interface, the registry, one module per method.
- :mod:`lpjax.baselines`   -- the baselines' algorithms: ORCA (RVO2's), MPC-CBF, MPNet.
- :mod:`lpjax.sim`         -- the config and parameter trees, the control step's stages, the rollout, metrics.
- :mod:`lpjax.engine`      -- vmapped, chunked batches over devices; runtime and compile cache.
- :mod:`lpjax.sweep`       -- ``python -m lpjax.sweep``: plan, execute, store, tables, merge, report.
- :mod:`lpjax.studies`     -- gradients, Sobol indices, tuning, named studies.
- :mod:`lpjax.figures`     -- figures; ``python -m lpjax.plot``.
- :mod:`lpjax.paper`       -- Table I (``python -m lpjax.table``), the published values, ``python -m lpjax.bench``.

The top level holds only this facade, :mod:`lpjax.api`, :mod:`lpjax.version` and the thin entry
modules of ``python -m lpjax.table|bench|plot|merge``. The module paths from before the packages
(``lpjax.barrier``, ``lpjax.rollout``, ...) still import, as the same module objects, with a
DeprecationWarning (:data:`MOVED`).
"""

import importlib
import importlib.abc
import importlib.util
import pkgutil
import sys
import warnings
from typing import TYPE_CHECKING

from lpjax.version import __version__

if TYPE_CHECKING:  # imported on first use (below): ``import lpjax.<module>`` stays light
    from lpjax.api import Records, Results, run, run_points

__all__ = ["Records", "Results", "__version__", "run", "run_points"]
_API = ("Records", "Results", "run", "run_points")

#: Old module path -> where the module lives now (the module objects are the same).
MOVED = {
    "lpjax.geometry": "lpjax.dynamics.geometry",
    "lpjax.plant": "lpjax.dynamics.plant",
    "lpjax.tracking": "lpjax.dynamics.tracking",
    "lpjax.nominal": "lpjax.dynamics.nominal",
    "lpjax.cloud": "lpjax.sensing.cloud",
    "lpjax.nearest": "lpjax.sensing.nearest",
    "lpjax.sensors": "lpjax.sensing.sensors",
    "lpjax.raycast": "lpjax.sensing.raycast",
    "lpjax.perception": "lpjax.sensing.perception",
    "lpjax.barrier": "lpjax.barriers.point_cloud",
    "lpjax.composite_barrier": "lpjax.barriers.composite",
    "lpjax.sensed_barrier": "lpjax.barriers.sensed",
    "lpjax.fit_samples": "lpjax.barriers.fit_samples",
    "lpjax.qp": "lpjax.solvers.closed_form",
    "lpjax.active_set_qp": "lpjax.solvers.active_set",
    "lpjax.dense_qp": "lpjax.solvers.interior_point",
    "lpjax.linear_solve": "lpjax.solvers.linear_solve",
    "lpjax.liveness_hold": "lpjax.liveness.hold",
    "lpjax.liveness_set": "lpjax.liveness.robot_set",
    "lpjax.scenario": "lpjax.scenarios.scene",
    "lpjax.scenario_families": "lpjax.scenarios.families",
    "lpjax.types": "lpjax.sim.types",
    "lpjax.rollout": "lpjax.sim.rollout",
    "lpjax.metrics": "lpjax.sim.metrics",
    "lpjax.relax": "lpjax.sim.relax",
    "lpjax.schema": "lpjax.config.schema",
    "lpjax.compose": "lpjax.config.compose",
    "lpjax.cli": "lpjax.config.cli",
    "lpjax.batching": "lpjax.engine.batching",
    "lpjax.runtime": "lpjax.engine.runtime",
    "lpjax.store": "lpjax.sweep.store",
    "lpjax.results": "lpjax.sweep.results",
    "lpjax.report": "lpjax.sweep.report",
    "lpjax.sensitivity": "lpjax.studies.sensitivity",
    "lpjax.global_sensitivity": "lpjax.studies.global_sensitivity",
    "lpjax.tuning": "lpjax.studies.tuning",
    "lpjax.plots": "lpjax.figures.plots",
    "lpjax.paper_table": "lpjax.paper.published",
}


class _MovedModuleFinder(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Imports an old module path (:data:`MOVED`) as the module it moved to, with a DeprecationWarning."""

    def find_spec(self, fullname, path=None, target=None):
        if fullname in MOVED:
            return importlib.util.spec_from_loader(fullname, self)
        return None

    def create_module(self, spec):
        warnings.warn(f"{spec.name} moved to {MOVED[spec.name]}", DeprecationWarning, stacklevel=2)
        return importlib.import_module(MOVED[spec.name])

    def exec_module(self, module):  # the module it moved to has run already
        pass


if not any(isinstance(finder, _MovedModuleFinder) for finder in sys.meta_path):
    sys.meta_path.append(_MovedModuleFinder())


def replaced_module_names(package: str, path, modules: tuple[str, ...], warn: bool = False):
    """The module ``__getattr__`` of a package that replaced a module of the same name: an attribute the
    package lacks is looked up, on first use, in ``modules`` in order (so ``lpjax.sweep.execute`` still
    names the function); a submodule's name is left to the import system, so the package stays light.
    ``warn``: a DeprecationWarning names where the attribute lives now."""

    submodules: set[str] = set()  # the package's own submodules, read from its folder at the first lookup

    def __getattr__(name: str):
        if not submodules:
            submodules.update(m.name for m in pkgutil.iter_modules(path))
        if name.startswith("__") or name in submodules:
            raise AttributeError(name)
        for module in modules:
            value = getattr(importlib.import_module(module), name, _MISSING)
            if value is not _MISSING:
                if warn:
                    warnings.warn(f"{package}.{name} moved to {module}.{name}", DeprecationWarning, stacklevel=2)
                return value
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    return __getattr__


_MISSING = object()


def __getattr__(name: str):
    if name in _API:
        from lpjax import api

        return getattr(api, name)
    if name == "sensitivity":  # the public module of gradients, imported on first use
        return importlib.import_module("lpjax.studies.sensitivity")
    if f"lpjax.{name}" in MOVED:  # ``from lpjax import barrier`` (an old path)
        return importlib.import_module(f"lpjax.{name}")
    raise AttributeError(f"module 'lpjax' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_API) | {"sensitivity"})
