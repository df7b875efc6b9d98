"""OpenSim Storage files (``.sto``, ``.mot``): read, validate, write.

Layout: a header of lines (the first is usually the table's name, then
``key=value`` lines such as ``version=1``, ``nRows=…``, ``nColumns=…``,
``inDegrees=yes``, and free text), a line ``endheader``, one line of
tab-separated column labels (``time`` first), then one row per time.

:func:`read_storage` / :func:`write_storage` round-trip a file exactly: the
header lines are kept verbatim (``nRows``/``nColumns`` are rewritten to match
the data), labels are kept, and numbers are written with Python's shortest
round-trip representation so every value reads back bit for bit. Writes go to
a temporary file in the same directory, then :func:`os.replace`, so a reader
never sees half a file.

:func:`read_motion` maps columns to a model's coordinates by name (also
OpenSim 4 state labels ``/jointset/<joint>/<coordinate>/value``) and converts
rotational coordinates from degrees when ``inDegrees=yes``.
"""

from __future__ import annotations

import dataclasses
import math
import os

import numpy as np

from ..errors import MotionError
from ..atomic import write_atomic


@dataclasses.dataclass
class Storage:
    """A Storage table.

    ``header``: header lines before ``endheader`` (verbatim, without newlines);
    ``labels``: column labels, ``labels[0]`` the time column; ``data``
    (n_rows, n_columns) float64 including the time column.
    """

    header: list
    labels: list
    data: np.ndarray

    @property
    def time(self) -> np.ndarray:
        """(n_rows,) s."""
        return self.data[:, 0]

    def _get(self, key):
        for line in self.header:
            k, sep, v = line.partition("=")
            if sep and k.strip().lower() == key.lower():
                return v.strip()
        return None

    @property
    def in_degrees(self) -> bool:
        v = self._get("inDegrees")
        return v is not None and v.lower() in ("yes", "true", "1")

    def column(self, label) -> np.ndarray:
        try:
            return self.data[:, self.labels.index(label)]
        except ValueError:
            raise MotionError(f"no column {label!r}; columns: {', '.join(self.labels)}") from None


def read_storage(path) -> Storage:
    """Read and validate a ``.sto``/``.mot`` file.

    Raises :class:`MotionError` naming the row or column for a missing
    ``endheader``, ragged rows, non-numbers, NaN/inf values, or a time column
    that is not strictly increasing.
    """
    path = os.fspath(path)
    try:
        with open(path, encoding="utf-8") as f:
            lines = f.read().splitlines()
    except OSError as e:
        raise MotionError(f"cannot read {path}: {e}") from None
    try:
        end = next(i for i, ln in enumerate(lines) if ln.strip().lower() == "endheader")
    except StopIteration:
        raise MotionError(f"{path}: no 'endheader' line") from None
    header = lines[:end]
    body = [(i, ln) for i, ln in enumerate(lines[end + 1:], end + 2) if ln.strip()]
    if not body:
        raise MotionError(f"{path}: no column labels after endheader")
    lab_line, lab = body[0]
    labels = lab.split("\t") if "\t" in lab else lab.split()
    labels = [s.strip() for s in labels]
    if len(set(labels)) != len(labels):
        dup = sorted({s for s in labels if labels.count(s) > 1})
        raise MotionError(f"{path}:{lab_line}: duplicate column labels {', '.join(dup)}")
    rows = []
    for lineno, ln in body[1:]:
        parts = ln.split()
        if len(parts) != len(labels):
            raise MotionError(f"{path}:{lineno}: row {len(rows)} has {len(parts)} values, expected {len(labels)}")
        try:
            vals = [float(x) for x in parts]
        except ValueError:
            bad = next(k for k, x in enumerate(parts) if not _is_float(x))
            raise MotionError(f"{path}:{lineno}: row {len(rows)}, column {labels[bad]!r}: not a number {parts[bad]!r}") from None
        for k, v in enumerate(vals):
            if not math.isfinite(v):
                raise MotionError(f"{path}:{lineno}: row {len(rows)}, column {labels[k]!r}: value {parts[k]}")
        rows.append(vals)
    data = np.array(rows, float).reshape(len(rows), len(labels))
    if len(rows) > 1:
        dt = np.diff(data[:, 0])
        bad = np.nonzero(dt <= 0)[0]
        if bad.size:
            r = int(bad[0]) + 1
            raise MotionError(f"{path}: time is not strictly increasing at row {r} "
                              f"(t = {data[r, 0]!r} after {data[r - 1, 0]!r}, line {body[r + 1][0]})")
    st = Storage(header, labels, data)
    n = st._get("nRows")
    if n is not None and n.isdigit() and int(n) != len(rows):
        raise MotionError(f"{path}: header says nRows={n} but the file has {len(rows)} rows")
    return st


