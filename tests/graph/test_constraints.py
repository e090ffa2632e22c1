"""Constraint nodes, checked against independent constructions (rigging-math §2, thesis 3.3).

Independent means: expected values come from real transforms/joints in the graph (Maya's
documented products), from scipy's Rotation/Slerp, or from hand-derived numbers, never
from the constraint module's own helpers.
"""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from autorig.graph import Graph
from autorig.graph.nodes.constraints import parent_offset, point_offset, rotation_offset, scale_offset

ORDERS = ["xyz", "yzx", "zxy", "xzy", "yxz", "zyx"]


def rot_y(deg):
    return Rotation.from_euler("y", np.asarray(deg)[..., None], degrees=True).as_matrix()


def world(g, node, frames=None):
    out = g.evaluate([f"{node}.worldMatrix"])[f"{node}.worldMatrix"]
    return np.asarray(out)


def random_matrix(rng, scale=False):
    m = np.eye(4)
    m[:3, :3] = Rotation.random(random_state=rng).as_matrix()
    if scale:
        m[:3, :3] = m[:3, :3] * rng.uniform(0.5, 2.0)
    m[:3, 3] = rng.normal(size=3) * 3
    return m


def make_parent(g, name, rng, scale=False):
    g.create_node("transform", name)
    g.set_attr(f"{name}.translate", rng.normal(size=3) * 3)
    g.set_attr(f"{name}.rotate", rng.uniform(-180, 180, 3))
    if scale:
        g.set_attr(f"{name}.scale", np.full(3, rng.uniform(0.5, 2.0)))
    return name


def rotation_angle_between(a, b):
    """Angle (deg) of the rotation taking a to b, (..., 3, 3)."""
    r = np.swapaxes(a, -1, -2) @ b
    c = np.clip((np.trace(r, axis1=-2, axis2=-1) - 1) / 2, -1, 1)
    return np.degrees(np.arccos(c))


def unit_rot(m):
    """Rotation part of a uniformly scaled matrix."""
    m3 = np.asarray(m)[..., :3, :3]
    return m3 / np.linalg.norm(m3[..., :, 0], axis=-1)[..., None, None]


# =============================================================================== aim

def build_aim(g, rng, wut, frames=64):
    """Constrained transform under a random parent, an animated target, up object."""
    make_parent(g, "par", rng)
    g.create_node("transform", "c")
    g.parent("c", "par")
    g.set_attr("c.translate", rng.normal(size=(frames, 3)))
    g.set_attr("c.rotateOrder", ORDERS[rng.integers(6)])
    g.create_node("transform", "tgt")
    g.set_attr("tgt.translate", rng.normal(size=(frames, 3)) * 4)
    g.create_node("transform", "upobj")
    g.set_attr("upobj.translate", rng.normal(size=(frames, 3)) * 4)
    g.set_attr("upobj.rotate", rng.uniform(-180, 180, (frames, 3)))
    g.create_node("aimConstraint", "ac")
    g.connect("tgt.translate", "ac.target[0].targetTranslate")
    g.connect("tgt.parentMatrix", "ac.target[0].targetParentMatrix")
    g.connect("c.translate", "ac.constraintTranslate")
    g.connect("c.parentInverseMatrix", "ac.constraintParentInverseMatrix")
    g.connect("c.rotateOrder", "ac.constraintRotateOrder")
    g.connect("upobj.worldMatrix", "ac.worldUpMatrix")
    g.connect("ac.constraintRotate", "c.rotate")
    aim = rng.normal(size=3)
    up = rng.normal(size=3)
    wuv = rng.normal(size=3)
    g.set_attr("ac.aimVector", aim)
    g.set_attr("ac.upVector", up)
    g.set_attr("ac.worldUpVector", wuv)
    g.set_attr("ac.worldUpType", wut)
    return aim, up, wuv


