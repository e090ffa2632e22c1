"""Euler angles in Maya's six rotation orders (conventions: :mod:`autorig.math`).

Angles are ``(..., 3)`` radians in attribute order (rotateX, rotateY, rotateZ), whatever
the rotation order. For an order with axes ``(i, j, k)`` in application order,
``R = R_k(θk) @ R_j(θj) @ R_i(θi)`` (column vectors); ``j`` is the gimbal axis.
``s = +1`` for the cyclic orders xyz, yzx, zxy and ``-1`` for xzy, yxz, zyx
(formulas: rigging-math §1).

``order`` is everywhere a name ("xyz"), Maya's rotateOrder enum int (0..5), or an
int array broadcastable to the leading axes (per-element orders).
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import AutorigError, did_you_mean
from .quaternions import quat_to_matrix
from .vectors import _cos_sin

__all__ = [
    "ROTATION_ORDERS",
    "rotation_order_index",
    "rotation_order_axes",
    "axis_rotation_matrix",
    "euler_to_matrix",
    "matrix_to_euler",
    "euler_to_quat",
    "quat_to_euler",
    "euler_equivalent",
    "euler_filter",
]

ROTATION_ORDERS = ("xyz", "yzx", "zxy", "xzy", "yxz", "zyx")

# (i, j, k) per enum index: axis applied first, middle (gimbal) axis, outermost axis.
_AXES = np.array([[0, 1, 2], [1, 2, 0], [2, 0, 1], [0, 2, 1], [1, 0, 2], [2, 1, 0]])
_SIGN = np.array([1.0, 1.0, 1.0, -1.0, -1.0, -1.0])
# (i, j, k, s) as Python numbers, by name and by enum int (bools are not orders: see rotation_order_index).
_SCALAR_AXES = {key: (int(_AXES[n][0]), int(_AXES[n][1]), int(_AXES[n][2]), float(_SIGN[n]))
                for n, name in enumerate(ROTATION_ORDERS) for key in (name, n)}

# Below this |cos θj| the matrix is treated as gimbal locked and θk is set to 0.
# θi, θj are then solved after removing θk, so the result reproduces the matrix to within
# |cos θj| (< 1e-12) in the locked case and to rounding otherwise.
_GIMBAL_EPS = 1e-12


def rotation_order_index(order):
    """Maya rotateOrder enum of ``order``: a name, an int 0..5, or an array of either.

    Returns an ``int`` for scalar input, else an int array of the same shape.
    Raises :class:`autorig.errors.AutorigError` for an unknown order.
    """
    if isinstance(order, str):
        key = order.lower()
        if key not in ROTATION_ORDERS:
            raise AutorigError(f"unknown rotation order {order!r}; expected one of {', '.join(ROTATION_ORDERS)}",
                               hint=did_you_mean(key, ROTATION_ORDERS))
        return ROTATION_ORDERS.index(key)
    arr = np.asarray(order)
    if arr.dtype.kind in "USO":
        if arr.ndim == 0:
            return rotation_order_index(str(arr))
        flat = [rotation_order_index(str(o)) for o in arr.ravel()]
        return np.array(flat, dtype=np.int64).reshape(arr.shape)
    if arr.dtype.kind == "b" or arr.dtype.kind not in "iuf":
        raise AutorigError(f"rotation order must be a name or an int 0..5, not {order!r}")
    if arr.dtype.kind == "f":
        if not np.all(arr == np.round(arr)):
            raise AutorigError(f"rotation order must be an int 0..5, not {order!r}")
    idx = arr.astype(np.int64)
    if np.any((idx < 0) | (idx > 5)):
        raise AutorigError(f"rotation order enum must be in 0..5, got {order!r}")
    return int(idx) if idx.ndim == 0 else idx


def _scalar_axes(order):
    """``(i, j, k, s)`` of a lower-case name or one int enum (also numpy, also 0-d), else None."""
    if isinstance(order, str):
        return _SCALAR_AXES.get(order)
    if isinstance(order, np.ndarray):
        if order.ndim != 0 or order.dtype.kind not in "iu":
            return None
        order = int(order)
    if isinstance(order, (int, np.integer)) and not isinstance(order, bool):
        return _SCALAR_AXES.get(int(order))
    return None


def rotation_order_axes(order):
    """``(i, j, k, s)`` of ``order``: axes in application order and the parity sign.

    Python ints/float for a scalar order; int/float arrays for an array of orders.
    """
    axes = _scalar_axes(order)  # the usual case: a table look-up (hot: called per node and frame chunk)
    if axes is not None:
        return axes
    idx = rotation_order_index(order)
    i, j, k = _AXES[idx][..., 0], _AXES[idx][..., 1], _AXES[idx][..., 2]
    s = _SIGN[idx]
    if np.ndim(idx) == 0:
        return int(i), int(j), int(k), float(s)
    return i, j, k, s


def axis_rotation_matrix(axis: int, angle) -> np.ndarray:
    """Rotation by ``angle (...)`` radians about world axis 0/1/2 (X/Y/Z) → ``(..., 3, 3)``."""
    angle = np.asarray(angle, dtype=np.float64)
    c, s = np.cos(angle), np.sin(angle)
    out = np.zeros(angle.shape + (3, 3))
    a, b = (axis + 1) % 3, (axis + 2) % 3  # cyclic successors: rotation turns a toward b
    out[..., axis, axis] = 1.0
    out[..., a, a] = c
    out[..., b, b] = c
    out[..., b, a] = s
    out[..., a, b] = -s
    return out


def _f(x) -> np.ndarray:
    return np.asarray(x, dtype=np.float64)


def _broadcast_order(angles_lead, order):
    """Order axes, with per-element arrays broadcast to the leading shape of the data."""
    i, j, k, s = rotation_order_axes(order)
    if isinstance(i, int):
        return i, j, k, s, angles_lead
    lead = np.broadcast_shapes(angles_lead, np.shape(i))
    return (np.broadcast_to(i, lead), np.broadcast_to(j, lead), np.broadcast_to(k, lead),
            np.broadcast_to(s, lead), lead)


def _euler_entries(ca, sa, cb, sb, cc, sc):
    """Row-major entries of the "xyz" matrix ``Rz(c) @ Ry(b) @ Rx(a)`` from cosines and sines (floats or arrays)."""
    sa_sb, ca_sb = sa * sb, ca * sb
    return (cb * cc, sa_sb * cc - ca * sc, ca_sb * cc + sa * sc,
            cb * sc, sa_sb * sc + ca * cc, ca_sb * sc - sa * cc,
            -sb, sa * cb, ca * cb)


def _euler_to_matrix_constant(angles, i, j, k, s) -> np.ndarray:
    """:func:`euler_to_matrix` of one ``(3,)`` triple and one order, in Python floats."""
    a = angles.tolist()
    ti, tj, tk = s * a[i], s * a[j], s * a[k]
    e = _euler_entries(math.cos(ti), math.sin(ti), math.cos(tj), math.sin(tj), math.cos(tk), math.sin(tk))
    out = [0.0] * 9
    p = (i, j, k)
    for r in range(3):
        for c in range(3):
            out[3 * p[r] + p[c]] = e[3 * r + c]
    return np.array(out).reshape(3, 3)


def euler_to_matrix(angles, order="xyz") -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` of Euler ``angles (..., 3)`` (radians) in ``order``.

    ``R = R_k(θk) @ R_j(θj) @ R_i(θi)``: for "xyz", ``Rz @ Ry @ Rx`` (X applied first).
    """
    angles = _f(angles)
    i, j, k, s, lead = _broadcast_order(angles.shape[:-1], order)
    # Closed form. In the frame (e_i, e_j, e_k) the product is the "xyz" matrix of
    # (s·θi, s·θj, s·θk): an odd axis permutation makes that frame left-handed, which
    # reverses every turn. Rows and columns are then put back: R[p[r], p[c]] = M[r, c].
    if isinstance(i, int):
        if angles.ndim == 1:
            try:
                return _euler_to_matrix_constant(angles, i, j, k, s)
            except ValueError:  # math.cos(±inf): numpy's NaN below, as for batches
                angles = angles[None]
                return euler_to_matrix(angles, order)[0]
        # Angles first and contiguous, (3, ...): every cos/sin below is a contiguous array.
        x = np.moveaxis(angles, -1, 0) * s
        c, sn = _cos_sin(x)
        entries = _euler_entries(c[i], sn[i], c[j], sn[j], c[k], sn[k])
        out = np.empty(lead + (3, 3))
        p = (i, j, k)
        for r in range(3):
            for col in range(3):
                out[..., p[r], p[col]] = entries[3 * r + col]
        return out
    ti, tj, tk = (s * _component(angles, a) for a in (i, j, k))
    ca, sa = _cos_sin(ti)
    cb, sb = _cos_sin(tj)
    cc, sc = _cos_sin(tk)
    m = np.stack(_euler_entries(ca, sa, cb, sb, cc, sc), axis=-1)  # (..., 9)
    # Per-element orders: gather instead, R[a, b] = M[pos[a], pos[b]] with pos the inverse permutation.
    pos = np.argsort(np.stack([i, j, k], axis=-1), axis=-1)  # (..., 3)
    src = pos[..., :, None] * 3 + pos[..., None, :]  # (..., 3, 3)
    return np.take_along_axis(m, src.reshape(src.shape[:-2] + (9,)), axis=-1).reshape(m.shape[:-1] + (3, 3))


