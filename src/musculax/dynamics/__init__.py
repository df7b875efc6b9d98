"""Equations of motion with inertial musculotendons (METHOD §3–§4): the public functions.

    (M_q + Σ m_k J_kqᵀ J_kq) q̈ = f_q − Σ m_k J_kqᵀ (J̇_kq q̇ − g) + τ

Each function is a thin reader of the stages of :mod:`musculax.pipeline` (the assembly itself is
in :mod:`.assembly`): the mass matrix runs the position stage only, the bias force position and
velocity, forward dynamics all of them. Every public function is jitted (compiled once per model
structure and input shape) and accepts leading batch dimensions on its state arguments.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .. import spatial
from ..data import make_data
from ..pipeline import fwd_acceleration, fwd_actuation, fwd_position, fwd_velocity, forward
from ..kinematics import _batch, kinematics_position
from ..paths import path_lengths
from . import assembly
from ..packing import model_function


def dynamics_terms(model, q, qd):
    """Mass matrix (nq, nq) and bias force (nq,) at one state (no batching)."""
    d = fwd_velocity(model, fwd_position(model, make_data(model, q, qd)))
    return d.M, d.bias


@model_function
def mass_matrix(model, q):
    """Joint-space mass matrix including muscle mass, (…, nq, nq) kg·m² / kg."""
    return _batch(lambda qq: fwd_position(model, make_data(model, qq)).M, q, model=model)


@model_function
def bias_force(model, q, qd):
    """Right-hand side without controls or external forces, (…, nq): Coriolis,
    centrifugal, gravity (bodies and mass points), damping and stiffness."""
    return _batch(lambda a, b: dynamics_terms(model, a, b)[1], q, qd, model=model)


@model_function
def forward_dynamics(model, q, qd, tau):
    """Accelerations q̈ (…, nq) under generalized forces ``tau`` (…, nq) (controls + external)."""
    return _batch(lambda a, b, t: forward(model, a, b, t).qdd, q, qd, jnp.broadcast_to(tau, jnp.shape(q)), model=model)


@model_function
def inverse_dynamics(model, q, qd, qdd):
    """Generalized forces ``τ = M q̈ − f`` (…, nq) that produce ``qdd``, muscle mass included."""

    def one(a, b, c):
        M, f = dynamics_terms(model, a, b)
        return M @ c - f

    return _batch(one, q, qd, qdd, model=model)


@model_function
def kinetic_energy(model, q, qd):
    """``T = ½ q̇ᵀ M q̇`` (…,) J, bodies and muscle mass points (position stage only)."""
    return _batch(lambda a, b: 0.5 * b @ fwd_position(model, make_data(model, a)).M @ b, q, qd, model=model)


@model_function
def potential_energy(model, q):
    """Gravity (bodies and the inertial muscles' mass points) plus coordinate springs, (…,) J."""

    def one(qq):
        kin = kinematics_position(model, qq)
        com = spatial.matvec(kin.R, model.body_com) + kin.p
        V = -jnp.sum(model.body_mass * (com @ model.gravity))
        for m, x in assembly.inertial_mass_point_positions(model, kin):
            V = V - jnp.sum(m * (x @ model.gravity))
        return V + 0.5 * jnp.sum(model.stiffness * (qq - model.q_rest) ** 2)

    return _batch(one, q, model=model)


@model_function
def total_energy(model, q, qd):
    """``T + V`` (…,) J."""
    return kinetic_energy(model, q, qd) + potential_energy(model, q)


@model_function
def muscle_generalized_forces(model, q, tension):
    """Generalized forces ``τ = −J_Lqᵀ T`` (…, nq) of tendon tensions ``tension`` (…, nm) N (METHOD §6)."""

    def one(qq, t):
        _, JL = path_lengths(model, kinematics_position(model, qq))
        return -JL.T @ t

    lead = jnp.shape(q)[:-1]
    return _batch(one, q, jnp.broadcast_to(tension, lead + (model.n_muscles,)), model=model)


__all__ = ["bias_force", "dynamics_terms", "forward_dynamics", "inverse_dynamics", "kinetic_energy", "mass_matrix",
           "muscle_generalized_forces", "potential_energy", "total_energy", "fwd_acceleration", "fwd_actuation"]
