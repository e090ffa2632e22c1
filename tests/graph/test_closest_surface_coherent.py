"""The frame-coherent closest point on a NURBS surface (NurbsSurfaceData.closest_point_coherent):
its time interpolation of the guesses, and its result against the global search."""

import numpy as np

from autorig.graph.data import NurbsSurfaceData
from autorig.math import nurbs as nb


def test_strided_guesses_pass_through_the_samples_and_follow_motion():
    stride, count = 8, 100
    frames = np.arange(count)
    solved = frames[::stride]
    # through every sample, exact for linear motion (ends included)
    line = 0.3 + 0.01 * frames
    upto = solved[-1] + 1
    np.testing.assert_allclose(nb.interpolate_strided(line[::stride], stride, count)[:upto], line[:upto], atol=1e-14)
    wave = np.sin(0.05 * frames)
    got = nb.interpolate_strided(wave[::stride], stride, count)
    np.testing.assert_allclose(got[solved], wave[solved], atol=1e-14)
    # smooth motion: far closer than linear interpolation between the samples
    inner = slice(stride, solved[-1] - stride)
    linear = np.interp(frames, solved, wave[::stride])
    assert np.abs(got - wave)[inner].max() < 0.1 * np.abs(linear - wave)[inner].max()
    # held after the last solved frame
    np.testing.assert_allclose(got[solved[-1]:], wave[solved[-1]], atol=1e-14)


def _moving_ribbon(frames):
    x = np.linspace(0, 6, 7)
    spine = np.stack([x, 0.5 * np.sin(1.7 * x), 0.2 * np.cos(x)], -1)
    cvs = np.broadcast_to(np.stack([spine - [0, 0, 0.5], spine + [0, 0, 0.5]]), (frames, 2, 7, 3)).copy()
    t = np.linspace(0, 4 * np.pi, frames)
    cvs[:, :, 6] += 0.4 * np.stack([np.zeros(frames), np.sin(t), np.cos(0.7 * t)], -1)[:, None]
    return NurbsSurfaceData.uniform(cvs, 1, 3), t


def test_coherent_rider_equals_the_global_search_with_partials():
    """A rider sliding on a deforming ribbon (the biped's ribbon spine), plus stretches where it
    leaves the surface: the coherent search equals the global one, and its partials are the
    surface's derivatives at the result."""
    surf, t = _moving_ribbon(400)
    v_ride = 2.0 + 1.5 * np.sin(0.5 * t)
    q = surf.point(np.full(400, 0.5), v_ride)
    q[150:200] += np.array([0.0, 0.3, 0.4])                       # hovering off the ribbon for a while
    u, v, pos, dist, s_u, s_v = surf.closest_point_coherent(q, partials=True)
    gu, gv, gpos, gdist = surf.closest_point(q)
    np.testing.assert_allclose(dist, gdist, atol=1e-9)
    np.testing.assert_allclose(pos, gpos, atol=1e-7)
    on = np.ones(400, dtype=bool)
    on[150:200] = False
    np.testing.assert_allclose(v[on], v_ride[on], atol=1e-8)
    np.testing.assert_allclose(u[on], 0.5, atol=1e-8)
    d = surf.derivatives(u, v, 1)
    np.testing.assert_allclose(s_u, d[1, 0], atol=1e-8)
    np.testing.assert_allclose(s_v, d[0, 1], atol=1e-8)
    np.testing.assert_allclose(pos, nb.surface_point(surf.cvs, surf.knots_u, surf.knots_v, 1, 3, u, v), atol=1e-12)


def test_incoherent_queries_equal_the_global_search_frame_by_frame():
    """Queries jumping about (no smooth motion: the strided frames' parameters jump) get the global
    search for every frame, the strided frames keeping their first solve: the same answer as the
    global search over all frames, and no farther than dense brute force; for a constant surface
    with animated queries and for an animated surface with a constant query."""
    surf, _ = _moving_ribbon(96)
    rng = np.random.default_rng(5)
    q = np.stack([rng.uniform(-1, 7, 96), rng.uniform(-1.5, 1.5, 96), rng.uniform(-1.5, 1.5, 96)], -1)
    still = NurbsSurfaceData.uniform(surf.cvs[0], 1, 3)
    for data, points in ((still, q), (surf, q[0])):
        u, v, pos, dist, s_u, s_v = data.closest_point_coherent(points, stride=8, partials=True)
        gu, gv, gpos, gdist, gs_u, gs_v = data.closest_point(points, partials=True)
        assert dist.shape == (96,) and s_u.shape == (96, 3)
        np.testing.assert_allclose(dist, gdist, atol=1e-12)
        np.testing.assert_allclose(pos, gpos, atol=1e-9)
        np.testing.assert_allclose(s_v, gs_v, atol=1e-7)
        d = data.derivatives(u, v, 1)
        np.testing.assert_allclose(s_u, d[1, 0], atol=1e-8)
        cvs = np.broadcast_to(data.cvs, (96, 2, 7, 3))
        gu_, gv_ = np.meshgrid(np.linspace(0, 1, 41), np.linspace(0, 4, 401), indexing="ij")
        for f in range(0, 96, 7):
            pts = nb.surface_point(cvs[f], data.knots_u, data.knots_v, 1, 3, gu_.ravel(), gv_.ravel())
            brute = np.sqrt(np.min(np.sum((pts - np.broadcast_to(points, (96, 3))[f]) ** 2, -1)))
            assert dist[f] <= brute + 1e-9
