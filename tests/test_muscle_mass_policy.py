"""Muscle-mass policies (musculax.muscles.mass): "conserve" keeps OpenSim's total mass, "added" adds on top.

Oracles: OpenSim 4.6's own body masses, and its path points in the default pose (GeometryPath's
current path) for the path length each muscle lays on each body.
"""

import warnings
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import opensim as osim
import pytest

import musculax as mx
from musculax.muscles.mass import MASS_POLICIES, body_shares, physiological_mass

MODELS = Path(__file__).parents[2] / "shared" / "models"
#: bodies that do not move (ground and what is welded to it), per model: the oracle's own list
FIXED = {"arm26": {"ground", "base"}, "leg6dof9musc": {"ground"}, "Rajagopal2016": {"ground"}}
_CACHE = {}


def _load(name, **kw):
    key = (name, repr(sorted(kw.items())))
    if key not in _CACHE:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", mx.io.OsimWarning)
            _CACHE[key] = mx.load_osim(MODELS / f"{name}.osim", **kw)
    return _CACHE[key]


def _opensim_body_masses(name):
    m = osim.Model(str(MODELS / f"{name}.osim"))
    return {m.getBodySet().get(i).getName(): m.getBodySet().get(i).getMass() for i in range(m.getBodySet().getSize())}


@pytest.mark.parametrize("name", ["arm26", "Rajagopal2016"])
def test_conserve_keeps_opensims_total_mass(name):
    ref = _opensim_body_masses(name)
    total = sum(ref.values())
    m = _load(name, muscle_mass="physiological")  # mass_policy="conserve" is the default
    assert float(jnp.sum(m.mp_mass)) > 0.05 * total  # a real share of the body moved into the muscles
    assert abs(m.total_mass() - total) <= 1e-12 * total
    before = np.array([ref[b] for b in m.body_names[1:]])
    after = np.asarray(m.body_mass)[1:]
    assert np.all(after <= before) and np.all((after > 0) | (before == 0))
    assert "mass moved" in m.summary() and "conserve" in m.summary()


def test_added_reproduces_the_old_numbers():
    base = _load("leg6dof9musc")
    m = _load("leg6dof9musc", muscle_mass="physiological", mass_policy="added")
    for f in ("body_mass", "body_com", "body_inertia"):
        assert np.array_equal(np.asarray(getattr(m, f)), np.asarray(getattr(base, f)))
    doc = mx.io.parse_osim(MODELS / "leg6dof9musc.osim")
    expect = {mm.name: 1059.7 * mm.max_isometric_force / 0.61e6 * mm.optimal_fiber_length for mm in doc.muscles}
    np.testing.assert_allclose(np.asarray(m.muscle_mass), [expect[n] for n in m.muscle_names], rtol=1e-14)
    assert abs(m.total_mass() - base.total_mass() - sum(expect.values())) < 1e-12
    assert "added" in m.summary()


def _opensim_length_on_bodies(name):
    """ℓ (muscle → {body: m}) from OpenSim's current path points (wrap points left out), default pose."""
    om = osim.Model(str(MODELS / f"{name}.osim"))
    s = om.initSystem()
    om.realizePosition(s)
    out = {}
    for i in range(om.getMuscles().getSize()):
        mu = om.getMuscles().get(i)
        path = mu.getGeometryPath().getCurrentPath(s)
        pts = [path.get(k) for k in range(path.getSize())]
        pts = [p for p in pts if p.getConcreteClassName() != "PathWrapPoint"]
        x = [np.array([p.getLocationInGround(s).get(a) for a in range(3)]) for p in pts]
        b = [p.getParentFrame().findBaseFrame().getName() for p in pts]
        ell = {}
        for k in range(len(pts) - 1):
            ends = [e for e in (b[k], b[k + 1]) if e not in FIXED[name]]
            for e in ends:
                ell[e] = ell.get(e, 0.0) + np.linalg.norm(x[k + 1] - x[k]) / len(ends)
        out[mu.getName()] = ell
    return out


