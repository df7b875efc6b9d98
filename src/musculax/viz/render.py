"""Software renderer on matplotlib's Agg canvas: no display, no GL, the same pixels on every machine.

Orthographic camera, fixed scale over the whole motion. Bones and wrap
surfaces are triangles shaded by their normals (two-sided Lambert), muscles
are screen-space ribbons, mass points discs whose *area* is proportional to
their mass; all of them are sorted back to front in one polygon collection
(painter's algorithm), so a muscle behind a bone is hidden by it. Fast
enough for a few thousand triangles per frame (meshes are decimated to a
budget first, see :func:`musculax.viz.geometry.body_parts`).
"""

from __future__ import annotations

import dataclasses

import numpy as np

#: camera presets: (screen right, screen up) world axes in OpenSim's frame (x anterior, y up, z right)
CAMERAS = {
    "front": ((0.0, 0.0, -1.0), (0.0, 1.0, 0.0)),  # facing the subject, from anterior
    "side": ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0)),  # from the subject's right (OpenSim's default view)
    "top": ((0.0, 0.0, 1.0), (1.0, 0.0, 0.0)),  # from above, anterior up
    "back": ((0.0, 0.0, 1.0), (0.0, 1.0, 0.0)),
}
BACKGROUND = (0.16, 0.17, 0.20)
MASS_POINT = (0.10, 0.10, 0.12)
RIM = (0.97, 0.97, 0.97)


def camera_axes(camera):
    """(3, 3) rows: screen right, screen up, towards the viewer, for a preset name or ``(azimuth°, elevation°)``.

    Azimuth is measured about +y from the side view (0°) towards the front view (90°), elevation up.
    """
    if isinstance(camera, str):
        if camera not in CAMERAS:
            raise ValueError(f"unknown camera {camera!r}; presets: {', '.join(CAMERAS)} (or (azimuth, elevation) degrees)")
        r, u = (np.asarray(v, float) for v in CAMERAS[camera])
    else:
        az, el = np.radians(np.asarray(camera, float).reshape(2))
        toward = np.array([np.sin(az) * np.cos(el), np.sin(el), np.cos(az) * np.cos(el)])
        r = np.cross([0.0, 1.0, 0.0], toward)
        r = r / np.linalg.norm(r) if np.linalg.norm(r) > 1e-9 else np.array([1.0, 0.0, 0.0])
        u = np.cross(toward, r)
    return np.stack([r, u, np.cross(r, u)])


@dataclasses.dataclass
class View:
    """Fixed window of a render: camera axes (3, 3), centre (2,) m and half-height (m) on screen, pixel size."""

    axes: np.ndarray
    centre: np.ndarray
    half_height: float
    width: int
    height: int

    @property
    def metres_per_pixel(self) -> float:
        return 2 * self.half_height / self.height

    def project(self, x):
        """Screen coordinates (…, 2) m and depth (…,) m (larger = nearer) of world points ``x`` (…, 3)."""
        c = np.asarray(x) @ self.axes.T
        return c[..., :2], c[..., 2]

    def to_pixels(self, s):
        """Screen coordinates (…, 2) m → pixel coordinates (…, 2), origin top left."""
        mpp = self.metres_per_pixel
        px = (s[..., 0] - self.centre[0]) / mpp + self.width / 2
        py = self.height / 2 - (s[..., 1] - self.centre[1]) / mpp
        return np.stack([px, py], -1)


def fit_view(points, camera="front", size=(480, 480), margin=0.08, half_height=None):
    """The :class:`View` that holds world ``points`` (…, 3) m with ``margin`` (fraction) around them.

    ``half_height`` (m): a fixed scale (half the visible height) instead of the fitted one.
    """
    axes = camera_axes(camera)
    s = np.asarray(points, float).reshape(-1, 3) @ axes.T
    lo, hi = s[:, :2].min(0), s[:, :2].max(0)
    centre = (lo + hi) / 2
    w, h = size
    if half_height is None:
        half = max((hi[1] - lo[1]) / 2, (hi[0] - lo[0]) / 2 * h / w, 1e-3) * (1 + 2 * margin)
    else:
        half = float(half_height)
    return View(axes, centre, half, int(w), int(h))


