"""Fast paths of batched evaluation, against independent computations.

- a one-chunk evaluate() hands computed arrays to the caller without copying them, but never an
  input's, a stored value's or another requested plug's memory;
- joint/transform composition with animated or constant scale factors (scaled components first, or
  folded into the constant linear map) equals the explicit product of Maya's factors;
- "rotation times the node's own scale" is proven from structure (:data:`SCALED`): such matrices take
  :func:`scaled_rigid_inverse`, and a joint whose segment scale compensation cancels its parent's own
  scale is rigid again; every inverse still equals ``np.linalg.inv``.
"""

from __future__ import annotations

import numpy as np
import pytest

from autorig.graph import Graph
from autorig.graph.node import RIGID, SCALED
from autorig.math import affine_inverse, euler_to_matrix, scaled_rigid_inverse

F = 7


def _rng(seed=0):
    return np.random.default_rng(seed)


# ---------------------------------------------------------------- one-chunk results
def test_one_chunk_results_are_independent_of_inputs_stored_values_and_each_other():
    g = Graph()
    g.create_node("multDoubleLinear", "m")
    g.create_node("plusMinusAverage", "through")       # noOperation: passes its first input on unchanged
    g.create_node("plusMinusAverage", "stored")
    g.set_attr("through.operation", "noOperation")
    g.set_attr("stored.operation", "noOperation")
    g.set_attr("m.input2", 2.0)
    g.connect("m.output", "through.input1D[0]")
    x = np.linspace(0.0, 1.0, F)
    y = np.linspace(5.0, 6.0, F)
    g.set_attr("stored.input1D[0]", y)                  # an animated stored value
    plugs = ["m.output", "through.output1D", "stored.output1D", "m.input1"]
    out = g.evaluate(plugs, inputs={"m.input1": x})
    np.testing.assert_array_equal(out["m.output"], 2.0 * x)
    np.testing.assert_array_equal(out["through.output1D"], 2.0 * x)
    np.testing.assert_array_equal(out["stored.output1D"], y)
    np.testing.assert_array_equal(out["m.input1"], x)
    assert out["m.output"] is not out["through.output1D"]  # one array, two plugs: one of them is a copy
    for value in out.values():
        value[...] = -1.0
    np.testing.assert_array_equal(x, np.linspace(0.0, 1.0, F))
    np.testing.assert_array_equal(g.get_attr("stored.input1D[0]"), np.linspace(5.0, 6.0, F))
    again = g.evaluate(plugs, inputs={"m.input1": x})
    np.testing.assert_array_equal(again["m.output"], 2.0 * x)
    np.testing.assert_array_equal(again["stored.output1D"], y)


def test_one_chunk_and_many_chunks_agree():
    g = Graph()
    g.create_node("transform", "p")
    g.create_node("joint", "j")
    g.parent("j", "p")
    g.set_attr("j.translate", (1.0, 2.0, 3.0))
    rot = _rng(1).uniform(-90, 90, (F, 3))
    one = g.evaluate(["j.worldMatrix"], inputs={"p.rotate": rot})["j.worldMatrix"]
    many = g.evaluate(["j.worldMatrix"], inputs={"p.rotate": rot}, chunk_size=2)["j.worldMatrix"]
    np.testing.assert_array_equal(one, many)
    assert one.flags.writeable and one.flags.c_contiguous


# ---------------------------------------------------------------- composition with scale factors
def _rotation4(angles_deg, order="xyz"):
    r = euler_to_matrix(np.deg2rad(angles_deg), order)
    m = np.zeros(r.shape[:-2] + (4, 4))
    m[..., :3, :3] = r
    m[..., 3, 3] = 1.0
    return m


def _diag4(s):
    s = np.asarray(s, dtype=float)
    m = np.zeros(s.shape[:-1] + (4, 4))
    m[..., 0, 0], m[..., 1, 1], m[..., 2, 2] = s[..., 0], s[..., 1], s[..., 2]
    m[..., 3, 3] = 1.0
    return m


