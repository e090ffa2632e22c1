"""autorig.math.triangles against a brute force written independently of it.

The reference measures each point–triangle pair in 3D: the foot of the perpendicular when it
falls inside the triangle (the signs of the three sub-triangle areas around it), else the
nearest of the three edge segments (clamped projections). Degenerate triangles (two or three
coincident corners, collinear corners) have no inside, so they measure as their edges.
"""

from __future__ import annotations

import numpy as np
import pytest

from autorig.math import triangles as T


def _dot(x, y):
    return np.einsum("...i,...i->...", x, y)


def segment_closest(p, a, b):
    """Closest point (..., 3) on segments a–b to p (a point where a == b)."""
    ab = b - a
    length2 = _dot(ab, ab)
    t = _dot(p - a, ab)
    t = np.clip(np.divide(t, length2, out=np.zeros_like(t), where=length2 > 0), 0.0, 1.0)
    return a + t[..., None] * ab


def brute_closest(p, a, b, c):
    """Closest point (..., 3) on triangles (a, b, c) to p, all (..., 3) broadcasting."""
    p, a, b, c = np.broadcast_arrays(p, a, b, c)
    n = np.cross(b - a, c - a)
    nn = _dot(n, n)
    flat = nn > 1e-30 * np.maximum(_dot(b - a, b - a), _dot(c - a, c - a)) ** 2
    unit = np.divide(n, np.sqrt(nn)[..., None], out=np.zeros_like(n), where=flat[..., None])
    foot = p - _dot(p - a, unit)[..., None] * unit

    def area(x, y, z):                      # signed (×2, along n) area of the sub-triangle x y z
        return _dot(np.cross(y - x, z - x), n)

    inside = flat & (area(foot, b, c) >= 0) & (area(a, foot, c) >= 0) & (area(a, b, foot) >= 0)
    best = foot.copy()
    best_d2 = np.where(inside, _dot(foot - p, foot - p), np.inf)
    for x, y in ((a, b), (b, c), (c, a)):
        s = segment_closest(p, x, y)
        d2 = _dot(s - p, s - p)
        closer = ~inside & (d2 < best_d2)
        best[closer], best_d2[closer] = s[closer], d2[closer]
    return best


def measure(p, a, b, c):
    """The kernels on one triangle per point: (d2 (n,), barycentric (n, 3), closest (n, 3))."""
    table = T.triangle_table(a, b, c)
    q = np.ascontiguousarray(np.asarray(p, dtype=np.float64).T)
    d2 = T.triangle_distance2(table, None, q)
    bary = T.triangle_barycentric(table, np.arange(len(p)), q).T
    closest = bary[:, :1] * a + bary[:, 1:2] * b + bary[:, 2:] * c
    return d2, bary, closest


def check_against_brute(p, a, b, c, atol=1e-12):
    d2, bary, closest = measure(p, a, b, c)
    expect = np.linalg.norm(brute_closest(p, a, b, c) - p, axis=-1)
    np.testing.assert_allclose(np.sqrt(d2), expect, rtol=0, atol=atol)
    np.testing.assert_allclose(np.linalg.norm(closest - p, axis=-1), expect, rtol=0, atol=atol)
    assert np.all(bary >= -1e-12) and np.allclose(bary.sum(-1), 1.0, atol=1e-12)
    return d2, bary, closest


def test_random_triangles_and_points_near_and_far():
    rng = np.random.default_rng(0)
    a, b, c = rng.normal(size=(3, 4000, 3))
    p = rng.normal(size=(4000, 3)) * rng.uniform(0.01, 5.0, (4000, 1))
    check_against_brute(p, a, b, c)


