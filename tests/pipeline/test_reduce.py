"""Key reduction (autorig.anim.reduce): the world-space error bound and the shortcuts that make it fast.

Every check plays the kept keys back independently of the module (np.interp for vectors,
autorig.math.quat_slerp for rotations, compose_trs down the hierarchy frame by frame) and compares
with the full-rate tracks.
"""

import numpy as np
import pytest

import autorig.anim.reduce as reduce
from autorig.anim.reduce import (CONSTANT_EPS, Hierarchy, KeptTracks, compose_world, deviation_from_first,
                                 first_keys, local_columns, reduce_keys, reduce_pose_tracks, spread,
                                 still_locals)
from autorig.math import compose_trs, quat_from_axis_angle, quat_make_continuous, quat_multiply, quat_slerp

F = 400


# --- independent playback ----------------------------------------------------------------------

def play_vector(frames, values, f):
    """(f, C) lerp of keys ``frames (K,)``, ``values (K, C)``, held after the last key."""
    return np.stack([np.interp(np.arange(f), frames, values[:, c]) for c in range(values.shape[1])], axis=1)


def play_rotation(frames, values, f):
    """(f, 4) slerp (short arc) of quaternion keys, held after the last key."""
    if len(frames) == 1:
        return np.broadcast_to(values[0], (f, 4))
    x = np.arange(f)
    i = np.clip(np.searchsorted(frames, x, side="right") - 1, 0, len(frames) - 2)
    t = np.clip((x - frames[i]) / (frames[i + 1] - frames[i]), 0.0, 1.0)
    return quat_slerp(values[i], values[i + 1], t)


def rotation_angle(a, b):
    d = np.abs(np.sum(a * b, axis=-1))
    chord = np.minimum(np.linalg.norm(a - np.sign(np.sum(a * b, axis=-1))[..., None] * b, axis=-1), 2.0)
    return np.where(d > 0.9, 4 * np.arcsin(chord / 2), 2 * np.arccos(np.clip(d, 0, 1)))


def world_positions_reference(t, q, s, parents, extent):
    """(F, S, 4, 3): joint position and probes at ``extent`` along local X, Y, Z, via 4×4 products."""
    f, n = t.shape[:2]
    world = [None] * n
    for j in range(n):
        local = compose_trs(t[:, j], q[:, j], s[:, j])
        world[j] = local if parents[j] < 0 else world[parents[j]] @ local
    world = np.stack(world, axis=1)
    pos = world[..., :3, 3]
    probes = pos[:, :, None, :] + np.swapaxes(world[..., :3, :3], -1, -2) * extent[None, :, None, None]
    return np.concatenate([pos[:, :, None], probes], axis=2)


# --- tracks to test on -------------------------------------------------------------------------

