"""skinCluster on curve and surface control points (thesis 4.1.6), checked against LBS by hand."""

import numpy as np
import pytest

from autorig.errors import GraphError
from autorig.graph import Graph
from autorig.graph.data import MeshData, NurbsCurveData


def rot_z(a):
    c, s = np.cos(a), np.sin(a)
    m = np.eye(4)
    m[:2, :2] = [[c, -s], [s, c]]
    return m


def trans(t):
    m = np.eye(4)
    m[:3, 3] = t
    return m


SPINE = np.array([[0, 0, 0], [0, 1, 0], [0, 2, 0], [0, 3, 0], [0, 4, 0.0]])
BIND = [trans([0, 0, 0]), trans([0, 2, 0]), trans([0, 4, 0])]          # three control joints
WEIGHTS = np.array([[1, 0, 0], [0.5, 0.5, 0], [0, 1, 0], [0, 0.5, 0.5], [0, 0, 1.0]])


def skinned_curve_graph(weights=WEIGHTS, cvs=SPINE):
    g = Graph()
    g.create_node("nurbsCurve", "orig")
    for i, p in enumerate(cvs):
        g.set_attr(f"orig.controlPoints[{i}]", p)
    g.create_node("skinCluster", "skin")
    g.connect("orig.local", "skin.input[0].inputGeometry")
    for j, b in enumerate(BIND):
        g.create_node("transform", f"ctl{j}")
        g.set_attr(f"ctl{j}.translate", b[:3, 3])
        g.connect(f"ctl{j}.worldMatrix", f"skin.matrix[{j}]")
        g.set_attr(f"skin.bindPreMatrix[{j}]", np.linalg.inv(b))
    for p, w in enumerate(weights):
        g.set_attr(f"skin.weightList[{p}]", w)
    g.create_node("nurbsCurve", "crv")
    g.connect("skin.outputGeometry[0]", "crv.create")
    return g


def lbs(points, mats, weights):
    """Reference LBS, one point at a time: Σ_j w_pj · M_j · p."""
    out = []
    for p, w in zip(points, weights):
        acc = np.zeros(3)
        for m, wj in zip(mats, w):
            acc += wj * (m @ np.append(p, 1.0))[:3]
        out.append(acc)
    return np.array(out)


def test_bind_pose_reproduces_the_control_points():
    rng = np.random.default_rng(0)
    w = rng.uniform(0, 1, (5, 3))
    g = skinned_curve_graph(weights=w)
    np.testing.assert_allclose(g.get_attr("crv.local").cvs, SPINE, atol=1e-12)


def test_rigid_moves_move_points_rigidly():
    g = skinned_curve_graph()
    move = trans([1, -2, 0.5]) @ rot_z(0.6)
    for j in range(3):
        m = move @ BIND[j]
        g.set_attr(f"ctl{j}.translate", m[:3, 3])
        g.set_attr(f"ctl{j}.rotate", (0, 0, np.degrees(0.6)))
    expect = SPINE @ move[:3, :3].T + move[:3, 3]
    np.testing.assert_allclose(g.get_attr("crv.local").cvs, expect, atol=1e-12)


def test_one_joint_moving_blends_by_weight():
    g = skinned_curve_graph()
    g.set_attr("ctl2.translate", (1.0, 4.0, 0.0))
    g.set_attr("ctl2.rotate", (0, 0, 30.0))
    mats = [np.eye(4), np.eye(4), trans([1, 4, 0]) @ rot_z(np.radians(30)) @ np.linalg.inv(BIND[2])]
    np.testing.assert_allclose(g.get_attr("crv.local").cvs, lbs(SPINE, mats, WEIGHTS), atol=1e-12)
    # The end CV follows joint 2 rigidly, the middle CV stays, cv 3 is halfway.
    cvs = g.get_attr("crv.local").cvs
    np.testing.assert_allclose(cvs[2], SPINE[2])
    np.testing.assert_allclose(cvs[4], [1, 4, 0], atol=1e-12)


def test_weights_are_normalized_and_unweighted_points_stay():
    w = np.array([[2, 2, 0], [0, 0, 0], [0, 3, 0], [0, 0, 0], [0, 0, 5.0]])
    g = skinned_curve_graph(weights=w)
    g.set_attr("ctl0.translate", (1, 0, 0))
    g.set_attr("ctl1.translate", (0, 2, 1))
    cvs = g.get_attr("crv.local").cvs
    np.testing.assert_allclose(cvs[0], SPINE[0] + 0.5 * np.array([1, 0, 0]) + 0.5 * np.array([0, 0, 1]))
    np.testing.assert_allclose(cvs[1], SPINE[1])                  # Σw = 0 keeps the point
    np.testing.assert_allclose(cvs[2], SPINE[2] + [0, 0, 1])
    g.set_attr("skin.normalizeWeights", "none")
    cvs = g.get_attr("crv.local").cvs
    np.testing.assert_allclose(cvs[2], 3 * (SPINE[2] + [0, 0, 1]))   # raw LBS with Σw = 3


