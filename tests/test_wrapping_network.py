"""Learned wrapping networks (issue 5 items 3 and 6, METHOD §5.3): shapes, exact derivatives,
symmetry, training determinism and progress, the training box, and the shipped weights;
ellipsoid training data (OpenSim's WrapEllipsoid) and its host-side wrap pre-test."""

from __future__ import annotations

import hashlib
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import musculax  # noqa: F401  (float64)
from musculax.wrapping.data import _batched, ellipsoid_candidates, generate_samples
from musculax.wrapping.ellipsoid import MAX_SEGMENTS, ellipsoid_path, ellipsoid_point_at
from musculax.wrapping.geometry import midpoint_fractions
from musculax.wrapping.network import (NetConfig, apply, check_range, derivatives, describe_out_of_range, init, load,
                                       load_pretrained, pretrained_path, save)
from musculax.wrapping.train import main, make_dataset, point_errors, train

TINY = dict(steps=100, samples=1000, val_samples=200, chunk=50, progress=False)
SEMI_AXES = np.array([0.15, 0.06, 0.11])   # ellipsoid size of the generic tests, m


@pytest.fixture(scope="module", params=["cylinder", "sphere", "ellipsoid"])
def rand_net(request):
    return init(NetConfig(request.param), jax.random.PRNGKey(3))


def _inputs(seed=0, surface="cylinder"):
    rng = np.random.default_rng(seed)
    o, i = rng.uniform(-1, 1, 3), rng.uniform(-1, 1, 3)
    size = SEMI_AXES if surface == "ellipsoid" else 0.15
    return jnp.asarray(o), jnp.asarray(i), jnp.asarray(size), jnp.asarray(rng.normal(size=3)), jnp.asarray(rng.normal(size=3))


def _size_errors(net, ds):
    """Mass-point errors (N, K) in radii — for the ellipsoid, each coordinate in its own semi-axis."""
    f = jax.jit(jax.vmap(apply, (None, 0, 0, 0)))
    err = np.asarray(f(net, ds.origin, ds.insertion, ds.radius)) - np.asarray(ds.points)
    r = np.asarray(ds.radius)
    return np.linalg.norm(err / (r[:, None, :] if r.ndim == 2 else r[:, None, None]), axis=-1)


def test_shapes_jit_vmap(rand_net):
    surface = rand_net.config.surface
    o, i, r, _, _ = _inputs(surface=surface)
    assert apply(rand_net, o, i, r).shape == (10, 3)
    assert rand_net.params[0][0].shape[0] == {"cylinder": 19, "sphere": 19, "ellipsoid": 29}[surface]
    B = 5
    ob, ib = jnp.tile(o, (B, 1)), jnp.tile(i, (B, 1))
    rb = jnp.tile(r, (B, 1)) if surface == "ellipsoid" else jnp.full((B,), 0.1)
    out = jax.jit(jax.vmap(apply, (None, 0, 0, 0)))(rand_net, ob, ib, rb)
    assert out.shape == (B, 10, 3)
    d = jax.jit(jax.vmap(derivatives, (None, 0, 0, 0, 0, 0)))(rand_net, ob, ib, rb, ob, ib)
    assert d.x.shape == (B, 10, 3) and d.dx_do.shape == (B, 10, 3, 3) and d.dx_di_dot.shape == (B, 10, 3, 3)
    # a network is a pytree: its leaves are exactly the weights and biases
    assert len(jax.tree_util.tree_leaves(rand_net)) == 2 * rand_net.config.layers


