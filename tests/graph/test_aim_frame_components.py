"""The aim frame on contiguous components (constraints._aim_frame_animated): the same bits as the
packed steps it repeats (normalize, cross, frame_from_axes), the same history in ``carry``, and
no answer (the general path) for degenerate frames."""

import numpy as np
import pytest

from autorig.graph.nodes.constraints import _aim_frame_animated, _aim_rotation_comp
from autorig.math import cross, frame_from_axes, normalize
from autorig.math.components import matrix_from_components


def _packed_frame(aim, up):
    """The packed reference: the general path's steps for a non-degenerate batch."""
    a, u = normalize(aim), normalize(up)
    return frame_from_axes(a, u), a[-1], normalize(cross(normalize(cross(a, u)[-1]), a[-1]))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_bit_identical_to_the_packed_steps(seed):
    rng = np.random.default_rng(seed)
    aim = rng.normal(size=(257, 3)) * rng.uniform(0.01, 100.0, size=(257, 1))
    up = rng.normal(size=(257, 3))
    carry = {}
    got = matrix_from_components(_aim_frame_animated(aim, up, carry))
    frame, last_aim, last_up = _packed_frame(aim, up)
    assert np.array_equal(got, frame)
    assert np.array_equal(carry["aim"], last_aim) and np.array_equal(carry["up"], last_up)


@pytest.mark.parametrize("up", [(0.0, 1.0, 0.0), (0.3, -2.0, 0.7)])
def test_constant_up_is_bit_identical_to_the_packed_steps(up):
    """worldUpType scene / vector: a constant up (3,) under an animated aim; as on the general path,
    the last aim goes to ``carry`` but no up history (the up is the same in every frame)."""
    rng = np.random.default_rng(4)
    aim = rng.normal(size=(257, 3)) * rng.uniform(0.01, 100.0, size=(257, 1))
    up = np.array(up)
    carry = {}
    got = matrix_from_components(_aim_frame_animated(aim, up, carry))
    frame, last_aim, _ = _packed_frame(aim, up)
    assert np.array_equal(got, frame)
    assert list(carry) == ["aim"] and np.array_equal(carry["aim"], last_aim)


def test_custom_axes_rotation_is_orthonormal_and_aims():
    rng = np.random.default_rng(5)
    aim, up = rng.normal(size=(64, 3)), rng.normal(size=(64, 3))
    r = matrix_from_components(_aim_rotation_comp(aim, up, (0.0, 1.0, 0.0), (1.0, 0.0, 0.0), carry={}))
    assert np.allclose(r @ np.swapaxes(r, -1, -2), np.eye(3), atol=1e-14)
    assert np.allclose(r[..., :, 1], normalize(aim), atol=1e-14)        # aimVector Y along the aim
    assert np.all(np.einsum("fi,fi->f", r[..., :, 0], up) > 0.0)        # upVector X toward the up


@pytest.mark.parametrize("case", ["zero aim", "up along aim", "zero up", "constant up along aim", "constant aim"])
def test_degenerate_or_constant_input_is_left_to_the_general_path(case):
    rng = np.random.default_rng(3)
    aim, up = rng.normal(size=(16, 3)), rng.normal(size=(16, 3))
    if case == "zero aim":
        aim[4] = 0.0
    elif case == "up along aim":
        up[7] = 2.5 * aim[7]
    elif case == "zero up":
        up[2] = 0.0
    elif case == "constant up along aim":
        up = up[0]
        aim[5] = -3.0 * up
    else:
        aim = aim[0]
    carry = {"aim": np.array([1.0, 0.0, 0.0])}
    assert _aim_frame_animated(aim, up, carry) is None
    assert list(carry) == ["aim"] and np.array_equal(carry["aim"], [1.0, 0.0, 0.0])   # untouched
    # the general path still answers, finite
    r = matrix_from_components(_aim_rotation_comp(aim, up, carry=carry))
    assert np.all(np.isfinite(r))


def test_still_aim_under_an_animated_up_keeps_the_up_history():
    """A constant aim (target and pivot at rest) with an animated up: each frame is the constant
    frame of that frame's up, and the last frame's up goes to ``carry`` (this used to index the
    constant aim as if it had frames)."""
    rng = np.random.default_rng(9)
    aim, up = rng.normal(size=3), rng.normal(size=(12, 3))
    carry = {}
    r = matrix_from_components(_aim_rotation_comp(aim, up, carry=carry))
    for f in range(12):
        assert np.allclose(r[f], matrix_from_components(_aim_rotation_comp(aim, up[f])), atol=1e-15)
    a = normalize(aim)
    assert np.allclose(carry["up"], normalize(cross(normalize(cross(a, normalize(up[-1]))), a)), atol=1e-15)


@pytest.mark.parametrize("axes", [((1.0, 0.0, 0.0), (0.0, 1.0, 0.0)), ((1.0, -0.0, 0.0), (0.0, 1.0, 0.0)),
                                  ((1.0, 0.0, 0.0), (0.0, 2.0, 0.0)), ((0.0, 0.0, 1.0), (1.0, 0.0, 0.0))])
def test_local_axes_frame_is_frame_from_axes(axes):
    """The default aimVector X / upVector Y skip frame_from_axes: the same bytes as building it."""
    from autorig.graph.nodes.constraints import _aim_frame_local

    aim_vector, up_vector = (np.array(v) for v in axes)
    assert _aim_frame_local(aim_vector, up_vector).tobytes() == frame_from_axes(aim_vector, up_vector).tobytes()


def test_nearly_parallel_up_is_left_to_the_general_path():
    """An up whose cross product with the aim is just under the parallel screen: no fast answer."""
    aim = np.tile([1.0, 0.0, 0.0], (4, 1))
    up = np.array([1.0, 0.5e-9, 0.0])             # |â × û| = 0.5e-9, under 1e-9
    assert _aim_frame_animated(aim, up, {}) is None
    assert _aim_frame_animated(aim, np.array([1.0, 2e-9, 0.0]), {}) is not None
