"""Rest joints from the spec: positions, automatic orientation, mirrored behaviour.

The thesis orients a chain (3.3.6) by aiming every joint at the next one with
an aim constraint whose up object sits in the chain's plane, then freezing the
result so it lands in jointOrient with rotate zeroed; the last joint takes its
parent's orientation. We compute the same frames directly:

- the **aim axis** (X by default) points at the joint's child (``aim_at``, or
  the first child declared);
- the **up axis** (Y by default) follows the normal of the chain's plane. For a
  limb (the 3-joint chain of a ``soft_ik_leg`` or ``ikfk_arm``) that is the plane
  through its three joints – or, when the limb is straight, the plane through its
  ends and its pole position. For other joints it is the plane of the nearest
  bend along the chain (at the joint, else at its child); where the chain is
  straight the previous joint's normal carries on, and a chain straight from its
  start uses the world axis least parallel to it (X before Y before Z), so a
  straight spine gets one stable plane along its whole length. Signs are kept
  consistent along a chain (no 180° flips between neighbours); a chain's first
  normal points along that reference axis' positive side;
- a joint without children takes its parent's orientation (jointOrient zero);
- a joint made by mirroring takes the **behaviour** mirror of its source
  (thesis 3.1.2; Maya's "Behavior" mirror): every axis is the reflection of the
  source's axis across X = 0, negated, ``R_twin = −S·R_source`` with
  ``S = diag(−1, 1, 1)``. The same local rotation on both sides then moves them
  as mirror images. Compared with a plain reflection that keeps X toward the child,
  it is the 180° turn of the orientation the thesis describes.

Results are in world space at rest: the joint's local matrix is
``T @ JO`` (rotate zero, scale one), ``W = W_parent @ T @ JO``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np

from autorig.math import (
    cross, dot, euler_to_matrix, least_parallel_axis, look_at_frame, matrix_to_euler, norm, normalize,
    orthogonalize, rotation_order_index,
)
from autorig.spec.loader import STRAIGHT_SIN
from autorig.spec.models import RigSpec

_AXES = {"x": np.array([1.0, 0.0, 0.0]), "y": np.array([0.0, 1.0, 0.0]), "z": np.array([0.0, 0.0, 1.0])}
#: Reflection across the YZ plane (X = 0).
MIRROR_X = np.diag([-1.0, 1.0, 1.0])


@dataclass(frozen=True)
class RestJoint:
    """One joint at rest.

    ``world`` (4, 4) rest world matrix; ``translate`` (3,) local translate in the
    parent's frame (meters); ``joint_orient`` (3,) jointOrient in radians (XYZ
    order, as Maya composes it); rotate is zero at rest.
    """

    name: str
    parent: str | None
    world: np.ndarray
    translate: np.ndarray
    joint_orient: np.ndarray
    rotate_order: str
    mirror_source: str | None = None


@dataclass(frozen=True)
class RestSkeleton:
    """Every rest joint as arrays, parents before children.

    ``parents`` (J,) int, −1 for a root; ``world`` (J, 4, 4); ``translate`` (J, 3);
    ``joint_orient`` (J, 3) radians; ``rotate_order`` (J,) Maya enum ints (0 xyz … 5 zyx).
    """

    names: tuple[str, ...]
    parents: np.ndarray
    world: np.ndarray
    translate: np.ndarray
    joint_orient: np.ndarray
    rotate_order: np.ndarray
    rotate_order_names: tuple[str, ...]
    mirror_sources: tuple[str | None, ...]
    _indices: dict[str, int] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        # Read-only views: every component reads the rest pose, so none may change it under the others.
        for f in fields(self):
            value = getattr(self, f.name) if f.init else None
            if isinstance(value, np.ndarray) and value.flags.writeable:
                view = value.view()
                view.flags.writeable = False
                object.__setattr__(self, f.name, view)
        object.__setattr__(self, "_indices", {n: i for i, n in enumerate(self.names)})

    def index(self, name: str) -> int:
        """Index of the joint called ``name`` (KeyError if absent)."""
        return self._indices[name]

    def __len__(self) -> int:
        return len(self.names)

    def joint(self, name: str) -> RestJoint:
        """The rest joint called ``name``."""
        i = self.index(name)
        p = int(self.parents[i])
        return RestJoint(self.names[i], self.names[p] if p >= 0 else None, self.world[i], self.translate[i],
                         self.joint_orient[i], self.rotate_order_names[i], self.mirror_sources[i])

    @property
    def joints(self) -> list[RestJoint]:
        """Every joint as a :class:`RestJoint`, parents first."""
        return [self.joint(n) for n in self.names]


@dataclass(frozen=True)
class Limb:
    """A 3-joint limb whose plane orients all three joints; ``pole`` (3,) or None."""

    joints: tuple[str, str, str]
    pole: np.ndarray | None = None


def rest_skeleton(spec: RigSpec) -> RestSkeleton:
    """Rest joints of a loaded (expanded, meters) spec."""
    joints = spec.skeleton.joints
    limbs = [Limb(tuple(c.chain), None if c.pole.position is None else np.asarray(c.pole.position, float))
             for c in spec.components if getattr(c, "is_limb", False) and c.mirror_source is None]
    explicit = {j.name: np.radians(np.asarray(j.orient, float)) for j in joints if j.orient is not None}
    return orient_skeleton(
        names=[j.name for j in joints],
        parents=[j.parent for j in joints],
        positions=np.asarray([j.position for j in joints], float),
        rotate_orders=[j.rotate_order for j in joints],
        aim_axis=spec.skeleton.orient.aim,
        up_axis=spec.skeleton.orient.up,
        aim_at=_default_aims(spec),
        limbs=limbs,
        explicit=explicit,
        mirror_sources={j.name: j.mirror_source for j in joints if j.mirror_source is not None},
    )


def _default_aims(spec: RigSpec) -> dict[str, str]:
    """Which child each joint aims at: ``aim_at`` when given; a center joint prefers its first center child.

    So a pelvis aims up the spine and a chest up the neck whatever order the
    legs, clavicles and spine are declared in.
    """
    rule = spec.skeleton.mirror
    joints = spec.skeleton.joints

    def sided(name: str) -> bool:
        return rule is not None and (rule.is_declared_side(name) or rule.is_mirrored_side(name))

    out: dict[str, str] = {}
    for j in joints:
        if j.aim_at is not None:
            out[j.name] = j.aim_at
        elif not sided(j.name):
            center = [c.name for c in joints if c.parent == j.name and not sided(c.name)]
            if center:
                out[j.name] = center[0]
    return out


def orient_skeleton(names, parents, positions, rotate_orders=None, aim_axis="x", up_axis="y", aim_at=None,
                    limbs=(), explicit=None, mirror_sources=None) -> RestSkeleton:
    """Orient joints automatically and freeze the result into jointOrient.

    ``names`` (J,) and ``parents`` (J,) (None for roots) in any order;
    ``positions`` (J, 3) world rest positions; ``explicit`` maps a name to a world
    orientation as XYZ Euler radians (3,); ``mirror_sources`` maps a mirrored
    joint to its source, whose orientation it behaviour-mirrors. The spec loader
    has already rejected cycles and unknown parents.
    """
    names = list(names)
    parents = list(parents)
    positions = np.asarray(positions, float).reshape(len(names), 3)
    rotate_orders = list(rotate_orders) if rotate_orders is not None else ["xyz"] * len(names)
    aim_at = dict(aim_at or {})
    explicit = dict(explicit or {})
    mirror_sources = dict(mirror_sources or {})

    order = _parents_first(names, parents)
    pos = {n: positions[i] for i, n in enumerate(names)}
    parent_of = dict(zip(names, parents))
    children: dict[str, list[str]] = {n: [] for n in names}
    for n in names:
        if parent_of[n] is not None:
            children[parent_of[n]].append(n)
    aim_child = {n: (aim_at.get(n) or (children[n][0] if children[n] else None)) for n in names}

    limb_normal = _limb_normals(limbs, pos)
    rot: dict[str, np.ndarray] = {}
    normal: dict[str, np.ndarray] = {}  # the up direction each oriented joint used
    aim_axis_v, up_axis_v = _AXES[aim_axis], _AXES[up_axis]

    def orient(n: str) -> None:
        """Fill rot[n] and normal[n]; what n depends on (its parent, a twin's source) comes first."""
        if n in rot:
            return
        parent = parent_of[n]
        if parent is not None:
            orient(parent)
        source = mirror_sources.get(n)
        if source is not None and source in pos:
            orient(source)
            rot[n] = -MIRROR_X @ rot[source]
        elif n in explicit:
            rot[n] = euler_to_matrix(explicit[n], "xyz")
        elif aim_child[n] is None:
            rot[n] = rot[parent] if parent is not None else np.eye(3)
        else:
            aim = normalize(pos[aim_child[n]] - pos[n])
            up = _up_direction(n, aim, pos, parent_of, aim_child, limb_normal, normal)
            rot[n] = look_at_frame(aim, up, aim_axis_v, up_axis_v)
        normal[n] = rot[n] @ up_axis_v

    for n in order:
        orient(n)

    world = np.zeros((len(order), 4, 4))
    translate = np.zeros((len(order), 3))
    joint_orient = np.zeros((len(order), 3))
    index = {n: k for k, n in enumerate(order)}
    for k, n in enumerate(order):
        world[k, :3, :3] = rot[n]
        world[k, :3, 3] = pos[n]
        world[k, 3, 3] = 1.0
        parent = parent_of[n]
        if parent is None:
            translate[k] = pos[n]
            joint_orient[k] = matrix_to_euler(rot[n], "xyz")
        else:
            r_parent = rot[parent]
            translate[k] = r_parent.T @ (pos[n] - pos[parent])  # rest scale is one: rigid inverse
            joint_orient[k] = matrix_to_euler(r_parent.T @ rot[n], "xyz")
    ro_by_name = dict(zip(names, rotate_orders))
    return RestSkeleton(
        names=tuple(order),
        parents=np.array([index[parent_of[n]] if parent_of[n] is not None else -1 for n in order], dtype=np.int64),
        world=world,
        translate=translate,
        joint_orient=joint_orient,
        rotate_order=np.array([rotation_order_index(ro_by_name[n]) for n in order], dtype=np.int64),
        rotate_order_names=tuple(ro_by_name[n] for n in order),
        mirror_sources=tuple(mirror_sources.get(n) for n in order),
    )


def rest_local_matrices(skeleton: RestSkeleton) -> np.ndarray:
    """Local rest matrices ``T @ JO`` (J, 4, 4) (rotate zero, scale one)."""
    m = np.zeros((len(skeleton), 4, 4))
    m[:, :3, :3] = euler_to_matrix(skeleton.joint_orient, "xyz")
    m[:, :3, 3] = skeleton.translate
    m[:, 3, 3] = 1.0
    return m


# --------------------------------------------------------------------------- helpers


def _parents_first(names: list[str], parents: list[str | None]) -> list[str]:
    """Names ordered so every parent precedes its children (declaration order otherwise)."""
    parent_of = dict(zip(names, parents))
    done: set[str] = set()
    out: list[str] = []
    for n in names:
        stack = []
        m: str | None = n
        while m is not None and m not in done:
            stack.append(m)
            m = parent_of.get(m)
        for s in reversed(stack):
            done.add(s)
            out.append(s)
    return out


def _bend_normal(a, b, c) -> np.ndarray | None:
    """Unit normal ``(b − a) × (c − b)`` of the bend at ``b``, or None when straight."""
    u, v = b - a, c - b
    nu, nv = float(norm(u)), float(norm(v))
    if nu == 0.0 or nv == 0.0:
        return None
    n = cross(u, v)
    if float(norm(n)) / (nu * nv) < STRAIGHT_SIN:
        return None
    return normalize(n)


def _limb_normals(limbs, pos) -> dict[str, np.ndarray]:
    """The plane normal each limb joint follows, signed toward the chain's reference axis."""
    out: dict[str, np.ndarray] = {}
    for limb in limbs:
        a, b, c = (pos.get(n) for n in limb.joints)
        if a is None or b is None or c is None:
            continue
        n = _bend_normal(a, b, c)
        if n is None and limb.pole is not None:
            # straight: the plane through the chain's ends and the pole, signed as if the
            # middle joint were bent toward the pole, (p − a) × (c − a)
            side = cross(limb.pole - a, c - a)
            n = normalize(side) if float(norm(side)) > 0.0 else None
        if n is None:
            continue  # straight and no pole: the generic rule applies (preferred angle bends it)
        reference = least_parallel_axis(c - a)
        if float(dot(n, reference)) < 0.0:
            n = -n
        for name in limb.joints:
            out[name] = n
    return out


def _up_direction(n, aim, pos, parent_of, aim_child, limb_normal, normal) -> np.ndarray:
    """The direction joint ``n``'s up axis follows (see the module docstring)."""
    if n in limb_normal:
        up = orthogonalize(limb_normal[n], aim)
        if float(norm(up)) > 0.0:
            return up
    parent = parent_of[n]
    continues = parent is not None and aim_child.get(parent) == n  # n extends its parent's chain
    previous = normal.get(parent) if continues else None

    candidates = []
    if continues:
        candidates.append(_bend_normal(pos[parent], pos[n], pos[aim_child[n]]))
    grandchild = aim_child.get(aim_child[n])
    if grandchild is not None:
        candidates.append(_bend_normal(pos[n], pos[aim_child[n]], pos[grandchild]))
    if previous is not None:
        candidates.append(previous)
    reference = least_parallel_axis(aim)
    candidates.append(reference)

    for cand in candidates:
        if cand is None:
            continue
        up = orthogonalize(cand, aim)
        if float(norm(up)) == 0.0:
            continue
        sign_to = previous if previous is not None else reference
        if float(dot(up, sign_to)) < 0.0:
            up = -up
        return up
    return orthogonalize(least_parallel_axis(aim), aim)  # unreachable: the reference is never ∥ aim
