"""Drawing OpenSim's arm26 (../shared/models): animation frames, a missing mesh, the HTML export in Chromium.

One module so that one worker compiles arm26's wrapped paths once (≈ 1–2 min on 2 cores) for all of
them: every render here uses the same model structure (and the same 8-frame motion).
"""

import os
import shutil
import tempfile
import warnings

import numpy as np
import pytest
from PIL import Image

from musculax.io import Storage, write_storage
from musculax.viz import VizWarning, animate, export_html, prepare
from musculax.viz.render import BACKGROUND, fit_view

MODELS = os.path.join(os.path.dirname(__file__), "..", "..", "shared", "models")
ARM26 = os.path.join(MODELS, "arm26.osim")
BG = np.round(np.asarray(BACKGROUND) * 255)
MUSCLES = ("TRIlong", "TRIlat", "TRImed", "BIClong", "BICshort", "BRA")
FPS, DURATION = 10.0, 0.7  # ⌊0.7 · 10⌋ + 1 = 8 frames
SIZE = (200, 160)


def content(img, tol=8):
    """Mask (H, W) of pixels that are not the background colour."""
    return np.abs(img[..., :3].astype(float) - BG).max(-1) > tol


@pytest.fixture(scope="module")
def motion(tmp_path_factory):
    """An IK-style motion in degrees: shoulder 0→50°, elbow 10→110°, with activation columns."""
    t = np.linspace(0.0, DURATION, 15)
    sh, el = 50.0 * t / DURATION, 10.0 + 100.0 * t / DURATION
    acts = [0.5 + 0.5 * np.sin(2 * np.pi * t / DURATION + k) for k in range(len(MUSCLES))]
    labels = ["time", "r_shoulder_elev", "r_elbow_flex"] + [f"/forceset/{m}/activation" for m in MUSCLES]
    path = tmp_path_factory.mktemp("arm26") / "reach.mot"
    write_storage(path, Storage(["reach", "version=1", f"nRows={t.size}", f"nColumns={len(labels)}", "inDegrees=yes"],
                                labels, np.column_stack([t, sh, el, *acts])))
    return path


def read_gif(path):
    im = Image.open(path)
    frames = []
    for k in range(im.n_frames):
        im.seek(k)
        frames.append(np.asarray(im.convert("RGB")))
    return np.stack(frames)


def test_gif_frames_move_and_stay_in_view(motion, tmp_path):
    out = tmp_path / "reach.gif"
    with warnings.catch_warnings():
        warnings.simplefilter("error", VizWarning)  # every mesh is found
        animate(ARM26, motion, out, fps=FPS, size=SIZE, camera="front", annotate=False, max_triangles=3000)
    frames = read_gif(out)
    assert frames.shape == (int(DURATION * FPS) + 1, SIZE[1], SIZE[0], 3)
    masks = np.stack([content(f) for f in frames])
    assert np.all(masks.mean((1, 2)) > 0.05)  # every frame shows the model (bones cover > 5 % of it)
    assert np.all(frames.reshape(len(frames), -1).std(1) > 10)  # not blank
    diffs = [np.abs(frames[k + 1].astype(float) - frames[k]).mean() for k in range(len(frames) - 1)]
    assert min(diffs) > 0.05 and np.abs(frames[-1].astype(float) - frames[0]).mean() > 1.0  # the arm moves
    # everything drawn lies inside the frame with a margin: no drawn pixel on the image border
    border = masks[:, [0, -1], :].any() or masks[:, :, [0, -1]].any()
    assert not border
    # and inside the model's bounding box (over the whole motion) as the camera projects it
    sc = prepare(ARM26, motion, fps=FPS, max_triangles=3000)
    view = fit_view(sc.bounds(), "front", SIZE)
    s, _ = view.project(sc.bounds())
    px = view.to_pixels(s)
    lo, hi = px.min(0), px.max(0)
    assert lo[0] >= 0 and lo[1] >= 0 and hi[0] <= SIZE[0] and hi[1] <= SIZE[1]
    ys, xs = np.nonzero(masks.any(0))
    assert xs.min() >= lo[0] - 2 and xs.max() <= hi[0] + 2 and ys.min() >= lo[1] - 2 and ys.max() <= hi[1] + 2
    # the model fills its box: drawn pixels reach near each side of it
    assert xs.min() - lo[0] < 0.15 * (hi[0] - lo[0]) and hi[1] - ys.max() < 0.15 * (hi[1] - lo[1])


