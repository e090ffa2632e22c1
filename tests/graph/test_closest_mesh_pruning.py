"""The closest-point grid's pruning bounds, checked against brute force.

Each built cell keeps c* (the mesh point nearest its center) and, per candidate triangle, the
tangent plane of its distance function at the center; candidates that no point of the cell
can be closest to are dropped when the cell is built. Every bound must hold for every point of
the cell: sampled densely here (corners and faces of the cube too), on meshes whose cells lie
on, near and far from the surface.

The true distances come from the textbook's point–triangle closest point (Ericson, *Real-Time
Collision Detection*, 5.1.5: the Voronoi regions of the three corners, the three edges and the
face, tested in turn), not from the kernel the search itself uses
(:func:`autorig.math.triangles.triangle_distance2`, in the triangle's own frame).
"""

from __future__ import annotations

import numpy as np
import pytest

from autorig.graph.data import MeshData


def sphere(subdivisions=2):
    import trimesh
    m = trimesh.creation.icosphere(subdivisions=subdivisions)
    return MeshData(np.asarray(m.vertices), np.asarray(m.faces))


def soup(rng, n_tri=120):
    centers = rng.uniform(-1, 1, (n_tri, 1, 3))
    verts = (centers + rng.normal(size=(n_tri, 3, 3)) * rng.uniform(0.05, 0.5, (n_tri, 1, 1))).reshape(-1, 3)
    return MeshData(verts, np.arange(3 * n_tri).reshape(-1, 3))


def closest_on_triangle(p, a, b, c):
    """The point (…, 3) of triangle abc nearest to p (all (…, 3), broadcast), by Voronoi regions:
    corner a, corner b, edge ab, corner c, edge ac, edge bc, else the face (Ericson 5.1.5)."""
    dot = lambda x, y: np.einsum("...i,...i->...", x, y)                  # noqa: E731
    ab, ac, ap, bp, cp = b - a, c - a, p - a, p - b, p - c
    d1, d2, d3, d4, d5, d6 = dot(ab, ap), dot(ac, ap), dot(ab, bp), dot(ac, bp), dot(ab, cp), dot(ac, cp)
    vc, vb, va = d1 * d4 - d3 * d2, d5 * d2 - d1 * d6, d3 * d6 - d5 * d4
    with np.errstate(divide="ignore", invalid="ignore"):                  # only the chosen region's counts
        on_ab = a + (d1 / (d1 - d3))[..., None] * ab
        on_ac = a + (d2 / (d2 - d6))[..., None] * ac
        on_bc = b + ((d4 - d3) / ((d4 - d3) + (d5 - d6)))[..., None] * (c - b)
        total = va + vb + vc
        on_face = a + (vb / total)[..., None] * ab + (vc / total)[..., None] * ac
    regions = [(d1 <= 0) & (d2 <= 0), (d3 >= 0) & (d4 <= d3), (vc <= 0) & (d1 >= 0) & (d3 <= 0),
               (d6 >= 0) & (d5 <= d6), (vb <= 0) & (d2 >= 0) & (d6 <= 0), (va <= 0) & (d4 >= d3) & (d5 >= d6)]
    points = [a, b, on_ab, c, on_ac, on_bc]
    shape = np.broadcast_shapes(p.shape, a.shape)
    return np.select([np.broadcast_to(r[..., None], shape) for r in regions],
                     [np.broadcast_to(x, shape) for x in points], np.broadcast_to(on_face, shape))


def all_distances(mesh, p, block=2048):
    """(n, T) distance of every point p (n, 3) to every triangle (all pairs, in blocks of points)."""
    a, b, c = (mesh.vertices[mesh.faces[:, k]][None] for k in range(3))  # (1, T, 3)
    out = np.empty((len(p), len(mesh.faces)))
    for start in range(0, len(p), block):
        q = p[start:start + block, None]                                  # (m, 1, 3)
        out[start:start + block] = np.linalg.norm(q - closest_on_triangle(q, a, b, c), axis=-1)
    return out


def test_the_textbook_distance_on_a_triangle_by_hand():
    # The unit right triangle in z = 0: one point over each of its seven regions, 1 above the plane.
    a, b, c = np.zeros(3), np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])
    p = np.array([[-1, -1, 1], [2, -1, 1], [0.5, -2, 1], [-1, 3, 1], [-2, 0.5, 1], [1, 1, 1], [0.25, 0.25, 1.0]])
    want = np.array([[0, 0, 0], [1, 0, 0], [0.5, 0, 0], [0, 1, 0], [0, 0.5, 0], [0.5, 0.5, 0], [0.25, 0.25, 0]])
    np.testing.assert_allclose(closest_on_triangle(p, a, b, c), want, atol=1e-15)


