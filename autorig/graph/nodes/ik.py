"""IK solvers (thesis 3.3.6, 3.3.7, 4.2.2, 4.3; rigging-math §3): the ``ikHandle`` node, batched.

One node type, ``ikHandle``, with Maya's solver names as an enum (Maya connects a solver
node through a message attribute; here the choice is a plain attribute):

- ``ikRPsolver`` (rotate plane, analytic, 1 or 2 bones): the chain bends in the plane
  through the start joint, the goal and ``poleVector``, rotated by ``twist``.
- ``ikSCsolver`` (single chain, 1 or 2 bones): the plane comes from the handle's rotation
  (thesis 4.2.2 twist joints); no pole, no twist.
- ``ikSplineSolver``: the joints follow ``inCurve`` at their rest lengths (optional
  stretch), with ``roll``/``twist`` and the advanced twist controls (thesis 3.3.7, fig. 17).
  See :mod:`autorig.graph.nodes.ik_spline`.

Graph form — how a component wires a chain ``j0 → j1 → j2`` (like the thesis' recipe)::

    g.create_node("ikHandle", "arm_ik")
    g.set_attr("arm_ik.solver", "ikRPsolver")
    g.connect("j0.parentMatrix", "arm_ik.startJointParentMatrix")  # world matrix of j0's parent
    for i, j in enumerate(("j0", "j1", "j2")):                     # the chain's REST data (constants)
        g.set_attr(f"arm_ik.joint[{i}].jointTranslate", rest_translate[j])
        g.set_attr(f"arm_ik.joint[{i}].jointOrient", rest_joint_orient[j])        # degrees
        g.set_attr(f"arm_ik.joint[{i}].jointRotateOrder", rest_rotate_order[j])
        g.set_attr(f"arm_ik.joint[{i}].jointRotateAxis", rest_rotate_axis[j])     # degrees
        g.set_attr(f"arm_ik.joint[{i}].jointPreferredAngle", preferred_angle[j])  # degrees
    g.set_attr("arm_ik.restStartJointParentMatrix", rest_world[j0_parent])  # ikSCsolver only
    g.connect("hand_ctl.worldMatrix", "arm_ik.handleMatrix")      # the goal (and SC plane)
    g.connect("pv_constraint.constraintTranslate", "arm_ik.poleVector")  # a poleVectorConstraint
    g.connect("arm_ik.outRotate[0]", "j0.rotate")
    g.connect("arm_ik.outRotate[1]", "j1.rotate")                 # the end joint j2 is not driven
    # stretch: connect outTranslate[1..] into j1/j2.translate, or outScale[0..] into j0/j1.scale
    # (with segmentScaleCompensate on, each joint's scale lengthens only its own bone)
    # ikSplineSolver: also connect outTranslate[0] into j0.translate (Maya's rootOnCurve)

Do not feed a joint's own (driven) attributes back into the handle: the rest data must be
constants (or come from elsewhere), or the graph has a cycle.

Conventions:

- Joints ``0 … n−1``; bone ``k`` runs from joint ``k`` to ``k+1`` and is ``jointTranslate[k+1]``
  in joint ``k``'s frame. A joint's local matrix is ``T @ JO @ R @ RA`` (rigging-math §1; no
  scale in the chain, no inverse-scale compensation on the start joint). The solve runs in
  the start joint's parent space (``startJointParentMatrix``), so any (even scaled) parent
  keeps the chain exactly on the goal / the curve.
- ``outRotate[k]`` (k = 0 … n−2) is joint ``k``'s ``rotate`` (Euler in its rotate order,
  radians inside, degrees at the API): ``rotate = inv(JO) @ inv(O_parent) @ O @ inv(RA)``.
- The *reference pose* is the chain with ``rotate = jointPreferredAngle``; its bend side
  is the side the solved chain bends to, and its plane the "preferred-angle plane". A
  reference pose that is straight (no preferred angle on a straight chain; a bend below
  1e-6 rad, float noise in rest data read from a file, counts as straight) takes the
  middle joint's axis least parallel to the bone as the plane normal (Z before Y before X;
  axes within 1e-6 of the least |cos| count as tied, so rounding cannot swap Z for Y),
  i.e. it bends about that axis; give straight chains a preferred angle.
- ``poleVector`` is a world direction from the start joint (what poleVectorConstraint gives
  with an identity constraintParentInverseMatrix). Zero (the default) or collinear with
  start → goal: the last good plane of this evaluation, else the preferred-angle plane.
- ``ikSCsolver``: the handle's world rotation is measured from identity (Maya creates a
  handle with zero rotation); at identity the chain keeps the reference plane as it was at
  rest (``restStartJointParentMatrix``), and rotating the handle rotates the plane.
- ``stretch`` (0..1): bones lengthen by ``k = 1 + stretch·(max(1, d/L) − 1)`` when the goal
  is beyond reach (``outTranslate[k]``, ``outScale[k]``); soft IK is done upstream (an
  expression moving the goal; :func:`soft_ik_distance` is the formula).
- Beyond reach the chain is straight toward the goal; a goal at the start joint keeps the
  last good direction, else the reference direction; nothing is ever NaN.
"""

from __future__ import annotations

import copy

import numpy as np

from autorig.errors import GraphError
from autorig.graph.node import Attr, NodeType, register_node
from autorig.graph.nodes.constraints import _scalar_enum, hold_last_good
from autorig.math import (affine_inverse, cross, dot, euler_to_matrix, frame_from_axes, least_parallel_axis,
                          matrix_to_euler, norm, normalize, orthonormalize, transform_points, transform_vectors)
