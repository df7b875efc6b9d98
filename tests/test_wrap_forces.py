"""How a wrapped muscle's tension acts: ``wrap_forces`` "virtual_work" (τ = −(∂L/∂q)ᵀ T) or "opensim".

OpenSim's GeometryPath applies the tension along the straight pieces of its current path, each
tangent point held fixed on its wrap body (``addInEquivalentForces``); its ``computeMomentArm`` is
the generalized force of a unit tension applied that way. musculax's "opensim" option builds the same
pieces (:class:`musculax.wrapping.muscle_path.ForceLines`) and differentiates their length with the
pieces held fixed.

Oracles: OpenSim 4.6's ``computeMomentArm`` and ``getLengtheningSpeed`` on arm26 (cylinders,
an ellipsoid, and TRIlong's three wraps); the envelope theorem on exact shortest paths (for a
geodesic the two options are the same Jacobian); the reverse route against the forward one.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import musculax as mx
from musculax.kinematics import kinematics_position
from musculax.paths import path_lengths
from conftest import rel_err

ARM26 = Path(__file__).resolve().parents[1] / ".." / "shared" / "models" / "arm26.osim"


def _wrap_arm(kind, method, via, forces):
    import dataclasses

    return dataclasses.replace(mx.models.wrap_arm(kind, method=method, via=via), wrap_forces=forces)


def _jacobians(model, q, route):
    f = jax.jit(jax.vmap(lambda qq: path_lengths(model, kinematics_position(model, qq), route=route)))
    return [np.asarray(x) for x in f(q)]


def _arm_states(n, seed):
    # elbow 1.3–2.0 rad: the triceps lies over the surface (asserted below)
    rng = np.random.default_rng(seed)
    return jnp.asarray(np.stack([rng.uniform(-0.4, 0.4, n), rng.uniform(-0.3, 0.3, n), rng.uniform(1.3, 2.0, n)], 1))


@pytest.mark.parametrize("kind, via", [("cylinder", True), ("sphere", False)])
def test_geodesic_paths_give_one_jacobian_both_ways_and_both_routes(kind, via):
    """On an exact shortest path the tension's pressure on the surface balances the two end tensions
    at the tangent points, so the force lines are the length's derivative (envelope theorem): the two
    options agree to rounding. Both routes (forward: tangents; reverse: one vjp) give the same numbers."""
    q = _arm_states(6, seed=3)
    vw = _wrap_arm(kind, "geodesic", via, "virtual_work")
    os_ = _wrap_arm(kind, "geodesic", via, "opensim")
    L0, J0 = _jacobians(vw, q, "forward")
    L1, J1 = _jacobians(os_, q, "forward")
    L2, J2 = _jacobians(os_, q, "reverse")
    plain = np.asarray(mx.muscle_lengths(mx.models.wrap_arm(kind, via=via, wrap=False), q))
    assert np.all(L0[:, 0] > plain[:, 0] + 1e-4)      # every state wraps
    # the option changes J only: the lengths agree to rounding (with virtual work the length is the primal of
    # J_Lq's pushforward, another compiled program than OpenSim's lines take, which may round 1 ulp apart)
    np.testing.assert_allclose(L0, L1, rtol=1e-15, atol=0)
    assert np.max(np.abs(J1[:, 0])) > 1e-2
    assert rel_err(J1, J0) < 1e-10
    assert rel_err(J2, J1) < 1e-12


def test_opensim_cylinder_construction_is_not_a_shortest_path():
    """OpenSim's own cylinder path (method "opensim") is not the exact shortest one: its force lines
    differ from its length's derivative, so the option matters (arm26: up to 1.2e-4 m)."""
    q = _arm_states(6, seed=4)
    _, J0 = _jacobians(_wrap_arm("cylinder", "opensim", False, "virtual_work"), q, "forward")
    _, J1 = _jacobians(_wrap_arm("cylinder", "opensim", False, "opensim"), q, "forward")
    _, J2 = _jacobians(_wrap_arm("cylinder", "opensim", False, "opensim"), q, "reverse")
    assert np.max(np.abs(J1 - J0)) > 1e-6
    assert rel_err(J2, J1) < 1e-12
    np.testing.assert_array_equal(J0[:, 1], J1[:, 1])  # the straight biceps is untouched


