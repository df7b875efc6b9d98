"""The wrapping library's iterations (issue 10 item 4): implicit-function derivatives of the ellipsoid's
closest points, OpenSim's heuristic loops (cylinder slide, several-wrap passes) as early-exit scans,
reverse mode, the traced-quadrant cylinder, and one muscle's wrapped path against the code at the start
of the change (``tests/data/wrap_reference.npz``, written by ``benchmarks/make_wrap_reference.py`` from
the frozen copy ``benchmarks/wrap_legacy``).
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import textwrap
from pathlib import Path
from unittest import mock

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import musculax  # (float64; its cache module below)
from musculax.wrapping import ellipsoid as E
from musculax.wrapping import geometry as G
from musculax.wrapping import loops
from musculax.wrapping import muscle_path as MP
from musculax.wrapping.geometry import QUADRANTS, cylinder_path, cylinder_path_q
from musculax.wrapping.muscle_path import single_wrap_length, wrapped_geometry

REFERENCE = Path(__file__).parent / "data" / "wrap_reference.npz"


def _rel(a, b):
    """Per-row relative error: max |a − b| / max |b| over everything but the leading axis."""
    a, b = np.asarray(a), np.asarray(b)
    ax = tuple(range(1, a.ndim))
    return np.max(np.abs(a - b), axis=ax) / np.max(np.abs(b), axis=ax)


def _richardson(f, X, h):
    """Fourth-order central differences of f (rows → (rows, m)) along each input column: (rows, m, n)."""
    cols = []
    for e in np.eye(X.shape[1]):
        v = [np.asarray(f(X + s * h * e)) for s in (1.0, -1.0, 2.0, -2.0)]
        cols.append((8.0 * (v[0] - v[1]) - (v[2] - v[3])) / (12.0 * h))
    return np.stack(cols, -1)


# ------------------------------------------------------------ closest points (an equation: IFT)
def _closest_rows(n, rng, dim):
    """Semi-axes (~1) and query points, half inside (some near an axis, where f has near-double roots)."""
    A = rng.uniform(0.6, 1.6, (n, dim))
    u = rng.normal(size=(n, dim))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    rad = np.where(np.arange(n) % 2 == 0, rng.uniform(0.2, 0.95, n), rng.uniform(1.05, 2.5, n))
    P = u * rad[:, None] * A
    P[1:n // 4:4, 1:] *= 0.05                         # inside, near the first axis
    return np.concatenate([A, P], 1)


def _closest(x, dim):
    A, p = x[:dim], x[dim:]
    if dim == 3:
        return E._closest_ellipsoid(A, p)[0]
    return jnp.stack(E._closest_ellipse(A[0], A[1], p[0], p[1]))


@pytest.mark.parametrize("dim", [3, 2])
def test_closest_point_implicit_derivative_matches_iteration_and_differences(dim):
    """Eberly's Newton (t solves f(t; a, p) = 0) runs to the root and is differentiated by the implicit-function
    theorem; that equals forward-mode autodiff through a fixed count of the same steps (all rows, incl. near-
    double roots) and 4th-order central differences, to 1e-9 relative (measured 2e-12 and 1e-11)."""
    X = jnp.asarray(_closest_rows(400, np.random.default_rng(dim), dim))
    f = jax.jit(jax.vmap(lambda x: _closest(x, dim)))
    J = np.asarray(jax.jit(jax.vmap(jax.jacfwd(lambda x: _closest(x, dim))))(X))
    with mock.patch.object(E, "_eberly_root", E._eberly_root_fixed):
        J_it = np.asarray(jax.jit(jax.vmap(jax.jacfwd(lambda x: _closest(x, dim))))(X))
        v_it = np.asarray(jax.jit(jax.vmap(lambda x: _closest(x, dim)))(X))
    np.testing.assert_allclose(np.asarray(f(X)), v_it, rtol=0, atol=1e-15)     # the same steps
    # differences are only as good as the function is smooth at their step: near the evolute (points deep
    # inside, near an axis) f has a near-double root and large higher derivatives; there they disagree
    # with themselves (h vs h/2) and are not a reference
    fd1, fd2 = _richardson(f, X, 1e-4), _richardson(f, X, 5e-5)
    smooth = _rel(fd1, fd2) < 1e-10
    e_it, e_fd = _rel(J, J_it), _rel(J, fd2)
    print(f"{dim}-D closest point: IFT vs iteration max {e_it.max():.1e}; vs differences max "
          f"{e_fd[smooth].max():.1e} on {smooth.sum()} of {len(X)} rows smooth at the step")
    assert np.all(np.isfinite(J)) and smooth.sum() >= 0.9 * len(X)
    assert e_it.max() < 1e-9 and e_fd[smooth].max() < 1e-9


def test_closest_point_converges_where_opensim_stops():
    """OpenSim stops at |f| < 1e-9; we go on to the root, which only moves points where f has a near-double
    root (inside, near an axis), and there OpenSim's stopped iterate has a different derivative."""
    X = _closest_rows(400, np.random.default_rng(5), 3)

    def root(x, fixed):
        A, p = x[:3], x[3:]
        a2, k = A * A, A * A * p * p
        t0 = jnp.where(jnp.sum((p / A) ** 2) >= 1.0, jnp.max(A) * jnp.linalg.norm(p), 0.0)
        return (E._eberly_root_fixed(a2, k, t0, polish=False) if fixed else E._eberly_root(a2, k, t0))[0]

    t, t_os = (np.asarray(jax.jit(jax.vmap(lambda x: root(x, fx)))(jnp.asarray(X))) for fx in (False, True))
    A, P = X[:, :3], X[:, 3:]
    f = lambda tt: np.prod(tt[:, None] + A * A, 1) ** 2 - np.sum(A * A * P * P * np.stack(   # noqa: E731
        [np.prod(np.delete(tt[:, None] + A * A, j, 1), 1) ** 2 for j in range(3)], 1), 1)
    assert np.all(np.abs(f(t_os)) < 1e-9)                       # OpenSim's stop holds at its iterate
    assert np.all(np.abs(f(t)) <= np.maximum(np.abs(f(t_os)), 1e-12))   # ours as close, to f's rounding
    moved = np.abs(t - t_os) > 1e-12 * np.maximum(np.abs(t), 1.0)
    assert 0 < moved.sum() < len(t)