def _translate4(t):
    t = np.asarray(t, dtype=float)
    m = np.zeros(t.shape[:-1] + (4, 4))
    m[..., :3, 3] = t
    m[..., 0, 0] = m[..., 1, 1] = m[..., 2, 2] = m[..., 3, 3] = 1.0
    return m


def _joint_local(t, r, s, inverse_scale, jo, ra, order="xyz"):
    """Maya's joint, T @ IS @ JO @ R @ RA @ S, as explicit 4×4 products."""
    return (_translate4(t) @ _diag4(1.0 / np.asarray(inverse_scale)) @ _rotation4(jo) @ _rotation4(r, order)
            @ _rotation4(ra) @ _diag4(s))


@pytest.mark.parametrize("animated", [("rotate", "scale", "inverseScale"), ("rotate",), ("scale",),
                                      ("rotate", "scale"), ("inverseScale",), ("rotate", "inverseScale", "parent")])
def test_joint_with_scale_factors_equals_the_explicit_product(animated):
    rng = _rng(len(animated))
    g = Graph()
    g.create_node("transform", "p")
    g.create_node("joint", "j")
    g.connect("p.worldMatrix", "j.parentMatrix")
    values = {"translate": rng.normal(size=3), "rotate": rng.uniform(-90, 90, 3),
              "scale": rng.uniform(0.5, 2.0, 3), "inverseScale": rng.uniform(0.5, 2.0, 3),
              "jointOrient": rng.uniform(-60, 60, 3), "rotateAxis": rng.uniform(-30, 30, 3)}
    frames = {"rotate": rng.uniform(-90, 90, (F, 3)), "scale": rng.uniform(0.5, 2.0, (F, 3)),
              "inverseScale": rng.uniform(0.5, 2.0, (F, 3))}
    for name, v in values.items():
        g.set_attr(f"j.{name}", v)
    g.set_attr("j.rotateOrder", "zxy")
    g.set_attr("p.translate", (0.5, -1.0, 2.0))
    inputs = {f"j.{name}": frames[name] for name in animated if name != "parent"}
    parent_rotate = rng.uniform(-90, 90, (F, 3))
    if "parent" in animated:
        inputs["p.rotate"] = parent_rotate
    else:
        g.set_attr("p.rotate", parent_rotate[0])
    out = g.evaluate(["j.worldMatrix", "j.matrix"], inputs=inputs)
    merged = {**values, **{k: frames[k] for k in animated if k != "parent"}}
    local = _joint_local(merged["translate"], merged["rotate"], merged["scale"], merged["inverseScale"],
                         merged["jointOrient"], merged["rotateAxis"], "zxy")
    parent = _translate4((0.5, -1.0, 2.0)) @ _rotation4(parent_rotate if "parent" in animated else parent_rotate[0])
    np.testing.assert_allclose(np.broadcast_to(out["j.matrix"], (F, 4, 4)), np.broadcast_to(local, (F, 4, 4)),
                               atol=1e-12)
    np.testing.assert_allclose(out["j.worldMatrix"], np.broadcast_to(parent @ local, (F, 4, 4)), atol=1e-12)


def test_transform_with_animated_scale_and_constant_rotate_axis_equals_the_explicit_product():
    rng = _rng(5)
    g = Graph()
    g.create_node("transform", "t")
    g.set_attr("t.rotateAxis", (10.0, -20.0, 30.0))
    g.set_attr("t.translate", (1.0, 2.0, 3.0))
    rot, scale = rng.uniform(-90, 90, (F, 3)), rng.uniform(0.5, 2.0, (F, 3))
    out = g.evaluate(["t.worldMatrix"], inputs={"t.rotate": rot, "t.scale": scale})["t.worldMatrix"]
    expected = _translate4((1.0, 2.0, 3.0)) @ _rotation4(rot) @ _rotation4((10.0, -20.0, 30.0)) @ _diag4(scale)
    np.testing.assert_allclose(out, expected, atol=1e-12)


