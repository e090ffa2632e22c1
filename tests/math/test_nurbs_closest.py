"""Closest point on a surface: the fast paths of the search against independent brute force.

The search stops early for a result on the surface (distance ~0: the global minimum, no
bound needed), finishes a converged Newton step on its Taylor expansion instead of a new
evaluation, and hands back the partials S_u, S_v of its result. Each is checked here against
dense sampling or ``surface_derivatives`` (a separate evaluation path).
"""

import numpy as np
import pytest

from autorig.math import nurbs as nb
from autorig.math import nurbs_search as ns


def _ribbon():
    """Degree 1 × 3 ribbon (2 rows of 7 CVs), wavy, as the biped's spine ribbon."""
    x = np.linspace(0, 6, 7)
    spine = np.stack([x, 0.5 * np.sin(1.7 * x), 0.2 * np.cos(x)], -1)
    cvs = np.stack([spine - [0, 0, 0.5], spine + [0, 0, 0.5]])
    return cvs, nb.uniform_maya_knots(2, 1), nb.uniform_maya_knots(7, 3), 1, 3


def _fold():
    """A sheet folded back on itself: two layers 0.4 apart joined by a tight bend."""
    t = np.linspace(0, 1, 8)
    fold = np.stack([np.r_[2 - 2 * t[:4], 2 * t[:4]], np.zeros(8), np.r_[np.zeros(4), 0.4 * np.ones(4)]], -1)
    fold[3, 0], fold[4, 0] = -0.3, -0.3
    cvs = np.stack([fold + [0, y, 0] for y in np.linspace(0, 2, 4)])
    return cvs, nb.uniform_maya_knots(4, 3), nb.uniform_maya_knots(8, 3), 3, 3


def _bumpy(seed=2, amplitude=0.5):
    rng = np.random.default_rng(seed)
    gx, gy = np.meshgrid(np.linspace(0, 4, 5), np.linspace(0, 4, 5), indexing="ij")
    cvs = np.stack([gx, gy, rng.normal(size=(5, 5)) * amplitude], -1)
    return cvs, nb.uniform_maya_knots(5, 3), nb.uniform_maya_knots(5, 3), 3, 3


def _dense(cvs, ku, kv, du, dv, q, n=301):
    """Brute force: distance from each query (m, d) to a dense parameter grid (never below the
    true distance)."""
    (ulo, uhi), (vlo, vhi) = nb.knot_domain(ku, du), nb.knot_domain(kv, dv)
    gu, gv = np.meshgrid(np.linspace(ulo, uhi, n), np.linspace(vlo, vhi, n), indexing="ij")
    p = nb.surface_point(cvs, ku, kv, du, dv, gu.ravel(), gv.ravel())
    d2 = np.sum(p * p, -1)[None] - 2 * q @ p.T + np.sum(q * q, -1)[:, None]
    return np.sqrt(np.maximum(d2.min(-1), 0.0))


def _check_result(cvs, ku, kv, du, dv, q, u, v, pos, dist, periodic=(False, False)):
    """The result is a point of the surface at (u, v), at the distance reported."""
    np.testing.assert_allclose(pos, nb.surface_point(cvs, ku, kv, du, dv, u, v, None, *periodic), atol=1e-12)
    np.testing.assert_allclose(dist, np.linalg.norm(pos - q, axis=-1), atol=1e-12)


@pytest.mark.parametrize("make", [_ribbon, _fold, _bumpy])
def test_queries_on_the_surface_return_the_point_itself(make):
    """A query on the surface (also on one layer of a fold, and on the edges) is its own closest
    point: distance ~0, the same position, and parameters giving that position."""
    cvs, ku, kv, du, dv = make()
    (ulo, uhi), (vlo, vhi) = nb.knot_domain(ku, du), nb.knot_domain(kv, dv)
    rng = np.random.default_rng(1)
    u0, v0 = rng.uniform(ulo, uhi, 400), rng.uniform(vlo, vhi, 400)
    u0[:40], v0[40:80] = ulo, vhi                                      # on the domain's edges
    q = nb.surface_point(cvs, ku, kv, du, dv, u0, v0)
    for guess in (None, (u0 + 0.01 * (uhi - ulo), v0 - 0.01 * (vhi - vlo))):
        u, v, pos, dist = nb.closest_point_on_surface(cvs, ku, kv, du, dv, q, guess=guess)
        assert np.all(dist < 1e-9)
        np.testing.assert_allclose(pos, q, atol=1e-9)
        _check_result(cvs, ku, kv, du, dv, q, u, v, pos, dist)


