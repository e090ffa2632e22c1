"""Closest point on a constant polynomial surface of degree >= 2 both ways
(autorig.math.nurbs_closest_patch): the evaluation, the certificate and the search against
independent references (``surface_derivatives``, dense brute force with a KD-tree, the
general search of ``SurfaceSearch``)."""

import numpy as np
import pytest
from scipy.spatial import cKDTree

from autorig.math import nurbs as nb
from autorig.math import nurbs_search as ns
from autorig.math import nurbs_closest_patch as ncp


def _height_field(seed=0):
    """The benchmark's kind of surface: a bicubic 5 × 5 height field with random heights."""
    rng = np.random.default_rng(seed)
    gx, gy = np.meshgrid(np.linspace(0, 4, 5), np.linspace(0, 4, 5), indexing="ij")
    cvs = np.stack([gx, gy, rng.normal(size=(5, 5)) * 0.3], -1)
    return cvs, nb.uniform_maya_knots(5, 3), nb.uniform_maya_knots(5, 3), 3, 3


def _folded():
    """A strongly curved bicubic sheet: a half cylinder (radius 1) swept along a wavy axis,
    non-uniform knots in v; queries inside it are near its centres of curvature."""
    ang = np.linspace(-0.3, np.pi + 0.3, 7)
    z = np.linspace(0, 3, 6)
    cvs = np.stack([np.cos(ang)[:, None] + 0.2 * np.sin(z)[None, :],
                    np.sin(ang)[:, None] + 0 * z[None, :],
                    np.broadcast_to(z, (7, 6))], -1)
    kv = np.array([0, 0, 0, 0.5, 2.0, 3, 3, 3.0])
    return cvs, nb.uniform_maya_knots(7, 3), kv, 3, 3


def _quadratic_bowl():
    """Degree 2 × 3, a deep bowl (its focus inside: queries there see much of it nearly equidistant)."""
    u, v = np.meshgrid(np.linspace(-1, 1, 4), np.linspace(-1, 1, 5), indexing="ij")
    cvs = np.stack([u * 1.5, v * 1.5, 1.2 * (u * u + v * v)], -1)
    return cvs, nb.uniform_maya_knots(4, 2), nb.uniform_maya_knots(5, 3), 2, 3


def _collapsed_edge():
    """A bicubic surface whose v = min edge collapses to one point (S_u = 0 there: a cone tip)."""
    ang = np.linspace(0, 1.5 * np.pi, 6)
    rad = np.array([0.0, 0.4, 0.9, 1.3, 1.6])
    cvs = np.stack([rad[None, :] * np.cos(ang)[:, None], rad[None, :] * np.sin(ang)[:, None],
                    np.broadcast_to(0.5 * rad, (6, 5))], -1)
    return cvs, nb.uniform_maya_knots(6, 3), nb.uniform_maya_knots(5, 3), 3, 3


SURFACES = [_height_field, _folded, _quadratic_bowl, _collapsed_edge]


def _dense(cvs, ku, kv, du, dv, n=301):
    (ulo, uhi), (vlo, vhi) = nb.knot_domain(ku, du), nb.knot_domain(kv, dv)
    gu, gv = np.meshgrid(np.linspace(ulo, uhi, n), np.linspace(vlo, vhi, n), indexing="ij")
    return nb.surface_point(cvs, ku, kv, du, dv, gu.ravel(), gv.ravel())


