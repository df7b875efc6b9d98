"""Muscle-driven forward simulation against OpenSim 4.6's Manager (issue 11): wall time to simulate
1 s under the same excitations, at matched accuracy.

    python -m benchmarks --only forward [--smoke] [--write docs/BENCHMARKS.md]

Per model (leg6dof9musc, arm26) and excitation pattern:

* **OpenSim**: the model with a ``PrescribedController`` (``Constant`` per actuator, or a
  ``PiecewiseLinearFunction`` of the 3 Hz sine pattern sampled every 10 ms), ``equilibrateMuscles``,
  then ``Manager.integrate`` to every 10 ms output time (the states are read there), at OpenSim's
  *default* integrator settings (timed) and at accuracy 1e-9 (the reference). Set-up (model,
  ``initSystem``, equilibrium) is not timed.
* **Accuracy matched**: the error of a run is the largest |q − q_ref| over the coordinates and the
  10 ms output times (rad; m for translations). OpenSim at its default accuracy has error
  ``e_osim`` against its 1e-9 run. musculax integrates with fixed-step RK4 from OpenSim's initial
  state (coordinates, speeds, activations, fibre lengths); its step h is the largest of a ladder
  (1 s / N, N a multiple of 100) whose error against OpenSim's 1e-9 run is at most ``e_osim``.
  The ladder is searched with one compiled program (10 steps per call, h traced), so no
  recompilation per candidate.
* **Muscle mass** (``muscle_mass="physiological"``): OpenSim has no muscle mass, so the reference
  is musculax itself at a small step ``h_ref`` (checked on the massless model against OpenSim's
  1e-9 run: column "ref check"), and the target error is OpenSim's default-accuracy error on the
  massless model; the OpenSim time in the ratio is the massless model's.
* **Adaptive**: musculax's error-controlled pairs ``cfg["fw_pairs"]`` (Bosh3, the
  default of muscle-driven runs at loose accuracy, and Tsit5; ``mx.simulate(..., accuracy=A, integrator=pair)``,
  states saved every 10 ms) at the loosest ``A`` of a quarter-decade ladder (``fw_accuracies``,
  loose to tight; ``A`` is traced, so one compiled program; a solve that fails, e.g. a fibre state
  leaving its domain at a loose ``A``, counts as not met after ``MAX_STEPS`` attempted steps) whose error against the
  reference (OpenSim's 1e-9 run; with muscle mass musculax at ``h_ref``, as for RK4) is at most ``e_osim``; timed as one call (``outputs=False``). Work: musculax's derivative
  evaluations and accepted/rejected steps (``Trajectory.stats``) against OpenSim's "number of
  realizations" and steps taken/attempted, read from the Manager's log of one more (untimed)
  default-accuracy run (cumulative over its ``integrate`` calls).
* **Timing**: musculax single = one ``mx.simulate`` call of N steps (``outputs=False``), median
  of repeats after a compiling call (arm26: the search's program, 10 steps per call chained on the
  device, so that one program is compiled instead of two); batch = one ``mx.simulate_batch`` call of B trajectories with
  per-trajectory constant excitations (each level scaled by U(0.5, 1.5)), all from the same
  initial state; OpenSim's time for the batch is B × the median of a sample of those trajectories
  run one by one. Compile times (first call − run) are reported, not in the ratios.

leg6dof9musc has no ground contact and falls: its pelvis (``pelvis_tilt``, ``pelvis_tx``,
``pelvis_ty``) is locked at its default pose in a temporary copy of the model (both programs read
that copy), and the excitations (0.01–0.1, knee flexors higher) keep the knee inside its range for
the whole second (column "in range"). arm26 starts at 0.5 rad elbow flexion with every muscle at 0.3.

Cases marked ``guard`` (arm26: its wrapped paths compile slowly) run in a child process of this
script with a time limit; a case that does not finish is reported as not reached. Every row's
numbers (OpenSim and musculax) come from one process.
"""

from __future__ import annotations

import json
import statistics
import subprocess
import sys
import tempfile
import time
import warnings
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from .timing import median_time

