"""The example arm's Hill-type muscles (models.arm.HILL): a Thelen2003 set whose equilibrium exists
everywhere in the arm's range of motion, with tendon slack lengths fitted to the arm's geometry."""

import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import musculax as mx
from musculax.models.arm import HILL, MID_POSE, MUSCLE_CLASS, MUSCLES, TRICEPS, hill_muscles


@pytest.fixture(scope="module")
def arm():
    # exact wrap mode: the true path of the wrapping triceps (the learned one approximates it)
    return mx.models.arm(inertial=False, triceps=True, wrap_mode="exact")


def test_hill_parameters_are_the_published_ones_and_fit_the_geometry(arm):
    muscles = hill_muscles(triceps=True)
    assert tuple(m.name for m in muscles) == arm.muscle_names
    np.testing.assert_array_equal(np.asarray(arm.tendon_slack_length), [m.tendon_slack_length for m in muscles])
    np.testing.assert_array_equal(np.asarray(arm.pennation_angle), [m.pennation_angle for m in muscles])
    for m in muscles:
        assert m.params["type"] == MUSCLE_CLASS
        F, L = (MUSCLES[m.name][4:] if m.name in MUSCLES else
                (TRICEPS["max_isometric_force"], TRICEPS["optimal_fiber_length"]))
        assert (m.max_isometric_force, m.optimal_fiber_length) == (F, L)
    # arm26's (Holzbaur 2005) pennation angles, DELT1's 22°
    assert HILL["triceps_long"][1] == pytest.approx(0.20943951, abs=1e-8)
    assert HILL["triceps_lateral"][1] == pytest.approx(0.15707963, abs=1e-8)
    assert HILL["deltoid_anterior"][1] == pytest.approx(np.radians(22.0), abs=1e-15)
    # tendon slack + optimal fibre length along the tendon = path length in the mid pose, to the 0.1 mm rounding
    L = np.asarray(mx.muscle_lengths(arm, jnp.asarray(MID_POSE)))
    fit = np.array([HILL[n][0] + m.optimal_fiber_length * np.cos(HILL[n][1]) for n, m in zip(arm.muscle_names, muscles)])
    assert np.max(np.abs(fit - L)) <= 0.5e-4


def test_equilibrium_exists_across_the_range_of_motion(arm):
    mset = mx.muscles.muscle_set(hill_muscles(triceps=True))
    assert mset.kinds == (MUSCLE_CLASS,) * arm.n_muscles and mset.n_state == arm.n_muscles
    rng = np.random.default_rng(0)
    lo, hi = np.asarray(arm.q_lower), np.asarray(arm.q_upper)
    corners = np.array([[a, b] for a in (lo[0], hi[0]) for b in (lo[1], hi[1])])
    q = np.concatenate([corners, np.linspace(lo, hi, 9), lo + (hi - lo) * rng.random((40, 2))])
    qd = rng.uniform(-3.0, 3.0, q.shape)  # rad/s: fast reaching speeds
    L, r = (np.asarray(v) for v in mx.lengths_and_moment_arms(arm, jnp.asarray(q)))
    Ld = -np.einsum("nmq,nq->nm", r, qd)  # L̇ = J_Lq q̇, moment arms r = −J_Lq
    lopt = np.asarray(arm.optimal_fiber_length)
    force = jax.jit(lambda a, s, L, Ld: mx.muscles.actuation(mset, a, s, L, Ld)[0].tendon_force)
    for n in range(len(q)):
        for a in (0.01, 0.3, 1.0):
            act = np.full(arm.n_muscles, a)
            with warnings.catch_warnings():
                warnings.simplefilter("error", mx.muscles.MuscleWarning)  # a fibre at its minimum length fails too
                s = np.asarray(mx.muscles.equilibrate(mset, act, L[n], Ld[n]))
            assert np.all(np.isfinite(s)) and np.all(s > 0.3 * lopt) and np.all(s < 2.0 * lopt), (q[n], a, s / lopt)
            T = np.asarray(force(jnp.asarray(act), jnp.asarray(s), jnp.asarray(L[n]), jnp.asarray(Ld[n])))
            assert np.all(np.isfinite(T)) and np.all(T >= 0), (q[n], a, T)
