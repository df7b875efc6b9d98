"""DeGrooteFregly2016Muscle (De Groote, Kinney, Rao & Fregly 2016, Ann. Biomed. Eng. 44(10),
2922-2936), as OpenSim 4.6 implements it (the published curves with OpenSim's adjusted constants,
so that f_L(1) = 1, f_V(−1) = 0, f_V(0) = 1 and f_T(1) = 0).

Curves (normalized fibre length ``ℓ̃``, velocity ``ṽ`` in ℓ_opt·vmax per second):

* active force–length: the sum of three Gaussian-like terms
  ``b1 exp(−½ (x − b2)² / (b3 + b4 x)²)`` at ``x = (ℓ̃ − 1)/active_force_width_scale + 1``;
* passive: ``(exp(kPE (ℓ̃ − 1)/e0) − o)/(exp(kPE) − o)``, ``o = exp(kPE (0.2 − 1)/e0)``,
  ``kPE = 4``, ``e0`` = passive_fiber_strain_at_one_norm_force (0 if ignored);
* force–velocity: ``d1 ln(d2 ṽ + d3 + √((d2 ṽ + d3)² + 1)) + d4``, with its closed-form inverse;
* tendon: ``c1 exp(kT (ℓ̃_T − c2)) − c3``, ``kT = ln((1 + c3)/c1)/(1 + e_T − c2)``.

State: the normalized tendon force ``f_T`` (elastic tendon). ``explicit``
mode (OpenSim's default, used by forward simulation): the fibre velocity
follows from inverting the force–velocity curve at
``f_V = (f_T/cos φ − f_P)/(a f_L)``; the state derivative is
``ḟ_T = f_T'(ℓ̃_T) · (L̇ − v cos⁻¹φ)/ℓ_s``. (As in OpenSim, fibre damping enters the
fibre force but not this inversion.) ``implicit`` mode: the derivative ``ḟ_T``
is an input (a control, as in Moco); the tendon velocity follows from it and
the fibre force from the fibre velocity, and the equilibrium residual
``T − F cos φ`` must be driven to zero by the caller. ``rigid``: tendon at its
slack length, ``T = F cos φ``. Activation is used as given (no clamping).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .output import MuscleOutput
from .params import DeGrooteParams
from .solve import root

# OpenSim 4.6's constants (DeGrooteFregly2016Muscle.h)
B1 = (0.8150671134243542, 0.433004984392647, 0.1)
B2 = (1.055033428970575, 0.716775413397760, 1.0)
B3 = (0.162384573599574, -0.029947116970696, 0.353553390593274)
B4 = (0.063303448465465, 0.200356847296188, 0.0)
KPE = 4.0
C1, C2, C3 = 0.2, 1.0, 0.2
D1, D2, D3, D4 = -0.3211346127989808, -8.149, -0.374, 0.8825327733249912
MIN_NORM_FIBER_LENGTH, MAX_NORM_FIBER_LENGTH = 0.2, 1.8
MIN_NORM_TENDON_FORCE, MAX_NORM_TENDON_FORCE = 0.0, 5.0


def active_force_length_multiplier(p: DeGrooteParams, lceN):
    x = (lceN - 1.0) / p.active_force_width_scale + 1.0
    return sum(b1 * jnp.exp(-0.5 * (x - b2) ** 2 / (b3 + b4 * x) ** 2) for b1, b2, b3, b4 in zip(B1, B2, B3, B4))


def passive_force_length_multiplier(p: DeGrooteParams, lceN):
    e0 = p.passive_fiber_strain_at_one_norm_force
    offset = jnp.exp(KPE * (MIN_NORM_FIBER_LENGTH - 1.0) / e0)
    f = (jnp.exp(KPE * (lceN - 1.0) / e0) - offset) / (jnp.exp(KPE) - offset)
    return jnp.where(p.ignore_passive_fiber_force > 0.5, 0.0, f)


def force_velocity_multiplier(vN):
    t = D2 * vN + D3
    return D1 * jnp.log(t + jnp.sqrt(t * t + 1.0)) + D4


def force_velocity_inverse(fv):
    return (jnp.sinh((fv - D4) / D1) - D3) / D2


def _kT(p):
    return jnp.log((1.0 + C3) / C1) / (1.0 + p.tendon_strain_at_one_norm_force - C2)


def tendon_force_multiplier(p: DeGrooteParams, tlN):
    return C1 * jnp.exp(_kT(p) * (tlN - C2)) - C3


def tendon_force_length_inverse(p: DeGrooteParams, fT):
    """Normalized tendon length for normalized tendon force ``fT`` (> −c3)."""
    return jnp.log((fT + C3) / C1) / _kT(p) + C2


def _geometry(p, L, tlN):
    tl = p.tendon_slack_length * tlN
    along = L - tl
    lce = jnp.sqrt(along * along + p.fiber_width ** 2)
    cos = along / lce
    phi = jnp.arcsin(p.fiber_width / lce)
    return tl, lce, cos, phi


def compute(p: DeGrooteParams, a, fT, L, Ldot, *, variant="explicit", fT_dot=None) -> MuscleOutput:
    """One muscle (scalar fields; ``vmap`` over a group): activation ``a``, normalized tendon force
    state ``fT`` (ignored for ``variant="rigid"``), musculotendon length ``L`` (m), lengthening
    speed ``Ldot`` (m/s); ``fT_dot`` (1/s) is the implicit mode's derivative input."""
    return _compute(p, a, fT, L, Ldot, variant, fT_dot)[0]


