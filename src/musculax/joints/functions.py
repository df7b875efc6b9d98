"""Scalar functions of coordinates: the building blocks of custom joints and couplers.

A user describes a function with the small dataclasses below; the model
builder compiles every function of a model into one padded
:class:`FunctionTable`, and :func:`evaluate` computes all of them at once with
their first and second derivatives (analytically, never by autodiff), so the
kinematics stays exact and vectorised (METHOD §3, complex joints).

Every function is a product of *factors*, each a piecewise polynomial of one
input, times a scale. Constants, linear functions, polynomials and cubic
splines are single factors; :class:`Multiplier` scales one; :class:`Product`
multiplies several (each may read a different coordinate).
"""

from __future__ import annotations

import dataclasses
from typing import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from ..errors import ModelError


# ---------------------------------------------------------------- user specs
@dataclasses.dataclass(frozen=True)
class Constant:
    """``f(x) = value``."""

    value: float = 0.0


@dataclasses.dataclass(frozen=True)
class Linear:
    """``f(x) = slope · x + intercept``."""

    slope: float = 1.0
    intercept: float = 0.0


@dataclasses.dataclass(frozen=True)
class Polynomial:
    """``f(x) = Σ c_i x^(n-i)``: coefficients from highest to lowest order (as OpenSim, numpy.polyval)."""

    coefficients: Sequence[float]


@dataclasses.dataclass(frozen=True)
class PiecewisePolynomial:
    """General piecewise polynomial of one input.

    ``breaks`` (S-1,) strictly increasing interior breakpoints; segment ``s``
    covers ``[breaks[s-1], breaks[s])`` (the first and last are unbounded) and is
    ``Σ_k coeffs[s][k] (x - anchors[s])^k`` (ascending powers).
    """

    breaks: Sequence[float]
    anchors: Sequence[float]
    coeffs: Sequence[Sequence[float]]


@dataclasses.dataclass(frozen=True)
class CubicSpline:
    """Natural cubic spline through knots ``(x, y)``, linear extrapolation outside.

    The extrapolation continues the end slopes, so the function is C² everywhere
    (natural end conditions have zero curvature at the ends).
    """

    x: Sequence[float]
    y: Sequence[float]


@dataclasses.dataclass(frozen=True)
class SimmSpline:
    """OpenSim's ``SimmSpline`` through knots ``(x, y)``: reproduces OpenSim's values exactly.

    It is *not* a natural spline. The interpolating cubic's end conditions
    match the third derivative at each end to that of the cubic through the
    four nearest knots (divided differences; Forsythe, Malcolm & Moler), so
    the end curvature is generally non-zero. Outside ``[x[0], x[-1]]`` the
    function continues linearly with the end slopes (zero curvature beyond
    the knots, so it is C¹ but not C² there). Two knots give a line; three
    knots use zero third-derivative end terms. OpenSim 4 also reads
    ``NaturalCubicSpline`` elements as this function.
    """

    x: Sequence[float]
    y: Sequence[float]

    def to_piecewise(self) -> "PiecewisePolynomial":
        return _simm_spline_pieces(self.x, self.y)


