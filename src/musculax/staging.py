"""The pipeline's pieces as compiled functions of their own, where a whole evaluation is too large to be one.

XLA:CPU runs a program kernel by kernel (0.1-2 µs of dispatch each), except the body of a while loop whose one
iteration accesses at most ``xla_cpu_small_while_loop_byte_threshold`` bytes (400 kB, :mod:`.cache`), which it
compiles as one function. ``simulate``'s step loop holds one derivative (RK4's four stages are one scan body).
Where that derivative fits (leg6dof9musc without muscle mass: 316 kB) the step is one function; where it does not
(with physiological muscle mass: 885 kB) every kernel of the step is dispatched on its own. There the pipeline
runs its pieces (kinematics, lengths, inertial mass points, actuation, solve) each as the body of a loop of one
trip whose count XLA cannot fold, and each piece fits. leg6dof9musc's muscle-driven RK4 step with physiological
mass: 1.0-1.9x faster, one process each (``experiments/one_trip_pieces.py``, ``benchmarks/bench_pieces.py``;
docs/BENCHMARKS.md, session 25): 200-300 µs per step with pieces, where the plain program takes 260-310 µs in some
processes and 420-550 µs in others; compile +10-60 %.

Pieces are an integrator matter: the integrators' derivative asks :func:`wanted`; the public dynamics functions
and batched simulations (``simulate_batch``, inside :func:`no_pieces`) run without them (a batched forward
dynamics over 1000 states measured 0.87-0.89x with them, one jitted call 0.94-0.96x). They are off too where they
would not pay: the derivative fits anyway (pieces there cost 10-30 %), models with exact wrapping (arm26:
0.7-1.0x; their pieces are over the threshold), models whose solve is a library call (more than
:data:`..packing.ONE_TRIP_MAX_NQ` coordinates), another backend, or XLA's threshold not musculax's.
``MUSCULAX_PIECES=0`` (or ``1``) in the environment turns them off (on, where the backend allows) for comparisons.

Values and derivatives are those of the plain functions: each piece is a ``jax.custom_jvp`` whose rule is the
plain function's jvp (so forward and reverse mode never meet the loop), and closed-over tracers become operands
(``jax.closure_convert``), so derivatives with respect to them are exact. The outputs agree with the plain
program's to rounding (4e-16 relative), not bitwise: XLA fuses differently across a piece's boundary.
"""

from __future__ import annotations

import contextlib
import os
import re

import jax
import jax.extend.core
import jax.numpy as jnp
import numpy as np

from . import cache
from .packing import ONE_TRIP_MAX_NQ, _one_trip
from .wrapping.loops import batch_all

#: the decisions of :func:`wanted` by (model structure, argument pattern)
_DECIDED: dict = {}
#: set inside :func:`no_pieces` (batched programs, and the plain program :func:`wanted` weighs)
_OFF = [False]


def _trip_count(leaves):
    """A traced 1 XLA cannot fold (2 where the last float operand's first element is NaN: the piece then runs
    twice, with the same result), unbatched under ``vmap``; ``None`` without a float operand. The last operand:
    the first ones are often the model's arrays, which XLA may see as constants."""
    for x in reversed(leaves):
        if jnp.issubdtype(jnp.result_type(x), jnp.floating) and jnp.size(x):
            x0 = jax.lax.stop_gradient(jnp.ravel(x)[0])
            return 1 + (~batch_all(x0 == x0)).astype(jnp.int32)
    return None


def piece(f):
    """``f`` (a function of pytrees of arrays) whose calls run as the body of a one-trip loop, with ``f``'s
    values and derivatives."""
    def call(*args):
        fc, consts = jax.closure_convert(f, *args)
        fj = jax.jit(fc)

        @jax.custom_jvp
        def g(*ops):
            n = _trip_count(jax.tree_util.tree_leaves(ops))
            return fj(*ops) if n is None else _one_trip(fj, n, ops)

        @g.defjvp
        def _(primals, tangents):
            return jax.jvp(fc, primals, tangents)

        return g(*args, *consts)

    return call


def _threshold():
    """XLA's small-loop threshold in bytes as musculax set it (``None`` where it did not)."""
    if not cache.xla_defaults_applied or jax.default_backend() != "cpu":
        return None
    hits = re.findall(r"xla_cpu_small_while_loop_byte_threshold=(\d+)", os.environ.get("XLA_FLAGS", ""))
    return int(hits[-1]) if hits else None


#: XLA's compiled bytes are this fraction of :func:`jaxpr_bytes` or more, on the derivatives measured
#: (leg6dof9musc with physiological mass 4.2x, without 3.9x, double_pendulum 4.1x, the example arm 4.5-5.7x,
#: Tug_of_War_Millard 7.8x; session 25): pieces go where the estimate exceeds this many thresholds
JAXPR_BYTES_PER_BYTE = 4.0


def _sub_jaxprs(eqn):
    for v in eqn.params.values():
        for x in (v if isinstance(v, (list, tuple)) else (v,)):
            if isinstance(x, jax.extend.core.ClosedJaxpr):
                yield x.jaxpr
            elif isinstance(x, jax.extend.core.Jaxpr):
                yield x


def _nbytes(v):
    a = getattr(v, "aval", None)
    return int(np.prod(a.shape, dtype=np.int64)) * a.dtype.itemsize if hasattr(a, "shape") else 0


def jaxpr_bytes(jaxpr) -> int:
    """Bytes read and written by the equations of ``jaxpr`` (a ``Jaxpr``), inner jaxprs counted once each in
    place of the equation that holds them: a cheap estimate, before XLA's fusion, of what the compiled program
    accesses (:data:`JAXPR_BYTES_PER_BYTE`)."""
    total = 0
    for e in jaxpr.eqns:
        subs = list(_sub_jaxprs(e))
        if subs:
            total += sum(jaxpr_bytes(j) for j in subs)
        else:
            total += sum(_nbytes(v) for v in e.outvars) + sum(_nbytes(v) for v in e.invars)
    return total


@contextlib.contextmanager
def no_pieces():
    """Trace the pipeline without pieces inside this block."""
    old, _OFF[0] = _OFF[0], True
    try:
        yield
    finally:
        _OFF[0] = old


def _key(tree):
    leaves, treedef = jax.tree_util.tree_flatten(tree)
    return treedef, tuple((jnp.shape(x), jnp.result_type(x).str) for x in leaves)


def wanted(model, fn, *args) -> bool:
    """Whether the pipeline runs in pieces while tracing ``fn(model, *args)`` (the plain derivative), by the
    rules of the module docstring; decided once per model structure and argument pattern, for the models that
    pass the static rules by one extra trace (no compile) of the plain program: the leg6dof9musc derivative's
    takes 0.7 s."""
    if _OFF[0]:
        return False
    env = os.environ.get("MUSCULAX_PIECES", "auto").strip()
    limit = _threshold()
    if env == "0" or limit is None:
        return False
    if env == "1":
        return True
    if model.nq > ONE_TRIP_MAX_NQ or any(mode == "exact" for _, _, mode, _ in model.wrap_groups):
        return False
    key = (_key((model, args)), fn)
    hit = _DECIDED.get(key)
    if hit is None:
        with no_pieces():
            closed = jax.make_jaxpr(fn)(model, *args)
        hit = _DECIDED[key] = jaxpr_bytes(closed.jaxpr) > JAXPR_BYTES_PER_BYTE * limit
    return hit


def run(on: bool, f):
    """``f`` as a :func:`piece` where ``on``, else ``f`` itself."""
    return piece(f) if on else f


__all__ = ["piece", "wanted", "run", "no_pieces", "jaxpr_bytes"]