def _plane_point_rows(seed, n, along_x=0):
    """(n, 12) rows (A, r1, r2, p1 − p2) for ``E._plane_point``, OpenSim's scaled units: chords through a random
    ellipsoid with both ends just inside; the first ``along_x`` rows run nearly along x (Frans' point decides)."""
    rng = np.random.default_rng(seed)
    A = rng.uniform(0.6, 1.5, (n, 3))
    A *= 3.0 / A.sum(1, keepdims=True)
    u1 = rng.normal(size=(n, 3))
    if along_x:
        u1[:along_x] = np.array([-1.0, 0.0, 0.0]) + 0.05 * rng.normal(size=(along_x, 3))
    u1 /= np.linalg.norm(u1, axis=1, keepdims=True)
    u2 = -u1 + np.where(np.arange(n)[:, None] < along_x, 0.02, 0.6) * rng.normal(size=(n, 3))
    u2 /= np.linalg.norm(u2, axis=1, keepdims=True)
    r1, r2 = u1 * A * 0.999, u2 * A * 0.999
    return jnp.asarray(np.concatenate([A, r1, r2, (r1 - r2) * rng.uniform(1.2, 2.0, (n, 1))], 1))


def test_plane_point_implicit_derivative_matches_iteration_and_differences():
    """The fan (298 closest points, each by the implicit-function rule) and the Frans / fan blend of OpenSim's
    plane point c1: IFT-based autodiff equals autodiff through the fixed-count Newton steps (1e-9, measured
    3e-10) and 4th-order differences where those are smooth at their step (1e-9, measured 2e-10; the blend
    has kinks, where differences straddling one disagree with themselves)."""
    n = 120
    X = _plane_point_rows(2, n)
    c1 = lambda x: E._plane_point(x[:3], x[3:6], x[6:9], x[9:])[0]  # noqa: E731
    J = np.asarray(jax.jit(jax.vmap(jax.jacfwd(c1)))(X))
    with mock.patch.object(E, "_eberly_root", E._eberly_root_fixed):
        J_it = np.asarray(jax.jit(jax.vmap(jax.jacfwd(c1)))(X))
    f = jax.jit(jax.vmap(c1))
    fd1, fd2 = _richardson(f, X, 1e-4), _richardson(f, X, 5e-5)
    smooth = _rel(fd1, fd2) < 1e-9
    e_it, e_fd = _rel(J, J_it), _rel(J, fd2)
    print(f"plane point: IFT vs iteration max {e_it.max():.1e}; vs differences {e_fd[smooth].max():.1e} "
          f"({smooth.sum()} smooth rows of {n})")
    assert smooth.sum() >= 0.8 * n
    assert e_it.max() < 1e-9 and e_fd[smooth].max() < 1e-9


