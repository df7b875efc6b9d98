"""Muscle parameter records: OpenSim 4.6 defaults, the loader's nested properties, OpenSim's
formulation-dependent adjustments, and refusal of bad input (naming the muscle)."""

from __future__ import annotations

import dataclasses
import math
import warnings

import jax.numpy as jnp
import numpy as np
import opensim as osim
import pytest

import musculax as mx
from musculax import ModelError
from musculax import muscles as M
from musculax.io.osim import parse_osim
from musculax.joints import functions as fn

from _muscle_oracle import MODELS, degroote_tug, muscles, path_kinematics, set_random_pose


def _muscle(cls, **params):
    return mx.Muscle("m1", [("ground", (0, 0, 0)), ("ground", (0.3, 0, 0))], max_isometric_force=500.0,
                     optimal_fiber_length=0.1, tendon_slack_length=0.2, pennation_angle=0.1,
                     params={"type": cls, **params})


# ------------------------------------------------------------------ defaults
def test_defaults_are_opensims():
    D = M.DEFAULTS
    for cls, obj in (("Thelen2003Muscle", osim.Thelen2003Muscle()),
                     ("Millard2012EquilibriumMuscle", osim.Millard2012EquilibriumMuscle()),
                     ("DeGrooteFregly2016Muscle", osim.DeGrooteFregly2016Muscle()),
                     ("RigidTendonMuscle", osim.RigidTendonMuscle())):
        for k, v in D[cls].items():
            if isinstance(v, dict):
                continue
            got = getattr(obj, "get_" + k)()
            if isinstance(v, (bool, str)):
                assert got == v, (cls, k)
            else:
                assert got == pytest.approx(v, rel=1e-15, abs=0), (cls, k)
    fal = osim.ActiveForceLengthCurve()
    d = D["Millard2012EquilibriumMuscle"]["ActiveForceLengthCurve"]
    assert (fal.getMinActiveFiberLength(), fal.getTransitionFiberLength(), fal.getMaxActiveFiberLength(),
            fal.getShallowAscendingSlope(), fal.getMinValue()) == pytest.approx(
        [d[k] for k in ("min_norm_active_fiber_length", "transition_norm_fiber_length",
                        "max_norm_active_fiber_length", "shallow_ascending_slope", "minimum_value")])
    fv = osim.ForceVelocityCurve()
    d = D["Millard2012EquilibriumMuscle"]["ForceVelocityCurve"]
    assert (fv.getConcentricSlopeAtVmax(), fv.getConcentricSlopeNearVmax(), fv.getIsometricSlope(),
            fv.getEccentricSlopeAtVmax(), fv.getEccentricSlopeNearVmax(), fv.getMaxEccentricVelocityForceMultiplier(),
            fv.getConcentricCurviness(), fv.getEccentricCurviness()) == pytest.approx(list(d.values()))
    # the optional properties left empty: OpenSim fits them, and so does muscle_set
    fpe, fse = osim.FiberForceLengthCurve(), osim.TendonForceLengthCurve()
    g = M.muscle_set([_muscle("Millard2012EquilibriumMuscle")]).groups[0].params
    assert (float(g.fpe_strain_at_zero_force[0]), float(g.fpe_strain_at_one_norm_force[0]),
            float(g.fpe_stiffness_at_low_force[0]), float(g.fpe_stiffness_at_one_norm_force[0]),
            float(g.fpe_curviness[0])) == pytest.approx(
        [fpe.getStrainAtZeroForce(), fpe.getStrainAtOneNormForce(), fpe.getStiffnessAtLowForceInUse(),
         fpe.getStiffnessAtOneNormForceInUse(), fpe.getCurvinessInUse()], rel=1e-15)
    assert (float(g.fse_strain_at_one_norm_force[0]), float(g.fse_stiffness_at_one_norm_force[0]),
            float(g.fse_norm_force_at_toe_end[0]), float(g.fse_curviness[0])) == pytest.approx(
        [fse.getStrainAtOneNormForce(), fse.getStiffnessAtOneNormForceInUse(), fse.getNormForceAtToeEndInUse(),
         fse.getCurvinessInUse()], rel=1e-15)


def test_rigid_tendon_default_curves_are_opensims():
    r = osim.RigidTendonMuscle()
    for name, spec in M.params.RIGID_TENDON_DEFAULT_CURVES.items():
        f = getattr(r, "get_" + name)()
        tab = fn.build_table([fn.check_function(spec, name)], 1)
        xs = np.linspace(min(spec.x) - 0.5, max(spec.x) + 0.5, 300)
        ours = np.array([float(M.rigid_tendon._curve(tab, jnp.asarray([x]))[0]) for x in xs[::5]])
        ref = np.array([f.calcValue(osim.Vector(1, float(x))) for x in xs[::5]])
        np.testing.assert_allclose(ours, ref, rtol=1e-12, atol=1e-12)


