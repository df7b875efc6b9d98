"""J_mq and J̇_mq q̇ against autodiff of body_transforms, for every joint kind."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import musculax as mx
from conftest import JOINT_KINDS, random_model, random_states, rel_err, twist_oracle, twist_rate_oracle


@pytest.mark.parametrize("kind", JOINT_KINDS)
def test_twist_and_rate_match_autodiff(kind):
    # a chain of three bodies of the same joint kind, plus one coupler where possible
    model = random_model(seed=hash(kind) % 1000, n_bodies=3, kinds=[kind], n_muscles=0, with_coupler=kind != "weld")
    qs, qds = random_states(model, 20, seed=1)
    kin_fn = jax.jit(lambda q, qd: mx.forward_kinematics(model, q, qd))
    for q, qd in zip(qs, qds):
        kin = kin_fn(q, qd)
        tw = twist_oracle(model, q, qd)
        if model.nq:
            assert rel_err(kin.twist, tw) < 1e-10
            assert rel_err(kin.jac @ qd, tw) < 1e-10
            assert rel_err(kin.bias, twist_rate_oracle(model, q, qd)) < 1e-10
        else:
            assert np.all(np.asarray(kin.twist) == 0)


def test_jacobian_columns_are_autodiff_columns():
    model = random_model(seed=3, n_bodies=8)
    qs, _ = random_states(model, 20, seed=2)
    for q in qs:
        J = mx.forward_kinematics(model, q).jac
        for k in range(model.nq):
            e = jnp.zeros(model.nq).at[k].set(1.0)
            assert rel_err(J[..., k], twist_oracle(model, q, e)) < 1e-10


def test_transforms_are_rigid_and_batched():
    model = random_model(seed=4, n_bodies=6)
    qs, _ = random_states(model, 7, seed=3)
    R, p = mx.body_transforms(model, qs.reshape(7, 1, -1))
    assert R.shape == (7, 1, model.nb, 3, 3) and p.shape == (7, 1, model.nb, 3)
    eye = np.broadcast_to(np.eye(3), R.shape)
    assert np.max(np.abs(np.asarray(R @ np.swapaxes(R, -1, -2)) - eye)) < 1e-13
    R0, p0 = mx.body_transforms(model, qs[3])
    assert np.array_equal(np.asarray(R0), np.asarray(R[3, 0])) or rel_err(R[3, 0], R0) < 1e-15


def test_revolute_geometry_by_hand():
    # a pendulum hinge about z with its COM 1 m below: rotation by θ moves it to (sin θ, −cos θ)
    b = mx.ModelBuilder()
    b.add_body(mx.Body("link", 1.0, (0.0, -1.0, 0.0), (0.1, 0.1, 0.1, 0, 0, 0)))
    b.add_joint(mx.Joint("hinge", "revolute", "ground", "link", coordinates=["theta"],
                         child_frame=mx.Frame((0.0, 0.5, 0.0))))
    m = b.build()
    R, p = mx.body_transforms(m, jnp.array([0.4]))
    com = R[1] @ jnp.array([0.0, -1.0, 0.0]) + p[1]
    np.testing.assert_allclose(com, [1.5 * np.sin(0.4), -1.5 * np.cos(0.4), 0.0], rtol=0, atol=1e-15)


def test_coupled_coordinate_is_eliminated():
    model = random_model(seed=5, n_bodies=4, kinds=["revolute"], n_muscles=0)
    assert model.nq == 3 and len(model.all_coordinate_names) == 4
    assert model.all_coordinate_names[-1] not in model.coordinate_names
    q = jnp.array([0.3, -0.2, 0.1])
    qa = mx.forward_kinematics(model, q).q_all
    f = mx.CubicSpline([-3, -1, 0, 1, 3], [0.5, -0.2, 0.1, 0.3, -0.4])
    from scipy.interpolate import CubicSpline as SciCS
    expected = SciCS(f.x, f.y, bc_type="natural")(0.3)
    assert abs(float(qa[-1]) - expected) < 1e-14
