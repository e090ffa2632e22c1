"""animCurve evaluation (autorig.math.keys): Maya's tangents and infinities, batched.

Values are checked against hand-computed Hermite polynomials, rigging-math.md's
"Numbers worth testing", and finite differences of the evaluated curve.
"""

import numpy as np
import pytest

from autorig.math import AnimCurve, compute_slopes, evaluate_curve
from autorig.math.keys import CLAMPED_TOLERANCE, infinity_code, tangent_code


def hermite(s, v0, v1, m0, m1, dt=1.0):
    """Cubic Hermite on one span by its basis functions (s in [0, 1])."""
    h00, h10 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s
    h01, h11 = -2 * s**3 + 3 * s**2, s**3 - s**2
    return h00 * v0 + h10 * dt * m0 + h01 * v1 + h11 * dt * m1


def slope_at(curve, t, h=1e-6):
    return (curve(t + h) - curve(t - h)) / (2 * h)


# ----------------------------------------------------------------- numbers worth testing


def test_spline_and_auto_slope_of_rising_keys():
    for kind in ("spline", "auto"):
        c = AnimCurve.from_keys([0, 1, 2], [0, 1, 3], kind)
        assert c.in_slope[1] == 1.5 and c.out_slope[1] == 1.5


def test_spline_and_auto_slope_at_a_peak():
    for kind in ("spline", "auto"):
        c = AnimCurve.from_keys([0, 1, 2], [0, 1, 0], kind)
        assert c.in_slope[1] == 0.0 and c.out_slope[1] == 0.0


def test_linear_keys():
    c = AnimCurve.from_keys([0, 10], [0, 10], "linear")
    assert c(2.5) == 2.5


# ----------------------------------------------------------------- tangent types


def test_spline_curve_is_the_hermite_of_its_slopes():
    c = AnimCurve.from_keys([0, 1, 2], [0, 1, 3], "spline")
    # end keys take the slope of their one span: 1 at t=0, 2 at t=2
    np.testing.assert_array_equal(c.out_slope, [1.0, 1.5, 2.0])
    s = np.linspace(0, 1, 11)
    np.testing.assert_allclose(c(s), hermite(s, 0, 1, 1.0, 1.5), atol=1e-14)
    np.testing.assert_allclose(c(1 + s), hermite(s, 1, 3, 1.5, 2.0), atol=1e-14)
    assert c(0.5) == pytest.approx(0.4375, abs=1e-15)   # 0.125·1 + 0.5·1 − 0.125·1.5
    # the evaluated curve's slope at the middle key is the tangent's (finite differences)
    assert slope_at(c, 1.0) == pytest.approx(1.5, abs=1e-6)


def test_uneven_spacing_uses_time_in_the_span():
    c = AnimCurve.from_keys([0, 4, 5], [0, 2, 4], "spline")
    m1 = (4 - 0) / (5 - 0)
    assert c.in_slope[1] == pytest.approx(m1)
    s = np.linspace(0, 1, 9)
    np.testing.assert_allclose(c(4 * s), hermite(s, 0, 2, 0.5, m1, dt=4.0), atol=1e-14)
    assert slope_at(c, 4.0) == pytest.approx(m1, abs=1e-5)   # C1 at the key (curvature jumps)


def test_flat():
    c = AnimCurve.from_keys([0, 1], [0, 1], "flat")
    assert c(0.5) == 0.5 and c(0.25) == pytest.approx(0.15625)   # 3s² − 2s³
    assert slope_at(c, 0.0 + 1e-4, 1e-5) == pytest.approx(0.0, abs=1e-3)


def test_step_and_stepnext():
    q = [0, 0.5, 1, 1.5, 2, 3]
    np.testing.assert_array_equal(AnimCurve.from_keys([0, 1, 2], [0, 1, 3], "step")(q), [0, 0, 1, 1, 3, 3])
    np.testing.assert_array_equal(AnimCurve.from_keys([0, 1, 2], [0, 1, 3], "stepnext")(q), [0, 1, 1, 3, 3, 3])


