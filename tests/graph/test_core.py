"""The graph core: plugs, connections, lazy pulls, batched and chunked evaluation, errors."""

import json

import numpy as np
import pytest

from autorig.errors import GraphError
from autorig.graph import Graph


def test_issue_example_blend_colors():
    g = Graph()
    g.create_node("blendColors", "b1")
    g.set_attr("b1.color1R", 1.0)
    g.set_attr("b1.color2R", 3.0)
    g.set_attr("b1.blender", 0.5)
    assert g.get_attr("b1.outputR") == pytest.approx(2.0)
    g.set_attr("b1.blender", np.linspace(0, 1, 1000))
    out = g.get_attr("b1.outputR")
    assert out.shape == (1000,)
    np.testing.assert_allclose(out, 3.0 - 2.0 * np.linspace(0, 1, 1000))
    g.create_node("reverse", "r1")
    g.connect("r1.outputX", "b1.blender")
    g.set_attr("r1.inputX", 0.25)
    assert g.get_attr("b1.outputR") == pytest.approx(0.75 * 1.0 + 0.25 * 3.0)


def test_blend_colors_defaults():
    g = Graph()
    g.create_node("blendColors", "b")
    np.testing.assert_allclose(g.get_attr("b.output"), [0.5, 0.0, 0.5])


def _network():
    """A small DG: transform → decomposeMatrix → multiplyDivide → blendColors, with a reverse."""
    g = Graph()
    g.create_node("transform", "ctl")
    g.create_node("decomposeMatrix", "dm")
    g.create_node("multiplyDivide", "md")
    g.create_node("reverse", "rev")
    g.create_node("blendColors", "bc")
    g.connect("ctl.worldMatrix", "dm.inputMatrix")
    g.connect("dm.outputTranslate", "md.input1")
    g.set_attr("md.input2", (2.0, -1.0, 0.5))
    g.connect("md.outputX", "rev.inputX")
    g.connect("rev.outputX", "bc.blender")
    g.connect("md.output", "bc.color1")
    g.set_attr("ctl.rotate", (10.0, 20.0, 30.0))
    return g


def test_batched_equals_single_pose_and_chunking():
    rng = np.random.default_rng(1)
    xs = rng.uniform(-0.4, 0.4, 257)
    ys = rng.uniform(-1, 1, 257)
    plugs = ["bc.output", "dm.outputRotate", "ctl.worldMatrix"]
    g = _network()
    batched = g.evaluate(plugs, inputs={"ctl.translateX": xs, "ctl.translateY": ys}, chunk_size=50)
    whole = g.evaluate(plugs, inputs={"ctl.translateX": xs, "ctl.translateY": ys}, chunk_size=10_000)
    for p in plugs:
        assert batched[p].shape[0] == 257
        np.testing.assert_allclose(batched[p], whole[p], rtol=0, atol=0)
    for f in (0, 13, 256):
        single = _network()
        single.set_attr("ctl.translateX", xs[f])
        single.set_attr("ctl.translateY", ys[f])
        for p in plugs:
            np.testing.assert_allclose(batched[p][f], single.get_attr(p), atol=1e-12)
    # the hand value: blender = 1 - 2x, color1 = (2x, -y, 0.5 z)
    f = 7
    b = 1 - 2 * xs[f]
    np.testing.assert_allclose(batched["bc.output"][f][:2],
                               [2 * xs[f] * b + 0.0 * (1 - b), -ys[f] * b], atol=1e-12)


def test_constant_outputs_are_broadcast_and_static_work_is_done_once():
    g = _network()
    g.create_node("multDoubleLinear", "static")
    g.set_attr("static.input1", 3.0)
    g.set_attr("static.input2", 4.0)
    before = g.compute_counts()["static"]
    out = g.evaluate(["static.output", "bc.outputR"], inputs={"ctl.translateX": np.zeros(100)}, chunk_size=10)
    np.testing.assert_allclose(out["static.output"], np.full(100, 12.0))
    assert g.compute_counts()["static"] - before == 1
    # md depends on the animated input: computed once per chunk (10 chunks)
    assert g.compute_counts()["md"] >= 10


