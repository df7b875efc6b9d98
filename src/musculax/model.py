"""Model description, validation and the static :class:`Model` pytree.

A model is described with plain dataclasses (:class:`Body`, :class:`Joint`,
:class:`Coordinate`, :class:`Coupler`, :class:`Muscle`), gathered by a
:class:`ModelBuilder`, validated once and compiled into an immutable
:class:`Model`: a JAX pytree of padded arrays plus static names and tree
structure. Every algorithm is a pure function of ``(model, q, …)``.

Units: SI throughout (kg, m, s, rad, N). Inertias are about the centre of
mass in body axes.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Mapping, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from . import joints as _joints
from .actuators import CoordinateActuator, build_actuators
from .errors import ModelError
from .joints import functions as _fn
from .paths import muscle_lengths_and_segments, path_activity_at
from .wrapping.geometry import QUADRANTS
from .wrapping.options import wrap_groups as _wrap_groups
from .wrapping.options import MAX_WRAPS, OUT_OF_RANGE_POLICIES, WRAP_FORCES, WRAP_KINDS, WRAP_METHODS, WRAP_MODES  # noqa: F401

GROUND = "ground"


# --------------------------------------------------------------- descriptions
@dataclasses.dataclass(frozen=True)
class Frame:
    """A frame fixed on a body: ``translation`` (m) and ``rotation``, body-fixed
    X-Y-Z Euler angles (rad), OpenSim's convention for offset frames."""

    translation: Sequence[float] = (0.0, 0.0, 0.0)
    rotation: Sequence[float] = (0.0, 0.0, 0.0)


@dataclasses.dataclass(frozen=True)
class Body:
    """A rigid body. ``inertia``: (Ixx, Iyy, Izz, Ixy, Ixz, Iyz) or a 3×3 matrix, kg·m², about the COM."""

    name: str
    mass: float
    com: Sequence[float] = (0.0, 0.0, 0.0)
    inertia: Sequence = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


@dataclasses.dataclass(frozen=True)
class Coordinate:
    """A generalized coordinate.

    ``range`` (lower, upper) in rad or m; ``locked`` coordinates are held at
    ``default`` and removed from the state; ``damping`` (N·m·s/rad or N·s/m)
    and ``stiffness`` (N·m/rad or N/m) act about ``rest`` (default: ``default``).
    """

    name: str
    default: float = 0.0
    range: Sequence[float] = (-math.inf, math.inf)
    locked: bool = False
    clamped: bool = False
    damping: float = 0.0
    stiffness: float = 0.0
    rest: float | None = None


@dataclasses.dataclass(frozen=True)
class Joint:
    """A joint connecting ``child`` to ``parent``.

    ``kind``: weld, revolute (pin), prismatic (slider), universal, spherical
    (ball, gimbal: body-fixed X-Y-Z angles), planar (rz, tx, ty), free (rx, ry,
    rz, tx, ty, tz) or custom. ``coordinates``: names or :class:`Coordinate`
    objects, in the kind's order. ``axis``: rotation axis of a revolute joint
    (default z) or sliding axis of a prismatic one (default x), in the parent
    frame. Custom joints give ``rotations`` and ``translations``: three
    :class:`~musculax.joints.TransformAxis` each.
    """

    name: str
    kind: str
    parent: str
    child: str
    parent_frame: Frame = Frame()
    child_frame: Frame = Frame()
    coordinates: Sequence = ()
    axis: Sequence[float] | None = None
    rotations: Sequence = ()
    translations: Sequence = ()


@dataclasses.dataclass(frozen=True)
class Coupler:
    """A dependent coordinate ``dependent = function(independent…)``, eliminated from the state."""

    name: str
    dependent: str
    independent: Sequence[str]
    function: object


@dataclasses.dataclass(frozen=True)
class PathPoint:
    """A point of a muscle path fixed on ``body`` at ``location`` (m, body coordinates)."""

    body: str
    location: Sequence[float]


@dataclasses.dataclass(frozen=True)
class ConditionalPathPoint:
    """A path point on ``body`` at ``location`` (m) that is part of the path only while
    ``range[0] − 1e-5 ≤ coordinate ≤ range[1] + 1e-5`` (OpenSim's ConditionalPathPoint,
    bounds inclusive with OpenSim's slack of 1e-5 rad or m, unclamped coordinate value).

    ``coordinate`` is any model coordinate (independent, dependent or locked). An
    inactive point is left out of the path: the path length, its Jacobian and (for
    inertial muscles) the mass points and the mass matrix jump when it switches,
    as in OpenSim. Origins and insertions cannot be conditional.
    """

    body: str
    location: Sequence[float]
    coordinate: str
    range: Sequence[float]


@dataclasses.dataclass(frozen=True)
class MovingPathPoint:
    """A path point whose location on ``body`` moves with coordinates (OpenSim's MovingPathPoint).

    In the point's frame F the location is ``(fx(cx), fy(cy), fz(cz))`` m with
    ``functions = (fx, fy, fz)`` (function specs of :mod:`musculax.joints.functions`;
    ``None`` is the constant 0, OpenSim's default) and ``coordinates = (cx, cy, cz)``
    (any model coordinate, dependent ones included; ``None``: the function is
    evaluated at 0). As in OpenSim 4.6 each coordinate is clamped to its range
    before the function is evaluated (so the point stops moving outside it). On
    ``body`` the location is ``frame_translation + frame_rotation @ (fx, fy, fz)``
    (identity for a point defined on the body itself).
    """

    body: str
    functions: Sequence[object]
    coordinates: Sequence[str | None]
    frame_rotation: Sequence = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
    frame_translation: Sequence[float] = (0.0, 0.0, 0.0)


@dataclasses.dataclass(frozen=True)
class WrapSurface:
    """A wrapping surface fixed on ``body`` (METHOD §5.3): ``kind`` "cylinder" (axis =
    z of its frame, ``radius`` m, OpenSim's finite ``length`` m or ``None`` for
    infinite), "sphere" (``radius`` m, centred at its frame origin) or "ellipsoid"
    (semi-axes ``dimensions`` (3,) m along its frame's axes). The frame is
    ``translation`` (m) and body-fixed X-Y-Z ``rotation`` (rad, OpenSim's
    ``xyz_body_rotation``) in the body frame; ``quadrant`` is OpenSim's side option
    ("all", "+x", "-y", …)."""

    kind: str
    body: str
    radius: float | None = None
    translation: Sequence[float] = (0.0, 0.0, 0.0)
    rotation: Sequence[float] = (0.0, 0.0, 0.0)
    quadrant: str = "all"
    length: float | None = None
    name: str = ""
    dimensions: Sequence[float] | None = None


