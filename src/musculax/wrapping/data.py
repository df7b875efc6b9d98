"""Training data for learned wrapping networks (issue 5 item 2, supplement §2, METHOD §5.3).

Samples origin, insertion (surface coordinates, m) and surface size uniformly
over training boxes, computes the K mass points of the wrapped path at the
midpoint fractions ``α_k = (k + ½)/K``, and discards samples near the
Jacobian discontinuity: wrapped paths whose arc is a small fraction
``l/L < threshold`` of the path (supplement §2; 1 % by default). Straight
(non-wrapping) paths have ``l = 0`` and are kept unless ``keep_straight`` is
False — they are the other side of the feature and the network must learn them.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from tqdm.auto import tqdm

from .geometry import cylinder_path, mass_points, midpoint_fractions, sphere_path

SURFACES = ("cylinder", "sphere")


class WrapSamples(NamedTuple):
    """N accepted samples (numpy, float64)."""

    origin: np.ndarray      # (N, 3) m, surface coordinates
    insertion: np.ndarray   # (N, 3) m
    radius: np.ndarray      # (N,) m
    points: np.ndarray      # (N, K, 3) mass-point positions, m
    arc_fraction: np.ndarray  # (N,) l/L
    wrapped: np.ndarray     # (N,) bool


@functools.lru_cache(maxsize=None)
def _batched(surface: str, K: int, quadrant: str):
    alphas = midpoint_fractions(K)

    def one(o, i, r):
        p = cylinder_path(o, i, r, quadrant=quadrant) if surface == "cylinder" else sphere_path(o, i, r, quadrant=quadrant)
        return mass_points(p, alphas), p.arc / jnp.maximum(p.length, 1e-300), p.wrapped

    return jax.jit(jax.vmap(one))


def generate_samples(surface: str, n: int, seed: int = 0, *, radius_range=(0.01, 0.2), origin_box=(-1.0, 1.0),
                     insertion_box=(-1.0, 1.0), K: int = 10, threshold: float = 0.01, keep_straight: bool = True,
                     quadrant: str = "all", batch: int = 4096, progress: bool = True) -> WrapSamples:
    """Draw ``n`` accepted samples, deterministically from ``seed``.

    Args:
      surface: "cylinder" or "sphere" (ellipsoids: not yet, see the issue).
      n: number of samples to return.
      radius_range: (lo, hi) uniform radius range, m.
      origin_box, insertion_box: (lo, hi) per axis — scalars or (3,) arrays, m.
      K: mass points per path.
      threshold: discard wrapped samples with ``0 < l/L < threshold``.
      keep_straight: keep non-wrapping samples (``l = 0``).
      batch: samples drawn per step (part of the determinism contract: same
        seed and batch → same samples).
      progress: show a tqdm bar.
    """
    if surface not in SURFACES:
        raise ValueError(f"surface must be one of {SURFACES}, got {surface!r}")
    rng = np.random.default_rng(seed)
    f = _batched(surface, int(K), quadrant)
    lo_o, hi_o = (np.broadcast_to(np.asarray(x, float), (3,)) for x in origin_box)
    lo_i, hi_i = (np.broadcast_to(np.asarray(x, float), (3,)) for x in insertion_box)
    out = {k: [] for k in WrapSamples._fields}
    have = 0
    with tqdm(total=n, desc=f"wrap data ({surface})", disable=not progress, unit="path") as bar:
        while have < n:
            o = rng.uniform(lo_o, hi_o, (batch, 3))
            i = rng.uniform(lo_i, hi_i, (batch, 3))
            r = rng.uniform(radius_range[0], radius_range[1], batch)
            pts, frac, wr = (np.asarray(x) for x in f(o, i, r))
            keep = (wr & (frac >= threshold)) | (~wr & keep_straight)
            take = np.flatnonzero(keep)[: n - have]
            for k, v in zip(WrapSamples._fields, (o, i, r, pts, frac, wr)):
                out[k].append(v[take])
            have += take.size
            bar.update(take.size)
    return WrapSamples(*(np.concatenate(out[k]) for k in WrapSamples._fields))
