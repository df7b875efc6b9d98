"""Musculotendon paths: path-point kinematics, lengths, moment arms, mass points.

Stage 2 of the pipeline (METHOD §4–§5): from a :class:`~musculax.kinematics.Kinematics`
record, the world positions of every muscle's path points and their
Jacobians, then the muscle lengths ``L(q)``, ``J_Lq`` and the mass points
``x_k``, ``J_kq``, ``J̇_kq q̇`` of all muscles at once (padded arrays, no loop
over muscles).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from .. import spatial
from ..kinematics import Kinematics, _batch, forward_kinematics
from .straight import straight_mass_points
from .viapoints import autodiff_mass_points, closed_form_points, viapoint_mass_points

MASS_POINT_METHODS = ("analytic", "autodiff")


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class PointSet:
    """World kinematics of a set of points, leading shape (nm, n).

    ``x`` (…,3) positions; ``jac`` (…,3,nq) with ``ẋ = jac q̇``; ``bias`` (…,3) ``= J̇ q̇``.
    """

    x: jax.Array
    jac: jax.Array
    bias: jax.Array


def body_points(kin: Kinematics, body, local) -> PointSet:
    """Kinematics of points fixed on bodies: ``body`` (…) int, ``local`` (…, 3) body coordinates.

    ``ẋ = R Γ(x) J_i q̇`` (METHOD §2) and its rate from ``Ṙ = R[ω]``.
    """
    R = kin.R[body]
    x = spatial.matvec(R, local) + kin.p[body]
    jac = R @ spatial.gamma(local) @ kin.jac[body]
    bias = spatial.point_bias_acceleration(R, local, kin.twist[body], kin.bias[body])
    return PointSet(x, jac, bias)


def path_points(model, kin: Kinematics) -> PointSet:
    """All path points of all muscles, (nm, P). Padded points repeat body 0 at the origin."""
    return body_points(kin, model.path_body, model.path_location)


def path_point_velocities(model, kin: Kinematics):
    """World velocities ``R Γ(x) φ`` of all path points, (nm, P, 3) m/s."""
    b = model.path_body
    return spatial.point_velocity(kin.R[b], model.path_location, kin.twist[b])


def _segments(model, x):
    """Segment vectors (nm, P-1, 3), lengths (nm, P-1), masked to 0 past the insertion."""
    d = x[:, 1:] - x[:, :-1]
    l2 = jnp.sum(d * d, -1)
    valid = model.path_mask[:, 1:]
    # safe norm: padded segments, and segments that collapse at run time, have zero
    # length and must not produce NaN gradients (a collapsed segment gets J = 0, finite)
    pos = valid & (l2 > 0)
    lsafe = jnp.sqrt(jnp.where(pos, l2, 1.0))
    return d, jnp.where(pos, lsafe, 0.0), pos


def lengths_from_points(model, pts: PointSet):
    """Muscle–tendon lengths ``L`` (nm,) and ``J_Lq`` (nm, nq), ``L̇ = J_Lq q̇``."""
    d, l, valid = _segments(model, pts.x)
    u = jnp.where(valid[..., None], d / jnp.where(valid, l, 1.0)[..., None], 0.0)
    dj = pts.jac[:, 1:] - pts.jac[:, :-1]
    return jnp.sum(l, -1), jnp.einsum("msi,msiq->mq", u, dj)


def muscle_lengths_and_segments(model, q):
    """``(L (nm,), segment lengths (nm, P-1))`` at ``q`` (positions only)."""
    kin = forward_kinematics(model, q)
    pts = path_points(model, kin)
    _, l, _ = _segments(model, pts.x)
    return jnp.sum(l, -1), l


@jax.jit
def muscle_lengths(model, q):
    """Path lengths of all muscles, (…, nm) m. Accepts leading batch dimensions."""
    return _batch(lambda qq: muscle_lengths_and_segments(model, qq)[0], q)


@jax.jit
def length_jacobian(model, q):
    """``J_Lq = ∂L/∂q`` (…, nm, nq)."""

    def one(qq):
        kin = forward_kinematics(model, qq)
        return lengths_from_points(model, path_points(model, kin))[1]

    return _batch(one, q)


@jax.jit
def moment_arms(model, q):
    """Moment arms ``r = −∂L/∂q`` (…, nm, nq) in m (rotational) or dimensionless (translational), OpenSim's sign."""
    return -length_jacobian(model, q)


def mass_points(model, kin: Kinematics, method: str | None = None) -> PointSet:
    """Mass-point kinematics of all muscles, (nm, K): ``x_k``, ``J_kq``, ``J̇_kq q̇`` (METHOD §4–§5).

    Paths of two points only (P = 2) take the Type I formula. Otherwise the
    Type II chain of :mod:`.viapoints`: ``method`` "analytic" (supplement eqs.
    1–21) or "autodiff" (forward-mode autodiff of the closed form, METHOD
    §5.2); default ``model.mass_point_method``. Both give the same numbers to
    rounding; docs/BENCHMARKS.md says which is faster.
    """
    pts = path_points(model, kin)
    if model.path_mask.shape[1] == 2:
        return straight_mass_points(model.mp_alpha, pts)
    method = method or model.mass_point_method
    if method not in MASS_POINT_METHODS:
        raise ValueError(f"unknown mass-point method {method!r}; known: {', '.join(MASS_POINT_METHODS)}")
    fn = viapoint_mass_points if method == "analytic" else autodiff_mass_points
    return fn(model.path_mask, model.mp_alpha, pts, path_point_velocities(model, kin))


def mass_point_x(model, kin: Kinematics):
    """Mass-point positions (nm, K, 3) m from a kinematics record, by the closed form (METHOD §5.1–§5.2)."""
    x = path_points(model, kin).x
    if model.path_mask.shape[1] == 2:
        a = model.mp_alpha[..., None]
        return (1 - a) * x[:, None, 0] + a * x[:, None, 1]
    return closed_form_points(model.path_mask, model.mp_alpha, x)


@jax.jit
def closed_form_mass_points(model, q):
    """Mass-point positions (…, nm, K, 3) m by the closed form: each at arc-length fraction α_k of its path (METHOD §5.2)."""
    return _batch(lambda qq: mass_point_x(model, forward_kinematics(model, qq)), q)


@jax.jit
def mass_point_positions(model, q):
    """World positions of every muscle's mass points, (…, nm, K, 3) m.

    Padded entries (muscles with fewer than K points) have zero mass in
    ``model.mp_mass``. Computed by the closed form (METHOD §5.2), whose values
    are the same operations as the positions of :func:`mass_points`; it skips
    the Jacobian chain, which keeps position-only autodiff cheap.
    """
    return closed_form_mass_points(model, q)
