"""Batches of trajectories: ``vmap`` over initial states, controls and model parameters, sharded
over every JAX device (``jax.sharding``), and over several hosts with ``jax.distributed``.

:func:`simulate_batch` runs B trajectories of one model structure at once. The batch axis is
split across a 1-D device mesh (B is padded to a multiple of the device count by repeating the
last trajectory; the padding is dropped from the result), so on a machine with 4 devices each
runs a quarter. Results are identical to running the trajectories one by one (tests/test_batch.py
checks it with ``XLA_FLAGS=--xla_force_host_platform_device_count=4``).

Several hosts: start every process with the same arguments after :func:`initialize_distributed`
(which calls ``jax.distributed.initialize()``; coordinator address, process count and id come from
its arguments or from the environment variables JAX reads, e.g. ``JAX_COORDINATOR_ADDRESS``,
``JAX_NUM_PROCESSES``, ``JAX_PROCESS_ID``). Each device then takes its slice of the global batch,
and each process gets the full result back.

On one CPU device the batch runs as equal chunks (of at least :data:`MIN_CHUNK`) on one thread per
core (:func:`cpu_threads`, ``threads=``): musculax makes JAX's CPU dispatch synchronous, so each
chunk's program runs on the thread that calls it and the chunks run on separate cores at once (one
vmapped program keeps about one core busy). Results agree with one chunk to rounding
(tests/test_batch.py).

Throughput in float32: ``dtype=jnp.float32`` casts the model and the states (docs/BENCHMARKS.md
reports the error against float64).
"""

from __future__ import annotations

import dataclasses
import os
from concurrent.futures import ThreadPoolExecutor
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
from jax.experimental import multihost_utils
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from . import staging
from .errors import ModelError
from .integrators import State, Trajectory, check_controls, check_result, check_run, check_state, rollout
from .integrators.controls import prepare_batched_controls, prepare_controls

_DISTRIBUTED = False


def initialize_distributed(**kwargs):
    """``jax.distributed.initialize(**kwargs)`` once per process (no-op when already done).

    Call it before any other JAX work in each process of a multi-host run."""
    global _DISTRIBUTED
    if not _DISTRIBUTED:
        jax.distributed.initialize(**kwargs)
        _DISTRIBUTED = True


def device_mesh(devices=None) -> Mesh:
    """A 1-D mesh named ``"batch"`` over ``devices`` (default: all devices of all processes)."""
    return Mesh(np.asarray(jax.devices() if devices is None else devices), ("batch",))


def _shard(x, mesh):
    """The global array ``x`` (numpy or jax, batch axis first) laid out over ``mesh``'s batch axis."""
    x = np.asarray(x)
    spec = PartitionSpec("batch", *([None] * (x.ndim - 1)))
    sharding = NamedSharding(mesh, spec)
    return jax.make_array_from_callback(x.shape, sharding, lambda idx: x[idx])


#: by default a chunk holds at least this many trajectories: a smaller batch stays one program (little
#: to gain, and its results stay those of the one vmapped program: adaptive runs amplify the rounding
#: differences of another batch size, ~1e-10 relative)
MIN_CHUNK = 8