def adversarial_vectors(rng, f=F):
    """(N, f, 3) tracks: smooth, noisy, a step, a one-frame spike, a fast wobble, constant, a ramp."""
    x = np.arange(f)[:, None]
    tracks = [np.sin(x / 23.0 + rng.uniform(0, 6, 3)) * 0.3,
              np.cumsum(rng.normal(0, 1e-3, (f, 3)), axis=0),
              np.where(x < f // 3, 0.0, 0.05) * np.ones(3),
              np.where(x == f // 2, 0.02, 0.0) * np.array([1.0, 0.0, 0.0]),
              np.sin(x * 1.7) * 1e-3 * np.ones(3),
              np.full((f, 3), 0.25),
              x * np.array([1e-3, 0.0, -2e-3])]
    return np.stack(tracks).astype(float)


def adversarial_rotations(rng, f=F):
    """(N, f, 4) unit, sign-continuous quaternion tracks of the same kinds, plus a full spin."""
    x = np.arange(f)
    axis = rng.normal(size=3)
    angles = [np.sin(x / 19.0) * 1.2, np.cumsum(rng.normal(0, 3e-3, f)), np.where(x < f // 2, 0.0, 0.4),
              np.where(x == f // 3, 0.05, 0.0), np.sin(x * 2.1) * 2e-3, np.zeros(f), x * (2 * np.pi / f) * 1.5]
    base = quat_from_axis_angle(rng.normal(size=3), 0.7)
    tracks = [quat_make_continuous(quat_multiply(base, quat_from_axis_angle(axis, a)), axis=0) for a in angles]
    return np.stack(tracks)


# --- the key search ----------------------------------------------------------------------------

@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("budget", [1e-5, 1e-3])
def test_reduce_keys_holds_the_budget_on_adversarial_vectors(seed, budget):
    values = adversarial_vectors(np.random.default_rng(seed))
    mask = reduce_keys(values, np.full(len(values), budget))
    for v, m in zip(values, mask):
        assert m[0] and m[-1]
        played = play_vector(np.flatnonzero(m), v[m], F)
        assert np.linalg.norm(played - v, axis=1).max() <= budget * (1 + 1e-9)
    assert mask[5].sum() == 2  # the constant track: its two ends only
    assert mask.sum() < 0.6 * mask.size


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("budget", [1e-5, 1e-3])
def test_reduce_keys_holds_the_budget_on_adversarial_rotations(seed, budget):
    values = adversarial_rotations(np.random.default_rng(seed))
    mask = reduce_keys(values, np.full(len(values), budget), rotation=True)
    for v, m in zip(values, mask):
        played = play_rotation(np.flatnonzero(m), v[m], F)
        # the search measures the normalised lerp; slerp differs from it by far less than the budget
        assert rotation_angle(played, v).max() <= budget * 1.001
    assert mask[5].sum() == 2


def test_the_spike_and_the_step_are_kept():
    values = adversarial_vectors(np.random.default_rng(0))
    mask = reduce_keys(values, np.full(len(values), 1e-4))
    assert mask[3, F // 2] and mask[3, F // 2 - 1] and mask[3, F // 2 + 1]   # spike: its frame and both sides
    assert mask[2, F // 3] and mask[2, F // 3 - 1]                           # step: both sides of it
    assert mask[6].sum() == 2                                                # a straight ramp needs no inner key


def test_incremental_search_equals_measuring_every_frame_every_pass(monkeypatch):
    """Re-measuring only the segments just split gives the same keys as re-measuring everything."""
    rng = np.random.default_rng(7)
    vec, rot = adversarial_vectors(rng), adversarial_rotations(rng)
    budgets = np.geomspace(1e-6, 1e-2, len(vec))
    fast = reduce_keys(vec, budgets), reduce_keys(rot, budgets, rotation=True)
    original = reduce._split_points

    def everything(err, *args):
        _, new = original(err, *args)
        return np.arange(err.size), new

    monkeypatch.setattr(reduce, "_split_points", everything)
    full = reduce_keys(vec, budgets), reduce_keys(rot, budgets, rotation=True)
    np.testing.assert_array_equal(fast[0], full[0])
    np.testing.assert_array_equal(fast[1], full[1])


def test_first_keys_of_a_parabola_are_spaced_as_its_curvature_asks():
    """x = a·f²: second difference 2a per frame², so keys every sqrt(8b / 2a) frames hold the budget b."""
    a, budget, f = 1e-7, 1e-5, 1000
    x = a * np.arange(f, dtype=float) ** 2
    comps = np.zeros((3, 1, f))
    comps[0, 0] = x
    spacing = np.sqrt(8 * budget / (2 * a))                    # 20 frames
    keys = first_keys(comps, np.array([budget]), rotation=False)[0]
    gaps = np.diff(np.flatnonzero(keys))
    assert abs(len(gaps) - (f - 1) * reduce.FIRST_DENSITY / spacing) <= 2
    assert np.all(np.abs(gaps[:-1] - spacing / reduce.FIRST_DENSITY) <= 1)   # the last gap is what is left
    # the search then adds only what rounding missed: within budget, close to the ideal count
    mask = reduce_keys(x[None, :, None], np.array([budget]))[0]
    played = np.interp(np.arange(f), np.flatnonzero(mask), x[mask])
    assert np.abs(played - x).max() <= budget * (1 + 1e-9)
    assert mask.sum() - 1 <= 1.2 * np.ceil((f - 1) / np.floor(spacing))


def test_deviation_is_exact_for_tiny_rotations_and_spread_bounds_it():
    tiny = quat_from_axis_angle([0.0, 0.0, 1.0], np.array([0.0, 3e-10, -1e-10, 2e-10]))   # (4, 4)
    dev = deviation_from_first(tiny[:, None], rotation=True)[0]
    assert dev == pytest.approx(3e-10, rel=1e-3)               # arccos of the dot product would give 0
    rng = np.random.default_rng(3)
    for values, rot in ((np.swapaxes(adversarial_vectors(rng), 0, 1), False),
                        (np.swapaxes(adversarial_rotations(rng), 0, 1), True)):
        exact = deviation_from_first(values, rot)
        assert np.all(spread(values, rot) >= exact * (1 - 1e-12))
        brute = (np.linalg.norm(values - values[:1], axis=-1).max(axis=0) if not rot
                 else rotation_angle(values, values[:1]).max(axis=0))
        np.testing.assert_allclose(exact, brute, rtol=1e-6, atol=1e-12)


def test_the_bake_keeps_one_key_only_for_constant_tracks():
    """The bake's merge of the blocks' keys (autorig.shadow.bake._KeptKeys.merge) writes a track with
    one key when all its kept values are within CONSTANT_EPS of the first."""
    from autorig.shadow.bake import _KeptKeys

    frames = np.array([0, 5, 9])

    def written(values, rotation=False):
        return len(_KeptKeys.merge([KeptTracks(frames, values, np.array([3]))], rotation)[0].frames)

    still = np.array([[0.1, 0.2, 0.3]] * 3) + np.array([[0.0], [CONSTANT_EPS / 4], [0.0]])
    assert written(still) == 1
    moved = still + np.array([[0.0], [0.0], [10 * CONSTANT_EPS]])
    assert written(moved) == 3
    q = quat_from_axis_angle([1.0, 0.0, 0.0], np.array([0.0, 0.0, 1e-7]))
    assert written(q, rotation=True) == 3   # 1e-7 rad is not constant


# --- world poses -------------------------------------------------------------------------------

def random_skeleton(rng, s=12, f=60, moving=0.5):
    parents = np.array([-1] + [int(rng.integers(0, j)) for j in range(1, s)])
    t = np.broadcast_to(rng.normal(0, 0.3, (1, s, 3)), (f, s, 3)).copy()
    axis = rng.normal(size=(s, 3))
    angles = rng.uniform(-1, 1, s)[None] + np.sin(np.arange(f)[:, None] / rng.uniform(5, 30, s)) * rng.uniform(0, 1, s)
    still = rng.uniform(size=s) > moving
    angles[:, still] = angles[:1, still]
    q = quat_make_continuous(quat_from_axis_angle(axis[None], angles), axis=0)
    sc = np.broadcast_to(rng.uniform(0.8, 1.2, (1, s, 3)), (f, s, 3)).copy()
    sc[:, 2] *= 1 + 0.2 * np.sin(np.arange(f) / 7.0)[:, None]   # one joint scales over time
    t[:, 1] += np.sin(np.arange(f) / 11.0)[:, None] * 0.1       # one translates
    return t, q, sc, parents


@pytest.mark.parametrize("seed", range(3))
def test_compose_world_equals_matrix_products_down_the_hierarchy(seed):
    rng = np.random.default_rng(seed)
    t, q, s, parents = random_skeleton(rng)
    moving = (deviation_from_first(t) > 0) | (deviation_from_first(q, True) > 0) | (deviation_from_first(s) > 0)
    h = Hierarchy.of(parents, moving)
    comps = [np.ascontiguousarray(np.take(v, h.moving, axis=1).transpose(2, 1, 0)) for v in (t, q, s)]
    world = compose_world(h, still_locals(t[0, h.order], q[0, h.order], s[0, h.order]), local_columns(*comps))
    ref = world_positions_reference(t, q, s, parents, np.ones(t.shape[1]))     # (F, S, 4, 3)
    ours = np.empty_like(ref)
    ours[:, h.order, 0] = np.moveaxis(world[:, 3], -1, 0)
    ours[:, h.order, 1:] = np.moveaxis(world[:, :3] + world[:, 3:4], -1, 0)
    np.testing.assert_allclose(ours, ref, atol=1e-12)


@pytest.mark.parametrize("seed", range(3))
def test_reduce_pose_tracks_holds_the_world_tolerance_at_every_frame(seed):
    rng = np.random.default_rng(seed)
    t, q, s, parents = random_skeleton(rng, s=14, f=300)
    t[150:, 3] += 0.01                                          # a step in one translation
    q[77, 4] = quat_multiply(q[77, 4], quat_from_axis_angle([0.0, 1.0, 0.0], 0.01))  # a one-frame twitch
    extent = rng.uniform(0, 0.3, t.shape[1])
    tolerance = 1e-4
    result = reduce_pose_tracks(t, q, s, parents, tolerance, extent)
    f = t.shape[0]
    played = [np.stack([play(tr.frames, tr.values, f) for tr in tracks], axis=1)
              for tracks, play in ((result.translation, play_vector), (result.rotation, play_rotation),
                                   (result.scale, play_vector))]
    exact = world_positions_reference(t, q, s, parents, extent)
    approx = world_positions_reference(*played, parents, extent)
    miss = np.linalg.norm(approx - exact, axis=-1)
    assert miss[:, :, 0].max() <= tolerance * (1 + 1e-9)
    assert miss[:, :, 1:].max() <= 10 * tolerance * (1 + 1e-9)
    assert result.max_world_error == pytest.approx(miss[:, :, 0].max(), rel=1e-6, abs=1e-12)
    assert result.keys_after < 0.5 * result.keys_before
    for tracks, values in ((result.translation, t), (result.rotation, q), (result.scale, s)):
        for j, tr in enumerate(tracks):
            np.testing.assert_array_equal(tr.values, values[tr.frames, j])   # keys are bake values
            assert tr.frames[0] == 0 and tr.frames[-1] == f - 1


def test_constant_joints_keep_two_keys_and_a_still_pose_is_exact():
    rng = np.random.default_rng(11)
    t, q, s, parents = random_skeleton(rng, moving=0.0)
    t[:] = t[:1]
    s[:] = s[:1]
    result = reduce_pose_tracks(t, q, s, parents, 1e-4)
    assert result.keys_after == 3 * 2 * t.shape[1]
    assert result.max_world_error <= 1e-12


def test_zero_tolerance_keeps_every_frame():
    rng = np.random.default_rng(2)
    t, q, s, parents = random_skeleton(rng)
    result = reduce_pose_tracks(t, q, s, parents, 0.0)
    assert result.keys_after == result.keys_before


def chain_in_phase(n=10, f=300):
    """n joints in a line along X, each turning about Z at the same constant angular acceleration:
    linear interpolation leads every one of them the same way, so their errors add up at the tip
    and per-track budgets alone are too loose."""
    t = np.zeros((f, n, 3))
    t[:, 1:, 0] = 0.1
    angle = 0.8 * (np.arange(f) / f) ** 2
    q = np.broadcast_to(quat_from_axis_angle([0.0, 0.0, 1.0], angle)[:, None], (f, n, 4)).copy()
    return t, q, np.ones((f, n, 3)), np.arange(n) - 1


def chain_world_error(result, t, q, s, parents):
    f = t.shape[0]
    played = [np.stack([play(tr.frames, tr.values, f) for tr in tracks], axis=1)
              for tracks, play in ((result.translation, play_vector), (result.rotation, play_rotation),
                                   (result.scale, play_vector))]
    extent = np.zeros(t.shape[1])
    return np.linalg.norm(world_positions_reference(*played, parents, extent)[:, :, 0]
                          - world_positions_reference(t, q, s, parents, extent)[:, :, 0], axis=-1).max()


def test_the_world_check_tightens_budgets_where_chain_errors_add_up(monkeypatch):
    t, q, s, parents = chain_in_phase()
    tolerance = 1e-4
    result = reduce_pose_tracks(t, q, s, parents, tolerance)
    assert chain_world_error(result, t, q, s, parents) <= tolerance * (1 + 1e-9)
    # without the world check the first budgets would have been kept, and they miss the tolerance
    monkeypatch.setattr(reduce, "world_miss", lambda exact, approx, extent: (0.0, 0.0))
    unchecked = reduce_pose_tracks(t, q, s, parents, tolerance)
    assert chain_world_error(unchecked, t, q, s, parents) > tolerance
    assert unchecked.keys_after < result.keys_after


def test_playback_in_place_computes_between_keys_as_full_playback():
    """Playing back only the frames between keys gives what interpolating every frame gives."""
    rng = np.random.default_rng(9)
    vec, rot = adversarial_vectors(rng), adversarial_rotations(rng)
    mask = rng.uniform(size=vec.shape[:2]) < 0.3
    mask[:, 0] = mask[:, -1] = True
    ours_v, ours_r = np.moveaxis(vec, -1, 0).copy(), np.moveaxis(rot, -1, 0).copy()   # (C, N, F), played in place
    reduce._play_in_place(ours_v.reshape(3, -1), mask.reshape(-1), False)
    reduce._play_in_place(ours_r.reshape(4, -1), mask.reshape(-1), True)
    for n in range(len(vec)):
        keys = np.flatnonzero(mask[n])
        np.testing.assert_allclose(ours_v[:, n].T, play_vector(keys, vec[n, keys], F), atol=1e-12)
        ref = play_rotation(keys, rot[n, keys], F)
        got = ours_r[:, n].T
        np.testing.assert_allclose(got * np.sign(np.sum(got * ref, -1))[:, None], ref, atol=1e-12)
        np.testing.assert_array_equal(got[keys], rot[n, keys])   # a key plays its own value exactly
