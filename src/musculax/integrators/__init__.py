"""Fixed-step time integration with ``jax.lax.scan`` (METHOD §7).

Every integrator is written once against :func:`derivative` ``(model, state, tau, t, controls) → ṡ``
(a :class:`State` of time derivatives), so explicit and, later, implicit steps share one
interface:

* ``semi_implicit_euler``: q̇ ← q̇ + h q̈(q, q̇); q ← q + h q̇ (symplectic Euler, order 1);
* ``rk4``: classical fourth-order Runge–Kutta on the first-order system.

The state is ``(q, q̇, activation, fibre state)`` (:class:`State`; the muscle entries ``None``
for models without muscles or when the muscles are off). The applied generalized force ``tau``
is a function ``tau(t, q, qd) -> (nq,)``, an array (nq,) held constant, an array (n_steps, nq)
held over each step, or ``None``; the actuators' ``controls`` (excitations, coordinate-actuator
controls) are described in :mod:`.controls`. :func:`initial_state` starts like OpenSim's forward
tool. :func:`simulate` accepts leading batch dimensions on the initial state (shared controls);
:mod:`musculax.batch` runs batches of states, torques and model parameters sharded over devices.
"""

from __future__ import annotations

import dataclasses
from functools import partial
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from ..errors import ModelError
from ..muscles import default_activation, equilibrate
from ..kinematics import kinematics_position
from ..packing import model_function
from ..paths import path_lengths
from .. import staging
from ..pipeline import derivative_fields
from .adaptive import ADAPTIVE, DEFAULT_MAX_STEPS, SolverStats, check_accuracy, check_result, default_pair, rollout_adaptive
from .controls import ControlWarning, Controls, prepare_controls  # noqa: F401 (ControlWarning: re-exported)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class State:
    """Simulation state (METHOD §7): coordinates ``q`` (…, nq) rad/m and speeds ``qd`` (…, nq);
    the muscles' ``activation`` (…, na) and fibre state ``fiber`` (…, ne) (``model.muscles``:
    fibre lengths in m for elastic Thelen/Millard muscles, DeGroote's normalized tendon force;
    (…, 0) when every tendon is rigid). ``activation=None``: the muscles exert no force (the
    skeleton-only dynamics, e.g. for models without a muscle set); :func:`initial_state` builds
    a full state."""

    q: jax.Array
    qd: jax.Array
    activation: jax.Array | None = None
    fiber: jax.Array | None = None


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Trajectory:
    """A simulated trajectory: ``t`` (n+1,) s, ``q`` and ``qd`` (…, n+1, nq), initial state first;
    with muscles, ``activation`` (…, n+1, na), ``fiber`` (…, n+1, ne) and ``tendon_force``
    (…, n+1, na) N at every state (``None`` otherwise). ``stats``: the solver's work
    (:class:`~musculax.integrators.adaptive.SolverStats`, fields of shape (…)) for an adaptive
    integrator, ``None`` for a fixed-step one."""

    t: jax.Array
    q: jax.Array
    qd: jax.Array
    activation: jax.Array | None = None
    fiber: jax.Array | None = None
    tendon_force: jax.Array | None = None
    stats: SolverStats | None = None


def _state_derivative(model, state: State, tau, t, controls, pieces=False):
    """``(ṡ, T)``: the state derivative and the tendon forces (``None`` without a muscle state); ``pieces``:
    the pipeline's pieces as compiled functions of their own (:mod:`..staging`)."""
    args = (state.q, state.qd, tau, state.activation, state.fiber, controls)
    qdd, adot, fdot, T = derivative_fields(model, *args, pieces=pieces)
    if state.activation is None:
        return State(state.qd, qdd), None
    return State(state.qd, qdd, adot, fdot), T


# The integrators evaluate the derivative at several places of one program (diffrax's initial-step
# choice, first stage and stage loop; the outputs; RK4's stages are one scan body, one place). As a
# nested jit it is traced and lowered once per program instead of once per place (arm26's wrapped
# paths: ~5 s each); XLA still compiles every call site.
_derivative_jit = jax.jit(_state_derivative, static_argnames="pieces")


