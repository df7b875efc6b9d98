"""Rajagopal2016 (80 muscles, 42 of them wrapped) against OpenSim 4.6: path lengths and moment arms."""

from __future__ import annotations

import warnings
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import musculax as mx
from musculax.kinematics import coordinates_all
from conftest import unwrapped

MODEL = Path(__file__).parents[2] / "shared" / "models" / "Rajagopal2016.osim"
N_STATES, N_ARM_STATES = 20, 4


@pytest.fixture(scope="module")
def raj():
    import opensim as osim

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", mx.io.OsimWarning)   # its actuators are not loaded (tested elsewhere)
        # moment arms as the exact derivative of the length (OpenSim's own: tests/test_wrap_forces.py)
        model = mx.load_osim(MODEL, wrap_forces="virtual_work")
    om = osim.Model(str(MODEL))
    s = om.initSystem()
    cs, oms = om.getCoordinateSet(), om.getMuscles()
    rng = np.random.default_rng(2016)
    q = rng.uniform(np.asarray(model.q_lower), np.asarray(model.q_upper), (N_STATES, model.nq))
    allc, names = list(model.all_coordinate_names), list(model.muscle_names)
    # OpenSim's setValue(…, false) leaves coupled coordinates (the patellae's knee_angle_*_beta) where they
    # were: set them from our coupler, as test_osim_models does, so both sides see the same pose
    all_of = jax.jit(jax.vmap(lambda a: coordinates_all(model, a, jnp.zeros_like(a))[0]))

    def lengths(qs):
        out = []
        for qq in np.asarray(all_of(jnp.asarray(qs))):
            for j, c in enumerate(allc):
                cs.get(c).setValue(s, float(qq[j]), False)
            om.realizePosition(s)
            out.append([oms.get(m).getLength(s) for m in names])
        return np.array(out)

    L = lengths(q)
    # central difference of OpenSim's length (h = 1e-6 rad or m: truncation ~1e-14, rounding ~3e-11 m)
    h, qa = 1e-6, q[:N_ARM_STATES]
    fd = np.stack([-(lengths(qa + h * e) - lengths(qa - h * e)) / (2 * h) for e in np.eye(model.nq)], -1)
    wrapped = sorted({int(i) for _, _, _, ix in model.wrap_groups for i in ix})
    two = [int(i) for kd, _, _, ix in model.wrap_groups if len(kd) == 2 for i in ix]
    L_ours, r_ours = mx.lengths_and_moment_arms(model, jnp.asarray(q))   # one compile for both
    ours = dict(L=np.asarray(L_ours), r=np.asarray(r_ours)[:N_ARM_STATES])
    return dict(model=model, q=q, L=L, fd=fd, ours=ours, wrapped=wrapped, two=two)


def test_rajagopal_lengths_match_opensim(raj):
    model, L, Lo = raj["model"], raj["ours"]["L"], raj["L"]
    assert L.shape == (N_STATES, 80) and len(raj["wrapped"]) == 42 and len(raj["two"]) == 4
    rel = np.abs(L - Lo) / Lo
    # not vacuous: many wrapped muscles wrap in some states and not in others
    plain = mx.muscle_lengths(unwrapped(model), jnp.asarray(raj["q"]))
    wraps = np.asarray(L) > np.asarray(plain) + 1e-9
    assert np.sum(wraps[:, raj["wrapped"]].any(0) & ~wraps[:, raj["wrapped"]].all(0)) >= 20
    assert wraps[:, raj["two"]].any()
    print(f"Rajagopal2016: max rel {rel.max():.1e}; gastrocnemii (two cylinders each) max {rel[:, raj['two']].max():.1e}")
    # path points, moving points, the patella coupling, single cylinders and the gastrocnemii's two
    # (OpenSim's several-wraps slide): OpenSim's own constructions, to rounding (measured 1.3e-14)
    assert rel.max() < 1e-12


def test_rajagopal_moment_arms_match_opensim_length_derivative(raj):
    r, fd = raj["ours"]["r"], raj["fd"]
    assert np.max(np.abs(fd)) > 0.02
    d = np.abs(r - fd)
    print(f"Rajagopal2016 moment arms vs central difference of OpenSim's length: max {d.max():.1e} m")
    # our exact derivative against a difference quotient with ~3e-11 m rounding error (measured 9.7e-10 m)
    assert d.max() < 1e-8
