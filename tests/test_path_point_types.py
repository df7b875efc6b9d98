"""Conditional and moving path points (OpenSim's ConditionalPathPoint and MovingPathPoint).

A small synthetic model checks the analytic path-point and mass-point
kinematics (x, J, J̇ q̇) against forward-mode autodiff of positions, the
activity rule and that an inactive point is exactly padding; leg6dof9musc
checks path lengths and moment arms against OpenSim 4.6 at states on both
sides of every conditional range.

OpenSim's moment arm ``computeMomentArm(s, c)`` (MomentArmSolver) is taken
with the coupler constraint enforced, so for leg6dof9musc's knee it is the
total derivative ``−dL/dq`` w.r.t. the independent coordinate, through the
patella's dependent coordinate: the same thing as our reduced
``−J_Lq = −∂L/∂q_all · ∂q_all/∂q``. Every state is evaluated with one
``jax.jit(jax.vmap(...))`` per quantity.
"""

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import opensim as osim
import pytest

import musculax as mx
from conftest import random_inertia
from musculax.model import euler_xyz
from musculax.paths import lengths_from_points, mass_point_x, mass_points, path_activity, path_lengths, path_points

MODELS = Path(__file__).parents[2] / "shared" / "models"
TOL = 1e-10  # relative, analytic against autodiff
N = 24


def rel_err(a, b):
    """Worst relative error over a batch (leading axis), each state scaled by its own max |b|."""
    a, b = np.asarray(a), np.asarray(b)
    ax = tuple(range(1, a.ndim))
    return float(np.max(np.max(np.abs(a - b), ax) / np.maximum(np.max(np.abs(b), ax), 1e-300)))


K_RANGE, D_RANGE = (-1.0, 1.0), (-0.3, 0.9)  # clamp ranges of the moving points' coordinates
K_COND, D_COND, A_COND = (-0.5, 0.3), (0.0, 0.5), (-0.2, 0.4)


def synthetic_model():
    """Ball joint b0 on ground; b1 (hinge ``k``) and b2 (hinge ``d``, coupled: d = 0.5 k + 0.2 k²) on b0.

    Muscles: ``mov`` (a moving point whose x, y, z read k, the dependent d and
    no coordinate), ``cond`` (conditional on k, then a moving point on b1),
    ``cond_in`` / ``cond_out`` (the same path with that point always present /
    removed), ``multi`` (moving origin, conditional points on d and on the ball
    angle a0) and a plain Type I muscle.
    """
    rng = np.random.default_rng(3)
    b = mx.ModelBuilder(gravity=(0.2, -9.81, 0.1))
    for name in ("b0", "b1", "b2"):
        b.add_body(mx.Body(name, rng.uniform(0.5, 2.0), tuple(rng.uniform(-0.05, 0.05, 3)), random_inertia(rng, 0.02)))
    b.add_joint(mx.Joint("j0", "spherical", "ground", "b0", coordinates=["a0", "a1", "a2"]))
    b.add_joint(mx.Joint("j1", "revolute", "b0", "b1", mx.Frame((0.0, -0.25, 0.0), (0.1, 0.2, -0.1)),
                         coordinates=[mx.Coordinate("k", range=K_RANGE)], axis=(0.2, 0.3, 1.0)))
    b.add_joint(mx.Joint("j2", "revolute", "b0", "b2", mx.Frame((0.05, -0.1, 0.1), (-0.2, 0.1, 0.3)),
                         coordinates=[mx.Coordinate("d", range=D_RANGE)], axis=(1.0, 0.2, 0.1)))
    b.add_coupler(mx.Coupler("cp", "d", ["k"], mx.Polynomial([0.2, 0.5, 0.0])))
    spline = mx.SimmSpline(list(np.linspace(-1.0, 1.0, 6)), list(rng.uniform(-0.03, 0.03, 6)))
    rot = tuple(map(tuple, euler_xyz(rng.uniform(-0.5, 0.5, 3))))

    def moving(body, cx, cy, cz):
        return mx.MovingPathPoint(
            body, (mx.Multiplier(spline, 1.3), mx.Polynomial([0.02, -0.01, 0.03]),
                   mx.Product([mx.Linear(0.04, 0.01), mx.Polynomial([0.5, 1.0])])),
            (cx, cy, cz), rot, tuple(rng.uniform(-0.05, 0.05, 3)))

    def fixed(body):
        return mx.PathPoint(body, tuple(rng.uniform(-0.06, 0.06, 3)))

    mov = [fixed("ground"), moving("b0", "k", "d", None), fixed("b1")]
    c_loc = tuple(rng.uniform(-0.06, 0.06, 3))
    cond_tail = [fixed("b0"), moving("b1", "k", "k", "d"), fixed("b2")]
    origin = fixed("ground")
    cond = [origin, mx.ConditionalPathPoint("b0", c_loc, "k", K_COND)] + cond_tail
    cond_in = [origin, mx.PathPoint("b0", c_loc)] + cond_tail
    cond_out = [origin] + cond_tail
    multi = [moving("b1", "d", "k", "d"), mx.ConditionalPathPoint("b0", tuple(rng.uniform(-0.06, 0.06, 3)), "d", D_COND),
             mx.ConditionalPathPoint("b2", tuple(rng.uniform(-0.06, 0.06, 3)), "a0", A_COND), fixed("b0"), fixed("b2")]
    paths = {"mov": (mov, 0.3), "cond": (cond, 0.2), "cond_in": (cond_in, 0.2), "cond_out": (cond_out, 0.2),
             "multi": (multi, 0.25), "plain": ([fixed("b1"), fixed("b2")], 0.1)}
    for name, (path, mass) in paths.items():
        b.add_muscle(mx.Muscle(name, path, mass=mass, mass_points=6))
    return b.build()