def simm_spline_coefficients(x, y):
    """``(b, c, d)`` (n,) each: on ``[x_i, x_{i+1}]`` the spline is
    ``y_i + b_i u + c_i u² + d_i u³`` with ``u = x − x_i``; ``b[-1]`` is the end slope.

    Our implementation of the published SIMM/OpenSim spline construction:
    a tridiagonal system for the second derivatives (scaled by ½), closed by
    third-derivative end conditions from divided differences.
    """
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    n = x.size
    tiny = 1e-7  # OpenSim floors knot gaps at this value
    if n == 2:
        s = (y[1] - y[0]) / max(tiny, x[1] - x[0])
        return np.full(2, s), np.zeros(2), np.zeros(2)
    h = np.maximum(tiny, np.diff(x))  # (n-1,)
    slope = np.diff(y) / h
    diag = np.zeros(n)
    rhs = np.zeros(n)
    diag[1:-1] = 2.0 * (h[:-1] + h[1:])
    rhs[1:-1] = slope[1:] - slope[:-1]
    # end rows: σ_0 and σ_{n-1} coupled to their neighbours with off-diagonal h
    diag[0], diag[-1] = -h[0], -h[-1]
    if n > 3:
        # third divided differences of the first and last four knots
        r0 = rhs[2] / max(tiny, x[3] - x[1]) - rhs[1] / max(tiny, x[2] - x[0])
        r1 = rhs[-2] / max(tiny, x[-1] - x[-3]) - rhs[-3] / max(tiny, x[-2] - x[-4])
        rhs[0] = r0 * h[0] ** 2 / max(tiny, x[3] - x[0])
        rhs[-1] = -r1 * h[-1] ** 2 / max(tiny, x[-1] - x[-4])
    # Thomas algorithm, in the same order of operations as OpenSim (for bitwise-close results)
    off = np.append(h, 0.0)
    for i in range(1, n):
        t = off[i - 1] / diag[i - 1]
        diag[i] -= t * off[i - 1]
        rhs[i] -= t * rhs[i - 1]
    sig = np.zeros(n)
    sig[-1] = rhs[-1] / diag[-1]
    for i in range(n - 2, -1, -1):
        sig[i] = (rhs[i] - off[i] * sig[i + 1]) / diag[i]
    b = np.zeros(n)
    c = np.zeros(n)
    d = np.zeros(n)
    b[-1] = slope[-1] + h[-1] * (sig[-2] + 2.0 * sig[-1])
    b[:-1] = slope - h * (sig[1:] + 2.0 * sig[:-1])
    d[:-1] = (sig[1:] - sig[:-1]) / h
    d[-1] = d[-2]
    c[:] = 3.0 * sig
    return b, c, d


def _knots(x, y, kind):
    """Validated knot arrays (n,) of a spline; ``kind`` names it in the error."""
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    if x.ndim != 1 or x.shape != y.shape or x.size < 2:
        raise ValueError(f"{kind} needs two equal-length 1-D knot arrays with at least 2 knots")
    if np.any(np.diff(x) <= 0):
        raise ValueError(f"{kind} knots must be strictly increasing")
    return x, y


def _simm_spline_pieces(x, y):
    x, y = _knots(x, y, "SimmSpline")
    b, c, d = simm_spline_coefficients(x, y)
    if x.size == 2:
        return PiecewisePolynomial([], [x[0]], [[y[0], b[0]]])
    pieces = [[y[0], b[0]]]
    pieces += [[y[i], b[i], c[i], d[i]] for i in range(x.size - 1)]
    pieces.append([y[-1], b[-1]])
    return PiecewisePolynomial(list(x), [x[0], *x[:-1], x[-1]], pieces)


@dataclasses.dataclass(frozen=True)
class Multiplier:
    """``f(x) = scale · function(x)`` (OpenSim's MultiplierFunction)."""

    function: object
    scale: float = 1.0


@dataclasses.dataclass(frozen=True)
class Product:
    """``f(x_1, …, x_n) = Π_i factors[i](x_i)``.

    Where a product is bound to several coordinates, factor ``i`` reads
    coordinate ``i``; bound to one coordinate, every factor reads it.
    """

    factors: Sequence[object]


# ------------------------------------------------------------ compilation
def _natural_spline_pieces(x, y):
    x, y = _knots(x, y, "spline")
    if x.size == 2:
        s = (y[1] - y[0]) / (x[1] - x[0])
        return PiecewisePolynomial([], [x[0]], [[y[0], s]])
    from scipy.interpolate import CubicSpline as _CS

    cs = _CS(x, y, bc_type="natural")
    c = cs.c  # (4, n-1), highest power first
    pieces = [[y[0], float(cs(x[0], 1))]]
    pieces += [[c[3, i], c[2, i], c[1, i], c[0, i]] for i in range(x.size - 1)]
    pieces.append([y[-1], float(cs(x[-1], 1))])
    anchors = [x[0], *x[:-1], x[-1]]
    return PiecewisePolynomial(list(x), anchors, pieces)


def _as_piecewise(f) -> PiecewisePolynomial:
    if isinstance(f, Constant):
        return PiecewisePolynomial([], [0.0], [[float(f.value)]])
    if isinstance(f, Linear):
        return PiecewisePolynomial([], [0.0], [[float(f.intercept), float(f.slope)]])
    if isinstance(f, Polynomial):
        c = [float(v) for v in f.coefficients][::-1] or [0.0]
        return PiecewisePolynomial([], [0.0], [c])
    if isinstance(f, CubicSpline):
        return _natural_spline_pieces(f.x, f.y)
    if isinstance(f, PiecewisePolynomial):
        return f
    if hasattr(f, "to_piecewise"):
        return f.to_piecewise()
    raise ValueError(f"unsupported function {type(f).__name__}")


