"""Bytes a compiled one-state program accesses, by source line: what XLA:CPU's small-loop threshold weighs.

    PYTHONPATH=src .venv/bin/python benchmarks/hlo_bytes.py --model leg6dof9musc --muscle-mass physiological

XLA:CPU compiles a loop's body as one function (instead of running it kernel by kernel) when the body's
bytes accessed, by its cost analysis, are at most ``xla_cpu_small_while_loop_byte_threshold``
(:mod:`musculax.cache`: 400 kB by default, 1 MB with ``MUSCULAX_LONG_RUNS=1``). A simulation's step loop
holds one muscle-driven derivative, so whether a model's step runs as one function is decided by roughly
this program's total. Prints the cost analysis's total, then an estimate per musculax source line: each
top-level instruction's operands and result (a fusion counts the arrays it reads, so a cheap producer that
XLA copies into several consumers is counted once per consumer, as the cost analysis counts it).

``--program fd``: forward dynamics from joint torques instead (no muscle forces).
"""

from __future__ import annotations

import argparse
import collections
import re
import sys
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

_ITEMSIZE = {"f64": 8, "f32": 4, "s64": 8, "u64": 8, "s32": 4, "u32": 4, "s8": 1, "u8": 1, "pred": 1}


def _nbytes(shape_text: str) -> int:
    """Bytes of every array type in an HLO shape text (tuples: the sum)."""
    total = 0
    for dt, dims in re.findall(r"\b(f64|f32|s64|u64|s32|u32|s8|u8|pred)\[([\d,]*)\]", shape_text):
        n = 1
        for d in filter(None, dims.split(",")):
            n *= int(d)
        total += n * _ITEMSIZE[dt]
    return total


def bytes_by_source(hlo_text: str, where, depth: int = 1):
    """``({source: bytes}, {source: instruction count})`` over the entry computation's instructions."""
    entry = hlo_text[hlo_text.index("\nENTRY"):]
    size, by, count = {}, collections.Counter(), collections.Counter()
    for line in entry.splitlines()[1:]:
        m = re.match(r"\s+(?:ROOT )?%(\S+) = (.+?) ([\w\-]+)\((.*)$", line)
        if not m:
            continue
        name, shape, op, rest = m.groups()
        size[name] = _nbytes(shape)
        if op in ("parameter", "constant", "bitcast", "get-tuple-element", "tuple"):
            continue
        operands = re.findall(r"%([\w.\-]+)", rest.split("), ")[0])
        src = where(name, depth) or "?"
        by[src] += size[name] + sum(size.get(o, 0) for o in operands)
        count[src] += 1
    return by, count


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="leg6dof9musc")
    ap.add_argument("--muscle-mass", default="none")
    ap.add_argument("--program", choices=("derivative", "fd"), default="derivative")
    ap.add_argument("--depth", type=int, default=1, help="source frames per entry (1: the emitting line)")
    ap.add_argument("--top", type=int, default=25)
    a = ap.parse_args(argv)

    import jax
    import jax.numpy as jnp

    import musculax as mx
    from musculax import cache, pipeline
    from benchmarks.profile_kernels import share_table, source_of
    from benchmarks.suite import _states

    warnings.simplefilter("ignore")
    kw = {} if a.muscle_mass == "none" else {"muscle_mass": a.muscle_mass}
    model = mx.load_osim(ROOT.parent / "shared" / "models" / f"{a.model}.osim", **kw)
    q, qd = (jnp.asarray(x[0]) for x in _states(model, 1))
    if a.program == "fd":
        f, args = (lambda q, qd, t: pipeline.forward(model, q, qd, t).qdd), (q, qd, 0.1 * jnp.ones_like(q))
    else:
        na = model.muscles.n
        s0 = mx.initial_state(model, q, qd, 0.2 * jnp.ones(na))

        def f(q, qd, a_, f_, u_):
            d = pipeline.forward(model, q, qd, None, True, a_, f_, u_)
            return d.qdd, d.fiber_dot, d.activation_dot

        args = (q, qd, s0.activation, s0.fiber, jnp.full((len(model.actuator_names),), 0.2))
    compiled = jax.jit(f).lower(*args).compile()
    text = compiled.as_text()
    cost = compiled.cost_analysis()
    flags = " ".join(cache.xla_cpu_defaults())
    th = re.search(r"small_while_loop_byte_threshold=(\d+)", flags)
    by, count = bytes_by_source(text, source_of(text), a.depth)
    limit = f"{int(th.group(1)) / 1e3:.0f} kB" if th else "XLA's default (musculax's flags are off)"
    print(f"{a.model} ({a.muscle_mass}), one-state {a.program}: {cost['bytes accessed'] / 1e3:.1f} kB accessed "
          f"(cost analysis), {cost['flops'] / 1e3:.1f} kflop; small-loop threshold {limit}")
    print(share_table("kB", "instructions", {s: b / 1e3 for s, b in by.items()}, count, a.top))
    return 0


if __name__ == "__main__":
    sys.exit(main())
