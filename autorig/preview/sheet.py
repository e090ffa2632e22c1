"""Contact sheets and animated GIFs of a .glb, rendered in software.

``render_contact_sheet`` poses the skinned mesh at several frames of each clip (the glTF
engine semantics of :mod:`autorig.gltf.pose`: sample the animation, compose joint world
matrices, linear blend skinning with the file's own weights and inverse bind matrices),
renders each pose shaded from the front and from the side, and tiles the cells into one
PNG: per clip a header line and two rows (front, side), one column per frame.

A .glb without a skin (e.g. a mesh in ``meshes/``) is drawn in its rest pose, every
scene node at its world transform, each part in its material's colour.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from autorig.anim.frames import frame_range
from autorig.errors import AutorigError, MeshError, did_you_mean
from autorig.outputs import write_bytes_atomic

from .encode import gif_bytes, png_bytes
from .font import draw_text
from .raster import VIEW_AXES, Camera, is_closed_outward, render, vertex_normals

VIEWS = ("front", "side")
DEFAULT_FRAME_COUNT = 6
DEFAULT_FPS = 30.0
LABEL_COLOR = (0.12, 0.13, 0.16)
GROUND_COLOR = np.array([0.55, 0.57, 0.62])
FLOOR_SHADE = 0.92
# Shell colours for a skinned mesh made of several parts (the largest shell first).
SHELL_COLORS = np.array(
    [[0.74, 0.70, 0.64], [0.93, 0.93, 0.90], [0.78, 0.36, 0.30], [0.36, 0.52, 0.74], [0.48, 0.66, 0.42], [0.82, 0.68, 0.36]]
)


@dataclass
class Clip:
    """One animation: name and time range in seconds."""

    name: str
    start: float
    end: float


@dataclass
class Posable:
    """A mesh that can be posed at clip times.

    ``vertices`` (V, 3) rest positions, ``faces`` (T, 3), ``face_colors`` (T, 3) in [0, 1].
    """

    vertices: np.ndarray
    faces: np.ndarray
    face_colors: np.ndarray
    clips: list[Clip] = field(default_factory=list)
    fps: float = DEFAULT_FPS
    asset: object = None  # autorig.gltf.GltfAsset when skinned
    closed: bool = False  # closed and wound outward in the rest pose: back faces may be culled

    def __post_init__(self):
        self.closed = is_closed_outward(self.vertices, self.faces)

    def pose(self, clip: Clip, times: np.ndarray) -> np.ndarray:
        """Skinned positions (F, V, 3) at ``times`` (F,) seconds of ``clip``."""
        if self.asset is None:
            return np.broadcast_to(self.vertices, (len(times),) + self.vertices.shape)
        from autorig.gltf import joint_world_matrices, sample_animation, skin_vertices

        pose = sample_animation(self.asset, clip.name, times)
        world = joint_world_matrices(self.asset, pose)
        return skin_vertices(self.asset, world, pose.morph_weights)

    def clip(self, name: str) -> Clip:
        for c in self.clips:
            if c.name == name:
                return c
        names = [c.name for c in self.clips]
        if not names:
            raise AutorigError(f"the file has no animations, so it has no clip {name!r}")
        raise AutorigError(f"no clip {name!r} in the file (clips: {', '.join(names)})", hint=did_you_mean(name, names))


def load_posable(path: str | os.PathLike) -> Posable:
    """Read a .glb for previewing: skinned (autorig.gltf) if it has a skin, else static (trimesh)."""
    path = Path(path)
    if not path.is_file():
        raise MeshError(f"no such file: {path}")
    try:
        from autorig.gltf import GltfError, read_glb
    except ImportError:  # pragma: no cover - the gltf layer ships with autorig
        read_glb, GltfError = None, Exception
    if read_glb is not None:
        try:
            asset = read_glb(path)
        except GltfError:
            asset = None
        if asset is not None and asset.mesh is not None:
            return _skinned(asset)
    return _static(path)


def _skinned(asset) -> Posable:
    mesh = asset.mesh
    faces = np.asarray(mesh.indices, dtype=np.int64)
    verts = np.asarray(mesh.positions, dtype=np.float64)
    clips = []
    for anim in asset.animations:
        tracks = [ch.track for ch in anim.channels] + ([anim.morph_weights] if anim.morph_weights else [])
        times = np.concatenate([np.asarray(t.times, dtype=np.float64) for t in tracks]) if tracks else np.zeros(1)
        clips.append(Clip(anim.name, float(times.min()), float(times.max())))
    fps = float(asset.extras.get("fps", DEFAULT_FPS)) if isinstance(asset.extras, dict) else DEFAULT_FPS
    return Posable(verts, faces, shell_colors(faces, len(verts)), clips, fps, asset)


def shell_colors(faces: np.ndarray, n_vertices: int) -> np.ndarray:
    """Per-face colours (T, 3): one colour per connected shell, the largest shell clay-grey."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    if len(faces) == 0:
        return np.zeros((0, 3))
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]]])
    graph = coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n_vertices, n_vertices))
    _, labels = connected_components(graph, directed=False)
    face_label = labels[faces[:, 0]]
    sizes = np.bincount(face_label)
    rank = np.empty_like(sizes)
    rank[np.lexsort((np.arange(sizes.size), -sizes))] = np.arange(sizes.size)
    return SHELL_COLORS[rank[face_label] % len(SHELL_COLORS)]


