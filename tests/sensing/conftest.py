"""Tests of lpjax.sensing: the sensor models, ray casts, the nearest-point searches and perception.

Shared set-up is ../conftest.py's (CPU only, float64 available, the shared helpers on sys.path)."""
