"""Equilibrium fibre states against OpenSim 4.6's ``equilibrateMuscles``.

For each model, 100 random poses (free coordinates uniform in their ranges,
speeds uniform in ±``SPEED``) and activations uniform in [0.01, 1]: OpenSim
sets the state, ``equilibrateMuscles``, ``realizeDynamics`` and reports fibre
length, pennation and tendon force; our solve gets OpenSim's path length and
speed and the same activation (all states of a model in one vectorised call).

Tolerances (1e-6 relative, issue 11): fibre length and pennation to 1e-6
relative; the tendon force to ``1e-6·|T| + 2e-8·F_max`` because OpenSim stops
its Newton iteration once ``|F_fibre cos φ − T| < 1e-8 F_max`` (Thelen,
Millard; DeGroote bisects the normalized tendon force to 1e-10), so a small
force can only be checked to OpenSim's own tolerance.

A third of the poses are static (all speeds 0). For the moving ones, Thelen's
equilibrium depends on OpenSim's velocity assumption (the path speed shared
between fibre and tendon by their stiffnesses, which depend on the
force–velocity multiplier, which depends on the shared velocity): we solve
that fixed point exactly; OpenSim's Newton loop updates the velocity once
per iteration and stops as soon as the force balance holds *for the velocity
of the previous iterate*, so its answer can sit off the fixed point (up to
1e-4 in T for glut_max2 of leg6dof9musc at 3e-5 m/s, where Thelen's f_V is
steepest). There the check is that our answer is the root nearest OpenSim's:
``|Δℓ| ≤ 1e-6 ℓ + |r(ℓ_OS)/r'(ℓ_OS)|`` and ``|ΔT| ≤ 1e-6 |T| + 2e-8 F_max +
F_max |r(ℓ_OS)|``, r being the normalized balance residual under the velocity
assumption (one Newton correction of OpenSim's answer; T changes by at most
``F_max |r|`` since the tendon is the stiffer side of the series).

Measured (max over the states; static / moving): arm26 fibre length 5e-10 /
2e-9, T 6e-8 / 2e-7 relative (7e-9 / 3e-8 F_max); leg6dof9musc 5e-9 / 9e-7,
T 2e-7 / 2e-4 relative (1e-8 / 5e-5 F_max, the lagged-velocity states);
Millard (damped, undamped) 2e-9, T 1e-7 relative (8e-9 F_max); DeGroote f_T
8e-7 relative on forces of 1e-4 F_max, T 7e-11 F_max.
"""

from __future__ import annotations

import warnings

import jax
import jax.numpy as jnp
import numpy as np
import opensim as osim
import pytest

import musculax  # noqa: F401
from musculax import ModelError
from musculax import muscles as M
from musculax.io.osim import parse_osim

from _muscle_oracle import MODELS, muscles, path_kinematics, set_random_pose, tile

N_STATES = 100
SPEED = {"arm26": 4.0, "leg6dof9musc": 3.0, "Tug_of_War_Millard": 0.5, "tug_undamped": 0.5, "tug_degroote": 0.5}


def _oracle(path, rng, speed):
    doc = parse_osim(str(path))
    mset = M.muscle_set(doc.muscles)
    (g,) = [g for g in mset.groups if g.variant != "rigid"]
    model = osim.Model(str(path))
    state = model.initSystem()
    mus = muscles(model, g.names)
    rows = []
    failures = []
    while len(rows) < N_STATES:
        set_random_pose(model, state, rng, speed if len(rows) % 3 else 0.0)
        a = rng.uniform(0.01, 1.0, len(mus))
        for m, ai in zip(mus, a):
            m.setActivation(state, ai)
        try:
            model.equilibrateMuscles(state)
        except RuntimeError:  # OpenSim finds no equilibrium, or its Newton loop fails: see below
            failures.append((a, *path_kinematics(mus, state)))
            continue
        model.realizeDynamics(state)
        L, Ld = path_kinematics(mus, state)
        if g.kind == "degroote":
            s = [m.getNormalizedTendonForce(state) for m in mus]
        else:
            s = [m.getFiberLength(state) for m in mus]
        rows.append((a, L, Ld, np.array(s), np.array([m.getPennationAngle(state) for m in mus]),
                     np.array([m.getTendonForce(state) for m in mus]), np.array([m.getFiberLength(state) for m in mus])))
    return g, rows, failures


def _ours(g, rows):
    """Our equilibrium and outputs at the oracle's (a, L, L̇) of every row, in one call."""
    k = len(rows)
    p = tile(g.params, k)
    a, L, Ld = (jnp.asarray(np.concatenate([r[i] for r in rows])) for i in range(3))
    spec = M.MODELS[g.kind]

    @jax.jit
    def run(p, a, L, Ld):
        s, status = spec.equilibrium(p, a, L, Ld, g.variant)
        out = spec.compute(p, a, s, L, Ld, g.variant, None)
        return s, status, out

    s, status, out = run(p, a, L, Ld)
    return np.asarray(s), np.asarray(status), out, np.asarray(p.max_isometric_force)


def _thelen_residual(g, rows, lce_ref):
    """Our normalized force-balance residual (and its slope) at OpenSim's fibre lengths."""
    k = len(rows)
    p = tile(g.params, k)
    a, L, Ld = (jnp.asarray(np.concatenate([r[i] for r in rows])) for i in range(3))
    a = M.activation_models.clamp_activation(a, p.minimum_activation)

    def one(p, a, L, Ld, lce):
        return jax.value_and_grad(M.thelen._residual)(lce, (p, a, L, Ld))

    r, dr = jax.jit(jax.vmap(one))(p, a, L, Ld, jnp.asarray(lce_ref))
    return np.asarray(r), np.asarray(dr)