@pytest.mark.parametrize("kind", ["a == b", "b == c", "c == a", "a == b == c", "collinear", "c between a and b"])
def test_degenerate_triangles_measure_as_their_edges(kind):
    rng = np.random.default_rng(1)
    a, b, c = rng.normal(size=(3, 2000, 3))
    if kind == "a == b":
        b = a.copy()
    elif kind == "b == c":
        c = b.copy()
    elif kind == "c == a":
        c = a.copy()
    elif kind == "a == b == c":
        b, c = a.copy(), a.copy()
    elif kind == "collinear":
        c = a + rng.uniform(1.1, 3.0, (2000, 1)) * (b - a)              # beyond B
    else:
        c = a + rng.uniform(0.1, 0.9, (2000, 1)) * (b - a)              # inside the segment AB
    p = rng.normal(size=(2000, 3)) * 2.0
    d2, bary, closest = check_against_brute(p, a, b, c)
    assert np.all(np.isfinite(d2)) and np.all(np.isfinite(bary))


def test_zero_length_edge_regression():
    """A == B: the triangle is the segment A–C. Here the point lies beyond C, so its distance
    is |p − C| = |(−1, −2, 0)| = √5 (the Ericson-region kernel this replaces gave 10.72)."""
    a = b = np.array([[4.0, 2.0, -1.0]])
    c = np.array([[-4.0, -1.0, 2.0]])
    p = np.array([[-5.0, -3.0, 2.0]])
    d2, bary, closest = measure(p, a, b, c)
    np.testing.assert_allclose(d2, [5.0], rtol=1e-14)
    np.testing.assert_allclose(closest, c, atol=1e-14)
    np.testing.assert_allclose(bary[0, 2], 1.0, atol=1e-14)


def test_points_on_faces_edges_and_vertices_measure_zero_and_keep_their_weights():
    rng = np.random.default_rng(2)
    a, b, c = rng.normal(size=(3, 900, 3)) * 10.0 + 100.0               # far from the origin
    w = rng.dirichlet((1.0, 1.0, 1.0), 900)
    w[300:600, rng.integers(0, 3)] = 0.0                                 # on edges
    w[300:600] /= w[300:600].sum(-1, keepdims=True)
    w[600:] = np.eye(3)[rng.integers(0, 3, 300)]                         # on vertices
    p = w[:, :1] * a + w[:, 1:2] * b + w[:, 2:] * c
    d2, bary, closest = measure(p, a, b, c)
    # Differences of frame coordinates: on the surface the distance is rounding of the
    # coordinates (~1e-14 at 100), not the √ε ≈ 1e-6 of |ap|² − projection².
    assert np.sqrt(d2).max() < 1e-12
    np.testing.assert_allclose(closest, p, atol=1e-11)
    np.testing.assert_allclose(bary, w, atol=1e-11)


def test_off_plane_points_measure_their_height_inside_and_the_edge_outside():
    rng = np.random.default_rng(3)
    a, b, c = rng.normal(size=(3, 500, 3))
    n = np.cross(b - a, c - a)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    w = rng.dirichlet((2.0, 2.0, 2.0), 500)
    height = rng.uniform(-3, 3, 500)
    foot = w[:, :1] * a + w[:, 1:2] * b + w[:, 2:] * c
    d2, bary, closest = check_against_brute(foot + height[:, None] * n, a, b, c)
    np.testing.assert_allclose(np.sqrt(d2), np.abs(height), atol=1e-12)
    np.testing.assert_allclose(closest, foot, atol=1e-12)
    # Beyond edge AB in the plane, lifted: the edge's nearest point, whatever the height.
    mid = 0.5 * (a + b)
    out = mid - 0.5 * (c - mid)
    check_against_brute(out + height[:, None] * n, a, b, c)


def test_planar_triangles_in_2d_equal_the_lifted_3d_ones():
    rng = np.random.default_rng(4)
    a, b, c = rng.normal(size=(3, 1000, 2))
    b[:100] = a[:100]                                                    # degenerate ones too
    c[100:200] = a[100:200] + 2.0 * (b[100:200] - a[100:200])
    p = rng.normal(size=(1000, 2)) * 2
    lift = lambda x: np.concatenate([x, np.zeros((len(x), 1))], axis=1)  # noqa: E731
    table = T.triangle_table(a, b, c)
    q = np.ascontiguousarray(p.T)
    d2 = T.triangle_distance2(table, None, q)                            # two components: z = 0
    bary = T.triangle_barycentric(table, None, q).T
    expect = brute_closest(lift(p), lift(a), lift(b), lift(c))
    np.testing.assert_allclose(np.sqrt(d2), np.linalg.norm(expect - lift(p), axis=-1), rtol=0, atol=1e-12)
    closest, bary2 = T.closest_point_on_triangles(p, a, b, c)
    assert closest.shape == (1000, 2)
    np.testing.assert_allclose(closest, expect[:, :2], atol=1e-12)
    np.testing.assert_array_equal(bary2, bary)


