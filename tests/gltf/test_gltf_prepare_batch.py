"""prepare_tracks: many tracks checked and converted at once give prepare_track's results exactly, and
leave every track with a problem (or not plain data) to prepare_track, which reports it with its path."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import gltf_synthetic as syn
import autorig.gltf.prepare as prepare
import autorig.gltf.write as write
from autorig.errors import ProblemList
from autorig.gltf import Animation, GltfError, JointChannel, Track, glb_bytes
from autorig.gltf.prepare import prepare_track, prepare_tracks


def _one_by_one(tracks):
    out = []
    for track, width, rotation in tracks:
        problems = ProblemList()
        out.append(prepare_track(problems, "t", track, width, rotation))
        assert not problems
    return out


def _same(a, b):
    assert a.interpolation == b.interpolation
    for x, y in ((a.times, b.times), (a.values, b.values)):
        assert x.dtype == y.dtype == np.float32 and x.flags.c_contiguous
        assert x.tobytes() == y.tobytes()  # bit for bit, -0.0 included
    assert a.in_tangents is None and b.in_tangents is None


def _mixed_tracks(rng):
    tracks = []
    for k in range(7):
        n = int(rng.integers(1, 30))
        times = np.sort(rng.choice(np.arange(0.0, 5.0, 1 / 30), n, replace=False))
        tracks.append((Track(times, rng.normal(size=(n, 3)), "STEP" if k % 3 == 0 else "LINEAR"), 3, False))
        q = rng.normal(size=(n, 4)) * rng.choice([1.0, 2.5, 1e-3])  # unit, long and short rows
        tracks.append((Track(times + 0.5, q), 4, True))
    return tracks


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_same_as_one_by_one(seed):
    tracks = _mixed_tracks(np.random.default_rng(seed))
    fast = prepare_tracks(tracks)
    assert all(f is not None for f in fast)
    for f, s in zip(fast, _one_by_one(tracks)):
        _same(f, s)


def test_unit_and_continuous_rotations_kept_as_given():
    rng = np.random.default_rng(4)
    q = rng.normal(size=(40, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q *= np.concatenate([[1.0], np.cumprod(np.where(np.sum(q[1:] * q[:-1], axis=1) < 0, -1.0, 1.0))])[:, None]
    tracks = [(Track(np.arange(20.0), q[:20]), 4, True), (Track(np.arange(20.0), q[20:]), 4, True)]
    fast = prepare_tracks(tracks)
    for f, s in zip(fast, _one_by_one(tracks)):
        _same(f, s)
    assert np.array_equal(np.concatenate([f.values for f in fast]), q.astype(np.float32))


def test_each_track_keeps_its_first_key_sign():
    """A track whose first key is opposite to the previous track's last is not flipped: signs are per track."""
    a = np.array([[0, 0, 0, 1.0], [0, 0, 0.6, 0.8]])
    b = np.array([[0, 0, -0.6, -0.8], [0, 0, 0.6, 0.8], [0, 0, 0, 1.0]])  # b[0] opposite a[-1]; b[1] flips
    tracks = [(Track(np.array([0.0, 1.0]), a), 4, True), (Track(np.array([0.0, 1.0, 2.0]), b), 4, True)]
    fast = prepare_tracks(tracks)
    assert fast[1].values.tolist() == np.float32([[0, 0, -0.6, -0.8], [0, 0, -0.6, -0.8], [0, 0, 0, -1]]).tolist()
    for f, s in zip(fast, _one_by_one(tracks)):
        _same(f, s)


def test_times_may_restart_between_tracks():
    tracks = [(Track(np.array([0.0, 2.0, 3.0]), np.zeros((3, 3))), 3, False),
              (Track(np.array([1.0]), np.ones((1, 3))), 3, False),
              (Track(np.array([0.0, 0.5]), np.ones((2, 3))), 3, False)]
    fast = prepare_tracks(tracks)
    assert [f.times.tolist() for f in fast] == [[0.0, 2.0, 3.0], [1.0], [0.0, 0.5]]


@pytest.mark.parametrize("bad", [
    Track(np.array([0.0, 1.0, 1.0]), np.zeros((3, 3))),               # not rising
    Track(np.array([0.0, 1.0, 1.0 + 1e-9]), np.zeros((3, 3))),        # equal in float32
    Track(np.array([-0.5, 1.0, 2.0]), np.zeros((3, 3))),              # negative time
    Track(np.array([0.0, np.nan, 2.0]), np.zeros((3, 3))),            # non-finite time
    Track(np.arange(3.0), np.array([[0, 0, 0], [np.inf, 0, 0], [0, 0, 0.0]])),  # non-finite value
])
def test_a_problem_leaves_its_whole_kind_to_prepare_track(bad):
    good = (Track(np.arange(4.0), np.ones((4, 3))), 3, False)
    rotation = (Track(np.arange(2.0), np.array([[0, 0, 0, 1.0], [0, 0, 0, 1.0]])), 4, True)
    fast = prepare_tracks([good, (bad, 3, False), good, rotation])
    assert fast[:3] == [None, None, None]  # translations: the kind with the problem
    assert fast[3] is not None             # rotations: another kind, unaffected


