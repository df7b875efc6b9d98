"""Load OpenSim ``.osim`` model files into a musculax :class:`~musculax.Model`.

:func:`parse_osim` reads the XML (safely: no DTD entities, no external
references, no network) into plain builder descriptions
(:class:`OsimDocument`); :func:`load_osim` adds muscle masses and builds the
model. OpenSim 4.x files are the target; 3.x files are read where the
elements differ only cosmetically (joints nested in bodies, ``parent_body``
and ``location_in_parent``, ``CoordinateSet``, path points with ``<body>``).

What maps to what
-----------------
* Ground and bodies keep OpenSim's names (ground is musculax's ``"ground"``);
  mass (kg), ``mass_center`` (m, body frame), ``inertia`` (Ixx Iyy Izz Ixy Ixz
  Iyz about the COM, kg·m²). OpenSim allows massless bodies and point masses
  (zero inertia); they are accepted here (loader-only builder flag).
* PhysicalOffsetFrames (possibly chained) are resolved to a body and a fixed
  transform; bodies and ground are frames too.
* Joints: Weld, Pin (about z of the joint frame), Slider (along x), Universal
  (x then y), Gimbal and Ball (body-fixed X-Y-Z angles), Free (X-Y-Z angles,
  then translation in the parent frame), Planar (rz, tx, ty) and CustomJoint
  (SpatialTransform rotation1–3, translation1–3). Ball and Free joints use
  quaternion mobilities inside OpenSim, so their *speeds* differ from our
  coordinate rates (the coordinate values and poses agree).
* Functions: Constant, LinearFunction, PolynomialFunction, SimmSpline,
  NaturalCubicSpline (OpenSim 4 reads it as a SimmSpline, and so do we),
  MultiplierFunction.
* CoordinateCouplerConstraint: the dependent coordinate is eliminated
  (``dependent = scale_factor · f(independent)``).
* Muscles: every force with a GeometryPath and ``max_isometric_force``;
  ``max_isometric_force``, ``optimal_fiber_length``, ``tendon_slack_length``
  and ``pennation_angle_at_optimal`` are kept, the remaining scalar
  properties go to ``Muscle.params`` (with ``"type"``, the OpenSim class).
* Path points: PathPoint, ConditionalPathPoint and MovingPathPoint, parsed
  into :class:`~musculax.model.PathPoint`,
  :class:`~musculax.model.ConditionalPathPoint` and
  :class:`~musculax.model.MovingPathPoint` with OpenSim's semantics:
  a conditional point is active while its (unclamped) coordinate lies in its
  range widened by 1e-5; a moving point's ``x_location`` … functions read
  their coordinates clamped to the coordinates' ranges; a missing function is
  the constant 0 and a missing coordinate socket evaluates the function at 0.
  The points' locations are converted from their (offset) frames to bodies.
* Wrap objects and PathWraps are parsed (:class:`WrapObject`,
  ``OsimMuscle.wraps``). :func:`load_osim` applies a muscle's active
  WrapCylinders, WrapSpheres and WrapEllipsoids, in PathWrapSet order (Type
  III, METHOD §5.3); muscles with other wrap objects (tori) keep their
  straight path-point path and are listed as not applied.

Everything else is listed in one :class:`OsimWarning` per load. Forces the
loader cannot model (contact, springs, bushings, ligaments, expression-based
forces, muscles of a class without a force model, unknown force types) are
never dropped silently: each is named with its class in that one warning,
which is then an :class:`UnsupportedForceWarning` (a subclass: turn it into an
error with ``warnings.simplefilter("error", UnsupportedForceWarning)``, or
refuse them with ``unsupported_forces="error"``). An enforced non-coupler
constraint or a prescribed coordinate (the motion itself would differ) is a
:class:`ModelError` unless ``strict=False``.

Element names with ``::`` (OpenSim writes e.g.
``<HuntCrossleyForce::ContactParametersSet>``; to a namespace-aware parser
they are unbound prefixes) are read as written: the file's bytes have each
``::`` inside a tag name replaced by a placeholder that occurs nowhere in the
file before the (defused: no entities, no external references) parse, and
back afterwards; nothing else changes, so lines and columns in errors are the
file's.

Muscle mass (``load_osim``)
---------------------------
How much each muscle weighs (``muscle_mass``) and whose mass that is (``mass_policy``);
the policy and the physiological formula live in :mod:`musculax.muscles.mass`.

``muscle_mass=None``
    massless muscles: the model is OpenSim's.
``muscle_mass={name: kg}``
    explicit masses; unlisted muscles are massless.
``muscle_mass="physiological"``
    ``m = ρ · F_max / σ · L_opt`` with ρ = 1059.7 kg/m³ (muscle density,
    Mendez & Keys 1960) and σ = 0.61 MPa (specific tension; Arnold et al.
    2010, which the Rajagopal and gait models use); both are arguments.
``mass_policy="conserve"`` (default)
    OpenSim's segment masses already contain the muscle tissue: each muscle's
    mass is taken out of the bodies its path lies along (by path length on
    each, weighted by the body's mass; exact rule in
    :mod:`musculax.muscles.mass`), so bodies + muscles weigh what OpenSim's
    bodies weigh. A split that leaves a body without mass is a ModelError.
``mass_policy="added"``
    the muscle mass comes on top of OpenSim's bodies (the model gets heavier).
``fraction=f``
    moves the share ``f`` of every body's mass into the muscles attached to
    it, so the model's total mass is unchanged: body ``b`` keeps
    ``(1 − f) m_b`` (its inertia scaled by ``1 − f``, COM unchanged) and gives
    ``f m_b`` to the loaded muscles with at least one path point on ``b``,
    split in proportion to their physiological volume ``F_max · L_opt``. A
    muscle attached to several bodies sums its shares. Bodies without loaded
    muscles keep all their mass. Conserving by construction (``mass_policy``
    must be ``"conserve"``). ``model.summary()`` reports every split.
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
import warnings
import xml.etree.ElementTree as ET
from typing import Mapping, Sequence

import numpy as np
from defusedxml import DefusedXmlException
from defusedxml.ElementTree import DefusedXMLParser

from ..actuators import CoordinateActuator
from ..errors import ModelError
from ..joints import TransformAxis
from ..joints import functions as fn
from ..model import (GROUND, MAX_WRAPS, euler_xyz, Body, ConditionalPathPoint, Coordinate, Coupler, Frame, Joint,
                     ModelBuilder, MovingPathPoint, Muscle, MuscleWrap, PathPoint, WrapSurface)
from ..muscles.mass import (MUSCLE_DENSITY, SPECIFIC_TENSION, check_policy,  # noqa: F401 (re-exported)
                            conserve_body_mass, physiological_mass)
from ..muscles.params import supported_classes as supported_muscle_classes


class OsimWarning(UserWarning):
    """Parts of an OpenSim model that the loader did not apply."""


class UnsupportedForceWarning(OsimWarning):
    """The load's one :class:`OsimWarning`, when it lists forces the model does without (their
    omission changes the dynamics: contact, springs, ligaments, muscles without a force model…)."""


# ------------------------------------------------------------ parsed records
@dataclasses.dataclass(frozen=True)
class WrapObject:
    """A wrap surface fixed on ``body``: ``kind`` (WrapCylinder, WrapSphere, …),
    pose ``translation`` (m) and ``rotation`` (body-fixed X-Y-Z, rad) in the body
    frame, and its numeric properties (``radius``, ``length``, ``dimensions``, …)."""

    name: str
    kind: str
    body: str
    translation: Sequence[float]
    rotation: Sequence[float]
    quadrant: str
    active: bool
    properties: Mapping


@dataclasses.dataclass(frozen=True)
class PathWrap:
    """A muscle's use of a wrap object: ``wrap_object`` name, ``method``, point ``range``."""

    wrap_object: str
    method: str
    range: Sequence[int]


