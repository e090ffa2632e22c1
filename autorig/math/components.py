"""3×3 matrices and quaternions in component form, for the hot paths of the graph's nodes.

A **component matrix** is a 3-tuple of 3-tuples ``c[i][j]``, each entry a contiguous ``(...)``
array (animated) or a Python float (constant); a **component quaternion** ("cquat") is the
4-tuple ``(x, y, z, w)`` in the same form. Chains of conversions (Euler → quaternion → matrix →
Gram–Schmidt → quaternion) then cost no ``(F, 3, 3)`` or ``(F, 4)`` round trips: an operation on
a contiguous ``(F,)`` array is several times cheaper than on the strided ``m[..., i, j]`` view of
a packed array, products with constant matrices skip their zero and one entries, and each step
can drop its input, so fewer fresh pages are touched (on 10,000-frame batches first-touch page
faults cost as much as the arithmetic).

Every function here repeats the steps of its packed counterpart in :mod:`autorig.math`
(named in its docstring), with the same conventions and the same degenerate cases (rows that
would be degenerate go through the packed version); tests compare the two.
"""

from __future__ import annotations

import numpy as np

from .euler import (_GIMBAL_EPS, _euler_entries, _signed, euler_to_matrix, euler_to_quat, matrix_to_euler,
                    rotation_order_axes)
from .matrices import orthonormalize
from .quaternions import quat_normalize, quat_to_matrix
from .vectors import _cos_sin

__all__ = [
    "matrix_components",
    "vector_components",
    "components_dot",
    "components_cross",
    "linear_combination",
    "components_matmul",
    "components_orthonormal_product",
    "components_animated",
    "components_apply",
    "orthonormal_apply",
    "orthonormal_components",
    "components_transpose",
    "components_shape",
    "matrix_from_components",
    "vector_from_components",
    "components_orthonormalize",
    "components_to_quat",
    "quat_to_components",
    "quat_split",
    "quat_pack",
    "signed_product_sum",
    "cquat_multiply",
    "cquat_dot",
    "euler_to_cquat",
    "euler_to_components",
    "components_to_cquat",
    "cquat_to_components",
    "cquat_unit",
    "cquat_slerp",
    "contiguous_components",
    "affine_components",
    "components_to_euler",
    "euler_from_entries",
]

_EPS = 1e-12


def _f(x) -> np.ndarray:
    return np.asarray(x, dtype=np.float64)


def _all(x) -> bool:
    """``np.all(x)`` of a boolean array or scalar (the method call: no dispatch through ``np.all``)."""
    return bool(x.all()) if isinstance(x, (np.ndarray, np.generic)) else bool(x)


def _any(x) -> bool:
    """``np.any(x)`` of a boolean array or scalar (as :func:`_all`)."""
    return bool(x.any()) if isinstance(x, (np.ndarray, np.generic)) else bool(x)


def _last_first(a: np.ndarray, k: int = 1) -> np.ndarray:
    """View of ``a`` with its last ``k`` axes moved to the front, in order (``np.moveaxis`` as one
    ``transpose``, without its argument checks)."""
    n = a.ndim - k
    return a.transpose(tuple(range(n, a.ndim)) + tuple(range(n)))


def matrix_components(m):
    """Components ``c[i][j]`` of the upper 3×3 of ``m (..., ≥3, ≥3)``; a constant gives floats."""
    m = _f(m)
    if m.ndim == 2:
        return tuple(tuple(float(m[i, j]) for j in range(3)) for i in range(3))
    return tuple(tuple(m[..., i, j] for j in range(3)) for i in range(3))


def vector_components(v):
    """Components of vectors ``v (..., 3)``; a constant gives floats."""
    v = _f(v)
    if v.ndim == 1:
        return tuple(float(x) for x in v)
    return v[..., 0], v[..., 1], v[..., 2]


