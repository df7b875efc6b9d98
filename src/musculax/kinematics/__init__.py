"""Forward kinematics in reduced coordinates (METHOD §3).

:func:`forward_kinematics` fills a :class:`Kinematics` record: every body's
world transform, its twist ``φ_i`` (body coordinates), the Jacobian block
``J_i`` of ``φ_m = J_mq q̇`` and ``J̇_i q̇``. Joint-local quantities are computed
for all joints at once; the tree is then swept level by level (bodies of equal
depth together), so the trace grows with the tree depth, not the body count.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from .. import spatial
from ..joints import joint_local
from ..joints.functions import evaluate


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Kinematics:
    """Kinematic quantities of all bodies (nb bodies, ground first).

    ``R`` (nb,3,3) and ``p`` (nb,3): body → world; ``twist`` (nb,6) ``(ω, ν)``
    in body coordinates; ``jac`` (nb,6,nq) with ``twist = jac @ q̇``;
    ``bias`` (nb,6) ``= J̇_mq q̇``; ``q_all``, ``qd_all`` (nf,) all coordinates;
    ``jac_all`` (nf,nq) ``= ∂q_all/∂q``; ``qdd_all`` (nf,) ``q̈_all`` at ``q̈ = 0``
    (the last two serve path points that move with dependent coordinates).
    """

    R: jax.Array
    p: jax.Array
    twist: jax.Array
    jac: jax.Array
    bias: jax.Array
    q_all: jax.Array
    qd_all: jax.Array
    jac_all: jax.Array
    qdd_all: jax.Array


def coordinates_all(model, q, qd=None):
    """All coordinates (independent, dependent, locked) from the independent ones.

    Returns ``(q_all, J_all_q, qd_all, qdd_all_bias)``: (nf,), (nf, nq), (nf,),
    (nf,) where the last is d²q_all/dt² at q̈ = 0.
    """
    qd = jnp.zeros_like(q) if qd is None else qd
    if model.nq == 0:  # the table reads one dummy input
        q, qd = jnp.zeros(1, q.dtype), jnp.zeros(1, q.dtype)
    y, jac, yd, ydd = evaluate(model.coordinate_map, q, qd, jnp.zeros_like(q))
    return y, jac[:, : model.nq], yd, ydd


_UNROLL_DEPTH = 4


def _level_tables(model):
    """Static (depth, width) tables of body indices per level and their parents, padded with nb."""
    nb, levels = model.nb, model.levels
    width = max((len(l) for l in levels), default=0)
    lv = np.full((len(levels), width), nb, np.int32)
    for d, l in enumerate(levels):
        lv[d, : len(l)] = l
    parents = np.append(np.asarray(model.parent_tuple, np.int32), nb)
    return lv, parents[lv]


def forward_kinematics(model, q, qd=None) -> Kinematics:
    """Body transforms, twists, ``J_mq`` and ``J̇_mq q̇`` at ``(q, q̇)`` (nq,) each."""
    q = jnp.asarray(q, model.body_mass.dtype)
    qd = jnp.zeros_like(q) if qd is None else jnp.asarray(qd, q.dtype)
    nb, nq = model.nb, model.nq
    qa, ja, qda, qdda = coordinates_all(model, q, qd)
    th, jth, thd, thdd = evaluate(model.spatial_map, qa, qda, qdda)
    dtheta = (jth @ ja).reshape(nb, 6, nq)  # ∂θ/∂q
    th, thd, thdd = th.reshape(nb, 6), thd.reshape(nb, 6), thdd.reshape(nb, 6)

    QR, Qp, S, Sbias = joint_local(model.rot_axes, model.trans_axes, th, thd, thdd)
    # child body in parent body: T = X Q C⁻¹
    CiR, Cip = spatial.inverse(model.child_frame_R, model.child_frame_p)
    TR, Tp = spatial.compose(*spatial.compose(model.parent_frame_R, model.parent_frame_p, QR, Qp), CiR, Cip)
    Ad_Tinv = spatial.adjoint(*spatial.inverse(TR, Tp))  # parent twist -> child coords
    Ad_C = spatial.adjoint(model.child_frame_R, model.child_frame_p)  # joint frame M -> child coords
    psi = spatial.matvec(Ad_C, spatial.matvec(S, thd))  # relative twist in child coords
    Sq = Ad_C @ S @ dtheta  # (nb, 6, nq)
    psid = spatial.matvec(Ad_C, Sbias)

    # Sweep the tree one depth level at a time. Levels are padded to a common width
    # with a scratch row (index nb), so one scan body serves every depth and the
    # trace does not grow with the tree; shallow trees are unrolled.
    lv, par_tab = _level_tables(model)
    R = jnp.broadcast_to(jnp.eye(3, dtype=q.dtype), (nb + 1, 3, 3))
    p = jnp.zeros((nb + 1, 3), q.dtype)
    tw = jnp.zeros((nb + 1, 6), q.dtype)
    J = jnp.zeros((nb + 1, 6, nq), q.dtype)
    a = jnp.zeros((nb + 1, 6), q.dtype)
    pad = lambda x: jnp.concatenate([x, x[:1]])  # noqa: E731  scratch row for padding
    TR, Tp, Ad_Tinv, psi, Sq, psid = map(pad, (TR, Tp, Ad_Tinv, psi, Sq, psid))

    def level(carry, rows):
        R, p, tw, J, a = carry
        idx, par = rows
        Ad = Ad_Tinv[idx]
        tp = spatial.matvec(Ad, tw[par])
        R = R.at[idx].set(R[par] @ TR[idx])
        p = p.at[idx].set(spatial.matvec(R[par], Tp[idx]) + p[par])
        tw = tw.at[idx].set(tp + psi[idx])
        J = J.at[idx].set(Ad @ J[par] + Sq[idx])
        # d/dt Ad_{T⁻¹} = −ad_ψ Ad_{T⁻¹}
        a = a.at[idx].set(spatial.matvec(Ad, a[par]) - spatial.matvec(spatial.ad(psi[idx]), tp) + psid[idx])
        return (R, p, tw, J, a), None

    carry = (R, p, tw, J, a)
    if len(lv):
        carry, _ = jax.lax.scan(level, carry, (jnp.asarray(lv), jnp.asarray(par_tab)),
                                unroll=len(lv) <= _UNROLL_DEPTH)
    R, p, tw, J, a = (x[:nb] for x in carry)
    return Kinematics(R, p, tw, J, a, qa, qda, ja, qdda)


@jax.jit
def body_transforms(model, q):
    """World transforms of all bodies: ``(R, p)`` with shapes (…, nb, 3, 3), (…, nb, 3).

    Accepts leading batch dimensions on ``q`` (…, nq).
    """
    def one(qq):
        k = forward_kinematics(model, qq)
        return k.R, k.p

    return _batch(one, q)


def _batch(fn, *args):
    """Apply ``fn`` of unbatched (nq,) arrays over any leading dimensions."""
    lead = jnp.shape(args[0])[:-1]
    if not lead:
        return fn(*args)
    flat = [jnp.reshape(a, (-1, jnp.shape(a)[-1])) for a in args]
    out = jax.vmap(fn)(*flat)
    return jax.tree_util.tree_map(lambda o: jnp.reshape(o, lead + o.shape[1:]), out)
