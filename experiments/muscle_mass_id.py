"""Paper §4.5 / supplement §4: inverse dynamics with mass in the muscles (METHOD §8 items 1–3).

On leg6dof9musc and arm26, a smooth physiological motion (every joint swinging
through much of its range at walking / reaching speed, 100 Hz, 2 s) is written
as an OpenSim motion file; OpenSim 4.6's InverseDynamicsTool (muscles excluded,
6 Hz low-pass) and ``musculax.inverse_dynamics_motion`` (same settings) compute
the joint torques. Then the share of each segment's mass moved into its muscles
(``load_osim(fraction=f)``, total mass unchanged) is swept 0 %, 10 %, …, 80 %.
Mass policy: the paper's, a *fraction* of each segment moved into its muscles (conserving
by construction; not ``muscle_mass="physiological"`` with ``mass_policy="conserve"|"added"``).

Run:  .venv/bin/python experiments/muscle_mass_id.py   (about a minute)
Writes docs/experiments/muscle_mass_id_<model>.png and docs/experiments/muscle_mass_id.md.
"""

from __future__ import annotations

import os
import sys
import tempfile
import warnings
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import opensim as osim  # noqa: E402
from matplotlib.colors import LinearSegmentedColormap  # noqa: E402

from musculax.io.files import write_atomic  # noqa: E402
import musculax as mx  # noqa: E402
from musculax.validation import run_inverse_dynamics_tool  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
MODELS = ROOT.parent / "shared" / "models"
OUT = ROOT / "docs" / "experiments"
FRACTIONS = [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8]
LOWPASS = 6.0
DT, T = 0.01, 2.0
CMAP = LinearSegmentedColormap.from_list("blue_red", ["#08306b", "#6a51a3", "#67000d"])

# (mean, amplitude) in degrees (metres for translations) and frequency in Hz: a walking-like
# leg swing at 1 step/s and a reach-and-return arm movement at 0.75 Hz
MOTIONS = {
    "leg6dof9musc": {
        "pelvis_tilt": (-3.0, 4.0, 1.0, 0.0), "pelvis_tx": None, "pelvis_ty": (0.93, 0.02, 2.0, 0.5),
        "hip_flexion_r": (10.0, 30.0, 1.0, 0.0), "knee_angle_r": (-35.0, 32.0, 1.0, 1.3),
        "ankle_angle_r": (0.0, 15.0, 1.0, 2.2),
    },
    "arm26": {"r_shoulder_elev": (45.0, 40.0, 0.75, 0.0), "r_elbow_flex": (70.0, 55.0, 0.75, 0.8)},
}


def motion(model, name):
    """(times (n,), q (n, nq)) in rad / m; pelvis_tx moves forward at 0.9 m/s (its range is ±1 m)."""
    t = np.arange(int(round(T / DT)) + 1) * DT
    kinds = mx.io.coordinate_motion_types(model)
    q = np.zeros((t.size, model.nq))
    for j, c in enumerate(model.coordinate_names):
        spec = MOTIONS[name][c]
        if spec is None:
            q[:, j] = 0.9 * t - 0.9
            continue
        mean, amp, f, ph = spec
        v = mean + amp * np.sin(2 * np.pi * f * t + ph)
        q[:, j] = np.deg2rad(v) if kinds[j] == "rotational" else v
    return t, q


def write_for_opensim(path, model, t, q):
    # radians: OpenSim's tool does not convert coupled coordinates from degrees
    q_all = np.asarray(_all(model, q))
    table = osim.TimeSeriesTable()
    table.setColumnLabels(list(model.all_coordinate_names))
    for n in range(t.size):
        table.appendRow(float(t[n]), osim.RowVector([float(v) for v in q_all[n]]))
    table.addTableMetaDataString("inDegrees", "no")
    osim.STOFileAdapter.write(table, str(path))


def _all(model, q):
    import jax

    from musculax.kinematics import coordinates_all

    return jax.vmap(lambda a: coordinates_all(model, a)[0])(q)


def opensim_id(model_path, mot, d):
    return run_inverse_dynamics_tool(model_path, mot, d, "opensim_id.sto", LOWPASS)


