"""Tests of lpjax.config: validation and its one-line errors, the command line's flags, the key declarations.

Shared set-up is ../conftest.py's (CPU only, float64 available, the shared helpers on sys.path)."""
