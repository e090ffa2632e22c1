"""Constraints (thesis 3.3.1–3.3.5, 3.3.9; rigging-math §2): Maya's constraint nodes, batched.

Node types: ``pointConstraint``, ``orientConstraint``, ``parentConstraint``,
``scaleConstraint``, ``aimConstraint``, ``normalConstraint``, ``pointOnPolyConstraint``
and ``poleVectorConstraint`` (feeds ``ikHandle.poleVector``).

How a component wires one (what Maya's ``pointConstraint`` / ``orientConstraint`` …
commands connect), for a constrained node ``c`` and targets ``t0, t1``::

    g.create_node("parentConstraint", "c_parentConstraint1")
    for i, t in enumerate(("t0", "t1")):
        g.connect(f"{t}.translate",    f"c_parentConstraint1.target[{i}].targetTranslate")
        g.connect(f"{t}.rotate",       f"c_parentConstraint1.target[{i}].targetRotate")
        g.connect(f"{t}.rotateOrder",  f"c_parentConstraint1.target[{i}].targetRotateOrder")
        g.connect(f"{t}.jointOrient",  f"c_parentConstraint1.target[{i}].targetJointOrient")   # joints
        g.connect(f"{t}.rotatePivot",  f"c_parentConstraint1.target[{i}].targetRotatePivot")   # transforms
        g.connect(f"{t}.parentMatrix", f"c_parentConstraint1.target[{i}].targetParentMatrix")
        # maintain offset: set targetOffsetTranslate/-Rotate from parent_offset(...) below
    g.connect("c.parentInverseMatrix", "c_parentConstraint1.constraintParentInverseMatrix")
    g.connect("c.rotateOrder",         "c_parentConstraint1.constraintRotateOrder")
    g.connect("c.jointOrient",         "c_parentConstraint1.constraintJointOrient")  # joints
    g.connect("c_parentConstraint1.constraintTranslate", "c.translate")
    g.connect("c_parentConstraint1.constraintRotate",    "c.rotate")

A simpler, equivalent wiring connects ``t.worldMatrix -> target[i].targetParentMatrix``
and leaves the target's local attributes at their defaults (zero/identity).

aimConstraint / normalConstraint also read the constrained node's position
(``c.translate -> constraintTranslate``, plus its pivots) and an up object
(``up.worldMatrix -> worldUpMatrix``). normalConstraint targets are world-space geometry
(``surfaceShape.worldSpace`` or a mesh -> ``target[i].targetGeometry``);
pointOnPolyConstraint targets are ``target[i].targetMesh`` with ``targetU``/``targetV``.
poleVectorConstraint feeds ``ikHandle.poleVector`` (see :mod:`autorig.graph.nodes.ik`):
``pole.worldMatrix -> target[0].targetParentMatrix``, ``j0.parentMatrix -> pivotSpace``,
``j0.translate -> constraintRotatePivot``.

Conventions (rigging-math §1–§2):

- The target's world matrix is ``targetParentMatrix @ L`` with the local
  ``L = T @ RT @ RP @ JO @ R @ RA @ S @ inv(RP)`` (transforms have JO = 0; joints have
  no pivots; the scale pivot is taken at the rotate pivot). ``targetRotateAxis`` is an
  autorig addition (Maya's constraints ignore a target's rotateAxis); default zero.
- Weights are clipped at 0 and divided by their sum; a zero sum keeps the rest pose
  (``restTranslate`` / ``restRotate``; ``restScale`` for scaleConstraint).
- A world result ``W`` lands in the constrained node's parent space through
  ``constraintParentInverseMatrix``; the rotation is the Gram–Schmidt rotation factor
  of ``cpim @ W`` (Maya's decomposition); for joints ``rotate = inv(JO) @ R @ inv(RA)``,
  decomposed in ``constraintRotateOrder``. Translations move the constrained rotate
  pivot: ``translate = p_local - RT - RP (+ R·RP for the parent constraint)``.
- Offsets are plain attribute values. "Maintain offset" means: compute them once from the
  rest matrices with :func:`point_offset`, :func:`rotation_offset`,
  :func:`parent_offset` or :func:`scale_offset`, then ``set_attr`` them.
- ``interpType`` (orient, parent): ``noFlip`` (history: each target's quaternion keeps the
  sign nearest its previous frame, carried across frame chunks), ``average`` (every target
  in the first one's hemisphere, normalized weighted sum), ``shortest`` / ``longest``
  (sequential slerp along the short / long arc; order dependent), ``cache`` (evaluated
  as noFlip: a batched evaluation *is* the cache). Default ``average``. Where one target carries
  all the weight in every frame (an IK/FK switch at rest), average, shortest and longest follow
  it directly (the blend of one rotation is that rotation); noFlip and cache always blend, to
  keep every target's history.
- History-dependent fallbacks (aim/up parallel, aim target at the pivot) reuse the last
  good frame of the same evaluation, carried across chunks with ``inp.carry``.
"""

from __future__ import annotations

import numpy as np

from autorig.graph.node import Attr, NodeType, register_node
from autorig.math.components import (
    affine_components,
    components_apply,
    components_cross,
    components_matmul,
    components_orthonormal_product,
    components_orthonormalize,
    components_shape,
    components_to_cquat,
    components_to_euler,
    components_transpose,
    contiguous_components,
    cquat_dot,
    cquat_multiply,
    cquat_slerp,
    cquat_to_components,
    euler_from_entries,
    euler_to_components,
    euler_to_cquat,
    linear_combination,
    matrix_components,
    matrix_from_components,
    orthonormal_components,
    quat_pack,
    quat_split,
    quat_to_components,
    vector_components,
    vector_from_components,
)
from autorig.math import (
    cross,
    dot,
    euler_to_matrix,
    frame_from_axes,
    least_parallel_axis,
    matrix_to_euler,
    norm,
    normalize,
    orthonormalize,
    quat_between,
    quat_normalize,
    transform_points,
    transform_vectors,
)

__all__ = [
    "surface_normal_at_closest",
    "uv_pin_frames",
    "INTERP_TYPES",
    "WORLD_UP_TYPES",
    "local_transform_matrix",
    "normalized_weights",
    "hold_last_good",
    "blend_points",
    "blend_rotations",
    "world_up_vector",
    "aim_rotation",
    "local_rotate_from_world",
    "translate_for_pivot",
    "translate_for_local_matrix",
    "point_offset",
    "rotation_offset",
    "parent_offset",
    "scale_offset",
]

INTERP_TYPES = ("noFlip", "average", "shortest", "longest", "cache")
WORLD_UP_TYPES = ("scene", "object", "objectrotation", "vector", "none")

_EPS = 1e-12
# |a × u| below this (both unit) counts as "aim parallel to up" (about 0.00006°).
_PARALLEL_EPS = 1e-9


def _f(x) -> np.ndarray:
    return np.asarray(x, dtype=np.float64)


# =========================================================================== frames and matrices

def _is_zero(a) -> bool:
    """True for an all-zero constant (no frame axis). (ndarray methods: cheaper than np.any per call.)"""
    a = np.asarray(a)
    return a.ndim <= 1 and not a.any()


def _rot_or_none(angles, order="xyz"):
    """Rotation matrix of Euler angles, or None for an all-zero constant (saves a matmul)."""
    if _is_zero(angles):
        return None
    return euler_to_matrix(_f(angles), order)


def _mm(a, b):
    """``a @ b`` where either may be None (identity)."""
    if a is None:
        return b
    if b is None:
        return a
    return a @ b


def _t(m):
    return None if m is None else np.swapaxes(m, -1, -2)


def local_transform_matrix(translate=None, rotate=None, rotate_order=0, joint_orient=None,
                           rotate_axis=None, rotate_pivot=None, rotate_translate=None,
                           scale=None) -> np.ndarray:
    """Local matrix ``T @ RT @ RP @ JO @ R @ RA @ S @ inv(RP)`` → ``(..., 4, 4)``.

    Inputs ``(..., 3)`` (angles in radians), each optional. This is a transform's
    (``joint_orient`` = 0) or a joint's (no pivots) local matrix with the scale pivot at
    the rotate pivot, and with no shear and no inverse-scale compensation.
    """
    rot = _mm(_mm(_rot_or_none(joint_orient), _rot_or_none(rotate, rotate_order)), _rot_or_none(rotate_axis))
    parts = [x for x in (translate, rotate, joint_orient, rotate_axis, rotate_pivot, rotate_translate, scale)
             if x is not None]
    lead = np.broadcast_shapes(*(np.shape(x)[:-1] for x in parts)) if parts else ()
    if rot is not None:
        lead = np.broadcast_shapes(lead, rot.shape[:-2])
    m3 = np.broadcast_to(np.eye(3), lead + (3, 3)) if rot is None else np.broadcast_to(rot, lead + (3, 3))
    if scale is not None:
        m3 = m3 * _f(scale)[..., None, :]
    t = np.zeros(lead + (3,))
    if translate is not None:
        t = t + _f(translate)
    if rotate_translate is not None:
        t = t + _f(rotate_translate)
    if rotate_pivot is not None and not _is_zero(rotate_pivot):
        rp = _f(rotate_pivot)
        t = t + rp - transform_vectors(m3, rp)
    out = np.zeros(lead + (4, 4))
    out[..., :3, :3] = m3
    out[..., :3, 3] = t
    out[..., 3, 3] = 1.0
    return out


def translate_for_pivot(pivot_local, rotate_pivot=None, rotate_translate=None) -> np.ndarray:
    """``translate`` that puts the constrained rotate pivot at ``pivot_local (..., 3)`` (parent space).

    The pivot point of ``T @ RT @ RP @ R … @ inv(RP)`` is ``T + RT + RP``.
    """
    t = _f(pivot_local)
    if rotate_pivot is not None:
        t = t - _f(rotate_pivot)
    if rotate_translate is not None:
        t = t - _f(rotate_translate)
    return t