@dataclasses.dataclass(frozen=True)
class MuscleWrap:
    """A muscle's use of a :class:`WrapSurface` over the path-point range ``range``
    (OpenSim's PathWrap: 1-based first and last point, a value < 1 means the
    origin / the insertion). The wrap is applied to one segment between two
    consecutive points of the range (active path points and the tangent points of
    the muscle's other wraps), chosen as OpenSim does (the first one whose straight
    line cuts the surface, else the smallest length change); several wraps are
    iterated as OpenSim iterates them (see :mod:`musculax.paths.wrapped`)."""

    surface: WrapSurface
    range: Sequence[int] = (-1, -1)


@dataclasses.dataclass(frozen=True)
class Muscle:
    """A musculotendon.

    ``path``: origin, any number of path points, insertion, each a
    :class:`PathPoint` or ``(body, (x, y, z))`` on any body; interior points
    may also be a :class:`ConditionalPathPoint`, and any point a
    :class:`MovingPathPoint`. Straight-line
    (Type I) muscles have two points; with path points (Type II, METHOD
    §5.2) the material slides through them. ``wraps``: :class:`MuscleWrap` s (or
    bare :class:`WrapSurface` s, meaning the whole path), applied in order as
    OpenSim's PathWrapSet is, make it a Type III muscle (METHOD §5.3, exact mode). ``mass`` (kg, 0 for a
    massless muscle) is spread over ``mass_points`` point masses at material
    fractions ``alphas`` (default midpoint rule ``(k + ½)/K``, METHOD §4) with
    weights ``weights`` (default equal). Hill-model parameters
    (``max_isometric_force`` N, ``optimal_fiber_length`` m,
    ``tendon_slack_length`` m, ``pennation_angle`` rad) are stored for the
    muscle models; ``params`` keeps anything else. ``inertial``: whether the
    mass points enter the dynamics (default: ``mass > 0``). Massless muscles
    cost nothing in the mass matrix and bias; declare ``inertial=True`` to keep
    a muscle of mass 0 in the inertial group, e.g. to differentiate with
    respect to its mass at 0.
    """

    name: str
    path: Sequence
    mass: float = 0.0
    mass_points: int = 10
    alphas: Sequence[float] | None = None
    weights: Sequence[float] | None = None
    max_isometric_force: float = 1000.0
    optimal_fiber_length: float = 0.1
    tendon_slack_length: float = 0.1
    pennation_angle: float = 0.0
    params: Mapping = dataclasses.field(default_factory=dict)
    wraps: Sequence = ()
    inertial: bool | None = None




# ----------------------------------------------------------------- the model
def _static(**kw):
    return dataclasses.field(metadata={"static": True}, **kw)


