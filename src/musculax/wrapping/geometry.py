"""Closed-form wrapped paths over a cylinder and a sphere (METHOD §5.3, supplement §1.2).

Everything is expressed in **surface coordinates** (metres): the cylinder's
axis is the z axis through the origin, the sphere is centred at the origin.
A path runs origin ``o`` → tangent point ``t1`` → surface arc → ``t2`` →
insertion ``i``, or is the straight segment ``o → i`` when it does not wrap.

Derivation (our own). Both surfaces reduce to one planar problem: wrapping a
string from ``a`` to ``b`` around a circle of radius ``r`` in sense ``σ = ±1``
(``+1`` counter-clockwise). The tangent point seen from ``a`` (polar angle
``φa``, distance ``ρa``) lies at ``θ1 = φa + σ βa`` with ``βa = acos(r/ρa)``,
the one seen from ``b`` at ``θ2 = φb − σ βb``; the arc turns through
``Δ = (σ (θ2 − θ1)) mod 2π`` and the planar length is
``D = da + rΔ + db`` with ``d = sqrt(ρ² − r²)``.

* **Sphere**: the shortest path lies in the plane through ``o``, ``i`` and the
  centre (a great circle), so the planar problem is the whole answer, ``L = D``.
* **Cylinder**: unrolling the surface maps the geodesic to a straight line, so
  the axial coordinate grows linearly with the *projected* arc length and
  ``L = sqrt(D² + (z_i − z_o)²)``; each piece of the path is the fraction
  ``piece/D`` of ``L`` (helix of pitch ``(z_i − z_o)/D``).

Wrap decision: the path wraps when the straight segment ``o → i`` crosses the
surface (for the cylinder: its projection crosses the circle), and then in the
shorter sense. OpenSim's ``quadrant`` option ("+x", "-y", …) restricts the side
the path may use; we reproduce OpenSim 4.6's rules (WrapCylinder::wrapLine,
WrapSphere::wrapLine) for the decision and the sense (see :func:`_quadrant_cyl`).

OpenSim's cylinder is **not** the geodesic: it places the tangent points by
sliding the planar tangent points axially onto the plane through ``o``, ``i``
and an "apex" on the surface, and joins them by a helix (no tangency iteration
when one wrap is on the path and visualisation is off, as in scripts). It is
longer than the geodesic by up to ~3e-3 relative on random samples in
[−1, 1]³ with r = 0.1 (median 1e-7). ``method="opensim"`` reproduces that
construction (matches OpenSim 4.6 to ~1e-14); ``method="geodesic"`` (default)
is the true shortest path. OpenSim's sphere is the great-circle geodesic.

Finite cylinder (OpenSim's ``length``): OpenSim only drops the wrap when both
tangent points lie beyond ``|z| > length/2``; the path still wraps the
infinite cylinder otherwise. ``length=None`` means infinite.

**Degenerate inputs (documented finite fallbacks, never NaN):**

* a point inside (or on) the surface, a point on the cylinder axis, ``r ≤ 0``:
  no wrap, straight segment (OpenSim returns "insideRadius" and also does not
  wrap);
* coincident points: no wrap, length 0, every ``α`` gives the origin;
* sphere with ``o``, ``i`` and the centre collinear: the wrap plane is chosen
  from the coordinate axis least aligned with ``o`` (OpenSim reuses the
  previous step's plane; any plane through the line gives the same length).

Gradients are exact wherever the path is smooth (away from the wrap/no-wrap
transition and the degenerate sets); every branch is evaluated on sanitised
inputs so that unused branches never inject NaN into gradients.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .loops import until_done

TWO_PI = 2.0 * jnp.pi
_TINY = 1e-30

QUADRANTS = {"all": (0, 0), "+x": (0, 1), "x": (0, 1), "-x": (0, -1), "+y": (1, 1), "y": (1, 1), "-y": (1, -1),
             "+z": (2, 1), "z": (2, 1), "-z": (2, -1)}


class WrapPath(NamedTuple):
    """A wrapped (or straight) path in surface coordinates. Batch dims lead every field.

    The surface arc is ``c(u) = r (cos(θ1 + u dθ) e1 + sin(θ1 + u dθ) e2) + (h1 + u (h2 − h1)) e3``
    for ``u ∈ [0, 1]``; ``e1, e2, e3`` are the surface axes (cylinder) or the
    wrap-plane basis (sphere, ``h = 0``).
    """

    origin: jax.Array      # (3,) m
    insertion: jax.Array   # (3,) m
    wrapped: jax.Array     # () bool
    t1: jax.Array          # (3,) first tangent point (origin when not wrapped), m
    t2: jax.Array          # (3,) second tangent point (insertion when not wrapped), m
    l1: jax.Array          # () straight length origin → t1, m
    arc: jax.Array         # () wrapped arc length on the surface, m (0 when not wrapped)
    l2: jax.Array          # () straight length t2 → insertion, m
    length: jax.Array      # () total length, m
    radius: jax.Array      # () m
    theta1: jax.Array      # () polar angle of t1 in (e1, e2), rad
    dtheta: jax.Array      # () signed angle swept by the arc, rad
    h1: jax.Array          # () axial coordinate of t1 along e3, m
    h2: jax.Array          # () axial coordinate of t2 along e3, m
    e1: jax.Array          # (3,)
    e2: jax.Array          # (3,)
    e3: jax.Array          # (3,)


# ---------------------------------------------------------------- safe helpers
def _safe_sqrt(x):
    ok = x > 0.0
    return jnp.where(ok, jnp.sqrt(jnp.where(ok, x, 1.0)), 0.0)


def _safe_norm(v):
    return _safe_sqrt(jnp.sum(v * v, -1))


def _safe_unit(v, fallback):
    n2 = jnp.sum(v * v, -1)
    ok = n2 > _TINY
    return jnp.where(ok, v / jnp.sqrt(jnp.where(ok, n2, 1.0)), fallback)


def _sgn(x):
    """OpenSim's DSIGN: +1 for x ≥ 0, −1 otherwise."""
    return jnp.where(x >= 0.0, 1.0, -1.0)


