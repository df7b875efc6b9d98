"""Wrapping library vs OpenSim 4.6 (WrapCylinder, WrapSphere) and its own invariants (METHOD §5.3)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import opensim as osim

import musculax  # noqa: F401  (float64)
from musculax.wrapping import cylinder_path, generate_samples, mass_points, midpoint_fractions, point_at, sphere_path


R = 0.1
N = 3000


def _build(kind, r, quadrant, second_wrap=False):
    """Origin on body A, insertion on body B (free joints from ground); wrap surface on ground at identity.

    Setting A's and B's translations then puts the path's end points exactly at the
    sample positions in the wrap frame. ``second_wrap``: the path also holds a PathWrap over an
    inactive cylinder, which switches OpenSim's cylinder to its several-wraps construction.
    """
    m = osim.Model()
    g = m.getGround()
    w = osim.WrapCylinder() if kind == "cylinder" else osim.WrapSphere()
    w.set_radius(r)
    if kind == "cylinder":
        w.set_length(1e3)   # OpenSim's finite-length rule out of the way
    w.setName("surf")
    w.set_quadrant(quadrant)
    g.addWrapObject(w)
    if second_wrap:
        d = osim.WrapCylinder()
        d.set_radius(0.001)
        d.setName("inactive")
        d.set_active(False)
        g.addWrapObject(d)
    bodies = []
    for n in ("A", "B"):
        b = osim.Body(n, 1.0, osim.Vec3(0), osim.Inertia(1.0))
        m.addBody(b)
        m.addJoint(osim.FreeJoint("j" + n, g, b))
        bodies.append(b)
    ps = osim.PathSpring("ps", 1.0, 1.0, 0.0)
    gp = ps.updGeometryPath()
    gp.appendNewPathPoint("o", bodies[0], osim.Vec3(0))
    gp.appendNewPathPoint("i", bodies[1], osim.Vec3(0))
    gp.addPathWrap(w)
    if second_wrap:
        gp.addPathWrap(d)
    m.addForce(ps)
    s = m.initSystem()
    return m, s, ps


class Oracle:
    def __init__(self, kind, quadrant, second_wrap=False):
        self.m, self.s, self.ps = _build(kind, R, quadrant, second_wrap)
        self.cs = [self.m.getCoordinateSet().get(k) for k in (3, 4, 5, 9, 10, 11)]  # translations of A, B

    def set(self, o, i):
        for c, v in zip(self.cs, np.concatenate([o, i])):
            c.setValue(self.s, float(v), False)
        self.m.realizePosition(self.s)

    def lengths(self, O, I):
        out = np.empty(len(O))
        for k, (o, i) in enumerate(zip(O, I)):
            self.set(o, i)
            out[k] = self.ps.getGeometryPath().getLength(self.s)
        return out

    def wrap_points(self, o, i):
        self.set(o, i)
        cp = self.ps.getGeometryPath().getCurrentPath(self.s)
        for k in range(cp.getSize()):
            pw = osim.PathWrapPoint.safeDownCast(cp.get(k))
            if pw is not None and pw.getWrapPath(self.s).getSize():
                wp = pw.getWrapPath(self.s)
                return np.array([wp.get(j).to_numpy() for j in range(wp.getSize())]), pw.getWrapLength(self.s)
        return None, 0.0


def _samples(kind, seed):
    rng = np.random.default_rng(seed)
    scale = 1.0 if kind == "cylinder" else 0.4   # sphere: more crossings per sample
    return rng.uniform(-1, 1, (N, 3)) * scale, rng.uniform(-1, 1, (N, 3)) * scale


def _batch(kind, quadrant="all", method="geodesic"):
    if kind == "cylinder":
        f = lambda o, i: cylinder_path(o, i, R, quadrant=quadrant, method=method)  # noqa: E731
    else:
        f = lambda o, i: sphere_path(o, i, R, quadrant=quadrant)  # noqa: E731
    return jax.jit(jax.vmap(f))


TWO_PI = 2.0 * np.pi
_cache = {}
# One fixed seed per (surface, quadrant), so the samples do not depend on which tests a worker ran first.
_SEEDS = {("cylinder", "all"): 1, ("sphere", "all"): 2, ("cylinder", "+x"): 3, ("cylinder", "-y"): 4,
          ("sphere", "+x"): 5, ("sphere", "-y"): 6, ("sphere", "+z"): 7}


def _case(kind, quadrant):
    """(O, I, OpenSim lengths, OpenSim wrapped?) per surface and quadrant, computed once per module."""
    key = (kind, quadrant)
    if key not in _cache:
        O, I = _samples(kind, _SEEDS[key])
        L = Oracle(kind, quadrant).lengths(O, I)
        wrapped = np.abs(L - np.linalg.norm(I - O, axis=1)) > 1e-13
        _cache[key] = (O, I, L, wrapped)
    return _cache[key]


def _rel(a, b):
    return np.abs(np.asarray(a) - b) / np.abs(b)


# ------------------------------------------------------------------ vs OpenSim
@pytest.mark.parametrize("kind, method", [("cylinder", "opensim"), ("sphere", "geodesic")])
def test_lengths_match_opensim_unconstrained(kind, method):
    O, I, L, w_os = _case(kind, "all")
    p = _batch(kind, method=method)(O, I)
    w = np.asarray(p.wrapped)
    assert w_os.sum() >= 200 and (~w_os).sum() >= 200
    np.testing.assert_array_equal(w, w_os)
    e = _rel(p.length, L)
    print(f"{kind}/{method}: max rel err wrapped {e[w].max():.2e} ({w.sum()}), straight {e[~w].max():.2e} ({(~w).sum()})")
    assert e[w].max() < 1e-6 and e[~w].max() < 1e-6


@pytest.mark.parametrize("quadrant", ["all", "+x"])
def test_cylinder_several_wraps_construction_matches_opensim(quadrant):
    """With several PathWraps OpenSim slides the cylinder's tangent points along the axis until the
    line and the helix meet within 0.1° (``single=False``); it changes lengths by up to ~5e-3 here.

    Reproduced to rounding, restarts and long wraps included: OpenSim 4.6 builds the second slide's
    test point from the already slid first tangent point, and turns long wraps by 2π − θs (θs the
    signed short angle). Measured max 3e-14 relative ("all", "+x", "-y"; two seeds each).
    """
    O, I, _, w_os = _case("cylinder", quadrant)
    idx = np.flatnonzero(w_os)[:150]
    idx = np.concatenate([idx, np.flatnonzero(~w_os)[:50]])
    L = Oracle("cylinder", quadrant, second_wrap=True).lengths(O[idx], I[idx])
    f = jax.jit(jax.vmap(lambda o, i: cylinder_path(o, i, R, quadrant=quadrant, method="opensim", single=False)))
    p = f(O[idx], I[idx])
    single = _batch("cylinder", quadrant, "opensim")(O[idx], I[idx])
    w = np.asarray(p.wrapped)
    e = _rel(p.length, L)
    moved = _rel(single.length, L)
    print(f"several wraps, {quadrant}: max rel {e[w].max():.2e} on {w.sum()} wraps "
          f"({np.sum(np.abs(np.asarray(p.dtheta[w])) > np.pi)} long); single-wrap construction off by up to {moved[w].max():.2e}")
    assert w.sum() >= 100 and e[~w].max() < 1e-12
    assert e[w].max() < 1e-12
    # not vacuous: the slide moves many of these paths, some by more than 1e-3
    slid = w & (moved > 1e-9)
    assert slid.sum() >= 20 and moved[slid].max() > 1e-3
    if quadrant != "all":
        assert np.sum(np.abs(np.asarray(p.dtheta[w])) > np.pi) >= 10   # long wraps are in the sample


def test_cylinder_geodesic_is_shorter_than_opensim():
    """OpenSim's cylinder is not the geodesic: same decisions, never shorter, ~1e-7 typical, ≤ 1e-2 worst."""
    O, I, L, w_os = _case("cylinder", "all")
    p = _batch("cylinder")(O, I)
    w = np.asarray(p.wrapped)
    np.testing.assert_array_equal(w, w_os)
    d = (L - np.asarray(p.length)) / L
    print(f"cylinder geodesic vs OpenSim: max {d[w].max():.2e}, median {np.median(d[w]):.2e}")
    assert d.min() > -1e-12 and d[w].max() < 1e-2 and np.median(d[w]) < 1e-5 and d[w].max() > 1e-5


