"""Thelen2003Muscle (Thelen 2003, J. Biomech. Eng. 125(1), 70-77), as OpenSim 4.6 implements it.

Curves (normalized fibre length ``ℓ̃ = ℓ/ℓ_opt``, tendon strain ``ε``):

* active force–length: ``exp(−(ℓ̃ − 1)² / KshapeActive)``;
* passive: ``(exp(KshapePassive (ℓ̃ − 1)/FmaxMuscleStrain) − 1)/(exp(KshapePassive) − 1)``
  for ``ℓ̃ > 1``, else 0;
* tendon: 0 for ``ε ≤ 0``; an exponential toe
  ``F_toe (exp(k_toe ε/ε_toe) − 1)/(exp(k_toe) − 1)`` up to
  ``ε_toe = 99 e0 e³ / (166 e³ − 67)`` (``e0`` = FmaxTendonStrain, ``k_toe = 3``,
  ``F_toe = 0.33``), then linear with slope ``k_lin = 0.67/(e0 − ε_toe)``;
* force–velocity: Thelen's eq. 6-7 give the normalized fibre velocity for a
  given active force ``F = a·f_L·f_V`` (hyperbolic, concentric for
  ``F ≤ a f_L``, eccentric towards the asymptote ``Flen·a f_L``), linearly
  extrapolated below ``F = 0`` and above ``fv_linear_extrap_threshold·Flen·a f_L``.

The fibre velocity follows from the equilibrium of tendon and fibre: the
active force ``F = T/(F_max cos φ) − f_P`` is turned into a velocity by the
force–velocity relation (:func:`norm_fiber_velocity`), so the model's state is
the fibre length alone. Activation is clamped to [minimum_activation, 1] for
the force; a fibre at its minimum length and shortening is held
(velocity 0, fibre force 0), as OpenSim does.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from . import pennation
from .activation import clamp_activation
from .output import MuscleOutput
from .params import SIGNIFICANT_REAL, ThelenParams
from .solve import root

_KTOE, _FTOE = 3.0, 0.33


def _toe(e0):
    e3 = jnp.exp(3.0)
    etoe = 99.0 * e0 * e3 / (166.0 * e3 - 67.0)
    klin = 0.67 / (e0 - etoe)
    return etoe, klin


def tendon_force_multiplier(p: ThelenParams, tlN):
    """Normalized tendon force ``f_T`` at normalized tendon length ``tlN`` (``calcfse``)."""
    x = tlN - 1.0
    etoe, klin = _toe(p.FmaxTendonStrain)
    xt = jnp.minimum(x, etoe)  # keep the unused exponential branch finite
    toe = _FTOE / (jnp.exp(_KTOE) - 1.0) * (jnp.exp(_KTOE * xt / etoe) - 1.0)
    return jnp.where(x > etoe, klin * (x - etoe) + _FTOE, jnp.where(x > 0.0, toe, 0.0))


def _tendon_slope(p: ThelenParams, tlN):
    """``d f_T / d tlN`` (``calcDfseDtlN``)."""
    x = tlN - 1.0
    etoe, klin = _toe(p.FmaxTendonStrain)
    xt = jnp.minimum(x, etoe)
    toe = _FTOE / (jnp.exp(_KTOE) - 1.0) * (_KTOE / etoe) * jnp.exp(_KTOE * xt / etoe)
    return jnp.where(x > etoe, klin, jnp.where(x > 0.0, toe, 0.0))


def active_force_length_multiplier(p: ThelenParams, lceN):
    """``calcfal``: Gaussian of width ``KshapeActive``."""
    return jnp.exp(-((lceN - 1.0) ** 2) / p.KshapeActive)


def passive_force_length_multiplier(p: ThelenParams, lceN):
    """``calcfpe``: exponential above the optimal length, 0 below."""
    e = jnp.exp(p.KshapePassive * (jnp.maximum(lceN, 1.0) - 1.0) / p.FmaxMuscleStrain)
    return jnp.where(lceN > 1.0, (e - 1.0) / (jnp.exp(p.KshapePassive) - 1.0), 0.0)


def _b(p, afl, F):
    """Thelen's eq. 7 denominator and its derivative in ``F`` (concentric / eccentric branch)."""
    conc = F <= afl
    c = (2.0 + 2.0 / p.Af) / (p.Flen - 1.0)
    b = jnp.where(conc, afl + F / p.Af, c * (afl * p.Flen - F))
    db = jnp.where(conc, 1.0 / p.Af, -c)
    return b, db


