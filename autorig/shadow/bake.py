"""Baking: the rig evaluated over a clip, followed by the shadow skeleton, as local TRS keys.

For each chunk of frames, one batched graph evaluation gives every deform
joint's world matrix ``(F, 4, 4)``; the chunk is then baked block by block
(:data:`BAKE_BLOCK` frames): each shadow joint takes its rig joint's world
(times its offset, for tips), as components ``(3, 4, S, B)``
(:func:`shadow_world_components`). Locals are solved top-down, one hierarchy
depth at a time (:func:`engine_locals_components`): a joint's local is
``inv(W_parent_engine) @ W`` decomposed into translation, rotation (unit
quaternions, sign-continuous across frames and chunks, no Euler angles) and
scale, where ``W_parent_engine`` is what an engine composes from the TRS already
written for the parent, not the rig's parent world. So every joint's world
position is exact, and a shear that TRS cannot hold (a parent with non-uniform
scale and a rotated child) changes only that joint's own 3×3: its children
compensate at the next depth. The dropped shear is measured in the world, at
the joint's skin extent (how far its skinned vertices reach); above
:data:`SHEAR_SHARE` of the vertex tolerance it is a :class:`BakeError` naming
the joint, the frame, the error and the fix. (With ``shadow.scale: leaf`` or
``flatten``, the default skeletons, no local needs shear.) Keys are then reduced with a world-space error
bound (``autorig.anim.reduce``) block by block, so memory is flat in the
clip's length (but for the keys kept). Each step has a frames-first form for
callers and tests (:func:`shadow_world`, :func:`local_trs`, :func:`engine_locals`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from autorig.anim.reduce import (CONSTANT_EPS, VERTEX_TOLERANCE_FACTOR, KeptTracks, depth, reduce_keys,
                                 reduce_pose_components, track_deviations)
from autorig.errors import BakeError, Location
from autorig.math import decompose, inverse3, quat_from_matrix
from autorig.shadow.skeleton import rotation_components

#: Frames per graph evaluation, at most (:func:`chunk_frames` splits a clip evenly). Each evaluation
#: costs tens of ms of per-node Python work whatever its length, so fewer is faster: 10,240 bakes the
#: 10,000-frame walk in one evaluation, which also gives the root heading (no pass of its own). The
#: graph holds ~12 kB per frame while it runs and its joint worlds (8.4 kB per frame) stay alive
#: while the chunk's blocks are baked: peak (tracemalloc) ~130 MB at 10,000 frames, ~220 MB at
#: 100,000 with the kept keys (~80 MB there) and the clip's curves counted (6,144: 88 and 204 MB).
BAKE_CHUNK = 10240
#: Frames per block: the unit in which a chunk's locals are solved and their keys reduced (a block's
#: first and last frames are keys, which is all it changes in the output). A block's working set is
#: ~45 kB per frame (components, locals, the reduction's tracks and world check); the time per frame is
#: the same from 1,024 to 4,096 frames (numpy's per-call cost is amortised by then, and bigger blocks
#: leave the cache), so the smallest of those: 1,024 (10,000 frames in chunks of 6,144: 95 MB peak; 2,048: 141 MB).
BAKE_BLOCK = 1024
#: Share of the vertex tolerance (:data:`~autorig.anim.reduce.VERTEX_TOLERANCE_FACTOR` × the bake
#: tolerance, 1 mm by default) that shear dropped from a local may cost at the joint's skin extent;
#: key reduction's vertex budget gets the rest (see :func:`bake_clip`). Joint positions get the whole
#: tolerance: the dropped shear moves no joint.
SHEAR_SHARE = 0.5
#: Floor of that budget, metres: what a bake with tolerance 0 still accepts (a micrometre, below the
#: float32 step of a position a few metres from the origin, as the file stores it).
SHEAR_FLOOR = 1e-6
#: Shear (relative to scale) at most this is rounding: :func:`engine_locals` treats the local as plain TRS.
SHEAR_NONE = 1e-12
#: Skin extent (metres) assumed for a joint with nothing to measure it by (no mesh, a bone of length 0,
#: no skinned vertices), where the bake checks the shear it drops.
MIN_EXTENT = 0.01
#: A parent whose 3×3 is this close to orthonormal (|AᵀA − I|) on every frame is inverted by a transpose.
RIGID_TOLERANCE = 1e-12
#: Frames per pass of :func:`local_trs_components`: bounds its temporaries (~0.6 MB each for 75 joints).
#: On the biped a whole 1,024-frame bake block in one pass was ~20% faster than passes of 128 frames
#: (fewer numpy calls; the temporaries still fit the 1 MB L2 cache).
LOCAL_BLOCK = 1024
#: Below this, a scale or a divisor counts as zero (as in autorig.math).
_EPS = 1e-12
#: Seconds of the smoothed root heading's window for a clip that does not loop (``root_motion_window: cycle``).
CYCLE_FALLBACK_WINDOW = 1.0


@dataclass
class Track:
    """Kept keys of one channel: frame numbers (K,) and values (K, C)."""

    frames: np.ndarray
    values: np.ndarray


@dataclass
class BakedClip:
    """One clip baked onto the shadow skeleton.

    ``translation[s]``, ``rotation[s]`` (xyzw), ``scale[s]``: keyed tracks per shadow joint;
    ``morph``: one track of all blend shape weights (values (K, M)) or None.
    """

    name: str
    fps: float
    first_frame: int
    frame_count: int
    translation: list[Track]
    rotation: list[Track]
    scale: list[Track]
    morph: Track | None
    max_world_error: float
    keys_full: int
    keys_kept: int
    notes: list[str] = field(default_factory=list)
    loop: bool = False  # the clip is a cycle (its last frame is its first)
    #: metres the shear dropped from locals moves skinned vertices at most (at the joint's skin
    #: extent; joint positions are exact), and where: shadow joint name and frame number
    max_shear_error: float = 0.0
    shear_at: tuple[str, int] | None = None

    def seconds(self, frames: np.ndarray) -> np.ndarray:
        return (np.asarray(frames, dtype=np.float64) - self.first_frame) / self.fps


def hips_heading(hips_world: np.ndarray, hips_rest: np.ndarray) -> np.ndarray:
    """(F,) the hips' heading in radians: their turn about +Y since rest.

    The direction the character faced at rest (+Z, glTF's forward) carried by the hips' rotation
    since rest, projected on the ground; 0 where that direction is vertical.
    """
    delta_rot = hips_world[..., :3, :3] @ hips_rest[:3, :3].T
    forward = delta_rot[..., :, 2]  # rest +Z carried by the hips
    heading = np.arctan2(forward[..., 0], forward[..., 2])
    return np.where(np.hypot(forward[..., 0], forward[..., 2]) > 1e-9, heading, 0.0)


def root_motion_world(hips_world: np.ndarray, hips_rest: np.ndarray,
                      heading: np.ndarray | None = None) -> np.ndarray:
    """(F, 4, 4) root matrices carrying the hips' ground-plane translation and a heading.

    The root moves by the hips' displacement from rest projected on the ground (Y = 0) and
    turns about +Y by ``heading (F,)`` radians, by default the hips' own (:func:`hips_heading`).
    """
    if heading is None:
        heading = hips_heading(hips_world, hips_rest)
    c, s = np.cos(heading), np.sin(heading)
    m = np.zeros(hips_world.shape[:-2] + (4, 4))
    m[..., 0, 0], m[..., 0, 2], m[..., 2, 0], m[..., 2, 2] = c, s, -s, c
    m[..., 1, 1] = m[..., 3, 3] = 1.0
    m[..., 0, 3] = hips_world[..., 0, 3] - hips_rest[0, 3]
    m[..., 2, 3] = hips_world[..., 2, 3] - hips_rest[2, 3]
    return m


def smooth_heading(heading: np.ndarray, window: float, loop: bool) -> np.ndarray:
    """Centred moving average ``(N,)`` of a heading track ``heading (N,)`` radians over ``window`` frames.

    The track is unwrapped first (no 360° jumps). A box ``window`` frames wide centred on each
    frame; the two outermost samples it reaches count by the fraction of them it covers, so a
    window of exactly one period cancels a periodic sway. Beyond the ends, a looping clip
    (period N − 1 frames: its last frame is its first) repeats its cycle carrying the cycle's
    net turn, so the smoothed track loops too; another clip is reflected oddly about its end
    frames, which keeps its first and last headings and any steady turn. One pass of cumulative
    sums over the whole track.
    """
    h = np.unwrap(np.asarray(heading, dtype=np.float64))
    n = len(h)
    half = 0.5 * window
    reach = int(np.ceil(half - 0.5))  # samples the box reaches on each side
    if n < 2 or reach <= 0:
        return h
    edge = half - (reach - 0.5)  # weight (0, 1] of the outermost samples
    if loop:
        period = n - 1
        i = np.arange(-reach, n + reach)
        extended = h[i % period] + (i // period) * (h[-1] - h[0])
    else:
        if reach > n - 1:
            reach, edge = n - 1, 1.0
        extended = np.concatenate([2.0 * h[0] - h[reach:0:-1], h, 2.0 * h[-1] - h[-2:-reach - 2:-1]])
    total = np.concatenate([[0.0], np.cumsum(extended)])
    k = np.arange(n)  # frame k sits at extended[k + reach]
    inner = total[k + 2 * reach] - total[k + 1]
    outer = extended[k] + extended[k + 2 * reach]
    return (inner + edge * outer) / (2 * reach - 1 + 2 * edge)


def heading_window_frames(shadow, clip) -> float:
    """The smoothed heading's window in frames: ``shadow.root_window`` seconds, or one cycle of a
    looping clip (:data:`CYCLE_FALLBACK_WINDOW` seconds for a clip that does not loop)."""
    if shadow.root_window == "cycle":
        if clip.loop:
            return float(clip.frames[1] - clip.frames[0])
        return CYCLE_FALLBACK_WINDOW * clip.fps
    return float(shadow.root_window) * clip.fps


def root_heading_track(rig, shadow, clip, *, chunk: int = BAKE_CHUNK, sampler=None,
                       hips_world: np.ndarray | None = None) -> np.ndarray | None:
    """(N,) the root motion joint's heading in radians at every frame of ``clip``, or None where it
    simply follows the hips frame by frame (``root_motion_heading: hips``, or no root motion).

    ``smoothed`` needs the whole clip before the first chunk is baked: the hips' world matrix
    alone is evaluated over the clip, chunk by chunk, from only the channels it depends on (a
    small part of the graph), and its heading smoothed in one pass (:func:`smooth_heading`).
    ``none``: zeros. ``sampler``: the clip's ``autorig.anim.clip.ClipSampler`` if the caller has
    one (its curves are reused, not rebuilt). ``hips_world``: the hips' world over the whole clip,
    ``(N, 4, 4)`` or a constant ``(4, 4)``, if the caller has evaluated it (nothing is evaluated).
    """
    if shadow.root_motion is None or shadow.hips is None or shadow.root_heading == "hips":
        return None
    frames_all = clip.frame_numbers()
    if shadow.root_heading == "none":
        return np.zeros(len(frames_all))
    rest = rig.rest.world[shadow.hips]
    if hips_world is not None:
        heading = hips_heading(np.broadcast_to(hips_world, frames_all.shape + (4, 4)), rest)
        return smooth_heading(heading, heading_window_frames(shadow, clip), clip.loop)
    from autorig.anim.clip import ClipSampler

    hips = rig.deform_joints[shadow.hips]
    upstream = _upstream_nodes(rig.graph, hips)
    if sampler is None:  # curves for only the channels that reach the hips
        used = {name: keyed for name, keyed in clip.channels.items()
                if rig.channels[name].plug.split(".", 1)[0] in upstream}
        sample = ClipSampler(clip.model_copy(update={"channels": used}), rig.channels)
    else:
        sample = sampler.restricted(lambda plug: plug.split(".", 1)[0] in upstream)
    plug = f"{hips}.worldMatrix"
    heading = np.empty(len(frames_all))
    for start in range(0, len(frames_all), chunk):
        frames = frames_all[start:start + chunk]
        inputs = sample(frames)
        inputs["time1.outTime"] = frames
        hips_world = np.broadcast_to(rig.graph.evaluate([plug], inputs)[plug], frames.shape + (4, 4))
        heading[start:start + len(frames)] = hips_heading(hips_world, rest)
    return smooth_heading(heading, heading_window_frames(shadow, clip), clip.loop)


def _upstream_nodes(graph, node: str) -> set[str]:
    """Names of ``node`` and of every node with a connection path into it (the part of the graph
    its outputs can depend on; node-level, so a superset of what one plug needs)."""
    into: dict[str, set[str]] = {}
    for src, dst in graph.connections():
        into.setdefault(dst.split(".", 1)[0], set()).add(src.split(".", 1)[0])
    seen, todo = {node}, [node]
    while todo:
        for src in into.get(todo.pop(), ()):
            if src not in seen:
                seen.add(src)
                todo.append(src)
    return seen


def shadow_world(rig_world: np.ndarray, shadow, rig_rest_world: np.ndarray,
                 root_heading: np.ndarray | None = None) -> np.ndarray:
    """(F, S, 4, 4) shadow joint world matrices from the rig's deform joints ``(F, J, 4, 4)``: the
    frames-first form of :func:`shadow_world_components`."""
    joint_world = [rig_world[:, j] for j in range(rig_world.shape[1])]
    return worlds_from_components(shadow_world_components(joint_world, len(rig_world), shadow, rig_rest_world,
                                                            root_heading))


def shadow_world_components(joint_world, frames: int, shadow, rig_rest_world: np.ndarray,
                            root_heading: np.ndarray | None = None) -> np.ndarray:
    """Components ``(3, 4, S, F)`` of the shadow joints' world matrices: ``w[i, j, s]`` is entry
    ``(i, j)`` of joint s's world over the frames (rows 0..2; the bottom row is 0 0 0 1).

    ``joint_world[j]``: the rig's deform joint j's world, ``(F, 4, 4)`` or a constant ``(4, 4)``
    (as the graph returns it), ``frames`` = F. Each shadow joint takes its rig joint's world
    (times its offset, for tips; without scale for ``shadow.scale: leaf``); the joints the shadow
    skeleton adds are fixed at the origin, except the root motion joint.
    ``root_heading (F,)``: the root motion joint's heading at these frames, from
    :func:`root_heading_track` (which needs the whole clip); None: the hips' heading at these
    frames (``root_motion_heading: none``: no turn).
    """
    src = shadow.source
    w = np.empty((3, 4, shadow.count, frames))
    for joint, j in enumerate(src):  # one transposing copy per joint: the bake's layout from the graph's
        if j < 0:
            w[:, :, joint] = _IDENTITY_ROWS
        else:
            m = joint_world[j]
            w[:, :, joint] = m[:3, :, None] if m.ndim == 2 else m[:, :3, :].transpose(1, 2, 0)
    tips = np.flatnonzero((src >= 0) & np.any(shadow.offset != np.eye(4), axis=(-2, -1)))
    if len(tips):
        w[:, :, tips] = _times(w[:, :, tips], shadow.offset[tips, :3, :].transpose(1, 2, 0)[..., None])
    if shadow.unscaled is not None:  # shadow.scale: leaf: these follow their rig joint without its scale
        unscaled = np.flatnonzero(shadow.unscaled)
        w[:, :3, unscaled] = rotation_components(w[:, :, unscaled])
    if shadow.root_motion is not None and shadow.hips is not None:
        if root_heading is None and shadow.root_heading == "none":
            root_heading = np.zeros(frames)
        hips = np.broadcast_to(joint_world[shadow.hips], (frames, 4, 4))
        root = root_motion_world(hips, rig_rest_world[shadow.hips], root_heading)
        w[:, :, shadow.root_motion] = root[:, :3, :].transpose(1, 2, 0)
    return w


#: Components (3, 4, 1) of the identity matrix's rows 0..2, broadcast over the frames.
_IDENTITY_ROWS = np.eye(4)[:3, :, None]


def worlds_from_components(w: np.ndarray) -> np.ndarray:
    """Matrices ``(F, S, 4, 4)`` from components ``w (3, 4, S, F)`` (see :func:`shadow_world_components`)."""
    m = np.zeros(w.shape[3:1:-1] + (4, 4))
    m[..., :3, :] = w.transpose(3, 2, 0, 1)
    m[..., 3, 3] = 1.0
    return m


def world_components(world: np.ndarray) -> np.ndarray:
    """Components ``(3, 4, S, F)`` of matrices ``world (F, S, 4, 4)`` (rows 0..2)."""
    return np.ascontiguousarray(world[..., :3, :].transpose(2, 3, 1, 0))


def local_trs(world: np.ndarray, parents: np.ndarray):
    """Local translation (F, S, 3), rotation (F, S, 4) xyzw, scale (F, S, 3) and shear (F, S, 3) of
    ``world (F, S, 4, 4)``: the frames-first form of :func:`local_trs_components`."""
    return tuple(part.transpose(2, 1, 0) for part in local_trs_components(world_components(world), parents))


def local_trs_components(w: np.ndarray, parents: np.ndarray):
    """Local translation (3, S, F), rotation (4, S, F) xyzw, scale (3, S, F) and shear (3, S, F).

    ``local = inv(W_parent) @ W`` for every joint and frame of the world components ``w (3, 4, S, F)``
    (:func:`shadow_world_components`), decomposed as :func:`autorig.math.decompose` does
    (``T @ R @ SH @ S``, proper rotation, a mirror on Z) with the rotation straight to a quaternion
    (Shepperd, as :func:`autorig.math.quat_from_matrix`, and with its sign). Component arithmetic,
    :data:`LOCAL_BLOCK` frames at a time so that the temporaries stay in cache.

    Every world is decomposed once. Where the parent's world is rigid (no scale or shear, within
    :data:`RIGID_TOLERANCE`, on every frame of the block: the common case), the local is that
    decomposition seen from the parent, with no matrix inverse or product: Gram–Schmidt commutes
    with a rotation, so ``inv(W_parent) @ W`` has the joint's world scale and shear, the rotation
    ``conj(q_parent) ⊗ q`` and the translation ``R_parentᵀ (t − t_parent)``. Below any other
    parent (or where the joint's own world is degenerate: a zero X column, Y zero or along X)
    the local matrix is formed (each distinct parent inverted once) and decomposed.
    """
    s, f = w.shape[2:]
    t, q, sc, sh = np.empty((3, s, f)), np.empty((4, s, f)), np.empty((3, s, f)), np.empty((3, s, f))
    for start in range(0, f, LOCAL_BLOCK):
        block = slice(start, start + LOCAL_BLOCK)
        _block_locals(w[..., block], parents, t[..., block], q[..., block], sc[..., block], sh[..., block])
    return t, q, sc, sh


def _block_locals(w: np.ndarray, parents: np.ndarray, t: np.ndarray, q: np.ndarray, sc: np.ndarray,
                  sh: np.ndarray) -> None:
    """:func:`local_trs_components` of one block ``w (3, 4, S, B)``, written into ``t (3, S, B)``,
    ``q (4, S, B)``, ``sc (3, S, B)`` and ``sh (3, S, B)``."""
    rotation, sc[:], sh[:] = _gram_schmidt_components(w)  # the worlds'
    rigid = (np.maximum(sc.max(axis=(0, 2)) - 1.0, 1.0 - sc.min(axis=(0, 2))) <= RIGID_TOLERANCE) & \
        (np.maximum(sh.max(axis=(0, 2)), -sh.min(axis=(0, 2))) <= RIGID_TOLERANCE)  # (S,) rigid worlds
    # a degenerate world's decomposition does not turn with its parent: those take the long way
    regular = (sc[0].min(axis=-1) > _EPS) & (sc[1].min(axis=-1) > _EPS)
    plain = (parents >= 0) & rigid[np.maximum(parents, 0)] & regular
    fast = _selection(plain)
    if fast is not None:
        up = parents[fast]
        parent = rotation[:, :, up]
        _write_joints(q, fast, lambda out: _quat_from_components(_transpose_times(parent, rotation[:, :, fast]),
                                                                 out=out))
        offset = np.subtract(w[:, 3, fast], w[:, 3, up])[:, None]
        _write_joints(t, fast, lambda out: _transpose_times(parent, offset, out=out)[:, 0], None)
    slow = np.flatnonzero(~plain)  # roots (their local is their world) and joints below other parents
    if len(slow):
        loc = _times(_parent_inverse(w, parents[slow]), w[:, :, slow])
        _rotation, q[:, slow], sc[:, slow], sh[:, slow], _degenerate = _decompose_components(loc)
        t[:, slow] = loc[:, 3]


def _selection(mask: np.ndarray):
    """The joints ``mask (S,)`` selects: a slice when they are one run (views, no copies), else
    their indices; None when there are none."""
    at = np.flatnonzero(mask)
    if not len(at):
        return None
    if at[-1] - at[0] == len(at) - 1:
        return slice(int(at[0]), int(at[-1]) + 1)
    return at


def _write_joints(x: np.ndarray, joints, solve: Callable, *extra) -> None:
    """``x[:, joints] = solve(out)`` for ``x (C, S, B)`` and a :func:`_selection`: straight into the
    view ``out = x[:, joints]`` (``extra`` axes inserted after the first, as ``None``) when the
    joints are one run (a slice), else ``solve(None)`` (a new array) scattered."""
    if isinstance(joints, slice):
        solve(x[(slice(None),) + extra + (joints,)])
    else:
        x[:, joints] = solve(None)


def _transpose_times(r: np.ndarray, m: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """Components ``(3, k, ...)`` of ``Rᵀ @ M`` for components ``r (3, 3, ...)`` and ``m (3, k, ...)``
    (into ``out`` if given)."""
    shape = (3, m.shape[1]) + np.broadcast_shapes(r.shape[2:], m.shape[2:])
    if out is None:
        out = np.empty(shape)
    tmp = np.empty(shape[2:])
    for i in range(3):
        r0, r1, r2 = r[0, i], r[1, i], r[2, i]
        for j in range(m.shape[1]):
            x = np.multiply(r0, m[0, j], out=out[i, j])
            x += np.multiply(r1, m[1, j], out=tmp)
            x += np.multiply(r2, m[2, j], out=tmp)
    return out


def _times(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Components ``(3, 4, ...)`` of the affine product ``A @ B`` of components ``a, b (3, 4, ...)``
    (rows 0..2 of 4×4 matrices whose bottom row is 0 0 0 1)."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    tmp = np.empty(out.shape[2:])
    for i in range(3):
        a0, a1, a2 = a[i, 0], a[i, 1], a[i, 2]
        for j in range(4):
            np.multiply(a0, b[0, j], out=out[i, j])
            out[i, j] += np.multiply(a1, b[1, j], out=tmp)
            out[i, j] += np.multiply(a2, b[2, j], out=tmp)
        out[i, 3] += a[i, 3]
    return out


def _decompose_components(loc: np.ndarray):
    """Rotation (3, 3, ...), quaternion (4, ...), scale (3, ...) and shear (3, ...) of affine
    components ``loc (3, 4, ...)``, as :func:`autorig.math.decompose` (``T @ R @ SH @ S``), and
    where they are degenerate (``(...)`` bool; None where none is)."""
    rotation, scale, shear = _gram_schmidt_components(loc)
    quat = _quat_from_components(rotation)
    degenerate = (scale[0] <= _EPS) | (scale[1] <= _EPS)
    if not np.any(degenerate):
        return rotation, quat, scale, shear, None
    # a zero X column, or Y zero or along X: the library's careful path
    m = np.zeros((int(degenerate.sum()), 4, 4))
    m[:, :3, :] = loc[:, :, degenerate].transpose(2, 0, 1)
    m[:, 3, 3] = 1.0
    d = decompose(m)
    quat[:, degenerate], scale[:, degenerate] = quat_from_matrix(d.rotation).T, d.scale.T
    shear[:, degenerate] = d.shear.T
    rotation[:, :, degenerate] = d.rotation.transpose(1, 2, 0)
    return rotation, quat, scale, shear, degenerate


def engine_locals(world: np.ndarray, parents: np.ndarray, extent: np.ndarray, budget: float | None = None):
    """Translation (F, S, 3), quaternion (F, S, 4) xyzw, scale (F, S, 3) and miss (F, S) for
    ``world (F, S, 4, 4)``: the frames-first form of :func:`engine_locals_components`."""
    t, q, sc, miss = engine_locals_components(world_components(world), parents, extent, budget)
    return t.transpose(2, 1, 0), q.transpose(2, 1, 0), sc.transpose(2, 1, 0), miss.T


def engine_locals_components(w: np.ndarray, parents: np.ndarray, extent: np.ndarray, budget: float | None = None,
                             *, engine_world: bool = False):
    """Local TRS that an engine composes back into the world components ``w (3, 4, S, F)``
    (:func:`shadow_world_components`) as closely as TRS can.

    Top-down, one hierarchy depth at a time (batched over the frames and the joints of a depth):
    a joint's local is ``inv(W_parent_engine) @ W``, where ``W_parent_engine`` is its parent's
    world as an engine composes it from the TRS written for it (``W_grandparent_engine @ T R S``),
    decomposed as :func:`local_trs_components` does. The local translation solves the joint's world position
    exactly; shear the local would need is dropped, which changes only the joint's own 3×3 (its
    children are solved against the 3×3 the engine will really have).

    ``parents (S,)`` parents before children; ``extent (S,)`` metres, how far each joint's skinned
    vertices reach. Returns translation (3, S, F), quaternion (4, S, F) xyzw, scale (3, S, F) and
    ``miss (S, F)``: how far, in metres, the engine's world misses the wanted one at the joint's
    skin extent, ``|Δt| + ‖ΔA‖ · extent`` (ΔA the 3×3 difference, the vertices' displacement per metre
    from the joint). ‖ΔA‖ is the Frobenius norm, a bound of the spectral one, except where that bound
    exceeds ``budget`` (metres): there the exact spectral norm is taken, so nothing is refused on a
    bound alone. A joint whose local needs no shear (at most :data:`SHEAR_NONE` relative to its
    scale on every frame) misses by rounding only: its miss is 0 and the engine's world is taken
    as the wanted one (the common case: with ``shadow.scale: leaf`` or ``flatten`` every joint, and
    then the locals are :func:`local_trs_components`'s, in one pass over all joints).
    ``engine_world``: also return the world the engine composes from these locals, as components
    ``(3, 4, S, F)`` (``w`` itself where no local drops shear).
    """
    s, f = w.shape[2:]
    t, q, sc, shear = local_trs_components(w, parents)
    if shear.max(initial=0.0) <= SHEAR_NONE and shear.min(initial=0.0) >= -SHEAR_NONE:
        # no local needs shear: the rig's parents are the engine's
        return (t, q, sc, np.zeros((s, f))) + ((w,) if engine_world else ())
    # joints sorted by depth (stable), so that every depth is one slice of the component arrays
    d = depth(parents) - 1
    order = np.argsort(d, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(s)
    up_all = np.where(parents[order] >= 0, rank[np.maximum(parents[order], 0)], -1)
    bounds = np.searchsorted(d[order], np.arange(int(d.max(initial=-1)) + 2))
    w = w[:, :, order]  # depth order
    engine = w.copy()  # a joint whose local needs no shear: the engine composes its world as wanted
    t, q, sc, miss = np.empty((3, s, f)), np.empty((4, s, f)), np.empty((3, s, f)), np.zeros((s, f))
    for level, (a, b) in enumerate(zip(bounds[:-1], bounds[1:])):
        up = up_all[a:b]
        loc = _times(_parent_inverse(engine, up), w[:, :, a:b])
        rotation, q[:, a:b], sc[:, a:b], shear, _degenerate = _decompose_components(loc)
        t[:, a:b] = loc[:, 3]
        sheared = np.abs(shear).max(axis=(0, 2)) > SHEAR_NONE  # (n,) joints whose local drops shear
        if not sheared.any():
            continue
        joints = a + np.flatnonzero(sheared)
        up, loc, rotation = up[sheared], loc[:, :, sheared], rotation[:, :, sheared]
        trs = loc.copy()  # the local as TRS: R · diag(s), translation as solved
        trs[:, :3] = rotation * sc[None, :, joints]
        got = trs if level == 0 else _times(engine[:, :, up], trs)
        delta = w[:, :, joints] - got
        engine[:, :, joints] = got
        linear = np.sqrt(np.einsum("ij...,ij...->...", delta[:, :3], delta[:, :3]))  # Frobenius (n, F)
        step = np.sqrt(np.einsum("i...,i...->...", delta[:, 3], delta[:, 3]))
        reach = np.broadcast_to(extent[order[joints]][:, None], linear.shape)
        err = step + linear * reach
        if budget is not None and np.any(err > budget):  # refine the bound where it would refuse
            bad = err > budget
            exact = np.linalg.norm(delta[:, :3][..., bad].transpose(2, 0, 1), ord=2, axis=(-2, -1))
            err[bad] = step[bad] + exact * reach[bad]
        miss[joints] = err

    def original(x, axis=1):  # depth order -> joint order along the joint axis
        out = np.empty_like(x)
        out[(slice(None),) * axis + (order,)] = x
        return out

    locals_ = original(t), original(q), original(sc), original(miss[None])[0]
    return locals_ + ((original(engine, axis=2),) if engine_world else ())


def fallback_extent(shadow) -> np.ndarray:
    """(S,) a skin extent for each shadow joint when there is no mesh to measure: the longest rest
    bone that meets it (to its parent or to a child), at least :data:`MIN_EXTENT`."""
    position = shadow.rest_world[:, :3, 3]
    extent = np.full(shadow.count, MIN_EXTENT)
    for j, p in enumerate(shadow.parents):
        if p >= 0:
            bone = float(np.linalg.norm(position[j] - position[p]))
            extent[p] = max(extent[p], bone)
            extent[j] = max(extent[j], bone)
    return extent


def _parent_inverse(w: np.ndarray, parents: np.ndarray) -> np.ndarray:
    """(3, 4, S, B) components of ``inv(W_parent)`` for every joint (identity for roots).

    ``w (3, 4, S, B)``: the joints' world components. Each distinct parent is inverted once:
    ``[Rᵀ, -Rᵀt]`` if its 3×3 is orthonormal on every frame of the block, else ``[A⁻¹, -A⁻¹t]``
    (:func:`autorig.math.inverse3`, which also covers singular matrices without NaN).
    """
    used = np.unique(parents[parents >= 0])
    inv = np.zeros((3, 4, len(used) + 1, w.shape[3]))
    inv[0, 0, -1] = inv[1, 1, -1] = inv[2, 2, -1] = 1.0  # the last row: identity, for roots
    if len(used):
        a = w[:, :, used]  # (3, 4, U, B)
        gram = np.einsum("kiub,kjub->ijub", a[:, :3], a[:, :3])  # AᵀA (3, 3, U, B)
        gram[0, 0] -= 1.0
        gram[1, 1] -= 1.0
        gram[2, 2] -= 1.0
        rigid = np.abs(gram).max(axis=(0, 1, 3)) <= RIGID_TOLERANCE
        r = np.flatnonzero(rigid)
        if len(r):
            inv[:, :3, r] = a[:3, :3, r].transpose(1, 0, 2, 3)
        n = np.flatnonzero(~rigid)
        if len(n):
            inv[:, :3, n] = inverse3(a[:, :3, n].transpose(2, 3, 0, 1)).transpose(2, 3, 0, 1)
        t = a[:, 3]
        head = inv[:, :3, :-1]
        inv[:, 3, :-1] = -(head[:, 0] * t[0] + head[:, 1] * t[1] + head[:, 2] * t[2])
    row = np.searchsorted(used, parents)
    row[parents < 0] = len(used)
    return inv[:, :, row]


def _gram_schmidt_components(m: np.ndarray):
    """Rotation (3, 3, ...), scale (3, ...) and shear (3, ...) of the 3×3 of components ``m (3, ≥3, ...)``.

    Gram–Schmidt on the columns, as :func:`autorig.math.decompose` (regular entries only: where
    scale X or Y is at most 1e-12 the caller redoes the entry with the library function).
    """
    x0, x1, x2 = m[0, 0], m[1, 0], m[2, 0]
    y0, y1, y2 = m[0, 1], m[1, 1], m[2, 1]
    z0, z1, z2 = m[0, 2], m[1, 2], m[2, 2]
    lead = x0.shape
    r = np.empty((3, 3) + lead)
    scale = np.empty((3,) + lead)
    shear = np.empty((3,) + lead)
    sx = np.sqrt(x0 * x0 + x1 * x1 + x2 * x2, out=scale[0])
    inv = 1.0 / np.maximum(sx, _EPS)
    r00, r10, r20 = np.multiply(x0, inv, out=r[0, 0]), np.multiply(x1, inv, out=r[1, 0]), \
        np.multiply(x2, inv, out=r[2, 0])
    a01 = r00 * y0 + r10 * y1 + r20 * y2
    u0, u1, u2 = y0 - a01 * r00, y1 - a01 * r10, y2 - a01 * r20
    sy = np.sqrt(u0 * u0 + u1 * u1 + u2 * u2, out=scale[1])
    inv_y = 1.0 / np.maximum(sy, _EPS)
    r01, r11, r21 = np.multiply(u0, inv_y, out=r[0, 1]), np.multiply(u1, inv_y, out=r[1, 1]), \
        np.multiply(u2, inv_y, out=r[2, 1])
    # Z = X × Y: right-handed, det(R) = +1
    r02 = np.subtract(r10 * r21, r20 * r11, out=r[0, 2])
    r12 = np.subtract(r20 * r01, r00 * r21, out=r[1, 2])
    r22 = np.subtract(r00 * r11, r10 * r01, out=r[2, 2])
    a02 = r00 * z0 + r10 * z1 + r20 * z2
    a12 = r01 * z0 + r11 * z1 + r21 * z2
    sz = np.add(r02 * z0 + r12 * z1, r22 * z2, out=scale[2])  # signed: negative exactly for a mirror
    inv_z = np.divide(1.0, sz, out=np.zeros(lead), where=np.abs(sz) > _EPS)
    np.multiply(a01, inv_y, out=shear[0])
    np.multiply(a02, inv_z, out=shear[1])
    np.multiply(a12, inv_z, out=shear[2])
    return r, scale, shear


def _quat_from_components(r: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """(4, ...) xyzw quaternions of rotations given as components ``r (3, 3, ...)`` (into ``out`` if given).

    Shepperd's method as :func:`autorig.math.quat_from_matrix`: entries where ``w`` is the largest
    component (a turn under 120°, the common case for a local) take the ``w`` branch directly; the
    others go through the library function.
    """
    m00, m11, m22 = r[0, 0], r[1, 1], r[2, 2]
    q = np.empty((4,) + m00.shape) if out is None else out
    tw = np.add(m00 + m11, m22 + 1.0, out=q[3])
    np.subtract(r[2, 1], r[1, 2], out=q[0])
    np.subtract(r[0, 2], r[2, 0], out=q[1])
    np.subtract(r[1, 0], r[0, 1], out=q[2])
    other = (tw < 1.0 + m00 - m11 - m22) | (tw < 1.0 - m00 + m11 - m22) | (tw < 1.0 - m00 - m11 + m22)
    # >= 1 wherever the w branch is taken (4w² is the largest of four terms summing to 4); only the
    # entries redone below can be smaller, so the floor just keeps them finite until then
    q /= np.maximum(np.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]), _EPS)
    if np.any(other):
        q[:, other] = quat_from_matrix(r[:, :, other].transpose(2, 0, 1)).T
    return q


def make_continuous(q: np.ndarray, before: np.ndarray | None = None) -> None:
    """Flip quaternions ``q (4, S, F)`` in place so that every step along the frames keeps the
    hemisphere (``q_k · q_k+1 >= 0``, as :func:`autorig.math.quat_make_continuous`), starting from
    ``before (4, S)``, the previous chunk's last frame (None: the first frame keeps its sign)."""
    dots = np.empty(q.shape[1:])
    np.multiply(q[0, :, 1:], q[0, :, :-1], out=dots[:, 1:])
    for c in (1, 2, 3):
        dots[:, 1:] += q[c, :, 1:] * q[c, :, :-1]
    if before is None:
        dots[:, 0] = 0.0
    else:
        dots[:, 0] = np.einsum("cs,cs->s", q[:, :, 0], before)
    turns = dots < 0.0
    rows = np.flatnonzero(turns.any(axis=1))  # the joints whose sign changes (few: most stay in one branch)
    if rows.size:
        flip = np.logical_xor.accumulate(turns[rows], axis=1)  # an odd number of sign changes so far
        part = q[:, rows]
        np.negative(part, out=part, where=flip)
        q[:, rows] = part


#: What the refusals of a joint that would need shear tell the user to do.
SHEAR_FIX = ("keep the scale of that joint's parent uniform (or along the joint's own axes), or make the scaled "
             "parent a leaf of the game skeleton: shadow.scale: flatten, the parent in shadow.exclude, or the joint "
             "moved with shadow.reparent")


def check_shear_error(miss: np.ndarray, budget: float, names, first_frame: int, clip: str,
                      extent: np.ndarray) -> tuple[float, int, int]:
    """Refuse a bake whose dropped shear moves a joint's skinned vertices by more than ``budget``
    metres; ``miss (F, S)`` from :func:`engine_locals`. Returns the largest miss (metres) and
    where it is (frame index, joint)."""
    if miss.size == 0:
        return 0.0, 0, 0
    worst = np.unravel_index(int(np.argmax(miss)), miss.shape)  # one pass when nothing is over
    if miss[worst] > budget:
        frame, joint = np.argwhere(miss > budget)[0]  # the first frame over, for the message
        raise BakeError(
            f"clip {clip!r}, frame {first_frame + int(frame)}: shadow joint {names[joint]!r} needs a shear, which "
            f"glTF cannot store (a parent with non-uniform scale and a rotated child); without it the vertices it "
            f"skins ({extent[joint] * 1000:.0f} mm from it) move by {miss[frame, joint] * 1000:.3g} mm, over the "
            f"{budget * 1000:.3g} mm allowed (the bake's vertex tolerance shares it with key reduction)",
            location=Location(path=names[joint]), hint=SHEAR_FIX)
    frame, joint = worst
    return float(miss[frame, joint]), int(frame), int(joint)


def bake_clip(rig, shadow, clip, tolerance: float, *, extent: np.ndarray | None = None,
              chunk: int = BAKE_CHUNK, progress: Callable[[int], None] | None = None) -> BakedClip:
    """Evaluate ``clip`` (an ``autorig.anim.clip.Clip``) on ``rig`` and bake it onto ``shadow``.

    ``tolerance``: world-space tolerance in metres (0 keeps every frame) at every joint; at
    ``extent (S,)`` metres from it (how far its skinned vertices reach; default
    :func:`fallback_extent`) :data:`~autorig.anim.reduce.VERTEX_TOLERANCE_FACTOR` times that.
    Shear a local would need is dropped (:func:`engine_locals`) while it moves the skinned vertices
    by at most :data:`SHEAR_SHARE` of their tolerance (at least :data:`SHEAR_FLOOR`); key reduction
    keeps the joints within ``tolerance`` (the dropped shear moves none) and the vertices within
    the rest of their budget.
    """
    from autorig.anim.clip import ClipSampler

    sample = ClipSampler(clip, rig.channels)
    frames_all = clip.frame_numbers()
    total = len(frames_all)
    plugs = [f"{j}.worldMatrix" for j in rig.deform_joints]
    shape_plugs = list(rig.shapes.values())
    keys = _KeptKeys(shadow.count)
    last_quat = None
    # at least MIN_EXTENT: a joint that skins nothing may still carry things in the engine (a socket)
    shear_extent = fallback_extent(shadow) if extent is None else np.maximum(extent, MIN_EXTENT)
    vertex_tolerance = VERTEX_TOLERANCE_FACTOR * tolerance
    shear_budget = max(SHEAR_SHARE * vertex_tolerance, SHEAR_FLOOR)
    max_shear, shear_at = 0.0, None
    block = max(1, min(BAKE_BLOCK, chunk))
    # the whole clip's heading, first: over several chunks by its own pass over the hips; a clip of
    # one chunk takes it from that chunk's evaluation
    evaluation = chunk_frames(total, chunk, block)
    whole = evaluation >= total
    heading = None if whole else root_heading_track(rig, shadow, clip, chunk=chunk, sampler=sample)
    chunk = evaluation
    for start in range(0, total, chunk):
        frames = frames_all[start:start + chunk]
        inputs = sample(frames)
        inputs["time1.outTime"] = frames
        out = rig.graph.evaluate(plugs + shape_plugs, inputs)
        joint_world = [out[p] for p in plugs]
        if whole and shadow.hips is not None:
            heading = root_heading_track(rig, shadow, clip, hips_world=joint_world[shadow.hips])
        shape_weights = [np.broadcast_to(out[p], frames.shape) for p in shape_plugs]
        del out, inputs
        for first in range(0, len(frames), block):  # the chunk's blocks: local TRS, then their keys
            part = slice(first, first + block)
            block_frames = frames[part]
            world = shadow_world_components([m if m.ndim == 2 else m[part] for m in joint_world], len(block_frames),
                                            shadow, rig.rest.world,
                                            None if heading is None else heading[start + first:][:len(block_frames)])
            t, q, s, miss, world = engine_locals_components(world, shadow.parents, shear_extent, shear_budget,
                                                            engine_world=True)
            block_shear, frame, joint = check_shear_error(miss.T, shear_budget, shadow.names, int(block_frames[0]),
                                                          clip.name, shear_extent)
            if block_shear > max_shear:
                max_shear, shear_at = block_shear, (shadow.names[joint], int(block_frames[frame]))
            make_continuous(q, last_quat)  # the hemisphere of the previous block's last frame carries on
            last_quat = q[:, :, -1].copy()
            keys.add(block_frames, reduce_pose_components(t, q, s, shadow.parents, tolerance, extent,
                                                          vertex_tolerance=vertex_tolerance - block_shear,
                                                          world=world))
            del t, q, s, miss, world
            if shape_weights:
                keys.add_morph(block_frames, np.stack([w[part] for w in shape_weights], axis=-1), tolerance)
            if progress is not None:
                progress(len(block_frames))
        del joint_world, shape_weights
    return BakedClip(
        name=clip.name, fps=clip.fps, first_frame=int(frames_all[0]), frame_count=total,
        translation=keys.merge(keys.translation), rotation=keys.merge(keys.rotation, rotation=True),
        scale=keys.merge(keys.scale), morph=keys.merged_morph(), max_world_error=keys.max_error,
        keys_full=keys.full, keys_kept=keys.kept, loop=bool(clip.loop), max_shear_error=max_shear,
        shear_at=shear_at if max_shear > 0.0 else None, notes=_shear_notes(max_shear, shear_at))


def chunk_frames(total: int, chunk: int, block: int) -> int:
    """Frames per graph evaluation for a clip of ``total`` frames: a whole number of ``block``-frame
    blocks, at most ``chunk`` frames (or one block), with the clip split as evenly as that allows
    (10,000 frames in chunks of at most 8,192: two of 6,144 and 3,856 frames, not 8,192 and 1,808)."""
    blocks = -(-total // block)
    evaluations = -(-blocks // max(1, chunk // block))
    return block * -(-blocks // max(1, evaluations))


class _KeptKeys:
    """The keys a bake keeps, block by block: per kind (translation, rotation, scale), each block's
    :class:`~autorig.anim.reduce.KeptTracks` of every joint (with frame numbers); the blend shape
    weights; the key counts and the largest world error."""

    def __init__(self, joints: int):
        self.translation, self.rotation, self.scale = [], [], []
        self.morph_frames, self.morph_values = [], []
        self.max_error, self.full, self.kept = 0.0, 0, 0

    def add(self, frames: np.ndarray, reduced) -> None:
        """One block's :class:`~autorig.anim.reduce.ReductionResult`; ``frames (B,)`` its frame numbers."""
        self.max_error = max(self.max_error, reduced.max_world_error)
        self.full += reduced.keys_before
        self.kept += reduced.keys_after
        for store, kept in zip((self.translation, self.rotation, self.scale), reduced.kept):
            store.append(KeptTracks(frames[kept.frames], kept.values, kept.counts))

    @staticmethod
    def merge(store: list, rotation: bool = False) -> list[Track]:
        """One :class:`Track` per joint from the blocks' keys of one kind, joint after joint in one
        pair of arrays; each block is released once placed (the list emptied), so the blocks and
        the merged tracks are not all held at once. A constant track keeps one key."""
        counts = np.stack([kept.counts for kept in store])  # (blocks, S)
        per_joint = counts.sum(axis=0)
        # block b's keys of joint j go after the joint's keys of the blocks before it
        start = (np.cumsum(per_joint) - per_joint) + (np.cumsum(counts, axis=0) - counts)
        frames, values = np.empty(int(per_joint.sum())), np.empty((int(per_joint.sum()), store[0].values.shape[1]))
        for b in range(len(store)):
            kept, store[b] = store[b], None
            n = kept.counts
            # the block's keys (joint after joint): each joint's run moves to its place, in one scatter
            at = np.repeat(start[b] - (np.cumsum(n) - n), n) + np.arange(kept.frames.size)
            frames[at] = kept.frames
            values[at] = kept.values
        store.clear()
        constant = track_deviations(values, per_joint, rotation) <= CONSTANT_EPS
        ends = np.cumsum(per_joint).tolist()
        return [Track(frames[a:min(a + 1, b)], values[a:min(a + 1, b)]) if still else Track(frames[a:b], values[a:b])
                for a, b, still in zip([0] + ends[:-1], ends, constant.tolist())]

    def add_morph(self, frames: np.ndarray, weights: np.ndarray, tolerance: float) -> None:
        """One block's blend shape weights ``(B, M)``, reduced to 1e-4 (none dropped at tolerance 0)."""
        if tolerance > 0:
            mask = reduce_keys(weights[None], np.array([1e-4]))[0]
        else:
            mask = np.ones(len(frames), bool)
        self.morph_frames.append(frames[mask])
        self.morph_values.append(weights[mask])

    def merged_morph(self) -> Track | None:
        if not self.morph_frames:
            return None
        return Track(np.concatenate(self.morph_frames), np.concatenate(self.morph_values))


def _shear_notes(max_shear: float, shear_at) -> list[str]:
    """A note for the bake report when dropped shear moved skinned vertices by a micrometre or more."""
    if max_shear < SHEAR_FLOOR:
        return []
    name, frame = shear_at
    return [f"shear that glTF cannot store was dropped from the locals: it moves skinned vertices by at most "
            f"{max_shear * 1000:.4f} mm (joint {name!r}, frame {frame}); joint positions are exact"]
