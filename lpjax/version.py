"""lpjax's version (one place; ``lpjax.__version__`` re-exports it). A module of its own so that the
entry points can name it without importing the package's ``__init__``, which imports the Python API."""

__version__ = "0.1.0"
