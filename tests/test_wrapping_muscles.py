"""Type III muscles in the model: exact and learned modes (METHOD §5.3; issue 5 items 4–7)."""

from __future__ import annotations

import dataclasses
import warnings
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import musculax as mx
from musculax import paths
from musculax.dynamics import dynamics_terms
from conftest import lagrangian_terms, rel_err, unwrapped


def _arm(kind="cylinder", method="geodesic", via=False, wrap=True, radius=None, mass=0.3):
    """The Type III bench (models/wrap_arm.py): ground (A) → surface on the humerus (B) → ulna (C)."""
    return mx.models.wrap_arm(kind, method=method, via=via, wrap=wrap, radius=radius, muscle_mass=mass)


def _states(n, seed):
    # elbow 1.3–2.0 rad: the path lies over the surface (checked in each test)
    rng = np.random.default_rng(seed)
    q = np.stack([rng.uniform(-0.4, 0.4, n), rng.uniform(-0.3, 0.3, n), rng.uniform(1.3, 2.0, n)], 1)
    return jnp.asarray(q), jnp.asarray(rng.normal(size=(n, 3)))


def _kinematics(model):
    """Ours (x, J_kq, J̇_kq q̇) and the oracle: autodiff of the composed position function of q."""
    x_of = lambda a: paths.mass_point_x(model, mx.forward_kinematics(model, a))  # noqa: E731

    def ours(a, b):
        mp = paths.mass_points(model, mx.forward_kinematics(model, a, b))
        return mp.x, mp.jac, mp.bias

    def oracle(a, b):
        acc = jax.jvp(lambda y: jax.jvp(x_of, (y,), (b,))[1], (a,), (b,))[1]
        return x_of(a), jax.jacfwd(x_of)(a), acc

    return jax.jit(jax.vmap(ours)), jax.jit(jax.vmap(oracle))


def _assert_wraps(model, q, muscle=0):
    L = np.asarray(mx.muscle_lengths(model, q))
    plain = mx.muscle_lengths(unwrapped(model), q)
    assert np.all(L[:, muscle] > np.asarray(plain)[:, muscle] + 1e-4), "the states must wrap (not a vacuous test)"
    np.testing.assert_array_equal(np.delete(L, muscle, 1), np.delete(np.asarray(plain), muscle, 1))


# (the ellipsoid goes through the same chain; its arm26 lengths and moment arms are checked below,
# its own derivatives in test_wrapping_ellipsoid.py; its mass-point compile alone takes ~90 s)
@pytest.mark.parametrize("kind, method, via", [("cylinder", "opensim", True), ("sphere", "geodesic", False)])
def test_exact_mode_jacobians_match_autodiff(kind, method, via):
    model = _arm(kind, method, via)
    q, qd = _states(5, seed=1)
    _assert_wraps(model, q)
    ours, oracle = _kinematics(model)
    x, J, b = ours(q, qd)
    xo, Jo, bo = oracle(q, qd)
    # the same function differentiated two ways (chain through J_Y vs autodiff in q): rounding only
    assert rel_err(x, xo) < 1e-14
    assert rel_err(J, Jo) < 1e-10
    assert rel_err(b, bo) < 1e-10


def test_learned_mode_jacobians_match_autodiff_and_ablations_do_not():
    model = mx.set_wrap_mode(_arm(), "learned")
    assert model.wrap_groups == ((("cylinder",), ("all",), "learned", (0,)),)
    q, qd = _states(8, seed=2)
    _assert_wraps(model, q)
    xo, Jo, bo = _kinematics(model)[1](q, qd)
    x, J, b = _kinematics(model)[0](q, qd)
    assert rel_err(x, xo) < 1e-14
    assert rel_err(J, Jo) < 1e-10
    assert rel_err(b, bo) < 1e-10
    # METHOD §5.3 points 1 and 2: the supplement's eq. 24 and omitting the network's curvature are
    # both measurably wrong on the wrapping muscle (and would fail the check above)
    for abl in (("eq24",), ("curvature",)):
        _, _, ba = _kinematics(dataclasses.replace(model, wrap_ablation=abl))[0](q, qd)
        assert rel_err(ba[:, 0], bo[:, 0]) > 1e-3, abl


def test_lagrangian_oracle_with_wrapping_muscle():
    # learned mode (the exact mode's J and J̇ q̇ are checked against autodiff above, and the
    # dynamics assembles both the same way)
    model = mx.set_wrap_mode(_arm(), "learned")
    q, qd = _states(4, seed=3)
    _assert_wraps(model, q)
    M, f = jax.jit(jax.vmap(lambda a, b: dynamics_terms(model, a, b)))(q, qd)
    Ml, fl = jax.jit(jax.vmap(lambda a, b: lagrangian_terms(model, a, b)))(q, qd)
    assert rel_err(M, Ml) < 1e-10
    assert rel_err(f, fl) < 1e-10
    # the muscle's mass is really in M: a massless triceps changes it
    M0 = mx.mass_matrix(_arm(mass=0.0), q)
    assert rel_err(M0, M) > 1e-3


