"""The main job: a muscle-driven reach of the example arm, inertial vs massless muscles.

The example arm with the wrapping triceps (``models.arm(triceps=True)``, learned wrap mode; six
Thelen2003 muscles, :data:`musculax.models.arm.HILL`) and a passive elbow spring
(:data:`ELBOW_SPRING`) starts at rest in :data:`REST_POSE`, every muscle at the tonic excitation
:data:`TONIC` (activations at that level, fibres equilibrated: :func:`musculax.initial_state`), and
is driven by the feed-forward excitation pattern :data:`REACH`: flexors over extensors flex the elbow
past the triceps' wrap onset (≈ 93°) while the anterior deltoid lifts the arm, extensors over
flexors extend it to reach forward, and as every muscle returns to the tone the arm is lowered back
to rest. The same excitations drive two arms of the same total mass: muscle mass in the muscles
(mass policy "conserve": the physiological mass taken out of the segments along each path) and
massless muscles. The summary compares them and checks the work-energy balance: the muscles' work
on the skeleton against the change of mechanical energy.

Both runs share one compiled program: the massless arm keeps its (zero-mass) mass points, so
its structure is the inertial arm's and the two run as one batch of two models.

Outputs in the folder: ``arm_reach.png`` (figure), ``arm_reach.mp4`` (or ``.gif`` without
imageio-ffmpeg; the inertial run coloured by activation: whole arm and an elbow close-up in the
humerus frame, mass points as dots), the two runs as OpenSim storage files
``arm_reach_inertial.sto`` / ``arm_reach_massless.sto`` (OpenSim state labels: coordinate values
and speeds in rad and rad/s, ``/forceset/<muscle>/activation``, ``…/fiber_length`` in m, and the
tendon forces ``/forceset/<muscle>|tendon_force`` in N), which ``musculax plot --compare``,
``musculax animate`` and ``musculax export-html`` read, and the excitations as an OpenSim
controls file ``arm_reach_controls.sto`` (one column per muscle).
"""

from __future__ import annotations

import dataclasses
import os
import tempfile
import time
from functools import partial
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from . import models
from .dynamics import total_energy
from .integrators import initial_state, simulate
from .kinematics import body_transforms
from .models.arm import DE_LEVA, TRICEPS
from .paths import lengths_and_moment_arms, mass_point_positions

#: every muscle's excitation outside the pattern (and its activation at the start), 1: Thelen2003's
#: default activation, a low tone that keeps the tendons taut
TONIC = 0.05
#: the demo's passive elbow spring (stiffness N·m/rad, rest angle rad): a stand-in for the elbow's passive
#: tissues and bony limits, which the arm lacks. Without it the Hill muscles alone give the elbow no
#: stable posture between rest and the range ends (constant co-contraction drives it to full flexion
#: or to ≈ −90°), so any feed-forward reach is ballistic and tips one way or the other; with it each
#: co-contraction level holds a posture and the same excitations move both arms alike.
ELBOW_SPRING = (5.0, 1.3)
#: start (shoulder, elbow) rad, from rest: where the massless arm rests under :data:`TONIC` (gravity,
#: the spring and the muscles' passive and tonic forces balance). The inertial arm's rest pose lies a
#: few degrees away (gravity acts on the muscles' mass), so it starts to drift before the pattern begins.
REST_POSE = (0.054, 1.145)
#: muscle groups of the pattern
GROUPS = {
    "flexors": ("biceps_long", "brachialis"),
    "extensors": ("triceps_long", "triceps_lateral", "triceps_medial"),
    "deltoid": ("deltoid_anterior",),
}
#: the reach, feed-forward (no feedback): per group, knots ``(time s, excitation)``, linear in between,
#: :data:`TONIC` before the first knot and after the last. Flexors over extensors flex the elbow past the
#: triceps' wrap onset (≈ 93°) while the deltoid lifts the arm; extensors over flexors extend it to
#: reach forward; everything returns to the tone and the arm settles back to rest.
REACH = {
    "flexors": ((0.10, TONIC), (0.20, 0.30), (0.50, 0.30), (0.60, 0.08), (1.00, 0.08), (1.30, TONIC)),
    "extensors": ((0.10, TONIC), (0.20, 0.10), (0.50, 0.10), (0.60, 0.27), (1.00, 0.27), (1.30, TONIC)),
    "deltoid": ((0.10, TONIC), (0.20, 0.30), (1.00, 0.30), (1.50, TONIC)),
}
#: the movement's phases (name, start s, end s), for the figure and the summary
PHASES = (("lift and flex", 0.10, 0.50), ("reach", 0.50, 1.00), ("lower", 1.00, 1.50))
#: the demo's time step, s: RK4 at 5e-4 s lets the deltoid's fibre state chatter while the arm is lowered
#: (stiff fibre dynamics at low activation; the energy balance is then off by ≈ 3e-2 J); at 2.5e-4 s the
#: joint angles agree with 1.25e-4 s to 0.02° and the balance closes to ≈ 1e-5 J (massless run)
DT = 2.5e-4
#: frames per second of the demo's animation
ANIMATION_FPS = 25
#: OpenSim joint of each coordinate (as models.arm names them), for the state labels
JOINT_OF = {"shoulder_flex": "shoulder", "elbow_flex": "elbow"}
RUNS = ("inertial", "massless")


