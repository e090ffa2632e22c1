"""set_attr keeps its own copy of an array the caller passes: changing that array (or the array a
passed view belongs to) afterwards does not change the graph."""

import numpy as np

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
