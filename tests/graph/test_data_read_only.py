"""Curve, surface and mesh data hand out read-only arrays.

What is cached on a data object (arc-length tables, span polynomials, search tables) is computed
once and shared by every reader of that object, and so are the arrays it was made of (every
cached member is derived from them): a reader that wrote into any of them would change what every
later reader gets, silently. Writing must raise instead, and leave the values as they were.
"""

from __future__ import annotations

import numpy as np
import pytest

from autorig.graph.data import MeshData, NurbsCurveData, NurbsSurfaceData

# A degree-1 curve along x then y: its length is 3 + 4 = 7 (by hand), and half its length
# (3.5) lies 0.5 up the second leg, at (3, 0.5, 0).
POLYLINE = np.array([[0.0, 0.0, 0.0], [3.0, 0.0, 0.0], [3.0, 4.0, 0.0]])
SCALES = np.array([1.0, 2.0, 0.5])                                       # per frame: lengths 7, 14, 3.5


def _try_to_write(array) -> None:
    """Write into an array as a careless reader would; a read-only one refuses."""
    assert isinstance(array, np.ndarray)
    with pytest.raises(ValueError, match="read-only"):
        array[...] = 99.0


def _constant_polyline(table: bool) -> NurbsCurveData:
    curve = NurbsCurveData.uniform(POLYLINE, degree=1)
    if table:
        curve.arc_length_table                                            # arc_length then reads it
    return curve


def _animated_polyline() -> NurbsCurveData:
    return NurbsCurveData.uniform(POLYLINE[None] * SCALES[:, None, None], degree=1)


def _cached_curve_arrays(curve: NurbsCurveData) -> dict[str, np.ndarray]:
    """Every array cached on ``curve`` by its lazy members (computed here)."""
    table = curve.arc_length_table
    out = {"arc_length": curve.arc_length, "table.u": table.u, "table.s": table.s, "table.speed": table.speed,
           "table.end_speed": table.end_speed}
    if table.s.ndim == 1:                                                 # one curve: inversions bucket its lengths
        out["table.length_buckets"] = table.length_buckets[0]
    if table.derivative_planes is not None:
        out["table.derivative_planes"] = table.derivative_planes
    for k, a in enumerate(table.square_planes or ()):
        out[f"table.square_planes[{k}]"] = a
    if curve.span_planes is not None:
        out["span_planes"] = curve.span_planes
    if curve.framed_arc_length is not None:
        out["framed_arc_length.length"] = curve.framed_arc_length.length
    return out


@pytest.mark.parametrize("make, length", [
    (lambda: _constant_polyline(False), 7.0),
    (lambda: _constant_polyline(True), 7.0),
    (_animated_polyline, 7.0 * SCALES),
])
def test_a_curves_arc_length_cannot_be_changed_by_a_reader(make, length):
    curve = make()
    _try_to_write(curve.arc_length)
    np.testing.assert_allclose(curve.arc_length, length, rtol=1e-12)
    # the inversion reads the same caches: half the length is still half way along
    expect = np.array([3.0, 0.5, 0.0]) * (SCALES[:, None] if curve.frames else 1.0)
    np.testing.assert_allclose(curve.point(curve.fraction_to_parameter(0.5)), expect, atol=1e-9)


FRAMED = {"span_planes", "framed_arc_length.length"}
POLYNOMIAL_TABLE = {"table.derivative_planes", "table.square_planes[0]", "table.square_planes[1]"}


@pytest.mark.parametrize("make, members", [
    (lambda: _constant_polyline(False), {"table.length_buckets"}),
    (_animated_polyline, FRAMED),
    # 64 frames and more: the table is built from per-span polynomials, and keeps them
    (lambda: NurbsCurveData.uniform(np.random.default_rng(0).normal(size=(64, 7, 3)), 3), FRAMED | POLYNOMIAL_TABLE),
    (lambda: NurbsCurveData.uniform(np.random.default_rng(1).normal(size=(4, 7, 3)), 3,
                                    weights=np.linspace(0.5, 2.0, 7)), set()),
])
def test_every_cached_curve_array_is_read_only_and_unchanged(make, members):
    curve = make()
    cached = _cached_curve_arrays(curve)
    assert members <= set(cached)
    fresh = _cached_curve_arrays(make())                                  # the same members computed anew
    for name, array in cached.items():
        _try_to_write(array)
        np.testing.assert_array_equal(array, fresh[name], err_msg=name)
    for name, array in _cached_curve_arrays(curve).items():
        assert array is cached[name], name                                # still the cached ones


def _sphere() -> MeshData:
    import trimesh
    m = trimesh.creation.icosphere(subdivisions=1)
    return MeshData(np.asarray(m.vertices), np.asarray(m.faces), uvs=np.asarray(m.vertices)[:, :2])


def _cached_mesh_arrays(mesh: MeshData) -> dict[str, np.ndarray]:
    """Every array cached on a constant ``mesh`` by its lazy members (computed here)."""
    mesh.closest_point(np.zeros((1, 3)))                                  # builds the search tables
    start, count, faces = mesh._vertex_faces
    return {"vertex_normals": mesh.vertex_normals, "_triangles": mesh._triangles,
            "_face_corners": mesh._face_corners, "_tree.radii": mesh._tree[2],
            "_vertex_faces.start": start, "_vertex_faces.count": count, "_vertex_faces.faces": faces}


def test_every_cached_mesh_array_is_read_only_and_unchanged():
    mesh = _sphere()
    cached = _cached_mesh_arrays(mesh)
    fresh = _cached_mesh_arrays(_sphere())
    for name, array in cached.items():
        _try_to_write(array)
        np.testing.assert_array_equal(array, fresh[name], err_msg=name)
    # a frame slice of an animated mesh shares the topology tables: read-only there too
    animated = MeshData(np.stack([mesh.vertices, 2.0 * mesh.vertices]), mesh.faces)
    start, _, _ = animated._vertex_faces
    part = animated.frame_slice(slice(1, 2))
    assert part._vertex_faces[0] is start
    _try_to_write(start)
    # the closest point still reads the tables intact: a point straight above a vertex
    top = int(np.argmax(mesh.vertices[:, 2]))
    r = mesh.closest_point(mesh.vertices[top] * 1.5)
    np.testing.assert_allclose(r["position"], mesh.vertices[top], atol=1e-12)


@pytest.mark.parametrize("make, names", [
    (lambda a: NurbsCurveData.uniform(a["cvs"][:, 0], 3, weights=a["w"][:, 0]), {"cvs", "knots", "weights"}),
    (lambda a: NurbsSurfaceData.uniform(a["cvs"], 3, 1, weights=a["w"]), {"cvs", "knots_u", "knots_v", "weights"}),
    (lambda a: MeshData(a["cvs"].reshape(-1, 3), a["faces"], uvs=a["cvs"].reshape(-1, 3)[:, :2],
                        normals=a["cvs"].reshape(-1, 3)), {"vertices", "faces", "uvs", "normals"}),
])
def test_stored_arrays_are_read_only_views_and_the_callers_arrays_stay_writable(make, names):
    arrays = {"cvs": np.random.default_rng(2).normal(size=(5, 2, 3)), "w": np.linspace(1.0, 2.0, 10).reshape(5, 2),
              "faces": np.array([[0, 1, 2], [2, 3, 4]])}
    before = {k: v.copy() for k, v in arrays.items()}
    data = make(arrays)
    for name in names:
        _try_to_write(getattr(data, name))
    for k, v in arrays.items():                                          # the caller's memory is its own
        assert v.flags.writeable, k
        np.testing.assert_array_equal(v, before[k])