def _shade(tri, base, light):
    """Two-sided Lambert shading of triangles (F, 3, 3) world: RGB (F, 3)."""
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-15)
    lam = np.abs(n @ light)
    return np.clip(base * (0.38 + 0.62 * lam)[:, None], 0, 1)


def _ribbons(s, depth, width):
    """Screen-space quads (M, 4, 2) and depths (M,) of polylines ``s`` (m, S, 2) with ``depth`` (m, S)."""
    a, b = s[:, :-1], s[:, 1:]
    d = b - a
    L = np.linalg.norm(d, axis=-1, keepdims=True)
    e = np.where(L > 1e-12, d / np.maximum(L, 1e-12), 0.0)
    nrm = np.stack([-e[..., 1], e[..., 0]], -1) * (width / 2)
    a2, b2 = a - e * width * 0.45, b + e * width * 0.45  # overlap: no gaps at the bends
    quads = np.stack([a2 + nrm, b2 + nrm, b2 - nrm, a2 - nrm], -2)
    return quads.reshape(-1, 4, 2), ((depth[:, :-1] + depth[:, 1:]) / 2).reshape(-1)


_DISC = np.stack([np.cos(np.linspace(0, 2 * np.pi, 10, endpoint=False)),
                  np.sin(np.linspace(0, 2 * np.pi, 10, endpoint=False))], -1)
_DISC_QUADS = ([0, 1, 2, 3], [3, 4, 5, 6], [6, 7, 8, 9], [9, 0, 3, 6])