def test_dirty_propagation_recomputes_only_what_changed():
    g = Graph()
    for name in ("a", "b", "c"):
        g.create_node("addDoubleLinear", name)
    g.create_node("multDoubleLinear", "side")
    g.connect("a.output", "b.input1")
    g.connect("b.output", "c.input1")
    g.connect("a.output", "side.input1")
    g.set_attr("a.input1", 1.0)
    assert g.get_attr("c.output") == 1.0
    assert g.get_attr("side.output") == 1.0
    counts = g.compute_counts()
    g.set_attr("c.input2", 5.0)  # only c is downstream
    assert g.get_attr("c.output") == 6.0
    after = g.compute_counts()
    assert {k: after[k] - counts[k] for k in after} == {"a": 0, "b": 0, "c": 1, "side": 0}
    g.set_attr("a.input2", 1.0)  # everything downstream of a, but side is not pulled
    assert g.get_attr("c.output") == 7.0
    final = g.compute_counts()
    assert {k: final[k] - after[k] for k in final} == {"a": 1, "b": 1, "c": 1, "side": 0}
    assert g.get_attr("c.output") == 7.0
    assert g.compute_counts() == final  # nothing dirty: nothing recomputed


def test_cycle_names_every_plug_in_order():
    g = Graph()
    g.create_node("transform", "obj")
    g.create_node("decomposeMatrix", "dm")
    g.connect("obj.worldMatrix", "dm.inputMatrix")
    with pytest.raises(GraphError) as info:
        g.connect("dm.outputTranslate", "obj.translate")
    msg = str(info.value)
    assert "cycle" in msg
    loop = msg.split(": ", 1)[1].split(" (")[0].split(" -> ")
    assert loop[0] == loop[-1]  # the message closes the loop
    expected = ["obj.worldMatrix", "dm.inputMatrix", "dm.outputTranslate", "obj.translate"]
    start = loop.index("obj.worldMatrix")
    assert (loop[start:-1] + loop[:start]) == expected  # every plug, in data-flow order
    assert g.source("obj.translate") is None  # the bad connection was not kept


def test_parent_inverse_matrix_is_not_a_false_cycle():
    g = Graph()
    g.create_node("transform", "parent")
    g.create_node("transform", "child")
    g.create_node("transform", "target")
    g.parent("child", "parent")
    g.create_node("multMatrix", "mm")
    g.create_node("decomposeMatrix", "dm")
    g.connect("target.worldMatrix", "mm.matrixIn[0]")
    g.connect("child.parentInverseMatrix", "mm.matrixIn[1]")
    g.connect("mm.matrixSum", "dm.inputMatrix")
    g.connect("dm.outputTranslate", "child.translate")  # like a point constraint
    g.set_attr("parent.translate", (1.0, 2.0, 3.0))
    g.set_attr("parent.scale", (2.0, 2.0, 2.0))
    g.set_attr("target.translate", (5.0, 0.0, -1.0))
    np.testing.assert_allclose(g.get_attr("child.worldMatrix")[:3, 3], [5.0, 0.0, -1.0], atol=1e-12)


def test_unknown_plugs_and_types_suggest_names():
    g = Graph()
    g.create_node("multiplyDivide", "md")
    g.create_node("transform", "t")
    with pytest.raises(GraphError, match=r"input2X"):
        g.set_attr("md.inptu2X", 1.0)
    with pytest.raises(GraphError, match=r"did you mean 'md'"):
        g.get_attr("mdd.outputX")
    with pytest.raises(GraphError, match=r"multiplyDivide"):
        g.create_node("multiplyDivid", "x")
    with pytest.raises(GraphError, match=r"types differ"):
        g.connect("t.worldMatrix", "md.input1X")
    with pytest.raises(GraphError, match=r"output"):
        g.set_attr("md.outputX", 1.0)
    g.connect("t.translateX", "md.input1X")
    with pytest.raises(GraphError, match=r"connected"):
        g.set_attr("md.input1X", 2.0)
    with pytest.raises(GraphError, match=r"already connected"):
        g.connect("t.translateY", "md.input1X")


