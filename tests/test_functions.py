"""Scalar joint/coupler functions: values against references, derivatives against autodiff."""

import jax
import jax.numpy as jnp
import numpy as np
from scipy.interpolate import CubicSpline as SciCS

import musculax as mx
from musculax.joints.functions import build_table, evaluate, evaluate_values, flatten


def table_of(fns, n_in=1, slots=None):
    entries = []
    for k, f in enumerate(fns):
        sc, fac = flatten(f, 1 if slots is None else len(slots[k]))
        entries.append((sc, [(pp, (0 if slots is None else slots[k][s])) for pp, s in fac]))
    return build_table(entries, n_in)


def test_values_match_references():
    xs = np.linspace(-3.5, 3.5, 41)
    knots_x, knots_y = [-2.0, -0.5, 0.3, 1.0, 2.5], [0.1, -0.4, 0.2, 0.9, 0.0]
    fns = [mx.Constant(0.7), mx.Linear(2.0, -0.3), mx.Polynomial([0.5, -1.0, 0.2, 3.0]),
           mx.CubicSpline(knots_x, knots_y), mx.Multiplier(mx.Linear(1.0, 1.0), -2.5),
           mx.Product([mx.Linear(1.0, 1.0), mx.Polynomial([1.0, 0.0, 0.0])])]
    t = table_of(fns)
    vals = np.array([np.asarray(evaluate_values(t, jnp.array([x]))) for x in xs])
    cs = SciCS(knots_x, knots_y, bc_type="natural")
    spline_ref = np.where(xs < knots_x[0], knots_y[0] + cs(knots_x[0], 1) * (xs - knots_x[0]),
                          np.where(xs > knots_x[-1], knots_y[-1] + cs(knots_x[-1], 1) * (xs - knots_x[-1]), cs(xs)))
    ref = np.stack([np.full_like(xs, 0.7), 2 * xs - 0.3, np.polyval([0.5, -1.0, 0.2, 3.0], xs), spline_ref,
                    -2.5 * (xs + 1), (xs + 1) * xs**2], 1)
    np.testing.assert_allclose(vals, ref, rtol=1e-13, atol=1e-13)


def test_derivatives_match_autodiff_across_coordinates():
    # products of factors reading different inputs, and a spline
    fns = [mx.Product([mx.CubicSpline([-1, 0, 1, 2], [0, 1, 0.5, 2]), mx.Polynomial([1.0, -0.5, 0.2])]),
           mx.Multiplier(mx.CubicSpline([-2, -1, 1, 3], [1, -1, 0.3, 0.2]), 1.7),
           mx.Product([mx.Linear(0.5, 1.0), mx.Linear(-1.0, 0.3), mx.Polynomial([0.1, 0.0, 1.0])])]
    t = table_of(fns, n_in=3, slots=[(0, 1), (2,), (0, 1, 2)])
    f = lambda x: evaluate_values(t, x)  # noqa: E731
    rng = np.random.default_rng(0)
    for _ in range(20):
        x, xd, xdd = (jnp.asarray(rng.uniform(-2.5, 2.5, 3)) for _ in range(3))
        y, jac, yd, ydd = evaluate(t, x, xd, xdd)
        assert np.allclose(y, f(x), rtol=1e-14, atol=1e-14)
        np.testing.assert_allclose(jac, jax.jacfwd(f)(x), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(yd, jax.jacfwd(f)(x) @ xd, rtol=1e-12, atol=1e-12)
        # second time derivative along x(t) with ẍ = xdd: xdᵀ H xd + J xdd
        H = jax.hessian(lambda z: f(z))(x)
        np.testing.assert_allclose(ydd, jnp.einsum("oij,i,j->o", H, xd, xd) + jax.jacfwd(f)(x) @ xdd, rtol=1e-11, atol=1e-11)


def test_spline_is_twice_continuous_at_knots_and_ends():
    t = table_of([mx.CubicSpline([-1.0, 0.0, 0.7, 2.0], [0.3, -0.2, 0.8, 0.1])])
    for k in (-1.0, 0.0, 0.7, 2.0):
        lo = evaluate(t, jnp.array([k - 1e-9]), jnp.array([1.0]), jnp.array([0.0]))
        hi = evaluate(t, jnp.array([k + 1e-9]), jnp.array([1.0]), jnp.array([0.0]))
        for a, b in zip(lo, hi):
            assert np.max(np.abs(np.asarray(a) - np.asarray(b))) < 1e-7