def _component(angles, a):
    """``angles[..., a]`` with ``a`` an int or a per-element int array."""
    if isinstance(a, int):
        return angles[..., a]
    angles = np.broadcast_to(angles, a.shape + (3,))
    return np.take_along_axis(angles, a[..., None], axis=-1)[..., 0]


def euler_to_quat(angles, order="xyz") -> np.ndarray:
    """Quaternions ``(..., 4)`` of Euler ``angles (..., 3)`` (radians): ``q = q_k ⊗ q_j ⊗ q_i``.

    Closed form of the product: with half angles ``a, b, c`` about ``e_i, e_j, e_k``
    (``e_i × e_j = s·e_k``; ``sa = sin a``, ``ca = cos a``, …) the components along
    ``e_i, e_j, e_k`` and ``w`` are ``cc·cb·sa − s·sc·ca·sb``, ``cc·ca·sb + s·sc·cb·sa``,
    ``sc·ca·cb − s·cc·sa·sb`` and ``cc·ca·cb + s·sc·sa·sb`` (one sin and cos per angle).
    """
    angles = _f(angles)
    i, j, k, s, lead = _broadcast_order(angles.shape[:-1], order)
    if isinstance(i, int) and angles.ndim > 1:
        # Angles first and contiguous, (3, ...): every cos/sin below is a contiguous array.
        c, sn = _cos_sin(0.5 * np.moveaxis(angles, -1, 0))
        ca, cb, cc = c[i], c[j], c[k]
        sa, sb, sc = sn[i], sn[j], sn[k]
    else:
        ha, hb, hc = (0.5 * _component(angles, a) for a in (i, j, k))
        sa, ca = np.sin(ha), np.cos(ha)
        sb, cb = np.sin(hb), np.cos(hb)
        sc, cc = np.sin(hc), np.cos(hc)
    ca_cb, sa_sb, sa_cb, ca_sb = ca * cb, sa * sb, sa * cb, ca * sb
    qi = cc * sa_cb - s * sc * ca_sb
    qj = cc * ca_sb + s * sc * sa_cb
    qk = sc * ca_cb - s * cc * sa_sb
    qw = cc * ca_cb + s * sc * sa_sb
    if isinstance(i, int):
        out = np.empty(np.shape(qw) + (4,))
        out[..., i], out[..., j], out[..., k], out[..., 3] = qi, qj, qk, qw
        return out
    out = np.empty(np.shape(qw) + (4,))
    out[..., :3] = _scatter(i, j, k, qi, qj, qk)
    out[..., 3] = qw
    return out


