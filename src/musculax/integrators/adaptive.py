"""Error-controlled (adaptive) forward integration with diffrax (issue 11; METHOD §7).

An embedded explicit Runge–Kutta pair takes steps whose size a step-size controller chooses
so that the estimated local error stays below a tolerance set by ``accuracy``; the states
come out at the same save times ``t0 + k·dt`` (k = 0 … n) as the fixed-step path (dense
output of the pair between steps), so a :class:`~musculax.Trajectory` has the same shape and
every consumer works unchanged.

Pairs (``integrator=``): ``"tsit5"`` (Tsitouras 5(4)), ``"dopri5"`` (Dormand–Prince 5(4)),
``"bosh3"`` (Bogacki–Shampine 3(2)). All three are first-same-as-last: 6, 6 and 3 new derivative
evaluations per attempted step. ``accuracy`` without ``integrator`` picks :func:`default_pair`:
Bosh3 for muscle-driven runs (a muscle state) at ``accuracy`` ≥ :data:`LOOSE_ACCURACY` (1e-5),
Tsit5 otherwise. Muscle-driven models are stiff enough that at loose accuracies the step is bounded
by the pair's stability region, not by its error estimate, and per evaluation Bosh3's region is the
larger (negative real axis ≈ −2.5 for 3 evaluations against Tsit5's ≈ −3.5 for 6). Measured
(1 s, constant excitations, error against OpenSim's 1e-9 run; docs/BENCHMARKS.md): leg6dof9musc at
accuracy 1e-3 Bosh3 1048 evaluations (error 1.2e-3) against Tsit5's 1765 (8.3e-4), at 1e-4 1201
(3.7e-5) against 1765 (2.8e-4), at 1e-5 1615 (2.2e-6) against 1975 (3.8e-6); at 1e-6 the two are
even (2497 against 2431), at 1e-7 Tsit5 takes fewer (3433 against 4234). arm26 at 1e-4 Bosh3 925
evaluations (9.8e-6) against Tsit5's 787 (2.5e-2: its steps cross the kinks of the wrapped paths
unresolved; 2.3e-6 needs 1e-7 and 3763 evaluations). A smooth, non-stiff system is the other way
round (the pendulum of tests/test_adaptive.py at 1e-4: Tsit5 85 evaluations, error 3.0e-5; Bosh3
139, 2.7e-4), hence Tsit5 without muscles.

The controller is diffrax's ``PIDController`` as a PI controller (pcoeff 0.4, icoeff 0.3, the
coefficients diffrax's documentation suggests; h ← h · clip(0.9 ε_n^(−(0.3+0.4)/k) ε_{n−1}^(0.4/k),
0.2, 10), k = order + 1). Muscle-driven models are mildly stiff (elastic tendons, fibre damping):
at OpenSim-like accuracies the step is bounded by stability rather than by accuracy, where an
integral-only controller oscillates about the bound; on leg6dof9musc (1 s, accuracy 3e-4) the PI
controller rejected 19 of 276 steps against 111 of 372 for the I controller, with 25 % fewer
evaluations and an error that falls with the accuracy (the I controller's did not).

**What ``accuracy`` means.** A step is accepted when the error norm ε < 1, where the local
error estimate e of each state variable y is scaled by ``accuracy · (1 + max(|y_start|,
|y_end|))`` (diffrax's ``atol + rtol·|y|`` with atol = rtol = accuracy), and ε is the largest of
the RMS norms over three groups: coordinates q, speeds q̇, and the muscle states (activation and
fibre state together). Simbody, under OpenSim's ``Manager`` (``setIntegratorAccuracy``,
default 1e-3, RungeKuttaMerson), also accepts a step when the largest of the RMS norms over
the q, u and z groups is at most ``accuracy``, with u and z scaled by ``accuracy·max(|y|, 1)``
(unit weights: absolute below 1, relative above) and q absolutely (through the u weights). So
the same number asks for the same local accuracy up to a factor ≤ 2 per variable (ours is
also relative on q); the global error that results differs with the pair and the controller
(docs/BENCHMARKS.md compares them at equal global error).

**Inputs.** Controls and generalized forces are evaluated at the solver's stage times with the
fixed-step path's conventions: a per-step array (n_steps, ·) holds row k on [t_k, t_{k+1})
(row k found by search on the exact save times), a controls table is interpolated linearly, a
callable is called. The solver is told where inputs change: per-step arrays jump at every save
time (``jump_ts``: a step never straddles one and the first-same-as-last stage is re-evaluated
after it, one more evaluation per jump); a table's kinks are step boundaries (``step_ts``).
A callable's discontinuities are unknown to the solver, which then meets them by rejecting
and shrinking steps.

**Cost accounting.** :class:`SolverStats` counts derivative evaluations as 1 for the first
stage, plus the new stages of every attempted step (accepted or rejected), plus 1 per jump
crossed (checked against a counting callback in tests/test_adaptive.py; a rejected *first* step
re-evaluates the first stage once more, not counted). The tendon forces at the saved states
(``outputs=True``) cost n+1 more evaluations, not counted either.

**Failure.** When ``max_steps`` attempted steps do not reach the final time (e.g. a stiff phase
or a non-finite derivative, whose steps are all rejected), :func:`musculax.simulate` raises
:class:`~musculax.errors.IntegrationError` naming the time reached; under a caller's
``jax.jit`` the same error is raised from the compiled program (wrapped by JAX's runtime error).

Differentiable by diffrax's ``RecursiveCheckpointAdjoint`` (reverse mode through the
checkpointed loop). The accepted step sequence is piecewise constant in the inputs, so the
gradient is that of the discrete scheme on the step sequence taken; it agrees with central
differences of the whole solve to about the accuracy-controlled error (tests/test_adaptive.py).
"""

