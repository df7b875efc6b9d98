"""The wrapped path of one muscle (Type III, METHOD §5.3): OpenSim 4.6's GeometryPath with wrap objects.

:func:`wrapped_geometry` is a pure function of world points (the muscle's active path points and
each wrap slot's four surface-frame points): path length, per-segment lengths and mass-point
positions. It is differentiated by the callers (:mod:`musculax.paths.wrapped`) in forward mode
(``J = ∂g/∂Y · J_Y``, ``J̇ q̇`` by a second jvp) and through those in reverse mode.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .ellipsoid import ellipsoid_path, ellipsoid_point_at
from .geometry import _segment_crosses, cylinder_path, point_at, sphere_path

# ----------------------------------------------------------- one wrapped segment
def surface_path(kind, quadrant, method, a, b, dims, arc_segments=None, single=True):
    """``(path, mandatory)`` of one segment ``a → b`` (surface coordinates, m) over a surface.

    ``dims`` (3,): cylinder (radius, length (inf: infinite), ·), sphere (radius, ·, ·),
    ellipsoid (semi-axes; ``arc_segments``: static cap of its polyline arc). ``mandatory``: the path wraps and the straight line
    itself cuts the surface (OpenSim's "mandatoryWrap"), which decides the segment. ``single``
    (static): the muscle has one wrap (OpenSim's cylinder then skips its tangent-point slide).
    """
    if kind == "cylinder":
        path = cylinder_path(a, b, dims[0], quadrant=quadrant, length=dims[1], method=method, single=single)
        cuts = _segment_crosses(a[:2], b[:2], dims[0])[0]
    elif kind == "sphere":
        path = sphere_path(a, b, dims[0], quadrant=quadrant)
        cuts = _segment_crosses(a, b, dims[0])[0]
    else:
        path = ellipsoid_path(a, b, dims, quadrant=quadrant, **({} if arc_segments is None else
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


def _cache_reads(st):
    """OpenSim 4.6 caches a point's ground location at its first read in a realization; a wrap point
    read again after a later pass moved it keeps the first value. The reads that matter are the
    path-length sums at the end of each pass, so every node present then is cached if not yet."""
    return st._replace(pos_seen=jnp.where(st.seen[:, None], st.pos_seen, st.pos), seen=st.seen | st.present)


def _read_pos(st, stale):
    """Node positions as OpenSim's length sums read them (cached ones when ``stale``)."""
    return jnp.where(st.seen[:, None], st.pos_seen, st.pos) if stale else st.pos


def _sorted(st):
    order = jnp.argsort(jnp.where(st.present, st.key, jnp.inf))
    rank = jnp.zeros_like(order).at[order].set(jnp.arange(order.shape[0]))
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


def _wrap_slot(kinds, quads, method, dims, arc_segments, frames, in_range, mask, sid, owner, P, stale, w, st):
    """One wrap object's turn in a pass (OpenSim's applyWrapObjects): remove its tangent points, pick the
    segment of its range to wrap (first mandatory one, else the smallest length change), insert the new
    tangent points. The surface paths use the nodes' current positions; with ``stale`` the length change
    measures from the segment ends' cached locations, as OpenSim's calcPathLengthChange does."""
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
    S = (sp - o) @ Rs
    paths, mand = jax.vmap(lambda a, b: surface_path(kinds[w], quads[w], method, a, b, dims[w], arc_segments,
                                                     len(kinds) == 1))(S[:-1], S[1:])
    if stale:
        rp = _read_pos(st, True)[order]
        t1w, t2w = o + paths.t1 @ Rs.T, o + paths.t2 @ Rs.T
        wrapped_len = _safe_len(t1w - rp[:-1])[0] + paths.arc + _safe_len(rp[1:] - t2w)[0]
        straight = _safe_len(rp[1:] - rp[:-1])[0]
    else:
        wrapped_len, straight = paths.length, _safe_len(sp[1:] - sp[:-1])[0]
    cand = seg_ok & paths.wrapped
    mand = cand & mand
    change = jnp.where(cand, wrapped_len - straight, jnp.inf)
    c = jnp.where(jnp.any(mand), jnp.argmax(mand), jnp.argmin(change))
    wraps = jnp.any(cand)
    pc = jax.tree_util.tree_map(lambda v: v[c], paths)
    ka, kb = skey[c], skey[c + 1]
    t1, t2 = o + Rs @ pc.t1, o + Rs @ pc.t2
    inf = jnp.inf
    return _PathState(
        pos=st.pos.at[n1].set(t1).at[n2].set(t2),
        key=st.key.at[n1].set(jnp.where(wraps, ka + (kb - ka) / 3.0, inf))
                  .at[n2].set(jnp.where(wraps, ka + 2.0 * (kb - ka) / 3.0, inf)),
        present=st.present.at[n1].set(wraps).at[n2].set(wraps),
        arc=st.arc.at[w].set(jnp.where(wraps, pc.arc, 0.0)),
        paths=st.paths[:w] + (pc,) + st.paths[w + 1:], seen=st.seen, pos_seen=st.pos_seen)


def wrapped_geometry(kinds, quads, method, Y, mask, in_range, dims, sid, alpha, arc_segments=None):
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

    Args:
      kinds, quads, method: static surface variant per wrap slot (W = len(kinds)).
      Y: (P+4W, 3) m, active path points first (then padding), then each slot's surface frame points.
      mask: (P,) bool active points; in_range: (W, P) bool points of each PathWrap range.
      dims: (W, 3) surface sizes, sid: (W,) int surface identities, arc_segments (static) (see
      :func:`surface_path`); alpha: (K,) fractions.
    Returns:
      ``L`` () m, segment lengths (P-1,) m between consecutive active points (wrapped ones
      include their wraps), mass points (K, 3) m world.
    """
    P, W = mask.shape[0], len(kinds)
    X = Y[:P]
    frames = [_frame(Y[P + 4 * w:P + 4 * w + 4]) for w in range(W)]
    owner = jnp.asarray(np.concatenate([np.full(P, -1), np.repeat(np.arange(W), 2)]))
    blank = tuple(jax.tree_util.tree_map(
        lambda s: jnp.zeros(s.shape, s.dtype),
        jax.eval_shape(lambda a, b: surface_path(kinds[w], quads[w], method, a, b, dims[w], arc_segments, W == 1)[0],
                       X[0], X[1])) for w in range(W))
    st = _PathState(pos=jnp.concatenate([X, jnp.zeros((2 * W, 3))]),
                    key=jnp.concatenate([jnp.arange(P, dtype=jnp.float64), jnp.full(2 * W, jnp.inf)]),
                    present=jnp.concatenate([mask, jnp.zeros(2 * W, bool)]),
                    arc=jnp.zeros(W), paths=blank, seen=jnp.zeros(P + 2 * W, bool),
                    pos_seen=jnp.zeros((P + 2 * W, 3)))
    # OpenSim's reported length reads cached tangent points (_cache_reads); with one wrap (one pass)
    # they are the final ones, so only several-wrap paths of the "opensim" method differ.
    stale = method == "opensim" and W > 1
    args = (kinds, quads, method, dims, arc_segments, frames, in_range, mask, sid, owner, P, stale)

    def one_pass(s):
        for w in range(W):
            s = _wrap_slot(*args, w, s)
        return s

    if W == 1:
        st = one_pass(st)
    else:
        def body(carry, _):
            s, last, done = carry
            new = one_pass(s)
            if stale:
                new = _cache_reads(new)
            Ln = jnp.sum(_segments_of(new, owner, stale)[3])
            s = jax.tree_util.tree_map(lambda a, b: jnp.where(done, a, b), s, new)
            return (s, jnp.where(done, last, Ln), done | (jnp.abs(Ln - last) < PASS_TOL)), None

        (st, _, _), _ = jax.lax.scan(body, (st, jnp.asarray(jnp.inf), jnp.asarray(False)), None, length=MAX_PASSES)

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
    return L, seg_orig, x
