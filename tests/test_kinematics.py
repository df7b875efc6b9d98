"""J_mq and J̇_mq q̇ against autodiff of body_transforms, for every joint kind."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import musculax as mx
from conftest import JOINT_KINDS, random_model, random_states, rel_err, twist_oracle, twist_rate_oracle


def _check_against_autodiff(model, n=20, seed=1):
    qs, qds = random_states(model, n, seed=seed)
    kin = jax.jit(jax.vmap(lambda q, qd: mx.forward_kinematics(model, q, qd)))(qs, qds)
    oracle = jax.jit(jax.vmap(lambda q, qd: (twist_oracle(model, q, qd), twist_rate_oracle(model, q, qd))))
    tw, rate = oracle(qs, qds)
    assert rel_err(kin.twist, tw) < 1e-10
    assert rel_err(jnp.einsum("nbjq,nq->nbj", kin.jac, qds), tw) < 1e-10
    assert rel_err(kin.bias, rate) < 1e-10
    return kin


@pytest.mark.parametrize("kind", [k for k in JOINT_KINDS if k != "weld"])
def test_twist_and_rate_match_autodiff(kind):
    # a chain/tree of three bodies of one joint kind, with a spline coupler on the last coordinate
    model = random_model(seed=sum(map(ord, kind)), n_bodies=3, kinds=[kind], n_muscles=0)
    _check_against_autodiff(model)


def test_mixed_tree_columns_match_autodiff():
    # every kind in one 8-body tree (weld included); each Jacobian column is the twist of a unit speed
    model = random_model(seed=3, n_bodies=8, n_muscles=0)
    _check_against_autodiff(model, n=20, seed=2)
    qs, _ = random_states(model, 3, seed=7)
    eye = jnp.eye(model.nq)
    for q in qs:
        J = mx.forward_kinematics(model, q).jac
        cols = jax.jit(jax.vmap(lambda e: twist_oracle(model, q, e)))(eye)
        assert rel_err(jnp.moveaxis(J, -1, 0), cols) < 1e-10


def test_weld_bodies_do_not_move():
    model = random_model(seed=11, n_bodies=3, kinds=["weld"], n_muscles=0)
    assert model.nq == 0
    kin = mx.forward_kinematics(model, jnp.zeros(0), jnp.zeros(0))
    assert np.all(np.asarray(kin.twist) == 0) and np.all(np.asarray(kin.bias) == 0)


def test_transforms_are_rigid_and_batched():
    model = random_model(seed=4, n_bodies=6, n_muscles=0)
    qs, _ = random_states(model, 6, seed=3)
    R, p = jax.jit(lambda x: mx.body_transforms(model, x))(qs.reshape(3, 2, -1))
    assert R.shape == (3, 2, model.nb, 3, 3) and p.shape == (3, 2, model.nb, 3)
    eye = np.broadcast_to(np.eye(3), R.shape)
    assert np.max(np.abs(np.asarray(R @ np.swapaxes(R, -1, -2)) - eye)) < 1e-13
    R0, p0 = mx.body_transforms(model, qs[3])
    assert rel_err(R[1, 1], R0) < 1e-14 and rel_err(p[1, 1], p0) < 1e-14


def test_revolute_geometry_by_hand():
    # a hinge about z, COM 1 m below a child frame 0.5 m above the COM: at θ the COM is 1.5 m out
    b = mx.ModelBuilder()
    b.add_body(mx.Body("link", 1.0, (0.0, -1.0, 0.0), (0.1, 0.1, 0.1, 0, 0, 0)))
    b.add_joint(mx.Joint("hinge", "revolute", "ground", "link", coordinates=["theta"],
                         child_frame=mx.Frame((0.0, 0.5, 0.0))))
    m = b.build()
    R, p = mx.body_transforms(m, jnp.array([0.4]))
    com = R[1] @ jnp.array([0.0, -1.0, 0.0]) + p[1]
    np.testing.assert_allclose(com, [1.5 * np.sin(0.4), -1.5 * np.cos(0.4), 0.0], rtol=0, atol=1e-15)


def test_offset_frame_euler_angles():
    # parent frame rotated +90° about x: a hinge "about z" turns about world −y... check one point by hand
    b = mx.ModelBuilder()
    b.add_body(mx.Body("link", 1.0, (0, 0, 0), (0.1, 0.1, 0.1, 0, 0, 0)))
    b.add_joint(mx.Joint("hinge", "revolute", "ground", "link", coordinates=["theta"],
                         parent_frame=mx.Frame((0, 0, 0), (np.pi / 2, 0, 0))))
    m = b.build()
    R, _ = mx.body_transforms(m, jnp.array([np.pi / 2]))
    # Rx(90°) Rz(90°) maps body x to world z
    np.testing.assert_allclose(R[1] @ jnp.array([1.0, 0, 0]), [0, 0, 1.0], atol=1e-15)


def test_coupled_coordinate_is_eliminated():
    model = random_model(seed=5, n_bodies=4, kinds=["revolute"], n_muscles=0)
    assert model.nq == 3 and len(model.all_coordinate_names) == 4
    assert model.all_coordinate_names[-1] not in model.coordinate_names
    qa = mx.forward_kinematics(model, jnp.array([0.3, -0.2, 0.1])).q_all
    from scipy.interpolate import CubicSpline as SciCS
    expected = SciCS([-3, -1, 0, 1, 3], [0.5, -0.2, 0.1, 0.3, -0.4], bc_type="natural")(0.3)
    assert abs(float(qa[-1]) - expected) < 1e-14


def test_locked_coordinate_is_held():
    b = mx.ModelBuilder()
    b.add_body(mx.Body("a", 1.0, (0, -0.5, 0), (0.1, 0.1, 0.1, 0, 0, 0)))
    b.add_body(mx.Body("b", 1.0, (0, -0.5, 0), (0.1, 0.1, 0.1, 0, 0, 0)))
    b.add_joint(mx.Joint("j1", "revolute", "ground", "a", coordinates=[mx.Coordinate("q1", default=0.7, locked=True)]))
    b.add_joint(mx.Joint("j2", "revolute", "a", "b", coordinates=["q2"], parent_frame=mx.Frame((0, -1, 0))))
    m = b.build()
    assert m.coordinate_names == ("q2",)
    kin = mx.forward_kinematics(m, jnp.array([0.2]), jnp.array([1.0]))
    np.testing.assert_allclose(kin.q_all, [0.7, 0.2], atol=0)
    assert np.all(np.asarray(kin.twist[1]) == 0)


def test_small_float32_products_are_unrolled_and_float64_ones_are_xla_dots():
    """``spatial.mm``/``matvec`` unroll float32 contractions up to ``UNROLL_F32`` (XLA:CPU's small float32
    batched dots are slow) into the same products to float32 rounding; float64 ones stay XLA's dots,
    bitwise."""
    from musculax import spatial

    rng = np.random.default_rng(5)
    a, b, v = rng.normal(size=(7, 6, 6)), rng.normal(size=(7, 6, 3)), rng.normal(size=(7, 6))
    for x, y, ref in ((a, b, a @ b), (a, v, np.einsum("nij,nj->ni", a, v))):
        f = spatial.mm if y.ndim == 3 else spatial.matvec
        out32 = f(jnp.asarray(x, jnp.float32), jnp.asarray(y, jnp.float32))
        assert out32.dtype == jnp.float32
        np.testing.assert_allclose(np.asarray(out32), ref, rtol=0, atol=1e-5)   # 6 terms of O(1): ~1e-6
        jx = jax.make_jaxpr(f)(jnp.asarray(x, jnp.float32), jnp.asarray(y, jnp.float32))
        assert "dot_general" not in str(jx)
        out64 = f(jnp.asarray(x), jnp.asarray(y))
        np.testing.assert_array_equal(np.asarray(out64), np.asarray(jnp.matmul(x, y) if y.ndim == 3 else
                                                                      jnp.einsum("...ij,...j->...i", x, y)))
        assert "dot_general" in str(jax.make_jaxpr(f)(jnp.asarray(x), jnp.asarray(y)))


def test_adjoint_action_and_rodrigues_without_matrix_products():
    """The products the kinematics apply instead of forming matrices, against the matrices (NumPy):
    ``adjoint_apply`` = ``Ad_E x`` with the 6×6 adjoint built from its definition, ``cross_columns`` = column-wise
    ``a × m``, and ``axis_angle`` = the rotation matrix exponential ``expm([a] θ)`` (SciPy); 1e-14."""
    from scipy.linalg import expm

    from musculax import spatial

    rng = np.random.default_rng(11)
    n = 5
    axis = rng.normal(size=(n, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    ang, p, x = rng.uniform(-3, 3, n), rng.normal(size=(n, 3)), rng.normal(size=(n, 6, 4))
    sk = lambda a: np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])  # noqa: E731
    R = np.stack([expm(sk(a) * t) for a, t in zip(axis, ang)])
    np.testing.assert_allclose(spatial.axis_angle(jnp.asarray(axis), jnp.asarray(ang)), R, rtol=0, atol=1e-14)
    Ad = np.stack([np.block([[r, np.zeros((3, 3))], [sk(pp) @ r, r]]) for r, pp in zip(R, p)])
    np.testing.assert_allclose(spatial.adjoint_apply(jnp.asarray(R), jnp.asarray(p), jnp.asarray(x)), Ad @ x,
                               rtol=0, atol=1e-13)
    np.testing.assert_allclose(spatial.cross_columns(jnp.asarray(p), jnp.asarray(x[:, :3])),
                               np.cross(p[:, :, None], x[:, :3], axis=1), rtol=0, atol=1e-14)


def test_pairwise_sum_equals_the_sum_over_leading_axes():
    """``spatial.pairwise_sum`` (the mass-point Gram's sum) against NumPy's sum in extended precision, for
    lengths with every remainder pattern of the halving (1, odd, even, powers of two) and 1–2 leading axes;
    1e-15 relative (pairwise rounding, ~log₂ n ulps), and its gradient is the sum's (all ones)."""
    from musculax import spatial

    rng = np.random.default_rng(3)
    for shape, axes in (((1, 4), 1), ((7, 3), 1), ((80, 6, 6), 1), ((64, 2), 1), ((8, 10, 6), 2), ((3, 5, 2), 2)):
        x = rng.normal(size=shape)
        ref = np.sum(x.astype(np.longdouble), axis=tuple(range(axes))).astype(np.float64)
        out = np.asarray(spatial.pairwise_sum(jnp.asarray(x), axes))
        assert out.shape == ref.shape
        np.testing.assert_allclose(out, ref, rtol=1e-15, atol=1e-15 * np.abs(x).sum())
    g = jax.grad(lambda y: jnp.sum(spatial.pairwise_sum(y, 1) * jnp.arange(1.0, 4.0)))(jnp.asarray(rng.normal(size=(11, 3))))
    np.testing.assert_array_equal(np.asarray(g), np.broadcast_to(np.arange(1.0, 4.0), (11, 3)))
