"""Learned wrapping networks (issue 5 items 3 and 6, METHOD §5.3): shapes, exact derivatives,
symmetry, training determinism and progress, the training box, and the shipped weights."""

from __future__ import annotations

import hashlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import musculax  # noqa: F401  (float64)
from musculax.wrapping.network import (NetConfig, apply, check_range, derivatives, describe_out_of_range, init, load,
                                       load_pretrained, pretrained_path, save)
from musculax.wrapping.train import main, make_dataset, point_errors, train

TINY = dict(steps=100, samples=1000, val_samples=200, chunk=50, progress=False)


@pytest.fixture(scope="module", params=["cylinder", "sphere"])
def rand_net(request):
    return init(NetConfig(request.param), jax.random.PRNGKey(3))


def _inputs(seed=0):
    rng = np.random.default_rng(seed)
    o, i = rng.uniform(-1, 1, 3), rng.uniform(-1, 1, 3)
    return jnp.asarray(o), jnp.asarray(i), jnp.asarray(0.15), jnp.asarray(rng.normal(size=3)), jnp.asarray(rng.normal(size=3))


def test_shapes_jit_vmap(rand_net):
    o, i, r, _, _ = _inputs()
    assert apply(rand_net, o, i, r).shape == (10, 3)
    B = 5
    ob, ib, rb = jnp.tile(o, (B, 1)), jnp.tile(i, (B, 1)), jnp.full((B,), 0.1)
    out = jax.jit(jax.vmap(apply, (None, 0, 0, 0)))(rand_net, ob, ib, rb)
    assert out.shape == (B, 10, 3)
    d = jax.jit(jax.vmap(derivatives, (None, 0, 0, 0, 0, 0)))(rand_net, ob, ib, rb, ob, ib)
    assert d.x.shape == (B, 10, 3) and d.dx_do.shape == (B, 10, 3, 3) and d.dx_di_dot.shape == (B, 10, 3, 3)
    # a network is a pytree: its leaves are exactly the weights and biases
    assert len(jax.tree_util.tree_leaves(rand_net)) == 2 * rand_net.config.layers


def test_derivatives_exact_vs_autodiff_and_fd(rand_net):
    o, i, r, vo, vi = _inputs(1)
    d = derivatives(rand_net, o, i, r, vo, vi)
    f = jax.jit(lambda x: apply(rand_net, x[:3], x[3:], r))
    x6, v6 = jnp.concatenate([o, i]), jnp.concatenate([vo, vi])
    # references in reverse mode, independent of derivatives()' jvp-of-jacfwd
    J, Jdot = jax.jit(lambda x, v: jax.jvp(jax.jacrev(f), (x,), (v,)))(x6, v6)
    np.testing.assert_allclose(d.x, f(x6), rtol=0, atol=1e-14)
    np.testing.assert_allclose(np.concatenate([d.dx_do, d.dx_di], -1), J, rtol=0, atol=1e-12)
    np.testing.assert_allclose(d.xdot, J @ v6, rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.concatenate([d.dx_do_dot, d.dx_di_dot], -1), Jdot, rtol=0, atol=1e-11)
    # central finite differences (O(h²) truncation, rounding ~1e-16/h)
    h = 1e-5
    J_fd = np.stack([(f(x6 + h * e) - f(x6 - h * e)) / (2 * h) for e in jnp.eye(6)], -1)
    jf = jax.jit(jax.jacfwd(f))
    Jdot_fd = (jf(x6 + h * v6) - jf(x6 - h * v6)) / (2 * h)
    scale_J, scale_Jd = np.max(np.abs(J)), np.max(np.abs(Jdot))
    assert np.max(np.abs(J_fd - J)) < 1e-8 * scale_J
    assert np.max(np.abs(Jdot_fd - Jdot)) < 1e-7 * scale_Jd
    assert scale_Jd > 1e-3  # tanh network: the curvature term is really there (a ReLU net would give 0)


def test_exact_scale_and_axial_shift_invariance(rand_net):
    o, i, r, _, _ = _inputs(2)
    base = apply(rand_net, o, i, r)
    for lam in (0.05, 7.0):
        np.testing.assert_allclose(apply(rand_net, lam * o, lam * i, lam * r), lam * base, rtol=1e-12, atol=1e-14 * lam)
    shifted = apply(rand_net, o + jnp.array([0, 0, 0.3]), i + jnp.array([0, 0, 0.3]), r)
    if rand_net.config.surface == "cylinder":
        np.testing.assert_allclose(shifted, base + jnp.array([0, 0, 0.3]), atol=1e-13)
    else:  # a sphere has no axial symmetry: a shift must change the path's shape
        assert np.max(np.abs(shifted - base - jnp.array([0, 0, 0.3]))) > 1e-6
    plain = init(NetConfig(rand_net.config.surface, invariant=False), jax.random.PRNGKey(3))
    assert np.max(np.abs(apply(plain, 7 * o, 7 * i, 7 * r) - 7 * apply(plain, o, i, r))) > 1e-6