from autorig.math.components import (components_apply, components_cross, components_dot, components_transpose,
                                     contiguous_components, euler_from_entries, matrix_components, orthonormal_apply,
                                     vector_components, vector_from_components)

__all__ = [
    "SOLVERS",
    "soft_ik_distance",
    "soft_ik_stretch",
    "two_bone_ik",
    "plane_direction",
    "Chain",
    "chain_from_inputs",
    "reference_pose",
    "solve_planar_chain",
    "rotates_from_orientations",
    "rotates_from_quats",
]

SOLVERS = ("ikSCsolver", "ikRPsolver", "ikSplineSolver")

_EPS = 1e-12
_ROTATE_ORDERS = ("xyz", "yzx", "zxy", "xzy", "yxz", "zyx")


def _f(x) -> np.ndarray:
    return np.asarray(x, dtype=np.float64)


# =========================================================================== soft IK

def soft_ik_distance(x, d_chain, d_soft) -> np.ndarray:
    """Andy Nicholas' soft IK (rigging-math §3, thesis 4.3 / Kuvio 56, the corrected form).

    ``d_a = d_chain − d_soft``; ``y = x`` for ``x < d_a``, else
    ``y = d_soft·(1 − exp(−(x − d_a)/d_soft)) + d_a``. ``d_soft <= 0`` is a hard limit
    ``min(x, d_chain)``. All arguments broadcast.
    """
    x, d_chain, d_soft = _f(x), _f(d_chain), _f(d_soft)
    d_a = d_chain - d_soft
    soft = d_soft > _EPS
    safe = np.where(soft, d_soft, 1.0)
    y_soft = np.where(x < d_a, x, safe * (1.0 - np.exp(-(x - d_a) / safe)) + d_a)
    return np.where(soft, y_soft, np.minimum(x, d_chain))


def soft_ik_stretch(x, y, stretch) -> np.ndarray:
    """Stretchy soft IK scale ``k_s = 1 + stretch·(x/y − 1)`` (``y = 0`` → 1)."""
    x, y, stretch = _f(x), _f(y), _f(stretch)
    k = np.where(y > _EPS, x / np.where(y > _EPS, y, 1.0), 1.0)
    return 1.0 + stretch * (k - 1.0)


# =========================================================================== two-bone core

def two_bone_ik(root, direction, distance, a, b, u):
    """Elbow and end positions of the analytic two-bone solve (rigging-math §3).

    ``root (..., 3)``, unit ``direction (..., 3)`` toward the goal, ``distance (...)``,
    bone lengths ``a``, ``b (...)``, unit bend direction ``u (..., 3)`` ⊥ direction.
    ``d = clip(distance, |a−b|, a+b)``, ``cos α = (a² + d² − b²)/(2ad)``,
    ``E = A + a(cos α·n + sin α·u)``, ``H = A + d·n``. Beyond reach ``d = a + b``: the chain
    is straight toward the goal. Returns ``(elbow, end, d)``; never NaN (d ≥ 1e-12).
    """
    A, n, u = _f(root), _f(direction), _f(u)
    a, b = _f(a), _f(b)
    d = np.clip(_f(distance), np.abs(a - b), a + b)
    d = np.maximum(d, _EPS)
    a_safe = np.maximum(a, _EPS)
    cos_a = np.clip((a * a + d * d - b * b) / (2.0 * a_safe * d), -1.0, 1.0)
    sin_a = np.sqrt(np.maximum(0.0, 1.0 - cos_a * cos_a))
    elbow = A + a[..., None] * (cos_a[..., None] * n + sin_a[..., None] * u)
    end = A + d[..., None] * n
    return elbow, end, d


def plane_direction(n, pole=None, twist=None, fallback=None, carry=None, key="u"):
    """Unit bend direction ``u (..., 3)`` ⊥ ``n`` from a pole, rotated about ``n`` by ``twist``.

    ``u = normalize(p − (p·n)n)`` (rigging-math §3 step 2). Where the pole is zero or
    collinear with ``n`` (``|p⊥| <= 1e-9·|p|``) the last good ``u`` of this evaluation is
    used (``carry`` across chunks; orthogonalized against the current ``n``), else
    ``fallback (..., 3)`` orthogonalized, else any perpendicular (world axis least parallel
    to ``n``). ``twist`` (radians, right-hand about ``n``) is applied after the choice.
    """
    n = _f(n)
    if pole is None:
        u = np.zeros(n.shape)
        good = np.zeros(n.shape[:-1], dtype=bool)
    else:
        p = _f(pole)
        perp = p - np.einsum("...i,...i->...", p, n)[..., None] * n
        lp2 = np.einsum("...i,...i->...", perp, perp)
        pp2 = np.einsum("...i,...i->...", p, p)
        good = (lp2 > 1e-18 * pp2) & (pp2 > _EPS * _EPS)     # |p⊥| > 1e-9·|p| and |p| > 1e-12
        if np.all(good):                                      # the usual case: no masking
            u = perp / np.sqrt(lp2)[..., None]
            if carry is not None and u.ndim > 1:
                carry[key] = u[-1].copy()
            return _twisted(u, n, twist)
        u = np.where(good[..., None], perp / np.where(good, np.sqrt(lp2), 1.0)[..., None], 0.0)
    lead = np.broadcast_shapes(u.shape[:-1], good.shape, n.shape[:-1])
    u = np.broadcast_to(u, lead + (3,))
    good = np.broadcast_to(good, lead)
    if not np.all(good):
        if pole is None and (carry is None or key not in carry):
            held, has = u, np.zeros((), dtype=bool)   # nothing to hold: no pole in this evaluation
        else:
            held, has = hold_last_good(u, good, carry, key) if len(lead) else (u, good)
        held = held - dot(held, n)[..., None] * n
        held_n = norm(held)
        use_held = np.asarray(has) & (held_n > 1e-9) & ~good
        cand = np.where(use_held[..., None], held / np.where(held_n > 1e-9, held_n, 1.0)[..., None], u)
        ok = good | use_held
        if fallback is not None and not np.all(ok):
            fb = _f(fallback)
            fb = fb - dot(fb, n)[..., None] * n
            fn = norm(fb)
            use_fb = ~ok & (fn > 1e-9)
            cand = np.where(use_fb[..., None], fb / np.where(fn > 1e-9, fn, 1.0)[..., None], cand)
            ok = ok | use_fb
        if not np.all(ok):
            ax = least_parallel_axis(n)
            ax = normalize(ax - dot(ax, n)[..., None] * n)
            cand = np.where(ok[..., None], cand, ax)
        u = cand
    elif carry is not None and len(lead):
        carry[key] = u[-1].copy()
    return _twisted(u, n, twist)


