"""A two-segment human arm: shoulder and elbow hinges, five musculotendons (six with the wrapping triceps).

Four are straight (Type I). The biarticular ``biceps_long`` runs from the
supraglenoid tubercle (thorax/scapula, ground) over the humeral head and down
the front of the humerus through two path points on the humerus (Type II,
METHOD §5.2) to the radial tuberosity on the forearm, so it crosses shoulder
and elbow and its material slides through the path points.

``arm(triceps=True)`` adds ``triceps_medial`` (Type III, METHOD §5.3): from
the posterior humeral shaft (Holzbaur's TRImed origin) to the olecranon,
wrapping over a cylinder fixed on the humerus at the elbow joint centre, its
axis the elbow flexion axis (Holzbaur's "TRI" cylinder). Its straight line
clears the cylinder up to about 93° of elbow flexion; beyond, it would cut
through the elbow and the path wraps round the back of the cylinder (moment
arm = the radius, 1.6 cm, extensor), bending up to 12 mm away from the
straight line at the range end. Two-point muscle, so the wrap's geometry is
set by the olecranon's angle about the elbow: the shorter side of the
cylinder switches from the back to the front where origin, elbow centre and
insertion line up (≈ 157° of flexion here, beyond the 149° range; the
insertion is placed to keep it there), and the wrapped arc can span at most
≈ 60° of elbow motion before it (the demo's reach flexes the elbow to ≈ 115°,
so the triceps wraps for a few tenths of a second around the peak).
The default arm has no wrapped muscle.

Sources of the numbers (published values; the geometry is ours):

* Segment masses, lengths, centre-of-mass positions and radii of gyration:
  de Leva P. (1996) "Adjustments to Zatsiorsky–Seluyanov's segment inertia
  parameters", J. Biomech. 29(9):1223–1230, Table 4 (males), for a 75 kg
  subject. Forearm and hand are merged into one rigid segment (parallel-axis
  theorem).
* Maximum isometric forces, optimal fibre lengths and pennation angles at
  optimal length: Holzbaur K.R.S., Murray W.M., Delp S.L. (2005) "A model of
  the upper extremity for simulating musculoskeletal surgery and analyzing
  neuromuscular control", Ann. Biomed. Eng. 33(6):829–840 (as shipped in
  OpenSim's arm26 for TRIlong 12°, TRIlat and TRImed 9°, BIClong and BRA 0°;
  their DELT1, 22°, for the anterior deltoid).
* Hill-type force model (:data:`HILL`): every muscle is a ``Thelen2003Muscle``
  (arm26's model, OpenSim's defaults for its curve constants), so
  :func:`musculax.muscles.muscle_set` builds a set from :func:`hill_muscles`.
  Tendon slack lengths are ours: Holzbaur's belong to their geometry, so each
  is fitted to this arm's, ``L_s = L_MT(mid pose) − L_opt cos α_opt`` (fibre
  at its optimal length in the middle of the range, shoulder 45°, elbow
  1.3 rad), rounded to 0.1 mm.
* Muscle mass from physiology (METHOD §4, :mod:`musculax.muscles.mass`):
  ``m = ρ · F_max/σ · L_opt`` with muscle density ρ = 1059.7 kg/m³ (Mendez &
  Keys 1960) and specific tension σ = 0.61 MPa (Arnold et al. 2010, Ann.
  Biomed. Eng. 38:269–279), taken out of the segments (de Leva's masses
  include the muscles) by the ``"conserve"`` policy of that module.
* Wrapping triceps (``triceps=True``): the medial head of Holzbaur et al.
  (2005), TRImed — F_max 624.3 N, optimal fibre length 0.1138 m, tendon slack
  length 0.0908 m, pennation 9° (the values of their model, as shipped in
  OpenSim's arm26), and their "TRI" wrapping cylinder on the humerus at the
  elbow: radius 0.016 m, length 0.05 m. The origin is TRImed's (arm26's
  TRImed-P1, at its offset from the elbow centre); the insertion is ours, on
  the olecranon, without TRImed's path points so that the learned wrap mode
  applies (see :data:`TRICEPS`).

Frames follow OpenSim: x anterior, y up, z to the right; both hinges rotate
about +z, so positive angles are flexion. Ground is the thorax/scapula with
the glenohumeral centre at its origin.
"""

from __future__ import annotations

import numpy as np

from ..paths.wrapped import set_wrap_mode
from ..model import Body, Coordinate, Joint, ModelBuilder, Muscle, Frame, WrapSurface
from ..muscles.mass import MUSCLE_DENSITY as RHO, SPECIFIC_TENSION as SIGMA  # noqa: F401 (kg/m³, Pa)
from ..muscles.mass import check_policy, conserve_body_mass
from ..muscles.mass import physiological_mass as _physiological_mass

BODY_MASS = 75.0  # kg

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

