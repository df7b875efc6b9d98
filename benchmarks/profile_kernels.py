"""Where a compiled program's time goes, by source line: XLA:CPU kernel times from a ``jax.profiler`` trace,
each kernel charged to the musculax line that emitted it (the HLO's stack-frame tables).

    PYTHONPATH=src .venv/bin/python benchmarks/profile_kernels.py --model leg6dof9musc [--batch 1000] [--depth 1]

Profiles the muscle-driven derivative (all four pipeline stages: ``pipeline.forward`` with the muscle state,
controls 0.2), or with ``--program fd`` forward dynamics from joint torques, vmapped over ``--batch`` random states
of an OpenSim model in ``../shared/models``; or with ``--program rk4`` ``--steps`` muscle-driven RK4 steps of
``simulate`` (1 ms, from the batch's first state), per step. A one-state derivative run as its own program is not
what a simulation runs: XLA:CPU executes a program kernel by kernel but compiles a small loop's body as one
function, so the same derivative costs several times less inside ``simulate``'s loop (arm26: ~1.1 ms against
~0.23 ms per evaluation, docs/BENCHMARKS.md, session 24); profile ``rk4`` for where a simulation's time goes. Times are
exclusive (a kernel nested in a loop or call is not counted again in its parent), per call of the program,
summed over the kernels of each line; "?" collects the kernels XLA made without a source location (layout
copies, loop bookkeeping). Pin it to a core (``taskset -c 0``); the proportions are what to read, the trace
itself slows the run.
"""

from __future__ import annotations

import argparse
import collections
import glob
import re
import shutil
import sys
import tempfile
from pathlib import Path

import jax
import jax.numpy as jnp

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def source_of(hlo_text: str):
    """``name -> "file:line(function) < caller …"`` for the ops of a compiled module's text."""
    sec, cur = {}, None
    for line in hlo_text.splitlines():
        s = line.strip()
        if s in ("FileNames", "FunctionNames", "FileLocations", "StackFrames"):
            cur, sec[s] = s, {}
        elif cur and s[:1].isdigit():
            k, v = s.split(" ", 1)
            sec[cur][int(k)] = v
        elif cur and s.startswith("HloModule"):
            cur = None
    ops = set(re.findall(r"^\s*(?:ROOT )?%?([\w.\-]+) = ", hlo_text, re.M))   # the module's op names
    if "StackFrames" not in sec:
        return lambda name, depth=1: "?" if name in ops else None
    files = {k: v.strip('"').split("/musculax/", 1)[-1] for k, v in sec["FileNames"].items()}
    funcs = {k: v.strip('"') for k, v in sec["FunctionNames"].items()}
    locs, frames = {}, {}
    for k, v in sec["FileLocations"].items():
        d = dict(re.findall(r"(\w+)=(\d+)", v))
        locs[k] = f"{files[int(d['file_name_id'])]}:{d['line']}({funcs[int(d['function_name_id'])]})"
    for k, v in sec["StackFrames"].items():
        d = dict(re.findall(r"(\w+)=(\d+)", v))
        frames[k] = (int(d["file_location_id"]), int(d["parent_frame_id"]))
    op_frame = dict(re.findall(r"%([\w.\-]+) = .*?stack_frame_id=(\d+)", hlo_text))

    def where(name, depth=1):
        """The source of HLO op ``name``; ``None`` for a name that is not one of the module's ops."""
        if name not in ops:
            return None
        fid = int(op_frame.get(name, -1))
        out = []
        while fid in frames and len(out) < 40:
            loc, parent = frames[fid]
            out.append(locs[loc])
            if parent in (fid, 0):
                break
            fid = parent
        out = [o for o in out if "benchmarks/" not in o and "<string>" not in o]
        return " < ".join(out[:depth]) if out else "?"

    return where


