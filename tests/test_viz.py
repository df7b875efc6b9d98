"""Drawing without OpenSim's wrapped models: meshes, result files, plots, the viewer, bad input (fast)."""

import os
import shutil
import socket
import subprocess
import sys
import urllib.request
import warnings

import numpy as np
import pytest

import musculax as mx
from musculax.errors import MotionError
from musculax.io import Storage, write_motion, write_storage
from musculax.viz import MeshError, VizWarning, animate, plot_storage, read_mesh, read_result
from musculax.viz.geometry import body_parts, model_visuals
from musculax.viz.results import Motion
from musculax.viz.scene import evaluate

MODELS = os.path.join(os.path.dirname(__file__), "..", "..", "shared", "models")
ARM26 = os.path.join(MODELS, "arm26.osim")
PENDULUM = os.path.join(MODELS, "double_pendulum.osim")


def cli(*args):
    env = dict(os.environ, MUSCULAX_CACHE_DIR="")  # no persistent compile cache from the tests
    return subprocess.run([sys.executable, "-m", "musculax.cli", *args], capture_output=True, text=True, env=env,
                          timeout=600)


def error_lines(stderr, prog):
    return [ln for ln in stderr.splitlines() if ln.startswith(f"{prog}: error:")]


# ------------------------------------------------------------------ meshes
def test_arm26_meshes_resolve_to_bodies():
    vis = model_visuals(ARM26)
    files = {v.file: v.body for v in vis}
    assert files["arm_r_humerus.vtp"] == "r_humerus" and files["ground_ribs.vtp"] == "base"
    assert len(vis) == 36 and all(v.kind == "mesh" for v in vis)
    v, f = read_mesh(os.path.join(MODELS, "Geometry", "arm_r_humerus.vtp"))
    assert v.shape == (309, 3) and f.shape == (588, 3) and f.max() < len(v)
    assert 0.25 < np.ptp(v[:, 1]) < 0.35  # the humerus is ≈ 0.3 m long (metres in the file)


@pytest.mark.filterwarnings("ignore::musculax.io.OsimWarning")  # its two actuators are not loaded
def test_pendulum_meshes_scaled_on_offset_frames_and_a_damaged_mesh(tmp_path):
    d = tmp_path / "pendulum"
    (d / "Geometry").mkdir(parents=True)
    shutil.copy(PENDULUM, d / "model.osim")
    shutil.copy(os.path.join(MODELS, "Geometry", "sphere.vtp"), d / "Geometry" / "sphere.vtp")
    (d / "Geometry" / "cylinder.vtp").write_text("<VTKFile type='PolyData'> not really </VTKFile>")
    with pytest.raises(MeshError, match="cylinder.vtp"):
        read_mesh(d / "Geometry" / "cylinder.vtp")
    m = mx.load_osim(d / "model.osim")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        parts = body_parts(m, d / "model.osim")
    msgs = [str(w.message) for w in caught if issubclass(w.category, VizWarning)]
    assert len(msgs) == 1 and "cylinder.vtp" in msgs[0] and "cannot read" in msgs[0] and "rod1, rod2" in msgs[0]
    labels = [p.label for p in parts]
    # both bodies keep their (scaled) spheres and get a simple shape for the unreadable rod mesh
    assert labels.count("sphere.vtp") == 2 and labels.count("fallback") == 2
    sphere = [p for p in parts if p.label == "sphere.vtp"][0]
    assert np.ptp(sphere.vertices, 0).max() < 0.5 * np.ptp(read_mesh(d / "Geometry" / "sphere.vtp")[0], 0).max()


# ----------------------------------------------------------------- results
def test_result_in_degrees_or_radians_and_activation_columns(tmp_path):
    m = mx.models.arm()
    t = np.linspace(0, 1, 11)
    q = np.stack([0.5 * t, 1.0 + t], 1)
    write_motion(tmp_path / "deg.mot", m, t, q, in_degrees=True)
    write_motion(tmp_path / "rad.mot", m, t, q, in_degrees=False)
    a, b = read_result(tmp_path / "deg.mot", m), read_result(tmp_path / "rad.mot", m)
    np.testing.assert_allclose(a.q, q, atol=1e-12)
    np.testing.assert_allclose(b.q, q, atol=1e-12)
    labels = ["time", "/jointset/shoulder/shoulder_flex/value", "/jointset/elbow/elbow_flex/value",
              "/forceset/brachialis/activation", "biceps_long|tendon_force"]
    write_storage(tmp_path / "states.sto", Storage(["s", "inDegrees=no"], labels,
                                                    np.column_stack([t, q, 0.3 + 0 * t, 100 * t])))
    r = read_result(tmp_path / "states.sto", m)
    i = m.muscle_names.index("brachialis")
    assert np.allclose(r.muscle["activation"][:, i], 0.3) and np.isnan(r.muscle["activation"][:, 0]).all()
    assert np.allclose(r.muscle["tendon_force"][:, m.muscle_names.index("biceps_long")], 100 * t)
    s = r.resample(fps=25, speed=0.5)  # ⌊1 s · 25 / 0.5⌋ + 1 frames
    assert len(s.t) == 51 and np.isclose(s.t[-1], 1.0)


