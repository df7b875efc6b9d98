"""Supplement §2 Fig. 2a: the sampling threshold l/L and artifacts near the wrap transition.

Training data discard wrapped paths whose arc is a small fraction of the path,
``0 < l/L < threshold`` (data.py), to keep the Jacobian discontinuity at the
wrap/no-wrap transition out of the data. The supplement reports obvious
simulation artifacts at 20 %, small ones at 10 % and almost none at 1 %. Here
three 6-layer, width-64 cylinder networks that differ only in the threshold
(20 %, 10 %, 1 %; same seed, data size and step budget) are driven through two
smooth motions in which the path goes from not touching the cylinder
(r = 0.1) to wrapping it, and compared with the exact geodesic path
(``cylinder_path(..., method="geodesic")`` + ``mass_points``):

* motion A ("close"): origin at ρ = 0.16 from the axis, insertion on a circle
  of radius 0.2 around the axis, turned at constant angular speed from 70° to
  170° (an elbow-like rotation). Wrapping starts at 111°, and l/L grows from
  0 to 26 %, so the motion crosses all three thresholds;
* motion B ("far"): origin (−0.8, 0.2, −0.3), insertion moved on a straight
  line at constant speed from (0.8, 0.3, 0.4) to (0.8, −0.15, 0.4). The line
  o–i sweeps towards the axis without crossing it, and l/L grows only from 0
  to 1.1 %, which is typical of end points far from a thin surface. So every
  wrapped configuration of B lies inside the gap that the 10 % and 20 %
  networks never saw.

Along each motion (t ∈ [0, 1] s, 2001 samples) we compute the K = 10 mass
points, their velocity and acceleration by nested ``jax.jvp`` in t (exact for
the network; for the exact path exact on either side of the transition, whose
velocity jump shows up only in the time series), the polyline length
origin → mass points → insertion, and the clearance of the mass points from
the cylinder (negative: the path cuts through the surface).

Run:  .venv/bin/python experiments/wrap_thresholds.py [--steps N] [--samples N]
(3–4.5 min on 2 shared CPU cores: three 15 000-step trainings of 35–55 s each, plus data generation)
Writes docs/experiments/wrap_thresholds.png and wrap_thresholds.md.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from musculax.io.files import write_atomic  # noqa: E402
import musculax  # noqa: E402,F401  (float64)
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
from musculax.wrapping import cylinder_path, generate_samples, mass_points, midpoint_fractions  # noqa: E402
from musculax.wrapping.network import NetConfig, apply, load_pretrained  # noqa: E402
from musculax.wrapping.train import train  # noqa: E402

OUT = Path(__file__).resolve().parents[1] / "docs" / "experiments"
THRESHOLDS = (0.20, 0.10, 0.01)
COLORS = {0.20: "tab:orange", 0.10: "tab:green", 0.01: "tab:red", "shipped": "tab:purple"}
LABELS = {0.20: "20 %", 0.10: "10 %", 0.01: "1 %", "shipped": "shipped (1 %, 150k steps)"}
R = 0.1                 # cylinder radius, m (inside the 0.01–0.2 training range)
K = 10
N_T = 2001              # time samples on t ∈ [0, 1] s
WINDOW = 0.1            # "near the transition": |t − t*| < WINDOW s


# ------------------------------------------------------------------ motions
def motion_a(t):
    """Origin fixed at ρ = 0.16; insertion on a circle ρ = 0.2, angle 70° → 170° at constant speed."""
    phi = jnp.deg2rad(70.0 + 100.0 * t)
    o = jnp.array([0.16, 0.0, -0.1])
    i = jnp.stack([0.2 * jnp.cos(phi), 0.2 * jnp.sin(phi), 0.1])
    return o, i


def motion_b(t):
    """Origin fixed far out; insertion on a line at constant speed, the line o–i sweeping towards the axis."""
    o = jnp.array([-0.8, 0.2, -0.3])
    i = jnp.array([0.8, 0.3, 0.4]) + t * jnp.array([0.0, -0.45, 0.0])
    return o, i


MOTIONS = {"A (close, insertion on a circle)": motion_a, "B (far, insertion on a line)": motion_b}


# ------------------------------------------------------------- kinematics
def _exact_points(o, i):
    return mass_points(cylinder_path(o, i, R, method="geodesic"), midpoint_fractions(K))


def kinematics(points_fn, motion, ts):
    """Mass points x, velocity v and acceleration a (each (T, K, 3)) along ``motion`` at times ``ts``.

    ``points_fn(o, i) -> (K, 3)``. v and a are forward-mode derivatives in t
    (``jax.jvp`` of ``jax.jvp``), so for the smooth networks they are exact and
    carry no finite-difference noise that could hide or fake an artifact.
    """
    f = lambda t: points_fn(*motion(t))  # noqa: E731

    def one(t):
        fv = lambda s: jax.jvp(f, (s,), (jnp.ones(()),))  # noqa: E731
        (x, v), (_, a) = jax.jvp(fv, (t,), (jnp.ones(()),))
        return x, v, a

    x, v, a = jax.jit(jax.vmap(one))(ts)
    return np.asarray(x), np.asarray(v), np.asarray(a)


def polyline(o, i, x):
    """(T, K + 2, 3) polyline origin → mass points → insertion."""
    return np.concatenate([o[:, None], x, i[:, None]], 1)


def poly_length(P):
    return np.linalg.norm(np.diff(P, axis=1), axis=-1).sum(1)


def clearance(x):
    """Smallest distance of any mass point from the cylinder axis minus r (m), per time; < 0: inside the surface.

    Mass points rather than the polyline: the chords of the exact polyline cut the arc by up to ~r(1 − cos(Δ/2)),
    whereas the exact mass points never lie inside (clearance ≥ 0), so any negative value is a network artifact.
    """
    return np.linalg.norm(x[..., :2], axis=-1).min(-1) - R


def analyse(x, v, a, ex, o, i, ts, t_star):
    """Artifact measures of one network's trajectory (x, v, a) against the exact one ``ex`` = (x, v, a)."""
    xe, ve, ae = ex
    near = np.abs(ts - t_star) < WINDOW
    err = np.linalg.norm(x - xe, axis=-1).max(1)                        # (T,) worst mass point, m
    P, Pe = polyline(o, i, x), polyline(o, i, xe)
    dL = poly_length(P) - poly_length(Pe)
    acc = np.linalg.norm(a, axis=-1).max(1)                             # (T,) worst mass point, m/s²
    # total variation of the velocity, Σ|v(t_{n+1}) − v(t_n)| (worst mass point): the exact path's value is
    # its velocity jump at t* plus its smooth variation; anything above that is spurious wiggling
    tv = np.linalg.norm(np.diff(v, axis=0), axis=-1).sum(0).max()
    tv_e = np.linalg.norm(np.diff(ve, axis=0), axis=-1).sum(0).max()
    verr = np.linalg.norm(v - ve, axis=-1).max(1)
    return {"err": err, "dL": dL, "acc": acc, "clear": clearance(x),
            "max_err": err.max(), "max_err_near": err[near].max(), "max_dL": np.abs(dL).max(),
            "max_acc": acc.max(), "tv": tv, "tv_excess": tv - tv_e,
            "max_verr_far": verr[~near].max(), "min_clear": clearance(x).min()}


