"""Quintic Bézier curve sets: OpenSim's ``SmoothSegmentedFunction``.

Millard2012EquilibriumMuscle's curves (active and passive force–length,
force–velocity and its inverse, tendon force–length) are chains of quintic
Bézier "corners" built by ``SmoothSegmentedFunctionFactory`` from the
curves' properties (Millard et al. 2013, J. Biomech. Eng. 135(2), appendix;
OpenSim ``SegmentedQuinticBezierToolkit``). Each corner joins two points
with given slopes: the two tangent lines intersect at a corner point C, and
the six control points are the ends and, doubled, the points a fraction
``c`` (the scaled curviness, 0.1 + 0.8·curviness) of the way from each end
towards C. Outside its domain a curve continues linearly with its end slope.

To evaluate ``y(x)`` OpenSim solves ``x(u) = x`` for the Bézier parameter
``u`` of the segment holding ``x`` (Newton from a spline guess, to 1e-14);
here the same root is found by Newton's method clamped to a bracket from 9
samples of ``x(u)`` (:func:`solve_u`), with the exact derivative
``du/dx = 1/x'(u)`` (and with respect to the control points) by the implicit
function theorem, so ``y`` is differentiable to all orders.

A :class:`Curve` holds one curve's control points (S segments, each six x
and six y) and its end data; every field may carry leading batch axes (one
curve per muscle) and :func:`value` is applied per muscle under ``vmap``.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp


_ROOT_EPS = 1.4901161193847656e-08  # sqrt(double eps): OpenSim's parallel-lines test
_NSAMPLE = 8  # samples of x(u) per segment for the initial bracket
_U_ITERS = 6  # clamped Newton steps for u (quadratic from a guess inside a 1/8 bracket)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Curve:
    """A smooth segmented curve: ``cx``, ``cy`` (…, S, 6) control points; domain ``[x0, x1]``;
    end values ``y0``, ``y1`` and end slopes ``dydx0``, ``dydx1`` (…) for the linear extrapolation."""

    cx: jax.Array
    cy: jax.Array
    x0: jax.Array
    x1: jax.Array
    y0: jax.Array
    y1: jax.Array
    dydx0: jax.Array
    dydx1: jax.Array


# ------------------------------------------------------------------ building
def scale_curviness(curviness):
    """OpenSim's map from a curve's ``curviness`` in [0, 1] to the corner fraction in [0.1, 0.9]."""
    return 0.1 + 0.8 * curviness


def corner(x0, y0, dydx0, x1, y1, dydx1, c):
    """Control points ``(xs, ys)`` (6,) each of the C-shaped corner from ``(x0, y0)`` with slope
    ``dydx0`` to ``(x1, y1)`` with slope ``dydx1``; ``c`` is the scaled curviness."""
    parallel = jnp.abs(dydx0 - dydx1) <= _ROOT_EPS
    den = jnp.where(parallel, 1.0, dydx0 - dydx1)
    xc = jnp.where(parallel, 0.5 * (x0 + x1), (y1 - y0 - x1 * dydx1 + x0 * dydx0) / den)
    yc = (xc - x1) * dydx1 + y1
    xa, ya = x0 + c * (xc - x0), y0 + c * (yc - y0)
    xb, yb = x1 + c * (xc - x1), y1 + c * (yc - y1)
    return jnp.stack([x0, xa, xa, xb, xb, x1]), jnp.stack([y0, ya, ya, yb, yb, y1])


def chain(corners, x0, x1, y0, y1, dydx0, dydx1):
    """A :class:`Curve` from a list of ``corner`` outputs."""
    cx = jnp.stack([c[0] for c in corners])
    cy = jnp.stack([c[1] for c in corners])
    f = lambda v: jnp.asarray(v, cx.dtype)  # noqa: E731
    return Curve(cx, cy, f(x0), f(x1), f(y0), f(y1), f(dydx0), f(dydx1))


def swap_axes(curve: Curve, x0, x1, y0, y1, dydx0, dydx1) -> Curve:
    """The inverse curve (x and y control points exchanged), as OpenSim builds ``ForceVelocityInverseCurve``."""
    f = lambda v: jnp.asarray(v, curve.cx.dtype)  # noqa: E731
    return Curve(curve.cy, curve.cx, f(x0), f(x1), f(y0), f(y1), f(dydx0), f(dydx1))


# ---------------------------------------------------------------- evaluating
def _powers(t):
    p = [jnp.ones_like(t)]
    for _ in range(5):
        p.append(p[-1] * t)
    return jnp.stack(p)


_BINOM = jnp.array([1.0, 5.0, 10.0, 10.0, 5.0, 1.0])


def bezier(u, pts):
    """Quintic Bézier ``Σ C(5,k) (1-u)^(5-k) u^k pts[k]`` at scalar ``u``; ``pts`` (6,).

    Powers by repeated products (no ``u**0`` whose derivative at 0 is NaN)."""
    return jnp.sum(_BINOM * _powers(u) * _powers(1.0 - u)[::-1] * pts)


_B4 = jnp.array([1.0, 4.0, 6.0, 4.0, 1.0])


def _powers4(t):
    p = [jnp.ones_like(t)]
    for _ in range(4):
        p.append(p[-1] * t)
    return jnp.stack(p)


def bezier_du(u, pts):
    """``d/du`` of :func:`bezier`."""
    return 5.0 * jnp.sum(_B4 * _powers4(u) * _powers4(1.0 - u)[::-1] * (pts[1:] - pts[:-1]))


@jax.custom_jvp
def solve_u(x, pts):
    """The Bézier parameter ``u`` in [0, 1] with ``x(u) = x`` for one segment's x control points
    ``pts`` (6,); ``x`` inside ``[pts[0], pts[5]]``.

    ``x(u)`` increases strictly on a segment (its end slopes ``5 c (x_C − x_end)`` are positive), so
    sampling it at 9 points brackets the root in an interval of width 1/8; Newton's method started
    from the linear interpolation and clamped to that bracket converges quadratically (the guess
    is within ~1e-2 of the root): six steps reach rounding everywhere (tests check 1e-14).
    Derivative: ``du = (dx − x(u; dpts)) / x'(u)`` (implicit function theorem).
    """
    us = jnp.linspace(0.0, 1.0, _NSAMPLE + 1)
    xs = jax.vmap(lambda u: bezier(u, pts))(us)
    j = jnp.clip(jnp.sum(x >= xs[1:-1]), 0, _NSAMPLE - 1)
    xa, xb, lo, hi = xs[j], xs[j + 1], us[j], us[j + 1]
    t = jnp.clip((x - xa) / jnp.where(xb > xa, xb - xa, 1.0), 0.0, 1.0)
    u = lo + t * (hi - lo)
    for _ in range(_U_ITERS):
        d = bezier_du(u, pts)
        u = jnp.clip(u - (bezier(u, pts) - x) / jnp.where(d > 0, d, 1.0), lo, hi)
    return u


@solve_u.defjvp
def _solve_u_jvp(primals, tangents):
    x, pts = primals
    dx, dpts = tangents
    u = solve_u(x, pts)
    return u, (dx - bezier(u, dpts)) / bezier_du(u, pts)


def _clamp(x, lo, hi):
    # where-based (not jnp.clip): at a tie the derivative is 1, not the ½ that max/min give
    return jnp.where(x < lo, lo, jnp.where(x > hi, hi, x))


def value(curve: Curve, x):
    """``y(x)`` of one curve (no batch axes) at scalar ``x``; linear outside ``[x0, x1]``."""
    starts = curve.cx[1:, 0]
    idx = jnp.clip(jnp.sum(x >= starts), 0, curve.cx.shape[0] - 1)
    px, py = curve.cx[idx], curve.cy[idx]
    u = solve_u(_clamp(x, px[0], px[5]), px)
    inside = bezier(u, py)
    below = curve.y0 + curve.dydx0 * (x - curve.x0)
    above = curve.y1 + curve.dydx1 * (x - curve.x1)
    return jnp.where(x < curve.x0, below, jnp.where(x > curve.x1, above, inside))


def u_residual_max(curve: Curve, x):
    """``|x(u) − x|`` after the solve (a convergence diagnostic for tests)."""
    starts = curve.cx[1:, 0]
    idx = jnp.clip(jnp.sum(x >= starts), 0, curve.cx.shape[0] - 1)
    px = curve.cx[idx]
    xin = _clamp(x, px[0], px[5])
    return jnp.abs(bezier(solve_u(xin, px), px) - xin)
