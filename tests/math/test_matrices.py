"""autorig.math.matrices: compose/decompose round trips (with shear), inverses, transforms, look_at_frame."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from autorig.math import (
    frame_from_axes,
    affine_inverse,
    compose,
    compose_trs,
    decompose,
    decompose_trs,
    euler_to_matrix,
    identity,
    look_at_frame,
    quat_from_axis_angle,
    quat_to_matrix,
    rigid_inverse,
    rotation_matrix3_to4,
    scale_matrix,
    shear_matrix,
    transform_points,
    transform_vectors,
    translation_matrix,
)

angle = st.floats(-np.pi, np.pi, allow_nan=False)
angles3 = arrays(np.float64, 3, elements=angle)
trans3 = arrays(np.float64, 3, elements=st.floats(-100, 100, allow_nan=False))
scale3 = arrays(np.float64, 3, elements=st.floats(0.05, 20, allow_nan=False))
shear3 = arrays(np.float64, 3, elements=st.floats(-2, 2, allow_nan=False))


def test_identity_shapes():
    assert identity().shape == (4, 4)
    assert identity((2, 3)).shape == (2, 3, 4, 4)
    np.testing.assert_array_equal(identity(5)[3], np.eye(4))


def test_elementary_matrices_by_hand():
    t = translation_matrix([1, 2, 3])
    np.testing.assert_allclose(t[:3, 3], [1, 2, 3])
    np.testing.assert_allclose(transform_points(t, [1, 1, 1]), [2, 3, 4])
    np.testing.assert_allclose(transform_vectors(t, [1, 1, 1]), [1, 1, 1])  # directions ignore translation
    s = scale_matrix([2, 3, 4])
    np.testing.assert_allclose(transform_points(s, [1, 1, 1]), [2, 3, 4])
    sh = shear_matrix([0.5, 0.25, 2.0])  # Maya (xy, xz, yz)
    np.testing.assert_allclose(sh[:3, :3], [[1, 0.5, 0.25], [0, 1, 2.0], [0, 0, 1]])
    np.testing.assert_allclose(transform_points(sh, [0, 1, 1]), [0.75, 3.0, 1.0])
    r = rotation_matrix3_to4(euler_to_matrix([0, 0, np.pi / 2]))
    np.testing.assert_allclose(transform_points(r, [1, 0, 0]), [0, 1, 0], atol=1e-15)
    assert r[3].tolist() == [0, 0, 0, 1]


def test_compose_is_t_r_sh_s_product():
    t, sc, sh = np.array([1.0, -2, 3]), np.array([2.0, 0.5, 3.0]), np.array([0.1, -0.3, 0.2])
    r = euler_to_matrix([0.3, -0.7, 1.1])
    expected = translation_matrix(t) @ rotation_matrix3_to4(r) @ shear_matrix(sh) @ scale_matrix(sc)
    np.testing.assert_allclose(compose(t, r, sc, sh), expected, atol=1e-14)


@given(trans3, angles3, scale3, shear3)
@settings(max_examples=200, deadline=None)
def test_decompose_compose_round_trip_with_shear(t, e, s, sh):
    r = euler_to_matrix(e, "zxy")
    d = decompose(compose(t, r, s, sh))
    np.testing.assert_allclose(d.translate, t, atol=1e-9)
    np.testing.assert_allclose(d.rotation, r, atol=1e-8)
    np.testing.assert_allclose(d.scale, s, rtol=1e-8)
    np.testing.assert_allclose(d.shear, sh, atol=1e-8)


@given(trans3, angles3, scale3, shear3, st.integers(0, 2))
@settings(max_examples=100, deadline=None)
def test_mirror_goes_onto_one_scale_axis(t, e, s, sh, axis):
    s = s.copy()
    s[axis] *= -1.0
    m = compose(t, euler_to_matrix(e), s, sh)
    d = decompose(m)
    assert np.linalg.det(d.rotation) == pytest.approx(1.0)
    assert d.scale[0] > 0 and d.scale[1] > 0 and d.scale[2] < 0
    np.testing.assert_allclose(compose(*d), m, atol=1e-8 * np.abs(m).max())


def test_decompose_reports_zero_shear_for_trs():
    m = compose_trs([1, 2, 3], quat_from_axis_angle([1, 1, 0], 0.7), [1, 2, 3])
    assert np.all(np.abs(decompose(m).shear) < 1e-14)


def test_decompose_degenerate_scale_is_finite():
    m = compose([1, 2, 3], euler_to_matrix([0.1, 0.2, 0.3]), [0.0, 2.0, 3.0])
    zero = np.zeros((4, 4))
    d0 = decompose(zero)
    for d, src in ((decompose(m), m), (decompose(compose(scale=[2, 0, 3])), None), (d0, None)):
        for part in d:
            assert np.all(np.isfinite(part))
        np.testing.assert_allclose(d.rotation @ d.rotation.T, np.eye(3), atol=1e-12)
        if src is not None:
            np.testing.assert_allclose(compose(*d), src, atol=1e-12)


@given(trans3, angles3, scale3)
@settings(max_examples=200, deadline=None)
def test_compose_trs_round_trip(t, e, s):
    q = quat_from_axis_angle(e, np.linalg.norm(e))
    t2, q2, s2 = decompose_trs(compose_trs(t, q, s))
    np.testing.assert_allclose(t2, t, atol=1e-9)
    np.testing.assert_allclose(s2, s, rtol=1e-8)
    assert abs(abs(q2 @ q) - 1.0) < 1e-9  # same rotation up to sign


def test_compose_broadcasts_without_inventing_frames():
    assert compose_trs([0, 0, 0], [0, 0, 0, 1], [1, 1, 1]).shape == (4, 4)
    q = quat_from_axis_angle([0, 0, 1], np.linspace(0, 1, 7))
    m = compose_trs([1, 2, 3], q, [1, 1, 1])
    assert m.shape == (7, 4, 4)
    np.testing.assert_allclose(m[:, :3, 3], np.broadcast_to([1, 2, 3], (7, 3)))
    d = decompose(m)
    assert d.translate.shape == (7, 3) and d.rotation.shape == (7, 3, 3)


def test_rigid_and_affine_inverse():
    rng = np.random.default_rng(3)
    q = rng.normal(size=(20, 4))
    rigid = compose_trs(rng.normal(size=(20, 3)), q, np.ones(3))
    np.testing.assert_allclose(rigid_inverse(rigid) @ rigid, identity(20), atol=1e-12)
    affine = compose(rng.normal(size=(20, 3)), quat_to_matrix(q), rng.uniform(0.1, 3, (20, 3)),
                     rng.uniform(-1, 1, (20, 3)))
    np.testing.assert_allclose(affine_inverse(affine), np.linalg.inv(affine), atol=1e-9)


def test_affine_inverse_singular_is_finite():
    m = scale_matrix([1.0, 0.0, 2.0])
    inv = affine_inverse(m)
    assert np.all(np.isfinite(inv))
    np.testing.assert_allclose(inv[:3, :3], np.diag([1.0, 0.0, 0.5]))  # pseudo-inverse


def test_transform_points_batched():
    rng = np.random.default_rng(4)
    m = compose_trs(rng.normal(size=(5, 3)), rng.normal(size=(5, 4)), [1, 2, 3])
    p = rng.normal(size=(5, 3))
    h = np.concatenate([p, np.ones((5, 1))], axis=1)
    np.testing.assert_allclose(transform_points(m, p), np.einsum("nij,nj->ni", m, h)[:, :3])
    # one matrix, many points
    pts = rng.normal(size=(10, 3))
    np.testing.assert_allclose(transform_points(m[0], pts), (m[0, :3, :3] @ pts.T).T + m[0, :3, 3])


@pytest.mark.parametrize("aim_axis,up_axis", [((1, 0, 0), (0, 1, 0)), ((0, 0, 1), (1, 0, 0)),
                                              ((0, -1, 0), (0, 0, 1)), ((1, 0, 0), (0, 0, -1))])
def test_look_at_frame_points_axes(aim_axis, up_axis):
    rng = np.random.default_rng(5)
    aim = rng.normal(size=(50, 3))
    up = rng.normal(size=(50, 3))
    r = look_at_frame(aim, up, aim_axis, up_axis)
    np.testing.assert_allclose(r @ np.swapaxes(r, -1, -2), np.broadcast_to(np.eye(3), (50, 3, 3)), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(r), 1.0)
    aimed = r @ np.asarray(aim_axis, float)
    np.testing.assert_allclose(aimed, aim / np.linalg.norm(aim, axis=1, keepdims=True), atol=1e-12)
    # up_axis lands in the aim/up plane, on up's side: perpendicular to aim × up, positive dot with up.
    upped = r @ np.asarray(up_axis, float)
    np.testing.assert_allclose(np.sum(upped * np.cross(aim, up), axis=1), 0.0, atol=1e-9)
    assert np.all(np.sum(upped * up, axis=1) > 0)


def test_look_at_frame_degenerate_is_finite():
    r = look_at_frame([[0, 0, 3], [0, 0, 0], [1, 0, 0]], [[0, 0, 1], [0, 1, 0], [0, 0, 0]])
    assert np.all(np.isfinite(r))
    np.testing.assert_allclose(r @ np.swapaxes(r, -1, -2), np.broadcast_to(np.eye(3), (3, 3, 3)), atol=1e-12)
    np.testing.assert_allclose(r[0] @ [1, 0, 0], [0, 0, 1])  # aim honoured even with up ∥ aim
    np.testing.assert_allclose(r[1], np.eye(3))  # zero aim: world-aligned


def test_decompose_mixed_batch_with_degenerate_rows():
    r = euler_to_matrix([[0.1, 0.2, 0.3], [1.0, -0.5, 2.0], [0.0, 0.0, 0.0], [0.3, 0.3, 0.3]])
    scales = np.array([[1.0, 2.0, 3.0], [0.0, 2.0, 3.0], [2.0, 0.0, 3.0], [0.0, 0.0, 0.0]])
    m = compose(np.zeros(3), r, scales)
    d = decompose(m)
    for part in d:
        assert np.all(np.isfinite(part))
    np.testing.assert_allclose(np.linalg.det(d.rotation), 1.0)
    np.testing.assert_allclose(d.scale, scales, atol=1e-12)
    np.testing.assert_allclose(compose(*d), m, atol=1e-12)
    np.testing.assert_allclose(d.rotation[0], r[0], atol=1e-12)  # the regular row is untouched


# ---------------------------------------------------------------- frame_from_axes

_AXIS_PAIRS = [(a, b) for a in range(3) for b in range(3) if a != b]


@pytest.mark.parametrize("primary_axis, secondary_axis", _AXIS_PAIRS)
def test_frame_from_axes_columns_and_handedness(primary_axis, secondary_axis):
    rng = np.random.default_rng(primary_axis * 3 + secondary_axis)
    p = rng.normal(size=(200, 3))
    s = rng.normal(size=(200, 3))
    r = frame_from_axes(p, s, primary_axis, secondary_axis)
    np.testing.assert_allclose(r @ np.swapaxes(r, -1, -2), np.broadcast_to(np.eye(3), r.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(r), 1.0, atol=1e-12)
    p_hat = p / np.linalg.norm(p, axis=-1, keepdims=True)
    np.testing.assert_allclose(r[:, :, primary_axis], p_hat, atol=1e-12)
    # Gram–Schmidt by hand: the secondary column is s minus its projection on p̂, normalized.
    s_perp = s - np.sum(s * p_hat, axis=-1, keepdims=True) * p_hat
    np.testing.assert_allclose(r[:, :, secondary_axis], s_perp / np.linalg.norm(s_perp, axis=-1, keepdims=True),
                               atol=1e-12)


def test_frame_from_axes_keeps_constants_constant_and_broadcasts():
    r = frame_from_axes((0.0, 0.0, 2.0), (1.0, 0.0, 0.0))
    assert r.shape == (3, 3)
    # Columns: X = (0, 0, 1), Y = (1, 0, 0), Z = X × Y = (0, 1, 0).
    np.testing.assert_allclose(r[:, 0], [0, 0, 1])
    np.testing.assert_allclose(r[:, 1], [1, 0, 0])
    np.testing.assert_allclose(r[:, 2], [0, 1, 0])
    frames = frame_from_axes(np.tile([0.0, 0.0, 2.0], (5, 1)), (1.0, 0.0, 0.0))
    assert frames.shape == (5, 3, 3)
    np.testing.assert_allclose(frames, np.broadcast_to(r, (5, 3, 3)))


def test_frame_from_axes_degenerate_input_is_finite_and_documented():
    # Zero primary: the world axis of the primary column (X) unless a fallback is given.
    r = frame_from_axes((0.0, 0.0, 0.0), (0.0, 1.0, 0.0))
    np.testing.assert_allclose(r, np.eye(3), atol=1e-15)
    r = frame_from_axes((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), fallback=(0.0, 0.0, 1.0))
    np.testing.assert_allclose(r[:, 0], [0, 0, 1])
    np.testing.assert_allclose(r[:, 1], [1, 0, 0])
    # Secondary parallel to the primary (or zero): the world axis least parallel to the primary.
    for secondary in [(0.0, 3.0, 0.0), (0.0, 0.0, 0.0), (0.0, -1e-20, 0.0)]:
        r = frame_from_axes((0.0, 1.0, 0.0), secondary)
        assert np.all(np.isfinite(r))
        np.testing.assert_allclose(r[:, 0], [0, 1, 0])
        np.testing.assert_allclose(r[:, 1], [1, 0, 0])      # X is least parallel to Y
        np.testing.assert_allclose(np.linalg.det(r), 1.0)
    with pytest.raises(ValueError):
        frame_from_axes((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), 1, 1)


def test_affine_inverse_batch_with_a_singular_row_and_constant():
    rng = np.random.default_rng(9)
    m = compose(rng.normal(size=(5, 3)), euler_to_matrix(rng.uniform(-3, 3, (5, 3))), rng.uniform(0.5, 2, (5, 3)))
    m[2, :3, :3] = [[1.0, 2.0, 3.0], [2.0, 4.0, 6.0], [0.0, 1.0, 1.0]]  # rank 2
    inv = affine_inverse(m)
    for k in (0, 1, 3, 4):
        np.testing.assert_allclose(inv[k], np.linalg.inv(m[k]), atol=1e-12)
        np.testing.assert_allclose(affine_inverse(m[k]), inv[k], atol=1e-15)
    pinv = np.linalg.pinv(m[2, :3, :3])
    np.testing.assert_allclose(inv[2, :3, :3], pinv, atol=1e-12)
    np.testing.assert_allclose(inv[2, :3, 3], -pinv @ m[2, :3, 3], atol=1e-12)
    np.testing.assert_allclose(inv[..., 3, :], np.broadcast_to([0.0, 0.0, 0.0, 1.0], (5, 4)))


def test_rigid_inverse_matches_the_affine_inverse_for_any_batch_shape():
    from autorig.math import euler_to_matrix
    rng = np.random.default_rng(4)
    for lead in ((), (7,), (2, 3)):
        m = compose(rng.normal(size=lead + (3,)), euler_to_matrix(rng.uniform(-3, 3, lead + (3,)), "zxy"))
        np.testing.assert_allclose(rigid_inverse(m), np.linalg.inv(m), atol=1e-12)
        assert rigid_inverse(m).shape == lead + (4, 4)
    assert np.array_equal(rigid_inverse(np.eye(4)), np.eye(4))


def test_rigid_inverse_of_one_matrix_has_the_batched_bits():
    # one matrix takes plain arithmetic; it must give exactly what the same matrix gives in a batch
    from autorig.math import euler_to_matrix
    rng = np.random.default_rng(14)
    m = compose(rng.normal(size=(50, 3)) * 10.0 ** rng.uniform(-3, 3, (50, 1)),
                euler_to_matrix(rng.uniform(-3, 3, (50, 3)), "xyz"))
    batched = rigid_inverse(m)
    for k in (0, 17, 49):
        one = rigid_inverse(m[k])
        assert one.shape == (4, 4) and one.dtype == np.float64
        assert np.array_equal(one.view(np.int64), batched[k].view(np.int64))


def test_is_rigid_accepts_rotations_and_translations_only():
    from autorig.math import euler_to_matrix, is_rigid
    rng = np.random.default_rng(5)
    r = euler_to_matrix(rng.uniform(-3, 3, 3), "yxz")
    assert is_rigid(compose(rng.normal(size=3), r))
    assert is_rigid(compose(None, r @ np.diag([1.0, 1.0, -1.0])))   # a mirror is orthonormal: Rᵀ inverts it
    assert not is_rigid(compose(None, r, [1.0, 1.0, 1.0 + 1e-9]))
    assert not is_rigid(compose(None, r, None, [1e-9, 0.0, 0.0]))
    projective = np.eye(4)
    projective[3, 0] = 0.5
    assert not is_rigid(projective)
    assert not is_rigid(np.full((4, 4), np.nan))
    assert not is_rigid(np.broadcast_to(np.eye(4), (2, 4, 4)))