@dataclasses.dataclass(frozen=True)
class OsimMuscle:
    """A muscle as parsed: full ``path`` (PathPoint, ConditionalPathPoint, MovingPathPoint)."""

    name: str
    kind: str
    path: tuple
    wraps: tuple
    max_isometric_force: float
    optimal_fiber_length: float
    tendon_slack_length: float
    pennation_angle: float
    applies_force: bool
    params: Mapping

    @property
    def straight_path(self) -> bool:
        """True when every point is a fixed PathPoint (no conditional or moving points)."""
        return all(isinstance(p, PathPoint) for p in self.path)


@dataclasses.dataclass
class OsimDocument:
    """Everything :func:`parse_osim` read from one file."""

    path: str
    name: str
    version: int
    gravity: tuple
    bodies: list
    joints: list
    couplers: list
    muscles: list
    wrap_objects: list
    coordinate_order: list  # CoordinateSet order, all coordinates
    not_applied: list  # human-readable lines for the warning
    notes: list  # informational lines (disabled elements and the like)
    #: forces that act in OpenSim but not here, ``"name (Class)"`` each (listed in the warning)
    unsupported_forces: list = dataclasses.field(default_factory=list)
    #: CoordinateActuators (musculax.actuators.CoordinateActuator) and the ForceSet order of the
    #: muscles and coordinate actuators (the model's control order)
    coordinate_actuators: list = dataclasses.field(default_factory=list)
    actuator_order: list = dataclasses.field(default_factory=list)


# -------------------------------------------------------------- XML reading
class _LineTreeBuilder(ET.TreeBuilder):
    """Tree builder that remembers each element's source line (for error messages)."""

    def __init__(self):
        super().__init__()
        self.parser = None
        self.lines = {}

    def start(self, tag, attrs):
        el = super().start(tag, attrs)
        self.lines[el] = self.parser.parser.CurrentLineNumber
        return el


#: a start or end tag whose name holds ``::`` (OpenSim's ``HuntCrossleyForce::ContactParametersSet``)
_COLON_TAG = re.compile(rb"(</?)([A-Za-z_][A-Za-z0-9_.\-]*(?:::[A-Za-z0-9_.\-]+)+)")


def _protect_colons(data: bytes):
    """``(data, placeholder)``: every ``::`` inside a tag name replaced by a placeholder of XML
    name characters that occurs nowhere in ``data`` (``None`` when there is none to replace).
    Only the bytes of tag names change, and no line breaks, so positions stay the file's lines."""
    if b"::" not in data:
        return data, None
    ph = b"_cc_"
    while ph in data:
        ph = b"_" + ph + b"_"
    out, n = _COLON_TAG.subn(lambda m: m.group(1) + m.group(2).replace(b"::", ph), data)
    return (out, ph.decode()) if n else (data, None)


class _Doc:
    """Parsed XML plus element locations."""

    def __init__(self, path):
        self.path = os.fspath(path)
        builder = _LineTreeBuilder()
        parser = DefusedXMLParser(target=builder, forbid_dtd=False, forbid_entities=True, forbid_external=True)
        builder.parser = parser
        try:
            with open(self.path, "rb") as f:
                data, ph = _protect_colons(f.read())
            parser.feed(data)
            self.root = parser.close()
        except ET.ParseError as e:
            line, col = e.position
            raise ModelError(f"{self.path}:{line}:{col}: malformed XML: {e}") from None
        except DefusedXmlException as e:
            raise ModelError(f"{self.path}: refused unsafe XML ({type(e).__name__}: {e})") from None
        except OSError as e:
            raise ModelError(f"cannot read {self.path}: {e}") from None
        if ph is not None:
            for el in self.root.iter():
                if ph in el.tag:
                    el.tag = el.tag.replace(ph, "::")
        self.lines = builder.lines
        self.parent = {c: p for p in self.root.iter() for c in p}

    def where(self, el) -> str:
        """``file:line <Tag name='…'> (/xml/path)`` for error messages."""
        parts, e = [], el
        while e is not None:
            nm = e.get("name")
            parts.append(f"{e.tag}[{nm}]" if nm else e.tag)
            e = self.parent.get(e)
        desc = f"<{el.tag}" + (f" name={el.get('name')!r}" if el.get("name") else "") + ">"
        return f"{self.path}:{self.lines.get(el, '?')}: {desc} (/{'/'.join(reversed(parts))})"

    def error(self, el, msg) -> ModelError:
        return ModelError(f"{self.where(el)}: {msg}")

    # ---- typed property access
    def text(self, el, tag, default=None, required=False):
        c = el.find(tag)
        if c is None or c.text is None or not c.text.strip():
            if required:
                raise self.error(el, f"missing <{tag}>")
            return default
        return c.text.strip()

    def floats(self, el, tag, n=None, default=None, required=False):
        t = self.text(el, tag, None, required)
        if t is None:
            return default
        try:
            v = [float(x) for x in t.split()]
        except ValueError:
            raise self.error(el.find(tag), f"<{tag}> is not a list of numbers: {t!r}") from None
        if n is not None and len(v) != n:
            raise self.error(el.find(tag), f"<{tag}> needs {n} numbers, got {len(v)}")
        if not all(math.isfinite(x) for x in v):
            raise self.error(el.find(tag), f"<{tag}> has non-finite values")
        return v

    def number(self, el, tag, default=None, required=False):
        v = self.floats(el, tag, 1, None, required)
        return default if v is None else v[0]

    def flag(self, el, tag, default=False):
        t = self.text(el, tag)
        if t is None:
            return default
        if t.lower() in ("true", "1"):
            return True
        if t.lower() in ("false", "0"):
            return False
        raise self.error(el.find(tag), f"<{tag}> must be true or false, got {t!r}")


# --------------------------------------------------------------- functions
_FUNCTION_TAGS = {"Constant", "LinearFunction", "PolynomialFunction", "SimmSpline", "NaturalCubicSpline",
                  "MultiplierFunction", "GCVSpline", "PiecewiseLinearFunction", "StepFunction",
                  "PiecewiseConstantFunction", "MultivariatePolynomialFunction", "Sine", "ExpressionBasedFunction"}


def _function_element(doc, holder, wrapper="function"):
    """The function element of ``holder``: a direct function child, or inside ``<wrapper>``."""
    w = holder.find(wrapper)
    cands = list(w) if w is not None else []
    cands += [c for c in holder if c.tag in _FUNCTION_TAGS or c.get("name") == wrapper]
    return cands[0] if cands else None


