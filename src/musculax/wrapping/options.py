"""Options of wrapped (Type III) muscles, shared by the model builder and the path code (no imports)."""

WRAP_KINDS = ("cylinder", "sphere", "ellipsoid")
#: wraps per muscle (each adds two nodes to the path and one surface evaluation per pass)
MAX_WRAPS = 8
WRAP_METHODS = ("geodesic", "opensim")
#: how a wrapped muscle's tension acts on the skeleton: "virtual_work", τ = −(∂L/∂q)ᵀ T (METHOD §6, the
#: exact derivative of the path length), or "opensim", along the straight pieces of the path with the
#: tangent points held fixed on the wrap body, as OpenSim's GeometryPath applies it (its moment arms and
#: lengthening speed); the two agree where the wrapped path is an exact shortest path
WRAP_FORCES = ("virtual_work", "opensim")
#: how a Type III muscle's mass points are computed: the wrapping library itself ("exact", Jacobians
#: by autodiff) or a learned network (METHOD §5.3, analytic J_base / J_ori / J_ins composition)
WRAP_MODES = ("exact", "learned")
#: what the learned mode does with inputs outside a network's training box (supplement §3)
OUT_OF_RANGE_POLICIES = ("warn", "fallback", "ignore")


def wrap_groups(groups: dict) -> tuple:
    """``((kinds, quadrants, mode, muscle indices), …)`` from ``{(kinds, quadrants, mode): [indices]}``, in a
    fixed order (a quadrant None, traced, sorts first)."""
    key = lambda kv: (kv[0][0], tuple("" if q is None else q for q in kv[0][1]), kv[0][2])  # noqa: E731
    return tuple((k, q, md, tuple(ix)) for (k, q, md), ix in sorted(groups.items(), key=key))
