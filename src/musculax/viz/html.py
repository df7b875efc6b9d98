"""``musculax export-html``: one self-contained HTML file that plays a motion in any browser, offline.

The page holds everything: the motion's evaluated geometry as base64 float32
arrays in a JSON block (body poses per frame, muscle paths, mass points,
colours), the bone and wrap-surface meshes, and the parts of three.js it uses
(``vendor/three-musculax.min.js``, MIT, bundled from the npm package ``three``
by ``tools/vendor_three.sh``) inlined in a ``<script>``. It loads nothing
(no server, no network, no module imports): open it from disk, mail it.
Controls: play / pause, time slider, speed, camera presets (front, side,
top; drag to orbit, wheel to zoom), per-muscle toggles, mass points, wrap
surfaces and bones on / off. Needs WebGL 2 (every current browser).
"""

from __future__ import annotations

import base64
import html as _html
import json
import os
from importlib import resources

import numpy as np

from ..atomic import write_atomic

#: cube-root scaling of the mass-point spheres: the heaviest point's radius as a fraction of the model's size
POINT_RADIUS = 0.0045
MUSCLE_RADIUS = 0.0035


def _b64(a, dtype):
    return base64.b64encode(np.ascontiguousarray(a, dtype=dtype).astype(np.dtype(dtype).newbyteorder("<")).tobytes()).decode()


def _asset(name):
    return resources.files("musculax.viz").joinpath(name).read_text(encoding="utf-8")


def scene_data(scene, camera="front", title=None):
    """The JSON-able dict that the player page reads (arrays base64, float32 / uint32 / uint8)."""
    fr = scene.frames
    model = scene.model
    n, nb = fr.n, model.nb
    poses = np.concatenate([fr.R.reshape(n, nb, 9), fr.p], -1)  # (n, nb, 12)
    pts = scene.bounds()
    lo, hi = pts.min(0), pts.max(0)
    size = float(np.linalg.norm(hi - lo))
    parts = []
    for part, is_wrap in [(q, False) for q in scene.parts] + [(q, True) for q in scene.wraps]:
        parts.append(dict(body=int(part.body), positions=_b64(part.vertices, np.float32),
                          indices=_b64(part.faces, np.uint32), color=[float(c) for c in part.color],
                          opacity=float(part.opacity), wrap=is_wrap))
    K = fr.points.shape[2] if fr.mass.size else 0
    data = dict(
        title=title if title is not None else (os.path.basename(scene.osim_path) if scene.osim_path else "musculax"),
        times=[float(t) for t in fr.t], n_bodies=nb, muscles=list(model.muscle_names), samples=int(fr.paths.shape[2]),
        points_per_muscle=int(K), poses=_b64(poses, np.float32), paths=_b64(fr.paths, np.float32),
        colors=_b64(np.round(np.clip(scene.colours, 0, 1) * 255), np.uint8), parts=parts,
        centre=[float(c) for c in (lo + hi) / 2], radius=size / 2, camera=camera,
        muscle_radius=MUSCLE_RADIUS * max(size, 0.3), point_radius=POINT_RADIUS * max(size, 0.3),
        box_corners=[[float(x), float(y), float(z)] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])],
    )
    if K:
        mass = np.asarray(fr.mass)
        data["points"] = _b64(fr.points, np.float32)
        data["point_scale"] = _b64(np.cbrt(mass / mass.max()) * (mass > 0), np.float32)
    if scene.colorbar is not None:
        label, cmap, vmin, vmax = scene.colorbar
        stops = np.round(np.asarray(cmap(np.linspace(0, 1, 9)))[:, :3] * 255).astype(int).tolist()
        data["colorbar"] = dict(label=label, vmin=float(vmin), vmax=float(vmax), stops=stops)
    return data


def page(scene, camera="front", title=None):
    """The player page (str) of a prepared :class:`~musculax.viz.animate.Scene`."""
    data = scene_data(scene, camera, title)
    # JSON inside <script>: no "</script>" or "<!--" can appear once "<" is escaped
    js = json.dumps(data, separators=(",", ":")).replace("<", "\\u003c")
    three = _asset("vendor/three-musculax.min.js")
    if "</script" in three.lower():  # pragma: no cover - checked when vendoring
        raise RuntimeError("the vendored three.js contains '</script'")
    tpl = _asset("templates/player.html")
    return (tpl.replace("__TITLE__", _html.escape(data["title"]))
               .replace("__DATA__", js)
               .replace("__THREE__", three))


def export_html(model, trajectory, out, *, geometry_path=(), fps=30.0, speed=1.0, camera="front", color_by="auto",
                max_triangles=60000, muscle_mass="physiological", title=None, progress=False):
    """Write the self-contained player page of ``model`` along ``trajectory`` to ``out`` (atomically).

    Arguments as :func:`musculax.viz.animate` (``fps``: frames stored per second of playback at
    1×; the page plays at the motion's own times). Returns ``out``.
    """
    from .animate import load_model, prepare

    out = os.fspath(out)
    folder = os.path.dirname(os.path.abspath(out))
    if not os.path.isdir(folder):
        raise FileNotFoundError(f"output folder does not exist: {folder}")
    model, path = load_model(model, muscle_mass)
    scene = prepare(model, trajectory, geometry_path=geometry_path, max_triangles=max_triangles, color_by=color_by,
                    fps=fps, speed=speed, progress=progress, osim_path=path)
    write_atomic(out, page(scene, camera, title))
    return out