def norm_fiber_velocity(p: ThelenParams, a, fal, F):
    """``calcdlceN``: normalized fibre velocity (in ℓ_opt·vmax per second) for the active force
    ``F = a·f_L·f_V`` (normalized), with the linear extrapolations."""
    afl = a * fal
    k = 0.25 + 0.75 * a
    f_hi = p.fv_linear_extrap_threshold * p.Flen * afl
    inside = (F > 0.0) & (F < f_hi)
    Fc = jnp.clip(F, 0.0, f_hi)  # inside the curve region (b > 0 there)
    b, _ = _b(p, afl, Fc)
    curve = k * (Fc - afl) / b
    F0 = jnp.where(F <= 0.0, 0.0, f_hi)
    b0, db0 = _b(p, afl, F0)
    v0 = k * (F0 - afl) / b0
    slope = k / b0 - k * (F0 - afl) / (b0 * b0) * db0
    return jnp.where(inside, curve, v0 + slope * (F - F0))


def active_force_for_velocity(p: ThelenParams, a, fal, vN):
    """Inverse of :func:`norm_fiber_velocity` (``calcfvInv`` solves it by Newton's method; each
    branch is a Möbius map, so here it is closed form): the active force ``a·f_L·f_V`` for the
    normalized fibre velocity ``vN``."""
    afl = a * fal
    k = 0.25 + 0.75 * a
    c = (2.0 + 2.0 / p.Af) / (p.Flen - 1.0)
    f_hi = p.fv_linear_extrap_threshold * p.Flen * afl
    v_hi = norm_fiber_velocity(p, a, fal, f_hi)
    # concentric extrapolation (F ≤ 0): v = −k + (k/afl)(1 + 1/Af) F
    s_lo = k / afl * (1.0 + 1.0 / p.Af)
    F_lo = (vN + k) / s_lo
    # concentric curve: v (afl + F/Af) = k (F − afl)
    den_c = k - vN / p.Af
    F_c = afl * (k + vN) / jnp.where(den_c > 0, den_c, 1.0)
    # eccentric curve: v c (afl Flen − F) = k (F − afl)
    den_e = k + vN * c
    F_e = afl * (k + vN * c * p.Flen) / jnp.where(den_e > 0, den_e, 1.0)
    # eccentric extrapolation
    b0, db0 = _b(p, afl, f_hi)
    s_hi = k / b0 - k * (f_hi - afl) / (b0 * b0) * db0
    F_x = f_hi + (vN - v_hi) / s_hi
    return jnp.where(vN <= -k, F_lo, jnp.where(vN <= 0.0, F_c, jnp.where(vN < v_hi, F_e, F_x)))


def force_velocity_multiplier(p: ThelenParams, a, fal, vN):
    """``f_V`` for normalized fibre velocity ``vN`` (OpenSim's ``calcfvInv``, ≥ 0)."""
    return jnp.maximum(0.0, active_force_for_velocity(p, a, fal, vN) / (a * fal))


def _lengths(p: ThelenParams, lce, L):
    phi = pennation.angle(lce, p.fiber_width, p.pennation_angle_at_optimal, p.maximum_pennation_angle,
                          p.minimum_fiber_length)
    cos = jnp.cos(phi)
    tl = L - lce * cos
    return phi, cos, tl


