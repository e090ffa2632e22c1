"""Data hygiene before writing: weights, quaternions, times, hierarchy (rigging-math.md §8–§9)."""

from __future__ import annotations

import numpy as np
import pytest

from autorig.errors import ProblemList
from autorig.gltf import GltfError, Track
from autorig.gltf.prepare import (
    merge_duplicate_influences,
    normalize_float_weights,
    prepare_skin_weights,
    prepare_track,
    quantize_largest_remainder,
    sort_influences,
    topological_order,
)
from autorig.math import quat_continuity_signs


def test_quantize_quarter_weights_gives_64_64_64_63():
    q = quantize_largest_remainder(np.array([[0.25, 0.25, 0.25, 0.25]]), 255)
    assert q.tolist() == [[64, 64, 64, 63]]
    assert q.dtype == np.uint8


@pytest.mark.parametrize("full", [255, 65535])
def test_quantize_sums_exactly_and_stays_within_one_step(full):
    rng = np.random.default_rng(3)
    w = rng.random((500, 4)) ** 3
    w[rng.random((500, 4)) < 0.3] = 0.0
    w[:, 0] += 1e-3
    q = quantize_largest_remainder(w, full)
    assert np.all(q.astype(np.int64).sum(axis=1) == full)
    exact = w / w.sum(axis=1, keepdims=True) * full
    assert np.max(np.abs(q - exact)) < 1.0  # floor + at most one extra step
    assert np.all(q[w == 0] == 0)
    # Largest remainder: every slot that got the extra step had a fraction >= every slot that did not.
    frac = exact - np.floor(exact)
    up = q > np.floor(exact)
    lowest_up = np.where(up, frac, np.inf).min(axis=1)
    highest_down = np.where(~up, frac, -np.inf).max(axis=1)
    assert np.all(lowest_up >= highest_down - 1e-9)


def test_normalize_float_weights_sum_within_validator_tolerance():
    rng = np.random.default_rng(4)
    w = rng.random((2000, 4))
    j, w = sort_influences(np.tile(np.arange(4), (2000, 1)), w)
    out = normalize_float_weights(w)
    assert out.dtype == np.float32
    sums = out.astype(np.float64).sum(axis=1)
    assert np.max(np.abs(sums - 1.0)) <= 2e-7 * 4


def test_merge_duplicates_sums_repeated_joint_into_first_slot():
    joints = np.array([[1, 1, 2, 1]])
    w = np.array([[0.3, 0.2, 0.4, 0.1]])
    merged = merge_duplicate_influences(joints, w)
    assert merged.tolist() == [[pytest.approx(0.6), 0.0, 0.4, 0.0]]


def test_sort_influences_largest_first_and_zero_slots_index_zero():
    j, w = sort_influences(np.array([[3, 5, 2, 7]]), np.array([[0.1, 0.0, 0.6, 0.3]]))
    assert j.tolist() == [[2, 7, 3, 0]]
    assert w.tolist() == [[0.6, 0.3, 0.1, 0.0]]


def test_prepare_skin_weights_cleans_a_messy_vertex():
    problems = ProblemList()
    joints = np.array([[4, 4, 1, 2], [0, 3, 3, 3]])
    weights = np.array([[2.0, 1.0, 1.0, 0.0], [0.0, 0.5, 0.25, 0.25]])
    sw = prepare_skin_weights(problems, joints, weights, joint_count=5, vertex_count=2, weight_format="ubyte")
    assert not problems
    assert sw.joints.tolist() == [[4, 1, 0, 0], [3, 0, 0, 0]]
    assert sw.weights.tolist() == [[191, 64, 0, 0], [255, 0, 0, 0]]  # 0.75·255 = 191.25, 0.25·255 = 63.75


def test_prepare_skin_weights_pads_to_eight_and_keeps_order():
    problems = ProblemList()
    joints = np.arange(6)[None]
    weights = np.array([[0.1, 0.2, 0.3, 0.15, 0.15, 0.1]])
    sw = prepare_skin_weights(problems, joints, weights, 6, 1, "float")
    assert sw.joints.shape == (1, 8)
    assert sw.joints[0].tolist() == [2, 1, 3, 4, 0, 5, 0, 0]
    assert np.allclose(sw.weights[0], [0.3, 0.2, 0.15, 0.15, 0.1, 0.1, 0, 0])


