"""Hill-type muscle force models matched to OpenSim 4.6 (METHOD §6, issue 11 §2).

Pure JAX functions of ``(parameters, activation, fibre state, L, L̇)``, vectorised over
muscles (``vmap`` inside a group; a Python loop over the few groups only), differentiable by
autodiff to all orders (the iterative solves carry implicit derivatives, :mod:`.solve`).

Models (:data:`MODELS`, keyed by musculax kind; :data:`OPENSIM_CLASSES` maps OpenSim classes):

=================================  ============  ===========================  =============================
OpenSim class                      kind          variants (static)            fibre state (ne entries)
=================================  ============  ===========================  =============================
``Thelen2003Muscle``               thelen        elastic                      fibre length (m)
``Millard2012EquilibriumMuscle``   millard       elastic_damped,              fibre length (m);
                                                 elastic_undamped, rigid      none for ``rigid``
``DeGrooteFregly2016Muscle``       degroote      explicit, implicit, rigid    normalized tendon force;
                                                                              none for ``rigid``
``RigidTendonMuscle``              rigid_tendon  rigid                        none
=================================  ============  ===========================  =============================

Modules: :mod:`.thelen`, :mod:`.millard` (+ :mod:`.curves`, :mod:`.bezier`), :mod:`.degroote`,
:mod:`.rigid_tendon` (the force models and their equilibria), :mod:`.activation`,
:mod:`.pennation`, :mod:`.params` (records, defaults, OpenSim's adjustments), :mod:`.solve`.

Pipeline use (``nm`` muscles, ``ne = mset.n_state`` fibre states)::

    mset = muscles.muscle_set(model_muscles)        # host, once: Muscle / OsimMuscle objects
    s0 = muscles.equilibrate(mset, a0, L0, Ld0)     # host, checked: (ne,), raises ModelError
    out, sdot = muscles.actuation(mset, a, s, L, Ld, excitation=u)   # traced: (nm,) / (ne,)
    adot = muscles.activation_derivative(mset, a, u)                  # traced: (nm,)
    tau = -J_Lq.T @ out.tendon_force

``a``, ``u``, ``L`` (m), ``Ld`` (m/s) are (nm,); ``out`` is a :class:`MuscleOutput` of (nm,)
arrays; ``mset`` is a pytree (jit it as an argument or close over it).

Where OpenSim 4.6's behaviour is followed although it is not the documented one: the first-order
activation clamps the activation only (no ``a_min`` rescaling) and uses ``τd / (0.5 + 1.5a)``;
Millard's ``equilibrateMuscles`` solves the static balance (zero fibre velocity) whatever the
path speed. Where it is not followed: DeGroote's activation time constants are per muscle
(OpenSim keeps the first muscle's in function statics); Thelen's equilibrium is the exact fixed
point of OpenSim's velocity assumption (OpenSim's Newton loop stops on a lagged velocity,
``tests/test_muscles_equilibrium.py``); its fibre-velocity inverse is closed form (OpenSim:
Newton to 1e-8 F_max).
"""

from __future__ import annotations

import functools
import warnings
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..errors import ModelError
from . import activation as activation_models
from . import bezier, curves, degroote, millard, rigid_tendon, thelen
from .output import MuscleOutput
from . import params
from .params import (
    DEFAULTS,
    DeGrooteParams,
    Group,
    MillardParams,
    MuscleSet,
    RigidTendonParams,
    ThelenParams,
    muscle_set,
    supported_classes,
    with_curves,
)


class MuscleWarning(UserWarning):
    """A muscle state OpenSim accepts with a warning (a fibre at its minimum length at equilibrium)."""


class ModelSpec(NamedTuple):
    """One force model: its OpenSim class, variants, fibre-state meaning and functions.

    ``compute(params, a, s, L, Ldot, variant, s_rate)`` evaluates a group (arrays (n,));
    ``equilibrium(params, a, L, Ldot, variant)`` returns ``(s, status)`` (n,) for elastic variants;
    ``activation_rate(params, a, u)`` is ``ȧ`` (n,).
    """

    opensim_class: str
    variants: tuple
    fiber_state: str
    compute: object
    equilibrium: object
    activation_rate: object


def _vmapped(f, **kw):
    return jax.vmap(functools.partial(f, **kw)) if kw else jax.vmap(f)


def _thelen_compute(p, a, s, L, Ld, variant, s_rate):
    return _vmapped(thelen.compute)(p, a, s, L, Ld)


def _millard_compute(p, a, s, L, Ld, variant, s_rate):
    return _vmapped(millard.compute, variant=variant)(p, a, s, L, Ld)


def _degroote_compute(p, a, s, L, Ld, variant, s_rate):
    if variant == "implicit":
        if s_rate is None:
            raise ModelError("DeGrooteFregly2016Muscle in implicit mode needs fiber_state_rate (the normalized "
                             "tendon force derivative, a control)")
        return jax.vmap(functools.partial(degroote.compute, variant=variant))(p, a, s, L, Ld, fT_dot=s_rate)
    return _vmapped(degroote.compute, variant=variant)(p, a, s, L, Ld)


