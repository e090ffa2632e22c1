"""Geometry data carried on graph plugs: NURBS curves, NURBS surfaces, triangle meshes.

Values of the ``nurbsCurve``, ``nurbsSurface`` and ``mesh`` attribute types (and the
generic ``geometry`` type that accepts any of them) are these frozen dataclasses.
Their point arrays are batched like every other value: a constant shape has no
frame axis (cvs ``(n, 3)``), an animated one has frames first (``(F, n, 3)``).
Knots, degrees, forms, faces and uvs never animate.

Knots are in Maya's form (``n_cv + degree - 1`` values; see ``autorig.math.nurbs``).
``form`` is Maya's enum: 0 open, 1 closed, 2 periodic. A periodic curve stores its
first ``degree`` CVs again at the end, as Maya does, and wraps its parameter.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from functools import cached_property

import numpy as np

from autorig.errors import GraphError
from autorig.math import nurbs
from autorig.math.triangles import nearest_triangle, triangle_barycentric, triangle_distance2, triangle_table
from autorig.math.vectors import cross

FORMS = ("open", "closed", "periodic")


def _transform_points(matrix: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(…,4,4) matrices applied to (…, n, 3) points (column vectors): (…, n, 3)."""
    m = np.asarray(matrix, dtype=np.float64)
    return np.einsum("...ij,...nj->...ni", m[..., :3, :3], points) + m[..., None, :3, 3]


def _form_index(form) -> int:
    if isinstance(form, str):
        if form not in FORMS:
            raise GraphError(f"unknown NURBS form {form!r}: choose one of {', '.join(FORMS)}")
        return FORMS.index(form)
    f = int(form)
    if f not in (0, 1, 2):
        raise GraphError(f"NURBS form must be 0 (open), 1 (closed) or 2 (periodic), got {f}")
    return f


def _store_read_only(data) -> None:
    """Replace the array fields of ``data`` by read-only views of them (None stays).

    A data object is shared by every reader of the plug that holds it, and what it caches
    (arc-length tables, search grids) is derived from these arrays: a reader writing into one
    would change it, and stale every cache, under all the others. Only the view's flag: the
    array the object was made from, if a caller passed one in, stays the caller's (writable)."""
    for f in fields(data):
        a = getattr(data, f.name)
        if isinstance(a, np.ndarray) and a.flags.writeable:
            view = a.view()
            view.flags.writeable = False
            object.__setattr__(data, f.name, view)


def _freeze(*arrays) -> None:
    """Make ``arrays`` (None skipped) read-only in place: a member cached on a data object is
    computed once and shared by every reader of it, so no reader may change it under the others."""
    for a in arrays:
        if isinstance(a, np.ndarray):
            a.setflags(write=False)


def _cvs_frame_slice(data, frames: slice):
    """``data`` (an animated curve or surface) over ``frames``: its cvs, and its weights if they animate too."""
    weights = data.weights
    if weights is not None and weights.ndim == data.cvs.ndim - 1:
        weights = weights[frames]
    return replace(data, cvs=data.cvs[frames], weights=weights)


# --------------------------------------------------------------------------- curves

