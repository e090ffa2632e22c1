"""The general closest-point search on a surface (autorig.math.nurbs_search.SurfaceSearch) where
surfaces degenerate: rows that meet (a lens corner, |S_u| = 0), creases (C0 span breaks of a
linear direction) and warm starts on animated surfaces. References are independent: dense
brute force (``_brute_frame``), closed-form distances to flat pieces, and zero for queries
made on the surface."""

from math import comb

import numpy as np
import pytest

from autorig.math import nurbs as nb
from autorig.math import nurbs_search as ns

from tests.math.surface_search_misses import ANIMATED_STILL_MISSED, COINCIDING_ROWS, MISSES
from tests.math.test_nurbs_ruled import _collapsed
from tests.math.test_nurbs_ruled_frames import _animated, _brute_frame, _queries


def _search(cv, q, ku, kv, du, dv):
    return ns.SurfaceSearch(cv, None, q, ku, kv, du, dv, False, False, 4, 20)


def _collapsed_frames():
    """The collapsed strip bent per frame (the lens corners opened slightly), on- near- and
    off-surface queries on every frame, and a random guess per query."""
    anim, ku, kv, du, dv = _animated(_collapsed)
    rng = np.random.default_rng(5)
    q, frames, on = _queries(anim, ku, kv, du, dv, rng)
    (ulo, uhi), (vlo, vhi) = nb.knot_domain(ku, du), nb.knot_domain(kv, dv)
    guess = rng.uniform(ulo, uhi, len(q)), rng.uniform(vlo, vhi, len(q))
    return anim, (ku, kv, du, dv), q, frames, on, guess


def test_warm_search_on_an_animated_surface_is_never_farther_than_the_full_search():
    """A random guess may converge to another local minimum in the cell of the global one
    (near the lens corner, where the surface folds tightly); on an animated surface the
    result's own cell must then be in doubt too, as on a constant one (it was not: 9.6e-4
    instead of 0 for an on-surface query)."""
    anim, (ku, kv, du, dv), q, frames, on, guess = _collapsed_frames()
    cv = anim[frames]
    full = np.sqrt(_search(cv, q, ku, kv, du, dv).full_search(np.arange(len(q)))[3])
    u, v, pos, dist2, partials, n_fallback = _search(cv, q, ku, kv, du, dv).warm_search(*guess)
    dist = np.sqrt(dist2)
    assert np.all(dist <= full + 1e-9)
    assert 0 < n_fallback < len(q)
    # the guess result kept is a surface point on the query's own frame
    np.testing.assert_allclose(pos, nb.surface_point(cv, ku, kv, du, dv, u, v), atol=1e-12)
    np.testing.assert_allclose(dist, np.linalg.norm(pos - q, axis=-1), atol=1e-12)
    sound = full < 1e-9
    assert sound[on].mean() > 0.95
    assert np.all(dist[on & sound] < 1e-9)


def test_full_search_finds_on_surface_queries_by_a_lens_corner():
    """Every frame of the bent collapsed strip as a constant surface: each on-surface query is
    found (distance 0) and no query is farther than brute force. By the corner where the rows
    nearly meet, S_u and S_v are nearly parallel and a valley runs from a minimum on the edge
    to the query: the search's Newton must follow it (Gauss-Newton where the Hessian is
    indefinite; the scaled steepest descent crawled, 0.045 instead of 0)."""
    anim, (ku, kv, du, dv), q, frames, on, _ = _collapsed_frames()
    for f in range(len(anim)):
        at = frames == f
        dist = np.sqrt(_search(anim[f], q[at], ku, kv, du, dv).full_search(np.arange(at.sum()))[3])
        assert np.all(dist[on[at]] < 1e-9), f
        assert np.all(dist <= _brute_frame(anim[f], ku, kv, du, dv, q[at]) + 1e-9), f


def _vee():
    """A flat strip of two linear spans folded into a V (a crease along v = 1): the rows run
    (y, z) = (−1, 1) → (0, 0) → (1, 1), at x = 0 and x = 1. Degree 1 × 1."""
    arm = np.array([[-1.0, 1.0], [0.0, 0.0], [1.0, 1.0]])
    cvs = np.stack([np.concatenate([np.full((3, 1), x), arm], axis=1) for x in (0.0, 1.0)])
    return cvs, nb.uniform_maya_knots(2, 1), nb.uniform_maya_knots(3, 1), 1, 1


