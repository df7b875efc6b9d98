"""Wrapping over an ellipsoid: OpenSim 4.6's WrapEllipsoid construction, reimplemented in JAX.

Coordinates are the ellipsoid's own frame (metres): centre at the origin,
semi-axes ``a = (a0, a1, a2)`` along x, y, z. A path runs origin ``o`` →
tangent point ``t1`` → surface arc → ``t2`` → insertion ``i``, or is the
straight segment when it does not wrap.

**Method** (OpenSim WrapEllipsoid::wrapLine, "hybrid" method, reimplemented from
its published algorithm; our code). OpenSim does not compute a geodesic: it
picks a *wrapping plane* through ``o``, ``i`` and a surface point ``c1`` and
wraps in that plane's elliptical cross-section.

1. Work in units scaled by ``f = 3 / (a0 + a1 + a2)``.
2. Decision: no wrap if an end is inside (``Σ(p/a)² − 1 < −1e-4``), if the two
   ends are seen from the centre in (nearly) the same direction
   (``û_o·û_i > 1 − 1e-4``), or unless the *segment* ``o → i`` enters the
   ellipsoid (both roots of the ray/quadric equation in (0, 1)). The quadrant
   never changes the decision (unlike WrapCylinder), only the side.
3. ``c1``: "Frans" technique — on the segment's chord ``r1 → r2`` inside the
   ellipsoid, take the point where the coordinate along the axis most parallel
   to ``o − i`` vanishes and its closest point on that axis' elliptical
   cross-section; "fan" technique — the mean direction from 298 chord samples
   to their closest surface points (Eberly's point-to-ellipsoid Newton
   iteration, same start and 64 steps as OpenSim); the two are blended by the
   direction cosine ``μ`` (pure fan for ``μ ≤ 0.7073``, pure Frans for ``μ ≥ 0.9``,
   Frans faded out near the chord ends); where Frans' point alone decides, the fan
   is not computed.
4. Quadrant: if ``c1`` is on the inactive side its coordinate is mirrored,
   pulled toward the symmetry plane by the fan weight and re-projected.
5. Tangent points: OpenSim solves "on the ellipsoid, in the plane, tangent
   from p" with a Levenberg–Marquardt loop started at ``c1`` (stopping at a
   squared residual of 1e-8). We solve the same conditions **in closed form**:
   the map ``x → x/a`` turns the ellipsoid into the unit sphere, the plane
   section into a circle, and preserves tangency, so each tangent point is the
   planar circle tangent (the one on ``c1``'s side of the line ``o i``). An end
   within ``|Σ(p/a)² − 1| < 1e-4`` of the surface is its own tangent point.
6. Arc: OpenSim's polyline, *not* the exact curve: rays from ``a0`` (the plane's
   intersection with the coordinate axis most parallel to its normal) at
   ``N = ⌊|t1 − t2| / 1 mm⌋`` (≤ 499) equal angle steps through the angle
   ``φ0 = ∠(t1 − a0, t2 − a0) ≤ π`` hit the surface; the arc length is the
   polyline's length (the chord if ``|t1 − t2| < 1 mm``). With a quadrant, if the
   first or last polyline segment turns back toward its end point the arc goes
   the other way round (``2π − φ0``).

Consequences: the length is piecewise smooth; it jumps by ≲1e-7 m where ``N``
changes (the polyline is ~1e-4 relative shorter than the exact elliptical arc,
as in OpenSim). Our tangent points are exact where OpenSim's stop at its
tolerance, so lengths agree to ~5e-8 relative (median; max 6e-5 m where the plane is ill-conditioned; see
``tests/test_wrapping_ellipsoid.py`` and ``docs/experiments/wrap_ellipsoid.md``).

Not reproduced (measure-zero in practice): Eberly's special branches for query
points within 2e-13 of a coordinate plane (except the one OpenSim always hits
after a fan-weight-1 quadrant flip, which we do reproduce), the LM loop's
non-convergence, a plane that misses the ``a0`` axis inside the ellipsoid.

**Degenerate inputs** (finite values and gradients, never NaN): coincident
points, points inside or on the surface, collinear-with-centre ends and
non-positive dimensions give the straight segment; every wrapped-branch formula
runs on sanitised inputs (double-``where``), as in :mod:`.geometry`.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .geometry import QUADRANTS, _safe_norm, _safe_sqrt, _safe_unit
from .loops import batch_all

TWO_PI = 2.0 * jnp.pi
MU_BLEND_MIN = 0.7073          # OpenSim: pure fan below this direction cosine
MU_BLEND_MAX = 0.9             # OpenSim: pure Frans above
SV_BOUNDARY_BLEND = 0.3        # OpenSim: Frans fade-out width at the chord ends
NUM_FAN_SAMPLES = 300          # OpenSim: fan samples k/300, k = 1..298
SEG_LENGTH = 0.001             # OpenSim: desired arc segment length, m
MAX_SEGMENTS = 499             # OpenSim: cap on arc segments
_NEWTON = 64                   # Eberly's iteration count, as OpenSim
_F_TOL = 1e-9                  # OpenSim's stop on |f| (scaled units)
_TINY = 1e-30


class EllipsoidPath(NamedTuple):
    """A wrapped (or straight) path in ellipsoid coordinates (no batch dims; vmap for batches).

    The surface arc is the polyline ``arc_pts[0] → … → arc_pts[M]`` (``M`` = ``max_segments``;
    points past OpenSim's ``N`` repeat ``t2``), ``arc_cum`` its cumulative length.
    """

    origin: jax.Array      # (3,) m
    insertion: jax.Array   # (3,) m
    wrapped: jax.Array     # () bool
    t1: jax.Array          # (3,) first tangent point (origin when not wrapped), m
    t2: jax.Array          # (3,) second tangent point (insertion when not wrapped), m
    l1: jax.Array          # () straight length origin → t1, m (whole length when not wrapped)
    arc: jax.Array         # () arc length on the surface, m (0 when not wrapped)
    l2: jax.Array          # () straight length t2 → insertion, m
    length: jax.Array      # () total length, m
    c1: jax.Array          # (3,) OpenSim's plane point on the surface, m
    normal: jax.Array      # (3,) unit normal of the wrapping plane
    far_side: jax.Array    # () bool, arc goes the long way round (quadrant rule)
    n_segments: jax.Array  # () int, OpenSim's N (0: arc is the chord)
    arc_pts: jax.Array     # (M + 1, 3) polyline points, m
    arc_cum: jax.Array     # (M + 1,) cumulative polyline length, m


# ------------------------------------------------------------ closest points
def _sdiv(num, den):
    ok = jnp.abs(den) > _TINY
    return jnp.where(ok, num / jnp.where(ok, den, 1.0), 0.0)


def _eberly_f(t, a2, k):
    """Eberly's closest-point function and its t-derivative, ``(f, f')`` (scaled units).

    ``a2`` (n,) squared semi-axes, ``k`` (n,) = ``a2 p²`` of the query point p; n = 2 (an ellipse) or 3.
    ``f(t) = Π (t + a2_j)² − Σ_j k_j Π_{l≠j} (t + a2_l)²`` vanishes at the closest point's ``t``
    (``x_j = a2_j p_j / (t + a2_j)``). Written as OpenSim's own terms, in the same order.
    """
    if a2.shape[-1] == 3:
        P, Q, R = t + a2[0], t + a2[1], t + a2[2]
        f = (P * Q * R) ** 2 - k[0] * (Q * R) ** 2 - k[1] * (P * R) ** 2 - k[2] * (P * Q) ** 2
        fp = 2.0 * (P * Q * R * (Q * R + P * R + P * Q) - k[0] * Q * R * (Q + R) - k[1] * P * R * (P + R)
                    - k[2] * P * Q * (P + Q))
    else:
        P, Q = t + a2[0], t + a2[1]
        f = P * P * Q * Q - k[0] * Q * Q - k[1] * P * P
        fp = 2.0 * (P * Q * (P + Q) - k[0] * Q - k[1] * P)
    return f, fp


def _newton_body(c, a2, k):
    """One step of :func:`_eberly_root`'s loop: carry ``(t, converged, step, go)``."""
    t, conv, n, _ = c
    f, fp = _eberly_f(t, a2, k)
    dt = _sdiv(f, fp)
    conv = conv | ((jnp.abs(f) < _F_TOL) & (n < _NEWTON))        # OpenSim's stop
    go = ~((conv | (n >= _NEWTON)) & (jnp.abs(dt) <= 1e-15 * jnp.maximum(jnp.abs(t), 1.0)))
    return jnp.where(go, t - dt, t), conv, n + 1, go