def translate_for_local_matrix(local_t, local_rot, rotate_pivot=None, rotate_translate=None) -> np.ndarray:
    """``translate`` whose local matrix has origin ``local_t (..., 3)`` given its rotation
    ``local_rot (..., 3, 3)`` (JO·R·RA): ``T = t - RT - RP + R·RP``."""
    t = _f(local_t)
    if rotate_translate is not None:
        t = t - _f(rotate_translate)
    if rotate_pivot is not None and not _is_zero(rotate_pivot):
        rp = _f(rotate_pivot)
        t = t - rp + transform_vectors(local_rot, rp)
    return t


def local_rotate_from_world(world_rot, parent_inverse=None, joint_orient=None, rotate_axis=None,
                            rotate_order=0) -> np.ndarray:
    """Euler ``rotate (..., 3)`` (radians) giving world rotation ``world_rot (..., 3, 3)``.

    ``L = orthonormalize(cpim @ world_rot)`` (parent space), then
    ``rotate = inv(JO) @ L @ inv(RA)`` decomposed in ``rotate_order`` (rigging-math §2).
    """
    local = world_rot
    if parent_inverse is not None:
        pim = _f(parent_inverse)[..., :3, :3]
        if not (pim.ndim == 2 and np.allclose(pim, np.eye(3), rtol=0, atol=1e-15)):
            local = orthonormalize(pim @ world_rot)
    jo = _rot_or_none(joint_orient)
    ra = _rot_or_none(rotate_axis)
    r = _mm(_mm(_t(jo), local), _t(ra))
    return matrix_to_euler(r, rotate_order)


def _is_identity(m) -> bool:
    m = np.asarray(m)
    return m.ndim == 2 and bool((m == np.eye(m.shape[0])).all())


def _rotation_identity(parent_inverse) -> bool:
    """True for a constant parent inverse whose 3×3 is the identity (to 1e-15): no parent space to enter."""
    pim = _f(parent_inverse)
    return pim.ndim == 2 and float(np.abs(pim[:3, :3] - np.eye(3)).max()) <= 1e-15


def _local_rotation_comp(world_c, parent_inverse, right=None):
    """``orthonormalize(cpim @ R @ right)`` in components (``R`` itself when cpim is a constant
    identity and there is no ``right``, a rotation ``(..., 3, 3)`` or None). Only the two columns
    Gram–Schmidt reads are multiplied, except for degenerate frames."""
    if right is not None:
        rc = matrix_components(right)
        r2 = components_matmul(world_c, rc, cols=2)

        def full():
            return components_matmul(world_c, rc)
    else:
        r2 = world_c

        def full():
            return world_c
    if parent_inverse is None or _rotation_identity(parent_inverse):
        return full()
    pim = _f(parent_inverse)
    a = pim if pim.ndim > 2 else matrix_components(pim)
    return components_orthonormalize(components_matmul(a, r2, cols=2), full=lambda: components_matmul(a, full()))


def _joint_euler(r, joint_orient, rotate_axis, rotate_order, right=None, parent=None) -> np.ndarray:
    """``rotate (..., 3)``: ``inv(JO) @ L @ right @ inv(RA)`` of the component matrix ``r = L``,
    decomposed in ``rotate_order`` (rigging-math §2); ``right``: an optional rotation
    ``(..., 3, 3)`` (an offset), folded with ``inv(RA)`` into one factor. ``parent``: an optional
    rotation factor ``(..., ≥3, ≥3)`` on the left, ``L = parent @ r`` (a rigid parent inverse: the
    product is a rotation already, no Gram–Schmidt). Only the seven entries the decomposition reads
    are formed (see :func:`_product_entries`; with ``parent``, ``r @ right`` is its right factor)."""
    jo = _rot_or_none(joint_orient)
    ra = _rot_or_none(rotate_axis)
    right = _mm(right, _t(ra))
    lead = np.broadcast_shapes(components_shape(r), *(np.shape(x)[:-2] for x in (jo, right, parent) if x is not None))
    right = None if right is None else matrix_components(right)
    if parent is not None:
        parent = _f(parent)
        r, right = (contiguous_components(parent) if parent.ndim > 2 else matrix_components(parent),
                    r if right is None else components_matmul(r, right))
    entry = _product_entries(None if jo is None else components_transpose(matrix_components(jo)), r, right)
    if not lead:
        return components_to_euler(tuple(tuple(entry(i, j) for j in range(3)) for i in range(3)), rotate_order)
    return euler_from_entries(entry, rotate_order, lead)


def _product_entries(left, m, right):
    """``entry(r, c)`` of ``left @ m @ right`` for component matrices (``left`` / ``right`` None: the
    identity). Each entry of ``m @ right`` is formed once, on demand, and only where ``left``'s
    coefficient is not a constant zero (constant factors skip their zero and one entries)."""
    cache = {}

    def m_right(a, c):
        v = cache.get((a, c))
        if v is None:
            v = m[a][c] if right is None else linear_combination(m[a], (right[0][c], right[1][c], right[2][c]))
            cache[(a, c)] = v
        return v

    def entry(r, c):
        if left is None:
            return m_right(r, c)
        row = left[r]
        used = [a for a in range(3) if not (isinstance(row[a], float) and row[a] == 0.0)]
        return linear_combination([row[a] for a in used], [m_right(a, c) for a in used])

    return entry


def _rotate_output(world, inp) -> np.ndarray:
    """Shared tail of the rotation constraints: world rotation (component matrix, passed without
    keeping it) → times ``offset`` → constrained parent space → ``constraintRotate (..., 3)``.
    With no parent space to enter, the offset joins inv(RA) as one constant right factor; a rigid
    parent inverse (``inp.rigid``) enters as the left factor of the entries, without Gram–Schmidt."""
    off = _rot_or_none(inp["offset"])
    cpim = inp["constraintParentInverseMatrix"]
    jo, ra = inp["constraintJointOrient"], inp["constraintRotateAxis"]
    order = _scalar_enum(inp["constraintRotateOrder"])
    if _rotation_identity(cpim):
        return _joint_euler(world, jo, ra, order, right=off)
    if inp.rigid("constraintParentInverseMatrix"):   # cpim @ world is a rotation: no Gram–Schmidt
        return _joint_euler(world, jo, ra, order, right=off, parent=cpim)
    return _joint_euler(_local_rotation_comp(world, cpim, off), jo, ra, order)


# =========================================================================== weights and history

def normalized_weights(weights):
    """``w (..., n)`` → ``(w / Σw, active (...))``; negative weights count as 0.

    ``active`` is False where the sum is 0 (the constraint then keeps the rest pose);
    there the returned weights are 0 (no NaN).
    """
    w = np.maximum(_f(weights), 0.0)
    total = np.sum(w, axis=-1)
    active = total > _EPS
    if np.all(active):
        return w / total[..., None], active
    return np.where(active[..., None], w / np.where(active, total, 1.0)[..., None], 0.0), active


def hold_last_good(value, good, carry: dict | None = None, key: str = "last_good"):
    """Replace bad frames of ``value (F, ...)`` by the latest good frame before them.

    ``good (F,)`` bool. Frames before the first good one take ``carry[key]`` (the last good
    value of the previous chunk) when there is one. Returns ``(filled, has)`` where ``has``
    is False for frames that still have no good value. Stores the chunk's last good value in
    ``carry[key]``. A constant (no frame axis: ``good`` is 0-d) has no history: returned as is.
    Vectorised: the index of the latest good frame is a running maximum.
    """
    value = _f(value)
    good = np.asarray(good, dtype=bool)
    if good.ndim == 0:
        return value, good
    n = good.shape[0]
    idx = np.where(good, np.arange(n), -1)
    idx = np.maximum.accumulate(idx)
    has = idx >= 0
    filled = value[np.maximum(idx, 0)]
    if carry is not None:
        prev = carry.get(key)
        if prev is not None and not np.all(has):
            filled = np.where(has.reshape((n,) + (1,) * (filled.ndim - 1)), filled, prev)
            has = np.ones_like(has)
        if np.any(good):
            carry[key] = value[idx[-1]].copy()
    return filled, has


def _frames_of(*arrays_and_core) -> tuple:
    """Leading (frame) shape of ``(array, core_ndim)`` pairs."""
    return np.broadcast_shapes(*(np.shape(a)[: np.ndim(a) - c] for a, c in arrays_and_core))


# =========================================================================== blending

def blend_points(points, weights) -> np.ndarray:
    """Weighted mean ``Σ wᵢ pᵢ`` of ``points (..., n, 3)`` with normalized ``weights (..., n)``."""
    return np.sum(_f(points) * _f(weights)[..., None], axis=-2)


def blend_rotations(q, weights, interp, carry: dict | None = None, key: str = "noflip") -> np.ndarray:
    """Blend ``n`` rotations ``q (..., n, 4)`` with normalized ``weights (..., n)`` → ``(..., 4)``.

    ``interp`` is an ``INTERP_TYPES`` index or name (rigging-math §2, thesis 3.3.5 and 4.4):

    - average: each ``qᵢ`` moved into ``q₀``'s hemisphere, weighted sum, normalized.
    - shortest / longest: ``q₀`` slerped toward each next target by ``wᵢ / Σ_{j≤i} wⱼ``
      along the short / long arc; with two targets at 50/50 between identity and
      rotY(170°) shortest gives +85° and rotY(190°) gives −85° (the 180° flip).
    - noFlip / cache: as average, but each target keeps the quaternion sign nearest its
      previous frame (batched: cumulative sign continuity over the frame axis, the first
      axis of ``q``; carried across chunks in ``carry[key]``), so a target sweeping past
      180° relative to another never flips the result.

    The frame axis (for noFlip) is axis 0 of a ``(F, n, 4)`` input.
    """
    q = _f(q)
    w = _f(weights)
    n = q.shape[-2]
    out = _blend_quats_c([quat_split(q[..., i, :]) for i in range(n)], [w[..., i] for i in range(n)],
                         interp, carry, key)
    return quat_pack(out, np.broadcast_shapes(q.shape[:-2], w.shape[:-1]))