def test_path_samples_hold_the_mass_points():
    """The drawn path is sampled through the mass-point contract: the model's own points come out equal."""
    m = mx.models.arm(triceps=True, wrap_mode="exact")
    q = np.array([[0.3, 0.4], [0.8, 2.2]])
    fr = evaluate(m, np.zeros(2), q)
    np.testing.assert_allclose(fr.points, np.asarray(mx.mass_point_positions(m, q)), atol=1e-12)
    L = np.linalg.norm(np.diff(fr.paths, axis=2), axis=-1).sum(-1)
    np.testing.assert_allclose(L, np.asarray(mx.muscle_lengths(m, q)), rtol=2e-3)  # 33 samples of each path


# ----------------------------------------------------------- example arm
def test_example_arm_gif_and_still(tmp_path):
    m = mx.models.arm(triceps=True)
    t = np.linspace(0, 0.5, 6)
    q = np.stack([np.linspace(0.3, 1.0, 6), np.linspace(1.8, 2.4, 6)], 1)
    out = animate(m, mx.Trajectory(t, q, 0 * q), tmp_path / "arm.gif", fps=10, size=(120, 96), camera="side")
    from PIL import Image

    im = Image.open(out)
    assert im.n_frames == 6 and im.size == (120, 96)
    png = animate(m, (t, q), tmp_path / "still.png", time=0.25, size=(120, 96), camera=(30, 20))
    assert Image.open(png).size == (120, 96)
    # the humerus-frame close-up: the forearm moves, the humerus and its cylinder stay put
    frames = animate(m, (t, q), None, fps=10, size=(96, 96), annotate=False)
    assert frames.shape == (6, 96, 96, 3)


# -------------------------------------------------------------------- plots
def test_plot_axes_carry_units_and_compare_shades_the_difference(tmp_path):
    t = np.linspace(0, 1, 21)
    labels = ["time", "elbow_flex", "pelvis_tx", "elbow_flex_moment", "/forceset/bic/activation", "bic|tendon_force"]
    a = Storage(["a", "inDegrees=yes"], labels, np.column_stack([t, 90 * t, t, np.sin(t), t, 50 * t]))
    b = Storage(["b", "inDegrees=yes"], labels, np.column_stack([t, 80 * t, t, np.cos(t), t, 40 * t]))
    write_storage(tmp_path / "a.sto", a)
    write_storage(tmp_path / "b.sto", b)
    fig = plot_storage(tmp_path / "a.sto", compare=tmp_path / "b.sto")
    ylabels = [ax.get_ylabel() for ax in fig.axes]
    assert ylabels == ["joint angle (deg)", "joint translation (m)", "joint moment (N·m)", "muscle activation (1)",
                       "muscle / tendon force (N)"]
    assert all(ax.get_xlabel() in ("", "time (s)") for ax in fig.axes) and fig.axes[-1].get_xlabel() == "time (s)"
    assert all(len(ax.collections) >= 1 for ax in fig.axes)  # a shaded difference in every panel
    r = cli("plot", str(tmp_path / "a.sto"), "--compare", str(tmp_path / "b.sto"), "--columns", "elbow_flex",
            "-o", str(tmp_path / "cmp.png"))
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "cmp.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    bad = cli("plot", str(tmp_path / "a.sto"), "--columns", "nope")
    assert bad.returncode == 2 and len(error_lines(bad.stderr, "musculax plot")) == 1 and "nope" in bad.stderr


