"""A two-segment human arm: shoulder and elbow hinges, five musculotendons.

Four are straight (Type I). The biarticular ``biceps_long`` runs from the
supraglenoid tubercle (thorax/scapula, ground) over the humeral head and down
the front of the humerus through two path points on the humerus (Type II,
METHOD §5.2) to the radial tuberosity on the forearm, so it crosses shoulder
and elbow and its material slides through the path points.

Sources of the numbers (published values; the geometry is ours):

* Segment masses, lengths, centre-of-mass positions and radii of gyration:
  de Leva P. (1996) "Adjustments to Zatsiorsky–Seluyanov's segment inertia
  parameters", J. Biomech. 29(9):1223–1230, Table 4 (males), for a 75 kg
  subject. Forearm and hand are merged into one rigid segment (parallel-axis
  theorem).
* Maximum isometric forces and optimal fibre lengths: Holzbaur K.R.S., Murray
  W.M., Delp S.L. (2005) "A model of the upper extremity for simulating
  musculoskeletal surgery and analyzing neuromuscular control", Ann. Biomed.
  Eng. 33(6):829–840.
* Muscle mass from physiology (METHOD §4): ``m = ρ · F_max/σ · L_opt`` with
  muscle density ρ = 1059.7 kg/m³ (Mendez & Keys 1960) and specific tension
  σ = 0.61 MPa (Arnold et al. 2010, Ann. Biomed. Eng. 38:269–279).

Frames follow OpenSim: x anterior, y up, z to the right; both hinges rotate
about +z, so positive angles are flexion. Ground is the thorax/scapula with
the glenohumeral centre at its origin.
"""

from __future__ import annotations

import numpy as np

from ..model import Body, Coordinate, Joint, ModelBuilder, Muscle, Frame

BODY_MASS = 75.0  # kg
RHO = 1059.7  # kg/m³
SIGMA = 0.61e6  # Pa

# de Leva (1996), males: mass fraction, length (m), COM fraction from proximal
# end, radii of gyration as fractions of length (sagittal, transverse, longitudinal)
DE_LEVA = {
    "upper_arm": (0.0271, 0.2817, 0.5772, (0.285, 0.269, 0.158)),
    "forearm": (0.0162, 0.2689, 0.4574, (0.276, 0.265, 0.121)),
    "hand": (0.0061, 0.0862, 0.7900, (0.628, 0.513, 0.401)),
}

# name: (origin body, origin (m), insertion body, insertion (m), F_max (N), L_opt (m)) — Holzbaur 2005 forces
MUSCLES = {
    "deltoid_anterior": ("ground", (0.03, 0.02, 0.0), "humerus", (0.012, -0.12, 0.0), 1142.6, 0.0976),
    "biceps_long": ("ground", (0.025, 0.015, 0.0), "forearm", (0.012, -0.045, 0.0), 624.3, 0.1157),
    "brachialis": ("humerus", (0.012, -0.16, 0.0), "forearm", (0.008, -0.035, 0.0), 987.26, 0.0858),
    "triceps_long": ("ground", (-0.02, -0.03, 0.0), "forearm", (-0.022, 0.012, 0.0), 798.52, 0.134),
    "triceps_lateral": ("humerus", (-0.012, -0.10, 0.0), "forearm", (-0.022, 0.012, 0.0), 624.3, 0.1138),
}

# path points (body, location m) between origin and insertion; geometry is ours: over the
# anterior humeral head (radius ≈ 0.024 m about the glenohumeral centre) and the distal
# anterior humerus above the elbow, so the path stays in front of both joint centres
PATH_POINTS = {
    "biceps_long": [("humerus", (0.03, -0.01, 0.0)), ("humerus", (0.028, -0.22, 0.0))],
}


