"""Pieces of a step as one compiled function each: a one-trip loop around each wrap group and each inertial
mass-point group, against the plain program (issue 10 item 5; tried in session 24, not kept).

XLA:CPU runs a program kernel by kernel but compiles the body of a small loop (at most
``xla_cpu_small_while_loop_byte_threshold`` bytes accessed, :mod:`musculax.cache`) as one function. A muscle-driven
step of arm26, or of leg6dof9musc with physiological mass, is too large for that. This script runs the
pieces inside it as the bodies of loops of one trip whose count XLA cannot see, ``1 + any(x ≠ x)``, kept
unbatched under ``vmap`` by :func:`musculax.wrapping.loops.batch_all`. Each loop sits inside a
``jax.custom_jvp`` whose rule is the plain function's jvp, so forward and reverse mode never meet the loop.
Closed-over tracers become operands (``jax.closure_convert``), so derivatives with respect to them are exact.
The pieces are patched in at run time (``paths.wrapped._over_group``, and ``kind_mass_points`` as
``dynamics.assembly`` calls it for its inertial groups).

Each case's program is compiled twice in one process, with the pieces on and off. Both are then called
alternately ``ROUNDS`` times, which gives min / median per step (or per state), the ratio, both compile times and
the outputs' relative difference.

Run:  PYTHONPATH=src .venv/bin/python experiments/one_trip_pieces.py [CASE ...] [--rounds N]
      cases: legp_rk4 arm26_rk4 raj_rk4 legp_fd rajp_fd (default: legp_rk4 arm26_rk4)
Results (2026-12-25, 2 cores) are in docs/BENCHMARKS.md, session 24.
"""

from __future__ import annotations

import argparse
import json
import time
import warnings
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import musculax as mx
from musculax import pipeline
from musculax.dynamics import assembly
from musculax.packing import _one_trip
from musculax.paths import kind_mass_points
from musculax.paths import wrapped as wrapped_paths
from musculax.wrapping.loops import batch_all

MODELS = Path(__file__).resolve().parents[2] / "shared" / "models"
ON = {"value": False}


def _trip_count(leaves):
    """A traced 1 XLA cannot fold (2 where the first float element is NaN), unbatched under ``vmap``."""
    for x in leaves:
        if jnp.issubdtype(jnp.result_type(x), jnp.floating) and jnp.size(x):
            x0 = jax.lax.stop_gradient(jnp.ravel(x)[0])
            return 1 + (~batch_all(x0 == x0)).astype(jnp.int32)
    return None


def staged(f):
    """``f`` as the body of a one-trip loop while :data:`ON` holds, with the derivatives of ``f``."""
    def call(*args):
        if not ON["value"]:
            return f(*args)
        fc, consts = jax.closure_convert(f, *args)
        fj = jax.jit(fc)

        @jax.custom_jvp
        def g(*ops):
            n = _trip_count(jax.tree_util.tree_leaves(ops))
            return fj(*ops) if n is None else _one_trip(fj, n, ops)   # the public single calls' loop

        @g.defjvp
        def _(primals, tangents):
            return jax.jvp(fc, primals, tangents)

        return g(*args, *consts)

    return call


def _patch():
    plain_over_group = wrapped_paths._over_group

    def over_group(f, in_axes, *args):
        return plain_over_group(staged(f), in_axes, *args)

    def mass_points(sub, kind, kin, **kw):   # dynamics.assembly's inertial groups, one piece each
        return staged(lambda k: kind_mass_points(sub, kind, k, **kw))(kin)

    wrapped_paths._over_group = over_group
    assembly.kind_mass_points = mass_points


def _case(name):
    """``(function, args, units per call)`` of a named case."""
    warnings.simplefilter("ignore")
    rng = np.random.default_rng(0)
    file = {"legp": "leg6dof9musc", "arm26": "arm26", "raj": "Rajagopal2016", "rajp": "Rajagopal2016"}[name.split("_")[0]]
    mass = "physiological" if name.split("_")[0] in ("legp", "rajp") else None
    m = mx.load_osim(MODELS / f"{file}.osim", warn=False, muscle_mass=mass)
    if name.endswith("_rk4"):
        if file == "arm26":
            ms = m.muscles
            s0 = mx.State(jnp.array([0.0, 0.7]), jnp.zeros(2), jnp.full(ms.n, 0.05), jnp.full(ms.n_state, 0.1))
            u = 0.2 * jnp.ones(m.n_actuators)
        else:
            s0, u = mx.initial_state(m), 0.05 * jnp.ones(m.n_actuators)
        n = 20 if file == "Rajagopal2016" else 50
        return (lambda s: mx.simulate(m, s, dt=1e-3, n_steps=n, controls=u, integrator="rk4").q), (s0,), n
    B = 64 if file == "Rajagopal2016" else 1000
    Q = jnp.asarray(rng.uniform(np.asarray(m.q_lower), np.asarray(m.q_upper), (B, m.nq)))
    return jax.vmap(lambda q: pipeline.forward(m, q, 0 * q, 0 * q).qdd), (Q,), B


def run(name, rounds):
    progs = {}
    for on in (True, False):
        ON["value"] = on
        jax.clear_caches()
        fn, args, per = _case(name)
        t = time.perf_counter()
        c = jax.jit(fn).lower(*args).compile()
        progs[on] = (c, time.perf_counter() - t, np.asarray(c(*args)))
    times = {True: [], False: []}
    for _ in range(rounds):
        for on in (True, False):
            c = progs[on][0]
            jax.block_until_ready(c(*args))
            t = time.perf_counter()
            jax.block_until_ready(c(*args))
            times[on].append((time.perf_counter() - t) / per * 1e6)
    ref = progs[False][2]
    diff = float(np.max(np.abs(progs[True][2] - ref)) / max(np.max(np.abs(ref)), 1e-300))
    mm = {k: (min(v), float(np.median(v))) for k, v in times.items()}
    return {"case": name, "staged_us_min_median": mm[True], "plain_us_min_median": mm[False],
            "ratio_min": mm[False][0] / mm[True][0], "ratio_median": mm[False][1] / mm[True][1],
            "compile_staged_s": progs[True][1], "compile_plain_s": progs[False][1], "relative_difference": diff}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("cases", nargs="*", default=["legp_rk4", "arm26_rk4"])
    ap.add_argument("--rounds", type=int, default=15)
    a = ap.parse_args(argv)
    _patch()
    for name in a.cases:
        print(json.dumps(run(name, a.rounds)), flush=True)


if __name__ == "__main__":
    main()