def _function(doc, el):
    """A musculax function spec from an OpenSim function element."""
    tag = el.tag
    if tag == "Constant":
        return fn.Constant(doc.number(el, "value", required=True))
    if tag == "LinearFunction":
        c = doc.floats(el, "coefficients", 2, required=True)
        return fn.Linear(c[0], c[1])
    if tag == "PolynomialFunction":
        return fn.Polynomial(doc.floats(el, "coefficients", required=True))
    if tag in ("SimmSpline", "NaturalCubicSpline"):  # OpenSim 4 reads both with SimmSpline's algorithm
        x = doc.floats(el, "x", required=True)
        y = doc.floats(el, "y", required=True)
        if len(x) != len(y) or len(x) < 2:
            raise doc.error(el, f"spline needs ≥ 2 knots and as many x as y (got {len(x)} and {len(y)})")
        if np.any(np.diff(x) <= 0):
            raise doc.error(el, "spline knots x must be strictly increasing")
        return fn.SimmSpline(x, y)
    if tag == "MultiplierFunction":
        inner = _function_element(doc, el)
        if inner is None:
            raise doc.error(el, "MultiplierFunction without a function")
        return fn.Multiplier(_function(doc, inner), doc.number(el, "scale", 1.0))
    raise doc.error(el, f"unsupported function type {tag} (supported: Constant, LinearFunction, "
                        "PolynomialFunction, SimmSpline, NaturalCubicSpline, MultiplierFunction)")


# ------------------------------------------------------------ frame helpers
def _rot_to_xyz(R):
    """Body-fixed X-Y-Z angles of rotation ``R`` (inverse of ``model.euler_xyz``)."""
    R = np.asarray(R)
    b = math.asin(max(-1.0, min(1.0, R[0, 2])))
    if abs(R[0, 2]) < 1 - 1e-12:
        a = math.atan2(-R[1, 2], R[2, 2])
        c = math.atan2(-R[0, 1], R[0, 0])
    else:  # gimbal lock: put everything in the first angle
        a = math.atan2(R[2, 1], R[1, 1])
        c = 0.0
    return (a, b, c)


def _euler(angles):

    return euler_xyz(angles)


def _component_path(doc, el):
    """OpenSim component path of ``el`` (e.g. ``/jointset/knee_r/femur_r_offset``)."""
    parts, e = [], el
    while e is not None and e.tag not in ("Model", "OpenSimDocument"):
        nm = e.get("name")
        if nm:
            parts.append(nm)
        elif e.tag.endswith("Set"):
            parts.append(e.tag.lower())
        e = doc.parent.get(e)
    return "/" + "/".join(reversed(parts))


def _join(owner, ref):
    if ref.startswith("/"):
        out = []
        segs = ref.split("/")
    else:
        out = [s for s in owner.split("/") if s]
        segs = ref.split("/")
    for s in segs:
        if s in ("", "."):
            continue
        if s == "..":
            if out:
                out.pop()
        else:
            out.append(s)
    return "/" + "/".join(out)


class _Frames:
    """Frames by component path, resolved to ``(body, R, p)`` with X_body_frame."""

    def __init__(self, doc):
        self.doc = doc
        self.entries = {}  # path -> ("body", name, el) | ("offset", el)
        self.by_name = {}

    def add_body(self, path, name, el):
        self.entries[path] = ("body", name, el)
        self.by_name.setdefault(name, []).append(path)

    def add_offset(self, el):
        path = _component_path(self.doc, el)
        self.entries[path] = ("offset", el)
        self.by_name.setdefault(el.get("name"), []).append(path)

    def lookup(self, ref, owner, el):
        """Path of the frame that ``ref`` (socket text) names, seen from component ``owner``."""
        p = _join(owner, ref)
        if p in self.entries:
            return p
        # OpenSim 3.x style and loose 4.x files: a bare frame/body name
        base = ref.rstrip("/").split("/")[-1]
        hits = self.by_name.get(base, [])
        if len(hits) == 1:
            return hits[0]
        raise self.doc.error(el, f"socket refers to unknown frame {ref!r}" +
                             (f" (ambiguous: {', '.join(hits)})" if hits else ""))

    def resolve(self, path, seen=()):
        """``(body name, R (3,3), p (3,), direct)`` with ``direct`` the original
        (translation, orientation) when the frame is a single offset on a body."""
        if path in seen:
            raise self.doc.error(self.entries[path][-1], "cycle of offset frames")
        e = self.entries[path]
        if e[0] == "body":
            return e[1], np.eye(3), np.zeros(3), ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        el = e[1]
        doc = self.doc
        ref = doc.text(el, "socket_parent")
        if ref is None:
            raise doc.error(el, "missing socket_parent")
        parent = self.lookup(ref, path, el.find("socket_parent"))
        body, R0, p0, direct0 = self.resolve(parent, seen + (path,))
        t = doc.floats(el, "translation", 3, [0.0, 0.0, 0.0])
        o = doc.floats(el, "orientation", 3, [0.0, 0.0, 0.0])
        R = R0 @ _euler(o)
        p = R0 @ np.asarray(t) + p0
        direct = (tuple(t), tuple(o)) if self.entries[parent][0] == "body" else None
        return body, R, p, direct

    def frame_of(self, path):
        """A builder :class:`Frame` on its body, and the body's name."""
        body, R, p, direct = self.resolve(path)
        if direct is not None:  # keep the file's own numbers exactly
            return body, Frame(direct[0], direct[1])
        return body, Frame(tuple(p), _rot_to_xyz(R))


# ---------------------------------------------------------------- joints
_JOINT_KIND = {
    "WeldJoint": "weld", "PinJoint": "revolute", "SliderJoint": "prismatic", "UniversalJoint": "universal",
    "BallJoint": "spherical", "GimbalJoint": "spherical", "FreeJoint": "free", "PlanarJoint": "planar",
    "CustomJoint": "custom",
}
_JOINT_NDOF = {"weld": 0, "revolute": 1, "prismatic": 1, "universal": 2, "spherical": 3, "free": 6, "planar": 3}

_ACTUATORS = {"CoordinateActuator", "PointActuator", "TorqueActuator", "BodyActuator", "PathActuator",
              "ActivationCoordinateActuator", "McKibbenActuator", "PointToPointActuator", "ClutchedPathSpring"}
_PASSIVE_FORCES = {"CoordinateLimitForce", "SpringGeneralizedForce", "ExpressionBasedCoordinateForce",
                   "ExpressionBasedPointToPointForce", "ExpressionBasedBushingForce", "BushingForce",
                   "FunctionBasedBushingForce", "PointToPointSpring", "ElasticFoundationForce", "HuntCrossleyForce",
                   "SmoothSphereHalfSpaceForce", "PrescribedForce", "ExternalForce", "Ligament", "PathSpring",
                   "Blankevoort1991Ligament", "RollingOnSurfaceConstraint"}


#: what a passive force is, for the warning (the rest are "not supported")
_FORCE_KINDS = {
    **dict.fromkeys(("HuntCrossleyForce", "ElasticFoundationForce", "SmoothSphereHalfSpaceForce"), "contact force"),
    **dict.fromkeys(("BushingForce", "FunctionBasedBushingForce", "ExpressionBasedBushingForce"), "bushing"),
    **dict.fromkeys(("Ligament", "Blankevoort1991Ligament"), "ligament"),
    **dict.fromkeys(("PointToPointSpring", "SpringGeneralizedForce", "PathSpring"), "spring"),
    **dict.fromkeys(("ExpressionBasedCoordinateForce", "ExpressionBasedPointToPointForce"), "expression-based force"),
    "CoordinateLimitForce": "coordinate limit force",
    **dict.fromkeys(("PrescribedForce", "ExternalForce"), "applied external force"),
}


