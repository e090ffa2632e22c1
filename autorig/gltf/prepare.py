"""Checking and cleaning asset data into exactly what a valid glTF holds.

Everything here is pure numpy and runs before a single byte is written, so bad
data (NaN, a zero quaternion, times going backwards, a weightless vertex) is a
:class:`~autorig.gltf.model.GltfError` naming where it is, and never a broken file.
The rules are those of rigging-math.md §9 and the Khronos glTF-Validator.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from autorig.errors import Location, ProblemList
from autorig.math.quantize import quantize_largest_remainder
from autorig.math.quaternions import quat_continuity_signs, quat_dot

from .model import INTERPOLATIONS, PATH_WIDTH, TRS_PATHS, WEIGHT_FORMATS, GltfError, Skeleton, Track

#: Sum a normalized-integer weight row must have exactly, per storage format.
WEIGHT_FULL_SCALE = {"ubyte": 255, "ushort": 65535}

#: Shortest quaternion or normal we are willing to normalise (anything shorter is a bug upstream).
MIN_LENGTH = 1e-8


def _where(path: str) -> Location:
    return Location(path=path)


def _count_bad(mask: np.ndarray) -> str:
    idx = np.flatnonzero(mask)
    shown = ", ".join(str(i) for i in idx[:5])
    more = f" and {idx.size - 5} more" if idx.size > 5 else ""
    return f"{idx.size} (first: {shown}{more})"


def check_array(problems: ProblemList, where: str, value, shape: tuple, dtype=np.float64) -> np.ndarray | None:
    """``value`` as an array of ``dtype`` with ``shape`` (None = any size), finite; None after a problem."""
    try:
        arr = np.asarray(value, dtype=dtype)
    except (TypeError, ValueError) as exc:
        problems.add(f"cannot be read as numbers: {exc}", _where(where))
        return None
    if arr.ndim != len(shape) or any(s is not None and s != a for s, a in zip(shape, arr.shape)):
        want = "(" + ", ".join("n" if s is None else str(s) for s in shape) + ")"
        problems.add(f"has shape {arr.shape}, expected {want}", _where(where))
        return None
    if arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
        bad = ~np.isfinite(arr).reshape(arr.shape[0], -1).all(axis=1) if arr.ndim else np.array([True])
        problems.add(f"has non-finite values (NaN or inf) at rows {_count_bad(bad)}", _where(where))
        return None
    return arr


#: Rows within this of unit length are kept exactly as given (float32 rounding of a unit vector
#: is ~6e-8 off), so normalising is idempotent: reading a file back and rewriting it gives the same bytes.
UNIT_TOLERANCE = 2.5e-7


def unit_rows(problems: ProblemList, where: str, v: np.ndarray, what: str = "quaternions") -> np.ndarray | None:
    """Rows of ``v (N, C)`` normalised to unit length (already-unit rows untouched); zero rows are a problem."""
    n = _row_lengths(v)
    bad = n[..., 0] < MIN_LENGTH
    if np.any(bad):
        problems.add(f"has zero-length {what} at rows {_count_bad(bad)}", _where(where))
        return None
    return _normalised(v, n)


def _row_lengths(v: np.ndarray) -> np.ndarray:
    """Lengths ``(N, 1)`` of the rows of ``v (N, C)``: the squares added in column order, which gives
    ``np.linalg.norm(v, axis=-1, keepdims=True)`` bit for bit (its sum over a short axis runs in
    that order), without a reduction over a short axis (several times slower on long tracks)."""
    n = v[:, 0] * v[:, 0]
    for c in range(1, v.shape[1]):
        n += v[:, c] * v[:, c]
    return np.sqrt(n, out=n)[:, None]


def _normalised(v: np.ndarray, n: np.ndarray) -> np.ndarray:
    """``v (N, C)`` divided by its row lengths ``n (N, 1)``, except rows within :data:`UNIT_TOLERANCE`
    of unit length, kept as given (``v`` itself when all are, as baked rotations are)."""
    unit = np.abs(n - 1.0) <= UNIT_TOLERANCE
    return v if unit.all() else np.where(unit, v, v / n)


def _track_signs(q: np.ndarray, starts: np.ndarray) -> np.ndarray | None:
    """Signs ``(N,)`` that make every track of quaternion keys ``q (N, 4)``, laid end to end, sign-
    continuous (:func:`autorig.math.quat_continuity_signs` of each: a track's first key keeps its
    sign, a key flips after an odd number of negative dots within its track); tracks 1, 2, … start
    at rows ``starts``. None when no key flips (a sign-continuous track, as a baked one is)."""
    negative = quat_dot(q[1:], q[:-1]) < 0.0
    negative[starts - 1] = False  # from one track's last key to the next track's first
    if not negative.any():
        return None
    flips = np.concatenate([[0], np.cumsum(negative)])
    firsts = np.concatenate([[0], starts])
    flips -= np.repeat(flips[firsts], np.diff(np.append(firsts, q.shape[0])))
    return 1.0 - 2.0 * (flips % 2)


def _keys_out_of_order(t32: np.ndarray, starts: np.ndarray) -> np.ndarray:
    """``(N,)`` bool: the keys of tracks laid end to end (tracks 1, 2, … from rows ``starts``) whose
    float32 time ``t32 (N,)`` is not after the previous key's in their track (never a first key)."""
    bad = np.zeros(t32.shape, dtype=bool)
    np.less_equal(np.diff(t32), 0, out=bad[1:])
    bad[starts] = False
    return bad