#: Hill-type parameters (Thelen2003Muscle): name → (tendon slack length m, pennation at optimal length rad).
#: Pennation: Holzbaur 2005 (see the module docstring); tendon slack: ours, fitted to this geometry so that
#: L_s + L_opt cos α = the path length in the mid pose (shoulder π/4, elbow 1.3 rad), to 0.1 mm
HILL = {
    "deltoid_anterior": (0.0248, np.radians(22.0)),
    "biceps_long": (0.1626, 0.0),
    "brachialis": (0.0398, 0.0),
    "triceps_long": (0.1621, np.radians(12.0)),
    "triceps_lateral": (0.0874, np.radians(9.0)),
    "triceps_medial": (0.0454, np.radians(9.0)),
}
#: the pose the tendon slack lengths are fitted in (shoulder, elbow) rad: the middle of both ranges
MID_POSE = (np.pi / 4, 1.3)
#: every muscle's OpenSim class (its force model, :mod:`musculax.muscles`)
MUSCLE_CLASS = "Thelen2003Muscle"

# path points (body, location m) between origin and insertion; geometry is ours: over the
# anterior humeral head (radius ≈ 0.024 m about the glenohumeral centre) and the distal
# anterior humerus above the elbow, so the path stays in front of both joint centres
PATH_POINTS = {
    "biceps_long": [("humerus", (0.03, -0.01, 0.0)), ("humerus", (0.028, -0.22, 0.0))],
}


# the wrapping triceps (``arm(triceps=True)``): Holzbaur 2005, medial head (TRImed) parameters (its tendon
# slack length 0.0908 m belongs to Holzbaur's path; ours is HILL's, fitted to this path). Origin:
# TRImed's origin in Holzbaur's model (arm26's TRImed-P1, r_humerus (−0.00838, −0.13695)), placed at
# the same offset from the elbow centre (arm26's elbow at (0.0061, −0.2904)): 1.45 cm posterior,
# 0.1535 m above it. Insertion (ours) on the olecranon, 1.9 cm from the elbow centre (the forearm
# frame's origin), posterior-proximal in extension (the olecranon tip sits in the olecranon fossa),
# at 119° from anterior: the wrap begins at ≈ 93° flexion and the side switch (see the module
# docstring) falls at ≈ 157°, past the 149° range end. (TRImed's own insertion, arm26's P5, lies
# 154° from anterior: as a two-point muscle it would switch sides at ≈ 125°, inside the range;
# Holzbaur's path keeps it posterior through path points on the humerus, which the learned mode
# does not take.)
_TRIMED_ORIGIN = (-0.00838 - 0.0061, -0.13695 + 0.2904)  # arm26 TRImed-P1 relative to arm26's elbow centre, m
TRICEPS = dict(name="triceps_medial",
               origin=("humerus", (_TRIMED_ORIGIN[0], -DE_LEVA["upper_arm"][1] + _TRIMED_ORIGIN[1], 0.0)),
               insertion=("forearm", (-0.009, 0.0165, 0.0)), max_isometric_force=624.3,
               optimal_fiber_length=0.1138, tendon_slack_length=HILL["triceps_medial"][0],
               pennation_angle=HILL["triceps_medial"][1])
# Holzbaur's "TRI" cylinder: radius 0.016 m, length 0.05 m, centred at the elbow joint centre, axis z
# (the elbow flexion axis); quadrant "all" (the path takes the shorter side, here the posterior one)
TRICEPS_WRAP = dict(radius=0.016, length=0.05)
WRAP_MODES = ("learned", "exact")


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
    """``ρ F_max L_opt / σ`` (kg) for ``F_max`` N and ``L_opt`` m (METHOD §4; :mod:`musculax.muscles.mass`)."""
    return float(_physiological_mass(f_max, l_opt))


def _muscles(masses, mass_points=10, path_points=True, triceps=False, triceps_wrap=True):
    """The arm's :class:`~musculax.Muscle` descriptions, masses ``{name: kg}``."""
    out = []
    for name, (ob, o, ib, i, F, L) in MUSCLES.items():
        via = PATH_POINTS.get(name, []) if path_points else []
        ls, pen = HILL[name]
        out.append(Muscle(name, [(ob, o), *via, (ib, i)], mass=masses.get(name, 0.0), mass_points=mass_points,
                          max_isometric_force=F, optimal_fiber_length=L, tendon_slack_length=ls,
                          pennation_angle=pen, params={"type": MUSCLE_CLASS}))
    if triceps:
        t = TRICEPS
        surf = WrapSurface("cylinder", "humerus", radius=TRICEPS_WRAP["radius"], length=TRICEPS_WRAP["length"],
                           translation=(0.0, -DE_LEVA["upper_arm"][1], 0.0), quadrant="all", name="TRI")
        out.append(Muscle(t["name"], [t["origin"], t["insertion"]], mass=masses.get(t["name"], 0.0),
                          mass_points=mass_points, max_isometric_force=t["max_isometric_force"],
                          optimal_fiber_length=t["optimal_fiber_length"],
                          tendon_slack_length=t["tendon_slack_length"], pennation_angle=t["pennation_angle"],
                          params={"type": MUSCLE_CLASS}, wraps=[surf] if triceps_wrap else []))
    return out


