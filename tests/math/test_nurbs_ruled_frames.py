"""Closest point on an animated ruled surface (autorig.math.nurbs_closest_frames.RuledFrames /
solve_ruled_frames): each query on its own frame's ribbon. Checked frame by frame against
independent brute force (dense sampling of ``surface_point``, then the best sample refined
by a dense local grid), ``surface_derivatives``, and the general search
(``nurbs_search.SurfaceSearch``) the lean path stands in for."""

import numpy as np
import pytest

from autorig.graph.data import NurbsSurfaceData
from autorig.math import nurbs as nb
from autorig.math import nurbs_search as ns
from autorig.math import nurbs_closest_frames as ncf

from tests.math.test_nurbs_ruled import _assert_consistent, _bilinear, _collapsed, _ribbon, _transposed, _u_shape

SURFACES = [_ribbon, _transposed, _u_shape, _collapsed, _bilinear]
FRAMES = 8


def _animated(make, frames=FRAMES, seed=0):
    """The surface ``make`` bent differently on every frame (each CV moved by a smooth
    per-frame offset), (F, n_u, n_v, 3); frame 1 collapses the rows onto each other (A = B)
    and frame 2 onto one point (every CV equal): degenerate frames amid ordinary ones."""
    cvs, ku, kv, du, dv = make()
    rng = np.random.default_rng(seed)
    bend = rng.normal(scale=0.25, size=(frames, 1, 1, 3)) * np.sin(np.arange(cvs.size // 3)).reshape(cvs.shape[:2])[
        None, :, :, None]
    anim = cvs[None] + bend
    linear = 0 if du == 1 and cvs.shape[0] == 2 else 1
    rows = np.moveaxis(anim[1], linear, 0)
    mean = 0.5 * (rows[0] + rows[1])
    anim[1] = np.moveaxis(np.stack([mean, mean]), 0, linear)
    anim[2] = cvs.reshape(-1, 3).mean(0)
    return anim, ku, kv, du, dv


def _brute_frame(cvs, ku, kv, du, dv, q, n=201):
    """Distance from each query (m, 3) to one constant surface: the nearest of n × n samples,
    then an 11 × 11 grid over the two sample steps around it, 5 times finer each round (8 rounds)."""
    (ulo, uhi), (vlo, vhi) = nb.knot_domain(ku, du), nb.knot_domain(kv, dv)
    us, vs = np.linspace(ulo, uhi, n), np.linspace(vlo, vhi, n)
    gu, gv = (x.ravel() for x in np.meshgrid(us, vs, indexing="ij"))
    pts = nb.surface_point(cvs, ku, kv, du, dv, gu, gv)
    d2 = np.sum(pts * pts, -1)[None] - 2 * q @ pts.T + np.sum(q * q, -1)[:, None]
    k = np.argmin(d2, -1)
    bu, bv, hu, hv = gu[k], gv[k], (uhi - ulo) / (n - 1), (vhi - vlo) / (n - 1)
    best = np.sqrt(np.maximum(d2[np.arange(len(q)), k], 0.0))
    steps = np.linspace(-1, 1, 11)
    for _ in range(8):
        lu = np.clip(bu[:, None, None] + hu * steps[:, None], ulo, uhi) + 0 * steps
        lv = np.clip(bv[:, None, None] + hv * steps[None, :], vlo, vhi) + 0 * steps[:, None]
        p = nb.surface_point(cvs, ku, kv, du, dv, lu, lv)                          # (m, 11, 11, 3)
        d = np.linalg.norm(p - q[:, None, None], axis=-1).reshape(len(q), -1)
        j = np.argmin(d, -1)
        best = np.minimum(best, d[np.arange(len(q)), j])
        bu, bv = lu.reshape(len(q), -1)[np.arange(len(q)), j], lv.reshape(len(q), -1)[np.arange(len(q)), j]
        hu, hv = hu / 5, hv / 5
    return best


def _queries(anim, ku, kv, du, dv, rng, per_frame=30):
    """Per frame: 10 on the surface (interior, an edge, a corner), 10 near it, 10 off it
    (in a box around it): (F·per_frame, 3) queries, the frame of each, the on-surface mask."""
    (ulo, uhi), (vlo, vhi) = nb.knot_domain(ku, du), nb.knot_domain(kv, dv)
    frames = np.repeat(np.arange(len(anim)), per_frame)
    u, v = rng.uniform(ulo, uhi, len(frames)), rng.uniform(vlo, vhi, len(frames))
    u[::per_frame], v[1::per_frame] = ulo, vhi
    u[2::per_frame], v[2::per_frame] = uhi, vlo
    kind = np.tile(np.arange(per_frame) * 3 // per_frame, len(anim))               # 0 on, 1 near, 2 off
    q = nb.surface_point(anim[frames], ku, kv, du, dv, u, v)
    q[kind == 1] += rng.normal(scale=0.05, size=q[kind == 1].shape)
    lo, hi = anim.reshape(-1, 3).min(0), anim.reshape(-1, 3).max(0)
    q[kind == 2] = rng.uniform(lo - 1.0, hi + 1.0, size=q[kind == 2].shape)
    return q, frames, kind == 0


def _general(cv, q, ku, kv, du, dv, guess=None):
    """The general search's answer (no ruled path): (u, v, pos, dist²)."""
    search = ns.SurfaceSearch(cv, None, q, ku, kv, du, dv, False, False, 4, 20)
    out = search.full_search(np.arange(len(q))) if guess is None else search.warm_search(*guess)
    return out[:4]


@pytest.mark.parametrize("make", SURFACES)
def test_animated_ruled_closest_point_vs_brute_force(make):
    """On-, near- and off-surface queries on an animated ruled surface (degenerate frames
    included), from the global search and from good and bad guesses: finite, never farther
    than brute force, on-surface queries found, points and partials as evaluated, and the
    same distances as the general search."""
    anim, ku, kv, du, dv = _animated(make)
    rng = np.random.default_rng(5)
    q, frames, on = _queries(anim, ku, kv, du, dv, rng)
    cv = anim[frames]
    brute = np.empty(len(q))
    for f in range(len(anim)):
        brute[frames == f] = _brute_frame(anim[f], ku, kv, du, dv, q[frames == f])
    (ulo, uhi), (vlo, vhi) = nb.knot_domain(ku, du), nb.knot_domain(kv, dv)
    general = np.sqrt(_general(cv, q, ku, kv, du, dv)[3])
    # (the general search itself misses a few queries by a corner where the rows meet, |D| = 0:
    # its gradient there is that of one row; those rows must get its answer, the others brute force's)
    sound = general <= brute + 1e-9
    assert sound.mean() > 0.98
    guesses = (None, (np.full(len(q), ulo), np.full(len(q), vhi)),
               (rng.uniform(ulo, uhi, len(q)), rng.uniform(vlo, vhi, len(q))))
    for guess in guesses:
        u, v, pos, dist, s_u, s_v = nb.closest_point_on_surface(cv, ku, kv, du, dv, q, guess=guess, partials=True)
        for x in (u, v, pos, dist, s_u, s_v):
            assert np.all(np.isfinite(x))
        # never farther than the general search from the same guess (its answer where it is sound)
        before = general if guess is None else np.sqrt(_general(cv, q, ku, kv, du, dv, guess)[3])
        assert np.all(dist <= before + 1e-9)
        sound_here = sound & (before <= brute + 1e-9)
        assert np.all(dist[sound_here] <= brute[sound_here] + 1e-9)
        assert np.all(dist[on & sound] < 1e-9)
        np.testing.assert_allclose(dist[sound_here], general[sound_here], atol=1e-9)
        _assert_consistent(cv, ku, kv, du, dv, q, u, v, pos, dist, s_u, s_v)


def _frames_search(anim, frames, q, make):
    cvs, ku, kv, du, dv = make()
    linear = 0 if du == 1 and cvs.shape[0] == 2 else 1
    rows = anim[frames] if linear == 0 else np.swapaxes(anim[frames], -3, -2)
    knots, degree = (kv, dv) if linear == 0 else (ku, du)
    on2 = (1e-11 * np.abs(anim).max()) ** 2
    return ncf.RuledFrames(rows, q, knots, degree, on2), knots, degree, linear


def _rows_with_derivatives(make, seed, m):
    """A search over ``m`` random (frame, v) rows of an animated surface, a tenth of them on span
    breaks, and the truth for its evaluation: the rows' curve derivatives of A and D = B − A,
    each (3, m, 3) (orders 0–2), from ``nb.curve_derivatives`` on the rows' own frames."""
    anim, *_ = _animated(make)
    rng = np.random.default_rng(seed)
    frames = rng.integers(0, len(anim), m)
    search, knots, degree, linear = _frames_search(anim, frames, np.zeros((m, 3)), make)
    lo, hi = nb.knot_domain(knots, degree)
    v = rng.uniform(lo, hi, m)
    breaks = nb.span_breaks(knots, degree)
    v[:m // 10] = breaks[rng.integers(0, len(breaks), m // 10)]
    rows = np.moveaxis(anim[frames], linear + 1, 1)                                  # (m, 2, n, 3)
    a = nb.curve_derivatives(rows[:, 0], knots, degree, v, 2)                        # (3, m, 3)
    b = nb.curve_derivatives(rows[:, 1], knots, degree, v, 2)
    return search, v, a, b - a


@pytest.mark.parametrize("make", SURFACES)
def test_frames_evaluate_matches_surface_derivatives(make):
    """A, D = B − A and their first two v-derivatives, per row on its own frame, every row at
    once (slices per span) and a subset (gathered), equal the rows' curve derivatives."""
    search, v, a, d = _rows_with_derivatives(make, seed=1, m=200)
    for sub, at in ((None, slice(None)), (np.arange(0, 200, 3), slice(0, 200, 3))):
        ea, ed = search.evaluate(sub, v[at], 2)
        np.testing.assert_allclose(np.moveaxis(ea, 1, 2), a[:, at], atol=1e-10)
        np.testing.assert_allclose(np.moveaxis(ed, 1, 2), d[:, at], atol=1e-10)


@pytest.mark.parametrize("make", SURFACES)
def test_frames_newton_settles_on_surface_queries_only(make):
    """From the nearest sample, the lean Newton brings on-surface queries onto the surface
    (its own certificate: a settled result is a surface point, re-evaluated here, within
    roundoff of its query), and never calls an off-surface query settled."""
    anim, ku, kv, du, dv = _animated(make, seed=4)
    rng = np.random.default_rng(9)
    q, frames, on = _queries(anim, ku, kv, du, dv, rng)
    search, _, _, linear = _frames_search(anim, frames, q, make)
    t, w, pos, f, settled, s_t, s_w = search.newton(search.sample_start(4))
    assert np.all(np.isfinite(pos)) and np.all(np.isfinite(f[settled]))
    (tlo, thi) = nb.knot_domain(ku, du) if linear == 0 else nb.knot_domain(kv, dv)
    lin = tlo + t * (thi - tlo)
    u, v = (lin, w) if linear == 0 else (w, lin)
    point = nb.surface_point(anim[frames], ku, kv, du, dv, u, v)
    np.testing.assert_allclose(pos[settled], point[settled], atol=1e-12)
    assert np.all(np.linalg.norm(point - q, axis=-1)[settled] < 1e-9)
    general = np.sqrt(_general(anim[frames], q, ku, kv, du, dv)[3])
    assert np.count_nonzero(general > 1e-6) > len(q) / 2
    assert not np.any(settled & (general > 1e-6))            # off the surface: the general search's
    assert settled[on].mean() > 0.9                          # on it: nearly all settled here


def test_coherent_rider_on_a_skinned_ribbon_matches_the_global_search():
    """A rider sliding along an animated ribbon across its span breaks (and held on one):
    the frame-coherent search (warm starts from every 16th frame) gives the global search's
    points, parameters and normals."""
    cvs, ku, kv, du, dv = _ribbon()
    n = 400
    time = np.linspace(0, 6 * np.pi, n)
    anim = np.broadcast_to(cvs, (n,) + cvs.shape).copy()
    anim[:, :, 6] += 0.3 * np.stack([np.zeros(n), np.sin(time), np.cos(0.7 * time)], -1)[:, None]
    anim[:, :, 3] += 0.2 * np.stack([np.sin(0.5 * time), np.zeros(n), np.zeros(n)], -1)[:, None]
    surface = NurbsSurfaceData(anim, ku, kv, du, dv)
    for v_path in (2.0 + 1.5 * np.sin(0.3 * time), np.full(n, 2.0)):
        q = surface.point(0.5, v_path)
        u, v, pos, dist, s_u, s_v = surface.closest_point_coherent(q, partials=True)
        gu, gv, gpos, gdist = _general(anim, q, ku, kv, du, dv)
        np.testing.assert_allclose(pos, gpos, atol=1e-9)
        np.testing.assert_allclose(v, v_path, atol=1e-8)
        np.testing.assert_allclose(u, 0.5, atol=1e-8)
        assert np.all(dist < 1e-9)
        np.testing.assert_allclose(surface.normal(u, v, (s_u, s_v)), surface.normal(gu, gv), atol=1e-8)


def _crossing():
    """Rows that cross (D = B − A passes through 0 mid-strip and changes sign: a bow tie)."""
    s = np.stack([np.linspace(0, 6, 7), 0.5 * np.sin(np.linspace(0, 6, 7)), np.zeros(7)], -1)
    off = np.array([0, 0.3, 1.0]) * np.linspace(-1, 1, 7)[:, None]
    return np.stack([s - off, s + off]), nb.uniform_maya_knots(2, 1), nb.uniform_maya_knots(7, 3), 1, 3


def _end_moving(make, frames=FRAMES, seed=3, scale=0.3):
    """The surface ``make`` with only its last CV of each row moving (the bench's skinned end):
    (F, n_u, n_v, 3)."""
    cvs, ku, kv, du, dv = make()
    anim = np.broadcast_to(cvs, (frames,) + cvs.shape).copy()
    move = np.random.default_rng(seed).normal(scale=scale, size=(frames, 3))
    if du == 1 and cvs.shape[0] == 2:
        anim[:, :, -1] += move[:, None]
    else:
        anim[:, -1, :] += move[:, None]
    return anim, ku, kv, du, dv


def _gently_moving(make, frames=FRAMES, seed=8, scale=0.01):
    """The surface ``make`` with every CV moving a little, each frame differently."""
    cvs, ku, kv, du, dv = make()
    move = np.random.default_rng(seed).normal(scale=scale, size=(frames,) + cvs.shape)
    return cvs[None] + move, ku, kv, du, dv


MOTIONS = {"degenerate": _animated, "every": _gently_moving, "end": _end_moving}


def test_segment_distance_matches_dense_sampling():
    """The distance between two segments, against the nearest of a dense grid of point pairs
    (never above it; below it by no more than the grid's step can hide) and exact cases:
    parallel, crossing, skew, touching at an end and degenerate (a point) segments."""
    rng = np.random.default_rng(2)
    p0, u, q0, w = (rng.normal(size=(300, 3)) for _ in range(4))
    u[:20] = 2.0 * w[:20]                                           # parallel
    w[20:30] = 0.0                                                  # a point
    u[30:40] = w[30:40] = 0.0                                       # two points
    d = ncf._segment_distance(p0, u, q0, w)
    s = np.linspace(0, 1, 201)
    a = p0[:, None] + s[None, :, None] * u[:, None]                 # (n, 201, 3)
    b = q0[:, None] + s[None, :, None] * w[:, None]
    grid = np.sqrt(np.sum((a[:, :, None] - b[:, None]) ** 2, -1)).reshape(len(p0), -1).min(-1)
    slack = 0.5 / 200 * (np.linalg.norm(u, axis=-1) + np.linalg.norm(w, axis=-1))
    assert np.all(d <= grid + 1e-12)
    assert np.all(d >= grid - slack - 1e-12)
    exact = ncf._segment_distance(np.array([[0.0, 0, 0], [0, -1, 0], [0, 0, 0], [0, 0, 0], [3.0, 0, 0]]),
                                  np.array([[1.0, 0, 0], [0, 2, 0], [1, 0, 0], [1, 0, 0], [0, 0, 0]]),
                                  np.array([[0.5, 1, 0], [-1, 0, 0], [0.5, -1, 2], [1, 0, 0], [0, 0, 0]]),
                                  np.array([[1.0, 0, 0], [2, 0, 0], [0, 2, 0], [0, 0, 1], [1, 0, 0]]))
    np.testing.assert_allclose(exact, [1.0, 0.0, 2.0, 0.0, 2.0], atol=1e-15)


@pytest.mark.parametrize("make", SURFACES + [_crossing])
@pytest.mark.parametrize("moving", list(MOTIONS))
def test_frame_cells_hold_on_every_frame(make, moving):
    """The frames' common cell bounds hold on each frame: every strip point S(t, v) of a cell
    (sampled densely, ``surface_point`` of its frame) lies within ρ of the common mid segment
    at the same t; where the residual bound is below a cell's reach, F(v) = min_t |S − q|²
    (from a dense sampling of t) has no negative second difference on the cell. Cells that no
    moving CV reaches keep the bounds of the constant surface exactly. (Degenerate frames
    among the others leave no cell convex: nothing to check then but ρ.)"""
    anim, ku, kv, du, dv = MOTIONS[moving](make)
    cvs = make()[0]
    search, knots, degree, linear = _frames_search(anim, np.arange(len(anim)), np.zeros((len(anim), 3)), make)
    rows = anim if linear == 0 else np.swapaxes(anim, -3, -2)
    fc = ncf._FrameCells(rows, np.zeros((len(anim), 3)), knots, search.kv, degree)
    cells = fc.cells
    breaks = cells.breaks
    ts = np.linspace(0, 1, 21)
    (tlo, thi) = nb.knot_domain(ku, du) if linear == 0 else nb.knot_domain(kv, dv)
    rng = np.random.default_rng(6)
    checked = 0
    for c in range(len(breaks) - 1):
        vs = np.linspace(breaks[c], breaks[c + 1], 41)
        tt, vv = (x.ravel() for x in np.meshgrid(ts, vs, indexing="ij"))
        u, v = (tlo + tt * (thi - tlo), vv) if linear == 0 else (vv, tlo + tt * (thi - tlo))
        mid = (1 - tt)[:, None] * cells.a_mid[c] + tt[:, None] * cells.b_mid[c]
        for f in range(len(anim)):
            pts = nb.surface_point(anim[f], ku, kv, du, dv, u, v)
            assert np.all(np.linalg.norm(pts - mid, axis=-1) <= cells.rho[c] * (1 + 1e-9) + 1e-12)
            # queries near the cell: F convex where the certificate's residual bound says so
            if f % 3:                                                        # (a third of the frames: time)
                continue
            q = pts[rng.integers(0, len(pts), 6)] + rng.normal(scale=0.1, size=(6, 3))
            low = ncf._segment_distance(q, np.zeros((6, 3)), cells.a_mid[c], cells.b_mid[c] - cells.a_mid[c])
            claim = low + fc.pad + cells.rho[c] < cells.reach[c]
            if not claim.any():
                continue
            grid = pts.reshape(len(ts), len(vs), 3)
            fine = np.linspace(0, 1, 201)
            a, b = grid[0], grid[-1]                                     # the rows A(v), B(v) on the cell
            lines = a[None] + fine[:, None, None] * (b - a)[None]          # (201, 41, 3)
            fv = np.min(np.sum((lines[None] - q[claim][:, None, None]) ** 2, -1), axis=1)   # (k, 41)
            second = fv[:, 2:] - 2 * fv[:, 1:-1] + fv[:, :-2]
            # (the sampled min over t errs by up to |D|²·(step/2)²·... from above: a small allowance)
            tol = 4.0 * np.max(np.sum((b - a) ** 2, -1)) * (0.5 / 200) ** 2 + 1e-12
            assert np.all(second >= -tol)
            checked += 1
    assert checked > 0 or moving == "degenerate"
    if moving == "end":
        rows0 = cvs if linear == 0 else np.swapaxes(cvs, 0, 1)
        still = ncf._FrameCells(rows0[None], np.zeros((1, 3)), knots, search.kv, degree).cells
        kn = search.kv
        reaches = np.abs(ns._bezier_rows(kn, 8 if degree > 1 else 1))[:, -1].reshape(len(breaks) - 1, -1).max(1) == 0
        assert reaches.any()
        for name in ("rho", "alpha", "sigma", "m_vv", "m_dv", "beta", "reach"):
            np.testing.assert_array_equal(getattr(cells, name)[reaches], getattr(still, name)[reaches])


@pytest.mark.parametrize("make", SURFACES + [_crossing])
@pytest.mark.parametrize("moving", list(MOTIONS))
def test_certified_local_minima_are_global(make, moving):
    """Newton to a local minimum (``local``) from the nearest sample and from random (wrong)
    starts, on frames bent a little everywhere, strongly at the end, or degenerate: what the
    frames' certificate accepts is never farther than per-frame brute force, and it accepts
    many results where the frames stay close (it decides)."""
    anim, ku, kv, du, dv = MOTIONS[moving](make, seed=7) if moving != "end" else _end_moving(make, scale=0.6)
    rng = np.random.default_rng(11)
    q, frames, on = _queries(anim, ku, kv, du, dv, rng)
    search, knots, degree, linear = _frames_search(anim, frames, q, make)
    rows = anim[frames] if linear == 0 else np.swapaxes(anim[frames], -3, -2)
    fc = ncf._FrameCells(rows, q, knots, search.kv, degree)
    brute = np.empty(len(q))
    for f in range(len(anim)):
        brute[frames == f] = _brute_frame(anim[f], ku, kv, du, dv, q[frames == f])
    lo, hi = nb.knot_domain(knots, degree)
    total = 0
    for start in (search.sample_start(4), rng.uniform(lo, hi, len(q)), np.full(len(q), hi)):
        t, w, pos, f, conv, s_t, s_w = search.newton(start, local=True)
        assert np.all(np.isfinite(pos)) and np.all(np.isfinite(f))
        ok = conv & fc.certify(None, w, f)
        assert np.all(np.sqrt(f[ok]) <= brute[ok] + 1e-9)
        total += np.count_nonzero(ok)
    assert total > 0 or moving == "degenerate" or make is _u_shape
    if make is _ribbon and moving == "end":
        t, w, pos, f, conv, s_t, s_w = search.newton(search.sample_start(4), local=True)
        near = np.tile(np.arange(30) * 3 // 30, len(anim)) == 1
        assert (conv & fc.certify(None, w, f))[near].mean() > 0.5


@pytest.mark.parametrize("kind", ["near", "box"])
def test_large_batches_match_the_general_search(kind):
    """Batches of >= 512 queries (the certificate of every 32nd query decides whether the others
    get it at all): near a ribbon whose end moves (most settled here) and in a box around it
    (most left to the general search), the distances and points equal the general search's,
    and never exceed per-frame brute force."""
    anim, ku, kv, du, dv = _end_moving(_ribbon, frames=4, scale=0.3)
    rng = np.random.default_rng(12)
    n = 640
    frames = np.repeat(np.arange(4), n // 4)
    if kind == "near":
        q = nb.surface_point(anim[frames], ku, kv, du, dv, rng.uniform(0, 1, n), rng.uniform(0, 4, n))
        q += rng.normal(scale=0.05, size=q.shape)
    else:
        q = np.stack([rng.uniform(-1, 7, n), rng.uniform(-1.5, 1.5, n), rng.uniform(-1.5, 1.5, n)], -1)
    cv = anim[frames]
    u, v, pos, dist = nb.closest_point_on_surface(cv, ku, kv, du, dv, q)
    gu, gv, gpos, gf = _general(cv, q, ku, kv, du, dv)
    np.testing.assert_allclose(dist, np.sqrt(gf), atol=1e-9)
    unique = np.abs(dist - np.sqrt(gf)) < 1e-12
    np.testing.assert_allclose(pos[unique], gpos[unique], atol=1e-8)
    brute = np.concatenate([_brute_frame(anim[f], ku, kv, du, dv, q[frames == f]) for f in range(4)])
    assert np.all(dist <= brute + 1e-9)


@pytest.mark.parametrize("with_guess", [False, True])
def test_the_general_fallback_keeps_the_closer_result(with_guess):
    """``nurbs_closest._keep_closer_general`` on animated frames (one CV set per query): rows
    whose result is already closer than the general search's keep it untouched; the others get
    the general search's (from the guess when given, as ``SurfaceSearch`` alone gives it)."""
    from autorig.math import nurbs_closest as nc

    anim, ku, kv, du, dv = _animated(_ribbon)
    rng = np.random.default_rng(4)
    q = anim.reshape(len(anim), -1, 3).mean(1) + rng.normal(scale=0.5, size=(len(anim), 3))
    n = len(q)
    guess = (np.full(n, 0.5), np.full(n, 1.0)) if with_guess else None
    gu, gv, gpos, gf = _general(anim, q, ku, kv, du, dv, guess)
    u, v, pos, part = np.full(n, -1.0), np.full(n, -2.0), np.full((n, 3), 7.0), np.full((2, n, 3), 9.0)
    f = np.where(np.arange(n) % 2 == 0, 0.5 * gf, np.inf)                      # even rows: closer already
    rows = np.arange(n)
    nc._keep_closer_general((u, v, pos, f, part), rows, anim, q, ku, kv, du, dv, 4, 20, guess)
    even, odd = rows[::2], rows[1::2]
    assert np.all(u[even] == -1.0) and np.all(pos[even] == 7.0) and np.all(part[:, even] == 9.0)
    np.testing.assert_array_equal(f[even], 0.5 * gf[even])
    np.testing.assert_array_equal(u[odd], gu[odd])
    np.testing.assert_array_equal(v[odd], gv[odd])
    np.testing.assert_array_equal(pos[odd], gpos[odd])
    np.testing.assert_array_equal(f[odd], gf[odd])


@pytest.mark.parametrize("make", [_ribbon, _transposed, _u_shape, _crossing])
def test_frame_nets_are_each_frames_own_bezier_nets(make):
    """The moving cells' nets of :meth:`_FrameCells._frame_nets`, per query on its own frame,
    equal the Bézier rows of the cells applied to that frame's CVs, and hold its surface:
    each row's points at the cell's parameters lie within ρ (from ``_net_distance``'s own ρ
    and mid segment) of the mid segment at the same t."""
    anim, ku, kv, du, dv = _end_moving(make, frames=6, scale=0.5)
    rng = np.random.default_rng(3)
    frames = rng.integers(0, 6, 40)
    q = rng.normal(size=(40, 3))
    search, knots, degree, linear = _frames_search(anim, frames, q, make)
    fc = ncf._FrameCells(search.cv, q, knots, search.kv, degree)
    assert len(fc.moving) and len(fc.moving) < len(fc.cells.rho)
    cell = fc.moving[rng.integers(0, len(fc.moving), 40)]
    rows = np.arange(40)
    nets = fc._frame_nets(rows, cell)
    pieces = 8 if degree > 1 else 1
    bez = ns._bezier_rows(search.kv, pieces).reshape(len(fc.cells.rho), degree + 1, -1)
    for k in range(40):
        cv = search.cv[k]                                                            # (2, n, 3)
        np.testing.assert_allclose(nets[k, :, :3], bez[cell[k]] @ cv[0], atol=1e-12)
        np.testing.assert_allclose(nets[k, :, 3:], bez[cell[k]] @ cv[1], atol=1e-12)
    low, rho = fc._net_distance(q.T, nets)
    b = fc.cells.breaks
    ts = np.linspace(0, 1, 11)
    for k in range(40):
        vs = np.linspace(b[cell[k]], b[cell[k] + 1], 21)
        a = nb.curve_point(search.cv[k, 0], knots, degree, vs)
        bb = nb.curve_point(search.cv[k, 1], knots, degree, vs)
        mid = np.einsum("i,id->d", fc.mid_weights, nets[k])
        pts = a[None] + ts[:, None, None] * (bb - a)[None]                           # (11, 21, 3)
        seg = mid[:3] + ts[:, None, None] * (mid[3:] - mid[:3])
        assert np.all(np.linalg.norm(pts - seg, axis=-1) <= rho[k] * (1 + 1e-9) + 1e-12)
        # |q − mid segment| against dense sampling of the segment
        dense = mid[:3] + np.linspace(0, 1, 2001)[:, None] * (mid[3:] - mid[:3])
        assert abs(np.linalg.norm(dense - q[k], axis=-1).min() - low[k]) < 1e-3 * (1 + low[k])


@pytest.mark.parametrize("make", [_ribbon, _transposed, _crossing])
def test_exact_frame_bounds_certify_where_the_common_ones_cannot(make):
    """The end moving far on every frame (the common bounds of its cells widened past use):
    queries by the moving span (near it, and farther off where Newton from poor starts stops
    at local minima) are certified on their own frame's exact bounds, never farther than
    per-frame brute force, and most of those the common bounds leave open are certified
    (the exact stage decides)."""
    anim, ku, kv, du, dv = _end_moving(make, frames=6, scale=0.8)
    rng = np.random.default_rng(21)
    n = 240
    frames = np.repeat(np.arange(6), n // 6)
    (ulo, uhi), (vlo, vhi) = nb.knot_domain(ku, du), nb.knot_domain(kv, dv)
    u, v = rng.uniform(ulo, uhi, n), rng.uniform(vlo, vhi, n)
    linear = 0 if du == 1 and make()[0].shape[0] == 2 else 1
    if linear == 0:
        v = rng.uniform(vlo + 0.75 * (vhi - vlo), vhi, n)             # near the moving end
    else:
        u = rng.uniform(ulo + 0.75 * (uhi - ulo), uhi, n)
    noise = np.where(np.arange(n) % 2 == 0, 0.05, 0.6)[:, None]        # near it, and off it (local minima)
    q = nb.surface_point(anim[frames], ku, kv, du, dv, u, v) + noise * rng.normal(size=(n, 3))
    search, knots, degree, _ = _frames_search(anim, frames, q, make)
    fc = ncf._FrameCells(search.cv, q, knots, search.kv, degree)
    brute = np.concatenate([_brute_frame(anim[k], ku, kv, du, dv, q[frames == k]) for k in range(6)])
    lo, hi = nb.knot_domain(knots, degree)
    wrong = 0
    for start in (rng.uniform(lo, hi, n), np.full(n, lo), np.full(n, hi)):     # local minima too
        t, w, pos, f, conv, s_t, s_w = search.newton(start, local=True)
        ok = conv & fc.certify(None, w, f)
        assert np.all(np.sqrt(f[ok]) <= brute[ok] + 1e-9)
        wrong += np.count_nonzero(conv & (np.sqrt(f) > brute + 1e-6))
    assert wrong > 0                                                   # (some to refuse)
    t, w, pos, f, conv, s_t, s_w = search.newton(search.sample_start(4), local=True)
    ok = conv & fc.certify(None, w, f)
    assert np.all(np.sqrt(f[ok]) <= brute[ok] + 1e-9)
    moving, fc.moving = fc.moving, fc.moving[:0]                       # the common bounds alone
    common = conv & fc.certify(None, w, f)
    fc.moving = moving
    assert np.all(ok[common])
    left = conv & ~common & (noise[:, 0] < 0.1)                        # near the surface
    assert np.count_nonzero(left) > n / 8
    assert np.count_nonzero(ok & left) > 0.5 * np.count_nonzero(left)


@pytest.mark.parametrize("p", [1, 2, 3, 5])
def test_reach_bounds_match_the_cells(p):
    """:class:`_ReachBounds` (only the bounds the convex reach reads, in components, cells last)
    gives what :class:`nurbs_closest._Cells` gives on the same nets of width 1: random nets of
    several scales, nets with A = B (collapsed: D = 0 throughout) and nearly collapsed ones."""
    from autorig.math.nurbs_closest import _Cells

    rng = np.random.default_rng(40 + p)
    nets = rng.normal(size=(6, 300, p + 1, 6)) * np.array([0.01, 1.0, 1.0, 1.0, 0.02, 1.0])[:, None, None, None]
    nets[2, ..., 3:] = nets[2, ..., :3]                                         # collapsed
    nets[3, ..., 3:] = nets[3, ..., :3] + 1e-3 * rng.normal(size=(300, p + 1, 3))     # nearly
    ramp = np.linspace(0.0, 1.0, p + 1)[:, None] * rng.normal(size=(300, 1, 3))      # straight strips, wiggling
    nets[4] += np.concatenate([ramp, ramp + rng.normal(size=(300, 1, 3))], axis=-1)
    nets[5, :, :, 3:] = nets[5, :, :1, 3:] + 0.1 * rng.normal(size=(300, p + 1, 3))   # B nearly still
    nets = nets.reshape(-1, p + 1, 6)
    cells = _Cells(nets, np.arange(len(nets) + 1.0), p, np.empty(0))
    bounds = ncf._ReachBounds(np.ascontiguousarray(np.moveaxis(nets, 0, -1)), p)
    for field in ("alpha", "sigma", "beta", "m_vv", "m_dv"):
        np.testing.assert_allclose(getattr(bounds, field), getattr(cells, field), rtol=1e-9, atol=1e-12)
    np.testing.assert_array_equal(bounds.collapsed, cells.collapsed)
    assert np.count_nonzero(cells.collapsed) == 300 and np.count_nonzero(np.isfinite(cells.reach) & (cells.reach > 0)) > 100
    np.testing.assert_allclose(bounds.reach, cells.reach, rtol=1e-9)


@pytest.mark.parametrize("make", SURFACES)
def test_frames_evaluate_from_coefficients_matches_surface_derivatives(make):
    """The Horner path on kept span coefficients (``at`` = (spans, coefficients), as Newton's
    later steps use) gives the rows' curve derivatives too, as the basis-function path does."""
    search, v, a, d = _rows_with_derivatives(make, seed=5, m=150)
    for sub, at in ((None, slice(None)), (np.arange(1, 150, 4), slice(1, 150, 4))):
        span = search.span_of(v[at])
        ea, ed = search.evaluate(sub, v[at], 2, (span, search.coefficients(sub, span)))
        np.testing.assert_allclose(np.moveaxis(ea, 1, 2), a[:, at], atol=1e-10)
        np.testing.assert_allclose(np.moveaxis(ed, 1, 2), d[:, at], atol=1e-10)


@pytest.mark.parametrize("make", SURFACES)
def test_warm_newton_matches_the_cold_one(make):
    """``warm`` (the first evaluation from the basis functions, span coefficients only for the
    rows that step on) changes only roundoff: from guesses that are exact (most rows: the
    branch that steps only the others), close (a Taylor step) and far (several steps, across
    spans), the same flags and, within roundoff, the same points, parameters and partials;
    the settled points are surface points on their query."""
    anim, ku, kv, du, dv = _animated(make, seed=6)
    rng = np.random.default_rng(21)
    n = 300
    frames = rng.integers(0, len(anim), n)
    (ulo, uhi), (vlo, vhi) = nb.knot_domain(ku, du), nb.knot_domain(kv, dv)
    u, v = rng.uniform(ulo, uhi, n), rng.uniform(vlo, vhi, n)
    q = nb.surface_point(anim[frames], ku, kv, du, dv, u, v)
    search, knots, degree, linear = _frames_search(anim, frames, q, make)
    lo, hi = nb.knot_domain(knots, degree)
    guess = (v if linear == 0 else u).copy()
    guess[200:260] += rng.normal(scale=1e-7, size=60)
    guess[260:] = rng.uniform(lo, hi, 40)
    for rows in (None, np.arange(0, n, 2)):
        g = guess if rows is None else guess[rows]
        cold = search.newton(g, rows, local=True)
        warm = search.newton(g, rows, local=True, warm=True)
        np.testing.assert_array_equal(cold[4], warm[4])
        for x, y in zip(cold[:4] + cold[5:], warm[:4] + warm[5:]):
            np.testing.assert_allclose(x, y, rtol=0, atol=1e-9)
        t, w, pos, f, conv = warm[:5]
        assert conv.mean() > 0.8
        (tlo, thi) = (ulo, uhi) if linear == 0 else (vlo, vhi)
        lin = tlo + t * (thi - tlo)
        uu, vv = (lin, w) if linear == 0 else (w, lin)
        fr = frames if rows is None else frames[rows]
        on = f <= search.on_surface2
        assert on[:100 if rows is None else 50].all()
        point = nb.surface_point(anim[fr], ku, kv, du, dv, uu, vv)
        np.testing.assert_allclose(pos[on], point[on], atol=1e-12)
        np.testing.assert_allclose(pos[on], (q if rows is None else q[rows])[on], atol=1e-9)


def test_large_batches_far_off_the_surface_get_the_general_search():
    """A batch of >= 512 queries well off a moving ribbon: the certificate of every 32nd query
    fails, so every query gets the general search's answer (exactly), never farther than per-frame
    brute force."""
    anim, ku, kv, du, dv = _end_moving(_ribbon, frames=4, scale=0.3)
    rng = np.random.default_rng(13)
    n = 640
    frames = np.repeat(np.arange(4), n // 4)
    q = nb.surface_point(anim[frames], ku, kv, du, dv, rng.uniform(0, 1, n), rng.uniform(0, 4, n))
    q += rng.choice([-1.0, 1.0], size=(n, 1)) * rng.uniform(2.5, 4.0, size=(n, 1)) * np.array([0.0, 1.0, 0.0])
    cv = anim[frames]
    u, v, pos, dist = nb.closest_point_on_surface(cv, ku, kv, du, dv, q)
    gu, gv, gpos, gf = _general(cv, q, ku, kv, du, dv)
    np.testing.assert_array_equal(dist, np.sqrt(gf))
    np.testing.assert_array_equal(pos, gpos)
    brute = np.concatenate([_brute_frame(anim[f], ku, kv, du, dv, q[frames == f]) for f in range(4)])
    assert np.all(dist <= brute + 1e-9)