def flatten(f, n_inputs: int):
    """Flatten a function spec into ``(scale, [(PiecewisePolynomial, input slot)])``."""
    if isinstance(f, Multiplier):
        scale, factors = flatten(f.function, n_inputs)
        return scale * float(f.scale), factors
    if isinstance(f, Product):
        if n_inputs not in (1, len(f.factors)):
            raise ValueError(
                f"a product of {len(f.factors)} factors is bound to {n_inputs} coordinates"
            )
        scale, out = 1.0, []
        for i, g in enumerate(f.factors):
            s, fac = flatten(g, 1)
            slot = 0 if n_inputs == 1 else i
            scale *= s
            out += [(pp, slot) for pp, _ in fac]
        return scale, out
    if n_inputs > 1:
        raise ValueError(f"{type(f).__name__} takes one coordinate, got {n_inputs}")
    return 1.0, [(_as_piecewise(f), 0)]


def _check_pp(pp: PiecewisePolynomial):
    b = np.asarray(pp.breaks, float)
    s = len(pp.coeffs)
    if len(pp.anchors) != s or b.size != s - 1:
        raise ValueError("piecewise polynomial needs len(anchors) == len(coeffs) == len(breaks)+1")
    if np.any(np.diff(b) <= 0):
        raise ValueError("breakpoints must be strictly increasing")
    vals = np.concatenate([b, np.asarray(pp.anchors, float), np.concatenate([np.asarray(c, float) for c in pp.coeffs])])
    if not np.all(np.isfinite(vals)):
        raise ValueError("function parameters must be finite")


@dataclasses.dataclass(frozen=True)
class FunctionTable:
    """All scalar functions of one stage, padded to common sizes.

    ``n_out`` functions of P factors, S segments, degree D:
    ``slot`` (n_out, P) input index per factor; ``breaks`` (n_out, P, S-1)
    padded with +inf; ``anchors`` (n_out, P, S); ``coeffs`` (n_out, P, S, D+1)
    ascending powers; ``scale`` (n_out,).

    Static layout (no cost for what is absent): ``affine`` the rows that are
    ``scale · (c₀ + c₁ (x − a))`` of one input (constants, linear functions: most joint
    functions), evaluated in closed form; ``general`` the others (splines, polynomials,
    products), evaluated on a sub-table padded only to their own sizes ``general_dims``
    (P, S, D+1); ``slots`` the static input index of every factor of every row.
    """

    slot: jax.Array
    breaks: jax.Array
    anchors: jax.Array
    coeffs: jax.Array
    scale: jax.Array
    affine: tuple = ()
    general: tuple = ()
    general_dims: tuple = (1, 1, 1)
    slots: tuple = ()


jax.tree_util.register_dataclass(FunctionTable, data_fields=["slot", "breaks", "anchors", "coeffs", "scale"],
                                 meta_fields=["affine", "general", "general_dims", "slots"])


def _layout(slot, n_factors, n_segments, degree):
    """Static layout fields of a table from per-row factor counts, segment counts and degrees."""
    affine = tuple(int(o) for o in range(len(n_factors))
                   if n_factors[o] <= 1 and n_segments[o] <= 1 and degree[o] <= 1)
    general = tuple(int(o) for o in range(len(n_factors)) if o not in set(affine))
    dims = (max([1] + [n_factors[o] for o in general]), max([1] + [n_segments[o] for o in general]),
            max([1] + [degree[o] + 1 for o in general]))
    return dict(affine=affine, general=general, general_dims=dims, slots=tuple(tuple(int(v) for v in r) for r in slot))


def take_rows(table: FunctionTable, rows) -> FunctionTable:
    """The sub-table of ``rows`` (static indices), with its static layout restricted to them."""
    rows = [int(r) for r in rows]
    ix = np.asarray(rows, np.int64)
    pos = {r: k for k, r in enumerate(rows)}
    aff = set(table.affine)
    gen = tuple(pos[r] for r in rows if r not in aff)
    return FunctionTable(table.slot[ix], table.breaks[ix], table.anchors[ix], table.coeffs[ix], table.scale[ix],
                         affine=tuple(pos[r] for r in rows if r in aff), general=gen,
                         general_dims=table.general_dims if gen else (1, 1, 1),
                         slots=tuple(table.slots[r] for r in rows))