@pytest.fixture(scope="module")
def model():
    return synthetic_model()


ACT_EDGES = np.array([K_COND[0] - 2e-5, K_COND[0] - 0.5e-5, K_COND[0], K_COND[1], K_COND[1] + 0.5e-5, K_COND[1] + 2e-5])
CLAMP_K = np.array([1.5, 1.7, 2.0])  # k and d = 0.5 k + 0.2 k² both beyond their ranges


@pytest.fixture(scope="module")
def states(model):
    """N random states (k partly beyond its range), then k at the edges of ``cond``'s range, then clamped k."""
    rng = np.random.default_rng(11)
    q = rng.uniform(-1.0, 1.0, (N, model.nq))
    q[:, 3] = rng.uniform(-1.3, 1.3, N)  # k beyond its range: the moving points clamp
    extra = np.zeros((len(ACT_EDGES) + len(CLAMP_K), model.nq))
    extra[:, 3] = np.concatenate([ACT_EDGES, CLAMP_K])
    q = np.concatenate([q, extra])
    qd = rng.normal(size=q.shape) * 2.0
    return jnp.asarray(q), jnp.asarray(qd)


def _second(f, q, qd):
    """``d²/dt² f(q + t q̇)`` at t = 0: the oracle of ``J̇ q̇``."""
    return jax.jvp(lambda y: jax.jvp(f, (y,), (qd,))[1], (q,), (qd,))[1]


def _analytic(model, q, qd):
    kin = mx.forward_kinematics(model, q, qd)
    p = path_points(model, kin)
    a, d = mass_points(model, kin, "analytic"), mass_points(model, kin, "autodiff")
    L, JL = lengths_from_points(model, p)
    Lr, JLr = path_lengths(model, kin, route="reverse")  # the large models' route (body-wrench pull-back)
    out = dict(x=p.x, jac=p.jac, bias=p.bias, mask=p.mask, kx=a.x, kjac=a.jac, kbias=a.bias, djac=d.jac, dbias=d.bias)
    return dict(out, L=L, JL=JL, Lr=Lr, JLr=JLr, active=path_activity(model, kin), qa=kin.q_all, R=kin.R, p=kin.p)


def _oracle(model, q, qd):
    def pos(y):  # path points and mass points by the closed form, positions only
        kin = mx.forward_kinematics(model, y)
        return path_points(model, kin).x, mass_point_x(model, kin)

    (jx, jk), (bx, bk) = jax.jacfwd(pos)(q), _second(pos, q, qd)
    L = lambda y: lengths_from_points(model, path_points(model, mx.forward_kinematics(model, y)), False)[0]  # noqa: E731
    return dict(jac=jx, bias=bx, kjac=jk, kbias=bk, JL=jax.jacfwd(L)(q))