def _first_order(p, a, u):
    return activation_models.first_order_rate(a, u, p.activation_time_constant, p.deactivation_time_constant,
                                              p.minimum_activation)


def _degroote_act(p, a, u):
    return activation_models.degroote_rate(a, u, p.activation_time_constant, p.deactivation_time_constant)


MODELS = {
    "thelen": ModelSpec("Thelen2003Muscle", ("elastic",), "fiber_length", _thelen_compute,
                        lambda p, a, L, Ld, variant: jax.vmap(thelen.equilibrium)(p, a, L, Ld), _first_order),
    "millard": ModelSpec("Millard2012EquilibriumMuscle", ("elastic_damped", "elastic_undamped", "rigid"),
                         "fiber_length", _millard_compute,
                         lambda p, a, L, Ld, variant: jax.vmap(millard.equilibrium)(p, a, L, Ld), _first_order),
    "degroote": ModelSpec("DeGrooteFregly2016Muscle", ("explicit", "implicit", "rigid"), "normalized_tendon_force",
                          _degroote_compute,
                          lambda p, a, L, Ld, variant: jax.vmap(degroote.equilibrium)(p, a, L, Ld), _degroote_act),
    "rigid_tendon": ModelSpec("RigidTendonMuscle", ("rigid",), "none",
                              lambda p, a, s, L, Ld, variant, s_rate: rigid_tendon.compute_group(p, a, s, L, Ld),
                              None, lambda p, a, u: jnp.zeros_like(a)),
}
#: OpenSim class → musculax kind
OPENSIM_CLASSES = {spec.opensim_class: kind for kind, spec in MODELS.items()}


def _take(x, idx, n_expected, what):
    x = jnp.asarray(x)
    if x.shape[-1:] != (n_expected,):
        raise ModelError(f"{what} must have shape (..., {n_expected}), got {x.shape}")
    return x[..., idx]


def actuation(mset: MuscleSet, activation, fiber_state, L, Ldot, *, excitation=None, fiber_state_rate=None):
    """Evaluate every muscle: returns ``(out, fiber_state_dot)``.

    ``activation``, ``L`` (m), ``Ldot`` (m/s) and ``excitation`` are (nm,);
    ``fiber_state`` and ``fiber_state_rate`` are (ne,) (``mset.n_state``). Muscles without an
    activation state (``mset.activation_state`` False: RigidTendonMuscle, ignore_activation_dynamics)
    use ``excitation`` as their activation, so it is required when there are any.
    ``fiber_state_rate`` is the implicit DeGroote mode's derivative control. ``out`` is a
    :class:`MuscleOutput` of (nm,) arrays; ``fiber_state_dot`` is (ne,). Pure and traceable.
    """
    nm, ne = mset.n, mset.n_state
    a_all = jnp.asarray(activation, float)
    if not all(mset.activation_state):
        if excitation is None:
            raise ModelError("muscles without activation dynamics ("
                             + ", ".join(n for n, s in zip(mset.names, mset.activation_state) if not s)
                             + ") take their activation from the excitation: pass excitation=")
        mask = jnp.asarray(np.array(mset.activation_state))
        a_all = jnp.where(mask, a_all, jnp.asarray(excitation, float))
    s_all = jnp.asarray(fiber_state, float)
    if s_all.shape != (ne,):
        raise ModelError(f"fiber_state must have shape ({ne},), got {s_all.shape}")
    L = jnp.asarray(L, float)
    Ldot = jnp.asarray(Ldot, float)
    fields = {f: jnp.zeros((nm,)) for f in MuscleOutput._fields}
    sdot = jnp.zeros((ne,))
    for g in mset.groups:
        spec = MODELS[g.kind]
        a = _take(a_all, g.index, nm, "activation")
        Lg = _take(L, g.index, nm, "L")
        Ldg = _take(Ldot, g.index, nm, "Ldot")
        elastic = g.variant != "rigid"
        s = s_all[g.state_index] if elastic else jnp.zeros_like(Lg)
        rate = None
        if fiber_state_rate is not None and elastic:
            rate = jnp.asarray(fiber_state_rate, float)[g.state_index]
        out = spec.compute(g.params, a, s, Lg, Ldg, g.variant, rate)
        for f in MuscleOutput._fields:
            fields[f] = fields[f].at[g.index].set(getattr(out, f))
        if elastic:
            sdot = sdot.at[g.state_index].set(out.fiber_state_dot)
    return MuscleOutput(**fields), sdot


def tendon_force(mset: MuscleSet, activation, fiber_state, L, Ldot, **kw):
    """The tension ``T`` (nm,) in N: ``actuation(...)[0].tendon_force``."""
    return actuation(mset, activation, fiber_state, L, Ldot, **kw)[0].tendon_force


