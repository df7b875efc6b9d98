"""Command-line entry point: ``musculax demo``, ``id``, ``simulate``, ``train-wrap``, ``animate``, ``plot``, ``view``,
``export-html``."""

from __future__ import annotations

import argparse
import sys

#: files with more frames than this get a progress bar
PROGRESS_FRAMES = 1000


def _muscle_mass(value: str):
    """``none`` → massless, ``physiological``, or a number in [0, 1) → ``fraction``."""
    v = value.strip().lower()
    if v == "none":
        return {}
    if v == "physiological":
        return {"muscle_mass": "physiological"}
    try:
        f = float(v)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected none, physiological or a fraction in [0, 1), got {value!r}") from None
    if not 0.0 <= f < 1.0:
        raise argparse.ArgumentTypeError(f"fraction must lie in [0, 1), got {value!r}")
    return {"fraction": f}


def run_id(model_path, motion_path, out_path, mass_kwargs=None, lowpass=None, check_ranges=True,
           include_padding=False, progress=None, quiet=False):
    """``musculax id``: read the model and motion, compute τ along it, write an OpenSim ``.sto``.

    Columns are ``time`` and ``<coordinate>_moment`` (rotational, N·m) or
    ``<coordinate>_force`` (translational, N) for ``model.coordinate_names``,
    as OpenSim's InverseDynamicsTool labels them. Returns the number of frames written.
    """
    import warnings

    import numpy as np

    from . import inverse_dynamics_motion, load_osim
    from .io import OsimWarning, Storage, coordinate_motion_types, read_motion, write_storage

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", OsimWarning)
        model = load_osim(model_path, **(mass_kwargs or {}))
    if not quiet:
        for w in caught:
            print(f"musculax id: {w.message}", file=sys.stderr)
    times, q = read_motion(motion_path, model)
    if progress is None:
        progress = times.size > PROGRESS_FRAMES and not quiet
    t, tau = inverse_dynamics_motion(model, times, q, lowpass_hz=lowpass, check_ranges=check_ranges,
                                     include_padding=include_padding, progress=progress)
    kinds = coordinate_motion_types(model)
    labels = ["time"] + [f"{c}_{'moment' if k == 'rotational' else 'force'}"
                         for c, k in zip(model.coordinate_names, kinds)]
    header = ["Inverse Dynamics Generalized Forces", "version=1", f"nRows={t.size}",
              f"nColumns={len(labels)}", "inDegrees=no",
              f"musculax id: model={model_path} motion={motion_path} lowpass={lowpass if lowpass is not None else -1}"]
    write_storage(out_path, Storage(header, labels, np.column_stack([t, tau])))
    if not quiet:
        print(f"musculax id: {t.size} frames -> {out_path}", file=sys.stderr)
    return t.size


def _compile_cache(no_cache: bool):
    """The persistent compilation cache is on by default for the command line (musculax.cache)."""
    import os

    if no_cache or os.environ.get("MUSCULAX_NO_CACHE", "").strip() not in ("", "0"):
        return None
    from .cache import enable_compilation_cache

    try:
        return enable_compilation_cache()
    except OSError as e:  # an unwritable cache folder must not stop the run
        print(f"musculax: compilation cache disabled ({e})", file=sys.stderr)
        return None


