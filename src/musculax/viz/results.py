"""Result files for drawing: coordinates and the muscle quantities that colour the muscles.

A result is any OpenSim Storage file (``.sto`` / ``.mot``) with a column for
every coordinate of the model: a plain name (``elbow_flex``) or an OpenSim 4
state label (``/jointset/elbow/elbow_flex/value``), in degrees or radians as
its ``inDegrees`` header says (:func:`musculax.io.read_motion`, which refuses
a file that lacks coordinates and names them). Muscle columns are optional:

========================  ==========================================================  =====
quantity                  column labels tried for muscle ``NAME``                     unit
========================  ==========================================================  =====
activation                ``/forceset/NAME/activation``, ``NAME.activation``,         1
                          ``NAME_activation``, ``/forceset/NAME|activation``
tendon force              ``/forceset/NAME|tendon_force``, ``/forceset/NAME/tendon_force``,  N
                          ``NAME|tendon_force``, ``NAME.tendon_force``, ``NAME_tendon_force``
========================  ==========================================================  =====
"""

from __future__ import annotations

import dataclasses
import os

import numpy as np

from ..errors import MotionError

#: muscle quantities: key → (label, unit, column patterns with {m} for the muscle name)
MUSCLE_COLUMNS = {
    "activation": ("activation", "", ("/forceset/{m}/activation", "{m}.activation", "{m}_activation",
                                      "/forceset/{m}|activation")),
    "tendon_force": ("tendon force", "N", ("/forceset/{m}|tendon_force", "/forceset/{m}/tendon_force",
                                           "{m}|tendon_force", "{m}.tendon_force", "{m}_tendon_force")),
}


@dataclasses.dataclass
class Motion:
    """A motion to draw: ``t`` (n,) s, ``q`` (n, nq) rad / m, and ``muscle`` values per quantity
    (``{"activation": (n, nm), …}``, NaN for a muscle without a column), ``source`` file name."""

    t: np.ndarray
    q: np.ndarray
    muscle: dict = dataclasses.field(default_factory=dict)
    source: str = ""

    def resample(self, fps, speed=1.0):
        """The motion at ``fps`` frames per second of video, played at ``speed`` × real time.

        Frame k shows time ``t0 + k · speed / fps`` (linear interpolation), k = 0 … ⌊(t1 − t0) fps / speed⌋.
        """
        if fps <= 0 or speed <= 0:
            raise ValueError("fps and speed must be positive")
        T = float(self.t[-1] - self.t[0])
        n = int(np.floor(T * fps / speed + 1e-9)) + 1
        tt = self.t[0] + np.arange(n) * speed / fps
        return self.at(tt)

    def at(self, tt):
        """The motion at times ``tt`` (k,) s (linear interpolation, clamped to the motion's range)."""
        tt = np.asarray(tt, float)
        if len(self.t) == 1:
            return Motion(tt, np.repeat(self.q, len(tt), 0), {k: np.repeat(v, len(tt), 0) for k, v in self.muscle.items()},
                          self.source)

        def interp(a):
            return np.stack([np.interp(tt, self.t, a[:, j]) for j in range(a.shape[1])], 1) if a.shape[1] else \
                np.zeros((len(tt), 0))

        return Motion(tt, interp(self.q), {k: interp(v) for k, v in self.muscle.items()}, self.source)


def _find(labels, patterns, name):
    for pat in patterns:
        lab = pat.format(m=name)
        if lab in labels:
            return labels.index(lab)
    return None


def read_result(path, model):
    """:class:`Motion` of ``model`` from the storage file ``path``.

    Raises :class:`~musculax.MotionError` naming the coordinates the file lacks
    (or why it cannot be read).
    """
    from ..io import read_motion, read_storage

    path = os.fspath(path)
    if not os.path.exists(path):
        raise MotionError(f"result file not found: {path}")
    t, q = read_motion(path, model)
    st = read_storage(path)
    muscle = {}
    for key, (_, _, pats) in MUSCLE_COLUMNS.items():
        cols = [_find(st.labels, pats, m) for m in model.muscle_names]
        if any(c is not None for c in cols):
            muscle[key] = np.stack([st.data[:, c] if c is not None else np.full(len(t), np.nan) for c in cols], 1)
    return Motion(t, q, muscle, path)


def as_motion(model, trajectory):
    """A :class:`Motion` from a result file path, a :class:`Motion`, a :class:`musculax.Trajectory`
    (``t``, ``q``), or a pair ``(t, q)`` (s; rad / m)."""
    if isinstance(trajectory, Motion):
        return trajectory
    if isinstance(trajectory, (str, os.PathLike)):
        return read_result(trajectory, model)
    if hasattr(trajectory, "t") and hasattr(trajectory, "q"):
        t, q = trajectory.t, trajectory.q
    else:
        t, q = trajectory
    t = np.asarray(t, float).reshape(-1)
    q = np.asarray(q, float).reshape(len(t), -1)
    if q.shape[1] != model.nq:
        raise MotionError(f"trajectory has {q.shape[1]} coordinates per frame, the model {model.nq} "
                          f"({', '.join(model.coordinate_names)})")
    return Motion(t, q, {}, "")
