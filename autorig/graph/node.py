"""Node types: how a Maya-style node is declared once and registered.

A node type names itself with Maya's type name (``blendColors``), lists its
attributes with Maya's names, and computes its outputs from its inputs with a
pure, batched function. Values are numpy arrays: a constant has its base shape
(``()`` for a double, ``(3,)`` for a double3, ``(4, 4)`` for a matrix); an
animated value has frames first (``(F,)``, ``(F, 3)``, ``(F, 4, 4)``). Node code
is written once with broadcasting and serves one pose and ten thousand frames.

Angle attributes (``angle=True``) hold radians; the graph converts to and from
degrees at its user-facing edge (``set_attr``, ``get_attr``, ``evaluate``), and
connections between angle and non-angle plugs convert units the way Maya's
``unitConversion`` nodes do.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from autorig.errors import GraphError, did_you_mean
from autorig.math import affine_inverse, is_rigid, rigid_inverse

#: Shape of one value of each attribute type (no frame axis). ``None`` marks
#: types whose values are Python objects (strings and geometry data).
BASE_SHAPES: dict[str, tuple[int, ...] | None] = {
    "double": (),
    "double2": (2,),
    "double3": (3,),
    "double4": (4,),
    "matrix": (4, 4),
    "int": (),
    "bool": (),
    "enum": (),
    "doubleArray": (-1,),
    "string": None,
    "compound": None,
    "nurbsCurve": None,
    "nurbsSurface": None,
    "mesh": None,
    "geometry": None,  # any of nurbsCurve / nurbsSurface / mesh (Maya's generic geometry plugs, e.g. skinCluster)
}

NUMERIC_TYPES = frozenset({"double", "double2", "double3", "double4", "matrix", "int", "bool", "enum", "doubleArray"})
SCALAR_TYPES = frozenset({"double", "int", "bool", "enum"})
DATA_TYPES = frozenset({"string", "nurbsCurve", "nurbsSurface", "mesh", "geometry"})
GEOMETRY_TYPES = frozenset({"nurbsCurve", "nurbsSurface", "mesh", "geometry"})
_DTYPES = {"int": np.int64, "enum": np.int64, "bool": np.bool_}

_VECTOR_SUFFIXES = {"double2": ("X", "Y"), "double3": ("X", "Y", "Z"), "double4": ("X", "Y", "Z", "W")}


@dataclass(frozen=True)
class Attr:
    """One attribute of a node type, with Maya's name and meaning.

    ``children`` names the components of a double3/double4 (``translateX``…)
    or, for a ``compound``, holds the child ``Attr`` s (``target[i].targetWeight``).
    """

    name: str
    type: str
    default: Any = None
    output: bool = False
    children: tuple = ()
    multi: bool = False
    angle: bool = False
    min: float | None = None
    max: float | None = None
    enum: tuple[str, ...] = ()
    keyable: bool = False
    description: str = ""

    def __post_init__(self):
        if self.type not in BASE_SHAPES:
            raise ValueError(f"unknown attribute type {self.type!r} for {self.name!r}")
        if self.type in _VECTOR_SUFFIXES and not self.children:
            object.__setattr__(self, "children", tuple(self.name + s for s in _VECTOR_SUFFIXES[self.type]))

    @property
    def base_shape(self) -> tuple[int, ...] | None:
        return BASE_SHAPES[self.type]

    @property
    def is_numeric(self) -> bool:
        return self.type in NUMERIC_TYPES

    @property
    def child_attrs(self) -> tuple["Attr", ...]:
        """Compound children (empty for other types)."""
        return self.children if self.type == "compound" else ()

    def default_value(self) -> Any:
        """The attribute's default as stored (radians for angles); a shared read-only array."""
        try:
            return self.__dict__["_default"]
        except KeyError:
            value = self._make_default()
            if isinstance(value, np.ndarray):
                value.flags.writeable = False
            object.__setattr__(self, "_default", value)
            return value

    def _make_default(self) -> Any:
        if self.type == "compound":
            return None
        if self.type in DATA_TYPES:
            return self.default if self.type == "string" and self.default is not None else (
                "" if self.type == "string" else None)
        if self.type == "matrix":
            return np.eye(4) if self.default is None else np.asarray(self.default, dtype=np.float64)
        if self.type == "doubleArray":
            return np.zeros(0) if self.default is None else np.asarray(self.default, dtype=np.float64)
        if self.type == "enum" and isinstance(self.default, str):
            return np.asarray(self.enum.index(self.default), dtype=np.int64)
        dtype = _DTYPES.get(self.type, np.float64)
        if self.default is None:
            return np.zeros(self.base_shape, dtype=dtype)
        value = np.asarray(self.default, dtype=dtype)
        if self.angle:
            value = np.asarray(np.deg2rad(value))  # stay an ndarray (0-d too)
        return value

    def coerce(self, value: Any, *, plug: str, degrees: bool) -> Any:
        """Turn a user value into a stored value (radians, right dtype, enum names resolved)."""
        if self.type == "string":
            if not isinstance(value, str):
                raise GraphError(f"{plug} is a string attribute; got {type(value).__name__}")
            return value
        if self.type in DATA_TYPES:
            return value
        if self.type == "enum" and isinstance(value, str):
            if value not in self.enum:
                raise GraphError(f"{plug} has no enum value {value!r}",
                                 hint=did_you_mean(value, self.enum) or f"choose one of {', '.join(self.enum)}")
            return np.asarray(self.enum.index(value), dtype=np.int64)
        try:
            arr = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError):
            raise GraphError(f"{plug} expects a number or numeric array; got {value!r:.60}") from None
        base = self.base_shape
        if base is not None and base != (-1,):
            if arr.shape[arr.ndim - len(base):] != base or arr.ndim > len(base) + 1:
                raise GraphError(f"{plug} is a {self.type}; a value must have shape {base} or (frames, *{base}), "
                                 f"got {arr.shape}")
        if self.min is not None or self.max is not None:
            arr = np.clip(arr, self.min, self.max)
        if self.angle and degrees:
            arr = np.asarray(np.deg2rad(arr))  # stay an ndarray (0-d too)
        if self.type in _DTYPES:
            arr = arr.astype(_DTYPES[self.type]) if self.type != "bool" else arr != 0
        return arr


