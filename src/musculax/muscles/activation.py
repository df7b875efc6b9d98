"""Activation dynamics: excitation ``u`` → activation ``a`` (both dimensionless, per muscle).

* :func:`first_order_rate`: OpenSim's ``MuscleFirstOrderActivationDynamicModel``
  (Thelen2003Muscle, Millard2012EquilibriumMuscle), Thelen (2003) after
  Winters (1995): ``ȧ = (u − a)/τ`` with ``τ = τa (0.5 + 1.5a)`` while
  ``u > a`` (activating) and ``τ = τd / (0.5 + 1.5a)`` otherwise, the
  activation first clamped to ``[a_min, 1]``. OpenSim 4.6 clamps the
  activation only: the excitation is used as given (checked against
  ``osim.MuscleFirstOrderActivationDynamicModel.calcDerivative``), and the
  rescaling ``(a − a_min)/(1 − a_min)`` of OpenSim 3's version is gone, so the
  steady state is ``a = max(u, a_min)``.
* :func:`degroote_rate`: DeGrooteFregly2016Muscle's smooth form (De Groote
  et al. 2016, Ann. Biomed. Eng. 44(10), supplement eq. 1-2):
  ``ȧ = [ (f + ½)/(τa (0.5 + 1.5a)) + (0.5 + 1.5a)(½ − f)/τd ] (u − a)`` with
  ``f = ½ tanh(b (u − a))``, ``b = 0.1`` (OpenSim's constant). No clamping.
"""

from __future__ import annotations

import jax.numpy as jnp

#: DeGrooteFregly2016Muscle's tanh smoothing constant (OpenSim 4.6, hard-coded)
DEGROOTE_TANH_STEEPNESS = 0.1


def clamp_activation(a, a_min):
    """OpenSim's ``clampActivation``: ``a`` limited to [a_min, 1]."""
    return jnp.minimum(1.0, jnp.maximum(a_min, a))


def first_order_rate(a, u, tau_a, tau_d, a_min):
    """``ȧ`` (1/s) of ``MuscleFirstOrderActivationDynamicModel``; arguments broadcast."""
    ac = clamp_activation(a, a_min)
    z = 0.5 + 1.5 * ac
    tau = jnp.where(u > ac, tau_a * z, tau_d / z)
    return (u - ac) / tau


def degroote_rate(a, u, tau_a, tau_d, b=DEGROOTE_TANH_STEEPNESS):
    """``ȧ`` (1/s) of DeGrooteFregly2016Muscle (smooth in ``u − a``); arguments broadcast."""
    z = 0.5 + 1.5 * a
    f = 0.5 * jnp.tanh(b * (u - a))
    return ((f + 0.5) / (tau_a * z) + (0.5 - f) * z / tau_d) * (u - a)
