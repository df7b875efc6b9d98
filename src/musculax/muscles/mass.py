"""Muscle mass: how much each muscle weighs, and whose mass it is (METHOD §4).

Two questions, one module (used by :func:`musculax.load_osim` and :func:`musculax.models.arm`):

**How much.** ``physiological_mass``: ``m = ρ · PCSA · L_opt`` with ``PCSA = F_max / σ``
(METHOD §4), ρ = :data:`MUSCLE_DENSITY` = 1059.7 kg/m³ (Mendez & Keys 1960) and
σ = :data:`SPECIFIC_TENSION` = 0.61 MPa (Arnold et al. 2010, Ann. Biomed. Eng. 38:269–279,
the value of the Rajagopal and gait models).

**Whose** (:data:`MASS_POLICIES`). Measured segment masses (OpenSim's bodies) already contain
the muscle tissue that lies on them. ``"added"`` puts the muscle mass on top of the bodies
(the model gets heavier by the muscles' mass). ``"conserve"`` (the default) takes each
muscle's mass out of the bodies it lies along (:func:`conserve_body_mass`), so bodies plus
muscles weigh what the bodies alone weighed, and in the default pose the whole mass
distribution (total mass, centre of mass, inertia) is the original one.

The conserve rule, exactly
--------------------------
Evaluated once, in the model's default pose ``q_default``, on each muscle's *path-point
polyline* (its active path points; wrap surfaces are ignored for this bookkeeping, as for the
loader's path check):

1. **Path length on each body.** Each polyline segment's length is split half to the body of
   each of its two end points; a half that falls on a *fixed* body (ground, and bodies welded
   to it: zero twist Jacobian in the default pose) goes to the other end's body, and a segment
   with both ends fixed counts for no body. ``ℓ_jb`` is the length muscle ``j`` lays on body
   ``b`` (m).
2. **Share of each body.** Muscle ``j`` (mass ``m_j``) takes ``m_j · ℓ_jb M_b / Σ_b' ℓ_jb' M_b'``
   from body ``b`` (``M_b`` the body's own mass): path length weighted by the body's mass, so a
   small bone the path runs over (a patella, a toe) is not made to carry a thigh muscle's
   tissue. A muscle with no length on a moving body that has mass keeps no mass (it lies on
   fixed bodies only, whose mass points could not move, or on massless ones, which have none to
   give): it is made massless and reported.
3. **The body afterwards.** A body that gives ``T_b = Σ_j`` (its shares) loses it uniformly:
   ``M' = M − T_b``, centre of mass unchanged, inertia about the COM scaled by ``M'/M`` (the
   tissue taken is assumed distributed like the body's own mass). Scaling keeps a positive
   definite inertia positive definite, so the one condition is ``M' > 0``; a split that breaks
   it (or leaves a body whose inertia was positive definite without it) is a
   :class:`~musculax.ModelError` naming the body and the muscles that drew on it.

Why not the simpler rules (both tried on OpenSim's models): shares by path length alone ask
Rajagopal2016's patellae (0.086 kg) for 0.91 kg each (the vasti run over them); removing the
mass as point masses where the mass points sit leaves leg6dof9musc's tibia and Rajagopal2016's
pelvis with inertias that are not positive definite (a hamstring's mass points lie up the thigh,
far from both bones its path points are on). Path length × body mass with uniform scaling loads
all of OpenSim's shipped models.

The total mass (bodies + muscles) is then the bodies' original total, to rounding. The
bookkeeping (mass moved from each body, by how many muscles) is appended to ``model.info``,
so ``model.summary()`` shows it.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

from ..errors import ModelError
from ..kinematics import kinematics_position
from ..model import _compiled_once, without_wraps
from ..paths import muscle_lengths_and_segments, path_activity_at

#: muscle density (kg/m³), Mendez & Keys 1960
MUSCLE_DENSITY = 1059.7
#: specific tension (Pa), Arnold et al. 2010
SPECIFIC_TENSION = 0.61e6
#: what happens to the bodies when muscles get mass: see the module docstring
MASS_POLICIES = ("conserve", "added")


def physiological_mass(max_isometric_force, optimal_fiber_length, density=MUSCLE_DENSITY,
                       specific_tension=SPECIFIC_TENSION):
    """``ρ · F_max / σ · L_opt`` (kg) for ``F_max`` (N), ``L_opt`` (m), ρ (kg/m³), σ (Pa) (METHOD §4).

    Works elementwise on arrays of any shape."""
    return density * np.asarray(max_isometric_force, float) / specific_tension * np.asarray(optimal_fiber_length, float)


def check_policy(policy):
    """``policy`` if it is one of :data:`MASS_POLICIES`, else a :class:`ModelError`."""
    if policy not in MASS_POLICIES:
        raise ModelError(f"mass_policy must be one of {', '.join(MASS_POLICIES)}, got {policy!r}")
    return policy


@dataclasses.dataclass(frozen=True)
class BodyShare:
    """What :func:`conserve_body_mass` took from one body: ``mass`` (kg) removed (its mass
    before is ``mass_before``) and the ``muscles`` that drew on it."""

    body: str
    mass: float
    mass_before: float
    muscles: tuple


def _twist_jacobian_norms(model, q):
    """``‖J_b‖`` (nb,) of each body's twist Jacobian at ``q``: 0 for bodies that do not move."""
    return jnp.sqrt(jnp.sum(kinematics_position(model, q).jac ** 2, axis=(1, 2)))