def test_plane_point_skips_the_fan_only_where_frans_decides():
    """Where Frans' point alone decides c1 (direction cosine μ ≥ 0.9 and its chord point away from the ends)
    the fan is not computed: on one state a real branch, under vmap only when every row is Frans-only. The
    branch changes nothing: per row, c1, the fan weight and the Jacobian equal those with the fan forced
    (the branch predicate patched to false), and a batch mixing both kinds of rows (all through the fan
    branch) gives the rows' c1 to rounding."""
    n = 24
    X = _plane_point_rows(7, n, along_x=n // 2)

    def per_row():
        # new functions each time, so that no trace from before a patch is reused
        f = lambda x: E._plane_point(x[:3], x[3:6], x[6:9], x[9:])  # noqa: E731
        one, jone = jax.jit(f), jax.jit(jax.jacfwd(lambda x: f(x)[0]))
        return [(np.asarray(one(x)[0]), float(one(x)[1]), np.asarray(jone(x))) for x in X]

    rows = per_row()
    with mock.patch.object(E, "batch_all", lambda done: jnp.zeros((), bool)):
        forced = per_row()
    frans = np.array([np.isneginf(fw) for _, fw, _ in rows])   # OpenSim's sentinel: Frans' point only
    assert 0 < frans.sum() < n
    for (c, fw, J), (c_f, fw_f, J_f), fr in zip(rows, forced, frans):
        # Frans-only rows: the skip against the fan branch's selection of the same point. Fan rows take the
        # fan branch both times, in two programs that XLA fuses differently: 1 ulp in fw, and Eberly's
        # stopping rule (|f| < 1e-9) can then stop a fan sample one Newton step apart (measured 3.5e-12 of
        # the largest Jacobian entry)
        assert fw == fw_f if fr else abs(fw - fw_f) <= 1e-15
        np.testing.assert_allclose(c, c_f, rtol=0, atol=1e-15)
        np.testing.assert_allclose(J, J_f, rtol=0, atol=(1e-14 if fr else 1e-11) * np.abs(J_f).max())
    c_b = np.asarray(jax.jit(jax.vmap(lambda x: E._plane_point(x[:3], x[3:6], x[6:9], x[9:])[0]))(X))
    np.testing.assert_allclose(c_b, np.stack([c for c, _, _ in rows]), rtol=0, atol=1e-15)


def test_lm_step_solve_equals_lapack_and_stays_finite():
    """The LM tangent iteration's unrolled 4×4 Cholesky solve equals LAPACK's LU solve on damped
    Gauss–Newton matrices J Jᵀ + αD (relative 1e-12; both backward stable, the systems well conditioned)
    and gives finite steps for a singular one (where a zero pivot would give NaN)."""
    rng = np.random.default_rng(5)
    J = rng.normal(size=(500, 4, 4))
    H = J @ np.swapaxes(J, 1, 2)
    H = H + 0.01 * np.einsum("nii->ni", H)[:, :, None] * np.eye(4)
    v = rng.normal(size=(500, 4))
    x = np.asarray(jax.jit(jax.vmap(E._spd_solve4))(jnp.asarray(H), jnp.asarray(v)))
    ref = np.linalg.solve(H, v[..., None])[..., 0]
    assert np.max(np.abs(x - ref) / np.max(np.abs(ref), 1, keepdims=True)) < 1e-12
    singular = np.diag([1.0, 2.0, 0.0, 3.0])
    assert np.all(np.isfinite(np.asarray(E._spd_solve4(jnp.asarray(singular), jnp.ones(4)))))


# ------------------------------------------------------------ heuristic loops: through the steps taken
def _slide_rows(n=400, seed=3):
    rng = np.random.default_rng(seed)
    X = np.concatenate([rng.uniform(-1, 1, (n, 3)), rng.uniform(-1, 1, (n, 3)), rng.uniform(0.05, 0.2, (n, 1))], 1)
    w = np.asarray(jax.jit(jax.vmap(lambda x: cylinder_path(x[:3], x[3:6], x[6], quadrant="+x").wrapped))(X))
    return jnp.asarray(X[w][:120])


def test_cylinder_slide_is_the_previous_loop_and_reverse_equals_forward():
    """OpenSim's several-wraps slide stops at a 0.1° slope mismatch or after 100 restarts (no equation: the
    derivative is the one through the restarts taken). The early-exit loop gives the previous 101-step
    masked loop's values and forward derivatives (to rounding), reverse mode equals forward mode, and both
    equal central differences where those are smooth at their step."""
    X = _slide_rows()

    def out(x, mode):
        c = G._cylinder_raw(x[:3], x[3:6], x[6], 0, 1, None, "opensim")
        c = G._cylinder_slid(c, mode)
        return jnp.concatenate([c.t1, c.t2, c.arc[None]])

    L = lambda x, mode="scan": G._cylinder_assemble(G._cylinder_slid(  # noqa: E731
        G._cylinder_raw(x[:3], x[3:6], x[6], 0, 1, None, "opensim"), mode)).length
    v, v_old = (np.asarray(jax.jit(jax.vmap(lambda x: out(x, m)))(X)) for m in ("scan", "fixed"))
    J, J_old = (np.asarray(jax.jit(jax.vmap(jax.jacfwd(lambda x: out(x, m))))(X)) for m in ("scan", "fixed"))
    g = np.asarray(jax.jit(jax.vmap(jax.grad(L)))(X))
    gf = np.asarray(jax.jit(jax.vmap(jax.jacfwd(L)))(X))
    np.testing.assert_array_equal(v, v_old)
    assert np.max(np.abs(J - J_old)) < 1e-12 and np.max(np.abs(g - gf)) < 1e-12
    f = jax.jit(jax.vmap(L))
    fd = [np.stack([(np.asarray(f(X + h * e)) - np.asarray(f(X - h * e))) / (2 * h) for e in np.eye(7)], -1)
          for h in (1e-6, 5e-7)]
    smooth = np.max(np.abs(fd[0] - fd[1]), 1) < 1e-7
    err = np.max(np.abs(gf - fd[1]), 1)
    moved = np.max(np.abs(v - np.asarray(jax.jit(jax.vmap(lambda x: out(x, "while")))(X))), 1)
    print(f"slide: {smooth.sum()} of {len(X)} rows smooth at the step, AD vs differences max {err[smooth].max():.1e}")
    assert np.all(moved == 0.0)                         # the while_loop (values only) is the same loop
    # (where a restart more or less happens within ±h, differences straddle a jump of the stopped value)
    assert smooth.sum() >= 0.6 * len(X) and err[smooth].max() < 1e-6


def test_until_done_skips_finished_iterations_under_vmap_and_differentiates():
    """A fixed-count scan of conds on batch_all(done): under vmap (nested too) and in reverse mode the body runs
    only as often as the slowest element needs; values and every derivative equal the loop of exactly that
    many steps."""
    runs = [0]

    def f(x, n):
        def step(c):
            jax.debug.callback(lambda: runs.__setitem__(0, runs[0] + 1))
            y, k = c
            return y * 1.1 + jnp.sin(y), k + 1
        return loops.until_done(step, (x, 0), lambda c: c[1] >= n, 8)[0]

    def ref(x, n):
        for _ in range(int(n)):
            x = x * 1.1 + jnp.sin(x)
        return x

    xs, ns = jnp.linspace(0.1, 1.0, 4), jnp.array([1, 3, 2, 2])
    for fn, args in [(jax.vmap(f), (xs, ns)), (jax.vmap(jax.vmap(f)), (xs.reshape(2, 2), ns.reshape(2, 2))),
                     (jax.vmap(jax.grad(f)), (xs, ns))]:
        runs[0] = 0
        jax.block_until_ready(jax.jit(fn)(*args))
        jax.effects_barrier()
        assert runs[0] == 3, runs[0]                 # the slowest element's 3 steps, not 8
    d1 = lambda g: lambda x, n: jax.jvp(lambda z: g(z, n), (x,), (1.0,))[1]  # noqa: E731
    d2 = lambda g: lambda x, n: jax.jvp(lambda z: d1(g)(z, n), (x,), (1.0,))[1]  # noqa: E731
    for make in (lambda g: g, d1, d2, lambda g: jax.grad(d1(g)), lambda g: jax.grad(g)):
        a = jax.jit(jax.vmap(make(f)))(xs, ns)
        b = jnp.stack([make(ref)(x, int(n)) for x, n in zip(xs, ns)])
        np.testing.assert_allclose(a, b, rtol=1e-14, atol=0)


def test_path_order_is_a_stable_argsort():
    """The passes order the nodes by counting comparisons (no ``sort``): the same order and rank as a stable
    argsort of the keys of present nodes, absent ones (key ∞) after them in index order, ties included."""
    rng = np.random.default_rng(3)
    for n in (1, 2, 7, 11, 19):
        for _ in range(20):
            key = rng.integers(0, 5, n).astype(float) + rng.choice([0.0, 1 / 3, 2 / 3], n)   # ties are common
            present = rng.random(n) < 0.7
            st = MP._PathState(pos=None, key=jnp.asarray(key), present=jnp.asarray(present), arc=None, paths=(),
                               seen=None, pos_seen=None, ends=None, built=None)
            order, rank = jax.jit(MP._sorted)(st)
            want = np.argsort(np.where(present, key, np.inf), kind="stable")
            np.testing.assert_array_equal(order, want)
            np.testing.assert_array_equal(rank, np.argsort(want, kind="stable"))


HOIST_SCRIPT = textwrap.dedent("""
    import jax, jax.numpy as jnp, numpy as np
    import musculax
    from musculax.wrapping.geometry import midpoint_fractions
    from musculax.wrapping.muscle_path import wrapped_geometry
    kinds, quads, P = ("cylinder", "ellipsoid", "cylinder"), ("all", None, None), 5     # TRIlong's wraps
    W = len(kinds)
    rng = np.random.default_rng(0)
    Y, T = jnp.asarray(rng.normal(size=(P + 4 * W, 3))), jnp.asarray(rng.normal(size=(2, P + 4 * W, 3)))
    rest = (jnp.ones(P, bool), jnp.ones((W, P), bool), jnp.full((W, 3), 0.03), jnp.arange(W), midpoint_fractions(3))
    qi = np.array([[0, 1]] * W)                 # the traced quadrants' (axis, sign)

    def dL(Y, T, *a):                           # J_Lq's forward mode: one jvp per coordinate (values included)
        return jax.vmap(lambda t: jax.jvp(lambda y: wrapped_geometry(kinds, quads, "opensim", y, *a, 20, qi)[0],
                                          (Y,), (t,)))(T)

    text = jax.jit(dL).lower(Y, T, *rest).compile().as_text()
    print(text.count(" while("), text.count('xla_cpu_small_call="true"'))
""")


def test_several_wrap_passes_can_run_as_one_compiled_loop():
    """With the long-run threshold (cache.XLA_CPU_LONG_RUNS) every while loop of a several-wrap muscle's J_Lq
    (TRIlong's wraps, a 2-DOF model's two tangent directions), the pass loop included, is one compiled
    function (XLA:CPU's small-while-loop hoisting): the passes hold nothing XLA keeps out of such a function
    (a ``sort``, a ``dot``; found by this test with a dot put back). Without it the opt-in does nothing for
    several-wrap muscles (docs/BENCHMARKS.md: arm26's muscle-driven RK4 step 1.5x). In a child process, as
    XLA reads its flags once. Run on any jaxlib: the flag is XLA's own, and where a later XLA stops honouring
    it this fails, which is the signal to measure the opt-in again."""
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "MUSCULAX_XLA_DEFAULTS")}
    out = subprocess.run([sys.executable, "-c", HOIST_SCRIPT], capture_output=True, text=True, check=True,
                         env=dict(env, XLA_FLAGS=musculax.cache.XLA_CPU_LONG_RUNS)).stdout.split()
    loops_at_all, hoisted = int(out[-2]), int(out[-1])
    assert loops_at_all >= 5                                # passes, slides, ellipsoid iterations
    assert hoisted == loops_at_all