@dataclasses.dataclass(frozen=True)
class Model:
    """Static, immutable model: a JAX pytree (arrays are leaves, names and tree structure are static).

    Shapes: nb bodies including ground (index 0), nq independent coordinates,
    nf all coordinates (independent, dependent and locked), nm muscles, P path
    points per muscle (padded), K mass points per muscle (padded).
    """

    # bodies (nb,)
    body_mass: jax.Array
    body_com: jax.Array  # (nb, 3)
    body_inertia: jax.Array  # (nb, 3, 3) about the COM
    parent: jax.Array  # (nb,) int, parent of ground is 0
    # joints, indexed by child body (ground row is the identity weld)
    parent_frame_R: jax.Array  # (nb, 3, 3)
    parent_frame_p: jax.Array  # (nb, 3)
    child_frame_R: jax.Array
    child_frame_p: jax.Array
    rot_axes: jax.Array  # (nb, 3, 3), rows
    trans_axes: jax.Array  # (nb, 3, 3), rows
    coordinate_map: _fn.FunctionTable  # q (nq,) -> all coordinates (nf,)
    spatial_map: _fn.FunctionTable  # all coordinates -> θ (nb*6,)
    # coordinates (nq,)
    q_default: jax.Array
    q_lower: jax.Array
    q_upper: jax.Array
    damping: jax.Array
    stiffness: jax.Array
    q_rest: jax.Array
    gravity: jax.Array  # (3,)
    # muscles
    path_body: jax.Array  # (nm, P) int
    path_location: jax.Array  # (nm, P, 3)
    path_mask: jax.Array  # (nm, P) bool, static padding (see paths.path_activity for the run-time mask)
    # conditional points (nm, P): active while lower − 1e-5 ≤ q_all[cond_coord] ≤ upper + 1e-5;
    # every other point has bounds (−inf, inf)
    path_cond_coord: jax.Array  # (nm, P) int, index into all coordinates
    path_cond_lower: jax.Array  # (nm, P)
    path_cond_upper: jax.Array  # (nm, P)
    # moving points: body location = path_location + path_move_R @ f(clamp(q_all[path_move_coord]))
    # with f one univariate function per component; fixed points have path_move_R = 0
    path_move_R: jax.Array  # (nm, P, 3, 3)
    path_move_coord: jax.Array  # (nm, P, 3) int, index into all coordinates
    path_move_lower: jax.Array  # (nm, P, 3) clamp range of that coordinate
    path_move_upper: jax.Array  # (nm, P, 3)
    path_move_fn: _fn.FunctionTable  # 3 univariate functions (x, y, z) per entry of ``moving_points``, in its order
    mp_alpha: jax.Array  # (nm, K) material fractions
    mp_mass: jax.Array  # (nm, K) kg, 0 for padding and massless muscles
    max_isometric_force: jax.Array  # (nm,)
    optimal_fiber_length: jax.Array
    tendon_slack_length: jax.Array
    pennation_angle: jax.Array
    # wrapping surfaces (Type III; W slots per muscle, the muscle's PathWraps in order; unused
    # slots and unwrapped rows are inert padding): body, the surface frame's origin and its
    # unit-axis tips in body coordinates (4 body-fixed points, so the surface pose is carried by
    # ordinary point kinematics), size (cylinder: radius, length (inf: infinite), 0; sphere:
    # radius, 0, 0; ellipsoid: semi-axes), which path points (model order) lie in the PathWrap
    # range, and the surface's identity within the muscle (OpenSim skips a segment between two
    # tangent points of the same wrap object)
    wrap_body: jax.Array  # (nm, W) int
    wrap_frame: jax.Array  # (nm, W, 4, 3) m
    wrap_dims: jax.Array  # (nm, W, 3) m
    wrap_range: jax.Array  # (nm, W, P) bool
    wrap_surface_id: jax.Array  # (nm, W) int
    # (nm, W, 2) int (axis, sign) of each slot's quadrant (QUADRANTS; sign 0: "all"). Cylinders and
    # ellipsoids read it traced, so muscles differing only by quadrant share one group (one program)
    wrap_quadrant: jax.Array
    # learned mode: {surface kind: WrapNet} (pytrees; empty unless some muscle is learned)
    wrap_nets: dict
    # actuators (musculax.actuators): the Hill-type muscles of the muscles with a force model
    # (a muscles.MuscleSet over ``actuated_muscles``, None when there are none) and the coordinate
    # actuators (a CoordinateActuators record, None when there are none)
    muscles: object
    coordinate_actuators: object
    # static structure
    body_names: tuple = _static()
    coordinate_names: tuple = _static()
    all_coordinate_names: tuple = _static()
    joint_names: tuple = _static()
    muscle_names: tuple = _static()
    levels: tuple = _static()  # body indices per tree depth (depth ≥ 1)
    parent_tuple: tuple = _static()  # parent body index per body (static copy of ``parent``)
    info: tuple = _static(default=())  # free-form (key, value) pairs for summary()
    # which special path points occur ("conditional", "moving"): the path code skips what is absent
    path_flags: tuple = _static(default=())
    # the moving points, as flat indices m·P + k into the (nm, P) point arrays (ascending): only these
    # evaluate their functions and add to the points' Jacobians and J̇ q̇
    moving_points: tuple = _static(default=())
    # Type II mass points: "analytic" (supplement eqs. 1–21) or "autodiff" of the closed form (METHOD §5.2)
    mass_point_method: str = _static(default="analytic")
    # Type III: ((kinds, quadrants, mode, muscle indices), …) one group per static surface variant
    # (a quadrant None: traced from wrap_quadrant)
    # (tuples with one entry per wrap slot used) and mode (WRAP_MODES); the cylinder construction, "geodesic" (true shortest path) or "opensim"
    # (OpenSim 4.6's); the learned mode's out-of-range policy (OUT_OF_RANGE_POLICIES)
    wrap_groups: tuple = _static(default=())
    wrap_method: str = _static(default="geodesic")
    # how a wrapped muscle's tension acts (WRAP_FORCES): "virtual_work" (τ = −J_Lqᵀ T, J_Lq = ∂L/∂q) or
    # "opensim" (OpenSim's force lines; J_Lq then is OpenSim's −r, also used for L̇)
    wrap_forces: str = _static(default="virtual_work")
    wrap_out_of_range: str = _static(default="warn")
    # studies only (docs/EXPERIMENTS.md): learned-mode J̇ q̇ terms to leave out, "eq24" (base rate from
    # a body-fixed point's velocity, supplement eq. 24) and/or "curvature" (the network's d/dt ∂N/∂x)
    wrap_ablation: tuple = _static(default=())
    # static cap on an ellipsoid's polyline arc segments (OpenSim's ⌊chord / 1 mm⌋): the chord between
    # tangent points is at most the largest diameter, so 2·max(semi-axes)/1 mm bounds it exactly
    wrap_arc_segments: int = _static(default=1)
    # the static partition of the muscles (no cost for what is absent): per muscle its path kind
    # ("straight": two points, METHOD §5.1; "polyline": path points, §5.2; "wrapped": §5.3), its
    # number of path points and its special points ("conditional", "moving"); ``inertial`` the
    # muscles whose mass points enter the dynamics (sorted indices). A muscle outside it carries no
    # mass points through the dynamics: its ``mp_mass`` is not read there (see with_muscle_mass).
    muscle_kinds: tuple = _static(default=())
    muscle_points: tuple = _static(default=())
    muscle_point_flags: tuple = _static(default=())
    inertial: tuple = _static(default=())
    # the coordinate map is not the identity (couplers or locked coordinates)
    coupled: bool = _static(default=True)
    # actuators in control order (OpenSim's ForceSet order), the model muscle index of each
    # muscle-set entry, and each muscle's / coordinate actuator's slot in the controls vector
    actuator_names: tuple = _static(default=())
    actuated_muscles: tuple = _static(default=())
    muscle_controls: tuple = _static(default=())
    coordinate_actuator_controls: tuple = _static(default=())

    # ------------------------------------------------------------- sizes
    @property
    def nq(self) -> int:
        return len(self.coordinate_names)

    @property
    def nb(self) -> int:
        return len(self.body_names)

    @property
    def n_muscles(self) -> int:
        return len(self.muscle_names)

    @property
    def n_actuators(self) -> int:
        """Length of the controls vector (muscles with a force model and coordinate actuators)."""
        return len(self.actuator_names)

    @property
    def muscle_mass(self):
        """Total mass of each muscle (nm,), kg."""
        return jnp.sum(self.mp_mass, -1)

    def total_mass(self) -> float:
        return float(jnp.sum(self.body_mass) + jnp.sum(self.mp_mass))

    def with_muscle_mass(self, mass, inertial=None) -> "Model":
        """A copy whose muscles have total masses ``mass`` (nm,) kg, same point fractions and weights.

        ``inertial``: the muscles whose mass points enter the dynamics, a sequence of names or
        indices, or ``None``: those with ``mass > 0`` when ``mass`` is a concrete value, and every
        muscle when it is traced (under ``jax.grad``/``jit``), so derivatives with respect to
        the masses are exact at every value, 0 included.
        """
        try:
            concrete = np.broadcast_to(np.asarray(mass, float), (self.n_muscles,))
        except (TypeError, jax.errors.TracerArrayConversionError, jax.errors.ConcretizationTypeError):
            concrete = None
        mass = jnp.broadcast_to(jnp.asarray(mass, self.mp_mass.dtype), (self.n_muscles,))
        tot = jnp.sum(self.mp_mass, -1, keepdims=True)
        nk = jnp.sum(self.mp_alpha > 0, -1, keepdims=True)
        w = jnp.where(tot > 0, self.mp_mass / jnp.where(tot > 0, tot, 1.0), (self.mp_alpha > 0) / nk)
        if inertial is None:
            rows = range(self.n_muscles) if concrete is None else np.flatnonzero(concrete > 0)
        else:
            rows = [self.index("muscle", r) if isinstance(r, str) else int(r) for r in inertial]
        return dataclasses.replace(self, mp_mass=w * mass[:, None], inertial=tuple(sorted(set(int(i) for i in rows))))

    def with_inertial(self, muscles=None) -> "Model":
        """A copy whose inertial group is ``muscles`` (names or indices; ``None``: all muscles).

        Masses are unchanged; a muscle in the group with zero mass adds nothing to the dynamics
        but keeps its mass-point terms (and their derivatives with respect to ``mp_mass``).
        """
        rows = range(self.n_muscles) if muscles is None else [
            self.index("muscle", r) if isinstance(r, str) else int(r) for r in muscles]
        return dataclasses.replace(self, inertial=tuple(sorted(set(int(i) for i in rows))))

    def astype(self, dtype) -> "Model":
        """A copy with every floating-point array cast to ``dtype`` (e.g. ``jnp.float32`` for throughput)."""
        def cast(x):
            return x.astype(dtype) if jnp.issubdtype(jnp.asarray(x).dtype, jnp.floating) else x

        return jax.tree_util.tree_map(cast, self)

    def index(self, kind: str, name: str) -> int:
        names = {"body": self.body_names, "coordinate": self.coordinate_names, "muscle": self.muscle_names}[kind]
        try:
            return names.index(name)
        except ValueError:
            raise KeyError(f"unknown {kind} {name!r}; known: {', '.join(names)}") from None

    def summary(self) -> str:
        lines = [
            f"bodies      {self.nb - 1} (+ground), total body mass {float(jnp.sum(self.body_mass)):.4f} kg",
            f"coordinates {self.nq}: {', '.join(self.coordinate_names)}",
            f"muscles     {self.n_muscles}, total muscle mass {float(jnp.sum(self.mp_mass)):.4f} kg",
            f"total mass  {self.total_mass():.6f} kg",
        ]
        for k, v in self.info:
            lines.append(f"{k:<11} {v}")
        return "\n".join(lines)


