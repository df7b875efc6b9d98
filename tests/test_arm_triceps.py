"""The example arm's wrapping triceps (``models.arm(triceps=True)``): wrap range, moment arm, energy."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import musculax as mx
from musculax.models.arm import TRICEPS

ELBOW = np.linspace(0.0, 2.6, 27)  # the elbow's range, 0–149°


@pytest.fixture(scope="module")
def wrapped():
    return mx.models.arm(triceps=True)  # learned mode (default for the triceps)


@pytest.fixture(scope="module")
def sweep(wrapped):
    straight = mx.models.arm(triceps=True, triceps_wrap=False)  # the same muscle without its cylinder
    q = jnp.stack([jnp.full(ELBOW.shape, 0.4), jnp.asarray(ELBOW)], 1)
    i = wrapped.muscle_names.index(TRICEPS["name"])
    L = np.asarray(mx.muscle_lengths(wrapped, q))[:, i]
    L0 = np.asarray(mx.muscle_lengths(straight, q))[:, i]
    r = np.asarray(mx.moment_arms(wrapped, q))[:, i, 1]
    return L, L0, r


def test_default_arm_has_no_wrapped_muscle():
    m = mx.models.arm()
    assert m.wrap_groups == () and TRICEPS["name"] not in m.muscle_names and m.n_muscles == 5


def test_triceps_model(wrapped):
    assert wrapped.muscle_names[-1] == TRICEPS["name"]
    assert [(k, q, md) for k, q, md, _ in wrapped.wrap_groups] == [(("cylinder",), ("all",), "learned")]
    exact = mx.models.arm(triceps=True, wrap_mode="exact")
    assert [md for _, _, md, _ in exact.wrap_groups] == ["exact"]
    # same physiological mass rule as the other muscles; total mass unchanged
    m = float(np.sum(np.asarray(wrapped.mp_mass)[-1]))
    from musculax.models.arm import physiological_mass
    assert m == pytest.approx(physiological_mass(TRICEPS["max_isometric_force"], TRICEPS["optimal_fiber_length"]), rel=1e-12)
    assert wrapped.total_mass() == pytest.approx(mx.models.arm().total_mass(), abs=1e-12)
    with pytest.raises(ValueError, match="wrap_mode"):
        mx.models.arm(triceps=True, wrap_mode="bogus")


def test_wraps_over_part_of_the_range(sweep):
    L, L0, _ = sweep
    d = L - L0
    assert np.all(d >= -1e-12)  # the wrapped path is never shorter than the straight line
    on = d > 1e-7
    # straight (equal lengths) from extension to ≈ 92.5°, wrapped from there to the range end (149°)
    assert np.all(np.abs(d[ELBOW < np.radians(88)]) < 1e-12)
    assert np.all(on[ELBOW > np.radians(96)])
    assert 0.3 < on.mean() < 0.5
    assert d.max() > 5e-3  # ≈ 6.2 mm at 149°


def _line_circle_distance(theta):
    """Distance (m) of the straight segment origin–insertion from the TRI cylinder's axis at elbow flexion
    ``theta`` (rad), in the humerus frame's sagittal plane: plain geometry, independent of the wrapping code."""
    from musculax.models.arm import DE_LEVA

    c = np.array([0.0, -DE_LEVA["upper_arm"][1]])  # the cylinder sits on the elbow axis
    o = np.asarray(TRICEPS["origin"][1][:2])
    R = np.array([[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]])
    i = c + R @ np.asarray(TRICEPS["insertion"][1][:2])  # forearm frame origin = elbow centre
    e = (i - o) / np.linalg.norm(i - o)
    t = np.clip((c - o) @ e, 0.0, np.linalg.norm(i - o))
    return float(np.linalg.norm(c - o - t * e))


def test_wrap_onset_and_side_switch_match_the_geometry(wrapped):
    """The library's wrap onset is where the straight line first touches the cylinder (r = 1.6 cm), and the
    side switch (origin, axis and insertion in line) lies beyond the 149° range end."""
    from musculax.models.arm import DE_LEVA, TRICEPS_WRAP

    grid = np.radians(np.linspace(85.0, 100.0, 301))
    geo = grid[np.argmax([_line_circle_distance(th) < TRICEPS_WRAP["radius"] for th in grid])]
    straight = mx.models.arm(triceps=True, triceps_wrap=False)
    q = jnp.stack([jnp.full(grid.shape, 0.4), jnp.asarray(grid)], 1)
    d = np.asarray(mx.muscle_lengths(wrapped, q))[:, -1] - np.asarray(mx.muscle_lengths(straight, q))[:, -1]
    lib = grid[np.argmax(d > 1e-9)]
    assert abs(np.degrees(lib - geo)) <= 0.1  # ≈ 92.5°
    o = np.asarray(TRICEPS["origin"][1][:2]) - [0.0, -DE_LEVA["upper_arm"][1]]
    i = np.asarray(TRICEPS["insertion"][1][:2])
    switch = (np.degrees(np.arctan2(o[1], o[0]) - np.arctan2(i[1], i[0])) + 180.0) % 360.0
    assert 150.0 < switch < 160.0  # ≈ 157°


def test_moment_arm_extensor_and_plausible(sweep):
    L, L0, r = sweep
    wrapped_mask = L - L0 > 1e-7
    assert np.all(r[ELBOW > 0.3] < 0)  # OpenSim sign: negative = extensor (flexion lengthens the triceps)
    mid = (ELBOW > 0.4)
    assert np.all((-r[mid] > 0.01) & (-r[mid] < 0.03))  # 1–3 cm from ≈ 23° on
    # over the cylinder the moment arm is its radius (the path leaves the surface tangentially)
    np.testing.assert_allclose(-r[wrapped_mask & (ELBOW > np.radians(96))], 0.016, atol=2e-4)


def test_learned_mode_conserves_energy(wrapped):
    """RK4, 0.4 s through the wrap onset from rest at 100° flexion with an elbow spring (so the elbow stays
    in flexion: the free arm hyperextends to where the shipped network misbehaves, see models/arm.py).

    Tolerance 1e-5 of the peak kinetic energy: RK4's truncation error at dt = 1e-3 is ~1e-9 here; the
    learned mass points are smooth but must follow the wrap's kink at its onset, which costs small
    energy steps (≈ 1e-6–1e-5 relative, as in the demo); the exact mode's steps are ~1e-3 there.
    """
    m = mx.models.arm(triceps=True, path_points=False, elbow_spring=(10.0, 1.75))
    tr = mx.simulate(m, mx.State(jnp.array([1.2, 1.75]), jnp.zeros(2)), None, dt=1e-3, n_steps=400, integrator="rk4")
    q = np.asarray(tr.q)
    assert np.all(np.isfinite(q))
    assert q[:, 1].min() < np.radians(88) and q[:, 1].max() > np.radians(96)  # crosses the wrap onset
    qs, qds = tr.q[::4], tr.qd[::4]  # every 4 ms: the energy steps persist, and a small batch compiles fast
    E, KE = (np.asarray(v) for v in jax.jit(jax.vmap(lambda a, b: (mx.total_energy(m, a, b),
                                                                   mx.kinetic_energy(m, a, b))))(qs, qds))
    assert np.max(np.abs(E - E[0])) / KE.max() < 1e-5
