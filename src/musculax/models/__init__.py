"""Example models written for musculax."""

from .arm import arm  # noqa: F401