@pytest.mark.parametrize("name", ["arm26", "leg6dof9musc"])
def test_conserve_split_follows_the_documented_rule(name):
    ref_mass = _opensim_body_masses(name)
    ell = _opensim_length_on_bodies(name)
    m = _load(name, muscle_mass="physiological")
    doc = mx.io.parse_osim(MODELS / f"{name}.osim")
    taken = {b: 0.0 for b in ref_mass}
    for mm in doc.muscles:
        mj = float(physiological_mass(mm.max_isometric_force, mm.optimal_fiber_length))
        w = {b: v * ref_mass[b] for b, v in ell[mm.name].items()}
        for b, v in w.items():
            taken[b] += mj * v / sum(w.values())
    got = dict(zip(m.body_names, np.asarray(m.body_mass)))
    for b, M in ref_mass.items():
        assert abs(got[b] - (M - taken[b])) <= 1e-12 * M, b
    assert sum(taken.values()) > 0
    # COM unchanged, inertia scaled with the mass (positive definite as before)
    base = _load(name)
    np.testing.assert_array_equal(np.asarray(m.body_com), np.asarray(base.body_com))
    s = np.asarray(m.body_mass)[1:] / np.maximum(np.asarray(base.body_mass)[1:], 1e-300)
    np.testing.assert_allclose(np.asarray(m.body_inertia)[1:], s[:, None, None] * np.asarray(base.body_inertia)[1:],
                               rtol=1e-14, atol=0)


def test_over_massive_muscle_is_refused_naming_the_body():
    with pytest.raises(mx.ModelError, match=r"leg6dof9musc\.osim: body 'tibia_r'.*soleus_r.*mass_policy='added'"):
        mx.load_osim(MODELS / "leg6dof9musc.osim", muscle_mass={"soleus_r": 50.0})
    # the same masses on top of the bodies are accepted
    m = mx.load_osim(MODELS / "leg6dof9musc.osim", muscle_mass={"soleus_r": 50.0}, mass_policy="added")
    assert float(m.muscle_mass[m.index("muscle", "soleus_r")]) == 50.0


def test_policy_arguments_are_checked():
    with pytest.raises(mx.ModelError, match="mass_policy must be one of conserve, added"):
        mx.load_osim(MODELS / "Tug_of_War.osim", muscle_mass="physiological", mass_policy="moved")
    with pytest.raises(mx.ModelError, match="conserves by construction"):
        mx.load_osim(MODELS / "Tug_of_War.osim", fraction=0.3, mass_policy="added")
    assert MASS_POLICIES == ("conserve", "added")
    # fixed bodies give nothing: Tug_of_War's muscles run from ground to the block, which pays for both
    m = _load("Tug_of_War", muscle_mass="physiological")
    assert abs(float(m.body_mass[1]) - (20.0 - float(jnp.sum(m.mp_mass)))) < 1e-13


def test_static_weight_on_the_pelvis_is_conserved():
    """At rest in the default pose the pelvis' vertical generalized force is the model's weight:
    unchanged under "conserve", up by the muscles' weight under "added" (the issue's +93 N artefact)."""
    base = _load("leg6dof9musc")
    k = base.coordinate_names.index("pelvis_ty")
    z = jnp.zeros(base.nq)
    g = -float(base.gravity[1])
    f0 = float(mx.inverse_dynamics(base, base.q_default, z, z)[k])
    assert abs(f0 - base.total_mass() * g) < 1e-10 * f0
    for policy in ("conserve", "added"):
        m = _load("leg6dof9musc", muscle_mass="physiological", mass_policy=policy, mass_points=4)
        f = float(mx.inverse_dynamics(m, m.q_default, z, z)[k])
        extra = 0.0 if policy == "conserve" else float(jnp.sum(m.mp_mass)) * g
        assert abs(f - f0 - extra) < 1e-10 * f0, policy


def test_example_arm_conserves_and_shares_the_policy():
    massless = mx.models.arm(inertial=False)
    arm = mx.models.arm()
    assert abs(arm.total_mass() - massless.total_mass()) < 1e-13
    assert float(jnp.sum(arm.mp_mass)) > 0.5 and "mass moved" in arm.summary()
    added = mx.models.arm(mass_policy="added")
    np.testing.assert_array_equal(np.asarray(added.body_mass), np.asarray(massless.body_mass))
    np.testing.assert_allclose(np.asarray(added.muscle_mass), np.asarray(arm.muscle_mass), rtol=0, atol=0)
    # with the shoulder welded the deltoid lies on fixed bodies only: it cannot move, so it gets no mass
    welded = mx.models.arm(shoulder=False)
    assert float(welded.muscle_mass[welded.index("muscle", "deltoid_anterior")]) == 0.0
    assert abs(welded.total_mass() - massless.total_mass()) < 1e-13
    with pytest.raises(mx.ModelError, match=r"body '(humerus|forearm)'.*muscle"):
        mx.models.arm(muscle_mass_scale=20.0)
    np.testing.assert_allclose(body_shares(arm).sum(), float(jnp.sum(arm.mp_mass)), rtol=1e-14)