from __future__ import annotations

import dataclasses
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from ..errors import IntegrationError

#: name: (diffrax solver class name, new derivative evaluations per attempted step); diffrax is
#: imported on first use, so ``import musculax`` does not pay for it
PAIRS = {"tsit5": ("Tsit5", 6), "dopri5": ("Dopri5", 6), "bosh3": ("Bosh3", 3)}
ADAPTIVE = tuple(PAIRS)
#: ``accuracy`` from which :func:`default_pair` takes Bosh3 (module docstring)
LOOSE_ACCURACY = 1e-5
#: PI step-size controller coefficients (module docstring)
PCOEFF, ICOEFF = 0.4, 0.3
#: attempted steps per solve when the caller gives no ``max_steps``
DEFAULT_MAX_STEPS = 100_000


def default_pair(accuracy, muscle_driven: bool) -> str:
    """The pair ``accuracy`` alone picks (module docstring): ``"bosh3"`` for a ``muscle_driven`` run at
    ``accuracy`` ≥ :data:`LOOSE_ACCURACY`, else ``"tsit5"``; ``"tsit5"`` also for a traced ``accuracy``,
    whose value is unknown, and for one that is not a number (:func:`check_accuracy` then refuses it)."""
    if not muscle_driven:
        return "tsit5"
    try:
        return "bosh3" if float(accuracy) >= LOOSE_ACCURACY else "tsit5"
    except (TypeError, ValueError, jax.errors.ConcretizationTypeError):
        return "tsit5"


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class SolverStats:
    """Work of an adaptive solve, arrays of the batch shape (…): ``n_evals`` derivative evaluations
    (module docstring), ``n_accepted`` and ``n_rejected`` steps (integers); ``t_reached`` (s, float)
    the time the solve got to (the final time unless it failed)."""

    n_evals: jax.Array
    n_accepted: jax.Array
    n_rejected: jax.Array
    t_reached: jax.Array


def check_accuracy(accuracy, max_steps):
    """Host-side checks of ``accuracy`` (a positive finite number, or traced) and ``max_steps``."""
    if not isinstance(max_steps, int) or max_steps < 1:
        raise ValueError(f"max_steps must be a positive integer, got {max_steps!r}")
    if isinstance(accuracy, jax.core.Tracer):
        return
    a = np.asarray(accuracy, float)
    if a.shape != () or not np.isfinite(a) or a <= 0:
        raise ValueError(f"accuracy must be a positive finite number, got {accuracy!r}")


def _group_norm(scaled):
    """Largest RMS of the scaled error over the groups q, q̇ and the muscle states (Simbody's
    q/u/z norm)."""
    from . import State

    s: State = scaled
    z = [x for x in (s.activation, s.fiber) if x is not None and x.size]
    norms = [jnp.sqrt(jnp.mean(s.q ** 2)), jnp.sqrt(jnp.mean(s.qd ** 2))]
    if z:
        zz = jnp.concatenate([x.reshape(-1) for x in z])
        norms.append(jnp.sqrt(jnp.mean(zz ** 2)))
    return jnp.max(jnp.stack(norms))


