"""Packed model arguments (musculax.packing, issue 10 item 5): same numbers, same derivatives, one
program per model structure, no stale cache."""

from __future__ import annotations

import dataclasses
import gc

import jax
import jax.numpy as jnp
import numpy as np

import musculax as mx
from musculax import packing


def _arm():
    return mx.models.arm(mass_points=3)   # few mass points: the same code, faster compiles


def test_packed_calls_equal_plain_jit_bitwise():
    model = _arm()
    bufs, layout = packing.pack(model)
    q, qd, tau = jnp.array([0.4, 0.8]), jnp.array([1.0, -2.0]), jnp.array([0.3, -0.1])
    for fn, args in [(mx.forward_dynamics, (q, qd, tau)), (mx.lengths_and_moment_arms, (q,))]:
        a, b = fn.packed(bufs, layout, *args), fn.plain(model, *args)
        for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)):
            np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    # batched states and a model traced by the caller's jit take the same numbers
    qb = jnp.stack([q, q + 0.1])
    np.testing.assert_array_equal(np.asarray(mx.forward_dynamics.packed(bufs, layout, qb, qb, qb)[1]),
                                  np.asarray(mx.forward_dynamics.plain(model, q + 0.1, q + 0.1, q + 0.1)))
    traced = jax.jit(lambda m: mx.forward_dynamics(m, q, qd, tau))(model)
    np.testing.assert_array_equal(np.asarray(traced), np.asarray(mx.forward_dynamics.plain(model, q, qd, tau)))


def test_one_state_calls_run_as_a_one_trip_loop_with_the_same_numbers_and_derivatives():
    """A public call on one concrete state runs as a loop of one trip (packing._one_trip), which XLA:CPU
    compiles as one function: the plain program's numbers to rounding (1e-13 relative: inside that
    function the small dots are inlined loops, not library calls, so sums may round differently), for
    every output of a tuple-valued function too. Traced arguments (the caller's grad) take the loop-free
    program, so reverse-mode derivatives are those of the plain function, bit for bit."""
    model = _arm()
    q, qd, tau = jnp.array([0.4, 0.8]), jnp.array([1.0, -2.0]), jnp.array([0.3, -0.1])
    for fn, args in [(mx.forward_dynamics, (q, qd, tau)), (mx.lengths_and_moment_arms, (q,)),
                     (mx.mass_matrix, (jnp.stack([q, q + 0.1]),))]:
        a, b = fn(model, *args), fn.plain(model, *args)
        for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)):
            assert x.shape == y.shape and x.dtype == y.dtype
            np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-13, atol=1e-13 * float(jnp.max(jnp.abs(y))))
    if mx.cache.xla_defaults_applied and jax.default_backend() == "cpu":
        text = mx.forward_dynamics.looped.lower(*packing.pack(model), packing._ONE, q, qd, tau).compile().as_text()
        assert " while(" in text and 'xla_cpu_small_call="true"' in text
    loss = lambda qq: jnp.sum(mx.forward_dynamics(model, qq, qd, tau) ** 2)  # noqa: E731
    plain = lambda qq: jnp.sum(mx.forward_dynamics.plain(model, qq, qd, tau) ** 2)  # noqa: E731
    np.testing.assert_array_equal(np.asarray(jax.grad(loss)(q)), np.asarray(jax.grad(plain)(q)))
    np.testing.assert_array_equal(np.asarray(jax.jacfwd(loss)(q)), np.asarray(jax.jacfwd(plain)(q)))
    # models whose programs hold library calls take the loop-free program (the bound is the unrolled solve's)
    assert packing.ONE_TRIP_MAX_NQ == mx.pipeline.SMALL_SOLVE
    # a batch above ONE_TRIP_BYTES is the loop-free program itself
    big = jnp.tile(q, (packing.ONE_TRIP_BYTES // 16 + 1, 1))
    text = mx.mass_matrix.looped.lower(*packing.pack(model), packing._ONE, big).compile().as_text()
    assert text.count(" while(") == mx.mass_matrix.packed.lower(*packing.pack(model), big).compile().as_text().count(" while(")


def test_derivatives_with_respect_to_model_arrays_are_unchanged():
    model = _arm()
    q, qd, tau = jnp.array([0.4, 0.8]), jnp.array([1.0, -2.0]), jnp.zeros(2)
    loss = lambda m: jnp.sum(mx.forward_dynamics(m, q, qd, tau) ** 2)  # noqa: E731
    g = jax.grad(loss, allow_int=True)(model)
    h = 1e-6
    bump = lambda s: dataclasses.replace(model, body_mass=model.body_mass.at[1].add(s))  # noqa: E731
    fd = (loss(bump(h)) - loss(bump(-h))) / (2 * h)
    # central difference, h = 1e-6 kg: truncation ~h² and rounding ~1e-16/h relative, so 1e-7
    assert abs(float(g.body_mass[1]) - float(fd)) <= 1e-7 * max(1.0, abs(float(fd)))


def test_one_program_per_structure_and_the_cache_follows_the_model():
    a = _arm()
    q = jnp.array([0.2, 0.5])
    mx.mass_matrix(a, q)
    n = mx.mass_matrix.looped._cache_size()
    b = a.with_muscle_mass(2.0 * np.asarray(a.muscle_mass))    # same structure, other values
    Ma, Mb = mx.mass_matrix(a, q), mx.mass_matrix(b, q)
    assert mx.mass_matrix.looped._cache_size() == n               # no new compile
    assert not np.allclose(np.asarray(Ma), np.asarray(Mb))        # and b's own numbers, not a's
    # to a few ulps: the call runs as a one-trip loop, another compiled program, and on some CPUs the two round
    # an entry of this 2x2 matrix differently (AMD EPYC, session 23: 1.4e-16; bitwise on the CPU before)
    np.testing.assert_allclose(np.asarray(Mb), np.asarray(mx.mass_matrix.plain(b, q)), rtol=1e-15, atol=0)
    key = id(b)
    assert key in packing._PACKED and packing.pack(b)[0] is packing._PACKED[key][1]
    del b
    gc.collect()
    assert key not in packing._PACKED
