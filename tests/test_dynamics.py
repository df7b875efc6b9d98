"""Equations of motion against an independent Lagrangian oracle, and their invariants."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import musculax as mx
from musculax.dynamics import dynamics_terms
from musculax.paths import mass_points
from conftest import lagrangian_terms, random_model, random_states, rel_err


def _check_lagrangian(model, n, seed):
    qs, qds = random_states(model, n, seed=seed)
    M, f = jax.jit(jax.vmap(lambda q, qd: dynamics_terms(model, q, qd)))(qs, qds)
    ML, fL = jax.jit(jax.vmap(lambda q, qd: lagrangian_terms(model, q, qd)))(qs, qds)
    assert rel_err(M, ML) < 1e-9
    assert rel_err(f, fL) < 1e-9
    return M


@pytest.fixture(scope="module")
def tree():
    # 9 bodies, every joint kind, a coupler, springs and dampers, 6 muscles (some massless)
    return random_model(seed=21, n_bodies=9, n_muscles=6, mass_points=4)


def test_lagrangian_oracle_example_arm(arm_model):
    _check_lagrangian(arm_model, 20, seed=0)


def test_lagrangian_oracle_random_tree(tree):
    assert float(jnp.sum(tree.mp_mass)) > 0
    M = _check_lagrangian(tree, 20, seed=1)
    # symmetric positive definite
    assert rel_err(M, jnp.swapaxes(M, -1, -2)) < 1e-14
    assert float(jnp.min(jnp.linalg.eigvalsh(M))) > 0


def test_mass_point_jacobians_match_autodiff(tree):
    qs, qds = random_states(tree, 20, seed=2)

    def analytic(q, qd):
        mp = mass_points(tree, mx.forward_kinematics(tree, q, qd))
        return mp.jac @ qd, mp.bias

    def oracle(q, qd):
        pos = lambda x: mx.mass_point_positions(tree, x)  # noqa: E731
        vel = lambda x: jax.jvp(pos, (x,), (qd,))[1]  # noqa: E731
        return vel(q), jax.jvp(vel, (q,), (qd,))[1]

    v, a = jax.jit(jax.vmap(analytic))(qs, qds)
    vo, ao = jax.jit(jax.vmap(oracle))(qs, qds)
    assert rel_err(v, vo) < 1e-10 and rel_err(a, ao) < 1e-10


def test_forward_inverse_round_trip(tree):
    qs, qds = random_states(tree, 20, seed=3)
    tau = jnp.asarray(np.random.default_rng(4).normal(size=qs.shape))
    fd = jax.jit(lambda q, qd, t: mx.forward_dynamics(tree, q, qd, t))
    idyn = jax.jit(lambda q, qd, a: mx.inverse_dynamics(tree, q, qd, a))
    qdd = fd(qs, qds, tau)
    assert qdd.shape == qs.shape
    assert rel_err(idyn(qs, qds, qdd), tau) < 1e-9


def test_zero_muscle_mass_is_skeleton_exactly(tree):
    massless = tree.with_muscle_mass(0.0)
    skeleton = random_model(seed=21, n_bodies=9, n_muscles=0, mass_points=4)
    qs, qds = random_states(tree, 5, seed=5)
    f = lambda m: jax.jit(jax.vmap(lambda q, qd: dynamics_terms(m, q, qd)))(qs, qds)  # noqa: E731
    (M0, f0), (M1, f1) = f(massless), f(skeleton)
    assert np.array_equal(np.asarray(M0), np.asarray(M1)) and np.array_equal(np.asarray(f0), np.asarray(f1))


def test_mass_matrix_continuous_in_muscle_mass(tree):
    q = random_states(tree, 1, seed=6)[0][0]
    base = np.asarray(tree.muscle_mass)
    Mfun = jax.jit(lambda s: mx.mass_matrix(tree.with_muscle_mass(s * base), q))
    Ms = [np.asarray(Mfun(s)) for s in (0.0, 1e-9, 1e-6, 1e-3, 1.0)]
    # M is affine in the muscle mass: M(s) − M(0) scales exactly linearly with s
    d = Ms[-1] - Ms[0]
    assert np.max(np.abs(d)) > 1e-6
    for s, M in zip((1e-9, 1e-6, 1e-3), Ms[1:4]):
        assert np.max(np.abs(M - Ms[0] - s * d)) <= 1e-12 * np.max(np.abs(Ms[-1]))


def test_muscle_mass_changes_dynamics(arm_model):
    q, qd = jnp.array([0.5, 1.0]), jnp.array([2.0, -3.0])
    massless = mx.models.arm(inertial=False)
    assert abs(massless.total_mass() - arm_model.total_mass()) < 1e-12
    d = mx.inverse_dynamics(arm_model, q, qd, jnp.array([5.0, 5.0])) - mx.inverse_dynamics(massless, q, qd, jnp.array([5.0, 5.0]))
    assert float(jnp.max(jnp.abs(d))) > 1e-3


def test_tension_maps_through_moment_arms(arm_model):
    qs, _ = random_states(arm_model, 4, seed=8, scale=0.5)
    T = jnp.arange(1.0, arm_model.n_muscles + 1) * 10
    tau = mx.muscle_generalized_forces(arm_model, qs, T)
    r = mx.moment_arms(arm_model, qs)
    assert rel_err(tau, jnp.einsum("nmq,m->nq", r, T)) < 1e-14
    # moment arms are −∂L/∂q by autodiff of the lengths
    Jad = jax.vmap(jax.jacfwd(lambda x: mx.muscle_lengths(arm_model, x)))(qs)
    assert rel_err(r, -Jad) < 1e-12


def test_energies_are_consistent(tree):
    qs, qds = random_states(tree, 5, seed=9)
    KE = mx.kinetic_energy(tree, qs, qds)
    M = mx.mass_matrix(tree, qs)
    assert rel_err(KE, 0.5 * jnp.einsum("ni,nij,nj->n", qds, M, qds)) < 1e-13
    # gravity and spring forces are −∂V/∂q: bias at zero speed with zero damping contribution
    gV = jax.vmap(jax.grad(lambda q: mx.potential_energy(tree, q)))(qs)
    f0 = mx.bias_force(tree, qs, jnp.zeros_like(qs))
    assert rel_err(f0, -gV) < 1e-10


def test_outputs_are_finite_at_extreme_states(tree):
    qs, qds = random_states(tree, 5, seed=10, scale=50.0)
    qdd = mx.forward_dynamics(tree, qs, 100 * qds, jnp.zeros_like(qs))
    assert np.all(np.isfinite(np.asarray(qdd)))