# ------------------------------------------------------------ traced quadrants
@pytest.mark.parametrize("method, single", [("opensim", True), ("opensim", False), ("geodesic", True)])
def test_cylinder_path_q_with_traced_quadrant_equals_static(method, single):
    """One compiled cylinder_path_q serves every quadrant (vmapped over rows with different quadrants) and
    equals the static cylinder_path of each, values and derivatives."""
    rng = np.random.default_rng(11)
    n = 600
    X = jnp.asarray(np.concatenate([rng.uniform(-1, 1, (n, 6)), rng.uniform(0.05, 0.2, (n, 1))], 1))
    names = ["all", "+x", "-x", "+y", "-y"]
    qi = rng.integers(0, len(names), n)
    Q = jnp.asarray([QUADRANTS[names[k]] for k in qi])
    T = jnp.asarray(rng.normal(size=(n, 7)))

    def out(p):
        return jnp.concatenate([p.length[None], p.t1, p.t2, G.point_at(p, 0.3), p.wrapped[None].astype(float)])

    def traced(x, q, t):
        f = lambda y: out(cylinder_path_q(y[:3], y[3:6], y[6], q[0], q[1], method=method, single=single))  # noqa: E731
        return jax.jvp(f, (x,), (t,))

    v, dv = (np.asarray(a) for a in jax.jit(jax.vmap(traced))(X, Q, T))
    wrapped = 0
    for k, name in enumerate(names):
        rows = np.flatnonzero(qi == k)

        def static(x, t):
            f = lambda y: out(cylinder_path(y[:3], y[3:6], y[6], quadrant=name, method=method, single=single))  # noqa: E731
            return jax.jvp(f, (x,), (t,))

        s, ds = (np.asarray(a) for a in jax.jit(jax.vmap(static))(X[rows], T[rows]))
        np.testing.assert_array_equal(v[rows], s)
        np.testing.assert_allclose(dv[rows], ds, rtol=0, atol=1e-13)
        wrapped += int(s[:, -1].sum())
    assert wrapped > 200


