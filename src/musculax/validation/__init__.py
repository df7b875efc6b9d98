"""Helpers for comparing against OpenSim 4.6 in tests, benchmarks and experiments.

OpenSim is imported lazily inside each function: it is a validation
dependency (the ``test`` extra), never one of the simulator core.
"""

from .opensim import coordinate_mobility_map, run_inverse_dynamics_tool  # noqa: F401