def test_a_crease_is_no_ground_for_convexity():
    """Inside the V, f is convex on each arm but has a minimum on both (distance |y − z|/√2 to
    the arm z = y, |y + z|/√2 to z = −y). A guess on the far arm converges to its minimum; the
    near arm's cell touches the result's and f is convex on both cells, yet the near arm holds
    the closer point: convexity does not carry across a crease, so the cell stays in doubt."""
    cvs, ku, kv, du, dv = _vee()
    q = np.array([[0.5, 0.05, 0.8], [0.3, 0.2, 0.7]])
    expected = np.abs(q[:, 1] - q[:, 2]) / np.sqrt(2.0)                               # the arm z = y
    assert np.all(expected < np.abs(q[:, 1] + q[:, 2]) / np.sqrt(2.0))
    u, v, pos, dist2, _, _ = _search(cvs, q, ku, kv, du, dv).warm_search(np.full(2, 0.5), np.full(2, 0.3))
    np.testing.assert_allclose(np.sqrt(dist2), expected, atol=1e-12)
    assert np.all(v > 1.0)
    np.testing.assert_allclose(u, q[:, 0], atol=1e-12)


def test_a_cell_minimum_is_judged_by_the_cell_own_derivatives():
    """Newton kept inside the V's first arm (v in [0, 1]), started on the crease: there the
    surface is evaluated from the span above, whose derivative points out of the cell; the
    solve must use the arm's own and reach its minimum at v = 0.625 (the foot of the query on
    the line z = −y), distance 0.85/√2."""
    cvs, ku, kv, du, dv = _vee()
    q = np.array([[0.5, 0.05, 0.8]])
    search = _search(cvs, q, ku, kv, du, dv)
    cell = (np.zeros(1), np.ones(1), np.zeros(1), np.ones(1))
    u, v, pos, dist2, converged, _ = search.newton(np.arange(1), np.full(1, 0.5), np.full(1, 1.0), cell=cell)
    np.testing.assert_allclose(v, 0.625, atol=1e-9)
    np.testing.assert_allclose(np.sqrt(dist2), 0.85 / np.sqrt(2.0), atol=1e-12)
    assert converged.all()


def test_a_minimum_on_a_crease_is_not_ruled_out():
    """A W-folded strip (degree 1 × 1, creases at v = 1, 2, 3); the query lies below the first
    fold line, the closest points of both arms beside it beyond their ends: the closest point
    is on the crease v = 1, distance 1.3. A guess on the far side converges to a minimum on
    the fourth arm; the cells beside the crease have gradients of one sign each (pointing at
    the crease), which rules a cell out only where its side is no crease."""
    pts = np.array([[-2.0, 1.0], [-1.0, -0.2], [0.0, 1.0], [1.0, 0.0], [2.0, 1.0]])
    cvs = np.stack([np.concatenate([np.full((5, 1), x), pts], axis=1) for x in (0.0, 1.0)])
    ku, kv = nb.uniform_maya_knots(2, 1), nb.uniform_maya_knots(5, 1)
    q = np.array([[0.5, -1.0, -1.5]])
    u, v, pos, dist2, _, n_fallback = _search(cvs, q, ku, kv, 1, 1).warm_search(np.full(1, 0.5), np.full(1, 2.8))
    np.testing.assert_allclose(np.sqrt(dist2), 1.3, atol=1e-9)
    np.testing.assert_allclose(v, 1.0, atol=1e-9)
    assert n_fallback == 1


def test_on_surface_tolerance_is_the_scaled_roundoff_and_needs_no_guard():
    """(1e-11 · max|cv|)² from the largest CV coordinate of either sign (all frames), 0 for
    zero CVs; and the same float for every scale as the earlier forms with a 1e-300 guard inside
    or outside the product (the guard is below half an ulp wherever the square does not
    underflow to 0 anyway)."""
    cvs = np.zeros((3, 2, 4, 3))
    cvs[1, 0, 2, 1] = -7.5
    cvs[2, 1, 3, 0] = 2.0
    assert ns.on_surface_tolerance2(cvs) == (1e-11 * 7.5) ** 2
    assert ns.on_surface_tolerance2(np.zeros((2, 4, 3))) == 0.0
    rng = np.random.default_rng(0)
    scales = np.concatenate([[0.0, 5e-324, 1e-310, 1e-300, 2.2e-151, 2.3e-151, 1.0, 1e160],
                             10.0 ** rng.uniform(-323, 160, 20000), 10.0 ** rng.uniform(-153, -149, 20000)])
    for s in scales:
        cv = np.array([[[s, 0.0, -0.5 * s]]])
        ours = ns.on_surface_tolerance2(cv)
        assert ours == (1e-11 * float(np.abs(cv).max(initial=0.0) + 1e-300)) ** 2
        assert ours == (1e-11 * max(float(cv.max(initial=0.0)), -float(cv.min(initial=0.0))) + 1e-300) ** 2
        assert ours == ns.on_surface_tolerance2(-cv)


