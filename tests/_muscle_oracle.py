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


# ---------------------------------------------------------------- test models (written to tmp_path)
def undamped_tug(tmp_path):
    model = osim.Model(str(MODELS / "Tug_of_War_Millard.osim"))
    for i in range(model.getMuscles().getSize()):
        osim.Millard2012EquilibriumMuscle.safeDownCast(model.getMuscles().get(i)).set_fiber_damping(0.0)
    path = tmp_path / "tug_undamped.osim"
    model.printToXML(str(path))
    return path


def degroote_tug(tmp_path, mode):
    model = osim.Model(str(MODELS / "Tug_of_War_Millard.osim"))
    osim.DeGrooteFregly2016Muscle.replaceMuscles(model)
    for k in range(model.getMuscles().getSize()):
        m = osim.DeGrooteFregly2016Muscle.safeDownCast(model.getMuscles().get(k))
        m.set_fiber_damping(0.05 * (k + 1))
        m.set_active_force_width_scale(1.0 + 0.3 * k)
        m.set_passive_fiber_strain_at_one_norm_force(0.5 + 0.1 * k)
        m.set_tendon_strain_at_one_norm_force(0.04 + 0.01 * k)
        m.set_pennation_angle_at_optimal(0.1 + 0.2 * k)
        m.set_tendon_compliance_dynamics_mode("explicit" if mode == "rigid" else mode)
        m.set_ignore_tendon_compliance(mode == "rigid")
    path = tmp_path / f"tug_degroote_{mode}.osim"
    model.printToXML(str(path))
    return path


def rigid_tendon_tug(tmp_path, custom):
    model = osim.Model(str(MODELS / "Tug_of_War_Millard.osim"))
    fs = model.updForceSet()
    for name, penn in (("RightMuscle", 0.0), ("LeftMuscle", 0.3)):
        old = osim.Millard2012EquilibriumMuscle.safeDownCast(model.getMuscles().get(name))
        r = osim.RigidTendonMuscle(name + "_rt", old.getMaxIsometricForce(), old.getOptimalFiberLength(),
                                   old.getTendonSlackLength(), penn)
        r.set_path(old.get_path())
        if custom and penn:
            sp = osim.SimmSpline()
            for xv, yv in ((0.3, 0.0), (0.7, 0.5), (1.0, 1.0), (1.4, 0.6), (1.8, 0.0)):
                sp.addPoint(xv, yv)
            r.set_active_force_length_curve(sp)
        fs.remove(fs.getIndex(name))
        model.addForce(r)
    model.finalizeConnections()
    path = tmp_path / "tug_rigid_tendon.osim"
    model.printToXML(str(path))
    return path