def data_stats(th, seed, n=5000):
    """Where the wrapped training samples of threshold ``th`` lie: median l/L and median nearer-end distance (radii).

    Same seed as the wrapped half of the training set (train.make_dataset uses 2·seed + 1), so these are its
    first ``n`` samples.
    """
    s = generate_samples("cylinder", n, 2 * seed + 1, threshold=th, keep_straight=False, progress=False)
    rho = np.minimum(np.linalg.norm(s.origin[:, :2], axis=1), np.linalg.norm(s.insertion[:, :2], axis=1))
    return np.median(s.arc_fraction), np.median(rho / s.radius)


def _fmt(v):
    return ", ".join(f"{x:.3g}" for x in v)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--steps", type=int, default=15000, help="Adam steps per network (default 15000)")
    p.add_argument("--samples", type=int, default=100_000, help="training samples per network (default 100000)")
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args(argv)
    OUT.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()

    nets, info = {}, {}
    for th in THRESHOLDS:
        # same seed and budget: only the threshold differs (it changes which wrapped samples are kept)
        res = train(NetConfig("cylinder", threshold=th), steps=a.steps, samples=a.samples, seed=a.seed, progress=False)
        nets[th] = res.net
        info[th] = (res.seconds, res.val_loss[-1], *data_stats(th, a.seed))
        print(f"threshold {th:.0%}: trained in {res.seconds:.0f} s, val loss {res.val_loss[-1]:.2e}", flush=True)
    # reference: the shipped network (threshold 1 %, 10× the budget) separates budget-limited error from threshold
    nets["shipped"] = load_pretrained("cylinder")

    ts = jnp.linspace(0.0, 1.0, N_T)
    tsn = np.asarray(ts)
    results = {}
    for name, motion in MOTIONS.items():
        o, i = (np.asarray(z) for z in jax.vmap(motion)(ts))
        paths = jax.vmap(lambda t: cylinder_path(*motion(t), R, method="geodesic"))(ts)
        frac = np.asarray(paths.arc / paths.length)
        wrapped = np.asarray(paths.wrapped)
        t_star = tsn[np.argmax(wrapped)]                                # first wrapped sample
        ex = kinematics(_exact_points, motion, ts)
        vjump = np.linalg.norm(np.diff(ex[1], axis=0), axis=-1).max()  # exact velocity jump at t*, m/s
        acc_e = np.linalg.norm(ex[2], axis=-1).max(1)
        tv_e = np.linalg.norm(np.diff(ex[1], axis=0), axis=-1).sum(0).max()
        r = {"o": o, "i": i, "frac": frac, "t_star": t_star, "exact": ex, "clear_exact": clearance(ex[0]),
             "vjump": vjump, "acc_exact": acc_e, "tv_exact": tv_e, "nets": {}}
        for key, net in nets.items():
            xn = kinematics(lambda oo, ii, net=net: apply(net, oo, ii, R), motion, ts)
            r["nets"][key] = (xn, analyse(*xn, ex, o, i, tsn, t_star))
        results[name] = r

    # ---------------------------------------------------------------- table
    lines = ["# Wrapping networks: sampling threshold and the wrap transition (supplement Fig. 2a)", "",
             f"Three cylinder networks (6 layers, width 64, seed {a.seed}, {a.samples} samples, {a.steps} Adam steps; "
             "only the threshold l/L differs), plus the shipped network (threshold 1 %, 150 000 steps, 400 000 "
             "samples) as a reference, driven through two smooth motions over a cylinder of radius "
             f"r = {R} m, t ∈ [0, 1] s, {N_T} samples (see the module docstring of "
             "`experiments/wrap_thresholds.py`). Motion A: origin at ρ = 0.16, insertion on a circle ρ = 0.2 "
             "turned 70° → 170° (close to the surface). Motion B: origin (−0.8, 0.2, −0.3), insertion moved on a "
             "line from (0.8, 0.3, 0.4) to (0.8, −0.15, 0.4) (far from it). The exact path is the geodesic "
             "(`cylinder_path`, `mass_points`). Velocities and accelerations of the 10 mass points are "
             "forward-mode derivatives in t. 'Near' means |t − t*| < 0.1 s, t* being the first wrapped sample.", "",
             "| threshold | train time (s) | final val loss (radii²) | wrapped training samples: median l/L | "
             "median nearer-end distance from the axis (radii) |", "|---|---|---|---|---|"]
    for th in THRESHOLDS:
        lines.append(f"| {th:.0%} | {info[th][0]:.0f} | {info[th][1]:.2e} | {info[th][2]:.1%} | {info[th][3]:.2f} |")
    lines += ["", "Columns: max mass-point error over the motion and near t* (mm); max |polyline length error| "
              "(polyline origin → mass points → insertion, mm); min clearance of the mass points from the surface "
              "(mm, < 0: inside the cylinder); max |acceleration| of any mass point (m/s²); total variation of the "
              "velocity Σ|Δv| over the 2001 samples (m/s, worst mass point) and its excess over the exact path's; "
              "max velocity error away from t* (|t − t*| ≥ 0.1 s, m/s).",
              "", "| motion | path | max err (mm) | max err near t* (mm) | max \\|ΔL\\| (mm) | min clearance (mm) | "
              "max \\|a\\| (m/s²) | TV(v) (m/s) | TV excess (m/s) | max v err away (m/s) |",
              "|---|---|---|---|---|---|---|---|---|---|"]
    for name, r in results.items():
        lines.append(f"| {name.split()[0]} | exact (t* = {r['t_star']:.3f} s, l/L up to {r['frac'].max():.1%}, "
                     f"velocity jump {r['vjump']:.3f} m/s) | 0 | 0 | 0 | {1e3 * r['clear_exact'].min():.2f} | "
                     f"{r['acc_exact'].max():.3g} (away from t*) | {r['tv_exact']:.3f} | 0 | 0 |")
        for key in nets:
            m = r["nets"][key][1]
            lines.append(f"| {name.split()[0]} | net, {LABELS[key]} | {1e3 * m['max_err']:.2f} | "
                         f"{1e3 * m['max_err_near']:.2f} | {1e3 * m['max_dL']:.2f} | {1e3 * m['min_clear']:.2f} | "
                         f"{m['max_acc']:.3g} | {m['tv']:.3f} | {m['tv_excess']:+.3f} | {m['max_verr_far']:.4f} |")

    # ---------------------------------------------------------------- findings (numbers from this run)
    rA, rB = results.values()
    g = lambda r, k: [r["nets"][th][1][k] for th in THRESHOLDS]  # noqa: E731
    eA, eB = 1e3 * np.array(g(rA, "max_err")), 1e3 * np.array(g(rB, "max_err"))
    aB, tvB = np.array(g(rB, "max_acc")), np.array(g(rB, "tv_excess"))
    cA = 1e3 * np.array(g(rA, "min_clear"))
    sh = {k: results[n]["nets"]["shipped"][1] for k, n in zip("AB", results)}
    lines += ["", "## Findings", "",
              f"* Far from the surface (motion B, l/L ≤ {rB['frac'].max():.1%}, so every wrapped configuration lies "
              "in the gap that the 10 % and 20 % networks never saw) the threshold matters as in the supplement: "
              f"max mass-point error {_fmt(eB)} mm for 20 / 10 / 1 %, max |acceleration| {_fmt(aB)} m/s² against "
              f"{rB['acc_exact'].max():.3g} m/s² for the exact path away from t*, and a spurious excess of velocity "
              f"variation of {_fmt(tvB)} m/s (the exact velocity jump is {rB['vjump']:.3f} m/s); see the speed and "
              "acceleration panels of the bottom row. A sharper ramp is also closer to the exact kink, so max "
              "|a| alone is not an artifact measure; the excess velocity variation (wiggles) is.",
              f"* Close to the surface (motion A, l/L up to {rA['frac'].max():.1%}) the ordering "
              f"{'holds' if eA[0] > eA[1] > eA[2] else 'does not hold'}: "
              f"max errors {_fmt(eA)} mm and min clearance {_fmt(cA)} mm (20 / 10 / 1 %). The wrapped "
              "training samples of a high threshold are concentrated near the surface (median nearer-end distance "
              + "/".join(f"{info[th][3]:.1f}" for th in THRESHOLDS) + " radii), so that network spends its data "
              f"where motion A lives. Only one seed was trained, so differences of {eA.max() - eA.min():.1f} mm (A) "
              f"and {eB.max() - eB.min():.1f} mm (B) between these networks are indicative, not conclusive.",
              "* Every network replaces the exact path's velocity jump at t* by a smooth ramp (speed panels): a "
              "bounded acceleration instead of a δ, which is what a smooth network is for. At each network's peak "
              "acceleration the exact jump would take " + _fmt(rA["vjump"] / np.array(g(rA, "max_acc")))
              + " s (A) and " + _fmt(rB["vjump"] / aB) + " s (B) for 20 / 10 / 1 %. The mass points dip into the cylinder by up to "
              f"{-min(cA.min(), 0):.1f} mm (motion A) around the transition.",
              f"* The shipped network (1 %, 10× the budget) reaches max errors of {1e3 * sh['A']['max_err']:.2f} mm "
              f"(A) and {1e3 * sh['B']['max_err']:.2f} mm (B) and max |a| of {sh['A']['max_acc']:.3g} / "
              f"{sh['B']['max_acc']:.3g} m/s², so at 15 000 steps a large part of the error near the transition "
              "is the budget, not the threshold.",
              ]
    for ln in lines:
        print(ln)

    # ---------------------------------------------------------------- figure
    fig, ax = plt.subplots(2, 5, figsize=(22, 8.5))
    th_c = np.linspace(0, 2 * np.pi, 200)
    k_mid = K // 2 - 1                 # mass point α = 0.45: in the bulge of both motions
    for row, (name, r) in enumerate(results.items()):
        A = ax[row]
        # (1) top view, zoomed on the cylinder, at the time of the 20 % network's worst error (its artifact)
        n_show = int(np.argmax(r["nets"][0.20][1]["err"]))
        A[0].fill(R * np.cos(th_c), R * np.sin(th_c), color="0.85")
        Pe = polyline(r["o"], r["i"], r["exact"][0])
        A[0].plot(Pe[n_show, :, 0], Pe[n_show, :, 1], "k.-", lw=1.2, label="exact")
        for key in nets:
            x = r["nets"][key][0][0][n_show]
            A[0].plot(x[:, 0], x[:, 1], "o", ms=4, mfc="none", color=COLORS[key], label=LABELS[key])
        A[0].set_aspect("equal")
        A[0].set_xlim(-3 * R, 3 * R)
        A[0].set_ylim(-1.5 * R, 3 * R)
        A[0].set_title(f"motion {name}\ntop view at t = {tsn[n_show]:.2f} s (l/L = {r['frac'][n_show]:.1%})",
                       fontsize=9)
        A[0].legend(fontsize=7)
        # (2)–(5) time series
        for key in nets:
            m = r["nets"][key][1]
            A[1].plot(tsn, 1e3 * m["err"], color=COLORS[key], label=LABELS[key])
            A[2].plot(tsn, 1e3 * m["dL"], color=COLORS[key], label=LABELS[key])
        A[3].plot(tsn, np.linalg.norm(r["exact"][1][:, k_mid], axis=-1), "k-", lw=2.5, alpha=0.4, label="exact")
        A[4].semilogy(tsn, np.linalg.norm(r["exact"][2][:, k_mid], axis=-1) + 1e-6, "k-", lw=2.5, alpha=0.4,
                      label="exact (+1e-6; δ at t* not shown)")
        for key in nets:
            xn = r["nets"][key][0]
            A[3].plot(tsn, np.linalg.norm(xn[1][:, k_mid], axis=-1), color=COLORS[key], label=LABELS[key])
            A[4].semilogy(tsn, np.linalg.norm(xn[2][:, k_mid], axis=-1) + 1e-6, color=COLORS[key], label=LABELS[key])
        titles = ["max mass-point error (mm)", "polyline length − exact (mm)",
                  f"speed of mass point α = {(k_mid + 0.5) / K:.2f} (m/s)",
                  f"|acceleration| of α = {(k_mid + 0.5) / K:.2f} (m/s²)"]
        for k, tt in enumerate(titles, start=1):
            A[k].axvline(r["t_star"], color="0.6", ls="--", lw=0.8)
            for th in THRESHOLDS:     # where l/L crosses each threshold along the motion
                cross = np.flatnonzero(r["frac"] >= th)
                if cross.size:
                    A[k].axvline(tsn[cross[0]], color=COLORS[th], ls=":", lw=0.8)
            A[k].set_title(tt, fontsize=9)
            A[k].set_xlabel("t (s)")
            A[k].legend(fontsize=7)
    fig.suptitle("Supplement Fig. 2a: networks trained with l/L thresholds 20 / 10 / 1 % through the wrap transition "
                 "(dashed: wrap onset t*; dotted: l/L reaches each threshold)")
    fig.tight_layout()
    fig.savefig(OUT / "wrap_thresholds.png", dpi=110)

    runtime = time.perf_counter() - t0
    lines += ["", f"Runtime of `.venv/bin/python experiments/wrap_thresholds.py`: {runtime:.0f} s on this machine "
              "(2 shared CPU cores).", "", "![thresholds](wrap_thresholds.png)", ""]
    write_atomic(OUT / "wrap_thresholds.md", "\n".join(lines))
    print(f"runtime {runtime:.0f} s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