@dataclass(frozen=True, eq=False)
class NurbsCurveData:
    """A NURBS curve: ``cvs`` (…, n, 3), ``knots`` (n + degree − 1,) Maya form,
    ``degree``, ``form`` (0 open, 1 closed, 2 periodic), optional rational
    ``weights`` (…, n)."""

    cvs: np.ndarray
    knots: np.ndarray
    degree: int = 3
    form: int = 0
    weights: np.ndarray | None = None

    def __post_init__(self):
        cvs = np.asarray(self.cvs, dtype=np.float64)
        knots = np.asarray(self.knots, dtype=np.float64)
        degree = int(self.degree)
        object.__setattr__(self, "cvs", cvs)
        object.__setattr__(self, "knots", knots)
        object.__setattr__(self, "degree", degree)
        object.__setattr__(self, "form", _form_index(self.form))
        if cvs.ndim not in (2, 3) or cvs.shape[-1] != 3:
            raise GraphError(f"curve control points must have shape (n, 3) or (frames, n, 3), got {cvs.shape}")
        if degree < 1:
            raise GraphError(f"curve degree must be at least 1, got {degree}")
        n = cvs.shape[-2]
        if n < degree + 1:
            raise GraphError(f"a degree-{degree} curve needs at least {degree + 1} control points, got {n}")
        if knots.shape != (n + degree - 1,):
            raise GraphError(f"a degree-{degree} curve with {n} control points needs {n + degree - 1} knots "
                             f"(Maya form), got {knots.size}")
        if np.any(np.diff(knots) < 0):
            raise GraphError("curve knots must be non-decreasing")
        if knots[degree - 1] >= knots[n - 1]:
            raise GraphError("curve knots give an empty parameter range")
        if self.weights is not None:
            w = np.asarray(self.weights, dtype=np.float64)
            if w.shape[-1:] != (n,):
                raise GraphError(f"curve weights must have shape (…, {n}), got {w.shape}")
            if np.any(w <= 0):
                raise GraphError("curve weights must be positive")
            object.__setattr__(self, "weights", w)
        _store_read_only(self)

    @classmethod
    def uniform(cls, cvs, degree: int = 3, form=0, weights=None) -> "NurbsCurveData":
        """A curve with Maya's uniform knots (domain 0..spans)."""
        cvs = np.asarray(cvs, dtype=np.float64)
        f = _form_index(form)
        try:
            knots = nurbs.uniform_maya_knots(cvs.shape[-2], degree, "periodic" if f == 2 else "open")
        except ValueError as e:
            raise GraphError(f"curve: {e}") from None
        return cls(cvs, knots, degree, f, weights)

    # ---- shape facts
    @property
    def n_cvs(self) -> int:
        return self.cvs.shape[-2]

    @property
    def frames(self) -> int | None:
        """Frame count, or None for a constant curve."""
        return self.cvs.shape[0] if self.cvs.ndim == 3 else None

    def frame_slice(self, frames: slice) -> "NurbsCurveData":
        """The same curve over ``frames`` only (the graph's chunked evaluation); a constant curve is itself."""
        return self if self.frames is None else _cvs_frame_slice(self, frames)

    @property
    def periodic(self) -> bool:
        return self.form == 2

    @property
    def domain(self) -> tuple[float, float]:
        """Maya's (minValue, maxValue)."""
        return nurbs.knot_domain(self.knots, self.degree)

    @property
    def spans(self) -> int:
        return nurbs.span_count(self.knots, self.degree)

    # ---- evaluation (u (…,) broadcasts against the frame axis)
    def derivatives(self, u, order: int = 1) -> np.ndarray:
        """[C, C', …] at ``u``: (order + 1, …, 3)."""
        u = np.asarray(u, dtype=np.float64)
        planes = self.span_planes if u.shape == (self.frames,) and self.weights is None else None
        return nurbs.curve_derivatives(self.cvs, self.knots, self.degree, u, order, self.weights, self.periodic,
                                       span_planes=planes)

    @cached_property
    def span_planes(self) -> np.ndarray | None:
        """Per-frame span polynomials (3, spans, degree + 1, F) of an animated polynomial curve,
        built once per data object (every reader of it shares them); None otherwise."""
        if self.frames is None or self.weights is not None:
            return None
        planes = nurbs.span_coefficient_planes(self.cvs, self.knots, self.degree)
        _freeze(planes)
        return planes

    def point(self, u) -> np.ndarray:
        return self.derivatives(u, 0)[0]

    def tangent(self, u, first_derivative=None) -> np.ndarray:
        """Unit tangent (…, 3), finite at cusps and on degenerate curves (C' may be passed in)."""
        return nurbs.curve_tangent(self.cvs, self.knots, self.degree, u, self.weights, self.periodic,
                                   first_derivative)

    def parameter(self, u) -> np.ndarray:
        """``u`` clamped to the domain (wrapped on periodic curves)."""
        return nurbs.clamp_parameter(u, self.knots, self.degree, self.periodic)

    def percentage_to_parameter(self, fraction) -> np.ndarray:
        """0..1 over the parameter range (not arc length) → parameter."""
        lo, hi = self.domain
        return lo + np.asarray(fraction, dtype=np.float64) * (hi - lo)

    @cached_property
    def arc_length_table(self) -> nurbs.ArcLengthTable:
        """(u, s) table, per frame for animated curves (computed once per data object).

        A constant curve gets a dense table (up to 256 samples per span, built once;
        inversions are table-accurate, better than 1e-9 of the length even on a badly
        parameterised curve); an animated curve a coarse one (4 per span, since it is
        built every frame), whose inversions are finished by exact Newton steps.
        """
        if self.frames is None:
            table = nurbs.arc_length_table(self.cvs, self.knots, self.degree,
                                           nurbs.dense_samples_per_span(self.spans), self.weights)
        else:
            table = nurbs.arc_length_table(self.cvs, self.knots, self.degree, 4, self.weights,
                                           span_planes=self.span_planes)
        _freeze(table.u, table.s, table.speed, table.end_speed, table.derivative_planes, *(table.square_planes or ()))
        return table

    @cached_property
    def arc_length(self) -> np.ndarray:
        """Total length (…,): () for a constant curve, (F,) for an animated one.

        Read from the arc-length table when something (a motionPath in fractionMode) has
        built it, else integrated directly (cheaper)."""
        if "arc_length_table" in self.__dict__ and self.frames is None:
            length = self.arc_length_table.length
        else:
            length = nurbs.arc_length(self.cvs, self.knots, self.degree, self.weights)
        _freeze(length)
        return length

    @cached_property
    def framed_arc_length(self) -> nurbs.FramedArcLength | None:
        """Span-by-span arc length of an animated polynomial curve, for one fraction query
        per frame (computed once per data object); None for other curves."""
        if self.frames is None or self.weights is not None:
            return None
        framed = nurbs.FramedArcLength(self.cvs, self.knots, self.degree, self.span_planes)
        _freeze(framed.length)
        return framed

    def fraction_to_parameter(self, fraction) -> np.ndarray:
        """0..1 of arc length → parameter (…,); clamped, or wrapped on periodic curves.
        An animated polynomial curve with one query per frame (or one for all) is inverted
        span by span (:class:`autorig.math.nurbs.FramedArcLength`), anything else on the
        arc-length table."""
        steps = 0 if self.frames is None else 1
        f = np.asarray(fraction, dtype=np.float64)
        f = np.mod(f, 1.0) if self.periodic else np.clip(f, 0.0, 1.0)   # a closed loop wraps
        if f.shape in ((), (self.frames,)) and self.framed_arc_length is not None:
            return self.framed_arc_length.u_at_fraction(np.broadcast_to(f, (self.frames,)))
        return nurbs.u_at_fraction(self.arc_length_table, f, steps)

    def closest_point(self, points):
        """(u, position, distance) of the closest curve point to ``points`` (…, 3)."""
        return nurbs.closest_point_on_curve(self.cvs, self.knots, self.degree, points, self.weights,
                                            self.periodic)

    def transformed(self, matrix) -> "NurbsCurveData":
        """This curve with its cvs taken through ``matrix`` (4, 4) or (F, 4, 4)."""
        m = np.asarray(matrix, dtype=np.float64)
        if m.ndim == 2 and np.array_equal(m, np.eye(4)):
            return self
        return replace(self, cvs=_transform_points(m, self.cvs))


# --------------------------------------------------------------------------- surfaces

