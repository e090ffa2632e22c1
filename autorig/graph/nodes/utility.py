"""Maya's utility nodes (rigging-math.md §7), batched over frames.

Each node keeps Maya's type name, attribute names, defaults and enum order, so
a recipe written for Maya (``multiplyDivide.input2X``, ``blendColors.blender``)
carries over one to one. Where Maya's behaviour would produce a non-finite
number (division by zero, ``0 ** -1``, a negative base to a fractional power)
the output is 0, so a rig never emits NaN.
"""

from __future__ import annotations

import numpy as np

from autorig.graph.node import Attr, NodeType, register_node
from autorig.math import (
    ROTATION_ORDERS,
    affine_inverse,
    compose,
    decompose,
    euler_to_matrix,
    matrix_product,
    matrix_to_euler,
    orthonormalize,
    quat_from_axis_angle,
    quat_from_matrix,
    quat_to_matrix,
)

_ORDERS = tuple(ROTATION_ORDERS)


def _rgb(name: str, **kw) -> Attr:
    return Attr(name, "double3", children=(name + "R", name + "G", name + "B"), **kw)


def _finite(x: np.ndarray) -> np.ndarray:
    """Replace non-finite results by 0 (documented policy of this module); ``x`` itself when all are finite."""
    finite = np.isfinite(x)
    return np.asarray(x) if finite.all() else np.where(finite, x, 0.0)


@register_node
class BlendColors(NodeType):
    """blendColors: ``output = color1 · blender + color2 · (1 − blender)``."""

    type_name = "blendColors"
    attributes = (
        _rgb("color1", default=(1.0, 0.0, 0.0), keyable=True),
        _rgb("color2", default=(0.0, 0.0, 1.0), keyable=True),
        Attr("blender", "double", default=0.5, min=0.0, max=1.0, keyable=True),
        _rgb("output", output=True),
    )

    def compute(self, inp):
        b = np.asarray(inp["blender"])[..., None]
        return {"output": inp["color1"] * b + inp["color2"] * (1.0 - b)}


@register_node
class MultiplyDivide(NodeType):
    """multiplyDivide: per axis ``input1 (op) input2``; operation noOperation, multiply, divide, power."""

    type_name = "multiplyDivide"
    attributes = (
        Attr("operation", "enum", default=1, enum=("noOperation", "multiply", "divide", "power")),
        Attr("input1", "double3", keyable=True),
        Attr("input2", "double3", default=(1.0, 1.0, 1.0), keyable=True),
        Attr("output", "double3", output=True),
    )

    def compute(self, inp):
        a, b, op = inp["input1"], inp["input2"], np.asarray(inp["operation"])
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            if op.ndim == 0:  # the usual case: one operation for every frame, the only one computed
                out = self._OPERATIONS[int(op)](a, b)
            else:
                out = np.choose(op[..., None], np.broadcast_arrays(*(f(a, b) for f in self._OPERATIONS)))
        return {"output": _finite(out)}

    #: noOperation (``input1``, broadcast against ``input2``), multiply, divide, power
    _OPERATIONS = (lambda a, b: a + 0.0 * b, np.multiply, np.divide, np.power)


@register_node
class AddDoubleLinear(NodeType):
    """addDoubleLinear: ``output = input1 + input2``."""

    type_name = "addDoubleLinear"
    attributes = (Attr("input1", "double", keyable=True), Attr("input2", "double", keyable=True),
                  Attr("output", "double", output=True))

    def compute(self, inp):
        return {"output": inp["input1"] + inp["input2"]}


@register_node
class MultDoubleLinear(NodeType):
    """multDoubleLinear: ``output = input1 · input2``."""

    type_name = "multDoubleLinear"
    attributes = (Attr("input1", "double", default=1.0, keyable=True),
                  Attr("input2", "double", default=1.0, keyable=True),
                  Attr("output", "double", output=True))

    def compute(self, inp):
        return {"output": inp["input1"] * inp["input2"]}


