"""Type III muscles: paths that wrap over surfaces (METHOD §5.3, supplement §1.2, §2, §3).

A wrapped muscle's path is its active path-point polyline in which one
segment ``x_j → x_{j+1}`` of its PathWrap range is replaced by the shortest
path over a surface fixed on body B (:mod:`musculax.wrapping`, in surface
coordinates). The segment is chosen per state as OpenSim's GeometryPath does
for one wrap: the first segment of the range whose straight line cuts the
surface ("mandatory"), otherwise the wrapping segment with the smallest
length change. Mass points sit at arc-length fraction ``α_k`` of the whole
path (straight segments and wrapped arc alike), as for Type II.

Two modes compute the mass points (``model.wrap_groups``; :func:`set_wrap_mode`):

* **exact** — the wrapping library itself. Everything is one function
  ``g(Y)`` of world points ``Y = (path points (P), surface origin, origin +
  e_x, + e_y, + e_z)``; the last four are fixed on B, so the surface pose rides
  on ordinary point kinematics. ``J_kq = ∂g/∂Y · J_Y`` and
  ``J̇_kq q̇ = ∂g/∂Y · (J̇_Y q̇) + g''[Ẏ, Ẏ]`` by forward-mode autodiff. Any path
  (path points before, inside and after the wrap) is allowed.
* **learned** — origin–surface–insertion muscles (two path points, the
  paper's Type III) whose K mass points come from a network
  ``ˢx_k = N_k(ˢx_o, ˢx_i, r)`` (:mod:`musculax.wrapping.network`), with the
  analytic composition of METHOD §5.3 (:func:`learned_mass_points`).

Muscle length and moment arms always come from the library (closed form;
the network only supplies the mass points, i.e. the inertia). The moment arms
(``−J_Lq``, through which the tension acts and with which ``L̇ = J_Lq q̇``) are,
per ``model.wrap_forces``, the length's exact derivative ("virtual_work") or
OpenSim's (``"opensim"``): the tension along the straight pieces of the path with
the tangent points fixed on the wrap body (:class:`..wrapping.muscle_path.ForceLines`),
found in the value pass and differentiated with the pieces held fixed, so no
derivative runs through the wrapping iterations.
Exact wherever the path is smooth; the wrap/no-wrap transition and the
switch of the chosen segment are kinks (Jacobian jumps), as in OpenSim.
"""

from __future__ import annotations

import dataclasses
import warnings

import jax
import jax.numpy as jnp
import numpy as np

from .. import spatial
from ..errors import ModelError
from .points import PointSet, body_points
from ..wrapping import network as _net
from ..wrapping.geometry import midpoint_fractions
from ..wrapping.options import OUT_OF_RANGE_POLICIES, WRAP_MODES, wrap_groups
from ..wrapping.muscle_path import _frame, force_line_length, single_wrap_length, wrapped_geometry


# ------------------------------------------------------------------- groups
def _over_group(f, in_axes, *args):
    """``jax.vmap(f, in_axes)(*args)`` over a wrap group's muscles; a group of one muscle calls ``f`` on its row.

    Why: vmap's batching rules retrace every loop and conditional of the wrapping iteration (recursively,
    and once more per level of ``jvp``/``vmap`` inside), seconds of tracing per group, for a batch of one
    (arm26: TRIlong and BIClong are groups of one).
    """
    axes = in_axes if isinstance(in_axes, (tuple, list)) else (in_axes,) * len(args)
    n = {jnp.shape(jax.tree_util.tree_leaves(a)[0])[0] for a, ax in zip(args, axes) if ax == 0}
    if n != {1}:
        return jax.vmap(f, in_axes)(*args)
    rows = [jax.tree_util.tree_map(lambda x: x[0], a) if ax == 0 else a for a, ax in zip(args, axes)]
    return jax.tree_util.tree_map(lambda o: o[None], f(*rows))


def _groups(model, mode=None):
    """Static ``(kinds, quadrants, mode, muscle index array)`` per wrap group (optionally one mode)."""
    return [(k, q, md, np.asarray(ix)) for k, q, md, ix in model.wrap_groups if mode in (None, md)]


