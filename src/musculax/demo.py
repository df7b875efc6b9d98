"""The main job: passive swing of the example arm with inertial vs massless muscles.

The demo's arm has the wrapping triceps (``models.arm(triceps=True)``, learned
wrap mode) and a passive elbow spring that keeps the swinging elbow inside
its anatomical range (an unlimited hinge hyperextends) and holds it in deep
flexion (≈ 105–140°), where the triceps lies wrapped over the elbow cylinder
all the time (its path bends 4–11 mm away from the straight line; the wrap
begins at ≈ 93°). ``triceps=False`` gives the earlier demo (five muscles, no
spring, released at (1.2, 0.4) rad).

Outputs in the folder: ``arm_swing.png`` (figure), ``arm_swing.mp4`` (or
``.gif`` without imageio-ffmpeg; the inertial run: whole arm and an elbow
close-up in the humerus frame, mass points as dots) and the two runs as
OpenSim storage files ``arm_swing_inertial.sto`` / ``arm_swing_massless.sto``
(coordinates and speeds, rad and rad/s), which ``musculax plot --compare``,
``musculax animate`` and ``musculax export-html`` read.
"""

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
from .kinematics import body_transforms
from .models.arm import DE_LEVA, TRICEPS
from .paths import mass_point_positions, moment_arms, muscle_lengths

#: the demo's passive elbow spring: (stiffness N·m/rad, rest angle rad); a stand-in for the passive
#: tissue and joint limits of a real elbow (ours: holds the swinging elbow in ≈ 105–140°, inside the
#: 0–149° range and inside the triceps' wrapping range, ≈ 93° to the side switch at ≈ 157°)
ELBOW_SPRING = (20.0, 2.3)
#: release state of the triceps demo (shoulder, elbow) rad: elbow at the spring's rest angle, from rest
Q0_TRICEPS = (1.2, 2.3)
#: frames per second of the demo's animation
ANIMATION_FPS = 25
Q0_PLAIN = (1.2, 0.4)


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


