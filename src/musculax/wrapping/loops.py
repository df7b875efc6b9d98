"""Loops that stop early and stay differentiable in every mode (issue 10 item 4).

OpenSim's heuristic iterations (the cylinder's tangent-point slide, the several-wrap passes) stop at a
tolerance that is not the solution of an equation, so their result is the stopped iterate and its exact
derivative is the one through the iterations taken. A ``lax.while_loop`` would stop early but cannot be
reverse-differentiated; a fixed-count ``lax.scan`` can, but under ``vmap`` (the wrapped-muscle groups are
always vmapped) a ``lax.cond`` on a per-element done flag becomes a select and every iteration runs.

:func:`until_done` is a fixed-count ``scan`` whose body is a ``lax.cond`` on :func:`batch_all` of the done
flags: under any nesting of ``vmap`` the predicate is "every element of the whole batch is done", so the
remaining iterations are skipped as a batched ``while_loop`` would skip them, while the elements already
done keep their value (a per-element select inside the running branch). Forward mode, reverse mode and
their compositions see an ordinary scan of conds (the predicate carries no derivative).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax.custom_batching import custom_vmap


@custom_vmap
def batch_all(done):
    """``done`` (bool array) itself; under ``vmap`` the all-reduction over the batch axis, unbatched.

    Nested ``vmap``s reduce over every batch axis (the rule calls :func:`batch_all` again), so a
    ``lax.cond`` on the result is a real conditional at every level. No derivative (bool).
    """
    return done


@batch_all.def_vmap
def _batch_all_rule(axis_size, in_batched, done):
    del axis_size, in_batched
    return batch_all(jnp.all(done, axis=0)), False


def until_done(step, carry, done_of, length):
    """Apply ``step`` to ``carry`` up to ``length`` times, stopping where ``done_of(carry)`` (bool ()) holds.

    Returns the carry after the steps taken (an element stops at its own done flag; the loop skips once
    every element of the batch is done). ``step`` and ``done_of`` are pure; ``length`` static. The exact
    derivative through the steps taken, in forward and reverse mode.
    """
    def body(c, _):
        done = jax.lax.stop_gradient(done_of(c))

        def run(c):
            new = step(c)
            return jax.tree_util.tree_map(lambda a, b: jnp.where(done, a, b), c, new)

        return jax.lax.cond(batch_all(done), lambda c: c, run, c), None

    return jax.lax.scan(body, _seeded(carry), None, length=length)[0]


def _seeded(carry):
    """``carry`` with every leaf made to depend on all of them (``+ 0·s``, s from the finite float leaves).

    Values are unchanged. Why: ``scan``'s jvp and batching rules find which carries have tangents or a
    batch axis by a fixed-point iteration, each round transforming the body again (and, nested, its inner
    loops' bodies: rounds multiply with the depth). A carry that starts as a constant (zeros, counters,
    flags) and picks up a tangent or a batch axis in the body costs a round; seeded, every leaf has them
    from the start and each rule converges in one round (measured: tracing a two-wrap muscle's J_Lq
    fell from 46 s to a few seconds).
    """
    leaves, tree = jax.tree_util.tree_flatten(carry)
    fl = [x for x in leaves if jnp.issubdtype(jnp.result_type(x), jnp.floating)]
    if not fl:
        return carry
    s = 0.0 * sum(jnp.sum(jnp.where(jnp.isfinite(x), x, 0.0)) for x in fl)

    def seed(x):
        dt = jnp.result_type(x)
        if jnp.issubdtype(dt, jnp.floating):
            return x + s.astype(dt)
        if dt == jnp.bool_:
            return x | (s != 0.0)
        return x + (s != 0.0).astype(dt)

    return jax.tree_util.tree_unflatten(tree, [seed(x) for x in leaves])