@register_node
class PlusMinusAverage(NodeType):
    """plusMinusAverage: sum, subtract (``in[0] − in[1] − …``) or average of input1D/2D/3D elements.

    Operation noOperation passes the first element through. Average divides by
    the number of *existing* elements (sparse indices count once each).
    """

    type_name = "plusMinusAverage"
    attributes = (
        Attr("operation", "enum", default=1, enum=("noOperation", "sum", "subtract", "average")),
        Attr("input1D", "double", multi=True, keyable=True),
        Attr("input2D", "double2", multi=True, children=("input2Dx", "input2Dy")),
        Attr("input3D", "double3", multi=True, children=("input3Dx", "input3Dy", "input3Dz")),
        Attr("output1D", "double", output=True),
        Attr("output2D", "double2", output=True, children=("output2Dx", "output2Dy")),
        Attr("output3D", "double3", output=True, children=("output3Dx", "output3Dy", "output3Dz")),
    )

    def compute(self, inp):
        op = int(inp["operation"])
        return {name: self._combine(op, [v for _, v in inp.multi(source)], shape)
                for name, source, shape in (("output1D", "input1D", ()), ("output2D", "input2D", (2,)),
                                            ("output3D", "input3D", (3,)))}

    @staticmethod
    def _combine(op: int, values: list[np.ndarray], shape: tuple) -> np.ndarray:
        if not values:
            return np.zeros(shape)
        if op == 0:
            return values[0]
        if op == 2:
            return values[0] - sum(values[1:], np.zeros(shape))
        total = sum(values[1:], values[0])
        return total / len(values) if op == 3 else total


@register_node
class Clamp(NodeType):
    """clamp: ``output = min(max(input, min), max)`` per channel (if min > max, max wins)."""

    type_name = "clamp"
    attributes = (_rgb("min"), _rgb("max"), _rgb("input", keyable=True), _rgb("output", output=True))

    def compute(self, inp):
        return {"output": np.minimum(np.maximum(inp["input"], inp["min"]), inp["max"])}


@register_node
class Reverse(NodeType):
    """reverse: ``output = 1 − input`` per axis."""

    type_name = "reverse"
    attributes = (Attr("input", "double3", keyable=True), Attr("output", "double3", output=True))

    def compute(self, inp):
        return {"output": 1.0 - inp["input"]}


@register_node
class Condition(NodeType):
    """condition: ``outColor = colorIfTrue if firstTerm (op) secondTerm else colorIfFalse``, per frame."""

    type_name = "condition"
    attributes = (
        Attr("operation", "enum", default=0, enum=("equal", "notEqual", "greaterThan", "greaterOrEqual",
                                                  "lessThan", "lessOrEqual")),
        Attr("firstTerm", "double", keyable=True),
        Attr("secondTerm", "double", keyable=True),
        _rgb("colorIfTrue", default=(0.0, 0.0, 0.0)),
        _rgb("colorIfFalse", default=(1.0, 1.0, 1.0)),
        _rgb("outColor", output=True),
    )
    _TESTS = (np.equal, np.not_equal, np.greater, np.greater_equal, np.less, np.less_equal)

    def compute(self, inp):
        test = self._TESTS[int(inp["operation"])](inp["firstTerm"], inp["secondTerm"])
        return {"outColor": np.where(np.asarray(test)[..., None], inp["colorIfTrue"], inp["colorIfFalse"])}


@register_node
class DistanceBetween(NodeType):
    """distanceBetween: ``‖inMatrix1 @ point1 − inMatrix2 @ point2‖`` (points taken through their matrices)."""

    type_name = "distanceBetween"
    attributes = (
        Attr("point1", "double3"), Attr("inMatrix1", "matrix"),
        Attr("point2", "double3"), Attr("inMatrix2", "matrix"),
        Attr("distance", "double", output=True),
    )

    def compute(self, inp):
        p1 = (inp["inMatrix1"][..., :3, :3] @ inp["point1"][..., None])[..., 0] + inp["inMatrix1"][..., :3, 3]
        p2 = (inp["inMatrix2"][..., :3, :3] @ inp["point2"][..., None])[..., 0] + inp["inMatrix2"][..., :3, 3]
        return {"distance": np.linalg.norm(p1 - p2, axis=-1)}