def test_angles_are_degrees_at_the_edge_and_connections_convert_units():
    g = Graph()
    g.create_node("transform", "t")
    g.create_node("multiplyDivide", "md")
    g.set_attr("t.rotateZ", 90.0)
    assert g.get_attr("t.rotateZ") == pytest.approx(90.0)
    np.testing.assert_allclose(g.get_attr("t.worldMatrix")[:3, 0], [0, 1, 0], atol=1e-12)
    g.connect("t.rotateZ", "md.input1X")  # angle -> double: Maya's unitConversion gives degrees
    assert g.get_attr("md.outputX") == pytest.approx(90.0)
    g.create_node("transform", "u")
    g.set_attr("md.input2X", 0.5)
    g.connect("md.outputX", "u.rotateX")  # double -> angle: read as degrees
    assert g.get_attr("u.rotateX") == pytest.approx(45.0)


def test_add_attr_limits_and_enum_names():
    g = Graph()
    g.create_node("transform", "foot_ctl")
    g.add_attr("foot_ctl.softness", "double", default=0.0, min=0.0, max=10.0)
    assert g.get_attr("foot_ctl.softness") == 0.0
    g.set_attr("foot_ctl.softness", 12.0)
    assert g.get_attr("foot_ctl.softness") == 10.0  # hard limits clamp, as Maya's sliders do
    g.create_node("multiplyDivide", "md")
    g.set_attr("md.operation", "power")
    g.set_attr("md.input1X", 4.0)
    g.set_attr("md.input2X", -0.5)
    assert g.get_attr("md.outputX") == pytest.approx(0.5)  # the thesis's volume exponent
    with pytest.raises(GraphError, match="enum"):
        g.set_attr("md.operation", "powr")


def test_frame_count_mismatch_is_an_error():
    g = Graph()
    g.create_node("addDoubleLinear", "a")
    with pytest.raises(GraphError, match="frames"):
        g.evaluate(["a.output"], inputs={"a.input1": np.zeros(10), "a.input2": np.zeros(11)})


def test_json_round_trip_is_stable():
    g = _network()
    g.add_attr("ctl.softness", "double", default=1.0, min=0.0, max=10.0)
    g.set_attr("ctl.softness", 3.0)
    text = g.to_json()
    again = Graph.from_json(text)
    assert again.to_json() == text
    np.testing.assert_allclose(again.get_attr("bc.output"), g.get_attr("bc.output"))
    doc = json.loads(text)
    assert doc["autorig_graph"] == 1
    assert ["md.outputX", "rev.inputX"] in doc["connections"]
    assert "digraph" in g.to_dot()


def test_multi_and_compound_plugs():
    g = Graph()
    g.create_node("plusMinusAverage", "pma")
    g.set_attr("pma.input1D[0]", 1.0)
    g.set_attr("pma.input1D[4]", 5.0)
    assert g.get_attr("pma.output1D") == 6.0
    g.set_attr("pma.operation", "average")
    assert g.get_attr("pma.output1D") == 3.0  # two existing elements, sparse indices
    g.set_attr("pma.operation", "subtract")
    assert g.get_attr("pma.output1D") == -4.0
    g.set_attr("pma.input3D[1].input3Dx", 2.0)
    g.set_attr("pma.input3D[0]", (1.0, 1.0, 1.0))
    np.testing.assert_allclose(g.get_attr("pma.output3D"), [-1.0, 1.0, 1.0])
    g.create_node("remapValue", "rv")
    g.set_attr("rv.value[0].value_Position", 0.0)
    g.set_attr("rv.value[0].value_FloatValue", 0.0)
    g.set_attr("rv.value[1].value_Position", 1.0)
    g.set_attr("rv.value[1].value_FloatValue", 2.0)
    g.set_attr("rv.inputValue", 0.25)
    assert g.get_attr("rv.outValue") == pytest.approx(0.5)


def test_maya_instanced_matrix_names():
    g = Graph()
    g.create_node("transform", "a")
    g.create_node("multMatrix", "mm")
    g.connect("a.worldMatrix[0]", "mm.matrixIn[0]")
    assert g.source("mm.matrixIn[0]") == "a.worldMatrix"