def cpu_threads(threads, B: int, n_devices: int) -> int:
    """How many threads :func:`simulate_batch` runs its batch on (chunks of equal size, one program each).

    ``threads``: an int ≥ 1 (used as given, at most ``B``), or ``None``: on a CPU backend with one device, one
    process and synchronous dispatch (musculax's default, :data:`.cache.SYNC_CPU_DISPATCH`: each call then
    runs on the thread that makes it), one per core this process may use, at most ``B // MIN_CHUNK``; else 1.
    Why: one vmapped program keeps about one core busy; two threads on the 2-core test machine ran the
    example arm's batch 1.7-2x faster, with the same results to rounding (docs/BENCHMARKS.md, session 20)."""
    if threads is not None:
        if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)) or threads < 1:
            raise ValueError(f"threads must be a positive int or None, got {threads!r}")
        return int(min(threads, B)) if n_devices == 1 else 1
    if (n_devices != 1 or jax.process_count() > 1 or jax.default_backend() != "cpu"
            or jax.config.read("jax_cpu_enable_async_dispatch")):
        return 1
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return max(1, min(cores, B // MIN_CHUNK))


def _pad(x, n):
    x = np.asarray(x)
    return x if n == 0 else np.concatenate([x, np.repeat(x[-1:], n, 0)])


@partial(jax.jit, static_argnames=("n_steps", "integrator", "tau_fn", "tau_batched", "ctl_batched", "param_names",
                                   "outputs", "max_steps"))
def _batched(model, s0, tau, ctl, params, dt, t0, n_steps, integrator, tau_fn, tau_batched, ctl_batched, param_names,
             outputs, accuracy=None, max_steps=None):
    def one(s, tau_i, ctl_i, p):
        m = dataclasses.replace(model, **dict(zip(param_names, p))) if param_names else model
        return rollout(m, s, tau_i, ctl_i, dt, t0, n_steps, integrator, tau_fn, outputs, accuracy, max_steps)

    # no pieces (musculax.staging) in batched programs: a vmap of the pipeline over 1000 states with them ran
    # 0.87-0.89x (leg6dof9musc with physiological mass; benchmarks/bench_pieces.py, session 25)
    with staging.no_pieces():
        return jax.vmap(one, (0, 0 if tau_batched else None, 0 if ctl_batched else None, 0))(s0, tau, ctl, params)


def _per_trajectory(name, x, flag, B, n_steps, width, labels=""):
    """Whether the array input ``x`` is one per trajectory ((B, width) or (B, n_steps, width)) or
    shared ((width,) or (n_steps, width)); ``flag`` (None: infer) settles B = n_steps. ``labels``
    (what the columns are) goes into the error messages."""
    shape = np.shape(x)
    per = shape in ((B, width), (B, n_steps, width))
    shared = shape in ((width,), (n_steps, width))
    if not (per or shared):
        raise ValueError(f"{name} must have shape ({width},) or ({n_steps}, {width}) shared, or ({B}, {width}) or "
                         f"({B}, {n_steps}, {width}) per trajectory{labels}, got {shape}")
    if flag is None:
        if per and shared:
            raise ValueError(f"{name} of shape {shape} is ambiguous (B = n_steps = {B}): pass {name}_batched")
        return per
    if flag and not per:
        raise ValueError(f"per-trajectory {name} must have shape ({B}, {width}) or ({B}, {n_steps}, {width})"
                         f"{labels}, got {shape}")
    return bool(flag)


def simulate_batch(model, state0: State, tau=None, dt: float = 1e-3, n_steps: int = 1000,
                   integrator: str | None = None, t0: float = 0.0, params: dict | None = None, devices=None,
                   dtype=None, tau_batched: bool | None = None, *, controls=None, controls_batched: bool | None = None,
                   outputs: bool = True, accuracy: float | None = None, max_steps: int | None = None,
                   threads: int | None = None) -> Trajectory:
    """B trajectories at once, sharded over ``devices`` (default all); returns a :class:`Trajectory`
    as :func:`~musculax.simulate` does, batch axis first: ``t`` (n_steps+1,) s, ``q``, ``qd``
    (B, n_steps+1, nq) and, with a muscle state, ``activation`` (B, n_steps+1, na), ``fiber``
    (B, n_steps+1, ne) and ``tendon_force`` (B, n_steps+1, na) N (``outputs``).

    Args:
      state0: ``q``, ``qd`` (B, nq) initial states (rad, m; rad/s, m/s); with muscles also
        ``activation`` (B, na) and ``fiber`` (B, ne) (e.g. :func:`~musculax.initial_state` per row,
        stacked), else the muscles exert no force.
      tau: generalized forces (N·m, N) shared by all trajectories (``None``, a callable
        ``(t, q, qd)``, (nq,) or (n_steps, nq)), or one per trajectory: (B, nq) held constant or
        (B, n_steps, nq). ``tau_batched`` settles the shape when B equals n_steps (default: inferred).
      controls: actuator controls in ``model.actuator_names`` order (muscle excitations in [0, 1],
        coordinate-actuator controls) shared by all trajectories (anything
        :func:`~musculax.simulate` takes: ``None``, (n_act,), (n_steps, n_act), a callable
        ``u(t, state)`` or a controls ``.sto`` path), or one per trajectory: (B, n_act) held
        constant or (B, n_steps, n_act); ``controls_batched`` as ``tau_batched``. Checked as
        ``simulate`` checks them (NaN refused, excitations clipped with one warning).
      params: ``{model field: array (B, …)}`` per-trajectory model parameters (e.g. ``mp_mass``
        (B, nm, K), ``gravity`` (B, 3)); differentiable like any model array.
      dtype: e.g. ``jnp.float32`` for throughput (model, states and inputs cast).
      outputs: also return the tendon forces (one discarded extra step, as ``simulate``).
      accuracy, max_steps: adaptive stepping as in :func:`~musculax.simulate` (``integrator``
        ``"tsit5"``, ``"dopri5"`` or ``"bosh3"``; ``accuracy`` alone picks as ``simulate`` does): each trajectory
        takes its own steps (a vmapped solve runs until the last one finishes), saved every
        ``dt``; ``stats`` fields are (B,). A trajectory that runs out of ``max_steps`` raises
        :class:`~musculax.errors.IntegrationError` naming it and the time it reached.
      threads: on one CPU device, the batch runs as this many equal chunks on as many threads
        (default: one per core, chunks of at least :data:`MIN_CHUNK`; :func:`cpu_threads`); the same results as
        one chunk to rounding.
    """
    integrator, accuracy, max_steps = check_run(model, integrator, n_steps, accuracy, max_steps, state0)
    if dtype is not None:
        model = model.astype(dtype)
    dt_ = model.body_mass.dtype
    q0, qd0 = np.shape(state0.q), np.shape(state0.qd)
    if len(q0) != 2 or q0[1] != model.nq or qd0 != q0:
        raise ValueError(f"state0 needs q and qd of shape (B, {model.nq}), got {q0} and {qd0}")
    B = q0[0]
    ms = model.muscles
    if ms is not None and state0.activation is not None:   # leading dimensions named here, widths in check_state
        for k, w, who in (("activation", ms.n, ms.names), ("fiber", ms.n_state, [ms.names[i] for i in ms.state_muscles])):
            x = getattr(state0, k)
            if x is not None and np.shape(x) != (B, w):
                raise ModelError(f"state0.{k} must have shape ({B}, {w}) (B = {B} trajectories as in q; "
                                 f"{k} of {', '.join(who) or 'no muscle'}), got {np.shape(x)}")
    s0 = jax.tree_util.tree_map(np.asarray, check_state(model, state0))
    tau_fn = tau if callable(tau) else None
    tau_batched = tau is not None and tau_fn is None and _per_trajectory("tau", tau, tau_batched, B, n_steps, model.nq)
    tau_arr = np.asarray(tau, dt_) if tau_batched else np.asarray(check_controls(model, tau, n_steps, dt_)[0])
    ctl_batched = (controls is not None and not callable(controls) and not isinstance(controls, (str, os.PathLike))
                   and _per_trajectory("controls", controls, controls_batched, B, n_steps, model.n_actuators,
                                   f" (actuators: {', '.join(model.actuator_names) or 'none'})"))
    if ctl_batched:
        ctl = prepare_batched_controls(model, controls, n_steps, B, dt_)
    else:
        ctl = prepare_controls(model, controls, n_steps, dt_)
    names, values = (), ()
    for k, v in sorted((params or {}).items()):
        if not hasattr(model, k):
            raise ValueError(f"unknown model parameter {k!r}")
        v = np.asarray(v, getattr(model, k).dtype)
        if v.shape != (B,) + tuple(np.shape(getattr(model, k))):
            raise ValueError(f"parameter {k!r} needs shape {(B,) + tuple(np.shape(getattr(model, k)))}, got {v.shape}")
        names, values = names + (k,), values + (v,)

    mesh = device_mesh(devices)
    n_dev = mesh.devices.size
    k = cpu_threads(threads, B, n_dev)
    parts = n_dev * k
    pad = (-B) % parts
    call = lambda s, tau_, ctl_, vals: _batched(  # noqa: E731
        model, s, tau_, ctl_, vals, dt, t0, n_steps, integrator, tau_fn, tau_batched, bool(ctl_batched), names,
        outputs, accuracy, max_steps)
    # the per-trajectory inputs, padded once: (state, tau or None, controls' values or None, params)
    per = (jax.tree_util.tree_map(lambda x: _pad(x, pad), s0), _pad(tau_arr, pad) if tau_batched else None,
           _pad(ctl.values, pad) if ctl_batched else None, tuple(_pad(v, pad) for v in values))

    def run(f):
        """``_batched`` on the per-trajectory inputs mapped by ``f`` (a shard or a chunk)."""
        s, tau_, cv, vals = jax.tree_util.tree_map(f, per)
        return call(s, jnp.asarray(tau_arr) if tau_ is None else tau_,
                    dataclasses.replace(ctl, values=cv) if ctl_batched else ctl, vals)

    if k == 1:
        out = run(lambda x: _shard(x, mesh))
    else:
        # equal chunks (one compiled program), each run by its own thread: with synchronous dispatch a call
        # executes on its caller's thread, so the chunks run on separate cores at once
        n = (B + pad) // k
        with ThreadPoolExecutor(k) as ex:
            res = list(ex.map(lambda i: jax.block_until_ready(run(lambda x: x[i * n:(i + 1) * n])), range(k)))
        out = jax.tree_util.tree_map(lambda *xs: jnp.concatenate(xs), *res)
    if jax.process_count() > 1:
        out = jax.tree_util.tree_map(lambda x: multihost_utils.process_allgather(x, tiled=True), out)
    states, T, stats, ok = jax.tree_util.tree_map(lambda x: x[:B], out)
    if stats is not None:
        check_result(ok, stats, t0 + n_steps * dt, traced=False, max_steps=max_steps)
    return Trajectory(t0 + dt * jnp.arange(n_steps + 1, dtype=dt_), states.q, states.qd, states.activation,
                      states.fiber, T, stats)
