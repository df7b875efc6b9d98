"""Plots of result files (``musculax plot``) and of arrays: coordinates, joint torques, muscle forces
and lengths, and comparisons of two runs (inertial vs massless muscles: overlaid, difference shaded).

Every axis carries a unit. Columns are grouped into panels by what they are
(:func:`column_kind`, from OpenSim's labels): coordinates (deg or m; radians
are shown in degrees), speeds, generalized forces (``*_moment`` N·m,
``*_force`` N), muscle activation (1), forces (N) and lengths (m); other
columns are drawn in the file's own units and labelled so.
"""

from __future__ import annotations

import io as _io
import os
import re

import numpy as np

from ..errors import MotionError
from ..atomic import write_atomic

#: kind → (axis label, unit after conversion)
KINDS = {
    "angle": ("joint angle", "deg"), "translation": ("joint translation", "m"),
    "angular_speed": ("joint angular speed", "deg/s"), "speed": ("joint speed", "m/s"),
    "moment": ("joint moment", "N·m"), "force": ("generalized force", "N"),
    "activation": ("muscle activation", "1"), "muscle_force": ("muscle / tendon force", "N"),
    "length": ("muscle length", "m"), "other": ("value", "units as in the file"),
}
_TRANSLATIONAL = re.compile(r"(_t[xyz]$|_tx_|_ty_|_tz_|translation)")


def column_kind(label, in_degrees=False, coordinates=None):
    """``(kind, factor)`` of a Storage column: what it is (a key of :data:`KINDS`) and the factor
    that converts its values to the kind's unit. ``coordinates``: ``{name: "rotational" |
    "translational"}`` from a model; without it a plain column is a coordinate, translational when
    named ``*_tx`` / ``_ty`` / ``_tz``, rotational otherwise.
    """
    lab = label.strip()
    low = lab.lower()
    if low.endswith(("/activation", ".activation", "_activation", "|activation")):
        return "activation", 1.0
    if "tendon_force" in low or low.endswith(("|actuation", "/actuation", "fiber_force")):
        return "muscle_force", 1.0
    if low.endswith(("fiber_length", "|length", "/length", "_length")):
        return "length", 1.0
    if low.endswith("_moment"):
        return "moment", 1.0
    if low.endswith("_force"):
        return "force", 1.0
    parts = lab.strip("/").split("/")
    name, what = lab, "value"
    if len(parts) >= 2 and parts[-1] in ("value", "speed"):
        name, what = parts[-2], parts[-1]
    elif low.endswith(("_u", "_speed")):
        name, what = lab.rsplit("_", 1)[0], "speed"
    if coordinates is not None:
        if name not in coordinates:
            return "other", 1.0
        rot = coordinates[name] == "rotational"
    else:
        rot = not _TRANSLATIONAL.search(name)
    to_deg = 1.0 if in_degrees else float(np.degrees(1.0))
    if what == "speed":
        return ("angular_speed", to_deg) if rot else ("speed", 1.0)
    return ("angle", to_deg) if rot else ("translation", 1.0)


def _read(src):
    from ..io import Storage, read_storage

    if isinstance(src, Storage):
        return src, ""
    path = os.fspath(src)
    if not os.path.exists(path):
        raise MotionError(f"result file not found: {path}")
    return read_storage(path), os.path.basename(path)


def _coordinate_kinds(model):
    if model is None:
        return None
    from ..io import coordinate_motion_types

    return dict(zip(model.coordinate_names, coordinate_motion_types(model)))


def _groups(st, columns, model=None):
    labels = st.labels[1:]
    if columns:
        missing = [c for c in columns if c not in labels]
        if missing:
            raise MotionError(f"no column(s) {', '.join(missing)} in the file; it has {', '.join(labels)}")
        labels = list(columns)
    rot = _coordinate_kinds(model)
    groups = {}
    for lab in labels:
        kind, f = column_kind(lab, st.in_degrees, rot)
        groups.setdefault(kind, []).append((lab, f))
    return groups


def plot_storage(result, columns=None, compare=None, model=None, labels=None, title=None):
    """A figure of ``result`` (a Storage file path or :class:`~musculax.io.Storage`), one panel per kind
    of column. ``compare``: a second result drawn dashed over it, the difference between the two
    shaded (on the first file's times, over the time both cover). Returns the matplotlib Figure."""
    from matplotlib.figure import Figure

    st, name = _read(result)
    groups = _groups(st, columns, model)
    other = other_name = None
    if compare is not None:
        other, other_name = _read(compare)
        missing = [lab for g in groups.values() for lab, _ in g if lab not in other.labels]
        if missing:
            raise MotionError(f"{other_name or 'comparison'}: no column(s) {', '.join(missing)} to compare")
    la, lb = labels or (name or "result", other_name or "comparison")
    fig = Figure(figsize=(9, 2.6 * len(groups) + 0.8), layout="constrained")
    axes = fig.subplots(len(groups), 1, sharex=True, squeeze=False)[:, 0]
    t = st.time
    for ax, (kind, cols) in zip(axes, groups.items()):
        label, unit = KINDS[kind]
        for k, (lab, f) in enumerate(cols):
            c = f"C{k % 10}"
            y = st.column(lab) * f
            ax.plot(t, y, "-", color=c, lw=1.4, label=lab if other is None else f"{lab} ({la})")
            if other is not None:
                ob = other.column(lab) * column_kind(lab, other.in_degrees, _coordinate_kinds(model))[1]
                ax.plot(other.time, ob, "--", color=c, lw=1.2, label=f"{lab} ({lb})")
                inside = (t >= other.time[0]) & (t <= other.time[-1])
                yb = np.interp(t, other.time, ob)
                ax.fill_between(t, y, yb, where=inside, color=c, alpha=0.22, lw=0,
                                label="difference" if k == 0 else None)
        ax.set_ylabel(f"{label} ({unit})")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="best", ncol=2 if len(cols) > 4 else 1)
    axes[-1].set_xlabel("time (s)")
    ttl = title or (f"{la} (solid) vs {lb} (dashed), difference shaded" if other is not None else la)
    fig.suptitle(ttl, fontsize=10)
    return fig