def _static(path: Path) -> Posable:
    import trimesh

    try:
        scene = trimesh.load(str(path), force="scene", process=False)
    except Exception as exc:  # trimesh raises many kinds for unreadable files
        raise MeshError(f"cannot read {path}: {exc}") from exc
    verts, faces, colors = [], [], []
    offset = 0
    for node in sorted(scene.graph.nodes_geometry):
        transform, geom_name = scene.graph[node]
        geom = scene.geometry[geom_name]
        if not hasattr(geom, "faces") or len(geom.faces) == 0:
            continue
        v = trimesh.transformations.transform_points(np.asarray(geom.vertices, dtype=np.float64), transform)
        verts.append(v)
        faces.append(np.asarray(geom.faces, dtype=np.int64) + offset)
        colors.append(np.broadcast_to(_material_color(geom), (len(geom.faces), 3)))
        offset += len(v)
    if not verts:
        raise MeshError(f"{path} holds no triangle mesh")
    return Posable(np.concatenate(verts), np.concatenate(faces), np.concatenate(colors))


def _material_color(geom) -> np.ndarray:
    mat = getattr(getattr(geom, "visual", None), "material", None)
    color = getattr(mat, "baseColorFactor", None)
    if color is None:
        return SHELL_COLORS[0]
    c = np.asarray(color, dtype=np.float64)[:3]
    return c / 255.0 if c.max() > 1.0 else c


# ---------------------------------------------------------------------------
# Framing
# ---------------------------------------------------------------------------


def _screen_extent(view: str, points: np.ndarray):
    """(right, up) coordinates (..., 2) of world points in a view."""
    return points @ VIEW_AXES[view][:2].T


def frame_cameras(poses: np.ndarray, cell: int, margin: float = 0.08):
    """One camera per (view, frame) that fits every pose of a clip in ``cell`` pixels.

    ``poses`` (F, V, 3).  Both views share one scale so front and side compare.  The
    camera stays put across frames (root motion shows as movement), unless the clip
    travels further than the character is tall: then each frame is centred
    horizontally on its own pose so the character stays big enough to read.
    Returns ({view: [Camera] * F}, follow: bool).
    """
    lo_all, hi_all, centers = {}, {}, {}
    for view in VIEWS:
        s = _screen_extent(view, poses)  # (F, V, 2)
        lo, hi = s.min(axis=1), s.max(axis=1)  # (F, 2)
        lo_all[view], hi_all[view] = lo, hi
        centers[view] = (lo + hi) / 2
    height = float(np.max(hi_all["front"][:, 1] - lo_all["front"][:, 1]))
    travel = max(float(np.ptp(centers[v][:, 0])) for v in VIEWS)
    follow = travel > max(height, 1e-9)
    extents = []
    for view in VIEWS:
        lo, hi = lo_all[view], hi_all[view]
        if follow:
            extents.append(np.max(hi - lo, axis=0))
        else:
            extents.append(hi.max(axis=0) - lo.min(axis=0))
    extent = float(max(np.max(e) for e in extents))
    scale = cell * (1.0 - 2 * margin) / max(extent, 1e-6)
    cams = {}
    for view in VIEWS:
        lo, hi = lo_all[view], hi_all[view]
        cy = (hi[:, 1].max() + lo[:, 1].min()) / 2
        if follow:
            cx = centers[view][:, 0]
        else:
            cx = np.full(len(lo), (hi[:, 0].max() + lo[:, 0].min()) / 2)
        cams[view] = [Camera.view(view, (x, cy), scale, cell, cell) for x in cx]
    return cams, follow


