"""Tests of lpjax.sim: the rollout, its stages and metrics, fidelity flags, faults, transforms, safety properties.

Shared set-up is ../conftest.py's (CPU only, float64 available, the shared helpers on sys.path)."""
