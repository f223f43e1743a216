"""Tests of lpjax.solvers against independent references (proxsuite, numpy's LAPACK, implicit derivatives).

Shared set-up is ../conftest.py's (CPU only, float64 available, the shared helpers on sys.path)."""
