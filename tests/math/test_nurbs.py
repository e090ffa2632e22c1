"""NURBS math: basis numbers from rigging-math.md, and every other result checked
against a second method (plain recursive Cox–de Boor, finite differences, dense
polylines, brute-force sampling)."""

import numpy as np
import pytest

from autorig.math import nurbs as nb
from autorig.math import nurbs_search as ns

CUBIC5 = [0, 0, 0, 1, 2, 2, 2]


# ---------------------------------------------------------------- reference helpers

def ref_basis(i, p, u, U):
    """Textbook Cox–de Boor, scalar and recursive (0/0 := 0), on the full knot vector."""
    if p == 0:
        return 1.0 if U[i] <= u < U[i + 1] else 0.0
    a = 0.0 if U[i + p] == U[i] else (u - U[i]) / (U[i + p] - U[i]) * ref_basis(i, p - 1, u, U)
    b = 0.0 if U[i + p + 1] == U[i + 1] else \
        (U[i + p + 1] - u) / (U[i + p + 1] - U[i + 1]) * ref_basis(i + 1, p - 1, u, U)
    return a + b


def dense_polyline_length(points):
    return np.linalg.norm(np.diff(points, axis=-2), axis=-1).sum(-1)


def random_knots(rng, n_cv, p):
    """Maya-form knots with clamped ends and random (possibly repeated) interior values."""
    inner = np.sort(np.round(rng.uniform(0, 3, n_cv - p - 1), 1))
    return np.concatenate([np.zeros(p), inner, np.full(p, 3.0)])


# ---------------------------------------------------------------- knots

def test_maya_knots_pad_to_textbook():
    assert nb.maya_knots_to_clamped([0, 0, 0, 1, 1, 1], 3).tolist() == [0, 0, 0, 0, 1, 1, 1, 1]
    assert nb.uniform_maya_knots(4, 3).tolist() == [0, 0, 0, 1, 1, 1]
    assert nb.uniform_maya_knots(4, 2).tolist() == [0, 0, 1, 2, 2]
    assert nb.uniform_maya_knots(5, 3).tolist() == CUBIC5
    assert nb.uniform_maya_knots(2, 1).tolist() == [0, 1]
    assert nb.knot_domain(CUBIC5, 3) == (0.0, 2.0)
    assert nb.span_count(CUBIC5, 3) == 2
    assert nb.span_count([0, 0, 1, 1, 1, 2, 2], 2) == 2  # a double interior knot is one break


def test_bad_knots_raise():
    with pytest.raises(ValueError):
        nb.basis_functions(0.5, [0, 0, 1], 3)
    with pytest.raises(ValueError):
        nb.curve_point(np.zeros((4, 3)), CUBIC5, 3, 0.5)
    with pytest.raises(ValueError):
        nb.basis_functions(0.5, [0, 0, 0, 2, 1, 1, 1], 3)


# ---------------------------------------------------------------- basis

def test_basis_numbers_from_rigging_math():
    np.testing.assert_allclose(nb.basis_functions(0.5, [0, 0, 0, 1, 1, 1], 3),
                               [1 / 8, 3 / 8, 3 / 8, 1 / 8], atol=1e-15)
    np.testing.assert_allclose(nb.basis_functions(1.0, CUBIC5, 3), [0, 0.25, 0.5, 0.25, 0], atol=1e-15)
    np.testing.assert_allclose(nb.basis_functions(0.5, CUBIC5, 3),
                               [0.125, 0.59375, 0.25, 0.03125, 0], atol=1e-15)


def test_basis_at_domain_end_uses_last_span():
    np.testing.assert_allclose(nb.basis_functions(2.0, CUBIC5, 3), [0, 0, 0, 0, 1])
    np.testing.assert_allclose(nb.basis_functions(0.0, CUBIC5, 3), [1, 0, 0, 0, 0])
    # Outside the domain the parameter is clamped.
    np.testing.assert_allclose(nb.basis_functions(7.0, CUBIC5, 3), [0, 0, 0, 0, 1])


@pytest.mark.parametrize("p", [1, 2, 3, 4])
def test_basis_matches_recursive_cox_de_boor_and_sums_to_one(p):
    rng = np.random.default_rng(p)
    n_cv = p + 5
    knots = random_knots(rng, n_cv, p)
    full = nb.maya_knots_to_clamped(knots, p)
    us = np.concatenate([rng.uniform(0, 3, 40), knots])
    got = nb.basis_functions(us, knots, p)
    assert got.shape == (len(us), n_cv)
    np.testing.assert_allclose(got.sum(-1), 1.0, atol=1e-13)
    assert (got >= -1e-15).all()
    for row, u in zip(got, us):
        if u >= 3.0:
            continue  # the half-open recursion is 0 at u_max; tested separately above
        expect = [ref_basis(i, p, u, full) for i in range(n_cv)]
        np.testing.assert_allclose(row, expect, atol=1e-13)


def test_basis_derivatives_match_finite_differences():
    rng = np.random.default_rng(3)
    knots = random_knots(rng, 8, 3)
    u = rng.uniform(0.05, 2.95, 30)
    h = 1e-6
    d = nb.basis_function_derivatives(u, knots, 3, order=2)
    fd1 = (nb.basis_functions(u + h, knots, 3) - nb.basis_functions(u - h, knots, 3)) / (2 * h)
    np.testing.assert_allclose(d[1], fd1, atol=2e-5)
    fd2 = (nb.basis_function_derivatives(u + h, knots, 3, 1)[1]
           - nb.basis_function_derivatives(u - h, knots, 3, 1)[1]) / (2 * h)
    np.testing.assert_allclose(d[2], fd2, atol=2e-4)
    np.testing.assert_allclose(d[1].sum(-1), 0.0, atol=1e-10)  # derivative of 1


# ---------------------------------------------------------------- curves

@pytest.mark.parametrize("p", [1, 2, 3, 4])
def test_span_polynomial_evaluation_equals_cox_de_boor(p):
    """The fast per-span polynomial path against the dense recursion, constant and batched."""
    rng = np.random.default_rng(10 + p)
    n_cv = p + 6
    knots = random_knots(rng, n_cv, p)
    cvs = rng.normal(size=(n_cv, 3))
    u = np.concatenate([rng.uniform(0, 3, 50), knots])
    expect = nb.basis_functions(u, knots, p) @ cvs
    np.testing.assert_allclose(nb.curve_point(cvs, knots, p, u), expect, atol=1e-12)
    d = nb.basis_function_derivatives(u, knots, p, 2)
    np.testing.assert_allclose(nb.curve_derivatives(cvs, knots, p, u, 2)[1:], d[1:] @ cvs, atol=1e-9)
    frames = cvs + rng.normal(size=(len(u), n_cv, 3))
    np.testing.assert_allclose(nb.curve_point(frames, knots, p, u),
                               np.einsum("fn,fnd->fd", nb.basis_functions(u, knots, p), frames), atol=1e-12)


def wavy_curve():
    cvs = np.array([[0, 0, 0], [1, 2, 0], [3, -1, 0.5], [4, 3, 1], [6, 0, 0], [7, 1, -1.0]])
    return cvs, nb.uniform_maya_knots(6, 3)


def test_degree1_curve_is_the_polyline():
    cvs = np.array([[0, 0, 0], [1, 0, 0], [1, 2, 0.0]])
    knots = nb.uniform_maya_knots(3, 1)
    np.testing.assert_allclose(nb.curve_point(cvs, knots, 1, [0, 0.5, 1, 1.5, 2]),
                               [[0, 0, 0], [0.5, 0, 0], [1, 0, 0], [1, 1, 0], [1, 2, 0]])
    np.testing.assert_allclose(nb.arc_length(cvs, knots, 1), 3.0)


def test_curve_derivatives_match_finite_differences():
    cvs, knots = wavy_curve()
    u = np.linspace(0.01, 2.99, 37)
    h = 1e-6
    d = nb.curve_derivatives(cvs, knots, 3, u, order=2)
    fd1 = (nb.curve_point(cvs, knots, 3, u + h) - nb.curve_point(cvs, knots, 3, u - h)) / (2 * h)
    fd2 = (nb.curve_derivative(cvs, knots, 3, u + h) - nb.curve_derivative(cvs, knots, 3, u - h)) / (2 * h)
    np.testing.assert_allclose(d[1], fd1, atol=1e-6)
    np.testing.assert_allclose(d[2], fd2, atol=1e-5)
    t = nb.curve_tangent(cvs, knots, 3, u)
    np.testing.assert_allclose(t, fd1 / np.linalg.norm(fd1, axis=-1, keepdims=True), atol=1e-7)


def test_end_tangents_point_along_end_legs():
    cvs, knots = wavy_curve()
    t = nb.curve_tangent(cvs, knots, 3, [0.0, 3.0])
    legs = np.array([cvs[1] - cvs[0], cvs[-1] - cvs[-2]])
    np.testing.assert_allclose(t, legs / np.linalg.norm(legs, axis=-1, keepdims=True), atol=1e-12)


def quarter_circle():
    """Exact rational quadratic quarter of the unit circle."""
    cvs = np.array([[1, 0, 0], [1, 1, 0], [0, 1, 0.0]])
    return cvs, [0, 0, 1, 1], np.array([1.0, np.sqrt(0.5), 1.0])


