"""Batched simulation sharded over devices equals one-by-one simulation (issue 10, item 7)."""

import json
import os
import subprocess
import sys
import textwrap

import jax.numpy as jnp
import numpy as np
import pytest

import musculax as mx

SCRIPT = textwrap.dedent("""
    import json, sys
    import jax, jax.numpy as jnp, numpy as np
    import musculax as mx
    arm = mx.models.arm(mass_points=4)
    rng = np.random.default_rng(0)
    B, n = 6, 40
    q0 = jnp.asarray(rng.uniform(-0.5, 0.5, (B, 2)) + np.array([0.5, 1.0]))
    qd0 = jnp.asarray(rng.normal(size=(B, 2)))
    tau = jnp.asarray(rng.normal(size=(B, n, 2)))
    scale = jnp.asarray(rng.uniform(0.5, 1.5, B))
    mp = scale[:, None, None] * arm.mp_mass[None]
    tr = mx.simulate_batch(arm, mx.State(q0, qd0), tau, dt=2e-3, n_steps=n, params={"mp_mass": mp})
    json.dump({"devices": len(jax.devices()), "q": np.asarray(tr.q).tolist(), "qd": np.asarray(tr.qd).tolist()},
              sys.stdout)
""")


def _run(devices):
    env = dict(os.environ, XLA_FLAGS=f"--xla_force_host_platform_device_count={devices}", JAX_PLATFORMS="cpu")
    out = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True, check=True)
    return json.loads(out.stdout)


@pytest.fixture(scope="module")
def runs():
    return _run(1), _run(4)


def test_four_devices_equal_one(runs):
    one, four = runs
    assert one["devices"] == 1 and four["devices"] == 4
    # B = 6 on 4 devices is padded to 8; identical programs per trajectory give identical numbers
    np.testing.assert_array_equal(np.asarray(four["q"]), np.asarray(one["q"]))
    np.testing.assert_array_equal(np.asarray(four["qd"]), np.asarray(one["qd"]))


def test_batch_equals_trajectories_one_by_one(runs):
    one, _ = runs
    arm = mx.models.arm(mass_points=4)
    rng = np.random.default_rng(0)
    B, n = 6, 40
    q0 = rng.uniform(-0.5, 0.5, (B, 2)) + np.array([0.5, 1.0])
    qd0 = rng.normal(size=(B, 2))
    tau = rng.normal(size=(B, n, 2))
    scale = rng.uniform(0.5, 1.5, B)
    for b in (0, 3, 5):
        m = arm.with_muscle_mass(scale[b] * np.asarray(arm.muscle_mass))
        tr = mx.simulate(m, mx.State(jnp.asarray(q0[b]), jnp.asarray(qd0[b])), jnp.asarray(tau[b]), dt=2e-3, n_steps=n)
        # vmapped and single programs may fuse differently: agreement to rounding
        np.testing.assert_allclose(np.asarray(one["q"])[b], np.asarray(tr.q), rtol=0, atol=1e-12)
        np.testing.assert_allclose(np.asarray(one["qd"])[b], np.asarray(tr.qd), rtol=0, atol=1e-10)


def test_shared_controls_float32_and_bad_input():
    arm = mx.models.arm(mass_points=4)
    q0 = jnp.asarray([[0.3, 0.9], [0.6, 1.2], [0.1, 0.4]])
    s0 = mx.State(q0, jnp.zeros_like(q0))
    ref = mx.simulate_batch(arm, s0, None, dt=2e-3, n_steps=50)
    lead = mx.simulate(arm, s0, None, dt=2e-3, n_steps=50)  # leading batch dims on simulate itself
    np.testing.assert_allclose(np.asarray(lead.q), np.asarray(ref.q), rtol=0, atol=1e-12)
    f32 = mx.simulate_batch(arm, s0, None, dt=2e-3, n_steps=50, dtype=jnp.float32)
    assert f32.q.dtype == jnp.float32
    err = float(np.max(np.abs(np.asarray(f32.q, float) - np.asarray(ref.q))))
    assert 0 < err < 1e-4  # single precision over 50 steps of a 2-DOF swing (measured ≈ 1e-6 rad)
    with pytest.raises(ValueError, match="ambiguous"):
        mx.simulate_batch(arm, s0, jnp.zeros((3, 2)), dt=1e-3, n_steps=3)
    with pytest.raises(ValueError, match="unknown model parameter"):
        mx.simulate_batch(arm, s0, params={"nonsense": np.zeros(3)}, n_steps=3)
    with pytest.raises(ValueError, match=r"\(B, 2\)"):
        mx.simulate_batch(arm, mx.State(jnp.zeros(2), jnp.zeros(2)), n_steps=3)