def rollout_adaptive(model, s0, tau_arr, ctl, dt, t0, n_steps, integrator, tau_fn, outputs, accuracy, max_steps):
    """The adaptive counterpart of ``integrators._rollout_states`` (unbatched): ``(states (n+1, …),
    tendon forces (n+1, na) or None, SolverStats, ok)`` at the save times ``t0 + k dt``; ``ok``
    (bool scalar) whether the final time was reached."""
    import diffrax

    from . import _derivative

    solver_name, new_per_step = PAIRS[integrator]
    solver_cls = getattr(diffrax, solver_name)
    dtype = s0.q.dtype
    ts = t0 + dt * jnp.arange(n_steps + 1, dtype=dtype)
    held_tau = tau_fn is None and tau_arr.ndim == 2
    held_ctl = ctl.kind == "held"

    def step_index(t):
        # the save interval [t_k, t_{k+1}) holding t, by exact comparison with the save times (diffrax
        # ends a step just before a jump time and starts the next just after it)
        return jnp.clip(jnp.searchsorted(ts, t, side="right") - 1, 0, n_steps - 1)

    def inputs(t, s, k):
        tau = tau_fn(t, s.q, s.qd) if tau_fn is not None else (tau_arr[k] if held_tau else tau_arr)
        return tau, ctl.at(k, t, s)

    def field(t, y, args):
        tau, u = inputs(t, y, step_index(t) if (held_tau or held_ctl) else 0)
        return _derivative(model, y, tau, t, u)[0]

    pid = dict(rtol=accuracy, atol=accuracy, norm=_group_norm, pcoeff=PCOEFF, icoeff=ICOEFF)
    n_jumps = n_steps - 1 if (held_tau or held_ctl) else 0
    if n_jumps:
        pid["jump_ts"] = ts[1:-1]
    if ctl.kind == "table":
        pid["step_ts"] = ctl.times
    controller = diffrax.PIDController(**pid)
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(field), solver_cls(), t0=ts[0], t1=ts[-1], dt0=None, y0=s0,
        saveat=diffrax.SaveAt(subs=[diffrax.SubSaveAt(ts=ts[1:]),
                                    diffrax.SubSaveAt(t1=True, fn=lambda t, y, args: t)]),
        stepsize_controller=controller, max_steps=max_steps, throw=False,
        adjoint=diffrax.RecursiveCheckpointAdjoint())
    ok = sol.result == diffrax.RESULTS.successful
    saved, t_end = sol.ys
    states = jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a[None], b]), s0, saved)
    st = sol.stats
    n_att = jnp.asarray(st["num_steps"])
    stats = SolverStats(1 + new_per_step * n_att + n_jumps, jnp.asarray(st["num_accepted_steps"]),
                        jnp.asarray(st["num_rejected_steps"]), jnp.reshape(t_end, ()))
    T = None
    if outputs and s0.activation is not None:
        ks = jnp.minimum(jnp.arange(n_steps + 1), n_steps - 1)

        def force(t, s, k):
            tau, u = inputs(t, s, k)
            return _derivative(model, s, tau, t, u)[1]

        T = jax.vmap(force)(ts, states, ks)
    return states, T, stats, ok


def _raise_failed(ok, t_reached, t_final, max_steps=None):
    ok = np.asarray(ok)
    if ok.all():
        return
    bad = np.flatnonzero(~ok.reshape(-1))
    t = np.asarray(t_reached).reshape(-1)[bad]
    who = "" if ok.ndim == 0 else f" for trajectory {bad[0]} ({bad.size} of {ok.size} failed)"
    raise IntegrationError(f"adaptive integration stopped at t = {t[0]:.9g} s before t_final = "
                           f"{float(np.ravel(t_final)[0]):.9g} s{who}: max_steps = {max_steps} attempted steps did "
                           "not reach the final time (a stiff phase or a non-finite derivative); raise max_steps or loosen "
                           "accuracy")


def check_result(ok, stats: SolverStats, t_final, traced: bool, max_steps=None):
    """Raise :class:`IntegrationError` when a solve failed (``ok`` False): on the host for concrete
    results, from the compiled program (a callback, so the message can name the time) when the
    results are traced. Returns nothing."""
    if traced:
        jax.debug.callback(partial(_raise_failed, max_steps=max_steps), ok, stats.t_reached, t_final)
    else:
        _raise_failed(ok, stats.t_reached, t_final, max_steps)