def _newton_init(t0):
    return t0, jnp.zeros(jnp.shape(t0), bool), jnp.zeros((), jnp.int32), jnp.ones(jnp.shape(t0), bool)


@jax.custom_jvp
def _eberly_root(a2, k, t0):
    """Root ``t`` of :func:`_eberly_f` by Newton from ``t0``: ``(t, converged)``.

    ``converged`` is OpenSim's flag: |f| < 1e-9 within 64 steps from OpenSim's start. Where OpenSim stops,
    Newton goes on to the root itself (to |Δt| ≤ 1e-15 max(|t|, 1); usually 1–2 more steps), so that the
    implicit-function derivative below is the exact derivative of the returned value; stopped where
    OpenSim stops, the iterate can be far from the root where f has a near-double root (points inside, near
    the evolute), and there the root's derivative is not the stopped iterate's (up to 0.2 off in a path's
    Jacobian; the values differ by ≲ 3e-7 m, see tests/test_wrapping_iterations.py). A ``while_loop``
    runs only the steps needed (under ``vmap``: until every element is done); the implicit-function rule
    hides it from autodiff: ``ṫ = −(∂f/∂a2·ȧ2 + ∂f/∂k·k̇) / f'(t)``, one division at the root.
    """
    c = jax.lax.while_loop(lambda c: c[3] & (c[2] < 2 * _NEWTON), lambda c: _newton_body(c, a2, k),
                           _newton_init(t0))
    return c[0], c[1]


