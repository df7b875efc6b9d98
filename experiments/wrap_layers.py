"""Supplement §2 Fig. 2b and §3 Fig. 3a–c: wrapping-network depth and scale invariance (issue 5 items 3, 6).

1. Convergence of 3-, 6-, 8- and 12-layer cylinder networks (width 64, threshold
   1 %, same data, seed and step budget): minibatch and validation loss curves.
2. The scale/shift-invariant 6-layer network against a plain one (raw inputs,
   same residual form, same budget) on the training box and on the failure
   cases of supplement Fig. 3: radius outside the range (a), origin outside
   the box (b), insertion outside the box (c).

Run:  .venv/bin/python experiments/wrap_layers.py [--steps N]   (about 5 min on 2 CPU cores)
Writes docs/experiments/wrap_layers.png, wrap_fig3.png and wrap_layers.md.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from musculax.io.files import write_atomic  # noqa: E402
import musculax  # noqa: E402,F401  (float64)
from musculax.wrapping import cylinder_path, generate_samples, mass_points, midpoint_fractions  # noqa: E402
from musculax.wrapping.network import NetConfig, apply, check_range  # noqa: E402
from musculax.wrapping.train import Dataset, make_dataset, point_errors, train  # noqa: E402

OUT = Path(__file__).resolve().parents[1] / "docs" / "experiments"
LAYERS = (3, 6, 8, 12)
COLORS = {3: "tab:blue", 6: "tab:red", 8: "goldenrod", 12: "tab:purple"}


def _ds(s, keep=None):
    import jax.numpy as jnp
    k = np.ones(s.radius.shape, bool) if keep is None else keep
    return Dataset(jnp.asarray(s.origin[k]), jnp.asarray(s.insertion[k]), jnp.asarray(s.radius[k]),
                   jnp.asarray(s.points[k]), s.wrapped[k])


def failure_sets(n=2000):
    """Wrapped test paths for supplement Fig. 3 a–c (seeds not used in training)."""
    a = generate_samples("cylinder", n, 901, radius_range=(0.22, 0.3), keep_straight=False, progress=False)
    b = generate_samples("cylinder", 4 * n, 902, origin_box=(-1.25, 1.25), keep_straight=False, progress=False)
    c = generate_samples("cylinder", 4 * n, 903, insertion_box=(-1.25, 1.25), keep_straight=False, progress=False)
    return {"(a) radius 0.22–0.3": _ds(a),
            "(b) origin outside [−1,1]³": _ds(b, np.any(np.abs(b.origin) > 1, 1)),
            "(c) insertion outside [−1,1]³": _ds(c, np.any(np.abs(c.insertion) > 1, 1))}


def summarize(net, ds):
    """Mean / 95th-percentile mass-point error in mm (surface units are m) and in radii."""
    e = point_errors(net, ds)
    er = e / np.asarray(ds.radius)[:, None]
    return 1e3 * e.mean(), 1e3 * np.percentile(e, 95), er.mean()


def main(argv=None):
    p = argparse.ArgumentParser()
    p.add_argument("--steps", type=int, default=15000)
    p.add_argument("--samples", type=int, default=100_000)
    a = p.parse_args(argv)
    OUT.mkdir(parents=True, exist_ok=True)
    test = make_dataset(NetConfig("cylinder"), 6000, seed=555, progress=False)
    wr = test.wrapped
    lines = ["# Wrapping networks: depth (supplement Fig. 2b) and scale invariance (Fig. 3)", "",
             f"Cylinder, width 64, tanh, threshold 1 %, {a.samples} training samples, {a.steps} Adam steps, "
             "batch 256, seed 0, peak lr 3e-3 (warm-up + cosine). Errors: mean mass-point distance on 6000 fresh "
             "samples of the training distribution (half wrapped-only), mm (surface units are m) and in radii.", "",
             "| layers | params | train time (s) | final val loss | wrapped mean (mm) | wrapped mean (radii) | straight mean (mm) |",
             "|---|---|---|---|---|---|---|"]
    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    nets = {}
    for L in LAYERS:
        res = train(NetConfig("cylinder", layers=L), steps=a.steps, samples=a.samples, seed=0, progress=False)
        nets[L] = res.net
        n_par = sum(W.size + b.size for W, b in res.net.params)
        ch = res.loss.reshape(-1, 200).mean(1)
        ax[0].semilogy(200 * (np.arange(ch.size) + 1), ch, color=COLORS[L], label=f"{L} layers")
        ax[1].semilogy(res.val_steps, res.val_loss, color=COLORS[L], label=f"{L} layers")
        e = point_errors(res.net, test)
        er = e / np.asarray(test.radius)[:, None]
        lines.append(f"| {L} | {n_par} | {res.seconds:.0f} | {res.val_loss[-1]:.2e} | {1e3 * e[wr].mean():.2f} | "
                     f"{er[wr].mean():.4f} | {1e3 * e[~wr].mean():.2f} |")
        print(lines[-1], flush=True)
    for k, t in enumerate(["minibatch loss (mean per 200 steps)", "validation loss"]):
        ax[k].set_xlabel("Adam step")
        ax[k].set_ylabel("mean squared error, radii²")
        ax[k].set_title(t)
        ax[k].legend()
    fig.tight_layout()
    fig.savefig(OUT / "wrap_layers.png", dpi=120)

    # ---- scale invariance vs plain network on supplement Fig. 3's failure cases
    res_p = train(NetConfig("cylinder", invariant=False), steps=a.steps, samples=a.samples, seed=0, progress=False)
    plain, inv = res_p.net, nets[6]
    sets = {"in box (wrapped)": _ds_sub(test, wr), **failure_sets()}
    lines += ["", "## Scale/shift-invariant vs plain 6-layer network (same data, seed, budget)", "",
              "Wrapped test paths only. Mean and 95th-percentile mass-point error (mm), mean in radii; "
              "'flagged' is the share `check_range` marks out of range for each network.", "",
              "| test set | n | invariant mean / p95 (mm) | invariant (radii) | flagged | plain mean / p95 (mm) | plain (radii) | flagged |",
              "|---|---|---|---|---|---|---|---|"]
    for name, ds in sets.items():
        mi, pi_, ri = summarize(inv, ds)
        mp, pp, rp = summarize(plain, ds)
        fi = float(np.mean(check_range(inv.config, ds.origin, ds.insertion, ds.radius).mask))
        fp = float(np.mean(check_range(plain.config, ds.origin, ds.insertion, ds.radius).mask))
        lines.append(f"| {name} | {ds.radius.shape[0]} | {mi:.2f} / {pi_:.2f} | {ri:.4f} | {fi:.0%} | "
                     f"{mp:.2f} / {pp:.2f} | {rp:.4f} | {fp:.0%} |")
        print(lines[-1], flush=True)
    fig3(inv, plain)
    lines += ["", "![layers](wrap_layers.png)", "", "![fig3](wrap_fig3.png)", ""]
    write_atomic(OUT / "wrap_layers.md", "\n".join(lines))
    return 0


def _ds_sub(ds, k):
    return Dataset(ds.origin[k], ds.insertion[k], ds.radius[k], ds.points[k], ds.wrapped[k])


def fig3(inv, plain):
    """The supplement's three failure configurations (radius 0.25; origin (−1.1, 1.1, 0.45); insertion (−0.22, 1.17, −1.1))."""
    cases = [("(a) r = 0.25", np.array([-0.6, 0.5, 0.3]), np.array([0.7, -0.4, -0.2]), 0.25),
             ("(b) origin (−1.1, 1.1, 0.45)", np.array([-1.1, 1.1, 0.45]), np.array([0.6, -0.7, -0.3]), 0.1),
             ("(c) insertion (−0.22, 1.17, −1.1)", np.array([0.1, -0.8, 0.5]), np.array([-0.22, 1.17, -1.1]), 0.1)]
    fig, ax = plt.subplots(1, 3, figsize=(13, 4.3))
    al = np.concatenate([[0.0], np.asarray(midpoint_fractions(10)), [1.0]])
    for k, (title, o, i, r) in enumerate(cases):
        true = np.asarray(mass_points(cylinder_path(o, i, r), al))
        th = np.linspace(0, 2 * np.pi, 200)
        ax[k].fill(r * np.cos(th), r * np.sin(th), color="0.85")
        ax[k].plot(true[:, 0], true[:, 1], "k-", lw=1, label="exact path")
        for net, col, lab in ((inv, "tab:red", "invariant net"), (plain, "tab:blue", "plain net")):
            x = np.asarray(apply(net, o, i, r))
            err = 1e3 * np.max(np.linalg.norm(x - true[1:-1], axis=1))
            ax[k].plot(x[:, 0], x[:, 1], "o", color=col, ms=4, label=f"{lab} (max err {err:.0f} mm)")
        ax[k].set_aspect("equal")
        ax[k].set_title(title)
        ax[k].legend(fontsize=7)
        ax[k].set_xlabel("x (m)")
    ax[0].set_ylabel("y (m)")
    fig.suptitle("Mass points over a cylinder, top view (axis z): supplement Fig. 3 cases")
    fig.tight_layout()
    fig.savefig(OUT / "wrap_fig3.png", dpi=120)


if __name__ == "__main__":
    sys.exit(main())