class Renderer:
    """Draws frames of a scene into RGB arrays (H, W, 3) uint8 on one reused Agg figure.

    ``parts``: :class:`~musculax.viz.geometry.Part` list (bones, wrap surfaces);
    ``view``: the fixed :class:`View`; ``muscle_width_px``, ``point_px`` (disc
    radius of the heaviest mass point, px); ``colorbar``: ``(label, cmap, vmin,
    vmax)`` or ``None``; ``title``: text at the top left.
    """

    def __init__(self, parts, view, muscle_width_px=3.0, point_px=4.5, colorbar=None, title="", dpi=100,
                 show_time=True):
        from matplotlib.backends.backend_agg import FigureCanvasAgg  # no pyplot: the user's backend is left alone
        from matplotlib.collections import PolyCollection
        from matplotlib.figure import Figure

        self.parts, self.view, self.show_time = parts, view, show_time
        self.muscle_width = muscle_width_px * view.metres_per_pixel
        self.point_r = point_px * view.metres_per_pixel
        w, h = view.width, view.height
        self.fig = Figure(figsize=(w / dpi, h / dpi), dpi=dpi, facecolor=BACKGROUND)
        self.canvas = FigureCanvasAgg(self.fig)
        ax = self.fig.add_axes((0, 0, 1, 1))
        ax.set_facecolor(BACKGROUND)
        ax.set_xlim(view.centre[0] - view.half_height * w / h, view.centre[0] + view.half_height * w / h)
        ax.set_ylim(view.centre[1] - view.half_height, view.centre[1] + view.half_height)
        ax.set_aspect("equal")
        ax.axis("off")
        self.ax = ax
        self.coll = PolyCollection([], closed=True, linewidths=0.35, antialiased=True)
        ax.add_collection(self.coll)
        self.text = ax.text(0.02, 0.975, title, transform=ax.transAxes, color="0.92", fontsize=9, va="top",
                            family="DejaVu Sans")
        self.time_text = ax.text(0.98, 0.025, "", transform=ax.transAxes, color="0.92", fontsize=9, va="bottom",
                                 ha="right", family="DejaVu Sans Mono")
        # light from the viewer's upper left, in world coordinates
        self.light = view.axes.T @ (np.array([-0.35, 0.45, 0.82]) / np.linalg.norm([-0.35, 0.45, 0.82]))
        self.base = [np.asarray(p.color, float) for p in parts]
        if colorbar is not None:
            import matplotlib.cm as cm
            from matplotlib.colors import Normalize

            label, cmap, vmin, vmax = colorbar
            cax = self.fig.add_axes((0.05, 0.895, 0.36, 0.02))
            cb = self.fig.colorbar(cm.ScalarMappable(Normalize(vmin, vmax), cmap), cax=cax, orientation="horizontal")
            cb.set_label(label, color="0.92", fontsize=7)
            cb.ax.tick_params(colors="0.92", labelsize=7)
            cb.outline.set_edgecolor("0.6")

    def frame(self, R, p, paths, muscle_rgb, points=None, point_mass=None, time=None, muscle_visible=None):
        """One frame: body poses ``R`` (nb, 3, 3), ``p`` (nb, 3); ``paths`` (nm, S, 3) m with
        ``muscle_rgb`` (nm, 3); mass points (nm, K, 3) with masses (nm, K) kg; ``time`` s.
        Returns RGB (H, W, 3) uint8."""
        view = self.view
        polys, depth, face, edge = [], [], [], []
        for part, base in zip(self.parts, self.base):
            x = part.vertices @ R[part.body].T + p[part.body]
            tri = x[part.faces]
            s, dz = view.project(tri)
            rgb = _shade(tri, base, self.light)
            rgba = np.concatenate([rgb, np.full((len(rgb), 1), part.opacity)], 1)
            polys.append(np.concatenate([s, s[:, -1:]], 1))  # as quads (last vertex twice): one array
            depth.append(dz.mean(1))
            face.append(rgba)
            edge.append(rgba if part.opacity >= 1 else np.zeros_like(rgba))
        if paths is not None and paths.size:
            keep = np.ones(len(paths), bool) if muscle_visible is None else np.asarray(muscle_visible, bool)
            s, dz = view.project(paths[keep])
            quads, qd = _ribbons(s, dz, self.muscle_width)
            S = paths.shape[1] - 1
            rgba = np.concatenate([np.repeat(np.asarray(muscle_rgb)[keep], S, 0), np.ones((len(quads), 1))], 1)
            polys.append(quads)
            depth.append(qd)
            face.append(rgba)
            edge.append(rgba)
            if points is not None and points.size and point_mass is not None and np.max(point_mass) > 0:
                pm = np.asarray(point_mass)[keep].reshape(-1)
                s, dz = view.project(points[keep].reshape(-1, 3))
                on = pm > 0
                r = np.maximum(self.point_r * np.sqrt(pm[on] / np.max(point_mass)), 1.2 * view.metres_per_pixel)
                mpp = view.metres_per_pixel
                # a light rim (a disc 1 px larger, drawn just behind) keeps dark dots visible on dark muscles
                for rr, col, bias in ((r + 0.8 * mpp, RIM, 1.0), (r, MASS_POINT, 1.01)):
                    disc = s[on][:, None, :] + rr[:, None, None] * _DISC[None]
                    rgba = np.tile(np.r_[col, 1.0], (int(on.sum()), 1))
                    for idx in _DISC_QUADS:  # a decagon as four quads: every polygon has 4 vertices
                        polys.append(disc[:, idx])
                        depth.append(dz[on] + bias * self.muscle_width)  # in front of their own muscle
                        face.append(rgba)
                        edge.append(rgba)
        P = np.concatenate(polys)
        order = np.argsort(np.concatenate(depth), kind="stable")
        self.coll.set_verts(P[order])
        self.coll.set_facecolor(np.concatenate(face)[order])
        self.coll.set_edgecolor(np.concatenate(edge)[order])
        self.time_text.set_text("" if time is None or not self.show_time else f"t = {time:6.3f} s")
        self.canvas.draw()
        return np.asarray(self.canvas.buffer_rgba())[..., :3].copy()

    def close(self):
        self.fig.clear()
