"""set_attr keeps its own copy of an array the caller passes: changing that array (or the array a
passed view belongs to) afterwards does not change the graph."""

import numpy as np
import pytest

from autorig.graph import Graph


def test_changing_the_callers_array_afterwards_does_not_change_the_graph():
    g = Graph()
    g.create_node("blendColors", "b")
    color = np.stack([np.linspace(0.0, 1.0, 5)] * 3, axis=1)   # animated color1 (5, 3), not clamped
    g.set_attr("b.color1", color)
    g.set_attr("b.color2", np.array([0.0, 0.0, 0.0]))
    g.set_attr("b.blender", 1.0)
    color[:] = 7.0                                      # after the set: must not reach the graph
    want = np.linspace(0.0, 1.0, 5)                     # color1R · 1 + color2R · 0
    np.testing.assert_array_equal(g.get_attr("b.outputR"), want)
    np.testing.assert_array_equal(g.evaluate(["b.outputR"])["b.outputR"], want)


def test_a_view_of_the_callers_array_is_copied_too():
    g = Graph()
    g.create_node("transform", "t")
    rows = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]])
    g.set_attr("t.translate", rows[1])                  # a view into the caller's array
    rows[1] = -1.0
    np.testing.assert_array_equal(g.get_attr("t.translate"), [4.0, 5.0, 6.0])
    np.testing.assert_array_equal(g.get_attr("t.worldMatrix")[:3, 3], [4.0, 5.0, 6.0])


def test_values_the_graph_converts_are_stored_as_converted():
    """Angles (degrees in, radians stored), clamped and integer values are new arrays already; the
    caller's array is left as it was."""
    g = Graph()
    g.create_node("transform", "t")
    g.create_node("blendColors", "b")
    angles = np.array([[90.0, 0.0, 0.0], [0.0, 180.0, 0.0]])
    g.set_attr("t.rotate", angles)
    angles[:] = 0.0
    np.testing.assert_allclose(g.get_attr("t.rotate"), [[90.0, 0.0, 0.0], [0.0, 180.0, 0.0]])
    blender = np.array([-1.0, 0.5, 3.0])                 # clamped to 0..1
    g.set_attr("b.blender", blender)
    np.testing.assert_array_equal(blender, [-1.0, 0.5, 3.0])
    blender[:] = 0.25
    np.testing.assert_array_equal(g.get_attr("b.blender"), [0.0, 0.5, 1.0])


def test_the_copy_is_compact_and_results_do_not_depend_on_the_callers_layout():
    """The stored copy is C-contiguous and only as large as its data (a column of a large table does
    not keep the table alive), so a value gives the same results however the caller laid it out."""
    from autorig.graph.core import _own_copy

    rng = np.random.default_rng(3)
    m = rng.normal(size=(4, 4))
    for view in (m[:3, 3], m[::-1, 1:], m.T, np.broadcast_to(m[0], (5, 4))):
        copy = _own_copy(view)
        assert copy.flags.c_contiguous and copy.flags.owndata and copy.nbytes == view.size * view.itemsize
        assert not np.shares_memory(copy, m)
        np.testing.assert_array_equal(copy, view)
    table = rng.normal(size=(1000, 40))
    assert _own_copy(table[:, 5:8]).nbytes == 1000 * 3 * 8

    def world(translate):
        g = Graph()
        g.create_node("transform", "t")
        g.set_attr("t.translate", translate)
        g.set_attr("t.rotate", (10.0, 20.0, 30.0))
        return g.get_attr("t.worldMatrix")

    np.testing.assert_array_equal(world(m[:3, 3]), world(np.ascontiguousarray(m[:3, 3])))


# ---------------------------------------------------------------- geometry data and array-likes
from autorig.graph.data import MeshData, NurbsCurveData, NurbsSurfaceData  # noqa: E402


def _curve_graph(curve) -> Graph:
    g = Graph()
    g.create_node("pointOnCurveInfo", "p")
    g.set_attr("p.inputCurve", curve)
    g.set_attr("p.parameter", 0.5)
    return g