def _entry(m, r, c):
    """``m[..., r, c]`` with ``r``, ``c`` ints or per-element int arrays."""
    if isinstance(r, int) and isinstance(c, int):
        return m[..., r, c]
    flat = m.reshape(m.shape[:-2] + (9,))
    idx = np.broadcast_to(np.asarray(r) * 3 + np.asarray(c), m.shape[:-2])
    return np.take_along_axis(flat, idx[..., None], axis=-1)[..., 0]


def _scatter(i, j, k, ti, tj, tk) -> np.ndarray:
    """Angles in attribute order from angles about the i, j, k axes."""
    if isinstance(i, int):
        out = np.empty(np.shape(ti) + (3,))
        out[..., i], out[..., j], out[..., k] = ti, tj, tk
        return out
    slot = np.arange(3)
    return (np.where(slot == i[..., None], ti[..., None], 0.0)
            + np.where(slot == j[..., None], tj[..., None], 0.0)
            + np.where(slot == k[..., None], tk[..., None], 0.0))


def matrix_to_euler(m, order="xyz") -> np.ndarray:
    """Euler angles ``(..., 3)`` (radians, attribute order) of rotations ``m (..., 3, 3)`` or ``(..., 4, 4)``.

    Returns the solution with ``θj ∈ [-π/2, π/2]``; other angles in ``(-π, π]``.
    Stable at gimbal lock: ``θk`` is read first (``atan2(s·R[j,i], R[i,i])``, or 0 when
    ``|cos θj| < 1e-12``), then removed, and ``θi``, ``θj`` are read from ``R_k(θk)ᵀ @ R``
    (``θi = atan2(-s·R'[j,k], R'[j,j])``, ``θj = atan2(-s·R'[k,i], R'[i,i])``), which
    are well conditioned for every matrix. ``θj`` equals rigging-math's
    ``asin(clip(-s·R[k,i]))``, computed by atan2 for accuracy near ±90°.
    """
    m = _f(m)[..., :3, :3]
    i, j, k, s, lead = _broadcast_order(m.shape[:-2], order)
    if not isinstance(i, int):
        m = np.broadcast_to(m, lead + (3, 3))
    r_ii, r_ji, rp_ki = _entry(m, i, i), _entry(m, j, i), _entry(m, k, i)
    if m.ndim > 2 and isinstance(i, int):
        # contiguous copies of the entries read several times or fed to atan2 (which is twice as
        # slow on a strided view); the other four are read once, by a product
        r_ii, r_ji, rp_ki = r_ii.copy(), r_ji.copy(), rp_ki.copy()
    cos_j = np.sqrt(r_ii * r_ii + r_ji * r_ji)
    gimbal = cos_j < _GIMBAL_EPS
    if gimbal.any():
        tk = np.where(gimbal, 0.0, np.arctan2(_signed(s, r_ji), r_ii))
        c, s_sn = np.cos(tk), _signed(s, np.sin(tk))
    else:  # cos and sin of θk = atan2(s·R[j,i], R[i,i]) straight from the entries (no trigonometry)
        tk = np.arctan2(_signed(s, r_ji), r_ii)
        inv = 1.0 / cos_j
        # sin θk = s·inv·R[j,i], so s·sin θk = inv·R[j,i] (s = ±1: the sign flips are exact)
        c, s_sn = r_ii * inv, inv * r_ji
    # Rows of R' = R_k(-θk) @ R that we need.
    rp_jk = c * _entry(m, j, k) - s_sn * _entry(m, i, k)
    rp_jj = c * _entry(m, j, j) - s_sn * _entry(m, i, j)
    rp_ii = c * r_ii + s_sn * r_ji   # (and R'[k,i] = R[k,i])
    ti = np.arctan2(_signed(-s, rp_jk), rp_jj)
    tj = np.arctan2(_signed(-s, rp_ki), rp_ii)
    out = _scatter(i, j, k, ti, tj, tk)
    out += 0.0  # turns -0.0 into 0.0 (stable output bytes)
    return out