def test_learned_mode_conserves_energy():
    model = mx.set_wrap_mode(_arm(), "learned")
    tr = mx.simulate(model, mx.State(jnp.array([0.3, 0.2, 1.2]), jnp.zeros(3)), dt=1e-3, n_steps=2000)
    E = np.asarray(mx.total_energy(model, tr.q, tr.qd))
    KE = np.asarray(mx.kinetic_energy(model, tr.q, tr.qd))
    L = np.asarray(mx.muscle_lengths(model, tr.q[::20]))[:, 0]
    L0 = np.asarray(mx.muscle_lengths(_arm(wrap=False), tr.q[::20]))[:, 0]
    wrapped = L > L0 + 1e-9
    assert 0.05 < wrapped.mean() < 0.95  # the swing goes in and out of the wrap (measured 14 % wrapped)
    drift = np.max(np.abs(E - E[0])) / KE.max()
    # RK4 at dt = 1e-3 on a smooth system: O(dt⁴) per unit time; measured 5e-9 (the network's
    # steep but smooth wrap onset dominates), far below the exact mode's 3e-3 steps at the onset
    assert drift < 1e-7, drift


def test_out_of_range_inputs_warn_once_and_fall_back():
    # a 1 mm cylinder with end points ~0.3 m away: r/max|x| < 0.01, no scaled copy lies in the box
    thin = _arm(radius=0.001)
    q, _ = _states(3, seed=4)
    mx.reset_wrap_warnings()
    learned = mx.set_wrap_mode(thin, "learned")
    with pytest.warns(mx.WrapRangeWarning, match="tri.*radius|tri.*r/max") as rec:
        x_l = mx.mass_point_positions(learned, q)
        jax.block_until_ready(x_l)
    assert len([w for w in rec if issubclass(w.category, mx.WrapRangeWarning)]) == 1
    with warnings.catch_warnings():
        warnings.simplefilter("error", mx.WrapRangeWarning)  # once per muscle: no second warning
        jax.block_until_ready(mx.mass_point_positions(learned, q + 0.01))
    mx.reset_wrap_warnings()
    fb = mx.set_wrap_mode(thin, "learned", out_of_range="fallback")
    with pytest.warns(mx.WrapRangeWarning, match="exact wrapping library is used"):
        x_f = np.asarray(mx.mass_point_positions(fb, q))
    np.testing.assert_array_equal(x_f, np.asarray(mx.mass_point_positions(thin, q)))
    quiet = mx.set_wrap_mode(thin, "learned", out_of_range="ignore")
    mx.reset_wrap_warnings()
    with warnings.catch_warnings():
        warnings.simplefilter("error", mx.WrapRangeWarning)
        jax.block_until_ready(mx.mass_point_positions(quiet, q))
    # inside the box (the default 2 cm cylinder): no warning
    with warnings.catch_warnings():
        warnings.simplefilter("error", mx.WrapRangeWarning)
        jax.block_until_ready(mx.mass_point_positions(mx.set_wrap_mode(_arm(), "learned"), q))


