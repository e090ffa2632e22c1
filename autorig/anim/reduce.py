"""Key reduction with an error bound measured in the world.

A baked track has a key on every frame. We keep only the keys that glTF's LINEAR
interpolation between the kept keys (lerp for translation and scale, slerp for
rotation, as engines play them) reproduces within a budget, and then *verify* the
result where it matters: every joint's world position, over the whole hierarchy and
every frame, must stay within the tolerance (default 0.1 mm), and probe points where
each joint's skinned vertices reach within the vertex tolerance.

Budgets turn the world tolerance into per-track limits: a translation error
moves a joint and everything below it by that distance; a rotation error of θ
radians moves a descendant at distance r by at most θ·r, so rotation budgets are
divided by the joint's *reach* (its farthest descendant); scale errors likewise.
Errors of a chain's joints can add up, so the search starts from a third of
the tolerance per track and divides it by three until the world check passes
(tolerance / (3 · depth) always does).

The key search is vectorised over every track at once: it starts from the keys a
track's curvature asks for (:func:`first_keys`), finds each segment's worst frame,
splits the segments over budget, and repeats. It stays cheap on long clips because it
only works where keys are needed:

- a track that never moves (:data:`CONSTANT_EPS`) takes no part in the search, and a
  joint none of whose tracks move is composed into the world as a constant (all its
  frames in one small matrix product);
- a track that stays within half its budget of its first value needs no inner key
  (every interpolation between two of its values stays within the budget);
- the first guess from the curvature is nearly right, so the search usually ends after
  one re-measuring pass; each pass measures only the frames between keys of the
  segments it has just split (every other segment was measured within its budget
  already and its keys did not change);
- playback for the world check computes only the frames between keys (a key plays its
  own value), and world poses are composed one hierarchy level at a time.

Inside, arrays are component-major, ``(C, N, F)``: every component of every track is
one contiguous row, which keeps numpy's arithmetic and gathers cheap. The world check
stays in float64: the walk's root travels hundreds of metres over a long clip, where a
float32 position has a 30 µm step, a third of the default tolerance.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from autorig.math.components import cquat_slerp

#: Where the budget search starts, as a fraction of the tolerance (see reduce_pose_tracks). On the
#: bundled clips the whole tolerance per track never passed the world check and a third always did
#: (same keys, a fifth less time), since errors of neighbouring joints add up.
START = 1.0 / 3.0

#: The default vertex tolerance of :func:`reduce_pose_tracks`, as a multiple of its (joint) tolerance.
VERTEX_TOLERANCE_FACTOR = 10.0

#: Tracks whose keys vary less than this (in their own units: metres, radians) are constant:
#: written once, and left out of the key search.
CONSTANT_EPS = 1e-9


@dataclass(frozen=True)
class ReducedTrack:
    """Kept frame indices (K,) into the chunk and their values (K, C)."""

    frames: np.ndarray
    values: np.ndarray


# --- distances between track values -----------------------------------------------------------

def _sum_sq(comps: np.ndarray) -> np.ndarray:
    """Σ over the leading (component) axis of the squares: ``(C, ...)`` → ``(...)``."""
    out = comps[0] * comps[0]
    for c in comps[1:]:
        out += c * c
    return out


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Dot product over the leading (component) axis: ``(C, ...), (C, ...)`` → ``(...)``."""
    out = a[0] * b[0]
    for x, y in zip(a[1:], b[1:]):
        out += x * y
    return out


def deviation_from_first(values: np.ndarray, rotation: bool = False) -> np.ndarray:
    """How far each track of ``values (F, N, C)`` (frames first, as a bake stores them) strays from
    its first value: ``(N,)``, a distance in the values' units for vectors, a rotation angle in
    radians for unit quaternions.

    Rotations are compared by chord length ``|q − q₀|`` (sign-aligned): angle = 4·asin(chord / 2)
    stays exact for tiny angles, where ``arccos`` of a dot product rounds to zero below ~1e-8.
    """
    return _deviation(np.moveaxis(np.asarray(values, dtype=np.float64), -1, 0), rotation)


def spread(values: np.ndarray, rotation: bool = False) -> np.ndarray:
    """An upper bound of :func:`deviation_from_first` ``(N,)`` for tracks ``values (F, N, C)`` from
    each component's range over the frames (two reductions over contiguous memory): no value is
    farther from the first than the diagonal of their bounding box. Rotations: the diagonal bounds
    the chord ``|q − q₀|``, so the angle is at most 4·asin(diagonal / 2) (tracks are sign-continuous;
    a sign flip only makes the bound looser)."""
    return _spread(np.asarray(values, dtype=np.float64).transpose(2, 1, 0), rotation)


def _chord_angle(chord):
    """The rotation angle (radians, up to 2π) between unit quaternions ``chord`` = |q_a − q_b| apart:
    ``4·asin(chord / 2)`` (the chord of a unit 4-sphere, twice, since a quaternion turns by 2×)."""
    return 4.0 * np.arcsin(np.minimum(chord / 2.0, 1.0))


