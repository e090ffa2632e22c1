"""matrix_product: the batched 4×4 product, against numpy's matmul frame by frame."""

import numpy as np
import pytest

from autorig.math import matrix_product


@pytest.mark.parametrize("a_frames, b_frames", [(None, None), (5, None), (None, 5), (5, 5)])
def test_matrix_product_equals_matmul(a_frames, b_frames):
    rng = np.random.default_rng(3)
    a = rng.normal(size=(4, 4) if a_frames is None else (a_frames, 4, 4))
    b = rng.normal(size=(4, 4) if b_frames is None else (b_frames, 4, 4))
    got = matrix_product(a, b)
    frames = a_frames or b_frames
    if frames is None:
        expected = np.array([[sum(a[i, k] * b[k, j] for k in range(4)) for j in range(4)] for i in range(4)])
    else:
        aa = np.broadcast_to(a, (frames, 4, 4))
        bb = np.broadcast_to(b, (frames, 4, 4))
        expected = np.stack([aa[f] @ bb[f] for f in range(frames)])
    assert got.shape == expected.shape
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-12)


def test_matrix_product_of_a_strided_view():
    rng = np.random.default_rng(4)
    a = rng.normal(size=(6, 4, 4))[::2]          # not contiguous
    b = rng.normal(size=(4, 4))
    np.testing.assert_allclose(matrix_product(a, b), a @ b, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(matrix_product(b, a), b @ a, rtol=1e-12, atol=1e-12)