ROOT = Path(__file__).resolve().parents[1]
MODELS = ROOT.parent / "shared" / "models"
SECTION = "## Muscle-driven forward simulation vs OpenSim's Manager (issue 11)"
T_END, DT_OUT, CHUNK = 1.0, 0.01, 10
#: adaptive accuracies, loose to tight (quarter decades from 1e-2 to 1e-9), and the attempted-step
#: bound of each adaptive solve
ACCURACIES = tuple(float(f"{10 ** (-k / 4):.3g}") for k in range(8, 37))
MAX_STEPS = 20_000
LADDER = (100, 200, 300, 400, 500, 600, 800, 1000, 1200, 1500, 2000, 2500, 3000, 4000, 5000, 6000, 8000, 10000)

LEG_LEVELS = {"bifemlh_r": 0.1, "bifemsh_r": 0.1, "glut_max2_r": 0.05, "psoas_r": 0.05, "rect_fem_r": 0.01,
              "vas_int_r": 0.01, "med_gas_r": 0.1, "soleus_r": 0.05, "tib_ant_r": 0.05}
#: model: locked coordinates, initial coordinates (others at default), excitation level per actuator
#: (a dict, or one value for all), patterns, reference step for the muscle-mass rows (s).
CASES = {
    "leg6dof9musc": dict(lock=("pelvis_tilt", "pelvis_tx", "pelvis_ty"), q={}, levels=LEG_LEVELS,
                         patterns=("constant", "sine"), h_ref=1e-4),
    # arm26's exact wrapping costs ~17 ms per path evaluation (docs/BENCHMARKS.md, per-stage profile): one
    # timed repeat, and no reference check on the massless model (4000 more steps)
    "arm26": dict(lock=(), q={"r_elbow_flex": 0.5}, levels=0.3, patterns=("constant",), h_ref=2.5e-4, repeats=1,
                  ref_check=False, single="chunked"),
    "Tug_of_War_Millard": dict(lock=(), q={}, levels={"RightMuscle": 0.6, "LeftMuscle": 0.2}, patterns=("constant",),
                               h_ref=1e-4),
}


def _levels(spec, names):
    return np.array([spec[n] if isinstance(spec, dict) else spec for n in names], float)


def _pattern(kind, levels, t):
    """Excitations (len(t), n_act) at times ``t`` s: constant, or a 3 Hz sine of ±50 % about each
    level with phases spread over [0, π]."""
    if kind == "constant":
        return np.tile(levels, (len(t), 1))
    phase = np.linspace(0.0, np.pi, len(levels))
    return levels * (1.0 + 0.5 * np.sin(2 * np.pi * 3.0 * t[:, None] + phase))


def model_file(name, lock, folder):
    """The model file to read: the original, or a copy in ``folder`` with ``lock`` coordinates locked."""
    src = MODELS / f"{name}.osim"
    if not lock:
        return src
    tree = ET.parse(src)
    for c in tree.iter("Coordinate"):
        if c.get("name") in lock:
            c.find("locked").text = "true"
    dst = Path(folder) / f"{name}_locked.osim"
    tree.write(dst)
    return dst


