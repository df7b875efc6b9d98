"""Batched simulation sharded over devices equals one-by-one simulation (issue 10, item 7; issue 11:
muscle-driven trajectories, per-trajectory controls).

The oracle for every batch is :func:`musculax.simulate` run once per trajectory (itself checked
against OpenSim's Manager in tests/test_forward_opensim.py); the 4-device run is compared with the
1-device run to rounding.
"""

import json
import os
import subprocess
import sys
import textwrap
import warnings
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import musculax as mx

MODELS = Path(__file__).resolve().parents[1] / ".." / "shared" / "models"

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
    out = {"devices": len(jax.devices()), "q": np.asarray(tr.q).tolist(), "qd": np.asarray(tr.qd).tolist()}
    # muscle-driven: one equilibrated initial state per row, one excitation pattern per trajectory
    # (dt 0.5 ms: see test_muscle_driven_arm_equals_simulate_one_by_one)
    a0 = rng.uniform(0.05, 0.5, (B, arm.muscles.n))
    rows = [mx.initial_state(arm, q0[b], qd0[b], a0[b]) for b in range(B)]
    s0 = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *rows)
    u = rng.uniform(0.0, 1.0, (B, n, arm.n_actuators))
    tm = mx.simulate_batch(arm, s0, dt=5e-4, n_steps=n, params={"mp_mass": mp}, controls=u)
    out["muscles"] = {k: np.asarray(getattr(tm, k)).tolist() for k in ("q", "qd", "activation", "fiber", "tendon_force")}
    json.dump(out, sys.stdout)
""")


def _run(devices):
    env = dict(os.environ, XLA_FLAGS=f"--xla_force_host_platform_device_count={devices}", JAX_PLATFORMS="cpu")
    out = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True, check=True)
    return json.loads(out.stdout)


@pytest.fixture(scope="module")
def runs():
    return _run(1), _run(4)


def _inputs(arm):
    """SCRIPT's inputs, drawn in the same order: B, n, q0, qd0, tau, mass scale, activation, excitations."""
    rng = np.random.default_rng(0)
    B, n = 6, 40
    q0 = rng.uniform(-0.5, 0.5, (B, 2)) + np.array([0.5, 1.0])
    qd0 = rng.normal(size=(B, 2))
    tau = rng.normal(size=(B, n, 2))
    scale = rng.uniform(0.5, 1.5, B)
    a0 = rng.uniform(0.05, 0.5, (B, arm.muscles.n))
    u = rng.uniform(0.0, 1.0, (B, n, arm.n_actuators))
    return B, n, q0, qd0, tau, scale, a0, u


def test_four_devices_equal_one(runs):
    one, four = runs
    assert one["devices"] == 1 and four["devices"] == 4
    # B = 6 on 4 devices is padded to 8, two trajectories per device against six on one: the same arithmetic,
    # compiled for another batch size, which XLA:CPU may vectorise differently. Since the skeleton mass matrix
    # is one GEMM (dynamics.assembly) it does: one trajectory rounds 1 ulp apart after 40 steps (2.2e-16, at
    # XLA's loop thresholds of 100 kB and 300 kB alike; with the three-operand einsum back, bit for bit; an
    # elementwise sum or a two-operand einsum are not bit for bit either; 2026-12-24). So: equal to rounding,
    # 1e-13 relative.
    def same(a, b, what):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-13, atol=0, err_msg=what)

    same(four["q"], one["q"], "q")
    same(four["qd"], one["qd"], "qd")
    for k, v in one["muscles"].items():
        same(four["muscles"][k], v, k)


def test_batch_equals_trajectories_one_by_one(runs):
    one, _ = runs
    arm = mx.models.arm(mass_points=4)
    B, n, q0, qd0, tau, scale, _, _ = _inputs(arm)
    for b in (0, 3, 5):
        m = arm.with_muscle_mass(scale[b] * np.asarray(arm.muscle_mass))
        tr = mx.simulate(m, mx.State(jnp.asarray(q0[b]), jnp.asarray(qd0[b])), jnp.asarray(tau[b]), dt=2e-3, n_steps=n)
        # vmapped and single programs may fuse differently: agreement to rounding
        np.testing.assert_allclose(np.asarray(one["q"])[b], np.asarray(tr.q), rtol=0, atol=1e-12)
        np.testing.assert_allclose(np.asarray(one["qd"])[b], np.asarray(tr.qd), rtol=0, atol=1e-10)


def _stack(states):
    return jax.tree_util.tree_map(lambda *x: jnp.stack(x), *states)


