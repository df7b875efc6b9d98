"""Fixed-step time integration of ``(q, q̇)`` with ``jax.lax.scan`` (METHOD §7).

``semi_implicit_euler``: q̇ ← q̇ + h q̈(q, q̇); q ← q + h q̇ (symplectic-Euler order 1).
``rk4``: classical fourth-order Runge–Kutta on the first-order system.
The control ``tau`` is a function ``tau(t, q, qd) -> (nq,)``, an array (nq,)
held constant, an array (n_steps, nq) held over each step, or ``None``.
"""

from __future__ import annotations

import dataclasses
from functools import partial
from typing import Callable

import jax
import jax.numpy as jnp

from ..dynamics import forward_dynamics


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class State:
    """Simulation state: coordinates ``q`` (nq,) and speeds ``qd`` (nq,)."""

    q: jax.Array
    qd: jax.Array


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Trajectory:
    """A simulated trajectory: ``t`` (n+1,) s, ``q`` and ``qd`` (n+1, nq), initial state first."""

    t: jax.Array
    q: jax.Array
    qd: jax.Array


def _accel(model, t, q, qd, tau):
    return forward_dynamics(model, q, qd, tau)


def semi_implicit_euler_step(model, t, q, qd, tau, dt):
    qd1 = qd + dt * _accel(model, t, q, qd, tau)
    return q + dt * qd1, qd1


def rk4_step(model, t, q, qd, tau, dt):
    """One RK4 step; ``tau`` is a callable of ``(t, q, qd)``."""
    def f(tt, x, v):
        return v, _accel(model, tt, x, v, tau(tt, x, v))

    k1q, k1v = f(t, q, qd)
    k2q, k2v = f(t + dt / 2, q + dt / 2 * k1q, qd + dt / 2 * k1v)
    k3q, k3v = f(t + dt / 2, q + dt / 2 * k2q, qd + dt / 2 * k2v)
    k4q, k4v = f(t + dt, q + dt * k3q, qd + dt * k3v)
    return (
        q + dt / 6 * (k1q + 2 * k2q + 2 * k3q + k4q),
        qd + dt / 6 * (k1v + 2 * k2v + 2 * k3v + k4v),
    )


INTEGRATORS = ("rk4", "semi_implicit_euler")


@partial(jax.jit, static_argnames=("n_steps", "integrator", "tau_fn"))
def _simulate(model, q0, qd0, tau_arr, dt, t0, n_steps, integrator, tau_fn):
    def step(carry, k):
        q, qd = carry
        t = t0 + k * dt
        if tau_fn is not None:
            tau = tau_fn
        else:
            held = tau_arr[k] if tau_arr.ndim == 2 else tau_arr
            tau = lambda *_: held  # noqa: E731
        if integrator == "rk4":
            q, qd = rk4_step(model, t, q, qd, tau, dt)
        else:
            q, qd = semi_implicit_euler_step(model, t, q, qd, tau(t, q, qd), dt)
        return (q, qd), (q, qd)

    _, (qs, qds) = jax.lax.scan(step, (q0, qd0), jnp.arange(n_steps))
    t = t0 + dt * jnp.arange(n_steps + 1)
    return Trajectory(t, jnp.concatenate([q0[None], qs]), jnp.concatenate([qd0[None], qds]))


def simulate(
    model,
    state0: State,
    tau: Callable | jax.Array | None = None,
    dt: float = 1e-3,
    n_steps: int = 1000,
    integrator: str = "rk4",
    t0: float = 0.0,
) -> Trajectory:
    """Integrate from ``state0`` for ``n_steps`` steps of ``dt`` seconds; returns a :class:`Trajectory`.

    Compiled once per model structure, ``n_steps``, integrator and control
    function; differentiable in ``state0``, ``tau`` arrays and model arrays.
    """
    if integrator not in INTEGRATORS:
        raise ValueError(f"unknown integrator {integrator!r}; choose from {INTEGRATORS}")
    if not isinstance(n_steps, int) or n_steps < 1:
        raise ValueError(f"n_steps must be a positive integer, got {n_steps!r}")
    q0 = jnp.asarray(state0.q, model.body_mass.dtype)
    qd0 = jnp.asarray(state0.qd, model.body_mass.dtype)
    if q0.shape != (model.nq,) or qd0.shape != (model.nq,):
        raise ValueError(f"state0 needs q and qd of shape ({model.nq},), got {q0.shape} and {qd0.shape}")
    tau_fn = tau if callable(tau) else None
    tau_arr = jnp.zeros(model.nq, q0.dtype) if tau is None or callable(tau) else jnp.asarray(tau, q0.dtype)
    if tau_fn is None and tau_arr.shape not in ((model.nq,), (n_steps, model.nq)):
        raise ValueError(f"tau must have shape ({model.nq},) or ({n_steps}, {model.nq}), got {tau_arr.shape}")
    return _simulate(model, q0, qd0, tau_arr, dt, t0, n_steps, integrator, tau_fn)