def _inputs(model, pts, ix, W):
    """Gathered ``Y`` (n,P+4W,3), its Jacobian (n,P+4W,3,nq) (``None`` for positions only) and bias, mask,
    ranges (n,W,P) of muscles ``ix`` (the group's first ``W`` wrap slots)."""
    surf, in_range, _ = pts.wrap
    F = 4 * W
    Y = jnp.concatenate([pts.x[ix], surf.x[ix, :F]], 1)
    JY = None if pts.jac is None else jnp.concatenate([pts.jac[ix], surf.jac[ix, :F]], 1)
    bY = None if pts.bias is None else jnp.concatenate([pts.bias[ix], surf.bias[ix, :F]], 1)
    return Y, JY, bY, pts.mask[ix], in_range[ix, :W]


def _geometry(model, kinds, quads, ix):
    """``g(Y, mask, in_range, dims, (sid, quadrant), alpha)`` of :func:`wrapped_geometry` for a group, with
    its sizes and ``(surface ids, traced quadrants)`` (both per muscle: vmapped with the points)."""
    W = len(kinds)

    def g(Y, m, r, d, sq, a):
        sid, quad = sq
        return wrapped_geometry(kinds, quads, model.wrap_method, Y, m, r, d, sid, a, model.wrap_arc_segments,
                                quad_ints=quad)

    return g, model.wrap_dims[ix, :W], (model.wrap_surface_id[ix, :W], model.wrap_quadrant[ix, :W])


def _value_along_q(f, Y, JY, has_aux=False):
    """``(f(Y), ∂f/∂Y · J_Y (…, nq))`` at ``Y`` (M, 3) for ``J_Y`` (M, 3, nq), in forward mode; with
    ``has_aux`` ``f`` returns ``(out, aux)`` and this ``(out, ∂out/∂Y · J_Y, aux)`` (aux not differentiated).

    Pushes forward whichever basis is smaller: J_Y's nq columns (one jvp each), or the 3M coordinate
    directions (:func:`_value_by_jacfwd`). arm26's TRIlong has 3M = 48 inputs but nq = 2: its virtual-work
    moment arms evaluate 3.3x faster that way (benchmarks/bench_wrap_paths.py, session 22; 17x when first
    measured), the same to rounding. The value is the pushforward's own primal, so ``f`` is traced once
    (arm26's position stage with physiological mass, whose program returns both: StableHLO 45 581 ->
    28 580 lines, compile 61.5 -> 27.5 s; docs/BENCHMARKS.md, session 22).
    """
    if JY.shape[-1] > Y.size:
        return _value_by_jacfwd(f, Y, JY, has_aux)
    fa = f if has_aux else (lambda y: (f(y), None))
    v, d, aux = jax.vmap(lambda t: jax.jvp(fa, (Y,), (t,), has_aux=True), in_axes=-1,
                         out_axes=(None, -1, None))(JY)
    return (v, d, aux) if has_aux else (v, d)


def _value_by_jacfwd(f, Y, JY, has_aux=False):
    """:func:`_value_along_q` by jacfwd over ``Y``'s 3M coordinates, then contracted with ``J_Y``."""
    fa = f if has_aux else (lambda y: (f(y), None))
    G, (v, aux) = jax.jacfwd(lambda y: (lambda o, a: (o, (o, a)))(*fa(y)), has_aux=True)(Y)   # (…, M, 3)
    d = jnp.tensordot(G, JY, axes=((G.ndim - 2, G.ndim - 1), (0, 1)))
    return (v, d, aux) if has_aux else (v, d)


def _length_of(model, kinds, quads, lines=False):
    """``(L, segment lengths[, ForceLines])`` of one muscle of a wrap group, a function of ``(Y, mask,
    in_range, dims, (sid, quadrant))``: :func:`single_wrap_length` for one wrap (no node bookkeeping, same
    numbers), else :func:`wrapped_geometry`."""
    method, arcs = model.wrap_method, model.wrap_arc_segments
    if len(kinds) == 1:
        return lambda Y, m, r, d, sq: single_wrap_length(kinds[0], quads[0], method, Y, m, r, d, sq[0], arcs, sq[1],
                                                         lines=lines)
    alpha = model.mp_alpha[0, :1]

    def f(Y, m, r, d, sq):
        out = wrapped_geometry(kinds, quads, method, Y, m, r, d, sq[0], alpha, arcs, quad_ints=sq[1], lines=lines)
        return out[:2] + out[3:]

    return f


def _node_bodies(model, pts, ix, W):
    """Body (n, P+2W) of each node of muscles ``ix``: path points, then each wrap slot's two tangent points."""
    wb = model.wrap_body[ix, :W]
    return jnp.concatenate([pts.wrap[2][ix], jnp.repeat(wb, 2, axis=1)], 1)


