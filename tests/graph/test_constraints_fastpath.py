"""The constraint nodes' fast paths, checked against a second method.

The nodes compute on nine component arrays per 3×3 matrix and four per quaternion (Euler
conversions, Shepperd, slerp and the blends on components), solve ``inv(cpim) @ p`` by
Cramer's rule, compute vertex normals only around a UV pin and blend quaternions from a
list. Each piece must give what the plain construction gives: autorig.math's batched
functions, numpy's linear algebra, MeshData's whole-mesh normals, or a per-frame loop.
"""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from autorig.graph import Graph
from autorig.graph.data import MeshData
from autorig.graph.nodes import constraints as C
from autorig.math import affine_inverse, orthonormalize, quat_from_matrix, quat_to_matrix

F = 64

def general_matrices(rng, n=F):
    """Rotations times non-uniform scale plus shear: what a parent matrix may hold."""
    m = Rotation.random(n, random_state=rng).as_matrix() * rng.uniform(0.3, 3.0, (n, 1, 3))
    return m + rng.normal(size=(n, 3, 3)) * 0.3


def test_solve_affine_equals_inverse_times_point_and_pseudo_inverse_when_singular():
    rng = np.random.default_rng(5)
    m = np.zeros((F, 4, 4))
    m[:, :3, :3] = general_matrices(rng)
    m[:, :3, 3] = rng.normal(size=(F, 3))
    m[:, 3, 3] = 1.0
    p = rng.normal(size=(F, 3))
    expected = np.linalg.solve(m[:, :3, :3], (p - m[:, :3, 3])[..., None])[..., 0]
    np.testing.assert_allclose(C._solve_affine(m, p), expected, atol=1e-9)
    m[9, :3, :3] = 0.0                            # a zero-scale parent: affine_inverse's pseudo-inverse
    m[11, :3, 2] = m[11, :3, 0]                   # rank 2
    got = C._solve_affine(m, p)
    assert np.all(np.isfinite(got))
    for k in (9, 11):
        np.testing.assert_allclose(got[k], affine_inverse(m[k])[:3, :3] @ p[k] + affine_inverse(m[k])[:3, 3],
                                   atol=1e-9)
    # a constant matrix and a constant point stay constant
    np.testing.assert_allclose(C._solve_affine(m[0], p[0]), expected[0], atol=1e-9)


def random_mesh(rng, frames=None):
    """A bumpy 4×4 grid of quads (18 triangles), optionally animated."""
    gx, gy = np.meshgrid(np.arange(4.0), np.arange(4.0), indexing="ij")
    v = np.stack([gx.ravel(), gy.ravel(), rng.normal(size=16) * 0.3], -1)
    idx = np.arange(16).reshape(4, 4)
    quads = [(idx[i, j], idx[i + 1, j], idx[i + 1, j + 1], idx[i, j + 1]) for i in range(3) for j in range(3)]
    faces = np.array([t for a, b, c, d in quads for t in ((a, b, c), (a, c, d))])
    uvs = v[:, :2] / 3.0
    if frames:
        v = v[None] + rng.normal(size=(frames, 16, 3)) * 0.2
    return MeshData(v, faces, uvs)


@pytest.mark.parametrize("frames", [None, 7])
def test_vertex_normals_around_a_pin_equal_the_whole_mesh_normals(frames):
    rng = np.random.default_rng(6)
    ids = np.array([5, 6, 10, 0, 15])
    mesh = random_mesh(rng, frames)
    fresh = random_mesh(np.random.default_rng(6), frames)           # same mesh, nothing cached
    np.testing.assert_allclose(C._vertex_normals_of(fresh, ids), mesh.vertex_normals[..., ids, :], atol=1e-12)
    given = MeshData(mesh.vertices, mesh.faces, mesh.uvs, rng.normal(size=mesh.vertices.shape))
    np.testing.assert_allclose(C._vertex_normals_of(given, ids),
                               MeshData(given.vertices, given.faces, given.uvs,
                                        given.normals).vertex_normals[..., ids, :], atol=1e-12)