@dataclass(frozen=True, eq=False)
class NurbsSurfaceData:
    """A NURBS surface: ``cvs`` (…, n_u, n_v, 3) (Maya's ``cv[u][v]``), Maya-form
    ``knots_u``/``knots_v``, degrees, forms, optional ``weights`` (…, n_u, n_v).
    The normal is normalize(S_u × S_v)."""

    cvs: np.ndarray
    knots_u: np.ndarray
    knots_v: np.ndarray
    degree_u: int = 3
    degree_v: int = 3
    form_u: int = 0
    form_v: int = 0
    weights: np.ndarray | None = None

    def __post_init__(self):
        cvs = np.asarray(self.cvs, dtype=np.float64)
        object.__setattr__(self, "cvs", cvs)
        if cvs.ndim not in (3, 4) or cvs.shape[-1] != 3:
            raise GraphError(f"surface control points must have shape (n_u, n_v, 3) or (frames, n_u, n_v, 3), "
                             f"got {cvs.shape}")
        for axis, name in ((-3, "u"), (-2, "v")):
            k = np.asarray(getattr(self, f"knots_{name}"), dtype=np.float64)
            d = int(getattr(self, f"degree_{name}"))
            object.__setattr__(self, f"knots_{name}", k)
            object.__setattr__(self, f"degree_{name}", d)
            object.__setattr__(self, f"form_{name}", _form_index(getattr(self, f"form_{name}")))
            n = cvs.shape[axis]
            if d < 1 or n < d + 1:
                raise GraphError(f"surface direction {name}: degree {d} needs at least {d + 1} CVs, got {n}")
            if k.shape != (n + d - 1,):
                raise GraphError(f"surface direction {name}: {n} CVs of degree {d} need {n + d - 1} knots, "
                                 f"got {k.size}")
            if np.any(np.diff(k) < 0) or k[d - 1] >= k[n - 1]:
                raise GraphError(f"surface direction {name}: knots must be non-decreasing with a non-empty range")
        if self.weights is not None:
            w = np.asarray(self.weights, dtype=np.float64)
            if w.shape[-2:] != cvs.shape[-3:-1] or np.any(w <= 0):
                raise GraphError(f"surface weights must be positive with shape (…, {cvs.shape[-3]}, "
                                 f"{cvs.shape[-2]})")
            object.__setattr__(self, "weights", w)
        _store_read_only(self)

    @classmethod
    def uniform(cls, cvs, degree_u: int = 3, degree_v: int = 3, form_u=0, form_v=0,
                weights=None) -> "NurbsSurfaceData":
        """A surface with Maya's uniform knots in both directions."""
        cvs = np.asarray(cvs, dtype=np.float64)
        fu, fv = _form_index(form_u), _form_index(form_v)
        try:
            ku = nurbs.uniform_maya_knots(cvs.shape[-3], degree_u, "periodic" if fu == 2 else "open")
            kv = nurbs.uniform_maya_knots(cvs.shape[-2], degree_v, "periodic" if fv == 2 else "open")
        except ValueError as e:
            raise GraphError(f"surface: {e}") from None
        return cls(cvs, ku, kv, degree_u, degree_v, fu, fv, weights)

    @property
    def frames(self) -> int | None:
        return self.cvs.shape[0] if self.cvs.ndim == 4 else None

    def frame_slice(self, frames: slice) -> "NurbsSurfaceData":
        """The same surface over ``frames`` only (the graph's chunked evaluation); a constant one is itself."""
        return self if self.frames is None else _cvs_frame_slice(self, frames)

    @property
    def domain_u(self) -> tuple[float, float]:
        return nurbs.knot_domain(self.knots_u, self.degree_u)

    @property
    def domain_v(self) -> tuple[float, float]:
        return nurbs.knot_domain(self.knots_v, self.degree_v)

    def _args(self):
        return self.cvs, self.knots_u, self.knots_v, self.degree_u, self.degree_v

    def derivatives(self, u, v, order: int = 1) -> np.ndarray:
        """S^{(k,l)} for k, l <= order: (order + 1, order + 1, …, 3); [1, 0] = S_u, [0, 1] = S_v."""
        return nurbs.surface_derivatives(*self._args(), u, v, order, self.weights,
                                         self.form_u == 2, self.form_v == 2)

    def point(self, u, v) -> np.ndarray:
        return self.derivatives(u, v, 0)[0, 0]

    def normal(self, u, v, partials=None) -> np.ndarray:
        """Unit normal (…, 3), finite on collapsed edges; ``partials`` = (S_u, S_v) if known."""
        return nurbs.surface_normal(*self._args(), u, v, self.weights, self.form_u == 2, self.form_v == 2,
                                    partials)

    def percentage_to_parameters(self, pu, pv):
        (ulo, uhi), (vlo, vhi) = self.domain_u, self.domain_v
        return ulo + np.asarray(pu, float) * (uhi - ulo), vlo + np.asarray(pv, float) * (vhi - vlo)

    def closest_point(self, points, guess=None, partials: bool = False):
        """(u, v, position, distance) of the closest surface point to ``points`` (…, 3), and
        with ``partials`` also (S_u, S_v) (…, 3) there (for its normal, without re-evaluating).

        ``guess`` = (u0, v0) (…,) starts Newton there and falls back to the global search
        only where the result is in doubt (see ``nurbs.closest_point_on_surface``)."""
        return nurbs.closest_point_on_surface(*self._args(), points, self.weights,
                                              self.form_u == 2, self.form_v == 2, guess=guess,
                                              partials=partials)

    def closest_point_coherent(self, points, stride: int = 16, partials: bool = False):
        """:meth:`closest_point` for a batch of consecutive frames whose queries move smoothly
        (a joint riding the surface): every ``stride``-th frame and the last get the global
        search, and every frame starts Newton from those results interpolated in time. The result is the
        same as the global search's (never farther: doubtful frames fall back to it), only
        cheaper. Without a frame axis of at least ``2·stride`` frames, or when the solved frames'
        parameters jump about (median step over 5% of the domain: not a smooth motion), the
        global search for every frame (the solved ones keep theirs). ``partials`` as for
        :meth:`closest_point`. A constant polynomial open surface of degree >= 2 both ways takes
        the global search for every frame at once: its certificate works per box of query
        space (:mod:`autorig.math.nurbs_closest_patch`), which a coherent motion keeps few, and
        a warm start would save only its cheap start.
        """
        from autorig.math import nurbs_closest_patch

        q = np.asarray(points, dtype=np.float64)
        surface_frames = self.frames
        lead = np.broadcast_shapes(q.shape[:-1], () if surface_frames is None else (surface_frames,))
        if len(lead) != 1 or lead[0] < 2 * stride or nurbs_closest_patch.patch_solvable(
                self.cvs.shape, self.degree_u, self.degree_v, self.weights, self.form_u == 2, self.form_v == 2):
            return self.closest_point(q, partials=partials)

        def global_search(frames):      # the global search over some frames only
            sub = self if surface_frames is None else replace(
                self, cvs=self.cvs[frames], weights=None if self.weights is None or self.weights.ndim == 2
                else self.weights[frames])
            return sub.closest_point(q[frames] if q.ndim == 2 else q, partials=partials)

        solved = np.arange(0, lead[0], stride)
        tail = solved[-1] < lead[0] - 1          # the last frame solved too: the frames after the
        if tail:                                 # last stride then start between two answers
            solved = np.append(solved, lead[0] - 1)
        first = global_search(solved)
        u_s, v_s = np.broadcast_to(first[0], solved.shape), np.broadcast_to(first[1], solved.shape)
        (ulo, uhi), (vlo, vhi) = self.domain_u, self.domain_v
        jump = np.abs(np.diff(u_s)) / (uhi - ulo) + np.abs(np.diff(v_s)) / (vhi - vlo)
        if np.median(jump) > 0.05:      # not coherent (queries jump about): warm starts would not help,
            others = np.flatnonzero(~np.isin(np.arange(lead[0]), solved))   # so the global search for the rest
            out = []
            for part, rest in zip(first, global_search(others)):
                whole = np.empty(lead + part.shape[1:])
                whole[solved], whole[others] = part, rest
                out.append(whole)
            return tuple(out)
        # Catmull–Rom in time between the solved frames (error ~stride³): a smooth rider's guess
        # is then usually within Newton's tolerance already (one evaluation per frame)
        def warm(samples):
            regular = samples[:-1] if tail else samples
            guess = nurbs.interpolate_strided(regular, stride, lead[0])
            if tail:                             # after the last stride: linear to the last frame
                k = solved[-2]
                t = (np.arange(k, lead[0]) - k) / (lead[0] - 1 - k)
                guess[k:] = samples[-2] + t * (samples[-1] - samples[-2])
            return guess
        return self.closest_point(q, guess=(warm(u_s), warm(v_s)), partials=partials)

    def transformed(self, matrix) -> "NurbsSurfaceData":
        m = np.asarray(matrix, dtype=np.float64)
        if m.ndim == 2 and np.array_equal(m, np.eye(4)):
            return self
        lead = self.cvs.shape[:-3]
        flat = self.cvs.reshape(*lead, -1, 3)
        return replace(self, cvs=_transform_points(m, flat).reshape(*np.broadcast_shapes(
            lead, m.shape[:-2]), *self.cvs.shape[-3:]))


