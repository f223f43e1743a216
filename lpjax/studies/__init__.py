"""Studies on top of sweeps: gradients through the simulator (``lpjax.sensitivity``), Sobol indices,
tuning by gradient descent, and the named override lists of ``sweeps/*.args``.

The names of :mod:`lpjax.studies.named` are reachable here too (the module this package replaced).
"""


def __getattr__(name: str):
    # the module this package replaced: its names, imported on first use (the package stays light;
    # a submodule's name is left to the import system)
    import importlib
    import pkgutil

    if name.startswith("__") or name in {m.name for m in pkgutil.iter_modules(__path__)}:
        raise AttributeError(name)
    value = getattr(importlib.import_module("lpjax.studies.named"), name, _MISSING)
    if value is _MISSING:
        raise AttributeError(f"module 'lpjax.studies' has no attribute {name!r}")
    return value


_MISSING = object()
