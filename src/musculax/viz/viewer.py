"""``musculax view``: an interactive 3D view of a model (and a motion) in the browser, served on localhost.

Built on viser (Apache-2.0; a maintained Python library whose server ships its
own prebuilt three.js client, so nothing is fetched at run time): the scene
is sent to the page over a websocket and updated from Python, and viser's GUI
panel gives the controls: play / pause, a time slider, playback speed,
per-muscle toggles, mass points and wrap surfaces on / off. (meshcat has no
GUI widgets and its last release is from 2021.) Bones and wrap surfaces hang
on one scene node per body (posed each frame); muscles are world-space line
segments along their sampled paths; mass points one batch of spheres,
radius ∝ cube root of mass.
"""

from __future__ import annotations

import threading
import time

import numpy as np

from .html import MUSCLE_RADIUS, POINT_RADIUS


def _wxyz(R):
    """Unit quaternions (…, 4) (w, x, y, z) of rotation matrices R (…, 3, 3) (Shepperd's method via eigh-free branches)."""
    R = np.asarray(R, float)
    m = R.reshape(-1, 3, 3)
    out = np.empty((len(m), 4))
    for i, r in enumerate(m):
        tr = np.trace(r)
        if tr > 0:
            s = 2.0 * np.sqrt(tr + 1.0)
            out[i] = (0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s)
        else:
            k = int(np.argmax(np.diag(r)))
            i1, i2 = (k + 1) % 3, (k + 2) % 3
            s = 2.0 * np.sqrt(1.0 + r[k, k] - r[i1, i1] - r[i2, i2])
            q = np.empty(4)
            q[0] = (r[i2, i1] - r[i1, i2]) / s
            q[1 + k] = 0.25 * s
            q[1 + i1] = (r[i1, k] + r[k, i1]) / s
            q[1 + i2] = (r[i2, k] + r[k, i2]) / s
            out[i] = q
    return out.reshape(R.shape[:-2] + (4,))


