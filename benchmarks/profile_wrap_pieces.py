"""Per-piece cost of one surface path (issue 10 item 4 profile): ellipsoid fan, Newton, LM, polyline; cylinder slide.

Each piece is jitted on its own, on inputs taken from arm26's TRIlong/BIClong ellipsoids at random states
(surface coordinates), for the frozen start-of-branch code (``--impl old``, ``benchmarks/wrap_legacy``) or the
current package (``--impl new``): compile time, HLO size, one call, and per-row cost batched over 256 rows,
for values and for values + a jvp along 2 directions (as ``J_Lq`` pushes arm26's nq = 2 columns).

    PYTHONPATH=src .venv/bin/python benchmarks/profile_wrap_pieces.py [--impl old|new]
"""

from __future__ import annotations

import argparse
import importlib
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import musculax  # noqa: E402,F401  (float64)
from timing import timed_call  # noqa: E402


def profile(name, f, x1, xb, tangents=True):
    """f(x) -> array; x1 one row, xb (B, …) rows. Rows: value, value + jvp along 2 random directions."""
    cases = [("val", f)]
    if tangents:
        def fj(x):
            T = jnp.stack([jnp.ones_like(x) * 0.01, jnp.linspace(-0.01, 0.01, x.size).reshape(x.shape)], -1)
            return f(x), jax.vmap(lambda t: jax.jvp(f, (x,), (t,))[1], -1, -1)(T)
        cases.append(("val+jvp2", fj))
    for what, g in cases:
        t0 = time.perf_counter()
        c = jax.jit(g).lower(x1).compile()
        tc = time.perf_counter() - t0
        hlo = sum(1 for line in c.as_text().splitlines() if " = " in line)
        t1 = timed_call(c, (x1,), 30)
        cb = jax.jit(jax.vmap(g)).lower(xb).compile()
        tb = timed_call(cb, (xb,), 5) / xb.shape[0]
        print(f"| {name} | {what} | {tc:.2f} | {hlo} | {t1 * 1e6:.1f} | {tb * 1e6:.2f} |", flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--impl", choices=("old", "new"), default="new")
    ap.add_argument("--only", nargs="*")
    a = ap.parse_args(argv)
    pkg = "wrap_legacy" if a.impl == "old" else "musculax.wrapping"
    E = importlib.import_module(pkg + ".ellipsoid")
    G = importlib.import_module(pkg + ".geometry")
    rng = np.random.default_rng(0)
    dims = jnp.array([0.035, 0.02, 0.02])
    # end points that wrap the ellipsoid (opposite sides), B rows
    B = 256
    O = rng.uniform(-0.1, 0.1, (B, 3))
    I = -O * rng.uniform(0.3, 1.5, (B, 1)) + rng.normal(0.0, 0.02, (B, 3))
    X = jnp.asarray(np.concatenate([O, I], 1))
    keep = np.asarray(jax.vmap(lambda x: E.ellipsoid_path(x[:3], x[3:], dims).wrapped)(X))
    X = X[np.flatnonzero(keep)]
    X = jnp.concatenate([X] * (B // X.shape[0] + 1))[:B]
    x1 = X[0]
    print(f"impl {a.impl}; {int(keep.sum())} of {B} rows wrap\n")
    print("| piece | what | compile (s) | HLO | one call (µs) | batched per row (µs) |\n|---|---|---:|---:|---:|---:|")

    def scaled(x):
        factor = 3.0 / jnp.sum(dims)
        A = dims * factor
        p1, p2 = x[:3] * factor, x[3:] * factor
        p1p2 = p1 - p2
        f1, f2 = p1p2 / A, p2 / A
        aa, bb, cc = jnp.sum(f1 * f1), 2.0 * jnp.sum(f1 * f2), jnp.sum(f2 * f2) - 1.0
        sq = jnp.sqrt(bb * bb - 4.0 * aa * cc)
        return A, p2 + (-bb + sq) / (2.0 * aa) * p1p2, p2 + (-bb - sq) / (2.0 * aa) * p1p2, p1p2

    pieces = {
        "ellipsoid_path 'all' (arc 71)": lambda x: E.ellipsoid_path(x[:3], x[3:], dims, max_segments=71).length,
        "ellipsoid_path 'z' (arc 71)": lambda x: E.ellipsoid_path(x[:3], x[3:], dims, quadrant="z", max_segments=71).length,
        "ellipsoid_path '-y' (arc 71)": lambda x: E.ellipsoid_path(x[:3], x[3:], dims, quadrant="-y", max_segments=71).length,
        "plane point c1 (Frans + fan)": lambda x: E._plane_point(*scaled(x))[0],
        "fan: 298 closest points": lambda x: jax.vmap(E._closest_ellipsoid, (None, 0))(
            scaled(x)[0], scaled(x)[1][None] + jnp.linspace(0.01, 0.99, 298)[:, None] * (scaled(x)[2] - scaled(x)[1])[None])[0],
        "one closest point (Newton)": lambda x: E._closest_ellipsoid(scaled(x)[0], 0.5 * (scaled(x)[1] + scaled(x)[2]))[0],
        "LM tangent (values)": lambda x: E._lm_tangent(jnp.zeros(()) + 0.5, E._closest_ellipsoid(scaled(x)[0], scaled(x)[1])[0],
                                                       x[:3] * 3.0 / jnp.sum(dims), scaled(x)[0],
                                                       jnp.array([0.0, 0.0, 1.0]), 0.0),
        "polyline (71)": lambda x: E._arc_polyline(scaled(x)[1], scaled(x)[2], scaled(x)[0], jnp.array([0.0, 0.0, 1.0]),
                                                   -scaled(x)[1][2], 3.0 / jnp.sum(dims), jnp.array(False), 71)[0],
        "cylinder opensim single": lambda x: G.cylinder_path(x[:3], x[3:], 0.016, method="opensim").length,
        "cylinder opensim +x single": lambda x: G.cylinder_path(x[:3], x[3:], 0.016, quadrant="+x", method="opensim").length,
        "cylinder opensim slide (W>1)": lambda x: G.cylinder_path(x[:3], x[3:], 0.016, method="opensim", single=False).length,
        "cylinder opensim +x slide (W>1)": lambda x: G.cylinder_path(x[:3], x[3:], 0.016, quadrant="+x", method="opensim",
                                                                     single=False).length,
    }
    for name, f in pieces.items():
        if a.only and not any(o in name for o in a.only):
            continue
        profile(name, f, x1, X)


if __name__ == "__main__":
    main()
