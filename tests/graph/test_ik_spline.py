"""ikHandle with ikSplineSolver (thesis 3.3.7, figure 17; rigging-math §3 "Spline IK").

Joint positions come from real joints in the graph (their worldMatrix); curve points from
the NURBS module's own evaluation (``NurbsCurveData.point`` / ``closest_point``), not from
the solver's power-basis evaluator.
"""

import numpy as np
import pytest

from autorig.graph import Graph
from autorig.graph.data import NurbsCurveData
from autorig.graph.nodes.ik_spline import PowerBasisCurve


def build_spline_chain(g, n_joints, bone, *, parent=None, along=(1.0, 0.0, 0.0), joint_orients=None):
    """Joints j0… under ``parent`` along ``along``, ``bone`` apart (one length, or one per bone)."""
    g.create_node("ikHandle", "ik")
    g.set_attr("ik.solver", "ikSplineSolver")
    along = np.asarray(along, float)
    bones = np.broadcast_to(np.asarray(bone, float), (max(n_joints - 1, 0),))
    for i in range(n_joints):
        j = f"j{i}"
        g.create_node("joint", j)
        if i == 0 and parent:
            g.parent(j, parent)
        elif i:
            g.parent(j, f"j{i - 1}")
        t = np.zeros(3) if i == 0 else along * bones[i - 1]
        g.set_attr(f"{j}.translate", t)
        g.set_attr(f"ik.joint[{i}].jointTranslate", t)
        if joint_orients is not None:
            g.set_attr(f"{j}.jointOrient", joint_orients[i])
            g.set_attr(f"ik.joint[{i}].jointOrient", joint_orients[i])
        if i < n_joints - 1:
            g.connect(f"ik.outRotate[{i}]", f"{j}.rotate")
    if parent:
        g.connect(f"{parent}.worldMatrix", "ik.startJointParentMatrix")
    g.connect("ik.outTranslate[0]", "j0.translate")   # rootOnCurve: the root sits on the curve start
    return [f"j{i}" for i in range(n_joints)]


def world(g, joints, chunk=4096):
    out = g.evaluate([f"{j}.worldMatrix" for j in joints], chunk_size=chunk)
    return np.stack([np.asarray(out[f"{j}.worldMatrix"]) for j in joints], axis=-3)


def wavy_curve(rng, frames, n_cv=6, length=13.0):
    base = np.stack([np.linspace(0, length, n_cv), np.zeros(n_cv), np.zeros(n_cv)], -1)
    wobble = rng.normal(size=(frames, n_cv, 3)) * 0.8
    wobble[:, 0] = 0.0
    return NurbsCurveData.uniform(base + wobble, degree=3)


def test_power_basis_matches_nurbs_evaluation():
    rng = np.random.default_rng(0)
    for degree in (1, 2, 3):
        cvs = rng.normal(size=(5, 7, 3))
        data = NurbsCurveData.uniform(cvs, degree=degree)
        pb = PowerBasisCurve(data.cvs, data.knots, degree)
        lo, hi = data.domain
        u = rng.uniform(lo, hi, 5)
        u[0] = hi
        p, d = pb.evaluate(u)
        ref = data.derivatives(u, 1)
        np.testing.assert_allclose(p, ref[0], atol=1e-10)
        np.testing.assert_allclose(d, ref[1], atol=1e-9)


@pytest.mark.parametrize("n_joints", [3, 10])
def test_spline_keeps_bone_lengths_and_joints_on_curve(n_joints):
    rng = np.random.default_rng(n_joints)
    F = 200
    g = Graph()
    bone = 9.0 / (n_joints - 1)
    joints = build_spline_chain(g, n_joints, bone,
                                joint_orients=[rng.uniform(-40, 40, 3) * 0 for _ in range(n_joints)])
    data = wavy_curve(rng, F)
    g.set_attr("ik.inCurve", data)
    for chunk in (4096, 37):
        W = world(g, joints, chunk)
        P = W[..., :3, 3]                                   # (F, J, 3)
        assert np.all(np.isfinite(W))
        lengths = np.linalg.norm(np.diff(P, axis=1), axis=-1)
        np.testing.assert_allclose(lengths, bone, atol=1e-6)
        # the root sits at the curve start; every joint lies on the curve
        np.testing.assert_allclose(P[:, 0], data.cvs[:, 0], atol=1e-9)
        for k in range(n_joints):
            _, _, dist = data.closest_point(P[:, k])
            assert np.all(dist < 1e-6)
        # each joint's bone axis (+X here) points at the next joint
        x = W[:, :-1, :3, 0]
        d = np.diff(P, axis=1) / bone
        np.testing.assert_allclose(x, d, atol=1e-6)


def test_spline_under_scaled_rotated_parent_stays_on_world_curve():
    rng = np.random.default_rng(3)
    g = Graph()
    g.create_node("transform", "par")
    g.set_attr("par.scale", (2.0, 2.0, 2.0))
    g.set_attr("par.rotate", (10.0, 50.0, -20.0))
    g.set_attr("par.translate", (0.0, 1.0, 0.0))
    joints = build_spline_chain(g, 5, 1.0, parent="par")    # world bones of 2.0
    data = wavy_curve(rng, 20, length=12.0)
    g.set_attr("ik.inCurve", data)
    P = world(g, joints)[..., :3, 3]
    np.testing.assert_allclose(np.linalg.norm(np.diff(P, axis=1), axis=-1), 2.0, atol=1e-6)
    for k in range(5):
        assert np.all(data.closest_point(P[:, k])[2] < 1e-6)


def test_spline_past_curve_end_goes_straight_on():
    g = Graph()
    joints = build_spline_chain(g, 5, 3.0)  # 12 units of chain on a 6-unit straight curve
    cvs = np.stack([np.linspace(0, 6, 4), np.zeros(4), np.zeros(4)], -1)
    g.set_attr("ik.inCurve", NurbsCurveData.uniform(cvs, degree=3))
    P = world(g, joints)[..., :3, 3]
    np.testing.assert_allclose(P, [[0, 0, 0], [3, 0, 0], [6, 0, 0], [9, 0, 0], [12, 0, 0]], atol=1e-9)


def test_spline_stretch_follows_arc_length():
    g = Graph()
    joints = build_spline_chain(g, 4, 2.0)   # chain length 6
    F = 3
    s = np.array([1.0, 1.5, 2.0])
    cvs = np.stack([np.linspace(0, 6, 5)[None, :] * s[:, None], np.zeros((F, 5)), np.zeros((F, 5))], -1)
    g.set_attr("ik.inCurve", NurbsCurveData.uniform(cvs, degree=3))
    g.set_attr("ik.stretch", 1.0)
    g.connect("ik.outScale[0]", "j0.scale")
    g.connect("ik.outScale[1]", "j1.scale")
    g.connect("ik.outScale[2]", "j2.scale")
    # segmentScaleCompensate (on by default) keeps each joint's scale off its child's axes,
    # so every scale only lengthens its own bone
    P = world(g, joints)[..., :3, 3]
    np.testing.assert_allclose(P[:, -1, 0], 6.0 * s, atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(np.diff(P, axis=1), axis=-1), 2.0 * s[:, None] * np.ones(3), atol=1e-6)
    np.testing.assert_allclose(g.evaluate(["ik.outTranslate[3]"])["ik.outTranslate[3]"],
                               np.stack([2.0 * s, np.zeros(F), np.zeros(F)], -1), atol=1e-9)