def compute(p: ThelenParams, a, lce_state, L, Ldot) -> MuscleOutput:
    """One muscle (scalar fields; ``vmap`` over a group): activation ``a``, fibre length state
    ``lce_state`` (m), musculotendon length ``L`` (m) and lengthening speed ``Ldot`` (m/s)."""
    a = clamp_activation(a, p.minimum_activation)
    lce = jnp.maximum(lce_state, p.minimum_fiber_length)
    lceN = lce / p.optimal_fiber_length
    phi, cos, tl = _lengths(p, lce, L)
    fse = tendon_force_multiplier(p, tl / p.tendon_slack_length)
    fal = active_force_length_multiplier(p, lceN)
    fpe = passive_force_length_multiplier(p, lceN)
    F = fse / cos - fpe
    fv = F / (a * fal)
    vN = norm_fiber_velocity(p, a, fal, F)
    held = (lce_state <= p.minimum_fiber_length) & (vN <= 0.0)  # isFiberStateClamped
    v = jnp.where(held, 0.0, vN * p.max_contraction_velocity * p.optimal_fiber_length)
    fv = jnp.where(held, 1.0, fv)
    fiber_force = jnp.where(held, 0.0, (a * fal * fv + fpe) * p.max_isometric_force)
    return MuscleOutput(fse * p.max_isometric_force, v, lce, phi, v, tl, fal, fpe, fv, fiber_force, a)


# ------------------------------------------------------------ equilibrium
def _stiffness_velocity(p: ThelenParams, a, lce, L, Ldot, fv):
    """OpenSim's velocity sharing (``initMuscleState``'s velocityFunc): the path speed is split between
    fibre and tendon in proportion to the compliances of tendon and fibre (along the tendon), both
    linearized at ``(lce, fv)``. Returns the normalized fibre velocity."""
    fiso, ofl, tsl = p.max_isometric_force, p.optimal_fiber_length, p.tendon_slack_length
    lceN = lce / ofl
    phi, cos, tl = _lengths(p, lce, L)
    fal = active_force_length_multiplier(p, lceN)
    fpe = passive_force_length_multiplier(p, lceN)
    # the curves' slopes (OpenSim's calcDfalDlceN, calcDfpeDlceN, calcDfseDtlN), in closed form
    dfal = -2.0 * (lceN - 1.0) / p.KshapeActive * fal
    kpe = p.KshapePassive / p.FmaxMuscleStrain
    dfpe = jnp.where(lceN > 1.0, kpe * (fpe + 1.0 / (jnp.exp(p.KshapePassive) - 1.0)), 0.0)
    Fm = (a * fal * fv + fpe) * fiso
    dFm = (a * fv * dfal + dfpe) * fiso / ofl
    h2 = p.fiber_width ** 2
    dcos = h2 / (lce ** 3 * jnp.sqrt(jnp.maximum(1.0 - h2 / lce ** 2, 1e-300)))
    KmAT = (dFm * cos + Fm * dcos) * cos
    Kt = _tendon_slope(p, tl / tsl) * fiso / tsl
    den = KmAT + Kt
    share = (jnp.abs(den) > SIGNIFICANT_REAL) & (tl > tsl)
    dtl = jnp.where(share, KmAT / jnp.where(share, den, 1.0), 1.0) * Ldot
    return (Ldot - dtl) * cos / (p.max_contraction_velocity * ofl)


_INNER = 30  # fixed-point iterations of the velocity sharing (a contraction at the speeds of movement;
#              equilibrium() reports status 2 if it has not converged)


def _fv_fixed_point(p, a, lce, L, Ldot):
    fal = active_force_length_multiplier(p, lce / p.optimal_fiber_length)

    def body(_, fv):
        vN = _stiffness_velocity(p, a, lce, L, Ldot, fv)
        return force_velocity_multiplier(p, a, fal, vN)

    fv = jax.lax.fori_loop(0, _INNER, body, jnp.ones_like(lce))
    vN = _stiffness_velocity(p, a, lce, L, Ldot, fv)
    return force_velocity_multiplier(p, a, fal, vN), fv


