"""Equations of motion with inertial musculotendons (METHOD §3–§4).

    (M_q + Σ m_k J_kqᵀ J_kq) q̈ = f_q − Σ m_k J_kqᵀ (J̇_kq q̇ − g) + τ

with ``M_q = J_mqᵀ M_m J_mq`` and ``f_q = J_mqᵀ (f_m − M_m J̇_mq q̇)`` assembled
from the kinematics stage; per body ``f_i = ad(φ_i)ᵀ M_i φ_i + gravity``.
Passive coordinate damping and stiffness are part of the bias. Every public
function is jitted (compiled once per model structure and input shape) and
accepts leading batch dimensions on its state arguments.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import jax.scipy.linalg as jsl

from .. import spatial
from ..kinematics import _batch, forward_kinematics
from ..paths import lengths_from_points, mass_point_x, mass_points, path_points


def _body_inertias(model):
    return spatial.spatial_inertia(model.body_mass, model.body_com, model.body_inertia)


def dynamics_terms(model, q, qd):
    """Mass matrix (nq, nq) and bias force (nq,) at one state (no batching)."""
    kin = forward_kinematics(model, q, qd)
    Mi = _body_inertias(model)  # (nb, 6, 6)
    J = kin.jac
    M = jnp.einsum("bji,bjk,bkl->il", J, Mi, J)
    # body forces in body coordinates: Coriolis/centrifugal + gravity at the COM (METHOD §3)
    h = spatial.matvec(Mi, kin.twist)
    cor = spatial.matvec(jnp.swapaxes(spatial.ad(kin.twist), -1, -2), h)
    fg = model.body_mass[:, None] * spatial.matvec(jnp.swapaxes(kin.R, -1, -2), model.gravity)
    wg = jnp.concatenate([jnp.cross(model.body_com, fg), fg], -1)
    fb = cor + wg - spatial.matvec(Mi, kin.bias)
    f = jnp.einsum("bji,bj->i", J, fb)
    if model.n_muscles:
        dM, df = _muscle_mass_terms(model, kin)
        M, f = M + dM, f + df
    f = f - model.damping * qd - model.stiffness * (q - model.q_rest)
    return M, f


def _muscle_mass_terms(model, kin):
    """``Σ m_k J_kqᵀ J_kq`` and ``Σ m_k J_kqᵀ (g − J̇_kq q̇)`` over all mass points (METHOD §4)."""
    g = model.gravity
    m = model.mp_mass
    if model.path_mask.shape[1] == 2 and "wrap" not in model.path_flags:
        # Type I: J_k = (1−α_k) J_o + α_k J_i, so the sums over k collapse into five
        # per-muscle moments of the mass distribution and cost nothing per mass point
        pts = path_points(model, kin)
        a = model.mp_alpha
        c00, c01, c11 = (jnp.sum(m * w, -1) for w in ((1 - a) ** 2, a * (1 - a), a * a))
        w0, w1 = jnp.sum(m * (1 - a), -1), jnp.sum(m * a, -1)
        Jo, Ji = pts.jac[:, 0], pts.jac[:, 1]
        bo, bi = pts.bias[:, 0], pts.bias[:, 1]
        dM = (jnp.einsum("m,mji,mjl->il", c00, Jo, Jo) + jnp.einsum("m,mji,mjl->il", c11, Ji, Ji)
              + jnp.einsum("m,mji,mjl->il", c01, Jo, Ji))
        dM = dM + jnp.einsum("m,mji,mjl->il", c01, Ji, Jo)
        ro = w0[:, None] * g - c00[:, None] * bo - c01[:, None] * bi
        ri = w1[:, None] * g - c01[:, None] * bo - c11[:, None] * bi
        return dM, jnp.einsum("mji,mj->i", Jo, ro) + jnp.einsum("mji,mj->i", Ji, ri)
    mp = mass_points(model, kin, skip_massless=True)  # massless wrapped muscles carry no inertia
    # one GEMM (m J)ᵀ J; no sqrt(m), whose gradient is infinite at zero muscle mass
    A = mp.jac.reshape(-1, model.nq)
    B = (m[..., None, None] * mp.jac).reshape(-1, model.nq)
    return B.T @ A, jnp.einsum("mk,mkji,mkj->i", m, mp.jac, g - mp.bias)


@jax.jit
def mass_matrix(model, q):
    """Joint-space mass matrix including muscle mass, (…, nq, nq) kg·m² / kg."""
    return _batch(lambda qq: dynamics_terms(model, qq, jnp.zeros_like(qq))[0], q)


@jax.jit
def bias_force(model, q, qd):
    """Right-hand side without controls or external forces, (…, nq): Coriolis,
    centrifugal, gravity (bodies and mass points), damping and stiffness."""
    return _batch(lambda a, b: dynamics_terms(model, a, b)[1], q, qd)


@jax.jit
def forward_dynamics(model, q, qd, tau):
    """Accelerations q̈ (…, nq) under generalized forces ``tau`` (…, nq) (controls + external)."""

    def one(a, b, t):
        M, f = dynamics_terms(model, a, b)
        return jsl.cho_solve(jsl.cho_factor(M), f + t)

    return _batch(one, q, qd, jnp.broadcast_to(tau, jnp.shape(q)))


@jax.jit
def inverse_dynamics(model, q, qd, qdd):
    """Generalized forces ``τ = M q̈ − f`` (…, nq) that produce ``qdd``, muscle mass included."""

    def one(a, b, c):
        M, f = dynamics_terms(model, a, b)
        return M @ c - f

    return _batch(one, q, qd, qdd)


@jax.jit
def kinetic_energy(model, q, qd):
    """``T = ½ q̇ᵀ M q̇`` (…,) J, bodies and muscle mass points."""

    def one(a, b):
        return 0.5 * b @ dynamics_terms(model, a, jnp.zeros_like(b))[0] @ b

    return _batch(one, q, qd)


@jax.jit
def potential_energy(model, q):
    """Gravity (bodies and mass points) plus coordinate springs, (…,) J."""

    def one(qq):
        kin = forward_kinematics(model, qq)
        com = spatial.matvec(kin.R, model.body_com) + kin.p
        V = -jnp.sum(model.body_mass * (com @ model.gravity))
        if model.n_muscles:
            x = mass_point_x(model, kin)
            V = V - jnp.sum(model.mp_mass * (x @ model.gravity))
        return V + 0.5 * jnp.sum(model.stiffness * (qq - model.q_rest) ** 2)

    return _batch(one, q)


@jax.jit
def total_energy(model, q, qd):
    """``T + V`` (…,) J."""
    return kinetic_energy(model, q, qd) + potential_energy(model, q)


@jax.jit
def muscle_generalized_forces(model, q, tension):
    """Generalized forces ``τ = −J_Lqᵀ T`` (…, nq) of tendon tensions ``tension`` (…, nm) N (METHOD §6)."""

    def one(qq, t):
        kin = forward_kinematics(model, qq)
        _, JL = lengths_from_points(model, path_points(model, kin))
        return -JL.T @ t

    lead = jnp.shape(q)[:-1]
    return _batch(one, q, jnp.broadcast_to(tension, lead + (model.n_muscles,)))
