"""The configuration layer (no JAX): the schema of every key (:mod:`~lpjax.config.schema`), the
choices of its string keys (:mod:`~lpjax.config.choices`, which the code modules import), the
command-line composition (Hydra's grammar) and the sweep's Hydra flags (``--help``, ``--cfg``,
completion).

The names of the module this package replaced (``lpjax.config``: the builder, now
:mod:`lpjax.sim.from_config`) are reachable here, with a DeprecationWarning.
"""


def __getattr__(name: str):
    # the module this package replaced: its names, imported on first use (the package stays light;
    # a submodule's name is left to the import system)
    import importlib
    import pkgutil
    import warnings

    if name.startswith("__") or name in {m.name for m in pkgutil.iter_modules(__path__)}:
        raise AttributeError(name)
    value = getattr(importlib.import_module("lpjax.sim.from_config"), name, _MISSING)
    if value is _MISSING:
        raise AttributeError(f"module 'lpjax.config' has no attribute {name!r}")
    warnings.warn(f'lpjax.config.{name} moved to lpjax.sim.from_config.{name}', DeprecationWarning, stacklevel=2)
    return value


_MISSING = object()
