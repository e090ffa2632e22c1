"""Curves and surfaces as graph nodes (thesis 3.3.8, 4.1): Maya's shapes and their query nodes.

- ``nurbsCurve`` / ``nurbsSurface``: shapes whose control points are plugs, so rigs can drive
  them. There is no shape/transform split: an optional ``worldMatrix`` input places the
  shape (``worldSpace = worldMatrix · local``), and ``create`` takes upstream geometry
  (e.g. ``skinCluster.outputGeometry[0]``) in place of the control-point plugs, as a shape
  with construction history does in Maya.
- ``curveInfo``, ``pointOnCurveInfo``, ``pointOnSurfaceInfo``, ``closestPointOnSurface``,
  ``closestPointOnMesh``: queries, batched over frames.
- ``motionPath``: position on a curve by parameter or by arc-length fraction, optionally
  oriented along the tangent with an up vector.

Parameters follow Maya: a uniform curve's domain is 0..spans (``minValue``..``maxValue``).
Values outside the domain are clamped (wrapped on periodic curves).
"""

from __future__ import annotations

import numpy as np

from autorig.errors import GraphError
from autorig.graph.data import FORMS, MeshData, NurbsCurveData, NurbsSurfaceData, as_geometry
from autorig.graph.node import Attr, NodeType, register_node
from autorig.math import (ROTATION_ORDERS, axis_rotation_matrix, frame_from_axes, matrix_to_euler, normalize,
                          uniform_maya_knots)

_EPS = 1e-12
#: One double3 as a single item (:func:`_stack_points` copies points whole).
_POINT = np.dtype((np.void, 24))


def _stack_points(elements, plug: str) -> np.ndarray:
    """[(index, (…,3) value)] of a multi double3 → (…, n, 3); indices must be 0..n-1."""
    indices = [i for i, _ in elements]
    if indices != list(range(len(indices))):
        missing = sorted(set(range(max(indices) + 1)) - set(indices)) if indices else []
        raise GraphError(f"{plug}: control points must be numbered 0..n-1 without gaps; missing {missing[:5]}")
    values = [np.asarray(v, dtype=np.float64) for _, v in elements]
    row = np.zeros((len(values), 3))
    for i, v in enumerate(values):
        if v.ndim == 1:
            row[i] = v
    lead = np.broadcast_shapes(*(v.shape for v in values))[:-1]
    if not lead:
        return row
    # One broadcast fill of the constant points' pattern (none when every point animates),
    # then the animated points' slots (filling constants slot by slot would stream the
    # frames once per point). Both copy whole items (the pattern, a point's three doubles)
    # in one loop along the frames, not a short loop per frame: twice as fast, same bytes.
    out = np.empty(lead + row.shape)
    if any(v.ndim == 1 for v in values):
        pattern = np.dtype((np.void, row.nbytes))
        out.reshape(lead + (row.size,)).view(pattern)[..., 0] = row.reshape(-1).view(pattern)[0]
    slots = out.view(_POINT)[..., 0]                                   # (…, n)
    for i, v in enumerate(values):
        if v.ndim > 1:
            if v.shape[-1] == 3 and v.strides[-1] == v.itemsize:
                slots[..., i] = v.view(_POINT)[..., 0]
            else:
                out[..., i, :] = v
    return out


def _constant_int(value, plug: str) -> int:
    """An int attribute that must not animate (degrees, forms)."""
    arr = np.asarray(value)
    if arr.ndim != 0:
        if np.all(arr == arr.reshape(-1)[0]):
            return int(arr.reshape(-1)[0])
        raise GraphError(f"{plug} cannot animate")
    return int(arr)


def _knots_or_uniform(knots, n_cvs: int, degree: int, form: int, plug: str) -> np.ndarray:
    knots = np.asarray(knots, dtype=np.float64).reshape(-1)
    if knots.size == 0:
        if n_cvs < degree + 1:
            raise GraphError(f"{plug}: a degree-{degree} NURBS needs at least {degree + 1} control points, "
                             f"got {n_cvs}")
        return uniform_maya_knots(n_cvs, degree, "periodic" if form == 2 else "open")
    return knots


# --------------------------------------------------------------------------- shapes

