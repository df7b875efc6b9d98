"""Muscle-driven forward simulation against OpenSim 4.6's Manager (issue 11 §3, "How it is checked").

Zero muscle mass, the same initial state (OpenSim's, after ``equilibrateMuscles``), the same
controls: a piecewise-linear table given to musculax as a controls ``.sto`` file and to OpenSim
as a ``PrescribedController`` of ``PiecewiseLinearFunction`` s with the same knots, so both
integrate exactly the same input. Two excitation patterns per model: constant (different per
muscle) and time-varying (a 3 Hz sine per muscle sampled every 10 ms). OpenSim integrates at
accuracy 1e-9; musculax with RK4 at a fixed step DT = 1e-4 s (arm26: adaptive, below), over 0.5 s (leg6dof9musc 0.3 s,
see CASES).

Tolerances: coordinates 1e-5 (rad or m) RMS as the issue asks; activations and fibre lengths
1e-5 RMS likewise. Measured here (2026-12-15; ``pytest -s`` prints them), constant / sine:
Tug_of_War_Millard q 3e-11 / 1.2e-10 m, activation 6e-11 / 4e-9, fibre 3e-11 / 1.3e-10 m RMS;
leg6dof9musc q 1.7e-8 / 3.3e-8 rad, activation 4e-12 / 6e-9, fibre 8e-10 / 1.6e-9 m RMS. The equilibrium
(musculax's ``initial_state`` vs OpenSim's ``equilibrateMuscles``) is checked to 1e-6 relative.

arm26 (Thelen, wrapped paths; excitations 0.05 … 0.3 from q = (0, 0.7) rad, which keep the elbow
inside 0 … 2.27 rad over 0.5 s) is checked with adaptive stepping (``accuracy=1e-8``, Tsit5), for
two reasons measured 2026-12-15:

* Its wrapped muscles pull as OpenSim's do (``wrap_forces="opensim"``, load_osim's default:
  tension along the straight pieces, tangent points fixed on the wrap body;
  tests/test_wrap_forces.py). With ``"virtual_work"`` (τ = −(∂L/∂q)ᵀ T) the runs part by 1.4e-3 /
  4.8e-3 rad RMS over 0.5 s: OpenSim's moment arms are not the derivative of its own length (up to
  2.6e-4 m on BIClong's ellipsoid).
* OpenSim's TRIlong moment arm jumps by 7.8 mm at elbow ≈ 1.29 rad (its three-wrap path switches;
  musculax reproduces the jump), which the constant case crosses at t ≈ 0.23 s. A fixed step
  crosses it with a first-order error: RK4 at dt = 1e-4 / 5e-5 / 2.5e-5 s gives 5.4e-4 / 1.1e-5 /
  ~5e-6 rad RMS (20 000 steps at ~5 ms). The error-controlled step resolves it: accuracy 1e-8 takes
  3295 evaluations, q 3.6e-8 rad RMS (sine: 3925, 9e-7 rad).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import opensim as osim
import pytest

import musculax as mx
from musculax.io.storage import Storage, read_storage, write_storage

MODELS = Path(__file__).resolve().parents[1] / ".." / "shared" / "models"
DT, DT_OUT = 1e-4, 0.01
#: model: (duration s, excitation range). leg6dof9musc falls freely (no ground) and its knee soon
#: extends past its range (0.1745 rad). Beyond it OpenSim's MovingPathPoints (rect_fem_r, vas_int_r)
#: hold their location (coordinate clamped) but OpenSim's lengthening speed still moves them
#: (checked: L, moment arms and the skeleton's q̈ agree there, L̇ of those two muscles differs by up
#: to 0.09 m/s), so the fibre states part; musculax keeps L̇ = J_Lq q̇. The case runs with low
#: excitations for 0.3 s, inside every range.
CASES = {"Tug_of_War_Millard": (0.5, 0.2, 0.8), "leg6dof9musc": (0.3, 0.01, 0.1), "arm26": (0.5, 0.05, 0.3)}
#: arm26 starts with the elbow at 0.7 rad and runs with adaptive steps (module docstring)
DEFAULTS = {"arm26": {"r_elbow_flex": 0.7}}
ACCURACY = {"arm26": 1e-8}


def knots(T):
    return np.linspace(0.0, T, int(round(T / DT_OUT)) + 1)


def patterns(n, lo=0.2, hi=0.8, T=0.5):
    """``{name: values (K, n)}`` at KNOTS: constant (``lo`` … ``hi`` over the actuators) and
    time-varying (3 Hz sines between ``lo`` and ``hi``, phases spread over the actuators)."""
    t = knots(T)
    const = np.tile(lo + (hi - lo) * np.arange(n) / max(n - 1, 1), (len(t), 1))
    phase = np.linspace(0.0, np.pi, n)
    sine = 0.5 * (lo + hi) + 0.5 * (hi - lo) * np.sin(2 * np.pi * 3.0 * t[:, None] + phase[None, :])
    return {"constant": const, "sine": sine}


def opensim_run(path, values, T=0.5, defaults=None):
    """OpenSim's states every DT_OUT s under piecewise-linear controls ``values`` (K, n_act), from the model's
    default coordinate values (``defaults``: ``{coordinate: value}`` overriding them)."""
    m = osim.Model(str(path))
    for c, v in (defaults or {}).items():
        m.getCoordinateSet().get(c).setDefaultValue(v)
    pc = osim.PrescribedController()
    acts = m.getActuators()
    names = [acts.get(i).getName() for i in range(acts.getSize())]
    for i, n in enumerate(names):
        pc.addActuator(acts.get(i))
        f = osim.PiecewiseLinearFunction()
        for t, v in zip(knots(T), values[:, i]):
            f.addPoint(float(t), float(v))
        pc.prescribeControlForActuator(n, f)
    m.addController(pc)
    s = m.initSystem()
    m.equilibrateMuscles(s)
    svn = m.getStateVariableNames()
    labels = [svn.get(i) for i in range(svn.getSize())]
    rows = [[m.getStateVariableValue(s, lab) for lab in labels]]
    mgr = osim.Manager(m)
    mgr.setIntegratorAccuracy(1e-9)
    mgr.initialize(s)
    for t in np.arange(1, int(round(T / DT_OUT)) + 1) * DT_OUT:
        s = mgr.integrate(float(t))
        rows.append([m.getStateVariableValue(s, lab) for lab in labels])
    return names, labels, np.array(rows)


def columns(model, labels, Y):
    """OpenSim's (q, activation, fibre length) columns in musculax's order."""
    ms = model.muscles
    value = {c: next(lab for lab in labels if lab.endswith(f"/{c}/value")) for c in model.coordinate_names}
    q = np.stack([Y[:, labels.index(value[c])] for c in model.coordinate_names], 1)
    qd = np.stack([Y[:, labels.index(value[c][:-len("value")] + "speed")] for c in model.coordinate_names], 1)
    if ms is None:
        return q, qd, None, None
    a = np.stack([Y[:, labels.index(f"/forceset/{n}/activation")] for n in ms.names], 1)
    fl = np.stack([Y[:, labels.index(f"/forceset/{ms.names[i]}/fiber_length")] for i in ms.state_muscles], 1)
    return q, qd, a, fl


def rms(x):
    return float(np.sqrt(np.mean(np.asarray(x) ** 2, 0)).max())


MODEL_NAMES = ["Tug_of_War_Millard", "leg6dof9musc", "arm26"]


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_forward_matches_opensim_manager(name, tmp_path):
    path = MODELS / f"{name}.osim"
    model = mx.load_osim(path, warn=False)
    T, lo, hi = CASES[name]
    n_steps, stride = int(round(T / DT)), int(round(DT_OUT / DT))
    for kind, values in patterns(model.n_actuators, lo, hi, T).items():
        names, labels, Y = opensim_run(path, values, T, DEFAULTS.get(name))
        assert tuple(names) == model.actuator_names
        q, qd, a, fl = columns(model, labels, Y)
        assert np.all((q >= np.asarray(model.q_lower)) & (q <= np.asarray(model.q_upper))), "left a range"
        # musculax's initial state from OpenSim's q, q̇ and activation: the fibres equilibrated alike
        s0 = mx.initial_state(model, q[0], qd[0], a[0])
        np.testing.assert_allclose(s0.fiber, fl[0], rtol=1e-6)
        ctl = tmp_path / f"{kind}.sto"
        write_storage(ctl, Storage(["controls", "version=1", "inDegrees=no"], ["time", *model.actuator_names],
                                   np.column_stack([knots(T), values])))
        s0 = mx.State(q[0], qd[0], a[0], fl[0])
        if name in ACCURACY:   # states every DT_OUT, error-controlled steps in between
            tr = mx.simulate(model, s0, dt=DT_OUT, n_steps=len(q) - 1, controls=str(ctl), accuracy=ACCURACY[name],
                             outputs=False)   # (no tendon forces: their evaluation would compile another copy)
            how, stride = f"Tsit5 accuracy {ACCURACY[name]} ({int(tr.stats.n_evals)} evaluations)", 1
        else:
            tr = mx.simulate(model, s0, dt=DT, n_steps=n_steps, controls=str(ctl))
            how = f"RK4 dt={DT}"
        eq, ea, ef = (rms(np.asarray(x)[::stride] - y) for x, y in ((tr.q, q), (tr.activation, a), (tr.fiber, fl)))
        moved = float(np.abs(q[-1] - q[0]).max())
        print(f"\n{name} {kind}: {how} over {T} s; coordinate RMS {eq:.2e} (moved {moved:.3g}), "
              f"activation RMS {ea:.2e}, fibre length RMS {ef:.2e} m")
        assert moved > 1e-3  # the muscles do move the model
        assert eq < 1e-5 and ea < 1e-5 and ef < 1e-5, (kind, eq, ea, ef)


def test_coordinate_actuators_match_opensim(tmp_path):
    """double_pendulum's two CoordinateActuators (ideal torques ``optimal_force · u``) under the
    same piecewise-linear controls as OpenSim's (unbounded: values beyond ±1 are not clipped)."""
    path = MODELS / "double_pendulum.osim"
    model = mx.load_osim(path, warn=False)
    assert model.actuator_names == ("Torq1", "Torq2") and model.muscles is None
    T = 0.5
    t = knots(T)
    values = np.column_stack([2.0 * np.sin(2 * np.pi * t), -1.5 + t])
    names, labels, Y = opensim_run(path, values, T)
    q, qd, _, _ = columns(model, labels, Y)
    ctl = tmp_path / "torques.sto"
    write_storage(ctl, Storage(["controls"], ["time", "Torq1", "Torq2"], np.column_stack([t, values])))
    tr = mx.simulate(model, mx.State(q[0], qd[0]), dt=DT, n_steps=int(round(T / DT)), controls=str(ctl))
    free = mx.simulate(model, mx.State(q[0], qd[0]), dt=DT, n_steps=int(round(T / DT)))
    stride = int(round(DT_OUT / DT))
    err = rms(np.asarray(tr.q)[::stride] - q)
    print(f"\ndouble_pendulum: RK4 dt={DT} over {T} s; coordinate RMS {err:.2e}")
    assert err < 1e-5
    assert rms(np.asarray(free.q)[::stride] - q) > 1e-2  # the torques matter