@register_node
class AngleBetween(NodeType):
    """angleBetween: the rotation taking vector1 to vector2 as angle, axis and xyz Euler angles.

    Parallel vectors give angle 0 and axis (0, 0, 0)... except opposite vectors,
    which turn 180° about an axis perpendicular to vector1 (chosen, documented).
    """

    type_name = "angleBetween"
    attributes = (
        Attr("vector1", "double3", default=(1.0, 0.0, 0.0)),
        Attr("vector2", "double3", default=(0.0, 1.0, 0.0)),
        Attr("angle", "double", output=True, angle=True),
        Attr("axis", "double3", output=True),
        Attr("euler", "double3", output=True, angle=True),
    )

    def compute(self, inp):
        v1, v2 = np.broadcast_arrays(inp["vector1"], inp["vector2"])
        n1, n2 = np.linalg.norm(v1, axis=-1), np.linalg.norm(v2, axis=-1)
        cross = np.cross(v1, v2)
        sin = np.linalg.norm(cross, axis=-1)
        cos = np.sum(v1 * v2, axis=-1)
        angle = np.arctan2(sin, cos)
        degenerate = sin <= 1e-12 * np.maximum(n1 * n2, 1e-300)
        # opposite vectors: any axis perpendicular to vector1
        helper = np.where(np.abs(v1[..., :1]) < 0.9 * np.maximum(n1, 1e-300)[..., None], [1.0, 0.0, 0.0],
                          [0.0, 1.0, 0.0])
        perpendicular = np.cross(v1, helper)
        axis_raw = np.where(degenerate[..., None], np.where((cos < 0)[..., None], perpendicular, 0.0), cross)
        norm = np.linalg.norm(axis_raw, axis=-1, keepdims=True)
        axis = np.where(norm > 0, axis_raw / np.where(norm > 0, norm, 1.0), 0.0)
        angle = np.where(degenerate & (cos >= 0), 0.0, angle)
        rotation = quat_to_matrix(quat_from_axis_angle(axis, angle))
        return {"angle": angle, "axis": axis, "euler": matrix_to_euler(rotation, "xyz")}


@register_node
class DecomposeMatrix(NodeType):
    """decomposeMatrix: translate, rotate (in inputRotateOrder), scale, shear and quaternion of a matrix."""

    type_name = "decomposeMatrix"
    attributes = (
        Attr("inputMatrix", "matrix"),
        Attr("inputRotateOrder", "enum", default=0, enum=_ORDERS),
        Attr("outputTranslate", "double3", output=True),
        Attr("outputRotate", "double3", output=True, angle=True),
        Attr("outputScale", "double3", output=True),
        Attr("outputShear", "double3", output=True, children=("outputShearXY", "outputShearXZ", "outputShearYZ")),
        Attr("outputQuat", "double4", output=True),
    )

    def compute(self, inp):
        # A rig reads one or two of these outputs (a position, a rotation): each is a thunk, computed
        # only if read; the decomposition behind them is shared.
        parts = _Decomposition(inp["inputMatrix"])
        order = inp["inputRotateOrder"]
        return {
            "outputTranslate": parts.translate,
            "outputRotate": lambda: matrix_to_euler(parts.rotation(), order),
            "outputScale": lambda: parts.full().scale,
            "outputShear": lambda: parts.full().shear,
            "outputQuat": lambda: quat_from_matrix(parts.rotation()),
        }


