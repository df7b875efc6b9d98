"""The forward pipeline: position → velocity → actuation → acceleration (METHOD §3–§7).

Each stage is a pure function ``(model, data) → data`` that fills its fields of
:class:`~musculax.data.Data` (MuJoCo MJX's ``pipeline.py`` layout):

* :func:`fwd_position`: kinematics (transforms, ``J_mq``), the inertial muscles' mass-point
  Jacobians, the mass matrix, and the musculotendon lengths and ``J_Lq`` when asked for;
* :func:`fwd_velocity`: twists and ``J̇_mq q̇``, the mass points' ``J̇ q̇``, ``L̇``, the bias force;
* :func:`fwd_actuation`: the muscles' tendon forces and state derivatives from the lengths, ``J_Lq``
  and ``L̇`` of the stages before (no path is evaluated again), and the actuators' generalized
  forces ``−J_Lqᵀ T`` plus the coordinate actuators' (METHOD §6);
* :func:`fwd_acceleration`: ``q̈`` by a Cholesky solve.

:func:`forward` runs all four. The public functions of :mod:`musculax.dynamics` are thin readers
of these stages, so e.g. the mass matrix never computes the bias, and a step evaluates every
path, wrapped ones included, once per stage.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import jax.scipy.linalg as jsl
import numpy as np

from . import muscles, staging
from .data import Data, make_data
from .dynamics import assembly
from .errors import ModelError
from .kinematics import kinematics_position, kinematics_velocity
from .paths import path_lengths


def _lengths_and_jacobians(model, kin):
    return path_lengths(model, kin, speed=True)


def fwd_position(model, d: Data, lengths: bool = False, pieces: bool = False) -> Data:
    """Position stage: kinematics, inertial mass points' ``J_kq``, ``M``; ``L``, ``J_Lq`` if ``lengths``.
    ``pieces``: kinematics, mass points and lengths each as one compiled function (:mod:`.staging`)."""
    kin = staging.run(pieces, kinematics_position)(model, d.q)
    inertia = staging.run(pieces, assembly.muscle_inertia_position)(model, kin)
    M = assembly.skeleton_mass_matrix(model, kin)
    dM = assembly.muscle_mass_matrix(model, inertia)
    M = M if dM is None else M + dM
    L = JL = JS = None
    if lengths and model.n_muscles:
        L, JL, JS = staging.run(pieces, _lengths_and_jacobians)(model, kin)
    return dataclasses.replace(d, kin=kin, inertia=inertia, M=M, length=L, length_jac=JL,
                               lengthening_jac=None if JS is JL else JS)


def fwd_velocity(model, d: Data, pieces: bool = False) -> Data:
    """Velocity stage: twists, ``J̇ q̇`` of bodies and mass points, ``L̇``, the bias force ``f``.
    ``pieces``: kinematics and mass points each as one compiled function (:mod:`.staging`)."""
    qd = jnp.zeros_like(d.q) if d.qd is None else d.qd
    kin = staging.run(pieces, kinematics_velocity)(model, d.kin, d.q, qd)
    inertia = staging.run(pieces, assembly.muscle_inertia_velocity)(model, kin, d.inertia)
    f = assembly.skeleton_bias(model, kin) + assembly.passive_forces(model, d.q, qd)
    df = assembly.muscle_bias(model, inertia)
    f = f if df is None else f + df
    J = d.length_jac if d.lengthening_jac is None else d.lengthening_jac
    Ld = None if J is None else J @ qd
    return dataclasses.replace(d, qd=qd, kin=kin, inertia=inertia, bias=f, lengthening=Ld)


def muscles_active(model, d: Data) -> bool:
    """Whether the muscles pull in this evaluation: the model has a muscle set and ``d`` its state."""
    return model.muscles is not None and d.activation is not None


def _actuated(model, x):
    """Rows of ``x`` (nm, …) of the muscles in ``model.muscles`` (a static gather, skipped when all are)."""
    idx = model.actuated_muscles
    return x if idx == tuple(range(model.n_muscles)) else x[np.asarray(idx)]


def muscle_excitation(model, controls):
    """The muscles' excitations (na,): their controls (``model.muscle_controls`` slots of
    ``controls`` (n_act,)) clipped to [0, 1]; zero without controls."""
    na = model.muscles.n
    if controls is None:
        return jnp.zeros((na,), model.body_mass.dtype)
    return jnp.clip(controls[np.asarray(model.muscle_controls, np.int32)], 0.0, 1.0)


def fwd_actuation(model, d: Data) -> Data:
    """Actuation stage (METHOD §6): muscle forces and state derivatives, actuator generalized forces.

    With a muscle set and a muscle state in ``d`` (``activation`` (na,), ``fiber`` (ne,)), the
    force models (:func:`musculax.muscles.actuation`, one vmapped call per model group) turn the
    activation, fibre state, ``L`` and ``L̇`` (read from the position and velocity stages, which
    must have run with ``lengths=True``) into the tension ``T`` (na,) N and the fibre-state
    derivative; the activation dynamics give ``ȧ`` from the excitations. The muscle shortens
    its path, so its generalized force is ``τ = −J_Lqᵀ T`` with ``J_Lq = ∂L/∂q`` (the moment
    arms are ``−J_Lq``; for wrapped muscles of a model with ``wrap_forces="opensim"``, OpenSim's
    force lines instead, :mod:`musculax.paths.wrapped`). Coordinate actuators add ``optimal_force · u`` on their coordinate,
    through ``∂q_all/∂q`` when coordinates are coupled. Without a muscle state the muscles exert
    no force (the skeleton-only program), without controls every control is 0.
    """
    tau = jnp.zeros_like(d.q)
    fields = {}
    if muscles_active(model, d):
        if d.length is None or d.lengthening is None:
            raise ModelError("the actuation stage needs the muscle lengths: run fwd_position(..., lengths=True) "
                             "and fwd_velocity first")
        ms = model.muscles
        fiber = d.fiber if d.fiber is not None else jnp.zeros((0,), d.q.dtype)
        if fiber.shape != (ms.n_state,) or d.activation.shape != (ms.n,):
            raise ModelError(f"muscle state needs activation ({ms.n},) and fiber ({ms.n_state},), got "
                             f"{d.activation.shape} and {fiber.shape}")
        u = muscle_excitation(model, d.controls)
        out, fdot = muscles.actuation(ms, d.activation, fiber, _actuated(model, d.length),
                                      _actuated(model, d.lengthening), excitation=u)
        adot = muscles.activation_derivative(ms, d.activation, u)
        tau = tau - _actuated(model, d.length_jac).T @ out.tendon_force
        fields = dict(excitation=u, muscle=out, tendon_force=out.tendon_force, activation_dot=adot,
                      fiber_dot=fdot, fiber=fiber)
    cas = model.coordinate_actuators
    if cas is not None and d.controls is not None:
        f = cas.optimal_force * d.controls[np.asarray(model.coordinate_actuator_controls, np.int32)]
        tau = tau + (d.kin.jac_all[cas.coordinate].T @ f if model.coupled else
                     jnp.zeros_like(tau).at[cas.coordinate].add(f))
    return dataclasses.replace(d, actuation=tau, **fields)


#: systems up to this size are solved by an unrolled Cholesky factorisation (elementwise operations XLA
#: fuses into a few kernels); larger ones by LAPACK's (three library calls)
SMALL_SOLVE = 6


def solve_spd(M, b):
    """``M⁻¹ b`` for a symmetric positive definite ``M`` (n, n) and ``b`` (n,), by Cholesky."""
    n = M.shape[-1]
    if n == 0:
        return b
    if n > SMALL_SOLVE:
        return jsl.cho_solve(jsl.cho_factor(M), b)
    L = [[None] * n for _ in range(n)]
    for j in range(n):
        s = M[j, j] - sum(L[j][k] * L[j][k] for k in range(j))
        L[j][j] = jnp.sqrt(s)
        for i in range(j + 1, n):
            L[i][j] = (M[i, j] - sum(L[i][k] * L[j][k] for k in range(j))) / L[j][j]
    y = [None] * n
    for i in range(n):  # L y = b
        y[i] = (b[i] - sum(L[i][k] * y[k] for k in range(i))) / L[i][i]
    x = [None] * n
    for i in reversed(range(n)):  # Lᵀ x = y
        x[i] = (y[i] - sum(L[k][i] * x[k] for k in range(i + 1, n))) / L[i][i]
    return jnp.stack(x)


def fwd_acceleration(model, d: Data, pieces: bool = False) -> Data:
    """Acceleration stage: ``q̈ = M⁻¹ (f + τ + τ_act)`` (METHOD §4) by a Cholesky solve (``pieces``: as one
    compiled function, :mod:`.staging`)."""
    rhs = d.bias
    if d.tau is not None:
        rhs = rhs + d.tau
    if d.actuation is not None:
        rhs = rhs + d.actuation
    return dataclasses.replace(d, qdd=staging.run(pieces, solve_spd)(d.M, rhs))


def forward(model, q, qd, tau=None, lengths: bool = False, activation=None, fiber=None, controls=None,
            pieces: bool = False) -> Data:
    """All four stages at one state (unbatched: ``q``, ``qd``, ``tau`` (nq,); muscle state
    ``activation`` (na,), ``fiber`` (ne,); ``controls`` (n_act,)); returns the filled
    :class:`~musculax.data.Data`. The lengths are computed whenever the muscles pull. Wrap it in
    ``jax.jit`` (``jax.jit(forward)(model, q, qd)``); the public functions of
    :mod:`musculax.dynamics` are jitted readers of it. ``pieces`` (static): kinematics, lengths, mass
    points, actuation and solve each as one compiled function (:mod:`.staging`; the integrators ask
    :func:`.staging.wanted`)."""
    d = make_data(model, q, qd, tau, activation, fiber, controls)
    d = fwd_position(model, d, lengths or muscles_active(model, d), pieces=pieces)
    d = staging.run(pieces, fwd_actuation)(model, fwd_velocity(model, d, pieces=pieces))
    return fwd_acceleration(model, d, pieces=pieces)


def derivative_fields(model, q, qd, tau, activation, fiber, controls, pieces=False):
    """What a step reads of :func:`forward`: ``(q̈, ȧ, ṡ, T)`` (also the program :func:`.staging.wanted` weighs)."""
    d = forward(model, q, qd, tau, False, activation, fiber, controls, pieces)
    return d.qdd, d.activation_dot, d.fiber_dot, d.tendon_force