def test_a_changed_joint_orient_is_used_on_the_next_evaluation():
    g = Graph()
    g.create_node("joint", "j")
    rot = _rng(6).uniform(-90, 90, (F, 3))
    for jo in ((10.0, 0.0, 0.0), (0.0, 25.0, -5.0), (0.0, 0.0, 0.0)):
        g.set_attr("j.jointOrient", jo)
        out = g.evaluate(["j.worldMatrix"], inputs={"j.rotate": rot})["j.worldMatrix"]
        np.testing.assert_allclose(out, _rotation4(jo) @ _rotation4(rot), atol=1e-12)


# ---------------------------------------------------------------- scaled_rigid_inverse
def _scaled_rigid(rng, frames):
    q = euler_to_matrix(rng.uniform(-np.pi, np.pi, frames + (3,)), "yzx")
    s = rng.uniform(0.2, 3.0, frames + (3,)) * rng.choice([-1.0, 1.0], frames + (3,))
    m = np.zeros(frames + (4, 4))
    m[..., :3, :3] = q * s[..., None, :]
    m[..., :3, 3] = rng.normal(size=frames + (3,))
    m[..., 3, 3] = 1.0
    return m, s


@pytest.mark.parametrize("frames", [(F,), (3, 4), ()])
def test_scaled_rigid_inverse_is_the_inverse(frames):
    m, s = _scaled_rigid(_rng(7), frames)
    np.testing.assert_allclose(scaled_rigid_inverse(m, s), np.linalg.inv(m), atol=1e-12)


def test_scaled_rigid_inverse_broadcasts_a_constant_scale():
    rng = _rng(8)
    m, _ = _scaled_rigid(rng, (F,))
    s = np.array([0.5, 2.0, 1.5])
    m[..., :3, :3] = euler_to_matrix(rng.uniform(-3, 3, (F, 3)), "xyz") * s
    np.testing.assert_allclose(scaled_rigid_inverse(m, s), np.linalg.inv(m), atol=1e-12)


def test_scaled_rigid_inverse_of_a_vanishing_scale_is_the_affine_pseudo_inverse():
    m, s = _scaled_rigid(_rng(9), (F,))
    s[3, 1] = 0.0
    m[3, :3, 1] = 0.0
    result = scaled_rigid_inverse(m, s)
    np.testing.assert_array_equal(result, affine_inverse(m))
    assert np.isfinite(result).all()


# ---------------------------------------------------------------- structural facts
def _facts(g, node):
    g.get_attr(f"{node}.worldMatrix")
    outputs = g._cache[(node, g._nodes[node].info.group_of_output["worldMatrix"])]
    return "worldMatrix" in outputs[RIGID], outputs.get(SCALED, {}).get("worldMatrix")


def _stretch_chain(a_scale, *, ssc=True, b_scale=(1.0, 1.0, 1.0)):
    """root (transform) > a (joint, scale a_scale) > b (joint) > c (joint), random rotations."""
    rng = _rng(11)
    g = Graph()
    g.create_node("transform", "root")
    for n in "abc":
        g.create_node("joint", n)
        g.set_attr(f"{n}.translate", rng.normal(size=3))
        g.set_attr(f"{n}.rotate", rng.uniform(-90, 90, 3))
        g.set_attr(f"{n}.jointOrient", rng.uniform(-45, 45, 3))
        g.set_attr(f"{n}.segmentScaleCompensate", ssc)
    g.set_attr("root.rotate", (10.0, 20.0, 30.0))
    g.parent("a", "root")
    g.parent("b", "a")
    g.parent("c", "b")
    g.set_attr("a.scale", a_scale)
    g.set_attr("b.scale", b_scale)
    return g


def _assert_inverses_exact(g):
    for n in "abc":
        np.testing.assert_allclose(g.get_attr(f"{n}.worldInverseMatrix"), np.linalg.inv(g.get_attr(f"{n}.worldMatrix")),
                                   atol=1e-12)
        np.testing.assert_allclose(g.get_attr(f"{n}.parentInverseMatrix"),
                                   np.linalg.inv(g.get_attr(f"{n}.parentMatrix")), atol=1e-12)