def _per_frame(fn, *xs, chunk=64):
    """``fn`` (one frame's arrays → pytree) over the leading axis of ``xs``, in compiled chunks of ``chunk``.

    One ``vmap`` over thousands of frames of a wrapped (learned or exact) model compiles for minutes
    (XLA's compile time grows with the batch here); ``lax.map`` over fixed-size chunks compiles once, small.
    """
    n = xs[0].shape[0]
    m = -(-n // chunk) * chunk

    def pad(x):
        x = jnp.asarray(x)
        return jnp.concatenate([x, jnp.repeat(x[-1:], m - n, 0)]).reshape(m // chunk, chunk, *x.shape[1:])

    out = jax.jit(lambda *c: jax.lax.map(lambda cc: jax.vmap(fn)(*cc), c))(*(pad(x) for x in xs))
    return jax.tree_util.tree_map(lambda y: np.asarray(y).reshape(m, *y.shape[2:])[:n], out)


def _arm(inertial, triceps, wrap=True):
    if not triceps:
        return models.arm(inertial=inertial)
    return models.arm(inertial=inertial, triceps=True, wrap_mode="learned", triceps_wrap=wrap,
                      elbow_spring=ELBOW_SPRING)


def _triceps_record(model, q):
    """Wrapping-triceps numbers along a trajectory ``q`` (n, nq): length, straight-line length, moment arm, mass points."""
    i = model.muscle_names.index(TRICEPS["name"])
    straight = _arm(False, True, wrap=False)  # the same muscle without its cylinder (Type I, cheap)
    e = model.coordinate_names.index("elbow_flex")
    L, L0, r = _per_frame(lambda qq: (muscle_lengths(model, qq)[i], muscle_lengths(straight, qq)[i],
                                      moment_arms(model, qq)[i, e]), q)
    return dict(L=L, L_straight=L0, wrapped=L - L0 > 1e-7, moment_arm=r, index=i,
                mass=float(np.sum(np.asarray(model.mp_mass)[i])))


def _sagittal_panel(ax, model, q, tri, frames):
    """Elbow close-up (x anterior, y up) at a few frames: bones, triceps mass points, the wrapping cylinder."""
    import matplotlib.pyplot as plt

    qf = jnp.asarray(q[frames])
    R, p = (np.asarray(a) for a in body_transforms(model, qf))
    xk = np.asarray(mass_point_positions(model, qf))[:, tri["index"]]
    hum, fore = model.body_names.index("humerus"), model.body_names.index("forearm")
    wb = int(np.asarray(model.wrap_body)[tri["index"], 0])
    c_loc = np.asarray(model.wrap_frame)[tri["index"], 0, 0]
    radius = float(np.asarray(model.wrap_dims)[tri["index"], 0, 0])
    o_loc, i_loc = (np.asarray(TRICEPS[k][1]) for k in ("origin", "insertion"))
    colors = plt.cm.viridis(np.linspace(0.0, 0.85, len(frames)))
    for f, col, Rf, pf, xf in zip(frames, colors, R, p, xk):
        # drawn in the humerus frame (x anterior, y along the humerus): the elbow and its cylinder stay put
        H = lambda x, Rf=Rf, pf=pf: (np.asarray(x) - pf[hum]) @ Rf[hum]  # noqa: E731  (world → humerus)
        elbow = H(pf[fore])
        shoulder, hand = H(pf[hum]), H(pf[fore] + Rf[fore] @ np.array([0.0, -0.35, 0.0]))
        c = H(pf[wb] + Rf[wb] @ c_loc)
        o, ins = H(pf[hum] + Rf[hum] @ o_loc), H(pf[fore] + Rf[fore] @ i_loc)
        xf = H(xf)
        ax.plot([shoulder[0], elbow[0], hand[0]], [shoulder[1], elbow[1], hand[1]], "-", color="0.75", lw=6, zorder=1)
        ax.add_patch(plt.Circle((c[0], c[1]), radius, fill=False, ec="k", lw=1.0, zorder=2))
        ax.plot([o[0], ins[0]], [o[1], ins[1]], ":", color=col, lw=1.0, zorder=2)
        state = "wrapped" if tri["wrapped"][f] else "straight"
        ax.plot(xf[:, 0], xf[:, 1], "o-", color=col, ms=3.5, lw=1.2, zorder=3,
                label=f"t = {f * tri['dt']:.2f} s, elbow {np.degrees(q[f, 1]):.0f}°, {state}")
    ctr, half = c, 0.05
    ax.set_xlim(ctr[0] - half, ctr[0] + half)
    ax.set_ylim(ctr[1] - 1.2 * half, ctr[1] + 2.2 * half)
    ax.set_aspect("equal")
    ax.set_xlabel("x anterior, humerus frame (m)")
    ax.set_ylabel("y along the humerus (m)")
    ax.set_title("triceps_medial at the elbow: mass points (dots), straight line (dotted),\nTRI cylinder (circle, r = "
                 f"{radius * 100:.1f} cm); bones grey; humerus frame", fontsize=9)
    ax.legend(fontsize=7, loc="lower left")


def _pick_frames(wrapped, n_frames=4):
    """A few frames, spread in time, that include wrapped and straight states where both occur."""
    n = len(wrapped)
    frames = list(np.linspace(0, n - 1, n_frames, dtype=int))
    for want in (True, False):
        if want in wrapped and not any(wrapped[f] == want for f in frames):
            idx = np.flatnonzero(wrapped == want)
            frames[-1 if want else 0] = int(idx[len(idx) // 2])
    return sorted(set(frames))


def _write_result(path, model, run, label, dt, integrator):
    """One run as an OpenSim storage file: time, coordinates (rad) and speeds (rad/s), OpenSim 4 state labels."""
    from .io import Storage, write_storage

    qd = np.gradient(run["q"], run["t"], axis=0) if "qd" not in run else run["qd"]
    labels = ["time"] + list(model.coordinate_names) + [f"{c}_speed" for c in model.coordinate_names]
    header = ["musculax demo", "version=1", f"nRows={len(run['t'])}", f"nColumns={len(labels)}", "inDegrees=no",
              f"musculax demo: {label}, {integrator}, dt={dt:g} s"]
    write_storage(path, Storage(header, labels, np.column_stack([run["t"], run["q"], qd])))
    return path


def _write_animation(out_dir: Path, model, t, q, triceps):
    """The inertial run as a video: the whole arm (left) and, with the triceps, an elbow close-up drawn in
    the humerus frame (right). MP4 when imageio-ffmpeg is installed, else a GIF. Returns the path."""
    from .viz import prepare, render_scene, write_frames

    try:
        import imageio_ffmpeg  # noqa: F401
        ext = ".mp4"
    except ImportError:
        ext = ".gif"
    scene = prepare(model, (t, q), fps=ANIMATION_FPS, color_by="length")
    whole = render_scene(scene, camera="side", size=(480, 480), title="example arm, inertial muscles")
    panels = [whole]
    if triceps:
        elbow = (0.0, -DE_LEVA["upper_arm"][1] + 0.03, 0.0)  # 3 cm above the elbow centre, humerus frame
        panels.append(render_scene(scene, camera="side", size=(480, 480), follow="humerus", centre=elbow,
                                   scale=0.16, title="elbow close-up, humerus frame"))
    path = out_dir / f"arm_swing{ext}"
    write_frames(path, np.concatenate(panels, axis=2), ANIMATION_FPS)
    return path


def run_demo(out_dir="musculax-demo", duration=2.0, dt=5e-4, q0=None, integrator="rk4", quiet=False, triceps=True,
             animation=True):
    """Simulate the arm twice (muscle mass in the muscles / lumped in the segments).

    Both models have the same total mass. ``triceps``: the arm has the wrapping
    triceps (learned wrap mode) and the elbow spring :data:`ELBOW_SPRING`
    (default; released at :data:`Q0_TRICEPS`), else the five-muscle arm without
    spring (released at :data:`Q0_PLAIN`). Returns a dict of summary numbers and
    writes ``arm_swing.png``, the two runs (``arm_swing_inertial.sto``,
    ``arm_swing_massless.sto``) and (``animation``) ``arm_swing.mp4`` into ``out_dir``.
    """
    t_start = time.perf_counter()
    if q0 is None:
        q0 = Q0_TRICEPS if triceps else Q0_PLAIN
    inertial = _arm(True, triceps)
    massless = _arm(False, triceps)
    n = int(round(duration / dt))
    s0 = State(jnp.asarray(q0, float), jnp.zeros(2))
    runs = {}
    for label, m in (("inertial muscles", inertial), ("massless muscles", massless)):
        tr = simulate(m, s0, None, dt=dt, n_steps=n, integrator=integrator)
        E, KE = _per_frame(lambda q, qd, m=m: (total_energy(m, q, qd), kinetic_energy(m, q, qd)), tr.q, tr.qd)
        runs[label] = dict(t=np.asarray(tr.t), q=np.asarray(tr.q), qd=np.asarray(tr.qd), E=np.asarray(E),
                           KE=np.asarray(KE))
    a, b = runs["inertial muscles"], runs["massless muscles"]
    dq = np.abs(a["q"] - b["q"])
    drift = {k: float(np.max(np.abs(r["E"] - r["E"][0])) / np.max(r["KE"])) for k, r in runs.items()}
    summary = dict(
        total_mass_kg=inertial.total_mass(),
        muscle_mass_kg=float(jnp.sum(inertial.mp_mass)),
        peak_angle_difference_deg={c: float(np.degrees(dq[:, i].max())) for i, c in enumerate(inertial.coordinate_names)},
        relative_energy_drift=drift,
        wall_time_s=None,
        elbow_spring=ELBOW_SPRING if triceps else None,
        q0=tuple(float(v) for v in q0),
    )
    tri = None
    if triceps:
        stride = max(1, int(round(5e-3 / dt)))  # the triceps record every ≈ 5 ms of the inertial run
        tri = _triceps_record(inertial, jnp.asarray(a["q"][::stride]))
        tri["dt"] = dt * stride
        w = tri["wrapped"]
        summary["triceps"] = dict(
            name=TRICEPS["name"],
            mass_kg=tri["mass"],
            wrapped_fraction=float(np.mean(w)),
            length_range_m=(float(tri["L"].min()), float(tri["L"].max())),
            max_wrap_lengthening_m=float(np.max(tri["L"] - tri["L_straight"])),
            moment_arm_range_m=(float(tri["moment_arm"].min()), float(tri["moment_arm"].max())),
            elbow_range_deg=(float(np.degrees(a["q"][:, 1].min())), float(np.degrees(a["q"][:, 1].max()))),
        )

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if triceps:
        fig = plt.figure(figsize=(14, 9))
        gs = fig.add_gridspec(3, 2, width_ratios=(1.35, 1.0))
        ax = [fig.add_subplot(gs[0, 0])]
        ax += [fig.add_subplot(gs[k, 0], sharex=ax[0]) for k in (1, 2)]
        side = fig.add_subplot(gs[:, 1])
    else:
        fig, ax = plt.subplots(3, 1, figsize=(8, 9), sharex=True)
    for label, r, ls in (("inertial muscles", a, "-"), ("massless muscles", b, "--")):
        for i, c in enumerate(inertial.coordinate_names):
            ax[0].plot(r["t"], np.degrees(r["q"][:, i]), ls, label=f"{c} ({label})")
        ax[2].plot(r["t"], (r["E"] - r["E"][0]) / np.max(r["KE"]), ls, label=label)
    for i, c in enumerate(inertial.coordinate_names):
        ax[1].plot(a["t"], np.degrees(a["q"][:, i] - b["q"][:, i]), label=c)
    if tri is not None:  # shade the frames where the triceps wraps (inertial run)
        edges = np.diff(np.concatenate([[0], tri["wrapped"].astype(int), [0]]))
        for k, (s0_, s1_) in enumerate(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1))):
            ax[0].axvspan(a["t"][::stride][s0_], a["t"][::stride][s1_ - 1], color="tab:orange", alpha=0.12, lw=0,
                          label="triceps wraps (inertial run)" if k == 0 else None)
        _sagittal_panel(side, inertial, a["q"][::stride], tri, _pick_frames(tri["wrapped"]))
    ax[0].set_ylabel("joint angle (deg)")
    ax[0].legend(fontsize=8)
    ax[1].set_ylabel("inertial − massless (deg)")
    ax[1].legend(fontsize=8)
    ax[2].set_ylabel("energy error / max KE")
    ax[2].set_xlabel("time (s)")
    ax[2].legend(fontsize=8)
    spring = f", elbow spring {ELBOW_SPRING[0]:g} N·m/rad" if triceps else ""
    fig.suptitle(f"Passive arm swing, {summary['muscle_mass_kg']:.2f} kg of {summary['total_mass_kg']:.2f} kg "
                 f"in the muscles ({integrator}, dt={dt:g} s{spring})")
    fig.tight_layout()
    path = Path(out_dir) / "arm_swing.png"
    _save_figure(fig, path)
    plt.close(fig)
    summary["figure"] = str(path)
    summary["results"] = [str(_write_result(Path(out_dir) / f"arm_swing_{k.split()[0]}.sto", inertial, r, k, dt,
                                            integrator)) for k, r in runs.items()]
    if animation:
        summary["animation"] = str(_write_animation(Path(out_dir), inertial, a["t"], a["q"], triceps))
    summary["wall_time_s"] = time.perf_counter() - t_start
    if not quiet:
        print(format_summary(summary))
    return summary


def format_summary(s) -> str:
    lines = [
        "musculax demo: passive swing of the example arm (shoulder + elbow)",
        f"  total mass {s['total_mass_kg']:.3f} kg, of which {s['muscle_mass_kg']:.3f} kg in the muscles (inertial run)",
    ]
    if s.get("elbow_spring"):
        k, rest = s["elbow_spring"]
        lines.append(f"  passive elbow spring {k:g} N·m/rad about {np.degrees(rest):.0f}° (keeps the elbow in its range)")
    t = s.get("triceps")
    if t:
        lo, hi = t["length_range_m"]
        ra, rb = (v * 100 for v in t["moment_arm_range_m"])
        lines.append(f"  {t['name']} (wraps over the elbow cylinder, learned mode): {t['mass_kg'] * 1000:.0f} g, "
                     f"wrapped in {t['wrapped_fraction']:.0%} of the frames (elbow "
                     f"{t['elbow_range_deg'][0]:.0f}–{t['elbow_range_deg'][1]:.0f}°), length {lo * 100:.1f}–{hi * 100:.1f} cm "
                     f"(wrap adds up to {t['max_wrap_lengthening_m'] * 1000:.1f} mm), "
                     f"elbow moment arm {ra:.2f} to {rb:.2f} cm (negative: extensor)")
    for c, v in s["peak_angle_difference_deg"].items():
        lines.append(f"  peak {c} difference, inertial vs massless muscles: {v:.3f} deg")
    for k, v in s["relative_energy_drift"].items():
        lines.append(f"  relative energy drift ({k}): {v:.2e}")
    lines.append("  (with path points the inertial run's energy steps where a mass point passes a path point:")
    lines.append("   the sliding material turns a corner there, so its velocity jumps; see docs/ARCHITECTURE.md)")
    lines.append(f"  figure: {s['figure']}")
    if s.get("animation"):
        lines.append(f"  animation: {s['animation']}")
    for r in s.get("results", []):
        lines.append(f"  result: {r}  (musculax plot / animate / export-html read it)")
    lines.append(f"  wall time {s['wall_time_s']:.1f} s (including compilation)")
    return "\n".join(lines)
