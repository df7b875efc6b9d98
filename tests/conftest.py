"""Shared fixtures: random models and autodiff oracles built from positions only."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import musculax as mx
from musculax import spatial
from musculax.paths import mass_point_x

# The two xdist workers compile many identical programs (the OpenSim models' wrapped paths take
# minutes); a persistent compilation cache shared by the session's workers lets the second one
# reuse the first one's executables. It lives in a fresh temporary directory per run.
def pytest_configure(config):
    import os
    import tempfile
    run = getattr(config, "workerinput", {}).get("testrunuid")   # shared by the workers of one run
    if run is None:
        return
    root = os.path.join(tempfile.gettempdir(), f"musculax-jax-cache-{run}")
    os.makedirs(root, exist_ok=True)
    os.environ["MUSCULAX_CACHE_DIR"] = root   # the command line's default cache goes there too
    # (the workers only; the tests' child processes compile for themselves. The workers that died
    # in XLA's compile were not the cache's doing: a run without it crashed too; see below.)
    jax.config.update("jax_compilation_cache_dir", root)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 2.0)


# Each compiled XLA:CPU program holds its kernels' code in its own memory mappings (arm26's lengths
# and moment arms: ~2,900), and JAX keeps every program it compiled. A worker that runs half the
# suite without letting go reaches the kernel's limit of 65,530 mappings per process
# (vm.max_map_count) and dies inside the next large compile (SIGSEGV or SIGABRT in
# backend_compile_and_load or serialize; seen 2026-12-15 in test_rajagopal and test_adaptive, at
# ~39,000 mappings in the surviving worker). So the programs go after each module
# (musculax.release_compiled; tests/test_cache.py checks that it frees the mappings).
@pytest.fixture(scope="module", autouse=True)
def _release_compiled_programs():
    yield
    mx.release_compiled()


# ------------------------------------------------------------------ xdist: which worker runs what, when
# `--dist loadscope` (pyproject) keeps a module's tests on one worker, so that its module fixtures and
# compiled programs are built once. Its default order (most tests first) runs the long modules with
# few tests (the demo, the batch and benchmark subprocesses) last, where one of them can keep one
# worker busy while the other idles. Longest first instead: worker seconds per module from one run
# of the suite (2 cores, `--durations=0`, 2026-12-25). Only an order: a stale or missing entry costs balance,
# never correctness.
SLOW_FIRST = {
    "test_wrapping_iterations.py": 316, "test_batch.py": 231, "test_wrapping_muscles.py": 201,
    "test_fast_path.py": 144, "test_forward_opensim.py": 95, "test_energy_and_integrators.py": 90,
    "test_adaptive.py": 89, "test_wrapping_network.py": 78, "test_packing.py": 76, "test_benchmarks_smoke.py": 75,
    "test_viapoints.py": 75, "test_muscles_derivatives.py": 74, "test_kinematics.py": 68, "test_cli.py": 66,
    "test_wrap_forces.py": 62, "test_muscles_equilibrium.py": 59, "test_cache.py": 56, "test_rajagopal.py": 54,
    "test_viz.py": 53, "test_osim_loader.py": 51, "test_dynamics.py": 50, "test_muscles_curves.py": 48,
    "test_path_point_types.py": 41,
    "test_staging.py": 55,
}


@pytest.hookimpl(tryfirst=True)
def pytest_xdist_make_scheduler(config, log):
    if config.getvalue("dist") != "loadscope":
        return None
    from collections import OrderedDict

    from xdist.scheduler import LoadScopeScheduling

    def weight(scope):
        return SLOW_FIRST.get(scope.split("::", 1)[0].rsplit("/", 1)[-1], 0)

    class SlowFirst(LoadScopeScheduling):
        _sorted = False

        def _assign_work_unit(self, node):
            if not self._sorted:  # the first call: the queue is complete (a stable sort keeps xdist's order for ties)
                self.workqueue = OrderedDict(sorted(self.workqueue.items(), key=lambda kv: -weight(kv[0])))
                self._sorted = True
            super()._assign_work_unit(node)

    return SlowFirst(config, log)


def unwrapped(model):
    """The model with its wrap objects ignored (every path its plain point polyline)."""
    return mx.model.without_wraps(model)


JOINT_KINDS = ["revolute", "prismatic", "universal", "spherical", "planar", "free", "weld", "custom"]


def random_inertia(rng, scale=0.05):
    A = rng.normal(size=(3, 3))
    Q, _ = np.linalg.qr(A)
    d = rng.uniform(0.3, 1.0, 3)
    # principal moments satisfying the triangle inequality
    d = np.array([d[0] + d[1], d[1] + d[2], d[0] + d[2]]) * scale
    I = Q @ np.diag(d) @ Q.T
    return 0.5 * (I + I.T)


def random_function(rng, kind):
    if kind == "linear":
        return mx.Linear(rng.uniform(0.5, 1.5), rng.uniform(-0.1, 0.1))
    if kind == "poly":
        return mx.Polynomial(list(rng.uniform(-0.3, 0.3, 4)))
    if kind == "spline":
        x = np.sort(rng.uniform(-2.5, 2.5, 6))
        x = np.linspace(-2.0, 2.0, 7) + rng.uniform(-0.1, 0.1, 7)
        return mx.CubicSpline(list(x), list(rng.uniform(-0.4, 0.4, 7)))
    if kind == "product":
        return mx.Multiplier(mx.Product([mx.Linear(1.0, 0.2), mx.Polynomial([0.3, 1.0])]), 0.7)
    raise ValueError(kind)


def custom_joint(rng, name, parent, child, coords, pf, cf):
    """A custom joint mixing rotations and translations driven by assorted functions."""
    kinds = ["linear", "poly", "spline", "product"]
    axes_r = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    axes_t = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    rots = [mx.TransformAxis(tuple(axes_r[0]), random_function(rng, "linear"), (coords[0],)),
            mx.TransformAxis(tuple(axes_r[1]), random_function(rng, rng.choice(kinds)), (coords[1],)),
            mx.TransformAxis(tuple(axes_r[2]), mx.Constant(rng.uniform(-0.3, 0.3)), ())]
    trans = [mx.TransformAxis(tuple(axes_t[0]), mx.Multiplier(random_function(rng, "spline"), 0.05), (coords[0],)),
             mx.TransformAxis(tuple(axes_t[1]), mx.Product([mx.Linear(0.05, 0.01), mx.Linear(1.0, 0.5)]), (coords[0], coords[1])),
             mx.TransformAxis(tuple(axes_t[2]), mx.Constant(0.02), ())]
    return mx.Joint(name, "custom", parent, child, parent_frame=pf, child_frame=cf,
                    coordinates=list(coords), rotations=rots, translations=trans)


def random_model(seed, n_bodies=8, kinds=None, n_muscles=6, with_coupler=True, mass_points=5, gravity=(0.3, -9.81, 0.2)):
    """A random tree with mixed joint kinds, a coupler, damping/stiffness and inertial muscles."""
    rng = np.random.default_rng(seed)
    kinds = kinds or JOINT_KINDS
    b = mx.ModelBuilder(gravity=gravity)
    names = ["ground"]
    coord_count = 0
    for i in range(n_bodies):
        name = f"b{i}"
        b.add_body(mx.Body(name, rng.uniform(0.5, 3.0), tuple(rng.uniform(-0.1, 0.1, 3)), random_inertia(rng)))
        parent = names[rng.integers(0, len(names))] if i else "ground"
        kind = kinds[i % len(kinds)]
        pf = mx.Frame(tuple(rng.uniform(-0.2, 0.2, 3)), tuple(rng.uniform(-1, 1, 3)))
        cf = mx.Frame(tuple(rng.uniform(-0.2, 0.2, 3)), tuple(rng.uniform(-1, 1, 3)))
        if kind == "custom":
            cs = [f"q{coord_count}", f"q{coord_count + 1}"]
            coord_count += 2
            j = custom_joint(rng, f"j{i}", parent, name, cs, pf, cf)
            coords = [mx.Coordinate(c, damping=0.0) for c in cs]
            j = mx.Joint(j.name, "custom", parent, name, pf, cf, coords, rotations=j.rotations, translations=j.translations)
        else:
            n = {"revolute": 1, "prismatic": 1, "universal": 2, "spherical": 3, "planar": 3, "free": 6, "weld": 0}[kind]
            coords = [mx.Coordinate(f"q{coord_count + k}", stiffness=rng.uniform(0, 2.0), damping=rng.uniform(0, 0.5)) for k in range(n)]
            coord_count += n
            axis = tuple(rng.normal(size=3)) if kind in ("revolute", "prismatic") else None
            j = mx.Joint(f"j{i}", kind, parent, name, pf, cf, coords, axis=axis)
        b.add_joint(j)
        names.append(name)
    if with_coupler and coord_count >= 2:
        b.add_coupler(mx.Coupler("c0", f"q{coord_count - 1}", ["q0"], mx.CubicSpline([-3, -1, 0, 1, 3], [0.5, -0.2, 0.1, 0.3, -0.4])))
    for k in range(n_muscles):
        o, i = rng.choice(len(names), 2, replace=False)
        b.add_muscle(mx.Muscle(f"m{k}", [(names[o], tuple(rng.uniform(-0.1, 0.1, 3))), (names[i], tuple(rng.uniform(-0.1, 0.1, 3)))],
                               mass=rng.uniform(0.05, 0.5) if k % 3 else 0.0, mass_points=mass_points))
    return b.build()


def random_states(model, n, seed, scale=1.0):
    rng = np.random.default_rng(seed)
    q = rng.uniform(-1, 1, (n, model.nq)) * scale + np.asarray(model.q_default)
    qd = rng.normal(size=(n, model.nq)) * 2.0
    return jnp.asarray(q), jnp.asarray(qd)


# ------------------------------------------------------------------ oracles
def unskew(W):
    return jnp.stack([W[..., 2, 1], W[..., 0, 2], W[..., 1, 0]], -1)


def twist_oracle(model, q, qd):
    """Body twists (nb, 6) from autodiff of body_transforms alone."""
    f = lambda x: mx.body_transforms(model, x)  # noqa: E731
    (R, p), (Rd, pd) = jax.jvp(f, (q,), (qd,))
    Rt = jnp.swapaxes(R, -1, -2)
    return jnp.concatenate([unskew(Rt @ Rd), spatial.matvec(Rt, pd)], -1)


def twist_rate_oracle(model, q, qd):
    """``J̇_mq q̇`` as d/dt of the oracle twist along q(t) = q + t q̇."""
    return jax.jvp(lambda x: twist_oracle(model, x, qd), (q,), (qd,))[1]


def lagrangian_terms(model, q, qd):
    """Mass matrix and bias from T(q, q̇) = ½ q̇ᵀ M(q) q̇ and V(q) built from positions only.

    ``M(q)`` comes from forward-mode Jacobians of the body COM positions, body
    rotations and mass-point positions (``body_transforms`` and
    ``mass_point_positions`` alone); the bias is Euler–Lagrange,
    ``∂T/∂q − Ṁ q̇ − ∂V/∂q − damping``. Forward mode throughout keeps the trace small.
    """
    g = model.gravity

    def positions(x):
        kin = mx.forward_kinematics(model, x)  # positions only: R, p and the mass points' x
        com = spatial.matvec(kin.R, model.body_com) + kin.p
        mp = mass_point_x(model, kin) if model.n_muscles else jnp.zeros((0, 1, 3))  # closed form
        return kin.R, com, mp

    def M_of(x):
        R, _, _ = positions(x)
        dR, dcom, dmp = jax.jacfwd(positions)(x)  # (..., nq)
        Jw = unskew(jnp.einsum("bijq,bkj->qbik", dR, R))  # world angular velocity per unit q̇_q: (nq, nb, 3)
        Iw = R @ model.body_inertia @ jnp.swapaxes(R, -1, -2)
        M = jnp.einsum("b,biq,bir->qr", model.body_mass, dcom, dcom) + jnp.einsum("qbi,bij,rbj->qr", Jw, Iw, Jw)
        if model.n_muscles:
            M = M + jnp.einsum("mk,mkiq,mkir->qr", model.mp_mass, dmp, dmp)
        return M

    def V(x):
        _, com, mp = positions(x)
        v = -jnp.sum(model.body_mass * (com @ g)) + 0.5 * jnp.sum(model.stiffness * (x - model.q_rest) ** 2)
        if model.n_muscles:
            v = v - jnp.sum(model.mp_mass * (mp @ g))
        return v

    dM, M = jax.jacfwd(lambda x: (M_of(x), M_of(x)), has_aux=True)(q)  # dM[i, j, k] = ∂M_ij/∂q_k
    dTdq = 0.5 * jnp.einsum("i,ijk,j->k", qd, dM, qd)
    Mdot_qd = jnp.einsum("ijk,k,j->i", dM, qd, qd)
    bias = dTdq - Mdot_qd - jax.jacfwd(V)(q) - model.damping * qd
    return M, bias


def rel_err(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300)


@pytest.fixture(scope="session")
def arm_model():
    return mx.models.arm()
