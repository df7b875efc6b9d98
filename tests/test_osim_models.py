"""Loaded OpenSim models against OpenSim 4.6 itself, at random states within coordinate ranges.

Covers: coordinate names and order, body transforms, the mass matrix, inverse
dynamics (gravity included, every force disabled) and the path lengths and
moment arms of every loaded muscle that has no wrap object. The four models
contain CustomJoints with splines, a coupler (leg6dof9musc's patella,
eliminated here and set consistently in OpenSim), pin, slider and weld joints,
massless bodies and point masses. No coordinate of these models is locked.
OpenSim works in mobility space (all coordinates, dependent ones included);
we compare in our reduced coordinates through ``J = ∂q_all/∂q``:
``M_q = Jᵀ M_u J`` and ``τ_q = Jᵀ τ_u`` with ``u̇ = J q̈ + J̇ q̇``.
"""

import warnings
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import opensim as osim
import pytest

import musculax as mx
from musculax.io.osim import parse_osim
from musculax.kinematics import coordinates_all
from musculax.validation import coordinate_mobility_map
from conftest import unwrapped

MODELS = Path(__file__).parents[2] / "shared" / "models"
NAMES = ["arm26", "leg6dof9musc", "Tug_of_War", "double_pendulum"]
N_STATES = 20


def _mat(m, n, k):
    return np.array([[m.get(a, b) for b in range(k)] for a in range(n)])


@pytest.fixture(scope="module", params=NAMES)
def case(request):
    name = request.param
    path = str(MODELS / f"{name}.osim")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", mx.io.OsimWarning)
        model = mx.load_osim(path)
    doc = parse_osim(path)
    wrapped = {m.name for m in doc.muscles if m.wraps}

    om = osim.Model(path)
    fs = om.getForceSet()
    for i in range(fs.getSize()):  # ID and M with no applied forces at all
        fs.get(i).set_appliesForce(False)
    s = om.initSystem()
    cs = om.getCoordinateSet()
    nu = s.getNU()
    allc = list(model.all_coordinate_names)
    # coordinate -> mobility, by setting one speed at a time (OPENSIM-ORACLE.md); exactly one each
    P = coordinate_mobility_map(om, s, allc)

    rng = np.random.default_rng(sum(map(ord, name)))
    lo = np.maximum(np.asarray(model.q_lower), -np.pi)
    hi = np.minimum(np.asarray(model.q_upper), np.pi)
    q = rng.uniform(lo, hi, (N_STATES, model.nq))
    qd = rng.normal(size=(N_STATES, model.nq)) * 2.0
    qdd = rng.normal(size=(N_STATES, model.nq)) * 5.0

    # ours, batched over states: one compile per function and model
    Q, QD, QDD = map(jnp.asarray, (q, qd, qdd))
    ours = {}
    ours["qa"], ours["Ja"], ours["qda"], ours["qdda"] = map(
        np.asarray, jax.jit(jax.vmap(lambda a, b: coordinates_all(model, a, b)))(Q, QD))
    ours["R"], ours["p"] = map(np.asarray, jax.jit(lambda a: mx.body_transforms(model, a))(Q))
    ours["M"] = np.asarray(jax.jit(lambda a: mx.mass_matrix(model, a))(Q))
    ours["tau"] = np.asarray(jax.jit(lambda a, b, c: mx.inverse_dynamics(model, a, b, c))(Q, QD, QDD))
    if model.n_muscles:
        # only the muscles without wrap objects are compared here (the wrapped ones, whose exact-mode
        # paths take minutes to compile, in test_wrapping_muscles.py): their rows do not see the wraps
        plain = unwrapped(model)
        ours["L"] = np.asarray(jax.jit(lambda a: mx.muscle_lengths(plain, a))(Q))
        ours["r"] = np.asarray(jax.jit(lambda a: mx.moment_arms(plain, a))(Q))

    # OpenSim at the same states
    muscles = [k for k, n in enumerate(model.muscle_names) if n not in wrapped]
    ref = {"R": [], "p": [], "M": [], "tau": [], "L": [], "r": []}
    ids = osim.InverseDynamicsSolver(om)
    oms = om.getMuscles()
    for n in range(N_STATES):
        for j, c in enumerate(allc):  # dependent coordinates from our coupler: consistent by construction
            cs.get(c).setValue(s, float(ours["qa"][n, j]), False)
            cs.get(c).setSpeedValue(s, float(ours["qda"][n, j]))
        om.realizeVelocity(s)
        Rs, ps = [], []
        for b in model.body_names[1:]:
            X = om.getBodySet().get(b).getTransformInGround(s)
            Rs.append(_mat(X.R(), 3, 3))
            ps.append([X.p().get(i) for i in range(3)])
        ref["R"].append(Rs)
        ref["p"].append(ps)
        Mo = osim.Matrix()
        om.getMatterSubsystem().calcM(s, Mo)
        J = P @ ours["Ja"][n]
        ref["M"].append(J.T @ _mat(Mo, nu, nu) @ J)
        udot = P @ (ours["Ja"][n] @ qdd[n] + ours["qdda"][n])
        tv = ids.solve(s, osim.Vector(list(map(float, udot))))
        ref["tau"].append(J.T @ np.array([tv.get(i) for i in range(nu)]))
        ref["L"].append([oms.get(model.muscle_names[k]).getLength(s) for k in muscles])
        ref["r"].append([[oms.get(model.muscle_names[k]).computeMomentArm(s, cs.get(c)) for c in model.coordinate_names]
                         for k in muscles])
    ref = {k: np.array(v) for k, v in ref.items()}
    return dict(name=name, model=model, om=om, ours=ours, ref=ref, muscles=muscles, wrapped=wrapped, doc=doc)


