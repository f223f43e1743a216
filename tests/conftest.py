"""Test configuration: float64 available (oracle comparisons), CPU only."""

import os
import sys

os.environ.setdefault("JAX_PLATFORMS", "cpu")
# the shared helpers (helpers.py, regression_rows.py) import by name from every test folder
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
