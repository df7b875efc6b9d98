"""One muscle's wrapped path, before and after issue 10 item 4: ``wrapped_geometry`` per wrap group.

For each wrap group of arm26 and Rajagopal2016 (the group's muscles in one ``vmap``, inputs
gathered from the model's path points at random states), times the frozen copy of the code at the
start of the branch (``benchmarks/wrap_legacy``, "old") and the current one ("new"), side by side:

* lengths ``L`` and lengths + ``J_Lq = ∂L/∂Y · J_Y`` (forward mode, as ``paths.wrapped`` forms it);
* one jitted call (one state) and batched over ``--batch`` states (per-state cost);
* compile time (trace + lower + compile) and optimized HLO size of the single-call programs;
* ``--what MP``: mass points with ``J_kq`` and ``J̇_kq q̇`` (jvp of jvp), as the dynamics' exact mode.

Times are the smallest of repeated calls (robust to other processes on a shared machine).

Prints a Markdown table with new/old ratios and the largest difference between the two results.
``--cache FILE`` keeps the "old" rows in a JSON file (they take minutes), ``--only`` filters groups.

    PYTHONPATH=src .venv/bin/python benchmarks/bench_wrap_geometry.py [--models ../shared/models]
        [--batch 256] [--cache /tmp/old.json] [--only TRIlong BIClong] [--impl both|old|new]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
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
from musculax.wrapping import muscle_path as new_mp  # noqa: E402
from musculax.wrapping.geometry import QUADRANTS  # noqa: E402
from timing import timed_call  # noqa: E402
from wrap_legacy import muscle_path as old_mp  # noqa: E402

IMPLS = {"old": old_mp.wrapped_geometry, "new": new_mp.wrapped_geometry}


def _states(model, n, seed):
    rng = np.random.default_rng(seed)
    lo, hi = np.asarray(model.q_lower), np.asarray(model.q_upper)
    lo, hi = np.where(np.isfinite(lo), lo, -1.0), np.where(np.isfinite(hi), hi, 1.0)
    return jnp.asarray(rng.uniform(lo, hi, (n, model.nq)))


def group_inputs(model, q, ix, W):
    """``(Y, J_Y, mask, ranges)`` of muscles ``ix`` at states ``q`` (B, nq): leading dims (B, n)."""
    def one(qq):
        pts = path_points(model, forward_kinematics(model, qq))
        Y, JY, _, m, r = pw._inputs(model, pts, ix, W)
        return Y, JY, m, r
    return jax.jit(jax.vmap(one))(q)


def group_functions(model, kinds, quads, ix, geo, mp=False):
    """``fL(Y, JY, m, r)`` and ``fLJ`` of one state (group's muscles vmapped), for implementation ``geo``;
    with ``mp`` also ``fMP``: mass points with J and J̇q̇ (the dynamics' exact mode)."""
    W = len(kinds)
    dims, sid = model.wrap_dims[ix, :W], model.wrap_surface_id[ix, :W]
    alpha = model.mp_alpha[0, :1]

    def g(Yi, mi, ri, di, si):
        return geo(kinds, quads, model.wrap_method, Yi, mi, ri, di, si, alpha, model.wrap_arc_segments)[0]

    def fL(Y, JY, m, r):
        return jax.vmap(g)(Y, m, r, dims, sid)

    def fLJ(Y, JY, m, r):
        def one(Yi, JYi, mi, ri, di, si):
            f = lambda yy: g(yy, mi, ri, di, si)  # noqa: E731
            return pw._value_along_q(f, Yi, JYi)
        return jax.vmap(one)(Y, JY, m, r, dims, sid)

    def fMP(Y, JY, m, r):
        # mass points x, J_kq, J̇_kq q̇ as paths.wrapped._exact_points forms them (Ẏ := J_Y·1, b_Y := 0)
        def one(Yi, JYi, mi, ri, di, si, a):
            x = lambda yy: geo(kinds, quads, model.wrap_method, yy, mi, ri, di, si, a, model.wrap_arc_segments)[2]  # noqa: E731
            Yd = JYi.sum(-1)
            vel = lambda yy: jax.jvp(x, (yy,), (Yd,))[1]  # noqa: E731
            return pw._value_along_q(x, Yi, JYi) + (jax.jvp(vel, (Yi,), (Yd,))[1],)
        return jax.vmap(one)(Y, JY, m, r, dims, sid, model.mp_alpha[ix])

    return (fL, fLJ, fMP) if mp else (fL, fLJ)


def measure(fn, one, batch, repeats, batched=True):
    """Compile time, HLO size, one call (s), batched per state (s), and the batched (else single) results."""
    t0 = time.perf_counter()
    c = jax.jit(fn).lower(*one).compile()
    t_c = time.perf_counter() - t0
    hlo = sum(1 for line in c.as_text().splitlines() if " = " in line)
    t1 = timed_call(c, one, repeats, min)
    if not batched:
        return dict(compile=t_c, hlo=hlo, call=t1), jax.tree_util.tree_map(np.asarray, c(*one))
    fb = jax.jit(jax.vmap(fn))
    t0 = time.perf_counter()
    cb = fb.lower(*batch).compile()
    t_cb = time.perf_counter() - t0
    n = batch[0].shape[0]
    tb = timed_call(cb, batch, max(3, repeats // 10), min) / n
    res = jax.tree_util.tree_map(np.asarray, cb(*batch))
    return dict(compile=t_c, hlo=hlo, call=t1, batch=tb, batch_compile=t_cb), res


def static_quadrant_groups(model):
    """The model's wrap groups split by each slot's quadrant name (the frozen code takes them static)."""
    name = {v: k for k, v in QUADRANTS.items() if not k.startswith("+")}
    out = {}
    for kinds, _, md, ix in pw._groups(model):
        for i in np.asarray(ix):
            q = tuple(name[tuple(int(v) for v in model.wrap_quadrant[i, w])] for w in range(len(kinds)))
            out.setdefault((kinds, q, md), []).append(int(i))
    return [(k, q, md, np.asarray(ix)) for (k, q, md), ix in out.items()]


def groups(models_dir, only):
    out = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for name in ("arm26", "Rajagopal2016"):
            model = mx.load_osim(Path(models_dir) / f"{name}.osim")
            for kinds, quads, md, ix in static_quadrant_groups(model):
                ix = np.asarray(ix)
                label = f"{name} {'+'.join(kinds)} {'/'.join(quads)} ({', '.join(model.muscle_names[i] for i in ix[:3])}" \
                        f"{', …' if len(ix) > 3 else ''}; {len(ix)})"
                key = f"{name}:{model.muscle_names[ix[0]]}"
                if only and not any(o in label for o in only):
                    continue
                out.append((key, label, model, kinds, quads, ix))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", type=Path, default=Path(__file__).resolve().parents[2] / "shared" / "models")
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--repeats", type=int, default=50)
    ap.add_argument("--cache", type=Path, help="JSON file for the old rows (read if present, else written)")
    ap.add_argument("--only", nargs="*", default=None)
    ap.add_argument("--impl", choices=("both", "old", "new"), default="both")
    ap.add_argument("--what", nargs="*", default=["L", "L+J"], help="L, L+J, MP (mass points with J, J̇q̇)")
    ap.add_argument("--mp-batch", action="store_true", help="also batch MP over the states")
    a = ap.parse_args(argv)
    cache = json.loads(a.cache.read_text()) if a.cache and a.cache.exists() else {}
    rows = []
    for key, label, model, kinds, quads, ix in groups(a.models, a.only):
        q = _states(model, a.batch, 0)
        Y, JY, m, r = group_inputs(model, q, ix, len(kinds))
        one = (Y[0], JY[0], m[0], r[0])
        batch = (Y, JY, m, r)
        for what in a.what:
            row = {"group": label, "what": what}
            res = {}
            for impl in ("old", "new"):
                if a.impl not in ("both", impl):
                    continue
                ck = f"{key}|{what}"
                if impl == "old" and ck in cache:
                    row["old"] = cache[ck]["m"]
                    res["old"] = [np.asarray(v) for v in cache[ck]["res"]]
                    continue
                fns = dict(zip(("L", "L+J", "MP"), group_functions(model, kinds, quads, ix, IMPLS[impl], mp=True)))
                meas, out = measure(fns[what], one, batch, a.repeats, batched=what != "MP" or a.mp_batch)
                row[impl] = meas
                res[impl] = [np.asarray(v) for v in (out if isinstance(out, tuple) else (out,))]
                if impl == "old" and a.cache:
                    cache[ck] = {"m": meas, "res": [v.tolist() for v in res[impl]]}
                    a.cache.write_text(json.dumps(cache))
                print(label, what, impl, {k: round(v, 6) for k, v in meas.items()}, flush=True)
            if "old" in res and "new" in res:
                row["diff"] = max(float(np.max(np.abs(u - v))) for u, v in zip(res["old"], res["new"]))
            rows.append(row)
    print()
    print(table(rows, a.batch))


def table(rows, batch):
    def f(row, impl, k, scale, fmt):
        return fmt.format(row[impl][k] * scale) if k in row.get(impl, {}) else "—"

    def ratio(row, k):
        return f"{row['old'][k] / row['new'][k]:.1f}×" if k in row.get("old", {}) and k in row.get("new", {}) else "—"

    out = [f"| group | what | one call old / new (µs) | speed-up | batched ×{batch}, per state old / new (µs) | speed-up "
           "| compile old / new (s) | HLO instrs old / new | max |old − new| |",
           "|---|---|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        out.append(f"| {r['group']} | {r['what']} | {f(r, 'old', 'call', 1e6, '{:.0f}')} / {f(r, 'new', 'call', 1e6, '{:.0f}')} "
                   f"| {ratio(r, 'call')} | {f(r, 'old', 'batch', 1e6, '{:.1f}')} / {f(r, 'new', 'batch', 1e6, '{:.1f}')} "
                   f"| {ratio(r, 'batch')} | {f(r, 'old', 'compile', 1, '{:.1f}')} / {f(r, 'new', 'compile', 1, '{:.1f}')} "
                   f"| {f(r, 'old', 'hlo', 1, '{:.0f}')} / {f(r, 'new', 'hlo', 1, '{:.0f}')} "
                   f"| {r['diff']:.1e} |" if "diff" in r else
                   f"| {r['group']} | {r['what']} | {f(r, 'old', 'call', 1e6, '{:.0f}')} / {f(r, 'new', 'call', 1e6, '{:.0f}')} "
                   f"| — | {f(r, 'old', 'batch', 1e6, '{:.1f}')} / {f(r, 'new', 'batch', 1e6, '{:.1f}')} | — "
                   f"| {f(r, 'old', 'compile', 1, '{:.1f}')} / {f(r, 'new', 'compile', 1, '{:.1f}')} "
                   f"| {f(r, 'old', 'hlo', 1, '{:.0f}')} / {f(r, 'new', 'hlo', 1, '{:.0f}')} | — |")
    return "\n".join(out)


if __name__ == "__main__":
    main()
