"""Muscle parameters: one padded-array record per force model, grouped into a :class:`MuscleSet`.

Design
------
A model's muscles are split into *groups*, one per (model, variant), e.g.
``("millard", "elastic_damped")`` or ``("thelen", "elastic")``; each group
holds one parameter record for its model (:class:`ThelenParams`,
:class:`MillardParams`, :class:`DeGrooteParams`, :class:`RigidTendonParams`)
whose fields are arrays over the group's muscles, and the group's indices
into the model's muscle list and into the fibre-state vector. Why not one
record with every field: the models share only the five Hill parameters,
each has its own curves, and evaluating every model for every muscle and
selecting with ``where`` would cost several times the work and put NaN-prone
branches (fibre velocity of a rigid tendon, a Bézier solve on a Thelen
muscle) under the gradient. Why not one group per model only: the rigid and
elastic, damped and undamped formulations have different states and
equations, so they are static variants, not runtime switches. A typical
OpenSim model has one or two groups; the per-muscle work is vectorised
(``vmap``) inside a group, and the Python loop runs over groups only.

Every field is named after the OpenSim property it holds (units: N, m, rad,
s, 1/s and dimensionless), so a record reads against the OpenSim docs.
Properties a file omits take OpenSim 4.6's defaults (:data:`DEFAULTS`, checked
against the OpenSim 4.6 objects in ``tests/test_muscles_params.py``).
OpenSim's own parameter adjustments are applied when a group is built, as
``Millard2012EquilibriumMuscle::extendFinalizeFromProperties`` does: the
damped and rigid-tendon formulations set the active force–length minimum and
the force–velocity slopes at vmax to 0; the undamped elastic one raises them
to 0.1 and half the near-vmax slopes; the force–velocity *inverse* curve is
built from half the near-vmax slopes.

Fibre state: a vector (ne,) over the muscles that have one, in muscle order:
the fibre length (m) for elastic Thelen and Millard muscles, the normalized
tendon force for elastic DeGroote muscles; rigid-tendon muscles have none.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Mapping, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from ..errors import ModelError
from ..joints import functions as fn

#: SimTK::SignificantReal (eps^(7/8)) and SimTK::Eps, used in OpenSim's guards
SIGNIFICANT_REAL = float(np.finfo(float).eps) ** 0.875
EPS = float(np.finfo(float).eps)

# ----------------------------------------------------------------- defaults
_MAX_PENNATION = math.acos(0.1)  # 84.26°, MuscleFixedWidthPennationModel and the muscles

#: OpenSim 4.6 defaults of every property the models read, per OpenSim class
#: (``Muscle`` base: ``max_contraction_velocity`` 10, the ignore flags false).
DEFAULTS: Mapping[str, Mapping] = {
    "Thelen2003Muscle": {
        "max_contraction_velocity": 10.0, "FmaxTendonStrain": 0.04, "FmaxMuscleStrain": 0.6,
        "KshapeActive": 0.45, "KshapePassive": 5.0, "Af": 0.25, "Flen": 1.4,
        "fv_linear_extrap_threshold": 0.95, "maximum_pennation_angle": _MAX_PENNATION,
        "activation_time_constant": 0.015, "deactivation_time_constant": 0.05, "minimum_activation": 0.01,
        "default_activation": 0.05, "ignore_tendon_compliance": False, "ignore_activation_dynamics": False,
    },
    "Millard2012EquilibriumMuscle": {
        "max_contraction_velocity": 10.0, "fiber_damping": 0.1, "default_activation": 0.05,
        "activation_time_constant": 0.01, "deactivation_time_constant": 0.04, "minimum_activation": 0.01,
        "maximum_pennation_angle": _MAX_PENNATION, "ignore_tendon_compliance": False,
        "ignore_activation_dynamics": False,
        "ActiveForceLengthCurve": {
            "min_norm_active_fiber_length": 0.47 - 0.0259, "transition_norm_fiber_length": 0.73,
            "max_norm_active_fiber_length": 1.8123, "shallow_ascending_slope": 0.8616, "minimum_value": 0.1,
        },
        "ForceVelocityCurve": {
            "concentric_slope_at_vmax": 0.0, "concentric_slope_near_vmax": 0.25, "isometric_slope": 5.0,
            "eccentric_slope_at_vmax": 0.0, "eccentric_slope_near_vmax": 0.15,
            "max_eccentric_velocity_force_multiplier": 1.4, "concentric_curviness": 0.6,
            "eccentric_curviness": 0.9,
        },
        # the optional (stiffness, curviness) properties: all set or all computed (see _millard_fpe)
        "FiberForceLengthCurve": {"strain_at_zero_force": 0.0, "strain_at_one_norm_force": 0.7},
        "TendonForceLengthCurve": {"strain_at_one_norm_force": 0.049},
    },
    "DeGrooteFregly2016Muscle": {
        "max_contraction_velocity": 10.0, "activation_time_constant": 0.015,
        "deactivation_time_constant": 0.06, "default_activation": 0.5, "default_normalized_tendon_force": 0.5,
        "active_force_width_scale": 1.0, "fiber_damping": 0.0, "passive_fiber_strain_at_one_norm_force": 0.6,
        "tendon_strain_at_one_norm_force": 0.049, "ignore_passive_fiber_force": False,
        "tendon_compliance_dynamics_mode": "explicit", "ignore_tendon_compliance": False,
        "ignore_activation_dynamics": False,
    },
    "RigidTendonMuscle": {"max_contraction_velocity": 10.0},
}

# RigidTendonMuscle's default curves (its constructProperties): SimmSpline knots
_RTM_FAL = ((-5.307692, -4.307692, -1.923077, -0.884615, -0.269231, 0.230769, 0.461538, 0.52725, 0.62875,
             0.71875, 0.86125, 1.045, 1.2175, 1.43875, 1.5, 1.615385, 2.0, 2.961538, 3.692308, 5.461538, 9.901902),
            (0.012188, 0.021899, 0.036466, 0.052493, 0.075312, 0.114158, 0.157859, 0.226667, 0.636667, 0.856667,
             0.95, 0.993333, 0.77, 0.246667, 0.193821, 0.133252, 0.072683, 0.044417, 0.036341, 0.021899, 0.007332))
_RTM_FPE = ((-5.0, 0.998, 0.999, 1.0, 1.1, 1.2, 1.3, 1.4, 1.5, 1.6, 1.601, 1.602, 5.0),
            (0.0, 0.0, 0.0, 0.0, 0.035, 0.12, 0.26, 0.55, 1.17, 2.0, 2.0, 2.0, 2.0))
_RTM_FV = ((-1.001, -1.0, -0.95, -0.9, -0.85, -0.8, -0.75, -0.7, -0.65, -0.6, -0.55, -0.5, -0.45, -0.4, -0.35,
            -0.3, -0.25, -0.2, -0.15, -0.1, -0.05, 0.0, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.45, 0.5,
            0.55, 0.6, 0.65, 0.7, 0.75, 0.8, 0.85, 0.9, 0.95, 1.0),
           (0.0, 0.0, 0.010417, 0.021739, 0.034091, 0.047619, 0.0625, 0.078947, 0.097222, 0.117647, 0.140625,
            0.166667, 0.196429, 0.230769, 0.270833, 0.318182, 0.375, 0.444444, 0.53125, 0.642857, 0.791667, 1.0,
            1.482014, 1.601571, 1.655791, 1.686739, 1.706751, 1.720753, 1.731099, 1.739055, 1.745365, 1.75049,
            1.754736, 1.758312, 1.761364, 1.763999, 1.766298, 1.768321, 1.770115, 1.771717, 1.773155, 1.774455))
RIGID_TENDON_DEFAULT_CURVES = {
    "active_force_length_curve": fn.SimmSpline(*_RTM_FAL),
    "passive_force_length_curve": fn.SimmSpline(*_RTM_FPE),
    "force_velocity_curve": fn.SimmSpline(*_RTM_FV),
}


# ------------------------------------------------------------------ records
def _static(**kw):
    return dataclasses.field(metadata={"static": True}, **kw)


def _pytree(cls):
    return jax.tree_util.register_dataclass(dataclasses.dataclass(frozen=True)(cls))


@_pytree
class ThelenParams:
    """Thelen2003Muscle (Thelen 2003, J. Biomech. Eng. 125(1); OpenSim 4.6), fields (n,).

    Lengths m, forces N, angles rad, times s, ``max_contraction_velocity`` in
    optimal fibre lengths per second; ``fiber_width`` = ``optimal_fiber_length ·
    sin(pennation_angle_at_optimal)`` and ``minimum_fiber_length`` (the
    fixed-width pennation model's, ``width / sin(maximum_pennation_angle)``) are
    derived when the group is built.
    """

    max_isometric_force: jax.Array
    optimal_fiber_length: jax.Array
    tendon_slack_length: jax.Array
    pennation_angle_at_optimal: jax.Array
    max_contraction_velocity: jax.Array
    FmaxTendonStrain: jax.Array
    FmaxMuscleStrain: jax.Array
    KshapeActive: jax.Array
    KshapePassive: jax.Array
    Af: jax.Array
    Flen: jax.Array
    fv_linear_extrap_threshold: jax.Array
    maximum_pennation_angle: jax.Array
    activation_time_constant: jax.Array
    deactivation_time_constant: jax.Array
    minimum_activation: jax.Array
    fiber_width: jax.Array
    minimum_fiber_length: jax.Array


@_pytree
class MillardParams:
    """Millard2012EquilibriumMuscle (Millard et al. 2013, J. Biomech. Eng. 135(2); OpenSim 4.6), fields (n,).

    The curve properties carry their curve's prefix: ``fal_*``
    (ActiveForceLengthCurve), ``fv_*`` (ForceVelocityCurve; the inverse curve
    is built from the same fields), ``fpe_*`` (FiberForceLengthCurve, with the
    optional stiffnesses and curviness resolved), ``fse_*``
    (TendonForceLengthCurve, likewise), after OpenSim's adjustments for the
    group's formulation. ``minimum_fiber_length`` is OpenSim's
    ``max(SignificantReal, min_norm_active_fiber_length·ℓ_opt, pennation minimum)``.
    """

    max_isometric_force: jax.Array
    optimal_fiber_length: jax.Array
    tendon_slack_length: jax.Array
    pennation_angle_at_optimal: jax.Array
    max_contraction_velocity: jax.Array
    fiber_damping: jax.Array
    maximum_pennation_angle: jax.Array
    activation_time_constant: jax.Array
    deactivation_time_constant: jax.Array
    minimum_activation: jax.Array
    fal_min_norm_active_fiber_length: jax.Array
    fal_transition_norm_fiber_length: jax.Array
    fal_max_norm_active_fiber_length: jax.Array
    fal_shallow_ascending_slope: jax.Array
    fal_minimum_value: jax.Array
    fv_concentric_slope_at_vmax: jax.Array
    fv_concentric_slope_near_vmax: jax.Array
    fv_isometric_slope: jax.Array
    fv_eccentric_slope_at_vmax: jax.Array
    fv_eccentric_slope_near_vmax: jax.Array
    fv_max_eccentric_velocity_force_multiplier: jax.Array
    fv_concentric_curviness: jax.Array
    fv_eccentric_curviness: jax.Array
    fpe_strain_at_zero_force: jax.Array
    fpe_strain_at_one_norm_force: jax.Array
    fpe_stiffness_at_low_force: jax.Array
    fpe_stiffness_at_one_norm_force: jax.Array
    fpe_curviness: jax.Array
    fse_strain_at_one_norm_force: jax.Array
    fse_stiffness_at_one_norm_force: jax.Array
    fse_norm_force_at_toe_end: jax.Array
    fse_curviness: jax.Array
    fiber_width: jax.Array
    pennation_minimum_fiber_length: jax.Array
    minimum_fiber_length: jax.Array
    #: the five Bézier curves ``(fal, fv, fv_inverse, fpe, fse)`` built from the properties above
    #: when the group is built (:func:`with_curves` rebuilds them, differentiably, after a change)
    curves: tuple = None


def with_curves(p: MillardParams) -> MillardParams:
    """``p`` (fields (n,)) with its Bézier curves rebuilt from its properties. Differentiable: wrap
    a change of the curve properties in it to differentiate with respect to them."""
    from .curves import millard_curve_set

    return dataclasses.replace(p, curves=jax.vmap(millard_curve_set)(p))


@_pytree
class DeGrooteParams:
    """DeGrooteFregly2016Muscle (De Groote et al. 2016, Ann. Biomed. Eng. 44(10); OpenSim 4.6), fields (n,).

    ``ignore_passive_fiber_force`` is 0.0 or 1.0; ``fiber_width`` as for Thelen;
    ``kT`` = ``ln((1 + c3)/c1) / (1 + tendon_strain_at_one_norm_force − c2)``.
    """

    max_isometric_force: jax.Array
    optimal_fiber_length: jax.Array
    tendon_slack_length: jax.Array
    pennation_angle_at_optimal: jax.Array
    max_contraction_velocity: jax.Array
    activation_time_constant: jax.Array
    deactivation_time_constant: jax.Array
    active_force_width_scale: jax.Array
    fiber_damping: jax.Array
    passive_fiber_strain_at_one_norm_force: jax.Array
    tendon_strain_at_one_norm_force: jax.Array
    ignore_passive_fiber_force: jax.Array
    fiber_width: jax.Array


@_pytree
class RigidTendonParams:
    """RigidTendonMuscle (OpenSim 4.6), fields (n,); the three curves as padded
    :class:`~musculax.joints.functions.FunctionTable` s (one function per muscle)."""

    max_isometric_force: jax.Array
    optimal_fiber_length: jax.Array
    tendon_slack_length: jax.Array
    pennation_angle_at_optimal: jax.Array
    max_contraction_velocity: jax.Array
    fiber_width: jax.Array
    active_force_length_curve: fn.FunctionTable
    passive_force_length_curve: fn.FunctionTable
    force_velocity_curve: fn.FunctionTable


@_pytree
class Group:
    """Muscles of one model and variant: ``params`` (fields (n,)), ``index`` (n,) into the muscle
    list, ``state_index`` (n,) into the fibre-state vector (empty arrays for rigid variants)."""

    params: object
    index: jax.Array
    state_index: jax.Array
    kind: str = _static()
    variant: str = _static()
    names: tuple = _static()
    #: per muscle: True where the activation is a state (False: activation = excitation)
    activation_state: tuple = _static()


@_pytree
class MuscleSet:
    """All muscles of a model: ``groups`` and the bookkeeping the pipeline needs.

    ``names`` (nm,), ``kinds`` (nm,) OpenSim class per muscle, ``n_state`` the
    fibre-state length ne, ``state_muscles`` (ne,) the muscle index of each
    fibre-state entry, ``activation_state`` (nm,) whether each muscle has an
    activation state (RigidTendonMuscle and ``ignore_activation_dynamics``
    muscles use the excitation as activation).
    """

    groups: tuple
    names: tuple = _static()
    kinds: tuple = _static()
    n_state: int = _static()
    state_muscles: tuple = _static()
    activation_state: tuple = _static()
    #: OpenSim's ``default_activation`` per muscle (nm,) and default fibre state (ne,)
    #: (``default_fiber_length`` m, or DeGroote's ``default_normalized_tendon_force``)
    default_activation: tuple = _static()
    default_fiber_state: tuple = _static()

    @property
    def n(self) -> int:
        return len(self.names)


# ------------------------------------------------------------ building
def _num(v, where, name):
    if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)):
        raise ModelError(f"{where}: property {name} must be a number, got {v!r}")
    v = float(v)
    if not math.isfinite(v):
        raise ModelError(f"{where}: property {name} must be finite, got {v}")
    return v


def _flag(v, where, name):
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, float)) and v in (0, 1):
        return bool(v)
    if isinstance(v, str) and v.strip().lower() in ("true", "false"):
        return v.strip().lower() == "true"
    raise ModelError(f"{where}: property {name} must be true or false, got {v!r}")


class _Props:
    """A muscle's properties with OpenSim's defaults behind them."""

    def __init__(self, muscle, cls):
        self.m = muscle
        self.cls = cls
        self.p = dict(getattr(muscle, "params", {}) or {})
        self.d = DEFAULTS[cls]
        self.where = f"muscle {muscle.name!r} ({cls})"

    def num(self, name):
        return _num(self.p.get(name, self.d[name]), self.where, name)

    def flag(self, name):
        return _flag(self.p.get(name, self.d.get(name, False)), self.where, name)

    def text(self, name):
        v = self.p.get(name, self.d[name])
        if not isinstance(v, str):
            raise ModelError(f"{self.where}: property {name} must be a string, got {v!r}")
        return v.strip()

    def obj(self, name):
        v = self.p.get(name, {})
        if not isinstance(v, Mapping):
            raise ModelError(f"{self.where}: property {name} must be a {name} object, got {type(v).__name__}")
        return v

    def sub(self, name, key):
        return _num(self.obj(name).get(key, self.d[name][key]), self.where, f"{name}.{key}")

    def hill(self):
        m = self.m
        lopt, lts, phi, fiso = (_num(m.optimal_fiber_length, self.where, "optimal_fiber_length"),
                                _num(m.tendon_slack_length, self.where, "tendon_slack_length"),
                                _num(m.pennation_angle, self.where, "pennation_angle_at_optimal"),
                                _num(m.max_isometric_force, self.where, "max_isometric_force"))
        if fiso <= 0 or lopt <= 0 or lts < 0:
            raise ModelError(f"{self.where}: max_isometric_force and optimal_fiber_length must be > 0 and "
                             f"tendon_slack_length ≥ 0 (got {fiso}, {lopt}, {lts})")
        if not 0 <= phi < math.pi / 2 - SIGNIFICANT_REAL:
            raise ModelError(f"{self.where}: pennation_angle_at_optimal must lie in [0, π/2), got {phi}")
        vmax = self.num("max_contraction_velocity")
        if vmax <= 0:
            raise ModelError(f"{self.where}: max_contraction_velocity must be > 0, got {vmax}")
        return dict(max_isometric_force=fiso, optimal_fiber_length=lopt, tendon_slack_length=lts,
                    pennation_angle_at_optimal=phi, max_contraction_velocity=vmax,
                    fiber_width=lopt * math.sin(phi))

    def check(self, ok, msg):
        if not ok:
            raise ModelError(f"{self.where}: {msg}")


def _pennation_minimum(width, max_pennation):
    """``MuscleFixedWidthPennationModel``'s minimum fibre length."""
    if max_pennation > SIGNIFICANT_REAL:
        return width / math.sin(max_pennation)
    return None  # 1 % of the optimal fibre length, filled in by the caller


def _thelen(muscle):
    P = _Props(muscle, "Thelen2003Muscle")
    for flag in ("ignore_tendon_compliance", "ignore_activation_dynamics"):
        # OpenSim 4.6 refuses both at initSystem ("flag is not currently implemented")
        P.check(not P.flag(flag), f"{flag} is not implemented for Thelen2003Muscle (as in OpenSim)")
    r = P.hill()
    for k in ("FmaxTendonStrain", "FmaxMuscleStrain", "KshapeActive", "KshapePassive", "Af", "Flen",
              "fv_linear_extrap_threshold", "maximum_pennation_angle", "activation_time_constant",
              "deactivation_time_constant", "minimum_activation"):
        r[k] = P.num(k)
    for k in ("FmaxTendonStrain", "FmaxMuscleStrain", "KshapeActive", "KshapePassive", "Af"):
        P.check(r[k] > 0, f"{k} must be > 0, got {r[k]}")
    P.check(r["Flen"] > 1.0, f"Flen must be > 1, got {r['Flen']}")
    P.check(r["fv_linear_extrap_threshold"] > 1.0 / r["Flen"],
            f"fv_linear_extrap_threshold must exceed 1/Flen, got {r['fv_linear_extrap_threshold']}")
    P.check(r["minimum_activation"] >= 0.01, f"minimum_activation must be ≥ 0.01, got {r['minimum_activation']}")
    P.check(0 <= r["maximum_pennation_angle"] <= math.pi / 2, "maximum_pennation_angle must lie in [0, π/2]")
    P.check(r["activation_time_constant"] > 0 and r["deactivation_time_constant"] > 0,
            "time constants must be > 0")
    mn = _pennation_minimum(r["fiber_width"], r["maximum_pennation_angle"])
    r["minimum_fiber_length"] = 0.01 * r["optimal_fiber_length"] if mn is None else mn
    return r, "elastic", True


def _millard_fpe(P):
    name = "FiberForceLengthCurve"
    o = P.obj(name)
    e0, e1 = P.sub(name, "strain_at_zero_force"), P.sub(name, "strain_at_one_norm_force")
    opt = [k in o for k in ("stiffness_at_low_force", "stiffness_at_one_norm_force", "curviness")]
    if all(opt):
        klow, kiso, c = (_num(o[k], P.where, f"{name}.{k}")
                         for k in ("stiffness_at_low_force", "stiffness_at_one_norm_force", "curviness"))
    elif not any(opt):  # FiberForceLengthCurve::ensureCurveUpToDate's fitted values
        klow, kiso, c = 0.2, 2.0 / (e1 - e0), 0.75
    else:
        raise ModelError(f"{P.where}: {name}'s stiffness_at_low_force, stiffness_at_one_norm_force and "
                         "curviness must be all set or all empty (as OpenSim requires)")
    P.check(e1 > e0, f"{name}: strain_at_one_norm_force must exceed strain_at_zero_force")
    P.check(kiso > 1.0 / (e1 - e0), f"{name}: stiffness_at_one_norm_force must exceed 1/(e1 − e0)")
    P.check(0 < klow < 1.0 / (e1 - e0), f"{name}: stiffness_at_low_force must lie in (0, 1/(e1 − e0))")
    P.check(0 <= c <= 1, f"{name}: curviness must lie in [0, 1]")
    return dict(fpe_strain_at_zero_force=e0, fpe_strain_at_one_norm_force=e1, fpe_stiffness_at_low_force=klow,
                fpe_stiffness_at_one_norm_force=kiso, fpe_curviness=c)


def _millard_fse(P):
    name = "TendonForceLengthCurve"
    o = P.obj(name)
    e = P.sub(name, "strain_at_one_norm_force")
    keys = ("stiffness_at_one_norm_force", "norm_force_at_toe_end", "curviness")
    opt = [k in o for k in keys]
    if all(opt):
        k, ftoe, c = (_num(o[q], P.where, f"{name}.{q}") for q in keys)
    elif not any(opt):  # TendonForceLengthCurve::ensureCurveUpToDate's fitted values
        k, ftoe, c = 1.375 / e, 2.0 / 3.0, 0.5
    else:
        raise ModelError(f"{P.where}: {name}'s stiffness_at_one_norm_force, norm_force_at_toe_end and "
                         "curviness must be all set or all empty (as OpenSim requires)")
    P.check(e > 0, f"{name}: strain_at_one_norm_force must be > 0")
    P.check(0 < ftoe < 1, f"{name}: norm_force_at_toe_end must lie in (0, 1)")
    P.check(k > 1.0 / e, f"{name}: stiffness_at_one_norm_force must exceed 1/strain_at_one_norm_force")
    P.check(0 <= c <= 1, f"{name}: curviness must lie in [0, 1]")
    return dict(fse_strain_at_one_norm_force=e, fse_stiffness_at_one_norm_force=k, fse_norm_force_at_toe_end=ftoe,
                fse_curviness=c)


def _millard(muscle):
    P = _Props(muscle, "Millard2012EquilibriumMuscle")
    r = P.hill()
    for k in ("fiber_damping", "maximum_pennation_angle", "activation_time_constant",
              "deactivation_time_constant", "minimum_activation"):
        r[k] = P.num(k)
    rigid = P.flag("ignore_tendon_compliance")
    act_state = not P.flag("ignore_activation_dynamics")
    damped = r["fiber_damping"] >= 0.001  # OpenSim: below MIN_NONZERO_DAMPING_COEFFICIENT it is 0
    if not damped:
        r["fiber_damping"] = 0.0
    P.check(r["fiber_damping"] >= 0, "fiber_damping must be ≥ 0")
    fal, fv = "ActiveForceLengthCurve", "ForceVelocityCurve"
    for k in DEFAULTS[P.cls][fal]:
        r[f"fal_{k}"] = P.sub(fal, k)
    for k in DEFAULTS[P.cls][fv]:
        r[f"fv_{k}"] = P.sub(fv, k)
    near_c, near_e = r["fv_concentric_slope_near_vmax"], r["fv_eccentric_slope_near_vmax"]
    P.check(near_c >= math.sqrt(EPS) and near_e >= math.sqrt(EPS),
            "ForceVelocityCurve's slopes near vmax must be ≥ 1.49e-8")
    if not rigid and not damped:  # classic Hill model, elastic tendon
        variant = "elastic_undamped"
        P.check(r["minimum_activation"] >= 0.01, "minimum_activation must be ≥ 0.01 for the undamped elastic model")
        r["fal_minimum_value"] = max(r["fal_minimum_value"], 0.1)
        r["fv_concentric_slope_at_vmax"] = max(r["fv_concentric_slope_at_vmax"], 0.5 * near_c)
        r["fv_eccentric_slope_at_vmax"] = max(r["fv_eccentric_slope_at_vmax"], 0.5 * near_e)
    else:  # damped (or rigid): singularity-free, so the curves may flatten out
        variant = "rigid" if rigid else "elastic_damped"
        r["minimum_activation"] = min(max(r["minimum_activation"], 0.0), 1.0)
        r["fal_minimum_value"] = min(r["fal_minimum_value"], 0.0)
        r["fv_concentric_slope_at_vmax"] = min(r["fv_concentric_slope_at_vmax"], 0.0)
        r["fv_eccentric_slope_at_vmax"] = min(r["fv_eccentric_slope_at_vmax"], 0.0)
    r.update(_millard_fpe(P))
    r.update(_millard_fse(P))
    x0, x1, x3 = (r["fal_min_norm_active_fiber_length"], r["fal_transition_norm_fiber_length"],
                  r["fal_max_norm_active_fiber_length"])
    P.check(0 <= x0 < x1 < 1.0 < x3, "ActiveForceLengthCurve needs 0 ≤ min < transition < 1 < max")
    P.check(0 <= r["fal_shallow_ascending_slope"] < (1 - r["fal_minimum_value"]) / (1.0 - x1),
            "ActiveForceLengthCurve's shallow_ascending_slope is out of range")
    fmax = r["fv_max_eccentric_velocity_force_multiplier"]
    P.check(fmax > 1 and r["fv_isometric_slope"] > 1, "ForceVelocityCurve needs max force > 1 and isometric slope > 1")
    P.check(r["fv_concentric_slope_at_vmax"] < near_c <= 1 and near_e < fmax - 1,
            "ForceVelocityCurve's slopes are out of range")
    P.check(0 <= r["maximum_pennation_angle"] <= math.pi / 2, "maximum_pennation_angle must lie in [0, π/2]")
    mn = _pennation_minimum(r["fiber_width"], r["maximum_pennation_angle"])
    r["pennation_minimum_fiber_length"] = 0.01 * r["optimal_fiber_length"] if mn is None else mn
    r["minimum_fiber_length"] = max(SIGNIFICANT_REAL, x0 * r["optimal_fiber_length"],
                                    r["pennation_minimum_fiber_length"])
    return r, variant, act_state


_C1, _C2, _C3 = 0.2, 1.0, 0.2  # DeGroote's tendon curve constants (OpenSim 4.6)


def _degroote(muscle):
    P = _Props(muscle, "DeGrooteFregly2016Muscle")
    r = P.hill()
    for k in ("activation_time_constant", "deactivation_time_constant", "active_force_width_scale",
              "fiber_damping", "passive_fiber_strain_at_one_norm_force", "tendon_strain_at_one_norm_force"):
        r[k] = P.num(k)
    r["ignore_passive_fiber_force"] = 1.0 if P.flag("ignore_passive_fiber_force") else 0.0
    P.check(r["activation_time_constant"] > 0 and r["deactivation_time_constant"] > 0, "time constants must be > 0")
    P.check(r["active_force_width_scale"] >= 1, "active_force_width_scale must be ≥ 1")
    P.check(r["fiber_damping"] >= 0, "fiber_damping must be ≥ 0")
    P.check(r["passive_fiber_strain_at_one_norm_force"] > 0 and r["tendon_strain_at_one_norm_force"] > 0,
            "the strains at one norm force must be > 0")
    mode = P.text("tendon_compliance_dynamics_mode")
    P.check(mode in ("explicit", "implicit"), f"tendon_compliance_dynamics_mode must be explicit or implicit, got {mode!r}")
    variant = "rigid" if P.flag("ignore_tendon_compliance") else mode
    return r, variant, not P.flag("ignore_activation_dynamics")


def _rigid_tendon(muscle):
    P = _Props(muscle, "RigidTendonMuscle")
    r = P.hill()
    for k, default in RIGID_TENDON_DEFAULT_CURVES.items():
        f = P.p.get(k, default)
        if isinstance(f, Mapping):
            raise ModelError(f"{P.where}: {k}: {f.get('error', 'not a supported function')}")
        r[k] = fn.check_function(f, f"{P.where}: {k}")
    return r, "rigid", False


#: OpenSim class → (musculax kind, builder)
_BUILDERS = {
    "Thelen2003Muscle": ("thelen", _thelen),
    "Millard2012EquilibriumMuscle": ("millard", _millard),
    "DeGrooteFregly2016Muscle": ("degroote", _degroote),
    "RigidTendonMuscle": ("rigid_tendon", _rigid_tendon),
}
_RECORDS = {"thelen": ThelenParams, "millard": MillardParams, "degroote": DeGrooteParams,
            "rigid_tendon": RigidTendonParams}
_TABLES = ("active_force_length_curve", "passive_force_length_curve", "force_velocity_curve")


def muscle_class(muscle) -> str:
    """The OpenSim class of a muscle (``params["type"]``; a musculax kind name is accepted too)."""
    t = (getattr(muscle, "params", None) or {}).get("type", "Thelen2003Muscle")
    for cls, (kind, _) in _BUILDERS.items():
        if t == kind:
            return cls
    return t


def supported_classes():
    """The OpenSim muscle classes with a model here."""
    return tuple(_BUILDERS)


def has_fiber_state(kind: str, variant: str) -> bool:
    return variant != "rigid"


def muscle_set(muscles: Sequence) -> MuscleSet:
    """Build the :class:`MuscleSet` of ``muscles`` (musculax :class:`~musculax.Muscle` s or the
    loader's ``OsimMuscle`` s: anything with ``name``, the four Hill parameters and ``params``).

    Raises :class:`~musculax.ModelError` naming the muscle for an unsupported class or an invalid
    property, as OpenSim would refuse it.
    """
    rows, names, kinds, act, dact, dstate = [], [], [], [], [], []
    for i, m in enumerate(muscles):
        cls = muscle_class(m)
        if cls not in _BUILDERS:
            raise ModelError(f"muscle {m.name!r}: no force model for OpenSim class {cls} "
                             f"(supported: {', '.join(_BUILDERS)})")
        kind, build = _BUILDERS[cls]
        r, variant, act_state = build(m)
        rows.append((kind, variant, r))
        Pm = _Props(m, cls)
        dact.append(Pm.num("default_activation") if "default_activation" in Pm.d else 0.0)
        if kind == "degroote":
            dstate.append(Pm.num("default_normalized_tendon_force"))
        else:
            dstate.append(_num(Pm.p.get("default_fiber_length", r["optimal_fiber_length"]), Pm.where,
                               "default_fiber_length"))
        names.append(m.name)
        kinds.append(cls)
        act.append(act_state)
    # fibre-state slots in muscle order
    state_of, state_muscles = {}, []
    for i, (kind, variant, _) in enumerate(rows):
        if has_fiber_state(kind, variant):
            state_of[i] = len(state_muscles)
            state_muscles.append(i)
    groups = []
    keys = sorted({(k, v) for k, v, _ in rows}, key=lambda kv: [i for i, r in enumerate(rows) if r[:2] == kv][0])
    for kind, variant in keys:
        idx = [i for i, r in enumerate(rows) if r[:2] == (kind, variant)]
        recs = [rows[i][2] for i in idx]
        cls = _RECORDS[kind]
        fields = {}
        for f in dataclasses.fields(cls):
            if f.name == "curves":
                continue
            if f.name in _TABLES:
                fields[f.name] = fn.build_table([r[f.name] for r in recs], 1)
            else:
                fields[f.name] = jnp.asarray(np.array([r[f.name] for r in recs], float))
        sidx = [state_of[i] for i in idx] if has_fiber_state(kind, variant) else []
        rec = cls(**fields)
        if kind == "millard":
            rec = with_curves(rec)
        groups.append(Group(rec, jnp.asarray(np.array(idx, np.int32)), jnp.asarray(np.array(sidx, np.int32)),
                            kind, variant, tuple(names[i] for i in idx), tuple(act[i] for i in idx)))
    return MuscleSet(tuple(groups), tuple(names), tuple(kinds), len(state_muscles), tuple(state_muscles), tuple(act),
                     tuple(dact), tuple(dstate[i] for i in state_muscles))