# ------------------------------------------------------------ one muscle's path vs the previous code
def _reference():
    data = np.load(REFERENCE)
    groups = sorted({k.rsplit(":", 1)[0] for k in data.files})
    return {g: {k.rsplit(":", 1)[1]: data[k] for k in data.files if k.rsplit(":", 1)[0] == g} for g in groups}


def _geometry(ref):
    kinds, quads = tuple(str(k) for k in ref["kinds"]), tuple(str(q) for q in ref["quads"])
    method, arc = str(ref["method"]), int(ref["arc_segments"])
    alpha = G.midpoint_fractions(ref["x"].shape[-2])
    return lambda Y, m, r, d, s: wrapped_geometry(kinds, quads, method, Y, m, r, d, s, alpha, arc)


def _over_states(fn, ref):
    """fn(Y, m, r, d, s) over the reference's states (axis 0) and muscles (axis 1)."""
    return jax.jit(jax.vmap(jax.vmap(fn), (0, 0, 0, None, None)))(ref["Y"], ref["mask"], ref["in_range"],
                                                                   ref["dims"], ref["sid"])


@contextlib.contextmanager
def _patched(*patches):
    """``mock.patch.object(module, name, value)`` for each ``(module, name, value)``, inside the path
    functions. Those are nested jits whose traces JAX keeps, so the caches go on entry (or the unpatched
    trace would be reused) and on exit (or the patched one would be, by later tests)."""
    jax.clear_caches()
    try:
        with contextlib.ExitStack() as stack:
            for mod, name, value in patches:
                stack.enter_context(mock.patch.object(mod, name, value))
            yield
    finally:
        jax.clear_caches()