@pytest.mark.parametrize("joints, weights, message", [
    ([[0, 1, 0, 0]], [[0.0, 0.0, 0.0, 0.0]], "without any weight"),
    ([[0, 9, 0, 0]], [[0.5, 0.5, 0.0, 0.0]], "outside 0..4"),
    ([[0, 1, 0, 0]], [[1.5, -0.5, 0.0, 0.0]], "negative"),
    ([[0, 1, 0, 0]], [[np.nan, 0.5, 0.0, 0.0]], "non-finite"),
])
def test_prepare_skin_weights_rejects_bad_rows(joints, weights, message):
    problems = ProblemList()
    assert prepare_skin_weights(problems, np.array(joints), np.array(weights), 5, 1, "float") is None
    with pytest.raises(GltfError, match=message):
        problems.raise_if_any(GltfError)


def test_prequantised_weights_must_sum_to_full_scale():
    problems = ProblemList()
    sw = prepare_skin_weights(problems, np.array([[0, 1, 2, 3]]), np.array([[64, 64, 64, 64]], np.uint8), 4, 1, "float")
    assert sw is None and "exactly 255" in str(problems.problems[0])


def test_continuity_signs_make_every_step_non_negative():
    rng = np.random.default_rng(5)
    q = rng.normal(size=(50, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    out = q * quat_continuity_signs(q)[:, None]
    assert np.all(np.sum(out[1:] * out[:-1], axis=1) >= 0)
    assert np.allclose(np.abs(out), np.abs(q))  # only signs change
    assert np.array_equal(out[0], q[0])


def _prepare(track, width=3, rotation=False):
    problems = ProblemList()
    out = prepare_track(problems, "t", track, width, rotation)
    return out, problems


@pytest.mark.parametrize("times, message", [
    ([0.0, 1.0, 1.0], "strictly increase"),
    ([0.0, 1.0, 1.0 + 1e-9], "strictly increase"),   # distinct in float64, equal in float32
    ([-0.1, 0.0, 1.0], ">= 0"),
    ([0.0, np.inf, 2.0], "non-finite"),
])
def test_track_times_rules(times, message):
    out, problems = _prepare(Track(np.array(times), np.zeros((3, 3))))
    assert out is None
    assert message in str(problems.problems[0])


def test_rotation_track_normalised_and_continuous():
    q = np.array([[0, 0, 0, 2.0], [0, 0, -0.6, -0.8], [0, 0, 0.8, 0.6]])
    out, problems = _prepare(Track(np.arange(3.0), q), 4, True)
    assert not problems
    assert np.allclose(out.values, [[0, 0, 0, 1], [0, 0, 0.6, 0.8], [0, 0, 0.8, 0.6]], atol=1e-7)


def test_cubic_rotation_flips_tangents_with_their_key():
    q = np.array([[0, 0, 0, 1.0], [0, 0, -0.6, -0.8]])
    a = np.array([[1.0, 0, 0, 0], [0, 2.0, 0, 0]])
    b = np.array([[0, 0, 3.0, 0], [0, 0, 0, 4.0]])
    out, _ = _prepare(Track(np.arange(2.0), q, "CUBICSPLINE", a, b), 4, True)
    assert np.allclose(out.values[1], [0, 0, 0.6, 0.8])
    assert np.allclose(out.in_tangents[1], [0, -2.0, 0, 0]) and np.allclose(out.out_tangents[1], [0, 0, 0, -4.0])
    rows = out.output_rows()
    assert rows.shape == (6, 4) and np.allclose(rows[3], out.in_tangents[1]) and np.allclose(rows[4], out.values[1])


def test_single_key_cubic_becomes_step():
    out, problems = _prepare(Track(np.array([0.5]), np.ones((1, 3)), "CUBICSPLINE", np.zeros((1, 3)), np.zeros((1, 3))))
    assert not problems and out.interpolation == "STEP" and out.in_tangents is None


def test_topological_order_and_cycle():
    order = topological_order(np.array([2, -1, 1, 0]))
    pos = {j: i for i, j in enumerate(order)}
    assert pos[1] < pos[2] < pos[0] < pos[3]
    assert topological_order(np.array([1, 2, 0])) is None
