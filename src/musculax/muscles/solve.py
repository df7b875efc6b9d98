"""Bracketed scalar root finding with exact implicit derivatives.

The muscle models' bracketed solves (the damped Millard fibre velocity and
every equilibrium fibre state; the Bézier parameter has its own lighter
solve, :func:`~.bezier.solve_u`) go through :func:`root`: a safeguarded
Newton iteration (Newton's step
while it stays inside the current bracket and shrinks fast enough, a
bisection step otherwise, Numerical Recipes' *rtsafe*) run for a fixed
number of iterations so that it vectorises with ``vmap`` and compiles to one
loop. The bracket always shrinks, so the iteration converges for every
input with a sign change; Newton makes it quadratic near the root.

The solution carries an exact derivative through a ``custom_jvp``: with
``f(x*, θ) = 0``, ``dx* = −(∂f/∂θ · dθ) / (∂f/∂x)`` (implicit function
theorem). The rule is itself differentiable, so higher derivatives are
exact as well. ``f`` must receive every traced quantity through ``args``
(never through a closure), otherwise those dependencies would be missed.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

_TINY = 1e-12


def _dfdx(f, x, args):
    return jax.jvp(lambda z: f(z, args), (x,), (jnp.ones_like(x),))


def _iterate(f, lo, hi, x0, args, iters):
    flo = f(lo, args)
    fhi = f(hi, args)
    # orient the bracket: s·f(a) ≤ 0 ≤ s·f(b)
    s = jnp.where(fhi >= flo, 1.0, -1.0)
    x = jnp.clip(x0, jnp.minimum(lo, hi), jnp.maximum(lo, hi))
    width = jnp.abs(hi - lo)

    def body(_, c):
        x, a, b, step_old, done = c
        fx, dfx = _dfdx(f, x, args)
        left = s * fx <= 0
        a = jnp.where(left, x, a)
        b = jnp.where(left, b, x)
        newton = x - fx / jnp.where(dfx == 0, 1.0, dfx)
        lo_, hi_ = jnp.minimum(a, b), jnp.maximum(a, b)
        finite = (dfx != 0) & jnp.isfinite(newton)
        inside = finite & (newton > lo_) & (newton < hi_)
        # Newton while its steps shrink fast enough, bisection otherwise. A step below 1e-12 of
        # the scale means converged to rounding (the error after it is ~its square): take it and
        # freeze, since bisecting on rounding noise would jump back across a bracket end that
        # Newton, approaching from one side, never moved.
        tiny = finite & (jnp.abs(newton - x) <= _TINY * jnp.maximum(jnp.abs(x), width))
        ok = (inside & (2.0 * jnp.abs(newton - x) <= jnp.abs(step_old))) | tiny
        x_new = jnp.where(ok, newton, 0.5 * (a + b))
        x_new = jnp.where(done | (fx == 0), x, x_new)
        return x_new, a, b, jnp.abs(x_new - x), done | tiny | (fx == 0)

    init = (x, lo, hi, jnp.abs(hi - lo) * 2.0, jnp.zeros((), bool))
    x = jax.lax.fori_loop(0, iters, body, init)[0]
    return x


@functools.partial(jax.custom_jvp, nondiff_argnums=(0, 5))
def _root(f, lo, hi, x0, args, iters):
    return _iterate(f, lo, hi, x0, args, iters)


@_root.defjvp
def _root_jvp(f, iters, primals, tangents):
    lo, hi, x0, args = primals
    dargs = tangents[3]
    x = _root(f, lo, hi, x0, args, iters)
    _, fx = _dfdx(f, x, args)
    _, fa = jax.jvp(lambda a: f(x, a), (args,), (dargs,))
    return x, -fa / fx


def root(f, lo, hi, args, *, x0=None, iters=40):
    """A root of ``f(x, args)`` in the bracket ``[lo, hi]`` (scalars; vmap for arrays).

    ``f(lo)`` and ``f(hi)`` should have opposite signs (check with
    :func:`has_sign_change`); without one the iteration ends at a bracket
    end. ``x0`` is the starting guess (default the midpoint). ``iters``
    fixes the number of safeguarded Newton iterations: each at least halves
    the bracket unless Newton's step is taken, so 60 reach double precision
    from any bracket; fewer suffice from a good guess. The derivative with
    respect to ``args`` is exact (implicit function theorem); ``lo``, ``hi``
    and ``x0`` carry no derivative.
    """
    lo = jax.lax.stop_gradient(lo)
    hi = jax.lax.stop_gradient(hi)
    x0 = 0.5 * (lo + hi) if x0 is None else jax.lax.stop_gradient(x0)
    return _root(f, lo, hi, x0, args, iters)


def has_sign_change(f, lo, hi, args):
    """True where ``f(lo, args)`` and ``f(hi, args)`` bracket a root (a zero at an end counts)."""
    return f(lo, args) * f(hi, args) <= 0