def test_uv_pin_with_animated_uv_and_mesh_equals_frame_by_frame():
    rng = np.random.default_rng(7)
    frames = 9
    mesh = random_mesh(rng, frames)
    u = rng.uniform(0.05, 0.95, frames)
    v = rng.uniform(0.05, 0.95, frames)
    pos, frame = C.uv_pin_frames(mesh, u, v)
    for k in range(frames):
        one = MeshData(mesh.vertices[k], mesh.faces, mesh.uvs)
        p_k, f_k = C.uv_pin_frames(one, u[k], v[k])
        np.testing.assert_allclose(pos[k], p_k, atol=1e-12)
        np.testing.assert_allclose(frame[k], f_k, atol=1e-12)
    np.testing.assert_allclose(frame @ np.swapaxes(frame, -1, -2), np.broadcast_to(np.eye(3), frame.shape),
                               atol=1e-12)


def slerp_chain(q, w):
    """Sequential slerp by hand, one frame at a time (scipy for the shortest arc)."""
    out = []
    for k in range(len(q)):
        cur = q[k, 0]
        acc = w[k, 0]
        for i in range(1, q.shape[1]):
            acc += w[k, i]
            t = w[k, i] / acc if acc > 1e-12 else 0.0
            b = q[k, i] if np.dot(cur, q[k, i]) >= 0 else -q[k, i]
            r = Rotation.from_quat([cur, b])
            rel = (r[0].inv() * r[1]).as_rotvec()
            cur = (r[0] * Rotation.from_rotvec(rel * t)).as_quat()
        out.append(cur)
    return np.array(out)


def test_blend_rotations_average_and_shortest_against_independent_constructions():
    rng = np.random.default_rng(8)
    q = Rotation.random(F * 3, random_state=rng).as_quat().reshape(F, 3, 4)
    w = rng.uniform(0.1, 1.0, (F, 3))
    w /= w.sum(-1, keepdims=True)
    # average: hemisphere of the first, weighted sum, normalized
    signs = np.where(np.sum(q * q[:, :1], -1) < 0, -1.0, 1.0)
    total = np.sum(q * (w * signs)[..., None], axis=1)
    np.testing.assert_allclose(C.blend_rotations(q, w, "average"), total / np.linalg.norm(total, axis=-1)[:, None],
                               atol=1e-12)
    got = C.blend_rotations(q, w, "shortest")
    ref = slerp_chain(q, w)
    np.testing.assert_allclose(np.abs(np.sum(got * ref, -1)), 1.0, atol=1e-9)   # same rotation


def test_no_flip_three_targets_same_in_one_chunk_and_in_many():
    # three targets turning at different rates through several half turns: the chunked
    # evaluation carries each target's hemisphere and matches the one-chunk result
    frames = 240
    t = np.linspace(0.0, 1.0, frames)
    g = Graph()
    g.create_node("orientConstraint", "oc")
    g.set_attr("oc.interpType", "noFlip")
    for i, turns in enumerate((0.0, 1.3, -0.8)):
        g.set_attr(f"oc.target[{i}].targetRotate", np.stack([360.0 * turns * t, 20.0 * i + 0 * t, 0 * t], -1))
    one = g.evaluate(["oc.constraintRotate"], chunk_size=frames)["oc.constraintRotate"]
    many = g.evaluate(["oc.constraintRotate"], chunk_size=17)["oc.constraintRotate"]
    np.testing.assert_allclose(many, one, atol=1e-9)
    # and no frame-to-frame jump: noFlip never flips
    r = Rotation.from_euler("xyz", one, degrees=True).as_matrix()
    steps = np.degrees(np.arccos(np.clip((np.trace(np.swapaxes(r[:-1], -1, -2) @ r[1:], axis1=1, axis2=2) - 1) / 2,
                                         -1, 1)))
    assert steps.max() < 10.0


