"""Core-engine benchmark (issue 2): compile time and per-step time.

Cases
-----
* the example arm (2 DOF, 5 straight muscles) with massless muscles
  (``inertial=False``; the builder needs K >= 1, so "0 mass points" means
  massless muscles, which still carry one zero-mass padding point each), and
  with K = 10 and K = 50 mass points per muscle;
* a synthetic 4-body chain (revolute, universal, spherical, revolute: 7 DOF)
  with 100 random straight inertial muscles (K = 10), built with
  :class:`musculax.ModelBuilder`.

For each case: compile time (``jax.jit(f).lower(...).compile()``) and per-step
time of ``musculax.simulate`` with semi-implicit Euler and RK4 (a
``lax.scan`` of ``--steps`` steps, per-step = run time / steps), and the time
of one jitted call of ``mass_matrix`` and ``forward_dynamics`` (these include
the fixed dispatch cost of a jitted call, reported separately). Times are the
median of ``--repeats`` runs after one warm-up, each ended with
``block_until_ready``.

A second part measures compile time of ``forward_kinematics`` and
``dynamics_terms`` on chains and binary trees of 4, 8, 16, 32 revolute bodies.

Run:  .venv/bin/python benchmarks/bench_core.py [--write docs/BENCHMARKS.md]
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import re
import statistics
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

import musculax as mx
from musculax.dynamics import dynamics_terms
from musculax.kinematics import forward_kinematics

SECTION = "## Core engine (issue 2)"

NOTES = """\
Notes (read ratios within one run; absolute times on a shared 2-core CPU are noisy):

* Type I muscles: the mass-point sums collapse exactly into five per-muscle moments of the mass
  distribution (`c00 = Σ m_k(1−α_k)²`, `c01 = Σ m_k α_k(1−α_k)`, `c11 = Σ m_k α_k²`, `w0`, `w1`;
  `dynamics._muscle_mass_terms`), so the per-step cost of straight muscles does not depend on K.
  Before that change (commit 8af5de0, same script) K = 50 cost 2.3–2.7× the massless arm and
  100 muscles × K = 10 on the 7-DOF chain ~21×.
* Path-point (Type II) muscles still evaluate every mass point (they change segment); their
  contribution is one GEMM `(m J)ᵀ J`.
* The tree is swept with a `lax.scan` over a padded table of depth levels, so compile time no
  longer grows with depth (before: +200 HLO instructions per level, a 32-body chain took ~30 s).
* Compile time is dominated by XLA's CPU backend: about half goes to LLVM optimisation
  (`XLA_FLAGS=--xla_backend_optimization_level=0` halves it at some cost in step time).