def test_minimum_activation_and_default_states():
    mset = M.muscle_set([_muscle("Thelen2003Muscle"), _muscle("DeGrooteFregly2016Muscle"),
                         _muscle("RigidTendonMuscle")])
    assert mset.default_activation == (0.05, 0.5, 0.0)
    assert mset.default_fiber_state == (0.1, 0.5)  # Thelen: ℓ_opt; DeGroote: 0.5 F_max
    assert mset.activation_state == (True, True, False)
    assert float(mset.groups[0].params.minimum_activation[0]) == 0.01


# ------------------------------------------------------------------ loader
def test_loader_keeps_nested_properties():
    doc = parse_osim(str(MODELS / "Tug_of_War_Millard.osim"))
    p = doc.muscles[0].params
    assert p["ActiveForceLengthCurve"]["transition_norm_fiber_length"] == 0.6259
    assert p["ActiveForceLengthCurve"]["type"] == "ActiveForceLengthCurve"
    assert p["ForceVelocityCurve"]["eccentric_slope_near_vmax"] == 0.15
    assert "stiffness_at_one_norm_force" not in p["TendonForceLengthCurve"]  # empty: OpenSim computes it
    assert p["ignore_tendon_compliance"] is False and p["appliesForce"] is True
    assert p["max_contraction_velocity"] == 10.0  # the numeric leaves are unchanged
    g = M.muscle_set(doc.muscles).groups[0].params
    assert float(g.fal_transition_norm_fiber_length[0]) == 0.6259


def test_loader_reads_degroote_strings(tmp_path):
    doc = parse_osim(str(degroote_tug(tmp_path, "implicit")))
    assert doc.muscles[0].params["tendon_compliance_dynamics_mode"] == "implicit"
    assert M.muscle_set(doc.muscles).groups[0].variant == "implicit"


def test_muscle_set_accepts_load_osim_muscles():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        b = mx.io.osim.parse_osim(str(MODELS / "arm26.osim"))
    mset = M.muscle_set(b.muscles)
    assert mset.names == tuple(m.name for m in b.muscles) and mset.n_state == 6


# ------------------------------------------------------------------ OpenSim's adjustments
@pytest.mark.parametrize("damping,rigid", [(0.1, False), (0.0, False), (0.1, True)])
def test_millard_formulation_adjustments_are_opensims(damping, rigid):
    m = osim.Millard2012EquilibriumMuscle("m", 500.0, 0.1, 0.2, 0.1)
    m.set_fiber_damping(damping)
    m.set_ignore_tendon_compliance(rigid)
    fal = m.upd_ActiveForceLengthCurve()
    fal.setMinValue(0.05)
    fv = m.upd_ForceVelocityCurve()
    fv.setCurveShape(0.02, 0.25, 5.0, 0.03, 0.15, 1.4)
    model = osim.Model()
    model.addForce(m)
    model.finalizeFromProperties()
    params = {"fiber_damping": damping, "ignore_tendon_compliance": rigid,
              "ActiveForceLengthCurve": {"minimum_value": 0.05},
              "ForceVelocityCurve": {"concentric_slope_at_vmax": 0.02, "eccentric_slope_at_vmax": 0.03}}
    g = M.muscle_set([_muscle("Millard2012EquilibriumMuscle", **params)]).groups[0]
    assert g.variant == ("rigid" if rigid else "elastic_damped" if damping else "elastic_undamped")
    p = g.params
    assert float(p.fal_minimum_value[0]) == pytest.approx(m.getActiveForceLengthCurve().getMinValue())
    assert float(p.fv_concentric_slope_at_vmax[0]) == pytest.approx(m.getForceVelocityCurve().getConcentricSlopeAtVmax())
    assert float(p.fv_eccentric_slope_at_vmax[0]) == pytest.approx(m.getForceVelocityCurve().getEccentricSlopeAtVmax())
    assert float(p.minimum_fiber_length[0]) == pytest.approx(m.getMinimumFiberLength(), rel=1e-14)
    assert float(p.fiber_damping[0]) == m.getFiberDamping()


# ------------------------------------------------------------------ bad input
def test_unsupported_class_is_refused_by_name():
    with pytest.raises(ModelError, match="'m1'.*Schutte1993Muscle"):
        M.muscle_set([_muscle("Schutte1993Muscle")])


