"""Tests of lpjax.scenarios: the scenario families' geometry and their nominal runs.

Shared set-up is ../conftest.py's (CPU only, float64 available, the shared helpers on sys.path)."""
