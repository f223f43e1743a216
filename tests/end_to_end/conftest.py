"""End-to-end tests: the regression fixture (bit for bit), the Python API, a newcomer's first hour, the notebooks, one robot through the forest.

Shared set-up is ../conftest.py's (CPU only, float64 available, the shared helpers on sys.path)."""
