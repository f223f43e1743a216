"""Tests of lpjax.engine: device programs, determinism across chunks/devices/shards, the fast paths.

Shared set-up is ../conftest.py's (CPU only, float64 available, the shared helpers on sys.path)."""