def _blend_quats_c(qs, ws, interp, carry: dict | None = None, key: str = "noflip", unit: bool = False):
    """:func:`blend_rotations` of ``n`` component quaternions ``qs`` (see :func:`quat_split`) with
    normalized weights ``ws`` (a list of ``n`` arrays ``(...)`` or floats) → a component quaternion.
    ``unit=True``: the quaternions are unit already (see :func:`cquat_slerp`)."""
    interp = _interp_index(interp)
    n = len(qs)
    if n == 1:
        return quat_split(quat_normalize(quat_pack(qs[0])))
    if interp == 1:
        # quat_average: every target in the first one's hemisphere, weighted sum, normalized
        total = [ws[0] * x for x in qs[0]]
        for i in range(1, n):
            wi = (1.0 - 2.0 * (cquat_dot(qs[i], qs[0]) < 0.0)) * ws[i]   # ±1 (cheaper than np.where of scalars)
            total = [t + wi * x for t, x in zip(total, qs[i])]
        return _qnormalize_or_c(total, qs[0])
    if interp in (0, 4):
        return _blend_no_flip_c(qs, ws, carry, key)
    path = "shortest" if interp == 2 else "longest"
    out = qs[0]
    acc = ws[0]
    for i in range(1, n):
        wi = ws[i]
        acc = acc + wi
        big = acc > _EPS
        t = wi / acc if np.all(big) else np.where(big, wi / np.where(big, acc, 1.0), 0.0)
        out = cquat_slerp(out, qs[i], t, path, unit=unit)
    return out


def _interp_index(interp) -> int:
    """``INTERP_TYPES`` index of an ``interpType`` value (name, int, or an array: its first element)."""
    if isinstance(interp, str):
        return INTERP_TYPES.index(interp)
    return int(np.asarray(interp).reshape(-1)[0]) if np.ndim(interp) else int(interp)


def _sole_target(ws, interp) -> int | None:
    """Index of the one target that carries all the weight, or None.

    ``ws``: the normalized weight list (:func:`_weight_list`). When every other target's weight is
    0 in every frame (an IK/FK switch resting on one side), the history-free blends (average,
    shortest, longest) give that target's rotation (up to the quaternion's sign, i.e. the same
    rotation), so it can be taken as it is. noFlip and cache keep their per-target history
    (``inp.carry``), so they always blend."""
    if len(ws) == 1:
        return 0
    if _interp_index(interp) in (0, 4):
        return None
    live = [i for i, w in enumerate(ws) if np.any(w != 0.0)]
    return live[0] if len(live) == 1 else None


def _qnormalize_or_c(v, fallback):
    """``v / |v|`` (component quaternions); where ``|v| ≤ 1e-12``, the unit ``fallback`` (identity if zero)."""
    length = np.sqrt(cquat_dot(v, v))
    ok = length > _EPS
    if np.all(ok):
        return tuple(x / length for x in v)
    lead = np.broadcast_shapes(np.shape(length), components_shape(fallback))
    fb = quat_normalize(np.broadcast_to(quat_pack(fallback), lead + (4,)))
    safe = np.where(ok, length, 1.0)
    return tuple(np.where(ok, x / safe, fb[..., c]) for c, x in enumerate(v))


def _blend_no_flip_c(qs, ws, carry, key):
    """noFlip / cache blend of component quaternions (see :func:`blend_rotations`): each target's
    track made sign-continuous over the frame axis (the first track frame takes the hemisphere of the
    previous chunk's last aligned quaternion, ``carry[key] (n, 4)``, or at the start of an evaluation
    target 0's), weighted sum, normalized; a vanishing sum keeps the previous frame's result."""
    n = len(qs)
    lead = components_shape(*qs)
    w_shapes = {np.shape(w) for w in ws}
    if w_shapes != {lead}:
        lead = np.broadcast_shapes(lead, *w_shapes)
    if len(lead) > 1:
        raise ValueError("noFlip blending expects (F, n, 4) or (n, 4) quaternions")
    if not lead:  # constants have no history: every target in target 0's hemisphere, as average
        signs = [np.where(cquat_dot(q, qs[0]) < 0.0, -1.0, 1.0) for q in qs]
    else:
        qs = [tuple(x if np.shape(x) == lead else np.broadcast_to(x, lead) for x in q) for q in qs]
        prev = None if carry is None else carry.get(key)
        if prev is None or prev.shape != (n, 4):
            first = [np.array([x[0] for x in q]) for q in qs]
            prev = np.stack([f * (-1.0 if f @ first[0] < 0.0 else 1.0) for f in first])
        signs, last = [], []
        for q, p in zip(qs, prev):
            d = np.empty(lead)
            d[0] = q[0][0] * p[0] + q[1][0] * p[1] + q[2][0] * p[2] + q[3][0] * p[3]
            d[1:] = cquat_dot([x[1:] for x in q], [x[:-1] for x in q])
            flips = np.logical_xor.accumulate(d < 0.0)   # odd number of sign changes so far: flip
            sign = 1.0 - 2.0 * flips   # ±1 (cheaper than np.where of scalars)
            signs.append(sign)
            last.append([x[-1] * sign[-1] for x in q])
        if carry is not None:
            carry[key] = np.array(last)
    total = None
    for q, sign, w in zip(qs, signs, ws):
        ws_i = sign * w
        total = [ws_i * x for x in q] if total is None else [t + ws_i * x for t, x in zip(total, q)]
    length = np.sqrt(cquat_dot(total, total))
    good = length > 1e-9
    if np.all(good):
        out = tuple(x / length for x in total)
        if carry is not None and lead:
            carry[key + "_out"] = np.array([x[-1] for x in out])
        return out
    # exactly opposite targets (e.g. 50/50 with a 360° relative turn): the sum vanishes;
    # keep the previous frame's result rather than jumping
    safe = np.where(good, length, 1.0)
    out = quat_pack(tuple(x / safe for x in total), np.shape(length))
    out, has = hold_last_good(out, good, carry, key + "_out")
    first = np.broadcast_to(quat_pack(qs[0], lead), out.shape)
    return quat_split(quat_normalize(np.where(np.asarray(has)[..., None], out, first)))


# =========================================================================== aim

def world_up_vector(world_up_type, pivot, world_up_vector=(0.0, 1.0, 0.0), world_up_matrix=None) -> np.ndarray:
    """World up ``u (..., 3)`` per ``worldUpType`` (rigging-math §2; thesis 3.3.1).

    scene (0): (0, 1, 0); object (1): toward the up object's origin
    (``world_up_matrix`` translation − ``pivot``; the world origin if unset);
    objectrotation (2): ``world_up_vector`` rotated by the up object; vector (3):
    ``world_up_vector``; none (4): zero (the caller uses the minimal rotation).
    ``world_up_type`` may be an int array (per frame); the result broadcasts.
    """
    wut = np.asarray(world_up_type)
    pivot = _f(pivot)
    wuv = _f(world_up_vector)
    wum = np.eye(4) if world_up_matrix is None else _f(world_up_matrix)

    def one(t):
        if t == 0:
            return np.array([0.0, 1.0, 0.0])
        if t == 1:
            return wum[..., :3, 3] - pivot
        if t == 2:
            return transform_vectors(wum, wuv)
        if t == 3:
            return wuv
        return np.zeros(3)

    if wut.ndim == 0:
        return _f(one(int(wut)))
    cases = [np.broadcast_to(one(t), np.broadcast_shapes(wut.shape + (3,), np.shape(one(t)))) for t in range(5)]
    out = cases[4]
    for t in range(4):
        out = np.where((wut == t)[..., None], cases[t], out)
    return out


def aim_rotation(aim, up, aim_vector=(1.0, 0.0, 0.0), up_vector=(0.0, 1.0, 0.0), *, minimal=False,
                 carry: dict | None = None, rest_aim=None) -> np.ndarray:
    """World rotation ``R (..., 3, 3)`` turning ``aim_vector`` along ``aim`` and ``up_vector``
    toward ``up`` (rigging-math §2: ``R = Bw @ Bl.T``).

    ``aim (..., 3)`` is the (unnormalized) direction pivot → target, ``up (..., 3)`` the world
    up. ``minimal=True`` (worldUpType none) ignores ``up`` and returns the shortest-arc
    rotation carrying ``aim_vector`` onto ``aim`` (opposite: 180° about the up axis).

    Both frames come from :func:`autorig.math.frame_from_axes`: the local
    ``Bl = [Â, U', Â × U']`` of the constrained object's axes (a zero aim axis means +X; an up
    axis parallel to it is replaced by the world axis least parallel to the aim axis) and the
    world ``Bw = [a, y, z]`` with ``y`` the up made perpendicular to the aim.

    Degenerate input, documented and finite (axis 0 is frames when inputs are animated):

    - ``up`` parallel to ``aim`` (``|â × û| < 1e-9``) or zero: the up of the last good frame
      is reused (the previous result's Y-side axis, from ``carry`` across chunks); with no
      good frame yet, the world axis least parallel to ``aim``. So aiming straight along
      the up vector gives a valid frame whose up axis is world X (for aim ∥ Y) — finite.
    - ``aim`` zero (target at the pivot): the last good aim is reused, else ``rest_aim``
      (a world direction; default the aim axis itself, i.e. the identity rotation).
    """
    return matrix_from_components(_aim_rotation_comp(aim, up, aim_vector, up_vector, minimal=minimal, carry=carry,
                                         rest_aim=rest_aim))