def _off_body(lines, bodies):
    """``lines`` without the pieces whose two ends are on one body (``bodies`` (P+2W,) per node): OpenSim
    applies no force along them. (For two body-fixed points the piece's length is constant, so its
    derivative vanishes anyway, except where the direction is not the current one: OpenSim's stale reads
    with several wraps, see :func:`..wrapping.muscle_path.wrapped_geometry`; and moving points.)"""
    same = bodies[lines.a] == bodies[lines.b]
    return lines._replace(u=jnp.where(same[:, None], 0.0, lines.u))


def _force_line_jacobian(lines, Y, JY, speed=False):
    """OpenSim's ``−r`` (nq,) of one muscle (``speed``: its lengthening-speed Jacobian): the gradient of
    :func:`force_line_length` in ``Y`` (one cheap backward pass) through the points' Jacobians ``J_Y`` (M, 3, nq)."""
    G = jax.grad(lambda yy: force_line_length(lines, yy, speed))(Y)
    return jnp.tensordot(G, JY, axes=((0, 1), (0, 1)))


def separate_speed_jacobian(model) -> bool:
    """Whether OpenSim's lengthening speed of some wrapped muscle is not its moment arms times ``q̇`` (static):
    "opensim" forces on OpenSim's several-wrap paths, whose pieces are read at stale locations
    (:class:`..wrapping.muscle_path.ForceLines`)."""
    return (model.wrap_forces == "opensim" and model.wrap_method == "opensim"
            and any(len(k) > 1 for k, _, _, _ in model.wrap_groups))


def wrapped_lengths(model, pts, L, JL, seg=None, with_lines=False, JS=None):
    """Replace the rows of wrapped muscles in ``L`` (nm,), ``J_Lq`` (nm,nq) [and segment lengths].

    Both modes: the library's length. ``J_Lq``, per ``model.wrap_forces``: ``∂L/∂Y · J_Y`` by forward-mode
    autodiff ("virtual_work"), or OpenSim's force lines ("opensim", :func:`_force_line_jacobian`);
    ``JL=None`` skips it (positions only). ``JS`` (nm, nq) given ("opensim" only): also fill its rows with
    the lengthening-speed Jacobian (:func:`separate_speed_jacobian`), returned after ``J_Lq``.
    ``with_lines``: also return ``[(muscle indices, ForceLines batched over them)]`` per group (for
    :func:`force_line_lengths`).
    """
    lines_out = []
    opensim = model.wrap_forces == "opensim"
    if JS is not None and not (opensim and JL is not None):
        raise ValueError("a separate lengthening-speed Jacobian exists only with wrap_forces='opensim'")
    for kinds, quads, _, ix in _groups(model):
        Y, JY, _, mask, rng = _inputs(model, pts, ix, len(kinds))
        _, dims, sid = _geometry(model, kinds, quads, ix)
        need_lines = with_lines or (opensim and JL is not None)
        g = _length_of(model, kinds, quads, lines=need_lines)
        nb = _node_bodies(model, pts, ix, len(kinds))

        def one(Yi, JYi, mi, ri, di, si, bi, g=g, need_lines=need_lines):
            f = lambda yy: g(yy, mi, ri, di, si)  # noqa: E731
            jl = js = None
            if JL is not None and not opensim:      # J_Lq (nq,), the value from the same pushforward
                Li, jl, rest = _value_along_q(lambda yy: (lambda o: (o[0], o[1:]))(f(yy)), Yi, JYi, has_aux=True)
                out = (Li,) + rest
            else:
                out = f(Yi)
            Li, sg, fl = out[0], out[1], (_off_body(out[2], bi) if need_lines else None)
            if JL is not None and opensim:
                jl = _force_line_jacobian(fl, Yi, JYi)
                js = None if JS is None else _force_line_jacobian(fl, Yi, JYi, speed=True)
            return Li, sg, jl, js, fl

        Li, si, jl, js, fl = _over_group(one, (0, None if JY is None else 0, 0, 0, 0, 0, 0), Y, JY, mask, rng, dims,
                                         sid, nb)
        L = L.at[ix].set(Li)
        if JL is not None:
            JL = JL.at[ix].set(jl)
        if JS is not None:
            JS = JS.at[ix].set(js)
        if seg is not None:
            seg = seg.at[ix].set(si)
        lines_out.append((ix, fl))
    out = (L, JL) + (() if JS is None else (JS,)) + (() if seg is None else (seg,))
    return out + (lines_out,) if with_lines else out


