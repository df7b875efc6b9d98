"""The model's actuators: Hill-type muscles and coordinate actuators (METHOD §6, issue 11 §1, §3).

Built once, at model build time (:func:`build_actuators`), from the model description:

* **muscles**: every :class:`~musculax.Muscle` whose ``params["type"]`` names an OpenSim muscle
  class with a force model here (:func:`musculax.muscles.supported_classes`) and whose
  ``params.get("applies_force", True)`` holds, in model muscle order, go into one
  :class:`~musculax.muscles.MuscleSet` (``model.muscles``); ``model.actuated_muscles`` are their
  indices into the model's muscles. Hand-built muscles without a ``"type"`` have no force model
  (they shape the path and carry mass only, as before); so do muscles of a class without a
  model, which the build lists in ``model.info`` (``"no force model"``).
* **coordinate actuators** (OpenSim's ``CoordinateActuator``): an ideal generalized force
  ``τ_c = optimal_force · u`` on one coordinate (``model.coordinate_actuators``, a
  :class:`CoordinateActuators` record).

The controls vector ``u`` (n_act,) is ordered as ``model.actuator_names`` (OpenSim's ForceSet
order of its actuators when loaded from a file): ``model.muscle_controls`` (na,) and
``model.coordinate_actuator_controls`` (nc,) are each actuator's slot in it. Muscle controls are
excitations in [0, 1]; coordinate-actuator controls are unbounded (``min_control`` and
``max_control`` are kept for optimisers, as in OpenSim, whose forward simulation does not clamp).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from .errors import ModelError
from .muscles import muscle_set, supported_classes


@dataclasses.dataclass(frozen=True)
class CoordinateActuator:
    """An ideal generalized force ``optimal_force · u`` (N·m or N per unit control) on ``coordinate``
    (OpenSim's CoordinateActuator); ``min_control``/``max_control`` are stored, not enforced."""

    name: str
    coordinate: str
    optimal_force: float = 1.0
    min_control: float = -math.inf
    max_control: float = math.inf


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class CoordinateActuators:
    """Coordinate actuators as arrays (nc,): ``coordinate`` index into *all* coordinates (int;
    the force reaches the independent ones through ``∂q_all/∂q``: a coupled coordinate's
    actuator acts through its coupler, a locked one's is held by the lock and moves nothing, as
    in OpenSim), ``optimal_force`` (N·m or N), ``min_control``, ``max_control``."""

    coordinate: jax.Array
    optimal_force: jax.Array
    min_control: jax.Array
    max_control: jax.Array


def has_force_model(muscle) -> bool:
    """Whether a muscle description gets a Hill-type force model (see the module docstring)."""
    p = getattr(muscle, "params", None) or {}
    return p.get("type") in supported_classes() and bool(p.get("applies_force", True))


def build_actuators(muscles: Sequence, coordinate_actuators: Sequence, all_coordinate_names: Sequence[str],
                    order: Sequence[str] | None = None):
    """The actuator part of a model: ``dict`` of Model fields and info lines.

    ``order``: actuator names in control order (default: the force-model muscles, then the
    coordinate actuators). Raises :class:`~musculax.ModelError` naming the actuator for an
    unknown or dependent coordinate, a non-finite or zero optimal force, duplicate names, or an
    ``order`` that does not list each actuator once.
    """
    info = []
    actuated = [i for i, m in enumerate(muscles) if has_force_model(m)]
    untyped = [m.name for m in muscles if (getattr(m, "params", None) or {}).get("type") not in
               (None, *supported_classes())]
    if untyped:
        info.append(("no force model", "muscle class without a force model (no force): " + ", ".join(untyped)))
    off = [m.name for m in muscles if (getattr(m, "params", None) or {}).get("type") in supported_classes()
           and not bool((m.params or {}).get("applies_force", True))]
    if off:
        info.append(("muscles off", "appliesForce false (no force, no state): " + ", ".join(off)))
    mset = muscle_set([muscles[i] for i in actuated]) if actuated else None
    cidx = {n: k for k, n in enumerate(all_coordinate_names)}
    rows = []
    names_c = []
    for ca in coordinate_actuators:
        where = f"coordinate actuator {ca.name!r}"
        if ca.coordinate not in cidx:
            raise ModelError(f"{where}: coordinate {ca.coordinate!r} is not a coordinate of the model")
        f = float(ca.optimal_force)
        lo, hi = float(ca.min_control), float(ca.max_control)
        if not math.isfinite(f) or f == 0.0:
            raise ModelError(f"{where}: optimal_force must be finite and non-zero, got {ca.optimal_force!r}")
        if math.isnan(lo) or math.isnan(hi) or lo > hi:
            raise ModelError(f"{where}: invalid control range ({lo}, {hi})")
        rows.append((cidx[ca.coordinate], f, lo, hi))
        names_c.append(ca.name)
    muscle_names = [muscles[i].name for i in actuated]
    default = muscle_names + names_c
    if len(set(default)) != len(default):
        dup = sorted({n for n in default if default.count(n) > 1})
        raise ModelError(f"actuator names must be unique: {', '.join(dup)}")
    if order is None:
        order = default
    else:
        order = [n for n in order if n in set(default)]  # e.g. muscles left without a force model
        missing = [n for n in default if n not in order]
        if missing or len(order) != len(default):
            raise ModelError(f"actuator order must list each actuator once; missing: {', '.join(missing) or '-'}")
    slot = {n: k for k, n in enumerate(order)}
    cas = None
    if rows:
        a = np.array(rows, float)
        cas = CoordinateActuators(jnp.asarray(a[:, 0].astype(np.int32)), jnp.asarray(a[:, 1]),
                                  jnp.asarray(a[:, 2]), jnp.asarray(a[:, 3]))
    return dict(muscles=mset, coordinate_actuators=cas, actuator_names=tuple(order),
                actuated_muscles=tuple(actuated), muscle_controls=tuple(slot[n] for n in muscle_names),
                coordinate_actuator_controls=tuple(slot[n] for n in names_c)), info
