"""Arc-length inversion next to C⁰ breaks (knots of multiplicity >= the degree; every knot of a
degree-1 curve), where C' jumps: a table sample on a break reads |C'| on the next span, so the
last piece before the break needs its own end slope. Checked against an independent span-by-span
Gauss–Legendre quadrature of |C'| from the basis (``span_arc_length``: no quadrature piece
straddles a break), at fractions on, just before and just after every break."""

import numpy as np
import pytest

from autorig.math import nurbs as nb
from tests.math.test_nurbs import span_arc_length


def _line_with_breaks(rng, steps, knots, degree, wiggle):
    """Control points along x with the given spacings (so |C'| jumps where the spacing changes
    at a C⁰ break) plus a small random wiggle in y and z, and the knots as an array."""
    x = np.r_[0.0, np.cumsum(steps)]
    return np.c_[x, rng.normal(scale=wiggle, size=(len(x), 2))], np.asarray(knots, float)


def _curves():
    """(name, cvs, knots, degree, weights): a degree-1 curve with uneven knots and spacings; a
    cubic with two triple knots (C⁰) and one with a triple knot beside a simple one (C²
    there); a quadratic with double knots; a rational C⁰ cubic (the basis-matrix path)."""
    rng = np.random.default_rng(80)
    lin_knots = np.r_[0.0, np.cumsum(rng.uniform(0.3, 2.0, 8))]
    out = [("degree 1", *_line_with_breaks(rng, rng.uniform(0.2, 3.0, 8), lin_knots, 1, 0.5), 1, None)]
    steps = [0.3, 0.3, 0.3, 1.5, 1.5, 1.5, 0.4, 0.4, 0.4]
    out.append(("C0 cubic", *_line_with_breaks(rng, steps, [0, 0, 0, 1, 1, 1, 2, 2, 2, 3, 3, 3], 3, 0.05), 3, None))
    out.append(("C0 + C2 cubic", *_line_with_breaks(rng, steps[:7], [0, 0, 0, 1, 1, 1, 2, 3, 3, 3], 3, 0.05), 3,
                None))
    out.append(("C0 quadratic", *_line_with_breaks(rng, [0.3, 0.3, 1.5, 1.5, 0.4, 0.4, 2.0],
                                                   [0, 0, 1, 1, 2, 2, 3, 4, 4], 2, 0.05), 2, None))
    cvs, kn = _line_with_breaks(rng, steps, [0, 0, 0, 1, 1, 1, 2, 2, 2, 3, 3, 3], 3, 0.05)
    out.append(("rational C0 cubic", cvs, kn, 3, rng.uniform(0.9, 1.1, len(cvs))))
    return out


CURVES = _curves()
IDS = [c[0] for c in CURVES]


def _near_breaks(cvs, knots, degree, per_span, weights=None):
    """Fractions (n,) on every interior break and 0.9, 0.5, 0.1 and 1e-3 of a table piece before and
    after it (a piece: 1/per_span of the span on either side), by the reference quadrature."""
    breaks = nb.span_breaks(knots, degree)
    s = span_arc_length(cvs, knots, degree, breaks, weights=weights)
    f = s / s[-1]
    offsets = np.array([0.9, 0.5, 0.1, 1e-3])
    before = f[1:-1, None] - offsets * (np.diff(f)[:-1, None] / per_span)
    after = f[1:-1, None] + offsets * (np.diff(f)[1:, None] / per_span)
    return np.concatenate([f[1:-1], before.ravel(), after.ravel()])


def _fraction_error(cvs, knots, degree, u, f, weights=None):
    """|arc length to u / length - f| (n,) by the reference quadrature, one constant curve."""
    hi = nb.knot_domain(knots, degree)[1]
    s = span_arc_length(cvs, knots, degree, np.r_[u, hi], weights=weights)
    return np.abs(s[:-1] / s[-1] - f)


@pytest.mark.parametrize("name, cvs, knots, degree, weights", CURVES, ids=IDS)
def test_dense_constant_table_inverts_within_1e9_next_to_breaks(name, cvs, knots, degree, weights):
    """A constant curve's dense table (NurbsCurveData.arc_length_table's promise: inversions
    better than 1e-9 of the length) on, just before and just after C⁰ breaks, and the forward
    map arc_length_at_u at the parameters found (the same Hermite pieces)."""
    per_span = nb.dense_samples_per_span(nb.span_count(knots, degree))
    table = nb.arc_length_table(cvs, knots, degree, per_span, weights)
    f = _near_breaks(cvs, knots, degree, per_span, weights)
    u = nb.u_at_fraction(table, f)
    assert np.max(_fraction_error(cvs, knots, degree, u, f, weights)) < 1e-9
    s = span_arc_length(cvs, knots, degree, u, weights=weights)
    np.testing.assert_allclose(nb.arc_length_at_u(table, u), s, rtol=0, atol=1e-9 * float(table.length))


