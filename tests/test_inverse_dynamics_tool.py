"""``musculax id`` against OpenSim 4.6's InverseDynamicsTool on the same motion file.

The motion is a smooth swing of every coordinate inside its range, written by
OpenSim's own ``STOFileAdapter``; OpenSim's tool runs with muscles excluded.
Compared: the filtered pipeline (pad, 6 Hz Butterworth, quintic splines),
the unfiltered one, a non-uniformly sampled file (OpenSim resamples it), the
padded frames OpenSim writes, and — free of OpenSim's 8-decimal output — its
InverseDynamicsSolver at our processed q, q̇, q̈ (1e-8).

leg6dof9musc's patella coordinate is coupled to the knee; musculax eliminates
it, so OpenSim's mobility-space output is reduced with ``J = ∂q_all/∂q``.
Its file is written in radians: OpenSim 4.6's tool converts only coordinates
of motion type "rotational" from degrees, and the coupled patella coordinate
is of type "coupled", so a degree file gives OpenSim a patella angle in
degrees-as-radians (measured here: tens of N·m differences). arm26's file is
in degrees and exercises the conversion.
"""

import os
import warnings
from pathlib import Path

import jax
import numpy as np
import opensim as osim
import pytest

import musculax as mx
from musculax.cli import main
from musculax.dynamics.motion import butter3_filtfilt, pad_reflect, process_coordinates
from musculax.kinematics import coordinates_all
from musculax.validation import coordinate_mobility_map, run_inverse_dynamics_tool

MODELS = Path(__file__).parents[2] / "shared" / "models"
N_FRAMES = 240
DT = 1.0 / 240  # not a binary fraction: OpenSim's uniform-step test sees rounding, as with real files
DROP = 5


def swing(model, times):
    """Each coordinate swings sinusoidally through the middle 60 % of its range (clipped to ±90°/±0.5 m)."""
    lo = np.maximum(np.asarray(model.q_lower), -np.pi / 2)
    hi = np.minimum(np.asarray(model.q_upper), np.pi / 2)
    kinds = mx.io.coordinate_motion_types(model)
    lo = np.where(np.array(kinds) == "translational", np.maximum(lo, -0.5), lo)
    hi = np.where(np.array(kinds) == "translational", np.minimum(hi, 0.5), hi)
    mid, amp = 0.5 * (lo + hi), 0.3 * (hi - lo)
    f = 0.7 + 0.15 * np.arange(model.nq)  # Hz, below the 6 Hz cut-off
    return mid + amp * np.sin(2 * np.pi * f * times[:, None] + np.arange(model.nq))


def write_opensim_motion(path, model, times, q, in_degrees):
    """The motion as OpenSim writes it: all coordinates, dependent ones from the coupler."""
    q_all = np.asarray(jax.vmap(lambda a: coordinates_all(model, a)[0])(q))
    kinds = dict(zip(model.coordinate_names, mx.io.coordinate_motion_types(model)))
    table = osim.TimeSeriesTable()
    table.setColumnLabels(list(model.all_coordinate_names))
    for n, t in enumerate(times):
        row = [np.rad2deg(v) if in_degrees and kinds.get(c) == "rotational" else v
               for c, v in zip(model.all_coordinate_names, q_all[n])]
        table.appendRow(float(t), osim.RowVector([float(v) for v in row]))
    table.addTableMetaDataString("inDegrees", "yes" if in_degrees else "no")
    osim.STOFileAdapter.write(table, str(path))


def opensim_id(model_path, motion, out_dir, name, lowpass):
    return run_inverse_dynamics_tool(model_path, motion, out_dir, name, lowpass)


def reduce_opensim(model, st, rows, q):
    """OpenSim's generalized forces (all coordinates) at ``rows`` → ours, ``τ_q = Jᵀ τ_all``, (n, nq)."""
    cols = []
    for c in model.all_coordinate_names:
        lab = c + "_moment" if c + "_moment" in st.labels else c + "_force"  # OpenSim: coupled → "_force"
        cols.append(st.column(lab)[rows])
    J = np.asarray(jax.vmap(lambda a: coordinates_all(model, a)[1])(q))
    return np.einsum("nij,ni->nj", J, np.stack(cols, -1))


@pytest.fixture(scope="module", params=["arm26", "leg6dof9musc"])
def case(request, tmp_path_factory):
    name = request.param
    path = MODELS / f"{name}.osim"
    d = tmp_path_factory.mktemp(name)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", mx.io.OsimWarning)
        model = mx.load_osim(path)
    times = np.arange(N_FRAMES) * DT
    q = swing(model, times)
    deg = name == "arm26"
    motion = d / "motion.mot"
    write_opensim_motion(motion, model, times, q, in_degrees=deg)
    jitter = times + 0.2 * DT * np.sin(np.arange(N_FRAMES))  # non-uniform: OpenSim resamples
    motion_nu = d / "motion_nonuniform.mot"
    write_opensim_motion(motion_nu, model, jitter, swing(model, jitter), in_degrees=deg)
    cwd = os.getcwd()
    os.chdir(d)  # opensim.log
    try:
        ref = {"lp6": opensim_id(path, motion, d, "os_lp6.sto", 6.0),
               "raw": opensim_id(path, motion, d, "os_raw.sto", -1.0),
               "nu": opensim_id(path, motion_nu, d, "os_nu.sto", 6.0)}
    finally:
        os.chdir(cwd)
    ours = {}
    for key, mot, extra in [("lp6", motion, ["--lowpass", "6"]), ("raw", motion, []),
                            ("nu", motion_nu, ["--lowpass", "6", "--include-padding"]),
                            ("lp6_pad", motion, ["--lowpass", "6", "--include-padding"])]:
        out = d / f"ours_{key}.sto"
        assert main(["id", str(path), str(mot), "-o", str(out), "-q", *extra]) == 0
        ours[key] = mx.io.read_storage(out)
    return dict(name=name, path=path, model=model, times=times, q=q, motion=motion, ref=ref, ours=ours, dir=d)