def build_table(entries, n_in: int) -> FunctionTable:
    """``entries``: list of ``(scale, [(PiecewisePolynomial, input index)])``."""
    n_out = len(entries)
    for _, factors in entries:
        for pp, slot in factors:
            _check_pp(pp)
            if not 0 <= slot < n_in:
                raise ValueError("function input out of range")
    P = max([1] + [len(f) for _, f in entries])
    S = max([1] + [len(pp.coeffs) for _, f in entries for pp, _ in f])
    D = max([0] + [len(c) - 1 for _, f in entries for pp, _ in f for c in pp.coeffs])
    slot = np.zeros((n_out, P), np.int32)
    breaks = np.full((n_out, P, max(S - 1, 0)), np.inf)
    anchors = np.zeros((n_out, P, S))
    coeffs = np.zeros((n_out, P, S, D + 1))
    coeffs[..., 0] = 1.0  # padded factors are the constant 1
    scale = np.zeros(n_out)
    n_fac, n_seg, deg = np.zeros(n_out, int), np.zeros(n_out, int), np.zeros(n_out, int)
    for o, (sc, factors) in enumerate(entries):
        n_fac[o] = len(factors)
        n_seg[o] = max([1] + [len(pp.coeffs) for pp, _ in factors])
        deg[o] = max([0] + [len(c) - 1 for pp, _ in factors for c in pp.coeffs])
        scale[o] = sc
        for p, (pp, s) in enumerate(factors):
            slot[o, p] = s
            nb = len(pp.breaks)
            breaks[o, p, :nb] = pp.breaks
            coeffs[o, p] = 0.0
            coeffs[o, p, :, 0] = 1.0
            for k, (a, c) in enumerate(zip(pp.anchors, pp.coeffs)):
                anchors[o, p, k] = a
                coeffs[o, p, k, :] = 0.0
                coeffs[o, p, k, : len(c)] = c
            # unused trailing segments are never selected (their breaks are +inf)
    return FunctionTable(
        jnp.asarray(slot), jnp.asarray(breaks), jnp.asarray(anchors), jnp.asarray(coeffs), jnp.asarray(scale),
        **_layout(slot, n_fac, n_seg, deg),
    )


# ------------------------------------------------------------- evaluation
#: a segment index counts the breaks at or below x (S − 1 of them), so it is always one of the S segments:
#: the gathers need no out-of-bounds fill (jnp.take_along_axis's default adds masks to every one)
_IN_BOUNDS = "promise_in_bounds"


def _factor_values(table: FunctionTable, xf):
    """Value, first and second derivative of every factor at inputs ``xf`` (n_out, P)."""
    seg = jnp.sum(xf[..., None] >= table.breaks, axis=-1)
    a = jnp.take_along_axis(table.anchors, seg[..., None], axis=-1, mode=_IN_BOUNDS)[..., 0]
    c = jnp.take_along_axis(table.coeffs, seg[..., None, None], axis=-2, mode=_IN_BOUNDS)[..., 0, :]
    u = xf - a
    D = c.shape[-1] - 1
    k = jnp.arange(D + 1, dtype=u.dtype)
    powers = [jnp.ones_like(u)]
    for _ in range(D):
        powers.append(powers[-1] * u)
    pw = jnp.stack(powers, -1)  # u^0 … u^D
    v = jnp.sum(c * pw, -1)
    if D >= 1:
        dv = jnp.sum((k[1:] * c[..., 1:]) * pw[..., :-1], -1)
    else:
        dv = jnp.zeros_like(u)
    if D >= 2:
        ddv = jnp.sum((k[2:] * (k[2:] - 1) * c[..., 2:]) * pw[..., :-2], -1)
    else:
        ddv = jnp.zeros_like(u)
    return v, dv, ddv


def _affine_coeffs(table: FunctionTable):
    """``(scale, c₀, c₁, anchor)`` (n_a,) of the affine rows (c₁ = 0 for constants)."""
    r = np.asarray(table.affine, np.int64)
    c = table.coeffs[r, 0, 0]
    c1 = c[:, 1] if c.shape[-1] > 1 else jnp.zeros_like(c[:, 0])
    return table.scale[r], c[:, 0], c1, table.anchors[r, 0, 0]