def force_line_lengths(model, pts, L, lines, speed=False):
    """``L`` (nm,) with the wrapped rows replaced by :func:`force_line_length` of ``lines`` (from
    :func:`wrapped_lengths` ``with_lines``) at ``pts``: no wrapping geometry, only the straight pieces, so
    that its vector–Jacobian product is OpenSim's force per point (the reverse route of "opensim" forces;
    ``speed``: of its lengthening speed)."""
    for (kinds, _, _, ix), (_, fl) in zip(_groups(model), lines):
        Y = _inputs(model, pts, ix, len(kinds))[0]
        L = L.at[ix].set(_over_group(lambda f, y: force_line_length(f, y, speed), 0, fl, Y))
    return L


def _exact_positions(model, pts, kinds, quads, ix):
    Y, _, _, mask, rng = _inputs(model, pts, ix, len(kinds))
    g, dims, sid = _geometry(model, kinds, quads, ix)
    return _over_group(lambda *a: g(*a)[2], 0, Y, mask, rng, dims, sid, model.mp_alpha[ix])


def _exact_points(model, pts, Yd_paths, Yd_surf, kinds, quads, ix, jacobian=True):
    """Exact-mode ``(x, J_kq, J̇_kq q̇)`` (n, K, …) of muscles ``ix``; ``J̇_kq q̇`` is ``None`` without velocities.

    Position: ``x = g(Y)``, ``J_kq = g'(Y) J_Y`` (push-forward of J_Y's columns). Velocity: along
    ``Y(t) = Y + t Ẏ + ½ t² J̇_Y q̇`` (the path points' motion at q̈ = 0),
    ``J̇_kq q̇ = d²/dt² g(Y(t))|₀ = g''[Ẏ, Ẏ] + g'·J̇_Y q̇``, one second-order jvp in t.
    ``jacobian=False`` (velocity stage) leaves ``J_kq`` out (``None``).
    """
    W = len(kinds)
    Y, JY, bY, mask, rng = _inputs(model, pts, ix, W)
    geo, dims, sid = _geometry(model, kinds, quads, ix)
    vel = Yd_paths is not None
    Yd = jnp.concatenate([Yd_paths[ix], Yd_surf[ix, :4 * W]], 1) if vel else None

    def one(Yi, JYi, mi, ri, di, si, a, *v):
        g = lambda yy: geo(yy, mi, ri, di, si, a)[2]              # noqa: E731
        xk, Jk = _value_along_q(g, Yi, JYi) if jacobian else (g(Yi), None)
        if not vel:
            return xk, Jk, None
        Ydi, bYi = v
        h = lambda t: g(Yi + t * Ydi + 0.5 * t * t * bYi)         # noqa: E731
        dh = lambda t: jax.jvp(h, (t,), (jnp.ones_like(t),))[1]   # noqa: E731
        return xk, Jk, jax.jvp(dh, (jnp.zeros(()),), (jnp.ones(()),))[1]

    args = (Y, JY, mask, rng, dims, sid, model.mp_alpha[ix]) + ((Yd, bY) if vel else ())
    return _over_group(one, 0, *args)


# ------------------------------------------------------------------ learned
_WARNED: set = set()


def reset_wrap_warnings():
    """Forget which muscles were already warned about (the warning is issued once per muscle)."""
    _WARNED.clear()


def _warn_out_of_range(model, kind, ix):
    """Host callback: warn once per muscle whose network inputs left the training box (supplement §3)."""
    names = [model.muscle_names[i] for i in np.asarray(ix)]
    cfg = model.wrap_nets[kind].config
    action = ("the exact wrapping library is used instead (out_of_range='fallback')"
              if model.wrap_out_of_range == "fallback" else
              "the network is used anyway; set_wrap_mode(..., out_of_range='fallback') uses the exact library")

    def cb(mask, so, si, r):
        mask, so, si, r = (np.asarray(v) for v in (mask, so, si, r))
        n = len(names)
        mask, so, si, r = mask.reshape(-1, n), so.reshape(-1, n, 3), si.reshape(-1, n, 3), r.reshape(-1, n)
        for m, name in enumerate(names):
            key = (model.muscle_names, name)
            hit = np.flatnonzero(mask[:, m])
            if key in _WARNED or hit.size == 0:
                continue
            _WARNED.add(key)
            b = hit[0]
            msg = _net.describe_out_of_range(cfg, so[b, m], si[b, m], r[b, m])
            warnings.warn(f"muscle {name!r}: inputs outside the training box of its {msg}; {action}",
                          WrapRangeWarning, stacklevel=2)

    return cb