def excitations(actuator_names, t) -> np.ndarray:
    """The :data:`REACH` excitations (len(t), n_act), 1, at times ``t`` (s), columns in ``actuator_names`` order."""
    t = np.asarray(t, float)
    u = np.full((len(t), len(actuator_names)), TONIC)
    for group, knots in REACH.items():
        ts, us = zip(*knots)
        for name in GROUPS[group]:
            u[:, actuator_names.index(name)] = np.interp(t, ts, us, left=TONIC, right=TONIC)
    return u


def _arms():
    """(inertial, massless, their stack): the example arm with the wrapping triceps, muscle mass in the
    muscles ("conserve") or none; the stack has every array with a leading axis of 2 (inertial first).

    The massless arm keeps zero-mass mass points (``with_inertial``) and the inertial arm's free-form
    ``info``, so both have one static structure and ``jax.vmap`` runs them in one compiled program.
    """
    kw = dict(triceps=True, wrap_mode="learned", elbow_spring=ELBOW_SPRING)
    inertial = models.arm(inertial=True, mass_policy="conserve", **kw)
    massless = models.arm(inertial=False, **kw)
    twin = dataclasses.replace(massless.with_inertial(), info=inertial.info)
    return inertial, massless, jax.tree_util.tree_map(lambda a, b: jnp.stack([a, b]), inertial, twin)


def _member(stack, i):
    return jax.tree_util.tree_map(lambda x: x[i], stack)


@partial(jax.jit, static_argnums=(0,))
def _map_chunks(fn, model, xs):
    return jax.lax.map(lambda c: jax.vmap(partial(fn, model))(*c), xs)