@_eberly_root.defjvp
def _eberly_root_jvp(primals, tangents):
    a2, k, t0 = primals
    da2, dk, _ = tangents                      # the root does not depend on the start
    t, done = _eberly_root(a2, k, t0)          # the custom function itself: every order stays differentiable
    f_dot = jax.jvp(lambda a, b: _eberly_f(t, a, b)[0], (a2, k), (da2, dk))[1]
    return (t, done), (-_sdiv(f_dot, _eberly_f(t, a2, k)[1]), np.zeros(np.shape(done), jax.dtypes.float0))


def _eberly_root_fixed(a2, k, t0, polish=True):
    """References for the tests, differentiated through their iterations: :func:`_eberly_root`'s loop as a
    fixed count of steps (``polish``; same values), or the previous implementation's 64 steps stopped
    where OpenSim stops (``polish=False``)."""
    if polish:
        c = jax.lax.fori_loop(0, 2 * _NEWTON, lambda _, c: _newton_body(c, a2, k), _newton_init(t0))
        return c[0], c[1]

    def step(_, c):
        t, done = c
        f, fp = _eberly_f(t, a2, k)
        done = done | (jnp.abs(f) < _F_TOL)
        return jnp.where(done, t, t - _sdiv(f, fp)), done

    return jax.lax.fori_loop(0, _NEWTON, step, (t0, jnp.zeros(jnp.shape(t0), bool)))


def _closest_ellipse(a, b, u, v):
    """Eberly's closest point on the ellipse (x/a)² + (y/b)² = 1 to (u, v), OpenSim's start and stop (|f| < 1e-9).

    Returns (x, y). The near-axis special branches (|u| or |v| ≤ 2e-13) are not reproduced.
    """
    a2, b2 = a * a, b * b
    a2u2, b2v2 = a2 * u * u, b2 * v * v
    outside = (u / a) ** 2 + (v / b) ** 2 >= 1.0
    t0 = jnp.where(outside, jnp.maximum(a, b) * _safe_sqrt(u * u + v * v), 0.0)
    t, _ = _eberly_root(jnp.stack([a2, b2]), jnp.stack([a2u2, b2v2]), t0)
    return _sdiv(a2 * u, t + a2), _sdiv(b2 * v, t + b2)


def _closest_ellipsoid(A, p):
    """Eberly's closest point (3,) on the ellipsoid with semi-axes A (3,) to p (3,), as OpenSim (general case).

    Returns (point, converged). Newton stops where OpenSim does (|f| < 1e-9): for points deep inside, near the
    evolute, f has a near-double root and the stopping point, not the root, is OpenSim's answer (up to 1e-5 off).
    """
    a2 = A * A
    k = a2 * p * p
    outside = jnp.sum((p / A) ** 2) >= 1.0
    t0 = jnp.where(outside, jnp.max(A) * _safe_norm(p), 0.0)
    t, done = _eberly_root(a2, k, t0)
    return _sdiv(a2 * p, t + a2), done


_PLANE_AXES = np.array([[1, 2], [2, 0], [0, 1]])   # OpenSim's in-plane axis order per special axis


def _closest_in_plane(A, p, axis):
    """OpenSim's special case: keep coordinate ``axis`` of p, closest point on the cross-section ellipse."""
    j, k = jnp.asarray(_PLANE_AXES)[axis]
    x, y = _closest_ellipse(A[j], A[k], p[j], p[k])
    return p.at[j].set(x).at[k].set(y)


