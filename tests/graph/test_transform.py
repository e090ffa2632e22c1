"""transform and joint composition, checked against Maya's documented row-vector products."""

import numpy as np
import pytest

from autorig.graph import Graph

ORDERS = ["xyz", "yzx", "zxy", "xzy", "yxz", "zyx"]


# --- an independent construction in Maya's row-vector convention (p' = p · M) -------------
def row_t(t):
    m = np.eye(4)
    m[3, :3] = t
    return m


def row_s(s):
    return np.diag([*s, 1.0])


def row_sh(sh):
    xy, xz, yz = sh
    m = np.eye(4)
    m[1, 0], m[2, 0], m[2, 1] = xy, xz, yz  # transpose of the column form [[1,xy,xz],[0,1,yz],[0,0,1]]
    return m


def row_axis(axis, deg):
    a = np.deg2rad(deg)
    c, s = np.cos(a), np.sin(a)
    m = np.eye(4)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    m[i, i], m[i, j], m[j, i], m[j, j] = c, s, -s, c  # row-vector rotation
    return m


def row_euler(deg, order):
    """Maya: order "xyz" means row R = Rx · Ry · Rz (X applied first)."""
    m = np.eye(4)
    for ch in order:
        axis = "xyz".index(ch)
        m = m @ row_axis(axis, deg[axis])
    return m


def maya_transform_row(t, r, s, sh, order, ra, rp, rpt, sp, spt):
    inv = np.linalg.inv
    return (inv(row_t(sp)) @ row_s(s) @ row_sh(sh) @ row_t(sp) @ row_t(spt) @ inv(row_t(rp))
            @ row_euler(ra, "xyz") @ row_euler(r, order) @ row_t(rp) @ row_t(rpt) @ row_t(t))


@pytest.mark.parametrize("order", ORDERS)
def test_transform_matches_maya_product(order):
    rng = np.random.default_rng(ORDERS.index(order))
    t, r, ra = rng.normal(size=3), rng.uniform(-180, 180, 3), rng.uniform(-40, 40, 3)
    s, sh = rng.uniform(0.5, 2, 3), rng.uniform(-0.3, 0.3, 3)
    rp, rpt, sp, spt = (rng.normal(size=3) for _ in range(4))
    g = Graph()
    g.create_node("transform", "x")
    for name, v in (("translate", t), ("rotate", r), ("scale", s), ("shear", sh), ("rotateAxis", ra),
                    ("rotatePivot", rp), ("rotatePivotTranslate", rpt), ("scalePivot", sp),
                    ("scalePivotTranslate", spt)):
        g.set_attr(f"x.{name}", v)
    g.set_attr("x.rotateOrder", order)
    expected = maya_transform_row(t, r, s, sh, order, ra, rp, rpt, sp, spt).T
    np.testing.assert_allclose(g.get_attr("x.matrix"), expected, atol=1e-12)
    np.testing.assert_allclose(g.get_attr("x.inverseMatrix") @ expected, np.eye(4), atol=1e-10)


def test_joint_matches_maya_product_and_segment_scale_compensation():
    rng = np.random.default_rng(7)
    g = Graph()
    g.create_node("joint", "parent")
    g.create_node("joint", "child")
    g.parent("child", "parent")
    ps = np.array([2.0, 0.5, 1.5])
    g.set_attr("parent.scale", ps)
    t, r, jo, ra, s = rng.normal(size=3), rng.uniform(-90, 90, 3), rng.uniform(-90, 90, 3), \
        rng.uniform(-30, 30, 3), rng.uniform(0.5, 1.5, 3)
    g.set_attr("child.translate", t)
    g.set_attr("child.rotate", r)
    g.set_attr("child.jointOrient", jo)
    g.set_attr("child.rotateAxis", ra)
    g.set_attr("child.scale", s)
    g.set_attr("child.rotateOrder", "zxy")
    # Maya row form: M = S · RO · R · JO · IS · T
    inv_ps = row_s(1.0 / ps)
    expected = (row_s(s) @ row_euler(ra, "xyz") @ row_euler(r, "zxy") @ row_euler(jo, "xyz") @ inv_ps
                @ row_t(t)).T
    np.testing.assert_allclose(g.get_attr("child.matrix"), expected, atol=1e-12)
    # the parent's scale moves the child's origin but does not squash its axes
    world = g.get_attr("child.worldMatrix")
    np.testing.assert_allclose(world[:3, 3], ps * t, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(world[:3, :3], axis=0), s, atol=1e-12)
    g.set_attr("child.segmentScaleCompensate", False)
    np.testing.assert_allclose(g.get_attr("child.matrix"), (row_s(s) @ row_euler(ra, "xyz") @ row_euler(r, "zxy")
                                                             @ row_euler(jo, "xyz") @ row_t(t)).T, atol=1e-12)