def _report(model, kind, ix, mask, so, si, r):
    """Warn (host side) when some input is out of range; returns a 0.0 to add to an output.

    ``jax.debug.callback`` would be unrolled once per batch element under ``vmap`` (a 2000-state
    batch compiled for minutes), so this is a ``pure_callback`` with ``vmap_method="expand_dims"``
    (one call per batch) on stop-gradient inputs, kept alive by adding its exact 0.0 to the result.
    Under ``lax.cond`` an unbatched in-range evaluation skips the host round trip altogether.
    """
    if model.wrap_out_of_range == "ignore":
        return 0.0
    cb = _warn_out_of_range(model, kind, ix)

    def host(*a):
        cb(*a)
        return np.zeros(np.shape(a[0])[:-1], np.float64)  # batch dims lead the (…, n) mask

    def call(a):
        return jax.pure_callback(host, jax.ShapeDtypeStruct((), jnp.float64), *a, vmap_method="expand_dims")

    args = tuple(jax.lax.stop_gradient(v) for v in (mask, so, si, r))
    return jax.lax.cond(jnp.any(mask), call, lambda a: jnp.zeros((), jnp.float64), args)


class WrapRangeWarning(UserWarning):
    """A learned wrapping network was evaluated outside its training box (once per muscle)."""


def _learned_inputs(model, kin, pts, ix):
    """Surface pose, body-B quantities and surface-frame end points of learned muscles ``ix``
    (B's world angular velocity ``w`` is ``None`` before the kinematics' velocity stage)."""
    B = model.wrap_body[ix, 0]
    RB, pB = kin.R[B], kin.p[B]
    F = model.wrap_frame[ix, 0]
    c0, Roff = jax.vmap(_frame)(F)
    R = RB @ Roff                                                   # (n,3,3) surface → world
    p = pB + spatial.matvec(RB, c0)                                 # (n,3)
    w = None if kin.twist is None else spatial.matvec(RB, kin.twist[B][:, :3])  # world angular velocity of B
    xo, xi = pts.x[ix, 0], pts.x[ix, 1]
    so = spatial.matvec(jnp.swapaxes(R, -1, -2), xo - p)
    si = spatial.matvec(jnp.swapaxes(R, -1, -2), xi - p)
    return B, R, p, w, so, si


def _net_size(model, kind, ix):
    """The network's size input of muscles ``ix``: radius (n,), or the ellipsoid's semi-axes (n, 3)."""
    return model.wrap_dims[ix, 0] if kind == "ellipsoid" else model.wrap_dims[ix, 0, 0]


def _body_point_world(kin, B, y):
    """Kinematics of the points of bodies ``B`` (n,) coincident with world points ``y`` (n,k,3):
    ``(J, J̇ q̇, velocity)``, the last two ``None`` before the kinematics' velocity stage."""
    RB, pB = kin.R[B][:, None], kin.p[B][:, None]
    local = spatial.matvec(jnp.swapaxes(RB, -1, -2), y - pB)
    Bk = jnp.broadcast_to(B[:, None], y.shape[:2])
    bp = body_points(kin, Bk, local)
    v = None if kin.twist is None else spatial.point_velocity(kin.R[Bk], local, kin.twist[Bk])
    return bp.jac, bp.bias, v


