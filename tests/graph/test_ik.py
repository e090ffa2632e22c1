"""ikHandle with ikRPsolver / ikSCsolver (rigging-math §3, thesis 3.3.6, 4.2.2, 4.3).

Checks go through real joints in the graph: the solver's outRotate drives the joints'
rotate and the joints' own worldMatrix (the transform module's FK) says where they are.
"""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from autorig.graph import Graph
from autorig.graph.nodes.ik import soft_ik_distance, soft_ik_stretch


def build_chain(g, translates, *, joint_orients=None, orders=None, preferred=None, parent=None,
                solver="ikRPsolver", name="ik"):
    """Joints j0..jn under optional ``parent`` and an ikHandle driving them."""
    n = len(translates)
    joint_orients = joint_orients if joint_orients is not None else [(0.0, 0.0, 0.0)] * n
    orders = orders or ["xyz"] * n
    preferred = preferred if preferred is not None else [(0.0, 0.0, 0.0)] * n
    g.create_node("ikHandle", name)
    g.set_attr(f"{name}.solver", solver)
    for i in range(n):
        j = f"j{i}"
        g.create_node("joint", j)
        if i == 0 and parent:
            g.parent(j, parent)
        elif i:
            g.parent(j, f"j{i - 1}")
        g.set_attr(f"{j}.translate", translates[i])
        g.set_attr(f"{j}.jointOrient", joint_orients[i])
        g.set_attr(f"{j}.rotateOrder", orders[i])
        g.set_attr(f"{name}.joint[{i}].jointTranslate", translates[i])
        g.set_attr(f"{name}.joint[{i}].jointOrient", joint_orients[i])
        g.set_attr(f"{name}.joint[{i}].jointRotateOrder", orders[i])
        g.set_attr(f"{name}.joint[{i}].jointPreferredAngle", preferred[i])
        if i < n - 1:
            g.connect(f"{name}.outRotate[{i}]", f"{j}.rotate")
    if parent:
        g.connect(f"{parent}.worldMatrix", f"{name}.startJointParentMatrix")
        g.set_attr(f"{name}.restStartJointParentMatrix", np.asarray(g.get_attr(f"{parent}.worldMatrix")))
    g.create_node("transform", "hdl")
    g.connect("hdl.worldMatrix", f"{name}.handleMatrix")
    return [f"j{i}" for i in range(n)]


def positions(g, joints, inputs=None, chunk=4096):
    out = g.evaluate([f"{j}.worldMatrix" for j in joints], inputs=inputs, chunk_size=chunk)
    return [np.asarray(out[f"{j}.worldMatrix"])[..., :3, 3] for j in joints]


def random_arm(rng):
    a, b = rng.uniform(1.0, 5.0, 2)
    d1 = rng.normal(size=3)
    d2 = rng.normal(size=3)
    t1 = d1 / np.linalg.norm(d1) * a
    t2 = d2 / np.linalg.norm(d2) * b
    return [rng.normal(size=3), t1, t2], a, b


@pytest.mark.parametrize("seed", range(4))
def test_rp_reaches_every_reachable_target_and_elbow_in_pole_plane(seed):
    rng = np.random.default_rng(seed)
    F = 300
    g = Graph()
    g.create_node("transform", "par")
    g.set_attr("par.translate", rng.normal(size=3))
    g.set_attr("par.rotate", rng.uniform(-180, 180, 3))
    translates, a, b = random_arm(rng)
    orders = list(rng.choice(["xyz", "yzx", "zxy", "xzy", "yxz", "zyx"], 3))
    jo = [rng.uniform(-90, 90, 3) for _ in range(3)]
    joints = build_chain(g, translates, joint_orients=jo, orders=orders, parent="par")
    A = np.asarray(g.get_attr("j0.worldMatrix"))[:3, 3]
    # random reachable distances in [|a-b|, a+b] along random directions
    dirs = rng.normal(size=(F, 3))
    dirs /= np.linalg.norm(dirs, axis=-1, keepdims=True)
    dist = rng.uniform(abs(a - b) + 1e-3, a + b - 1e-3, F)
    dist[:3] = [abs(a - b) + 1e-9, a + b, (a + b) * 0.5]
    goal = A + dirs * dist[:, None]
    pole = rng.normal(size=(F, 3)) * 5
    g.set_attr("ik.twist", 0.0)
    p0, p1, p2 = positions(g, joints, inputs={"hdl.translate": goal, "ik.poleVector": pole})
    np.testing.assert_allclose(p0, np.broadcast_to(A, p0.shape), atol=1e-12)
    np.testing.assert_allclose(p2, goal, atol=1e-9)
    # bone lengths kept
    np.testing.assert_allclose(np.linalg.norm(p1 - p0, axis=-1), a, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(p2 - p1, axis=-1), b, atol=1e-9)
    # elbow in the plane through start, goal and start + pole, on the pole's side
    normal = np.cross(goal - A, pole)
    normal /= np.linalg.norm(normal, axis=-1, keepdims=True)
    np.testing.assert_allclose(np.sum((p1 - A) * normal, -1), 0.0, atol=1e-9)
    n = (goal - A) / dist[:, None]
    pole_perp = pole - np.sum(pole * n, -1, keepdims=True) * n
    bent = dist < a + b - 1e-6
    assert np.all(np.sum((p1 - A) * pole_perp, -1)[bent] > 0)


