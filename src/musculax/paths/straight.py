"""Type I musculotendons: mass points on a straight line (METHOD §5.1)."""

from __future__ import annotations

from .points import PointSet


def straight_mass_points(alpha, pts):
    """Mass points at fractions ``alpha`` (nm, K) between origin ``pts[:, 0]`` and insertion ``pts[:, 1]``.

    ``x_k = (1−α_k) x_o + α_k x_i``; the Jacobian and its rate are the same
    blend of the end points' (METHOD §5.1). Returns a PointSet of shape (nm, K)
    (``bias`` ``None`` when the end points have none).
    """
    a = alpha[..., None]
    x = (1 - a) * pts.x[:, None, 0] + a * pts.x[:, None, 1]
    jac = (1 - a[..., None]) * pts.jac[:, None, 0] + a[..., None] * pts.jac[:, None, 1]
    bias = None
    if pts.bias is not None:
        bias = (1 - a) * pts.bias[:, None, 0] + a * pts.bias[:, None, 1]
    return PointSet(x, jac, bias)
