"""Muscle mass in muscle-driven forward simulation, and the generalized force that explains it (issue 11).

Tug_of_War_Millard (a 20 kg block on a slider between two Millard muscles, each a straight line
from ground to the block) under 3 Hz sine excitations (tests/test_forward_opensim.py's pattern,
piecewise linear with knots every 10 ms; muscles equilibrated at rest; RK4, dt = 1e-4 s, 0.5 s),
massless and with physiological muscle mass (``mass_policy="conserve"``: the muscles' 2 × 0.1737 kg
come out of the block).

The oracle is the geometry, not the library: a mass point at fraction α_k = (k + ½)/K of a straight
path from a fixed origin to a point of the block moves with velocity α_k ż, so with muscle masses
m_j = ρ F_max L_opt / σ (read from OpenSim) the block's effective inertia changes by

    ΔM = Σ_j m_j (⟨α²⟩ − 1),   ⟨α²⟩ = (1/K) Σ_k α_k² = 1/3 − 1/(12 K²)      (kg)

and nothing else changes (J̇ = 0; the slider is horizontal, so no gravity). The massless model
driven by the same controls plus the prescribed force τ(t) = −ΔM q̈_phys(t) (q̈_phys: the
physiological model's forward dynamics along its own run) must then follow the physiological
run. Measured here (2026-12-15): the runs part by 2.5e-5 m (the block travels 1.6e-2 m); the
massless run plus τ(t) follows the physiological one to 7e-15 m, fibres to 7e-15 m; RK4's own
error at this dt (step doubling) is 8e-11 m. docs/EXPERIMENTS.md does the same on leg6dof9musc
and arm26 with the library's M and f (experiments/muscle_mass_forward.py).
"""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import opensim as osim
import pytest

import musculax as mx
from musculax.integrators.controls import Controls, cubic_in_time

PATH = Path(__file__).resolve().parents[1] / ".." / "shared" / "models" / "Tug_of_War_Millard.osim"
DT, T, KNOT_DT = 1e-4, 0.5, 0.01
RHO, SIGMA = 1059.7, 0.61e6  # kg/m³, Pa: METHOD §4's density and the loader's specific tension


def sine_controls(n):
    """3 Hz sines between 0.2 and 0.8, phases spread over the ``n`` muscles, knots every 10 ms."""
    t = np.linspace(0.0, T, int(round(T / KNOT_DT)) + 1)
    u = 0.5 + 0.3 * np.sin(2 * np.pi * 3.0 * t[:, None] + np.linspace(0.0, np.pi, n)[None, :])
    return Controls(jnp.asarray(u), jnp.asarray(t), kind="table")


def analytic_delta_inertia(K):
    """ΔM (kg) of the block (module docstring), the muscle masses (kg) and the block's mass (kg),
    all from OpenSim's model."""
    m = osim.Model(str(PATH))
    ms = m.getMuscles()
    masses = [RHO * ms.get(i).getMaxIsometricForce() / SIGMA * ms.get(i).getOptimalFiberLength()
              for i in range(ms.getSize())]
    alpha = (np.arange(K) + 0.5) / K
    return float(sum(masses) * (np.mean(alpha ** 2) - 1.0)), masses, m.getBodySet().get("block").getMass()