class _Decomposition:
    """:func:`autorig.math.decompose` of one matrix ``(…,4,4)``, each part computed on first use
    (the rotation alone is the cheaper :func:`autorig.math.orthonormalize`, the same Gram–Schmidt)."""

    def __init__(self, m: np.ndarray):
        self.m = m
        self._full = None
        self._rotation = None

    def translate(self) -> np.ndarray:
        return self.m[..., :3, 3].copy()

    def full(self):
        if self._full is None:
            self._full = decompose(self.m)
            self._rotation = self._full.rotation
        return self._full

    def rotation(self) -> np.ndarray:
        if self._rotation is None:
            self._rotation = orthonormalize(self.m)
        return self._rotation


@register_node
class ComposeMatrix(NodeType):
    """composeMatrix: a matrix from translate, rotate (Euler or quaternion), scale and shear."""

    type_name = "composeMatrix"
    attributes = (
        Attr("inputTranslate", "double3"),
        Attr("inputRotate", "double3", angle=True),
        Attr("inputScale", "double3", default=(1.0, 1.0, 1.0)),
        Attr("inputShear", "double3", children=("inputShearXY", "inputShearXZ", "inputShearYZ")),
        Attr("inputQuat", "double4", default=(0.0, 0.0, 0.0, 1.0)),
        Attr("inputRotateOrder", "enum", default=0, enum=_ORDERS),
        Attr("useEulerRotation", "bool", default=True),
        Attr("outputMatrix", "matrix", output=True),
    )

    def compute(self, inp):
        if np.all(inp["useEulerRotation"]):
            rotation = euler_to_matrix(inp["inputRotate"], inp["inputRotateOrder"])
        else:
            rotation = quat_to_matrix(inp["inputQuat"])
        return {"outputMatrix": compose(inp["inputTranslate"], rotation, inp["inputScale"], inp["inputShear"])}


@register_node
class MultMatrix(NodeType):
    """multMatrix: Maya's ``matrixIn[0] * matrixIn[1] * …`` (row vectors), i.e. ``… @ M1 @ M0`` here.

    The usual recipe ``matrixIn[0] = child.worldMatrix, matrixIn[1] = parent.worldInverseMatrix``
    gives the child's matrix relative to the parent.
    """

    type_name = "multMatrix"
    attributes = (Attr("matrixIn", "matrix", multi=True), Attr("matrixSum", "matrix", output=True))

    def compute(self, inp):
        # Runs of constant factors are multiplied first (4×4 products), so each animated factor costs
        # one batched product, and a product with a constant is one BLAS call (matrix_product).
        factors: list[np.ndarray] = []  # in the order they apply: matrixIn[0] first
        for _, m in inp.multi("matrixIn"):
            if factors and m.ndim == 2 and factors[-1].ndim == 2:
                factors[-1] = m @ factors[-1]
            else:
                factors.append(m)
        if not factors:
            return {"matrixSum": np.eye(4)}
        result = factors[0] if len(factors) > 1 else factors[0].copy()  # never hand an input on as the output
        for m in factors[1:]:
            result = matrix_product(m, result)
        return {"matrixSum": result}


@register_node
class InverseMatrix(NodeType):
    """inverseMatrix: the inverse of an affine matrix."""

    type_name = "inverseMatrix"
    attributes = (Attr("inputMatrix", "matrix"), Attr("outputMatrix", "matrix", output=True))

    def compute(self, inp):
        return {"outputMatrix": affine_inverse(inp["inputMatrix"])}