def _assert_same(batch, b, single, atol=1e-12):
    """Trajectory ``b`` of ``batch`` equals ``single`` (q, q̇, activation, fibre to ``atol``;
    tendon forces of up to hundreds of N to the same relative rounding)."""
    for k in ("q", "qd", "activation", "fiber"):
        np.testing.assert_allclose(np.asarray(getattr(batch, k))[b], np.asarray(getattr(single, k)), rtol=0, atol=atol,
                                   err_msg=k)
    np.testing.assert_allclose(np.asarray(batch.tendon_force)[b], np.asarray(single.tendon_force), rtol=1e-12,
                               atol=1e-12, err_msg="tendon_force")


def test_muscle_driven_arm_equals_simulate_one_by_one(runs):
    """The example arm (5 Thelen-type elastic muscles with mass points), per-trajectory
    excitations (B, n, 5) and masses, against ``simulate`` per trajectory.

    dt = 0.5 ms: at 2 ms RK4 is at the edge of stability for the stiff tendons (rounding
    differences between the vmapped and single programs grew from 1e-16 to 1e-5 rad in 40
    steps), which would test the integrator's conditioning instead of the batching."""
    one, _ = runs
    arm = mx.models.arm(mass_points=4)
    B, n, q0, qd0, _, scale, a0, u = _inputs(arm)
    batch = mx.Trajectory(None, **{k: np.asarray(v) for k, v in one["muscles"].items()})
    assert batch.q.shape == (B, n + 1, 2) and batch.fiber.shape == (B, n + 1, arm.muscles.n_state)
    for b in (0, 4):
        m = arm.with_muscle_mass(scale[b] * np.asarray(arm.muscle_mass))
        tr = mx.simulate(m, mx.initial_state(arm, q0[b], qd0[b], a0[b]), dt=5e-4, n_steps=n, controls=u[b])
        assert float(np.abs(tr.q[-1] - tr.q[0]).max()) > 1e-2   # the muscles and gravity move the arm
        _assert_same(batch, b, tr)


@pytest.fixture(scope="module")
def tug():
    return mx.load_osim(MODELS / "Tug_of_War_Millard.osim", warn=False)


def test_tug_of_war_per_trajectory_and_shared_controls(tug):
    """Tug_of_War_Millard (two Millard muscles, elastic tendons): per-trajectory constant
    excitations (B, 2), one of them out of range (clipped, one warning, as ``simulate`` clips),
    and shared held excitations (n, 2), each trajectory against its own ``simulate``. The oracle
    holds a trajectory's constant excitations as (n, 2) rows, the same values at every stage: one
    compiled ``simulate`` program serves both cases (each takes ~15 s to compile)."""
    rng = np.random.default_rng(1)
    B, n, dt = 3, 60, 1e-4
    rows = [mx.initial_state(tug, None, None, a) for a in rng.uniform(0.05, 0.4, (B, 2))]
    u = rng.uniform(0.2, 0.8, (B, 2))
    u[1, 0] = 1.25
    with pytest.warns(mx.ControlWarning, match="RightMuscle") as rec:
        per = mx.simulate_batch(tug, _stack(rows), dt=dt, n_steps=n, controls=u)
    assert len(rec) == 1
    shared = rng.uniform(0.0, 1.0, (n, 2))
    both = mx.simulate_batch(tug, _stack(rows), dt=dt, n_steps=n, controls=shared)
    for b in range(B):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", mx.ControlWarning)
            _assert_same(per, b, mx.simulate(tug, rows[b], dt=dt, n_steps=n, controls=np.tile(u[b], (n, 1))))
        _assert_same(both, b, mx.simulate(tug, rows[b], dt=dt, n_steps=n, controls=shared))
    # different excitations, different motion: the batch does not mix rows up
    assert abs(float(per.q[0, -1, 0] - per.q[2, -1, 0])) > 1e-6


