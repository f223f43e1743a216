"""Liveness (deadlock prevention): the pairwise angle, detection and projection (the paper's), the
held pairs of ``liveness.hold`` and the k-robot liveness set of ``liveness.rule=set``.

The names of :mod:`lpjax.liveness.pairwise` are reachable here too (the module this package
replaced).
"""

from lpjax import replaced_module_names

__getattr__ = replaced_module_names(__name__, __path__, ("lpjax.liveness.pairwise",))
