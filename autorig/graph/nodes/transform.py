"""``transform`` and ``joint``: Maya's DAG nodes, composed exactly as Maya composes them.

Column-vector forms (rigging-math.md §1; Maya's row forms transposed):

- transform: ``M = T @ RT @ RP @ R @ RA @ inv(RP) @ ST @ SP @ SH @ S @ inv(SP)``
- joint:     ``M = T @ IS @ JO @ R @ RA @ S``

``R`` follows ``rotateOrder``; ``RA`` (rotateAxis) and ``JO`` (jointOrient) always
compose in xyz order. ``IS`` is the inverse of the parent joint's scale when
``segmentScaleCompensate`` is on: the parent's scale moves the child's origin
(T sits outside IS) but never squashes the child's axes.

The world matrix is ``parentMatrix @ matrix`` (``matrix`` alone when
``inheritsTransform`` is off). ``parentInverseMatrix`` depends on
``parentMatrix`` only, so a constraint may read it and drive the same node.
"""

from __future__ import annotations

import functools

import numpy as np

from autorig.graph.node import RIGID, SCALED, Attr, NodeType, register_node
from autorig.math import (affine_inverse, euler_to_matrix, matrix_product, rigid_inverse, scaled_rigid_inverse,
                          shear_matrix3, ROTATION_ORDERS)

_ORDER = tuple(ROTATION_ORDERS)

_COMMON = (
    Attr("translate", "double3", keyable=True),
    Attr("rotate", "double3", angle=True, keyable=True),
    Attr("scale", "double3", default=(1.0, 1.0, 1.0), keyable=True),
    Attr("rotateOrder", "enum", default=0, enum=_ORDER),
    Attr("rotateAxis", "double3", angle=True),
    Attr("inheritsTransform", "bool", default=True),
    Attr("visibility", "bool", default=True, keyable=True),
    Attr("parentMatrix", "matrix"),
)
_OUTPUTS = (
    Attr("matrix", "matrix", output=True),
    Attr("inverseMatrix", "matrix", output=True),
    Attr("worldMatrix", "matrix", output=True),
    Attr("worldInverseMatrix", "matrix", output=True),
    Attr("parentInverseMatrix", "matrix", output=True),
)


def _affine(linear: np.ndarray, translation: np.ndarray) -> np.ndarray:
    """(…,3,3) linear part and (…,3) translation -> (…,4,4) matrix."""
    lead = np.broadcast_shapes(linear.shape[:-2], translation.shape[:-1])
    m = np.empty(lead + (4, 4))
    m[..., :3, :3] = linear
    m[..., :3, 3] = translation
    m[..., 3, :3] = 0.0
    m[..., 3, 3] = 1.0
    return m


# Where the 9 entries of a row-major 3×3 sit in a row-major flattened 4×4.
_LINEAR_SLOTS = np.array([0, 1, 2, 4, 5, 6, 8, 9, 10])
_BOTTOM_ROW = (0.0, 0.0, 0.0, 1.0)