def test_rational_quarter_circle_is_exact():
    cvs, knots, w = quarter_circle()
    u = np.linspace(0, 1, 21)
    pts = nb.curve_point(cvs, knots, 2, u, weights=w)
    np.testing.assert_allclose(np.linalg.norm(pts, axis=-1), 1.0, atol=1e-14)
    d = nb.curve_derivatives(cvs, knots, 2, u, order=2, weights=w)
    h = 1e-6
    fd = (nb.curve_point(cvs, knots, 2, u[1:-1] + h, weights=w)
          - nb.curve_point(cvs, knots, 2, u[1:-1] - h, weights=w)) / (2 * h)
    np.testing.assert_allclose(d[1][1:-1], fd, atol=1e-7)
    fd2 = (nb.curve_derivative(cvs, knots, 2, u[1:-1] + h, weights=w)
           - nb.curve_derivative(cvs, knots, 2, u[1:-1] - h, weights=w)) / (2 * h)
    np.testing.assert_allclose(d[2][1:-1], fd2, atol=1e-5)
    np.testing.assert_allclose(np.sum(d[1] * pts, axis=-1), 0.0, atol=1e-12)  # tangent ⟂ radius
    np.testing.assert_allclose(nb.arc_length(cvs, knots, 2, weights=w), np.pi / 2, rtol=1e-9)


def test_frames_batch_equals_per_frame_evaluation():
    cvs, knots = wavy_curve()
    rng = np.random.default_rng(0)
    frames = cvs + rng.normal(scale=0.3, size=(7, *cvs.shape))
    u = rng.uniform(0, 3, 7)
    batched = nb.curve_derivatives(frames, knots, 3, u, order=2)
    assert batched.shape == (3, 7, 3)
    for f in range(7):
        np.testing.assert_allclose(batched[:, f], nb.curve_derivatives(frames[f], knots, 3, u[f], 2),
                                   atol=1e-14)
    # Constant cvs with animated u → frames come only from u.
    assert nb.curve_point(cvs, knots, 3, u).shape == (7, 3)
    assert nb.curve_point(cvs, knots, 3, 0.5).shape == (3,)


def test_periodic_curve_wraps_and_closes():
    p, n = 3, 8
    knots = nb.uniform_maya_knots(n, p, "periodic")
    angles = np.linspace(0, 2 * np.pi, n - p, endpoint=False)
    ring = np.stack([np.cos(angles), np.sin(angles), np.zeros_like(angles)], -1)
    cvs = np.concatenate([ring, ring[:p]])   # Maya repeats the first p CVs
    lo, hi = nb.knot_domain(knots, p)
    a, b = nb.curve_point(cvs, knots, p, [lo, hi], periodic=True)
    np.testing.assert_allclose(a, b, atol=1e-14)
    np.testing.assert_allclose(nb.curve_derivative(cvs, knots, p, lo, periodic=True),
                               nb.curve_derivative(cvs, knots, p, hi, periodic=True), atol=1e-12)
    np.testing.assert_allclose(nb.curve_point(cvs, knots, p, lo + 0.3, periodic=True),
                               nb.curve_point(cvs, knots, p, hi + 0.3, periodic=True), atol=1e-14)


# ---------------------------------------------------------------- arc length

def test_arc_length_of_straight_line_with_uneven_parameterisation():
    cvs = np.array([[0, 0, 0], [0.2, 0, 0], [3, 0, 0], [3.5, 0, 0], [4, 0, 0.0]])  # uneven speed
    knots = nb.uniform_maya_knots(5, 3)
    np.testing.assert_allclose(nb.arc_length(cvs, knots, 3), 4.0, rtol=1e-12)
    table = nb.arc_length_table(cvs, knots, 3)
    f = np.linspace(0, 1, 41)
    x = nb.curve_point(cvs, knots, 3, nb.u_at_fraction(table, f))[:, 0]
    np.testing.assert_allclose(x, 4.0 * f, atol=1e-7)


def test_arc_length_of_circle_approximation_vs_dense_polyline():
    cvs, knots = wavy_curve()
    dense = nb.curve_point(cvs, knots, 3, np.linspace(0, 3, 300001))
    ref = dense_polyline_length(dense)
    np.testing.assert_allclose(nb.arc_length(cvs, knots, 3), ref, rtol=1e-8)
    # An 8-CV periodic cubic "circle" of radius 2.
    p, n = 3, 11
    knots = nb.uniform_maya_knots(n, p, "periodic")
    ang = np.linspace(0, 2 * np.pi, n - p, endpoint=False)
    ring = 2 * np.stack([np.cos(ang), np.sin(ang), np.zeros_like(ang)], -1)
    cvs = np.concatenate([ring, ring[:p]])
    lo, hi = nb.knot_domain(knots, p)
    ref = dense_polyline_length(nb.curve_point(cvs, knots, p, np.linspace(lo, hi, 200001)))
    got = nb.arc_length(cvs, knots, p)
    np.testing.assert_allclose(got, ref, rtol=1e-8)
    assert abs(got - 4 * np.pi) / (4 * np.pi) < 0.1   # and it is roughly a circle


def polyline_u_at_fraction(cvs, knots, degree, f, n=200001):
    lo, hi = nb.knot_domain(knots, degree)
    us = np.linspace(lo, hi, n)
    pts = nb.curve_point(cvs, knots, degree, us)
    s = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=-1))])
    return np.interp(f * s[-1], s, us)


def test_u_at_fraction_vs_dense_polyline_batched():
    cvs, knots = wavy_curve()
    pulled = cvs.copy()
    pulled[-1] += [4, 1, 0]
    frames = np.stack([cvs, cvs * [1, 2, 1], pulled])
    table = nb.arc_length_table(frames, knots, 3, samples_per_span=4)   # coarse, as for animated curves
    assert table.s.shape == (3, 3 * 4 + 1)
    f = np.array([0.3, 0.5, 0.99])                 # one fraction per frame
    coarse = nb.u_at_fraction(table, f)            # table-accurate only
    u = nb.u_at_fraction(table, f, exact_steps=2)  # polished on the curve itself
    for k in range(3):
        np.testing.assert_allclose(u[k], polyline_u_at_fraction(frames[k], knots, 3, f[k]), atol=1e-6)
    ref = [polyline_u_at_fraction(frames[k], knots, 3, f[k]) for k in range(3)]
    assert np.abs(coarse - ref).max() > 1e-6        # the exact steps matter here
    many = nb.u_at_fraction(table, np.linspace(0, 1, 5)[:, None])   # (5, 1) × (3,) → (5, 3)
    assert many.shape == (5, 3)
    np.testing.assert_allclose(many[0], 0.0)
    np.testing.assert_allclose(many[-1], 3.0)
    np.testing.assert_allclose(nb.arc_length_at_u(table, u) / table.length, f, atol=1e-3)  # coarse Hermite


def test_u_at_fraction_is_accurate_everywhere_on_a_wavy_curve():
    cvs, knots = wavy_curve()
    table = nb.arc_length_table(cvs, knots, 3, samples_per_span=32)
    f = np.linspace(0, 1, 501)
    np.testing.assert_allclose(nb.u_at_fraction(table, f), polyline_u_at_fraction(cvs, knots, 3, f),
                               atol=1e-6)


# ---------------------------------------------------------------- degenerate input

def test_zero_length_and_coincident_cvs_give_no_nan():
    knots = nb.uniform_maya_knots(5, 3)
    point = np.tile([[1.0, 2.0, 3.0]], (5, 1))
    table = nb.arc_length_table(point, knots, 3)
    assert abs(table.length) < 1e-12
    u = nb.u_at_fraction(table, np.array([0.0, 0.5, 1.0]))
    assert np.isfinite(u).all()
    np.testing.assert_allclose(nb.curve_point(point, knots, 3, u), np.tile([1, 2, 3.0], (3, 1)))
    assert np.isfinite(nb.curve_tangent(point, knots, 3, u)).all()
    uu, pos, dist = nb.closest_point_on_curve(point, knots, 3, np.array([[0, 0, 0], [1, 2, 3.0]]))
    assert np.isfinite(uu).all() and np.isfinite(pos).all()
    np.testing.assert_allclose(dist, [np.sqrt(14), 0.0], atol=1e-12)
    # Doubled CVs at the start: C'(0) = 0, but the tangent is still the direction of travel.
    cvs = np.array([[0, 0, 0], [0, 0, 0], [1, 0, 0], [2, 1, 0], [3, 1, 0.0]])
    t = nb.curve_tangent(cvs, knots, 3, 0.0)
    assert np.isfinite(t).all() and t[0] > 0.9


# ---------------------------------------------------------------- closest point

def test_closest_point_on_curve_vs_brute_force():
    cvs, knots = wavy_curve()
    rng = np.random.default_rng(5)
    q = rng.uniform([-1, -2, -2], [8, 4, 2], size=(200, 3))
    u, pos, dist = nb.closest_point_on_curve(cvs, knots, 3, q)
    dense_u = np.linspace(0, 3, 60001)
    dense = nb.curve_point(cvs, knots, 3, dense_u)
    brute = np.sqrt(((q[:, None, :] - dense[None]) ** 2).sum(-1)).min(1)
    np.testing.assert_allclose(dist, brute, atol=1e-6)
    assert (dist <= brute + 1e-12).all()
    np.testing.assert_allclose(pos, nb.curve_point(cvs, knots, 3, u), atol=1e-14)
    # Frames of cvs with one query each.
    frames = np.stack([cvs, cvs + [0, 0, 1]])
    u2, pos2, _ = nb.closest_point_on_curve(frames, knots, 3, np.array([[3, 0, 0], [3, 0, 1.0]]))
    np.testing.assert_allclose(u2[0], u2[1], atol=1e-9)
    np.testing.assert_allclose(pos2[1] - pos2[0], [0, 0, 1], atol=1e-9)


