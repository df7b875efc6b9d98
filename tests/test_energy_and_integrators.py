"""Energy conservation and integrator behaviour."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import musculax as mx


def test_rk4_energy_drift_example_arm():
    # passive arm, inertial straight muscles, no damping: RK4 at dt = 1e-4 for 2 s (METHOD §9).
    # Type II paths are left out here: mass points crossing a path point change direction,
    # which is tested with the path-point muscles.
    arm_model = mx.models.arm(path_points=False)
    s0 = mx.State(jnp.array([1.2, 0.4]), jnp.array([0.0, 0.0]))
    tr = mx.simulate(arm_model, s0, None, dt=1e-4, n_steps=20000, integrator="rk4")
    E = np.asarray(jax.jit(jax.vmap(lambda q, qd: mx.total_energy(arm_model, q, qd)))(tr.q, tr.qd))
    swing = np.ptp(np.asarray(tr.q[:, 0]))
    assert swing > 1.0  # it really swings
    # energy scale: the kinetic energy reached during the swing
    KE = np.asarray(mx.kinetic_energy(arm_model, tr.q[::100], tr.qd[::100]))
    drift = np.max(np.abs(E - E[0])) / KE.max()
    print(f"relative energy drift {drift:.3e}")
    assert drift < 1e-7


def test_semi_implicit_euler_energy_bounded(arm_model):
    s0 = mx.State(jnp.array([1.2, 0.4]), jnp.array([0.0, 0.0]))
    tr = mx.simulate(arm_model, s0, None, dt=1e-3, n_steps=2000, integrator="semi_implicit_euler")
    E = np.asarray(mx.total_energy(arm_model, tr.q, tr.qd))
    KE = np.asarray(mx.kinetic_energy(arm_model, tr.q, tr.qd))
    # symplectic Euler (path-point crossings add steps of ~1e-6, far below this bound): energy error stays O(dt), no secular growth
    assert np.max(np.abs(E - E[0])) / KE.max() < 5e-2
    assert tr.t.shape == (2001,) and tr.q.shape == (2001, 2)


def test_integrators_converge_to_the_same_motion():
    # straight muscles: path-point crossings make the right-hand side non-smooth (docs/ARCHITECTURE.md)
    arm_model = mx.models.arm(path_points=False)
    s0 = mx.State(jnp.array([0.8, 0.3]), jnp.array([0.5, -0.5]))
    # every run is compared at t = 0.5 s; runs of one integrator take the same n_steps (the step count
    # is static, dt is not), so they share one compiled program and the coarser ones just run on past 0.5 s
    ref = mx.simulate(arm_model, s0, None, dt=1e-4, n_steps=5000)
    coarse = mx.simulate(arm_model, s0, None, dt=1e-3, n_steps=5000)
    half = mx.simulate(arm_model, s0, None, dt=5e-4, n_steps=5000)
    e1 = mx.simulate(arm_model, s0, None, dt=1e-3, n_steps=1000, integrator="semi_implicit_euler")
    e2 = mx.simulate(arm_model, s0, None, dt=5e-4, n_steps=1000, integrator="semi_implicit_euler")
    assert float(ref.t[-1]) == pytest.approx(0.5) and float(coarse.t[500]) == pytest.approx(0.5)
    assert float(half.t[1000]) == pytest.approx(0.5) and float(e1.t[500]) == pytest.approx(0.5)
    end = ref.q[-1]
    err_rk = float(jnp.max(jnp.abs(coarse.q[500] - end)))
    err1 = float(jnp.max(jnp.abs(e1.q[500] - end)))
    err2 = float(jnp.max(jnp.abs(e2.q[-1] - end)))
    err_rk2 = float(jnp.max(jnp.abs(half.q[1000] - end)))
    assert err_rk < 1e-6
    assert 12 < err_rk / err_rk2 < 20  # fourth order: halving dt divides the error by ~16
    assert 1.6 < err1 / err2 < 2.4  # first order


def test_torque_inputs_agree(arm_model):
    s0 = mx.State(jnp.array([0.2, 0.5]), jnp.zeros(2))
    tau = jnp.array([1.5, -0.7])
    a = mx.simulate(arm_model, s0, tau, dt=1e-3, n_steps=200)
    b = mx.simulate(arm_model, s0, jnp.tile(tau, (200, 1)), dt=1e-3, n_steps=200)
    c = mx.simulate(arm_model, s0, lambda t, q, qd: tau, dt=1e-3, n_steps=200)
    assert rel(a.q, b.q) < 1e-14 and rel(a.q, c.q) < 1e-14
    d = mx.simulate(arm_model, s0, None, dt=1e-3, n_steps=200)
    assert float(jnp.max(jnp.abs(a.q[-1] - d.q[-1]))) > 1e-3


def rel(a, b):
    return float(jnp.max(jnp.abs(a - b)) / jnp.max(jnp.abs(b)))


@pytest.mark.parametrize("integrator", ["semi_implicit_euler", "rk4"])
def test_gradient_through_simulation_matches_finite_differences(integrator):
    # reverse mode through the scan (the derivative rematerialized per stage); straight muscles keep
    # the compile small (the path-point chain's gradients are tested in test_viapoints.py)
    arm_model = mx.models.arm(path_points=False, mass_points=3)

    def loss(tau):
        tr = mx.simulate(arm_model, mx.State(jnp.array([0.3, 0.6]), jnp.zeros(2)), tau, dt=4e-3, n_steps=50, integrator=integrator)
        return jnp.sum(tr.q[-1] ** 2)

    # one compiled program: the gradient at tau, and the values at the shifted inputs for the differences
    value_and_grad = jax.jit(jax.value_and_grad(loss))
    tau = jnp.array([0.5, -0.2])
    g = value_and_grad(tau)[1]
    h = 1e-5
    fd = jnp.array([(value_and_grad(tau + h * e)[0] - value_and_grad(tau - h * e)[0]) / (2 * h) for e in jnp.eye(2)])
    # central differences: truncation O(h²) ~ 1e-10 relative plus rounding ~1e-11/h
    assert rel(g, fd) < 1e-7


def test_muscle_driven_gradient_reverse_equals_forward_mode():
    """Reverse mode through muscle-driven RK4 (each stage's derivative rematerialized, its transpose in the
    reverse loop) against forward mode through the same steps, which neither rematerializes nor
    transposes: the same derivative of the same computation, so equal to rounding (1e-12). With respect
    to the initial coordinates and the excitations (held constant, the Hill muscles' activation and fibre
    states between them). The fibres start equilibrated at ``q0``; the loss is finite."""
    arm_model = mx.models.arm(path_points=False, mass_points=3)
    q0, u = jnp.array([0.4, 0.9]), jnp.array([0.6, 0.1, 0.3, 0.8, 0.2])
    s0 = mx.initial_state(arm_model, q=q0)

    def loss(q0, u):
        tr = mx.simulate(arm_model, mx.State(q0, s0.qd, s0.activation, s0.fiber), None, dt=1e-3, n_steps=30,
                         controls=u, integrator="rk4")
        return jnp.sum(tr.q[-1] ** 2) + jnp.sum(tr.fiber[-1] ** 2)

    assert np.isfinite(loss(q0, u))
    rev = jax.jit(jax.grad(loss, (0, 1)))(q0, u)
    fwd = jax.jit(jax.jacfwd(loss, (0, 1)))(q0, u)
    for r, f in zip(rev, fwd):
        assert rel(r, f) < 1e-12


def test_bad_arguments():
    m = mx.models.arm(shoulder=False)
    with pytest.raises(ValueError, match="integrator"):
        mx.simulate(m, mx.State(jnp.zeros(1), jnp.zeros(1)), integrator="euler")
    with pytest.raises(ValueError, match="shape"):
        mx.simulate(m, mx.State(jnp.zeros(2), jnp.zeros(2)))
    with pytest.raises(ValueError, match="tau"):
        mx.simulate(m, mx.State(jnp.zeros(1), jnp.zeros(1)), jnp.zeros(3), n_steps=10)
