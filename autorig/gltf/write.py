"""Writing a :class:`~autorig.gltf.model.GltfAsset` as one binary glTF (.glb).

Layout of every file (stable, so the same asset always gives the same bytes)::

    nodes      0 .. J-1  the joints, in skeleton order, named as the joints (TRS, defaults omitted)
               J         the skinned mesh node: at the scene root, identity transform
    scene 0    root joints in index order, then the mesh node
    skin 0     joints 0 .. J-1, inverse bind matrices, skeleton = the common root
    mesh 0     one triangle primitive: POSITION, NORMAL, TEXCOORD_0, JOINTS_0/WEIGHTS_0 (_1 above 4),
               morph targets (POSITION, NORMAL deltas) named in mesh.extras.targetNames
    animations in asset order; channels sorted by (joint, path), then morph weights;
               identical key times share one input accessor; extras.loop when the
               animation says whether it loops (glTF itself has no loop flag)

Every accessor has its own buffer view, each starting on a 4-byte boundary; vertex and
index views carry their target. Only accessors that need them (POSITION, animation inputs)
have min/max, computed from the stored float32 values. The generator is
``"autorig <version>"``; nothing depends on time, paths or dictionary order.

The JSON chunk is built here as plain dictionaries, written as pygltflib writes its documents
(properties in the order of its classes' fields, absent and empty ones left out, compact
separators): the same bytes for a fraction of the time its object-to-dict conversion takes.
pygltflib supplies the constants, and reads files back (:mod:`autorig.gltf.read`).
"""

from __future__ import annotations

import json
import os
import struct
from pathlib import Path

import numpy as np
import pygltflib as gl

from autorig import __version__
from autorig.errors import Location, ProblemList
from autorig.math.matrices import affine_inverse
from autorig.outputs import write_bytes_atomic

from .model import PATH_WIDTH, TRS_PATHS, Animation, GltfAsset, GltfError, SkinnedMesh
from .pose import joint_world_matrices_rest
from .prepare import (
    PreparedTrack,
    SkinWeights,
    check_array,
    check_path,
    check_skeleton,
    is_ancestor_or_self,
    prepare_skin_weights,
    prepare_track,
    prepare_tracks,
    root_of,
    unit_rows,
)

GENERATOR = f"autorig {__version__}"

_COMPONENT = {
    np.dtype(np.float32): gl.FLOAT,
    np.dtype(np.uint8): gl.UNSIGNED_BYTE,
    np.dtype(np.uint16): gl.UNSIGNED_SHORT,
    np.dtype(np.uint32): gl.UNSIGNED_INT,
}
_TYPE_BY_WIDTH = {1: gl.SCALAR, 2: gl.VEC2, 3: gl.VEC3, 4: gl.VEC4, 16: gl.MAT4}


def write_glb(asset: GltfAsset, path: str | os.PathLike) -> Path:
    """Write ``asset`` to ``path`` atomically (temporary file, then rename); returns the path.

    All checks run before anything touches the disk: a GltfError leaves no file behind,
    and an existing file at ``path`` is replaced only by a complete one.
    """
    return write_bytes_atomic(path, glb_bytes(asset))


def glb_bytes(asset: GltfAsset) -> bytes:
    """The complete .glb for ``asset`` (deterministic). Raises GltfError listing every problem."""
    document, blob = build_gltf(asset)
    return glb_container(document, blob)


def glb_container(document: dict, blob: bytes) -> bytes:
    """A .glb from its JSON ``document`` and binary ``blob`` (4-byte aligned views): the 12-byte header,
    the JSON chunk padded with spaces to 4 bytes, the BIN chunk."""
    text = json.dumps(_without_empty(document), separators=(",", ":"), allow_nan=False).encode("utf-8")
    text += b" " * (-len(text) % 4)
    length = 12 + 8 + len(text) + 8 + len(blob)
    return b"".join([b"glTF", struct.pack("<III", 2, length, len(text)), b"JSON", text,
                     struct.pack("<I", len(blob)), b"BIN\0", blob])


