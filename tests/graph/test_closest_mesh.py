"""MeshData.closest_point against a brute force written independently of it.

The reference measures every triangle in 3D: the foot of the perpendicular when it falls
inside (barycentric signs from sub-triangle areas), else the nearest of the three edge
segments (clamped projection). The mesh's answer must reach the same distance (it is exact,
not approximate) for random meshes, points on faces, edges and vertices, inside closed
meshes, far away, and on degenerate triangles.
"""

from __future__ import annotations

import numpy as np
import pytest

from autorig.graph import Graph
from autorig.graph.data import MeshData


def _segment_d2(p, a, b):
    ab = b - a
    length2 = np.einsum("...i,...i->...", ab, ab)
    t = np.einsum("...i,...i->...", p - a, ab)
    t = np.clip(np.divide(t, length2, out=np.zeros_like(t), where=length2 > 0), 0.0, 1.0)
    r = p - a - t[..., None] * ab
    return np.einsum("...i,...i->...", r, r)


def brute_distance(mesh: MeshData, q: np.ndarray) -> np.ndarray:
    """Distance (n,) from points q (n, 3) to the nearest triangle, testing all of them."""
    a, b, c = (mesh.vertices[mesh.faces[:, k]][None] for k in range(3))
    p = q[:, None, :]
    n = np.cross(b - a, c - a)
    nn = np.einsum("...i,...i->...", n, n)
    flat = nn > 1e-30
    unit = np.divide(n, np.sqrt(nn)[..., None], out=np.zeros_like(n), where=flat[..., None])
    height = np.einsum("...i,...i->...", p - a, unit)
    foot = p - height[..., None] * unit

    def side(x, y, z):
        return np.einsum("...i,...i->...", np.cross(y - x, z - x), n)

    inside = flat & (side(foot, b, c) >= 0) & (side(a, foot, c) >= 0) & (side(a, b, foot) >= 0)
    edges = np.minimum(np.minimum(_segment_d2(p, a, b), _segment_d2(p, b, c)), _segment_d2(p, c, a))
    return np.sqrt(np.where(inside, height ** 2, edges).min(axis=1))


def random_mesh(rng, n_tri=300, spread=2.0):
    """A triangle soup: random, overlapping, of mixed sizes and orientations."""
    centers = rng.uniform(-spread, spread, (n_tri, 1, 3))
    verts = (centers + rng.normal(size=(n_tri, 3, 3)) * rng.uniform(0.05, 0.8, (n_tri, 1, 1))).reshape(-1, 3)
    return MeshData(verts, np.arange(3 * n_tri).reshape(-1, 3))


def sphere(subdivisions=2, radius=1.0):
    import trimesh
    m = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    return MeshData(np.asarray(m.vertices), np.asarray(m.faces))


def check(mesh, q, atol=1e-12):
    """Both search paths against the brute force: the first lookup of a lone point takes the
    k-d tree, the second one its grid cell (built when reused)."""
    expect = brute_distance(mesh, q)
    first = mesh.closest_point(q)
    np.testing.assert_allclose(np.linalg.norm(first["position"] - q, axis=-1), expect, rtol=0, atol=atol)
    r = mesh.closest_point(q)
    got = np.linalg.norm(r["position"] - q, axis=-1)
    np.testing.assert_allclose(got, expect, rtol=0, atol=atol)
    np.testing.assert_allclose(r["position"], first["position"], atol=1e-9)
    # The reported face and barycentric coordinates describe the reported point.
    corners = mesh.vertices[mesh.faces[r["face"]]]
    np.testing.assert_allclose(np.einsum("nk,nkd->nd", r["barycentric"], corners), r["position"], atol=1e-12)
    assert np.all(r["barycentric"] >= -1e-12) and np.allclose(r["barycentric"].sum(-1), 1.0)
    return r


def test_random_soup_points_near_and_far():
    rng = np.random.default_rng(0)
    mesh = random_mesh(rng)
    q = rng.uniform(-3, 3, (2000, 3))
    q[:200] *= 10.0                                        # far outside the grid: k-d tree search
    check(mesh, q)
    slot = mesh._grid.lookup(q)
    assert np.all(slot[:200] == -1) and np.mean(slot[200:] >= 0) > 0.9   # both paths were taken