#: No track starts after the first: the ``starts`` of one track alone.
_ONE_TRACK = np.zeros(0, dtype=np.intp)


def unit_quaternions(problems: ProblemList, where: str, q: np.ndarray) -> np.ndarray | None:
    """Quaternions ``q (N, 4)`` normalised; a (near) zero quaternion is a problem."""
    return unit_rows(problems, where, q, "quaternions")




# --------------------------------------------------------------------------- skeleton

def topological_order(parents: np.ndarray) -> np.ndarray | None:
    """Joint indices ``(J,)`` with every parent before its children, or None on a cycle."""
    j = parents.shape[0]
    depth = np.full(j, -1)
    for start in range(j):
        chain = []
        node = start
        while node >= 0 and depth[node] < 0:
            if node in chain:
                return None
            chain.append(node)
            node = parents[node]
        base = -1 if node < 0 else depth[node]
        for k, n in enumerate(reversed(chain)):
            depth[n] = base + 1 + k
    return np.argsort(depth, kind="stable")


def check_skeleton(problems: ProblemList, skel: Skeleton) -> Skeleton | None:
    """The skeleton with float64 arrays and unit rotations, or None after a problem."""
    j = len(skel.names)
    if j == 0:
        problems.add("has no joints", _where("skeleton"))
        return None
    names = tuple(skel.names)
    for i, n in enumerate(names):
        if not isinstance(n, str) or not n:
            problems.add(f"joint {i} has an empty or non-string name {n!r}", _where("skeleton.names"))
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        problems.add(f"joint names must be unique; repeated: {', '.join(dup)}", _where("skeleton.names"))
    parents = check_array(problems, "skeleton.parents", skel.parents, (j,), np.int64)
    t = check_array(problems, "skeleton.translation", skel.translation, (j, 3))
    r = check_array(problems, "skeleton.rotation", skel.rotation, (j, 4))
    s = check_array(problems, "skeleton.scale", skel.scale, (j, 3))
    if parents is not None:
        if np.any((parents < -1) | (parents >= j)) or np.any(parents == np.arange(j)):
            problems.add("parent indices must be -1 or another joint's index", _where("skeleton.parents"))
            parents = None
        elif topological_order(parents) is None:
            problems.add("the hierarchy has a cycle", _where("skeleton.parents"))
            parents = None
    if r is not None:
        r = unit_quaternions(problems, "skeleton.rotation", r)
    if any(a is None for a in (parents, t, r, s)) or problems:
        return None
    return Skeleton(names, parents, t, r, s)


def root_of(parents: np.ndarray, joint: int) -> int:
    """The top ancestor of ``joint``."""
    while parents[joint] >= 0:
        joint = int(parents[joint])
    return joint


def is_ancestor_or_self(parents: np.ndarray, ancestor: int, joint: int) -> bool:
    while joint >= 0:
        if joint == ancestor:
            return True
        joint = int(parents[joint])
    return False


# --------------------------------------------------------------------------- skin weights