def _independent_axes(axes, used):
    """Replace unused axes when the three are dependent (as OpenSim's SpatialTransform does)."""
    A = [np.asarray(a, float) / np.linalg.norm(a) for a in axes]
    if abs(np.linalg.det(np.array(A))) > 1e-9:
        return [tuple(a) for a in axes]
    basis = [A[k] for k in range(3) if used[k]]
    out = list(A)
    for k in range(3):
        if used[k]:
            continue
        for cand in [A[k], np.eye(3)[0], np.eye(3)[1], np.eye(3)[2]]:
            v = cand - sum((cand @ b) * b for b in basis)
            if np.linalg.norm(v) > 1e-6:
                v = v / np.linalg.norm(v)
                basis.append(v)
                out[k] = v
                break
    return [tuple(a) for a in out]


def _coordinate(doc, el, not_applied, strict):
    name = el.get("name")
    if not name:
        raise doc.error(el, "coordinate without a name")
    lo, hi = doc.floats(el, "range", 2, [-math.inf, math.inf])
    if lo > hi:
        raise doc.error(el, f"range {lo} > {hi}")
    if doc.flag(el, "prescribed"):
        if strict:
            raise doc.error(el, "prescribed coordinates are not supported (they change the dynamics; strict=False ignores it)")
        not_applied.append(f"coordinate {name!r} is prescribed in the file (ignored: the dynamics differ from OpenSim's)")
    return Coordinate(
        name,
        default=doc.number(el, "default_value", 0.0),
        range=(lo, hi),
        locked=doc.flag(el, "locked"),
        clamped=doc.flag(el, "clamped"),
    )