def _compose_local(rotation, translation, *, left=None, right=None, row_scale=None, col_scale=None,
                   parent=None) -> np.ndarray:
    """``parent @ [diag(row_scale) @ left @ rotation @ right @ diag(col_scale), translation; 0 0 0 1]`` → (…,4,4).

    The local matrix of a DAG node, and its world matrix when ``parent`` is given. ``rotation``
    (…,3,3) is the node's Euler rotation; ``left``/``right`` (3,3)/(…,3,3) are the factors outside and
    inside it; ``row_scale``/``col_scale`` (3,)/(…,3) are diagonal factors (a joint's inverse parent
    scale and its scale); ``translation`` (…,3); ``parent`` (4,4)/(…,4,4) or None. None is the
    identity: zero jointOrient or rotateAxis, unit scale and no parent are the rule.

    An animated rotation between constant factors is the bake's common case. There the whole linear
    map ``R ↦ left @ R @ right`` is one constant (9, 16) matrix ``K`` on the flattened entries
    (``vec(A R B) = vec(R) · kron(Aᵀ, B)`` for row-major ``vec``), placed straight into the 4×4
    layout: one small BLAS product writes every frame's matrix. Diagonal factors are then one
    elementwise product (rows times columns), never a batched 3×3 product; a constant affine parent
    goes into ``left`` and the translation, so the world matrix costs no product of its own; an
    animated one takes :func:`_world_by_rotation`.
    """
    if parent is not None and parent.ndim == 2 and (row_scale is None or row_scale.ndim == 1) and _is_affine(parent):
        p3 = parent[:3, :3]
        if row_scale is not None:
            p3 = p3 * row_scale            # P @ diag(row_scale): scaled columns
            row_scale = None
        left = p3 if left is None else p3 @ left
        translation = translation @ parent[:3, :3].T + parent[:3, 3]
        parent = None
    constant_factors = all(f is None or f.ndim == 2 for f in (left, right))
    if (parent is not None and parent.ndim > 2 and rotation.ndim > 2 and translation.ndim == 1 and constant_factors
            and (row_scale is None or row_scale.ndim == 1) and parent.shape[:-2] == rotation.shape[:-2]):
        return _world_by_rotation(parent, rotation, translation, left, right, row_scale, col_scale)
    if rotation.ndim > 2 and constant_factors:
        lead = np.broadcast_shapes(rotation.shape[:-2], translation.shape[:-1])
        out = np.empty(lead + (4, 4))
        a = np.eye(3) if left is None else left
        b = np.eye(3) if right is None else right
        if row_scale is not None and row_scale.ndim == 1:  # constant diagonals are part of the constant map
            a, row_scale = row_scale[:, None] * a, None
        if col_scale is not None and col_scale.ndim == 1:
            b, col_scale = b * col_scale, None
        k = np.zeros((9, 16))
        k[:, _LINEAR_SLOTS] = (a.T[:, None, :, None] * b[None, :, None, :]).reshape(9, 9)
        rot = np.broadcast_to(rotation, lead + (3, 3)).reshape(-1, 9)
        np.matmul(rot, k, out=out.reshape(-1, 16))  # bottom row and translation column come out 0
        out[..., :3, 3] = translation
        out[..., 3, 3] = 1.0
        out = _scale_linear(out, row_scale, col_scale)
    else:
        linear = rotation
        if right is not None:
            linear = linear @ right
        if left is not None:
            linear = left @ linear
        out = _scale_linear(_affine(linear, translation), row_scale, col_scale)
    if parent is None:
        return out
    if parent.ndim > 2 and out.ndim == 2:  # an animated parent over a constant local
        return _times_constant(parent, out)
    return matrix_product(parent, out)


