"""Closest point on a ruled surface (autorig.math.nurbs_closest): the 1-D solve and its
certificate against independent brute force (dense sampling of ``surface_point``) and
``surface_derivatives``."""

import numpy as np
import pytest

from autorig.math import nurbs as nb
from autorig.math import nurbs_closest as nc


def _spine(n=7, wave=0.5):
    x = np.linspace(0, 6, n)
    return np.stack([x, wave * np.sin(1.7 * x), 0.2 * np.cos(x)], -1)


def _ribbon():
    """The biped's ribbon: degree 1 × 3, 2 rows of 7 CVs."""
    s = _spine()
    return np.stack([s - [0, 0, 0.5], s + [0, 0, 0.5]]), nb.uniform_maya_knots(2, 1), nb.uniform_maya_knots(7, 3), 1, 3


def _transposed():
    """The ribbon stored the other way round: degree 3 × 1 (the linear direction is v), with
    a twist (the rows are not parallel) and a non-unit linear domain."""
    s = _spine()
    twist = np.stack([np.zeros(7), 0.4 * np.sin(np.linspace(0, 3, 7)), 0.5 * np.cos(np.linspace(0, 3, 7))], -1)
    cvs = np.stack([s - twist, s + twist], axis=1)                                     # (7, 2, 3)
    return cvs, nb.uniform_maya_knots(7, 3), np.array([0.0, 2.5]), 3, 1


def _u_shape():
    """A strongly curved strip (a U-shaped trough of quadratic spans): queries inside the U
    are nearly equidistant from much of it (the certificate must give way to the general search)."""
    ang = np.linspace(-0.2, np.pi + 0.2, 8)
    arc = np.stack([np.cos(ang), -np.sin(ang), np.zeros(8)], -1)
    return np.stack([arc, arc + [0, 0, 2.0]]), nb.uniform_maya_knots(2, 1), nb.uniform_maya_knots(8, 2), 1, 2


def _collapsed():
    """A strip whose rows meet at both ends (a lens: |D| = 0 at the corners) and are equal on
    the first span (A = B there), with a zero-length span (a repeated interior knot)."""
    s = _spine(7, 0.3)
    off = np.array([0, 0, 1.0]) * np.array([0, 0, 0, 0.6, 0.8, 0.5, 0])[:, None]
    kv = np.array([0, 0, 0, 1, 2, 2, 3, 3, 3], dtype=float)                             # 7 CVs, spans 0-1, 1-2, 2-3
    return np.stack([s - off, s + off]), nb.uniform_maya_knots(2, 1), kv, 1, 3


def _bilinear():
    """Degree 1 in both directions (2 × 5 CVs): a ruled polyline strip."""
    s = _spine(5, 0.6)
    return np.stack([s, s + [0.2, 0.3, 1.0]]), nb.uniform_maya_knots(2, 1), nb.uniform_maya_knots(5, 1), 1, 1


SURFACES = [_ribbon, _transposed, _u_shape, _collapsed, _bilinear]


def _dense_points(cvs, ku, kv, du, dv, n=401):
    (ulo, uhi), (vlo, vhi) = nb.knot_domain(ku, du), nb.knot_domain(kv, dv)
    gu, gv = np.meshgrid(np.linspace(ulo, uhi, n), np.linspace(vlo, vhi, n), indexing="ij")
    return nb.surface_point(cvs, ku, kv, du, dv, gu.ravel(), gv.ravel())


def _brute(points, q):
    d2 = np.sum(points * points, -1)[None] - 2 * q @ points.T + np.sum(q * q, -1)[:, None]
    return np.sqrt(np.maximum(d2.min(-1), 0.0))


