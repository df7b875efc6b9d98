"""No cost for what is absent (issue 10): muscles outside the inertial group carry no mass points
through the dynamics; the fast path gives the full path's numbers and exact mass gradients."""

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import musculax as mx
from conftest import random_model, random_states, rel_err
from musculax.pipeline import forward

MODELS = Path(__file__).parents[2] / "shared" / "models"


@pytest.fixture(scope="module")
def mixed():
    # straight and path-point muscles, some massless, one declared inertial at zero mass
    b = mx.ModelBuilder(gravity=(0.2, -9.81, 0.1))
    b.add_body(mx.Body("a", 1.5, (0, -0.2, 0), (0.02, 0.01, 0.02, 0, 0, 0)))
    b.add_body(mx.Body("c", 1.0, (0, -0.15, 0), (0.01, 0.004, 0.01, 0, 0, 0)))
    b.add_joint(mx.Joint("j0", "universal", "ground", "a", coordinates=["q0", "q1"]))
    b.add_joint(mx.Joint("j1", "revolute", "a", "c", parent_frame=mx.Frame((0, -0.4, 0)), coordinates=["q2"]))
    pts = {"s": [("ground", (0.05, 0.0, 0.0)), ("c", (0.03, -0.1, 0.0))],
           "p": [("ground", (-0.04, 0.02, 0.0)), ("a", (-0.05, -0.3, 0.01)), ("c", (-0.02, -0.05, 0.0))]}
    b.add_muscle(mx.Muscle("m_s", pts["s"], mass=0.3, mass_points=6))
    b.add_muscle(mx.Muscle("m_s0", pts["s"], mass=0.0, mass_points=6))
    b.add_muscle(mx.Muscle("m_p", pts["p"], mass=0.25, mass_points=6))
    b.add_muscle(mx.Muscle("m_p0", pts["p"], mass=0.0, mass_points=6))
    b.add_muscle(mx.Muscle("m_z", pts["p"], mass=0.0, mass_points=6, inertial=True))
    return b.build()


def test_inertial_group_is_static_and_declared(mixed):
    assert mixed.inertial == (0, 2, 4)
    assert mixed.muscle_kinds == ("straight", "straight", "polyline", "polyline", "polyline")
    assert mixed.with_muscle_mass(np.array([0.0, 0.1, 0.0, 0.2, 0.0])).inertial == (1, 3)
    assert mixed.with_inertial().inertial == (0, 1, 2, 3, 4)
    with pytest.raises(mx.ModelError, match="non-inertial"):
        mx.build_model([mx.Body("a", 1.0, (0, 0, 0), (1, 1, 1, 0, 0, 0))],
                       [mx.Joint("j", "revolute", "ground", "a", coordinates=["q"])],
                       [mx.Muscle("m", [("ground", (0, 0, 0)), ("a", (1, 0, 0))], mass=1.0, inertial=False)])


def test_fast_path_equals_full_path(mixed):
    full = mixed.with_inertial()
    qs, qds = random_states(mixed, 8, seed=0)
    f = lambda m: jax.jit(jax.vmap(lambda q, qd: mx.dynamics.dynamics_terms(m, q, qd)))(qs, qds)  # noqa: E731
    (M, b), (Mf, bf) = f(mixed), f(full)
    # the full path adds exact zeros (0 · J), so the sums agree to rounding of the summation order
    assert rel_err(M, Mf) < 1e-14 and rel_err(b, bf) < 1e-14
    assert rel_err(mx.potential_energy(mixed, qs), mx.potential_energy(full, qs)) < 1e-14


@pytest.mark.parametrize("muscle", ["m_z", "m_p"])
def test_mass_gradient_matches_full_path_and_finite_differences(mixed, muscle):
    """d/dm of a scalar of the dynamics, for a muscle declared inertial at m = 0 and one at m > 0."""
    i = mixed.muscle_names.index(muscle)
    q, qd = (x[0] for x in random_states(mixed, 1, seed=1))
    w = jnp.asarray([0.3, -1.1, 0.7])
    base = np.asarray(mixed.muscle_mass)

    def loss(model, dm):
        m = model.with_muscle_mass(jnp.asarray(base).at[i].add(dm), inertial=model.inertial)
        return w @ mx.forward_dynamics(m, q, qd, jnp.zeros(3))

    g_fast = jax.grad(lambda dm: loss(mixed, dm))(0.0)
    g_full = jax.grad(lambda dm: loss(mixed.with_inertial(), dm))(0.0)
    h = 1e-5
    fd = (loss(mixed, h) - loss(mixed, -h)) / (2 * h)
    assert abs(float(g_fast)) > 1e-3                     # the mass matters
    assert abs(float(g_fast - g_full)) < 1e-12 * abs(float(g_full))
    # central differences: truncation O(h²) relative ≈ 1e-10 for this smooth function, rounding 1e-16/h
    assert abs(float(g_fast - fd)) < 1e-8 * abs(float(g_full))


def _eqn_count(fn, *args):
    return len(jax.make_jaxpr(fn)(*args).jaxpr.eqns)