_meta = [f.name for f in dataclasses.fields(Model) if f.metadata.get("static")]
_data = [f.name for f in dataclasses.fields(Model) if not f.metadata.get("static")]
jax.tree_util.register_dataclass(Model, data_fields=_data, meta_fields=_meta)


# ---------------------------------------------------------------- building
def euler_xyz(angles) -> np.ndarray:
    """Rotation matrix of body-fixed X-Y-Z Euler angles (rad)."""
    out = np.eye(3)
    for k, ang in enumerate(np.asarray(angles, float)):
        c, s = np.cos(ang), np.sin(ang)
        i, j = [(1, 2), (2, 0), (0, 1)][k]
        r = np.eye(3)
        r[i, i] = r[j, j] = c
        r[i, j], r[j, i] = -s, s
        out = out @ r
    return out


def _vec(x, n, where):
    try:
        a = np.asarray(x, float).reshape(n)
    except (ValueError, TypeError):
        raise ModelError(f"{where}: expected {n} numbers, got {x!r}") from None
    if not np.all(np.isfinite(a)):
        raise ModelError(f"{where}: non-finite value {a.tolist()}")
    return a


def _inertia_matrix(inertia, where, allow_degenerate=False):
    a = np.asarray(inertia, float)
    if a.shape == (6,):
        xx, yy, zz, xy, xz, yz = a
        a = np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])
    elif a.shape != (3, 3):
        raise ModelError(f"{where}: inertia must be 6 numbers (Ixx Iyy Izz Ixy Ixz Iyz) or 3x3")
    if not np.all(np.isfinite(a)):
        raise ModelError(f"{where}: non-finite inertia")
    if not np.allclose(a, a.T, rtol=0, atol=1e-12 * max(1.0, np.abs(a).max())):
        raise ModelError(f"{where}: inertia matrix is not symmetric")
    ev = np.linalg.eigvalsh(a)
    if allow_degenerate:  # point masses and massless frames: positive semi-definite suffices
        if ev.min() < -1e-12 * max(1.0, np.abs(a).max()):
            raise ModelError(f"{where}: inertia is not positive semi-definite (principal moments {ev.tolist()})")
    elif ev.min() <= 0:
        raise ModelError(f"{where}: inertia is not positive definite (principal moments {ev.tolist()})")
    return a


class ModelBuilder:
    """Collects a model description and builds a validated :class:`Model`.

    >>> b = ModelBuilder(gravity=(0, -9.81, 0))
    >>> b.add_body(Body("link", 1.0, (0, -0.5, 0), (0.1, 0.01, 0.1, 0, 0, 0)))
    >>> b.add_joint(Joint("hinge", "revolute", "ground", "link", coordinates=["theta"]))
    >>> model = b.build()
    """

    def __init__(self, gravity=(0.0, -9.81, 0.0), name: str = "model", allow_degenerate_bodies: bool = False,
                 wrap_method: str = "geodesic", wrap_forces: str = "virtual_work"):
        # allow_degenerate_bodies: for loaders of external models only (OpenSim files contain
        # massless welded bodies and point masses with zero inertia); user models stay strict.
        self.allow_degenerate_bodies = allow_degenerate_bodies
        self.wrap_method = wrap_method
        self.wrap_forces = wrap_forces
        self.name = name
        self.gravity = gravity
        self.bodies: list[Body] = []
        self.joints: list[Joint] = []
        self.couplers: list[Coupler] = []
        self.muscles: list[Muscle] = []
        self.coordinate_actuators: list[CoordinateActuator] = []
        self.actuator_order: list[str] | None = None
        self.info: list = []

    def add_body(self, body: Body) -> "ModelBuilder":
        self.bodies.append(body)
        return self

    def add_joint(self, joint: Joint) -> "ModelBuilder":
        self.joints.append(joint)
        return self

    def add_coupler(self, coupler: Coupler) -> "ModelBuilder":
        self.couplers.append(coupler)
        return self

    def add_muscle(self, muscle: Muscle) -> "ModelBuilder":
        self.muscles.append(muscle)
        return self

    def add_coordinate_actuator(self, actuator: CoordinateActuator) -> "ModelBuilder":
        self.coordinate_actuators.append(actuator)
        return self

    def build(self) -> Model:
        return build_model(self.bodies, self.joints, self.muscles, self.couplers, self.gravity, self.info, self.name,
                           allow_degenerate_bodies=self.allow_degenerate_bodies, wrap_method=self.wrap_method,
                           wrap_forces=self.wrap_forces,
                           coordinate_actuators=self.coordinate_actuators, actuator_order=self.actuator_order)


def _bodies(bodies, allow_degenerate=False):
    names = [GROUND]
    mass, com, inertia = [0.0], [np.zeros(3)], [np.zeros((3, 3))]
    for b in bodies:
        where = f"body {b.name!r}"
        if not isinstance(b.name, str) or not b.name:
            raise ModelError(f"body name must be a non-empty string, got {b.name!r}")
        if b.name in names:
            raise ModelError(f"{where}: duplicate body name" + (" (ground is reserved)" if b.name == GROUND else ""))
        m = float(b.mass)
        if not np.isfinite(m) or m < 0 or (m == 0 and not allow_degenerate):
            raise ModelError(f"{where}: mass must be positive and finite, got {b.mass!r}")
        names.append(b.name)
        mass.append(m)
        com.append(_vec(b.com, 3, f"{where} com"))
        inertia.append(_inertia_matrix(b.inertia, where, allow_degenerate))
    return names, np.array(mass), np.array(com), np.array(inertia)