def test_linear_span_needs_both_sides_linear():
    # out-tangent linear, in-tangent flat: a Hermite, not a line
    c = AnimCurve.from_keys([0, 1], [0, 1], in_tangent=["linear", "flat"], out_tangent=["linear", "flat"])
    assert c.out_slope[0] == 1.0 and c.in_slope[1] == 0.0
    assert c(0.5) == pytest.approx(hermite(0.5, 0, 1, 1.0, 0.0))
    assert c(0.5) != 0.5


def test_linear_slopes_point_at_the_neighbours():
    c = AnimCurve.from_keys([0, 1, 3], [0, 2, 3], "linear")
    np.testing.assert_array_equal(c.in_slope, [2.0, 2.0, 0.5])
    np.testing.assert_array_equal(c.out_slope, [2.0, 0.5, 0.5])
    np.testing.assert_allclose(c([0.5, 2.0]), [1.0, 2.5])


def test_clamped_is_flat_next_to_an_equal_key_and_spline_otherwise():
    t, v = [0, 1, 2, 3], [0, 10, 10, 0]
    clamped = AnimCurve.from_keys(t, v, "clamped")
    spline = AnimCurve.from_keys(t, v, "spline")
    assert clamped.out_slope[1] == 0.0 and clamped.in_slope[2] == 0.0
    assert spline.out_slope[1] == 5.0                              # (10 − 0) / 2
    q = np.linspace(1, 2, 21)
    assert spline(q).max() > 10.5                                  # spline overshoots the hold
    np.testing.assert_allclose(clamped(q), 10.0, atol=1e-12)      # clamped holds it
    assert AnimCurve.from_keys([0, 1, 2], [0, 1, 3], "clamped").out_slope[1] == 1.5
    near = AnimCurve.from_keys([0, 1, 2], [0, 1, 1 + CLAMPED_TOLERANCE / 2], "clamped")
    assert near.out_slope[1] == 0.0


def test_auto_limits_the_slope_so_the_curve_never_overshoots():
    c = AnimCurve.from_keys([0, 1, 2], [0, 1, 20], "auto")
    assert c.out_slope[1] == 3.0                     # spline 10, limited to 3·(1 − 0)/1
    assert c.out_slope[0] == 0.0 and c.in_slope[2] == 0.0   # flat ends
    q = np.linspace(0, 1, 101)
    assert c(q).min() >= 0.0 and c(q).max() <= 1.0 + 1e-12
    spline = AnimCurve.from_keys([0, 1, 2], [0, 1, 20], "spline")
    assert spline(0.5) == pytest.approx(-0.625)      # 9s³ − 9s² + s: the spline dips below the key


def test_plateau_is_flat_at_ends_and_extremes():
    c = AnimCurve.from_keys([0, 1, 2, 3], [0, 1, 3, 0], "plateau")
    assert c.in_slope[0] == c.out_slope[0] == 0.0
    assert c.in_slope[2] == c.out_slope[2] == 0.0    # a peak
    assert c.out_slope[1] == 1.5                     # monotonic key: spline (its control points stay inside)


def test_fixed_tangents():
    c = AnimCurve.from_keys([0, 1], [0, 0], "fixed", in_fixed=[0, -1], out_fixed=[1, 0])
    assert c(0.5) == pytest.approx(0.25)             # h10·1 + h11·(−1) = 0.125 + 0.125
    assert slope_at(c, 1e-4, 1e-5) == pytest.approx(1.0, abs=1e-3)


def test_unsorted_keys_are_sorted():
    c = AnimCurve.from_keys([2, 0, 1], [3, 0, 1], "linear")
    np.testing.assert_allclose(c([0.5, 1.5]), [0.5, 2.0])


# ----------------------------------------------------------------- infinity