# ---------------------------------------------------------------- surfaces

def ribbon():
    """Degree 1 × 3 ribbon (2 rows of 6 CVs), bent in space."""
    x = np.linspace(0, 5, 6)
    spine = np.stack([x, np.sin(x), 0.3 * x ** 1.5], -1)
    side = np.array([0, 0, 0.5])
    cvs = np.stack([spine - side + [0, 0.2 * np.cos(x[0]), 0], spine + side])
    return cvs, nb.uniform_maya_knots(2, 1), nb.uniform_maya_knots(6, 3)


def test_surface_point_is_tensor_product_of_curve_bases():
    cvs, ku, kv = ribbon()
    u, v = np.array([0.0, 0.25, 1.0, 0.7]), np.array([0.0, 1.3, 3.0, 2.2])
    expect = np.einsum("ki,kj,ijd->kd", nb.basis_functions(u, ku, 1), nb.basis_functions(v, kv, 3), cvs)
    np.testing.assert_allclose(nb.surface_point(cvs, ku, kv, 1, 3, u, v), expect, atol=1e-14)
    # u = 0 is the first CV row's curve.
    np.testing.assert_allclose(nb.surface_point(cvs, ku, kv, 1, 3, 0.0, v),
                               nb.curve_point(cvs[0], kv, 3, v), atol=1e-14)


def test_surface_partials_and_normal_vs_finite_differences():
    cvs, ku, kv = ribbon()
    rng = np.random.default_rng(2)
    u, v = rng.uniform(0.01, 0.99, 25), rng.uniform(0.01, 2.99, 25)
    h = 1e-6
    d = nb.surface_derivatives(cvs, ku, kv, 1, 3, u, v, order=2)
    S = lambda uu, vv: nb.surface_point(cvs, ku, kv, 1, 3, uu, vv)  # noqa: E731
    su = (S(u + h, v) - S(u - h, v)) / (2 * h)
    sv = (S(u, v + h) - S(u, v - h)) / (2 * h)
    np.testing.assert_allclose(d[1, 0], su, atol=1e-6)
    np.testing.assert_allclose(d[0, 1], sv, atol=1e-6)
    Sv = lambda uu, vv: nb.surface_derivatives(cvs, ku, kv, 1, 3, uu, vv)[0, 1]  # noqa: E731
    np.testing.assert_allclose(d[1, 1], (Sv(u + h, v) - Sv(u - h, v)) / (2 * h), atol=1e-5)
    np.testing.assert_allclose(d[0, 2], (Sv(u, v + h) - Sv(u, v - h)) / (2 * h), atol=1e-5)
    n = nb.surface_normal(cvs, ku, kv, 1, 3, u, v)
    fdn = np.cross(su, sv)
    np.testing.assert_allclose(n, fdn / np.linalg.norm(fdn, axis=-1, keepdims=True), atol=1e-7)


def test_flat_patch_normal_and_collapsed_surface():
    ku = kv = nb.uniform_maya_knots(2, 1)
    cvs = np.array([[[0, 0, 0], [0, 1, 0]], [[1, 0, 0], [1, 1, 0.0]]])   # u along x, v along y
    np.testing.assert_allclose(nb.surface_normal(cvs, ku, kv, 1, 1, 0.3, 0.6), [0, 0, 1])
    collapsed = np.zeros((2, 2, 3))
    assert np.isfinite(nb.surface_normal(collapsed, ku, kv, 1, 1, 0.3, 0.6)).all()
    # One collapsed edge (a triangle-like patch): the normal there is still the plane's.
    tri = np.array([[[0, 0, 0], [0, 0, 0]], [[1, 0, 0], [1, 1, 0.0]]])
    np.testing.assert_allclose(nb.surface_normal(tri, ku, kv, 1, 1, 0.0, 0.5), [0, 0, 1], atol=1e-9)


def test_rational_surface_cylinder_patch():
    """Quarter circle swept along z: every point is at radius 1, partials match FD."""
    circ, kq, w = quarter_circle()
    cvs = np.stack([circ, circ + [0, 0, 2]], axis=1)        # (3, 2, 3): u around, v along z
    weights = np.stack([w, w], axis=1)
    kz = nb.uniform_maya_knots(2, 1)
    u, v = np.linspace(0, 1, 9), np.linspace(0, 1, 9)
    p = nb.surface_point(cvs, kq, kz, 2, 1, u, v, weights=weights)
    np.testing.assert_allclose(np.linalg.norm(p[:, :2], axis=-1), 1.0, atol=1e-14)
    np.testing.assert_allclose(p[:, 2], 2 * v, atol=1e-14)
    d = nb.surface_derivatives(cvs, kq, kz, 2, 1, u[1:-1], v[1:-1], 1, weights=weights)
    h = 1e-6
    fd = (nb.surface_point(cvs, kq, kz, 2, 1, u[1:-1] + h, v[1:-1], weights=weights)
          - nb.surface_point(cvs, kq, kz, 2, 1, u[1:-1] - h, v[1:-1], weights=weights)) / (2 * h)
    np.testing.assert_allclose(d[1, 0], fd, atol=1e-7)
    n = nb.surface_normal(cvs, kq, kz, 2, 1, u, v, weights=weights)
    np.testing.assert_allclose(np.abs(np.sum(n[:, :2] * p[:, :2], -1)), 1.0, atol=1e-12)  # radial


def test_closest_point_on_surface_vs_brute_force():
    cvs, ku, kv = ribbon()
    rng = np.random.default_rng(9)
    q = rng.uniform([-1, -2, -1], [6, 2, 4], size=(100, 3))
    u, v, pos, dist = nb.closest_point_on_surface(cvs, ku, kv, 1, 3, q)
    gu, gv = np.meshgrid(np.linspace(0, 1, 201), np.linspace(0, 3, 1201), indexing="ij")
    grid = nb.surface_point(cvs, ku, kv, 1, 3, gu.ravel(), gv.ravel())
    brute = np.sqrt(((q[:, None, :] - grid[None]) ** 2).sum(-1)).min(1)
    assert (dist <= brute + 1e-9).all()
    np.testing.assert_allclose(dist, brute, atol=2e-3)   # grid spacing bounds the brute force
    np.testing.assert_allclose(pos, nb.surface_point(cvs, ku, kv, 1, 3, u, v), atol=1e-14)
    # Interior solutions are true minima: the residual is perpendicular to both partials.
    d = nb.surface_derivatives(cvs, ku, kv, 1, 3, u, v)
    inside = (u > 1e-9) & (u < 1 - 1e-9) & (v > 1e-9) & (v < 3 - 1e-9)
    r = pos - q
    assert inside.sum() > 10
    np.testing.assert_allclose(np.sum(r * d[1, 0], -1)[inside], 0, atol=1e-8)
    np.testing.assert_allclose(np.sum(r * d[0, 1], -1)[inside], 0, atol=1e-8)


def test_closest_point_on_animated_surface_equals_per_frame_solves():
    cvs, ku, kv = ribbon()
    rng = np.random.default_rng(12)
    frames = cvs + rng.normal(scale=0.2, size=(6, 1, 6, 3))
    q = rng.uniform([-1, -2, -1], [6, 2, 4], size=(6, 3))
    u, v, pos, dist = nb.closest_point_on_surface(frames, ku, kv, 1, 3, q)
    assert u.shape == (6,) and pos.shape == (6, 3)
    for f in range(6):
        uf, vf, pf, df = nb.closest_point_on_surface(frames[f], ku, kv, 1, 3, q[f])
        np.testing.assert_allclose(df, dist[f], atol=1e-9)
        np.testing.assert_allclose(pf, pos[f], atol=1e-6)


# ---------------------------------------------------------------- closest point: global search, warm starts

def _dense_distance(cvs, ku, kv, du, dv, q, n=241):
    """Brute force: distance from each query (m, 3) to a dense parameter grid (an upper
    bound on the true distance, within ~grid spacing² of it near a smooth minimum)."""
    (ulo, uhi), (vlo, vhi) = nb.knot_domain(ku, du), nb.knot_domain(kv, dv)
    gu, gv = np.meshgrid(np.linspace(ulo, uhi, n), np.linspace(vlo, vhi, n), indexing="ij")
    p = nb.surface_point(cvs, ku, kv, du, dv, gu.ravel(), gv.ravel())
    d2 = np.sum(p * p, -1)[None] - 2 * q @ p.T + np.sum(q * q, -1)[:, None]
    return np.sqrt(np.maximum(d2.min(-1), 0.0))


def _adversarial_surfaces():
    """Surfaces where a single Newton start from the nearest sample finds a local minimum."""
    out = []
    # a U-shaped trough (half tube): queries near its axis are almost equidistant from everything
    ang = np.linspace(-0.1, np.pi + 0.1, 7)
    x = np.linspace(0, 3, 4)
    cvs = np.stack(np.broadcast_arrays(x[:, None], np.cos(ang)[None], -np.sin(ang)[None]), -1)
    out.append(cvs)
    # a sheet folded back on itself (two layers 0.4 apart joined by a tight bend)
    t = np.linspace(0, 1, 8)
    fold = np.stack([np.r_[2 - 2 * t[:4], 2 * t[:4]], np.zeros(8), np.r_[np.zeros(4), 0.4 * np.ones(4)]], -1)
    fold[3, 0], fold[4, 0] = -0.3, -0.3
    out.append(np.stack([fold + [0, y, 0] for y in np.linspace(0, 2, 4)]))
    # strongly bumpy random patches
    rng = np.random.default_rng(3)
    for _ in range(4):
        gx, gy = np.meshgrid(np.linspace(0, 4, 6), np.linspace(0, 4, 6), indexing="ij")
        out.append(np.stack([gx, gy, rng.normal(size=(6, 6)) * 0.8], -1))
    return out


