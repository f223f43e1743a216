"""Tests of the controller interface (lpjax.controllers).

Shared set-up is ../conftest.py's (CPU only, float64 available, the shared helpers on sys.path)."""