@pytest.fixture(scope="module")
def runs():
    m0 = mx.load_osim(PATH, warn=False)
    mp = mx.load_osim(PATH, warn=False, muscle_mass="physiological")
    K = np.asarray(mp.mp_mass).shape[1]
    dM, masses, block = analytic_delta_inertia(K)
    ctl = sine_controls(m0.n_actuators)
    n = int(round(T / DT))
    s0 = mx.initial_state(m0)
    trp = mx.simulate(mp, s0, dt=DT, n_steps=n, controls=ctl)
    tr0 = mx.simulate(m0, s0, dt=DT, n_steps=n, controls=ctl)
    u = jax.vmap(lambda t: ctl.at(0, t, None))(trp.t)

    def terms(q, qd, a, fl, uu):
        d = mx.forward(mp, q, qd, None, activation=a, fiber=fl, controls=uu)
        return d.qdd, d.M, d.bias

    qdd, M, f = jax.jit(jax.vmap(terms))(trp.q, trp.qd, trp.activation, trp.fiber, u)
    tau = cubic_in_time(-dM * np.asarray(qdd), DT)
    trr = mx.simulate(m0, s0, tau, dt=DT, n_steps=n, controls=ctl)
    # RK4's error at DT by step doubling (Richardson, |q_DT − q_2DT| / 15); the same n_steps (so the same
    # compiled program) at 2 DT covers 2 T, of which the first half is compared (controls hold beyond T)
    double = mx.simulate(mp, s0, dt=2 * DT, n_steps=n, controls=ctl)
    rk4 = float(np.abs(np.asarray(trp.q)[::2] - np.asarray(double.q)[:n // 2 + 1]).max() / 15)
    return dict(m0=m0, mp=mp, dM=dM, masses=masses, block=block, trp=trp, tr0=tr0, trr=trr, rk4=rk4,
                M=np.asarray(M), f=np.asarray(f))


def test_library_inertia_is_the_analytic_one(runs):
    """The loader's masses, and the physiological model's mass matrix and bias along the run, are
    the module docstring's. The massless model's are M_0 = the block's 20 kg and f_0 = 0 (a
    horizontal slider without springs or damping), so these are M_phys − M_0 and f_phys − f_0."""
    m0, mp, dM, block = runs["m0"], runs["mp"], runs["dM"], runs["block"]
    np.testing.assert_allclose(np.asarray(mp.mp_mass).sum(1), runs["masses"], rtol=1e-12)
    # conserve: the block gives the muscles' mass, the total is unchanged
    np.testing.assert_allclose(np.asarray(m0.body_mass)[1:], [block], rtol=1e-15)
    np.testing.assert_allclose(np.asarray(mp.body_mass)[1:], [block - sum(runs["masses"])], rtol=1e-12)
    np.testing.assert_allclose(runs["M"][:, 0, 0], block + dM, rtol=1e-12)
    # no velocity or gravity terms: rounding of forces ~ 200 N · 1e-16
    assert np.abs(runs["f"]).max() < 1e-12


def test_muscle_mass_changes_the_trajectory(runs):
    """(a) The runs differ, by the inertia change.

    Early on the muscles pull alike in both runs (their forces depend on q, which differs at second
    order in t), so the displacements from rest are in the inverse ratio of the inertias,
    (q_phys − q_0)/(q_massless − q_0) → M_0/(M_0 + ΔM) = 1.01173, with a relative correction O(t²)
    (measured 1.6e-5 at 2 ms; bound 1e-4). Over the run the difference is bounded below by 1e-6 m,
    10⁴ times RK4's error at this dt (the muscles' stiffness then pulls both runs towards the same
    equilibria, so it stays well below |ΔM/M| times the block's travel)."""
    trp, tr0, dM, M0 = runs["trp"], runs["tr0"], runs["dM"], runs["block"]
    qp, q0 = np.asarray(trp.q)[:, 0], np.asarray(tr0.q)[:, 0]
    k = 20  # t = 2 ms
    ratio = (qp[k] - qp[0]) / (q0[k] - q0[0])
    dq = np.abs(qp - q0).max()
    print(f"\nTug_of_War_Millard: ΔM = {dM:.6f} kg of M0 = {M0:.3f} kg; displacement ratio at 2 ms {ratio:.6f} "
          f"(expected {M0 / (M0 + dM):.6f}); max |q_phys − q_massless| {dq:.2e} m (block travel "
          f"{np.abs(qp - qp[0]).max():.2e} m); RK4 error {runs['rk4']:.1e} m")
    assert abs(ratio / (M0 / (M0 + dM)) - 1) < 1e-4
    assert dq > 1e-6 and dq > 1e4 * runs["rk4"]
    assert np.abs(np.asarray(trp.fiber) - np.asarray(tr0.fiber)).max() > 1e-6  # the muscles feel it too


def test_prescribed_inertial_force_reproduces_the_physiological_run(runs):
    """(b) Massless model + τ(t) = −ΔM q̈_phys(t) follows the physiological run.

    Both runs are RK4 with the same steps; they differ only where τ is interpolated (the half
    steps; Catmull–Rom error O(dt⁴ τ⁗)) and by rounding, so the match is far inside RK4's own error
    at this dt. Tolerances 1e-12 m on q and fibre lengths, 1e-10 m/s on q̇: > 100× the measured
    7e-15 m and 2.7e-13 m/s, and 77× below RK4's error in q, 7.7e-11 m."""
    trp, trr = runs["trp"], runs["trr"]
    eq = np.abs(np.asarray(trr.q) - np.asarray(trp.q)).max()
    ev = np.abs(np.asarray(trr.qd) - np.asarray(trp.qd)).max()
    ef = np.abs(np.asarray(trr.fiber) - np.asarray(trp.fiber)).max()
    ea = np.abs(np.asarray(trr.activation) - np.asarray(trp.activation)).max()
    print(f"\nreproduction: q {eq:.1e} m, q̇ {ev:.1e} m/s, fibre {ef:.1e} m, activation {ea:.1e}; "
          f"RK4 error of the physiological run {runs['rk4']:.1e} m")
    assert eq < 1e-12 and ef < 1e-12 and ev < 1e-10
    assert runs["rk4"] > 10 * eq


def test_cubic_in_time_interpolates_samples_and_reproduces_quadratics():
    """The prescribed-force interpolant: exact at the samples, and exact between them for data quadratic in t
    (Catmull–Rom's reproduction order; ghost rows extrapolated cubically), to rounding; bad shapes refused."""
    dt, t0 = 0.01, 0.3
    tk = t0 + dt * np.arange(8)
    quad = np.stack([2.0 - 3.0 * tk + 5.0 * tk ** 2, np.sin(tk)], 1)
    f = cubic_in_time(quad, dt, t0)
    assert np.max(np.abs(np.asarray(jax.vmap(f)(jnp.asarray(tk))) - quad)) < 1e-13
    t = np.linspace(t0, tk[-1], 57)
    got = np.asarray(jax.vmap(f)(jnp.asarray(t)))[:, 0]
    assert np.max(np.abs(got - (2.0 - 3.0 * t + 5.0 * t ** 2))) < 1e-12
    with pytest.raises(ValueError, match="samples"):
        cubic_in_time(np.zeros((3, 2)), dt)