def _spread(comps: np.ndarray, rotation: bool) -> np.ndarray:
    """:func:`spread` of component-major tracks ``(C, N, F)`` → ``(N,)``."""
    diagonal = np.sqrt(_sum_sq(np.ptp(comps, axis=-1)))
    if rotation:
        return _chord_angle(diagonal)
    return diagonal


def _deviation(comps: np.ndarray, rotation: bool) -> np.ndarray:
    """:func:`deviation_from_first` of component-major tracks ``(C, F, N)`` → ``(N,)``."""
    first = comps[:, :1]
    if rotation:
        sign = np.where(_dot(comps, first) < 0.0, -1.0, 1.0)
        chord = np.sqrt(_sum_sq(comps - sign * first).max(axis=0, initial=0.0))
        return _chord_angle(chord)
    return np.sqrt(_sum_sq(comps - first).max(axis=0, initial=0.0))


def _error_limit(budget: np.ndarray, rotation: bool) -> np.ndarray:
    """A budget ``(N,)`` in the cheap error measure of :func:`_interpolation_error`: squared distance
    for vectors, ``1 − cos(θ/2)`` (= 1 − |q·q̃|) for rotations (an angle of π or more allows any)."""
    if rotation:
        return 1.0 - np.cos(np.minimum(budget, np.pi) / 2.0)
    return budget * budget


def _neighbour_keys(key_at: np.ndarray, frames: np.ndarray):
    """The keys before (or at) and after each of ``frames (M,)`` among ``key_at (K,)`` (sorted flat
    indices, tracks laid end to end; every track's first and last frame is a key, so a frame's keys
    belong to its own track), and the interpolation parameter t ``(M,)`` (0 at a key)."""
    i = np.searchsorted(key_at, frames, side="right") - 1
    prev = key_at[i]
    nxt = key_at[np.minimum(i + 1, key_at.size - 1)]
    return prev, nxt, (frames - prev) / np.maximum(nxt - prev, 1)


