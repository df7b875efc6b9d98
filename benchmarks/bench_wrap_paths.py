"""Cost of arm26's wrapped paths (TRIlong: three wraps) — lengths and moment arms, 50 states.

Compares, in one process, the two ways the exact mode can form ``J_Lq = ∂L/∂Y · J_Y`` (virtual-work
moment arms): pushing
forward J_Y's nq columns (the current choice when nq < 3M) and jacfwd over all 3M inputs of Y
(the previous version), plus the time to load the model.

    .venv/bin/python benchmarks/bench_wrap_paths.py [--models ../shared/models] [--out FILE]
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time
import warnings
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import musculax as mx
from musculax.io.files import write_atomic
from musculax.paths import wrapped


def _time(fn, *args, repeats=5):
    t0 = time.perf_counter()
    c = jax.jit(fn).lower(*args).compile()
    t_compile = time.perf_counter() - t0
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(c(*args))
        runs.append(time.perf_counter() - t0)
    return t_compile, statistics.median(runs), np.asarray(c(*args))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", type=Path, default=Path(__file__).resolve().parents[2] / "shared" / "models")
    ap.add_argument("--out", type=Path)
    a = ap.parse_args(argv)
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", mx.io.OsimWarning)
        # moment arms as the length's derivative (the push-forward); OpenSim's force lines (the loader's
        # default) take no J_Y push-forward at all
        model = mx.load_osim(a.models / "arm26.osim", wrap_forces="virtual_work")
    t_load = time.perf_counter() - t0
    q = jnp.asarray(np.random.default_rng(26).uniform(np.asarray(model.q_lower), np.asarray(model.q_upper), (50, model.nq)))
    rows, r_ref = [], None
    cl, rl, _ = _time(lambda x: mx.muscle_lengths(model, x), q)
    rows.append(("lengths", cl, rl))
    current = wrapped._value_along_q
    for name, strategy in [("moment arms, push-forward of J_Y columns (current)", current),
                           ("moment arms, jacfwd over Y (previous)", wrapped._value_by_jacfwd)]:
        wrapped._value_along_q = strategy
        jax.clear_caches()      # musculax.moment_arms is itself jitted: trace it again with this strategy
        try:
            c, r, val = _time(lambda x: mx.moment_arms(model, x), q)
        finally:
            wrapped._value_along_q = current
        rows.append((name, c, r))
        r_ref = val if r_ref is None else r_ref
        diff = np.max(np.abs(val - r_ref))
    lines = ["Command: `.venv/bin/python benchmarks/bench_wrap_paths.py`  ",
             f"Date: {time.strftime('%Y-%m-%d %H:%M')}; {platform.machine()}, JAX {jax.__version__}, "
             f"CPU backend, float64; arm26 (nq = {model.nq}, 6 muscles, TRIlong with 3 wraps), 50 states.  ",
             f"`load_osim(arm26)`: {t_load:.2f} s.  ",
             "",
             "| what | compile (s) | run, 50 states (ms) |", "|---|---:|---:|"]
    lines += [f"| {n} | {c:.1f} | {r * 1e3:.1f} |" for n, c, r in rows]
    lines += ["", f"Run-time ratio jacfwd / push-forward: {rows[2][2] / rows[1][2]:.1f}x; "
                  f"largest moment-arm difference between the two: {diff:.1e} m."]
    text = "\n".join(lines) + "\n"
    print(text)
    if a.out:
        write_atomic(a.out, text)


if __name__ == "__main__":
    main()
