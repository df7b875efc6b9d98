"""Wrapping library (ground truth for Type III muscles, METHOD §5.3) and training-data generation."""

from .geometry import (  # noqa: F401
    QUADRANTS,
    WrapPath,
    cylinder_path,
    mass_points,
    midpoint_fractions,
    point_at,
    sphere_path,
)
from .data import WrapSamples, generate_samples  # noqa: F401