def test_points_on_faces_edges_and_vertices():
    rng = np.random.default_rng(1)
    mesh = sphere(2, 1.5)
    f = rng.integers(0, len(mesh.faces), 600)
    corners = mesh.vertices[mesh.faces[f]]
    w = rng.dirichlet((1.0, 1.0, 1.0), 600)
    w[200:400, 2] = 0.0                                    # on edges
    w[200:400] /= w[200:400].sum(-1, keepdims=True)
    w[400:] = np.eye(3)[rng.integers(0, 3, 200)]          # on vertices
    q = np.einsum("nk,nkd->nd", w, corners)
    r = check(mesh, q)
    assert np.all(np.linalg.norm(r["position"] - q, axis=-1) < 1e-12)
    # Slightly off the surface, both sides.
    normal = q / np.linalg.norm(q, axis=-1, keepdims=True)
    check(mesh, q + normal * rng.normal(scale=1e-7, size=(600, 1)))


def test_inside_a_closed_mesh_and_at_its_center():
    rng = np.random.default_rng(2)
    mesh = sphere(3)
    d = rng.normal(size=(500, 3))
    q = d / np.linalg.norm(d, axis=-1, keepdims=True) * rng.uniform(0.0, 1.3, (500, 1))
    q[0] = 0.0
    check(mesh, q)


def test_degenerate_triangles_measure_as_their_edges():
    v = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [0, 1, 0], [0, 1, 0], [3, 3, 3.0]])
    faces = np.array([[0, 1, 2],      # collinear
                      [3, 4, 1],      # two corners coincide
                      [5, 5, 5]])     # a point
    mesh = MeshData(v, faces)
    rng = np.random.default_rng(3)
    q = rng.uniform(-1, 4, (400, 3))
    check(mesh, q)
    r = mesh.closest_point(np.array([[3.0, 3.0, 4.0], [2.5, 0.0, 0.0], [0.5, 0.5, 1.0]]))
    np.testing.assert_allclose(r["position"], [[3, 3, 3], [2, 0, 0], [0.5, 0.5, 0]], atol=1e-12)


def test_ties_pick_the_lowest_face_and_repeat_exactly():
    # Two copies of one triangle: every point is equally close to both.
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0.0]])
    mesh = MeshData(v, np.array([[0, 1, 2], [0, 1, 2]]))
    q = np.random.default_rng(4).uniform(-1, 2, (300, 3))
    assert np.all(mesh.closest_point(q)["face"] == 0)
    # Same answer whatever else is in the batch (cells built in another order).
    big = sphere(3)
    q = np.random.default_rng(5).normal(size=(400, 3))
    first = MeshData(big.vertices, big.faces).closest_point(q)
    other = MeshData(big.vertices, big.faces)
    other.closest_point(q[::-1] * 1.01)
    second = other.closest_point(q)
    for key in first:
        np.testing.assert_array_equal(first[key], second[key])


def test_batched_shapes_and_animated_mesh_agree_with_constant():
    rng = np.random.default_rng(6)
    mesh = random_mesh(rng, 80, 1.0)
    q = rng.uniform(-1.5, 1.5, (4, 5, 3))
    r = mesh.closest_point(q)
    assert r["position"].shape == (4, 5, 3) and r["face"].shape == (4, 5)
    flat = mesh.closest_point(q.reshape(-1, 3))
    np.testing.assert_array_equal(r["position"].reshape(-1, 3), flat["position"])
    # The same geometry on every frame of an animated mesh: the brute-force path.
    animated = MeshData(np.broadcast_to(mesh.vertices, (4,) + mesh.vertices.shape), mesh.faces)
    ra = animated.closest_point(q[:, 0])
    np.testing.assert_allclose(ra["position"], mesh.closest_point(q[:, 0])["position"], atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(ra["position"] - q[:, 0], axis=-1),
                               brute_distance(mesh, q[:, 0]), atol=1e-12)