# ------------------------------------------------------------------- viewer
def test_viewer_serves_its_page_and_stops():
    from musculax.viz import view

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    m = mx.models.arm()
    t = np.linspace(0, 1, 5)
    v = view(m, (t, np.stack([t, t], 1)), port=port, block=False)
    try:
        assert v.url == f"http://127.0.0.1:{port}/"
        with urllib.request.urlopen(v.url, timeout=20) as r:
            page = r.read().decode()
        assert r.status == 200 and "<html" in page.lower() and "<script" in page.lower()
        v.set_frame(3)
        assert v.frame == 3 and v.slider.value == 3
        v.muscle_boxes[0].value = False  # a muscle toggle hides its node
        assert not v.muscle_nodes[0].visible
    finally:
        v.stop()
    assert not v._thread.is_alive()
    with socket.socket() as s:
        assert s.connect_ex(("127.0.0.1", port)) != 0  # the port is closed


# ---------------------------------------------------------------- bad input
@pytest.fixture(scope="module")
def arm26_motion(tmp_path_factory):
    d = tmp_path_factory.mktemp("bad")
    t = np.linspace(0, 0.2, 3)
    write_storage(d / "wrong.mot", Storage(["w", "inDegrees=yes"], ["time", "hip_flexion_r", "r_elbow_flex"],
                                           np.column_stack([t, t, t])))
    write_storage(d / "ok.mot", Storage(["w", "inDegrees=yes"], ["time", "r_shoulder_elev", "r_elbow_flex"],
                                        np.column_stack([t, t, t])))
    return d


def test_result_without_the_model_coordinates_is_refused(arm26_motion):
    r = cli("animate", str(arm26_motion / "wrong.mot"), "--model", ARM26, "-o", str(arm26_motion / "x.gif"))
    errs = error_lines(r.stderr, "musculax animate")
    assert r.returncode == 2 and len(errs) == 1 and "r_shoulder_elev" in errs[0] and "missing" in errs[0]
    assert "r_elbow_flex" not in errs[0]
    m = mx.models.arm()
    with pytest.raises(MotionError, match="shoulder_flex, elbow_flex"):
        read_result(arm26_motion / "wrong.mot", m)


@pytest.mark.parametrize("case", ["model", "folder", "format"])
def test_one_clear_message(arm26_motion, case):
    out = str(arm26_motion / "x.gif")
    model = ARM26
    if case == "model":
        model = str(arm26_motion / "missing.osim")
    elif case == "folder":
        out = str(arm26_motion / "no" / "such" / "folder" / "x.gif")
    else:
        out = str(arm26_motion / "x.avi")
    r = cli("animate", str(arm26_motion / "ok.mot"), "--model", model, "-o", out, "-q")
    errs = error_lines(r.stderr, "musculax animate")
    assert r.returncode == 2 and len(errs) == 1 and r.stderr.count("\n") == 1, r.stderr
    want = {"model": "model file not found", "folder": "output folder does not exist", "format": "unknown format"}
    assert want[case] in errs[0]


@pytest.mark.filterwarnings("ignore::musculax.io.OsimWarning")
def test_unreadable_mesh_is_one_warning_and_the_video_is_made(tmp_path):
    d = tmp_path / "pendulum"
    (d / "Geometry").mkdir(parents=True)
    shutil.copy(PENDULUM, d / "model.osim")
    shutil.copy(os.path.join(MODELS, "Geometry", "cylinder.vtp"), d / "Geometry" / "cylinder.vtp")
    (d / "Geometry" / "sphere.vtp").write_bytes(b"\x00\x01garbage")
    t = np.linspace(0, 0.3, 4)
    m = mx.load_osim(d / "model.osim")
    write_motion(d / "swing.mot", m, t, np.stack([t, -t], 1), in_degrees=False)
    r = cli("animate", str(d / "swing.mot"), "--model", str(d / "model.osim"), "-o", str(d / "swing.gif"),
            "--fps", "10", "--size", "64x48")
    assert r.returncode == 0, r.stderr
    warn = [ln for ln in r.stderr.splitlines() if "warning" in ln]
    assert len(warn) == 1 and "sphere.vtp" in warn[0] and "cannot read mesh" in warn[0]
    from PIL import Image

    assert Image.open(d / "swing.gif").n_frames == 4


def test_motion_type_checks():
    m = mx.models.arm()
    with pytest.raises(MotionError, match="3 coordinates per frame"):
        animate(m, (np.zeros(2), np.zeros((2, 3))), None)
    with pytest.raises(ValueError, match="camera"):
        animate(m, Motion(np.zeros(1), np.zeros((1, 2))), None, camera="diagonal")