class OpenSimCase:
    """One OpenSim model driven by a ``PrescribedController``, from its equilibrated initial state."""

    def __init__(self, path, q_init, controls, T):
        """``controls``: ``{actuator: value}`` (Constant) or ``{actuator: (times, values)}``."""
        import opensim as osim

        self.osim, self.T = osim, T
        m = osim.Model(str(path))
        pc = osim.PrescribedController()
        acts = m.getActuators()
        self.actuators = [acts.get(i).getName() for i in range(acts.getSize())]
        for i, n in enumerate(self.actuators):
            pc.addActuator(acts.get(i))
            c = controls[n]
            if np.ndim(c) == 0:
                f = osim.Constant(float(c))
            else:
                f = osim.PiecewiseLinearFunction()
                for tk, v in zip(*c):
                    f.addPoint(float(tk), float(v))
            pc.prescribeControlForActuator(n, f)
        m.addController(pc)
        s = m.initSystem()
        cs = m.getCoordinateSet()
        for k, v in q_init.items():
            cs.get(k).setValue(s, v, False)
        m.assemble(s)
        m.equilibrateMuscles(s)
        self.m, self.s0 = m, osim.State(s)
        svn = m.getStateVariableNames()
        self.labels = [svn.get(i) for i in range(svn.getSize())]

    def run(self, accuracy=None):
        """``(wall s, states (n_out+1, n_states))``: integrate to every output time, reading the
        states there; ``accuracy=None``: OpenSim's default settings."""
        osim, m = self.osim, self.m
        s = osim.State(self.s0)
        mgr = osim.Manager(m)
        if accuracy is not None:
            mgr.setIntegratorAccuracy(accuracy)
        mgr.initialize(s)
        rows = [m.getStateVariableValues(s).to_numpy()]
        t0 = time.perf_counter()
        for k in range(1, int(round(self.T / DT_OUT)) + 1):
            s = mgr.integrate(k * DT_OUT)
            rows.append(m.getStateVariableValues(s).to_numpy())
        return time.perf_counter() - t0, np.array(rows)

    def work(self, accuracy=None):
        """OpenSim's integrator work for one run: ``(realizations, steps taken, steps attempted)``
        from the Manager's log (its last report, cumulative since ``initialize``)."""
        import re

        osim = self.osim
        with tempfile.TemporaryDirectory() as tmp:
            log = Path(tmp) / "manager.log"
            osim.Logger.removeFileSink()   # one file sink at a time (by default ./opensim.log): this run's log
            osim.Logger.addFileSink(str(log))
            try:
                self.run(accuracy)
            finally:
                osim.Logger.removeFileSink()
            text = log.read_text()
        real = re.findall(r"number of realizations: (\d+)", text)
        steps = re.findall(r"number of steps taken / attempted: (\d+) / (\d+)", text)
        if not real or not steps:
            return None, None, None
        return int(real[-1]), int(steps[-1][0]), int(steps[-1][1])

    def columns(self, model, Y):
        """``(q, qd, activation, fibre length)`` columns of states ``Y`` in musculax's order."""
        col = {lab: i for i, lab in enumerate(self.labels)}

        def coord(c, what):
            return Y[:, next(i for lab, i in col.items() if lab.endswith(f"/{c}/{what}"))]

        q = np.stack([coord(c, "value") for c in model.coordinate_names], 1)
        qd = np.stack([coord(c, "speed") for c in model.coordinate_names], 1)
        ms = model.muscles
        a = np.stack([Y[:, col[f"/forceset/{n}/activation"]] for n in ms.names], 1)
        fl = np.stack([Y[:, col[f"/forceset/{ms.names[i]}/fiber_length"]] for i in ms.state_muscles], 1)
        return q, qd, a, fl