def _aim_rotation_comp(aim, up, aim_vector=(1.0, 0.0, 0.0), up_vector=(0.0, 1.0, 0.0), *, minimal=False,
                       carry: dict | None = None, rest_aim=None):
    """:func:`aim_rotation` as a component matrix (see :func:`matrix_components`)."""
    aim = _f(aim)
    up = _f(up)
    local = _aim_frame_local(aim_vector, up_vector)
    world = None if minimal else _aim_frame_animated(aim, up, carry)
    if world is not None:
        return world if _is_identity(local) else components_matmul(world, components_transpose(matrix_components(local)))
    a_axis = local[..., :, 0]
    lead = _frames_of((aim, 1), (up, 1))
    a = normalize(aim)
    a_ok = np.any(a != 0.0, axis=-1)
    if not np.all(a_ok):
        a, has = hold_last_good(np.broadcast_to(a, lead + (3,)), np.broadcast_to(a_ok, lead), carry, "aim")
        fallback = a_axis if rest_aim is None else normalize(rest_aim)
        a = np.where(np.asarray(has)[..., None] & np.any(a != 0.0, axis=-1, keepdims=True), a,
                     np.broadcast_to(fallback, np.broadcast_shapes(a.shape, np.shape(fallback))))
    elif carry is not None and a.ndim > 1:
        carry["aim"] = a[-1].copy()
    if minimal:
        # shortest arc; opposite: 180° about the up axis
        return quat_to_components(quat_between(a_axis, a, local[..., :, 1]))
    u = normalize(up)
    side = cross(a, u)
    good = norm(side) > _PARALLEL_EPS
    if not np.all(good):
        lead = np.broadcast_shapes(a.shape[:-1], u.shape[:-1], good.shape)
        # the last good frame's Y-side axis (⊥ its aim) is the best guess of the intended up
        prev_y = normalize(cross(normalize(side), a))
        held, has = hold_last_good(np.broadcast_to(prev_y, lead + (3,)), np.broadcast_to(good, lead),
                                   carry, "up")
        held_ok = np.asarray(has)[..., None] & (norm(cross(a, held))[..., None]
                                                > _PARALLEL_EPS)
        u = np.where(good[..., None], u, np.where(held_ok, held, least_parallel_axis(a)))
    elif carry is not None and u.ndim > 1:
        a_last = a[-1] if a.ndim > 1 else a   # a constant aim (a still target) under an animated up
        carry["up"] = normalize(cross(normalize(side[-1]), a_last))
    frame = frame_from_axes(a, u)
    # each entry is read several times downstream: contiguous copies for animated frames
    world = contiguous_components(frame) if frame.ndim > 2 else matrix_components(frame)
    if _is_identity(local):  # the default axes: aimVector X, upVector Y
        return world
    return components_matmul(world, components_transpose(matrix_components(local)))


# aimVector X, upVector Y: their frame is the identity
_DEFAULT_AIM_AXES = np.array([1.0, 0.0, 0.0, 0.0, 1.0, 0.0]).tobytes()


def _aim_frame_local(aim_vector, up_vector) -> np.ndarray:
    """The constrained object's axes ``Bl (..., 3, 3)`` of :func:`_aim_rotation_comp`:
    ``frame_from_axes(aim_vector, up_vector)``; the default axes (these exact bits, signed zeros
    included) give the identity it returns for them, without building it."""
    a, u = _f(aim_vector), _f(up_vector)
    if a.shape == u.shape == (3,) and a.tobytes() + u.tobytes() == _DEFAULT_AIM_AXES:
        return np.eye(3)
    return frame_from_axes(a, u)


def _aim_frame_animated(aim, up, carry):
    """The world frame ``[a, y, a × y]`` of :func:`_aim_rotation_comp` as a component matrix, for
    animated ``aim (F, 3)`` and an animated ``up (F, 3)`` or constant ``up (3,)`` (worldUpType
    scene or vector) with no degenerate frame (aim zero, up parallel to it): the steps of
    ``normalize``, ``cross``, ``norm`` and :func:`autorig.math.frame_from_axes` on components (the
    same operations in the same order: the same bits), with no packed ``(F, 3)`` or ``(F, 3, 3)``
    intermediates. None for any other input (the caller's general path, which also keeps the
    history in ``carry``); ``carry`` is only written on success, as the general path writes it
    (the last up only for an animated up)."""
    if aim.ndim != 2 or up.shape not in (aim.shape, (3,)):
        return None
    n = np.sqrt(aim[:, 0] * aim[:, 0] + aim[:, 1] * aim[:, 1] + aim[:, 2] * aim[:, 2])
    if not np.all(n > _EPS):
        return None
    a = [aim[:, c] / n for c in range(3)]                                  # normalize(aim)
    n = np.sqrt(up[..., 0] * up[..., 0] + up[..., 1] * up[..., 1] + up[..., 2] * up[..., 2])
    if not np.all(n > _EPS):
        return None
    u = [up[..., c] / n for c in range(3)]                                 # normalize(up)
    side = components_cross(a, u)
    if not np.all(np.sqrt(side[0] * side[0] + side[1] * side[1] + side[2] * side[2]) > _PARALLEL_EPS):
        return None
    # frame_from_axes(a, u): a normalized again, u made perpendicular to it, third column a × y
    length = np.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])
    if np.any(length <= _EPS):
        return None
    inv = 1.0 / length
    p = [x * inv for x in a]
    along = u[0] * p[0] + u[1] * p[1] + u[2] * p[2]
    q = [u[c] - along * p[c] for c in range(3)]
    q_len = np.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2])
    if np.any((q_len <= 1e-9 * np.sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2])) | (q_len <= 1e-300)):
        return None
    inv = 1.0 / q_len
    q = [x * inv for x in q]
    t = components_cross(p, q)
    if carry is not None:
        carry["aim"] = np.array([x[-1] for x in a])
        if up.ndim > 1:
            carry["up"] = normalize(cross(normalize(np.array([x[-1] for x in side])), carry["aim"]))
    return (p[0], q[0], t[0]), (p[1], q[1], t[1]), (p[2], q[2], t[2])


# =========================================================================== maintain-offset helpers

def point_offset(target_pivots_rest, weights, constrained_pivot_rest, parent_inverse_rest=None) -> np.ndarray:
    """pointConstraint ``offset (3,)``: the rest difference in the constrained parent space.

    ``target_pivots_rest (n, 3)`` world rotate pivots of the targets at rest,
    ``weights (n,)``, ``constrained_pivot_rest (3,)`` the constrained object's world pivot,
    ``parent_inverse_rest (4, 4)`` its parentInverseMatrix at rest.
    """
    w, _ = normalized_weights(weights)
    p = blend_points(_f(target_pivots_rest), w)
    pim = np.eye(4) if parent_inverse_rest is None else _f(parent_inverse_rest)
    return transform_points(pim, _f(constrained_pivot_rest)) - transform_points(pim, p)


def rotation_offset(driver_world_rest, constrained_world_rest) -> np.ndarray:
    """orient/aim ``offset (3,)`` radians (xyz Euler): ``inv(R_driver) @ R_constrained`` at rest.

    ``driver_world_rest``: the blended target rotation (orient) or the aim rotation without
    offset (aim), ``(3, 3)`` or ``(4, 4)``; ``constrained_world_rest``: the constrained
    object's world matrix at rest. The constraint applies ``R = R_driver @ R_offset``.
    """
    rd = orthonormalize(driver_world_rest)
    rc = orthonormalize(constrained_world_rest)
    return matrix_to_euler(np.swapaxes(rd, -1, -2) @ rc, "xyz")


def parent_offset(target_world_rest, constrained_world_rest):
    """parentConstraint ``(targetOffsetTranslate (3,), targetOffsetRotate (3,) radians xyz)``.

    ``O = inv(W_target) @ W_constrained`` at rest (rigging-math §2): translation in the
    target's (possibly scaled) space, rotation between the rotation factors, so that
    ``W_target @ O`` reproduces the constrained object exactly as real parenting would.
    """
    from autorig.math import affine_inverse, transform_points  # only maintain-offset setup needs them

    wt = _f(target_world_rest)
    wc = _f(constrained_world_rest)
    t = transform_points(affine_inverse(wt), wc[..., :3, 3])
    r = matrix_to_euler(np.swapaxes(orthonormalize(wt), -1, -2) @ orthonormalize(wc), "xyz")
    return t, r


def scale_offset(target_world_scales_rest, weights, constrained_scale_rest) -> np.ndarray:
    """scaleConstraint ``offset (3,)``: multiplicative, ``s_constrained / s_blended`` at rest.

    Zero blended scale components give offset 1 there.
    """
    w, _ = normalized_weights(weights)
    s = blend_points(_f(target_world_scales_rest), w)
    c = _f(constrained_scale_rest)
    ok = np.abs(s) > _EPS
    return np.where(ok, c / np.where(ok, s, 1.0), 1.0)


# =========================================================================== node plumbing

def _target_attrs(*children: Attr) -> Attr:
    return Attr("target", "compound", multi=True, children=(
        *children,
        Attr("targetWeight", "double", default=1.0, min=0.0, keyable=True),
    ))


_T_TRANSLATE = Attr("targetTranslate", "double3")
_T_ROTATE = Attr("targetRotate", "double3", angle=True)
_T_SCALE = Attr("targetScale", "double3", default=(1.0, 1.0, 1.0))
_T_PARENT = Attr("targetParentMatrix", "matrix")
_T_RP = Attr("targetRotatePivot", "double3")
_T_RT = Attr("targetRotateTranslate", "double3")
_T_JO = Attr("targetJointOrient", "double3", angle=True)
_T_RA = Attr("targetRotateAxis", "double3", angle=True,
             description="autorig addition: the target's rotateAxis (Maya's constraints ignore it)")
_T_RO = Attr("targetRotateOrder", "enum", default=0, enum=("xyz", "yzx", "zxy", "xzy", "yxz", "zyx"))

_ROTATE_ORDERS = ("xyz", "yzx", "zxy", "xzy", "yxz", "zyx")


def _constraint_attrs(rotation: bool = True, translation: bool = True):
    attrs = [Attr("constraintParentInverseMatrix", "matrix")]
    if translation:
        attrs += [Attr("constraintRotatePivot", "double3"), Attr("constraintRotateTranslate", "double3")]
    if rotation:
        attrs += [
            Attr("constraintRotateOrder", "enum", default=0, enum=_ROTATE_ORDERS),
            Attr("constraintJointOrient", "double3", angle=True),
            Attr("constraintRotateAxis", "double3", angle=True),
        ]
    return attrs