def components_dot(a, b):
    """``a · b`` for vectors given as components ``(x, y, z)`` (arrays or floats)."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def components_cross(a, b):
    """``a × b`` for vectors given as components ``(x, y, z)``; returns components."""
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def linear_combination(coeffs, terms):
    """``Σ cₖ·xₖ`` skipping exact zero factors and multiplications by one (constant matrices and
    vectors are often sparse).

    Accumulates in place into a fresh array (one temporary at a time: fewer fresh pages).
    """
    out = None
    owned = False
    for c, x in zip(coeffs, terms):
        if (isinstance(c, float) and c == 0.0) or (isinstance(x, float) and x == 0.0):
            continue
        if isinstance(c, float) and c == 1.0:
            term = x
        elif isinstance(x, float) and x == 1.0:
            term = c
        else:
            term = None
        if term is None:
            term = c * x
            fresh = True
        else:
            fresh = False
        if out is None:
            out, owned = term, fresh
        elif owned and isinstance(out, np.ndarray) and np.shape(term) in ((), out.shape):
            out += term
        else:
            out, owned = out + term, True
    return 0.0 if out is None else out


def components_matmul(a, b, cols: int = 3):
    """Product ``a @ b`` of two component matrices; either may also be an array ``(..., ≥3, ≥3)``
    (its upper 3×3). Array factors of a product of two animated ones are first copied to
    contiguous components; with a constant factor, its zero and one entries are skipped."""
    if components_animated(a) and components_animated(b):
        # 27 products on contiguous components (a batched (F, 3, 3) matmul costs more than that)
        a = contiguous_components(a) if isinstance(a, np.ndarray) else a
        b = contiguous_components(b) if isinstance(b, np.ndarray) else b
    else:
        a = matrix_components(a) if isinstance(a, np.ndarray) else a
        b = matrix_components(b) if isinstance(b, np.ndarray) else b
    return tuple(tuple(linear_combination((a[i][0], a[i][1], a[i][2]), (b[0][j], b[1][j], b[2][j])) if j < cols else None
                       for j in range(3))
                 for i in range(3))


def components_orthonormal_product(a, b):
    """``components_orthonormalize(components_matmul(a, b))``: only the two columns Gram–Schmidt reads are multiplied (the whole
    product only when some frame is degenerate)."""
    return components_orthonormalize(components_matmul(a, b, cols=2), full=lambda: components_matmul(a, b))


def components_animated(c) -> bool:
    """True for an animated matrix: an array with a frame axis, or components that are all arrays."""
    if isinstance(c, np.ndarray):
        return c.ndim > 2
    return all(isinstance(x, np.ndarray) and x.ndim for row in c for x in row)


def components_apply(a, v):
    """``a @ v`` for a component matrix and component vector."""
    return tuple(linear_combination((a[i][0], a[i][1], a[i][2]), v) for i in range(3))


def orthonormal_apply(m, v):
    """Components of ``orthonormalize(m) @ v`` for matrices ``m (..., ≥3, ≥3)`` and a component
    vector ``v`` (as :func:`autorig.math.orthonormalize`: X kept, Y made ⟂ X, Z = X × Y; degenerate
    matrices take that function). A constant ``v`` skips its zero and one entries."""
    return components_apply(orthonormal_components(m), v)


def orthonormal_components(m):
    """Component matrix of ``orthonormalize(m)`` for packed matrices ``m (..., ≥3, ≥3)`` (a constant
    gives floats): :func:`components_orthonormalize` on contiguous copies of the X and Y columns,
    the only ones Gram–Schmidt reads (Z only for the degenerate fallback): one pass over the
    strided array instead of two reads of each entry."""
    m = _f(m)
    if m.ndim == 2:
        return components_orthonormalize(matrix_components(m))
    t = _last_first(m[..., :3, :2], 2).copy()
    xy = ((t[0, 0], t[0, 1], None), (t[1, 0], t[1, 1], None), (t[2, 0], t[2, 1], None))
    return components_orthonormalize(xy, full=lambda: matrix_components(m))


def components_transpose(a):
    return tuple(tuple(a[j][i] for j in range(3)) for i in range(3))


def components_shape(*comps) -> tuple:
    shapes = set()
    for c in comps:
        for x in c:
            if isinstance(x, tuple):
                shapes.update(y.shape if isinstance(y, np.ndarray) else np.shape(y) for y in x)
            else:
                shapes.add(x.shape if isinstance(x, np.ndarray) else np.shape(x))
    if len(shapes) == 1:   # (the usual case: every entry animated alike, or every entry constant)
        return shapes.pop()
    return np.broadcast_shapes(*shapes) if shapes else ()


def matrix_from_components(c, lead=None) -> np.ndarray:
    """Component matrix → ``(*lead, 3, 3)`` array."""
    lead = components_shape(c) if lead is None else lead
    out = np.empty(lead + (3, 3))
    for i in range(3):
        for j in range(3):
            out[..., i, j] = c[i][j]
    return out


def vector_from_components(v, lead=None) -> np.ndarray:
    lead = components_shape(v) if lead is None else lead
    out = np.empty(lead + (3,))
    out[..., 0], out[..., 1], out[..., 2] = v
    return out


def components_orthonormalize(c, full=None):
    """Rotation factor of a component matrix (as :func:`autorig.math.orthonormalize`: X kept,
    Y made ⟂ X, Z = X × Y); rows with a vanishing X, or Y along X, go through the math version.

    Only columns X and Y are read, except in that fallback, which reads ``full()`` (the whole
    matrix) when given: ``c`` may then hold None for its Z column."""
    x0, x1, x2 = c[0][0], c[1][0], c[2][0]
    y0, y1, y2 = c[0][1], c[1][1], c[2][1]
    sx = x0 * x0
    sx += x1 * x1
    sx += x2 * x2
    sx = np.sqrt(sx)
    if _any(sx <= _EPS):
        return matrix_components(orthonormalize(matrix_from_components(c if full is None else full())))
    inv = 1.0 / sx
    del sx
    r00, r10, r20 = x0 * inv, x1 * inv, x2 * inv
    del inv
    a01 = r00 * y0
    a01 += r10 * y1
    a01 += r20 * y2
    u0, u1, u2 = y0 - a01 * r00, y1 - a01 * r10, y2 - a01 * r20
    del a01
    sy = u0 * u0
    sy += u1 * u1
    sy += u2 * u2
    sy = np.sqrt(sy)
    if _any(sy <= _EPS):
        return matrix_components(orthonormalize(matrix_from_components(c if full is None else full())))
    inv = 1.0 / sy
    del sy
    u0 *= inv
    u1 *= inv
    u2 *= inv
    del inv
    z0 = r10 * u2
    z0 -= r20 * u1
    z1 = r20 * u0
    z1 -= r00 * u2
    z2 = r00 * u1
    z2 -= r10 * u0
    return (r00, u0, z0), (r10, u1, z1), (r20, u2, z2)


def components_to_quat(c) -> np.ndarray:
    """Quaternion ``(..., 4)`` of an orthonormal component matrix (see :func:`components_to_cquat`)."""
    return quat_pack(components_to_cquat(c))


def quat_to_components(q):
    """Component rotation matrix of quaternions ``q (..., 4)`` (see :func:`cquat_to_components`)."""
    return cquat_to_components(quat_split(q))


# =========================================================================== quaternions on components
#
# As the 3×3 tails above: a quaternion held as its four components ``(x, y, z, w)``, each a
# contiguous ``(...)`` array or (a constant) a float. Products, blends and the conversions
# to and from component matrices then run on contiguous arrays (several times cheaper per
# operation than the strided ``q[..., i]`` views of a ``(..., 4)`` array; reductions over a
# length-4 axis are slower still) and nothing is packed or split between the steps.

def quat_split(q):
    """Components ``(x, y, z, w)`` of quaternions ``q (..., 4)`` (contiguous copies); a constant gives floats."""
    q = _f(q)
    if q.ndim == 1:
        return tuple(float(x) for x in q)
    t = _last_first(q).copy()                             # one pass: four contiguous rows
    return t[0], t[1], t[2], t[3]


def quat_pack(c, lead=None) -> np.ndarray:
    """Quaternion components → ``(*lead, 4)`` array."""
    lead = components_shape(c) if lead is None else lead
    out = np.empty(lead + (4,))
    out[..., 0], out[..., 1], out[..., 2], out[..., 3] = c
    return out


def signed_product_sum(*terms):
    """``t₀ ± t₁ ± …`` of ``(sign, a, b)`` products ``a·b``, accumulated in place (one temporary)."""
    out = None
    for sign, a, b in terms:
        p = a * b
        if out is None:
            out = p if sign > 0 else -p
        elif isinstance(out, np.ndarray) and np.shape(p) in ((), out.shape):
            if sign > 0:
                out += p
            else:
                out -= p
        else:
            out = out + p if sign > 0 else out - p
    return out


def cquat_multiply(a, b):
    """Hamilton product ``a ⊗ b`` of component quaternions (as :func:`autorig.math.quat_multiply`)."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (signed_product_sum((1, aw, bx), (1, ax, bw), (1, ay, bz), (-1, az, by)),
            signed_product_sum((1, aw, by), (-1, ax, bz), (1, ay, bw), (1, az, bx)),
            signed_product_sum((1, aw, bz), (1, ax, by), (-1, ay, bx), (1, az, bw)),
            signed_product_sum((1, aw, bw), (-1, ax, bx), (-1, ay, by), (-1, az, bz)))


