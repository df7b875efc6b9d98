"""Supplement §3 Fig. 3: failure cases outside the training box, with and without out-of-range handling.

The supplement shows three configurations where a network trained on radii
0.01–0.2 and end points in [−1, 1]³ fails: (a) radius 0.25, (b) origin
(−1.1, 1.1, 0.45), (c) insertion (−0.22, 1.17, −1.1) ("the α = 1 point clearly
deviates"). The other end point and radius are ours, chosen so that each path
wraps (the same choices as ``experiments/wrap_layers.py``'s ``fig3``).

Networks: (i) a plain network on raw inputs (``NetConfig(invariant=False)``,
15 000 steps, 100 000 samples, seed 0 — the budget of wrap_layers.py), and
(ii) the shipped scale/shift-invariant network (``load_pretrained("cylinder")``).
"With handling" is the fallback the runtime offers: where
``check_range(config, o, i, r).mask`` is true the exact geodesic path is used
instead of the network; elsewhere the network is kept.

The networks output the K = 10 mass points at α_k = (k + ½)/K only, so the
α = 1 point of the supplement is read off the output as the linear
extrapolation of the last two mass points, x(1) ≈ x_K + (x_K − x_{K−1})/2, and
compared with the insertion (the exact path's own extrapolation is exact
whenever its last 10 % is straight, which holds in all three cases).

Then random out-of-box sets (no l/L filtering, so they are what a runtime
sees): (A) end points up to 1.25 per coordinate and r 0.2–0.3, (B) end points
up to 1.25 with at least one coordinate outside [−1, 1] and r in range,
(C) thin surfaces r 0.002–0.01 with end points in the box (the only region
where the invariant network is flagged: r/max|x| < 0.01).

Run:  .venv/bin/python experiments/wrap_failures.py [--steps N] [--samples N]
(about 1.5 min on 2 CPU cores, most of it the plain network's training)
Writes docs/experiments/wrap_failures.png and wrap_failures.md.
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
from musculax.wrapping.network import NetConfig, apply, check_range, load_pretrained  # noqa: E402
from musculax.wrapping.train import train  # noqa: E402

OUT = Path(__file__).resolve().parents[1] / "docs" / "experiments"
K = 10
CASES = [("(a) r = 0.25", np.array([-0.6, 0.5, 0.3]), np.array([0.7, -0.4, -0.2]), 0.25),
         ("(b) origin (−1.1, 1.1, 0.45)", np.array([-1.1, 1.1, 0.45]), np.array([0.6, -0.7, -0.3]), 0.1),
         ("(c) insertion (−0.22, 1.17, −1.1)", np.array([0.1, -0.8, 0.5]), np.array([-0.22, 1.17, -1.1]), 0.1)]


def exact_points(o, i, r, alphas=None):
    """Exact geodesic mass points, batched: o, i (N, 3), r (N,) -> (N, K, 3)."""
    al = midpoint_fractions(K) if alphas is None else jnp.asarray(alphas)
    return jax.vmap(lambda a, b, c: mass_points(cylinder_path(a, b, c, method="geodesic"), al))(o, i, r)


def predict(net, o, i, r, handling):
    """Network mass points (N, K, 3) and the flag; with ``handling`` flagged inputs get the exact path."""
    x = np.asarray(jax.vmap(apply, (None, 0, 0, 0))(net, o, i, r))
    flag = np.asarray(check_range(net.config, o, i, r).mask)
    if handling:
        x = np.where(flag[:, None, None], np.asarray(exact_points(o, i, r)), x)
    return x, flag


def end_point(x):
    """α = 1 point implied by the mass points: linear extrapolation of the last two (spacing 1/K)."""
    return x[..., -1, :] + 0.5 * (x[..., -1, :] - x[..., -2, :])


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--steps", type=int, default=15000, help="Adam steps of the plain network (default 15000)")
    p.add_argument("--samples", type=int, default=100_000, help="its training samples (default 100000)")
    p.add_argument("--n-random", type=int, default=4000, help="samples per random out-of-box set (default 4000)")
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args(argv)
    OUT.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()

    res = train(NetConfig("cylinder", invariant=False), steps=a.steps, samples=a.samples, seed=a.seed, progress=False)
    print(f"plain network: trained in {res.seconds:.0f} s, val loss {res.val_loss[-1]:.2e}", flush=True)
    nets = {"plain": res.net, "invariant (shipped)": load_pretrained("cylinder")}

    # ------------------------------------------------------- the three cases
    o = np.stack([c[1] for c in CASES])
    i = np.stack([c[2] for c in CASES])
    r = np.array([c[3] for c in CASES])
    xe = np.asarray(exact_points(o, i, r))
    wrapped = np.asarray(jax.vmap(lambda a_, b, c: cylinder_path(a_, b, c).wrapped)(o, i, r))
    frac = np.asarray(jax.vmap(lambda a_, b, c: (lambda q: q.arc / q.length)(cylinder_path(a_, b, c)))(o, i, r))
    end_exact = np.linalg.norm(end_point(xe) - i, axis=-1)
    lines = ["# Wrapping networks: supplement Fig. 3 failure cases, with and without out-of-range handling", "",
             f"Plain network: `NetConfig(invariant=False)`, 6 layers, width 64, {a.steps} Adam steps, {a.samples} "
             f"samples, seed {a.seed} (final validation loss {res.val_loss[-1]:.2e} radii²). Invariant network: the "
             "shipped `load_pretrained(\"cylinder\")` (150 000 steps, 400 000 samples). *Handled*: where "
             "`check_range(...).mask` is true the exact geodesic replaces the network. Errors are mass-point "
             "distances to the exact geodesic mass points (surface units are m, so mm = 1e-3 units) and in radii; "
             "α = 1 error: distance of the extrapolated end point x_K + (x_K − x_{K−1})/2 from the insertion.", "",
             "## The three configurations", "",
             "| case | r | wraps (l/L) | network | flagged | max / mean err (mm) | max err (radii) | "
             "handled max / mean (mm) | handled max (radii) | α = 0.95 err (mm) | α = 1 err (mm) | handled α = 1 (mm) |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    case_pred = {}
    for name, net in nets.items():
        xn, flag = predict(net, o, i, r, handling=False)
        xh, _ = predict(net, o, i, r, handling=True)
        e, eh = np.linalg.norm(xn - xe, axis=-1), np.linalg.norm(xh - xe, axis=-1)
        ee, eeh = np.linalg.norm(end_point(xn) - i, axis=-1), np.linalg.norm(end_point(xh) - i, axis=-1)
        case_pred[name] = (xn, xh, flag, e, eh, ee)
        for k, (title, *_rest) in enumerate(CASES):
            lines.append(f"| {title} | {r[k]} | {'yes' if wrapped[k] else 'no'} ({frac[k]:.2%}) | {name} | "
                         f"{'yes' if flag[k] else 'no'} | {1e3 * e[k].max():.2f} / {1e3 * e[k].mean():.2f} | "
                         f"{e[k].max() / r[k]:.3f} | {1e3 * eh[k].max():.2f} / {1e3 * eh[k].mean():.2f} | "
                         f"{eh[k].max() / r[k]:.3f} | {1e3 * e[k, -1]:.2f} | {1e3 * ee[k]:.2f} | {1e3 * eeh[k]:.2f} |")
    lines += ["", "The exact path's own extrapolated α = 1 error (the floor of that column): "
              + ", ".join(f"{c[0].split()[0]} {1e3 * end_exact[k]:.2g} mm" for k, c in enumerate(CASES)) + "."]

    # ----------------------------------------------------- random out-of-box sets
    n = a.n_random
    sA = generate_samples("cylinder", n, 911, radius_range=(0.2, 0.3), origin_box=(-1.25, 1.25),
                          insertion_box=(-1.25, 1.25), threshold=0.0, progress=False)
    sB = generate_samples("cylinder", 2 * n, 912, origin_box=(-1.25, 1.25), insertion_box=(-1.25, 1.25),
                          threshold=0.0, progress=False)
    outB = np.any(np.abs(sB.origin) > 1, 1) | np.any(np.abs(sB.insertion) > 1, 1)
    sC = generate_samples("cylinder", n, 913, radius_range=(0.002, 0.01), threshold=0.0, progress=False)
    s0 = generate_samples("cylinder", n, 910, threshold=0.0, progress=False)
    sets = {"(0) reference: in the box": (s0, np.ones(n, bool)),
            "(A) ends ≤ 1.25, r 0.2–0.3": (sA, np.ones(n, bool)),
            "(B) an end outside [−1,1]³ (≤ 1.25), r 0.01–0.2": (sB, outB),
            "(C) thin: r 0.002–0.01, ends in box": (sC, np.ones(n, bool))}
    lines += ["", "## Random out-of-box samples", "",
              "Uniform draws without l/L filtering (seeds 910–913; set 0 is the training box, for reference). Set B keeps the draws with at least one "
              "coordinate outside [−1, 1]. Mean mass-point error over all samples (mm) and over the wrapped ones "
              "(mm and radii), without and with handling.", "",
              "| set | n | wrapped | network | flagged | mean err all (mm) | handled | wrapped mean (mm) | handled | "
              "wrapped mean (radii) | handled | wrapped p95 (mm) | handled |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    stats = {}
    for sname, (s, keep) in sets.items():
        oo, ii, rr, xt, wr = s.origin[keep], s.insertion[keep], s.radius[keep], s.points[keep], s.wrapped[keep]
        for name, net in nets.items():
            xn, flag = predict(net, oo, ii, rr, handling=False)
            xh, _ = predict(net, oo, ii, rr, handling=True)
            # data.py's targets are the same geodesic mass points as exact_points
            e = np.linalg.norm(xn - xt, axis=-1).mean(1)
            eh = np.linalg.norm(xh - xt, axis=-1).mean(1)
            stats[sname[:3], name] = (flag.mean(), (e / rr)[wr].mean(), (eh / rr)[wr].mean())
            lines.append(f"| {sname} | {keep.sum()} | {wr.mean():.1%} | {name} | {flag.mean():.1%} | "
                         f"{1e3 * e.mean():.3f} | {1e3 * eh.mean():.3f} | {1e3 * e[wr].mean():.2f} | "
                         f"{1e3 * eh[wr].mean():.2f} | {(e / rr)[wr].mean():.4f} | {(eh / rr)[wr].mean():.4f} | "
                         f"{1e3 * np.percentile(e[wr], 95):.2f} | {1e3 * np.percentile(eh[wr], 95):.2f} |")
    # ---------------------------------------------------------- findings (numbers from this run)
    P, I = "plain", "invariant (shipped)"
    eP, eI = case_pred[P][3], case_pred[I][3]
    fr = lambda key, net: ", ".join(f"{stats[k, net][0]:.1%}" for k in key)  # noqa: E731
    rad = lambda k, net, j=1: f"{stats[k, net][j]:.4f}"  # noqa: E731
    lines += ["", "## Findings", "",
              f"* The three supplement configurations are flagged for the plain network "
              f"({int(case_pred[P][2].sum())}/3) and not for the invariant one ({int(case_pred[I][2].sum())}/3: a "
              "scaled and shifted copy of each lies in the box, so the network is valid there by symmetry). Neither "
              "network fails visibly as in the supplement: max mass-point errors are "
              + ", ".join(f"{1e3 * v:.1f}" for v in eP.max(1)) + " mm (plain, "
              + ", ".join(f"{v:.3f}" for v in eP.max(1) / r) + " radii) and "
              + ", ".join(f"{1e3 * v:.1f}" for v in eI.max(1)) + " mm (invariant, "
              + ", ".join(f"{v:.3f}" for v in eI.max(1) / r) + " radii) for (a), (b), (c). With handling the "
              "plain network's three paths become the exact ones (error 0); the invariant network's are unchanged.",
              "* The α = 1 point does not drift as in supplement Fig. 3c: its extrapolated error is at most "
              f"{1e3 * max(case_pred[P][5].max(), case_pred[I][5].max()):.2f} mm for either network, because the "
              "network predicts a residual (in radii) on the straight line o–i, so the end points are pinned by "
              "construction and only the small residual can move them.",
              f"* Random out-of-box sets: the plain network is flagged for {fr(['(A)', '(B)', '(C)'], P)} of sets "
              "A, B, C, so with handling it is not used at all there (error 0, but at the cost of the exact geometry "
              f"for every such muscle); without handling its wrapped error grows from {rad('(0)', P)} radii in the box "
              f"to {rad('(A)', P)} (A) and {rad('(B)', P)} (B). The invariant network is flagged for "
              f"{fr(['(A)', '(B)', '(C)'], I)}; its wrapped error stays at the in-box level in A and B "
              f"({rad('(A)', I)}, {rad('(B)', I)} against {rad('(0)', I)} radii), and in C (surfaces thinner than "
              f"1 % of the end points' distance) handling lowers it from {rad('(C)', I)} to {rad('(C)', I, 2)} radii; "
              "what remains there comes from the unflagged samples.",
              "* The two networks had different budgets (plain 15 000 steps, shipped invariant 150 000), so compare "
              "each network with its own in-box row (set 0), not the two absolute errors; the same-budget comparison "
              "is in [wrap_layers.md](wrap_layers.md).",
              ]
    for ln in lines:
        print(ln)

    # ----------------------------------------------------------------- figure
    fig, ax = plt.subplots(2, 3, figsize=(14, 11))
    dense = np.linspace(0.0, 1.0, 400)
    th = np.linspace(0, 2 * np.pi, 200)
    curve = np.asarray(exact_points(o, i, r, dense))
    for row, name in enumerate(nets):
        xn, xh, flag = case_pred[name][:3]
        for k, (title, *_rest) in enumerate(CASES):
            A = ax[row, k]
            A.fill(r[k] * np.cos(th), r[k] * np.sin(th), color="0.85")
            A.plot(curve[k, :, 0], curve[k, :, 1], "k-", lw=1, label="exact path")
            en = 1e3 * np.linalg.norm(xn[k] - xe[k], axis=-1).max()
            eh = 1e3 * np.linalg.norm(xh[k] - xe[k], axis=-1).max()
            A.plot(xn[k, :, 0], xn[k, :, 1], "o", ms=5, mfc="none", color="tab:blue", label=f"network (max {en:.1f} mm)")
            A.plot(xh[k, :, 0], xh[k, :, 1], "x", ms=5, color="tab:red",
                   label=f"handled → {'exact' if flag[k] else 'network'} (max {eh:.1f} mm)")
            pe = end_point(xn[k])
            A.plot(*pe[:2], "*", ms=10, color="tab:blue", label=f"network α = 1 ({1e3 * np.linalg.norm(pe - i[k]):.1f} mm off)")
            A.plot(*i[k, :2], "k+", ms=10, label="insertion")
            A.set_aspect("equal")
            A.set_title(f"{name}: {title}\n{'flagged' if flag[k] else 'not flagged'} by check_range", fontsize=9)
            A.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.2))   # below: panel (c) is narrow
            A.set_xlabel("x (m)")
        ax[row, 0].set_ylabel("y (m)")
    fig.suptitle("Supplement Fig. 3 cases, top view of the cylinder (axis z): exact vs network vs handled")
    fig.tight_layout()
    fig.savefig(OUT / "wrap_failures.png", dpi=110)

    runtime = time.perf_counter() - t0
    lines += ["", f"Runtime of `.venv/bin/python experiments/wrap_failures.py`: {runtime:.0f} s on this machine "
              "(2 shared CPU cores).", "", "![failures](wrap_failures.png)", ""]
    write_atomic(OUT / "wrap_failures.md", "\n".join(lines))
    print(f"runtime {runtime:.0f} s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