def _derivative(model, state: State, tau, t, controls):
    """:func:`_state_derivative`, in pieces where a step would otherwise not be one compiled function
    (:func:`..staging.wanted`, decided at trace time: a static argument, so that the nested jit's trace
    cache keeps the two apart)."""
    p = staging.wanted(model, derivative_fields, state.q, state.qd, tau, state.activation, state.fiber, controls)
    return _derivative_jit(model, state, tau, t, controls, pieces=p)


# What a fixed step differentiates through (reverse mode): the derivative's linearization is not
# stored but recomputed from its inputs, so a step saves a few states per stage and the reverse
# loop reads those instead of the model's intermediates (hundreds of arrays per stage, each one a
# copy per step). The rematerialization is per stage, not per step: rematerializing the whole step
# made the reverse loop too large for XLA:CPU to run as one compiled function (its RK4 gradient
# 49 -> 31 ms, docs/BENCHMARKS.md session 17). ``prevent_cse=False``: the call sits inside scans,
# which keep XLA from merging the recomputation into the forward pass.
_derivative_remat = jax.checkpoint(_derivative, prevent_cse=False)


def derivative(model, state: State, tau=None, t=0.0, controls=None) -> State:
    """Time derivative of the state (unbatched): ``(q̇, q̈, ȧ, ṡ)`` under generalized forces
    ``tau`` (nq,) and actuator controls ``controls`` (n_act,) (``None``: zero). The muscle
    entries are ``None`` when ``state.activation`` is (no muscle state)."""
    return _derivative(model, state, tau, t, controls)[0]


def _axpy(a, x: State, y: State) -> State:
    return jax.tree_util.tree_map(lambda u, v: v + a * u, x, y)


def _euler(model, t, state: State, inputs: Callable, dt):
    tau, u = inputs(t, state)
    k, T = _derivative_remat(model, state, tau, t, u)
    qd1 = state.qd + dt * k.qd
    step = lambda x, v: None if x is None else x + dt * v  # noqa: E731
    return State(state.q + dt * qd1, qd1, step(state.activation, k.activation), step(state.fiber, k.fiber)), T


def _rk4(model, t, state: State, inputs: Callable, dt):
    def f(tt, s):
        tau, u = inputs(tt, s)
        return _derivative_remat(model, s, tau, tt, u)

    # the four stages as one scan body (rk4_step's docstring: why)
    def stage(carry, cw):
        k, acc = carry
        k, T = f(t + cw[0] * dt, _axpy(cw[0] * dt, k, state))
        return (k, _axpy(cw[1], k, acc)), T

    zero = jax.tree_util.tree_map(jnp.zeros_like, state)
    cw = jnp.array([[0.0, 1.0], [0.5, 2.0], [0.5, 2.0], [1.0, 1.0]], state.q.dtype)
    (_, acc), T = jax.lax.scan(stage, (zero, zero), cw)
    return _axpy(dt / 6, acc, state), None if T is None else T[0]


def semi_implicit_euler_step(model, t, state: State, inputs: Callable, dt) -> State:
    """One symplectic-Euler step: ``q̇ ← q̇ + h q̈``, ``q ← q + h q̇`` (new speed), muscle states by
    explicit Euler; ``inputs(t, state) -> (tau, controls)``."""
    return _euler(model, t, state, inputs, dt)[0]


def rk4_step(model, t, state: State, inputs: Callable, dt) -> State:
    """One classical RK4 step on the first-order system; ``inputs(t, state) -> (tau, controls)``.

    The four stages run as one ``lax.scan`` body, so the model's program is compiled once instead of
    four times (the same arithmetic as written out, up to rounding). Written out, a small model's step
    loop is four copies, too large for XLA:CPU to compile as one function (:data:`..cache.XLA_CPU_DEFAULTS`)
    or, just under the limit, slow to compile: the example arm with 4 mass points per muscle 17.8 s against
    2.4 s as a scan, with 10 (the default) 69 us per step against 15 us (one core, 2026-12-24).
    """
    return _rk4(model, t, state, inputs, dt)[0]


STEPS = {"rk4": _rk4, "semi_implicit_euler": _euler}
FIXED = tuple(STEPS)
#: fixed-step integrators, then the adaptive (error-controlled) pairs of :mod:`.adaptive`
INTEGRATORS = FIXED + ADAPTIVE


