"""Bad model descriptions are refused at build time with a ModelError naming the element."""

import math

import jax.numpy as jnp
import numpy as np
import pytest

import musculax as mx

I = (0.1, 0.1, 0.1, 0, 0, 0)


def base(**over):
    """A valid two-body model; ``over`` replaces one element."""
    bodies = over.get("bodies", [mx.Body("upper", 1.0, (0, -0.2, 0), I), mx.Body("lower", 1.0, (0, -0.2, 0), I)])
    joints = over.get("joints", [
        mx.Joint("shoulder", "revolute", "ground", "upper", coordinates=["q1"]),
        mx.Joint("elbow", "revolute", "upper", "lower", parent_frame=mx.Frame((0, -0.4, 0)), coordinates=["q2"]),
    ])
    muscles = over.get("muscles", [mx.Muscle("flexor", [("upper", (0.02, -0.1, 0)), ("lower", (0.02, -0.05, 0))], mass=0.1)])
    return mx.build_model(bodies, joints, muscles, over.get("couplers", ()))


def test_valid_base_builds():
    m = base()
    assert m.body_names == ("ground", "upper", "lower") and m.coordinate_names == ("q1", "q2")


@pytest.mark.parametrize("mass", [0.0, -1.0, math.nan, math.inf])
def test_non_positive_or_nan_mass(mass):
    with pytest.raises(mx.ModelError, match="body 'lower'.*mass"):
        base(bodies=[mx.Body("upper", 1.0, (0, 0, 0), I), mx.Body("lower", mass, (0, 0, 0), I)])


@pytest.mark.parametrize("inertia", [(0.1, -0.1, 0.1, 0, 0, 0), (0.1, 0.1, 0.1, 0.2, 0, 0), (0, 0, 0, 0, 0, 0)])
def test_inertia_not_positive_definite(inertia):
    with pytest.raises(mx.ModelError, match="body 'upper'.*positive definite"):
        base(bodies=[mx.Body("upper", 1.0, (0, 0, 0), inertia), mx.Body("lower", 1.0, (0, 0, 0), I)])


def test_nan_parameters_named():
    with pytest.raises(mx.ModelError, match="body 'upper' com"):
        base(bodies=[mx.Body("upper", 1.0, (0, math.nan, 0), I), mx.Body("lower", 1.0, (0, 0, 0), I)])
    with pytest.raises(mx.ModelError, match="joint 'elbow' parent_frame translation"):
        base(joints=[mx.Joint("shoulder", "revolute", "ground", "upper", coordinates=["q1"]),
                     mx.Joint("elbow", "revolute", "upper", "lower", parent_frame=mx.Frame((0, math.nan, 0)), coordinates=["q2"])])
    with pytest.raises(mx.ModelError, match="muscle 'flexor' point 1"):
        base(muscles=[mx.Muscle("flexor", [("upper", (0, 0, 0)), ("lower", (math.nan, 0, 0))])])
    with pytest.raises(mx.ModelError, match="muscle 'flexor'.*mass"):
        base(muscles=[mx.Muscle("flexor", [("upper", (0, 0, 0)), ("lower", (0.1, 0, 0))], mass=math.nan)])
    with pytest.raises(mx.ModelError, match="coordinate 'q2'"):
        base(joints=[mx.Joint("shoulder", "revolute", "ground", "upper", coordinates=["q1"]),
                     mx.Joint("elbow", "revolute", "upper", "lower", coordinates=[mx.Coordinate("q2", damping=math.nan)])])


def test_unknown_parent_body():
    with pytest.raises(mx.ModelError, match="joint 'elbow': parent body 'radius' does not exist"):
        base(joints=[mx.Joint("shoulder", "revolute", "ground", "upper", coordinates=["q1"]),
                     mx.Joint("elbow", "revolute", "radius", "lower", coordinates=["q2"])])


def test_cycle():
    with pytest.raises(mx.ModelError, match="cycle"):
        base(joints=[mx.Joint("a", "revolute", "lower", "upper", coordinates=["q1"]),
                     mx.Joint("b", "revolute", "upper", "lower", coordinates=["q2"])])


def test_body_without_joint_and_double_joint():
    with pytest.raises(mx.ModelError, match="body 'lower' has no joint"):
        base(joints=[mx.Joint("shoulder", "revolute", "ground", "upper", coordinates=["q1"])])
    with pytest.raises(mx.ModelError, match="already has joint"):
        base(joints=[mx.Joint("shoulder", "revolute", "ground", "upper", coordinates=["q1"]),
                     mx.Joint("elbow", "revolute", "upper", "lower", coordinates=["q2"]),
                     mx.Joint("extra", "weld", "ground", "lower")])


def test_muscle_on_unknown_body():
    with pytest.raises(mx.ModelError, match="muscle 'flexor' point 1 .*unknown body 'radius'"):
        base(muscles=[mx.Muscle("flexor", [("upper", (0, 0, 0)), ("radius", (0, 0, 0))])])


