"""Arithmetic of one muscle-driven evaluation, stage by stage (XLA's cost analysis).

Each row is a program that runs the pipeline up to a stage (cumulative, as ``profile_stages.py``)
on one state, the model's default state with every excitation at 0.2: floating-point operations,
transcendental functions and bytes accessed as XLA:CPU's compiled-program cost analysis counts
them (a model of the work, not a measurement: a gather counts its output, a fused kernel reads its
operands once). A stage's own work is its row minus the row above.

    .venv/bin/python benchmarks/profile_flops.py [--model leg6dof9musc] [--muscle-mass none]
"""

from __future__ import annotations

import argparse
import warnings
from pathlib import Path

MODELS = Path(__file__).resolve().parents[2] / "shared" / "models"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="leg6dof9musc")
    ap.add_argument("--muscle-mass", default="none")
    a = ap.parse_args(argv)
    import jax
    import jax.numpy as jnp

    import musculax as mx
    from musculax import pipeline as pl
    from musculax.data import make_data
    from musculax.kinematics import kinematics_position, kinematics_velocity
    from musculax.paths import path_lengths

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        m = mx.load_osim(MODELS / f"{a.model}.osim", muscle_mass=None if a.muscle_mass == "none" else a.muscle_mass)
    s = mx.initial_state(m)
    u = jnp.full((len(m.actuator_names),), 0.2)

    def data(mm, q, qd):
        return make_data(mm, q, qd, None, s.activation, s.fiber, u)

    def kin_pos(mm, q, qd):
        k = kinematics_position(mm, q)
        return k.R, k.p, k.jac

    def kin_vel(mm, q, qd):
        k = kinematics_velocity(mm, kinematics_position(mm, q), q, qd)
        return k.twist, k.bias

    def position(mm, q, qd):
        d = pl.fwd_position(mm, data(mm, q, qd), True)
        return d.M, d.length, d.length_jac

    def velocity(mm, q, qd):
        d = pl.fwd_velocity(mm, pl.fwd_position(mm, data(mm, q, qd), True))
        return d.M, d.bias, d.lengthening

    def actuation(mm, q, qd):
        d = pl.fwd_actuation(mm, pl.fwd_velocity(mm, pl.fwd_position(mm, data(mm, q, qd), True)))
        return d.M, d.bias, d.actuation, d.fiber_dot, d.activation_dot

    def derivative(mm, q, qd):
        d = pl.forward(mm, q, qd, None, activation=s.activation, fiber=s.fiber, controls=u)
        return d.qdd, d.fiber_dot, d.activation_dot

    rows = [("kinematics, position", kin_pos), ("kinematics, position and velocity", kin_vel),
            ("paths: lengths and J_Lq (after kinematics)", lambda mm, q, qd: path_lengths(mm, kinematics_position(mm, q))),
            ("position stage: M, L, J_Lq", position), ("+ velocity stage", velocity), ("+ actuation", actuation),
            ("the whole derivative", derivative)]
    print(f"{a.model}, muscle mass {a.muscle_mass}: nq {m.nq}, {m.nb} bodies, {m.n_muscles} muscles")
    print("| program (cumulative) | flops | transcendentals | bytes accessed |\n|---|---:|---:|---:|")
    for label, fn in rows:
        ca = jax.jit(fn).lower(m, s.q, s.qd).compile().cost_analysis()
        ca = ca[0] if isinstance(ca, list) else ca
        print(f"| {label} | {ca.get('flops', 0):.0f} | {ca.get('transcendentals', 0):.0f} "
              f"| {ca.get('bytes accessed', 0):.0f} |")


if __name__ == "__main__":
    main()
