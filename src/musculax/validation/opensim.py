"""Getting OpenSim's numbers for the same model and state (recipes of OPENSIM-ORACLE.md)."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def coordinate_mobility_map(osim_model, state, coordinate_names):
    """Permutation ``P`` (nu, nc) with ``u = P q̇_all``: OpenSim's mobilities vs coordinates.

    Found by setting one coordinate speed to 1 and the others to 0 and reading
    ``state.getU()``. Raises ValueError if a coordinate drives other than exactly
    one mobility (quaternion joints, where speeds are not coordinate rates).
    """
    cs = osim_model.getCoordinateSet()
    nu = state.getNU()
    P = np.zeros((nu, len(coordinate_names)))
    for j, c in enumerate(coordinate_names):
        for k in range(cs.getSize()):
            cs.get(k).setSpeedValue(state, 0.0)
        cs.get(c).setSpeedValue(state, 1.0)
        u = np.array([state.getU().get(i) for i in range(nu)])
        if np.count_nonzero(u) != 1:
            raise ValueError(f"coordinate {c!r} drives {np.count_nonzero(u)} mobilities, expected exactly one")
        P[int(np.argmax(np.abs(u))), j] = 1.0
    return P


def run_inverse_dynamics_tool(model_path, motion, out_dir, name="opensim_id.sto", lowpass=-1.0):
    """Run OpenSim's InverseDynamicsTool with muscles excluded; returns the output as a Storage.

    ``lowpass`` is the cut-off in Hz (OpenSim's −1: no filter).
    """
    import opensim as osim

    from ..io import read_storage

    tool = osim.InverseDynamicsTool()
    tool.setModelFileName(str(model_path))
    tool.setCoordinatesFileName(str(motion))
    tool.setLowpassCutoffFrequency(lowpass)
    excluded = osim.ArrayStr()
    excluded.append("Muscles")
    tool.setExcludedForces(excluded)
    tool.setResultsDir(str(out_dir))
    tool.setOutputGenForceFileName(name)
    if not tool.run():
        raise RuntimeError(f"OpenSim's InverseDynamicsTool failed on {model_path} with {motion}")
    return read_storage(Path(out_dir) / name)
