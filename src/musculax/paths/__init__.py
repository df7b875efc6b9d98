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


def _segments(model, x):
    """Segment vectors (nm, P-1, 3), lengths (nm, P-1), masked to 0 past the insertion."""
    d = x[:, 1:] - x[:, :-1]
    valid = model.path_mask[:, 1:]
    l2 = jnp.sum(d * d, -1)
    # safe norm: padded segments have zero length and must not produce NaN gradients
    lsafe = jnp.sqrt(jnp.where(valid, l2, 1.0))
    return d, jnp.where(valid, lsafe, 0.0), valid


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


def muscle_lengths(model, q):
    """Path lengths of all muscles, (…, nm) m. Accepts leading batch dimensions."""
    return _batch(lambda qq: muscle_lengths_and_segments(model, qq)[0], q)


def length_jacobian(model, q):
    """``J_Lq = ∂L/∂q`` (…, nm, nq)."""

    def one(qq):
        kin = forward_kinematics(model, qq)
        return lengths_from_points(model, path_points(model, kin))[1]

    return _batch(one, q)


def moment_arms(model, q):
    """Moment arms ``r = −∂L/∂q`` (…, nm, nq) in m (rotational) or dimensionless (translational), OpenSim's sign."""
    return -length_jacobian(model, q)


def mass_points(model, kin: Kinematics) -> PointSet:
    """Mass-point kinematics of all muscles, (nm, K): ``x_k``, ``J_kq``, ``J̇_kq q̇`` (METHOD §4)."""
    return straight_mass_points(model.mp_alpha, path_points(model, kin))


def mass_point_positions(model, q):
    """World positions of every muscle's mass points, (…, nm, K, 3) m.

    Padded entries (muscles with fewer than K points) have zero mass in ``model.mp_mass``.
    """
    return _batch(lambda qq: mass_points(model, forward_kinematics(model, qq)).x, q)