def _rollout_states(model, s0: State, tau_arr, ctl: Controls, dt, t0, n_steps, integrator, tau_fn, outputs=False):
    """The scan of ``n_steps`` steps from one initial state (unbatched): the states (n+1, …) and,
    with ``outputs`` and a muscle state, the tendon forces (n+1, na) at them (else ``None``).

    The tendon force at each state comes from the step's first stage, which evaluates it anyway;
    for the last state the scan runs one more step whose update is discarded, so no second copy
    of the muscle program is compiled.
    """
    step_fn = STEPS[integrator]
    extra = int(bool(outputs) and s0.activation is not None)

    def step(s, k):   # reverse mode: the derivative is rematerialized per stage (_derivative_remat)
        t = t0 + k * dt
        if tau_fn is not None:
            tau_of = lambda tt, st: tau_fn(tt, st.q, st.qd)  # noqa: E731
        else:
            held = tau_arr[jnp.minimum(k, n_steps - 1) if extra else k] if tau_arr.ndim == 2 else tau_arr
            tau_of = lambda *_: held  # noqa: E731
        s1, T = step_fn(model, t, s, lambda tt, st: (tau_of(tt, st), ctl.at(k, tt, st)), dt)
        if extra:
            s1 = jax.tree_util.tree_map(lambda a, b: jnp.where(k < n_steps, a, b), s1, s)
        return s1, (s1, T if extra else None)

    _, (states, T) = jax.lax.scan(step, s0, jnp.arange(n_steps + extra))
    if extra:
        states = jax.tree_util.tree_map(lambda x: x[:-1], states)
    return jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a[None], b]), s0, states), T


def rollout(model, s0: State, tau_arr, ctl: Controls, dt, t0, n_steps, integrator, tau_fn, outputs=False,
            accuracy=None, max_steps=DEFAULT_MAX_STEPS):
    """One trajectory (unbatched) by either kind of integrator: ``(states (n+1, …), tendon forces or
    None, SolverStats or None, ok)``; ``ok`` (bool scalar) is True for fixed steps."""
    if integrator in ADAPTIVE:
        return rollout_adaptive(model, s0, tau_arr, ctl, dt, t0, n_steps, integrator, tau_fn, outputs, accuracy,
                                max_steps)
    states, T = _rollout_states(model, s0, tau_arr, ctl, dt, t0, n_steps, integrator, tau_fn, outputs)
    return states, T, None, jnp.asarray(True)


@partial(jax.jit, static_argnames=("n_steps", "integrator", "tau_fn", "outputs", "max_steps", "check_in_graph"))
def _simulate(model, s0, tau_arr, ctl, dt, t0, n_steps, integrator, tau_fn, outputs=True, accuracy=None,
              max_steps=DEFAULT_MAX_STEPS, check_in_graph=False):
    def roll(s):
        return rollout(model, s, tau_arr, ctl, dt, t0, n_steps, integrator, tau_fn, outputs, accuracy, max_steps)

    lead = s0.q.shape[:-1]
    if lead:
        flat = jax.tree_util.tree_map(lambda x: x.reshape((-1,) + x.shape[len(lead):]), s0)
        out = jax.vmap(roll)(flat)
        states, T, stats, ok = jax.tree_util.tree_map(lambda x: x.reshape(lead + x.shape[1:]), out)
    else:
        states, T, stats, ok = roll(s0)
    if stats is not None and check_in_graph:
        check_result(ok, stats, t0 + n_steps * dt, traced=True, max_steps=max_steps)
    traj = Trajectory(t0 + dt * jnp.arange(n_steps + 1), states.q, states.qd, states.activation, states.fiber, T, stats)
    return traj, ok


def check_controls(model, tau, n_steps, dtype):
    """``(tau_arr, tau_fn)`` of a control argument (see the module docstring), validated."""
    tau_fn = tau if callable(tau) else None
    tau_arr = jnp.zeros(model.nq, dtype) if tau is None or callable(tau) else jnp.asarray(tau, dtype)
    if tau_fn is None and tau_arr.shape not in ((model.nq,), (n_steps, model.nq)):
        raise ValueError(f"tau must have shape ({model.nq},) or ({n_steps}, {model.nq}), got {tau_arr.shape}")
    return tau_arr, tau_fn


