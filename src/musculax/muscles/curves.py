"""Millard2012's muscle curves, built as OpenSim's ``SmoothSegmentedFunctionFactory`` builds them.

Each builder takes the curve's properties (scalars, one muscle; ``vmap`` for
many) and returns a :class:`~.bezier.Curve`; the control-point construction
is differentiable in the properties. The numbers (the shoulder half-width
``0.05·x2``, the ``1.25`` ascending-limb slope factor, the ``±0.9``
near-vmax points, the tendon's toe construction…) are the published
construction (Millard et al. 2013 and OpenSim 4's factory).
"""

from __future__ import annotations

import jax.numpy as jnp

from .bezier import Curve, chain, corner, scale_curviness, swap_axes


def active_force_length(x0, x1, x3, dydx, ylow, curviness=1.0, x2=1.0) -> Curve:
    """``ActiveForceLengthCurve``: zero below ``x0`` (min_norm_active_fiber_length), a steep
    ascending limb to ``x1`` (transition_norm_fiber_length), a shallow ascending limb of slope
    ``dydx`` (shallow_ascending_slope) to the plateau at ``x2 = 1``, a descending limb to ``x3``
    (max_norm_active_fiber_length); ``ylow`` (minimum_value) is the floor. OpenSim's
    ActiveForceLengthCurve always passes curviness 1."""
    c = scale_curviness(curviness)
    xdelta = 0.05 * x2
    xs = x2 - xdelta
    y0, dydx0 = 0.0, 0.0
    y1 = 1.0 - dydx * (xs - x1)
    dydx01 = 1.25 * (y1 - y0) / (x1 - x0)
    x01 = x0 + 0.5 * (x1 - x0)
    y01 = y0 + 0.5 * (y1 - y0)
    x1s = x1 + 0.5 * (xs - x1)
    y1s = y1 + 0.5 * (1.0 - y1)
    y2, dydx2 = 1.0, 0.0
    y3, dydx3 = 0.0, 0.0
    x23 = (x2 + xdelta) + 0.5 * (x3 - (x2 + xdelta))
    y23 = y2 + 0.5 * (y3 - y2)
    dydx23 = (y3 - y2) / ((x3 - xdelta) - (x2 + xdelta))
    z = jnp.zeros_like(jnp.asarray(x0, float))
    parts = [
        corner(x0 + z, ylow + z, dydx0 + z, x01, y01, dydx01, c),
        corner(x01, y01, dydx01, x1s, y1s, dydx + z, c),
        corner(x1s, y1s, dydx + z, x2 + z, y2 + z, dydx2 + z, c),
        corner(x2 + z, y2 + z, dydx2 + z, x23, y23 + z, dydx23, c),
        corner(x23, y23 + z, dydx23, x3 + z, ylow + z, dydx3 + z, c),
    ]
    return chain(parts, x0, x3, ylow, ylow, 0.0, 0.0)


def _fv_corners(fmax_e, dydx_c, dydx_near_c, dydx_iso, dydx_e, dydx_near_e, conc_curv, ecc_curv):
    cc, ce = scale_curviness(conc_curv), scale_curviness(ecc_curv)
    z = jnp.zeros_like(jnp.asarray(fmax_e, float))
    xc, yc = -1.0 + z, 0.0 + z
    xnc = -0.9 + z
    ync = yc + 0.5 * dydx_near_c * (xnc - xc) + 0.5 * dydx_c * (xnc - xc)
    xiso, yiso = 0.0 + z, 1.0 + z
    xe, ye = 1.0 + z, fmax_e + z
    xne = 0.9 + z
    yne = ye + 0.5 * dydx_near_e * (xne - xe) + 0.5 * dydx_e * (xne - xe)
    return [
        corner(xc, yc, dydx_c + z, xnc, ync, dydx_near_c + z, cc),
        corner(xnc, ync, dydx_near_c + z, xiso, yiso, dydx_iso + z, cc),
        corner(xiso, yiso, dydx_iso + z, xne, yne, dydx_near_e + z, ce),
        corner(xne, yne, dydx_near_e + z, xe, ye, dydx_e + z, ce),
    ]


def force_velocity(conc_slope_at_vmax, conc_slope_near_vmax, iso_slope, ecc_slope_at_vmax,
                   ecc_slope_near_vmax, max_ecc_force, conc_curviness=0.6, ecc_curviness=0.9) -> Curve:
    """``ForceVelocityCurve`` over normalized fibre velocity in [-1, 1] (argument order as OpenSim's
    constructor): 0 at -1, 1 at 0, ``max_ecc_force`` at 1, linear beyond with the slopes at vmax."""
    parts = _fv_corners(max_ecc_force, conc_slope_at_vmax, conc_slope_near_vmax, iso_slope,
                        ecc_slope_at_vmax, ecc_slope_near_vmax, conc_curviness, ecc_curviness)
    return chain(parts, -1.0, 1.0, 0.0, max_ecc_force, conc_slope_at_vmax, ecc_slope_at_vmax)


