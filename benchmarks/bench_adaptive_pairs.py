"""Embedded pairs against each other on muscle-driven models: the evidence for ``adaptive.default_pair``.

For each model and pair, one decade ladder of accuracies: error against OpenSim's Manager at
accuracy 1e-9 (max |q − q_ref| over the coordinates and 10 ms outputs, rad or m), derivative
evaluations, accepted / rejected steps and wall time of one call (best of 3 after a compiling
call; the accuracy is traced, so one program per pair). The cases, excitations and initial states are
bench_forward's (constant excitations, 1 s).

    .venv/bin/python benchmarks/bench_adaptive_pairs.py [--case leg6dof9musc] [--case arm26]
                                                       [--pairs bosh3,tsit5] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from benchmarks.bench_forward import CASES, DT_OUT, MAX_STEPS, OpenSimCase, _levels, model_file  # noqa: E402

ACCURACIES = (1e-2, 1e-3, 1e-4, 1e-5, 1e-6, 1e-7)


def run_case(name, pairs, T=1.0):
    """Rows ``{model, pair, accuracy, error, n_evals, accepted, rejected, wall_s}`` of one model."""
    import jax
    import jax.numpy as jnp

    import musculax as mx
    from musculax.errors import IntegrationError
    from musculax.integrators.controls import prepare_controls

    case, n_out, rows = CASES[name], int(round(T / DT_OUT)), []
    with tempfile.TemporaryDirectory() as tmp:
        path = model_file(name, case["lock"], tmp)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            model = mx.load_osim(path)
        levels = _levels(case["levels"], list(model.actuator_names))
        o = OpenSimCase(path, case["q"], {n: levels[i] for i, n in enumerate(model.actuator_names)}, T)
        _, Y = o.run(1e-9)
        q_ref, qd_ref, a_ref, f_ref = o.columns(model, Y)
        s0 = mx.State(*(jnp.asarray(v[0]) for v in (q_ref, qd_ref, a_ref, f_ref)))
        ctl = prepare_controls(model, jnp.asarray(levels), n_out, model.body_mass.dtype)
        for pair in pairs:
            def run(acc, pair=pair):
                return mx.simulate(model, s0, dt=DT_OUT, n_steps=n_out, controls=ctl, accuracy=acc, outputs=False,
                                   max_steps=MAX_STEPS, integrator=pair)

            jax.block_until_ready(run(1e-3).q)
            for acc in ACCURACIES:
                row = dict(model=name, pair=pair, accuracy=acc)
                try:
                    tr = run(acc)
                except IntegrationError:   # a loose accuracy can fail (a fibre state leaving its domain)
                    rows.append(dict(row, error=float("inf")))
                    print(rows[-1], flush=True)
                    continue
                walls = []
                for _ in range(3):
                    t0 = time.perf_counter()
                    jax.block_until_ready(run(acc).q)
                    walls.append(time.perf_counter() - t0)
                st = tr.stats
                rows.append(dict(row, error=float(np.abs(np.asarray(tr.q) - q_ref).max()), n_evals=int(st.n_evals),
                                 accepted=int(st.n_accepted), rejected=int(st.n_rejected), wall_s=min(walls)))
                print(rows[-1], flush=True)
    return rows


def report(rows):
    out = ["| model | pair | accuracy | error (rad) | evaluations | steps accepted / rejected | wall (ms) |",
           "|---|---|---:|---:|---:|---:|---:|"]
    for r in rows:
        if not np.isfinite(r["error"]):
            out.append(f"| {r['model']} | {r['pair']} | {r['accuracy']:.0e} | failed (max_steps) | | | |")
            continue
        out.append(f"| {r['model']} | {r['pair']} | {r['accuracy']:.0e} | {r['error']:.2e} | {r['n_evals']} "
                   f"| {r['accepted']} / {r['rejected']} | {1e3 * r['wall_s']:.1f} |")
    return "\n".join(out)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", action="append", default=None, help="model (bench_forward's cases)")
    ap.add_argument("--pairs", default="bosh3,tsit5")
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args(argv)
    rows = []
    for name in a.case or ["leg6dof9musc", "arm26"]:
        rows += run_case(name, a.pairs.split(","))
    if a.json:
        a.json.write_text(json.dumps(rows, indent=1))
    print(report(rows))


if __name__ == "__main__":
    main()