def _wrap_pi(x):
    return jnp.arctan2(jnp.sin(x), jnp.cos(x))


def _angle_between(u, v):
    """Unsigned angle between two 2-D vectors, via atan2 (smooth, no acos clamp)."""
    return jnp.arctan2(jnp.abs(u[0] * v[1] - u[1] * v[0]), u[0] * v[0] + u[1] * v[1])


def _circle(a, b, r, sigma):
    """Planar wrap of a string ``a → b`` (2-vectors, outside the circle) around radius ``r`` in sense σ.

    Returns ``θ1, dθ (signed), da, db, Δ`` (see module docstring).
    """
    ra, rb = _safe_norm(a), _safe_norm(b)
    da, db = _safe_sqrt(ra * ra - r * r), _safe_sqrt(rb * rb - r * r)
    ba, bb = jnp.arctan2(da, r), jnp.arctan2(db, r)           # acos(r/ρ), smooth
    pa, pb = jnp.arctan2(a[1], a[0]), jnp.arctan2(b[1], b[0])
    th1 = pa + sigma * ba
    th2 = pb - sigma * bb
    delta = jnp.mod(sigma * (th2 - th1), TWO_PI)
    return th1, sigma * delta, da, db, delta


def _segment_crosses(a, b, r):
    """Does the straight segment a→b (2-D) pass strictly inside the circle between its ends?"""
    d = b - a
    dd = jnp.sum(d * d)
    ok = dd > _TINY
    t = jnp.where(ok, -jnp.sum(a * d) / jnp.where(ok, dd, 1.0), -1.0)
    near = a + t * d
    return ok & (t > 0.0) & (t < 1.0) & (jnp.sum(near * near) < r * r), near