def _without_empty(properties: dict) -> dict:
    """``properties`` without the absent (None) and empty (``[]``, ``{}``, ``""``) values, recursively
    through objects and lists of objects (glTF leaves such properties out; pygltflib's rule)."""
    for key, value in list(properties.items()):
        if value is None or (hasattr(value, "__iter__") and len(value) == 0):
            del properties[key]
        elif isinstance(value, dict) and key != "extensions":
            _without_empty(value)
        elif isinstance(value, list):
            for item in value:
                if isinstance(item, dict):
                    _without_empty(item)
    return properties


class _Buffer:
    """The single binary buffer: appends 4-byte-aligned views and accessors (glTF JSON objects)."""

    def __init__(self):
        self.views: list[dict] = []
        self.accessors: list[dict] = []
        self.chunks: list[bytes] = []
        self.length = 0
        self._shared: dict[bytes, int] = {}

    def view(self, data: bytes, target: int | None) -> int:
        self.views.append({"buffer": 0, "byteOffset": self.length, "byteLength": len(data), "target": target})
        pad = -len(data) % 4
        self.chunks += (data, b"\0" * pad)  # (no copy of data to pad it)
        self.length += len(data) + pad
        return len(self.views) - 1

    def accessor(self, array: np.ndarray, *, width: int, target: int | None = None, normalized: bool = False,
                 min_max: bool = False, shared: bool = False) -> int:
        """An accessor over ``array`` (rows of ``width`` components); ``shared`` reuses identical data."""
        array = np.ascontiguousarray(array)
        data = array.astype(array.dtype.newbyteorder("<"), copy=False).tobytes()
        key = bytes(str((array.dtype.str, width, normalized)), "ascii") + data if shared else None
        if shared and key in self._shared:
            return self._shared[key]
        rows = array.reshape(-1, width)
        acc = {"bufferView": self.view(data, target), "byteOffset": 0, "componentType": _COMPONENT[array.dtype],
               "normalized": True if normalized else None, "count": rows.shape[0], "type": _TYPE_BY_WIDTH[width]}
        if min_max:
            # Exact float32 values as Python floats: the validator compares them bit for bit.
            acc["max"] = rows.max(axis=0).tolist()
            acc["min"] = rows.min(axis=0).tolist()
        self.accessors.append(acc)
        index = len(self.accessors) - 1
        if shared:
            self._shared[key] = index
        return index

    def blob(self) -> bytes:
        return b"".join(self.chunks)


def build_gltf(asset: GltfAsset) -> tuple[dict, bytes]:
    """The glTF JSON document (properties in glTF's usual order, absent ones None) and its binary
    blob. Raises GltfError before building anything."""
    problems = ProblemList()
    skel = check_skeleton(problems, asset.skeleton)
    problems.raise_if_any(GltfError)
    mesh_data = _prepare_mesh(problems, asset.mesh, skel) if asset.mesh is not None else None
    anims = _prepare_animations(problems, asset, skel)
    problems.raise_if_any(GltfError)

    buf = _Buffer()
    j = skel.count
    nodes = [_joint_node(skel, i) for i in range(j)]
    for i in range(j):
        nodes[i]["children"] = np.flatnonzero(skel.parents == i).tolist()
    scene_nodes = np.flatnonzero(skel.parents < 0).tolist()
    meshes, skins = [], []
    if mesh_data is not None:
        scene_nodes.append(j)
        _add_mesh(meshes, skins, nodes, buf, asset.mesh, mesh_data)
    animations = [_animation(buf, anim, mesh_node=j) for anim in anims]
    blob = buf.blob()
    document = {
        "extras": dict(asset.extras) if asset.extras else None,
        "accessors": buf.accessors, "animations": animations,
        "asset": {"generator": GENERATOR, "version": "2.0"},
        "bufferViews": buf.views, "buffers": [{"byteLength": len(blob)}],
        "meshes": meshes, "nodes": nodes, "scene": 0, "scenes": [{"name": asset.name, "nodes": scene_nodes}],
        "skins": skins,
    }
    return document, blob