@pytest.mark.parametrize("values", [
    np.array([[0, 0, 0, 1.0], [0, 0, 0, 0.0]]),          # zero quaternion
    np.array([[0, 0, 0, 1.0], [0, 0, np.nan, 1.0]]),     # NaN
    np.array([[0, 0, 0, 1.0], [0, 0, 1e300, 1.0]]),      # finite, but its length overflows
])
def test_rotation_problems_are_left_to_prepare_track(values):
    assert prepare_tracks([(Track(np.arange(2.0), values), 4, True)]) == [None]


@pytest.mark.parametrize("track, width", [
    (Track(np.arange(2.0), np.ones((2, 3)), "CUBICSPLINE", np.zeros((2, 3)), np.zeros((2, 3))), 3),
    (Track(np.arange(2), np.ones((2, 3))), 3),                    # integer times
    (Track([0.0, 1.0], np.ones((2, 3))), 3),                      # not an array
    (Track(np.arange(2.0), np.ones((2, 3), np.float32)), 3),      # float32 values
    (Track(np.arange(2.0), np.ones((2, 4))), 3),                  # wrong width
    (Track(np.zeros(0), np.zeros((0, 3))), 3),                    # no keys
    (Track(np.arange(2.0), np.ones((2, 3)), "BEZIER"), 3),        # unknown interpolation
    (None, 3),                                                    # not a track
])
def test_other_input_is_left_to_prepare_track(track, width):
    plain = (Track(np.arange(2.0), np.ones((2, 3))), 3, False)
    fast = prepare_tracks([plain, (track, width, False)])
    assert fast[0] is not None and fast[1] is None


def test_asset_problem_among_plain_tracks_is_reported_with_its_path():
    a = syn.asset()
    t = np.arange(3.0)
    zero = np.array([[0, 0, 0, 1.0], [0, 0, 0, 0.0], [0, 0, 0, 1.0]])
    channels = (JointChannel(0, "rotation", Track(t, np.tile([0, 0, 0, 1.0], (3, 1)))),
                JointChannel(1, "rotation", Track(t, zero)),
                JointChannel(2, "translation", Track(np.array([0.0, 2.0, 1.0]), np.zeros((3, 3)))),
                JointChannel(3, "translation", Track(t, np.zeros((3, 3)))))
    a = dataclasses.replace(a, animations=(Animation("bad", channels),))
    with pytest.raises(GltfError) as info:
        glb_bytes(a)
    text = str(info.value)
    assert len(info.value.problems) == 2
    assert "channels[1]" in text and "zero-length quaternions at rows 1 (first: 1)" in text
    assert "channels[2]" in text and "strictly increase" in text


def test_plain_animation_bytes_match_one_by_one(monkeypatch):
    """The whole file is the same whether its tracks go through the fast path or one by one."""
    rng = np.random.default_rng(8)
    t = np.arange(12) / 30
    channels = tuple(JointChannel(j, "rotation", Track(t, rng.normal(size=(12, 4)))) for j in range(3)) + tuple(
        JointChannel(j, "translation", Track(t, rng.normal(size=(12, 3)), "STEP")) for j in range(3))
    a = dataclasses.replace(syn.asset(), animations=(Animation("plain", channels),))
    fast = glb_bytes(a)
    monkeypatch.setattr(write, "prepare_tracks", lambda tracks: [None] * len(tracks))
    assert glb_bytes(a) == fast


def test_long_clips_go_in_batches(monkeypatch):
    """Batches of about BATCH_ROWS keys: a problem leaves only its own batch to prepare_track."""
    monkeypatch.setattr(prepare, "BATCH_ROWS", 10)
    rng = np.random.default_rng(9)
    tracks = [(Track(np.arange(6.0), rng.normal(size=(6, 4))), 4, True) for _ in range(6)]
    fast = prepare_tracks(tracks)  # batches: tracks 0-1 (12 keys), 2-3, 4-5
    for f, s in zip(fast, _one_by_one(tracks)):
        _same(f, s)
    tracks[2] = (Track(np.arange(6.0), np.zeros((6, 4))), 4, True)
    assert [f is None for f in prepare_tracks(tracks)] == [False, False, True, True, False, False]
