"""The performance suite of issue 10: musculax against OpenSim 4.6, MuJoCo and its own previous version,
each ratio measured in this one script on this machine.

    python -m benchmarks [--write docs/BENCHMARKS.md] [--baseline-rev f8b14e9] [--smoke] [--only NAME …]

Parts (``--only`` picks some): ``fd`` forward dynamics batched and single vs OpenSim's per-state
loop (arm26, leg6dof9musc, Rajagopal2016; massless and physiological muscle mass); ``paths``
lengths and moment arms batched vs OpenSim; ``rk4`` one RK4 step inside ``simulate`` vs the
previous version (``--baseline-rev``, run from a git worktree of that commit in a subprocess) and
vs MuJoCo's RK4 step for the same arm written as MJCF here; ``grad`` reverse-mode gradient of a
trajectory loss vs the forward run; ``throughput`` simulated seconds per wall second for batches of
arm trajectories; ``float32`` error and speed of the float32 option; ``compile`` first-compile time
of the public functions in fresh processes; ``forward`` muscle-driven simulation of 1 s vs OpenSim's
Manager at matched accuracy, single and batched (issue 11: :mod:`benchmarks.bench_forward`, its own
section of docs/BENCHMARKS.md). ``--smoke`` runs every part at toy sizes (CI checks only that it
completes with finite numbers).

OpenSim is called per state from Python (set Q and U, realize, read), which adds Python's overhead
to OpenSim's side, as a user's script would. Timings are medians of repeats after a warm-up.
"""

from __future__ import annotations

import argparse
import contextlib
import datetime
import json
import math
import os
import platform
import re
import subprocess
import sys
import tempfile
import textwrap
import time
import warnings
from pathlib import Path

import numpy as np

from . import bench_forward
from .timing import median_time

ROOT = Path(__file__).resolve().parents[1]
MODELS = ROOT.parent / "shared" / "models"
SECTION = "## Performance suite (issue 10)"


# ----------------------------------------------------------------- helpers
def _median_time(fn, repeats, warm=1):
    return median_time(fn, repeats, warm)


def _block(x):
    import jax

    return jax.block_until_ready(x)


def _load(name, mass):
    import musculax as mx

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return mx.load_osim(MODELS / f"{name}.osim", **({} if mass == "none" else {"muscle_mass": mass}))


def _states(model, n, seed=0):
    lo, hi = np.asarray(model.q_lower), np.asarray(model.q_upper)
    lo, hi = np.where(np.isfinite(lo), lo, -1.0), np.where(np.isfinite(hi), hi, 1.0)
    mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    rng = np.random.default_rng(seed)
    q = mid + 0.8 * half * rng.uniform(-1, 1, (n, model.nq))
    return q, rng.normal(size=(n, model.nq))


class OpenSimOracle:
    """One OpenSim model with muscles' forces off, set per state from our full coordinates."""

    def __init__(self, name, model):
        import opensim as osim

        from musculax.validation import coordinate_mobility_map

        self.osim = osim
        self.m = osim.Model(str(MODELS / f"{name}.osim"))
        for i in range(self.m.getMuscles().getSize()):
            self.m.getMuscles().get(i).set_appliesForce(False)
        self.s = self.m.initSystem()
        names = list(model.all_coordinate_names)
        self.P = coordinate_mobility_map(self.m, self.s, names)   # u = P q̇_all (and q = P q_all here)
        self.muscles = [self.m.getMuscles().get(i) for i in range(self.m.getMuscles().getSize())]
        self.model = model

    def full(self, q, qd):
        import jax.numpy as jnp

        from musculax.kinematics import coordinates_all

        qa, ja, qda, _ = coordinates_all(self.model, jnp.asarray(q), jnp.asarray(qd))
        return self.P @ np.asarray(qa), self.P @ np.asarray(qda)

    def set(self, Q, U):
        osim = self.osim
        self.s.setQ(osim.Vector(Q.tolist()))
        self.s.setU(osim.Vector(U.tolist()))

    def forward_loop(self, QU):
        for Q, U in QU:
            self.set(Q, U)
            self.m.realizeAcceleration(self.s)
            self.s.getUDot()

    def lengths_loop(self, QU):
        for Q, U in QU:
            self.set(Q, U)
            self.m.realizePosition(self.s)
            for mu in self.muscles:
                mu.getLength(self.s)

    def moment_arm_loop(self, QU, coords):
        cs = [self.m.getCoordinateSet().get(c) for c in coords]
        for Q, U in QU:
            self.set(Q, U)
            self.m.realizePosition(self.s)
            for mu in self.muscles:
                for c in cs:
                    mu.computeMomentArm(self.s, c)


