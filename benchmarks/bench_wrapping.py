"""Type III (wrapping) benchmark (issue 5): per-step cost and compile time of a wrapped muscle.

The Type III test arm (universal shoulder, revolute elbow: nq = 3; the model of
``experiments/wrap_runtime.py``) with its triceps-like muscle (0.3 kg, K = 10) as

* Type I: straight origin → insertion, no surface;
* Type II: one humeral path point, no surface;
* Type III exact: over the cylinder, mass points from the wrapping library (J, J̇ q̇ by autodiff);
* Type III learned: over the cylinder, mass points from the shipped network (METHOD §5.3 composition),
  with the default ``out_of_range="warn"`` (a ``jax.debug.callback`` checks the training box on every
  evaluation) and with ``out_of_range="ignore"`` (no callback),

plus a straight 0.2 kg muscle (K = 4) in every case. For each: one jitted call of
``musculax.dynamics.dynamics_terms`` (mass matrix + bias force, at a wrapping state with q̇ ≠ 0),
and the per-step cost of RK4 from ``musculax.simulate`` (a ``lax.scan`` of ``--steps`` steps,
dt = 1e-4, run time / steps: four ``dynamics_terms`` + Cholesky solves per step). Times are medians
of ``--repeats`` timed runs after one warm-up, each ended with ``jax.block_until_ready``; compile
times are ``jax.jit(f).lower(...).compile()``.

Run:  .venv/bin/python benchmarks/bench_wrapping.py [--steps 2000] [--repeats 7] [--out docs/experiments/bench_wrapping.md]
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import statistics
import sys
import time

import jax
import jax.numpy as jnp

import musculax as mx
from musculax.dynamics import dynamics_terms

SECTION = "## Type III wrapping (issue 5)"


def arm(mode="exact", via=False, wrap=True):
    """The Type III test arm (:func:`musculax.models.wrap_arm`)."""
    return mx.models.wrap_arm("cylinder", mode, via=via, wrap=wrap)


CASES = [("Type I (straight)", lambda: arm(wrap=False)),
         ("Type II (1 path point)", lambda: arm(via=True, wrap=False)),
         ("Type III exact", lambda: arm("exact")),
         ("Type III learned", lambda: arm("learned")),
         # the default "warn" policy checks the training box through a host callback on every evaluation
         ("Type III learned, out_of_range=\"ignore\"",
          lambda: mx.set_wrap_mode(arm(), "learned", out_of_range="ignore"))]


def compile_fn(fn, *args):
    t0 = time.perf_counter()
    c = jax.jit(fn).lower(*args).compile()
    return c, time.perf_counter() - t0


def run_time(c, *args, repeats):
    jax.block_until_ready(c(*args))  # warm-up
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(c(*args))
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)


def bench(label, model, steps, repeats):
    q, qd = jnp.array([0.3, 0.2, 1.5]), jnp.array([0.5, -0.4, 1.0])  # elbow 1.5 rad: the wrap is active
    row = {"label": label}
    c, row["dyn_compile"] = compile_fn(lambda m, a, b: dynamics_terms(m, a, b), model, q, qd)
    row["dyn"] = run_time(c, model, q, qd, repeats=20 * repeats)

    def sim(m, a, b):
        return mx.simulate(m, mx.State(a, b), None, 1e-4, steps, "rk4").q[-1]

    c, row["sim_compile"] = compile_fn(sim, model, q, qd)
    row["rk4"] = run_time(c, model, q, qd, repeats=repeats) / steps
    return row


def table(rows):
    base = rows[0]
    out = ["| muscle path | dynamics_terms call (µs) | ×Type I | RK4 step (µs) | ×Type I "
           "| compile dynamics_terms (s) | compile RK4 simulate (s) |",
           "|---|---|---|---|---|---|---|"]
    for r in rows:
        out.append(f"| {r['label']} | {r['dyn'] * 1e6:.0f} | {r['dyn'] / base['dyn']:.2f} | {r['rk4'] * 1e6:.0f} "
                   f"| {r['rk4'] / base['rk4']:.2f} | {r['dyn_compile']:.1f} | {r['sim_compile']:.1f} |")
    return "\n".join(out)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=2000, help="RK4 steps per timed simulate call")
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--out", help="write the section (markdown) to this file")
    args = ap.parse_args(argv)
    load0 = os.getloadavg()[0]
    rows = []
    for label, make in CASES:
        rows.append(bench(label, make(), args.steps, args.repeats))
        print(f"done: {label} {rows[-1]}", file=sys.stderr, flush=True)
    load1 = os.getloadavg()[0]
    cmd = "python benchmarks/bench_wrapping.py " + " ".join(sys.argv[1:] if argv is None else argv)
    body = (f"{SECTION}\n\n"
            f"Command: `.venv/bin/{cmd.strip()}`  \n"
            f"Date: {datetime.datetime.now().strftime('%Y-%m-%d %H:%M')}  \n"
            f"Machine: {os.cpu_count()} cores ({platform.processor() or platform.machine()}), CPU backend, "
            f"JAX {jax.__version__}, float64; load average {load0:.1f} at start, {load1:.1f} at end.  \n"
            "Model: the Type III test arm (nq = 3, 2 bodies), its 0.3 kg muscle (K = 10) as a straight, path-point "
            "or wrapped (cylinder, exact or learned) path, plus a straight 0.2 kg muscle (K = 4). "
            f"`dynamics_terms`: one jitted call (includes the dispatch cost), median of {20 * args.repeats}; "
            f"RK4: `musculax.simulate` scan of {args.steps} steps, dt = 1e-4, per step, median of {args.repeats}. "
            "State: q = (0.3, 0.2, 1.5) (wrapping), q̇ = (0.5, −0.4, 1.0).\n\n"
            + table(rows) + "\n")
    print(body)
    if args.out:
        with open(args.out, "w") as f:
            f.write(body)
        print(f"wrote {args.out}", file=sys.stderr)
    return rows


if __name__ == "__main__":
    main()
