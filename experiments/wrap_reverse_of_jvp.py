"""Reverse mode of a wrapped muscle's Jacobian-vector product (issue 10 item 4).

Users take ``jax.grad`` of losses built from ``J = ∂g/∂Y · J_Y`` (a jvp). This differentiates, in
reverse, the jvp of a two-wrap muscle's length and mass points (OpenSim's passes, the cylinder
slide, the ellipsoid's implicit-function rule, the segment choice) and compares with forward mode.
Too slow to compile for the test suite (minutes); run ``python experiments/wrap_reverse_of_jvp.py``.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
import musculax  # noqa: E402,F401  (float64)
from musculax.wrapping import geometry as G  # noqa: E402
from musculax.wrapping.muscle_path import wrapped_geometry  # noqa: E402
from test_wrapping_iterations import two_wrap_muscle  # noqa: E402


def main():
    Y, m, r, d, s = two_wrap_muscle()
    alpha = G.midpoint_fractions(4)
    W = lambda y: wrapped_geometry(("cylinder", "ellipsoid"), ("+x", "z"), "opensim", y, m, r, d, s, alpha, 16)  # noqa: E731
    v = jnp.asarray(np.random.default_rng(0).normal(size=Y.shape)) * 0.01
    x = lambda y: jnp.sum(W(y)[2] * jnp.arange(12.0).reshape(4, 3)) + W(y)[0]  # noqa: E731
    d1 = lambda y: jax.jvp(x, (y,), (v,))[1]  # noqa: E731
    t0 = time.perf_counter()
    rev = np.asarray(jax.jit(jax.grad(d1))(Y))
    t1 = time.perf_counter()
    fwd = np.asarray(jax.jit(jax.jacfwd(d1))(Y))
    t2 = time.perf_counter()
    err = np.max(np.abs(rev - fwd)) / np.max(np.abs(fwd))
    print(f"grad of the jvp vs forward mode: relative {err:.1e} (finite: {np.all(np.isfinite(rev))}); "
          f"compile+run reverse {t1 - t0:.0f} s, forward {t2 - t1:.0f} s")
    return 0 if np.all(np.isfinite(rev)) and err < 1e-12 else 1


if __name__ == "__main__":
    raise SystemExit(main())