def test_simulate_command_writes_states_opensim_reads(tmp_path, capsys):
    from musculax.cli import main

    out = tmp_path / "tug.sto"
    model_path = str(MODELS / "Tug_of_War_Millard.osim")
    argv = ["--no-cache", "simulate", model_path, "--excitation", "RightMuscle=0.6", "--excitation", "LeftMuscle=0.2",
            "--t-final", "0.02", "--dt", "1e-4", "-o", str(out), "-q"]
    assert main(argv) == 0
    table = osim.TimeSeriesTable(str(out))
    labels = list(table.getColumnLabels())
    assert labels == ["/jointset/ground_block/block_tz/value", "/jointset/ground_block/block_tz/speed",
                      "/forceset/RightMuscle/activation", "/forceset/LeftMuscle/activation",
                      "/forceset/RightMuscle/fiber_length", "/forceset/LeftMuscle/fiber_length"]
    assert table.getNumRows() == 201
    # the state labels are OpenSim's own: the model accepts every one of them
    m = osim.Model(model_path)
    s = m.initSystem()
    for lab in labels:
        m.getStateVariableValue(s, lab)
    z = table.getDependentColumn(labels[0]).to_numpy()
    assert z[0] == 0.0 and z[-1] != 0.0
    forces = osim.TimeSeriesTable(str(tmp_path / "tug_tendon_forces.sto"))
    assert list(forces.getColumnLabels()) == ["RightMuscle", "LeftMuscle"] and forces.getNumRows() == 201
    T = forces.getRowAtIndex(200).to_numpy()
    assert T[0] > T[1] > 0  # the more excited muscle pulls harder
    # a second run from a states file: its first row is the start
    last = tmp_path / "last.sto"
    st = read_storage(out)
    write_storage(last, Storage(st.header, st.labels, st.data[-1:]))
    again = tmp_path / "again.sto"
    assert main(argv[:-3] + ["--initial-states", str(last), "-o", str(again), "-q"]) == 0
    np.testing.assert_array_equal(read_storage(again).data[0, 1:], st.data[-1, 1:])
    assert main(argv[:-3] + ["--excitation", "Biceps=0.1", "-o", str(out), "-q"]) == 2
    assert "unknown actuator 'Biceps'" in capsys.readouterr().err
