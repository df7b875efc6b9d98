"""musculax's XLA:CPU defaults (``musculax.cache.XLA_CPU_DEFAULTS``) against XLA's own, in the same script.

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
* ``arm_rk4_inertial``: the same with the example arm's inertial muscles (Type II via points, mass points);
* ``arm26_rk4``: arm26 muscle-driven RK4 (excitations 0.2), 50 steps of 1 ms, per step;
* ``raj_fd``: Rajagopal2016 (massless) ``forward_dynamics`` vmapped over 256 states, per state;
* ``leg_rk4``: leg6dof9musc muscle-driven RK4 (excitations 0.05), 200 steps of 1 ms, per step;
* ``legp_rk4``: the same with physiological muscle mass (mass points on its path-point muscles);
* ``arm_batch``: the example arm (massless), ``simulate_batch`` of 64 trajectories, 500 RK4 steps of 1 ms,
  per trajectory-step;
* ``arm_grad``: the example arm (massless), gradient of a 500-step RK4 loss with respect to the initial
  state and constant torques, per step.

``--setting LABEL=FLAGS`` (repeatable) adds a column set: musculax's defaults off and ``$XLA_FLAGS`` set to
FLAGS, e.g. to weigh a candidate flag against the present default.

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
CASES = ("lma", "M_phys", "fd_phys", "arm_rk4", "arm_rk4_inertial", "arm26_rk4", "raj_fd", "leg_rk4", "legp_rk4",
         "arm_batch", "arm_grad")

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
    if case in ("arm_rk4", "arm_rk4_inertial", "arm_batch", "arm_grad"):
        arm = mx.models.arm(inertial=case == "arm_rk4_inertial")
        q0 = jnp.asarray(np.clip(np.asarray(arm.q_default) + 0.1, np.asarray(arm.q_lower), np.asarray(arm.q_upper)))
    if case == "lma":
        f, per = (lambda: mx.lengths_and_moment_arms(m, Q)), 32
    elif case == "M_phys":
        f = lambda: mx.mass_matrix(m, Q[0])
    elif case == "fd_phys":
        qd = jnp.asarray(rng.normal(size=m.nq))
        f = lambda: mx.forward_dynamics(m, Q[0], qd, jnp.zeros(m.nq))
    elif case in ("arm_rk4", "arm_rk4_inertial"):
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
    elif case in ("leg_rk4", "legp_rk4"):
        m = mx.load_osim(f"{models}/leg6dof9musc.osim", warn=False,
                         muscle_mass="physiological" if case == "legp_rk4" else None)
        s0 = mx.initial_state(m)
        u = 0.05 * jnp.ones(m.n_actuators)
        f, per = (lambda: mx.simulate(m, s0, dt=1e-3, n_steps=200, controls=u, integrator="rk4").q), 200
    elif case == "arm_batch":
        Q0 = q0 + 0.2 * jnp.asarray(rng.uniform(-1.0, 1.0, (64, arm.nq)))
        s0 = mx.State(Q0, jnp.zeros_like(Q0))
        f, per = (lambda: mx.simulate_batch(arm, s0, None, dt=1e-3, n_steps=500, outputs=False).q[:, -1]), 64 * 500
    elif case == "arm_grad":
        def loss(q, tau):
            tr = mx.simulate(arm, mx.State(q, jnp.zeros(arm.nq)), tau, dt=1e-3, n_steps=500, outputs=False)
            return jnp.sum(tr.q[-1] ** 2) + jnp.sum(tr.qd[-1] ** 2)
        g = jax.jit(jax.grad(loss, (0, 1)))
        f, per = (lambda: g(q0, jnp.full(arm.nq, 0.1))), 500
    t0 = time.perf_counter(); out = jax.block_until_ready(f()); first = time.perf_counter() - t0
    leaves = [np.asarray(x, float).ravel() for x in jax.tree_util.tree_leaves(out)]
    print(json.dumps({"compile_s": compile_s[0], "first_s": first, "run_us": best(f) / per * 1e6,
                      "applied": mx.cache.xla_defaults_applied, "out": np.concatenate(leaves).tolist()}))
""")


def run(case, models, defaults, flags=None):
    env = dict(os.environ, MUSCULAX_XLA_DEFAULTS="1" if defaults else "0")
    if flags is not None:
        env["XLA_FLAGS"] = flags
    p = subprocess.run([sys.executable, "-c", CHILD, case, str(models), str(ROOT / "benchmarks")], env=env, capture_output=True, text=True,
                       check=True)
    return json.loads(p.stdout.strip().splitlines()[-1])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--models", default=str(ROOT.parent / "shared" / "models"))
    ap.add_argument("--cases", default=",".join(CASES))
    ap.add_argument("--setting", action="append", default=[], metavar="LABEL=FLAGS",
                    help="another setting: musculax's defaults off, $XLA_FLAGS = FLAGS")
    ap.add_argument("--no-xla-defaults", action="store_true",
                    help="leave out XLA's own defaults (ratios then against musculax's defaults)")
    a = ap.parse_args(argv)
    import jax
    import jaxlib

    settings = [("XLA's defaults", False, None), ("musculax's defaults", True, None)]
    settings += [(lab, False, fl) for lab, fl in (x.split("=", 1) for x in a.setting)]
    if a.no_xla_defaults:
        settings = settings[1:]
    print(f"# {time.strftime('%Y-%m-%d %H:%M')}, {os.cpu_count()} cores ({platform.machine()}), JAX {jax.__version__}, "
          f"jaxlib {jaxlib.__version__}; load average {os.getloadavg()[0]:.1f}; {a.rounds} rounds, best of each")
    for lab, _, fl in (x for x in settings if x[2] is not None):
        print(f"# {lab}: XLA_FLAGS={fl!r}")
    ref = settings[0][0].replace(" defaults", "")
    print(f"| program | setting | backend compile (s) | first call (s) | run (µs) | compile: {ref} / this | "
          f"run: {ref} / this | max abs diff from {ref} |")
    print("|---|---|---:|---:|---:|---:|---:|---:|")
    for case in a.cases.split(","):
        res = [[] for _ in settings]
        for _ in range(a.rounds):
            for k, (_, d, fl) in enumerate(settings):
                res[k].append(run(case, a.models, d, fl))
        assert all(bool(r["applied"]) == d for (_, d, _), rs in zip(settings, res) for r in rs)
        b = [{key: min(r[key] for r in rs) for key in ("compile_s", "first_s", "run_us")} for rs in res]
        for k, (lab, _, _) in enumerate(settings):
            diff = float(np.max(np.abs(np.asarray(res[k][0]["out"]) - np.asarray(res[0][0]["out"]))))
            print(f"| {case} | {lab} | {b[k]['compile_s']:.1f} | {b[k]['first_s']:.1f} | {b[k]['run_us']:.1f} | "
                  f"{b[0]['compile_s'] / b[k]['compile_s']:.2f}× | {b[0]['run_us'] / b[k]['run_us']:.2f}× | "
                  f"{diff:.1e} |", flush=True)


if __name__ == "__main__":
    main()