SETTINGS = {  # our output -> (OpenSim output, motion file, lowpass, padded frames included)
    "lp6": ("lp6", "motion.mot", 6.0, False),
    "raw": ("raw", "motion.mot", None, False),
    "lp6_pad": ("lp6", "motion.mot", 6.0, True),
    "nu": ("nu", "motion_nonuniform.mot", 6.0, True),
}


def _compare(case, key, drop=DROP):
    """Per-coordinate max |ours − OpenSim| / max |OpenSim| over our frames minus ``drop`` at each end."""
    model, ours = case["model"], case["ours"][key]
    ref_key, motion, lowpass, padded = SETTINGS[key]
    ref = case["ref"][ref_key]
    # OpenSim writes its padded frames too; match rows by time (it prints 8 decimals)
    idx = np.searchsorted(np.round(ref.time, 8), np.round(ours.time, 8))
    assert np.max(np.abs(ref.time[idx] - ours.time)) < 1e-8
    # q at those frames, for the coupler's J (OpenSim's and ours agree there to 1e-12)
    t, q = mx.io.read_motion(case["dir"] / motion, model)
    _, qq, _, _, inside = process_coordinates(t, q, lowpass)
    qq = qq if padded else qq[inside]
    sl = slice(drop, len(ours.time) - drop)
    expected = reduce_opensim(model, ref, idx, qq)[sl]
    got = ours.data[sl, 1:]
    return np.max(np.abs(got - expected), 0) / np.max(np.abs(expected), 0)


def test_labels_follow_opensim(case):
    ours, ref = case["ours"]["lp6"], case["ref"]["lp6"]
    assert ours.labels[0] == "time"
    assert set(ours.labels[1:]) <= set(ref.labels[1:])  # same names, minus eliminated coordinates
    assert len(ours.labels) == case["model"].nq + 1


def test_filtered_matches_opensim_id_tool(case):
    err = _compare(case, "lp6")
    assert np.all(err < 1e-6), dict(zip(case["model"].coordinate_names, err))


def test_unfiltered_matches_opensim_id_tool(case):
    err = _compare(case, "raw")
    assert np.all(err < 1e-6), dict(zip(case["model"].coordinate_names, err))


def test_padded_frames_and_resampling_match_opensim(case):
    # with --include-padding every frame OpenSim writes is reproduced, at its times
    for key in ("lp6_pad", "nu"):
        ours, ref = case["ours"][key], case["ref"][key if key == "nu" else "lp6"]
        assert ours.data.shape[0] == ref.data.shape[0]
        assert np.max(np.abs(ours.time - ref.time)) < 1e-8
        err = _compare(case, key, drop=0)
        assert np.all(err < 1e-6), (key, dict(zip(case["model"].coordinate_names, err)))


def test_solver_at_same_kinematics_to_1e8(case):
    """OpenSim's InverseDynamicsSolver at our filtered q, q̇, q̈ (no 8-decimal output in the way)."""
    model = case["model"]
    t, tau, (q, qd, qdd) = mx.inverse_dynamics_motion(
        model, case["times"], case["q"], lowpass_hz=6.0, return_kinematics=True)
    om = osim.Model(str(case["path"]))
    for i in range(om.getMuscles().getSize()):
        om.getMuscles().get(i).set_appliesForce(False)
    s = om.initSystem()
    cs = om.getCoordinateSet()
    nu = s.getNU()
    allc = list(model.all_coordinate_names)
    P = coordinate_mobility_map(om, s, allc)  # coordinate -> mobility
    qa, Ja, qda, qdda = map(np.asarray, jax.vmap(lambda a, b: coordinates_all(model, a, b))(q, qd))
    solver = osim.InverseDynamicsSolver(om)
    for n in range(0, len(t), 7):
        for j, c in enumerate(allc):
            cs.get(c).setValue(s, float(qa[n, j]), False)
            cs.get(c).setSpeedValue(s, float(qda[n, j]))
        om.realizeVelocity(s)
        udot = P @ (Ja[n] @ qdd[n] + qdda[n])
        tv = solver.solve(s, osim.Vector([float(v) for v in udot]))
        ref = (P @ Ja[n]).T @ np.array([tv.get(i) for i in range(nu)])
        assert np.max(np.abs(tau[n] - ref)) <= 1e-8 * np.max(np.abs(ref))