@pytest.mark.parametrize("kind, cvs, ku, kv, du, dv, q", MISSES, ids=[m[0] for m in MISSES])
def test_full_search_solves_inside_pieces_of_cells_in_doubt(kind, cvs, ku, kv, du, dv, q):
    """Degenerate surfaces (a pole cap, a fold, lenses whose rows meet, a bilinear patch with a
    collapsed corner, a folded bicubic) where a cell holds several basins of ½|S − q|²: one
    Newton start per cell (its nearest sample, or its centre) landed in the wrong one (e.g. the
    pole cap: 9e-3 for an on-surface query, a lens 0.127 instead of 0.079), or Newton stopped
    on a crease with the other parameter unconverged. No farther than dense brute force."""
    dist = np.sqrt(_search(cvs, q[None], ku, kv, du, dv).full_search(np.arange(1))[3])
    ref = _brute_frame(cvs, ku, kv, du, dv, q[None])
    assert dist[0] <= ref[0] + 1e-9 * (1.0 + ref[0])


# Misses the animated search still has (see surface_search_misses.py): it has no minimum tests
# (per-pair cell forms), so its in-cell solves and pieces go to the cells whose bounds come
# nearest, which here hold no minimum (a lens 0.127 instead of 0.079).
_STILL_MISSED = pytest.mark.xfail(strict=True, reason="no minimum tests on animated surfaces")


@pytest.mark.parametrize("k", [pytest.param(k, marks=_STILL_MISSED) if k in ANIMATED_STILL_MISSED else k
                               for k in range(len(MISSES))], ids=[f"{k}-{m[0]}" for k, m in enumerate(MISSES)])
def test_animated_full_search_solves_inside_pieces_too(k):
    """The surfaces of ``MISSES`` as frame 0 of an animated surface (frame 1 another surface,
    its own query): the animated search's in-cell pass solves inside the nearest pieces of
    the cells still in doubt too (it did not: e.g. the bicubic 2.885 instead of 2.869, the
    folded strip 1.8e-3 for an on-surface query). No farther than dense brute force."""
    kind, cvs, ku, kv, du, dv, q = MISSES[k]
    anim = np.stack([cvs, 0.5 * cvs[::-1, ::-1] + 3.0])
    dist = np.sqrt(_search(anim, np.stack([q, q]), ku, kv, du, dv).full_search(np.arange(2))[3])
    ref = _brute_frame(cvs, ku, kv, du, dv, q[None])
    assert dist[0] <= ref[0] + 1e-9 * (1.0 + ref[0])


def test_newton_steps_along_the_one_tangent_where_the_other_vanishes():
    """A strip whose rows coincide is a curve (S_u = 0): the Hessian is singular, and the
    scaled descent step along v ignores the curvature term S_vv·r, so from far queries Newton
    crawled and stopped short (3.1546231 instead of 3.1546188). A Newton step along v alone
    reaches the foot: as close as dense samples of the curve (400,001 along v), and converged."""
    row, q = COINCIDING_ROWS
    ku, kv = np.array([0.0, 1.0]), np.array([0.0, 0.0, 0.0, 1.0, 2.0, 3.0, 4.0, 4.0, 4.0])
    samples = nb.curve_point(row, kv, 3, np.linspace(0.0, 4.0, 400001))
    ref = np.linalg.norm(samples[None] - q[:, None], axis=-1).min(axis=1)
    search = _search(np.stack([row, row]), q, ku, kv, 1, 3)
    u, v, pos, dist2, partials = search.full_search(np.arange(len(q)))
    assert np.all(np.sqrt(dist2) <= ref + 1e-9 * (1.0 + ref))
    assert np.all(search.newton(np.arange(len(q)), u, v)[4])