@dataclass(frozen=True)
class SkinWeights:
    """Influences ready for JOINTS_n / WEIGHTS_n: (V, 4·n) each, most important slot first."""

    joints: np.ndarray   # (V, K) uint8 or uint16
    weights: np.ndarray  # (V, K) float32, or uint8 / uint16 normalized integers
    format: str          # "float" | "ubyte" | "ushort"


def merge_duplicate_influences(joints: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Weights ``(V, K)`` with every repeated joint's weight summed into its first slot (others 0).

    A joint listed twice means the sum of its weights under LBS; glTF forbids listing it twice
    with non-zero weight (ACCESSOR_JOINTS_INDEX_DUPLICATE). Loops over slot pairs, not vertices.
    """
    w = weights.copy()
    k = joints.shape[1]
    for a in range(k):
        for b in range(a + 1, k):
            same = (joints[:, a] == joints[:, b]) & (w[:, b] != 0)
            w[:, a] = np.where(same, w[:, a] + w[:, b], w[:, a])
            w[:, b] = np.where(same, 0, w[:, b])
    return w


def sort_influences(joints: np.ndarray, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Slots ordered by weight, largest first (ties by joint index); zero-weight slots get joint 0."""
    order = np.lexsort((joints, -weights.astype(np.float64)), axis=1)
    j = np.take_along_axis(joints, order, axis=1)
    w = np.take_along_axis(weights, order, axis=1)
    return np.where(w == 0, 0, j), w


def normalize_float_weights(weights: np.ndarray) -> np.ndarray:
    """Float32 weights ``(V, K)`` whose sum (in double, as validators add them) is 1 to float32 rounding.

    After dividing by the sum and rounding to float32 the row may miss 1 by a few ulps;
    the residual goes onto the largest weight (slot 0 after sorting).
    """
    w = (weights / np.sum(weights, axis=1, keepdims=True)).astype(np.float32)
    residual = 1.0 - np.sum(w.astype(np.float64), axis=1)
    w[:, 0] = (w[:, 0].astype(np.float64) + residual).astype(np.float32)
    return w


def prepare_skin_weights(problems: ProblemList, joints, weights, joint_count: int, vertex_count: int,
                         weight_format: str) -> SkinWeights | None:
    """Clean influences for glTF: merged duplicates, sorted, normalised or quantised, padded to 4 or 8.

    ``joints (V, K)`` int, ``weights (V, K)`` float (normalised here) or uint8/uint16 (taken as
    already quantised: each row must sum to 255/65535 exactly). K ≤ 8.
    """
    w_in = np.asarray(weights)
    pre_quantised = w_in.dtype.kind in "ui"
    if pre_quantised:
        fmt = {np.dtype(np.uint8): "ubyte", np.dtype(np.uint16): "ushort"}.get(w_in.dtype)
        if fmt is None:
            problems.add(f"integer weights must be uint8 or uint16 (normalized), not {w_in.dtype}",
                         _where("mesh.weights"))
            return None
    else:
        fmt = weight_format
        if fmt not in WEIGHT_FORMATS:
            problems.add(f"weight_format must be one of {WEIGHT_FORMATS}, not {fmt!r}", _where("mesh.weight_format"))
            return None
    j = check_array(problems, "mesh.joints", joints, (vertex_count, None), np.int64)
    w = check_array(problems, "mesh.weights", w_in, (vertex_count, None),
                    w_in.dtype if pre_quantised else np.float64)
    if j is None or w is None:
        return None
    if j.shape != w.shape:
        problems.add(f"joints {j.shape} and weights {w.shape} differ in shape", _where("mesh.weights"))
        return None
    k = j.shape[1]
    if not 1 <= k <= 8:
        problems.add(f"{k} influences per vertex; glTF here takes 1 to 8", _where("mesh.joints"))
        return None
    if np.any((j < 0) | (j >= joint_count)):
        bad = np.any((j < 0) | (j >= joint_count), axis=1)
        problems.add(f"joint indices outside 0..{joint_count - 1} at vertices {_count_bad(bad)}",
                     _where("mesh.joints"))
        return None
    if not pre_quantised and np.any(w < 0):
        problems.add(f"negative weights at vertices {_count_bad(np.any(w < 0, axis=1))}", _where("mesh.weights"))
        return None
    # Pad to a whole number of VEC4 sets.
    width = 4 if k <= 4 else 8
    if k < width:
        j = np.pad(j, ((0, 0), (0, width - k)))
        w = np.pad(w, ((0, 0), (0, width - k)))
    w = merge_duplicate_influences(j, w)
    if pre_quantised:
        full = WEIGHT_FULL_SCALE[fmt]
        sums = np.sum(w.astype(np.int64), axis=1)
        if np.any(sums != full):
            problems.add(f"quantised weights must sum to exactly {full}; they do not at vertices "
                         f"{_count_bad(sums != full)}", _where("mesh.weights"))
            return None
        j, w = sort_influences(j, w)
    else:
        empty = np.sum(w, axis=1) <= 0
        if np.any(empty):
            problems.add(f"vertices without any weight: {_count_bad(empty)}", _where("mesh.weights"),
                         hint="every vertex needs at least one joint with positive weight")
            return None
        j, w = sort_influences(j, w)
        w = normalize_float_weights(w) if fmt == "float" else quantize_largest_remainder(w, WEIGHT_FULL_SCALE[fmt])
        # Sort again: rounding may zero a tiny weight (its joint index must then be 0,
        # ACCESSOR_JOINTS_USED_ZERO_WEIGHT) or swap near-ties, and the stored order must be the
        # one a re-read sorts to, so reading and rewriting a file gives the same bytes.
        j, w = sort_influences(j, w)
    jdtype = np.uint8 if joint_count <= 256 else np.uint16
    return SkinWeights(j.astype(jdtype), w, fmt)


# --------------------------------------------------------------------------- animation tracks

@dataclass(frozen=True)
class PreparedTrack:
    """A track as written: float32 times (N,), values (N, C) and, for CUBICSPLINE, tangents."""

    times: np.ndarray
    values: np.ndarray
    interpolation: str
    in_tangents: np.ndarray | None = None
    out_tangents: np.ndarray | None = None

    def output_rows(self) -> np.ndarray:
        """Sampler output ``(N, C)`` or, for CUBICSPLINE, ``(3N, C)`` as (a_k, v_k, b_k) triples."""
        if self.interpolation != "CUBICSPLINE":
            return self.values
        n, c = self.values.shape
        return np.stack([self.in_tangents, self.values, self.out_tangents], axis=1).reshape(3 * n, c)


def prepare_track(problems: ProblemList, where: str, track: Track, width: int, is_rotation: bool) -> PreparedTrack | None:
    """Validate ``track`` and convert it to float32; rotations normalised and sign-continuous.

    A single-key CUBICSPLINE track (glTF needs two keys) becomes an equivalent single STEP key.
    """
    interp = track.interpolation
    if interp not in INTERPOLATIONS:
        problems.add(f"interpolation must be one of {INTERPOLATIONS}, not {interp!r}", _where(where))
        return None
    times = check_array(problems, f"{where}.times", track.times, (None,))
    if times is None:
        return None
    n = times.shape[0]
    if n == 0:
        problems.add("has no keys", _where(f"{where}.times"))
        return None
    values = check_array(problems, f"{where}.values", track.values, (n, width))
    if values is None:
        return None
    if np.any(times < 0):
        problems.add(f"times must be >= 0 seconds; first is {times.min()}", _where(f"{where}.times"))
        return None
    t32 = times.astype(np.float32)
    bad = _keys_out_of_order(t32, _ONE_TRACK)
    if bad.any():
        problems.add(f"times must strictly increase (as float32); they do not at keys {_count_bad(bad)}",
                     _where(f"{where}.times"))
        return None
    a = b = None
    if interp == "CUBICSPLINE":
        if track.in_tangents is None or track.out_tangents is None:
            problems.add("CUBICSPLINE needs in_tangents and out_tangents", _where(where))
            return None
        a = check_array(problems, f"{where}.in_tangents", track.in_tangents, (n, width))
        b = check_array(problems, f"{where}.out_tangents", track.out_tangents, (n, width))
        if a is None or b is None:
            return None
        if n == 1:  # glTF wants >= 2 keys for cubic; one key is a constant either way
            interp, a, b = "STEP", None, None
    if is_rotation:
        values = unit_quaternions(problems, f"{where}.values", values)
        if values is None:
            return None
        sign = _track_signs(values, _ONE_TRACK)
        if sign is not None:
            values = values * sign[:, None]
            if a is not None:
                a, b = a * sign[:, None], b * sign[:, None]  # a tangent belongs to its key's hemisphere
    f32 = lambda x: None if x is None else np.ascontiguousarray(x, dtype=np.float32)  # noqa: E731
    return PreparedTrack(t32, f32(values), interp, f32(a), f32(b))


#: Keys of one kind that :func:`prepare_tracks` converts together at most (plus the last track's): its
#: temporaries stay a few MB however long the clip.
BATCH_ROWS = 1 << 16


def prepare_tracks(tracks: list[tuple[Track, int, bool]]) -> list[PreparedTrack | None]:
    """:func:`prepare_track` of many ``(track, width, is_rotation)`` at once, for plain valid data.

    The tracks of one kind (width, rotation or not) are checked and converted as concatenations of
    about :data:`BATCH_ROWS` keys, not one by one: the same float32 results as :func:`prepare_track`.
    An entry is None for a track this fast path does not take (CUBICSPLINE, not a float64 array of
    the right shape, no keys) and for every track of a batch with any problem: call
    :func:`prepare_track` on those, which reports each problem with its path. Nothing here reports.
    """
    out: list[PreparedTrack | None] = [None] * len(tracks)
    kinds: dict[tuple[int, bool, int], list[int]] = {}  # (width, rotation, batch) -> tracks
    rows: dict[tuple[int, bool], int] = {}
    for i, (track, width, is_rotation) in enumerate(tracks):
        if not isinstance(track, Track):
            continue
        t, v = track.times, track.values
        if (track.interpolation in ("LINEAR", "STEP") and type(t) is np.ndarray and type(v) is np.ndarray
                and t.dtype == np.float64 and v.dtype == np.float64 and t.ndim == 1 and t.shape[0] > 0
                and v.shape == (t.shape[0], width)):
            kind = (width, is_rotation)
            kinds.setdefault(kind + (rows.get(kind, 0) // BATCH_ROWS,), []).append(i)
            rows[kind] = rows.get(kind, 0) + t.shape[0]
    for (width, is_rotation, _), members in kinds.items():
        times = np.concatenate([tracks[i][0].times for i in members])
        values = np.concatenate([tracks[i][0].values for i in members])
        sizes = [tracks[i][0].times.shape[0] for i in members]
        starts = np.cumsum(np.array(sizes[:-1], dtype=np.intp))  # first key of every track but the first
        if not (np.isfinite(times).all() and times.min() >= 0):
            continue
        t32 = times.astype(np.float32)
        if _keys_out_of_order(t32, starts).any():
            continue
        if is_rotation:  # as prepare_track: unit_rows, then _track_signs
            with np.errstate(over="ignore"):  # an overflowing length: left to prepare_track
                n = _row_lengths(values)
            if not np.isfinite(n).all() or np.any(n[..., 0] < MIN_LENGTH):  # finite lengths: finite values
                continue
            values = _normalised(values, n)
            sign = _track_signs(values, starts)
            if sign is not None:
                values = values * sign[:, None]
        elif not np.isfinite(values).all():
            continue
        v32 = values.astype(np.float32)
        for i, t, v in zip(members, np.split(t32, starts), np.split(v32, starts)):
            out[i] = PreparedTrack(t, v, tracks[i][0].interpolation)
    return out


def check_path(problems: ProblemList, where: str, path: str) -> bool:
    if path not in TRS_PATHS:
        problems.add(f"path must be one of {TRS_PATHS}, not {path!r}", _where(where))
        return False
    return True


def raise_problems(problems: ProblemList) -> None:
    problems.raise_if_any(GltfError)


__all__ = [
    "PATH_WIDTH",
    "PreparedTrack",
    "SkinWeights",
    "check_array",
    "check_skeleton",
    "merge_duplicate_influences",
    "normalize_float_weights",
    "prepare_skin_weights",
    "prepare_track",
    "prepare_tracks",
    "raise_problems",
    "sort_influences",
    "topological_order",
    "unit_quaternions",
    "unit_rows",
]
