"""_KeptKeys.merge places every block's keys (joint after joint) after the same joint's keys of the
blocks before, in one scatter per block: checked against concatenating each joint's pieces."""

import numpy as np

from autorig.anim.reduce import KeptTracks
from autorig.shadow import bake


def test_merge_places_runs_of_any_length_including_none():
    rng = np.random.default_rng(21)
    joints, blocks = 5, 6
    store, pieces = [], [[] for _ in range(joints)]
    for block in range(blocks):
        counts = rng.integers(0, 4, size=joints)              # a joint may have no key in a block
        counts[0] = 2                                          # (and joint 0 always has some)
        frames = np.concatenate([np.sort(rng.choice(10, c, replace=False)) + 10.0 * block for c in counts])
        values = rng.normal(size=(int(counts.sum()), 4))
        values /= np.linalg.norm(values, axis=-1, keepdims=True)
        store.append(KeptTracks(frames, values, counts))
        ends = np.cumsum(counts)
        for j in range(joints):
            pieces[j].append((frames[ends[j] - counts[j]:ends[j]], values[ends[j] - counts[j]:ends[j]]))
    merged = bake._KeptKeys.merge(store, rotation=True)
    for j, track in enumerate(merged):
        frames = np.concatenate([p[0] for p in pieces[j]])
        values = np.concatenate([p[1] for p in pieces[j]])
        np.testing.assert_array_equal(track.frames, frames)
        np.testing.assert_array_equal(track.values, values)


def test_a_joint_without_keys_gets_an_empty_track_not_its_neighbours_key():
    # counts (2, 0, 1): joint 1 has no key at all; a constant track's "first key" must not be
    # joint 2's
    frames = np.array([0.0, 5.0, 7.0])
    values = np.array([[0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 1.0, 0.0]])
    merged = bake._KeptKeys.merge([KeptTracks(frames, values, np.array([2, 0, 1]))], rotation=True)
    assert [len(t.frames) for t in merged] == [1, 0, 1]          # joint 0 is constant: one key
    np.testing.assert_array_equal(merged[2].frames, [7.0])
    np.testing.assert_array_equal(merged[2].values, [[0.0, 0.0, 1.0, 0.0]])