@pytest.mark.parametrize("params,match", [
    ({"FmaxTendonStrain": -0.1}, "FmaxTendonStrain must be > 0"),
    ({"Flen": 0.9}, "Flen must be > 1"),
    ({"minimum_activation": 0.001}, "minimum_activation"),
    ({"ignore_tendon_compliance": True}, "not implemented for Thelen2003Muscle"),
    ({"KshapeActive": float("nan")}, "must be finite"),
    ({"Af": "fast"}, "must be a number"),
])
def test_bad_thelen_properties_are_refused(params, match):
    with pytest.raises(ModelError, match="muscle 'm1' \\(Thelen2003Muscle\\).*" + match):
        M.muscle_set([_muscle("Thelen2003Muscle", **params)])


def test_partial_optional_curve_properties_are_refused():
    with pytest.raises(ModelError, match="'m1'.*all set or all empty"):
        M.muscle_set([_muscle("Millard2012EquilibriumMuscle",
                              TendonForceLengthCurve={"strain_at_one_norm_force": 0.04, "curviness": 0.5})])


def test_non_finite_hill_parameter_is_refused():
    bad = dataclasses.replace(_muscle("Millard2012EquilibriumMuscle"), tendon_slack_length=math.nan)
    with pytest.raises(ModelError, match="'m1'.*tendon_slack_length"):
        M.muscle_set([bad])


def test_nan_input_is_refused_at_the_edge():
    mset = M.muscle_set(parse_osim(str(MODELS / "arm26.osim")).muscles)
    L = np.full(6, 0.3)
    L[2] = np.nan
    with pytest.raises(ModelError, match="L is not finite for muscle\\(s\\) TRImed"):
        M.equilibrate(mset, np.full(6, 0.5), L, np.zeros(6))
    with pytest.raises(ModelError, match="activation must have shape"):
        M.check_inputs(mset, activation=np.zeros(5))


def test_no_equilibrium_is_a_clear_error(tmp_path):
    """DeGroote, a fibre shortening faster than it can: no tendon force in [0, 5] balances it."""
    path = degroote_tug(tmp_path, "explicit")
    mset = M.muscle_set(parse_osim(str(path)).muscles)
    model = osim.Model(str(path))
    state = model.initSystem()
    mus = muscles(model, mset.names)
    rng = np.random.default_rng(1)
    for _ in range(50):  # find a pose OpenSim cannot equilibrate either
        set_random_pose(model, state, rng, 0.5)
        for m in mus:
            m.setActivation(state, 0.5)
        try:
            model.equilibrateMuscles(state)
        except RuntimeError as e:
            assert "same sign at bounds" in str(e)
            break
    else:
        pytest.fail("no failing pose found")
    L, Ld = path_kinematics(mus, state)
    with pytest.raises(ModelError, match="no muscle–tendon equilibrium for muscle\\(s\\) (RightMuscle|LeftMuscle)"):
        M.equilibrate(mset, np.full(2, 0.5), L, Ld)


def test_fiber_at_minimum_length_warns_or_raises():
    """L shorter than the tendon: the fibre sits at its minimum length (OpenSim's warning case)."""
    doc = parse_osim(str(MODELS / "arm26.osim"))
    mset = M.muscle_set(doc.muscles)
    L = np.array([m.tendon_slack_length + m.optimal_fiber_length for m in doc.muscles])
    L[1] = doc.muscles[1].tendon_slack_length * 0.9
    with pytest.warns(M.MuscleWarning, match="TRIlat"):
        s = M.equilibrate(mset, np.full(6, 0.5), L, np.zeros(6))
    assert float(s[1]) == pytest.approx(float(mset.groups[0].params.minimum_fiber_length[1]))
    with pytest.raises(ModelError, match="minimum length.*TRIlat"):
        M.equilibrate(mset, np.full(6, 0.5), L, np.zeros(6), lower_bound="error")


def test_activation_without_dynamics_needs_the_excitation():
    mset = M.muscle_set([_muscle("RigidTendonMuscle")])
    with pytest.raises(ModelError, match="pass excitation"):
        M.actuation(mset, jnp.zeros(1), jnp.zeros(0), jnp.full(1, 0.3), jnp.zeros(1))
    out, sdot = M.actuation(mset, jnp.zeros(1), jnp.zeros(0), jnp.full(1, 0.3), jnp.zeros(1), excitation=jnp.ones(1))
    assert float(out.activation[0]) == 1.0 and sdot.shape == (0,)
    assert float(M.activation_derivative(mset, jnp.zeros(1), jnp.ones(1))[0]) == 0.0