def linear_keys(pre, post):
    return AnimCurve.from_keys([0, 1, 2], [0, 1, 3], "linear", pre_infinity=pre, post_infinity=post)


def test_constant_infinity():
    np.testing.assert_array_equal(linear_keys("constant", "constant")([-5, 7]), [0, 3])


def test_linear_infinity_follows_the_end_slopes():
    np.testing.assert_allclose(linear_keys("linear", "linear")([-2, 3, 4.5]), [-2, 5, 8])


def test_cycle():
    c = linear_keys("cycle", "cycle")
    np.testing.assert_allclose(c([2.5, 3.0, 3.5, 4.5, -0.5, -1.5, -2.5]), [0.5, 1.0, 2.0, 0.5, 2.0, 0.5, 2.0])


def test_cycle_relative_offsets_each_cycle():
    c = linear_keys("cycleRelative", "cycleRelative")
    np.testing.assert_allclose(c([2.5, 3.5, 4.5, -0.5, -2.5]), [3.5, 5.0, 6.5, -1.0, -4.0])
    # continuous across the cycle boundaries
    for t in (2.0, 4.0, 0.0, -2.0):
        assert c(t - 1e-9) == pytest.approx(c(t + 1e-9), abs=1e-7)


def test_oscillate_runs_back_and_forth():
    c = linear_keys("oscillate", "oscillate")
    np.testing.assert_allclose(c([2.5, 3.5, 4.5, 5.5, -0.5, -2.5]), [2.0, 0.5, 0.5, 2.0, 0.5, 2.0])


def test_mixed_infinities():
    c = linear_keys("linear", "cycle")
    np.testing.assert_allclose(c([-1, 2.5]), [-1.0, 0.5])


# ----------------------------------------------------------------- batching and edge cases


def test_batched_over_any_query_shape():
    c = AnimCurve.from_keys([0, 1, 2], [0, 1, 3], "spline")
    q = np.linspace(-1, 3, 24).reshape(2, 3, 4)
    out = c(q)
    assert out.shape == (2, 3, 4)
    np.testing.assert_array_equal(out.reshape(-1), [float(c(x)) for x in q.reshape(-1)])
    assert np.shape(c(0.5)) == ()


def test_exact_key_times_give_key_values():
    t, v = [0, 1, 2.5, 4], [3, -1, 2, 7]
    for kind in ("spline", "auto", "clamped", "flat", "linear", "step", "stepnext", "plateau"):
        np.testing.assert_allclose(AnimCurve.from_keys(t, v, kind)(t), v, atol=1e-12, err_msg=kind)


def test_no_keys_and_one_key():
    assert evaluate_curve([1.0, 2.0], [], [], [], []).tolist() == [0.0, 0.0]
    c = AnimCurve.from_keys([3], [5], "spline", pre_infinity="linear", post_infinity="cycle")
    np.testing.assert_array_equal(c([0, 3, 10]), [5, 5, 5])


def test_names_and_maya_codes():
    assert tangent_code("auto") == 18 and tangent_code(2) == 2
    assert infinity_code("cycleRelative") == 4 and infinity_code(2) == 0
    with pytest.raises(ValueError, match="unknown tangent type 'smoth'"):
        tangent_code("smoth")
    with pytest.raises(ValueError):
        infinity_code(7)


def test_compute_slopes_matches_one_type_per_key():
    t, v = np.array([0.0, 1, 2, 3]), np.array([0.0, 2, 1, 4])
    kinds = ["flat", "spline", "linear", "auto"]
    sin, sout = compute_slopes(t, v, kinds, kinds)
    assert sin[0] == 0.0                                  # flat
    assert sout[1] == pytest.approx((1 - 0) / 2)          # spline: central difference
    assert sin[2] == -1.0 and sout[2] == 3.0              # linear: toward each neighbour
    assert sin[3] == 0.0                                  # auto: flat at the end


