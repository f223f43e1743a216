"""Tests of the baselines (lpjax.baselines and their controllers): ORCA against RVO2 (pyrvo), MPC-CBF against proxsuite and SLSQP, MPNet, the baseline rollouts.

Shared set-up is ../conftest.py's (CPU only, float64 available, the shared helpers on sys.path)."""