@pytest.mark.parametrize("shape", [(4, 3), (5, 4, 3), (2, 3, 4, 3), (4, 4, 3), (1, 3), (0, 4, 3)])
def test_animated_mesh_queries_broadcast_from_the_right_like_numpy(shape):
    """Queries against an animated mesh broadcast as numpy (and the curves and surfaces) do: the
    last leading axis is the frame, so point [..., f, :] is answered on frame f's mesh (each
    compared with that frame as a constant mesh: the grid and k-d tree path, not brute force)."""
    rng = np.random.default_rng(8)
    base = random_mesh(rng, 60, 1.0)
    verts = base.vertices[None] * rng.uniform(0.8, 1.2, (4, 1, 1)) + rng.normal(scale=0.1, size=(4, 1, 3))
    animated = MeshData(verts, base.faces)
    q = rng.uniform(-1.5, 1.5, shape)
    got = animated.closest_point(q)
    lead = np.broadcast_shapes(shape[:-1], (4,))
    assert got["position"].shape == lead + (3,) and got["face"].shape == lead
    q = np.broadcast_to(q, lead + (3,))
    for f in range(4):
        want = MeshData(verts[f], base.faces).closest_point(q[..., f, :])
        for key in ("position", "normal", "barycentric", "uv"):
            np.testing.assert_allclose(got[key][..., f, :], want[key], atol=1e-12, err_msg=key)
        np.testing.assert_array_equal(got["face"][..., f], want["face"])
        np.testing.assert_allclose(np.linalg.norm(got["position"][..., f, :] - q[..., f, :], axis=-1),
                                   brute_distance(MeshData(verts[f], base.faces), q[..., f, :].reshape(-1, 3)
                                                  ).reshape(lead[:-1]), atol=1e-12)


def test_animated_mesh_normals_are_the_whole_mesh_vertex_normals():
    """Normals summed only around the closest face equal the whole-mesh vertex normals."""
    rng = np.random.default_rng(9)
    base = sphere(1)
    F = 30
    verts = base.vertices[None] * rng.uniform(0.5, 2.0, (F, 1, 3))
    verts = verts + rng.normal(scale=0.05, size=verts.shape)
    q = rng.normal(size=(F, 3)) * 1.5
    r = MeshData(verts, base.faces).closest_point(q)
    whole = MeshData(verts, base.faces).vertex_normals                    # (F, V, 3)
    corners = base.faces[r["face"]]
    expect = np.einsum("fk,fkd->fd", r["barycentric"], whole[np.arange(F)[:, None], corners])
    expect /= np.linalg.norm(expect, axis=-1, keepdims=True)
    np.testing.assert_allclose(r["normal"], expect, atol=1e-12)


@pytest.mark.parametrize("scale", [1.0, 2.5])
def test_node_with_animated_similarity_matrix(scale):
    """A moving, uniformly scaled inputMatrix: the query moves into mesh space (the grid stays)."""
    rng = np.random.default_rng(7)
    mesh = sphere(2)
    F = 50
    angle = np.linspace(0, 3, F)
    m = np.tile(np.eye(4), (F, 1, 1))
    m[:, 0, 0], m[:, 0, 1], m[:, 1, 0], m[:, 1, 1] = np.cos(angle), -np.sin(angle), np.sin(angle), np.cos(angle)
    m[:, :3, :3] *= scale
    m[:, :3, 3] = rng.normal(size=(F, 3))
    q = m[:, :3, 3] + rng.normal(size=(F, 3)) * scale
    g = Graph()
    g.create_node("closestPointOnMesh", "c")
    g.set_attr("c.inMesh", mesh)
    g.set_attr("c.inputMatrix", m)
    out = g.evaluate(["c.position"], inputs={"c.inPosition": q})["c.position"]
    expect = np.array([brute_distance(MeshData(mesh.vertices @ m[k, :3, :3].T + m[k, :3, 3], mesh.faces),
                                      q[k:k + 1])[0] for k in range(F)])
    np.testing.assert_allclose(np.linalg.norm(out - q, axis=-1), expect, atol=1e-12 * scale)


