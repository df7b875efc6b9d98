"""Type II musculotendons: mass points sliding through path points (METHOD §5.2, supplement §1.1).

A path is a polyline origin → n path points → insertion, each point fixed on
some body. Muscle material slides through the path points under the
equal-strain assumption (Eulerian-on-Lagrangian strands): every path point
carries an Eulerian material coordinate ``s_i``; the origin has ``s = 0`` and
the insertion ``s = S``. We use **S = 1** (material coordinates are fractions
of the muscle's material; every quantity of the chain is independent of S),
so a mass point's material coordinate is its fraction ``α_k`` itself and the
model stores nothing but ``mp_alpha``. Equal strain makes ``s_i`` the
cumulative arc-length fraction of the current polyline, so ``s`` is computed
from the path points at run time; its velocity ``ṡ = J_sx ẋ`` and rate come
from the supplement's tridiagonal system (eqs. 6–10).

Shapes: nm muscles, P path points per muscle padded with a mask (valid
points first: origin, path points, insertion; callers pass the run-time mask
of :func:`musculax.paths.path_points`, where inactive conditional points have
been moved behind the active ones and so are padding), K mass points, nq
coordinates.
Internally all quantities are padded to P (segments to P−1, interior rows of
the tridiagonal system to P−2); padded rows are the identity with zero right
side, so they give ``ṡ = 0`` and never a NaN.

**Zero-length segments (documented fallback).** Segment lengths are softened,
``l = sqrt(|Δx|² + ε²)`` with ``ε = SEGMENT_EPS = 1e-9 m``, everywhere in this
module (positions, Jacobians, rates and the closed form alike, so they stay
exactly consistent and the dynamics stay Lagrangian). A segment that
collapses at run time then has length ε, direction ``Δx/l → 0`` and a
nonsingular ``L``: results are finite and continuous. The relative change
of an arc-length fraction is ``≈ ε²/(2 l²)`` (5e-15 for a 1 cm segment).

**Velocity at a path point.** Positions are continuous when a mass point
crosses a path point. Its velocity is not in general: the material turns the
corner, so ``ẋ_k`` jumps by ``ṡ_i (F_i − F_{i−1})`` (eq. 18 evaluated on
either side; ``F = Δx/Δs``), zero only if the path is straight there or the
material does not slide. This is a property of the model, not of the code
(the closed form, METHOD §5.2, has the same jump).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from jax.lax.linalg import tridiagonal_solve

from .points import PointSet

SEGMENT_EPS = 1e-9  # m, softening of segment lengths (see module docstring)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Segments:
    """Segment quantities of all muscles (supplement eqs. 3–5), shapes (nm, P−1[, 3]).

    ``d`` Δx_j (m); ``l`` softened lengths (m, 1 on padded segments); ``u``
    Δx̄_j = Δx_j / l_j (0 on padded segments); ``s`` (nm, P) Eulerian
    coordinates (fractions, 1 past the insertion); ``ds`` Δs_j (1 on padded
    segments); ``valid`` (nm, P−1) real segments; ``act`` (nm, P−2) interior
    rows that are real path points.
    """

    d: jax.Array
    l: jax.Array
    u: jax.Array
    s: jax.Array
    ds: jax.Array
    valid: jax.Array
    act: jax.Array


def segments(x, mask, eps=SEGMENT_EPS) -> Segments:
    """Segment vectors, lengths, directions (eqs. 3–5) and the equal-strain ``s`` of path points ``x`` (nm, P, 3)."""
    d = x[:, 1:] - x[:, :-1]  # eq. 3
    valid = mask[:, 1:]
    # eq. 4, softened; padded segments get length 1 so nothing divides by 0 (also in gradients)
    l = jnp.sqrt(jnp.where(valid, jnp.sum(d * d, -1) + eps * eps, 1.0))
    u = jnp.where(valid[..., None], d / l[..., None], 0.0)  # eq. 5
    lv = jnp.where(valid, l, 0.0)
    c = jnp.concatenate([jnp.zeros_like(lv[:, :1]), jnp.cumsum(lv, -1)], -1)
    # equal strain: s_i = S c_i / c_total with S = 1 (METHOD §5.2)
    s = c / c[:, -1:]
    ds = jnp.where(valid, s[:, 1:] - s[:, :-1], 1.0)  # eq. 3
    return Segments(d, l, u, s, ds, valid, mask[:, 2:])


# ------------------------------------------------- the tridiagonal system
def _L_bands(seg: Segments):
    """Bands (sub, diag, super), each (nm, P−2), of L (eq. 6); padded rows are the identity."""
    act = seg.act
    l0, l1 = seg.l[:, :-1], seg.l[:, 1:]  # l_{r−1}, l_r for interior row r
    diag = jnp.where(act, l0 + l1, 1.0)
    sub = jnp.where(act, -l1, 0.0).at[:, 0].set(0.0)  # ṡ_0 is fixed: no column
    nxt = jnp.concatenate([act[:, 1:], jnp.zeros_like(act[:, :1])], -1)  # row r+1 is a real unknown
    sup = jnp.where(act & nxt, -l0, 0.0)
    return sub, diag, sup


def _L_apply(seg: Segments, ld, w):
    """``L̇ w`` (eq. 10) for interior vectors ``w`` (nm, P−2, c), L̇ from ``l̇`` = ``ld`` (nm, P−1) (eq. 13)."""
    act = seg.act[..., None]
    a0, a1 = ld[:, :-1, None], ld[:, 1:, None]
    z = jnp.zeros_like(w[:, :1])
    wm = jnp.concatenate([z, w[:, :-1]], 1)  # w_{r−1} (ṡ_0 = 0)
    wp = jnp.concatenate([w[:, 1:], z], 1)  # w_{r+1}; padded rows hold 0
    return jnp.where(act, (a0 + a1) * w - a1 * wm - a0 * wp, 0.0)


def _dS_apply(seg: Segments, ds, y):
    """``ΔS y`` (eq. 7): row r is ``−Δs_r y_{r−1} + Δs_{r−1} y_r`` for segment vectors ``y`` (nm, P−1, c)."""
    return jnp.where(seg.act[..., None], -ds[:, 1:, None] * y[:, :-1] + ds[:, :-1, None] * y[:, 1:], 0.0)


def _dX_apply(seg: Segments, u, Z):
    """``ΔX̄ Z`` (eq. 8) with directions ``u`` (nm, P−1, 3) for point columns ``Z`` (nm, P, 3, c) → (nm, P−1, c)."""
    return jnp.einsum("msi,msic->msc", u, Z[:, 1:] - Z[:, :-1])


#: systems up to this many interior points are solved by an unrolled Thomas sweep (elementwise operations:
#: no library call, so a loop holding it, simulate's step, can run as one compiled function on XLA:CPU);
#: longer ones by LAPACK's ``gtsv``
SMALL_TRIDIAGONAL = 16


def _thomas(sub, diag, sup, rhs):
    """Tridiagonal solve without pivoting, bands (nm, n), rhs (nm, n, c). L is diagonally dominant (each row's
    off-diagonals sum to at most its diagonal, strictly in the first and last rows), so no pivot vanishes."""
    n = diag.shape[-1]
    cp, dp = [None] * n, [None] * n
    cp[0] = sup[:, 0] / diag[:, 0]
    dp[0] = rhs[:, 0] / diag[:, 0, None]
    for i in range(1, n):
        m = diag[:, i] - sub[:, i] * cp[i - 1]
        cp[i] = sup[:, i] / m
        dp[i] = (rhs[:, i] - sub[:, i, None] * dp[i - 1]) / m[:, None]
    x = [None] * n
    x[n - 1] = dp[n - 1]
    for i in range(n - 2, -1, -1):
        x[i] = dp[i] - cp[i][:, None] * x[i + 1]
    return jnp.stack(x, 1)


def _solve(seg: Segments, bands, rhs):
    """``L⁻¹ rhs`` for rhs (nm, P−2, c) as a batched tridiagonal solve (never an inverse)."""
    if 0 < rhs.shape[1] <= SMALL_TRIDIAGONAL:
        return _thomas(*bands, rhs)
    return tridiagonal_solve(*bands, rhs)


def _pad_points(w):
    """Interior rows (nm, P−2, …) → all points (nm, P, …): origin and last point get 0."""
    z = jnp.zeros_like(w[:, :1])
    return jnp.concatenate([z, w, z], 1)


def _rates(seg: Segments, xd):
    """``Δẋ`` (eq. 11), ``l̇`` (eq. 13) and ``Δx̄̇`` (eq. 14) from point velocities ``xd`` (nm, P, 3)."""
    dd = jnp.where(seg.valid[..., None], xd[:, 1:] - xd[:, :-1], 0.0)  # eq. 11
    ld = jnp.sum(seg.u * dd, -1)  # eq. 13
    ud = (dd - seg.u * ld[..., None]) / seg.l[..., None]  # eq. 14
    return dd, ld, ud


def eulerian_jacobian(x, mask, Z=None):
    """``J_sx Z = −L⁻¹ ΔS ΔX̄ Z`` (eq. 9), rows for all P points (0 for origin, insertion, padding).

    ``x`` (nm, P, 3) path points; ``Z`` (nm, P, 3, c) columns (default: the
    identity, giving J_sx itself as (nm, P, P, 3)). Returns (nm, P, c).
    """
    seg = segments(x, mask)
    nm, P = mask.shape
    eye = Z is None
    if eye:
        Z = jnp.broadcast_to(jnp.eye(3 * P, dtype=x.dtype).reshape(P, 3, 3 * P), (nm, P, 3, 3 * P))
    J = _pad_points(_solve(seg, _L_bands(seg), -_dS_apply(seg, seg.ds, _dX_apply(seg, seg.u, Z))))
    return J.reshape(nm, P, P, 3) if eye else J


def eulerian_jacobian_rate(x, xd, mask, Z=None):
    """``J̇_sx Z = −L⁻¹ (L̇ J_sx + ΔṠ ΔX̄ + ΔS ΔẊ̄) Z`` (eq. 10) along point velocities ``xd`` (nm, P, 3).

    Same shapes as :func:`eulerian_jacobian`.
    """
    seg = segments(x, mask)
    nm, P = mask.shape
    eye = Z is None
    if eye:
        Z = jnp.broadcast_to(jnp.eye(3 * P, dtype=x.dtype).reshape(P, 3, 3 * P), (nm, P, 3, 3 * P))
    bands = _L_bands(seg)
    dd, ld, ud = _rates(seg, xd)
    # first solve: J_sx [Z | ẋ]
    cols = jnp.concatenate([Z, xd[..., None]], -1)
    js = _solve(seg, bands, -_dS_apply(seg, seg.ds, _dX_apply(seg, seg.u, cols)))
    JsZ, sd = js[..., :-1], _pad_points(js[..., -1])
    dsd = jnp.where(seg.valid, sd[:, 1:] - sd[:, :-1], 0.0)  # eq. 12
    rhs = _L_apply(seg, ld, JsZ) + _dS_apply(seg, dsd, _dX_apply(seg, seg.u, Z)) + _dS_apply(seg, seg.ds, _dX_apply(seg, ud, Z))
    J = _pad_points(_solve(seg, bands, -rhs))
    return J.reshape(nm, P, P, 3) if eye else J


# --------------------------------------------------- mass points, analytic
def _locate(seg: Segments, alpha):
    """Segment index (nm, K) of each mass point: the j with ``s_j ≤ α < s_{j+1}`` (supplement §1.1.2)."""
    inner = seg.s[:, 1:-1]  # interior points' s (nm, P−2)
    return jnp.sum(seg.act[:, None, :] & (inner[:, None, :] <= alpha[..., None]), -1)


def _take(a, j):
    """``a[m, j[m, k]]`` for a (nm, P, …) and j (nm, K)."""
    idx = j.reshape(j.shape + (1,) * (a.ndim - 2))
    return jnp.take_along_axis(a, idx, axis=1, mode="promise_in_bounds")  # j ≤ P−2 by construction: no fill masks


def viapoint_mass_points(mask, alpha, pts, xd=None, jacobian=True):
    """Mass-point kinematics by the supplement's analytic chain (eqs. 1–21).

    ``mask`` (nm, P) path mask; ``alpha`` (nm, K) material fractions;
    ``pts`` the path points' PointSet (x, J_xq, J̇_xq q̇), (nm, P, …);
    ``xd`` (nm, P, 3) their world velocities. Returns a PointSet (nm, K):
    ``x_k``, ``J_kq`` (nm, K, 3, nq), ``J̇_kq q̇`` (nm, K, 3). Without ``xd`` (the position
    stage) only ``x_k`` and ``J_kq``: one tridiagonal solve, for J_sq; with it, the rate terms
    come from the same system. ``jacobian=False`` (with ``xd``, the velocity stage) leaves
    ``J_kq`` out (``None``).
    """
    seg = segments(pts.x, mask)
    bands = _L_bands(seg)
    vel = xd is not None
    nq = pts.jac.shape[-1] if jacobian else 0
    # eq. 9 applied to [J_xq | ẋ | J̇_xq q̇]: J_sq, ṡ and J_sx J̇_xq q̇ in one tridiagonal solve
    cols = [pts.jac] if jacobian else []
    if vel:
        cols += [xd[..., None], pts.bias[..., None]]
    js = _pad_points(_solve(seg, bands, -_dS_apply(seg, seg.ds, _dX_apply(seg, seg.u, jnp.concatenate(cols, -1)))))

    j = _locate(seg, alpha)
    j1 = j + 1
    x0, x1 = _take(pts.x, j), _take(pts.x, j1)
    s0, s1 = _take(seg.s, j), _take(seg.s, j1)

    Ds = s1 - s0
    beta = (alpha - s0) / Ds  # eq. 15
    F = (x1 - x0) / Ds[..., None]  # eq. 19
    w0, w1 = (1 - beta)[..., None], beta[..., None]
    x = w0 * x0 + w1 * x1  # eq. 16
    jac = None
    if jacobian:
        J0, J1 = _take(pts.jac, j), _take(pts.jac, j1)
        Js = js[..., :nq]
        Js0, Js1 = _take(Js, j), _take(Js, j1)
        # J_αz = ((1−β)I, βI, −(1−β)F, −βF) (eq. 20) times J_zq = (J_xq; J_sq) (eq. 2)
        jac = w0[..., None] * J0 + w1[..., None] * J1 - F[..., None] * ((1 - beta)[..., None] * Js0 + beta[..., None] * Js1)[..., None, :]
    if not vel:
        return PointSet(x, jac)

    sd, sb1 = js[..., nq], js[..., nq + 1]
    dd, ld, ud = _rates(seg, xd)
    dsd = jnp.where(seg.valid, sd[:, 1:] - sd[:, :-1], 0.0)  # eq. 12
    # eq. 10 applied to ẋ (ΔX̄ ẋ = l̇, ΔẊ̄ ẋ = Δx̄̇ · Δẋ): J̇_sx ẋ
    rhs = _L_apply(seg, ld, sd[:, 1:-1, None]) + _dS_apply(seg, dsd, ld[..., None]) + _dS_apply(seg, seg.ds, jnp.sum(ud * dd, -1)[..., None])
    sb = sb1 + _pad_points(_solve(seg, bands, -rhs)[..., 0])  # s̈ at q̈ = 0: J_sx J̇_xq q̇ + J̇_sx ẋ (eq. 2)
    v0, v1 = _take(xd, j), _take(xd, j1)
    b0, b1 = _take(pts.bias, j), _take(pts.bias, j1)
    sd0, sd1 = _take(sd, j), _take(sd, j1)
    sb0, sb1 = _take(sb, j), _take(sb, j1)
    bd = -((1 - beta) * sd0 + beta * sd1) / Ds  # β̇, eq. 17
    # Ḟ = (Δẋ − F Δṡ)/Δs, the derivative of eq. 19. Eq. 21 as printed, −(Δẋ + F Δṡ)/Δs,
    # has the wrong sign on Δẋ; the autodiff test of J̇_kq q̇ catches that.
    Fd = ((v1 - v0) - F * (sd1 - sd0)[..., None]) / Ds[..., None]
    # J̇_αz = (−β̇I, β̇I, β̇F − (1−β)Ḟ, −β̇F − βḞ) applied to ż = (ẋ_0, ẋ_1, ṡ_0, ṡ_1)
    bdv = bd[..., None]
    jdz = bdv * (v1 - v0) + (bdv * F - w0 * Fd) * sd0[..., None] + (-bdv * F - w1 * Fd) * sd1[..., None]
    # J_αz times the z bias (J̇_zq q̇ = (J̇_xq q̇; s̈ bias), eq. 2)
    jz = w0 * b0 + w1 * b1 - F * ((1 - beta) * sb0 + beta * sb1)[..., None]
    return PointSet(x, jac, jdz + jz)


# ------------------------------------------------ closed form (METHOD §5.2)
def closed_form_points(mask, alpha, x):
    """Mass points at arc-length fraction ``alpha`` (nm, K) of the polylines ``x`` (nm, P, 3) → (nm, K, 3).

    The equal-strain closed form (METHOD §5.2), using the same softened
    segment lengths as the analytic chain.
    """
    seg = segments(x, mask)
    j = _locate(seg, alpha)
    s0, s1 = _take(seg.s, j), _take(seg.s, j + 1)
    beta = ((alpha - s0) / (s1 - s0))[..., None]
    return (1 - beta) * _take(x, j) + beta * _take(x, j + 1)


def autodiff_mass_points(mask, alpha, pts, xd=None, jacobian=True):
    """Mass-point kinematics by forward-mode autodiff of :func:`closed_form_points`.

    ``J_kq = ∂x_k/∂x · J_xq`` and ``J̇_kq q̇ = ∂x_k/∂x · J̇_xq q̇ + ∂²x_k/∂x²[ẋ, ẋ]``.
    Same arguments and result as :func:`viapoint_mass_points`.
    """
    f = lambda y: closed_form_points(mask, alpha, y)  # noqa: E731
    x, lin = jax.linearize(f, pts.x)
    jac = jax.vmap(lin, in_axes=-1, out_axes=-1)(pts.jac) if jacobian else None
    if xd is None:
        return PointSet(x, jac)
    vel = lambda y: jax.jvp(f, (y,), (xd,))[1]  # noqa: E731
    curv = jax.jvp(vel, (pts.x,), (xd,))[1]
    return PointSet(x, jac, lin(pts.bias) + curv)
