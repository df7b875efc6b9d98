"""Ellipsoid wrapping vs OpenSim 4.6 WrapEllipsoid, and its own invariants (point_at, gradients, degenerate inputs).

Everything is evaluated by ONE compiled function on one padded batch (compiling the wrap is the slow part on
CPU): the OpenSim comparison rows for three quadrants, the finite-difference rows and the degenerate rows.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import opensim as osim

import musculax  # noqa: F401  (float64)
from musculax.wrapping.ellipsoid import ellipsoid_path_q, ellipsoid_point_at

QUADS = {"all": (0, 0), "z": (2, 1), "-y": (1, -1)}
N_DIMS, N_CONF = 16, 40                  # 640 rows per quadrant
K = 401                                  # point_at samples
N_FD = 24                                # configurations for the finite-difference check
EPS = 1e-6                               # m


def _dims(rng):
    d = rng.uniform(0.01, 0.05, (N_DIMS, 3))
    d[0], d[1] = [0.035, 0.02, 0.02], [0.025, 0.02, 0.02]   # arm26's TRIlonghh, BIClonghh
    return d


def _configs(rng):
    """End points within 0.1 m; half of them roughly opposite each other (more wraps)."""
    O = rng.uniform(-0.1, 0.1, (N_CONF, 3))
    I = rng.uniform(-0.1, 0.1, (N_CONF, 3))
    h = N_CONF // 2
    I[:h] = -O[:h] * rng.uniform(0.3, 1.5, (h, 1)) + rng.normal(0.0, 0.02, (h, 3))
    return O, I


def _opensim_lengths(D, O, I):
    """One model: every (quadrant, dims) ellipsoid on ground with its own PathSpring from body A to body B.

    Free joints from ground: setting A's and B's translations puts the end points at O, I in the ellipsoid frame.
    """
    m = osim.Model()
    g = m.getGround()
    bodies = []
    for n in ("A", "B"):
        b = osim.Body(n, 1.0, osim.Vec3(0), osim.Inertia(1.0))
        m.addBody(b)
        m.addJoint(osim.FreeJoint("j" + n, g, b))
        bodies.append(b)
    springs = []
    for q in QUADS:
        for k, d in enumerate(D):
            w = osim.WrapEllipsoid()
            w.setName(f"e_{q}_{k}")
            w.set_dimensions(osim.Vec3(*map(float, d)))
            w.set_quadrant(q)
            g.addWrapObject(w)
            ps = osim.PathSpring(f"ps_{q}_{k}", 1.0, 1.0, 0.0)
            gp = ps.updGeometryPath()
            gp.appendNewPathPoint("o", bodies[0], osim.Vec3(0))
            gp.appendNewPathPoint("i", bodies[1], osim.Vec3(0))
            gp.addPathWrap(w)
            m.addForce(ps)
            springs.append(ps)
    s = m.initSystem()
    cs = [m.getCoordinateSet().get(k) for k in (3, 4, 5, 9, 10, 11)]
    L = np.empty((len(QUADS), N_CONF, len(D)))
    for n in range(N_CONF):
        for c, v in zip(cs, np.concatenate([O[n], I[n]])):
            c.setValue(s, float(v), False)
        m.realizePosition(s)
        for j, ps in enumerate(springs):
            L[j // len(D), n, j % len(D)] = ps.getGeometryPath().getLength(s)
    return L.reshape(len(QUADS), -1)     # (quadrant, conf × dims)


_ALPHAS = jnp.linspace(0.0, 1.0, K)


@jax.jit
def _evaluate(X, Q):
    """X (n, 9) = origin, insertion, dims; Q (n, 2) = quadrant (axis, sign). One compile for every test."""

    def one(x, q):
        def f(x):
            p = ellipsoid_path_q(x[:3], x[3:6], x[6:], q[0], q[1])
            return jnp.concatenate([p.length[None], ellipsoid_point_at(p, 0.3)]), p

        jac, p = jax.jacfwd(f, has_aux=True)(x)
        pts = jax.vmap(ellipsoid_point_at, (None, 0))(p, _ALPHAS)
        return p.length, p.wrapped, p.n_segments, jac, pts, ellipsoid_point_at(p, 0.3)

    return jax.vmap(one)(X, Q)


_DEGENERATE = np.array([
    [0.01, 0.0, 0.0, 0.08, 0.02, 0.01],       # origin inside
    [0.035, 0.0, 0.0, -0.08, 0.01, 0.0],      # origin on the surface, wraps
    [0.05, 0.02, 0.01, 0.05, 0.02, 0.01],     # coincident
    [0.0, 0.0, 0.0, 0.05, 0.02, 0.01],        # origin at the centre
    [0.06, 0.0, 0.0, -0.06, 0.0, 0.0],        # through the centre along x
    [0.0, 0.0, 0.05, 0.0, 0.0, -0.05],        # through the centre along z
    [0.06, 0.01, 0.0, 0.03, 0.005, 0.0],      # collinear with the centre, same side
])


@functools.lru_cache(maxsize=None)
def _run():
    rng = np.random.default_rng(20261211)
    D = _dims(rng)
    O, I = _configs(rng)
    L_os = _opensim_lengths(D, O, I)
    rows = np.concatenate([np.repeat(O, N_DIMS, 0), np.repeat(I, N_DIMS, 0), np.tile(D, (N_CONF, 1))], 1)
    X = [rows] * len(QUADS)
    Q = [np.tile(q, (len(rows), 1)) for q in QUADS.values()]
    # finite-difference rows: wrapped "all" and "z" configurations ± EPS along each of the 9 inputs
    fd_base = np.concatenate([rows[np.flatnonzero(np.abs(L_os[0] - np.linalg.norm(rows[:, 3:6] - rows[:, :3], axis=1))
                                                  > 1e-9)[: N_FD // 2]],
                              rows[np.flatnonzero(np.abs(L_os[1] - np.linalg.norm(rows[:, 3:6] - rows[:, :3], axis=1))
                                                  > 1e-9)[-N_FD // 2:]]])
    fd_q = np.array([QUADS["all"]] * (N_FD // 2) + [QUADS["z"]] * (N_FD // 2))
    E = np.eye(9) * EPS
    fd = np.concatenate([fd_base[:, None] + E, fd_base[:, None] - E], 1).reshape(-1, 9)
    X += [fd_base, fd]
    Q += [fd_q, np.repeat(fd_q, 18, 0)]
    deg = np.concatenate([_DEGENERATE, np.tile([0.035, 0.02, 0.02], (len(_DEGENERATE), 1))], 1)
    X.append(deg)
    Q.append(np.tile(QUADS["z"], (len(deg), 1)))
    out = [np.asarray(a) for a in _evaluate(jnp.asarray(np.concatenate(X)), jnp.asarray(np.concatenate(Q)))]
    n = len(rows)
    split = np.cumsum([n] * len(QUADS) + [N_FD, 18 * N_FD])
    parts = [[a[s:e] for a in out] for s, e in zip(np.r_[0, split], np.r_[split, len(out[0])])]
    return rows, L_os, parts


# ------------------------------------------------------------------ vs OpenSim
def test_lengths_and_decisions_match_opensim():
    """Wrap decision identical; lengths within 1e-4 m (max; brief: 1 mm) and 2e-7 relative (median), straight to 1e-12.

    Why not 1e-6 relative everywhere: OpenSim's tangent points come from a Levenberg–Marquardt loop that stops
    at a squared residual of 1e-8 (scaled units, ~1e-4 of the ellipsoid size) and from Newton iterations that
    stop at |f| < 1e-9; we solve the tangency exactly, so where the wrapping plane is ill-conditioned (a line
    grazing the ellipsoid, a near-double root in the fan) OpenSim's own stopping error shows: measured max
    7e-6 m (3.6e-5 relative), median 5e-8 relative, on 5760 rows. OpenSim 4.6 returns NaN for a few
    quadrant-constrained far-side wraps (its arc rays miss the ellipsoid); those rows are skipped (ours finite).
    """
    rows, L_os, parts = _run()
    straight = np.linalg.norm(rows[:, 3:6] - rows[:, :3], axis=1)
    for k, q in enumerate(QUADS):
        L, wrapped = parts[k][0], parts[k][1]
        ok = np.isfinite(L_os[k])
        assert (~ok).sum() <= 5 and np.all(np.isfinite(L))
        w_os = np.abs(L_os[k] - straight) > 1e-13
        np.testing.assert_array_equal(wrapped[ok], w_os[ok])
        w, s = ok & w_os, ok & ~w_os
        assert w.sum() >= 200 and s.sum() >= 200
        err = np.abs(L - L_os[k])
        rel = err / L_os[k]
        print(f"{q}: wrapped {w.sum()} max {err[w].max():.2e} m / {rel[w].max():.2e} rel, median {np.median(rel[w]):.2e}; "
              f"straight {s.sum()} max rel {rel[s].max():.2e}; OpenSim NaN {(~ok).sum()}")
        assert err[w].max() < 1e-4 and np.median(rel[w]) < 2e-7
        assert rel[s].max() < 1e-12


# ------------------------------------------------------------ own invariants
def test_point_at_continuous_monotone():
    rows, _, parts = _run()
    for k in range(len(QUADS)):
        L, wrapped, pts = parts[k][0], parts[k][1], parts[k][4]
        idx = np.concatenate([np.flatnonzero(wrapped)[:100], np.flatnonzero(~wrapped)[:20]])
        X, Lk = pts[idx], L[idx]
        step = np.linalg.norm(np.diff(X, axis=1), axis=-1)
        h = 1.0 / (K - 1)
        np.testing.assert_allclose(X[:, 0], rows[idx, :3], atol=1e-14)
        np.testing.assert_allclose(X[:, -1], rows[idx, 3:6], atol=1e-12)
        assert np.all(step <= Lk[:, None] * h * (1 + 1e-9))          # never jumps
        # never stalls or turns back; a step across a polyline corner is a shorter chord (far-side arcs keep
        # OpenSim's N = chord / 1 mm segments for the long way round, so their corners can be sharp)
        assert np.all(step >= Lk[:, None] * h * 0.2)            # measured min 0.36 (far side, 4 segments)
        np.testing.assert_allclose(step.sum(1), Lk, rtol=1e-2)   # same sharp far-side corners (measured 3.6e-3)


def test_length_gradients_match_finite_differences():
    _, _, parts = _run()
    jac, n_seg = parts[3][3][:, 0, :], parts[3][2]
    Lp = parts[4][0].reshape(N_FD, 2, 9)
    Np = parts[4][2].reshape(N_FD, 2, 9)
    fd = (Lp[:, 0] - Lp[:, 1]) / (2 * EPS)
    # skip entries whose ± evaluations straddle a change of OpenSim's segment count N (a ≲1e-7 m jump)
    same = (Np[:, 0] == n_seg[:, None]) & (Np[:, 1] == n_seg[:, None])
    assert np.all(np.isfinite(jac)) and same.mean() > 0.8
    err = np.abs(jac - fd)[same]
    print(f"jacfwd vs central FD: max {err.max():.2e}, median {np.median(err):.2e} ({same.sum()} entries)")
    assert err.max() < 1e-5 and np.median(err) < 1e-7
    assert np.all(np.abs(jac[:, 6:]) > 0.0)                     # a wrapped length depends on every semi-axis


def test_degenerate_inputs_are_finite():
    _, _, parts = _run()
    L, wrapped, _, jac, pts, x03 = parts[5]
    assert np.all(np.isfinite(L)) and np.all(np.isfinite(jac)) and np.all(np.isfinite(pts))
    d = _DEGENERATE
    straight = np.linalg.norm(d[:, 3:6] - d[:, :3], axis=1)
    assert list(wrapped) == [False, True, False, False, True, True, False]
    np.testing.assert_allclose(L[~wrapped], straight[~wrapped], rtol=1e-14)
    assert np.all(L[wrapped] > straight[wrapped])
    np.testing.assert_allclose(x03[2], d[2, :3])                 # coincident: every α gives the origin
