"""The version of skymason (also in ``pyproject.toml``; a test checks they agree)."""

__version__ = "0.2.0"