def test_partials_are_the_surface_derivatives_at_the_result():
    """``partials=True`` hands back S_u, S_v at the result, equal to a separate evaluation,
    for on-surface, off-surface, edge-projecting and warm-started queries."""
    for make in (_ribbon, _fold, _bumpy):
        cvs, ku, kv, du, dv = make()
        lo, hi = cvs.reshape(-1, 3).min(0), cvs.reshape(-1, 3).max(0)
        rng = np.random.default_rng(4)
        q = rng.uniform(lo - 0.6, hi + 0.6, size=(300, 3))
        for guess in (None, (np.zeros(300), np.zeros(300))):
            u, v, pos, dist, s_u, s_v = nb.closest_point_on_surface(cvs, ku, kv, du, dv, q, guess=guess,
                                                                    partials=True)
            d = nb.surface_derivatives(cvs, ku, kv, du, dv, u, v, 1)
            scale = np.abs(d[1, 0]).max() + np.abs(d[0, 1]).max()
            np.testing.assert_allclose(s_u, d[1, 0], atol=1e-8 * scale)
            np.testing.assert_allclose(s_v, d[0, 1], atol=1e-8 * scale)
            assert np.all(dist <= _dense(cvs, ku, kv, du, dv, q) + 1e-9)
            _check_result(cvs, ku, kv, du, dv, q, u, v, pos, dist)


def test_off_surface_and_edge_queries_vs_brute_force_with_converged_residuals():
    """Off-surface queries (most of them projecting onto an edge of the ribbon): never farther
    than brute force, and interior results are stationary (residual ⟂ S_u, S_v)."""
    cvs, ku, kv, du, dv = _ribbon()
    rng = np.random.default_rng(7)
    q = np.stack([rng.uniform(-1, 7, 500), rng.uniform(-1.5, 1.5, 500), rng.uniform(-1.5, 1.5, 500)], -1)
    u, v, pos, dist = nb.closest_point_on_surface(cvs, ku, kv, du, dv, q)
    assert np.all(dist <= _dense(cvs, ku, kv, du, dv, q, 401) + 1e-9)
    _check_result(cvs, ku, kv, du, dv, q, u, v, pos, dist)
    d = nb.surface_derivatives(cvs, ku, kv, du, dv, u, v, 1)
    r = pos - q
    inside = (u > 1e-9) & (u < 1 - 1e-9) & (v > 1e-9) & (v < 4 - 1e-9)
    assert inside.sum() > 20
    np.testing.assert_allclose(np.sum(r * d[1, 0], -1)[inside], 0, atol=1e-8)
    np.testing.assert_allclose(np.sum(r * d[0, 1], -1)[inside], 0, atol=1e-8)


def test_animated_ribbon_rider_equals_per_frame_brute_force():
    """The biped's case: a ribbon deforming every frame and a rider on its centre line (plus
    frames where it hovers off it): the batched answer equals each frame's brute force."""
    cvs, ku, kv, du, dv = _ribbon()
    frames = 60
    t = np.linspace(0, 2 * np.pi, frames)
    moving = np.broadcast_to(cvs, (frames,) + cvs.shape).copy()
    moving[:, :, 6] += 0.4 * np.stack([np.zeros(frames), np.sin(t), np.cos(t)], -1)[:, None]
    v_ride = 2.0 + 1.5 * np.sin(t)
    q = nb.surface_point(moving, ku, kv, du, dv, np.full(frames, 0.5), v_ride)
    q[::4] += 0.3 * np.array([0.0, 0.6, 0.8])                          # every 4th frame hovers off
    u, v, pos, dist, s_u, _ = nb.closest_point_on_surface(moving, ku, kv, du, dv, q, partials=True)
    _, _, _, d_warm = nb.closest_point_on_surface(moving, ku, kv, du, dv, q, guess=(np.full(frames, 0.5), v_ride))
    for f in range(frames):
        brute = _dense(moving[f], ku, kv, du, dv, q[f:f + 1], 201)[0]
        assert dist[f] <= brute + 1e-9 and d_warm[f] <= brute + 1e-9
    on = np.ones(frames, dtype=bool)
    on[::4] = False
    assert np.all(dist[on] < 1e-9)
    np.testing.assert_allclose(v[on], v_ride[on], atol=1e-8)
    np.testing.assert_allclose(pos, nb.surface_point(moving, ku, kv, du, dv, u, v), atol=1e-12)
    np.testing.assert_allclose(s_u, nb.surface_derivatives(moving, ku, kv, du, dv, u, v, 1)[1, 0], atol=1e-8)