def activation_derivative(mset: MuscleSet, activation, excitation):
    """``ȧ`` (nm,) 1/s: each model's activation dynamics; 0 for muscles without an activation state."""
    a = jnp.asarray(activation, float)
    u = jnp.asarray(excitation, float)
    out = jnp.zeros((mset.n,))
    for g in mset.groups:
        rate = MODELS[g.kind].activation_rate(g.params, a[g.index], u[g.index])
        rate = jnp.where(jnp.asarray(np.array(g.activation_state)), rate, 0.0)
        out = out.at[g.index].set(rate)
    return out


def equilibrium(mset: MuscleSet, activation, L, Ldot):
    """The equilibrium fibre state ``(s, status)`` (ne,) for activation, L, L̇ (nm,): OpenSim's
    ``equilibrateMuscles`` per model (traceable; ``status`` 0 converged, 1 fibre at its minimum
    length, 2 no solution). :func:`equilibrate` is the checked host-side entry."""
    a = jnp.asarray(activation, float)
    L = jnp.asarray(L, float)
    Ldot = jnp.asarray(Ldot, float)
    s = jnp.zeros((mset.n_state,))
    st = jnp.zeros((mset.n_state,), jnp.int32)
    for g in mset.groups:
        if g.variant == "rigid":
            continue
        sg, stg = MODELS[g.kind].equilibrium(g.params, a[g.index], L[g.index], Ldot[g.index], g.variant)
        s = s.at[g.state_index].set(sg)
        st = st.at[g.state_index].set(stg.astype(jnp.int32))
    return s, st


@functools.lru_cache(maxsize=None)
def _jitted_equilibrium():
    return jax.jit(equilibrium)


def check_inputs(mset: MuscleSet, **arrays):
    """Host-side edge check: every array (nm,) must be finite; raises ModelError naming the muscles."""
    for name, x in arrays.items():
        x = np.asarray(x, float)
        if x.shape != (mset.n,):
            raise ModelError(f"{name} must have shape ({mset.n},), got {x.shape}")
        bad = [mset.names[i] for i in np.flatnonzero(~np.isfinite(x))]
        if bad:
            raise ModelError(f"{name} is not finite for muscle(s) {', '.join(bad)}")


def equilibrate(mset: MuscleSet, activation, L, Ldot, *, lower_bound="warn"):
    """Initial fibre state (ne,) for activation, L (m), L̇ (m/s) (nm,), as OpenSim's ``equilibrateMuscles``.

    Host-side and checked: non-finite inputs and states with no equilibrium raise
    :class:`~musculax.ModelError` naming the muscles; a fibre that must sit at its minimum length
    (the tendon slack even there) is OpenSim's warning case: ``lower_bound="warn"`` (a
    :class:`MuscleWarning`, the state is the minimum length, as OpenSim), ``"error"`` or ``"ignore"``.
    """
    check_inputs(mset, activation=activation, L=L, Ldot=Ldot)
    s, st = _jitted_equilibrium()(mset, jnp.asarray(activation, float), jnp.asarray(L, float),
                                  jnp.asarray(Ldot, float))
    st = np.asarray(st)
    names = [mset.names[i] for i in mset.state_muscles]
    failed = [names[i] for i in np.flatnonzero(st == 2)]
    if failed:
        raise ModelError("no muscle–tendon equilibrium for muscle(s) " + ", ".join(failed)
                         + " at the given activation, length and speed (the fibre and tendon forces never "
                         "balance in the model's range)")
    low = [names[i] for i in np.flatnonzero(st == 1)]
    if low:
        msg = "fibre at its minimum length at equilibrium (tendon slack) for muscle(s) " + ", ".join(low)
        if lower_bound == "error":
            raise ModelError(msg)
        if lower_bound == "warn":
            warnings.warn(MuscleWarning(msg), stacklevel=2)
    return s


def default_activation(mset: MuscleSet):
    """OpenSim's ``default_activation`` of every muscle (nm,)."""
    return jnp.asarray(np.array(mset.default_activation, float))


def default_fiber_state(mset: MuscleSet):
    """OpenSim's default fibre state (ne,) (before equilibration)."""
    return jnp.asarray(np.array(mset.default_fiber_state, float))


__all__ = [
    "DEFAULTS", "DeGrooteParams", "Group", "MODELS", "MillardParams", "ModelSpec", "MuscleOutput", "MuscleSet",
    "MuscleWarning", "OPENSIM_CLASSES", "RigidTendonParams", "ThelenParams", "activation_derivative",
    "activation_models", "actuation", "bezier", "check_inputs", "curves", "default_activation",
    "default_fiber_state", "degroote", "equilibrate", "equilibrium", "millard", "muscle_set", "rigid_tendon",
    "params", "supported_classes", "tendon_force", "thelen", "with_curves",
]
