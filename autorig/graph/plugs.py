"""Plug names: ``node.attr``, ``node.attrX``, ``node.multi[3]``, ``node.target[0].targetTranslateX``.

A plug resolves to a :class:`PlugRef`: the storage ``key`` of a whole value
(``"target[0].targetTranslate"``), an optional component index (X=0, Y=1, Z=2)
and the leaf :class:`~autorig.graph.node.Attr` describing it.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from autorig.errors import GraphError, did_you_mean
from autorig.graph.node import Attr

_SEGMENT = re.compile(r"^([A-Za-z_]\w*)(?:\[(\d+)\])?$")


@dataclass(frozen=True)
class PlugRef:
    """A resolved plug."""

    node: str
    top: str                 # top-level attribute name ("target")
    index: int | None        # multi element index (0 in "target[0]")
    child: str | None        # compound child name ("targetTranslate")
    comp: int | None         # component of a double3/double4 (0 for "...X")
    attr: Attr               # leaf attribute of the whole value (before comp)
    output: bool

    @property
    def key(self) -> str:
        """Storage key of the whole value this plug is (a part of)."""
        k = self.top if self.index is None else f"{self.top}[{self.index}]"
        return k if self.child is None else f"{k}.{self.child}"

    @property
    def is_angle(self) -> bool:
        return self.attr.angle

    @property
    def base_ndim(self) -> int:
        if self.comp is not None:
            return 0
        base = self.attr.base_shape
        return 0 if base is None else len(base)

    def __str__(self) -> str:
        # kept once made: evaluate() names every requested plug several times per call
        try:
            return self.__dict__["_name"]
        except KeyError:
            pass
        name = self.key
        if self.comp is not None:
            comp_name = self.attr.children[self.comp]
            if self.index is None and self.child is None:
                name = comp_name
            else:
                name = f"{name}.{comp_name}"
        name = f"{self.node}.{name}"
        object.__setattr__(self, "_name", name)  # not a field: equality and hashing ignore it
        return name


def split_plug(plug: str) -> tuple[str, list[tuple[str, int | None]]]:
    """``"n.target[0].targetWeight"`` -> ``("n", [("target", 0), ("targetWeight", None)])``."""
    if not isinstance(plug, str) or "." not in plug:
        raise GraphError(f"{plug!r} is not a plug; write node.attribute")
    node, _, rest = plug.partition(".")
    segments = []
    for part in rest.split("."):
        m = _SEGMENT.match(part)
        if not m:
            raise GraphError(f"{plug!r}: cannot read attribute segment {part!r}")
        segments.append((m.group(1), None if m.group(2) is None else int(m.group(2))))
    return node, segments


def resolve_attr_path(node: str, plug: str, segments, attrs: dict[str, Attr],
                      components: dict[str, tuple[str, int]]) -> PlugRef:
    """Resolve parsed segments against a node's attribute tables."""
    (name, index), rest = segments[0], segments[1:]
    comp = None
    if name in attrs:
        top = attrs[name]
    elif name in components and index is None:
        parent, comp = components[name]
        top = attrs[parent]
        name = parent
        if top.multi:
            raise GraphError(f"{plug}: {name} is a multi attribute; give an element index")
    else:
        names = list(attrs) + list(components)
        raise GraphError(f"{node} has no attribute {name!r}", location=None, hint=did_you_mean(name, names))
    if top.multi and index is None:
        raise GraphError(f"{plug}: {name} is a multi attribute; name an element such as {name}[0]")
    if not top.multi and index == 0 and top.type == "matrix":
        index = None  # Maya's instanced matrices: worldMatrix[0] is worldMatrix
    if not top.multi and index is not None:
        raise GraphError(f"{plug}: {name} is not a multi attribute; remove [{index}]")
    leaf, child = top, None
    if rest:
        (cname, cindex) = rest[0]
        if cindex is not None or len(rest) > 2:
            raise GraphError(f"{plug}: nested multi attributes are not supported")
        if top.type == "compound":
            children = {c.name: c for c in top.child_attrs}
            child_components = {cc: (c.name, i) for c in top.child_attrs if c.type in ("double2", "double3", "double4")
                                for i, cc in enumerate(c.children)}
            if cname in children:
                leaf, child = children[cname], cname
                if len(rest) == 2:
                    sub = rest[1][0]
                    if sub not in leaf.children or leaf.type == "compound":
                        raise GraphError(f"{plug}: {cname} has no component {sub!r}",
                                         hint=did_you_mean(sub, leaf.children))
                    comp = leaf.children.index(sub)
            elif cname in child_components and len(rest) == 1:
                child, comp = child_components[cname]
                leaf = children[child]
            else:
                raise GraphError(f"{plug}: {name} has no child {cname!r}",
                                 hint=did_you_mean(cname, list(children) + list(child_components)))
        elif top.type in ("double2", "double3", "double4") and len(rest) == 1 and comp is None:
            if cname not in top.children:
                raise GraphError(f"{plug}: {name} has no component {cname!r}", hint=did_you_mean(cname, top.children))
            comp = top.children.index(cname)
        else:
            raise GraphError(f"{plug}: {name} has no child attributes")
    elif top.type == "compound":
        raise GraphError(f"{plug}: {name} is a compound; name one of its children",
                         hint="children: " + ", ".join(c.name for c in top.child_attrs))
    return PlugRef(node, name, index, child, comp, leaf, top.output)