@pytest.fixture(scope="module")
def results(model, states):
    q, qd = states
    vm = lambda f: jax.jit(jax.vmap(f, in_axes=(None, 0, 0)))  # noqa: E731
    ours = {k: np.asarray(v) for k, v in vm(_analytic)(model, q, qd).items()}
    ref = {k: np.asarray(v) for k, v in vm(_oracle)(model, q, qd).items()}
    return ours, ref


def test_states_cover_both_sides_of_conditions_and_clamps(model, results):
    active, qa = results[0]["active"][:N], results[0]["qa"][:N]
    m = model.muscle_names
    for mi, k in ((m.index("cond"), 1), (m.index("multi"), 1), (m.index("multi"), 2)):
        assert 0 < active[:, mi, k].sum() < N  # both sides of every conditional range
    names = model.all_coordinate_names
    k, d = qa[:, names.index("k")], qa[:, names.index("d")]
    assert np.any(np.abs(k) > 1.0) and np.any(d > D_RANGE[1]) and np.any((d > D_RANGE[0]) & (d < D_RANGE[1]))


@pytest.mark.parametrize("what", ["path points", "mass points, analytic", "mass points, autodiff"])
def test_kinematics_against_autodiff_of_positions(results, what):
    ours, ref = results
    jac, bias, rj, rb = {"path points": ("jac", "bias", "jac", "bias"),
                         "mass points, analytic": ("kjac", "kbias", "kjac", "kbias"),
                         "mass points, autodiff": ("djac", "dbias", "kjac", "kbias")}[what]
    assert rel_err(ours[jac], ref[rj]) < TOL
    assert rel_err(ours[bias], ref[rb]) < TOL
    assert np.max(np.abs(ours[bias])) > 1e-3  # the rate terms are exercised


def test_length_jacobian_routes_against_autodiff_of_lengths(results):
    """``J_Lq`` of the forward route (point Jacobians) and of the pipeline's reverse route (one vjp, body
    wrenches) against ``jacfwd`` of the lengths, over moving and conditional points; 1e-12 (same maths)."""
    ours, ref = results
    assert np.array_equal(ours["Lr"], ours["L"])
    for key in ("JL", "JLr"):
        assert rel_err(ours[key], ref["JL"]) < TOL, key
    assert np.max(np.abs(ref["JL"])) > 1e-2  # not vacuous