def _queries(cvs, ku, kv, du, dv, rng, n=600):
    """On the surface (interior, edges, corners), near it, and far off it."""
    (ulo, uhi), (vlo, vhi) = nb.knot_domain(ku, du), nb.knot_domain(kv, dv)
    u, v = rng.uniform(ulo, uhi, n // 3), rng.uniform(vlo, vhi, n // 3)
    u[:20], v[20:40] = ulo, vhi
    u[40:50], v[40:50] = uhi, vlo                                                       # a corner
    on = nb.surface_point(cvs, ku, kv, du, dv, u, v)
    near = on + rng.normal(scale=0.05, size=on.shape)
    lo, hi = cvs.reshape(-1, 3).min(0), cvs.reshape(-1, 3).max(0)
    far = rng.uniform(lo - 2.0, hi + 2.0, size=(n - 2 * len(on), 3))
    return np.concatenate([on, near, far]), len(on)


def test_ruled_direction_is_chosen_from_the_data():
    assert nc.ruled_direction((2, 7, 3), 1, 3, None, False, False) == 0
    assert nc.ruled_direction((7, 2, 3), 3, 1, None, False, False) == 1
    assert nc.ruled_direction((3, 7, 3), 1, 3, None, False, False) is None         # 2 strips
    assert nc.ruled_direction((2, 7, 3), 1, 3, np.ones((2, 7)), False, False) is None   # rational
    assert nc.ruled_direction((2, 7, 3), 1, 3, None, False, True) is None            # periodic
    assert nc.ruled_direction((10, 2, 7, 3), 1, 3, None, False, False) is None       # animated



def _assert_consistent(cvs, ku, kv, du, dv, q, u, v, pos, dist, s_u, s_v):
    """A closest-point result agrees with itself: ``pos`` is the surface at (u, v) inside the domain,
    ``dist`` is |pos − q| and the partials are the surface's (re-evaluated independently)."""
    (ulo, uhi), (vlo, vhi) = nb.knot_domain(ku, du), nb.knot_domain(kv, dv)
    np.testing.assert_allclose(pos, nb.surface_point(cvs, ku, kv, du, dv, u, v), atol=1e-12)
    np.testing.assert_allclose(dist, np.linalg.norm(pos - q, axis=-1), atol=1e-12)
    d = nb.surface_derivatives(cvs, ku, kv, du, dv, u, v, 1)
    scale = np.abs(d[1, 0]).max() + np.abs(d[0, 1]).max()
    np.testing.assert_allclose(s_u, d[1, 0], atol=1e-8 * scale)
    np.testing.assert_allclose(s_v, d[0, 1], atol=1e-8 * scale)
    assert np.all((u >= ulo) & (u <= uhi) & (v >= vlo) & (v <= vhi))

@pytest.mark.parametrize("make", SURFACES)
def test_ruled_closest_point_vs_brute_force(make):
    """Global, exact and finite on every kind of ruled surface, for on-, near- and off-surface
    queries, from the global search and from good and bad guesses; partials as evaluated."""
    cvs, ku, kv, du, dv = make()
    rng = np.random.default_rng(3)
    q, n_on = _queries(cvs, ku, kv, du, dv, rng)
    brute = _brute(_dense_points(cvs, ku, kv, du, dv), q)
    (ulo, uhi), (vlo, vhi) = nb.knot_domain(ku, du), nb.knot_domain(kv, dv)
    guesses = (None, (np.full(len(q), ulo), np.full(len(q), vhi)),
               (rng.uniform(ulo, uhi, len(q)), rng.uniform(vlo, vhi, len(q))))
    for guess in guesses:
        u, v, pos, dist, s_u, s_v = nb.closest_point_on_surface(cvs, ku, kv, du, dv, q, guess=guess, partials=True)
        for x in (u, v, pos, dist, s_u, s_v):
            assert np.all(np.isfinite(x))
        assert np.all(dist <= brute + 1e-9)
        assert np.all(dist[:n_on] < 1e-9)
        _assert_consistent(cvs, ku, kv, du, dv, q, u, v, pos, dist, s_u, s_v)


@pytest.mark.parametrize("make", SURFACES)
def test_certified_results_are_global_and_stationary(make):
    """What the 1-D certificate accepts (without the general search behind it) is never
    farther than brute force, and an interior result is stationary (residual ⟂ S_u, S_v)."""
    cvs, ku, kv, du, dv = make()
    direction = nc.ruled_direction(cvs.shape, du, dv, None, False, False)
    rows_cv = cvs if direction == 0 else np.swapaxes(cvs, 0, 1)
    knots_t, knots, degree = (ku, kv, dv) if direction == 0 else (kv, ku, du)
    rng = np.random.default_rng(8)
    q, _ = _queries(cvs, ku, kv, du, dv, rng, 900)
    search = nc.RuledClosest(rows_cv, q, knots_t, knots, degree)
    t, w, pos, f, certified, s_t, s_w = search.global_search(np.arange(len(q)))
    assert certified.mean() > 0.3                    # the certificate decides most queries
    brute = _brute(_dense_points(cvs, ku, kv, du, dv), q)
    assert np.all(np.sqrt(f[certified]) <= brute[certified] + 1e-9)
    lin = search.tlo + t * search.tspan
    u, v = (lin, w) if direction == 0 else (w, lin)
    np.testing.assert_allclose(pos, nb.surface_point(cvs, ku, kv, du, dv, u, v), atol=1e-12)
    d = nb.surface_derivatives(cvs, ku, kv, du, dv, u, v, 1)
    r = pos - q
    scale = 1.0 + np.linalg.norm(r, axis=-1)
    inner_t = certified & (t > 1e-9) & (t < 1 - 1e-9)
    # (at a span break of a polyline F has a kink: a minimum there need not be stationary)
    on_break = np.min(np.abs(w[:, None] - nb.span_breaks(knots, degree)[None]), axis=1) < 1e-9
    inner_w = certified & ~on_break
    lin_d, curve_d = (d[1, 0], d[0, 1]) if direction == 0 else (d[0, 1], d[1, 0])
    np.testing.assert_allclose(np.sum(r * lin_d, -1)[inner_t] / scale[inner_t], 0, atol=1e-8)
    np.testing.assert_allclose(np.sum(r * curve_d, -1)[inner_w] / scale[inner_w], 0, atol=1e-8)


@pytest.mark.parametrize("make", SURFACES)
def test_cell_bounds_hold_on_dense_samples(make):
    """Per cell (coarse and fine): every strip point lies within ρ of the mid segment (same t);
    and where the reach or the curvature floor says F is convex for a query, F''/2 sampled
    densely over the cell (from the curves' derivatives, with the closest t per v) is positive
    and never below the floor."""
    cvs, ku, kv, du, dv = make()
    direction = nc.ruled_direction(cvs.shape, du, dv, None, False, False)
    rows_cv = cvs if direction == 0 else np.swapaxes(cvs, 0, 1)
    knots_t, knots, degree = (ku, kv, dv) if direction == 0 else (kv, ku, du)
    rng = np.random.default_rng(2)
    lo, hi = cvs.reshape(-1, 3).min(0), cvs.reshape(-1, 3).max(0)
    q = rng.uniform(lo - 0.5, hi + 0.5, size=(60, 3))
    search = nc.RuledClosest(rows_cv, q, knots_t, knots, degree)
    tt = np.linspace(0, 1, 11)
    checked = 0
    for cells in (search.cells, search.finer(4)):
        if cells is None:                                      # (degree 1: no finer level)
            continue
        low = search._mid_distance(np.arange(len(q)), cells)
        for c in range(len(cells.breaks) - 1):
            # (S_vv jumps at a span break: sample the cell's own side of its end)
            vs = np.linspace(cells.breaks[c], cells.breaks[c + 1] - 1e-9, 41)
            a = nb.curve_derivatives(rows_cv[0], knots, degree, vs, 2)
            b = nb.curve_derivatives(rows_cv[1], knots, degree, vs, 2)
            strip = (1 - tt)[:, None, None] * a[0] + tt[:, None, None] * b[0]           # (t, v, 3)
            mid = (1 - tt)[:, None] * cells.a_mid[c] + tt[:, None] * cells.b_mid[c]
            assert np.all(np.linalg.norm(strip - mid[:, None], axis=-1) <= cells.rho[c] + 1e-12)
            d, dv_, dvv = b[0] - a[0], b[1] - a[1], b[2] - a[2]
            floor = search._curvature_floor(cells, np.arange(len(q)), np.full(len(q), c), low[:, c])
            for k in np.flatnonzero((low[:, c] + cells.rho[c] < cells.reach[c]) | (floor > 0)):
                w = q[k] - a[0]
                dd = np.sum(d * d, -1)
                t = np.clip(np.sum(w * d, -1) / np.maximum(dd, 1e-300), 0, 1)
                inner = (t > 0) & (t < 1) & (dd > 1e-300)
                r = t[:, None] * d - w
                sv, svv = a[1] + t[:, None] * dv_, a[2] + t[:, None] * dvv
                cc = np.sum(sv * sv, -1) + np.sum(svv * r, -1)
                bb = np.sum(d * sv, -1) + np.sum(dv_ * r, -1)
                h = cc - np.where(inner, bb * bb / np.maximum(dd, 1e-300), 0.0)
                assert np.all(h > 0)
                assert np.all(h >= floor[k] - 1e-12)            # the floor is a lower bound
                checked += 1
    assert checked > 0


def test_far_from_the_origin_the_answer_moves_with_the_surface():
    """The bounds allow for the roundoff of |q|² − 2q·m + |m|²: a ribbon and its queries moved
    1,000s of units away give the same distances (to roundoff) and never lose to brute force."""
    cvs, ku, kv, du, dv = _ribbon()
    rng = np.random.default_rng(12)
    q, _ = _queries(cvs, ku, kv, du, dv, rng, 600)
    _, _, _, d0 = nb.closest_point_on_surface(cvs, ku, kv, du, dv, q)
    shift = np.array([3.0e3, -2.0e3, 1.5e3])
    u, v, pos, d1 = nb.closest_point_on_surface(cvs + shift, ku, kv, du, dv, q + shift)
    # (a point within 1e-11 of the coordinate scale, here ~4e-8, counts as on the surface)
    np.testing.assert_allclose(d1, d0, atol=5e-8)
    assert np.all(d1 <= _brute(_dense_points(cvs + shift, ku, kv, du, dv), q + shift) + 5e-8)
    np.testing.assert_allclose(pos, nb.surface_point(cvs + shift, ku, kv, du, dv, u, v), atol=1e-9)


# ---- the voxel grid (batches of at least nc._GRID_QUERIES queries)

@pytest.fixture
def grid_batches(monkeypatch):
    """Batches of 2,048 queries take the voxel grid (the library's threshold, sized for the
    grid to pay for itself within one batch, is too big for tests)."""
    monkeypatch.setattr(nc, "_GRID_QUERIES", 2048)


def test_a_bake_chunk_takes_the_cell_search():
    """The grid is built only for a batch that pays for it within itself: a bake's chunk (at
    most 16,384 frames) neither builds nor takes it, and a batch of the threshold's size does."""
    cvs, ku, kv, du, dv = _ribbon()
    cvs = cvs + np.array([0.0, 0.0, 2e-3])         # a surface no other test has cached
    shape = nc._ruled_shape(cvs, ku, kv, dv)
    assert nc._GRID_QUERIES > 16384
    q = np.random.default_rng(3).uniform([-0.5, -1.0, -1.0], [6.5, 1.0, 1.0], size=(16384, 3))
    nb.closest_point_on_surface(cvs, ku, kv, du, dv, q)
    assert shape._voxels is None and shape.voxels(16384) is None
    assert shape.voxels(nc._GRID_QUERIES) is not None

def _coinciding():
    """Both rows the same curve (D = 0 everywhere: the strip is a curve, t is free)."""
    s = _spine()
    return np.stack([s, s]), nb.uniform_maya_knots(2, 1), nb.uniform_maya_knots(7, 3), 1, 3


def _kinked():
    """A cubic ribbon with a triple interior knot (the rows only C⁰ there: F' may jump)."""
    s = _spine(8, 0.6)
    kv = np.array([0, 0, 0, 1, 1, 1, 2, 2, 2, 2], dtype=float)      # 8 CVs: spans 0-1, 1-2, C⁰ at 1
    return np.stack([s - [0, 0.1, 0.5], s + [0, 0.1, 0.5]]), nb.uniform_maya_knots(2, 1), kv, 1, 3


GRID_SURFACES = SURFACES + [_coinciding, _kinked]


def _search_of(make, q):
    cvs, ku, kv, du, dv = make()
    direction = nc.ruled_direction(cvs.shape, du, dv, None, False, False)
    rows_cv = cvs if direction == 0 else np.swapaxes(cvs, 0, 1)
    knots_t, knots, degree = (ku, kv, dv) if direction == 0 else (kv, ku, du)
    return nc.RuledClosest(rows_cv, q, knots_t, knots, degree), rows_cv, knots, degree


def _curve_brute(rows_cv, knots, degree, q, n=4001):
    """(N,) min over a dense v sampling of min_t |(1 − t)A(v) + tB(v) − q| (t in closed form,
    clamped: exact for each v), in chunks: an upper bound on the true distance within ~|S_v|·dv."""
    lo, hi = nb.knot_domain(knots, degree)
    vs = np.linspace(lo, hi, n)
    a, b = nb.curve_point(rows_cv[0], knots, degree, vs), nb.curve_point(rows_cv[1], knots, degree, vs)
    d = b - a
    dd = np.maximum(np.sum(d * d, -1), 1e-300)
    out = []
    for chunk in np.array_split(q, max(1, len(q) // 256)):
        w = chunk[:, None, :] - a[None]
        t = np.clip(np.sum(w * d, -1) / dd, 0, 1)
        r = w - t[..., None] * d
        out.append(np.sqrt(np.sum(r * r, -1).min(axis=1)))
    return np.concatenate(out)


def _grid_queries(make, rng, n=3000):
    """On, near and around the surface, far outside the grid, and exactly on voxel faces,
    edges and corners (points of the grid's lattice)."""
    cvs, ku, kv, du, dv = make()
    q, _ = _queries(cvs, ku, kv, du, dv, rng, 1200)
    lo, hi = cvs.reshape(-1, 3).min(0), cvs.reshape(-1, 3).max(0)
    box = rng.uniform(lo - 0.6, hi + 0.6, size=(n - len(q) - 300, 3))
    far = rng.uniform(lo - 30.0, hi + 30.0, size=(100, 3))
    probe, *_ = _search_of(make, q[:1])
    vox = probe.shape.voxels(nc._GRID_QUERIES)
    ijk = rng.integers(0, vox.dims + 1, size=(200, 3))
    faces = vox.origin + ijk * vox.size
    faces[:100, 0] = vox.origin[0] + rng.uniform(0, vox.dims[0] * vox.size, 100)     # faces and edges too
    return np.concatenate([q, box, far, faces])


@pytest.mark.parametrize("make", GRID_SURFACES)
@pytest.mark.usefixtures("grid_batches")
def test_grid_search_vs_brute_force_and_the_cell_search(make):
    """A big batch (it takes the voxel grid): never farther than a dense brute force, the same
    distance as the cell search without the grid (to roundoff), on-surface queries on it, and
    consistent positions and partials through ``closest_point_on_surface``."""
    cvs, ku, kv, du, dv = make()
    rng = np.random.default_rng(21)
    q = _grid_queries(make, rng)
    assert len(q) >= nc._GRID_QUERIES
    search, rows_cv, knots, degree = _search_of(make, q)
    everyone = np.arange(len(q))
    t, w, pos, f, certified, s_t, s_w = search.global_search(everyone)
    vox = search.shape.voxels(len(q))
    where = vox.locate(q)
    settled = (where >= 0) & ~np.isnan(np.where(where >= 0, vox.lo[where], np.nan))
    assert settled.any()                                # (the grid decides some of them)
    assert np.all(where[-300:-200] == -1)               # (most far queries are outside it)
    cell = search.cell_search_all(everyone)
    # (either may stop within the on-surface tolerance, or a Taylor step short, of a query on it)
    assert np.all((np.sqrt(f) <= np.sqrt(cell[3]) + 1e-13) | (f <= search.on_surface2))
    np.testing.assert_allclose(np.sqrt(f), np.sqrt(cell[3]), atol=2e-10)
    brute = _curve_brute(rows_cv, knots, degree, q)
    assert np.all(np.sqrt(f) <= brute + 1e-12)
    u, v, pos2, dist, p_u, p_v = nb.closest_point_on_surface(cvs, ku, kv, du, dv, q, partials=True)
    assert np.all(dist <= brute + 1e-12)
    assert np.all(dist[:400] < 1e-9)                    # (the on-surface third of _queries)
    _assert_consistent(cvs, ku, kv, du, dv, q, u, v, pos2, dist, p_u, p_v)


@pytest.mark.parametrize("make", GRID_SURFACES)
def test_settled_voxels_hold_the_minimum_on_a_convex_run(make):
    """For queries drawn in settled voxels (inside, on faces and corners): the dense brute-force
    minimum over the whole domain lies in the voxel's run [lo, hi] (or ties it), and F sampled
    densely over the run (exact in t for each v) has no negative second difference."""
    rng = np.random.default_rng(5)
    search, rows_cv, knots, degree = _search_of(make, np.zeros((1, 3)))
    vox = search.shape.voxels(nc._GRID_QUERIES)
    ok = np.flatnonzero(~np.isnan(vox.lo))
    assert len(ok) > 0
    pick = rng.choice(ok, size=min(150, len(ok)), replace=False)
    corner = rng.integers(0, 2, size=(len(pick), 3)).astype(float)
    inside = rng.uniform(0, 1, size=(len(pick), 3))
    frac = np.where(rng.uniform(size=(len(pick), 1)) < 0.3, corner, inside)
    ijk = np.stack(np.unravel_index(pick, vox.dims), -1)
    q = vox.origin + (ijk + frac) * vox.size
    lo_d, hi_d = nb.knot_domain(knots, degree)
    vs = np.linspace(lo_d, hi_d, 8001)
    fv = _f_along(rows_cv, knots, degree, q, vs)                             # (n, 8001) F(v)
    lo, hi = vox.lo[pick], vox.hi[pick]
    in_run = (vs[None] >= lo[:, None]) & (vs[None] <= hi[:, None])
    best_in = np.where(in_run, fv, np.inf).min(axis=1)
    assert np.all(best_in <= fv.min(axis=1) + 1e-12)
    second = fv[:, 2:] - 2 * fv[:, 1:-1] + fv[:, :-2]          # (F exact in t: roundoff only)
    inner = in_run[:, 2:] & in_run[:, :-2]
    assert np.all(second[inner] >= -1e-13 * (1.0 + fv[:, 1:-1][inner]))


@pytest.mark.usefixtures("grid_batches")
def test_the_grid_and_the_cell_search_give_the_same_points():
    """On the biped's ribbon (whose minima are unique for these queries) the voxel path and the
    cell path agree to 1e-9 in (t, v) and 1e-12 in the distance; a small batch (no grid) and a
    big one give the same results query by query."""
    rng = np.random.default_rng(9)
    q = _grid_queries(_ribbon, rng)
    search, *_ = _search_of(_ribbon, q)
    everyone = np.arange(len(q))
    grid = search.global_search(everyone)
    cell = search.cell_search_all(everyone)
    np.testing.assert_allclose(grid[3], cell[3], atol=1e-12)
    np.testing.assert_allclose(grid[1], cell[1], atol=1e-9)
    np.testing.assert_allclose(grid[0], cell[0], atol=1e-9)
    small, *_ = _search_of(_ribbon, q[:500])
    part = small.global_search(np.arange(500))
    np.testing.assert_allclose(part[3], grid[3][:500], atol=1e-12)


@pytest.mark.usefixtures("grid_batches")
def test_the_surface_cache_follows_the_content():
    """The per-surface share is cached by content: an equal copy reuses it, and changing the
    CVs in place (the same array object) gives the new surface's answer, not the old one's."""
    cvs, ku, kv, du, dv = _ribbon()
    q = np.random.default_rng(4).uniform(-1, 7, size=(nc._GRID_QUERIES, 3))
    a = nc._ruled_shape(cvs, ku, kv, dv)
    assert nc._ruled_shape(cvs.copy(), ku.copy(), kv.copy(), dv) is a
    _, _, _, d0 = nb.closest_point_on_surface(cvs, ku, kv, du, dv, q)
    cvs += [0.0, 0.0, 3.0]
    assert nc._ruled_shape(cvs, ku, kv, dv) is not a
    _, _, _, d1 = nb.closest_point_on_surface(cvs, ku, kv, du, dv, q)
    assert np.all(d1 <= _brute(_dense_points(cvs, ku, kv, du, dv, 201), q) + 1e-12)
    assert not np.allclose(d0, d1)


def _long_ribbon():
    """A cubic ribbon of 14 spans (17 CVs): more span coefficients than one product takes,
    so :meth:`RuledClosest.evaluate` runs Horner."""
    s = _spine(17, 0.4)
    return np.stack([s - [0, 0, 0.5], s + [0, 0, 0.5]]), nb.uniform_maya_knots(2, 1), nb.uniform_maya_knots(17, 3), 1, 3


@pytest.mark.parametrize("make", [_ribbon, _kinked, _bilinear, _long_ribbon])
def test_evaluate_matches_the_curve_derivatives(make):
    """A, A', A'', D, D', D'' from either evaluation (one product with few spans, Horner with
    many) equal :func:`nb.curve_derivatives` of the two rows (the right span on a break)."""
    search, rows_cv, knots, degree = _search_of(make, np.zeros((1, 3)))
    assert (search.shape.derived is None) == (make is _long_ribbon)
    lo, hi = nb.knot_domain(knots, degree)
    v = np.concatenate([np.random.default_rng(3).uniform(lo, hi, 500), search.span_breaks])
    a = nb.curve_derivatives(rows_cv[0], knots, degree, v, 2)
    d = nb.curve_derivatives(rows_cv[1], knots, degree, v, 2) - a
    got = np.stack(search.evaluate(v))                                       # (6, 3, n)
    want = np.concatenate([a, d]).transpose(0, 2, 1)
    np.testing.assert_allclose(got[:, :, :-1], want[:, :, :-1], atol=1e-11)
    np.testing.assert_allclose(got[:3, :, -1], want[:3, :, -1], atol=1e-11)       # the domain's end


@pytest.mark.usefixtures("grid_batches")
def test_the_long_ribbon_vs_brute_force():
    """The Horner evaluation end to end: a big batch on the 14-span ribbon is never farther
    than a dense brute force and agrees with the cell search."""
    q = _grid_queries(_long_ribbon, np.random.default_rng(8))
    search, rows_cv, knots, degree = _search_of(_long_ribbon, q)
    everyone = np.arange(len(q))
    f = search.global_search(everyone)[3]
    np.testing.assert_allclose(np.sqrt(f), np.sqrt(search.cell_search_all(everyone)[3]), atol=2e-10)
    assert np.all(np.sqrt(f) <= _curve_brute(rows_cv, knots, degree, q) + 1e-12)


def _candidate_voxels(make):
    search, rows_cv, knots, degree = _search_of(make, np.zeros((1, 3)))
    vox = search.shape.voxels(nc._GRID_QUERIES)
    return search, rows_cv, knots, degree, vox, np.flatnonzero(vox.candidate_count[:-1])


@pytest.mark.parametrize("make", GRID_SURFACES)
def test_candidate_voxels_hold_the_minimum(make):
    """For queries drawn in voxels with candidates (inside, on faces and corners): the dense
    brute-force minimum of F over the whole domain (exact in t for each v) is matched within
    the voxel's candidates, F has no negative second difference on each candidate interval,
    and the voxel is not also settled by a run."""
    rng = np.random.default_rng(6)
    search, rows_cv, knots, degree, vox, ok = _candidate_voxels(make)
    assert len(ok) > 0
    assert np.all(np.isnan(vox.lo[ok])) and np.all(vox.candidate_count <= nc._CANDIDATES)
    pick = rng.choice(ok, size=min(150, len(ok)), replace=False)
    corner = rng.integers(0, 2, size=(len(pick), 3)).astype(float)
    frac = np.where(rng.uniform(size=(len(pick), 1)) < 0.3, corner, rng.uniform(0, 1, size=(len(pick), 3)))
    q = vox.origin + (np.stack(np.unravel_index(pick, vox.dims), -1) + frac) * vox.size
    lo_d, hi_d = nb.knot_domain(knots, degree)
    vs = np.linspace(lo_d, hi_d, 8001)
    fv = _f_along(rows_cv, knots, degree, q, vs)                             # (n, 8001) F(v)
    best_in = np.full(len(pick), np.inf)
    for j in range(nc._CANDIDATES):
        has = vox.candidate_count[pick] > j
        cand = vox.candidates[vox.candidate_first[pick] + np.minimum(j, vox.candidate_count[pick] - 1)]
        lo, hi = cand[:, 0], cand[:, 1]
        in_cand = has[:, None] & (vs[None] >= lo[:, None] - 1e-12) & (vs[None] <= hi[:, None] + 1e-12)
        best_in = np.minimum(best_in, np.where(in_cand, fv, np.inf).min(axis=1))
        at_point = has & (hi == lo)            # a point candidate (on a break): F there, exact in t
        if at_point.any():
            qa = q[at_point]
            pa, pb = nb.curve_point(rows_cv[0], knots, degree, lo[at_point]), nb.curve_point(rows_cv[1], knots, degree,
                                                                                              lo[at_point])
            dp = pb - pa
            tp = np.clip(np.sum((qa - pa) * dp, -1) / np.maximum(np.sum(dp * dp, -1), 1e-300), 0, 1)
            rp = qa - pa - tp[:, None] * dp
            best_in[at_point] = np.minimum(best_in[at_point], np.sum(rp * rp, -1))
        second = fv[:, 2:] - 2 * fv[:, 1:-1] + fv[:, :-2]
        inner = in_cand[:, 2:] & in_cand[:, :-2] & (hi > lo)[:, None]
        assert np.all(second[inner] >= -1e-13 * (1.0 + fv[:, 1:-1][inner]))
    # (a minimum between two samples is matched by a sample in the candidate within ~|F'|·dv)
    assert np.all(best_in <= fv.min(axis=1) + 1e-12)


@pytest.mark.parametrize("make", GRID_SURFACES)
@pytest.mark.usefixtures("grid_batches")
def test_queries_in_candidate_voxels_vs_brute_force(make):
    """Queries in voxels with candidates are certified by them (no cell search), never farther
    than a dense brute force, and as near as the cell search (to roundoff)."""
    rng = np.random.default_rng(12)
    _, rows_cv, knots, degree, vox, ok = _candidate_voxels(make)
    pick = rng.choice(ok, size=nc._GRID_QUERIES)
    q = vox.origin + (np.stack(np.unravel_index(pick, vox.dims), -1) + rng.uniform(0, 1, (len(pick), 3))) * vox.size
    search, *_ = _search_of(make, q)
    everyone = np.arange(len(q))
    called = []
    real = search.cell_search_all
    search.cell_search_all = lambda rows: called.append(len(rows)) or real(rows)
    t, v, pos, f, certified, s_t, s_v = search.global_search(everyone)
    search.cell_search_all = real
    assert certified.all() and sum(called) <= len(q) // 100          # (the odd one that does not converge)
    assert np.all(np.sqrt(f) <= _curve_brute(rows_cv, knots, degree, q) + 1e-12)
    np.testing.assert_allclose(np.sqrt(f), np.sqrt(search.cell_search_all(everyone)[3]), atol=2e-10)
    np.testing.assert_allclose(np.sum((pos - q) ** 2, -1), f, atol=1e-12)


@pytest.mark.parametrize("make", [_ribbon, _kinked, _collapsed])
def test_the_grid_stores_each_interval_s_spans(make):
    """The runs' and candidates' span columns (handed to settle: at an interval's end F' is the
    one-sided derivative from inside) are the spans just inside each end: the one holding lo⁺
    (a point interval on a break: the span after it) and the one holding hi⁻ (the span before
    it), from the knot vector's distinct values."""
    search, rows_cv, knots, degree = _search_of(make, np.zeros((1, 3)))
    vox = search.shape.voxels(nc._GRID_QUERIES)
    lo_d, hi_d = nb.knot_domain(knots, degree)
    breaks = np.unique(np.clip(knots, lo_d, hi_d))
    eps = 1e-9 * (hi_d - lo_d)

    def span_of(x):                     # the span whose open interior holds x (clipped to the domain)
        inside = (breaks[:-1, None] < x) & (x < breaks[1:, None])
        return np.where(x <= lo_d, 0, np.where(x >= hi_d, len(breaks) - 2, np.argmax(inside, axis=0)))

    settled = np.flatnonzero(~np.isnan(vox.lo))
    rows = np.concatenate([vox.runs[settled], vox.candidates])
    assert len(settled) and len(vox.candidates)
    np.testing.assert_array_equal(rows[:, 6], span_of(rows[:, 0] + eps))
    np.testing.assert_array_equal(rows[:, 7], span_of(rows[:, 1] - eps))
    if make is _kinked:                 # (intervals ending at the C⁰ kink v = 1 take its left span)
        at_kink = rows[:, 1] == 1.0
        assert at_kink.any() and np.all(rows[at_kink, 7] == 0)


def _f_along(rows_cv, knots, degree, q, vs):
    """(n, m) F(v) = min_t |S(t, v) − q|² at the samples vs (m,) (exact in t)."""
    a, b = nb.curve_point(rows_cv[0], knots, degree, vs), nb.curve_point(rows_cv[1], knots, degree, vs)
    d = b - a
    w = q[:, None, :] - a[None]
    t = np.clip(np.sum(w * d, -1) / np.maximum(np.sum(d * d, -1), 1e-300), 0, 1)
    return np.sum((w - t[..., None] * d) ** 2, -1)


def test_settle_on_an_interval_ending_at_a_kink():
    """On the kinked ribbon (C⁰ at v = 1), settle kept inside [0, 1] from its end v = 1, for
    queries where F rises into the kink from the left but falls after it (F' jumps there): the
    minimum of F over [0, 1] (F' at the end from the left span, not the right one's), and a
    result on the kink reports the right span's partials, as everywhere else."""
    rng = np.random.default_rng(2)
    cvs, ku, kv, du, dv = _kinked()
    corner = nb.surface_point(cvs, ku, kv, du, dv, np.array([0.5]), np.array([1.0]))
    q = corner + rng.uniform(-0.6, 0.6, size=(4000, 3))
    search, rows_cv, knots, degree = _search_of(_kinked, q)
    h = 1e-6
    f3 = _f_along(rows_cv, knots, degree, q, np.array([1.0 - h, 1.0, 1.0 + h]))
    vs = np.linspace(0.0, 1.0, 4001)
    fv = _f_along(rows_cv, knots, degree, q, vs)
    convex = np.all(fv[:, 2:] - 2 * fv[:, 1:-1] + fv[:, :-2] >= -1e-13, axis=1)
    pick = np.flatnonzero((f3[:, 1] > f3[:, 0]) & (f3[:, 2] < f3[:, 1]) & convex)
    assert len(pick) >= 20
    n = len(pick)
    t, v, pos, f, conv, s_t, s_v = search.settle(pick, np.ones(n), np.zeros(n), np.ones(n))
    assert conv.all() and np.all(v < 1.0)
    assert np.all(f <= fv[pick].min(axis=1) + 1e-12)
    # a query whose minimum over [0, 1] is the kink itself: the partials are the right span's
    right = 0.5 * (nb.curve_derivative(rows_cv[0], knots, degree, np.array([1.0])) +
                   nb.curve_derivative(rows_cv[1], knots, degree, np.array([1.0])))
    probe, *_ = _search_of(_kinked, corner + 1e-3 * right)
    r = probe.settle(np.array([0]), np.zeros(1), np.zeros(1), np.ones(1))
    assert r[1][0] == 1.0
    np.testing.assert_allclose(r[6], right, atol=1e-9)


@pytest.mark.usefixtures("grid_batches")
def test_a_small_batch_does_not_depend_on_an_earlier_large_one():
    """The voxel grid is cached per surface; a batch too small to build it must not take it when an
    earlier large batch left it behind: the two routes agree only to the Newton tolerance, so the
    same queries would give different bits depending on what the process solved before."""
    cvs, ku, kv, du, dv = _ribbon()
    cvs = cvs + np.array([0.0, 0.0, 1e-3])         # a surface no other test has cached
    rng = np.random.default_rng(12)
    small = rng.uniform([-0.5, -1.0, -1.0], [6.5, 1.0, 1.0], size=(300, 3))
    nc._ruled_shape_cached.cache_clear()
    before = nb.closest_point_on_surface(cvs, ku, kv, du, dv, small)
    large = rng.uniform([-0.5, -1.0, -1.0], [6.5, 1.0, 1.0], size=(nc._GRID_QUERIES, 3))
    nb.closest_point_on_surface(cvs, ku, kv, du, dv, large)      # builds and caches the grid
    after = nb.closest_point_on_surface(cvs, ku, kv, du, dv, small)
    for b, a in zip(before, after):
        np.testing.assert_array_equal(a, b)


def test_settle_stops_where_newton_lands_on_the_minimum():
    """On the bilinear strip (parallel rows: F is quadratic in v on a span where t is interior)
    one Newton step from a span's middle lands on the minimum: settle must stop there, not
    read the rounded-away step as leaving its bracket (it then bisected down to 1e-9 of the
    domain). Expected: the unconstrained least-squares point of the span's plane, q − P_k ≈
    (v − k)·(P_k+1 − P_k) + t·D, kept where it is interior in both t and v."""
    cvs, ku, kv, du, dv = _bilinear()
    rng = np.random.default_rng(17)
    q = nb.surface_point(cvs, ku, kv, du, dv, rng.uniform(0.05, 0.95, 3000), rng.uniform(0.05, 3.95, 3000))
    q = q + rng.normal(scale=0.1, size=q.shape)
    span = np.floor(nb.closest_point_on_surface(cvs, ku, kv, du, dv, q)[1]).astype(int).clip(0, 3)
    p, d = cvs[0], cvs[1, 0] - cvs[0, 0]                       # (the rows are parallel: D is constant)
    e = p[span + 1] - p[span]                                  # (n, 3)
    m = np.stack([e, np.broadcast_to(d, e.shape)], -1)         # (n, 3, 2)
    x = np.linalg.solve(np.swapaxes(m, 1, 2) @ m, np.einsum("nki,nk->ni", m, q - p[span])[..., None])[..., 0]
    keep = (x[:, 0] > 1e-3) & (x[:, 0] < 1 - 1e-3) & (x[:, 1] > 1e-3) & (x[:, 1] < 1 - 1e-3)
    rows = np.flatnonzero(keep)
    assert len(rows) > 1000
    search = nc.RuledClosest(cvs, q, ku, kv, dv)
    lo = span[rows].astype(float)
    t, v, pos, f, conv, s_t, s_v = search.settle(rows, lo + 0.5, lo, lo + 1.0)
    assert conv.all()
    np.testing.assert_allclose(v, span[rows] + x[rows, 0], atol=1e-12)
    np.testing.assert_allclose(t, x[rows, 1], atol=1e-12)


@pytest.mark.parametrize("make", GRID_SURFACES)
def test_convex_runs_hold_the_minimum(make):
    """The runs the cell search settles before any solve (:meth:`RuledClosest._convex_runs`):
    for queries on, near and around the surface, the dense brute-force minimum of F over the
    whole domain (exact in t for each v) lies in the run [lo, hi] (or ties it), F sampled
    densely over the run has no negative second difference, and the search's result there is
    never farther than the brute force."""
    cvs, ku, kv, du, dv = make()
    rng = np.random.default_rng(23)
    q, _ = _queries(cvs, ku, kv, du, dv, rng, 600)
    lo_b, hi_b = cvs.reshape(-1, 3).min(0), cvs.reshape(-1, 3).max(0)
    q = np.concatenate([q, rng.uniform(lo_b - 0.6, hi_b + 0.6, size=(600, 3))])
    search, rows_cv, knots, degree = _search_of(make, q)
    everyone = np.arange(len(q))
    first, last, convex = search._convex_runs(everyone, search._mid_distance(everyone))
    pick = np.flatnonzero(convex)
    assert len(pick) >= 100                             # (on the collapsed lens ~200 of 1,200)
    lo, hi = search.cells.breaks[first[pick]], search.cells.breaks[last[pick] + 1]
    lo_d, hi_d = nb.knot_domain(knots, degree)
    vs = np.linspace(lo_d, hi_d, 8001)
    fv = _f_along(rows_cv, knots, degree, q[pick], vs)
    in_run = (vs[None] >= lo[:, None]) & (vs[None] <= hi[:, None])
    assert np.all(np.where(in_run, fv, np.inf).min(axis=1) <= fv.min(axis=1) + 1e-12)
    second = fv[:, 2:] - 2 * fv[:, 1:-1] + fv[:, :-2]
    inner = in_run[:, 2:] & in_run[:, :-2]
    assert np.all(second[inner] >= -1e-13 * (1.0 + fv[:, 1:-1][inner]))
    f = search.cell_search_all(everyone)[3]
    assert np.all(np.sqrt(f[pick]) <= _curve_brute(rows_cv, knots, degree, q[pick]) + 1e-12)
