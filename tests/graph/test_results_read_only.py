"""get_attr and evaluate return read-only arrays: a result may be the graph's own value (a cached
output, a stored input), and writing into it would change what the graph computes next."""

import numpy as np
import pytest

from autorig.graph import Graph


def _transform(translate=(1.0, 2.0, 3.0)) -> Graph:
    g = Graph()
    g.create_node("transform", "t")
    g.set_attr("t.translate", np.array(translate))
    return g


def _try_to_write(array: np.ndarray) -> None:
    """Write into a result as a careless caller would; a read-only result refuses."""
    with pytest.raises(ValueError, match="read-only"):
        array[...] = 99.0


def test_a_cached_output_cannot_be_changed_through_get_attr():
    g = _transform()
    world = g.get_attr("t.worldMatrix")
    _try_to_write(world)
    want = np.eye(4)
    want[:3, 3] = (1.0, 2.0, 3.0)                       # a translation only: its matrix by hand
    np.testing.assert_array_equal(g.get_attr("t.worldMatrix"), want)
    np.testing.assert_array_equal(g.evaluate(["t.worldMatrix"])["t.worldMatrix"], want)


def test_a_stored_input_cannot_be_changed_through_get_attr():
    g = _transform()
    _try_to_write(g.get_attr("t.translate"))
    np.testing.assert_array_equal(g.get_attr("t.translate"), [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(g.get_attr("t.worldMatrix")[:3, 3], [1.0, 2.0, 3.0])


def test_single_pose_evaluate_results_cannot_change_the_graph():
    g = _transform()
    out = g.evaluate(["t.worldMatrix", "t.translate", "t.matrix"])
    for value in out.values():
        _try_to_write(value)
    np.testing.assert_array_equal(g.get_attr("t.translate"), [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(g.get_attr("t.matrix")[:3, 3], [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(g.get_attr("t.worldMatrix")[:3, 3], [1.0, 2.0, 3.0])


def test_framed_evaluate_results_are_the_callers_own():
    """Over frames the results are arrays made for the caller (writable, as
    test_evaluation_fastpaths asks), constant plugs too: writing into them changes neither the
    graph nor a second evaluation."""
    g = _transform()
    g.create_node("multDoubleLinear", "m")
    g.connect("t.translateX", "m.input1")
    g.set_attr("m.input2", 2.0)
    xs = np.linspace(0.0, 1.0, 7)
    plugs = ["m.output", "t.worldMatrix", "t.translate", "m.input2"]
    first = g.evaluate(plugs, inputs={"t.translateX": xs})
    for value in first.values():
        value[...] = 99.0
    again = g.evaluate(plugs, inputs={"t.translateX": xs})
    np.testing.assert_array_equal(again["m.output"], 2.0 * xs)
    np.testing.assert_array_equal(again["t.worldMatrix"][:, 0, 3], xs)
    np.testing.assert_array_equal(again["t.translate"][:, 1:], np.broadcast_to([2.0, 3.0], (7, 2)))
    np.testing.assert_array_equal(again["m.input2"], np.full(7, 2.0))
    assert g.get_attr("m.input2") == 2.0 and g.get_attr("t.translateX") == 1.0


def test_angles_and_animated_stored_values_are_read_only():
    g = Graph()
    g.create_node("transform", "t")
    g.set_attr("t.rotate", np.array([[90.0, 0.0, 0.0], [0.0, 45.0, 0.0]]))   # animated, degrees
    rotate = g.get_attr("t.rotate")
    _try_to_write(rotate)
    _try_to_write(g.get_attr("t.worldMatrix"))
    np.testing.assert_allclose(g.get_attr("t.rotate"), [[90.0, 0.0, 0.0], [0.0, 45.0, 0.0]])
    c, s = np.cos(np.pi / 4), np.sin(np.pi / 4)
    np.testing.assert_allclose(g.get_attr("t.worldMatrix")[1, :3, :3], [[c, 0, s], [0, 1, 0], [-s, 0, c]],
                               atol=1e-15)


def test_results_are_views_not_copies():
    """Read-only by a view's flag, not by copying: two reads share the graph's memory."""
    g = _transform()
    a, b = g.get_attr("t.worldMatrix"), g.get_attr("t.worldMatrix")
    assert np.shares_memory(a, b)
    assert np.shares_memory(g.get_attr("t.translate"), g.evaluate(["t.translate"])["t.translate"])


def test_scalars_stay_python_numbers():
    g = _transform()
    assert g.get_attr("t.translateY") == 2.0 and isinstance(g.get_attr("t.translateY"), float)
    assert isinstance(g.evaluate(["t.translateZ"])["t.translateZ"], float)


def test_a_computed_curve_cannot_be_changed_through_get_attr():
    """A node's geometry output (a curve in world space) is the cached object itself: its arrays
    come read-only, and what reads the curve afterwards still sees the computed points."""
    g = Graph()
    g.create_node("transform", "grp")
    g.set_attr("grp.translate", np.array([0.0, 5.0, 0.0]))
    g.create_node("nurbsCurve", "c")
    g.connect("grp.worldMatrix", "c.worldMatrix")
    for i, x in enumerate((0.0, 1.0, 2.0, 3.0)):
        g.set_attr(f"c.controlPoints[{i}]", (x, 0.0, 0.0))
    world = g.get_attr("c.worldSpace")
    _try_to_write(world.cvs)
    np.testing.assert_array_equal(g.get_attr("c.worldSpace").cvs[:, 1], 5.0)   # the group's offset
    g.create_node("pointOnCurveInfo", "p")
    g.connect("c.worldSpace", "p.inputCurve")
    g.set_attr("p.parameter", 0.0)
    np.testing.assert_allclose(g.get_attr("p.position"), [0.0, 5.0, 0.0], atol=1e-12)


def test_an_added_attribute_keeps_its_own_default():
    g = _transform()
    default = np.array([1.0, 2.0, 3.0])
    g.add_attr("t.offsetVec", "double3", default=default)
    default[:] = 7.0
    np.testing.assert_array_equal(g.get_attr("t.offsetVec"), [1.0, 2.0, 3.0])


def test_a_stored_animated_input_asked_for_alone_comes_read_only():
    """Nothing to compute per frame: evaluate gives the stored (F, 3) array as get_attr does, read-only."""
    g = _transform()
    frames = np.arange(12.0).reshape(4, 3)
    g.set_attr("t.translate", frames)
    out = g.evaluate(["t.translate"])["t.translate"]
    np.testing.assert_array_equal(out, frames)
    _try_to_write(out)
    np.testing.assert_array_equal(g.evaluate(["t.translate"])["t.translate"], frames)


def test_a_meshs_cached_vertex_normals_are_read_only():
    """Normals are computed once per mesh and every reader gets the same array: a writer would
    bend them for all. Here a unit square in z = 0 of two triangles: every normal is +z."""
    from autorig.graph.data import MeshData

    square = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0]])
    for vertices in (square, np.stack([square, square + 1.0])):           # constant, then 2 frames
        mesh = MeshData(vertices, np.array([[0, 1, 2], [0, 2, 3]]))
        _try_to_write(mesh.vertex_normals)
        np.testing.assert_array_equal(mesh.vertex_normals, np.broadcast_to([0.0, 0.0, 1.0], vertices.shape))