@register_node
class NurbsCurve(NodeType):
    """nurbsCurve shape: ``controlPoints[i]`` (double3), ``degree``, ``form``, ``knots``
    (Maya form; empty = uniform, domain 0..spans), optional rational ``weights``.

    A periodic curve (form 2) lists its unique CVs only; the node appends the first
    ``degree`` again, as Maya stores them. ``create`` (upstream geometry) replaces the
    control-point plugs when connected. Outputs ``local`` and ``worldSpace``
    (``worldMatrix`` applied), ``spans``, ``minValue``, ``maxValue``.
    """

    type_name = "nurbsCurve"
    attributes = (
        Attr("controlPoints", "double3", multi=True, children=("xValue", "yValue", "zValue")),
        Attr("degree", "int", default=3, min=1, max=7),
        Attr("form", "enum", default=0, enum=FORMS),
        Attr("knots", "doubleArray"),
        Attr("weights", "doubleArray"),
        Attr("create", "nurbsCurve"),
        Attr("worldMatrix", "matrix"),
        Attr("local", "nurbsCurve", output=True),
        Attr("worldSpace", "nurbsCurve", output=True),
        Attr("spans", "int", output=True),
        Attr("minValue", "double", output=True),
        Attr("maxValue", "double", output=True),
    )

    def compute(self, inp):
        name = inp.node
        create = as_geometry(inp["create"], f"{name}.create", (NurbsCurveData,))
        if create is not None:
            local = create
        else:
            points = inp.multi("controlPoints")
            if not points:
                raise GraphError(f"{name}.controlPoints: a nurbsCurve needs control points (or a connected create)")
            cvs = _stack_points(points, f"{name}.controlPoints")
            degree = _constant_int(inp["degree"], f"{name}.degree")
            form = _constant_int(inp["form"], f"{name}.form")
            weights = np.asarray(inp["weights"], dtype=np.float64)
            if form == 2:  # periodic: repeat the first `degree` CVs (and weights)
                cvs = np.concatenate([cvs, cvs[..., :degree, :]], axis=-2)
                if weights.size:
                    weights = np.concatenate([weights, weights[..., :degree]], axis=-1)
            knots = _knots_or_uniform(inp["knots"], cvs.shape[-2], degree, form, f"{name}.knots")
            local = NurbsCurveData(cvs, knots, degree, form, weights if weights.size else None)
        world = local.transformed(inp["worldMatrix"])
        lo, hi = local.domain
        return {"local": local, "worldSpace": world, "spans": np.asarray(local.spans),
                "minValue": np.asarray(lo), "maxValue": np.asarray(hi)}