def _is_float(x):
    try:
        float(x)
        return True
    except ValueError:
        return False


def _fmt(v) -> str:
    return repr(float(v))


def write_storage(path, storage: Storage) -> None:
    """Write ``storage`` atomically (temp file in the same directory, then ``os.replace``)."""
    path = os.fspath(path)
    data = np.asarray(storage.data, float)
    if data.ndim != 2 or data.shape[1] != len(storage.labels):
        raise MotionError(f"data shape {data.shape} does not match {len(storage.labels)} labels")
    if not np.all(np.isfinite(data)):
        r, c = np.argwhere(~np.isfinite(data))[0]
        raise MotionError(f"refusing to write non-finite value at row {r}, column {storage.labels[c]!r}")
    header = []
    seen = set()
    for line in storage.header:
        k, sep, _ = line.partition("=")
        key = k.strip().lower()
        if sep and key == "nrows":
            line, _ = f"{k}={data.shape[0]}", seen.add(key)
        elif sep and key == "ncolumns":
            line, _ = f"{k}={data.shape[1]}", seen.add(key)
        header.append(line)
    out = "\n".join(header + ["endheader", "\t".join(storage.labels)])
    out += "\n" + "".join("\t".join(_fmt(v) for v in row) + "\n" for row in data)
    write_atomic(path, out)


# ------------------------------------------------------------------ motions
def coordinate_motion_types(model) -> tuple:
    """``"rotational"`` or ``"translational"`` for each of ``model.coordinate_names``.

    A coordinate is rotational when it drives any joint rotation (directly or
    through a coupler), OpenSim's rule for which columns ``inDegrees`` applies to.
    Read from the model's function tables: a factor counts when it varies.
    """
    smap, cmap = model.spatial_map, model.coordinate_map

    def varying(table):
        c = np.asarray(table.coeffs)  # (n_out, P, S, D+1)
        return np.any(c[..., 1:] != 0, axis=(-1, -2)) & (np.asarray(table.scale)[:, None] != 0)

    vs, sl = varying(smap), np.asarray(smap.slot)
    rot_rows = (np.arange(sl.shape[0]) % 6) < 3
    rot_all = set(sl[rot_rows[:, None] & vs].tolist())
    vc, cl = varying(cmap), np.asarray(cmap.slot)
    out = []
    for k in range(model.nq):
        rows = {j for j in range(cl.shape[0]) if np.any(vc[j] & (cl[j] == k))}
        out.append("rotational" if rows & rot_all else "translational")
    return tuple(out)


def _find_column(labels, name):
    if name in labels:
        return labels.index(name)
    for i, lab in enumerate(labels):  # OpenSim 4 state labels
        parts = lab.strip("/").split("/")
        if len(parts) >= 2 and parts[-1] == "value" and parts[-2] == name:
            return i
    return None


def read_motion(path, model):
    """Times (n,) s and coordinates ``q`` (n, nq) in model units (rad, m) from a motion file.

    Columns are matched to ``model.coordinate_names``; a missing one is a
    :class:`MotionError` naming it. Rotational columns are converted from
    degrees when the header says ``inDegrees=yes``.
    """
    st = read_storage(path)
    cols, missing = [], []
    for name in model.coordinate_names:
        i = _find_column(st.labels, name)
        (missing.append(name) if i is None else cols.append(i))
    if missing:
        raise MotionError(f"{os.fspath(path)}: missing coordinate column(s) {', '.join(missing)}")
    q = st.data[:, cols].copy()
    if st.in_degrees:
        rot = np.array([t == "rotational" for t in coordinate_motion_types(model)])
        q[:, rot] = np.deg2rad(q[:, rot])
    return st.time.copy(), q


def write_motion(path, model, times, q, in_degrees: bool = True, name: str = "Coordinates") -> None:
    """Write coordinates ``q`` (n, nq) (rad, m) at ``times`` (n,) s as an OpenSim ``.mot``."""
    times = np.asarray(times, float).reshape(-1)
    q = np.asarray(q, float).reshape(times.size, model.nq).copy()
    if times.size > 1 and np.any(np.diff(times) <= 0):
        r = int(np.nonzero(np.diff(times) <= 0)[0][0]) + 1
        raise MotionError(f"time is not strictly increasing at row {r}")
    if in_degrees:
        rot = np.array([t == "rotational" for t in coordinate_motion_types(model)], bool)
        q[:, rot] = np.rad2deg(q[:, rot])
    header = [name, "version=1", f"nRows={times.size}", f"nColumns={model.nq + 1}",
              f"inDegrees={'yes' if in_degrees else 'no'}"]
    write_storage(path, Storage(header, ["time", *model.coordinate_names], np.column_stack([times, q])))
