"""The actuation stage and muscle-driven simulation (issue 11 §1, §3; METHOD §6).

A hand-built two-link arm with Hill-type muscles of three kinds (a straight Thelen muscle, a
Thelen muscle over a path point, a rigid-tendon Millard muscle) and a coordinate actuator, small
enough to compile in seconds. The OpenSim comparisons are in tests/test_forward_opensim.py.
"""

from __future__ import annotations

import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import musculax as mx
from musculax.io.osim import MUSCLE_DENSITY, SPECIFIC_TENSION
from musculax.io.storage import Storage, write_storage

THELEN = {"type": "Thelen2003Muscle"}
MILLARD_RIGID = {"type": "Millard2012EquilibriumMuscle", "ignore_tendon_compliance": True}


def arm(mass=0.0, inertial=None):
    """``mass``: kg per muscle, or "physiological" (ρ F_max L_opt / σ, the loader's constants)."""
    b = mx.ModelBuilder(gravity=(0.0, -9.81, 0.0))
    b.add_body(mx.Body("upper", 2.0, (0.0, -0.15, 0.0), (0.02, 0.004, 0.02, 0, 0, 0)))
    b.add_body(mx.Body("fore", 1.2, (0.0, -0.12, 0.0), (0.01, 0.002, 0.01, 0, 0, 0)))
    b.add_joint(mx.Joint("shoulder", "revolute", "ground", "upper", coordinates=[mx.Coordinate("sh", 0.3)]))
    b.add_joint(mx.Joint("elbow", "revolute", "upper", "fore", parent_frame=mx.Frame((0.0, -0.3, 0.0)),
                         coordinates=[mx.Coordinate("el", 0.9)]))
    def kw(F, L):
        m = MUSCLE_DENSITY * F * L / SPECIFIC_TENSION if mass == "physiological" else mass
        return dict(mass=m, inertial=inertial, max_isometric_force=F, optimal_fiber_length=L)

    b.add_muscle(mx.Muscle("flexor", [("upper", (0.02, -0.05, 0.0)), ("fore", (0.02, -0.06, 0.0))],
                           tendon_slack_length=0.12, params=THELEN, **kw(400.0, 0.12)))
    b.add_muscle(mx.Muscle("extensor", [("ground", (-0.03, 0.0, 0.0)), ("upper", (-0.03, -0.3, 0.0)),
                                        ("fore", (-0.02, 0.03, 0.0))],
                           tendon_slack_length=0.2, pennation_angle=0.1, params=THELEN, **kw(500.0, 0.15)))
    b.add_muscle(mx.Muscle("deltoid", [("ground", (0.04, 0.02, 0.0)), ("upper", (0.03, -0.1, 0.0))],
                           tendon_slack_length=0.04, params=MILLARD_RIGID, **kw(300.0, 0.08)))
    b.add_muscle(mx.Muscle("passive", [("ground", (0.0, 0.05, 0.0)), ("fore", (0.0, 0.0, 0.0))]))  # no force model
    b.add_coordinate_actuator(mx.CoordinateActuator("elbow_motor", "el", optimal_force=5.0))
    b.actuator_order = ["flexor", "elbow_motor", "extensor", "deltoid"]
    return b.build()


@pytest.fixture(scope="module")
def model():
    return arm()


def test_model_carries_its_actuators(model):
    assert model.actuator_names == ("flexor", "elbow_motor", "extensor", "deltoid")
    assert model.actuated_muscles == (0, 1, 2)  # "passive" has no force model
    assert model.muscles.names == ("flexor", "extensor", "deltoid")
    assert model.muscle_controls == (0, 2, 3) and model.coordinate_actuator_controls == (1,)
    assert model.muscles.n_state == 2  # the rigid-tendon Millard muscle has no fibre state
    arm = mx.models.arm()   # the example arm's muscles carry Thelen2003 parameters (models/arm.py HILL)
    assert arm.muscles.names == arm.muscle_names and arm.actuator_names == arm.muscle_names
    with pytest.raises(mx.ModelError, match="coordinate actuator 'bad'.*'nope'"):
        b = mx.ModelBuilder()
        b.add_body(mx.Body("a", 1.0, (0, 0, 0), (1, 1, 1, 0, 0, 0)))
        b.add_joint(mx.Joint("j", "revolute", "ground", "a", coordinates=["x"]))
        b.add_coordinate_actuator(mx.CoordinateActuator("bad", "nope"))
        b.build()


