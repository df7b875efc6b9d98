"""Adaptive (error-controlled) forward integration (issue 11: ``simulate(..., accuracy=…)``).

Oracles: the closed-form motion of a rigid pendulum (Jacobi elliptic functions), OpenSim 4.6's
Manager at accuracy 1e-9 on Tug_of_War_Millard (muscles: activation and fibre states), one-by-one
``simulate`` for batches, central differences for gradients, and a counting callback for the
reported derivative evaluations.
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.special import ellipj

import musculax as mx
import musculax.integrators as integrators
from musculax.errors import IntegrationError
from musculax.io.storage import Storage, write_storage

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_forward_opensim import MODELS, columns, knots, opensim_run, patterns  # noqa: E402

G, D, I_COM = 9.81, 1.0, 0.1          # gravity m/s², pivot–COM distance m, COM inertia kg·m² (mass 1 kg)
W0 = np.sqrt(G * D / (I_COM + D ** 2))  # small-oscillation frequency, rad/s
TH0, DT, N = 1.0, 0.05, 40               # amplitude rad (far from linear), save interval s, intervals


@pytest.fixture(scope="module")
def pendulum():
    b = mx.ModelBuilder(gravity=(0.0, -G, 0.0))
    b.add_body(mx.Body("link", 1.0, (0.0, -D, 0.0), (I_COM, I_COM, I_COM, 0, 0, 0)))
    b.add_joint(mx.Joint("hinge", "revolute", "ground", "link", coordinates=["theta"]))
    return b.build()


def exact(t):
    """θ(t) released from rest at TH0: sin(θ/2) = k cd(ω₀t | k²), k = sin(TH0/2)."""
    k = np.sin(TH0 / 2)
    _, cn, dn, _ = ellipj(W0 * np.asarray(t), k ** 2)
    return 2 * np.arcsin(k * cn / dn)


def start(q=TH0, qd=0.0):
    return mx.State(jnp.array([q]), jnp.array([qd]))


def test_pendulum_error_follows_accuracy(pendulum):
    """Max |θ − θ_exact| over the 41 save times falls with the requested accuracy and stays within
    2× of it (measured 0.3–0.7×: a global error, so not bounded by the per-step tolerance, but the
    controller keeps it proportional); the trajectory keeps the fixed-step shape and times."""
    t = DT * np.arange(N + 1)
    errs = []
    for acc in (1e-4, 1e-6, 1e-8, 1e-10):
        tr = mx.simulate(pendulum, start(), dt=DT, n_steps=N, accuracy=acc)
        assert tr.q.shape == (N + 1, 1) and tr.qd.shape == (N + 1, 1)
        np.testing.assert_allclose(np.asarray(tr.t), t, rtol=0, atol=1e-15)
        assert float(tr.q[0, 0]) == TH0
        err = float(np.abs(np.asarray(tr.q[:, 0]) - exact(t)).max())
        assert err < 2 * acc, (acc, err)
        st = tr.stats
        assert int(st.n_accepted) >= 1 and float(st.t_reached) == pytest.approx(DT * N, abs=1e-12)
        errs.append((err, int(st.n_evals)))
    for (e0, n0), (e1, n1) in zip(errs, errs[1:]):
        assert e1 < e0 / 30 and n1 > n0   # 100× tighter accuracy: measured 44–123× smaller error, more work


def test_counted_evaluations_and_jumps(pendulum, monkeypatch):
    """``stats.n_evals`` equals the evaluations the compiled program makes (a callback counts them):
    1 + 6 per attempted Tsit5 step, + 1 per save time when inputs are held per interval (the solver
    is told they jump there, and restarts its first-same-as-last stage)."""
    count = [0]
    plain = integrators._derivative

    def counted(model, state, tau, t, controls):
        jax.debug.callback(lambda t: count.__setitem__(0, count[0] + 1), t)
        return plain(model, state, tau, t, controls)

    monkeypatch.setattr(integrators, "_derivative", counted)
    # this program (held torque, N intervals) is traced here first, with the counter; the one-by-one
    # runs of test_batch_equals_one_by_one_and_held_inputs reuse it (the callback then counts nothing
    # anyone reads), which saves a compile
    tau = 0.3 * np.cos(np.arange(N))[:, None]
    tr = mx.simulate(pendulum, start(), tau, dt=DT, n_steps=N, accuracy=1e-7)
    jax.block_until_ready(tr.q)
    st = tr.stats
    assert int(st.n_evals) == count[0] == 1 + 6 * (int(st.n_accepted) + int(st.n_rejected)) + (N - 1)
    assert int(st.n_accepted) >= N   # a held input jumps at every save time: no step straddles one


def test_gradient_matches_central_differences(pendulum):
    """d/d(θ₀, θ̇₀, gravity) of a loss on the whole saved trajectory, reverse mode through diffrax's
    checkpointed loop, against central differences (h = 1e-6) to 1e-6 relative. The controller's
    step sizes carry no gradient (diffrax stops it), so autodiff differentiates the scheme on the
    step sequence taken, while a difference quotient also sees the steps move with the inputs; the
    two differ by about the accuracy-controlled error (~1e-10 here; measured 2e-10 relative with an
    integral-only controller), and
    a flipped accept/reject decision would move the quotient by ~accuracy / h = 1e-4: 1e-6 is
    between the two and catches a wrong derivative."""
    def loss(x):
        m = dataclasses.replace(pendulum, gravity=jnp.array([0.0, -x[2], 0.0]))
        tr = mx.simulate(m, mx.State(x[:1], x[1:2]), dt=DT, n_steps=N, accuracy=1e-10)
        return jnp.sum(jnp.sin(tr.q[:, 0]) * jnp.linspace(0.0, 1.0, N + 1)) + jnp.sum(tr.qd[-1] ** 2)

    x = jnp.array([TH0, 0.3, G])
    g = np.asarray(jax.grad(loss)(x))
    h = 1e-6   # the differences run test_pendulum_error_follows_accuracy's compiled program
    fd = np.array([(loss(x.at[i].add(h)) - loss(x.at[i].add(-h))) / (2 * h) for i in range(3)])
    np.testing.assert_allclose(g, fd, rtol=1e-6)
    assert np.all(np.abs(fd) > 1e-2)   # every direction matters: the check is not vacuous


def test_bad_input_is_refused(pendulum):
    for acc in (0.0, -1e-3, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="accuracy must be a positive finite number"):
            mx.simulate(pendulum, start(), dt=DT, n_steps=N, accuracy=acc)
    for fixed in ("rk4", "semi_implicit_euler"):
        with pytest.raises(ValueError, match="accuracy applies to the adaptive integrators"):
            mx.simulate(pendulum, start(), dt=DT, n_steps=N, integrator=fixed, accuracy=1e-6)
        with pytest.raises(ValueError, match="max_steps applies"):
            mx.simulate(pendulum, start(), dt=DT, n_steps=N, integrator=fixed, max_steps=10)
    with pytest.raises(ValueError, match="max_steps must be a positive integer"):
        mx.simulate(pendulum, start(), dt=DT, n_steps=N, accuracy=1e-6, max_steps=0)
    with pytest.raises(ValueError, match="accuracy applies"):
        mx.simulate_batch(pendulum, mx.State(jnp.ones((2, 1)), jnp.zeros((2, 1))), dt=DT, n_steps=N,
                          integrator="rk4", accuracy=1e-6)


def test_exhausted_steps_name_the_time(pendulum):
    """A non-finite torque after 0.5 s: every step is rejected until ``max_steps``, then an
    IntegrationError names the time reached, on the host and from inside a caller's jit; never a
    trajectory of unreached (inf/NaN) states."""
    bad = lambda t, q, qd: jnp.where(t > 0.5, jnp.nan, 0.0) * jnp.ones(1)  # noqa: E731
    with pytest.raises(IntegrationError, match=r"stopped at t = 0\.5\d* s before t_final = 2 s: max_steps = 200") as e:
        mx.simulate(pendulum, start(), bad, dt=DT, n_steps=N, accuracy=1e-6, max_steps=200)
    assert 0.5 <= float(str(e.value).split("t = ")[1].split(" s")[0]) < 0.6
    f = jax.jit(lambda q: mx.simulate(pendulum, mx.State(q, jnp.zeros(1)), bad, dt=DT, n_steps=N, accuracy=1e-6,
                                      max_steps=200).q[-1])
    with pytest.raises(Exception, match=r"stopped at t = 0\.5\d* s before t_final = 2 s"):
        jax.block_until_ready(f(jnp.array([TH0])))


def held_reference(q0, qd0, tau):
    """The pendulum under a torque held per save interval, by SciPy's DOP853 restarted at every save
    time (rtol = atol = 1e-13): states (N+1, 2)."""
    from scipy.integrate import solve_ivp

    ip, mgd = I_COM + D ** 2, G * D
    y, out = np.array([q0, qd0], float), []
    out.append(y)
    for k in range(N):
        sol = solve_ivp(lambda t, y: [y[1], (tau[k] - mgd * np.sin(y[0])) / ip], (k * DT, (k + 1) * DT), y,
                        method="DOP853", rtol=1e-13, atol=1e-13)
        y = sol.y[:, -1]
        out.append(y)
    return np.array(out)


def test_batch_equals_one_by_one_and_held_inputs(pendulum):
    """``simulate_batch`` with per-trajectory initial states and torques held per save interval
    (n_steps, nq): each trajectory takes its own steps, and states and stats equal one-by-one
    ``simulate`` runs. The held torque is honoured: against SciPy's DOP853 restarted at every jump
    (tolerance 1e-13) the adaptive run at accuracy 1e-9 is within 1e-8 (without ``jump_ts`` steps
    would straddle the jumps and lose the pair's order)."""
    rng = np.random.default_rng(3)
    B = 3
    q0, qd0 = rng.uniform(0.2, 1.2, (B, 1)), rng.normal(size=(B, 1))
    tau = 2.0 * np.sign(rng.normal(size=(B, N, 1)))
    tb = mx.simulate_batch(pendulum, mx.State(q0, qd0), tau, dt=DT, n_steps=N, accuracy=1e-9)
    assert tb.q.shape == (B, N + 1, 1) and tb.stats.n_evals.shape == (B,)
    for b in range(B):
        one = mx.simulate(pendulum, mx.State(q0[b], qd0[b]), tau[b], dt=DT, n_steps=N, accuracy=1e-9)
        np.testing.assert_allclose(np.asarray(tb.q[b]), np.asarray(one.q), rtol=0, atol=1e-12)
        np.testing.assert_allclose(np.asarray(tb.qd[b]), np.asarray(one.qd), rtol=0, atol=1e-12)
        assert int(tb.stats.n_evals[b]) == int(one.stats.n_evals)
        ref = held_reference(q0[b, 0], qd0[b, 0], tau[b, :, 0])
        assert float(np.abs(np.asarray(tb.q[b, :, 0]) - ref[:, 0]).max()) < 1e-8
        assert float(np.abs(np.asarray(tb.qd[b, :, 0]) - ref[:, 1]).max()) < 1e-7
    assert len({int(n) for n in tb.stats.n_accepted}) > 1   # the trajectories did step differently


@pytest.fixture(scope="module")
def tug(tmp_path_factory):
    """Tug_of_War_Millard (two elastic-tendon Millard muscles on a slider): OpenSim's Manager at
    accuracy 1e-9 every 10 ms over 0.5 s under piecewise-linear controls (constant and 3 Hz sine),
    with the same controls as a ``.sto`` for musculax."""
    path = MODELS / "Tug_of_War_Millard.osim"
    model = mx.load_osim(path, warn=False)
    T, out = 0.5, {}
    for kind, values in patterns(model.n_actuators, 0.2, 0.8, T).items():
        _, labels, Y = opensim_run(path, values, T)
        sto = tmp_path_factory.mktemp("ctl") / f"{kind}.sto"
        write_storage(sto, Storage(["controls", "version=1", "inDegrees=no"], ["time", *model.actuator_names],
                                   np.column_stack([knots(T), values])))
        out[kind] = (str(sto), columns(model, labels, Y))
    return model, out


def test_muscles_match_opensim_manager(tug):
    """Muscle-driven (activation and fibre states, tendon forces out): at accuracy 1e-10 the adaptive
    run agrees with OpenSim's Manager (accuracy 1e-9) at every 10 ms output to 1e-8 in q (m) and fibre
    length (m). Activation: 1e-8 under constant excitations; under the sine, 3e-7: first-order
    activation switches its time constant where excitation crosses activation (a kink in ȧ), so
    local errors there converge at low order (measured 6e-8; OpenSim's own run is 2.7e-8 from
    RK4 at 0.1 ms there)."""
    model, runs = tug
    for kind, (sto, (q, qd, a, fl)) in runs.items():
        s0 = mx.State(q[0], qd[0], a[0], fl[0])
        tr = mx.simulate(model, s0, dt=0.01, n_steps=50, controls=sto, accuracy=1e-10)
        eq, ea, ef = (float(np.abs(np.asarray(x) - y).max()) for x, y in ((tr.q, q), (tr.activation, a), (tr.fiber, fl)))
        print(f"\nTug_of_War_Millard {kind}: accuracy 1e-10, max |Δq| {eq:.1e} m, |Δa| {ea:.1e}, "
              f"|Δfibre| {ef:.1e} m; {int(tr.stats.n_evals)} evaluations")
        assert float(np.abs(q[-1] - q[0]).max()) > 1e-3   # the muscles do move the block
        assert eq < 1e-8 and ef < 1e-8 and ea < (1e-8 if kind == "constant" else 3e-7), (kind, eq, ea, ef)
        assert tr.tendon_force.shape == (51, 2) and np.all(np.isfinite(np.asarray(tr.tendon_force)))
        assert np.all(np.asarray(tr.tendon_force) > 0)


def test_loose_accuracy_picks_bosh3_for_muscle_driven_runs(tug, pendulum):
    """``accuracy`` alone picks Bosh3 for a muscle-driven run at 1e-5 and looser (there the step is
    stability-bound and Bosh3 takes fewer evaluations: integrators/adaptive.py), Tsit5 tighter and
    without a muscle state: the default run is the named pair's, step for step."""
    from musculax.integrators import check_run

    model, runs = tug
    sto, (q, qd, a, fl) = runs["constant"]
    s0 = mx.State(q[0], qd[0], a[0], fl[0])

    def run(**kw):
        return mx.simulate(model, s0, dt=0.01, n_steps=50, controls=sto, **kw)

    for acc, pair in ((1e-3, "bosh3"), (1e-6, "tsit5")):
        d, n = run(accuracy=acc), run(accuracy=acc, integrator=pair)
        assert int(d.stats.n_evals) == int(n.stats.n_evals) and int(d.stats.n_accepted) == int(n.stats.n_accepted)
        np.testing.assert_array_equal(np.asarray(d.q), np.asarray(n.q))
    # Bosh3 at 1e-3 still follows OpenSim's 1e-9 run (measured 1.1e-8 m over the 0.5 s; the bound leaves
    # room for a different step sequence, far below the block's travel)
    print(f"\nTug_of_War_Millard, Bosh3 at accuracy 1e-3: {int(d.stats.n_evals)} evaluations, max |Δq| "
          f"{float(np.abs(np.asarray(d.q) - q).max()):.1e} m")
    assert float(np.abs(np.asarray(d.q) - q).max()) < 1e-6
    d, n = (mx.simulate(pendulum, start(), dt=DT, n_steps=N, accuracy=1e-4, **kw) for kw in ({}, {"integrator": "tsit5"}))
    np.testing.assert_array_equal(np.asarray(d.q), np.asarray(n.q))
    torque_driven = mx.State(s0.q, s0.qd)
    assert [check_run(model, None, 10, acc, None, st)[0]
            for acc, st in ((1e-5, s0), (9.9e-6, s0), (1e-2, torque_driven))] == ["bosh3", "tsit5", "tsit5"]


def test_simulate_command_accuracy(tug, tmp_path, capsys):
    """``musculax simulate … --accuracy A``: adaptive Tsit5, ``--dt`` the output interval (1001 rows
    over 0.5 s), states equal to OpenSim's Manager as in the Python run; bad combinations exit 2."""
    from musculax.cli import main
    from musculax.io.storage import read_storage

    model, runs = tug
    sto, (q, qd, a, fl) = runs["constant"]
    out = tmp_path / "tug.sto"
    start_file = tmp_path / "start.sto"
    from musculax.forward_tool import state_labels
    labels = state_labels(model, {"block_tz": "ground_block"})
    write_storage(start_file, Storage(["start"], ["time", *labels], np.concatenate([[0.0], q[0], qd[0], a[0], fl[0]])[None]))
    # 1000 intervals in 20 chunks of 50: the chunk program is test_muscles_match_opensim_manager's
    argv = ["--no-cache", "simulate", str(MODELS / "Tug_of_War_Millard.osim"), "--controls", sto, "--t-final", "0.5",
            "--dt", "5e-4", "--accuracy", "1e-10", "--initial-states", str(start_file), "-o", str(out)]
    assert main(argv) == 0
    err = capsys.readouterr().err
    assert "tsit5 at accuracy 1e-10:" in err and "derivative evaluations" in err
    st = read_storage(out)
    assert st.data.shape[0] == 1001 and "accuracy=1e-10" in " ".join(st.header)
    np.testing.assert_allclose(st.data[::20, 0], knots(0.5), rtol=0, atol=1e-12)
    assert float(np.abs(st.data[::20, 1] - q[:, 0]).max()) < 1e-8
    for bad, msg in ((["--integrator", "rk4"], "--accuracy chooses an adaptive integrator"),
                     (["--accuracy", "0"], "--accuracy must be a positive number")):
        assert main(argv[:-2] + bad + ["-o", str(out), "-q"]) == 2
        assert msg in capsys.readouterr().err
