"""The wrapped path of one muscle (Type III, METHOD §5.3): OpenSim 4.6's GeometryPath with wrap objects.

:func:`wrapped_geometry` is a pure function of world points (the muscle's active path points and
each wrap slot's four surface-frame points): path length, per-segment lengths and mass-point
positions. It is differentiated by the callers (:mod:`musculax.paths.wrapped`) in forward mode
(``J = ∂g/∂Y · J_Y``, ``J̇ q̇`` by a second jvp) and through those in reverse mode.
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .ellipsoid import ellipsoid_path_q, ellipsoid_point_at, ellipsoid_wraps
from .geometry import (QUADRANTS, _cylinder_assemble, _cylinder_raw, _cylinder_slid, _safe_norm, _segment_crosses,
                       _sphere_decision, point_at, sphere_path)
from .loops import batch_all, until_done


# ----------------------------------------------------------- one wrapped segment
def _quadrant_ints(kind, quadrant, qint):
    """(axis, sign) of a wrap slot: static from its quadrant name, or the traced ``qint`` (2,) when the name is None."""
    if quadrant is not None:
        return QUADRANTS[quadrant]
    if kind == "sphere":
        raise ValueError("a sphere's quadrant must be static (a name)")
    return qint[0], qint[1]


def surface_path(kind, quadrant, method, a, b, dims, arc_segments=None, single=True, qint=None):
    """``(path, mandatory)`` of one segment ``a → b`` (surface coordinates, m) over a surface.

    ``dims`` (3,): cylinder (radius, length (inf: infinite), ·), sphere (radius, ·, ·),
    ellipsoid (semi-axes; ``arc_segments``: static cap of its polyline arc). ``mandatory``: the path wraps and the straight line
    itself cuts the surface (OpenSim's "mandatoryWrap"), which decides the segment. ``single``
    (static): the muscle has one wrap (OpenSim's cylinder then skips its tangent-point slide).
    ``quadrant`` None: the quadrant is ``qint`` = (axis, sign) (traced ints; cylinder and ellipsoid).
    """
    axis, sign = _quadrant_ints(kind, quadrant, qint)
    if kind == "cylinder":
        c = _cylinder_raw(a, b, dims[0], axis, sign, dims[1], method)
        if method == "opensim" and not single:
            c = _cylinder_slid(c)
        path = _cylinder_assemble(c)
        cuts = c.cuts
    elif kind == "sphere":
        path = sphere_path(a, b, dims[0], quadrant=quadrant)
        cuts = _segment_crosses(a, b, dims[0])[0]
    else:
        path = ellipsoid_path_q(a, b, dims, axis, sign, **({} if arc_segments is None else
                                                             dict(max_segments=arc_segments)))
        cuts = _segment_crosses(a / dims, b / dims, 1.0)[0]  # the unit sphere of the scaled frame
    return path, path.wrapped & cuts


def surface_point_at(kind, path, beta):
    """Point (3,) at arc-length fraction ``beta`` of one :func:`surface_path`."""
    if kind == "ellipsoid":
        return ellipsoid_point_at(path, beta)
    return point_at(path, beta)


def _safe_len(d):
    l2 = jnp.sum(d * d, -1)
    pos = l2 > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, l2, 1.0)), 0.0), pos


def _frame(F):
    """Surface origin (3,) and rotation (3,3) (columns: surface axes) from its 4 frame points (4,3)."""
    o = F[0]
    return o, jnp.stack([F[1] - o, F[2] - o, F[3] - o], axis=1)


class ForceLines(NamedTuple):
    """The straight pieces of one wrapped muscle's current path, along which OpenSim's GeometryPath applies
    the tension (``addInEquivalentForces``): ``+T u`` at a piece's start, ``−T u`` at its end, each on the body
    that holds the point, tangent points held fixed on their wrap body. An arc (between the two tangent
    points of one wrap, both on its body) carries none. Its moment arms (``computeMomentArm``) and
    lengthening speed are the derivative of :func:`force_line_length` with these held constant.

    OpenSim's lengthening speed sums the relative velocity along every pair of consecutive points at
    the same directions, arcs and same-body pairs included (``u_speed``); for a single wrap that is
    the same derivative, with several wraps its directions are stale reads (:func:`wrapped_geometry`)
    and it is not.

    Nodes: the P path points, then two tangent points per wrap slot (P + 2W).
    """

    local: jax.Array    # (P+2W, 3) m: each tangent point in its slot's surface frame (rows < P unused)
    a: jax.Array        # (S,) int: start node of each piece
    b: jax.Array        # (S,) int: end node
    u: jax.Array        # (S, 3) world unit direction a → b of the force (0 where there is none)
    u_speed: jax.Array  # (S, 3) the same for the lengthening speed


def force_line_length(lines: ForceLines, Y, speed: bool = False):
    """``Σ u·(p_b − p_a)`` (m) over the pieces of ``lines``, the tangent points moved with their surface frames.

    ``Y`` (P+4W, 3) as :func:`wrapped_geometry`. At the ``Y`` the lines were found at this is the path's
    straight length; its derivative in ``Y`` with ``lines`` held fixed is OpenSim's force direction per point
    (so ``∂/∂Y · J_Y`` is OpenSim's ``−r``), which is what it is for. ``speed``: with ``u_speed`` (its
    derivative times ``Ẏ`` is OpenSim's lengthening speed).
    """
    N = lines.local.shape[0]
    W = (Y.shape[0] - N) // 2
    P = N - 2 * W
    tangents = []
    for w in range(W):
        o, Rs = _frame(Y[P + 4 * w:P + 4 * w + 4])
        tangents.append(o + lines.local[P + 2 * w:P + 2 * w + 2] @ Rs.T)
    nodes = jnp.concatenate([Y[:P]] + tangents)
    return jnp.sum((lines.u_speed if speed else lines.u) * (nodes[lines.b] - nodes[lines.a]))


def _times(X, R):
    """``X @ R`` for (…, 3) rows and a (3, 3) ``R``, as a multiply and a sum: XLA:CPU will not run a while
    loop holding a ``dot`` as one compiled function (its small-while-loop hoisting), and the several-wrap
    passes rotate into each wrap's frame once per wrap and pass."""
    return jnp.sum(X[..., :, None] * R, axis=-2)


def _unit(d, ok):
    """Unit vectors of ``d`` (…, 3) where ``ok``, else (and for zero-length ``d``) 0 (batched; ``_safe_unit``
    takes one vector)."""
    n, pos = _safe_len(d)
    return jnp.where((ok & pos)[..., None], d / jnp.where(pos, n, 1.0)[..., None], 0.0)


#: OpenSim's GeometryPath: with two or more wraps, up to 8 passes until the length changes by < 0.5 mm
MAX_PASSES = 8
PASS_TOL = 5e-4  # m


class _PathState(NamedTuple):
    """The current path of one muscle as nodes: P path points, then two tangent points per wrap slot.

    The order along the path is by ``key`` (path point j has key j; a wrap's tangent points get
    keys between those of the segment they replace); absent nodes (inactive points, unwrapped
    slots) have ``present`` False.
    """

    pos: jax.Array      # (N, 3) m world
    key: jax.Array      # (N,)
    present: jax.Array  # (N,) bool
    arc: jax.Array      # (W,) m wrapped arc length of each slot (0: not wrapped)
    paths: tuple        # per slot: the surface path of the segment it wraps (surface coordinates)
    seen: jax.Array     # (N,) bool: OpenSim has cached this node's ground location (see _cache_reads)
    pos_seen: jax.Array  # (N, 3) m: that cached location
    ends: jax.Array     # (W, 2, 3) m: the segment ends (surface coordinates) each slot's path was built from
                        # (values only: they are compared, never differentiated)
    built: jax.Array    # (W,) bool: ``paths[w]`` and ``ends[w]`` hold a built path (False before the first)


def _cache_reads(st):
    """OpenSim 4.6 caches a point's ground location at its first read in a realization; a wrap point
    read again after a later pass moved it keeps the first value. The reads that matter are the
    path-length sums at the end of each pass, so every node present then is cached if not yet."""
    return st._replace(pos_seen=jnp.where(st.seen[:, None], st.pos_seen, st.pos), seen=st.seen | st.present)


def _read_pos(st, stale):
    """Node positions as OpenSim's length sums read them (cached ones when ``stale``)."""
    return jnp.where(st.seen[:, None], st.pos_seen, st.pos) if stale else st.pos


def _sorted(st):
    """``(order, rank)`` of the nodes along the path: present ones by key, absent ones after them, ties by
    index (``jnp.argsort``'s stable order, and its inverse).

    Counted from the (N, N) comparisons rather than sorted: XLA:CPU will not run a while loop holding a
    ``sort`` as one compiled function (its small-while-loop hoisting), and the several-wrap passes call
    this once per wrap and pass. N is a few path points plus two per wrap.
    """
    k = jnp.where(st.present, st.key, jnp.inf)
    i = jnp.arange(k.shape[0])
    before = (k[None, :] < k[:, None]) | ((k[None, :] == k[:, None]) & (i[None, :] < i[:, None]))
    rank = jnp.sum(before, axis=1, dtype=i.dtype)
    order = jnp.argmax(rank[None, :] == i[:, None], axis=1).astype(i.dtype)
    return order, rank


def _segments_of(st, owner, stale=False):
    """Sorted order, rank, and the (N-1,) sorted segments: length, is-arc, owner slot, valid.

    ``stale``: straight lengths from the cached locations (:func:`_cache_reads`), as OpenSim sums them."""
    order, rank = _sorted(st)
    sp, pres, own = st.pos[order], st.present[order], owner[order]
    valid = pres[:-1] & pres[1:]
    rp = _read_pos(st, stale)[order]
    d, _ = _safe_len(rp[1:] - rp[:-1])
    is_arc = valid & (own[:-1] >= 0) & (own[:-1] == own[1:])
    seg = jnp.where(valid, jnp.where(is_arc, st.arc[jnp.maximum(own[:-1], 0)], d), 0.0)
    return order, rank, sp, seg, is_arc, own[:-1]


def _choose(kind, quadrant, qint, method, single, S, seg_ok, dims, change_of):
    """The segment a wrap takes (OpenSim's applyWrapObjects): ``(c, wraps)``, decided without the expensive path.

    ``S`` (N, 3) sorted nodes in surface coordinates (no derivative needed: the choice is integer),
    ``seg_ok`` (N−1,) the candidate segments. A sphere or an ellipsoid (any quadrant) and a cylinder with
    quadrant "all" wrap only where the straight segment cuts the surface, so every wrapping segment is a
    "mandatory" one and the choice is the first of them: a closed-form decision per candidate
    (:func:`..ellipsoid.ellipsoid_wraps`, the sphere's and cylinder's tests). A quadrant cylinder can wrap
    without cutting; then, with no mandatory one, the smallest length change decides: its closed-form
    candidates give it directly, and with several wraps (OpenSim's slide, :func:`..geometry._spiral_adjust`)
    only the competing candidates are slid, when at least two compete (``change_of(path, k)``: the change
    of segment k), by the slide's ``while_loop`` (values only: the choice has no derivative).
    """
    a, b = S[:-1], S[1:]
    if kind != "cylinder":
        dec = (lambda p, q: _sphere_decision(p, q, dims[0])[0]) if kind == "sphere" else \
              (lambda p, q: ellipsoid_wraps(p, q, dims))
        cand = seg_ok & jax.vmap(dec)(a, b)
        return jnp.argmax(cand), jnp.any(cand)
    axis, sign = _quadrant_ints(kind, quadrant, qint)
    raw = jax.vmap(lambda p, q: _cylinder_raw(p, q, dims[0], axis, sign, dims[1], method))(a, b)
    cand = seg_ok & raw.wraps
    if quadrant == "all":
        return jnp.argmax(cand), jnp.any(cand)
    mand = cand & raw.cuts
    first = jnp.where(jnp.any(mand), jnp.argmax(mand), jnp.argmax(cand))
    if method != "opensim" or single:
        changes = jax.vmap(change_of)(jax.vmap(_cylinder_assemble)(raw), jnp.arange(cand.shape[0]))
        return jnp.where(jnp.any(mand), first, jnp.argmin(jnp.where(cand, changes, jnp.inf))), jnp.any(cand)
    # several wraps: slide the competing candidates one after the other (a while_loop over them, values
    # only), first smallest change wins as in OpenSim; none to slide when a mandatory one decides
    idx = jnp.nonzero(cand, size=cand.shape[0], fill_value=0)[0]
    n = jnp.where(jnp.any(mand), 0, jnp.sum(cand))

    def body(c):
        j, best, bc = c
        kk = idx[j]
        path = _cylinder_assemble(_cylinder_slid(jax.tree_util.tree_map(lambda v: v[kk], raw), "while"))
        ch = change_of(path, kk)
        better = ch < best
        return j + 1, jnp.where(better, ch, best), jnp.where(better, kk, bc)

    slid = jax.lax.while_loop(lambda c: c[0] < n, body, (jnp.zeros((), n.dtype), jnp.asarray(jnp.inf), first))[2]
    return jnp.where(n >= 2, slid, first), jnp.any(cand)


def _wrap_slot(kinds, quads, qints, method, dims, arc_segments, frames, in_range, mask, sid, owner, P, stale, w, st):
    """One wrap object's turn in a pass (OpenSim's applyWrapObjects): remove its tangent points, pick the
    segment of its range to wrap (first mandatory one, else the smallest length change, :func:`_choose`),
    insert the new tangent points; the surface path itself is built once, for the chosen segment. The
    surface paths use the nodes' current positions; with ``stale`` the length change measures from the
    segment ends' cached locations, as OpenSim's calcPathLengthChange does."""
    N = st.pos.shape[0]
    n1, n2 = P + 2 * w, P + 2 * w + 1
    st = st._replace(present=st.present.at[n1].set(False).at[n2].set(False))
    order, rank = _sorted(st)
    sp, skey, pres, own = st.pos[order], jnp.where(st.present, st.key, jnp.inf)[order], st.present[order], owner[order]
    r = in_range[w] & mask
    has = jnp.any(r)
    first, last = jnp.argmax(r), P - 1 - jnp.argmax(r[::-1])
    k = jnp.arange(N - 1)
    both_wrap = (own[:-1] >= 0) & (own[1:] >= 0)
    same_obj = both_wrap & (sid[jnp.maximum(own[:-1], 0)] == sid[jnp.maximum(own[1:], 0)])
    seg_ok = has & (k >= rank[first]) & (k < rank[last]) & pres[:-1] & pres[1:] & ~same_obj
    o, Rs = frames[w]
    S = _times(sp - o, Rs)
    qint = None if qints is None else qints[w]

    nd = jax.lax.stop_gradient      # the choice is integer: its inputs carry no derivative

    rp = nd(_read_pos(st, True)[order] if stale else sp)
    ow, Rw = nd(o), nd(Rs)

    def change_of(path, kk):
        # length change of wrapping segment kk by surface path ``path``, as OpenSim measures it
        a, b = rp[kk], rp[kk + 1]
        if stale:
            return (_safe_norm(ow + _times(path.t1, Rw.T) - a) + path.arc + _safe_norm(b - (ow + _times(path.t2, Rw.T)))
                    - _safe_norm(b - a))
        return path.length - _safe_norm(b - a)

    c, wraps = _choose(kinds[w], quads[w], nd(qint), method, len(kinds) == 1, nd(S), seg_ok, nd(dims[w]), change_of)
    ends = jnp.stack([S[c], S[c + 1]])
    # A later pass often hands a slot the very segment it wrapped in the pass before (its ends path points,
    # or tangent points that were themselves rebuilt from the same ends): the path is then the same
    # function of the inputs, so the built one is reused, derivatives included. The test is bitwise; under
    # vmap the build is skipped only when every element of the batch may skip it (loops.batch_all).
    same = st.built[w] & jnp.all(nd(ends) == st.ends[w])
    pc = jax.lax.cond(
        batch_all(same), lambda: st.paths[w],
        lambda: surface_path(kinds[w], quads[w], method, ends[0], ends[1], dims[w], arc_segments, len(kinds) == 1,
                             qint)[0])
    ka, kb = skey[c], skey[c + 1]
    t1, t2 = o + _times(pc.t1, Rs.T), o + _times(pc.t2, Rs.T)
    inf = jnp.inf
    return _PathState(
        pos=st.pos.at[n1].set(t1).at[n2].set(t2),
        key=st.key.at[n1].set(jnp.where(wraps, ka + (kb - ka) / 3.0, inf))
                  .at[n2].set(jnp.where(wraps, ka + 2.0 * (kb - ka) / 3.0, inf)),
        present=st.present.at[n1].set(wraps).at[n2].set(wraps),
        arc=st.arc.at[w].set(jnp.where(wraps, pc.arc, 0.0)),
        paths=st.paths[:w] + (pc,) + st.paths[w + 1:], seen=st.seen, pos_seen=st.pos_seen,
        ends=st.ends.at[w].set(nd(ends)), built=st.built.at[w].set(True))


# Both path functions are nested jits: a program traces a wrap group's geometry once however many
# places use it (lengths, their Jacobian, mass points, every integrator stage), and later programs
# in the process reuse that trace (arm26: ~5 s of tracing per use before).
_STATIC = ("method", "arc_segments", "lines")


@partial(jax.jit, static_argnames=("kinds", "quads") + _STATIC)
def wrapped_geometry(kinds, quads, method, Y, mask, in_range, dims, sid, alpha, arc_segments=None, quad_ints=None,
                     lines=False):
    """Length, segment lengths and mass points of one wrapped muscle from world points (exact mode).

    OpenSim 4.6's GeometryPath: each wrap object in PathWrapSet order, on the current path (active path
    points and the other wraps' tangent points); one pass for a single wrap, else up to
    :data:`MAX_PASSES` until the length changes by less than :data:`PASS_TOL` (later passes then
    keep the path). With several wraps OpenSim's cylinders slide their tangent points
    (``singleWrap`` false, :func:`musculax.wrapping.geometry._spiral_adjust`); that is decided here by
    W > 1 (OpenSim counts inactive PathWraps too). With several wraps and method "opensim" the
    returned length is OpenSim 4.6's: its straight pieces run to each tangent point's *cached*
    location (where it was at the end of the first pass that had it, :func:`_cache_reads`), not to
    the converged one, and the pass-to-pass test uses that length too; the mass points lie on the
    converged path. Not reproduced: OpenSim's swap of the first two wraps when the first does not
    wrap and the second has a point inside its surface.

    Cost: each wrap decides all candidate segments in closed form and builds its surface path once, for
    the segment it takes (:func:`_choose`), and not again in a later pass that hands it the same segment
    ends (bitwise; a real branch on one state, under ``vmap`` only when the whole batch may skip it:
    arm26's muscle-driven RK4 step 1.31× faster, benchmarks/bench_pass_reuse.py). The passes are
    :func:`.loops.until_done`: a fixed-count ``scan`` that skips the passes after the stop (under
    ``vmap``: once every muscle and state of the batch has stopped). They are not an equation solve
    (OpenSim stops at a 0.5 mm change, and its cached reads make the stopped length path-dependent), so
    the result is OpenSim's stopped one and its exact derivative is the one through the passes taken,
    which this gives in every mode (forward, reverse, nested); the implicit-function theorem is used
    inside (the ellipsoid's closest points), where an equation is solved. The passes hold no ``sort`` and
    no ``dot`` (:func:`_sorted`, :func:`_times`), so on one state XLA:CPU can run the pass loop, with every
    loop inside it, as one compiled function: with the opt-in :data:`..cache.XLA_CPU_LONG_RUNS` (one pass of
    a muscle like TRIlong is over the default threshold).

    Args:
      kinds, quads, method: static surface variant per wrap slot (W = len(kinds)); a quadrant None takes
        the slot's traced ``quad_ints`` (cylinder, ellipsoid).
      Y: (P+4W, 3) m, active path points first (then padding), then each slot's surface frame points.
      mask: (P,) bool active points; in_range: (W, P) bool points of each PathWrap range.
      dims: (W, 3) surface sizes, sid: (W,) int surface identities, arc_segments (static) (see
      :func:`surface_path`); alpha: (K,) fractions.
      quad_ints: optional (W, 2) int (axis, sign) per slot (:data:`..geometry.QUADRANTS`), used where
        ``quads`` has None: one compiled program for groups that differ only by quadrant.
      lines (static): also return the path's :class:`ForceLines`.
    Returns:
      ``L`` () m, segment lengths (P-1,) m between consecutive active points (wrapped ones
      include their wraps), mass points (K, 3) m world[, :class:`ForceLines`].
    """
    P, W = mask.shape[0], len(kinds)
    X = Y[:P]
    frames = [_frame(Y[P + 4 * w:P + 4 * w + 4]) for w in range(W)]
    owner = jnp.asarray(np.concatenate([np.full(P, -1), np.repeat(np.arange(W), 2)]))
    qints = None if quad_ints is None else jnp.asarray(quad_ints, jnp.int32)
    blank = tuple(jax.tree_util.tree_map(
        lambda s: jnp.zeros(s.shape, s.dtype),
        jax.eval_shape(lambda a, b, q: surface_path(kinds[w], quads[w], method, a, b, dims[w], arc_segments, W == 1,
                                                    q)[0], X[0], X[1], None if qints is None else qints[w]))
        for w in range(W))
    st = _PathState(pos=jnp.concatenate([X, jnp.zeros((2 * W, 3))]),
                    key=jnp.concatenate([jnp.arange(P, dtype=jnp.float64), jnp.full(2 * W, jnp.inf)]),
                    present=jnp.concatenate([mask, jnp.zeros(2 * W, bool)]),
                    arc=jnp.zeros(W), paths=blank, seen=jnp.zeros(P + 2 * W, bool),
                    pos_seen=jnp.zeros((P + 2 * W, 3)), ends=jnp.zeros((W, 2, 3)), built=jnp.zeros(W, bool))
    # OpenSim's reported length reads cached tangent points (_cache_reads); with one wrap (one pass)
    # they are the final ones, so only several-wrap paths of the "opensim" method differ.
    stale = method == "opensim" and W > 1
    args = (kinds, quads, qints, method, dims, arc_segments, frames, in_range, mask, sid, owner, P, stale)

    def one_pass(s):
        for w in range(W):
            s = _wrap_slot(*args, w, s)
        return s

    if W == 1:
        st = one_pass(st)
    else:
        def run(carry):
            s, last, _ = carry
            new = one_pass(s)
            if stale:
                new = _cache_reads(new)
            Ln = jnp.sum(_segments_of(new, owner, stale)[3])
            return new, Ln, jnp.abs(Ln - last) < PASS_TOL

        st = until_done(run, (st, jnp.asarray(jnp.inf), jnp.asarray(False)), lambda c: c[2], MAX_PASSES)[0]

    order, rank, sp, seg, is_arc, own = _segments_of(st, owner)
    cum = jnp.concatenate([jnp.zeros(1), jnp.cumsum(seg)])
    # the length (and its split per original segment, active point i → i+1) as OpenSim reports it
    seg_rep = _segments_of(st, owner, True)[3] if stale else seg
    cum_rep = jnp.concatenate([jnp.zeros(1), jnp.cumsum(seg_rep)])
    L = cum_rep[-1]
    ri = rank[:P]
    seg_orig = jnp.where(mask[1:], cum_rep[ri[1:]] - cum_rep[ri[:-1]], 0.0)
    # mass points: arc-length position s_k = α_k ℓ on the path itself (ℓ its own length, = L unless stale)
    s = alpha * cum[-1]
    j = jnp.clip(jnp.sum(cum[None, 1:] < s[:, None], -1), 0, seg.shape[0] - 1)
    lj = seg[j]
    beta = jnp.where(lj > 0, (s - cum[j]) / jnp.where(lj > 0, lj, 1.0), 0.0)
    x = sp[j] + beta[:, None] * (sp[j + 1] - sp[j])
    for w in range(W):
        pc = st.paths[w]
        o, Rs = frames[w]
        # fraction of the slot's whole surface path (straight, arc, straight) at arc fraction beta
        gam = jnp.where(pc.length > 0, (pc.l1 + beta * pc.arc) / jnp.where(pc.length > 0, pc.length, 1.0), 0.0)
        local = jax.vmap(surface_point_at, (None, None, 0))(kinds[w], pc, gam)
        x = jnp.where((is_arc[j] & (own[j] == w))[:, None], o + local @ Rs.T, x)
    if not lines:
        return L, seg_orig, x
    # OpenSim's force directions come from the points' ground locations as its length sums read them
    # (cached ones when stale), applied at their current locations on their bodies
    pres = st.present[order]
    rp = _read_pos(st, stale)[order]
    u_speed = _unit(rp[1:] - rp[:-1], pres[:-1] & pres[1:])
    u = jnp.where(is_arc[:, None], 0.0, u_speed)
    slot = np.repeat(np.arange(W), 2)              # the slot of each tangent node
    O, R = jnp.stack([f[0] for f in frames]), jnp.stack([f[1] for f in frames])
    local = jnp.concatenate([jnp.zeros((P, 3)), jnp.einsum("ni,nij->nj", st.pos[P:] - O[slot], R[slot])])
    return L, seg_orig, x, ForceLines(local, order[:-1], order[1:], u, u_speed)


@partial(jax.jit, static_argnames=("kind", "quad") + _STATIC)
def single_wrap_length(kind, quad, method, Y, mask, in_range, dims, sid, arc_segments=None, quad_ints=None,
                       lines=False):
    """:func:`wrapped_geometry`'s length and segment lengths for a muscle with one wrap (W = 1), no mass points.

    One wrap is one pass with nothing to order: the path is the active polyline with the chosen segment
    ``c`` (:func:`_choose`) replaced by its surface path, so ``L = Σ_k l_k − l_c + (|t1 − x_c| + arc +
    |x_{c+1} − t2|)``; the same operations as the general pass on the same numbers, without its node
    bookkeeping (sorts, inserted nodes, arc-length fractions). Arguments as :func:`wrapped_geometry`
    (``dims`` (1, 3), ``in_range`` (1, P), ``quad_ints`` (1, 2)); ``sid`` is unused (one surface);
    ``lines`` (static): also return the :class:`ForceLines` (the P − 1 segments, the wrapped one emptied,
    then ``x_c → t1`` and ``t2 → x_{c+1}``).
    """
    del sid
    P = mask.shape[0]
    X = Y[:P]
    o, Rs = _frame(Y[P:P + 4])
    d, _ = _safe_len(X[1:] - X[:-1])
    valid = mask[:-1] & mask[1:]
    seg = jnp.where(valid, d, 0.0)
    r = in_range[0] & mask
    k = jnp.arange(P - 1)
    seg_ok = jnp.any(r) & (k >= jnp.argmax(r)) & (k < P - 1 - jnp.argmax(r[::-1])) & valid
    S = (X - o) @ Rs
    qint = None if quad_ints is None else jnp.asarray(quad_ints, jnp.int32)[0]
    nd = jax.lax.stop_gradient      # the choice is integer: its inputs carry no derivative
    Xn = nd(X)

    def change_of(path, kk):
        return path.length - _safe_norm(Xn[kk + 1] - Xn[kk])

    c, wraps = _choose(kind, quad, nd(qint), method, True, nd(S), seg_ok, nd(dims[0]), change_of)
    pc, _ = surface_path(kind, quad, method, S[c], S[c + 1], dims[0], arc_segments, True, qint)
    t1, t2 = o + Rs @ pc.t1, o + Rs @ pc.t2
    over = _safe_len(t1 - X[c])[0] + pc.arc + _safe_len(X[c + 1] - t2)[0]
    seg = seg.at[c].set(jnp.where(wraps, over, seg[c]))
    if not lines:
        return jnp.sum(seg), seg
    u = jnp.concatenate([_unit(X[1:] - X[:-1], valid & ((k != c) | ~wraps)),
                         _unit(jnp.stack([t1 - X[c], X[c + 1] - t2]), wraps)])
    local = jnp.zeros((P + 2, 3), X.dtype).at[P].set(pc.t1).at[P + 1].set(pc.t2)
    a = jnp.concatenate([jnp.arange(P - 1), jnp.stack([c, P + 1])])
    b = jnp.concatenate([jnp.arange(1, P), jnp.stack([P, c + 1])])
    # (the t1 → t2 pair, both on the surface's body at current locations, adds nothing to the speed)
    return jnp.sum(seg), seg, ForceLines(local, a, b, u, u)
