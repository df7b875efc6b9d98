"""Seeing a model move: animations, stills, plots, a browser viewer and a self-contained HTML export.

* :func:`animate` — MP4 / GIF / PNG of a model along a motion (headless, :mod:`.animate`);
* :func:`prepare` — the drawable :class:`~musculax.viz.animate.Scene` (meshes, evaluated frames);
* plot helpers (:mod:`.plots`): :func:`plot_result`, :func:`plot_coordinates`,
  :func:`plot_joint_torques`, :func:`plot_muscles`, :func:`plot_comparison`;
* :func:`export_html` — one HTML file that plays the motion in any browser, offline (:mod:`.html`);
* :func:`view` — an interactive viewer served on localhost (viser, :mod:`.viewer`).

Bone meshes: :mod:`.geometry` (OpenSim's search places, VTK reader, fallback shapes).
"""

from .animate import Scene, animate, prepare, render_scene, write_frames  # noqa: F401
from .geometry import MeshError, VizWarning, body_parts, model_visuals, read_mesh, wrap_parts  # noqa: F401
from .results import Motion, read_result  # noqa: F401
from .html import export_html  # noqa: F401
from .viewer import Viewer, view  # noqa: F401
from .plots import (  # noqa: F401
    plot_comparison,
    plot_coordinates,
    plot_joint_torques,
    plot_muscles,
    plot_result,
    plot_storage,
)
