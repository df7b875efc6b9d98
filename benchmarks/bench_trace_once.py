"""Tracing the derivative and the wrapped-path geometry once per program (nested ``jax.jit``) against
tracing them at every call site, on arm26 (its wrapped paths: ~5 s of tracing per call site).

Each variant runs in a fresh process with no compilation cache: the first call (trace, lower, compile,
run) of ``simulate`` with adaptive steps (diffrax Tsit5: the derivative at 4 call sites) and then of
fixed-step RK4 (4 stages) in the same process, 5 output intervals each. "per call site" undoes the
nested jits (the functions they wrap, patched in where they are called).

    .venv/bin/python benchmarks/bench_trace_once.py [--model ../shared/models/arm26.osim]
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

CHILD = textwrap.dedent("""
    import json, sys, time
    import jax, numpy as np
    import musculax as mx
    from musculax import integrators
    from musculax.paths import wrapped
    from musculax.wrapping import muscle_path
    if sys.argv[2] == "per call site":
        integrators._derivative = integrators._state_derivative
        for mod in (wrapped, muscle_path):
            mod.wrapped_geometry = muscle_path.wrapped_geometry.__wrapped__
            mod.single_wrap_length = muscle_path.single_wrap_length.__wrapped__
    model = mx.load_osim(sys.argv[1], warn=False)
    ms = model.muscles
    s0 = mx.State(np.array([0.0, 0.7]), np.zeros(2), np.full(ms.n, 0.05), np.full(ms.n_state, 0.1))
    u = np.full((5, model.n_actuators), 0.2)
    out = {}
    for name, kw in (("adaptive (Tsit5, accuracy 1e-6)", dict(dt=0.01, accuracy=1e-6)), ("RK4", dict(dt=1e-3))):
        t = time.perf_counter()
        tr = mx.simulate(model, s0, n_steps=5, controls=u, **kw)
        jax.block_until_ready(tr.q)
        out[name] = time.perf_counter() - t
    print(json.dumps(out))
""")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default=str(ROOT.parent / "shared" / "models" / "arm26.osim"))
    a = ap.parse_args(argv)
    env = dict(os.environ, MUSCULAX_NO_CACHE="1")
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    rows = {}
    for variant in ("per call site", "once per program"):
        r = subprocess.run([sys.executable, "-c", CHILD, a.model, variant], env=env, capture_output=True, text=True,
                           check=True)
        rows[variant] = json.loads(r.stdout.strip().splitlines()[-1])
    print(f"load average {os.getloadavg()[0]:.1f}")
    print("| first call (s) | " + " | ".join(rows) + " | ratio |")
    print("|---|" + "---:|" * (len(rows) + 1))
    for case in rows["per call site"]:
        a0, a1 = rows["per call site"][case], rows["once per program"][case]
        print(f"| {case} | {a0:.1f} | {a1:.1f} | {a0 / a1:.2f} |")


if __name__ == "__main__":
    main()
