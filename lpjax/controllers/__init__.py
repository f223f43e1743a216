"""The control methods, one module each behind :class:`lpjax.controllers.base.Controller`, and the
registry that maps ``controller.method`` to them.

Adding a method: a module here that defines ``CONTROLLER``, its name in :data:`MODULES`, and a YAML
file in ``conf/controller/`` that sets ``controller.method`` (new configuration keys, if any, go in
:mod:`lpjax.config.schema`, the one table of keys; the dynamic ones reach the method through
:class:`lpjax.sim.types.SimParams`).
"""

from __future__ import annotations

import importlib

from lpjax.controllers.base import Command, Controller, Plan, RobotView, StepView  # noqa: F401 (re-exported)

#: ``controller.method`` -> the module under lpjax.controllers that defines its ``CONTROLLER``.
MODULES = {
    "livepoint": "livepoint",
    "lol": "lol",
    "single": "single",
    "orca": "orca",
    "mpc_cbf": "mpc_cbf",
    "mpnet": "mpnet",
}

#: The registered method names (``controller.method``'s choices).
METHODS = tuple(MODULES)


def get(method: str) -> Controller:
    """The :class:`Controller` registered as ``method``."""
    if method not in MODULES:
        raise ValueError(f"controller.method: {method!r} is not one of {METHODS}")
    return importlib.import_module(f"lpjax.controllers.{MODULES[method]}").CONTROLLER
