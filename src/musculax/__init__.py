"""musculax: differentiable musculoskeletal simulation with inertial musculotendons.

Pipeline: ``kinematics`` → ``paths`` (path points, mass points) → ``dynamics``
→ ``integrators``. A :class:`Model` is a static pytree; every algorithm is a
pure JAX function of ``(model, state…)``; one evaluation fills a :class:`Data`
record stage by stage (:mod:`musculax.pipeline`: ``fwd_position`` → ``fwd_velocity``
→ ``fwd_actuation`` → ``fwd_acceleration``). Float64 is enabled on import.
"""

import jax as _jax

from .cache import apply_xla_defaults as _apply_xla_defaults

_apply_xla_defaults()  # before anything starts JAX's backend (XLA reads its flags then)
_jax.config.update("jax_enable_x64", True)

from .errors import ModelError, MotionError  # noqa: E402
from .model import (  # noqa: E402
    Body,
    ConditionalPathPoint,
    Coordinate,
    Coupler,
    Frame,
    Joint,
    Model,
    ModelBuilder,
    MovingPathPoint,
    Muscle,
    MuscleWrap,
    PathPoint,
    WrapSurface,
    build_model,
)
from .joints import TransformAxis  # noqa: E402
from .joints.functions import (  # noqa: E402
    Constant,
    CubicSpline,
    Linear,
    Multiplier,
    PiecewisePolynomial,
    Polynomial,
    Product,
    SimmSpline,
)
from .kinematics import Kinematics, body_transforms, forward_kinematics  # noqa: E402
from .paths import (  # noqa: E402
    length_jacobian,
    lengths_and_moment_arms,
    mass_point_positions,
    moment_arms,
    muscle_lengths,
)
from .paths.wrapped import WrapRangeWarning, reset_wrap_warnings, set_wrap_mode  # noqa: E402
from .dynamics import (  # noqa: E402
    bias_force,
    forward_dynamics,
    inverse_dynamics,
    kinetic_energy,
    mass_matrix,
    muscle_generalized_forces,
    potential_energy,
    total_energy,
)
from .dynamics.motion import inverse_dynamics_motion  # noqa: E402
from .data import Data, make_data  # noqa: E402
from .pipeline import forward, fwd_acceleration, fwd_actuation, fwd_position, fwd_velocity  # noqa: E402
from .integrators import State, Trajectory, derivative, initial_state, simulate  # noqa: E402
from .integrators.controls import ControlWarning  # noqa: E402
from .actuators import CoordinateActuator  # noqa: E402
from . import batch  # noqa: E402
from .batch import simulate_batch  # noqa: E402
from .cache import enable_compilation_cache, release_compiled  # noqa: E402
from . import models  # noqa: E402
from . import io  # noqa: E402
from .io import load_osim  # noqa: E402

__version__ = "0.1.0"

__all__ = [
    "ControlWarning", "CoordinateActuator", "Data", "batch", "derivative", "initial_state", "enable_compilation_cache", "release_compiled", "forward", "fwd_acceleration", "fwd_actuation",
    "fwd_position", "fwd_velocity", "make_data", "simulate_batch",
    "Body", "ConditionalPathPoint", "Constant", "Coordinate", "Coupler", "CubicSpline", "Frame", "Joint", "Kinematics",
    "Linear", "Model", "ModelBuilder", "ModelError", "MotionError", "MovingPathPoint", "Multiplier", "Muscle",
    "MuscleWrap", "PathPoint", "PiecewisePolynomial", "Polynomial", "Product", "SimmSpline", "State", "Trajectory",
    "TransformAxis", "bias_force", "body_transforms", "build_model", "forward_dynamics",
    "forward_kinematics", "inverse_dynamics", "inverse_dynamics_motion", "io", "kinetic_energy", "length_jacobian", "load_osim",
    "mass_matrix", "mass_point_positions", "lengths_and_moment_arms", "models", "moment_arms", "muscle_generalized_forces",
    "muscle_lengths", "potential_energy", "reset_wrap_warnings", "set_wrap_mode", "simulate", "total_energy",
    "WrapRangeWarning", "WrapSurface",
]
