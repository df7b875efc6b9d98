"""RigidTendonMuscle (OpenSim 4.6): a Hill fibre on an inextensible tendon, no states.

Its force–length, passive and force–velocity curves are OpenSim Functions
(SimmSplines by default; any function the loader reads), evaluated with
:mod:`musculax.joints.functions` (which reproduces OpenSim's SimmSpline). The
fibre takes ``L − ℓ_s`` (≥ 0) along the tendon at constant width; its
velocity is the path's lengthening speed itself (OpenSim does not project it
onto the fibre); the passive multiplier is clamped to [0, 10]; the activation
is the excitation (no activation dynamics). ``T = F_max (a f_L f_V + f_P) cos φ``.
Vectorised over the group natively (no ``vmap``).
"""

from __future__ import annotations

import jax.numpy as jnp

from ..joints import functions as fn
from .output import MuscleOutput
from .params import RigidTendonParams

_SQRT_EPS = 1.4901161193847656e-08


def _curve(table, x):
    z = jnp.zeros_like(x)
    return fn.evaluate_univariate(table, x, z, z)[0]


def compute_group(p: RigidTendonParams, a, fiber_state, L, Ldot) -> MuscleOutput:
    """All muscles of a group at once: arrays (n,); ``a`` is the excitation; ``fiber_state`` unused."""
    del fiber_state
    along = jnp.maximum(L - p.tendon_slack_length, 0.0)
    w = p.fiber_width
    pennate = w > _SQRT_EPS
    lce = jnp.where(pennate, jnp.sqrt(along * along + w * w), along)
    cos = jnp.where(pennate, along / jnp.where(pennate, lce, 1.0), 1.0)
    phi = jnp.where(pennate, jnp.arctan2(w, along), 0.0)  # = acos(cos φ), without acos's infinite slope at 1
    lceN = lce / p.optimal_fiber_length
    fal = _curve(p.active_force_length_curve, lceN)
    fpe = jnp.clip(_curve(p.passive_force_length_curve, lceN), 0.0, 10.0)
    vN = Ldot / (p.optimal_fiber_length * p.max_contraction_velocity)
    fv = _curve(p.force_velocity_curve, vN)
    fm = p.max_isometric_force * (a * fal * fv + fpe)
    z = jnp.zeros_like(L)
    return MuscleOutput(fm * cos, z, lce, phi, Ldot, p.tendon_slack_length + z, fal, fpe, fv, fm, a)
