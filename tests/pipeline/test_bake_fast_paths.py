"""The bake's data-chosen shortcuts give what the general paths give: locals of joints that form one
run (computed in place) or not, sign continuity restricted to the joints that change sign, and the
clip's whole-channel size check."""

import re

import numpy as np
import pytest

from autorig.anim.clip import ClipSampler, check_clip, load_clip_text
from autorig.errors import ClipError
from autorig.math import affine_inverse, compose, decompose, quat_from_matrix, quat_make_continuous, quat_normalize, \
    quat_to_matrix
from autorig.shadow import bake


def reference(world, parents):
    """inv(W_parent) @ W decomposed by autorig.math, joint by joint."""
    out = []
    for s, p in enumerate(parents):
        local = world[:, s] if p < 0 else affine_inverse(world[:, p]) @ world[:, s]
        d = decompose(local)
        out.append((d.translate, quat_from_matrix(d.rotation), d.scale))
    return [np.stack([o[k] for o in out], axis=1) for k in range(3)]


@pytest.mark.parametrize("parents", [[-1, 0, 1, 1, 3, 4],       # every child one run: views, in place
                                     [-1, 0, -1, 2, 1, -1, 5],  # roots in between: gathered and scattered
                                     [-1, -1, 0, 1]])
def test_locals_of_runs_and_of_scattered_joints(parents):
    parents = np.array(parents)
    rng = np.random.default_rng(len(parents))
    f, s = 300, len(parents)
    world = compose(rng.normal(size=(f, s, 3)), quat_to_matrix(quat_normalize(rng.normal(size=(f, s, 4)))),
                    np.ones((f, s, 3)), None)
    t, q, sc, _sh = bake.local_trs(world, parents)
    rt, rq, rs = reference(world, parents)
    np.testing.assert_allclose(t, rt, atol=1e-12)
    np.testing.assert_allclose(q, rq, atol=1e-12)  # Shepperd's sign, as the library picks it
    np.testing.assert_allclose(sc, rs, atol=1e-12)


def test_selection_is_a_slice_only_for_one_run():
    assert bake._selection(np.array([False, True, True, True])) == slice(1, 4)
    np.testing.assert_array_equal(bake._selection(np.array([True, False, True])), [0, 2])
    assert bake._selection(np.zeros(3, bool)) is None


def test_continuity_when_only_some_joints_change_sign():
    rng = np.random.default_rng(5)
    q = quat_normalize(rng.normal(scale=0.05, size=(64, 4, 4)) + [0.0, 0.0, 0.0, 1.0])  # (F, S, 4), w > 0
    q[20:, 2] *= -1.0  # joint 2 flips once, joint 3 on every other frame from 10 on
    q[10::2, 3] *= -1.0
    comps = np.ascontiguousarray(q.transpose(2, 1, 0))
    bake.make_continuous(comps)
    np.testing.assert_array_equal(comps.transpose(2, 1, 0), quat_make_continuous(q, axis=0))
    np.testing.assert_array_equal(comps.transpose(2, 1, 0)[:, :2], q[:, :2])  # the others untouched


CLIP = '{"autorig_clip": 1, "name": "m", "frames": [0, 4], "channels": {"a.b.translate": {"keys": %s}, ' \
       '"a.b.weight": {"keys": %s}}}'


def channels():
    vector = type("C", (), {"plug": "b.translate", "shape": (3,), "min": None, "max": None, "type": "double3"})()
    scalar = type("C", (), {"plug": "b.weight", "shape": (), "min": 0.0, "max": 1.0, "type": "double"})()
    return {"a.b.translate": vector, "a.b.weight": scalar}


def test_check_clip_accepts_values_of_the_channels_size():
    loaded = load_clip_text(CLIP % ("[[0, [0, 1, 2]], [4, [1, 2, 3]]]", "[[0, 0.5], [2, 2.0], [4, 1]]"))
    check_clip(loaded, channels())
    sampled = ClipSampler(loaded.clip, channels())(np.array([0.0, 2.0, 4.0]))
    np.testing.assert_allclose(sampled["b.translate"][[0, 2]], [[0, 1, 2], [1, 2, 3]])
    np.testing.assert_allclose(sampled["b.weight"], [0.5, 1.0, 1.0])  # clamped to the channel's maximum


