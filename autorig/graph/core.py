"""The evaluation graph: nodes, connections, lazy single-pose pulls and batched, chunked evaluation.

The DAG and the DG are one graph: a transform's parent is the connection
``parent.worldMatrix -> child.parentMatrix``. Work is scheduled in *tasks*: a
task is one node's group of outputs that share the same inputs (for most node
types, all outputs; a transform's ``parentInverseMatrix`` depends only on its
``parentMatrix``, so a constraint may read it and drive the same transform
without a cycle, as in Maya).

Two ways to evaluate:

- ``get_attr`` pulls lazily: ``set_attr`` dirties what is downstream, and a pull
  recomputes only dirty tasks (counted in ``compute_count``).
- ``evaluate(plugs, inputs)`` runs the schedule over chunks of frames. Tasks
  that no animated input reaches are computed once (from the lazy cache); the
  rest run per chunk, and each intermediate value is dropped as soon as its
  last consumer has run, so memory stays flat in the number of frames.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from typing import Any, Iterable, Mapping

import numpy as np

from autorig.errors import GraphError, did_you_mean
from autorig.graph.data import MeshData, NurbsCurveData, NurbsSurfaceData
from autorig.graph.node import Attr, Inputs, NodeType, TypeInfo, build_type_info, node_type
from autorig.graph.plugs import PlugRef, resolve_attr_path, split_plug

#: Default frames per chunk in ``evaluate``: large enough that per-node Python
#: overhead is amortised, small enough that a (chunk, 4, 4) matrix is 2 MB.
DEFAULT_CHUNK = 16384

JSON_FORMAT = 1

Task = tuple[str, int]  # (node name, group index)


@dataclass(frozen=True)
class Connection:
    src: PlugRef
    dst: PlugRef
    factor: float  # unit conversion (radians <-> degrees), as Maya's unitConversion node


@dataclass
class _Node:
    name: str
    type_name: str
    impl: NodeType
    info: TypeInfo
    dynamic: dict[str, Attr]
    values: dict[str, Any]          # stored input values by key (radians)
    animated: set[str]              # keys whose stored value has a frame axis
    multi_indices: dict[str, set[int]]
    computes: int = 0
    _tables: tuple | None = None    # attr_tables() of a node with dynamic attributes, until one is added

    def attr_tables(self):
        if not self.dynamic:
            return self.info.attrs, self.info.components
        if self._tables is not None:
            return self._tables
        attrs = dict(self.info.attrs)
        attrs.update(self.dynamic)
        components = dict(self.info.components)
        for a in self.dynamic.values():
            for i, c in enumerate(a.children if a.type in ("double2", "double3", "double4") else ()):
                components[c] = (a.name, i)
        self._tables = (attrs, components)
        return self._tables


_MISSING = object()  # "no stored value" (None is a valid stored value for data attributes)
_SOURCE = object()   # plan lookup key prefix: (_SOURCE, input name) -> the input's unchanged output source


def _as_float(value):
    return value.astype(np.float64) if isinstance(value, np.ndarray) and value.dtype != np.float64 else value


#: destination attribute type -> conversion of a connected source value (as Maya converts on connections)
_CONVERSIONS = {
    "int": lambda value: np.rint(value).astype(np.int64),
    "enum": lambda value: np.rint(value).astype(np.int64),
    "bool": lambda value: np.asarray(value) != 0,
    "double": _as_float,
}


class _Context:
    """Where values come from during one computation pass."""

    __slots__ = ("overrides", "component_overrides", "override_nodes", "frame_slice", "values", "fallback", "carry",
                 "plan")

    def __init__(self, values, fallback=None, overrides=None, frame_slice=None, carry=None, plan=None):
        self.plan = plan  # the evaluate() schedule whose compiled input lookups tasks use (None: lazy pulls)
        self.values = values
        self.fallback = fallback
        self.overrides = overrides or {}
        # (node, key) pairs with an overridden component (translateX...): the only keys that need assembling.
        self.component_overrides = {(n, k) for (n, k, c) in self.overrides if c is not None}
        self.override_nodes = {n for (n, _k, _c) in self.overrides}
        self.frame_slice = frame_slice
        self.carry = {} if carry is None else carry


@dataclass
class _Plan:
    """A cached schedule: tasks computed once (static or constant overrides) and per chunk.

    It also keeps, per node, how each input is found (``lookups``): which connection, override or
    stored value, with which unit and type conversion. That is fixed while the plan holds (the
    topology, the override plugs and which stored values are animated are its key), so runs per
    chunk do no plug-name or connection work. Stored values are still read when a task runs.
    """

    graph: "Graph"
    static: list[Task]
    once: list[Task]
    per_chunk: list[Task]
    consumers: dict[Task, int]
    animated: set[tuple[str, str]]  # (node, key) of animated stored values the plan reads
    #: per per-chunk task: the per-chunk tasks it reads (their consumer counts drop when it has run)
    releases: dict[Task, tuple[Task, ...]] = dataclasses.field(default_factory=dict)
    #: the (node, key, component) plugs evaluate() overrides; (node, key) of whole-value overrides,
    #: and of keys with an overridden component
    override_keys: frozenset = frozenset()
    whole_overrides: frozenset = frozenset()
    component_overrides: frozenset = frozenset()
    #: node name -> {attribute name or (multi name, index[, child]) -> ctx -> value}
    lookups: dict[str, dict] = dataclasses.field(default_factory=dict)
    #: (node, multi attribute) -> element indices that only overrides create
    override_indices: dict[tuple[str, str], frozenset] = dataclasses.field(default_factory=dict)

    def animated_frames(self):
        for n, key in sorted(self.animated):
            yield f"{n}.{key}", _frame_count(self.graph._nodes[n].values[key])


def _top_of(key: str) -> str:
    """The top-level attribute of a storage key: ``"target[0].targetWeight"`` -> ``"target"``."""
    return key.split("[", 1)[0].split(".", 1)[0]


def _base_ndim(attr: Attr) -> int:
    base = attr.base_shape
    return 0 if base is None else len(base)


def _is_framed(value: Any, ndim: int) -> bool:
    return isinstance(value, np.ndarray) and value.ndim > ndim


def _frame_count(value: Any) -> int:
    """Frames of an animated stored value: an array's leading axis, or a geometry's ``frames``."""
    return value.shape[0] if isinstance(value, np.ndarray) else value.frames


def _frames_of_value(value: Any, sl: slice) -> Any:
    """An animated stored value over the frames ``sl`` (geometry data slices itself)."""
    return value[sl] if isinstance(value, np.ndarray) else value.frame_slice(sl)


_DEGREES_PER_RADIAN = 180.0 / np.pi


def _to_user(ref: PlugRef, value: Any) -> Any:
    """Internal value -> what a user sees (degrees for angles, Python scalars for 0-d)."""
    if ref.attr.angle and isinstance(value, np.ndarray):
        value = value * _DEGREES_PER_RADIAN   # (np.rad2deg's bits, without its element-by-element loop)
    if isinstance(value, np.ndarray) and value.ndim == 0:
        return value.item()
    return value


_GEOMETRY = (NurbsCurveData, NurbsSurfaceData, MeshData)


def _user_view(ref: PlugRef, value: Any) -> Any:
    """:func:`_to_user` of a value that may be the graph's own memory (a cached output, a stored
    input): an array comes read-only, so that writing into a result cannot change the graph. (A
    curve's, surface's or mesh's arrays are read-only already: the data objects hold them so.)"""
    value = _to_user(ref, value)
    if isinstance(value, np.ndarray):
        return _read_only(value)
    return value


def _read_only(a: np.ndarray) -> np.ndarray:
    """``a`` itself if it is read-only already, else a read-only view of it (no copy)."""
    if not a.flags.writeable:
        return a
    view = a.view()
    view.setflags(write=False)
    return view


def _own_copy(a: np.ndarray) -> np.ndarray:
    """A C-contiguous copy of ``a`` in memory of its own: as small as its data (a column view of a
    large table would otherwise keep the whole table's span alive)."""
    return np.array(a, order="C")


def _owned_geometry(data: NurbsCurveData | NurbsSurfaceData | MeshData):
    """``data`` with its arrays copied (:func:`_own_copy`, once each) and read-only: a curve, surface
    or mesh keeps the arrays it was made from (``NurbsCurveData.uniform(cvs)`` keeps ``cvs``), so
    the graph stores this, which neither the caller nor a reader can change. Nothing cached on
    ``data`` (arc-length tables, search grids) comes along: it could be changed as well."""
    arrays = {f.name: _own_copy(getattr(data, f.name)) for f in dataclasses.fields(data)
              if isinstance(getattr(data, f.name), np.ndarray)}
    for a in arrays.values():
        a.setflags(write=False)     # before the object is made, so it keeps them as they are (compact)
    return dataclasses.replace(data, **arrays)


class Graph:
    """A rig's evaluation graph. See the module docstring and ``autorig.graph``."""

    def __init__(self):
        self._nodes: dict[str, _Node] = {}
        # dst node -> dst key -> {comp or None: Connection}
        self._in: dict[str, dict[str, dict[int | None, Connection]]] = {}
        # src node -> src top attr -> [Connection]
        self._out: dict[str, dict[str, list[Connection]]] = {}
        self._cache: dict[Task, dict[str, Any]] = {}
        self._deps_cache: dict[Task, dict[Task, tuple[Connection, ...]]] = {}
        self._plan_cache: dict[tuple, _Plan] = {}
        self._plug_cache: dict[str, PlugRef] = {}  # resolved plug names, until a node or attribute comes or goes
        self._animated_version = 0
        self.compute_count = 0

    # ------------------------------------------------------------------ nodes
    def create_node(self, type_name: str, name: str | None = None) -> str:
        """Create a node of a Maya type (``"blendColors"``); returns its name."""
        cls = node_type(type_name)
        if name is None:
            i = 1
            while f"{type_name}{i}" in self._nodes:
                i += 1
            name = f"{type_name}{i}"
        if not isinstance(name, str) or not name.replace("_", "a").replace(":", "a").isalnum() or name[0].isdigit():
            raise GraphError(f"invalid node name {name!r}: use letters, digits and underscores")
        if name in self._nodes:
            raise GraphError(f"a node named {name!r} already exists")
        self._nodes[name] = _Node(name, type_name, cls(), cls._info, {}, {}, set(), {})
        self._in[name] = {}
        self._out[name] = {}
        self._topology_changed()
        return name

    def delete_node(self, name: str) -> None:
        node = self._node(name)
        for key, conns in list(self._in[name].items()):
            for conn in list(conns.values()):
                self._remove_connection(conn)
        for top, conns in list(self._out[name].items()):
            for conn in list(conns):
                self._remove_connection(conn)
        self._dirty_node(node)
        del self._nodes[name], self._in[name], self._out[name]
        self._topology_changed()

    def exists(self, name: str) -> bool:
        return name in self._nodes

    def nodes(self, type_name: str | None = None) -> list[str]:
        """Node names in creation order, optionally of one type."""
        return [n.name for n in self._nodes.values() if type_name is None or n.type_name == type_name]

    def node_type(self, name: str) -> str:
        return self._node(name).type_name

    def attributes(self, name: str, *, dynamic_only: bool = False) -> list[str]:
        """Top-level attribute names of a node (dynamic ones last)."""
        node = self._node(name)
        if dynamic_only:
            return list(node.dynamic)
        return list(node.info.attrs) + list(node.dynamic)

    def attribute(self, plug: str) -> Attr:
        """The attribute description behind a plug (leaf of compounds)."""
        return self._plug(plug).attr

    def add_attr(self, plug: str, type: str = "double", *, default: Any = None, min: float | None = None,
                 max: float | None = None, keyable: bool = True, angle: bool = False,
                 enum: Iterable[str] = (), children: tuple = ()) -> None:
        """Maya's ``addAttr``: a dynamic, settable attribute. Dynamic attributes affect no outputs."""
        node_name, _, attr_name = plug.partition(".")
        node = self._node(node_name)
        attrs, components = node.attr_tables()
        if attr_name in attrs or attr_name in components:
            raise GraphError(f"{plug} already exists")
        if isinstance(default, np.ndarray):     # the attribute's own, as set_attr's values are
            default = _own_copy(default)
            default.setflags(write=False)
        try:
            attr = Attr(attr_name, type, default=default, min=min, max=max, keyable=keyable, angle=angle,
                        enum=tuple(enum), children=tuple(children))
        except ValueError as e:
            raise GraphError(f"{plug}: {e}") from None
        node.dynamic[attr_name] = attr
        node._tables = None
        self._plan_cache.clear()
        self._plug_cache.clear()  # a new attribute's children may shadow a cached component name

    # ------------------------------------------------------------------ plugs
    def _node(self, name: str) -> _Node:
        try:
            return self._nodes[name]
        except KeyError:
            if name == "time1":
                self.create_node("time", "time1")
                return self._nodes[name]
            raise GraphError(f"no node named {name!r}", hint=did_you_mean(name, self._nodes)) from None

    def _plug(self, plug: str | PlugRef) -> PlugRef:
        if isinstance(plug, PlugRef):
            return plug
        ref = self._plug_cache.get(plug) if isinstance(plug, str) else None
        if ref is not None:
            return ref
        node_name, segments = split_plug(plug)
        node = self._node(node_name)
        attrs, components = node.attr_tables()
        ref = resolve_attr_path(node_name, plug, segments, attrs, components)
        if len(self._plug_cache) > 65536:
            self._plug_cache.clear()
        self._plug_cache[plug] = ref
        return ref

    # ------------------------------------------------------------------ values
    def set_attr(self, plug: str, value: Any) -> None:
        """Set an input plug. Angles in degrees; arrays with a leading frame axis animate it. The
        graph keeps a copy of any array (or curve, surface or mesh) the caller still holds."""
        ref = self._plug(plug)
        node = self._nodes[ref.node]
        if ref.output:
            raise GraphError(f"{ref} is an output; it is computed, not set")
        conns = self._in[ref.node].get(ref.key, {})
        if None in conns or ref.comp in conns or (ref.comp is None and conns):
            src = conns.get(None) or conns.get(ref.comp) or next(iter(conns.values()))
            raise GraphError(f"{ref} is connected from {src.src}; disconnect it before setting a value")
        leaf = ref.attr
        if ref.comp is not None:
            scalar = dataclasses.replace(leaf, type="double", children=(), default=None)
            comp_value = scalar.coerce(value, plug=str(ref), degrees=True)
            current = node.values.get(ref.key, leaf.default_value())
            comp_value, current = np.asarray(comp_value), np.asarray(current)
            frames = np.broadcast_shapes(current.shape[:-1], comp_value.shape)
            new = np.array(np.broadcast_to(current, frames + current.shape[-1:]), dtype=np.float64)
            new[..., ref.comp] = comp_value
            stored = new
        else:
            if hasattr(value, "__array__") and not isinstance(value, (np.ndarray, np.generic)):
                value = np.asarray(value)  # an array-like's own array, which np.asarray may hand over as it is
            stored = leaf.coerce(value, plug=str(ref), degrees=True)
            if isinstance(stored, np.ndarray) and (stored is value or stored.base is not None):
                # the caller's memory (its array, or a view of it): copied once, so that changing it
                # afterwards cannot change the graph
                stored = _own_copy(stored)
            elif isinstance(stored, _GEOMETRY):
                stored = _owned_geometry(stored)
        animated = _is_framed(stored, _base_ndim(leaf)) or getattr(stored, "frames", None) is not None
        if animated:
            self._check_frames(None, _frame_count(stored), str(ref))   # (0 frames animate nothing)
        node.values[ref.key] = stored
        was_animated = ref.key in node.animated
        if animated:
            node.animated.add(ref.key)
        else:
            node.animated.discard(ref.key)
        if was_animated != (ref.key in node.animated):
            self._animated_version += 1
        if ref.index is not None:
            node.multi_indices.setdefault(ref.top, set()).add(ref.index)
        self._plug_dirty(ref.node, ref.top)
        node.impl.attribute_changed(self, ref.node, ref.top)

    def get_attr(self, plug: str) -> Any:
        """Read any plug, computing what is dirty upstream. Angles come back in degrees; an array
        comes read-only (it may be the graph's own value: copy it to change it)."""
        ref = self._plug(plug)
        return _user_view(ref, self._value(ref))

    def _value(self, ref: PlugRef) -> Any:
        """Internal (radian) value of a plug in the lazy single-pose state."""
        ctx = _Context(self._cache)
        if ref.output:
            node = self._nodes[ref.node]
            task = (ref.node, node.info.group_of_output[ref.top])
            self._ensure([task])
            return self._output_value(ref, self._cache[task])
        self._ensure(self._plug_deps(ref.node, ref.top))
        return self._input_value(ref, ctx)

    # ------------------------------------------------------------------ connections
    def connect(self, src: str, dst: str) -> None:
        """Connect ``src`` to ``dst`` (Maya's connectAttr). Checks types and cycles."""
        s, d = self._plug(src), self._plug(dst)
        if d.output:
            raise GraphError(f"cannot connect into {d}: it is an output")
        factor = self._check_types(s, d)
        existing = self._in[d.node].get(d.key, {})
        if d.comp in existing or None in existing or (d.comp is None and existing):
            other = existing.get(d.comp) or existing.get(None) or next(iter(existing.values()))
            raise GraphError(f"{d} is already connected from {other.src}; disconnect it first")
        conn = Connection(s, d, factor)
        self._add_connection(conn)
        try:
            self._topo(self._readers(d.node, d.top), skip=None)
        except GraphError:
            self._remove_connection(conn)
            raise
        self._plug_dirty(d.node, d.top)

    def disconnect(self, src: str, dst: str) -> None:
        s, d = self._plug(src), self._plug(dst)
        conn = self._in[d.node].get(d.key, {}).get(d.comp)
        if conn is None or str(conn.src) != str(s):
            raise GraphError(f"{s} is not connected to {d}")
        self._remove_connection(conn)
        self._plug_dirty(d.node, d.top)

    def parent(self, child: str, parent: str) -> None:
        """Parent a transform or joint under another (the DAG is connections)."""
        self.connect(f"{parent}.worldMatrix", f"{child}.parentMatrix")
        if self.node_type(child) == "joint" and self.node_type(parent) == "joint":
            self.connect(f"{parent}.scale", f"{child}.inverseScale")

    def source(self, plug: str) -> str | None:
        """The plug connected into ``plug`` (whole or this component), or None."""
        ref = self._plug(plug)
        conns = self._in[ref.node].get(ref.key, {})
        conn = conns.get(ref.comp) or conns.get(None)
        return None if conn is None else str(conn.src)

    def connections(self) -> list[tuple[str, str]]:
        """Every connection as (source plug, destination plug), sorted."""
        return sorted((str(c.src), str(c.dst)) for conns in self._in.values() for byc in conns.values()
                      for c in byc.values())

    def _check_types(self, s: PlugRef, d: PlugRef) -> float:
        st = "double" if s.comp is not None else s.attr.type
        dt = "double" if d.comp is not None else d.attr.type
        scalars = {"double", "int", "bool", "enum"}
        geometry = {"nurbsCurve", "nurbsSurface", "mesh", "geometry"}
        if not (st == dt or (st in scalars and dt in scalars)
                or ("geometry" in (st, dt) and st in geometry and dt in geometry)):
            raise GraphError(f"cannot connect {s} ({st}) to {d} ({dt}): types differ")
        if s.attr.angle and not d.attr.angle and st in ("double", "double3"):
            return float(np.rad2deg(1.0))
        if d.attr.angle and not s.attr.angle and st in ("double", "double3"):
            return float(np.deg2rad(1.0))
        return 1.0

    def _add_connection(self, conn: Connection) -> None:
        d, s = conn.dst, conn.src
        self._in[d.node].setdefault(d.key, {})[d.comp] = conn
        self._out[s.node].setdefault(s.top, []).append(conn)
        if d.index is not None:
            self._nodes[d.node].multi_indices.setdefault(d.top, set()).add(d.index)
        self._topology_changed()

    def _remove_connection(self, conn: Connection) -> None:
        d, s = conn.dst, conn.src
        byc = self._in[d.node][d.key]
        del byc[d.comp]
        if not byc:
            del self._in[d.node][d.key]
        self._out[s.node][s.top].remove(conn)
        self._topology_changed()

    def _topology_changed(self) -> None:
        self._deps_cache.clear()
        self._plan_cache.clear()
        self._plug_cache.clear()

    # ------------------------------------------------------------------ dependencies
    def _plug_deps(self, node: str, top: str, _seen=None) -> dict[Task, tuple[Connection, ...]]:
        """Tasks whose outputs flow into input ``top`` of ``node`` (through pass-through inputs),
        each with the chain of connections that links them."""
        deps: dict[Task, tuple[Connection, ...]] = {}
        prefix_keys = [k for k in self._in[node] if _top_of(k) == top]
        for key in prefix_keys:
            for conn in self._in[node][key].values():
                s = conn.src
                if s.output:
                    src_node = self._nodes[s.node]
                    deps.setdefault((s.node, src_node.info.group_of_output[s.top]), (conn,))
                else:
                    seen = _seen or set()
                    if (s.node, s.top) in seen:
                        continue
                    seen.add((s.node, s.top))
                    for t, chain in self._plug_deps(s.node, s.top, seen).items():
                        deps.setdefault(t, chain + (conn,))
        return deps

    def _deps(self, task: Task) -> dict[Task, tuple[Connection, ...]]:
        try:
            return self._deps_cache[task]
        except KeyError:
            pass
        node_name, gi = task
        node = self._nodes[node_name]
        deps: dict[Task, tuple[Connection, ...]] = {}
        for top in node.info.groups[gi][1]:
            for t, chain in self._plug_deps(node_name, top).items():
                deps.setdefault(t, chain)
        self._deps_cache[task] = deps
        return deps

    def _readers(self, node: str, top: str) -> list[Task]:
        """Tasks that read input ``top`` of ``node`` directly or through pass-through connections."""
        found: list[Task] = []
        stack, seen = [(node, top)], set()
        while stack:
            n, t = stack.pop()
            if (n, t) in seen:
                continue
            seen.add((n, t))
            info = self._nodes[n].info
            found.extend((n, gi) for gi, (_outs, ins) in enumerate(info.groups) if t in ins)
            stack.extend((c.dst.node, c.dst.top) for c in self._out[n].get(t, ()))
        return found

    def _topo(self, roots: Iterable[Task], skip) -> list[Task]:
        """Dependency-first order of ``roots`` and their upstream tasks (skipping where ``skip``
        says a task is already available). Raises a GraphError naming every plug of a cycle."""
        order: list[Task] = []
        state: dict[Task, int] = {}  # 1 = on the stack, 2 = done
        for root in roots:
            if state.get(root) == 2 or (skip is not None and skip(root)):
                continue
            stack = [(root, iter(self._deps(root)))]
            state[root] = 1
            while stack:
                task, it = stack[-1]
                for dep in it:
                    st = state.get(dep)
                    if st == 2 or (skip is not None and st is None and skip(dep)):
                        continue
                    if st == 1:
                        raise self._cycle_error([t for t, _ in stack], dep)
                    state[dep] = 1
                    stack.append((dep, iter(self._deps(dep))))
                    break
                else:
                    stack.pop()
                    state[task] = 2
                    order.append(task)
        return order

    def _cycle_error(self, stack: list[Task], again: Task) -> GraphError:
        loop = stack[stack.index(again):] + [again]
        plugs: list[str] = []
        # stack runs consumer -> dependency; data flows the other way
        for consumer, dep in reversed(list(zip(loop, loop[1:]))):
            for conn in self._deps(consumer)[dep]:
                for p in (str(conn.src), str(conn.dst)):
                    if not plugs or plugs[-1] != p:
                        plugs.append(p)
        plugs.append(plugs[0])  # close the loop
        return GraphError(f"cycle in the graph: {' -> '.join(plugs)}",
                          hint="break the loop: a node cannot depend on its own result")

    # ------------------------------------------------------------------ dirty propagation
    def _plug_dirty(self, node: str, top: str) -> None:
        stack = [(node, top)]
        while stack:
            n, t = stack.pop()
            info = self._nodes[n].info
            for gi, (outs, ins) in enumerate(info.groups):
                if t in ins and self._cache.pop((n, gi), None) is not None:
                    stack.extend((n, o) for o in outs)
            stack.extend((c.dst.node, c.dst.top) for c in self._out[n].get(t, ()))

    def _dirty_node(self, node: _Node) -> None:
        for gi, (outs, _ins) in enumerate(node.info.groups):
            if self._cache.pop((node.name, gi), None) is not None:
                for o in outs:
                    self._plug_dirty(node.name, o)

    # ------------------------------------------------------------------ computing
    def _ensure(self, tasks: Iterable[Task]) -> None:
        order = self._topo(tasks, skip=lambda t: t in self._cache)
        ctx = _Context(self._cache)
        for task in order:
            self._cache[task] = self._run(task, ctx)

    def _run(self, task: Task, ctx: _Context) -> dict[str, Any]:
        """Compute one task; under an evaluate() plan, its inputs are found through the plan's compiled lookups."""
        node_name, gi = task
        node = self._nodes[node_name]
        outs = node.info.groups[gi][0]
        plan = ctx.plan
        if plan is None:
            inp = Inputs(node_name, lambda name: self._resolve_name(node, name, ctx),
                         lambda name: self._multi_values(node, name, ctx), ctx.carry.setdefault(task, {}),
                         lambda name: self._source_outputs(self._output_source(node, name), ctx))
        else:
            lookups = plan.lookups.get(node_name)
            if lookups is None:
                lookups = plan.lookups[node_name] = {}

            def resolve(name):
                lookup = lookups.get(name)
                if lookup is None:
                    lookup = lookups[name] = self._compile_input(node, name, plan)
                return lookup(ctx)

            def source(name):
                key = (_SOURCE, name)
                if key not in lookups:
                    lookups[key] = self._output_source(node, name)
                return self._source_outputs(lookups[key], ctx)

            inp = Inputs(node_name, resolve, lambda name: self._plan_multi_values(node, name, ctx, plan, lookups),
                         ctx.carry.setdefault(task, {}), source)
        inp.wanted = outs
        try:
            result = node.impl.compute(inp)
        except GraphError:
            raise
        except ValueError as e:
            if "broadcast" in str(e):
                raise GraphError(f"{node_name} ({node.type_name}): inputs have different frame counts ({e})") from None
            raise
        self.compute_count += 1
        node.computes += 1
        return result

    def _output_source(self, node: _Node, name: str):
        """``(task, output attribute)`` whose value input ``name`` of ``node`` is, unchanged (a whole
        connection from a plain output plug, no unit or type conversion), or None."""
        conns = self._in[node.name].get(name)
        if not conns or len(conns) != 1 or None not in conns:
            return None
        conn = conns[None]
        s = conn.src
        if (not s.output or s.index is not None or s.child is not None or s.comp is not None or conn.factor != 1.0
                or _CONVERSIONS.get(conn.dst.attr.type) is not None):
            return None
        return (s.node, self._nodes[s.node].info.group_of_output[s.top]), s.top

    def _source_outputs(self, source, ctx: _Context):
        """``(outputs, attribute, node type)`` of an :meth:`_output_source` in this pass, or None."""
        if source is None:
            return None
        task, top = source
        outputs = ctx.values.get(task)
        if outputs is None:
            outputs = ctx.fallback(task) if ctx.fallback else self._cache[task]
        return outputs, top, self._nodes[task[0]].impl

    def _resolve_name(self, node: _Node, name: str, ctx: _Context) -> Any:
        attrs, _ = node.attr_tables()
        try:
            attr = attrs[name]
        except KeyError:
            raise KeyError(f"{node.type_name} has no attribute {name!r}") from None
        if attr.multi:
            raise KeyError(f"{name} is a multi attribute: use inp.multi({name!r})")
        if attr.type == "compound":
            return {c.name: self._key_value(node, f"{name}.{c.name}", c, ctx) for c in attr.child_attrs}
        return self._key_value(node, name, attr, ctx)

    def _multi_values(self, node: _Node, name: str, ctx: _Context) -> list[tuple[int, Any]]:
        attrs, _ = node.attr_tables()
        attr = attrs[name]
        indices = set(node.multi_indices.get(name, ()))
        indices.update(int(k[len(name) + 1:k.index("]")]) for (n, k, _c) in ctx.overrides
                       if n == node.name and k.startswith(name + "["))
        result = []
        for i in sorted(indices):
            if attr.type == "compound":
                value = {c.name: self._key_value(node, f"{name}[{i}].{c.name}", c, ctx) for c in attr.child_attrs}
            else:
                value = self._key_value(node, f"{name}[{i}]", attr, ctx)
            result.append((i, value))
        return result

    # ------------------------------------------------------------------ compiled lookups (per plan)
    def _compile_input(self, node: _Node, name: str, plan: "_Plan"):
        """``ctx -> value`` of input ``name`` (what :meth:`_resolve_name` returns), for ``plan``."""
        attr = node.attr_tables()[0].get(name)
        if attr is None or attr.multi or attr.type == "compound":
            return lambda ctx: self._resolve_name(node, name, ctx)  # its errors, or a compound's dict
        return self._compile_key(node, name, attr, plan)

    def _plan_multi_values(self, node: _Node, name: str, ctx: _Context, plan: "_Plan", lookups: dict):
        """:meth:`_multi_values` through the plan's compiled lookups (element indices are read when
        run: ``set_attr`` may add one without changing the plan)."""
        attr = node.attr_tables()[0][name]
        extra = plan.override_indices.get((node.name, name))
        if extra is None:
            prefix = name + "["
            extra = plan.override_indices[(node.name, name)] = frozenset(
                int(k[len(prefix):k.index("]")]) for (n, k, _c) in plan.override_keys
                if n == node.name and k.startswith(prefix))
        indices = node.multi_indices.get(name, set())
        if extra:
            indices = indices | extra
        children = attr.child_attrs if attr.type == "compound" else None
        result = []
        for i in sorted(indices):
            if children is None:
                lookup = lookups.get((name, i))
                if lookup is None:
                    lookup = lookups[(name, i)] = self._compile_key(node, f"{name}[{i}]", attr, plan)
                result.append((i, lookup(ctx)))
                continue
            value = {}
            for c in children:
                lookup = lookups.get((name, i, c.name))
                if lookup is None:
                    lookup = lookups[(name, i, c.name)] = self._compile_key(node, f"{name}[{i}].{c.name}", c, plan)
                value[c.name] = lookup(ctx)
            result.append((i, value))
        return result

    def _compile_key(self, node: _Node, key: str, attr: Attr, plan: "_Plan", _seen: frozenset = frozenset()):
        """``ctx -> _key_value(node, key, attr, ctx)`` with the connection, override and conversion
        checks done once."""
        name = node.name
        if (name, key) in _seen:  # a loop of pass-through inputs: the general path reports it
            return lambda ctx: self._key_value(node, key, attr, ctx)
        seen = _seen | {(name, key)}
        conns = self._in[name].get(key) or {}
        whole = conns.get(None)
        base = self._compile_connection(whole, plan, seen) if whole is not None else \
            self._compile_stored(node, key, attr, plan)
        parts = {c: self._compile_connection(conn, plan, seen) for c, conn in conns.items() if c is not None}
        overridden = [c for c in range(len(attr.children)) if (name, key, c) in plan.override_keys] \
            if (name, key) in plan.component_overrides else []
        if not parts and not overridden:
            return base

        def assembled(ctx):  # connected or overridden components written into the whole value
            value = base(ctx)
            comps = {c: part(ctx) for c, part in parts.items()}
            for c in overridden:
                v = ctx.overrides.get((name, key, c))
                if v is not None:
                    comps[c] = v
            if not comps:
                return value
            frames = np.broadcast_shapes(value.shape[:-1], *(np.shape(v) for v in comps.values()))
            whole = np.empty(frames + value.shape[-1:])
            for c in range(value.shape[-1]):  # each component written once, from its part or the base
                part = comps.get(c)
                whole[..., c] = value[..., c] if part is None else part
            return whole

        return assembled

    def _compile_stored(self, node: _Node, key: str, attr: Attr, plan: "_Plan"):
        """``ctx -> value`` of an unconnected key: its override, else its stored value (this chunk's
        frames) or default. Stored values are read when run: ``set_attr`` keeps the plan."""
        values, animated, default = node.values, node.animated, attr.default_value()

        def stored(ctx):
            value = values.get(key, _MISSING)
            if value is _MISSING:
                return default
            if ctx.frame_slice is not None and key in animated:
                return _frames_of_value(value, ctx.frame_slice)
            return value

        if (node.name, key) not in plan.whole_overrides:
            return stored
        override = (node.name, key, None)

        def overridden(ctx):
            value = ctx.overrides.get(override)
            return stored(ctx) if value is None else value

        return overridden

    def _compile_connection(self, conn: Connection, plan: "_Plan", seen: frozenset):
        """``ctx -> _source_value(conn, ctx)``: from an output (a task's result) or, through a
        pass-through connection, from another node's input."""
        s = conn.src
        factor = conn.factor
        convert = _CONVERSIONS.get(conn.dst.attr.type if conn.dst.comp is None else "double")
        if s.output:
            task = (s.node, self._nodes[s.node].info.group_of_output[s.top])
            top, plain = s.top, s.index is None and s.child is None and s.comp is None
            cache, output_value = self._cache, self._output_value

            def read(ctx):
                outputs = ctx.values.get(task)
                if outputs is None:
                    outputs = ctx.fallback(task) if ctx.fallback else cache[task]
                value = outputs.get(top) if plain else None
                if value is None or callable(value):  # a child, element, component, thunk or missing output
                    value = output_value(s, outputs)
                return value
        else:
            inner, comp = self._compile_key(self._nodes[s.node], s.key, s.attr, plan, seen), s.comp

            def read(ctx):
                value = inner(ctx)
                return value if comp is None else value[..., comp]

        if factor == 1.0 and convert is None:
            return read

        def converted(ctx):
            value = read(ctx)
            if factor != 1.0:
                value = value * factor
            return value if convert is None else convert(value)

        return converted

    def _key_value(self, node: _Node, key: str, attr: Attr, ctx: _Context) -> Any:
        """Whole value stored under ``key``: override, connection, stored or default, with
        connected or overridden components assembled in."""
        name = node.name
        conns = self._in[name].get(key)
        overridden = name in ctx.override_nodes
        value = ctx.overrides.get((name, key, None)) if overridden else None
        if value is None:
            whole = conns.get(None) if conns else None
            if whole is not None:
                value = self._source_value(whole, ctx)
            else:
                value = node.values.get(key, _MISSING)
                if value is _MISSING:
                    value = attr.default_value()
                elif ctx.frame_slice is not None and key in node.animated:
                    value = _frames_of_value(value, ctx.frame_slice)
        if conns and (len(conns) > 1 or None not in conns):
            parts = {c: conn for c, conn in conns.items() if c is not None}
        else:
            parts = None
        if overridden and (name, key) in ctx.component_overrides:
            parts = parts or {}
            for c in range(len(attr.children)):
                ov = ctx.overrides.get((name, key, c))
                if ov is not None:
                    parts[c] = ov
        if parts:
            comps = {c: (self._source_value(p, ctx) if isinstance(p, Connection) else p) for c, p in parts.items()}
            frames = np.broadcast_shapes(value.shape[:-1], *(np.shape(v) for v in comps.values()))
            value = np.array(np.broadcast_to(value, frames + value.shape[-1:]), dtype=np.float64)
            for c, v in comps.items():
                value[..., c] = v
        return value

    def _input_value(self, ref: PlugRef, ctx: _Context) -> Any:
        node = self._nodes[ref.node]
        value = self._key_value(node, ref.key, ref.attr, ctx)
        return value[..., ref.comp] if ref.comp is not None else value

    def _source_value(self, conn: Connection, ctx: _Context) -> Any:
        s = conn.src
        if s.output:
            node = self._nodes[s.node]
            task = (s.node, node.info.group_of_output[s.top])
            outputs = ctx.values.get(task)
            if outputs is None:
                outputs = ctx.fallback(task) if ctx.fallback else self._cache[task]
            value = self._output_value(s, outputs)
        else:
            value = self._input_value(s, ctx)
        if conn.factor != 1.0:
            value = value * conn.factor
        convert = _CONVERSIONS.get(conn.dst.attr.type if conn.dst.comp is None else "double")
        return value if convert is None else convert(value)

    def _output_value(self, ref: PlugRef, outputs: dict[str, Any]) -> Any:
        try:
            value = outputs[ref.top]
            if callable(value):  # a lazily computed output: computed on first read, then kept
                value = outputs[ref.top] = value()
        except KeyError:
            attr = self._nodes[ref.node].info.attrs[ref.top]
            if attr.type in ("double2", "double3", "double4") and all(c in outputs for c in attr.children):
                value = np.stack(np.broadcast_arrays(*(outputs[c] for c in attr.children)), axis=-1)
            else:
                raise GraphError(f"internal: {ref.node} ({self._nodes[ref.node].type_name}) did not compute "
                                 f"{ref.top}") from None
        if ref.index is not None:
            try:
                value = value[ref.index]
            except (KeyError, IndexError):
                raise GraphError(f"{ref} does not exist: {ref.node} computed no element {ref.index}") from None
        if ref.child is not None:
            value = value[ref.child]
        if ref.comp is not None:
            value = value[..., ref.comp]
        return value

    # ------------------------------------------------------------------ batched evaluation
    def evaluate(self, plugs: Iterable[str], inputs: Mapping[str, Any] | None = None, *,
                 chunk_size: int = DEFAULT_CHUNK) -> dict[str, np.ndarray]:
        """Evaluate ``plugs`` for every frame of the animated inputs, in chunks of frames.

        ``inputs`` maps unconnected input plugs to values (degrees for angles); an array with a
        leading frame axis animates the plug. Returns plug -> array with frames first,
        ``(F, *shape)``, made for the caller, or, when nothing asked for needs evaluating per
        frame, the values as ``get_attr`` gives them (read-only; a stored animated input asked
        for alone comes back so, as its stored (F, *shape) array).
        """
        refs = [self._plug(p) for p in plugs]
        overrides, framed_overrides, frames = self._evaluation_inputs(inputs or {})

        plan = self._plan(refs, overrides, framed_overrides)
        for plug, n in plan.animated_frames():
            frames = self._check_frames(frames, n, plug)
        self._ensure(plan.static)
        once, per_chunk = plan.once, plan.per_chunk

        const_ctx = _Context({}, fallback=self._cache.__getitem__,
                             overrides={k: v for k, v in overrides.items() if k not in framed_overrides}, plan=plan)
        for task in once:
            const_ctx.values[task] = self._run(task, const_ctx)

        def fallback(task):
            return const_ctx.values[task] if task in const_ctx.values else self._cache[task]

        if frames is None:
            ctx = _Context(const_ctx.values, fallback=fallback, overrides=overrides)
            return {str(r): _user_view(r, self._read(r, ctx)) for r in refs}

        consumers = dict(plan.consumers)
        wanted_by_task: dict[Task, list[PlugRef]] = {}
        read_after: list[PlugRef] = []
        for ref in refs:
            task = (ref.node, self._nodes[ref.node].info.group_of_output[ref.top]) if ref.output else None
            if task in consumers:
                wanted_by_task.setdefault(task, []).append(ref)
            else:
                read_after.append(ref)  # a static output or an input plug, read once the chunk is done
                if not ref.output:
                    for dep in self._plug_deps(ref.node, ref.top):
                        if dep in consumers:
                            consumers[dep] += 1  # keep the source's values until then
        buffers: dict[str, np.ndarray] = {}
        kept: set[int] = set()
        carry: dict = {}
        chunk = max(1, int(chunk_size))
        for start in range(0, frames, chunk):
            sl = slice(start, min(frames, start + chunk))
            n = sl.stop - sl.start
            chunk_overrides = dict(overrides)
            for key in framed_overrides:
                chunk_overrides[key] = _frames_of_value(overrides[key], sl)
            ctx = _Context({}, fallback=fallback, overrides=chunk_overrides, frame_slice=sl, carry=carry, plan=plan)
            remaining = dict(consumers)
            releases = plan.releases
            for task in per_chunk:
                ctx.values[task] = self._run(task, ctx)
                for ref in wanted_by_task.get(task, ()):
                    self._store(buffers, ref, self._read(ref, ctx), sl, n, frames, kept)
                for dep in releases[task]:
                    remaining[dep] -= 1
                    if remaining[dep] == 0:
                        del ctx.values[dep]
                if remaining[task] == 0:
                    del ctx.values[task]
            for ref in read_after:
                self._store(buffers, ref, self._read(ref, ctx), sl, n, frames, kept)
        return {str(r): _to_user(r, buffers[str(r)]) for r in refs}

    def _read(self, ref: PlugRef, ctx: _Context) -> Any:
        if ref.output:
            task = (ref.node, self._nodes[ref.node].info.group_of_output[ref.top])
            outputs = ctx.values.get(task)
            if outputs is None:
                outputs = ctx.fallback(task)
            return self._output_value(ref, outputs)
        return self._input_value(ref, ctx)

    def _store(self, buffers, ref: PlugRef, value, sl: slice, n: int, frames: int, kept: set[int]) -> None:
        """Put one chunk's ``value`` of ``ref`` into its result buffer (made on the first chunk).

        An evaluation in one chunk keeps a computed array as its own buffer instead of copying it:
        an array that owns its memory was made by this pass (stored values and inputs are only
        ever read through views of their frames). ``kept`` holds the ids of the arrays kept so
        far: each is kept for one plug only."""
        if isinstance(value, (np.generic, float, int, bool)):
            value = np.asarray(value)
        if not isinstance(value, np.ndarray):
            raise GraphError(f"{ref} holds {type(value).__name__} data, which cannot be evaluated over frames; "
                             "request a numeric plug")
        key = str(ref)
        if not _is_framed(value, ref.base_ndim):
            value = np.broadcast_to(value, (n,) + value.shape)
        elif n == frames and value.base is None and key not in buffers and id(value) not in kept:
            kept.add(id(value))
            buffers[key] = value
            return
        buf = buffers.get(key)
        if buf is None:
            buf = buffers[key] = np.empty((frames,) + value.shape[1:], dtype=value.dtype)
        buf[sl] = value

    def _evaluation_inputs(self, inputs: Mapping[str, Any]):
        overrides: dict[tuple[str, str, int | None], Any] = {}
        framed: set[tuple[str, str, int | None]] = set()
        frames: int | None = None
        for plug, raw in inputs.items():
            ref = self._plug(plug)
            if ref.output:
                raise GraphError(f"{ref} is an output; evaluate() inputs must be input plugs")
            conns = self._in[ref.node].get(ref.key, {})
            if ref.comp in conns or None in conns or (ref.comp is None and conns):
                raise GraphError(f"{ref} is connected; an evaluate() input must be an unconnected plug")
            leaf = ref.attr if ref.comp is None else dataclasses.replace(ref.attr, type="double", children=(),
                                                                          default=None)
            value = leaf.coerce(raw, plug=str(ref), degrees=True)
            key = (ref.node, ref.key, ref.comp)
            overrides[key] = value
            if _is_framed(value, ref.base_ndim) or getattr(value, "frames", None) is not None:
                framed.add(key)
                frames = self._check_frames(frames, _frame_count(value), str(ref))
        return overrides, framed, frames

    @staticmethod
    def _check_frames(frames: int | None, n: int, plug: str) -> int:
        if n == 0:   # (no chunk would run, and no node's output shape could be known)
            raise GraphError(f"{plug} has 0 frames; an animated value needs at least one frame")
        if frames is not None and frames != n:
            raise GraphError(f"{plug} has {n} frames but other animated inputs have {frames}")
        return n

    def _plan(self, refs: list[PlugRef], overrides, framed_overrides) -> "_Plan":
        """The schedule of one evaluate() call, cached until the topology or the set of animated
        stored values changes."""
        key = (tuple(str(r) for r in refs), frozenset(overrides), frozenset(framed_overrides), self._animated_version)
        plan = self._plan_cache.get(key)
        if plan is not None:
            return plan
        roots: list[Task] = []
        for ref in refs:
            if ref.output:
                roots.append((ref.node, self._nodes[ref.node].info.group_of_output[ref.top]))
            else:
                roots.extend(self._plug_deps(ref.node, ref.top))
        order = self._topo(roots, skip=None)
        varying, animated = self._varying_tasks(order, overrides, framed_overrides)
        per_chunk = [t for t in order if varying.get(t) == "framed"]
        consumers = {t: 0 for t in per_chunk}
        releases = {t: tuple(dep for dep in self._deps(t) if dep in consumers) for t in per_chunk}
        for deps in releases.values():
            for dep in deps:
                consumers[dep] += 1
        plan = _Plan(self, [t for t in order if t not in varying], [t for t in order if varying.get(t) == "constant"],
                     per_chunk, consumers, animated, releases,
                     override_keys=frozenset(overrides),
                     whole_overrides=frozenset((n, k) for n, k, c in overrides if c is None),
                     component_overrides=frozenset((n, k) for n, k, c in overrides if c is not None))
        if len(self._plan_cache) > 64:
            self._plan_cache.clear()
        self._plan_cache[key] = plan
        return plan

    def _varying_tasks(self, order: list[Task], overrides, framed_overrides):
        """Which tasks depend on evaluate() inputs or animated stored values: "framed" (on a value
        with frames) or "constant" (on a constant override). Returns (kinds, animated stored keys read)."""
        override_tops: dict[tuple[str, str], bool] = {}
        for n, k, c in overrides:
            top = (n, _top_of(k))
            override_tops[top] = override_tops.get(top, False) or (n, k, c) in framed_overrides
        result: dict[Task, str] = {}
        animated: set[tuple[str, str]] = set()
        for task in order:
            kinds = {result.get(dep) for dep in self._deps(task)}
            for n, top in self._read_tops(task):
                node = self._nodes[n]
                for key in node.animated:
                    if _top_of(key) == top and \
                            None not in self._in[n].get(key, {}):
                        animated.add((n, key))
                        kinds.add("framed")
                flag = override_tops.get((n, top))
                if flag is not None:
                    kinds.add("framed" if flag else "constant")
            if "framed" in kinds:
                result[task] = "framed"
            elif "constant" in kinds:
                result[task] = "constant"
        return result, animated

    def _read_tops(self, task: Task) -> set[tuple[str, str]]:
        """(node, input top) pairs whose stored values a task reads, following pass-through inputs."""
        node_name, gi = task
        tops = {(node_name, t) for t in self._nodes[node_name].info.groups[gi][1]}
        stack = list(tops)
        while stack:
            n, t = stack.pop()
            for key, byc in self._in[n].items():
                if _top_of(key) == t:
                    for conn in byc.values():
                        if not conn.src.output and (conn.src.node, conn.src.top) not in tops:
                            tops.add((conn.src.node, conn.src.top))
                            stack.append((conn.src.node, conn.src.top))
        return tops

    # ------------------------------------------------------------------ statistics
    def compute_counts(self) -> dict[str, int]:
        """How many times each node has computed (for tests of dirty propagation)."""
        return {n.name: n.computes for n in self._nodes.values()}

    # ------------------------------------------------------------------ serialisation
    def to_json(self) -> str:
        """Stable, diffable JSON: nodes in creation order, values in user units (degrees)."""
        from autorig.graph import serialize
        return serialize.graph_to_json(self)

    @classmethod
    def from_json(cls, text: str) -> "Graph":
        from autorig.graph import serialize
        return serialize.graph_from_json(cls, text)

    def to_dot(self) -> str:
        """Graphviz DOT of nodes and their connected plugs, like Maya's node editor."""
        from autorig.graph import serialize
        return serialize.graph_to_dot(self)
