"""Rigid-body algebra on 3-vectors, rotations, transforms and twists.

Conventions (METHOD §2): a twist is ``φ = (ω, ν)`` in body coordinates, so
``Ė = E [φ]``; a wrench is ``(torque, force)`` in the same frame. Transforms
are stored as a rotation ``R`` (…, 3, 3) and a translation ``p`` (…, 3).
Every function broadcasts over leading dimensions.
"""

from __future__ import annotations

import jax.numpy as jnp


def skew(a):
    """Cross-product matrix ``[a]`` with ``[a] b = a × b``. (…, 3) → (…, 3, 3)."""
    x, y, z = a[..., 0], a[..., 1], a[..., 2]
    o = jnp.zeros_like(x)
    return jnp.stack(
        [jnp.stack([o, -z, y], -1), jnp.stack([z, o, -x], -1), jnp.stack([-y, x, o], -1)],
        -2,
    )


def axis_angle(axis, angle):
    """Rotation matrix ``exp([axis] angle)`` (Rodrigues) for unit ``axis`` (…, 3)."""
    k = skew(axis)
    s = jnp.sin(angle)[..., None, None]
    c = jnp.cos(angle)[..., None, None]
    eye = jnp.eye(3, dtype=k.dtype)
    # [a]² = a aᵀ − (a·a) I: 9 products instead of a 3×3 matrix product
    kk = axis[..., :, None] * axis[..., None, :] - jnp.sum(axis * axis, -1)[..., None, None] * eye
    return eye + s * k + (1.0 - c) * kk


#: contractions up to this length are unrolled into elementwise products and sums (XLA fuses those into
#: loop kernels). Off: on whole programs (the example arm's RK4 step and its gradient, Rajagopal2016's
#: batched kinematics) it measured no faster than XLA's dots, and it grows the program by ~40 % (the
#: arm's gradient compiled in 66 s against 42 s); isolated batched 3×3 products are 3× faster unrolled.
UNROLL = 0
#: the same for float32 operands, on: XLA:CPU's batched dot of small float32 matrices is ~3× slower than its
#: float64 one (100 000 products of 6 × 6: 48–53 ms against 16–17 ms; unrolled 1.6 ms either way), which made
#: float32 batches slower than float64 ones (the suite's float32 part: 0.51–0.88× of float64's speed before,
#: 0.93–0.96× unrolled; docs/BENCHMARKS.md, 2026-12-24)
UNROLL_F32 = 8


def _unrolled(a, b):
    k = a.shape[-1]
    return k <= (UNROLL_F32 if a.dtype == jnp.float32 and b.dtype == jnp.float32 else UNROLL)


def mm(a, b):
    """Batched ``a @ b`` for (…, n, k) and (…, k, m), broadcasting the leading dimensions."""
    k = a.shape[-1]
    if not _unrolled(a, b):
        return jnp.matmul(a, b)
    out = a[..., :, 0:1] * b[..., 0:1, :]
    for i in range(1, k):
        out = out + a[..., :, i:i + 1] * b[..., i:i + 1, :]
    return out


def matvec(m, v):
    """Batched ``m @ v`` for (…, n, k) and (…, k)."""
    k = m.shape[-1]
    if not _unrolled(m, v):
        return jnp.einsum("...ij,...j->...i", m, v)
    out = m[..., :, 0] * v[..., 0:1]
    for i in range(1, k):
        out = out + m[..., :, i] * v[..., i:i + 1]
    return out