def _twisted(u, n, twist):
    """``u`` turned about unit ``n`` by ``twist`` radians (right hand); ``u`` itself when no twist."""
    if twist is None or not np.any(_f(twist) != 0.0):
        return u
    tw = _f(twist)[..., None]
    return np.cos(tw) * u + np.sin(tw) * cross(n, u)


# =========================================================================== chains

class Chain:
    """Rest data of an IK chain (constants or animated, stacked over joints).

    ``translate (..., J, 3)`` (joint 0's in the start parent's space), ``joint_orient``,
    ``rotate_axis``, ``preferred (..., J, 3)`` radians, ``rotate_order``: list of J ints or
    int arrays.
    """

    def __init__(self, translate, joint_orient=None, rotate_axis=None, rotate_order=None, preferred=None):
        self.translate = _f(translate)
        J = self.translate.shape[-2]
        z = np.zeros((J, 3))
        self.joint_orient = z if joint_orient is None else _f(joint_orient)
        self.rotate_axis = z if rotate_axis is None else _f(rotate_axis)
        self.preferred = z if preferred is None else _f(preferred)
        self.rotate_order = [0] * J if rotate_order is None else list(rotate_order)
        self.count = J

    def lengths(self) -> np.ndarray:
        """Bone lengths ``(..., J−1)``."""
        return norm(self.translate[..., 1:, :])

    def jo(self, k):
        return euler_to_matrix(self.joint_orient[..., k, :], "xyz")

    def ra(self, k):
        return euler_to_matrix(self.rotate_axis[..., k, :], "xyz")


def chain_from_inputs(elements) -> Chain:
    """A :class:`Chain` from ``inp.multi("joint")`` elements (sorted by index)."""
    if len(elements) < 2:
        raise GraphError("ikHandle needs at least two joints (joint[0] and joint[1]) in its chain")
    indices = [i for i, _ in elements]
    if indices != list(range(len(elements))):
        raise GraphError(f"ikHandle joint[] indices must run 0, 1, 2, … without gaps; got {indices}")
    def stack(name, core=1):
        vals = [_f(e[name]) for _, e in elements]
        if all(v.ndim == core for v in vals):                 # rest data are usually constants
            return np.array(vals)
        lead = np.broadcast_shapes(*(v.shape[: v.ndim - core] for v in vals))
        return np.stack([np.broadcast_to(v, lead + v.shape[v.ndim - core:]) for v in vals], axis=len(lead))
    orders = [_scalar_enum(e["jointRotateOrder"]) for _, e in elements]
    return Chain(stack("jointTranslate"), stack("jointOrient"), stack("jointRotateAxis"), orders,
                 stack("jointPreferredAngle"))


def reference_pose(chain: Chain, rotates=None):
    """Positions ``(..., J, 3)`` and orientations ``(..., J, 3, 3)`` in the start parent's space
    for ``rotate = rotates`` (default: the preferred angles). ``O_k = O_{k−1} @ JO @ R @ RA``."""
    rot = chain.preferred if rotates is None else _f(rotates)
    pos, ori = [], []
    o_prev, p_prev = None, None
    for k in range(chain.count):
        local = chain.jo(k) @ euler_to_matrix(rot[..., k, :], chain.rotate_order[k]) @ chain.ra(k)
        t = chain.translate[..., k, :]
        if o_prev is None:
            o, p = local, t
        else:
            o = o_prev @ local
            p = p_prev + transform_vectors(o_prev, t)
        pos.append(p)
        ori.append(o)
        o_prev, p_prev = o, p
    lead = np.broadcast_shapes(*(x.shape[:-1] for x in pos))
    pos = np.stack([np.broadcast_to(x, lead + (3,)) for x in pos], axis=-2)
    ori = np.stack([np.broadcast_to(x, lead + (3, 3)) for x in ori], axis=-3)
    return pos, ori