def test_advanced_twist_interpolates_start_to_end_up():
    # straight curve along X; start up +Y, end up +Z (vector start/end): the joints' +Y axes
    # turn linearly with their arc position from +Y to +Z
    g = Graph()
    n = 6
    joints = build_spline_chain(g, n, 2.0)
    cvs = np.stack([np.linspace(0, 10, 6), np.zeros(6), np.zeros(6)], -1)
    g.set_attr("ik.inCurve", NurbsCurveData.uniform(cvs, degree=3))
    g.set_attr("ik.dTwistControlEnable", True)
    g.set_attr("ik.dWorldUpType", "vectorStartEnd")
    g.set_attr("ik.dWorldUpVector", (0.0, 1.0, 0.0))
    g.set_attr("ik.dWorldUpVectorEnd", (0.0, 0.0, 1.0))
    W = world(g, joints)
    frac = np.arange(n - 1) / (n - 1)
    ang = np.radians(90.0) * frac
    np.testing.assert_allclose(W[:-1, :3, 1], np.stack([0 * ang, np.cos(ang), np.sin(ang)], -1), atol=1e-9)
    # objectRotationUpStartEnd with negative Y (thesis figure 17): −Y follows the up objects' X axes
    g.create_node("transform", "up0")
    g.create_node("transform", "up1")
    g.set_attr("up0.rotate", (0.0, 0.0, 90.0))      # X axis → +Y
    g.set_attr("up1.rotate", (0.0, -90.0, 90.0))    # X axis → +Z ... via Ry(-90)·Rz(90)
    g.connect("up0.worldMatrix", "ik.dWorldUpMatrix")
    g.connect("up1.worldMatrix", "ik.dWorldUpMatrixEnd")
    g.set_attr("ik.dWorldUpType", "objectRotationUpStartEnd")
    g.set_attr("ik.dWorldUpAxis", "negativeY")
    g.set_attr("ik.dWorldUpVector", (1.0, 0.0, 0.0))
    g.set_attr("ik.dWorldUpVectorEnd", (1.0, 0.0, 0.0))
    up1_x = np.asarray(g.get_attr("up1.worldMatrix"))[:3, 0]
    np.testing.assert_allclose(up1_x, [0.0, 0.0, 1.0], atol=1e-12)
    W = world(g, joints)
    np.testing.assert_allclose(-W[:-1, :3, 1], np.stack([0 * ang, np.cos(ang), np.sin(ang)], -1), atol=1e-9)


def test_roll_and_twist_ramp():
    g = Graph()
    n = 5
    joints = build_spline_chain(g, n, 2.0)
    cvs = np.stack([np.linspace(0, 8, 5), np.zeros(5), np.zeros(5)], -1)
    g.set_attr("ik.inCurve", NurbsCurveData.uniform(cvs, degree=3))
    g.set_attr("ik.roll", 30.0)
    g.set_attr("ik.twist", 80.0)
    W = world(g, joints)
    ang = np.radians(30.0 + 80.0 * np.arange(n - 1) / (n - 1))
    np.testing.assert_allclose(W[:-1, :3, 1], np.stack([0 * ang, np.cos(ang), np.sin(ang)], -1), atol=1e-9)
    # local rotate: the twist ramp shows as the difference between neighbours
    np.testing.assert_allclose(g.get_attr("j1.rotate"), [20.0, 0.0, 0.0], atol=1e-9)


def test_spline_degenerate_curve_is_finite():
    g = Graph()
    joints = build_spline_chain(g, 4, 1.0)
    g.set_attr("ik.inCurve", NurbsCurveData.uniform(np.zeros((5, 3)), degree=3))
    W = world(g, joints)
    assert np.all(np.isfinite(W))


def test_spline_zero_length_bones_are_finite():
    g = Graph()
    joints = build_spline_chain(g, 4, 0.0)
    cvs = np.stack([np.linspace(0, 4, 5), np.zeros(5), np.zeros(5)], -1)
    g.set_attr("ik.inCurve", NurbsCurveData.uniform(cvs, degree=3))
    g.set_attr("ik.stretch", 1.0)
    W = world(g, joints)
    assert np.all(np.isfinite(W))
    np.testing.assert_allclose(W[..., :3, 3], 0.0, atol=1e-12)


def test_spline_joints_take_the_first_crossing_on_a_hairpin_curve():
    """Each joint is the *first* point after the previous one at bone length (rigging-math §3),
    also where the curve folds back within a bone; checked against a dense sampling of the
    curve (NurbsCurveData.point), frame by frame."""
    rng = np.random.default_rng(5)
    F, n_joints, bone = 40, 6, 1.5
    g = Graph()
    joints = build_spline_chain(g, n_joints, bone)
    base = np.array([[0, 0, 0], [2, 0, 0], [3.5, 0.2, 0], [3.5, 1.0, 0], [2, 1.2, 0], [0, 1.2, 0], [-1, 1.2, 0.0]])
    cvs = base + rng.normal(size=(F, len(base), 3)) * 0.1
    cvs[:, 0] = 0.0
    data = NurbsCurveData.uniform(cvs, degree=3)
    g.set_attr("ik.inCurve", data)
    P = world(g, joints)[..., :3, 3]                                  # (F, J, 3)
    lo, hi = data.domain
    u = np.linspace(lo, hi, 20001)
    for f in range(F):
        curve = NurbsCurveData(cvs=data.cvs[f], knots=data.knots, degree=data.degree)
        pts = curve.point(u)                                          # (S, 3)
        start = 0
        for k in range(n_joints - 1):
            dist = np.linalg.norm(pts - P[f, k], axis=-1)
            start = start + int(np.argmin(dist[start:]))              # the sample at joint k
            past = np.nonzero(dist[start:] >= bone)[0]
            if not len(past):
                break                                                 # the chain runs past the curve's end
            first = start + int(past[0])
            np.testing.assert_allclose(P[f, k + 1], pts[first], atol=2e-3)
            start = first


def test_power_basis_arc_length_is_the_curve_info_quadrature():
    # the stretch ratio must match a curveInfo network: same quadrature as autorig.math.nurbs
    from autorig.math import nurbs

    rng = np.random.default_rng(7)
    for degree in (1, 2, 3):
        cvs = rng.normal(size=(6, 7, 3)) * np.array([3.0, 1.0, 0.5])
        data = NurbsCurveData.uniform(cvs, degree=degree)
        pb = PowerBasisCurve(data.cvs, data.knots, degree)
        ref = nurbs.arc_length(data.cvs, data.knots, degree)
        np.testing.assert_allclose(pb.arc_length(), ref, rtol=1e-12)
        # a constant curve: a scalar, the same number
        one = PowerBasisCurve(data.cvs[0], data.knots, degree)
        np.testing.assert_allclose(one.arc_length(), ref[0], rtol=1e-12)
    # straight line of length 10 traversed unevenly: exactly 10 by any correct quadrature
    line = NurbsCurveData.uniform(np.stack([[0.0, 1.0, 7.0, 10.0], np.zeros(4), np.zeros(4)], -1), degree=3)
    assert abs(PowerBasisCurve(line.cvs, line.knots, 3).arc_length() - 10.0) < 1e-12


