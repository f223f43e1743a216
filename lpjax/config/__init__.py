"""The configuration layer (no JAX): the schema of every key (:mod:`~lpjax.config.schema`), the
choices of its string keys (:mod:`~lpjax.config.choices`, which the code modules import), the
command-line composition (Hydra's grammar) and the sweep's Hydra flags (``--help``, ``--cfg``,
completion).

The names of the module this package replaced (``lpjax.config``: the builder, now
:mod:`lpjax.sim.from_config`) are reachable here, with a DeprecationWarning.
"""

from lpjax import replaced_module_names

__getattr__ = replaced_module_names(__name__, __path__, ("lpjax.sim.from_config",), warn=True)
