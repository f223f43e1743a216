"""``python -m lpjax.sweep``: plan a grid of configs, execute it in static groups, store chunks
crash-safely, tabulate (runs, summary, Wilson intervals), merge shards, report why runs ended.

The names of :mod:`lpjax.sweep.command` (``main``, ``run_command``) and :mod:`lpjax.sweep.executor`
(``execute``, ``plan_sweep``, ...) are reachable here too, as from the module this package replaced.
"""


def __getattr__(name: str):
    # the module this package replaced: its names, imported on first use (the package stays light;
    # a submodule's name is left to the import system)
    import importlib
    import pkgutil

    if name.startswith("__") or name in {m.name for m in pkgutil.iter_modules(__path__)}:
        raise AttributeError(name)
    value = _MISSING
    for module in ("lpjax.sweep.command", "lpjax.sweep.executor"):  # the command's names, then the work's
        value = getattr(importlib.import_module(module), name, _MISSING)
        if value is not _MISSING:
            break
    if value is _MISSING:
        raise AttributeError(f"module 'lpjax.sweep' has no attribute {name!r}")
    return value


_MISSING = object()