def _short_arc(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``b (4, M)`` moved into the hemisphere of ``a`` (slerp's short arc)."""
    flip = _dot(a, b) < 0.0
    return np.where(flip, -b, b) if flip.any() else b


def _keyed_pairs(flat: np.ndarray, key_at: np.ndarray, frames: np.ndarray):
    """The values ``(C, M)`` of the keys before and after each of ``frames (M,)`` and t ``(M,)``
    (see :func:`_neighbour_keys`); at a key both are the key itself (t = 0)."""
    prev, nxt, t = _neighbour_keys(key_at, frames)
    at_key = t == 0.0
    nxt[at_key] = prev[at_key]  # a key's "next" may be the next track's first key
    return np.take(flat, prev, axis=1), np.take(flat, nxt, axis=1), t


def _interpolation_error(flat: np.ndarray, key_at: np.ndarray, frames: np.ndarray, rotation: bool) -> np.ndarray:
    """Error of the key search's interpolation at ``frames (M,)`` (flat indices into the tracks
    ``flat (C, N·F)``) between the keys ``key_at (K,)``.

    Vectors: squared distance to the lerp. Rotations: ``1 − |q·q̃|`` with q̃ the normalised lerp
    on the short arc (for the segments a budget allows its error is within a part in 10⁴ of
    slerp's; the world check uses slerp itself). A key's own error is 0.
    """
    a, b, t = _keyed_pairs(flat, key_at, frames)
    x = np.take(flat, frames, axis=1)
    if rotation:
        b = _short_arc(a, b)
    mixed = b - a
    mixed *= t
    mixed += a
    if not rotation:
        mixed -= x
        return _sum_sq(mixed)
    return 1.0 - np.abs(_dot(x, mixed)) / np.sqrt(_sum_sq(mixed))


# --- the key search ---------------------------------------------------------------------------

def reduce_keys(values: np.ndarray, budget: np.ndarray, *, rotation: bool = False,
                max_passes: int = 64) -> np.ndarray:
    """Keys to keep: ``values (N, F, C)``, ``budget (N,)`` in the values' units (radians for
    rotations) → mask ``(N, F)`` bool, such that interpolating the kept keys stays within each
    track's budget at every frame.

    The first and last frames are always kept (chunks of a long clip join there); a track whose
    kept keys over the whole clip stay within :data:`CONSTANT_EPS` of its first (:func:`track_deviations`)
    is written with one key by the bake.
    """
    comps = np.ascontiguousarray(np.moveaxis(np.asarray(values, dtype=np.float64), -1, 0))
    budget = np.broadcast_to(np.asarray(budget, dtype=np.float64), comps.shape[1:2])
    return _keys(comps, budget, _deviation(np.swapaxes(comps, 1, 2), rotation), rotation, max_passes)


def _keys(comps: np.ndarray, budget: np.ndarray, deviation: np.ndarray, rotation: bool,
          max_passes: int = 64, rows: np.ndarray | None = None) -> np.ndarray:
    """:func:`reduce_keys` of component-major tracks ``(C, N, F)`` whose :func:`deviation_from_first`
    ``(N,)`` is known; or of the N tracks ``rows (N,)`` of ``comps`` (gathered once, with the tracks
    that need inner keys)."""
    n, f = deviation.size, comps.shape[-1]
    mask = np.zeros((n, f), dtype=bool)
    mask[:, 0] = True
    mask[:, -1] = True
    # A track within half its budget of its first value never leaves that ball, and neither does
    # any interpolation between two of its values (the ball is convex): it needs no inner key.
    busy = np.flatnonzero(deviation > budget / 2.0)
    if f > 2 and busy.size:
        tracks = np.take(comps, busy if rows is None else rows[busy], axis=1)
        mask[busy] = _split_until_within(tracks, budget[busy], rotation, max_passes)
    return mask


def _split_until_within(comps: np.ndarray, budget: np.ndarray, rotation: bool, max_passes: int) -> np.ndarray:
    """The key search on ``comps (C, N, F)`` with ``budget (N,)`` → mask ``(N, F)``.

    It starts from the keys :func:`first_keys` expects the budget to need. Each pass measures the
    frames whose segment changed, finds every segment's worst frame, and splits the segments over
    their limit (see :func:`_split_points`); a segment within its limit keeps its keys and is never
    measured again.
    """
    c, n, f = comps.shape
    flat = comps.reshape(c, n * f)
    limit = _error_limit(budget, rotation)
    keys = first_keys(comps, budget, rotation).reshape(-1)
    err = np.zeros(n * f)    # a key's error is 0
    todo = np.flatnonzero(~keys)  # frames to (re-)measure: all between keys, the first time
    for _ in range(max_passes):
        key_at = np.flatnonzero(keys)
        err[todo] = _interpolation_error(flat, key_at, todo, rotation)
        seg_max = np.maximum.reduceat(err, key_at)  # segment k: frames key_at[k] .. key_at[k+1] - 1
        ends = np.append(key_at[1:], n * f)
        ratio = seg_max / np.maximum(limit[key_at // f], 1e-300)
        bad = (ratio > 1.0) & (ends - key_at > 1)  # a one-frame segment is a key: nothing to split
        if not bad.any():
            break
        todo, new = _split_points(err, key_at[bad], ends[bad], seg_max[bad], ratio[bad])
        keys[new] = True
        err[new] = 0.0
        todo = todo[~keys[todo]]
    return keys.reshape(n, f)


#: Safety factor of :func:`first_keys`' key density (above 1: denser than the estimate). At 1 a
#: segment of a smooth track lands just over its budget about half the time (keys fall on whole
#: frames) and is split in two; 1.1 gave the fewest keys on the bundled walk and on a parabola.
FIRST_DENSITY = 1.1


def first_keys(comps: np.ndarray, budget: np.ndarray, rotation: bool) -> np.ndarray:
    """A first guess of the keys ``(N, F)`` bool that tracks ``comps (C, N, F)`` need for ``budget (N,)``,
    from their curvature: between keys h frames apart, linear interpolation of a curve with second
    difference κ per frame² misses it by about κ·h²/8, so the budget wants keys every
    ``sqrt(8·budget / κ)`` frames, a density that varies along the track; keys go where its running
    sum passes a whole number. (Rotations: the chord between unit quaternions is half the angle.)
    Every track's first and last frame is a key. The search then only adds the few keys missing."""
    c, n, f = comps.shape
    keys = np.zeros((n, f), dtype=bool)
    keys[:, 0] = True
    keys[:, -1] = True
    if f < 3:
        return keys
    second = np.multiply(comps[:, :, 1:-1], 2.0)  # the second difference, in one buffer
    np.subtract(comps[:, :, 2:], second, out=second)
    second += comps[:, :, :-2]
    density = _sum_sq(second)  # the bend² (N, F-2), then the bend and the key density in place
    np.sqrt(density, out=density)
    units = budget / 2.0 if rotation else budget
    density /= (8.0 * np.maximum(units, 1e-300))[:, None]
    np.sqrt(density, out=density)
    density *= FIRST_DENSITY
    count = np.cumsum(density, axis=1)
    np.floor(count, out=count)
    keys[:, 2:-1] |= count[:, 1:] > count[:, :-1]
    return keys


def _split_points(err: np.ndarray, starts: np.ndarray, ends: np.ndarray, seg_max: np.ndarray,
                  ratio: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For the segments ``[starts, ends)`` over their limit (``ratio`` = worst error / limit, in the
    squared measure): the frames they cover ``(M,)`` (to re-measure) and the new keys.

    Linear interpolation's error shrinks with the square of the segment length, and the measure is
    itself squared, so a segment whose worst error is ``ratio`` times its limit is cut into
    ``ceil(ratio ** 1/4)`` equal pieces, and its worst frame becomes a key too. Dense motion then
    converges in a few passes instead of one pass per halving.
    """
    length = ends - starts
    segment = np.repeat(np.arange(starts.size), length)
    frames = np.arange(segment.size) + np.repeat(starts - (np.cumsum(length) - length), length)
    worst = frames[err[frames] >= seg_max[segment]]
    pieces = np.minimum(np.ceil(np.sqrt(np.sqrt(ratio))), length).astype(np.int64)
    count = pieces - 1
    cut_seg = np.repeat(np.arange(starts.size), count)
    k = np.arange(cut_seg.size) - np.repeat(np.cumsum(count) - count, count) + 1
    cuts = starts[cut_seg] + (k * length[cut_seg]) // pieces[cut_seg]
    return frames, np.concatenate([worst, cuts])


# --- playback as glTF does it -----------------------------------------------------------------

def _play_in_place(flat: np.ndarray, keyed: np.ndarray, rotation: bool) -> None:
    """Tracks laid end to end, component-major, ``flat (C, N·F)``, overwritten with what glTF plays
    back from their kept keys ``keyed (N·F,)``: LINEAR (lerp) for vectors, spherical-linear on the
    short arc for unit quaternions. A key plays its own value, so only the frames between keys are
    computed (from the keys, which keep their values). Every track's first and last frame must be keys."""
    between = np.flatnonzero(~keyed)
    if between.size:
        a, b, t = _keyed_pairs(flat, np.flatnonzero(keyed), between)
        if rotation:
            flat[:, between] = cquat_slerp(a, b, t, unit=True)
        else:
            b -= a
            b *= t
            b += a
            flat[:, between] = b


def track_deviations(values: np.ndarray, counts: np.ndarray, rotation: bool = False) -> np.ndarray:
    """:func:`deviation_from_first` ``(N,)`` of N tracks of kept keys laid end to end: ``values (K, C)``,
    track n its ``counts[n]`` rows (0 for a track without keys: deviation 0). Whole tracks at a time,
    up to :data:`DEVIATION_ROWS` rows, so that the temporaries stay small beside a long bake's keys."""
    counts = np.asarray(counts, dtype=np.int64)
    out = np.zeros(counts.shape)
    ends = np.cumsum(counts)
    first_track = 0
    while first_track < counts.size:
        start = ends[first_track] - counts[first_track]
        # the tracks that end within DEVIATION_ROWS rows of this one's start (at least this one)
        last_track = max(int(np.searchsorted(ends, start + DEVIATION_ROWS, side="right")), first_track + 1)
        group = slice(first_track, last_track)
        out[group] = _group_deviations(values[start:ends[last_track - 1]], counts[group], rotation)
        first_track = last_track
    return out


#: Rows of kept keys :func:`track_deviations` measures at once.
DEVIATION_ROWS = 1 << 16


def _group_deviations(values: np.ndarray, counts: np.ndarray, rotation: bool) -> np.ndarray:
    """:func:`track_deviations` of the tracks ``counts (n,)`` whose keys are ``values (K, C)``."""
    out = np.zeros(counts.shape)
    keyed = counts > 0
    if not keyed.any():
        return out
    comps = np.asarray(values, dtype=np.float64).T                     # (C, K)
    starts = (np.cumsum(counts) - counts)[keyed]
    first = np.repeat(comps[:, starts], counts[keyed], axis=1)          # each row's track's first value
    if rotation:
        first *= np.where(_dot(comps, first) < 0.0, -1.0, 1.0)          # sign-aligned, as _deviation
    chord = np.sqrt(np.maximum.reduceat(_sum_sq(comps - first), starts))
    out[keyed] = _chord_angle(chord) if rotation else chord
    return out


# --- world poses ---------------------------------------------------------------------------
#
# A pose is stored as the columns of each joint's 3×4 affine matrix: ``(S, 4, 3, F)``, column k of
# joint s at ``[s, k]`` (k = 0..2 the 3×3 part's columns, k = 3 the position), rows, frames. Then
# ``W = P @ M`` reads ``W[:, k] = Σ_m M[m, k] · P[:, m]`` (+ ``P[:, 3]`` for k = 3): for a joint whose
# local M is constant, all its frames are one small matrix product ``M.T @ P.reshape(4, 3F)``.

def local_columns(translation: np.ndarray, rotation: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """Local affine columns ``(..., 4, 3, F)`` of TRS given component-major: translation ``(3, ..., F)``,
    rotation ``(4, ..., F)`` (xyzw, any nonzero length), scale ``(3, ..., F)``. Column k < 3 is
    ``R[:, k] · s[k]``, column 3 the translation."""
    out = np.empty(translation.shape[1:-1] + (4, 3) + translation.shape[-1:])
    _linear_columns(rotation, scale, out)
    for m in range(3):
        out[..., 3, m, :] = translation[m]
    return out


def _linear_columns(rotation: np.ndarray, scale: np.ndarray, out: np.ndarray) -> None:
    """Columns 0..2 of :func:`local_columns` (``R · diag(s)``) written into ``out (..., 4, 3, F)``.

    The nine products of quaternion components that R's entries share are formed once; each
    entry is then computed straight into its slot."""
    x, y, z, w = rotation
    k = 2.0 / _sum_sq(rotation)  # the same matrix for any nonzero length of q
    xs, ys, zs = x * k, y * k, z * k
    xx, yy, zz, xy, xz, yz, wx, wy, wz = x * xs, y * ys, z * zs, x * ys, x * zs, y * zs, w * xs, w * ys, w * zs
    # R[row, col] = p ± q, or 1 − (p + q) on the diagonal
    entries = {(0, 0): (yy, zz, 0), (0, 1): (xy, wz, -1), (0, 2): (xz, wy, 1),
               (1, 0): (xy, wz, 1), (1, 1): (xx, zz, 0), (1, 2): (yz, wx, -1),
               (2, 0): (xz, wy, -1), (2, 1): (yz, wx, 1), (2, 2): (xx, yy, 0)}
    for (row, col), (first, second, sign) in entries.items():
        slot = out[..., col, row, :]
        if sign < 0:
            np.subtract(first, second, out=slot)
        else:
            np.add(first, second, out=slot)
        if sign == 0:
            np.subtract(1.0, slot, out=slot)
        slot *= scale[col]


@dataclass(frozen=True)
class Hierarchy:
    """A skeleton in level order, for one chunk: joints sorted by depth; within a depth the still
    joints (no track moves) first, grouped by parent, then the moving ones. So every depth's
    still joints are runs of siblings and its moving joints one slice.

    ``order (S,)``: the original index of each level-order joint; ``parents (S,)``: level-order
    parents (-1 for roots); ``levels``: per depth ``(start, mid, end, m)``: still joints at
    ``start:mid``, moving ones at ``mid:end``, which are moving joints ``m : m + end - mid`` of
    ``moving (M,)`` (their original indices, in level order); ``runs``: per depth, the
    runs of still siblings ``(a, b, parent)``: joints ``a:b`` share the level-order parent;
    ``moving_runs``: per depth, its moving joints as runs ``(a, b, parent, step)`` whose parents are
    a slice of the level order: ``parent`` for all (step 0), or ``parent, parent + 1, …`` (step 1).
    """

    order: np.ndarray
    parents: np.ndarray
    levels: tuple[tuple[int, int, int, int], ...]
    moving: np.ndarray
    runs: tuple[tuple[tuple[int, int, int], ...], ...]
    moving_runs: tuple[tuple[tuple[int, int, int, int], ...], ...]

    @classmethod
    def of(cls, parents: np.ndarray, moving: np.ndarray) -> "Hierarchy":
        """``parents (S,)`` (parents before children), ``moving (S,)`` bool: joints with a moving track.
        The blocks of a bake share their skeleton and mostly which joints move: the last few
        hierarchies are kept (they are small, and never modified)."""
        parents = np.asarray(parents, dtype=np.int64)
        moving = np.asarray(moving, dtype=bool)
        return _hierarchy(parents.tobytes(), moving.tobytes())

    @classmethod
    def _build(cls, parents: np.ndarray, moving: np.ndarray) -> "Hierarchy":
        d = depth(parents)
        order = np.lexsort((parents, moving, d))
        rank = np.empty_like(order)
        rank[order] = np.arange(order.size)
        up = parents[order]
        level_parents = np.where(up >= 0, rank[np.maximum(up, 0)], -1)
        levels, m = [], 0
        sorted_depth, sorted_moving = d[order], moving[order]
        for level in range(1, int(d.max(initial=0)) + 1):
            start, end = np.searchsorted(sorted_depth, [level, level + 1])
            mid = start + int(np.count_nonzero(~sorted_moving[start:end]))
            levels.append((int(start), int(mid), int(end), m))
            m += int(end - mid)
        runs = tuple(_sibling_runs(level_parents, start, mid) for start, mid, _, _ in levels)
        moving_runs = tuple(_parent_slices(level_parents, mid, end) for _, mid, end, _ in levels)
        return cls(order, level_parents, tuple(levels), order[sorted_moving], runs, moving_runs)


def _sibling_runs(parents: np.ndarray, start: int, stop: int) -> tuple[tuple[int, int, int], ...]:
    """``(a, b, parent)`` for each run of joints ``a:b`` within ``start:stop`` sharing a parent, in
    level-order ``parents (S,)``."""
    up = parents[start:stop]
    if up.size == 0:
        return ()
    cuts = np.flatnonzero(up[1:] != up[:-1]) + 1
    bounds = np.concatenate([[0], cuts, [up.size]])
    return tuple((start + int(a), start + int(b), int(up[a])) for a, b in zip(bounds[:-1], bounds[1:]))


def _parent_slices(parents: np.ndarray, start: int, stop: int) -> tuple[tuple[int, int, int, int], ...]:
    """``(a, b, parent, step)`` for runs of joints ``a:b`` within ``start:stop`` whose level-order
    ``parents (S,)`` are one joint (step 0) or consecutive joints from ``parent`` (step 1), taken
    greedily from the first joint: their parents' poses are then a view, not a gather."""
    up = parents[start:stop].tolist()
    runs, i = [], 0
    while i < len(up):
        j = i + 1
        step = 1 if j < len(up) and up[j] == up[i] + 1 else 0
        while j < len(up) and up[j] == up[j - 1] + step:
            j += 1
        runs.append((start + i, start + j, up[i], step))
        i = j
    return tuple(runs)


@functools.lru_cache(maxsize=8)
def _hierarchy(parents: bytes, moving: bytes) -> Hierarchy:
    """:meth:`Hierarchy.of` from the bytes of ``parents`` (int64) and ``moving`` (bool)."""
    return Hierarchy._build(np.frombuffer(parents, dtype=np.int64), np.frombuffer(moving, dtype=bool))


def compose_world(hierarchy: Hierarchy, still: np.ndarray, moving: np.ndarray) -> np.ndarray:
    """World affine columns ``(S, 4, 3, F)`` (level order) from local ones: ``still (S, 4, 4)`` the
    constant local 4×4 matrices (level order; only the still joints' are read), ``moving
    (M, 4, 3, F)`` the local columns of ``hierarchy.moving``. ``W = W_parent @ M_local`` one depth
    at a time: a run of still siblings is one matrix product over all frames, the moving joints of a
    depth a few batched multiply-adds (one per run of :attr:`Hierarchy.moving_runs`)."""
    s, frames = hierarchy.order.size, moving.shape[-1]
    world = np.empty((s, 4, 3, frames))
    for (start, mid, end, m), runs, moving_runs in zip(hierarchy.levels, hierarchy.runs, hierarchy.moving_runs):
        for a, b, p in runs:
            if p < 0:  # still roots: world = local
                world[a:b] = np.swapaxes(still[a:b, :3], 1, 2)[..., None]
                continue
            n = b - a
            # W columns (n·4, 3F) = stacked M.T (n·4, 4) @ P columns (4, 3F)
            np.matmul(np.swapaxes(still[a:b], 1, 2).reshape(4 * n, 4), world[p].reshape(4, 3 * frames),
                      out=world[a:b].reshape(4 * n, 3 * frames))
        for a, b, p, step in moving_runs:
            local = moving[m + a - mid:m + b - mid]
            if p < 0:  # moving roots
                world[a:b] = local
                continue
            parent = world[p:p + (b - a if step else 1)]  # (n | 1, 4, 3, F), a view
            out = world[a:b]
            # W[:, k] = Σ_j M[j, k] · P[:, j] (+ P[:, 3] for k = 3): one pass, no temporaries
            np.einsum("njif,nkjf->nkif", np.broadcast_to(parent[:, :3], (b - a, 3, 3, frames)), local, out=out)
            out[:, 3] += parent[:, 3]
    return world


def still_locals(translation: np.ndarray, rotation: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """Local 4×4 matrices ``(S, 4, 4)`` from one frame of TRS ``(S, 3|4|3)``."""
    cols = local_columns(translation.T[..., None], rotation.T[..., None], scale.T[..., None])[..., 0]
    out = np.zeros((translation.shape[0], 4, 4))
    out[:, :3] = np.swapaxes(cols, 1, 2)
    out[:, 3, 3] = 1.0
    return out


def world_miss(exact: np.ndarray, approx: np.ndarray, extent: np.ndarray) -> tuple[float, float]:
    """Largest distance (metres) between two world poses ``(S, 4, 3, F)``: at the joints, and at the
    probe points ``extent (S,)`` (level order) metres along each joint's local X, Y and Z — the
    skinned vertices a joint carries: a leaf's rotation moves them though it moves no joint.
    ``approx`` is used as scratch (overwritten)."""
    delta = np.subtract(approx, exact, out=approx)
    d_pos = delta[:, 3]                                             # (S, 3, F)
    joint = float(np.einsum("sif,sif->sf", d_pos, d_pos).max(initial=0.0))
    if not extent.any():  # every probe is at its joint
        return float(np.sqrt(joint)), float(np.sqrt(joint))
    # probe k of joint s is its position + extent · column k
    d_probe = delta[:, :3]
    d_probe *= extent[:, None, None, None]
    d_probe += d_pos[:, None]
    probe = float(np.einsum("skif,skif->skf", d_probe, d_probe).max(initial=0.0))
    return float(np.sqrt(joint)), float(np.sqrt(probe))


def reach(position: np.ndarray, parents: np.ndarray) -> np.ndarray:
    """(S,) the farthest any descendant of each joint gets from it over the frames (metres), from
    world positions ``(S, 3, F)`` (parents before children)."""
    s = position.shape[0]
    child = np.flatnonzero(parents >= 0)
    first = s - child.size  # roots first (as in level order): the children are a slice, read as a view
    bone = position[parents[child]]
    np.subtract(position[first:] if child.size and child[0] == first else position[child], bone, out=bone)
    length = np.zeros(s)
    length[child] = np.sqrt(np.einsum("sif,sif->sf", bone, bone).max(axis=1, initial=0.0))
    result = [0.0] * s
    up, length = parents.tolist(), length.tolist()  # Python floats: a loop over joints stays cheap
    for j in range(s - 1, -1, -1):  # children after parents: walk up from the leaves
        p = up[j]
        if p >= 0:
            result[p] = max(result[p], length[j] + result[j])
    return np.array(result)


def depth(parents: np.ndarray) -> np.ndarray:
    """(S,) 1 for roots, the parent's depth + 1 below it (parents before children)."""
    d = np.ones(len(parents), dtype=np.int64)
    for j, p in enumerate(parents):
        if p >= 0:
            d[j] = d[p] + 1
    return d


# --- one chunk of a bake ----------------------------------------------------------------------

@dataclass(frozen=True)
class KeptTracks:
    """The kept keys of one kind (translation, rotation or scale) of every joint, joint after joint:
    frame indices ``frames (K,)`` into the chunk, values ``(K, C)``, and each joint's key count
    ``counts (S,)``."""

    frames: np.ndarray
    values: np.ndarray
    counts: np.ndarray

    def split(self) -> list[ReducedTrack]:
        """One :class:`ReducedTrack` per joint (views of the arrays): the per-joint form of
        :class:`ReductionResult`'s ``translation``, ``rotation`` and ``scale``."""
        ends = np.cumsum(self.counts).tolist()
        return [ReducedTrack(self.frames[a:b], self.values[a:b]) for a, b in zip([0] + ends[:-1], ends)]


@dataclass(frozen=True)
class ReductionResult:
    """Kept keys of one chunk, the largest world error and the key counts.

    Two views of the same keys: ``kept``, one :class:`KeptTracks` per kind (translation, rotation,
    scale), every joint's keys end to end (what the bake reads, one array per kind); and the
    public per-joint lists ``translation``, ``rotation`` and ``scale`` (:class:`ReducedTrack` views
    of those arrays, made on first use), for callers of :func:`reduce_pose_tracks` that read the
    tracks joint by joint."""

    kept: tuple[KeptTracks, KeptTracks, KeptTracks]
    max_world_error: float
    keys_before: int
    keys_after: int

    @functools.cached_property
    def translation(self) -> list[ReducedTrack]:
        """Per joint: the kept translation keys, frames and values ``(K, 3)``."""
        return self.kept[0].split()

    @functools.cached_property
    def rotation(self) -> list[ReducedTrack]:
        """Per joint: the kept rotation keys, frames and unit quaternions ``(K, 4)`` xyzw."""
        return self.kept[1].split()

    @functools.cached_property
    def scale(self) -> list[ReducedTrack]:
        """Per joint: the kept scale keys, frames and values ``(K, 3)``."""
        return self.kept[2].split()


class _Chunk:
    """One chunk's local TRS: the constant local matrices of every joint (its first frame),
    component-major tracks ``(C, M, F)`` of the M joints with a moving track, and which of those
    tracks move. Built from component-major tracks ``(C, S, F)`` of every joint."""

    def __init__(self, translation, rotation, scale, parents):
        kinds = (translation, rotation, scale)
        self.spreads = [_spread(v, rot) for v, rot in zip(kinds, (False, True, False))]
        moving = np.zeros(translation.shape[1], dtype=bool)
        for dev in self.spreads:
            moving |= dev > CONSTANT_EPS
        self.hierarchy = h = Hierarchy.of(parents, moving)
        self.still = still_locals(*(v[:, h.order, 0].T for v in kinds))
        self.tracks = [np.take(v, h.moving, axis=1) for v in kinds]
        #: per kind, which of the M moving joints move in it (indices into ``hierarchy.moving``)
        self.moves = [np.flatnonzero(dev[h.moving] > CONSTANT_EPS) for dev in self.spreads]
        self.frames = translation.shape[-1]

    def world(self, local: np.ndarray | None = None) -> np.ndarray:
        """World pose ``(S, 4, 3, F)`` of the bake, or of the moving joints' local columns ``local``."""
        return compose_world(self.hierarchy, self.still, local_columns(*self.tracks) if local is None else local)

    def played(self, masks: list[np.ndarray]) -> np.ndarray:
        """Local columns ``(M, 4, 3, F)`` of the moving joints as glTF plays back the kept keys
        ``masks`` ((S, F) per kind, original joint order): the tracks that move interpolated, the
        constant ones as they are (a key plays its own value, so only the frames between keys
        are recomputed)."""
        joints = self.hierarchy.moving
        tracks = []
        for values, moves, mask, rot in zip(self.tracks, self.moves, masks, (False, True, False)):
            if moves.size:
                values = values.copy()
                # the tracks that move, end to end: the copy itself when every moving joint moves in
                # this kind, else gathered from it and written back
                part = values if moves.size == joints.size else np.take(values, moves, axis=1)
                _play_in_place(part.reshape(part.shape[0], -1), mask[joints[moves]].reshape(-1), rot)
                if part is not values:
                    values[:, moves] = part
            tracks.append(values)
        return local_columns(*tracks)

    def search(self, budgets) -> list[np.ndarray]:
        """Key masks ``(S, F)`` (original joint order) of translation, rotation and scale for
        per-joint budgets ``(S,)`` (original order): the moving tracks searched, the others keyed
        at their ends."""
        s = self.spreads[0].size
        masks = []
        for tracks, moves, dev, budget, rot in zip(self.tracks, self.moves, self.spreads, budgets,
                                                    (False, True, False)):
            mask = np.zeros((s, self.frames), dtype=bool)
            mask[:, 0] = True
            mask[:, -1] = True
            joints = self.hierarchy.moving[moves]
            mask[joints] = _keys(tracks, budget[joints], dev[joints], rot, rows=moves)
            masks.append(mask)
        return masks


def reduce_pose_tracks(translation: np.ndarray, rotation: np.ndarray, scale: np.ndarray, parents: np.ndarray,
                       tolerance: float, extent: np.ndarray | None = None,
                       vertex_tolerance: float | None = None) -> ReductionResult:
    """:func:`reduce_pose_components` of frames-first tracks: translation ``(F, S, 3)``, rotation
    ``(F, S, 4)``, scale ``(F, S, 3)``."""
    return reduce_pose_components(*(np.asarray(v, dtype=np.float64).transpose(2, 1, 0)
                                    for v in (translation, rotation, scale)),
                                  parents, tolerance, extent, vertex_tolerance)


def reduce_pose_components(translation: np.ndarray, rotation: np.ndarray, scale: np.ndarray, parents: np.ndarray,
                           tolerance: float, extent: np.ndarray | None = None,
                           vertex_tolerance: float | None = None, world: np.ndarray | None = None) -> ReductionResult:
    """Reduce one chunk of baked local TRS, component-major: translation ``(3, S, F)``, rotation
    ``(4, S, F)`` (unit, sign-continuous), scale ``(3, S, F)``, so every joint's world position stays within
    ``tolerance`` metres of the bake, and probe points at ``extent (S,)`` metres from each joint (how
    far the vertices it skins reach; see :func:`world_miss`) within ``vertex_tolerance`` (default
    :data:`VERTEX_TOLERANCE_FACTOR` × ``tolerance``), verified over every frame. ``tolerance <= 0``
    keeps every frame.

    ``world (3, 4, S, F)``: the world pose these locals compose to, as components (``world[i, j, s]``
    entry (i, j) of joint s's world, rows 0..2), when the caller has it (the bake does: the
    world its locals were solved to give an engine); by default it is composed from them.

    Constant tracks (within :data:`CONSTANT_EPS`) keep their first and last key and are checked as
    their first value: what they play back differs from it by at most that (nanometres at a joint's
    reach).
    """
    s, f = translation.shape[1:]
    if tolerance <= 0 or f <= 2:
        masks = [np.ones((s, f), dtype=bool)] * 3
        return _result(translation, rotation, scale, masks, 0.0)
    extent = np.zeros(s) if extent is None else np.asarray(extent, dtype=np.float64)
    vertex_tolerance = VERTEX_TOLERANCE_FACTOR * tolerance if vertex_tolerance is None else vertex_tolerance
    chunk = _Chunk(translation, rotation, scale, parents)
    h = chunk.hierarchy
    exact = chunk.world() if world is None else _level_order(world, h.order)
    joint_arm = np.empty(s)
    joint_arm[h.order] = np.maximum(reach(exact[:, 3], h.parents), 1e-3)
    vertex_arm = np.maximum(extent, 1e-3)
    floor = tolerance / (3.0 * len(h.levels))  # this budget always passes: errors add up along chains
    budget = tolerance * START
    while True:
        if budget < floor / 4:  # numerical corner: keep every frame
            masks = [np.ones((s, f), dtype=bool)] * 3
            error = 0.0
            break
        turn = np.minimum(budget / joint_arm, budget * (vertex_tolerance / tolerance) / vertex_arm)
        masks = chunk.search((np.full(s, budget), turn, turn))
        error, vertex_error = world_miss(exact, chunk.world(chunk.played(masks)), extent[h.order])
        if error <= tolerance and vertex_error <= vertex_tolerance:
            break
        budget /= 3.0  # too loose for this motion: tighten and search again
    return _result(translation, rotation, scale, masks, error)


def _level_order(world: np.ndarray, order: np.ndarray) -> np.ndarray:
    """World pose ``(S, 4, 3, F)`` in level ``order (S,)`` from components ``(3, 4, S, F)``: a joint's
    twelve rows at a time (contiguous runs; twice as fast as one gather over the strided view)."""
    columns = world.transpose(2, 1, 0, 3)
    out = np.empty(columns.shape)
    for level_index, joint in enumerate(order.tolist()):
        out[level_index] = columns[joint]
    return out


def _result(translation, rotation, scale, masks, error) -> ReductionResult:
    """The kept keys of masks ``(S, F)``."""
    def tracks(values, mask):
        at = np.flatnonzero(mask)                                         # joint after joint
        kept = np.take(values.reshape(values.shape[0], -1), at, axis=1).T  # (K, C): one gather
        return KeptTracks(at % mask.shape[1], kept, np.count_nonzero(mask, axis=1))

    s, f = translation.shape[1:]
    kinds = (tracks(translation, masks[0]), tracks(rotation, masks[1]), tracks(scale, masks[2]))
    return ReductionResult(kinds, error, 3 * f * s, sum(int(kind.frames.size) for kind in kinds))