def _joint_axes(j: Joint, coords: list[Coordinate], where):
    kind = _joints.canonical_kind(j.kind)
    if kind not in _joints.JOINT_DOFS:
        raise ModelError(f"{where}: unknown joint kind {j.kind!r} (known: {', '.join(_joints.JOINT_DOFS)})")
    names = [c.name for c in coords]
    if kind == "custom":
        if len(j.rotations) != 3 or len(j.translations) != 3:
            raise ModelError(f"{where}: a custom joint needs 3 rotations and 3 translations")
        rot, tra = list(j.rotations), list(j.translations)
    else:
        n = _joints.JOINT_DOFS[kind]
        if len(names) != n:
            raise ModelError(f"{where}: a {kind} joint has {n} coordinates, got {len(names)}")
        if j.rotations or j.translations:
            raise ModelError(f"{where}: only custom joints take rotations/translations")
        rot, tra = _joints.standard_axes(kind, names, j.axis)
    axes = []
    for k, ta in enumerate(rot + tra):
        label = f"{where} {'rotation' if k < 3 else 'translation'}{k % 3 + 1}"
        a = _vec(ta.axis if ta.axis is not None else (np.eye(3)[k % 3]), 3, f"{label} axis")
        nrm = np.linalg.norm(a)
        if nrm < 1e-12:
            raise ModelError(f"{label}: zero axis")
        axes.append(a / nrm)
    rot_axes, tra_axes = np.array(axes[:3]), np.array(axes[3:])
    for label, ax in (("rotation", rot_axes), ("translation", tra_axes)):
        if kind == "custom" and abs(np.linalg.det(ax)) < 1e-9:
            raise ModelError(f"{where}: {label} axes are not independent")
    return rot + tra, rot_axes, tra_axes


