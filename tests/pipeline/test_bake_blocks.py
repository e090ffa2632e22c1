"""The bake's plumbing: graph chunks and key blocks, the component layout, sign continuity, the clip sampler.

Every check compares with an independent computation: the frames-first library functions, a
hand count, or the same bake done another way.
"""

from pathlib import Path

import numpy as np
import pytest

import autorig.shadow.bake as bake
from autorig.anim.clip import ClipSampler, load_clip, load_clip_text
from autorig.anim.reduce import reduce_pose_components, reduce_pose_tracks
from autorig.errors import ClipError
from autorig.math import compose_trs, quat_make_continuous, quat_normalize
from autorig.pipeline.character import build_character

DATA = Path(__file__).parent / "data"
SPEC = DATA / "fk_tentacle.yaml"


@pytest.mark.parametrize("total, chunk, block, want", [
    (10_000, 8192, 1024, 5120),   # 10 blocks in two evaluations of 5 blocks, not 8 + 2
    (10_000, 6144, 2048, 6144),   # 5 blocks: 3 + 2
    (100, 8192, 1024, 1024),      # one block covers the clip
    (1, 8192, 1024, 1024),
    (33, 7, 7, 7),                # chunks smaller than a block: one block per evaluation
    (8192, 8192, 1024, 8192),
])
def test_chunk_frames_splits_the_clip_evenly_in_whole_blocks(total, chunk, block, want):
    got = bake.chunk_frames(total, chunk, block)
    assert got == want
    assert got % block == 0 and (got <= chunk or got == block)
    evaluations = -(-total // got)
    assert evaluations == -(-(-(-total // block)) // max(1, chunk // block))  # as few as `chunk` allows


@pytest.fixture(scope="module")
def tentacle():
    character = build_character(SPEC)
    return character, load_clip(DATA / "sway.json").clip


def _tracks(baked):
    return [(t.frames, t.values) for kind in (baked.translation, baked.rotation, baked.scale) for t in kind]


def test_the_keys_depend_on_the_blocks_not_on_the_graph_chunks(tentacle, monkeypatch):
    character, clip = tentacle
    monkeypatch.setattr(bake, "BAKE_BLOCK", 5)
    one = bake.bake_clip(character.rig, character.shadow, clip, 1e-4, chunk=5)
    three = bake.bake_clip(character.rig, character.shadow, clip, 1e-4, chunk=15)
    whole = bake.bake_clip(character.rig, character.shadow, clip, 1e-4, chunk=10_000)
    for other in (three, whole):
        assert other.keys_kept == one.keys_kept
        for (fa, va), (fb, vb) in zip(_tracks(one), _tracks(other)):
            np.testing.assert_array_equal(fa, fb)
            np.testing.assert_array_equal(va, vb)


def test_blocks_keep_the_tolerance_and_the_sign_continuity(tentacle, monkeypatch):
    character, clip = tentacle
    monkeypatch.setattr(bake, "BAKE_BLOCK", 4)
    baked = bake.bake_clip(character.rig, character.shadow, clip, 1e-4, chunk=8)
    assert baked.max_world_error <= 1e-4
    for track in baked.rotation:
        if len(track.frames) > 1:
            assert np.all(np.einsum("ki,ki->k", track.values[1:], track.values[:-1]) >= 0.0)


def test_shadow_world_components_are_the_frames_first_matrices(tentacle):
    character, clip = tentacle
    rig, shadow = character.rig, character.shadow
    frames = clip.frame_numbers()[:6]
    inputs = ClipSampler(clip, rig.channels)(frames)
    inputs["time1.outTime"] = frames
    plugs = [f"{j}.worldMatrix" for j in rig.deform_joints]
    out = rig.graph.evaluate(plugs, inputs)
    rig_world = np.stack([np.broadcast_to(out[p], (6, 4, 4)) for p in plugs], axis=1)
    w = bake.shadow_world_components([out[p] for p in plugs], 6, shadow, rig.rest.world)
    frames_first = bake.shadow_world(rig_world, shadow, rig.rest.world)
    np.testing.assert_array_equal(bake.worlds_from_components(w), frames_first)
    np.testing.assert_array_equal(bake.world_components(frames_first), w)


def test_make_continuous_matches_the_library_and_carries_the_previous_block():
    rng = np.random.default_rng(8)
    q = quat_normalize(rng.normal(size=(40, 3, 4)))  # (F, S, 4): signs all over the place
    comps = np.ascontiguousarray(q.transpose(2, 1, 0))
    bake.make_continuous(comps)
    np.testing.assert_array_equal(comps.transpose(2, 1, 0), quat_make_continuous(q, axis=0))
    # a second block starts in the hemisphere of the first block's last frame
    nxt = quat_normalize(rng.normal(size=(10, 3, 4)))
    last = comps[:, :, -1].copy()
    comps2 = np.ascontiguousarray(nxt.transpose(2, 1, 0))
    bake.make_continuous(comps2, last)
    want = quat_make_continuous(np.concatenate([last.T[None], nxt]), axis=0)[1:]
    np.testing.assert_array_equal(comps2.transpose(2, 1, 0), want)


def test_reduction_given_the_world_keeps_the_same_keys():
    """The bake passes the world its locals came from; composing it from the locals instead
    (compose_trs down the chain, frame by frame) gives the same keys."""
    rng = np.random.default_rng(9)
    f, parents = 120, np.array([-1, 0, 1, 2])
    t = np.cumsum(rng.normal(scale=0.01, size=(f, 4, 3)), axis=0) + [0.0, 0.3, 0.0]
    q = quat_make_continuous(quat_normalize(np.cumsum(rng.normal(scale=0.02, size=(f, 4, 4)), axis=0) + [0, 0, 0, 3]))
    s = np.ones((f, 4, 3))
    local = compose_trs(t, q, s)
    world = np.empty_like(local)
    for j, p in enumerate(parents):
        world[:, j] = local[:, j] if p < 0 else world[:, p] @ local[:, j]
    plain = reduce_pose_tracks(t, q, s, parents, 1e-4)
    given = reduce_pose_components(t.transpose(2, 1, 0), q.transpose(2, 1, 0), s.transpose(2, 1, 0), parents, 1e-4,
                                   world=bake.world_components(world))
    assert plain.keys_after == given.keys_after
    for a, b in zip(plain.rotation + plain.translation, given.rotation + given.translation):
        np.testing.assert_array_equal(a.frames, b.frames)
    assert abs(plain.max_world_error - given.max_world_error) < 1e-12


def test_restricted_sampler_samples_only_the_kept_channels(tentacle):
    character, clip = tentacle
    sampler = ClipSampler(clip, character.rig.channels)
    frames = clip.frame_numbers()
    everything = sampler(frames)
    keep = sorted(everything)[:1]
    part = sampler.restricted(lambda plug: plug in keep)(frames)
    assert list(part) == keep
    np.testing.assert_array_equal(part[keep[0]], everything[keep[0]])


def test_sampler_refuses_keys_of_mixed_sizes():
    clip = load_clip_text('{"autorig_clip": 1, "name": "m", "frames": [0, 4], "channels": {"a.b.translate": '
                          '{"keys": [[0, [0, 0, 0]], [4, 1.0]]}}}').clip
    channel = type("C", (), {"plug": "b.translate", "shape": (3,), "min": None, "max": None})()
    with pytest.raises(ClipError, match="same size"):
        ClipSampler(clip, {"a.b.translate": channel})
