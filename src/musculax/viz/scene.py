"""What is drawn, per frame: body poses, muscle paths (through their wrapped arcs), mass points.

Everything here goes through the public API: :func:`musculax.body_transforms`
and :func:`musculax.mass_point_positions`. A muscle's current path is drawn
from the fact that mass points sit at the arc-length fractions ``mp_alpha``
of the current path, wrapped arcs included: evaluating them on a copy of the
model with ``mp_alpha`` = ``n`` evenly spaced fractions 0…1 (and no mass)
samples the path itself. That copy uses the exact wrapping mode (the learned
networks are trained for the model's own K points only); the drawn mass
points are the model's own, in its own mode.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np

from ..kinematics import body_transforms
from ..paths import mass_point_positions

#: points per muscle path drawn (fractions 0…1; the wrapped arcs' corners are resolved to 1/(n−1) of the length)
PATH_SAMPLES = 33


@dataclasses.dataclass
class Frames:
    """World-frame geometry along a motion of ``n`` frames.

    ``t`` (n,) s; ``q`` (n, nq); ``R`` (n, nb, 3, 3) and ``p`` (n, nb, 3) m body
    poses; ``paths`` (n, nm, S, 3) m muscle paths; ``points`` (n, nm, K, 3) m mass
    points; ``mass`` (nm, K) kg (0: no point drawn).
    """

    t: np.ndarray
    q: np.ndarray
    R: np.ndarray
    p: np.ndarray
    paths: np.ndarray
    points: np.ndarray
    mass: np.ndarray

    @property
    def n(self) -> int:
        return len(self.t)


def path_model(model, samples=PATH_SAMPLES, with_own=True):
    """A massless copy of ``model`` whose "mass points" sample each muscle's current path.

    Its ``mp_alpha`` (nm, samples [+ K]) holds ``samples`` fractions evenly spread over 0…1, then
    (``with_own``) the model's own K fractions, so one evaluation gives both the drawn path and,
    for a model in the exact wrapping mode, its mass points. Wrapped muscles use the exact mode.
    """
    from ..paths.wrapped import set_wrap_mode

    base = np.broadcast_to(np.linspace(0.0, 1.0, samples), (model.n_muscles, samples))
    alpha = np.concatenate([base, np.asarray(model.mp_alpha)], 1) if with_own else base
    alpha = jnp.asarray(alpha)
    m = dataclasses.replace(model, mp_alpha=alpha, mp_mass=jnp.zeros_like(alpha))
    if _learned(model):
        m = set_wrap_mode(m, "exact")
    return m


def _learned(model):
    return any(md != "exact" for _, _, md, _ in model.wrap_groups)


@functools.partial(jax.jit, static_argnames=("own",))
def _chunk(model, pm, q, own):
    """Poses, sampled paths and (``own``: from the model itself) mass points of a chunk of frames q (c, nq)."""
    def one(qq):
        R, p = body_transforms(model, qq)
        out = {"R": R, "p": p}
        if pm is not None:
            out["paths"] = mass_point_positions(pm, qq)
        if own:
            out["points"] = mass_point_positions(model, qq)
        return out

    return jax.vmap(one)(q)


def evaluate(model, t, q, samples=PATH_SAMPLES, chunk=16, progress=None):
    """:class:`Frames` of ``model`` at coordinates ``q`` (n, nq) (rad, m), times ``t`` (n,) s.

    Frames are evaluated in chunks of fixed size ``chunk`` by one compiled function (compiled once
    per model structure and reused by later calls); ``progress``: a tqdm-like callable wrapping
    the chunk iterator.
    """
    q = np.asarray(q, float).reshape(-1, model.nq)
    n, nm = len(q), model.n_muscles
    mass = np.asarray(model.mp_mass)
    has_points = bool(nm) and bool(np.any(mass > 0))
    pm = path_model(model, samples, with_own=has_points and not _learned(model)) if nm else None
    own = has_points and _learned(model)
    c = max(1, min(chunk, n))
    outs = []
    starts = range(0, n, c)
    for s0 in (progress(starts) if progress else starts):
        qc = q[s0:s0 + c]
        qc = np.concatenate([qc, np.repeat(qc[-1:], c - len(qc), 0)]) if len(qc) < c else qc
        outs.append(jax.tree_util.tree_map(np.asarray, _chunk(model, pm, jnp.asarray(qc), own)))
    r = {k: np.concatenate([o[k] for o in outs])[:n] for k in outs[0]}
    paths = r.get("paths", np.zeros((n, nm, samples, 3)))
    if has_points and not own:
        points = paths[:, :, samples:]
        paths = paths[:, :, :samples]
    else:
        points = r.get("points", np.zeros((n, nm, 0, 3)))
    return Frames(np.asarray(t, float), q, r["R"], r["p"], paths, points, mass if has_points else np.zeros((nm, 0)))
