"""The version of pamcert, in one place (the build reads it from here)."""

__version__ = "0.1.0"

__all__ = ["__version__"]
