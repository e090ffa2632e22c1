"""Closest points on triangles: the one point–triangle kernel of the project.

A triangle is measured in its own orthonormal frame (:func:`triangle_table`): there it is a
flat 2D triangle A = (0, 0), B = (|AB|, 0), C above the x axis, and a query point is its
in-plane coordinates (x, y) plus a height z. The squared distance is z² plus the in-plane
distance to the flat triangle: 0 inside it, else the nearest of its three edge segments.
Every term is a difference of frame coordinates, so a point on the surface measures ~1e-16
(not the √ε of ``|ap|² − projection²``), and there are no branches: the kernels are component
arithmetic on flat arrays.

Degenerate triangles (two or three coincident corners, collinear corners) get a frame too
(:func:`autorig.math.matrices.frame_from_axes`'s fallbacks) and measure as their edges, or as
their point; never NaN.

2D triangles (UV space) are the plane z = 0: corners ``(T, 2)`` are lifted to z = 0 and query
points may be given by two components (x, y) only.

Layout: a triangle table is ``(19, T) float64``, one column per triangle, rows
:data:`TRIANGLE_TABLE_ROWS`. Query points go to the kernels as components ``(3, n)`` (or
``(2, n)`` in the plane): a ``(3, n)`` array or a sequence of three ``(n,)`` arrays, each best
contiguous (the arithmetic runs on them element-wise).
"""

from __future__ import annotations

import numpy as np

from .matrices import frame_from_axes

__all__ = [
    "TRIANGLE_TABLE_ROWS",
    "triangle_table",
    "triangle_distance2",
    "triangle_barycentric",
    "nearest_triangle",
    "closest_point_on_triangles",
]

# The triangle's frame (edge AB direction, in-plane perpendicular toward C, normal: rows e, p,
# n), the frame coordinates of corner A (o), and the flat triangle: the length of AB, and unit
# direction and length of the edges AC and BC.
TRIANGLE_TABLE_ROWS = ("ex", "ey", "ez", "px", "py", "pz", "nx", "ny", "nz", "ox", "oy", "oz",
                       "ab", "acx", "acy", "ac", "bcx", "bcy", "bc")

_BLOCK_PAIRS = 200_000          # point–triangle pairs measured at once by nearest_triangle (~30 MB)


def _corners3(x) -> np.ndarray:
    """Corners ``(T, 2)`` or ``(T, 3)`` as ``(T, 3) float64`` (2D lifted to z = 0)."""
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] not in (2, 3):
        raise ValueError(f"triangle corners must have shape (T, 2) or (T, 3), got {x.shape}")
    if x.shape[1] == 2:
        x = np.concatenate([x, np.zeros((len(x), 1))], axis=1)
    return x


def triangle_table(a, b, c) -> np.ndarray:
    """The per-triangle table ``(19, T) float64`` (rows :data:`TRIANGLE_TABLE_ROWS`) of the
    triangles with corners ``a, b, c``, each ``(T, 3)`` (or ``(T, 2)``: the plane z = 0).

    Degenerate triangles get an orthonormal frame too, with C on the x axis or at the origin,
    so they measure as their edges (never NaN).
    """
    a, b, c = _corners3(a), _corners3(b), _corners3(c)
    dot = lambda u, v: u[0] * v[0] + u[1] * v[1] + u[2] * v[2]       # noqa: E731
    e0, e1 = b - a, c - a
    frame = frame_from_axes(e0, e1)                                    # columns: AB, ⟂ toward C, normal
    table = np.empty((len(TRIANGLE_TABLE_ROWS), len(a)))
    for j in range(3):
        table[3 * j:3 * j + 3] = frame[:, :, j].T
    ex, ep, en = table[0:3], table[3:6], table[6:9]
    e0, e1, a = e0.T, e1.T, a.T                                        # components (3, T)
    cy = dot(ep, e1)
    below = cy < 0.0
    if below.any():                                                    # C above AB, also for slivers
        ep[:, below] *= -1.0
        en[:, below] *= -1.0
        cy = np.abs(cy)
    ab, cx = dot(ex, e0), dot(ex, e1)
    table[9], table[10], table[11] = dot(ex, a), dot(ep, a), dot(en, a)
    table[12], table[15], table[18] = ab, np.hypot(cx, cy), np.hypot(cx - ab, cy)
    for row, (dx, length) in ((13, (cx, table[15])), (16, (cx - ab, table[18]))):
        # Unit direction of edge AC / BC; a zero-length edge takes the x axis (any unit works).
        zero = length <= 0.0
        inv = 1.0 / np.where(zero, 1.0, length) if zero.any() else 1.0 / length
        table[row], table[row + 1] = np.where(zero, 1.0, dx * inv), cy * inv
    return table