# ----------------------------------------------------------- wrapping plane
def _plane_point(A, r1, r2, p1p2):
    """OpenSim's hybrid c1 (Frans / fan blend). Returns (c1, fan_weight, mu) in scaled units.

    ``fan_weight`` is −inf when only Frans' point was used (OpenSim's sentinel).
    """
    r12 = r2 - r1
    mu = jnp.abs(_safe_unit(p1p2, jnp.array([1.0, 0.0, 0.0])))
    best = jnp.argmax(mu)                                  # first wins ties, as OpenSim's strict '>'
    t_b = _sdiv(-r1[best], r12[best])
    sv_b = r1 + t_b * r12
    c_frans = _closest_in_plane(A, sv_b, best)
    mu_b = mu[best]
    # fade Frans out when its point is near or beyond the chord ends
    s = jnp.where((t_b < 0.0) | (t_b > 1.0), 0.0,
                  jnp.where(t_b < SV_BOUNDARY_BLEND, t_b / SV_BOUNDARY_BLEND,
                            jnp.where(t_b > 1.0 - SV_BOUNDARY_BLEND, (1.0 - t_b) / SV_BOUNDARY_BLEND, 1.0)))
    mu_b = jnp.where((mu_b > MU_BLEND_MIN) & (s < 1.0), MU_BLEND_MIN + s * (mu_b - MU_BLEND_MIN), mu_b)
    frans_only = mu_b >= MU_BLEND_MAX
    w = (mu_b - MU_BLEND_MIN) / (MU_BLEND_MAX - MU_BLEND_MIN)

    def with_fan(_):
        c_fan = _fan_point(A, r1, r12)
        c_blend = _closest_ellipsoid(A, w * c_frans + (1.0 - w) * c_fan)[0]
        fan_only = mu_b <= MU_BLEND_MIN
        c1 = jnp.where(fan_only, c_fan, jnp.where(frans_only, c_frans, c_blend))
        return c1, jnp.where(fan_only, 1.0, jnp.where(frans_only, -jnp.inf, 1.0 - w))

    # The fan (298 Newton solves) is ~40 % of a one-ellipsoid path; where Frans' point alone decides (μ ≥ 0.9) it is
    # skipped: a real branch on one state, under vmap only when every element of the batch is Frans-only
    # (loops.batch_all). Both branches give the same c1 and derivative there (the where above picks c_frans).
    return jax.lax.cond(batch_all(jax.lax.stop_gradient(frans_only)),
                        lambda _: (c_frans, jnp.full((), -jnp.inf, c_frans.dtype)), with_fan, None)


def _fan_point(A, r1, r12):
    """OpenSim's fan point: the closest surface point to the chord midpoint moved along the mean direction from
    298 chord samples to their closest surface points (scaled units)."""
    tt = jnp.arange(1, NUM_FAN_SAMPLES - 1, dtype=jnp.float64) / NUM_FAN_SAMPLES
    sv = r1[None, :] + tt[:, None] * r12[None, :]
    cs, conv = jax.vmap(_closest_ellipsoid, (None, 0))(A, sv)
    # OpenSim leaves its output untouched when Newton does not converge: the previous sample's point is reused
    # (the first sample's "previous" is Frans' point for axis x): a forward fill, index of the last converged one
    c_prev0 = _closest_in_plane(A, r1 + _sdiv(-r1[0], r12[0]) * r12, 0)
    last = jax.lax.cummax(jnp.where(conv, jnp.arange(conv.shape[0]), -1))
    cs = jnp.where((last >= 0)[:, None], cs[jnp.maximum(last, 0)], c_prev0)
    blades = jax.vmap(lambda d: _safe_unit(d, jnp.zeros(3)))(cs - sv)
    v = _safe_unit(jnp.sum(blades, 0), jnp.array([1.0, 0.0, 0.0]))
    return _closest_ellipsoid(A, r1 + 0.5 * r12 + v)[0]


def _flip_to_quadrant(A, c1, fw, axis, sign):
    """OpenSim's quadrant rule for c1: mirror onto the active side, pull toward the plane by fw, re-project.

    Returns (c1 for the plane, start point of the tangent iterations).
    """
    flip = jnp.where(c1[axis] >= 0.0, 1.0, -1.0) != sign
    c = c1.at[axis].set(-c1[axis])
    fwc = jnp.minimum(fw, 1.0)
    # fw = −inf (Frans only) leaves c unpulled; the pull is then computed with 0 (double where: a −inf
    # factor in the unused branch would turn reverse-mode cotangents into NaN)
    pulled = c.at[axis].set(c[axis] + jnp.where(fwc > 0.0, fwc, 0.0) * (0.0 - c[axis]))
    # fw = 1 puts the coordinate exactly on the plane: Eberly's special (cross-section) branch
    c_blend = jnp.where(fwc == 1.0, _closest_in_plane(A, pulled, axis),
                        _closest_ellipsoid(A, jnp.where(fwc > 0.0, pulled, c))[0])
    # the tangent iterations start from the mirrored point, before the pull (OpenSim's order of assignments)
    return jnp.where(flip, jnp.where(fwc > 0.0, c_blend, c), c1), jnp.where(flip, c, c1)