# --------------------------------------------------------------------------- meshes

@dataclass(frozen=True, eq=False)
class MeshData:
    """A triangle mesh: ``vertices`` (…, V, 3), ``faces`` (T, 3) int, optional
    ``uvs`` (V, 2) and ``normals`` (…, V, 3) (area-weighted vertex normals when absent)."""

    vertices: np.ndarray
    faces: np.ndarray
    uvs: np.ndarray | None = None
    normals: np.ndarray | None = None

    def __post_init__(self):
        v = np.asarray(self.vertices, dtype=np.float64)
        f = np.asarray(self.faces)
        object.__setattr__(self, "vertices", v)
        if v.ndim not in (2, 3) or v.shape[-1] != 3:
            raise GraphError(f"mesh vertices must have shape (V, 3) or (frames, V, 3), got {v.shape}")
        if f.ndim != 2 or f.shape[1] != 3 or f.shape[0] == 0 or not np.issubdtype(f.dtype, np.integer):
            raise GraphError(f"mesh faces must be a non-empty (T, 3) integer array (triangles), got {f.shape}")
        if f.min() < 0 or f.max() >= v.shape[-2]:
            raise GraphError(f"mesh faces index vertices 0..{v.shape[-2] - 1}; found {f.min()}..{f.max()}")
        object.__setattr__(self, "faces", f.astype(np.int64, copy=False))
        if self.uvs is not None:
            uv = np.asarray(self.uvs, dtype=np.float64)
            if uv.shape != (v.shape[-2], 2):
                raise GraphError(f"mesh uvs must have shape ({v.shape[-2]}, 2), got {uv.shape}")
            object.__setattr__(self, "uvs", uv)
        if self.normals is not None:
            n = np.asarray(self.normals, dtype=np.float64)
            if n.shape[-2:] != v.shape[-2:]:
                raise GraphError(f"mesh normals must have shape (…, {v.shape[-2]}, 3), got {n.shape}")
            object.__setattr__(self, "normals", n)
        _store_read_only(self)

    @property
    def frames(self) -> int | None:
        return self.vertices.shape[0] if self.vertices.ndim == 3 else None

    def frame_slice(self, frames: slice) -> "MeshData":
        """The same mesh over ``frames`` only (the graph's chunked evaluation); a constant mesh is itself."""
        if self.frames is None:
            return self
        normals = self.normals
        if normals is not None and normals.ndim == 3:
            normals = normals[frames]
        return self._same_topology(replace(self, vertices=self.vertices[frames], normals=normals))

    def _same_topology(self, other: "MeshData") -> "MeshData":
        """``other`` (a mesh with these faces) given the topology tables already built here."""
        for name in _TOPOLOGY_CACHES:
            if name in self.__dict__:
                other.__dict__[name] = self.__dict__[name]
        return other

    @cached_property
    def vertex_normals(self) -> np.ndarray:
        """Given normals, else area-weighted face normals summed per vertex (…, V, 3), unit or zero.
        Read-only: cached on the mesh and shared by every reader."""
        n = self._summed_face_normals() if self.normals is None else self.normals
        length = np.sqrt(np.einsum("...i,...i->...", n, n))[..., None]
        out = np.empty(n.shape)                                    # C order, whatever n's layout
        if (length > 1e-300).all():
            np.divide(n, length, out=out)
        else:
            np.divide(n, np.maximum(length, 1e-300), out=out)
            out *= length > 1e-300
        out.flags.writeable = False
        return out

    def _summed_face_normals(self) -> np.ndarray:
        """Σ over the faces around each vertex of ``(b − a) × (c − a)`` (length 2·area): (…, V, 3).

        One sparse product with :attr:`_vertex_face_sum` for every frame at once: the frames
        ride along as columns of a ``(V, F·3)`` vertex table."""
        v = self.vertices
        n_v, n_t = v.shape[-2], len(self.faces)
        rows = v if v.ndim == 2 else np.ascontiguousarray(np.moveaxis(v, 0, 1)).reshape(n_v, -1)
        a, b, c = (np.take(rows, self.faces[:, k], axis=0).reshape(n_t, -1, 3) for k in range(3))
        b -= a
        c -= a
        n = self._vertex_face_sum @ cross(b, c).reshape(n_t, -1)          # (V, F·3)
        return n if v.ndim == 2 else np.moveaxis(n.reshape(n_v, -1, 3), 0, 1)

    @cached_property
    def _vertex_face_sum(self):
        """The vertex–face incidence (V, T) as a scipy CSR matrix: row v has a 1 for each face
        around vertex v (a face listing v twice sums twice, as its zero normal does no harm)."""
        from scipy.sparse import csr_matrix

        n_t = len(self.faces)
        corner_of = (self.faces.T.ravel(), np.tile(np.arange(n_t), 3))
        return csr_matrix((np.ones(3 * n_t), corner_of), shape=(self.vertices.shape[-2], n_t))

    def transformed(self, matrix) -> "MeshData":
        m = np.asarray(matrix, dtype=np.float64)
        if m.ndim == 2 and np.array_equal(m, np.eye(4)):
            return self
        normals = None
        if self.normals is not None:
            lin = m[..., :3, :3]
            inv_t = np.swapaxes(np.linalg.inv(lin), -1, -2)
            normals = np.einsum("...ij,...nj->...ni", inv_t, self.normals)
        return self._same_topology(MeshData(_transform_points(m, self.vertices), self.faces, self.uvs, normals))

    @cached_property
    def _tree(self):
        """k-d tree of triangle centroids, each triangle's centroid-to-corner radius (T,) and
        the largest one (constant meshes)."""
        from scipy.spatial import cKDTree

        tri = self.vertices[self.faces]                                  # (T, 3, 3)
        centroids = tri.mean(axis=1)
        radii = np.linalg.norm(tri - centroids[:, None], axis=-1).max(axis=1)
        _freeze(radii)
        return cKDTree(centroids), float(radii.max()), radii

    @cached_property
    def _triangles(self) -> np.ndarray:
        """Per-triangle frames and in-plane shapes (19, T) (:func:`autorig.math.triangle_table`;
        constant meshes)."""
        table = triangle_table(*(self.vertices[self.faces[:, k]] for k in range(3)))
        _freeze(table)
        return table

    @cached_property
    def _grid(self) -> "_ClosestTriangleGrid":
        """Candidate triangles per grid cell, built as queries arrive (constant meshes)."""
        return _ClosestTriangleGrid(self)

    @cached_property
    def _face_corners(self) -> np.ndarray:
        """Per face, per corner k: position, normal and uv in rows ``8k … 8k + 7`` (24, T)
        (constant meshes; rows, so a query's face data comes in one gather)."""
        rows = _corner_rows(self.vertices[self.faces], self.vertex_normals[self.faces],
                            None if self.uvs is None else self.uvs[self.faces])
        _freeze(rows)
        return rows

    def closest_point(self, points):
        """Closest point on the mesh to ``points`` (…, 3).

        Returns a dict: ``position`` (…, 3), ``face`` (…,) triangle index, ``barycentric``
        (…, 3), ``normal`` (…, 3) (vertex normals interpolated, unit), ``uv`` (…, 2)
        (zeros without uvs), ``vertex`` (…,) the closest face's corner nearest the point.

        Exact: the face is a triangle at the smallest distance (the lowest index among
        equally close ones, up to rounding). Constant meshes look the point up in a grid
        whose cells list the only triangles that can be closest to any point in them
        (:class:`_ClosestTriangleGrid`); points outside the grid, far from the mesh, or in
        cells not worth building yet take an exact k-d tree search. Animated meshes are
        searched by brute force (O(frames × triangles)), in blocks that bound memory; their
        points broadcast against the frames from the right, as numpy's (and the curves' and
        surfaces') do: (3,) or (F, 3) for one point per frame, (K, F, 3) for K.
        """
        q = np.asarray(points, dtype=np.float64)
        if self.frames is None:
            lead = q.shape[:-1]
            flat = q.reshape(-1, 3)
            qc = [np.ascontiguousarray(flat[:, i]) for i in range(3)]
            face = self._closest_constant(flat, qc)
            bary = triangle_barycentric(self._triangles, face, qc)
            corners = np.take(self._face_corners, face, axis=1)         # (24, n)
        else:
            # Broadcast from the right, as numpy (and the curves and surfaces) do: the last
            # leading axis is the frame. Solved frames first, then moved back.
            lead = np.broadcast_shapes(q.shape[:-1], (self.frames,))
            by_frame = np.moveaxis(np.broadcast_to(q, (*lead, 3)), -2, 0)     # (F, …, 3)
            face, bary = self._closest_animated(by_frame)
            frame = np.repeat(np.arange(self.frames), int(np.prod(lead[:-1])))[:, None]   # points per frame
            ids = self.faces[face]
            corners = _corner_rows(self.vertices[frame, ids], self._normals_at(frame[:, 0], ids),
                                   None if self.uvs is None else self.uvs[ids])
            found = _surface_at(self.faces, face, bary, corners, by_frame.shape[:-1])
            if len(lead) == 1:
                return found
            return {key: np.moveaxis(a, 0, len(lead) - 1) for key, a in found.items()}
        return _surface_at(self.faces, face, bary, corners, lead)

    @cached_property
    def _vertex_faces(self):
        """The faces around each vertex (start (V,), count (V,), faces (3T,)), listed as
        :attr:`vertex_normals` sums them: in face order."""
        corners = self.faces.ravel()
        order = np.argsort(corners, kind="stable")
        count = np.bincount(corners, minlength=self.vertices.shape[-2])
        tables = np.cumsum(count) - count, count, order // 3
        _freeze(*tables)
        return tables

    def _normals_at(self, frame: np.ndarray, ids: np.ndarray) -> np.ndarray:
        """``vertex_normals[frame, ids]`` (n, k, 3) of an animated mesh for frames (n,) and
        vertex ids (n, k), summing only the faces around those vertices on those frames
        (the whole-mesh normals of every frame cost O(frames × faces))."""
        if "vertex_normals" in self.__dict__ or self.normals is not None:   # no scatter-add to save
            vn = self.vertex_normals
            return vn[ids] if vn.ndim == 2 else vn[frame[:, None], ids]
        start, count, faces = self._vertex_faces
        around, offset = _runs(start[ids.ravel()], count[ids.ravel()])
        at = np.repeat(np.repeat(frame, ids.shape[1]), count[ids.ravel()])
        rows = at * self.vertices.shape[1]                                # into the (F·V, 3) vertex list
        flat = self.vertices.reshape(-1, 3)
        a, b, c = (np.take(flat, rows + self.faces[faces[around], k], axis=0) for k in range(3))
        n = np.add.reduceat(np.cross(b - a, c - a), offset, axis=0).reshape(*ids.shape, 3)
        length = np.sqrt(np.einsum("...i,...i->...", n, n))[..., None]
        return np.where(length > 1e-300, n / np.maximum(length, 1e-300), 0.0)

    def _closest_constant(self, q: np.ndarray, qc) -> np.ndarray:
        """Closest face (n,) int64 to each point q (n, 3) of a constant mesh (``qc``: q's three
        components, contiguous). A point that is not finite has no closest face: it gets face 0
        (a NaN point then comes out NaN, as on a surface), not an error."""
        grid = self._grid
        slot = grid.lookup(q)
        handled = slot >= 0
        if handled.all():
            return grid.closest(qc, slot)
        face = np.zeros(len(q), dtype=np.int64)
        face[handled] = grid.closest([c[handled] for c in qc], slot[handled])
        search = ~handled & np.isfinite(q).all(axis=1)        # the grid hands non-finite points back
        face[search] = self._closest_kdtree(q[search])
        return face

    def _closest_kdtree(self, q: np.ndarray) -> np.ndarray:
        """Closest face (n,) by a k-d tree search: of the k nearest triangle centroids, the
        triangles that can be closest are measured (:meth:`_centroid_search`), giving the
        distance ``d``, and k doubles until the k-th centroid is farther than ``d`` plus the
        largest triangle radius, so no other triangle can be closer."""
        _, radius, _ = self._tree
        n_tri = len(self.faces)
        face = np.zeros(len(q), dtype=np.int64)
        todo = np.arange(len(q))
        k = min(16, n_tri)          # enough for most points up to about an edge from the surface
        while len(todo):
            if 4 * k >= n_tri:      # nearly everything is a candidate: test all triangles
                face[todo] = nearest_triangle(self._triangles, q[todo])[0]
                break
            dist, idx, d2 = self._centroid_search(q[todo], k)
            low = d2.min(axis=1)
            face[todo] = np.where(d2 == low[:, None], idx, n_tri).min(axis=1)   # lowest index among equals
            # Triangles beyond the k-th centroid are at least dist_k - radius away.
            done = dist[:, -1] - radius >= np.sqrt(low)
            todo = todo[~done]
            k = min(2 * k, n_tri)
        return face

    def _centroid_search(self, points: np.ndarray, k: int, margin: float = 0.0):
        """The k triangle centroids nearest to each of ``points`` (m, 3): their distances
        ``dist`` (m, k) (ascending), triangles ``idx`` (m, k), and the squared distances ``d2``
        (m, k) from the points to those triangles.

        A triangle whose centroid is s from p is at least s − r from it (r its centroid-to-corner
        radius): one whose bound exceeds the distance to the first triangle by more than
        ``margin`` is not measured (``inf`` in ``d2``), as it is farther than the nearest of
        them plus ``margin``."""
        tree, radius, radii = self._tree
        dist, idx = tree.query(points, k=k)
        dist, idx = dist.reshape(len(points), -1), idx.reshape(len(points), -1)
        pc = [np.ascontiguousarray(points[:, i]) for i in range(3)]
        first = triangle_distance2(self._triangles, idx[:, 0], pc)
        lower = dist - radii[idx]
        lower -= 1e-9 * (dist + radius) + margin                         # rounding of the bound
        measure = lower <= np.sqrt(first)[:, None]
        measure[:, 0] = False
        rows, cols = np.nonzero(measure)
        d2 = np.full(idx.shape, np.inf)
        d2[:, 0] = first
        d2[rows, cols] = triangle_distance2(self._triangles, idx[rows, cols], [c[rows] for c in pc])
        return dist, idx, d2

    def _closest_animated(self, q: np.ndarray):
        """q (F, …, 3) against per-frame vertices (F, V, 3): brute force over all triangles,
        in blocks of frames (each block's triangle table measures its points at once).
        Returns (face (n,), barycentric (3, n)) over the points flattened frame-major."""
        frames = q.shape[0]
        qf = q.reshape(frames, int(np.prod(q.shape[1:-1])), 3)          # (F, P, 3), F = 0 too
        n_pts, n_tri = qf.shape[1], len(self.faces)
        per_block = max(1, 65_536 // max(1, n_tri * n_pts))            # tables of ~10 MB at most
        face = np.empty((frames, n_pts), dtype=np.int64)
        bary = np.empty((3, frames, n_pts))
        for start in range(0, frames, per_block):                      # blocks of frames, not one frame each
            sl = slice(start, start + per_block)
            block = self.vertices[sl]
            table = triangle_table(*(np.take(block, self.faces[:, k], axis=1).reshape(-1, 3) for k in range(3)))
            f = table.shape[1] // n_tri
            # Pair (frame j, point p, triangle t) measures table entry j·T + t.
            tri = None if n_pts == 1 else (np.arange(f)[:, None, None] * n_tri
                                           + np.arange(n_tri)).repeat(n_pts, axis=1).ravel()
            pts = qf[sl].reshape(-1, 3)
            d2 = triangle_distance2(table, tri, [np.repeat(pts[:, i], n_tri) for i in range(3)])
            best = np.argmin(d2.reshape(f, n_pts, n_tri), axis=-1)     # (f, P)
            face[sl] = best
            entry = (np.arange(f)[:, None] * n_tri + best).ravel()
            b = triangle_barycentric(table, entry, np.ascontiguousarray(pts.T))
            bary[:, sl] = b.reshape(3, f, n_pts)
        return face.ravel(), bary.reshape(3, -1)


# ------------------------------------------------ closest point on a mesh: corner data and grid

# MeshData caches that depend on the faces and vertex count only (shared by frame slices).
_TOPOLOGY_CACHES = ("_vertex_face_sum", "_vertex_faces")


def _corner_rows(positions: np.ndarray, normals: np.ndarray, uvs: np.ndarray | None) -> np.ndarray:
    """(24, n) rows ``8k … 8k + 7`` = corner k's position, normal, uv (zeros without uvs) from
    ``positions``/``normals`` (n, 3, 3) and ``uvs`` (n, 3, 2)."""
    rows = np.zeros((3, 8, len(positions)))
    rows[:, 0:3] = np.moveaxis(positions, 0, -1)
    rows[:, 3:6] = np.moveaxis(normals, 0, -1)
    if uvs is not None:
        rows[:, 6:8] = np.moveaxis(uvs, 0, -1)
    return rows.reshape(24, -1)


def _surface_at(faces: np.ndarray, face: np.ndarray, bary: np.ndarray, corners: np.ndarray, lead: tuple) -> dict:
    """The closest-point dict of :meth:`MeshData.closest_point` from the closest ``face`` (n,),
    its ``bary`` (3, n) and its :func:`_corner_rows` ``corners`` (24, n), shaped ``lead``."""
    u, v, w = bary
    mix = corners[0:8] * u                                             # (8, n): position, normal, uv
    mix += corners[8:16] * v
    mix += corners[16:24] * w
    pos, normal, uv = mix[0:3], mix[3:6], mix[6:8]
    length = np.sqrt(normal[0] * normal[0] + normal[1] * normal[1] + normal[2] * normal[2])
    ok = length > 1e-300
    normal *= 1.0 / length if ok.all() else np.divide(1.0, length, out=np.zeros_like(length), where=ok)
    gap = []
    for k in range(3):
        d = corners[8 * k:8 * k + 3] - pos
        d *= d
        gap.append(d[0] + d[1] + d[2])
    nearest = np.where(gap[1] < gap[0], 1, 0)
    nearest[gap[2] < np.minimum(gap[0], gap[1])] = 2
    out = lambda a, *shape: a.T.reshape(*lead, *shape)                # (n, k) views of the rows  # noqa: E731
    return {"position": out(pos, 3), "face": face.reshape(lead), "barycentric": out(bary, 3),
            "normal": out(normal, 3), "uv": out(uv, 2), "vertex": faces[face, nearest].reshape(lead)}


class _ClosestTriangleGrid:
    """Candidate triangles per cell of a uniform grid around a constant mesh: for every point
    of a cell, its closest triangle is among the cell's candidates (exact, not a heuristic).

    A cell with center c and half-diagonal h lists the triangles t with
    ``reach(t) = dist(c, t) ≤ D + 2h``, D the distance from c to the mesh, nearest first:
    any point p of the cell has ``dist(p, mesh) ≤ D + h``, and a triangle farther from c
    than ``D + 2h`` is farther than that from p. The cell also keeps c*, the point of the
    mesh nearest to c (on its first candidate). A query p is at most ``U = |p − c*|`` from
    the mesh (``U ≤ D + |p − c|``), so only the candidates with ``reach ≤ U + |p − c|`` can
    be closest (the others are farther from p than c* is): about half of them near the
    surface, a prefix of the list. Of those, a triangle t can only be closest if its tangent
    plane bound ``reach(t) + u(t)·(p − c) ≤ U``: the distance to a triangle is a convex
    function of p whose gradient at c is the unit vector ``u(t)`` from t's nearest point to c
    (kept per candidate), so it never lies below that plane. Usually one or two candidates
    survive, and only those are measured (none when one survives). The same bounds over the
    whole cube drop, when the cell is built, the candidates no point of it can be closest to
    (:meth:`_may_win`).

    Cells are built for points that reuse them: the second time a cell is looked up, or
    when two points of one batch share it (a smooth path does; scattered one-off points
    take the k-d tree search instead, which costs less than building their cells). A cell
    whose candidates a k-d tree search cannot bound cheaply (far from the mesh) is marked
    so, and its queries take the k-d tree search too.
    """

    MAX_CELLS = 1 << 22           # dense int32 cell index: 16 MB at most
    MAX_NEIGHBOURS = 256          # centroids a cell's k-d tree search may look at before giving up
    UNSEEN, FAR, SEEN = -1, -2, -3

    def __init__(self, mesh: "MeshData"):
        self.mesh = mesh
        v = mesh.vertices
        tri = v[mesh.faces]
        edges = np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=-1).ravel()
        lo, hi = v.min(axis=0), v.max(axis=0)
        size = float(np.max(hi - lo))
        positive = edges[edges > 0]
        # Cells an eighth of a typical edge: a cell near the surface lists the few triangles
        # around it. The margin covers points near (not on) the mesh.
        cell = 0.125 * float(np.median(positive)) if len(positive) else max(size, 1.0) / 64
        margin = 0.25 * size + 2 * cell
        self.origin = lo - margin
        extent = hi - lo + 2 * margin
        dims = np.maximum(np.ceil(extent / cell), 1)
        if np.prod(dims) > self.MAX_CELLS:
            cell *= float(np.cbrt(np.prod(dims) / self.MAX_CELLS)) * 1.01
            dims = np.maximum(np.ceil(extent / cell), 1)
        self.cell = cell
        self.dims = dims.astype(np.int64)
        self.half_diagonal = 0.5 * np.sqrt(3.0) * cell
        # The largest coordinate in the grid: the scale of the rounding of the bounds.
        self.scale = float(np.max(np.abs([self.origin, self.origin + self.dims * cell])))
        self.slot = np.full(int(np.prod(self.dims)), self.UNSEEN, dtype=np.int32)
        self.start = np.zeros(0, dtype=np.int64)                     # per built cell (slot)
        self.count = np.zeros(0, dtype=np.int64)
        self.center = np.zeros((3, 0))                                # per built cell, components
        self.nearest = np.zeros((3, 0))                               # c*, per built cell, components
        self.faces = np.zeros(0, dtype=np.int64)                     # per candidate, nearest first
        self.reach = np.zeros(0)
        self.plane = np.zeros((4, 0))                                # per candidate: reach, u (see above)

    def lookup(self, q: np.ndarray) -> np.ndarray:
        """Cell slot (n,) of each point q (n, 3), building reused cells; -1 where the grid
        does not answer (outside it, far from the mesh, or a cell not reused yet)."""
        cell, inside = None, None
        for axis in range(3):
            f = q[:, axis] - self.origin[axis]
            f *= 1.0 / self.cell
            i = np.floor(f, out=f).astype(np.int64)
            # as unsigned, a negative index (or NaN's) is beyond every dimension
            ok = i.view(np.uint64) < self.dims[axis]
            inside = ok if inside is None else np.logical_and(inside, ok, out=inside)
            cell = i if cell is None else np.add(cell * self.dims[axis], i, out=i)
        if not inside.all():
            cell[~inside] = 0
        slot = self.slot[cell]
        if inside.all() and slot.min(initial=0) >= 0:   # every cell built already: the usual case
            return slot                                  # (initial=0: no points end here too)
        new = ((slot == self.UNSEEN) | (slot == self.SEEN)) & inside
        if new.any():
            cells, uses = np.unique(cell[new], return_counts=True)
            reused = (uses > 1) | (self.slot[cells] == self.SEEN)
            self.slot[cells[~reused]] = self.SEEN
            if reused.any():
                self._build(cells[reused])
            slot = self.slot[cell]
        slot[~inside | (slot < 0)] = -1
        return slot

    def closest(self, qc, slot: np.ndarray) -> np.ndarray:
        """Closest face (n,) to points ``qc`` (components (3, n)) among their cells' (``slot``
        (n,)) candidates: the smallest distance, the lowest face index among equals."""
        if not len(slot):
            return np.zeros(0, dtype=np.int64)
        # Points taken in the order of their cells: every gather from the (large) cell and
        # candidate lists below then walks memory forward (a radix sort of 16-bit keys is cheap).
        shift = max(len(self.start).bit_length() - 16, 0)
        order = np.argsort((slot >> shift).astype(np.uint16), kind="stable")
        face = np.empty(len(slot), dtype=np.int64)
        face[order] = self._closest_sorted([c[order] for c in qc], slot[order])
        return face

    def _closest_sorted(self, qc, slot: np.ndarray) -> np.ndarray:
        """:meth:`closest` of points ordered by cell."""
        mesh = self.mesh
        start, count = self.start[slot], self.count[slot]
        end = start + count
        # U = |p − c*| and the limit U + |p − c| of the candidates' reach (see the class docstring).
        gap = np.take(self.center, slot, axis=1)                       # becomes p − c
        nearest = np.take(self.nearest, slot, axis=1)
        gap2 = near2 = None
        for c, center, near in zip(qc, gap, nearest):
            np.subtract(c, center, out=center)
            near -= c
            gap2 = center * center if gap2 is None else np.add(gap2, center * center, out=gap2)
            near2 = near * near if near2 is None else np.add(near2, near * near, out=near2)
        bound = np.sqrt(near2, out=near2)                               # U
        bound += 1e-9 * (bound + self.half_diagonal) + 1e-12 * self.scale   # rounding of the bounds
        limit = np.sqrt(gap2, out=gap2)
        limit += bound
        # The candidates within the limit are a prefix of each cell's run (nearest first; the
        # first always qualifies): its last one, found by binary lifting in every run at once.
        last = start.copy()
        bits = (int(count.max()) - 1).bit_length()                     # steps 2^(b−1) … 1 reach offsets < 2^b
        step = 1 << (bits - 1) if bits else 0
        while step:
            probe = last + step
            within = probe < end
            within &= np.take(self.reach, probe, mode="clip") <= limit
            np.add(last, step, out=last, where=within)
            step >>= 1
        count = last - start + 1
        # Of those, the ones whose tangent plane bound is within U (the first always is: its
        # plane is the nearest point c*'s, and U = |p − c*| ≥ u·(p − c*)).
        pair, offset = _runs(start, count)
        plane = np.take(self.plane, pair, axis=1)
        lower = plane[0]                                               # reach + u·(p − c) ≤ dist(p, t)
        for k in range(3):
            lower += plane[k + 1] * np.repeat(gap[k], count)
        alive = lower <= np.repeat(bound, count)
        alive[offset] = True
        pair = pair[alive]
        count = np.add.reduceat(alive, offset)
        offset = np.cumsum(count) - count
        tri = self.faces[pair]
        more = np.flatnonzero(count > 1)                                # a lone survivor wins unmeasured
        if not len(more):
            return tri
        face = tri[offset]
        count = count[more]
        sub, suboff = _runs(offset[more], count)
        tri = tri[sub]
        d2 = triangle_distance2(mesh._triangles, tri, [np.repeat(c[more], count) for c in qc])
        low = np.minimum.reduceat(d2, suboff)
        tri[d2 > np.repeat(low, count)] = len(mesh.faces)              # the lowest index among the nearest
        face[more] = np.minimum.reduceat(tri, suboff)
        return face

    def _build(self, cells: np.ndarray) -> None:
        """Candidates of ``cells`` (n,) linear cell ids (a k-d tree search over centroids)."""
        mesh = self.mesh
        _, radius, _ = mesh._tree
        n_tri = len(mesh.faces)
        ijk = np.stack(np.unravel_index(cells, tuple(self.dims)), axis=-1)
        centers = self.origin + (ijk + 0.5) * self.cell
        slack = 1e-9 * (self.half_diagonal + radius)                  # rounding of the bounds below
        todo = np.arange(len(cells))
        k_max = min(n_tri, self.MAX_NEIGHBOURS)
        k = min(16, k_max)
        found_cells, found_faces, found_reach = [], [], []
        while len(todo):
            # Triangles farther than the first one plus 2h cannot be candidates: not measured (inf).
            dist, idx, d2 = mesh._centroid_search(centers[todo], k, 2 * self.half_diagonal + slack)
            d = np.sqrt(d2)
            bound = d.min(axis=1) + 2 * self.half_diagonal + slack      # D + 2h
            # Triangles past the k-th centroid are at least dist_k - radius from the center.
            complete = (k >= n_tri) | (dist[:, -1] - radius > bound + slack)
            rows, cols = np.nonzero((d <= bound[:, None]) & complete[:, None])
            found_cells.append(todo[rows])
            found_faces.append(idx[rows, cols])
            found_reach.append(d[rows, cols])
            todo = todo[~complete]
            if len(todo) and k >= k_max:                                   # far from the mesh
                self.slot[cells[todo]] = self.FAR
                break
            k = min(4 * k, k_max)
        rows, faces, reach = (np.concatenate(x) for x in (found_cells, found_faces, found_reach))
        order = np.lexsort((faces, reach, rows))                       # per cell, nearest first
        rows, faces, reach = rows[order], faces[order], reach[order]
        center = np.ascontiguousarray(centers[rows].T)                 # (3, candidates)
        nearest = self._nearest_points(center, faces)
        plane = self._tangent_planes(center, nearest, reach)
        keep = self._may_win(rows, reach, plane)
        rows, faces, reach, nearest, plane = rows[keep], faces[keep], reach[keep], nearest[:, keep], plane[:, keep]
        built, first, count = np.unique(rows, return_index=True, return_counts=True)
        self.slot[cells[built]] = np.arange(len(self.start), len(self.start) + len(built))
        self.start = np.concatenate([self.start, len(self.faces) + first])
        self.count = np.concatenate([self.count, count])
        self.center = np.concatenate([self.center, centers[built].T], axis=1)
        self.nearest = np.concatenate([self.nearest, nearest[:, first]], axis=1)
        self.faces = np.concatenate([self.faces, faces])
        self.reach = np.concatenate([self.reach, reach])
        self.plane = np.concatenate([self.plane, plane], axis=1)

    def _may_win(self, rows: np.ndarray, reach: np.ndarray, plane: np.ndarray) -> np.ndarray:
        """False (n,) for the candidates no point of their cell can be closest to (``rows`` (n,):
        their cells, each cell's run nearest first; ``plane`` (4, n): :meth:`_tangent_planes`).

        With the first candidate at distance D > h along u₁ (c* = c − D·u₁), every point
        p = c + g of the cell has ``dist(p, mesh) ≤ |g + D·u₁| ≤ D + u₁·g + h²/(2(D − h))``
        (expand the square), while ``dist(p, t) ≥ reach(t) + u(t)·g``. Over the cell's cube
        (half side s), ``(u(t) − u₁)·g ≥ −s·|u(t) − u₁|₁``: a candidate whose reach exceeds
        ``D + h²/(2(D − h)) + s·|u(t) − u₁|₁`` is farther than the mesh from every point."""
        _, first = np.unique(rows, return_index=True)
        at = np.repeat(first, np.diff(np.append(first, len(rows))))   # each candidate's cell's first
        d, h = reach[at], self.half_diagonal
        spread = np.abs(plane[1:] - plane[1:, at]).sum(axis=0) * (0.5 * self.cell)
        far = (d > h) & np.isfinite(plane[0, at]) & np.isfinite(plane[0])
        curve = h * h / (2.0 * np.where(far, d - h, 1.0))
        slack = 1e-8 * (d + h) + 1e-12 * self.scale                     # rounding of the bounds
        return ~(far & (reach - d - curve - slack > spread))

    def _nearest_points(self, points: np.ndarray, faces: np.ndarray) -> np.ndarray:
        """Components (3, n) of the closest points of triangles ``faces`` (n,) to ``points`` (3, n)."""
        mesh = self.mesh
        bary = triangle_barycentric(mesh._triangles, faces, points)
        corners = mesh.vertices[mesh.faces[faces]]                        # (n, 3, 3)
        return np.einsum("kn,nkd->dn", bary, corners)

    def _tangent_planes(self, center: np.ndarray, nearest: np.ndarray, reach: np.ndarray) -> np.ndarray:
        """(4, n) rows ``reach, u`` of the candidates' tangent plane bounds (see the class docstring):
        ``u = (c − nearest) / reach``. A center (nearly) on the triangle has no usable gradient
        (its direction would be rounding): the bound ``-inf`` keeps that candidate always."""
        plane = np.zeros((4, len(reach)))
        usable = reach > 1e-6 * self.scale                             # u's rounding then ≤ 1e-9
        plane[0] = np.where(usable, reach, -np.inf)
        plane[1:, usable] = (center[:, usable] - nearest[:, usable]) / reach[usable]
        return plane


def _runs(start: np.ndarray, count: np.ndarray):
    """Indices of the runs ``start[i] … start[i] + count[i] − 1`` laid end to end (Σ count,)
    and where each run begins in that list (n,); empty runs take no room."""
    offset = np.cumsum(count) - count
    index = np.arange(int(offset[-1] + count[-1]) if len(count) else 0)
    index += np.repeat(start - offset, count)
    return index, offset


def as_geometry(value, plug: str, kinds: tuple[type, ...] = (NurbsCurveData, NurbsSurfaceData, MeshData)):
    """Check a data input: returns it, or raises GraphError naming the plug."""
    if value is None:
        return None
    if not isinstance(value, kinds):
        names = " or ".join(k.__name__ for k in kinds)
        raise GraphError(f"{plug} expects {names}, got {type(value).__name__}")
    return value