def pairwise_sum(x, axes):
    """Sum of ``x`` over its leading ``axes`` (an int: that many leading axes) by pairwise halving.

    The same sum as ``jnp.sum(x, range(axes))`` up to rounding (the halving order, error O(log n) ulps
    instead of O(n)). Why: XLA:CPU reduces over leading axes one output element at a time, a chain of
    dependent adds (the mass-point Gram ``Σ m_k J_kᵀ J_k`` of leg6dof9musc, 80 points of 6 × 6: 10.6 µs
    as ``jnp.sum``, 8.3 as a dot, 2.0 halved; docs/BENCHMARKS.md, session 20); each halving is one
    contiguous vector add that XLA fuses into the others.
    """
    x = x.reshape((-1,) + x.shape[axes:])
    while x.shape[0] > 1:
        h = x.shape[0] // 2
        y = x[:h] + x[h:2 * h]
        x = y if x.shape[0] % 2 == 0 else jnp.concatenate([y[:1] + x[2 * h:], y[1:]], 0)
    return x[0]


def compose(r1, p1, r2, p2):
    """Transform product ``E1 · E2``."""
    return mm(r1, r2), matvec(r1, p2) + p1


def inverse(r, p):
    """Transform inverse ``E⁻¹``."""
    rt = jnp.swapaxes(r, -1, -2)
    return rt, -matvec(rt, p)


def cross_columns(a, m):
    """``a × m_j`` for every column of ``m``: (…, 3) and (…, 3, n) → (…, 3, n)."""
    a0, a1, a2 = a[..., 0, None], a[..., 1, None], a[..., 2, None]
    m0, m1, m2 = m[..., 0, :], m[..., 1, :], m[..., 2, :]
    return jnp.stack([a1 * m2 - a2 * m1, a2 * m0 - a0 * m2, a0 * m1 - a1 * m0], -2)


def adjoint_apply(r, p, x):
    """``Ad_E x`` for twist columns ``x`` (…, 6, n), ``[Ad_E φ] = E [φ] E⁻¹``: ``(R ω, p × R ω + R ν)``. The 6×6
    matrix ``((R, 0), ([p] R, R))`` is never formed: two thirds of its product's arithmetic."""
    w = mm(r, x[..., :3, :])
    return jnp.concatenate([w, cross_columns(p, w) + mm(r, x[..., 3:, :])], -2)


def ad(phi):
    """Lie bracket matrix ``ad_φ`` (…, 6, 6): ``ad_φ ψ = [φ, ψ]``."""
    w, v = phi[..., :3], phi[..., 3:]
    sw, sv = skew(w), skew(v)
    z = jnp.zeros_like(sw)
    return jnp.concatenate(
        [jnp.concatenate([sw, z], -1), jnp.concatenate([sv, sw], -1)], -2
    )


def spatial_inertia(mass, com, inertia_com):
    """Body spatial inertia at the body origin, twist order (ω, ν). (…, 6, 6).

    ``mass`` (…,), ``com`` (…, 3) in body coordinates, ``inertia_com`` (…, 3, 3)
    about the centre of mass in body axes, so that ``T = ½ φᵀ M φ``.
    """
    c = skew(com)
    m = mass[..., None, None]
    eye = jnp.eye(3, dtype=com.dtype)
    top = jnp.concatenate([inertia_com + m * mm(jnp.swapaxes(c, -1, -2), c), m * c], -1)
    bot = jnp.concatenate([-m * c, m * eye], -1)
    return jnp.concatenate([top, bot], -2)


def point_velocity(r, x, phi):
    """World velocity ``R Γ(x) φ = R (ν + ω × x)`` of body-fixed point ``x``."""
    w, v = phi[..., :3], phi[..., 3:]
    return matvec(r, v + jnp.cross(w, x))


def point_bias_acceleration(r, x, phi, phid):
    """World acceleration of body-fixed point ``x`` given twist ``φ`` and its rate.

    ``d/dt (R Γ(x) φ) = R ([ω] Γ(x) φ + Γ(x) φ̇)`` using ``Ṙ = R [ω]``.
    """
    w, v = phi[..., :3], phi[..., 3:]
    wd, vd = phid[..., :3], phid[..., 3:]
    return matvec(r, jnp.cross(w, v + jnp.cross(w, x)) + vd + jnp.cross(wd, x))
