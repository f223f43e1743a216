"""Tests of lpjax.barriers: the point-cloud barrier and its derivatives, the composite barriers, the quadratic fit's samples.

Shared set-up is ../conftest.py's (CPU only, float64 available, the shared helpers on sys.path)."""
