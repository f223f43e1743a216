"""``python -m lpjax.sweep``: plan a grid of configs, execute it in static groups, store chunks
crash-safely, tabulate (runs, summary, Wilson intervals), merge shards, report why runs ended.

The names of :mod:`lpjax.sweep.command` (``main``, ``run_command``) and :mod:`lpjax.sweep.executor`
(``execute``, ``plan_sweep``, ...) are reachable here too, as from the module this package replaced.
"""

from lpjax import replaced_module_names

__getattr__ = replaced_module_names(__name__, __path__, ("lpjax.sweep.command", "lpjax.sweep.executor"))
