"""autorig.math.components over any number of leading axes (the nodes' hot paths pass (F,) and
(F, n) batches): its conversions and copies against the packed math functions (an independent
implementation), with contiguous rows out, and ``components_shape`` broadcasting mixed entries as
``np.broadcast_shapes`` does (its one-shape shortcut must not hide a mismatch)."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from autorig.math import components as MC
from autorig.math import euler_to_matrix, euler_to_quat, orthonormalize


@pytest.mark.parametrize("lead", [(7,), (5, 4)])
@pytest.mark.parametrize("order", ["xyz", "zyx", 4])
def test_euler_components_are_contiguous_rows_for_any_leading_axes(lead, order):
    angles = np.random.default_rng(3).uniform(-4.0, 4.0, lead + (3,))
    q = MC.euler_to_cquat(angles, order)
    m = MC.euler_to_components(angles, order)
    for x in (*q, *(e for row in m for e in row)):
        assert x.shape == lead and x.flags["C_CONTIGUOUS"]
    np.testing.assert_allclose(MC.quat_pack(q), euler_to_quat(angles, order), atol=1e-14)
    np.testing.assert_allclose(MC.matrix_from_components(m), euler_to_matrix(angles, order), atol=1e-14)


@pytest.mark.parametrize("lead", [(6,), (3, 2)])
def test_split_and_copied_components_are_contiguous_rows(lead):
    rng = np.random.default_rng(4)
    m = np.zeros(lead + (4, 4))
    m[..., :3, :3] = Rotation.random(int(np.prod(lead)), random_state=rng).as_matrix().reshape(lead + (3, 3)) * 2.0
    m[..., :3, 3] = rng.normal(size=lead + (3,))
    m[..., 3, 3] = 1.0
    q = rng.normal(size=lead + (4,))
    for x in MC.quat_split(q):
        assert x.shape == lead and x.flags["C_CONTIGUOUS"]
    np.testing.assert_array_equal(MC.quat_pack(MC.quat_split(q)), q)
    lin, shift = MC.affine_components(m)
    np.testing.assert_array_equal(MC.matrix_from_components(lin), m[..., :3, :3])
    np.testing.assert_array_equal(MC.vector_from_components(shift), m[..., :3, 3])
    gs = MC.orthonormal_components(m)
    for x in (e for row in gs for e in row):
        assert x.shape == lead
    np.testing.assert_allclose(MC.matrix_from_components(gs), orthonormalize(m[..., :3, :3]), atol=1e-15)


def test_components_shape_broadcasts_mixed_entries_as_numpy():
    a, b = np.ones(5), np.ones((2, 1))
    assert MC.components_shape((a, a, a)) == (5,)
    assert MC.components_shape((1.0, 2.0, 3.0)) == ()
    assert MC.components_shape((a, 1.0, a)) == (5,)
    assert MC.components_shape(((a, 0.0, None), (b, 1.0, a), (1.0, 0.0, 0.0))) == np.broadcast_shapes((5,), (2, 1))
    assert MC.components_shape() == ()
    with pytest.raises(ValueError):
        MC.components_shape((np.ones(5), np.ones(4), 0.0))
