"""Inverse-dynamics benchmark (issue 4).

* A 1000-frame smooth motion (10 s at 100 Hz) on arm26 and leg6dof9musc,
  massless muscles: ``musculax.inverse_dynamics`` jitted and vmapped over all
  frames at once (after one warm-up call; the compile time is reported
  separately) against OpenSim 4.6's ``InverseDynamicsSolver`` called frame by
  frame from Python in the same script (set coordinates and speeds, realize
  velocity, solve with the accelerations). Both get the same q, q̇, q̈; the
  results are checked to agree. Times are the median of ``--repeats`` runs.
* ``musculax.load_osim`` of Rajagopal2016.osim: wall time and what it warns about.

Run:  .venv/bin/python benchmarks/bench_inverse_dynamics.py [--repeats 5]
The CPU may be shared; compare the ratio, which is measured in the same run.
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
import opensim as osim

import musculax as mx
from musculax.kinematics import coordinates_all
from musculax.validation import coordinate_mobility_map

MODELS = Path(__file__).resolve().parents[2] / "shared" / "models"
N = 1000


def frames(model):
    t = np.arange(N) * 0.01
    lo = np.maximum(np.asarray(model.q_lower), -1.2)
    hi = np.minimum(np.asarray(model.q_upper), 1.2)
    mid, amp = 0.5 * (lo + hi), 0.3 * (hi - lo)
    w = 2 * np.pi * (0.6 + 0.2 * np.arange(model.nq))
    ph = np.arange(model.nq)
    q = mid + amp * np.sin(w * t[:, None] + ph)
    qd = amp * w * np.cos(w * t[:, None] + ph)
    qdd = -amp * w ** 2 * np.sin(w * t[:, None] + ph)
    return q, qd, qdd


def bench_model(name, repeats):
    path = MODELS / f"{name}.osim"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", mx.io.OsimWarning)
        model = mx.load_osim(path)
    q, qd, qdd = frames(model)
    Q, QD, QDD = map(jnp.asarray, (q, qd, qdd))
    f = jax.jit(lambda a, b, c: mx.inverse_dynamics(model, a, b, c))
    t0 = time.perf_counter()
    f(Q, QD, QDD).block_until_ready()
    compile_s = time.perf_counter() - t0
    ours = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        tau = f(Q, QD, QDD).block_until_ready()
        ours.append(time.perf_counter() - t0)
    tau = np.asarray(tau)

    om = osim.Model(str(path))
    for i in range(om.getMuscles().getSize()):
        om.getMuscles().get(i).set_appliesForce(False)
    s = om.initSystem()
    cs = om.getCoordinateSet()
    nu = s.getNU()
    allc = list(model.all_coordinate_names)
    P = coordinate_mobility_map(om, s, allc)  # coordinate -> mobility
    qa, Ja, qda, qdda = map(np.asarray, jax.jit(jax.vmap(lambda a, b: coordinates_all(model, a, b)))(Q, QD))
    udots = [osim.Vector([float(v) for v in P @ (Ja[n] @ qdd[n] + qdda[n])]) for n in range(N)]
    solver = osim.InverseDynamicsSolver(om)
    theirs, ref = [], np.zeros((N, model.nq))
    for _ in range(repeats):
        t0 = time.perf_counter()
        for n in range(N):
            for j, c in enumerate(allc):
                cs.get(c).setValue(s, float(qa[n, j]), False)
                cs.get(c).setSpeedValue(s, float(qda[n, j]))
            om.realizeVelocity(s)
            tv = solver.solve(s, udots[n])
            ref[n] = (P @ Ja[n]).T @ np.array([tv.get(i) for i in range(nu)])
        theirs.append(time.perf_counter() - t0)
    err = np.max(np.abs(tau - ref)) / np.max(np.abs(ref))
    return dict(name=name, compile_s=compile_s, ours_s=statistics.median(ours),
                opensim_s=statistics.median(theirs), rel_err=err)


def bench_load(path):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        t0 = time.perf_counter()
        model = mx.load_osim(path)
        dt = time.perf_counter() - t0
    return dt, model, [str(w.message) for w in caught]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    print(f"# {platform.processor() or platform.machine()}, {jax.devices()[0].platform}, jax {jax.__version__}, "
          f"opensim {osim.GetVersion()}")
    print("| model | frames | musculax batched (ms) | OpenSim loop (ms) | ratio | compile (s) | max rel diff |")
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: |")
    for name in ("arm26", "leg6dof9musc"):
        r = bench_model(name, args.repeats)
        print(f"| {name} | {N} | {1e3 * r['ours_s']:.1f} | {1e3 * r['opensim_s']:.1f} | "
              f"{r['opensim_s'] / r['ours_s']:.1f}x | {r['compile_s']:.1f} | {r['rel_err']:.1e} |")
    dt, model, msgs = bench_load(MODELS / "Rajagopal2016.osim")
    print(f"\nRajagopal2016.osim: load_osim {dt:.2f} s; {model.nq} coordinates, {len(model.body_names) - 1} bodies, "
          f"{model.n_muscles} muscles loaded")
    for m in msgs:
        print("warning:", m)


if __name__ == "__main__":
    main()
