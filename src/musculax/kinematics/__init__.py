"""Forward kinematics in reduced coordinates (METHOD §3).

Two stages fill a :class:`Kinematics` record. :func:`kinematics_position` gives every body's
world transform and the Jacobian block ``J_i`` of ``φ_m = J_mq q̇``; :func:`kinematics_velocity`
adds the twists ``φ_i = J_i q̇`` (body coordinates) and ``J̇_i q̇``. Joint-local quantities are
computed for all joints at once; the tree is then swept level by level (bodies of equal depth
together), so the trace grows with the tree depth, not the body count.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from .. import spatial
from ..joints import joint_bias, joint_transform
from ..joints.functions import evaluate_position, evaluate_rates
from ..packing import model_function


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Kinematics:
    """Kinematic quantities of all bodies (nb bodies, ground first).

    Position stage: ``R`` (nb,3,3) and ``p`` (nb,3) body → world; ``jac`` (nb,6,nq) with
    ``twist = jac @ q̇``; ``q_all`` (nf,) all coordinates and ``jac_all`` (nf,nq) ``= ∂q_all/∂q``;
    ``inv_R`` (nb,3,3), ``inv_p`` (nb,3) the transform ``T_i⁻¹`` whose adjoint maps a parent twist to child
    coordinates, ``sq`` (nb,6,nq) the joint's own twist Jacobian and ``joint_s`` (nb,6,6) the joints' motion
    subspaces, kept for the velocity stage.
    Velocity stage (``None`` before it): ``twist`` (nb,6) ``(ω, ν)`` in body coordinates;
    ``bias`` (nb,6) ``= J̇_mq q̇``; ``qd_all`` (nf,); ``qdd_all`` (nf,) ``q̈_all`` at ``q̈ = 0``
    (the last two serve path points that move with dependent coordinates).
    """

    R: jax.Array
    p: jax.Array
    jac: jax.Array
    q_all: jax.Array
    jac_all: jax.Array
    inv_R: jax.Array
    inv_p: jax.Array
    sq: jax.Array
    joint_s: jax.Array
    twist: jax.Array | None = None
    bias: jax.Array | None = None
    qd_all: jax.Array | None = None
    qdd_all: jax.Array | None = None


def coordinates_all(model, q, qd=None):
    """All coordinates (independent, dependent, locked) from the independent ones.

    Returns ``(q_all, J_all_q, qd_all, qdd_all_bias)``: (nf,), (nf, nq), (nf,),
    (nf,) where the last is d²q_all/dt² at q̈ = 0. Without couplers or locked
    coordinates this is the identity, and no table is evaluated.
    """
    qd = jnp.zeros_like(q) if qd is None else qd
    if not model.coupled:
        return q, jnp.eye(model.nq, dtype=q.dtype), qd, jnp.zeros_like(q)
    q0 = q
    if model.nq == 0:  # the table reads one dummy input
        q, qd = jnp.zeros(1, q.dtype), jnp.zeros(1, q.dtype)
    y, jac = evaluate_position(model.coordinate_map, q)
    _, yd, ydd = evaluate_rates(model.coordinate_map, q, qd, jnp.zeros_like(q))
    return y, jac[:, : model.nq].astype(q0.dtype), yd, ydd


def _coordinate_rates(model, q, qd):
    """``(q̇_all, q̈_all at q̈ = 0)`` (nf,) each (velocity stage; no Jacobian formed)."""
    if not model.coupled:
        return qd, jnp.zeros_like(qd)
    if model.nq == 0:
        q, qd = jnp.zeros(1, q.dtype), jnp.zeros(1, q.dtype)
    _, yd, ydd = evaluate_rates(model.coordinate_map, q, qd, jnp.zeros_like(q))
    return yd, ydd


def _coordinates_position(model, q):
    if not model.coupled:
        return q, jnp.eye(model.nq, dtype=q.dtype)
    qq = jnp.zeros(1, q.dtype) if model.nq == 0 else q
    y, jac = evaluate_position(model.coordinate_map, qq)
    return y, jac[:, : model.nq]


_UNROLL_DEPTH = 8


def _level_tables(model):
    """Static (depth, width) tables of body indices per level and their parents, padded with nb."""
    nb, levels = model.nb, model.levels
    width = max((len(l) for l in levels), default=0)
    lv = np.full((len(levels), width), nb, np.int32)
    for d, l in enumerate(levels):
        lv[d, : len(l)] = l
    parents = np.append(np.asarray(model.parent_tuple, np.int32), nb)
    return lv, parents[lv]


def _sweep(model, level, root):
    """Sweep the tree root first: ``level(parent_values, idx) → child values`` for each depth level.

    ``root`` is a tuple of ground's values (…); every level maps its parents' values (w, …)
    (gathered from the level above, ground for the first) and its static body indices ``idx``
    (w,) to its bodies' values. Returns the tuple of (nb, …) arrays in body order, ground first.
    Shallow trees (≤ :data:`_UNROLL_DEPTH` levels) are unrolled with static gathers only (no
    scatters: fewer, fusible kernels); deeper ones run one scan body over levels padded to a
    common width with a scratch row, so the trace does not grow with the tree.
    """
    nb = model.nb
    levels = model.levels
    if len(levels) <= _UNROLL_DEPTH:
        parent = model.parent_tuple
        where = {0: (0, 0)}                      # body → (level, position); level 0 is ground
        outs = [tuple(r[None] for r in root)]
        for d, idx in enumerate(levels, start=1):
            for k, b in enumerate(idx):
                where[b] = (d, k)
            par = [where[parent[b]] for b in idx]
            if len({lv_ for lv_, _ in par}) == 1:
                lv0 = par[0][0]
                pos = np.asarray([k for _, k in par])
                pv = tuple(v[pos] for v in outs[lv0])
            else:  # parents on several levels: gather from their concatenation
                offs = np.cumsum([0] + [outs[lv_][0].shape[0] for lv_ in range(d)])
                pos = np.asarray([offs[lv_] + k for lv_, k in par])
                pv = tuple(jnp.concatenate([outs[lv_][f] for lv_ in range(d)])[pos] for f in range(len(root)))
            outs.append(level(pv, np.asarray(idx)))
        order = [0] + [b for idx in levels for b in idx]
        perm = np.argsort(np.asarray(order))
        return tuple(jnp.concatenate([o[f] for o in outs])[perm] for f in range(len(root)))
    lv, par_tab = _level_tables(model)
    carry = tuple(jnp.broadcast_to(r, (nb + 1,) + r.shape) for r in root)

    def body(c, rows):
        idx, par = rows
        vals = level(tuple(x[par] for x in c), idx)
        return tuple(x.at[idx].set(v) for x, v in zip(c, vals)), None

    carry, _ = jax.lax.scan(body, carry, (jnp.asarray(lv), jnp.asarray(par_tab)))
    return tuple(x[:nb] for x in carry)


def _pad(x):
    return jnp.concatenate([x, x[:1]])  # scratch row for padded level entries (scan path)


def kinematics_position(model, q) -> Kinematics:
    """Position stage: body transforms and ``J_mq`` at ``q`` (nq,); velocity fields are ``None``."""
    q = jnp.asarray(q, model.body_mass.dtype)
    nb, nq = model.nb, model.nq
    qa, ja = _coordinates_position(model, q)
    th, dtheta = evaluate_position(model.spatial_map, qa, ja)  # θ and ∂θ/∂q = ∂θ/∂q_all · ∂q_all/∂q
    dtheta = dtheta.reshape(nb, 6, nq)
    QR, Qp, S = joint_transform(model.rot_axes, model.trans_axes, th.reshape(nb, 6))
    # child body in parent body: T = X Q C⁻¹
    CiR, Cip = spatial.inverse(model.child_frame_R, model.child_frame_p)
    TR, Tp = spatial.compose(*spatial.compose(model.parent_frame_R, model.parent_frame_p, QR, Qp), CiR, Cip)
    IR, Ip = spatial.inverse(TR, Tp)  # Ad_{T⁻¹}: parent twist -> child coords
    # S_q = Ad_C S ∂θ/∂q (nb, 6, nq), Ad_C the joint frame M -> child coords; S is block diagonal
    # (angular columns, linear columns), and both products are applied, not multiplied out
    Sdt = jnp.concatenate([spatial.mm(S[:, :3, :3], dtheta[:, :3]), spatial.mm(S[:, 3:, 3:], dtheta[:, 3:])], -2)
    Sq = spatial.adjoint_apply(model.child_frame_R, model.child_frame_p, Sdt)
    TRp, Tpp, IRp, Ipp, Sqp = map(_pad, (TR, Tp, IR, Ip, Sq))

    def level(pv, idx):
        Rp, pp, Jp = pv
        return (spatial.mm(Rp, TRp[idx]), spatial.matvec(Rp, Tpp[idx]) + pp,
                spatial.adjoint_apply(IRp[idx], Ipp[idx], Jp) + Sqp[idx])

    root = (jnp.eye(3, dtype=q.dtype), jnp.zeros(3, q.dtype), jnp.zeros((6, nq), q.dtype))
    R, p, J = _sweep(model, level, root)
    return Kinematics(R, p, J, qa, ja, IR, Ip, Sq, S)


def kinematics_velocity(model, kin: Kinematics, q, qd) -> Kinematics:
    """Velocity stage: twists ``φ_i = J_i q̇`` and ``J̇_mq q̇`` from a position-stage record.

    Per body ``J̇_i q̇ = Ad_{T_i⁻¹} J̇_par q̇ − ad_ψ (Ad_{T_i⁻¹} φ_par) + ψ̇_i`` (``ψ_i = S_q,i q̇`` the
    joint's own twist, ``d/dt Ad_{T⁻¹} = −ad_ψ Ad_{T⁻¹}``): the per-body terms are local, and the
    recursion is a linear sweep.
    """
    q = jnp.asarray(q, model.body_mass.dtype)
    qd = jnp.asarray(qd, q.dtype)
    nb = model.nb
    qda, qdda = _coordinate_rates(model, q, qd)
    _, thd, thdd = evaluate_rates(model.spatial_map, kin.q_all, qda, qdda)
    jb = joint_bias(kin.joint_s, thd.reshape(nb, 6), thdd.reshape(nb, 6))
    psid = spatial.adjoint_apply(model.child_frame_R, model.child_frame_p, jb[..., None])[..., 0]
    tw = jnp.einsum("bjq,q->bj", kin.jac, qd)
    psi = jnp.einsum("bjq,q->bj", kin.sq, qd)
    tp = tw - psi  # Ad_{T⁻¹} φ_par
    c = psid - spatial.matvec(spatial.ad(psi), tp)
    IRp, Ipp, cp = _pad(kin.inv_R), _pad(kin.inv_p), _pad(c)

    def level(pv, idx):
        return (spatial.adjoint_apply(IRp[idx], Ipp[idx], pv[0][..., None])[..., 0] + cp[idx],)

    (a,) = _sweep(model, level, (jnp.zeros(6, q.dtype),))
    return dataclasses.replace(kin, twist=tw, bias=a, qd_all=qda, qdd_all=qdda)


def forward_kinematics(model, q, qd=None) -> Kinematics:
    """Both stages: body transforms, twists, ``J_mq`` and ``J̇_mq q̇`` at ``(q, q̇)`` (nq,) each."""
    q = jnp.asarray(q, model.body_mass.dtype)
    qd = jnp.zeros_like(q) if qd is None else jnp.asarray(qd, q.dtype)
    return kinematics_velocity(model, kinematics_position(model, q), q, qd)


@model_function
def body_transforms(model, q):
    """World transforms of all bodies: ``(R, p)`` with shapes (…, nb, 3, 3), (…, nb, 3).

    Accepts leading batch dimensions on ``q`` (…, nq).
    """
    def one(qq):
        k = kinematics_position(model, qq)
        return k.R, k.p

    return _batch(one, q)


#: doubles of per-state work arrays (the body Jacobians dominate) that one vmapped chunk of a batch
#: may hold: large batches of large models run as a loop over chunks of this size, which keeps each
#: chunk's arrays in cache (Rajagopal2016 forward dynamics: 3× less CPU time per state than one
#: vmap over 1000 states; docs/BENCHMARKS.md)
CHUNK_DOUBLES = 1 << 16


def chunk_size(model, n):
    """States per vmapped chunk for a batch of ``n`` states of ``model`` (a power of two, ≤ n)."""
    per_state = (model.nb * 6 + 3 * len(model.inertial) * model.mp_alpha.shape[-1]) * max(model.nq, 1)
    c = 1 << max(3, int(np.floor(np.log2(max(1.0, CHUNK_DOUBLES / per_state)))))  # ≥ 8: a loop step costs too
    return int(min(c, max(1, n)))


def one_state_at_a_time(model) -> bool:
    """Whether batches of ``model``'s muscle paths run one state per loop step on a CPU: where it has
    exact-mode wraps. OpenSim's wrapping iterations stop early on one state; under ``vmap`` every loop
    runs as long as the batch's slowest element and its kernels carry the batch, so per state the loop is
    faster and compiles faster (lengths and moment arms, two runs: arm26 over 32 states 1.5–1.8×,
    Rajagopal2016 over 64 1.1–1.2×; docs/BENCHMARKS.md)."""
    return any(mode == "exact" for _, _, mode, _ in model.wrap_groups)


def _batch(fn, *args, model=None, per_state=False):
    """Apply ``fn`` of unbatched (nq,) arrays over any leading dimensions (in cache-sized chunks when
    ``model`` is given and the batch is large; one state per loop step with ``per_state`` on a CPU,
    :func:`one_state_at_a_time`)."""
    lead = jnp.shape(args[0])[:-1]
    if not lead:
        return fn(*args)
    flat = [jnp.reshape(a, (-1, jnp.shape(a)[-1])) for a in args]
    n = flat[0].shape[0]
    c = 1 if per_state and jax.default_backend() == "cpu" else chunk_size(model, n) if model is not None else n
    if c >= n:
        out = jax.vmap(fn)(*flat)
    elif c == 1:
        out = jax.lax.map(lambda xs: fn(*xs), tuple(flat))
    else:  # pad to whole chunks by repeating the last state; the padding is dropped below
        m = -(-n // c) * c
        flat = [jnp.concatenate([a, jnp.repeat(a[-1:], m - n, 0)]) if m > n else a for a in flat]
        out = jax.lax.map(lambda xs: jax.vmap(fn)(*xs), tuple(a.reshape((m // c, c) + a.shape[1:]) for a in flat))
        out = jax.tree_util.tree_map(lambda o: o.reshape((m,) + o.shape[2:])[:n], out)
    return jax.tree_util.tree_map(lambda o: jnp.reshape(o, lead + o.shape[1:]), out)