def _sub_table(table: FunctionTable):
    """The general rows' arrays, sliced to their own padded sizes."""
    r = np.asarray(table.general, np.int64)
    P, S, D1 = table.general_dims
    return (table.breaks[r][:, :P, :S - 1], table.anchors[r][:, :P, :S], table.coeffs[r][:, :P, :S, :D1],
            table.scale[r], np.asarray([table.slots[o][:P] for o in table.general], np.int64).reshape(-1, P))


def _general_factors(table: FunctionTable, xf):
    """Value, first and second derivative (n_g, P) of every factor of the general rows at their inputs ``xf``."""
    breaks, anchors, coeffs, _, _ = _sub_table(table)
    return _poly_values(breaks, anchors, coeffs, xf)


def _poly_values(breaks, anchors, coeffs, xf):
    seg = jnp.sum(xf[..., None] >= breaks, axis=-1)
    a = jnp.take_along_axis(anchors, seg[..., None], axis=-1, mode=_IN_BOUNDS)[..., 0]
    c = jnp.take_along_axis(coeffs, seg[..., None, None], axis=-2, mode=_IN_BOUNDS)[..., 0, :]
    u = xf - a
    D = c.shape[-1] - 1
    v = c[..., D]
    dv = jnp.zeros_like(u)
    ddv = jnp.zeros_like(u)
    for k in range(D - 1, -1, -1):  # Horner with derivatives
        ddv = ddv * u + 2.0 * dv
        dv = dv * u + v
        v = v * u + c[..., k]
    return v, dv, ddv


def _onehot(slots, n_in):
    """Constant one-hot (…, n_in) of static input indices ``slots`` (numpy)."""
    return np.eye(n_in, dtype=np.float32)[np.asarray(slots, np.int64)] if n_in else np.zeros(np.shape(slots) + (0,), np.float32)


def _products(v, dv, ddv):
    """Products over factors (axis −1) and their first and second partial derivatives (no division)."""
    P = v.shape[-1]
    if P == 1:
        return v[..., 0], dv, ddv[..., None]
    eye = jnp.eye(P, dtype=bool)
    ex1 = jnp.prod(jnp.where(eye, 1.0, v[..., None, :]), -1)  # Π_{r≠p} f_r
    mask2 = eye[:, None, :] | eye[None, :, :]
    ex2 = jnp.prod(jnp.where(mask2, 1.0, v[..., None, None, :]), -1)  # Π_{t∉{p,r}} f_t
    g = dv * ex1
    hess = jnp.where(eye, (ddv * ex1)[..., :, None] * eye, dv[..., :, None] * dv[..., None, :] * ex2)
    return jnp.prod(v, -1), g, hess


def _assemble(table, parts):
    """Rows in table order from the affine and general parts (static permutation)."""
    order = np.asarray(table.affine + table.general, np.int64)
    perm = np.argsort(order)
    return [jnp.concatenate([a, g])[perm] for a, g in parts]


def _parts(table: FunctionTable, x, hessian=False):
    """Per-row pieces at inputs ``x`` (n_in,): affine ``(values, slopes, static slots)`` and general
    ``(values, factor gradients (n_g, P), [Hessians (n_g, P, P)], static slots (n_g, P))``."""
    s, c0, c1, a = _affine_coeffs(table)
    ia = np.asarray([table.slots[o][0] for o in table.affine], np.int64)
    _, _, _, sg, ig = _sub_table(table)
    v, dv, ddv = _general_factors(table, x[ig])
    prod, g, hess = _products(v, dv, ddv)
    aff = (s * (c0 + c1 * (x[ia] - a)), s * c1, ia)
    gen = (sg * prod, sg[:, None] * g, sg[:, None, None] * hess if hessian else None, ig)
    return aff, gen


def _chain(slope, slots, x_jac, n_in):
    """``Σ_p slope_p ∂x_{slot_p}/∂q``: rows (…, n_q) of the output Jacobian; ``x_jac=None``: ∂/∂x (one-hot)."""
    if x_jac is None:
        return jnp.sum(slope[..., None] * _onehot(slots, n_in), -2) if slope.ndim > 1 else slope[:, None] * _onehot(slots, n_in)
    if slope.ndim > 1:
        return jnp.sum(slope[..., None] * x_jac[slots], -2)
    return slope[:, None] * x_jac[slots]