def test_joint_errors():
    with pytest.raises(mx.ModelError, match="unknown joint kind 'hinge2'"):
        base(joints=[mx.Joint("shoulder", "hinge2", "ground", "upper", coordinates=["q1"]),
                     mx.Joint("elbow", "revolute", "upper", "lower", coordinates=["q2"])])
    with pytest.raises(mx.ModelError, match="joint 'shoulder': a universal joint has 2 coordinates"):
        base(joints=[mx.Joint("shoulder", "universal", "ground", "upper", coordinates=["q1"]),
                     mx.Joint("elbow", "revolute", "upper", "lower", coordinates=["q2"])])
    with pytest.raises(mx.ModelError, match="defined by more than one joint"):
        base(joints=[mx.Joint("shoulder", "revolute", "ground", "upper", coordinates=["q1"]),
                     mx.Joint("elbow", "revolute", "upper", "lower", coordinates=["q1"])])
    bad = mx.Joint("elbow", "custom", "upper", "lower", coordinates=["q2"],
                   rotations=[mx.TransformAxis((1, 0, 0), None, ("q2",)), mx.TransformAxis((1, 0, 0)), mx.TransformAxis((0, 0, 1))],
                   translations=[mx.TransformAxis((1, 0, 0)), mx.TransformAxis((0, 1, 0)), mx.TransformAxis((0, 0, 1))])
    with pytest.raises(mx.ModelError, match="joint 'elbow': rotation axes are not independent"):
        base(joints=[mx.Joint("shoulder", "revolute", "ground", "upper", coordinates=["q1"]), bad])
    spline = mx.Joint("elbow", "custom", "upper", "lower", coordinates=["q2"],
                      rotations=[mx.TransformAxis((0, 0, 1), mx.CubicSpline([0, 1, 0.5], [0, 1, 2]), ("q2",)),
                                 mx.TransformAxis((1, 0, 0)), mx.TransformAxis((0, 1, 0))],
                      translations=[mx.TransformAxis((1, 0, 0)), mx.TransformAxis((0, 1, 0)), mx.TransformAxis((0, 0, 1))])
    with pytest.raises(mx.ModelError, match="joint 'elbow' rotation1: spline knots must be strictly increasing"):
        base(joints=[mx.Joint("shoulder", "revolute", "ground", "upper", coordinates=["q1"]), spline])


def test_coupler_errors():
    with pytest.raises(mx.ModelError, match="coupler 'k': unknown coordinate 'q9'"):
        base(couplers=[mx.Coupler("k", "q2", ["q9"], mx.Linear(1.0))])
    with pytest.raises(mx.ModelError, match="depends on itself"):
        base(couplers=[mx.Coupler("k", "q2", ["q2"], mx.Linear(1.0))])


def test_default_outside_range_and_zero_length_path():
    with pytest.raises(mx.ModelError, match="coordinate 'q1': default 2.0 outside range"):
        base(joints=[mx.Joint("shoulder", "revolute", "ground", "upper", coordinates=[mx.Coordinate("q1", 2.0, (0, 1))]),
                     mx.Joint("elbow", "revolute", "upper", "lower", coordinates=["q2"])])
    with pytest.raises(mx.ModelError, match="muscle 'flexor'.*coincide"):
        base(muscles=[mx.Muscle("flexor", [("upper", (0, -0.4, 0)), ("lower", (0, 0, 0))])])


def test_mass_point_options():
    with pytest.raises(mx.ModelError, match="muscle 'flexor': mass_points"):
        base(muscles=[mx.Muscle("flexor", [("upper", (0, 0, 0)), ("lower", (0.1, 0, 0))], mass_points=0)])
    with pytest.raises(mx.ModelError, match="fractions must lie in"):
        base(muscles=[mx.Muscle("flexor", [("upper", (0, 0, 0)), ("lower", (0.1, 0, 0))], mass_points=2, alphas=[0.0, 0.5])])
    with pytest.raises(mx.ModelError, match="duplicate body name"):
        base(bodies=[mx.Body("upper", 1.0, (0, 0, 0), I), mx.Body("upper", 1.0, (0, 0, 0), I)])
    # per-muscle K: padded points carry no mass
    m = base(muscles=[mx.Muscle("a", [("upper", (0, 0, 0)), ("lower", (0.1, 0, 0))], mass=0.2, mass_points=3),
                      mx.Muscle("b", [("ground", (0.05, 0, 0)), ("lower", (0.1, 0, 0))], mass=0.3, mass_points=5)])
    assert m.mp_mass.shape == (2, 5)
    np.testing.assert_allclose(m.muscle_mass, [0.2, 0.3], rtol=1e-15)
    assert float(m.mp_mass[0, 3]) == 0.0 and float(m.mp_mass[0, 4]) == 0.0
    x = mx.mass_point_positions(m, jnp.zeros(2))
    assert x.shape == (2, 5, 3) and np.all(np.isfinite(np.asarray(x)))


def test_model_is_immutable_and_names_stable():
    m = base()
    with pytest.raises(Exception):
        m.body_mass = None
    assert m.muscle_names == ("flexor",)
    assert m.index("coordinate", "q2") == 1
    with pytest.raises(KeyError, match="unknown muscle"):
        m.index("muscle", "nope")