def test_training_is_deterministic_and_seed_dependent(tmp_path):
    cfg = NetConfig("cylinder")
    a, b = train(cfg, seed=4, **TINY), train(cfg, seed=4, **TINY)
    c = train(cfg, seed=5, **TINY)
    for (Wa, ba), (Wb, bb) in zip(a.net.params, b.net.params):
        assert np.array_equal(Wa, Wb) and np.array_equal(ba, bb)
    assert np.array_equal(a.loss, b.loss)
    assert not np.array_equal(a.net.params[0][0], c.net.params[0][0])
    # the saved files are byte-identical, and a load round-trips exactly
    ha, hb = save(a.net, tmp_path / "a.npz"), save(b.net, tmp_path / "b.npz")
    assert ha == hb == hashlib.sha256((tmp_path / "a.npz").read_bytes()).hexdigest()
    net, _ = load(tmp_path / "a.npz")
    assert net.config == cfg
    o, i, r, _, _ = _inputs(3)
    assert np.array_equal(apply(net, o, i, r), apply(a.net, o, i, r))


def test_cli_train_wrap_reproducible(tmp_path, capsys):
    args = ["--surface", "sphere", "--steps", "200", "--samples", "1000", "--seed", "2", "--quiet", "--layers", "3"]
    assert main(args + ["--out", str(tmp_path / "x.npz")]) == 0
    assert main(args + ["--out", str(tmp_path / "y.npz")]) == 0
    assert (tmp_path / "x.npz").read_bytes() == (tmp_path / "y.npz").read_bytes()
    net, meta = load(tmp_path / "x.npz")
    assert net.config.surface == "sphere" and net.config.layers == 3 and meta["steps"] == 200
    with pytest.raises(SystemExit):
        main(["--surface", "ellipsoid"])
    assert main(["--surface", "cylinder", "--threshold", "1.5"]) == 2


def test_training_reduces_loss():
    """A real seeded run: the mean minibatch loss of the last chunk is well below that of the first."""
    res = train(NetConfig("cylinder"), steps=1500, samples=20000, val_samples=1000, chunk=250, seed=1, progress=False)
    chunks = res.loss.reshape(-1, 250).mean(1)
    assert chunks[-1] < 0.4 * chunks[0]
    assert np.mean(np.diff(chunks) < 0) >= 0.6            # decreasing on average, chunk to chunk
    assert res.val_loss[-1] < 0.5 * res.val_loss[0]


def test_out_of_range_detection():
    inv, plain = NetConfig("cylinder"), NetConfig("cylinder", invariant=False)
    o = jnp.array([[0.5, 0.2, 0.1], [-1.1, 1.1, 0.45], [0.5, 0.2, 0.1], [0.9, 0.9, 0.9]])
    i = jnp.array([[-0.5, -0.3, 0.0], [0.5, -0.4, 0.0], [-0.22, 1.17, -1.1], [-0.9, -0.9, -0.9]])
    r = jnp.array([0.1, 0.1, 0.25, 0.005])
    rc = jax.jit(check_range, static_argnums=0)(inv, o, i, r)
    np.testing.assert_array_equal(rc.outside, [False, True, True, True])
    np.testing.assert_array_equal(rc.origin_out[1], [True, True, False])
    np.testing.assert_array_equal(rc.insertion_out[2], [False, True, True])
    np.testing.assert_array_equal(rc.radius_out, [False, False, True, True])
    # Fig. 3 cases a–c have scaled copies inside the box; a 5 mm surface 0.9 m away does not (r/m < 0.01)
    np.testing.assert_array_equal(rc.mask, [False, False, False, True])
    np.testing.assert_array_equal(check_range(plain, o, i, r).mask, [False, True, True, True])
    msg = describe_out_of_range(plain, o[2], i[2], r[2])
    assert "insertion" in msg and "-0.22" in msg and "radius 0.25" in msg and "origin" not in msg
    assert describe_out_of_range(inv, o[3], i[3], r[3]) is not None
    assert describe_out_of_range(inv, o[0], i[0], r[0]) is None


# Accuracy promised in docs/EXPERIMENTS.md ("Wrapping networks"), with margin: mean mass-point error
# on fresh samples (seed not used in training), in radii, wrapped and straight paths separately.
SHIPPED_BOUNDS = {"cylinder": (0.012, 0.002), "sphere": (0.013, 0.002)}  # measured 0.0078 / 0.0010, 0.0088 / 0.0008


@pytest.mark.parametrize("surface", ["cylinder", "sphere"])
def test_shipped_weights(surface):
    path = pretrained_path(surface)
    assert path.is_file() and path.stat().st_size < 1_000_000
    net = load_pretrained(surface)
    assert net.config == NetConfig(surface)
    ds = make_dataset(net.config, 4000, seed=777, progress=False)
    e = point_errors(net, ds) / np.asarray(ds.radius)[:, None]
    wrapped_bound, straight_bound = SHIPPED_BOUNDS[surface]
    assert e[ds.wrapped].mean() < wrapped_bound
    assert e[~ds.wrapped].mean() < straight_bound
    # the untrained network is far worse: the bound measures training
    e0 = point_errors(init(net.config, jax.random.PRNGKey(0)), ds) / np.asarray(ds.radius)[:, None]
    assert e0[ds.wrapped].mean() > 3 * wrapped_bound