def _per_frame(fn, model, *xs, chunk=64):
    """``fn(model, *one frame's arrays)`` over the leading axis of ``xs``, in compiled chunks of ``chunk``.

    One ``vmap`` over thousands of frames of a wrapped model compiles for minutes (XLA's compile time
    grows with the batch); ``lax.map`` over fixed-size chunks compiles once, small, and once per model
    structure (``fn`` is a module-level function, ``model`` an argument).
    """
    n = xs[0].shape[0]
    m = -(-n // chunk) * chunk

    def pad(x):
        x = jnp.asarray(x)
        return jnp.concatenate([x, jnp.repeat(x[-1:], m - n, 0)]).reshape(m // chunk, chunk, *x.shape[1:])

    out = _map_chunks(fn, model, tuple(pad(x) for x in xs))
    return jax.tree_util.tree_map(lambda y: np.asarray(y).reshape(m, *y.shape[2:])[:n], out)


def _frame_quantities(model, q, qd, T):
    """At one state: mechanical energy (J: kinetic, mass points included, + gravity + the spring), the
    muscles' power on the skeleton ``τ_m · q̇ = Σ T_i r_i q̇`` (W; moment arms r = −∂L/∂q, so it is
    ``−T · L̇``), and the wrapping triceps' path length (m) and elbow moment arm (m)."""
    L, r = lengths_and_moment_arms(model, q)
    i, e = model.muscle_names.index(TRICEPS["name"]), model.coordinate_names.index("elbow_flex")
    P = T @ (r[np.asarray(model.actuated_muscles)] @ qd)
    return total_energy(model, q, qd), P, L[i], r[i, e]


def _triceps_record(model, q, L, moment_arm, dt):
    """Wrapping-triceps numbers along ``q`` (n, nq) sampled every ``dt`` s, from its path lengths ``L``
    (n,) m and moment arms (n,) m: the straight line origin–insertion (m), wrapped flags."""
    i = model.muscle_names.index(TRICEPS["name"])
    R, p = (np.asarray(x) for x in body_transforms(model, jnp.asarray(q)))
    ends = [p[:, model.body_names.index(b)] + R[:, model.body_names.index(b)] @ np.asarray(x)
            for b, x in (TRICEPS["origin"], TRICEPS["insertion"])]  # a two-point muscle: its ends
    L0 = np.linalg.norm(ends[1] - ends[0], axis=-1)
    return dict(L=L, L_straight=L0, wrapped=L - L0 > 1e-7, moment_arm=moment_arm, index=i, dt=dt,
                mass=float(np.sum(np.asarray(model.mp_mass)[i])))


def _save_figure(fig, path: Path):
    """Write a figure atomically (never a half-written file at ``path``)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=path.suffix)
    os.close(fd)
    try:
        fig.savefig(tmp, dpi=110)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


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
    half = 0.035  # around the cylinder: where the wrapped path leaves the straight line
    ax.set_xlim(c[0] - half, c[0] + half)
    ax.set_ylim(c[1] - 1.0 * half, c[1] + 1.8 * half)
    ax.set_aspect("equal")
    ax.set_xlabel("x anterior, humerus frame (m)")
    ax.set_ylabel("y along the humerus (m)")
    ax.set_title("triceps_medial at the elbow (inertial run): mass points (dots),\nstraight line (dotted), TRI "
                 f"cylinder (circle, r = {radius * 100:.1f} cm); bones grey; humerus frame", fontsize=9)
    ax.legend(fontsize=7, loc="lower left")


def _stick_panel(ax, model, runs, frames):
    """The whole arm in the sagittal plane (x anterior, y up, m) at a few frames: humerus and forearm + hand
    as lines from the shoulder, inertial run solid, massless dashed."""
    import matplotlib.pyplot as plt

    hum, fore = model.body_names.index("humerus"), model.body_names.index("forearm")
    hand = np.array([0.0, -(DE_LEVA["forearm"][1] + DE_LEVA["hand"][1]), 0.0])  # hand tip, forearm frame
    colors = plt.cm.viridis(np.linspace(0.0, 0.85, len(frames)))
    for label, ls in (("inertial", "-"), ("massless", "--")):
        r = runs[label]
        R, p = (np.asarray(x) for x in body_transforms(model, jnp.asarray(r["q"][frames])))
        for col, f, Rf, pf in zip(colors, frames, R, p):
            pts = np.array([pf[hum], pf[fore], pf[fore] + Rf[fore] @ hand])
            ax.plot(pts[:, 0], pts[:, 1], ls, color=col, lw=2.0 if ls == "-" else 1.3, marker="o", ms=3,
                    label=f"t = {r['t'][f]:.2f} s" if label == "inertial" else None)
    ax.plot([], [], "k-", label="inertial muscles")
    ax.plot([], [], "k--", label="massless muscles")
    ax.set_aspect("equal")
    ax.set_xlabel("x anterior (m)")
    ax.set_ylabel("y up (m)")
    ax.set_title("the arm in the sagittal plane (shoulder at the origin)", fontsize=9)
    ax.legend(fontsize=7, loc="best", framealpha=0.7)


def _key_frames(elbow, wrapped):
    """Frames of the close-up: the start, peak flexion, the reach (least flexion after the peak), the end;
    a wrapped and a straight state where both occur."""
    peak = int(np.argmax(elbow))
    frames = [0, peak, peak + int(np.argmin(elbow[peak:])), len(elbow) - 1]
    for want in (True, False):
        if want in wrapped and not any(wrapped[f] == want for f in frames):
            idx = np.flatnonzero(wrapped == want)
            frames.append(int(idx[len(idx) // 2]))
    return sorted(set(frames))[:5]


def _labels(model):
    from .forward_tool import state_labels

    return state_labels(model, JOINT_OF) + [f"/forceset/{m}|tendon_force" for m in model.muscles.names]


def _write_states(path, model, run, label, dt, integrator):
    """One run as an OpenSim storage file (module docstring: states with OpenSim's labels, tendon forces)."""
    from .io import Storage, write_storage

    labels = ["time"] + _labels(model)
    data = np.column_stack([run["t"], run["q"], run["qd"], run["activation"], run["fiber"], run["tendon_force"]])
    header = ["musculax demo", "version=1", f"nRows={len(run['t'])}", f"nColumns={len(labels)}", "inDegrees=no",
              f"musculax demo: reach, {label} muscles, {integrator}, dt={dt:g} s; tendon forces in N"]
    write_storage(path, Storage(header, labels, data))
    return path


def _write_controls(path, model, t, u):
    """The excitations as an OpenSim controls file (time s, one column per actuator, 1)."""
    from .io import Storage, write_storage

    labels = ["time", *model.actuator_names]
    header = ["musculax demo excitations", "version=1", f"nRows={len(t)}", f"nColumns={len(labels)}",
              "inDegrees=no", "musculax demo: the reach's muscle excitations (0-1), held over each step"]
    write_storage(path, Storage(header, labels, np.column_stack([t, u])))
    return path


def _write_animation(out_dir: Path, model, t, q, activation):
    """The inertial run as a video coloured by activation: the whole arm (left) and an elbow close-up in
    the humerus frame (right). MP4 when imageio-ffmpeg is installed, else a GIF. Returns the path."""
    from .viz import prepare, render_scene, write_frames
    from .viz.results import Motion

    try:
        import imageio_ffmpeg  # noqa: F401
        ext = ".mp4"
    except ImportError:
        ext = ".gif"
    a = np.full((len(t), model.n_muscles), np.nan)  # per model muscle; NaN for one without a force model
    a[:, np.asarray(model.actuated_muscles)] = activation
    scene = prepare(model, Motion(t, q, {"activation": a}), fps=ANIMATION_FPS, color_by="activation")
    whole = render_scene(scene, camera="side", size=(480, 480), title="example arm reaching, inertial muscles")
    elbow = (0.0, -DE_LEVA["upper_arm"][1] + 0.03, 0.0)  # 3 cm above the elbow centre, humerus frame
    close = render_scene(scene, camera="side", size=(480, 480), follow="humerus", centre=elbow, scale=0.16,
                         title="elbow close-up, humerus frame")
    path = out_dir / f"arm_reach{ext}"
    write_frames(path, np.concatenate([whole, close], axis=2), ANIMATION_FPS)
    return path


class _Clock:
    """Wall time per part of the demo (s), compilation included: ``clock(name)`` ends the part ``name``."""

    def __init__(self):
        self.parts, self._t = {}, time.perf_counter()

    def __call__(self, name):
        now = time.perf_counter()
        self.parts[name] = now - self._t
        self._t = now


def _movement(t, q, coords):
    """Landmarks of one run's reach (angles deg, times s): the elbow's peak flexion within the lift-and-flex
    and reach phases, its least flexion after it until the arm is lowered (the extension carries on into
    the lowering), the shoulder's peak, the end."""
    el, sh = (np.degrees(q[:, coords.index(c)]) for c in ("elbow_flex", "shoulder_flex"))
    flex = (t >= PHASES[0][1]) & (t <= PHASES[1][2])
    peak = int(np.flatnonzero(flex)[np.argmax(el[flex])]) if flex.any() else int(np.argmax(el))
    upto = max(peak + 1, int(np.searchsorted(t, PHASES[2][2], side="right")))
    reach = peak + int(np.argmin(el[peak:upto]))
    return dict(elbow_start_deg=float(el[0]), elbow_peak_deg=float(el[peak]), elbow_peak_t_s=float(t[peak]),
                elbow_reach_deg=float(el[reach]), elbow_reach_t_s=float(t[reach]),
                shoulder_max_deg=float(sh.max()), shoulder_max_t_s=float(t[np.argmax(sh)]),
                end_deg=(float(sh[-1]), float(el[-1])))


def run_demo(out_dir="musculax-demo", duration=2.0, dt=DT, integrator="rk4", quiet=False, animation=True):
    """Drive the example arm through :data:`REACH` twice (muscle mass in the muscles / massless muscles).

    ``duration`` s (the pattern ends at 1.5 s; then every muscle is at the tone and the arm settles back
    to rest), time step ``dt`` s.
    Writes the figure, the two runs, the controls and (``animation``) the video into ``out_dir`` (module
    docstring); returns a dict of summary numbers (angles in degrees, times in s, forces in N, energies
    in J) and prints them unless ``quiet``.
    """
    t_start = time.perf_counter()
    clock = _Clock()
    out_dir = Path(out_dir)
    inertial, massless, pair = _arms()
    na = inertial.muscles.n
    s0 = initial_state(inertial, q=jnp.asarray(REST_POSE), activation=jnp.full(na, TONIC))
    n = int(round(duration / dt))
    u = excitations(inertial.actuator_names, dt * np.arange(n))  # held over each step
    tr = jax.vmap(lambda m: simulate(m, s0, dt=dt, n_steps=n, integrator=integrator, controls=jnp.asarray(u)))(pair)
    jax.block_until_ready(tr)
    t = np.asarray(tr.t[0])
    clock("simulation")
    runs = {}
    for i, label in enumerate(RUNS):
        r = {k: np.asarray(getattr(tr, k)[i]) for k in ("q", "qd", "activation", "fiber", "tendon_force")}
        if not np.all(np.isfinite(r["q"])):
            raise FloatingPointError(f"the {label} run diverged (try a smaller --dt)")
        E, P, L_tri, r_tri = _per_frame(_frame_quantities, _member(pair, i), r["q"], r["qd"], r["tendon_force"])
        # work by the muscles since t = 0 (trapezoid rule) against the change of mechanical energy
        W = np.concatenate([[0.0], np.cumsum(0.5 * (P[1:] + P[:-1]) * dt)])
        r.update(t=t, E=E, P=P, W=W, dE=E - E[0], L_tri=L_tri, r_tri=r_tri)
        runs[label] = r
    clock("energy and paths")
    a, b = runs["inertial"], runs["massless"]
    coords = inertial.coordinate_names
    d = a["q"] - b["q"]
    k = np.argmax(np.abs(d), axis=0)
    summary = dict(
        model="example arm (models.arm(triceps=True)): shoulder and elbow hinges, 6 Thelen2003 muscles, "
              "triceps_medial wrapping over the elbow cylinder (learned mode)",
        total_mass_kg=inertial.total_mass(),
        massless_total_mass_kg=massless.total_mass(),
        muscle_mass_kg=float(jnp.sum(inertial.mp_mass)),
        mass_policy="conserve",
        elbow_spring=ELBOW_SPRING,
        rest_pose_deg=tuple(float(np.degrees(v)) for v in REST_POSE),
        excitations=REACH, tonic=TONIC, duration_s=float(t[-1]), dt_s=dt, integrator=integrator,
        movement={lab: _movement(t, r["q"], coords) for lab, r in runs.items()},
        peak_angle_difference_deg={c: float(np.degrees(d[k[j], j])) for j, c in enumerate(coords)},
        peak_angle_difference_t_s={c: float(t[k[j]]) for j, c in enumerate(coords)},
        peak_tendon_force_N={m: {lab: float(runs[lab]["tendon_force"][:, j].max()) for lab in RUNS}
                             for j, m in enumerate(inertial.muscles.names)},
        peak_tendon_force_t_s={m: float(t[np.argmax(a["tendon_force"][:, j])])
                               for j, m in enumerate(inertial.muscles.names)},
        energy={lab: dict(work_J=float(r["W"][-1]), delta_E_J=float(r["dE"][-1]),
                          abs_work_J=float(np.sum(0.5 * np.abs(r["P"][1:] + r["P"][:-1]) * dt)),
                          max_residual_J=float(np.max(np.abs(r["dE"] - r["W"])))) for lab, r in runs.items()},
        wall_time_s=None,
    )
    stride = max(1, int(round(5e-3 / dt)))  # the triceps record every ≈ 5 ms of the inertial run
    tri = _triceps_record(inertial, a["q"][::stride], a["L_tri"][::stride], a["r_tri"][::stride], dt * stride)
    w, tw = tri["wrapped"], t[::stride]
    summary["triceps"] = dict(name=TRICEPS["name"], mass_kg=tri["mass"], wrapped_fraction=float(np.mean(w)),
                              wrapped_t_s=(float(tw[w].min()), float(tw[w].max())) if w.any() else None,
                              max_wrap_lengthening_m=float(np.max(tri["L"] - tri["L_straight"])),
                              moment_arm_range_m=(float(tri["moment_arm"].min()), float(tri["moment_arm"].max())))

    clock("triceps and summary")
    _figure(out_dir / "arm_reach.png", inertial, runs, u, tri, stride, summary)
    summary["figure"] = str(out_dir / "arm_reach.png")
    summary["results"] = [str(_write_states(out_dir / f"arm_reach_{lab}.sto", inertial, r, lab, dt, integrator))
                          for lab, r in runs.items()]
    summary["controls"] = str(_write_controls(out_dir / "arm_reach_controls.sto", inertial, t[:-1], u))
    clock("figure and files")
    if animation:
        summary["animation"] = str(_write_animation(out_dir, inertial, t, a["q"], a["activation"]))
        clock("animation")
    summary["wall_time_s"] = time.perf_counter() - t_start
    summary["timings_s"] = clock.parts
    if not quiet:
        print(format_summary(summary))
    return summary


def _figure(path, model, runs, u, tri, stride, summary):
    """Joint angles of both runs, their difference, excitations and activations, tendon forces, the energy
    bookkeeping (left, one time axis); the triceps close-up and the arm at a few frames (right)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    a, b = runs["inertial"], runs["massless"]
    t = a["t"]
    fig = plt.figure(figsize=(15, 14))
    gs = fig.add_gridspec(5, 2, width_ratios=(1.45, 1.0))
    ax = [fig.add_subplot(gs[0, 0])]
    ax += [fig.add_subplot(gs[k, 0], sharex=ax[0]) for k in range(1, 5)]
    side = fig.add_subplot(gs[:3, 1])
    stick = fig.add_subplot(gs[3:, 1])
    for label, r, ls in (("inertial", a, "-"), ("massless", b, "--")):
        for i, c in enumerate(model.coordinate_names):
            ax[0].plot(t, np.degrees(r["q"][:, i]), ls, color=f"C{i}", label=f"{c} ({label} muscles)")
    edges = np.diff(np.concatenate([[0], tri["wrapped"].astype(int), [0]]))
    ts = t[::stride]
    for k, (i0, i1) in enumerate(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1))):
        ax[0].axvspan(ts[i0], ts[i1 - 1], color="tab:orange", alpha=0.15, lw=0,
                      label="triceps_medial wraps (inertial run)" if k == 0 else None)
    for name, t0, t1 in PHASES:
        if t0 < t[-1]:
            ax[0].annotate(name, ((t0 + min(t1, t[-1])) / 2, 1.01), xycoords=("data", "axes fraction"),
                           ha="center", va="bottom", fontsize=8)
            for x in ax:
                x.axvspan(t0, min(t1, t[-1]), color="0.5", alpha=0.06, lw=0, zorder=0)
    for i, c in enumerate(model.coordinate_names):
        ax[1].plot(t, np.degrees(a["q"][:, i] - b["q"][:, i]), color=f"C{i}", label=c)
    names = model.muscles.names
    tu = np.append(t[:-1], t[-1])
    uu = np.vstack([u, u[-1:]])
    for j, m in enumerate(names):
        ax[2].plot(tu, uu[:, model.actuator_names.index(m)], ":", color=f"C{j}", lw=1.0)
        ax[2].plot(t, a["activation"][:, j], "-", color=f"C{j}", label=m)
        ax[3].plot(t, a["tendon_force"][:, j], "-", color=f"C{j}", label=m)
        ax[3].plot(t, b["tendon_force"][:, j], "--", color=f"C{j}", lw=0.9)
    res = ax[4].twinx()  # the balance's residual, on its own scale
    for label, r, ls in (("inertial", a, "-"), ("massless", b, "--")):
        ax[4].plot(t, r["W"], ls, color="C3", lw=2.2, alpha=0.6, label=f"muscle work W ({label})")
        ax[4].plot(t, r["dE"], ls, color="C0", lw=1.0, label=f"ΔE = E − E(0) ({label})")
        res.plot(t, 1e3 * (r["dE"] - r["W"]), ls, color="k", lw=0.9, label=f"ΔE − W ({label}), right axis")
    res.set_ylabel("ΔE − W (mJ)")
    lim = max(1e-3, 1.2e3 * max(np.max(np.abs(r["dE"] - r["W"])) for r in (a, b)))
    res.set_ylim(-lim, lim)
    res.legend(fontsize=7, loc="lower left", framealpha=0.7)
    ax[0].set_ylabel("joint angle (deg)")
    ax[1].set_ylabel("inertial − massless (deg)")
    ax[2].set_ylabel("excitation (dotted),\nactivation (1)")
    ax[3].set_ylabel("tendon force (N)\ninertial —, massless --")
    ax[4].set_ylabel("energy (J)")
    ax[4].set_xlabel("time (s)")
    for x in ax:
        x.legend(fontsize=7, loc="best", ncol=2, framealpha=0.7)
    frames = _key_frames(np.degrees(a["q"][::stride, 1]), tri["wrapped"])
    _sagittal_panel(side, model, a["q"][::stride], tri, frames)
    _stick_panel(stick, model, runs, [f * stride for f in frames])
    fig.suptitle(f"Muscle-driven reach of the example arm: {summary['muscle_mass_kg']:.2f} kg of "
                 f"{summary['total_mass_kg']:.2f} kg in the muscles (inertial) vs massless muscles, same excitations "
                 f"({summary['integrator']}, dt = {summary['dt_s']:g} s)")
    fig.tight_layout(rect=(0, 0, 1, 0.975))
    _save_figure(fig, path)
    plt.close(fig)


def format_summary(s) -> str:
    """The printed summary of :func:`run_demo`'s dict."""
    tri = s["triceps"]
    k, rest = s["elbow_spring"]
    lines = [
        "musculax demo: muscle-driven reach of the example arm, inertial vs massless muscles",
        f"  model: {s['model']}; passive elbow spring {k:g} N·m/rad about {np.degrees(rest):.0f}°",
        f"  mass: total {s['total_mass_kg']:.3f} kg in both runs (massless {s['massless_total_mass_kg']:.3f} kg); "
        f"{s['muscle_mass_kg']:.3f} kg of it ({s['muscle_mass_kg'] / s['total_mass_kg']:.0%}) in the muscles in the "
        "inertial run",
        f"  mass policy: {s['mass_policy']} (physiological muscle mass taken out of the segments along each path)",
        f"  start: at rest, shoulder {s['rest_pose_deg'][0]:.1f}°, elbow {s['rest_pose_deg'][1]:.1f}°, activations "
        f"{s['tonic']:g}, fibres equilibrated (initial_state)",
        f"  excitations (feed-forward, the same in both runs; {s['tonic']:g} outside the knots, linear between them):",
    ]
    for group, knots in s["excitations"].items():
        lines.append(f"    {group} ({', '.join(GROUPS[group])}): " + ", ".join(f"{u:g} at {t:.2f} s" for t, u in knots))
    lines.append("  phases: " + "; ".join(f"{name} {t0:.2f}–{t1:.2f} s" for name, t0, t1 in PHASES))
    for lab, mv in s["movement"].items():
        lines.append(f"  {lab + ' run:':13s} elbow {mv['elbow_start_deg']:.0f}° → {mv['elbow_peak_deg']:.0f}° at "
                     f"{mv['elbow_peak_t_s']:.2f} s → {mv['elbow_reach_deg']:.0f}° at {mv['elbow_reach_t_s']:.2f} s; "
                     f"shoulder up to {mv['shoulder_max_deg']:.0f}° at {mv['shoulder_max_t_s']:.2f} s; at "
                     f"{s['duration_s']:.2f} s shoulder {mv['end_deg'][0]:.0f}°, elbow {mv['end_deg'][1]:.0f}°")
    wr = tri["wrapped_t_s"]
    lines.append(f"  {tri['name']} ({tri['mass_kg'] * 1000:.0f} g) wraps over the elbow cylinder in "
                 f"{tri['wrapped_fraction']:.0%} of the inertial run"
                 + (f" ({wr[0]:.2f}–{wr[1]:.2f} s, adding up to {tri['max_wrap_lengthening_m'] * 1000:.1f} mm)"
                    if wr else ""))
    lines.append(f"  {s['duration_s']:.2f} s, {s['integrator']}, dt = {s['dt_s']:g} s")
    for c, v in s["peak_angle_difference_deg"].items():
        lines.append(f"  peak {c} difference, inertial − massless: {v:+.2f}° at "
                     f"{s['peak_angle_difference_t_s'][c]:.2f} s")
    lines.append("  peak tendon force, inertial (massless) run:")
    for m, v in s["peak_tendon_force_N"].items():
        lines.append(f"    {m:17s} {v['inertial']:6.1f} N at {s['peak_tendon_force_t_s'][m]:.2f} s "
                     f"({v['massless']:.1f} N)")
    lines.append("  energy: muscle work on the skeleton W = ∫ T·(−L̇) dt vs change of mechanical energy ΔE "
                 "(kinetic + gravity + spring):")
    for lab, e in s["energy"].items():
        lines.append(f"    {lab:8s} W {e['work_J']:+.4f} J, ΔE {e['delta_E_J']:+.4f} J, max |ΔE − W| "
                     f"{e['max_residual_J']:.1e} J ({e['max_residual_J'] / e['abs_work_J']:.1e} of ∫|P| dt = "
                     f"{e['abs_work_J']:.3f} J)")
    lines.append("    (the inertial run's balance steps where a biceps_long mass point passes one of its path points:")
    lines.append("     the sliding material turns a corner there and its velocity jumps; docs/ARCHITECTURE.md)")
    lines.append(f"  figure: {s['figure']}")
    if s.get("animation"):
        lines.append(f"  animation: {s['animation']} (inertial run, muscles coloured by activation)")
    for r in s.get("results", []):
        lines.append(f"  result: {r}  (musculax plot / animate / export-html read it)")
    lines.append(f"  controls: {s['controls']}")
    parts = ", ".join(f"{k} {v:.0f} s" for k, v in s.get("timings_s", {}).items())
    lines.append(f"  wall time {s['wall_time_s']:.1f} s, compilation included" + (f" ({parts})" if parts else ""))
    return "\n".join(lines)
