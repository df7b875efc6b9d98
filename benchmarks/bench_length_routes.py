"""Lengths and ``J_Lq`` per path kind and wrap group: forward route against reverse route (issue 10).

For each model, each group of muscles the pipeline evaluates together (straight, polyline, and each wrap group
of the wrapped ones) is cut out as its own sub-model (:func:`musculax.paths.muscle_subset`) and timed, batched
over B states (one vmapped jitted call, per muscle and state): the kinematics alone (position stage, with body
Jacobians), lengths only, ``J_Lq`` by the forward route (nq tangents from the points' Jacobians,
:func:`musculax.paths.lengths_from_points`) and by the reverse route (one vjp, body-wrench pull-back). The
last column is the largest difference of the two ``J_Lq``; ``FORWARD_NQ`` picks between them. ``--wrap-forces``:
what ``J_Lq`` of a wrapped muscle is (``musculax.load_osim``'s option): "virtual_work" (default here, ``∂L/∂q``,
differentiated through the wrapping) or "opensim" (OpenSim's force lines, a cheap gradient after the value pass).

    PYTHONPATH=src .venv/bin/python benchmarks/bench_length_routes.py [--models DIR] [--states 64] [--only arm26 …]
                                                                      [--wrap-forces virtual_work|opensim]
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import musculax as mx  # noqa: E402
from musculax.kinematics import kinematics_position  # noqa: E402
from musculax.paths import FORWARD_NQ, kind_rows, muscle_subset, path_lengths  # noqa: E402
from timing import timed_call  # noqa: E402

MODELS = ("arm26", "leg6dof9musc", "Rajagopal2016")


def groups(model):
    """``[(label, muscle rows)]``: straight, polyline, then each wrap group."""
    out = [(kind, rows) for kind, rows in kind_rows(model) if kind != "wrapped"]
    for kinds, quads, mode, ix in model.wrap_groups:
        out.append((f"wrapped {'+'.join(kinds)} {tuple(quads)}", tuple(int(i) for i in ix)))
    return out


def row(model, label, rows, q):
    sub = muscle_subset(model, rows)
    fns = {"kinematics": lambda y: kinematics_position(sub, y).jac,
           "L": lambda y: path_lengths(sub, kinematics_position(sub, y), jacobian=False)[0],
           "forward": lambda y: path_lengths(sub, kinematics_position(sub, y), route="forward")[1],
           "reverse": lambda y: path_lengths(sub, kinematics_position(sub, y), route="reverse")[1]}
    per, out, comp = {}, {}, {}
    for k, f in fns.items():
        t0 = time.perf_counter()
        c = jax.jit(jax.vmap(f)).lower(q).compile()
        comp[k] = time.perf_counter() - t0
        per[k] = timed_call(c, (q,), 5, stat=min) / q.shape[0] / len(rows)
        out[k] = np.asarray(c(q))
    diff = float(np.max(np.abs(out["forward"] - out["reverse"])))
    cells = " | ".join(f"{per[k] * 1e6:.1f}" for k in fns)
    return (f"| {label} | {len(rows)} | {cells} | {per['forward'] / per['reverse']:.1f} | "
            f"{comp['forward']:.0f} / {comp['reverse']:.0f} | {diff:.0e} |")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", type=Path, default=Path(__file__).resolve().parents[2] / "shared" / "models")
    ap.add_argument("--states", type=int, default=64)
    ap.add_argument("--only", nargs="*", default=MODELS)
    ap.add_argument("--wrap-forces", choices=("virtual_work", "opensim"), default="virtual_work")
    a = ap.parse_args(argv)
    print(f"Command: `{' '.join(['benchmarks/bench_length_routes.py'] + (argv or sys.argv[1:]))}`; "
          f"{time.strftime('%Y-%m-%d %H:%M')}; JAX {jax.__version__}, CPU, float64; FORWARD_NQ = {FORWARD_NQ}; "
          f"wrap_forces {a.wrap_forces!r}; "
          f"load average {open('/proc/loadavg').read().split()[0]} at start\n")
    print("| group | muscles | kinematics (µs) | L only (µs) | L, J_Lq forward (µs) | L, J_Lq reverse (µs) | "
          "forward / reverse | compile fwd / rev (s) | max |ΔJ_Lq| |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for name in a.only:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            model = mx.load_osim(next(a.models.rglob(f"{name}.osim")), wrap_forces=a.wrap_forces)
        rng = np.random.default_rng(0)
        lo, hi = np.asarray(model.q_lower), np.asarray(model.q_upper)
        q = jnp.asarray(rng.uniform(lo, hi, (a.states, model.nq)))
        print(f"| **{name}** (nq {model.nq}) | | | | | | | | |", flush=True)
        for label, rows in groups(model):
            print(row(model, label, rows, q), flush=True)
    print(f"\nPer muscle and state, batched over {a.states} states (min of 5 calls); each group's call includes the "
          f"kinematics (first column); load average {open('/proc/loadavg').read().split()[0]} at end.")


if __name__ == "__main__":
    main()