def test_parent_constraint_equals_the_documented_matrix_products():
    # one target with every local attribute animated or set, a scaled/sheared parent and a
    # constrained joint with pivots: the node equals the formulas of the module docstring,
    # written with its public matrix helpers (local_transform_matrix & co.)
    from autorig.math import euler_to_matrix, transform_points

    rng = np.random.default_rng(9)
    frames = 16
    g = Graph()
    g.create_node("parentConstraint", "pc")
    vals = {
        "targetTranslate": rng.normal(size=(frames, 3)), "targetRotate": rng.uniform(-180, 180, (frames, 3)),
        "targetJointOrient": rng.uniform(-90, 90, 3), "targetRotateAxis": rng.uniform(-90, 90, 3),
        "targetRotatePivot": rng.normal(size=3), "targetRotateTranslate": rng.normal(size=(frames, 3)),
        "targetScale": rng.uniform(0.5, 2.0, (frames, 3)), "targetOffsetTranslate": rng.normal(size=3),
        "targetOffsetRotate": rng.uniform(-180, 180, 3),
    }
    for k, v in vals.items():
        g.set_attr(f"pc.target[0].{k}", v)
    g.set_attr("pc.target[0].targetRotateOrder", "zxy")
    pm = np.zeros((frames, 4, 4))
    pm[:, :3, :3] = general_matrices(rng, frames)
    pm[:, :3, 3] = rng.normal(size=(frames, 3))
    pm[:, 3, 3] = 1.0
    g.set_attr("pc.target[0].targetParentMatrix", pm)
    cpim = np.eye(4)
    cpim[:3, :3] = general_matrices(rng, 1)[0]
    cpim[:3, 3] = rng.normal(size=3)
    g.set_attr("pc.constraintParentInverseMatrix", cpim)
    jo, ra, crp, crt = rng.uniform(-90, 90, 3), rng.uniform(-90, 90, 3), rng.normal(size=3), rng.normal(size=3)
    g.set_attr("pc.constraintJointOrient", jo)
    g.set_attr("pc.constraintRotateAxis", ra)
    g.set_attr("pc.constraintRotatePivot", crp)
    g.set_attr("pc.constraintRotateTranslate", crt)
    g.set_attr("pc.constraintRotateOrder", "yxz")
    out = g.evaluate(["pc.constraintTranslate", "pc.constraintRotate"])

    rad = {k: np.radians(v) for k, v in vals.items() if k in ("targetRotate", "targetJointOrient",
                                                                "targetRotateAxis", "targetOffsetRotate")}
    local = C.local_transform_matrix(vals["targetTranslate"], rad["targetRotate"], "zxy", rad["targetJointOrient"],
                                     rad["targetRotateAxis"], vals["targetRotatePivot"],
                                     vals["targetRotateTranslate"], vals["targetScale"])
    world = pm @ local
    cand_r = orthonormalize(world) @ euler_to_matrix(rad["targetOffsetRotate"], "xyz")
    cand_t = transform_points(world, vals["targetOffsetTranslate"])
    local_r = orthonormalize(cpim[:3, :3] @ cand_r)
    translate = C.translate_for_local_matrix(transform_points(cpim, cand_t), local_r, crp, crt)
    rotate = C.local_rotate_from_world(cand_r, cpim, np.radians(jo), np.radians(ra), "yxz")
    np.testing.assert_allclose(out["pc.constraintTranslate"], translate, atol=1e-9)
    # same rotation (compared as matrices: Euler triples may differ by whole turns)
    r_got = euler_to_matrix(np.radians(out["pc.constraintRotate"]), "yxz")
    np.testing.assert_allclose(r_got, euler_to_matrix(rotate, "yxz"), atol=1e-9)


# --------------------------------------------------------------------------- quaternion components
# The orient/parent tails hold quaternions as four contiguous component arrays; each step must
# equal autorig.math's packed function.



def test_weight_list_equals_normalized_weights():
    rng = np.random.default_rng(15)
    w = rng.uniform(-0.5, 1.0, (F, 3))
    w[2] = 0.0                                      # zero sum: rest pose, weights 0
    w[5] = -1.0
    elems = [(i, {"targetWeight": w[:, i]}) for i in range(3)]
    got, active = C._weight_list(elems)
    expected, expected_active = C.normalized_weights(w)
    np.testing.assert_allclose(np.stack(got, -1), expected, atol=1e-15)
    np.testing.assert_array_equal(active, expected_active)
    got, active = C._weight_list([(0, {"targetWeight": 2.0}), (1, {"targetWeight": w[:, 1]})])   # mixed
    expected, _ = C.normalized_weights(np.stack([np.full(F, 2.0), w[:, 1]], -1))
    np.testing.assert_allclose(np.stack(np.broadcast_arrays(*got), -1), expected, atol=1e-15)