# ----------------------------------------------------------- OpenSim quadrants
def _quadrant_cyl(a, b, r, near, crosses, axis, sign):
    """OpenSim WrapCylinder's constrained decision, restated on the planar problem.

    ``axis`` ∈ {0, 1} (x or y of the surface frame), ``sign`` = ±1 the active
    side. Returns ``(wraps, σ, far_side, long_wrap)``; σ = +1 is OpenSim's
    tangent pair (r1a, r2b), σ = −1 the pair (r1b, r2a).
    """
    comp = lambda ang: jnp.where(axis == 0, jnp.cos(ang), jnp.sin(ang))  # noqa: E731
    ra, rb = _safe_norm(a), _safe_norm(b)
    ba = jnp.arctan2(_safe_sqrt(ra * ra - r * r), r)
    bb = jnp.arctan2(_safe_sqrt(rb * rb - r * r), r)
    pa, pb = jnp.arctan2(a[1], a[0]), jnp.arctan2(b[1], b[0])
    on1, on2 = _sgn(a[axis]) == sign, _sgn(b[axis]) == sign
    # either end on the active side: wrap if the segment crosses, or if the ends are on
    # opposite sides and the line passes on the inactive side; both ends off: always wrap
    opp = (_sgn(a[axis]) != _sgn(b[axis])) & (_sgn(near[axis]) != sign)
    wraps = jnp.where(on1 | on2, crosses | opp, True)
    u1a, u1b, u2a, u2b = pa + ba, pa - ba, pb + bb, pb - bb
    alpha = jnp.abs(_wrap_pi(u1a - u2b))    # angle between r1a and r2b
    beta = jnp.abs(_wrap_pi(u1b - u2a))     # angle between r1b and r2a
    A, B = _sgn(comp(u1a)) == sign, _sgn(comp(u1b)) == sign
    C, Dd = _sgn(comp(u2a)) == sign, _sgn(comp(u2b)) == sign
    gt = alpha > beta
    # sigma = -1 ↔ (r1b, r2a); far side as in OpenSim's case table
    sig_m = jnp.where(A & B, C, jnp.where(A, False, jnp.where(B, True, jnp.where(C, True, jnp.where(Dd, False, ~gt)))))
    sigma = jnp.where(sig_m, -1.0, 1.0)
    none_active = ~A & ~B & ~C & ~Dd
    far = jnp.where(none_active, True, jnp.where(sig_m, ~gt, gt))
    # long wrap: tangent-point "pull" opposes the radial directions
    t1 = r * jnp.stack([jnp.cos(jnp.where(sig_m, u1b, u1a)), jnp.sin(jnp.where(sig_m, u1b, u1a))])
    t2 = r * jnp.stack([jnp.cos(jnp.where(sig_m, u2a, u2b)), jnp.sin(jnp.where(sig_m, u2a, u2b))])
    long_wrap = jnp.sum(((t1 - a) + (t2 - b)) * (t1 + t2)) < 0.0
    return wraps, sigma, far, long_wrap


# ------------------------------------------------------------------- cylinder
_DUMMY_A = jnp.array([2.0, 0.0])
_DUMMY_B = jnp.array([0.0, 2.0])


def _opensim_cyl_tangents(o, i, r, sigma, far, long_wrap, constrained):
    """OpenSim 4.6's tangent points on the cylinder (apex-plane construction), our restatement.

    Returns ``(t1, t2, θ1, dθ)`` with t1, t2 (3,) on the surface.
    """
    a, b = o[:2], i[:2]
    ra, rb = _safe_norm(a), _safe_norm(b)
    ba = jnp.arctan2(_safe_sqrt(ra * ra - r * r), r)
    bb = jnp.arctan2(_safe_sqrt(rb * rb - r * r), r)
    pa, pb = jnp.arctan2(a[1], a[0]), jnp.arctan2(b[1], b[0])
    u1 = jnp.stack([pa + ba, pa + ba, pa - ba, pa - ba])
    u2 = jnp.stack([pb + bb, pb - bb, pb + bb, pb - bb])
    # unconstrained: the pair with the largest cosine between radial directions (first wins ties)
    k = jnp.argmax(jnp.cos(u1 - u2))
    th_r1 = jnp.where(constrained, jnp.where(sigma > 0, pa + ba, pa - ba), u1[k])
    th_r2 = jnp.where(constrained, jnp.where(sigma > 0, pb - bb, pb + bb), u2[k])
    rad1 = jnp.stack([jnp.cos(th_r1), jnp.sin(th_r1), 0.0])
    rad2 = jnp.stack([jnp.cos(th_r2), jnp.sin(th_r2), 0.0])
    r1 = r * rad1 + jnp.array([0.0, 0.0, 1.0]) * o[2]
    r2 = r * rad2 + jnp.array([0.0, 0.0, 1.0]) * i[2]
    # apex: surface point above the axis point level with the muscle line at t = ρa/(ρa+ρb)
    t = ra / (ra + rb)
    mpt = o + t * (i - o)
    axpt = jnp.array([0.0, 0.0, 1.0]) * mpt[2]
    ex = jnp.array([1.0, 0.0, 0.0])
    n = _safe_unit(jnp.cross(_safe_unit(o - axpt, ex), _safe_unit(i - axpt, ex)), ex)
    vert = _safe_unit(jnp.stack([-n[1], n[0], 0.0]), ex)
    ap1, ap2 = axpt + r * vert, axpt - r * vert
    near1 = jnp.sum((mpt - ap1) ** 2) < jnp.sum((mpt - ap2) ** 2)
    apex = jnp.where(near1 != far, ap1, ap2)
    pn = _safe_unit(jnp.cross(_safe_unit(o - apex, ex), _safe_unit(i - apex, ex)), ex)

    def slide(rr, z_own, z_other):
        # move rr along the axis onto the plane through o, i, apex; keep if between the ends' levels
        ok_n = jnp.abs(pn[2]) > 1e-300
        tt = jnp.where(ok_n, jnp.sum(pn * (o - rr)) / jnp.where(ok_n, pn[2], 1.0), 1e300)
        zp = rr[2] + tt
        keep = ok_n & (jnp.abs(tt) <= 10.0) & (jnp.abs(zp - z_other) < jnp.abs(z_own - z_other))
        return jnp.where(keep, zp, rr[2])

    h1 = slide(r1, o[2], i[2])
    h2 = slide(r2, i[2], o[2])
    th = _angle_between(rad1[:2], rad2[:2])
    s_ax = jnp.where(rad1[0] * rad2[1] - rad1[1] * rad2[0] >= 0.0, 1.0, -1.0)
    # OpenSim 4.6 turns a long wrap by −(2π − θs) from r1, θs the *signed* short angle: the long way
    # round when θs > 0, but the short way plus a full extra turn when θs < 0 (matched to 2e-15 on
    # every long wrap of tests/test_wrapping_geometry; the "geodesic" method has the true path)
    dth = jnp.where(long_wrap, s_ax * th - TWO_PI, s_ax * th)
    t1 = r * rad1 + jnp.array([0.0, 0.0, 1.0]) * h1
    t2 = r * rad2 + jnp.array([0.0, 0.0, 1.0]) * h2
    return t1, t2, th_r1, dth


