"""Animations (MP4, GIF) and stills (PNG) of a model along a motion, rendered headless.

:func:`animate` is ``musculax animate``: bones (meshes or fallback shapes),
muscle paths through their wrapped arcs, mass points as dots whose area is
proportional to their mass, translucent wrap surfaces, muscles coloured by
activation or tendon force when the result has them (else by length change
from the first frame). Rendering is matplotlib's Agg canvas
(:mod:`musculax.viz.render`), so it needs neither a display nor GL; MP4 is
encoded by the ffmpeg binary that the ``imageio-ffmpeg`` wheel ships, GIF and
PNG by Pillow. Outputs are written atomically.
"""

from __future__ import annotations

import io as _io
import os
import sys
import tempfile
import warnings

import numpy as np

from ..errors import ModelError, MotionError
from ..atomic import write_atomic
from .geometry import body_parts, wrap_parts
from .render import Renderer, fit_view
from .results import MUSCLE_COLUMNS, Motion, as_motion
from .scene import evaluate

FORMATS = (".mp4", ".gif", ".png")
MUSCLE_RED = (0.80, 0.12, 0.10)
UNCOLOURED = (0.62, 0.62, 0.62)


def check_output(out):
    """Refuse an output path whose folder is missing or whose suffix is not a known format (one message)."""
    out = os.fspath(out)
    ext = os.path.splitext(out)[1].lower()
    if ext not in FORMATS:
        raise ValueError(f"output {out!r}: unknown format {ext or '(no suffix)'}; use one of {', '.join(FORMATS)}")
    folder = os.path.dirname(os.path.abspath(out))
    if not os.path.isdir(folder):
        raise FileNotFoundError(f"output folder does not exist: {folder}")
    return out, ext


def load_model(model, muscle_mass="physiological"):
    """``(model, osim_path)`` from a :class:`~musculax.Model` (no file) or an ``.osim`` path (loaded
    with ``muscle_mass``: ``None`` massless, ``"physiological"``, a dict, or ``{"fraction": f}``)."""
    if isinstance(model, (str, os.PathLike)):
        from ..io import load_osim

        path = os.fspath(model)
        if not os.path.isfile(path):
            raise ModelError(f"model file not found: {path}")
        kw = dict(muscle_mass) if isinstance(muscle_mass, dict) and "fraction" in muscle_mass else {"muscle_mass": muscle_mass}
        return load_osim(path, **kw), path
    return model, None


def muscle_colours(model, frames, motion, color_by="auto"):
    """Per-frame muscle colours (n, nm, 3) and the colour bar ``(label, cmap, vmin, vmax)`` or ``None``.

    ``color_by``: ``"auto"`` (activation, else tendon force, else length change), ``"activation"``,
    ``"tendon_force"``, ``"length"`` (change from the first frame, mm) or ``"none"`` (OpenSim red).
    """
    import matplotlib

    n, nm = frames.n, frames.paths.shape[1]
    if color_by == "auto":
        color_by = next((k for k in MUSCLE_COLUMNS if k in motion.muscle), "length")
    if color_by == "none" or nm == 0:
        return np.broadcast_to(np.asarray(MUSCLE_RED), (n, nm, 3)), None
    cmap = matplotlib.colormaps["coolwarm"]
    if color_by in MUSCLE_COLUMNS:
        if color_by not in motion.muscle:
            raise MotionError(f"the result has no {MUSCLE_COLUMNS[color_by][0]} columns "
                              f"(looked for e.g. {MUSCLE_COLUMNS[color_by][2][0].format(m=model.muscle_names[0])})")
        v = motion.muscle[color_by]
        label, unit, _ = MUSCLE_COLUMNS[color_by]
        lo, hi = (0.0, 1.0) if color_by == "activation" else (0.0, float(np.nanmax(v)) if np.any(np.isfinite(v)) else 1.0)
        label = f"{label} ({unit})" if unit else label
    elif color_by == "length":
        L = np.linalg.norm(np.diff(frames.paths, axis=2), axis=-1).sum(-1)  # (n, nm) m, the drawn polyline
        v = (L - L[:1]) * 1e3
        m = float(np.max(np.abs(v))) or 1.0
        lo, hi, label = -m, m, "length change from t0 (mm)"
    else:
        raise ValueError(f"unknown color_by {color_by!r}; use auto, activation, tendon_force, length or none")
    hi = hi if hi > lo else lo + 1.0
    rgb = cmap(np.clip((v - lo) / (hi - lo), 0, 1))[..., :3]
    rgb[~np.isfinite(v)] = UNCOLOURED
    return rgb, (label, cmap, lo, hi)