# ----------------------------------------------------------- tangent points
def _tangent_point(q, ns, pe, near):
    """Tangent point (scaled-sphere coordinates) from q to the circle section of the unit sphere by the plane.

    The plane (unit normal ``ns``) contains q; of the two tangent points we take the one nearer to ``near``
    (OpenSim's LM end point, scaled). An end within 1e-4 of the surface (``|pe| < 1e-4``) is its own point.
    """
    h = jnp.sum(ns * q)
    C = h * ns
    rho2 = 1.0 - h * h
    rho = _safe_sqrt(rho2)
    d = q - C
    dd = jnp.sum(d * d)
    u = _safe_unit(d, jnp.array([1.0, 0.0, 0.0]))
    w = jnp.cross(ns, u)
    ok = dd > rho2
    cb = jnp.where(ok, rho2 / jnp.where(ok, dd, 1.0), 1.0)            # cos² of the tangent half-angle
    ca, sa = _safe_sqrt(cb), _safe_sqrt(1.0 - cb)
    tp, tm = C + rho * (ca * u + sa * w), C + rho * (ca * u - sa * w)
    pick = jnp.where(jnp.sum((tp - near) ** 2) <= jnp.sum((tm - near) ** 2), tp, tm)
    return jnp.where(jnp.abs(pe) < 1e-4, q, pick)


def _spd_solve4(H, v):
    """``H⁻¹ v`` for a symmetric positive-definite (4, 4) ``H`` by an unrolled Cholesky factorisation.

    Elementwise arithmetic only, so XLA fuses it into the LM loop's body (``jnp.linalg.solve`` is a LAPACK
    factorisation and two triangular solves per damping step). Pivots are floored at 1e-300 so that a
    singular ``H`` gives large finite steps, not NaN.
    """
    n = 4
    L = [[None] * n for _ in range(n)]
    for j in range(n):
        L[j][j] = jnp.sqrt(jnp.maximum(H[j, j] - sum(L[j][k] * L[j][k] for k in range(j)), 1e-300))
        for i in range(j + 1, n):
            L[i][j] = (H[i, j] - sum(L[i][k] * L[j][k] for k in range(j))) / L[j][j]
    y = []
    for i in range(n):
        y.append((v[i] - sum(L[i][k] * y[k] for k in range(i))) / L[i][i])
    x = [None] * n
    for i in reversed(range(n)):
        x[i] = (y[i] - sum(L[k][i] * x[k] for k in range(i + 1, n))) / L[i][i]
    return jnp.stack(x)


def _lm_tangent(pe, r0, p, A, vs, vs4):
    """OpenSim's calcTangentPoint (Levenberg–Marquardt from r0 = c1), restated; values only (no gradients).

    Used only to tell which of the two exact tangent points OpenSim's iteration ends near: started from a c1
    far from the wrap (after a quadrant flip) it can converge to the far one.
    """
    pe, r0, p, A, vs, vs4 = (jax.lax.stop_gradient(x) for x in (pe, r0, p, A, vs, vs4))
    a2 = A * A

    def res(r, d1):
        nr = 2.0 * r / a2
        ee = jnp.stack([jnp.sum(vs * r) + vs4, jnp.sum((r / A) ** 2) - 1.0, jnp.sum(nr * r) + d1, jnp.sum(nr * p) + d1])
        return jnp.sum(ee * ee), ee

    def outer(c):
        r, d1, alpha, ssq, ssqo, ee, nit = c
        J = jnp.concatenate([jnp.stack([vs, 2.0 * r / a2, 4.0 * r / a2, 2.0 * p / a2], 1),
                             jnp.array([[0.0, 0.0, 1.0, 1.0]])], 0)          # J[var, eq]
        pcos = jnp.sum(_safe_unit(p - r, jnp.zeros(3)) * _safe_unit(p, jnp.zeros(3)))
        dd = jnp.where(pcos > 0.1, 1.0 - pcos ** 100, 1.0)
        v = -J @ ee
        H = J @ J.T
        diag = jnp.diag(H)

        def damp(c2):
            r, d1, alpha, ssq, ssqo, ee, vt, k = c2
            Hd = H - jnp.diag(diag) + jnp.diag(diag * (1.0 + alpha))
            vt = dd * _spd_solve4(Hd, v) / 16.0
            r, d1 = r + vt[:3], d1 + vt[3]
            s_new, ee = res(r, d1)
            return r, d1, alpha * 4.0, s_new, ssq, ee, vt, k + 1

        r, d1, alpha, ssq, ssqo, ee, vt, _ = jax.lax.while_loop(
            lambda c2: (c2[3] >= c2[4]) & (c2[7] < 1000), damp, (r, d1, alpha, ssq, ssqo, ee, jnp.zeros(4), 0))
        alpha = alpha / 8.0

        def grow(c2):
            r, d1, fakt, ssq, ssqo, ee, k = c2
            fakt = fakt * 2.0
            r, d1 = r + vt[:3] * fakt, d1 + vt[3] * fakt
            s_new, ee = res(r, d1)
            return r, d1, fakt, s_new, ssq, ee, k + 1

        r, d1, fakt, ssq, ssqo, ee, _ = jax.lax.while_loop(
            lambda c2: (c2[3] <= c2[4]) & (c2[6] < 1000), grow, (r, d1, 0.5, ssq, ssqo, ee, 0))
        r, d1 = r - vt[:3] * fakt, d1 - vt[3] * fakt
        ssq, ee = res(r, d1)
        return r, d1, alpha, ssq, ssq, ee, nit + 1

    d10 = -jnp.sum(2.0 * r0 / a2 * r0)
    s0, e0 = res(r0, d10)
    r = jax.lax.while_loop(lambda c: (c[3] > 1e-8) & (c[6] < 50), outer, (r0, d10, 0.01, s0, s0, e0, 0))[0]
    return jnp.where(jnp.abs(pe) < 1e-4, p, r)