def run_case(cfg, name, mass):
    """One table row per excitation pattern for ``name`` with muscle mass ``mass`` ("none" or
    "physiological") plus, for the constant pattern, the batch row."""
    import jax
    import jax.numpy as jnp

    import musculax as mx
    from musculax.integrators.controls import prepare_controls
    from musculax.io.storage import Storage, write_storage

    case = CASES[name]
    T = cfg["fw_T"]
    n_out = int(round(T / DT_OUT))
    tk = np.arange(n_out + 1) * DT_OUT
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        path = model_file(name, case["lock"], tmp)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            model = mx.load_osim(path, **({} if mass == "none" else {"muscle_mass": mass}))
        names = list(model.actuator_names)
        levels = _levels(case["levels"], names)
        lo, hi = np.asarray(model.q_lower), np.asarray(model.q_upper)
        for kind in case["patterns"]:
            U = _pattern(kind, levels, tk)
            spec = {n: (levels[i] if kind == "constant" else (tk, U[:, i])) for i, n in enumerate(names)}
            o = OpenSimCase(path, case["q"], spec, T)
            _, Y_ref = o.run(1e-9)
            q_ref, qd_ref, a_ref, f_ref = o.columns(model, Y_ref)
            _, Y_def = o.run()
            e_osim = float(np.abs(o.columns(model, Y_def)[0] - q_ref).max())
            t_osim = statistics.median(o.run()[0] for _ in range(cfg["fw_osim_repeats"]))
            s0 = mx.State(jnp.asarray(q_ref[0]), jnp.asarray(qd_ref[0]), jnp.asarray(a_ref[0]), jnp.asarray(f_ref[0]))
            if mass != "none":
                s0 = mx.initial_state(model, q_ref[0], qd_ref[0], a_ref[0])   # fibres equilibrated alike
            if kind == "constant":
                controls = jnp.asarray(levels)
            else:   # the same piecewise-linear input as OpenSim's: a controls table, interpolated in time
                sto = Path(tmp) / "controls.sto"
                write_storage(sto, Storage(["controls"], ["time", *names], np.column_stack([tk, U])))
                controls = str(sto)

            def traj(m, N, chunk=CHUNK):
                """States every DT_OUT s from RK4 with h = T/N, CHUNK steps per call (one program)."""
                ctl = prepare_controls(m, controls, chunk, m.body_mass.dtype)
                h, s, out, k = T / N, s0, [np.asarray(s0.q)], 0
                stride = N // n_out
                while k < N:
                    tr = mx.simulate(m, s, dt=h, n_steps=chunk, t0=k * h, controls=ctl, outputs=False)
                    qs = np.asarray(tr.q)
                    out += [qs[j] for j in range(1, chunk + 1) if (k + j) % stride == 0]
                    s = jax.tree_util.tree_map(lambda x: x[-1], mx.State(tr.q, tr.qd, tr.activation, tr.fiber))
                    k += chunk
                return np.array(out)

            ladder = tuple(cfg["fw_ladder"])
            t0 = time.perf_counter()
            traj(model, ladder[0])
            t_compile_chunk = time.perf_counter() - t0
            # musculax at h_ref: the reference of the muscle-mass rows, checked on the massless model
            ref, ref_check = q_ref, float("nan")
            if mass != "none" or case.get("ref_check", True):
                at_ref = traj(model, int(round(T / case["h_ref"])))
                ref, ref_check = (q_ref, float(np.abs(at_ref - q_ref).max())) if mass == "none" else (at_ref, ref_check)

            def err(N):
                with np.errstate(invalid="ignore"):
                    e = float(np.abs(traj(model, N) - ref).max())
                return e if np.isfinite(e) else float("inf")

            tested, i = {}, 0
            while i < len(ladder):
                N = ladder[i]
                tested[N] = err(N)
                if tested[N] <= e_osim:
                    break
                jump = i + 1
                if np.isfinite(tested[N]):   # RK4 is 4th order: predicted N for the target error
                    want = N * (tested[N] / e_osim) ** 0.25
                    jump = max(jump, next((j for j, n in enumerate(ladder) if n >= 0.9 * want), len(ladder) - 1))
                i = jump
            while 0 < i < len(ladder) and ladder[i - 1] not in tested:
                tested[ladder[i - 1]] = err(ladder[i - 1])
                if tested[ladder[i - 1]] > e_osim:
                    break
                i -= 1
            reached = i < len(ladder)
            i = min(i, len(ladder) - 1)   # not reached: the smallest step of the ladder, flagged
            row = dict(model=name, mass=mass, pattern=kind, T=T, opensim_error=e_osim, opensim_s=t_osim,
                       in_range=bool(np.all((q_ref >= lo - 1e-9) & (q_ref <= hi + 1e-9))),
                       moved=float(np.abs(q_ref - q_ref[0]).max()), ref_check=ref_check,
                       tested={str(k): v for k, v in tested.items()}, compile_chunk_s=t_compile_chunk)
            N = ladder[i]
            if N not in tested:
                tested[N] = err(N)
            if case.get("single") == "chunked":   # the search's program, CHUNK steps per call, chained on device
                ctl = prepare_controls(model, controls, CHUNK, model.body_mass.dtype)

                def single():
                    s = s0
                    for k in range(0, N, CHUNK):
                        tr = mx.simulate(model, s, dt=T / N, n_steps=CHUNK, t0=k * T / N, controls=ctl, outputs=False)
                        s = jax.tree_util.tree_map(lambda x: x[-1], mx.State(tr.q, tr.qd, tr.activation, tr.fiber))
                    jax.block_until_ready(s.q)
            else:
                ctl = prepare_controls(model, controls, N, model.body_mass.dtype)
                single = lambda: jax.block_until_ready(  # noqa: E731
                    mx.simulate(model, s0, dt=T / N, n_steps=N, controls=ctl, outputs=False).q)
            t0 = time.perf_counter()
            single()
            first = time.perf_counter() - t0
            t_mx = median_time(single, case.get("repeats", cfg["fw_repeats"]))
            row.update(steps=N, h=T / N, musculax_error=tested[N], target_met=reached, single=case.get("single", "one call"), musculax_s=t_mx, compile_single_s=first - t_mx,
                       ratio_single=t_osim / t_mx)
            rows.append(row)
            print("forward", {k: v for k, v in row.items() if k != "tested"}, flush=True)
            adaptive = {}
            for pair in (cfg.get("fw_pairs", ("tsit5",)) if cfg.get("fw_accuracies") else ()):
                rows.append(adaptive_row(cfg, o, model, s0, controls, ref, e_osim, t_osim, row, pair))
                adaptive[pair] = rows[-1]
                print("forward", {k: v for k, v in rows[-1].items() if k != "tested"}, flush=True)
            B = cfg["fw_batch"].get(f"{name}:{mass}", cfg["fw_batch"].get(name))
            if kind != "constant" or not B:
                continue
            rng = np.random.default_rng(11)
            per = levels * rng.uniform(0.5, 1.5, (B, len(levels)))
            sb = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (B,) + x.shape), s0)
            batch = lambda: jax.block_until_ready(  # noqa: E731
                mx.simulate_batch(model, sb, dt=T / N, n_steps=N, controls=per, controls_batched=True, outputs=False).q)
            t0 = time.perf_counter()
            qb = batch()
            first = time.perf_counter() - t0
            t_b = median_time(batch, 1)
            sample, inside = [], True
            for b in range(min(B, cfg["fw_osim_sample"])):
                ob = OpenSimCase(path, case["q"], dict(zip(names, per[b])), T)
                wall, Yb = ob.run()
                sample.append(wall)
                qb_osim = ob.columns(model, Yb)[0]
                inside &= bool(np.all((qb_osim >= lo - 1e-9) & (qb_osim <= hi + 1e-9)))
            t_ob = statistics.median(sample) * B
            rows.append(dict(model=name, mass=mass, pattern="constant, per trajectory", T=T, batch=B, steps=N, h=T / N,
                             musculax_s=t_b, compile_batch_s=first - t_b, opensim_s=t_ob, opensim_sample=len(sample),
                             in_range=inside,
                             finite=bool(np.all(np.isfinite(np.asarray(qb)))), ratio_batch=t_ob / t_b))
            print("forward", rows[-1], flush=True)
            for pair, ad in adaptive.items():   # the same batch, adaptive at the accuracy the single run needed
                if pair != cfg["fw_pairs"][0] or not ad["target_met"] or not cfg.get("fw_batch_adaptive"):
                    continue
                n_out = int(round(T / DT_OUT))

                def batch_ad(pair=pair, acc=ad["accuracy"]):
                    tr = mx.simulate_batch(model, sb, dt=DT_OUT, n_steps=n_out, controls=per, controls_batched=True,
                                           outputs=False, accuracy=acc, integrator=pair, max_steps=MAX_STEPS)
                    jax.block_until_ready(tr.q)
                    return tr

                t0 = time.perf_counter()
                tr = batch_ad()
                first = time.perf_counter() - t0
                t_ba = median_time(batch_ad, 1)
                rows.append(dict(model=name, mass=mass, pattern="constant, per trajectory", T=T, batch=B, adaptive=pair,
                                 accuracy=ad["accuracy"], musculax_s=t_ba, compile_batch_s=first - t_ba, opensim_s=t_ob,
                                 opensim_sample=len(sample), in_range=inside,
                                 n_evals_mean=float(np.mean(np.asarray(tr.stats.n_evals))),
                                 finite=bool(np.all(np.isfinite(np.asarray(tr.q)))), ratio_batch=t_ob / t_ba))
                print("forward", rows[-1], flush=True)
    return rows


