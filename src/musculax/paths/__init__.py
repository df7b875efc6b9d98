"""Musculotendon paths: path-point kinematics, lengths, moment arms, mass points.

Stage 2 of the pipeline (METHOD §4–§5): from a :class:`~musculax.kinematics.Kinematics`
record, the world positions of every muscle's path points and their Jacobians (and, once the
kinematics has its velocity stage, their ``J̇ q̇``), then the muscle lengths ``L(q)``, ``J_Lq``
and the mass points ``x_k``, ``J_kq``, ``J̇_kq q̇``, all muscles of a kind at once (padded
arrays, no loop over muscles).

No cost for what is absent: muscles are partitioned statically by path kind
(``model.muscle_kinds``: straight, polyline, wrapped) and :func:`muscle_subset` gives the
sub-model of some of them, padded only to their own number of path points, wrap slots and
special points. :func:`path_lengths` evaluates each kind once; the dynamics asks only for the
inertial muscles' mass points (``model.inertial``).

Special path points (OpenSim's): a *moving* point's body-frame location is a
function of coordinates (:class:`~musculax.model.MovingPathPoint`), which adds
``R ∂l/∂q`` to its Jacobian and ``R (2 ω × l̇ + l̈)`` to ``J̇ q̇``; a
*conditional* point (:class:`~musculax.model.ConditionalPathPoint`) is part
of the path only while its coordinate lies in its range. Inactive points are
moved behind the active ones at run time (a stable partition), so they are
padding for every consumer; ``PointSet.mask`` is the run-time mask. A point
switching on or off makes the length, ``J_Lq`` and, for inertial muscles,
the mass points and the mass matrix discontinuous, as in OpenSim.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from .. import spatial
from ..joints.functions import evaluate_univariate, take_rows
from ..kinematics import Kinematics, _batch, forward_kinematics, kinematics_position, one_state_at_a_time
from .points import PointSet, body_points
from .straight import straight_mass_points
from .viapoints import autodiff_mass_points, closed_form_points, viapoint_mass_points
from .wrapped import force_line_lengths, separate_speed_jacobian, wrapped_lengths, wrapped_mass_points, wrapped_points, wrapped_positions
from ..packing import model_function

MASS_POINT_METHODS = ("analytic", "autodiff")
MUSCLE_KINDS = ("straight", "polyline", "wrapped")

CONDITIONAL_TOLERANCE = 1e-5  # rad or m: OpenSim's ConditionalPathPoint::isActive slack on both bounds


# ------------------------------------------------------------------ muscle subsets
def kind_rows(model, rows=None):
    """``[(kind, rows)]`` (static tuples of muscle indices, ascending) of ``rows`` (default: all), by path kind."""
    rows = range(model.n_muscles) if rows is None else rows
    out = []
    for kind in MUSCLE_KINDS:
        r = tuple(int(i) for i in rows if model.muscle_kinds[i] == kind)
        if r:
            out.append((kind, r))
    return out


def muscle_subset(model, rows):
    """The model restricted to the muscles ``rows`` (static sequence of indices, ascending).

    Muscle arrays are gathered and padded only to what the subset needs (path points, wrap
    slots); static metadata (names, kinds, flags, wrap groups, inertial set) is remapped. Bodies
    and joints are shared, so kinematics records of ``model`` serve the subset. Gradients with
    respect to the model's muscle arrays flow through the gathers.
    """
    rows = tuple(int(i) for i in rows)
    nm = model.n_muscles
    if rows == tuple(range(nm)) and max(model.muscle_points, default=2) == model.path_mask.shape[1]:
        return model
    ix = np.asarray(rows, np.int64).reshape(-1)
    P0, W0 = model.path_mask.shape[1], model.wrap_body.shape[1]
    P = max([2] + [model.muscle_points[i] for i in rows])
    pos = {m: k for k, m in enumerate(rows)}
    groups, W = [], 1
    for kinds, quads, mode, members in model.wrap_groups:
        mem = tuple(pos[i] for i in members if i in pos)
        if mem:
            groups.append((kinds, quads, mode, mem))
            W = max(W, len(kinds))
    W = min(W, W0)
    flags = set()
    for i in rows:
        flags.update(model.muscle_point_flags[i])
    if groups:
        flags.add("wrap")
    # the subset's rows of the moving-point functions (3 per moving point, in moving_points order; row 0 stands in
    # for an empty table, which a subset without moving points never evaluates)
    mrows = [3 * j + a for j, f in enumerate(model.moving_points) if f // P0 in pos for a in range(3)] or [0]
    t = lambda a: a[ix][:, :P]  # noqa: E731
    return dataclasses.replace(
        model,
        path_body=t(model.path_body), path_location=t(model.path_location), path_mask=t(model.path_mask),
        path_cond_coord=t(model.path_cond_coord), path_cond_lower=t(model.path_cond_lower),
        path_cond_upper=t(model.path_cond_upper), path_move_R=t(model.path_move_R),
        path_move_coord=t(model.path_move_coord), path_move_lower=t(model.path_move_lower),
        path_move_upper=t(model.path_move_upper), path_move_fn=take_rows(model.path_move_fn, mrows),
        mp_alpha=model.mp_alpha[ix], mp_mass=model.mp_mass[ix],
        max_isometric_force=model.max_isometric_force[ix], optimal_fiber_length=model.optimal_fiber_length[ix],
        tendon_slack_length=model.tendon_slack_length[ix], pennation_angle=model.pennation_angle[ix],
        wrap_body=model.wrap_body[ix][:, :W], wrap_frame=model.wrap_frame[ix][:, :W],
        wrap_dims=model.wrap_dims[ix][:, :W], wrap_range=model.wrap_range[ix][:, :W, :P],
        wrap_surface_id=model.wrap_surface_id[ix][:, :W], wrap_quadrant=model.wrap_quadrant[ix][:, :W],
        muscle_names=tuple(model.muscle_names[i] for i in rows),
        muscle_kinds=tuple(model.muscle_kinds[i] for i in rows),
        muscle_points=tuple(model.muscle_points[i] for i in rows),
        muscle_point_flags=tuple(model.muscle_point_flags[i] for i in rows),
        moving_points=tuple(pos[f // P0] * P + f % P0 for f in model.moving_points if f // P0 in pos),
        inertial=tuple(pos[i] for i in model.inertial if i in pos),
        wrap_groups=tuple(groups), path_flags=tuple(sorted(flags)),
    )


# ------------------------------------------------------------------ path points
def _moving_locations(model, kin: Kinematics):
    """Body-frame locations of all path points and the moving points' derivatives (METHOD §5.2 ext.).

    A moving point's location is ``l = l₀ + R_F f(c)``, ``f_a`` a function of
    the coordinate ``c_a = clamp(q_all[i_a], lo_a, hi_a)`` (OpenSim clamps to the
    coordinate's range: outside it the point stands still). Only the ``M`` moving points
    (``model.moving_points``, static) are evaluated. Returns ``l`` (nm,P,3) m for all points, and
    for the moving ones ``∂l/∂q`` (M,3,nq) and, with the kinematics' velocity stage, ``l̇`` (M,3)
    and ``l̈`` at ``q̈ = 0`` (M,3) (else ``None``).
    """
    i = _moving_rows(model, model.path_move_coord)
    lo, hi = _moving_rows(model, model.path_move_lower), _moving_rows(model, model.path_move_upper)
    qa = kin.q_all[i]
    inside = (qa >= lo) & (qa <= hi)
    c = jnp.clip(qa, lo, hi)
    vel = kin.qd_all is not None
    cd = jnp.where(inside, kin.qd_all[i], 0.0) if vel else jnp.zeros_like(c)
    cdd = jnp.where(inside, kin.qdd_all[i], 0.0) if vel else jnp.zeros_like(c)
    table = model.path_move_fn  # 3 rows per moving point, in moving_points order
    f, df, fd, fdd = (v.reshape(-1, 3) for v in
                      evaluate_univariate(table, c.reshape(-1), cd.reshape(-1), cdd.reshape(-1)))
    dfdq = jnp.where(inside[..., None], df[..., None] * kin.jac_all[i], 0.0)  # (M,3,nq)
    Rf = _moving_rows(model, model.path_move_R)
    loc = _at_moving(model, model.path_location, spatial.matvec(Rf, f))
    if not vel:
        return loc, Rf @ dfdq, None, None
    return loc, Rf @ dfdq, spatial.matvec(Rf, fd), spatial.matvec(Rf, fdd)


def _moving_rows(model, x):
    """The moving points' rows (M, …) of a per-point array ``x`` (nm, P, …)."""
    return x.reshape((-1,) + x.shape[2:])[np.asarray(model.moving_points, np.int64)]


def _at_moving(model, x, dx):
    """``x`` (nm, P, …) with ``dx`` (M, …) added at the moving points."""
    nm, P = x.shape[:2]
    k = np.asarray(model.moving_points, np.int64)
    return x.reshape((nm * P,) + x.shape[2:]).at[k].add(dx).reshape(x.shape)


def path_activity(model, kin: Kinematics):
    """Which path points are part of the path now, (nm, P) bool, in the model's point order.

    The static padding mask AND, for conditional points,
    ``lower − 1e-5 ≤ q_all[c] ≤ upper + 1e-5`` (OpenSim's rule).
    """
    if "conditional" not in model.path_flags:
        return model.path_mask
    v = kin.q_all[model.path_cond_coord]
    tol = CONDITIONAL_TOLERANCE
    return model.path_mask & (v >= model.path_cond_lower - tol) & (v <= model.path_cond_upper + tol)


def path_activity_at(model, q):
    """:func:`path_activity` at ``q`` (nq,)."""
    return path_activity(model, kinematics_position(model, q))


def _path_kinematics(model, kin: Kinematics):
    """Path points (PointSet with run-time ``mask``) and their world velocities (nm, P, 3).

    Moving points add ``R ∂l/∂q`` to the Jacobian, ``R l̇`` to the velocity and
    ``R (2 ω × l̇ + l̈)`` to ``J̇ q̇`` (``ω`` body angular velocity; from
    ``ẍ = d²/dt² (p + R l)`` with ``Ṙ = R[ω]``). Velocities and ``J̇ q̇`` need the
    kinematics' velocity stage (else ``None``).

    Conditional points: inactive points are moved behind the active ones by a
    stable partition of the activity, so every consumer (lengths, Type II chain,
    closed form) sees "valid points first" exactly as for padding, and an
    inactive point *is* padding. The permutation is integer data: it carries
    no derivative, so J and J̇ q̇ are those of the current active polyline.
    Switching a point on or off makes the path, its Jacobian and (inertial
    muscles) the mass points and mass matrix jump, as in OpenSim.
    """
    b = model.path_body
    R = kin.R[b]
    vel = kin.twist is not None
    if "moving" in model.path_flags:
        loc, dloc, locd, locdd = _moving_locations(model, kin)
        pts = body_points(kin, b, loc)
        Rk = _moving_rows(model, R)
        bias, xd = None, None
        if vel:
            tw = kin.twist[b]
            twk = _moving_rows(model, tw)
            bias = _at_moving(model, pts.bias, spatial.matvec(Rk, 2.0 * jnp.cross(twk[..., :3], locd) + locdd))
            xd = _at_moving(model, spatial.point_velocity(R, loc, tw), spatial.matvec(Rk, locd))
        pts = PointSet(pts.x, _at_moving(model, pts.jac, Rk @ dloc), bias)
    else:
        pts = body_points(kin, b, model.path_location)
        xd = spatial.point_velocity(R, model.path_location, kin.twist[b]) if vel else None
    active = path_activity(model, kin)
    if "conditional" not in model.path_flags:
        return PointSet(pts.x, pts.jac, pts.bias, active, _surface_points(model, kin, None)), xd
    take, order = _active_first(model, active)  # active first, original order kept
    return (PointSet(take(pts.x), take(pts.jac), take(pts.bias), take(active), _surface_points(model, kin, order)),
            take(xd))


def _surface_frame_points(model):
    """Bodies (nm, 4W) and body-fixed locations (nm, 4W, 3) of every wrap slot's 4 frame points."""
    nm, W = model.wrap_body.shape
    b = jnp.broadcast_to(model.wrap_body[:, :, None], (nm, W, 4)).reshape(nm, 4 * W)
    return b, model.wrap_frame.reshape(nm, 4 * W, 3)


def surface_point_velocities(model, kin: Kinematics):
    """World velocities (nm, 4W, 3) of every wrap slot's surface-frame points (velocity stage)."""
    b, loc = _surface_frame_points(model)
    return spatial.point_velocity(kin.R[b], loc, kin.twist[b])


def _surface_points(model, kin: Kinematics, order):
    """``(surface frame PointSet (nm,4W), PathWrap ranges (nm,W,P), path-point bodies (nm,P))`` for wrapped
    models, else ``None``.

    ``order`` (nm, P): the active-first permutation of the path points (None: model order)."""
    if "wrap" not in model.path_flags:
        return None
    return (body_points(kin, *_surface_frame_points(model)),) + _wrap_ranges_and_bodies(model, order)


def _wrap_ranges_and_bodies(model, order):
    """PathWrap ranges (nm, W, P) and path-point bodies (nm, P) in the order of the points (``order``: the
    active-first permutation, None: model order)."""
    rng, body = model.wrap_range, model.path_body
    if order is not None:
        rng = jnp.take_along_axis(rng, order[:, None, :], axis=2, mode="promise_in_bounds")  # a permutation
        body = jnp.take_along_axis(body, order, axis=1, mode="promise_in_bounds")
    return rng, body


def path_points(model, kin: Kinematics) -> PointSet:
    """All path points of all muscles, (nm, P), with the run-time mask ``mask``.

    The points that are part of the path now come first, in path order
    (inactive conditional points are moved behind them, next to the padding;
    without conditional points this is the model's order). Padded points
    repeat body 0 at the origin.
    """
    return _path_kinematics(model, kin)[0]


def path_point_velocities(model, kin: Kinematics):
    """World velocities of all path points, (nm, P, 3) m/s, in :func:`path_points` order."""
    return _path_kinematics(model, kin)[1]


# ------------------------------------------------------------------ lengths
def _mask(model, pts: PointSet):
    return model.path_mask if pts.mask is None else pts.mask


def _segments(mask, x):
    """Segment vectors (nm, P-1, 3), lengths (nm, P-1), masked to 0 past the insertion."""
    d = x[:, 1:] - x[:, :-1]
    l2 = jnp.sum(d * d, -1)
    valid = mask[:, 1:]
    # safe norm: padded segments, and segments that collapse at run time, have zero
    # length and must not produce NaN gradients (a collapsed segment gets J = 0, finite)
    pos = valid & (l2 > 0)
    lsafe = jnp.sqrt(jnp.where(pos, l2, 1.0))
    return d, jnp.where(pos, lsafe, 0.0), pos


def lengths_from_points(model, pts: PointSet, jacobian: bool = True, speed: bool = False):
    """Muscle–tendon lengths ``L`` (nm,) and ``J_Lq`` (nm, nq) (``None`` unless ``jacobian``),
    ``L̇ = J_Lq q̇``, over the active points (METHOD §6); wrapped rows from :mod:`.wrapped`.
    ``speed``: also the lengthening-speed Jacobian (:func:`.wrapped.separate_speed_jacobian`; ``J_Lq``
    itself where it is the same).

    The forward route, from the points' own Jacobians (``pts.jac``): the pipeline uses the reverse route of
    :func:`path_lengths`, which gives the same numbers; this one stays as its independent check."""
    d, l, valid = _segments(_mask(model, pts), pts.x)
    L, JL = jnp.sum(l, -1), None
    if jacobian:
        u = jnp.where(valid[..., None], d / jnp.where(valid, l, 1.0)[..., None], 0.0)
        JL = jnp.einsum("msi,msiq->mq", u, pts.jac[:, 1:] - pts.jac[:, :-1])
    JS = JL
    if "wrap" in model.path_flags:  # Type III rows (METHOD §5.3, exact mode)
        if speed and jacobian and separate_speed_jacobian(model):
            L, JL, JS = wrapped_lengths(model, pts, L, JL, JS=JL)
        else:
            L, JL = wrapped_lengths(model, pts, L, JL)
            JS = JL
    return (L, JL, JS) if speed else (L, JL)


def _stable_partition(active):
    """``jnp.argsort(~active, axis=1, stable=True)`` for a bool (nm, P), counted instead of sorted.

    Each point's place is the number of active points before it (active points) or the number of active
    points plus the inactive ones before it (inactive points); the order is that map's inverse. XLA:CPU does
    not compile a while loop holding a ``sort`` as one function (its small-while-loop hoisting), and the
    conditional points are ordered at every stage of a step."""
    a = active.astype(jnp.int32)
    place = jnp.where(active, jnp.cumsum(a, axis=1) - 1,
                      jnp.sum(a, axis=1, keepdims=True) + jnp.cumsum(1 - a, axis=1) - 1)
    i = jnp.arange(active.shape[1], dtype=jnp.int32)
    return jnp.sum(jnp.where(place[:, None, :] == i[None, :, None], i[None, None, :], 0), axis=2)


def _active_first(model, active):
    """``(take, order)``: ``take(a)`` reorders axis 1 of per-point arrays (nm, P, …) active points first
    (stable), ``order`` (nm, P) is that permutation; ``None`` without conditional points (the model's order
    is already active first)."""
    if "conditional" not in model.path_flags:
        return None
    order = _stable_partition(active)

    def take(a):
        return None if a is None else jnp.take_along_axis(a, order.reshape(order.shape + (1,) * (a.ndim - 2)), axis=1,
                                                          mode="promise_in_bounds")  # a permutation

    return take, order


def _lengths_of_points(model, X, Xs, active, lines=None, with_lines=False, speed=False):
    """Lengths (nm,) m from world points in the model's order: path points ``X`` (nm, P, 3), wrap-frame
    points ``Xs`` (nm, 4W, 3) (wrapped models), run-time activity ``active`` (nm, P) bool.

    ``with_lines``: also return the wrapped muscles' OpenSim force lines (:func:`.wrapped.wrapped_lengths`);
    ``lines`` given: the wrapped rows are :func:`.wrapped.force_line_lengths` of them instead (no wrapping;
    ``speed``: their lengthening-speed version)."""
    perm = _active_first(model, active)
    wrap = "wrap" in model.path_flags
    order = None
    if perm is not None:
        take, order = perm
        X, active = take(X), take(active)
    pts = PointSet(X, None, None, active, (PointSet(Xs),) + _wrap_ranges_and_bodies(model, order) if wrap else None)
    _, l, _ = _segments(active, X)
    L = jnp.sum(l, -1)
    if not wrap:
        return (L, []) if with_lines else L
    if lines is not None:
        return force_line_lengths(model, pts, L, lines, speed)
    out = wrapped_lengths(model, pts, L, None, with_lines=with_lines)
    return (out[0], out[2]) if with_lines else out[0]


#: largest nm · nb · 6 · nq whose body-wrench pull-back (:func:`_pull_back`) is formed elementwise
SMALL_PULL_BACK = 4096


def _pull_back(kin: Kinematics, body, loc, G):
    """``Σ_p G_pᵀ J_p`` (nm, nq) for points fixed on bodies ``body`` (nm, Q) at body-frame ``loc`` (nm, Q, 3),
    world forces ``G`` (nm, Q, 3); also the forces in body coordinates ``Rᵀ G`` (nm, Q, 3).

    ``J_p = R Γ(l) J_b`` (METHOD §2), so ``Gᵀ J_p = wᵀ J_b`` with the body wrench ``w = Γ(l)ᵀ Rᵀ G = (l × Rᵀ G,
    Rᵀ G)``: the wrenches are summed per body and meet the body Jacobians once (no (3, nq) Jacobian per point).
    """
    gb = spatial.matvec(jnp.swapaxes(kin.R[body], -1, -2), G)
    w = jnp.concatenate([jnp.cross(loc, gb), gb], -1)
    nm = body.shape[0]
    Wb = jnp.zeros((nm, kin.jac.shape[0], 6), G.dtype).at[jnp.arange(nm)[:, None], body].add(w)
    if Wb.size * kin.jac.shape[-1] <= SMALL_PULL_BACK:
        # products and one sum, not a GEMM: XLA:CPU calls a library for this (nm, 6 nb) x (6 nb, nq) product,
        # and a library call keeps a step's while loop from being compiled as one function
        return jnp.sum(Wb[..., None] * kin.jac[None], axis=(1, 2)), gb
    return jnp.einsum("mbj,bjq->mq", Wb, kin.jac), gb


#: up to this many coordinates ``J_Lq`` is pushed forward (nq tangents through the path, from the points'
#: Jacobians); above it, pulled back in reverse mode (one backward pass, whose cost does not grow with nq)
FORWARD_NQ = 4


def _lengths_and_jacobian_of(model, kin: Kinematics, jacobian: bool = True, route: str | None = None,
                             speed: bool = False):
    """``(L (nm,) m, J_Lq (nm, nq) or None[, lengthening-speed Jacobian])`` of a sub-model (one path kind).

    ``route``: "forward" (:func:`lengths_from_points`) or "reverse" (below); default forward for models
    with at most :data:`FORWARD_NQ` coordinates, else reverse.

    ``L`` is a function of world points (path points, wrap-frame points); one vector–Jacobian product gives
    every muscle's ``∂L/∂x`` per point (each ``L_m`` depends on its own points only), which
    :func:`_pull_back` turns into ``J_Lq`` through the body Jacobians. Moving points add ``(Rᵀ G)ᵀ ∂l/∂q``.
    Same numbers as the forward route (:func:`lengths_from_points` on :func:`path_points`) to rounding, at
    the cost of one backward pass instead of ``nq`` tangents and no per-point Jacobians.
    """
    route = route or ("forward" if model.nq <= FORWARD_NQ else "reverse")
    if route not in ("forward", "reverse"):
        raise ValueError(f"unknown route {route!r}; known: forward, reverse")
    if jacobian and route == "forward":
        return lengths_from_points(model, path_points(model, kin), speed=speed)
    b = model.path_body
    if "moving" in model.path_flags:
        loc, dloc, _, _ = _moving_locations(model, kin)
    else:
        loc, dloc = model.path_location, None
    X = spatial.matvec(kin.R[b], loc) + kin.p[b]
    active = path_activity(model, kin)
    wrap = "wrap" in model.path_flags
    if wrap:
        bs, ls = _surface_frame_points(model)
        Xs = spatial.matvec(kin.R[bs], ls) + kin.p[bs]
    else:
        Xs = jnp.zeros((b.shape[0], 0, 3), X.dtype)
    if not jacobian:
        return (_lengths_of_points(model, X, Xs, active), None) + ((None,) if speed else ())

    def jacobian_of(back):
        G, Gs = back(jnp.ones_like(L))
        J, gb = _pull_back(kin, b, loc, G)
        if dloc is not None:
            muscle = np.asarray(model.moving_points, np.int64) // b.shape[1]
            J = J.at[muscle].add(jnp.einsum("ki,kiq->kq", _moving_rows(model, gb), dloc))
        if wrap:
            J = J + _pull_back(kin, bs, ls, Gs)[0]
        return J

    JS = None
    if wrap and model.wrap_forces == "opensim":
        # OpenSim's force lines: the wrapping is evaluated once for values (L and the lines); the backward
        # pass runs through the straight pieces only
        L, lines = _lengths_of_points(model, X, Xs, active, with_lines=True)
        _, back = jax.vjp(lambda x, xs: _lengths_of_points(model, x, xs, active, lines=lines), X, Xs)
        if speed and separate_speed_jacobian(model):
            JS = jacobian_of(jax.vjp(lambda x, xs: _lengths_of_points(model, x, xs, active, lines=lines, speed=True),
                                     X, Xs)[1])
    else:
        L, back = jax.vjp(lambda x, xs: _lengths_of_points(model, x, xs, active), X, Xs)
    JL = jacobian_of(back)
    if not speed:
        return L, JL
    return L, JL, JL if JS is None else JS


def path_lengths(model, kin: Kinematics, jacobian: bool = True, route: str | None = None, speed: bool = False):
    """``(L (nm,) m, J_Lq (nm, nq) or None)`` of all muscles, each path kind evaluated once on its own
    sub-model (:func:`muscle_subset`); ``route`` of ``J_Lq``: see :func:`_lengths_and_jacobian_of`.

    ``speed``: also return the Jacobian of the lengthening speed, ``L̇ = J_s q̇`` (nm, nq): ``J_Lq`` itself
    (the same array) except where OpenSim's lengthening speed is not its moment arms times ``q̇``
    (:func:`.wrapped.separate_speed_jacobian`)."""
    groups = kind_rows(model)
    if speed and not (jacobian and separate_speed_jacobian(model)):
        L, JL = path_lengths(model, kin, jacobian, route)
        return L, JL, JL
    parts = [(rows, _lengths_and_jacobian_of(muscle_subset(model, rows), kin, jacobian, route, speed))
             for _, rows in groups]
    if len(parts) == 1:
        return parts[0][1]
    L = jnp.zeros(model.n_muscles, kin.p.dtype)
    JL = jnp.zeros((model.n_muscles, model.nq), kin.p.dtype) if jacobian else None
    JS = JL
    for rows, part in parts:
        ix = np.asarray(rows)
        L = L.at[ix].set(part[0])
        if jacobian:
            JL = JL.at[ix].set(part[1])
            if speed:
                JS = JS.at[ix].set(part[2])
    return (L, JL, JS) if speed else (L, JL)


def muscle_lengths_and_segments(model, q):
    """``(L (nm,), segment lengths (nm, P-1))`` at ``q`` (positions only).

    Segment ``k`` joins the ``k``-th and ``k+1``-th *active* points (see :func:`path_points`)."""
    kin = kinematics_position(model, q)
    pts = path_points(model, kin)
    _, l, _ = _segments(pts.mask, pts.x)
    L = jnp.sum(l, -1)
    if "wrap" in model.path_flags:  # the wrapped segment's length is its wrapped length
        L, _, l = wrapped_lengths(model, pts, L, None, l)
    return L, l


@model_function
def muscle_lengths(model, q):
    """Path lengths of all muscles, (…, nm) m. Accepts leading batch dimensions."""
    return _batch(lambda qq: path_lengths(model, kinematics_position(model, qq), jacobian=False)[0], q, model=model,
                  per_state=one_state_at_a_time(model))


def _lengths_and_jacobian(model, q):
    """``(L (nm,), J_Lq (nm, nq))`` at one configuration ``q`` (nq,)."""
    return path_lengths(model, kinematics_position(model, q))


@model_function
def length_jacobian(model, q):
    """``J_Lq`` (…, nm, nq): ``∂L/∂q``, except for wrapped muscles of a model with ``wrap_forces="opensim"``
    (OpenSim's force lines, whose ``−J_Lq`` is OpenSim's ``computeMomentArm``). ``L̇ = J_Lq q̇`` and the
    muscles' generalized force ``−J_Lqᵀ T`` both use it."""
    return _batch(lambda qq: _lengths_and_jacobian(model, qq)[1], q, model=model, per_state=one_state_at_a_time(model))


@model_function
def moment_arms(model, q):
    """Moment arms ``r = −J_Lq`` (…, nm, nq) in m (rotational) or dimensionless (translational), OpenSim's sign:
    ``−∂L/∂q``, or OpenSim's own for wrapped muscles with ``wrap_forces="opensim"`` (:func:`length_jacobian`)."""
    return -length_jacobian(model, q)


@model_function
def lengths_and_moment_arms(model, q):
    """``(L (…, nm) m, r = −J_Lq (…, nm, nq))`` (:func:`moment_arms`) in one evaluation of the paths (cheaper than calling
    :func:`muscle_lengths` and :func:`moment_arms`, which each evaluate them)."""

    def one(qq):
        L, JL = _lengths_and_jacobian(model, qq)
        return L, -JL

    return _batch(one, q, model=model, per_state=one_state_at_a_time(model))


# ------------------------------------------------------------------ mass points
def kind_mass_points(model, kind, kin: Kinematics, method: str | None = None, jacobian: bool = True) -> PointSet:
    """Mass points (n, K) of a sub-model whose muscles are all of path ``kind`` (METHOD §4–§5).

    ``x_k``, ``J_kq`` (unless ``jacobian`` is False: the velocity stage, which has it already),
    and ``J̇_kq q̇`` when ``kin`` has its velocity stage. "straight": the
    Type I blend (§5.1); "polyline": the Type II chain of :mod:`.viapoints`, ``method``
    "analytic" (supplement eqs. 1–21) or "autodiff" (of the closed form, §5.2), default
    ``model.mass_point_method``; "wrapped": :mod:`.wrapped` (exact or learned mode).
    """
    pts, xd = _path_kinematics(model, kin)
    if kind == "straight":
        return straight_mass_points(model.mp_alpha, pts)
    if kind == "polyline":
        method = method or model.mass_point_method
        if method not in MASS_POINT_METHODS:
            raise ValueError(f"unknown mass-point method {method!r}; known: {', '.join(MASS_POINT_METHODS)}")
        fn = viapoint_mass_points if method == "analytic" else autodiff_mass_points
        return fn(pts.mask, model.mp_alpha, pts, xd, jacobian)
    xd_s = surface_point_velocities(model, kin) if xd is not None else None
    return wrapped_points(model, kin, pts, xd, xd_s, jacobian)


def mass_points(model, kin: Kinematics, method: str | None = None, skip_massless: bool = False) -> PointSet:
    """Mass-point kinematics of all muscles, (nm, K): ``x_k``, ``J_kq``, ``J̇_kq q̇`` (METHOD §4–§5).

    Paths of two points only (P = 2) take the Type I formula. Otherwise the
    Type II chain of :mod:`.viapoints`: ``method`` "analytic" (supplement eqs.
    1–21) or "autodiff" (forward-mode autodiff of the closed form, METHOD
    §5.2); default ``model.mass_point_method``. Both give the same numbers to
    rounding; docs/BENCHMARKS.md says which is faster. Wrapped (Type III)
    muscles: :mod:`.wrapped` (exact or learned mode); ``skip_massless`` leaves
    the rows of wrapped muscles outside the inertial group as their unwrapped
    chain (the dynamics never reads them). The dynamics itself evaluates each
    kind of inertial muscle on its own (:func:`kind_mass_points`).
    """
    if kin.twist is None:
        raise ValueError("mass_points needs the kinematics' velocity stage (forward_kinematics with qd)")
    pts, xd = _path_kinematics(model, kin)
    if model.path_mask.shape[1] == 2:
        mp = straight_mass_points(model.mp_alpha, pts)
    else:
        method = method or model.mass_point_method
        if method not in MASS_POINT_METHODS:
            raise ValueError(f"unknown mass-point method {method!r}; known: {', '.join(MASS_POINT_METHODS)}")
        fn = viapoint_mass_points if method == "analytic" else autodiff_mass_points
        # the chain runs over the active points (inactive conditional points act as padding)
        mp = fn(pts.mask, model.mp_alpha, pts, xd)
    if "wrap" in model.path_flags:
        # Type III rows: exact (autodiff of the library) or learned (METHOD §5.3 composition)
        mp = wrapped_mass_points(model, kin, pts, xd, surface_point_velocities(model, kin), mp, skip_massless)
    return mp


def mass_point_x(model, kin: Kinematics):
    """Mass-point positions (nm, K, 3) m from a kinematics record, by the closed form (METHOD §5.1–§5.2)."""
    pts = path_points(model, kin)
    x = pts.x
    if model.path_mask.shape[1] == 2:
        a = model.mp_alpha[..., None]
        xk = (1 - a) * x[:, None, 0] + a * x[:, None, 1]
    else:
        xk = closed_form_points(pts.mask, model.mp_alpha, x)
    if "wrap" in model.path_flags:  # Type III rows: arc-length fractions of the wrapped path
        xk = wrapped_positions(model, kin, pts, xk)
    return xk


@model_function
def closed_form_mass_points(model, q):
    """Mass-point positions (…, nm, K, 3) m by the closed form: each at arc-length fraction α_k of its path (METHOD §5.2)."""
    return _batch(lambda qq: mass_point_x(model, kinematics_position(model, qq)), q, model=model)


@model_function
def mass_point_positions(model, q):
    """World positions of every muscle's mass points, (…, nm, K, 3) m.

    Padded entries (muscles with fewer than K points) have zero mass in
    ``model.mp_mass``. Computed by the closed form (METHOD §5.2), whose values
    are the same operations as the positions of :func:`mass_points`; it skips
    the Jacobian chain, which keeps position-only autodiff cheap.
    """
    return closed_form_mass_points(model, q)


__all__ = [
    "CONDITIONAL_TOLERANCE", "FORWARD_NQ", "MASS_POINT_METHODS", "MUSCLE_KINDS", "PointSet", "body_points",
    "closed_form_mass_points", "forward_kinematics", "kind_mass_points", "kind_rows", "length_jacobian", "lengths_and_moment_arms",
    "lengths_from_points", "mass_point_positions", "mass_point_x", "mass_points", "moment_arms", "muscle_lengths",
    "muscle_lengths_and_segments", "muscle_subset", "path_activity", "path_activity_at", "path_lengths",
    "path_point_velocities", "path_points", "surface_point_velocities",
]