def _stack_last(values, core: int):
    """Stack arrays with ``core`` trailing dims along a new axis before them, broadcasting frames."""
    lead = _frames_of(*((v, core) for v in values))
    return np.stack([np.broadcast_to(v, lead + v.shape[v.ndim - core:]) for v in values], axis=len(lead))


def _weight_list(elems) -> tuple:
    """:func:`normalized_weights` of the target elements as a list: ``([wᵢ (...)], active (...))``
    (no stacked ``(..., n)`` array: each weight stays contiguous; constants stay floats or 0-d)."""
    ws = [np.maximum(_f(e["targetWeight"]), 0.0) for _, e in elems]
    total = ws[0]
    for w in ws[1:]:
        total = total + w
    active = total > _EPS
    if active.all():   # (an array or a numpy bool: the method, not np.all's dispatch)
        return [w / total for w in ws], active
    safe = np.where(active, total, 1.0)
    return [np.where(active, w / safe, 0.0) for w in ws], active


def _element_world_quat(e, rigid: bool = False):
    """World rotation of one target element as a component quaternion (see :func:`quat_split`):
    ``q(P) ⊗ q(JO) ⊗ q(R) ⊗ q(RA)``, with ``P`` the rotation factor of ``targetParentMatrix``
    (``rigid``: that matrix is rigid, see :func:`_parent_rotation`)."""
    q = _element_local_quat(e)
    pm = _f(e["targetParentMatrix"])
    if not _is_identity(pm):
        qp = components_to_cquat(_parent_rotation(pm, rigid))
        q = qp if q is None else cquat_multiply(qp, q)
    return (0.0, 0.0, 0.0, 1.0) if q is None else q


def _element_world_rotation(e, rigid: bool = False):
    """World rotation of one target element as a component matrix: ``GS(P) @ JO @ R @ RA`` with
    ``GS(P)`` the rotation factor of ``targetParentMatrix`` (as :func:`_element_world_quat`)."""
    if _is_zero(e["targetJointOrient"]) and _is_zero(e["targetRotateAxis"]):
        local = _rot_comp_or_none(e["targetRotate"], _scalar_enum(e["targetRotateOrder"]))
    else:
        q = _element_local_quat(e)
        local = None if q is None else cquat_to_components(q)
    pm = _f(e["targetParentMatrix"])
    if _is_identity(pm):
        return _IDENTITY_C if local is None else local
    p = _parent_rotation(pm, rigid)
    return p if local is None else components_matmul(p, local)


def _parent_rotation(pm, rigid: bool):
    """Component rotation factor ``GS(P)`` of a target's parent matrix ``pm``; an animated one that
    ``rigid`` (``inp.rigid`` of the plug) proves a rotation already is only copied, no Gram–Schmidt."""
    return contiguous_components(pm) if rigid and pm.ndim > 2 else orthonormal_components(pm)


def _target_rigid(inp, i, e) -> bool:
    """Whether the animated ``target[i].targetParentMatrix`` of element ``e`` is declared rigid for every
    frame by its source (see :meth:`Inputs.rigid`); a constant one, or one with no source, is not."""
    if np.ndim(e["targetParentMatrix"]) <= 2:
        return False
    try:
        return inp.rigid(f"target[{i}].targetParentMatrix")
    except KeyError:   # an element value set without a connection: no declared fact
        return False


def _rot_comp_or_none(angles, order):
    """Component rotation matrix of Euler ``angles`` (see :func:`euler_to_components`), or None for zero."""
    return None if _is_zero(angles) else euler_to_components(angles, order)


def _element_local_quat(e):
    """``q(JO) ⊗ q(R) ⊗ q(RA)`` of one target element (component quaternion), or None when all are zero."""
    q = None
    for angles, order in ((e["targetJointOrient"], 0), (e["targetRotate"], _scalar_enum(e["targetRotateOrder"])),
                          (e["targetRotateAxis"], 0)):
        if _is_zero(angles):
            continue
        qa = euler_to_cquat(angles, order)
        q = qa if q is None else cquat_multiply(q, qa)
    return q


def _rest_where_inactive(value, rest, active):
    """``value`` where the weights are active, else ``rest`` (both broadcast)."""
    if np.asarray(active).all():
        return value
    return np.where(np.asarray(active)[..., None], value, rest)


def _parent_inverse(inp):
    return _f(inp["constraintParentInverseMatrix"])


def _to_local_point(pim, p):
    """``pim @ p`` for points ``p (..., 3)``; a constant identity ``pim`` returns ``p``."""
    return p if _is_identity(pim) else transform_points(pim, p)


def _scalar_enum(v) -> int | np.ndarray:
    v = np.asarray(v)
    if v.ndim == 0:
        return int(v)
    if np.all(v == v.reshape(-1)[0]):
        return int(v.reshape(-1)[0])
    return v


# =========================================================================== nodes

def _blended_target_pivot(inp):
    """The targets' weighted world rotate pivot ``(…, 3)`` and the frames where any weight is set,
    or None without targets (point, pole vector and aim constraints all aim at this point).

    One target at a time (``targetParentMatrix @ (T + RT + RP)``), no stacked matrices; a target
    whose local pivot is the origin is its parent matrix's translation; a lone target needs no
    weighting (its normalized weight is 1 wherever any weight is set).
    """
    elems = inp.multi("target")
    if not elems:
        return None
    w, active = _weight_list(elems)
    p = None
    for i, (_, e) in enumerate(elems):
        local = _f(e["targetTranslate"])
        for name in ("targetRotatePivot", "targetRotateTranslate"):
            if not _is_zero(e[name]):
                local = local + _f(e[name])
        pm = _f(e["targetParentMatrix"])
        if _is_identity(pm):
            world = local
        elif _is_zero(local):
            world = pm[..., :3, 3]
        else:
            world = transform_points(pm, local)
        if len(elems) == 1:   # animated weights still animate the result
            return np.broadcast_to(world, np.broadcast_shapes(np.shape(w[0]) + (3,), world.shape)), active
        term = world * np.asarray(w[i])[..., None]
        p = term if p is None else p + term
    return p, active


@register_node
class PointConstraint(NodeType):
    """pointConstraint: the constrained rotate pivot follows the weighted target pivots.

    ``translate = cpim @ Σ wᵢ rpᵢ + offset − RT − RP`` (rigging-math §2, thesis 3.3.3);
    the targets' rotation never matters. Zero total weight → ``restTranslate``.
    """

    type_name = "pointConstraint"
    attributes = (
        _target_attrs(_T_TRANSLATE, _T_RP, _T_RT, _T_PARENT),
        *_constraint_attrs(rotation=False),
        Attr("offset", "double3"),
        Attr("restTranslate", "double3"),
        Attr("constraintTranslate", "double3", output=True),
    )

    def compute(self, inp):
        rest = _f(inp["restTranslate"])
        blended = _blended_target_pivot(inp)
        if blended is None:
            return {"constraintTranslate": rest}
        p, active = blended
        local = _to_local_point(_parent_inverse(inp), p) + _f(inp["offset"])
        out = translate_for_pivot(local, inp["constraintRotatePivot"], inp["constraintRotateTranslate"])
        return {"constraintTranslate": _rest_where_inactive(out, rest, active)}


@register_node
class PoleVectorConstraint(NodeType):
    """poleVectorConstraint: ``ikHandle.poleVector`` = weighted target position − start joint.

    ``pivotSpace`` is the start joint's parentMatrix and ``constraintRotatePivot`` its
    translate (so no cycle through the joint the IK drives): start = pivotSpace @ translate.
    The result is a direction in the space of ``constraintParentInverseMatrix`` (the IK
    handle's parent; identity = world, which is what ``ikHandle.poleVector`` expects).
    """

    type_name = "poleVectorConstraint"
    attributes = (
        _target_attrs(_T_TRANSLATE, _T_RP, _T_RT, _T_PARENT),
        Attr("constraintParentInverseMatrix", "matrix"),
        Attr("pivotSpace", "matrix"),
        Attr("constraintRotatePivot", "double3"),
        Attr("offset", "double3"),
        Attr("restTranslate", "double3"),
        Attr("constraintTranslate", "double3", output=True),
    )

    def compute(self, inp):
        rest = _f(inp["restTranslate"])
        blended = _blended_target_pivot(inp)
        if blended is None:
            return {"constraintTranslate": rest}
        p, active = blended
        start = _to_local_point(_f(inp["pivotSpace"]), _f(inp["constraintRotatePivot"]))
        pim = _parent_inverse(inp)
        out = p - start
        if not _is_identity(pim):   # the usual pole space is the world
            out = transform_vectors(pim, out)
        if not _is_zero(inp["offset"]):
            out = out + _f(inp["offset"])
        return {"constraintTranslate": _rest_where_inactive(out, rest, active)}


@register_node
class OrientConstraint(NodeType):
    """orientConstraint: the constrained world rotation is the blend of the targets' (thesis 3.3.5, 4.4).

    ``R = blend(Rᵢ) @ R_offset``; blending per ``interpType`` (see :func:`blend_rotations`);
    zero total weight → ``restRotate``.
    """

    type_name = "orientConstraint"
    attributes = (
        _target_attrs(_T_ROTATE, _T_RO, _T_JO, _T_RA, _T_PARENT),
        *_constraint_attrs(translation=False),
        Attr("offset", "double3", angle=True),
        Attr("interpType", "enum", default="average", enum=INTERP_TYPES),
        Attr("restRotate", "double3", angle=True),
        Attr("constraintRotate", "double3", angle=True, output=True),
    )

    def compute(self, inp):
        rest = _f(inp["restRotate"])
        elems = inp.multi("target")
        if not elems:
            return {"constraintRotate": rest}
        w, active = _weight_list(elems)
        sole = _sole_target(w, inp["interpType"])
        if sole is not None:   # no blend: the target's world rotation as a matrix, no quaternion round trip
            world = _element_world_rotation(elems[sole][1], _target_rigid(inp, *elems[sole]))
        else:
            world = cquat_to_components(_blended_target_quat(elems, w, inp))
        out = _rotate_output(world, inp)
        return {"constraintRotate": _rest_where_inactive(out, rest, active)}