@pytest.mark.parametrize("wut", ["scene", "object", "objectrotation", "vector", "none"])
def test_aim_frame_orthonormal_and_aims_at_target(wut):
    rng = np.random.default_rng(["scene", "object", "objectrotation", "vector", "none"].index(wut) + 10)
    g = Graph()
    aim, up, wuv = build_aim(g, rng, wut)
    out = g.evaluate(["c.worldMatrix", "tgt.worldMatrix", "upobj.worldMatrix"])
    W, T, U = out["c.worldMatrix"], out["tgt.worldMatrix"], out["upobj.worldMatrix"]
    R = W[:, :3, :3]
    assert np.all(np.isfinite(R))
    np.testing.assert_allclose(R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    a_world = R @ (aim / np.linalg.norm(aim))
    to_target = T[:, :3, 3] - W[:, :3, 3]
    to_target /= np.linalg.norm(to_target, axis=-1, keepdims=True)
    np.testing.assert_allclose(a_world, to_target, atol=1e-10)
    # the up axis (orthogonalized against the aim axis) points toward the world up's perpendicular part
    a_hat = aim / np.linalg.norm(aim)
    up_perp = up - up.dot(a_hat) * a_hat
    up_world = R @ (up_perp / np.linalg.norm(up_perp))
    if wut == "none":
        # minimal rotation: rotation angle equals the angle between the aim axis and the aim direction
        ang = np.degrees(np.arccos(np.clip((np.trace(R, axis1=1, axis2=2) - 1) / 2, -1, 1)))
        expected = np.degrees(np.arccos(np.clip(to_target @ a_hat, -1, 1)))
        np.testing.assert_allclose(ang, expected, atol=1e-7)
        return
    u = {"scene": np.broadcast_to([0.0, 1.0, 0.0], to_target.shape),
         "object": U[:, :3, 3] - W[:, :3, 3],
         "objectrotation": U[:, :3, :3] @ wuv,
         "vector": np.broadcast_to(wuv, to_target.shape)}[wut]
    u_perp = u - np.sum(u * to_target, -1, keepdims=True) * to_target
    u_perp /= np.linalg.norm(u_perp, axis=-1, keepdims=True)
    np.testing.assert_allclose(up_world, u_perp, atol=1e-9)


def test_aim_parallel_to_up_is_finite_and_documented():
    # aim straight up the world up: no previous frame → up axis falls back to world X
    g = Graph()
    g.create_node("transform", "c")
    g.create_node("aimConstraint", "ac")
    g.set_attr("ac.target[0].targetTranslate", (0.0, 5.0, 0.0))
    g.set_attr("ac.worldUpType", "scene")
    g.connect("ac.constraintRotate", "c.rotate")
    R = np.asarray(g.get_attr("c.worldMatrix"))[:3, :3]
    assert np.all(np.isfinite(R))
    np.testing.assert_allclose(R @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(R @ [0, 1, 0], [1, 0, 0], atol=1e-12)
    # target at the pivot (zero aim): rest orientation, finite
    g.set_attr("ac.target[0].targetTranslate", (0.0, 0.0, 0.0))
    np.testing.assert_allclose(np.asarray(g.get_attr("c.worldMatrix"))[:3, :3], np.eye(3), atol=1e-12)


def test_aim_parallel_reuses_last_good_up_across_chunks():
    # the target swings over the top (through +Y) in the XY... with a tilt, so the up is
    # defined before and after; at the exact top frame the previous frame's up is kept.
    F = 101
    ang = np.linspace(-0.5, 0.5, F)
    ang[50] = 0.0
    g = Graph()
    g.create_node("transform", "c")
    g.create_node("aimConstraint", "ac")
    g.set_attr("ac.target[0].targetTranslate", np.stack([np.sin(ang), np.cos(ang), 0.3 * np.sin(ang)], -1))
    g.set_attr("ac.worldUpType", "scene")
    g.connect("ac.constraintRotate", "c.rotate")
    for chunk in (7, 4096):
        R = g.evaluate(["c.worldMatrix"], chunk_size=chunk)["c.worldMatrix"][:, :3, :3]
        assert np.all(np.isfinite(R))
        np.testing.assert_allclose(R[50] @ [1, 0, 0], [0, 1, 0], atol=1e-12)
        # continuity: the degenerate frame's frame is as close to its neighbour as the neighbours are
        steps = rotation_angle_between(R[:-1], R[1:])
        assert steps[49] < 3 * np.median(steps)


# =============================================================================== parent

def test_parent_constraint_one_target_equals_real_parenting():
    rng = np.random.default_rng(3)
    F = 50
    g = Graph()
    make_parent(g, "tpar", rng)
    g.create_node("transform", "t")
    g.parent("t", "tpar")
    g.set_attr("t.rotateOrder", "yzx")
    # the real child
    g.create_node("transform", "child")
    g.parent("child", "t")
    g.set_attr("child.translate", rng.normal(size=3))
    g.set_attr("child.rotate", rng.uniform(-90, 90, 3))
    # the constrained joint under its own parent
    make_parent(g, "cpar", rng)
    g.create_node("joint", "c")
    g.parent("c", "cpar")
    g.set_attr("c.jointOrient", rng.uniform(-60, 60, 3))
    g.set_attr("c.rotateOrder", "zxy")
    # rest: c placed where the child is, via its translate/rotate (computed from world matrices)
    rest_child = np.asarray(g.get_attr("child.worldMatrix"))
    rest_target = np.asarray(g.get_attr("t.worldMatrix"))
    off_t, off_r = parent_offset(rest_target, rest_child)
    g.create_node("parentConstraint", "pc")
    for a, b in [("translate", "targetTranslate"), ("rotate", "targetRotate"), ("rotateOrder", "targetRotateOrder"),
                 ("rotatePivot", "targetRotatePivot"), ("rotatePivotTranslate", "targetRotateTranslate"),
                 ("scale", "targetScale"), ("parentMatrix", "targetParentMatrix")]:
        g.connect(f"t.{a}", f"pc.target[0].{b}")
    g.set_attr("pc.target[0].targetOffsetTranslate", off_t)
    g.set_attr("pc.target[0].targetOffsetRotate", np.degrees(off_r))
    g.connect("c.parentInverseMatrix", "pc.constraintParentInverseMatrix")
    g.connect("c.rotateOrder", "pc.constraintRotateOrder")
    g.connect("c.jointOrient", "pc.constraintJointOrient")
    g.connect("pc.constraintTranslate", "c.translate")
    g.connect("pc.constraintRotate", "c.rotate")
    # random target motion (the target's own channels and its parent)
    out = g.evaluate(["c.worldMatrix", "child.worldMatrix"], inputs={
        "t.translate": rng.normal(size=(F, 3)) * 2,
        "t.rotate": rng.uniform(-180, 180, (F, 3)),
        "tpar.rotate": rng.uniform(-180, 180, (F, 3)),
        "cpar.translate": rng.normal(size=(F, 3)),
        "cpar.rotate": rng.uniform(-180, 180, (F, 3)),
    })
    np.testing.assert_allclose(out["c.worldMatrix"], out["child.worldMatrix"], atol=1e-9)


def test_parent_constraint_rotating_target_orbits_child():
    # thesis 3.3.2: a constrained object away from the target moves when the target rotates
    g = Graph()
    g.create_node("parentConstraint", "pc")
    g.set_attr("pc.target[0].targetOffsetTranslate", (2.0, 0.0, 0.0))
    g.set_attr("pc.target[0].targetRotate", (0.0, 0.0, 90.0))
    np.testing.assert_allclose(g.get_attr("pc.constraintTranslate"), [0.0, 2.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(g.get_attr("pc.constraintRotate"), [0.0, 0.0, 90.0], atol=1e-9)


def test_parent_constraint_two_targets_blend():
    g = Graph()
    g.create_node("parentConstraint", "pc")
    g.set_attr("pc.target[0].targetTranslate", (0.0, 0.0, 0.0))
    g.set_attr("pc.target[1].targetTranslate", (4.0, 0.0, 0.0))
    g.set_attr("pc.target[1].targetRotate", (0.0, 90.0, 0.0))
    g.set_attr("pc.target[0].targetWeight", 3.0)
    g.set_attr("pc.target[1].targetWeight", 1.0)
    np.testing.assert_allclose(g.get_attr("pc.constraintTranslate"), [1.0, 0.0, 0.0], atol=1e-12)
    # two rotations, weights 3:1 → a quarter of the way along the arc (average = normalized sum:
    # for two quaternions that is the slerp at the angle whose sines are in ratio 1:3)
    q0, q1 = np.array([0, 0, 0, 1.0]), Rotation.from_euler("y", 90, degrees=True).as_quat()
    q = 3 * q0 + q1
    expected = Rotation.from_quat(q / np.linalg.norm(q)).as_euler("xyz", degrees=True)
    np.testing.assert_allclose(g.get_attr("pc.constraintRotate"), expected, atol=1e-9)


# =============================================================================== orient

@pytest.mark.parametrize("interp", ["average", "shortest", "noFlip"])
def test_orient_50_50_is_slerp_midpoint(interp):
    rng = np.random.default_rng(5)
    F = 40
    ra = Rotation.random(F, random_state=rng)
    rb = Rotation.random(F, random_state=rng)
    g = Graph()
    g.create_node("transform", "c")
    g.create_node("orientConstraint", "oc")
    g.set_attr("oc.target[0].targetRotate", ra.as_euler("xyz", degrees=True))
    g.set_attr("oc.target[1].targetRotate", rb.as_euler("xyz", degrees=True))
    g.set_attr("oc.interpType", interp)
    g.connect("oc.constraintRotate", "c.rotate")
    R = g.evaluate(["c.worldMatrix"])["c.worldMatrix"][:, :3, :3]
    mids = np.stack([Slerp([0, 1], Rotation.concatenate([ra[i], rb[i]]))([0.5]).as_matrix()[0] for i in range(F)])
    if interp == "noFlip":
        # noFlip keeps continuity instead of the short arc; at frame 0 it starts on the short arc
        np.testing.assert_allclose(R[0], mids[0], atol=1e-9)
        return
    np.testing.assert_allclose(R, mids, atol=1e-9)


def test_orient_flip_numbers_shortest():
    g = Graph()
    g.create_node("orientConstraint", "oc")
    g.set_attr("oc.target[0].targetRotate", (0.0, 0.0, 0.0))
    g.set_attr("oc.target[1].targetRotate", (0.0, 170.0, 0.0))
    g.set_attr("oc.interpType", "shortest")
    np.testing.assert_allclose(g.get_attr("oc.constraintRotate"), [0.0, 85.0, 0.0], atol=1e-9)
    g.set_attr("oc.target[1].targetRotate", (0.0, 190.0, 0.0))
    np.testing.assert_allclose(g.get_attr("oc.constraintRotate"), [0.0, -85.0, 0.0], atol=1e-9)
    g.set_attr("oc.interpType", "average")
    np.testing.assert_allclose(g.get_attr("oc.constraintRotate"), [0.0, -85.0, 0.0], atol=1e-9)
    g.set_attr("oc.interpType", "longest")
    r = Rotation.from_euler("xyz", g.get_attr("oc.constraintRotate"), degrees=True).as_matrix()
    np.testing.assert_allclose(r, rot_y(95.0), atol=1e-9)   # the long way round: +190° / 2


@pytest.mark.parametrize("chunk", [4096, 16, 1])
def test_orient_no_flip_over_animated_sweep(chunk):
    F = 72
    sweep = np.linspace(0.0, 355.0, F)
    g = Graph()
    g.create_node("transform", "c")
    g.create_node("orientConstraint", "oc")
    g.set_attr("oc.target[0].targetRotate", (0.0, 0.0, 0.0))
    g.set_attr("oc.target[1].targetRotate", np.stack([np.zeros(F), sweep, np.zeros(F)], -1))
    g.connect("oc.constraintRotate", "c.rotate")
    g.set_attr("oc.interpType", "shortest")
    R = g.evaluate(["c.worldMatrix"], chunk_size=chunk)["c.worldMatrix"][:, :3, :3]
    steps = rotation_angle_between(R[:-1], R[1:])
    assert steps.max() > 170.0        # shortest flips once the difference passes 180°
    g.set_attr("oc.interpType", "noFlip")
    R = g.evaluate(["c.worldMatrix"], chunk_size=chunk)["c.worldMatrix"][:, :3, :3]
    steps = rotation_angle_between(R[:-1], R[1:])
    np.testing.assert_allclose(steps, 2.5, atol=1e-7)   # half of each 5° step, never a jump
    np.testing.assert_allclose(R, rot_y(sweep / 2.0), atol=1e-9)
    # exactly opposite (a full 360° relative turn at 50/50): finite, holds the previous result
    g.set_attr("oc.target[1].targetRotate", np.stack([np.zeros(F + 1), np.append(sweep, 360.0), np.zeros(F + 1)], -1))
    R = g.evaluate(["c.worldMatrix"], chunk_size=chunk)["c.worldMatrix"][:, :3, :3]
    assert np.all(np.isfinite(R))
    np.testing.assert_allclose(R[-1], R[-2], atol=1e-9)


def test_orient_weights_zero_keep_rest_and_joint_orient():
    g = Graph()
    g.create_node("joint", "c")
    g.set_attr("c.jointOrient", (0.0, 0.0, 30.0))
    g.create_node("orientConstraint", "oc")
    g.set_attr("oc.target[0].targetRotate", (0.0, 0.0, 50.0))
    g.connect("c.jointOrient", "oc.constraintJointOrient")
    g.connect("oc.constraintRotate", "c.rotate")
    g.set_attr("oc.restRotate", (1.0, 2.0, 3.0))
    # joint: world = JO @ R → R = 20° so JO·R is 50°
    np.testing.assert_allclose(g.get_attr("c.rotate"), [0.0, 0.0, 20.0], atol=1e-9)
    g.set_attr("oc.target[0].targetWeight", 0.0)
    np.testing.assert_allclose(g.get_attr("c.rotate"), [1.0, 2.0, 3.0], atol=1e-12)


def test_orient_maintain_offset_and_rotate_axis():
    rng = np.random.default_rng(11)
    g = Graph()
    make_parent(g, "cpar", rng)
    g.create_node("transform", "c")
    g.parent("c", "cpar")
    g.set_attr("c.rotate", rng.uniform(-90, 90, 3))
    g.set_attr("c.rotateAxis", rng.uniform(-30, 30, 3))
    g.set_attr("c.rotateOrder", "yxz")
    g.create_node("transform", "t")
    g.set_attr("t.rotate", rng.uniform(-90, 90, 3))
    rest_c = np.asarray(g.get_attr("c.worldMatrix"))
    rest_t = np.asarray(g.get_attr("t.worldMatrix"))
    g.create_node("orientConstraint", "oc")
    g.connect("t.rotate", "oc.target[0].targetRotate")
    g.connect("c.parentInverseMatrix", "oc.constraintParentInverseMatrix")
    g.connect("c.rotateOrder", "oc.constraintRotateOrder")
    g.connect("c.rotateAxis", "oc.constraintRotateAxis")
    g.set_attr("oc.offset", np.degrees(rotation_offset(rest_t, rest_c)))
    g.connect("oc.constraintRotate", "c.rotate")
    # at rest nothing moves
    np.testing.assert_allclose(np.asarray(g.get_attr("c.worldMatrix"))[:3, :3], rest_c[:3, :3], atol=1e-9)
    # rotating the target by Q (world) rotates the constrained object by the same Q
    q = Rotation.random(random_state=rng).as_matrix()
    new_t = q @ rest_t[:3, :3]
    g.set_attr("t.rotate", Rotation.from_matrix(new_t).as_euler("ZYX", degrees=True)[::-1])
    np.testing.assert_allclose(np.asarray(g.get_attr("c.worldMatrix"))[:3, :3], q @ rest_c[:3, :3], atol=1e-9)


# =============================================================================== point / scale

def test_point_constraint_weighted_pivots_and_offset():
    rng = np.random.default_rng(7)
    g = Graph()
    make_parent(g, "cpar", rng, scale=True)
    g.create_node("transform", "c")
    g.parent("c", "cpar")
    g.set_attr("c.rotatePivot", (0.5, 0.0, 0.0))
    g.set_attr("c.rotate", (0, 0, 40))
    g.create_node("pointConstraint", "pc")
    pivots = []
    for i, w in enumerate((1.0, 3.0)):
        t = f"t{i}"
        make_parent(g, f"{t}par", rng)
        g.create_node("transform", t)
        g.parent(t, f"{t}par")
        g.set_attr(f"{t}.translate", rng.normal(size=3))
        g.set_attr(f"{t}.rotatePivot", rng.normal(size=3))
        g.set_attr(f"{t}.rotate", rng.uniform(-90, 90, 3))
        for a, b in [("translate", "targetTranslate"), ("rotatePivot", "targetRotatePivot"),
                     ("rotatePivotTranslate", "targetRotateTranslate"), ("parentMatrix", "targetParentMatrix")]:
            g.connect(f"{t}.{a}", f"pc.target[{i}].{b}")
        g.set_attr(f"pc.target[{i}].targetWeight", w)
        W = np.asarray(g.get_attr(f"{t}.worldMatrix"))
        pivots.append(W[:3, :3] @ g.get_attr(f"{t}.rotatePivot") + W[:3, 3])
    g.connect("c.parentInverseMatrix", "pc.constraintParentInverseMatrix")
    g.connect("c.rotatePivot", "pc.constraintRotatePivot")
    g.connect("c.rotatePivotTranslate", "pc.constraintRotateTranslate")
    g.connect("pc.constraintTranslate", "c.translate")
    expected = 0.25 * pivots[0] + 0.75 * pivots[1]
    Wc = np.asarray(g.get_attr("c.worldMatrix"))
    np.testing.assert_allclose(Wc[:3, :3] @ [0.5, 0, 0] + Wc[:3, 3], expected, atol=1e-9)
    # an offset is added in the parent space
    g.set_attr("pc.offset", (1.0, 0.0, 0.0))
    Wp = np.asarray(g.get_attr("cpar.worldMatrix"))
    Wc = np.asarray(g.get_attr("c.worldMatrix"))
    np.testing.assert_allclose(Wc[:3, :3] @ [0.5, 0, 0] + Wc[:3, 3], expected + Wp[:3, 0], atol=1e-9)


def test_point_offset_helper_keeps_rest():
    tp = np.array([[1.0, 2.0, 3.0], [3.0, 2.0, 1.0]])
    off = point_offset(tp, [1.0, 1.0], [0.0, 0.0, 0.0])
    np.testing.assert_allclose(off, [-2.0, -2.0, -2.0])
    np.testing.assert_allclose(scale_offset([[2.0, 2.0, 2.0]], [1.0], [1.0, 4.0, 0.5]), [0.5, 2.0, 0.25])


def test_scale_constraint_inherits_hierarchy_scale():
    # thesis 3.3.4 / figure 11: inherited scale counts
    g = Graph()
    g.create_node("transform", "tp")
    g.set_attr("tp.scale", (2.0, 2.0, 2.0))
    g.create_node("transform", "t")
    g.parent("t", "tp")
    g.set_attr("t.scale", (1.0, 1.5, 3.0))
    g.create_node("transform", "cp")
    g.set_attr("cp.scale", (0.5, 0.5, 0.5))
    g.create_node("transform", "c")
    g.parent("c", "cp")
    g.create_node("scaleConstraint", "sc")
    g.connect("t.scale", "sc.target[0].targetScale")
    g.connect("t.parentMatrix", "sc.target[0].targetParentMatrix")
    g.connect("c.parentInverseMatrix", "sc.constraintParentInverseMatrix")
    g.connect("sc.constraintScale", "c.scale")
    np.testing.assert_allclose(g.get_attr("c.scale"), [4.0, 6.0, 12.0], atol=1e-12)
    Wc = np.asarray(g.get_attr("c.worldMatrix"))
    np.testing.assert_allclose(np.linalg.norm(Wc[:3, :3], axis=0), [2.0, 3.0, 6.0], atol=1e-12)
    g.set_attr("sc.target[0].targetWeight", 0.0)
    np.testing.assert_allclose(g.get_attr("c.scale"), [1.0, 1.0, 1.0])


# =============================================================================== pole vector

def test_pole_vector_constraint_is_target_minus_start():
    g = Graph()
    g.create_node("transform", "sp")
    g.set_attr("sp.translate", (1.0, 0.0, 0.0))
    g.create_node("transform", "pole")
    g.set_attr("pole.translate", (3.0, 2.0, -5.0))
    g.create_node("poleVectorConstraint", "pv")
    g.connect("pole.worldMatrix", "pv.target[0].targetParentMatrix")
    g.connect("sp.worldMatrix", "pv.pivotSpace")
    g.set_attr("pv.constraintRotatePivot", (1.0, 1.0, 0.0))
    np.testing.assert_allclose(g.get_attr("pv.constraintTranslate"), [1.0, 1.0, -5.0], atol=1e-12)


# =============================================================================== degenerate input

@pytest.mark.parametrize("node", ["pointConstraint", "orientConstraint", "parentConstraint", "scaleConstraint",
                                  "aimConstraint", "poleVectorConstraint"])
def test_degenerate_inputs_never_nan(node):
    g = Graph()
    g.create_node(node, "k")
    outs = [a for a in ("constraintTranslate", "constraintRotate", "constraintScale")
            if a in g.attributes("k")]
    # no targets at all
    for o in outs:
        assert np.all(np.isfinite(g.get_attr(f"k.{o}")))
    # coincident targets, zero scale parents, zero weights, zero vectors
    zero = np.zeros((4, 4))
    for i in range(2):
        g.set_attr(f"k.target[{i}].targetParentMatrix", zero if i else np.eye(4))
    if "aimVector" in g.attributes("k"):
        g.set_attr("k.aimVector", (0.0, 0.0, 0.0))
        g.set_attr("k.upVector", (0.0, 0.0, 0.0))
        for wut in ("scene", "object", "objectrotation", "vector", "none"):
            g.set_attr("k.worldUpType", wut)
            g.set_attr("k.worldUpVector", (0.0, 0.0, 0.0))
            assert np.all(np.isfinite(g.get_attr("k.constraintRotate")))
    for o in outs:
        assert np.all(np.isfinite(g.get_attr(f"k.{o}")))
    g.set_attr("k.target[0].targetWeight", 0.0)
    g.set_attr("k.target[1].targetWeight", 0.0)
    for o in outs:
        val = np.asarray(g.get_attr(f"k.{o}"))
        assert np.all(np.isfinite(val))
        np.testing.assert_allclose(val, [1.0, 1.0, 1.0] if o == "constraintScale" else [0.0, 0.0, 0.0])


def test_animated_constant_stays_constant():
    g = Graph()
    g.create_node("orientConstraint", "oc")
    g.set_attr("oc.target[0].targetRotate", (10.0, 20.0, 30.0))
    assert np.shape(g.get_attr("oc.constraintRotate")) == (3,)
    g.set_attr("oc.target[1].targetRotate", np.zeros((5, 3)))
    assert np.shape(g.get_attr("oc.constraintRotate")) == (5, 3)


# =============================================================================== normal / pointOnPoly

def test_normal_constraint_on_nurbs_surface_matches_brute_force_normal():
    from autorig.graph.data import NurbsSurfaceData

    rng = np.random.default_rng(21)
    # a bumpy 5×5 cubic patch over the XY plane
    gx, gy = np.meshgrid(np.linspace(0, 4, 5), np.linspace(0, 4, 5), indexing="ij")
    cvs = np.stack([gx, gy, rng.normal(size=(5, 5)) * 0.5], -1)
    surf = NurbsSurfaceData.uniform(cvs, 3, 3)
    F = 12
    lo, hi = surf.domain_u
    u0 = rng.uniform(lo + 0.3, hi - 0.3, F)
    v0 = rng.uniform(lo + 0.3, hi - 0.3, F)
    h = 1e-6
    su = (surf.point(u0 + h, v0) - surf.point(u0 - h, v0))
    sv = (surf.point(u0, v0 + h) - surf.point(u0, v0 - h))
    n = np.cross(su, sv)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)     # normal by central differences
    q = surf.point(u0, v0) + 0.05 * n                  # just off the surface: a unique closest point
    g = Graph()
    g.create_node("transform", "c")
    g.create_node("normalConstraint", "nc")
    g.set_attr("nc.target[0].targetGeometry", surf)
    g.set_attr("nc.aimVector", (0.0, 0.0, 1.0))
    g.set_attr("nc.upVector", (1.0, 0.0, 0.0))
    g.set_attr("nc.worldUpType", "vector")
    g.set_attr("nc.worldUpVector", (1.0, 0.0, 0.0))
    g.connect("c.translate", "nc.constraintTranslate")
    g.connect("nc.constraintRotate", "c.rotate")
    R = g.evaluate(["c.worldMatrix"], inputs={"c.translate": q})["c.worldMatrix"][:, :3, :3]
    np.testing.assert_allclose(R @ [0.0, 0.0, 1.0], n, atol=1e-6)
    # up axis toward world X (orthogonalized against the normal)
    x_perp = np.array([1.0, 0, 0]) - n[:, :1] * n
    x_perp /= np.linalg.norm(x_perp, axis=-1, keepdims=True)
    np.testing.assert_allclose(R @ [1.0, 0.0, 0.0], x_perp, atol=1e-6)
    assert np.all(np.isfinite(R))


def test_normal_constraint_on_mesh_uses_closest_face():
    from autorig.graph.data import MeshData

    # a unit cube's +X and +Y faces (two triangles each, unshared vertices: hard edges)
    v = np.array([[1, 0, 0], [1, 1, 0], [1, 1, 1], [1, 0, 1], [1, 1, 0], [0, 1, 0], [0, 1, 1], [1, 1, 1.0]])
    f = np.array([[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7]])
    mesh = MeshData(v, f)
    g = Graph()
    g.create_node("transform", "c")
    g.create_node("normalConstraint", "nc")
    g.set_attr("nc.target[0].targetGeometry", mesh)
    g.connect("c.translate", "nc.constraintTranslate")
    g.connect("nc.constraintRotate", "c.rotate")
    g.set_attr("nc.worldUpVector", (0.0, 0.0, 1.0))
    g.set_attr("c.translate", (3.0, 0.5, 0.5))
    np.testing.assert_allclose(np.asarray(g.get_attr("c.worldMatrix"))[:3, 0], [1, 0, 0], atol=1e-12)
    g.set_attr("c.translate", (0.2, 4.0, 0.5))
    np.testing.assert_allclose(np.asarray(g.get_attr("c.worldMatrix"))[:3, 0], [0, 1, 0], atol=1e-12)


def test_point_on_poly_pins_to_uv_and_follows_the_mesh():
    from autorig.graph.data import MeshData

    v = np.array([[0, 0, 0], [2, 0, 0], [2, 2, 0], [0, 2, 0.0]])
    f = np.array([[0, 1, 2], [0, 2, 3]])
    uv = v[:, :2] / 2.0
    F = 10
    rng = np.random.default_rng(4)
    rots = Rotation.random(F, random_state=rng).as_matrix()
    shift = rng.normal(size=(F, 3))
    moving = np.einsum("fij,vj->fvi", rots, v) + shift[:, None, :]
    g = Graph()
    g.create_node("transform", "c")
    g.create_node("pointOnPolyConstraint", "pp")
    g.set_attr("pp.target[0].targetMesh", MeshData(v, f, uv))
    g.set_attr("pp.target[0].targetU", 0.25)
    g.set_attr("pp.target[0].targetV", 0.75)
    g.connect("pp.constraintTranslate", "c.translate")
    g.connect("pp.constraintRotate", "c.rotate")
    W = np.asarray(g.get_attr("c.worldMatrix"))
    np.testing.assert_allclose(W[:3, 3], [0.5, 1.5, 0.0], atol=1e-12)
    np.testing.assert_allclose(W[:3, :3], [[1, 0, 0], [0, 0, -1], [0, 1, 0]], atol=1e-12)  # X=∂P/∂u, Y=normal
    # rigid motion of the mesh carries the pin (with an offset in the pin frame)
    g.set_attr("pp.target[0].targetMesh", MeshData(moving, f, uv))
    g.set_attr("pp.target[0].targetOffsetTranslate", (0.0, 1.0, 0.0))
    W = g.evaluate(["c.worldMatrix"])["c.worldMatrix"]
    np.testing.assert_allclose(W[:, :3, 3], np.einsum("fij,j->fi", rots, [0.5, 1.5, 1.0]) + shift, atol=1e-9)
    np.testing.assert_allclose(W[:, :3, :3], rots @ np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0.0]]), atol=1e-9)
    # outside every UV shell: the nearest triangle's edge
    g.set_attr("pp.target[0].targetU", 1.5)
    g.set_attr("pp.target[0].targetV", 0.5)
    g.set_attr("pp.target[0].targetMesh", MeshData(v, f, uv))
    np.testing.assert_allclose(np.asarray(g.get_attr("c.worldMatrix"))[:3, 3], [2.0, 1.0, 1.0], atol=1e-12)


