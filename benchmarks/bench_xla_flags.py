"""musculax's XLA:CPU default (``musculax.cache.XLA_CPU_DEFAULTS``) against XLA's own, in the same script.

Each case runs in a fresh subprocess (XLA reads its flags when JAX starts its backend), once with
``MUSCULAX_XLA_DEFAULTS=0`` (XLA's defaults) and once with musculax's, alternating for ``--rounds``
rounds. Per program: XLA's backend compile time in the whole child process (JAX's
``backend_compile_duration`` events, loading the model included; tracing and lowering are the same
either way), the program's first call including its compiles, and the best of 5 run times; the
outputs of both settings are compared (max abs difference). The table gives the best of the rounds.

* ``lma``: arm26 ``lengths_and_moment_arms`` over 32 random states (every wrap, exact mode);
* ``M_phys``: arm26 ``mass_matrix`` with physiological muscle mass (mass points on wrapped paths);
* ``fd_phys``: arm26 ``forward_dynamics`` with physiological muscle mass (adds ``J̇ q̇`` of those points);
* ``arm_rk4``: the example arm (massless), RK4 inside ``simulate``, 2000 steps of 0.1 ms, per step;
* ``arm26_rk4``: arm26 muscle-driven RK4 (excitations 0.2), 50 steps of 1 ms, per step;
* ``raj_fd``: Rajagopal2016 (massless) ``forward_dynamics`` vmapped over 256 states, per state.

    .venv/bin/python benchmarks/bench_xla_flags.py [--rounds 2] [--models ../shared/models]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CASES = ("lma", "M_phys", "fd_phys", "arm_rk4", "arm26_rk4", "raj_fd")

CHILD = textwrap.dedent("""
    import json, sys, time
    import jax, jax.numpy as jnp, numpy as np
    import musculax as mx
    from jax import monitoring

    case, models = sys.argv[1], sys.argv[2]
    compile_s = [0.0]
    monitoring.register_event_duration_secs_listener(
        lambda e, d, **k: compile_s.__setitem__(0, compile_s[0] + d) if e.endswith("backend_compile_duration") else None)

    sys.path.insert(0, sys.argv[-1])   # benchmarks/, for its timing helper
    from timing import timed_call

    def best(f, n=5):
        return timed_call(f, (), n, stat=min)

    rng = np.random.default_rng(0)
    if case in ("lma", "M_phys", "fd_phys", "arm26_rk4"):
        m = mx.load_osim(f"{models}/arm26.osim", warn=False,
                         muscle_mass="physiological" if case.endswith("phys") else None)
        Q = jnp.asarray(rng.uniform(np.asarray(m.q_lower), np.asarray(m.q_upper), (32, m.nq)))
    per = 1
    if case == "lma":
        f, per = (lambda: mx.lengths_and_moment_arms(m, Q)), 32
    elif case == "M_phys":
        f = lambda: mx.mass_matrix(m, Q[0])
    elif case == "fd_phys":
        qd = jnp.asarray(rng.normal(size=m.nq))
        f = lambda: mx.forward_dynamics(m, Q[0], qd, jnp.zeros(m.nq))
    elif case == "arm_rk4":
        arm = mx.models.arm(inertial=False)
        q0 = jnp.asarray(np.clip(np.asarray(arm.q_default) + 0.1, np.asarray(arm.q_lower), np.asarray(arm.q_upper)))
        s0 = mx.State(q0, jnp.zeros(arm.nq))
        sim = jax.jit(lambda mm, s: mx.simulate(mm, s, None, dt=1e-4, n_steps=2000, integrator="rk4").q[-1])
        f, per = (lambda: sim(arm, s0)), 2000
    elif case == "arm26_rk4":
        ms = m.muscles
        s0 = mx.State(jnp.array([0.0, 0.7]), jnp.zeros(2), jnp.full(ms.n, 0.05), jnp.full(ms.n_state, 0.1))
        u = 0.2 * jnp.ones(m.n_actuators)
        f, per = (lambda: mx.simulate(m, s0, dt=1e-3, n_steps=50, controls=u, integrator="rk4").q), 50
    elif case == "raj_fd":
        r = mx.load_osim(f"{models}/Rajagopal2016.osim", warn=False)
        Q = jnp.asarray(rng.uniform(np.asarray(r.q_lower), np.asarray(r.q_upper), (256, r.nq)))
        z = jnp.zeros_like(Q)
        fd = jax.jit(jax.vmap(lambda q, qd, t: mx.forward_dynamics(r, q, qd, t)))
        f, per = (lambda: fd(Q, z, z)), 256
    t0 = time.perf_counter(); out = jax.block_until_ready(f()); first = time.perf_counter() - t0
    leaves = [np.asarray(x, float).ravel() for x in jax.tree_util.tree_leaves(out)]
    print(json.dumps({"compile_s": compile_s[0], "first_s": first, "run_us": best(f) / per * 1e6,
                      "applied": mx.cache.xla_defaults_applied, "out": np.concatenate(leaves).tolist()}))
""")


def run(case, models, defaults):
    env = dict(os.environ, MUSCULAX_XLA_DEFAULTS="1" if defaults else "0")
    p = subprocess.run([sys.executable, "-c", CHILD, case, str(models), str(ROOT / "benchmarks")], env=env, capture_output=True, text=True,
                       check=True)
    return json.loads(p.stdout.strip().splitlines()[-1])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--models", default=str(ROOT.parent / "shared" / "models"))
    ap.add_argument("--cases", default=",".join(CASES))
    a = ap.parse_args(argv)
    import jax
    import jaxlib

    print(f"# {time.strftime('%Y-%m-%d %H:%M')}, {os.cpu_count()} cores ({platform.machine()}), JAX {jax.__version__}, "
          f"jaxlib {jaxlib.__version__}; load average {os.getloadavg()[0]:.1f}; {a.rounds} rounds, best of each")
    print("| program | XLA default: backend compile (s) | first call (s) | run (µs) | musculax default: backend "
          "compile (s) | first call (s) | run (µs) | compile ratio | run ratio | max abs diff |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for case in a.cases.split(","):
        res = {False: [], True: []}
        for _ in range(a.rounds):
            for d in (False, True):
                res[d].append(run(case, a.models, d))
        assert all(r["applied"] for r in res[True]) and not any(r["applied"] for r in res[False])
        b = {d: {k: min(r[k] for r in res[d]) for k in ("compile_s", "first_s", "run_us")} for d in res}
        diff = float(np.max(np.abs(np.asarray(res[True][0]["out"]) - np.asarray(res[False][0]["out"]))))
        print(f"| {case} | {b[False]['compile_s']:.1f} | {b[False]['first_s']:.1f} | {b[False]['run_us']:.1f} | "
              f"{b[True]['compile_s']:.1f} | {b[True]['first_s']:.1f} | {b[True]['run_us']:.1f} | "
              f"{b[False]['compile_s'] / b[True]['compile_s']:.2f}× | {b[False]['run_us'] / b[True]['run_us']:.2f}× | "
              f"{diff:.1e} |", flush=True)


if __name__ == "__main__":
    main()