def _joint_node(skel, i: int) -> dict:
    """A joint node with only its non-default TRS components."""
    t, r, s = skel.translation[i], skel.rotation[i], skel.scale[i]
    as_json = lambda v: (np.asarray(v, dtype=np.float64) + 0.0).tolist()  # noqa: E731  (+ 0.0: -0.0 → 0.0)
    return {"rotation": as_json(r) if np.any(r != (0.0, 0.0, 0.0, 1.0)) else None,
            "translation": as_json(t) if np.any(t != 0) else None,
            "scale": as_json(s) if np.any(s != 1) else None,
            "children": None, "name": skel.names[i]}


# --------------------------------------------------------------------------- mesh

def _prepare_mesh(problems: ProblemList, mesh: SkinnedMesh, skel) -> dict | None:
    """Checked float32 / integer arrays for every mesh accessor, or None after a problem."""
    where = "mesh"
    pos = check_array(problems, f"{where}.positions", mesh.positions, (None, 3))
    if pos is None:
        return None
    v = pos.shape[0]
    if v == 0:
        problems.add("has no vertices", Location(path=f"{where}.positions"))
        return None
    out: dict = {"positions": pos.astype(np.float32)}
    idx = check_array(problems, f"{where}.indices", mesh.indices, (None, 3), np.int64)
    if idx is not None:
        if idx.shape[0] == 0 or np.any((idx < 0) | (idx >= v)):
            problems.add(f"triangle indices must be 0..{v - 1} and there must be at least one triangle",
                         Location(path=f"{where}.indices"))
        else:
            # ushort cannot hold 65535 (the primitive-restart value), so it serves up to 65535 vertices.
            out["indices"] = idx.astype(np.uint16 if v <= 65535 else np.uint32).reshape(-1)
    if mesh.normals is not None:
        n = check_array(problems, f"{where}.normals", mesh.normals, (v, 3))
        if n is not None:
            n = unit_rows(problems, f"{where}.normals", n, "normals")
        if n is not None:
            out["normals"] = n.astype(np.float32)
    if mesh.uvs is not None:
        uv = check_array(problems, f"{where}.uvs", mesh.uvs, (v, 2))
        if uv is not None:
            out["uvs"] = uv.astype(np.float32)
    skin: SkinWeights | None = prepare_skin_weights(problems, mesh.joints, mesh.weights, skel.count, v,
                                                    mesh.weight_format)
    out["skin"] = skin
    ibm = mesh.inverse_bind_matrices
    if ibm is None:
        ibm = affine_inverse(joint_world_matrices_rest(skel))
    else:
        ibm = check_array(problems, f"{where}.inverse_bind_matrices", ibm, (skel.count, 4, 4))
    if ibm is not None:
        if np.max(np.abs(ibm[:, 3, :] - (0.0, 0.0, 0.0, 1.0))) > 1e-6:
            problems.add("inverse bind matrices must have the bottom row 0 0 0 1 (affine)",
                         Location(path=f"{where}.inverse_bind_matrices"))
        ibm = ibm.copy()
        ibm[:, 3, :] = (0.0, 0.0, 0.0, 1.0)
        out["ibm"] = ibm
    roots = {root_of(skel.parents, i) for i in range(skel.count)}
    if len(roots) > 1:
        problems.add(f"skin joints need one common root; the skeleton has {len(roots)} roots "
                     f"({', '.join(skel.names[r] for r in sorted(roots))})", Location(path="skeleton.parents"),
                     hint="add a root joint above them")
    else:
        root = roots.pop()
        sr = root if mesh.skeleton_root is None else int(mesh.skeleton_root)
        if not 0 <= sr < skel.count or not is_ancestor_or_self(skel.parents, root, sr) or any(
                not is_ancestor_or_self(skel.parents, sr, i) for i in range(skel.count)):
            problems.add(f"skeleton_root {mesh.skeleton_root} is not an ancestor of every joint",
                         Location(path=f"{where}.skeleton_root"))
        out["skeleton_root"] = sr
    targets = []
    names = []
    for m, tgt in enumerate(mesh.morph_targets):
        tw = f"{where}.morph_targets[{m}]"
        if not isinstance(tgt.name, str) or not tgt.name:
            problems.add("morph target needs a non-empty name", Location(path=tw))
        names.append(tgt.name)
        dp = check_array(problems, f"{tw}.position_deltas", tgt.position_deltas, (v, 3))
        dn = None
        if tgt.normal_deltas is not None:
            dn = check_array(problems, f"{tw}.normal_deltas", tgt.normal_deltas, (v, 3))
        if not np.isfinite(tgt.default_weight):
            problems.add("default_weight is not finite", Location(path=tw))
        targets.append((dp if dp is None else dp.astype(np.float32), None if dn is None else dn.astype(np.float32)))
    if len(set(names)) != len(names):
        problems.add("morph target names must be unique", Location(path=f"{where}.morph_targets"))
    if targets and any(dn is None for _, dn in targets) and any(dn is not None for _, dn in targets):
        problems.add("either every morph target has normal deltas or none has (glTF: same attributes per target)",
                     Location(path=f"{where}.morph_targets"))
    out["targets"] = targets
    return out


