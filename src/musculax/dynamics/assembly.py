"""Assembly of the equations of motion with inertial musculotendons (METHOD §3–§4).

    (M_q + Σ m_k J_kqᵀ J_kq) q̈ = f_q − Σ m_k J_kqᵀ (J̇_kq q̇ − g) + τ

with ``M_q = J_mqᵀ M_m J_mq`` and ``f_q = J_mqᵀ (f_m − M_m J̇_mq q̇)`` from the kinematics
record; per body ``f_i = ad(φ_i)ᵀ M_i φ_i + gravity``. The muscle terms are summed over the
inertial muscles only (``model.inertial``), one group per path kind: straight (Type I) muscles by
five per-muscle moments of their mass distribution, the others by per-point products summed pairwise
over the mass points (:func:`..spatial.pairwise_sum`).
Position-stage functions need only ``J``; velocity-stage ones also ``J̇ q̇``.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from .. import spatial
from ..paths import kind_mass_points, kind_rows, mass_point_x, muscle_subset, path_points


def body_inertias(model):
    """Spatial inertias (nb, 6, 6) of all bodies at their origins (METHOD §3)."""
    return spatial.spatial_inertia(model.body_mass, model.body_com, model.body_inertia)


def skeleton_mass_matrix(model, kin):
    """``M_q = J_mqᵀ M_m J_mq`` (nq, nq) of the bodies."""
    # one GEMM over the stacked body rows, (M J)ᵀ J with J (nb·6, nq): a three-operand einsum here lowers to
    # a batched dot that keeps XLA:CPU from compiling a loop holding it (simulate's step) as one function
    # (docs/BENCHMARKS.md, 2026-12-24: the example arm's massless RK4 step 21 -> 6 us)
    J = kin.jac
    MJ = spatial.mm(body_inertias(model), J)
    return J.reshape(-1, J.shape[-1]).T @ MJ.reshape(-1, J.shape[-1])


def skeleton_bias(model, kin):
    """``f_q = J_mqᵀ (ad(φ)ᵀ M φ + gravity − M J̇_mq q̇)`` (nq,) of the bodies, body forces in body coordinates."""
    Mi = body_inertias(model)
    h = spatial.matvec(Mi, kin.twist)
    cor = spatial.matvec(jnp.swapaxes(spatial.ad(kin.twist), -1, -2), h)
    fg = model.body_mass[:, None] * spatial.matvec(jnp.swapaxes(kin.R, -1, -2), model.gravity)
    wg = jnp.concatenate([jnp.cross(model.body_com, fg), fg], -1)
    fb = cor + wg - spatial.matvec(Mi, kin.bias)
    return jnp.einsum("bji,bj->i", kin.jac, fb)


def passive_forces(model, q, qd):
    """Coordinate damping and stiffness, ``−c q̇ − k (q − q_rest)`` (nq,)."""
    return -model.damping * qd - model.stiffness * (q - model.q_rest)


def inertial_groups(model):
    """Static ``[(kind, rows)]`` of the inertial muscles by path kind (rows: model indices)."""
    return kind_rows(model, model.inertial)


def muscle_inertia_position(model, kin):
    """Per inertial group, the points whose Jacobians carry the muscle mass: a tuple of PointSets.

    Straight muscles: their end points (n, 2) (the mass-point sums collapse onto them);
    path-point and wrapped muscles: their mass points (n, K). Positions and Jacobians only.
    """
    out = []
    for kind, rows in inertial_groups(model):
        sub = muscle_subset(model, rows)
        out.append(path_points(sub, kin) if kind == "straight" else kind_mass_points(sub, kind, kin))
    return tuple(out)


def muscle_inertia_velocity(model, kin, inertia):
    """The same points' ``J̇ q̇`` (velocity stage), filled into ``inertia``'s PointSets."""
    out = []
    for (kind, rows), pos in zip(inertial_groups(model), inertia):
        sub = muscle_subset(model, rows)
        if kind == "straight":
            bias = path_points(sub, kin).bias
        else:
            bias = kind_mass_points(sub, kind, kin, jacobian=False).bias
        out.append(type(pos)(pos.x, pos.jac, bias, pos.mask, pos.wrap))
    return tuple(out)


def _straight_moments(model, rows):
    """Five per-muscle moments of the mass distribution of straight muscles ``rows`` (METHOD §5.1):
    ``c00 = Σ m_k(1−α_k)²``, ``c01 = Σ m_k α_k(1−α_k)``, ``c11 = Σ m_k α_k²``, ``w0 = Σ m_k(1−α_k)``,
    ``w1 = Σ m_k α_k``, since ``J_k = (1−α_k) J_o + α_k J_i``."""
    ix = np.asarray(rows)
    m, a = model.mp_mass[ix], model.mp_alpha[ix]
    return tuple(jnp.sum(m * w, -1) for w in ((1 - a) ** 2, a * (1 - a), a * a, 1 - a, a))


def _total(terms):
    """Sum of a list of arrays, ``None`` for none (so a model without inertial muscles adds nothing)."""
    out = None
    for t in terms:
        out = t if out is None else out + t
    return out


def muscle_mass_matrix(model, inertia):
    """``Σ m_k J_kqᵀ J_kq`` (nq, nq) over the inertial muscles (METHOD §4); ``None`` without any."""
    M = []
    for (kind, rows), pts in zip(inertial_groups(model), inertia):
        if kind == "straight":
            c00, c01, c11, _, _ = _straight_moments(model, rows)
            Jo, Ji = pts.jac[:, 0], pts.jac[:, 1]
            M.append(jnp.einsum("m,mji,mjl->il", c00, Jo, Jo) + jnp.einsum("m,mji,mjl->il", c11, Ji, Ji)
                     + jnp.einsum("m,mji,mjl->il", c01, Jo, Ji) + jnp.einsum("m,mji,mjl->il", c01, Ji, Jo))
        else:
            m = model.mp_mass[np.asarray(rows)]
            # per point (m J)ᵀ J over its 3 rows, then a pairwise sum over the points (spatial.pairwise_sum:
            # 4x faster than one GEMM over all rows on XLA:CPU); no sqrt(m), whose gradient is infinite at
            # zero muscle mass
            J = pts.jac
            G = jnp.sum((m[..., None, None] * J)[..., :, None] * J[..., None, :], -3)
            M.append(spatial.pairwise_sum(G, G.ndim - 2))
    return _total(M)


def muscle_bias(model, inertia):
    """``Σ m_k J_kqᵀ (g − J̇_kq q̇)`` (nq,) over the inertial muscles (METHOD §4); ``None`` without any."""
    g = model.gravity
    f = []
    for (kind, rows), pts in zip(inertial_groups(model), inertia):
        if kind == "straight":
            c00, c01, c11, w0, w1 = _straight_moments(model, rows)
            Jo, Ji = pts.jac[:, 0], pts.jac[:, 1]
            bo, bi = pts.bias[:, 0], pts.bias[:, 1]
            ro = w0[:, None] * g - c00[:, None] * bo - c01[:, None] * bi
            ri = w1[:, None] * g - c01[:, None] * bo - c11[:, None] * bi
            f.append(jnp.einsum("mji,mj->i", Jo, ro) + jnp.einsum("mji,mj->i", Ji, ri))
        else:
            m = model.mp_mass[np.asarray(rows)]
            w = m[..., None] * (g - pts.bias)
            f.append(spatial.pairwise_sum(jnp.sum(pts.jac * w[..., None], -2), pts.jac.ndim - 2))
    return _total(f)


def inertial_mass_point_positions(model, kin):
    """Mass-point positions of the inertial muscles, ``[(masses (n, K), x (n, K, 3))]`` per group (closed form)."""
    out = []
    for _, rows in inertial_groups(model):
        sub = muscle_subset(model, rows)
        out.append((sub.mp_mass, mass_point_x(sub, kin)))
    return out