@pytest.mark.parametrize("vector,scalar,where", [
    ("[[0, [0, 1, 2]], [2, [1, 2]], [4, [1, 2, 3]]]", "[[0, 0.5]]", "a.b.translate.keys[1]"),
    ("[[0, [0, 1, 2]], [4, 7.0]]", "[[0, 0.5]]", "a.b.translate.keys[1]"),
    ("[[0, [0, 1, 2]]]", "[[0, 0.5], [1, 0.2], [3, [1.0]]]", "a.b.weight.keys[2]"),
])
def test_check_clip_names_the_key_of_the_wrong_size(vector, scalar, where):
    loaded = load_clip_text(CLIP % (vector, scalar))
    with pytest.raises(ClipError, match=re.escape(f"channels.{where}: value must be")) as info:
        check_clip(loaded, channels())
    assert str(info.value).count("value must be") == 1


def test_root_heading_from_a_given_hips_world_is_the_evaluated_one():
    """A clip of one chunk takes its smoothed heading from that chunk's evaluation of the hips: the
    same track as the pass over the hips alone, in chunks of any size."""
    from pathlib import Path

    from autorig.anim.clip import load_clip, sample_clip
    from autorig.pipeline.character import build_character

    root = Path(__file__).resolve().parents[2]
    character = build_character(root / "specs" / "biped.yaml", with_mesh=False)
    clip = load_clip(root / "specs" / "clips" / "biped_walk.json").clip
    rig, shadow = character.rig, character.shadow
    frames = clip.frame_numbers()
    inputs = sample_clip(clip, rig.channels, frames)
    inputs["time1.outTime"] = frames
    plug = f"{rig.deform_joints[shadow.hips]}.worldMatrix"
    hips = rig.graph.evaluate([plug], inputs)[plug]
    given = bake.root_heading_track(rig, shadow, clip, hips_world=hips)
    np.testing.assert_allclose(given, bake.root_heading_track(rig, shadow, clip, chunk=4), atol=1e-12)
    np.testing.assert_allclose(given, bake.smooth_heading(bake.hips_heading(hips, rig.rest.world[shadow.hips]),
                                                          bake.heading_window_frames(shadow, clip), clip.loop))


@pytest.mark.parametrize("keys", ["[[0, 1.0], [4, [0, 0, 0]]]", "[[0, [0, 0, 0]], [2, [1, 1]], [4, [0, 0, 0]]]"])
def test_sampler_refuses_a_list_among_numbers_and_lists_of_other_lengths(keys):
    clip = load_clip_text(CLIP % (keys, "[[0, 0.5]]")).clip
    with pytest.raises(ClipError, match="same size"):
        ClipSampler(clip, channels())


@pytest.mark.parametrize("rotation", [False, True])
def test_track_deviations_are_each_tracks_deviation_from_its_first_key(rotation, monkeypatch):
    from autorig.anim import reduce

    monkeypatch.setattr(reduce, "DEVIATION_ROWS", 40)  # several groups, and a track longer than one
    rng = np.random.default_rng(11)
    counts = np.array([3, 0, 1, 57, 12, 0, 25, 8])
    values = rng.normal(size=(counts.sum(), 4 if rotation else 3))
    values[4:61] = values[4] + rng.normal(scale=1e-10, size=(57, values.shape[1]))  # a nearly constant track
    if rotation:
        values[4:61:2] *= -1.0  # the same rotations with the other sign
    ends = np.cumsum(counts)
    want = [reduce.deviation_from_first(values[e - c:e][:, None], rotation)[0] if c else 0.0
            for c, e in zip(counts, ends)]
    np.testing.assert_array_equal(reduce.track_deviations(values, counts, rotation), want)
    assert reduce.track_deviations(values, counts, rotation)[3] < 1e-8


def test_kept_keys_merge_blocks_joint_after_joint():
    from autorig.anim.reduce import KeptTracks

    rng = np.random.default_rng(12)
    store, pieces = [], [[], [], []]
    for block in range(4):  # 3 joints; joint 1 constant over the whole clip
        counts = rng.integers(1, 5, size=3)
        frames = np.concatenate([np.sort(rng.choice(10, c, replace=False)) + 10 * block for c in counts]).astype(float)
        values = rng.normal(size=(counts.sum(), 3))
        values[counts[0]:counts[0] + counts[1]] = [1.0, 2.0, 3.0]
        store.append(KeptTracks(frames, values, counts))
        for j, (a, b) in enumerate(zip(np.cumsum(counts) - counts, np.cumsum(counts))):
            pieces[j].append((frames[a:b], values[a:b]))
    merged = bake._KeptKeys.merge(store)
    assert store == []
    for j, track in enumerate(merged):
        frames = np.concatenate([p[0] for p in pieces[j]])
        values = np.concatenate([p[1] for p in pieces[j]])
        keep = 1 if j == 1 else len(frames)
        np.testing.assert_array_equal(track.frames, frames[:keep])
        np.testing.assert_array_equal(track.values, values[:keep])
