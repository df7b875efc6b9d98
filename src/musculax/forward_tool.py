"""``musculax simulate``: OpenSim's forward tool on a musculax model (issue 11 §3).

Loads an ``.osim`` file, starts like OpenSim's forward tool (default coordinate values and
speeds, each muscle's default activation, elastic fibres equilibrated: :func:`musculax.initial_state`),
integrates under the given controls and writes two OpenSim storage files through the atomic
writer: the states, with OpenSim's state-variable names (``/jointset/<joint>/<coordinate>/value``
and ``…/speed``, ``/forceset/<muscle>/activation``, ``/forceset/<muscle>/fiber_length``, or
``…/normalized_tendon_force`` for DeGroote's elastic tendon), and the tendon forces (N, one
column per muscle) beside it (``<out>_tendon_forces.sto``).

Defaults: adaptive, error-controlled steps (Tsit5 at the default accuracy, Bosh3 with muscles at 1e-5 and
looser: :func:`musculax.integrators.adaptive.default_pair`; OpenSim's Manager is error-controlled too) at
accuracy :data:`DEFAULT_ACCURACY`, states written every ``dt`` (:data:`DEFAULT_DT`) seconds. A fixed step is
not a safe default: OpenSim's own paths have jumps (arm26's TRIlong moment arm jumps by 7.8 mm where its
three-wrap path switches), which a fixed step crosses with a first-order error (RK4 at 1e-4 s: 5.4e-4 rad RMS
against the Manager at 1e-9 over 0.5 s; adaptive at 1e-8: 3.6e-8; tests/test_forward_opensim.py). A fixed-step
``integrator`` (rk4, semi_implicit_euler) takes steps of ``dt`` instead.
"""

from __future__ import annotations

import dataclasses
import math
import os
import sys

import numpy as np

from .errors import ModelError
from .io.osim import load_osim, parse_osim
from .io.storage import Storage, write_storage

DEFAULT_DT = 1e-4
#: tolerance of the default adaptive run (arm26 against OpenSim's Manager at 1e-9 over 0.5 s: 4e-7 rad RMS)
DEFAULT_ACCURACY = 1e-7


def state_labels(model, joints_of) -> list:
    """OpenSim's state-variable labels of ``model``'s musculax state, in musculax order: values,
    then speeds, of ``model.coordinate_names``, then per muscle with a force model its activation,
    then the fibre states. ``joints_of``: coordinate → joint name."""
    val = [f"/jointset/{joints_of[c]}/{c}/value" for c in model.coordinate_names]
    spd = [f"/jointset/{joints_of[c]}/{c}/speed" for c in model.coordinate_names]
    ms = model.muscles
    if ms is None:
        return val + spd
    act = [f"/forceset/{n}/activation" for n in ms.names]
    fib = []
    for i in ms.state_muscles:
        kind = ms.kinds[i]
        fib.append(f"/forceset/{ms.names[i]}/"
                   + ("normalized_tendon_force" if kind == "DeGrooteFregly2016Muscle" else "fiber_length"))
    return val + spd + act + fib


def _excitations(model, pairs):
    """A constant control vector from ``NAME=VALUE`` strings (unlisted actuators: 0)."""
    u = np.zeros(model.n_actuators)
    for p in pairs:
        name, sep, v = p.partition("=")
        if not sep:
            raise ModelError(f"--excitation expects NAME=VALUE, got {p!r}")
        name = name.strip()
        if name not in model.actuator_names:
            raise ModelError(f"--excitation: unknown actuator {name!r} (the model's actuators: "
                             f"{', '.join(model.actuator_names) or 'none'})")
        try:
            u[model.actuator_names.index(name)] = float(v)
        except ValueError:
            raise ModelError(f"--excitation {name}: not a number {v!r}") from None
    return u


def _initial_states(model, labels, path):
    """The first row of an OpenSim states file as a :class:`~musculax.State` (every musculax
    state variable needs its column; other columns are ignored)."""
    from .integrators import State
    from .io.storage import read_storage

    st = read_storage(path)
    missing = [lab for lab in labels if lab not in st.labels]
    if missing:
        raise ModelError(f"{os.fspath(path)}: initial states lack column(s) {', '.join(missing)}")
    row = np.array([st.data[0, st.labels.index(lab)] for lab in labels])
    nq = model.nq
    if model.muscles is None:
        return State(row[:nq], row[nq:2 * nq])
    na = model.muscles.n
    return State(row[:nq], row[nq:2 * nq], row[2 * nq:2 * nq + na], row[2 * nq + na:])


def _chunks(n, most=20):
    """The largest chunk count ≤ ``most`` that divides ``n`` (equal chunks share one compile)."""
    return max(k for k in range(1, most + 1) if n % k == 0)