def test_world_matrix_chain_and_inherits_transform():
    g = Graph()
    g.create_node("transform", "a")
    g.create_node("transform", "b")
    g.parent("b", "a")
    g.set_attr("a.translate", (1.0, 0.0, 0.0))
    g.set_attr("a.rotateY", 90.0)
    g.set_attr("b.translate", (0.0, 0.0, 2.0))
    # rotating Y by 90° takes +Z to +X
    np.testing.assert_allclose(g.get_attr("b.worldMatrix")[:3, 3], [3.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(g.get_attr("b.parentInverseMatrix") @ g.get_attr("a.worldMatrix"), np.eye(4),
                               atol=1e-12)
    g.set_attr("b.inheritsTransform", False)
    np.testing.assert_allclose(g.get_attr("b.worldMatrix")[:3, 3], [0.0, 0.0, 2.0], atol=1e-12)


def test_animated_rotation_over_frames():
    g = Graph()
    g.create_node("joint", "j")
    angles = np.linspace(0, 360, 37)
    out = g.evaluate(["j.worldMatrix"], inputs={"j.rotateZ": angles})["j.worldMatrix"]
    assert out.shape == (37, 4, 4)
    np.testing.assert_allclose(out[:, 0, 0], np.cos(np.deg2rad(angles)), atol=1e-12)
    np.testing.assert_allclose(out[:, 1, 0], np.sin(np.deg2rad(angles)), atol=1e-12)


# --- the fast paths of the local/world matrix (one BLAS product when the factors are constant) ---------


def _joint_graph(parent_scale=None):
    g = Graph()
    g.create_node("joint", "parent")
    g.create_node("joint", "child")
    g.parent("child", "parent")
    if parent_scale is not None:
        g.set_attr("parent.scale", parent_scale)
    return g


@pytest.mark.parametrize("order", ORDERS)
def test_animated_joint_with_constant_factors_matches_maya_product_per_frame(order):
    """Animated rotate between constant jointOrient, rotateAxis, scale and inverse parent scale."""
    rng = np.random.default_rng(40 + ORDERS.index(order))
    ps = np.array([2.0, 0.5, 1.5])
    g = _joint_graph(ps)
    t, jo, ra, s = rng.normal(size=3), rng.uniform(-90, 90, 3), rng.uniform(-30, 30, 3), rng.uniform(0.5, 1.5, 3)
    for name, v in (("translate", t), ("jointOrient", jo), ("rotateAxis", ra), ("scale", s)):
        g.set_attr(f"child.{name}", v)
    g.set_attr("child.rotateOrder", order)
    frames = rng.uniform(-180, 180, (6, 3))
    out = g.evaluate(["child.matrix", "child.worldMatrix"],
                     inputs={"child.rotateX": frames[:, 0], "child.rotateY": frames[:, 1],
                             "child.rotateZ": frames[:, 2]})
    assert out["child.matrix"].shape == (6, 4, 4)
    for f, r in enumerate(frames):
        expected = (row_s(s) @ row_euler(ra, "xyz") @ row_euler(r, order) @ row_euler(jo, "xyz")
                    @ row_s(1.0 / ps) @ row_t(t)).T
        np.testing.assert_allclose(out["child.matrix"][f], expected, atol=1e-12)
        np.testing.assert_allclose(out["child.worldMatrix"][f], row_s(ps).T @ expected, atol=1e-12)


def test_world_matrix_of_constant_and_animated_sides():
    """parent animated × child constant, parent constant × child animated, both animated: all ``P @ L``."""
    rng = np.random.default_rng(3)
    g = Graph()
    for name in ("a", "b", "c"):
        g.create_node("transform", name)
    g.parent("b", "a")
    g.parent("c", "b")
    g.set_attr("a.translate", (1.0, 2.0, 3.0))
    g.set_attr("a.rotate", (10.0, 20.0, 30.0))
    g.set_attr("a.scale", (1.0, 2.0, 0.5))
    g.set_attr("c.translate", (0.5, -1.0, 2.0))
    g.set_attr("c.rotate", (-40.0, 5.0, 70.0))
    ry = rng.uniform(-180, 180, 5)
    out = g.evaluate(["a.worldMatrix", "b.worldMatrix", "c.worldMatrix", "b.matrix", "c.matrix"],
                     inputs={"b.rotateY": ry})
    # a and c's local matrix are constants inside the graph (evaluate hands every output back per frame)
    a_world, c_local = g.get_attr("a.worldMatrix"), g.get_attr("c.matrix")
    np.testing.assert_allclose(a_world, (row_s((1.0, 2.0, 0.5)) @ row_euler((10.0, 20.0, 30.0), "xyz")
                                         @ row_t((1.0, 2.0, 3.0))).T, atol=1e-12)
    for f, angle in enumerate(ry):
        b_local = row_euler((0.0, angle, 0.0), "xyz").T
        np.testing.assert_allclose(out["b.matrix"][f], b_local, atol=1e-12)
        np.testing.assert_allclose(out["b.worldMatrix"][f], a_world @ b_local, atol=1e-12)
        np.testing.assert_allclose(out["c.matrix"][f], c_local, atol=1e-15)
        np.testing.assert_allclose(out["c.worldMatrix"][f], a_world @ b_local @ c_local, atol=1e-12)


def test_animated_transform_with_pivots_shear_and_rotate_axis_matches_maya_product():
    rng = np.random.default_rng(11)
    g = Graph()
    g.create_node("transform", "x")
    t, ra, s, sh = rng.normal(size=3), rng.uniform(-40, 40, 3), rng.uniform(0.5, 2, 3), rng.uniform(-0.3, 0.3, 3)
    rp, rpt, sp, spt = (rng.normal(size=3) for _ in range(4))
    for name, v in (("translate", t), ("scale", s), ("shear", sh), ("rotateAxis", ra), ("rotatePivot", rp),
                    ("rotatePivotTranslate", rpt), ("scalePivot", sp), ("scalePivotTranslate", spt)):
        g.set_attr(f"x.{name}", v)
    g.set_attr("x.rotateOrder", "yzx")
    frames = rng.uniform(-180, 180, (4, 3))
    out = g.evaluate(["x.matrix"], inputs={"x.rotateX": frames[:, 0], "x.rotateY": frames[:, 1],
                                           "x.rotateZ": frames[:, 2]})["x.matrix"]
    for f, r in enumerate(frames):
        np.testing.assert_allclose(out[f], maya_transform_row(t, r, s, sh, "yzx", ra, rp, rpt, sp, spt).T,
                                   atol=1e-12)


# --- every constant/animated combination of a joint's and a transform's inputs, world matrix included ----------

_JOINT_INPUTS = ("translate", "rotate", "scale", "jointOrient", "rotateAxis", "parentScale", "parentMatrix")


def _random_affine(rng):
    m = np.eye(4)
    m[:3, :3] = rng.normal(size=(3, 3))
    m[:3, 3] = rng.normal(size=3)
    return m


@pytest.mark.parametrize("seed", range(24))
def test_joint_world_matrix_for_any_mix_of_animated_inputs(seed):
    """The joint's fast paths (constant factors folded, diagonal scalings, a constant parent folded into
    the local) against Maya's row product per frame: random rotate orders, non-uniform scales, segment
    scale compensation on and off, a general (sheared) parent matrix."""
    rng = np.random.default_rng(100 + seed)
    frames = 5
    animated = {name for name in _JOINT_INPUTS if rng.random() < 0.5}
    order = ORDERS[seed % 6]
    ssc = bool(seed % 4 != 3)

    def value(name, make):
        return np.stack([make() for _ in range(frames)]) if name in animated else make()

    t = value("translate", lambda: rng.normal(size=3))
    r = value("rotate", lambda: rng.uniform(-180, 180, 3))
    s = value("scale", lambda: rng.uniform(0.5, 2.0, 3))
    jo = value("jointOrient", lambda: rng.uniform(-90, 90, 3) if seed % 3 else np.zeros(3))
    ra = value("rotateAxis", lambda: rng.uniform(-40, 40, 3) if seed % 5 else np.zeros(3))
    ps = value("parentScale", lambda: rng.uniform(0.5, 2.0, 3) if seed % 2 else np.ones(3))
    pm = value("parentMatrix", lambda: _random_affine(rng))
    g = _joint_graph()
    g.set_attr("child.rotateOrder", order)
    g.set_attr("child.segmentScaleCompensate", ssc)
    # the parent joint's world matrix is its parentMatrix @ diag(ps): give it pm @ diag(1/ps)
    holder = pm @ _diag4(1.0 / ps)
    inputs = {}
    for plug, name, v in (("child.translate", "translate", t), ("child.rotate", "rotate", r),
                          ("child.scale", "scale", s), ("child.jointOrient", "jointOrient", jo),
                          ("child.rotateAxis", "rotateAxis", ra), ("parent.scale", "parentScale", ps),
                          ("parent.parentMatrix", "parentMatrix", holder)):
        if name in animated or (name == "parentMatrix" and "parentScale" in animated):
            inputs[plug] = v
        else:
            g.set_attr(plug, v)
    out = g.evaluate(["child.worldMatrix", "child.matrix"], inputs=inputs)
    at = {}
    for f in range(frames):
        for key, name, v in (("t", "translate", t), ("r", "rotate", r), ("s", "scale", s), ("jo", "jointOrient", jo),
                             ("ra", "rotateAxis", ra), ("ps", "parentScale", ps), ("pm", "parentMatrix", pm)):
            at[key] = v[f] if name in animated else v
        compensation = row_s(1.0 / at["ps"]) if ssc else np.eye(4)
        local = (row_s(at["s"]) @ row_euler(at["ra"], "xyz") @ row_euler(at["r"], order)
                 @ row_euler(at["jo"], "xyz") @ compensation @ row_t(at["t"])).T
        np.testing.assert_allclose(np.broadcast_to(out["child.matrix"], (frames, 4, 4))[f], local, atol=1e-12)
        np.testing.assert_allclose(np.broadcast_to(out["child.worldMatrix"], (frames, 4, 4))[f], at["pm"] @ local,
                                   atol=1e-11)


def _diag4(s):
    s = np.asarray(s)
    out = np.zeros(s.shape[:-1] + (4, 4))
    out[..., 0, 0], out[..., 1, 1], out[..., 2, 2], out[..., 3, 3] = s[..., 0], s[..., 1], s[..., 2], 1.0
    return out


@pytest.mark.parametrize("seed", range(12))
def test_transform_world_matrix_for_any_mix_of_animated_inputs(seed):
    """A transform's world matrix (rotate axis, shear, non-uniform scale, pivots sometimes) under a
    constant or animated parent, against Maya's row product per frame."""
    rng = np.random.default_rng(200 + seed)
    frames = 4
    names = ("translate", "rotate", "scale", "parentMatrix")
    animated = {n for n in names if rng.random() < 0.5}
    order = ORDERS[seed % 6]
    pivots = seed % 3 == 0

    def value(name, make):
        return np.stack([make() for _ in range(frames)]) if name in animated else make()

    t = value("translate", lambda: rng.normal(size=3))
    r = value("rotate", lambda: rng.uniform(-180, 180, 3))
    s = value("scale", lambda: rng.uniform(0.5, 2.0, 3))
    pm = value("parentMatrix", lambda: _random_affine(rng))
    ra = rng.uniform(-40, 40, 3) if seed % 2 else np.zeros(3)
    sh = rng.uniform(-0.3, 0.3, 3) if seed % 4 == 1 else np.zeros(3)
    rp, rpt, sp, spt = (rng.normal(size=3) if pivots else np.zeros(3) for _ in range(4))
    g = Graph()
    g.create_node("transform", "x")
    g.set_attr("x.rotateOrder", order)
    for name, v in (("rotateAxis", ra), ("shear", sh), ("rotatePivot", rp), ("rotatePivotTranslate", rpt),
                    ("scalePivot", sp), ("scalePivotTranslate", spt)):
        g.set_attr(f"x.{name}", v)
    inputs = {}
    for plug, v in (("x.translate", t), ("x.rotate", r), ("x.scale", s), ("x.parentMatrix", pm)):
        if plug.split(".")[1] in animated:
            inputs[plug] = v
        else:
            g.set_attr(plug, v)
    out = g.evaluate(["x.worldMatrix"], inputs=inputs)["x.worldMatrix"]
    for f in range(frames):
        pick = lambda name, v: v[f] if name in animated else v  # noqa: E731
        local = maya_transform_row(pick("translate", t), pick("rotate", r), pick("scale", s), sh, order, ra,
                                   rp, rpt, sp, spt).T
        np.testing.assert_allclose(np.broadcast_to(out, (frames, 4, 4))[f], pick("parentMatrix", pm) @ local,
                                   atol=1e-11)


# --- inverses: rigid where the structure proves it, shared between a parent and its children ----

def _rigidity_graph(rng, scaled: str | None, ssc: bool, frames: int):
    """world_grp (transform, sometimes sheared) > a (joint) > b (joint) > c1, c2 (joints), random
    rotate orders, orients, rotate axes; ``scaled`` names the one node given a non-uniform scale
    (animated for joints, so the children's inverseScale is animated too). Returns graph and inputs."""
    g = Graph()
    g.create_node("transform", "world_grp")
    for name in ("a", "b", "c1", "c2"):
        g.create_node("joint", name)
    g.parent("a", "world_grp")
    g.parent("b", "a")
    g.parent("c1", "b")
    g.parent("c2", "b")
    inputs = {}
    g.set_attr("world_grp.translate", rng.normal(size=3))
    g.set_attr("world_grp.rotate", rng.uniform(-180, 180, 3))
    for i, name in enumerate(("a", "b", "c1", "c2")):
        g.set_attr(f"{name}.rotateOrder", ORDERS[int(rng.integers(6))])
        g.set_attr(f"{name}.translate", rng.normal(size=3))
        g.set_attr(f"{name}.jointOrient", rng.uniform(-90, 90, 3))
        g.set_attr(f"{name}.rotateAxis", rng.uniform(-30, 30, 3) if i % 2 else np.zeros(3))
        g.set_attr(f"{name}.segmentScaleCompensate", ssc)
        inputs[f"{name}.rotate"] = rng.uniform(-180, 180, (frames, 3))
    if scaled == "world_grp":
        g.set_attr("world_grp.scale", rng.uniform(0.5, 2.0, 3))
        g.set_attr("world_grp.shear", rng.uniform(-0.3, 0.3, 3))
    elif scaled is not None:
        inputs[f"{scaled}.scale"] = rng.uniform(0.5, 2.0, (frames, 3))
    return g, inputs


_INVERSE_PLUGS = [f"{n}.{a}" for n in ("a", "b", "c1", "c2") for a in ("worldMatrix", "worldInverseMatrix",
                                                                       "parentInverseMatrix")]


@pytest.mark.parametrize("seed", range(12))
def test_inverse_matrices_are_exact_for_rigid_scaled_and_compensated_chains(seed):
    """Every inverse output against np.linalg.inv of the evaluated world matrices, whether the chain
    is rigid (transpose inverses) or has non-uniform, animated scale or shear somewhere (affine ones),
    with segment scale compensation on and off."""
    rng = np.random.default_rng(300 + seed)
    scaled = [None, "world_grp", "a", "b", "c1", None][seed % 6]
    g, inputs = _rigidity_graph(rng, scaled, ssc=seed % 4 != 3, frames=6)
    out = g.evaluate(_INVERSE_PLUGS + ["world_grp.worldMatrix", "b.inverseMatrix", "b.matrix"], inputs=inputs)
    parents = {"a": "world_grp", "b": "a", "c1": "b", "c2": "b"}
    for name, parent in parents.items():
        world = np.broadcast_to(out[f"{name}.worldMatrix"], (6, 4, 4))
        parent_world = np.broadcast_to(out[f"{parent}.worldMatrix"], (6, 4, 4))
        np.testing.assert_allclose(out[f"{name}.worldInverseMatrix"], np.linalg.inv(world), atol=1e-10)
        np.testing.assert_allclose(out[f"{name}.parentInverseMatrix"], np.linalg.inv(parent_world), atol=1e-10)
    np.testing.assert_allclose(out["b.inverseMatrix"], np.linalg.inv(out["b.matrix"]), atol=1e-10)
    # the single-pose (lazy) path agrees
    g2, _ = _rigidity_graph(np.random.default_rng(300 + seed), scaled, ssc=seed % 4 != 3, frames=6)
    for p, v in inputs.items():
        g2.set_attr(p, v[0])
    for inverse, matrix in (("c1.worldInverseMatrix", "c1.worldMatrix"), ("c2.parentInverseMatrix", "b.worldMatrix")):
        np.testing.assert_allclose(g2.get_attr(inverse), np.linalg.inv(g2.get_attr(matrix)), atol=1e-10)


def _rigid_outputs(g, node):
    from autorig.graph.node import RIGID
    g.get_attr(f"{node}.worldMatrix")
    task = (node, g._nodes[node].info.group_of_output["worldMatrix"])
    return g._cache[task][RIGID]


@pytest.mark.parametrize("scaled, rigid", [
    (None, {"a", "b", "c1", "c2"}),
    ("world_grp", set()),            # a scaled, sheared root: nothing below it is proven rigid
    ("a", {"b", "c1", "c2"}),        # b's inverseScale (ssc) is a's own scale: it cancels, b is rigid again
    ("b", {"a", "c1", "c2"}),
    ("c1", {"a", "b", "c2"}),
])
def test_rigidity_is_proven_from_structure(scaled, rigid):
    g, inputs = _rigidity_graph(np.random.default_rng(7), scaled, ssc=True, frames=1)
    for p, v in inputs.items():
        g.set_attr(p, v[0])
    proven = {n for n in ("a", "b", "c1", "c2") if "worldMatrix" in _rigid_outputs(g, n)}
    assert proven == rigid


def test_children_share_their_parents_world_inverse():
    g, inputs = _rigidity_graph(np.random.default_rng(8), "b", ssc=True, frames=1)
    for p, v in inputs.items():
        g.set_attr(p, v[0])
    b_inverse = g.get_attr("b.worldInverseMatrix")
    # the same memory (get_attr returns a read-only view of it, a new array object each read)
    assert np.shares_memory(g.get_attr("c1.parentInverseMatrix"), b_inverse)
    assert np.shares_memory(g.get_attr("c2.parentInverseMatrix"), b_inverse)
    np.testing.assert_allclose(b_inverse @ g.get_attr("b.worldMatrix"), np.eye(4), atol=1e-12)


def test_parent_inverse_of_an_unconnected_or_converted_parent_matrix():
    """No DAG parent: the stored parentMatrix is inverted (rigid when it is one constant rigid
    matrix, else affine), exactly."""
    rng = np.random.default_rng(9)
    g = Graph()
    g.create_node("joint", "j")
    rigid = np.eye(4)
    rigid[:3, :3] = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    rigid[:3, 3] = rng.normal(size=3)
    general = _random_affine(rng)
    for m in (rigid, general):
        g.set_attr("j.parentMatrix", m)
        np.testing.assert_allclose(g.get_attr("j.parentInverseMatrix"), np.linalg.inv(m), atol=1e-12)
        np.testing.assert_allclose(g.get_attr("j.worldInverseMatrix"), np.linalg.inv(g.get_attr("j.worldMatrix")),
                                   atol=1e-12)
    frames = np.stack([general, rigid])
    out = g.evaluate(["j.parentInverseMatrix"], inputs={"j.parentMatrix": frames})
    np.testing.assert_allclose(out["j.parentInverseMatrix"], np.linalg.inv(frames), atol=1e-12)
