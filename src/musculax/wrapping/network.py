"""Learned wrapping networks for Type III muscles (issue 5 items 3 and 6, METHOD §5.3, supplement §2–§3).

A network ``N(x_o, x_i, r) → (K, 3)`` maps origin and insertion (surface
coordinates, m) and the surface size ``r`` (m) to the K mass points of the
wrapped path, also in surface coordinates (m).

Architecture (ours). A plain MLP of ``layers`` affine maps (``layers − 1``
hidden ``tanh`` layers of ``width`` units, then a linear output). ``tanh`` is
smooth, so ``∂N/∂x`` is smooth and ``d/dt(∂N/∂x)`` is non-zero and exact; a
ReLU network has piecewise-constant Jacobians and zero curvature (METHOD §5.3).
The MLP predicts a **residual on the straight line**
``x_k = (1 − α_k) x_o + α_k x_i + Δ_k``: straight (non-wrapping) paths are
``Δ = 0``, the end points are exact at first order, and the MLP only has to
learn the bulge around the surface.

Scale and shift invariance (``invariant=True``, the default). Wrapped paths
scale exactly with size, ``N(λx_o, λx_i, λr) = λ N(x_o, x_i, r)`` for λ > 0,
and over a cylinder they also translate exactly along its axis,
``N(x_o + c e_z, x_i + c e_z, r) = N(x_o, x_i, r) + c e_z``. The network
therefore sees canonical inputs:

* cylinder: ``c = (z_o + z_i)/2`` is removed from both z (sphere: ``c = 0``);
* ``λ = sqrt(|x_o − c e_z|² + |x_i − c e_z|² + r²)`` (smooth, > 0 for r > 0);
* features (19 numbers, all bounded and scale-free): ``(x_o − c e_z)/λ``,
  ``(x_i − c e_z)/λ``, ``r/λ``, ``1 + ¼ log(r/λ)``; the end points in radii
  squashed into the unit ball, ``u/sqrt(1 + |u|²)`` with ``u = (x − c e_z)/r``;
  and five wrap-decision quantities (:func:`_wrap_features`): the distance of
  the line o–i from the axis / centre in radii, where along the segment it
  comes closest, ``r/ρ`` at each end (the tangent angles' cosines) and a
  product of the first two. The
  wrap happens at the scale of ``r``, which is ≪ λ for a thin surface far
  from the end points; handing the network these quantities, rather than
  making it divide small differences by ``r`` itself, is what makes it
  accurate there (a 4000-step cylinder trial: mean wrapped error 0.011 m
  without the five, 0.0041 m with them; 2.6 mm at r = 0.02);
* the residual is predicted in radii, ``Δ_k = r · MLP_k``: a wrapped path
  never strays more than ~2r from the straight line, so the targets are O(1)
  for every radius (the loss is also in radii; with the squashed end points
  this cut the same trial's error from 0.030 to 0.011 m);
* output ``x_k = λ x̃_k + c e_z`` with ``x̃_k`` the canonical straight line plus ``Δ_k/λ``.

So a surface of any size is handled exactly like a scaled copy inside the
training box: the radius failure of supplement Fig. 3a cannot happen, and an
out-of-box origin or insertion is fine whenever some scaled/shifted copy of
the configuration lies inside the box (see :func:`check_range`).
``invariant=False`` gives a plain network on the raw inputs ``(x_o, x_i, r)``
as in the paper (plus the same five wrap features and residual in radii, so
that only the invariance differs), kept for the comparison in
docs/EXPERIMENTS.md.

Ellipsoid (OpenSim's WrapEllipsoid, :mod:`.ellipsoid`). The size is the
semi-axes ``a = (a_x, a_y, a_z)``, the only symmetry used is scaling (no
shift, ``c = 0``), ``λ = sqrt(|x_o|² + |x_i|² + |a|²/3)`` (the sphere's λ when
the axes are equal). The map ``x → x/a`` turns the ellipsoid into the unit
sphere and the straight line cuts the ellipsoid iff it cuts that sphere, so
the radii of the sphere become semi-axes: features (29): ``x_o/λ``, ``x_i/λ``,
``a/λ``, ``1 + ¼ log(a/λ)``, the squashed ``u = x/a`` of both ends, the
sphere's five wrap features of ``(u_o, u_i)`` with unit radius, and six that
locate OpenSim's wrapping plane (:func:`_plane_features`); the residual is
``Δ_k = a ⊙ MLP_k`` (per axis, in semi-axis units) and so is the loss.
The paths themselves scale exactly too, except for OpenSim's polyline arc,
whose ``⌊chord / 1 mm⌋`` segments are counted in metres (≲1e-5 m after
rescaling, median 2e-8 m) — far below the network's error.

Width 64 (default). The map has 6 effective inputs (7 for the sphere, 8 for the ellipsoid) and 30
outputs; 64 units × 6 layers is ≈ 20 k parameters (≈ 160 kB as float64, well
under the 1 MB shipping limit), trainable to the accuracy reported in
docs/EXPERIMENTS.md in minutes on 2 CPU cores, while one evaluation with its
Jacobian and ``J̇`` (the runtime's per-muscle, per-step cost, which grows
with width²) stays a handful of 64×64 matrix products.

Everything is pure JAX: a :class:`WrapNet` is a pytree (parameters are
children, the :class:`NetConfig` is static), so ``jit``/``vmap``/``grad``
work through it.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import zipfile
from importlib import resources
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..atomic import write_atomic
from .geometry import midpoint_fractions

SURFACES = ("cylinder", "sphere", "ellipsoid")


@dataclasses.dataclass(frozen=True)
class NetConfig:
    """Static description of a wrapping network and of the box it was trained on.

    Boxes are (lo, hi) per axis, in m, the same for x, y and z (as in data.py's defaults).
    """

    surface: str = "cylinder"
    K: int = 10
    layers: int = 6              # number of affine maps (layers − 1 hidden tanh layers)
    width: int = 64
    invariant: bool = True
    radius_range: tuple = (0.01, 0.2)
    origin_box: tuple = (-1.0, 1.0)
    insertion_box: tuple = (-1.0, 1.0)
    threshold: float = 0.01

    def __post_init__(self):
        if self.surface not in SURFACES:
            raise ValueError(f"surface must be one of {SURFACES}, got {self.surface!r}")
        if self.layers < 2:
            raise ValueError("a network needs at least 2 layers (one hidden)")

    @property
    def n_in(self) -> int:
        if self.surface == "ellipsoid":
            return 29 if self.invariant else 20
        return 19 if self.invariant else 12


@jax.tree_util.register_pytree_node_class
class WrapNet:
    """Parameters ``params`` (tuple of ``(W (n_in, n_out), b (n_out,))``) and a static :class:`NetConfig`."""

    def __init__(self, params, config: NetConfig):
        self.params = tuple((W, b) for W, b in params)
        self.config = config

    def tree_flatten(self):
        return (self.params,), self.config

    @classmethod
    def tree_unflatten(cls, config, children):
        return cls(children[0], config)

    def __call__(self, origin, insertion, radius):
        return apply(self, origin, insertion, radius)


def init(config: NetConfig, key) -> WrapNet:
    """Glorot-uniform weights, zero biases; the output layer is scaled by 0.1 so the net starts near the straight line."""
    sizes = [config.n_in] + [config.width] * (config.layers - 1) + [3 * config.K]
    keys = jax.random.split(key, len(sizes) - 1)
    params = []
    for n, (k, a, b) in enumerate(zip(keys, sizes[:-1], sizes[1:])):
        lim = np.sqrt(6.0 / (a + b)) * (0.1 if n == len(sizes) - 2 else 1.0)
        params.append((jax.random.uniform(k, (a, b), jnp.float64, -lim, lim), jnp.zeros((b,), jnp.float64)))
    return WrapNet(params, config)


def _mlp(params, h):
    for W, b in params[:-1]:
        h = jnp.tanh(h @ W + b)
    W, b = params[-1]
    return h @ W + b


def _canonical(config: NetConfig, o, i, r):
    """Features (n_in,), scale λ (), axial shift c () — see the module docstring.

    ``r``: () radius, or (3,) semi-axes for the ellipsoid, m.
    """
    if config.surface == "ellipsoid":
        return _canonical_ellipsoid(config, o, i, r)
    if not config.invariant:
        lo, hi = config.radius_range
        feats = jnp.concatenate([o, i, jnp.atleast_1d((2.0 * r - lo - hi) / (hi - lo)),
                                 _wrap_features(config.surface, o, i, r)])
        return feats, jnp.ones(()), jnp.zeros(())
    c = 0.5 * (o[2] + i[2]) if config.surface == "cylinder" else jnp.zeros(())
    shift = jnp.stack([0.0, 0.0, c])
    o_c, i_c = o - shift, i - shift
    lam = jnp.sqrt(jnp.sum(o_c * o_c) + jnp.sum(i_c * i_c) + r * r)
    rt = r / lam
    # end points in radii, squashed to the unit ball: resolves the wrap decision at any r/λ
    u_o, u_i = o_c / r, i_c / r
    sq = lambda u: u / jnp.sqrt(1.0 + jnp.sum(u * u))  # noqa: E731
    feats = jnp.concatenate([o_c / lam, i_c / lam, jnp.stack([rt, 1.0 + 0.25 * jnp.log(rt)]), sq(u_o), sq(u_i),
                             _wrap_features(config.surface, o_c, i_c, r)])
    return feats, lam, c


def _canonical_ellipsoid(config: NetConfig, o, i, a):
    """Ellipsoid features (29 invariant / 20 plain), λ, c = 0; ``a`` (3,) semi-axes, m."""
    u_o, u_i = o / a, i / a          # the frame where the ellipsoid is the unit sphere
    sq = lambda u: u / jnp.sqrt(1.0 + jnp.sum(u * u))  # noqa: E731
    plane = jnp.concatenate([_wrap_features("sphere", u_o, u_i, jnp.ones(())), _plane_features(u_o, u_i, a)])
    if not config.invariant:
        lo, hi = config.radius_range
        return jnp.concatenate([o, i, (2.0 * a - lo - hi) / (hi - lo), plane]), jnp.ones(()), jnp.zeros(())
    lam = jnp.sqrt(jnp.sum(o * o) + jnp.sum(i * i) + jnp.sum(a * a) / 3.0)
    at = a / lam
    feats = jnp.concatenate([o / lam, i / lam, at, 1.0 + 0.25 * jnp.log(at), sq(u_o), sq(u_i), plane])
    return feats, lam, jnp.zeros(())


def _plane_features(u_o, u_i, a):
    """Where OpenSim's wrapping plane goes (6 numbers, scale-free): see :mod:`.ellipsoid` step 3.

    OpenSim's plane passes through o, i and a surface point ``c1`` above the
    chord the segment cuts from the ellipsoid. In the sphere frame ``u = x/a``
    the chord's midpoint is the line's closest point to the centre, ``m``
    (``+1`` in the denominator keeps it smooth for coincident ends), given
    squashed, ``m/sqrt(1 + |m|²)``; and the direction of the surface normal at
    the radial projection of the midpoint, ``∝ m/a`` in the real frame (the
    fan technique's mean direction from the chord to the surface). In a
    15 000-step trial these cut the mean wrapped error from 0.081 to 0.061 semi-axes.
    """
    d = u_i - u_o
    m = u_o + (-jnp.sum(u_o * d) / (jnp.sum(d * d) + 1.0)) * d
    g = m / (a / jnp.max(a))                    # ∝ the surface normal; a/max(a) keeps it scale-free
    n = g / jnp.sqrt(jnp.sum(g * g) + 1e-6)
    return jnp.concatenate([m / jnp.sqrt(1.0 + jnp.sum(m * m)), n])


def _wrap_features(surface, o, i, r):
    """Smooth, scale-free quantities that decide the wrap (5 numbers).

    ``w``: distance of the line o–i from the axis (cylinder: signed, in the xy
    projection; sphere: squared, from the centre) in radii; ``t``: where along
    the segment the line comes closest (0 at o, 1 at i); ``r/ρ``: the tangent
    angles' cosines seen from each end; and ``w·t``. ``+ r²`` terms keep them
    smooth and finite for coincident or axial points (which do not wrap).
    """
    sq = lambda v, s: v / jnp.sqrt(1.0 + (v / s) ** 2)  # noqa: E731
    if surface == "cylinder":
        a, b = o[:2], i[:2]
        d = b - a
        den = jnp.sum(d * d) + r * r
        w = sq((a[0] * b[1] - a[1] * b[0]) / (r * jnp.sqrt(den)), 3.0)
        ra, rb = jnp.sum(a * a), jnp.sum(b * b)
    else:
        a, b = o, i
        d = b - a
        den = jnp.sum(d * d) + r * r
        w2 = jnp.sum(jnp.cross(a, b) ** 2) / (r * r * den)
        w = w2 / (1.0 + w2 / 9.0)
        ra, rb = jnp.sum(a * a), jnp.sum(b * b)
    t = sq(2.0 * (-jnp.sum(a * d) / den) - 1.0, 3.0)
    return jnp.stack([w, t, r / jnp.sqrt(ra + r * r), r / jnp.sqrt(rb + r * r), w * t])


def apply(net: WrapNet, origin, insertion, radius):
    """Mass points (K, 3), m, in surface coordinates, for one configuration.

    Args:
      origin, insertion: (3,) surface coordinates, m.
      radius: surface size, m, > 0: () cylinder / sphere radius, or (3,)
        ellipsoid semi-axes ``(a_x, a_y, a_z)``.
    Use ``jax.vmap`` for batches.
    """
    cfg = net.config
    o = jnp.asarray(origin, jnp.float64)
    i = jnp.asarray(insertion, jnp.float64)
    r = jnp.asarray(radius, jnp.float64)
    feats, lam, c = _canonical(cfg, o, i, r)
    alpha = midpoint_fractions(cfg.K)[:, None]
    o_t, i_t = feats[:3], feats[3:6]        # canonical end points (raw ones when not invariant)
    straight = (1.0 - alpha) * o_t + alpha * i_t
    # the wrapped path deviates from the straight line by at most ~2r: predict the residual in radii
    # (ellipsoid: per axis, in semi-axes — r is (3,) and broadcasts over the (K, 3) output)
    scale = r / lam if cfg.invariant else r
    x_t = straight + scale * _mlp(net.params, feats).reshape(cfg.K, 3)
    return lam * x_t + jnp.stack([0.0, 0.0, c])


class NetDerivatives(NamedTuple):
    """Network output and its exact derivatives for one configuration (all in surface coordinates).

    ``x``: (K, 3) mass points, m. ``dx_do``, ``dx_di``: (K, 3, 3) ``∂N_k/∂x_o``, ``∂N_k/∂x_i``
    (dimensionless). ``xdot``: (K, 3) ``ˢẋ_k = ∂N/∂x_o ẋ_o + ∂N/∂x_i ẋ_i``, m/s.
    ``dx_do_dot``, ``dx_di_dot``: (K, 3, 3) ``d/dt(∂N_k/∂x_o)``, ``d/dt(∂N_k/∂x_i)`` along the
    given rates, 1/s (the network-curvature term of METHOD §5.3 point 2).
    """

    x: jax.Array
    dx_do: jax.Array
    dx_di: jax.Array
    xdot: jax.Array
    dx_do_dot: jax.Array
    dx_di_dot: jax.Array


def derivatives(net: WrapNet, origin, insertion, radius, origin_rate, insertion_rate) -> NetDerivatives:
    """``N``, ``∂N/∂x_o``, ``∂N/∂x_i``, ``ˢẋ_k`` and ``d/dt(∂N/∂x)`` contracted with the rates, exactly.

    Args:
      origin, insertion: (3,) surface coordinates, m. radius: () m, or (3,) ellipsoid semi-axes, m
        (constant in time).
      origin_rate, insertion_rate: (3,) ``ˢẋ_o``, ``ˢẋ_i``, m/s.
    The Jacobian is ``jax.jacfwd`` of :func:`apply`; its time derivative is the
    ``jax.jvp`` of that Jacobian along ``(ẋ_o, ẋ_i)``, so both are exact to rounding.
    """
    r = jnp.asarray(radius, jnp.float64)
    x6 = jnp.concatenate([jnp.asarray(origin, jnp.float64), jnp.asarray(insertion, jnp.float64)])
    v6 = jnp.concatenate([jnp.asarray(origin_rate, jnp.float64), jnp.asarray(insertion_rate, jnp.float64)])

    def f(x):
        return apply(net, x[:3], x[3:], r)

    def f_and_jac(x):
        return f(x), jax.jacfwd(f)(x)          # (K, 3), (K, 3, 6)

    (x, J), (xdot, Jdot) = jax.jvp(f_and_jac, (x6,), (v6,))
    return NetDerivatives(x, J[..., :3], J[..., 3:], xdot, Jdot[..., :3], Jdot[..., 3:])


# ------------------------------------------------------------- training box
class RangeCheck(NamedTuple):
    """Which inputs leave the training box (batch dims lead; all boolean unless noted).

    ``origin_out``, ``insertion_out``: (..., 3) per coordinate outside the raw box.
    ``radius_out``: (...) radius outside ``radius_range``; ellipsoid: (..., 3) per semi-axis.
    ``outside``: (...) any of the above (the raw box of supplement §3).
    ``covered``: (...) the network is still valid by exact symmetry: an invariant
    network sees a scaled (and, for a cylinder, axially shifted) copy that lies
    in the box. Always False for a non-invariant network.
    ``mask``: (...) ``outside & ~covered`` — the inputs the runtime must warn about.
    ``ratio``: (...) ``r / m``, with ``m`` the largest |coordinate| after the shift
    (the only quantity that matters for an invariant network, with, for the
    ellipsoid, ``min(a)`` for ``r`` and the aspect ``max(a)/min(a)``), dimensionless.
    """

    origin_out: jax.Array
    insertion_out: jax.Array
    radius_out: jax.Array
    outside: jax.Array
    covered: jax.Array
    mask: jax.Array
    ratio: jax.Array


def check_range(config: NetConfig, origin, insertion, radius) -> RangeCheck:
    """Detect inputs outside the network's training box (supplement §3); jit/vmap-friendly.

    Args:
      origin, insertion: (..., 3) surface coordinates, m. radius: (...) m, or
        (..., 3) ellipsoid semi-axes, m (batch dimensions lead).

    Coverage of an invariant network: with the boxes symmetric, ``[−b, b]³`` and
    radius ``[r_lo, r_hi]``, a copy ``s (x − c e_z)`` lies in the box for some
    ``s > 0`` iff ``r_lo/b ≤ r/m`` (take ``s = min(b/m, r_hi/r)``), ``m`` the
    largest |coordinate| of the shifted points (the shift ``c = (z_o + z_i)/2``
    minimises it). Ellipsoid (no shift): every ``s a_k`` must lie in
    ``[r_lo, r_hi]``, i.e. ``s ∈ [r_lo/min a, r_hi/max a]``, and ``s m ≤ b``; such an
    ``s`` exists iff ``max a / min a ≤ r_hi/r_lo`` and ``r_lo/b ≤ min a / m``
    (take ``s = r_lo/min a``). Asymmetric boxes: only the raw test is made.
    """
    cfg = config
    o = jnp.asarray(origin, jnp.float64)
    i = jnp.asarray(insertion, jnp.float64)
    r = jnp.asarray(radius, jnp.float64)
    (olo, ohi), (ilo, ihi), (rlo, rhi) = cfg.origin_box, cfg.insertion_box, cfg.radius_range
    o_out = (o < olo) | (o > ohi)
    i_out = (i < ilo) | (i > ihi)
    r_out = (r < rlo) | (r > rhi)
    symmetric = (-olo == ohi) and (-ilo == ihi) and (ohi == ihi)
    if cfg.surface == "ellipsoid":
        outside = jnp.any(o_out, -1) | jnp.any(i_out, -1) | jnp.any(r_out, -1)
        m = jnp.maximum(jnp.max(jnp.abs(o), -1), jnp.max(jnp.abs(i), -1))
        a_min, a_max = jnp.min(r, -1), jnp.max(r, -1)
        ratio = a_min / jnp.maximum(m, 1e-300)
        if cfg.invariant and symmetric:
            covered = (ratio >= rlo / ohi) & (a_max * rlo <= rhi * a_min) & (a_min > 0.0)
        else:
            covered = jnp.zeros_like(outside)
        return RangeCheck(o_out, i_out, r_out, outside, covered, outside & ~covered, ratio)
    outside = jnp.any(o_out, -1) | jnp.any(i_out, -1) | r_out
    c = 0.5 * (o[..., 2] + i[..., 2]) if cfg.surface == "cylinder" else jnp.zeros_like(r)
    shift = jnp.stack([jnp.zeros_like(c), jnp.zeros_like(c), c], -1)
    m = jnp.maximum(jnp.max(jnp.abs(o - shift), -1), jnp.max(jnp.abs(i - shift), -1))
    ratio = r / jnp.maximum(m, 1e-300)
    if cfg.invariant and symmetric:
        covered = (ratio >= rlo / ohi) & (r > 0.0)
    else:
        covered = jnp.zeros_like(outside)
    return RangeCheck(o_out, i_out, r_out, outside, covered, outside & ~covered, ratio)


def describe_out_of_range(config: NetConfig, origin, insertion, radius) -> str | None:
    """Host-side message listing the offending values of one configuration, or None when in range.

    Meant for the runtime's once-per-muscle warning.
    """
    rc = jax.tree_util.tree_map(np.asarray, check_range(config, origin, insertion, radius))
    if not bool(rc.mask):
        return None
    o, i = np.asarray(origin, float), np.asarray(insertion, float)
    parts = []
    if rc.origin_out.any():
        parts.append(f"origin {np.array2string(o, precision=4)} outside {config.origin_box}³")
    if rc.insertion_out.any():
        parts.append(f"insertion {np.array2string(i, precision=4)} outside {config.insertion_box}³")
    if config.surface == "ellipsoid":
        a = np.asarray(radius, float)
        if rc.radius_out.any():
            parts.append(f"semi-axes {np.array2string(a, precision=4)} outside {config.radius_range}")
        if config.invariant:
            lo, hi = config.radius_range
            parts.append(f"and min(a)/max|x| = {float(rc.ratio):.4g} (needs ≥ {lo / config.origin_box[1]:.4g}), "
                         f"max(a)/min(a) = {a.max() / max(a.min(), 1e-300):.4g} (needs ≤ {hi / lo:.4g}), "
                         "so no scaled copy lies in the box")
        return f"{config.surface} wrapping network: " + "; ".join(parts)
    r = float(radius)
    if rc.radius_out:
        parts.append(f"radius {r:.4g} outside {config.radius_range}")
    if config.invariant:
        parts.append(f"and r/max|x| = {float(rc.ratio):.4g} < {config.radius_range[0] / config.origin_box[1]:.4g}, "
                     "so no scaled copy lies in the box")
    return f"{config.surface} wrapping network: " + "; ".join(parts)


# ------------------------------------------------------------------ storage
_FIXED_DATE = (1980, 1, 1, 0, 0, 0)   # fixed zip timestamps: the same weights give the same file bytes


def save(net: WrapNet, path, meta: dict | None = None) -> str:
    """Write ``net`` to an ``.npz`` whose bytes depend only on the weights, config and ``meta``.

    Atomic: the bytes go to a fresh file in the target's directory, which then
    replaces ``path`` (``os.replace``), so a reader never sees a partial file and
    an interrupted save leaves the old one. Returns the SHA-256 of the file.
    """
    arrays = {"config": np.frombuffer(json.dumps(dataclasses.asdict(net.config), sort_keys=True).encode(), np.uint8),
              "meta": np.frombuffer(json.dumps(meta or {}, sort_keys=True).encode(), np.uint8)}
    for n, (W, b) in enumerate(net.params):
        arrays[f"W{n}"], arrays[f"b{n}"] = np.asarray(W), np.asarray(b)
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        for name in sorted(arrays):
            a = io.BytesIO()
            np.lib.format.write_array(a, np.ascontiguousarray(arrays[name]), allow_pickle=False)
            zi = zipfile.ZipInfo(name + ".npy", date_time=_FIXED_DATE)
            zi.compress_type = zipfile.ZIP_DEFLATED
            zf.writestr(zi, a.getvalue())
    data = buf.getvalue()
    write_atomic(path, data)
    return hashlib.sha256(data).hexdigest()


def load(path) -> tuple[WrapNet, dict]:
    """Read a network written by :func:`save`; returns ``(net, meta)``."""
    with np.load(path, allow_pickle=False) as z:
        cfg = json.loads(bytes(z["config"]).decode())
        meta = json.loads(bytes(z["meta"]).decode())
        n = sum(1 for k in z.files if k.startswith("W"))
        params = [(jnp.asarray(z[f"W{k}"]), jnp.asarray(z[f"b{k}"])) for k in range(n)]
    cfg = {k: tuple(v) if isinstance(v, list) else v for k, v in cfg.items()}
    return WrapNet(params, NetConfig(**cfg)), meta


def pretrained_path(surface: str):
    """Path of the shipped weights for ``surface`` ("cylinder", "sphere" or "ellipsoid")."""
    if surface not in SURFACES:
        raise ValueError(f"no pretrained network for {surface!r}; have {SURFACES}")
    return resources.files("musculax.wrapping") / "weights" / f"{surface}.npz"


def load_pretrained(surface: str) -> WrapNet:
    """The shipped network for ``surface`` (see docs/EXPERIMENTS.md, "Wrapping networks")."""
    with resources.as_file(pretrained_path(surface)) as p:
        return load(p)[0]
