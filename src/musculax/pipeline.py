"""The forward pipeline: position → velocity → actuation → acceleration (METHOD §3–§7).

Each stage is a pure function ``(model, data) → data`` that fills its fields of
:class:`~musculax.data.Data` (MuJoCo MJX's ``pipeline.py`` layout):

* :func:`fwd_position`: kinematics (transforms, ``J_mq``), the inertial muscles' mass-point
  Jacobians, the mass matrix, and the musculotendon lengths and ``J_Lq`` when asked for;
* :func:`fwd_velocity`: twists and ``J̇_mq q̇``, the mass points' ``J̇ q̇``, ``L̇``, the bias force;
* :func:`fwd_actuation`: the actuators' generalized forces (an empty slot until muscles pull);
* :func:`fwd_acceleration`: ``q̈`` by a Cholesky solve.

:func:`forward` runs all four. The public functions of :mod:`musculax.dynamics` are thin readers
of these stages, so e.g. the mass matrix never computes the bias, and a step evaluates every
path, wrapped ones included, once per stage.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import jax.scipy.linalg as jsl

from .data import Data, make_data
from .dynamics import assembly
from .kinematics import kinematics_position, kinematics_velocity
from .paths import path_lengths


def fwd_position(model, d: Data, lengths: bool = False) -> Data:
    """Position stage: kinematics, inertial mass points' ``J_kq``, ``M``; ``L``, ``J_Lq`` if ``lengths``."""
    kin = kinematics_position(model, d.q)
    inertia = assembly.muscle_inertia_position(model, kin)
    M = assembly.skeleton_mass_matrix(model, kin)
    dM = assembly.muscle_mass_matrix(model, inertia)
    M = M if dM is None else M + dM
    L = JL = None
    if lengths and model.n_muscles:
        L, JL = path_lengths(model, kin)
    return dataclasses.replace(d, kin=kin, inertia=inertia, M=M, length=L, length_jac=JL)


def fwd_velocity(model, d: Data) -> Data:
    """Velocity stage: twists, ``J̇ q̇`` of bodies and mass points, ``L̇``, the bias force ``f``."""
    qd = jnp.zeros_like(d.q) if d.qd is None else d.qd
    kin = kinematics_velocity(model, d.kin, d.q, qd)
    inertia = assembly.muscle_inertia_velocity(model, kin, d.inertia)
    f = assembly.skeleton_bias(model, kin) + assembly.passive_forces(model, d.q, qd)
    df = assembly.muscle_bias(model, inertia)
    f = f if df is None else f + df
    Ld = None if d.length_jac is None else d.length_jac @ qd
    return dataclasses.replace(d, qd=qd, kin=kin, inertia=inertia, bias=f, lengthening=Ld)


def fwd_actuation(model, d: Data) -> Data:
    """Actuation stage: the actuators' generalized forces. No actuators pull yet (zero)."""
    return dataclasses.replace(d, actuation=jnp.zeros_like(d.q))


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


def fwd_acceleration(model, d: Data) -> Data:
    """Acceleration stage: ``q̈ = M⁻¹ (f + τ + τ_act)`` (METHOD §4) by a Cholesky solve."""
    rhs = d.bias
    if d.tau is not None:
        rhs = rhs + d.tau
    if d.actuation is not None:
        rhs = rhs + d.actuation
    return dataclasses.replace(d, qdd=solve_spd(d.M, rhs))


def forward(model, q, qd, tau=None, lengths: bool = False) -> Data:
    """All four stages at one state (unbatched: ``q``, ``qd``, ``tau`` (nq,)); returns the filled
    :class:`~musculax.data.Data`. Wrap it in ``jax.jit`` (``jax.jit(forward)(model, q, qd)``); the
    public functions of :mod:`musculax.dynamics` are jitted readers of it."""
    d = fwd_position(model, make_data(model, q, qd, tau), lengths)
    return fwd_acceleration(model, fwd_actuation(model, fwd_velocity(model, d)))