def test_a_scaled_joint_is_a_rotation_times_its_own_scale_and_compensation_cancels_it():
    g = _stretch_chain((1.5, 0.5, 2.0))
    rigid, scale = _facts(g, "a")
    assert not rigid
    np.testing.assert_array_equal(scale, (1.5, 0.5, 2.0))
    assert _facts(g, "b") == (True, None)   # b.inverseScale is a.scale: P @ IS is a rotation
    assert _facts(g, "c") == (True, None)
    _assert_inverses_exact(g)


def test_a_compensating_joint_with_its_own_scale_is_a_rotation_times_that_scale():
    g = _stretch_chain((1.5, 0.5, 2.0), b_scale=(0.8, 1.2, 1.1))
    rigid, scale = _facts(g, "b")
    assert not rigid
    np.testing.assert_array_equal(scale, (0.8, 1.2, 1.1))
    assert _facts(g, "c") == (True, None)
    _assert_inverses_exact(g)


@pytest.mark.parametrize("case", ["ssc off", "other inverseScale", "zero scale"])
def test_no_fact_without_an_exact_cancellation(case):
    g = _stretch_chain((0.0, 1.0, 2.0) if case == "zero scale" else (1.5, 0.5, 2.0), ssc=case != "ssc off")
    if case == "other inverseScale":
        g.disconnect("a.scale", "b.inverseScale")
        g.set_attr("b.inverseScale", (1.5, 0.5, 2.0000001))
    assert _facts(g, "b") == (False, None)
    assert _facts(g, "c") == (False, None)
    if case != "zero scale":  # a zero scale has no inverse
        _assert_inverses_exact(g)


def test_a_transform_under_a_scaled_joint_is_not_proven():
    g = _stretch_chain((1.5, 0.5, 2.0))
    g.create_node("transform", "t")
    g.parent("t", "a")
    assert _facts(g, "t") == (False, None)
    np.testing.assert_allclose(g.get_attr("t.worldInverseMatrix"), np.linalg.inv(g.get_attr("t.worldMatrix")),
                               atol=1e-12)


def test_animated_stretch_inverses_are_exact():
    rng = _rng(12)
    g = _stretch_chain((1.0, 1.0, 1.0))
    inputs = {"a.scale": rng.uniform(0.5, 2.0, (F, 3)), "b.scale": rng.uniform(0.5, 2.0, (F, 3)),
              "a.rotate": rng.uniform(-90, 90, (F, 3)), "c.rotate": rng.uniform(-90, 90, (F, 3))}
    plugs = [f"{n}.{a}" for n in "abc" for a in ("worldMatrix", "worldInverseMatrix", "parentInverseMatrix")]
    out = g.evaluate(plugs, inputs=inputs)
    for n, parent in (("a", None), ("b", "a"), ("c", "b")):
        np.testing.assert_allclose(out[f"{n}.worldInverseMatrix"], np.linalg.inv(out[f"{n}.worldMatrix"]), atol=1e-12)
        if parent:
            np.testing.assert_allclose(out[f"{n}.parentInverseMatrix"], np.linalg.inv(out[f"{parent}.worldMatrix"]),
                                       atol=1e-12)


# ---------------------------------------------------------------- resolved plug names
def test_resolved_plugs_follow_nodes_and_attributes_that_come_and_go():
    from autorig.errors import GraphError
    g = Graph()
    g.create_node("multDoubleLinear", "n")
    g.set_attr("n.input1", 2.0)
    assert g.get_attr("n.output") == 2.0 * g.get_attr("n.input2")
    with pytest.raises(GraphError):
        g.get_attr("n.softness")
    g.add_attr("n.softness", "double", default=0.5)
    assert g.get_attr("n.softness") == 0.5
    g.delete_node("n")
    with pytest.raises(GraphError):
        g.get_attr("n.output")
    g.create_node("transform", "n")                 # same name, another type: its own attributes
    assert g.attribute("n.translateX").name == "translate"
    with pytest.raises(GraphError):
        g.get_attr("n.input1")
