"""Actuator controls over time for :func:`musculax.simulate` (issue 11 §3).

A control vector ``u`` (n_act,) is ordered as ``model.actuator_names``: muscle excitations
(dimensionless, in [0, 1]) and coordinate-actuator controls (``τ = optimal_force · u``).
:func:`prepare_controls` turns what a caller passes into a :class:`Controls` pytree, checked on
the host once:

* ``None``: every control 0;
* an array (n_act,): held constant;
* an array (n_steps, n_act): row ``k`` held over step ``k`` (as the ``tau`` argument);
* a callable ``u(t, state) -> (n_act,)`` evaluated at every stage time of the integrator
  (traced: not checked; muscle excitations are clipped to [0, 1] in the actuation stage);
* a path to an OpenSim controls ``.sto`` (e.g. CMC's ``*_controls.sto``): one column per
  actuator, labelled with its name (or ``/forceset/<name>``), linearly interpolated in time
  and held beyond the ends, as OpenSim's ``ControlSetController`` does with linear
  ``ControlLinear`` nodes; actuators without a column get 0.

Arrays and files are refused with :class:`~musculax.ModelError` for NaN or infinite values and
for columns naming no actuator (naming them); muscle excitations outside [0, 1] are clipped,
with one warning per call naming the actuators.
"""

from __future__ import annotations

import dataclasses
import os
import warnings
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from ..errors import ModelError
from ..io.storage import read_storage


class ControlWarning(UserWarning):
    """Controls changed on input (muscle excitations clipped to [0, 1])."""


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Controls:
    """Controls over time: ``values`` (n_act,) constant, (n_steps, n_act) held per step, or
    (T, n_act) samples at ``times`` (T,) s (linear interpolation); ``kind`` one of "constant",
    "held", "table", "function" (``fn(t, state)``)."""

    values: jax.Array
    times: jax.Array | None = None
    kind: str = dataclasses.field(default="constant", metadata={"static": True})
    fn: Callable | None = dataclasses.field(default=None, metadata={"static": True})

    def at(self, k, t, state):
        """The control vector (n_act,) during step ``k`` at time ``t`` s and ``state``."""
        if self.kind == "function":
            return jnp.asarray(self.fn(t, state), self.values.dtype)
        if self.kind == "held":
            return self.values[jnp.minimum(k, self.values.shape[0] - 1)]
        if self.kind == "table":
            return jax.vmap(lambda col: jnp.interp(t, self.times, col), in_axes=1)(self.values)
        return self.values


def _read_controls_file(model, path):
    st = read_storage(path)  # refuses NaN/inf, ragged rows, non-increasing time (MotionError)
    names = list(model.actuator_names)
    cols, unknown = {}, []
    for j, lab in enumerate(st.labels[1:], 1):
        name = lab[len("/forceset/"):] if lab.startswith("/forceset/") else lab
        if name not in names:
            unknown.append(lab)
        else:
            cols[names.index(name)] = j
    if unknown:
        raise ModelError(f"{os.fspath(path)}: controls for unknown actuator(s) {', '.join(unknown)} "
                         f"(the model's actuators: {', '.join(names) or 'none'})")
    values = np.zeros((st.data.shape[0], len(names)))
    for i, j in cols.items():
        values[:, i] = st.data[:, j]
    return st.time, values


def _check_values(model, values, where):
    bad = ~np.isfinite(values)
    if bad.any():
        names = [model.actuator_names[i] for i in np.flatnonzero(bad.reshape(-1, values.shape[-1]).any(0))]
        raise ModelError(f"{where}: controls are NaN or infinite for actuator(s) {', '.join(names)}")
    slots = np.asarray(model.muscle_controls, int)
    if slots.size:
        m = values[..., slots]
        out = (m < 0) | (m > 1)
        if out.any():
            names = [model.actuator_names[slots[i]] for i in np.flatnonzero(out.reshape(-1, slots.size).any(0))]
            warnings.warn(ControlWarning(f"{where}: muscle excitations outside [0, 1] clipped for "
                                         f"{', '.join(names)}"), stacklevel=3)
            values = values.copy()
            values[..., slots] = np.clip(m, 0.0, 1.0)
    return values