# ---------------------------------------------------------------- the arc
def _arc_frame(r1, r2, A, vs, vs4, factor, max_segments):
    """OpenSim's arc polyline set-up (scaled units): ray origin a0, in-plane basis (ar1, vsy), angle φ0, N.

    a0 is the plane's point on the coordinate axis most parallel to its normal; N = ⌊|r1 − r2| / 1 mm⌋ ≤ cap.
    """
    imax = jnp.argmax(jnp.abs(vs))
    mu = _sdiv(-vs4, vs[imax])
    a0 = jnp.zeros(3).at[imax].set(mu)
    ar1 = _safe_unit(r1 - a0, jnp.array([1.0, 0.0, 0.0]))
    ar2 = _safe_unit(r2 - a0, jnp.array([0.0, 1.0, 0.0]))
    cr = jnp.cross(ar1, ar2)
    phi0 = jnp.arctan2(_safe_norm(cr), jnp.sum(ar1 * ar2))           # = acos(ar1·ar2), smooth
    vsz = _safe_unit(cr, vs)
    vsy = jnp.cross(vsz, ar1)
    chord_m = _safe_norm(r1 - r2) / factor
    n = jnp.minimum(jnp.floor(chord_m / SEG_LENGTH), max_segments).astype(jnp.int32)
    return a0, ar1, vsy, phi0, n


def _arc_points(frame, r1, r2, A, far, k):
    """Polyline points at indices ``k`` (m,) of :func:`_arc_frame`'s arc: the surface hits of rays from a0 at
    equal angle steps (the long way round when ``far``); index 0 is r1, indices ≥ N are r2."""
    a0, ar1, vsy, phi0, n = frame
    nf = jnp.maximum(n, 1).astype(jnp.float64)
    dphi = jnp.where(far, -(TWO_PI - phi0), phi0) / nf
    phi = k * dphi
    ray = jnp.cos(phi)[:, None] * ar1 + jnp.sin(phi)[:, None] * vsy
    f1, f2 = ray / A, a0 / A
    aa = jnp.sum(f1 * f1, -1)
    bb = 2.0 * jnp.sum(f1 * f2, -1)
    cc = jnp.sum(f2 * f2) - 1.0
    mu3 = _sdiv(-bb + _safe_sqrt(bb * bb - 4.0 * aa * cc), 2.0 * aa)
    s = a0 + mu3[:, None] * ray
    kk = k[:, None]
    return jnp.where(kk == 0, r1, jnp.where(kk >= jnp.maximum(n, 1), r2, s))


def _arc_polyline(r1, r2, A, vs, vs4, factor, far, max_segments):
    """OpenSim's arc polyline (scaled units): rays from a0 at equal angle steps, N = ⌊chord / 1 mm⌋ segments.

    Returns (pts (M+1, 3), N). Points past N repeat r2; N = 0 gives the chord r1 → r2.
    """
    frame = _arc_frame(r1, r2, A, vs, vs4, factor, max_segments)
    return _arc_points(frame, r1, r2, A, far, jnp.arange(max_segments + 1)), frame[-1]


# ------------------------------------------------------------------ the path
_DUMMY_O = np.array([-2.0, 0.3, 0.1])   # × semi-axes: a configuration that wraps (sanitised branch)
_DUMMY_I = np.array([2.0, 0.35, 0.2])