@pytest.mark.parametrize("frames", [8, 64])              # the basis-matrix path, the |C'|² polynomials
@pytest.mark.parametrize("name, cvs, knots, degree, weights", CURVES, ids=IDS)
def test_animated_table_inverts_within_1e9_next_to_breaks(name, cvs, knots, degree, weights, frames):
    """An animated curve's coarse per-frame table (4 pieces per span) finished by one exact
    Newton step (what NurbsCurveData.fraction_to_parameter reads on an animated rational curve,
    or with several queries per frame), and FramedArcLength (one query per frame on a
    polynomial curve; still spans on the dense table, moving ones on their own 4-piece table),
    frame by frame, on near-straight spans (where the 4-piece quadrature is exact to ~1e-12).
    The rational curve's bound is its coarse path's own accuracy anywhere (the exact step's
    3-point Gauss–Legendre over part of a rational piece: ~1.3e-8 at random fractions on these
    frames; 2.4e-2 next to the breaks with the next span's slope). On a degree-1 curve |C'| is
    constant on each span: one Newton step there is exact from any start, so only the higher
    degrees test the table's slopes at the breaks."""
    rng = np.random.default_rng(81 + frames)
    cvs = cvs * [1.0, 0.1, 0.1]                           # flatter: the exact step's quadrature exact to ~1e-12
    anim = cvs + rng.normal(scale=0.002, size=(frames,) + cvs.shape)
    still = anim.copy()
    still[:, :-2] = cvs[:-2]                              # only the last span moves: the dense still table
    w = None if weights is None else np.broadcast_to(weights, anim.shape[:-1])
    table = lambda f: nb.u_at_fraction(nb.arc_length_table(anim, knots, degree, 4, w), f, exact_steps=1)  # noqa: E731
    framed = lambda c: lambda f: nb.FramedArcLength(c, knots, degree).u_at_fraction(f)                # noqa: E731
    cases = [(anim, [table] if weights is not None else [table, framed(anim)])]
    if weights is None:
        cases.append((still, [framed(still)]))
    for curves, methods in cases:
        # each frame's fraction: on, before or after a break of its own curve (cycling through them)
        near = [_near_breaks(curves[k], knots, degree, 4, weights) for k in range(frames)]
        f = np.array([fk[5 * k % len(fk)] for k, fk in enumerate(near)])
        for i, invert in enumerate(methods):
            u = invert(f)
            err = [_fraction_error(curves[k], knots, degree, u[k:k + 1], f[k:k + 1], weights) for k in range(frames)]
            assert np.max(err) < (1e-9 if weights is None else 3e-8), (i, np.max(err))


@pytest.mark.parametrize("name, cvs, knots, degree, weights", CURVES + [
    ("uniform cubic", CURVES[1][1], nb.uniform_maya_knots(10, 3), 3, None)], ids=IDS + ["uniform cubic"])
def test_end_slopes_differ_from_the_samples_only_on_c0_breaks(name, cvs, knots, degree, weights):
    """A piece's end slope is the next sample's |C'| (the same value: the tables of curves
    without C⁰ breaks are unchanged) except on the pieces ending on a break whose knot
    multiplicity is at least the degree, where it is the left limit |C'(break⁻)|, and the
    sample the right one (both by finite differences of positions)."""
    per_span = 8
    table = nb.arc_length_table(cvs, knots, degree, per_span, weights)
    breaks = nb.span_breaks(knots, degree)
    c0 = [i for i, b in enumerate(breaks[1:-1], 1) if np.count_nonzero(np.asarray(knots) == b) >= degree]
    expected = np.array([i * per_span - 1 for i in c0], dtype=int)
    assert np.flatnonzero(table.end_speed != table.speed[1:]).tolist() == expected.tolist()
    if not len(c0):
        assert np.shares_memory(table.end_speed, table.speed)
        return
    at = breaks[c0]
    pos = lambda u: nb.curve_point(cvs, knots, degree, u, weights)                     # noqa: E731
    left = np.linalg.norm(pos(at) - pos(at - 1e-7), axis=-1) / 1e-7
    right = np.linalg.norm(pos(at + 1e-7) - pos(at), axis=-1) / 1e-7
    np.testing.assert_allclose(table.end_speed[expected], left, rtol=1e-5)
    np.testing.assert_allclose(table.speed[expected + 1], right, rtol=1e-5)
    assert np.all(np.abs(left - right) > 0.1 * right)                                    # |C'| really jumps