FORWARD = jax.jit(mx.forward)  # one compile per input structure, shared by the tests
N, DT = 40, 5e-4  # one step count and step everywhere: runs with the same control kind share one compile


def _state(model):
    s = mx.initial_state(model, q=jnp.array([0.4, 1.1]), qd=jnp.array([0.7, -1.3]), activation=jnp.array([0.6, 0.3, 0.8]))
    return s


def test_generalized_force_is_minus_JLq_transpose_T(model):
    """τ = −J_Lqᵀ T against an independent oracle: the gradient of −Σ T_i L_i(q) at fixed T."""
    s = _state(model)
    u = jnp.array([0.9, 0.4, 0.1, 0.7])
    d = FORWARD(model, s.q, s.qd, activation=s.activation, fiber=s.fiber, controls=u)
    T = d.tendon_force
    assert T.shape == (3,) and bool(jnp.all(T > 0))
    idx = np.array(model.actuated_muscles)
    grad = jax.grad(lambda q: -jnp.sum(T * mx.muscle_lengths(model, q)[idx]))(s.q)
    motor = jnp.array([0.0, 5.0 * 0.4])
    np.testing.assert_allclose(d.actuation, grad + motor, rtol=1e-12, atol=1e-12 * float(jnp.abs(grad).max()))
    # and it enters q̈: M q̈ = f + τ_act
    np.testing.assert_allclose(d.M @ d.qdd, d.bias + d.actuation, rtol=1e-10, atol=1e-10)
    # the state derivatives are the force models' and the activation dynamics'
    exc = u[np.array(model.muscle_controls)]
    np.testing.assert_array_equal(d.excitation, exc)
    np.testing.assert_allclose(d.activation_dot, mx.muscles.activation_derivative(model.muscles, s.activation, exc),
                               rtol=1e-14)
    assert d.fiber_dot.shape == (2,)


def test_no_muscle_state_no_muscle_force(model):
    """activation=None: the muscles exert no force, the program is the skeleton's (as before)."""
    s = _state(model)
    d = FORWARD(model, s.q, s.qd)
    assert d.tendon_force is None
    np.testing.assert_array_equal(d.actuation, jnp.zeros(2))
    der = mx.derivative(model, mx.State(s.q, s.qd))
    assert der.activation is None and der.fiber is None


def test_initial_state_equilibrates_fibres(model):
    s = mx.initial_state(model)
    np.testing.assert_array_equal(s.q, model.q_default)
    np.testing.assert_array_equal(s.activation, mx.muscles.default_activation(model.muscles))
    L = mx.muscle_lengths(model, s.q)[np.array([0, 1])]
    a = s.activation[np.array([0, 1])]
    # at the equilibrium the fibre does not move: ṡ = 0 (static balance, zero speed)
    d = FORWARD(model, s.q, s.qd, activation=s.activation, fiber=s.fiber, controls=jnp.zeros(4))
    np.testing.assert_allclose(d.fiber_dot, 0.0, atol=1e-9)
    assert bool(jnp.all(s.fiber < L)) and bool(jnp.all(a > 0))
    with pytest.raises(mx.ModelError, match="activation must have shape"):
        mx.initial_state(model, activation=jnp.zeros(2))


