"""The pipeline's pieces (musculax.staging): where they are used, and that they change neither values nor
derivatives.

The oracle is the same program traced without pieces (``MUSCULAX_PIECES=0``): a piece is a one-trip loop
around the plain function, so values agree to rounding (XLA fuses differently across the loop's boundary:
1e-13 relative allows for that) and derivatives, which never enter the loop (the piece's jvp rule is the
plain function's), are the plain program's exactly."""

import dataclasses
import warnings
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import musculax as mx
from musculax import pipeline, staging

MODELS = Path(__file__).parents[2] / "shared" / "models"


@pytest.fixture(scope="module")
def leg():
    warnings.simplefilter("ignore")
    return mx.load_osim(MODELS / "leg6dof9musc.osim", warn=False, muscle_mass="physiological")


def _decide(model, monkeypatch, env="auto"):
    monkeypatch.setenv("MUSCULAX_PIECES", env)
    staging._DECIDED.clear()
    ms, z = model.muscles, jnp.zeros(model.nq)
    return staging.wanted(model, pipeline.derivative_fields, z, z, None, jnp.full(ms.n, 0.05),
                          jnp.full(ms.n_state, 0.1), jnp.zeros(model.n_actuators))


def test_pieces_only_where_the_derivative_is_too_large(leg, monkeypatch):
    if not staging._threshold():
        pytest.fail("musculax's XLA:CPU threshold is not in effect: the rule cannot be tested")
    assert _decide(leg, monkeypatch)                       # 885 kB compiled against 400 kB
    massless = mx.load_osim(MODELS / "leg6dof9musc.osim", warn=False)
    assert not _decide(massless, monkeypatch)              # 316 kB: its step is one function already
    arm26 = mx.load_osim(MODELS / "arm26.osim", warn=False)
    assert not _decide(arm26, monkeypatch)                 # exact wrapping: never
    assert not _decide(leg, monkeypatch, "0")
    assert _decide(massless, monkeypatch, "1")


def _run(model, s0, monkeypatch, env):
    """With pieces per ``env``: a few RK4 steps; the state derivative's squared sum, its gradient (reverse
    mode) and a directional derivative (forward mode) in the state; the derivative over two states (vmap)."""
    monkeypatch.setenv("MUSCULAX_PIECES", env)
    staging._DECIDED.clear()
    jax.clear_caches()
    u = 0.05 * jnp.ones(model.n_actuators)
    q = mx.simulate(model, s0, dt=1e-3, n_steps=3, controls=u, integrator="rk4").q

    def energy(s):
        d = mx.derivative(model, s, controls=u)
        return sum(jnp.sum(x ** 2) for x in jax.tree_util.tree_leaves(d))

    g = jax.grad(energy)(s0)
    _, t = jax.jvp(energy, (s0,), (jax.tree_util.tree_map(jnp.ones_like, s0),))
    batch = jax.tree_util.tree_map(lambda x: jnp.stack([x, x + 1e-3]), s0)
    return q, g, t, jax.vmap(lambda s: mx.derivative(model, s, controls=u).qd)(batch)


def test_pieces_keep_values_and_derivatives(monkeypatch):
    # the example arm (inertial muscles on path points) with pieces forced on: small programs to compile
    arm = mx.models.arm()
    ms = arm.muscles
    s0 = mx.State(jnp.array([0.3, 0.6]), jnp.array([0.5, -0.2]), jnp.full(ms.n, 0.1), jnp.full(ms.n_state, 0.1))
    on, off = _run(arm, s0, monkeypatch, "1"), _run(arm, s0, monkeypatch, "0")
    for a, b in ((on[0], off[0]), (on[3], off[3])):
        np.testing.assert_allclose(a, b, rtol=1e-13, atol=1e-13 * float(jnp.max(jnp.abs(b))))
    for a, b in zip(jax.tree_util.tree_leaves(on[1]), jax.tree_util.tree_leaves(off[1])):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(on[2], off[2], rtol=1e-12)


def test_jaxpr_bytes_counts_reads_and_writes():
    # y = 2x + 1 on 1000 doubles: a multiply (reads 8000 + 8, writes 8000), an add (the same)
    j = jax.make_jaxpr(lambda x: 2.0 * x + 1.0)(jnp.ones(1000)).jaxpr
    assert staging.jaxpr_bytes(j) == 2 * (8000 + 8 + 8000)
    # an inner jit counts its body in place of the call
    inner = jax.make_jaxpr(lambda x: jax.jit(lambda y: 2.0 * y + 1.0)(x))(jnp.ones(1000)).jaxpr
    assert staging.jaxpr_bytes(inner) == 2 * (8000 + 8 + 8000)


def test_pieces_keep_derivatives_in_model_parameters(monkeypatch):
    # mass-point masses and body masses as traced parameters (inside each piece they are operands), pieces
    # forced on against off: the same gradient of the state derivative
    arm = mx.models.arm()
    ms = arm.muscles
    s0 = mx.State(jnp.array([0.3, 0.6]), jnp.array([0.5, -0.2]), jnp.full(ms.n, 0.1), jnp.full(ms.n_state, 0.1))
    u = 0.05 * jnp.ones(arm.n_actuators)

    def grads(env):
        monkeypatch.setenv("MUSCULAX_PIECES", env)
        staging._DECIDED.clear()
        jax.clear_caches()

        def f(mp_mass, body_mass):
            m = dataclasses.replace(arm, mp_mass=mp_mass, body_mass=body_mass)
            return jnp.sum(mx.derivative(m, s0, controls=u).qd ** 2)

        return jax.grad(f, argnums=(0, 1))(arm.mp_mass, arm.body_mass)

    on, off = grads("1"), grads("0")
    assert float(jnp.max(jnp.abs(off[0]))) > 0.0      # the mass points' masses do enter q̈
    for a, b in zip(on, off):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-14)