def test_muscle_subsets_keep_their_moving_points(model, states):
    """Only the moving points evaluate their functions (``model.moving_points``, flat indices into the
    (nm, P) point arrays); a muscle subset renumbers them for its own rows and padding. Path points,
    ``J``, ``J̇ q̇`` and ``J_Lq`` of subsets whose rows and point count differ from the full model's (checked
    against autodiff above) equal the full model's rows: the same operations on the same numbers, 1e-14."""
    from musculax.paths import muscle_subset
    q, qd = states
    m = model.muscle_names
    assert len(model.moving_points) == 5 and "moving" in model.path_flags   # one in each of 5 muscles
    full = jax.jit(jax.vmap(_analytic, in_axes=(None, 0, 0)))(model, q, qd)
    for rows in ([m.index("mov")], [m.index("cond"), m.index("multi")], [m.index("multi")]):
        sub = muscle_subset(model, rows)
        assert sub.path_mask.shape[1] < model.path_mask.shape[1] or rows[0] > 0   # renumbered
        assert len(sub.moving_points) == sum(1 for f in model.moving_points if f // model.path_mask.shape[1] in rows)
        ours = jax.jit(jax.vmap(_analytic, in_axes=(None, 0, 0)))(sub, q, qd)
        P = sub.path_mask.shape[1]
        for key in ("x", "jac", "bias", "L", "JL", "JLr", "kjac", "kbias"):
            a, b = np.asarray(ours[key]), np.asarray(full[key])[:, rows]
            if key in ("x", "jac", "bias"):
                b = b[:, :, :P]
            assert rel_err(a, b) < 1e-14, (rows, key)


def test_inactive_point_is_padding(model, results):
    ours = results[0]
    m = model.muscle_names
    c, cin, cout = m.index("cond"), m.index("cond_in"), m.index("cond_out")
    on = ours["active"][:, c, 1]
    for key in ("L", "JL", "kx", "kjac", "kbias"):
        arr = ours[key]
        ref = np.where(on.reshape((-1,) + (1,) * (arr.ndim - 2)), arr[:, cin], arr[:, cout])
        assert np.max(np.abs(arr[:, c] - ref)) < 1e-14, key
    # the run-time mask keeps active points first; inactive conditional points join the padding
    mask, active = ours["mask"], ours["active"]
    assert np.array_equal(mask.sum(-1), active.sum(-1))
    assert np.all(mask[:, :, :-1] >= mask[:, :, 1:])


def test_active_first_order_is_the_stable_argsort():
    """The counted partition that orders active points first is NumPy's stable argsort of the
    inactivity, exactly (integer permutations), for every pattern of 6 points and random wider ones."""
    from musculax.paths import _stable_partition
    every = (np.arange(64)[:, None] >> np.arange(6)[None, :]) & 1
    wide = np.random.default_rng(3).random((200, 13)) < 0.4
    for act in (every.astype(bool), wide):
        got = np.asarray(_stable_partition(jnp.asarray(act)))
        np.testing.assert_array_equal(got, np.argsort(~act, axis=1, kind="stable"))


def test_activity_rule_and_discontinuity(model, results):
    """OpenSim's rule: active while lo − 1e-5 ≤ value ≤ hi + 1e-5; the length jumps when the point switches."""
    ours = results[0]
    c = model.muscle_names.index("cond")
    rows = slice(N, N + len(ACT_EDGES))
    assert ours["active"][rows, c, 1].tolist() == [False, True, True, True, True, False]
    L = ours["L"][rows, c]
    assert abs(L[1] - L[0]) > 1e-4 and abs(L[5] - L[4]) > 1e-4  # discontinuous, as in OpenSim


def test_moving_point_clamps_to_coordinate_range(model, results):
    """Beyond its coordinates' ranges a moving point stands still in its body (OpenSim 4.6 clamps)."""
    ours = results[0]
    rows = slice(N + len(ACT_EDGES), None)
    mi, b = model.muscle_names.index("mov"), model.body_names.index("b0")
    R, p, x = ours["R"][rows, b], ours["p"][rows, b], ours["x"][rows, mi, 1]
    loc = np.einsum("nji,nj->ni", R, x - p)
    assert np.max(np.abs(loc[1:] - loc[0])) < 1e-15
    assert np.max(np.abs(ours["jac"][rows, mi, 1] - ours["jac"][rows, mi, 0])) > 1e-3  # the body still moves it


def test_builder_refuses_bad_special_points():
    def build(path):
        b = mx.ModelBuilder()
        b.add_body(mx.Body("b", 1.0, (0, -0.1, 0), (0.1, 0.1, 0.1, 0, 0, 0)))
        b.add_joint(mx.Joint("j", "revolute", "ground", "b", coordinates=["t"]))
        b.add_muscle(mx.Muscle("m", path))
        return b.build()

    g, e = mx.PathPoint("ground", (0.0, 0.1, 0.0)), mx.PathPoint("b", (0.0, -0.2, 0.0))
    with pytest.raises(mx.ModelError, match="origin or insertion cannot be conditional"):
        build([mx.ConditionalPathPoint("ground", (0.0, 0.1, 0.0), "t", (-1, 1)), e])
    with pytest.raises(mx.ModelError, match="unknown coordinate 'nope'"):
        build([g, mx.ConditionalPathPoint("b", (0.1, 0.0, 0.0), "nope", (-1, 1)), e])
    with pytest.raises(mx.ModelError, match="invalid range"):
        build([g, mx.ConditionalPathPoint("b", (0.1, 0.0, 0.0), "t", (1, -1)), e])
    with pytest.raises(mx.ModelError, match="y_location: unknown coordinate 'nope'"):
        build([g, mx.MovingPathPoint("b", (None, mx.Linear(), None), (None, "nope", None)), e])


# ------------------------------------------------------------- OpenSim 4.6
@pytest.fixture(scope="module")
def leg():
    path = str(MODELS / "leg6dof9musc.osim")
    model = mx.load_osim(path)  # loads all nine muscles, nothing left out: no warning
    rng = np.random.default_rng(5)
    names = model.coordinate_names
    lo, hi = np.asarray(model.q_lower), np.asarray(model.q_upper)
    q = rng.uniform(lo, hi, (N, model.nq))
    ih, ik = names.index("hip_flexion_r"), names.index("knee_angle_r")
    # straddle each conditional range (hip: psoas; knee: rect_fem, vas_int, med_gas), and its edges ± the slack
    q[:6, ik] = [-1.46, -1.45, -1.43, -0.79, -0.78, 0.16]
    q[6:12, ih] = [-1.60, -1.55, 0.77, 0.80, -1.5708 - 0.5e-5, 0.785398 + 2e-5]
    q[12:14, ik] = [-1.45997 - 0.5e-5, -1.45997 + 2e-5]
    q[14:16, ik] = [0.4, -2.3]  # beyond the knee's range: moving points clamp (lengths only, see below)

    def one(y):
        kin = mx.forward_kinematics(model, y)
        L, JL = path_lengths(model, kin, route="reverse")  # nq 6 > FORWARD_NQ: the pipeline's route too
        return kin.q_all, L, -JL, path_activity(model, kin)

    qa, L, r, act = map(np.asarray, jax.jit(jax.vmap(one))(jnp.asarray(q)))

    om = osim.Model(path)
    s = om.initSystem()
    cs, oms = om.getCoordinateSet(), om.getMuscles()
    Lo, ro = [], []
    for n in range(N):
        for j, c in enumerate(model.all_coordinate_names):
            cs.get(c).setValue(s, float(qa[n, j]), False)
        om.realizePosition(s)
        Lo.append([oms.get(m).getLength(s) for m in model.muscle_names])
        ro.append([[oms.get(m).computeMomentArm(s, cs.get(c)) for c in names] for m in model.muscle_names])
    return dict(model=model, L=L, r=r, act=act, Lo=np.array(Lo), ro=np.array(ro))


def test_leg6dof9musc_loads_every_muscle_and_straddles_conditions(leg):
    model, act = leg["model"], leg["act"]
    assert model.n_muscles == 9 and set(model.path_flags) == {"conditional", "moving"}
    for m, k in (("psoas_r", 2), ("rect_fem_r", 1), ("vas_int_r", 2), ("med_gas_r", 1)):
        a = act[:, model.muscle_names.index(m), k]
        assert 0 < a.sum() < len(a), m  # states on both sides of each conditional range


def test_leg6dof9musc_lengths_and_moment_arms_match_opensim(leg):
    """Lengths everywhere; moment arms within the coordinate ranges.

    Beyond the knee's range OpenSim's length uses the clamped moving-point
    location but its MomentArmSolver uses the unclamped ``getdPointdQ``, so
    its moment arm is not ``−dL/dq`` there (rect_fem_r: 0.04 m off); ours is.
    """
    inside = np.ones(N, bool)
    inside[14:16] = False
    assert np.max(np.abs(leg["L"] - leg["Lo"])) < 1e-9
    assert np.max(np.abs(leg["r"][inside] - leg["ro"][inside])) < 1e-9
    assert np.max(np.abs(leg["ro"])) > 1e-2  # not vacuous


def test_loader_moving_point_defaults(tmp_path):
    """A MovingPathPoint without a z function or z coordinate: OpenSim's Constant(0) default, evaluated at 0."""
    import re

    from musculax.io.osim import parse_osim

    text = (MODELS / "leg6dof9musc.osim").read_text()
    a = text.index('<MovingPathPoint name="rect_fem_r-P3">')
    b = text.index("</MovingPathPoint>", a)
    block = re.sub(r"(?s)<z_location>.*?</z_location>", "", text[a:b])
    block = re.sub(r"<socket_z_coordinate>.*?</socket_z_coordinate>", "", block)
    assert "<z_location>" not in block and "<socket_z_coordinate>" not in block
    path = tmp_path / "leg_defaults.osim"
    path.write_text(text[:a] + block + text[b:])
    mov = [p for p in next(m for m in parse_osim(path).muscles if m.name == "rect_fem_r").path
           if isinstance(p, mx.MovingPathPoint)][0]
    assert mov.functions[2] is None and mov.coordinates == ("knee_angle_r", "knee_angle_r", None)
    model = mx.load_osim(path)
    k = model.muscle_names.index("rect_fem_r")
    assert np.all(np.asarray(model.path_move_R[k, 2]) == np.eye(3))  # a point on the tibia itself
    assert float(model.path_location[k, 2, 2]) == 0.0 and float(model.path_move_fn.scale[model.moving_points.index(k * model.path_mask.shape[1] + 2) * 3 + 2]) == 0.0