def test_closest_point_on_surface_finds_the_global_minimum_on_adversarial_surfaces():
    rng = np.random.default_rng(5)
    for cvs in _adversarial_surfaces():
        ku, kv = nb.uniform_maya_knots(cvs.shape[0], 3), nb.uniform_maya_knots(cvs.shape[1], 3)
        lo, hi = cvs.reshape(-1, 3).min(0), cvs.reshape(-1, 3).max(0)
        q = rng.uniform(lo - 0.5, hi + 0.5, size=(400, 3))
        u, v, pos, dist = nb.closest_point_on_surface(cvs, ku, kv, 3, 3, q)
        brute = _dense_distance(cvs, ku, kv, 3, 3, q)
        assert np.all(dist <= brute + 1e-9)                       # never a worse (local) minimum
        np.testing.assert_allclose(pos, nb.surface_point(cvs, ku, kv, 3, 3, u, v), atol=1e-12)
        np.testing.assert_allclose(dist, np.linalg.norm(pos - q, axis=-1), atol=1e-12)


def test_closest_point_on_surface_random_surfaces_vs_brute_force():
    rng = np.random.default_rng(11)
    for _ in range(6):
        nu, nv = rng.integers(4, 7, 2)
        gx, gy = np.meshgrid(np.linspace(0, 3, nu), np.linspace(0, 3, nv), indexing="ij")
        cvs = np.stack([gx, gy, np.zeros_like(gx)], -1) + rng.normal(scale=0.3, size=(nu, nv, 3))
        ku, kv = nb.uniform_maya_knots(nu, 3), nb.uniform_maya_knots(nv, 2)
        q = rng.uniform([-1, -1, -1.5], [4, 4, 1.5], size=(300, 3))
        _, _, _, dist = nb.closest_point_on_surface(cvs, ku, kv, 3, 2, q)
        assert np.all(dist <= _dense_distance(cvs, ku, kv, 3, 2, q) + 1e-9)


def test_bezier_cell_bounds_are_lower_bounds():
    """Every cell's box and half-space bound lies below the distance to any point of the cell."""
    rng = np.random.default_rng(8)
    cvs = rng.normal(size=(5, 6, 3))
    ku, kv = nb.uniform_maya_knots(5, 3), nb.uniform_maya_knots(6, 2)
    q = rng.normal(scale=2, size=(30, 3))
    s = ns.SurfaceSearch(cvs, None, q, ku, kv, 3, 2, False, False, 4, 20)
    anchor = nb.surface_point(cvs, ku, kv, 3, 2, rng.uniform(0, 2, 30), rng.uniform(0, 4, 30))
    lb = s.lower_bounds(np.arange(30), anchor)                       # (30, C)
    nv = len(s.bv) - 1
    for c in range(lb.shape[1]):
        iu, iv = divmod(c, nv)
        gu, gv = np.meshgrid(np.linspace(s.bu[iu], s.bu[iu + 1], 9), np.linspace(s.bv[iv], s.bv[iv + 1], 9))
        p = nb.surface_point(cvs, ku, kv, 3, 2, gu.ravel(), gv.ravel())
        d = np.linalg.norm(p[None] - q[:, None], axis=-1).min(1)
        assert np.all(lb[:, c] <= d + 1e-12)


def test_warm_started_closest_point_equals_the_global_search():
    cvs, ku, kv = ribbon()
    rng = np.random.default_rng(13)
    frames = cvs + rng.normal(scale=0.15, size=(200, 1, 6, 3)) * np.linspace(0, 1, 6)[:, None]
    u0, v0 = rng.uniform(0, 1, 200), rng.uniform(0, 3, 200)
    on = nb.surface_point(frames, ku, kv, 1, 3, u0, v0)
    off = on + rng.normal(scale=0.3, size=on.shape)
    for q, guess in ((on, (u0 + 0.05, v0 - 0.1)), (off, (u0, v0)),
                     (off, (rng.uniform(0, 1, 200), rng.uniform(0, 3, 200)))):   # good and bad guesses
        _, _, _, d_full = nb.closest_point_on_surface(frames, ku, kv, 1, 3, q)
        u, v, pos, d_warm = nb.closest_point_on_surface(frames, ku, kv, 1, 3, q, guess=guess)
        assert np.all(d_warm <= d_full + 1e-9)
        np.testing.assert_allclose(d_warm, d_full, atol=1e-9)
        np.testing.assert_allclose(pos, nb.surface_point(frames, ku, kv, 1, 3, u, v), atol=1e-12)
    # on the surface the warm result is the point itself
    u, v, pos, d = nb.closest_point_on_surface(frames, ku, kv, 1, 3, on, guess=(u0 + 0.05, v0 - 0.1))
    np.testing.assert_allclose(d, 0.0, atol=1e-9)
    np.testing.assert_allclose(pos, on, atol=1e-9)
    # a guess trapped in a local minimum of a folded surface still gives the global answer
    cvs = _adversarial_surfaces()[1]
    ku, kv = nb.uniform_maya_knots(cvs.shape[0], 3), nb.uniform_maya_knots(cvs.shape[1], 3)
    q = rng.uniform([-0.5, 0, -0.3], [2.2, 2, 0.7], size=(300, 3))
    _, _, _, d_full = nb.closest_point_on_surface(cvs, ku, kv, 3, 3, q)
    _, _, _, d_warm = nb.closest_point_on_surface(cvs, ku, kv, 3, 3, q, guess=(np.zeros(300), np.zeros(300)))
    assert np.all(d_warm <= _dense_distance(cvs, ku, kv, 3, 3, q) + 1e-9)
    np.testing.assert_allclose(d_warm, d_full, atol=1e-9)


def _bumpy_patches(seed, count=3, n=5, amplitude=0.3):
    """Random bumpy cubic patches over [0, n−1]², as a height field's CVs."""
    rng = np.random.default_rng(seed)
    gx, gy = np.meshgrid(np.linspace(0, n - 1, n), np.linspace(0, n - 1, n), indexing="ij")
    return [np.stack([gx, gy, rng.normal(size=(n, n)) * amplitude], -1) for _ in range(count)]


@pytest.mark.parametrize("height", [0.2, 0.5, 1.0, 2.0, -1.0])
def test_closest_point_on_surface_off_surface_queries_vs_brute_force(height):
    """Queries hovering at a height above (or below) bumpy patches — where the Bézier boxes are
    loose and the convexity and gradient-sign certificates prune cells — still get the global
    minimum, from the global search and from (good or poor) warm starts."""
    rng = np.random.default_rng(int(100 + 10 * height))
    for amplitude in (0.3, 0.8):
        for cvs in _bumpy_patches(int(20 * amplitude), 2, 5, amplitude):
            ku, kv = nb.uniform_maya_knots(5, 3), nb.uniform_maya_knots(5, 3)
            xy = rng.uniform(-0.3, 4.3, size=(300, 2))
            q = np.c_[xy, np.full(300, height)]
            brute = _dense_distance(cvs, ku, kv, 3, 3, q)
            u, v, pos, dist = nb.closest_point_on_surface(cvs, ku, kv, 3, 3, q)
            assert np.all(dist <= brute + 1e-9)
            np.testing.assert_allclose(dist, np.linalg.norm(pos - q, axis=-1), atol=1e-12)
            for guess in ((u + 0.1, v - 0.1), (np.zeros(300), np.full(300, 2.0))):
                _, _, _, d_warm = nb.closest_point_on_surface(cvs, ku, kv, 3, 3, q, guess=guess)
                assert np.all(d_warm <= brute + 1e-9)


def _cell_samples(s, c, n=13):
    """Dense parameters (n², ) over cell c of a SurfaceSearch."""
    iu, iv = divmod(c, len(s.bv) - 1)
    gu, gv = np.meshgrid(np.linspace(s.bu[iu], s.bu[iu + 1], n), np.linspace(s.bv[iv], s.bv[iv + 1], n),
                         indexing="ij")
    return gu.ravel(), gv.ravel()