def _uv_distance(p, a, b, c):
    """Distance (n, T) from UVs p (n, 2) to UV triangles (T, 2) each: 0 inside (the signs of
    the three sub-triangle areas agree), else the nearest edge segment (clamped projection)."""
    def seg(x, y):
        d = y - x
        t = np.einsum("ntd,td->nt", p[:, None] - x, d)
        length2 = np.einsum("td,td->t", d, d)
        t = np.clip(np.divide(t, length2, out=np.zeros_like(t), where=length2 > 0), 0.0, 1.0)
        return np.linalg.norm(x + t[..., None] * d - p[:, None], axis=-1)

    def area(x, y, z):
        return (y[..., 0] - x[..., 0]) * (z[..., 1] - x[..., 1]) - (y[..., 1] - x[..., 1]) * (z[..., 0] - x[..., 0])

    q = p[:, None]
    s = [area(q, b, c), area(a, q, c), area(a, b, q)]
    full = area(a, b, c)
    inside = (full != 0) & np.all([x * full >= 0 for x in s], axis=0)
    edges = np.minimum(np.minimum(seg(a, b), seg(b, c)), seg(c, a))
    return np.where(inside, 0.0, edges)


def test_point_on_poly_finds_the_nearest_uv_triangle_also_among_degenerate_ones():
    """UV triangles with coincident or collinear corners (zero UV area) measure as their
    edges: a UV next to one of them pins to it, at the nearest point of that edge."""
    from autorig.graph.data import MeshData
    from autorig.graph.nodes.constraints import uv_pin_frames

    rng = np.random.default_rng(21)
    n_tri = 40
    uv = rng.uniform(0, 4, (n_tri, 3, 2))
    uv[:10, 1] = uv[:10, 0]                                              # a == b
    uv[10:15, 2] = uv[10:15, 0] + 1.5 * (uv[10:15, 1] - uv[10:15, 0])    # collinear
    uv[15:18, 1:] = uv[15:18, :1]                                        # a point
    # Each face's corners sit at their UVs, lifted to z = 10·face: the pinned position tells
    # which face was chosen (z) and where on it (x, y = the pinned UV).
    verts = np.concatenate([uv, np.broadcast_to(10.0 * np.arange(n_tri)[:, None, None], (n_tri, 3, 1))], -1)
    mesh = MeshData(verts.reshape(-1, 3), np.arange(n_tri * 3).reshape(-1, 3), uv.reshape(-1, 2))
    q = rng.uniform(-0.5, 4.5, (300, 2))
    q[:20] = uv[:20, 0] + 0.01 * (uv[:20, 2] - uv[:20, 0]) + [0.0, 0.005]   # next to degenerate ones
    pos, frame = uv_pin_frames(mesh, q[:, 0], q[:, 1])
    dist = _uv_distance(q, uv[:, 0], uv[:, 1], uv[:, 2])                 # (300, T)
    best = dist.min(axis=1)
    face = np.rint(pos[:, 2] / 10.0).astype(int)
    np.testing.assert_allclose(pos[:, 2], 10.0 * face, atol=1e-12)
    np.testing.assert_allclose(dist[np.arange(len(q)), face], best, rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(pos[:, :2] - q, axis=-1), best, rtol=0, atol=1e-12)
    assert np.all(np.isfinite(frame))
    # Where UV triangles overlap (these random ones do, a lot), the lowest index holds the UV.
    inside = best == 0.0
    assert inside.sum() > 100 and np.any((dist[inside] == 0.0).sum(axis=1) > 1)
    np.testing.assert_array_equal(face[inside], np.argmax(dist[inside] == 0.0, axis=1))