# ---------------------------------------------------------------- parsing
def parse_osim(path, strict: bool = True, unsupported_forces: str = "warn") -> OsimDocument:
    """Read an ``.osim`` file into builder descriptions (no model is built).

    Raises :class:`ModelError` naming the element (file, line, XML path) for
    malformed XML, missing sockets, unknown bodies or coordinates, and, with
    ``strict``, for constraints or prescribed coordinates whose omission would
    change the motion. Forces without a model here (contact, springs, bushings,
    ligaments, muscle classes without a force model, unknown types) go to
    ``OsimDocument.unsupported_forces`` (``"name (Class)"``) for the load's one
    warning; ``unsupported_forces="error"`` refuses them instead, all in one
    :class:`ModelError` naming each with its file line.
    """
    if unsupported_forces not in ("warn", "error"):
        raise ModelError(f"unsupported_forces must be 'warn' or 'error', got {unsupported_forces!r}")
    doc = _Doc(path)
    root = doc.root
    if root.tag == "OpenSimDocument":
        version = int(root.get("Version", "40000"))
        model_el = root.find("Model")
    elif root.tag == "Model":
        version, model_el = 40000, root
    else:
        raise doc.error(root, "not an OpenSim model file (root must be <OpenSimDocument> or <Model>)")
    if model_el is None:
        raise doc.error(root, "no <Model> element")
    v3 = version < 30500 or model_el.find("Ground") is None and model_el.find("BodySet/objects/Body/Joint") is not None
    not_applied: list[str] = []
    notes: list[str] = []
    frames = _Frames(doc)

    gravity = tuple(doc.floats(model_el, "gravity", 3, [0.0, -9.80665, 0.0]))

    # ---- bodies and frames
    body_els = []
    if not v3:
        g = model_el.find("Ground")
        if g is not None:
            frames.add_body(_component_path(doc, g), GROUND, g)
        else:
            frames.add_body("/ground", GROUND, model_el)
    bset = model_el.find("BodySet/objects")
    for b in (list(bset) if bset is not None else []):
        if b.tag != "Body":
            raise doc.error(b, f"unsupported body type {b.tag}")
        nm = b.get("name")
        if v3 and nm == "ground":
            frames.add_body("/bodyset/ground", GROUND, b)
            frames.by_name.setdefault("ground", [])
            continue
        frames.add_body(_component_path(doc, b), nm, b)
        body_els.append(b)
    for el in model_el.iter("PhysicalOffsetFrame"):
        frames.add_offset(el)

    bodies = {}
    for b in body_els:
        nm = b.get("name")
        if not nm:
            raise doc.error(b, "body without a name")
        if nm in bodies or nm == GROUND:
            raise doc.error(b, f"duplicate body name {nm!r}")
        mass = doc.number(b, "mass", required=True)
        com = doc.floats(b, "mass_center", 3, [0.0, 0.0, 0.0])
        if b.find("inertia") is not None:
            inertia = doc.floats(b, "inertia", 6, required=True)
        else:  # 3.x: separate elements
            inertia = [doc.number(b, f"inertia_{k}", 0.0) for k in ("xx", "yy", "zz", "xy", "xz", "yz")]
        if mass < 0:
            raise doc.error(b, f"negative mass {mass}")
        bodies[nm] = Body(nm, mass, tuple(com), tuple(inertia))

    # ---- joints (4.x: JointSet; 3.x: nested in the child body)
    joint_els = []
    if v3:
        for b in (list(bset) if bset is not None else []):
            for jw in b.findall("Joint"):
                joint_els += [(j, b.get("name")) for j in jw]
    else:
        jset = model_el.find("JointSet/objects")
        joint_els = [(j, None) for j in (list(jset) if jset is not None else [])]

    joints, coord_order, coord_owner = [], [], {}
    body_order = []
    for jel, child3 in joint_els:
        jname = jel.get("name") or ""
        kind = _JOINT_KIND.get(jel.tag)
        if kind is None:
            raise doc.error(jel, f"unsupported joint type {jel.tag} (supported: {', '.join(_JOINT_KIND)})")
        jpath = _component_path(doc, jel)
        if v3:
            if doc.flag(jel, "reverse"):
                raise doc.error(jel, "reversed joints are not supported")
            parent = doc.text(jel, "parent_body", required=True)
            parent = GROUND if parent == "ground" else parent
            child = child3
            pf = Frame(tuple(doc.floats(jel, "location_in_parent", 3, [0.0] * 3)),
                       tuple(doc.floats(jel, "orientation_in_parent", 3, [0.0] * 3)))
            cf = Frame(tuple(doc.floats(jel, "location", 3, [0.0] * 3)),
                       tuple(doc.floats(jel, "orientation", 3, [0.0] * 3)))
            cels = jel.findall("CoordinateSet/objects/Coordinate")
        else:
            sockets = {}
            for s in ("parent_frame", "child_frame"):
                ref = doc.text(jel, f"socket_{s}") or doc.text(jel, s)  # 4.0 betas used the bare name
                if ref is None:
                    raise doc.error(jel, f"missing socket_{s}")
                sel = jel.find(f"socket_{s}")
                sockets[s] = frames.lookup(ref, jpath, sel if sel is not None else jel)
            parent, pf = frames.frame_of(sockets["parent_frame"])
            child, cf = frames.frame_of(sockets["child_frame"])
            cels = jel.findall("coordinates/Coordinate")
        for role, bname in (("parent", parent), ("child", child)):
            if bname != GROUND and bname not in bodies:
                raise doc.error(jel, f"{role} body {bname!r} does not exist")
        if child == GROUND:
            raise doc.error(jel, "ground is the child of this joint (reversed joints are not supported)")
        coords = [_coordinate(doc, c, not_applied, strict) for c in cels]
        for c, cel in zip(coords, cels):
            if c.name in coord_owner:
                raise doc.error(cel, f"coordinate {c.name!r} already defined by joint {coord_owner[c.name]!r}")
            coord_owner[c.name] = jname
            coord_order.append(c.name)
        if kind == "custom":
            st = jel.find("SpatialTransform")
            if st is None:
                raise doc.error(jel, "CustomJoint without a SpatialTransform")
            tas = {t.get("name"): t for t in st.findall("TransformAxis")}
            comps = []
            for k, label in enumerate(["rotation1", "rotation2", "rotation3", "translation1", "translation2", "translation3"]):
                t = tas.get(label)
                if t is None:
                    comps.append((np.eye(3)[k % 3], fn.Constant(0.0), ()))
                    continue
                cn = tuple((doc.text(t, "coordinates") or "").split())
                for n in cn:
                    if n not in [c.name for c in coords]:
                        raise doc.error(t, f"unknown coordinate {n!r} (joint {jname!r} has "
                                           f"{', '.join(c.name for c in coords) or 'none'})")
                fel = _function_element(doc, t)
                f = _function(doc, fel) if fel is not None else (fn.Linear() if len(cn) == 1 else fn.Constant(0.0))
                if len(cn) > 1:
                    raise doc.error(t, "a TransformAxis of several coordinates is not supported")
                if not cn and not isinstance(f, fn.Constant):
                    # a function of no coordinate is evaluated at 0 by OpenSim
                    f = fn.Constant(_eval_at_zero(f))
                axis = doc.floats(t, "axis", 3, required=True)
                if np.linalg.norm(axis) < 1e-12:
                    raise doc.error(t, "zero axis")
                comps.append((axis, f, cn))
            rot_axes = _independent_axes([c[0] for c in comps[:3]], [bool(c[2]) for c in comps[:3]])
            tra_axes = _independent_axes([c[0] for c in comps[3:]], [bool(c[2]) for c in comps[3:]])
            axes = rot_axes + tra_axes
            tas_out = [TransformAxis(tuple(axes[k]), comps[k][1], comps[k][2]) for k in range(6)]
            joints.append(Joint(jname, "custom", parent, child, pf, cf, coords,
                                rotations=tas_out[:3], translations=tas_out[3:]))
        else:
            if len(coords) != _JOINT_NDOF[kind]:
                raise doc.error(jel, f"{jel.tag} needs {_JOINT_NDOF[kind]} coordinates, got {len(coords)}")
            if jel.tag == "BallJoint" or jel.tag == "FreeJoint":
                notes.append(f"joint {jname!r} ({jel.tag}): OpenSim's speeds are angular velocities, ours are angle rates")
            joints.append(Joint(jname, kind, parent, child, pf, cf, coords))
        body_order.append(child)

    # ---- constraints
    couplers = []
    cset = model_el.find("ConstraintSet/objects")
    for c in (list(cset) if cset is not None else []):
        enforced = doc.flag(c, "isEnforced", True) and not doc.flag(c, "isDisabled", False)
        name = c.get("name") or c.tag
        if c.tag == "CoordinateCouplerConstraint":
            if not enforced:
                notes.append(f"constraint {name!r} is not enforced in the file (ignored, as in OpenSim)")
                continue
            indep = (doc.text(c, "independent_coordinate_names") or "").split()
            dep = doc.text(c, "dependent_coordinate_name")
            if not indep or dep is None:
                raise doc.error(c, "needs independent_coordinate_names and dependent_coordinate_name")
            for n in indep + [dep]:
                if n not in coord_owner:
                    raise doc.error(c, f"unknown coordinate {n!r}")
            fel = _function_element(doc, c, "coupled_coordinates_function")
            if fel is None:
                raise doc.error(c, "missing coupled_coordinates_function")
            if len(indep) != 1:
                raise doc.error(c, "couplers of several independent coordinates are not supported")
            f = _function(doc, fel)
            scale = doc.number(c, "scale_factor", 1.0)
            if scale != 1.0:
                f = fn.Multiplier(f, scale)
            couplers.append(Coupler(name, dep, indep, f))
        elif enforced:
            msg = f"constraint {name!r} ({c.tag}) is not supported"
            if strict:
                raise doc.error(c, msg + " and would change the dynamics (disable it in the file, or strict=False)")
            not_applied.append(msg + " (ignored: the dynamics differ from OpenSim's)")
        else:
            notes.append(f"constraint {name!r} ({c.tag}) is disabled in the file")

    # ---- forces
    muscles = []
    fset = model_el.find("ForceSet/objects")
    actuators, coordinate_actuators, actuator_order = [], [], []
    dropped = []  # (element, "name (Class)", why): acting in OpenSim, not here
    modelled = set(supported_muscle_classes())
    for f in (list(fset) if fset is not None else []):
        name = f.get("name") or f.tag
        applies = doc.flag(f, "appliesForce", True) and not doc.flag(f, "isDisabled", False)
        gp = f.find("GeometryPath")
        if gp is not None and f.find("max_isometric_force") is not None:
            muscles.append(_muscle(doc, f, gp, frames, coord_owner, applies))
            if applies and f.tag not in modelled:
                dropped.append((f, f"{name} ({f.tag})", "muscle class without a force model (path and mass loaded, "
                                                        f"no tension; modelled: {', '.join(sorted(modelled))})"))
            actuator_order.append(name)
        elif f.tag == "CoordinateActuator":
            _coordinate_actuator(doc, f, coord_owner, applies, coordinate_actuators, actuator_order, notes)
        elif f.tag in _ACTUATORS:
            actuators.append(name)
        elif not applies:
            notes.append(f"force {name!r} ({f.tag}) is disabled in the file")
        elif f.tag in _PASSIVE_FORCES or gp is not None:
            dropped.append((f, f"{name} ({f.tag})", f"{_FORCE_KINDS.get(f.tag, 'force')}, not supported"))
        else:
            dropped.append((f, f"{name} ({f.tag})", "unknown force type"))
    if dropped and unsupported_forces == "error":
        raise ModelError(f"{doc.path}: {len(dropped)} force(s) act in OpenSim but cannot be modelled here (their "
                         "omission changes the dynamics; unsupported_forces='warn' loads without them):\n  - "
                         + "\n  - ".join(f"{what}: {why} (line {doc.lines.get(el, '?')})" for el, what, why in dropped))
    if dropped:
        not_applied.append(f"{len(dropped)} force(s) not modelled, the dynamics differ from OpenSim's: "
                           + "; ".join(f"{what}: {why}" for _, what, why in dropped))
    if actuators:
        not_applied.append(f"{len(actuators)} actuators not loaded (no force without controls): {', '.join(actuators)}")

    # ---- wrap objects (on bodies, ground and offset frames)
    wraps = []
    for ws in model_el.iter("WrapObjectSet"):
        owner = doc.parent.get(ws)
        opath = _component_path(doc, owner)
        if opath not in frames.entries:
            continue
        body, R, p, _ = frames.resolve(opath)
        for w in (ws.find("objects") if ws.find("objects") is not None else []):
            t = doc.floats(w, "translation", 3, [0.0] * 3)
            r = doc.floats(w, "xyz_body_rotation", 3, [0.0] * 3)
            Rw = R @ _euler(r)
            props = {}
            for c in w:
                if len(c) == 0 and c.text and c.tag not in ("translation", "xyz_body_rotation", "quadrant", "active"):
                    try:
                        vals = tuple(float(x) for x in c.text.split())
                    except ValueError:
                        continue
                    props[c.tag] = vals[0] if len(vals) == 1 else vals
            wraps.append(WrapObject(w.get("name"), w.tag, body, tuple(R @ np.asarray(t) + p), _rot_to_xyz(Rw),
                                    doc.text(w, "quadrant", "all"), doc.flag(w, "active", True), props))
    # wrap objects and PathWraps are only listed here; load_osim decides which it applies and reports the rest

    # ---- other model parts we do not represent
    for tag, what in (("ContactGeometrySet", "contact geometry"), ("ControllerSet", "controllers"),
                      ("ProbeSet", "probes"), ("ComponentSet", "components")):
        objs = model_el.find(f"{tag}/objects")
        if objs is not None and len(objs):
            notes.append(f"{len(objs)} {what} ignored: {', '.join(o.get('name') or o.tag for o in objs)}")
    comps = model_el.find("components")
    if comps is not None:
        other = [c for c in comps if c.tag != "PhysicalOffsetFrame"]
        if other:
            listed = ", ".join(f"{c.get('name')} ({c.tag})" for c in other)
            not_applied.append(f"components ignored: {listed}")

    # bodies in JointSet child order so that coordinates come out in CoordinateSet order
    ordered = [bodies[n] for n in body_order if n in bodies]
    missing = [n for n in bodies if n not in body_order]
    if missing:
        raise doc.error(model_el.find("BodySet"), f"bodies without a joint: {', '.join(missing)}")
    return OsimDocument(doc.path, model_el.get("name", ""), version, gravity, ordered, joints, couplers, muscles,
                        wraps, coord_order, not_applied, notes, [what for _, what, _ in dropped], coordinate_actuators,
                        actuator_order)