def adaptive_row(cfg, o, model, s0, controls, q_ref, e_osim, t_osim, rk4_row, pair="tsit5"):
    """The adaptive row of one case and embedded pair (``"tsit5"``, ``"bosh3"``, …): the loosest accuracy
    of ``cfg["fw_accuracies"]`` whose error against the reference ``q_ref`` (OpenSim's 1e-9 run; with
    muscle mass musculax at ``h_ref``, as the RK4 row) is at most ``e_osim``; wall time of one call; work
    of both (OpenSim's: the massless model's run)."""
    import jax

    import musculax as mx
    from musculax.errors import IntegrationError
    from musculax.integrators.controls import prepare_controls

    T = cfg["fw_T"]
    n_out = int(round(T / DT_OUT))
    ctl = prepare_controls(model, controls, n_out, model.body_mass.dtype)

    def run(acc):   # a loose accuracy can fail (a fibre state leaving its domain): bounded work, then an error
        return mx.simulate(model, s0, dt=DT_OUT, n_steps=n_out, controls=ctl, accuracy=acc, outputs=False,
                           max_steps=MAX_STEPS, integrator=pair)

    t0 = time.perf_counter()
    jax.block_until_ready(run(1e-3).q)
    first = time.perf_counter() - t0
    tested, acc, tr = {}, None, None
    for a in cfg["fw_accuracies"]:   # loose to tight: the first that meets OpenSim's error
        acc = a
        try:
            tr = run(a)
        except IntegrationError as err:
            tested[f"{a:.3g}"] = float("inf")
            print("forward adaptive", a, err, flush=True)
            continue
        with np.errstate(invalid="ignore"):
            e = float(np.abs(np.asarray(tr.q) - q_ref).max())
        tested[f"{a:.3g}"] = e if np.isfinite(e) else float("inf")
        if e <= e_osim:
            break
    reached = tested[f"{acc:.3g}"] <= e_osim
    t_mx = median_time(lambda: jax.block_until_ready(run(acc).q), cfg["fw_repeats"])
    real, taken, attempted = o.work()
    st = tr.stats
    return dict(model=rk4_row["model"], mass=rk4_row["mass"], pattern=rk4_row["pattern"], T=T, adaptive=pair, accuracy=acc,
                opensim_error=e_osim, opensim_s=t_osim, in_range=rk4_row["in_range"], ref_check=rk4_row["ref_check"],
                tested_accuracies=tested, musculax_error=tested[f"{acc:.3g}"], target_met=bool(reached),
                musculax_s=t_mx, compile_single_s=first - t_mx, ratio_single=t_osim / t_mx,
                n_evals=int(st.n_evals), n_accepted=int(st.n_accepted), n_rejected=int(st.n_rejected),
                opensim_realizations=real, opensim_steps=taken, opensim_attempted=attempted,
                rk4_evals=4 * rk4_row["steps"])


