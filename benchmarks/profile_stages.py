"""Per-stage profile of the evaluation pipeline on OpenSim's models (issue 10, item 1).

For each model (arm26, leg6dof9musc, Rajagopal2016), massless and with physiological muscle
mass, every stage is compiled on its own, *cumulatively* (a stage's program includes the stages
before it, as a user calling it would run them): compile time (trace + lower + compile), optimized
HLO instruction count, one jitted call (µs, model passed as an argument, as the public functions
take it) and the per-state cost of one call batched over ``--batch`` states. A stage's own cost is
its row minus the row above. Each case runs in a subprocess with a time limit, so a compile that
does not finish is reported as "> limit" instead of stopping the profile.

    .venv/bin/python benchmarks/profile_stages.py [--models ../shared/models] [--json OUT.json]
                                                  [--limit 900] [--batch 256]

``--legacy`` profiles the stage functions of the code before the Data pipeline (commit f8b14e9,
run from a worktree of that commit with PYTHONPATH pointing at its src/). Note the stages differ:
the legacy "lengths" and "mass points" rows each include the kinematics; the current paths row is
the lengths of every muscle (not part of forward dynamics until muscles pull), and its mass-point
rows cover the inertial muscles only.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import platform
import sys
import time
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from timing import timed_call  # noqa: E402

MODELS = ("arm26", "leg6dof9musc", "Rajagopal2016")
MASSES = ("none", "physiological")


def _stages(legacy):
    """``[(name, fn(model, q, qd, tau))]``, cumulative."""
    import musculax as mx

    if legacy:
        from musculax.dynamics import dynamics_terms
        from musculax.kinematics import forward_kinematics
        from musculax.paths import lengths_from_points, mass_points, path_points

        return [
            ("kinematics", lambda m, q, qd, t: forward_kinematics(m, q, qd)),
            ("path points", lambda m, q, qd, t: path_points(m, forward_kinematics(m, q, qd))),
            ("lengths, J_Lq (incl. wrapped)", lambda m, q, qd, t: lengths_from_points(m, path_points(m, forward_kinematics(m, q, qd)))),
            ("mass points x, J, J̇q̇", lambda m, q, qd, t: mass_points(m, forward_kinematics(m, q, qd), skip_massless=True)),
            ("assembly M, f", lambda m, q, qd, t: dynamics_terms(m, q, qd)),
            ("solve q̈", lambda m, q, qd, t: mx.forward_dynamics(m, q, qd, t)),
        ]
    from musculax import pipeline as pl
    from musculax.data import make_data
    from musculax.kinematics import kinematics_position, kinematics_velocity
    from musculax.paths import path_lengths

    def kin(m, q, qd, t):
        k = kinematics_velocity(m, kinematics_position(m, q), q, qd)
        return k.R, k.p, k.jac, k.twist, k.bias

    def vel(m, q, qd):
        return pl.fwd_velocity(m, pl.fwd_position(m, make_data(m, q, qd)))

    return [
        ("kinematics (position and velocity)", kin),
        ("paths: lengths, J_Lq (incl. wrapped)", lambda m, q, qd, t: path_lengths(m, kinematics_position(m, q))),
        ("mass points x, J (position stage)", lambda m, q, qd, t: pl.fwd_position(m, make_data(m, q)).inertia),
        ("position stage: M", lambda m, q, qd, t: pl.fwd_position(m, make_data(m, q)).M),
        ("velocity stage: mass points J̇q̇, f", lambda m, q, qd, t: (vel(m, q, qd).inertia, vel(m, q, qd).bias)),
        ("solve q̈ (forward_dynamics)", lambda m, q, qd, t: mx.forward_dynamics(m, q, qd, t)),
    ]


def _case(model_dir, name, mass, legacy, batch, out):
    """Profile one (model, mass) case; puts one dict per stage on the queue ``out``."""
    warnings.simplefilter("ignore")
    import jax
    import jax.numpy as jnp
    import numpy as np

    import musculax as mx

    t0 = time.perf_counter()
    model = mx.load_osim(Path(model_dir) / f"{name}.osim", **({} if mass == "none" else {"muscle_mass": mass}))
    out.put({"stage": "load", "seconds": time.perf_counter() - t0, "nq": model.nq, "nb": model.nb,
             "nm": model.n_muscles})
    rng = np.random.default_rng(0)
    lo, hi = np.asarray(model.q_lower), np.asarray(model.q_upper)
    lo, hi = np.where(np.isfinite(lo), lo, -1.0), np.where(np.isfinite(hi), hi, 1.0)
    qb = jnp.asarray(rng.uniform(lo, hi, (batch, model.nq)))
    qdb = jnp.asarray(rng.normal(size=(batch, model.nq)))
    tb = jnp.zeros((batch, model.nq))
    q, qd, tau = qb[0], qdb[0], tb[0]
    for stage, fn in _stages(legacy):
        row = {"stage": stage}
        t0 = time.perf_counter()
        c = jax.jit(fn).lower(model, q, qd, tau).compile()
        row["compile"] = time.perf_counter() - t0
        row["hlo"] = sum(1 for line in c.as_text().splitlines() if " = " in line)
        row["call_us"] = timed_call(c, (model, q, qd, tau), 50) * 1e6
        out.put(dict(row))
        t0 = time.perf_counter()
        cb = jax.jit(jax.vmap(fn, (None, 0, 0, 0))).lower(model, qb, qdb, tb).compile()
        row["batch_compile"] = time.perf_counter() - t0
        row["batch_us"] = timed_call(cb, (model, qb, qdb, tb), 5) * 1e6 / batch
        out.put(row)


def run(model_dir, limit, batch, legacy, models=MODELS, masses=MASSES):
    results = []
    ctx = mp.get_context("spawn")
    for name in models:
        for mass in masses:
            q = ctx.Queue()
            p = ctx.Process(target=_case, args=(model_dir, name, mass, legacy, batch, q))
            t0 = time.perf_counter()
            p.start()
            rows = {}
            while p.is_alive() or not q.empty():
                try:
                    r = q.get(timeout=1.0)
                    rows[r["stage"]] = r
                    print(name, mass, r, flush=True)
                except Exception:
                    pass
                if time.perf_counter() - t0 > limit and p.is_alive():
                    p.terminate()
                    rows["__timeout__"] = {"stage": "__timeout__", "seconds": limit}
                    break
            p.join()
            results.append({"model": name, "mass": mass, "rows": list(rows.values())})
    return results


def markdown(results, limit):
    out = []
    for case in results:
        rows = {r["stage"]: r for r in case["rows"]}
        load = rows.get("load", {})
        out.append(f"**{case['model']}**, muscle mass {case['mass']} (nq {load.get('nq', '?')}, "
                   f"{load.get('nm', '?')} muscles; load {load.get('seconds', float('nan')):.1f} s)")
        out.append("")
        out.append("| stage (cumulative) | compile (s) | HLO instrs | one call (µs) | batched, per state (µs) | batched compile (s) |")
        out.append("|---|---:|---:|---:|---:|---:|")
        for r in case["rows"]:
            if r["stage"] in ("load", "__timeout__"):
                continue
            f = lambda k, fmt: (fmt.format(r[k]) if k in r else "—")  # noqa: E731
            out.append(f"| {r['stage']} | {f('compile', '{:.1f}')} | {f('hlo', '{:d}')} | {f('call_us', '{:.0f}')} "
                       f"| {f('batch_us', '{:.1f}')} | {f('batch_compile', '{:.1f}')} |")
        if "__timeout__" in rows:
            out.append(f"| (next stage) | > {limit:.0f} s for the case: stopped | | | | |")
        out.append("")
    return "\n".join(out)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", type=Path, default=Path(__file__).resolve().parents[2] / "shared" / "models")
    ap.add_argument("--json", type=Path)
    ap.add_argument("--limit", type=float, default=900.0, help="seconds per (model, mass) case")
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--legacy", action="store_true")
    ap.add_argument("--only", nargs="*", default=None, help="model names")
    a = ap.parse_args(argv)
    res = run(a.models, a.limit, a.batch, a.legacy, models=a.only or MODELS)
    meta = {"date": time.strftime("%Y-%m-%d %H:%M"), "machine": f"{os.cpu_count()} cores ({platform.machine()})",
            "python": sys.version.split()[0], "limit": a.limit, "batch": a.batch, "legacy": a.legacy}
    if a.json:
        a.json.write_text(json.dumps({"meta": meta, "results": res}, indent=1))
    print(markdown(res, a.limit))


if __name__ == "__main__":
    main()
