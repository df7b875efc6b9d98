"""The .osim loader: OpenSim's spline, error reporting, unsupported parts, muscle-mass options."""

import re
import warnings
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import opensim as osim
import pytest

import musculax as mx
from musculax.io.osim import MUSCLE_DENSITY, SPECIFIC_TENSION, parse_osim
from musculax.joints import functions as F

MODELS = Path(__file__).parents[2] / "shared" / "models"
PENDULUM = (MODELS / "double_pendulum.osim").read_text()


_CACHE = {}


def _load(path, **kw):
    # models are immutable: share loads between tests (each build compiles the path check)
    key = (str(path), repr(sorted(kw.items())))
    if key not in _CACHE:
        _CACHE[key] = _load_uncached(path, **kw)
    return _CACHE[key]


def _load_uncached(path, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", mx.io.OsimWarning)
        return mx.load_osim(path, **kw)


def _eval(f, xs):
    tab = F.build_table([(1.0, [(F._as_piecewise(f), 0)])], 1)
    out = [F.evaluate(tab, jnp.array([x]), jnp.array([1.0]), jnp.array([0.0]))[:2] for x in xs]
    return np.array([float(v[0]) for v, _ in out]), np.array([float(j[0, 0]) for _, j in out])


@pytest.mark.parametrize("n", [2, 3, 4, 5, 8, 17])
def test_simm_spline_matches_opensim(n):
    rng = np.random.default_rng(n)
    x = np.sort(rng.uniform(-2, 2, n))
    y = rng.normal(size=n)
    ref = osim.SimmSpline()
    for a, b in zip(x, y):
        ref.addPoint(float(a), float(b))
    xs = np.concatenate([np.linspace(x[0] - 1.0, x[-1] + 1.0, 101), x])  # extrapolation and knots too
    v, d = _eval(mx.SimmSpline(list(x), list(y)), xs)
    rv = np.array([ref.calcValue(osim.Vector(1, float(t))) for t in xs])
    order = osim.StdVectorInt()
    order.push_back(0)
    rd = np.array([ref.calcDerivative(order, osim.Vector(1, float(t))) for t in xs])
    assert np.max(np.abs(v - rv) / np.maximum(1.0, np.abs(rv))) < 1e-12
    assert np.max(np.abs(d - rd) / np.maximum(1.0, np.abs(rd))) < 1e-12
    if n > 3:  # not a natural spline: the end curvature is not zero
        from scipy.interpolate import CubicSpline
        nat = CubicSpline(x, y, bc_type="natural")(xs[:101])
        assert np.max(np.abs(nat - rv[:101])) > 1e-6


def _custom_pendulum(func_xml):
    """double_pendulum with pin2 replaced by a CustomJoint whose x translation is ``func_xml`` of q2."""
    start = PENDULUM.index('<PinJoint name="pin2">')
    end = PENDULUM.index("</PinJoint>", start) + len("</PinJoint>")
    pin = PENDULUM[start:end]
    ta = lambda nm, c, ax, f: f'<TransformAxis name="{nm}"><coordinates>{c}</coordinates><axis>{ax}</axis>{f}</TransformAxis>'  # noqa: E731
    zero = '<Constant name="function"><value>0</value></Constant>'
    st = ("<SpatialTransform>" + ta("rotation1", "q2", "0 0 1", '<LinearFunction name="function"><coefficients>1 0</coefficients></LinearFunction>')
          + ta("rotation2", "", "1 0 0", zero) + ta("rotation3", "", "0 1 0", zero)
          + ta("translation1", "q2", "1 0 0", func_xml) + ta("translation2", "", "0 1 0", zero)
          + ta("translation3", "", "0 0 1", zero) + "</SpatialTransform>")
    custom = pin.replace("<PinJoint", "<CustomJoint").replace("</PinJoint>", st + "</CustomJoint>")
    return PENDULUM[:start] + custom + PENDULUM[end:]


@pytest.mark.parametrize("tag", ["SimmSpline", "NaturalCubicSpline"])
def test_spline_joint_matches_opensim_inside_and_outside_knots(tmp_path, tag):
    # OpenSim 4 reads NaturalCubicSpline as a SimmSpline; so must we (end conditions and extrapolation)
    f = f'<{tag} name="function"><x>-1 -0.4 0 0.3 1</x><y>0.1 -0.05 0.02 0.08 -0.1</y></{tag}>'
    path = tmp_path / "spline.osim"
    path.write_text(_custom_pendulum(f))
    model = _load(path)
    om = osim.Model(str(path))
    s = om.initSystem()
    qs = np.array([[0.2, v] for v in (-1.5, -1.0, -0.7, 0.0, 0.5, 1.0, 1.4)])
    R, p = mx.body_transforms(model, jnp.asarray(qs))
    for n, q in enumerate(qs):
        for j, c in enumerate(model.coordinate_names):
            om.getCoordinateSet().get(c).setValue(s, float(q[j]), False)
        om.realizePosition(s)
        X = om.getBodySet().get("rod2").getTransformInGround(s)
        assert np.max(np.abs(np.array([X.p().get(i) for i in range(3)]) - np.asarray(p[n, 2]))) < 1e-12


# ------------------------------------------------------------------- errors
def _write(tmp_path, text, name="m.osim"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_malformed_xml_names_the_line(tmp_path):
    bad = PENDULUM.replace("</PinJoint>", "</PinJ>", 1)
    with pytest.raises(mx.ModelError, match=r"m\.osim:\d+:\d+: malformed XML"):
        mx.load_osim(_write(tmp_path, bad))


def test_entities_are_refused(tmp_path):
    xxe = PENDULUM.replace('<?xml version="1.0" encoding="UTF-8" ?>',
                           '<?xml version="1.0"?>\n<!DOCTYPE m [<!ENTITY e SYSTEM "file:///etc/passwd">]>')
    xxe = xxe.replace("<credits>", "<credits>&e;", 1)
    with pytest.raises(mx.ModelError, match="unsafe XML"):
        mx.load_osim(_write(tmp_path, xxe))


def test_missing_socket_frame_names_the_element(tmp_path):
    bad = PENDULUM.replace("<socket_child_frame>rod2_offset</socket_child_frame>",
                           "<socket_child_frame>nowhere_offset</socket_child_frame>")
    with pytest.raises(mx.ModelError, match=r"m\.osim:\d+: <socket_child_frame>.*PinJoint\[pin2\].*'nowhere_offset'"):
        mx.load_osim(_write(tmp_path, bad))
    bad = PENDULUM.replace("<socket_child_frame>rod2_offset</socket_child_frame>", "")
    with pytest.raises(mx.ModelError, match=r"<PinJoint name='pin2'>.*missing socket_child_frame"):
        mx.load_osim(_write(tmp_path, bad))


def test_unknown_body_and_coordinate(tmp_path):
    bad = PENDULUM.replace("<socket_parent>/bodyset/rod2</socket_parent>", "<socket_parent>/bodyset/rod9</socket_parent>")
    with pytest.raises(mx.ModelError, match="rod9"):
        mx.load_osim(_write(tmp_path, bad))
    f = '<LinearFunction name="function"><coefficients>1 0</coefficients></LinearFunction>'
    bad = _custom_pendulum(f).replace("<coordinates>q2</coordinates><axis>1 0 0</axis>",
                                      "<coordinates>q7</coordinates><axis>1 0 0</axis>")
    with pytest.raises(mx.ModelError, match=r"TransformAxis name='translation1'.*unknown coordinate 'q7'"):
        mx.load_osim(_write(tmp_path, bad))
    arm = (MODELS / "arm26.osim").read_text()
    bad = arm.replace("<socket_parent_frame>/bodyset/r_humerus</socket_parent_frame>",
                      "<socket_parent_frame>/bodyset/r_femur</socket_parent_frame>", 1)
    with pytest.raises(mx.ModelError, match=r"<PathPoint name=.*r_femur"):
        mx.load_osim(_write(tmp_path, bad))


def test_unknown_function_is_an_error(tmp_path):
    bad = _custom_pendulum('<Sine name="function"><amplitude>1</amplitude></Sine>')
    with pytest.raises(mx.ModelError, match="unsupported function type Sine"):
        mx.load_osim(_write(tmp_path, bad))


def test_unsupported_forces_and_constraints(tmp_path):
    spring = ('<SpringGeneralizedForce name="spring"><coordinate>q1</coordinate>'
              "<stiffness>10</stiffness></SpringGeneralizedForce>")
    text = PENDULUM.replace("<objects>\n\t\t\t\t<CoordinateActuator", "<objects>" + spring + "<CoordinateActuator", 1)
    assert spring in text
    path = _write(tmp_path, text)
    # a force it cannot model is left out and named in the one warning (tests/test_osim_forces.py), or refused
    with pytest.raises(mx.ModelError, match=r"spring \(SpringGeneralizedForce\): spring, not supported \(line \d+\)"):
        mx.load_osim(path, unsupported_forces="error")
    with pytest.warns(mx.io.UnsupportedForceWarning, match=r"spring \(SpringGeneralizedForce\)") as rec:
        m = mx.load_osim(path)
    assert "Torq1" not in str(rec[0].message)  # coordinate actuators load (ideal torques), not listed
    assert m.actuator_names == ("Torq1", "Torq2")
    weld = '<WeldConstraint name="w"><socket_frame1>/ground</socket_frame1><socket_frame2>/bodyset/rod2</socket_frame2></WeldConstraint>'
    text = PENDULUM.replace('<ConstraintSet name="constraintset">\n\t\t\t<objects />',
                            f'<ConstraintSet name="constraintset"><objects>{weld}</objects>')
    assert weld in text
    with pytest.raises(mx.ModelError, match="WeldConstraint"):
        mx.load_osim(_write(tmp_path, text, "w.osim"))


def test_one_warning_lists_what_is_not_applied(tmp_path):
    # arm26: every wrap is applied now (TRIlong's three included), so nothing is left to warn about
    with warnings.catch_warnings():
        warnings.simplefilter("error", mx.io.OsimWarning)
        arm = mx.load_osim(MODELS / "arm26.osim")
    k = arm.muscle_names.index("TRIlong")
    assert any(len(kd) == 3 and k in ix for kd, _, _, ix in arm.wrap_groups)
    # an unsupported wrap object (a torus) keeps the straight path and is listed, once, by muscle
    text = (MODELS / "arm26.osim").read_text()
    assert text.count("<WrapEllipsoid name=\"TRIlonghh\">") == 1
    torus = text.replace("<WrapEllipsoid name=\"TRIlonghh\">", "<WrapTorus name=\"TRIlonghh\">").replace(
        "</WrapEllipsoid>", "</WrapTorus>", 1)
    with pytest.warns(mx.io.OsimWarning) as rec:
        model = mx.load_osim(_write(tmp_path, torus, "torus.osim"), strict=False)
    assert len(rec) == 1
    assert re.search(r"wrapping not yet applied.*TRIlong: unsupported TRIlonghh \(WrapTorus\)", str(rec[0].message))
    assert "not applied" in model.summary()
    # conditional and moving path points are applied: every leg6dof9musc muscle loads, nothing to warn about
    with warnings.catch_warnings():
        warnings.simplefilter("error", mx.io.OsimWarning)
        leg = mx.load_osim(MODELS / "leg6dof9musc.osim")
    assert {"psoas_r", "rect_fem_r", "vas_int_r", "med_gas_r"} <= set(leg.muscle_names) and leg.n_muscles == 9
    assert "not applied" not in leg.summary()


def test_parsed_special_path_points_and_wraps():
    doc = parse_osim(MODELS / "leg6dof9musc.osim")
    rf = next(m for m in doc.muscles if m.name == "rect_fem_r")
    cond = [p for p in rf.path if type(p).__name__ == "ConditionalPathPoint"]
    mov = [p for p in rf.path if type(p).__name__ == "MovingPathPoint"]
    assert cond[0].coordinate == "knee_angle_r" and cond[0].range == (-2.61799, -1.45997) and cond[0].body == "femur_r"
    assert mov[0].body == "tibia_r" and mov[0].coordinates == ("knee_angle_r",) * 3
    assert isinstance(mov[0].functions[0], mx.Multiplier) and isinstance(mov[0].functions[0].function, mx.SimmSpline)
    arm = parse_osim(MODELS / "arm26.osim")
    assert {w.name: w.kind for w in arm.wrap_objects}["TRI"] == "WrapCylinder"
    tl = next(m for m in arm.muscles if m.name == "TRIlong")
    assert [w.wrap_object for w in tl.wraps] == ["TRI", "TRIlonghh", "TRIlongglen"]


# -------------------------------------------------------------- muscle mass
@pytest.fixture(scope="module")
def leg_doc():
    return parse_osim(MODELS / "leg6dof9musc.osim")


def test_fraction_zero_is_massless_exactly():
    a = _load(MODELS / "leg6dof9musc.osim")
    b = _load(MODELS / "leg6dof9musc.osim", fraction=0.0)
    for f in ("body_mass", "body_inertia", "mp_mass", "body_com"):
        assert np.array_equal(np.asarray(getattr(a, f)), np.asarray(getattr(b, f)))
    q = a.q_default
    assert np.array_equal(np.asarray(mx.mass_matrix(a, q)), np.asarray(mx.mass_matrix(b, q)))


@pytest.mark.parametrize("name,f", [("leg6dof9musc", 0.3), ("leg6dof9musc", 0.8), ("arm26", 0.5), ("Tug_of_War", 0.8)])
def test_fraction_keeps_total_mass(name, f):
    base = _load(MODELS / f"{name}.osim")
    m = _load(MODELS / f"{name}.osim", fraction=f)
    assert abs(m.total_mass() - base.total_mass()) <= 1e-12 * base.total_mass()
    assert float(jnp.sum(m.mp_mass)) > 0.1 * f * float(jnp.sum(base.body_mass))
    assert "mass split" in m.summary()
    # the mass left a body only if one of its muscles received it
    moved = np.asarray(base.body_mass) - np.asarray(m.body_mass)
    assert np.all(moved >= -1e-15) and abs(moved.sum() - float(jnp.sum(m.mp_mass))) < 1e-12


def test_fraction_split_by_volume(leg_doc):
    m = _load(MODELS / "leg6dof9musc.osim", fraction=0.5)
    # soleus (tibia_r, calcn_r) shares those bodies with other muscles in proportion to F_max * L_opt
    loaded = list(leg_doc.muscles)  # every muscle loads, conditional and moving points included
    bodies = {b.name: b.mass for b in leg_doc.bodies}
    expected = 0.0
    sol = next(mm for mm in loaded if mm.name == "soleus_r")
    for b in {p.body for p in sol.path}:
        att = [mm for mm in loaded if any(p.body == b for p in mm.path)]
        vol = np.array([mm.max_isometric_force * mm.optimal_fiber_length for mm in att])
        expected += 0.5 * bodies[b] * sol.max_isometric_force * sol.optimal_fiber_length / vol.sum()
    assert abs(float(m.muscle_mass[m.index("muscle", "soleus_r")]) - expected) < 1e-12


def test_physiological_and_explicit_masses(leg_doc):
    m = _load(MODELS / "leg6dof9musc.osim", muscle_mass="physiological", mass_points=4)
    sol = next(mm for mm in leg_doc.muscles if mm.name == "soleus_r")
    k = m.index("muscle", "soleus_r")
    expected = MUSCLE_DENSITY * sol.max_isometric_force / SPECIFIC_TENSION * sol.optimal_fiber_length
    assert abs(float(m.muscle_mass[k]) - expected) < 1e-12
    assert int(np.count_nonzero(np.asarray(m.mp_mass[k]))) == 4
    e = _load(MODELS / "leg6dof9musc.osim", muscle_mass={"soleus_r": 0.7})
    assert float(e.muscle_mass[k]) == pytest.approx(0.7, abs=1e-15) and float(jnp.sum(e.mp_mass)) == pytest.approx(0.7, abs=1e-15)
    with pytest.raises(mx.ModelError, match="nope"):
        _load(MODELS / "leg6dof9musc.osim", muscle_mass={"nope": 1.0})
    with pytest.raises(mx.ModelError, match="either"):
        _load(MODELS / "leg6dof9musc.osim", muscle_mass="physiological", fraction=0.2)
    with pytest.raises(mx.ModelError, match="fraction"):
        _load(MODELS / "leg6dof9musc.osim", fraction=1.5)


def test_rajagopal_loads():
    with warnings.catch_warnings():  # all 42 wrapped muscles and all 17 coordinate actuators applied
        warnings.simplefilter("error", mx.io.OsimWarning)
        m = mx.load_osim(MODELS / "Rajagopal2016.osim")
    assert m.n_actuators == 97 and m.muscles.n == 80 and len(m.coordinate_actuator_controls) == 17
    assert m.actuator_names[-17:][:3] == ("lumbar_ext", "lumbar_bend", "lumbar_rot")  # ForceSet order
    assert sum(len(ix) for _, _, _, ix in m.wrap_groups) == 42
    # 39 coordinates, 8 locked, 2 coupled (dependent)
    assert m.nq == 29 and m.n_muscles == 80 and "mtp_angle_r" not in m.coordinate_names  # locked
