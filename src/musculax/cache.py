"""JAX's persistent compilation cache for musculax programs (issue 10: compile once per machine).

The command line turns it on by default (``musculax demo``, ``musculax id`` …; ``--no-cache`` or
``MUSCULAX_NO_CACHE=1`` turn it off), so a second run on the same model starts in seconds. The
library leaves it off unless asked: ``musculax.enable_compilation_cache()``. Compiled programs are
stored under ``$MUSCULAX_CACHE_DIR``, else ``$XDG_CACHE_HOME/musculax/jax``, else
``~/.cache/musculax/jax``; JAX keys every entry on the program, the JAX/XLA versions and the
device, so a stale entry is never used.

:func:`apply_xla_defaults` (run by ``import musculax``) sets musculax's XLA:CPU code-generation
options (:data:`XLA_CPU_DEFAULTS`): its programs compile 1.1-2.2x faster, and those with OpenSim's
wrapping iterations run up to 1.4x faster; and it runs CPU programs on the calling thread
(:data:`SYNC_CPU_DISPATCH`): one call on one state costs 2-4x less.

:func:`release_compiled` drops the compiled programs a process holds in memory: a long-running
process that compiles many different programs (sweeps over models, test suites) otherwise keeps
all of them, with their memory and their code's memory mappings (see its docstring).
"""

from __future__ import annotations

import gc
import os
import re
from pathlib import Path

import jax

#: XLA:CPU options musculax turns on by default (benchmarks/bench_xla_flags.py, docs/BENCHMARKS.md):
#:
#: * XLA's older (non-"fusion emitter") CPU code generator compiles musculax's programs 1.1-2.2x
#:   faster (wrapped paths, mass matrices with wrapped mass points, simulate loops) and runs them as
#:   fast or up to 1.2x faster;
#: * XLA:CPU runs a while loop whose one iteration touches fewer bytes than a threshold (1 kB by
#:   default) as one compiled function instead of dispatching each of its kernels per iteration.
#:   OpenSim's wrapping heuristics (the several-wrap passes, the cylinder's tangent-point slide, the
#:   ellipsoid's Levenberg-Marquardt and Newton loops) are long chains of tiny kernels, so at 100 kB
#:   arm26's muscle-driven RK4 step runs 1.4x faster and compiles faster. At 300 kB the whole RK4
#:   step of a small model fits as well (the example arm's massless step 21 -> 6 us, inertial
#:   93 -> 46 us in five runs of six; its gradient 1.2x), with the same compile times for the programs measured, wrapped
#:   ones included (docs/BENCHMARKS.md, 2026-12-24). A library call (LAPACK) and some contractions
#:   (a three-operand einsum) keep a loop out, so the dynamics avoid both in their small cases. At
#:   400 kB (the default since session 14) leg6dof9musc's muscle-driven step fits (its loop body is
#:   300-360 kB: 124 -> 40 us), and so do more of arm26's wrapping loops (its muscle-driven step
#:   740 -> 484 us, lengths and moment arms 1.7x), for 1-4 s more compile on those programs.
#: * no YNNPACK library fusions (an empty ``xla_cpu_experimental_ynn_fusion_type``): jaxlib 0.10 hands
#:   some small matrix products to YNNPACK, a library call that keeps the loop around it from being
#:   one compiled function (the reverse step loop of an RK4 gradient: 112 -> 31 ms with the per-stage
#:   rematerialization of :mod:`.integrators`), and is no faster on these sizes (Rajagopal2016's
#:   batched forward dynamics 270 -> 161 us per state, leg6dof9musc's lengths and moment arms
#:   28.5 -> 12.4 us; docs/BENCHMARKS.md, session 17).
#: * the program's LLVM module split in 16 parts (``xla_cpu_parallel_codegen_split_count``), which XLA
#:   optimises and compiles on its thread pool: arm26's forward dynamics with physiological mass compiles in
#:   59 s instead of 68 s, its lengths and moment arms 1.20x and leg6dof9musc's RK4 1.17x faster, the others
#:   as fast (0.98-1.04x); run times as fast or faster (1.0-1.19x; three rounds on 2 cores,
#:   docs/BENCHMARKS.md, session 23).
#:
#: Outputs agree to rounding.
XLA_CPU_DEFAULTS = ("--xla_cpu_use_fusion_emitters=false",
                    "--xla_backend_extra_options=xla_cpu_small_while_loop_byte_threshold=400000",
                    "--xla_cpu_experimental_ynn_fusion_type=",
                    "--xla_cpu_parallel_codegen_split_count=16")
#: For long runs, opt in with ``MUSCULAX_LONG_RUNS=1`` (or ``$XLA_FLAGS`` holding this) before ``import musculax``:
#: XLA's small-loop threshold at 1 MB instead of 400 kB. More loops then run as one compiled function: the
#: muscle-driven RK4 step of leg6dof9musc with physiological mass (its derivative alone touches ~0.85 MB)
#: 2.3x faster, arm26's 1.7x; arm26's lengths and moment arms 1.5x, its ``mass_matrix`` and
#: ``forward_dynamics`` with physiological mass 1.4x and 1.5x. It compiles those programs up to 3x slower
#: (arm26's lengths and moment arms 15 -> 45 s, its RK4 step 15 -> 38 s; leg6dof9musc's 8 -> 14 s), which is
#: why it is not the default (two rounds on 2 cores, docs/BENCHMARKS.md, session 23). (The example
#: arm's inertial RK4 step fits 400 kB since its four stages are one scan body: 15 us and 2.4 s to compile;
#: written out, four copies fitted only at 1 MB and compiled in 11.7 s; with 4 mass points per muscle
#: they fitted 400 kB and took 17.8 s.)
XLA_CPU_LONG_RUNS = "--xla_backend_extra_options=xla_cpu_small_while_loop_byte_threshold=1000000"
#: jaxlib versions [low, high) on which those flags were measured. XLA aborts on a flag it does not
#: know, so another version gets XLA's own defaults until the flags are checked there.
XLA_DEFAULTS_JAXLIB = ((0, 10), (0, 11))
#: whether :func:`apply_xla_defaults` put the flags in effect in this process
xla_defaults_applied = False