def test_no_flip_blend_equals_a_frame_by_frame_construction():
    # two targets, one spinning several turns: per frame, each target takes the sign nearest its
    # previous frame's (the first frame: target 0's hemisphere), weighted sum, normalized
    rng = np.random.default_rng(16)
    frames = 300
    spin = Rotation.from_rotvec(np.outer(np.linspace(0, 5 * np.pi, frames), [0.3, 1.0, -0.2])).as_quat()
    q = np.stack([Rotation.random(1, random_state=rng).as_quat().repeat(frames, 0), spin], 1)
    q *= np.where(rng.uniform(size=(frames, 2, 1)) < 0.5, -1.0, 1.0)           # random input signs
    w = rng.uniform(0.2, 1.0, (frames, 2))
    w /= w.sum(-1, keepdims=True)
    got = C.blend_rotations(q, w, "noFlip")
    prev = [q[0, 0], q[0, 1] * (1.0 if q[0, 1] @ q[0, 0] >= 0 else -1.0)]
    for k in range(frames):
        cur = [q[k, i] * (1.0 if q[k, i] @ prev[i] >= 0 else -1.0) for i in range(2)]
        total = w[k, 0] * cur[0] + w[k, 1] * cur[1]
        np.testing.assert_allclose(got[k], total / np.linalg.norm(total), atol=1e-12)
        prev = cur


@pytest.mark.parametrize("interp", ["average", "noFlip", "shortest", "longest"])
def test_orient_constraint_two_targets_equals_math_library_construction(interp):
    # animated parent matrices (scaled, sheared), rotates, weights, constrained parent inverse and
    # joint orient: the node equals quat_from_matrix / quat_multiply / blend / local_rotate_from_world
    from autorig.math import euler_to_matrix, euler_to_quat, quat_multiply, quat_slerp

    rng = np.random.default_rng(17)
    frames = 40
    g = Graph()
    g.create_node("orientConstraint", "oc")
    g.set_attr("oc.interpType", interp)
    quats, weights = [], []
    for i, order in enumerate(("zxy", "xyz")):
        rot = rng.uniform(-180, 180, (frames, 3))
        pm = np.tile(np.eye(4), (frames, 1, 1))
        pm[:, :3, :3] = general_matrices(rng, frames)
        w = rng.uniform(0.1, 1.0, frames)
        g.set_attr(f"oc.target[{i}].targetRotate", rot)
        g.set_attr(f"oc.target[{i}].targetRotateOrder", order)
        g.set_attr(f"oc.target[{i}].targetParentMatrix", pm)
        g.set_attr(f"oc.target[{i}].targetWeight", w)
        quats.append(quat_multiply(quat_from_matrix(orthonormalize(pm[:, :3, :3])),
                                   euler_to_quat(np.radians(rot), order)))
        weights.append(w)
    cpim = np.tile(np.eye(4), (frames, 1, 1))
    cpim[:, :3, :3] = general_matrices(rng, frames)
    jo = rng.uniform(-90, 90, 3)
    g.set_attr("oc.constraintParentInverseMatrix", cpim)
    g.set_attr("oc.constraintJointOrient", jo)
    g.set_attr("oc.constraintRotateOrder", "yzx")
    out = np.radians(g.evaluate(["oc.constraintRotate"])["oc.constraintRotate"])

    w = np.stack(weights, -1)
    w /= w.sum(-1, keepdims=True)
    q0, q1 = quats
    if interp == "average":
        s = np.where(np.sum(q0 * q1, -1) < 0, -1.0, 1.0)[:, None]
        blended = w[:, :1] * q0 + w[:, 1:] * s * q1
    elif interp == "noFlip":
        blended = C.blend_rotations(np.stack(quats, 1), w, "noFlip")   # checked frame by frame above
    else:
        blended = quat_slerp(q0, q1, w[:, 1], interp)
    expected = C.local_rotate_from_world(quat_to_matrix(blended), cpim, np.radians(jo), None, "yzx")
    np.testing.assert_allclose(euler_to_matrix(out, "yzx"), euler_to_matrix(expected, "yzx"), atol=1e-10)