def _opensim_newton():
    """OpenSim's stopped Newton in place of the polished root."""
    return _patched((E, "_eberly_root", lambda a2, k, t0: E._eberly_root_fixed(a2, k, t0, polish=False)))


REF_GROUPS = ["arm26:TRIlat", "arm26:TRIlong", "arm26:BIClong", "Rajagopal2016:glmax1_r",
              "Rajagopal2016:gaslat_r", "Rajagopal2016:addbrev_r"]


@pytest.mark.parametrize("group", REF_GROUPS)
def test_wrapped_paths_equal_the_previous_implementation(group):
    """Length, segment lengths and mass points of random states (several-wrap muscles included) equal the start-
    of-branch code's. Cylinders and spheres: to rounding (1e-12). Ellipsoids: the only change is that Newton
    goes on from OpenSim's stop to the root (the exact-derivative fix); with OpenSim's stopped Newton
    swapped back in, the new code gives the old values to rounding too (the choice of segments, the one
    evaluation per wrap, the early-exit loops change nothing)."""
    ref = _reference()[group]
    g = _geometry(ref)
    L, seg, x = (np.asarray(a) for a in _over_states(g, ref))
    ell = "ellipsoid" in [str(k) for k in ref["kinds"]]
    wrapped = np.abs(L - np.sum(np.linalg.norm(np.diff(ref["Y"][..., :ref["mask"].shape[-1], :], axis=-2), axis=-1)
                                * ref["mask"][..., 1:], -1)) > 1e-9
    eL, ex = np.max(np.abs(L - ref["L"]) / ref["L"]), np.max(np.abs(x - ref["x"]))
    print(f"{group}: {wrapped.sum()} of {wrapped.size} wrapped; max rel length {eL:.1e}, "
          f"segments {np.max(np.abs(seg - ref['seg'])):.1e} m, mass points {ex:.1e} m")
    assert wrapped.any()
    if not ell:
        assert eL < 1e-12 and np.max(np.abs(seg - ref["seg"])) < 1e-12 and ex < 1e-12
        return
    assert eL < 1e-6 and ex < 1e-6                  # measured ≲ 2e-8 m: polishing OpenSim's stopped roots
    with _opensim_newton():
        L_os = np.asarray(_over_states(lambda *a: g(*a)[0], ref))
    assert np.max(np.abs(L_os - ref["L"]) / ref["L"]) < 1e-12


