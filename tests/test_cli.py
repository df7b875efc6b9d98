"""The main job runs end to end and writes its figure."""

import subprocess
import sys

from musculax.demo import run_demo


def test_demo_writes_figure_and_summary(tmp_path):
    s = run_demo(tmp_path / "out", duration=0.3, dt=1e-3, quiet=True)
    png = tmp_path / "out" / "arm_swing.png"
    assert png.exists() and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert abs(s["total_mass_kg"] - 3.705) < 1e-9  # 75 kg × (2.71 % + 1.62 % + 0.61 %), de Leva 1996
    assert s["muscle_mass_kg"] > 0.1
    assert max(s["peak_angle_difference_deg"].values()) > 0.01  # muscle mass changes the motion


def test_cli_help_and_bad_args():
    out = subprocess.run([sys.executable, "-m", "musculax.cli", "demo", "--help"], capture_output=True, text=True)
    assert out.returncode == 0 and "--out" in out.stdout
    bad = subprocess.run([sys.executable, "-m", "musculax.cli", "demo", "--dt", "-1"], capture_output=True, text=True)
    assert bad.returncode != 0 and "positive" in bad.stderr
