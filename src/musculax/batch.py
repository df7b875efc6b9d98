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

Throughput in float32: ``dtype=jnp.float32`` casts the model and the states (docs/BENCHMARKS.md
reports the error against float64).
"""

from __future__ import annotations

import dataclasses
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
from jax.experimental import multihost_utils
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from .integrators import State, Trajectory, _rollout, check_controls, check_run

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


def _pad(x, n):
    x = np.asarray(x)
    return x if n == 0 else np.concatenate([x, np.repeat(x[-1:], n, 0)])


@partial(jax.jit, static_argnames=("n_steps", "integrator", "tau_fn", "tau_batched", "param_names"))
def _batched(model, q0, qd0, tau, params, dt, t0, n_steps, integrator, tau_fn, tau_batched, param_names):
    def one(q, qd, tau_i, p):
        m = dataclasses.replace(model, **dict(zip(param_names, p))) if param_names else model
        return _rollout(m, q, qd, tau_i, dt, t0, n_steps, integrator, tau_fn)

    return jax.vmap(one, (0, 0, 0 if tau_batched else None, 0))(q0, qd0, tau, params)


def simulate_batch(model, state0: State, tau=None, dt: float = 1e-3, n_steps: int = 1000,
                   integrator: str = "rk4", t0: float = 0.0, params: dict | None = None, devices=None,
                   dtype=None, tau_batched: bool | None = None) -> Trajectory:
    """B trajectories at once, sharded over ``devices`` (default all); returns a :class:`Trajectory`
    with ``q``, ``qd`` (B, n_steps+1, nq).

    Args:
      state0: ``q``, ``qd`` (B, nq) initial states.
      tau: controls shared by all trajectories (``None``, a callable ``(t, q, qd)``, (nq,) or
        (n_steps, nq)), or one per trajectory: (B, nq) held constant or (B, n_steps, nq).
        ``tau_batched`` settles the shape when B equals n_steps (default: inferred).
      params: ``{model field: array (B, …)}`` per-trajectory model parameters (e.g. ``mp_mass``
        (B, nm, K), ``gravity`` (B, 3)); differentiable like any model array.
      dtype: e.g. ``jnp.float32`` for throughput (model and states cast).
    """
    check_run(model, integrator, n_steps)
    if dtype is not None:
        model = model.astype(dtype)
    dt_ = model.body_mass.dtype
    q0, qd0 = np.asarray(state0.q, dt_), np.asarray(state0.qd, dt_)
    if q0.ndim != 2 or q0.shape[1] != model.nq or qd0.shape != q0.shape:
        raise ValueError(f"state0 needs q and qd of shape (B, {model.nq}), got {q0.shape} and {qd0.shape}")
    B = q0.shape[0]
    tau_fn = tau if callable(tau) else None
    if tau_fn is None and tau is not None:
        shape = np.shape(tau)
        per = shape in ((B, model.nq), (B, n_steps, model.nq))
        shared = shape in ((model.nq,), (n_steps, model.nq))
        if tau_batched is None:
            if per and shared:
                raise ValueError(f"tau of shape {shape} is ambiguous (B = n_steps = {B}): pass tau_batched")
            tau_batched = per
        if tau_batched and not per:
            raise ValueError(f"per-trajectory tau must have shape ({B}, {model.nq}) or ({B}, {n_steps}, {model.nq}), got {shape}")
    tau_batched = bool(tau_batched) and tau_fn is None and tau is not None
    if tau_batched:
        tau_arr = np.asarray(tau, dt_)
    else:
        tau_arr = np.asarray(check_controls(model, tau, n_steps, dt_)[0])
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
    pad = (-B) % n_dev
    sh = lambda x: _shard(_pad(x, pad), mesh)  # noqa: E731
    q, qd = _batched(model, sh(q0), sh(qd0), sh(tau_arr) if tau_batched else jnp.asarray(tau_arr),
                     tuple(sh(v) for v in values), dt, t0, n_steps, integrator, tau_fn, tau_batched, names)
    if jax.process_count() > 1:
        q, qd = (multihost_utils.process_allgather(x, tiled=True) for x in (q, qd))
    return Trajectory(t0 + dt * jnp.arange(n_steps + 1, dtype=dt_), q[:B], qd[:B])