def test_muscle_batch_bad_input(tug):
    rows = [mx.initial_state(tug) for _ in range(3)]
    s0 = _stack(rows)
    with pytest.raises(mx.ModelError, match=r"state0.activation must have shape \(3, 2\) .*RightMuscle, LeftMuscle\), "
                                            r"got \(3, 1\)"):
        mx.simulate_batch(tug, mx.State(s0.q, s0.qd, s0.activation[:, :1], s0.fiber), n_steps=3)
    with pytest.raises(mx.ModelError, match=r"state0.fiber must have shape \(3, 2\) \(B = 3 trajectories as in q"):
        mx.simulate_batch(tug, mx.State(s0.q, s0.qd, s0.activation, s0.fiber[:2]), n_steps=3)
    with pytest.raises(mx.ModelError, match="fiber state but no activation"):
        mx.simulate_batch(tug, mx.State(s0.q, s0.qd, None, s0.fiber), n_steps=3)
    shapes = r"controls must have shape \(2,\) or \(5, 2\) shared, or \(3, 2\) or \(3, 5, 2\) per trajectory"
    with pytest.raises(ValueError, match=shapes + r" \(actuators: RightMuscle, LeftMuscle\), got \(3, 3\)"):
        mx.simulate_batch(tug, s0, n_steps=5, controls=np.zeros((3, 3)))
    with pytest.raises(ValueError, match=shapes):
        mx.simulate_batch(tug, s0, n_steps=5, controls=np.zeros((3, 4, 2)))
    with pytest.raises(ValueError, match=r"per-trajectory controls must have shape \(3, 2\) or \(3, 5, 2\)"):
        mx.simulate_batch(tug, s0, n_steps=5, controls=np.zeros((5, 2)), controls_batched=True)
    with pytest.raises(ValueError, match=r"tau must have shape \(1,\) or \(5, 1\) shared"):
        mx.simulate_batch(tug, s0, np.zeros((3, 2)), n_steps=5)
    with pytest.raises(ValueError, match="controls of shape \\(3, 2\\) is ambiguous"):
        mx.simulate_batch(tug, s0, n_steps=3, controls=np.zeros((3, 2)))
    bad = np.full((3, 2), 0.5)
    bad[2, 1] = np.nan
    with pytest.raises(mx.ModelError, match="NaN or infinite for actuator\\(s\\) LeftMuscle"):
        mx.simulate_batch(tug, s0, n_steps=5, controls=bad)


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


def test_threaded_chunks_equal_one_chunk():
    """On one CPU device ``simulate_batch`` runs its batch as equal chunks on several threads (``threads``,
    default one per core): per-trajectory excitations and masses, fixed-step and adaptive, B = 5 (padded to
    6 for 2 threads: two chunks of 3, the last holding the padding), against one chunk (each chunk size is
    another compiled program, ~15 s each: one size is tested). Each chunk is the same program for a smaller
    batch, which XLA:CPU may vectorise differently (test_four_devices_equal_one): 1e-13 relative. The adaptive run's step
    counts are per trajectory and must agree exactly; its step sizes are continuous functions of the error
    estimates, so their rounding differences reach the velocities amplified (measured 2.7e-11 relative on q̇
    and tendon forces, 1.8e-14 on q): 1e-9 there. Bad ``threads`` values are refused."""
    arm = mx.models.arm(mass_points=4)
    rng = np.random.default_rng(7)
    B, n = 5, 30
    q0 = rng.uniform(-0.5, 0.5, (B, 2)) + np.array([0.5, 1.0])
    qd0 = rng.normal(size=(B, 2))
    a0 = rng.uniform(0.05, 0.5, (B, arm.muscles.n))
    s0 = _stack([mx.initial_state(arm, q0[b], qd0[b], a0[b]) for b in range(B)])
    u = rng.uniform(0.0, 1.0, (B, n, arm.n_actuators))
    mp = rng.uniform(0.5, 1.5, B)[:, None, None] * np.asarray(arm.mp_mass)[None]
    for kw in (dict(dt=5e-4, n_steps=n), dict(dt=5e-3, n_steps=4, accuracy=1e-6, integrator="bosh3")):
        ctl = u if "accuracy" not in kw else u[:, 0]
        ref = mx.simulate_batch(arm, s0, params={"mp_mass": mp}, controls=ctl, threads=1, **kw)
        tr = mx.simulate_batch(arm, s0, params={"mp_mass": mp}, controls=ctl, threads=2, **kw)
        for f in ("q", "qd", "activation", "fiber", "tendon_force"):
            tol = 1e-13 if "accuracy" not in kw else 1e-12 if f == "q" else 1e-9
            np.testing.assert_allclose(np.asarray(getattr(tr, f)), np.asarray(getattr(ref, f)), rtol=tol,
                                       atol=1e-300, err_msg=f"{f}, 2 threads, {kw}")
        if ref.stats is not None:
            for f in ref.stats._fields if hasattr(ref.stats, "_fields") else vars(ref.stats):
                np.testing.assert_array_equal(np.asarray(getattr(tr.stats, f)), np.asarray(getattr(ref.stats, f)))
        assert float(np.abs(ref.q[:, -1] - ref.q[:, 0]).max()) > 1e-3      # the arm moves
    assert mx.batch.cpu_threads(None, 1, 1) == 1 and mx.batch.cpu_threads(8, 3, 1) == 3
    assert mx.batch.cpu_threads(None, mx.batch.MIN_CHUNK - 1, 1) == 1        # small batches: one program
    assert mx.batch.cpu_threads(4, 10, 2) == 1                             # several devices: sharded instead
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ValueError, match="threads"):
            mx.simulate_batch(arm, s0, controls=u, dt=5e-4, n_steps=n, threads=bad)