def test_cylinder_geodesic_is_tangent():
    """The straight pieces continue the helix with the same direction at both tangent points."""
    O, I, _, _ = _case("cylinder", "all")
    p = _batch("cylinder")(O, I)
    w = np.asarray(p.wrapped)
    r, th1, dth, h1, h2 = (np.asarray(x)[w] for x in (p.radius, p.theta1, p.dtheta, p.h1, p.h2))
    for th in (th1, th1 + dth):
        tang = np.stack([-r * np.sin(th) * dth, r * np.cos(th) * dth, h2 - h1], -1)
        tang /= np.linalg.norm(tang, axis=1, keepdims=True)
        seg = (np.asarray(p.t1) - O)[w] if th is th1 else (I - np.asarray(p.t2))[w]
        seg /= np.linalg.norm(seg, axis=1, keepdims=True)
        assert np.max(np.abs(tang - seg)) < 1e-9


def test_cylinder_wrap_points_match_opensim():
    """OpenSim's PathWrapPoint.getWrapPath samples our arc at u = j/N, N = ⌊arc/2 mm⌋."""
    O, I, _, w_os = _case("cylinder", "all")
    idx = np.flatnonzero(w_os)[:25]
    ora = Oracle("cylinder", "all")
    p = _batch("cylinder", method="opensim")(O[idx], I[idx])
    for k, j in enumerate(idx):
        pts, arc = ora.wrap_points(O[j], I[j])
        pk = jax.tree_util.tree_map(lambda x: x[k], p)
        assert abs(arc - float(pk.arc)) < 1e-12
        u = np.arange(len(pts)) / max(int(arc / 0.002), 1)
        th = float(pk.theta1) + u * float(pk.dtheta)
        mine = np.stack([R * np.cos(th), R * np.sin(th), float(pk.h1) + u * float(pk.h2 - pk.h1)], -1)
        assert np.max(np.abs(mine - pts)) < 1e-10
        np.testing.assert_allclose(pts[0], np.asarray(pk.t1), atol=1e-12)