@register_node
class RemapValue(NodeType):
    """remapValue: ``outValue = outputMin + ramp(t) · (outputMax − outputMin)``, ``t`` from the input range.

    The ramp is ``value[i]`` (value_Position, value_FloatValue, value_Interp:
    None, Linear, Smooth, Spline); each point's interpolation applies to the
    span that starts at it. With no points the ramp is the identity line.
    """

    type_name = "remapValue"
    attributes = (
        Attr("inputValue", "double", keyable=True),
        Attr("inputMin", "double", default=0.0),
        Attr("inputMax", "double", default=1.0),
        Attr("outputMin", "double", default=0.0),
        Attr("outputMax", "double", default=1.0),
        Attr("value", "compound", multi=True, children=(
            Attr("value_Position", "double"),
            Attr("value_FloatValue", "double"),
            Attr("value_Interp", "enum", default=1, enum=("none", "linear", "smooth", "spline")),
        )),
        Attr("outValue", "double", output=True),
    )

    def compute(self, inp):
        span = inp["inputMax"] - inp["inputMin"]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = _finite((inp["inputValue"] - inp["inputMin"]) / span)
        points = inp.multi("value")
        if points:
            ramp = ramp_value(t, [p["value_Position"] for _, p in points], [p["value_FloatValue"] for _, p in points],
                              [p["value_Interp"] for _, p in points])
        else:
            ramp = np.clip(t, 0.0, 1.0)
        return {"outValue": inp["outputMin"] + ramp * (inp["outputMax"] - inp["outputMin"])}