def _blended_target_quat(elems, w, inp):
    """orientConstraint: the targets' world quaternions blended per ``interpType`` with the weight
    list ``w`` → a component quaternion."""
    quats = [_element_world_quat(e, _target_rigid(inp, i, e)) for i, e in elems]
    if len(quats) == 1:
        return quats[0]
    return _blend_quats_c(quats, w, _scalar_enum(inp["interpType"]), inp.carry, unit=True)


@register_node
class ParentConstraint(NodeType):
    """parentConstraint: follow the targets as if parented to them (thesis 3.3.2).

    Candidate ``Cᵢ = Wᵢ @ Oᵢ`` with the per-target offset
    ``Oᵢ = T(targetOffsetTranslate) @ R(targetOffsetRotate, xyz)``; translation is the
    weighted mean of the candidates' translations (the child orbits a rotating target),
    rotation the blend of their rotations per ``interpType``. Scale is not driven.
    Zero total weight → ``restTranslate`` / ``restRotate``.
    """

    type_name = "parentConstraint"
    attributes = (
        _target_attrs(_T_TRANSLATE, _T_ROTATE, _T_RO, _T_JO, _T_RA, _T_RP, _T_RT, _T_SCALE, _T_PARENT,
                      Attr("targetOffsetTranslate", "double3"),
                      Attr("targetOffsetRotate", "double3", angle=True)),
        *_constraint_attrs(),
        Attr("interpType", "enum", default="average", enum=INTERP_TYPES),
        Attr("restTranslate", "double3"),
        Attr("restRotate", "double3", angle=True),
        Attr("constraintTranslate", "double3", output=True),
        Attr("constraintRotate", "double3", angle=True, output=True),
    )

    def compute(self, inp):
        elems = inp.multi("target")
        if not elems:
            return {"constraintTranslate": _f(inp["restTranslate"]), "constraintRotate": _f(inp["restRotate"])}
        w, active = _weight_list(elems)
        sole = _sole_target(w, inp["interpType"])
        if sole is not None:   # one target carries all the weight: follow it alone
            elems, w = [elems[sole]], [w[sole]]
        # two or more candidates are blended as quaternions: build them as quaternions
        many = len(elems) > 1
        return _parent_output(inp, *_parent_candidates(elems, quats=many), w, active, quats=many)


def _parent_candidates(elems, quats: bool = False) -> tuple[list, list]:
    """Candidate translations and rotations (component vectors / matrices, or with ``quats``
    component quaternions) of the targets."""
    cand_t, cand_r = [], []
    for _, e in elems:
        t, r = _parent_candidate(e, quats)
        cand_t.append(t)
        cand_r.append(r)
    return cand_t, cand_r


def _parent_candidate(e, quat: bool = False):
    """One parentConstraint target's candidate frame ``C = W @ O`` in components:
    ``(translation (3 comps), rotation factor (3×3 comps))``; with ``quat`` the rotation as a
    component quaternion (the offset rotation then is a quaternion product: cheaper than a 3×3 one).

    ``W = P @ T @ RT @ RP @ JO @ R @ RA @ S @ inv(RP)`` (:func:`local_transform_matrix`),
    ``O = T(targetOffsetTranslate) @ R(targetOffsetRotate)``; the rotation is the
    Gram–Schmidt factor of ``W`` times the offset rotation.
    """
    if _is_zero(e["targetJointOrient"]) and _is_zero(e["targetRotateAxis"]):
        rot = _rot_comp_or_none(e["targetRotate"], _scalar_enum(e["targetRotateOrder"]))   # R
    else:
        q = _element_local_quat(e)
        rot = None if q is None else cquat_to_components(q)                # JO·R·RA
    scale = _f(e["targetScale"])
    if not (scale.ndim == 1 and np.array_equal(scale, (1.0, 1.0, 1.0))):
        s = vector_components(scale)
        rot = ((s[0], 0.0, 0.0), (0.0, s[1], 0.0), (0.0, 0.0, s[2])) if rot is None else \
            tuple(tuple(rot[i][j] * s[j] for j in range(3)) for i in range(3))
    # local origin of the offset point: M·(off − RP) + T + RT + RP
    off = _f(e["targetOffsetTranslate"])
    rp = _f(e["targetRotatePivot"])
    shift = _f(e["targetTranslate"])
    for extra in (e["targetRotateTranslate"], rp):
        if not _is_zero(extra):
            shift = shift + _f(extra)
    arm = off - rp
    if rot is None:
        t_local = vector_components(shift + arm)
    else:
        t_local = tuple(a + b for a, b in zip(components_apply(rot, vector_components(arm)), vector_components(shift)))
    pm = _f(e["targetParentMatrix"])
    if not _is_identity(pm):
        a, origin = _affine_parts(pm)
        t_local = tuple(linear_combination((x, t), (1.0, 1.0)) for x, t in zip(components_apply(a, t_local), origin))
        rot = components_orthonormalize(a) if rot is None else components_orthonormal_product(a, rot)
    else:
        rot = _IDENTITY_C if rot is None else components_orthonormalize(rot)
    if quat:
        q = components_to_cquat(rot)
        off = e["targetOffsetRotate"]
        return t_local, (q if _is_zero(off) else cquat_multiply(q, euler_to_cquat(off, 0)))
    off_r = _rot_or_none(e["targetOffsetRotate"])
    if off_r is not None:
        rot = components_matmul(rot, matrix_components(off_r))
    return t_local, rot


_IDENTITY_C = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))


def _affine_parts(m):
    """``(3×3 components, translation components)`` of an affine ``m (..., 4, 4)``: contiguous copies
    when animated (:func:`affine_components`; each entry is read three times), floats when constant
    (a zero translation then adds nothing in :func:`linear_combination`)."""
    if m.ndim > 2:
        return affine_components(m)
    return matrix_components(m), vector_components(m[:3, 3])


def _parent_output(inp, cand_t, cand_r, w, active, quats: bool = False):
    """Shared tail of parent-like constraints: blend the candidate frames (lists of n component
    vectors ``cand_t`` and rotation matrices ``cand_r``, see :func:`matrix_components`; pass the lists without
    keeping them, they are consumed) with normalized weights ``w`` (a list of n arrays ``(...)``, or
    one ``(..., n)`` array), bring them into the constrained parent space, return
    ``constraintTranslate`` / ``constraintRotate``. ``quats``: ``cand_r`` holds component
    quaternions instead (see :func:`_parent_candidate`)."""
    rest_t = _f(inp["restTranslate"])
    rest_r = _f(inp["restRotate"])
    n = len(cand_t)
    if isinstance(w, np.ndarray):
        w = [w[..., i] for i in range(n)]
    w_lead = np.broadcast_shapes(*(np.shape(x) for x in w))
    if n == 1:
        p, rot = cand_t[0], (cquat_to_components(cand_r[0]) if quats else cand_r[0])
    else:
        p = tuple(linear_combination(w, [c[k] for c in cand_t]) for k in range(3))
        qs = [r if quats else components_to_cquat(r) for r in cand_r]
        cand_r.clear()
        rot = cquat_to_components(_blend_quats_c(qs, w, _scalar_enum(inp["interpType"]), inp.carry, unit=True))
        del qs
    del cand_t, cand_r
    pim = _parent_inverse(inp)
    if not _is_identity(pim):   # (every candidate rotation is orthonormal already)
        a, origin = _affine_parts(pim)
        p = tuple(linear_combination((x, t), (1.0, 1.0)) for x, t in zip(components_apply(a, p), origin))
        rot = components_orthonormal_product(a, rot)
    # translate = local origin − RT − RP + R·RP (the pivot stays where the blended frame puts it)
    tr = tuple(linear_combination((1.0, -1.0), (x, y)) for x, y in zip(p, vector_components(inp["constraintRotateTranslate"])))
    rp = _f(inp["constraintRotatePivot"])
    if not _is_zero(rp):
        tr = tuple(x - y + z for x, y, z in zip(tr, vector_components(rp), components_apply(rot, vector_components(rp))))
    tr = vector_from_components(tr, np.broadcast_shapes(components_shape(tr), w_lead))  # animated weights animate it
    r = _joint_euler(rot, inp["constraintJointOrient"], inp["constraintRotateAxis"],
                     _scalar_enum(inp["constraintRotateOrder"]))
    return {"constraintTranslate": _rest_where_inactive(tr, rest_t, active),
            "constraintRotate": _rest_where_inactive(r, rest_r, active)}


@register_node
class ScaleConstraint(NodeType):
    """scaleConstraint: weighted mean of the targets' world scales, times ``offset`` (thesis 3.3.4).

    World scale of a target = its parent's column lengths × ``targetScale`` (inherited scale
    counts, as in the thesis' figure 11); brought into the constrained parent's space by
    the row lengths of ``constraintParentInverseMatrix``. Approximate under rotated,
    non-uniformly scaled parents (rigging-math §2). Zero total weight → ``restScale``.
    """

    type_name = "scaleConstraint"
    attributes = (
        _target_attrs(_T_SCALE, _T_PARENT),
        Attr("constraintParentInverseMatrix", "matrix"),
        Attr("offset", "double3", default=(1.0, 1.0, 1.0)),
        Attr("restScale", "double3", default=(1.0, 1.0, 1.0),
             description="autorig addition: the scale kept when every weight is 0"),
        Attr("constraintScale", "double3", output=True),
    )

    def compute(self, inp):
        rest = _f(inp["restScale"])
        elems = inp.multi("target")
        if not elems:
            return {"constraintScale": rest}
        w, active = _weight_list(elems)
        # component form: one (...) array per axis, no stacked (..., n, 4, 4) copy of the parent matrices
        s = tuple(linear_combination(w, terms) for terms in zip(*(_target_world_scale(e) for _, e in elems)))
        pim = _parent_inverse(inp)
        if not _is_identity(pim):   # row lengths = 1 / parent scale
            s = tuple(linear_combination((x,), (r,)) for x, r in zip(s, _matrix_lengths(pim, rows=True)))
        s = tuple(linear_combination((x,), (o,)) for x, o in zip(s, vector_components(inp["offset"])))
        out = vector_from_components(s, np.broadcast_shapes(components_shape(s), *(np.shape(x) for x in w)))
        return {"constraintScale": _rest_where_inactive(out, rest, active)}


