"""Component-form 3×3 matrices and quaternions (autorig.math.components) against the packed
functions of autorig.math they repeat, on general, degenerate and every-branch inputs."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from autorig.math import components as MC
from autorig.math import orthonormalize, quat_from_matrix, quat_to_matrix

F = 64
ORDERS = ("xyz", "yzx", "zxy", "xzy", "yxz", "zyx")


def general_matrices(rng, n=F):
    """Rotations times non-uniform scale plus shear: what a parent matrix may hold."""
    m = Rotation.random(n, random_state=rng).as_matrix() * rng.uniform(0.3, 3.0, (n, 1, 3))
    return m + rng.normal(size=(n, 3, 3)) * 0.3


def test_gram_schmidt_on_components_equals_orthonormalize():
    rng = np.random.default_rng(1)
    m = general_matrices(rng)
    m[3, :, 0] = 0.0                       # zero X column
    m[7, :, 1] = 2.5 * m[7, :, 0]          # Y along X
    got = MC.matrix_from_components(MC.components_orthonormalize(MC.matrix_components(m)))
    np.testing.assert_allclose(got, orthonormalize(m), atol=1e-12)
    regular = MC.matrix_from_components(MC.components_orthonormalize(MC.matrix_components(np.delete(m, [3, 7], axis=0))))
    np.testing.assert_allclose(regular, orthonormalize(np.delete(m, [3, 7], axis=0)), atol=1e-12)


def test_shepperd_on_components_equals_quat_from_matrix_on_every_branch():
    rng = np.random.default_rng(2)
    r = Rotation.random(F, random_state=rng).as_matrix()
    # 180° turns about each axis pick the x, y and z branches; identity the w branch
    r[:4] = [np.diag([1.0, -1, -1]), np.diag([-1.0, 1, -1]), np.diag([-1.0, -1, 1]), np.eye(3)]
    np.testing.assert_allclose(MC.components_to_quat(MC.matrix_components(r)), quat_from_matrix(r), atol=1e-12)
    small = Rotation.from_rotvec(rng.normal(size=(F, 3)) * 0.3).as_matrix()  # all in the w branch
    np.testing.assert_allclose(MC.components_to_quat(MC.matrix_components(small)), quat_from_matrix(small), atol=1e-12)


def test_quaternion_to_components_equals_quat_to_matrix():
    rng = np.random.default_rng(3)
    q = rng.normal(size=(F, 4)) * rng.uniform(0.1, 3.0, (F, 1))   # not unit: the 2/|q|² form
    np.testing.assert_allclose(MC.matrix_from_components(MC.quat_to_components(q)), quat_to_matrix(q), atol=1e-12)
    q[5] = 0.0                                                     # zero quaternion: identity
    got = MC.matrix_from_components(MC.quat_to_components(q))
    np.testing.assert_allclose(got[5], np.eye(3), atol=0)
    np.testing.assert_allclose(got, quat_to_matrix(q), atol=1e-12)


@pytest.mark.parametrize("kinds", [("anim", "anim"), ("const", "anim"), ("anim", "const"), ("sparse", "anim")])
def test_component_product_equals_matmul(kinds):
    rng = np.random.default_rng(4)
    mats = {"anim": general_matrices(rng), "const": general_matrices(rng, 1)[0],
            "sparse": np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -2.0], [0.0, 3.0, 0.0]])}
    a, b = mats[kinds[0]], mats[kinds[1]]
    got = MC.matrix_from_components(MC.components_matmul(MC.matrix_components(a), MC.matrix_components(b)))
    np.testing.assert_allclose(got, a @ b, atol=1e-12)
    got_arrays = MC.matrix_from_components(MC.components_matmul(a, b))      # array factors are accepted too
    np.testing.assert_allclose(got_arrays, a @ b, atol=1e-12)


def test_component_quaternion_product_equals_quat_multiply():
    rng = np.random.default_rng(10)
    a, b = rng.normal(size=(F, 4)), rng.normal(size=(F, 4))
    from autorig.math import quat_multiply

    np.testing.assert_allclose(MC.quat_pack(MC.cquat_multiply(MC.quat_split(a), MC.quat_split(b))), quat_multiply(a, b), atol=1e-14)
    # a constant factor (floats) times an animated one
    np.testing.assert_allclose(MC.quat_pack(MC.cquat_multiply(MC.quat_split(a[0]), MC.quat_split(b))), quat_multiply(a[0], b),
                               atol=1e-14)


@pytest.mark.parametrize("order", ORDERS)
def test_component_euler_conversions_equal_the_math_functions(order):
    from autorig.math import euler_to_matrix, euler_to_quat

    rng = np.random.default_rng(11)
    angles = rng.uniform(-4.0, 4.0, (F, 3))
    np.testing.assert_allclose(MC.quat_pack(MC.euler_to_cquat(angles, order)), euler_to_quat(angles, order), atol=1e-14)
    np.testing.assert_allclose(MC.matrix_from_components(MC.euler_to_components(angles, order)), euler_to_matrix(angles, order),
                               atol=1e-14)
    # constants go through the math functions
    np.testing.assert_allclose(MC.quat_pack(MC.euler_to_cquat(angles[0], order)), euler_to_quat(angles[0], order),
                               atol=1e-15)
    np.testing.assert_allclose(MC.matrix_from_components(MC.euler_to_components(angles[0], order)),
                               euler_to_matrix(angles[0], order), atol=1e-15)


@pytest.mark.parametrize("order", ORDERS)
def test_euler_of_components_equals_matrix_to_euler_also_at_gimbal_lock(order):
    from autorig.math import euler_to_matrix, matrix_to_euler

    rng = np.random.default_rng(12)
    angles = rng.uniform(-3.0, 3.0, (F, 3))
    from autorig.math.euler import rotation_order_axes

    j = rotation_order_axes(order)[1]
    angles[:6, j] = np.pi / 2                       # gimbal lock: θj = ±90°
    angles[6:9, j] = -np.pi / 2
    angles[9] = 0.0                                 # identity: zeros must come out as +0.0
    m = euler_to_matrix(angles, order)
    got = MC.components_to_euler(MC.matrix_components(m), order)
    expected = matrix_to_euler(m, order)
    np.testing.assert_allclose(got, expected, atol=1e-12)
    assert not np.any(np.signbit(got[9]))
    np.testing.assert_allclose(euler_to_matrix(got, order), m, atol=1e-12)      # the same rotations
    # per-frame rotation orders go through the math version
    orders = np.arange(F) % 6
    np.testing.assert_allclose(MC.components_to_euler(MC.matrix_components(m), orders), matrix_to_euler(m, orders), atol=1e-12)


@pytest.mark.parametrize("path", ["shortest", "longest"])
def test_component_slerp_equals_quat_slerp(path):
    from autorig.math import quat_slerp

    rng = np.random.default_rng(13)
    a = Rotation.random(F, random_state=rng).as_quat()
    b = Rotation.random(F, random_state=rng).as_quat()
    b[:3] = a[:3]                                   # b = a: on the long path a full turn
    b[3:6] = -a[3:6]                                # b = -a
    t = rng.uniform(0.0, 1.0, F)
    expected = quat_slerp(a, b, t, path)
    for unit in (False, True):
        got = MC.quat_pack(MC.cquat_slerp(MC.quat_split(a), MC.quat_split(b), t, path, unit=unit))
        np.testing.assert_allclose(got, expected, atol=1e-12)
    scaled = MC.quat_pack(MC.cquat_slerp(MC.quat_split(a * 3.0), MC.quat_split(b * 0.5), t, path))   # normalized first
    np.testing.assert_allclose(scaled, expected, atol=1e-12)


def test_gram_schmidt_of_a_product_equals_orthonormalize_of_matmul():
    rng = np.random.default_rng(14)
    a, b = general_matrices(rng), general_matrices(rng)
    b[4, :, 0] = 0.0                                # the product's X column vanishes: the full fallback
    got = MC.matrix_from_components(MC.components_orthonormal_product(MC.contiguous_components(a), MC.matrix_components(b)))
    np.testing.assert_allclose(got, orthonormalize(a @ b), atol=1e-12)
    const = general_matrices(rng, 1)[0]
    np.testing.assert_allclose(MC.matrix_from_components(MC.components_orthonormal_product(MC.matrix_components(const), MC.matrix_components(b))), orthonormalize(const @ b),
                               atol=1e-12)


def test_component_slerp_of_unit_quaternions_with_equal_and_opposite_ends():
    from autorig.math import quat_from_axis_angle, quat_slerp

    rng = np.random.default_rng(5)
    a = quat_from_axis_angle(rng.normal(size=(50, 3)), rng.uniform(-3, 3, 50))
    b = quat_from_axis_angle(rng.normal(size=(50, 3)), rng.uniform(-3, 3, 50))
    b[:5] = a[:5]                                               # equal ends
    b[5:10] = -a[5:10]                                          # same rotation, other sign
    t = rng.uniform(0, 1, 50)
    ours = np.array(MC.cquat_slerp(a.T.copy(), b.T.copy(), t, unit=True)).T
    ref = quat_slerp(a, b, t)
    np.testing.assert_allclose(ours * np.sign(np.sum(ours * ref, -1))[:, None], ref, atol=1e-12)


def test_orthonormal_apply_equals_orthonormalize_times_vector():
    from autorig.math import orthonormalize

    rng = np.random.default_rng(3)
    m = np.zeros((50, 4, 4))
    m[:, :3, :3] = rng.normal(size=(50, 3, 3))     # sheared, scaled, sometimes mirrored
    m[:, 3, 3] = 1.0
    for v in ((0.0, 1.0, 0.0), (1.0, -2.0, 0.5)):
        want = orthonormalize(m) @ np.array(v)
        got = np.stack(np.broadcast_arrays(*MC.orthonormal_apply(m, v)), -1)
        np.testing.assert_allclose(got, want, atol=1e-14)
    m[7, :3, 0] = 0.0                                # zero X column: the general function's fallback
    m[9, :3, 1] = 2.0 * m[9, :3, 0]                  # Y along X
    want = orthonormalize(m) @ np.array([0.3, 1.0, -1.0])
    got = np.stack(MC.orthonormal_apply(m, (0.3, 1.0, -1.0)), -1)
    np.testing.assert_allclose(got, want, atol=1e-14)
    assert np.all(np.isfinite(got))


def test_component_dot_and_cross_equal_numpy():
    rng = np.random.default_rng(7)
    a, b = rng.normal(size=(50, 3)), rng.normal(size=(50, 3))
    np.testing.assert_allclose(MC.components_dot(a.T, b.T), np.einsum("ij,ij->i", a, b), rtol=0, atol=1e-14)
    np.testing.assert_allclose(np.stack(MC.components_cross(a.T, b.T), axis=-1), np.cross(a, b), rtol=0, atol=1e-14)
    assert MC.components_cross((1.0, 0.0, 0.0), (0.0, 1.0, 0.0)) == (0.0, 0.0, 1.0)   # floats stay floats