# ---------------------------------------------------------------- pieces and errors
def test_pad_and_filter_pieces():
    t = np.linspace(0.0, 1.0, 101)
    y = np.stack([np.full(101, 2.5), 3 * t - 1, np.sin(2 * np.pi * 6 * t)], -1)
    tp, yp = pad_reflect(t, y, 50)
    assert tp.size == 201 and np.allclose(np.diff(tp), 0.01)
    assert np.allclose(yp[:, 1], 3 * tp - 1)  # odd reflection continues a line exactly
    f, fc = butter3_filtfilt(yp, 0.01, 6.0)
    assert fc == 6.0
    assert np.allclose(f[:, 0], 2.5, atol=1e-12)
    # zero phase: a ramp passes unchanged away from the start-up transients at both ends
    assert np.allclose(f[70:130, 1], yp[70:130, 1], atol=1e-6)
    # forward-backward 3rd-order Butterworth: gain 1/2 at the cut-off
    mid = slice(80, 120)
    assert abs(np.max(np.abs(f[mid, 2])) - 0.5) < 0.03
    _, fc = butter3_filtfilt(yp, 0.01, 80.0)
    assert fc == pytest.approx(49.0)  # above Nyquist: OpenSim's 0.49 fs


def test_processing_reproduces_polynomial_derivatives():
    # a quintic spline with natural ends differentiates a cubic exactly away from the ends
    t = np.arange(60) / 100.0
    q = np.stack([1 + 2 * t - t ** 2 + 0.5 * t ** 3], -1)
    _, qq, qd, qdd, inside = process_coordinates(t, q, None)
    assert inside.all()
    mid = slice(15, 45)
    assert np.allclose(qd[mid, 0], 2 - 2 * t[mid] + 1.5 * t[mid] ** 2, atol=1e-6)
    assert np.allclose(qdd[mid, 0], -2 + 3 * t[mid], atol=1e-4)


def test_bad_motions_are_refused(case, tmp_path, capsys):
    model = case["model"]
    t, q = case["times"], case["q"].copy()
    q[17, 1] = np.nan
    with pytest.raises(mx.MotionError, match=rf"row 17.*{model.coordinate_names[1]}"):
        mx.inverse_dynamics_motion(model, t, q)
    q = case["q"].copy()
    q[33, 0] = float(model.q_upper[0]) + 0.1
    with pytest.raises(mx.MotionError, match=rf"row 33.*{model.coordinate_names[0]}.*range"):
        mx.inverse_dynamics_motion(model, t, q)
    assert mx.inverse_dynamics_motion(model, t, q, check_ranges=False)[1].shape == q.shape
    # through the CLI: a missing column is an error naming it, exit status 2
    st = mx.io.read_storage(case["motion"])
    drop = st.labels.index(model.coordinate_names[-1])
    keep = [i for i in range(len(st.labels)) if i != drop]
    bad = tmp_path / "missing.mot"
    mx.io.write_storage(bad, mx.io.Storage(st.header, [st.labels[i] for i in keep], st.data[:, keep]))
    assert main(["id", str(case["path"]), str(bad), "-o", str(tmp_path / "x.sto")]) == 2
    assert model.coordinate_names[-1] in capsys.readouterr().err
    assert not (tmp_path / "x.sto").exists()


def test_muscle_mass_options_through_cli(case, tmp_path):
    base = case["ours"]["lp6"]
    out = {}
    # arm26 with inertial muscles compiles its exact-mode wrapped mass points, TRIlong's three wraps
    # included, for many minutes (docs/BENCHMARKS.md): its massive options are left to the leg (the
    # same code path); the wrapped muscles' inertia is checked on small models in
    # test_wrapping_muscles.py
    opts = ("0",) if case["name"] == "arm26" else ("0", "0.8", "physiological", "physiological added")
    for opt in opts:
        p = tmp_path / f"{opt.replace(' ', '_')}.sto"
        mass, *policy = opt.split()
        assert main(["id", str(case["path"]), str(case["motion"]), "-o", str(p), "-q", "--lowpass", "6",
                     "--muscle-mass", mass] + (["--mass-policy", *policy] if policy else [])) == 0
        out[opt] = mx.io.read_storage(p).data
    assert np.array_equal(out["0"], base.data)  # fraction 0 is the massless model, exactly
    for opt in opts[1:]:
        rel = np.max(np.abs(out[opt][:, 1:] - base.data[:, 1:])) / np.max(np.abs(base.data[:, 1:]))
        assert rel > 1e-3, opt
    if "physiological" in out:  # added puts the muscles' weight on top: a much larger change than conserve
        rel = {o: np.max(np.abs(out[o][:, 1:] - base.data[:, 1:])) for o in ("physiological", "physiological added")}
        assert rel["physiological added"] > 2 * rel["physiological"], rel
    # a fraction conserves by construction: asking to add it is refused (exit status 2)
    assert main(["id", str(case["path"]), str(case["motion"]), "-o", str(tmp_path / "x.sto"), "-q",
                 "--muscle-mass", "0.5", "--mass-policy", "added"]) == 2