def test_rp_twist_rotates_the_plane_about_start_to_goal():
    g = Graph()
    joints = build_chain(g, [(0, 0, 0), (5, 0, 0), (5, 0, 0)], preferred=[(0, 0, 0), (0, -10, 0), (0, 0, 0)])
    g.set_attr("hdl.translate", (7.071068, 0.0, 0.0))
    g.set_attr("ik.poleVector", (0.0, 0.0, -10.0))
    g.set_attr("ik.twist", 90.0)
    p = positions(g, joints)
    # u = −Z turned +90° about +X → +Y
    np.testing.assert_allclose(p[1], [3.535534, 3.535534, 0.0], atol=1e-6)


def test_rigging_math_numbers():
    g = Graph()
    # a straight chain needs a preferred angle to say which way the elbow bends (about Y here)
    joints = build_chain(g, [(0, 0, 0), (5, 0, 0), (5, 0, 0)], preferred=[(0, 0, 0), (0, -10, 0), (0, 0, 0)])
    g.set_attr("hdl.translate", (7.071068, 0.0, 0.0))
    g.set_attr("ik.poleVector", (0.0, 0.0, -10.0))
    p0, p1, p2 = positions(g, joints)
    np.testing.assert_allclose(p1, [3.535534, 0.0, -3.535534], atol=1e-6)
    u, v = p0 - p1, p2 - p1
    interior = np.degrees(np.arccos(u @ v / np.linalg.norm(u) / np.linalg.norm(v)))
    np.testing.assert_allclose(interior, 90.0, atol=1e-5)
    np.testing.assert_allclose(g.get_attr("j0.rotate"), [0.0, 45.0, 0.0], atol=1e-5)   # shoulder offset 45°
    np.testing.assert_allclose(g.get_attr("j1.rotate"), [0.0, -90.0, 0.0], atol=1e-5)  # bend 90°
    # a = 3, b = 4, d = 5
    g2 = Graph()
    joints = build_chain(g2, [(0, 0, 0), (3, 0, 0), (4, 0, 0)])
    g2.set_attr("hdl.translate", (5.0, 0.0, 0.0))
    g2.set_attr("ik.poleVector", (0.0, 1.0, 0.0))
    p0, p1, p2 = positions(g2, joints)
    u, v = p0 - p1, p2 - p1
    np.testing.assert_allclose(np.degrees(np.arccos(u @ v / 12.0)), 90.0, atol=1e-9)
    np.testing.assert_allclose(np.degrees(np.arccos((p1 - p0) @ [1, 0, 0] / 3.0)), 53.130102, atol=1e-6)
    # target at 20: straight toward it, stopping short
    g.set_attr("hdl.translate", (20.0, 0.0, 0.0))
    p0, p1, p2 = positions(g, ["j0", "j1", "j2"])
    np.testing.assert_allclose(p1, [5, 0, 0], atol=1e-12)
    np.testing.assert_allclose(p2, [10, 0, 0], atol=1e-12)
    # too close: a = 3, b = 4, d = 0.5 clamps to d = 1 along the goal direction
    g2.set_attr("hdl.translate", (0.5, 0.0, 0.0))
    p0, p1, p2 = positions(g2, ["j0", "j1", "j2"])
    np.testing.assert_allclose(p2, [1.0, 0.0, 0.0], atol=1e-9)


