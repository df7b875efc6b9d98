"""Example models written for musculax."""

from .arm import arm  # noqa: F401
from .wrap_arm import wrap_arm  # noqa: F401