def _decision(o, i, a_in):
    """OpenSim's wrap decision (module docstring, step 2): ``(wraps, (A, factor, p1, p2, p1e, p2e))``, scaled units.

    Closed form and cheap (no plane, no fan): the muscle path decides every candidate segment with it
    and evaluates the whole construction once, for the chosen one.
    """
    good_a = jnp.all(a_in > 0.0)
    a = jnp.where(good_a, a_in, 1.0)
    factor = 3.0 / jnp.sum(a)
    A = a * factor
    p1, p2 = o * factor, i * factor
    p1e = jnp.sum((p1 / A) ** 2) - 1.0
    p2e = jnp.sum((p2 / A) ** 2) - 1.0
    inside = (p1e < -1e-4) | (p2e < -1e-4)
    ppm = jnp.sum(_safe_unit(p1, jnp.zeros(3)) * _safe_unit(p2, jnp.zeros(3))) - 1.0
    collinear = jnp.abs(ppm) < 1e-4
    f1, f2 = (p1 - p2) / A, p2 / A
    aa, bb, cc = jnp.sum(f1 * f1), 2.0 * jnp.sum(f1 * f2), jnp.sum(f2 * f2) - 1.0
    disc = bb * bb - 4.0 * aa * cc
    sq = _safe_sqrt(disc)
    l1, l2 = _sdiv(-bb + sq, 2.0 * aa), _sdiv(-bb - sq, 2.0 * aa)
    crosses = (disc >= 0.0) & (aa > _TINY) & (l1 > 0.0) & (l1 < 1.0) & (l2 > 0.0) & (l2 < 1.0)
    return good_a & ~inside & ~collinear & crosses, (A, factor, p1, p2, p1e, p2e)


def ellipsoid_wraps(origin, insertion, dimensions):
    """Whether :func:`ellipsoid_path` wraps (() bool), without constructing the path. The quadrant never matters."""
    return _decision(jnp.asarray(origin, jnp.float64), jnp.asarray(insertion, jnp.float64),
                     jnp.asarray(dimensions, jnp.float64))[0]


def ellipsoid_path(origin, insertion, dimensions, *, quadrant="all", max_segments=MAX_SEGMENTS):
    """Path over an ellipsoid as OpenSim 4.6's WrapEllipsoid computes it (see module docstring).

    Args:
      origin, insertion: (3,) end points in the ellipsoid's frame, m.
      dimensions: (3,) semi-axes along x, y, z, m.
      quadrant: OpenSim's side constraint: "all", "x"/"+x", "-x", "y"/"+y", "-y", "z"/"+z", "-z".
      max_segments: static cap on arc segments (OpenSim: 499); lower it only if |t1 − t2| < cap × 1 mm.
    Returns:
      :class:`EllipsoidPath` (no batch dims; use ``jax.vmap``).
    """
    axis, sign = QUADRANTS[quadrant]
    return ellipsoid_path_q(origin, insertion, dimensions, axis, sign, max_segments=max_segments)