def _ground_line(img: np.ndarray, frags, camera: Camera) -> None:
    """Draw the ground (y = 0): a line across the background and a slightly darker floor below."""
    row = int(np.floor(camera.center[1] * camera.scale + 0.5 * camera.height))
    bg = ~frags.mask
    floor = bg.copy()
    floor[: max(row + 1, 0)] = False
    img[floor] *= FLOOR_SHADE
    if 0 <= row < img.shape[0]:
        img[row, bg[row]] = GROUND_COLOR


def render_cell(vertices, faces, face_colors, camera: Camera, cull_back: bool = False, normals=None) -> np.ndarray:
    """One shaded view (H, W, 3) float of posed ``vertices`` (V, 3).

    ``cull_back`` for closed meshes (skinning keeps a closed surface closed; a pose that
    folds it inside out would show its inside in the fold, which a preview may show).
    ``normals`` (V, 3) of the pose if already computed (one pose, two views).
    """
    if normals is None:
        normals = vertex_normals(vertices, faces)
    img, frags = render(vertices, faces, camera, face_colors, normals, cull_back=cull_back)
    _ground_line(img, frags, camera)
    return img


# ---------------------------------------------------------------------------
# Frame selection
# ---------------------------------------------------------------------------


def clip_times(clip: Clip, frames, fps: float) -> tuple[np.ndarray, np.ndarray]:
    """Sample times (F,) seconds and frame labels (F,) for ``frames``.

    ``frames``: None (DEFAULT_FRAME_COUNT evenly spaced over the clip), an int N (N
    evenly spaced, first and last included), or a sequence of frame numbers at ``fps``.
    """
    if frames is None:
        frames = DEFAULT_FRAME_COUNT
    if isinstance(frames, (int, np.integer)):
        if frames < 1:
            raise AutorigError(f"--frames must be at least 1, got {frames}")
        times = np.linspace(clip.start, clip.end, int(frames)) if frames > 1 else np.array([clip.start])
        return times, times * fps
    nums = np.asarray(list(frames), dtype=np.float64)
    if nums.size == 0 or not np.all(np.isfinite(nums)):
        raise AutorigError("--frames needs at least one finite frame number")
    return nums / fps, nums


def parse_frames(text: str | None):
    """The ``--frames`` option: ``"8"`` (8 evenly spaced frames), ``"0,12,24"`` (those
    frames) or ``"0:60:10"`` (start:stop:step, stop included) -> int, list of floats or None."""
    if text is None or not str(text).strip():
        return None
    t = str(text).strip()
    try:
        if ":" in t:
            parts = [float(x) for x in t.split(":")]
            if len(parts) != 3:
                raise ValueError
            return frame_range(*parts, t)
        if "," in t:
            return [float(x) for x in t.split(",") if x.strip()]
        return int(t)
    except ValueError:
        raise AutorigError(f"cannot read --frames {text!r}",
                           hint="give a count (6), frame numbers (0,12,24) or start:stop:step (0:60:10)") from None


# ---------------------------------------------------------------------------
# Public API
# ---------------------------------------------------------------------------

HEADER = 22  # pixels: title line of the sheet
CLIP_HEADER = 16  # pixels: a clip's name line


def contact_sheet(posable: Posable, anim=None, frames=None, size: int = 192, title: str = "") -> np.ndarray:
    """The contact sheet image (H, W, 3) float in [0, 1] (see :func:`render_contact_sheet`)."""
    size = int(size)
    if size < 32:
        raise AutorigError(f"size must be at least 32 pixels, got {size}")
    if isinstance(anim, str):
        clips = [posable.clip(anim)]
    elif anim is not None:
        clips = [posable.clip(a) for a in anim]
    else:
        clips = list(posable.clips)
    rows = []  # (label, [(cell label, image)])
    if not clips:  # a mesh without animations: the rest pose, front and side in one row
        poses = posable.vertices[None]
        cams, _ = frame_cameras(poses, size)
        cells = [(v, render_cell(poses[0], posable.faces, posable.face_colors, cams[v][0], posable.closed)) for v in VIEWS]
        rows.append(("rest pose", [], [cells]))
    for clip in clips:
        times, labels = clip_times(clip, frames, posable.fps)
        poses = posable.pose(clip, times)
        cams, follow = frame_cameras(poses, size)
        normals = [vertex_normals(p, posable.faces) for p in poses]
        grid = []
        for view in VIEWS:
            cells = []
            for f in range(len(times)):
                img = render_cell(poses[f], posable.faces, posable.face_colors, cams[view][f], posable.closed, normals[f])
                cells.append((f"{view} f{labels[f]:g}", img))
            grid.append(cells)
        head = f"{clip.name}  frames {clip.start * posable.fps:g}-{clip.end * posable.fps:g}"
        rows.append((head + ("  (camera follows)" if follow else ""), times, grid))
    n_cols = max(len(grid[0]) for _, _, grid in rows)
    width = max(n_cols * size, 8 * 6 * 2 + 10)
    height = HEADER + sum(CLIP_HEADER + len(grid) * size for _, _, grid in rows)
    sheet = np.ones((height, width, 3)) * 0.98
    draw_text(sheet, title, 6, 6, LABEL_COLOR, scale=2 if 12 * len(title) + 12 <= width else 1)
    y = HEADER
    for head, _, grid in rows:
        sheet[y : y + CLIP_HEADER] = (0.86, 0.87, 0.90)
        draw_text(sheet, head, 6, y + 4, LABEL_COLOR)
        y += CLIP_HEADER
        for cells in grid:
            for c, (label, img) in enumerate(cells):
                sheet[y : y + size, c * size : (c + 1) * size] = img
                draw_text(sheet, label, c * size + 4, y + 4, LABEL_COLOR)
                sheet[y : y + size, c * size] = 0.7  # cell borders
                sheet[y, c * size : (c + 1) * size] = 0.7
            y += size
    return sheet