def _eval_at_zero(f):
    pp = fn._as_piecewise(f) if not isinstance(f, (fn.Multiplier, fn.Product)) else None
    if pp is None:
        scale, factors = fn.flatten(f, 1)
        return scale * math.prod(_eval_pp(p, 0.0) for p, _ in factors)
    return _eval_pp(pp, 0.0)


def _eval_pp(pp, x):
    seg = int(np.sum(x >= np.asarray(pp.breaks, float)))
    u = x - pp.anchors[seg]
    return float(sum(c * u**k for k, c in enumerate(pp.coeffs[seg])))


def _point_frame(doc, el, frames, owner):
    ref = doc.text(el, "socket_parent_frame") or doc.text(el, "body")
    if ref is None:
        raise doc.error(el, "path point without socket_parent_frame (or 3.x <body>)")
    fpath = frames.lookup(ref, owner, el)
    body, R, p, _ = frames.resolve(fpath)
    return body, R, p


def _coord_ref(doc, el, tags, coord_owner):
    for tag in tags:
        ref = doc.text(el, tag)
        if ref is not None:
            name = ref.rstrip("/").split("/")[-1]
            if name not in coord_owner:
                raise doc.error(el, f"unknown coordinate {ref!r}")
            return name
    raise doc.error(el, f"missing <{tags[0]}>")


def _muscle(doc, f, gp, frames, coord_owner, applies):
    name = f.get("name")
    pts = []
    pset = gp.find("PathPointSet/objects")
    for el in (list(pset) if pset is not None else []):
        owner = _component_path(doc, el)
        body, R, p = _point_frame(doc, el, frames, owner)
        if el.tag == "PathPoint":
            loc = R @ np.asarray(doc.floats(el, "location", 3, required=True)) + p
            pts.append(PathPoint(body, tuple(float(v) for v in loc)))
        elif el.tag == "ConditionalPathPoint":
            loc = R @ np.asarray(doc.floats(el, "location", 3, required=True)) + p
            c = _coord_ref(doc, el, ("socket_coordinate", "coordinate"), coord_owner)
            rng = doc.floats(el, "range", 2, required=True)
            pts.append(ConditionalPathPoint(body, tuple(float(v) for v in loc), c, tuple(rng)))
        elif el.tag == "MovingPathPoint":
            fs, cs = [], []
            for ax in "xyz":
                holder = el.find(f"{ax}_location")
                if holder is None:  # before OpenSim 3.0
                    holder = el.find(f"{ax.upper()}Attachment")
                # OpenSim's defaults: no function is Constant(0); no coordinate evaluates at 0
                fs.append(_function(doc, holder[0]) if holder is not None and len(holder) else None)
                tags = (f"socket_{ax}_coordinate", f"{ax}_coordinate")
                has = any((doc.text(el, t) or "").strip() for t in tags)
                cs.append(_coord_ref(doc, el, tags, coord_owner) if has else None)
            pts.append(MovingPathPoint(body, tuple(fs), tuple(cs), tuple(map(tuple, R)), tuple(p)))
        else:
            raise doc.error(el, f"unsupported path point type {el.tag}")
    if len(pts) < 2:
        raise doc.error(gp, f"muscle {name!r} needs at least two path points, got {len(pts)}")
    wraps = []
    wset = gp.find("PathWrapSet/objects")
    for w in (list(wset) if wset is not None else []):
        wraps.append(PathWrap(doc.text(w, "wrap_object", ""), doc.text(w, "method", "hybrid"),
                              tuple(int(v) for v in doc.floats(w, "range", 2, [-1, -1]))))
    fixed = {"max_isometric_force", "optimal_fiber_length", "tendon_slack_length", "pennation_angle_at_optimal"}
    params = {"type": f.tag}
    for c in f:
        if c.tag not in fixed and len(c) == 0 and c.text:
            try:
                params[c.tag] = float(c.text)
            except ValueError:
                pass
    _muscle_model_properties(doc, f, params, fixed)
    return OsimMuscle(
        name, f.tag, tuple(pts), tuple(wraps),
        doc.number(f, "max_isometric_force", required=True),
        doc.number(f, "optimal_fiber_length", 0.1),
        doc.number(f, "tendon_slack_length", 0.1),
        doc.number(f, "pennation_angle_at_optimal", 0.0),
        applies, params,
    )