def test_parent_constraint_two_targets_equals_matrix_products():
    from autorig.math import euler_to_matrix, transform_points

    rng = np.random.default_rng(18)
    frames = 30
    g = Graph()
    g.create_node("parentConstraint", "pc")
    cand_q, cand_t = [], []
    for i in range(2):
        tr, rot = rng.normal(size=(frames, 3)), rng.uniform(-180, 180, (frames, 3))
        pm = np.tile(np.eye(4), (frames, 1, 1))
        pm[:, :3, :3] = general_matrices(rng, frames)
        pm[:, :3, 3] = rng.normal(size=(frames, 3))
        off_t, off_r = rng.normal(size=3), rng.uniform(-90, 90, 3)
        for k, v in (("targetTranslate", tr), ("targetRotate", rot), ("targetParentMatrix", pm),
                     ("targetOffsetTranslate", off_t), ("targetOffsetRotate", off_r)):
            g.set_attr(f"pc.target[{i}].{k}", v)
        world = pm @ C.local_transform_matrix(tr, np.radians(rot))
        cand_q.append(quat_from_matrix(orthonormalize(world) @ euler_to_matrix(np.radians(off_r))))
        cand_t.append(transform_points(world, off_t))
    g.set_attr("pc.target[1].targetWeight", 3.0)
    cpim = np.tile(np.eye(4), (frames, 1, 1))
    cpim[:, :3, :3] = general_matrices(rng, frames)
    cpim[:, :3, 3] = rng.normal(size=(frames, 3))
    g.set_attr("pc.constraintParentInverseMatrix", cpim)
    out = g.evaluate(["pc.constraintTranslate", "pc.constraintRotate"])
    s = np.where(np.sum(cand_q[0] * cand_q[1], -1) < 0, -1.0, 1.0)[:, None]
    blended = 0.25 * cand_q[0] + 0.75 * s * cand_q[1]
    r_world = quat_to_matrix(blended / np.linalg.norm(blended, axis=-1, keepdims=True))
    np.testing.assert_allclose(out["pc.constraintTranslate"],
                               transform_points(cpim, 0.25 * cand_t[0] + 0.75 * cand_t[1]), atol=1e-10)
    expected = C.local_rotate_from_world(r_world, cpim)
    np.testing.assert_allclose(euler_to_matrix(np.radians(out["pc.constraintRotate"])),
                               euler_to_matrix(expected), atol=1e-10)


def _orient_world_construction(pm, rot, order, jo_t, ra_t, offset, cpim, jo_c, ra_c):
    """The documented orientConstraint chain of one target, by packed matrices (autorig.math):
    ``W = GS(P) @ JO_t @ R @ RA_t``, times the offset, ``L = GS(cpim @ W)``, then
    ``inv(JO_c) @ L @ inv(RA_c)`` (all angles radians, xyz except ``order``)."""
    from autorig.math import euler_to_matrix

    w = orthonormalize(pm[..., :3, :3]) @ euler_to_matrix(jo_t) @ euler_to_matrix(rot, order) @ euler_to_matrix(ra_t)
    w = w @ euler_to_matrix(offset)
    local = orthonormalize(cpim[..., :3, :3] @ w)
    return np.swapaxes(euler_to_matrix(jo_c), -1, -2) @ local @ np.swapaxes(euler_to_matrix(ra_c), -1, -2)


@pytest.mark.parametrize("cpim_kind", ["identity", "constant", "animated"])
@pytest.mark.parametrize("with_offset", [False, True])
def test_orient_one_target_equals_the_documented_matrix_construction(cpim_kind, with_offset):
    """One target, weight 1: the node's direct matrix path (no quaternions, offset folded with the
    rotate axis when there is no parent space) equals the packed construction, including frames
    whose matrices are degenerate (a zero X axis: Gram–Schmidt's fallback)."""
    from autorig.math import euler_to_matrix

    rng = np.random.default_rng(41)
    frames = 48
    pm = np.tile(np.eye(4), (frames, 1, 1))
    pm[:, :3, :3] = general_matrices(rng, frames)
    pm[5, :3, 0] = 0.0                                        # degenerate target frame
    rot = np.radians(rng.uniform(-180, 180, (frames, 3)))
    jo_t, ra_t = np.radians(rng.uniform(-90, 90, 3)), np.radians(rng.uniform(-90, 90, 3))
    offset = np.radians(rng.uniform(-180, 180, 3)) if with_offset else np.zeros(3)
    jo_c, ra_c = np.radians(rng.uniform(-90, 90, 3)), np.radians(rng.uniform(-90, 90, 3))
    if cpim_kind == "identity":
        cpim = np.eye(4)
    elif cpim_kind == "constant":
        cpim = np.eye(4)
        cpim[:3, :3] = general_matrices(rng, 1)[0]
    else:
        cpim = np.tile(np.eye(4), (frames, 1, 1))
        cpim[:, :3, :3] = general_matrices(rng, frames)
        cpim[9, :3, 1] = cpim[9, :3, 0]                      # a rank-2 parent: degenerate product
    g = Graph()
    g.create_node("orientConstraint", "oc")
    for k, v in (("targetParentMatrix", pm), ("targetRotate", np.degrees(rot)), ("targetRotateOrder", "zxy"),
                 ("targetJointOrient", np.degrees(jo_t)), ("targetRotateAxis", np.degrees(ra_t))):
        g.set_attr(f"oc.target[0].{k}", v)
    for k, v in (("offset", np.degrees(offset)), ("constraintParentInverseMatrix", cpim),
                 ("constraintJointOrient", np.degrees(jo_c)), ("constraintRotateAxis", np.degrees(ra_c)),
                 ("constraintRotateOrder", "yxz")):
        g.set_attr(f"oc.{k}", v)
    out = np.radians(np.asarray(g.evaluate(["oc.constraintRotate"], chunk_size=16)["oc.constraintRotate"]))
    assert np.all(np.isfinite(out))
    expected = _orient_world_construction(pm, rot, "zxy", jo_t, ra_t, offset, cpim, jo_c, ra_c)
    np.testing.assert_allclose(euler_to_matrix(out, "yxz"), expected, atol=1e-9)