def _size(value: str):
    try:
        w, h = (int(v) for v in value.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT in pixels, e.g. 640x480, got {value!r}") from None
    if not (16 <= w <= 4096 and 16 <= h <= 4096):
        raise argparse.ArgumentTypeError(f"size must lie in 16–4096 px per side, got {value!r}")
    return w, h


def _camera(value: str):
    from .viz.render import CAMERAS

    if value in CAMERAS:
        return value
    try:
        az, el = (float(v) for v in value.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"camera must be one of {', '.join(CAMERAS)} or AZIMUTH,ELEVATION "
                                         f"in degrees, got {value!r}") from None
    return az, el


def _viz_options(p, model_positional=False, fps_default=30.0):
    """Options shared by ``animate``, ``export-html`` and ``view``."""
    if not model_positional:
        p.add_argument("--model", required=True, help="OpenSim model file (.osim) the result belongs to")
    p.add_argument("--geometry-path", action="append", default=[], metavar="DIR",
                   help="another folder to search for mesh files (after the model's folder and its Geometry/); repeatable")
    p.add_argument("--muscle-mass", type=_muscle_mass, default={"muscle_mass": "physiological"},
                   metavar="none|physiological|FRACTION",
                   help="muscle masses of the drawn mass points (default physiological; none: no mass points)")
    p.add_argument("--color-by", choices=["auto", "activation", "tendon_force", "length", "none"], default="auto",
                   help="muscle colours: activation or tendon force columns of the result (auto: the first "
                        "present), else length change from the first frame")
    p.add_argument("--fps", type=float, default=fps_default, help=f"frames per second of playback (default {fps_default:g})")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar or messages")


def _mass_arg(kwargs):
    """The ``muscle_mass`` argument of :mod:`musculax.viz` from the ``--muscle-mass`` option."""
    if not kwargs:
        return None
    return kwargs.get("muscle_mass", kwargs)


def _run_viz(args, prog):
    """Run one of the drawing commands; one clear message and exit status 2 for bad input."""
    import warnings

    from .errors import ModelError, MotionError
    from .io import OsimWarning
    from .viz import MeshError, VizWarning

    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", VizWarning)
            warnings.simplefilter("always", OsimWarning)
            try:
                out = _viz_command(args)
            finally:
                if not args.quiet:
                    seen = set()
                    for w in caught:
                        if issubclass(w.category, (VizWarning, OsimWarning)) and str(w.message) not in seen:
                            seen.add(str(w.message))
                            kind = "warning" if issubclass(w.category, VizWarning) else "note"
                            print(f"{prog}: {kind}: {w.message}", file=sys.stderr)
    except (ModelError, MotionError, MeshError, FileNotFoundError, ValueError, RuntimeError) as e:
        print(f"{prog}: error: {e}", file=sys.stderr)
        return 2
    if out and not args.quiet:
        print(f"{prog}: wrote {out}", file=sys.stderr)
    return 0


def _viz_command(args):
    from . import viz

    mass = _mass_arg(getattr(args, "muscle_mass", {}))
    if args.command == "animate":
        return viz.animate(args.model, args.result, args.out, geometry_path=args.geometry_path, camera=args.camera,
                           fps=args.fps, speed=args.speed, size=args.size, color_by=args.color_by, scale=args.scale,
                           mass_points=not args.no_mass_points, wrap_surfaces=not args.no_wrap_surfaces,
                           muscles=args.muscles.split(",") if args.muscles else None, muscle_mass=mass,
                           progress=not args.quiet, time=args.time, max_triangles=args.max_triangles)
    if args.command == "export-html":
        return viz.export_html(args.model, args.result, args.out, geometry_path=args.geometry_path, fps=args.fps,
                               camera=args.camera, color_by=args.color_by, muscle_mass=mass, progress=not args.quiet)
    if args.command == "view":
        viz.view(args.model, args.result, host=args.host, port=args.port, geometry_path=args.geometry_path,
                 fps=args.fps, color_by=args.color_by, muscle_mass=mass, block=True)
        return None
    if args.command == "plot":
        model = None
        if args.model:
            from .io import load_osim

            model = load_osim(args.model)
        return viz.plot_result(args.result, args.out, columns=args.columns, compare=args.compare, model=model)
    raise AssertionError(args.command)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    no_cache = "--no-cache" in argv
    argv = [a for a in argv if a != "--no-cache"]
    _compile_cache(no_cache)
    if argv[:1] == ["train-wrap"]:  # its own parser (musculax.wrapping.train) owns the options
        from .wrapping.train import main as train_main

        return train_main(argv[1:]) or 0
    p = argparse.ArgumentParser(prog="musculax", description="Differentiable simulation of inertial musculotendons",
                                epilog="Compiled programs are cached on disk (MUSCULAX_CACHE_DIR, default "
                                       "~/.cache/musculax/jax); --no-cache or MUSCULAX_NO_CACHE=1 turns that off.")
    sub = p.add_subparsers(dest="command", required=True)
    sub.add_parser("train-wrap", help="train a wrapping-surface network (musculax train-wrap --help)", add_help=False)
    demo_help = ("a muscle-driven reach of the example arm with inertial and massless muscles; prints a summary, "
                 "writes a figure, an animation, the two runs and the excitations")
    d = sub.add_parser("demo", help=demo_help, description=demo_help)
    d.add_argument("-o", "--out", default="musculax-demo", help="output folder (default ./musculax-demo/)")
    d.add_argument("--duration", type=float, default=2.0, help="simulated time, s (default 2)")
    d.add_argument("--dt", type=float, default=2.5e-4, help="time step, s (default 2.5e-4)")
    d.add_argument("--integrator", choices=["rk4", "semi_implicit_euler"], default="rk4")
    i = sub.add_parser("id", help="joint torques along a motion, like OpenSim's inverse-dynamics tool")
    i.add_argument("model", help="OpenSim model file (.osim)")
    i.add_argument("motion", help="coordinates file (.mot/.sto), columns named by coordinate")
    i.add_argument("-o", "--out", required=True, help="output .sto of generalized forces")
    i.add_argument("--muscle-mass", type=_muscle_mass, default={}, metavar="none|physiological|FRACTION",
                   help="massless muscles (default, OpenSim's model), physiological masses, or move FRACTION "
                        "of each segment's mass into its muscles")
    i.add_argument("--mass-policy", choices=["conserve", "added"], default="conserve",
                   help="with physiological masses: take them out of the bodies along each path (conserve, default: "
                        "total mass unchanged) or add them on top of OpenSim's bodies (added); FRACTION conserves")
    i.add_argument("--lowpass", type=float, default=None, metavar="HZ",
                   help="low-pass cut-off of the coordinates in Hz (default: no filter, OpenSim's -1)")
    i.add_argument("--include-padding", action="store_true",
                   help="also write the padded frames outside the motion's time range, as OpenSim does")
    i.add_argument("--no-range-check", action="store_true", help="accept coordinates outside their ranges")
    i.add_argument("-q", "--quiet", action="store_true", help="no progress bar or messages")
    sm = sub.add_parser("simulate", help="muscle-driven forward simulation, like OpenSim's forward tool")
    sm.add_argument("model", help="OpenSim model file (.osim)")
    src = sm.add_mutually_exclusive_group()
    src.add_argument("--controls", default=None, metavar="FILE.sto",
                     help="controls file, one column per actuator (linearly interpolated in time)")
    src.add_argument("--excitation", action="append", default=[], metavar="NAME=VALUE",
                     help="constant control of one actuator (repeat; unlisted actuators get 0)")
    sm.add_argument("--t-final", type=float, required=True, help="simulated time, s")
    sm.add_argument("--initial-states", default=None, metavar="FILE.sto",
                    help="start from the first row of a states file (default: OpenSim's forward-tool start)")
    sm.add_argument("-o", "--out", required=True, help="output states .sto (tendon forces go to OUT_tendon_forces.sto)")
    sm.add_argument("--muscle-mass", type=_muscle_mass, default={}, metavar="none|physiological|FRACTION",
                    help="massless muscles (default, OpenSim's model), physiological masses, or move FRACTION "
                         "of each segment's mass into its muscles")
    sm.add_argument("--integrator", choices=["rk4", "semi_implicit_euler", "tsit5", "dopri5", "bosh3"], default=None,
                    help="adaptive tsit5, dopri5 or bosh3 (default: bosh3 for a model with muscles at --accuracy 1e-5 and "
                         "looser, else tsit5); fixed-step rk4 or semi_implicit_euler")
    sm.add_argument("--dt", type=float, default=1e-4,
                    help="output interval of the states, s (default 1e-4); the step of a fixed-step integrator")
    sm.add_argument("--wrap-forces", choices=["opensim", "virtual_work"], default="opensim",
                    help="how wrapped muscles pull: as OpenSim does (default: along the straight pieces, tangent "
                         "points fixed on the wrap body) or by virtual work (-dL/dq, the length's exact derivative)")
    sm.add_argument("--accuracy", type=float, default=None, metavar="A",
                    help="tolerance of the adaptive steps (default 1e-7; OpenSim's Manager's default is 1e-3)")
    sm.add_argument("-q", "--quiet", action="store_true", help="no progress bar or messages")
    a = sub.add_parser("animate", help="render a result as a video (.mp4, .gif) or a still (.png), headless")
    a.add_argument("result", help="storage file (.sto/.mot) with a column per coordinate (deg or rad per its header)")
    a.add_argument("-o", "--out", required=True, help="output .mp4, .gif or .png (a still)")
    _viz_options(a)
    a.add_argument("--camera", type=_camera, default="front", help="front, side, top, back or AZIMUTH,ELEVATION (deg)")
    a.add_argument("--size", type=_size, default=(640, 480), metavar="WxH", help="frame size in pixels (default 640x480)")
    a.add_argument("--speed", type=float, default=1.0, help="playback speed, × real time (default 1)")
    a.add_argument("--scale", type=float, default=None, metavar="M",
                   help="visible height in metres (default: fitted to the whole motion, then fixed)")
    a.add_argument("--time", type=float, default=None, help="for a .png: the time shown, s (default the first frame)")
    a.add_argument("--muscles", default=None, metavar="A,B,…", help="draw only these muscles")
    a.add_argument("--no-mass-points", action="store_true", help="do not draw the mass points")
    a.add_argument("--no-wrap-surfaces", action="store_true", help="do not draw the wrap surfaces")
    a.add_argument("--max-triangles", type=int, default=12000, help="decimate the bone meshes to about this many triangles")
    h = sub.add_parser("export-html", help="write one self-contained HTML file that plays a result in a browser, offline")
    h.add_argument("model", help="OpenSim model file (.osim)")
    h.add_argument("result", help="storage file (.sto/.mot) with a column per coordinate")
    h.add_argument("-o", "--out", required=True, help="output .html")
    _viz_options(h, model_positional=True)
    h.add_argument("--camera", choices=["front", "side", "top"], default="front", help="initial camera (default front)")
    v = sub.add_parser("view", help="interactive 3D view of a model (and a result) in the browser, on localhost")
    v.add_argument("model", help="OpenSim model file (.osim)")
    v.add_argument("result", nargs="?", default=None, help="optional storage file (.sto/.mot) to play")
    _viz_options(v, model_positional=True)
    v.add_argument("--host", default="127.0.0.1", help="address to serve on (default 127.0.0.1: this machine only)")
    v.add_argument("--port", type=int, default=8080, help="port (default 8080; the next free one if taken)")
    pl = sub.add_parser("plot", help="plot the columns of a storage file (and compare with another), units on every axis")
    pl.add_argument("result", help="storage file (.sto/.mot)")
    pl.add_argument("--columns", nargs="+", default=None, metavar="LABEL", help="columns to plot (default all)")
    pl.add_argument("--compare", default=None, metavar="OTHER.sto",
                    help="overlay another result (dashed) and shade the difference")
    pl.add_argument("--model", default=None, help="model (.osim) that tells rotational from translational coordinates")
    pl.add_argument("-o", "--out", default=None, help="output .png/.pdf/.svg (default: beside the result)")
    pl.add_argument("-q", "--quiet", action="store_true", help="no messages")
    args = p.parse_args(argv)
    if args.command in ("animate", "export-html", "view", "plot"):
        if getattr(args, "fps", 1.0) <= 0 or getattr(args, "speed", 1.0) <= 0:
            p.error("--fps and --speed must be positive")
        return _run_viz(args, f"musculax {args.command}")
    if args.command == "demo":
        from .demo import run_demo

        if args.duration <= 0 or args.dt <= 0:
            p.error("--duration and --dt must be positive")
        run_demo(args.out, duration=args.duration, dt=args.dt, integrator=args.integrator)
    elif args.command == "simulate":
        from .errors import IntegrationError, ModelError, MotionError
        from .forward_tool import run_simulate

        try:
            run_simulate(args.model, args.out, args.t_final, args.controls, args.excitation, args.muscle_mass,
                         args.integrator, args.dt, quiet=args.quiet, initial_states=args.initial_states,
                         accuracy=args.accuracy, wrap_forces=args.wrap_forces)
        except (ModelError, MotionError, IntegrationError) as e:
            print(f"musculax simulate: error: {e}", file=sys.stderr)
            return 2
    elif args.command == "id":
        from .errors import ModelError, MotionError

        if args.lowpass is not None and args.lowpass <= 0:
            p.error("--lowpass must be positive")
        try:
            mass = dict(args.muscle_mass)
            if "muscle_mass" in mass or args.mass_policy != "conserve":
                mass["mass_policy"] = args.mass_policy
            run_id(args.model, args.motion, args.out, mass, args.lowpass,
                   check_ranges=not args.no_range_check, include_padding=args.include_padding, quiet=args.quiet)
        except (ModelError, MotionError) as e:
            print(f"musculax id: error: {e}", file=sys.stderr)
            return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
