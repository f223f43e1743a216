"""Tests of lpjax.dynamics: the plant (equilibrium, free fall, RK4 order, SO(3) drift), the LQR nominal force and force tracking.

Shared set-up is ../conftest.py's (CPU only, float64 available, the shared helpers on sys.path)."""