def render_contact_sheet(glb_path, out_png, anim=None, frames=None, size: int = 192) -> dict:
    """Render a contact sheet PNG of ``glb_path``.

    ``anim``: a clip name, a list of names, or None for every clip (a file without
    animations is drawn in its rest pose).  ``frames``: None (6 evenly spaced frames), an
    int, or frame numbers (at the file's fps, 30 unless the asset says otherwise).
    ``size``: the side of one square cell in pixels.  The sheet is ``frames * size`` wide
    and ``22 + clips * (16 + 2 * size)`` tall (a file without animations: one row of two
    cells, ``2 * size`` by ``22 + 16 + size``).
    Returns a summary: {"path", "width", "height", "clips", "frames", "vertices", "triangles"}.
    """
    posable = load_posable(glb_path)
    if isinstance(frames, (int, np.integer)):
        frame_count = int(frames)
    else:
        frames = None if frames is None else list(frames)
        frame_count = DEFAULT_FRAME_COUNT if frames is None else len(frames)
    title = f"{Path(glb_path).name}  {len(posable.vertices)} vertices  {len(posable.faces)} triangles"
    sheet = contact_sheet(posable, anim, frames, size, title)
    write_bytes_atomic(out_png, png_bytes(sheet))
    clips = [c.name for c in posable.clips] if anim is None else ([anim] if isinstance(anim, str) else list(anim))
    return {
        "path": str(out_png),
        "width": int(sheet.shape[1]),
        "height": int(sheet.shape[0]),
        "clips": clips,
        "frames": frame_count if posable.clips else 1,
        "vertices": int(len(posable.vertices)),
        "triangles": int(len(posable.faces)),
    }


def render_gif(glb_path, out_gif, anim=None, fps: float = 15.0, size: int = 160, max_frames: int = 120) -> dict:
    """An animated GIF of one clip (default: the first), front and side views side by side.

    Frames are sampled at ``fps`` over the clip (at most ``max_frames``); the camera is
    framed over the whole clip as in the contact sheet.
    Returns {"path", "width", "height", "clip", "frames"}.
    """
    posable = load_posable(glb_path)
    if anim is None:
        if not posable.clips:
            raise AutorigError(f"{glb_path} has no animations to make a GIF of")
        clip = posable.clips[0]
    else:
        clip = posable.clip(anim)
    n = int(min(max_frames, max(2, np.floor((clip.end - clip.start) * fps) + 1)))
    times = clip.start + np.arange(n) / fps
    times = np.minimum(times, clip.end)
    poses = posable.pose(clip, times)
    cams, _ = frame_cameras(poses, int(size))
    images = []
    for f in range(n):
        normals = vertex_normals(poses[f], posable.faces)
        views = [render_cell(poses[f], posable.faces, posable.face_colors, cams[v][f], posable.closed, normals) for v in VIEWS]
        img = np.concatenate(views, axis=1)
        draw_text(img, f"{clip.name} f{times[f] * posable.fps:.0f}", 4, 4, LABEL_COLOR)
        images.append(img)
    write_bytes_atomic(out_gif, gif_bytes(images, fps=fps))
    return {"path": str(out_gif), "width": int(images[0].shape[1]), "height": int(images[0].shape[0]), "clip": clip.name, "frames": n}