def test_derivatives_exact_vs_autodiff_and_fd(rand_net):
    o, i, r, vo, vi = _inputs(1, rand_net.config.surface)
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
    o, i, r, _, _ = _inputs(2, rand_net.config.surface)
    base = apply(rand_net, o, i, r)
    for lam in (0.05, 7.0):
        np.testing.assert_allclose(apply(rand_net, lam * o, lam * i, lam * r), lam * base, rtol=1e-12, atol=1e-14 * lam)
    shifted = apply(rand_net, o + jnp.array([0, 0, 0.3]), i + jnp.array([0, 0, 0.3]), r)
    if rand_net.config.surface == "cylinder":
        np.testing.assert_allclose(shifted, base + jnp.array([0, 0, 0.3]), atol=1e-13)
    else:  # a sphere or an ellipsoid has no axial symmetry: a shift must change the path's shape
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
        main(["--surface", "torus"])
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
# on fresh samples (seed not used in training), in radii (ellipsoid: per axis in semi-axes), wrapped and
# straight paths separately.
SHIPPED_BOUNDS = {"cylinder": (0.012, 0.002), "sphere": (0.013, 0.002),   # measured 0.0078 / 0.0010, 0.0088 / 0.0008
                  "ellipsoid": (0.07, 0.003)}                            # measured 0.0515 / 0.0018 (semi-axes)
SHIPPED_SHA256 = {"cylinder": "dd81cb7a74af5631a137c7b06dc2641b8c5175630cce9e14ca5a6e0309c1e06a",
                  "sphere": "932ced184816c6b4cfaf2e24b4f1883b3eb21f35c45ef0ca059e57d1c1695698",
                  "ellipsoid": "5f9f681727236eb69473ded2f9d02820eb2900f621fe71dc2ac4f30972f86ccf"}  # docs/EXPERIMENTS.md


@pytest.mark.parametrize("surface", ["cylinder", "sphere", "ellipsoid"])
def test_shipped_weights(surface, tmp_path):
    path = pretrained_path(surface)
    assert path.is_file() and path.stat().st_size < 1_000_000
    assert hashlib.sha256(path.read_bytes()).hexdigest() == SHIPPED_SHA256[surface]
    net = load_pretrained(surface)
    assert net.config == NetConfig(surface)
    # re-saving the loaded network reproduces the shipped bytes (save's format is stable)
    _, meta = load(path)
    assert save(net, tmp_path / "again.npz", meta) == SHIPPED_SHA256[surface]
    ds = make_dataset(net.config, 4000, seed=777, progress=False)
    e = _size_errors(net, ds)
    if surface != "ellipsoid":  # point_errors (m) agrees with the helper for a scalar radius
        np.testing.assert_allclose(point_errors(net, ds) / np.asarray(ds.radius)[:, None], e, rtol=1e-12)
    wrapped_bound, straight_bound = SHIPPED_BOUNDS[surface]
    assert e[ds.wrapped].mean() < wrapped_bound
    assert e[~ds.wrapped].mean() < straight_bound
    # the untrained network is far worse: the bound measures training
    e0 = _size_errors(init(net.config, jax.random.PRNGKey(0)), ds)
    assert e0[ds.wrapped].mean() > 3 * wrapped_bound


