"""Inverse dynamics along a motion, the way OpenSim's InverseDynamicsTool does it.

OpenSim 4.6's tool (``InverseDynamicsTool::run``) processes the coordinates as:

1. **Pad** (only when a low-pass cut-off is given): ``n // 2`` samples are
   prepended and appended, each the point reflection of the signal about its
   end sample (``2 y₀ − y_k``), the time column included, so value and slope
   continue smoothly.
2. **Resample** (only if, after padding, the smallest time step is more than
   machine epsilon below the mean one): the padded samples are fitted with the
   spline of step 4 and evaluated at ``t₀, t₀ + h, …`` (``h`` the smallest step,
   accumulated by repeated addition, up to the last time).
3. **Low-pass**: a third-order Butterworth IIR (bilinear transform with
   pre-warping, ``w = tan(π f_c h)``) run forward, then backward; on each pass
   the first three outputs are copied from the input. A cut-off at or above
   half the sampling rate is lowered to ``0.49 / h``.
4. **Spline**: each column is interpolated (error variance 0 in Woltring's
   GCVSPL) by a quintic spline with natural end conditions (third and fourth
   derivatives zero at both ends); ``q̇`` and ``q̈`` are its derivatives.
5. **Solve** at every sample time of the processed table — the padded frames
   included — for ``τ = M q̈ − f`` with muscle forces excluded.

Here steps 1–4 are NumPy/SciPy (the data are small and the filter is
sequential), step 5 is one jitted ``vmap`` over frames, chunked for the
progress bar. By default only frames inside the input's time range are
returned (OpenSim also writes the padded ones, which carry no information).
Coupled (dependent) coordinates are eliminated in musculax and follow the
filtered independent ones through the coupler; for OpenSim's linear couplers
this equals OpenSim's filtering of the dependent column (filter and spline are
linear), for nonlinear couplers it differs at the filter's level.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
from scipy.interpolate import make_interp_spline
from scipy.signal import lfilter, lfiltic

from ..errors import MotionError
from . import inverse_dynamics

#: SimTK::Eps, the tolerance of OpenSim's uniform-sampling test
_EPS = np.finfo(float).eps


# ------------------------------------------------------------ signal steps
def pad_reflect(times, y, n_pad):
    """OpenSim's ``Signal::Pad``: odd reflection about both end samples.

    ``times`` (n,), ``y`` (n, k) → (n + 2 n_pad,), (n + 2 n_pad, k).
    """
    if n_pad == 0:
        return times, y
    if n_pad > times.size - 1:
        raise MotionError(f"cannot pad {times.size} frames by {n_pad}")

    def one(a):
        head = 2.0 * a[0] - a[n_pad:0:-1]
        tail = 2.0 * a[-1] - a[-2:-n_pad - 2:-1]
        return np.concatenate([head, a, tail])

    return one(times), np.stack([one(c) for c in y.T], -1)


def butter3_filtfilt(y, dt, cutoff_hz):
    """OpenSim's ``Signal::LowpassIIR``: 3rd-order Butterworth, forward then backward.

    ``y`` (n, k) sampled every ``dt`` s; returns (filtered (n, k), cut-off used in Hz).
    """
    fs = 1.0 / dt
    fc = float(cutoff_hz)
    if fc >= 0.5 * fs:  # OpenSim's rule, with its warning
        fc = 0.49 * fs
    w = math.tan(2.0 * math.pi * fc * dt / 2.0)
    w2, w3 = w * w, w * w * w
    den = (w + 1.0) * (w2 + w + 1.0)
    num = np.array([w3, 3 * w3, 3 * w3, w3]) / den
    a = np.array([1.0, (3 * w3 + 2 * w2 - 2 * w - 3) / den, (3 * w3 - 2 * w2 - 2 * w + 3) / den,
                  (w - 1.0) * (w2 - w + 1.0) / den])

    def one_pass(x):
        # outputs 0..2 are the inputs; the recursion starts at sample 3 from that history
        out = x.copy()
        zi = lfiltic(num, a, y=x[2::-1], x=x[2::-1])
        out[3:], _ = lfilter(num, a, x[3:], zi=zi)
        return out

    if y.shape[0] < 4:
        raise MotionError(f"low-pass filter needs at least 4 frames, got {y.shape[0]}")
    cols = [one_pass(one_pass(c)[::-1])[::-1] for c in y.T]
    return np.stack(cols, -1), fc


def quintic_splines(times, y):
    """Natural quintic interpolating splines (GCVSPL, half-order 3, variance 0) of each column."""
    if times.size < 6:
        raise MotionError(f"quintic splines need at least 6 frames, got {times.size}")
    z = np.zeros(y.shape[1:])
    natural = [(3, z), (4, z)]  # third and fourth derivatives vanish at both ends
    return make_interp_spline(times, y, k=5, bc_type=(natural, natural), axis=0)


def _is_uniform(times):
    """OpenSim's test: mean step minus smallest step within machine epsilon."""
    d = np.diff(times)
    return (times[-1] - times[0]) / (times.size - 1) - d.min() <= _EPS, float(d.min())


