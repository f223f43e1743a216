"""Tests of lpjax.paper: Table I's cells come from their runs.

Shared set-up is ../conftest.py's (CPU only, float64 available, the shared helpers on sys.path)."""