def test_evaluate_reads_input_plugs_fed_by_animated_tasks():
    g = Graph()
    g.create_node("reverse", "r")
    g.create_node("blendColors", "b")
    g.connect("r.outputX", "b.blender")
    out = g.evaluate(["b.blender", "b.outputR"], inputs={"r.inputX": np.array([0.0, 0.25, 1.0])}, chunk_size=2)
    np.testing.assert_allclose(out["b.blender"], [1.0, 0.75, 0.0])
    np.testing.assert_allclose(out["b.outputR"], [1.0, 0.75, 0.0])


# ---------------------------------------------------------------- animated geometry is chunked too

def _pinned_mesh_graph(frames: int):
    from autorig.graph.data import MeshData

    v = np.array([[0, 0, 0], [2, 0, 0], [2, 2, 0], [0, 2, 0.0]])
    f = np.array([[0, 1, 2], [0, 2, 3]])
    lift = np.linspace(0.0, 1.0, frames)
    g = Graph()
    g.create_node("pointOnPolyConstraint", "k")
    g.set_attr("k.target[0].targetMesh", MeshData(v[None] + lift[:, None, None] * [0.0, 0.0, 1.0], f, v[:, :2] / 2))
    g.set_attr("k.target[0].targetU", np.linspace(0.2, 0.4, frames))
    g.set_attr("k.target[0].targetV", 0.6)
    return g, lift


def test_animated_geometry_values_are_sliced_per_chunk():
    # The square lies in z = lift with UV = xy / 2, so the pin sits at (2u, 2v, lift): known per frame.
    g, lift = _pinned_mesh_graph(100)
    expected = np.c_[2 * np.linspace(0.2, 0.4, 100), np.full(100, 1.2), lift]
    for chunk in (1000, 16, 7):
        out = g.evaluate(["k.constraintTranslate"], chunk_size=chunk)["k.constraintTranslate"]
        np.testing.assert_allclose(out, expected, atol=1e-12)


def test_animated_geometry_frame_count_must_match_other_inputs():
    g, _ = _pinned_mesh_graph(100)
    g.set_attr("k.target[0].targetV", np.full(50, 0.6))
    with pytest.raises(GraphError, match="frames"):
        g.evaluate(["k.constraintTranslate"])


def test_animated_inputs_of_different_lengths_name_the_plug():
    g = Graph()
    g.create_node("multiplyDivide", "md")
    g.set_attr("md.input1X", np.ones(10))
    with pytest.raises(GraphError, match=r"md\.input1 has 10 frames but other animated inputs have 7"):
        g.evaluate(["md.outputX"], {"md.input2X": np.ones(7)})


def test_zero_frames_are_a_clear_error():
    """A (0,)-frame value animates nothing: set_attr and evaluate() say which plug, instead of
    returning results of an unknown shape (evaluate() used to fail with a KeyError)."""
    g = Graph()
    g.create_node("multiplyDivide", "md")
    with pytest.raises(GraphError, match=r"md\.input1X has 0 frames"):
        g.evaluate(["md.outputX"], {"md.input1X": np.zeros(0)})
    with pytest.raises(GraphError, match=r"md\.input1X has 0 frames"):
        g.set_attr("md.input1X", np.zeros(0))
    with pytest.raises(GraphError, match=r"md\.input1 has 0 frames"):
        g.set_attr("md.input1", np.zeros((0, 3)))
    np.testing.assert_array_equal(g.get_attr("md.input1"), [0.0, 0.0, 0.0])   # nothing was stored


# ---------------------------------------------------------------- evaluate()'s compiled input lookups