def _resample(times, y, dt):
    """``Storage::resample``: spline through the samples, evaluated at accumulated steps."""
    new = []
    x = times[0]
    while x <= times[-1]:
        new.append(x)
        if x < times[-1]:
            x += dt
        else:
            break
    new = np.array(new)
    return new, quintic_splines(times, y)(new)


def process_coordinates(times, q, lowpass_hz=None):
    """Steps 1–4 of the module docstring.

    Args:
        times: (n,) s, strictly increasing.
        q: (n, nq) coordinates (rad, m).
        lowpass_hz: cut-off in Hz, or ``None`` (or a negative value, OpenSim's
            ``-1``) for no filtering and no padding.

    Returns:
        ``(t, q, qd, qdd, inside)``: the processed sample times (m,) s, the
        spline's values and first two derivatives (m, nq) in units/s and
        units/s², and a boolean mask (m,) of the samples inside the input's
        time range.
    """
    t = np.asarray(times, float)
    y = np.asarray(q, float)
    t0, t1 = t[0], t[-1]
    if lowpass_hz is not None and lowpass_hz >= 0:
        t, y = pad_reflect(t, y, t.size // 2)
        uniform, dtmin = _is_uniform(t)
        if dtmin < _EPS:
            raise MotionError("time steps too small to resample")
        if not uniform:
            t, y = _resample(t, y, dtmin)
        y, _ = butter3_filtfilt(y, dtmin, lowpass_hz)
    spl = quintic_splines(t, y)
    vals = [spl(t), spl.derivative(1)(t), spl.derivative(2)(t)]
    inside = (t >= t0) & (t <= t1)
    return (t, *vals, inside)


# ------------------------------------------------------------ validation
def check_motion(model, times, q, check_ranges=True, range_tol=1e-9):
    """Refuse NaN/inf, non-increasing time and (optionally) coordinates outside their ranges.

    Raises :class:`MotionError` naming the row and the coordinate. Ranges are
    the model's ``q_lower``/``q_upper`` (rad, m), widened by ``range_tol``.
    """
    times = np.asarray(times, float)
    q = np.asarray(q, float)
    names = model.coordinate_names
    if times.ndim != 1 or q.shape != (times.size, model.nq):
        raise MotionError(f"expected times (n,) and q (n, {model.nq}), got {times.shape} and {q.shape}")
    if times.size < 6:
        raise MotionError(f"a motion needs at least 6 frames, got {times.size}")
    bad = np.argwhere(~np.isfinite(times))
    if bad.size:
        raise MotionError(f"row {int(bad[0, 0])}: time is {times[bad[0, 0]]}")
    bad = np.argwhere(~np.isfinite(q))
    if bad.size:
        r, c = map(int, bad[0])
        raise MotionError(f"row {r} (t = {times[r]:g} s), column {names[c]!r}: value {q[r, c]}")
    d = np.diff(times)
    if np.any(d <= 0):
        r = int(np.nonzero(d <= 0)[0][0]) + 1
        raise MotionError(f"time is not strictly increasing at row {r} (t = {times[r]!r} after {times[r - 1]!r})")
    if check_ranges:
        lo = np.asarray(model.q_lower) - range_tol
        hi = np.asarray(model.q_upper) + range_tol
        out = (q < lo) | (q > hi)
        if np.any(out):
            r, c = map(int, np.argwhere(out)[0])
            n_out = int(out[:, c].sum())
            raise MotionError(
                f"row {r} (t = {times[r]:g} s), column {names[c]!r}: value {q[r, c]:.6g} outside the "
                f"coordinate's range [{float(model.q_lower[c]):.6g}, {float(model.q_upper[c]):.6g}] "
                f"({n_out} rows of this column are outside; pass check_ranges=False to allow)")


# ------------------------------------------------------------ solve
def _id_frames(model, q, qd, qdd):

    return inverse_dynamics(model, q, qd, qdd)


#: one compiled ID per model structure; the model is a pytree argument, so
#: models of the same shape (e.g. other muscle masses) reuse the compilation
_id_jit = jax.jit(_id_frames)


def solve_frames(model, q, qd, qdd, chunk=256, progress=False):
    """``τ = M q̈ − f`` (n, nq) for frames (n, nq), batched in chunks of ``chunk`` frames.

    Every chunk has the same shape, whatever the motion's length (the last is
    padded by repeating its final frame), so the jitted ``vmap`` compiles once
    per model structure. ``progress``: show a tqdm bar.
    """
    q, qd, qdd = (np.asarray(a, float) for a in (q, qd, qdd))
    n = q.shape[0]
    out = np.empty_like(q)
    # ``info`` (summary text) is static pytree data that the dynamics never read:
    # dropping it lets models differing only in muscle mass share one compilation
    model = dataclasses.replace(model, info=())
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n, unit="frame", desc="inverse dynamics")
    for s in range(0, n, chunk):
        e = min(s + chunk, n)
        idx = np.minimum(np.arange(s, s + chunk), n - 1)
        tau = _id_jit(model, jnp.asarray(q[idx]), jnp.asarray(qd[idx]), jnp.asarray(qdd[idx]))
        out[s:e] = np.asarray(tau)[: e - s]
        if bar is not None:
            bar.update(e - s)
    if bar is not None:
        bar.close()
    return out