def _compute(p, a, fT, L, Ldot, variant, fT_dot):
    """:func:`compute` and ``cos φ`` as OpenSim uses it (``(L − ℓ_T)/ℓ``: negative when the tendon
    is longer than the path, although the reported angle ``asin(w/ℓ)`` stays in [0, π/2])."""
    fiso, ofl, tsl = p.max_isometric_force, p.optimal_fiber_length, p.tendon_slack_length
    vscale = p.max_contraction_velocity * ofl
    tlN = jnp.ones_like(L) if variant == "rigid" else tendon_force_length_inverse(p, fT)
    tl, lce, cos, phi = _geometry(p, L, tlN)
    lceN = lce / ofl
    fal = active_force_length_multiplier(p, lceN)
    fpe = passive_force_length_multiplier(p, lceN)
    kT = _kT(p)
    dfT_dtlN = C1 * kT * jnp.exp(kT * (tlN - C2))
    if variant == "explicit":
        fv = (fT / cos - fpe) / (a * fal)
        vN = force_velocity_inverse(fv)
        v = vN * vscale
        tendon_v = Ldot - v / cos
        state_dot = tendon_v / tsl * dfT_dtlN
    else:
        if variant == "rigid":
            tendon_v = jnp.zeros_like(L)
            state_dot = jnp.zeros_like(L)
        else:  # implicit: the derivative is given
            state_dot = jnp.asarray(fT_dot, L.dtype) * jnp.ones_like(L)
            tendon_v = tsl * state_dot / dfT_dtlN
        v = (Ldot - tendon_v) * cos
        vN = v / vscale
        fv = force_velocity_multiplier(vN)
    fm = fiso * (a * fal * fv + fpe + p.fiber_damping * vN)
    T = fm * cos if variant == "rigid" else fiso * fT
    return MuscleOutput(T, state_dot, lce, phi, v, tl, fal, fpe, fv, fm, a), cos


def implicit_residual(p: DeGrooteParams, a, fT, L, Ldot, fT_dot):
    """``T − F cos φ`` (N) in implicit mode (OpenSim's ``calcEquilibriumResidual`` returns it / F_max)."""
    out, cos = _compute(p, a, fT, L, Ldot, "implicit", fT_dot)
    return out.tendon_force - out.fiber_force * cos


def _residual(fT, args):
    p, a, L, Ldot = args
    return implicit_residual(p, a, fT, L, Ldot, 0.0) / p.max_isometric_force


def equilibrium(p: DeGrooteParams, a, L, Ldot):
    """OpenSim's ``computeInitialFiberEquilibrium`` for one elastic muscle: the normalized tendon
    force in [0, 5] zeroing the implicit residual with ``ḟ_T = 0`` (the tendon length is held, so
    the fibre takes the whole path speed). Returns ``(fT, status)``: 0 converged, 2 no solution
    (no sign change on [0, 5]: e.g. a fibre shortening faster than vmax, or a tendon force > 5 F_max).
    OpenSim bisects to 1e-10; the root here is bracketed Newton, to rounding."""
    args = (p, a, L, Ldot)
    lo, hi = jnp.asarray(MIN_NORM_TENDON_FORCE), jnp.asarray(MAX_NORM_TENDON_FORCE)
    fT = root(_residual, lo, hi, args, iters=60)
    r_lo, r_hi, res = jax.vmap(lambda x: _residual(x, args))(jax.lax.stop_gradient(jnp.stack([lo, hi, fT])))
    ok = (r_lo * r_hi <= 0) & (jnp.abs(res) <= 1e-9) & jnp.isfinite(fT)
    return fT, jnp.where(ok, 0, 2)