def ellipsoid_path_q(origin, insertion, dimensions, axis, sign, *, max_segments=MAX_SEGMENTS):
    """:func:`ellipsoid_path` with the quadrant as (possibly traced) ints: ``axis`` ∈ {0, 1, 2}, ``sign`` ∈ {−1, 0, 1}.

    One compiled function then serves every quadrant (vmap over ellipsoids with different quadrants).
    """
    axis = jnp.asarray(axis, jnp.int32)
    sign = jnp.asarray(sign, jnp.float64)
    o = jnp.asarray(origin, jnp.float64)
    i = jnp.asarray(insertion, jnp.float64)
    wraps, (A, factor, p1, p2, p1e, p2e) = _decision(o, i, jnp.asarray(dimensions, jnp.float64))

    # ---- wrapped branch on sanitised inputs
    p1 = jnp.where(wraps, p1, _DUMMY_O * A)
    p2 = jnp.where(wraps, p2, _DUMMY_I * A)
    p1e = jnp.where(wraps, p1e, jnp.sum(_DUMMY_O ** 2) - 1.0)
    p2e = jnp.where(wraps, p2e, jnp.sum(_DUMMY_I ** 2) - 1.0)
    p1p2 = p1 - p2
    f1, f2 = p1p2 / A, p2 / A
    aa, bb, cc = jnp.sum(f1 * f1), 2.0 * jnp.sum(f1 * f2), jnp.sum(f2 * f2) - 1.0
    sq = _safe_sqrt(bb * bb - 4.0 * aa * cc)
    r1 = p2 + (-bb + sq) / (2.0 * aa) * p1p2
    r2 = p2 + (-bb - sq) / (2.0 * aa) * p1p2
    c1, fw = _plane_point(A, r1, r2, p1p2)
    c1q, start = _flip_to_quadrant(A, c1, fw, axis, sign)
    constrained = sign != 0.0
    c1, start = jnp.where(constrained, c1q, c1), jnp.where(constrained, start, c1)
    # plane through o, i, c1; if c1 is on the line (symmetric inputs), through the line and the axis least
    # aligned with it (OpenSim's normal would be 0/0)
    e_k = jnp.eye(3)[jnp.argmin(jnp.abs(p1p2))]
    vs = _safe_unit(jnp.cross(p1p2, p1 - c1), _safe_unit(jnp.cross(p1p2, e_k), jnp.array([0.0, 0.0, 1.0])))
    vs4 = -jnp.sum(vs * c1)
    # tangent points in the sphere-scaled space (x/A), where the plane section is a circle
    q1, q2 = p1 / A, p2 / A
    ns = _safe_unit(A * vs, vs)          # the plane vs·x + vs4 = 0 in the scaled space
    # both LM runs in one (batched) loop
    near = jax.vmap(_lm_tangent, (0, None, 0, None, None, None))(jnp.stack([p1e, p2e]), start, jnp.stack([p1, p2]),
                                                                 A, vs, vs4)
    t1 = _tangent_point(q1, ns, p1e, near[0] / A) * A
    t2 = _tangent_point(q2, ns, p2e, near[1] / A) * A
    frame = _arc_frame(t1, t2, A, vs, vs4, factor, max_segments)
    n = frame[-1]
    # wrong-way test on the first and last segments of the near-side polyline (needs an interior point, N ≥ 2):
    # only its points 1 and N − 1, then the one polyline that is used
    w = _arc_points(frame, t1, t2, A, jnp.array(False), jnp.stack([1, jnp.maximum(n - 1, 0)]))
    back = (jnp.sum(_safe_unit(p1 - t1, jnp.zeros(3)) * _safe_unit(w[0] - t1, jnp.zeros(3))) > 0.0) | \
           (jnp.sum(_safe_unit(p2 - t2, jnp.zeros(3)) * _safe_unit(w[1] - t2, jnp.zeros(3))) > 0.0)
    far = constrained & (n >= 2) & back
    pts = _arc_points(frame, t1, t2, A, far, jnp.arange(max_segments + 1)) / factor
    seg = _safe_norm(pts[1:] - pts[:-1])
    cum = jnp.concatenate([jnp.zeros(1), jnp.cumsum(seg)])
    t1m, t2m = t1 / factor, t2 / factor
    d1, d2 = _safe_norm(o - t1m), _safe_norm(i - t2m)

    straight = _safe_norm(i - o)
    wsel = lambda x, y: jnp.where(wraps, x, y)  # noqa: E731
    z = jnp.zeros(())
    arc = cum[-1]
    return EllipsoidPath(origin=o, insertion=i, wrapped=wraps, t1=wsel(t1m, o), t2=wsel(t2m, i),
                         l1=wsel(d1, straight), arc=wsel(arc, z), l2=wsel(d2, z), length=wsel(d1 + arc + d2, straight),
                         c1=c1 / factor, normal=vs, far_side=far & wraps, n_segments=jnp.where(wraps, n, 0),
                         arc_pts=wsel(pts, jnp.broadcast_to(i, pts.shape)), arc_cum=wsel(cum, jnp.zeros_like(cum)))


# ------------------------------------------------------------ points on a path
def ellipsoid_point_at(path: EllipsoidPath, alpha):
    """Position (3,) at arc-length fraction ``alpha`` ∈ [0, 1] of the whole path (origin → insertion).

    Straight piece, the arc polyline, straight piece; continuous and monotone in ``alpha``;
    the straight segment when not wrapped. Vmappable over paths and/or alphas.
    """
    alpha = jnp.clip(jnp.asarray(alpha, jnp.float64), 0.0, 1.0)
    s = alpha * path.length
    p_seg1 = path.origin + jnp.clip(_sdiv(s, path.l1), 0.0, 1.0) * (path.t1 - path.origin)
    sa = jnp.clip(s - path.l1, 0.0, path.arc)
    cum = path.arc_cum
    j = jnp.clip(jnp.sum(cum[1:] < sa), 0, cum.shape[0] - 2)
    u = jnp.clip(_sdiv(sa - cum[j], cum[j + 1] - cum[j]), 0.0, 1.0)
    p_arc = path.arc_pts[j] + u * (path.arc_pts[j + 1] - path.arc_pts[j])
    p_seg2 = path.t2 + jnp.clip(_sdiv(s - path.l1 - path.arc, path.l2), 0.0, 1.0) * (path.insertion - path.t2)
    p_wrap = jnp.where(s <= path.l1, p_seg1, jnp.where(s <= path.l1 + path.arc, p_arc, p_seg2))
    p_straight = path.origin + alpha * (path.insertion - path.origin)
    return jnp.where(path.wrapped, p_wrap, p_straight)