def cquat_dot(a, b):
    """4D dot product of component quaternions → ``(...)``."""
    return signed_product_sum((1, a[0], b[0]), (1, a[1], b[1]), (1, a[2], b[2]), (1, a[3], b[3]))


def euler_to_cquat(angles, order):
    """Component quaternion of Euler ``angles (..., 3)`` (radians) in ``order`` (as
    :func:`autorig.math.euler_to_quat`, whose closed form this repeats for one rotation order
    and animated angles, without packing; otherwise it is called and split)."""

    angles = _f(angles)
    if angles.ndim == 1 or not isinstance(order, (int, np.integer, str)):
        return quat_split(euler_to_quat(angles, order))
    i, j, k, s = rotation_order_axes(order)
    # (3, ...) contiguous rows (a plain product of the moved axes would keep the (..., 3) layout:
    # every row strided)
    c, sn = _cos_sin(np.multiply(_last_first(angles), 0.5, order="C"))
    ca, cb, cc = c[i], c[j], c[k]
    sa, sb, sc = sn[i], sn[j], sn[k]
    ca_cb, sa_sb, sa_cb, ca_sb = ca * cb, sa * sb, sa * cb, ca * sb
    q = [None] * 4
    q[i] = signed_product_sum((1, cc, sa_cb), (-s, sc, ca_sb))
    q[j] = signed_product_sum((1, cc, ca_sb), (s, sc, sa_cb))
    q[k] = signed_product_sum((1, sc, ca_cb), (-s, cc, sa_sb))
    q[3] = signed_product_sum((1, cc, ca_cb), (s, sc, sa_sb))
    return tuple(q)


