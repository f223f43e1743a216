"""Scenarios as data: the scene pytree (starts, goals, the static cloud, the region) and the
scenario families' geometry generators (pure numpy, used by the config's ``${lpjax.layout:...}``).
"""