def test_piece_nets_trace_their_cells():
    """Piece (j_u, j_v) of a cell's split × split pieces (its Bézier net, points first) at
    (s, t) is the cell's tensor-product Bézier patch at ((j_u + s)/split, (j_v + t)/split), by
    the Bernstein sums (degrees 1 × 3 and 3 × 2, two cells at once)."""
    def patch(net, s, t):            # net (p+1, q+1, d)
        p, q_ = net.shape[0] - 1, net.shape[1] - 1
        bu = np.array([comb(p, i) * s ** i * (1 - s) ** (p - i) for i in range(p + 1)])
        bv = np.array([comb(q_, j) * t ** j * (1 - t) ** (q_ - j) for j in range(q_ + 1)])
        return np.einsum("i,j,ijd->d", bu, bv, net)

    rng = np.random.default_rng(4)
    for du, dv in ((1, 3), (3, 2)):
        search = _search(rng.normal(size=(du + 1, dv + 1, 3)), np.zeros((1, 3)), nb.uniform_maya_knots(du + 1, du),
                         nb.uniform_maya_knots(dv + 1, dv), du, dv)
        nets = rng.normal(size=(2, (du + 1) * (dv + 1), 3))
        pieces = search._piece_nets_of(nets, 4)                              # (Q, 2, 16, 3)
        for c in range(2):
            cell = nets[c].reshape(du + 1, dv + 1, 3)
            for k in range(16):
                ju, jv = divmod(k, 4)
                piece = pieces[:, c, k].reshape(du + 1, dv + 1, 3)
                for s, t in ((0.0, 0.0), (0.3, 0.8), (1.0, 0.5)):
                    np.testing.assert_allclose(patch(piece, s, t), patch(cell, (ju + s) / 4, (jv + t) / 4),
                                               atol=1e-12)


def test_bezier_pieces_trace_the_same_curve():
    """Piece k of ``split`` (its Bézier points T[k] @ B) at t is the whole curve at (k + t)/split,
    by the Bernstein sum (degrees 1 to 4)."""
    def bezier(points, t):
        p = len(points) - 1
        return sum(comb(p, i) * t ** i * (1 - t) ** (p - i) * points[i] for i in range(p + 1))

    rng = np.random.default_rng(3)
    t = np.linspace(0.0, 1.0, 7)[:, None]
    for p in range(1, 5):
        points = rng.normal(size=(p + 1, 3))
        for split in (2, 4):
            pieces = ns._bezier_pieces(p, split)
            for k in range(split):
                np.testing.assert_allclose(bezier(pieces[k] @ points, t), bezier(points, (k + t) / split),
                                           atol=1e-13)


def test_a_result_moved_by_the_restarts_gets_pieces_around_its_new_place():
    """A folded random bicubic (5 × 5 CVs) and a far query: Newton from the nearest sample
    stops unconverged at 9.0937; a solve inside a doubtful cell moves the result to 9.0878,
    and only pieces around that new result lead to the closest point (9.083984, as dense
    brute force). With the pieces chosen around the first result alone the search stopped
    at 9.0878 (the earlier restart rounds at 9.0846)."""
    cvs = np.array([
        0.8717726331818285, -2.7475278238007377, -0.9286424300920985, 3.9680636116435153, 1.792915990644973,
        -1.1883722112971693, 1.5605478696489676, 1.899031202574064, -2.5558856919036543, -2.0152508854701976,
        4.097330725002271, -1.693388112115553, -0.9054235813857799, 2.328499575083084, -2.9005432299834193,
        1.5375441428993741, 5.397966160907151, -2.177798948254983, -0.34469735665798873, 1.1045081508388395,
        -1.8991959219126215, 2.5990821824292967, -2.246391266391708, -2.3848465248466066, 1.557047870525246,
        2.3142185066790315, 0.7185980859280142, 1.3793086006260582, 4.07415324253658, 0.1526067424934796,
        2.082818750658229, -0.7320308869524608, 3.833607484701994, 4.982309990714548, -0.02445357216588251,
        1.21099397787433, 3.9857388982687683, 0.859693303046942, 0.06201755198428981, 2.7586612286062953,
        3.6526026011824375, 0.049126639493441066, 2.8666662702137966, 2.826178242667078, -2.2468226898013888,
        3.75195288814319, 0.25106427848540463, 0.09977509192747705, 2.0917100523708916, 0.7258261851200033,
        1.3981032191185057, 1.7416414585289597, 4.25883319744857, -0.007516895290718651, 3.278467488453491,
        3.697242715102193, -0.5688277237872124, 3.534966040997451, 3.179206324643971, 1.9041594599257599,
        4.705763927300664, 2.55269172629722, -3.440161945854129, 3.336156853709531, 2.208870308031635,
        0.2840028649619263, 2.888982970026417, 3.9983117824048753, 1.52804457525331, 5.592648438251845,
        0.4916711172512249, 1.9006076655413753, 5.022734145085466, 5.229593827699805, -1.1697291968776764,
    ]).reshape(5, 5, 3)
    knots = np.array([0.0, 0.0, 0.0, 1.0, 2.0, 2.0, 2.0])
    q = np.array([-4.191801559140305, 8.470085807108376, 4.67403059221749])
    dist = np.sqrt(_search(cvs, q[None], knots, knots, 3, 3).full_search(np.arange(1))[3])
    ref = _brute_frame(cvs, knots, knots, 3, 3, q[None])
    assert dist[0] <= ref[0] + 1e-9 * (1.0 + ref[0])
