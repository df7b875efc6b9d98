"""Type III runtime checks (issue 5 items 4–5): learned-mode J̇ q̇ ablations, exact vs learned, wrap onset.

Model (the Type III test arm): universal shoulder (q0, q2), revolute elbow (q1), a
triceps-like muscle (0.3 kg, K = 10) from the ground over a cylinder (r = 2 cm) on the
humerus to the ulna, plus a straight 0.2 kg "biceps"; bodies 2 kg / 1 kg; gravity −y.
The muscle wraps for elbow angles above ≈ 1.0 rad.

(a) METHOD §5.3 points 1–2. At ``--states`` random wrapping states (wrap active:
    library length > the same muscle's length without the surface), the relative error
    of the learned mode's ``J̇_kq q̇`` (``paths.mass_points(...).bias``) against forward
    autodiff of its own positions (``jvp`` of ``jvp`` of ``paths.mass_point_x``) for the
    full composition and the ablations ``wrap_ablation = ("eq24",)`` (supplement eq. 24
    for the base term), ``("curvature",)`` (no ``d/dt ∂N/∂x`` term) and both. Then the
    energy drift ``max|E − E0| / max KE`` of an RK4 run (dt, duration below) from rest at
    q = (0.3, 0.2, 1.2) (wrapping) under gravity, per variant.
(b) Exact vs learned at the same states: mass-point positions (mm), ``J_kq`` and
    ``J̇_kq q̇`` (relative), and the length of the polyline origin → mass points →
    insertion. The muscle length itself comes from the wrapping library in both modes.
    Also arm26's BRA (``set_wrap_mode(model, "learned", muscles=["BRA"])``), positions only.
(c) The exact mode across the wrap onset (its mass-point velocities jump there: a
    Jacobian kink) vs the learned mode (smooth): per-step energy changes of the RK4 runs.

Energies are computed here as ``Σ_b ½ φ_bᵀ M_b φ_b + Σ_k ½ m_k |ẋ_k|² + V`` with ``ẋ_k`` by
``jax.jvp`` of ``mass_point_x`` (checked against ``mx.total_energy`` on the exact model):
``mx.total_energy`` of the learned model goes through the full J̇ machinery and takes
minutes to compile on this CPU.

Run:  .venv/bin/python experiments/wrap_runtime.py   (about 6–8 min on 2 shared CPU cores)
Writes docs/experiments/wrap_runtime.md.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
import warnings
from pathlib import Path

import numpy as np

import musculax as mx  # noqa: E402  (float64)
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
from musculax import paths, spatial  # noqa: E402
from musculax.paths import wrapped as W  # noqa: E402

OUT = Path(__file__).resolve().parents[1] / "docs" / "experiments"
ARM26 = str(Path(__file__).resolve().parents[2] / "shared" / "models" / "arm26.osim")  # ../shared beside the repo
Q0 = (0.3, 0.2, 1.2)  # (q0, q2, q1): wrapping, at rest
VARIANTS = [("full (ours)", ()), ("eq24 base rate", ("eq24",)), ("no curvature term", ("curvature",)),
            ("eq24 + no curvature", ("eq24", "curvature"))]


def arm(mode="exact", via=False, wrap=True, muscle_mass=0.3):
    """The Type III test arm (:func:`musculax.models.wrap_arm`); ``via`` adds a humeral path point."""
    return mx.models.wrap_arm("cylinder", mode, via=via, wrap=wrap, muscle_mass=muscle_mass)


# ------------------------------------------------------------------ helpers
def kin_of(model, q, qd=None):
    return mx.forward_kinematics(model, q, qd) if qd is not None else mx.forward_kinematics(model, q)


def make_point_fns(model):
    """Jitted, vmapped ``(x, J, bias)`` of the library and the autodiff oracle of ``mass_point_x``."""
    def ours(q, qd):
        mp = paths.mass_points(model, kin_of(model, q, qd))
        return mp.x, mp.jac, mp.bias

    def oracle(q, qd):
        x_of = lambda a: paths.mass_point_x(model, kin_of(model, a))  # noqa: E731
        acc = jax.jvp(lambda y: jax.jvp(x_of, (y,), (qd,))[1], (q,), (qd,))[1]
        return x_of(q), jax.jacfwd(x_of)(q), acc

    return jax.jit(jax.vmap(ours)), jax.jit(jax.vmap(oracle))


def energy_fn(model):
    """Jitted ``(E, KE)`` over a trajectory (see the module docstring)."""
    Mi = spatial.spatial_inertia(model.body_mass, model.body_com, model.body_inertia)

    def one(q, qd):
        kin = kin_of(model, q, qd)
        Tb = 0.5 * jnp.einsum("bi,bij,bj->", kin.twist, Mi, kin.twist)
        _, xd = jax.jvp(lambda a: paths.mass_point_x(model, kin_of(model, a)), (q,), (qd,))
        T = Tb + 0.5 * jnp.sum(model.mp_mass * jnp.sum(xd * xd, -1))
        return T + mx.potential_energy(model, q), T

    return jax.jit(jax.vmap(one))


def rel_rows(a, b):
    """Per state ‖a − b‖ / ‖b‖ over the muscle-0 (wrapped) rows: (n,)."""
    d = (a - b)[:, 0].reshape(a.shape[0], -1)
    return np.linalg.norm(d, axis=1) / np.linalg.norm(b[:, 0].reshape(b.shape[0], -1), axis=1)


def polyline(x0, xk, x1):
    """Length (n,) of origin → mass points → insertion."""
    P = np.concatenate([x0[:, None], xk, x1[:, None]], 1)
    return np.linalg.norm(np.diff(P, axis=1), axis=-1).sum(1)


def sample_states(n, seed=0):
    """``n`` random states (q, q̇) at which the wrapped muscle wraps, and the fraction that did."""
    rng = np.random.default_rng(seed)
    m, m0 = arm(), arm(wrap=False)
    N = 4 * n
    q = np.stack([rng.uniform(-0.5, 0.5, N), rng.uniform(-0.3, 0.3, N), rng.uniform(0.9, 2.4, N)], 1)
    L = np.asarray(mx.muscle_lengths(m, jnp.asarray(q)))[:, 0]
    L0 = np.asarray(mx.muscle_lengths(m0, jnp.asarray(q)))[:, 0]
    ok = np.flatnonzero(L > L0 + 1e-6)[:n]
    qd = rng.normal(size=(len(ok), 3)) * np.array([1.0, 1.0, 3.0])
    return jnp.asarray(q[ok]), jnp.asarray(qd), float(np.mean(L > L0 + 1e-6))


def run_rk4(model, dt, n):
    return mx.simulate(model, mx.State(jnp.asarray(Q0), jnp.zeros(3)), dt=dt, n_steps=n, integrator="rk4")


def wraps_along(model, q):
    """Whether the exact path wraps at each state (library length > straight length)."""
    return np.asarray(mx.muscle_lengths(model, q))[:, 0] > np.asarray(mx.muscle_lengths(arm(wrap=False), q))[:, 0] + 1e-9


# ------------------------------------------------------------------ parts
def part_a(q, qd, dt, n_steps, log):
    learned = arm("learned")
    _, oracle = make_point_fns(learned)
    t = time.perf_counter()
    xo, Jo, bo = (np.asarray(v) for v in oracle(q, qd))
    log(f"oracle {time.perf_counter() - t:.1f}s")
    E_of = energy_fn(learned)  # positions only: the same for every variant
    rows, trajs = [], {}
    for label, abl in VARIANTS:
        m = dataclasses.replace(learned, wrap_ablation=abl)
        ours, _ = make_point_fns(m)
        t = time.perf_counter()
        x, J, b = (np.asarray(v) for v in ours(q, qd))
        eb = rel_rows(b, bo)
        t1 = time.perf_counter()
        tr = run_rk4(m, dt, n_steps)
        jax.block_until_ready(tr.q)
        t_sim = time.perf_counter() - t1
        E, T = (np.asarray(v) for v in E_of(tr.q, tr.qd))
        drift = np.max(np.abs(E - E[0])) / np.max(T)
        trajs[label] = (tr, E, T)
        rows.append(dict(label=label, abl=abl, x=float(rel_rows(x, xo).max()), J=float(rel_rows(J, Jo).max()),
                         b_med=float(np.median(eb)), b_max=float(eb.max()), drift=float(drift),
                         finite=bool(np.isfinite(E).all())))
        log(f"{label}: bias rel med {np.median(eb):.2e} max {eb.max():.2e}, drift {drift:.2e} "
            f"({time.perf_counter() - t:.1f}s, sim {t_sim:.1f}s)")
    return rows, trajs


def part_b(q, qd, log):
    learned, exact = arm("learned"), arm("exact")
    le, _ = make_point_fns(learned)
    ex, _ = make_point_fns(exact)
    xl, Jl, bl = (np.asarray(v) for v in le(q, qd))
    xe, Je, be = (np.asarray(v) for v in ex(q, qd))
    ends = jax.jit(jax.vmap(lambda a: paths.path_points(exact, kin_of(exact, a)).x[0, :2]))
    P = np.asarray(ends(q))
    Ll = polyline(P[:, 0], xl[:, 0], P[:, 1])
    Le = polyline(P[:, 0], xe[:, 0], P[:, 1])
    L = np.asarray(mx.muscle_lengths(exact, q))[:, 0]
    L_l = np.asarray(mx.muscle_lengths(learned, q))[:, 0]
    dx = np.linalg.norm(xl[:, 0] - xe[:, 0], axis=-1) * 1e3  # (n, K) mm
    # same thing for the non-wrapping states just below the onset (the network's straight regime)
    arm_row = dict(dx_max=dx.max(), dx_mean=dx.mean(), J=rel_rows(Jl, Je), b=rel_rows(bl, be),
                   db_abs=np.linalg.norm((bl - be)[:, 0], axis=-1).max(),
                   poly=np.abs(Ll - Le) * 1e3, poly_rel=np.abs(Ll - Le) / Le,
                   poly_lib=(L - Le) * 1e3, L_same=float(np.abs(L - L_l).max()))
    log(f"arm: dx max {dx.max():.3f} mm mean {dx.mean():.3f} mm, J rel med {np.median(arm_row['J']):.2e}, "
        f"bias rel med {np.median(arm_row['b']):.2e}")

    # arm26 BRA, positions only
    with warnings.catch_warnings(record=True) as wl:
        warnings.simplefilter("always")
        a26 = mx.load_osim(ARM26)
        a26l = mx.set_wrap_mode(a26, "learned", muscles=["BRA"])
        i = a26.muscle_names.index("BRA")
        rng = np.random.default_rng(1)
        lo, hi = np.asarray(a26.q_lower), np.asarray(a26.q_upper)
        qa = jnp.asarray(rng.uniform(lo, hi, (200, a26.nq)))
        xe26 = np.asarray(mx.mass_point_positions(a26, qa))[:, i]
        xl26 = np.asarray(mx.mass_point_positions(a26l, qa))[:, i]
        L26 = np.asarray(mx.muscle_lengths(a26, qa))[:, i]
        P26 = np.asarray(jax.jit(jax.vmap(lambda a: paths.path_points(a26, kin_of(a26, a)).x[i, :2]))(qa))
    range_warn = [str(w.message) for w in wl if issubclass(w.category, W.WrapRangeWarning)]
    wr = L26 > np.linalg.norm(P26[:, 1] - P26[:, 0], axis=-1) + 1e-9
    d26 = np.linalg.norm(xl26 - xe26, axis=-1) * 1e3
    bra = dict(n=len(qa), n_wrap=int(wr.sum()), wr_max=d26[wr].max() if wr.any() else np.nan,
               wr_mean=d26[wr].mean() if wr.any() else np.nan,
               st_max=d26[~wr].max() if (~wr).any() else np.nan, st_mean=d26[~wr].mean() if (~wr).any() else np.nan,
               L_mean=float(L26.mean()), warn=range_warn)
    log(f"BRA: {bra['n_wrap']}/{bra['n']} wrap, wrapped dx max {bra['wr_max']:.3f} mean {bra['wr_mean']:.3f} mm")
    return arm_row, bra


def part_c(trajs_learned, dt, n_steps, log):
    exact = arm("exact")
    t = time.perf_counter()
    tr = run_rk4(exact, dt, n_steps)
    E, T = (np.asarray(v) for v in energy_fn(exact)(tr.q, tr.qd))
    log(f"exact run {time.perf_counter() - t:.1f}s")
    # check the energy function against the library's on a few states of the exact run
    sub = slice(0, n_steps + 1, max(1, n_steps // 10))
    E_lib = np.asarray(mx.total_energy(exact, tr.q[sub], tr.qd[sub]))
    e_check = float(np.max(np.abs(E_lib - E[sub])) / np.max(np.abs(E_lib)))
    w = wraps_along(exact, tr.q)
    switch = np.flatnonzero(w[1:] != w[:-1])  # step k → k+1 crosses the onset
    dE = np.diff(E)
    quiet = np.ones(len(dE), bool)
    for k in switch:
        quiet[max(0, k - 2):k + 3] = False
    # mass-point velocity change across a step (the exact path's Jacobian kink shows up at the switch)
    xd = np.asarray(jax.jit(jax.vmap(lambda a, b: jax.jvp(lambda y: paths.mass_point_x(exact, kin_of(exact, y)),
                                                           (a,), (b,))[1]))(tr.q, tr.qd))[:, 0]
    dv = np.linalg.norm(np.diff(xd, axis=0), axis=-1).max(-1)  # (n_steps,) max over mass points, m/s
    tl, El, Tl = trajs_learned
    wl_ = wraps_along(exact, tl.q)
    sw_l = np.flatnonzero(wl_[1:] != wl_[:-1])
    learned = arm("learned")
    xdl = np.asarray(jax.jit(jax.vmap(lambda a, b: jax.jvp(lambda y: paths.mass_point_x(learned, kin_of(learned, y)),
                                                            (a,), (b,))[1]))(tl.q, tl.qd))[:, 0]
    dvl = np.linalg.norm(np.diff(xdl, axis=0), axis=-1).max(-1)
    res = dict(e_check=e_check, switch=switch, dE_switch=dE[switch], dE_quiet=np.abs(dE[quiet]).max(),
               drift=np.max(np.abs(E - E[0])) / np.max(T), KE=np.max(T),
               dv_switch=dv[switch], dv_quiet=np.median(dv[quiet]), dv_quiet_max=dv[quiet].max(),
               l_switch=sw_l, l_dE_switch=np.diff(El)[sw_l], l_dE_max=np.abs(np.diff(El)).max(),
               l_drift=np.max(np.abs(El - El[0])) / np.max(Tl), l_dv_switch=dvl[sw_l], l_dv_med=np.median(dvl),
               tq=np.asarray(tr.q), t=np.asarray(tr.t), E=E, El=El)
    log(f"exact: {len(switch)} crossings, dE there {dE[switch]}, quiet max {res['dE_quiet']:.2e}, energy check {e_check:.1e}")
    return res


# ------------------------------------------------------------------ report
def report(args, nwrap_frac, rows, arm_row, bra, c, secs):
    f = lambda v: f"{v:.2e}"  # noqa: E731
    out = ["# Type III runtime: learned-mode J̇ q̇ ablations, exact vs learned, wrap onset", "",
           "Command: `" + " ".join([".venv/bin/python experiments/wrap_runtime.py"] + args.argv) + "`", "",
           f"Produced by `experiments/wrap_runtime.py` in {secs:.0f} s (2 shared CPU cores, JAX {jax.__version__}, float64). "
           "Model: the Type III test arm (universal shoulder, revolute elbow, 2 kg / 1 kg bodies), a 0.3 kg "
           "triceps-like muscle (K = 10) from the ground over a cylinder (r = 2 cm, on the humerus) to the ulna, "
           "and a straight 0.2 kg muscle; cylinder network: the shipped `load_pretrained(\"cylinder\")`.", "",
           f"States: {args.states} random (q, q̇) with the elbow in [0.9, 2.4] rad, kept only where the wrap is active "
           f"(library length > length without the surface; {100 * nwrap_frac:.0f} % of the draws), |q̇| ~ N(0, 1) "
           "(elbow ×3). Simulations: RK4, "
           f"dt = {args.dt:g} s, {args.steps} steps ({args.dt * args.steps:g} s), from rest at q = (q0, q2, q1) = "
           f"{Q0}, gravity; drift = max|E − E0| / max KE.", "",
           "## (a) Learned-mode J̇ q̇: METHOD §5.3 points 1–2", "",
           "Reference: forward autodiff of the learned mode's own positions (`jax.jvp` of `jax.jvp` of "
           "`paths.mass_point_x`), so the network's approximation error cancels and only the composition is tested. "
           "Relative error per state ‖b − b_ref‖ / ‖b_ref‖ over the wrapped muscle's 10 mass points.", "",
           "| variant | `wrap_ablation` | x rel. err (max) | J_kq rel. err (max) | J̇q̇ rel. err median | J̇q̇ rel. err max | RK4 energy drift |",
           "|---|---|---|---|---|---|---|"]
    for r in rows:
        out.append(f"| {r['label']} | `{r['abl']!r}` | {f(r['x'])} | {f(r['J'])} | {f(r['b_med'])} | {f(r['b_max'])} "
                   f"| {f(r['drift'])}{'' if r['finite'] else ' (non-finite)'} |")
    full = rows[0]["drift"]
    out += ["", "Drift ratios to the full composition: " + ", ".join(
        f"{r['label']} ×{r['drift'] / full:.0f}" for r in rows[1:]) + ".", ""]
    out += ["## (b) Exact vs learned (same states)", "",
            "The muscle **length** (and so its moment arms and force) comes from the wrapping library in both "
            f"modes: max |L_learned − L_exact| = {arm_row['L_same']:.1e} m over the states. The network only supplies "
            "the mass points (the inertia), so the rows below are differences in mass-point kinematics and in the "
            "length of the polyline through them.", "",
            "| quantity | median | max |", "|---|---|---|",
            f"| mass-point position error (mm), over states × 10 points | mean {arm_row['dx_mean']:.3f} | {arm_row['dx_max']:.3f} |",
            f"| J_kq relative error (per state, Frobenius) | {f(np.median(arm_row['J']))} | {f(arm_row['J'].max())} |",
            f"| J̇_kq q̇ relative error (per state) | {f(np.median(arm_row['b']))} | {f(arm_row['b'].max())} |",
            f"| J̇_kq q̇ absolute difference (m/s², max over points) | | {arm_row['db_abs']:.3f} |",
            f"| polyline length o → x_k → i, learned vs exact (mm) | {np.median(arm_row['poly']):.3f} | {arm_row['poly'].max():.3f} |",
            f"| same, relative | {f(np.median(arm_row['poly_rel']))} | {f(arm_row['poly_rel'].max())} |",
            f"| library length − exact polyline (mm; the chord error of K = 10) | {np.median(arm_row['poly_lib']):.3f} | {arm_row['poly_lib'].max():.3f} |",
            "",
            f"**arm26 BRA** (`mx.load_osim(\"arm26.osim\")`, then `mx.set_wrap_mode(model, \"learned\", muscles=[\"BRA\"])`; "
            f"{bra['n']} uniform random states in the coordinate ranges, {bra['n_wrap']} of them wrapping; mean "
            f"length {bra['L_mean'] * 1e3:.0f} mm): mass-point positions learned vs exact",
            "", "| states | mean (mm) | max (mm) |", "|---|---|---|",
            f"| wrapping ({bra['n_wrap']}) | {bra['wr_mean']:.3f} | {bra['wr_max']:.3f} |",
            f"| not wrapping ({bra['n'] - bra['n_wrap']}) | {bra['st_mean']:.3f} | {bra['st_max']:.3f} |", "",
            "Out-of-range warnings: " + ("; ".join(bra["warn"]) if bra["warn"] else "none (inputs inside the training box)")
            + ".", ""]
    sw = ", ".join(f"{v:+.2e}" for v in c["dE_switch"])
    dv = ", ".join(f"{v:.3f}" for v in c["dv_switch"])
    out += ["## (c) Energy across the wrap onset", "",
            "Same RK4 run in both modes. A crossing is a step k → k+1 where the exact path switches between wrapping "
            "and straight. Δv: max over the 10 mass points of |ẋ_k(k+1) − ẋ_k(k)| across one step.", "",
            "| | exact | learned (full) |", "|---|---|---|",
            f"| onset crossings in the run | {len(c['switch'])} | {len(c['l_switch'])} |",
            f"| energy step at the crossings (J) | {sw} | "
            + ", ".join(f"{v:+.1e}" for v in c["l_dE_switch"]) + " |",
            f"| max per-step \\|ΔE\\| elsewhere (J) | {c['dE_quiet']:.1e} | {c['l_dE_max']:.1e} (all steps) |",
            f"| mass-point Δv across a crossing step (m/s) | {dv} | "
            + ", ".join(f"{v:.3f}" for v in c["l_dv_switch"]) + " |",
            f"| mass-point Δv per step elsewhere, median / max (m/s) | {c['dv_quiet']:.4f} / {c['dv_quiet_max']:.4f} "
            f"| median {c['l_dv_med']:.4f} |",
            f"| drift max\\|E − E0\\| / max KE | {c['drift']:.2e} | {c['l_drift']:.2e} |",
            f"| max KE (J) | {c['KE']:.3f} | |", "",
            f"Energy function check (this script's T + V vs `mx.total_energy`, exact model, 11 states): "
            f"{c['e_check']:.1e} relative.", ""]
    return "\n".join(out)


def figure(trajs, c, path):
    """|E − E0| over time: the learned variants and the exact mode, onset crossings marked."""
    import matplotlib  # noqa: PLC0415
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415
    fig, ax = plt.subplots(figsize=(7, 3.6))
    for label, (tr, E, _) in trajs.items():
        ax.semilogy(np.asarray(tr.t), np.abs(E - E[0]) + 1e-16, label=f"learned, {label}")
    ax.semilogy(c["t"], np.abs(c["E"] - c["E"][0]) + 1e-16, "k", lw=1.5, label="exact")
    for k in c["switch"]:
        ax.axvline(c["t"][k + 1], color="0.6", ls=":", lw=0.8)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("|E − E0| (J)")
    ax.set_title("RK4, dt = 1e-3; dotted: wrap onset crossings", fontsize=9)
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--states", type=int, default=50)
    ap.add_argument("--dt", type=float, default=1e-3)
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--out", default=str(OUT / "wrap_runtime.md"))
    args = ap.parse_args(argv)
    args.argv = sys.argv[1:] if argv is None else list(argv)
    t0 = time.perf_counter()
    log = lambda s: print(f"[{time.perf_counter() - t0:6.1f}s] {s}", file=sys.stderr, flush=True)  # noqa: E731
    q, qd, frac = sample_states(args.states)
    log(f"{len(q)} wrapping states")
    rows, trajs = part_a(q, qd, args.dt, args.steps, log)
    arm_row, bra = part_b(q, qd, log)
    c = part_c(trajs[VARIANTS[0][0]], args.dt, args.steps, log)
    png = os.path.splitext(args.out)[0] + ".png"
    figure(trajs, c, png)
    text = report(args, frac, rows, arm_row, bra, c, time.perf_counter() - t0)
    text += f"\n![energy error over time]({os.path.basename(png)})\n"
    print(text)
    os.makedirs(os.path.dirname(args.out), exist_ok=True)
    with open(args.out, "w") as fh:
        fh.write(text)
    log(f"wrote {args.out}")


if __name__ == "__main__":
    main()