@pytest.mark.parametrize("seed", range(3))
def test_beyond_reach_is_straight_toward_the_target(seed):
    rng = np.random.default_rng(seed + 20)
    g = Graph()
    translates, a, b = random_arm(rng)
    joints = build_chain(g, translates, joint_orients=[rng.uniform(-90, 90, 3) for _ in range(3)])
    A = np.asarray(g.get_attr("j0.worldMatrix"))[:3, 3]
    F = 100
    dirs = rng.normal(size=(F, 3))
    dirs /= np.linalg.norm(dirs, axis=-1, keepdims=True)
    goal = A + dirs * rng.uniform(a + b, 3 * (a + b), F)[:, None]
    p0, p1, p2 = positions(g, joints, inputs={"hdl.translate": goal, "ik.poleVector": rng.normal(size=(F, 3))})
    np.testing.assert_allclose(p1, A + a * dirs, atol=1e-9)
    np.testing.assert_allclose(p2, A + (a + b) * dirs, atol=1e-9)


def test_stretch_reaches_beyond_reach():
    g = Graph()
    joints = build_chain(g, [(0, 0, 0), (5, 0, 0), (5, 0, 0)])
    g.connect("ik.outTranslate[1]", "j1.translate")
    g.connect("ik.outTranslate[2]", "j2.translate")
    g.set_attr("ik.stretch", 1.0)
    g.set_attr("hdl.translate", (0.0, 16.0, 0.0))
    g.set_attr("ik.poleVector", (1.0, 0.0, 0.0))
    p = positions(g, joints)
    np.testing.assert_allclose(p[2], [0.0, 16.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(p[1], [0.0, 8.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(g.get_attr("ik.outScale[0]"), [1.6, 1.0, 1.0], atol=1e-12)
    g.set_attr("ik.stretch", 0.5)
    np.testing.assert_allclose(positions(g, joints)[2], [0.0, 13.0, 0.0], atol=1e-9)


def test_target_at_root_and_collinear_pole_are_finite_and_hold_the_plane():
    g = Graph()
    joints = build_chain(g, [(0, 0, 0), (5, 0, 0), (5, 0, 0)], preferred=[(0, 0, 0), (0, -10, 0), (0, 0, 0)])
    F = 21
    x = np.linspace(2.0, 9.0, F)
    goal = np.stack([x, np.zeros(F), np.zeros(F)], -1)
    pole = np.tile([0.0, 1.0, 1.0], (F, 1))
    pole[10] = [5.0, 0.0, 0.0]     # collinear with the chain at frame 10
    pole[15] = [0.0, 0.0, 0.0]     # zero pole
    goal[5] = 0.0                  # goal at the root
    for chunk in (4096, 3):
        p0, p1, p2 = positions(g, joints, inputs={"hdl.translate": goal, "ik.poleVector": pole}, chunk=chunk)
        for p in (p0, p1, p2):
            assert np.all(np.isfinite(p))
        # frames 10 and 15 keep the last good plane (normal ∝ X × (0,1,1))
        plane_n = np.cross([1.0, 0, 0], [0, 1.0, 1.0]) / np.sqrt(2)
        for f in (10, 15):
            assert abs((p1[f] - p0[f]) @ plane_n) < 1e-9
            assert (p1[f] - p0[f]) @ np.array([0, 1.0, 1.0]) > 0
        # frame 5 (goal at the root): the previous direction is kept, lengths intact
        np.testing.assert_allclose(np.linalg.norm(p1[5] - p0[5]), 5.0, atol=1e-9)
        np.testing.assert_allclose(np.linalg.norm(p2[5] - p1[5]), 5.0, atol=1e-9)
    # no pole and no history: the preferred-angle plane (preferred −10° about Y bends toward −Z…
    # the elbow goes to the side the reference pose bends to)
    g.set_attr("ik.poleVector", (0.0, 0.0, 0.0))
    g.set_attr("hdl.translate", (7.071068, 0.0, 0.0))
    p0, p1, p2 = positions(g, joints)
    np.testing.assert_allclose(p1, [3.535534, 0.0, -3.535534], atol=1e-6)


def test_sc_plane_follows_handle_rotation():
    # thesis 4.2.2: single-chain IK; the handle's rotation turns the chain's plane
    g = Graph()
    joints = build_chain(g, [(0, 0, 0), (5, 0, 0), (5, 0, 0)], preferred=[(0, 0, 0), (0, 0, 20), (0, 0, 0)],
                         solver="ikSCsolver")
    g.set_attr("hdl.translate", (8.0, 0.0, 0.0))
    F = 36
    ang = np.linspace(0.0, 350.0, F)
    p0, p1, p2 = positions(g, joints, inputs={"hdl.rotate": np.stack([ang, np.zeros(F), np.zeros(F)], -1)})
    np.testing.assert_allclose(p2, np.tile([8.0, 0.0, 0.0], (F, 1)), atol=1e-9)
    # rest plane: the preferred +Z bend lifts the end above the line, so the elbow sits on the
    # −Y side of start → goal; the handle's X rotation turns that side about X
    side = p1 - p0
    side[:, 0] = 0.0
    side /= np.linalg.norm(side, axis=-1, keepdims=True)
    expected = -np.stack([np.zeros(F), np.cos(np.radians(ang)), np.sin(np.radians(ang))], -1)
    np.testing.assert_allclose(side, expected, atol=1e-9)


def test_sc_one_bone_twist_joint_aims_and_rolls_with_handle():
    # a two-joint chain (thesis 4.2.2): aims at the handle, its up follows the handle's rotation
    g = Graph()
    joints = build_chain(g, [(0, 0, 0), (4, 0, 0)], solver="ikSCsolver")
    g.set_attr("hdl.translate", (0.0, 4.0, 0.0))
    W = np.asarray(g.get_attr("j0.worldMatrix"))
    np.testing.assert_allclose(W[:3, 0], [0, 1, 0], atol=1e-12)
    z0 = W[:3, 2].copy()
    g.set_attr("hdl.rotate", (0.0, 30.0, 0.0))   # about the aim axis' perpendicular Y = along the bone
    W = np.asarray(g.get_attr("j0.worldMatrix"))
    np.testing.assert_allclose(W[:3, 0], [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(W[:3, 2], Rotation.from_euler("y", 30, degrees=True).apply(z0), atol=1e-12)


def test_scaled_parent_keeps_goal():
    g = Graph()
    g.create_node("transform", "par")
    g.set_attr("par.scale", (2.0, 2.0, 2.0))
    g.set_attr("par.rotate", (10.0, 20.0, 30.0))
    joints = build_chain(g, [(1, 0, 0), (3, 0, 0), (3, 0, 0)], parent="par")
    g.set_attr("hdl.translate", (4.0, 5.0, 6.0))
    g.set_attr("ik.poleVector", (0.0, 0.0, 1.0))
    np.testing.assert_allclose(positions(g, joints)[2], [4.0, 5.0, 6.0], atol=1e-9)


def test_soft_ik_numbers():
    x = np.array([8, 9, 10, 11, 12, 15.0])
    y = soft_ik_distance(x, 10.0, 1.0)
    np.testing.assert_allclose(y, [8, 9, 9.632121, 9.864665, 9.950213, 9.997521], atol=1e-6)
    np.testing.assert_allclose(soft_ik_stretch(x, y, 1.0), [1, 1, 1.038193, 1.115091, 1.206004, 1.500372], atol=1e-6)
    np.testing.assert_allclose(soft_ik_distance([9.0, 10.0], 10.0, 2.0), [8.786939, 9.264241], atol=1e-6)
    np.testing.assert_allclose(soft_ik_stretch(10.0, 9.264241, 1.0), 1.079419, atol=1e-6)
    np.testing.assert_allclose(soft_ik_distance([5.0, 20.0], 10.0, 0.0), [5.0, 10.0])


def test_chain_errors_are_user_errors():
    from autorig.errors import AutorigError

    g = Graph()
    build_chain(g, [(0, 0, 0), (1, 0, 0), (1, 0, 0), (1, 0, 0)])
    with pytest.raises(AutorigError, match="2 or 3 joints"):
        g.get_attr("ik.outRotate[0]")
    g.set_attr("ik.solver", "ikSplineSolver")
    with pytest.raises(AutorigError, match="inCurve"):
        g.get_attr("ik.outRotate[0]")


@pytest.mark.parametrize("solver", ["ikRPsolver", "ikSCsolver"])
def test_degenerate_chains_never_nan(solver):
    g = Graph()
    joints = build_chain(g, [(0, 0, 0), (0, 0, 0), (2, 0, 0)], solver=solver)   # a zero-length bone
    F = 4
    goal = np.array([[0, 0, 0], [1, 0, 0], [5, 5, 5], [0, 0, 1e-14]], float)
    pole = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 0]], float)
    for p in positions(g, joints, inputs={"hdl.translate": goal, "ik.poleVector": pole, "ik.stretch": np.ones(F)}):
        assert np.all(np.isfinite(p))
    g2 = Graph()
    joints = build_chain(g2, [(0, 0, 0), (0, 0, 0), (0, 0, 0)], solver=solver)   # everything collapsed
    for p in positions(g2, joints, inputs={"hdl.translate": goal}):
        assert np.all(np.isfinite(p))


@pytest.mark.parametrize("noise", [(0.0, 0.0, 0.0), (0.0, 1e-5, 0.0), (0.0, -1e-5, 0.0), (0.0, 0.0, 1e-5),
                                   (1e-5, 0.0, 0.0)])
@pytest.mark.parametrize("pole", [(0.0, -1.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.3, -1.0)])
def test_straight_rest_chain_with_pole_bends_toward_pole_without_flips(noise, pole):
    """A straight arm (rest data straight up to float noise, e.g. a 1e-5° jointOrient read
    from a float32 file) with a pole: the elbow bends toward the pole side, the solved
    rotates move continuously while the goal moves within reach, and the noise changes
    nothing (it must not choose the bend plane: the exactly straight chain bends about the
    middle joint's Z axis)."""
    F = 400
    t = np.linspace(0.0, 1.0, F)
    # the goal sweeps from almost full reach toward the root and around, always within reach
    goal = np.stack([5.9 - 3.5 * t, 1.5 * np.sin(3.0 * t), 0.8 * np.cos(2.0 * t) - 0.8], -1)

    def solve(jo1):
        g = Graph()
        joints = build_chain(g, [(0, 0, 0), (3, 0, 0), (3, 0, 0)], joint_orients=[(0, 0, 0), jo1, (0, 0, 0)])
        g.set_attr("ik.poleVector", pole)
        out = g.evaluate(["ik.outRotate[0]", "ik.outRotate[1]"] + [f"{j}.worldMatrix" for j in joints],
                         inputs={"hdl.translate": goal})
        return out

    out = solve(noise)
    elbow = out["j1.worldMatrix"][:, :3, 3]
    end = out["j2.worldMatrix"][:, :3, 3]
    np.testing.assert_allclose(end, goal, atol=1e-9)
    # elbow on the pole side of the start → goal line
    n = goal / np.linalg.norm(goal, axis=-1, keepdims=True)
    p = np.asarray(pole)
    p_perp = p - (n @ p)[:, None] * n
    e_perp = elbow - np.sum(elbow * n, -1, keepdims=True) * n
    assert np.all(np.sum(e_perp * p_perp, -1) > 0.0)
    # continuous: no frame-to-frame jump of the joints' orientations (the goal moves < 0.02
    # per frame; Euler channels may still wrap at ±180° where the pole rolls the arm 180°
    # from its rest orientation, which only a preferred angle can tell the solver)
    for j in ("j0", "j1"):
        rot = out[f"{j}.worldMatrix"][:, :3, :3]
        assert np.max(np.abs(np.diff(rot, axis=0))) < 0.05
    # the same solve as the exactly straight chain: it bends about the middle joint's Z axis
    exact = solve((0.0, 0.0, 0.0))
    for k in range(2):
        np.testing.assert_allclose(out[f"ik.outRotate[{k}]"], exact[f"ik.outRotate[{k}]"], atol=1e-3)
    np.testing.assert_allclose(exact["ik.outRotate[1]"][:, :2], 0.0, atol=1e-9)


def _rp_rotates(translates, goal, pole, *, joint_orients=None, orders=None, preferred=None, chunk=4096,
                parent_matrix=None):
    """outRotate[0], outRotate[1] of an RP handle given rest ``translates`` (constant or animated
    per joint), ``goal``/``pole`` per frame and an optional ``parent_matrix`` (F, 4, 4)."""
    g = Graph()
    g.create_node("ikHandle", "ik")
    for i, t in enumerate(translates):
        g.set_attr(f"ik.joint[{i}].jointTranslate", t)
        g.set_attr(f"ik.joint[{i}].jointOrient", (joint_orients or [(0, 0, 0)] * 3)[i])
        g.set_attr(f"ik.joint[{i}].jointRotateOrder", (orders or ["xyz"] * 3)[i])
        g.set_attr(f"ik.joint[{i}].jointPreferredAngle", (preferred or [(0, 0, 0)] * 3)[i])
    inputs = {"ik.handleMatrix": goal, "ik.poleVector": pole}
    if parent_matrix is not None:
        inputs["ik.startJointParentMatrix"] = parent_matrix
    out = g.evaluate(["ik.outRotate[0]", "ik.outRotate[1]"], inputs=inputs, chunk_size=chunk)
    return np.asarray(out["ik.outRotate[0]"]), np.asarray(out["ik.outRotate[1]"])


def _goal_matrices(p):
    m = np.tile(np.eye(4), (len(p), 1, 1))
    m[:, :3, 3] = p
    return m


@pytest.mark.parametrize("case", ["stretched", "same_every_frame", "turning"])
def test_rp_with_animated_rest_translates_equals_frame_by_frame_constant_chains(case):
    """Animated bone translates (a soft-IK / stretch scale, or exactly repeated values, or bones
    that turn) solve every frame as the constant chain of that frame's rest data would."""
    rng = np.random.default_rng(31)
    F = 12
    base = [rng.normal(size=3), rng.normal(size=3) * 2, rng.normal(size=3) * 2]
    jo = [rng.uniform(-60, 60, 3) for _ in range(3)]
    orders = ["zxy", "xzy", "xyz"]
    preferred = [(0, 0, 0), (0, 0, -25.0), (0, 0, 0)]
    if case == "stretched":        # each bone scaled by its own factor per frame (directions kept)
        translates = [base[0], base[1] * rng.uniform(0.5, 2.0, (F, 1)), base[2] * rng.uniform(0.5, 2.0, (F, 1))]
    elif case == "same_every_frame":
        translates = [np.tile(base[0], (F, 1)), np.tile(base[1], (F, 1)), np.tile(base[2], (F, 1))]
    else:                          # the bones change direction: the reference is rebuilt per frame
        translates = [base[0], base[1] + rng.normal(size=(F, 3)) * 0.3, base[2]]
    goal = base[0] + rng.normal(size=(F, 3)) * 2.0
    goal[:3] = np.broadcast_to(translates[0], (F, 3))[:3]     # goal at the start joint: the reference direction
    pole = rng.normal(size=(F, 3))
    pole[5] = 0.0                                             # no pole: the last good plane
    r0, r1 = _rp_rotates(translates, _goal_matrices(goal), pole, joint_orients=jo, orders=orders,
                         preferred=preferred)
    for f in (0, 1, 2, 4, 7, 11):     # independent solves of each frame's constant chain
        rest = [np.broadcast_to(t, (F, 3))[f] for t in translates]
        e0, e1 = _rp_rotates(rest, _goal_matrices(goal[f:f + 1]), pole[f:f + 1], joint_orients=jo, orders=orders,
                             preferred=preferred)
        np.testing.assert_allclose(r0[f], e0[0], atol=1e-9)
        np.testing.assert_allclose(r1[f], e1[0], atol=1e-9)


def test_rp_goal_and_pole_in_an_animated_parent_space_equal_the_inverse_parent_construction():
    """The goal and pole enter the start joint's parent space by inv(parent) (adjugate on components):
    the same as solving with goal and pole transformed by numpy's inverse beforehand; a parent that
    is singular at some frames (zero scale) stays finite (pseudo-inverse there)."""
    from scipy.spatial.transform import Rotation as R

    rng = np.random.default_rng(32)
    F = 40
    pm = np.tile(np.eye(4), (F, 1, 1))
    pm[:, :3, :3] = R.random(F, random_state=rng).as_matrix() * rng.uniform(0.5, 2.0, (F, 1, 3))
    pm[:, :3, :3] += rng.normal(size=(F, 3, 3)) * 0.2        # shear too
    pm[:, :3, 3] = rng.normal(size=(F, 3))
    translates = [rng.normal(size=3), (2.0, 0.3, 0.0), (1.5, -0.2, 0.4)]
    goal = rng.normal(size=(F, 3)) * 2
    pole = rng.normal(size=(F, 3))
    r0, r1 = _rp_rotates(translates, _goal_matrices(goal), pole, parent_matrix=pm, chunk=16)
    inv = np.linalg.inv(pm)
    goal_local = np.einsum("fij,fj->fi", inv[:, :3, :3], goal) + inv[:, :3, 3]
    pole_local = np.einsum("fij,fj->fi", inv[:, :3, :3], pole)
    e0, e1 = _rp_rotates(translates, _goal_matrices(goal_local), pole_local, chunk=16)
    np.testing.assert_allclose(r0, e0, atol=1e-9)
    np.testing.assert_allclose(r1, e1, atol=1e-9)
    pm[7, :3, :3] = 0.0                                       # singular frame
    r0, r1 = _rp_rotates(translates, _goal_matrices(goal), pole, parent_matrix=pm, chunk=16)
    assert np.all(np.isfinite(r0)) and np.all(np.isfinite(r1))
    keep = np.arange(F) != 7
    np.testing.assert_allclose(r0[keep], e0[keep], atol=1e-9)


def test_sc_plane_normal_in_an_animated_parent_space_equals_the_transpose_construction():
    """ikSCsolver under an animated, scaled and sheared start parent P: the handle-rotated rest
    normal n enters P's space as a normal, Pᵀ·n (so a world direction d is in the chain's plane
    iff P⁻¹·d is in the local one). Checked against solving with an identity parent and a handle
    built by hand: its translation P⁻¹·goal and a rotation carrying the rest normal (+Z here)
    onto Pᵀ·n."""
    from scipy.spatial.transform import Rotation as R

    rng = np.random.default_rng(33)
    F = 25
    pm = np.tile(np.eye(4), (F, 1, 1))
    pm[:, :3, :3] = R.random(F, random_state=rng).as_matrix() * rng.uniform(0.5, 2.0, (F, 1, 3))
    pm[:, :3, :3] += rng.normal(size=(F, 3, 3)) * 0.2
    pm[:, :3, 3] = rng.normal(size=(F, 3))
    hm = np.tile(np.eye(4), (F, 1, 1))
    hm[:, :3, :3] = R.random(F, random_state=rng).as_matrix()
    hm[:, :3, 3] = rng.normal(size=(F, 3)) * 3

    def solve(start_parent, handle):
        g = Graph()
        build_chain(g, [(0.3, 0, 0), (3, 0, 0), (3, 0, 0)], preferred=[(0, 0, 0), (0, 0, 30), (0, 0, 0)],
                    solver="ikSCsolver")
        g.disconnect("hdl.worldMatrix", "ik.handleMatrix")
        out = g.evaluate(["ik.outRotate[0]", "ik.outRotate[1]"],
                         inputs={"ik.startJointParentMatrix": start_parent, "ik.handleMatrix": handle}, chunk_size=8)
        return [np.asarray(out[f"ik.outRotate[{k}]"]) for k in range(2)]

    got = solve(pm, hm)
    inv = np.linalg.inv(pm)
    n_local = np.einsum("fji,fj->fi", pm[:, :3, :3], hm[:, :3, 2])          # Pᵀ · (handle's Z axis)
    n_local /= np.linalg.norm(n_local, axis=-1, keepdims=True)
    handle = np.tile(np.eye(4), (F, 1, 1))
    for f in range(F):
        handle[f, :3, :3] = R.align_vectors([n_local[f]], [[0.0, 0.0, 1.0]])[0].as_matrix()
    handle[:, :3, 3] = np.einsum("fij,fj->fi", inv[:, :3, :3], hm[:, :3, 3]) + inv[:, :3, 3]
    expected = solve(np.eye(4), handle)
    for k in range(2):
        np.testing.assert_allclose(got[k], expected[k], atol=1e-8)
