"""Studies on top of sweeps: gradients through the simulator (``lpjax.sensitivity``), Sobol indices,
tuning by gradient descent, and the named override lists of ``sweeps/*.args``.

The names of :mod:`lpjax.studies.named` are reachable here too (the module this package replaced).
"""

from lpjax import replaced_module_names

__getattr__ = replaced_module_names(__name__, __path__, ("lpjax.studies.named",))