class Viewer:
    """A running viewer: ``url``, ``server`` (the :class:`viser.ViserServer`), :meth:`stop`, :meth:`wait`."""

    def __init__(self, scene, host="127.0.0.1", port=8080, verbose=False):
        import viser

        self.scene = scene
        self.server = viser.ViserServer(host=host, port=port, verbose=verbose)
        self.url = f"http://{host}:{self.server.get_port()}/"
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._build()
        self._thread = threading.Thread(target=self._play_loop, name="musculax-viewer", daemon=True)
        self._thread.start()

    # ---------------------------------------------------------------- scene
    def _build(self):
        sc, srv = self.scene, self.server
        fr, model = sc.frames, sc.model
        pts = sc.bounds()
        size = float(np.linalg.norm(pts.max(0) - pts.min(0)))
        self.muscle_thickness = 2 * MUSCLE_RADIUS * max(size, 0.3)
        self.point_radius = POINT_RADIUS * max(size, 0.3)
        srv.scene.set_up_direction("+y")
        # start looking at the model from its right side (OpenSim's default view), all of it in sight
        lo, hi = pts.min(0), pts.max(0)
        centre = (lo + hi) / 2
        cam = srv.initial_camera
        cam.look_at = tuple(centre)
        cam.position = tuple(centre + np.array([0.25, 0.1, 1.0]) * 1.1 * size / (2 * np.tan(cam.fov / 2)))
        cam.up = (0.0, 1.0, 0.0)
        self.body_nodes = [srv.scene.add_frame(f"/bodies/{name or 'ground'}", show_axes=False)
                           for name in model.body_names]
        self.wrap_nodes = []
        for k, part in enumerate(sc.parts + sc.wraps):
            name = model.body_names[part.body] or "ground"
            is_wrap = k >= len(sc.parts)
            h = srv.scene.add_mesh_simple(f"/bodies/{name}/{'wrap' if is_wrap else 'mesh'}{k}", part.vertices.astype(np.float32),
                                          part.faces.astype(np.uint32),
                                          color=tuple(int(round(255 * c)) for c in part.color),
                                          opacity=float(part.opacity) if part.opacity < 1 else None, side="double")
            if is_wrap:
                self.wrap_nodes.append(h)
        self.muscle_on = np.ones(model.n_muscles, bool)
        self.muscle_nodes = []
        for m, name in enumerate(model.muscle_names):
            segs, cols = self._segments(0, m)
            self.muscle_nodes.append(srv.scene.add_line_segments(f"/muscles/{name}", segs, cols,
                                                                 thickness=self.muscle_thickness))
        self.dots = None
        mass = np.asarray(fr.mass)
        if mass.size and mass.max() > 0:
            from .geometry import uv_sphere

            self._dot_idx = np.argwhere(mass > 0)
            v, f = uv_sphere((1.0, 1.0, 1.0), 8, 12)
            scales = np.cbrt(mass[mass > 0] / mass.max()) * self.point_radius
            self.dots = srv.scene.add_batched_meshes_simple(
                "/mass_points", v.astype(np.float32), f.astype(np.uint32),
                batched_wxyzs=np.tile([1.0, 0, 0, 0], (len(scales), 1)), batched_positions=self._dot_positions(0),
                batched_scales=scales.astype(np.float32), batched_colors=(25, 25, 30))
        self._gui()
        self.set_frame(0)

    def _segments(self, f, m):
        p = self.scene.frames.paths[f, m]
        segs = np.stack([p[:-1], p[1:]], 1).astype(np.float32)
        col = np.round(255 * np.asarray(self.scene.colours[f, m])).astype(np.uint8)
        return segs, np.broadcast_to(col, segs.shape).copy()

    def _dot_positions(self, f):
        i, k = self._dot_idx[:, 0], self._dot_idx[:, 1]
        return self.scene.frames.points[f, i, k].astype(np.float32)

    def start_playing(self):
        """Play from the current frame at the GUI's speed (what the Play button does)."""
        self._t0, self._f0 = time.perf_counter(), self.frame
        self.playing = self.scene.frames.n > 1

    def set_frame(self, f):
        """Show frame ``f`` (index into the motion's frames)."""
        fr = self.scene.frames
        f = int(np.clip(f, 0, fr.n - 1))
        with self._lock:
            self.frame = f
            q = _wxyz(fr.R[f])
            with self.server.atomic():
                for b, node in enumerate(self.body_nodes):
                    node.wxyz, node.position = q[b], fr.p[f, b]
                for m, node in enumerate(self.muscle_nodes):
                    if self.muscle_on[m]:
                        node.points, node.colors = self._segments(f, m)
                if self.dots is not None:
                    self.dots.batched_positions = self._dot_positions(f)
            self.time_text.value = f"{fr.t[f]:.3f} s"
            if self.slider.value != f:
                self.slider.value = f

    # ------------------------------------------------------------------ GUI
    def _gui(self):
        gui, fr = self.server.gui, self.scene.frames
        self.playing, self._t0, self._f0 = False, time.perf_counter(), 0
        self.play = gui.add_button("Play / pause")
        self.slider = gui.add_slider("Frame", min=0, max=max(1, fr.n - 1), step=1, initial_value=0,
                                     disabled=fr.n < 2)
        self.time_text = gui.add_text("Time", initial_value="0.000 s", disabled=True)
        self.speed = gui.add_slider("Speed (×)", min=0.1, max=2.0, step=0.05, initial_value=1.0)
        self.show_points = gui.add_checkbox("Mass points", initial_value=True)
        self.show_wraps = gui.add_checkbox("Wrap surfaces", initial_value=True)
        with gui.add_folder("Muscles"):
            self.muscle_boxes = [gui.add_checkbox(name, initial_value=True) for name in self.scene.model.muscle_names]

        @self.play.on_click
        def _(_):
            if self.playing:
                self.playing = False
            else:
                self.start_playing()

        @self.slider.on_update
        def _(_):
            if int(self.slider.value) != self.frame:
                self.set_frame(int(self.slider.value))

        @self.show_points.on_update
        def _(_):
            if self.dots is not None:
                self.dots.visible = self.show_points.value

        @self.show_wraps.on_update
        def _(_):
            for w in self.wrap_nodes:
                w.visible = self.show_wraps.value

        for m, box in enumerate(self.muscle_boxes):
            def toggle(_, m=m, box=box):
                self.muscle_on[m] = box.value
                self.muscle_nodes[m].visible = box.value
                self.set_frame(self.frame)
            box.on_update(toggle)

    def _play_loop(self):
        t = self.scene.frames.t
        while not self._stop.wait(1 / 60):
            if not self.playing:
                continue
            target = t[self._f0] + (time.perf_counter() - self._t0) * float(self.speed.value)
            f = int(np.searchsorted(t, target, side="right") - 1)
            if f >= len(t) - 1:
                f, self.playing = len(t) - 1, False
            if f != self.frame:
                self.set_frame(f)

    # ------------------------------------------------------------ lifetime
    def stop(self):
        """Stop playback and the server (its port is free afterwards)."""
        self._stop.set()
        self._thread.join(timeout=5)
        self.server.stop()

    def wait(self):
        """Serve until interrupted (Ctrl-C), then stop."""
        try:
            while not self._stop.wait(0.5):
                pass
        except KeyboardInterrupt:
            pass
        finally:
            self.stop()


def view(model, trajectory=None, *, host="127.0.0.1", port=8080, geometry_path=(), fps=30.0, color_by="auto",
         max_triangles=60000, muscle_mass="physiological", block=True, verbose=False):
    """Serve an interactive view of ``model`` (an ``.osim`` path or a :class:`~musculax.Model`)
    along ``trajectory`` (as :func:`musculax.viz.animate`; ``None``: the default pose) on
    ``http://host:port/``. ``block``: serve until Ctrl-C; else return the running :class:`Viewer`
    (call its :meth:`Viewer.stop`)."""
    from .animate import load_model, prepare

    m, path = load_model(model, muscle_mass)
    if trajectory is None:  # the model at its default pose
        trajectory, fps, color_by = (np.zeros(1), np.asarray(m.q_default)[None]), None, "none"
    scene = prepare(m, trajectory, geometry_path=geometry_path, max_triangles=max_triangles, color_by=color_by,
                    fps=fps, osim_path=path)
    v = Viewer(scene, host=host, port=port, verbose=verbose)
    if block:
        print(f"musculax view: serving {v.url} (Ctrl-C to stop)", flush=True)
        v.wait()
    return v