def test_missing_mesh_draws_a_fallback_shape_and_says_so_once(motion, tmp_path):
    model_dir = tmp_path / "model"
    (model_dir / "Geometry").mkdir(parents=True)
    shutil.copy(ARM26, model_dir / "arm26.osim")
    for f in os.listdir(os.path.join(MODELS, "Geometry")):
        if f != "arm_r_humerus.vtp":
            os.symlink(os.path.abspath(os.path.join(MODELS, "Geometry", f)), model_dir / "Geometry" / f)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        frames = animate(model_dir / "arm26.osim", motion, None, fps=FPS, size=SIZE, annotate=False, max_triangles=3000)
    msgs = [str(w.message) for w in caught if issubclass(w.category, VizWarning)]
    assert len(msgs) == 1 and "arm_r_humerus.vtp" in msgs[0] and "r_humerus" in msgs[0] and "simple shape" in msgs[0]
    assert frames.shape == (int(DURATION * FPS) + 1, SIZE[1], SIZE[0], 3)
    masks = np.stack([content(f) for f in frames])
    assert np.all(masks.mean((1, 2)) > 0.05)
    assert np.abs(frames[-1].astype(float) - frames[0]).mean() > 1.0
    assert not (masks[:, [0, -1], :].any() or masks[:, :, [0, -1]].any())
    # the humerus is still drawn (as the fallback rod): the same model with every mesh differs only a little
    full = animate(ARM26, motion, None, fps=FPS, size=SIZE, annotate=False, max_triangles=3000)
    d = np.abs(full.astype(float) - frames).max(-1) > 30
    assert 0.0005 < d.mean() < 0.2


CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run", "--disable-quic"]


def test_html_export_plays_offline_in_chromium(motion, tmp_path):
    from playwright.sync_api import sync_playwright

    out = export_html(ARM26, motion, tmp_path / "reach.html", fps=FPS, max_triangles=20000)
    html = open(out, encoding="utf-8").read()
    assert "http://" not in html.replace("http://www.w3.org", "") and "https://" not in html.replace(
        "https://threejs.org", "")  # nothing to fetch (the two are a namespace and a credit)
    url = f"file://{os.path.abspath(out)}"
    with sync_playwright() as p, tempfile.TemporaryDirectory() as profile:
        ctx = p.chromium.launch_persistent_context(profile, executable_path="/usr/bin/chromium", headless=True,
                                                   args=CHROMIUM_ARGS, viewport={"width": 800, "height": 600})
        try:
            requests, errors = [], []
            ctx.on("request", lambda r: requests.append(r.url))
            page = ctx.new_page()
            page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(url)
            page.wait_for_function("window.musculax && window.musculax.rendered()")
            first = np.asarray(Image.open(_shot(page, tmp_path / "load.png")))[..., :3]
            box = page.evaluate("window.musculax.screenBox()")
            page.focus("#slider")
            page.keyboard.press("End")  # the user drags the time slider to the end
            page.wait_for_function(f"document.getElementById('slider').value == '{page.evaluate('window.musculax.frames') - 1}'"
                                   " && window.musculax.rendered()")
            last = np.asarray(Image.open(_shot(page, tmp_path / "end.png")))[..., :3]
            page.click("#all-off")  # hide every muscle
            page.wait_for_function("window.musculax.rendered()")
            no_muscles = np.asarray(Image.open(_shot(page, tmp_path / "nomuscles.png")))[..., :3]
            page.uncheck("#show-bones")
            page.wait_for_function("window.musculax.rendered()")
            nothing = np.asarray(Image.open(_shot(page, tmp_path / "empty.png")))[..., :3]
        finally:
            ctx.close()
    assert errors == []
    assert requests == [url]  # the page itself, nothing else
    x0, y0 = max(0, int(box["left"])), max(0, int(box["top"]))
    x1, y1 = min(first.shape[1], int(box["right"]) + 1), min(first.shape[0], int(box["bottom"]) + 1)
    assert x1 - x0 > 50 and y1 - y0 > 50  # the model's box is on screen

    def region(a):
        return a[y0:y1, x0:x1].astype(float)

    assert content(region(first)).mean() > 0.05  # bones and muscles drawn in the model's region
    assert np.abs(region(last) - region(first)).max(-1).__gt__(30).mean() > 0.01  # the slider moved the arm
    muscles = np.abs(region(last) - region(no_muscles)).max(-1) > 30
    assert muscles.mean() > 0.002  # muscles (and their mass points) were drawn
    bones = np.abs(region(no_muscles) - region(nothing)).max(-1) > 30
    assert bones.mean() > 0.03  # bones were drawn
    assert content(region(nothing)).mean() < 0.02  # with both hidden, what is left is background (and wraps)


def _shot(page, path):
    page.screenshot(path=str(path))
    return path
