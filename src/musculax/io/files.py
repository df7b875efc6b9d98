"""Atomic file writes (kept here for existing imports; the writer lives in :mod:`musculax.atomic`)."""

from ..atomic import write_atomic  # noqa: F401
