"""The paper's artefacts: Table I regenerated (``python -m lpjax.table``), its published values, and
the named benchmark workloads (``python -m lpjax.bench``).
"""
