"""File formats: OpenSim models (:mod:`.osim`) and Storage motion files (:mod:`.storage`)."""

from .osim import OsimWarning, UnsupportedForceWarning, load_osim, parse_osim  # noqa: F401
from .storage import (  # noqa: F401
    Storage,
    coordinate_motion_types,
    read_motion,
    read_storage,
    write_motion,
    write_storage,
)
