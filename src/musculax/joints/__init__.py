"""Joints: every joint kind as six spatial functions of coordinates (METHOD §3).

All joints share one representation, OpenSim's CustomJoint: three rotations
about unit axes ``a_1, a_2, a_3`` applied in sequence (body-fixed), then three
translations along axes ``b_1, b_2, b_3`` of the parent (joint) frame, each
by a scalar function of coordinates. A joint's transform from its child frame
M to its parent frame F is

    R = Rot(a_1, θ_1) Rot(a_2, θ_2) Rot(a_3, θ_3),   p = Σ_k θ_{3+k} b_k.

Weld, revolute, prismatic, universal, spherical, planar and free joints are
special cases with constant and identity functions; one vectorised code path
serves them all (:func:`joint_local`).
"""

from __future__ import annotations

import dataclasses
from typing import Sequence

import jax.numpy as jnp

from .. import spatial
from .functions import (  # noqa: F401  (re-exported)
    Constant,
    CubicSpline,
    Linear,
    Multiplier,
    PiecewisePolynomial,
    Polynomial,
    Product,
)

_X, _Y, _Z = (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)

#: number of coordinates of each built-in joint kind
JOINT_DOFS = {
    "weld": 0,
    "revolute": 1,
    "prismatic": 1,
    "universal": 2,
    "spherical": 3,
    "planar": 3,
    "free": 6,
    "custom": None,
}
_ALIASES = {"pin": "revolute", "slider": "prismatic", "ball": "spherical", "gimbal": "spherical", "fixed": "weld", "hinge": "revolute"}


@dataclasses.dataclass(frozen=True)
class TransformAxis:
    """One spatial component of a custom joint.

    ``axis``: unit axis (rotation axis or translation direction) in the joint's
    parent frame; ``function``: a function spec from
    :mod:`musculax.joints.functions` (``None`` means the identity of a single
    coordinate, or the constant 0 if ``coordinates`` is empty);
    ``coordinates``: names of the coordinates it reads.
    """

    axis: Sequence[float]
    function: object = None
    coordinates: Sequence[str] = ()


def canonical_kind(kind: str) -> str:
    k = kind.lower()
    return _ALIASES.get(k, k)


def _ident(names, i):
    return TransformAxis(None, Linear(1.0, 0.0), (names[i],))


def standard_axes(kind: str, coord_names: Sequence[str], axis):
    """Rotation and translation TransformAxis triples of a built-in joint kind."""
    zero = lambda ax: TransformAxis(ax, Constant(0.0), ())  # noqa: E731
    rot = [zero(_X), zero(_Y), zero(_Z)]
    tra = [zero(_X), zero(_Y), zero(_Z)]
    n = coord_names
    if kind == "revolute":
        a = tuple(axis) if axis is not None else _Z
        rot[0] = TransformAxis(a, Linear(), (n[0],))
    elif kind == "prismatic":
        a = tuple(axis) if axis is not None else _X
        tra[0] = TransformAxis(a, Linear(), (n[0],))
    elif kind == "universal":
        rot[0] = TransformAxis(_X, Linear(), (n[0],))
        rot[1] = TransformAxis(_Y, Linear(), (n[1],))
    elif kind == "spherical":
        rot = [TransformAxis(a, Linear(), (n[i],)) for i, a in enumerate((_X, _Y, _Z))]
    elif kind == "planar":
        rot[2] = TransformAxis(_Z, Linear(), (n[0],))
        tra[0] = TransformAxis(_X, Linear(), (n[1],))
        tra[1] = TransformAxis(_Y, Linear(), (n[2],))
    elif kind == "free":
        rot = [TransformAxis(a, Linear(), (n[i],)) for i, a in enumerate((_X, _Y, _Z))]
        tra = [TransformAxis(a, Linear(), (n[3 + i],)) for i, a in enumerate((_X, _Y, _Z))]
    elif kind != "weld":
        raise ValueError(f"unknown joint kind {kind!r}")
    return rot, tra


def joint_transform(rot_axes, trans_axes, theta):
    """Joint transforms and motion subspaces of all joints (position only).

    Args (n joints): ``rot_axes``, ``trans_axes`` (n, 3, 3) rows are axes; ``theta`` (n, 6)
    spatial values (3 angles rad, 3 translations m). Returns ``R`` (n,3,3), ``p`` (n,3) of Q
    (child frame M → parent frame F) and ``S`` (n,6,6) with relative twist ``φ_rel = S θ̇`` in M
    coordinates: angular columns ``(R_{k+1} … R_3)ᵀ a_k``, linear columns ``Rᵀ b_k``.
    """
    r = [spatial.axis_angle(rot_axes[:, k], theta[:, k]) for k in range(3)]
    r23 = spatial.mm(r[1], r[2])
    R = spatial.mm(r[0], r23)
    p = jnp.einsum("nk,nki->ni", theta[:, 3:], trans_axes)
    col3 = rot_axes[:, 2]
    col2 = spatial.matvec(jnp.swapaxes(r[2], -1, -2), rot_axes[:, 1])
    col1 = spatial.matvec(jnp.swapaxes(r23, -1, -2), rot_axes[:, 0])
    cols = jnp.stack([col1, col2, col3], -1)  # (n, 3, 3) columns
    lin = jnp.einsum("nji,nkj->nik", R, trans_axes)  # columns Rᵀ b_k
    zero = jnp.zeros_like(cols)
    S = jnp.concatenate([jnp.concatenate([cols, zero], -1), jnp.concatenate([zero, lin], -1)], -2)
    return R, p, S


def joint_bias(S, theta_d, theta_dd):
    """``S θ̈ + Ṡ θ̇`` (n, 6): the relative twist's rate at zero independent acceleration.

    ``S`` from :func:`joint_transform`; ``theta_d`` (n, 6) rates, ``theta_dd`` second derivatives
    at zero independent acceleration. ``d/dt col_k = −(Σ_{j>k} col_j θ̇_j) × col_k`` and
    ``d/dt (Rᵀ b) = −ω × (Rᵀ b)``, so only S is needed.
    """
    cols, lin = S[:, :3, :3], S[:, 3:, 3:]
    rd = theta_d[:, :3]
    w = [cols[..., k] * rd[:, k : k + 1] for k in range(3)]  # ω contributions
    omega = w[0] + w[1] + w[2]
    v = spatial.matvec(lin, theta_d[:, 3:])
    sd_w = -jnp.cross(w[1] + w[2], w[0]) - jnp.cross(w[2], w[1])
    sd_v = -jnp.cross(omega, v)
    return spatial.matvec(S, theta_dd) + jnp.concatenate([sd_w, sd_v], -1)


def joint_local(rot_axes, trans_axes, theta, theta_d, theta_dd):
    """:func:`joint_transform` and :func:`joint_bias` at once: ``R, p, S, S θ̈ + Ṡ θ̇``."""
    R, p, S = joint_transform(rot_axes, trans_axes, theta)
    return R, p, S, joint_bias(S, theta_d, theta_dd)