@register_node
class NurbsSurface(NodeType):
    """nurbsSurface shape: ``controlPoints[i]`` in Maya's order (index = iu·n_v + iv),
    ``degreeU``/``degreeV``, ``formU``/``formV``, ``knotsU``/``knotsV`` (Maya form; empty =
    uniform). The v count comes from ``knotsV``, else from ``spansV`` (open: n_v = spansV +
    degreeV). Periodic directions are not supported on this node (give the full CVs and
    knots through ``create`` instead). Outputs ``local``, ``worldSpace``.
    """

    type_name = "nurbsSurface"
    attributes = (
        Attr("controlPoints", "double3", multi=True, children=("xValue", "yValue", "zValue")),
        Attr("degreeU", "int", default=3, min=1, max=7),
        Attr("degreeV", "int", default=3, min=1, max=7),
        Attr("formU", "enum", default=0, enum=FORMS),
        Attr("formV", "enum", default=0, enum=FORMS),
        Attr("knotsU", "doubleArray"),
        Attr("knotsV", "doubleArray"),
        Attr("spansV", "int", default=0, min=0),
        Attr("create", "nurbsSurface"),
        Attr("worldMatrix", "matrix"),
        Attr("local", "nurbsSurface", output=True),
        Attr("worldSpace", "nurbsSurface", output=True),
    )

    def compute(self, inp):
        name = inp.node
        create = as_geometry(inp["create"], f"{name}.create", (NurbsSurfaceData,))
        if create is not None:
            local = create
        else:
            points = inp.multi("controlPoints")
            if not points:
                raise GraphError(f"{name}.controlPoints: a nurbsSurface needs control points (or a connected create)")
            flat = _stack_points(points, f"{name}.controlPoints")
            du, dv = _constant_int(inp["degreeU"], f"{name}.degreeU"), _constant_int(inp["degreeV"], f"{name}.degreeV")
            fu, fv = _constant_int(inp["formU"], f"{name}.formU"), _constant_int(inp["formV"], f"{name}.formV")
            if 2 in (fu, fv):
                raise GraphError(f"{name}: periodic forms need full CVs and knots; connect them through create")
            kv = np.asarray(inp["knotsV"], dtype=np.float64).reshape(-1)
            spans_v = _constant_int(inp["spansV"], f"{name}.spansV")
            if kv.size:
                n_v = kv.size - dv + 1
            elif spans_v > 0:
                n_v = spans_v + dv
            else:
                raise GraphError(f"{name}: set knotsV or spansV so the CV grid's v size is known")
            n = flat.shape[-2]
            if n % n_v:
                raise GraphError(f"{name}: {n} control points do not fill rows of {n_v} (v direction)")
            cvs = flat.reshape(*flat.shape[:-2], n // n_v, n_v, 3)
            ku = _knots_or_uniform(inp["knotsU"], n // n_v, du, fu, f"{name}.knotsU")
            kv = _knots_or_uniform(kv, n_v, dv, fv, f"{name}.knotsV")
            local = NurbsSurfaceData(cvs, ku, kv, du, dv, fu, fv)
        return {"local": local, "worldSpace": local.transformed(inp["worldMatrix"])}


# --------------------------------------------------------------------------- queries

def _need(value, plug: str, kinds):
    data = as_geometry(value, plug, kinds)
    if data is None:
        raise GraphError(f"{plug} is not connected")
    return data


@register_node
class CurveInfo(NodeType):
    """curveInfo: ``arcLength`` of ``inputCurve`` (in the space the curve data is in; connect
    ``worldSpace`` for a world-space length), its ``controlPoints[i]``, ``knots`` and ``weights``."""

    type_name = "curveInfo"
    attributes = (
        Attr("inputCurve", "nurbsCurve"),
        Attr("arcLength", "double", output=True),
        Attr("controlPoints", "double3", output=True, multi=True, children=("xValue", "yValue", "zValue")),
        Attr("knots", "doubleArray", output=True),
        Attr("weights", "doubleArray", output=True),
    )

    def compute(self, inp):
        curve = _need(inp["inputCurve"], f"{inp.node}.inputCurve", (NurbsCurveData,))
        out = {"knots": curve.knots.copy(),
               "weights": np.ones(curve.n_cvs) if curve.weights is None else curve.weights}
        if "arcLength" in inp.wanted:
            out["arcLength"] = curve.arc_length
        out["controlPoints"] = {i: curve.cvs[..., i, :] for i in range(curve.n_cvs)}
        return out


def _curve_frame_quantities(curve: NurbsCurveData, u: np.ndarray):
    """Position, first and second derivative and unit tangent at u: each (…, 3)."""
    d = curve.derivatives(u, 2)
    return d[0], d[1], d[2], curve.tangent(u, d[1])


def _principal_normal(d1, d2, tangent):
    """C'' with its tangential part removed (…, 3): points toward the centre of curvature
    with length |C'|²·κ; zero on straight pieces."""
    return d2 - np.sum(d2 * tangent, axis=-1, keepdims=True) * tangent


@register_node
class PointOnCurveInfo(NodeType):
    """pointOnCurveInfo: ``position``, ``tangent`` (C'(u)), ``normalizedTangent``, ``normal``
    (principal normal, C'' minus its tangential part), ``normalizedNormal``,
    ``curvatureCenter``, ``curvatureRadius`` at ``parameter``.

    ``turnOnPercentage`` reads ``parameter`` as 0..1 of the parameter range (not of arc
    length; use motionPath's fractionMode for that) [U]. On a straight piece the normal
    is zero, the curvature radius 0 and the centre the position itself [U].
    """

    type_name = "pointOnCurveInfo"
    attributes = (
        Attr("inputCurve", "nurbsCurve"),
        Attr("parameter", "double", keyable=True),
        Attr("turnOnPercentage", "bool", default=False),
        Attr("position", "double3", output=True),
        Attr("normal", "double3", output=True),
        Attr("normalizedNormal", "double3", output=True),
        Attr("tangent", "double3", output=True),
        Attr("normalizedTangent", "double3", output=True),
        Attr("curvatureCenter", "double3", output=True),
        Attr("curvatureRadius", "double", output=True),
    )

    def compute(self, inp):
        curve = _need(inp["inputCurve"], f"{inp.node}.inputCurve", (NurbsCurveData,))
        u = np.asarray(inp["parameter"], dtype=np.float64)
        u = np.where(inp["turnOnPercentage"], curve.percentage_to_parameter(np.clip(u, 0, 1)), u)
        u = curve.parameter(u)
        # Outputs are computed on first read: a position alone needs no derivatives.
        memo = {}

        def frame():
            if "frame" not in memo:
                pos, d1, d2, t = _curve_frame_quantities(curve, u)
                normal = _principal_normal(d1, d2, t)
                memo["frame"] = pos, d1, t, normal, normalize(normal)
            return memo["frame"]

        def curvature():
            if "curvature" not in memo:
                pos, d1, _, normal, n_hat = frame()
                speed2 = np.einsum("...i,...i->...", d1, d1)
                k_len = np.sqrt(np.einsum("...i,...i->...", normal, normal))   # = κ·|C'|²
                curved = k_len > 1e-12 * np.maximum(speed2, 1.0)
                radius = np.where(curved, speed2 / np.where(curved, k_len, 1.0), 0.0)
                memo["curvature"] = radius, pos + n_hat * radius[..., None]
            return memo["curvature"]

        return {"position": lambda: frame()[0] if "frame" in memo else curve.point(u),
                "tangent": lambda: frame()[1], "normalizedTangent": lambda: frame()[2],
                "normal": lambda: frame()[3], "normalizedNormal": lambda: frame()[4],
                "curvatureRadius": lambda: curvature()[0], "curvatureCenter": lambda: curvature()[1]}


@register_node
class PointOnSurfaceInfo(NodeType):
    """pointOnSurfaceInfo: ``position``, ``normal`` (S_u × S_v), ``normalizedNormal``,
    ``tangentU`` (S_u), ``tangentV`` (S_v) and their normalized forms at
    (``parameterU``, ``parameterV``); ``turnOnPercentage`` reads them as 0..1 of each range."""

    type_name = "pointOnSurfaceInfo"
    attributes = (
        Attr("inputSurface", "nurbsSurface"),
        Attr("parameterU", "double", keyable=True),
        Attr("parameterV", "double", keyable=True),
        Attr("turnOnPercentage", "bool", default=False),
        Attr("position", "double3", output=True),
        Attr("normal", "double3", output=True),
        Attr("normalizedNormal", "double3", output=True),
        Attr("tangentU", "double3", output=True),
        Attr("tangentV", "double3", output=True),
        Attr("normalizedTangentU", "double3", output=True),
        Attr("normalizedTangentV", "double3", output=True),
    )

    def compute(self, inp):
        surface = _need(inp["inputSurface"], f"{inp.node}.inputSurface", (NurbsSurfaceData,))
        u = np.asarray(inp["parameterU"], dtype=np.float64)
        v = np.asarray(inp["parameterV"], dtype=np.float64)
        pu, pv = surface.percentage_to_parameters(np.clip(u, 0, 1), np.clip(v, 0, 1))
        pct = inp["turnOnPercentage"]
        u, v = np.where(pct, pu, u), np.where(pct, pv, v)
        d = surface.derivatives(u, v, 1)
        # Derived outputs are computed on first read.
        return {"position": d[0, 0], "normal": lambda: np.cross(d[1, 0], d[0, 1]),
                "normalizedNormal": lambda: surface.normal(u, v, (d[1, 0], d[0, 1])),
                "tangentU": d[1, 0], "tangentV": d[0, 1],
                "normalizedTangentU": lambda: normalize(d[1, 0]), "normalizedTangentV": lambda: normalize(d[0, 1])}


@register_node
class ClosestPointOnSurface(NodeType):
    """closestPointOnSurface: the point of ``inputSurface`` closest to ``inPosition``
    (``position``, ``parameterU``, ``parameterV``): the global search of
    ``nurbs.closest_point_on_surface`` (Newton over all frames at once, restarted in every
    cell of the surface whose bounds say a closer point may hide there; a constant ribbon,
    degree 1 with 2 CVs in one direction, as a certified 1-D problem), warm-started from a
    few frames' results when the query moves smoothly (same result, cheaper)."""

    type_name = "closestPointOnSurface"
    attributes = (
        Attr("inputSurface", "nurbsSurface"),
        Attr("inPosition", "double3", keyable=True),
        Attr("position", "double3", output=True),
        Attr("parameterU", "double", output=True),
        Attr("parameterV", "double", output=True),
    )

    def compute(self, inp):
        surface = _need(inp["inputSurface"], f"{inp.node}.inputSurface", (NurbsSurfaceData,))
        # Frames of one chunk are consecutive: warm starts from a few global solves (same result).
        u, v, pos, _ = surface.closest_point_coherent(np.asarray(inp["inPosition"], dtype=np.float64))
        return {"position": pos, "parameterU": u, "parameterV": v}


def _is_similarity(m: np.ndarray) -> bool:
    """True when every 3×3 part is rotation × uniform scale (distances scale uniformly)."""
    lin = m[..., :3, :3]
    gram = np.swapaxes(lin, -1, -2) @ lin
    s = np.trace(gram, axis1=-2, axis2=-1)[..., None, None] / 3.0
    return bool(np.all(np.abs(gram - s * np.eye(3)) <= 1e-9 * np.maximum(s, 1.0)) and np.all(s > 1e-18))


@register_node
class ClosestPointOnMesh(NodeType):
    """closestPointOnMesh: the point of ``inMesh`` (placed by ``inputMatrix``) closest to
    ``inPosition``: ``position``, ``normal`` (interpolated vertex normal), ``parameterU``/
    ``parameterV`` (interpolated uv), ``closestFaceIndex`` (triangle index),
    ``closestVertexIndex`` (the face corner nearest the result).

    Exact (see :meth:`MeshData.closest_point`). A rigid or uniformly scaled ``inputMatrix``
    moves the query into mesh space, so a constant mesh keeps its search grid even when the
    matrix animates.
    """

    type_name = "closestPointOnMesh"
    attributes = (
        Attr("inMesh", "mesh"),
        Attr("inPosition", "double3", keyable=True),
        Attr("inputMatrix", "matrix"),
        Attr("position", "double3", output=True),
        Attr("normal", "double3", output=True),
        Attr("parameterU", "double", output=True),
        Attr("parameterV", "double", output=True),
        Attr("closestFaceIndex", "int", output=True),
        Attr("closestVertexIndex", "int", output=True),
    )

    def compute(self, inp):
        mesh = _need(inp["inMesh"], f"{inp.node}.inMesh", (MeshData,))
        m = np.asarray(inp["inputMatrix"], dtype=np.float64)
        q = np.asarray(inp["inPosition"], dtype=np.float64)
        identity = m.ndim == 2 and np.array_equal(m, np.eye(4))
        if identity:
            r = mesh.closest_point(q)
            pos, normal = r["position"], r["normal"]
        elif _is_similarity(m):
            lin, t = m[..., :3, :3], m[..., :3, 3]
            scale2 = np.trace(np.swapaxes(lin, -1, -2) @ lin, axis1=-2, axis2=-1)[..., None] / 3.0
            inv_lin = np.swapaxes(lin, -1, -2) / scale2[..., None]         # (sR)⁻¹ = Rᵀ/s = (sR)ᵀ/s²
            q_local = np.einsum("...ij,...j->...i", inv_lin, q - t)
            r = mesh.closest_point(q_local)
            pos = np.einsum("...ij,...j->...i", lin, r["position"]) + t
            normal = normalize(np.einsum("...ij,...j->...i", lin, r["normal"]))
        else:
            r = mesh.transformed(m).closest_point(q)
            pos, normal = r["position"], r["normal"]
        return {"position": pos, "normal": normal, "parameterU": r["uv"][..., 0], "parameterV": r["uv"][..., 1],
                "closestFaceIndex": r["face"], "closestVertexIndex": r["vertex"]}


# --------------------------------------------------------------------------- motionPath

_AXES = ("x", "y", "z")


def _follow_frame(front: np.ndarray, up: np.ndarray, front_axis: int, up_axis: int) -> np.ndarray:
    """Rotation (…, 3, 3) whose column ``front_axis`` is ``front`` (unit) and whose column
    ``up_axis`` is ``up`` made perpendicular to it; right-handed (``frame_from_axes``).

    An up parallel to the front (or zero) is replaced by the world axis least parallel
    to the front; a zero front (a curve collapsed to a point) by world X.
    """
    return frame_from_axes(front, up, front_axis, up_axis, fallback=_WORLD_X)


_WORLD_X = np.array([1.0, 0.0, 0.0])


_WORLD_UP = ("scene", "object", "objectRotation", "vector", "normal")


@register_node
class MotionPath(NodeType):
    """motionPath (thesis 3.3.8): ``allCoordinates`` on ``geometryPath`` and, with ``follow``,
    a ``rotate`` that turns ``frontAxis`` along the tangent and ``upAxis`` toward the up vector.

    - ``fractionMode`` off (the thesis's parametricLength on): ``uValue`` is the curve
      parameter, 0..spans on Maya's uniform curves, so an object keeps its parameter when
      control points move. On: ``uValue`` is 0..1 of the arc length, so an object at 0.5
      stays at half the current length.
    - ``worldUpType``: 0 scene (+Y), 1 object (toward ``worldUpMatrix``'s position),
      2 objectRotation (``worldUpVector`` rotated by ``worldUpMatrix``), 3 vector
      (``worldUpVector``), 4 normal (the curve's principal normal; scene up on straight
      pieces) [U].
    - ``inverseFront``/``inverseUp`` negate the front/up directions; ``frontTwist``,
      ``upTwist``, ``sideTwist`` then rotate about the local front, up and side axes
      (``R = R_frame · R_front · R_up · R_side``) [U: Maya's composition order].
    - ``bank`` rolls about the front axis by ``bankScale`` × the curvature turning about
      the up vector (radians per unit of 1/length), clamped to ±``bankLimit`` [U].
    - Up parallel to the tangent falls back to the world axis least parallel to it.
    - Defaults: follow off, frontAxis y, upAxis z, worldUpType scene (the pathAnimation
      command's followAxis y; upAxis z is our choice [U]). The thesis uses front X, up Y.
    ``rotate`` is decomposed in ``rotateOrder``; ``orientMatrix`` holds the rotation.
    """

    type_name = "motionPath"
    attributes = (
        Attr("geometryPath", "nurbsCurve"),
        Attr("uValue", "double", keyable=True),
        Attr("fractionMode", "bool", default=False),
        Attr("follow", "bool", default=False),
        Attr("frontAxis", "enum", default=1, enum=_AXES),
        Attr("upAxis", "enum", default=2, enum=_AXES),
        Attr("inverseFront", "bool", default=False),
        Attr("inverseUp", "bool", default=False),
        Attr("worldUpType", "enum", default=0, enum=_WORLD_UP),
        Attr("worldUpVector", "double3", default=(0.0, 1.0, 0.0)),
        Attr("worldUpMatrix", "matrix"),
        Attr("frontTwist", "double", angle=True, keyable=True),
        Attr("upTwist", "double", angle=True, keyable=True),
        Attr("sideTwist", "double", angle=True, keyable=True),
        Attr("bank", "bool", default=False),
        Attr("bankScale", "double", default=1.0),
        Attr("bankLimit", "double", default=90.0, angle=True),
        Attr("rotateOrder", "enum", default=0, enum=tuple(ROTATION_ORDERS)),
        Attr("allCoordinates", "double3", output=True, children=("xCoordinate", "yCoordinate", "zCoordinate")),
        Attr("rotate", "double3", output=True, angle=True),
        Attr("orientMatrix", "matrix", output=True),
    )
    def compute(self, inp):
        name = inp.node
        curve = _need(inp["geometryPath"], f"{name}.geometryPath", (NurbsCurveData,))
        u = self._parameter(curve, inp)          # solved once for position and frame
        follow = np.asarray(inp["follow"])
        if not np.any(follow):
            pos = curve.point(u)
            lead = np.broadcast_shapes(pos.shape[:-1], follow.shape)
            return {"allCoordinates": pos, "rotate": np.zeros(lead + (3,)),
                    "orientMatrix": np.broadcast_to(np.eye(4), lead + (4, 4)).copy()}
        # C'' only for the curve's normal as up vector and for banking.
        curvature = _constant_int(inp["worldUpType"], f"{name}.worldUpType") == 4 or np.any(inp["bank"])
        d = curve.derivatives(u, 2 if curvature else 1)
        rot = self._frame(curve, u, d, inp)
        if follow.ndim:
            rot = np.where(follow[..., None, None], rot, np.eye(3))

        def orient_matrix():
            m = np.zeros(rot.shape[:-2] + (4, 4))
            m[..., :3, :3] = rot
            m[..., 3, 3] = 1.0
            return m

        return {"allCoordinates": d[0], "orientMatrix": orient_matrix,
                "rotate": matrix_to_euler(rot, np.asarray(inp["rotateOrder"]))}

    @staticmethod
    def _parameter(curve: NurbsCurveData, inp) -> np.ndarray:
        u = np.asarray(inp["uValue"], dtype=np.float64)
        fraction = np.asarray(inp["fractionMode"])
        if fraction.ndim == 0:
            return curve.fraction_to_parameter(u) if fraction else curve.parameter(u)
        return np.where(fraction, curve.fraction_to_parameter(u), curve.parameter(u))

    @staticmethod
    def _frame(curve: NurbsCurveData, u, d, inp) -> np.ndarray:
        name = inp.node
        front_axis = _constant_int(inp["frontAxis"], f"{name}.frontAxis")
        up_axis = _constant_int(inp["upAxis"], f"{name}.upAxis")
        if front_axis == up_axis:
            raise GraphError(f"{name}: frontAxis and upAxis are both {_AXES[front_axis]}; choose different axes")
        tangent = curve.tangent(u, d[1])
        up = MotionPath._world_up(inp, d[0], d, tangent)
        inverse_front, inverse_up = np.asarray(inp["inverseFront"]), np.asarray(inp["inverseUp"])
        front = np.where(inverse_front[..., None], -tangent, tangent) if np.any(inverse_front) else tangent
        up_dir = np.where(inverse_up[..., None], -up, up) if np.any(inverse_up) else up
        rot = _follow_frame(front, up_dir, front_axis, up_axis)
        side_axis = 3 - front_axis - up_axis
        twists = [(front_axis, inp["frontTwist"]), (up_axis, inp["upTwist"]), (side_axis, inp["sideTwist"])]
        if np.any(inp["bank"]):
            twists.insert(1, (front_axis, MotionPath._bank(inp, d, up)))
        for axis, angle in twists:
            if np.any(angle != 0):
                rot = rot @ axis_rotation_matrix(axis, angle)
        return rot

    @staticmethod
    def _world_up(inp, pos, d, tangent) -> np.ndarray:
        """The up vector of ``worldUpType``: (3,) when one serves every frame (scene up, a
        constant vector; :func:`frame_from_axes` then works out its length once), else (…, 3)."""
        kind = _constant_int(inp["worldUpType"], f"{inp.node}.worldUpType")
        vector = np.asarray(inp["worldUpVector"], dtype=np.float64)
        matrix = np.asarray(inp["worldUpMatrix"], dtype=np.float64)
        scene = np.array([0.0, 1.0, 0.0])
        if kind == 0:
            return scene
        if kind == 1:
            return matrix[..., :3, 3] - pos
        if kind == 2:
            return np.einsum("...ij,...j->...i", matrix[..., :3, :3], vector)
        if kind == 3:
            return vector
        normal = _principal_normal(d[1], d[2], tangent)
        curved = np.linalg.norm(normal, axis=-1, keepdims=True) > 1e-9
        return np.where(curved, normal, scene)

    @staticmethod
    def _bank(inp, d, up) -> np.ndarray:
        """Signed curvature turning about the up vector × bankScale, clamped to ±bankLimit."""
        speed = np.linalg.norm(d[1], axis=-1)
        turn = np.sum(np.cross(d[1], d[2]) * normalize(up), axis=-1)
        kappa = np.where(speed > _EPS, turn / np.maximum(speed, _EPS) ** 3, 0.0)
        limit = np.abs(inp["bankLimit"])
        return np.clip(inp["bankScale"] * kappa, -limit, limit)