@pytest.mark.parametrize("group", ["Rajagopal2016:gaslat_r", "arm26:TRIlat"])
def test_wrapped_length_gradient_reverse_mode(group):
    """jax.grad of a wrapped length (reverse mode through the passes, the slide and the choice) equals the
    previous implementation's forward-mode ∂L/∂Y (two cylinders with OpenSim's several-wrap slide; one)."""
    ref = _reference()[group]
    g = _geometry(ref)
    dL = np.asarray(_over_states(jax.grad(lambda Y, m, r, d, s: g(Y, m, r, d, s)[0]), ref))
    err = np.max(np.abs(dL - ref["dL"])) / np.max(np.abs(ref["dL"]))
    print(f"{group}: reverse-mode ∂L/∂Y vs the previous forward mode: {err:.1e}")
    assert err < 1e-10


def _one_state_at_a_time(fn, ref):
    """fn(Y, m, r, d, s) for every (state, muscle) of the reference, each evaluated on its own (a ``lax.map``
    over the rows, so a ``batch_all`` cond inside is a real branch per row, as in one simulated trajectory)."""
    n, k = ref["Y"].shape[:2]
    rows = [ref["Y"].reshape((n * k,) + ref["Y"].shape[2:]), ref["mask"].reshape(n * k, -1),
            ref["in_range"].reshape((n * k,) + ref["in_range"].shape[2:]),
            np.tile(ref["dims"], (n, 1, 1)), np.tile(ref["sid"], (n, 1))]
    out = jax.jit(lambda *a: jax.lax.map(lambda r: fn(*r), a))(*rows)
    return jax.tree_util.tree_map(lambda v: np.asarray(v).reshape((n, k) + v.shape[1:]), out)


@pytest.mark.parametrize("group", ["Rajagopal2016:gaslat_r", "arm26:TRIlong"])
def test_a_pass_reuses_the_surface_paths_it_has_built(group):
    """With several wraps a later pass rebuilds a slot's surface path only when its segment ends changed
    (bitwise) since it was built. Counted one state at a time: fewer builds than slot visits, the lengths
    those of the reference, and reverse-mode ∂L/∂Y the previous implementation's forward mode (1e-10, as
    above; cylinders) wherever a path was reused."""
    ref = _reference()[group]
    g = _geometry(ref)
    counts = {"visits": 0, "builds": 0}
    choose, build = MP._choose, MP.surface_path

    def counted(name, f):
        def wrapper(*a, **k):
            jax.debug.callback(lambda: counts.__setitem__(name, counts[name] + 1))
            return f(*a, **k)
        return wrapper

    with _patched((MP, "_choose", counted("visits", choose)), (MP, "surface_path", counted("builds", build))):
        L = _one_state_at_a_time(lambda *a: g(*a)[0], ref)
        jax.effects_barrier()
    print(f"{group}: {counts['builds']} surface paths built in {counts['visits']} slot visits")
    assert 0 < counts["builds"] < 0.8 * counts["visits"]
    if "ellipsoid" in [str(k) for k in ref["kinds"]]:
        assert np.max(np.abs(L - ref["L"]) / ref["L"]) < 1e-6      # Newton polished, as the test above says
        return
    assert np.max(np.abs(L - ref["L"]) / ref["L"]) < 1e-12
    dL = _one_state_at_a_time(jax.grad(lambda *a: g(*a)[0]), ref)
    assert np.max(np.abs(dL - ref["dL"])) / np.max(np.abs(ref["dL"])) < 1e-10