def _add_mesh(meshes: list, skins: list, nodes: list, buf: _Buffer, mesh: SkinnedMesh, data: dict) -> None:
    """Mesh 0, skin 0 and the mesh node (appended to ``nodes``), their data into ``buf``."""
    attrs = {"POSITION": buf.accessor(data["positions"], width=3, target=gl.ARRAY_BUFFER, min_max=True)}
    if "normals" in data:
        attrs["NORMAL"] = buf.accessor(data["normals"], width=3, target=gl.ARRAY_BUFFER)
    if "uvs" in data:
        attrs["TEXCOORD_0"] = buf.accessor(data["uvs"], width=2, target=gl.ARRAY_BUFFER)
    skin: SkinWeights = data["skin"]
    normalized = skin.format != "float"
    for s in range(skin.joints.shape[1] // 4):
        cols = slice(4 * s, 4 * s + 4)
        attrs[f"JOINTS_{s}"] = buf.accessor(skin.joints[:, cols], width=4, target=gl.ARRAY_BUFFER)
        attrs[f"WEIGHTS_{s}"] = buf.accessor(skin.weights[:, cols], width=4, target=gl.ARRAY_BUFFER,
                                             normalized=normalized)
    prim = {"attributes": attrs,
            "indices": buf.accessor(data["indices"], width=1, target=gl.ELEMENT_ARRAY_BUFFER),
            "mode": gl.TRIANGLES, "targets": None}
    gmesh = {"extras": None, "primitives": [prim], "weights": None, "name": mesh.name}
    if data["targets"]:
        prim["targets"] = []
        for dp, dn in data["targets"]:
            tgt = {"POSITION": buf.accessor(dp, width=3, target=gl.ARRAY_BUFFER, min_max=True)}
            if dn is not None:
                tgt["NORMAL"] = buf.accessor(dn, width=3, target=gl.ARRAY_BUFFER)
            prim["targets"].append(tgt)
        gmesh["extras"] = {"targetNames": [t.name for t in mesh.morph_targets]}
        gmesh["weights"] = [float(t.default_weight) for t in mesh.morph_targets]
    meshes.append(gmesh)
    # Column vectors in numpy; glTF stores each matrix column-major, i.e. the transpose row by row.
    ibm = np.ascontiguousarray(np.transpose(data["ibm"], (0, 2, 1)), dtype=np.float32)
    skins.append({"inverseBindMatrices": buf.accessor(ibm, width=16), "skeleton": data["skeleton_root"],
                  "joints": list(range(ibm.shape[0]))})
    nodes.append({"mesh": 0, "skin": 0, "name": mesh.name})


# --------------------------------------------------------------------------- animations

def _prepare_animations(problems: ProblemList, asset: GltfAsset, skel) -> list:
    """Per animation: (name, [(joint, path, PreparedTrack)] sorted, morph PreparedTrack or None)."""
    if skel is None:
        return []
    out = []
    seen_names = set()
    morph_count = len(asset.mesh.morph_targets) if asset.mesh is not None else 0
    for a, anim in enumerate(asset.animations):
        where = f"animations[{anim.name!r}]"
        if not isinstance(anim, Animation) or not anim.name:
            problems.add("animation needs a non-empty name", Location(path=f"animations[{a}]"))
            continue
        if anim.name in seen_names:
            problems.add("animation names must be unique", Location(path=where))
        seen_names.add(anim.name)
        if not anim.channels and anim.morph_weights is None:
            problems.add("animation has no tracks (glTF needs at least one channel)", Location(path=where))
            continue
        channels = []
        seen = set()
        # every plain valid track at once; the others (None) one by one below, reporting their problems
        fast = prepare_tracks([(ch.track, PATH_WIDTH[ch.path] if ch.path in TRS_PATHS else 0, ch.path == "rotation")
                               for ch in anim.channels])
        for c, ch in enumerate(anim.channels):
            cw = f"{where}.channels[{c}]"
            if not check_path(problems, cw, ch.path):
                continue
            try:
                joint = skel.resolve(ch.joint)
            except GltfError as exc:
                problems.add(exc.problems[0].message, Location(path=cw), exc.problems[0].hint)
                continue
            if (joint, ch.path) in seen:
                problems.add(f"{skel.names[joint]}.{ch.path} is animated twice in one animation", Location(path=cw))
                continue
            seen.add((joint, ch.path))
            tr = fast[c] if fast[c] is not None else prepare_track(
                problems, f"{cw}<{skel.names[joint]}.{ch.path}>", ch.track, PATH_WIDTH[ch.path], ch.path == "rotation")
            if tr is not None:
                channels.append((joint, TRS_PATHS.index(ch.path), ch.path, tr))
        channels.sort(key=lambda x: (x[0], x[1]))
        morph = None
        if anim.morph_weights is not None:
            if morph_count == 0:
                problems.add("morph weight track but the mesh has no morph targets", Location(path=where))
            else:
                morph = prepare_track(problems, f"{where}.morph_weights", anim.morph_weights, morph_count, False)
        if anim.loop is not None and not isinstance(anim.loop, (bool, np.bool_)):
            problems.add(f"loop must be true, false or None, got {anim.loop!r}", Location(path=where))
        out.append((anim.name, [(j, p, tr) for j, _, p, tr in channels], morph,
                    None if anim.loop is None else bool(anim.loop)))
    return out


def _animation(buf: _Buffer, anim, mesh_node: int) -> dict:
    """One glTF animation, its keys into ``buf``."""
    name, channels, morph, loop = anim
    samplers, targets = [], []
    # glTF has no loop flag: extras are where applications put their own data
    ganim = {"extras": None if loop is None else {"loop": loop}, "name": name, "channels": targets,
             "samplers": samplers}

    def sampler(track: PreparedTrack, width: int) -> int:
        inp = buf.accessor(track.times, width=1, min_max=True, shared=True)
        rows = track.output_rows()
        out = buf.accessor(rows.reshape(-1) if width == 1 else rows, width=width)
        samplers.append({"input": inp, "interpolation": track.interpolation, "output": out})
        return len(samplers) - 1

    for joint, path, track in channels:
        targets.append({"sampler": sampler(track, PATH_WIDTH[path]), "target": {"node": joint, "path": path}})
    if morph is not None:  # weights: targets × keys scalars
        targets.append({"sampler": sampler(morph, 1), "target": {"node": mesh_node, "path": "weights"}})
    return ganim