def test_simulate_with_controls_array_function_and_file(model, tmp_path):
    s0 = _state(model)
    n, dt = N, DT
    u = np.array([0.9, 0.4, 0.1, 0.7])
    a = mx.simulate(model, s0, dt=dt, n_steps=n, controls=jnp.asarray(u))
    c = mx.simulate(model, s0, dt=dt, n_steps=n, controls=lambda t, s: jnp.asarray(u))
    path = tmp_path / "controls.sto"
    lab = ["time", "/forceset/deltoid", "flexor", "elbow_motor", "extensor"]  # any order, both label styles
    write_storage(path, Storage(["controls", "version=1", "inDegrees=no"], lab,
                                np.array([[0.0, u[3], u[0], u[1], u[2]], [1.0, u[3], u[0], u[1], u[2]]])))
    f = mx.simulate(model, s0, dt=dt, n_steps=n, controls=str(path))
    for tr in (c, f):
        for x, y in ((tr.q, a.q), (tr.activation, a.activation), (tr.fiber, a.fiber), (tr.tendon_force, a.tendon_force)):
            np.testing.assert_allclose(x, y, rtol=1e-13, atol=1e-13)
    assert a.q.shape == (n + 1, 2) and a.activation.shape == (n + 1, 3) and a.fiber.shape == (n + 1, 2)
    assert a.tendon_force.shape == (n + 1, 3)
    np.testing.assert_allclose(a.tendon_force[0], FORWARD(model, s0.q, s0.qd, activation=s0.activation,
                                                              fiber=s0.fiber, controls=jnp.asarray(u)).tendon_force,
                               rtol=1e-13)
    # activations rise towards the excitations (flexor, deltoid) or fall (extensor)
    assert a.activation[-1, 0] > s0.activation[0] and a.activation[-1, 1] < s0.activation[1]
    # semi-implicit Euler agrees to first order
    e = mx.simulate(model, s0, dt=dt, n_steps=n, integrator="semi_implicit_euler", controls=jnp.asarray(u))
    err = float(jnp.abs(e.q[-1] - a.q[-1]).max())
    assert 0 < err < 1e-3


def test_bad_controls(model, tmp_path):
    s0 = _state(model)
    path = tmp_path / "c.sto"
    write_storage(path, Storage(["controls"], ["time", "flexor", "biceps", "/forceset/tri"],
                                np.array([[0.0, 0.1, 0.2, 0.3], [1.0, 0.1, 0.2, 0.3]])))
    with pytest.raises(mx.ModelError, match=r"unknown actuator\(s\) biceps, /forceset/tri"):
        mx.simulate(model, s0, dt=1e-3, n_steps=2, controls=str(path))
    with pytest.raises(mx.ModelError, match=r"NaN or infinite for actuator\(s\) extensor"):
        mx.simulate(model, s0, dt=1e-3, n_steps=2, controls=jnp.array([0.1, 0.0, jnp.nan, 0.2]))
    with pytest.raises(mx.ModelError, match=r"controls must have shape \(4,\)"):
        mx.simulate(model, s0, dt=1e-3, n_steps=2, controls=jnp.zeros(3))
    with pytest.warns(mx.ControlWarning, match="clipped for flexor, deltoid$") as rec:
        a = mx.simulate(model, s0, dt=DT, n_steps=N, controls=jnp.array([1.5, -3.0, 0.2, -0.1]))
    assert len(rec) == 1  # one warning per call, naming the muscles (not the motor: its control is free)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        b = mx.simulate(model, s0, dt=DT, n_steps=N, controls=jnp.array([1.0, -3.0, 0.2, 0.0]))
    np.testing.assert_array_equal(a.q, b.q)
    with pytest.raises(mx.ModelError, match="activation"):
        mx.simulate(model, mx.State(s0.q, s0.qd, jnp.zeros(2), s0.fiber), dt=1e-3, n_steps=2)


def test_muscle_mass_changes_the_motion():
    """Inertial muscles (METHOD §4) at physiological mass change the muscle-driven motion; at zero
    mass (inertial group kept) they do not."""
    n, dt = N, DT
    u = jnp.array([0.8, 0.0, 0.1, 0.5])
    runs = {}
    for key, m in (("massless", arm()), ("zero", arm(0.0, True)), ("heavy", arm("physiological"))):
        s0 = mx.initial_state(m, activation=jnp.array([0.3, 0.1, 0.4]))
        runs[key] = mx.simulate(m, s0, dt=dt, n_steps=n, controls=u)
    np.testing.assert_allclose(runs["zero"].q, runs["massless"].q, rtol=1e-12, atol=1e-12)
    diff = float(jnp.abs(runs["heavy"].q - runs["massless"].q).max())
    moved = float(jnp.abs(runs["massless"].q[-1] - runs["massless"].q[0]).max())
    print(f"\nmoved {moved:.3g} rad, physiological - massless {diff:.3g} rad")
    assert moved > 1e-3 and diff > 1e-3 * moved, (moved, diff)
