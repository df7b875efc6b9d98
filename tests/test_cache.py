"""Compiled programs: released from memory on request, stored on disk by the persistent cache (issue 10, item 6)."""

import os
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np

import musculax as mx


def _mappings():
    with open("/proc/self/maps") as f:
        return sum(1 for _ in f)


def test_release_compiled_frees_the_programs_code_mappings():
    """Each compiled XLA:CPU program holds memory mappings for its kernels' code until JAX lets it go
    (tests/conftest.py: why the suite releases them after every module). ``release_compiled`` does:
    the mappings return to where they were before the compile, and the function still works."""
    arm = mx.models.arm(mass_points=4)
    s0 = mx.State(jnp.array([0.5, 1.0]), jnp.zeros(2))
    mx.release_compiled()
    n0 = _mappings()
    first = mx.simulate(arm, s0, dt=1e-3, n_steps=20)
    jax.block_until_ready(first.q)
    n1 = _mappings()
    assert n1 - n0 > 100, (n0, n1)        # the program's code is mapped
    mx.release_compiled()
    n2 = _mappings()
    assert n2 - n0 < 0.1 * (n1 - n0), (n0, n1, n2)
    again = mx.simulate(arm, s0, dt=1e-3, n_steps=20)   # compiled anew, same numbers
    np.testing.assert_array_equal(np.asarray(again.q), np.asarray(first.q))


SCRIPT = textwrap.dedent("""
    import sys
    import jax, jax.numpy as jnp
    import musculax as mx
    events = []
    jax.monitoring.register_event_listener(lambda name, **kw: events.append(name))
    d = mx.enable_compilation_cache(sys.argv[1], min_compile_seconds=0.0)
    arm = mx.models.arm(mass_points=4)
    ds = mx.derivative(arm, mx.State(jnp.array([0.5, 1.0]), jnp.array([0.3, -0.2])))
    print(float(ds.qd[0]).hex(), events.count("/jax/compilation_cache/cache_hits"))
""")


def test_persistent_cache_stores_programs_and_a_second_process_gets_the_same_numbers(tmp_path):
    """``enable_compilation_cache(folder)``: the first process writes its programs there (no cache
    hits), the second loads them (JAX's cache-hit events, no new entries) and computes the same
    accelerations bit for bit. In child processes, which leave the suite's workers as they are."""
    folder = tmp_path / "cache"
    run = lambda: subprocess.run([sys.executable, "-c", SCRIPT, str(folder)], capture_output=True,  # noqa: E731
                                 text=True, check=True).stdout.split()
    q1, hits1 = run()
    entries = sorted(p.name for p in folder.iterdir())
    assert hits1 == "0" and any(name.startswith("jit_") for name in entries), (hits1, entries)
    q2, hits2 = run()
    assert q2 == q1 and int(hits2) >= 1
    assert sorted(p.name for p in folder.iterdir()) == entries


XLA_SCRIPT = textwrap.dedent("""
    import os, sys
    import jax, jax.numpy as jnp
    if sys.argv[1] == "started":
        jnp.ones(2).block_until_ready()       # JAX's backend runs before musculax is imported
    import musculax as mx
    qdd = float("nan")
    if sys.argv[1] == "compute":
        arm = mx.models.arm(mass_points=4)
        qdd = float(mx.derivative(arm, mx.State(jnp.array([0.5, 1.0]), jnp.array([0.3, -0.2]))).qd[0])
    print(os.environ.get("XLA_FLAGS", ""), "|", mx.cache.xla_defaults_applied, "|", qdd.hex(), "|",
          jax.config.read("jax_cpu_enable_async_dispatch"))
""")


def _xla_child(how, **env):
    e = {k: v for k, v in os.environ.items()
         if k not in ("XLA_FLAGS", "MUSCULAX_XLA_DEFAULTS", "MUSCULAX_SYNC_DISPATCH", "MUSCULAX_LONG_RUNS")}
    out = subprocess.run([sys.executable, "-c", XLA_SCRIPT, how], capture_output=True, text=True, check=True,
                         env=dict(e, **env)).stdout.split("|")
    return out[0].split(), out[1].strip() == "True", float.fromhex(out[2].strip()), out[3].strip() == "False"


def test_xla_defaults_are_set_at_import_unless_the_user_chose():
    """``import musculax`` adds its XLA:CPU flags to ``$XLA_FLAGS`` (keeping the user's other flags), and
    leaves one alone when the user set that flag (the others are still added), opted out, or JAX's
    backend had already started (XLA has read its flags then). Either way the numbers agree to rounding
    (the code generation changes, not the arithmetic; 1e-12 relative). JAX's CPU dispatch is made synchronous
    (cache.SYNC_CPU_DISPATCH) wherever musculax may change JAX's settings (not opted out, backend not started)."""
    defaults = list(mx.cache.XLA_CPU_DEFAULTS)
    name = defaults[0].split("=")[0]
    low, high = mx.cache.XLA_DEFAULTS_JAXLIB
    measured = low <= mx.cache._jaxlib_version() < high     # another jaxlib keeps XLA's defaults
    flags, on, qdd, sync = _xla_child("compute", XLA_FLAGS="--xla_force_host_platform_device_count=2")
    assert flags == ["--xla_force_host_platform_device_count=2"] + defaults * measured and on == measured
    assert sync == measured
    flags, on, qdd_off, sync = _xla_child("compute", MUSCULAX_XLA_DEFAULTS="0")
    assert flags == [] and not on and not sync
    assert abs(qdd - qdd_off) <= 1e-12 * abs(qdd_off)
    flags, on, _, sync = _xla_child("import", XLA_FLAGS=f"{name}=true")
    assert flags == [f"{name}=true"] + defaults[1:] * measured and not on and sync == measured
    flags, on, _, sync = _xla_child("started")
    assert flags == [] and not on and not sync
    flags, on, _, sync = _xla_child("import", MUSCULAX_SYNC_DISPATCH="0")
    assert flags == defaults * measured and on == measured and not sync
    # the opt-in for long runs swaps the small-loop threshold for its own and keeps the other flags
    long_runs = [mx.cache.XLA_CPU_LONG_RUNS if f.startswith("--xla_backend_extra_options=") else f for f in defaults]
    assert long_runs != defaults and sum(f != g for f, g in zip(long_runs, defaults)) == 1
    flags, on, _, _ = _xla_child("import", MUSCULAX_LONG_RUNS="1")
    assert flags == long_runs * measured and on == measured
