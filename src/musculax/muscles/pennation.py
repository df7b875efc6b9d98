"""OpenSim's ``MuscleFixedWidthPennationModel``: fibres of constant thickness (parallelogram height).

The fibre of length ``ℓ`` at pennation ``φ`` keeps the width
``h = ℓ_opt sin φ_opt``, so ``sin φ = h / ℓ`` and the fibre spans ``ℓ cos φ``
along the tendon. Below the minimum fibre length (``h / sin φ_max``, or 1 % of
``ℓ_opt`` when φ_max is 0) the angle stays at ``φ_max``. Unpennated muscles
(φ_opt ≤ eps) have φ = 0. Lengths in m, angles in rad; scalars or arrays.
"""

from __future__ import annotations

import jax.numpy as jnp

from .params import EPS


def angle(lce, width, phi_opt, phi_max, min_length):
    """Pennation angle ``φ(ℓ)`` (rad), as ``calcPennationAngle``."""
    sin_max = jnp.sin(phi_max)
    ratio = width / jnp.maximum(lce, min_length)
    regular = (lce > min_length) & (ratio < sin_max)
    phi = jnp.where(regular, jnp.arcsin(jnp.minimum(ratio, sin_max)), phi_max)
    return jnp.where(phi_opt > EPS, phi, 0.0)


def fiber_length(length_along_tendon, width, min_length, phi_max):
    """``calcFiberLength``: the fibre length for a given length along the tendon (m)."""
    min_along = min_length * jnp.cos(phi_max)
    ok = length_along_tendon >= min_along
    safe = jnp.where(ok, length_along_tendon, min_along)
    return jnp.where(ok, jnp.sqrt(width * width + safe * safe), min_length)
