"""The pipeline's pieces (musculax.staging) on and off, in one process: compile both, call them alternately.

    PYTHONPATH=src .venv/bin/python benchmarks/bench_pieces.py [CASE ...] [--rounds N]

Cases: ``legp_rk4`` (leg6dof9musc, physiological muscle mass, 50 muscle-driven RK4 steps of 1 ms, per step),
``leg_rk4`` (the same without muscle mass), ``legp_bosh3`` (0.1 s adaptive, Bosh3 at accuracy 1e-4, per call). Each program is
compiled with ``MUSCULAX_PIECES=auto`` (the default) and ``0`` (never); then ``ROUNDS`` alternating calls give
min / median, the ratio off/auto, both set-up times (the model's load and initial state, the program's trace and compile) and the outputs' relative
difference. Where ``auto`` decides against pieces both programs are the same (a ratio of ~1 is the noise).
"""

from __future__ import annotations

import argparse
import json
import os
import time
import warnings
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import musculax as mx
from musculax import staging

MODELS = Path(__file__).resolve().parents[2] / "shared" / "models"


def _case(name):
    """``(compiled program of no arguments, units per call)``: compiled ahead of time, so that it keeps the
    pieces setting it was traced under (a jitted function would retrace after ``jax.clear_caches``)."""
    warnings.simplefilter("ignore")
    m = mx.load_osim(MODELS / "leg6dof9musc.osim", warn=False,
                     muscle_mass="physiological" if name.startswith("legp") else None)
    if name.endswith("_rk4"):
        s0, u = mx.initial_state(m), 0.05 * jnp.ones(m.n_actuators)
        f = jax.jit(lambda s: mx.simulate(m, s, dt=1e-3, n_steps=50, controls=u, integrator="rk4").q)
        c = f.lower(s0).compile()
        return (lambda: c(s0)), 50
    s0, u = mx.initial_state(m), 0.05 * jnp.ones(m.n_actuators)
    f = jax.jit(lambda s: mx.simulate(m, s, dt=1e-2, n_steps=10, controls=u, integrator="bosh3", accuracy=1e-4).q)
    c = f.lower(s0).compile()
    return (lambda: c(s0)), 1


def run(name, rounds):
    progs = {}
    for env in ("auto", "0"):
        os.environ["MUSCULAX_PIECES"] = env
        staging._DECIDED.clear()
        jax.clear_caches()
        t = time.perf_counter()
        fn, per = _case(name)      # the model's load, initial state and the program's trace and compile
        progs[env] = (fn, time.perf_counter() - t, np.asarray(jax.block_until_ready(fn())),
                      any(staging._DECIDED.values()))
    times = {k: [] for k in progs}
    for _ in range(rounds):
        for k, (fn, *_rest) in progs.items():
            jax.block_until_ready(fn())
            t = time.perf_counter()
            jax.block_until_ready(fn())
            times[k].append((time.perf_counter() - t) / per * 1e6)
    ref = progs["0"][2]
    diff = float(np.max(np.abs(progs["auto"][2] - ref)) / max(np.max(np.abs(ref)), 1e-300))
    mm = {k: (min(v), float(np.median(v))) for k, v in times.items()}
    return {"case": name, "pieces_used": progs["auto"][3], "auto_us_min_median": mm["auto"],
            "off_us_min_median": mm["0"], "ratio_min": mm["0"][0] / mm["auto"][0],
            "ratio_median": mm["0"][1] / mm["auto"][1], "setup_and_compile_auto_s": progs["auto"][1],
            "setup_and_compile_off_s": progs["0"][1], "relative_difference": diff}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("cases", nargs="*", default=["legp_rk4", "leg_rk4", "legp_bosh3"])
    ap.add_argument("--rounds", type=int, default=9)
    a = ap.parse_args(argv)
    for name in a.cases:
        print(json.dumps(run(name, a.rounds)), flush=True)


if __name__ == "__main__":
    main()
