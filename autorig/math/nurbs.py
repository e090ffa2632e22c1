"""NURBS curves and surfaces, batched (pure numpy).

Conventions (rigging-math.md §4):

- Knots are given in **Maya form**: ``n_cv + degree - 1`` values (a 4-CV cubic is
  ``0 0 0 1 1 1``). Internally they are padded to the textbook form
  (``n_cv + degree + 1``) by repeating the first and last value once; the outermost
  textbook knots never influence the curve inside its domain, so the same padding
  serves open, closed and periodic curves.
- The parameter domain is ``[knots[degree-1], knots[-degree]]`` (Maya's
  ``minValue``/``maxValue``; 0..spans for Maya's uniform curves). Parameters outside
  it are clamped; at ``u_max`` the last non-empty span is used.
- Control points are ``(..., n_cv, d)`` (``d`` is usually 3); leading axes are
  frames or any batch. A parameter array ``u`` of shape ``(...)`` broadcasts against
  the control points' leading axes: ``u`` (F,) with cvs (F, n, 3) gives (F, 3);
  ``u`` (F,) with constant cvs (n, 3) gives (F, 3).
- Surfaces: control points ``(..., n_u, n_v, d)`` (Maya's ``cv[u][v]``), one knot
  vector per direction; the normal is ``normalize(S_u × S_v)`` (whether that sign
  matches Maya depends on the surface's u/v orientation [U]).
- Optional rational weights: ``(..., n_cv)`` for curves, ``(..., n_u, n_v)`` for
  surfaces.

Evaluation: :func:`basis_functions` is the textbook Cox–de Boor recursion over the whole
knot vector (the reference). Curve and surface evaluation use the same basis re-expressed
once per knot vector as polynomials on each span (exact: the basis is a degree-p
polynomial there), so a batch of parameters costs a span lookup and a small matrix
product instead of the recursion. Closest-point solves are Newton iterations over all
queries at once (only the unconverged ones keep iterating); on surfaces, bounds from the
Bézier control points of small cells decide where a closer local minimum may hide and
where a warm start can be trusted (the bounds and the general search are in
:mod:`autorig.math.nurbs_search`).

Nothing here returns NaN for degenerate input (coincident control points,
zero-length curves): zero vectors stay zero.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property, lru_cache
from math import comb, perm

import numpy as np

__all__ = [
    "maya_knots_to_clamped",
    "uniform_maya_knots",
    "knot_domain",
    "span_count",
    "span_breaks",
    "cv_count",
    "clamp_parameter",
    "basis_functions",
    "basis_function_derivatives",
    "curve_point",
    "curve_derivative",
    "curve_derivatives",
    "curve_tangent",
    "surface_point",
    "surface_derivatives",
    "surface_normal",
    "arc_length",
    "ArcLengthTable",
    "arc_length_table",
    "u_at_arc_length",
    "u_at_fraction",
    "arc_length_at_u",
    "FramedArcLength",
    "dense_samples_per_span",
    "closest_point_on_curve",
    "closest_point_on_surface",
]

_EPS = 1e-12

# Gauss–Legendre nodes on [0, 1] and weights summing to 1 (5 points: exact for degree 9).
_GL_X, _GL_W = np.polynomial.legendre.leggauss(5)
_GL_X = 0.5 * (_GL_X + 1.0)
_GL_W = 0.5 * _GL_W
_GL3_X, _GL3_W = np.polynomial.legendre.leggauss(3)
_GL3_X = 0.5 * (_GL3_X + 1.0)
_GL3_W = 0.5 * _GL3_W


# --------------------------------------------------------------------------- knots

def maya_knots_to_clamped(knots, degree: int) -> np.ndarray:
    """Pad Maya's knots (``n_cv + p - 1``) to the textbook vector (``n_cv + p + 1``).

    ``knots``: (K,) float; returns (K + 2,) float64 with the first and last value
    repeated once more (``0 0 0 1 1 1`` → ``0 0 0 0 1 1 1 1``).
    """
    k = np.asarray(knots, dtype=np.float64)
    if k.ndim != 1:
        raise ValueError(f"knots must be 1-D, got shape {k.shape}")
    return np.concatenate([k[:1], k, k[-1:]])


def uniform_maya_knots(n_cvs: int, degree: int, form: str = "open") -> np.ndarray:
    """Maya's uniform knots for ``n_cvs`` control points: (n_cvs + degree - 1,) float64.

    ``open``/``closed``: ends repeated ``degree`` times, interior 1, 2, … so the
    domain is 0..spans with ``spans = n_cvs - degree`` (5-CV cubic: ``0 0 0 1 2 2 2``).
    ``periodic``: evenly spaced ``-(p-1) … spans+p-1``; the last ``degree`` CVs
    repeat the first ones, as Maya stores periodic curves.
    """
    p = int(degree)
    n = int(n_cvs)
    if p < 1:
        raise ValueError(f"degree must be >= 1, got {p}")
    if n < p + 1:
        raise ValueError(f"a degree-{p} curve needs at least {p + 1} CVs, got {n}")
    spans = n - p
    if form == "periodic":
        return np.arange(-(p - 1), spans + p, dtype=np.float64)
    inner = np.arange(1, spans, dtype=np.float64)
    return np.concatenate([np.zeros(p), inner, np.full(p, float(spans))])


def cv_count(knots, degree: int) -> int:
    """Number of control points a Maya knot vector belongs to: ``len(knots) - p + 1``."""
    return len(knots) - int(degree) + 1


def knot_domain(knots, degree: int) -> tuple[float, float]:
    """Parameter range ``(u_min, u_max)`` of a Maya knot vector."""
    k = np.asarray(knots, dtype=np.float64)
    p = int(degree)
    return float(k[p - 1]), float(k[len(k) - p])


def span_breaks(knots, degree: int) -> np.ndarray:
    """Distinct knot values inside the domain, (spans + 1,) float64 (span boundaries)."""
    k = np.asarray(knots, dtype=np.float64)
    lo, hi = knot_domain(k, degree)
    inside = k[(k >= lo) & (k <= hi)]
    return np.unique(inside)


def span_count(knots, degree: int) -> int:
    """Number of non-empty spans (Maya's ``spans`` attribute)."""
    return max(len(span_breaks(knots, degree)) - 1, 0)


def clamp_parameter(u, knots, degree: int, periodic: bool = False) -> np.ndarray:
    """Clamp ``u`` to the domain, or wrap it for a periodic curve. Same shape as ``u``."""
    lo, hi = knot_domain(knots, degree)
    u = np.asarray(u, dtype=np.float64)
    if periodic and hi > lo:
        return lo + np.mod(u - lo, hi - lo)
    return np.clip(u, lo, hi)


# --------------------------------------------------------------------------- basis

@dataclass(frozen=True, eq=False)   # hashed by identity: one instance per knot vector (cached)
class _Knots:
    """Textbook knots plus the reciprocal knot differences Cox–de Boor divides by."""

    full: np.ndarray          # (m,) textbook knots
    degree: int
    n_cv: int
    inv: tuple                # inv[d] = (inv_left (m-d-1,), inv_right (m-d-1,)), 0/0 := 0
    lo: float
    hi: float


def _prepare(knots, degree: int) -> _Knots:
    k = np.ascontiguousarray(knots, dtype=np.float64)
    return _prepare_cached(k.tobytes(), int(degree))


@lru_cache(maxsize=256)
def _prepare_cached(knot_bytes: bytes, degree: int) -> _Knots:
    knots = np.frombuffer(knot_bytes, dtype=np.float64)
    p = int(degree)
    if p < 1:
        raise ValueError(f"degree must be >= 1, got {p}")
    full = maya_knots_to_clamped(knots, p)
    m = len(full)
    n_cv = m - p - 1
    if n_cv < p + 1:
        raise ValueError(f"{len(full) - 2} knots are too few for degree {p} (need >= {2 * p})")
    if np.any(np.diff(full) < 0):
        raise ValueError("knots must be non-decreasing")
    inv = [None]
    for d in range(1, p + 1):
        count = m - d - 1
        left = full[d:d + count] - full[:count]                    # u_{i+d} - u_i
        right = full[d + 1:d + 1 + count] - full[1:1 + count]      # u_{i+d+1} - u_{i+1}
        inv.append((_safe_reciprocal(left), _safe_reciprocal(right)))
    lo, hi = float(full[p]), float(full[n_cv])
    return _Knots(full, p, n_cv, tuple(inv), lo, hi)


def _safe_reciprocal(x: np.ndarray) -> np.ndarray:
    out = np.zeros_like(x)
    nz = x > 0
    out[nz] = 1.0 / x[nz]
    return out


def _span_index(u: np.ndarray, kn: _Knots) -> np.ndarray:
    """Textbook index i with ``U[i] <= u < U[i+1]``, limited to ``[p, n_cv - 1]``.

    ``searchsorted(..., 'right') - 1`` finds the last knot <= u, which skips empty
    spans; clipping to ``n_cv - 1`` makes ``u_max`` use the last non-empty span.
    """
    i = np.searchsorted(kn.full, u, side="right") - 1
    return np.minimum(np.maximum(i, kn.degree), kn.n_cv - 1)   # np.clip on integers is slow


#: Up to this many spans a parameter's span is counted by comparisons with the interior
#: breaks (a few passes along the frames), beyond it found by binary search.
_COMPARE_SPANS = 8


def _span_of(u: np.ndarray, breaks: np.ndarray) -> np.ndarray:
    """Span index (...) intp of parameters ``u`` (...) on span ``breaks`` (S+1,): the number of
    interior breaks at or below u, i.e. ``clip(searchsorted(breaks, u, "right") - 1, 0, S-1)``."""
    n_span = len(breaks) - 1
    if n_span > _COMPARE_SPANS or np.ndim(u) == 0:
        i = np.searchsorted(breaks, u, side="right") - 1
        return np.minimum(np.maximum(i, 0), n_span - 1)
    if n_span == 1:
        return np.zeros(np.shape(u), dtype=np.intp)
    s = (u >= breaks[1]).astype(np.intp)
    for b in breaks[2:-1]:
        s += u >= b
    return s


def _basis_all_degrees(u: np.ndarray, kn: _Knots) -> list[np.ndarray]:
    """Cox–de Boor on the whole knot vector: list of N_d (..., m - d - 1) for d = 0..p."""
    m = len(kn.full)
    span = _span_index(u, kn)
    n0 = (span[..., None] == np.arange(m - 1)).astype(np.float64)
    levels = [n0]
    U = kn.full
    uu = u[..., None]
    for d in range(1, kn.degree + 1):
        prev = levels[-1]
        count = m - d - 1
        inv_l, inv_r = kn.inv[d]
        left = (uu - U[:count]) * inv_l * prev[..., :count]
        right = (U[d + 1:d + 1 + count] - uu) * inv_r * prev[..., 1:count + 1]
        levels.append(left + right)
    return levels


def _derivative_op(x: np.ndarray, kn: _Knots, d: int) -> np.ndarray:
    """d/du maps degree-(d-1) basis combos to degree d: ``d (X_i/(u_{i+d}-u_i) - X_{i+1}/(u_{i+d+1}-u_{i+1}))``."""
    count = x.shape[-1] - 1
    inv_l, inv_r = kn.inv[d]
    return d * (x[..., :count] * inv_l[:count] - x[..., 1:] * inv_r[:count])


def _basis_derivs(u: np.ndarray, kn: _Knots, order: int) -> list[np.ndarray]:
    """[N, N', …, N^(order)] each (..., n_cv), at already-clamped ``u``."""
    levels = _basis_all_degrees(u, kn)
    p = kn.degree
    out = [levels[p]]
    for k in range(1, order + 1):
        if k > p:
            out.append(np.zeros_like(levels[p]))
            continue
        x = levels[p - k]
        for d in range(p - k + 1, p + 1):
            x = _derivative_op(x, kn, d)
        out.append(x)
    return out


@dataclass(frozen=True, eq=False)
class _SpanPolys:
    """The p+1 non-zero basis functions of each non-empty span as polynomials.

    On span s (``breaks[s] <= u < breaks[s+1]``) with ``t = (u - breaks[s]) / h_s``:
    ``N_{first[s] + j}(u) = Σ_k coeff[s, k, j] · t^k``. Built once per knot vector from
    the Cox–de Boor values at p+1 interior points (a Vandermonde solve: exact, since the
    basis is a degree-p polynomial on each span), so evaluation is one gather and a
    Horner-size contraction per parameter instead of the whole recursion.
    """

    breaks: np.ndarray        # (S+1,)
    inv_h: np.ndarray         # (S,)
    first: np.ndarray         # (S,) index of the first non-zero CV
    coeff: np.ndarray         # (S, p+1, p+1)
    degree: int


def _span_polys(kn: _Knots) -> _SpanPolys:
    return _span_polys_cached(kn)


@lru_cache(maxsize=256)
def _span_polys_cached(kn: _Knots) -> _SpanPolys:
    p = kn.degree
    full = kn.full
    inside = full[(full >= kn.lo) & (full <= kn.hi)]
    breaks = np.unique(inside)
    h = np.diff(breaks)
    t = (np.arange(p + 1) + 0.5) / (p + 1)                         # interior samples
    vander = t[:, None] ** np.arange(p + 1)                         # (p+1 samples, p+1 powers)
    u = breaks[:-1, None] + h[:, None] * t                          # (S, p+1)
    dense = _basis_all_degrees(u, kn)[p]                            # (S, p+1, n_cv)
    first = _span_index(breaks[:-1] + 0.5 * h, kn) - p               # (S,)
    local = np.take_along_axis(dense, (first[:, None] + np.arange(p + 1))[:, None, :], axis=-1)
    coeff = np.linalg.solve(vander, local)                          # (S, p+1 powers, p+1 cvs)
    return _SpanPolys(breaks, 1.0 / h, first, coeff, p)


def _span_and_powers(u: np.ndarray, sp: "_SpanPolys"):
    """Span index s (...), local t-powers (..., p+1) and 1/h_s (...) at clamped ``u``."""
    p = sp.degree
    s = _span_of(u, sp.breaks)
    inv_h = sp.inv_h[s]
    t = (u - sp.breaks[s]) * inv_h
    powers = np.empty(t.shape + (p + 1,))
    powers[..., 0] = 1.0
    for k in range(1, p + 1):
        powers[..., k] = powers[..., k - 1] * t
    return s, powers, inv_h


def _pick_span(powers: np.ndarray, s: np.ndarray, table: np.ndarray) -> np.ndarray:
    """Σ_m powers[..., m] · table[s, ..., m, :] for per-parameter spans s.

    ``table`` (S, *mid, p+1, k). With few spans one matrix product against every span's
    table, then picking each parameter's span, beats gathering small matrices and
    contracting them one by one. Returns (..., *mid, k).
    """
    n_span = table.shape[0]
    mid = table.shape[1:-2]
    m, k = table.shape[-2:]
    flat_p = powers.reshape(-1, m)
    flat_s = s.reshape(-1)
    if n_span <= 16:
        # (m, S·mid·k): powers @ that → (N, S, mid·k), then pick row s.
        mat = np.moveaxis(table, -2, 0).reshape(m, -1)
        allv = (flat_p @ mat).reshape(len(flat_s) * n_span, mat.shape[1] // n_span)   # (sizes: no -1, so 0 parameters work)
        out = np.take(allv, np.arange(len(flat_s)) * n_span + flat_s, axis=0)   # row s of each
    else:
        g = table[flat_s].reshape(len(flat_s), -1, m, k)
        out = np.zeros((len(flat_s), g.shape[1], k))
        for j in range(m):
            out += flat_p[:, None, j, None] * g[:, :, j, :]
    return out.reshape(s.shape + mid + (k,))


def _derivative_scale(inv_h: np.ndarray, order: int) -> np.ndarray:
    """(..., order+1) factors 1/h^r turning t-derivatives into u-derivatives."""
    scale = np.empty(inv_h.shape + (order + 1,))
    scale[..., 0] = 1.0
    for r in range(1, order + 1):
        scale[..., r] = scale[..., r - 1] * inv_h
    return scale


def _local_basis(u: np.ndarray, kn: _Knots, order: int):
    """Non-zero basis functions at clamped ``u`` (...): ``(first (...) int, N (..., order+1, p+1))``;
    ``N[..., r, j]`` is the r-th derivative of the basis function of CV ``first + j``."""
    sp = _span_polys(kn)
    s, powers, inv_h = _span_and_powers(u, sp)
    # table (S, order+1, p+1 powers, p+1 cvs)
    n = _pick_span(powers, s, _derivative_coeffs(sp, order))
    if order:
        n = n * _derivative_scale(inv_h, order)[..., None]
    return sp.first[s], n


@lru_cache(maxsize=256)
def _derivative_coeffs(sp: _SpanPolys, order: int) -> np.ndarray:
    """Power coefficients of the basis and its t-derivatives: (S, order+1, p+1, p+1).

    ``d^r/dt^r Σ_k c_k t^k = Σ_m c_{m+r} (m+r)!/m! t^m``.
    """
    p = sp.degree
    out = np.zeros((len(sp.inv_h), order + 1, p + 1, p + 1))
    for r in range(min(order, p) + 1):
        for m in range(p + 1 - r):
            out[:, r, m] = sp.coeff[:, m + r] * float(perm(m + r, r))          # (m+r)!/m!
    return out


def _batch_rows(batch: tuple, lead: tuple) -> np.ndarray:
    """Row of a (prod(batch), ...) array each position of ``lead`` reads, when ``batch``
    broadcasts to ``lead`` (size-1 axes repeat): (lead...) intp, without copying data."""
    batch = (1,) * (len(lead) - len(batch)) + tuple(batch)
    rows = np.zeros((1,) * len(lead), dtype=np.intp)
    stride = 1
    for ax in reversed(range(len(lead))):
        if batch[ax] > 1:
            shape = [1] * len(lead)
            shape[ax] = lead[ax]
            rows = rows + np.arange(lead[ax]).reshape(shape) * stride
            stride *= batch[ax]
    return np.broadcast_to(rows, lead)


def _gather_local(pts: np.ndarray, first: np.ndarray, p: int) -> np.ndarray:
    """CVs ``first … first + p`` of ``pts`` (..., n, d) for every parameter: (..., p+1, d).

    Batched CVs are indexed through their own rows (no broadcast copy of the CV array)."""
    idx = first[..., None] + np.arange(p + 1)                       # (U..., p+1)
    if pts.ndim == 2:
        return pts[idx]
    lead = np.broadcast_shapes(idx.shape[:-1], pts.shape[:-2])
    rows = _batch_rows(pts.shape[:-2], lead)
    n = pts.shape[-2]
    # One flat row index per (parameter, CV) and np.take: a third of the time of indexing
    # with the (row, idx) pair.
    return np.take(pts.reshape(-1, pts.shape[-1]), rows[..., None] * n + idx, axis=0)


def basis_functions(u, knots, degree: int) -> np.ndarray:
    """B-spline basis N_{i,p}(u) of every control point: (..., n_cv) float64.

    ``u`` (...,) is clamped to the domain; ``knots`` in Maya form.
    The result sums to 1 (partition of unity) at every ``u``.
    """
    kn = _prepare(knots, degree)
    u = np.clip(np.asarray(u, dtype=np.float64), kn.lo, kn.hi)
    return _basis_all_degrees(u, kn)[kn.degree]


def basis_function_derivatives(u, knots, degree: int, order: int = 1) -> np.ndarray:
    """Basis functions and their derivatives: (order + 1, ..., n_cv) float64, [k] = d^k N / du^k."""
    kn = _prepare(knots, degree)
    u = np.clip(np.asarray(u, dtype=np.float64), kn.lo, kn.hi)
    return np.stack(_basis_derivs(u, kn, order))


# --------------------------------------------------------------------------- curves

def _homogeneous(cvs: np.ndarray, weights) -> np.ndarray:
    """(..., n, d) points and (..., n) weights → (..., n, d + 1) ``[w·P, w]``."""
    w = np.asarray(weights, dtype=np.float64)
    cvs, w = np.broadcast_arrays(cvs, w[..., None])
    return np.concatenate([cvs * w, w[..., :1]], axis=-1)


def _rational_curve(ders_h: list[np.ndarray]) -> list[np.ndarray]:
    """Homogeneous derivatives [A_k | w_k] → Euclidean derivatives (NURBS Book A4.2)."""
    a = [d[..., :-1] for d in ders_h]
    w = [d[..., -1:] for d in ders_h]
    w0 = np.where(np.abs(w[0]) > _EPS, w[0], _EPS)
    out = []
    for k in range(len(ders_h)):
        v = a[k]
        for i in range(1, k + 1):
            v = v - comb(k, i) * w[i] * out[k - i]
        out.append(v / w0)
    return out


def curve_derivatives(cvs, knots, degree: int, u, order: int = 1, weights=None,
                      periodic: bool = False, span_planes=None) -> np.ndarray:
    """Point and derivatives ``[C, C', …, C^(order)]``: (order + 1, ..., d) float64.

    ``cvs`` (..., n_cv, d); ``u`` (...,) broadcast against the cvs' leading axes.
    ``weights`` (..., n_cv) makes the curve rational. One parameter per frame (``u`` (F,))
    on an animated polynomial curve (cvs (F, n, d)) is evaluated from the curve's per-frame
    span polynomials (:func:`span_coefficient_planes`, (d, S, p+1, F)): pass them as
    ``span_planes`` when already built; from 64 frames on they are built here.
    """
    kn = _prepare(knots, degree)
    cvs = np.asarray(cvs, dtype=np.float64)
    _check_cv_count(cvs.shape[-2], kn)
    u = clamp_parameter(u, knots, degree, periodic)
    pts = cvs if weights is None else _homogeneous(cvs, weights)
    if weights is None and pts.ndim == 3 and u.shape == pts.shape[:1] and (
            span_planes is not None or len(u) >= _POLY_SPEED_MIN_BATCH):
        planes = span_coefficient_planes(pts, knots, degree) if span_planes is None else span_planes
        return _framed_curve_derivatives(planes, kn, u, order)
    if pts.ndim == 2:
        stacked = _constant_curve_stack(pts, kn, u, order)             # (..., order+1, d)
    elif u.ndim == 0:
        # One parameter on an animated curve: a constant basis row weighs p+1 CV planes.
        first, basis = _local_basis(u, kn, order)                      # (), (order+1, p+1)
        local = pts[..., int(first):int(first) + kn.degree + 1, :]     # (..., p+1, d)
        out = np.empty((order + 1,) + local.shape[:-2] + local.shape[-1:])
        for r in range(order + 1):
            np.multiply(local[..., 0, :], basis[r, 0], out=out[r])
            for j in range(1, kn.degree + 1):
                out[r] += basis[r, j] * local[..., j, :]
        return out if weights is None else np.stack(_rational_curve(list(out)))
    else:
        first, basis = _local_basis(u, kn, order)                      # (..., order+1, p+1)
        local = _gather_local(pts, first, kn.degree)                   # (..., p+1, d)
        stacked = basis @ local                                         # (..., order+1, d)
    ders = [stacked[..., r, :] for r in range(order + 1)]
    if weights is not None:
        ders = _rational_curve(ders)
    return np.stack(ders)


def _constant_curve_stack(pts: np.ndarray, kn: _Knots, u: np.ndarray, order: int) -> np.ndarray:
    """[C, C', …, C^(order)] of a constant curve ``pts`` (n, D) at clamped ``u`` (...): (..., order+1, D).

    Per-span polynomial coefficients of C and its derivatives, (S, order+1, p+1, D), then
    one product with the powers of t (:func:`_pick_span`)."""
    sp = _span_polys(kn)
    s, powers, inv_h = _span_and_powers(u, sp)
    idx = sp.first[:, None] + np.arange(kn.degree + 1)            # (S, p+1)
    coeff = np.einsum("srmj,sjd->srmd", _derivative_coeffs(sp, order), pts[idx])
    stacked = _pick_span(powers, s, coeff)                          # (..., order+1, D)
    if order:
        stacked = stacked * _derivative_scale(inv_h, order)[..., None]
    return stacked


def span_coefficient_planes(cvs, knots, degree: int) -> np.ndarray:
    """Per-frame power coefficients of an animated polynomial curve on every span: (d, S, p+1, F).

    On span s, ``C(u) = Σ_m planes[c, s, m] · t^m`` with ``t = (u - breaks[s]) / h_s``
    (coordinate c, one value per frame): the constant span polynomials of the basis
    (S·(p+1), n) applied to each coordinate's (n, F) control-point plane in one product.
    ``cvs`` (F, n, d).
    """
    kn = _prepare(knots, degree)
    cvs = np.asarray(cvs, dtype=np.float64)
    _check_cv_count(cvs.shape[-2], kn)
    sp = _span_polys(kn)
    p, n_span = kn.degree, len(sp.inv_h)
    mat = np.zeros((n_span, p + 1, kn.n_cv))
    for s in range(n_span):
        mat[s, :, sp.first[s]:sp.first[s] + p + 1] = sp.coeff[s]
    planes = _coordinate_planes(cvs)                                       # (d, n, F)
    return (mat.reshape(-1, kn.n_cv) @ planes).reshape(planes.shape[0], n_span, p + 1, planes.shape[-1])


def _framed_curve_derivatives(planes: np.ndarray, kn: _Knots, u: np.ndarray, order: int) -> np.ndarray:
    """[C, …, C^(order)] of an animated curve at one clamped parameter per frame ``u`` (F,),
    from its span polynomials ``planes`` (d, S, p+1, F): (order + 1, F, d).

    Each frame reads its span's p+1 coefficients per coordinate (one flat gather) and runs
    Horner on (d, F) arrays for the value and each t-derivative, scaled by 1/h^r."""
    sp = _span_polys(kn)
    d, n_span, n_coef, n_frames = planes.shape
    p = n_coef - 1
    span = _span_of(u, sp.breaks)
    inv_h = sp.inv_h[span]
    t = (u - sp.breaks[span]) * inv_h
    # coef[c, m] (d, p+1, F): coefficient m of coordinate c on each frame's span.
    offsets = (np.arange(d)[:, None] * (n_span * n_coef) + np.arange(n_coef)) * n_frames
    coef = np.take(planes.reshape(-1), offsets[..., None] + (span * (n_coef * n_frames) + np.arange(n_frames)))
    out = np.empty((order + 1, n_frames, d))
    scale = None
    for r in range(order + 1):
        if r > p:
            out[r] = 0.0
            continue
        # d^r/dt^r Σ_m c_m t^m = Σ_{m>=r} c_m m!/(m-r)! t^(m-r), by Horner from the top.
        factor = [float(perm(m, r)) for m in range(n_coef)]
        v = coef[:, p] * factor[p]                                        # a new array (coef is reused)
        for m in range(p - 1, r - 1, -1):
            v *= t
            v += coef[:, m] * factor[m] if factor[m] != 1.0 else coef[:, m]
        if r:
            scale = inv_h if r == 1 else scale * inv_h
            v *= scale
        for c in range(d):                  # row by row: a long strided copy each, not (F, d) ← (d, F)
            out[r, :, c] = v[c]
    return out


def _check_cv_count(n: int, kn: _Knots) -> None:
    if n != kn.n_cv:
        raise ValueError(f"{n} control points do not match {len(kn.full) - 2} knots of degree "
                         f"{kn.degree} (expected {kn.n_cv} CVs)")


def curve_point(cvs, knots, degree: int, u, weights=None, periodic: bool = False) -> np.ndarray:
    """C(u) = Σ N_{i,p}(u) P_i: (..., d) float64."""
    return curve_derivatives(cvs, knots, degree, u, 0, weights, periodic)[0]


def curve_derivative(cvs, knots, degree: int, u, order: int = 1, weights=None,
                     periodic: bool = False) -> np.ndarray:
    """The ``order``-th derivative d^k C / du^k: (..., d) float64."""
    return curve_derivatives(cvs, knots, degree, u, order, weights, periodic)[order]


def curve_tangent(cvs, knots, degree: int, u, weights=None, periodic: bool = False,
                  first_derivative=None) -> np.ndarray:
    """Unit tangent C'/|C'|: (..., d). Where C' vanishes (a cusp or coincident CVs) the
    tangent is taken from a point nudged along the curve, then from the chord to the
    curve's far end; a curve collapsed to a point gives zero. Pass ``first_derivative``
    (C' at ``u``) when it is already known."""
    kn = _prepare(knots, degree)
    d1 = (curve_derivative(cvs, knots, degree, u, 1, weights, periodic) if first_derivative is None
          else np.asarray(first_derivative, dtype=np.float64))
    speed = np.sqrt(np.einsum("...i,...i->...", d1, d1))[..., None]
    bad = speed[..., 0] <= 1e-12
    if not bad.any():
        return d1 / speed
    # Nudge the parameter toward the interior by a small fraction of the domain.
    uu = np.broadcast_to(clamp_parameter(u, knots, degree, periodic), bad.shape)
    span = kn.hi - kn.lo
    step = 1e-4 * span
    nudged = np.where(uu + step <= kn.hi, uu + step, uu - step)
    sign = np.where(uu + step <= kn.hi, 1.0, -1.0)[..., None]
    d1n = curve_derivative(cvs, knots, degree, nudged, 1, weights, periodic) * sign
    d1 = np.where(bad[..., None], d1n, d1)
    speed = np.linalg.norm(d1, axis=-1, keepdims=True)
    bad = speed[..., 0] <= 1e-12
    if np.any(bad):
        ends = curve_derivatives(cvs, knots, degree, np.array([kn.lo, kn.hi]), 0, weights)[0]
        chord = ends[..., 1, :] - ends[..., 0, :]
        d1 = np.where(bad[..., None], chord, d1)
        speed = np.linalg.norm(d1, axis=-1, keepdims=True)
    return np.where(speed > 1e-300, d1 / np.maximum(speed, 1e-300), 0.0)


# --------------------------------------------------------------------------- surfaces

def surface_derivatives(cvs, knots_u, knots_v, degree_u: int, degree_v: int, u, v,
                        order: int = 1, weights=None, periodic_u: bool = False,
                        periodic_v: bool = False) -> np.ndarray:
    """Partial derivatives S^{(k,l)} = ∂^{k+l}S/∂u^k∂v^l for k, l <= order.

    ``cvs`` (..., n_u, n_v, d); ``u``, ``v`` (...,) broadcast against the leading axes.
    Returns (order + 1, order + 1, ..., d) float64; [0, 0] is the point, [1, 0] S_u,
    [0, 1] S_v. Entries with k + l > order are computed too (cheap) but only those
    with k + l <= order are meaningful for the rational case.
    """
    ku, kv = _prepare(knots_u, degree_u), _prepare(knots_v, degree_v)
    cvs = np.asarray(cvs, dtype=np.float64)
    if cvs.shape[-3] != ku.n_cv or cvs.shape[-2] != kv.n_cv:
        raise ValueError(f"surface cvs {cvs.shape[-3:-1]} do not match knots "
                         f"({ku.n_cv} × {kv.n_cv} expected)")
    u = clamp_parameter(u, knots_u, degree_u, periodic_u)
    v = clamp_parameter(v, knots_v, degree_v, periodic_v)
    pts = cvs if weights is None else _homogeneous(cvs, weights)
    if pts.ndim == 3 and (u.ndim == 0 or v.ndim == 0):
        both = _surface_on_isoparm(pts, ku, kv, u, v, order)            # (..., k, l, D)
        if weights is None:
            return np.moveaxis(both, (-3, -2), (0, 1))
        table = [[both[..., k, l_, :] for l_ in range(order + 1)] for k in range(order + 1)]
        return np.stack([np.stack(row) for row in _rational_surface(table, order)])
    fu, nu = _local_basis(u, ku, order)
    fv, nv = _local_basis(v, kv, order)
    # Gather the (p_u+1) × (p_v+1) CVs each parameter pair uses: (..., pu+1, pv+1, d).
    iu = fu[..., None] + np.arange(ku.degree + 1)
    iv = fv[..., None] + np.arange(kv.degree + 1)
    iu, iv = np.broadcast_arrays(iu[..., :, None], iv[..., None, :])
    if pts.ndim == 3:
        local = pts.reshape(-1, pts.shape[-1])[iu * pts.shape[-2] + iv]
    else:
        lead = np.broadcast_shapes(iu.shape[:-2], pts.shape[:-3])
        rows = _batch_rows(pts.shape[:-3], lead)
        flat = pts.reshape((-1, pts.shape[-3] * pts.shape[-2], pts.shape[-1]))
        local = flat[rows[..., None, None], iu * pts.shape[-2] + iv]
    # Contract v first: Q[..., l, i, d] = Σ_j N^(l)_j(v) P_ij, then u: all (k, l) at once.
    # Contract v, then u, as two stacked matrix products (much faster than einsum here).
    q = nv[..., None, :, :] @ local                                 # (..., iu, l, d)
    flat = q.reshape(q.shape[:-2] + (q.shape[-2] * q.shape[-1],))   # (..., iu, l·d); sizes, so 0 frames work
    both = (nu @ flat).reshape(flat.shape[:-2] + (order + 1, order + 1, local.shape[-1]))
    if weights is None:
        return np.moveaxis(both, (-3, -2), (0, 1))                 # a view: [k, l] first
    table = [[both[..., k, l_, :] for l_ in range(order + 1)] for k in range(order + 1)]
    table = _rational_surface(table, order)
    return np.stack([np.stack(row) for row in table])


def _surface_on_isoparm(pts: np.ndarray, ku: _Knots, kv: _Knots, u: np.ndarray, v: np.ndarray,
                        order: int) -> np.ndarray:
    """S^{(k,l)} of a constant surface ``pts`` (n_u, n_v, D) where one of the clamped
    parameters is a single value: (..., order+1 (k), order+1 (l), D).

    Fixing u = u0 leaves the isoparm curves Q_k(v) = Σ_i N_i^(k)(u0) P_i·, with
    (order+1)·D coordinates and the v knots; they are evaluated like a constant curve
    (per-span polynomials, :func:`_constant_curve_stack`). Fixing v works the same way.
    """
    d = pts.shape[-1]
    if u.ndim == 0:
        fu, nu = _local_basis(u, ku, order)                           # (), (k, pu+1)
        rows = pts[int(fu):int(fu) + ku.degree + 1]                   # (pu+1, n_v, D)
        iso = np.einsum("ki,ivd->vkd", nu, rows).reshape(pts.shape[1], -1)      # (n_v, k·D)
        stack = _constant_curve_stack(iso, kv, v, order)              # (..., l, k·D)
        stack = stack.reshape(stack.shape[:-1] + (order + 1, d))      # (..., l, k, D)
        return np.swapaxes(stack, -3, -2)
    fv, nv = _local_basis(v, kv, order)                               # (), (l, pv+1)
    cols = pts[:, int(fv):int(fv) + kv.degree + 1]                    # (n_u, pv+1, D)
    iso = np.einsum("lj,ujd->uld", nv, cols).reshape(pts.shape[0], -1)          # (n_u, l·D)
    stack = _constant_curve_stack(iso, ku, u, order)                  # (..., k, l·D)
    return stack.reshape(stack.shape[:-1] + (order + 1, d))           # (..., k, l, D)


def _rational_surface(h: list, order: int) -> list:
    """Homogeneous surface derivatives → Euclidean (NURBS Book A4.4)."""
    a = [[h[k][l_][..., :-1] for l_ in range(order + 1)] for k in range(order + 1)]
    w = [[h[k][l_][..., -1:] for l_ in range(order + 1)] for k in range(order + 1)]
    w00 = np.where(np.abs(w[0][0]) > _EPS, w[0][0], _EPS)
    s = [[None] * (order + 1) for _ in range(order + 1)]
    for k in range(order + 1):
        for l_ in range(order + 1):
            v = a[k][l_]
            for j in range(1, l_ + 1):
                v = v - comb(l_, j) * w[0][j] * s[k][l_ - j]
            for i in range(1, k + 1):
                v = v - comb(k, i) * w[i][0] * s[k - i][l_]
                v2 = 0.0
                for j in range(1, l_ + 1):
                    v2 = v2 + comb(l_, j) * w[i][j] * s[k - i][l_ - j]
                v = v - comb(k, i) * v2
            s[k][l_] = v / w00
    return s


def surface_point(cvs, knots_u, knots_v, degree_u: int, degree_v: int, u, v, weights=None,
                  periodic_u: bool = False, periodic_v: bool = False) -> np.ndarray:
    """S(u, v) = ΣΣ N_i(u) N_j(v) P_ij: (..., d) float64."""
    return surface_derivatives(cvs, knots_u, knots_v, degree_u, degree_v, u, v, 0, weights,
                               periodic_u, periodic_v)[0, 0]


def surface_normal(cvs, knots_u, knots_v, degree_u: int, degree_v: int, u, v, weights=None,
                   periodic_u: bool = False, periodic_v: bool = False, partials=None) -> np.ndarray:
    """Unit normal normalize(S_u × S_v): (..., 3).

    Where the cross product vanishes (a collapsed edge or coincident CVs) the normal
    is taken at a parameter nudged toward the middle of the domain; a surface
    collapsed to a point or a line gives zero (never NaN). ``partials`` = (S_u, S_v) at
    (u, v) when they are already known.
    """
    if partials is None:
        d = surface_derivatives(cvs, knots_u, knots_v, degree_u, degree_v, u, v, 1, weights,
                                periodic_u, periodic_v)
        partials = d[1, 0], d[0, 1]
    n = np.cross(*partials)
    length = np.linalg.norm(n, axis=-1, keepdims=True)
    bad = length[..., 0] <= 1e-14
    if np.any(bad):
        (ulo, uhi), (vlo, vhi) = knot_domain(knots_u, degree_u), knot_domain(knots_v, degree_v)
        uu = np.broadcast_to(clamp_parameter(u, knots_u, degree_u, periodic_u), bad.shape)
        vv = np.broadcast_to(clamp_parameter(v, knots_v, degree_v, periodic_v), bad.shape)
        un = uu + 1e-4 * (0.5 * (ulo + uhi) - uu) + 1e-6 * (uhi - ulo) * np.sign(0.5 * (ulo + uhi) - uu)
        vn = vv + 1e-4 * (0.5 * (vlo + vhi) - vv) + 1e-6 * (vhi - vlo) * np.sign(0.5 * (vlo + vhi) - vv)
        dn = surface_derivatives(cvs, knots_u, knots_v, degree_u, degree_v, un, vn, 1, weights)
        n = np.where(bad[..., None], np.cross(dn[1, 0], dn[0, 1]), n)
        length = np.linalg.norm(n, axis=-1, keepdims=True)
    return np.where(length > 1e-300, n / np.maximum(length, 1e-300), 0.0)


# --------------------------------------------------------------------------- arc length

@dataclass(frozen=True)
class ArcLengthTable:
    """Dense arc-length table of a curve (one per frame when the cvs have frames).

    ``u`` (K,) parameter samples (span breaks subdivided evenly), ``s`` (..., K)
    cumulative length from the start (``s[..., 0] = 0``, ``s[..., -1]`` = total),
    ``speed`` (..., K) = |C'(u)| at the samples (on a span break: the span starting there,
    as :func:`curve_derivative` reads it), ``end_speed`` (..., K-1) = |C'| at each piece's end
    on the piece's own span (the left limit): the Hermite slopes of piece k are ``speed[k]``
    and ``end_speed[k]``. They differ from ``speed[..., 1:]`` only on C⁰ breaks, where C'
    jumps (:func:`_c0_break_pieces`); elsewhere ``end_speed`` is a view of ``speed``.
    The curve itself is kept so inversions can be polished by Newton's method.
    """

    u: np.ndarray
    s: np.ndarray
    speed: np.ndarray
    end_speed: np.ndarray
    cvs: np.ndarray
    knots: np.ndarray
    degree: int
    weights: np.ndarray | None = None
    #: (d, S, p, F) power coefficients of C' per span and frame, when the table was built
    #: from per-span polynomials (animated polynomial curves); reused by the exact steps.
    derivative_planes: np.ndarray | None = field(default=None, compare=False, repr=False)
    #: ``(q (S, 2p-1, F), scale (S, F))``: |C'|² per span and frame (:func:`_square_coefficients`),
    #: kept with ``derivative_planes`` for the exact steps.
    square_planes: tuple | None = field(default=None, compare=False, repr=False)

    @property
    def length(self) -> np.ndarray:
        """Total arc length (...,)."""
        return self.s[..., -1]

    @cached_property
    def length_buckets(self) -> tuple[np.ndarray, float]:
        """``(first, per_length)`` of a one-curve table (``s`` (K,)): :func:`_length_buckets`,
        built by the first inversion of many lengths and kept with the table (read-only: its
        readers share it)."""
        first, per_length = _length_buckets(self.s, float(self.s[-1]))
        first.setflags(write=False)
        return first, per_length


def _sample_params(knots, degree: int, per_span: int) -> np.ndarray:
    """Span breaks subdivided into ``per_span`` equal pieces: (spans·per_span + 1,), read-only
    (cached per knot vector: every evaluation chunk asks again)."""
    k = np.ascontiguousarray(knots, dtype=np.float64)
    return _sample_params_cached(k.tobytes(), int(degree), int(per_span))


@lru_cache(maxsize=256)
def _sample_params_cached(knot_bytes: bytes, degree: int, per_span: int) -> np.ndarray:
    out = _sample_params_uncached(np.frombuffer(knot_bytes, dtype=np.float64), degree, per_span)
    out.flags.writeable = False
    return out


def _sample_params_uncached(knots, degree: int, per_span: int) -> np.ndarray:
    breaks = span_breaks(knots, degree)
    if len(breaks) < 2:
        return breaks
    t = np.linspace(0.0, 1.0, per_span + 1)[:-1]
    inner = (breaks[:-1, None] + np.diff(breaks)[:, None] * t).ravel()
    return np.concatenate([inner, breaks[-1:]])


def _speed_at(cvs, knots, degree, u_const, weights, quadrature=None) -> np.ndarray:
    """|C'(u)| at constant parameter samples u (K,) for every batch, samples first: (K, ...);
    with ``quadrature`` weights (K,), the weighted sum Σ_k w_k |C'(u_k)| instead: (...).

    For a polynomial curve the basis matrix is constant, so one matrix product per
    coordinate (K, n) @ (n, batch) serves every frame (:func:`_speed_blocks`); big batches
    go through per-span |C'|² polynomials instead (:func:`_speed_from_squares`), spans that
    do not move once. Keeping samples first avoids transposing the (K, batch) result.
    """
    cvs = np.asarray(cvs, dtype=np.float64)
    lead = cvs.shape[:-2]
    if weights is None:
        kn = _prepare(knots, degree)
        _check_cv_count(cvs.shape[-2], kn)
        planes = _coordinate_planes(cvs)                                     # (d, n, B)
        if planes.shape[-1] >= _POLY_SPEED_MIN_BATCH:
            d_coef = _derivative_planes(planes, kn)
            moving = _moving_spans(d_coef)
            split = _speed_split(u_const, kn, d_coef, _square_coefficients(d_coef, moving), moving)
            if quadrature is not None and moving is not None:
                rows, on_moving, still = split
                return (quadrature[rows] @ on_moving + quadrature[~rows] @ still).reshape(lead)
            speed = _speed_rows(split).reshape((len(u_const),) + lead)
        else:
            b1 = _basis_derivs(np.clip(u_const, kn.lo, kn.hi), kn, 1)[1]      # (K, n)
            speed = _speed_blocks(b1, planes).reshape((len(u_const),) + lead)
    else:
        d1 = curve_derivative(cvs[..., None, :, :], knots, degree, u_const, 1,
                              np.asarray(weights)[..., None, :])
        speed = np.moveaxis(np.linalg.norm(d1, axis=-1), -1, 0)
    return speed if quadrature is None else np.tensordot(quadrature, speed, axes=1)


#: Batches from this size on get |C'| from per-span polynomials of |C'|² (below it the
#: constant set-up costs more than it saves).
_POLY_SPEED_MIN_BATCH = 64

#: |C'|² values below this fraction of their span polynomial's coefficient sum lose
#: digits to cancellation; they are recomputed from C' itself.
_SQUARE_CANCELLATION = 1e-6


def _coordinate_planes(cvs: np.ndarray) -> np.ndarray:
    """Control points (..., n, d) as contiguous per-coordinate planes (d, n, B), B = prod(...)."""
    n, d = cvs.shape[-2:]
    return np.ascontiguousarray(np.transpose(cvs.reshape(-1, n, d), (2, 1, 0)))


def _moving_spans(coef: np.ndarray) -> np.ndarray | None:
    """(S,) bool: the spans whose |C'| may differ between the batch's curves (frames); None when
    all do (nothing to skip). A span whose C' polynomial is the same in every frame (as when its
    control points stay put) has the same |C'| in every frame: computed once. Compared through
    ``coef`` (d, S, m, B): C'\'s span polynomials (:func:`_derivative_planes`) or C\'s
    coefficients of t¹…t^p (C' up to constant factors); contiguous along the frames, so the
    comparisons run down long rows."""
    if coef.shape[-1] < 2:
        return None
    # Coefficients that move mostly do so within the first frames: only the spans that look
    # still there are compared over the whole batch.
    moving = np.any(coef[..., 1:64] != coef[..., :1], axis=(0, 2, 3))
    for s in np.flatnonzero(~moving):                    # over spans, not frames
        moving[s] = np.any(coef[:, s, :, 64:] != coef[:, s, :, :1])
    return None if moving.all() else moving


def _square_coefficients(d_coef: np.ndarray, moving: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """|C'(t)|² on every span as power coefficients per frame, from C'\'s (d, S, p, B):
    ``(q (S, 2p-1, B), scale (S, B))``, scale = Σ|q_m| ≥ max |q(t)| on [0, 1]. Spans that
    do not move (``moving`` (S,) False, :func:`_moving_spans`) are computed from the first
    column only."""
    if moving is not None:
        q = np.empty((d_coef.shape[1], 2 * d_coef.shape[2] - 1, d_coef.shape[-1]))
        scale = np.empty((d_coef.shape[1], d_coef.shape[-1]))
        q[moving], scale[moving] = _square_coefficients(d_coef[:, moving])
        q[~moving], scale[~moving] = _square_coefficients(d_coef[:, ~moving, :, :1])
        return q, scale
    n_span, p = d_coef.shape[1], d_coef.shape[2]
    q = np.empty((n_span, 2 * p - 1, d_coef.shape[-1]))
    written = [False] * (2 * p - 1)
    extra = np.empty((n_span, d_coef.shape[-1]))
    for i in range(p):
        for j in range(i, p):
            # the first product of each power lands in q itself, later ones are added to it
            dot = extra if written[i + j] else q[:, i + j]
            np.multiply(d_coef[0, :, i], d_coef[0, :, j], out=dot)
            for c in range(1, d_coef.shape[0]):
                dot += d_coef[c, :, i] * d_coef[c, :, j]
            if i != j:
                dot *= 2.0
            if written[i + j]:
                q[:, i + j] += dot
            written[i + j] = True
    scale = np.abs(q[:, 0])
    for m in range(1, q.shape[1]):
        scale += np.abs(q[:, m])
    return q, scale


def _speed_from_squares(u_const: np.ndarray, kn: _Knots, d_coef: np.ndarray, squares: tuple) -> np.ndarray:
    """|C'(u)| at constant samples u (K,) for every column (frame) of C'\'s span polynomials
    ``d_coef`` (d, S, p, B) (:func:`_derivative_planes`): (K, B).

    On each span, |C'(t)|² is a polynomial of degree 2(p−1) in the local parameter t
    whose coefficients (per frame) are dot products of C'\'s power coefficients
    (:func:`_derivative_planes`). One small product per span with the samples' powers
    of t then gives |C'|² directly: two passes over the (K, B) result instead of one
    per coordinate and operation. Where |C'|² is tiny next to its coefficients (near a
    cusp) the expansion cancels, so those entries are recomputed from C' itself (its span
    polynomial, by Horner). ``squares`` from :func:`_square_coefficients`.
    """
    sp = _span_polys(kn)
    n_span = len(sp.inv_h)
    q, scale = squares
    span = np.clip(np.searchsorted(sp.breaks, u_const, side="right") - 1, 0, n_span - 1)
    order = np.argsort(span, kind="stable")                                     # samples grouped by span
    span, t = span[order], ((u_const - sp.breaks[span]) * sp.inv_h[span])[order]
    ends = np.searchsorted(span, np.arange(n_span + 1))
    grouped = np.empty((len(u_const), d_coef.shape[-1]))
    for s in range(n_span):
        a, b = ends[s], ends[s + 1]
        if a < b:
            _speeds_on_span(t[a:b], q[s], scale[s], d_coef[:, s], out=grouped[a:b])
    if np.all(order[1:] > order[:-1]):
        return grouped
    out = np.empty_like(grouped)
    out[order] = grouped
    return out


def _speeds_on_span(t: np.ndarray, q: np.ndarray, scale: np.ndarray, coef: np.ndarray,
                    out: np.ndarray | None = None) -> np.ndarray:
    """|C'| at local parameters ``t`` (T,) of one span for every column (frame): (T, B).

    From the span's |C'|² polynomial ``q`` (2p-1, B) (one small product with the powers of
    t) and, where that cancels (|C'|² ≤ :data:`_SQUARE_CANCELLATION` · ``scale`` (B,), near a
    cusp), from C'\'s own span polynomial ``coef`` (d, p, B) by Horner."""
    out = np.matmul(t[:, None] ** np.arange(q.shape[0]), q, out=out)
    small = out <= _SQUARE_CANCELLATION * scale
    if small.any():
        r, col = np.nonzero(small)
        c = coef[:, :, col]                                                      # (d, p, m)
        tr = t[r]
        der = c[:, -1]
        for m in range(c.shape[1] - 2, -1, -1):
            der = der * tr + c[:, m]
        out[r, col] = np.einsum("ci,ci->i", der, der)
    return np.sqrt(out, out=out)


def _speed_split(u_const: np.ndarray, kn: _Knots, d_coef: np.ndarray, squares: tuple,
                 moving: np.ndarray | None):
    """:func:`_speed_from_squares` with the samples on spans that do not move (``moving``
    (S,) False, :func:`_moving_spans`) evaluated for the first column only:
    ``(rows (K,) bool, on moving spans; speed there (K_moving, B); the others' (K - K_moving, 1))``."""
    if moving is None:
        return None, _speed_from_squares(u_const, kn, d_coef, squares), None
    rows = moving[_span_of(u_const, _span_polys(kn).breaks)]
    q, scale = squares
    first = (q[..., :1], scale[..., :1])
    return (rows, _speed_from_squares(u_const[rows], kn, d_coef, squares),
            _speed_from_squares(u_const[~rows], kn, d_coef[..., :1], first))


def _speed_rows(split) -> np.ndarray:
    """The (K, B) speeds of a :func:`_speed_split` result (still rows copied across columns)."""
    rows, on_moving, still = split
    if rows is None:
        return on_moving
    out = np.empty((len(rows), on_moving.shape[-1]))
    out[rows] = on_moving
    out[~rows] = still
    return out


#: Frames per block in :func:`_speed_blocks`: a (K, block) scratch plane stays in cache.
_SPEED_BLOCK = 1024


def _speed_blocks(b1: np.ndarray, planes: np.ndarray) -> np.ndarray:
    """|b1 @ P_c| over coordinates c: (K, B) from ``b1`` (K, n) and ``planes`` (d, n, B).

    One (K, n) @ (n, block) product per coordinate, squared and summed in place, over
    blocks of columns (frames), so the scratch planes stay in cache: the whole (K, B)
    planes at once would stream several times through memory.
    """
    k, total = b1.shape[0], planes.shape[-1]
    out = np.empty((k, total))
    width = min(_SPEED_BLOCK, total)
    acc, x = np.empty((k, width)), np.empty((k, width))
    for start in range(0, total, width):   # blocks of frames, not frames
        w = min(width, total - start)
        a, xa = acc[:, :w], x[:, :w]
        np.matmul(b1, planes[0, :, start:start + w], out=a)
        a *= a
        for c in range(1, planes.shape[0]):
            np.matmul(b1, planes[c, :, start:start + w], out=xa)
            xa *= xa
            a += xa
        np.sqrt(a, out=out[:, start:start + w])
    return out


#: Rows narrower than this are summed by one cumsum in :func:`_running_sum` (measured on 1,024
#: rows: 1 to 16 columns 10-90x faster than a call per row, 64 columns only 1.3x).
_CUMSUM_MAX_WIDTH = 32


def _running_sum(rows, out: np.ndarray) -> np.ndarray:
    """Cumulative sums of ``rows`` (K, ...) (or K rows that broadcast to ``out``'s) into ``out``
    (K + 1, ...): ``out[0] = 0``, ``out[i + 1] = out[i] + rows[i]``; returns ``out``. One add
    per row: numpy's cumsum along a short leading axis is ~15x slower on (K, frames) arrays. Narrow
    rows (a constant curve's table, one column) are summed by cumsum itself, the same adds in
    the same order (bit-identical), without one call per row."""
    out[0] = 0.0
    if isinstance(rows, np.ndarray) and rows.shape[1:] == out.shape[1:] and out[0].size < _CUMSUM_MAX_WIDTH:
        np.cumsum(rows, axis=0, out=out[1:])
        return out
    for i, row in enumerate(rows):   # over table pieces or spans, not frames
        np.add(out[i], row, out=out[i + 1])
    return out


def dense_samples_per_span(n_span: int) -> int:
    """Table pieces per span of a dense arc-length table (a constant curve's, or the spans of
    an animated curve that do not move): about 4096 over the curve, 8 to 256 per span."""
    return max(8, min(256, 4096 // max(int(n_span), 1)))


def _c0_break_pieces(kn: _Knots, per_span: int) -> np.ndarray:
    """Indices (J,) of the pieces of a table with ``per_span`` pieces per span that end on a C⁰
    break: an interior span break whose knot multiplicity is at least the degree (every interior
    break of a degree-1 curve), where C' may jump, so that |C'| there on the next span (a
    sample's ``speed``) is not the piece's own end slope."""
    sp = _span_polys(kn)
    inner = sp.breaks[1:-1]
    multiplicity = np.searchsorted(kn.full, inner, side="right") - np.searchsorted(kn.full, inner, side="left")
    return (np.flatnonzero(multiplicity >= kn.degree) + 1) * per_span - 1


def arc_length_table(cvs, knots, degree: int, samples_per_span: int = 16, weights=None,
                     span_planes=None) -> ArcLengthTable:
    """Cumulative arc length at dense parameter samples.

    Each sub-interval is integrated by 5-point Gauss–Legendre (exact to degree 9),
    so a cubic span with the default 16 sub-intervals uses 80 nodes (plus 16 for the slopes).
    ``cvs`` (..., n_cv, d) → table with ``s``/``speed`` (..., K). ``span_planes``: the
    animated curve's :func:`span_coefficient_planes`, when already built (C' is read from them).
    On an animated curve, spans whose control points are the same in every frame (a rig
    animating some of the CVs) are integrated once and their pieces copied to every frame.
    A constant polynomial curve reads |C'| from its spans' |C'|² polynomials, the spans as the
    columns of one (:func:`_span_column_speeds`: the same local nodes on every span), as the
    still spans of :class:`FramedArcLength` do; a basis evaluation per node costs ~4x more.
    A piece ending on a C⁰ break gets its end slope from its own span (``end_speed``, read just
    inside it), so the jump of |C'| there does not bend the Hermite piece before the break.
    """
    u = _sample_params(knots, degree, int(samples_per_span))
    cvs = np.asarray(cvs, dtype=np.float64)
    lead = cvs.shape[:-2]
    if len(u) < 2:  # zero-width domain
        z = np.zeros((*lead, len(u)))
        return ArcLengthTable(u, z, z, z[..., 1:], cvs, np.asarray(knots, float), int(degree), weights)
    h = np.diff(u)                                                  # (K-1,)
    nodes = (u[:-1, None] + h[:, None] * _GL_X).ravel()             # ((K-1)·5,)
    # pieces ending on a C⁰ break, and their ends just inside them (|C'| on the piece's own span)
    c0 = _c0_break_pieces(_prepare(knots, degree), int(samples_per_span))
    c0_ends = np.nextafter(u[c0 + 1], -np.inf)
    d_coef = squares = None
    if weights is None and cvs.ndim == 3 and cvs.shape[0] >= _POLY_SPEED_MIN_BATCH:
        # Animated polynomial curve: |C'|² from per-span polynomials, built once for the
        # nodes and the samples (each in span order), C'\'s coefficients kept for the inversion.
        kn = _prepare(knots, degree)
        _check_cv_count(cvs.shape[-2], kn)
        d_coef = (_derivative_planes(_coordinate_planes(cvs), kn) if span_planes is None
                  else _differentiate_planes(span_planes, kn))       # (d, S, p, F)
        # Spans whose C' does not move get their pieces and slopes once.
        moving = _moving_spans(d_coef)
        squares = _square_coefficients(d_coef, moving)
        rows, on_moving, still = _speed_split(nodes, kn, d_coef, squares, moving)
        if rows is None:
            pieces = _GL_W @ on_moving.reshape((len(h), len(_GL_W), -1))            # (K-1, B)
        else:
            rows = rows[::len(_GL_W)]                                               # per piece
            pieces = np.empty((len(h), on_moving.shape[-1]))
            pieces[rows] = _GL_W @ on_moving.reshape((-1, len(_GL_W), on_moving.shape[-1]))
            pieces[~rows] = _GL_W @ still.reshape((-1, len(_GL_W), 1))
        knot_speed = _speed_rows(_speed_split(u, kn, d_coef, squares, moving))      # (K, B)
        c0_speed = _speed_rows(_speed_split(c0_ends, kn, d_coef, squares, moving)) if len(c0) else None
    elif weights is None and cvs.ndim == 2:
        # Constant polynomial curve: the spans as the columns of one |C'|² polynomial (pieces in
        # span order, as u); a sample on a span break reads the next span, as a basis evaluation,
        # and a piece's end its own span (t = 1).
        kn = _prepare(knots, degree)
        _check_cv_count(cvs.shape[-2], kn)
        sums, ends = _span_column_speeds(cvs, kn, slice(None), int(samples_per_span))
        pieces = sums.T.reshape(-1, 1)                               # (K-1, 1)
        knot_speed = np.concatenate([ends[:-1].T.ravel(), ends[-1, -1:]])[:, None]
        c0_speed = ends[-1, (c0 + 1) // int(samples_per_span) - 1, None]
    else:
        g = _speed_at(cvs, knots, degree, nodes, weights).reshape((len(h), len(_GL_W), -1))
        knot_speed = _speed_at(cvs, knots, degree, u, weights)
        c0_speed = _speed_at(cvs, knots, degree, c0_ends, weights) if len(c0) else None
        pieces = _GL_W @ g                                           # (K-1, B): Σ_g w_g·|C'|, ·h
    pieces *= h[:, None]
    s = _running_sum(pieces, np.empty((len(u), pieces.shape[1])))
    knot_speed = knot_speed.reshape(len(u), -1)
    end_speed = knot_speed[1:]
    if len(c0):
        end_speed = end_speed.copy()
        end_speed[c0] = c0_speed.reshape(len(c0), -1)
    # (…, K) views of the samples-first (K, B) arrays (no transposed copies): the animated
    # inversion reads them samples-first (one compare per sample along the frames).
    s = s.T.reshape(lead + (len(u),))
    speed = knot_speed.T.reshape(lead + (len(u),))
    end_speed = end_speed.T.reshape(lead + (len(u) - 1,))
    return ArcLengthTable(u, s, speed, end_speed, cvs, np.asarray(knots, float), int(degree), weights,
                          d_coef, squares)


_GL8_X, _GL8_W = np.polynomial.legendre.leggauss(8)
_GL8_X = 0.5 * (_GL8_X + 1.0)
_GL8_W = 0.5 * _GL8_W


def arc_length(cvs, knots, degree: int, weights=None, pieces_per_span: int = 2) -> np.ndarray:
    """Total arc length L = ∫|C'(u)|du over the domain: (...,) float64.

    8-point Gauss–Legendre (exact to degree 15) on ``pieces_per_span`` equal pieces of
    every span: 16 nodes per span by default, relative error ~1e-9 on a strongly
    curved cubic. Cheaper than a full :func:`arc_length_table` when only L is needed.
    """
    u = _sample_params(knots, degree, int(pieces_per_span))
    cvs = np.asarray(cvs, dtype=np.float64)
    if len(u) < 2:
        return np.zeros(cvs.shape[:-2])
    h = np.diff(u)
    nodes = (u[:-1, None] + h[:, None] * _GL8_X).ravel()
    return _speed_at(cvs, knots, degree, nodes, weights, np.tile(_GL8_W, len(h)) * np.repeat(h, len(_GL8_W)))


def _hermite_root(s0, s1, v0, v1, h, target, iterations: int = 6):
    """τ in [0, 1] with H(τ) = target, H the cubic Hermite through (0, s0), (1, s1) with
    slopes h·v0, h·v1 (the table's s(u) on one sub-interval). Safeguarded Newton: a step
    that leaves the bracket bisects it instead; stops early once every step is below
    1e-13 (Newton converges quadratically: later steps would not move τ). Pure
    arithmetic on (...) arrays."""
    m0, m1 = h * v0, h * v1
    span = s1 - s0
    ok = span > 1e-300
    tau = np.where(ok, np.clip((target - s0) / np.where(ok, span, 1.0), 0.0, 1.0), 0.0)
    # H(τ) - target in power form: ((c3 τ + c2) τ + c1) τ + c0.
    c0 = s0 - target
    c1 = m0
    c2 = 3.0 * span - 2.0 * m0 - m1
    c3 = m0 + m1 - 2.0 * span
    c2x2, c3x3 = 2.0 * c2, 3.0 * c3
    lo, hi = np.zeros_like(tau), np.ones_like(tau)
    for _ in range(iterations):
        value = ((c3 * tau + c2) * tau + c1) * tau + c0
        slope = (c3x3 * tau + c2x2) * tau + c1
        np.copyto(lo, tau, where=value < 0)
        np.copyto(hi, tau, where=value > 0)
        good = slope > 1e-300
        step = tau - value / (slope if good.all() else np.where(good, slope, 1.0))
        inside = good & (step >= lo)
        inside &= step <= hi
        new = np.where(inside, step, 0.5 * (lo + hi))
        np.copyto(new, tau, where=value == 0)
        converged = inside.all() and float(np.max(np.abs(new - tau), initial=0.0)) < 1e-13
        tau = new
        if converged:
            break
    return np.where(ok, tau, 0.0)


def _hermite_guess(s0, s1, v0, v1, h, target, iterations: int = 2):
    """τ in [0, 1] with H(τ) ≈ target (H as in :func:`_hermite_root`) for a start that exact
    Newton steps on the curve will finish: plain Newton from the inverse Hermite guess
    (:func:`_hermite_newton`), clipped to [0, 1], a fixed number of steps (2: within ~1e-11
    of a piece of H's root where 4 from the chord guess were needed, far below the table's own
    O(h⁴) error). Pure arithmetic on (...) arrays."""
    c1, c2, c3, span = _hermite_coefficients(s0, s1, v0, v1, h)
    return _hermite_newton(s0 - target, c1, c2, c3, span, iterations)


def _hermite_coefficients(s0, s1, v0, v1, h):
    """``(c1, c2, c3, span)``: H(τ) − s0 = ((c3 τ + c2) τ + c1) τ for the cubic Hermite H of
    :func:`_hermite_root` (ends s0, s1, slopes h·v0, h·v1), and span = s1 − s0."""
    m0, m1 = h * v0, h * v1
    span = s1 - s0
    return m0, 3.0 * span - 2.0 * m0 - m1, m0 + m1 - 2.0 * span, span


def _hermite_newton(c0, c1, c2, c3, span, iterations: int):
    """τ in [0, 1] with ((c3 τ + c2) τ + c1) τ + c0 ≈ 0 (``c0`` = s0 − target, the others and
    ``span`` from :func:`_hermite_coefficients`): ``iterations`` Newton steps, each clipped to
    [0, 1], from the inverse Hermite guess (:func:`_inverse_hermite`); 0 on pieces of no length."""
    ok = span > 1e-300
    safe = span if ok.all() else np.where(ok, span, 1.0)
    c2x2, c3x3 = 2.0 * c2, 3.0 * c3
    # the end slopes H'(0) = c1 and H'(1) = 3 c3 + 2 c2 + c1
    tau = _inverse_hermite(_clip_unit(np.negative(c0 / safe)), c1, c3x3 + c2x2 + c1, safe)
    for _ in range(iterations):
        value = ((c3 * tau + c2) * tau + c1) * tau + c0
        slope = (c3x3 * tau + c2x2) * tau + c1
        # H' >= 0 on a monotone table; never divide by 0.
        tau = _clip_unit(tau - value / np.maximum(slope, 1e-300))
    return tau if ok.all() else np.where(ok, tau, 0.0)


def _clip_unit(x):
    """``x`` clipped to [0, 1] (two ufuncs: cheaper than np.clip's wrapper on small arrays)."""
    return np.minimum(np.maximum(x, 0.0), 1.0)


def _inverse_hermite(sigma, m0, m1, span):
    """τ(σ) ≈ H⁻¹ at σ = (target − s0)/span in [0, 1], for H of :func:`_hermite_coefficients`
    (end slopes ``m0``, ``m1``, rise ``span`` > 0): the cubic Hermite of the inverse function,
    τ(0) = 0, τ(1) = 1 with slopes span/m0, span/m1, each at most 3 (so that τ stays monotone
    on [0, 1], Fritsch–Carlson, and finite where H is flat). Off by O(h⁴) in u like H itself
    (the chord guess: O(h²)), so Newton on H needs half the steps."""
    third = span * (1.0 / 3.0)
    d0 = span / np.maximum(m0, third)
    d1 = span / np.maximum(m1, third)
    rest = 1.0 - sigma
    return sigma + sigma * rest * ((d0 - 1.0) * rest - (d1 - 1.0) * sigma)


def _length_buckets(s_table: np.ndarray, total: float) -> tuple[np.ndarray, float]:
    """Buckets of evenly spaced lengths over a cumulative table ``s_table`` (K,) (non-decreasing
    from 0 to about ``total``): ``(first (4K + 1,), per_length)``, ``first[b]`` the piece
    (0..K-2) at or below the length b / per_length (per_length = 4K / total; 0 on a table of no
    length). A query's bucket starts :func:`_bucket_piece` at most a few pieces short of its own."""
    n_bucket = 4 * len(s_table)
    edges = np.linspace(0.0, total, n_bucket + 1)
    # first[b] + 1 = how many table lengths are <= edge b (searchsorted(s_table, edges, "right")),
    # counted from each length's first edge at or above it: K searches among the edges instead
    # of 4K among the lengths (a length above the last edge counts for none)
    counts = np.bincount(np.searchsorted(edges, s_table, side="left"), minlength=n_bucket + 2)
    first = np.cumsum(counts[:n_bucket + 1]) - 1
    return np.minimum(np.maximum(first, 0), len(s_table) - 2), (n_bucket / total if total > 0.0 else 0.0)


def _bucket_piece(s_table: np.ndarray, first: np.ndarray, per_length: float, s: np.ndarray) -> np.ndarray:
    """The piece of each length ``s`` (n,) (in [0, total]) on ``s_table`` (K,): the last k <= K-2
    with ``s_table[k] <= s`` (np.searchsorted's, clipped), from its bucket (:func:`_length_buckets`):
    up to two steps forward, and the few left (a bucket rounded up past s, or many tiny pieces
    in one bucket near a cusp) by searchsorted. A random query costs a few array passes instead
    of a cache-missing bisection (~5x faster on 10k queries)."""
    last = len(s_table) - 2
    # (ndarray.take: the same gather as indexing, a third cheaper on these sizes)
    k = first.take(np.fmin(s * per_length, len(first) - 1).astype(np.intp))   # (fmin: a NaN length reads the last)
    off = s_table.take(k) > s                                              # rounded up (then k > 0)
    for _ in range(2):                                                     # over steps, not queries
        more = s_table.take(k + 1) <= s
        more &= k < last
        if not more.any():
            break
        k += more
    else:
        off |= (s_table.take(k + 1) <= s) & (k < last)
    if off.any():
        k[off] = np.clip(np.searchsorted(s_table, s[off], side="right") - 1, 0, last)
    return k


def u_at_arc_length(table: ArcLengthTable, s, exact_steps: int = 0) -> np.ndarray:
    """Parameter at arc length ``s`` from the start, (...,) float64.

    ``s`` broadcasts against the table's batch axes; it is clamped to [0, L].
    The sub-interval is found by a (batched) searchsorted on the table, then s(u) is
    inverted on the table's cubic Hermite interpolant (knot values s, slopes |C'|) by a
    safeguarded Newton iteration — arithmetic only, accurate to the table's resolution
    (O(h⁴)). ``exact_steps`` more Newton steps ``u -= (s(u) - s)/|C'(u)|`` use the curve
    itself, with s(u) integrated by Gauss–Legendre from the sub-interval start; use them
    with coarse tables (animated curves), where they recover full precision.
    """
    s = np.asarray(s, dtype=np.float64)
    tab_s = table.s
    lead = np.broadcast_shapes(s.shape, tab_s.shape[:-1])
    if len(table.u) < 2:
        return np.full(lead, table.u[0] if len(table.u) else 0.0)
    s = np.clip(np.broadcast_to(s, lead), 0.0, np.broadcast_to(tab_s[..., -1], lead))
    if tab_s.ndim == 1:
        if s.size >= len(tab_s):     # many queries: buckets (built once per table) instead of bisections
            k = _bucket_piece(tab_s, *table.length_buckets, s)
        else:
            k = np.clip(np.searchsorted(tab_s, s, side="right") - 1, 0, len(tab_s) - 2)
        s0, s1 = tab_s[k], tab_s[k + 1]
        v0, v1 = table.speed[k], table.end_speed[k]
    elif tab_s.ndim == 2 and tab_s.shape[:-1] == lead and table.speed.shape == tab_s.shape and (
            tab_s.T.flags.c_contiguous and table.speed.T.flags.c_contiguous and table.end_speed.T.flags.c_contiguous):
        # One table row per frame, stored samples-first (K, F): k counts the interior samples
        # at or below s, one contiguous compare per sample; flat indices k·F + frame.
        by_sample, n_frames = tab_s.T, tab_s.shape[0]
        k = np.count_nonzero(by_sample[1:-1] <= s, axis=0)
        flat = k * n_frames + np.arange(n_frames)
        rows_s, rows_v = by_sample.reshape(-1), table.speed.T.reshape(-1)
        s0, s1 = rows_s[flat], rows_s[flat + n_frames]
        v0, v1 = rows_v[flat], table.end_speed.T.reshape(-1)[flat]
    elif tab_s.shape[:-1] == lead and table.speed.shape == tab_s.shape:
        # One table row per query (an animated curve): flat indices into the (…, K) rows.
        k = np.count_nonzero(tab_s[..., 1:-1] <= s[..., None], axis=-1)   # 0..K-2
        row = np.arange(k.size).reshape(lead)
        flat = (row * tab_s.shape[-1] + k).reshape(-1)
        rows_s, rows_v = tab_s.reshape(-1), table.speed.reshape(-1)
        s0, s1 = rows_s[flat].reshape(lead), rows_s[flat + 1].reshape(lead)
        v0 = rows_v[flat].reshape(lead)
        v1 = table.end_speed.reshape(-1)[(row * (tab_s.shape[-1] - 1) + k).reshape(-1)].reshape(lead)
    else:
        tab_s = np.broadcast_to(tab_s, (*lead, tab_s.shape[-1]))
        speed = np.broadcast_to(table.speed, tab_s.shape)
        end_speed = np.broadcast_to(table.end_speed, (*lead, tab_s.shape[-1] - 1))
        k = np.count_nonzero(tab_s[..., 1:-1] <= s[..., None], axis=-1)   # 0..K-2
        take = lambda a, off: np.take_along_axis(a, (k + off)[..., None], axis=-1)[..., 0]  # noqa: E731
        s0, s1, v0, v1 = take(tab_s, 0), take(tab_s, 1), take(speed, 0), take(end_speed, 0)
    u0, u1 = table.u[k], table.u[k + 1]
    # Followed by exact steps, the cubic needs solving only to well below the table's own
    # O(h⁴) error (:func:`_hermite_guess`); alone, to convergence.
    root = _hermite_guess if exact_steps else _hermite_root
    u = u0 + (u1 - u0) * root(s0, s1, v0, v1, u1 - u0, s)
    if exact_steps and _frame_aligned_polynomial(table, lead):
        return _exact_steps_framed(table, k, u0, u1, u, s0, s, exact_steps)
    if exact_steps:
        cvs = table.cvs[..., None, :, :]
        w = None if table.weights is None else np.asarray(table.weights)[..., None, :]
        for _ in range(exact_steps):
            # 3-point Gauss–Legendre over [u0, u] (part of one table piece) is exact to degree 5.
            nodes = np.concatenate([u0[..., None] + (u - u0)[..., None] * _GL3_X, u[..., None]], axis=-1)
            sp = np.linalg.norm(curve_derivative(cvs, table.knots, table.degree, nodes, 1, w), axis=-1)
            s_u = s0 + (sp[..., :-1] @ _GL3_W) * (u - u0)
            ok = sp[..., -1] > 1e-12
            step = np.where(ok, (s_u - s) / np.where(ok, sp[..., -1], 1.0), 0.0)
            u = np.clip(u - step, u0, u1)
    return u


def _frame_aligned_polynomial(table: ArcLengthTable, lead: tuple) -> bool:
    """True when the table's curve is polynomial with one frame axis matching the queries (F,)."""
    cvs = table.cvs
    return table.weights is None and cvs.ndim == 3 and lead == cvs.shape[:1]


def _derivative_planes(planes: np.ndarray, kn: _Knots) -> np.ndarray:
    """Per-frame power coefficients of C'(u) on every span: (d, S, p, F) float64.

    On span s, ``C'(u) = Σ_m planes[c, s, m] · t^m`` with ``t = (u - breaks[s]) / h_s``
    (coordinate c, one value per frame): a constant (S·p, n) matrix applied to each
    coordinate's (n, F) control-point plane (``planes`` (d, n, F), :func:`_coordinate_planes`),
    so a frame's derivative anywhere on a span is a Horner step on (F,) arrays instead of a
    basis evaluation and a CV gather.
    """
    sp = _span_polys(kn)
    p = kn.degree
    n_span = len(sp.inv_h)
    coef = _derivative_coeffs(sp, 1)[:, 1, :p, :] * sp.inv_h[:, None, None]    # (S, p, p+1)
    mat = np.zeros((n_span, p, kn.n_cv))
    for s in range(n_span):
        mat[s, :, sp.first[s]:sp.first[s] + p + 1] = coef[s]
    return (mat.reshape(-1, kn.n_cv) @ planes).reshape(planes.shape[0], n_span, p, planes.shape[-1])


def _differentiate_planes(span_planes: np.ndarray, kn: _Knots, spans=slice(None)) -> np.ndarray:
    """C'\'s span polynomials (d, S', p, F) on ``spans`` (an index array or a slice; all S by
    default) from C\'s (d, S, p+1, F) (:func:`span_coefficient_planes`):
    ``d/du Σ_m c_m t^m = Σ_m (m+1) c_{m+1} t^m / h_s``."""
    sp = _span_polys(kn)
    p = span_planes.shape[2] - 1
    factor = np.arange(1, p + 1)[None, :, None] * sp.inv_h[spans, None, None]    # (S', p, 1)
    if not isinstance(spans, slice) and len(spans) and np.all(np.diff(spans) == 1):
        spans = slice(spans[0], spans[-1] + 1)      # a run of spans: a view, not a gathered copy
    return span_planes[:, spans, 1:] * factor


def _span_squares(q: np.ndarray, scale: np.ndarray, span: np.ndarray, frame: np.ndarray):
    """The |C'|² polynomials of frames ``frame`` (n,) on their spans ``span`` (n,): coefficients
    (2p-1, n) (row m: the t^m coefficient) and scale (n,), gathered from ``q`` (S, 2p-1, F),
    ``scale`` (S, F) (:func:`_square_coefficients`), each with one flat gather."""
    n_q, n_frames = q.shape[1], q.shape[2]
    row = span * n_frames + frame                                                # (span, frame) in (S, F)
    base = row + (span * (n_q - 1)) * n_frames                                   # coefficient 0 in q
    return q.reshape(-1).take(base + (np.arange(n_q) * n_frames)[:, None]), scale.reshape(-1).take(row)


def _span_speed(squares, planes: np.ndarray, span: np.ndarray, frame: np.ndarray, t: np.ndarray) -> np.ndarray:
    """|C'| at local parameters ``t`` (n,) or (k, n) (nodes first: every operation runs along
    the queries) of frames ``frame`` (n,) on spans ``span`` (n,), from their gathered |C'|²
    polynomials ``squares`` (:func:`_span_squares`); where those cancel (near a cusp), from
    C'\'s span polynomials ``planes`` (d, S, p, F) (:func:`_derivative_planes`) by Horner."""
    coef, sc = squares
    n_q = len(coef)
    v = coef[-1] * np.ones(t.shape) if n_q == 1 else coef[-1] * t + coef[-2]
    for m in range(n_q - 3, -1, -1):
        v *= t
        v += coef[m]
    small = v <= _SQUARE_CANCELLATION * sc
    if small.any():
        at = np.nonzero(small)
        col, tt = at[-1], t[at]
        d, n_span, p, n_frames = planes.shape
        base = span[col] * (p * n_frames) + frame[col]
        flat = planes.reshape(-1)
        total = 0.0
        for c in range(d):
            der = flat[base + (c * n_span * p + p - 1) * n_frames]
            for m in range(p - 2, -1, -1):
                der = der * tt + flat[base + (c * n_span * p + m) * n_frames]
            total = total + der * der
        v[at] = total
    return np.sqrt(v, out=v)


def _exact_steps_framed(table: ArcLengthTable, k, u0, u1, u, s0, s, steps: int) -> np.ndarray:
    """The exact Newton steps of :func:`u_at_arc_length` for an animated polynomial curve
    whose frames match the queries: the same iteration (3-point Gauss–Legendre of |C'|
    over [u0, u], then ``u -= (s(u) - s)/|C'(u)|``, clipped to the table piece), with |C'|
    from per-frame span polynomials of |C'|² (Horner on (F,) arrays; where they cancel,
    from C' itself, as the table does). All four nodes lie on the span of the piece's start,
    except u at the piece's end, which reads the next span as a direct evaluation does."""
    kn = _prepare(table.knots, table.degree)
    sp = _span_polys(kn)
    planes = (table.derivative_planes if table.derivative_planes is not None
              else _derivative_planes(_coordinate_planes(table.cvs), kn))        # (d, S, p, F)
    q, scale = table.square_planes if table.square_planes is not None else _square_coefficients(planes)
    frame = np.arange(planes.shape[-1])
    piece_span = _span_of(table.u[:-1], sp.breaks)
    span = piece_span[k]                                                         # (F,)
    own = _span_squares(q, scale, span, frame)
    brk, inv_h = sp.breaks[span], sp.inv_h[span]
    for _ in range(steps):
        u_span = _span_of(u, sp.breaks)
        speed = None
        if np.any(u_span != span):   # u at a span break: |C'(u)| on the next span, as curve_derivative reads it
            speed = _span_speed(_span_squares(q, scale, u_span, frame), planes, u_span, frame,
                                (u - sp.breaks[u_span]) * sp.inv_h[u_span])
        u = _framed_exact_step(own, planes, span, frame, brk, inv_h, u0, u1, s0, s, u, speed)
    return u


def _framed_exact_step(own, planes, span, frame, brk, inv_h, u0, u1, s0, s, u, speed=None) -> np.ndarray:
    """One exact Newton step ``u -= (s(u) - s)/|C'(u)|`` for queries (n,) on frames ``frame``
    (n,) of an animated polynomial curve, clipped to their table pieces [u0, u1] (n,) on spans
    ``span`` (n,) (starting at ``brk``, 1/width ``inv_h``): s(u) = s0 + 3-point Gauss–Legendre
    of |C'| over [u0, u] (exact to degree 5 on part of one piece), |C'| from the spans' gathered
    |C'|² polynomials ``own`` (:func:`_span_squares`; where they cancel from C'\'s ``planes``,
    :func:`_span_speed`). |C'(u)| is read on the same span unless ``speed`` (n,) gives it."""
    t0 = (u0 - brk) * inv_h                                                      # piece start, local
    t = (u - brk) * inv_h
    nodes = t0 + (t - t0) * _GL3_X[:, None]                                      # (3, n)
    if speed is None:
        at = _span_speed(own, planes, span, frame, np.concatenate([nodes, t[None]]))
        at, speed = at[:-1], at[-1]
    else:
        at = _span_speed(own, planes, span, frame, nodes)
    s_u = s0 + (_GL3_W @ at) * (u - u0)
    ok = speed > 1e-12
    step = (s_u - s) / (speed if ok.all() else np.where(ok, speed, 1.0))
    if not ok.all():
        step[~ok] = 0.0
    return np.minimum(np.maximum(u - step, u0), u1)


def u_at_fraction(table: ArcLengthTable, fraction, exact_steps: int = 0) -> np.ndarray:
    """Parameter at ``fraction`` (0..1) of the total arc length: (...,) float64."""
    return u_at_arc_length(table, np.asarray(fraction, dtype=np.float64) * table.length, exact_steps)


def arc_length_at_u(table: ArcLengthTable, u) -> np.ndarray:
    """Arc length from the start to parameter ``u`` by cubic Hermite on the table: (...,)."""
    u = np.clip(np.asarray(u, dtype=np.float64), table.u[0], table.u[-1])
    if len(table.u) < 2:
        return np.zeros(np.broadcast_shapes(u.shape, table.s.shape[:-1]))
    k = np.clip(np.searchsorted(table.u, u, side="right") - 1, 0, len(table.u) - 2)
    lead = np.broadcast_shapes(u.shape, table.s.shape[:-1])
    k = np.broadcast_to(k, lead)
    tab_s = np.broadcast_to(table.s, (*lead, table.s.shape[-1]))
    speed = np.broadcast_to(table.speed, tab_s.shape)
    end_speed = np.broadcast_to(table.end_speed, (*lead, tab_s.shape[-1] - 1))
    take = lambda a, off: np.take_along_axis(a, (k + off)[..., None], axis=-1)[..., 0]  # noqa: E731
    u0, u1 = table.u[k], table.u[k + 1]
    h = u1 - u0
    t = (np.broadcast_to(u, lead) - u0) / h
    t2, t3 = t * t, t * t * t
    return ((2 * t3 - 3 * t2 + 1) * take(tab_s, 0) + (t3 - 2 * t2 + t) * h * take(speed, 0)
            + (-2 * t3 + 3 * t2) * take(tab_s, 1) + (t3 - t2) * h * take(end_speed, 0))


def _span_column_speeds(cvs: np.ndarray, kn: _Knots, spans, per_span: int) -> tuple[np.ndarray, np.ndarray]:
    """|C'| on the spans ``spans`` (an index array or a slice) of a constant polynomial curve
    ``cvs`` (n, d), each span cut into ``per_span`` equal pieces: ``(Σ_g w_g |C'|`` over each
    piece's 5 Gauss–Legendre nodes (per_span, S'), |C'| at the piece ends (per_span + 1, S')).
    The spans are the columns of one |C'|² polynomial (:func:`_speeds_on_span`), read at the
    same local nodes on every span: one small product for all of them instead of a basis
    evaluation per node."""
    nodes = ((np.arange(per_span)[:, None] + _GL_X) / per_span).ravel()
    # C' on the spans as the columns of one span polynomial: (d, p, S')
    coef = np.moveaxis(_derivative_planes(_coordinate_planes(cvs), kn)[..., 0][:, spans], 1, 2)
    q, scale = _square_coefficients(coef[:, None])
    sums = _GL_W @ _speeds_on_span(nodes, q[0], scale[0], coef).reshape(per_span, len(_GL_W), -1)
    return sums, _speeds_on_span(np.arange(per_span + 1) / per_span, q[0], scale[0], coef)


@dataclass(frozen=True, eq=False)
class _StillSpans:
    """The dense arc-length table of the spans of an animated curve that do not move
    (:func:`_still_spans_table`); read-only arrays."""

    u: np.ndarray         #: (K,) piece ends, the still spans' in order
    s: np.ndarray         #: (K,) cumulative length over the still spans only
    width: np.ndarray     #: (K-1,) each piece's width in u
    cubic: tuple          #: (c1, c2, c3, span) (K-1,) each: the pieces' Hermite cubics (:func:`_hermite_coefficients`)
    offset: np.ndarray    #: (S,) each span's start in ``s``
    length: np.ndarray    #: (S,) each span's length (0 on moving spans)
    first: np.ndarray     #: (B+1,) the piece at or below each of B+1 evenly spaced lengths (a query's bucket)
    per_length: float     #: buckets per unit length


@lru_cache(maxsize=64)
def _still_spans_table(knot_bytes: bytes, degree: int, moving: bytes, used: bytes, cv_bytes: bytes,
                       cv_shape) -> _StillSpans:
    """The dense arc-length table of the spans of a curve that do not move (``moving`` (S,)
    bool, as bytes), from their control points (``used`` (n,) bool, the CVs they read; their
    values ``cv_bytes``, ``cv_shape`` (k, d)) and the Maya-form knots ``knot_bytes``, with
    4·K buckets of evenly spaced lengths (a query's bucket: a start at most a few pieces short
    of its own, a search without bisection). Cached: every chunk and evaluation asks again."""
    kn = _prepare_cached(knot_bytes, degree)
    sp = _span_polys(kn)
    still = np.flatnonzero(~np.frombuffer(moving, dtype=bool))
    cvs = np.zeros((kn.n_cv, cv_shape[1]))
    cvs[np.frombuffer(used, dtype=bool)] = np.frombuffer(cv_bytes, dtype=np.float64).reshape(cv_shape)
    n_span = len(sp.inv_h)
    h = 1.0 / sp.inv_h[still]
    per_span = dense_samples_per_span(n_span)
    ends = np.arange(per_span + 1) / per_span
    piece, end_speed = _span_column_speeds(cvs, kn, still, per_span)
    piece *= h / per_span                                                               # (per_span, S_still)
    cum = np.zeros((per_span + 1, len(still)))
    np.cumsum(piece, axis=0, out=cum[1:])
    offset, length = np.zeros(n_span), np.zeros(n_span)
    length[still] = cum[-1]
    offset[still] = np.cumsum(cum[-1]) - cum[-1]
    u_all = (sp.breaks[still] + h * ends[:, None]).T.ravel()
    s_all = (cum + offset[still]).T.ravel()
    v_all = end_speed.T.ravel()
    width = np.diff(u_all)
    cubic = _hermite_coefficients(s_all[:-1], s_all[1:], v_all[:-1], v_all[1:], width)
    first, per_length = _length_buckets(s_all, float(length.sum()))
    for a in (u_all, s_all, width, offset, length, first) + cubic:
        a.setflags(write=False)
    return _StillSpans(u_all, s_all, width, cubic, offset, length, first, per_length)


#: Pieces per span of the per-frame tables of moving spans in :class:`FramedArcLength`
#: (5-point Gauss–Legendre on each, as the animated :func:`arc_length_table`).
_FRAMED_PIECES = 4


class FramedArcLength:
    """Arc length of an animated polynomial curve (cvs (F, n, d)), span by span, for one
    fraction query per frame: what a motionPath in fractionMode asks of its curve.

    - Spans whose C' is the same in every frame (control points that stay put,
      :func:`_moving_spans`) are tabulated once, densely (as a constant curve: up to 256 Gauss–Legendre pieces per
      span): their lengths are exact to rounding and their inversion table-accurate.
    - Moving spans get a per-frame table of :data:`_FRAMED_PIECES` pieces per span, from
      their per-frame |C'|² polynomials (the animated :func:`arc_length_table`'s
      quadrature); a query landing there is inverted on that table's cubic Hermite and
      finished by one exact Newton step on the curve (``u_at_fraction(..., exact_steps=1)``).
    - ``length`` (F,): the total length. Per frame, the queries first find their span from
      the span lengths (S + 1 running sums), so nothing per frame is built or searched on
      the spans that do not move.

    Accuracy (arc length at the result against a dense quadrature, relative to the length;
    tests/math/test_nurbs.py): ~1e-12 on curves whose spans do not move; with moving spans
    the per-frame table's quadrature error of their lengths (typically 1e-10..1e-8, up to
    ~1e-6 on wiggly spans and ~1e-4 near cusps), as the per-frame table path — never worse.
    """

    def __init__(self, cvs, knots, degree: int, span_planes=None):
        cvs = np.asarray(cvs, dtype=np.float64)
        kn = _prepare(knots, degree)
        _check_cv_count(cvs.shape[-2], kn)
        sp = _span_polys(kn)
        n_span, n_frames = len(sp.inv_h), cvs.shape[0]
        if span_planes is None:
            span_planes = span_coefficient_planes(cvs, knots, degree)              # (d, S, p+1, F)
        moving = _moving_spans(span_planes[:, :, 1:])
        moving = np.ones(n_span, dtype=bool) if moving is None else moving
        # C' and |C'|² per frame on the moving spans only (the others are tabulated once)
        mv = np.flatnonzero(moving)
        self._planes = _differentiate_planes(span_planes, kn, mv)                       # (d, M, p, F)
        self._squares = _square_coefficients(self._planes)                               # (M, 2p-1, F), (M, F)
        self._sp, self._moving, self._frames = sp, moving, n_frames
        self._slot = np.cumsum(moving) - 1                                               # span → moving index
        self._local_s = self._moving_tables(1.0 / sp.inv_h[mv])                          # (M, P+1, F)
        lengths = [self._local_s[j, -1] if m else None for j, m in zip(self._slot, moving)]    # (F,) each
        self._still = None
        if not moving.all():
            # the same still spans in every chunk and evaluation: built once for their CVs
            used = np.zeros(cvs.shape[-2], dtype=bool)
            for first in sp.first[~moving]:
                used[first:first + kn.degree + 1] = True
            key = np.ascontiguousarray(cvs[0, used])
            self._still = _still_spans_table(np.ascontiguousarray(knots, dtype=np.float64).tobytes(), kn.degree,
                                             moving.tobytes(), used.tobytes(), key.tobytes(), key.shape)
            for s_idx in np.flatnonzero(~moving):
                lengths[s_idx] = self._still.length[s_idx]
        self._starts = _running_sum(lengths, np.empty((n_span + 1, n_frames)))         # (S+1, F)
        #: total length per frame (F,)
        self.length = self._starts[-1]

    def _moving_tables(self, widths):
        """Per-frame cumulative length at the ``_FRAMED_PIECES`` + 1 piece ends of each moving
        span (widths (M,) in u): (M, P+1, F), 0 at the span's start. (|C'| at the piece ends,
        the Hermite slopes, is read for the queried piece only.)"""
        pieces = _FRAMED_PIECES
        q, scale = self._squares
        n_moving = len(widths)
        nodes = ((np.arange(pieces)[:, None] + _GL_X) / pieces).ravel()
        local_s = np.empty((n_moving, pieces + 1, self._frames))
        for j in range(n_moving):                        # over moving spans, not frames
            at = _speeds_on_span(nodes, q[j], scale[j], self._planes[:, j])
            piece = _GL_W @ at.reshape(pieces, len(_GL_W), -1)                          # (P, F)
            piece *= widths[j] / pieces
            _running_sum(piece, local_s[j])
        return local_s

    def u_at_fraction(self, fraction) -> np.ndarray:
        """Parameter at ``fraction`` (F,) (one per frame, in 0..1) of each frame's length: (F,)."""
        n_frames = self._frames
        target = np.asarray(fraction, dtype=np.float64) * self.length
        # the span of each query: the last whose start lies below it (a zero-length curve: the first)
        span = np.count_nonzero(self._starts[1:-1] < target, axis=0)
        frame = np.arange(n_frames)
        local = target - self._starts.reshape(-1).take(span * n_frames + frame)
        on_moving = self._moving.take(span)
        if on_moving.all():
            return self._on_moving(frame, span, local)
        if not on_moving.any():
            return self._on_still(span, local)
        u = np.empty(n_frames)
        still = np.flatnonzero(~on_moving)
        u[still] = self._on_still(span.take(still), local.take(still))
        mov = np.flatnonzero(on_moving)
        u[mov] = self._on_moving(mov, span.take(mov), local.take(mov))
        return u

    def _on_still(self, span, local):
        """Parameters (n,) at arc length ``local`` (n,) from the start of still span ``span``
        (n,), on the dense table (where the moving spans take no length)."""
        st = self._still
        s = st.offset.take(span) + np.minimum(np.maximum(local, 0.0), st.length.take(span))
        k = _bucket_piece(st.s, st.first, st.per_length, s)
        # dense pieces: the inverse Hermite guess is within ~1e-8 of a piece, one Newton step squares that
        tau = _hermite_newton(st.s.take(k) - s, *(c.take(k) for c in st.cubic), iterations=1)
        return st.u.take(k) + st.width.take(k) * tau

    def _on_moving(self, frame, span, local):
        """Parameters (n,) at arc length ``local`` (n,) from the start of moving span ``span``
        (n,) on frames ``frame`` (n,): the piece on the per-frame table, its cubic Hermite,
        then one exact Newton step (:func:`_framed_exact_step`)."""
        pieces, n_frames = _FRAMED_PIECES, self._frames
        sp = self._sp
        slot = self._slot.take(span)
        base = slot * ((pieces + 1) * n_frames) + frame                                 # row 0 of the table
        s_flat = self._local_s.reshape(-1)
        local = np.minimum(np.maximum(local, 0.0), s_flat.take(base + pieces * n_frames))
        # the piece: the interior ends at or below the query, counted
        inner = s_flat.take(base + (np.arange(1, pieces) * n_frames)[:, None])           # (P-1, n)
        piece = np.count_nonzero(inner <= local, axis=0)
        row = base + piece * n_frames
        s0, s1 = s_flat.take(row), s_flat.take(row + n_frames)
        own = _span_squares(*self._squares, slot, frame)
        t0 = piece / pieces
        v0, v1 = _span_speed(own, self._planes, slot, frame, np.stack([t0, t0 + 1.0 / pieces]))
        brk, inv_h = sp.breaks.take(span), sp.inv_h.take(span)
        width = 1.0 / (pieces * inv_h)
        u0 = brk + t0 / inv_h
        u = u0 + width * _hermite_guess(s0, s1, v0, v1, width, local)
        return _framed_exact_step(own, self._planes, slot, frame, brk, inv_h, u0, u0 + width, s0, local, u)


# --------------------------------------------------------------------------- closest points

def _flatten_queries(cvs: np.ndarray, q: np.ndarray, core: int):
    """Broadcast queries (..., d) against cvs (..., *core_shape) and flatten both to N rows.

    Returns (lead shape, q (N, d), cvs (core...) if constant else (N, core...))."""
    lead = np.broadcast_shapes(q.shape[:-1], cvs.shape[:cvs.ndim - core])
    n = int(np.prod(lead, dtype=np.int64))
    qf = np.broadcast_to(q, lead + q.shape[-1:]).reshape(n, q.shape[-1])
    if cvs.ndim == core:
        return lead, qf, cvs
    core_shape = cvs.shape[cvs.ndim - core:]
    return lead, qf, np.broadcast_to(cvs, lead + core_shape).reshape((n,) + core_shape)


def _nearest_sample(samples: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Index of the nearest sample for each query: samples (K, d) or (N, K, d), q (N, d)."""
    if samples.ndim == 2:   # |q|² − 2 q·s + |s|²: one matrix product for all queries
        d2 = np.sum(samples * samples, axis=-1) - 2.0 * (q @ samples.T)
    else:
        d2 = np.sum((samples - q[:, None, :]) ** 2, axis=-1)
    return np.argmin(d2, axis=-1)


def _batched_samples(basis: np.ndarray, flat_cvs: np.ndarray) -> np.ndarray:
    """Points at constant sample parameters for every batch row: basis (K, m) and
    flat_cvs (N, m, d) → (N, K, d), as one (K, m) @ (m, N·d) matrix product."""
    n, m, d = flat_cvs.shape
    pts = basis @ np.transpose(flat_cvs, (1, 0, 2)).reshape(m, n * d)      # (K, N·d)
    return np.transpose(pts.reshape(len(basis), n, d), (1, 0, 2))


def closest_point_on_curve(cvs, knots, degree: int, points, weights=None, periodic: bool = False,
                           samples_per_span: int = 8, iterations: int = 20):
    """Closest point on a curve to query points.

    ``cvs`` (..., n_cv, d), ``points`` (..., d) broadcast together. Returns
    ``(u (...,), position (..., d), distance (...,))``. A dense sample of the curve
    (constant parameters) gives the starting parameter, then Newton's method on
    f(u) = C'(u)·(C(u) − q) runs for all unconverged queries at once, clamped (or
    wrapped) to the domain; steps that would increase the distance are halved.
    """
    cvs = np.asarray(cvs, dtype=np.float64)
    q0 = np.asarray(points, dtype=np.float64)
    w0 = None if weights is None else np.broadcast_to(weights, cvs.shape[:-1])
    lead, q, cv = _flatten_queries(cvs, q0, 2)
    w = None if w0 is None else (w0 if cv.ndim == 2 else np.broadcast_to(w0, lead + w0.shape[-1:]).reshape(
        cv.shape[:-1]))
    lo, hi = knot_domain(knots, degree)
    us = _sample_params(knots, degree, samples_per_span)
    grid_ders = None
    if cv.ndim == 2:
        grid_ders = curve_derivatives(cv, knots, degree, us, 2, w)       # reused as first evaluation
        samples = grid_ders[0]
    elif w is None:
        samples = _batched_samples(basis_functions(us, knots, degree), cv)
    else:
        samples = curve_point(cv[:, None], knots, degree, us, w[:, None])
    best = _nearest_sample(samples, q)
    u = us[best]

    def evaluate(idx, uu):
        c = cv if cv.ndim == 2 else cv[idx]
        ww = w if (w is None or w.ndim == 1) else w[idx]
        ders = curve_derivatives(c, knots, degree, uu, 2, ww, periodic)
        r = ders[0] - q[idx]
        return ders, r, np.sum(r * r, axis=-1)

    everyone = np.arange(len(q))
    if grid_ders is not None:
        ders = grid_ders[:, best]
        r = ders[0] - q
        dist2 = np.sum(r * r, axis=-1)
    else:
        ders, r, dist2 = evaluate(everyone, u)
    pos = ders[0].copy()
    active = everyone
    for _ in range(iterations):
        if not len(active):
            break
        d1, d2_, ra = ders[1], ders[2], r
        f = np.sum(d1 * ra, axis=-1)
        df = np.sum(d2_ * ra, axis=-1) + np.sum(d1 * d1, axis=-1)
        fallback = np.maximum(np.sum(d1 * d1, axis=-1), _EPS)
        step = np.where(df > _EPS, f / np.where(df > _EPS, df, 1.0), f / fallback)
        trying = np.arange(len(active))
        new_ders, new_r = ders, r
        for halving in range(5):
            idx = active[trying]
            cand = clamp_parameter(u[idx] - step[trying], knots, degree, periodic)
            c_ders, c_r, c_d2 = evaluate(idx, cand)
            better = c_d2 <= dist2[idx] + 1e-13 * (1.0 + dist2[idx])  # roundoff slack
            if halving == 0 and better.all():      # the usual case: every full step improved
                u[idx], dist2[idx], pos[idx] = cand, c_d2, c_ders[0]
                new_ders, new_r = c_ders, c_r
                trying = trying[:0]
                break
            ok = trying[better]
            u[active[ok]] = cand[better]
            dist2[active[ok]] = c_d2[better]
            pos[active[ok]] = c_ders[0][better]
            new_ders = new_ders.copy() if new_ders is ders else new_ders
            new_ders[:, ok] = c_ders[:, better]
            new_r = new_r.copy() if new_r is r else new_r
            new_r[ok] = c_r[better]
            trying = trying[~better]
            if not len(trying):
                break
            step[trying] *= 0.5
        moved = np.abs(step) > 1e-7 * (hi - lo)      # quadratic convergence: error ~ step²
        moved[trying] = False                 # no improving step: converged (or stuck)
        active, ders, r = active[moved], new_ders[:, moved], new_r[moved]
    return u.reshape(lead), pos.reshape(lead + q.shape[-1:]), np.sqrt(dist2).reshape(lead)


def interpolate_strided(samples, stride: int, count: int) -> np.ndarray:
    """(count,) values at frames 0 … count−1 of the Catmull–Rom spline through ``samples``
    (S ≥ 2,) solved at frames 0, stride, 2·stride, … (ends extended linearly; held after the
    last sample): warm-start parameters for the frames between a few solved ones. Exact for
    linear motion; error ~stride³ for smooth motion (linear interpolation's: ~stride²)."""
    samples = np.asarray(samples, dtype=np.float64)
    last = len(samples) - 1
    ext = np.concatenate([[2.0 * samples[0] - samples[1]], samples, [2.0 * samples[-1] - samples[-2]]])
    p0, p1, p2, p3 = (ext[k:k + last, None] for k in range(4))                 # (S−1, 1): segment by segment
    t = np.arange(stride) / stride                                             # each segment's frames
    inner = p1 + 0.5 * t * ((p2 - p0) + t * ((2.0 * p0 - 5.0 * p1 + 4.0 * p2 - p3) + t * (3.0 * (p1 - p2) + p3 - p0)))
    out = np.empty(count)
    k = min(count, last * stride)
    out[:k] = inner.reshape(-1)[:k]
    out[k:] = samples[-1]
    return out


def closest_point_on_surface(cvs, knots_u, knots_v, degree_u: int, degree_v: int, points,
                             weights=None, periodic_u: bool = False, periodic_v: bool = False,
                             samples_per_span: int = 4, iterations: int = 20, guess=None,
                             partials: bool = False):
    """Closest point on a surface to query points.

    ``cvs`` (..., n_u, n_v, d), ``points`` (..., d). Returns ``(u, v, position (..., d),
    distance)``, and with ``partials`` also ``(S_u, S_v)`` (..., d) each at the result (the
    closest point's tangents, from the solve: no second evaluation for its normal).

    Newton: a projected 2-D Newton step on the gradient of ½|S − q|² (Hessian
    [[S_u·S_u + S_uu·r, S_u·S_v + S_uv·r], …]) runs for all unconverged queries at once,
    halving steps that would increase the distance and using a gradient step where the
    Hessian is not positive definite; a parameter held on a domain bound whose descent
    points outward gets a 1-D step in the other one.

    Global search (no ``guess``): Newton from the nearest point of a parameter grid
    (``samples_per_span`` per span); then, best first, Newton again from the nearest sample
    of every cell that may hold a closer point, and a last cell-constrained solve in the
    most doubtful cells left. A cell is ruled out when its Bézier bound (box, or half-space
    along the residual) is no nearer than the result so far, or (polynomial, constant
    surfaces) when it cannot hold a minimum of the distance at all: a gradient component
    keeps one sign over it (Bernstein bound), or the distance is strictly convex on the
    rectangle it spans with the result's cell (Hessian bound) so the result is the only
    minimum there. Off-surface queries, whose boxes all come near, thus need few restarts.
    This escapes the local minima a single start falls into on strongly curved or folded
    surfaces (tested against dense brute force).

    ``guess`` = (u0, v0), arrays broadcasting against the queries' leading axes: Newton
    starts there for every query (no grid), and only the queries whose result did not
    converge, or that some other cell's bound comes nearer than, get the global search.
    The result is never farther than the global search's.

    Shortcuts that keep the result: a point within 1e-11 of the surface's coordinate scale
    from its query (a rider on the surface) is the global minimum up to that roundoff, so it
    takes no further step and no bound, in the global search as after a guess; and a Newton
    step below 1e-6 of the domain (converged: the parameter is then off by ~1e-12) is taken
    on the second-order Taylor expansion already at hand instead of a new evaluation.

    A constant ruled surface (polynomial, open, degree 1 with 2 CVs in one direction: the
    ribbon) takes :mod:`autorig.math.nurbs_closest` first: the closest linear parameter in
    closed form, 1-D Newton in the other and convexity certificates; only the queries they
    cannot settle get the search above. An animated one (a skinned ribbon, one CV set per
    frame) takes the same 1-D Newton on each query's own frame
    (:func:`autorig.math.nurbs_closest_frames.solve_ruled_frames`): the queries it brings onto the
    surface are settled (the on-surface shortcut below), and so are the local minima its cell
    bounds, common to all frames and widened by the CVs' motion, prove global; the others get
    the search above.
    A constant polynomial open surface of degree >= 2 both ways (a bicubic patch) takes
    :func:`autorig.math.nurbs_closest_patch.solve_patch`: Newton from a sample grid, certified
    global per box of query space (the gradient and Hessian of the distance are affine in the
    query, so a bound at a box's corners holds inside it); its open queries get the search above.
    """
    cvs = np.asarray(cvs, dtype=np.float64)
    q0 = np.asarray(points, dtype=np.float64)
    lead, q, cv = _flatten_queries(cvs, q0, 3)
    w = None
    if weights is not None:
        w0 = np.broadcast_to(weights, cvs.shape[:-1])
        w = w0 if cv.ndim == 3 else np.broadcast_to(w0, lead + w0.shape[-2:]).reshape(cv.shape[:-1])
    if len(q) == 0:   # an empty batch: nothing to search (the solvers assume at least one query)
        out = (np.zeros(lead), np.zeros(lead), np.zeros(lead + q.shape[-1:]), np.zeros(lead))
        return out + (np.zeros(lead + q.shape[-1:]), np.zeros(lead + q.shape[-1:])) if partials else out
    if guess is not None:
        guess = tuple(np.broadcast_to(np.asarray(g, dtype=np.float64), lead).reshape(-1) for g in guess)
    from autorig.math import nurbs_closest, nurbs_closest_frames, nurbs_closest_patch, nurbs_search  # (they import this module)
    ruled = nurbs_closest.ruled_direction(cv.shape[-3:], int(degree_u), int(degree_v), w, periodic_u, periodic_v)
    if ruled is not None and cv.ndim == 3:      # degree 1 with 2 CVs in one direction: a 1-D problem
        u, v, pos, dist2, part = nurbs_closest.solve_ruled(cv, q, knots_u, knots_v, int(degree_u), int(degree_v),
                                                           ruled, samples_per_span, iterations, guess)
    elif ruled is not None:     # an animated ribbon: the 1-D solve for queries on it, per frame
        u, v, pos, dist2, part = nurbs_closest_frames.solve_ruled_frames(cv, q, knots_u, knots_v, int(degree_u),
                                                                         int(degree_v), ruled, samples_per_span,
                                                                         iterations, guess)
    elif nurbs_closest_patch.patch_solvable(cv.shape, int(degree_u), int(degree_v), w, periodic_u, periodic_v):
        # constant, polynomial, open, degree >= 2 both ways: certified per box of queries
        u, v, pos, dist2, part = nurbs_closest_patch.solve_patch(cv, q, knots_u, knots_v, int(degree_u),
                                                                 int(degree_v), samples_per_span, iterations, guess)
    else:
        search = nurbs_search.SurfaceSearch(cv, w, q, knots_u, knots_v, int(degree_u), int(degree_v), periodic_u, periodic_v,
                                 samples_per_span, iterations)
        if guess is None:
            u, v, pos, dist2, part = search.full_search(np.arange(len(q)))
        else:
            u, v, pos, dist2, part, _ = search.warm_search(*guess)
    out = (u.reshape(lead), v.reshape(lead), pos.reshape(lead + q.shape[-1:]), np.sqrt(dist2).reshape(lead))
    if partials:
        out += (part[0].reshape(lead + q.shape[-1:]), part[1].reshape(lead + q.shape[-1:]))
    return out