@pytest.mark.parametrize("up_type", ["objectRotationUpStartEnd", "vectorStartEnd", "objectUpStartEnd", "vector"])
def test_framed_fast_path_matches_general_path_with_advanced_twist(up_type):
    # the component fast path (constant rest data) and the general batched path (forced by
    # animated rest data with the same values: quaternion products, interpolate_up_by_angle
    # with its own trigonometry) are two implementations of one solve
    rng = np.random.default_rng(11)
    F, n = 40, 7
    cvs = np.stack([np.linspace(0, 9, 6), np.zeros(6), np.zeros(6)], -1) + rng.normal(size=(F, 6, 3)) * 0.7
    cvs[:, 0] = 0.0
    up = np.tile(np.eye(4), (F, 1, 1))
    up[:, :3, :3] = np.linalg.qr(rng.normal(size=(F, 3, 3)))[0]
    up[:, :3, 3] = rng.normal(size=(F, 3)) * 5.0
    up_end = up[::-1].copy()

    def solve(animated_rest):
        g = Graph()
        g.create_node("ikHandle", "k")
        g.set_attr("k.solver", "ikSplineSolver")
        for i in range(n):
            t = (0.0, 0.0, 0.0) if i == 0 else (1.2, 0.1 * (i % 3), 0.0)
            g.set_attr(f"k.joint[{i}].jointTranslate", np.tile(t, (F, 1)) if animated_rest else t)
            g.set_attr(f"k.joint[{i}].jointOrient", (5.0 * i, 10.0, 0.0))
        g.set_attr("k.inCurve", NurbsCurveData.uniform(cvs, 3))
        g.set_attr("k.twist", 30.0)
        g.set_attr("k.roll", 10.0)
        g.set_attr("k.dTwistControlEnable", True)
        g.set_attr("k.dWorldUpType", up_type)
        g.set_attr("k.dWorldUpMatrix", up)
        g.set_attr("k.dWorldUpMatrixEnd", up_end)
        g.set_attr("k.dWorldUpVector", (0.2, 1.0, 0.1))
        g.set_attr("k.dWorldUpVectorEnd", (0.0, 0.3, 1.0))
        plugs = [f"k.outRotate[{i}]" for i in range(n - 1)]
        out = g.evaluate(plugs)
        return np.stack([np.asarray(out[p]) for p in plugs], 1)

    fast, general = solve(False), solve(True)
    assert fast.shape == general.shape == (F, n - 1, 3)
    np.testing.assert_allclose(fast, general, atol=1e-7)     # degrees


def _framed_joint_points(data, n_joints, bone, offset=0.0):
    """Joint positions (F, J, 3) from the graph (the framed solve: animated curve, constant rest)."""
    g = Graph()
    joints = build_spline_chain(g, n_joints, bone)
    g.set_attr("ik.inCurve", data)
    g.set_attr("ik.offset", offset)
    return world(g, joints, chunk=100_000)[..., :3, 3]


@pytest.mark.parametrize("degree", [1, 2, 3])
def test_framed_solve_crosses_several_spans_per_bone(degree):
    # 14 CVs over 12 units: spans about one unit long, bones of 2.5 cross two or three of them;
    # the chain (10 units) ends well inside the curve
    rng = np.random.default_rng(20 + degree)
    F, n_joints, bone = 60, 5, 2.5
    base = np.stack([np.linspace(0, 12, 14), np.zeros(14), np.zeros(14)], -1)
    cvs = base + rng.normal(size=(F, 14, 3)) * 0.3
    cvs[:, 0] = 0.0
    data = NurbsCurveData.uniform(cvs, degree=degree)
    P = _framed_joint_points(data, n_joints, bone)
    np.testing.assert_allclose(np.linalg.norm(np.diff(P, axis=1), axis=-1), bone, atol=1e-6)
    for k in range(n_joints):
        if degree == 1:     # the curve is its control polygon: exact distance to its segments
            a, b = cvs[:, None, :-1], cvs[:, None, 1:]                       # (F, 1, n−1, 3)
            q = P[:, k, None, None, :]
            s = np.clip(np.sum((q - a) * (b - a), -1) / np.sum((b - a) ** 2, -1), 0.0, 1.0)
            dist = np.linalg.norm(a + s[..., None] * (b - a) - q, axis=-1).min(axis=-1)[:, 0]
        else:
            dist = data.closest_point(P[:, k])[2]
        assert np.all(dist < 1e-6)


def test_framed_solve_runs_straight_on_past_the_end_of_an_animated_curve():
    # offset 0.8 of the parameter range on a 6-unit wavy curve: the last joints lie on the
    # straight continuation along the end tangent, at bone length from each other
    rng = np.random.default_rng(31)
    F, n_joints, bone = 30, 6, 1.0
    base = np.stack([np.linspace(0, 6, 6), np.zeros(6), np.zeros(6)], -1)
    cvs = base + rng.normal(size=(F, 6, 3)) * 0.3
    data = NurbsCurveData.uniform(cvs, degree=3)
    P = _framed_joint_points(data, n_joints, bone, offset=0.8)
    np.testing.assert_allclose(np.linalg.norm(np.diff(P, axis=1), axis=-1), bone, atol=1e-6)
    lo, hi = data.domain
    end, tangent = data.derivatives(np.full(F, hi), 1)
    tangent = tangent / np.linalg.norm(tangent, axis=-1, keepdims=True)
    last = P[:, -1] - end                                           # the last joint is past the end ...
    along = np.einsum("fi,fi->f", last, tangent)
    assert np.all(along > 0.0)
    np.testing.assert_allclose(last, along[:, None] * tangent, atol=1e-9)   # ... on the tangent line


def test_framed_solve_matches_the_general_chord_search():
    # the framed solve (span polynomials, Newton on the squared chord) against the general
    # one (spline_joint_positions: sample-grid bracket, then safeguarded Newton on |C(u) − P|)
    from autorig.graph.nodes.ik_spline import spline_joint_positions

    rng = np.random.default_rng(41)
    F, n_joints, bone = 300, 10, 1.0
    base = np.stack([np.linspace(0, 12, 6), np.zeros(6), np.zeros(6)], -1)
    cvs = base + rng.normal(size=(F, 6, 3)) * 0.5
    cvs[:, 0] = 0.0
    data = NurbsCurveData.uniform(cvs, degree=3)
    P = _framed_joint_points(data, n_joints, bone)
    ref, _ = spline_joint_positions(data, np.full(n_joints - 1, bone))
    np.testing.assert_allclose(P, ref, atol=1e-7)


@pytest.mark.parametrize("bone", [1.3, 2.2])
def test_framed_solve_matches_the_general_chord_search_past_the_end(bone):
    # curves from 5 to 11 units long under a 9-unit chain of long bones: on some frames the
    # chain ends inside the curve, on others its last joints run on along the end tangent, so
    # the bones crossing spans move on to the next span and to the straight extension (a
    # quadratic chord, solved in closed form) in the same step
    from autorig.graph.nodes.ik_spline import spline_joint_positions

    rng = np.random.default_rng(43)
    F, n_joints = 200, int(round(9.0 / bone)) + 1
    length = rng.uniform(5.0, 11.0, F)
    base = np.linspace(0, 1, 6)[None, :, None] * np.stack([length, np.zeros(F), np.zeros(F)], -1)[:, None, :]
    cvs = base + rng.normal(size=(F, 6, 3)) * 0.4
    cvs[:, 0] = 0.0
    data = NurbsCurveData.uniform(cvs, degree=3)
    P = _framed_joint_points(data, n_joints, bone)
    np.testing.assert_allclose(np.linalg.norm(np.diff(P, axis=1), axis=-1), bone, atol=1e-9)
    ref, u = spline_joint_positions(data, np.full(n_joints - 1, bone))
    past = u[:, -1] > data.domain[1]
    assert past.any() and not past.all()
    np.testing.assert_allclose(P, ref, atol=1e-7)