def _coordinate_actuator(doc, f, coord_owner, applies, out, order, notes):
    """A CoordinateActuator: an ideal generalized force ``optimal_force · u`` (OpenSim's defaults:
    optimal_force 1, controls unbounded); appended to ``out`` and ``order`` unless disabled."""
    name = f.get("name") or f.tag
    if not applies:
        notes.append(f"force {name!r} (CoordinateActuator) is disabled in the file")
        return
    coord = _coord_ref(doc, f, ("coordinate", "socket_coordinate"), coord_owner)
    bounds = []
    for tag, default in (("min_control", -math.inf), ("max_control", math.inf)):
        t = (doc.text(f, tag) or "").strip()
        try:  # OpenSim writes the unbounded defaults as -Inf / Inf
            bounds.append(float(t) if t else default)
        except ValueError:
            raise doc.error(f.find(tag), f"<{tag}> is not a number: {t!r}") from None
    out.append(CoordinateActuator(name, coord, doc.number(f, "optimal_force", 1.0), *bounds))
    order.append(name)


def _leaf_value(text):
    """A non-numeric leaf property: ``true``/``false`` as bool, else the stripped string; empty → None."""
    t = (text or "").strip()
    if not t:
        return None  # an empty optional property (OpenSim: unset, the model computes it)
    if t.lower() in ("true", "false"):
        return t.lower() == "true"
    return t


def _property_object(doc, el):
    """A nested property of a muscle: a function spec, or a dict of its properties with ``"type"``."""
    kids = list(el)
    funcs = [c for c in kids if c.tag in _FUNCTION_TAGS]
    if el.tag in _FUNCTION_TAGS or (len(kids) == 1 and funcs):
        fel = el if el.tag in _FUNCTION_TAGS else funcs[0]
        try:
            return _function(doc, fel)
        except ModelError as e:  # kept for the muscle model to report; loading is unchanged
            return {"type": fel.tag, "error": str(e)}
    if len(kids) == 1 and len(kids[0]) and el.get("name") is None:  # <property><ObjectType>…</ObjectType>
        return _property_object(doc, kids[0])
    out = {"type": el.tag}
    for c in kids:
        if len(c):
            out[c.tag] = _property_object(doc, c)
            continue
        try:
            out[c.tag] = float(c.text)
        except (TypeError, ValueError):
            v = _leaf_value(c.text)
            if v is not None:
                out[c.tag] = v
    return out


def _muscle_model_properties(doc, f, params, fixed):
    """Add to ``params`` what the muscle models need beyond the numeric leaves: boolean and string
    properties (``ignore_tendon_compliance``, ``tendon_compliance_dynamics_mode`` …) and nested
    property objects (Millard's curves, RigidTendonMuscle's functions, an activation model), each a
    dict of its properties with ``"type"`` (or a function spec). Empty (unset) properties are left out."""
    for c in f:
        if c.tag in fixed or c.tag in params or c.tag == "GeometryPath":
            continue
        if len(c) == 0:
            v = _leaf_value(c.text)
            if v is not None:
                params[c.tag] = v
        else:
            # a function-valued property is written <SimmSpline name="active_force_length_curve"> by
            # OpenSim 4 (or wrapped, <active_force_length_curve><SimmSpline>, by older versions)
            key = c.get("name") if c.tag in _FUNCTION_TAGS and c.get("name") else c.tag
            params[key] = _property_object(doc, c)


# --------------------------------------------------------------- loading
def _point_body(p):
    return p.body


def muscle_masses(document: OsimDocument, muscles, muscle_mass=None, fraction=None,
                  density=MUSCLE_DENSITY, specific_tension=SPECIFIC_TENSION):
    """Per-muscle masses (kg) for the loaded ``muscles`` and the bodies' mass scale.

    Returns ``(masses dict, body_scale dict, info lines)``; see the module
    docstring for the options.
    """
    names = [m.name for m in muscles]
    scale = {b.name: 1.0 for b in document.bodies}
    info = []
    if fraction is not None:
        if muscle_mass is not None:
            raise ModelError("give either muscle_mass or fraction, not both")
        f = float(fraction)
        if not 0.0 <= f < 1.0:
            raise ModelError(f"fraction must lie in [0, 1), got {fraction!r}")
        masses = {n: 0.0 for n in names}
        vol = {m.name: m.max_isometric_force * m.optimal_fiber_length for m in muscles}
        moved, kept = [], []
        for b in document.bodies:
            att = [m.name for m in muscles if any(_point_body(p) == b.name for p in m.path)]
            w = np.array([vol[n] for n in att], float)
            if not att or b.mass == 0 or f == 0.0:
                if att == [] and b.mass > 0:
                    kept.append(b.name)
                continue
            if w.sum() <= 0:
                w = np.ones(len(att))
            share = f * b.mass * w / w.sum()
            for n, s in zip(att, share):
                masses[n] += float(s)
            scale[b.name] = 1.0 - f
            moved.append(f"{b.name} {f * b.mass:.4g} kg -> {len(att)} muscles")
        info.append(("mass split", f"fraction {f:g} of each body's mass moved into its muscles "
                     f"(by F_max*L_opt): {'; '.join(moved) or 'none'}"))
        if kept:
            info.append(("mass kept", f"bodies without loaded muscles keep their mass: {', '.join(kept)}"))
        return masses, scale, info
    if muscle_mass is None:
        return {n: 0.0 for n in names}, scale, info
    if isinstance(muscle_mass, str):
        if muscle_mass != "physiological":
            raise ModelError(f"muscle_mass must be None, a dict, or 'physiological', got {muscle_mass!r}")
        masses = {m.name: float(physiological_mass(m.max_isometric_force, m.optimal_fiber_length, density,
                                                   specific_tension)) for m in muscles}
        info.append(("muscle mass", f"physiological: rho {density:g} kg/m^3 * F_max / sigma {specific_tension:g} Pa * L_opt"))
        return masses, scale, info
    if isinstance(muscle_mass, Mapping):
        unknown = [k for k in muscle_mass if k not in names]
        if unknown:
            raise ModelError(f"muscle_mass names unknown or not loaded muscles: {', '.join(map(str, unknown))}")
        masses = {n: float(muscle_mass.get(n, 0.0)) for n in names}
        info.append(("muscle mass", f"explicit for {len(muscle_mass)} muscles"))
        return masses, scale, info
    raise ModelError(f"muscle_mass must be None, a dict, or 'physiological', got {type(muscle_mass).__name__}")


_WRAP_KINDS = {"WrapCylinder": "cylinder", "WrapSphere": "sphere", "WrapEllipsoid": "ellipsoid"}


def _muscle_wraps(d: OsimDocument, muscles):
    """``({muscle: (MuscleWrap, …)}, [reasons for muscles left unwrapped])``, see :func:`load_osim`."""
    objs = {w.name: w for w in d.wrap_objects}
    surfaces = {}
    out, skipped = {}, []
    for m in muscles:
        used = [(pw, objs.get(pw.wrap_object)) for pw in m.wraps]
        used = [(pw, w) for pw, w in used if w is None or w.active]
        if not used:
            continue
        bad = [f"{pw.wrap_object} ({'missing' if w is None else w.kind})" for pw, w in used
               if w is None or w.kind not in _WRAP_KINDS]
        if bad or len(used) > MAX_WRAPS:
            why = f"unsupported {', '.join(bad)}" if bad else f"{len(used)} wraps (at most {MAX_WRAPS})"
            skipped.append(f"{m.name}: {why}")
            continue
        out[m.name] = tuple(MuscleWrap(_wrap_surface(d, w, surfaces), tuple(pw.range)) for pw, w in used)
    return out, skipped


