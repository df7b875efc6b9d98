"""Reference values of one muscle's wrapped path from the code at the start of branch ``wrapfast``.

Writes ``tests/data/wrap_reference.npz``: for wrap groups of arm26 and Rajagopal2016 (incl. several-wrap
muscles), random states, the inputs of :func:`musculax.wrapping.muscle_path.wrapped_geometry` and what the
frozen copy ``benchmarks/wrap_legacy`` returns: length, segment lengths, mass points at 5 midpoint
fractions, and ``∂L/∂Y``. ``tests/test_wrapping_iterations.py`` checks the current code against it.

    PYTHONPATH=src .venv/bin/python benchmarks/make_wrap_reference.py [--models ../shared/models]
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import musculax as mx  # noqa: E402
from musculax.kinematics import forward_kinematics  # noqa: E402
from musculax.paths import path_points  # noqa: E402
from musculax.paths import wrapped as pw  # noqa: E402
from musculax.wrapping.geometry import midpoint_fractions  # noqa: E402
from bench_wrap_geometry import static_quadrant_groups  # noqa: E402
from wrap_legacy.muscle_path import wrapped_geometry  # noqa: E402

#: (model, first muscle of the group, states, muscles kept): several wraps (TRIlong, gas), ellipsoids,
#: quadrant and "all" cylinders
GROUPS = [("arm26", "TRIlat", 48, 3), ("arm26", "TRIlong", 96, 1), ("arm26", "BIClong", 48, 1),
          ("Rajagopal2016", "glmax1_r", 32, 2), ("Rajagopal2016", "gaslat_r", 48, 4),
          ("Rajagopal2016", "addbrev_r", 16, 8)]
K = 5


def group_case(model, first, n_states, n_keep, seed):
    for kinds, quads, _, ix in static_quadrant_groups(model):
        ix = np.asarray(ix)
        if model.muscle_names[ix[0]] == first:
            break
    else:
        raise KeyError(first)
    ix = ix[:n_keep]
    W = len(kinds)
    rng = np.random.default_rng(seed)
    lo, hi = np.asarray(model.q_lower), np.asarray(model.q_upper)
    lo, hi = np.where(np.isfinite(lo), lo, -1.0), np.where(np.isfinite(hi), hi, 1.0)
    q = jnp.asarray(rng.uniform(lo, hi, (n_states, model.nq)))

    def inputs(qq):
        pts = path_points(model, forward_kinematics(model, qq))
        Y, _, _, m, r = pw._inputs(model, pts, ix, W)
        return Y, m, r

    Y, m, r = jax.jit(jax.vmap(inputs))(q)
    dims, sid = np.asarray(model.wrap_dims[ix, :W]), np.asarray(model.wrap_surface_id[ix, :W])
    alpha = midpoint_fractions(K)

    def g(Yi, mi, ri, di, si):
        return wrapped_geometry(kinds, quads, model.wrap_method, Yi, mi, ri, di, si, alpha, model.wrap_arc_segments)

    def one(Yi, mi, ri, di, si):
        L, seg, x = g(Yi, mi, ri, di, si)
        return L, seg, x, jax.jacfwd(lambda yy: g(yy, mi, ri, di, si)[0])(Yi)

    L, seg, x, dL = jax.jit(jax.vmap(jax.vmap(one), (0, 0, 0, None, None)))(Y, m, r, dims, sid)
    return dict(kinds=np.array(kinds), quads=np.array(quads), method=np.array(model.wrap_method),
                arc_segments=np.array(model.wrap_arc_segments), Y=np.asarray(Y), mask=np.asarray(m),
                in_range=np.asarray(r), dims=dims, sid=sid, L=np.asarray(L), seg=np.asarray(seg), x=np.asarray(x),
                dL=np.asarray(dL))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", type=Path, default=Path(__file__).resolve().parents[2] / "shared" / "models")
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parents[1] / "tests" / "data" /
                    "wrap_reference.npz")
    a = ap.parse_args(argv)
    out = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        models = {n: mx.load_osim(a.models / f"{n}.osim") for n in {g[0] for g in GROUPS}}
    for k, (name, first, n_states, n_keep) in enumerate(GROUPS):
        case = group_case(models[name], first, n_states, n_keep, seed=100 + k)
        for key, v in case.items():
            out[f"{name}:{first}:{key}"] = v
        print(name, first, {kk: v.shape for kk, v in case.items() if v.ndim}, flush=True)
    a.out.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(a.out, **out)
    print("wrote", a.out, a.out.stat().st_size, "bytes")


if __name__ == "__main__":
    main()
