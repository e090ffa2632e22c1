"""``skinCluster`` on the control points of curves and surfaces (thesis 4.1.6) — and on mesh vertices.

Linear blend skinning (rigging-math.md §8), per point ``p`` of the input geometry:

    p' = Σ_i w_pi · matrix[i] · bindPreMatrix[i] · geomMatrix · p

- ``matrix[i]``: influence i's current world matrix (connect ``joint.worldMatrix``).
- ``bindPreMatrix[i]``: the inverse of influence i's world matrix at bind time (connect
  ``joint.worldInverseMatrix`` at bind, or set it); identity where unset, as in Maya.
- ``geomMatrix``: the geometry's bind-time world matrix (identity by default).
- Weights: ``weightList[p]`` is a doubleArray with one weight per influence *index*
  (entry ``i`` weighs ``matrix[i]``; shorter arrays mean zeros), like Maya's
  ``weightList[p].weights[i]`` made dense. Points are numbered as Maya numbers CVs:
  curves in CV order, surfaces ``iu · n_v + iv``. Periodic curves may list their unique CVs
  only; the repeated CVs take the weights of the CVs they repeat.
- ``normalizeWeights`` (0 none, 1 interactive, 2 post): anything but none divides each
  point's weights by their sum; a point whose weights sum to 0 keeps its input position.
- ``envelope`` blends between the input (0) and the skinned result (1).

``input[k].inputGeometry`` (curve, surface or mesh data) → ``outputGeometry[k]`` of the
same kind; every input uses the same weights. Batched over frames: the influence
matrices may animate (F, 4, 4) and so may the input points.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from autorig.errors import GraphError
from autorig.graph.data import MeshData, NurbsCurveData, NurbsSurfaceData, as_geometry
from autorig.graph.node import Attr, NodeType, register_node


def _points_of(geom):
    """(…, P, 3) points of any geometry, in Maya's point order."""
    if isinstance(geom, NurbsCurveData):
        return geom.cvs
    if isinstance(geom, NurbsSurfaceData):
        return geom.cvs.reshape(*geom.cvs.shape[:-3], -1, 3)
    return geom.vertices


def _with_points(geom, points):
    if isinstance(geom, NurbsCurveData):
        return replace(geom, cvs=points)
    if isinstance(geom, NurbsSurfaceData):
        return replace(geom, cvs=points.reshape(*points.shape[:-2], *geom.cvs.shape[-3:]))
    return MeshData(points, geom.faces, geom.uvs, None)  # normals follow the deformed shape


def _weight_matrix(elements, n_points: int, n_influences: int, geom, plug: str) -> np.ndarray:
    """Dense (P, J) weights from weightList[p] elements."""
    w = np.zeros((n_points, n_influences))
    given = {}
    for p, arr in elements:
        arr = np.asarray(arr, dtype=np.float64)
        if arr.ndim != 1:
            raise GraphError(f"{plug}[{p}]: skin weights cannot animate")
        if arr.size > n_influences and np.any(arr[n_influences:] != 0):
            raise GraphError(f"{plug}[{p}] weighs influence {int(np.nonzero(arr)[0].max())}, but matrix[] has "
                             f"only indices 0..{n_influences - 1}")
        if np.any(arr < 0):
            raise GraphError(f"{plug}[{p}]: skin weights must be >= 0")
        given[p] = arr[:n_influences]
    unique = n_points
    if isinstance(geom, NurbsCurveData) and geom.periodic:
        unique = n_points - geom.degree
    limit = n_points if max(given, default=-1) >= unique else unique
    for p, arr in given.items():
        if p >= limit:
            raise GraphError(f"{plug}[{p}]: the geometry has only {limit} points")
        w[p, :arr.size] = arr
    if limit == unique and unique < n_points:      # periodic: repeated CVs copy their originals
        w[unique:] = w[:n_points - unique]
    return w


@register_node
class SkinCluster(NodeType):
    """skinCluster: linear blend skinning of control points or vertices (see module docstring)."""

    type_name = "skinCluster"
    attributes = (
        Attr("input", "compound", multi=True, children=(Attr("inputGeometry", "geometry"),)),
        Attr("matrix", "matrix", multi=True),
        Attr("bindPreMatrix", "matrix", multi=True),
        Attr("geomMatrix", "matrix"),
        Attr("weightList", "doubleArray", multi=True),
        Attr("normalizeWeights", "enum", default=1, enum=("none", "interactive", "post")),
        Attr("envelope", "double", default=1.0, min=0.0, max=1.0, keyable=True),
        Attr("outputGeometry", "geometry", output=True, multi=True),
    )

    def compute(self, inp):
        name = inp.node
        influences = dict(inp.multi("matrix"))
        n_inf = max(influences, default=-1) + 1
        eye = np.eye(4)
        mats = [np.asarray(influences.get(i, eye), dtype=np.float64) for i in range(n_inf)]
        pres = _bind_pre_matrices(dict(inp.multi("bindPreMatrix")), n_inf, np.asarray(inp["geomMatrix"], float))
        envelope = np.asarray(inp["envelope"], dtype=np.float64)
        normalize = int(np.asarray(inp["normalizeWeights"]).reshape(-1)[0]) != 0
        outputs = {}
        weight_elements = inp.multi("weightList")
        for k, element in inp.multi("input"):
            geom = as_geometry(element["inputGeometry"], f"{name}.input[{k}].inputGeometry")
            if geom is None:
                continue
            if not n_inf:
                outputs[k] = geom
                continue
            points = _points_of(geom)
            w = _weight_matrix(weight_elements, points.shape[-2], n_inf, geom, f"{name}.weightList")
            if normalize:
                total = w.sum(axis=1)
                w = np.where(total[:, None] > 0, w / np.where(total > 0, total, 1.0)[:, None], 0.0)
            if points.ndim == 2 and pres.ndim == 3 and all(m.ndim in (2, 3) for m in mats):
                deformed = _skin_fixed_points(mats, pres, w, points)
            else:
                deformed = _skin_blended_matrices(mats, pres, w, points)
            if envelope.ndim == 0 and envelope == 1.0:
                result = deformed
            else:
                result = points + envelope[..., None, None] * (deformed - points)
            outputs[k] = _with_points(geom, result)
        return {"outputGeometry": outputs}


