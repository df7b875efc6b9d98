"""OpenSim 4.6 as the oracle for the muscle tests: states set as OPENSIM-ORACLE.md describes.

Only OpenSim's own path lengths and speeds are read as inputs (``getLength``,
``getLengtheningSpeed``), so path computations stay out of the muscle tests.
"""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import opensim as osim

MODELS = Path(__file__).parents[2] / "shared" / "models"

_DOWNCAST = {
    "Thelen2003Muscle": osim.Thelen2003Muscle,
    "Millard2012EquilibriumMuscle": osim.Millard2012EquilibriumMuscle,
    "DeGrooteFregly2016Muscle": osim.DeGrooteFregly2016Muscle,
    "RigidTendonMuscle": osim.RigidTendonMuscle,
}


def downcast(mu):
    return _DOWNCAST[mu.getConcreteClassName()].safeDownCast(mu)


def muscles(model, names):
    ms = model.getMuscles()
    return [downcast(ms.get(n)) for n in names]


def set_random_pose(model, state, rng, speed):
    """Random free coordinates in their ranges and speeds in ±speed; couplers assembled."""
    cs = model.getCoordinateSet()
    for i in range(cs.getSize()):
        c = cs.get(i)
        if c.getLocked(state) or c.isConstrained(state):
            continue
        c.setValue(state, rng.uniform(c.getRangeMin(), c.getRangeMax()), False)
        c.setSpeedValue(state, rng.uniform(-speed, speed))
    model.assemble(state)
    model.realizeVelocity(state)


def path_kinematics(mus, state):
    L = np.array([m.getLength(state) for m in mus])
    Ld = np.array([m.getLengtheningSpeed(state) for m in mus])
    return L, Ld


def outputs(mu, state):
    """OpenSim's muscle outputs after realizeDynamics, named as MuscleOutput's fields."""
    return dict(tendon_force=mu.getTendonForce(state), fiber_length=mu.getFiberLength(state),
                pennation_angle=mu.getPennationAngle(state), fiber_velocity=mu.getFiberVelocity(state),
                tendon_length=mu.getTendonLength(state),
                active_force_length=mu.getActiveForceLengthMultiplier(state),
                passive_force_length=mu.getPassiveForceMultiplier(state),
                force_velocity=mu.getForceVelocityMultiplier(state), fiber_force=mu.getFiberForce(state))


def tile(params, k):
    """A group's parameter record repeated k times along its muscle axis (for batched oracle states)."""
    return jax.tree.map(lambda x: jnp.concatenate([x] * k, axis=0), params)


def rel_err(ours, ref, floor):
    ours, ref = np.asarray(ours, float), np.asarray(ref, float)
    return np.abs(ours - ref) / np.maximum(np.abs(ref), floor)