def _signed(s, x):
    """``s·x`` for the parity sign ``s`` (±1.0, or per-element ±1 values): for a float sign an
    exact sign flip or ``x`` itself, without a product."""
    if isinstance(s, float):
        return x if s > 0 else -x
    return s * x


def quat_to_euler(q, order="xyz") -> np.ndarray:
    """Euler angles ``(..., 3)`` (radians) of quaternions ``q (..., 4)``; see :func:`matrix_to_euler`."""
    return matrix_to_euler(quat_to_matrix(q), order)


def euler_equivalent(angles, order="xyz") -> np.ndarray:
    """The other Euler triple of the same rotation: ``(θi+π, π−θj, θk+π)`` → ``(..., 3)``."""
    angles = _f(angles)
    i, j, k, _, lead = _broadcast_order(angles.shape[:-1], order)
    out = np.broadcast_to(angles, lead + (3,)) + np.pi
    if isinstance(j, int):
        out[..., j] = np.pi - angles[..., j]
        return out
    return np.where(np.arange(3) == j[..., None], np.pi - np.broadcast_to(angles, out.shape), out)


def _round_turns(d) -> np.ndarray:
    """Whole turns in ``d`` (radians): ``round(d / 2π)``."""
    return np.round(d / (2.0 * np.pi))


