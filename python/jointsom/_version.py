"""The package version, in a module of its own so that every module can
read it without importing the package's ``__init__``."""

__version__ = "0.1.0"
