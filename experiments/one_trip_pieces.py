"""Pieces of a step as one compiled function each (one-trip loops around wrap groups, mass-point groups or the
pipeline's stages), against the plain program (issue 10 item 5; tried in sessions 24 and 25, not kept).

XLA:CPU runs a program kernel by kernel but compiles the body of a small loop (at most
``xla_cpu_small_while_loop_byte_threshold`` bytes accessed, :mod:`musculax.cache`) as one function. A muscle-driven
step of arm26, or of leg6dof9musc with physiological mass, is too large for that. This script runs the
pieces inside it as the bodies of loops of one trip whose count XLA cannot see, ``1 + any(x ≠ x)``, kept
unbatched under ``vmap`` by :func:`musculax.wrapping.loops.batch_all`. Each loop sits inside a
``jax.custom_jvp`` whose rule is the plain function's jvp, so forward and reverse mode never meet the loop.
Closed-over tracers become operands (``jax.closure_convert``), so derivatives with respect to them are exact.
The pieces are patched in at run time, chosen by name or preset (``--pieces``, :data:`PRESETS`): each wrap
group (``paths.wrapped._over_group``), each inertial group's mass points (``kind_mass_points`` as
``dynamics.assembly`` calls it), or the pipeline's own functions (kinematics, lengths, the inertial groups'
position and velocity, the solve, the stages whole).

The library's own pieces (:mod:`musculax.staging`, which grew out of this experiment) are turned off
(``MUSCULAX_PIECES=0``), so that only the patched ones differ. Each case's program is compiled twice in one
process, with the pieces on and off. Both are then called
alternately ``ROUNDS`` times, which gives min / median per step (or per state), the ratio, both compile times and
the outputs' relative difference.

Run:  PYTHONPATH=src .venv/bin/python experiments/one_trip_pieces.py [CASE ...] [--rounds N] [--pieces P]
      cases: legp_rk4 leg_rk4 arm26_rk4 raj_rk4 legp_fd leg_fd rajp_fd (default: legp_rk4 arm26_rk4)
Results (2 cores) are in docs/BENCHMARKS.md: "wraps" in session 24, the other presets in session 25.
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
from musculax import pipeline
from musculax.dynamics import assembly
from musculax.paths import kind_mass_points
from musculax.paths import wrapped as wrapped_paths
from musculax.staging import piece

MODELS = Path(__file__).resolve().parents[2] / "shared" / "models"
ON = {"value": False}


def staged(f):
    """``f`` as a piece (:func:`musculax.staging.piece`, the one-trip loop this experiment first tried) while
    :data:`ON` holds."""
    def call(*args):
        return piece(f)(*args) if ON["value"] else f(*args)

    return call


def _stage(module, name):
    """``module.name`` (a function of pytrees of arrays and static keyword arguments) as one piece."""
    orig = getattr(module, name)

    def piece(*args, **kw):
        return staged(lambda *a: orig(*a, **kw))(*args)

    setattr(module, name, piece)


def _wrap_groups():
    plain_over_group = wrapped_paths._over_group
    wrapped_paths._over_group = lambda f, in_axes, *args: plain_over_group(staged(f), in_axes, *args)


def _mass_point_groups():   # dynamics.assembly's inertial groups, one piece each
    assembly.kind_mass_points = lambda sub, kind, kin, **kw: staged(lambda k: kind_mass_points(sub, kind, k, **kw))(kin)


def _assembly():
    for name in ("skeleton_mass_matrix", "skeleton_bias", "muscle_mass_matrix", "muscle_bias"):
        _stage(assembly, name)


def _position_in_two():
    """The position stage as two pieces: kinematics and lengths; mass points and mass matrix."""
    import dataclasses

    from musculax.kinematics import kinematics_position
    from musculax.paths import path_lengths

    def position(model, d, lengths=False):
        def geometry(q):
            kin = kinematics_position(model, q)
            return kin, (path_lengths(model, kin, speed=True) if lengths and model.n_muscles else (None,) * 3)

        def inertia(kin):
            inertia = assembly.muscle_inertia_position(model, kin)
            M = assembly.skeleton_mass_matrix(model, kin)
            dM = assembly.muscle_mass_matrix(model, inertia)
            return inertia, M if dM is None else M + dM

        kin, (L, JL, JS) = staged(geometry)(d.q)
        inertia, M = staged(inertia)(kin)
        return dataclasses.replace(d, kin=kin, inertia=inertia, M=M, length=L, length_jac=JL,
                                   lengthening_jac=None if JS is JL else JS)

    pipeline.fwd_position = position


def _inertia_with_assembly():
    """The stages with each inertial part and its assembly as one piece: mass points and mass matrix (position);
    kinematics' velocity, mass points' J̇ q̇ and the bias (velocity)."""
    import dataclasses

    from musculax.kinematics import kinematics_position, kinematics_velocity
    from musculax.paths import path_lengths

    def position(model, d, lengths=False, pieces=False):
        def inertia(kin):
            inertia = assembly.muscle_inertia_position(model, kin)
            M = assembly.skeleton_mass_matrix(model, kin)
            dM = assembly.muscle_mass_matrix(model, inertia)
            return inertia, M if dM is None else M + dM

        kin = staged(lambda q: kinematics_position(model, q))(d.q)
        inertia, M = staged(inertia)(kin)
        L = JL = JS = None
        if lengths and model.n_muscles:
            L, JL, JS = staged(lambda k: path_lengths(model, k, speed=True))(kin)
        return dataclasses.replace(d, kin=kin, inertia=inertia, M=M, length=L, length_jac=JL,
                                   lengthening_jac=None if JS is JL else JS)

    def velocity(model, d, pieces=False):
        qd = jnp.zeros_like(d.q) if d.qd is None else d.qd

        def bias(kin, inertia0):
            kin = kinematics_velocity(model, kin, d.q, qd)
            inertia = assembly.muscle_inertia_velocity(model, kin, inertia0)
            f = assembly.skeleton_bias(model, kin) + assembly.passive_forces(model, d.q, qd)
            df = assembly.muscle_bias(model, inertia)
            return kin, inertia, f if df is None else f + df

        kin, inertia, f = staged(bias)(d.kin, d.inertia)
        J = d.length_jac if d.lengthening_jac is None else d.lengthening_jac
        return dataclasses.replace(d, qd=qd, kin=kin, inertia=inertia, bias=f, lengthening=None if J is None else J @ qd)

    pipeline.fwd_position, pipeline.fwd_velocity = position, velocity


#: the pieces: patch functions by name (pipeline's and assembly's own functions, staged whole)
PIECES = {"wrap_groups": _wrap_groups, "mass_point_groups": _mass_point_groups, "assembly": _assembly,
          "position_in_two": _position_in_two, "inertia_with_assembly": _inertia_with_assembly,
          **{n: (lambda n=n: _stage(pipeline, n)) for n in ("kinematics_position", "kinematics_velocity",
                                                          "path_lengths", "solve_spd", "fwd_velocity",
                                                          "fwd_actuation", "fwd_acceleration")},
          **{n: (lambda n=n: _stage(assembly, n)) for n in ("muscle_inertia_position", "muscle_inertia_velocity")}}
_STAGES = ("kinematics_position", "kinematics_velocity", "path_lengths", "solve_spd", "muscle_inertia_position",
           "muscle_inertia_velocity")
#: named sets of pieces (session 24: "wraps"; session 25: the others)
PRESETS = {
    "wraps": ("wrap_groups", "mass_point_groups"),
    "stages": _STAGES,
    "more": _STAGES + ("fwd_actuation", "assembly"),
    "coarse": ("position_in_two", "fwd_velocity", "fwd_actuation", "fwd_acceleration"),
    "coarse_position": ("position_in_two", "kinematics_velocity", "muscle_inertia_velocity", "solve_spd"),
    "coarse_velocity": ("kinematics_position", "path_lengths", "muscle_inertia_position", "fwd_velocity", "solve_spd"),
    "stages_actuation": _STAGES + ("fwd_actuation",),
    "assembled_actuation": ("inertia_with_assembly", "fwd_actuation", "solve_spd"),
    "stages_no_lengths": tuple(n for n in _STAGES if n != "path_lengths"),
    "stages_no_lengths_wraps": tuple(n for n in _STAGES if n != "path_lengths") + ("wrap_groups",),
}


def _case(name):
    """``(function, args, units per call)`` of a named case."""
    warnings.simplefilter("ignore")
    rng = np.random.default_rng(0)
    file = {"leg": "leg6dof9musc", "legp": "leg6dof9musc", "arm26": "arm26", "raj": "Rajagopal2016", "rajp": "Rajagopal2016"}[name.split("_")[0]]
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
    ap.add_argument("--pieces", default="wraps",
                    help=f"a preset ({', '.join(PRESETS)}) or a comma-separated list of pieces ({', '.join(PIECES)})")
    a = ap.parse_args(argv)
    os.environ["MUSCULAX_PIECES"] = "0"    # the library's own pieces (musculax.staging) off: this patches its own
    for name in PRESETS.get(a.pieces, a.pieces.split(",")):
        PIECES[name]()
    for name in a.cases:
        print(json.dumps(run(name, a.rounds)), flush=True)


if __name__ == "__main__":
    main()
