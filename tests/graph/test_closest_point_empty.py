"""MeshData.closest_point on zero queries: empty results of the documented shapes and dtypes.

A batch of no points (constant mesh: points (…, 0, …, 3); animated mesh: no frames) takes the
same paths as any other batch (the grid's lookup, the k-d tree, the brute force over frames)
and must come back as empty arrays shaped like the points, with the dtypes a non-empty batch
has, and leave the mesh's search state as it was.
"""

from __future__ import annotations

import numpy as np
import pytest

from autorig.graph.data import MeshData
from autorig.graph.nodes.constraints import surface_normal_at_closest, uv_pin_frames

TRAILING = {"position": (3,), "face": (), "barycentric": (3,), "normal": (3,), "uv": (2,), "vertex": ()}


def sphere(subdivisions=2):
    import trimesh
    m = trimesh.creation.icosphere(subdivisions=subdivisions)
    return MeshData(np.asarray(m.vertices), np.asarray(m.faces), uvs=np.asarray(m.vertices)[:, :2])


def one_triangle():
    return MeshData(np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]), np.array([[0, 1, 2]]))


def assert_empty_like(result, lead, reference):
    """``result`` has every key of ``reference`` (a non-empty answer), each shaped ``lead`` +
    its documented trailing shape, with the reference's dtype, and holds nothing."""
    assert set(result) == set(reference) == set(TRAILING)
    for key, value in result.items():
        assert value.shape == lead + TRAILING[key], key
        assert value.dtype == reference[key].dtype, key


@pytest.mark.parametrize("make", [one_triangle, sphere])
@pytest.mark.parametrize("shape", [(0, 3), (2, 0, 3), (0, 5, 3)])
def test_a_constant_mesh_answers_no_points_with_empty_arrays(make, shape):
    mesh = make()
    q = np.random.default_rng(0).normal(size=(40, 3))
    reference = make().closest_point(q)
    assert_empty_like(mesh.closest_point(np.zeros(shape)), shape[:-1], reference)
    # The search state is untouched: the next batch is answered as on a fresh mesh, and an
    # empty batch after cells were built (every lookup in built cells) is still empty.
    for _ in range(2):                                                   # seen, then built cells
        got = mesh.closest_point(q)
        for key in reference:
            np.testing.assert_array_equal(got[key], reference[key])
        assert_empty_like(mesh.closest_point(np.zeros(shape)), shape[:-1], reference)


def test_the_kdtree_search_of_no_points_finds_no_faces():
    face = sphere()._closest_kdtree(np.zeros((0, 3)))
    assert face.shape == (0,) and face.dtype == np.int64


@pytest.mark.parametrize("normals", [False, True])
@pytest.mark.parametrize("query", [np.zeros(3), np.zeros((0, 3))])
def test_an_animated_mesh_of_no_frames_answers_with_empty_arrays(normals, query):
    base = sphere(1)
    given = base.vertex_normals if normals else None
    animated = MeshData(np.stack([base.vertices, 2.0 * base.vertices]), base.faces, base.uvs,
                        None if given is None else np.stack([given, given]))
    reference = animated.closest_point(np.array([[0.0, 0.0, 3.0], [0.1, 2.5, 0.0]]))
    none = animated.frame_slice(slice(2, 2))                              # the same mesh over no frames
    assert none.frames == 0
    assert_empty_like(none.closest_point(query), (0,), reference)


def test_a_transformed_mesh_and_the_normal_at_closest_answer_no_points():
    mesh = sphere()
    m = np.diag([1.0, 2.0, 3.0, 1.0])                                    # not a similarity: a new mesh
    reference = mesh.closest_point(np.ones((1, 3)))
    assert_empty_like(mesh.transformed(m).closest_point(np.zeros((0, 3))), (0,), reference)
    normal = surface_normal_at_closest(mesh, np.zeros((0, 3)))
    assert normal.shape == (0, 3) and normal.dtype == np.float64


@pytest.mark.parametrize("shape", [(0,), (2, 0)])
def test_a_uv_pin_of_no_parameters_gives_no_frames(shape):
    pos, frame = uv_pin_frames(sphere(), np.zeros(shape), np.zeros(shape))
    assert pos.shape == shape + (3,) and frame.shape == shape + (3, 3)
