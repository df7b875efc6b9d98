"""What the muscle-mass policy does to inverse dynamics (issue 11 §1): "added" vs "conserve".

OpenSim's segment masses already contain the muscles, so physiological muscle mass
(``ρ F_max/σ L_opt``, :mod:`musculax.muscles.mass`) put *on top* of them ("added") makes the
model heavier and the "effect of muscle mass" in inverse dynamics is mostly extra weight;
"conserve" (the default) takes it out of the bodies along each path. Printed: total masses, the
pelvis vertical generalized force (``pelvis_ty``) at rest in the default pose, and along a
smooth 1 s swing of every coordinate (41 frames, analytic q̇, q̈), massless vs each policy.

Wrapped muscles' mass points are put on their unwrapped path-point polylines here
(``model.without_wraps``): compiling Rajagopal2016's 42 exact-mode wrapped muscles' mass points
takes many minutes, and the weight, which is what the policies change, does not depend on it.

Run:  PYTHONPATH=src .venv/bin/python experiments/mass_policy_id.py [MODEL]   (Rajagopal2016, the
75 kg gait model, by default; about a minute)
"""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

import jax.numpy as jnp
import numpy as np

import musculax as mx
from musculax.model import without_wraps

MODELS = Path(__file__).resolve().parents[2] / "shared" / "models"


def load(path, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", mx.io.OsimWarning)
        return without_wraps(mx.load_osim(path, **kw))


def swing(model, t):
    """q, q̇, q̈ (n, nq): each coordinate swings sinusoidally through the middle 30 % of its range."""
    lo = np.maximum(np.asarray(model.q_lower), -np.pi / 2)
    hi = np.minimum(np.asarray(model.q_upper), np.pi / 2)
    kinds = np.array(mx.io.coordinate_motion_types(model))
    lo = np.where(kinds == "translational", np.maximum(lo, -0.5), lo)
    hi = np.where(kinds == "translational", np.minimum(hi, 0.5), hi)
    mid, amp = 0.5 * (lo + hi), 0.15 * (hi - lo)
    w, ph = 2 * np.pi * (0.7 + 0.05 * np.arange(model.nq)), np.arange(model.nq)
    arg = w * t[:, None] + ph
    return mid + amp * np.sin(arg), amp * w * np.cos(arg), -amp * w**2 * np.sin(arg)


def main(name="Rajagopal2016"):
    path = MODELS / f"{name}.osim"
    models = {"massless": load(path), "added": load(path, muscle_mass="physiological", mass_policy="added"),
              "conserve": load(path, muscle_mass="physiological", mass_policy="conserve")}
    m0 = models["massless"]
    k = m0.coordinate_names.index("pelvis_ty")
    q, qd, qdd = (jnp.asarray(a) for a in swing(m0, np.linspace(0.0, 1.0, 41)))
    z = jnp.zeros(m0.nq)
    print(f"{name}: mass policy effect on inverse dynamics (pelvis_ty, N)")
    tau = {}
    for lab, m in models.items():
        tau[lab] = np.asarray(mx.inverse_dynamics(m, q, qd, qdd))
        static = float(mx.inverse_dynamics(m, m.q_default, z, z)[k])
        print(f"  {lab:9s} total mass {m.total_mass():8.4f} kg (muscles {float(jnp.sum(m.mp_mass)):7.4f} kg); "
              f"at rest {static:9.3f} N; along the swing mean {tau[lab][:, k].mean():9.3f} N")
    ref = tau["massless"]
    for lab in ("added", "conserve"):
        d = tau[lab][:, k] - ref[:, k]
        rel = np.abs(tau[lab] - ref).max() / np.abs(ref).max()
        print(f"  {lab} − massless along the swing: pelvis_ty mean {d.mean():+.3f} N, max |Δ| {np.abs(d).max():.3f} N; "
              f"all coordinates max |Δτ| / max |τ| = {rel:.3g}")


if __name__ == "__main__":
    main(*sys.argv[1:])
