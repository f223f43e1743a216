"""Tests of lpjax.sweep: crash safety and resume, shards as launcher jobs and their merge.

Shared set-up is ../conftest.py's (CPU only, float64 available, the shared helpers on sys.path)."""