def build_model(bodies, joints, muscles=(), couplers=(), gravity=(0.0, -9.81, 0.0), info=(), name="model",
                allow_degenerate_bodies=False, wrap_method="geodesic", coordinate_actuators=(),
                actuator_order=None, wrap_forces="virtual_work") -> Model:
    """Validate a description and compile it into a :class:`Model` (raises :class:`ModelError`).

    ``wrap_method``: cylinder construction of wrapped muscles ("geodesic" or "opensim").
    ``wrap_forces``: how a wrapped muscle's tension acts, "virtual_work" (τ = −(∂L/∂q)ᵀ T) or "opensim"
    (along the straight pieces of the path, tangent points fixed on the wrap body, as OpenSim applies it:
    its moment arms and lengthening speed; :data:`~musculax.wrapping.options.WRAP_FORCES`).
    ``coordinate_actuators``: :class:`~musculax.actuators.CoordinateActuator` s;
    ``actuator_order``: actuator names in control order (default: muscles with a force model,
    then coordinate actuators; see :mod:`musculax.actuators`).

    ``allow_degenerate_bodies`` accepts zero mass and positive semi-definite
    inertia (model loaders only; the caller must ensure the mass matrix stays
    positive definite)."""
    body_names, mass, com, inertia = _bodies(bodies, allow_degenerate_bodies)
    nb = len(body_names)
    bidx = {n: i for i, n in enumerate(body_names)}

    # ---- joints and tree
    parent = np.zeros(nb, np.int32)
    joint_of = [None] * nb
    for j in joints:
        where = f"joint {j.name!r}"
        for role, b in (("parent", j.parent), ("child", j.child)):
            if b not in bidx:
                raise ModelError(f"{where}: {role} body {b!r} does not exist")
        c = bidx[j.child]
        if c == 0:
            raise ModelError(f"{where}: ground cannot be a child")
        if joint_of[c] is not None:
            raise ModelError(f"{where}: body {j.child!r} already has joint {joint_of[c].name!r}")
        if j.parent == j.child:
            raise ModelError(f"{where}: joins body {j.child!r} to itself")
        joint_of[c] = j
        parent[c] = bidx[j.parent]
    for i in range(1, nb):
        if joint_of[i] is None:
            raise ModelError(f"body {body_names[i]!r} has no joint connecting it to the tree")
    depth = np.full(nb, -1)
    depth[0] = 0
    for i in range(1, nb):
        chain, k = [], i
        while depth[k] < 0:
            if k in chain:
                cyc = " -> ".join(body_names[x] for x in chain[chain.index(k):] + [k])
                raise ModelError(f"joint cycle: {cyc}")
            chain.append(k)
            k = parent[k]
        for x in reversed(chain):
            depth[x] = depth[parent[x]] + 1
    levels = tuple(tuple(int(i) for i in np.nonzero(depth == d)[0]) for d in range(1, depth.max() + 1))

    # ---- coordinates
    coords: list[Coordinate] = []
    joint_coords = {}
    for i in range(1, nb):
        j = joint_of[i]
        cl = []
        for c in j.coordinates:
            c = Coordinate(c) if isinstance(c, str) else c
            cl.append(c)
        joint_coords[i] = cl
        coords += cl
    all_names = [c.name for c in coords]
    for n in all_names:
        if all_names.count(n) > 1:
            raise ModelError(f"coordinate {n!r} is defined by more than one joint")
    cidx = {n: k for k, n in enumerate(all_names)}
    for c in coords:
        where = f"coordinate {c.name!r}"
        vals = [c.default, c.damping, c.stiffness] + ([c.rest] if c.rest is not None else [])
        if not all(np.isfinite(float(v)) for v in vals):
            raise ModelError(f"{where}: non-finite default, damping, stiffness or rest value")
        lo, hi = (float(v) for v in c.range)
        if np.isnan(lo) or np.isnan(hi) or lo > hi:
            raise ModelError(f"{where}: invalid range {tuple(c.range)}")
        if c.damping < 0 or c.stiffness < 0:
            raise ModelError(f"{where}: damping and stiffness must be non-negative")

    dependent = {}
    for cp in couplers:
        where = f"coupler {cp.name!r}"
        for n in [cp.dependent, *cp.independent]:
            if n not in cidx:
                raise ModelError(f"{where}: unknown coordinate {n!r}")
        if cp.dependent in dependent:
            raise ModelError(f"{where}: coordinate {cp.dependent!r} is already dependent")
        if cp.dependent in cp.independent:
            raise ModelError(f"{where}: coordinate {cp.dependent!r} depends on itself")
        dependent[cp.dependent] = (cp, _fn.check_function(cp.function, where, len(cp.independent)))
    for cp in couplers:
        for n in cp.independent:
            if n in dependent:
                raise ModelError(f"coupler {cp.name!r}: independent coordinate {n!r} is itself dependent (chains are not supported)")
            if coords[cidx[n]].locked:
                raise ModelError(f"coupler {cp.name!r}: independent coordinate {n!r} is locked")

    indep = [c for c in coords if c.name not in dependent and not c.locked]
    qidx = {c.name: k for k, c in enumerate(indep)}
    entries1 = []
    for c in coords:
        if c.name in dependent:
            cp, (sc, factors) = dependent[c.name]
            entries1.append((sc, [(pp, qidx[cp.independent[s]]) for pp, s in factors]))
        elif c.locked:
            entries1.append((1.0, [(_fn.PiecewisePolynomial([], [0.0], [[float(c.default)]]), 0)]))
        else:
            entries1.append((1.0, [(_fn.PiecewisePolynomial([], [0.0], [[0.0, 1.0]]), qidx[c.name])]))
    n_in1 = max(len(indep), 1)

    # ---- spatial functions and frames
    entries2 = [(0.0, [])] * 6
    rot_axes = [np.eye(3)]
    tra_axes = [np.eye(3)]
    pf_R, pf_p, cf_R, cf_p = [np.eye(3)], [np.zeros(3)], [np.eye(3)], [np.zeros(3)]
    for i in range(1, nb):
        j = joint_of[i]
        where = f"joint {j.name!r}"
        comps, ra, ta = _joint_axes(j, joint_coords[i], where)
        rot_axes.append(ra)
        tra_axes.append(ta)
        for k, comp in enumerate(comps):
            label = f"{where} {'rotation' if k < 3 else 'translation'}{k % 3 + 1}"
            cn = list(comp.coordinates)
            for n in cn:
                if n not in cidx:
                    raise ModelError(f"{label}: unknown coordinate {n!r}")
            f = comp.function
            if f is None:
                f = _fn.Linear() if len(cn) == 1 else _fn.Constant(0.0)
            if not cn:
                if not isinstance(f, _fn.Constant):
                    raise ModelError(f"{label}: a non-constant function needs a coordinate")
                sc, factors = _fn.check_function(f, label, 1)
                entries2.append((sc, [(pp, 0) for pp, _ in factors]))
            else:
                sc, factors = _fn.check_function(f, label, len(cn))
                entries2.append((sc, [(pp, cidx[cn[s]]) for pp, s in factors]))
        for frame, Rl, pl, label in ((j.parent_frame, pf_R, pf_p, "parent_frame"), (j.child_frame, cf_R, cf_p, "child_frame")):
            pl.append(_vec(frame.translation, 3, f"{where} {label} translation"))
            Rl.append(euler_xyz(_vec(frame.rotation, 3, f"{where} {label} rotation")))
    if not all_names:
        entries2 = [(sc, []) for sc, _ in entries2]

    try:
        cmap = _fn.build_table(entries1 if all_names else [(0.0, [])], n_in1)
        smap = _fn.build_table(entries2, max(len(all_names), 1))
    except ValueError as e:  # pragma: no cover - checked above per element
        raise ModelError(str(e)) from None

    # ---- coordinate arrays
    def arr(fn):
        return np.array([fn(c) for c in indep], float).reshape(len(indep))

    q_default = arr(lambda c: c.default)
    for c in indep:
        lo, hi = c.range
        if not lo <= c.default <= hi:
            raise ModelError(f"coordinate {c.name!r}: default {c.default} outside range {tuple(c.range)}")

    # ---- muscles
    muscle_names = []
    P = max([2] + [len(m.path) for m in muscles])
    K = max([1] + [int(m.mass_points) if isinstance(m.mass_points, (int, np.integer)) else 1 for m in muscles])
    nm = len(muscles)
    pb = np.zeros((nm, P), np.int32)
    pl = np.zeros((nm, P, 3))
    pm = np.zeros((nm, P), bool)
    cc = np.zeros((nm, P), np.int32)
    clo = np.full((nm, P), -np.inf)
    chi = np.full((nm, P), np.inf)
    mR = np.zeros((nm, P, 3, 3))
    mc = np.zeros((nm, P, 3), np.int32)
    mlo = np.full((nm, P, 3), -np.inf)
    mhi = np.full((nm, P, 3), np.inf)
    mfn = []  # the moving points' functions only, 3 per point in moving_flat order (the dynamics gathers no others)
    flags = set()
    moving_flat = []
    coord_range = {c.name: (float(c.range[0]), float(c.range[1])) for c in coords}
    alpha = np.zeros((nm, K))
    mpm = np.zeros((nm, K))
    hill = np.zeros((nm, 4))
    W = max([1] + [len(m.wraps) for m in muscles])
    wbody = np.zeros((nm, W), np.int32)
    wframe = np.zeros((nm, W, 4, 3))
    wframe[:, :, 1:] = np.eye(3)
    wdims = np.ones((nm, W, 3))
    wrng = np.zeros((nm, W, P), bool)
    wsid = np.zeros((nm, W), np.int32)
    wquad = np.zeros((nm, W, 2), np.int32)
    wgroups = {}
    kinds_m, npts_m, pflags_m, inertial = [], [], [], []
    if wrap_method not in WRAP_METHODS:
        raise ModelError(f"unknown wrap_method {wrap_method!r}; known: {', '.join(WRAP_METHODS)}")
    if wrap_forces not in WRAP_FORCES:
        raise ModelError(f"unknown wrap_forces {wrap_forces!r}; known: {', '.join(WRAP_FORCES)}")
    for mi, m in enumerate(muscles):
        where = f"muscle {m.name!r}"
        if not isinstance(m.name, str) or not m.name or m.name in muscle_names:
            raise ModelError(f"{where}: muscle names must be unique non-empty strings")
        muscle_names.append(m.name)
        if len(m.path) < 2:
            raise ModelError(f"{where}: a path needs an origin and an insertion")
        moving = np.zeros(len(m.path), bool)
        pflags = set()
        for k, pt in enumerate(m.path):
            if not isinstance(pt, (PathPoint, ConditionalPathPoint, MovingPathPoint)):
                pt = PathPoint(*pt)
            label = f"{where} point {k} ({_point_role(k, len(m.path))})"
            if pt.body not in bidx:
                raise ModelError(f"{label}: unknown body {pt.body!r}")
            pb[mi, k] = bidx[pt.body]
            pm[mi, k] = True
            if isinstance(pt, MovingPathPoint):
                moving[k] = True
                moving_flat.append(mi * P + k)
                flags.add("moving")
                pflags.add("moving")
                pl[mi, k] = _vec(pt.frame_translation, 3, f"{label} frame_translation")
                mR[mi, k] = _vec(pt.frame_rotation, 9, f"{label} frame_rotation").reshape(3, 3)
                if len(pt.functions) != 3 or len(pt.coordinates) != 3:
                    raise ModelError(f"{label}: a moving point needs 3 functions and 3 coordinates (x, y, z)")
                for ax, (f, cn) in enumerate(zip(pt.functions, pt.coordinates)):  # rows 3j..3j+2, j = len(moving_flat)-1
                    alabel = f"{label} {'xyz'[ax]}_location"
                    sc, factors = _fn.check_function(_fn.Constant(0.0) if f is None else f, alabel, 1)
                    if cn is None:  # no coordinate: OpenSim evaluates the function at 0
                        sc, factors = sc * float(np.prod([_pp_value(pp, 0.0) for pp, _ in factors])), []
                    elif cn not in cidx:
                        raise ModelError(f"{alabel}: unknown coordinate {cn!r}")
                    else:
                        mc[mi, k, ax] = cidx[cn]
                        mlo[mi, k, ax], mhi[mi, k, ax] = coord_range[cn]
                    mfn.append((sc, [(pp, 0) for pp, _ in factors]))
                continue
            pl[mi, k] = _vec(pt.location, 3, label)
            if isinstance(pt, ConditionalPathPoint):
                if k == 0 or k == len(m.path) - 1:
                    raise ModelError(f"{label}: an origin or insertion cannot be conditional")
                if pt.coordinate not in cidx:
                    raise ModelError(f"{label}: unknown coordinate {pt.coordinate!r}")
                lo, hi = _vec(pt.range, 2, f"{label} range")
                if lo > hi:
                    raise ModelError(f"{label}: invalid range {tuple(pt.range)}")
                flags.add("conditional")
                pflags.add("conditional")
                cc[mi, k], clo[mi, k], chi[mi, k] = cidx[pt.coordinate], lo, hi
            # coincident neighbours on one body have zero length in every pose
            if k and not moving[k - 1] and pb[mi, k] == pb[mi, k - 1] and np.allclose(pl[mi, k], pl[mi, k - 1], rtol=0, atol=1e-12):
                raise ModelError(f"{where}: points {k - 1} ({_point_role(k - 1, len(m.path))}) and {k} "
                                 f"({_point_role(k, len(m.path))}) coincide (same body {pt.body!r}, same location)")
        mass_m = float(m.mass)
        if not np.isfinite(mass_m) or mass_m < 0:
            raise ModelError(f"{where}: mass must be finite and non-negative, got {m.mass!r}")
        nk = m.mass_points
        if not isinstance(nk, (int, np.integer)) or nk < 1:
            raise ModelError(f"{where}: mass_points must be a positive integer, got {nk!r}")
        a = np.asarray(m.alphas if m.alphas is not None else (np.arange(nk) + 0.5) / nk, float)
        w = np.asarray(m.weights if m.weights is not None else np.full(nk, 1.0 / nk), float)
        if a.shape != (nk,) or w.shape != (nk,):
            raise ModelError(f"{where}: alphas and weights need {nk} entries")
        if not np.all(np.isfinite(a)) or np.any(a <= 0) or np.any(a >= 1):
            raise ModelError(f"{where}: mass-point fractions must lie in (0, 1)")
        if not np.all(np.isfinite(w)) or np.any(w < 0) or abs(w.sum() - 1) > 1e-12:
            raise ModelError(f"{where}: mass-point weights must be non-negative and sum to 1")
        alpha[mi, :nk] = a
        mpm[mi, :nk] = w * mass_m
        if m.inertial not in (None, True, False):
            raise ModelError(f"{where}: inertial must be None, True or False, got {m.inertial!r}")
        if (mass_m > 0 if m.inertial is None else m.inertial):
            inertial.append(mi)
        if m.inertial is False and mass_m > 0:
            raise ModelError(f"{where}: a muscle with mass {mass_m} kg cannot be declared non-inertial")
        hp = [m.max_isometric_force, m.optimal_fiber_length, m.tendon_slack_length, m.pennation_angle]
        if not all(np.isfinite(float(v)) for v in hp):
            raise ModelError(f"{where}: non-finite muscle parameter")
        hill[mi] = hp
        wraps = list(m.wraps)
        if len(wraps) > MAX_WRAPS:
            raise ModelError(f"{where}: at most {MAX_WRAPS} wraps per muscle are supported, got {len(wraps)}")
        kinds, quads, seen = [], [], []
        for slot, w in enumerate(wraps):
            if isinstance(w, WrapSurface):
                w = MuscleWrap(w)
            ws = w.surface
            wl = f"{where} wrap {ws.name or ws.kind!r}"
            if ws.kind not in WRAP_KINDS:
                raise ModelError(f"{wl}: unknown surface kind {ws.kind!r}; known: {', '.join(WRAP_KINDS)}")
            if ws.body not in bidx:
                raise ModelError(f"{wl}: unknown body {ws.body!r}")
            if ws.quadrant not in QUADRANTS or (ws.kind == "cylinder" and QUADRANTS[ws.quadrant][0] == 2):
                raise ModelError(f"{wl}: invalid quadrant {ws.quadrant!r} for a {ws.kind}")
            if ws.kind == "ellipsoid":
                dims = np.asarray(ws.dimensions if ws.dimensions is not None else (), float).reshape(-1)
                if dims.shape != (3,) or not np.all(np.isfinite(dims) & (dims > 0)):
                    raise ModelError(f"{wl}: an ellipsoid needs 3 positive semi-axes, got {ws.dimensions!r}")
            else:
                if ws.radius is None or not (np.isfinite(ws.radius) and ws.radius > 0):
                    raise ModelError(f"{wl}: radius must be positive, got {ws.radius!r}")
                if ws.kind == "sphere":
                    dims = np.array([ws.radius, 0.0, 0.0])
                else:
                    if ws.length is not None and not ws.length > 0:
                        raise ModelError(f"{wl}: length must be positive or None, got {ws.length!r}")
                    dims = np.array([ws.radius, np.inf if ws.length is None else float(ws.length), 0.0])
            Rw = euler_xyz(_vec(ws.rotation, 3, f"{wl} rotation"))
            t = _vec(ws.translation, 3, f"{wl} translation")
            wbody[mi, slot] = bidx[ws.body]
            wframe[mi, slot] = np.vstack([t, t + Rw.T])  # rows: origin, origin + each axis (columns of Rw)
            wdims[mi, slot] = dims
            n = len(m.path)
            lo, hi = (int(v) for v in w.range)
            lo, hi = (0 if lo < 1 else lo - 1), (n - 1 if hi < 1 else hi - 1)
            if not 0 <= lo < hi <= n - 1:
                raise ModelError(f"{wl}: range {tuple(w.range)} covers no segment of a {n}-point path")
            wrng[mi, slot, lo:hi + 1] = True
            # the same surface used by two PathWraps is one wrap object (first slot that uses it)
            wsid[mi, slot] = next((k for k, o in enumerate(seen) if o == ws), slot)
            seen.append(ws)
            kinds.append(ws.kind)
            wquad[mi, slot] = QUADRANTS[ws.quadrant]
            # a constrained cylinder or ellipsoid quadrant is traced (one program for all of them); "all"
            # stays static (no side test to evaluate), and so does a sphere's (its construction branches on it)
            quads.append(ws.quadrant if ws.kind == "sphere" or ws.quadrant == "all" else None)
        if wraps:
            wgroups.setdefault((tuple(kinds), tuple(quads), "exact"), []).append(mi)
            flags.add("wrap")
        kinds_m.append("wrapped" if wraps else "straight" if len(m.path) == 2 else "polyline")
        npts_m.append(len(m.path))
        pflags_m.append(tuple(sorted(pflags)))

    gravity = _vec(gravity, 3, "gravity")
    act_fields, act_info = build_actuators(muscles, coordinate_actuators, all_names, actuator_order)
    try:
        move_fn = _fn.build_table(mfn if mfn else [(0.0, [])], 1)
    except ValueError as e:  # pragma: no cover - checked above per point
        raise ModelError(str(e)) from None

    model = Model(
        body_mass=jnp.asarray(mass),
        body_com=jnp.asarray(com),
        body_inertia=jnp.asarray(inertia),
        parent=jnp.asarray(parent),
        parent_frame_R=jnp.asarray(np.array(pf_R)),
        parent_frame_p=jnp.asarray(np.array(pf_p)),
        child_frame_R=jnp.asarray(np.array(cf_R)),
        child_frame_p=jnp.asarray(np.array(cf_p)),
        rot_axes=jnp.asarray(np.array(rot_axes)),
        trans_axes=jnp.asarray(np.array(tra_axes)),
        coordinate_map=cmap,
        spatial_map=smap,
        q_default=jnp.asarray(q_default),
        q_lower=jnp.asarray(arr(lambda c: c.range[0])),
        q_upper=jnp.asarray(arr(lambda c: c.range[1])),
        damping=jnp.asarray(arr(lambda c: c.damping)),
        stiffness=jnp.asarray(arr(lambda c: c.stiffness)),
        q_rest=jnp.asarray(arr(lambda c: c.default if c.rest is None else c.rest)),
        gravity=jnp.asarray(gravity),
        path_body=jnp.asarray(pb),
        path_location=jnp.asarray(pl),
        path_mask=jnp.asarray(pm),
        path_cond_coord=jnp.asarray(cc),
        path_cond_lower=jnp.asarray(clo),
        path_cond_upper=jnp.asarray(chi),
        path_move_R=jnp.asarray(mR),
        path_move_coord=jnp.asarray(mc),
        path_move_lower=jnp.asarray(mlo),
        path_move_upper=jnp.asarray(mhi),
        path_move_fn=move_fn,
        mp_alpha=jnp.asarray(alpha),
        mp_mass=jnp.asarray(mpm),
        max_isometric_force=jnp.asarray(hill[:, 0]),
        optimal_fiber_length=jnp.asarray(hill[:, 1]),
        tendon_slack_length=jnp.asarray(hill[:, 2]),
        pennation_angle=jnp.asarray(hill[:, 3]),
        wrap_body=jnp.asarray(wbody),
        wrap_frame=jnp.asarray(wframe),
        wrap_dims=jnp.asarray(wdims),
        wrap_range=jnp.asarray(wrng),
        wrap_surface_id=jnp.asarray(wsid),
        wrap_quadrant=jnp.asarray(wquad),
        wrap_nets={},
        wrap_groups=_wrap_groups(wgroups),
        wrap_arc_segments=int(max([1] + [np.ceil(2.0 * wdims[i, w].max() / 1e-3) + 1
                                        for (ks, _, _), ix in wgroups.items()
                                        for w, k in enumerate(ks) if k == "ellipsoid" for i in ix])),
        muscle_kinds=tuple(kinds_m),
        muscle_points=tuple(npts_m),
        muscle_point_flags=tuple(pflags_m),
        inertial=tuple(inertial),
        coupled=bool(dependent) or any(c.locked for c in coords) or not all_names,
        wrap_method=wrap_method,
        wrap_forces=wrap_forces,
        body_names=tuple(body_names),
        coordinate_names=tuple(c.name for c in indep),
        all_coordinate_names=tuple(all_names),
        joint_names=("",) + tuple(joint_of[i].name for i in range(1, nb)),
        muscle_names=tuple(muscle_names),
        levels=levels,
        parent_tuple=tuple(int(x) for x in parent),
        info=tuple(info) + tuple(act_info),
        path_flags=tuple(sorted(flags)),
        moving_points=tuple(moving_flat),
        **act_fields,
    )
    _check_paths(model)
    return model