@pytest.fixture(scope="module")
def arm26():
    import opensim as osim

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", mx.io.OsimWarning)
        model = mx.load_osim(ARM26)               # wrap_forces="opensim" by default for .osim files
    assert model.wrap_forces == "opensim"
    om = osim.Model(str(ARM26))
    s = om.initSystem()
    cs, oms = om.getCoordinateSet(), om.getMuscles()
    rng = np.random.default_rng(7)
    q = rng.uniform(np.asarray(model.q_lower), np.asarray(model.q_upper), (40, model.nq))
    qd = rng.normal(size=q.shape)
    names, coords = model.muscle_names, model.coordinate_names
    r, Ld, n_active = [], [], []
    for qq, vv in zip(q, qd):
        for j, c in enumerate(coords):
            cs.get(c).setValue(s, float(qq[j]), False)
            cs.get(c).setSpeedValue(s, float(vv[j]))
        om.realizeVelocity(s)
        Ld.append([oms.get(m).getLengtheningSpeed(s) for m in names])
        r.append([[oms.get(m).computeMomentArm(s, cs.get(c)) for c in coords] for m in names])
        cp = [oms.get(m).getGeometryPath().getCurrentPath(s) for m in names]
        n_active.append([sum(osim.PathWrapPoint.safeDownCast(p.get(j)) is not None for j in range(p.getSize())) // 2
                         for p in cp])
    # the pipeline's position and velocity stages (what a simulation uses): J_Lq and L̇
    d = jax.jit(jax.vmap(lambda a, b: mx.forward(model, a, b, lengths=True)))(jnp.asarray(q), jnp.asarray(qd))
    return dict(model=model, q=q, qd=qd, r=np.array(r), Ld=np.array(Ld), n_active=np.array(n_active),
                ours=-np.asarray(d.length_jac), ours_Ld=np.asarray(d.lengthening))


def test_arm26_moment_arms_are_opensims(arm26):
    model, r, ro, n = arm26["model"], arm26["ours"], arm26["r"], arm26["n_active"]
    k = {m: model.muscle_names.index(m) for m in model.muscle_names}
    assert np.max(np.abs(ro)) > 1e-2
    # one cylinder each (OpenSim's construction, reproduced to rounding; measured 4e-16 m)
    for m in ("TRIlat", "TRImed", "BRA"):
        assert np.max(np.abs(r[:, k[m]] - ro[:, k[m]])) < 1e-12, m
        assert 0 < np.sum(n[:, k[m]]) < len(n) or m == "BRA"
    # BIClong over the ellipsoid: its tangent points are OpenSim's tolerance-stopped iteration's, reproduced
    # to that tolerance (tests/test_wrapping_ellipsoid.py); measured max 2.9e-6 m over these states, most
    # below 1e-7 (the virtual-work moment arm is up to 2.6e-4 m off OpenSim's)
    d = np.abs(r[:, k["BIClong"]] - ro[:, k["BIClong"]])
    assert np.max(d) < 1e-5 and np.median(d) < 1e-7
    # TRIlong: to rounding where at most one of its three wraps is active; where two or more are,
    # OpenSim reads stale ground locations of the tangent points for the force directions (as for
    # its length, tests/test_wrapping_muscles.py), reproduced here; the rest is the length's own
    # agreement (2.5e-6 m); measured 8.7e-7 m
    t = k["TRIlong"]
    one = n[:, t] <= 1
    assert one.sum() >= 5 and (~one).sum() >= 5
    assert np.max(np.abs(r[one, t] - ro[one, t])) < 1e-12
    assert np.max(np.abs(r[~one, t] - ro[~one, t])) < 5e-6


def test_arm26_lengthening_speed_is_opensims(arm26):
    """The pipeline's L̇ is OpenSim's lengthening speed. For one active wrap that is J_Lq q̇ (−r q̇); with
    two or more (TRIlong), OpenSim sums the relative velocity along *every* pair of consecutive points at
    the stale directions, arcs and same-body pairs included, which is not its moment arms times q̇: the
    model then carries that Jacobian too (``Data.lengthening_jac``)."""
    model, r, Ld, n, ours = arm26["model"], arm26["ours"], arm26["Ld"], arm26["n_active"], arm26["ours_Ld"]
    k = {m: model.muscle_names.index(m) for m in model.muscle_names}
    assert np.max(np.abs(Ld)) > 1e-2
    for m in ("TRIlat", "TRImed", "BRA"):
        assert np.max(np.abs(ours[:, k[m]] - Ld[:, k[m]])) < 1e-12, m
    # the ellipsoid's tangent points (see the moment arms), times |q̇| ≲ 3 rad/s
    assert np.max(np.abs(ours[:, k["BIClong"]] - Ld[:, k["BIClong"]])) < 3e-5
    t = k["TRIlong"]
    one = n[:, t] <= 1
    assert np.max(np.abs(ours[one, t] - Ld[one, t])) < 1e-12
    rq = -np.einsum("sq,sq->s", r[:, t], arm26["qd"])
    print(f"TRIlong, two or more wraps: L̇ − OpenSim's {np.max(np.abs(ours[~one, t] - Ld[~one, t])):.1e} m/s; "
          f"−r q̇ − OpenSim's {np.max(np.abs(rq[~one] - Ld[~one, t])):.1e} m/s")
    assert np.max(np.abs(rq[~one] - Ld[~one, t])) > 1e-4     # the two differ there, so this checks something
    assert np.max(np.abs(ours[~one, t] - Ld[~one, t])) < 3e-5


def test_unknown_wrap_forces_is_refused():
    with pytest.raises(mx.ModelError, match="wrap_forces"):
        mx.load_osim(ARM26, warn=False, wrap_forces="pressure")
