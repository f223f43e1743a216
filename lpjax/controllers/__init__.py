"""The control methods, one module each behind :class:`lpjax.controllers.base.Controller`, and the
registry that maps ``controller.method`` to them.

A method's data lives with it: its static config and parameter subtrees, its view of the scenario,
its own validation rules and its capability flags are hooks and fields of its ``Controller``
(:mod:`lpjax.controllers.base`); the shared pytrees hold them in generic slots
(``SimConfig.method_config``, ``SimParams.method_params``, ``Scenario.method``, ``RunInputs.method``)
and the schema's rules and the report ask the controller, never its name.

Adding a controller (the files it touches, and no other):

1. ``lpjax/controllers/<name>.py`` defines ``CONTROLLER = Controller(name="<name>", command=...)``
   with the hooks and flags it needs, and its own config / parameter types;
2. ``lpjax/config/choices.py``: ``"<name>"`` in :data:`~lpjax.config.choices.METHODS` (that makes it
   a valid ``controller.method`` in the schema, which reads it without JAX, and maps it to the module
   of that name here, :data:`MODULES`); a method defined outside the package (a notebook, a test)
   is registered at run time with :func:`register` instead;
3. ``conf/controller/<name>.yaml`` sets ``controller.name`` and ``controller.method: <name>``;
4. only if it has keys of its own: their declarations in ``lpjax/config/schema.py``, read by its
   ``static_config`` / ``dynamic_params`` hooks;
5. its row in ``docs/architecture.md``'s table of controllers.

Nothing else changes: the shared types, :mod:`lpjax.sim.from_config`, the rollout, the schema's rules
and the report ask the controller (tests/controllers/test_new_controller.py adds a method in a test).
"""

from __future__ import annotations

import importlib

from lpjax.config.choices import METHODS  # noqa: F401 (controller.method's choices, declared there: no JAX)
from lpjax.controllers.base import Command, Controller, Plan, RobotView, StepView  # noqa: F401 (re-exported)

#: ``controller.method`` -> the module under lpjax.controllers that defines its ``CONTROLLER`` (its name).
MODULES = {method: method for method in METHODS}

#: Methods registered at run time (:func:`register`): name -> Controller.
_REGISTERED: dict[str, Controller] = {}


def get(method: str) -> Controller:
    """The :class:`Controller` registered as ``method``."""
    if method in _REGISTERED:
        return _REGISTERED[method]
    if method not in MODULES:
        raise ValueError(f"controller.method: {method!r} is not one of {names()}")
    return importlib.import_module(f"lpjax.controllers.{MODULES[method]}").CONTROLLER


def register(controller: Controller) -> None:
    """Make ``controller`` the method ``controller.name`` for :func:`get` (the rollout, the config
    builders, the schema's rules and the report), beside the package's own :data:`MODULES`. The
    schema's ``controller.method`` choices stay :data:`METHODS`: a run-time method is built and run
    from the Python side (tests/controllers/test_new_controller.py)."""
    if controller.name in MODULES:
        raise ValueError(f"controller.method: {controller.name!r} is a method of the package")
    _REGISTERED[controller.name] = controller


def unregister(name: str) -> None:
    """Forget a method registered with :func:`register` (nothing if it is not)."""
    _REGISTERED.pop(name, None)


def names() -> tuple[str, ...]:
    """Every method :func:`get` knows: the package's (:data:`METHODS`, in order), then those registered
    at run time."""
    return METHODS + tuple(_REGISTERED)
