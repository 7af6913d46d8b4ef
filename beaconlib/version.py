"""The package version (its own module so that every part can read it without a cycle)."""

__version__ = "0.1.0"