def evaluate(table: FunctionTable, x, xd, xdd_bias):
    """Evaluate all functions and their time derivatives.

    Args: ``x``, ``xd`` (n_in,) inputs and their rates; ``xdd_bias`` (n_in,) the
    inputs' second time derivative at zero acceleration of the independent
    coordinates.
    Returns ``(y, jac, yd, ydd_bias)``: values (n_out,), Jacobian ∂y/∂x
    (n_out, n_in), rates ``jac @ xd`` and second time derivative at zero
    independent acceleration ``xdᵀ (∂²y/∂x²) xd + jac @ xdd_bias``.
    """
    y, yd, ydd = evaluate_rates(table, x, xd, xdd_bias)
    return y, evaluate_position(table, x)[1], yd, ydd


def evaluate_position(table: FunctionTable, x, x_jac=None):
    """Values (n_out,) and Jacobian (no rates). ``x_jac`` (n_in, n_q): the inputs' own Jacobian; the
    result is then ``∂y/∂q = ∂y/∂x · x_jac`` (n_out, n_q), formed from the static sparsity (a row
    reads one or a few inputs) without the dense ∂y/∂x; else ``∂y/∂x`` (n_out, n_in)."""
    n_in = x.shape[0]
    (ya, ga, ia), (yg, gg, _, ig) = _parts(table, x)
    return tuple(_assemble(table, [(ya, yg), (_chain(ga, ia, x_jac, n_in), _chain(gg, ig, x_jac, n_in))]))


def evaluate_rates(table: FunctionTable, x, xd, xdd_bias):
    """Values, rates and second time derivatives at zero independent acceleration (n_out,) each, as
    :func:`evaluate` but without forming the Jacobian."""
    (ya, ga, ia), (yg, gg, hg, ig) = _parts(table, x, hessian=True)
    xfd = xd[ig]
    ydg = jnp.sum(gg * xfd, -1)
    yddg = jnp.einsum("opr,op,or->o", hg, xfd, xfd) + jnp.sum(gg * xdd_bias[ig], -1)
    return tuple(_assemble(table, [(ya, yg), (ga * xd[ia], ydg), (ga * xdd_bias[ia], yddg)]))


def evaluate_values(table: FunctionTable, x):
    """Values only, (n_out,)."""
    s, c0, c1, a = _affine_coeffs(table)
    ia = np.asarray([table.slots[o][0] for o in table.affine], np.int64)
    _, _, _, sg, ig = _sub_table(table)
    v, _, _ = _general_factors(table, x[ig])
    return _assemble(table, [(s * (c0 + c1 * (x[ia] - a)), sg * jnp.prod(v, -1))])[0]


def check_function(f, where: str, n_inputs: int = 1):
    """Flatten ``f`` or raise ModelError naming ``where``."""
    try:
        scale, factors = flatten(f, n_inputs)
        for pp, _ in factors:
            _check_pp(pp)
        if not np.isfinite(scale):
            raise ValueError("scale must be finite")
    except (ValueError, TypeError) as e:
        raise ModelError(f"{where}: {e}") from None
    return scale, factors


def evaluate_univariate(table: FunctionTable, x, xd, xdd_bias):
    """Evaluate functions of one input each, with their time derivatives.

    Every function reads its own input: ``x``, ``xd``, ``xdd_bias`` (n_out,)
    are the inputs, their rates and their second time derivatives at zero
    independent acceleration (all factors of function ``o`` read ``x[o]``;
    ``table.slot`` is ignored). Cost O(n_out · P²), no (n_out, n_in) Jacobian.
    Returns ``(y, dy/dx, ẏ, ÿ_bias)``, each (n_out,), with
    ``ÿ_bias = y'' ẋ² + y' ẍ_bias``.
    """
    s, c0, c1, a = _affine_coeffs(table)
    ra, rg = np.asarray(table.affine, np.int64), np.asarray(table.general, np.int64)
    ga = s * c1
    _, _, _, sg, _ = _sub_table(table)
    P = table.general_dims[0]
    xg = x[rg]
    v, dv, ddv = _general_factors(table, jnp.broadcast_to(xg[:, None], xg.shape + (P,)))
    prod, g, hess = _products(v, dv, ddv)
    gg = sg * jnp.sum(g, -1)
    hg = sg * jnp.sum(hess, (-1, -2))
    y, d = _assemble(table, [(s * (c0 + c1 * (x[ra] - a)), sg * prod), (ga, gg)])
    h = _assemble(table, [(jnp.zeros_like(ga), hg)])[0]
    return y, d, d * xd, h * xd * xd + d * xdd_bias
