"""Every model's curves and forward outputs against OpenSim 4.6's own objects.

Curves are sampled over their whole domains (and beyond, where OpenSim
extrapolates); forward outputs are compared at random states (activation,
fibre state, coordinates and speeds in range) with OpenSim's path length and
speed as inputs. Tolerances: 1e-9 relative for Thelen, DeGroote and the
rigid-tendon model and the Béziers (OpenSim's u-solve runs to 1e-14, so the
Bézier values agree to ~1e-11, tighter than issue 11's 1e-6); where OpenSim's
own iteration stops earlier (the damped Millard fibre velocity, solved to
1e-10 F_max) the tolerance says so.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import opensim as osim
import pytest

import musculax  # noqa: F401  (x64)
from musculax import muscles as M
from musculax.io.osim import parse_osim
from musculax.muscles import activation, bezier, curves, degroote

from _muscle_oracle import (MODELS, degroote_tug as _degroote_tug, muscles, outputs, path_kinematics, rel_err,
                            rigid_tendon_tug as _rigid_tendon_tug, set_random_pose, undamped_tug as _undamped_tug)

FIELDS = ("tendon_force", "fiber_length", "pennation_angle", "fiber_velocity", "tendon_length",
          "active_force_length", "passive_force_length", "force_velocity", "fiber_force")


# ------------------------------------------------------------ Millard's Béziers
@functools.lru_cache(maxsize=None)
def _curve_fn():
    val = jax.vmap(bezier.value, in_axes=(None, 0))
    der = jax.vmap(jax.grad(bezier.value, argnums=1), in_axes=(None, 0))
    return jax.jit(val), jax.jit(der)


def _compare_curve(curve, oc, xs):
    val, der = _curve_fn()
    knots = np.concatenate([np.asarray(curve.cx)[:, 0], np.asarray(curve.cx)[-1:, 5]])
    xs = np.concatenate([xs, knots])
    y, dy = np.asarray(val(curve, jnp.asarray(xs))), np.asarray(der(curve, jnp.asarray(xs)))
    yo = np.array([oc.calcValue(float(x)) for x in xs])
    dyo = np.array([oc.calcDerivative(float(x), 1) for x in xs])
    return rel_err(y, yo, 1e-3).max(), rel_err(dy, dyo, 1e-3).max()


FAL = [(0.4441, 0.73, 1.8123, 0.8616, 0.1), (0.4441, 0.6259, 1.8123, 0.8616, 0.0), (0.25, 0.77, 1.9, 0.75, 0.0),
       (0.5, 0.7, 1.6, 0.4, 0.05)]
FV = [(0.0, 0.25, 5.0, 0.0, 0.15, 1.4, 0.6, 0.9), (0.125, 0.25, 5.0, 0.075, 0.15, 1.4, 0.6, 0.9),
      (0.05, 0.3, 4.0, 0.02, 0.2, 1.8, 0.3, 0.5)]
FPE = [(0.0, 0.7, 0.2, 2.0 / 0.7, 0.75), (0.0, 0.6, 0.2, 2.0 / 0.6, 0.75), (0.1, 0.6, 0.3, 5.0, 0.4)]
FSE = [(0.049, 1.375 / 0.049, 2.0 / 3.0, 0.5), (0.04, 40.0, 0.5, 0.7), (0.1, 20.0, 0.8, 0.1)]


@pytest.mark.parametrize("props", FAL)
def test_millard_active_force_length(props):
    ev, ed = _compare_curve(curves.active_force_length(*props[:3], props[3], props[4]),
                            osim.ActiveForceLengthCurve(*props), np.linspace(0.0, 2.2, 600))
    assert ev < 1e-9 and ed < 1e-9, (ev, ed)  # measured ≤ 1e-12


@pytest.mark.parametrize("props", FV)
def test_millard_force_velocity_and_inverse(props):
    ev, ed = _compare_curve(curves.force_velocity(*props), osim.ForceVelocityCurve(*props), np.linspace(-1.3, 1.3, 600))
    assert ev < 1e-9 and ed < 1e-9, (ev, ed)
    inv = (0.5 * props[1], props[1], props[2], 0.5 * props[4], props[4], props[5], props[6], props[7])
    ev, ed = _compare_curve(curves.force_velocity_inverse(*inv), osim.ForceVelocityInverseCurve(*inv),
                            np.linspace(-0.2, props[5] + 0.2, 600))
    assert ev < 1e-9 and ed < 1e-9, (ev, ed)


@pytest.mark.parametrize("props", FPE)
def test_millard_fiber_force_length(props):
    ev, ed = _compare_curve(curves.fiber_force_length(*props), osim.FiberForceLengthCurve(*props),
                            np.linspace(0.8, 1.0 + props[1] + 0.3, 600))
    assert ev < 1e-9 and ed < 1e-9, (ev, ed)


@pytest.mark.parametrize("props", FSE)
def test_millard_tendon_force_length(props):
    ev, ed = _compare_curve(curves.tendon_force_length(*props), osim.TendonForceLengthCurve(*props),
                            np.linspace(0.95, 1.0 + 1.5 * props[0], 600))
    assert ev < 1e-9 and ed < 1e-9, (ev, ed)


@pytest.mark.parametrize("kind", ["fal", "fv", "fvinv", "fpe", "fse"])
def test_bezier_u_solve_converges_everywhere(kind):
    c = {"fal": lambda: curves.active_force_length(*FAL[1]), "fv": lambda: curves.force_velocity(*FV[2]),
         "fvinv": lambda: curves.force_velocity_inverse(*FV[1]), "fpe": lambda: curves.fiber_force_length(*FPE[2]),
         "fse": lambda: curves.tendon_force_length(*FSE[0])}[kind]()
    xs = jnp.linspace(float(c.x0), float(c.x1), 20001)
    r = jax.jit(jax.vmap(bezier.u_residual_max, in_axes=(None, 0)))(c, xs)
    assert float(r.max()) < 1e-14 * max(1.0, float(jnp.abs(c.x1)))


# ------------------------------------------------------------ forward models
def _forward_case(path, rng, n_trials, speed, set_state):
    """OpenSim outputs and our inputs at random states of every muscle of ``path``."""
    doc = parse_osim(str(path))
    mset = M.muscle_set(doc.muscles)
    model = osim.Model(str(path))
    state = model.initSystem()
    mus = muscles(model, mset.names)
    rows = []
    for _ in range(n_trials):
        set_random_pose(model, state, rng, speed)
        a, s = set_state(model, state, mus, mset, rng)
        model.realizeAcceleration(state)
        L, Ld = path_kinematics(mus, state)
        rows.append((a, s, L, Ld, [outputs(m, state) for m in mus],
                     [m.getStateVariableDerivativeValue(state, m.getStateVariableNames().get(1))
                      if m.getNumStateVariables() > 1 else 0.0 for m in mus]))
    return mset, rows


def _set_fiber_length(model, state, mus, mset, rng):
    """Random activations; fibre lengths either anywhere in [0.3, 1.7] ℓ_opt or such that the tendon
    strain is in [−1 %, 6 %] (near equilibrium, where the velocities are moderate)."""
    a = rng.uniform(0.0, 1.0, len(mus))
    L, _ = path_kinematics(mus, state)
    lce = []
    for m, Li in zip(mus, L):
        lopt = m.getOptimalFiberLength()
        w = lopt * np.sin(m.getPennationAngleAtOptimalFiberLength())
        along = Li - m.getTendonSlackLength() * (1.0 + rng.uniform(-0.01, 0.06))
        near = np.sqrt(along ** 2 + w ** 2) if along > 0 else lopt
        lce.append(near if rng.uniform() < 0.6 and 0.3 * lopt < near < 1.7 * lopt else rng.uniform(0.3, 1.7) * lopt)
    for m, ai, li in zip(mus, a, lce):
        m.setActivation(state, ai)
        m.setFiberLength(state, li)
    return a, np.array(lce)[list(mset.state_muscles)]


def _check_forward(mset, rows, tol):
    act = jax.jit(lambda a, s, L, Ld: M.actuation(mset, a, s, L, Ld, excitation=a))
    worst = {f: 0.0 for f in FIELDS + ("fiber_state_dot",)}
    for a, s, L, Ld, ref, ref_dot in rows:
        out, sdot = act(jnp.asarray(a), jnp.asarray(s), jnp.asarray(L), jnp.asarray(Ld))
        fiso = _max_isometric_force(mset)
        for f in FIELDS:
            ours = np.asarray(getattr(out, f))
            theirs = np.array([r[f] for r in ref])
            # forces relative to max(|F|, 1e-3 F_max): a small force is a difference of O(F_max) terms
            floor = fiso * 1e-3 if f in ("tendon_force", "fiber_force") else 1e-9
            e = np.abs(ours - theirs) / np.maximum(np.abs(theirs), floor)
            worst[f] = max(worst[f], float(e.max()))
        if mset.n_state:
            theirs = np.array(ref_dot)[list(mset.state_muscles)]
            e = np.abs(np.asarray(sdot) - theirs) / np.maximum(np.abs(theirs), 1e-9)
            worst["fiber_state_dot"] = max(worst["fiber_state_dot"], float(e.max()))
    for f, e in worst.items():
        assert e < tol.get(f, tol["default"]), (f, e)
    return worst


def _max_isometric_force(mset):
    fiso = np.zeros(mset.n)
    for g in mset.groups:
        fiso[np.asarray(g.index)] = np.asarray(g.params.max_isometric_force)
    return fiso


@pytest.mark.parametrize("name", ["arm26", "leg6dof9musc"])
def test_thelen_forward_matches_opensim(name):
    rng = np.random.default_rng(11)
    mset, rows = _forward_case(MODELS / f"{name}.osim", rng, 25, 3.0, _set_fiber_length)
    # the sampled states cover Thelen's four force–velocity regions: both linear extrapolations
    # (f_V < 0, f_V > threshold·Flen), the concentric and the eccentric hyperbola
    fv = np.concatenate([[r["force_velocity"] for r in row[4]] for row in rows])
    p = mset.groups[0].params
    top = float(np.min(np.asarray(p.fv_linear_extrap_threshold * p.Flen)))
    assert (fv < 0).any() and ((fv > 0) & (fv < 1)).any() and ((fv > 1) & (fv < top)).any() and (fv > 2).any()
    _check_forward(mset, rows, {"default": 1e-9})  # measured ≤ 1e-13


def test_millard_damped_forward_matches_opensim():
    rng = np.random.default_rng(12)
    mset, rows = _forward_case(MODELS / "Tug_of_War_Millard.osim", rng, 40, 1.0, _set_fiber_length)
    assert [(g.kind, g.variant) for g in mset.groups] == [("millard", "elastic_damped")]
    # OpenSim's damped fibre-velocity Newton stops at 1e-10 F_max (calcDampedNormFiberVelocity): the
    # velocity and f_V agree to ~1e-9 relative, everything else to rounding
    _check_forward(mset, rows, {"default": 1e-9, "fiber_velocity": 1e-6, "force_velocity": 1e-6,
                                "fiber_state_dot": 1e-6, "fiber_force": 1e-6})


def test_millard_undamped_forward_matches_opensim(tmp_path):
    rng = np.random.default_rng(13)
    mset, rows = _forward_case(_undamped_tug(tmp_path), rng, 40, 1.0, _set_fiber_length)
    assert [(g.kind, g.variant) for g in mset.groups] == [("millard", "elastic_undamped")]
    _check_forward(mset, rows, {"default": 1e-9})


def _set_activation_only(model, state, mus, mset, rng):
    a = rng.uniform(0.0, 1.0, len(mus))
    for m, ai in zip(mus, a):
        m.setActivation(state, ai)
    return a, np.zeros(mset.n_state)


def test_millard_rigid_forward_matches_opensim():
    """Rajagopal2016: 34 rigid-tendon (ignore_tendon_compliance) and 46 elastic Millard muscles."""
    rng = np.random.default_rng(14)
    path = MODELS / "Rajagopal2016.osim"

    def state_fn(model, state, mus, mset, rng):
        a = rng.uniform(0.0, 1.0, len(mus))
        for m, ai in zip(mus, a):
            m.setActivation(state, ai)
        lce = []
        for i in mset.state_muscles:
            li = rng.uniform(0.5, 1.5) * mus[i].getOptimalFiberLength()
            mus[i].setFiberLength(state, li)
            lce.append(li)
        return a, np.array(lce)

    mset, rows = _forward_case(path, rng, 6, 1.0, state_fn)
    assert {(g.kind, g.variant) for g in mset.groups} == {("millard", "rigid"), ("millard", "elastic_damped")}
    _check_forward(mset, rows, {"default": 1e-9, "fiber_velocity": 1e-6, "force_velocity": 1e-6,
                                "fiber_state_dot": 1e-6, "fiber_force": 1e-6})


# ------------------------------------------------------------ DeGroote
def test_degroote_curves_match_opensim():
    d = osim.DeGrooteFregly2016Muscle()
    d.set_active_force_width_scale(1.4)
    d.set_passive_fiber_strain_at_one_norm_force(0.45)
    d.set_tendon_strain_at_one_norm_force(0.06)
    d.finalizeFromProperties()
    p = M.DeGrooteParams(*(jnp.asarray(v) for v in (1000.0, 0.1, 0.2, 0.0, 10.0, 0.015, 0.06, 1.4, 0.0, 0.45,
                                                      0.06, 0.0, 0.0)))
    x = np.linspace(0.0, 2.0, 401)
    checks = [
        (degroote.active_force_length_multiplier(p, x), [d.calcActiveForceLengthMultiplier(v) for v in x]),
        (degroote.passive_force_length_multiplier(p, x), [d.calcPassiveForceMultiplier(v) for v in x]),
    ]
    v = np.linspace(-1.2, 1.2, 401)
    checks.append((degroote.force_velocity_multiplier(v),
                   [osim.DeGrooteFregly2016Muscle.calcForceVelocityMultiplier(q) for q in v]))
    fv = np.linspace(0.01, 1.78, 401)
    checks.append((degroote.force_velocity_inverse(fv), [d.calcForceVelocityInverseCurve(q) for q in fv]))
    tl = np.linspace(0.95, 1.1, 401)
    checks.append((degroote.tendon_force_multiplier(p, tl), [d.calcTendonForceMultiplier(q) for q in tl]))
    fT = np.linspace(-0.19, 5.0, 401)
    checks.append((degroote.tendon_force_length_inverse(p, fT), [d.calcTendonForceLengthInverseCurve(q) for q in fT]))
    for ours, ref in checks:
        assert rel_err(ours, ref, 1e-6).max() < 1e-9  # measured ≤ 1e-14


@pytest.mark.parametrize("mode", ["explicit", "implicit", "rigid"])
def test_degroote_forward_matches_opensim(tmp_path, mode):
    path = _degroote_tug(tmp_path, mode)
    rng = np.random.default_rng(15)
    rate = []

    def state_fn(model, state, mus, mset, rng):
        a = rng.uniform(0.05, 1.0, len(mus))
        fT = rng.uniform(0.0, 1.2, len(mus))
        r = rng.uniform(-3.0, 3.0, len(mus))
        for m, ai, fi, ri in zip(mus, a, fT, r):
            m.setActivation(state, ai)
            m.setNormalizedTendonForce(state, fi)
            if mode == "implicit":
                m.setDiscreteVariableValue(state, "implicitderiv_normalized_tendon_force", ri)
        rate.append(r)
        return a, fT[list(mset.state_muscles)]

    mset, rows = _forward_case(path, rng, 40, 0.5, state_fn)
    assert [(g.kind, g.variant) for g in mset.groups] == [("degroote", mode)]
    act = jax.jit(lambda a, s, L, Ld, r: M.actuation(mset, a, s, L, Ld, fiber_state_rate=r))
    worst = 0.0
    n_finite = 0
    for (a, s, L, Ld, ref, ref_dot), r in zip(rows, rate):
        out, sdot = act(jnp.asarray(a), jnp.asarray(s), jnp.asarray(L), jnp.asarray(Ld), jnp.asarray(r))
        for f in FIELDS:
            theirs = np.array([q[f] for q in ref])
            ours = np.asarray(getattr(out, f))
            fin = np.isfinite(theirs)  # a state far from equilibrium may ask f_V⁻¹ beyond its range
            assert np.array_equal(fin, np.isfinite(ours)), f
            n_finite += fin.sum()
            worst = max(worst, float(rel_err(ours[fin], theirs[fin], 1e-6).max(initial=0.0)))
        if mode == "explicit":
            theirs = np.array(ref_dot)
            fin = np.isfinite(theirs)
            worst = max(worst, float(rel_err(np.asarray(sdot)[fin], theirs[fin], 1e-6).max(initial=0.0)))
        elif mode == "implicit":
            np.testing.assert_array_equal(np.asarray(sdot), r)
    assert n_finite > 0.8 * len(rows) * 2 * len(FIELDS)
    assert worst < 1e-9, worst  # measured ≤ 1e-13


# ------------------------------------------------------------ RigidTendonMuscle
@pytest.mark.parametrize("custom", [False, True])
def test_rigid_tendon_muscle_matches_opensim(tmp_path, custom):
    path = _rigid_tendon_tug(tmp_path, custom)
    rng = np.random.default_rng(16)

    def state_fn(model, state, mus, mset, rng):
        u = rng.uniform(0.0, 1.0, len(mus))
        c = model.updControls(state)
        for m, ui in zip(mus, u):
            m.setControls(osim.Vector(1, ui), c)
        model.setControls(state, c)
        return u, np.zeros(0)

    mset, rows = _forward_case(path, rng, 40, 1.0, state_fn)
    assert [(g.kind, g.variant) for g in mset.groups] == [("rigid_tendon", "rigid")]
    assert mset.activation_state == (False, False)
    _check_forward(mset, rows, {"default": 1e-9})
    # the curves themselves over their whole knot range
    doc = parse_osim(str(path))
    g = mset.groups[0]
    model = osim.Model(str(path))
    model.initSystem()
    for k, mu in enumerate(muscles(model, mset.names)):
        for field, lo, hi in (("active_force_length_curve", -5.3, 9.9), ("passive_force_length_curve", -5.0, 5.0),
                              ("force_velocity_curve", -1.2, 1.2)):
            xs = np.linspace(lo, hi, 400)
            tab = jax.tree.map(lambda t: t[k:k + 1], getattr(g.params, field))
            ours = np.array([float(M.rigid_tendon._curve(tab, jnp.asarray([x]))[0]) for x in xs[::8]])
            ref = [getattr(mu, "get_" + field)().calcValue(osim.Vector(1, float(x))) for x in xs[::8]]
            assert rel_err(ours, ref, 1e-6).max() < 1e-9, (field, k)
    assert doc.muscles[0].params["type"] == "RigidTendonMuscle"


# ------------------------------------------------------------ activation dynamics
def test_first_order_activation_matches_opensim():
    mdl = osim.MuscleFirstOrderActivationDynamicModel()
    mdl.set_activation_time_constant(0.012)
    mdl.set_deactivation_time_constant(0.047)
    mdl.set_minimum_activation(0.02)
    mdl.finalizeFromProperties()
    aa, uu = np.meshgrid(np.linspace(-0.1, 1.2, 27), np.linspace(-0.2, 1.3, 31))
    ours = np.asarray(activation.first_order_rate(jnp.asarray(aa), jnp.asarray(uu), 0.012, 0.047, 0.02))
    ref = np.array([[mdl.calcDerivative(float(a), float(u)) for a, u in zip(ra, ru)] for ra, ru in zip(aa, uu)])
    assert rel_err(ours, ref, 1e-9).max() < 1e-12


def test_degroote_activation_matches_opensim(tmp_path):
    # OpenSim 4.6 keeps DeGroote's time constants in function statics (the first muscle's values are
    # used for every muscle), so both muscles share them here
    path = _degroote_tug(tmp_path, "explicit")
    model = osim.Model(str(path))
    state = model.initSystem()
    mset = M.muscle_set(parse_osim(str(path)).muscles)
    mus = muscles(model, mset.names)
    rng = np.random.default_rng(17)
    f = jax.jit(lambda a, u: M.activation_derivative(mset, a, u))
    for _ in range(20):
        a, u = rng.uniform(0.0, 1.0, 2), rng.uniform(-0.1, 1.1, 2)
        for m, ai in zip(mus, a):
            m.setActivation(state, ai)
        model.realizeVelocity(state)
        c = model.updControls(state)
        for m, ui in zip(mus, u):
            m.setControls(osim.Vector(1, ui), c)
        model.setControls(state, c)
        model.realizeAcceleration(state)
        ref = [m.getStateVariableDerivativeValue(state, "activation") for m in mus]
        assert rel_err(f(jnp.asarray(a), jnp.asarray(u)), ref, 1e-9).max() < 1e-12


def test_degroote_equilibrium_residual_matches_opensim(tmp_path):
    """OpenSim's ``calcEquilibriumResidual`` (implicit form, returned / F_max) over lengths that
    include a path shorter than the tendon (cos φ < 0 in OpenSim's bookkeeping)."""
    path = _degroote_tug(tmp_path, "implicit")
    mset = M.muscle_set(parse_osim(str(path)).muscles)
    g = mset.groups[0]
    model = osim.Model(str(path))
    model.initSystem()
    mus = muscles(model, g.names)
    rng = np.random.default_rng(18)
    n = 200
    k = rng.integers(0, 2, n)
    p = jax.tree.map(lambda x: x[k], g.params)
    a, fT = rng.uniform(0.05, 1, n), rng.uniform(0.0, 5.0, n)
    L = np.asarray(p.tendon_slack_length) * rng.uniform(0.8, 1.1, n) + np.asarray(p.optimal_fiber_length) * rng.uniform(
        0.0, 1.5, n)
    Ld, r = rng.uniform(-0.5, 0.5, n), rng.uniform(-2, 2, n)
    ours = jax.jit(jax.vmap(degroote.implicit_residual))(p, *(jnp.asarray(v) for v in (a, fT, L, Ld, r)))
    ref = [mus[ki].calcEquilibriumResidual(*map(float, (Li, Ldi, ai, fi, ri)))
           for ki, Li, Ldi, ai, fi, ri in zip(k, L, Ld, a, fT, r)]
    fiso = np.asarray(p.max_isometric_force)
    assert (L < np.asarray(p.tendon_slack_length) * 1.05).any()
    assert rel_err(np.asarray(ours) / fiso, ref, 1e-3).max() < 1e-9