#: OpenSim WrapCylinder's tangent-point adjustment (paths with several PathWraps): restarts, tolerance
_ADJUST_ITERATIONS = 100
_TANGENCY = 0.1 * np.pi / 180.0      # rad
_COS_TANGENCY = float(np.cos(_TANGENCY))
_SPIRAL_SEGMENT = 0.002              # m, OpenSim's wrap polyline segment length


_SLIDE_BLOCK = 8                     # restarts per skippable block of the slide (13 blocks: 104 ≥ 101)
_SLIDE_BLOCKS = -(-(_ADJUST_ITERATIONS + 1) // _SLIDE_BLOCK)


def _spiral_adjust(o, i, t1, t2, r, long_wrap, mode="scan"):
    """OpenSim 4.6's tangent-point slide on a cylinder when the path has several PathWraps.

    With more than one PathWrap (OpenSim's ``singleWrap`` false), WrapCylinder samples its helix
    in ⌊arc / 2 mm⌋ pieces and, while the line end → tangent point and the first helix piece
    differ in slope by more than 0.1°, slides each tangent point along the axis by 1.5× the step
    to where the line end → helix point passes the tangent point's axial line, and restarts (at
    most 100 times). Returns the slid ``(t1, t2)`` (3,) and the helix length, m. Our
    restatement, in the cylinder frame (axis z through the origin).

    Not an equation solve: the over-relaxed (1.5×) update stops at a 0.1° slope mismatch, or runs
    out its 100 restarts (most random wraps do), so the result is OpenSim's stopped iterate, not a
    tangency root, and the implicit-function theorem would give the derivative of a different
    point. The exact derivative of what is computed is the one through the restarts actually taken:
    the loop is :func:`.loops.until_done` over blocks of 8 restarts, a fixed-count ``scan``
    (reverse-differentiable) that skips the blocks after the stop (under ``vmap``: once every element
    has stopped). ``mode="while"``: a ``while_loop`` that stops
    with the restarts (under ``vmap``: when every element has), for values that need no derivative (the
    choice of a segment); ``mode="fixed"`` (tests' reference): the previous implementation's single loop of
    101 masked restarts.
    """
    rad1 = jnp.stack([t1[0], t1[1], 0.0]) / r
    rad2 = jnp.stack([t2[0], t2[1], 0.0]) / r
    # OpenSim 4.6's helix: signed angle θs about the axis, 2π − θs for a long wrap, turned by −1 there
    th = jnp.arctan2(rad1[0] * rad2[1] - rad1[1] * rad2[0], jnp.sum(rad1 * rad2))
    th = jnp.where(long_wrap, TWO_PI - th, th)
    sense = jnp.where(long_wrap, -1.0, 1.0)
    perp = jnp.stack([-rad1[1], rad1[0], 0.0])     # e_z × rad1

    def spiral(z1, z2, t):
        phi = sense * t * th
        return r * (jnp.cos(phi) * rad1 + jnp.sin(phi) * perp) + jnp.array([0.0, 0.0, 1.0]) * (z1 + t * (z2 - z1))

    def slide(p, tp, w):
        # slope mismatch of p → tp against tp → w, and the axial level where p → w passes tp's line
        # OpenSim compares the slopes' angles to the axis, |acos(z_a) − acos(z_b)| > 0.1°; both angles lie
        # in [0, π], so that is cos(a − b) = z_a z_b + sin a sin b < cos 0.1° (two square roots, no arccos:
        # the slide runs up to 101 restarts per cylinder per pass)
        za = jnp.clip(_safe_unit(tp - p, jnp.zeros(3))[2], -1.0, 1.0)
        zb = jnp.clip(_safe_unit(w - tp, jnp.zeros(3))[2], -1.0, 1.0)
        cos_ab = za * zb + jnp.sqrt(jnp.maximum(1.0 - za * za, 0.0)) * jnp.sqrt(jnp.maximum(1.0 - zb * zb, 0.0))
        d = w - p
        dxy = jnp.sum(d[:2] * d[:2])
        sstar = jnp.sum((tp[:2] - p[:2]) * d[:2]) / jnp.where(dxy > _TINY, dxy, 1.0)
        zstar = p[2] + sstar * d[2]
        ok = (jax.lax.stop_gradient(cos_ab) < _COS_TANGENCY) & (dxy > _TINY) & (jnp.abs(w[2] - p[2]) > _TINY)
        return ok, jnp.where(ok, tp[2] + 1.5 * (zstar - tp[2]), tp[2])

    def body(c, _):
        z1, z2, n_it, done, Lw = c
        L_now = jnp.sqrt((r * th) ** 2 + (z2 - z1) ** 2)
        n_seg = jnp.maximum(jnp.floor(L_now / _SPIRAL_SEGMENT), 1.0)
        tt = 1.0 / n_seg
        p1 = jnp.stack([t1[0], t1[1], z1])
        p2 = jnp.stack([t2[0], t2[1], z2])
        ok1, z1n = slide(o, p1, spiral(z1, z2, tt))
        # OpenSim 4.6 builds the second test point from the already slid r1 (its helix lambda reads r1
        # by reference), with the old axial rise: same angle, shifted by z1n − z1
        z1s = jnp.where(ok1, z1n, z1)
        ok2, z2n = slide(i, p2, spiral(z1s, z1s + (z2 - z1), 1.0 - tt))
        redo = ~done & (n_seg >= 2.0) & (n_it < _ADJUST_ITERATIONS) & (ok1 | ok2)
        # after the stop every further restart is a no-op (so the 104 of the blocks give OpenSim's 101)
        return (jnp.where(redo, z1n, z1), jnp.where(redo, z2n, z2), n_it + redo.astype(n_it.dtype),
                done | ~redo, jnp.where(done, Lw, L_now)), None

    init = (t1[2], t2[2], jnp.zeros((), jnp.int32), jnp.array(False), jnp.zeros(()))
    if mode == "scan":
        z1, z2, _, _, Lw = until_done(lambda c: jax.lax.scan(body, c, None, length=_SLIDE_BLOCK)[0], init,
                                      lambda c: c[3], _SLIDE_BLOCKS)
    elif mode == "while":
        z1, z2, _, _, Lw = jax.lax.while_loop(lambda c: ~c[3], lambda c: body(c, None)[0], init)
    else:
        z1, z2, _, _, Lw = jax.lax.scan(body, init, None, length=_ADJUST_ITERATIONS + 1)[0]
    return jnp.stack([t1[0], t1[1], z1]), jnp.stack([t2[0], t2[1], z2]), Lw


class _CylRaw(NamedTuple):
    """A cylinder path before :func:`_assemble` (wrapped-branch values on sanitised inputs)."""

    o: jax.Array
    i: jax.Array
    wraps: jax.Array
    t1: jax.Array
    t2: jax.Array
    l1: jax.Array
    arc: jax.Array
    l2: jax.Array
    r: jax.Array
    th1: jax.Array
    dth: jax.Array
    o_s: jax.Array         # sanitised origin, insertion, radius (the wrapped branch's inputs)
    i_s: jax.Array
    r_s: jax.Array
    long_wrap: jax.Array
    cuts: jax.Array        # the straight segment's projection crosses the circle (OpenSim's mandatory wrap)


def _static_int(x):
    return isinstance(x, (int, np.integer))


def _cylinder_raw(o, i, r, axis, sign, length, method):
    """Decision, sense and tangent points of a cylinder path, without the several-wraps slide.

    ``axis`` ∈ {0, 1}, ``sign`` ∈ {−1, 0, 1}: Python ints (one variant compiled) or traced ints (every
    variant in one program, selected per evaluation). ``length``: m, None or inf for infinite.
    """
    a, b = o[:2], i[:2]
    inside = (jnp.sum(a * a) <= r * r) | (jnp.sum(b * b) <= r * r) | (r <= 0.0)
    crosses, near = _segment_crosses(a, b, r)
    unconstrained = (crosses, jnp.where(a[0] * b[1] - a[1] * b[0] >= 0.0, 1.0, -1.0), jnp.array(False),
                     jnp.array(False))
    if _static_int(sign) and sign == 0:
        wraps, sigma, far, long_wrap = unconstrained
    elif _static_int(sign):
        wraps, sigma, far, long_wrap = _quadrant_cyl(a, b, r, near, crosses, axis, sign)
    else:
        q = _quadrant_cyl(a, b, r, near, crosses, axis, jnp.where(sign == 0, 1, sign))
        wraps, sigma, far, long_wrap = (jnp.where(sign == 0, u, v) for u, v in zip(unconstrained, q))
    wraps = wraps & ~inside
    # sanitised inputs for the wrapped branch: finite values and gradients when unused
    a_s = jnp.where(wraps, a, _DUMMY_A)
    b_s = jnp.where(wraps, b, _DUMMY_B)
    r_s = jnp.where(wraps, r, 1.0)
    o_s = jnp.concatenate([a_s, o[2:]])
    i_s = jnp.concatenate([b_s, i[2:]])
    ez = jnp.array([0.0, 0.0, 1.0])
    if method == "geodesic":
        th1, dth, da, db, delta = _circle(a_s, b_s, r_s, sigma)
        D = da + r_s * delta + db                                   # unrolled planar length
        dz = i[2] - o[2]
        L = jnp.sqrt(D * D + dz * dz)
        h1 = o[2] + dz * da / D                                     # axial coordinate is linear in D
        h2 = o[2] + dz * (da + r_s * delta) / D
        l1, arc, l2 = da * L / D, r_s * delta * L / D, db * L / D
        t1 = r_s * jnp.stack([jnp.cos(th1), jnp.sin(th1), 0.0]) + ez * h1
        t2 = r_s * jnp.stack([jnp.cos(th1 + dth), jnp.sin(th1 + dth), 0.0]) + ez * h2
    else:
        t1, t2, th1, dth = _opensim_cyl_tangents(o_s, i_s, r_s, sigma, far, long_wrap, sign != 0)
        h1, h2 = t1[2], t2[2]
        arc = jnp.sqrt((r_s * dth) ** 2 + (h2 - h1) ** 2)
        l1, l2 = _safe_norm(t1 - o_s), _safe_norm(i_s - t2)
    if length is not None:
        # OpenSim drops the wrap only when both tangent points lie beyond the ends (inf: never)
        half = 0.5 * length
        wraps = wraps & ~((jnp.abs(h1) > half) & (jnp.abs(h2) > half))
    return _CylRaw(o, i, wraps, t1, t2, l1, arc, l2, r, th1, dth, o_s, i_s, r_s, long_wrap, crosses)


def _cylinder_slid(c: _CylRaw, mode="scan") -> _CylRaw:
    """:func:`_cylinder_raw` with OpenSim's several-wraps slide of the tangent points (:func:`_spiral_adjust`)."""
    t1, t2, arc = _spiral_adjust(c.o_s, c.i_s, c.t1, c.t2, c.r_s, c.long_wrap, mode)
    return c._replace(t1=t1, t2=t2, arc=arc, l1=_safe_norm(t1 - c.o_s), l2=_safe_norm(c.i_s - t2))


def _cylinder_assemble(c: _CylRaw) -> WrapPath:
    ex, ey, ez = jnp.array([1.0, 0.0, 0.0]), jnp.array([0.0, 1.0, 0.0]), jnp.array([0.0, 0.0, 1.0])
    return _assemble(c.o, c.i, c.wraps, c.t1, c.t2, c.l1, c.arc, c.l2, c.r, c.th1, c.dth, c.t1[2], c.t2[2], ex, ey, ez)


def cylinder_path(origin, insertion, radius, *, quadrant="all", length=None, method="geodesic", single=True):
    """Wrapped path over a cylinder (axis z of the surface frame), METHOD §5.3.

    Args:
      origin, insertion: (3,) points in surface coordinates, m.
      radius: () cylinder radius, m.
      quadrant: OpenSim side constraint ("all", "+x", "-x", "+y", "-y").
      length: OpenSim's cylinder length (m) for its finite-length rule, or None (infinite).
      method: "geodesic" (true shortest path) or "opensim" (OpenSim 4.6's construction).
      single: "opensim" only: the muscle has one PathWrap (OpenSim's ``singleWrap``); with
        several, OpenSim slides the tangent points (:func:`_spiral_adjust`).
    Returns:
      :class:`WrapPath` (no batch dims; use ``jax.vmap``).
    """
    axis, sign = QUADRANTS[quadrant]
    if axis == 2:
        raise ValueError("a cylinder quadrant must be on x or y")
    return cylinder_path_q(origin, insertion, radius, axis, sign, length=length, method=method, single=single)


def cylinder_path_q(origin, insertion, radius, axis, sign, *, length=None, method="geodesic", single=True):
    """:func:`cylinder_path` with the quadrant as (possibly traced) ints: ``axis`` ∈ {0, 1}, ``sign`` ∈ {−1, 0, 1}
    (``sign`` 0: unconstrained, "all").

    With traced ints one compiled function serves every quadrant (``vmap`` over cylinders that differ only by
    quadrant); with Python ints it compiles the one variant, as :func:`cylinder_path`.
    """
    if method not in ("geodesic", "opensim"):
        raise ValueError(f"unknown method {method!r}")
    if not _static_int(axis):
        axis = jnp.asarray(axis, jnp.int32)
    if not _static_int(sign):
        sign = jnp.asarray(sign, jnp.int32)
    o = jnp.asarray(origin, jnp.float64)
    i = jnp.asarray(insertion, jnp.float64)
    r = jnp.asarray(radius, jnp.float64)
    c = _cylinder_raw(o, i, r, axis, sign, length, method)
    if method == "opensim" and not single:
        c = _cylinder_slid(c)
    return _cylinder_assemble(c)


def _assemble(o, i, wraps, t1, t2, l1, arc, l2, r, th1, dth, h1, h2, e1, e2, e3):
    z = jnp.zeros(())
    straight = _safe_norm(i - o)
    w = lambda x, y: jnp.where(wraps, x, y)  # noqa: E731
    return WrapPath(origin=o, insertion=i, wrapped=wraps, t1=w(t1, o), t2=w(t2, i), l1=w(l1, straight), arc=w(arc, z),
                    l2=w(l2, z), length=w(l1 + arc + l2, straight), radius=r, theta1=w(th1, z), dtheta=w(dth, z),
                    h1=w(h1, z), h2=w(h2, z), e1=e1, e2=e2, e3=e3)


# --------------------------------------------------------------------- sphere
def _sphere_decision(o, i, r):
    """``(wraps, (a, b, e1, e2, e3))``: the decision of :func:`sphere_path` and its wrap-plane coordinates.

    The path wraps when the segment crosses the sphere (any quadrant: the quadrant only picks the side).
    """
    eye = jnp.eye(3)
    e1 = _safe_unit(o, eye[0])
    # wrap plane through o, i and the centre; collinear fallback: the axis least aligned with e1
    ref = eye[jnp.argmin(jnp.abs(e1))]
    w_alt = ref - jnp.sum(ref * e1) * e1
    w = i - jnp.sum(i * e1) * e1
    e2 = _safe_unit(w, _safe_unit(w_alt, eye[1]))
    e3 = jnp.cross(e1, e2)
    a = jnp.stack([_safe_norm(o), 0.0])
    b = jnp.stack([jnp.sum(i * e1), jnp.sum(i * e2)])
    inside = (jnp.sum(o * o) <= r * r) | (jnp.sum(i * i) <= r * r) | (r <= 0.0)
    crosses, _ = _segment_crosses(a, b, r)
    return crosses & ~inside, (a, b, e1, e2, e3)


def sphere_path(origin, insertion, radius, *, quadrant="all"):
    """Wrapped path over a sphere centred at the surface origin (great-circle geodesic), METHOD §5.3.

    Args:
      origin, insertion: (3,) points in surface coordinates, m.
      radius: () sphere radius, m.
      quadrant: OpenSim side constraint ("all", "±x", "±y", "±z"). As in OpenSim
        4.6 the path only wraps when the straight segment crosses the sphere;
        the quadrant picks the side it goes round.
    Returns:
      :class:`WrapPath` (no batch dims; use ``jax.vmap``).
    """
    axis, sign = QUADRANTS[quadrant]
    o = jnp.asarray(origin, jnp.float64)
    i = jnp.asarray(insertion, jnp.float64)
    r = jnp.asarray(radius, jnp.float64)
    wraps, (a, b, e1, e2, e3) = _sphere_decision(o, i, r)
    a_s = jnp.where(wraps, a, _DUMMY_A)
    b_s = jnp.where(wraps, b, _DUMMY_B)
    r_s = jnp.where(wraps, r, 1.0)
    sigma = jnp.array(1.0)   # b lies at a polar angle in [0, π]: counter-clockwise is the short way
    if sign != 0:
        sigma = _quadrant_sphere(o, i, a_s, b_s, r_s, e1, e2, axis, sign)
    th1, dth, da, db, delta = _circle(a_s, b_s, r_s, sigma)
    c = lambda th: r_s * (jnp.cos(th) * e1 + jnp.sin(th) * e2)  # noqa: E731
    arc = r_s * delta
    return _assemble(o, i, wraps, c(th1), c(th1 + dth), da, arc, db, r, th1, dth, 0.0, 0.0, e1, e2, e3)


def _quadrant_sphere(o, i, a, b, r, e1, e2, axis, sign):
    """OpenSim WrapSphere's constrained choice of side, restated: returns σ (±1) in the wrap plane.

    With both ends on the active side the short way is kept (σ = +1). Otherwise
    OpenSim takes the tangent point of each end facing ``−(o + i)`` and flips
    both when the tangent points' pull ``(t1 − o) + (t2 − i)`` points away from
    the active side. We take the sense of the first tangent point.
    """
    ra, rb = _safe_norm(a), _safe_norm(b)
    ba = jnp.arctan2(_safe_sqrt(ra * ra - r * r), r)
    bb = jnp.arctan2(_safe_sqrt(rb * rb - r * r), r)
    pb = jnp.arctan2(b[1], b[0])
    c = lambda th: jnp.cos(th) * e1 + jnp.sin(th) * e2  # noqa: E731
    m = _safe_unit(-(o + i), e1)
    pick1 = jnp.sum(c(ba) * m) > jnp.sum(c(-ba) * m)            # r1a ↔ σ = +1
    th_r1 = jnp.where(pick1, ba, -ba)
    th_r2 = jnp.where(jnp.sum(c(pb + bb) * m) > jnp.sum(c(pb - bb) * m), pb + bb, pb - bb)
    pull = (r * c(th_r1) - o) + (r * c(th_r2) - i)
    flip = sign * pull[axis] < 0.0
    s1 = jnp.where(pick1 != flip, 1.0, -1.0)
    both_on = (_sgn(o[axis]) == sign) & (_sgn(i[axis]) == sign)
    return jnp.where(both_on, 1.0, s1)


# ------------------------------------------------------------ points on a path
def point_at(path: WrapPath, alpha):
    """Position (3,) at arc-length fraction ``alpha`` ∈ [0, 1] of the whole path (origin → insertion).

    Vmappable over paths and/or alphas; continuous and monotone in ``alpha``.
    """
    alpha = jnp.asarray(alpha, jnp.float64)
    s = jnp.clip(alpha, 0.0, 1.0) * path.length
    frac = lambda num, den: jnp.where(den > _TINY, num / jnp.where(den > _TINY, den, 1.0), 0.0)  # noqa: E731
    p_seg1 = path.origin + jnp.clip(frac(s, path.l1), 0.0, 1.0) * (path.t1 - path.origin)
    u = jnp.clip(frac(s - path.l1, path.arc), 0.0, 1.0)
    th = path.theta1 + u * path.dtheta
    p_arc = path.radius * (jnp.cos(th) * path.e1 + jnp.sin(th) * path.e2) + (path.h1 + u * (path.h2 - path.h1)) * path.e3
    p_seg2 = path.t2 + jnp.clip(frac(s - path.l1 - path.arc, path.l2), 0.0, 1.0) * (path.insertion - path.t2)
    p_wrap = jnp.where(s <= path.l1, p_seg1, jnp.where(s <= path.l1 + path.arc, p_arc, p_seg2))
    p_straight = path.origin + jnp.clip(alpha, 0.0, 1.0) * (path.insertion - path.origin)
    return jnp.where(path.wrapped, p_wrap, p_straight)


def midpoint_fractions(K: int):
    """Arc-length fractions ``α_k = (k + ½)/K`` of K mass points (METHOD §5.2), shape (K,)."""
    return (jnp.arange(K, dtype=jnp.float64) + 0.5) / K


def mass_points(path: WrapPath, alphas):
    """Positions (K, 3) at fractions ``alphas`` (K,) along one path."""
    return jax.vmap(point_at, (None, 0))(path, alphas)