def _bounds_points(parts, frames, every=1):
    """World points that bound the drawing over the motion: part bounding-box corners, paths, mass points."""
    pts = []
    for part in parts:
        lo, hi = part.vertices.min(0), part.vertices.max(0)
        corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
        R, p = frames.R[::every, part.body], frames.p[::every, part.body]
        pts.append(np.einsum("nij,kj->nki", R, corners) + p[:, None])
    pts.append(frames.paths[::every].reshape(-1, 3))
    return np.concatenate([x.reshape(-1, 3) for x in pts])


class Scene:
    """A model ready to draw: its parts (bones, wrap surfaces) and the motion evaluated frame by frame.

    Built by :func:`prepare`; used by :func:`animate`, the HTML export and the viewer.
    """

    def __init__(self, model, osim_path, parts, wraps, motion, frames, colours, colorbar):
        self.model, self.osim_path = model, osim_path
        self.parts, self.wraps = parts, wraps
        self.motion, self.frames = motion, frames
        self.colours, self.colorbar = colours, colorbar

    def bounds(self):
        """World points (k, 3) m bounding everything drawn over the whole motion."""
        return _bounds_points(self.parts + self.wraps, self.frames, every=max(1, self.frames.n // 50))


def prepare(model, trajectory, *, geometry_path=(), max_triangles=6000, color_by="auto", fps=None, speed=1.0,
            muscle_mass="physiological", progress=False, samples=None, osim_path=None):
    """A :class:`Scene`: load the model and the motion, read the meshes, evaluate every frame.

    ``model``: a :class:`~musculax.Model` (drawn from ``osim_path``'s meshes when given, else with
    simple shapes) or an ``.osim`` path. ``fps``: resample the motion at that many frames per
    second of playback (``None``: its own rows).
    """
    from .scene import PATH_SAMPLES

    model, path = load_model(model, muscle_mass)
    osim_path = path or osim_path
    motion = as_motion(model, trajectory)
    if fps is not None:
        motion = motion.resample(fps, speed)
    parts = body_parts(model, osim_path, geometry_path, max_triangles=max_triangles)
    wraps = wrap_parts(model)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = lambda it: tqdm(it, desc="evaluating", unit="chunk", file=sys.stderr, leave=False)  # noqa: E731
    frames = evaluate(model, motion.t, motion.q, samples=samples or PATH_SAMPLES, progress=bar)
    colours, colorbar = muscle_colours(model, frames, motion, color_by)
    return Scene(model, osim_path, parts, wraps, motion, frames, colours, colorbar)


def write_frames(out, images, fps):
    """Write frames (n, H, W, 3) uint8 to ``out`` (.mp4, .gif, .png: the first frame), atomically."""
    out, ext = check_output(out)
    if ext == ".png":
        from PIL import Image

        buf = _io.BytesIO()
        Image.fromarray(images[0]).save(buf, format="PNG", optimize=True)
        write_atomic(out, buf.getvalue())
    elif ext == ".gif":
        from PIL import Image

        frames = [Image.fromarray(im).quantize(colors=128, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
                  for im in images]
        buf = _io.BytesIO()
        frames[0].save(buf, format="GIF", save_all=True, append_images=frames[1:], duration=max(20, round(1000 / fps)),
                       loop=0, optimize=False, disposal=1)
        write_atomic(out, buf.getvalue())
    else:
        try:
            import imageio_ffmpeg
        except ImportError:
            raise RuntimeError("MP4 output needs imageio-ffmpeg: pip install 'musculax[viz]' (or write a .gif)") from None
        h, w = images[0].shape[:2]
        folder = os.path.dirname(os.path.abspath(out))
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=f".{os.path.basename(out)}.", suffix=".mp4")
        os.close(fd)
        try:
            # H.264 needs even sizes; yuv420p plays everywhere (browsers, QuickTime, slides)
            um = os.umask(0)
            os.umask(um)
            os.chmod(tmp, 0o666 & ~um)  # as a plain open() would create it (mkstemp makes it private)
            with warnings.catch_warnings():  # ffmpeg is exec'ed at once; JAX's fork warning does not apply
                warnings.filterwarnings("ignore", message="os.fork", category=RuntimeWarning)
                writer = imageio_ffmpeg.write_frames(tmp, (w, h), fps=fps, codec="libx264", pix_fmt_out="yuv420p",
                                                     macro_block_size=2, quality=7, ffmpeg_log_level="error",
                                                     output_params=["-movflags", "+faststart"])
                writer.send(None)
            for im in images:
                writer.send(np.ascontiguousarray(im))
            writer.close()
            os.replace(tmp, out)
        finally:
            if os.path.exists(tmp):
                os.remove(tmp)


def animate(model, trajectory, out=None, *, geometry_path=(), camera="front", fps=30.0, speed=1.0, size=(640, 480),
            color_by="auto", scale=None, max_triangles=12000, mass_points=True, wrap_surfaces=True, muscles=None,
            muscle_mass="physiological", title=None, progress=False, time=None, annotate=True):
    """Render ``model`` along ``trajectory`` to ``out`` (``.mp4``, ``.gif``, or ``.png``: one still).

    ``model``: a :class:`~musculax.Model` or an ``.osim`` path (its meshes are looked up in the
    model's folder, its ``Geometry/`` and ``geometry_path``; loaded with ``muscle_mass``).
    ``trajectory``: a result file (coordinates in degrees or radians per its header; optional
    activation / tendon-force columns, :mod:`musculax.viz.results`), a :class:`~musculax.Trajectory`
    or ``(t (n,) s, q (n, nq))``. ``camera``: ``"front"``, ``"side"``, ``"top"``, ``"back"`` or
    ``(azimuth°, elevation°)``; ``scale``: fixed visible height in m (default: fitted to the whole
    motion, then fixed); ``size``: (width, height) px (even for MP4); ``fps`` frames per second
    of video, showing ``speed`` × real time: ⌊duration · fps / speed⌋ + 1 frames. ``muscles``: names
    to draw (default all). ``time``: for a ``.png``, the time shown (default the first frame).
    ``annotate``: title, time and colour bar on the frames.
    ``out=None`` returns the frames (n, H, W, 3) uint8 instead of writing them.
    Returns ``out`` (or the frames).
    """
    ext = None
    if out is not None:
        out, ext = check_output(out)
    if ext == ".mp4":
        size = tuple(int(v) + int(v) % 2 for v in size)  # H.264 in yuv420p needs even sizes
    still = ext == ".png" or time is not None
    if still:
        # a still: the motion on a coarse grid (for the framing and the colour scale of the whole
        # motion) plus the requested time; only that frame is drawn
        model, osim_path = load_model(model, muscle_mass)
        mot = as_motion(model, trajectory)
        tt = float(mot.t[0] if time is None else time)
        if not mot.t[0] - 1e-12 <= tt <= mot.t[-1] + 1e-12:
            raise ValueError(f"time {tt} s is outside the motion ({mot.t[0]:g} … {mot.t[-1]:g} s)")
        grid = np.unique(np.r_[np.linspace(mot.t[0], mot.t[-1], 24), tt])
        trajectory, fps_prep = mot.at(grid), None
    else:
        model, osim_path = load_model(model, muscle_mass)
        fps_prep = fps
    scene = prepare(model, trajectory, geometry_path=geometry_path, max_triangles=max_triangles, color_by=color_by,
                    fps=fps_prep, speed=speed, progress=progress, osim_path=osim_path)
    only = [int(np.argmin(np.abs(scene.frames.t - tt)))] if still else None
    images = render_scene(scene, camera=camera, size=size, scale=scale, mass_points=mass_points,
                          wrap_surfaces=wrap_surfaces, muscles=muscles, title=title, progress=progress, only=only,
                          annotate=annotate)
    if out is None:
        return images
    write_frames(out, images, fps)
    return out


def _in_body_frame(fr, b):
    """``fr`` seen from body ``b``: every pose and point expressed in that body's frame."""
    import dataclasses

    Rb, pb = fr.R[:, b], fr.p[:, b]
    R = np.einsum("nji,nkjl->nkil", Rb, fr.R)
    p = np.einsum("nji,nkj->nki", Rb, fr.p - pb[:, None])

    def pts(x):
        return np.einsum("nji,n...j->n...i", Rb, x - pb.reshape((len(pb),) + (1,) * (x.ndim - 2) + (3,)))

    return dataclasses.replace(fr, R=R, p=p, paths=pts(fr.paths), points=pts(fr.points) if fr.points.size else fr.points)


def render_scene(scene, camera="front", size=(640, 480), scale=None, mass_points=True, wrap_surfaces=True,
                 muscles=None, title=None, progress=False, only=None, follow=None, centre=None, annotate=True):
    """Frames (n, H, W, 3) uint8 of a prepared :class:`Scene` (``only``: those frame indices).

    ``follow``: a body name; the camera moves with that body (everything drawn in its frame, e.g.
    an elbow close-up that stays put while the arm swings). ``centre`` (3,) m: the point (in that
    frame, or the world) at the middle of the picture; with ``scale`` (visible height, m) a fixed zoom.
    ``annotate``: draw the title, the time and the colour bar.
    """
    model, fr = scene.model, scene.frames
    if follow is not None:
        if follow not in model.body_names:
            raise ValueError(f"unknown body {follow!r}; the model has {', '.join(model.body_names)}")
        fr = _in_body_frame(fr, model.body_names.index(follow))
        scene = Scene(scene.model, scene.osim_path, scene.parts, scene.wraps, scene.motion, fr, scene.colours,
                      scene.colorbar)
    parts = scene.parts + (scene.wraps if wrap_surfaces else [])
    visible = None
    if muscles is not None:
        unknown = [m for m in muscles if m not in model.muscle_names]
        if unknown:
            raise ValueError(f"unknown muscle(s) {', '.join(unknown)}; the model has {', '.join(model.muscle_names)}")
        visible = np.array([m in muscles for m in model.muscle_names])
    w, h = (int(v) for v in size)
    view = fit_view(scene.bounds(), camera, (w, h), half_height=None if scale is None else scale / 2)
    if annotate and scale is None and centre is None:
        # keep the top 14 % free for the title and the colour bar: same bottom edge, taller window
        H = view.half_height / 0.86
        view.centre = view.centre + np.array([0.0, H - view.half_height])
        view.half_height = H
    if centre is not None:
        view.centre = (np.asarray(centre, float) @ view.axes.T)[:2]
    name = title if title is not None else (os.path.basename(scene.osim_path) if scene.osim_path else "musculax")
    r = Renderer(parts, view, colorbar=scene.colorbar if annotate else None, title=name if annotate else "",
                 show_time=annotate,
                 muscle_width_px=max(2.5, 5.0 * h / 480), point_px=max(2.0, 2.7 * h / 480))
    it = range(fr.n) if only is None else list(only)
    if progress and len(it) > 1:
        from tqdm import tqdm

        it = tqdm(it, desc="rendering", unit="frame", file=sys.stderr)
    images = []
    for k in it:
        images.append(r.frame(fr.R[k], fr.p[k], fr.paths[k], scene.colours[k],
                              fr.points[k] if mass_points else None, fr.mass, fr.t[k], visible))
    r.close()
    return np.stack(images)


__all__ = ["Motion", "Scene", "animate", "check_output", "load_model", "muscle_colours", "prepare", "render_scene",
           "write_frames"]