def kernel_times(f, args, reps=3, depth=1):
    """``({source: exclusive ns per call}, {source: op names}, total ns per call)`` of the jitted ``f(*args)``."""
    where = source_of(f.lower(*args).compile().as_text())
    jax.block_until_ready(f(*args))
    d = tempfile.mkdtemp(prefix="musculax-trace-")
    try:
        with jax.profiler.trace(d):
            for _ in range(reps):
                jax.block_until_ready(f(*args))
        from jax._src.profiler import ProfileData
        data = ProfileData.from_file(glob.glob(f"{d}/**/*.xplane.pb", recursive=True)[0])
        tot, names, total = collections.Counter(), collections.defaultdict(set), 0
        for plane in data.planes:
            # every thread: with synchronous CPU dispatch (musculax's default) the kernels run on the calling
            # thread, under the runtime's own events (not counted: only names of the module's ops are)
            for line in plane.lines:
                evs = sorted(((e.start_ns, e.duration_ns, e.name) for e in line.events), key=lambda e: (e[0], -e[1]))
                excl, stack = [du for _, du, _ in evs], []
                for k, (s, du, _) in enumerate(evs):
                    while stack and stack[-1][0] <= s:
                        stack.pop()
                    if stack:
                        excl[stack[-1][1]] -= du
                    stack.append((s + du, k))
                for k, (_, _, nm) in enumerate(evs):
                    src = where(nm, depth)
                    if src is None:
                        continue
                    tot[src] += excl[k] / reps
                    names[src].add(nm)
                    total += excl[k] / reps
        return tot, names, total
    finally:
        shutil.rmtree(d, ignore_errors=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="leg6dof9musc")
    ap.add_argument("--muscle-mass", default="none")
    ap.add_argument("--batch", type=int, default=1000)
    ap.add_argument("--depth", type=int, default=1, help="source frames per entry (1: the emitting line)")
    ap.add_argument("--top", type=int, default=30)
    ap.add_argument("--program", choices=("derivative", "fd", "rk4"), default="derivative",
                    help="derivative: the muscle-driven state derivative; fd: forward dynamics q̈(q, q̇, τ) "
                         "without muscle forces (the performance suite's vmap case); rk4: simulate's muscle-driven "
                         "RK4 loop, per step")
    ap.add_argument("--steps", type=int, default=50, help="RK4 steps of --program rk4")
    a = ap.parse_args(argv)
    import warnings

    import musculax as mx
    from musculax import pipeline
    from benchmarks.suite import _states
    from benchmarks.timing import timed_call

    warnings.simplefilter("ignore")
    kw = {} if a.muscle_mass == "none" else {"muscle_mass": a.muscle_mass}
    model = mx.load_osim(ROOT.parent / "shared" / "models" / f"{a.model}.osim", **kw)
    B, na = a.batch, model.muscles.n
    q, qd = map(jnp.asarray, _states(model, B))
    s0 = mx.initial_state(model, q[0], qd[0], 0.2 * jnp.ones(na))
    act = jnp.full((B, na), 0.2)
    fib = jnp.broadcast_to(s0.fiber, (B,) + s0.fiber.shape)
    u = jnp.full((B, len(model.actuator_names)), 0.2)

    def derivative(q, qd, a_, f_, u_):
        d = pipeline.forward(model, q, qd, None, True, a_, f_, u_)
        return d.qdd, d.fiber_dot, d.activation_dot

    if a.program == "fd":
        what = "forward dynamics"
        f = jax.jit(jax.vmap(lambda q, qd, t: pipeline.forward(model, q, qd, t).qdd))
        args = (q, qd, 0.1 * jnp.ones_like(q))
    elif a.program == "rk4":
        B, what = a.steps, f"muscle-driven RK4 steps of 1 ms (the first of {B} states)"
        f = jax.jit(lambda s: mx.simulate(model, s, dt=1e-3, n_steps=a.steps, controls=u[0], integrator="rk4").q)
        args = (s0,)
    else:
        what = "muscle-driven derivative"
        f = jax.jit(jax.vmap(derivative))
        args = (q, qd, act, fib, u)
    unit = "step" if a.program == "rk4" else "state"
    wall = timed_call(f, args, 5, stat=min) / B * 1e6
    tot, names, total = kernel_times(f, args, depth=a.depth)
    print(f"{a.model} ({a.muscle_mass}), {what} over {B} {unit}s: {wall:.2f} us per {unit} "
          f"untraced (best of 5); kernels {total / B / 1e3:.2f} us per {unit} traced")
    print(share_table(f"us per {unit}", "kernels", {s: ns / B / 1e3 for s, ns in tot.items()},
                      {s: len(n) for s, n in names.items()}, a.top, "{:.3f}"))
    return 0


def share_table(what, count_name, amounts, counts, top, fmt="{:.1f}"):
    """A markdown table of the ``top`` largest ``amounts`` ({source: amount}) with their share and count."""
    total = sum(amounts.values())
    out = [f"| {what} | share | {count_name} | source |", "|---:|---:|---:|---|"]
    for src, v in sorted(amounts.items(), key=lambda kv: -kv[1])[:top]:
        out.append(f"| {fmt.format(v)} | {v / total:.1%} | {counts[src]} | {src} |")
    return "\n".join(out)


if __name__ == "__main__":
    sys.exit(main())