def euler_to_components(angles, order):
    """Component rotation matrix of Euler ``angles (..., 3)`` (radians): the closed form of
    :func:`autorig.math.euler_to_matrix` for one rotation order and animated angles, unpacked;
    otherwise it is called and split."""

    angles = _f(angles)
    if angles.ndim == 1 or not isinstance(order, (int, np.integer, str)):
        return matrix_components(euler_to_matrix(angles, order))
    i, j, k, s = rotation_order_axes(order)
    c, sn = _cos_sin(np.multiply(_last_first(angles), s, order="C"))   # (3, ...) contiguous rows
    e = _euler_entries(c[i], sn[i], c[j], sn[j], c[k], sn[k])
    out = [[None] * 3 for _ in range(3)]
    p = (i, j, k)
    for r in range(3):
        for col in range(3):
            out[p[r]][p[col]] = e[3 * r + col]
    return tuple(tuple(row) for row in out)


def components_to_cquat(c):
    """Component quaternion of an orthonormal component matrix (Shepperd, as
    :func:`autorig.math.quat_from_matrix`: of the four ways to recover it, the one with the
    largest divisor; that component positive; normalized)."""
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = c
    # 4w², 4x², 4y², 4z² (up to a common factor): the largest picks the branch
    tw = 1.0 + m00 + m11 + m22
    tx = 1.0 + m00 - m11 - m22
    ty = 1.0 - m00 + m11 - m22
    tz = 1.0 - m00 - m11 + m22
    bw = (tw >= tx) & (tw >= ty) & (tw >= tz)
    d21, d02, d10 = m21 - m12, m02 - m20, m10 - m01
    if _all(bw):  # one branch for the whole batch (all rotations within 90°…180° of identity)
        q = (d21, d02, d10, tw)
    else:
        s01, s02, s12 = m01 + m10, m02 + m20, m12 + m21
        bx = ~bw & (tx >= ty) & (tx >= tz)
        by = ~bw & ~bx & (ty >= tz)
        bz = ~(bw | bx | by)
        # one-hot 0/1 masks: each component is one exact product-sum (cheaper than nested where)
        fw, fx, fy, fz = (b.astype(np.float64) for b in (bw, bx, by, bz))
        q = (signed_product_sum((1, fw, d21), (1, fx, tx), (1, fy, s01), (1, fz, s02)),
             signed_product_sum((1, fw, d02), (1, fx, s01), (1, fy, ty), (1, fz, s12)),
             signed_product_sum((1, fw, d10), (1, fx, s02), (1, fy, s12), (1, fz, tz)),
             signed_product_sum((1, fw, tw), (1, fx, d21), (1, fy, d02), (1, fz, d10)))
    inv = 1.0 / np.sqrt(cquat_dot(q, q))
    return tuple(x * inv for x in q)