def _target_world_scale(e):
    """World scale of one scaleConstraint target as components: the column lengths of
    ``targetParentMatrix`` times ``targetScale``."""
    scale = vector_components(e["targetScale"])
    pm = _f(e["targetParentMatrix"])
    if _is_identity(pm):
        return scale
    return tuple(linear_combination((c,), (x,)) for c, x in zip(_matrix_lengths(pm), scale))


def _matrix_lengths(m, rows: bool = False):
    """Column (or row) lengths of the upper 3×3 of ``m (..., 4, 4)`` as three components (floats for a
    constant): ``sqrt(m₀ⱼ² + m₁ⱼ² + m₂ⱼ²)`` summed in that order, as ``np.linalg.norm(m, axis=-2)``."""
    c = matrix_components(m)
    if rows:
        c = components_transpose(c)
    out = []
    for j in range(3):
        a, b, d = c[0][j], c[1][j], c[2][j]
        sq = a * a
        sq += b * b
        sq += d * d
        out.append(float(np.sqrt(sq)) if isinstance(sq, float) else np.sqrt(sq, out=sq))
    return tuple(out)


_AIM_COMMON = (
    Attr("constraintTranslate", "double3", description="the constrained node's translate (its position)"),
    Attr("aimVector", "double3", default=(1.0, 0.0, 0.0)),
    Attr("upVector", "double3", default=(0.0, 1.0, 0.0)),
    Attr("worldUpType", "enum", default="vector", enum=WORLD_UP_TYPES),
    Attr("worldUpVector", "double3", default=(0.0, 1.0, 0.0)),
    Attr("worldUpMatrix", "matrix"),
    Attr("offset", "double3", angle=True),
    Attr("restRotate", "double3", angle=True),
    Attr("constraintRotate", "double3", angle=True, output=True),
)


def _constrained_world_pivot(inp) -> np.ndarray:
    """World position of the constrained rotate pivot: ``inv(cpim) @ (T + RT + RP)``."""
    local = _f(inp["constraintTranslate"])
    for name in ("constraintRotatePivot", "constraintRotateTranslate"):
        if not _is_zero(inp[name]):   # (usually unset)
            local = local + _f(inp[name])
    return _solve_affine(_parent_inverse(inp), local)


def _solve_affine(m, p) -> np.ndarray:
    """``inv(m) @ p`` for affine ``m (..., 4, 4)`` and points ``p (..., 3)`` → ``(..., 3)``.

    Cramer's rule on components (no inverse matrices); frames whose 3×3 may be singular
    go through :func:`autorig.math.affine_inverse` (its pseudo-inverse), as before.
    """
    from autorig.math import affine_inverse

    m = _f(m)
    if m.ndim == 2:
        return p if np.array_equal(m, np.eye(4)) else transform_points(affine_inverse(m), p)
    lin, shift = affine_components(m)                                    # each entry is read several times
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = lin
    b0, b1, b2 = (x - t for x, t in zip(vector_components(p), shift))
    c00 = a11 * a22 - a12 * a21
    c10 = a12 * a20 - a10 * a22
    c20 = a10 * a21 - a11 * a20
    det = a00 * c00 + a01 * c10 + a02 * c20
    # the same singularity screen as inverse3: |det| <= 1e-12·(largest entry)³
    scale = max(max(max(float(x.max()), -float(x.min())) for row in lin for x in row), _EPS)
    singular = np.abs(det) <= 1e-12 * scale ** 3
    r = 1.0 / np.where(singular, 1.0, det) if np.any(singular) else 1.0 / det
    out = np.empty(np.broadcast_shapes(det.shape, np.shape(b0)) + (3,))
    out[..., 0] = (c00 * b0 + (a02 * a21 - a01 * a22) * b1 + (a01 * a12 - a02 * a11) * b2) * r
    out[..., 1] = (c10 * b0 + (a00 * a22 - a02 * a20) * b1 + (a02 * a10 - a00 * a12) * b2) * r
    out[..., 2] = (c20 * b0 + (a01 * a20 - a00 * a21) * b1 + (a00 * a11 - a01 * a10) * b2) * r
    if np.any(singular):
        pb = np.broadcast_to(_f(p), out.shape)
        out[singular] = transform_points(affine_inverse(m[singular]), pb[singular])
    return out


def _aim_output(inp, aim_dir, pivot):
    """Shared tail of aim and normal constraints: up, frame, offset, parent space, Euler."""
    wut = _scalar_enum(inp["worldUpType"])
    up = world_up_vector(wut, pivot, inp["worldUpVector"], inp["worldUpMatrix"])
    return _rotate_output(_aim_rotation_comp(aim_dir, up, inp["aimVector"], inp["upVector"],
                                             minimal=(np.ndim(wut) == 0 and wut == 4), carry=inp.carry), inp)


@register_node
class AimConstraint(NodeType):
    """aimConstraint: ``aimVector`` points at the weighted targets, ``upVector`` toward the world up
    (thesis 3.3.1, figure 10; rigging-math §2 for the frame and the degenerate cases).

    ``worldUpType``: scene, object (toward ``worldUpMatrix``'s origin), objectrotation
    (``worldUpVector`` rotated by ``worldUpMatrix``), vector, none (minimal rotation).
    Rotation only; zero total weight → ``restRotate``.
    """

    type_name = "aimConstraint"
    attributes = (
        _target_attrs(_T_TRANSLATE, _T_RP, _T_RT, _T_PARENT),
        *_constraint_attrs(),
        *_AIM_COMMON,
    )

    def compute(self, inp):
        rest = _f(inp["restRotate"])
        blended = _blended_target_pivot(inp)
        if blended is None:
            return {"constraintRotate": rest}
        p, active = blended
        pivot = _constrained_world_pivot(inp)
        out = _aim_output(inp, p - pivot, pivot)
        return {"constraintRotate": _rest_where_inactive(out, rest, active)}


# =========================================================================== geometry constraints

def _geometry_targets(inp, names=()):
    """``[(geometry data, {child: value})]`` for target elements that have geometry connected."""
    out = []
    for _, e in inp.multi("target"):
        geo = e.get("targetGeometry", e.get("targetMesh"))
        if geo is not None:
            out.append((geo, e))
    return out


def surface_normal_at_closest(geometry, points, plug: str = "target.targetGeometry") -> np.ndarray:
    """Unit normal ``(..., 3)`` of a NURBS surface or triangle mesh at the point closest to ``points``.

    Uses the geometry's own closest-point search (``autorig.graph.data``; on a surface the
    frame-coherent one, same result as the global search); curves have no normal (GraphError).
    """
    from autorig.errors import GraphError
    from autorig.graph.data import MeshData, NurbsSurfaceData

    if isinstance(geometry, NurbsSurfaceData):
        # Frames of one evaluation chunk are consecutive: warm-started from a few global solves.
        # The solve's own S_u, S_v give the normal (no second evaluation of the surface):
        # normalize(S_u × S_v) on components, the operations of nurbs.surface_normal (the same
        # bits); where S_u × S_v vanishes (a collapsed edge) its nudged evaluation takes over.
        u, v, _, _, s_u, s_v = geometry.closest_point_coherent(points, partials=True)
        n = components_cross(vector_components(s_u), vector_components(s_v))
        length = np.sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2])
        if not np.all(length > 1e-14):
            return geometry.normal(u, v, (s_u, s_v))
        return vector_from_components(tuple(x / length for x in n), np.shape(length))
    if isinstance(geometry, MeshData):
        return geometry.closest_point(points)["normal"]
    raise GraphError(f"{plug} must be a nurbsSurface or a mesh for normalConstraint, "
                     f"got {type(geometry).__name__}")


@register_node
class NormalConstraint(NodeType):
    """normalConstraint: ``aimVector`` along the target surface's normal at the point closest to
    the constrained object; ``upVector`` as for aimConstraint (thesis 3.3.9). Rotation only.

    Targets: ``target[i].targetGeometry`` (world-space nurbsSurface or mesh, e.g.
    ``shape.worldSpace`` / ``shape.worldMesh``) and ``targetWeight``; the weighted normals
    are summed and normalized (opposite normals cancel to the rest pose's aim: see
    :func:`aim_rotation`).
    """

    type_name = "normalConstraint"
    attributes = (
        Attr("target", "compound", multi=True, children=(
            Attr("targetGeometry", "geometry"),
            Attr("targetWeight", "double", default=1.0, min=0.0, keyable=True),
        )),
        *_constraint_attrs(),
        *_AIM_COMMON,
    )

    def compute(self, inp):
        rest = _f(inp["restRotate"])
        targets = _geometry_targets(inp)
        if not targets:
            return {"constraintRotate": rest}
        w, active = normalized_weights(np.stack(np.broadcast_arrays(*(_f(e["targetWeight"]) for _, e in targets)),
                                                axis=-1))
        pivot = _constrained_world_pivot(inp)
        normals = [surface_normal_at_closest(geo, pivot, f"{inp.node}.target.targetGeometry") for geo, _ in targets]
        if len(normals) == 1:   # the weighted sum of one normal (the same bits, without the stack)
            aim = normals[0] * w[..., 0, None]
        else:
            lead = _frames_of(*((n, 1) for n in normals))
            normals = np.stack([np.broadcast_to(n, lead + (3,)) for n in normals], axis=-2)
            aim = np.sum(normals * w[..., None], axis=-2)
        out = _aim_output(inp, aim, pivot)
        return {"constraintRotate": _rest_where_inactive(out, rest, active)}