def learned_mass_points(model, kin, pts, xd, kind, ix, *, eq24=False, curvature=True):
    """Learned-mode ``(x, J_kq, J̇_kq q̇, out-of-range mask)`` of muscles ``ix`` (n, K, …) (METHOD §5.3).

    With ``x_k = p_S + R_S N_k(ˢx_o, ˢx_i, r)`` (surface S fixed on body B, world
    angular velocity ω, ``J_B(y)`` the Jacobian of the point of B at world ``y``,
    ``u = ẋ − v_B(x)`` an end point's velocity relative to B, ``ˢẋ = R_Sᵀ u`` and
    ``A = R_S ∂N/∂ˢx R_Sᵀ``):

        J_kq = J_B(x_k) + A_o (J_o − J_B(x_o)) + A_i (J_i − J_B(x_i))          (base + origin + insertion)
        J̇_kq q̇ = b_B(x_k) + 2 ω × R_S ˢẋ_k + R_S (Ṅ_o ˢẋ_o + Ṅ_i ˢẋ_i)
                 + A_o (b_o − b_B(x_o) − 2 ω × u_o) + A_i (b_i − b_B(x_i) − 2 ω × u_i)

    ``b`` are the ``J̇ q̇`` of points (``b_B``: body-fixed), ``ˢẋ_k = ∂N/∂ˢx_o ˢẋ_o +
    ∂N/∂ˢx_i ˢẋ_i`` the true rate of the mass point's surface coordinates (METHOD
    §5.3 point 1) and ``Ṅ = d/dt ∂N/∂ˢx`` the network's curvature along the motion
    (point 2). One ``ω × R_S ˢẋ_k`` comes from the base Jacobian's rate, the other from
    ``Ȧ``. Ablations for docs/EXPERIMENTS.md: ``eq24=True`` builds the base rate from
    the velocity of a body-fixed point (supplement eq. 24: drops one ``ω × R_S ˢẋ_k``),
    ``curvature=False`` drops ``R_S Ṅ ˢẋ``.
    """
    net = model.wrap_nets[kind]
    B, R, p, w, so, si = _learned_inputs(model, kin, pts, ix)
    r = _net_size(model, kind, ix)
    vel = xd is not None
    jo, ji = pts.jac[ix, 0], pts.jac[ix, 1]
    Jend, bend, vend = _body_point_world(kin, B, pts.x[ix, :2])
    Rt = jnp.swapaxes(R, -1, -2)
    if vel:
        uo, ui = xd[ix, 0] - vend[:, 0], xd[ix, 1] - vend[:, 1]
        sdo, sdi = spatial.matvec(Rt, uo), spatial.matvec(Rt, ui)
    else:
        sdo = sdi = jnp.zeros_like(so)
    d = jax.vmap(_net.derivatives, (None, 0, 0, 0, 0, 0))(net, so, si, r, sdo, sdi)
    x = p[:, None] + jnp.einsum("nab,nkb->nka", R, d.x)
    Jk, bk, _ = _body_point_world(kin, B, x)
    Ao = jnp.einsum("nab,nkbc,ndc->nkad", R, d.dx_do, R)               # R ∂N/∂ˢx_o Rᵀ (n,K,3,3)
    Ai = jnp.einsum("nab,nkbc,ndc->nkad", R, d.dx_di, R)
    jac = Jk + Ao @ (jo - Jend[:, 0])[:, None] + Ai @ (ji - Jend[:, 1])[:, None]
    mask = jax.vmap(lambda a, b, c: _net.check_range(net.config, a, b, c).mask)(so, si, r)
    if not vel:
        return x + _report(model, kind, ix, mask, so, si, r), jac, None, mask
    bo, bi = pts.bias[ix, 0], pts.bias[ix, 1]
    rel = jnp.einsum("nab,nkb->nka", R, d.xdot)                       # R_S ˢẋ_k = ẋ_k − v_B(x_k)
    wk = w[:, None]
    bias = bk + (1.0 if eq24 else 2.0) * jnp.cross(wk, rel)
    if curvature:
        bias = bias + jnp.einsum("nab,nkb->nka", R, jnp.einsum("nkab,nb->nka", d.dx_do_dot, sdo)
                                 + jnp.einsum("nkab,nb->nka", d.dx_di_dot, sdi))
    co = bo - bend[:, 0] - 2.0 * jnp.cross(w, uo)
    ci = bi - bend[:, 1] - 2.0 * jnp.cross(w, ui)
    bias = bias + jnp.einsum("nkab,nb->nka", Ao, co) + jnp.einsum("nkab,nb->nka", Ai, ci)
    return x, jac, bias, mask


def learned_positions(model, kin, pts, kind, ix):
    """Learned-mode mass-point positions (n, K, 3) m of muscles ``ix`` and the out-of-range mask (n,)."""
    net = model.wrap_nets[kind]
    _, R, p, _, so, si = _learned_inputs(model, kin, pts, ix)
    r = _net_size(model, kind, ix)
    N = jax.vmap(_net.apply, (None, 0, 0, 0))(net, so, si, r)
    mask = jax.vmap(lambda a, b, c: _net.check_range(net.config, a, b, c).mask)(so, si, r)
    tick = _report(model, kind, ix, mask, so, si, r)
    return p[:, None] + jnp.einsum("nab,nkb->nka", R, N) + tick, mask


def _pad_K(a, K):
    """Pad the mass-point axis (1) of ``a`` to ``K`` by repeating its first entry (zero-mass padding)."""
    n = K - a.shape[1]
    return a if n == 0 else jnp.concatenate([a, jnp.repeat(a[:, :1], n, axis=1)], 1)