def test_envelope_blends_to_the_input():
    g = skinned_curve_graph()
    g.set_attr("ctl2.translate", (2.0, 4.0, 0.0))
    full = g.get_attr("crv.local").cvs
    g.set_attr("skin.envelope", 0.25)
    np.testing.assert_allclose(g.get_attr("crv.local").cvs, SPINE + 0.25 * (full - SPINE), atol=1e-12)


def test_ribbon_and_center_curve_with_copied_weights_stay_together():
    """Thesis 4.1.6: bind the ribbon, copy its weights to the centre curve; the curve stays
    in the middle of the ribbon however the controls move."""
    g = Graph()
    rows = np.stack([SPINE - [0.5, 0, 0], SPINE + [0.5, 0, 0]])               # (2, 5, 3): u across, v along
    g.create_node("nurbsSurface", "ribOrig")
    for iu in range(2):
        for iv in range(5):
            g.set_attr(f"ribOrig.controlPoints[{iu * 5 + iv}]", rows[iu, iv])
    g.set_attr("ribOrig.degreeU", 1)
    g.set_attr("ribOrig.spansV", 2)
    g.create_node("nurbsCurve", "crvOrig")
    for i, p in enumerate(SPINE):
        g.set_attr(f"crvOrig.controlPoints[{i}]", p)
    for j, b in enumerate(BIND):
        g.create_node("joint", f"jnt{j}")
        g.set_attr(f"jnt{j}.translate", b[:3, 3])
    for skin, src, n_pts, per in (("skinRib", "ribOrig", 10, lambda p: WEIGHTS[p % 5]),
                                  ("skinCrv", "crvOrig", 5, lambda p: WEIGHTS[p])):
        g.create_node("skinCluster", skin)
        g.connect(f"{src}.local", f"{skin}.input[0].inputGeometry")
        for j, b in enumerate(BIND):
            g.connect(f"jnt{j}.worldMatrix", f"{skin}.matrix[{j}]")
            g.set_attr(f"{skin}.bindPreMatrix[{j}]", np.linalg.inv(b))
        for p in range(n_pts):
            g.set_attr(f"{skin}.weightList[{p}]", per(p))
    g.create_node("nurbsSurface", "rib")
    g.connect("skinRib.outputGeometry[0]", "rib.create")
    g.create_node("nurbsCurve", "crv")
    g.connect("skinCrv.outputGeometry[0]", "crv.create")
    g.create_node("pointOnSurfaceInfo", "mid")
    g.connect("rib.worldSpace", "mid.inputSurface")
    g.create_node("pointOnCurveInfo", "on")
    g.connect("crv.worldSpace", "on.inputCurve")
    g.set_attr("mid.parameterU", 0.5)
    frames = 40
    t = np.linspace(0, 1, frames)
    v = np.linspace(0, 2, frames)
    out = g.evaluate(["mid.position", "on.position"], inputs={
        "jnt1.rotateZ": 60 * t, "jnt2.translateX": 3 * t, "jnt2.rotateY": -45 * t,
        "mid.parameterV": v, "on.parameter": v})
    np.testing.assert_allclose(out["mid.position"], out["on.position"], atol=1e-12)
    assert np.ptp(out["on.position"][:, 0]) > 0.5                      # and it really deformed


def test_animated_joints_batch_downstream():
    g = skinned_curve_graph()
    g.create_node("curveInfo", "ci")
    g.connect("crv.worldSpace", "ci.inputCurve")
    stretch = np.linspace(0, 4, 30)
    out = g.evaluate(["ci.arcLength", "ci.controlPoints[4]"], inputs={"ctl2.translateY": 4 + stretch})
    np.testing.assert_allclose(out["ci.controlPoints[4]"], np.stack([0 * stretch, 4 + stretch, 0 * stretch], -1))
    np.testing.assert_allclose(out["ci.arcLength"], 4 + stretch, rtol=1e-10)     # a straight line stays straight


def test_mesh_input_and_geometry_type_checks():
    g = Graph()
    mesh = MeshData(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0.0]]), np.array([[0, 1, 2]]))
    g.create_node("skinCluster", "skin")
    g.set_attr("skin.input[0].inputGeometry", mesh)
    g.create_node("transform", "j")
    g.connect("j.worldMatrix", "skin.matrix[0]")
    for p in range(3):
        g.set_attr(f"skin.weightList[{p}]", [1.0])
    g.set_attr("j.translate", (0, 0, 2))
    out = g.get_attr("skin.outputGeometry[0]")
    assert isinstance(out, MeshData)
    np.testing.assert_allclose(out.vertices, mesh.vertices + [0, 0, 2])
    g.set_attr("skin.weightList[1]", [0.0, 1.0])
    with pytest.raises(GraphError, match="influence 1"):
        g.get_attr("skin.outputGeometry[0]")
    g.set_attr("skin.weightList[1]", [1.0])
    # A curve-typed plug refuses a mesh.
    g.create_node("nurbsCurve", "crv")
    g.connect("skin.outputGeometry[0]", "crv.create")
    with pytest.raises(GraphError, match="NurbsCurveData"):
        g.get_attr("crv.local")
    g.set_attr("skin.weightList[7]", [1.0])
    with pytest.raises(GraphError, match="only 3 points"):
        g.get_attr("skin.outputGeometry[0]")