def _bend_normal(ref_pos, ref_ori, bones: int) -> np.ndarray:
    """Reference plane normal ``(..., 3)``: ``d1 × d2`` of the reference pose; for a straight
    chain (``|d1 × d2| <= 1e-6·|d1||d2|``: a bend of float-noise size has no side) or a
    one-bone chain the joint axis least parallel to the last bone: Z, else Y, else X,
    whichever first comes within 1e-6 of the least ``|axis · bone|`` (a strict minimum would
    let rounding noise decide between two axes both ⟂ the bone)."""
    d1 = ref_pos[..., 1, :] - ref_pos[..., 0, :]
    cand = np.zeros(d1.shape)
    if bones >= 2:
        d2 = ref_pos[..., 2, :] - ref_pos[..., 1, :]
        cand = cross(d1, d2)
        cn = norm(cand)
        ok = cn > 1e-6 * np.maximum(norm(d1) * norm(d2), 1e-300)   # bent by more than ~1e-6 rad
    else:
        ok = np.zeros(d1.shape[:-1], dtype=bool)
    k = min(bones - 1, 1)
    o = ref_ori[..., k, :, :]
    bone = normalize(ref_pos[..., k + 1, :] - ref_pos[..., k, :])
    axes = np.stack([o[..., :, 2], o[..., :, 1], o[..., :, 0]], axis=-2)  # Z, Y, X
    cosines = np.abs(np.einsum("...ki,...i->...k", axes, bone))
    pick = np.argmax(cosines <= np.min(cosines, axis=-1, keepdims=True) + 1e-6, axis=-1)
    axis = np.take_along_axis(axes, pick[..., None, None], axis=-2)[..., 0, :]
    fb = axis - dot(axis, normalize(d1))[..., None] * normalize(d1)
    return normalize(np.where(ok[..., None], cand, fb))


def rotates_from_orientations(chain: Chain, orientations) -> np.ndarray:
    """Euler rotates ``(..., K, 3)`` of joints ``0 … K−1`` from their orientations in the start
    parent's space: ``R_k = inv(JO_k) @ inv(O_{k−1}) @ O_k @ inv(RA_k)`` (all joints in one batch)."""
    o = _f(orientations)
    K = o.shape[-3]
    rel = o.copy()
    if K > 1:
        rel[..., 1:, :, :] = np.swapaxes(o[..., :-1, :, :], -1, -2) @ o[..., 1:, :, :]
    jo = chain.joint_orient[..., :K, :]
    ra = chain.rotate_axis[..., :K, :]
    if np.any(jo):
        rel = np.swapaxes(euler_to_matrix(jo, "xyz"), -1, -2) @ rel
    if np.any(ra):
        rel = rel @ np.swapaxes(euler_to_matrix(ra, "xyz"), -1, -2)
    orders = [np.asarray(x) for x in chain.rotate_order[:K]]
    if all(x.ndim == 0 for x in orders) and len({int(x) for x in orders}) == 1:
        return matrix_to_euler(rel, int(orders[0]))
    return np.stack([matrix_to_euler(rel[..., k, :, :], chain.rotate_order[k]) for k in range(K)], axis=-2)


def rotates_from_quats(chain: Chain, quats) -> np.ndarray:
    """:func:`rotates_from_orientations` from orientation quaternions ``(..., K, 4)``: the
    relative rotations and the jointOrient / rotateAxis factors are quaternion products,
    and only the final local rotations become matrices (for the Euler decomposition)."""
    from autorig.math import euler_to_quat, quat_conjugate, quat_multiply, quat_to_matrix

    q = _f(quats)
    K = q.shape[-2]
    rel = q.copy()
    if K > 1:
        rel[..., 1:, :] = quat_multiply(quat_conjugate(q[..., :-1, :]), q[..., 1:, :])
    jo = chain.joint_orient[..., :K, :]
    ra = chain.rotate_axis[..., :K, :]
    if np.any(jo):
        rel = quat_multiply(quat_conjugate(euler_to_quat(jo, "xyz")), rel)
    if np.any(ra):
        rel = quat_multiply(rel, quat_conjugate(euler_to_quat(ra, "xyz")))
    m = quat_to_matrix(rel)
    orders = [np.asarray(x) for x in chain.rotate_order[:K]]
    if all(x.ndim == 0 for x in orders) and len({int(x) for x in orders}) == 1:
        return matrix_to_euler(m, int(orders[0]))
    return np.stack([matrix_to_euler(m[..., k, :, :], chain.rotate_order[k]) for k in range(K)], axis=-2)