def run_model(name, d):
    path = MODELS / f"{name}.osim"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", mx.io.OsimWarning)
        models = {f: mx.load_osim(path, fraction=f) for f in FRACTIONS}
    m0 = models[0.0]
    t, q = motion(m0, name)
    mot = Path(d) / f"{name}.mot"
    write_for_opensim(mot, m0, t, q)
    cwd = os.getcwd()
    os.chdir(d)
    try:
        ref = opensim_id(path, mot, d)
    finally:
        os.chdir(cwd)
    tau = {}
    for f, m in models.items():
        tt, tau[f], kin = mx.inverse_dynamics_motion(m, t, q, lowpass_hz=LOWPASS, return_kinematics=True)
    # OpenSim's rows at our times; reduce its all-coordinate output with the coupler's J
    idx = np.searchsorted(np.round(ref.time, 8), np.round(tt, 8))
    import jax

    from musculax.kinematics import coordinates_all

    J = np.asarray(jax.vmap(lambda a: coordinates_all(m0, a)[1])(kin[0]))
    cols = [ref.column(c + "_moment") if c + "_moment" in ref.labels else ref.column(c + "_force")
            for c in m0.all_coordinate_names]
    tau_os = np.einsum("nij,ni->nj", J, np.stack(cols, -1)[idx])
    sl = slice(5, len(tt) - 5)
    kinds = mx.io.coordinate_motion_types(m0)
    rows = []
    for j, c in enumerate(m0.coordinate_names):
        scale = np.max(np.abs(tau_os[sl, j]))
        err = np.max(np.abs(tau[0.0][sl, j] - tau_os[sl, j])) / scale
        d80 = np.max(np.abs(tau[0.8][:, j] - tau[0.0][:, j])) / np.max(np.abs(tau[0.0][:, j]))
        peak = (np.max(np.abs(tau[0.8][:, j])) - np.max(np.abs(tau[0.0][:, j]))) / np.max(np.abs(tau[0.0][:, j]))
        rows.append((c, "N·m" if kinds[j] == "rotational" else "N", scale, err, 100 * d80, 100 * peak))
    # figure: one panel per coordinate, one colour per share, OpenSim dashed
    n = m0.nq
    cols_ = 3 if n > 2 else 2
    fig, axes = plt.subplots(int(np.ceil(n / cols_)), cols_, figsize=(4.2 * cols_, 3.0 * int(np.ceil(n / cols_))),
                             squeeze=False)
    for j, c in enumerate(m0.coordinate_names):
        ax = axes.flat[j]
        for f in FRACTIONS:
            ax.plot(tt, tau[f][:, j], color=CMAP(f / 0.8), lw=1.3, label=f"{f:.0%}")
        ax.plot(tt, tau_os[:, j], "k--", lw=1.0, label="OpenSim")
        ax.set_title(c, fontsize=10)
        ax.set_xlabel("time (s)")
        ax.set_ylabel(f"{'moment (N·m)' if kinds[j] == 'rotational' else 'force (N)'}")
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=7, ncol=2, title="muscle mass share", title_fontsize=7)
    fig.suptitle(f"{name}: inverse dynamics, segment mass moved into muscles 0 % (dark blue) → 80 % (dark red)",
                 fontsize=10)
    fig.tight_layout()
    png = OUT / f"muscle_mass_id_{name}.png"
    fig.savefig(png, dpi=110)
    plt.close(fig)
    return rows, models[0.8], png


def main():
    OUT.mkdir(parents=True, exist_ok=True)
    lines = ["# Inverse dynamics with mass in the muscles", "",
             f"Generated by `experiments/muscle_mass_id.py`: {T:g} s at {1 / DT:g} Hz, low-pass {LOWPASS:g} Hz, "
             "muscle forces excluded. *err vs OpenSim*: max |τ(0 %) − τ_OpenSim| / max |τ_OpenSim| over all but "
             "5 frames at each end. *max Δ at 80 %*: max_t |τ(80 %) − τ(0 %)| / max_t |τ(0 %)|. "
             "*peak change*: change of max_t |τ| at 80 %.", "",
             "Mass policy: `load_osim(fraction=f)`, a fraction f of each segment's mass moved into the muscles "
             "attached to it (total mass unchanged; the paper's experiment), not physiological masses.", ""]
    print(lines[-2])
    with tempfile.TemporaryDirectory() as d:
        for name in MOTIONS:
            rows, m80, png = run_model(name, d)
            lines += [f"## {name}", "", f"![{name}]({png.name})", "",
                      "| coordinate | unit | peak |τ| OpenSim | err vs OpenSim | max Δ at 80 % | peak change at 80 % |",
                      "| --- | --- | ---: | ---: | ---: | ---: |"]
            for c, u, s, e, dd, p in rows:
                lines.append(f"| {c} | {u} | {s:.4g} | {e:.1e} | {dd:.1f} % | {p:+.1f} % |")
            info = dict(m80.info)
            lines += ["", f"Mass bookkeeping at 80 %: {info.get('mass split', '')}. "
                      f"Muscles with mass: {', '.join(m80.muscle_names)}; "
                      f"{info.get('mass kept', '')}".rstrip("; "), ""]
            print("\n".join(lines[-len(rows) - 4:]))
    write_atomic(OUT / "muscle_mass_id.md", "\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