def test_periodic_curve_weights_on_unique_cvs():
    ang = np.linspace(0, 2 * np.pi, 6, endpoint=False)
    ring = np.stack([np.cos(ang), np.sin(ang), np.zeros(6)], -1)
    g = Graph()
    g.create_node("nurbsCurve", "orig")
    for i, p in enumerate(ring):
        g.set_attr(f"orig.controlPoints[{i}]", p)
    g.set_attr("orig.form", "periodic")
    g.create_node("skinCluster", "skin")
    g.connect("orig.local", "skin.input[0].inputGeometry")
    g.create_node("transform", "a")
    g.create_node("transform", "b")
    g.connect("a.worldMatrix", "skin.matrix[0]")
    g.connect("b.worldMatrix", "skin.matrix[1]")
    for p in range(6):
        g.set_attr(f"skin.weightList[{p}]", [1.0, 0.0] if p < 3 else [0.0, 1.0])
    g.set_attr("b.translate", (0, 0, 1))
    out = g.get_attr("skin.outputGeometry[0]")
    assert isinstance(out, NurbsCurveData) and out.n_cvs == 9
    np.testing.assert_allclose(out.cvs[6:], out.cvs[:3])              # the repeated CVs follow their originals
    np.testing.assert_allclose(out.cvs[3:6, 2], 1.0)


def test_constant_points_under_animated_joints_match_reference_lbs():
    """The constant-points path (one (F, 16) @ (16, P·3) product per animated influence)
    equals LBS written out point by point, with bind pre-matrices, a geomMatrix, an unset
    influence index, a point nobody weighs, unnormalized weights and an animated envelope;
    and equals the general path (the same points animated)."""
    rng = np.random.default_rng(4)
    frames = 25
    w = rng.uniform(0, 1, (5, 4))
    w[:, 2] = 0.0                                   # matrix[2] is never connected (identity)
    w[3] = 0.0                                      # a point nobody weighs keeps its position
    g = skinned_curve_graph(weights=w)
    g.create_node("transform", "ctl3")
    g.connect("ctl3.worldMatrix", "skin.matrix[3]")
    g.disconnect("ctl2.worldMatrix", "skin.matrix[2]")
    pre3 = trans([0.3, -1, 0.2]) @ rot_z(0.4)
    g.set_attr("skin.bindPreMatrix[3]", pre3)
    geom = trans([0.1, 0.2, -0.3]) @ rot_z(-0.2)
    g.set_attr("skin.geomMatrix", geom)
    g.set_attr("skin.normalizeWeights", "none")
    inputs = {"ctl1.rotateZ": rng.uniform(-90, 90, frames), "ctl3.translate": rng.normal(size=(frames, 3)),
              "skin.envelope": rng.uniform(0, 1, frames)}
    g.create_node("curveInfo", "ci")
    g.connect("crv.local", "ci.inputCurve")
    plugs = [f"ci.controlPoints[{i}]" for i in range(5)]
    out = g.evaluate(plugs, inputs)
    out = np.stack([out[p] for p in plugs], axis=1)                 # (F, 5, 3)
    pres = [np.linalg.inv(BIND[0]), np.linalg.inv(BIND[1]), np.eye(4), pre3]
    for f in (0, 11, 24):
        mats = [trans([0, 0, 0]), trans([0, 2, 0]) @ rot_z(np.radians(inputs["ctl1.rotateZ"][f])), np.eye(4),
                trans(inputs["ctl3.translate"][f])]
        skinned = lbs(SPINE, [m @ p @ geom for m, p in zip(mats, pres)], w)
        skinned[3] = SPINE[3]
        expect = SPINE + inputs["skin.envelope"][f] * (skinned - SPINE)
        np.testing.assert_allclose(out[f], expect, atol=1e-12)
    # The general path (animated input points, here all equal to the rest points) agrees.
    moving = {f"orig.controlPoints[{i}]": np.broadcast_to(p, (frames, 3)) for i, p in enumerate(SPINE)}
    general = g.evaluate(plugs, {**inputs, **moving})
    general = np.stack([general[p] for p in plugs], axis=1)
    np.testing.assert_allclose(general, out, atol=1e-12)