def _bind_pre_matrices(pre: dict, n_inf: int, geom: np.ndarray) -> np.ndarray:
    """bindPreMatrix[i] · geomMatrix for every influence: (…, J, 4, 4) (identity where unset)."""
    eye = np.eye(4)
    if not n_inf:
        return np.zeros((0, 4, 4))
    pres = np.moveaxis(np.stack(np.broadcast_arrays(*(np.asarray(pre.get(i, eye), float) for i in range(n_inf)))),
                       0, -3)
    if not (geom.ndim == 2 and np.array_equal(geom, np.eye(4))):
        pres = pres @ geom[..., None, :, :]
    return pres


def _skin_fixed_points(mats: list, pres: np.ndarray, w: np.ndarray, points: np.ndarray) -> np.ndarray:
    """LBS of constant points (P, 3) with constant bind matrices ``pres`` (J, 4, 4) under
    influence matrices ``mats`` [(4, 4) or (F, 4, 4)]: (P, 3) or (F, P, 3).

    Each point's bind-space position under influence i, ``q_ip = pres[i] · p``, is constant,
    so ``p' = Σ_i w_pi · M_i · q_ip`` is linear in the entries of M_i: one
    (F, 16) @ (16, P·3) product per animated influence with a constant (16, P·3) matrix
    ``K_i[4r + c, 3p + r] = w_pi · q_ip[c]``; constant influences add a constant.
    A point no influence weighs keeps its position.
    """
    n_pts = len(points)
    q = np.einsum("jab,pb->jpa", pres, np.c_[points, np.ones(n_pts)])        # (J, P, 4)
    rows = np.arange(3)
    constant = np.where((w.sum(axis=1) > 0)[:, None], 0.0, points).reshape(-1)  # (P·3,)
    animated = None
    for i, m in enumerate(mats):
        if not np.any(w[:, i]):
            continue
        k = np.zeros((4, 4, n_pts, 3))                                       # [r, c, p, r']
        k[rows, :, :, rows] = (w[:, i, None] * q[i]).T                       # r = r': (c, P) per row
        k = k.reshape(16, n_pts * 3)
        if m.ndim == 2:
            constant = constant + m.reshape(16) @ k
        elif animated is None:
            animated = m.reshape(len(m), 16) @ k
        else:
            animated += m.reshape(len(m), 16) @ k
    if animated is None:
        return constant.reshape(n_pts, 3)
    animated += constant
    return animated.reshape(len(animated), n_pts, 3)


def _skin_blended_matrices(mats: list, pres: np.ndarray, w: np.ndarray, points: np.ndarray) -> np.ndarray:
    """General LBS (animated points or bind matrices): blend the skinning matrices
    S_i = matrix[i] · bindPreMatrix[i] · geomMatrix per point, then apply each point's blended
    matrix to it: (…, P, 3). A point no influence weighs keeps its position."""
    n_inf = len(mats)
    stacked = np.moveaxis(np.stack(np.broadcast_arrays(*mats)), 0, -3)         # (…, J, 4, 4)
    # Only the top three rows of S_i are needed (the bottom row is 0 0 0 1).
    skin = stacked[..., :3, :] @ pres
    # Blend the matrices per point first: (P, J) @ (…, J, 12) → (…, P, 3, 4), then
    # apply each point's blended matrix to it (cheaper than moving every point by
    # every influence). Points-first layout makes the blend a single (P, J) @ (J, frames·12) product.
    lead = skin.shape[:-3]
    n_pts = w.shape[0]
    top = np.moveaxis(skin.reshape(lead + (n_inf, 12)), -2, 0).reshape(n_inf, -1)
    blended = (w @ top).reshape((n_pts,) + lead + (3, 4))                     # (P, …, 3, 4)
    p_t = np.moveaxis(points, -2, 0)                                           # (P, …, 3)
    pad = len(lead) - (p_t.ndim - 2)
    if pad > 0:
        p_t = p_t.reshape((n_pts,) + (1,) * pad + p_t.shape[1:])
    elif pad < 0:
        blended = blended.reshape((n_pts,) + (1,) * -pad + blended.shape[1:])
    p_t = p_t[..., None, :]                                                    # (P, …, 1, 3)
    deformed_t = (blended[..., 3] + blended[..., 0] * p_t[..., 0] + blended[..., 1] * p_t[..., 1]
                  + blended[..., 2] * p_t[..., 2])                               # (P, …, 3)
    deformed = np.moveaxis(deformed_t, 0, -2)
    return np.where((w.sum(axis=1) > 0)[:, None], deformed, points)