def test_nearest_triangle_is_the_first_of_the_closest():
    rng = np.random.default_rng(5)
    corners = rng.normal(size=(60, 3, 3))
    corners[7] = corners[3]                                              # a duplicate: ties go to 3
    corners[11, 1] = corners[11, 0]                                      # a degenerate one
    a, b, c = corners[:, 0], corners[:, 1], corners[:, 2]
    table = T.triangle_table(a, b, c)
    p = rng.normal(size=(700, 3)) * 1.5
    p[:50] = corners[7].mean(axis=0)                                     # on the duplicated pair
    dist = np.linalg.norm(brute_closest(p[:, None], a, b, c) - p[:, None], axis=-1)   # (n, 60)
    tri, d2 = T.nearest_triangle(table, p)
    np.testing.assert_allclose(np.sqrt(d2), dist.min(axis=1), rtol=0, atol=1e-12)
    np.testing.assert_allclose(dist[np.arange(len(p)), tri], dist.min(axis=1), rtol=0, atol=1e-12)
    assert np.all(tri[:50] == 3)
    # Among given candidates only.
    cand = np.sort(rng.choice(60, size=(700, 9)), axis=1)
    tri, d2 = T.nearest_triangle(table, p, cand)
    sub = np.take_along_axis(dist, cand, axis=1)
    np.testing.assert_allclose(np.sqrt(d2), sub.min(axis=1), rtol=0, atol=1e-12)
    assert np.all(np.any(cand == tri[:, None], axis=1))
    # In blocks: many points against many triangles give the same answers.
    big = T.triangle_table(*(np.repeat(x, 50, axis=0) for x in (a, b, c)))          # 3000 triangles
    tri_big, d2_big = T.nearest_triangle(big, p)
    np.testing.assert_array_equal(tri_big // 50, T.nearest_triangle(table, p)[0])
    np.testing.assert_array_equal(tri_big % 50, 0)                       # first of 50 equal copies
    np.testing.assert_allclose(d2_big, T.nearest_triangle(table, p)[1], rtol=0, atol=0)


def test_closest_point_on_triangles_broadcasts():
    rng = np.random.default_rng(6)
    p = rng.normal(size=(5, 1, 3))
    a, b, c = rng.normal(size=(3, 1, 7, 3))
    closest, bary = T.closest_point_on_triangles(p, a, b, c)
    assert closest.shape == (5, 7, 3) and bary.shape == (5, 7, 3)
    np.testing.assert_allclose(closest, brute_closest(p, a, b, c), atol=1e-12)
    np.testing.assert_allclose(np.einsum("...k,...kd->...d", bary, np.stack(np.broadcast_arrays(a, b, c), -2)[0]),
                               closest, atol=1e-12)
    # A collinear triangle by hand: the point (0.5, 1, 0) is 1 above the segment (0,0,0)–(2,0,0).
    q, w = T.closest_point_on_triangles([0.5, 1.0, 0.0], [0.0, 0, 0], [1.0, 0, 0], [2.0, 0, 0])
    np.testing.assert_allclose(q, [0.5, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(w @ np.array([[0.0, 0, 0], [1.0, 0, 0], [2.0, 0, 0]]), q, atol=1e-15)


def test_corners_must_be_2d_or_3d_rows():
    with pytest.raises(ValueError, match=r"\(T, 2\) or \(T, 3\)"):
        T.triangle_table(np.zeros((4, 4)), np.zeros((4, 4)), np.zeros((4, 4)))
