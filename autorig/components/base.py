"""What every component builds with: the build context, controls, channels and the compiled rig.

A component is the thesis's recipe in code: create these nodes, connect these
plugs. Each component module defines ``build(ctx, options)`` and registers it
for its spec ``type`` with :func:`component`. The pipeline builds the deform
skeleton first (one ``joint`` node per spec joint, named as the joint, at its
rest pose with orientation frozen into jointOrient), then calls each
component's build in spec order.

Naming (stable, so clips and engines can rely on it):

- a control is ``{component}_{control}_ctl`` under its zeroing group
  ``{component}_{control}_grp`` (the group holds the rest placement, so the
  control's own channels are zero at rest, as riggers expect);
- helper nodes are ``{component}_{what}``;
- a channel is ``component.control.attribute`` (``leg_L.foot.softness``),
  the name clips use and ``autorig channels`` lists.

Spaces: ``ctx.follow(group, joint)`` makes a group follow a joint by the
connection ``joint.worldMatrix -> group.parentMatrix`` (the graph's DAG is
connections), so a component attaches to whatever drives its parent joint.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from autorig.components.skeleton import RestSkeleton
from autorig.errors import SpecError
from autorig.graph import Graph
from autorig.math import affine_inverse, decompose, matrix_to_euler


@dataclass(frozen=True)
class Channel:
    """An animatable channel: the name a clip keys, the plug it drives, its type and limits.

    ``default`` is in user units (degrees for angles); ``shape`` is ``()`` for a
    scalar, ``(3,)`` for translate/rotate/scale.
    """

    name: str
    plug: str
    type: str
    default: Any
    min: float | None = None
    max: float | None = None
    angle: bool = False

    @property
    def shape(self) -> tuple[int, ...]:
        return (3,) if self.type == "double3" else ()

    def describe(self) -> dict:
        """JSON-friendly description (for ``autorig channels --json`` and clip templates)."""
        default = self.default.tolist() if isinstance(self.default, np.ndarray) else self.default
        out = {"name": self.name, "plug": self.plug, "type": self.type, "default": default}
        if self.min is not None:
            out["min"] = self.min
        if self.max is not None:
            out["max"] = self.max
        if self.angle:
            out["unit"] = "degrees"
        return out


@dataclass
class Rig:
    """A compiled rig: the graph, its channels, and the deform joints the game skeleton follows.

    ``deform_joints`` are graph node names (equal to the spec's joint names) in
    skeleton order, parents first; ``rest`` holds their rest data as arrays;
    ``shapes`` maps blend shape names to their weight plugs.
    """

    spec: Any
    spec_path: str | None
    graph: Graph
    rest: RestSkeleton
    channels: dict[str, Channel]
    deform_joints: list[str]
    shapes: dict[str, str] = field(default_factory=dict)
    world: str | None = None  # the node whose worldMatrix is the rig's world (the root control)
    #: per component name, what the component recorded for tools (``BuildContext.meta``)
    meta: dict[str, dict] = field(default_factory=dict)

    def channel(self, name: str) -> Channel:
        from autorig.errors import AutorigError, did_you_mean

        try:
            return self.channels[name]
        except KeyError:
            raise AutorigError(f"the rig has no channel {name!r}", hint=did_you_mean(name, self.channels)) from None


def make_joint(graph: Graph, name: str, parent: str | None, local: np.ndarray, rotate_order: str = "xyz") -> str:
    """A joint node at rest: ``local`` (4, 4) rigid rest matrix relative to the parent, frozen into
    translate and jointOrient with rotate zero (the thesis's freeze step)."""
    graph.create_node("joint", name)
    if parent is not None:
        graph.parent(name, parent)
    graph.set_attr(f"{name}.translate", local[:3, 3])
    graph.set_attr(f"{name}.jointOrient", np.rad2deg(matrix_to_euler(local[:3, :3], "xyz")))
    graph.set_attr(f"{name}.rotateOrder", rotate_order)
    return name


_BUILDERS: dict[str, Callable] = {}


def component(type_name: str):
    """Register ``build(ctx, options)`` for the spec component type ``type_name``."""

    def register(fn):
        _BUILDERS[type_name] = fn
        return fn

    return register


def builder(type_name: str) -> Callable:
    from autorig import components  # noqa: F401  (imports every component module)

    try:
        return _BUILDERS[type_name]
    except KeyError:
        raise SpecError(f"component type {type_name!r} has no builder") from None


def exact_unit_scale(scale: np.ndarray) -> np.ndarray:
    """``scale`` (3,) with every element within 1e-12 of 1 made exactly 1.

    A rigid placement under a rigid parent decomposes to a scale of 1 ± a few ulp (the product
    and the inverse round); left so, the graph would treat the node as scaled (general inverses
    for it and its children instead of rigid ones)."""
    return np.where(np.abs(scale - 1.0) <= 1e-12, 1.0, scale)


class BuildContext:
    """The state a component builds into: the graph, the rest skeleton, controls and channels."""

    def __init__(self, spec, graph: Graph, rest: RestSkeleton):
        self.spec = spec
        self.graph = graph
        self.rest = rest
        self.channels: dict[str, Channel] = {}
        self.world: str | None = None  # root control, once the root component made it
        self.driven: dict[str, str] = {}  # deform joint -> component that drives it
        self.extra_joints: list[tuple[str, str, np.ndarray, str]] = []  # (name, parent, rest world, order)
        #: per component, the node names tools need after the build (e.g. IK/FK matching)
        self.meta: dict[str, dict] = {}

    # ------------------------------------------------------------------ nodes
    def node(self, type_name: str, name: str) -> str:
        """Create a helper node with a stable name."""
        return self.graph.create_node(type_name, name)

    def connect(self, src: str, dst: str) -> None:
        self.graph.connect(src, dst)

    def set(self, plug: str, value) -> None:
        self.graph.set_attr(plug, value)

    def rest_world(self, joint: str) -> np.ndarray:
        """(4, 4) rest world matrix of a deform joint (spec joints and joints components added);
        for any other node (a helper joint or transform) its world matrix in the graph now.
        Read-only, like every rest pose array: later components read the same one."""
        for name, _parent, world, _order in self.extra_joints:
            if name == joint:
                return world
        if joint not in self.rest.names:
            return self.world_matrix(joint)
        return self.rest.world[self.rest.index(joint)]

    def parent_of(self, joint: str) -> str | None:
        for name, parent, _world, _order in self.extra_joints:
            if name == joint:
                return parent
        p = int(self.rest.parents[self.rest.index(joint)])
        return self.rest.names[p] if p >= 0 else None

    def add_joint(self, name: str, parent: str, world: np.ndarray, rotate_order: str = "xyz") -> str:
        """A new deform joint (e.g. a twist joint) under ``parent`` at rest world matrix ``world`` (4, 4),
        its rest rotation frozen into jointOrient. It is skinned and exported like a spec joint."""
        make_joint(self.graph, name, parent, affine_inverse(self.rest_world(parent)) @ world, rotate_order)
        rest = np.array(world, dtype=np.float64)
        rest.flags.writeable = False  # rest_world hands it out, like the rest skeleton's own
        self.extra_joints.append((name, parent, rest, rotate_order))
        return name

    def rest_skeleton(self) -> RestSkeleton:
        """The deform skeleton at rest including the joints components added, parents first."""
        if not self.extra_joints:
            return self.rest
        from autorig.math import rotation_order_index

        names = list(self.rest.names) + [j[0] for j in self.extra_joints]
        parents = list(self.rest.parents) + [names.index(j[1]) for j in self.extra_joints]
        world = np.concatenate([self.rest.world, np.stack([j[2] for j in self.extra_joints])])
        translate, orient = [], []
        for name, parent, w, _order in self.extra_joints:
            local = affine_inverse(self.rest_world(parent)) @ w
            translate.append(local[:3, 3])
            orient.append(matrix_to_euler(local[:3, :3], "xyz"))
        orders = tuple(self.rest.rotate_order_names) + tuple(j[3] for j in self.extra_joints)
        return RestSkeleton(
            names=tuple(names), parents=np.asarray(parents, dtype=np.int64), world=world,
            translate=np.concatenate([self.rest.translate, np.asarray(translate)]),
            joint_orient=np.concatenate([self.rest.joint_orient, np.asarray(orient)]),
            rotate_order=np.asarray([rotation_order_index(o) for o in orders], dtype=np.int64),
            rotate_order_names=orders,
            mirror_sources=tuple(self.rest.mirror_sources) + (None,) * len(self.extra_joints))

    def world_matrix(self, node: str) -> np.ndarray:
        """(4, 4) current (rest) world matrix of any transform in the graph."""
        return np.asarray(self.graph.get_attr(f"{node}.worldMatrix"))

    def claim(self, joint: str, component_name: str) -> None:
        """Record that a component drives a deform joint (two drivers of one joint are an error)."""
        other = self.driven.get(joint)
        if other is not None and other != component_name:
            raise SpecError(f"joint {joint!r} is driven by both {other!r} and {component_name!r}")
        self.driven[joint] = component_name

    # ------------------------------------------------------------------ spaces
    def follow(self, group: str, space: str | None) -> None:
        """Make ``group`` follow the world matrix of ``space`` (a joint or transform), like parenting."""
        if space is not None:
            self.graph.connect(f"{space}.worldMatrix", f"{group}.parentMatrix")

    def space_of(self, joint: str) -> str | None:
        """The node a component attached at ``joint`` should follow: the joint's parent, else the world."""
        parent = self.parent_of(joint)
        return parent if parent is not None else self.world

    def place(self, node: str, world: np.ndarray, parent_world: np.ndarray | None = None) -> None:
        """Set a transform's translate/rotate/scale (in its own rotate order) so its world matrix is
        ``world`` (4, 4) at rest, under ``parent_world`` (4, 4) if given (a parent's rest world,
        :meth:`rest_world`), else whatever its parentMatrix is now."""
        if parent_world is None:
            parent_world = np.asarray(self.graph.get_attr(f"{node}.parentMatrix"))
        local = affine_inverse(parent_world) @ world
        d = decompose(local)
        order = self.graph.get_attr(f"{node}.rotateOrder")
        self.graph.set_attr(f"{node}.translate", d.translate)
        self.graph.set_attr(f"{node}.rotate", np.rad2deg(matrix_to_euler(d.rotation, order)))
        self.graph.set_attr(f"{node}.scale", exact_unit_scale(d.scale))

    # ------------------------------------------------------------------ controls and channels
    def control(self, component_name: str, control: str, world: np.ndarray, *, space: str | None,
                channels: tuple[str, ...] = ("translate", "rotate"), rotate_order: str = "xyz",
                parent: str | None = None, node_type: str = "transform") -> str:
        """A control under its zeroing group, placed at ``world`` (4, 4) at rest.

        The group follows ``space`` (a node's world matrix) or is parented under
        ``parent`` (another control); the control's ``channels`` become animatable.
        ``node_type="joint"`` makes the control a joint (the thesis's ribbon control
        joints, 4.1.6, which curves and surfaces are smooth-skinned to).
        Returns the control's node name.
        """
        grp = self.graph.create_node("transform", f"{component_name}_{control}_grp")
        ctl = self.graph.create_node(node_type, f"{component_name}_{control}_ctl")
        self.graph.parent(ctl, grp)
        if parent is not None:
            self.graph.parent(grp, parent)
        else:
            self.follow(grp, space)
        self.graph.set_attr(f"{ctl}.rotateOrder", rotate_order)
        self.place(grp, world)
        for attr in channels:
            self._register(component_name, control, attr, f"{ctl}.{attr}")
        return ctl

    def attribute(self, component_name: str, control: str, attr: str, *, default: float = 0.0,
                  min: float | None = None, max: float | None = None, type: str = "double",
                  angle: bool = False) -> str:
        """Maya's addAttr on a control, registered as a channel (``angle=True``: degrees at the
        user's side, radians inside, like rotate). Returns the plug."""
        ctl = f"{component_name}_{control}_ctl"
        self.graph.add_attr(f"{ctl}.{attr}", type, default=default, min=min, max=max, angle=angle)
        self._register(component_name, control, attr, f"{ctl}.{attr}")
        return f"{ctl}.{attr}"

    def _register(self, component_name: str, control: str, attr: str, plug: str) -> None:
        name = f"{component_name}.{control}.{attr}"
        if name in self.channels:
            raise SpecError(f"channel {name!r} is defined twice")
        a = self.graph.attribute(plug)
        default = self.graph.get_attr(plug)
        self.channels[name] = Channel(name, plug, a.type, default, a.min, a.max, a.angle)

    def add_channel(self, name: str, plug: str) -> None:
        """Register any plug (e.g. a blend shape weight) as a channel under ``name``."""
        if name in self.channels:
            raise SpecError(f"channel {name!r} is defined twice")
        a = self.graph.attribute(plug)
        self.channels[name] = Channel(name, plug, a.type, self.graph.get_attr(plug), a.min, a.max, a.angle)

    # ------------------------------------------------------------------ driving deform joints
    def drive_joint_from(self, joint: str, driver: str, *, translate: bool = True, rotate: bool = True,
                         scale: bool = False, name: str | None = None) -> None:
        """Make a deform joint follow ``driver``'s world matrix, keeping their rest offset
        (a matrix constraint with maintain offset).

        The recipe: ``local = offset · driver.worldMatrix · joint.parentInverseMatrix``
        (multMatrix, Maya's order) decomposed into the joint's translate and scale; for
        rotate, a second multMatrix takes jointOrient out, ``R = inv(JO) @ R_local``, and a
        decomposeMatrix in the joint's rotate order gives ``rotate``. ``offset`` is
        ``inv(driver_rest) @ joint_rest``, left out when it is the identity.
        """
        from autorig.math import euler_to_matrix

        base = name or f"{joint}_follow"
        offset = affine_inverse(self.world_matrix(driver)) @ self.rest_world(joint)
        mm = self.graph.create_node("multMatrix", f"{base}_mm")
        index = 0
        if not np.allclose(offset, np.eye(4), atol=1e-12):
            self.graph.set_attr(f"{mm}.matrixIn[0]", offset)
            index = 1
        self.graph.connect(f"{driver}.worldMatrix", f"{mm}.matrixIn[{index}]")
        self.graph.connect(f"{joint}.parentInverseMatrix", f"{mm}.matrixIn[{index + 1}]")
        dm = self.graph.create_node("decomposeMatrix", f"{base}_dm")
        self.graph.connect(f"{mm}.matrixSum", f"{dm}.inputMatrix")
        if translate:
            self.graph.connect(f"{dm}.outputTranslate", f"{joint}.translate")
        if scale:
            self.graph.connect(f"{dm}.outputScale", f"{joint}.scale")
        if rotate:
            jo = np.deg2rad(np.asarray(self.graph.get_attr(f"{joint}.jointOrient")))
            mm2 = self.graph.create_node("multMatrix", f"{base}_no_jo")
            self.graph.connect(f"{mm}.matrixSum", f"{mm2}.matrixIn[0]")
            inverse_orient = np.eye(4)
            inverse_orient[:3, :3] = euler_to_matrix(jo, "xyz").T
            self.graph.set_attr(f"{mm2}.matrixIn[1]", inverse_orient)
            dr = self.graph.create_node("decomposeMatrix", f"{base}_rot")
            self.graph.connect(f"{mm2}.matrixSum", f"{dr}.inputMatrix")
            self.graph.connect(f"{joint}.rotateOrder", f"{dr}.inputRotateOrder")
            self.graph.connect(f"{dr}.outputRotate", f"{joint}.rotate")