@pytest.mark.parametrize("group", ["arm26:TRIlat", "arm26:BIClong", "Rajagopal2016:glmax1_r", "Rajagopal2016:addbrev_r"])
def test_single_wrap_length_equals_the_previous_implementation(group):
    """One wrap: the lengths' shortcut (no node bookkeeping) gives the reference's length and segment lengths
    as the general pass does (the test above: 1e-12 for cylinders; ellipsoids 1e-6, 1e-12 with OpenSim's
    stopped Newton), and its reverse-mode ∂L/∂Y the reference's forward-mode one (1e-10, as below)."""
    ref = _reference()[group]
    kinds, quads = tuple(str(k) for k in ref["kinds"]), tuple(str(q) for q in ref["quads"])
    assert len(kinds) == 1
    method, arc = str(ref["method"]), int(ref["arc_segments"])
    one = lambda Y, m, r, d, s: single_wrap_length(kinds[0], quads[0], method, Y, m, r, d, s, arc)  # noqa: E731
    L, seg = (np.asarray(a) for a in _over_states(one, ref))
    eL, es = np.max(np.abs(L - ref["L"]) / ref["L"]), np.max(np.abs(seg - ref["seg"]))
    if kinds[0] == "ellipsoid":
        assert eL < 1e-6 and es < 1e-6
        with _opensim_newton():
            L_os = np.asarray(_over_states(lambda *a: one(*a)[0], ref))
        assert np.max(np.abs(L_os - ref["L"]) / ref["L"]) < 1e-12
        return
    assert eL < 1e-12 and es < 1e-12
    dL = np.asarray(_over_states(jax.grad(lambda *a: one(*a)[0]), ref))
    assert np.max(np.abs(dL - ref["dL"])) / np.max(np.abs(ref["dL"])) < 1e-10


# ------------------------------------------------------------ reverse mode through the passes and the slide
def two_wrap_muscle():
    """Three path points over a "+x" cylinder then an ellipsoid ("z"), both on the world frame: inputs of
    wrapped_geometry (Y (P + 8, 3), mask, ranges, dims, ids)."""
    X = np.array([[0.12, 0.03, 0.05], [-0.02, -0.09, 0.0], [-0.13, 0.02, 0.0]])
    cyl = np.array([[0.04, -0.03, 0.0], [1.04, -0.03, 0.0], [0.04, 0.97, 0.0], [0.04, -0.03, 1.0]])
    ell = np.array([[-0.07, -0.03, 0.0], [0.93, -0.03, 0.0], [-0.07, 0.97, 0.0], [-0.07, -0.03, 1.0]])
    Y = np.concatenate([X, cyl, ell])
    return (jnp.asarray(Y), jnp.ones(3, bool), jnp.ones((2, 3), bool),
            jnp.asarray([[0.03, np.inf, 0.0], [0.035, 0.025, 0.02]]), jnp.asarray([0, 1]))


def test_reverse_mode_through_passes_and_slide_equals_forward_mode():
    """Two wraps: OpenSim's passes (early-exit scan), the cylinder slide and the ellipsoid's
    implicit-function rule under jax.grad equal forward mode. (Reverse mode of the *Jacobian* of this
    muscle, a second-order program, is checked the same way by experiments/wrap_reverse_of_jvp.py: it
    compiles for minutes, too long for the suite; its result is in docs/BENCHMARKS.md.)"""
    Y, m, r, d, s = two_wrap_muscle()
    alpha = G.midpoint_fractions(4)
    W = lambda y: wrapped_geometry(("cylinder", "ellipsoid"), ("+x", "z"), "opensim", y, m, r, d, s, alpha, 16)  # noqa: E731

    def f(y):  # one evaluation (tracing W twice doubled the program to compile)
        L, _, x = W(y)
        return L + jnp.sum(x * jnp.arange(12.0).reshape(4, 3)), L

    # the length comes out of the reverse-mode program (W(Y) run eagerly cost ~28 s of CPU: its loops compiled one by one)
    rev, L0 = jax.jit(jax.grad(f, has_aux=True))(Y)
    assert L0 > np.sum(np.linalg.norm(np.diff(np.asarray(Y[:3]), axis=0), axis=1)) + 1e-3   # it wraps
    rev = np.asarray(rev)
    fwd = np.asarray(jax.jit(jax.jacfwd(lambda y: f(y)[0]))(Y))
    assert np.all(np.isfinite(rev))
    assert np.max(np.abs(rev - fwd)) / np.max(np.abs(fwd)) < 1e-12