def euler_filter(angles, order="xyz") -> np.ndarray:
    """Unwrap an Euler track ``angles (F, ..., 3)`` (radians, frames first) so it never jumps by 360°.

    Rigging-math §1: per key, of the solution and its equivalent triple
    (:func:`euler_equivalent`), each channel shifted by ``2π·round((prev−θ)/2π)``,
    keep the one with the smallest ``Σ|Δθ|`` to the previous filtered key (ties keep
    the key as given). The first key is kept as given. Every key keeps its rotation.

    Vectorised, although the choice at each key depends on the previous choice: the
    cost of a step depends only on which of the two triples was chosen before (shifts
    by whole turns do not change it), so each key is a map {0, 1} → {0, 1} and the
    choices are a prefix composition of those maps, computed by a parallel scan in
    ``log2(F)`` numpy steps. Shifts are then an integer cumulative sum of whole turns.
    """
    angles = _f(angles)
    if angles.ndim < 2 or angles.shape[0] < 2:
        return angles.copy()
    equiv = euler_equivalent(angles, order)
    angles = np.broadcast_to(angles, equiv.shape)
    options = np.stack([angles, equiv], axis=-2)  # (F, ..., 2 choices, 3)
    two_pi = 2.0 * np.pi

    # cost[k, ..., p, c]: step k → k+1 with choice p before and c after.
    d = options[1:, ..., None, :, :] - options[:-1, ..., :, None, :]
    cost = np.sum(np.abs(d - two_pi * _round_turns(d)), axis=-1)
    step = (cost[..., 1] < cost[..., 0]).astype(np.int64)  # (F-1, ..., 2): next choice given previous

    # Inclusive scan of map composition: after it, comp[k][p] = step_k ∘ … ∘ step_0 (p).
    comp = step
    n = comp.shape[0]
    offset = 1
    while offset < n:  # log2(F) iterations, each over all frames at once
        earlier = comp[:-offset]
        later = comp[offset:]
        composed = np.take_along_axis(later, earlier, axis=-1)  # later[earlier[p]]
        comp = np.concatenate([comp[:offset], composed], axis=0)
        offset *= 2
    choice = np.concatenate([np.zeros((1,) + comp.shape[1:-1], dtype=np.int64), comp[..., 0]], axis=0)

    chosen = np.take_along_axis(options, choice[..., None, None], axis=-2)[..., 0, :]  # (F, ..., 3)
    turns = _round_turns(chosen[1:] - chosen[:-1])
    shift = np.concatenate([np.zeros((1,) + turns.shape[1:]), np.cumsum(turns, axis=0)], axis=0)
    return chosen - two_pi * shift