def _segment(mass_frac, length, com_frac, radii):
    m = mass_frac * BODY_MASS
    r_sag, r_tr, r_long = (f * length for f in radii)
    # x anterior (sagittal axis), y longitudinal, z mediolateral (transverse axis)
    return m, com_frac * length, np.diag([m * r_sag**2, m * r_long**2, m * r_tr**2])


def _forearm_hand():
    mf, cf, If = _segment(*DE_LEVA["forearm"])
    mh, ch, Ih = _segment(*DE_LEVA["hand"])
    ch = DE_LEVA["forearm"][1] + ch
    m = mf + mh
    c = (mf * cf + mh * ch) / m
    I = If + Ih
    for mi, ci in ((mf, cf), (mh, ch)):
        d = ci - c
        I = I + mi * d**2 * np.diag([1.0, 0.0, 1.0])  # offset along y
    return m, c, I


def physiological_mass(f_max, l_opt):
    """``ρ F_max L_opt / σ`` (kg) for ``F_max`` N and ``L_opt`` m (METHOD §4)."""
    return RHO * f_max / SIGMA * l_opt


def arm(shoulder: bool = True, inertial: bool = True, mass_points: int = 10, muscle_mass_scale: float = 1.0,
        path_points: bool = True):
    """Build the example arm.

    ``shoulder``: include the shoulder hinge (else the humerus is welded to the
    thorax at 0 flexion). ``inertial``: muscles carry their physiological mass
    (times ``muscle_mass_scale``), taken out of the segments they attach to so
    the total moving mass is the same as with ``inertial=False``; each muscle's
    mass is removed equally from its moving attachment bodies, and a segment's
    inertia is scaled with its mass (COM kept). ``mass_points``: K per muscle.
    ``path_points``: route ``biceps_long`` through its path points
    (:data:`PATH_POINTS`); ``False`` gives the straight Type I line.
    """
    mu, cu, Iu = _segment(*DE_LEVA["upper_arm"])
    mf, cf, If = _forearm_hand()
    seg = {"humerus": [mu, cu, Iu], "forearm": [mf, cf, If]}
    masses = {}
    for name, (ob, _, ib, _, F, L) in MUSCLES.items():
        m = physiological_mass(F, L) * muscle_mass_scale if inertial else 0.0
        masses[name] = m
        if inertial and shoulder is False and ob == "ground":
            pass  # origin on the (fixed) thorax: its share still comes out of the moving segment
        movers = [b for b in (ob, ib) if b != "ground"]
        for b in movers:
            seg[b][0] -= m / len(movers)
    b = ModelBuilder(gravity=(0.0, -9.81, 0.0), name="arm")
    for name in ("humerus", "forearm"):
        m, c, I = seg[name]
        base = {"humerus": mu, "forearm": mf}[name]
        if m <= 0:
            raise ValueError("muscle_mass_scale leaves a segment without mass")
        b.add_body(Body(name, m, (0.0, -c, 0.0), I * (m / base)))
    if shoulder:
        b.add_joint(Joint("shoulder", "revolute", "ground", "humerus", coordinates=[
            Coordinate("shoulder_flex", default=0.0, range=(-np.pi / 2, np.pi))]))
    else:
        b.add_joint(Joint("shoulder", "weld", "ground", "humerus"))
    b.add_joint(Joint("elbow", "revolute", "humerus", "forearm",
                      parent_frame=Frame((0.0, -DE_LEVA["upper_arm"][1], 0.0)),
                      coordinates=[Coordinate("elbow_flex", default=0.0, range=(0.0, 2.6))]))
    for name, (ob, o, ib, i, F, L) in MUSCLES.items():
        via = PATH_POINTS.get(name, []) if path_points else []
        b.add_muscle(Muscle(name, [(ob, o), *via, (ib, i)], mass=masses[name], mass_points=mass_points,
                            max_isometric_force=F, optimal_fiber_length=L))
    b.info.append(("source", "de Leva 1996 segments (75 kg male); Holzbaur 2005 muscle forces"))
    return b.build()