@pytest.mark.parametrize("quadrant", ["+x", "-y"])
def test_cylinder_quadrants_match_opensim(quadrant):
    """Decisions and lengths agree everywhere, long wraps (|dθ| > π) included.

    OpenSim 4.6 turns a long wrap by 2π − θs from r1 (θs the signed short angle): where θs < 0 that is
    the short way plus a full turn, which the "opensim" method reproduces (half of the long wraps).
    """
    O, I, L, w_os = _case("cylinder", quadrant)
    p = _batch("cylinder", quadrant, "opensim")(O, I)
    w = np.asarray(p.wrapped)
    np.testing.assert_array_equal(w, w_os)
    dth = np.asarray(p.dtheta)
    long = w & (np.abs(dth) > np.pi)
    e = _rel(p.length, L)
    print(f"cylinder {quadrant}: short wraps {(w & ~long).sum()} max rel {e[w & ~long].max():.2e}; long wraps "
          f"{long.sum()} max rel {e[long].max():.2e} ({np.sum(long & (dth < -TWO_PI))} over a full turn); "
          f"straight {e[~w].max():.2e}")
    assert (w & ~long).sum() >= 200 and (~w).sum() >= 200 and long.sum() >= 100
    assert e[w].max() < 1e-12 and e[~w].max() < 1e-12
    assert np.sum(long & (dth < -TWO_PI)) >= 50    # the extra-turn branch is exercised


@pytest.mark.parametrize("quadrant", ["+x", "-y", "+z"])
def test_sphere_quadrants_match_opensim(quadrant):
    """OpenSim 4.6 reports a far-side sphere wrap with a *negative* arc (−r(2π−θ)); we return the true arc.

    Everywhere else (decisions and lengths) we agree to 1e-6; for the far-side cases
    OpenSim's number is exactly ``l1 + l2 − arc`` of our path.
    """
    O, I, L, w_os = _case("sphere", quadrant)
    p = _batch("sphere", quadrant)(O, I)
    w = np.asarray(p.wrapped)
    np.testing.assert_array_equal(w, w_os)
    far = w & (np.abs(np.asarray(p.dtheta)) > np.pi)
    e = _rel(p.length, L)
    e_far = _rel(np.asarray(p.l1 + p.l2 - p.arc), L)
    print(f"sphere {quadrant}: near-side {(w & ~far).sum()} max rel {e[w & ~far].max():.2e}; far-side {far.sum()}")
    assert (w & ~far).sum() >= 100 and (~w).sum() >= 200
    assert e[w & ~far].max() < 1e-6 and e[~w].max() < 1e-6
    if far.any():
        assert e_far[far].max() < 1e-6