def test_cell_certificates_hold_on_dense_samples():
    """Where the gradient-sign test rules a cell out, one gradient component keeps its sign on
    a dense sample of the cell; where the Hessian test says positive definite, the Hessian
    sampled densely over the cell is positive definite (both computed from
    ``surface_derivatives``, independently of the Bézier forms)."""
    rng = np.random.default_rng(21)
    cvs = _bumpy_patches(4, 1, 5, 0.6)[0]
    ku, kv = nb.uniform_maya_knots(5, 3), nb.uniform_maya_knots(5, 3)
    q = np.c_[rng.uniform(0, 4, (40, 2)), rng.uniform(-1.5, 1.5, 40)]
    s = ns.SurfaceSearch(cvs, None, q, ku, kv, 3, 3, False, False, 4, 20)
    s.boxes(np.arange(40))
    n_cells = (len(s.bu) - 1) * (len(s.bv) - 1)
    rows, cells = np.divmod(np.arange(40 * n_cells), n_cells)
    ruled_out = s._no_minimum_in_cell(rows, cells, q[rows])
    definite = s._hessian_positive(rows, cells, q[rows])
    assert 0 < ruled_out.mean() < 1 and 0 < definite.mean() < 1     # both tests decide both ways here
    edges = s._cell_edges()
    for k in np.flatnonzero(ruled_out | definite):
        uu, vv = _cell_samples(s, cells[k])
        sd = nb.surface_derivatives(cvs, ku, kv, 3, 3, uu, vv, 2)
        r = sd[0, 0] - q[rows[k]]
        g_u, g_v = np.sum(sd[1, 0] * r, -1), np.sum(sd[0, 1] * r, -1)
        if ruled_out[k]:
            lo_u, hi_u, lo_v, hi_v = (e[cells[k]] for e in edges)
            assert ((np.all(g_u > 0) and not lo_u) or (np.all(g_u < 0) and not hi_u)
                    or (np.all(g_v > 0) and not lo_v) or (np.all(g_v < 0) and not hi_v))
        if definite[k]:
            a = np.sum(sd[1, 0] ** 2, -1) + np.sum(sd[2, 0] * r, -1)
            b = np.sum(sd[1, 0] * sd[0, 1], -1) + np.sum(sd[1, 1] * r, -1)
            c = np.sum(sd[0, 1] ** 2, -1) + np.sum(sd[0, 2] * r, -1)
            assert np.all(a > 0) and np.all(a * c - b * b > 0)


# ---------------------------------------------------------------- batched arc length (speed pass)

def _animated_curves(rng, frames, n, degree, knots=None, scale=0.4):
    """(frames, n, 3) wiggly control points around a line, and Maya-form knots."""
    base = np.c_[np.arange(n, dtype=float), np.zeros(n), np.zeros(n)]
    cvs = base + rng.normal(scale=scale, size=(frames, n, 3))
    return cvs, (nb.uniform_maya_knots(n, degree) if knots is None else np.asarray(knots, float))


@pytest.mark.parametrize("degree, knots", [(1, None), (2, None), (3, None), (5, None),
                                           (2, [0, 0, 1, 1, 2, 3, 4, 4]),        # C0 break at u = 1
                                           (3, [0, 0, 0, 1, 1, 1, 2, 3, 3, 3])])  # C0 break at u = 1
def test_batched_arc_length_table_matches_frame_by_frame(degree, knots):
    """An animated curve's table (per-span |C'|² polynomials over all frames) equals the
    tables of its frames built one by one (basis-matrix path); at a cusp too."""
    rng = np.random.default_rng(7)
    n = len(knots) - degree + 1 if knots is not None else 7
    cvs, kn = _animated_curves(rng, 80, n, degree, knots)
    # A cusp: three coincident CVs make C' vanish inside the curve (the cancellation fallback).
    cvs[3, 2:5] = cvs[3, 3]
    table = nb.arc_length_table(cvs, kn, degree, 4)
    assert table.derivative_planes is not None          # took the polynomial path
    for f in (0, 3, 41, 79):
        one = nb.arc_length_table(cvs[f], kn, degree, 4)
        np.testing.assert_allclose(table.s[f], one.s, rtol=0, atol=1e-12)
        np.testing.assert_allclose(table.speed[f], one.speed, rtol=0, atol=1e-12)
    # The cusp frame's |C'| at the samples by forward differences of positions (a sample on a
    # break reads the span starting there, as the forward difference does).
    h = 1e-7
    u = table.u[1:-1]
    fd = np.linalg.norm(nb.curve_point(cvs[3], kn, degree, u + h) - nb.curve_point(cvs[3], kn, degree, u),
                        axis=-1) / h
    np.testing.assert_allclose(table.speed[3, 1:-1], fd, rtol=0, atol=1e-5)


@pytest.mark.parametrize("degree, knots, still", [(3, None, [0, 1, 2, 3, 4]), (3, None, [2, 3]),
                                                  (1, None, [0, 1, 2]), (2, None, [4, 5, 6]),
                                                  (3, [0, 0, 0, 1, 1, 1, 2, 3, 3, 3], [0, 1, 2, 3])])
def test_batched_arc_length_with_still_control_points_matches_frame_by_frame(degree, knots, still):
    """Spans whose control points stay put in every frame get their pieces and slopes once:
    the table and the total length equal those of each frame built alone (and the moving
    spans' cusp fallback still applies)."""
    rng = np.random.default_rng(8)
    n = len(knots) - degree + 1 if knots is not None else 7
    cvs, kn = _animated_curves(rng, 90, n, degree, knots)
    cvs[:, still] = cvs[0, still]
    moving = [i for i in range(n) if i not in still]
    cvs[5, moving] = cvs[5, moving[0]]                         # C' vanishes on the moving spans
    sp = nb._span_polys(nb._prepare(kn, degree))
    parked = [f for f in sp.first if all(f + j in still for j in range(degree + 1))]
    d_coef = nb._derivative_planes(nb._coordinate_planes(cvs), nb._prepare(kn, degree))
    assert parked == [] or nb._moving_spans(d_coef) is not None
    table = nb.arc_length_table(cvs, kn, degree, 4)
    length = nb.arc_length(cvs, kn, degree)
    for f in (0, 5, 44, 89):
        one = nb.arc_length_table(cvs[f], kn, degree, 4)
        np.testing.assert_allclose(table.s[f], one.s, rtol=0, atol=1e-12)
        np.testing.assert_allclose(table.speed[f], one.speed, rtol=0, atol=1e-12)
        np.testing.assert_allclose(length[f], nb.arc_length(cvs[f], kn, degree), rtol=1e-13)
        if f != 5:   # (a cusp: 16 Gauss–Legendre nodes per span are good to ~1e-5 only)
            uu = np.unique(np.r_[np.linspace(*nb.knot_domain(kn, degree), 200001), nb.span_breaks(kn, degree)])
            dense = nb.curve_point(cvs[f], kn, degree, uu)
            np.testing.assert_allclose(length[f], dense_polyline_length(dense), rtol=1e-8)


@pytest.mark.parametrize("degree", [1, 2, 3, 5])
def test_batched_fraction_inversion_matches_frame_by_frame(degree):
    """u_at_fraction with exact Newton steps on an animated table (per-frame span
    polynomials) equals the frame-by-frame inversion (basis evaluation), and the arc
    length up to the result, integrated densely, is the asked fraction of the length."""
    rng = np.random.default_rng(11)
    cvs, kn = _animated_curves(rng, 96, 7, degree)
    fraction = rng.uniform(0, 1, 96)
    fraction[:4] = [0.0, 1.0, 0.5, 0.25]
    table = nb.arc_length_table(cvs, kn, degree, 4)
    for steps in (1, 2):
        u = nb.u_at_fraction(table, fraction, steps)
        ref = [nb.u_at_fraction(nb.arc_length_table(cvs[f], kn, degree, 4), fraction[f], steps)
               for f in range(0, 96, 7)]
        np.testing.assert_allclose(u[::7], ref, rtol=0, atol=1e-12)
    lo, _ = nb.knot_domain(kn, degree)
    breaks = nb.span_breaks(kn, degree)
    for f in (0, 1, 2, 3, 50):
        uu = np.unique(np.r_[np.linspace(lo, u[f], 40001), breaks[breaks < u[f]]])
        part = dense_polyline_length(nb.curve_point(cvs[f], kn, degree, uu))
        assert abs(part - fraction[f] * table.length[f]) < 1e-6 * table.length[f]


@pytest.mark.parametrize("degree", [1, 2, 3])
def test_batched_fraction_inversion_near_a_cusp_matches_frame_by_frame(degree):
    """Frames whose |C'| vanishes inside the curve (coincident control points: the |C'|²
    span polynomials cancel there and the exact steps fall back to C' itself) and frames
    whose last control points stay put invert as each frame alone does."""
    rng = np.random.default_rng(12)
    cvs, kn = _animated_curves(rng, 80, 7, degree)
    cvs[:, :2] = cvs[0, :2]
    cvs[::3, 2:5] = cvs[::3, 3:4]                                # a cusp in every third frame
    table = nb.arc_length_table(cvs, kn, degree, 4)
    fraction = rng.uniform(0, 1, 80)
    at_cusp = nb.arc_length_at_u(table, np.full(80, 3.0 - degree / 2)) / table.length   # (the cusp for p = 2, 3)
    fraction[::3] = (at_cusp + rng.uniform(-2e-3, 2e-3, 80))[::3]
    u = nb.u_at_fraction(table, fraction, 1)
    for f in range(0, 80, 2):
        one = nb.u_at_fraction(nb.arc_length_table(cvs[f], kn, degree, 4), fraction[f], 1)
        np.testing.assert_allclose(u[f], one, rtol=0, atol=1e-12)


