"""This version against a previous one, the two timed in alternation so that the machine's drift hits both alike.

On a shared VM the speed of the same program moves by up to 2× within minutes, more than most changes a
session measures; runs of one version after the other then compare the machine, not the code. Here one
long-lived child process per version compiles every case once, and the parent asks them in turn, case by
case and repetition by repetition, to run one timed call: each repetition of a case on both versions is
seconds apart. Report: the median per version and the ratio of the medians, the largest difference
between the two versions' outputs (the change should not move them, or only by rounding), and each
version's first call (trace, compile, run; the two workers start one after the other).

Cases (per-unit times: a state of a batch, or a step of a trajectory):

* ``arm_rk4``, ``arm_massless_rk4``: the example arm's RK4 step inside ``simulate`` (dt 1e-4, 1000 steps);
* ``leg_rk4``, ``legp_rk4``: leg6dof9musc's, without and with physiological muscle mass;
* ``leg_drive_rk4``, ``legp_drive_rk4``: leg6dof9musc muscle-driven (its muscles' state from
  ``initial_state`` at activation 0.1, every control 0.1; dt 1e-4, 500 steps), without and with physiological
  muscle mass;
* ``arm26_fd``, ``leg_fd``, ``legp_fd``, ``raj_fd``: public ``forward_dynamics`` over 1000 random states;
* ``trilong_lengths``, ``arm26_lengths``: public ``muscle_lengths`` over 200 states (arm26's TRIlong, three
  wraps; all six muscles); ``arm26_moment_arms``: public ``lengths_and_moment_arms`` over 200 states.

    taskset -c 1 .venv/bin/python benchmarks/bench_interleaved.py --baseline-rev HEAD~1 [--cases a,b] [--reps 15]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from benchmarks.suite import _baseline_worktree  # noqa: E402
MODELS = ROOT.parent / "shared" / "models"
CASES = ("arm_rk4", "arm_massless_rk4", "leg_rk4", "legp_rk4", "leg_drive_rk4", "legp_drive_rk4", "arm26_fd", "leg_fd", "legp_fd", "raj_fd",
         "trilong_lengths", "arm26_lengths", "arm26_moment_arms")

WORKER = textwrap.dedent("""
    import json, sys, time, warnings
    warnings.simplefilter("ignore")
    import jax, jax.numpy as jnp, numpy as np
    import musculax as mx
    sys.path.insert(0, sys.argv[1])
    from benchmarks.suite import _states
    models, cases = sys.argv[2], sys.argv[3].split(",")

    def osim(name, mass="none"):
        return mx.load_osim(f"{models}/{name}.osim", **({} if mass == "none" else {"muscle_mass": mass}))

    def rk4(model, steps=1000):
        q0 = jnp.asarray(np.clip(np.asarray(model.q_default) + 0.1, np.asarray(model.q_lower), np.asarray(model.q_upper)))
        s0 = mx.State(q0, jnp.zeros(model.nq))
        f = jax.jit(lambda m, s: mx.simulate(m, s, None, dt=1e-4, n_steps=steps, integrator="rk4").q)
        return f, (model, s0), steps

    def drive_rk4(model, steps=500):
        q0 = jnp.asarray(np.clip(np.asarray(model.q_default) + 0.05, np.asarray(model.q_lower), np.asarray(model.q_upper)))
        s0 = mx.initial_state(model, q0, jnp.zeros(model.nq), 0.1 * jnp.ones(model.muscles.n))
        u = 0.1 * jnp.ones(len(model.actuator_names))
        f = jax.jit(lambda m, s: mx.simulate(m, s, controls=lambda t, x: u, dt=1e-4, n_steps=steps, integrator="rk4",
                                             outputs=False).q)
        return f, (model, s0), steps

    def fd(model, n=1000):
        q, qd = _states(model, n)
        q, qd = jnp.asarray(q), jnp.asarray(qd)
        return mx.forward_dynamics, (model, q, qd, jnp.zeros_like(q)), n

    def lengths(model, n=200):
        return mx.muscle_lengths, (model, jnp.asarray(_states(model, n)[0])), n

    def build(c):
        if c == "arm_rk4": return rk4(mx.models.arm())
        if c == "arm_massless_rk4": return rk4(mx.models.arm(inertial=False))
        if c == "leg_rk4": return rk4(osim("leg6dof9musc"))
        if c == "legp_rk4": return rk4(osim("leg6dof9musc", "physiological"))
        if c == "leg_drive_rk4": return drive_rk4(osim("leg6dof9musc"))
        if c == "legp_drive_rk4": return drive_rk4(osim("leg6dof9musc", "physiological"))
        if c == "arm26_fd": return fd(osim("arm26"))
        if c == "leg_fd": return fd(osim("leg6dof9musc"))
        if c == "legp_fd": return fd(osim("leg6dof9musc", "physiological"))
        if c == "raj_fd": return fd(osim("Rajagopal2016"))
        if c == "trilong_lengths":
            from musculax.paths import muscle_subset
            return lengths(muscle_subset(osim("arm26"), [0]))
        if c == "arm26_lengths": return lengths(osim("arm26"))
        if c == "arm26_moment_arms":
            f, args, n = lengths(osim("arm26"))
            return (lambda m, q: mx.lengths_and_moment_arms(m, q)[1]), args, n
        raise ValueError(c)

    built = {}
    for c in cases:
        f, args, n = build(c)
        t0 = time.perf_counter(); out = np.asarray(jax.block_until_ready(f(*args))); first = time.perf_counter() - t0
        built[c] = (f, args, n)
        print(json.dumps({"case": c, "first_s": first, "out": out.ravel().tolist()}), flush=True)
    print("ready", flush=True)
    for line in sys.stdin:
        f, args, n = built[line.strip()]
        t0 = time.perf_counter(); jax.block_until_ready(f(*args)); dt = time.perf_counter() - t0
        print(json.dumps({"us": dt / n * 1e6}), flush=True)
