"""Millard2012EquilibriumMuscle (Millard, Uchida, Seth & Delp 2013, J. Biomech. Eng. 135(2)), as
OpenSim 4.6 implements it.

Curves: the quintic Bézier family of :mod:`.curves` (active and passive
force–length, force–velocity and its inverse, tendon force–length), built
from the group's properties when the group is built and kept in the record
(``p.curves``); :func:`~.params.with_curves` rebuilds them differentiably,
for derivatives with respect to the curve properties.

Formulations (the group's static variant):

* ``elastic_damped`` (OpenSim's default, fibre_damping ≥ 0.001): the fibre
  force ``F_max (a f_L(ℓ̃) f_V(ṽ) + f_P(ℓ̃) + β ṽ)`` balances the tendon,
  ``F_fibre cos φ = F_max f_T``; the normalized fibre velocity ṽ is the root of
  that balance (unique: its left side increases strictly in ṽ), solved by a
  bracketed Newton iteration from the inverse-curve guess, as OpenSim's
  ``calcDampedNormFiberVelocity`` does (to 1e-10 F_max there, to rounding here).
* ``elastic_undamped`` (fibre_damping < 0.001, the classic Hill model):
  ``f_V = (f_T/cos φ − f_P)/(a f_L)`` and ṽ from the force–velocity *inverse*
  curve.
* ``rigid`` (ignore_tendon_compliance): the tendon stays at its slack length;
  the fibre follows the path (ṽ from the path speed; 0 while the path is
  shorter than the tendon, "buckling"), the fibre force (with damping) is
  kept ≥ 0, and the tendon force is its component along the tendon.

The fibre length is clamped to the minimum fibre length; a fibre there and
shortening is held (velocity 0, fibre force 0), as in OpenSim.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from . import bezier, pennation
from .activation import clamp_activation
from .output import MuscleOutput
from .params import SIGNIFICANT_REAL, MillardParams
from .solve import root


def curve_set(p: MillardParams):
    """``(fal, fv, fv_inverse, fpe, fse)`` :class:`~.bezier.Curve` s of one muscle (built with its
    group, :func:`~.params.with_curves`)."""
    return p.curves


def _angle(p, lce):
    return pennation.angle(lce, p.fiber_width, p.pennation_angle_at_optimal, p.maximum_pennation_angle,
                           p.pennation_minimum_fiber_length)


def _damped_residual(v, args):
    fv_curve, a, fal, fpe, beta, rhs = args
    return a * fal * bezier.value(fv_curve, v) + fpe + beta * v - rhs


def damped_velocity(p: MillardParams, fv_curve, a, fal, fpe, fse, cos):
    """The damped model's normalized fibre velocity: the root of
    ``a f_L f_V(ṽ) + f_P + β ṽ = f_T / cos φ`` (``calcDampedNormFiberVelocity``, which Newton-iterates
    to 1e-10 F_max from the inverse curve's guess; here bracketed, to rounding)."""
    beta = p.fiber_damping
    rhs = fse / cos
    # f_V lies in [0, f_max] (the damped model's slopes at vmax are 0), which brackets ṽ
    fmax = p.fv_max_eccentric_velocity_force_multiplier
    lo = (rhs - fpe - a * fal * fmax) / beta - 1e-6
    hi = (rhs - fpe) / beta + 1e-6
    # first guess from the isometric slope (cheaper than OpenSim's inverse-curve guess; the root is
    # the same): f_V ≈ 1 + s_iso ṽ, so (a f_L s_iso + β) ṽ ≈ f_T/cos φ − f_P − a f_L
    guess = (rhs - fpe - a * fal) / (a * fal * p.fv_isometric_slope + beta)
    return root(_damped_residual, lo, hi, (fv_curve, a, fal, fpe, beta, rhs), x0=jnp.clip(guess, -1.0, 1.0),
                iters=40)


def compute(p: MillardParams, a, lce_state, L, Ldot, *, variant="elastic_damped") -> MuscleOutput:
    """One muscle (scalar fields; ``vmap`` over a group): activation ``a``, fibre length state
    ``lce_state`` (m; ignored for ``variant="rigid"``), musculotendon length ``L`` (m) and
    lengthening speed ``Ldot`` (m/s)."""
    fal_c, fv_c, fvi_c, fpe_c, fse_c = curve_set(p)
    fiso, ofl, tsl = p.max_isometric_force, p.optimal_fiber_length, p.tendon_slack_length
    vscale = p.max_contraction_velocity * ofl
    a = clamp_activation(a, p.minimum_activation)
    rigid = variant == "rigid"
    if rigid:
        lce = pennation.fiber_length(L - tsl, p.fiber_width, p.pennation_minimum_fiber_length,
                                     p.maximum_pennation_angle)
        lce = jnp.maximum(lce, p.minimum_fiber_length)
    else:
        lce = jnp.maximum(lce_state, p.minimum_fiber_length)
    lceN = lce / ofl
    phi = _angle(p, lce)
    cos = jnp.cos(phi)
    tl = L - lce * cos
    fal = bezier.value(fal_c, lceN)
    fpe = bezier.value(fpe_c, lceN)
    beta = p.fiber_damping
    if rigid:
        buckled = tl < tsl - SIGNIFICANT_REAL
        vN = jnp.where(buckled, 0.0, Ldot * cos / vscale)
        fv = jnp.where(buckled, 1.0, bezier.value(fv_c, vN))
    elif variant == "elastic_undamped":
        fse = bezier.value(fse_c, tl / tsl)
        fv = (fse / cos - fpe) / (a * fal)
        vN = bezier.value(fvi_c, fv)
    else:
        fse = bezier.value(fse_c, tl / tsl)
        vN = damped_velocity(p, fv_c, a, fal, fpe, fse, cos)
        fv = bezier.value(fv_c, vN)
    held = (lce <= p.minimum_fiber_length) & (vN <= 0.0)  # isFiberStateClamped
    vN = jnp.where(held, 0.0, vN)
    fv = jnp.where(held, 1.0, fv)
    fm = jnp.where(held, 0.0, fiso * (a * fal * fv + fpe + beta * vN))
    if rigid:
        fm = jnp.maximum(fm, 0.0)  # the damping force is saturated so that the fibre only pulls
        T = fm * cos
        state_dot = jnp.zeros_like(lce)
    else:
        T = fiso * fse
        state_dot = vN * vscale
    return MuscleOutput(T, state_dot, lce, phi, vN * vscale, tl, fal, fpe, fv, fm, a)


# ------------------------------------------------------------ equilibrium
def _static_residual(lce, args):
    p, a, L, fal_c, fpe_c, fse_c = args
    lceN = lce / p.optimal_fiber_length
    cos = jnp.cos(_angle(p, lce))
    tl = L - lce * cos
    return (a * bezier.value(fal_c, lceN) + bezier.value(fpe_c, lceN)) * cos - bezier.value(fse_c, tl / p.tendon_slack_length)


def equilibrium(p: MillardParams, a, L, Ldot=0.0):
    """OpenSim's ``computeInitialFiberEquilibrium`` (``equilibrateMuscles``) for one elastic muscle:
    the fibre length (m) where tendon and fibre forces balance **at zero fibre velocity** (OpenSim
    4.6 solves the static problem there, whatever the path speed; ``Ldot`` is accepted and unused).
    Returns ``(fiber_length, status)``: 0 converged, 1 at the minimum fibre length (tendon slack
    even there: OpenSim's warning case), 2 no solution. Bracketed between the minimum fibre length
    and the length at which the tendon goes slack, from OpenSim's first guess.
    """
    del Ldot
    fal_c, _, _, fpe_c, fse_c = curve_set(p)
    a = clamp_activation(a, p.minimum_activation)
    lo = p.minimum_fiber_length
    hi = jnp.sqrt(p.fiber_width ** 2 + jnp.maximum(L - p.tendon_slack_length, 0.0) ** 2)
    hi = jnp.maximum(hi, lo)
    x0 = pennation.fiber_length(L - 1.01 * p.tendon_slack_length, p.fiber_width, p.pennation_minimum_fiber_length,
                                p.maximum_pennation_angle)
    args = (p, a, L, fal_c, fpe_c, fse_c)
    lce = root(_static_residual, lo, hi, args, x0=jnp.clip(jnp.maximum(x0, lo), lo, hi), iters=60)
    r_lo, r_hi, res = jax.vmap(lambda x: _static_residual(x, args))(jax.lax.stop_gradient(jnp.stack([lo, hi, lce])))
    # r(hi) ≥ 0 by construction (slack tendon, fibre force ≥ 0), up to rounding: a fibre too short
    # for any force has r ≡ −f_T ≤ 0 up to the slack point, r(hi) = −1e-16, and its solution is hi
    del r_hi
    at_bound = r_lo >= 0
    ok = jnp.abs(res) <= 1e-9
    lce = jnp.where(at_bound, lo, lce)
    return lce, jnp.where(at_bound, 1, jnp.where(ok & jnp.isfinite(lce), 0, 2))