def test_batched_inversion_reads_the_next_span_at_a_break():
    """At a C0 break the exact step's |C'(u)| comes from the span starting at u, as a
    direct evaluation picks it: one step from the table's estimate equals the step
    written out with curve_derivative (3-point Gauss–Legendre from the piece start)."""
    rng = np.random.default_rng(3)
    cvs, kn = _animated_curves(rng, 70, 5, 2, [0, 0, 1, 1, 2, 2])      # degree 2, C0 break at u = 1
    table = nb.arc_length_table(cvs, kn, 2, 4)
    target = nb.arc_length_at_u(table, np.ones(70))                        # the break's arc length
    target[::2] = table.s[::2, 4] + 1e-3                                   # just after the break
    start = nb.u_at_arc_length(table, target, 0)
    assert np.any(start == 1.0)
    k = np.count_nonzero(table.s[:, 1:-1] <= target[:, None], axis=-1)
    u0, u1, s0 = table.u[k], table.u[k + 1], table.s[np.arange(70), k]
    x, w = np.polynomial.legendre.leggauss(3)
    nodes = np.c_[u0[:, None] + (start - u0)[:, None] * 0.5 * (x + 1), start]
    speed = np.linalg.norm(nb.curve_derivative(cvs[:, None], kn, 2, nodes, 1), axis=-1)
    s_u = s0 + speed[:, :3] @ (0.5 * w) * (start - u0)
    expected = np.clip(start - (s_u - target) / speed[:, 3], u0, u1)
    np.testing.assert_allclose(nb.u_at_arc_length(table, target, 1), expected, rtol=0, atol=1e-12)


@pytest.mark.parametrize("rational", [False, True])
def test_one_parameter_on_an_animated_curve_matches_frame_by_frame(rational):
    """A single (constant) parameter on animated control points (a constant basis row weighing
    CV planes) gives each frame's point and derivatives as evaluating that frame alone."""
    rng = np.random.default_rng(21)
    cvs, kn = _animated_curves(rng, 9, 6, 3)
    w = rng.uniform(0.5, 2.0, (9, 6)) if rational else None
    for u in (0.0, 1.7, 3.0):
        got = nb.curve_derivatives(cvs, kn, 3, u, 2, w)
        assert got.shape == (3, 9, 3)
        for f in (0, 4, 8):
            one = nb.curve_derivatives(cvs[f], kn, 3, np.array([u]), 2, None if w is None else w[f])[:, 0]
            np.testing.assert_allclose(got[:, f], one, rtol=0, atol=1e-12)


@pytest.mark.parametrize("rational", [False, True])
def test_surface_at_one_fixed_parameter_matches_the_general_evaluation(rational):
    """A constant surface queried along an isoparm (u or v a single value: the isoparm curve
    evaluated by span polynomials) gives the same partials as the general gather path
    (both parameters per query)."""
    rng = np.random.default_rng(22)
    cvs = rng.normal(size=(4, 6, 3))
    ku, kv = nb.uniform_maya_knots(4, 2), [0, 0, 0, 1, 1.5, 3, 3, 3]
    w = rng.uniform(0.5, 2.0, (4, 6)) if rational else None
    vs = np.r_[rng.uniform(0, 3, 20), 0.0, 1.0, 3.0]
    us = np.r_[rng.uniform(0, 2, 20), 0.0, 1.0, 2.0]
    for u0 in (0.0, 0.7, 2.0):
        got = nb.surface_derivatives(cvs, ku, kv, 2, 3, u0, vs, 2, w)
        ref = nb.surface_derivatives(cvs, ku, kv, 2, 3, np.full(vs.shape, u0), vs, 2, w)
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-10)
    for v0 in (0.0, 1.2, 3.0):
        got = nb.surface_derivatives(cvs, ku, kv, 2, 3, us, v0, 2, w)
        ref = nb.surface_derivatives(cvs, ku, kv, 2, 3, us, np.full(us.shape, v0), 2, w)
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-10)
    assert nb.surface_derivatives(cvs, ku, kv, 2, 3, 0.5, 0.5, 1, w).shape == (2, 2, 3)


@pytest.mark.parametrize("degree, knots", [(1, None), (2, None), (3, None), (5, None),
                                           (3, [0, 0, 0, 1, 1, 1, 2, 3, 3, 3])])  # C0 break at u = 1
def test_one_parameter_per_frame_by_span_polynomials_matches_frame_by_frame(degree, knots):
    """An animated curve evaluated at one parameter per frame (per-frame span polynomials,
    Horner on frames) gives each frame's point and derivatives as that frame alone (basis
    recursion), on breaks and domain ends too."""
    rng = np.random.default_rng(23)
    n = len(knots) - degree + 1 if knots is not None else 7
    cvs, kn = _animated_curves(rng, 90, n, degree, knots)
    lo, hi = nb.knot_domain(kn, degree)
    u = rng.uniform(lo - 0.2, hi + 0.2, 90)
    u[:3] = [lo, hi, 1.0]
    got = nb.curve_derivatives(cvs, kn, degree, u, 3)
    planes = nb.span_coefficient_planes(cvs, kn, degree)
    np.testing.assert_array_equal(nb.curve_derivatives(cvs, kn, degree, u, 3, span_planes=planes), got)
    for f in range(0, 90, 7):
        one = nb.basis_function_derivatives(np.clip(u[f], lo, hi), kn, degree, 3) @ cvs[f]   # Cox–de Boor
        np.testing.assert_allclose(got[:, f], one, rtol=1e-12, atol=1e-10)


def test_arc_length_table_from_span_planes_matches_the_control_points():
    """An animated table built from the curve's span polynomials (C' differentiated from C's
    per-frame coefficients) equals the one built from the control points, cusp included."""
    rng = np.random.default_rng(24)
    cvs, kn = _animated_curves(rng, 70, 7, 3)
    cvs[5, 2:5] = cvs[5, 3]                                      # C' vanishes inside the curve
    planes = nb.span_coefficient_planes(cvs, kn, 3)
    a = nb.arc_length_table(cvs, kn, 3, 4)
    b = nb.arc_length_table(cvs, kn, 3, 4, span_planes=planes)
    np.testing.assert_allclose(b.s, a.s, rtol=0, atol=1e-12)
    np.testing.assert_allclose(b.speed, a.speed, rtol=0, atol=1e-12)
    np.testing.assert_allclose(nb.u_at_fraction(b, np.linspace(0, 1, 70), 1),
                               nb.u_at_fraction(a, np.linspace(0, 1, 70), 1), rtol=0, atol=1e-12)


@pytest.mark.parametrize("frames", [None, 80])
def test_arc_length_table_across_a_derivative_jump_vs_dense_polyline(frames):
    """A C0 break (triple knot) where C' jumps: the table's cumulative length at every sample
    (the piece ending on the break integrates up to the left limit of |C'|) matches dense
    polylines, for a constant curve and an animated one (per-span |C'|² polynomials)."""
    rng = np.random.default_rng(25)
    kn = np.array([0, 0, 0, 1, 1, 1, 2, 3, 3, 3.0])
    cvs = np.array([[0, 0, 0], [1, 2, 0], [2, 0, 1], [3, 0, 0], [3, 3, 0], [5, 3, 1], [6, 0, 0], [7, 1, 0.0]])
    batch = cvs if frames is None else cvs + rng.normal(scale=0.2, size=(frames, 8, 3))
    table = nb.arc_length_table(batch, kn, 3, 4)
    for f in ((None,) if frames is None else (0, 41, 79)):
        one = batch if f is None else batch[f]
        d1 = nb.curve_derivative(one, kn, 3, np.array([1 - 1e-9, 1.0]))
        assert np.linalg.norm(d1[0] - d1[1]) > 1.0                   # C' really jumps at u = 1
        dense_u = np.unique(np.r_[np.linspace(0, 3, 150001), table.u])
        pts = nb.curve_point(one, kn, 3, dense_u)
        run = np.r_[0, np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=-1))]
        ref = run[np.searchsorted(dense_u, table.u)]
        got = table.s if f is None else table.s[f]
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-7 * ref[-1])


# ---------------------------------------------------------------- span-by-span arc length (animated curves)

def dense_arc_length(cvs, knots, degree, u, pieces=4000):
    """∫ |C'| from the domain start to each u (...,) of constant ``cvs``: 5-point
    Gauss–Legendre on ``pieces`` equal pieces of [lo, u], |C'| from the basis derivatives
    (independent of the per-span polynomials under test)."""
    lo, _ = nb.knot_domain(knots, degree)
    x, w = np.polynomial.legendre.leggauss(5)
    u = np.asarray(u, float)
    t = ((np.arange(pieces)[:, None] + 0.5 * (x + 1.0)) / pieces).ravel()        # (pieces·5,)
    nodes = lo + (u[..., None] - lo) * t
    speed = np.linalg.norm(nb.curve_derivative(cvs, knots, degree, nodes), axis=-1)
    return speed @ np.tile(w, pieces) / (2.0 * pieces) * (u - lo)


@pytest.mark.parametrize("degree, still", [(3, [0, 1, 2, 3, 4, 5]), (3, [0, 1, 2, 3]), (3, []), (2, [3, 4, 5, 6]),
                                           (1, [0, 1, 2]), (3, list(range(7)))])
