"""Training data for learned wrapping networks (issue 5 item 2, supplement §2, METHOD §5.3).

Samples origin, insertion (surface coordinates, m) and surface size uniformly
over training boxes, computes the K mass points of the wrapped path at the
midpoint fractions ``α_k = (k + ½)/K``, and discards samples near the
Jacobian discontinuity: wrapped paths whose arc is a small fraction
``l/L < threshold`` of the path (supplement §2; 1 % by default). Straight
(non-wrapping) paths have ``l = 0`` and are kept unless ``keep_straight`` is
False — they are the other side of the feature and the network must learn them.

Ellipsoids (OpenSim's WrapEllipsoid, :mod:`.ellipsoid`) cost ~0.25 ms per
path on 2 CPU cores (its fan of 298 closest-point iterations), and only ~2 %
of the default box wraps (~0.5 % past the 1 % threshold). A cheap host-side
pre-test (:func:`ellipsoid_candidates`) therefore picks the samples that can
wrap; only those go through the compiled path computation, the others are
straight segments by construction.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from tqdm.auto import tqdm

from .ellipsoid import MAX_SEGMENTS, ellipsoid_path, ellipsoid_point_at
from .geometry import cylinder_path, mass_points, midpoint_fractions, sphere_path

SURFACES = ("cylinder", "sphere", "ellipsoid")

_CHUNK = 256     # ellipsoid paths per call of the compiled function (fixed shape: one compile)
_FLUSH = 2048    # queued ellipsoid candidates that trigger a computation (amortises the padding)
_PRETEST_TOL = 1e-9   # slack on the unit-sphere test: covers rounding of ellipsoid_path's own test


class WrapSamples(NamedTuple):
    """N accepted samples (numpy, float64)."""

    origin: np.ndarray      # (N, 3) m, surface coordinates
    insertion: np.ndarray   # (N, 3) m
    radius: np.ndarray      # (N,) m — cylinder/sphere radius; (N, 3) m — ellipsoid semi-axes (x, y, z)
    points: np.ndarray      # (N, K, 3) mass-point positions, m
    arc_fraction: np.ndarray  # (N,) l/L
    wrapped: np.ndarray     # (N,) bool


@functools.lru_cache(maxsize=None)
def _batched(surface: str, K: int, quadrant: str, max_segments: int = MAX_SEGMENTS):
    alphas = midpoint_fractions(K)

    def one(o, i, r):
        if surface == "ellipsoid":
            p = ellipsoid_path(o, i, r, quadrant=quadrant, max_segments=max_segments)
            pts = jax.vmap(ellipsoid_point_at, (None, 0))(p, alphas)
        else:
            p = cylinder_path(o, i, r, quadrant=quadrant) if surface == "cylinder" else sphere_path(o, i, r, quadrant=quadrant)
            pts = mass_points(p, alphas)
        return pts, p.arc / jnp.maximum(p.length, 1e-300), p.wrapped

    return jax.jit(jax.vmap(one))


def ellipsoid_candidates(origin, insertion, dimensions) -> np.ndarray:
    """Host-side (numpy) superset of the ellipsoid wrap decision; (N,) bool.

    Args: origin, insertion (N, 3) m; dimensions (N, 3) semi-axes, m (> 0).
    The quadrant never changes OpenSim's ellipsoid wrap decision, only its side.

    :func:`.ellipsoid.ellipsoid_path` wraps only if both roots of the segment's
    ray/quadric equation lie in (0, 1). In coordinates divided by the semi-axes
    (``u = x/a``) the ellipsoid is the unit sphere and ``|u(λ)|² − 1`` is convex
    along the segment, so that needs both ends outside (an end inside puts
    one root beyond it) and the segment's closest point to the centre inside.
    Both are tested with a slack of 1e-9 against ellipsoid_path's rounding
    (~1e-15 in its scaled quadratic).
    """
    a = np.asarray(dimensions, float)
    u_o, u_i = np.asarray(origin, float) / a, np.asarray(insertion, float) / a
    d = u_i - u_o
    dd = np.sum(d * d, -1)
    t = np.clip(-np.sum(u_o * d, -1) / np.where(dd > 0.0, dd, 1.0), 0.0, 1.0)
    c = u_o + t[:, None] * d
    meets = np.sum(c * c, -1) <= 1.0 + _PRETEST_TOL
    ends_out = (np.sum(u_o * u_o, -1) >= 1.0 - _PRETEST_TOL) & (np.sum(u_i * u_i, -1) >= 1.0 - _PRETEST_TOL)
    return meets & ends_out & np.all(a > 0.0, -1)


def _straight_points(o, i, alphas):
    """Mass points (N, K, 3) of straight paths: ellipsoid_point_at's straight branch (XLA may differ in the last bit)."""
    return o[:, None, :] + alphas[None, :, None] * (i - o)[:, None, :]