def _frame_coordinates(t: np.ndarray, q, height: bool = True):
    """(x, y[, z]) of points ``q`` (components (3, n) or (2, n): z = 0) in the frames of the
    table columns ``t`` (19, n)."""
    if len(q) == 2:
        qx, qy = q
        x = t[0] * qx + t[1] * qy - t[9]
        y = t[3] * qx + t[4] * qy - t[10]
        return (x, y, t[6] * qx + t[7] * qy - t[11]) if height else (x, y)
    qx, qy, qz = q
    x = t[0] * qx + t[1] * qy + t[2] * qz - t[9]
    y = t[3] * qx + t[4] * qy + t[5] * qz - t[10]
    return (x, y, t[6] * qx + t[7] * qy + t[8] * qz - t[11]) if height else (x, y)


def triangle_distance2(table: np.ndarray, tri, q) -> np.ndarray:
    """Squared distance ``(n,) float64`` from points ``q`` (components (3, n) or (2, n)) to the
    triangles ``tri`` ``(n,)`` int (columns of ``table``; None: the table's own columns, one
    per point): one independent point–triangle pair per entry.

    Inside the flat triangle (strictly on the inner side of all three edges) the distance is
    the height alone; elsewhere, the height and the nearest of the three edge segments.
    """
    t = table if tri is None else np.take(table, tri, axis=1)         # (19, n), rows contiguous
    x, y, z = _frame_coordinates(t, q)
    gap = _beyond(x, t[12])                                            # edge AB: the x axis, C above
    best = gap * gap
    best += y * y
    outside = -y                                                       # how far beyond each edge
    # Edge AC from A: B lies on its right, so outward is its left.
    along, h = t[13] * x + t[14] * y, t[13] * y - t[14] * x
    _edge_distance2(best, _beyond(along, t[15], out=along), h)
    np.maximum(outside, h, out=outside)
    # Edge BC from B: A lies on its left, so outward is its right.
    x -= t[12]
    along, h = t[16] * x + t[17] * y, t[17] * x - t[16] * y
    _edge_distance2(best, _beyond(along, t[18], out=along), h)
    np.maximum(outside, h, out=outside)
    best *= outside >= 0.0                                             # inside: the height alone
    z *= z
    best += z
    return best


def _beyond(s: np.ndarray, length, out=None) -> np.ndarray:
    """``s − clip(s, 0, length)``: how far ``s`` lies beyond the segment [0, length] (≤ 0 before it)."""
    c = np.maximum(s, 0.0)
    np.minimum(c, length, out=c)
    return np.subtract(s, c, out=c if out is None else out)


def _edge_distance2(best: np.ndarray, gap: np.ndarray, h: np.ndarray) -> None:
    """``best = min(best, gap² + h²)`` in place (``gap`` is overwritten)."""
    gap *= gap
    gap += h * h
    np.minimum(best, gap, out=best)


def triangle_barycentric(table: np.ndarray, tri, q) -> np.ndarray:
    """Barycentric coordinates ``(3, n)`` (weights of A, B, C; ≥ 0, summing to 1) of the
    closest point on triangles ``tri`` ``(n,)`` int (columns of ``table``; None: one column
    per point) to points ``q`` (components (3, n) or (2, n)), the measure of
    :func:`triangle_distance2`: inside the triangle the foot of the perpendicular, else the
    nearest point of the nearest edge (the first of equals: AB, AC, BC).
    """
    t = table if tri is None else np.take(table, tri, axis=1)
    x, y = _frame_coordinates(t, q, height=False)
    ab, acx, acy, ac, bcx, bcy, bc = t[12:19]
    xb = x - ab
    h_ac, h_bc = acx * y - acy * x, bcy * xb - bcx * y                # outward distances
    inside = np.maximum(np.maximum(-y, h_ac), h_bc) < 0.0              # strictly: there ab, acy > 0
    bary = np.empty((3, len(x)))
    # The foot of the perpendicular (kept where it is inside: usually most points)
    w = _fraction(y, acy * ac)                                         # C = (acx, acy)·ac
    bary[1] = _fraction(x - w * acx * ac, ab)
    bary[2] = w
    if not inside.all():
        edge = np.flatnonzero(~inside)
        bary[1:, edge] = _edge_barycentric(x[edge], y[edge], xb[edge], h_ac[edge], h_bc[edge], t[12:19, edge])
    bary[0] = 1.0 - bary[1] - bary[2]
    return bary


