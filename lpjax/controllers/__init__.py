"""The control methods, one module each behind :class:`lpjax.controllers.base.Controller`, and the
registry that maps ``controller.method`` to them.

Adding a method: a module here that defines ``CONTROLLER``, its name in :data:`MODULES`, and a YAML
file in ``conf/controller/`` that sets ``controller.method`` (new configuration keys, if any, go in
:mod:`lpjax.config.schema`, the one table of keys; the dynamic ones reach the method through
:class:`lpjax.sim.types.SimParams`).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from lpjax.controllers.base import Controller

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


#: The interface's names, re-exported here from :mod:`lpjax.controllers.base` on first use: the registry's
#: names (:data:`METHODS`, the choices of ``controller.method``) import without JAX, so the config layer
#: validates a config without starting it.
_BASE_NAMES = ("Command", "Controller", "Plan", "RobotView", "StepView")


def __getattr__(name: str):
    if name in _BASE_NAMES:
        return getattr(importlib.import_module("lpjax.controllers.base"), name)
    raise AttributeError(f"module 'lpjax.controllers' has no attribute {name!r}")