def _times_constant(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a @ b`` of ``a`` (…,4,4) and a constant ``b`` (4,4): one BLAS product, as :func:`matrix_product`
    does, written into a fresh (…,4,4) array (not a reshaped view of one: ``Graph.evaluate`` hands an
    array that owns its memory to the caller without copying it)."""
    out = np.empty(a.shape)
    np.matmul(a.reshape(-1, 4), b, out=out.reshape(-1, 4))
    return out


def _world_by_rotation(parent, rotation, translation, left, right, row_scale, col_scale) -> np.ndarray:
    """:func:`_compose_local` of an animated ``parent`` (F,4,4) and ``rotation`` (F,3,3) with a constant
    ``translation`` (3,), constant ``left``/``right``/``row_scale`` and any ``col_scale``.

    ``parent @ [D·A·R·B·S, t] = (parent @ C) @ [R·B·S, 0]`` with the constant ``C = [D·A, t; 0 0 0 1]``:
    one BLAS product and one batched (4×3)(3×3) product per frame, instead of a local (F,4,4) built
    first and then a batched 4×4 product. Exact for any parent (its bottom row included).
    """
    c = np.eye(4)
    a = np.eye(3) if left is None else left
    c[:3, :3] = a if row_scale is None else row_scale[:, None] * a
    c[:3, 3] = translation
    placed = matrix_product(parent, c)
    inner = rotation
    if col_scale is not None and col_scale.ndim == 1:
        right = np.diag(col_scale) if right is None else right * col_scale  # B @ diag(s): scaled columns
        col_scale = None
    if right is not None:
        inner = (rotation.reshape(-1, 3) @ right).reshape(rotation.shape)
    out = np.empty(placed.shape)
    np.matmul(placed[..., :, :3], inner, out=out[..., :, :3])
    out[..., :, 3] = placed[..., :, 3]
    if col_scale is not None:
        out[..., :, :3] *= col_scale[..., None, :]
    return out


def _scale_linear(m: np.ndarray, row_scale, col_scale) -> np.ndarray:
    """``m`` (…,4,4) with ``m[:3, :3] ← diag(row_scale) @ m[:3, :3] @ diag(col_scale)`` (None: no
    scaling), in place unless the scales have frames that ``m`` lacks.

    Batches are scaled components first: the factor ``row_i · col_j`` is a contiguous (3, 3, …)
    array multiplied into the (3, 3, …) view of ``m``, so numpy's loops run along the frames (on
    the frames-first layout the inner loops would have 3 elements, about five times slower).
    """
    if row_scale is None and col_scale is None:
        return m
    lead = np.broadcast_shapes(m.shape[:-2], *(s.shape[:-1] for s in (row_scale, col_scale) if s is not None))
    if lead != m.shape[:-2]:
        m = np.array(np.broadcast_to(m, lead + (4, 4)))
    if not lead:  # one matrix
        m[:3, :3] *= (1.0 if row_scale is None else row_scale[:, None]) * (1.0 if col_scale is None else col_scale)
        return m
    rows, cols = (None if v is None else np.ascontiguousarray(np.moveaxis(np.broadcast_to(v, lead + (3,)), -1, 0))
                  for v in (row_scale, col_scale))
    factor = cols[None] if rows is None else rows[:, None] if cols is None else rows[:, None] * cols[None]
    linear = np.moveaxis(m[..., :3, :3], (-2, -1), (0, 1))
    np.multiply(linear, factor, out=linear)
    return m


def _is_affine(m: np.ndarray) -> bool:
    """Whether a constant (4,4) matrix has the affine bottom row (0, 0, 0, 1)."""
    return tuple(m[3].tolist()) == _BOTTOM_ROW


def _euler_factor(angles) -> np.ndarray | None:
    """xyz-order rotation (3,3)/(…,3,3) of rotateAxis/jointOrient angles, or None when all are zero."""
    if angles.ndim == 1:  # a constant: the same few orients come back on every evaluation
        values = tuple(angles.tolist())
        return None if values == (0.0, 0.0, 0.0) else _constant_euler_factor(values)
    if not _differs(angles, 0.0):
        return None
    return euler_to_matrix(angles, "xyz")


@functools.lru_cache(maxsize=4096)
def _constant_euler_factor(angles: tuple[float, float, float]) -> np.ndarray:
    """:func:`_euler_factor` of one constant triple, shared (read-only) between calls."""
    m = euler_to_matrix(np.array(angles), "xyz")
    m.flags.writeable = False
    return m


def _unless_unit(s: np.ndarray) -> np.ndarray | None:
    """A scale (3,)/(…,3), or None when every element is 1 (no scaling)."""
    return s if _differs(s, 1.0) else None


def _differs(v: np.ndarray, value: float) -> bool:
    """Whether any element of ``v`` differs from ``value`` (a constant double3 is compared in Python:
    cheaper than a numpy reduction, and these checks run for every node and frame chunk)."""
    if v.ndim == 1:
        return any(x != value for x in v.tolist())
    return bool((v != value).any())


class _DagNode(NodeType):
    """Shared output logic of transforms and joints: world, inverse and parent-inverse matrices.

    Matrix structure is proven from the node's inputs, never tested per frame. The local 3×3 is a
    rotation times ``diag(scale)`` (the node's own scale) when its inputs hold no shear and no joint
    scale compensation (:meth:`local_scale`); rigid when that scale is one. The world matrix keeps
    the local's structure under a rigid parent (a rigid DAG parent says so, see :data:`RIGID`), and a
    joint's compensation ``inverseScale`` cancels its parent's own scale (:data:`SCALED`). Rigid
    matrices take the transpose inverse, rotation-times-scale ones the transpose divided by the
    scale (:func:`scaled_rigid_inverse`), the others the affine one. A child's
    ``parentInverseMatrix`` is its parent's ``worldInverseMatrix``, computed once for all children.
    """

    inverse_outputs = {"matrix": "inverseMatrix", "worldMatrix": "worldInverseMatrix"}

    def local_matrix(self, inp, parent: np.ndarray | None = None) -> np.ndarray:  # pragma: no cover - abstract
        """The local matrix (…,4,4), or ``parent @ local`` for a ``parent`` (4,4)/(…,4,4)."""
        raise NotImplementedError

    def local_scale(self, inp) -> tuple[bool, np.ndarray | None]:  # pragma: no cover - abstract
        """``(True, s)`` when the local 3×3 is a rotation times ``diag(s)`` for every frame (``s`` (3,)/(…,3),
        None when it is one: the local is rigid); ``(False, None)`` when it may be any linear map."""
        raise NotImplementedError

    def world_scale(self, inp, local: tuple[bool, np.ndarray | None]) -> tuple[bool, np.ndarray | None]:
        """:meth:`local_scale` of the world matrix, given the local's: a rigid parent keeps it."""
        return local if local[0] and inp.rigid("parentMatrix") else (False, None)

    def compute(self, inp):
        # Inverses are returned as thunks: the graph computes them only if something reads them.
        out = {}
        rigid: set[str] = set()
        scaled: dict[str, np.ndarray] = {}
        wanted = inp.wanted
        if "parentInverseMatrix" in wanted:
            out["parentInverseMatrix"] = inp.inverse("parentMatrix")
            if inp.rigid("parentMatrix"):
                rigid.add("parentInverseMatrix")
        if not wanted.isdisjoint(_MATRIX_OUTPUTS):
            world_wanted = not wanted.isdisjoint(_WORLD_OUTPUTS)
            local_shape = self.local_scale(inp)
            parent = inp["parentMatrix"] if world_wanted else None
            inherits = inp["inheritsTransform"] if world_wanted else None
            if world_wanted and wanted.isdisjoint(_LOCAL_OUTPUTS) and inherits.all():
                # the parent goes into the composition (no separate product of the local by it)
                world = self.local_matrix(inp, parent=parent)
            else:
                local = self.local_matrix(inp)
                out["matrix"] = local
                out["inverseMatrix"] = _inverse_thunk(local, local_shape)
                _note_structure(local_shape, "matrix", "inverseMatrix", rigid, scaled)
                if world_wanted:
                    world = matrix_product(parent, local)
                    if not inherits.all():
                        world = np.where(np.asarray(inherits)[..., None, None], world, local)
            if world_wanted:
                world_shape = self.world_scale(inp, local_shape)
                out["worldMatrix"] = world
                out["worldInverseMatrix"] = _inverse_thunk(world, world_shape)
                _note_structure(world_shape, "worldMatrix", "worldInverseMatrix", rigid, scaled)
        out[RIGID] = frozenset(rigid)
        if scaled:
            out[SCALED] = scaled
        return out


_LOCAL_OUTPUTS = frozenset(("matrix", "inverseMatrix"))
_WORLD_OUTPUTS = frozenset(("worldMatrix", "worldInverseMatrix"))
_MATRIX_OUTPUTS = _LOCAL_OUTPUTS | _WORLD_OUTPUTS


def _note_structure(shape, matrix: str, inverse: str, rigid: set, scaled: dict) -> None:
    """Record a :meth:`_DagNode.local_scale`-style fact of output ``matrix`` (and its ``inverse``)."""
    proven, scale = shape
    if proven and scale is None:
        rigid.update((matrix, inverse))
    elif proven:
        scaled[matrix] = scale


def _inverse_thunk(m: np.ndarray, shape):
    """The inverse of ``m`` (…,4,4), computed when called, for its :meth:`_DagNode.local_scale`-style
    structure: the transpose form when rigid, the transpose over the scale when a rotation times a scale."""
    proven, scale = shape
    if not proven:
        return lambda: affine_inverse(m)
    if scale is None:
        return lambda: rigid_inverse(m)
    return lambda: scaled_rigid_inverse(m, scale)


_TRANSFORM_LOCAL = ("translate", "rotate", "scale", "shear", "rotateOrder", "rotateAxis", "rotatePivot",
                    "rotatePivotTranslate", "scalePivot", "scalePivotTranslate")


@register_node
class Transform(_DagNode):
    """transform: a DAG node with translate/rotate/scale/shear, pivots and rotate axis."""

    type_name = "transform"
    attributes = _COMMON + (
        Attr("shear", "double3", children=("shearXY", "shearXZ", "shearYZ")),
        Attr("rotatePivot", "double3"),
        Attr("rotatePivotTranslate", "double3"),
        Attr("scalePivot", "double3"),
        Attr("scalePivotTranslate", "double3"),
    ) + _OUTPUTS
    affects = {
        "parentInverseMatrix": ("parentMatrix",),
        "matrix": _TRANSFORM_LOCAL,
        "inverseMatrix": _TRANSFORM_LOCAL,
        "worldMatrix": _TRANSFORM_LOCAL + ("parentMatrix", "inheritsTransform"),
        "worldInverseMatrix": _TRANSFORM_LOCAL + ("parentMatrix", "inheritsTransform"),
    }

    def local_matrix(self, inp, parent=None) -> np.ndarray:
        # Linear part R @ RA @ SH @ S: the Euler rotation between the identity and RA @ SH, then scaled columns.
        rotation = euler_to_matrix(inp["rotate"], inp["rotateOrder"])
        axis = _euler_factor(inp["rotateAxis"])
        shear = inp["shear"]
        stretch = shear_matrix3(shear) if _differs(shear, 0.0) else None
        inner = axis if stretch is None else stretch if axis is None else axis @ stretch
        scale = _unless_unit(inp["scale"])
        translation = inp["translate"]
        # p' = L3·S3·(p − sp) + L3·(sp + st − rp) + rp + rt + t   (pivots are translations)
        sp, st, rp, rt = inp["scalePivot"], inp["scalePivotTranslate"], inp["rotatePivot"], inp["rotatePivotTranslate"]
        if _differs(sp, 0.0) or _differs(st, 0.0) or _differs(rp, 0.0) or _differs(rt, 0.0):
            rot_axis = rotation if axis is None else rotation @ axis
            linear = rotation if inner is None else rotation @ inner
            scaled_sp = sp if scale is None else sp * scale
            translation = (translation + rp + rt - (linear @ scaled_sp[..., None])[..., 0]
                           + (rot_axis @ (sp + st - rp)[..., None])[..., 0])
        return _compose_local(rotation, translation, right=inner, col_scale=scale, parent=parent)

    def local_scale(self, inp):
        # pivots only move the origin; rotate and rotateAxis are rotations: R @ RA @ S without shear
        if _differs(inp["shear"], 0.0):
            return False, None
        return True, _unless_unit(inp["scale"])


_JOINT_LOCAL = ("translate", "rotate", "scale", "rotateOrder", "rotateAxis", "jointOrient",
                "segmentScaleCompensate", "inverseScale")


@register_node
class Joint(_DagNode):
    """joint: a transform with jointOrient and segment scale compensation, no pivots or shear."""

    type_name = "joint"
    attributes = _COMMON + (
        Attr("jointOrient", "double3", angle=True),
        Attr("segmentScaleCompensate", "bool", default=True),
        Attr("inverseScale", "double3", default=(1.0, 1.0, 1.0)),
        Attr("preferredAngle", "double3", angle=True),
        Attr("radius", "double", default=1.0, min=0.0),
    ) + _OUTPUTS
    affects = {
        "parentInverseMatrix": ("parentMatrix",),
        "matrix": _JOINT_LOCAL,
        "inverseMatrix": _JOINT_LOCAL,
        "worldMatrix": _JOINT_LOCAL + ("parentMatrix", "inheritsTransform"),
        "worldInverseMatrix": _JOINT_LOCAL + ("parentMatrix", "inheritsTransform"),
    }

    def local_matrix(self, inp, parent=None) -> np.ndarray:
        # Linear part IS @ JO @ R @ RA @ S: the Euler rotation between JO and RA, then scaled rows (IS) and columns (S).
        rotation = euler_to_matrix(inp["rotate"], inp["rotateOrder"])
        ssc = inp["segmentScaleCompensate"]
        inverse_scale = inp["inverseScale"]
        compensation = None
        if ssc.any() and _differs(inverse_scale, 1.0):
            safe = np.where(np.abs(inverse_scale) > 1e-12, inverse_scale, 1.0)
            compensation = np.where(ssc[..., None], 1.0 / safe, 1.0)  # IS, a diagonal (…,3)
        return _compose_local(rotation, inp["translate"], left=_euler_factor(inp["jointOrient"]),
                              right=_euler_factor(inp["rotateAxis"]), row_scale=compensation,
                              col_scale=_unless_unit(inp["scale"]), parent=parent)

    def local_scale(self, inp):
        # jointOrient, rotate and rotateAxis are rotations: JO @ R @ RA @ S unless the compensation IS applies
        if inp["segmentScaleCompensate"].any() and _differs(inp["inverseScale"], 1.0):
            return False, None
        return True, _unless_unit(inp["scale"])

    def world_scale(self, inp, local):
        if local[0]:
            return super().world_scale(inp, local)
        # P @ IS @ JO @ R @ RA @ S with P = Q·diag(σ), σ the parent's own scale: IS = diag(1/σ)
        # when it compensates every frame with the very values σ, and P @ IS = Q (to rounding).
        sigma = inp.scaled("parentMatrix")
        if sigma is None or not (inp["segmentScaleCompensate"].all() and inp["inheritsTransform"].all()):
            return False, None
        inverse_scale = inp["inverseScale"]
        if not (sigma is inverse_scale or (sigma.shape == inverse_scale.shape and np.array_equal(sigma, inverse_scale))):
            return False, None
        if not (np.abs(inverse_scale) > 1e-12).all():  # local_matrix leaves such axes uncompensated
            return False, None
        return True, _unless_unit(inp["scale"])


@register_node
class Time(NodeType):
    """time: the scene's current time (``time1.outTime``, in frames); animCurves read it."""

    type_name = "time"
    attributes = (Attr("outTime", "double", keyable=True),)

    def compute(self, inp):
        return {}
