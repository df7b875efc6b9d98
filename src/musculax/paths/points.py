"""The point-set record shared by every path stage (kept apart so the path modules need no circular import)."""

from __future__ import annotations

import dataclasses

import jax

from .. import spatial


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class PointSet:
    """World kinematics of a set of points, leading shape (nm, n).

    ``x`` (…,3) positions; ``jac`` (…,3,nq) with ``ẋ = jac q̇``; ``bias`` (…,3) ``= J̇ q̇``
    (``None`` where only positions and Jacobians were asked for).
    ``mask`` (nm, n) bool, for path points only: the points that are part of the
    path now (active ones first, see :func:`path_points`); ``None`` otherwise.
    ``wrap``, for path points of models with wrapped muscles only: ``(surface, in_range)``,
    the PointSet (nm, 4W) of each muscle's surface-frame points (per wrap slot: origin,
    origin + e_x, + e_y, + e_z) and the (nm, W, n) bool PathWrap ranges in the order of ``x``.
    """

    x: jax.Array
    jac: jax.Array | None = None
    bias: jax.Array | None = None
    mask: jax.Array | None = None
    wrap: tuple | None = None


def body_points(kin, body, local) -> PointSet:
    """Kinematics of points fixed on bodies: ``body`` (…) int, ``local`` (…, 3) body coordinates.

    ``ẋ = R Γ(x) J_i q̇`` (METHOD §2) and, with the kinematics' velocity stage, its rate from
    ``Ṙ = R[ω]``.
    """
    R = kin.R[body]
    x = spatial.matvec(R, local) + kin.p[body]
    Jb = kin.jac[body]
    # R Γ(x) J = R (J_ν − x × J_ω), the columns' cross products instead of the (3, 6) product with Γ
    jac = spatial.mm(R, Jb[..., 3:, :] - spatial.cross_columns(local, Jb[..., :3, :]))
    bias = None
    if kin.twist is not None:
        bias = spatial.point_bias_acceleration(R, local, kin.twist[body], kin.bias[body])
    return PointSet(x, jac, bias)
