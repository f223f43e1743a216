"""Figures from recorded runs and sweep tables (pure functions returning matplotlib Figures) and
``python -m lpjax.plot RUN_DIR``.
"""
