"""Bone geometry of OpenSim models: which meshes a model names, where OpenSim finds them, reading them.

:func:`model_visuals` reads the ``.osim`` XML (defusedxml, like the loader:
no DTD entities, no external references) for every ``<Mesh>`` (OpenSim 4:
``attached_geometry`` of a body, ground or offset frame, with
``scale_factors``, ``Appearance`` colour / opacity / visibility) and every
3.x ``DisplayGeometry`` / ``geometry_files`` entry, plus the analytic
``Sphere``, ``Brick``, ``Cylinder`` and ``Ellipsoid`` geometries, and
resolves each to a body and a fixed transform in that body's frame.

Mesh files are looked up as OpenSim 4 does (``ModelVisualizer::findGeometryFile``):
an absolute name as is, then the model's folder, its ``Geometry/`` subfolder,
then each user-given folder (``geometry_path``). They are read with VTK
(``vtkXMLPolyDataReader`` for ``.vtp``, VTK's STL and OBJ readers), the
reference reader of VTK's own XML format (ascii, binary, appended and
compressed data all occur in OpenSim's mesh collection); meshio reads ``.vtu``
but not ``.vtp``, and pyvista would only wrap the same VTK reader.

A body whose meshes are all missing or unreadable is drawn as a simple shape
between its joint centres (:func:`fallback_shape`); the problems are reported
in one :class:`VizWarning` per model load.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import os
import warnings

import numpy as np

#: colour of bones whose file colour is OpenSim's default white (ivory reads better when shaded)
BONE = (0.90, 0.87, 0.78)
MESH_SUFFIXES = (".vtp", ".stl", ".obj")


class VizWarning(UserWarning):
    """Something the visualisation could not draw as the model asks (a missing or unreadable mesh)."""


class MeshError(ValueError):
    """A mesh file that exists but cannot be read as a triangle mesh."""


@dataclasses.dataclass
class Visual:
    """One piece of geometry fixed on a body.

    ``body``: body name (``"ground"`` for ground); ``R`` (3, 3), ``p`` (3,) m:
    the geometry's frame in the body frame; ``scale`` (3,): per-axis scale
    factors applied before ``R, p``; ``kind``: ``"mesh"`` (``file``: the name
    in the model) or an analytic shape (``"sphere"``, ``"brick"``,
    ``"cylinder"``, ``"ellipsoid"``, sizes m in ``size``); ``color`` RGB in
    [0, 1], ``opacity`` in [0, 1].
    """

    body: str
    kind: str
    R: np.ndarray
    p: np.ndarray
    scale: np.ndarray
    color: tuple = BONE
    opacity: float = 1.0
    file: str | None = None
    size: tuple = ()
    name: str = ""


@dataclasses.dataclass
class Part:
    """A triangle mesh in body coordinates, ready to draw.

    ``body``: index into ``model.body_names``; ``vertices`` (V, 3) m in the
    body frame; ``faces`` (F, 3) int; ``color`` RGB; ``opacity``; ``label``
    (mesh file or shape); ``fallback``: drawn in place of a missing mesh.
    """

    body: int
    vertices: np.ndarray
    faces: np.ndarray
    color: tuple
    opacity: float
    label: str
    fallback: bool = False


# ------------------------------------------------------------------ XML
def _euler_xyz(a):
    """Body-fixed X-Y-Z rotation (OpenSim's ``orientation`` / ``xyz_body_rotation``), (3, 3)."""
    R = np.eye(3)
    for k, ang in enumerate(a):
        c, s = math.cos(ang), math.sin(ang)
        i, j = [(1, 2), (2, 0), (0, 1)][k]
        Rk = np.eye(3)
        Rk[i, i], Rk[i, j], Rk[j, i], Rk[j, j] = c, -s, s, c
        R = R @ Rk
    return R


def _floats(el, tag, n, default):
    c = el.find(tag)
    if c is None or not (c.text or "").strip():
        return np.asarray(default, float)
    try:
        v = np.array([float(x) for x in c.text.split()])
    except ValueError:
        return np.asarray(default, float)
    return v if v.size == n and np.all(np.isfinite(v)) else np.asarray(default, float)


def _text(el, tag):
    c = el.find(tag)
    return None if c is None or c.text is None else c.text.strip()


def _join(owner, ref):
    out = [] if ref.startswith("/") else [s for s in owner.split("/") if s]
    for s in ref.split("/"):
        if s in ("", "."):
            continue
        if s == "..":
            out = out[:-1]
        else:
            out.append(s)
    return "/" + "/".join(out)


def _parse(path):
    """The XML root, read with defusedxml (as :mod:`musculax.io.osim` does); ``ModelError`` if unreadable."""
    import xml.etree.ElementTree as ET

    from defusedxml import DefusedXmlException
    from defusedxml.ElementTree import parse

    from ..errors import ModelError

    try:
        return parse(os.fspath(path), forbid_dtd=False, forbid_entities=True, forbid_external=True).getroot()
    except FileNotFoundError:
        raise ModelError(f"model file not found: {os.fspath(path)}") from None
    except OSError as e:
        raise ModelError(f"cannot read model file {os.fspath(path)}: {e.strerror or e}") from None
    except ET.ParseError as e:
        raise ModelError(f"{os.fspath(path)}: malformed XML: {e}") from None
    except DefusedXmlException as e:
        raise ModelError(f"{os.fspath(path)}: refused unsafe XML ({type(e).__name__})") from None


class _FrameTable:
    """Component paths of bodies, ground and offset frames → (body, R, p) (X_body_frame)."""

    def __init__(self, root, parent):
        self.parent = parent
        self.entries = {}
        self.by_name = {}
        for el in root.iter():
            if el.tag in ("Body", "Ground") or el.tag == "PhysicalOffsetFrame":
                self.entries[self.path(el)] = el
                self.by_name.setdefault(el.get("name"), []).append(self.path(el))

    def path(self, el):
        parts, e = [], el
        while e is not None and e.tag not in ("Model", "OpenSimDocument"):
            nm = e.get("name")
            if nm and e.tag != "objects":
                parts.append(nm)
            elif e.tag.endswith("Set") or e.tag in ("components", "frames"):
                parts.append(e.tag.lower() if e.tag.endswith("Set") else None)
            e = self.parent.get(e)
        return "/" + "/".join(p for p in reversed(parts) if p)

    def lookup(self, ref, owner):
        p = _join(owner, ref)
        if p in self.entries:
            return p
        hits = self.by_name.get(ref.rstrip("/").split("/")[-1], [])
        return hits[0] if len(hits) == 1 else None

    def resolve(self, path, depth=0):
        el = self.entries[path]
        if el.tag == "Ground" or (el.tag == "Body" and el.get("name") == "ground"):
            return "ground", np.eye(3), np.zeros(3)
        if el.tag == "Body":
            return el.get("name"), np.eye(3), np.zeros(3)
        ref = _text(el, "socket_parent")
        par = self.lookup(ref, path) if ref else None
        if par is None or depth > 32:
            return None
        up = self.resolve(par, depth + 1)
        if up is None:
            return None
        body, R0, p0 = up
        t = _floats(el, "translation", 3, (0, 0, 0))
        o = _floats(el, "orientation", 3, (0, 0, 0))
        return body, R0 @ _euler_xyz(o), R0 @ t + p0


def _appearance(el):
    app = el.find("Appearance")
    color, opacity, visible = (1.0, 1.0, 1.0), 1.0, True
    if app is not None:
        color = tuple(float(c) for c in _floats(app, "color", 3, color))
        opacity = float(_floats(app, "opacity", 1, [1.0])[0])
        v = (_text(app, "visible") or "true").lower()
        visible = v not in ("false", "0")
        rep = _text(app, "representation")
        visible = visible and rep != "0"  # OpenSim: 0 hide, 1 points, 2 wire, 3 shaded
    if np.allclose(color, 1.0):
        color = BONE
    return color, min(max(opacity, 0.0), 1.0), visible


def model_visuals(path):
    """Every drawable geometry that the ``.osim`` file ``path`` names: a list of :class:`Visual`.

    Raises :class:`~musculax.ModelError` for a missing or malformed file.
    """
    root = _parse(path)
    parent = {c: p for p in root.iter() for c in p}
    frames = _FrameTable(root, parent)
    out = []
    shapes = {"Sphere": "sphere", "Brick": "brick", "Cylinder": "cylinder", "Ellipsoid": "ellipsoid"}
    for ag in root.iter("attached_geometry"):  # OpenSim 4
        owner = parent.get(ag)
        if owner is None or frames.path(owner) not in frames.entries:
            continue
        opath = frames.path(owner)
        for g in ag:
            kind = "mesh" if g.tag == "Mesh" else shapes.get(g.tag)
            if kind is None:
                continue
            ref = _text(g, "socket_frame") or ".."
            fpath = frames.lookup(ref, f"{opath}/{g.get('name') or 'geometry'}")
            res = frames.resolve(fpath) if fpath else None
            if res is None:
                continue
            color, opacity, visible = _appearance(g)
            if not visible:
                continue
            body, R, p = res
            scale = _floats(g, "scale_factors", 3, (1, 1, 1))
            size = ()
            if kind == "sphere":
                size = (float(_floats(g, "radius", 1, [0.01])[0]),)
            elif kind == "brick":
                size = tuple(_floats(g, "half_lengths", 3, (0.01, 0.01, 0.01)))
            elif kind == "cylinder":
                size = (float(_floats(g, "radius", 1, [0.01])[0]), float(_floats(g, "half_height", 1, [0.01])[0]))
            elif kind == "ellipsoid":
                size = tuple(_floats(g, "radii", 3, (0.01, 0.01, 0.01)))
            file = _text(g, "mesh_file") if kind == "mesh" else None
            if kind == "mesh" and not file:
                continue
            out.append(Visual(body, kind, R, p, scale, color, opacity, file, size, g.get("name") or ""))
    for b in root.iter("Body"):  # OpenSim 3.x: VisibleObject on the body
        vo = b.find("VisibleObject")
        if vo is None:
            continue
        body = "ground" if b.get("name") == "ground" else b.get("name")
        s0 = _floats(vo, "scale_factors", 3, (1, 1, 1))
        T0 = _floats(vo, "transform", 6, (0, 0, 0, 0, 0, 0))
        R0, p0 = _euler_xyz(T0[:3]), T0[3:]
        items = []
        for dg in vo.iter("DisplayGeometry"):
            f = _text(dg, "geometry_file")
            if f:
                T = _floats(dg, "transform", 6, (0, 0, 0, 0, 0, 0))
                items.append((f, _euler_xyz(T[:3]), T[3:], _floats(dg, "scale_factors", 3, (1, 1, 1)),
                              tuple(_floats(dg, "color", 3, (1, 1, 1))), float(_floats(dg, "opacity", 1, [1])[0])))
        for f in (_text(vo, "geometry_files") or "").split():
            items.append((f, np.eye(3), np.zeros(3), np.ones(3), (1.0, 1.0, 1.0), 1.0))
        for f, R, p, s, col, op in items:
            col = BONE if np.allclose(col, 1.0) else col
            out.append(Visual(body, "mesh", R0 @ R, R0 @ p + p0, s0 * s, col, op, f, (), f))
    return out


# ------------------------------------------------------------------ files
def find_mesh(name, model_dir, geometry_path=()):
    """Where OpenSim would find mesh file ``name``: the path, or ``None`` (and the folders searched)."""
    if os.path.isabs(name):
        return (name if os.path.isfile(name) else None), [os.path.dirname(name)]
    dirs = [model_dir, os.path.join(model_dir, "Geometry")] + [os.fspath(d) for d in geometry_path]
    for d in dirs:
        cand = os.path.join(d, name)
        if os.path.isfile(cand):
            return cand, dirs
    return None, dirs


def _vtk_quiet():
    """Context that keeps VTK's own error printing off stderr (errors are raised as :class:`MeshError`)."""
    import contextlib

    from vtkmodules.vtkCommonCore import vtkObject

    @contextlib.contextmanager
    def quiet():
        prev = vtkObject.GetGlobalWarningDisplay()
        vtkObject.GlobalWarningDisplayOff()
        try:
            yield
        finally:
            vtkObject.SetGlobalWarningDisplay(prev)

    return quiet()


@functools.lru_cache(maxsize=512)
def _read_cached(path, mtime_ns, size):
    del mtime_ns, size  # cache key only: a changed file is read again
    try:
        from vtkmodules.util.numpy_support import vtk_to_numpy
        from vtkmodules.vtkFiltersCore import vtkTriangleFilter
        from vtkmodules.vtkIOGeometry import vtkOBJReader, vtkSTLReader
        from vtkmodules.vtkIOXML import vtkXMLPolyDataReader
    except ImportError:
        raise MeshError("reading mesh files needs VTK: pip install 'musculax[viz]'") from None
    ext = os.path.splitext(path)[1].lower()
    if ext == ".vtp":
        with open(path, "rb") as f:
            head = f.read(512)
        if b"<VTKFile" not in head or b"PolyData" not in head:
            raise MeshError(f"cannot read mesh {path}: not a VTK XML PolyData file")
        reader = vtkXMLPolyDataReader()
    elif ext == ".stl":
        reader = vtkSTLReader()
    elif ext == ".obj":
        reader = vtkOBJReader()
    else:
        raise MeshError(f"cannot read mesh {path}: unsupported format {ext or '(none)'} "
                        f"(supported: {', '.join(MESH_SUFFIXES)})")
    errors = []
    reader.AddObserver("ErrorEvent", lambda *_: errors.append(1))
    reader.SetFileName(path)
    with _vtk_quiet():
        reader.Update()
        tri = vtkTriangleFilter()
        tri.SetInputConnection(reader.GetOutputPort())
        tri.PassLinesOff()
        tri.PassVertsOff()
        tri.Update()
    pd = tri.GetOutput()
    if errors or pd.GetNumberOfPoints() == 0 or pd.GetNumberOfPolys() == 0:
        raise MeshError(f"cannot read mesh {path}: VTK found no triangles (damaged or not a mesh file)")
    pts = vtk_to_numpy(pd.GetPoints().GetData()).astype(float)
    conn = vtk_to_numpy(pd.GetPolys().GetConnectivityArray()).astype(np.int64)
    faces = conn.reshape(-1, 3)
    if not np.all(np.isfinite(pts)):
        raise MeshError(f"cannot read mesh {path}: non-finite vertex coordinates")
    pts.flags.writeable = False
    faces.flags.writeable = False
    return pts, faces


def read_mesh(path):
    """Vertices (V, 3) (file units: m for OpenSim's meshes) and triangles (F, 3) of a mesh file.

    Raises :class:`MeshError` (one line naming the file and the reason) for an unreadable file.
    """
    path = os.path.abspath(os.fspath(path))
    try:
        st = os.stat(path)
    except OSError as e:
        raise MeshError(f"cannot read mesh {path}: {e.strerror}") from None
    return _read_cached(path, st.st_mtime_ns, st.st_size)


def decimate(vertices, faces, fraction):
    """The mesh with about ``fraction`` of its triangles (VTK's quadric decimation); ``fraction ≥ 1`` keeps it."""
    if fraction >= 1.0 or len(faces) < 64:
        return vertices, faces
    from vtkmodules.util.numpy_support import numpy_to_vtk, numpy_to_vtkIdTypeArray, vtk_to_numpy
    from vtkmodules.vtkCommonCore import vtkPoints
    from vtkmodules.vtkCommonDataModel import vtkCellArray, vtkPolyData
    from vtkmodules.vtkFiltersCore import vtkQuadricDecimation

    pd = vtkPolyData()
    pts = vtkPoints()
    pts.SetData(numpy_to_vtk(np.ascontiguousarray(vertices, float), deep=True))
    pd.SetPoints(pts)
    cells = vtkCellArray()
    offsets = np.arange(0, 3 * len(faces) + 1, 3, dtype=np.int64)
    cells.SetData(numpy_to_vtkIdTypeArray(offsets, deep=True),
                  numpy_to_vtkIdTypeArray(np.ascontiguousarray(faces, np.int64).ravel(), deep=True))
    pd.SetPolys(cells)
    dec = vtkQuadricDecimation()
    dec.SetInputData(pd)
    dec.SetTargetReduction(float(np.clip(1.0 - fraction, 0.0, 0.98)))
    with _vtk_quiet():
        dec.Update()
    out = dec.GetOutput()
    if out.GetNumberOfPolys() == 0:
        return vertices, faces
    v = vtk_to_numpy(out.GetPoints().GetData()).astype(float)
    f = vtk_to_numpy(out.GetPolys().GetConnectivityArray()).astype(np.int64).reshape(-1, 3)
    return v, f


# ------------------------------------------------------------------ shapes
def uv_sphere(radii=(1.0, 1.0, 1.0), n_lat=8, n_lon=12):
    """Ellipsoid surface (semi-axes ``radii``, m) centred at the origin: vertices (V, 3), faces (F, 3)."""
    th = np.linspace(0, np.pi, n_lat + 1)[1:-1]
    ph = np.linspace(0, 2 * np.pi, n_lon, endpoint=False)
    T, P = np.meshgrid(th, ph, indexing="ij")
    ring = np.stack([np.sin(T) * np.cos(P), np.cos(T), np.sin(T) * np.sin(P)], -1).reshape(-1, 3)
    v = np.vstack([[0, 1, 0], ring, [0, -1, 0]]) * np.asarray(radii, float)
    f = []
    for j in range(n_lon):
        f.append((0, 1 + (j + 1) % n_lon, 1 + j))
    for i in range(n_lat - 2):
        for j in range(n_lon):
            a, b = 1 + i * n_lon + j, 1 + i * n_lon + (j + 1) % n_lon
            f += [(a, b, b + n_lon), (a, b + n_lon, a + n_lon)]
    last = len(v) - 1
    base = 1 + (n_lat - 2) * n_lon
    for j in range(n_lon):
        f.append((last, base + j, base + (j + 1) % n_lon))
    return v, np.asarray(f, np.int64)


def tube(a, b, radius, n=10, caps=True, radius_b=None):
    """Closed (or open, ``caps=False``) cylinder from point ``a`` to ``b`` (m) of ``radius`` (m)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    d = b - a
    L = np.linalg.norm(d)
    e = d / L if L > 0 else np.array([0.0, 1.0, 0.0])
    u = np.cross(e, [1.0, 0, 0] if abs(e[0]) < 0.9 else [0, 1.0, 0])
    u /= np.linalg.norm(u)
    w = np.cross(e, u)
    ang = np.linspace(0, 2 * np.pi, n, endpoint=False)
    ring = np.cos(ang)[:, None] * u + np.sin(ang)[:, None] * w
    rb = radius if radius_b is None else radius_b
    v = np.vstack([a + radius * ring, b + rb * ring])
    f = []
    for j in range(n):
        k = (j + 1) % n
        f += [(j, k, n + k), (j, n + k, n + j)]
    if caps:
        v = np.vstack([v, a, b])
        ca, cb = 2 * n, 2 * n + 1
        for j in range(n):
            k = (j + 1) % n
            f += [(ca, k, j), (cb, n + j, n + k)]
    return v, np.asarray(f, np.int64)


def brick(half):
    """Box of half-lengths ``half`` (3,) m centred at the origin."""
    hx, hy, hz = half
    v = np.array([[x, y, z] for x in (-hx, hx) for y in (-hy, hy) for z in (-hz, hz)], float)
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    f = [(a, b, c) for a, b, c, d in quads] + [(a, c, d) for a, b, c, d in quads]
    return v, np.asarray(f, np.int64)


def shape_mesh(vis: Visual):
    """Vertices and faces of an analytic :class:`Visual` in its own frame (before scale, R, p)."""
    if vis.kind == "sphere":
        return uv_sphere((vis.size[0],) * 3)
    if vis.kind == "ellipsoid":
        return uv_sphere(vis.size)
    if vis.kind == "brick":
        return brick(vis.size)
    if vis.kind == "cylinder":  # OpenSim's Cylinder: axis y, half_height
        r, h = vis.size
        return tube((0, -h, 0), (0, h, 0), r, n=16)
    raise ValueError(vis.kind)


def joint_centres(model):
    """Per body: its own joint centre and its children's joint centres, all (3,) m in the body's frame."""
    par = list(model.parent_tuple)
    pf = np.asarray(model.parent_frame_p)
    cf = np.asarray(model.child_frame_p)
    own = {b: cf[b] for b in range(1, model.nb)}
    kids = {b: [pf[c] for c in range(1, model.nb) if par[c] == b] for b in range(model.nb)}
    return own, kids


def fallback_shape(model, body):
    """A simple bone for body index ``body``: tapered rods from its joint centre to each child's joint centre.

    A body without children gets one rod from its joint centre to its farthest muscle attachment
    or twice its centre of mass, whichever is farther; the rod's radius is 3.5 % of its length (3–15 mm),
    thin enough not to hide the muscles that run along the bone.
    Returns vertices (V, 3) m in the body frame and faces (F, 3), or ``None`` when nothing is known.
    """
    own, kids = joint_centres(model)
    start = own.get(body, np.zeros(3))
    ends = list(kids[body])
    if not ends:
        pb = np.asarray(model.path_body)
        mask = np.asarray(model.path_mask).astype(bool) & (pb == body)
        pts = np.asarray(model.path_location)[mask]
        com = np.asarray(model.body_com)[body]
        cands = [start + 2 * (com - start)]  # a uniform rod has its centre of mass half way
        if len(pts):
            cands.append(pts[np.argmax(np.linalg.norm(pts - start, axis=1))])
        far = max(cands, key=lambda e: float(np.linalg.norm(e - start)))
        ends = [far] if np.linalg.norm(far - start) > 1e-3 else []
    vs, fs, n = [], [], 0
    for e in ends:
        L = float(np.linalg.norm(np.asarray(e) - start))
        if L < 1e-3:
            continue
        r = float(np.clip(0.035 * L, 0.003, 0.015))
        v, f = tube(start, e, r, n=10, radius_b=0.6 * r)
        vs.append(v)
        fs.append(f + n)
        n += len(v)
        sv, sf = uv_sphere((1.1 * r,) * 3, 6, 10)  # the joint: a ball at the rod's start
        vs.append(sv + start)
        fs.append(sf + n)
        n += len(sv)
    if not vs:
        return None
    return np.vstack(vs), np.vstack(fs)


def _budget(meshes, max_triangles, floor=40):
    """Triangles to keep per mesh so that all together have about ``max_triangles``.

    Shared in proportion to each mesh's size (bounding-box diagonal squared, a proxy for its area
    on screen), never more than it has nor fewer than ``floor``: a wrist bone needs fewer
    triangles than the humerus to look the same.
    """
    counts = np.array([len(f) for _, f in meshes], float)
    if not max_triangles or counts.sum() <= max_triangles:
        return counts
    area = np.array([np.sum((v.max(0) - v.min(0)) ** 2) for v, _ in meshes]) + 1e-12
    keep = np.minimum(counts, np.maximum(np.minimum(counts, floor), max_triangles * area / area.sum()))
    for _ in range(4):  # hand the share of the meshes that were capped at their own size to the others
        spare = max_triangles - keep.sum()
        free = keep < counts
        if spare <= 1 or not free.any():
            break
        keep[free] = np.minimum(counts[free], keep[free] + spare * area[free] / area[free].sum())
    return keep


def _transform(vis, v):
    return (np.asarray(v) * vis.scale) @ vis.R.T + vis.p


def body_parts(model, osim_path=None, geometry_path=(), max_triangles=None, warn=True):
    """Drawable :class:`Part` s of ``model``: its meshes (from ``osim_path``) or fallback shapes.

    ``geometry_path``: extra folders to search for meshes (after the model's folder and its
    ``Geometry/``). ``max_triangles``: decimate the meshes (VTK) to about this many triangles
    in all (``None``: keep them). Missing and unreadable meshes are reported in one
    :class:`VizWarning` each kind (``warn=False``: silent); a body that lost a mesh also gets
    :func:`fallback_shape` (a body the file puts no geometry on stays undrawn, as in OpenSim). Models built in Python (no ``osim_path``) get fallback shapes.
    """
    names = list(model.body_names)
    parts, missing, bad, covered, lost = [], [], [], set(), set()
    had_mesh = set()
    if osim_path is not None:
        model_dir = os.path.dirname(os.path.abspath(os.fspath(osim_path)))
        searched = None
        loaded = []
        for vis in model_visuals(osim_path):
            if vis.body not in names:
                continue
            b = names.index(vis.body)
            if vis.kind != "mesh":
                v, f = shape_mesh(vis)
                parts.append(Part(b, _transform(vis, v), f, vis.color, vis.opacity, vis.kind))
                covered.add(b)
                continue
            had_mesh.add(b)
            path, dirs = find_mesh(vis.file, model_dir, geometry_path)
            searched = searched or dirs
            if path is None:
                missing.append((vis.file, vis.body))
                continue
            try:
                v, f = read_mesh(path)
            except MeshError as e:
                bad.append((str(e), vis.body))
                continue
            loaded.append((b, vis, v, f))
        for (b, vis, v, f), keep in zip(loaded, _budget([(_transform(vis, v), f) for _, vis, v, f in loaded],
                                                        max_triangles)):
            v, f = decimate(v, f, keep / len(f))
            parts.append(Part(b, _transform(vis, v), f, vis.color, vis.opacity, vis.file))
            covered.add(b)
        # a body that lost a mesh gets the simple shape too (the lost one may be its main bone)
        lost = {names.index(bb) for _, bb in missing + bad}
        covered -= lost
        if warn and missing:
            files = ", ".join(sorted({m for m, _ in missing}))
            bodies = sorted({bb for _, bb in missing})
            warnings.warn(VizWarning(
                f"{len({m for m, _ in missing})} mesh file(s) not found (searched {', '.join(searched)}): {files}"
                + (f"; drawing simple shapes for {', '.join(bodies)}" if bodies else "")), stacklevel=2)
        if warn and bad:
            bodies = sorted({bb for _, bb in bad})
            warnings.warn(VizWarning("; ".join(sorted({m for m, _ in bad}))
                                     + (f"; drawing simple shapes for {', '.join(bodies)}" if bodies else "")),
                          stacklevel=2)
    for b in range(model.nb):
        if b in covered or (b == 0 and b not in had_mesh):
            continue  # ground is drawn only from its own meshes (or their stand-in when they are missing)
        if osim_path is not None and b not in lost:
            continue  # a body the file draws nothing on stays undrawn, as in OpenSim
        sh = fallback_shape(model, b)
        if sh is not None:
            parts.append(Part(b, sh[0], sh[1], BONE, 1.0, "fallback", fallback=True))
    return parts


def wrap_parts(model):
    """Translucent meshes of the model's wrap surfaces (each drawn once), in body coordinates.

    Returns a list of :class:`Part` (cylinders of their length, or 4 radii when infinite;
    spheres; ellipsoids) coloured light blue, opacity 0.3.
    """
    parts, seen = [], []
    wb = np.asarray(model.wrap_body)
    wf = np.asarray(model.wrap_frame)
    wd = np.asarray(model.wrap_dims)
    for kinds, _quad, _mode, idx in model.wrap_groups:
        for i in idx:
            for w, kind in enumerate(kinds):
                key = (kind, int(wb[i, w]), tuple(np.round(wf[i, w].ravel(), 9)), tuple(np.round(wd[i, w], 9)))
                if key in seen:
                    continue
                seen.append(key)
                o = wf[i, w, 0]
                R = (wf[i, w, 1:] - o).T  # columns: the surface's axes in the body frame
                if kind == "cylinder":
                    r, L = wd[i, w, 0], wd[i, w, 1]
                    L = 4 * r if not np.isfinite(L) else L
                    v, f = tube((0, 0, -L / 2), (0, 0, L / 2), r, n=20)
                elif kind == "sphere":
                    v, f = uv_sphere((wd[i, w, 0],) * 3, 10, 16)
                else:
                    v, f = uv_sphere(wd[i, w], 10, 16)
                parts.append(Part(int(wb[i, w]), v @ R.T + o, f, (0.45, 0.70, 0.95), 0.3, f"wrap {kind}"))
    return parts