def _orient_graph(pms, weights, interp, cpim):
    g = Graph()
    g.create_node("orientConstraint", "oc")
    g.set_attr("oc.interpType", interp)
    for i, (pm, w) in enumerate(zip(pms, weights)):
        g.set_attr(f"oc.target[{i}].targetParentMatrix", pm)
        g.set_attr(f"oc.target[{i}].targetWeight", w)
    g.set_attr("oc.constraintParentInverseMatrix", cpim)
    g.set_attr("oc.constraintJointOrient", (10.0, -30.0, 45.0))
    return g


@pytest.mark.parametrize("interp", ["average", "shortest", "longest"])
def test_orient_weight_on_one_target_equals_the_general_blend(interp):
    """All the weight on one target in every frame (an IK/FK switch at rest): the node follows that
    target alone. The same inputs through the general noFlip blend (never shortcut) and a one-target
    constraint give the same rotation; weight on two targets in even one frame blends them all."""
    from autorig.math import euler_to_matrix

    rng = np.random.default_rng(42)
    frames = 50
    pms = []
    for _ in range(3):
        pm = np.tile(np.eye(4), (frames, 1, 1))
        pm[:, :3, :3] = general_matrices(rng, frames)
        pms.append(pm)
    cpim = np.tile(np.eye(4), (frames, 1, 1))
    cpim[:, :3, :3] = general_matrices(rng, frames)
    weights = [np.zeros(frames), rng.uniform(0.2, 2.0, frames), -np.ones(frames)]   # negative counts as 0
    weights[1][7] = 0.0                                       # a frame with no weight at all: the rest pose
    rest = (5.0, 6.0, 7.0)

    def run(interp_, pms_, weights_):
        g = _orient_graph(pms_, weights_, interp_, cpim)
        g.set_attr("oc.restRotate", rest)
        return np.radians(np.asarray(g.evaluate(["oc.constraintRotate"], chunk_size=16)["oc.constraintRotate"]))

    fast = run(interp, pms, weights)
    for other in (run("noFlip", pms, weights), run(interp, pms[1:2], weights[1:2])):
        np.testing.assert_allclose(euler_to_matrix(fast), euler_to_matrix(other), atol=1e-9)
    np.testing.assert_allclose(fast[7], np.radians(rest), atol=1e-12)
    # one frame with weight on target 0 too: a real blend there, the single target elsewhere
    weights[0] = np.zeros(frames)
    weights[0][20] = 1.0
    mixed = run(interp, pms, weights)
    keep = np.arange(frames) != 20
    np.testing.assert_allclose(euler_to_matrix(mixed[keep]), euler_to_matrix(fast[keep]), atol=1e-9)
    from autorig.math import quat_slerp

    q = [quat_from_matrix(orthonormalize(pm[20, :3, :3])) for pm in pms[:2]]
    t = weights[1][20] / (1.0 + weights[1][20])
    if interp == "average":
        s = -1.0 if q[0] @ q[1] < 0 else 1.0
        b = (1.0 - t) * q[0] + t * s * q[1]
        b /= np.linalg.norm(b)
    else:
        b = quat_slerp(q[0], q[1], t, interp)
    expected = C.local_rotate_from_world(quat_to_matrix(b), cpim[20], np.radians((10.0, -30.0, 45.0)))
    np.testing.assert_allclose(euler_to_matrix(mixed[20]), euler_to_matrix(expected), atol=1e-9)