def check_state(model, state0: State) -> State:
    """``state0`` cast to the model's dtype and checked (host side): ``q``, ``qd`` (…, nq) and, with a
    muscle state, ``activation`` (…, na) and ``fiber`` (…, ne) with the same leading dimensions
    (``fiber=None`` stands for (…, 0) when every tendon is rigid)."""
    dt_ = model.body_mass.dtype
    cast = lambda x: None if x is None else jnp.asarray(x, dt_)  # noqa: E731
    s0 = State(cast(state0.q), cast(state0.qd), cast(state0.activation), cast(state0.fiber))
    q0, qd0 = s0.q, s0.qd
    if q0.ndim == 0 or q0.shape[-1] != model.nq or qd0.shape != q0.shape:
        raise ValueError(f"state0 needs q and qd of shape (..., {model.nq}), got {q0.shape} and {qd0.shape}")
    if s0.activation is not None:
        ms = model.muscles
        if ms is None:
            raise ModelError("state0 carries an activation but the model has no muscles with a force model")
        lead = q0.shape[:-1]
        fiber = s0.fiber if s0.fiber is not None else jnp.zeros(lead + (0,), dt_)
        if s0.activation.shape != lead + (ms.n,) or fiber.shape != lead + (ms.n_state,):
            raise ModelError(f"state0 needs activation (..., {ms.n}) and fiber (..., {ms.n_state}), got "
                             f"{s0.activation.shape} and {fiber.shape}")
        s0 = dataclasses.replace(s0, fiber=fiber)
    elif s0.fiber is not None:
        raise ModelError("state0 has a fiber state but no activation")
    return s0


def check_run(model, integrator, n_steps, accuracy=None, max_steps=None, state0=None):
    """Host-side checks of the run arguments; returns ``(integrator, accuracy, max_steps)`` with the
    adaptive defaults filled in (``integrator=None``: RK4, or :func:`.adaptive.default_pair` of an
    ``accuracy`` given: Bosh3 for a muscle-driven run, ``state0`` with an activation, at 1e-5 and
    looser, else Tsit5; an adaptive integrator without ``accuracy``: 1e-3, OpenSim's default)."""
    if integrator is None:
        muscle_driven = getattr(state0, "activation", None) is not None
        integrator = "rk4" if accuracy is None else default_pair(accuracy, muscle_driven)
    if integrator not in INTEGRATORS:
        raise ValueError(f"unknown integrator {integrator!r}; choose from {INTEGRATORS}")
    if not isinstance(n_steps, int) or n_steps < 1:
        raise ValueError(f"n_steps must be a positive integer, got {n_steps!r}")
    if integrator in FIXED:
        if accuracy is not None:
            raise ValueError(f"accuracy applies to the adaptive integrators {ADAPTIVE}; {integrator!r} takes fixed "
                             "steps of dt (drop accuracy, or choose an adaptive integrator)")
        if max_steps is not None:
            raise ValueError(f"max_steps applies to the adaptive integrators {ADAPTIVE}, not {integrator!r}")
        return integrator, None, DEFAULT_MAX_STEPS
    accuracy = 1e-3 if accuracy is None else accuracy
    max_steps = DEFAULT_MAX_STEPS if max_steps is None else max_steps
    check_accuracy(accuracy, max_steps)
    return integrator, accuracy, max_steps


def _traced(*trees):
    return any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves(trees))


def initial_state(model, q=None, qd=None, activation=None) -> State:
    """The state a simulation starts from, as OpenSim's forward tool builds it (host side, checked).

    ``q`` (nq,) defaults to the coordinates' default values, ``qd`` (nq,) to zero (the default
    speeds), ``activation`` (na,) to each muscle's ``default_activation``; elastic-tendon fibres
    are equilibrated at that activation, path length and lengthening speed
    (:func:`musculax.muscles.equilibrate`, OpenSim's ``equilibrateMuscles``; a state with no
    equilibrium raises :class:`~musculax.ModelError` naming the muscles). Without a muscle set the
    state has ``activation=None``. Unbatched.
    """
    dt = model.body_mass.dtype
    q = jnp.asarray(model.q_default if q is None else q, dt)
    qd = jnp.zeros_like(q) if qd is None else jnp.asarray(qd, dt)
    if q.shape != (model.nq,) or qd.shape != (model.nq,):
        raise ModelError(f"initial_state needs q and qd of shape ({model.nq},), got {q.shape} and {qd.shape}")
    ms = model.muscles
    if ms is None:
        if activation is not None:
            raise ModelError("the model has no muscles with a force model: activation must be None")
        return State(q, qd)
    a = default_activation(ms) if activation is None else jnp.asarray(activation, dt)
    if a.shape != (ms.n,):
        raise ModelError(f"activation must have shape ({ms.n},) (muscles {', '.join(ms.names)}), got {a.shape}")
    L, Ld = _lengths(model, q, qd)
    idx = np.asarray(model.actuated_muscles)
    fiber = equilibrate(ms, a, L[idx], Ld[idx])
    return State(q, qd, a, jnp.asarray(fiber, dt))