def path_length_on_bodies(model):
    """``ℓ`` (nm, nb) m: the path length each muscle lays on each body in the default pose
    (step 1 of the module docstring; fixed bodies' columns are 0), and the moving-body mask (nb,).

    Uses the same compiled segment lengths as the loader's path check (no extra compile)."""
    plain = without_wraps(model)
    q = plain.q_default
    _, seg = _compiled_once(muscle_lengths_and_segments, plain, q)  # between consecutive active points
    active = np.asarray(_compiled_once(path_activity_at, plain, q))
    moving = np.asarray(_compiled_once(_twist_jacobian_norms, plain, q)) > 0
    moving[0] = False  # ground
    seg, body = np.asarray(seg), np.asarray(model.path_body)
    ell = np.zeros((model.n_muscles, model.nb))
    for j in range(model.n_muscles):
        pb = body[j, np.flatnonzero(active[j])]  # bodies of the active points, in path order
        for i in range(len(pb) - 1):
            ends = [e for e in (pb[i], pb[i + 1]) if moving[e]]
            for e in ends:
                ell[j, e] += seg[j, i] / len(ends)
    return ell, moving


def body_shares(model):
    """The mass (kg) each muscle takes from each body under ``"conserve"``, (nm, nb) (step 2)."""
    ell, _ = path_length_on_bodies(model)
    w = ell * np.asarray(model.body_mass, float)[None, :]
    tot = w.sum(1, keepdims=True)
    frac = np.divide(w, tot, out=np.zeros_like(w), where=tot > 0)
    return np.asarray(model.muscle_mass, float)[:, None] * frac


def conserve_body_mass(model, where: str = ""):
    """``model`` with its muscles' mass taken out of its bodies (the ``"conserve"`` policy).

    The exact rule is the module docstring's. Muscle masses are ``model.mp_mass`` (nm, K) kg; the
    bodies' masses (nb,) and inertias (nb,3,3) change, COMs and everything else stay (so the
    model keeps its compiled structure). A muscle with no path length on a moving body with mass
    is made massless. ``where`` (a file name) prefixes error messages. Raises
    :class:`~musculax.ModelError` naming the body and its muscles when a body would be left
    with mass ≤ 0.
    """
    mk = np.asarray(model.mp_mass, float)
    if not np.any(mk > 0):
        return model
    shares = body_shares(model)
    names = model.muscle_names
    orphan = [names[j] for j in range(model.n_muscles) if mk[j].sum() > 0 and shares[j].sum() == 0]
    if orphan:
        mk = np.where(np.isin(np.array(names), orphan)[:, None], 0.0, mk)
    pre = f"{where}: " if where else ""
    mass = np.asarray(model.body_mass, float).copy()
    inertia = np.asarray(model.body_inertia, float).copy()
    moved = []
    for b in range(1, model.nb):
        taken = float(shares[:, b].sum())
        if taken == 0:
            continue
        who = tuple(names[j] for j in np.flatnonzero(shares[:, b] > 0))
        M = mass[b]
        M1 = M - taken
        label = f"{pre}body {model.body_names[b]!r}"
        if not M1 > 0:
            raise ModelError(f"{label} ({M:.6g} kg): taking the mass of muscle(s) {', '.join(who)} "
                             f"({taken:.6g} kg) out of it (mass_policy='conserve') leaves {M1:.6g} kg; give "
                             "smaller muscle masses, or mass_policy='added'")
        I1 = inertia[b] * (M1 / M)
        if np.linalg.eigvalsh(inertia[b]).min() > 0 and not np.linalg.eigvalsh(I1).min() > 0:
            raise ModelError(f"{label}: taking the mass of muscle(s) {', '.join(who)} out of it leaves an "
                             "inertia that is not positive definite")
        mass[b], inertia[b] = M1, I1
        moved.append(BodyShare(model.body_names[b], taken, M, who))
    info = [("mass policy", "conserve: muscle mass taken out of the bodies along each path (by path length x "
                            "body mass), total mass unchanged (musculax.muscles.mass)")]
    for s in moved:
        info.append(("mass moved", f"{s.body}: {s.mass_before:.6g} -> {s.mass_before - s.mass:.6g} kg "
                                   f"(-{s.mass:.6g} kg to {len(s.muscles)} muscle(s))"))
    if orphan:
        info.append(("mass moved", f"made massless (no path length on a moving body with mass): {', '.join(orphan)}"))
    dtype = model.body_mass.dtype
    extra = {"mp_mass": jnp.asarray(mk, dtype)} if orphan else {}
    return dataclasses.replace(model, body_mass=jnp.asarray(mass, dtype), body_inertia=jnp.asarray(inertia, dtype),
                               info=tuple(model.info) + tuple(info), **extra)


__all__ = ["BodyShare", "MASS_POLICIES", "MUSCLE_DENSITY", "SPECIFIC_TENSION", "body_shares", "check_policy",
           "conserve_body_mass", "path_length_on_bodies", "physiological_mass"]