def test_periodic_surface_vs_brute_force():
    """A tube periodic in v (Maya periodic knots, wrapped CVs): queries inside and outside it."""
    n, p = 8, 3
    kv = nb.uniform_maya_knots(n, p, "periodic")
    ang = 2 * np.pi * np.arange(n - p) / (n - p)
    ring = np.stack([np.cos(ang), np.sin(ang)], -1)
    ring = np.concatenate([ring, ring[:p]])                               # the p wrapped CVs
    x = np.linspace(0, 3, 4)
    cvs = np.stack([np.c_[np.full(n, xi), ring * (1 + 0.2 * xi)] for xi in x])   # (4, 8, 3)
    ku = nb.uniform_maya_knots(4, 3)
    rng = np.random.default_rng(3)
    q = np.c_[rng.uniform(-0.5, 3.5, 300), rng.uniform(-2.5, 2.5, (300, 2))]
    u, v, pos, dist = nb.closest_point_on_surface(cvs, ku, kv, 3, p, q, periodic_v=True)
    (ulo, uhi), (vlo, vhi) = nb.knot_domain(ku, 3), nb.knot_domain(kv, p)
    gu, gv = np.meshgrid(np.linspace(ulo, uhi, 301), np.linspace(vlo, vhi, 401), indexing="ij")
    pts = nb.surface_point(cvs, ku, kv, 3, p, gu.ravel(), gv.ravel(), None, False, True)
    brute = np.sqrt(np.maximum((np.sum(pts * pts, -1)[None] - 2 * q @ pts.T + np.sum(q * q, -1)[:, None]).min(-1),
                               0.0))
    assert np.all(dist <= brute + 1e-9)
    np.testing.assert_allclose(dist, brute, atol=5e-3)
    _check_result(cvs, ku, kv, 3, p, q, u, v, pos, dist, (False, True))


def _kkt_violation(cvs, ku, kv, du, dv, q, u, v):
    """(n,) how far (u, v) is from a stationary point of ½|S − q|² over the domain: the gradient
    components (S_u·r, S_v·r), r = S − q, that do not vanish, except where a domain edge holds
    the parameter and the descent points out of it."""
    (ulo, uhi), (vlo, vhi) = nb.knot_domain(ku, du), nb.knot_domain(kv, dv)
    d = nb.surface_derivatives(cvs, ku, kv, du, dv, u, v, 1)
    r = d[0, 0] - q
    g_u, g_v = np.sum(d[1, 0] * r, -1), np.sum(d[0, 1] * r, -1)
    g_u = np.where(u <= ulo, np.minimum(g_u, 0.0), np.where(u >= uhi, np.maximum(g_u, 0.0), g_u))
    g_v = np.where(v <= vlo, np.minimum(g_v, 0.0), np.where(v >= vhi, np.maximum(g_v, 0.0), g_v))
    return np.maximum(np.abs(g_u), np.abs(g_v))


def test_newton_from_far_starts_reaches_stationary_points():
    """Newton's line search (batched backtracking, descent steps, and the longer tries for a row
    whose steps shrink slowly, as along a flat valley or an edge of the ribbon): from starts at
    the far end of the ribbon, every query in a box around it converges to a stationary point
    (gradient ⟂, or held by an edge) no farther than its start, and the global search stays
    no farther than dense brute force."""
    cvs, ku, kv, du, dv = _ribbon()
    rng = np.random.default_rng(11)
    n = 400
    q = np.stack([rng.uniform(-1, 7, n), rng.uniform(-1.5, 1.5, n), rng.uniform(-1.5, 1.5, n)], -1)
    search = ns.SurfaceSearch(cvs, None, q, ku, kv, du, dv, False, False, 4, 40)
    idx = np.arange(n)
    u0, v0 = rng.uniform(0, 1, n), np.where(q[:, 0] > 3, 0.0, 4.0)               # the far end
    start = np.linalg.norm(nb.surface_point(cvs, ku, kv, du, dv, u0, v0) - q, axis=-1)
    u, v, pos, dist2, converged, _ = search.newton(idx, u0, v0)
    assert converged.all()
    assert np.all(np.sqrt(dist2) <= start + 1e-12)
    _check_result(cvs, ku, kv, du, dv, q, u, v, pos, np.sqrt(dist2))
    assert np.all(_kkt_violation(cvs, ku, kv, du, dv, q, u, v) < 1e-7)
    _, _, _, dist = nb.closest_point_on_surface(cvs, ku, kv, du, dv, q)
    assert np.all(dist <= _dense(cvs, ku, kv, du, dv, q, 401) + 1e-9)