def _pp_value(pp, x):
    """Value of a compiled piecewise polynomial at ``x`` (build time, numpy)."""
    seg = int(np.sum(x >= np.asarray(pp.breaks, float)))
    u = x - pp.anchors[seg]
    return float(sum(c * u**k for k, c in enumerate(pp.coeffs[seg])))


def _point_role(k, n):
    return "origin" if k == 0 else "insertion" if k == n - 1 else "path point"


_CHECK_CACHE: dict = {}


def without_wraps(model: Model) -> Model:
    """The same model with its wrap objects ignored: every path is its plain path-point polyline
    (OpenSim's wrap objects switched off). Shares all arrays with ``model``."""
    kinds = tuple(("straight" if n == 2 else "polyline") if k == "wrapped" else k
                  for k, n in zip(model.muscle_kinds, model.muscle_points))
    return dataclasses.replace(model, path_flags=tuple(f for f in model.path_flags if f != "wrap"),
                               wrap_groups=(), muscle_kinds=kinds)


def _compiled_once(fn, *args):
    """Run ``fn`` compiled with cheap backend optimisation (a one-off check), cached per structure and shapes."""
    leaves, tree = jax.tree_util.tree_flatten(args)
    key = (fn, tree, tuple((x.shape, x.dtype) for x in leaves))
    if key not in _CHECK_CACHE:
        opts = {"xla_backend_optimization_level": 0, "xla_llvm_disable_expensive_passes": True}
        _CHECK_CACHE[key] = jax.jit(fn).lower(*args).compile(compiler_options=opts)
    return _CHECK_CACHE[key](*args)


def _check_paths(model: Model):
    """Refuse muscles whose path has zero length in the default pose (between its active points)."""
    if model.n_muscles == 0:
        return
    # A wrapped segment is never shorter than its chord, so the points alone decide whether two
    # coincide: check the plain polylines and keep the (costly to compile) wrapping out of loading.
    plain = without_wraps(model)
    L, seg = _compiled_once(muscle_lengths_and_segments, plain, plain.q_default)
    active = _compiled_once(path_activity_at, plain, plain.q_default)
    seg, active = np.asarray(seg), np.asarray(active)
    for mi, name in enumerate(model.muscle_names):
        n = int(np.asarray(model.path_mask)[mi].sum())
        idx = np.nonzero(active[mi])[0]  # segments run between consecutive active points
        for k in range(len(idx) - 1):
            if seg[mi, k] < 1e-9:
                a, b = int(idx[k]), int(idx[k + 1])
                raise ModelError(
                    f"muscle {name!r}: points {a} ({_point_role(a, n)}) and {b} ({_point_role(b, n)}) "
                    f"coincide in the default pose (segment length {seg[mi, k]:.3g} m)"
                )