# ------------------------------------------------------------------ entry points
def wrapped_positions(model, kin, pts, x):
    """Replace the rows of wrapped muscles in mass-point positions ``x`` (nm,K,3)."""
    K = x.shape[1]
    for kinds, quads, mode, ix in _groups(model):
        if mode == "learned":
            xi, mask = learned_positions(model, kin, pts, kinds[0], ix)
            xi = _pad_K(xi, K)
            if model.wrap_out_of_range == "fallback":
                xi = jnp.where(mask[:, None, None], _exact_positions(model, pts, kinds, quads, ix), xi)
        else:
            xi = _exact_positions(model, pts, kinds, quads, ix)
        x = x.at[ix].set(xi)
    return x


def _group_points(model, kin, pts, Yd_paths, Yd_surf, kinds, quads, mode, ix, K, jacobian=True, **ablation):
    """``(x, J_kq or None, J̇_kq q̇ or None)`` (n, K, …) of one wrap group's muscles ``ix`` (exact or learned mode)."""
    if mode != "learned":
        return _exact_points(model, pts, Yd_paths, Yd_surf, kinds, quads, ix, jacobian)
    abl = dict(eq24="eq24" in model.wrap_ablation, curvature="curvature" not in model.wrap_ablation)
    abl.update(ablation)
    xl, jl, bl, mask = learned_mass_points(model, kin, pts, Yd_paths, kinds[0], ix, **abl)
    xi, ji = _pad_K(xl, K), _pad_K(jl, K)
    bi = None if bl is None else _pad_K(bl, K)
    if model.wrap_out_of_range == "fallback":
        xe, je, be = _exact_points(model, pts, Yd_paths, Yd_surf, kinds, quads, ix, jacobian)
        sel = lambda e, lv: None if lv is None else jnp.where(mask.reshape((-1,) + (1,) * (e.ndim - 1)), e, lv)  # noqa: E731
        xi, ji, bi = sel(xe, xi), (sel(je, ji) if jacobian else None), sel(be, bi)
    return xi, (ji if jacobian else None), bi


def wrapped_points(model, kin, pts, Yd_paths=None, Yd_surf=None, jacobian=True) -> PointSet:
    """Mass points (nm, K) of a model whose muscles are all wrapped (a :func:`~musculax.paths.muscle_subset`).

    ``pts``: the path points (with ``J̇ q̇`` for the velocity part); ``Yd_paths`` (nm,P,3) and
    ``Yd_surf`` (nm,4W,3) the path and surface-frame points' world velocities, or ``None`` for
    positions and Jacobians only (``bias`` is then ``None``); ``jacobian=False`` leaves
    ``J_kq`` out. Each wrap group is one vmap.
    """
    nm, K = model.mp_alpha.shape
    vel = Yd_paths is not None
    x = jnp.zeros((nm, K, 3), pts.x.dtype)
    jac = jnp.zeros((nm, K, 3, pts.jac.shape[-1]), pts.x.dtype) if jacobian else None
    bias = jnp.zeros((nm, K, 3), pts.x.dtype) if vel else None
    for kinds, quads, mode, ix in _groups(model):
        xi, ji, bi = _group_points(model, kin, pts, Yd_paths, Yd_surf, kinds, quads, mode, ix, K, jacobian)
        x = x.at[ix].set(xi)
        if jacobian:
            jac = jac.at[ix].set(ji)
        if vel:
            bias = bias.at[ix].set(bi)
    return PointSet(x, jac, bias)


def wrapped_mass_points(model, kin, pts, Yd_paths, Yd_surf, mp, skip_massless=False, **ablation):
    """Replace the rows of wrapped muscles in the mass-point PointSet ``mp`` (nm, K).

    ``Yd_paths`` (nm,P,3), ``Yd_surf`` (nm,4W,3): world velocities of the path and frame points.
    ``skip_massless``: leave the rows of wrapped muscles outside the inertial group
    (``model.inertial``) as they are (the dynamics never reads them). ``ablation``: ``eq24``,
    ``curvature`` of :func:`learned_mass_points` (learned rows only).
    """
    x, jac, bias = mp.x, mp.jac, mp.bias
    K = x.shape[1]
    for kinds, quads, mode, ix in _groups(model):
        if skip_massless:
            ix = np.asarray([i for i in ix if i in model.inertial], int)
            if ix.size == 0:
                continue
        xi, ji, bi = _group_points(model, kin, pts, Yd_paths, Yd_surf, kinds, quads, mode, ix, K, **ablation)
        x, jac, bias = x.at[ix].set(xi), jac.at[ix].set(ji), bias.at[ix].set(bi)
    return PointSet(x, jac, bias)