def test_set_wrap_mode_refuses_what_the_networks_cannot_do():
    with pytest.raises(mx.ModelError, match="'tri'.*origin and insertion only"):
        mx.set_wrap_mode(_arm(via=True), "learned")
    # the ellipsoid has a shipped network now; a muscle with two wraps has none
    assert mx.set_wrap_mode(_arm("ellipsoid"), "learned").wrap_groups[0][:3] == (("ellipsoid",), ("all",), "learned")
    two = mx.ModelBuilder()
    two.add_body(mx.Body("a", 1.0, (0, 0, 0), (0.01, 0.01, 0.01, 0, 0, 0)))
    two.add_joint(mx.Joint("j", "revolute", "ground", "a", coordinates=[mx.Coordinate("q")]))
    two.add_muscle(mx.Muscle("m2", [("ground", (0, 0.1, 0)), ("a", (0, -0.1, 0))],
                             wraps=[mx.WrapSurface("cylinder", "a", 0.01), mx.WrapSurface("sphere", "a", 0.02)]))
    with pytest.raises(mx.ModelError, match="'m2'.*one wrap per muscle, this one has 2"):
        mx.set_wrap_mode(two.build(), "learned")
    with pytest.raises(mx.ModelError, match="unknown muscle 'nope'"):
        mx.set_wrap_mode(_arm(), "learned", muscles=["nope"])
    with pytest.raises(mx.ModelError, match="'bic' has no wrapping surface"):
        mx.set_wrap_mode(_arm(), "learned", muscles=["bic"])
    with pytest.raises(mx.ModelError, match="unknown wrap mode"):
        mx.set_wrap_mode(_arm(), "magic")
    b = mx.ModelBuilder()
    b.add_body(mx.Body("a", 1.0, (0, 0, 0), (0.01, 0.01, 0.01, 0, 0, 0)))
    b.add_joint(mx.Joint("j", "revolute", "ground", "a", coordinates=[mx.Coordinate("q")]))
    b.add_muscle(mx.Muscle("m", [("ground", (0, 0.1, 0)), ("a", (0, -0.1, 0))], mass=0.1, mass_points=6,
                           wraps=[mx.WrapSurface("cylinder", "a", 0.01)]))
    with pytest.raises(mx.ModelError, match="K = 10.*this muscle has 6"):
        mx.set_wrap_mode(b.build(), "learned")
    # bad surfaces are refused at build time, naming the muscle
    for surf, msg in [(mx.WrapSurface("cylinder", "nobody", 0.01), "unknown body 'nobody'"),
                      (mx.WrapSurface("cylinder", "a", -0.01), "radius must be positive"),
                      (mx.WrapSurface("ellipsoid", "a", dimensions=(0.1, 0.0, 0.1)), "3 positive semi-axes"),
                      (mx.WrapSurface("torus", "a", 0.01), "unknown surface kind 'torus'"),
                      (mx.WrapSurface("cylinder", "a", 0.01, quadrant="+z"), "invalid quadrant")]:
        b.muscles[-1] = dataclasses.replace(b.muscles[-1], wraps=[surf])
        with pytest.raises(mx.ModelError, match=f"muscle 'm'.*{msg}"):
            b.build()


# ------------------------------------------------------------------ OpenSim 4.6
ARM26 = Path(__file__).parents[2] / "shared" / "models" / "arm26.osim"


@pytest.fixture(scope="module")
def arm26():
    import opensim as osim

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", mx.io.OsimWarning)
        # moment arms as the exact derivative of the length (OpenSim's own: tests/test_wrap_forces.py)
        model = mx.load_osim(ARM26, wrap_forces="virtual_work")
    om = osim.Model(str(ARM26))
    s = om.initSystem()
    cs, oms = om.getCoordinateSet(), om.getMuscles()
    rng = np.random.default_rng(26)
    q = rng.uniform(np.asarray(model.q_lower), np.asarray(model.q_upper), (50, model.nq))
    names = model.muscle_names

    def lengths(qq):
        for j, c in enumerate(model.coordinate_names):
            cs.get(c).setValue(s, float(qq[j]), False)
        om.realizePosition(s)
        return [oms.get(m).getLength(s) for m in names]

    L = np.array([lengths(qq) for qq in q])
    # OpenSim's own moment arms, and the central difference of OpenSim's own length (h = 1e-6 rad:
    # truncation ~h²·L''' ≈ 1e-14, rounding ~1e-16·L/h ≈ 3e-11 m)
    h = 1e-6
    fd = np.stack([-(np.array([lengths(qq + h * e) for qq in q]) - np.array([lengths(qq - h * e) for qq in q])) / (2 * h)
                   for e in np.eye(model.nq)], -1)
    r = []
    for qq in q:
        lengths(qq)
        r.append([[oms.get(m).computeMomentArm(s, cs.get(c)) for c in model.coordinate_names] for m in names])
    # how many wraps of each muscle OpenSim has active in each state (tangent-point pairs in its path)
    n_active = []
    for qq in q:
        lengths(qq)
        n_active.append([sum(osim.PathWrapPoint.safeDownCast(cp.get(j)) is not None for j in range(cp.getSize())) // 2
                         for cp in (oms.get(m).getGeometryPath().getCurrentPath(s) for m in names)])
    Q = jnp.asarray(q)
    L, r = mx.lengths_and_moment_arms(model, Q)     # one compile of the paths for both
    ours = dict(L=np.asarray(L), r=np.asarray(r))
    return dict(model=model, q=q, L=L, fd=fd, r=np.array(r), ours=ours, n_active=np.array(n_active))


@pytest.mark.parametrize("muscle, kind", [("TRIlat", "cylinder"), ("TRImed", "cylinder"), ("BRA", "cylinder"),
                                          ("BIClong", "ellipsoid")])
