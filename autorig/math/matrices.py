"""4×4 transform matrices ``(..., 4, 4) float64`` for column vectors (conventions: :mod:`autorig.math`).

Translation lives in ``M[..., :3, 3]``; the bottom row is (0, 0, 0, 1).
The upper 3×3 factors as ``rotation @ shear @ scale`` (Maya's order, column form),
with shear ``[[1, xy, xz], [0, 1, yz], [0, 0, 1]]``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .quaternions import quat_from_matrix, quat_to_matrix
from .vectors import cross, dot, least_parallel_axis, norm, normalize

__all__ = [
    "identity",
    "translation_matrix",
    "scale_matrix",
    "shear_matrix",
    "shear_matrix3",
    "rotation_matrix3_to4",
    "compose_trs",
    "decompose_trs",
    "Decomposed",
    "decompose",
    "compose",
    "rigid_inverse",
    "scaled_rigid_inverse",
    "is_rigid",
    "affine_inverse",
    "inverse3",
    "matrix_product",
    "transform_points",
    "transform_vectors",
    "look_at_frame",
    "frame_from_axes",
    "orthonormalize",
]

_EPS = 1e-12


def _f(x) -> np.ndarray:
    return np.asarray(x, dtype=np.float64)


def _all_above(x, eps: float) -> bool:
    """Whether every element of ``x`` exceeds ``eps`` (one reduction: the cheap guard before a rare fix-up)."""
    return x.size == 0 or float(x.min()) > eps


def identity(shape=()) -> np.ndarray:
    """Identity matrices ``(*shape, 4, 4)``."""
    shape = (shape,) if np.isscalar(shape) else tuple(shape)
    return np.broadcast_to(np.eye(4), shape + (4, 4)).copy()


def _embed3(m3) -> np.ndarray:
    """Put ``(..., 3, 3)`` into the upper-left of identity 4×4 matrices."""
    m3 = _f(m3)
    out = identity(m3.shape[:-2])
    out[..., :3, :3] = m3
    return out


def translation_matrix(t) -> np.ndarray:
    """Translation by ``t (..., 3)`` → ``(..., 4, 4)``."""
    t = _f(t)
    out = identity(t.shape[:-1])
    out[..., :3, 3] = t
    return out


def scale_matrix(s) -> np.ndarray:
    """Scale by ``s (..., 3)`` along X, Y, Z → ``(..., 4, 4)``."""
    s = _f(s)
    out = identity(s.shape[:-1])
    out[..., 0, 0] = s[..., 0]
    out[..., 1, 1] = s[..., 1]
    out[..., 2, 2] = s[..., 2]
    return out


def shear_matrix3(sh) -> np.ndarray:
    """Maya shear ``sh (..., 3) = (xy, xz, yz)`` as ``[[1, xy, xz], [0, 1, yz], [0, 0, 1]]`` → ``(..., 3, 3)``."""
    sh = _f(sh)
    out = np.broadcast_to(np.eye(3), sh.shape[:-1] + (3, 3)).copy()
    out[..., 0, 1] = sh[..., 0]
    out[..., 0, 2] = sh[..., 1]
    out[..., 1, 2] = sh[..., 2]
    return out


def shear_matrix(sh) -> np.ndarray:
    """Maya shear ``sh (..., 3) = (xy, xz, yz)`` as a ``(..., 4, 4)`` matrix (see :func:`shear_matrix3`)."""
    return _embed3(shear_matrix3(sh))


def rotation_matrix3_to4(r3) -> np.ndarray:
    """Embed rotations ``(..., 3, 3)`` in ``(..., 4, 4)`` matrices with zero translation."""
    return _embed3(r3)


def _lead(*arrays_and_cores):
    """Broadcast leading shape of ``(array, core_ndim)`` pairs."""
    return np.broadcast_shapes(*(a.shape[: a.ndim - c] for a, c in arrays_and_cores))


def compose(translate=None, rotation=None, scale=None, shear=None) -> np.ndarray:
    """``T @ R @ SH @ S`` from translate ``(..., 3)``, rotation ``(..., 3, 3)``, scale ``(..., 3)``, shear ``(..., 3)``.

    Missing parts are identity. Leading axes broadcast; a constant stays constant.
    Inverse of :func:`decompose`.
    """
    t = _f(np.zeros(3) if translate is None else translate)
    r = _f(np.eye(3) if rotation is None else rotation)
    s = _f(np.ones(3) if scale is None else scale)
    sh = _f(np.zeros(3) if shear is None else shear)
    lead = _lead((t, 1), (r, 2), (s, 1), (sh, 1))
    out = np.zeros(lead + (4, 4))
    if np.any(sh):
        # R @ SH, column by column (SH is unit upper triangular): X, Y + xy·X, Z + xz·X + yz·Y
        r = np.broadcast_to(r, lead + (3, 3)).copy()
        r[..., :, 2] += sh[..., 1, None] * r[..., :, 0] + sh[..., 2, None] * r[..., :, 1]
        r[..., :, 1] += sh[..., 0, None] * r[..., :, 0]
    out[..., :3, :3] = r * s[..., None, :]  # scaling columns = right-multiplying by diag(s)
    out[..., :3, 3] = t
    out[..., 3, 3] = 1.0
    return out


def compose_trs(t, q, s) -> np.ndarray:
    """``T @ R @ S`` from translation ``(..., 3)``, quaternion ``(..., 4)``, scale ``(..., 3)`` → ``(..., 4, 4)``."""
    return compose(t, quat_to_matrix(q), s, None)


class Decomposed(NamedTuple):
    """Parts of a 4×4 matrix ``M = T @ R @ SH @ S``; shapes ``(..., 3)``, ``(..., 3, 3)``, ``(..., 3)``, ``(..., 3)``."""

    translate: np.ndarray
    rotation: np.ndarray
    scale: np.ndarray
    shear: np.ndarray  # Maya (xy, xz, yz); nonzero means glTF (TRS only) cannot hold the matrix


def decompose(m) -> Decomposed:
    """Split ``m (..., 4, 4)`` into translate, rotation, scale, shear with ``m = T @ R @ SH @ S``.

    Gram–Schmidt on the columns of the 3×3 (a QR factorization with positive scale on
    X and Y). The rotation is always proper (det +1); a mirroring matrix (negative
    determinant) gets a negative Z scale. Zero-scale axes give scale 0, zero shear and
    a rotation completed to a valid frame — no NaN.
    """
    m = _f(m)
    rotation, scale, shear = _gram_schmidt(m)
    return Decomposed(m[..., :3, 3].copy(), rotation, scale, shear)


def _gram_schmidt(m, rotation_only: bool = False):
    """Rotation ``(..., 3, 3)``, scale ``(..., 3)`` and shear ``(..., 3)`` of the upper 3×3 of ``m``.

    Component arithmetic on the regular rows (batched 3-vector stacks and ``np.linalg``
    are several times slower); rows with a zero X column, or a Y column zero or along X,
    go through :func:`_gram_schmidt_degenerate`. ``rotation_only`` skips scale and shear
    (returned as None).
    """
    # Columns X, Y, Z of the 3×3, each component a contiguous array.
    (x0, y0, z0), (x1, y1, z1), (x2, y2, z2) = _components(m, 3, 3)
    sx = x0 * x0
    sx += x1 * x1
    sx += x2 * x2
    sx = np.sqrt(sx)
    inv = 1.0 / np.maximum(sx, _EPS)
    r00, r10, r20 = x0 * inv, x1 * inv, x2 * inv
    a01 = r00 * y0
    a01 += r10 * y1
    a01 += r20 * y2
    u0, u1, u2 = y0 - a01 * r00, y1 - a01 * r10, y2 - a01 * r20
    sy = u0 * u0
    sy += u1 * u1
    sy += u2 * u2
    sy = np.sqrt(sy)
    inv_y = 1.0 / np.maximum(sy, _EPS)
    r01, r11, r21 = u0 * inv_y, u1 * inv_y, u2 * inv_y
    # Z = X × Y: right-handed by construction, so det(R) = +1
    r02, r12, r22 = r10 * r21 - r20 * r11, r20 * r01 - r00 * r21, r00 * r11 - r10 * r01

    lead = sx.shape
    rotation = np.empty(lead + (3, 3))
    for (r, c), v in (((0, 0), r00), ((1, 0), r10), ((2, 0), r20), ((0, 1), r01), ((1, 1), r11),
                      ((2, 1), r21), ((0, 2), r02), ((1, 2), r12), ((2, 2), r22)):
        rotation[..., r, c] = v
    scale = shear = None
    if not rotation_only:
        a02 = r00 * z0 + r10 * z1 + r20 * z2
        a12 = r01 * z0 + r11 * z1 + r21 * z2
        sz = r02 * z0 + r12 * z1 + r22 * z2  # signed: negative exactly when det(m3) < 0
        # shear = (a01 / sy, a02 / sz, a12 / sz); sy > 0 on regular rows, a zero Z scale gives 0 shear
        if _all_above(np.abs(sz), _EPS):
            inv_z = 1.0 / sz
        else:
            inv_z = np.divide(1.0, sz, out=np.zeros(lead), where=np.abs(sz) > _EPS)
        scale = np.empty(lead + (3,))
        scale[..., 0], scale[..., 1], scale[..., 2] = sx, sy, sz
        shear = np.empty(lead + (3,))
        np.multiply(a01, inv_y, out=shear[..., 0])
        np.multiply(a02, inv_z, out=shear[..., 1])
        np.multiply(a12, inv_z, out=shear[..., 2])

    if not (_all_above(sx, _EPS) and _all_above(sy, _EPS)):
        bad = (sx <= _EPS) | (sy <= _EPS)
        r, sc, sh = _gram_schmidt_degenerate(m[bad])
        rotation[bad] = r
        if not rotation_only:
            scale[bad], shear[bad] = sc, sh
    return rotation, scale, shear


def _gram_schmidt_degenerate(m):
    """:func:`_gram_schmidt` for ``(n, ≥3, ≥3)`` matrices with a zero X column or a Y column zero or along X.

    The rotation is completed to a valid frame that keeps the other columns' information.
    """
    c0, c1, c2 = m[..., :3, 0], m[..., :3, 1], m[..., :3, 2]

    sx = norm(c0)
    r0 = c0 / np.maximum(sx, _EPS)[..., None]
    bad = sx <= _EPS
    if np.any(bad):
        # Zero X column: a direction perpendicular to the other columns keeps them intact.
        b1, b2 = c1[bad], c2[bad]
        r0[bad] = _any_unit(cross(b1, b2), cross(b1, least_parallel_axis(b1)),
                            cross(b2, least_parallel_axis(b2)), np.array([1.0, 0.0, 0.0]))

    a01 = dot(r0, c1)
    u1 = c1 - a01[..., None] * r0
    sy = norm(u1)
    r1 = u1 / np.maximum(sy, _EPS)[..., None]
    bad = sy <= _EPS
    if np.any(bad):
        # Y column zero or along X: choose Y so that Z = X × Y lies in the plane of X and the Z column.
        b0 = r0[bad]
        r1[bad] = _any_unit(cross(c2[bad], b0), _perpendicular(b0, np.zeros(3)))

    r2 = cross(r0, r1)
    a02 = dot(r0, c2)
    a12 = dot(r1, c2)
    sz = dot(r2, c2)

    shear = np.stack([_ratio(a01, sy), _ratio(a02, sz), _ratio(a12, sz)], axis=-1)
    rotation = np.stack([r0, r1, r2], axis=-1)
    scale = np.stack([sx, sy, sz], axis=-1)
    return rotation, scale, shear


def _ratio(num, den):
    """``num / den``, and 0 where ``den`` is (near) zero."""
    ok = np.abs(den) > _EPS
    return np.where(ok, num / np.where(ok, den, 1.0), 0.0)


def _any_unit(*candidates) -> np.ndarray:
    """The first candidate vector (in order) that is not zero, normalized."""
    out = normalize(candidates[-1])
    for c in reversed(candidates[:-1]):
        c = _f(c)
        n = np.linalg.norm(c, axis=-1, keepdims=True)
        out = np.where(n > _EPS, c / np.maximum(n, _EPS), out)
    return out


def _perpendicular(r0, hint) -> np.ndarray:
    """A vector perpendicular to unit ``r0``: ``hint`` with its ``r0`` part removed, else a world axis."""
    hint = _f(hint)
    u = hint - dot(hint, r0)[..., None] * r0
    axis = least_parallel_axis(r0)
    v = axis - dot(axis, r0)[..., None] * r0
    ok = np.linalg.norm(u, axis=-1, keepdims=True) > 1e-9
    return np.where(ok, u, v)


def decompose_trs(m):
    """Translation ``(..., 3)``, quaternion ``(..., 4)`` and scale ``(..., 3)`` of ``m (..., 4, 4)``.

    Shear is dropped (check :func:`decompose` first where it matters); a negative
    determinant appears as a negative Z scale.
    """
    d = decompose(m)
    return d.translate, quat_from_matrix(d.rotation), d.scale


def orthonormalize(r) -> np.ndarray:
    """Proper rotation ``(..., 3, 3)`` from ``r (..., 3, 3)`` by Gram–Schmidt (X kept, Y made ⟂ X, Z = X × Y).

    The rotation factor of :func:`decompose`, as Maya's decomposition; not the polar (nearest) rotation.
    """
    return _gram_schmidt(_f(r), rotation_only=True)[0]


def _apply3(a, v):
    """``a (..., ≥3, ≥3)`` upper 3×3 times ``v (..., 3)`` → ``(..., 3)`` (einsum: about twice as
    fast as ``(a @ v[..., None])[..., 0]`` on big batches; a plain product for one matrix and vector)."""
    a = a[..., :3, :3]
    if a.ndim == 2 and v.ndim == 1:
        return a @ v
    return np.einsum("...ij,...j->...i", a, v)


def rigid_inverse(m) -> np.ndarray:
    """Inverse of rigid (rotation + translation) ``m (..., 4, 4)``: ``[Rᵀ, -Rᵀt]``. Wrong for scaled matrices.

    The transpose is one gather of the 16 entries (a strided ``swapaxes`` copy is slower); it also
    puts ``t`` in the bottom row, where ``-Rᵀt`` reads it before that row is reset.
    """
    m = _f(m)
    if m.ndim == 2:     # one matrix: plain arithmetic, in the batched branch's order (same bits)
        (a, b, c, x), (d, e, f, y), (g, h, i, z) = m[:3].tolist()
        return np.array([[a, d, g, -(a * x + d * y + g * z)], [b, e, h, -(b * x + e * y + h * z)],
                         [c, f, i, -(c * x + f * y + i * z)], [0.0, 0.0, 0.0, 1.0]])
    out = np.take(m.reshape(-1, 16), _TRANSPOSED, axis=1).reshape(m.shape)
    t0, t1, t2 = out[..., 3, 0].copy(), out[..., 3, 1].copy(), out[..., 3, 2].copy()
    for i in range(3):  # row i of Rᵀ is column i of R
        x = out[..., i, 0] * t0
        x += out[..., i, 1] * t1
        x += out[..., i, 2] * t2
        np.negative(x, out=out[..., i, 3])
    out[..., 3, :3] = 0.0
    out[..., 3, 3] = 1.0
    return out


def scaled_rigid_inverse(m, scale) -> np.ndarray:
    """Inverse of ``m (..., 4, 4)`` whose 3×3 is ``Q @ diag(scale)``, ``Q`` orthonormal and ``scale (..., 3)``
    (a node's own scale): ``[diag(1/s) Qᵀ, -diag(1/s) Qᵀ t]``, i.e. the transpose with row ``i`` divided
    by ``s_i²``. Wrong for any other matrix (a structural fact, not tested here).

    Where some scale is near zero (``|s| ≤ 1e-4·max|s|`` over the batch, which includes every matrix
    that :func:`affine_inverse` deems singular), or for one matrix, the result is :func:`affine_inverse`'s.
    """
    m, s = _f(m), _f(scale)
    size = np.abs(s)
    if m.ndim == 2 or size.size == 0 or not float(size.min()) > 1e-4 * float(size.max()):
        return affine_inverse(m)
    s = np.broadcast_to(s, m.shape[:-2] + (3,))
    r = [1.0 / (s[..., i] * s[..., i]) for i in range(3)]
    e = _components(m, 3, 4)
    t0, t1, t2 = e[0][3], e[1][3], e[2][3]
    out = np.empty(m.shape)
    for i in range(3):  # row i of the inverse: column i of m over s_i²
        a0, a1, a2 = e[0][i] * r[i], e[1][i] * r[i], e[2][i] * r[i]
        out[..., i, 0] = a0
        out[..., i, 1] = a1
        out[..., i, 2] = a2
        a0 *= t0
        a0 += a1 * t1
        a0 += a2 * t2
        np.negative(a0, out=out[..., i, 3])
    out[..., 3, 0] = 0.0
    out[..., 3, 1] = 0.0
    out[..., 3, 2] = 0.0
    out[..., 3, 3] = 1.0
    return out


#: Row-major positions of the transpose of a flattened 4×4.
_TRANSPOSED = np.arange(16).reshape(4, 4).T.ravel()

#: How far from orthonormal (max |RᵀR − I|) a constant matrix may be and still count as rigid:
#: a few rounding steps of a composed rotation, so its rigid inverse is exact to rounding.
RIGID_TOLERANCE = 1e-14


def is_rigid(m) -> bool:
    """Whether one constant ``m (4, 4)`` is rigid: bottom row (0, 0, 0, 1) and an orthonormal 3×3
    (within :data:`RIGID_TOLERANCE`), so that :func:`rigid_inverse` inverts it."""
    m = _f(m)
    if m.shape != (4, 4) or m[3].tolist() != [0.0, 0.0, 0.0, 1.0]:
        return False
    a = m[:3, :3]
    return bool(np.isfinite(a).all()) and float(np.abs(a.T @ a - np.eye(3)).max()) <= RIGID_TOLERANCE


def _components(m, rows: int, cols: int) -> list:
    """Entries of ``m[..., :rows, :cols]`` as nested lists (row, then column) of contiguous ``(...)`` copies.

    Component arithmetic on contiguous arrays runs about three times faster than on the strided
    views ``m[..., r, c]``, so the copies pay for themselves as soon as each entry is read more than
    once. One copy per entry (not one ``(rows, cols, ...)`` block): on a 10,000-frame batch a block
    is large enough for the allocator to map fresh pages on every call, which costs more than the
    arithmetic.
    """
    if m.ndim == 2:  # one matrix: numpy scalars (their arithmetic is cheaper than 0-d arrays')
        return [[m[r, c] for c in range(cols)] for r in range(rows)]
    return [[m[..., r, c].copy() for c in range(cols)] for r in range(rows)]


def _adjugate3(a00, a01, a02, a10, a11, a12, a20, a21, a22):
    """Adjugate (row-major 9-tuple) and determinant of a 3×3 given by its entries (floats or arrays)."""
    c00 = a11 * a22 - a12 * a21
    c10 = a12 * a20 - a10 * a22
    c20 = a10 * a21 - a11 * a20
    det = a00 * c00 + a01 * c10 + a02 * c20  # expansion along the first column
    return (c00, a02 * a21 - a01 * a22, a01 * a12 - a02 * a11,
            c10, a00 * a22 - a02 * a20, a02 * a10 - a00 * a12,
            c20, a01 * a20 - a00 * a21, a00 * a11 - a01 * a10), det


def _singular_rows(a, entries, det):
    """Boolean mask of the singular matrices of ``a (..., ≥3, ≥3)`` (upper 3×3), or None if none is.

    ``entries`` are the 9 upper-3×3 entries (contiguous arrays) and ``det`` the determinants.
    Singular: ``|det| <= 1e-12·scale³`` with scale the matrix's largest |entry|. The batch's largest
    |entry| bounds every matrix's, so an all-regular batch costs a few reductions (over the whole
    array when it is contiguous — a larger, still safe bound — else over the entries); only the
    matrices failing that test get their own scale.
    """
    abs_det = np.abs(det)
    if abs_det.size == 0:
        return None
    if a.flags.c_contiguous:
        largest = max(float(a.max()), -float(a.min()))
    else:
        largest = max(max(float(e.max()), -float(e.min())) for e in entries)
    bound = 1e-12 * max(largest, _EPS) ** 3
    if float(abs_det.min()) > bound:
        return None
    singular = abs_det <= bound
    scale = np.abs(a[..., :3, :3][singular]).reshape(-1, 9).max(axis=-1)
    singular[singular] = abs_det[singular] <= 1e-12 * np.maximum(scale, _EPS) ** 3
    return singular if singular.any() else None


def _inverse3_constant(a) -> np.ndarray:
    """:func:`inverse3` of one ``(3, 3)``, in Python floats (numpy's per-call cost dwarfs 30 flops)."""
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = a.tolist()
    adj, det = _adjugate3(a00, a01, a02, a10, a11, a12, a20, a21, a22)
    scale = max(abs(a00), abs(a01), abs(a02), abs(a10), abs(a11), abs(a12), abs(a20), abs(a21), abs(a22))
    if abs(det) <= 1e-12 * max(scale, _EPS) ** 3:
        return np.linalg.pinv(a)
    r = 1.0 / det
    return np.array([x * r for x in adj]).reshape(3, 3)


def _inverse3_into(a, out):
    """Write the inverse of the upper 3×3 of ``a (..., ≥3, ≥3)`` into ``out[..., :3, :3]``.

    Returns ``(adj, r)``: the adjugate entries (contiguous ``(...)`` arrays, row-major) and
    ``1/det``, so that ``inverse[i, j] = adj[3i + j]·r``, for the caller's further arithmetic;
    ``None`` instead when some matrix was singular (its pseudo-inverse is in ``out``).
    """
    entries = [e for row in _components(a, 3, 3) for e in row]
    adj, det = _adjugate3(*entries)
    singular = _singular_rows(a, entries, det)
    if singular is not None:
        det = np.where(singular, 1.0, det)
    r = 1.0 / det
    for k in range(9):
        np.multiply(adj[k], r, out=out[..., k // 3, k % 3])
    if singular is None:
        return adj, r
    out[..., :3, :3][singular] = np.linalg.pinv(a[..., :3, :3][singular])
    return None


def inverse3(a) -> np.ndarray:
    """Inverse of ``(..., 3, 3)`` by the adjugate; singular matrices get their pseudo-inverse (no NaN)."""
    a = _f(a)
    if a.ndim == 2:
        return _inverse3_constant(a)
    out = np.empty(a.shape)
    _inverse3_into(a, out)
    return out


def affine_inverse(m) -> np.ndarray:
    """Inverse of affine ``m (..., 4, 4)``: ``[A⁻¹, -A⁻¹t]`` (3×3 adjugate; faster than ``np.linalg.inv``).

    A singular ``A`` gets its pseudo-inverse (finite, no NaN).
    """
    m = _f(m)
    if m.ndim == 2:
        out = np.zeros((4, 4))
        ai = _inverse3_constant(m[:3, :3])
        out[:3, :3] = ai
        out[:3, 3] = -(ai @ m[:3, 3])
        out[3, 3] = 1.0
        return out
    out = np.empty(m.shape)
    parts = _inverse3_into(m, out)
    if parts is None:  # some singular A: the pseudo-inverse is only in out
        out[..., :3, 3] = -_apply3(out, m[..., :3, 3])
    else:
        adj, r = parts
        t0, t1, t2 = m[..., 0, 3].copy(), m[..., 1, 3].copy(), m[..., 2, 3].copy()
        r = -r
        for i in range(3):  # -A⁻¹t, row i: -(adj[i]·t)/det
            x = adj[3 * i] * t0
            x += adj[3 * i + 1] * t1
            x += adj[3 * i + 2] * t2
            np.multiply(x, r, out=out[..., i, 3])
    out[..., 3, 0] = 0.0
    out[..., 3, 1] = 0.0
    out[..., 3, 2] = 0.0
    out[..., 3, 3] = 1.0
    return out


def matrix_product(a, b) -> np.ndarray:
    """``a @ b`` of ``(4, 4)`` or ``(..., 4, 4)`` matrices, one BLAS product when one side is a constant.

    Batched 4×4 products cost about 30 ns per matrix in numpy; against a constant (no frame axis)
    they are one small BLAS product instead: ``a @ B`` row by row is ``a.reshape(-1, 4) @ B``, and
    ``vec(A @ b) = vec(b) · kron(Aᵀ, I)`` on the row-major flattened ``b``.
    """
    a, b = _f(a), _f(b)
    if a.ndim > 2 and b.ndim == 2:
        return (a.reshape(-1, 4) @ b).reshape(a.shape)
    if a.ndim == 2 and b.ndim > 2:
        return (b.reshape(-1, 16) @ np.kron(a.T, np.eye(4))).reshape(b.shape)
    return a @ b


def transform_points(m, p) -> np.ndarray:
    """Apply ``m (..., 4, 4)`` to points ``p (..., 3)`` (rotation/scale and translation) → ``(..., 3)``."""
    m = _f(m)
    p = _f(p)
    out = _apply3(m, p)
    out += m[..., :3, 3]
    return out


def transform_vectors(m, v) -> np.ndarray:
    """Apply the 3×3 part of ``m (..., 4, 4)`` (or ``(..., 3, 3)``) to directions ``v (..., 3)`` (no translation)."""
    return _apply3(_f(m), _f(v))


def _smallest(x) -> float:
    """The least non-NaN value of ``x`` (inf if none): ``(x <= t).any()`` is ``_smallest(x) <= t``,
    without the boolean array."""
    return float(np.fmin.reduce(x, axis=None, initial=np.inf))


def frame_from_axes(primary, secondary, primary_axis: int = 0, secondary_axis: int = 1, *,
                    fallback=None) -> np.ndarray:
    """Rotation ``(..., 3, 3)`` whose column ``primary_axis`` is ``primary (..., 3)`` normalized and whose
    column ``secondary_axis`` is ``secondary (..., 3)`` made perpendicular to it; right-handed.

    The one frame builder of the project: an aim constraint's ``[aim, up, aim × up]`` is
    ``frame_from_axes(aim, up)``, an IK chain's ``[bone, normal × bone, normal]`` is
    ``frame_from_axes(bone, normal, 0, 2)``, a motion path's front/up frame passes its axes.

    Degenerate input stays finite: where ``primary`` is zero, ``fallback (..., 3)`` (a unit
    direction; default the world axis ``primary_axis``) is used instead; where ``secondary`` is
    zero or parallel to the primary (``|s⟂| ≤ 1e-9·|s|``), the world axis least parallel to the
    primary takes its place.
    """
    if primary_axis == secondary_axis or not {primary_axis, secondary_axis} <= {0, 1, 2}:
        raise ValueError(f"primary_axis {primary_axis} and secondary_axis {secondary_axis} must be two different axes")
    secondary = _f(secondary)
    p, s = np.broadcast_arrays(_f(primary), secondary)
    # Components, contiguous: the arithmetic below runs on (...) arrays (3-vector stacks are slower);
    # a constant secondary (a world up) as floats, so its length is worked out once.
    p0, p1, p2 = p[..., 0].copy(), p[..., 1].copy(), p[..., 2].copy()
    s0, s1, s2 = (float(x) for x in secondary) if secondary.ndim == 1 else (s[..., 0], s[..., 1], s[..., 2])
    length = np.sqrt(p0 * p0 + p1 * p1 + p2 * p2)
    if _smallest(length) <= _EPS:
        zero = length <= _EPS
        alt = np.eye(3)[primary_axis] if fallback is None else _f(fallback)
        p = np.where(zero[..., None], alt, p)
        p0, p1, p2 = p[..., 0].copy(), p[..., 1].copy(), p[..., 2].copy()
        length = np.sqrt(p0 * p0 + p1 * p1 + p2 * p2)
    inv = 1.0 / length
    p0 *= inv
    p1 *= inv
    p2 *= inv
    along = s0 * p0 + s1 * p1 + s2 * p2
    q0, q1, q2 = s0 - along * p0, s1 - along * p1, s2 - along * p2
    q_len = np.sqrt(q0 * q0 + q1 * q1 + q2 * q2)
    # bad: q_len <= 1e-9·|s| or <= 1e-300; for a constant s one threshold (fmax: a NaN |s| leaves
    # 1e-300), screened by a reduction
    limit = 1e-9 * np.sqrt(s0 * s0 + s1 * s1 + s2 * s2)
    if np.ndim(limit) == 0:
        limit = float(np.fmax(limit, 1e-300))
        bad = (q_len <= limit) if _smallest(q_len) <= limit else None
    else:
        bad = (q_len <= limit) | (q_len <= 1e-300)
        bad = bad if bad.any() else None
    if bad is not None:
        unit_p = np.stack([p0, p1, p2], axis=-1)
        axis = least_parallel_axis(unit_p)
        alt = axis - np.einsum("...i,...i->...", axis, unit_p)[..., None] * unit_p
        b = bad
        q0, q1, q2 = np.where(b, alt[..., 0], q0), np.where(b, alt[..., 1], q1), np.where(b, alt[..., 2], q2)
        q_len = np.sqrt(q0 * q0 + q1 * q1 + q2 * q2)
    inv = 1.0 / q_len
    q0, q1, q2 = q0 * inv, q1 * inv, q2 * inv
    # Column c completes (a, b) right-handedly: +a × b when b follows a cyclically, else b × a.
    if (secondary_axis - primary_axis) % 3 == 1:
        t0, t1, t2 = p1 * q2 - p2 * q1, p2 * q0 - p0 * q2, p0 * q1 - p1 * q0
    else:
        t0, t1, t2 = q1 * p2 - q2 * p1, q2 * p0 - q0 * p2, q0 * p1 - q1 * p0
    out = np.empty(np.broadcast_shapes(p.shape, s.shape) + (3,))
    third = 3 - primary_axis - secondary_axis
    for col, (c0, c1, c2) in ((primary_axis, (p0, p1, p2)), (secondary_axis, (q0, q1, q2)), (third, (t0, t1, t2))):
        out[..., 0, col] = c0
        out[..., 1, col] = c1
        out[..., 2, col] = c2
    return out


def look_at_frame(aim, up, aim_axis=(1.0, 0.0, 0.0), up_axis=(0.0, 1.0, 0.0)) -> np.ndarray:
    """Rotation ``(..., 3, 3)`` turning local ``aim_axis`` along ``aim (..., 3)`` and ``up_axis`` toward ``up``.

    As Maya's aimConstraint with worldUpType "vector": ``R = [world frame] @ [local frame]ᵀ``
    with both frames from :func:`frame_from_axes`. The result is orthonormal and right-handed.
    Degenerate input stays finite: a zero ``aim`` keeps ``aim_axis`` where it is
    (world-aligned); an ``up`` parallel to ``aim`` (or zero) is replaced by the world axis least
    parallel to ``aim``. ``up_axis`` must not be parallel to ``aim_axis``.
    """
    local = frame_from_axes(aim_axis, up_axis)
    world = frame_from_axes(aim, up, fallback=local[..., :, 0])
    return world @ np.swapaxes(local, -1, -2)