def test_orient_no_flip_with_a_resting_target_carries_history_across_chunks():
    """noFlip keeps each target's history even while one target has no weight (it is never
    shortcut): a target turning through several half turns while weightless, then blended 50/50,
    gives the same result in one chunk and in chunks of 1 and 7 frames, and the blend of the
    whole tracks' sign-continuous quaternions."""
    frames = 120
    t = np.linspace(0.0, 1.0, frames)
    g = Graph()
    g.create_node("orientConstraint", "oc")
    g.set_attr("oc.interpType", "noFlip")
    g.set_attr("oc.target[0].targetRotate", np.stack([0 * t, 40.0 * t, 0 * t], -1))
    g.set_attr("oc.target[1].targetRotate", np.stack([720.0 * t, 0 * t, 0 * t], -1))
    w1 = np.where(np.arange(frames) < 60, 0.0, 1.0)
    g.set_attr("oc.target[1].targetWeight", w1)
    one = g.evaluate(["oc.constraintRotate"], chunk_size=frames)["oc.constraintRotate"]
    for chunk in (1, 7):
        np.testing.assert_allclose(g.evaluate(["oc.constraintRotate"], chunk_size=chunk)["oc.constraintRotate"], one,
                                   atol=1e-9)
    # the first half follows target 0 alone
    r = Rotation.from_euler("xyz", one, degrees=True)
    np.testing.assert_allclose(r[:60].as_matrix(), Rotation.from_euler("y", 40.0 * t[:60, None], degrees=True).as_matrix(),
                               atol=1e-9)
    # the blended half: each target's sign history runs through the weightless frames too, as
    # the noFlip blend of the whole tracks (checked frame by frame above) gives it
    q = np.stack([Rotation.from_euler("y", 40.0 * t[:, None], degrees=True).as_quat(),
                  Rotation.from_euler("x", 720.0 * t[:, None], degrees=True).as_quat()], 1)
    w = np.stack([np.ones(frames), w1], -1)
    blended = C.blend_rotations(q, w / w.sum(-1, keepdims=True), "noFlip")
    np.testing.assert_allclose(r.as_matrix(), quat_to_matrix(blended), atol=1e-9)


def test_parent_constraint_weight_on_one_target_equals_one_target():
    """parentConstraint with all the weight on one of two targets equals the one-target
    constraint (translation and rotation), and the general noFlip blend of the same inputs."""
    from autorig.math import euler_to_matrix

    rng = np.random.default_rng(43)
    frames = 30

    def build(n, interp="shortest"):
        g = Graph()
        g.create_node("parentConstraint", "pc")
        g.set_attr("pc.interpType", interp)
        r = np.random.default_rng(44)
        for i in range(2):
            pm = np.tile(np.eye(4), (frames, 1, 1))
            pm[:, :3, :3] = general_matrices(r, frames)
            pm[:, :3, 3] = r.normal(size=(frames, 3))
            if i >= n and n == 1:
                continue
            idx = i if n == 2 else 0
            for k, v in (("targetParentMatrix", pm), ("targetTranslate", r.normal(size=3)),
                         ("targetOffsetRotate", (10.0 * i, 20.0, -5.0)), ("targetOffsetTranslate", (0.5, 0.0, i))):
                g.set_attr(f"pc.target[{idx}].{k}", v)
        return g

    def run(g):
        g.set_attr("pc.constraintParentInverseMatrix", cpim)
        out = g.evaluate(["pc.constraintTranslate", "pc.constraintRotate"])
        return np.asarray(out["pc.constraintTranslate"]), np.radians(np.asarray(out["pc.constraintRotate"]))

    cpim = np.tile(np.eye(4), (frames, 1, 1))
    cpim[:, :3, :3] = general_matrices(rng, frames)
    two = build(2)
    two.set_attr("pc.target[1].targetWeight", np.zeros(frames))
    t2, r2 = run(two)
    t1, r1 = run(build(1))
    slow = build(2, "noFlip")
    slow.set_attr("pc.target[1].targetWeight", np.zeros(frames))
    t3, r3 = run(slow)
    for t, r in ((t1, r1), (t3, r3)):
        np.testing.assert_allclose(t2, t, atol=1e-10)
        np.testing.assert_allclose(euler_to_matrix(r2), euler_to_matrix(r), atol=1e-9)