def _ellipsoid_resolve(f, o, i, a, cand, alphas):
    """Points, l/L and wrap flags of a queue of drawn samples; paths are computed for candidates only."""
    pts = _straight_points(o, i, alphas)
    frac = np.zeros(o.shape[0])
    wr = np.zeros(o.shape[0], bool)
    idx = np.flatnonzero(cand)
    for s in range(0, idx.size, _CHUNK):
        sl = idx[s:s + _CHUNK]
        pad = np.concatenate([sl, np.full(_CHUNK - sl.size, sl[0])])   # fixed shape: no recompiles
        p, fr, w = (np.asarray(x)[: sl.size] for x in f(o[pad], i[pad], a[pad]))
        pts[sl], frac[sl], wr[sl] = p, fr, w
    return pts, frac, wr


def generate_samples(surface: str, n: int, seed: int = 0, *, radius_range=(0.01, 0.2), origin_box=(-1.0, 1.0),
                     insertion_box=(-1.0, 1.0), K: int = 10, threshold: float = 0.01, keep_straight: bool = True,
                     quadrant: str = "all", batch: int = 4096, progress: bool = True,
                     max_segments: int = MAX_SEGMENTS, pretest: bool = True) -> WrapSamples:
    """Draw ``n`` accepted samples, deterministically from ``seed``.

    Args:
      surface: "cylinder", "sphere" or "ellipsoid".
      n: number of samples to return.
      radius_range: (lo, hi) uniform radius range, m. Ellipsoid: each of the
        three semi-axes is drawn independently from it (the paper's box per
        axis), so aspect ratios up to ``hi/lo`` occur — exactly the shapes the
        network's scaling rule can cover (:func:`.network.check_range`).
      origin_box, insertion_box: (lo, hi) per axis — scalars or (3,) arrays, m.
      K: mass points per path.
      threshold: discard wrapped samples with ``0 < l/L < threshold``.
      keep_straight: keep non-wrapping samples (``l = 0``).
      batch: samples drawn per step (part of the determinism contract: same
        seed and batch → same samples).
      progress: show a tqdm bar.
      max_segments: ellipsoid only, the static cap of OpenSim's polyline arc
        (499, as OpenSim). Its ``N = ⌊|t1 − t2| / 1 mm⌋`` counts metres, so in
        the default box ``N ≤ 2 max a / 1 mm = 400`` and any cap ≥ 400 gives
        identical points; a cap of 128 moves them by up to 1.9e-6 m and does not
        save time (the fan dominates), so it stays at 499.
      pretest: ellipsoid only; False computes every drawn path (slow; the same
        samples, up to the last bit of straight points — for tests of
        :func:`ellipsoid_candidates`).
    Returns:
      :class:`WrapSamples`; ``radius`` is (N,) or, for the ellipsoid, (N, 3).
    The samples are the first ``n`` accepted ones in draw order, so the way
    ellipsoid candidates are queued and chunked does not change the result.
    """
    if surface not in SURFACES:
        raise ValueError(f"surface must be one of {SURFACES}, got {surface!r}")
    rng = np.random.default_rng(seed)
    lo_o, hi_o = (np.broadcast_to(np.asarray(x, float), (3,)) for x in origin_box)
    lo_i, hi_i = (np.broadcast_to(np.asarray(x, float), (3,)) for x in insertion_box)
    out = {k: [] for k in WrapSamples._fields}
    have = 0

    def accept(vals, keep):
        nonlocal have
        take = np.flatnonzero(keep)[: n - have]
        for k, v in zip(WrapSamples._fields, vals):
            out[k].append(v[take])
        have += take.size
        bar.update(take.size)

    with tqdm(total=n, desc=f"wrap data ({surface})", disable=not progress, unit="path") as bar:
        if surface != "ellipsoid":
            f = _batched(surface, int(K), quadrant)
            while have < n:
                o = rng.uniform(lo_o, hi_o, (batch, 3))
                i = rng.uniform(lo_i, hi_i, (batch, 3))
                r = rng.uniform(radius_range[0], radius_range[1], batch)
                pts, frac, wr = (np.asarray(x) for x in f(o, i, r))
                accept((o, i, r, pts, frac, wr), (wr & (frac >= threshold)) | (~wr & keep_straight))
        else:
            f = _batched(surface, int(K), quadrant, int(max_segments))
            alphas = np.asarray(midpoint_fractions(int(K)))
            queue, n_cand, n_sure = [], 0, 0
            while have < n:
                o = rng.uniform(lo_o, hi_o, (batch, 3))
                i = rng.uniform(lo_i, hi_i, (batch, 3))
                a = rng.uniform(radius_range[0], radius_range[1], (batch, 3))
                cand = ellipsoid_candidates(o, i, a) if pretest else np.ones(batch, bool)
                queue.append((o, i, a, cand))
                n_cand += int(cand.sum())
                n_sure += int((~cand).sum()) if keep_straight else 0
                # compute once enough candidates are queued, or once the queue may complete the set
                if n_cand >= _FLUSH or have + n_cand + n_sure >= n:
                    o, i, a, cand = (np.concatenate(x) for x in zip(*queue))
                    pts, frac, wr = _ellipsoid_resolve(f, o, i, a, cand, alphas)
                    accept((o, i, a, pts, frac, wr), (wr & (frac >= threshold)) | (~wr & keep_straight))
                    queue, n_cand, n_sure = [], 0, 0
    return WrapSamples(*(np.concatenate(out[k]) for k in WrapSamples._fields))