CHILD = """
import json, sys
sys.path.insert(0, sys.argv[1])  # the repository root: benchmarks is a package there
from benchmarks.bench_forward import run_case
cfg = json.loads(sys.argv[2])
print("RESULT " + json.dumps(run_case(cfg, sys.argv[3], sys.argv[4])))
"""


def part_forward(cfg):
    """The suite's ``forward`` part: every (model, muscle mass) of ``cfg["fw_models"]``."""
    rows = list(cfg.get("partial", {}).get("forward", []))    # cases of a stopped run (--resume)
    for name, masses in cfg["fw_models"]:
        for mass in masses:
            if any(r["model"] == name and r["mass"] == mass for r in rows):
                continue
            limit = cfg["fw_guard"].get(f"{name}:{mass}")
            if limit is None:
                rows += run_case(cfg, name, mass)
                cfg.get("checkpoint", lambda *_: None)("forward", rows)
                continue
            child_cfg = {k: cfg[k] for k in cfg if k.startswith("fw_")}
            t0 = time.perf_counter()
            try:
                out = subprocess.run([sys.executable, "-c", CHILD, str(ROOT), json.dumps(child_cfg), name, mass],
                                     capture_output=True, text=True, timeout=limit, cwd=ROOT)
                got = [ln for ln in out.stdout.splitlines() if ln.startswith("RESULT ")]
                if out.returncode or not got:
                    msg = (out.stderr.strip().splitlines() or ["no output"])[-1][:160]
                    rows.append(dict(model=name, mass=mass, note=f"failed: {msg}"))
                else:
                    rows += json.loads(got[-1][len("RESULT "):])
            except subprocess.TimeoutExpired:
                rows.append(dict(model=name, mass=mass, note=f"not reached: no result within {limit} s (the wrapped "
                                                            "paths' programs compile and run slowly)"))
            print("forward", name, mass, f"{time.perf_counter() - t0:.0f} s", flush=True)
            cfg.get("checkpoint", lambda *_: None)("forward", rows)
    return rows


