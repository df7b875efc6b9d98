"""Several-wrap paths that reuse the surface paths a pass has already built, against the previous version.

With two or more wraps, OpenSim's passes run until the length settles; the last pass often hands every
slot the segment it wrapped before, and each slot now keeps the path it built (``wrapped_geometry``).
This script times, in a subprocess per version (the baseline from a git worktree of ``--baseline-rev``),
alternating versions for ``--rounds`` rounds:

* a muscle-driven RK4 step of arm26 (massless, excitations 0.2, h = 1 ms, 50 steps, one trajectory),
* TRIlong's length (three wraps) one state at a time and batched over 64 states,

and checks that both versions give the same trajectory (max |Δq|).

    .venv/bin/python benchmarks/bench_pass_reuse.py [--baseline-rev 8297f80] [--rounds 2]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from benchmarks.suite import _baseline_worktree  # noqa: E402

CHILD = textwrap.dedent("""
    import json, sys
    import jax, jax.numpy as jnp, numpy as np
    import musculax as mx
    from musculax.kinematics import kinematics_position
    from musculax.paths import muscle_subset, path_lengths

    sys.path.insert(0, sys.argv[-1])   # benchmarks/, for its timing helper
    from timing import timed_call

    def best(f, n):
        return timed_call(f, (), n, stat=min)

    model = mx.load_osim(sys.argv[1], warn=False)
    ms = model.muscles
    s0 = mx.State(jnp.array([0.0, 0.7]), jnp.zeros(2), jnp.full(ms.n, 0.05), jnp.full(ms.n_state, 0.1))
    u = 0.2 * jnp.ones(model.n_actuators)
    run = lambda: mx.simulate(model, s0, dt=1e-3, n_steps=50, controls=u, integrator="rk4").q
    q = np.asarray(run())
    out = {"rk4_step_ms": best(run, 5) / 50 * 1e3, "q": q.tolist()}
    tri = muscle_subset(model, (model.muscle_names.index("TRIlong"),))
    L = lambda y: path_lengths(tri, kinematics_position(tri, y), jacobian=False)[0]
    rng = np.random.default_rng(0)
    Q = jnp.asarray(rng.uniform(np.asarray(model.q_lower), np.asarray(model.q_upper), (64, model.nq)))
    one, many = jax.jit(L), jax.jit(jax.vmap(L))
    jax.block_until_ready(one(Q[0])); jax.block_until_ready(many(Q))
    out["tri_single_us"] = float(np.mean([best(lambda: one(Q[i]), 3) for i in range(16)])) * 1e6
    out["tri_batched_us"] = best(lambda: many(Q), 5) / 64 * 1e6
    print(json.dumps(out))
""")

ROWS = (("rk4_step_ms", "arm26 muscle-driven RK4 step (ms)"),
        ("tri_single_us", "TRIlong length, one state per call (µs, mean of 16 states)"),
        ("tri_batched_us", "TRIlong length, batched over 64 (µs per state)"))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default=str(ROOT.parent / "shared" / "models" / "arm26.osim"))
    ap.add_argument("--baseline-rev", default="8297f80")
    ap.add_argument("--rounds", type=int, default=2)
    a = ap.parse_args(argv)
    # both versions under XLA's own code generator: the comparison is of the pass memo alone
    # (musculax.cache.XLA_CPU_DEFAULTS came later and is measured by bench_xla_flags.py)
    env = dict(os.environ, MUSCULAX_NO_CACHE="1", MUSCULAX_XLA_DEFAULTS="0")
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    res = {"previous": [], "now": []}
    with _baseline_worktree(a.baseline_rev) as old_src:
        for _ in range(a.rounds):
            for name, src in (("previous", old_src), ("now", ROOT / "src")):
                e = dict(env, PYTHONPATH=str(src))
                r = subprocess.run([sys.executable, "-c", CHILD, a.model, str(ROOT / "benchmarks")], env=e, capture_output=True, text=True,
                                   check=True, cwd=str(src.parent))
                res[name].append(json.loads(r.stdout.strip().splitlines()[-1]))
    dq = max(abs(x - y) for p, n in zip(res["previous"], res["now"])
             for rp, rn in zip(p["q"], n["q"]) for x, y in zip(rp, rn))
    print(f"load average {os.getloadavg()[0]:.1f}; baseline {a.baseline_rev}; best of {a.rounds} rounds; "
          f"trajectories max |Δq| {dq:.1e} rad")
    print(f"| | previous ({a.baseline_rev}) | now | speed-up |")
    print("|---|---:|---:|---:|")
    for key, label in ROWS:
        p, n = min(r[key] for r in res["previous"]), min(r[key] for r in res["now"])
        print(f"| {label} | {p:.2f} | {n:.2f} | {p / n:.2f}× |")


if __name__ == "__main__":
    main()