def test_joint_euler_of_a_product_equals_the_packed_product():
    """``_joint_euler``: Euler of ``inv(JO) @ L @ right @ inv(RA)`` formed from seven entries, for
    constant and animated factors, equals matrix_to_euler of the packed product."""
    from autorig.math import euler_to_matrix, matrix_to_euler
    from autorig.math.components import matrix_components

    rng = np.random.default_rng(45)
    frames = 20
    L = Rotation.random(frames, random_state=rng).as_matrix()
    for jo, ra, right, order in ((np.zeros(3), np.zeros(3), None, "xyz"),
                                 (rng.uniform(-2, 2, 3), np.zeros(3), None, "zyx"),
                                 (np.zeros(3), rng.uniform(-2, 2, 3), euler_to_matrix(rng.uniform(-2, 2, 3)), "yzx"),
                                 (rng.uniform(-2, 2, 3), rng.uniform(-2, 2, 3),
                                  Rotation.random(frames, random_state=rng).as_matrix(), "xzy"),
                                 (np.array([0.0, 1e-18, 0.0]), rng.uniform(-2, 2, (frames, 3)), None, "zxy"),
                                 (rng.uniform(-2, 2, (frames, 3)), np.zeros(3), euler_to_matrix(rng.uniform(-2, 2, 3)),
                                  "yxz")):
        expected = np.swapaxes(euler_to_matrix(jo), -1, -2) @ L
        if right is not None:
            expected = expected @ right
        expected = expected @ np.swapaxes(euler_to_matrix(ra), -1, -2)
        got = C._joint_euler(matrix_components(L), jo, ra, order, right=right)
        np.testing.assert_allclose(euler_to_matrix(got, order), expected, atol=1e-12)
        np.testing.assert_allclose(got, matrix_to_euler(expected, order), atol=1e-9)
    # a constant L stays constant
    got = C._joint_euler(matrix_components(L[0]), np.array([0.3, 0.0, -0.2]), np.zeros(3), "xyz")
    assert got.shape == (3,)


@pytest.mark.parametrize("node", ["pointConstraint", "poleVectorConstraint"])
@pytest.mark.parametrize("space", ["identity", "animated"])
def test_point_and_pole_one_target_equal_the_documented_formulas(node, space):
    """One target (its pivot at the parent's origin, or offset from it), an identity or animated
    parent inverse, an offset, animated weights with weightless frames: pointConstraint's
    ``cpim @ P·rp + offset`` and poleVectorConstraint's ``cpim₃ (P·rp − S·t) + offset``, or the
    rest where no weight is set."""
    from autorig.math import transform_points, transform_vectors

    rng = np.random.default_rng(46)
    frames = 30
    pm = np.tile(np.eye(4), (frames, 1, 1))
    pm[:, :3, :3] = general_matrices(rng, frames)
    pm[:, :3, 3] = rng.normal(size=(frames, 3))
    cpim = np.eye(4) if space == "identity" else np.tile(np.eye(4), (frames, 1, 1))
    if space == "animated":
        cpim[:, :3, :3] = general_matrices(rng, frames)
        cpim[:, :3, 3] = rng.normal(size=(frames, 3))
    pivot_space = np.tile(np.eye(4), (frames, 1, 1))
    pivot_space[:, :3, :3] = general_matrices(rng, frames)
    weight = rng.uniform(0.5, 2.0, frames)
    weight[4] = 0.0
    offset, rest, rp = rng.normal(size=3), rng.normal(size=3), rng.normal(size=3)
    for local in (np.zeros(3), rng.normal(size=3)):
        g = Graph()
        g.create_node(node, "k")
        for k, v in (("target[0].targetParentMatrix", pm), ("target[0].targetTranslate", local),
                     ("target[0].targetWeight", weight), ("constraintParentInverseMatrix", cpim),
                     ("offset", offset), ("restTranslate", rest), ("constraintRotatePivot", rp)):
            g.set_attr(f"k.{k}", v)
        if node == "poleVectorConstraint":
            g.set_attr("k.pivotSpace", pivot_space)
        out = np.asarray(g.evaluate(["k.constraintTranslate"])["k.constraintTranslate"])
        world = transform_points(pm, local)
        if node == "pointConstraint":
            expected = transform_points(cpim, world) + offset - rp
        else:
            expected = transform_vectors(cpim, world - transform_points(pivot_space, rp)) + offset
        expected[4] = rest
        np.testing.assert_allclose(out, expected, atol=1e-10)