def test_framed_arc_length_matches_dense_quadrature(degree, still):
    """FramedArcLength's total length and fraction inversion against a dense quadrature
    of |C'| frame by frame: on still spans (dense table) to ~1e-11 of the length, with
    moving ones (4-piece table, one exact Newton step) no worse than the per-frame table
    path (u_at_fraction(arc_length_table(…, 4), …, exact_steps=1), the previous method)."""
    rng = np.random.default_rng(40 + degree + len(still))
    F, n = 24, 7
    cvs, kn = _animated_curves(rng, F, n, degree, scale=0.5)
    cvs[:, still] = cvs[0, still]
    f = np.concatenate([[0.0, 1.0], rng.uniform(0, 1, F - 2)])
    framed = nb.FramedArcLength(cvs, kn, degree)
    u = framed.u_at_fraction(f)
    table = nb.arc_length_table(cvs, kn, degree, 4)               # the per-frame table path
    table_u = nb.u_at_fraction(table, f, exact_steps=1)
    lo, hi = nb.knot_domain(kn, degree)
    L = np.array([dense_arc_length(cvs[k], kn, degree, hi) for k in range(F)])
    # worst cases over the frames: the table's, or better
    assert np.max(np.abs(framed.length - L) / L) <= np.max(np.abs(table.length - L) / L) * 1.01 + 1e-12
    err = np.array([dense_arc_length(cvs[k], kn, degree, u[k]) for k in range(F)]) / L - f
    table_err = np.array([dense_arc_length(cvs[k], kn, degree, table_u[k]) for k in range(F)]) / L - f
    assert np.max(np.abs(err)) <= np.max(np.abs(table_err)) * 1.01 + 1e-11
    assert np.max(np.abs(err)) < (1e-11 if len(still) == n else 1e-4)
    np.testing.assert_allclose(u[:2], [lo, hi], atol=1e-9)
    if len(still) == n - 1:            # the last CV moves: the spans without it read the dense table
        on_still = u < nb.span_breaks(kn, degree)[-2]
        assert on_still.any()
        # there, the arc length to u is the fraction of the (moving span's quadrature) length exactly
        s = np.array([dense_arc_length(cvs[k], kn, degree, u[k]) for k in range(F)])
        assert np.max(np.abs(s - f * framed.length)[on_still] / L[on_still]) < 1e-11


def test_framed_arc_length_still_spans_follow_their_control_points():
    """The still spans' table is shared between curves with the same still control points
    (every chunk of an evaluation): curves whose still points differ get their own."""
    rng = np.random.default_rng(50)
    F, n = 16, 6
    cvs, kn = _animated_curves(rng, F, n, 3, scale=0.1)
    cvs[:, :4] = cvs[0, :4]                                  # span 0 reads CVs 0..3: still
    other = cvs.copy()
    other[:, 1] += [0.0, 2.0, 0.0]                           # the same spans move; span 0 differs
    f = rng.uniform(0, 1, F)
    tables = []
    for c in (cvs, other, cvs):
        got = nb.FramedArcLength(c, kn, 3)
        tables.append(got._still)
        L = np.array([dense_arc_length(c[k], kn, 3, 3.0) for k in range(F)])
        np.testing.assert_allclose(got.length, L, rtol=1e-9)
        s = np.array([dense_arc_length(c[k], kn, 3, got.u_at_fraction(f)[k]) for k in range(F)])
        np.testing.assert_allclose(s / L, f, atol=1e-7)
    assert tables[2] is tables[0]                            # the same still points: the cached table
    assert tables[1] is not tables[0]                        # other still points: a table of their own
    assert tables[1].length[0] != tables[0].length[0]


@pytest.mark.parametrize("moving_cvs, moving_spans", [([0, 8], [0, 5]), ([4], [1, 2, 3, 4]),
                                                      (list(range(9)), list(range(6)))])
def test_framed_arc_length_moving_spans_anywhere_match_dense_quadrature(moving_cvs, moving_spans):
    """Moving spans at both ends around still ones (not one run: gathered), a run of moving
    spans between still ones (a view) and every span moving: the total length and the arc
    length at the inverted parameter against a dense Gauss–Legendre quadrature of |C'| from
    the basis, frame by frame."""
    rng = np.random.default_rng(60 + len(moving_cvs))
    F, n = 20, 9
    cvs, kn = _animated_curves(rng, F, n, 3, scale=0.3)
    still = [i for i in range(n) if i not in moving_cvs]
    cvs[:, still] = cvs[0, still]
    f = np.concatenate([[0.0, 1.0, 0.5], rng.uniform(0, 1, F - 3)])
    framed = nb.FramedArcLength(cvs, kn, 3)
    assert np.flatnonzero(framed._moving).tolist() == moving_spans
    L = np.array([dense_arc_length(cvs[k], kn, 3, 6.0) for k in range(F)])
    np.testing.assert_allclose(framed.length, L, rtol=1e-8)
    u = framed.u_at_fraction(f)
    s = np.array([dense_arc_length(cvs[k], kn, 3, u[k]) for k in range(F)])
    np.testing.assert_allclose(s / L, f, atol=1e-8)
    np.testing.assert_allclose(u[:2], [0.0, 6.0], atol=1e-12)


def test_differentiated_span_planes_of_some_spans_match_finite_differences():
    """C'\'s span polynomials on a subset of spans (a run, and scattered spans) evaluate to
    the curve's central finite difference at interior points of those spans."""
    rng = np.random.default_rng(61)
    cvs, kn = _animated_curves(rng, 3, 8, 3)
    planes = nb.span_coefficient_planes(cvs, kn, 3)                     # (3, 5, 4, F)
    k = nb._prepare(kn, 3)
    for spans in (np.array([1, 2, 3]), np.array([0, 4]), slice(None)):
        d = nb._differentiate_planes(planes, k, spans)                  # (3, S', 3, F)
        chosen = np.arange(5)[spans]
        assert d.shape == (3, len(chosen), 3, 3)
        for j, s_idx in enumerate(chosen):
            t = 0.37
            u = s_idx + t                                                # uniform knots: span width 1
            fd = (nb.curve_point(cvs, kn, 3, u + 1e-6) - nb.curve_point(cvs, kn, 3, u - 1e-6)) / 2e-6
            got = np.einsum("cmf,m->fc", d[:, j], t ** np.arange(3))
            np.testing.assert_allclose(got, fd, atol=1e-7)


def test_dense_samples_per_span_spreads_4096_pieces_within_8_to_256():
    assert [nb.dense_samples_per_span(n) for n in (0, 1, 4, 16, 17, 100, 1000)] == [256, 256, 256, 256, 240, 40, 8]


def span_arc_length(cvs, knots, degree, u, pieces=500, weights=None):
    """∫ |C'| from the domain start to each u (n,) of constant ``cvs`` (``weights``: rational),
    span by span (a quadrature piece never straddles a break, where |C'| may kink or jump):
    8-point Gauss–Legendre on ``pieces`` equal pieces of each whole span and of [break, u],
    |C'| from the basis derivatives."""
    breaks = nb.span_breaks(knots, degree)
    x, w = np.polynomial.legendre.leggauss(8)
    t = ((np.arange(pieces)[:, None] + 0.5 * (x + 1.0)) / pieces).ravel()
    w = np.tile(w, pieces) / (2.0 * pieces)
    a, b = breaks[:-1], breaks[1:]
    speed = lambda at: np.linalg.norm(nb.curve_derivative(cvs, knots, degree, at, 1, weights), axis=-1)  # noqa: E731
    whole = np.r_[0.0, np.cumsum(speed(a[:, None] + (b - a)[:, None] * t) @ w * (b - a))]
    u = np.asarray(u, float)
    k = np.clip(np.searchsorted(breaks, u, side="right") - 1, 0, len(a) - 1)
    part = speed(np.minimum(a[k, None] + (u - a[k])[:, None] * t, np.nextafter(b[k], -np.inf)[:, None])) @ w
    return whole[k] + part * (u - a[k])


@pytest.mark.parametrize("degree, knots", [(1, None), (2, None), (3, None), (5, None),
                                           (2, [0, 0, 1, 1, 2, 3, 4, 4]),        # C0 break at u = 1
                                           (3, [0, 0, 0, 1, 1, 1, 2, 3, 3, 3])])  # C0 break at u = 1
def test_constant_curve_table_matches_the_basis_matrix_table(degree, knots):
    """A constant curve's dense table (its spans as the columns of one |C'|² polynomial) equals
    the same curve's table as a batch of one, which evaluates |C'| from the basis matrix: the
    lengths to rounding, |C'| at the samples (on a break: the span starting there) too, at a
    cusp (three coincident CVs: the cancellation fallback) as well."""
    rng = np.random.default_rng(9)
    n = len(knots) - degree + 1 if knots is not None else 7
    cvs, kn = _animated_curves(rng, 2, n, degree, knots)
    cusp = cvs[1]
    cusp[2:5] = cusp[3]
    per_span = nb.dense_samples_per_span(nb.span_count(kn, degree))
    for curve in (cvs[0], cusp):
        table = nb.arc_length_table(curve, kn, degree, per_span)
        basis = nb.arc_length_table(curve[None], kn, degree, per_span)    # (1, K): the basis path
        assert table.s.shape == table.speed.shape == table.u.shape
        np.testing.assert_allclose(table.s, basis.s[0], rtol=0, atol=1e-13 * basis.length[0])
        np.testing.assert_allclose(table.speed, basis.speed[0], rtol=0, atol=1e-12 * basis.speed.max())
        every = np.r_[0:len(table.u):37, len(table.u) - 1]
        np.testing.assert_allclose(table.s[every], span_arc_length(curve, kn, degree, table.u[every]), rtol=0,
                                   atol=1e-12 * basis.length[0])


