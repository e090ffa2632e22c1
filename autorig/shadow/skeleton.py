"""The game ("shadow") skeleton: a clean joint hierarchy that follows the rig's deform joints (thesis 4.5).

Engines get joints only: no controls, IK handles, groups or helpers. By default
every deform joint is kept under its own name; the spec can exclude joints
(their children go to the nearest kept ancestor), rename them, reparent them
and add tip joints at chain ends. Each shadow joint follows its rig joint in
world space, so a bake is exact whatever the two hierarchies are
(``local = inv(W_shadow_parent) @ W_rig_joint``).

Two things a Maya rig allows cannot be held by glTF's translation/rotation/scale
nodes (rigging-math.md §10): segment scale compensation, and non-uniform scale
on a joint whose children are rotated (it would need shear). ``shadow.scale``
says what becomes of a joint whose ``scale`` is driven in the rig (the ribbon
spine's squash and stretch, stretchy limbs):

- ``leaf`` (the default): the joint keeps its place in the rig's hierarchy, which
  IK, ragdolls and retargeting want, but follows only its rig joint's translation
  and rotation (:func:`without_scale`); a leaf child ``NAME_scale`` carries the
  full world, scale included, and takes the joint's skin weights. Its children
  then sit under an unscaled parent, so every local is plain TRS: exact.
- ``flatten``: the joint becomes a leaf: its children are reparented to its
  nearest unscaled ancestor, which is exact too but flattens the hierarchy.
- ``keep``: the rig's hierarchy as it is; the bake solves each child's local
  against its parent's scaled world as the engine composes it
  (``autorig.shadow.bake.engine_locals``): positions are exact, and shear the
  local would need is dropped within a world-space budget, refused beyond it.

Engine profiles decide a few rules: a single root joint at the origin (added
as ``root`` when the skeleton has several roots or its root is elsewhere),
and how many influences a vertex may have.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from autorig.errors import SpecError, did_you_mean
from autorig.math import frame_from_axes


@dataclass(frozen=True)
class Profile:
    """What an engine expects of a skeleton and a skin."""

    name: str
    single_root: bool
    max_influences: int
    notes: str
    #: Appended to a looping clip's animation name, for engines that read looping from names.
    loop_suffix: str = ""


PROFILES: dict[str, Profile] = {
    "generic": Profile("generic", single_root=False, max_influences=8,
                       notes="glTF as is: any number of roots, up to 8 influences (JOINTS_1/WEIGHTS_1)."),
    "unity": Profile("unity", single_root=True, max_influences=4,
                     notes="Unity's importer: 4 bones per vertex by default; a single root for Generic rigs "
                           "and root motion."),
    "unreal": Profile("unreal", single_root=True, max_influences=8,
                      notes="Unreal: exactly one root bone, which carries root motion; glTF metres become "
                            "centimetres on import."),
    "godot": Profile("godot", single_root=True, max_influences=4,
                     notes="Godot 4: one Skeleton3D; rest = bind pose = frame 0; looping clips are named "
                           "NAME_loop, which Godot's importer plays as looping (and shows as NAME).",
                     loop_suffix="_loop"),
}

#: Godot's glTF importer loops an animation whose name (in any case) begins or ends with one of these.
GODOT_LOOP_WORDS = ("loop", "cycle")


def animation_name(engine: Profile, name: str, loop: bool) -> str:
    """The glTF animation name of a clip under ``engine``'s naming rule.

    Every profile writes the loop flag as the animation's ``extras.loop``; a profile with a
    ``loop_suffix`` (godot: ``_loop``) also appends it to a looping clip's name, unless the name
    already reads as looping (begins or ends with ``loop`` or ``cycle``, as Godot tests it).
    """
    if not loop or not engine.loop_suffix:
        return name
    lower = name.lower()
    if any(lower.startswith(w) or lower.endswith(w) for w in GODOT_LOOP_WORDS):
        return name
    return name + engine.loop_suffix


def profile(name: str) -> Profile:
    try:
        return PROFILES[name]
    except KeyError:
        raise SpecError(f"unknown engine profile {name!r}", hint=did_you_mean(name, PROFILES)) from None


@dataclass(frozen=True)
class ShadowSkeleton:
    """The game skeleton and how it maps onto the rig.

    ``names`` (S,) game joint names; ``parents`` (S,) int, -1 for roots;
    ``source`` (S,) index into the rig's deform joints, or -1 for a joint the
    shadow skeleton adds (root, tips); ``offset`` (S, 4, 4): a tip's world is
    ``W_source @ offset`` (identity for the others); ``rest_world`` (S, 4, 4).
    ``skin_map`` (J,) maps each rig deform joint to the shadow joint that takes
    its skin weights (itself, or its nearest kept ancestor).
    """

    names: tuple[str, ...]
    parents: np.ndarray
    source: np.ndarray
    offset: np.ndarray
    rest_world: np.ndarray
    skin_map: np.ndarray
    root_motion: int | None = None   # shadow index of the joint carrying root motion
    hips: int | None = None          # rig deform joint whose motion the root takes
    notes: tuple[str, ...] = field(default_factory=tuple)
    root_heading: str = "smoothed"   # how the root motion joint turns: smoothed | hips | none
    root_window: float | str = "cycle"  # seconds of the smoothed heading's moving average, or "cycle"
    #: (S,) bool: joints that follow their rig joint's translation and rotation but not its scale
    #: (``shadow.scale: leaf``; the scale is on their ``NAME_scale`` leaf); None: none do
    unscaled: np.ndarray | None = None

    @property
    def count(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        return self.names.index(name)


def build_shadow_skeleton(rig_names, rig_parents, rest_world, options, *, scaled=(), hips: str | None = None,
                          engine: Profile | None = None) -> ShadowSkeleton:
    """The shadow skeleton of a rig's deform joints.

    ``rig_names`` (J,), ``rig_parents`` (J,) int, ``rest_world`` (J, 4, 4) rest world matrices;
    ``options``: the spec's ``shadow`` block (:class:`autorig.spec.models.Shadow`); ``scaled``: rig
    joints whose scale is driven (what becomes of them: ``options.scale``, see the module docstring);
    ``hips``: the joint whose ground-plane motion becomes root motion.
    """
    names = list(rig_names)
    parents = np.asarray(rig_parents, dtype=np.int64)
    engine = engine or profile(options.profile)
    excluded = set(options.exclude)
    mode = options.scale
    leaf_scaled = [n for n in names if n in scaled and n not in excluded] if mode == "leaf" else []
    if mode in ("keep", "leaf"):
        scaled = ()  # the rig's hierarchy as it is: the bake compensates scale (keep) or it moves to leaves (leaf)
    notes: list[str] = []
    keep = [n for n in names if n not in excluded]
    index = {n: i for i, n in enumerate(names)}

    def kept_ancestor(i: int, avoid_scaled: bool) -> int:
        p = int(parents[i])
        while p >= 0 and (names[p] in excluded or (avoid_scaled and names[p] in scaled)):
            p = int(parents[p])
        return p

    shadow_parent: dict[str, str | None] = {}
    flattened: list[str] = []
    for n in keep:
        i = index[n]
        if n in options.reparent:
            shadow_parent[n] = options.reparent[n]
            continue
        p = kept_ancestor(i, avoid_scaled=False)
        if p >= 0 and names[p] in scaled:
            q = kept_ancestor(i, avoid_scaled=True)
            flattened.append(f"{n} → {names[q] if q >= 0 else 'root'}")
            p = q
        shadow_parent[n] = names[p] if p >= 0 else None
    if flattened:
        notes.append(f"{len(flattened)} joints moved up past parents whose scale the rig animates, because glTF "
                     f"cannot compensate segment scale (the bake stays exact; shadow.scale: keep keeps the "
                     f"hierarchy where the scale allows it): {', '.join(flattened)}")

    order = _parents_first(keep, shadow_parent)
    out_names: list[str] = []
    out_parents: list[int] = []
    source: list[int] = []
    offsets: list[np.ndarray] = []
    worlds: list[np.ndarray] = []
    position: dict[str, int] = {}

    roots = [n for n in order if shadow_parent[n] is None]
    add_root = engine.single_root and (len(roots) > 1 or not np.allclose(rest_world[index[roots[0]]][:3, 3], 0.0)
                                        if roots else False)
    root_motion_index = None
    if add_root or (options.root_motion and roots and not _is_origin_root(rest_world[index[roots[0]]])):
        out_names.append(_unique("root", set(names)))
        out_parents.append(-1)
        source.append(-1)
        offsets.append(np.eye(4))
        worlds.append(np.eye(4))
        notes.append(f"added root joint {out_names[0]!r} at the origin ({engine.name} profile"
                     f"{', root motion' if options.root_motion else ''})")
        root_motion_index = 0
    for n in order:
        i = index[n]
        p = shadow_parent[n]
        position[n] = len(out_names)
        out_names.append(options.rename.get(n, n))
        out_parents.append(position[p] if p is not None else (0 if root_motion_index == 0 else -1))
        source.append(i)
        offsets.append(np.eye(4))
        worlds.append(rest_world[i])
    if options.root_motion and root_motion_index is None:
        root_motion_index = position[roots[0]]

    if options.add_tips:
        has_child = {int(p) for p in out_parents if p >= 0}
        for s in range(len(out_names)):
            if s in has_child or source[s] < 0:
                continue
            tip_offset = np.eye(4)
            parent = out_parents[s]
            length = np.linalg.norm(worlds[s][:3, 3] - worlds[parent][:3, 3]) if parent >= 0 else 0.1
            tip_offset[0, 3] = max(length * 0.5, 1e-3)  # along the joint's aim axis (X)
            out_names.append(_unique(f"{out_names[s]}_end", set(out_names)))
            out_parents.append(s)
            source.append(source[s])
            offsets.append(tip_offset)
            worlds.append(worlds[s] @ tip_offset)

    # shadow.scale: leaf: a scaled joint keeps its place without its scale, which a leaf child carries
    unscaled = np.zeros(len(out_names) + len(leaf_scaled), dtype=bool)
    skin_position = dict(position)
    for n in leaf_scaled:
        unscaled[position[n]] = True
        worlds[position[n]] = without_scale(rest_world[index[n]])
        skin_position[n] = len(out_names)
        out_names.append(_unique(f"{options.rename.get(n, n)}_scale", set(out_names) | set(names)))
        out_parents.append(position[n])
        source.append(index[n])
        offsets.append(np.eye(4))
        worlds.append(rest_world[index[n]])
    if leaf_scaled:
        notes.append(f"{len(leaf_scaled)} joints whose scale the rig animates keep their place in the hierarchy "
                     f"without it; a leaf joint NAME_scale under each carries the scale and its skin weights: "
                     f"{', '.join(leaf_scaled)}")

    skin_map = np.empty(len(names), dtype=np.int64)
    for i, n in enumerate(names):
        j = i
        while j >= 0 and names[j] in excluded:
            j = int(parents[j])
        skin_map[i] = skin_position[names[j]] if j >= 0 else (0 if root_motion_index == 0 else position[keep[0]])

    _check_names(out_names)
    hips_index = index[hips] if hips is not None and hips in index else None
    return ShadowSkeleton(tuple(out_names), np.asarray(out_parents, dtype=np.int64), np.asarray(source),
                          np.stack(offsets), np.stack(worlds), skin_map, root_motion_index if options.root_motion
                          else None, hips_index, tuple(notes),
                          root_heading=options.root_motion_heading, root_window=options.root_motion_window,
                          unscaled=unscaled if unscaled.any() else None)


def without_scale(world: np.ndarray) -> np.ndarray:
    """World matrices ``(..., 4, 4)`` with their 3×3 replaced by its rotation (the X column's direction,
    then Y made perpendicular: the same rotation :func:`autorig.math.decompose` takes), translation kept."""
    out = np.array(world, dtype=np.float64, copy=True)
    out[..., :3, :3] = frame_from_axes(world[..., :3, 0], world[..., :3, 1])
    return out


def rotation_components(w: np.ndarray) -> np.ndarray:
    """The rotation :func:`without_scale` keeps, as components ``(3, 3, ...)`` (``r[i, j]`` entry (i, j)),
    of matrices given as components ``w (3, ≥2, ...)`` (``w[i, j]`` entry (i, j): the bake's layout)."""
    r = frame_from_axes(np.moveaxis(w[:, 0], 0, -1), np.moveaxis(w[:, 1], 0, -1))  # (..., 3, 3)
    return np.moveaxis(r, (-2, -1), (0, 1))


def _is_origin_root(world: np.ndarray) -> bool:
    return bool(np.allclose(world[:3, 3], 0.0, atol=1e-9))


def _unique(name: str, taken: set[str]) -> str:
    candidate, i = name, 1
    while candidate in taken:
        candidate = f"{name}_{i}"
        i += 1
    return candidate


def _parents_first(names: list[str], parent: dict[str, str | None]) -> list[str]:
    placed: list[str] = []
    done: set[str] = set()
    visiting: set[str] = set()

    def visit(n: str) -> None:
        if n in done:
            return
        if n in visiting:
            raise SpecError(f"shadow.reparent makes a cycle through joint {n!r}")
        visiting.add(n)
        p = parent.get(n)
        if p is not None:
            if p not in parent:
                raise SpecError(f"shadow.reparent: joint {n!r} is reparented to {p!r}, which is not in the "
                                "game skeleton (excluded?)")
            visit(p)
        visiting.discard(n)
        done.add(n)
        placed.append(n)

    for n in names:
        visit(n)
    return placed


def _check_names(names: list[str]) -> None:
    seen: dict[str, int] = {}
    for n in names:
        seen[n] = seen.get(n, 0) + 1
    dupes = [n for n, c in seen.items() if c > 1]
    if dupes:
        raise SpecError(f"shadow.rename gives several joints the same name: {', '.join(sorted(dupes))}")