def _f(v, fmt):
    return "—" if v is None or (isinstance(v, float) and not np.isfinite(v)) else format(v, fmt)


def _ratio(v):
    return _f(v, ".2g" if v is not None and v < 1 else ".1f")  # None and NaN print as "—"


def report(rows):
    out = ["Wall time to simulate 1 s (T column) of muscle-driven motion; musculax RK4 at the largest step "
           "whose coordinate error (max over coordinates and 10 ms outputs) against the reference is at most "
           "OpenSim's at its default accuracy; ratio = OpenSim wall / musculax wall (compile excluded). "
           "Rows \"per trajectory\": B trajectories in one `simulate_batch` call against B × OpenSim's median "
           "over a sample of them run one by one.", "",
           "| model | muscle mass | excitations | T (s) | OpenSim error (rad) | musculax step h (s) | musculax error (rad) "
           "| ref check (rad) | in range | B | OpenSim (s) | musculax (s) | ratio | compile (s) |",
           "|---|---|---|---:|---:|---:|---:|---:|---|---:|---:|---:|---:|---:|"]
    for r in rows:
        if "adaptive" in r:
            continue
        if "steps" not in r:
            out.append(f"| {r['model']} | {r['mass']} | {r.get('pattern', '')} | | {r.get('note', '')} "
                       "| | | | | | | | | |")
            continue
        if "batch" in r:
            out.append(f"| {r['model']} | {r['mass']} | {r['pattern']} | {r['T']:g} | | {r['h']:.3g} | | "
                       f"| {'yes' if r['in_range'] else 'no'} | {r['batch']} "
                       f"| {_f(r['opensim_s'], '.2f')} (B × median of {r['opensim_sample']}) | {_f(r['musculax_s'], '.2f')} "
                       f"| **{_ratio(r['ratio_batch'])}×** | {_f(r['compile_batch_s'], '.1f')} |")
            continue
        out.append(f"| {r['model']} | {r['mass']} | {r['pattern']} | {r['T']:g} | {r['opensim_error']:.2e} | {r['h']:.3g} "
                   f"| {r['musculax_error']:.2e}{'' if r['target_met'] else ' (target not met)'} | {_f(r['ref_check'], '.1e')} | {'yes' if r['in_range'] else 'no'} | 1 "
                   f"| {_f(r['opensim_s'], '.3f')} | {_f(r['musculax_s'], '.3f')} | **{_ratio(r['ratio_single'])}×** "
                   + (f"| {_f(r['compile_single_s'], '.1f')} (+ {_f(r['compile_chunk_s'], '.0f')} search) |"
                      if r["single"] == "one call" else f"| {_f(r['compile_chunk_s'], '.0f')} (chunked: 1 program) |"))
    ad = [r for r in rows if "adaptive" in r]
    if ad:
        out += ["", "Adaptive stepping: musculax's error-controlled embedded pairs, Bosh3 (the "
                "default for muscle-driven runs at accuracy 1e-5 and looser) and Tsit5 "
                "(`mx.simulate(..., accuracy=A, integrator=pair)`, states every 10 ms) at the loosest accuracy A of a quarter-decade "
                "ladder whose error against the reference (OpenSim's 1e-9 run; with muscle mass musculax at a small RK4 "
                "step, as above) is at most OpenSim's at its default accuracy (1e-3); "
                "evaluations: derivative evaluations (musculax: `Trajectory.stats.n_evals`; RK4: 4 per step) and "
                "OpenSim's realizations and steps taken / attempted (its Manager log); ratio = OpenSim wall / musculax "
                "wall (compile excluded). Rows \"per trajectory\": the RK4 table's batch of B trajectories in one "
                "`simulate_batch` call, adaptive (each its own steps) at the accuracy the single run needed.", "",
                "| model | muscle mass | excitations | pair | T (s) | OpenSim error (rad) | accuracy A | musculax error (rad) "
                "| musculax evaluations | steps accepted / rejected | OpenSim realizations | OpenSim steps taken / attempted "
                "| RK4 evaluations (row above) | OpenSim (s) | musculax (s) | ratio | compile (s) |",
                "|---|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
        for r in ad:
            if "batch" in r:
                out.append(f"| {r['model']} | {r['mass']} | {r['pattern']} (B = {r['batch']}) | {r['adaptive']} | {r['T']:g} | "
                           f"| {r['accuracy']:.3g} | | {r['n_evals_mean']:.0f} (mean) | | | | "
                           f"| {_f(r['opensim_s'], '.2f')} (B × median of {r['opensim_sample']}) | {_f(r['musculax_s'], '.2f')} "
                           f"| **{_ratio(r['ratio_batch'])}×** | {_f(r['compile_batch_s'], '.1f')} |")
                continue
            out.append(f"| {r['model']} | {r['mass']} | {r['pattern']} | {r['adaptive']} | {r['T']:g} | {r['opensim_error']:.2e} | {r['accuracy']:.3g} "
                       f"| {r['musculax_error']:.2e}{'' if r['target_met'] else ' (target not met)'} | {r['n_evals']} "
                       f"| {r['n_accepted']} / {r['n_rejected']} | {_f(r['opensim_realizations'], 'd')} "
                       f"| {_f(r['opensim_steps'], 'd')} / {_f(r['opensim_attempted'], 'd')} | {r['rk4_evals']} "
                       f"| {_f(r['opensim_s'], '.3f')} | {_f(r['musculax_s'], '.3f')} | **{_ratio(r['ratio_single'])}×** "
                       f"| {_f(r['compile_single_s'], '.1f')} |")
    return "\n".join(out)


FULL = dict(fw_models=(("leg6dof9musc", ("none", "physiological")), ("arm26", ("none", "physiological"))),
            fw_guard={"arm26:none": 1800, "arm26:physiological": 1500}, fw_batch={"leg6dof9musc": 1000, "leg6dof9musc:physiological": 256, "arm26": 4}, fw_T=T_END, fw_repeats=3,
            fw_osim_repeats=3, fw_osim_sample=8, fw_ladder=LADDER, fw_accuracies=ACCURACIES, fw_pairs=("bosh3", "tsit5"), fw_batch_adaptive=True)
SMOKE = dict(fw_models=(("Tug_of_War_Millard", ("none",)),), fw_guard={}, fw_batch={"Tug_of_War_Millard": 2},
             fw_T=0.02, fw_repeats=1, fw_osim_repeats=1, fw_osim_sample=1, fw_ladder=(CHUNK,),
             fw_accuracies=(1e-3, 1e-6), fw_pairs=("bosh3",))


def main(argv=None):
    """Some cases of the forward part on their own (``python -m benchmarks.bench_forward --case
    leg6dof9musc:none``): the rows, as ``report`` prints them, to stdout (and ``--json``); the
    document is not rewritten (``python -m benchmarks --only forward --write …`` does that)."""
    import argparse

    ap = argparse.ArgumentParser(prog="python -m benchmarks.bench_forward", description=main.__doc__.splitlines()[0])
    ap.add_argument("--case", action="append", required=True, metavar="MODEL:MASS",
                    help=f"e.g. leg6dof9musc:none (models {', '.join(CASES)}; mass none or physiological)")
    ap.add_argument("--no-batch", action="store_true", help="skip the simulate_batch rows")
    ap.add_argument("--smoke", action="store_true", help="the suite's toy sizes")
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args(argv)
    cfg = dict(SMOKE if a.smoke else FULL)
    if a.no_batch:
        cfg["fw_batch"] = {}
    rows = []
    for c in a.case:
        name, _, mass = c.partition(":")
        rows += run_case(cfg, name, mass or "none")
    if a.json:
        a.json.write_text(json.dumps(rows, indent=1, default=str))
    print(report(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
