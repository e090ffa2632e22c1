"""Key reduction's batching shortcuts (autorig.anim.reduce): the moving joints of a depth composed in runs
whose parents are a view, the key search gathering only the tracks it searches, and playback in place.

Each is checked against an independent computation (4×4 products frame by frame, the search on
tracks gathered beforehand, the slerp of each frame's keys)."""

import numpy as np

import autorig.anim.reduce as reduce
from autorig.anim.reduce import Hierarchy, compose_world, local_columns, still_locals
from autorig.math import compose_trs, quat_from_axis_angle, quat_make_continuous, quat_slerp


def test_parent_slices_cut_where_the_parents_stop_repeating_or_counting():
    parents = np.array([-1, -1, 0, 0, 1, 2, 3, 3, 3, 5, 7, 8])
    # joints 2..11: parents 0 0 | 1 2 3 | 3 3 | 5 | 7 8
    assert reduce._parent_slices(parents, 2, 12) == ((2, 4, 0, 0), (4, 7, 1, 1), (7, 9, 3, 0), (9, 10, 5, 0),
                                                     (10, 12, 7, 1))
    assert reduce._parent_slices(parents, 0, 2) == ((0, 2, -1, 0),)
    assert reduce._parent_slices(parents, 3, 3) == ()
    for start, stop in ((0, 12), (2, 12), (5, 11)):
        runs = reduce._parent_slices(parents, start, stop)
        assert [j for a, b, _, _ in runs for j in range(a, b)] == list(range(start, stop))
        for a, b, p, step in runs:
            np.testing.assert_array_equal(parents[a:b], p + step * np.arange(b - a))


def test_compose_world_of_moving_siblings_and_cousins_equals_matrix_products():
    """Depth 3 holds moving joints under one parent, under consecutive parents and under a lone one."""
    rng = np.random.default_rng(4)
    parents = np.array([-1, 0, 0, 0, 0, 1, 1, 2, 3, 4, 9, 9, 8])
    s, f = parents.size, 30
    t = rng.normal(0, 0.3, (f, s, 3))
    axis = rng.normal(size=(s, 3))
    angles = rng.uniform(-1, 1, s)[None] + np.sin(np.arange(f)[:, None] / rng.uniform(3, 9, s))
    q = quat_make_continuous(quat_from_axis_angle(axis[None], angles), axis=0)
    sc = rng.uniform(0.8, 1.2, (f, s, 3))
    still = np.array([3])                       # one still joint among moving siblings
    t[:, still], q[:, still], sc[:, still] = t[:1, still], q[:1, still], sc[:1, still]
    moving = np.ones(s, dtype=bool)
    moving[still] = False
    h = Hierarchy.of(parents, moving)
    assert any(step == 1 and b - a > 1 for runs in h.moving_runs for a, b, _, step in runs)
    assert any(step == 0 and b - a > 1 for runs in h.moving_runs for a, b, p, step in runs if p >= 0)
    comps = [np.ascontiguousarray(np.take(v, h.moving, axis=1).transpose(2, 1, 0)) for v in (t, q, sc)]
    world = compose_world(h, still_locals(t[0, h.order], q[0, h.order], sc[0, h.order]), local_columns(*comps))
    local = compose_trs(t, q, sc)                                           # (F, S, 4, 4)
    ref = np.empty_like(local)
    for j, p in enumerate(parents):
        ref[:, j] = local[:, j] if p < 0 else ref[:, p] @ local[:, j]
    ours = np.moveaxis(world, -1, 0)                                        # (F, S, 4 columns, 3 rows)
    np.testing.assert_allclose(np.swapaxes(ours, -1, -2), ref[:, h.order, :3], atol=1e-12)


def test_the_search_on_chosen_rows_equals_the_search_on_them_gathered():
    rng = np.random.default_rng(2)
    comps = np.cumsum(rng.normal(0, 0.01, (3, 9, 80)), axis=-1)
    comps[:, 4] = comps[:, 4, :1]                                           # a still track among them
    rows = np.array([7, 1, 4, 5])
    budget = np.full(rows.size, 0.004)
    deviation = reduce._deviation(np.swapaxes(np.take(comps, rows, axis=1), 1, 2), False)
    gathered = reduce._keys(np.take(comps, rows, axis=1), budget, deviation, False)
    np.testing.assert_array_equal(reduce._keys(comps, budget, deviation, False, rows=rows), gathered)
    assert gathered[[0, 1, 3]].sum(axis=1).min() > 2 and gathered[2].sum() == 2


def test_playback_in_place_keeps_the_keys_and_slerps_between_them():
    rng = np.random.default_rng(5)
    angles = np.cumsum(rng.normal(0, 0.1, (50, 4)), axis=0)                # (F, N)
    rot = quat_make_continuous(quat_from_axis_angle(rng.normal(size=(1, 4, 3)), angles), axis=0)
    comps = np.ascontiguousarray(rot.transpose(2, 1, 0))                   # (4, N, F)
    mask = rng.uniform(size=comps.shape[1:]) < 0.2
    mask[:, 0] = mask[:, -1] = True
    played = comps.copy()
    reduce._play_in_place(played.reshape(4, -1), mask.reshape(-1), True)   # a view: in place
    assert not np.array_equal(played, comps)
    np.testing.assert_array_equal(played[:, mask], comps[:, mask])          # keys keep their values
    # independently: every frame between keys is the short-arc slerp of the keys around it
    for n in range(comps.shape[1]):
        keys = np.flatnonzero(mask[n])
        frames = np.flatnonzero(~mask[n])
        b = np.searchsorted(keys, frames)
        a_key, b_key = keys[b - 1], keys[b]
        t = (frames - a_key) / (b_key - a_key)
        qa, qb = rot[a_key, n], rot[b_key, n]
        qb = np.where(np.sum(qa * qb, axis=-1, keepdims=True) < 0.0, -qb, qb)
        np.testing.assert_allclose(played[:, n, frames].T, quat_slerp(qa, qb, t), atol=1e-12)


def test_reach_is_the_same_whether_the_roots_come_first_or_not():
    """Two roots; in the first order the second root comes after children (no slice of children)."""
    rng = np.random.default_rng(6)
    parents = np.array([-1, 0, 1, -1, 1, 3, 2])
    position = rng.normal(size=(parents.size, 3, 20))
    got = reduce.reach(position, parents)
    bone = np.array([0.0 if p < 0 else np.linalg.norm(position[j] - position[p], axis=0).max()
                     for j, p in enumerate(parents)])
    expected = np.array([max(bone[1] + max(bone[2] + bone[6], bone[4]), 0.0), max(bone[2] + bone[6], bone[4]),
                         bone[6], bone[5], 0.0, 0.0, 0.0])
    np.testing.assert_allclose(got, expected, rtol=1e-12)
    order = np.array([0, 3, 1, 2, 4, 5, 6])                               # roots first: the children a slice
    rank = np.argsort(order)
    roots_first = np.where(parents[order] >= 0, rank[np.maximum(parents[order], 0)], -1)
    np.testing.assert_array_equal(reduce.reach(position[order], roots_first), got[order])
