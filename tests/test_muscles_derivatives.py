"""Autodiff derivatives of every model against central finite differences.

Each model's tendon force and fibre-state derivative are differentiated with
respect to activation, fibre state, L and L̇ (forward and reverse mode agree
to rounding), with respect to parameters, and the equilibrium state with
respect to its inputs (implicit derivative of the bracketed solve).

Step: central differences with one Richardson extrapolation, ``(4 D(h/2) −
D(h))/3``, with ``h = 1e-6·scale`` (scale: 1 for activation and normalized
quantities, ℓ_opt for lengths, ℓ_opt·vmax for speeds, the value itself for
parameters): the truncation error is ~h⁴·f⁽⁵⁾ (a plain central difference,
~h²·f‴, reaches 2e-6 on Thelen's eccentric hyperbola near its asymptote) and
the rounding error ~1e-16·f/h ≈ 1e-10 relative, so 1e-6 relative (to the
larger of the derivative and 1e-3 of the output's scale over the input's scale)
leaves room for the solves, which converge to rounding. States are drawn
near equilibrium, away from the models' kinks (slack tendon, ℓ = ℓ_opt for
Thelen's passive curve, the isometric point of Thelen's f_V) by construction
of the sampling ranges (a kink within h of a sample has probability ~1e-6).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import musculax  # noqa: F401
from musculax import muscles as M
from musculax.io.osim import parse_osim

from _muscle_oracle import MODELS, degroote_tug, rigid_tendon_tug, undamped_tug

H = 1e-6
RTOL = 1e-6


def central(f, x, h):
    """Central difference with one Richardson step (error O(h^4)): (4 D(h/2) - D(h)) / 3."""
    d1 = (f(x + h) - f(x - h)) / (2 * h)
    d2 = (f(x + h / 2) - f(x - h / 2)) / h
    return (4 * d2 - d1) / 3


def _case(tmp_path, name):
    if name == "thelen":
        path = MODELS / "arm26.osim"
    elif name == "millard_damped":
        path = MODELS / "Tug_of_War_Millard.osim"
    elif name == "millard_undamped":
        path = undamped_tug(tmp_path)
    elif name == "millard_rigid":
        doc = parse_osim(str(MODELS / "Tug_of_War_Millard.osim"))
        for m in doc.muscles:
            m.params["ignore_tendon_compliance"] = True
        return M.muscle_set(doc.muscles).groups[0]
    elif name.startswith("degroote"):
        path = degroote_tug(tmp_path, name.split("_")[1])
    else:
        path = rigid_tendon_tug(tmp_path, True)
    return M.muscle_set(parse_osim(str(path)).muscles).groups[0]


def _states(g, rng, k=3):
    """k states per muscle near equilibrium: activation, fibre state, L, L̇ (arrays (k·n,))."""
    p = g.params
    n = len(g.names)
    lopt = np.tile(np.asarray(p.optimal_fiber_length), k)
    tsl = np.tile(np.asarray(p.tendon_slack_length), k)
    w = np.tile(np.asarray(p.fiber_width), k)
    vmax = np.tile(np.asarray(p.max_contraction_velocity), k)
    a = rng.uniform(0.2, 0.9, k * n)
    lce = lopt * rng.uniform(0.75, 0.95, k * n)  # below ℓ_opt: Thelen's passive kink stays away
    strain = rng.uniform(0.01, 0.03, k * n)  # tendon taut, in the toe or linear region
    along = np.sqrt(np.maximum(lce ** 2 - w ** 2, 1e-12))
    L = tsl * (1 + strain) + along
    Ld = lopt * vmax * rng.uniform(0.05, 0.3, k * n) * rng.choice([-1.0, 1.0], k * n)
    if g.kind == "degroote":
        s = rng.uniform(0.2, 0.9, k * n)
    else:
        s = lce
    return a, s, L, Ld, lopt, vmax


def _fn(g):
    spec = M.MODELS[g.kind]

    def one(p, a, s, L, Ld, r):
        b = jax.tree.map(lambda x: x[None], p)
        out = spec.compute(b, a[None], s[None], L[None], Ld[None], g.variant, r[None])
        return jnp.stack([out.tendon_force[0], out.fiber_state_dot[0]])

    return one


CASES = ["thelen", "millard_damped", "millard_undamped", "millard_rigid", "degroote_explicit",
         "degroote_implicit", "degroote_rigid", "rigid_tendon"]


@pytest.mark.parametrize("name", CASES)
def test_state_derivatives_match_finite_differences(tmp_path, name):
    g = _case(tmp_path, name)
    rng = np.random.default_rng(sum(map(ord, name)))
    k = 3
    a, s, L, Ld, lopt, vmax = _states(g, rng, k)
    r = rng.uniform(-2, 2, a.shape)  # DeGroote's implicit derivative control
    p = jax.tree.map(lambda x: jnp.concatenate([x] * k), g.params)
    one = _fn(g)
    def both(*z):  # value, forward-mode Jacobian and reverse-mode gradient of T: one program
        return (one(*z), jax.jacfwd(one, argnums=(1, 2, 3, 4))(*z),
                jnp.stack(jax.grad(lambda *y: one(*y)[0], argnums=(1, 2, 3, 4))(*z)))

    run = jax.jit(jax.vmap(both))

    def f(*z):
        return run(*z)[0]

    x = [jnp.asarray(v) for v in (a, s, L, Ld)]
    scales = [np.ones_like(a), lopt if g.kind != "degroote" else np.ones_like(a), lopt, lopt * vmax]
    out0, J, R = run(p, *x, jnp.asarray(r))
    out0, J, R = np.asarray(out0), [np.asarray(j) for j in J], np.asarray(R)  # (m, 2), 4 × (m, 2), (m, 4)
    fiso = np.asarray(p.max_isometric_force)
    out_scale = np.stack([fiso, np.maximum(np.abs(out0[:, 1]), 1e-3 * (lopt * vmax if g.kind != "degroote" else 1))], 1)
    for i, (xi, sc) in enumerate(zip(x, scales)):
        h = H * sc

        def fi(xi, i=i):  # outputs (2, m), so that they broadcast against the steps (m,)
            return np.asarray(f(p, *[v if j != i else xi for j, v in enumerate(x)], jnp.asarray(r))).T

        fd = central(fi, np.asarray(x[i]), h).T
        floor = 1e-3 * out_scale / sc[:, None]
        err = np.abs(J[i] - fd) / np.maximum(np.abs(fd), floor)
        assert err.max() < RTOL, (name, ["a", "s", "L", "Ldot"][i], err.max())
    np.testing.assert_allclose(R.T, np.stack([Ji[:, 0] for Ji in J]), rtol=1e-10, atol=1e-9 * fiso.max())
    assert np.all(np.isfinite(R))


PARAMS = {
    "thelen": ("max_isometric_force", "optimal_fiber_length", "tendon_slack_length", "FmaxTendonStrain", "Af",
               "KshapeActive"),
    "millard_damped": ("optimal_fiber_length", "tendon_slack_length", "fiber_damping", "fse_strain_at_one_norm_force",
                       "fal_transition_norm_fiber_length", "fv_isometric_slope"),
    "degroote_explicit": ("optimal_fiber_length", "tendon_strain_at_one_norm_force", "active_force_width_scale",
                          "passive_fiber_strain_at_one_norm_force"),
}


@pytest.mark.parametrize("name", list(PARAMS))
def test_parameter_derivatives_match_finite_differences(tmp_path, name):
    g = _case(tmp_path, name)
    rng = np.random.default_rng(3 + len(name))
    a, s, L, Ld, lopt, vmax = _states(g, rng, 1)
    one = _fn(g)
    x = [jnp.asarray(v) for v in (a, s, L, Ld, np.zeros_like(a))]

    fiso = np.asarray(g.params.max_isometric_force)
    sdot_scale = fiso if g.kind == "degroote" else fiso / (lopt * vmax)  # N per unit of ṡ

    def T(p):  # tendon force plus the fibre-state derivative, both in N
        if g.kind == "millard":  # rebuild the Bézier curves from the (perturbed) curve properties
            p = M.params.with_curves(p)
        out = jax.vmap(one)(p, *x)
        return (out[:, 0] + sdot_scale * out[:, 1]).sum()

    grad = jax.jit(jax.grad(T))(g.params)
    Tj = jax.jit(T)
    for field in PARAMS[name]:
        v = np.asarray(getattr(g.params, field))
        for m in range(v.size):
            h = H * abs(v[m])

            def Tv(q, m=m, field=field, v=v):
                return float(Tj(dataclasses.replace(g.params, **{field: jnp.asarray(v).at[m].set(q)})))

            fd = central(Tv, float(v[m]), h)
            ad = float(np.asarray(getattr(grad, field))[m])
            scale = float(np.asarray(g.params.max_isometric_force)[m]) / abs(v[m])
            assert abs(ad - fd) <= RTOL * max(abs(fd), 1e-3 * scale), (name, field, m, ad, fd)
            assert abs(fd) > 1e-6 * scale, (name, field, "the outputs should depend on it here")


@pytest.mark.parametrize("name", ["thelen", "millard_damped", "degroote_explicit"])
def test_equilibrium_derivatives_match_finite_differences(tmp_path, name):
    g = _case(tmp_path, name)
    rng = np.random.default_rng(5)
    a, _, L, Ld, lopt, vmax = _states(g, rng, 2)
    if name == "degroote_explicit":
        Ld = 0.2 * Ld  # stay within vmax so that an equilibrium exists
    p = jax.tree.map(lambda x: jnp.concatenate([x] * 2), g.params)
    spec = M.MODELS[g.kind]

    def one(p, a, L, Ld):
        b = jax.tree.map(lambda x: x[None], p)
        s, st = spec.equilibrium(b, a[None], L[None], Ld[None], g.variant)
        return s[0], st[0]

    def all_(p, a, L, Ld):
        # value, status, forward-mode Jacobian (a, L, L̇) and reverse-mode dL in one program
        (s, st), (ja, jl, jv) = jax.vmap(lambda *z: (one(*z), jax.jacfwd(lambda *y: one(*y)[0], argnums=(1, 2, 3))(*z)))(
            p, a, L, Ld)
        gl = jax.grad(lambda L: jax.vmap(lambda *z: one(*z)[0])(p, a, L, Ld).sum())(L)
        return s, st, (ja, jl, jv), gl

    run = jax.jit(all_)
    x = [jnp.asarray(v) for v in (a, L, Ld)]
    s0, st, J, gl = run(p, *x)
    assert np.all(np.asarray(st) == 0)
    s_scale = 1.0 if g.kind == "degroote" else lopt
    for i, sc in enumerate([np.ones_like(a), lopt, lopt * vmax]):
        h = H * sc

        def si(xi, i=i):
            return np.asarray(run(p, *[v if j != i else xi for j, v in enumerate(x)])[0])

        fd = central(si, np.asarray(x[i]), h)
        err = np.abs(np.asarray(J[i]) - fd) / np.maximum(np.abs(fd), 1e-3 * s_scale / sc)
        assert err.max() < RTOL, (name, ["a", "L", "Ldot"][i], err.max())
    np.testing.assert_allclose(np.asarray(gl), np.asarray(J[1]), rtol=1e-9)  # reverse mode through the solve


def test_second_derivative_through_bezier_solves():
    """The implicit-derivative rule is itself differentiable: d²T/dL² of the damped Millard model."""
    g = M.muscle_set(parse_osim(str(MODELS / "Tug_of_War_Millard.osim")).muscles).groups[0]
    rng = np.random.default_rng(9)
    a, s, L, Ld, lopt, vmax = _states(g, rng, 1)
    one = _fn(g)
    p = g.params

    def T(L):
        return jax.vmap(one)(p, jnp.asarray(a), jnp.asarray(s), L, jnp.asarray(Ld), jnp.zeros(2))[:, 0]

    d1 = jax.jit(lambda L: jax.vmap(jax.grad(lambda l, i: T(L.at[i].set(l))[i]), in_axes=(0, 0))(L, jnp.arange(2)))
    d2 = jax.jit(jax.vmap(jax.grad(jax.grad(lambda l, i: T(jnp.asarray(L).at[i].set(l))[i])), in_axes=(0, 0)))
    h = 1e-5 * lopt
    Lj = jnp.asarray(L)
    fd = (np.asarray(d1(Lj + h)) - np.asarray(d1(Lj - h))) / (2 * h)
    ad = np.asarray(d2(Lj, jnp.arange(2)))
    assert np.all(np.isfinite(ad))
    np.testing.assert_allclose(ad, fd, rtol=1e-5)