def cell_samples(grid, slot, rng, per_cell=40):
    """Points of the cells ``slot``: random ones plus the cube's corners and face centers."""
    half = 0.5 * grid.cell
    unit = np.concatenate([rng.uniform(-1, 1, (per_cell, 3)),
                           np.array(np.meshgrid(*[[-1, 1]] * 3)).reshape(3, -1).T,
                           np.concatenate([np.eye(3), -np.eye(3)])])
    centers = grid.center[:, slot].T                                     # (cells, 3)
    return (centers[:, None] + unit[None] * half * (1 - 1e-9)).reshape(-1, 3), len(unit)


@pytest.mark.parametrize("make, spread", [(lambda rng: sphere(2), 1.4), (soup, 1.5)])
def test_every_bound_holds_at_every_point_of_built_cells(make, spread):
    rng = np.random.default_rng(11)
    mesh = make(rng)
    q = rng.uniform(-spread, spread, (600, 3))
    mesh.closest_point(np.repeat(q, 2, axis=0))                          # each cell reused: built
    grid = mesh._grid
    slot = grid.lookup(q)
    slot = np.unique(slot[slot >= 0])
    assert len(slot) > 100
    p, per = cell_samples(grid, slot, rng)
    d = all_distances(mesh, p)                                           # (points, T)
    nearest = d.min(axis=1)
    owner = np.repeat(slot, per)
    # c* is on the mesh: an upper bound of the distance from every point
    cstar = grid.nearest[:, owner].T
    assert np.all(np.linalg.norm(p - cstar, axis=1) >= nearest - 1e-12)
    for i, s in enumerate(slot):
        rows = slice(i * per, (i + 1) * per)
        run = slice(grid.start[s], grid.start[s] + grid.count[s])
        faces = grid.faces[run]
        # the closest triangle of every point is a candidate of its cell (pruning dropped no winner)
        winners = d[rows].argmin(axis=1)
        best = d[rows][np.arange(per), winners]
        assert np.all(np.min(d[rows][:, faces], axis=1) <= best + 1e-12)
        # each candidate's tangent plane never exceeds its distance
        gap = p[rows] - grid.center[:, s]
        lower = grid.plane[0, run][None] + gap @ grid.plane[1:, run]
        assert np.all(lower <= d[rows][:, faces] + 1e-12)


def test_cells_far_from_the_surface_keep_few_candidates_and_answer_exactly():
    # Points a fifth of the radius off a sphere: the build-time pruning leaves two or three
    # candidates per cell, and the answers equal the brute force's.
    rng = np.random.default_rng(12)
    mesh = sphere(3)
    d = rng.normal(size=(3000, 3))
    q = d / np.linalg.norm(d, axis=-1, keepdims=True) * rng.uniform(0.8, 1.2, (3000, 1))
    first = mesh.closest_point(q)                                        # k-d tree: cells seen
    second = mesh.closest_point(q)                                       # cells built, grid answers
    grid = mesh._grid
    slot = grid.lookup(q)
    assert np.all(slot >= 0) and grid.count[slot].mean() < 4.5
    expect = all_distances(mesh, q).min(axis=1)
    for r in (first, second):
        np.testing.assert_allclose(np.linalg.norm(r["position"] - q, axis=1), expect, rtol=0, atol=1e-12)
    for key in first:
        np.testing.assert_array_equal(first[key], second[key])


def test_points_in_one_cell_in_any_order_give_the_same_answers():
    # the grid sorts points by cell internally: the answers follow the input order
    rng = np.random.default_rng(13)
    mesh = sphere(2)
    q = rng.normal(size=(500, 3))
    mesh.closest_point(np.repeat(q, 2, axis=0))
    r = mesh.closest_point(q)
    perm = rng.permutation(len(q))
    rp = mesh.closest_point(q[perm])
    for key in r:
        np.testing.assert_array_equal(rp[key], r[key][perm])


@pytest.mark.parametrize("margin", [0.0, 0.05])
def test_centroid_search_skips_only_triangles_farther_than_the_first_plus_margin(margin):
    # Triangles of mixed sizes (centroid-to-corner radii 0.05 … 0.5): a triangle left
    # unmeasured (inf) must be farther than the first centroid's triangle plus the margin, and
    # the measured ones carry their true squared distances.
    rng = np.random.default_rng(14)
    mesh = soup(rng, 200)
    p = rng.uniform(-1.5, 1.5, (300, 3))
    dist, idx, d2 = mesh._centroid_search(p, 24, margin)
    truth = all_distances(mesh, p)[np.arange(len(p))[:, None], idx]            # (300, 24)
    centroids = mesh.vertices[mesh.faces].mean(axis=1)
    np.testing.assert_allclose(dist, np.linalg.norm(p[:, None] - centroids[idx], axis=-1), atol=1e-12)
    skipped = np.isinf(d2)
    assert 0.2 < skipped.mean() < 0.95                                            # the bound does prune
    assert not skipped[:, 0].any()
    assert np.all(truth[skipped] > (truth[:, :1] + margin).repeat(24, axis=1)[skipped])
    np.testing.assert_allclose(np.sqrt(d2[~skipped]), truth[~skipped], rtol=0, atol=1e-12)