@model_function
def _lengths(model, q, qd):
    """Muscle lengths L (nm,) m and lengthening speeds L̇ (nm,) m/s (as the pipeline's velocity stage): the
    paths only, no dynamics."""
    L, _, J = path_lengths(model, kinematics_position(model, q), speed=True)
    return L, J @ qd


def simulate(
    model,
    state0: State,
    tau: Callable | jax.Array | None = None,
    dt: float = 1e-3,
    n_steps: int = 1000,
    integrator: str | None = None,
    t0: float = 0.0,
    *,
    controls=None,
    outputs: bool = True,
    accuracy: float | None = None,
    max_steps: int | None = None,
) -> Trajectory:
    """Integrate from ``state0`` for ``n_steps`` steps of ``dt`` seconds; returns a :class:`Trajectory`.

    ``tau``: applied generalized forces (module docstring). ``controls``: the actuators'
    controls in ``model.actuator_names`` order (muscle excitations, coordinate-actuator controls):
    ``None`` (zero), (n_act,) constant, (n_steps, n_act) held per step, a callable
    ``u(t, state)``, or an OpenSim controls ``.sto`` path (:mod:`.controls`). The muscles pull
    when ``state0`` carries a muscle state (:func:`initial_state`); with ``activation=None`` they
    exert no force. ``outputs``: also return the tendon forces at every state (from each step's
    first stage, plus one discarded step at the end).

    ``state0`` may carry leading batch dimensions (every field (…, ·)); all trajectories then
    share the inputs and come out as (…, n+1, ·). Compiled once per model structure, ``n_steps``,
    integrator and control function; differentiable in ``state0``, ``tau`` and ``controls``
    arrays and model arrays. Batches of controls or parameters, on several devices:
    :mod:`musculax.batch`.

    ``integrator``: ``"rk4"`` (the default) or ``"semi_implicit_euler"`` at fixed steps of ``dt``, or an
    adaptive pair ``"tsit5"``, ``"dopri5"``, ``"bosh3"`` (:mod:`.adaptive`; ``accuracy`` alone picks Bosh3 for
    a muscle-driven run at 1e-5 and looser, else Tsit5: :func:`.adaptive.default_pair`): steps chosen for the
    error tolerance ``accuracy`` (default 1e-3, OpenSim's; what it means there), the states saved every ``dt``
    seconds as with fixed steps, and ``Trajectory.stats`` counting derivative evaluations, accepted and
    rejected steps. ``max_steps`` (default 100 000) bounds its attempted steps; a solve that runs out raises
    :class:`~musculax.errors.IntegrationError` naming the time reached. ``accuracy`` or ``max_steps`` with a
    fixed-step integrator, and ``accuracy`` ≤ 0, raise ``ValueError``.
    """
    integrator, accuracy, max_steps = check_run(model, integrator, n_steps, accuracy, max_steps, state0)
    dt_ = model.body_mass.dtype
    s0 = check_state(model, state0)
    tau_arr, tau_fn = check_controls(model, tau, n_steps, dt_)
    ctl = prepare_controls(model, controls, n_steps, dt_)
    traced = _traced(model, s0, tau_arr, ctl, dt, t0, accuracy)
    traj, ok = _simulate(model, s0, tau_arr, ctl, dt, t0, n_steps, integrator, tau_fn, outputs, accuracy, max_steps,
                         check_in_graph=traced)
    if traj.stats is not None and not traced:
        check_result(ok, traj.stats, t0 + n_steps * dt, traced=False, max_steps=max_steps)
    return traj