def _edge_barycentric(x, y, xb, h_ac, h_bc, flat) -> np.ndarray:
    """Weights of B and C ``(2, n)`` of the nearest point of the nearest edge (the first of equals:
    AB, AC, BC) for frame coordinates ``x, y`` (``xb = x − |AB|``, outward distances ``h_ac, h_bc``)
    and the flat triangles ``flat`` (rows 12 … 18 of the table)."""
    ab, acx, acy, ac, bcx, bcy, bc = flat
    along_ac, along_bc = acx * x + acy * y, bcx * xb + bcy * y
    s_ab, s_ac, s_bc = np.clip(x, 0.0, ab), np.clip(along_ac, 0.0, ac), np.clip(along_bc, 0.0, bc)
    d_ab = (x - s_ab) ** 2 + y * y
    d_ac = (along_ac - s_ac) ** 2 + h_ac * h_ac
    d_bc = (along_bc - s_bc) ** 2 + h_bc * h_bc
    t_ab, t_ac, t_bc = _fraction(s_ab, ab), _fraction(s_ac, ac), _fraction(s_bc, bc)
    on_ac = d_ac < d_ab
    on_bc = d_bc < np.minimum(d_ab, d_ac)
    return np.array([np.where(on_bc, 1.0 - t_bc, np.where(on_ac, 0.0, t_ab)),
                     np.where(on_bc, t_bc, np.where(on_ac, t_ac, 0.0))])


def _fraction(s: np.ndarray, n: np.ndarray) -> np.ndarray:
    """s / n, 0 where n is 0 (a zero-length edge or a flat triangle)."""
    positive = n > 0
    return s / n if positive.all() else np.divide(s, n, out=np.zeros_like(s), where=positive)


def nearest_triangle(table: np.ndarray, points, candidates=None):
    """The closest triangle to each of ``points`` ``(n, 3)`` (or ``(n, 2)``: the plane z = 0)
    among its ``candidates`` ``(n, k)`` int (columns of ``table``; None: all of them).

    Returns ``(tri (n,) int64, d2 (n,) float64)``: the first of the equally close candidates
    (the lowest column when ``candidates`` is None or sorted) and its squared distance.
    Measured in blocks of at most ~200,000 pairs (memory stays bounded for any n × k).
    """
    p = np.asarray(points, dtype=np.float64)
    n = len(p)
    everything = candidates is None
    k = table.shape[1] if everything else candidates.shape[1]
    tri, d2 = np.zeros(n, dtype=np.int64), np.zeros(n)
    if not n or not k:
        return tri, d2
    step = max(1, _BLOCK_PAIRS // k)
    for start in range(0, n, step):
        rows = slice(start, start + step)
        block = p[rows]
        m = len(block)
        cand = np.broadcast_to(np.arange(k), (m, k)) if everything else candidates[rows]
        d = triangle_distance2(table, cand.ravel(), [np.repeat(block[:, i], k) for i in range(p.shape[1])])
        d = d.reshape(m, k)
        best = np.argmin(d, axis=1)
        at = np.arange(m)
        tri[rows], d2[rows] = cand[at, best], d[at, best]
    return tri, d2


def closest_point_on_triangles(points, a, b, c):
    """Closest point on triangles ``(a, b, c)`` to ``points``, one triangle per point.

    ``points, a, b, c`` are ``(..., 3)`` (or all ``(..., 2)``: the plane) and broadcast
    together. Returns ``(closest (..., d), barycentric (..., 3))`` with
    ``closest = Σ barycentric·(a, b, c)``. Degenerate triangles measure as their edges or
    their point (finite, never NaN).
    """
    p, a, b, c = np.broadcast_arrays(*(np.asarray(x, dtype=np.float64) for x in (points, a, b, c)))
    lead, d = p.shape[:-1], p.shape[-1]
    a, b, c = (x.reshape(-1, d) for x in (a, b, c))
    table = triangle_table(a, b, c)
    q = np.ascontiguousarray(p.reshape(-1, d).T)
    bary = triangle_barycentric(table, None, q)                        # (3, n)
    closest = bary[0, :, None] * a + bary[1, :, None] * b + bary[2, :, None] * c
    return closest.reshape(*lead, d), bary.T.reshape(*lead, 3)