class NodeType:
    """Base class of node types. Subclasses set ``type_name`` and ``attributes``
    and implement ``compute(self, inp) -> dict`` of output values.

    An output may be returned as a zero-argument callable: the graph calls it
    only if something reads that output (transforms return their inverse
    matrices this way). ``inp.wanted`` names the outputs this call must produce.

    Matrix facts travel with the values: a compute may return, under the key
    :data:`RIGID`, the names of its matrix outputs that are rigid (rotation and
    translation only) for every frame, and under :data:`SCALED` a dict of matrix
    outputs whose 3×3 is a rotation times ``diag(s)``, each with that ``s``, as
    proven by its inputs' structure (not by a numeric test); ``inverse_outputs``
    pairs a matrix output with the output holding its inverse. Readers ask
    ``inp.rigid(name)``, ``inp.scaled(name)`` and ``inp.inverse(name)``.
    """

    type_name: ClassVar[str] = ""
    attributes: ClassVar[tuple[Attr, ...]] = ()
    #: output name -> input names that affect it; unlisted outputs depend on all inputs.
    affects: ClassVar[dict[str, tuple[str, ...]]] = {}
    #: matrix output -> the output holding its inverse (``worldMatrix`` -> ``worldInverseMatrix``)
    inverse_outputs: ClassVar[dict[str, str]] = {}
    #: filled by ``register_node``
    _info: ClassVar["TypeInfo"]

    def compute(self, inp: "Inputs") -> dict[str, Any]:  # pragma: no cover - abstract
        raise NotImplementedError

    def attribute_changed(self, graph, node: str, attr: str) -> None:
        """Called after ``graph.set_attr`` stored a value on this node (e.g. an
        expression re-parses its text and rewires its plugs)."""


@dataclass
class TypeInfo:
    """Lookup tables derived once from a node type's attribute list."""

    attrs: dict[str, Attr]
    #: child name -> (parent top-level attr name, component index) for double3/double4 children
    components: dict[str, tuple[str, int]]
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    #: evaluation groups: (outputs, inputs) pairs; outputs of one group are computed together
    groups: tuple[tuple[frozenset[str], frozenset[str]], ...]
    group_of_output: dict[str, int] = field(default_factory=dict)


_REGISTRY: dict[str, type[NodeType]] = {}


def build_type_info(attributes: tuple[Attr, ...], affects: dict[str, tuple[str, ...]]) -> TypeInfo:
    attrs: dict[str, Attr] = {}
    components: dict[str, tuple[str, int]] = {}
    for a in attributes:
        attrs[a.name] = a
        if a.type in _VECTOR_SUFFIXES:
            for i, c in enumerate(a.children):
                components[c] = (a.name, i)
    inputs = tuple(a.name for a in attributes if not a.output)
    outputs = tuple(a.name for a in attributes if a.output)
    by_inputs: dict[frozenset[str], set[str]] = {}
    for out in outputs:
        ins = frozenset(affects.get(out, inputs))
        by_inputs.setdefault(ins, set()).add(out)
    groups = tuple((frozenset(outs), ins) for ins, outs in sorted(by_inputs.items(), key=lambda kv: sorted(kv[1])))
    if not groups:
        groups = ((frozenset(), frozenset(inputs)),)
    group_of_output = {o: gi for gi, (outs, _) in enumerate(groups) for o in outs}
    return TypeInfo(attrs, components, inputs, outputs, groups, group_of_output)