def hill_muscles(triceps: bool = False, path_points: bool = True):
    """The arm's muscles as :class:`~musculax.Muscle` descriptions (massless; same order as
    ``arm(triceps=…).muscle_names``) with their Hill-type parameters (:data:`HILL`,
    ``params["type"]`` = :data:`MUSCLE_CLASS`): ``musculax.muscles.muscle_set(hill_muscles())``
    is their force model."""
    return _muscles({}, path_points=path_points, triceps=triceps)


def arm(shoulder: bool = True, inertial: bool = True, mass_points: int = 10, muscle_mass_scale: float = 1.0,
        path_points: bool = True, triceps: bool = False, wrap_mode: str = "learned", triceps_wrap: bool = True,
        elbow_spring=None, mass_policy: str = "conserve"):
    """Build the example arm.

    ``shoulder``: include the shoulder hinge (else the humerus is welded to the
    thorax at 0 flexion). ``inertial``: muscles carry their physiological mass
    (times ``muscle_mass_scale``); ``mass_policy`` "conserve" (default) takes it
    out of the segments along each path (:func:`musculax.muscles.mass.conserve_body_mass`:
    by path length on each moving segment weighted by its mass, the segment's
    inertia scaled with its mass, COM kept), so the total mass is the same as
    with ``inertial=False``; "added" puts it on top of the segments. A muscle on
    fixed bodies only (the deltoid with ``shoulder=False``) is then massless.
    ``mass_points``: K per muscle.
    ``path_points``: route ``biceps_long`` through its path points
    (:data:`PATH_POINTS`); ``False`` gives the straight Type I line.

    ``triceps``: add the wrapping ``triceps_medial`` (:data:`TRICEPS`, last
    muscle) over the elbow cylinder (:data:`TRICEPS_WRAP`), with its
    physiological mass taken out of humerus and forearm like the others'.
    ``wrap_mode``: how its mass points are computed (:func:`musculax.set_wrap_mode`):
    "learned" (default; the shipped cylinder network, smooth dynamics, needs
    ``mass_points`` = 10, the network's K) or "exact" (the wrapping library;
    the mass points' velocities jump where the wrap begins, so the energy
    steps there). Learned mode within the elbow's range only: near −25°
    (hyperextension, outside the 0–149° range) the line origin–insertion
    points at the cylinder axis beyond the insertion, and the shipped
    network's ``J̇ q̇`` spikes there (a ≈ 25 J energy jump in a free swing
    that reached it). ``triceps_wrap=False`` keeps the muscle but drops the
    cylinder (its straight line, for comparisons). The default arm has no
    wrapped muscle. ``elbow_spring``: ``(stiffness N·m/rad, rest angle rad)`` of
    a passive linear elbow spring (``Coordinate`` stiffness; conservative, its
    energy is in :func:`~musculax.potential_energy`), default none.
    """
    if wrap_mode not in WRAP_MODES:
        raise ValueError(f"unknown wrap_mode {wrap_mode!r}; known: {', '.join(WRAP_MODES)}")
    check_policy(mass_policy)
    mu, cu, Iu = _segment(*DE_LEVA["upper_arm"])
    mf, cf, If = _forearm_hand()
    seg = {"humerus": (mu, cu, Iu), "forearm": (mf, cf, If)}
    masses = {}
    table = {k: (F, L) for k, (_, _, _, _, F, L) in MUSCLES.items()}
    if triceps:
        table[TRICEPS["name"]] = (TRICEPS["max_isometric_force"], TRICEPS["optimal_fiber_length"])
    for name, (F, L) in table.items():
        masses[name] = physiological_mass(F, L) * muscle_mass_scale if inertial else 0.0
    spring = {} if elbow_spring is None else dict(stiffness=float(elbow_spring[0]), rest=float(elbow_spring[1]))
    b = ModelBuilder(gravity=(0.0, -9.81, 0.0), name="arm")
    for name in ("humerus", "forearm"):
        m, c, I = seg[name]
        b.add_body(Body(name, m, (0.0, -c, 0.0), I))
    if shoulder:
        b.add_joint(Joint("shoulder", "revolute", "ground", "humerus", coordinates=[
            Coordinate("shoulder_flex", default=0.0, range=(-np.pi / 2, np.pi))]))
    else:
        b.add_joint(Joint("shoulder", "weld", "ground", "humerus"))
    b.add_joint(Joint("elbow", "revolute", "humerus", "forearm",
                      parent_frame=Frame((0.0, -DE_LEVA["upper_arm"][1], 0.0)),
                      coordinates=[Coordinate("elbow_flex", default=0.0, range=(0.0, 2.6), **spring)]))
    for m in _muscles(masses, mass_points, path_points, triceps, triceps_wrap):
        b.add_muscle(m)
    if triceps:
        b.info.append(("source", "wrapping triceps: Holzbaur 2005 TRImed parameters and TRI elbow cylinder"))
    b.info.append(("source", "de Leva 1996 segments (75 kg male); Holzbaur 2005 muscle forces"))
    model = b.build()
    if inertial and mass_policy == "conserve":
        model = conserve_body_mass(model)
    if triceps and triceps_wrap and wrap_mode == "learned":
        model = set_wrap_mode(model, "learned")
    return model
