"""Command-line entry point: ``musculax demo``, ``musculax id`` and ``musculax train-wrap``."""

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
    d = sub.add_parser("demo", help="simulate the example arm with inertial and massless muscles; write a figure")
    d.add_argument("-o", "--out", default="musculax-demo", help="output folder (default ./musculax-demo/)")
    d.add_argument("--duration", type=float, default=2.0, help="simulated time, s (default 2)")
    d.add_argument("--dt", type=float, default=5e-4, help="time step, s (default 5e-4)")
    d.add_argument("--integrator", choices=["rk4", "semi_implicit_euler"], default="rk4")
    i = sub.add_parser("id", help="joint torques along a motion, like OpenSim's inverse-dynamics tool")
    i.add_argument("model", help="OpenSim model file (.osim)")
    i.add_argument("motion", help="coordinates file (.mot/.sto), columns named by coordinate")
    i.add_argument("-o", "--out", required=True, help="output .sto of generalized forces")
    i.add_argument("--muscle-mass", type=_muscle_mass, default={}, metavar="none|physiological|FRACTION",
                   help="massless muscles (default, OpenSim's model), physiological masses, or move FRACTION "
                        "of each segment's mass into its muscles")
    i.add_argument("--lowpass", type=float, default=None, metavar="HZ",
                   help="low-pass cut-off of the coordinates in Hz (default: no filter, OpenSim's -1)")
    i.add_argument("--include-padding", action="store_true",
                   help="also write the padded frames outside the motion's time range, as OpenSim does")
    i.add_argument("--no-range-check", action="store_true", help="accept coordinates outside their ranges")
    i.add_argument("-q", "--quiet", action="store_true", help="no progress bar or messages")
    args = p.parse_args(argv)
    if args.command == "demo":
        from .demo import run_demo

        if args.duration <= 0 or args.dt <= 0:
            p.error("--duration and --dt must be positive")
        run_demo(args.out, duration=args.duration, dt=args.dt, integrator=args.integrator)
    elif args.command == "id":
        from .errors import ModelError, MotionError

        if args.lowpass is not None and args.lowpass <= 0:
            p.error("--lowpass must be positive")
        try:
            run_id(args.model, args.motion, args.out, args.muscle_mass, args.lowpass,
                   check_ranges=not args.no_range_check, include_padding=args.include_padding, quiet=args.quiet)
        except (ModelError, MotionError) as e:
            print(f"musculax id: error: {e}", file=sys.stderr)
            return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
