"""The per-evaluation record: :class:`Data`, filled by the stages of :mod:`musculax.pipeline`.

Like MuJoCo MJX's ``Data``: the state and inputs, and every intermediate a stage computes,
as one JAX pytree. The model is static (:class:`~musculax.model.Model`); everything that
depends on the state lives here, so each quantity is computed once per state and read by
everything after it. Fields a stage has not filled are ``None``.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from .kinematics import Kinematics


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Data:
    """State, inputs and stage outputs of one evaluation (nq coordinates, nm muscles).

    Inputs: ``q`` (nq,) rad/m; ``qd`` (nq,) rad/s, m/s (``None`` for position-only use);
    ``tau`` (nq,) applied generalized forces (external), N·m or N; the muscle state
    ``activation`` (na,) and ``fiber`` (ne,) (``model.muscles``: na muscles with a force model,
    ne fibre states; ``None``: muscles exert no force); ``controls`` (n_act,) in
    ``model.actuator_names`` order (muscle excitations, coordinate-actuator controls; ``None``:
    all zero).

    Position stage (:func:`~musculax.pipeline.fwd_position`): ``kin`` the kinematics record
    (transforms, ``J_mq``); ``inertia`` a tuple of PointSets, one per inertial muscle group
    (:func:`musculax.dynamics.assembly.inertial_groups`: straight muscles' end points, path-point and
    wrapped muscles' mass points) with positions and Jacobians; ``M`` (nq, nq) the mass matrix
    with muscle mass (kg·m², kg); ``length`` (nm,) m and ``length_jac`` (nm, nq) ``J_Lq``, the
    musculotendon lengths (when asked for: the actuation stage needs them); ``lengthening_jac``
    (nm, nq) the Jacobian of ``L̇`` where it is not ``J_Lq`` (OpenSim's several-wrap paths with
    ``wrap_forces="opensim"``, :func:`musculax.paths.wrapped.separate_speed_jacobian`), else ``None``.

    Velocity stage (:func:`~musculax.pipeline.fwd_velocity`): ``kin`` gains twists and
    ``J̇_mq q̇``, ``inertia`` the points' ``J̇ q̇``; ``lengthening`` (nm,) ``L̇ = J_Lq q̇`` m/s (``lengthening_jac`` where given);
    ``bias`` (nq,) the right-hand side without applied forces: Coriolis, centrifugal,
    gravity (bodies and mass points), coordinate damping and stiffness.

    Actuation stage (:func:`~musculax.pipeline.fwd_actuation`): ``excitation`` (na,) the
    muscles' excitations (controls clipped to [0, 1]); ``muscle`` the force models'
    :class:`~musculax.muscles.MuscleOutput` (na,) arrays, ``tendon_force`` (na,) N its tension
    ``T``; ``activation_dot`` (na,) 1/s and ``fiber_dot`` (ne,) the muscle state's derivatives;
    ``actuation`` (nq,) the actuators' generalized forces ``−J_Lqᵀ T + Σ optimal_force·u``
    (METHOD §6).

    Acceleration stage (:func:`~musculax.pipeline.fwd_acceleration`): ``qdd`` (nq,).
    """

    q: jax.Array
    qd: jax.Array | None = None
    tau: jax.Array | None = None
    kin: Kinematics | None = None
    inertia: tuple = ()
    M: jax.Array | None = None
    length: jax.Array | None = None
    length_jac: jax.Array | None = None
    lengthening_jac: jax.Array | None = None
    lengthening: jax.Array | None = None
    bias: jax.Array | None = None
    actuation: jax.Array | None = None
    qdd: jax.Array | None = None
    activation: jax.Array | None = None
    fiber: jax.Array | None = None
    controls: jax.Array | None = None
    excitation: jax.Array | None = None
    muscle: object = None
    tendon_force: jax.Array | None = None
    activation_dot: jax.Array | None = None
    fiber_dot: jax.Array | None = None


def make_data(model, q, qd=None, tau=None, activation=None, fiber=None, controls=None) -> Data:
    """A :class:`Data` holding the inputs (cast to the model's float type), nothing computed yet."""
    dt = model.body_mass.dtype
    cast = lambda x: None if x is None else jnp.asarray(x, dt)  # noqa: E731
    return Data(q=cast(q), qd=cast(qd), tau=cast(tau), activation=cast(activation), fiber=cast(fiber),
                controls=cast(controls))
