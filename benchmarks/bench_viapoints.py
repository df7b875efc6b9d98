"""Type II path points: per-step cost and compile time vs path points and muscles; analytic chain vs autodiff.

    .venv/bin/python benchmarks/bench_viapoints.py [--repeat N] [--markdown]

Model: a chain of three hinged bodies; every muscle runs ground → b2 with n
path points spread over ground, b0, b1, b2; K = 10 mass points each.
"Step" is one forward-dynamics evaluation (mass matrix, bias, Cholesky solve;
an RK4 step is four of them). "Kinematics" is mass-point x_k, J_kq and
J̇_kq q̇ for all muscles. Timings are medians of jitted calls, CPU, float64.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import musculax as mx
from musculax.paths import mass_points

sys.path.insert(0, str(Path(__file__).resolve().parent))
from timing import timed_call  # noqa: E402


def build(n_points: int, n_muscles: int):
    rng = np.random.default_rng(0)
    b = mx.ModelBuilder()
    names = ["ground"]
    for i in range(3):
        b.add_body(mx.Body(f"b{i}", 1.0, (0.0, -0.15, 0.0), (0.01, 0.002, 0.01, 0, 0, 0)))
        b.add_joint(mx.Joint(f"j{i}", "revolute", names[-1], f"b{i}", mx.Frame((0.0, -0.3 if i else 0.0, 0.0)),
                             coordinates=[f"q{i}"]))
        names.append(f"b{i}")
    for m in range(n_muscles):
        bodies = ["ground"] + [names[min(3, 1 + (3 * k) // max(n_points, 1))] for k in range(n_points)] + ["b2"]
        ys = np.concatenate([[0.05], -np.linspace(0.02, 0.28, n_points) if n_points else [], [-0.2]])
        path = [(bb, (0.03 + 0.01 * rng.uniform(), float(y), 0.01 * rng.uniform())) for bb, y in zip(bodies, ys)]
        b.add_muscle(mx.Muscle(f"m{m}", path, mass=0.1, mass_points=10))
    return b.build()


def compiled(f, *args):
    t = time.perf_counter()
    c = jax.jit(f).lower(*args).compile()
    return c, time.perf_counter() - t


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=50)
    ap.add_argument("--points", type=int, nargs="*", default=[0, 2, 5, 10])
    ap.add_argument("--muscles", type=int, nargs="*", default=[1, 10, 100])
    args = ap.parse_args()
    print(f"# {platform.processor() or platform.machine()}, {os.cpu_count()} cores, jax {jax.__version__}, "
          f"{jax.devices()[0].platform}")
    print("| path points | muscles | step compile (s) | step (µs) | kin analytic (µs) | kin autodiff (µs) | autodiff / analytic |")
    print("|---|---|---|---|---|---|---|")
    for n in args.points:
        for nm in args.muscles:
            model = build(n, nm)
            q = model.q_default + 0.3
            qd = jnp.full(model.nq, 0.7)
            tau = jnp.zeros(model.nq)
            step, tc = compiled(lambda m, a, b, c: mx.forward_dynamics(m, a, b, c), model, q, qd, tau)
            ts = timed_call(step, (model, q, qd, tau), args.repeat)
            row = f"| {n} | {nm} | {tc:.2f} | {ts * 1e6:.0f} |"
            if n:
                kt = {}
                for meth in ("analytic", "autodiff"):
                    mm = dataclasses.replace(model, mass_point_method=meth)

                    def kin(m, a, b):
                        p = mass_points(m, mx.forward_kinematics(m, a, b))
                        return p.jac, p.bias

                    c, _ = compiled(kin, mm, q, qd)
                    kt[meth] = timed_call(c, (mm, q, qd), args.repeat)
                row += f" {kt['analytic'] * 1e6:.0f} | {kt['autodiff'] * 1e6:.0f} | {kt['autodiff'] / kt['analytic']:.2f} |"
            else:
                row += " (Type I) | | |"
            print(row, flush=True)


if __name__ == "__main__":
    main()