@pytest.mark.parametrize("degree", [2, 3, 5])
def test_dense_constant_table_inverts_within_1e9_of_the_length(degree):
    """The dense table's inversion (what a motionPath in fractionMode reads on a constant
    curve, NurbsCurveData.arc_length_table's promise): the arc length to the result, by an
    independent dense quadrature, is within 1e-9 of the length of the asked fraction, on a
    badly parameterised curve (control points 40x closer in some places than in others)."""
    rng = np.random.default_rng(10 + degree)
    steps = np.array([0.05, 2.0, 0.05, 0.1, 2.0, 1.0, 0.05, 1.5])
    cvs = np.c_[np.r_[0, np.cumsum(steps)], rng.normal(scale=0.5, size=(9, 2))]
    kn = nb.uniform_maya_knots(9, degree)
    table = nb.arc_length_table(cvs, kn, degree, nb.dense_samples_per_span(nb.span_count(kn, degree)))
    f = np.r_[0.0, 1.0, rng.uniform(0, 1, 60)]
    u = nb.u_at_fraction(table, f)
    s = span_arc_length(cvs, kn, degree, np.r_[u, nb.knot_domain(kn, degree)[1]])
    assert np.max(np.abs(s[:-1] / s[-1] - f)) < 1e-9


def test_bucket_piece_is_the_searchsorted_piece():
    """The bucket lookup finds np.searchsorted's piece (the last k <= K-2 with s[k] <= query) on
    tables with even pieces, zero-length runs (a cusp) and hundreds of tiny pieces in one bucket
    (the searchsorted fallback), for queries on, just beside and between the table's values and
    on and just below the buckets' edges (where a bucket may round up)."""
    rng = np.random.default_rng(12)
    tables = [np.r_[0.0, np.cumsum(rng.uniform(0.5, 1.5, 300))],
              np.r_[0.0, np.cumsum(np.r_[rng.uniform(0, 1, 100), np.zeros(50), rng.uniform(0, 1, 100)])],
              np.r_[0.0, np.cumsum(np.r_[np.ones(100), np.full(500, 1e-9), np.ones(100)])],
              np.zeros(9)]
    # piece ends exactly on bucket edges: a query one ulp below one can round up into the next bucket
    edges = np.linspace(0.0, 37.3, 4 * 200 + 1)
    tables.append(np.r_[0.0, np.sort(rng.choice(edges[1:-1], 198, replace=False)), 37.3])
    first, per_length = nb._length_buckets(tables[-1], 37.3)
    below = np.nextafter(tables[-1][1:], -np.inf)
    assert np.any(tables[-1][first[(below * per_length).astype(np.intp)]] > below)     # it does round up
    for tab in tables:
        edges = np.linspace(0.0, tab[-1], 4 * len(tab) + 1)                 # the buckets' own edges
        q = np.r_[tab, np.nextafter(tab, -np.inf), np.nextafter(tab, np.inf), rng.uniform(0, tab[-1], 3000),
                  edges, np.nextafter(edges, -np.inf)]
        q = np.clip(q, 0.0, tab[-1])
        want = np.clip(np.searchsorted(tab, q, side="right") - 1, 0, len(tab) - 2)
        assert np.array_equal(nb._bucket_piece(tab, *nb._length_buckets(tab, tab[-1]), q), want)


def test_length_buckets_hold_the_searchsorted_piece_of_each_edge():
    """Each bucket's first piece is np.searchsorted's at its edge (the last k <= K-2 with
    s[k] <= b / per_length), on tables with zero-length runs, pieces ending exactly on edges,
    a table of no length and totals just above and below the table's own."""
    rng = np.random.default_rng(13)
    tables = [np.r_[0.0, np.cumsum(rng.uniform(0.5, 1.5, 300))],
              np.r_[0.0, np.cumsum(np.r_[rng.uniform(0, 1, 100), np.zeros(50), rng.uniform(0, 1, 100)])],
              np.zeros(9), np.array([0.0, 2.0])]
    on_edges = np.linspace(0.0, 37.3, 4 * 200 + 1)
    tables.append(np.r_[0.0, np.sort(rng.choice(on_edges[1:-1], 198, replace=False)), 37.3])
    for tab in tables:
        for total in (tab[-1], tab[-1] * (1 + 1e-3), tab[-1] * (1 - 1e-3), max(np.nextafter(tab[-1], -np.inf), 0.0)):
            first, per_length = nb._length_buckets(tab, float(total))
            edges = np.linspace(0.0, total, 4 * len(tab) + 1)
            want = np.clip(np.searchsorted(tab, edges, side="right") - 1, 0, len(tab) - 2)
            assert np.array_equal(first, want)
            assert per_length == (4 * len(tab) / total if total > 0 else 0.0)


def test_running_sum_adds_row_by_row_in_order():
    """Narrow rows (one cumsum) and wide ones (an add per row) give exactly the row-by-row sums."""
    rng = np.random.default_rng(11)
    for width in ((), (1,), (5,), (64,)):
        rows = rng.uniform(0, 1, (300,) + width) * 10.0 ** rng.integers(-8, 8, (300,) + width)
        want = np.zeros((301,) + width)
        for i in range(300):
            want[i + 1] = want[i] + rows[i]
        assert np.array_equal(nb._running_sum(rows, np.empty((301,) + width)), want)


def test_framed_arc_length_of_a_point_is_finite():
    cvs = np.zeros((5, 4, 3))
    cvs[:, :] = [1.0, 2.0, 3.0]
    framed = nb.FramedArcLength(cvs, nb.uniform_maya_knots(4, 3), 3)
    u = framed.u_at_fraction(np.linspace(0, 1, 5))
    assert np.all(np.isfinite(u)) and np.all(framed.length < 1e-12)


def _table_pieces(rng, n, pieces_per_unit):
    """Table pieces of s(u) = ∫ speed for a smooth positive speed 1 + 0.6 sin(3u + φ) + 0.3 u²
    (exact antiderivative): ends s0, s1, end speeds v0, v1, widths h, and a target inside."""
    phase = rng.uniform(0, 6, n)
    u0 = rng.uniform(0, 2, n)
    h = np.full(n, 1.0 / pieces_per_unit)
    speed = lambda u: 1 + 0.6 * np.sin(3 * u + phase) + 0.3 * u * u                          # noqa: E731
    s = lambda u: u - 0.2 * np.cos(3 * u + phase) + 0.1 * u ** 3                             # noqa: E731
    s0, s1 = s(u0), s(u0 + h)
    target = s0 + rng.uniform(0, 1, n) * (s1 - s0)
    return s0, s1, speed(u0), speed(u0 + h), h, target


@pytest.mark.parametrize("pieces_per_unit", [4, 64])
def test_hermite_guess_reaches_the_safeguarded_root(pieces_per_unit):
    """The exact steps' start (Newton from the inverse Hermite guess, 2 steps) is the cubic's
    root as the bracketing, safeguarded iteration finds it (to convergence): within 1e-10 of a
    piece on coarse pieces whose speed varies by ±50 % (far below the cubic's own O(h⁴) error,
    which the exact step removes), to rounding on dense ones, where one step from the inverse
    guess already suffices (the still spans)."""
    rng = np.random.default_rng(70)
    s0, s1, v0, v1, h, target = _table_pieces(rng, 5000, pieces_per_unit)
    root = nb._hermite_root(s0, s1, v0, v1, h, target, iterations=60)
    atol = 1e-10 if pieces_per_unit == 4 else 1e-13
    np.testing.assert_allclose(nb._hermite_guess(s0, s1, v0, v1, h, target), root, rtol=0, atol=atol)
    if pieces_per_unit == 64:
        c1, c2, c3, span = nb._hermite_coefficients(s0, s1, v0, v1, h)
        np.testing.assert_allclose(nb._hermite_newton(s0 - target, c1, c2, c3, span, 1), root, rtol=0, atol=1e-13)


def test_inverse_hermite_interpolates_the_inverse_and_stays_monotone():
    """The inverse Hermite guess runs from 0 to 1 with end slopes span/m (finite differences),
    is O(h⁴) close to the root on smooth pieces (O(h³) of a piece: ~8x closer per halving, the
    chord guess ~2x), and stays finite and monotone where the table is flat at an end (slope 0:
    capped at 3)."""
    sigma = np.linspace(0, 1, 2001)
    span, m0, m1 = 1.0, 0.8, 1.6
    tau = nb._inverse_hermite(sigma, m0, m1, span)
    assert tau[0] == 0.0 and abs(tau[-1] - 1.0) < 1e-15
    np.testing.assert_allclose((tau[1] - tau[0]) / (sigma[1] - sigma[0]), span / m0, rtol=1e-3)
    np.testing.assert_allclose((tau[-1] - tau[-2]) / (sigma[-1] - sigma[-2]), span / m1, rtol=1e-3)
    flat = nb._inverse_hermite(sigma, 0.0, 0.0, 2.0)
    assert np.all(np.isfinite(flat)) and np.all(np.diff(flat) >= 0)
    np.testing.assert_allclose((flat[1] - flat[0]) / (sigma[1] - sigma[0]), 3.0, rtol=1e-3)
    errors = []
    for pieces_per_unit in (8, 16, 32):
        s0, s1, v0, v1, h, target = _table_pieces(np.random.default_rng(71), 4000, pieces_per_unit)
        c1, c2, c3, span = nb._hermite_coefficients(s0, s1, v0, v1, h)
        guess = nb._inverse_hermite((target - s0) / span, c1, 3 * c3 + 2 * c2 + c1, span)
        errors.append(np.max(np.abs(guess - nb._hermite_root(s0, s1, v0, v1, h, target, iterations=60))))
    assert errors[0] / errors[1] > 6 and errors[1] / errors[2] > 6