def force_velocity_inverse(conc_slope_at_vmax, conc_slope_near_vmax, iso_slope, ecc_slope_at_vmax,
                           ecc_slope_near_vmax, max_ecc_force, conc_curviness=0.6,
                           ecc_curviness=0.9) -> Curve:
    """``ForceVelocityInverseCurve``: the same corners with the axes exchanged (force multiplier in,
    normalized velocity out); the end slopes are the reciprocals, so the at-vmax slopes must be > 0."""
    parts = _fv_corners(max_ecc_force, conc_slope_at_vmax, conc_slope_near_vmax, iso_slope,
                        ecc_slope_at_vmax, ecc_slope_near_vmax, conc_curviness, ecc_curviness)
    fwd = chain(parts, -1.0, 1.0, 0.0, max_ecc_force, conc_slope_at_vmax, ecc_slope_at_vmax)
    return swap_axes(fwd, 0.0, max_ecc_force, -1.0, 1.0, 1.0 / conc_slope_at_vmax, 1.0 / ecc_slope_at_vmax)


def fiber_force_length(strain_at_zero, strain_at_one, stiffness_low, stiffness_one, curviness) -> Curve:
    """``FiberForceLengthCurve`` (passive): 0 up to ``1 + strain_at_zero``, 1 at ``1 + strain_at_one``
    with slope ``stiffness_one``, a low-force region of slope ``stiffness_low``; linear beyond."""
    c = scale_curviness(curviness)
    x_zero = 1.0 + strain_at_zero
    x_iso = 1.0 + strain_at_one
    dx = jnp.minimum(0.1 * (1.0 / stiffness_one), 0.1 * (x_iso - x_zero))
    x_low = x_zero + dx
    x_foot = x_zero + 0.5 * (x_low - x_zero)
    y_low = stiffness_low * (x_low - x_foot)
    z = jnp.zeros_like(x_zero)
    parts = [
        corner(x_zero, z, z, x_low, y_low, stiffness_low + z, c),
        corner(x_low, y_low, stiffness_low + z, x_iso, 1.0 + z, stiffness_one + z, c),
    ]
    return chain(parts, x_zero, x_iso, 0.0, 1.0, 0.0, stiffness_one)


def tendon_force_length(strain_at_one, stiffness_one, force_at_toe_end, curviness) -> Curve:
    """``TendonForceLengthCurve``: 0 at slack (normalized length 1), a toe region up to normalized
    force ``force_at_toe_end``, then linear with slope ``stiffness_one`` through (1 + strain, 1)."""
    c = scale_curviness(curviness)
    z = jnp.zeros_like(jnp.asarray(strain_at_one, float))
    x0, y0, dydx0 = 1.0 + z, z, z
    x_iso, y_iso = 1.0 + strain_at_one, 1.0
    y_toe = force_at_toe_end + z
    x_toe = (y_toe - 1.0) / stiffness_one + x_iso
    x_foot = 1.0 + (x_toe - 1.0) / 10.0
    y_foot = 0.0
    y_toe_mid = 0.5 * y_toe
    x_toe_mid = (y_toe_mid - y_iso) / stiffness_one + x_iso
    dydx_toe_mid = (y_toe_mid - y_foot) / (x_toe_mid - x_foot)
    x_ctrl = x_foot + 0.5 * (x_toe_mid - x_foot)
    y_ctrl = y_foot + dydx_toe_mid * (x_ctrl - x_foot)
    parts = [
        corner(x0, y0, dydx0, x_ctrl, y_ctrl, dydx_toe_mid, c),
        corner(x_ctrl, y_ctrl, dydx_toe_mid, x_toe, y_toe, stiffness_one + z, c),
    ]
    return chain(parts, 1.0, x_toe, 0.0, y_toe, 0.0, stiffness_one)


def millard_curve_set(p):
    """``(fal, fv, fv_inverse, fpe, fse)`` of one Millard muscle from its record's curve properties
    (:class:`~.params.MillardParams`, scalar fields). OpenSim builds the inverse force–velocity curve
    with half the near-vmax slopes at vmax (finite end slopes)."""
    fal = active_force_length(p.fal_min_norm_active_fiber_length, p.fal_transition_norm_fiber_length,
                              p.fal_max_norm_active_fiber_length, p.fal_shallow_ascending_slope, p.fal_minimum_value)
    near_c, iso, near_e = p.fv_concentric_slope_near_vmax, p.fv_isometric_slope, p.fv_eccentric_slope_near_vmax
    fmax, cc, ce = p.fv_max_eccentric_velocity_force_multiplier, p.fv_concentric_curviness, p.fv_eccentric_curviness
    fv = force_velocity(p.fv_concentric_slope_at_vmax, near_c, iso, p.fv_eccentric_slope_at_vmax, near_e, fmax, cc, ce)
    fvi = force_velocity_inverse(0.5 * near_c, near_c, iso, 0.5 * near_e, near_e, fmax, cc, ce)
    fpe = fiber_force_length(p.fpe_strain_at_zero_force, p.fpe_strain_at_one_norm_force, p.fpe_stiffness_at_low_force,
                             p.fpe_stiffness_at_one_norm_force, p.fpe_curviness)
    fse = tendon_force_length(p.fse_strain_at_one_norm_force, p.fse_stiffness_at_one_norm_force,
                              p.fse_norm_force_at_toe_end, p.fse_curviness)
    return fal, fv, fvi, fpe, fse