def _wrap_surface(d: OsimDocument, w, cache):
    """The :class:`WrapSurface` of wrap object ``w`` (one object per name, shared by its muscles)."""
    if w.name in cache:
        return cache[w.name]
    kind = _WRAP_KINDS[w.kind]
    where = f"{d.path}: wrap object {w.name!r} ({w.kind})"
    try:
        if kind == "ellipsoid":
            dims = tuple(float(v) for v in np.atleast_1d(w.properties["dimensions"]))
            surf = WrapSurface(kind, w.body, None, tuple(w.translation), tuple(w.rotation), w.quadrant,
                               name=w.name, dimensions=dims)
        else:
            length = w.properties.get("length", 1.0) if kind == "cylinder" else None  # OpenSim's default 1 m
            surf = WrapSurface(kind, w.body, float(w.properties["radius"]), tuple(w.translation),
                               tuple(w.rotation), w.quadrant, None if length is None else float(length), w.name)
    except (KeyError, TypeError, ValueError) as e:
        raise ModelError(f"{where}: missing or malformed size ({e})") from None
    cache[w.name] = surf
    return surf


def load_osim(path, muscle_mass=None, mass_points: int = 10, *, mass_policy: str = "conserve",
              fraction: float | None = None,
              density: float = MUSCLE_DENSITY, specific_tension: float = SPECIFIC_TENSION,
              strict: bool = True, warn: bool = True, wrap_method: str = "opensim", wrap_forces: str = "opensim",
              unsupported_forces: str = "warn"):
    """Load an OpenSim model file as a musculax :class:`~musculax.Model`.

    Args:
        path: the ``.osim`` file.
        muscle_mass: ``None`` (massless muscles, OpenSim's model), a dict
            ``{muscle: kg}``, or ``"physiological"`` (ρ · F_max/σ · L_opt).
        mass_points: point masses per muscle (METHOD §4).
        mass_policy: ``"conserve"`` (default: the muscles' mass is taken out of the bodies
            along their paths, total mass unchanged; :mod:`musculax.muscles.mass`) or
            ``"added"`` (on top of OpenSim's bodies, which already hold the muscle tissue).
        fraction: move this share of every body's mass into its muscles
            (total mass unchanged); exclusive with ``muscle_mass``.
        density, specific_tension: ρ (kg/m³) and σ (Pa) of ``"physiological"``.
        strict: refuse constraints and prescribed coordinates whose omission changes the motion.
        warn: issue the :class:`OsimWarning` listing what was not applied. Forces the model
            does without are listed whatever ``warn`` says (never dropped silently): the one
            warning is then an :class:`UnsupportedForceWarning`.
        unsupported_forces: ``"warn"`` (default: such forces are left out and named in the
            warning) or ``"error"`` (one :class:`ModelError` naming them all).
        wrap_method: cylinder construction of wrapped muscles, "opensim" (OpenSim 4.6's,
            for parity with the file) or "geodesic" (the true shortest path).
        wrap_forces: how a wrapped muscle's tension acts on the skeleton, "opensim" (as
            OpenSim applies it: along the straight pieces of the path, the tangent points fixed
            on the wrap body; OpenSim's ``computeMomentArm`` and lengthening speed, so that a
            simulation reproduces OpenSim's) or "virtual_work" (τ = −(∂L/∂q)ᵀ T, the exact
            derivative of the path length: energy-consistent; the two differ where OpenSim's
            wrapped path is not an exact shortest path, e.g. up to 2.6e-4 m on arm26's BIClong).

    Wrapping (Type III, exact mode; :func:`musculax.set_wrap_mode` switches
    origin–insertion muscles with one wrap to the learned mode): the active
    WrapCylinders, WrapSpheres and WrapEllipsoids of a muscle's PathWrapSet
    (inactive wrap objects are skipped, as OpenSim does) become its
    :class:`~musculax.model.MuscleWrap` s, in order; several are iterated as
    OpenSim iterates them (up to 8 passes, 0.5 mm). A muscle with any other wrap
    object (torus) keeps its straight path-point path and is listed as not applied.

    Coordinates are OpenSim's (rad, m); ``model.coordinate_names`` is the
    CoordinateSet order minus coupled (dependent) coordinates, locked ones
    are removed too.
    """
    check_policy(mass_policy)
    if fraction is not None and mass_policy != "conserve":
        raise ModelError(f"fraction={fraction!r} moves body mass into the muscles (it conserves by construction); "
                         f"mass_policy={mass_policy!r} does not apply to it")
    d = parse_osim(path, strict=strict, unsupported_forces=unsupported_forces)
    # wrapping is decided here (parse_osim only lists it): see _muscle_wraps
    not_applied = list(d.not_applied)
    loadable = list(d.muscles)
    wraps_of, unwrapped = _muscle_wraps(d, loadable)
    if unwrapped:
        not_applied.append("wrapping not yet applied (straight path-point path used): " + "; ".join(unwrapped))
    masses, scale, info = muscle_masses(d, loadable, muscle_mass, fraction, density, specific_tension)
    b = ModelBuilder(gravity=d.gravity, name=d.name, allow_degenerate_bodies=True, wrap_method=wrap_method,
                     wrap_forces=wrap_forces)
    for body in d.bodies:
        s = scale[body.name]
        if s != 1.0:
            body = dataclasses.replace(body, mass=body.mass * s, inertia=tuple(s * v for v in body.inertia))
        b.add_body(body)
    for j in d.joints:
        b.add_joint(j)
    for c in d.couplers:
        b.add_coupler(c)
    for ca in d.coordinate_actuators:
        b.add_coordinate_actuator(ca)
    b.actuator_order = list(d.actuator_order)
    for m in loadable:
        b.add_muscle(Muscle(
            m.name, list(m.path), mass=masses[m.name], mass_points=mass_points,
            max_isometric_force=m.max_isometric_force, optimal_fiber_length=m.optimal_fiber_length,
            tendon_slack_length=m.tendon_slack_length, pennation_angle=m.pennation_angle,
            params=dict(m.params, applies_force=m.applies_force), wraps=wraps_of.get(m.name, ()),
        ))
    b.info = [("source", f"{d.path} (OpenSim {d.version})")] + info
    if not_applied:
        b.info.append(("not applied", " | ".join(not_applied)))
    for n in d.notes:
        b.info.append(("note", n))
    try:
        model = b.build()
    except ModelError as e:
        raise ModelError(f"{d.path}: {e}") from None
    if fraction is None and any(v > 0 for v in masses.values()):
        if mass_policy == "conserve":
            model = conserve_body_mass(model, d.path)
        else:
            model = dataclasses.replace(model, info=model.info + (
                ("mass policy", "added: muscle mass on top of OpenSim's bodies (total mass grows)"),))
    if d.unsupported_forces:  # never silent: the dynamics differ from OpenSim's
        shown = not_applied if warn else [n for n in not_applied if "force(s) not modelled" in n]
        warnings.warn(UnsupportedForceWarning(f"{d.path}: not applied:\n  - " + "\n  - ".join(shown)), stacklevel=2)
    elif warn and not_applied:
        warnings.warn(OsimWarning(f"{d.path}: not applied:\n  - " + "\n  - ".join(not_applied)), stacklevel=2)
    return model