def test_save_is_atomic(tmp_path, monkeypatch):
    net = init(NetConfig("sphere", layers=2, width=4), jax.random.PRNGKey(0))
    other = init(NetConfig("sphere", layers=2, width=4), jax.random.PRNGKey(1))
    target = tmp_path / "net.npz"
    h = save(net, target)
    assert os.listdir(tmp_path) == ["net.npz"]          # no temporary file left behind

    def boom(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(OSError, match="disk full"):
        save(other, target)
    # the interrupted save left the old file intact and cleaned up after itself
    assert os.listdir(tmp_path) == ["net.npz"]
    assert hashlib.sha256(target.read_bytes()).hexdigest() == h
    monkeypatch.undo()
    save(other, target)                                   # overwriting an existing file works
    assert np.array_equal(load(target)[0].params[0][0], other.params[0][0])


# ---------------------------------------------------------------- ellipsoid
@pytest.fixture(scope="module")
def ell_wrapped():
    """40 accepted wrapped-only ellipsoid samples (shared: one compile of the path function)."""
    return generate_samples("ellipsoid", 40, seed=3, keep_straight=False, progress=False)


def test_ellipsoid_samples_deterministic_and_exact(ell_wrapped):
    s = ell_wrapped
    assert s.radius.shape == (40, 3) and s.points.shape == (40, 10, 3)
    assert np.all((s.radius >= 0.01) & (s.radius <= 0.2)) and np.all(np.abs(s.origin) <= 1.0)
    assert np.all(s.wrapped) and np.all(s.arc_fraction >= 0.01)
    # the three semi-axes are drawn independently
    assert np.all(np.ptp(s.radius, axis=1) > 0.0)
    again = generate_samples("ellipsoid", 40, seed=3, keep_straight=False, progress=False)
    for a, b in zip(s, again):
        assert np.array_equal(a, b)
    other = generate_samples("ellipsoid", 5, seed=4, keep_straight=False, progress=False)
    assert not np.array_equal(s.origin[:5], other.origin)
    # a few samples against the ground truth itself, path by path
    alphas = midpoint_fractions(10)

    @jax.jit
    def truth(o, i, a):
        p = ellipsoid_path(o, i, a)
        return jax.vmap(lambda t: ellipsoid_point_at(p, t))(alphas), p.arc / p.length, p.wrapped

    for k in (0, 17, 39):
        pts, frac, wrapped = truth(s.origin[k], s.insertion[k], s.radius[k])
        assert bool(wrapped)
        np.testing.assert_allclose(s.points[k], pts, rtol=0, atol=1e-12)
        np.testing.assert_allclose(s.arc_fraction[k], frac, rtol=1e-12)
        # and the points really leave the straight line (the arc is not a chord)
        straight = (1 - alphas[:, None]) * s.origin[k] + alphas[:, None] * s.insertion[k]
        assert np.max(np.abs(pts - straight)) > 1e-4


def _grazing(rng, n, a):
    """Segments whose line passes within ±1e-3 of the surface in semi-axis units, or with an end on it (±1e-6)."""
    p = rng.normal(size=(n, 3))
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    d = np.cross(p, rng.normal(size=(n, 3)))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    rho = 1.0 + rng.choice([-1, 1], n) * 10.0 ** rng.uniform(-9, -3, n)
    u_o = rho[:, None] * p - rng.uniform(0.5, 5, (n, 1)) * d
    u_i = rho[:, None] * p + rng.uniform(0.5, 5, (n, 1)) * d
    # a quarter: the origin lies just inside or outside the surface, the segment crossing the ellipsoid
    q = n // 4
    u_o[:q] = p[:q] * np.sqrt(1.0 + rng.choice([-1, 1], (q, 1)) * 10.0 ** rng.uniform(-8, -6, (q, 1)))
    u_i[:q] = -2.0 * p[:q] + 0.3 * d[:q]
    return u_o * a, u_i * a


def test_ellipsoid_pretest_never_drops_a_wrap():
    f = _batched("ellipsoid", 10, "all", MAX_SEGMENTS)   # the compiled function generate_samples uses
    rng = np.random.default_rng(11)
    n = 1536                                      # 6 chunks of 256: the shape generate_samples compiles
    a = rng.uniform(0.01, 0.2, (n, 3))
    o, i = rng.uniform(-1, 1, (n, 3)), rng.uniform(-1, 1, (n, 3))
    # random box samples for the first third, adversarial near-tangent ones for the rest
    o[512:], i[512:] = _grazing(rng, n - 512, a[512:])
    wrapped = np.concatenate([np.asarray(f(o[s:s + 256], i[s:s + 256], a[s:s + 256])[2]) for s in range(0, n, 256)])
    cand = ellipsoid_candidates(o, i, a)
    assert not np.any(wrapped & ~cand)             # every wrapping sample is a candidate
    assert wrapped[512:].sum() > 200 and (~wrapped[512:]).sum() > 200  # the adversarial set straddles the edge
    # and the pre-test is tight on the box: almost every candidate wraps
    box = np.random.default_rng(12)
    ob, ib, ab = box.uniform(-1, 1, (200_000, 3)), box.uniform(-1, 1, (200_000, 3)), box.uniform(0.01, 0.2, (200_000, 3))
    cb = ellipsoid_candidates(ob, ib, ab)
    assert 0.01 < cb.mean() < 0.04
    idx = np.flatnonzero(cb)[:256]
    assert np.asarray(f(ob[idx], ib[idx], ab[idx])[2]).mean() > 0.99
    # the whole generator gives the same samples with and without the pre-test
    for keep in (False, True):
        n_s = 12 if not keep else 1500
        fast = generate_samples("ellipsoid", n_s, seed=5, keep_straight=keep, progress=False)
        slow = generate_samples("ellipsoid", n_s, seed=5, keep_straight=keep, progress=False, pretest=False)
        for x, y in zip(fast, slow):
            # straight points: the host's o + α(i − o) and XLA's may differ in the last bit
            np.testing.assert_allclose(x, y, rtol=0, atol=1e-15)
        assert fast.wrapped.any() and (keep or fast.wrapped.all())


def test_ellipsoid_network_scale_invariance():
    net = init(NetConfig("ellipsoid"), jax.random.PRNGKey(5))
    rng = np.random.default_rng(6)
    f = jax.jit(jax.vmap(apply, (None, 0, 0, 0)))
    o, i, a = rng.uniform(-1, 1, (20, 3)), rng.uniform(-1, 1, (20, 3)), rng.uniform(0.01, 0.2, (20, 3))
    base = np.asarray(f(net, o, i, a))
    for lam in (0.01, 0.3, 25.0):
        np.testing.assert_allclose(f(net, lam * o, lam * i, lam * a), lam * base, rtol=1e-12, atol=1e-15 * lam)
    # the semi-axes matter one by one (the net is not using a single radius), and a plain net is not invariant
    a2 = a.copy()
    a2[:, 1] *= 1.5
    assert np.min(np.max(np.abs(np.asarray(f(net, o, i, a2)) - base), axis=(1, 2))) > 1e-6
    plain = init(NetConfig("ellipsoid", invariant=False), jax.random.PRNGKey(5))
    assert plain.params[0][0].shape[0] == 20
    assert np.max(np.abs(np.asarray(f(plain, 7 * o, 7 * i, 7 * a)) - 7 * np.asarray(f(plain, o, i, a)))) > 1e-6


def _covered_by_search(cfg, o, i, a):
    """Brute force: does some s on a fine log grid put s·a in the radius range and s·o, s·i in the box?"""
    s = np.geomspace(1e-4, 1e4, 40_001)[:, None]          # steps of 4.6e-4 in log s
    lo, hi = cfg.radius_range
    b = cfg.origin_box[1]
    ok = np.all((s * a >= lo) & (s * a <= hi), 1) & (s[:, 0] * max(np.abs(o).max(), np.abs(i).max()) <= b)
    return bool(ok.any())


def test_ellipsoid_check_range():
    inv, plain = NetConfig("ellipsoid"), NetConfig("ellipsoid", invariant=False)
    o = jnp.array([[0.5, 0.2, 0.1], [0.5, 0.2, 0.1], [1.5, -0.2, 0.1], [0.5, 0.2, 0.1], [0.9, 0.9, 0.9], [3.0, 0, 0]])
    i = jnp.array([[-0.5, -0.3, 0.0], [-0.5, -0.3, 0.0], [-0.5, -0.3, 0.0], [-0.5, -0.3, 0.0], [-0.9, -0.9, -0.9],
                   [0.0, 0.4, 0.0]])
    a = jnp.array([[0.05, 0.1, 0.15],       # in the box
                   [0.3, 0.1, 0.05],        # one semi-axis too large, aspect 6: a scaled copy fits
                   [0.05, 0.1, 0.15],       # origin out, min a / m = 0.033: covered
                   [0.005, 0.15, 0.15],     # aspect 30 > 20: no scale puts all three axes in range
                   [0.005, 0.006, 0.007],   # tiny and far: min a / m = 0.0056 < 0.01
                   [0.1, 0.2, 0.1]])        # origin at 3 m, all axes in range, min a / m = 0.033: covered
    rc = jax.jit(check_range, static_argnums=0)(inv, o, i, a)
    np.testing.assert_array_equal(rc.outside, [False, True, True, True, True, True])
    np.testing.assert_array_equal(rc.radius_out, [[0, 0, 0], [1, 0, 0], [0, 0, 0], [1, 0, 0], [1, 1, 1], [0, 0, 0]])
    np.testing.assert_array_equal(rc.origin_out[2], [True, False, False])
    np.testing.assert_array_equal(rc.mask, [False, False, False, True, True, False])
    np.testing.assert_allclose(rc.ratio, [0.1, 0.1, 0.05 / 1.5, 0.01, 0.005 / 0.9, 0.1 / 3.0], rtol=1e-14)
    np.testing.assert_array_equal(check_range(plain, o, i, a).mask, rc.outside)
    # batch dimensions lead: (2, 3) configurations
    rb = check_range(inv, o.reshape(2, 3, 3), i.reshape(2, 3, 3), a.reshape(2, 3, 3))
    assert rb.mask.shape == (2, 3) and rb.radius_out.shape == (2, 3, 3)
    np.testing.assert_array_equal(rb.mask.ravel(), rc.mask)
    # the closed-form rule against a brute-force search over scales, on random configurations of all sizes
    rng = np.random.default_rng(8)
    ro = rng.uniform(-1, 1, (300, 3)) * 10.0 ** rng.uniform(-1, 1, (300, 1))
    ri = rng.uniform(-1, 1, (300, 3)) * 10.0 ** rng.uniform(-1, 1, (300, 1))
    ra = 10.0 ** rng.uniform(-2.3, -0.3, (300, 3))
    rr = check_range(inv, ro, ri, ra)
    found = np.array([_covered_by_search(inv, *x) for x in zip(ro, ri, ra)])
    # the feasible log-interval of s is min(log(20/aspect), log(ratio/0.01)) wide: the grid decides every case
    # farther than 2e-3 from the boundary
    asp = ra.max(1) / ra.min(1)
    clear = (np.abs(np.log(asp / 20.0)) > 2e-3) & (np.abs(np.log(np.asarray(rr.ratio) / 0.01)) > 2e-3)
    assert clear.mean() > 0.95
    np.testing.assert_array_equal(np.asarray(rr.covered)[clear], found[clear])
    assert 0.2 < found[clear].mean() < 0.8                # both outcomes are exercised
    # the warning text names the semi-axes and the failing conditions
    msg = describe_out_of_range(inv, o[3], i[3], a[3])
    assert "semi-axes [0.005 0.15  0.15 ]" in msg and "max(a)/min(a) = 30" in msg and "origin" not in msg
    msg = describe_out_of_range(plain, o[2], i[2], a[2])
    assert "origin" in msg and "1.5" in msg and "semi-axes" not in msg
    assert describe_out_of_range(inv, o[2], i[2], a[2]) is None
    assert describe_out_of_range(inv, o[0], i[0], a[0]) is None


def test_cli_train_wrap_ellipsoid_reproducible(tmp_path):
    args = ["--surface", "ellipsoid", "--steps", "200", "--samples", "200", "--seed", "1", "--quiet", "--layers", "2",
            "--width", "8"]
    assert main(args + ["--out", str(tmp_path / "x.npz")]) == 0
    assert main(args + ["--out", str(tmp_path / "y.npz")]) == 0
    assert (tmp_path / "x.npz").read_bytes() == (tmp_path / "y.npz").read_bytes()
    net, meta = load(tmp_path / "x.npz")
    assert net.config == NetConfig("ellipsoid", layers=2, width=8) and meta["steps"] == 200
    o, i, r, _, _ = _inputs(4, "ellipsoid")
    assert apply(net, o, i, r).shape == (10, 3)
