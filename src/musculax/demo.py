"""The main job: passive swing of the example arm with inertial vs massless muscles."""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from . import models
from .dynamics import kinetic_energy, total_energy
from .integrators import State, simulate


def _save_figure(fig, path: Path):
    """Write a figure atomically (never a half-written file at ``path``)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=path.suffix)
    os.close(fd)
    try:
        fig.savefig(tmp, dpi=120)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def run_demo(out_dir="musculax-demo", duration=2.0, dt=5e-4, q0=(1.2, 0.4), integrator="rk4", quiet=False):
    """Simulate the arm twice (muscle mass in the muscles / lumped in the segments).

    Both models have the same total mass. Returns a dict of summary numbers and
    writes ``arm_swing.png`` into ``out_dir``.
    """
    t_start = time.perf_counter()
    inertial = models.arm(inertial=True)
    massless = models.arm(inertial=False)
    n = int(round(duration / dt))
    s0 = State(jnp.asarray(q0, float), jnp.zeros(2))
    runs = {}
    for label, m in (("inertial muscles", inertial), ("massless muscles", massless)):
        tr = simulate(m, s0, None, dt=dt, n_steps=n, integrator=integrator)
        E = jax.vmap(lambda q, qd, m=m: total_energy(m, q, qd))(tr.q, tr.qd)
        KE = jax.vmap(lambda q, qd, m=m: kinetic_energy(m, q, qd))(tr.q, tr.qd)
        runs[label] = dict(t=np.asarray(tr.t), q=np.asarray(tr.q), E=np.asarray(E), KE=np.asarray(KE))
    a, b = runs["inertial muscles"], runs["massless muscles"]
    dq = np.abs(a["q"] - b["q"])
    drift = {k: float(np.max(np.abs(r["E"] - r["E"][0])) / np.max(r["KE"])) for k, r in runs.items()}
    summary = dict(
        total_mass_kg=inertial.total_mass(),
        muscle_mass_kg=float(jnp.sum(inertial.mp_mass)),
        peak_angle_difference_deg={c: float(np.degrees(dq[:, i].max())) for i, c in enumerate(inertial.coordinate_names)},
        relative_energy_drift=drift,
        wall_time_s=None,
    )

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(3, 1, figsize=(8, 9), sharex=True)
    for label, r, ls in (("inertial muscles", a, "-"), ("massless muscles", b, "--")):
        for i, c in enumerate(inertial.coordinate_names):
            ax[0].plot(r["t"], np.degrees(r["q"][:, i]), ls, label=f"{c} ({label})")
        ax[2].plot(r["t"], (r["E"] - r["E"][0]) / np.max(r["KE"]), ls, label=label)
    for i, c in enumerate(inertial.coordinate_names):
        ax[1].plot(a["t"], np.degrees(a["q"][:, i] - b["q"][:, i]), label=c)
    ax[0].set_ylabel("joint angle (deg)")
    ax[0].legend(fontsize=8)
    ax[1].set_ylabel("inertial − massless (deg)")
    ax[1].legend(fontsize=8)
    ax[2].set_ylabel("energy error / max KE")
    ax[2].set_xlabel("time (s)")
    ax[2].legend(fontsize=8)
    fig.suptitle(f"Passive arm swing, {summary['muscle_mass_kg']:.2f} kg of {summary['total_mass_kg']:.2f} kg in the muscles ({integrator}, dt={dt:g} s)")
    fig.tight_layout()
    path = Path(out_dir) / "arm_swing.png"
    _save_figure(fig, path)
    plt.close(fig)
    summary["figure"] = str(path)
    summary["wall_time_s"] = time.perf_counter() - t_start
    if not quiet:
        print(format_summary(summary))
    return summary


def format_summary(s) -> str:
    lines = [
        "musculax demo: passive swing of the example arm (shoulder + elbow)",
        f"  total mass {s['total_mass_kg']:.3f} kg, of which {s['muscle_mass_kg']:.3f} kg in the muscles (inertial run)",
    ]
    for c, v in s["peak_angle_difference_deg"].items():
        lines.append(f"  peak {c} difference, inertial vs massless muscles: {v:.3f} deg")
    for k, v in s["relative_energy_drift"].items():
        lines.append(f"  relative energy drift ({k}): {v:.2e}")
    lines.append("  (with path points the inertial run's energy steps where a mass point passes a path point:")
    lines.append("   the sliding material turns a corner there, so its velocity jumps; see docs/ARCHITECTURE.md)")
    lines.append(f"  figure: {s['figure']}")
    lines.append(f"  wall time {s['wall_time_s']:.1f} s (including compilation)")
    return "\n".join(lines)