"""


# ------------------------------------------------------------------ models
def synthetic_model(n_muscles=100, mass_points=10, seed=0):
    """A 4-body chain (revolute, universal, spherical, revolute) with random straight inertial muscles."""
    rng = np.random.default_rng(seed)
    b = mx.ModelBuilder(gravity=(0.0, -9.81, 0.0), name="synthetic")
    kinds = [("revolute", 1), ("universal", 2), ("spherical", 3), ("revolute", 1)]
    names = ["ground"]
    nc = 0
    for i, (kind, n) in enumerate(kinds):
        name = f"seg{i}"
        b.add_body(mx.Body(name, 2.0, (0.0, -0.15, 0.0), (0.02, 0.005, 0.02, 0, 0, 0)))
        b.add_joint(mx.Joint(f"j{i}", kind, names[-1], name,
                             parent_frame=mx.Frame((0.0, -0.3 if i else 0.0, 0.0)),
                             coordinates=[f"q{nc + k}" for k in range(n)]))
        nc += n
        names.append(name)
    for k in range(n_muscles):
        a, c = sorted(rng.choice(len(names), 2, replace=False))  # two distinct bodies, origin proximal
        o = (rng.uniform(-0.03, 0.03), rng.uniform(-0.25, -0.05), rng.uniform(-0.03, 0.03))
        i = (rng.uniform(-0.03, 0.03), rng.uniform(-0.25, -0.05), rng.uniform(-0.03, 0.03))
        b.add_muscle(mx.Muscle(f"m{k}", [(names[a], o), (names[c], i)], mass=rng.uniform(0.05, 0.3),
                               mass_points=mass_points))
    return b.build()


def revolute_tree(n, branched=False):
    """``n`` revolute bodies: a chain (depth n) or a binary tree (depth ~log2 n)."""
    b = mx.ModelBuilder()
    for i in range(n):
        b.add_body(mx.Body(f"b{i}", 1.0, (0.0, -0.1, 0.0), (0.01, 0.01, 0.01, 0, 0, 0)))
        parent = ("ground" if i == 0 else f"b{(i - 1) // 2}") if branched else ("ground" if i == 0 else f"b{i - 1}")
        b.add_joint(mx.Joint(f"j{i}", "revolute", parent, f"b{i}",
                             parent_frame=mx.Frame((0.0, -0.2 if i else 0.0, 0.0)), coordinates=[f"q{i}"]))
    return b.build()


# ----------------------------------------------------------------- timing
def compile_fn(fn, *args):
    """Return (compiled, seconds to trace+lower+compile, optimized HLO instruction count)."""
    t0 = time.perf_counter()
    compiled = jax.jit(fn).lower(*args).compile()
    dt = time.perf_counter() - t0
    try:
        n_hlo = sum(1 for line in compiled.as_text().splitlines() if " = " in line)
    except Exception:  # pragma: no cover - as_text is best effort
        n_hlo = -1
    return compiled, dt, n_hlo


def run_time(compiled, *args, repeats=5):
    jax.block_until_ready(compiled(*args))  # warm-up
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(*args))
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)


def bench_case(label, model, steps, repeats, dt=1e-4):
    q = model.q_default + 0.3 * jnp.linspace(0.5, 1.0, model.nq)
    q = jnp.clip(q, model.q_lower + 1e-3, model.q_upper - 1e-3)
    qd = jnp.linspace(-1.0, 1.0, model.nq)
    tau = jnp.zeros(model.nq)
    row = {"label": label, "nq": model.nq, "nm": model.n_muscles, "K": int(model.mp_alpha.shape[-1])}
    for integ in ("semi_implicit_euler", "rk4"):
        def sim(m, q0, qd0, integ=integ):
            return mx.simulate(m, mx.State(q0, qd0), None, dt, steps, integ).q[-1]

        c, tc, nh = compile_fn(sim, model, q, qd)
        row[f"{integ}_compile"] = tc
        row[f"{integ}_step"] = run_time(c, model, q, qd, repeats=repeats) / steps
    c, tc, nh = compile_fn(lambda m, a: mx.mass_matrix(m, a), model, q)
    row["M_compile"], row["M_call"] = tc, run_time(c, model, q, repeats=repeats * 20)
    c, tc, nh = compile_fn(lambda m, a, b, t: mx.forward_dynamics(m, a, b, t), model, q, qd, tau)
    row["fd_compile"], row["fd_call"], row["fd_hlo"] = tc, run_time(c, model, q, qd, tau, repeats=repeats * 20), nh
    return row


def dispatch_floor(repeats):
    c, _, _ = compile_fn(lambda a: a + 1.0, jnp.zeros(2))
    return run_time(c, jnp.zeros(2), repeats=repeats * 20)


# ---------------------------------------------------------------- report
def us(x):
    return f"{x * 1e6:.1f}"


def tables(rows, scaling, floor):
    base = rows[0]
    out = [
        "| model | nq | muscles | K | compile Euler (s) | step Euler (µs) | ×base | compile RK4 (s) | step RK4 (µs) | ×base "
        "| mass_matrix call (µs) | forward_dynamics call (µs) | forward_dynamics compile (s) | fd HLO instrs |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        e, k = r["semi_implicit_euler_step"], r["rk4_step"]
        out.append(
            f"| {r['label']} | {r['nq']} | {r['nm']} | {r['K']} | {r['semi_implicit_euler_compile']:.2f} | {us(e)} "
            f"| {e / base['semi_implicit_euler_step']:.2f} | {r['rk4_compile']:.2f} | {us(k)} | {k / base['rk4_step']:.2f} "
            f"| {us(r['M_call'])} | {us(r['fd_call'])} | {r['fd_compile']:.2f} | {r['fd_hlo']} |"
        )
    out.append("")
    out.append(f"Dispatch floor (one jitted call of `a + 1`): {us(floor)} µs; the single-call columns include it.")
    if scaling:
        out += [
            "",
            "Compile time (s) of `forward_kinematics` and `dynamics_terms` vs. body count (revolute joints; "
            "optimized HLO instruction count in brackets):",
            "",
            "| tree | bodies | depth | forward_kinematics (s) | dynamics_terms (s) |",
            "|---|---|---|---|---|",
        ]
        for s in scaling:
            out.append(f"| {s['tree']} | {s['n']} | {s['depth']} | {s['fk']:.2f} [{s['fk_hlo']}] | {s['dyn']:.2f} [{s['dyn_hlo']}] |")
    return "\n".join(out)


def write_section(path, body):
    text = open(path).read() if os.path.exists(path) else "# Benchmarks\n"
    section = f"{SECTION}\n\n{body.rstrip()}\n"
    pat = re.compile(rf"^{re.escape(SECTION)}\n.*?(?=^## |\Z)", re.M | re.S)
    if pat.search(text):
        text = pat.sub(lambda _: section + "\n", text, count=1).rstrip() + "\n"
    else:
        text = text.rstrip() + "\n\n" + section
    with open(path, "w") as f:
        f.write(text)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=1000, help="steps per timed simulate call")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--no-scaling", action="store_true", help="skip the compile-time vs body-count part")
    ap.add_argument("--write", metavar="MD", help="replace the '%s' section of this markdown file" % SECTION)
    args = ap.parse_args(argv)

    load0 = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    cases = [
        ("arm (straight), massless muscles", mx.models.arm(inertial=False, mass_points=1, path_points=False)),
        ("arm (straight), K=10", mx.models.arm(mass_points=10, path_points=False)),
        ("arm (straight), K=50", mx.models.arm(mass_points=50, path_points=False)),
        ("arm (biceps via path points), K=10", mx.models.arm(mass_points=10)),
        ("synthetic chain, 100 muscles, K=10", synthetic_model(100, 10)),
    ]
    rows = []
    for label, model in cases:
        rows.append(bench_case(label, model, args.steps, args.repeats))
        print(f"done: {label}", file=sys.stderr, flush=True)
    floor = dispatch_floor(args.repeats)

    scaling = []
    if not args.no_scaling:
        for branched in (False, True):
            for n in (4, 8, 16, 32):
                m = revolute_tree(n, branched)
                q, qd = jnp.full(m.nq, 0.1), jnp.ones(m.nq)
                _, tfk, hfk = compile_fn(lambda mm, a, b: forward_kinematics(mm, a, b), m, q, qd)
                _, tdy, hdy = compile_fn(lambda mm, a, b: dynamics_terms(mm, a, b), m, q, qd)
                scaling.append({"tree": "binary tree" if branched else "chain", "n": n, "depth": len(m.levels),
                                "fk": tfk, "dyn": tdy, "fk_hlo": hfk, "dyn_hlo": hdy})
                print(f"done: {'tree' if branched else 'chain'} {n}", file=sys.stderr, flush=True)

    load1 = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    cmd = "python benchmarks/bench_core.py " + " ".join(sys.argv[1:] if argv is None else argv)
    header = (
        f"Command: `{cmd.strip()}`  \n"
        f"Date: {datetime.datetime.now().strftime('%Y-%m-%d %H:%M')}  \n"
        f"Machine: {os.cpu_count()} cores ({platform.processor() or platform.machine()}), CPU backend, "
        f"JAX {jax.__version__}, float64; load average {load0:.1f} at start, {load1:.1f} at end.  \n"
        f"Per-step times: `musculax.simulate` scan of {args.steps} steps, dt = 1e-4, median of {args.repeats}; "
        f"×base = per-step cost relative to the massless arm. \"Massless\" = `arm(inertial=False)`: "
        "the builder needs K ≥ 1, so each muscle keeps one zero-mass padding point that is still computed."
    )
    body = header + "\n\n" + tables(rows, scaling, floor) + "\n\n" + NOTES
    print(body)
    if args.write:
        write_section(args.write, body)
        print(f"wrote section to {args.write}", file=sys.stderr)


if __name__ == "__main__":
    main()