def _queries(cvs, ku, kv, du, dv, rng, n=400):
    """Near, far, on the surface, over edges and corners, inside the hull."""
    pts = cvs.reshape(-1, 3)
    lo, hi = pts.min(0), pts.max(0)
    size = float(np.max(hi - lo))
    (ulo, uhi), (vlo, vhi) = nb.knot_domain(ku, du), nb.knot_domain(kv, dv)
    u, v = rng.uniform(ulo, uhi, n // 4), rng.uniform(vlo, vhi, n // 4)
    on = nb.surface_point(cvs, ku, kv, du, dv, u, v)
    normal = nb.surface_normal(cvs, ku, kv, du, dv, u, v)
    near = on + normal * rng.uniform(-0.3, 0.3, (n // 4, 1)) * size
    box = rng.uniform(lo - 0.3 * size, hi + 0.3 * size, (n // 4, 3))
    far = rng.normal(size=(n // 8, 3)) * 3 * size
    corners = nb.surface_point(cvs, ku, kv, du, dv, np.array([ulo, uhi, ulo, uhi]), np.array([vlo, vlo, vhi, vhi]))
    edges = np.repeat(corners, n // 32, axis=0) + rng.normal(size=(4 * (n // 32), 3)) * 0.2 * size
    return np.concatenate([on, near, box, far, edges])


def test_patch_solvable_is_chosen_from_the_data():
    assert ncp.patch_solvable((5, 5, 3), 3, 3, None, False, False)
    assert ncp.patch_solvable((4, 5, 3), 2, 2, None, False, False)
    assert not ncp.patch_solvable((5, 5, 3), 3, 1, None, False, False)          # linear one way
    assert not ncp.patch_solvable((5, 5, 3), 3, 3, np.ones((5, 5)), False, False)   # rational
    assert not ncp.patch_solvable((5, 5, 3), 3, 3, None, True, False)           # periodic
    assert not ncp.patch_solvable((7, 5, 5, 3), 3, 3, None, False, False)       # animated


@pytest.mark.parametrize("make", SURFACES)
def test_evaluation_matches_surface_derivatives(make):
    cvs, ku, kv, du, dv = make()
    rng = np.random.default_rng(3)
    (ulo, uhi), (vlo, vhi) = nb.knot_domain(ku, du), nb.knot_domain(kv, dv)
    u = np.concatenate([rng.uniform(ulo, uhi, 300), [ulo, uhi, ulo, uhi]])
    v = np.concatenate([rng.uniform(vlo, vhi, 300), [vlo, vlo, vhi, vhi]])
    order = np.argsort(u)                                  # unsorted and sorted (grouped) both work
    search = ncp.PatchClosest(cvs, ku, kv, du, dv)
    by_patch, ends = search._group(u, v)                    # and Newton's evaluation of rows grouped by patch
    grouped = np.empty((18, len(u)))
    grouped[:, by_patch] = search._evaluate_grouped(u[by_patch], v[by_patch], ends)
    for uu, vv, e in ((u, v, None), (u[order], v[order], None), (u, v, grouped)):
        e = search.evaluate(uu, vv) if e is None else e
        sd = nb.surface_derivatives(cvs, ku, kv, du, dv, uu, vv, 2)
        for rows, (k, l_) in ((ncp._S, (0, 0)), (ncp._SU, (1, 0)), (ncp._SV, (0, 1)), (ncp._SUU, (2, 0)),
                              (ncp._SUV, (1, 1)), (ncp._SVV, (0, 2))):
            np.testing.assert_allclose(e[rows].T, sd[k, l_], atol=1e-11)


@pytest.mark.parametrize("make", SURFACES)
def test_closest_point_vs_dense_brute_force_and_the_general_search(make):
    """Never farther than a dense brute force; the same distance as the general search
    (to roundoff) and its parameters where the minimum is clear; consistent positions and
    partials; no NaN."""
    cvs, ku, kv, du, dv = make()
    rng = np.random.default_rng(7)
    q = _queries(cvs, ku, kv, du, dv, rng)
    u, v, pos, dist, s_u, s_v = nb.closest_point_on_surface(cvs, ku, kv, du, dv, q, partials=True)
    assert np.all(np.isfinite(u)) and np.all(np.isfinite(pos)) and np.all(np.isfinite(s_u))
    brute, _ = cKDTree(_dense(cvs, ku, kv, du, dv)).query(q)
    assert np.all(dist <= brute + 1e-12)
    np.testing.assert_allclose(pos, nb.surface_point(cvs, ku, kv, du, dv, u, v), atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(pos - q, axis=-1), dist, atol=1e-12)
    sd = nb.surface_derivatives(cvs, ku, kv, du, dv, u, v, 1)
    np.testing.assert_allclose(s_u, sd[1, 0], atol=1e-6)
    np.testing.assert_allclose(s_v, sd[0, 1], atol=1e-6)
    general = ns.SurfaceSearch(cvs, None, q, ku, kv, du, dv, False, False, 4, 20)
    gu, gv, _, gd2, _ = general.full_search(np.arange(len(q)))
    gd = np.sqrt(gd2)
    np.testing.assert_allclose(dist, gd, atol=1e-9)
    # where no second candidate comes close (the brute force's second-best basin is not in
    # question for these), the parameters agree: compare where the general result is clear
    clear = np.abs(dist - gd) < 1e-12
    assert np.mean(np.hypot(u - gu, v - gv)[clear] < 1e-7) > 0.97


@pytest.mark.parametrize("make", SURFACES)
def test_certified_results_are_global(make):
    """Every result the patch search certifies is the dense brute force's minimum (not
    farther than any sample) and a stationary point (the gradient vanishes or points out of
    the domain)."""
    cvs, ku, kv, du, dv = make()
    rng = np.random.default_rng(11)
    q = _queries(cvs, ku, kv, du, dv, rng)
    search = ncp.PatchClosest(cvs, ku, kv, du, dv)
    u, v, e, f, ok = search.search(q)
    brute, _ = cKDTree(_dense(cvs, ku, kv, du, dv)).query(q)
    assert np.all(np.sqrt(f[ok]) <= brute[ok] + 1e-12)
    sd = nb.surface_derivatives(cvs, ku, kv, du, dv, u, v, 1)
    r = sd[0, 0] - q
    g_u, g_v = np.einsum("nd,nd->n", sd[1, 0], r), np.einsum("nd,nd->n", sd[0, 1], r)
    (ulo, uhi), (vlo, vhi) = nb.knot_domain(ku, du), nb.knot_domain(kv, dv)
    scale = 1e-6 * (1.0 + np.sqrt(f)) * (1.0 + np.linalg.norm(sd[1, 0], axis=-1) + np.linalg.norm(sd[0, 1], axis=-1))
    free_u = ((u > ulo) & (u < uhi)) & ok
    free_v = ((v > vlo) & (v < vhi)) & ok
    assert np.all(np.abs(g_u[free_u]) <= scale[free_u])
    assert np.all(np.abs(g_v[free_v]) <= scale[free_v])
    assert np.all(g_u[ok & (u <= ulo)] >= -scale[ok & (u <= ulo)])          # held on a bound: descent points out
    assert np.all(g_u[ok & (u >= uhi)] <= scale[ok & (u >= uhi)])


@pytest.mark.parametrize("make", SURFACES)
def test_convexity_test_holds_on_dense_samples(make):
    """Where the corner test says the Hessian of |S − q|² is positive definite on a cell, it
    is so at dense samples of the cell (from ``surface_derivatives``; inside it, since the
    second partials of a quadratic jump at its knots)."""
    cvs, ku, kv, du, dv = make()
    rng = np.random.default_rng(5)
    search = ncp.PatchClosest(cvs, ku, kv, du, dv)
    pts = cvs.reshape(-1, 3)
    q = rng.uniform(pts.min(0) - 0.5, pts.max(0) + 0.5, (60, 3))
    n_cells = len(search.cert_iu)
    cells = np.repeat(np.arange(n_cells), len(q))
    qq = np.tile(q, (n_cells, 1))
    positive = search._convex(qq, cells)
    assert positive.any()
    bu, bv = search.cert_bu, search.cert_bv
    t = np.linspace(1e-9, 1.0 - 1e-9, 9)
    for c in np.unique(cells[positive]):
        iu, iv = search.cert_iu[c], search.cert_iv[c]
        gu, gv = np.meshgrid(bu[iu] + t * (bu[iu + 1] - bu[iu]), bv[iv] + t * (bv[iv + 1] - bv[iv]), indexing="ij")
        sd = nb.surface_derivatives(cvs, ku, kv, du, dv, gu.ravel(), gv.ravel(), 2)
        for qk in q[positive[cells == c]]:
            r = sd[0, 0] - qk
            h_uu = np.einsum("nd,nd->n", sd[1, 0], sd[1, 0]) + np.einsum("nd,nd->n", sd[2, 0], r)
            h_vv = np.einsum("nd,nd->n", sd[0, 1], sd[0, 1]) + np.einsum("nd,nd->n", sd[0, 2], r)
            h_uv = np.einsum("nd,nd->n", sd[1, 0], sd[0, 1]) + np.einsum("nd,nd->n", sd[1, 1], r)
            assert np.all(h_uu > 0) and np.all(h_uu * h_vv - h_uv * h_uv > 0)


@pytest.mark.parametrize("make", [_height_field, _folded])
def test_a_guess_gives_the_global_result(make):
    """Warm starts (good ones, and bad ones in other basins) give the global search's distance."""
    cvs, ku, kv, du, dv = make()
    rng = np.random.default_rng(13)
    q = _queries(cvs, ku, kv, du, dv, rng, 200)
    u, v, _, dist = nb.closest_point_on_surface(cvs, ku, kv, du, dv, q)
    (ulo, uhi), (vlo, vhi) = nb.knot_domain(ku, du), nb.knot_domain(kv, dv)
    bad = (rng.uniform(ulo, uhi, len(q)), rng.uniform(vlo, vhi, len(q)))
    for guess in ((u + 1e-3, v - 1e-3), bad):
        gu, gv, _, gd = nb.closest_point_on_surface(cvs, ku, kv, du, dv, q, guess=guess)
        np.testing.assert_allclose(gd, dist, atol=1e-9)


def test_a_degenerate_surface_gives_no_nan():
    """All CVs on one point (no tangent anywhere) and a flat sheet: finite results, the
    right distances."""
    point = np.ones((4, 4, 3))
    k = nb.uniform_maya_knots(4, 3)
    q = np.random.default_rng(2).normal(size=(50, 3))
    u, v, pos, dist = nb.closest_point_on_surface(point, k, k, 3, 3, q)
    assert np.all(np.isfinite(u)) and np.all(np.isfinite(v))
    np.testing.assert_allclose(dist, np.linalg.norm(q - 1.0, axis=-1), atol=1e-9)
    gx, gy = np.meshgrid(np.linspace(0, 3, 4), np.linspace(0, 3, 4), indexing="ij")
    flat = np.stack([gx, gy, np.zeros_like(gx)], -1)
    q = np.c_[np.random.default_rng(4).uniform(0.5, 2.5, (50, 2)), np.random.default_rng(5).normal(size=50)]
    u, v, pos, dist = nb.closest_point_on_surface(flat, k, k, 3, 3, q)
    np.testing.assert_allclose(dist, np.abs(q[:, 2]), atol=1e-9)
    np.testing.assert_allclose(pos[:, :2], q[:, :2], atol=1e-9)


def test_coherent_rider_on_a_bicubic_surface_equals_the_global_search():
    """``NurbsSurfaceData.closest_point_coherent`` on a bicubic surface (a smooth rider above
    it, the benchmark's motion): the global search's results, partials included."""
    from autorig.graph.data import NurbsSurfaceData

    cvs, ku, kv, du, dv = _height_field(1)
    surf = NurbsSurfaceData.uniform(cvs, du, dv)
    t = np.arange(400) / 30.0
    q = np.c_[2 + 1.8 * np.sin(0.7 * t), 2 + 1.8 * np.sin(1.1 * t + 1.0), 1 + 0.2 * np.sin(0.3 * t)]
    got = surf.closest_point_coherent(q, partials=True)
    u, v, pos, dist = nb.closest_point_on_surface(cvs, ku, kv, du, dv, q)
    brute, _ = cKDTree(_dense(cvs, ku, kv, du, dv)).query(q)
    assert np.all(got[3] <= brute + 1e-12)
    np.testing.assert_allclose(got[3], dist, atol=1e-12)
    np.testing.assert_allclose(got[0], u, atol=1e-9)
    np.testing.assert_allclose(got[1], v, atol=1e-9)
    sd = nb.surface_derivatives(cvs, ku, kv, du, dv, got[0], got[1], 1)
    np.testing.assert_allclose(got[4], sd[1, 0], atol=1e-6)
    np.testing.assert_allclose(got[5], sd[0, 1], atol=1e-6)


@pytest.mark.parametrize("make", SURFACES)
def test_no_minimum_cells_have_a_one_signed_gradient(make):
    """Where the box test says a certificate cell holds no minimum of |S − q|² for any query in
    a box, a component of the gradient keeps one sign at dense samples of the cell for queries
    at the box's corners and inside it (from ``surface_derivatives``), and f falls toward a
    side that is not a domain edge."""
    cvs, ku, kv, du, dv = make()
    rng = np.random.default_rng(8)
    search = ncp.PatchClosest(cvs, ku, kv, du, dv)
    pts = cvs.reshape(-1, 3)
    centre = rng.uniform(pts.min(0) - 0.5, pts.max(0) + 0.5, (40, 3))
    half = rng.uniform(0.0, 0.3, (40, 3))
    lo, hi = centre - half, centre + half
    n_cells = len(search.cert_iu)
    none = search._no_minimum(np.ones((len(lo), n_cells), dtype=bool), lo, hi)
    assert none.any() and not none.all()
    (ulo, uhi), (vlo, vhi) = nb.knot_domain(ku, du), nb.knot_domain(kv, dv)
    bu, bv = search.cert_bu, search.cert_bv
    t = np.linspace(1e-9, 1.0 - 1e-9, 9)
    corners = np.array(np.meshgrid([0, 1], [0, 1], [0, 1], indexing="ij")).reshape(3, -1).T
    for b, c in zip(*np.nonzero(none)):
        iu, iv = search.cert_iu[c], search.cert_iv[c]
        gu, gv = np.meshgrid(bu[iu] + t * (bu[iu + 1] - bu[iu]), bv[iv] + t * (bv[iv + 1] - bv[iv]), indexing="ij")
        sd = nb.surface_derivatives(cvs, ku, kv, du, dv, gu.ravel(), gv.ravel(), 1)
        qs = np.concatenate([lo[b] + corners * (hi[b] - lo[b]), rng.uniform(lo[b], hi[b], (6, 3))])
        r = sd[0, 0][None] - qs[:, None]                                         # (queries, samples, 3)
        g_u, g_v = np.einsum("nd,qnd->qn", sd[1, 0], r), np.einsum("nd,qnd->qn", sd[0, 1], r)
        falls = [np.all(g_u > 0) and bu[iu] > ulo, np.all(g_u < 0) and bu[iu + 1] < uhi,
                 np.all(g_v > 0) and bv[iv] > vlo, np.all(g_v < 0) and bv[iv + 1] < vhi]
        assert any(falls), (b, c)


def _creased(profile, knots_u):
    """A bicubic sheet extruded along y from an (x, z) ``profile`` of Bézier segments that
    share their end CVs (``knots_u``: every interior knot triple, so the sheet is only C⁰
    there)."""
    prof = np.array(profile, dtype=float)
    cvs = np.zeros((len(prof), 4, 3))
    cvs[..., 0], cvs[..., 1], cvs[..., 2] = prof[:, None, 0], np.linspace(-1, 1, 4)[None], prof[:, None, 1]
    return cvs, np.array(knots_u, dtype=float), np.array([0, 0, 0, 1, 1, 1.0]), 3, 3


def _segments(*points):
    """A polyline's corners as cubic Bézier segments' CVs (each segment straight)."""
    pts = [np.array(p, dtype=float) for p in points]
    out = [a + (b - a) * k / 3 for a, b in zip(pts[:-1], pts[1:]) for k in range(3)]
    return out + [pts[-1]]


@pytest.mark.parametrize("case", [
    # a ridge (convex crease away from the query): the global minimum on the kink at u = 1,
    # a local one on the far arm (a guess there was certified before)
    (_segments((-2, 0), (0, 1), (2, 0), (3, 4)), [0, 0, 0, 1, 1, 1, 2, 2, 2, 3, 3, 3], (0.0, 0.0, 3.0),
     2.0, [2 + 10 / 17, 0.5, 2.5]),
    # a V (concave crease toward the query): two arm minima, each cell convex
    (_segments((-2, 2), (0, 0), (3, 1.5)), [0, 0, 0, 1, 1, 1, 2, 2, 2], (0.0, 0.0, 1.2),
     1.2 / np.sqrt(2.0), [1.16, 1.2, 0.7]),
])
def test_a_creased_surface_gives_the_global_minimum(case):
    """A surface with a C⁰ crease (an interior knot of multiplicity = degree): from guesses on
    either arm and without one, the dense brute force's distance (the known global one); the
    patch search certifies nothing off the surface there."""
    profile, knots_u, query, best, starts = case
    cvs, ku, kv, du, dv = _creased(profile, knots_u)
    assert ncp.patch_solvable(cvs.shape, du, dv, None, False, False)
    q = np.tile(np.array(query), (len(starts) + 1, 1))
    brute, _ = cKDTree(_dense(cvs, ku, kv, du, dv, 601)).query(q)
    np.testing.assert_allclose(brute, best, atol=1e-4)
    _, _, _, dist = nb.closest_point_on_surface(cvs, ku, kv, du, dv, q)
    np.testing.assert_allclose(dist, best, atol=1e-9)
    guess = (np.array([0.5] + starts), np.full(len(q), 0.5))
    _, _, pos, dist = nb.closest_point_on_surface(cvs, ku, kv, du, dv, q, guess=guess)
    np.testing.assert_allclose(dist, best, atol=1e-9)
    assert np.all(dist <= brute + 1e-12)
    *_, ok = ncp.PatchClosest(cvs, ku, kv, du, dv).search(q, guess[0], guess[1])
    assert not ok.any()


def test_certify_checks_the_result_against_its_box():
    """The certificate checks each query's own result: the global minimum's distance with
    parameters in another basin, or a distance below the minimum (no cell can hold such a
    point), is not certified; the true result is."""
    cvs, ku, kv, du, dv = _height_field()
    search = ncp.PatchClosest(cvs, ku, kv, du, dv)
    q = np.array([[2.0, 2.0, 1.0], [1.0, 3.0, 0.8]])
    u, v, e, f, ok = search.search(q)
    assert ok.all() and np.all(f > 1e-3)
    qt, conv = np.ascontiguousarray(q.T), np.ones(len(q), dtype=bool)
    assert search.certify(qt, u, v, f, conv).all()
    (ulo, uhi), (vlo, vhi) = nb.knot_domain(ku, du), nb.knot_domain(kv, dv)
    far_u, far_v = np.where(u < 0.5 * (ulo + uhi), uhi, ulo), np.where(v < 0.5 * (vlo + vhi), vhi, vlo)
    assert not search.certify(qt, far_u, far_v, f, conv).any()
    assert not search.certify(qt, u, v, 0.25 * f, conv).any()


def test_cached_tables_are_read_only():
    """The lru-cached tables shared between searches cannot be written by accident."""
    for table in (ncp._split(3), ncp._product_matrix(3, 2, 2, 3)):
        assert not table.flags.writeable
        with pytest.raises(ValueError):
            table[0, 0] = 1.0


@pytest.mark.parametrize("make", SURFACES)
def test_nearest_start_sample_is_the_brute_force_nearest(make):
    """The start's nearest coarse sample (one matrix product, the index in the distances'
    lowest bits) is as near as the nearest by direct distances (to roundoff), for queries near
    and far, on samples (distance zero) and for the surface's own samples repeated (ties)."""
    cvs, ku, kv, du, dv = make()
    search = ncp.PatchClosest(cvs, ku, kv, du, dv)
    s = search.sample_e[ncp._S].T                                                # (K, 3)
    q = np.concatenate([_queries(cvs, ku, kv, du, dv, np.random.default_rng(17)), s, s[::-1]])
    best = search._nearest_sample(np.ascontiguousarray(q.T))
    d = np.linalg.norm(q[:, None, :] - s[None], axis=-1)                          # (n, K)
    scale = 1.0 + np.abs(q).max() + np.abs(s).max()
    d2 = d * d                                     # (the squared distances agree to their roundoff)
    np.testing.assert_allclose(d2[np.arange(len(q)), best], d2.min(axis=1), atol=1e-12 * scale * scale, rtol=0)
    on = slice(len(q) - 2 * len(s), None)                                        # the samples themselves
    assert np.all(d[np.arange(len(q)), best][on] <= 1e-7 * scale)