def test_a_curve_built_on_the_callers_array_does_not_share_it():
    """A curve keeps views of the caller's cvs and knots arrays; the graph's value must not."""
    cvs = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [2.0, 4.0, 0.0]])
    knots = np.array([0.0, 1.0, 2.0])                   # Maya's knots of a degree-1 curve with 3 CVs
    curve = NurbsCurveData(cvs, knots, 1)               # a polyline: u = 0.5 is halfway along the first leg
    g = _curve_graph(curve)
    cvs[:] = 9.0
    np.testing.assert_array_equal(g.get_attr("p.position"), [1.0, 0.0, 0.0])
    knots[:] = 0.0                                      # the caller's memory, changed afterwards
    np.testing.assert_array_equal(g.get_attr("p.position"), [1.0, 0.0, 0.0])
    np.testing.assert_array_equal(g.evaluate(["p.position"])["p.position"], [1.0, 0.0, 0.0])


def test_an_animated_curve_is_copied_once_compact_and_read_only():
    rng = np.random.default_rng(5)
    table = rng.normal(size=(6, 4, 5))                  # frames x cvs x (3 used columns + 2 more)
    cvs = table[..., 1:4]                               # a strided view of a larger table
    weights = rng.uniform(0.5, 2.0, size=(6, 4))
    curve = NurbsCurveData.uniform(cvs, degree=2, weights=weights)
    want = curve.point(0.7)                             # (6, 3), before anything changes
    g = _curve_graph(curve)
    g.set_attr("p.parameter", 0.7)
    stored = g.get_attr("p.inputCurve")
    for name in ("cvs", "knots", "weights"):
        a, theirs = getattr(stored, name), getattr(curve, name)
        assert not np.shares_memory(a, theirs) and not np.shares_memory(a, table)
        assert a.flags.c_contiguous and a.flags.owndata and not a.flags.writeable
        np.testing.assert_array_equal(a, theirs)
    table[:] = 0.0
    weights[:] = 1.0
    np.testing.assert_array_equal(g.get_attr("p.position"), want)
    with pytest.raises(ValueError, match="read-only"):
        stored.cvs[0] = 1.0                             # what get_attr returns cannot change the graph


def test_a_surface_and_a_mesh_do_not_share_the_callers_arrays():
    # a bilinear patch over the unit square, z = 0 except one raised corner: S(0.5, 0.5) = (0.5, 0.5, 0.25)
    cvs = np.array([[[0.0, 0.0, 0.0], [0.0, 1.0, 0.0]], [[1.0, 0.0, 0.0], [1.0, 1.0, 1.0]]])
    g = Graph()
    g.create_node("pointOnSurfaceInfo", "s")
    g.set_attr("s.inputSurface", NurbsSurfaceData.uniform(cvs, 1, 1))
    g.set_attr("s.parameterU", 0.5)
    g.set_attr("s.parameterV", 0.5)
    cvs[:] = 5.0
    np.testing.assert_allclose(g.get_attr("s.position"), [0.5, 0.5, 0.25], atol=1e-15)

    vertices = np.array([[0.0, 0.0, 0.0], [4.0, 0.0, 0.0], [0.0, 4.0, 0.0]])
    faces = np.array([[0, 1, 2]])
    g.create_node("closestPointOnMesh", "c")
    g.set_attr("c.inMesh", MeshData(vertices, faces))
    g.set_attr("c.inPosition", (1.0, 1.0, 3.0))         # straight above a point inside the triangle
    vertices[:] = -7.0
    faces[:] = 0
    np.testing.assert_array_equal(g.get_attr("c.position"), [1.0, 1.0, 0.0])
    assert g.get_attr("c.closestFaceIndex") == 0


class _ArrayLike:
    """An object whose ``__array__`` hands out its own array (np.asarray then shares it)."""

    def __init__(self, values):
        self.values = np.asarray(values, dtype=np.float64)

    def __array__(self, dtype=None, copy=None):
        return self.values if dtype is None else self.values.astype(dtype, copy=False)


def test_an_array_like_is_copied_too():
    g = Graph()
    g.create_node("transform", "t")
    like = _ArrayLike([1.0, 2.0, 3.0])
    g.set_attr("t.translate", like)
    like.values[:] = 0.0
    np.testing.assert_array_equal(g.get_attr("t.translate"), [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(g.get_attr("t.worldMatrix")[:3, 3], [1.0, 2.0, 3.0])
