"""Muscle mass in muscle-driven forward simulation, explained by the mass points' generalized forces (issue 11).

The muscle-driven runs of tests/test_forward_opensim.py (same durations, excitation ranges and
patterns: constant per muscle, and 3 Hz sines, both piecewise linear with knots every 10 ms; the
muscle state equilibrated at the default pose; RK4, dt = 1e-4 s) are made twice: with massless
muscles (OpenSim's model) and with physiological muscle mass, ``load_osim(path,
muscle_mass="physiological")`` under the default policy ``mass_policy="conserve"`` (each muscle's
mass is taken out of the bodies its path lies along; total mass unchanged). Then, along the
physiological trajectory (q, q̇, q̈ at every step), the difference between the two models'
equations of motion is the generalized force

    τ_m(t) = −(M_phys − M_massless) q̈ + (f_phys − f_massless)       (nq,) N·m or N

(``mx.forward`` / ``mx.mass_matrix`` / ``mx.bias_force``), and the massless model driven by the
same controls *plus* τ_m(t) as a prescribed external generalized force (a function of time only,
interpolated between the steps by a cubic) must reproduce the physiological run. τ_m is split

* by term: inertial ``−ΔM q̈``, velocity-dependent ``Δf(q, q̇) − Δf(q, 0)`` (Coriolis and
  centrifugal), gravity ``Δf(q, 0)`` (the passive forces are the same in both models and cancel);
* by origin: the mass points themselves, and the bodies' removed mass (a third model, the
  physiological one with the mass points' mass set to zero: bodies lightened, muscles massless).

How close to RK4's own error: the physiological run is repeated at 2 dt (step doubling), and the
whole construction at dt/2 (over the first half), whose reproduction error should fall with the
step; the mass points' velocity jumps (a point crossing a bent path point, METHOD §5.2), where
τ_m jumps within a step, are located from their positions.

arm26's wrapped mass points do not compile in reasonable time (docs/BENCHMARKS.md: its velocity
stage > 600 s), so arm26 is run with its wrap surfaces switched off (``model.without_wraps``: every
path its path-point polyline; the conserve bookkeeping is computed on those polylines anyway),
from elbow 0.7 rad with excitations 0.05 … 0.25 (inside its ranges throughout); it is the one
model of the three whose base is fixed, so gravity acting on the moved mass shows there.

Run:  PYTHONPATH=src .venv/bin/python experiments/muscle_mass_forward.py [MODEL ...]
(about 10 min on 2 shared cores). Writes docs/images/muscle_mass_forward_<model>.png and prints
the numbers of docs/EXPERIMENTS.md.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

import musculax as mx  # noqa: E402
from musculax.integrators.controls import Controls, cubic_in_time  # noqa: E402
from musculax.io import coordinate_motion_types  # noqa: E402
from musculax.model import without_wraps  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
MODELS = ROOT.parent / "shared" / "models"
IMAGES = ROOT / "docs" / "images"
DT, KNOT_DT = 1e-4, 0.01
#: model: (duration s, excitation low, high, initial q or None for the default pose). The first two
#: are tests/test_forward_opensim.py's CASES. arm26 (wraps off) starts with the elbow at 0.7 rad.
CASES = {"Tug_of_War_Millard": (0.5, 0.2, 0.8, None), "leg6dof9musc": (0.3, 0.01, 0.1, None),
         "arm26": (0.5, 0.05, 0.25, (0.0, 0.7))}


def load(name):
    """(massless, physiological, bodies-lightened-only) models of ``name``."""
    path = MODELS / f"{name}.osim"
    m0 = mx.load_osim(path, warn=False)
    mp = mx.load_osim(path, warn=False, muscle_mass="physiological")
    if name == "arm26":
        m0, mp = without_wraps(m0), without_wraps(mp)
    ml = dataclasses.replace(mp, mp_mass=jnp.zeros_like(mp.mp_mass), inertial=())
    return m0, mp, ml


def patterns(n, lo, hi, T):
    """``(knot times (K,) s, {pattern: excitations (K, n)})``: constant (``lo`` … ``hi`` over the
    muscles) and 3 Hz sines between ``lo`` and ``hi`` with phases spread over the muscles."""
    t = np.linspace(0.0, T, int(round(T / KNOT_DT)) + 1)
    const = np.tile(lo + (hi - lo) * np.arange(n) / max(n - 1, 1), (len(t), 1))
    phase = np.linspace(0.0, np.pi, n)
    sine = 0.5 * (lo + hi) + 0.5 * (hi - lo) * np.sin(2 * np.pi * 3.0 * t[:, None] + phase[None, :])
    return t, {"constant": const, "sine": sine}


@jax.jit
def _phys_terms(model, q, qd, a, fl, u):
    """q̈, M, f at each row of the physiological run (muscle state and controls included)."""
    def one(q, qd, a, fl, u):
        d = mx.forward(model, q, qd, None, activation=a, fiber=fl, controls=u)
        return d.qdd, d.M, d.bias
    return jax.vmap(one)(q, qd, a, fl, u)


def fall_acceleration(model):
    """q̈_g (nq,): every body falling at g, for a model whose base floats with ground-axis
    translations (leg6dof9musc's pelvis_tx, pelvis_ty); ``None`` for a model fixed to ground."""
    if "pelvis_ty" not in model.coordinate_names:
        return None
    g = np.zeros(model.nq)
    g[model.coordinate_names.index("pelvis_ty")] = float(np.asarray(model.gravity)[1])
    return g


def generalized_force_split(models, tr, u):
    """τ_m (n+1, nq) along trajectory ``tr`` of the physiological model, and its parts.

    Returns ``(parts, qdd)``: ``parts[origin][term]`` (n+1, nq) for origin "points" (the mass
    points: physiological minus bodies-lightened model), "bodies" (the bodies' removed mass:
    lightened minus massless) and "all" (their sum), term "inertial" (−ΔM q̈), "velocity"
    (Δf(q, q̇) − Δf(q, 0)) and "gravity" (Δf(q, 0)); ``parts["total"]`` = τ_m computed in one go
    (−(M_phys − M_massless) q̈ + f_phys − f_massless); ``qdd`` (n+1, nq) the physiological q̈."""
    m0, mp, ml = models
    q, qd = tr.q, tr.qd
    qdd, Mp, fp = _phys_terms(mp, q, qd, tr.activation, tr.fiber, u)
    rest = jnp.zeros_like(qd)
    M = {"p": Mp, "0": mx.mass_matrix(m0, q), "l": mx.mass_matrix(ml, q)}
    f = {"p": fp, "0": mx.bias_force(m0, q, qd), "l": mx.bias_force(ml, q, qd)}
    g = {"p": mx.bias_force(mp, q, rest), "0": mx.bias_force(m0, q, rest), "l": mx.bias_force(ml, q, rest)}

    def part(a, b):  # generalized force of model a's mass distribution minus model b's
        return {"inertial": -jnp.einsum("nij,nj->ni", M[a] - M[b], qdd),
                "velocity": (f[a] - f[b]) - (g[a] - g[b]), "gravity": g[a] - g[b]}

    out = {"points": part("p", "l"), "bodies": part("l", "0"), "all": part("p", "0")}
    out["total"] = -jnp.einsum("nij,nj->ni", M["p"] - M["0"], qdd) + f["p"] - f["0"]
    qg = fall_acceleration(m0)
    if qg is not None:
        # free-floating base: the common fall, −ΔM q̈_g, cancels the gravity term (uniform gravity
        # does not act on the relative motion); what is left is the inertia of the relative motion
        fall = -jnp.einsum("nij,j->ni", M["p"] - M["0"], jnp.asarray(qg))
        out["relative"] = {"inertial": out["all"]["inertial"] - fall, "velocity": out["all"]["velocity"],
                           "gravity": out["all"]["gravity"] + fall}
    return jax.tree_util.tree_map(np.asarray, out), np.asarray(qdd)


def velocity_jumps(model, q, dt):
    """Times (s) and muscle names where a mass point's velocity jumps along ``q`` (n+1, nq): a point
    crossing a path point where the path bends (METHOD §5.2). From the second difference of its
    positions, |Δ²x|/dt: about |ẍ| dt where the motion is smooth, |Δv| at a jump; a step is flagged
    where it exceeds 3× its value 3 steps before and after and by more than 1e-3 m/s."""
    x = np.asarray(mx.mass_point_positions(model, jnp.asarray(q)))  # (n+1, nm, K, 3) m
    dv = np.linalg.norm(x[2:] - 2 * x[1:-1] + x[:-2], axis=-1) / dt  # (n-1, nm, K) m/s
    pad = np.pad(dv, ((3, 3), (0, 0), (0, 0)), mode="edge")
    around = np.maximum(pad[:-6], pad[6:])
    hit = (dv > 3 * around) & (dv - around > 1e-3)
    rows, mus, _ = np.nonzero(hit)
    events = []  # one per crossing: a crossing between two samples flags two consecutive rows
    for r, m in sorted(set(zip(rows.tolist(), mus.tolist())), key=lambda e: (e[1], e[0])):
        if not events or events[-1][1] != m or r - events[-1][2] > 2:
            events.append([r, m, r])
        else:
            events[-1][2] = r
    events.sort()
    return np.array([(e[0] + 1) * dt for e in events]), [model.muscle_names[e[1]] for e in events]


def simulate_both(models, s0, ctl, dt, n):
    """Physiological and massless runs, and the massless run + prescribed τ_m(t) (n+1 rows each)."""
    m0, mp, _ = models
    trp = mx.simulate(mp, s0, dt=dt, n_steps=n, controls=ctl)
    tr0 = mx.simulate(m0, s0, dt=dt, n_steps=n, controls=ctl)
    u = jax.vmap(lambda t: ctl.at(0, t, None))(trp.t)
    split, qdd = generalized_force_split(models, trp, u)
    trr = mx.simulate(m0, s0, cubic_in_time(split["total"], dt), dt=dt, n_steps=n, controls=ctl)
    return trp, tr0, trr, split, qdd


def run_case(name, models, pattern, t_knots, values, q0):
    m0, mp, ml = models
    T = float(t_knots[-1])
    n = int(round(T / DT))
    ctl = Controls(jnp.asarray(values), jnp.asarray(t_knots), kind="table")
    s0 = mx.initial_state(m0, q0)  # the muscle state does not depend on mass: same start for both
    t1 = time.perf_counter()
    trp, tr0, trr, split, qdd = simulate_both(models, s0, ctl, DT, n)
    # how far from RK4's own error: the physiological run at 2 DT (the same n steps, so the same
    # compiled programs, cover 2 T; the first T is compared) and the whole construction at DT/2
    # (over T/2), whose reproduction error should fall with the step
    tr2 = mx.simulate(mp, s0, dt=2 * DT, n_steps=n, controls=ctl)
    step_doubling = np.abs(np.asarray(trp.q)[::2] - np.asarray(tr2.q)[:n // 2 + 1]).max(0)
    h_p, _, h_r, _, _ = simulate_both(models, s0, ctl, DT / 2, n)
    err_half = np.abs(np.asarray(h_r.q) - np.asarray(h_p.q)).max(0)
    wall = time.perf_counter() - t1
    qp, q0_, qr = (np.asarray(x.q) for x in (trp, tr0, trr))
    res = dict(name=name, pattern=pattern, t=np.asarray(trp.t), q_phys=qp, dq=qp - q0_, err=qr - qp, split=split,
               qdd=qdd, step_doubling=step_doubling, moved=np.abs(qp - qp[0]).max(0),
               err_first_half=np.abs(qr - qp)[: n // 2 + 1].max(0), err_half_step=err_half,
               err_a=np.abs(np.asarray(trr.activation) - np.asarray(trp.activation)).max(),
               err_fl=np.abs(np.asarray(trr.fiber) - np.asarray(trp.fiber)).max(),
               da=np.abs(np.asarray(tr0.activation) - np.asarray(trp.activation)).max(),
               dfl=np.abs(np.asarray(tr0.fiber) - np.asarray(trp.fiber)).max(),
               in_range=bool(np.all((qp >= np.asarray(mp.q_lower)) & (qp <= np.asarray(mp.q_upper)))
                             and np.all((q0_ >= np.asarray(m0.q_lower)) & (q0_ <= np.asarray(m0.q_upper)))),
               margin=float(min((np.minimum(qp, q0_) - np.asarray(m0.q_lower)).min(),
                                (np.asarray(m0.q_upper) - np.maximum(qp, q0_)).min())),
               wall=wall)
    res["jump_t"], res["jump_muscle"] = velocity_jumps(mp, qp, DT)
    return res


def rms(x):
    return np.sqrt(np.mean(x ** 2, 0))


def summarize(name, models, res):
    m0 = models[0]
    units = ["rad" if k == "rotational" else "m" for k in coordinate_motion_types(m0)]
    tunits = ["N·m" if u == "rad" else "N" for u in units]
    sp = res["split"]
    grp = "relative" if "relative" in sp else "all"
    print(f"\n## {name}{' (wraps off)' if name == 'arm26' else ''}: {res['pattern']}, {res['t'][-1]:.2f} s, "
          f"in range: {res['in_range']} (closest {res['margin']:.3g} to a range end), wall {res['wall']:.1f} s")
    head = ("inertial of the motion relative to the fall / velocity / gravity + fall inertia" if grp == "relative"
            else "inertial / velocity / gravity")
    print(f"| coordinate | moved | max abs Δq | max abs τ_m | RMS of τ_m's terms: {head} | mass points / bodies' removed "
          "mass (RMS) | reproduction error | same, first half: dt / dt/2 | step doubling abs(q_dt − q_2dt) |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for j, c in enumerate(m0.coordinate_names):
        terms = " / ".join(f"{rms(sp[grp][k])[j]:.2e}" for k in ("inertial", "velocity", "gravity"))
        origin = " / ".join(f"{rms(sum(sp[o].values()))[j]:.2e}" for o in ("points", "bodies"))
        print(f"| {c} | {res['moved'][j]:.3g} {units[j]} | {np.abs(res['dq'][:, j]).max():.2e} {units[j]} "
              f"| {np.abs(sp['total'][:, j]).max():.2e} {tunits[j]} | {terms} {tunits[j]} | {origin} {tunits[j]} "
              f"| {np.abs(res['err'][:, j]).max():.1e} {units[j]} | {res['err_first_half'][j]:.1e} / "
              f"{res['err_half_step'][j]:.1e} | {res['step_doubling'][j]:.1e} |")
    print(f"activation: max abs difference {res['da']:.2e}, reproduced to {res['err_a']:.1e}; "
          f"fibre length: {res['dfl']:.2e} m, reproduced to {res['err_fl']:.1e} m")
    if len(res["jump_t"]):
        first = list(zip(res["jump_t"], res["jump_muscle"]))
        print(f"mass-point velocity jumps (a point crossing a bent path point): {len(first)}: "
              + ", ".join(f"{m} {t:.4f} s" for t, m in first))
    else:
        print("mass-point velocity jumps: none")
    parts = sum(sp[o][k] for o in ("points", "bodies") for k in ("inertial", "velocity", "gravity"))
    print(f"split check: max abs(sum of the six parts − τ_m) = {np.abs(parts - sp['total']).max():.1e}")
    if grp == "relative":
        print(f"free fall: max abs(gravity term + fall inertia) = {np.abs(sp['relative']['gravity']).max():.1e}, "
              f"of a gravity term up to {np.abs(sp['all']['gravity']).max():.2e}")


def figure(name, models, res, path):
    m0 = models[0]
    kinds = coordinate_motion_types(m0)
    names = m0.coordinate_names
    t = res["t"]
    sp = res["split"]
    grp = "relative" if "relative" in sp else "all"
    fig, ax = plt.subplots(2, 2, figsize=(11, 7.5), constrained_layout=True)
    fig.suptitle(f"{name}{' (wrap surfaces off)' if name == 'arm26' else ''}, {res['pattern']} excitations, RK4 "
                 f"dt = {DT:g} s: physiological muscle mass (mass_policy='conserve') vs massless")
    rot = [j for j, k in enumerate(kinds) if k == "rotational"]
    tra = [j for j, k in enumerate(kinds) if k != "rotational"]

    def two_axes(a, y, ylab_r, ylab_t, logy=False):
        axes = []
        for idx, ls, lab, target in ((rot, "-", ylab_r, a), (tra, "--", ylab_t, None)):
            if not idx:
                continue
            b = target or (a.twinx() if rot else a)
            lab = lab if rot else lab.replace(", dashed", "")
            for j in idx:
                b.plot(t, np.abs(y[:, j]) if logy else y[:, j], ls, color=f"C{j}", label=names[j])
            if logy:
                b.set_yscale("log")
            b.set_ylabel(lab)
            axes.append(b)
        if logy and len(axes) == 2:  # one scale for both, so the curves compare
            lo_, hi_ = min(x.get_ylim()[0] for x in axes), max(x.get_ylim()[1] for x in axes)
            for x in axes:
                x.set_ylim(lo_, hi_)
        handles = sum((x.get_legend_handles_labels()[0] for x in axes), [])
        labels = sum((x.get_legend_handles_labels()[1] for x in axes), [])
        a.legend(handles, labels, fontsize=7, loc="best")
        a.set_xlabel("time (s)")

    two_axes(ax[0, 0], res["dq"], "q_phys − q_massless (rad)", "q_phys − q_massless (m), dashed")
    ax[0, 0].set_title("(a) effect of muscle mass on the coordinates")
    two_axes(ax[0, 1], sp["total"], "τ_m (N·m)", "τ_m (N), dashed")
    ax[0, 1].set_title("(b) generalized force of the moved mass, τ_m")
    j = max(rot or tra, key=lambda i: np.abs(sp["total"][:, i]).max())
    u = "N·m" if kinds[j] == "rotational" else "N"
    a = ax[1, 0]
    labels = {"inertial": "inertial −ΔM q̈" if grp == "all" else "inertial −ΔM (q̈ − q̈_fall)",
              "velocity": "velocity Δf(q,q̇) − Δf(q,0)",
              "gravity": "gravity Δf(q,0)" if grp == "all" else "gravity Δf(q,0) − ΔM q̈_fall (= 0)"}
    for k, col in (("inertial", "C0"), ("velocity", "C1"), ("gravity", "C2")):
        a.plot(t, sp[grp][k][:, j], color=col, label=labels[k])
    a.plot(t, sum(sp["points"].values())[:, j], ":", color="C3", label="mass points (all terms)")
    a.plot(t, sum(sp["bodies"].values())[:, j], ":", color="C4", label="bodies' removed mass (all terms)")
    a.plot(t, sp["total"][:, j], "k", lw=1.2, label="τ_m")
    a.set_xlabel("time (s)")
    a.set_ylabel(f"generalized force on {names[j]} ({u})")
    a.set_title(f"(c) τ_m on {names[j]}, by term and by origin")
    a.legend(fontsize=7)
    two_axes(ax[1, 1], np.maximum(np.abs(res["err"]), 1e-18), "abs(q_repro − q_phys) (rad)",
             "abs(q_repro − q_phys) (m), dashed", logy=True)
    for tj in np.unique(res["jump_t"]):
        ax[1, 1].axvline(tj, color="0.6", lw=0.6, zorder=0)
    ax[1, 1].set_title("(d) massless + prescribed τ_m(t) vs physiological"
                       + ("\n(grey: a mass point crosses a bent path point)" if len(res["jump_t"]) else ""))
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(names):
    IMAGES.mkdir(parents=True, exist_ok=True)
    for name in names:
        models = load(name)
        m0, mp, ml = models
        print(f"\n# {name}: muscle masses (kg) " + ", ".join(
            f"{n} {m:.4f}" for n, m in zip(mp.muscle_names, np.asarray(mp.mp_mass).sum(1))))
        print(f"total mass {float(np.sum(m0.body_mass)):.4f} kg massless, "
              f"{float(np.sum(mp.body_mass) + np.sum(mp.mp_mass)):.4f} kg physiological (muscles "
              f"{float(np.sum(mp.mp_mass)):.4f} kg); moved: "
              + "; ".join(f"{b} {x:.4f} -> {y:.4f} kg" for b, x, y in zip(m0.body_names, np.asarray(m0.body_mass),
                                                                          np.asarray(mp.body_mass)) if x != y))
        T, lo, hi, q0 = CASES[name]
        t_knots, pats = patterns(mp.n_actuators, lo, hi, T)
        for pattern, values in pats.items():
            res = run_case(name, models, pattern, t_knots, values, q0)
            summarize(name, models, res)
            if pattern == "sine":
                figure(name, models, res, IMAGES / f"muscle_mass_forward_{name}.png")


if __name__ == "__main__":
    main(sys.argv[1:] or list(CASES))
