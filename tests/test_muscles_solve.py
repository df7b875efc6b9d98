"""The bracketed root solver behind every muscle equilibrium: convergence and implicit derivatives."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

import musculax  # noqa: F401
from musculax.muscles.solve import root


def _cubic(x, c):
    return x ** 3 + c[0] * x - c[1]


def _step(x, c):  # nearly flat far from its root: Newton overshoots, bisection must rescue it
    return jnp.tanh(c[0] * (x - c[1]))


def _wiggly(x, c):  # not monotone: several roots, any one in the bracket will do
    return x - c[1] + 0.9 * jnp.sin(c[0] * x)


def test_root_converges_for_every_bracketed_input():
    rng = np.random.default_rng(0)
    n = 2000
    c = jnp.asarray(np.stack([rng.uniform(0.5, 40.0, n), rng.uniform(-2.0, 2.0, n)], 1))
    lo, hi = jnp.full(n, -3.0), jnp.full(n, 3.0)
    x0 = jnp.asarray(rng.uniform(-3, 3, n))  # arbitrary (bad) first guesses
    for f in (_cubic, _step, _wiggly):
        x = jax.jit(jax.vmap(lambda lo, hi, c, x0: root(f, lo, hi, c, x0=x0, iters=60)))(lo, hi, c, x0)
        r = jax.vmap(f)(x, c)
        assert np.all((np.asarray(x) >= -3) & (np.asarray(x) <= 3))
        assert float(jnp.max(jnp.abs(r))) < 1e-12, f.__name__


def test_root_derivative_is_the_implicit_one():
    c = jnp.asarray([2.0, 0.7])
    x = root(_cubic, -3.0, 3.0, c)
    g = jax.grad(lambda c: root(_cubic, -3.0, 3.0, c))(c)
    fx = 3 * x ** 2 + c[0]
    np.testing.assert_allclose(np.asarray(g), [-float(x) / float(fx), 1.0 / float(fx)], rtol=1e-13)
    # second derivative: d²x/dc1² from differentiating x³ + c0 x = c1 twice
    h = jax.grad(jax.grad(lambda c1: root(_cubic, -3.0, 3.0, jnp.stack([c[0], c1]))))(c[1])
    np.testing.assert_allclose(float(h), float(-6 * x / fx ** 3), rtol=1e-12)