def test_a_curve_evaluated_in_chunks_equals_one_evaluation_and_builds_its_spans_once(monkeypatch):
    from autorig.math import keys as K

    rng = np.random.default_rng(7)
    times = np.cumsum(rng.uniform(0.5, 3.0, 400))
    curve = K.AnimCurve.from_keys(times, rng.normal(size=400), "spline", post_infinity="cycleRelative")
    query = np.linspace(times[0] - 5, times[-1] + 50, 5000)
    whole = curve(query)
    # each chunk builds only the spans its queries reach (a long clip is sampled in many chunks)
    built = []
    span_polynomials = K._span_polynomials
    monkeypatch.setattr(K, "_span_polynomials", lambda t, *rest: built.append(len(t) - 1) or span_polynomials(t, *rest))
    chunks = np.concatenate([curve(query[a:a + 333]) for a in range(0, len(query), 333)])
    np.testing.assert_array_equal(chunks, whole)
    built.clear()
    inside = np.linspace(times[0], times[-1], 5000)
    chunks = np.concatenate([curve(inside[a:a + 333]) for a in range(0, len(inside), 333)])
    assert sum(built) <= len(times) - 1 + len(built)   # every span once (neighbouring windows share one)
    np.testing.assert_array_equal(chunks, curve(inside))
    # and equal the stateless function, which builds them itself
    np.testing.assert_array_equal(whole, K.evaluate_curve(query, curve.times, curve.values, curve.in_slope,
                                                          curve.out_slope, curve.in_types, curve.out_types,
                                                          curve.pre_infinity, curve.post_infinity))


def test_span_windows_give_every_query_its_own_span_even_with_nan_repeated_times_and_stepnext():
    """Queries reaching only some spans (one at a time, a NaN among them, keys with a repeated time and
    a stepnext span) evaluate as one query over every span does."""
    from autorig.math import keys as K

    times = np.array([0.0, 1.0, 1.0, 3.0, 4.0, 7.0])
    curve = K.AnimCurve.from_keys(times, [0.0, 2.0, -1.0, 5.0, 4.0, 1.0], "spline",
                                  out_tangent=["spline", "spline", "stepnext", "linear", "spline", "spline"])
    query = np.linspace(-1.0, 8.0, 91)
    whole = curve(query)
    one_by_one = np.array([curve(q[None])[0] for q in query])
    np.testing.assert_array_equal(one_by_one, whole)
    with_nan = curve(np.concatenate([[np.nan], query]))
    assert np.isnan(with_nan[0])
    np.testing.assert_array_equal(with_nan[1:], whole)
    assert curve(np.zeros(0)).shape == (0,)


def test_clip_curves_share_key_times_codes_and_equal_slopes():
    """A channel's components share their key times; one tangent type for every key is one byte; the
    in-slopes serve as the out-slopes where they are equal (auto); none of it changes a value."""
    from autorig.math import keys as K

    times = np.arange(0.0, 50.0, 5.0)
    values = np.sin(times)[:, None] * [1.0, 2.0, 3.0]
    curves = [K.AnimCurve.from_keys(times, values[:, c], "auto") for c in range(3)]
    assert all(np.shares_memory(c.times, curves[0].times) for c in curves)
    assert curves[0].in_types.dtype == np.int8 and curves[0].in_types.strides == (0,)
    assert curves[0].out_slope is curves[0].in_slope
    sin, sout = compute_slopes(times, values[:, 1], "auto", "auto")
    np.testing.assert_array_equal(curves[1].in_slope, sin)
    np.testing.assert_array_equal(curves[1].out_slope, sout)
    # unsorted keys are sorted, and their arrays then are the curve's own
    shuffled = K.AnimCurve.from_keys(times[::-1], values[::-1, 0], "linear")
    np.testing.assert_array_equal(shuffled.times, times)
    np.testing.assert_array_equal(shuffled(times + 2.5), K.AnimCurve.from_keys(times, values[:, 0], "linear")(times + 2.5))
