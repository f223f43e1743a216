"""Tests of lpjax.studies: gradients against finite differences, Sobol indices, tuning.

Shared set-up is ../conftest.py's (CPU only, float64 available, the shared helpers on sys.path)."""