# ----------------------------------------------------------------- parts
def part_fd(cfg):
    import jax
    import jax.numpy as jnp

    import musculax as mx
    from musculax.pipeline import forward

    rows = list(cfg.get("partial", {}).get("fd", []))    # rows of a stopped run (--resume)
    for r in rows:
        if r["mass"] == "none":
            osim_us[r["model"]] = r["opensim_us"]
    for name in cfg["models"]:
        for mass in cfg["masses"]:
            if any(r["model"] == name and r["mass"] == mass for r in rows):
                continue
            if (name, mass) in cfg.get("fd_skip", ()):
                rows.append(dict(model=name, mass=mass, note=cfg["fd_skip"][(name, mass)]))
                continue
            model = _load(name, mass)
            q, qd = _states(model, cfg["batch"])
            tau = np.zeros_like(q)
            qj, qdj, tj = jnp.asarray(q), jnp.asarray(qd), jnp.asarray(tau)
            t0 = time.perf_counter()
            batched = jax.jit(jax.vmap(lambda m, a, b, c: forward(m, a, b, c).qdd, (None, 0, 0, 0))).lower(model, qj, qdj, tj).compile()
            t_compile_b = time.perf_counter() - t0
            t_b = _median_time(lambda: _block(batched(model, qj, qdj, tj)), cfg["repeats"]) / cfg["batch"]
            # the public function on the whole batch (it evaluates large batches in cache-sized chunks)
            _block(mx.forward_dynamics(model, qj, qdj, tj))
            t_api = _median_time(lambda: _block(mx.forward_dynamics(model, qj, qdj, tj)), cfg["repeats"]) / cfg["batch"]
            # one state, its arrays made beforehand as a user's would be (indexing a device array inside
            # the timed call dispatches three more programs: ~40 us each, measured 2026-12-24)
            q1, qd1, t1 = qj[0], qdj[0], tj[0]
            t0 = time.perf_counter()
            _block(mx.forward_dynamics(model, q1, qd1, t1))
            t_compile_1 = time.perf_counter() - t0
            t_1 = _median_time(lambda: _block(mx.forward_dynamics(model, q1, qd1, t1)), cfg["repeats"] * 20)
            row = dict(model=name, mass=mass, nq=model.nq, batch=cfg["batch"], batched_us=t_b * 1e6, api_us=t_api * 1e6,
                       single_us=t_1 * 1e6,
                       compile_batched_s=t_compile_b, compile_single_s=t_compile_1)
            if mass == "none":
                o = OpenSimOracle(name, model)
                n = cfg["opensim_states"]
                QU = [o.full(q[i], qd[i]) for i in range(n)]
                row["opensim_us"] = _median_time(lambda: o.forward_loop(QU), max(1, cfg["repeats"] // 2)) / n * 1e6
                osim_us[name] = row["opensim_us"]
            row["opensim_us"] = osim_us.get(name, float("nan"))
            row["ratio_batched"] = row["opensim_us"] / row["batched_us"]
            row["ratio_api"] = row["opensim_us"] / row["api_us"]
            row["ratio_single"] = row["opensim_us"] / row["single_us"]
            rows.append(row)
            print("fd", {k: (round(v, 3) if isinstance(v, float) else v) for k, v in row.items()}, flush=True)
            cfg.get("checkpoint", lambda *_: None)("fd", rows)
    return rows


osim_us: dict = {}


def part_paths(cfg):
    import jax
    import jax.numpy as jnp

    import musculax as mx

    rows = []
    for name in cfg["path_models"]:
        model = _load(name, "none")
        q, qd = _states(model, cfg["path_batch"], seed=1)
        qj = jnp.asarray(q)
        t0 = time.perf_counter()
        c = jax.jit(mx.lengths_and_moment_arms).lower(model, qj).compile()
        t_compile = time.perf_counter() - t0
        t_b = _median_time(lambda: _block(c(model, qj)), cfg["repeats"]) / cfg["path_batch"]
        cl = jax.jit(mx.muscle_lengths).lower(model, qj).compile()
        t_l = _median_time(lambda: _block(cl(model, qj)), cfg["repeats"]) / cfg["path_batch"]
        o = OpenSimOracle(name, model)
        n = cfg["opensim_states"]
        QU = [o.full(q[i], qd[i]) for i in range(n)]
        t_ol = _median_time(lambda: o.lengths_loop(QU), max(1, cfg["repeats"] // 2)) / n
        nm_ = max(1, min(n, cfg["moment_arm_states"]))
        t_om = _median_time(lambda: o.moment_arm_loop(QU[:nm_], model.coordinate_names), 1, warm=0) / nm_
        row = dict(model=name, muscles=model.n_muscles, nq=model.nq, batch=cfg["path_batch"], compile_s=t_compile,
                   lengths_us=t_l * 1e6, lengths_moment_arms_us=t_b * 1e6, opensim_lengths_us=t_ol * 1e6,
                   opensim_lengths_moment_arms_us=(t_ol + t_om) * 1e6)
        row["ratio_lengths"] = row["opensim_lengths_us"] / row["lengths_us"]
        row["ratio_lengths_moment_arms"] = row["opensim_lengths_moment_arms_us"] / row["lengths_moment_arms_us"]
        rows.append(row)
        print("paths", {k: (round(v, 3) if isinstance(v, float) else v) for k, v in row.items()}, flush=True)
    return rows


RK4_SNIPPET = textwrap.dedent("""
    import json, statistics, sys, time, warnings
    warnings.simplefilter("ignore")
    import jax, jax.numpy as jnp, numpy as np
    import musculax as mx
    name, steps, repeats = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    models = sys.argv[4]
    if name == "example_arm":
        model = mx.models.arm()
    elif name == "example_arm_massless":
        model = mx.models.arm(inertial=False)
    else:
        base, mass = name.split(":")
        model = mx.load_osim(f"{models}/{base}.osim", **({} if mass == "none" else {"muscle_mass": mass}))
    q0 = jnp.asarray(np.clip(np.asarray(model.q_default) + 0.1, np.asarray(model.q_lower), np.asarray(model.q_upper)))
    s0 = mx.State(q0, jnp.zeros(model.nq))
    f = jax.jit(lambda m, s: mx.simulate(m, s, None, dt=1e-4, n_steps=steps, integrator="rk4").q[-1])
    t0 = time.perf_counter(); c = f.lower(model, s0).compile(); tc = time.perf_counter() - t0
    jax.block_until_ready(c(model, s0))
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter(); jax.block_until_ready(c(model, s0)); ts.append(time.perf_counter() - t0)
    print(json.dumps({"step_us": statistics.median(ts) / steps * 1e6, "compile_s": tc}))
""")


def _rk4_in_subprocess(name, steps, repeats, src=None, timeout=1800):
    env = dict(os.environ)
    if src is not None:
        env["PYTHONPATH"] = str(src)
        # the previous version as it ran: without the XLA:CPU flags this process's `import musculax` put in
        # $XLA_FLAGS (the child would inherit them; f8b14e9 set none)
        from musculax import cache
        if cache.xla_defaults_applied:
            kept = [f for f in env.get("XLA_FLAGS", "").split() if f not in cache.xla_cpu_defaults()]
            env["XLA_FLAGS"] = " ".join(kept)
    try:
        out = subprocess.run([sys.executable, "-c", RK4_SNIPPET, name, str(steps), str(repeats), str(MODELS)],
                             env=env, capture_output=True, text=True, timeout=timeout, check=True)
        return json.loads(out.stdout.strip().splitlines()[-1])
    except subprocess.TimeoutExpired:
        return {"step_us": float("nan"), "compile_s": float("inf"), "note": f"no result in {timeout} s"}
    except subprocess.CalledProcessError as e:
        return {"step_us": float("nan"), "compile_s": float("nan"), "note": e.stderr.strip().splitlines()[-1][:120]}


@contextlib.contextmanager
def _baseline_worktree(rev):
    """A git worktree of ``rev`` (the previous version) in a temporary folder, removed afterwards."""
    if rev is None:
        yield None
        return
    d = tempfile.mkdtemp(prefix="musculax-baseline-")
    subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "-f", d, rev], check=True,
                   capture_output=True)
    try:
        yield Path(d) / "src"
    finally:
        subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", d], capture_output=True)


def mujoco_arm_xml(model):
    """The example arm's skeleton (shoulder and elbow hinges about z, de Leva segments) as MJCF.

    Same masses, centres of mass and inertias as ``musculax.models.arm(inertial=False)``; MuJoCo
    has no distributed muscle mass, so this is the massless comparison. No contacts, no damping."""
    m = np.asarray(model.body_mass)
    com = np.asarray(model.body_com)
    I = np.asarray(model.body_inertia)
    pf = np.asarray(model.parent_frame_p)
    g = np.asarray(model.gravity)

    def body(i, pos, inner):
        full = I[i]
        return (f'<body name="b{i}" pos="{pos[0]} {pos[1]} {pos[2]}"><joint type="hinge" axis="0 0 1"/>'
                f'<inertial pos="{com[i][0]} {com[i][1]} {com[i][2]}" mass="{m[i]}" '
                f'fullinertia="{full[0,0]} {full[1,1]} {full[2,2]} {full[0,1]} {full[0,2]} {full[1,2]}"/>{inner}</body>')

    return (f'<mujoco><option timestep="1e-4" integrator="RK4" gravity="{g[0]} {g[1]} {g[2]}">'
            f'<flag contact="disable" constraint="disable"/></option><worldbody>'
            f'{body(1, pf[1], body(2, pf[2], ""))}</worldbody></mujoco>')


def part_rk4(cfg):
    import mujoco
    from mujoco import rollout

    import musculax as mx

    rows = []
    names = cfg["rk4_models"]
    with _baseline_worktree(cfg["baseline_rev"]) as old_src:
        for name in names:
            new = _rk4_in_subprocess(name, cfg["rk4_steps"], cfg["repeats"])
            base = old_src and name in cfg.get("rk4_baseline_models", names)
            old = _rk4_in_subprocess(name, cfg["rk4_steps"], cfg["repeats"], old_src) if base else None
            row = dict(model=name, step_us=new["step_us"], compile_s=new["compile_s"])
            if old is not None:
                row.update(previous_step_us=old["step_us"], previous_compile_s=old["compile_s"],
                           speedup=old["step_us"] / new["step_us"], previous_note=old.get("note", ""))
            rows.append(row)
            print("rk4", row, flush=True)
    # MuJoCo: the same arm skeleton, RK4 at the same step, one trajectory and a batch via rollout
    arm = mx.models.arm(inertial=False)
    mm = mujoco.MjModel.from_xml_string(mujoco_arm_xml(arm))
    d = mujoco.MjData(mm)
    n = cfg["rk4_steps"]
    state0 = np.zeros((1, mujoco.mj_stateSize(mm, mujoco.mjtState.mjSTATE_FULLPHYSICS)))
    d.qpos[:] = [0.6, 1.0]
    mujoco.mj_getState(mm, d, state0[0], mujoco.mjtState.mjSTATE_FULLPHYSICS)
    ctrl = np.zeros((1, n, mm.nu))
    t = _median_time(lambda: rollout.rollout(mm, d, state0, ctrl), cfg["repeats"]) / n
    ex = [r for r in rows if r["model"] == "example_arm_massless"]
    rows.append(dict(model="MuJoCo arm (MJCF, massless)", step_us=t * 1e6,
                     ratio_vs_musculax=(ex[0]["step_us"] / (t * 1e6)) if ex else float("nan")))
    print("rk4 mujoco", rows[-1], flush=True)
    return rows


def part_grad(cfg):
    import jax
    import jax.numpy as jnp

    import musculax as mx

    arm = mx.models.arm(inertial=cfg["grad_inertial"])
    n = cfg["grad_steps"]
    s0 = mx.State(jnp.array([0.6, 1.0]), jnp.zeros(2))
    tau = 0.3 * jnp.ones((n, 2))

    def loss(s, u):
        tr = mx.simulate(arm, s, u, dt=1e-3, n_steps=n, integrator="rk4")
        return jnp.sum(tr.q[-1] ** 2) + 1e-3 * jnp.sum(tr.qd ** 2)

    f = jax.jit(loss)
    g = jax.jit(jax.grad(loss, argnums=(0, 1)))
    t0 = time.perf_counter()
    _block(f(s0, tau))
    cf = time.perf_counter() - t0
    t0 = time.perf_counter()
    _block(g(s0, tau))
    cg = time.perf_counter() - t0
    tf = _median_time(lambda: _block(f(s0, tau)), cfg["repeats"])
    tg = _median_time(lambda: _block(g(s0, tau)), cfg["repeats"])
    row = dict(model="example arm" + ("" if cfg["grad_inertial"] else " (massless)"), steps=n, forward_ms=tf * 1e3, gradient_ms=tg * 1e3, ratio=tg / tf,
               compile_forward_s=cf, compile_gradient_s=cg)
    print("grad", row, flush=True)
    return [row]


def part_throughput(cfg):
    import jax.numpy as jnp

    import musculax as mx

    arm = mx.models.arm()
    rows = []
    n, dt = cfg["tp_steps"], 1e-3
    for B in cfg["tp_batches"]:
        rng = np.random.default_rng(B)
        q0 = jnp.asarray(rng.uniform(0.2, 1.2, (B, 2)))
        s0 = mx.State(q0, jnp.zeros_like(q0))
        run = lambda: _block(mx.simulate_batch(arm, s0, None, dt=dt, n_steps=n).q)  # noqa: E731
        t0 = time.perf_counter()
        run()
        first = time.perf_counter() - t0
        t = _median_time(run, max(1, cfg["repeats"] // 2), warm=0)
        rows.append(dict(batch=B, steps=n, wall_s=t, first_call_s=first, sim_s_per_wall_s=B * n * dt / t,
                         us_per_trajectory_step=t / (B * n) * 1e6))
        print("throughput", rows[-1], flush=True)
    return rows


def part_float32(cfg):
    import jax.numpy as jnp

    import musculax as mx

    rows = []
    models = {"example arm": lambda: mx.models.arm(), "leg6dof9musc": lambda: _load("leg6dof9musc", "none")}
    for label in cfg["f32_models"]:
        model = models[label]()
        B, n = cfg["f32_batch"], cfg["f32_steps"]
        q, _ = _states(model, B, seed=3)
        s0 = mx.State(jnp.asarray(q), jnp.zeros((B, model.nq)))
        out = {}
        for dt_name, dtype in (("f64", None), ("f32", jnp.float32)):
            run = lambda: _block(mx.simulate_batch(model, s0, None, dt=1e-4, n_steps=n, dtype=dtype).q)  # noqa: E731
            qs = run()
            out[dt_name] = (np.asarray(qs, float), _median_time(run, max(1, cfg["repeats"] // 2), warm=0))
        err = float(np.max(np.abs(out["f32"][0] - out["f64"][0])))
        rows.append(dict(model=label, batch=B, steps=n, max_abs_error=err, speedup=out["f64"][1] / out["f32"][1]))
        print("float32", rows[-1], flush=True)
    return rows


COMPILE_SNIPPET = textwrap.dedent("""
    import json, sys, time, warnings
    warnings.simplefilter("ignore")
    import jax, jax.numpy as jnp
    import musculax as mx
    name, mass, fn, models = sys.argv[1:5]
    model = mx.load_osim(f"{models}/{name}.osim", **({} if mass == "none" else {"muscle_mass": mass}))
    q = model.q_default; qd = jnp.zeros(model.nq)
    call = {"forward_dynamics": lambda: mx.forward_dynamics(model, q, qd, qd),
            "mass_matrix": lambda: mx.mass_matrix(model, q),
            "lengths_and_moment_arms": lambda: mx.lengths_and_moment_arms(model, q)}[fn]
    t0 = time.perf_counter(); jax.block_until_ready(call()); print(json.dumps({"seconds": time.perf_counter() - t0}))
""")


def part_compile(cfg):
    rows = []
    for name in cfg["compile_models"]:
        for fn in ("forward_dynamics", "mass_matrix", "lengths_and_moment_arms"):
            env = dict(os.environ, MUSCULAX_NO_CACHE="1")
            try:
                out = subprocess.run([sys.executable, "-c", COMPILE_SNIPPET, name, "physiological", fn, str(MODELS)],
                                     env=env, capture_output=True, text=True, timeout=cfg["compile_timeout"], check=True)
                s = json.loads(out.stdout.strip().splitlines()[-1])["seconds"]
            except subprocess.TimeoutExpired:
                s = float("inf")
            rows.append(dict(model=name, mass="physiological", function=fn, first_call_s=s))
            print("compile", rows[-1], flush=True)
    return rows


PARTS = {"fd": part_fd, "paths": part_paths, "rk4": part_rk4, "grad": part_grad, "throughput": part_throughput,
         "float32": part_float32, "compile": part_compile, "forward": bench_forward.part_forward}

FULL = dict(models=("arm26", "leg6dof9musc", "Rajagopal2016"), masses=("none", "physiological"), batch=1000, repeats=7, opensim_states=200,
            path_models=("arm26", "Rajagopal2016"), path_batch=1000, moment_arm_states=5,
            rk4_models=("example_arm", "example_arm_massless", "leg6dof9musc:none", "leg6dof9musc:physiological",
                        "Rajagopal2016:none"), rk4_steps=500,
            # (Rajagopal2016 with muscle mass was skipped here until 2026-12-22: its batched forward dynamics
            # did not compile in 30 min then; it compiles in about a minute now. fd_skip still takes such rows.)
            fd_skip={},
            # the previous version's Rajagopal2016 RK4 step does not compile in 30 min (issue 10: 4.6 ms
            # massless, measured then by hand), so it is not rerun
            rk4_baseline_models=("example_arm", "example_arm_massless", "leg6dof9musc:none",
                                 "leg6dof9musc:physiological"),
            grad_steps=500, grad_inertial=True, tp_batches=(1, 64, 1024, 8192), tp_steps=1000, f32_batch=256,
            f32_steps=1000, f32_models=("example arm", "leg6dof9musc"),
            compile_models=("arm26", "Rajagopal2016"), compile_timeout=600, **bench_forward.FULL)
SMOKE = dict(models=("leg6dof9musc",), masses=("none",), batch=8, repeats=2, opensim_states=4, path_models=("leg6dof9musc",), path_batch=4,
             moment_arm_states=1, rk4_models=("example_arm_massless",), rk4_steps=10, grad_steps=10, grad_inertial=False,
             tp_batches=(4,), tp_steps=10, f32_batch=2, f32_steps=10, f32_models=("leg6dof9musc",), compile_models=(),
             compile_timeout=600, **bench_forward.SMOKE)


# ----------------------------------------------------------------- report
def _fmt(v, nd=1):
    if isinstance(v, float):
        if math.isinf(v):
            return "∞"
        if math.isnan(v):
            return "—"
        return f"{v:.{nd}f}" if abs(v) < 1e5 else f"{v:.3g}"
    return str(v)


def _header(meta):
    return [f"Command: `{meta['command']}`  ", f"Date: {meta['date']}  ",
            f"Machine: {meta['machine']}; {meta['versions']}; load average {meta['load_start']} at start, "
            f"{meta['load_end']} at end.", ""]


def report(results, meta):
    """The issue-10 section (every part but ``forward``, which has its own: :func:`bench_forward.report`)."""
    out = _header(meta)
    if "fd" in results:
        out += ["**Forward dynamics** (q̈ at random states in range; musculax vmap: one jitted `jax.vmap` of "
                "`pipeline.forward` over the batch; public: `mx.forward_dynamics` on the whole batch (chunked); "
                "single: one `mx.forward_dynamics` call; OpenSim: per-state loop, muscles' forces off, "
                "`setQ`/`setU`/`realizeAcceleration`/`getUDot`; ratio = OpenSim per state / musculax per state):", "",
                "| model | muscle mass | nq | musculax vmap (µs/state) | musculax public, batched (µs/state) "
                "| musculax single call (µs) | OpenSim loop (µs/state) | ratio vmap | ratio public batched | ratio single "
                "| compile vmap (s) |", "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
        for r in results["fd"]:
            if "note" in r:
                out.append(f"| {r['model']} | {r['mass']} | | {r['note']} | | | | | | | |")
                continue
            out.append(f"| {r['model']} | {r['mass']} | {r['nq']} | {_fmt(r['batched_us'], 2)} | {_fmt(r.get('api_us'), 2)} | "
                       f"{_fmt(r['single_us'])} | {_fmt(r['opensim_us'])} | {_fmt(r['ratio_batched'])}× | "
                       f"{_fmt(r.get('ratio_api'))}× | {_fmt(r['ratio_single'], 2)}× | {_fmt(r['compile_batched_s'])} |")
        out.append("")
    if "paths" in results:
        out += ["**Muscle lengths and moment arms** (all wraps; musculax batched over the states; OpenSim per state: "
                "`realizePosition` and `getLength` of every muscle, plus `computeMomentArm` of every muscle for every "
                "coordinate on a few states):", "",
                "| model | muscles | lengths (µs/state) | lengths + moment arms (µs/state) | OpenSim lengths (µs/state) "
                "| OpenSim lengths + moment arms (µs/state) | ratio lengths | ratio lengths + moment arms | compile (s) |",
                "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
        for r in results["paths"]:
            out.append(f"| {r['model']} | {r['muscles']} | {_fmt(r['lengths_us'], 2)} | {_fmt(r['lengths_moment_arms_us'], 2)} | "
                       f"{_fmt(r['opensim_lengths_us'])} | {_fmt(r['opensim_lengths_moment_arms_us'])} | "
                       f"{_fmt(r['ratio_lengths'])}× | {_fmt(r['ratio_lengths_moment_arms'])}× | {_fmt(r['compile_s'])} |")
        out.append("")
    if "rk4" in results:
        out += ["**RK4 step inside `simulate`** (scan of the steps, dt = 1e-4, per step; previous version = "
                f"`{meta.get('baseline_rev')}` run from a worktree in a subprocess of this script, without the XLA:CPU "
                "flags `import musculax` sets now, as it ran):", "",
                "| model | step (µs) | compile (s) | previous step (µs) | previous compile (s) | speed-up |", "|---|---:|---:|---:|---:|---:|"]
        for r in results["rk4"]:
            if "ratio_vs_musculax" in r:
                continue
            out.append(f"| {r['model']} | {_fmt(r['step_us'])} | {_fmt(r['compile_s'])} | {_fmt(r.get('previous_step_us', float('nan')))} | "
                       f"{_fmt(r.get('previous_compile_s', float('nan')))} | {_fmt(r.get('speedup', float('nan')))}× |")
        for r in results["rk4"]:
            if "ratio_vs_musculax" in r:
                out += ["", f"MuJoCo {meta.get('mujoco')}, the same two-hinge arm skeleton as MJCF (RK4, dt = 1e-4, "
                        f"`rollout`): {_fmt(r['step_us'], 2)} µs per step; musculax's massless example arm takes "
                        f"{_fmt(r['ratio_vs_musculax'])}× as long per step (MuJoCo has no distributed muscle mass: "
                        "massless comparison)."]
        out.append("")
    if "grad" in results:
        r = results["grad"][0]
        out += [f"**Gradient** of a {r['steps']}-step RK4 loss of the example arm (inertial muscles) with respect to the "
                f"initial state and every step's torques, reverse mode: {_fmt(r['gradient_ms'])} ms against "
                f"{_fmt(r['forward_ms'])} ms for the forward run ({_fmt(r['ratio'], 2)}×); compile "
                f"{_fmt(r['compile_gradient_s'])} s (forward {_fmt(r['compile_forward_s'])} s).", ""]
    if "throughput" in results:
        out += ["**Aggregate throughput**, example arm (inertial muscles), RK4, dt = 1e-3, `simulate_batch`:", "",
                "| trajectories | steps | wall (s) | simulated s per wall s | µs per trajectory-step | first call (s) |",
                "|---:|---:|---:|---:|---:|---:|"]
        for r in results["throughput"]:
            out.append(f"| {r['batch']} | {r['steps']} | {_fmt(r['wall_s'], 3)} | {_fmt(r['sim_s_per_wall_s'])} | "
                       f"{_fmt(r['us_per_trajectory_step'], 2)} | {_fmt(r['first_call_s'])} |")
        out.append("")
    if "float32" in results:
        out += ["**float32** (`simulate_batch(..., dtype=jnp.float32)` against float64, same states; RK4, dt = 1e-4):", "",
                "| model | trajectories | steps | max abs error (rad, m) | speed-up |", "|---|---:|---:|---:|---:|"]
        for r in results["float32"]:
            out.append(f"| {r['model']} | {r['batch']} | {r['steps']} | {r['max_abs_error']:.2e} | {_fmt(r['speedup'], 2)}× |")
        out.append("")
    if results.get("compile"):
        out += ["**First compile** of public functions, physiological muscle mass, fresh process, no compilation cache:", "",
                "| model | function | first call incl. compile (s) |", "|---|---|---:|"]
        for r in results["compile"]:
            out.append(f"| {r['model']} | {r['function']} | {_fmt(r['first_call_s'])} |")
        out.append("")
    return "\n".join(out)


def write_section(path, body, heading=SECTION):
    text = path.read_text() if path.exists() else "# Benchmarks\n"
    section = f"{heading}\n\n{body.rstrip()}\n"
    pat = re.compile(rf"^{re.escape(heading)}\n.*?(?=^## |\Z)", re.M | re.S)
    text = pat.sub(lambda _: section + "\n", text, count=1).rstrip() + "\n" if pat.search(text) else (
        text.rstrip() + "\n\n" + section)
    from musculax.io.files import write_atomic

    write_atomic(path, text)


def _finite(results):
    bad = []
    for part, rows in results.items():
        for r in rows:
            for k, v in r.items():
                if isinstance(v, float) and not math.isfinite(v) and k not in ("previous_step_us", "previous_compile_s",
                                                                                "speedup", "ratio_vs_musculax",
                                                                                "ref_check"):
                    bad.append(f"{part}.{k}={v}")
    return bad


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__.splitlines()[0])
    ap.add_argument("--write", type=Path, help="rewrite this file's performance section (docs/BENCHMARKS.md)")
    ap.add_argument("--json", type=Path, help="also write the raw numbers here")
    ap.add_argument("--baseline-rev", default=None, help="git revision of the previous version for the RK4 comparison")
    ap.add_argument("--smoke", action="store_true", help="toy sizes (CI)")
    ap.add_argument("--only", nargs="*", choices=sorted(PARTS), default=None)
    ap.add_argument("--resume", action="store_true",
                    help="with --json: keep the parts already in that file (written after each part) and run the rest")
    a = ap.parse_args(argv)
    import jax
    import mujoco

    import musculax  # noqa: F401  (float64)

    cfg = dict(SMOKE if a.smoke else FULL, baseline_rev=a.baseline_rev)
    meta = dict(command="python -m benchmarks " + " ".join(argv if argv is not None else sys.argv[1:]),
                date=datetime.datetime.now().strftime("%Y-%m-%d %H:%M"),
                machine=f"{os.cpu_count()} cores ({platform.machine()}), {jax.default_backend().upper()} backend",
                versions=f"Python {platform.python_version()}, JAX {jax.__version__}, OpenSim 4.6, MuJoCo {mujoco.__version__}, float64",
                load_start=f"{os.getloadavg()[0]:.1f}", baseline_rev=a.baseline_rev, mujoco=mujoco.__version__)
    from musculax.atomic import write_atomic

    results = {}
    if a.resume and a.json and a.json.exists():
        saved = json.loads(a.json.read_text())
        results = saved["results"]
        meta["load_start"] = saved["meta"].get("load_start", meta["load_start"])
    partial = results.pop("partial", {})

    def checkpoint(part, rows):   # a long run that is stopped keeps what it measured (--resume)
        if a.json:
            write_atomic(a.json, json.dumps({"meta": meta, "results": dict(results, partial={part: rows})},
                                            indent=1, default=str))

    cfg.update(partial=partial, checkpoint=checkpoint)
    for name in (a.only or PARTS):
        if name in results:
            continue
        results[name] = PARTS[name](cfg)
        if a.json:
            write_atomic(a.json, json.dumps({"meta": meta, "results": results}, indent=1, default=str))
    meta["load_end"] = f"{os.getloadavg()[0]:.1f}"
    issue10 = {k: v for k, v in results.items() if k != "forward"}
    text = report(issue10, meta) if issue10 else ""
    print(text)
    if a.json:
        write_atomic(a.json, json.dumps({"meta": meta, "results": results}, indent=1, default=str))
    if a.write and issue10:
        write_section(a.write, text)
    if "forward" in results:
        fw = "\n".join(_header(meta)) + "\n" + bench_forward.report(results["forward"])
        print(fw)
        if a.write:
            write_section(a.write, fw, bench_forward.SECTION)
    bad = _finite(results)
    if bad:
        print("non-finite results: " + ", ".join(bad), file=sys.stderr)
        return 1
    return 0