def cquat_to_components(q):
    """Component rotation matrix of component quaternions ``q`` (as :func:`autorig.math.quat_to_matrix`:
    ``s = 2 / |q|²``, so they need not be unit; a (near) zero quaternion gives the identity)."""
    x, y, z, w = q
    if not any(isinstance(v, np.ndarray) and v.ndim for v in q):
        return matrix_components(quat_to_matrix(np.array([x, y, z, w], dtype=np.float64)))
    n2 = cquat_dot(q, q)
    ok = n2 > _EPS * _EPS
    if _all(ok):
        s = np.divide(2.0, n2, out=n2) if isinstance(n2, np.ndarray) else 2.0 / n2
    else:
        s = np.where(ok, 2.0 / np.where(ok, n2, 1.0), 0.0)
    xs, ys, zs = x * s, y * s, z * s
    del s, n2
    xx, yy, zz = x * xs, y * ys, z * zs
    m00 = 1.0 - (yy + zz)
    m11 = 1.0 - (xx + zz)
    m22 = 1.0 - (xx + yy)
    del xx, yy, zz
    xy, xz, yz = x * ys, x * zs, y * zs
    wx, wy, wz = w * xs, w * ys, w * zs
    del xs, ys, zs
    return (m00, xy - wz, xz + wy), (xy + wz, m11, yz - wx), (xz - wy, yz + wx, m22)


def cquat_unit(q, lead):
    """Components of unit ``q`` broadcast to ``lead``, contiguous (as :func:`autorig.math.quat_slerp`
    normalizes its inputs: a (near) zero quaternion becomes the identity)."""
    c = [np.broadcast_to(x, lead).copy() if np.shape(x) != lead else x for x in q]
    n = np.sqrt(cquat_dot(c, c))
    if np.size(n) and float(np.min(n)) > _EPS:
        inv = 1.0 / n
        return [x * inv for x in c]
    unit = np.broadcast_to(quat_normalize(quat_pack(c, lead)), lead + (4,))
    return [unit[..., i].copy() for i in range(4)]


def cquat_slerp(a, b, t, path: str = "shortest", unit: bool = False):
    """:func:`autorig.math.quat_slerp` of component quaternions (the same steps, without packing).

    ``unit=True`` says ``a`` and ``b`` are unit already (as the nodes' quaternions are, from
    :func:`components_to_cquat` and products of those), so they are not normalized again."""

    lead = np.broadcast_shapes(components_shape(a, b), np.shape(t))
    if unit:
        qa = [x if np.shape(x) == lead else np.broadcast_to(x, lead) for x in a]
        qb = [x if np.shape(x) == lead else np.broadcast_to(x, lead) for x in b]
    else:
        qa = cquat_unit(a, lead)
        qb = cquat_unit(b, lead)
    d = cquat_dot(qa, qb)
    # short arc: b in a's hemisphere; long arc: b in the opposite one (b = a flips too: a full turn)
    flip = (d < 0.0) if path == "shortest" else (d >= 0.0)
    if _any(flip):
        sign = 1.0 - 2.0 * flip
        qb = [x * sign for x in qb]
        d = d * sign
    u = [qb[c] - d * qa[c] for c in range(4)]
    u_len = np.sqrt(cquat_dot(u, u))
    theta = np.arctan2(u_len, d)
    ok = u_len > 1e-12
    if _all(ok):
        inv = 1.0 / u_len
        u = [x * inv for x in u]
    else:  # b = ±a: the circle is not unique, a fixed quaternion ⟂ a
        inv = 1.0 / np.where(ok, u_len, 1.0)
        perp = (-qa[1], qa[0], -qa[3], qa[2])
        u = [np.where(ok, u[c] * inv, perp[c]) for c in range(4)]
    cos_t, sin_t = _cos_sin(theta * t)
    out = [signed_product_sum((1, cos_t, qa[c]), (1, sin_t, u[c])) for c in range(4)]
    r = 1.0 / np.sqrt(cquat_dot(out, out))
    return tuple(x * r for x in out)