class _ParentSpace:
    """World → the start joint's parent space for ``pm (..., 4, 4)``, on contiguous components:
    points and directions through the adjugate over the determinant (only two vectors per frame
    are needed, so the inverse matrix is never assembled), normals through ``pmᵀ``. Singular
    parents (as inverse3: ``|det| <= 1e-12·(largest |entry|)³``) use
    :func:`autorig.math.affine_inverse` (its pseudo-inverse)."""

    def __init__(self, pm):
        self.a = a = contiguous_components(pm)
        (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = a
        c00 = a11 * a22 - a12 * a21
        c10 = a12 * a20 - a10 * a22
        c20 = a10 * a21 - a11 * a20
        det = a00 * c00 + a01 * c10 + a02 * c20
        self.pim = None
        if _any_singular(pm, a, det):
            self.pim = affine_inverse(pm)
            return
        self.r = 1.0 / det
        self.adj = ((c00, a02 * a21 - a01 * a22, a01 * a12 - a02 * a11),
                    (c10, a00 * a22 - a02 * a20, a02 * a10 - a00 * a12),
                    (c20, a01 * a20 - a00 * a21, a00 * a11 - a01 * a10))
        self.t = (pm[..., 0, 3], pm[..., 1, 3], pm[..., 2, 3])

    def vector(self, v):
        """A world direction (components) in the parent's space (components)."""
        if self.pim is not None:
            return vector_components(transform_vectors(self.pim, vector_from_components(v)))
        r = self.r
        return tuple((m[0] * v[0] + m[1] * v[1] + m[2] * v[2]) * r for m in self.adj)

    def point(self, p):
        """A world point (components) in the parent's space (components)."""
        if self.pim is not None:
            return vector_components(transform_points(self.pim, vector_from_components(p)))
        return self.vector(tuple(x - t for x, t in zip(p, self.t)))

    def normal(self, v):
        """A world plane normal (components) in the parent's space: ``pmᵀ v`` (the inverse
        transpose of the point map keeps it ⟂ the mapped plane)."""
        return components_apply(components_transpose(self.a), v)


def _any_singular(m, entries, det) -> bool:
    """True when some upper 3×3 of ``m (..., 4, 4)`` (its ``entries``, determinants ``det``) is
    singular: ``|det| <= 1e-12·s³`` with ``s`` the batch's largest |3×3 entry|. A contiguous
    ``m``'s largest |entry| overall bounds ``s`` from above and costs two fast reductions; only
    a batch failing that bound computes ``s`` itself."""
    smallest = float(np.min(np.abs(det)))
    if m.flags.c_contiguous and smallest > 1e-12 * max(float(m.max()), -float(m.min()), _EPS) ** 3:
        return False
    largest = max(max(float(np.max(e)), -float(np.min(e))) for row in entries for e in row)
    return smallest <= 1e-12 * max(largest, _EPS) ** 3


def _sum_of(pairs):
    """``Σ coefficient·term`` over ``(coefficient, term)`` pairs, skipping constant zero
    coefficients (rest data often make several entries of a joint's rotation exactly 0)."""
    total = 0.0
    for coef, term in pairs:
        if isinstance(coef, float):                           # a constant (Python or numpy float)
            if coef == 0.0:
                continue
            if coef == 1.0:
                total = total + term
                continue
        total = total + coef * term
    return total


class _PlanarReference:
    """The rest data of a 1- or 2-bone chain that a solve needs, computed once per chain.

    ``N`` (..., 3): reference plane normal; ``direction`` (..., 3): reference start → end;
    ``lengths`` (..., B); ``G = JO₀ᵀ``; joint 0's constant right factor ``C0`` and joint 1's
    ``K1, K2, K3`` such that its local rotation is ``cos β·K1 + sin β·K2 + K3`` (β: the bend
    angle about the plane normal). Derivation: with solved frames ``F_k = [d_k, N × d_k, N]``
    and reference frames ``Fr_k`` likewise, ``O_k = F_k @ c_k``, ``c_k = Fr_kᵀ @ Or_k``, and
    ``F₀ᵀ F₁ = R_z(β)``, so ``rotate₁ = JO₁ᵀ c₀ᵀ R_z(β) c₁ RA₁ᵀ`` (rigging-math §1's
    ``rotate = inv(JO) @ inv(O_parent) @ O @ inv(RA)``).
    """

    def __init__(self, chain: Chain):
        bones = chain.count - 1
        ref_pos, ref_ori = reference_pose(chain)
        self.N = _bend_normal(ref_pos, ref_ori, bones)
        self.direction = _reference_direction(ref_pos)
        self.lengths = chain.lengths()
        jo_t = [np.swapaxes(chain.jo(k), -1, -2) for k in range(bones)]
        ra_t = [np.swapaxes(chain.ra(k), -1, -2) for k in range(bones)]
        c = [np.swapaxes(frame_from_axes(ref_pos[..., k + 1, :] - ref_pos[..., k, :], self.N, 0, 2), -1, -2)
             @ ref_ori[..., k, :, :] for k in range(bones)]
        self.G = None if not np.any(chain.joint_orient[..., 0, :]) else jo_t[0]
        self.C0 = c[0] @ ra_t[0]
        if bones == 2:
            P = jo_t[1] @ np.swapaxes(c[0], -1, -2)
            Q = c[1] @ ra_t[1]
            self.K1 = P[..., :, :2] @ Q[..., :2, :]
            self.K2 = P[..., :, 1:2] @ Q[..., 0:1, :] - P[..., :, 0:1] @ Q[..., 1:2, :]
            self.K3 = P[..., :, 2:3] @ Q[..., 2:3, :]

    def with_lengths_of(self, chain: Chain) -> "_PlanarReference":
        """This reference for ``chain``, whose bones point as this one's but whose lengths (and
        start position) are animated: the same plane and factors, ``lengths (F, B)`` of ``chain``,
        and ``direction`` per frame (it depends on the ratio of the lengths)."""
        ref = copy.copy(self)
        ref.lengths = chain.lengths()
        ref.direction = _reference_direction(reference_pose(chain)[0])
        return ref


def _reference_direction(ref_pos) -> np.ndarray:
    """Unit start → end of reference positions ``(..., J, 3)`` (the first bone's direction where
    the chain folds back onto its start)."""
    direction = normalize(ref_pos[..., -1, :] - ref_pos[..., 0, :])
    return np.where(np.any(direction != 0.0, axis=-1, keepdims=True), direction,
                    normalize(ref_pos[..., 1, :] - ref_pos[..., 0, :]))


_REST_CACHE: dict = {}


def cached_for_rest(chain: Chain, kind: str, build):
    """``build(chain)`` kept per chain rest data (translate, orient, rotate axis, preferred angle,
    rotate order) and ``kind``: a rig evaluates the same chains chunk after chunk and clip after
    clip, and their rest data have no frame axis. Bounded (cleared at 256 entries)."""
    key = (kind, chain.translate.tobytes(), chain.joint_orient.tobytes(), chain.rotate_axis.tobytes(),
           chain.preferred.tobytes(), tuple(int(o) for o in chain.rotate_order))
    value = _REST_CACHE.get(key)
    if value is None:
        if len(_REST_CACHE) >= 256:
            _REST_CACHE.clear()
        value = _REST_CACHE[key] = build(chain)
    return value


cached_for_rest.cache_clear = _REST_CACHE.clear   # as functools caches have it (benchmarks empty them)


def constant_rest(chain: Chain) -> bool:
    """True when none of the chain's rest data is animated (so :func:`cached_for_rest` applies)."""
    return (chain.translate.ndim == 2 and chain.joint_orient.ndim == 2 and chain.rotate_axis.ndim == 2
            and chain.preferred.ndim == 2 and all(np.ndim(o) == 0 for o in chain.rotate_order))


def _planar_reference(chain: Chain) -> _PlanarReference:
    """:class:`_PlanarReference` of ``chain``, kept for constant rest data, and for rest data whose
    only animation is bone lengths (a stretch or soft-IK scale on the translates): the plane, the
    frames and the joint factors depend on the bones' directions alone."""
    if constant_rest(chain):
        return cached_for_rest(chain, "planar", _PlanarReference)
    shape, same_bones = _bone_direction_chain(chain)
    if shape is None:
        return _PlanarReference(chain)
    ref = cached_for_rest(shape, "planar", _PlanarReference)
    return ref if same_bones else ref.with_lengths_of(chain)


# Bone directions that differ by less than this (unit-vector components) count as one direction:
# rounding of a scaled translate (t·s normalized) moves them by a few 1e-16.
_SAME_DIRECTION = 1e-14


def _bone_direction_chain(chain: Chain) -> tuple[Chain | None, bool]:
    """``(shape, same_bones)``: a constant chain whose bones point as ``chain``'s do in every frame
    (or None), and whether they are also the same length in every frame.

    Applies when only ``translate (F, J, 3)`` is animated and every bone (joints 1 … J−1) keeps its
    direction (within ``_SAME_DIRECTION``) and stays zero or non-zero throughout; joint 0's
    translate (the start position) does not enter the reference geometry and may move freely.
    """
    t = chain.translate
    if t.ndim != 3 or not (chain.joint_orient.ndim == 2 and chain.rotate_axis.ndim == 2
                           and chain.preferred.ndim == 2 and all(np.ndim(o) == 0 for o in chain.rotate_order)):
        return None, False
    bones = t[:, 1:, :]
    first = bones[0]
    same = bool(np.array_equal(bones, np.broadcast_to(first, bones.shape)))
    if not same:
        length = norm(bones)                                         # (F, B)
        unit = bones / np.where(length > 0.0, length, 1.0)[..., None]
        if float(np.max(np.abs(unit - unit[0]))) > _SAME_DIRECTION:
            return None, False
    shape_t = np.zeros((chain.count, 3))
    shape_t[1:] = first
    return Chain(shape_t, chain.joint_orient, chain.rotate_axis, chain.rotate_order, chain.preferred), same


def _goal_direction(to_goal, ref_dir, carry):
    """Distance ``(...)`` and unit direction (components) start → goal for ``to_goal``
    components; a goal at the start keeps the last good direction of this evaluation
    (``carry["n"]``), else the reference direction."""
    tx, ty, tz = to_goal
    dist = np.sqrt(tx * tx + ty * ty + tz * tz)
    good_n = dist > 1e-9
    if np.all(good_n):
        inv = 1.0 / dist
        n = (tx * inv, ty * inv, tz * inv)
        if carry is not None and np.ndim(dist):
            carry["n"] = np.array([n[0][-1], n[1][-1], n[2][-1]])
        return dist, n
    tg = vector_from_components(to_goal)
    n = np.where(good_n[..., None], tg / np.where(good_n, dist, 1.0)[..., None], 0.0)
    lead = np.broadcast_shapes(n.shape[:-1], ref_dir.shape[:-1])
    nb = np.broadcast_to(n, lead + (3,))
    if len(lead):
        held, has = hold_last_good(nb, np.broadcast_to(good_n, lead), carry, "n")
    else:
        held, has = nb, np.asarray(False)
    n = np.where(np.broadcast_to(good_n, lead)[..., None], nb, np.where(np.asarray(has)[..., None], held, ref_dir))
    return dist, vector_components(n)


def _bend_direction(n, pole, twist, fallback, carry):
    """:func:`plane_direction` on components ``n`` and ``pole``; ``fallback()`` is called only if needed."""
    if pole is not None:
        p = pole
        pn = components_dot(p, n)
        perp = tuple(p[i] - pn * n[i] for i in range(3))
        lp2 = components_dot(perp, perp)
        pp2 = components_dot(p, p)
        good = (lp2 > 1e-18 * pp2) & (pp2 > _EPS * _EPS)      # |p⊥| > 1e-9·|p| and |p| > 1e-12
        if np.all(good):                                       # the usual case: no masking
            inv = 1.0 / np.sqrt(lp2)
            u = tuple(c * inv for c in perp)
            if carry is not None and np.ndim(inv):
                carry["u"] = np.array([u[0][-1], u[1][-1], u[2][-1]])
            if twist is not None and np.any(_f(twist) != 0.0):
                tw = _f(twist)
                cs, sn = np.cos(tw), np.sin(tw)
                nu = components_cross(n, u)
                u = tuple(cs * u[i] + sn * nu[i] for i in range(3))
            return u
    pole = None if pole is None else vector_from_components(pole)
    return vector_components(plane_direction(vector_from_components(n), pole, twist, fallback(), carry))


def _planar_bones(chain: Chain) -> int:
    """1 or 2: the bones of an RP / SC chain (a user error for any other chain)."""
    if chain.count not in (2, 3):
        raise GraphError(f"ikRPsolver / ikSCsolver solve chains of 2 or 3 joints; this chain has {chain.count} "
                         "(use ikSplineSolver, or split the chain)")
    return chain.count - 1


def solve_planar_chain(chain: Chain, goal, *, pole=None, twist=None, plane_normal=None, stretch=None,
                       carry=None):
    """RP / SC solve of a 1- or 2-bone chain in the start parent's space.

    ``goal (..., 3)``; ``pole (..., 3)`` (RP) or ``plane_normal (..., 3)`` (SC: the wanted
    plane normal, e.g. the handle-rotated reference normal); ``twist (...)`` radians (RP).
    Returns ``(rotates (..., B, 3), scale (...))`` with B = J − 1 bones; ``scale`` is the
    stretch factor (a constant 1 without stretch).

    The two-bone solve of rigging-math §3, per frame in scalars and 3-vector components:
    the first bone at ``cos α``, ``sin α`` from start → goal toward the bend direction ``u``,
    the elbow bend ``cos β``, ``sin β``, and each joint's rotation as the seven matrix
    entries its Euler angles need (see :class:`_PlanarReference`).
    """
    comps = (lambda v: None if v is None else vector_components(v))
    return _solve_planar(chain, vector_components(goal), pole=comps(pole), twist=twist,
                         plane_normal=comps(plane_normal), stretch=stretch, carry=carry)


def _solve_planar(chain: Chain, goal, *, pole=None, twist=None, plane_normal=None, stretch=None, carry=None,
                  ref=None):
    """:func:`solve_planar_chain` with ``goal``, ``pole`` and ``plane_normal`` as components (see
    :func:`autorig.math.components.vector_components`); ``ref``: the chain's :class:`_PlanarReference`
    when the caller has it."""
    bones = _planar_bones(chain)
    if ref is None:
        ref = _planar_reference(chain)
    A = vector_components(chain.translate[..., 0, :])
    dist, n = _goal_direction(tuple(g - x for g, x in zip(goal, A)), ref.direction, carry)
    # bend direction u (⊥ n): pole, or the SC plane normal, or the preferred-angle plane

    def pref_u():                                             # only needed for degenerate poles
        return cross(vector_from_components(n), ref.N)

    if plane_normal is not None:
        pole = components_cross(n, plane_normal)
        twist = None
    u = _bend_direction(n, pole, twist, pref_u, carry)
    scale = np.ones(())
    if stretch is not None and np.any(_f(stretch) != 0.0):
        total = np.sum(ref.lengths, axis=-1)
        scale = 1.0 + _f(stretch) * (np.maximum(1.0, dist / np.maximum(total, _EPS)) - 1.0)
    a = ref.lengths[..., 0] * scale
    if bones == 2:
        b = ref.lengths[..., 1] * scale
        d = np.maximum(np.clip(dist, np.abs(a - b), a + b), _EPS)
        cos_a = np.clip((a * a + d * d - b * b) / (2.0 * np.maximum(a, _EPS) * d), -1.0, 1.0)
        sin_a = np.sqrt(np.maximum(0.0, 1.0 - cos_a * cos_a))
        # second bone b·d₂ = (d − a cos α)·n − a sin α·u, so cos β = d₁·d₂, sin β = N·(d₁ × d₂)
        x2 = d - a * cos_a
        y2 = -a * sin_a
        l2 = np.sqrt(x2 * x2 + y2 * y2)
        short = l2 <= _EPS
        if np.any(short):                                      # a zero second bone: no bend
            x2, y2, l2 = np.where(short, 1.0, x2), np.where(short, 0.0, y2), np.where(short, 1.0, l2)
        cos_b = (cos_a * x2 + sin_a * y2) / l2
        sin_b = (sin_a * x2 - cos_a * y2) / l2
    else:
        cos_a, sin_a = 1.0, 0.0
    # joint 0 in its jointOrient's frame: M₀ = JO₀ᵀ [d₁, N × d₁, N] C₀ with N = u × n and
    # [d₁, N × d₁, N] C₀ = n ⊗ (cos α C₀[0] + sin α C₀[1]) + u ⊗ (sin α C₀[0] − cos α C₀[1])
    #                    + N ⊗ C₀[2]
    if ref.G is not None:
        G = matrix_components(ref.G)
        n, u = components_apply(G, n), components_apply(G, u)
    N = components_cross(u, n)
    lead = np.broadcast_shapes(*(np.shape(x) for x in n + u), np.shape(cos_a), ref.C0.shape[:-2])
    C0 = ref.C0
    xs = [_sum_of(((C0[..., 0, c], cos_a), (C0[..., 1, c], sin_a))) for c in range(3)]
    ys = [_sum_of(((C0[..., 0, c], sin_a), (-C0[..., 1, c], cos_a))) for c in range(3)]
    rot = np.empty((bones,) + lead + (3,))   # joint-major: each joint's outRotate is contiguous
    euler_from_entries(lambda r, c: _sum_of(((xs[c], n[r]), (ys[c], u[r]), (C0[..., 2, c], N[r]))),
              chain.rotate_order[0], lead, out=rot[0])
    if bones == 2:
        K1, K2, K3 = ref.K1, ref.K2, ref.K3
        euler_from_entries(lambda r, c: _sum_of(((K1[..., r, c], cos_b), (K2[..., r, c], sin_b))) + K3[..., r, c],
                  chain.rotate_order[1], lead, out=rot[1])
    return np.moveaxis(rot, 0, -2), scale


def stretch_outputs(chain: Chain, scale, root=None):
    """``outTranslate`` (joint 0: ``root``, default its rest translate; joints 1 … J−1: rest
    translate × scale) and ``outScale`` (joints 0 … J−2: 1 + (scale − 1)·|bone axis| per
    component, i.e. (s, 1, 1) for X-aligned bones)."""
    scale = _f(scale)
    tr, sc = {0: chain.translate[..., 0, :] if root is None else root}, {}
    for k in range(1, chain.count):
        t = chain.translate[..., k, :]
        tr[k] = t * scale[..., None]
        axis = np.abs(normalize(t))
        sc[k - 1] = 1.0 + (scale[..., None] - 1.0) * axis
    return tr, sc


# =========================================================================== node

_JOINT = Attr("joint", "compound", multi=True, children=(
    Attr("jointTranslate", "double3"),
    Attr("jointOrient", "double3", angle=True),
    Attr("jointRotateAxis", "double3", angle=True),
    Attr("jointRotateOrder", "enum", default=0, enum=_ROTATE_ORDERS),
    Attr("jointPreferredAngle", "double3", angle=True),
))

D_WORLD_UP_TYPES = ("sceneUp", "objectUp", "objectUpStartEnd", "objectRotationUp", "objectRotationUpStartEnd",
                    "vector", "vectorStartEnd", "relative")
D_WORLD_UP_AXES = ("positiveY", "negativeY", "closestY", "positiveZ", "negativeZ", "closestZ",
                   "positiveX", "negativeX", "closestX")


@register_node
class IkHandle(NodeType):
    """ikHandle: IK solve of a joint chain into per-joint ``outRotate`` (see the module docstring)."""

    type_name = "ikHandle"
    attributes = (
        Attr("solver", "enum", default="ikRPsolver", enum=SOLVERS),
        Attr("startJointParentMatrix", "matrix"),
        Attr("restStartJointParentMatrix", "matrix",
             description="ikSCsolver: the start joint parent's world matrix at rest"),
        _JOINT,
        Attr("handleMatrix", "matrix", description="the handle's (goal's) world matrix"),
        Attr("poleVector", "double3", description="world direction start joint → pole (0 = preferred plane)"),
        Attr("twist", "double", angle=True, keyable=True),
        Attr("roll", "double", angle=True, keyable=True),
        Attr("offset", "double", min=0.0, max=1.0, description="ikSplineSolver: start along the curve (0..1)"),
        Attr("stretch", "double", default=0.0, min=0.0, max=1.0, keyable=True),
        Attr("restArcLength", "double", default=0.0,
             description="ikSplineSolver stretch: rest curve length (0 = the chain's length)"),
        Attr("inCurve", "nurbsCurve"),
        Attr("dTwistControlEnable", "bool", default=False),
        Attr("dWorldUpType", "enum", default="sceneUp", enum=D_WORLD_UP_TYPES),
        Attr("dWorldUpAxis", "enum", default="positiveY", enum=D_WORLD_UP_AXES),
        Attr("dWorldUpVector", "double3", default=(0.0, 1.0, 0.0)),
        Attr("dWorldUpVectorEnd", "double3", default=(0.0, 1.0, 0.0)),
        Attr("dWorldUpMatrix", "matrix"),
        Attr("dWorldUpMatrixEnd", "matrix"),
        Attr("outRotate", "double3", angle=True, output=True, multi=True),
        Attr("outTranslate", "double3", output=True, multi=True),
        Attr("outScale", "double3", output=True, multi=True),
    )

    def compute(self, inp):
        chain = chain_from_inputs(inp.multi("joint"))
        solver = _scalar_enum(inp["solver"])
        if np.ndim(solver):
            raise GraphError(f"{inp.node}.solver cannot be animated")
        pm = _f(inp["startJointParentMatrix"])
        identity = pm.ndim == 2 and np.array_equal(pm, np.eye(4))
        stretch = _f(inp["stretch"])
        if solver == 2:
            from autorig.graph.nodes.ik_spline import solve_spline_ik

            rot, scale, root = solve_spline_ik(chain, inp, np.eye(4) if identity else affine_inverse(pm))
        else:
            root = None
            hm = _f(inp["handleMatrix"])
            space = None if identity else _ParentSpace(pm)
            goal = vector_components(hm[..., :3, 3])
            if space is not None:
                goal = space.point(goal)
            if solver == 1:
                pole = _f(inp["poleVector"])
                pole = None if _is_zero_const(pole) else vector_components(pole)
                if pole is not None and space is not None:
                    pole = space.vector(pole)
                rot, scale = _solve_planar(chain, goal, pole=pole, twist=_f(inp["twist"]), stretch=stretch,
                                           carry=inp.carry)
            else:
                _planar_bones(chain)
                ref = _planar_reference(chain)
                rest = _f(inp["restStartJointParentMatrix"])
                n_world = orthonormal_apply(hm, vector_components(transform_vectors(orthonormalize(rest), ref.N)))
                # into the parent's space as a normal (see _ParentSpace.normal)
                n_local = n_world if space is None else space.normal(n_world)
                rot, scale = _solve_planar(chain, goal, plane_normal=n_local, stretch=stretch, carry=inp.carry,
                                           ref=ref)
        out = {"outRotate": {k: rot[..., k, :] for k in range(chain.count - 1)}}
        # the stretch outputs are computed only if read (most rigs connect outRotate alone)
        stretched = []

        def stretch_output(i):
            if not stretched:
                stretched.extend(stretch_outputs(chain, scale, root))
            return stretched[i]

        out["outTranslate"] = lambda: stretch_output(0)
        out["outScale"] = lambda: stretch_output(1)
        return out


def _is_zero_const(v) -> bool:
    return v.ndim == 1 and not np.any(v)
