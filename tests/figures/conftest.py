"""Tests of lpjax.figures: each figure plots its source's numbers; python -m lpjax.plot.

Shared set-up is ../conftest.py's (CPU only, float64 available, the shared helpers on sys.path)."""