def test_coordinate_names_follow_opensim(case):
    model, om = case["model"], case["om"]
    cs = om.getCoordinateSet()
    dependent = {c.dependent for c in case["doc"].couplers}
    expected = [cs.get(i).getName() for i in range(cs.getSize()) if cs.get(i).getName() not in dependent]
    assert list(model.coordinate_names) == expected
    assert set(model.body_names[1:]) == {om.getBodySet().get(i).getName() for i in range(om.getBodySet().getSize())}


def test_body_transforms(case):
    R, p, ref = case["ours"]["R"][:, 1:], case["ours"]["p"][:, 1:], case["ref"]
    assert np.max(np.abs(R - ref["R"])) < 1e-10
    assert np.max(np.abs(p - ref["p"])) < 1e-10


def test_mass_matrix(case):
    M, Mref = case["ours"]["M"], case["ref"]["M"]
    for a, b in zip(M, Mref):
        assert np.max(np.abs(a - b)) <= 1e-9 * np.max(np.abs(b))


def test_inverse_dynamics_without_muscle_forces(case):
    tau, ref = case["ours"]["tau"], case["ref"]["tau"]
    for a, b in zip(tau, ref):
        assert np.max(np.abs(a - b)) <= 1e-8 * np.max(np.abs(b))


def test_path_lengths_and_moment_arms(case):
    model, k = case["model"], case["muscles"]
    # every muscle without a wrap object is compared (leg6dof9musc: all nine, with conditional and moving points)
    expected = {"arm26": 1, "leg6dof9musc": 9, "Tug_of_War": 2, "double_pendulum": 0}[case["name"]]
    assert len(k) >= expected
    if not k:
        assert model.n_muscles == 0
        return
    L, r = case["ours"]["L"][:, k], case["ours"]["r"][:, k]
    assert np.max(np.abs(L - case["ref"]["L"])) < 1e-9
    assert np.max(np.abs(r - case["ref"]["r"])) < 1e-9
    assert np.max(np.abs(case["ref"]["r"])) > 1e-3  # the comparison is not vacuous
