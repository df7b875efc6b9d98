"""The main job runs end to end and writes its figure, its animation and its two runs."""

import subprocess
import sys
import warnings

import jax
import numpy as np

import musculax as mx
from musculax.demo import ANIMATION_FPS, ELBOW_SPRING, run_demo


def test_demo_writes_figure_and_summary(tmp_path):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", mx.WrapRangeWarning)
        mx.reset_wrap_warnings()
        s = run_demo(tmp_path / "out", duration=0.3, dt=1e-3, quiet=True)
        jax.effects_barrier()
    # the learned wrap network stays inside its training box over the demo's motion
    assert not [w for w in caught if issubclass(w.category, mx.WrapRangeWarning)]
    png = tmp_path / "out" / "arm_swing.png"
    assert png.exists() and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    import imageio_ffmpeg

    assert s["animation"] == str(tmp_path / "out" / "arm_swing.mp4")
    with warnings.catch_warnings():  # ffmpeg is exec'ed at once: JAX's fork warning does not apply
        warnings.filterwarnings("ignore", message="os.fork", category=RuntimeWarning)
        reader = imageio_ffmpeg.read_frames(s["animation"])
        meta = next(reader)
        n_frames = sum(1 for _ in reader)
    assert meta["size"] == (960, 480) and n_frames == int(0.3 * ANIMATION_FPS) + 1
    m = mx.models.arm(triceps=True)
    t, q = mx.io.read_motion(tmp_path / "out" / "arm_swing_inertial.sto", m)
    assert len(t) == 301 and np.allclose(q[0], [1.2, ELBOW_SPRING[1]])
    # the triceps is wrapped over the whole (short) swing: the elbow stays in deep flexion
    assert s["triceps"]["wrapped_fraction"] == 1.0 and s["triceps"]["max_wrap_lengthening_m"] > 1e-3
    assert abs(s["total_mass_kg"] - 3.705) < 1e-9  # 75 kg × (2.71 % + 1.62 % + 0.61 %), de Leva 1996
    assert s["muscle_mass_kg"] > 0.1
    assert max(s["peak_angle_difference_deg"].values()) > 0.01  # muscle mass changes the motion


def test_cli_help_and_bad_args():
    out = subprocess.run([sys.executable, "-m", "musculax.cli", "demo", "--help"], capture_output=True, text=True)
    assert out.returncode == 0 and "--out" in out.stdout
    bad = subprocess.run([sys.executable, "-m", "musculax.cli", "demo", "--dt", "-1"], capture_output=True, text=True)
    assert bad.returncode != 0 and "positive" in bad.stderr