def uv_pin_frames(mesh, u, v):
    """Position ``(..., 3)`` and frame ``(..., 3, 3)`` pinned to ``mesh`` at UV ``(u, v)``.

    rigging-math §2 "pointOnPoly / UV pin" [U, our design]: the triangle holding ``(u, v)``
    in UV space (the nearest one when the UV lies outside every shell; the lowest index where
    UV shells overlap) gives barycentrics ``λ``; position ``Σλ·P``, normal
    ``normalize(Σλ·N)``, tangent ``∂P/∂u`` from the triangle's UV Jacobian, orthogonalized.
    Frame columns: X = tangent (∂P/∂u), Y = normal, Z = X × Y. A degenerate UV triangle uses
    its first edge as the tangent; a tangent parallel to the normal, any perpendicular.
    """
    from autorig.errors import GraphError
    from autorig.math.triangles import nearest_triangle, triangle_barycentric, triangle_table

    if mesh.uvs is None:
        raise GraphError("pointOnPolyConstraint needs a mesh with uvs")
    u = _f(u)
    v = _f(v)
    lead_uv = np.broadcast_shapes(u.shape, v.shape)
    uv = np.stack(np.broadcast_arrays(u, v), axis=-1).reshape(-1, 2)
    # locate each distinct UV once (usually a single constant pin)
    uniq, inverse = np.unique(uv, axis=0, return_inverse=True)
    # The UV triangles are 2D triangles of the plane (autorig.math.triangles measures them there).
    table = triangle_table(*(mesh.uvs[mesh.faces[:, k]] for k in range(3)))   # (19, T)
    faces, _ = nearest_triangle(table, uniq)                                 # lowest index among equals
    bary = triangle_barycentric(table, faces, np.ascontiguousarray(uniq.T))  # (3, n)
    face = faces[inverse].reshape(lead_uv)
    lam = bary.T[inverse].reshape(lead_uv + (3,))
    corners = mesh.faces[face]                                               # (..., 3)
    # only the pinned triangles' corners need vertex normals (not the whole mesh over all frames)
    verts = mesh.vertices
    if corners.ndim == 1:                                                    # one fixed pin
        P, N = verts[..., corners, :], _vertex_normals_of(mesh, corners)     # (..., 3, 3)
    else:
        used, slot = np.unique(corners, return_inverse=True)
        slot = slot.reshape(corners.shape)
        verts, vnorm = verts[..., used, :], _vertex_normals_of(mesh, used)
        if verts.ndim == 3:                                                  # animated mesh and pin
            fidx = np.arange(verts.shape[0])[:, None]
            P, N = verts[fidx, slot], vnorm[fidx, slot]                      # (F, 3, 3)
        else:
            P, N = verts[slot], vnorm[slot]
        del verts, vnorm
    uvc = mesh.uvs[corners]
    pos = _barycentric(lam, P)
    normal = normalize(_barycentric(lam, N))
    del N
    e1 = P[..., 1, :] - P[..., 0, :]
    e2 = P[..., 2, :] - P[..., 0, :]
    del P
    du1, dv1 = uvc[..., 1, 0] - uvc[..., 0, 0], uvc[..., 1, 1] - uvc[..., 0, 1]
    du2, dv2 = uvc[..., 2, 0] - uvc[..., 0, 0], uvc[..., 2, 1] - uvc[..., 0, 1]
    det = du1 * dv2 - du2 * dv1
    ok = np.abs(det) > 1e-14
    if np.all(ok):
        tangent = (e1 * dv2[..., None] - e2 * dv1[..., None]) / det[..., None]
    else:
        dpdu = (e1 * dv2[..., None] - e2 * dv1[..., None]) / np.where(ok, det, 1.0)[..., None]
        tangent = np.where(ok[..., None], dpdu, e1)
    zero_n = ~np.any(normal != 0.0, axis=-1, keepdims=True)
    if np.any(zero_n):
        # a face whose vertex normals vanish: its geometric normal
        normal = np.where(zero_n, normalize(cross(e1, e2)), normal)
        normal = np.where(np.any(normal != 0.0, axis=-1, keepdims=True), normal, np.array([0.0, 1.0, 0.0]))
    del e1, e2
    t = tangent - dot(tangent, normal)[..., None] * normal
    del tangent
    t_len = norm(t)
    if np.all(t_len > 1e-12):
        t = t / t_len[..., None]
    else:
        alt = least_parallel_axis(normal)
        alt = alt - dot(alt, normal)[..., None] * normal
        t = normalize(np.where(t_len[..., None] > 1e-12, t, alt))
    lead = np.broadcast_shapes(t.shape, normal.shape)[:-1]
    frame = np.empty(lead + (3, 3))
    frame[..., :, 0] = t
    frame[..., :, 1] = normal
    frame[..., :, 2] = cross(t, normal)
    return pos, frame


def _barycentric(lam, corners) -> np.ndarray:
    """``Σₖ λₖ·cₖ``: ``lam (..., 3)`` weights of the corner values ``corners (..., 3, d)`` → ``(..., d)``."""
    out = lam[..., 0, None] * corners[..., 0, :]
    out += lam[..., 1, None] * corners[..., 1, :]
    out += lam[..., 2, None] * corners[..., 2, :]
    return out


def _vertex_normals_of(mesh, vertex_ids) -> np.ndarray:
    """``mesh.vertex_normals[..., vertex_ids, :]`` (unit or zero, ``(..., k, 3)``) computed from the faces
    around those vertices only: area-weighted face normals summed per vertex, as
    :attr:`autorig.graph.data.MeshData.vertex_normals` does for the whole mesh."""
    if "vertex_normals" in mesh.__dict__:                                   # computed before: just read it
        return mesh.vertex_normals[..., vertex_ids, :]
    if mesh.normals is not None:
        n = mesh.normals[..., vertex_ids, :]
    else:
        faces = mesh.faces
        f = faces[np.isin(faces, vertex_ids).any(axis=1)]                    # (t, 3) the faces around them
        used, corner = np.unique(f, return_inverse=True)
        corner = corner.reshape(f.shape)
        # their corners' coordinates as contiguous rows (u, 3, ...): the frames ride along
        rows = np.ascontiguousarray(np.moveaxis(mesh.vertices[..., used, :], (-2, -1), (0, 1)))
        a, b, c = (rows[corner[:, k]] for k in range(3))                     # (t, 3, ...)
        b -= a
        c -= a
        face_n = np.stack(components_cross(b.swapaxes(0, 1), c.swapaxes(0, 1)), axis=1)  # (t, 3, ...), 2·area
        del a, b, c
        incidence = (f[None, :, :] == np.asarray(vertex_ids)[:, None, None]).sum(-1).astype(np.float64)  # (k, t)
        n = np.tensordot(incidence, face_n, axes=1)                          # (k, 3, ...): sum per vertex
        length = np.sqrt(n[:, 0] * n[:, 0] + n[:, 1] * n[:, 1] + n[:, 2] * n[:, 2])[:, None]
        if (length > 1e-300).all():
            n /= length
        else:
            n = np.where(length > 1e-300, n / np.maximum(length, 1e-300), 0.0)
        return np.moveaxis(n, (0, 1), (-2, -1))                              # (..., k, 3)
    length = np.sqrt(np.einsum("...i,...i->...", n, n))[..., None]
    return np.where(length > 1e-300, n / np.maximum(length, 1e-300), 0.0)


@register_node
class PointOnPolyConstraint(NodeType):
    """pointOnPolyConstraint: pin to a triangle mesh by UV (thesis 4.1.7; see :func:`uv_pin_frames`).

    Targets: ``target[i].targetMesh`` (world-space mesh with uvs), ``targetU``, ``targetV``,
    ``targetWeight``, and per-target offsets ``targetOffsetTranslate`` / ``targetOffsetRotate``
    in the pin frame (as parentConstraint's). The pinned frames blend like a
    parentConstraint's candidates (``interpType``). Beware cycles when the pin drives joints
    that deform its own mesh (rigging-math §2 pitfalls).
    """

    type_name = "pointOnPolyConstraint"
    attributes = (
        Attr("target", "compound", multi=True, children=(
            Attr("targetMesh", "mesh"),
            Attr("targetU", "double", keyable=True),
            Attr("targetV", "double", keyable=True),
            Attr("targetOffsetTranslate", "double3"),
            Attr("targetOffsetRotate", "double3", angle=True),
            Attr("targetWeight", "double", default=1.0, min=0.0, keyable=True),
        )),
        *_constraint_attrs(),
        Attr("interpType", "enum", default="average", enum=INTERP_TYPES),
        Attr("restTranslate", "double3"),
        Attr("restRotate", "double3", angle=True),
        Attr("constraintTranslate", "double3", output=True),
        Attr("constraintRotate", "double3", angle=True, output=True),
    )

    def compute(self, inp):
        from autorig.errors import GraphError
        from autorig.graph.data import MeshData

        targets = _geometry_targets(inp)
        if not targets:
            return {"constraintTranslate": _f(inp["restTranslate"]), "constraintRotate": _f(inp["restRotate"])}
        cand_t, cand_r, weights = [], [], []
        for mesh, e in targets:
            if not isinstance(mesh, MeshData):
                raise GraphError(f"{inp.node}.target.targetMesh expects a mesh, got {type(mesh).__name__}")
            pos, frame = uv_pin_frames(mesh, e["targetU"], e["targetV"])
            off_t = _f(e["targetOffsetTranslate"])
            cand_t.append(pos if _is_zero(off_t) else pos + transform_vectors(frame, off_t))
            cand_r.append(_mm(frame, _rot_or_none(e["targetOffsetRotate"])))
            weights.append(_f(e["targetWeight"]))
        w, active = normalized_weights(_stack_last(weights, 0))
        return _parent_output(inp, [vector_components(x) for x in cand_t], [matrix_components(x) for x in cand_r], w, active)
