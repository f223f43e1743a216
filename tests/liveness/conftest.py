"""Tests of lpjax.liveness: the pairwise angle and projection, held pairs, the k-robot liveness set.

Shared set-up is ../conftest.py's (CPU only, float64 available, the shared helpers on sys.path)."""
