"""The per-muscle result of every force model."""

from __future__ import annotations

from typing import NamedTuple

import jax


class MuscleOutput(NamedTuple):
    """What a force model returns for each muscle (all arrays of the same shape).

    ``tendon_force`` (N, ≥ 0 along the path: the tension ``T``), ``fiber_state_dot``
    (the fibre state's time derivative: m/s for a fibre-length state, 1/s for
    DeGroote's normalized tendon force; 0 for rigid tendons), ``fiber_length``
    (m), ``pennation_angle`` (rad), ``fiber_velocity`` (m/s, along the fibre),
    ``tendon_length`` (m), the multipliers ``active_force_length``,
    ``passive_force_length`` (the elastic passive fibre force / F_max) and
    ``force_velocity`` (dimensionless), ``fiber_force`` (N, along the fibre,
    active + passive + damping) and ``activation`` (the value the force used,
    after the model's clamping).
    """

    tendon_force: jax.Array
    fiber_state_dot: jax.Array
    fiber_length: jax.Array
    pennation_angle: jax.Array
    fiber_velocity: jax.Array
    tendon_length: jax.Array
    active_force_length: jax.Array
    passive_force_length: jax.Array
    force_velocity: jax.Array
    fiber_force: jax.Array
    activation: jax.Array