def _lookup_network():
    """Every way an input is found: a whole connection, component connections into a stored value,
    a pass-through input (joint.inverseScale from parent.scale), an angle → double unit conversion,
    a double → enum conversion, multi elements (stored, connected) and a compound multi."""
    g = Graph()
    g.create_node("joint", "a")
    g.create_node("joint", "b")
    g.parent("b", "a")
    g.create_node("multiplyDivide", "md")
    g.create_node("plusMinusAverage", "pma")
    g.create_node("condition", "cond")
    g.create_node("transform", "c")
    g.set_attr("a.scale", (2.0, 1.0, 0.5))
    g.set_attr("b.translate", (1.0, 2.0, 3.0))
    g.set_attr("md.input2", (10.0, 20.0, 30.0))
    g.connect("a.rotateZ", "md.input1X")                   # angle -> double: degrees
    g.connect("b.translateY", "md.input1Z")                # a pass-through component
    g.set_attr("pma.input1D[0]", 1.0)
    g.connect("md.outputX", "pma.input1D[3]")
    g.set_attr("pma.input3D[1]", (1.0, 2.0, 3.0))
    g.connect("md.outputZ", "pma.input3D[2].input3Dy")     # a compound multi child component
    g.set_attr("cond.firstTerm", 3.6)
    g.connect("cond.firstTerm", "cond.operation")          # double -> enum: rounded (4, lessThan; truncated, 3 would be greaterOrEqual)
    g.connect("pma.output1D", "cond.secondTerm")
    g.connect("pma.output3D", "c.translate")
    g.connect("md.output", "c.rotate")                     # double3 -> angle: radians
    g.set_attr("c.scaleY", 3.0)
    g.create_node("transform", "d")                        # every component connected
    g.connect("c.worldMatrix", "d.parentMatrix")
    for axis, source in zip("XYZ", ("md.outputY", "md.outputZ", "md.outputX")):
        g.connect(source, f"d.scale{axis}")
    return g


_LOOKUP_PLUGS = ["b.worldMatrix", "md.output", "pma.output1D", "pma.output3D", "cond.outColor", "c.worldMatrix",
                 "d.worldMatrix"]


def test_compiled_lookups_equal_lazy_pulls_frame_by_frame():
    rng = np.random.default_rng(5)
    rz, ax = rng.uniform(-90, 90, 7), rng.uniform(0.5, 2.0, 7)
    inputs = {"a.rotateZ": rz, "a.scaleX": ax, "pma.input1D[6]": np.linspace(0, 1, 7),  # override-only element
              "c.translateX": rng.normal(size=7)}                        # an overridden component
    g = _lookup_network()
    g.disconnect("pma.output3D", "c.translate")
    g.connect("pma.output3Dy", "c.translateY")               # component connection beside a component override
    out = g.evaluate(_LOOKUP_PLUGS, inputs=inputs, chunk_size=3)
    for f in range(7):
        single = _lookup_network()
        single.disconnect("pma.output3D", "c.translate")
        single.connect("pma.output3Dy", "c.translateY")
        for plug, value in inputs.items():
            single.set_attr(plug, value[f])
        for plug in _LOOKUP_PLUGS:
            np.testing.assert_allclose(out[plug][f], single.get_attr(plug), rtol=1e-12, atol=1e-12)
    # hand values of frame 0: md.outputX = rotateZ (degrees) · 10; b sees a's scale through inverseScale
    np.testing.assert_allclose(out["md.output"][0], [rz[0] * 10.0, 0.0, 2.0 * 30.0], atol=1e-12)
    # b's origin is a's world (Rz · diag(scale)) applied to b.translate
    np.testing.assert_allclose(out["b.worldMatrix"][0][:3, 3],
                               _rotz(rz[0]) @ (np.array([ax[0], 1.0, 0.5]) * [1.0, 2.0, 3.0]), atol=1e-12)


def _rotz(deg):
    c, s = np.cos(np.deg2rad(deg)), np.sin(np.deg2rad(deg))
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def test_compiled_lookups_see_set_attr_between_evaluations():
    """A cached plan keeps its lookups, but stored values and new multi elements are read when run."""
    g = _lookup_network()
    rz = np.array([0.0, 30.0, 60.0])
    first = g.evaluate(["pma.output1D", "md.output"], inputs={"a.rotateZ": rz})
    g.set_attr("md.input2X", 2.0)                          # a constant stored value changes
    g.set_attr("pma.input1D[9]", 100.0)                    # a new element of a multi
    second = g.evaluate(["pma.output1D", "md.output"], inputs={"a.rotateZ": rz})
    np.testing.assert_allclose(first["md.output"][:, 0], rz * 10.0, atol=1e-12)
    np.testing.assert_allclose(second["md.output"][:, 0], rz * 2.0, atol=1e-12)
    np.testing.assert_allclose(second["pma.output1D"], 1.0 + rz * 2.0 + 100.0, atol=1e-12)
