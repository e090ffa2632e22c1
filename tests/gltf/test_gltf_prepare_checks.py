"""The checks prepare_track and prepare_tracks share (one implementation each): row lengths, per-track
sign continuity and key order, against independent computations track by track."""

import numpy as np

from autorig.errors import ProblemList
from autorig.gltf import prepare
from autorig.gltf.model import Track
from autorig.math import quat_continuity_signs


def test_row_lengths_are_numpys_norms_bit_for_bit():
    rng = np.random.default_rng(4)
    for width in (3, 4):
        v = rng.normal(size=(5000, width)) * rng.uniform(1e-3, 1e3, (5000, 1))
        np.testing.assert_array_equal(prepare._row_lengths(v), np.linalg.norm(v, axis=-1, keepdims=True))


def test_track_signs_are_each_tracks_continuity_signs():
    rng = np.random.default_rng(5)
    sizes = [1, 6, 2, 9, 4]
    q = rng.normal(size=(sum(sizes), 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    starts = np.cumsum(sizes[:-1])
    sign = prepare._track_signs(q, starts)
    want = np.concatenate([quat_continuity_signs(track) for track in np.split(q, starts)])
    assert sign is not None and (want < 0).any()
    np.testing.assert_array_equal(sign, want)
    continuous = q * want[:, None]                                  # no key flips any more
    assert prepare._track_signs(continuous, starts) is None
    # the boundary between two tracks is not a step: a last and a first key of opposite signs flip nothing
    two = np.array([[0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 0.0, -1.0]])
    assert prepare._track_signs(two, np.array([1])) is None
    np.testing.assert_array_equal(prepare._track_signs(two, np.zeros(0, dtype=np.intp)), [1.0, -1.0])


def test_keys_out_of_order_are_found_within_tracks_only():
    t = np.array([0.0, 1.0, 1.0, 0.5, 2.0, 0.0, 3.0], dtype=np.float32)   # tracks: keys 0-4 and 5-6
    np.testing.assert_array_equal(prepare._keys_out_of_order(t, np.array([5])),
                                  [False, False, True, True, False, False, False])
    np.testing.assert_array_equal(prepare._keys_out_of_order(t, np.zeros(0, dtype=np.intp)),
                                  [False, False, True, True, False, True, False])


def test_prepare_track_reports_the_keys_out_of_order_and_keeps_a_flipped_tangent_with_its_key():
    problems = ProblemList()
    bad = Track(np.array([0.0, 1.0, 1.0, 2.0]), np.zeros((4, 3)))
    assert prepare.prepare_track(problems, "t", bad, 3, False) is None
    assert "at keys 1 (first: 2)" in problems.problems[0].message
    q = np.array([[0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 0.0, -1.0]])
    tangents = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]])
    cubic = Track(np.array([0.0, 1.0]), q, interpolation="CUBICSPLINE", in_tangents=tangents, out_tangents=tangents)
    out = prepare.prepare_track(ProblemList(), "r", cubic, 4, True)
    np.testing.assert_array_equal(out.values, [[0, 0, 0, 1], [0, 0, 0, 1]])
    np.testing.assert_array_equal(out.in_tangents, [[1, 0, 0, 0], [0, -1, 0, 0]])