""")


def _start(src, cases, models):
    env = dict(os.environ, PYTHONPATH=str(src))
    p = subprocess.Popen([sys.executable, "-c", WORKER, str(ROOT), str(models), ",".join(cases)], env=env,
                         stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    info = {}
    for line in p.stdout:
        if line.strip() == "ready":
            return p, info
        r = json.loads(line)
        info[r["case"]] = r
    raise RuntimeError(f"worker for {src} stopped before it was ready (rc {p.wait()})")


def _ask(p, case):
    p.stdin.write(case + "\n")
    p.stdin.flush()
    return json.loads(p.stdout.readline())["us"]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline-rev", required=True, help="git revision of the previous version")
    ap.add_argument("--cases", default=",".join(CASES))
    ap.add_argument("--reps", type=int, default=15)
    ap.add_argument("--models", default=str(MODELS))
    a = ap.parse_args(argv)
    cases = a.cases.split(",")
    for c in cases:
        if c not in CASES:
            raise SystemExit(f"unknown case {c!r}; known: {', '.join(CASES)}")
    rev = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", a.baseline_rev], capture_output=True,
                         text=True, check=True).stdout.strip()
    workers = []
    with _baseline_worktree(rev) as old_src:
        try:
            new, info_new = _start(ROOT / "src", cases, a.models)
            workers.append(new)
            old, info_old = _start(old_src, cases, a.models)
            workers.append(old)
            times = {(v, c): [] for v in ("new", "old") for c in cases}
            for _ in range(a.reps):
                for c in cases:
                    times[("new", c)].append(_ask(new, c))
                    times[("old", c)].append(_ask(old, c))
        finally:
            for p in workers:
                p.stdin.close()
                p.wait()
    print(f"baseline {rev}; {a.reps} alternating repetitions per case; µs per state or step (median)")
    print("| case | previous | this | speed-up | largest output difference (relative) | first call, previous / this (s) |")
    print("|---|---:|---:|---:|---:|---:|")
    for c in cases:
        o, n = np.median(times[("old", c)]), np.median(times[("new", c)])
        x, y = np.asarray(info_new[c]["out"]), np.asarray(info_old[c]["out"])
        diff = float(np.max(np.abs(x - y)) / max(np.max(np.abs(y)), 1e-300)) if x.shape == y.shape else float("nan")
        print(f"| {c} | {o:.2f} | {n:.2f} | {o / n:.2f}× | {diff:.1e} | "
              f"{info_old[c]['first_s']:.1f} / {info_new[c]['first_s']:.1f} |")


if __name__ == "__main__":
    main()