def ramp_value(t, positions, values, interps) -> np.ndarray:
    """Evaluate a Maya ramp at ``t`` (…,). ``positions``/``values``/``interps`` are per point
    (each a scalar or frames array). Points are sorted by position; outside the ramp the
    end values hold."""
    t = np.asarray(t, dtype=np.float64)
    pos = np.stack(np.broadcast_arrays(*[np.asarray(p, dtype=np.float64) for p in positions]), axis=-1)
    val = np.stack(np.broadcast_arrays(*[np.asarray(v, dtype=np.float64) for v in values]), axis=-1)
    itp = np.stack(np.broadcast_arrays(*[np.asarray(i, dtype=np.int64) for i in interps]), axis=-1)
    order = np.argsort(pos, axis=-1, kind="stable")
    pos, val, itp = (np.take_along_axis(a, order, axis=-1) for a in (pos, val, itp))
    n = pos.shape[-1]
    lead = np.broadcast_shapes(t.shape, pos.shape[:-1])
    pos, val, itp = (np.broadcast_to(a, lead + (n,)) for a in (pos, val, itp))
    t = np.broadcast_to(t, lead)
    k = np.clip(np.sum(pos <= t[..., None], axis=-1) - 1, 0, max(n - 2, 0))

    def at(a, offset):
        return np.take_along_axis(a, np.clip(k + offset, 0, n - 1)[..., None], axis=-1)[..., 0]

    p0, p1, v0, v1, mode = at(pos, 0), at(pos, 1), at(val, 0), at(val, 1), at(itp, 0)
    width = p1 - p0
    s = np.clip(np.where(width > 0, (t - p0) / np.where(width > 0, width, 1.0), 0.0), 0.0, 1.0)
    smooth = s * s * (3.0 - 2.0 * s)
    # Catmull-Rom tangents from the neighbouring points (one-sided at the ends)
    pm, vm, pp, vp = at(pos, -1), at(val, -1), at(pos, 2), at(val, 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        m0 = _finite((v1 - vm) / (p1 - pm)) * width
        m1 = _finite((vp - v0) / (pp - p0)) * width
    s2, s3 = s * s, s * s * s
    spline = (2 * s3 - 3 * s2 + 1) * v0 + (s3 - 2 * s2 + s) * m0 + (-2 * s3 + 3 * s2) * v1 + (s3 - s2) * m1
    inside = np.choose(np.clip(mode, 0, 3), (v0, v0 + (v1 - v0) * s, v0 + (v1 - v0) * smooth, spline))
    result = np.where(t <= pos[..., 0], val[..., 0], np.where(t >= pos[..., -1], val[..., -1], inside))
    return result if n > 1 else np.broadcast_to(val[..., 0], lead).copy()


@register_node
class SetRange(NodeType):
    """setRange: maps value from [oldMin, oldMax] to [min, max] per axis, clamped to the old range."""

    type_name = "setRange"
    attributes = (
        Attr("value", "double3", keyable=True), Attr("min", "double3"), Attr("max", "double3"),
        Attr("oldMin", "double3"), Attr("oldMax", "double3"), Attr("outValue", "double3", output=True),
    )

    def compute(self, inp):
        lo, hi = inp["oldMin"], inp["oldMax"]
        value = np.clip(inp["value"], np.minimum(lo, hi), np.maximum(lo, hi))
        with np.errstate(divide="ignore", invalid="ignore"):
            t = _finite((value - lo) / (hi - lo))
        return {"outValue": inp["min"] + t * (inp["max"] - inp["min"])}


@register_node
class VectorProduct(NodeType):
    """vectorProduct: dotProduct, crossProduct, vectorMatrixProduct or pointMatrixProduct, optionally normalized."""

    type_name = "vectorProduct"
    attributes = (
        Attr("operation", "enum", default=1, enum=("noOperation", "dotProduct", "crossProduct",
                                                  "vectorMatrixProduct", "pointMatrixProduct")),
        Attr("input1", "double3"), Attr("input2", "double3"), Attr("matrix", "matrix"),
        Attr("normalizeOutput", "bool", default=False),
        Attr("output", "double3", output=True),
    )

    def compute(self, inp):
        a, b, m, op = inp["input1"], inp["input2"], inp["matrix"], int(inp["operation"])
        if op == 1:
            out = np.repeat(np.sum(a * b, axis=-1, keepdims=True), 3, axis=-1)
        elif op == 2:
            out = np.cross(a, b)
        elif op == 3:
            out = (m[..., :3, :3] @ a[..., None])[..., 0]
        elif op == 4:
            out = (m[..., :3, :3] @ a[..., None])[..., 0] + m[..., :3, 3]
        else:
            out = a + 0.0 * b
        if np.any(inp["normalizeOutput"]) and op != 1:
            norm = np.linalg.norm(out, axis=-1, keepdims=True)
            out = np.where(norm > 0, out / np.where(norm > 0, norm, 1.0), 0.0)
        return {"output": out}


@register_node
class PointMatrixMult(NodeType):
    """pointMatrixMult: ``output = inMatrix @ inPoint`` (as a vector when vectorMultiply is on)."""

    type_name = "pointMatrixMult"
    attributes = (Attr("inPoint", "double3"), Attr("inMatrix", "matrix"), Attr("vectorMultiply", "bool"),
                  Attr("output", "double3", output=True))

    def compute(self, inp):
        m = inp["inMatrix"]
        out = (m[..., :3, :3] @ inp["inPoint"][..., None])[..., 0]
        if not np.all(inp["vectorMultiply"]):
            out = out + np.where(np.asarray(inp["vectorMultiply"])[..., None], 0.0, m[..., :3, 3])
        return {"output": out}


@register_node
class BlendTwoAttr(NodeType):
    """blendTwoAttr: ``output = input[0] · (1 − attributesBlender) + input[1] · attributesBlender``."""

    type_name = "blendTwoAttr"
    attributes = (Attr("input", "double", multi=True), Attr("attributesBlender", "double", default=0.5),
                  Attr("output", "double", output=True))

    def compute(self, inp):
        values = [v for _, v in inp.multi("input")] + [np.zeros(())] * 2
        b = inp["attributesBlender"]
        return {"output": values[0] * (1.0 - b) + values[1] * b}


@register_node
class UnitConversion(NodeType):
    """unitConversion: ``output = input · conversionFactor`` (connections insert the factor implicitly)."""

    type_name = "unitConversion"
    attributes = (Attr("input", "double"), Attr("conversionFactor", "double", default=1.0),
                  Attr("output", "double", output=True))

    def compute(self, inp):
        return {"output": inp["input"] * inp["conversionFactor"]}
