"""Fixed-step time integration with ``jax.lax.scan`` (METHOD §7).

Every integrator is written once against :func:`derivative` ``(model, state, tau, t) → ṡ``
(a :class:`State` of time derivatives), so explicit and, later, implicit steps share one
interface:

* ``semi_implicit_euler``: q̇ ← q̇ + h q̈(q, q̇); q ← q + h q̇ (symplectic Euler, order 1);
* ``rk4``: classical fourth-order Runge–Kutta on the first-order system.

The control ``tau`` is a function ``tau(t, q, qd) -> (nq,)``, an array (nq,) held constant,
an array (n_steps, nq) held over each step, or ``None``. :func:`simulate` accepts leading batch
dimensions on the initial state (shared controls); :mod:`musculax.batch` runs batches of
states, controls and model parameters sharded over devices.
"""

from __future__ import annotations

import dataclasses
from functools import partial
from typing import Callable

import jax
import jax.numpy as jnp

from ..pipeline import forward


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class State:
    """Simulation state: coordinates ``q`` (…, nq) and speeds ``qd`` (…, nq)."""

    q: jax.Array
    qd: jax.Array


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Trajectory:
    """A simulated trajectory: ``t`` (n+1,) s, ``q`` and ``qd`` (…, n+1, nq), initial state first."""

    t: jax.Array
    q: jax.Array
    qd: jax.Array


def derivative(model, state: State, tau, t=0.0) -> State:
    """Time derivative ``(q̇, q̈)`` of the state under generalized forces ``tau`` (nq,) (unbatched)."""
    return State(state.qd, forward(model, state.q, state.qd, tau).qdd)


def _axpy(a, x: State, y: State) -> State:
    return jax.tree_util.tree_map(lambda u, v: v + a * u, x, y)


def semi_implicit_euler_step(model, t, state: State, tau: Callable, dt) -> State:
    """One symplectic-Euler step; ``tau`` is a callable of ``(t, q, qd)``."""
    qdd = derivative(model, state, tau(t, state.q, state.qd), t).qd
    qd1 = state.qd + dt * qdd
    return State(state.q + dt * qd1, qd1)


def rk4_step(model, t, state: State, tau: Callable, dt) -> State:
    """One classical RK4 step on the first-order system; ``tau`` is a callable of ``(t, q, qd)``."""
    def f(tt, s):
        return derivative(model, s, tau(tt, s.q, s.qd), tt)

    k1 = f(t, state)
    k2 = f(t + dt / 2, _axpy(dt / 2, k1, state))
    k3 = f(t + dt / 2, _axpy(dt / 2, k2, state))
    k4 = f(t + dt, _axpy(dt, k3, state))
    incr = jax.tree_util.tree_map(lambda a, b, c, d: (a + 2 * b + 2 * c + d) / 6, k1, k2, k3, k4)
    return _axpy(dt, incr, state)


STEPS = {"rk4": rk4_step, "semi_implicit_euler": semi_implicit_euler_step}
INTEGRATORS = tuple(STEPS)


def _rollout(model, q0, qd0, tau_arr, dt, t0, n_steps, integrator, tau_fn):
    """The scan of ``n_steps`` steps from one initial state (unbatched)."""
    step_fn = STEPS[integrator]

    @jax.checkpoint  # reverse mode stores only the state per step and recomputes the step (less memory traffic)
    def step(s, k):
        t = t0 + k * dt
        if tau_fn is not None:
            tau = tau_fn
        else:
            held = tau_arr[k] if tau_arr.ndim == 2 else tau_arr
            tau = lambda *_: held  # noqa: E731
        s = step_fn(model, t, s, tau, dt)
        return s, (s.q, s.qd)

    _, (qs, qds) = jax.lax.scan(step, State(q0, qd0), jnp.arange(n_steps))
    return jnp.concatenate([q0[None], qs]), jnp.concatenate([qd0[None], qds])


@partial(jax.jit, static_argnames=("n_steps", "integrator", "tau_fn"))
def _simulate(model, q0, qd0, tau_arr, dt, t0, n_steps, integrator, tau_fn):
    roll = lambda a, b: _rollout(model, a, b, tau_arr, dt, t0, n_steps, integrator, tau_fn)  # noqa: E731
    lead = q0.shape[:-1]
    if lead:
        q, qd = jax.vmap(roll)(q0.reshape(-1, q0.shape[-1]), qd0.reshape(-1, q0.shape[-1]))
        q, qd = q.reshape(lead + q.shape[1:]), qd.reshape(lead + qd.shape[1:])
    else:
        q, qd = roll(q0, qd0)
    return Trajectory(t0 + dt * jnp.arange(n_steps + 1), q, qd)


def check_controls(model, tau, n_steps, dtype):
    """``(tau_arr, tau_fn)`` of a control argument (see the module docstring), validated."""
    tau_fn = tau if callable(tau) else None
    tau_arr = jnp.zeros(model.nq, dtype) if tau is None or callable(tau) else jnp.asarray(tau, dtype)
    if tau_fn is None and tau_arr.shape not in ((model.nq,), (n_steps, model.nq)):
        raise ValueError(f"tau must have shape ({model.nq},) or ({n_steps}, {model.nq}), got {tau_arr.shape}")
    return tau_arr, tau_fn


def check_run(model, integrator, n_steps):
    if integrator not in INTEGRATORS:
        raise ValueError(f"unknown integrator {integrator!r}; choose from {INTEGRATORS}")
    if not isinstance(n_steps, int) or n_steps < 1:
        raise ValueError(f"n_steps must be a positive integer, got {n_steps!r}")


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

    ``state0`` may carry leading batch dimensions (``q``, ``qd`` (…, nq)); all trajectories then
    share ``tau`` and come out as (…, n+1, nq). Compiled once per model structure, ``n_steps``,
    integrator and control function; differentiable in ``state0``, ``tau`` arrays and model
    arrays. Batches of controls or parameters, on several devices: :mod:`musculax.batch`.
    """
    check_run(model, integrator, n_steps)
    q0 = jnp.asarray(state0.q, model.body_mass.dtype)
    qd0 = jnp.asarray(state0.qd, model.body_mass.dtype)
    if q0.ndim == 0 or q0.shape[-1] != model.nq or qd0.shape != q0.shape:
        raise ValueError(f"state0 needs q and qd of shape (..., {model.nq}), got {q0.shape} and {qd0.shape}")
    tau_arr, tau_fn = check_controls(model, tau, n_steps, q0.dtype)
    return _simulate(model, q0, qd0, tau_arr, dt, t0, n_steps, integrator, tau_fn)