def prepare_controls(model, controls, n_steps: int, dtype) -> Controls:
    """A checked :class:`Controls` from ``None``, an array, a callable or a ``.sto`` path (see the
    module docstring)."""
    n = model.n_actuators
    if controls is None:
        return Controls(jnp.zeros((n,), dtype))
    if isinstance(controls, Controls):
        return controls
    if callable(controls):
        return Controls(jnp.zeros((n,), dtype), kind="function", fn=controls)
    if isinstance(controls, (str, os.PathLike)):
        times, values = _read_controls_file(model, controls)
        values = _check_values(model, values, os.fspath(controls))
        return Controls(jnp.asarray(values, dtype), jnp.asarray(times, dtype), kind="table")
    return _from_array(model, controls, n_steps, dtype)


def prepare_batched_controls(model, controls, n_steps: int, batch: int, dtype) -> Controls:
    """Per-trajectory controls for :func:`musculax.simulate_batch`: an array (B, n_act) held
    constant or (B, n_steps, n_act) held per step (row ``b`` for trajectory ``b``), checked as
    :func:`prepare_controls` checks one; the returned :class:`Controls` has the batch axis first
    in ``values`` (``vmap`` over it gives each trajectory its own)."""
    return _from_array(model, controls, n_steps, dtype, batch)


def _from_array(model, controls, n_steps, dtype, batch=None):
    n = model.n_actuators
    lead = () if batch is None else (batch,)
    try:
        values = np.asarray(controls, float)
    except (TypeError, ValueError, jax.errors.TracerArrayConversionError):
        # a traced array (under jit/grad): shape checked, values not
        values = None
    shape = np.shape(controls)
    if shape not in (lead + (n,), lead + (n_steps, n)):
        what = "per-trajectory controls" if lead else "controls"
        raise ModelError(f"{what} must have shape {lead + (n,)} or {lead + (n_steps, n)} (actuators: "
                         f"{', '.join(model.actuator_names) or 'none'}), got {shape}")
    if values is not None:
        controls = _check_values(model, values, "controls")
    return Controls(jnp.asarray(controls, dtype), kind="held" if len(shape) == len(lead) + 2 else "constant")


def cubic_in_time(samples, dt: float, t0: float = 0.0):
    """``τ(t, q=None, qd=None)`` from rows ``samples`` (n+1, k), n ≥ 3, taken at ``t0 + j dt`` (s): uniform
    Catmull–Rom cubics, exact at the samples and O(dt⁴) between them for smooth data (RK4's order; a
    cubically extrapolated ghost row at each end keeps it on the first and last interval). For
    ``simulate(tau=…)``: e.g. generalized forces (N·m, N) sampled along another run."""
    x = jnp.asarray(samples)
    if x.ndim != 2 or x.shape[0] < 4:
        raise ValueError(f"samples must have shape (n+1, k) with n ≥ 3, got {x.shape}")
    x = jnp.concatenate([4 * x[:1] - 6 * x[1:2] + 4 * x[2:3] - x[3:4], x,
                         4 * x[-1:] - 6 * x[-2:-1] + 4 * x[-3:-2] - x[-4:-3]])
    n = samples.shape[0] - 1

    def tau(t, q=None, qd=None):
        u = (t - t0) / dt
        i = jnp.clip(jnp.floor(u), 0, n - 1).astype(jnp.int32)
        s = u - i
        p0, p1, p2, p3 = x[i], x[i + 1], x[i + 2], x[i + 3]
        return 0.5 * (2 * p1 + (p2 - p0) * s + (2 * p0 - 5 * p1 + 4 * p2 - p3) * s ** 2
                      + (3 * (p1 - p2) + p3 - p0) * s ** 3)

    return tau