def run_simulate(model_path, out_path, t_final, controls=None, excitations=(), mass_kwargs=None,
                 integrator=None, dt=DEFAULT_DT, progress=None, quiet=False, initial_states=None, accuracy=None,
                 wrap_forces="opensim"):
    """Simulate ``t_final`` s and write the states and tendon forces (see the module docstring).

    ``controls``: an OpenSim controls ``.sto`` (columns named by actuator); ``excitations``:
    ``NAME=VALUE`` strings, held constant; ``initial_states``: a states ``.sto`` whose first row
    is the start (OpenSim's labels, e.g. a previous run's output) instead of the default start.
    ``integrator``: ``None`` (the adaptive pair :func:`..integrators.adaptive.default_pair` picks for the
    accuracy: Tsit5 at the default 1e-7, Bosh3 at 1e-5 and looser when muscles pull), a fixed-step or an
    adaptive one (:func:`musculax.simulate`);
    ``accuracy``: the adaptive tolerance (default :data:`DEFAULT_ACCURACY`), ``dt`` then the output
    interval; a fixed-step integrator steps ``dt``. ``wrap_forces``: how wrapped muscles pull (:func:`musculax.load_osim`; "opensim", the
    default, as OpenSim does). Returns ``(states path, tendon-force path)``.
    """
    import jax
    import jax.numpy as jnp

    from .integrators import ADAPTIVE, FIXED, State, initial_state, simulate
    from .integrators.adaptive import default_pair

    if controls is not None and excitations:
        raise ModelError("give either a controls file or excitations, not both")
    if not (t_final > 0 and dt > 0 and math.isfinite(t_final)):
        raise ModelError(f"--t-final and --dt must be positive, got {t_final} and {dt}")
    if accuracy is not None and not (math.isfinite(accuracy) and accuracy > 0):
        raise ModelError(f"--accuracy must be a positive number, got {accuracy}")
    if accuracy is not None and integrator in FIXED:
        raise ModelError(f"--accuracy chooses an adaptive integrator ({', '.join(ADAPTIVE)}); --integrator "
                         f"{integrator} takes fixed steps of --dt")
    if integrator in ADAPTIVE + (None,) and accuracy is None:
        accuracy = DEFAULT_ACCURACY
    model = load_osim(model_path, warn=not quiet, wrap_forces=wrap_forces, **(mass_kwargs or {}))
    if integrator is None:
        integrator = default_pair(accuracy, muscle_driven=model.muscles is not None)
    doc = parse_osim(model_path, strict=False)
    joints_of = {c.name if hasattr(c, "name") else c: j.name for j in doc.joints for c in j.coordinates}
    u = os.fspath(controls) if controls is not None else jnp.asarray(_excitations(model, excitations))
    n = int(round(t_final / dt))
    if n < 1 or abs(n * dt - t_final) > 1e-9 * max(1.0, t_final):
        raise ModelError(f"--t-final {t_final} is not a whole number of steps of {dt}")
    k = _chunks(n)
    step = n // k
    if progress is None:
        progress = not quiet and sys.stderr.isatty()
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n, unit="step", desc="musculax simulate", file=sys.stderr)
    labels = state_labels(model, joints_of)
    s = initial_state(model) if initial_states is None else _initial_states(model, labels, initial_states)
    parts, work = [], np.zeros(3, int)
    for c in range(k):
        tr = simulate(model, s, dt=dt, n_steps=step, integrator=integrator, t0=c * step * dt, controls=u,
                      accuracy=accuracy)
        jax.block_until_ready(tr.q)
        if tr.stats is not None:   # adaptive: each chunk restarts the solver from the chunk's end state
            st = tr.stats
            work += [int(st.n_evals), int(st.n_accepted), int(st.n_rejected)]
            tr = dataclasses.replace(tr, stats=None)
        sl = slice(0 if c == 0 else 1, None)  # each chunk starts where the last one ended
        parts.append(jax.tree_util.tree_map(lambda x: np.asarray(x)[sl], tr))
        last = jax.tree_util.tree_map(lambda x: x[-1], tr)
        s = State(last.q, last.qd, last.activation, last.fiber)
        if bar is not None:
            bar.update(step)
    if bar is not None:
        bar.close()
    cat = lambda f: None if getattr(parts[0], f) is None else np.concatenate([getattr(p, f) for p in parts])  # noqa: E731
    t = cat("t")
    cols = [cat("q"), cat("qd")] + ([cat("activation"), cat("fiber")] if model.muscles is not None else [])
    labels = ["time"] + labels
    data = np.column_stack([t] + cols)
    how = f"integrator={integrator} dt={dt}" + (f" accuracy={accuracy:g} (dt: output interval)"
                                                 if accuracy is not None else "")
    head = [f"musculax simulate: model={model_path} {how}", "version=1",
            f"nRows={t.size}", f"nColumns={len(labels)}", "inDegrees=no"]
    write_storage(out_path, Storage(head, labels, data))
    root, ext = os.path.splitext(os.fspath(out_path))
    force_path = f"{root}_tendon_forces{ext or '.sto'}"
    if model.muscles is not None:
        T = cat("tendon_force")
        write_storage(force_path, Storage([f"musculax simulate: tendon forces (N), model={model_path}", "version=1",
                                           f"nRows={t.size}", f"nColumns={1 + T.shape[1]}", "inDegrees=no"],
                                          ["time", *model.muscles.names], np.column_stack([t, T])))
    else:
        force_path = None
    if not quiet:
        print(f"musculax simulate: {t.size} states -> {out_path}" + (f", tendon forces -> {force_path}"
                                                                      if force_path else ""), file=sys.stderr)
        if accuracy is not None:
            print(f"musculax simulate: {integrator} at accuracy {accuracy:g}: {work[0]} derivative evaluations, "
                  f"{work[1]} accepted and {work[2]} rejected steps", file=sys.stderr)
    return os.fspath(out_path), force_path