def test_advanced_twist_without_an_up_keeps_the_transported_frames_as_the_general_path():
    # vector up along the chain's (straight, +X) bones on some frames: no up ⟂ the bone
    # there, so those joints keep the transported frame (computed only for them); the
    # component path against the general batched one (animated rest data, same values)
    F, n = 12, 5
    rng = np.random.default_rng(44)
    cvs = np.tile(np.stack([np.linspace(0, 8, 6), np.zeros(6), np.zeros(6)], -1), (F, 1, 1))
    cvs[1::2, 1:, 1:] += rng.normal(size=(F // 2, 5, 2)) * 0.3           # odd frames bend
    up = np.where(np.arange(F)[:, None] % 3 == 0, [1.0, 0.0, 0.0], [0.0, 0.2, 1.0])

    def solve(animated_rest, axis):
        g = Graph()
        g.create_node("ikHandle", "k")
        g.set_attr("k.solver", "ikSplineSolver")
        for i in range(n):
            t = (0.0, 0.0, 0.0) if i == 0 else (1.5, 0.0, 0.0)
            g.set_attr(f"k.joint[{i}].jointTranslate", np.tile(t, (F, 1)) if animated_rest else t)
            g.set_attr(f"k.joint[{i}].jointOrient", (0.0, 0.0, 7.0 * i))
        g.set_attr("k.inCurve", NurbsCurveData.uniform(cvs, 3))
        g.set_attr("k.dTwistControlEnable", True)
        g.set_attr("k.dWorldUpType", "vector")
        g.set_attr("k.dWorldUpVector", up)
        g.set_attr("k.dWorldUpAxis", axis)
        plugs = [f"k.outRotate[{i}]" for i in range(n - 1)]
        out = g.evaluate(plugs)
        return np.stack([np.asarray(out[p]) for p in plugs], 1)

    for axis in ("positiveZ", "closestY"):
        fast = solve(False, axis)
        assert np.all(np.isfinite(fast))
        np.testing.assert_allclose(fast, solve(True, axis), atol=1e-7)   # degrees


def test_advanced_twist_with_the_relative_up_type_keeps_the_transported_frames():
    # dWorldUpType "relative": advanced twist leaves the transported frames as they are, so the
    # chain solves as with twist control off (this used to fail: the transported frames were
    # only computed on demand and the relative type never asked for them)
    F, n = 6, 5
    rng = np.random.default_rng(45)
    cvs = np.tile(np.stack([np.linspace(0, 8, 6), np.zeros(6), np.zeros(6)], -1), (F, 1, 1))
    cvs[:, 1:, 1:] += rng.normal(size=(F, 5, 2)) * 0.3

    def solve(advanced):
        g = Graph()
        g.create_node("ikHandle", "k")
        g.set_attr("k.solver", "ikSplineSolver")
        for i in range(n):
            g.set_attr(f"k.joint[{i}].jointTranslate", (0.0, 0.0, 0.0) if i == 0 else (1.5, 0.0, 0.0))
            g.set_attr(f"k.joint[{i}].jointOrient", (0.0, 0.0, 7.0 * i))
        g.set_attr("k.inCurve", NurbsCurveData.uniform(cvs, 3))
        g.set_attr("k.dTwistControlEnable", advanced)
        g.set_attr("k.dWorldUpType", "relative")
        plugs = [f"k.outRotate[{i}]" for i in range(n - 1)]
        out = g.evaluate(plugs)
        return np.stack([np.asarray(out[p]) for p in plugs], 1)

    relative = solve(True)
    assert np.all(np.isfinite(relative)) and np.abs(relative).max() > 1.0    # the chain really bends
    np.testing.assert_allclose(relative, solve(False), atol=1e-9)           # degrees


def test_advanced_twist_end_up_along_the_bones_keeps_the_start_up():
    # vectorStartEnd with the end up along the (straight) chain: it has no part ⟂ the bones,
    # so there is nothing to turn toward and every joint keeps the start up (+Y)
    g = Graph()
    n, F = 5, 4
    joints = build_spline_chain(g, n, 2.0)
    cvs = np.stack([np.linspace(0, 10, 6), np.zeros(6), np.zeros(6)], -1)
    g.set_attr("ik.inCurve", NurbsCurveData.uniform(np.tile(cvs, (F, 1, 1)), degree=3))   # animated: the framed path
    g.set_attr("ik.dTwistControlEnable", True)
    g.set_attr("ik.dWorldUpType", "vectorStartEnd")
    g.set_attr("ik.dWorldUpVector", (0.0, 1.0, 0.0))
    g.set_attr("ik.dWorldUpVectorEnd", (1.0, 0.0, 0.0))
    W = world(g, joints)
    assert np.all(np.isfinite(W))
    np.testing.assert_allclose(W[:, :-1, :3, 1], np.broadcast_to([0.0, 1.0, 0.0], (F, n - 1, 3)), atol=1e-9)


@pytest.mark.parametrize("advanced", [False, True])
def test_constant_inputs_changed_between_evaluations_are_not_served_stale(advanced):
    # the framed solve keeps products of rest data and constant roll / twist / up axis per
    # chain: changing those inputs on one graph must give what the general path (animated
    # rest data with the same values: nothing kept) gives for the new values
    rng = np.random.default_rng(5)
    F, n = 30, 6
    cvs = np.stack([np.linspace(0, 8, 6), np.zeros(6), np.zeros(6)], -1) + rng.normal(size=(F, 6, 3)) * 0.6
    cvs[:, 0] = 0.0
    up = np.tile(np.eye(4), (F, 1, 1))
    up[:, :3, :3] = np.linalg.qr(rng.normal(size=(F, 3, 3)))[0]

    def build(animated_rest):
        g = Graph()
        g.create_node("ikHandle", "k")
        g.set_attr("k.solver", "ikSplineSolver")
        for i in range(n):
            t = (0.0, 0.0, 0.0) if i == 0 else (1.1, 0.05 * i, 0.0)
            g.set_attr(f"k.joint[{i}].jointTranslate", np.tile(t, (F, 1)) if animated_rest else t)
            g.set_attr(f"k.joint[{i}].jointOrient", (4.0 * i, -7.0, 3.0))
            g.set_attr(f"k.joint[{i}].jointRotateAxis", (0.0, 6.0 * (i % 2), 0.0))
        g.set_attr("k.inCurve", NurbsCurveData.uniform(cvs, 3))
        if advanced:
            g.set_attr("k.dTwistControlEnable", True)
            g.set_attr("k.dWorldUpType", "objectRotationUpStartEnd")
            g.set_attr("k.dWorldUpMatrix", up)
            g.set_attr("k.dWorldUpMatrixEnd", up[::-1].copy())
        return g

    def solve(g, roll, twist, axis):
        g.set_attr("k.roll", roll)
        g.set_attr("k.twist", twist)
        g.set_attr("k.dWorldUpAxis", axis)
        plugs = [f"k.outRotate[{i}]" for i in range(n - 1)]
        out = g.evaluate(plugs)
        return np.stack([np.asarray(out[p]) for p in plugs], 1)

    kept = build(False)
    results = []
    for roll, twist, axis in [(10.0, 30.0, 0), (10.0, 75.0, 0), (-20.0, 75.0, 3), (0.0, 0.0, 2), (10.0, 30.0, 0)]:
        fast = solve(kept, roll, twist, axis)
        np.testing.assert_allclose(fast, solve(build(True), roll, twist, axis), atol=1e-7)   # degrees
        results.append(fast)
    assert not np.allclose(results[0], results[1], atol=1e-3)      # each change shows
    assert not np.allclose(results[1], results[2], atol=1e-3)
    np.testing.assert_array_equal(results[0], results[-1])         # back to the first inputs


def test_squared_chord_horner_matches_numpy_polynomials():
    # the chord Newton's value and slope of Σ E_n xⁿ (None: a zero coefficient), against numpy
    from autorig.graph.nodes.ik_spline import _value, _value_slope

    rng = np.random.default_rng(3)
    x = rng.uniform(-1.5, 1.5, 50)
    for pattern in ([1], [0, 1], [1, 1], [0, 0, 1, 1, 1, 1, 1], [1, 0, 1, 0, 1], [0, 0, 1, 1, 1, 0, 0]):
        E = [rng.normal(size=50) if keep else None for keep in pattern]
        while E[-1] is None:                      # the leading coefficient given: trailing Nones only as zeros
            E.pop()
        coef = np.array([np.zeros(50) if e is None else e for e in E])          # (n+1, 50)
        want = sum(coef[n] * x ** n for n in range(len(coef)))
        slope = sum(n * coef[n] * x ** (n - 1) for n in range(1, len(coef))) if len(coef) > 1 else np.zeros(50)
        kept = [None if e is None else e.copy() for e in E]
        v, d = _value_slope(E, x)
        np.testing.assert_allclose(v, want, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(d, slope, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(_value(E, x), want, rtol=1e-12, atol=1e-12)
        for e, k in zip(E, kept):                 # the coefficients are read, never written
            assert (e is None) == (k is None) and (e is None or np.array_equal(e, k))
    # trailing zero coefficients (None past the last one given) are skipped
    E = [np.full(3, 2.0), np.full(3, 3.0), None]
    v, d = _value_slope(E, np.array([0.0, 1.0, 2.0]))
    np.testing.assert_array_equal(v, [2.0, 5.0, 8.0])
    np.testing.assert_array_equal(d, [3.0, 3.0, 3.0])


def test_squared_chord_horner_never_returns_a_coefficient_row():
    # constant and linear polynomials too: value and slope are new arrays, so a caller working on
    # them in place (as the chord Newton does) cannot write into the coefficients
    from autorig.graph.nodes.ik_spline import _value, _value_slope

    x = np.array([0.5, 1.0, 2.0])
    for E in ([np.full(3, 2.0)], [np.full(3, 2.0), np.full(3, 3.0)], [None, np.full(3, 3.0)]):
        kept = [None if e is None else e.copy() for e in E]
        v, d = _value_slope(E, x)
        w = _value(E, x)
        for out in (v, d, w):
            assert not any(e is not None and np.shares_memory(out, e) for e in E)
            out += 100.0
        for e, k in zip(E, kept):
            assert (e is None) == (k is None) and (e is None or np.array_equal(e, k))
    v, d = _value_slope([np.full(3, 2.0), np.full(3, 3.0)], x)
    np.testing.assert_array_equal(v, 2.0 + 3.0 * x)
    np.testing.assert_array_equal(d, [3.0, 3.0, 3.0])


def test_power_basis_arc_length_of_cusps_and_a_point():
    # speeds that vanish (a cusp from a tripled CV, a curve collapsed to a point): finite, the
    # curveInfo quadrature's number, and ~0 for the point (its power coefficients: rounding)
    from autorig.math import nurbs

    cusp = np.array([[0.0, 0.0, 0.0], [1.0, 2.0, 0.0], [2.0, 0.0, 0.0], [2.0, 0.0, 0.0], [2.0, 0.0, 0.0],
                     [3.0, 1.0, 0.0], [4.0, 0.0, 1.0]])
    frames = np.stack([cusp, cusp * 2.0, np.zeros_like(cusp) + 5.0])              # the last: a point
    data = NurbsCurveData.uniform(frames, degree=3)
    length = PowerBasisCurve(data.cvs, data.knots, 3).arc_length()
    assert np.all(np.isfinite(length))
    ref = nurbs.arc_length(data.cvs, data.knots, 3)
    np.testing.assert_allclose(length[:2], ref[:2], rtol=1e-12)
    np.testing.assert_allclose(length[1], 2.0 * length[0], rtol=1e-12)          # lengths scale
    assert 0.0 <= length[2] < 1e-9
    # the speed vanishing exactly at a quadrature node (|dC/dt|² there rounds to ±1e-15: never
    # NaN): C'(t) = 2a(t₀ − t)/t₀ on one quadratic span, t₀ each node in turn
    from autorig.graph.nodes.ik_spline import _gauss_table

    t0 = _gauss_table(2, 8, 2)[1][1]
    a = np.random.default_rng(0).normal(size=(len(t0), 3))
    cvs = np.stack([np.zeros_like(a), a, a * (1.0 - (1.0 - t0) / t0)[:, None]], axis=1)
    data = NurbsCurveData.uniform(cvs, degree=2)
    length = PowerBasisCurve(data.cvs, data.knots, 2).arc_length()
    assert np.all(np.isfinite(length))
    # √(rounding) at the node, times its weight: ~1e-9 of the length
    np.testing.assert_allclose(length, nurbs.arc_length(data.cvs, data.knots, 2), rtol=1e-7)


def test_series_root_start_is_third_order():
    # the chord start from a joint: δ with |b₁δ + b₂δ² + b₃δ³| = L to third order in L, so its
    # relative error shrinks ~16× when L halves; roots from numpy's polynomial solver
    from autorig.graph.nodes.ik_spline import _series_root, _square_coefficients

    rng = np.random.default_rng(11)
    n = 40
    b = [None] + [rng.normal(size=(3, n)) for _ in range(3)]
    E = _square_coefficients(b)

    def exact(L):
        out = np.empty(n)
        for f in range(n):
            coef = [0.0 if e is None else e[f] for e in E]
            coef[0] -= L * L
            r = np.roots(coef[::-1])
            r = r[(np.abs(r.imag) < 1e-9) & (r.real > 0)].real
            out[f] = r.min()
        return out

    errors = [np.abs(_series_root(E, L) / exact(L) - 1.0) for L in (0.04, 0.02, 0.01)]
    assert np.max(errors[0]) < 1e-2
    for coarse, fine in zip(errors, errors[1:]):          # second order would give 8×
        assert 14.0 < np.median(coarse / fine) < 18.0
    # a line: exact
    line = _square_coefficients([None, b[1], None, None])
    np.testing.assert_allclose(_series_root(line[:3], 0.7), 0.7 / np.linalg.norm(b[1], axis=0), rtol=1e-15)


def _first_crossing_chain(cvs, degree, lengths, samples=6000):
    """Independent joint points ``(J, 3)`` on one frame's curve: walk a dense sample grid from
    each joint to the first sample at chord ≥ L, then bisect there, on the NURBS module's own
    evaluation; past the end the curve goes straight on along its end derivative."""
    data = NurbsCurveData.uniform(cvs, degree=degree)
    lo, hi = data.domain
    end_p, end_d = data.derivatives(np.array(hi), 1)

    def C(u):
        u = np.asarray(u, dtype=float)
        return data.point(np.minimum(u, hi)) + np.maximum(u - hi, 0.0)[..., None] * end_d

    reach = float(np.sum(lengths)) / max(np.linalg.norm(end_d), 1e-9) + 1.0
    grid = np.linspace(lo, hi + reach, samples)
    u, P = lo, C(lo)
    out = [P]
    for L in lengths:
        g = grid[grid > u]
        d = np.linalg.norm(C(g) - P, axis=-1)
        i = int(np.argmax(d >= L))
        a, b = (u if i == 0 else g[i - 1]), g[i]
        for _ in range(80):
            m = 0.5 * (a + b)
            if np.linalg.norm(C(m) - P) < L:
                a = m
            else:
                b = m
        u, P = b, C(b)
        out.append(P)
    return np.array(out)


def _framed_chain(cvs, degree, lengths):
    """The framed solve's joint points ``(F, J, 3)`` for bone lengths (floats or ``(F,)`` each)."""
    from autorig.graph.nodes.ik_spline import _chord_chain

    data = NurbsCurveData.uniform(cvs, degree=degree)
    model = PowerBasisCurve(data.cvs, data.knots, degree)
    pts = _chord_chain(model, np.full(len(cvs), model.lo), lengths)
    return np.moveaxis(np.array(pts), -1, 0)                                   # (F, J, 3)


@pytest.mark.parametrize("case", ["strongly curved", "shorter than the chain", "stretched", "collapsed span"])
def test_framed_chain_matches_a_dense_first_crossing_search(case):
    # the series start + Newton (and the span crossings) against an independent dense walk:
    # strongly curved curves (bones bending ~60° per bone), a curve shorter than the chain (the
    # last joints on the straight extension), per-frame stretched lengths, and a span that
    # collapses to a point (four coincident CVs: zero speed there)
    rng = np.random.default_rng(len(case))
    F, n_cv, J = 8, 8, 10
    length = {"shorter than the chain": 4.0}.get(case, 9.0)
    base = np.stack([np.linspace(0, length, n_cv), np.zeros(n_cv), np.zeros(n_cv)], -1)
    cvs = base + rng.normal(size=(F, n_cv, 3)) * (1.6 if case == "strongly curved" else 0.6)
    cvs[:, 0] = 0.0
    if case == "collapsed span":
        cvs[:, 3:7] = cvs[:, 3:4]
    if case == "stretched":
        lengths = [rng.uniform(0.5, 1.6, F) for _ in range(J - 1)]
        per_frame = np.array(lengths).T                                        # (F, J−1)
    else:
        lengths = [1.0] * (J - 1)
        per_frame = np.ones((F, J - 1))
    P = _framed_chain(cvs, 3, lengths)
    np.testing.assert_allclose(np.linalg.norm(np.diff(P, axis=1), axis=-1), per_frame, atol=1e-9, rtol=0)
    for f in range(F):
        np.testing.assert_allclose(P[f], _first_crossing_chain(cvs[f], 3, per_frame[f]), atol=1e-8)


def test_framed_chain_takes_the_first_of_two_crossings_within_a_span():
    # review case: from joint 5 the chord reaches the bone length going up at u ≈ 3.392 and again
    # at u ≈ 3.831 within one span; Newton from the series start converged to the later one (and
    # an earlier version to u ≈ 3.571). Frame 273 of 400 random frames, CV noise 0.8, seed 7,
    # with its neighbours batched alongside; checked against the independent dense walk
    rng = np.random.default_rng(7)
    base = np.stack([np.linspace(0, 7, 8), np.zeros(8), np.zeros(8)], -1)
    cvs = (base + rng.normal(size=(400, 8, 3)) * 0.8)[270:277]
    P = _framed_chain(cvs, 3, [1.0] * 6)
    for f in range(len(cvs)):
        np.testing.assert_allclose(P[f], _first_crossing_chain(cvs[f], 3, np.ones(6), samples=20000), atol=1e-8)


def test_bernstein_proof_of_a_short_chord_never_proves_a_crossing_away():
    from autorig.graph.nodes.ik_spline import _short_before

    rng = np.random.default_rng(3)
    n = 4000
    E = [rng.normal(size=n) * 0.1] + [rng.normal(size=n) for _ in range(6)]
    x = rng.uniform(0.0, 1.5, n)
    s = np.linspace(0.0, 1.0, 4001)[:, None] * x
    Q = sum(e * s ** k for k, e in enumerate(E))                               # brute force on a grid
    closed = _short_before(E, 1.0, x, closed=True)
    assert not (closed & ~(Q < 1.0).all(axis=0)).any()
    assert closed.sum() > 0.5 * (Q < 1.0).all(axis=0).sum()                  # and it proves most
    opened = _short_before(E, 1.0, x)
    assert not (opened & ~(Q[:-1] < 1.0).all(axis=0) & (Q[-1] <= 1.0)).any()
    assert not (opened & ~closed & (Q[-1] < 1.0)).any()


def _fast_and_general(translates, cvs, setup=None):
    """outRotate (F, bones, 3) of an ikSplineSolver on the animated curve ``cvs`` (F, n, 3) with
    rest ``translates``, twice: constant rest data (the framed fast path) and the same rest data
    animated (the general batched path). ``setup(g)`` sets whatever else the case needs."""
    frames = len(cvs)

    def solve(animated_rest):
        g = Graph()
        g.create_node("ikHandle", "k")
        g.set_attr("k.solver", "ikSplineSolver")
        for i, t in enumerate(translates):
            g.set_attr(f"k.joint[{i}].jointTranslate", np.tile(t, (frames, 1)) if animated_rest else t)
        g.set_attr("k.inCurve", NurbsCurveData.uniform(cvs, 3))
        if setup is not None:
            setup(g)
        plugs = [f"k.outRotate[{i}]" for i in range(len(translates) - 1)]
        out = g.evaluate(plugs)
        return np.stack([np.broadcast_to(np.asarray(out[p]), (frames, 3)) for p in plugs], 1)

    return solve(False), solve(True)


@pytest.mark.parametrize("zero_at", [3, 6])
def test_spline_zero_length_rest_bone_on_an_animated_curve(zero_at):
    # a zero rest bone (its joint on the previous one) on an animated curve crashed the framed
    # solve; it now matches the general batched path (forced by animated rest data)
    rng = np.random.default_rng(1)
    F, n = 6, 7
    cvs = np.stack([np.linspace(0, 7, 8), np.zeros(8), np.zeros(8)], -1) + rng.normal(size=(F, 8, 3)) * 0.3
    cvs[:, 0] = 0.0

    translates = [(0.0, 0.0, 0.0) if i in (0, zero_at) else (1.0, 0.0, 0.0) for i in range(n)]
    fast, general = _fast_and_general(translates, cvs)
    assert np.isfinite(fast).all()
    np.testing.assert_allclose(fast, general, atol=1e-6)     # degrees


def _short_on_samples(coef, x, closed):
    """The truth for a "chord short before x" proof, on 4001 samples of the chord
    ``Σ coef_m τᵐ`` over [0, x] (``coef_m (3, n)``, None for zero): (L, short (n,) bool).
    ``closed``: L = 1 and the chord below it on all of [0, x]. Open: the proofs assume x is a
    crossing, so L = |chord(x)| (x on its sphere) and the chord below it on [0, x)."""
    s = np.linspace(0.0, 1.0, 4001)[:, None] * x
    c = sum(cm[:, None, :] * s ** m for m, cm in enumerate(coef) if cm is not None)   # (3, S, n)
    d2 = np.einsum("ijk,ijk->jk", c, c)
    if closed:
        return 1.0, (d2 < 1.0).all(axis=0)
    return np.sqrt(d2[-1]), (d2[:-1] < d2[-1]).all(axis=0)


@pytest.mark.parametrize("closed", [False, True])
def test_cubic_hull_proof_of_a_short_chord_never_proves_a_crossing_away(closed):
    from autorig.graph.nodes.ik_spline import _short_before_cubic, _square_coefficients

    rng = np.random.default_rng(4)
    n = 4000
    b = [None] + [rng.normal(size=(3, n)) * (0.6 if m > 1 else 1.0) for m in (1, 2, 3)]
    E = _square_coefficients(b)
    x = rng.uniform(0.0, 1.5, n)
    L, truth = _short_on_samples(b, x, closed)
    proved = _short_before_cubic(b[2], E, L, x, closed)
    assert not (proved & ~truth).any()
    assert proved.sum() > 0.3 * truth.sum()


def _zero_bone_chain(g, translates, *, animated_frames=None):
    """ikSplineSolver chain of real joints (rest translates as given, jointOrient 0); with
    ``animated_frames`` the rest translates are set as animated (F, 3) values on the handle
    (the general batched path), else constants (the framed fast path)."""
    g.create_node("ikHandle", "ik")
    g.set_attr("ik.solver", "ikSplineSolver")
    joints = []
    for i, t in enumerate(translates):
        j = f"j{i}"
        g.create_node("joint", j)
        if i:
            g.parent(j, f"j{i - 1}")
        g.set_attr(f"{j}.translate", t)
        value = np.tile(t, (animated_frames, 1)) if animated_frames else t
        g.set_attr(f"ik.joint[{i}].jointTranslate", value)
        if i < len(translates) - 1:
            g.connect(f"ik.outRotate[{i}]", f"{j}.rotate")
        joints.append(j)
    g.connect("ik.outTranslate[0]", "j0.translate")
    return joints


@pytest.mark.parametrize("advanced", [False, True])
@pytest.mark.parametrize("zero", [[2], [4], [0], [0, 1]])
@pytest.mark.parametrize("animated_rest", [False, True])
def test_zero_length_rest_bone_twists_about_the_previous_bone(zero, advanced, animated_rest):
    """A zero-length rest bone has no direction: its joint takes the previous bone's and turns
    about it by roll + twist·fraction (with advanced twist: aims its up toward the world up
    about it); zero-length bones at the chain's start keep their rest orientations. On a
    straight animated curve along D every bone lies along D: the expected world frames are
    between(X, D) then the turn about D (advanced: [D, up ⟂ D, D × up]), from scipy."""
    from scipy.spatial.transform import Rotation

    F = 5
    rng = np.random.default_rng(8)
    D = rng.normal(size=(F, 3))
    D /= np.linalg.norm(D, axis=-1, keepdims=True)
    n = 6
    translates = [(0.0, 0.0, 0.0)] + [(0.0, 0.0, 0.0) if k in zero else (1.0, 0.0, 0.0) for k in range(n - 1)]
    rest = np.array([np.linalg.norm(t) for t in translates[1:]])            # bone k's rest length
    g = Graph()
    joints = _zero_bone_chain(g, translates, animated_frames=F if animated_rest else None)
    cvs = np.linspace(0.0, 8.0, 6)[None, :, None] * D[:, None, :]
    g.set_attr("ik.inCurve", NurbsCurveData.uniform(cvs, degree=3))
    roll, twist = 20.0, 60.0
    g.set_attr("ik.roll", roll)
    g.set_attr("ik.twist", twist)
    up = np.array([0.0, 0.3, 1.0])
    if advanced:
        g.set_attr("ik.dTwistControlEnable", True)
        g.set_attr("ik.dWorldUpType", "vector")
        g.set_attr("ik.dWorldUpVector", up)
    W = world(g, joints)                                                    # (F, J, 4, 4)
    x = np.array([1.0, 0.0, 0.0])
    axis = np.cross(x, D)
    between = Rotation.from_rotvec(axis / np.linalg.norm(axis, axis=-1, keepdims=True)
                                   * np.arccos(D @ x)[:, None]).as_matrix()  # (F, 3, 3)
    if advanced:
        up_perp = up - (D @ up)[:, None] * D
        up_perp /= np.linalg.norm(up_perp, axis=-1, keepdims=True)
        between = np.stack([D, up_perp, np.cross(D, up_perp)], -1)
    fraction = np.concatenate([[0.0], np.cumsum(rest)])[:-1] / rest.sum()
    leading = 0
    while leading in zero:
        leading += 1
    for k in range(n - 1):
        if k < leading:                                  # no bone before: the rest orientation
            np.testing.assert_allclose(W[:, k, :3, :3], np.tile(np.eye(3), (F, 1, 1)), atol=1e-9)
            continue
        turn = Rotation.from_rotvec(np.radians(roll + twist * fraction[k]) * x).as_matrix()
        np.testing.assert_allclose(W[:, k, :3, :3], between @ turn, atol=1e-7, err_msg=f"joint {k}")
    # and the joints lie on the curve's line at their rest distances
    dist = np.concatenate([[0.0], np.cumsum(rest)])
    np.testing.assert_allclose(W[..., :3, 3], dist[None, :, None] * D[:, None, :], atol=1e-8)


@pytest.mark.parametrize("up_type", [None, "objectRotationUpStartEnd", "vectorStartEnd", "objectUpStartEnd",
                                     "vector", "relative"])
@pytest.mark.parametrize("zero", [[3], [1], [1, 2], [6], [2, 3]])
def test_zero_length_rest_bone_fast_path_matches_general_path(zero, up_type):
    # the framed fast path (constant rest data) against the general batched path (the same rest
    # data animated) on a wavy curve, with roll, twist and jointOrients, with and without
    # advanced twist: zero-length rest bones anywhere in the chain
    rng = np.random.default_rng(11)
    F, n = 40, 7
    cvs = np.stack([np.linspace(0, 9, 6), np.zeros(6), np.zeros(6)], -1) + rng.normal(size=(F, 6, 3)) * 0.7
    cvs[:, 0] = 0.0
    up = np.tile(np.eye(4), (F, 1, 1))
    up[:, :3, :3] = np.linalg.qr(rng.normal(size=(F, 3, 3)))[0]
    up[:, :3, 3] = rng.normal(size=(F, 3)) * 5.0

    def setup(g):
        for i in range(n):
            g.set_attr(f"k.joint[{i}].jointOrient", (5.0 * i, 10.0, 0.0))
        g.set_attr("k.twist", 30.0)
        g.set_attr("k.roll", 10.0)
        if up_type is not None:
            g.set_attr("k.dTwistControlEnable", True)
            g.set_attr("k.dWorldUpType", up_type)
            g.set_attr("k.dWorldUpMatrix", up)
            g.set_attr("k.dWorldUpMatrixEnd", up[::-1].copy())
            g.set_attr("k.dWorldUpVector", (0.2, 1.0, 0.1))
            g.set_attr("k.dWorldUpVectorEnd", (0.0, 0.3, 1.0))

    translates = [(0.0, 0.0, 0.0) if i == 0 or i in zero else (1.2, 0.1 * (i % 3), 0.0) for i in range(n)]
    fast, general = _fast_and_general(translates, cvs, setup)
    assert np.isfinite(fast).all()
    np.testing.assert_allclose(fast, general, atol=1e-7)     # degrees


@pytest.mark.parametrize("closed", [False, True])
def test_span_hull_proof_of_a_short_chord_from_a_point_never_proves_a_crossing_away(closed):
    # the chord from a point to a cubic span, |Σ w_m τᵐ| with w₀ ≠ 0 (the span's start seen from
    # the previous joint): what the hull test (with its Bernstein fallback) proves short before x
    # is short on a dense sampling of the chord itself
    from autorig.graph.nodes.ik_spline import _short_from_point, _square_coefficients

    rng = np.random.default_rng(6)
    n = 4000
    w = [rng.normal(size=(3, n)) * 0.4] + [rng.normal(size=(3, n)) * (0.6 if m > 1 else 1.0) for m in (1, 2, 3)]
    E = _square_coefficients(w)
    x = rng.uniform(0.0, 1.2, n)
    L, truth = _short_on_samples(w, x, closed)
    proved = _short_from_point(w, E, L, x, closed)
    assert not (proved & ~truth).any()
    assert proved.sum() > 0.3 * truth.sum()


def test_joints_stay_on_the_curve_where_it_only_grazes_the_bone_length():
    """A zig-zag degree-5 curve whose chord from the root rises just past bone 0's length and
    falls back (two close crossings, a slope near zero between): Newton's "close enough" on
    |chord − L| comes while the root is still a long step away. The joints must still lie on the
    curve (to ~1e-8, by a bounded 1-D minimization of the distance, independent of the solver);
    the old stopping rule left them 1e-6 to 3e-6 off."""
    from scipy.optimize import minimize_scalar

    from autorig.math import nurbs

    rng = np.random.default_rng(501)
    frames, n = 60, int(rng.integers(5, 14))
    zigzag = np.where(np.arange(n) % 2, 3.0, 0.0) + 0.2 * np.arange(n)
    cvs = np.stack([zigzag, np.linspace(0, 1, n), np.zeros(n)], -1)[None] + rng.normal(size=(frames, n, 3)) * 0.3
    curve = NurbsCurveData.uniform(cvs, degree=5)
    lengths = rng.uniform(0.2, 4.0, int(rng.integers(3, 10)) - 1)
    g = Graph()
    joints = build_spline_chain(g, len(lengths) + 1, lengths)
    g.set_attr("ik.inCurve", curve)
    points = world(g, joints)[..., :3, 3]        # (F, joints, 3)
    frame = 17                                   # the grazing frame
    lo, hi = curve.domain
    u = np.linspace(lo, hi, 200001)
    dense = nurbs.curve_point(curve.cvs[frame], curve.knots, 5, u)
    for j in (1, 2, 3):
        p = points[frame, j]
        k = int(np.argmin(np.linalg.norm(dense - p, axis=-1)))
        dist = minimize_scalar(
            lambda x: np.linalg.norm(nurbs.curve_point(curve.cvs[frame], curve.knots, 5, np.array([x]))[0] - p),
            bounds=(u[max(k - 1, 0)], u[min(k + 1, len(u) - 1)]), method="bounded", options={"xatol": 1e-14}).fun
        assert dist < 1e-7, (j, dist)


@pytest.mark.parametrize("axis", ["closestY", "positiveY", "negativeY"])
def test_advanced_twist_up_axis_along_the_bone_aims_the_fallback_axis_at_the_up(axis):
    """An up axis along a joint's rest bone axis cannot turn toward the up: the joint's
    frame_from_axes fallback perpendicular (rest bones along local Y here: local -X) is aimed
    at the up's part ⟂ the bone instead, with a plus sign for every up axis type (a closest
    type's sign, from the transported frame's axis along the bone, would be rounding's). The
    framed fast path flipped such joints by 180° on about half the frames against the
    general path; both must now put the fallback axis on the up's side, on every frame."""
    from autorig.math import frame_from_axes

    rng = np.random.default_rng(12)
    F, n = 40, 6
    cvs = np.stack([np.zeros(6), np.linspace(0, 8, 6), np.zeros(6)], -1) + rng.normal(size=(F, 6, 3)) * 0.5
    cvs[:, 0] = 0.0
    up = rng.normal(size=(F, 3))
    translates = [(0.0, 0.0, 0.0)] + [(0.0, 1.3, 0.0)] * (n - 1)           # every bone along local +Y

    def setup(g):
        g.set_attr("k.dTwistControlEnable", True)
        g.set_attr("k.dWorldUpType", "vector")
        g.set_attr("k.dWorldUpVector", up)
        g.set_attr("k.dWorldUpAxis", axis)

    fast, general = _fast_and_general(translates, cvs, setup)
    fallback = frame_from_axes(np.array([0.0, 1.0, 0.0]), np.zeros(3))[:, 1]  # the local axis aimed at the up
    g = Graph()
    joints = _zero_bone_chain(g, translates)
    g.set_attr("ik.inCurve", NurbsCurveData.uniform(cvs, 3))
    for attr, value in (("dTwistControlEnable", True), ("dWorldUpType", "vector"), ("dWorldUpVector", up),
                        ("dWorldUpAxis", axis)):
        g.set_attr(f"ik.{attr}", value)
    W = world(g, joints)[:, :-1, :3, :3]                                    # (F, bones, 3, 3)
    bone = W[..., :, 1]                                                     # each joint's bone direction
    up_perp = up[:, None, :] - np.einsum("fki,fi->fk", bone, up)[..., None] * bone
    aimed = np.einsum("fkij,j->fki", W, fallback)
    assert np.all(np.einsum("fki,fki->fk", aimed, up_perp) > 0.99 * np.linalg.norm(up_perp, axis=-1))
    np.testing.assert_allclose(fast, general, atol=1e-7)     # degrees


def test_constant_quaternion_products_keep_the_zero_skipping_products_bits():
    """The orientation pass multiplies constant quaternions (rest steps, twists, jointOrient) as
    tuples of floats in plain arithmetic, and animated ones skipping constant zero factors:
    on constants both must give the same bits wherever a component is nonzero (a zero's sign
    is read by nothing), on sparse rest data (0, ±1, ±0.0 components) as on dense; and the
    constant 4×4 sandwich built from them is the Hamilton product ``left ⊗ q ⊗ right``."""
    from autorig.graph.nodes.ik_spline import _ps, _qmul, _sandwich_matrix
    from autorig.math import quat_multiply

    def skipping(a, b):                      # the zero-skipping sums, term by term
        ax, ay, az, aw = a
        bx, by, bz, bw = b
        return (_ps(((aw, bx), (ax, bw), (ay, bz)), ((az, by),)), _ps(((aw, by), (ay, bw), (az, bx)), ((ax, bz),)),
                _ps(((aw, bz), (az, bw), (ax, by)), ((ay, bx),)), _ps(((aw, bw),), ((ax, bx), (ay, by), (az, bz))))

    rng = np.random.default_rng(21)
    sparse = np.array([0.0, -0.0, 1.0, -1.0, 0.5, np.sqrt(0.5)])

    def quat():
        q = rng.normal(size=4)
        pick = rng.random(4) < 0.5
        q[pick] = rng.choice(sparse, size=int(pick.sum()))
        return tuple(float(c) for c in q)

    zeros = 0
    for _ in range(4000):
        a, b = quat(), quat()
        got, want = _qmul(a, b), skipping(a, b)
        for g_c, w_c in zip(got, want):
            assert isinstance(g_c, float)
            if w_c == 0.0:
                zeros += 1
                assert g_c == 0.0
            else:
                assert np.float64(g_c).tobytes() == np.float64(w_c).tobytes()
    assert zeros > 100                          # the sparse case was exercised
    for _ in range(50):
        left, right = quat(), quat()
        q = rng.normal(size=4)
        want = quat_multiply(np.array(left), quat_multiply(q, np.array(right)))
        np.testing.assert_allclose(_sandwich_matrix(left, right) @ q, want, atol=1e-14)


@pytest.mark.parametrize("axis", ["positiveY", "negativeZ", "closestY"])
@pytest.mark.parametrize("roll, twist", [(10.0, 30.0), (-170.0, 350.0)])
def test_constant_twist_turns_the_interpolated_up_as_the_general_path(axis, roll, twist):
    """With advanced twist between a start and an end up, the fast path adds a constant roll /
    twist to each joint's turn of the up about its bone (the twist is about the joint's local
    bone axis, the first column of its local frame) instead of multiplying the frame by the
    twist's matrix; a straight +X chain with the +Y up axis then needs no product at all. The
    closest type keeps the product (its sign is read from the untwisted up). Turns past ±180°
    (roll −170, twist 350) included. Against the general batched path, which multiplies the
    twist quaternions."""
    rng = np.random.default_rng(21)
    F, n = 40, 7
    cvs = np.stack([np.linspace(0, 9, 6), np.zeros(6), np.zeros(6)], -1) + rng.normal(size=(F, 6, 3)) * 0.7
    cvs[:, 0] = 0.0
    up, up_end = np.tile(np.eye(4), (F, 1, 1)), np.tile(np.eye(4), (F, 1, 1))
    up[:, :3, :3] = np.linalg.qr(rng.normal(size=(F, 3, 3)))[0]
    up_end[:, :3, :3] = np.linalg.qr(rng.normal(size=(F, 3, 3)))[0]
    translates = [(0.0, 0.0, 0.0)] + [(1.2, 0.0, 0.0)] * (n - 1)

    def setup(g):
        for attr, value in (("twist", twist), ("roll", roll), ("dTwistControlEnable", True),
                            ("dWorldUpType", "objectRotationUpStartEnd"), ("dWorldUpMatrix", up),
                            ("dWorldUpMatrixEnd", up_end), ("dWorldUpAxis", axis)):
            g.set_attr(f"k.{attr}", value)

    fast, general = _fast_and_general(translates, cvs, setup)
    np.testing.assert_allclose(fast, general, atol=1e-7)     # degrees