def test_absent_code_is_not_traced():
    """A model whose muscles are all massless traces the same forward dynamics as the same model
    without muscles; a model without couplers skips the coordinate map altogether."""
    import dataclasses

    arm = mx.models.arm(inertial=False)
    skeleton = random_model(seed=3, n_bodies=4, n_muscles=0, with_coupler=False, kinds=["revolute"])
    massless = random_model(seed=3, n_bodies=4, n_muscles=5, with_coupler=False, kinds=["revolute"]).with_muscle_mass(0.0)
    assert massless.inertial == () and not massless.coupled
    q, qd = jnp.zeros(skeleton.nq), jnp.ones(skeleton.nq)
    fd = lambda m: _eqn_count(lambda a, b: forward(m, a, b).qdd, q, qd)  # noqa: E731
    assert fd(massless) == fd(skeleton)
    coupled = dataclasses.replace(skeleton, coupled=True)  # same numbers through the identity table
    assert fd(coupled) > fd(skeleton)
    np.testing.assert_allclose(mx.forward_dynamics(coupled, q, qd, q), mx.forward_dynamics(skeleton, q, qd, q), rtol=1e-14)
    assert arm.inertial == ()


def test_wrapped_paths_batch_one_state_at_a_time():
    """A model with exact-mode wraps runs batches of its path functions one state per loop step on a CPU
    (kinematics.one_state_at_a_time): the same values as the vmapped batch, to rounding (the two compile to
    different kernels; 1e-13 relative), for any leading shape. A model without wraps keeps vmapped chunks."""
    from musculax.kinematics import _batch, one_state_at_a_time

    model = mx.models.wrap_arm("cylinder", method="opensim", via=True)
    assert one_state_at_a_time(model) and not one_state_at_a_time(mx.models.arm())
    q = jnp.asarray(np.random.default_rng(5).uniform(-1.0, 1.5, (3, 4, model.nq)))
    L, r = mx.lengths_and_moment_arms(model, q)
    one = lambda qq: mx.lengths_and_moment_arms(model, qq)   # noqa: E731  (unbatched call)
    Lv, rv = jax.jit(jax.vmap(jax.vmap(one)))(q)
    assert L.shape == (3, 4, model.n_muscles) and r.shape == (3, 4, model.n_muscles, model.nq)
    assert rel_err(L, Lv) < 1e-13 and rel_err(r, rv) < 1e-13
    assert rel_err(mx.muscle_lengths(model, q), Lv) < 1e-13
    assert rel_err(mx.length_jacobian(model, q), -rv) < 1e-13
    # the loop really is one state per step: a traced call of the batch holds a scan over its 12 states
    jaxpr = jax.make_jaxpr(lambda qq: _batch(one, qq, model=model, per_state=True))(q.reshape(-1, model.nq))
    assert any(e.primitive.name == "scan" and e.params["length"] == 12 for e in jaxpr.jaxpr.eqns)


STEP_SCRIPT = textwrap.dedent("""
    import sys
    import jax, jax.numpy as jnp
    import musculax as mx
    if sys.argv[1].startswith("arm"):
        m, u = mx.models.arm(inertial=sys.argv[1] != "arm"), None
        s0 = mx.State(jnp.array([0.6, 1.0]), jnp.zeros(2))
    else:  # a muscle-driven OpenSim model
        m = mx.load_osim(sys.argv[1], warn=False)
        s0, u = mx.initial_state(m), 0.05 * jnp.ones(m.n_actuators)
    if sys.argv[1] == "arm_grad":   # reverse mode through RK4 with torques held over each step
        loss = lambda m, s, tau: jnp.sum(mx.simulate(m, s, tau, dt=1e-3, n_steps=20, integrator="rk4").q[-1] ** 2)
        text = jax.jit(jax.grad(loss, (1, 2))).lower(m, s0, 0.3 * jnp.ones((20, 2))).compile().as_text()
    else:
        sim = jax.jit(lambda m, s: mx.simulate(m, s, None, dt=1e-4, n_steps=20, controls=u, integrator="rk4").q[-1])
        text = sim.lower(m, s0).compile().as_text()
    print(mx.cache.xla_defaults_applied, text.count(" while("), text.count('xla_cpu_small_call="true"'))
""")


@pytest.mark.parametrize("which", ["arm", "arm_inertial", "arm_grad", "leg6dof9musc"])
def test_step_loop_is_one_compiled_function(which):
    """With musculax's XLA:CPU defaults the RK4 loop in ``simulate`` runs as one compiled function (XLA:CPU's
    small-while-loop hoisting) for the example arm, massless and with its muscles' mass points (torque-driven:
    its four stages are one scan body, so the step holds one copy of the model's program), and so do the
    loops of its reverse-mode gradient (no YNNPACK library fusion, the derivative rematerialized per stage:
    54 of 56 loops hoisted before, gradient 112 -> 31 ms), and for
    leg6dof9musc driven by its muscles: the step holds no library call (the small Cholesky and tridiagonal
    solves are unrolled, small body-wrench pull-backs are elementwise), no sort (conditional path points are
    ordered by counting) and no batched three-operand contraction (the skeleton's J_mqᵀ M J_mq is one GEMM),
    and fits the byte threshold. docs/BENCHMARKS.md: 21 -> 6 us, 69 -> 15 us (inertial arm) and 124 -> 40 us
    per step. In a child process, as XLA reads its flags once; where the jaxlib is outside the measured
    window the defaults are not applied and nothing is claimed."""
    arg = which if which.startswith("arm") else str(MODELS / f"{which}.osim")
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "MUSCULAX_XLA_DEFAULTS")}
    out = subprocess.run([sys.executable, "-c", STEP_SCRIPT, arg], capture_output=True, text=True, check=True,
                         env=env).stdout.split()
    applied, loops, hoisted = out[-3] == "True", int(out[-2]), int(out[-1])
    low, high = mx.cache.XLA_DEFAULTS_JAXLIB
    assert applied == (low <= mx.cache._jaxlib_version() < high)
    assert loops >= 1
    if applied:
        assert hoisted == loops