def test_many_points_per_cell_are_pruned_exactly():
    """Clusters of points share cells (built at once); each point keeps only the candidates
    its own bound allows, and still finds the true closest triangle."""
    rng = np.random.default_rng(8)
    mesh = random_mesh(rng, 200, 1.0)
    cell = mesh._grid.cell
    centers = rng.uniform(-1.2, 1.2, (40, 1, 3))
    q = (centers + rng.uniform(-1.5, 1.5, (40, 50, 3)) * cell).reshape(-1, 3)
    r = mesh.closest_point(q)
    assert np.mean(mesh._grid.lookup(q) >= 0) > 0.9
    np.testing.assert_allclose(np.linalg.norm(r["position"] - q, axis=-1), brute_distance(mesh, q), atol=1e-12)


# ------------------------------------------------------------------ vertex normals

def scatter_add_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """The former formula of MeshData.vertex_normals: face normals (length 2·area) added to
    their corners one scatter-add per corner (np.add.at), then made unit (zero stays zero)."""
    a, b, c = (vertices[..., faces[:, k], :] for k in range(3))
    fn = np.moveaxis(np.cross(b - a, c - a), -2, 0)
    acc = np.zeros((vertices.shape[-2], *fn.shape[1:]))
    for k in range(3):
        np.add.at(acc, faces[:, k], fn)
    n = np.moveaxis(acc, 0, -2)
    length = np.linalg.norm(n, axis=-1, keepdims=True)
    return np.where(length > 1e-300, n / np.maximum(length, 1e-300), 0.0)


def awkward_mesh(rng, frames=None):
    """A sphere plus a degenerate face, a face listing one vertex twice and an unused vertex."""
    base = sphere(2)
    v = np.concatenate([base.vertices, [[2.0, 0, 0], [2.0, 0, 0], [3.0, 1, 0], [9.0, 9, 9]]])
    n = len(base.vertices)
    faces = np.concatenate([base.faces, [[n, n + 1, n + 2], [n + 2, n + 2, 0]]])
    if frames is not None:
        v = v[None] * rng.uniform(0.5, 2.0, (frames, 1, 3)) + rng.normal(scale=0.05, size=(frames, len(v), 3))
    return MeshData(v, faces)


@pytest.mark.parametrize("frames", [None, 1, 17])
def test_vertex_normals_equal_the_scatter_add_formula(frames):
    mesh = awkward_mesh(np.random.default_rng(10), frames)
    got = mesh.vertex_normals
    expect = scatter_add_normals(mesh.vertices, mesh.faces)
    assert got.shape == mesh.vertices.shape and got.flags.c_contiguous
    np.testing.assert_allclose(got, expect, rtol=0, atol=1e-14)
    assert np.all(got[..., -1, :] == 0.0)                                # the unused vertex: zero, no NaN
    if frames:
        # A frame slice (the graph's chunks) shares the incidence and gives the same normals.
        part = mesh.frame_slice(slice(frames // 2, frames))
        assert part._vertex_face_sum is mesh._vertex_face_sum
        np.testing.assert_array_equal(part.vertex_normals, got[frames // 2:])
        # The normals summed around a few vertices only agree with the whole-mesh ones.
        fresh = MeshData(mesh.vertices, mesh.faces)
        ids = np.tile([0, 5, mesh.vertices.shape[1] - 2], (frames, 1))
        np.testing.assert_allclose(fresh._normals_at(np.arange(frames), ids),
                                   got[np.arange(frames)[:, None], ids], rtol=0, atol=1e-15)


def test_a_non_finite_point_gets_a_nan_answer_not_an_error():
    """A NaN query (from a broken upstream input) must not stop the evaluation with scipy's
    "must be finite": it comes out NaN, and the finite points beside it keep their exact answer."""
    mesh = sphere()
    q = np.array([[0.1, 0.2, 2.0], [np.nan, 0.0, 0.0], [np.inf, 0.0, 0.0], [0.3, -0.4, 0.2]])
    with np.errstate(invalid="ignore"):
        out = mesh.closest_point(q)
    assert np.isnan(out["position"][1]).all()
    finite = [0, 3]
    got = np.linalg.norm(out["position"][finite] - q[finite], axis=-1)
    np.testing.assert_allclose(got, brute_distance(mesh, q[finite]), rtol=0, atol=1e-12)
