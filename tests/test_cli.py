"""The main job runs end to end: the muscle-driven reach moves the arm as the excitations say, and the
demo writes its figure, its animation, its two runs (OpenSim labels) and its controls."""

import subprocess
import sys
import warnings

import jax
import numpy as np
import pytest

import musculax as mx
from musculax.demo import ANIMATION_FPS, DT, GROUPS, REACH, REST_POSE, TONIC, excitations, run_demo
from musculax.io import read_storage
from musculax.viz import read_result

# the demo's step; long enough for the flexion (peak at ≈ 0.6 s) and most of the extension
DURATION = 1.0


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo") / "out"
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", mx.WrapRangeWarning)
        mx.reset_wrap_warnings()
        s = run_demo(out, duration=DURATION, dt=DT, quiet=True)
        jax.effects_barrier()
    model = mx.models.arm(triceps=True)
    runs = {k: read_storage(out / f"arm_reach_{k}.sto") for k in ("inertial", "massless")}
    return dict(out=out, summary=s, caught=caught, model=model, runs=runs)


def _col(st, label):
    return st.data[:, st.labels.index(label)]


def _knot_level(group, t):
    """The excitation the pattern sets for ``group`` at ``t`` s (from REACH's knots)."""
    ts, us = zip(*REACH[group])
    return float(np.interp(t, ts, us, left=TONIC, right=TONIC))


def test_files_are_written_and_labelled_like_opensim(demo):
    out, s, model = demo["out"], demo["summary"], demo["model"]
    # the learned wrap network stays inside its training box over the demo's motion
    assert not [w for w in demo["caught"] if issubclass(w.category, mx.WrapRangeWarning)]
    png = out / "arm_reach.png"
    assert s["figure"] == str(png) and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    import imageio_ffmpeg

    assert s["animation"] == str(out / "arm_reach.mp4")
    with warnings.catch_warnings():  # ffmpeg is exec'ed at once: JAX's fork warning does not apply
        warnings.filterwarnings("ignore", message="os.fork", category=RuntimeWarning)
        reader = imageio_ffmpeg.read_frames(s["animation"])
        meta = next(reader)
        n_frames = sum(1 for _ in reader)
    assert meta["size"] == (960, 480) and n_frames == int(DURATION * ANIMATION_FPS) + 1
    n = int(round(DURATION / DT)) + 1
    for st in demo["runs"].values():
        assert len(st.time) == n and st.time[-1] == pytest.approx(DURATION)
        for m in model.muscle_names:  # OpenSim's state labels, and the tendon forces beside them
            for lab in (f"/forceset/{m}/activation", f"/forceset/{m}/fiber_length", f"/forceset/{m}|tendon_force"):
                assert lab in st.labels
        assert "/jointset/elbow/elbow_flex/value" in st.labels and "/jointset/shoulder/shoulder_flex/speed" in st.labels
    # the viewers read the coordinates and colour every muscle by its activation
    motion = read_result(out / "arm_reach_inertial.sto", model)
    np.testing.assert_allclose(motion.q[0], REST_POSE, atol=1e-12)
    assert np.all(np.isfinite(motion.muscle["activation"]))
    # the controls file holds the pattern, one column per actuator
    ctl = read_storage(out / "arm_reach_controls.sto")
    assert ctl.labels[1:] == list(model.actuator_names)
    np.testing.assert_allclose(ctl.data[:, 1:], excitations(model.actuator_names, ctl.time), atol=1e-12)


def test_the_excitations_move_the_arm(demo):
    s = demo["summary"]
    t = demo["runs"]["inertial"].time
    for label, st in demo["runs"].items():
        el = np.degrees(_col(st, "/jointset/elbow/elbow_flex/value"))
        sh = np.degrees(_col(st, "/jointset/shoulder/shoulder_flex/value"))
        before = t < REACH["flexors"][0][0]
        # the massless arm starts at its rest pose (the inertial arm's lies a few degrees away)
        if label == "massless":
            assert np.ptp(el[before]) < 0.05 and np.ptp(sh[before]) < 0.05
        # flexors over extensors: the elbow flexes past the triceps' wrap onset (≈ 93°); the deltoid lifts
        flex = (t > 0.1) & (t < 0.8)
        assert el[flex].max() > el[0] + 30 and el[flex].max() > 100, label
        assert sh.max() > sh[0] + 30, label
        # extensors over flexors: the elbow extends by more than 50° from its peak by 1 s (the reach), in range
        peak = int(np.argmax(np.where(flex, el, -np.inf)))
        assert el[peak:].min() < el[peak] - 50 and el.min() > 0, label
    tri = s["triceps"]
    assert 0 < tri["wrapped_fraction"] < 1 and tri["max_wrap_lengthening_m"] > 1e-4


def test_activations_follow_the_excitations(demo):
    st_i, st_m = demo["runs"]["inertial"], demo["runs"]["massless"]
    t = st_i.time
    for group, names in GROUPS.items():
        for m in names:
            a = _col(st_i, f"/forceset/{m}/activation")
            assert a[0] == pytest.approx(TONIC)
            # activation dynamics do not depend on the motion: both runs have the same activations
            np.testing.assert_allclose(_col(st_m, f"/forceset/{m}/activation"), a, rtol=0, atol=1e-12)
            # a plateau of the pattern held for ≥ 0.3 s: activation has caught up (time constants 10–40 ms)
            k = np.searchsorted(t, 0.5)
            assert a[k] == pytest.approx(_knot_level(group, 0.49), abs=0.01), m
    # a rising excitation leads its activation
    u, a = _knot_level("flexors", 0.15), _col(st_i, "/forceset/brachialis/activation")[np.searchsorted(t, 0.15)]
    assert TONIC < a < u


def test_inertial_and_massless_muscles_differ_and_energy_is_accounted_for(demo):
    s = demo["summary"]
    assert abs(s["total_mass_kg"] - 3.705) < 1e-9  # 75 kg × (2.71 % + 1.62 % + 0.61 %), de Leva 1996
    assert s["massless_total_mass_kg"] == pytest.approx(s["total_mass_kg"], abs=1e-12)  # "conserve"
    assert s["muscle_mass_kg"] > 0.5
    qi = demo["runs"]["inertial"].data[:, 1:3]
    qm = demo["runs"]["massless"].data[:, 1:3]
    diff = np.degrees(np.abs(qi - qm)).max(0)
    assert np.all(diff > 1.0) and np.all(diff < 30.0)  # muscle mass changes the motion, not its kind
    np.testing.assert_allclose(np.abs(list(s["peak_angle_difference_deg"].values())), diff, rtol=1e-9)
    for label, st in demo["runs"].items():  # the peak tendon forces are those in the result files
        for m, v in s["peak_tendon_force_N"].items():
            assert v[label] == pytest.approx(_col(st, f"/forceset/{m}|tendon_force").max(), rel=1e-12)
    for e in s["energy"].values():
        # the muscles do work of order joules; the work-energy balance closes to far less than that
        assert e["abs_work_J"] > 1.0 and e["max_residual_J"] < 1e-3 * e["abs_work_J"]


def test_cli_help_and_bad_args():
    out = subprocess.run([sys.executable, "-m", "musculax.cli", "demo", "--help"], capture_output=True, text=True)
    assert out.returncode == 0 and "--out" in out.stdout and "reach" in out.stdout
    bad = subprocess.run([sys.executable, "-m", "musculax.cli", "demo", "--dt", "-1"], capture_output=True, text=True)
    assert bad.returncode != 0 and "positive" in bad.stderr