def _residual(lce, args):
    p, a, L, Ldot = args
    fv, _ = _fv_fixed_point(p, a, lce, L, Ldot)
    lceN = lce / p.optimal_fiber_length
    _, cos, tl = _lengths(p, lce, L)
    fal = active_force_length_multiplier(p, lceN)
    fpe = passive_force_length_multiplier(p, lceN)
    fse = tendon_force_multiplier(p, tl / p.tendon_slack_length)
    return (a * fal * fv + fpe) * cos - fse  # normalized by F_max


def equilibrium(p: ThelenParams, a, L, Ldot):
    """OpenSim's ``computeInitialFiberEquilibrium`` for one muscle: the fibre length (m) where the
    tendon force equals the fibre force along the tendon, the fibre velocity being OpenSim's
    stiffness-shared estimate. Returns ``(fiber_length, status)`` with status 0 converged, 1 at the
    minimum fibre length (tendon slack even there: OpenSim's warning case), 2 no solution.

    Bracketed: the residual is ≥ 0 where the tendon is slack (``ℓ cos φ = L − ℓ_s``) and the solve
    runs between the minimum fibre length and there, from OpenSim's first guess (tendon at 1.01
    slack lengths), so it converges wherever the residual changes sign. A fibre shortening faster
    than it can pull has no balance with a taut tendon: the solution is then the point where the
    tendon goes slack (the residual jumps there, as OpenSim's velocity sharing switches off), which
    OpenSim returns too; likewise a sign change across the residual's jump at ℓ = ℓ_opt.
    """
    a = clamp_activation(a, p.minimum_activation)
    lo = jnp.maximum(p.minimum_fiber_length, 1e-9 * p.optimal_fiber_length)  # 0 for unpennated fibres
    along = L - p.tendon_slack_length
    hi = jnp.sqrt(p.fiber_width ** 2 + jnp.maximum(along, 0.0) ** 2)
    hi = jnp.maximum(hi, lo)
    x0 = pennation.fiber_length(L - 1.01 * p.tendon_slack_length, p.fiber_width, p.minimum_fiber_length,
                                p.maximum_pennation_angle)
    args = (p, a, L, Ldot)
    lce = root(_residual, lo, hi, args, x0=jnp.clip(x0, lo, hi), iters=60)
    d = 1e-9 * p.optimal_fiber_length
    # the checks below need the residual at five points: one vectorised evaluation (one traced copy)
    r_lo, r_hi, r_minus, res, r_plus = jax.vmap(lambda x: _residual(x, args))(
        jax.lax.stop_gradient(jnp.stack([lo, hi, lce - d, lce, lce + d])))
    at_bound = r_lo >= 0
    fv_new, fv_old = _fv_fixed_point(p, a, lce, L, Ldot)
    converged_velocity = jnp.abs(fv_new - fv_old) <= 1e-10 * (1.0 + jnp.abs(fv_new))
    # OpenSim's velocity sharing makes the residual jump where the tendon goes slack (the sharing
    # switches off: a fibre shortening faster than it can pull has no balance with a taut tendon)
    # and at ℓ = ℓ_opt (the passive curve's kink enters the fibre stiffness). A sign change across
    # such a jump is the equilibrium (OpenSim converges onto the slack point too); at the bracket
    # end the residual may round to −1e-16 there (r(hi) ≥ 0 holds by construction only up to rounding).
    del r_hi
    jump = r_minus * r_plus <= 0
    balanced = (jnp.abs(res) <= 1e-9) | jump
    ok = balanced & jnp.isfinite(lce) & converged_velocity
    lce = jnp.where(at_bound, lo, lce)
    status = jnp.where(at_bound, 1, jnp.where(ok, 0, 2))
    return lce, status
