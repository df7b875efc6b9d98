"""Command-line entry point: ``musculax demo``."""

from __future__ import annotations

import argparse
import sys


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="musculax", description="Differentiable simulation of inertial musculotendons")
    sub = p.add_subparsers(dest="command", required=True)
    d = sub.add_parser("demo", help="simulate the example arm with inertial and massless muscles; write a figure")
    d.add_argument("-o", "--out", default="musculax-demo", help="output folder (default ./musculax-demo/)")
    d.add_argument("--duration", type=float, default=2.0, help="simulated time, s (default 2)")
    d.add_argument("--dt", type=float, default=5e-4, help="time step, s (default 5e-4)")
    d.add_argument("--integrator", choices=["rk4", "semi_implicit_euler"], default="rk4")
    args = p.parse_args(argv)
    if args.command == "demo":
        from .demo import run_demo

        if args.duration <= 0 or args.dt <= 0:
            p.error("--duration and --dt must be positive")
        run_demo(args.out, duration=args.duration, dt=args.dt, integrator=args.integrator)
    return 0


if __name__ == "__main__":
    sys.exit(main())