# ------------------------------------------------------------------ switching modes
def set_wrap_mode(model, mode: str = "learned", muscles=None, *, networks=None, out_of_range: str = "warn"):
    """A copy of ``model`` whose wrapped muscles use ``mode`` ("exact" or "learned").

    Args:
      muscles: names to switch (default: all wrapped muscles).
      networks: ``{surface kind: WrapNet}`` for the learned mode (default: the shipped
        pretrained network of each kind used, :func:`musculax.wrapping.network.load_pretrained`).
      out_of_range: learned mode, inputs outside a network's training box (supplement §3):
        "warn" (once per muscle, keep the network), "fallback" (warn once, use the exact
        library for those states; costs the exact mode's work too) or "ignore".

    The learned mode needs the paper's Type III muscle: origin and insertion only (no
    path points), one wrap, K mass points at the midpoint fractions with K the network's.
    Raises :class:`~musculax.ModelError` naming the muscle otherwise.
    """
    if mode not in WRAP_MODES:
        raise ModelError(f"unknown wrap mode {mode!r}; known: {', '.join(WRAP_MODES)}")
    if out_of_range not in OUT_OF_RANGE_POLICIES:
        raise ModelError(f"unknown out_of_range policy {out_of_range!r}; known: {', '.join(OUT_OF_RANGE_POLICIES)}")
    wrapped = {i for _, _, _, ix in model.wrap_groups for i in ix}
    names = model.muscle_names
    sel = set(wrapped) if muscles is None else set()
    for nme in muscles or ():
        if nme not in names:
            raise ModelError(f"unknown muscle {nme!r}")
        if names.index(nme) not in wrapped:
            raise ModelError(f"muscle {nme!r} has no wrapping surface")
        sel.add(names.index(nme))
    nets = dict(model.wrap_nets)
    mask, alpha, wmass = (np.asarray(a) for a in (model.path_mask, model.mp_alpha, model.mp_mass))
    groups = {}
    for kinds, quads, md, ix in model.wrap_groups:
        for i in ix:
            new = mode if i in sel else md
            if new == "learned" and md != "learned":
                if len(kinds) > 1:
                    raise ModelError(f"muscle {names[i]!r}: the learned wrap mode handles one wrap per muscle, "
                                     f"this one has {len(kinds)} ({', '.join(kinds)}); use mode 'exact'")
                kind = kinds[0]
                if kind not in nets:
                    if networks is not None and kind in networks:
                        nets[kind] = networks[kind]
                    elif kind in _net.SURFACES:
                        nets[kind] = _net.load_pretrained(kind)
                    else:
                        raise ModelError(f"muscle {names[i]!r}: no learned network for a {kind} (use mode 'exact')")
                if int(model.wrap_quadrant[i, 0, 1]) != 0:
                    ax, sg = (int(v) for v in model.wrap_quadrant[i, 0])
                    quad = ("-" if sg < 0 else "+") + "xyz"[ax]
                    raise ModelError(f"muscle {names[i]!r}: the wrapping networks are trained without a quadrant "
                                     f"constraint, this {kind} has quadrant {quad!r}; use mode 'exact'")
                _check_learnable(names[i], kind, nets[kind], mask[i], alpha[i], wmass[i])
            groups.setdefault((kinds, quads, new), []).append(int(i))
    if networks:
        nets.update(networks)
    return dataclasses.replace(model, wrap_groups=wrap_groups(groups),
                               wrap_nets=nets, wrap_out_of_range=out_of_range)


def _check_learnable(name, kind, net, path_mask, alpha, mass):
    cfg = net.config
    if cfg.surface != kind:
        raise ModelError(f"muscle {name!r}: the network for a {kind} was trained on a {cfg.surface}")
    if int(path_mask.sum()) != 2:
        raise ModelError(f"muscle {name!r}: the learned wrap mode needs origin and insertion only "
                         f"(this path has {int(path_mask.sum())} points); use mode 'exact'")
    K = cfg.K
    valid = np.ones(alpha.shape, bool) if not mass.any() else mass > 0
    k_muscle = int(valid.sum()) if mass.any() else None
    a = alpha[:K]
    if (k_muscle is not None and k_muscle != K) or not np.allclose(a, np.asarray(midpoint_fractions(K)), atol=1e-12):
        raise ModelError(f"muscle {name!r}: the {kind} network gives K = {K} mass points at the midpoint fractions; "
                         f"this muscle has {k_muscle if k_muscle is not None else len(alpha)} at {np.round(alpha, 4)}")