def register_node(cls: type[NodeType]) -> type[NodeType]:
    """Class decorator: register a node type under its Maya type name."""
    if not cls.type_name:
        raise ValueError(f"{cls.__name__} has no type_name")
    cls._info = build_type_info(tuple(cls.attributes), dict(cls.affects))
    _REGISTRY[cls.type_name] = cls
    return cls


def node_type(type_name: str) -> type[NodeType]:
    """The registered class for a Maya type name, or a GraphError with a suggestion."""
    _ensure_builtin_nodes()
    try:
        return _REGISTRY[type_name]
    except KeyError:
        raise GraphError(f"unknown node type {type_name!r}",
                         hint=did_you_mean(type_name, _REGISTRY)) from None


def registered_types() -> list[str]:
    _ensure_builtin_nodes()
    return sorted(_REGISTRY)


def _ensure_builtin_nodes() -> None:
    from autorig.graph import nodes  # noqa: F401  (registers the built-in node types)


#: Key of a compute result listing its matrix outputs that are rigid for every frame (see NodeType).
RIGID = "<rigid>"
#: Key of a compute result mapping matrix outputs to ``s (…,3)``: the output's 3×3 is an orthonormal
#: matrix times ``diag(s)`` for every frame, ``s`` not all ones (see NodeType). A DAG node's own scale.
SCALED = "<scaled>"


class Inputs:
    """What a node's ``compute`` sees: its input values, resolved lazily.

    ``inp["blender"]`` is an array (constant or frames-first); ``inp.multi(name)``
    lists the existing elements of a multi attribute as ``(index, value)``
    pairs sorted by index (compound elements are dicts child -> value);
    ``inp.carry`` persists across the frame chunks of one evaluation;
    ``inp.rigid(name)`` and ``inp.inverse(name)`` use what the node upstream of a
    matrix input knows about it.
    """

    __slots__ = ("_resolve", "_multi", "_source", "_cache", "carry", "node", "wanted")

    def __init__(self, node: str, resolve, multi, carry: dict, source=None):
        self.node = node
        self._resolve = resolve
        self._multi = multi
        # name -> (source node's outputs, source attribute, its type) when the input is an output's
        # value, unchanged (a whole connection, no conversion); else None
        self._source = source
        self._cache: dict[str, Any] = {}
        self.carry = carry
        self.wanted: frozenset[str] = frozenset()  # the outputs this compute must produce

    def __getitem__(self, name: str) -> Any:
        try:
            return self._cache[name]
        except KeyError:
            value = self._cache[name] = self._resolve(name)
            return value

    def multi(self, name: str) -> list[tuple[int, Any]]:
        return self._multi(name)

    def rigid(self, name: str) -> bool:
        """Whether matrix input ``name`` is rigid for every frame: its source output was declared
        rigid (:data:`RIGID`), or it is one constant matrix that :func:`autorig.math.is_rigid`."""
        source = self._source(name) if self._source is not None else None
        if source is not None:
            outputs, attr, _impl = source
            return attr in outputs.get(RIGID, ())
        value = self[name]
        if not (isinstance(value, np.ndarray) and value.shape == (4, 4)):
            return False
        return value.tolist() == _IDENTITY or is_rigid(value)  # the unparented default first: no arithmetic

    def scaled(self, name: str):
        """``s (…,3)`` when matrix input ``name`` is an orthonormal matrix times ``diag(s)`` for every
        frame, as its source output declared (:data:`SCALED`); else None."""
        source = self._source(name) if self._source is not None else None
        if source is None:
            return None
        outputs, attr, _impl = source
        scaled = outputs.get(SCALED)
        return None if scaled is None else scaled.get(attr)

    def inverse(self, name: str):
        """A zero-argument callable giving the inverse of matrix input ``name`` (``(4,4)`` or
        ``(F,4,4)``): its source node's inverse output when it has one (computed once for all
        readers, e.g. every child's ``parentInverseMatrix`` is the parent's
        ``worldInverseMatrix``), else the rigid or the affine inverse of the value."""
        source = self._source(name) if self._source is not None else None
        if source is not None:
            outputs, attr, impl = source
            inverse_name = impl.inverse_outputs.get(attr)
            if inverse_name is not None and inverse_name in outputs:
                return lambda: _read_output(outputs, inverse_name)
        value = self[name]
        if self.rigid(name):
            return lambda: rigid_inverse(value)
        return lambda: affine_inverse(value)


_IDENTITY = np.eye(4).tolist()


def _read_output(outputs: dict, name: str) -> Any:
    """``outputs[name]``, computing a lazily returned output once (it is kept for other readers)."""
    value = outputs[name]
    if callable(value):
        value = outputs[name] = value()
    return value
