"""Per-muscle cost of the inertial stages: which muscle's mass points make a model slow.

Each muscle of the model on its own (``paths.muscle_subset``), with its muscle mass: compile time
and per-state run time of the position stage's mass points (``x``, ``J_kq``) and of the velocity
stage (``J̇_kq q̇`` and the bias, which includes the position stage), one jitted ``vmap`` over
``--batch`` random states in range (best of 5 calls after the first).

    .venv/bin/python benchmarks/profile_muscles.py [--model arm26] [--muscle-mass physiological]
                                                   [--batch 128] [MUSCLE ...]
"""

from __future__ import annotations

import argparse
import time
import warnings
from pathlib import Path

import numpy as np

MODELS = Path(__file__).resolve().parents[2] / "shared" / "models"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="arm26")
    ap.add_argument("--muscle-mass", default="physiological")
    ap.add_argument("--batch", type=int, default=128)
    ap.add_argument("muscles", nargs="*", help="default: every muscle")
    a = ap.parse_args(argv)
    import jax
    import jax.numpy as jnp

    import musculax as mx
    from musculax import pipeline as pl
    from musculax.data import make_data
    from musculax.paths import muscle_subset

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        full = mx.load_osim(MODELS / f"{a.model}.osim", muscle_mass=a.muscle_mass)
    rng = np.random.default_rng(0)
    lo, hi = np.asarray(full.q_lower)[:full.nq], np.asarray(full.q_upper)[:full.nq]
    Q = jnp.asarray(lo + (hi - lo) * rng.random((a.batch, full.nq)))
    QD = jnp.asarray(rng.normal(size=(a.batch, full.nq)))
    stages = {
        "position (x, J)": (lambda m, q, qd: pl.fwd_position(m, make_data(m, q)).inertia),
        "velocity (+ J̇q̇, f)": (lambda m, q, qd: pl.fwd_velocity(m, pl.fwd_position(m, make_data(m, q, qd))).bias),
    }
    print(f"{a.model}, muscle mass {a.muscle_mass}, {a.batch} states; wrap groups:",
          [(k, list(map(int, ix))) for k, _, _, ix in full.wrap_groups])
    print("| muscle | stage | compile (s) | per state (µs) |\n|---|---|---:|---:|")
    for name in a.muscles or full.muscle_names:
        m = muscle_subset(full, [full.muscle_names.index(name)])
        for label, fn in stages.items():
            f = jax.jit(jax.vmap(fn, (None, 0, 0)))
            t0 = time.perf_counter()
            jax.block_until_ready(f(m, Q, QD))
            compile_s = time.perf_counter() - t0
            runs = []
            for _ in range(5):
                t0 = time.perf_counter()
                jax.block_until_ready(f(m, Q, QD))
                runs.append(time.perf_counter() - t0)
            print(f"| {name} | {label} | {compile_s:.1f} | {min(runs) / a.batch * 1e6:.1f} |", flush=True)


if __name__ == "__main__":
    main()