def inverse_dynamics_motion(model, times, q, lowpass_hz=None, *, check_ranges=True,
                            include_padding=False, chunk=256, progress=False, return_kinematics=False):
    """Generalized forces along a motion, as OpenSim's InverseDynamicsTool computes them.

    Args:
        model: a :class:`~musculax.Model` (e.g. from :func:`~musculax.load_osim`);
            muscle mass, if any, is included, muscle *forces* are not.
        times: (n,) s, strictly increasing (n ≥ 6).
        q: (n, nq) coordinates in model units (rad, m), columns in
            ``model.coordinate_names`` order.
        lowpass_hz: low-pass cut-off in Hz (OpenSim's ``lowpass_cutoff_frequency``);
            ``None`` or negative: no filtering (OpenSim's default ``-1``).
        check_ranges: refuse coordinates outside their ranges (:class:`MotionError`).
        include_padding: also return the padded frames OpenSim writes.
        chunk: frames per jitted batch; progress: show a progress bar.
        return_kinematics: also return the processed ``(q, q̇, q̈)``.

    Returns:
        ``(t, tau)``: times (m,) s and generalized forces (m, nq) in N·m for
        rotational and N for translational coordinates; with
        ``return_kinematics`` ``(t, tau, (q, qd, qdd))``. Without padding and
        resampling ``t`` equals ``times``.
    """
    check_motion(model, times, q, check_ranges=check_ranges)
    t, qq, qd, qdd, inside = process_coordinates(times, q, lowpass_hz)
    if not include_padding:
        t, qq, qd, qdd = t[inside], qq[inside], qd[inside], qdd[inside]
    tau = solve_frames(model, qq, qd, qdd, chunk=chunk, progress=progress)
    if return_kinematics:
        return t, tau, (qq, qd, qdd)
    return t, tau