# ------------------------------------------------------------ own invariants
def _some_paths(kind, n=64, seed=7):
    O, I = _samples(kind, seed)
    p = _batch(kind)(O, I)
    w = np.flatnonzero(np.asarray(p.wrapped))[: n // 2]
    s = np.flatnonzero(~np.asarray(p.wrapped))[: n // 2]
    idx = np.concatenate([w, s])
    return O[idx], I[idx], len(w)


@pytest.mark.parametrize("kind", ["cylinder", "sphere"])
def test_point_at_continuous_monotone(kind):
    O, I, _ = _some_paths(kind)
    al = jnp.linspace(0.0, 1.0, 4001)
    f = jax.jit(jax.vmap(lambda o, i: mass_points(cylinder_path(o, i, R) if kind == "cylinder" else sphere_path(o, i, R), al)))
    X = np.asarray(f(O, I))
    L = np.asarray(_batch(kind)(O, I).length)
    step = np.linalg.norm(np.diff(X, axis=1), axis=-1)           # (n, 4000)
    h = 1.0 / 4000
    np.testing.assert_allclose(X[:, 0], O, atol=1e-14)
    np.testing.assert_allclose(X[:, -1], I, atol=1e-12)
    assert np.all(step <= L[:, None] * h * (1 + 1e-9))            # never jumps: Lipschitz with constant L
    assert np.all(step >= L[:, None] * h * (1 - 1e-4))            # never stalls or turns back
    np.testing.assert_allclose(step.sum(1), L, rtol=1e-6)


@pytest.mark.parametrize("kind, method", [("cylinder", "geodesic"), ("cylinder", "opensim"), ("sphere", "geodesic")])
def test_length_gradients_match_finite_differences(kind, method):
    O, I, nw = _some_paths(kind, n=40)

    def length(x):
        o, i, r = x[:3], x[3:6], x[6]
        p = cylinder_path(o, i, r, method=method) if kind == "cylinder" else sphere_path(o, i, r)
        return p.length

    X = np.concatenate([O, I, np.full((len(O), 1), R)], 1)
    g = np.asarray(jax.jit(jax.vmap(jax.grad(length)))(X))
    eps = 1e-6
    E = np.eye(7) * eps
    lf = jax.jit(jax.vmap(jax.vmap(length, (0,)), (0,)))
    fd = (np.asarray(lf(X[:, None] + E)) - np.asarray(lf(X[:, None] - E))) / (2 * eps)
    assert np.all(np.isfinite(g))
    assert np.max(np.abs(g - fd)) < 1e-6
    # the arc really depends on the radius when wrapped, not when straight
    assert np.all(np.abs(g[:nw, 6]) > 1e-3) and np.all(g[nw:, 6] == 0.0)


@pytest.mark.parametrize("kind", ["cylinder", "sphere"])
def test_degenerate_inputs_are_finite(kind):
    cases = [([0.05, 0.0, 0.0], [0.5, 0.2, 0.1]),     # origin inside
             ([0.0, 0.0, 0.3], [0.5, 0.2, 0.1]),      # origin on the axis / centre line
             ([0.5, 0.2, 0.1], [0.5, 0.2, 0.1]),      # coincident
             ([0.5, 0.0, 0.0], [-0.5, 0.0, 0.0]),     # through the centre (sphere: collinear with it)
             ([0.0, 0.0, 0.5], [0.0, 0.0, -0.5])]
    O, I = (jnp.array([c[k] for c in cases]) for k in (0, 1))

    def fn(o, i):
        p = cylinder_path(o, i, R) if kind == "cylinder" else sphere_path(o, i, R)
        return p.length, point_at(p, 0.3)

    L, x = jax.vmap(fn)(O, I)
    g = jax.vmap(jax.grad(lambda o, i: fn(o, i)[0] + fn(o, i)[1].sum(), (0, 1)))(O, I)
    assert np.all(np.isfinite(L)) and np.all(np.isfinite(x))
    assert all(np.all(np.isfinite(np.asarray(gg))) for gg in g)
    np.testing.assert_allclose(L[:3], np.linalg.norm(np.asarray(I - O)[:3], axis=1))    # straight fallbacks
    np.testing.assert_allclose(x[2], O[2])
    assert L[3] > 1.0                                                                     # wraps round the centre


# --------------------------------------------------------------------- data
def test_data_deterministic_and_threshold():
    kw = dict(n=300, K=10, batch=512, progress=False)
    a = generate_samples("cylinder", seed=3, **kw)
    b = generate_samples("cylinder", seed=3, **kw)
    c = generate_samples("cylinder", seed=4, **kw)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(a.origin, c.origin)
    assert a.points.shape == (300, 10, 3)
    assert np.all((a.radius >= 0.01) & (a.radius <= 0.2)) and np.all(np.abs(a.origin) <= 1)
    # the rule: every wrapped sample has l/L ≥ threshold; straight ones have l = 0
    assert np.all(a.arc_fraction[a.wrapped] >= 0.01) and np.all(a.arc_fraction[~a.wrapped] == 0)
    hi = generate_samples("cylinder", seed=3, threshold=0.2, **kw)
    assert np.all(hi.arc_fraction[hi.wrapped] >= 0.2)
    # the samples it drops exist: the raw draw has wrapped paths below 20 % that "hi" skipped
    raw = generate_samples("cylinder", seed=3, threshold=0.0, **kw)
    assert np.any(raw.wrapped & (raw.arc_fraction < 0.2))
    # points are the path's midpoint-fraction positions
    al = midpoint_fractions(10)
    ref = jax.vmap(lambda o, i, r: mass_points(cylinder_path(o, i, r), al))(a.origin, a.insertion, a.radius)
    np.testing.assert_allclose(a.points, ref, atol=1e-14)
    s = generate_samples("sphere", n=50, seed=0, batch=256, progress=False, keep_straight=False)
    assert np.all(s.wrapped) and np.all(s.arc_fraction >= 0.01)