def test_arm26_wrapped_lengths_and_moment_arms_match_opensim(arm26, muscle, kind):
    model = arm26["model"]
    k = model.muscle_names.index(muscle)
    assert any(kd == (kind,) and k in ix for kd, _, _, ix in model.wrap_groups)
    L, Lo = arm26["ours"]["L"][:, k], arm26["L"][:, k]
    r, fd, ro = arm26["ours"]["r"][:, k], arm26["fd"][:, k], arm26["r"][:, k]
    # the states are not vacuous: the wrap is active in some and not in others
    plain = unwrapped(model)
    wrapped = L > np.asarray(mx.muscle_lengths(plain, jnp.asarray(arm26["q"])))[:, k] + 1e-9
    assert 0 < wrapped.sum() < len(L) or kind == "ellipsoid"
    if kind == "cylinder":
        # OpenSim's own construction ("opensim" method), reproduced to rounding
        assert np.max(np.abs(L - Lo) / Lo) < 1e-12
        # our moment arms are the exact derivative of that length; OpenSim's computeMomentArm is not
        # (its force directions at the tangent points do not differentiate its approximate cylinder
        # path): up to 1.2e-4 m off its own length's derivative
        assert np.max(np.abs(r - fd)) < 1e-8
        assert np.max(np.abs(ro - fd)) < 3e-4
    else:
        # OpenSim's WrapEllipsoid reimplemented, including its iteration tolerances and its
        # ⌊chord / 1 mm⌋-segment polyline arc (tests/test_wrapping_ellipsoid.py); the bound is 1 mm
        assert np.max(np.abs(L - Lo)) < 1e-4
        # moment arms against the central difference of OpenSim's length: measured max 5.8e-6 m; that
        # length is only piecewise smooth (tolerance-stopped iterations, segment count), so its
        # difference quotient is noisy where a piece ends within ±h. OpenSim's computeMomentArm is
        # up to 8e-3 m off the same difference quotient.
        assert np.max(np.abs(r - fd)) < 5e-5
        assert np.median(np.abs(r - fd)) < 1e-7
    assert np.max(np.abs(fd)) > 5e-3


def test_arm26_triceps_long_head_with_three_wraps(arm26):
    """TRIlong wraps over a cylinder, an ellipsoid and a second cylinder (OpenSim iterates them).

    Where OpenSim has at most one of them active our path is OpenSim's to rounding (measured 6e-16
    relative; the cylinders' several-wraps slide, test_wrapping_geometry). Where two are active at
    once, OpenSim 4.6 sums its straight pieces to the tangent points' cached locations (from the first
    pass that had them) and its arcs from the last pass; the "opensim" method reproduces that
    (wrapped_geometry). Measured there: max 2.5e-6 m, median 2e-7 relative, the ellipsoid's own error
    (tolerance-stopped iterations, test_wrapping_ellipsoid). With the converged path's own length
    instead the difference was 0–4.7 mm.
    """
    model = arm26["model"]
    k = model.muscle_names.index("TRIlong")
    assert any(kd == ("cylinder", "ellipsoid", "cylinder") and k in ix for kd, _, _, ix in model.wrap_groups)
    L, Lo, n = arm26["ours"]["L"][:, k], arm26["L"][:, k], arm26["n_active"][:, k]
    one, two = n <= 1, n >= 2
    assert one.sum() >= 10 and two.sum() >= 3 and np.any(n == 1)
    rel = np.abs(L - Lo) / Lo
    print(f"TRIlong: ≤1 active wrap {one.sum()} states, max rel {rel[one].max():.1e}; two or more {two.sum()}, "
          f"median rel {np.median(rel[two]):.1e}, max {np.max(np.abs(L[two] - Lo[two])) * 1e3:.4f} mm")
    assert rel[one].max() < 1e-12
    assert np.median(rel[two]) < 1e-6 and np.max(np.abs(L[two] - Lo[two])) < 1e-5
    # where the lengths agree, so do the moment arms with the central difference of OpenSim's length:
    # measured median 6e-11 m, max 5.4e-5 m (the ellipsoid's length is only piecewise smooth, see
    # test_arm26_wrapped_lengths_and_moment_arms_match_opensim)
    agree = rel < 1e-6
    dr = np.abs(arm26["ours"]["r"][agree, k] - arm26["fd"][agree, k]).max(-1)
    assert np.median(dr) < 1e-6 and np.max(dr) < 1e-4
    # the moment arms are still the exact derivative of our length (central difference of it)
    r = arm26["ours"]["r"][:, k]
    h = 1e-6
    Q = jnp.asarray(arm26["q"])   # same batch shape as the fixture's call: no new compile
    L_at = lambda x: np.asarray(mx.lengths_and_moment_arms(model, x)[0])[:, k]   # noqa: E731
    fd = np.stack([-(L_at(Q + h * e) - L_at(Q - h * e)) / (2 * h) for e in np.eye(model.nq)], -1)
    print(f"TRIlong moment arms vs central difference of our length: max {np.max(np.abs(r - fd)):.1e} m")
    assert np.max(np.abs(r - fd)) < 1e-7