def contiguous_components(m, columns: int = 3):
    """Components ``c[i][j]`` (j < ``columns``) of the top three rows of animated ``m (..., ≥3, ≥columns)``
    as contiguous copies made in one pass (worth it when each entry is read several times, as in a
    product; the strided array is read once). With the default 3 columns, a component matrix."""
    t = _last_first(_f(m)[..., :3, :columns], 2).copy()                # (3, columns, ...)
    return tuple(tuple(t[i, j] for j in range(columns)) for i in range(3))


def affine_components(m):
    """``(linear, translation)`` of animated affine ``m (..., 4, 4)``: the component matrix of its upper
    3×3 and the components of its translation column, from one :func:`contiguous_components` copy
    of its top three rows."""
    rows = contiguous_components(m, columns=4)
    return tuple(row[:3] for row in rows), tuple(row[3] for row in rows)


def euler_from_entries(entry, rotate_order, lead: tuple, out=None) -> np.ndarray:
    """Euler angles ``(*lead, 3)`` (radians) of the rotation whose entry ``(r, c)`` is ``entry(r, c)``:
    :func:`autorig.math.matrix_to_euler` on the seven entries it needs (a caller that builds entries
    from per-frame scalars never forms the other two).

    θk from column i, then θi, θj from ``R_k(θk)ᵀ @ R``; θk = 0 at gimbal lock (``|cos θj|`` below
    the math module's threshold). cos and sin of θk enter as the entries themselves (their common
    positive factor cancels in atan2: no division, no trigonometric round trip). A rotation order
    that varies per element takes the math function on the assembled matrix. ``out (*lead, 3)``:
    where to write the angles.
    """
    if np.ndim(rotate_order) or not isinstance(rotate_order, (int, np.integer, str)):
        m = np.empty(lead + (3, 3))
        for r in range(3):
            for c in range(3):
                m[..., r, c] = entry(r, c)
        angles = matrix_to_euler(m, rotate_order)
        if out is None:
            return angles
        out[...] = angles
        return out
    i, j, k, s = rotation_order_axes(rotate_order)
    r_ii, r_ji, r_ki = entry(i, i), entry(j, i), entry(k, i)
    r_ij, r_jj, r_ik, r_jk = entry(i, j), entry(j, j), entry(i, k), entry(j, k)
    cos_j = np.sqrt(r_ii * r_ii + r_ji * r_ji)
    # with c = r_ii/cos θj, sn = s·r_ji/cos θj: R'[j,k] = (r_ii r_jk − r_ji r_ik)/cos θj,
    # R'[j,j] = (r_ii r_jj − r_ji r_ij)/cos θj, R'[i,i] = cos θj (atan2 ignores the common factor)
    if out is None:
        out = np.empty(lead + (3,))
    # the parity sign s = ±1 only flips signs, exactly (_signed: no product for s = +1, none for -s
    # when s = -1); a contiguous result copied into ``out`` beats a strided ``out=``
    out[..., i] = np.arctan2(_signed(s, r_ji * r_ik - r_ii * r_jk), r_ii * r_jj - r_ji * r_ij)
    out[..., j] = np.arctan2(_signed(-s, r_ki), cos_j)
    out[..., k] = np.arctan2(_signed(s, r_ji), r_ii)
    gimbal = cos_j < _GIMBAL_EPS
    if _any(gimbal):                                            # θk = 0: R' = R
        out[..., i] = np.where(gimbal, np.arctan2(-s * r_jk, r_jj), out[..., i])
        out[..., j] = np.where(gimbal, np.arctan2(-s * r_ki, r_ii), out[..., j])
        out[..., k] = np.where(gimbal, 0.0, out[..., k])
    out += 0.0  # turns -0.0 into 0.0 (stable output bytes)
    return out


def components_to_euler(c, rotate_order) -> np.ndarray:
    """Euler angles ``(..., 3)`` (radians) of a rotation given as a component matrix
    (:func:`euler_from_entries`; a constant goes through :func:`autorig.math.matrix_to_euler`)."""
    lead = components_shape(c)
    if not lead:
        return matrix_to_euler(matrix_from_components(c, lead), rotate_order)
    return euler_from_entries(lambda r, col: c[r][col], rotate_order, lead)

