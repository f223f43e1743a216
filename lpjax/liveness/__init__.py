"""Liveness (deadlock prevention): the pairwise angle, detection and projection (the paper's), the
held pairs of ``liveness.hold`` and the k-robot liveness set of ``liveness.rule=set``.

The names of :mod:`lpjax.liveness.pairwise` are reachable here too (the module this package
replaced).
"""


def __getattr__(name: str):
    # the module this package replaced: its names, imported on first use (the package stays light;
    # a submodule's name is left to the import system)
    import importlib
    import pkgutil

    if name.startswith("__") or name in {m.name for m in pkgutil.iter_modules(__path__)}:
        raise AttributeError(name)
    value = getattr(importlib.import_module("lpjax.liveness.pairwise"), name, _MISSING)
    if value is _MISSING:
        raise AttributeError(f"module 'lpjax.liveness' has no attribute {name!r}")
    return value


_MISSING = object()