def save_figure(fig, out, dpi=120):
    """Write a matplotlib figure to ``out`` atomically (format from the suffix: .png, .pdf, .svg)."""
    out = os.fspath(out)
    folder = os.path.dirname(os.path.abspath(out))
    if not os.path.isdir(folder):
        raise FileNotFoundError(f"output folder does not exist: {folder}")
    ext = os.path.splitext(out)[1].lower().lstrip(".") or "png"
    if ext not in ("png", "pdf", "svg"):
        raise ValueError(f"output {out!r}: unknown figure format .{ext}; use .png, .pdf or .svg")
    buf = _io.BytesIO()
    fig.savefig(buf, format=ext, dpi=dpi)
    write_atomic(out, buf.getvalue())
    return out


def plot_result(result, out=None, columns=None, compare=None, model=None, labels=None, title=None):
    """``musculax plot``: :func:`plot_storage`, written to ``out`` (default: the result's name with
    ``.png``, or ``NAME_vs_OTHER.png`` beside it when comparing). Returns the path written."""
    fig = plot_storage(result, columns, compare, model, labels, title)
    if out is None:
        base = os.path.splitext(os.fspath(result))[0]
        if compare is not None:
            base += "_vs_" + os.path.splitext(os.path.basename(os.fspath(compare)))[0]
        out = base + ".png"
    return save_figure(fig, out)


# ------------------------------------------------------------ array helpers
def _axes(ax, n=1):
    if ax is not None:
        return ax.figure, ax
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8, 3.2), layout="constrained")
    return fig, fig.subplots()


def plot_coordinates(t, q, model, ax=None, **line):
    """Coordinates ``q`` (n, nq) (rad / m) of ``model`` against ``t`` (n,) s; angles in degrees.
    Rotational and translational coordinates go on separate axes (a second y axis). Returns the Figure."""
    from ..io import coordinate_motion_types

    fig, ax = _axes(ax)
    kinds = coordinate_motion_types(model)
    q = np.asarray(q)
    tr_ax = None
    for i, (c, k) in enumerate(zip(model.coordinate_names, kinds)):
        if k == "rotational":
            ax.plot(t, np.degrees(q[:, i]), label=c, **line)
        else:
            tr_ax = tr_ax or ax.twinx()
            tr_ax.plot(t, q[:, i], "--", label=c, **line)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("joint angle (deg)")
    if tr_ax is not None:
        tr_ax.set_ylabel("joint translation (m)")
        tr_ax.legend(fontsize=7, loc="lower right")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    return fig


def plot_joint_torques(t, tau, model, ax=None, **line):
    """Generalized forces ``tau`` (n, nq) against ``t`` s: moments (N·m) of rotational coordinates,
    forces (N, second y axis) of translational ones. Returns the Figure."""
    from ..io import coordinate_motion_types

    fig, ax = _axes(ax)
    tau = np.asarray(tau)
    f_ax = None
    for i, (c, k) in enumerate(zip(model.coordinate_names, coordinate_motion_types(model))):
        if k == "rotational":
            ax.plot(t, tau[:, i], label=c, **line)
        else:
            f_ax = f_ax or ax.twinx()
            f_ax.plot(t, tau[:, i], "--", label=c, **line)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("joint moment (N·m)")
    if f_ax is not None:
        f_ax.set_ylabel("generalized force (N)")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    return fig


def plot_muscles(t, values, names, quantity="force", ax=None, **line):
    """Muscle ``values`` (n, nm) against ``t`` s: ``quantity`` "force" (N), "length" (m) or
    "activation" (1), one line per muscle of ``names``. Returns the Figure."""
    units = {"force": "muscle force (N)", "length": "muscle length (m)", "activation": "activation (1)"}
    if quantity not in units:
        raise ValueError(f"unknown quantity {quantity!r}; use {', '.join(units)}")
    fig, ax = _axes(ax)
    values = np.asarray(values)
    for i, nm in enumerate(names):
        ax.plot(t, values[:, i], label=nm, **line)
    ax.set_xlabel("time (s)")
    ax.set_ylabel(units[quantity])
    ax.legend(fontsize=7, ncol=2 if len(names) > 6 else 1)
    ax.grid(alpha=0.3)
    return fig


def plot_comparison(t, a, b, names, unit, labels=("inertial", "massless"), t_b=None, ax=None):
    """Two runs overlaid: ``a`` (n, c) solid and ``b`` (m, c) dashed (at ``t_b``, default ``t``),
    their difference shaded; ``unit`` labels the y axis, e.g. ``"joint angle (deg)"``. Returns the Figure."""
    fig, ax = _axes(ax)
    a, b = np.asarray(a).reshape(len(t), -1), np.asarray(b)
    t_b = t if t_b is None else np.asarray(t_b)
    b = b.reshape(len(t_b), -1)
    for i, nm in enumerate(names):
        c = f"C{i % 10}"
        ax.plot(t, a[:, i], "-", color=c, label=f"{nm} ({labels[0]})")
        ax.plot(t_b, b[:, i], "--", color=c, label=f"{nm} ({labels[1]})")
        ax.fill_between(t, a[:, i], np.interp(t, t_b, b[:, i]), color=c, alpha=0.22, lw=0,
                        label="difference" if i == 0 else None)
    ax.set_xlabel("time (s)")
    ax.set_ylabel(unit)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    return fig
