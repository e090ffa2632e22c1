"""constraints.surface_normal_at_closest on NURBS surfaces: the normal normalize(S_u × S_v) written
out on the closest point's own partials is bit-identical to nurbs.surface_normal on them, agrees
with a central-difference normal, and frames on a collapsed edge (S_u × S_v = 0) still get
surface_normal's nudged normal."""

import numpy as np

from autorig.graph.data import NurbsSurfaceData
from autorig.graph.nodes.constraints import surface_normal_at_closest


def _bumpy():
    rng = np.random.default_rng(8)
    gx, gy = np.meshgrid(np.linspace(0, 4, 5), np.linspace(0, 4, 5), indexing="ij")
    return NurbsSurfaceData.uniform(np.stack([gx, gy, rng.normal(size=(5, 5)) * 0.4], -1), 3, 3)


def _fan():
    """A bicubic surface whose u = 0 row of CVs is one point (S_v = 0 along that edge)."""
    r = np.linspace(0.0, 2.0, 5)[:, None]
    a = np.linspace(0.0, 1.5, 5)[None, :]
    cvs = np.stack([r * np.cos(a), r * np.sin(a), 0.3 * r * np.sin(3 * a)], -1)
    return NurbsSurfaceData.uniform(cvs, 3, 3)


def test_bit_identical_to_surface_normal_on_the_same_partials():
    surf = _bumpy()
    rng = np.random.default_rng(2)
    q = np.c_[rng.uniform(-0.5, 4.5, (300, 2)), rng.uniform(-1.0, 1.0, 300)]
    got = surface_normal_at_closest(surf, q)
    u, v, _, _, s_u, s_v = surf.closest_point_coherent(q, partials=True)
    assert np.array_equal(got, surf.normal(u, v, (s_u, s_v)))
    # and the normal itself, by central differences of the surface at the closest parameters
    h = 1e-6
    n = np.cross(surf.point(u + h, v) - surf.point(u - h, v), surf.point(u, v + h) - surf.point(u, v - h))
    np.testing.assert_allclose(got, n / np.linalg.norm(n, axis=-1, keepdims=True), atol=1e-6)


def test_constant_query_gives_a_constant_normal():
    surf = _bumpy()
    q = np.array([1.3, 2.2, 0.8])
    got = surface_normal_at_closest(surf, q)
    assert got.shape == (3,)
    u, v, _, _, s_u, s_v = surf.closest_point_coherent(q, partials=True)
    assert np.array_equal(got, surf.normal(u, v, (s_u, s_v)))


def test_collapsed_edge_frames_take_the_nudged_normal():
    surf = _fan()
    q = np.array([[-0.5, -0.2, 0.3], [-0.3, -0.4, 0.2], [1.2, 0.9, 0.5]])   # two at the apex, one inside
    u, v, _, _, s_u, s_v = surf.closest_point_coherent(q, partials=True)
    n = np.linalg.norm(np.cross(s_u, s_v), axis=-1)
    assert np.all(n[:2] <= 1e-14) and n[2] > 1e-3   # the fallback is exercised
    got = surface_normal_at_closest(surf, q)
    assert np.array_equal(got, surf.normal(u, v, (s_u, s_v)))
    np.testing.assert_allclose(np.linalg.norm(got, axis=-1), 1.0, atol=1e-12)
    # at the apex: the limit of the normals just off it along the same v (central differences at u = 1e-3)
    h, u1 = 1e-6, np.full(2, 1e-3)
    d = np.cross(surf.point(u1 + h, v[:2]) - surf.point(u1 - h, v[:2]),
                 surf.point(u1, v[:2] + h) - surf.point(u1, v[:2] - h))
    np.testing.assert_allclose(got[:2], d / np.linalg.norm(d, axis=-1, keepdims=True), atol=1e-2)


def _constraint(targets, q, weights):
    from autorig.graph import Graph

    g = Graph()
    g.create_node("normalConstraint", "nc")
    for i, (surf, w) in enumerate(zip(targets, weights)):
        g.set_attr(f"nc.target[{i}].targetGeometry", surf)
        g.set_attr(f"nc.target[{i}].targetWeight", w)
    g.set_attr("nc.restRotate", (10.0, 20.0, 30.0))
    return g.evaluate(["nc.constraintRotate"], inputs={"nc.constraintTranslate": q})["nc.constraintRotate"]


def test_one_target_weight_scales_out_and_zero_weight_keeps_the_rest_pose():
    surf = _bumpy()
    rng = np.random.default_rng(6)
    q = np.c_[rng.uniform(0.5, 3.5, (40, 2)), rng.uniform(0.5, 1.5, 40)]
    unit = _constraint([surf], q, [1.0])
    w = np.where(np.arange(40) % 7 == 3, 0.0, 2.5)
    got = _constraint([surf], q, [w])
    on = w > 0
    np.testing.assert_array_equal(got[on], unit[on])                     # w / Σw = 1
    np.testing.assert_allclose(got[~on], np.tile([10.0, 20.0, 30.0], ((~on).sum(), 1)), atol=1e-12)   # degrees
    # two targets on the same surface sum to the same normal (the stacked weighted sum)
    np.testing.assert_allclose(_constraint([surf, surf], q, [1.0, 3.0]), unit, atol=1e-12)
