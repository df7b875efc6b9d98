"""A small test bench for Type III muscles (ours): a two-segment arm with one wrapping muscle.

Universal shoulder (coordinates ``sh_x``, ``sh_y``) from the ground to a 2 kg humerus,
revolute elbow (``el``, about z, 0.3 m below the shoulder) to a 1 kg forearm. A
triceps-like muscle runs from the ground (body A) over a surface on the humerus
(body B) at the elbow to the olecranon on the forearm (body C), so all three
bodies differ; it wraps for elbow angles of roughly 1.2–2.3 rad. A straight
0.2 kg biceps-like muscle (K = 4) rides along. Used by the wrapping tests,
``experiments/wrap_runtime.py`` and ``benchmarks/bench_wrapping.py``.
"""

from __future__ import annotations

from ..paths.wrapped import set_wrap_mode
from ..model import Body, Coordinate, Frame, Joint, ModelBuilder, Muscle, WrapSurface

#: surface sizes (m) of the test bench
SURFACES = {
    "cylinder": dict(radius=0.02, length=0.1),
    "sphere": dict(radius=0.02),
    "ellipsoid": dict(dimensions=(0.03, 0.02, 0.025)),
}


def wrap_arm(kind: str = "cylinder", mode: str = "exact", *, method: str = "geodesic", via: bool = False,
             wrap: bool = True, radius: float | None = None, muscle_mass: float = 0.3):
    """Build the bench.

    Args:
      kind: "cylinder", "sphere" or "ellipsoid" (sizes in :data:`SURFACES`).
      mode: "exact" or "learned" (:func:`musculax.set_wrap_mode`, default networks).
      method: cylinder construction, "geodesic" or "opensim".
      via: add a humeral path point (a Type II path with a wrapped segment).
      wrap: False drops the surface (same path, for comparisons).
      radius: override the surface radius (m), e.g. to leave a network's box.
      muscle_mass: the wrapping muscle's mass (kg), K = 10 mass points.
    """
    b = ModelBuilder(gravity=(0.0, -9.81, 0.0), wrap_method=method)
    b.add_body(Body("hum", 2.0, (0, -0.15, 0), (0.02, 0.002, 0.02, 0, 0, 0)))
    b.add_body(Body("ulna", 1.0, (0, -0.12, 0), (0.01, 0.001, 0.01, 0, 0, 0)))
    b.add_joint(Joint("sh", "universal", "ground", "hum",
                      coordinates=[Coordinate("sh_x", range=(-2, 2)), Coordinate("sh_y", range=(-2, 2))]))
    b.add_joint(Joint("el", "revolute", "hum", "ulna", parent_frame=Frame((0, -0.3, 0), (0, 0, 0)),
                      coordinates=[Coordinate("el", range=(-0.2, 2.5))], axis=(0, 0, 1)))
    size = dict(SURFACES[kind])
    if radius is not None:
        size["radius"] = radius
    surf = WrapSurface(kind, "hum", translation=(0, -0.3, 0), rotation=(0.0, 0.0, 0.1), **size)
    pts = ([("ground", (-0.05, 0.0, 0.01))] + ([("hum", (-0.03, -0.1, 0.0))] if via else [])
           + [("ulna", (-0.035, 0.0, 0.005))])
    b.add_muscle(Muscle("tri", pts, mass=muscle_mass, mass_points=10, wraps=[surf] if wrap else []))
    b.add_muscle(Muscle("bic", [("hum", (0.03, -0.05, 0.0)), ("ulna", (0.02, -0.05, 0.0))], mass=0.2,
                        mass_points=4))
    model = b.build()
    if mode == "learned":

        model = set_wrap_mode(model, "learned")
    return model