def _tug_variant(tmp_path, name):
    model = osim.Model(str(MODELS / "Tug_of_War_Millard.osim"))
    if name == "tug_degroote":
        osim.DeGrooteFregly2016Muscle.replaceMuscles(model)
    for i in range(model.getMuscles().getSize()):
        mu = model.getMuscles().get(i)
        if name == "tug_undamped":
            osim.Millard2012EquilibriumMuscle.safeDownCast(mu).set_fiber_damping(0.0)
        else:
            d = osim.DeGrooteFregly2016Muscle.safeDownCast(mu)
            d.set_pennation_angle_at_optimal(0.1 + 0.2 * i)
            d.set_fiber_damping(0.05 * i)
    path = tmp_path / f"{name}.osim"
    model.printToXML(str(path))
    return path


@pytest.mark.parametrize("name", ["arm26", "leg6dof9musc", "Tug_of_War_Millard", "tug_undamped", "tug_degroote"])
def test_equilibrium_matches_opensim(tmp_path, name):
    path = MODELS / f"{name}.osim" if name[0].isupper() or name[:3] in ("arm", "leg") else _tug_variant(tmp_path, name)
    rng = np.random.default_rng(sum(map(ord, name)))
    g, rows, failures = _oracle(path, rng, SPEED[name])
    s, status, out, fiso = _ours(g, rows)
    s_ref = np.concatenate([r[3] for r in rows])
    phi_ref = np.concatenate([r[4] for r in rows])
    T_ref = np.concatenate([r[5] for r in rows])
    lce_ref = np.concatenate([r[6] for r in rows])
    assert len(s_ref) >= N_STATES
    assert set(np.unique(status)) <= {0, 1}, "every state OpenSim equilibrated has a solution here"
    # DeGroote's state is OpenSim's bisection result, to 1e-10 absolute: relative to max(|f_T|, 1e-4)
    floor = 1e-4 if g.kind == "degroote" else 1e-9
    Ld = np.concatenate([r[2] for r in rows])
    err_s = np.abs(s - s_ref) / np.maximum(np.abs(s_ref), floor)
    err_l = np.abs(np.asarray(out.fiber_length) - lce_ref) / lce_ref
    err_phi = np.abs(np.asarray(out.pennation_angle) - phi_ref) / np.maximum(phi_ref, 1e-9)
    err_T = np.abs(np.asarray(out.tendon_force) - T_ref)
    tol_T = 1e-6 * np.abs(T_ref) + (2e-8 if g.kind != "degroote" else 1e-9) * fiso
    tol_l = 1e-6 * np.ones_like(lce_ref)
    moving = Ld != 0
    if g.kind == "thelen":  # OpenSim's lagged velocity (module docstring): one Newton step of slack
        r, dr = _thelen_residual(g, rows, lce_ref)
        tol_T = np.where(moving, tol_T + fiso * np.abs(r), tol_T)
        tol_l = np.where(moving, tol_l + np.abs(r / dr) / lce_ref, tol_l)
    assert (~moving).sum() >= N_STATES // 3 * len(g.names)
    assert np.all(err_s <= tol_l), (err_s.max(), int(np.argmax(err_s / tol_l)))
    assert np.all(err_l <= tol_l), err_l.max()
    assert err_phi[~moving].max() < 1e-6 and np.all(err_phi <= tol_l + 1e-12), err_phi.max()
    assert np.all(err_T <= tol_T), np.max(err_T / tol_T)
    if failures:  # the states OpenSim could not equilibrate
        rows_f = [(a, L, Ld) for a, L, Ld in failures]
        _, st_f, _, _ = _ours(g, rows_f)
        st_f = np.asarray(st_f).reshape(len(rows_f), -1)
        if g.kind == "degroote":  # no equilibrium (a fibre shortening faster than vmax): none here either
            assert np.all((st_f == 2).any(axis=1))
        else:  # the undamped model's bare Newton loop diverges (NaN fibre length); the bracket does not
            assert np.all(st_f != 2)
    assert (len(failures) > 0) == (name in ("tug_degroote", "tug_undamped"))


def test_equilibrate_entry_point_matches_equilibrium():
    """``equilibrate`` (host side, checked) gives the same state as the traced ``equilibrium``."""
    doc = parse_osim(str(MODELS / "arm26.osim"))
    mset = M.muscle_set(doc.muscles)
    a = jnp.full(mset.n, 0.4)
    L = jnp.asarray([m.tendon_slack_length + m.optimal_fiber_length for m in doc.muscles])
    Ld = jnp.linspace(-0.1, 0.1, mset.n)
    s = M.equilibrate(mset, a, L, Ld)
    s2, st = jax.jit(M.equilibrium)(mset, a, L, Ld)
    np.testing.assert_array_equal(np.asarray(s), np.asarray(s2))
    assert s.shape == (mset.n_state,) and np.all(np.asarray(st) == 0)


def test_rigid_tendons_have_no_fiber_state():
    doc = parse_osim(str(MODELS / "Rajagopal2016.osim"))
    mset = M.muscle_set(doc.muscles)
    rigid = [i for g in mset.groups if g.variant == "rigid" for i in np.asarray(g.index)]
    assert len(rigid) == 34 and mset.n_state == 80 - 34
    assert not set(rigid) & set(mset.state_muscles)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        L = jnp.asarray([m.tendon_slack_length + m.optimal_fiber_length for m in doc.muscles])
        s = M.equilibrate(mset, jnp.full(mset.n, 0.3), L, jnp.zeros(mset.n))
    assert s.shape == (46,)
    with pytest.raises(ModelError, match="fiber_state must have shape"):
        M.actuation(mset, jnp.full(mset.n, 0.3), jnp.zeros(80), L, jnp.zeros(mset.n))