#: JAX's ``jax_cpu_enable_async_dispatch`` turned off: XLA:CPU then runs each program on the thread that
#: calls it. By default it hands every program it does not judge "cheap" (fewer than 1000 flops by its
#: cost analysis, which counts a loop's body once) to a worker thread and the caller waits for it: two
#: to four thread switches per call, most of a small call's time (perf: 37 % of arm26's
#: ``forward_dynamics`` in the scheduler's task switch). Measured (docs/BENCHMARKS.md, session 18):
#: arm26's massless ``forward_dynamics`` on one state 24 -> 14 us on one core and 47 -> 13 us on two;
#: batched and ``simulate`` programs as fast or faster. What it gives up: Python no longer runs ahead
#: of a CPU computation it started (a loop of many tiny calls cannot overlap its own dispatch).
#: Applied with the flags above (same opt-out, and ``MUSCULAX_SYNC_DISPATCH=0`` for this one alone); a
#: user who wants JAX's default back can also set ``jax.config.update("jax_cpu_enable_async_dispatch",
#: True)`` after ``import musculax``, before the first computation.
SYNC_CPU_DISPATCH = ("jax_cpu_enable_async_dispatch", False)
#: whether :func:`apply_xla_defaults` turned JAX's CPU dispatch synchronous in this process
sync_dispatch_applied = False


def _jaxlib_version():
    """``(major, minor)`` of the installed jaxlib, ``None`` if its version string is not of that form."""
    import jaxlib

    m = re.match(r"(\d+)\.(\d+)", jaxlib.__version__)
    return (int(m[1]), int(m[2])) if m else None


def xla_cpu_defaults() -> tuple:
    """The flags :func:`apply_xla_defaults` adds: :data:`XLA_CPU_DEFAULTS`, with :data:`XLA_CPU_LONG_RUNS` in place
    of its small-loop threshold where ``$MUSCULAX_LONG_RUNS`` is 1."""
    if os.environ.get("MUSCULAX_LONG_RUNS", "0").strip() != "1":
        return XLA_CPU_DEFAULTS
    name = XLA_CPU_LONG_RUNS.split("=", 1)[0]
    return tuple(XLA_CPU_LONG_RUNS if f.split("=", 1)[0] == name else f for f in XLA_CPU_DEFAULTS)


def apply_xla_defaults() -> bool:
    """Add :func:`xla_cpu_defaults` to ``$XLA_FLAGS`` and apply :data:`SYNC_CPU_DISPATCH` (called by
    ``import musculax``); returns whether the flags are in effect.

    Nothing is changed where it cannot take effect or is not wanted: once JAX has started its
    backends (XLA reads its flags then, and JAX its dispatch mode), when ``$XLA_FLAGS`` already sets
    a flag of the same name (the user's choice wins), on a jaxlib outside :data:`XLA_DEFAULTS_JAXLIB`,
    or with ``MUSCULAX_XLA_DEFAULTS=0`` (the dispatch alone: ``MUSCULAX_SYNC_DISPATCH=0``).
    """
    global xla_defaults_applied, sync_dispatch_applied
    low, high = XLA_DEFAULTS_JAXLIB
    version = _jaxlib_version()
    if os.environ.get("MUSCULAX_XLA_DEFAULTS", "1").strip() == "0" or version is None or not low <= version < high:
        return xla_defaults_applied
    from jax._src import xla_bridge   # private, hence the version window above

    if xla_bridge.backends_are_initialized():
        return xla_defaults_applied
    flags = os.environ.get("XLA_FLAGS", "")
    defaults = xla_cpu_defaults()
    add = [f for f in defaults if f.split("=", 1)[0] not in flags]
    if add:
        os.environ["XLA_FLAGS"] = " ".join([flags] + add).strip()
    xla_defaults_applied = all(f in os.environ.get("XLA_FLAGS", "").split() for f in defaults)
    if os.environ.get("MUSCULAX_SYNC_DISPATCH", "1").strip() != "0":
        jax.config.update(*SYNC_CPU_DISPATCH)
        sync_dispatch_applied = True
    return xla_defaults_applied


def default_cache_dir() -> Path:
    env = os.environ.get("MUSCULAX_CACHE_DIR")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "musculax" / "jax"


def enable_compilation_cache(path=None, min_compile_seconds: float = 0.5) -> Path:
    """Store compiled programs on disk at ``path`` (default :func:`default_cache_dir`) and reuse them.

    ``min_compile_seconds``: programs that compile faster than this are not stored. Returns the
    folder used."""
    d = Path(path) if path is not None else default_cache_dir()
    d.mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", str(d))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", float(min_compile_seconds))
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return d


def release_compiled() -> None:
    """Drop every compiled program this process holds: JAX's in-memory caches and musculax's own
    (the one-off path checks). Later calls compile again (or load from the persistent cache when
    it is on).

    Why it matters: each XLA:CPU program keeps its kernels' machine code in memory mappings of
    its own (arm26's lengths and moment arms: ~2,900), and Linux allows 65,530 per process
    (``vm.max_map_count``). A process that compiles a few dozen wrapped-path programs without
    releasing them reaches the limit and crashes inside XLA's next compile (SIGSEGV or SIGABRT).
    """
    from . import model as _model

    _model._CHECK_CACHE.clear()
    jax.clear_caches()
    gc.collect()
