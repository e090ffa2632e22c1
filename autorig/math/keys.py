"""animCurve evaluation: Maya's keyframe curves, with Maya's tangent types and infinities.

A curve is a list of keys ``(time, value)`` with an in- and an out-tangent type
per key. Tangent types become slopes (value per unit of time) once, in
:func:`compute_slopes`; :func:`evaluate_curve` then evaluates every query time at
once: ``np.searchsorted`` finds each time's span, and the span is evaluated as
Maya's (and Autodesk AnimX's) non-weighted curve — a cubic Hermite in time with
the out-slope of its first key and the in-slope of its last key. Weighted
tangents (2-D Bézier spans) are not supported.

Tangent types (names, and Maya's ``keyTanInType``/``keyTanOutType`` enum values):

- ``fixed`` (1): the slope given by the key's tangent ``(x, y)`` (``y / x``).
- ``linear`` (2): the slope toward the neighbouring key on that side (at an end,
  the slope of the one span there). A span is a straight line when the out-tangent
  of its first key and the in-tangent of its last key are both linear.
- ``flat`` (3): slope 0.
- ``spline`` (4, Maya's "smooth"): ``(v[k+1] - v[k-1]) / (t[k+1] - t[k-1])``; an end
  key takes the slope of its one span.
- ``step`` (5, out-tangent): the span holds the first key's value. ``stepnext``
  (10): the span jumps to the last key's value just after the first key.
- ``clamped`` (8): spline, but flat where the key's value is within
  :data:`CLAMPED_TOLERANCE` of a neighbour's (no overshoot between equal keys) [U].
- ``plateau`` (9): flat at the ends and at extremes; otherwise spline, with a side
  made flat if its control point would overshoot the neighbouring key's value [U].
- ``auto`` (18): flat at the ends and at extremes; otherwise the spline slope limited
  to 3× each one-sided slope, so control points never leave the neighbours' value
  range (AnimX ``autoTangent``).

Infinity (``preInfinity``/``postInfinity``; Maya's enum values): ``constant`` (0, hold the
end value), ``linear`` (1, continue along the end key's in/out slope), ``cycle`` (3),
``cycleRelative`` (4, cycle offset by the value change of each cycle), ``oscillate``
(5, back and forth). Maya's legacy value 2 also means constant.

Times are whatever the curve's input is (frames for animCurveT*, the driver's value
for driven keys); tangents are slopes in value per unit of that input.

Several curves that share their key times and tangent types (the X, Y and Z of a clip's
vector channel, as Maya keys translateX/Y/Z) evaluate as one: values ``(n, C)`` give
slopes ``(n, C)`` and, at queries ``(...)``, values ``(..., C)``, each component exactly
as its own curve would (one span search and one set of span cubics for all of them).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "TANGENT_TYPES", "INFINITY_TYPES", "CLAMPED_TOLERANCE", "tangent_code", "infinity_code",
    "compute_slopes", "evaluate_curve", "AnimCurve",
]

#: Maya's tangent-type enum values (MFnAnimCurve::TangentType).
TANGENT_TYPES: dict[str, int] = {
    "fixed": 1, "linear": 2, "flat": 3, "spline": 4, "smooth": 4, "step": 5, "clamped": 8,
    "plateau": 9, "stepnext": 10, "auto": 18,
}
#: Maya's infinity enum values.
INFINITY_TYPES: dict[str, int] = {"constant": 0, "linear": 1, "cycle": 3, "cycleRelative": 4, "oscillate": 5}

#: ``clamped`` keys whose value is this close to a neighbour's get a flat tangent [U].
CLAMPED_TOLERANCE = 0.05

_FIXED, _LINEAR, _FLAT, _SPLINE, _STEP, _CLAMPED, _PLATEAU, _STEPNEXT, _AUTO = 1, 2, 3, 4, 5, 8, 9, 10, 18
_KNOWN_TANGENTS = frozenset(TANGENT_TYPES.values())


def tangent_code(kind) -> int:
    """A tangent type name (``"spline"``) or Maya enum int -> the enum int."""
    if isinstance(kind, str):
        try:
            return TANGENT_TYPES[kind]
        except KeyError:
            raise ValueError(f"unknown tangent type {kind!r}; use one of {', '.join(TANGENT_TYPES)}") from None
    code = int(kind)
    if code not in _KNOWN_TANGENTS:
        raise ValueError(f"unknown tangent type {code}; Maya's values are {sorted(_KNOWN_TANGENTS)}")
    return code


def infinity_code(kind) -> int:
    """An infinity name (``"cycle"``) or Maya enum int -> the enum int (2 becomes 0)."""
    if isinstance(kind, str):
        try:
            return INFINITY_TYPES[kind]
        except KeyError:
            raise ValueError(f"unknown infinity type {kind!r}; use one of {', '.join(INFINITY_TYPES)}") from None
    code = int(kind)
    if code not in (0, 1, 2, 3, 4, 5):
        raise ValueError(f"unknown infinity type {code}; Maya's values are 0..5")
    return 0 if code == 2 else code


def _codes(kinds, n: int) -> np.ndarray:
    """One tangent type for every key, or a sequence of n -> (n,) int8 array (Maya's codes fit a
    byte; one type for every key is one byte broadcast, read-only, so a long clip's curves hold
    no code arrays)."""
    if isinstance(kinds, (str, int, np.integer)):
        return np.broadcast_to(np.int8(tangent_code(kinds)), (n,))
    if isinstance(kinds, np.ndarray) and kinds.dtype.kind in "iu" and kinds.shape == (n,):
        return kinds  # already codes (AnimCurve.from_keys passes them)
    codes = np.array([tangent_code(k) for k in kinds], dtype=np.int8)
    if codes.shape != (n,):
        raise ValueError(f"expected {n} tangent types, got {codes.shape[0]}")
    return codes


def _safe_div(a, b):
    ok = b != 0
    return np.where(ok, a / np.where(ok, b, 1.0), 0.0)


def _per_key(x: np.ndarray, components: tuple) -> np.ndarray:
    """``x (n,)`` (one entry per key or query) viewed as ``(n, 1, ...)`` to broadcast against
    values ``(n, *components)``; ``x`` itself for single curves."""
    return x.reshape(x.shape + (1,) * len(components)) if components else x


def _ends(first, middle: np.ndarray, last) -> np.ndarray:
    """``middle (m, ...)`` with one row of ``first`` before it and one of ``last`` after it (None: no row)."""
    parts = [middle]
    if first is not None:
        parts.insert(0, np.full((1,) + middle.shape[1:], first))
    if last is not None:
        parts.append(np.full((1,) + middle.shape[1:], last))
    return np.concatenate(parts)


def compute_slopes(times, values, in_types="auto", out_types="auto", in_fixed=None, out_fixed=None):
    """Slopes (value per unit time) of each key's in- and out-tangent.

    ``times``: ``(n,)`` key times, ascending; ``values``: ``(n,)`` keys, or ``(n, C)`` for C curves
    sharing those times and tangent types. ``in_types``/``out_types``: one type for all keys or
    ``(n,)`` names/Maya ints. ``in_fixed``/``out_fixed``: slopes of ``values``' shape used where
    the type is ``fixed`` (default 0).
    Returns ``(in_slope, out_slope)`` float64 of ``values``' shape.
    """
    t = np.asarray(times, dtype=np.float64)
    v = np.asarray(values, dtype=np.float64)
    n = t.shape[0]
    kin, kout = _codes(in_types, n), _codes(out_types, n)
    components = v.shape[1:]
    if n == 0:
        return np.zeros(v.shape), np.zeros(v.shape)
    kin, kout = _per_key(kin, components), _per_key(kout, components)
    if n == 1:
        fixed_in = np.zeros(v.shape) if in_fixed is None else np.asarray(in_fixed, dtype=np.float64)
        fixed_out = np.zeros(v.shape) if out_fixed is None else np.asarray(out_fixed, dtype=np.float64)
        return np.where(kin == _FIXED, fixed_in, 0.0), np.where(kout == _FIXED, fixed_out, 0.0)

    dt = np.diff(t)
    dv = np.diff(v, axis=0)
    span = _safe_div(dv, _per_key(dt, components))             # (n-1, ...) slope of each span
    left = np.concatenate([span[:1], span])                    # slope of the span before key k
    right = np.concatenate([span, span[-1:]])                  # slope of the span after key k
    interior = np.zeros(n, dtype=bool)
    interior[1:-1] = True
    interior = _per_key(interior, components)

    # copies: a curve of one type keeps its slopes as they are (never the caller's arrays)
    fixed_in = np.zeros(v.shape) if in_fixed is None else np.array(in_fixed, dtype=np.float64)
    fixed_out = np.zeros(v.shape) if out_fixed is None else np.array(out_fixed, dtype=np.float64)
    slopes_in, slopes_out = {_FIXED: fixed_in, _LINEAR: left}, {_FIXED: fixed_out, _LINEAR: right}
    used = set(np.unique(kin).tolist()) | set(np.unique(kout).tolist())  # only these types are computed
    if not used & {_SPLINE, _CLAMPED, _PLATEAU, _AUTO}:
        return _pick(kin, slopes_in, v.shape), _pick(kout, slopes_out, v.shape)

    # spline: central difference inside, one-sided at the ends
    spline = left.copy()
    spline[-1] = span[-1]
    spline[1:-1] = _safe_div(v[2:] - v[:-2], _per_key(t[2:] - t[:-2], components))
    slopes_in[_SPLINE] = slopes_out[_SPLINE] = spline

    if _AUTO in used:
        # auto: spline limited to 3x each one-sided slope; 0 at extremes and at the ends
        prev3, next3 = 3.0 * left, 3.0 * right
        same_side = (np.sign(prev3) == np.sign(next3)) & (np.sign(spline) == np.sign(next3)) & (next3 != 0) & \
            (prev3 != 0)
        limit = np.minimum(np.abs(prev3), np.abs(next3))
        auto = np.where(interior & same_side, np.sign(spline) * np.minimum(np.abs(spline), limit), 0.0)
        slopes_in[_AUTO] = slopes_out[_AUTO] = auto

    if _CLAMPED in used:
        # clamped: spline, flat where a neighbour's value is within the tolerance
        dv_prev = np.abs(_ends(np.inf, dv, None))
        dv_next = np.abs(_ends(None, dv, np.inf))
        near = (dv_prev <= CLAMPED_TOLERANCE) | (dv_next <= CLAMPED_TOLERANCE)
        slopes_in[_CLAMPED] = slopes_out[_CLAMPED] = np.where(near, 0.0, spline)

    if _PLATEAU in used:
        # plateau: flat at the ends and extremes; a side whose control point would pass the
        # neighbouring key's value goes flat
        dv_before, dv_after = _ends(0.0, dv, None), _ends(None, dv, 0.0)
        extreme = (dv_before * dv_after) <= 0
        dt_prev = _per_key(_ends(0.0, dt, None), components)
        dt_next = _per_key(_ends(None, dt, 0.0), components)
        over_in = np.abs(spline * dt_prev / 3.0) > np.abs(dv_before)
        over_out = np.abs(spline * dt_next / 3.0) > np.abs(dv_after)
        plateau_ok = interior & ~extreme
        slopes_in[_PLATEAU] = np.where(plateau_ok & ~over_in, spline, 0.0)
        slopes_out[_PLATEAU] = np.where(plateau_ok & ~over_out, spline, 0.0)

    return _pick(kin, slopes_in, v.shape), _pick(kout, slopes_out, v.shape)


def _pick(codes: np.ndarray, slopes: dict, shape: tuple) -> np.ndarray:
    """Per key, the slope ``slopes[code]`` of its tangent type ``codes`` (0 for flat, step and
    stepnext), of ``shape``; one type for every key takes its slopes as they are."""
    kinds = np.unique(codes)
    if kinds.size == 1:
        chosen = slopes.get(int(kinds[0]))
        if chosen is None:
            return np.zeros(shape)
        if chosen.shape == shape:
            return chosen
    return np.select([codes == code for code in slopes], list(slopes.values()), default=0.0)


def _wrap(q, t0, t1, mode_pre: int, mode_post: int):
    """Map query times outside [t0, t1] into the range for cycling infinities.

    Returns (mapped times, number of whole cycles away: negative before, positive after).
    Follows AnimX's evaluateInfinity: ``cycles = trunc(|d| / range) + 1`` on either side.
    """
    rng = t1 - t0
    mapped = q.copy()
    cycles = np.zeros_like(q)
    for side, mode in (("pre", mode_pre), ("post", mode_post)):
        if mode not in (3, 4, 5):
            continue
        outside = q < t0 if side == "pre" else q > t1
        d = (t0 - q) if side == "pre" else (q - t1)
        ratio = np.where(outside, d / rng, 0.0)
        whole = np.trunc(ratio)
        frac = ratio - whole
        offset = rng * frac
        n_cycles = whole + 1.0
        odd = np.fmod(n_cycles, 2.0) != 0
        if side == "pre":
            if mode == 5:  # oscillate: odd cycles run forward from the first key
                m = np.where(odd, t0 + offset, t1 - offset)
            else:
                m = t1 - offset
            cycles = np.where(outside, -n_cycles, cycles)
        else:
            if mode == 5:
                m = np.where(odd, t1 - offset, t0 + offset)
            else:
                m = t0 + offset
            cycles = np.where(outside, n_cycles, cycles)
        mapped = np.where(outside, m, mapped)
    return mapped, cycles


def _span_polynomials(t, v, in_slope, out_slope, out_types, in_types):
    """Each span's cubic in ``s = time - t[k]``: coefficients ``(n-1, 4, ...)`` (c0..c3, then the
    components of values ``(n, ...)``).

    Hermite spans use AnimX's coefficients from the first key's out-slope and the
    last key's in-slope; linear spans are lines; step spans hold the first value.
    A span of zero length holds its first value.
    """
    components = v.shape[1:]
    dx = np.diff(t)
    ok = dx > 0
    dxs = _per_key(np.where(ok, dx, 1.0), components)
    dy = np.diff(v, axis=0)
    m0, m1 = out_slope[:-1], in_slope[1:]
    c = np.empty((t.shape[0] - 1, 4) + components)
    c[:, 0] = v[:-1]
    c[:, 1] = m0
    c[:, 2] = (3.0 * dy - dxs * (2.0 * m0 + m1)) / (dxs * dxs)
    c[:, 3] = (dxs * (m0 + m1) - 2.0 * dy) / (dxs * dxs * dxs)
    linear = (out_types[:-1] == _LINEAR) & (in_types[1:] == _LINEAR)
    c[linear, 1] = (dy / dxs)[linear]
    c[linear, 2:] = 0.0
    hold = (out_types[:-1] == _STEP) | (out_types[:-1] == _STEPNEXT) | ~ok
    c[hold, 1:] = 0.0
    return c


def _evaluate_inside(q, t, v, in_slope, out_slope, out_types, in_types):
    """Evaluate query times ``q`` (any shape) already clipped to [t[0], t[-1]] → ``q``'s shape
    and then values' components. Only the spans the queries reach have their cubics built
    (:func:`_span_polynomials`): a long curve sampled chunk by chunk builds each span about
    once and keeps none."""
    components = v.shape[1:]
    first, last = _span_window(q, t)
    keys = slice(first, last + 2)
    t, v, out_types = t[keys], v[keys], out_types[keys]
    coeffs = _span_polynomials(t, v, in_slope[keys], out_slope[keys], out_types, in_types[keys])
    n = t.shape[0]
    k = np.clip(np.searchsorted(t, q, side="right") - 1, 0, n - 2)
    s = q - t[k]
    c = np.take(coeffs, k, axis=0)                   # (..., 4, ...) gathered once
    c0, c1, c2, c3 = (c[(Ellipsis, j) + (slice(None),) * len(components)] for j in range(4))
    s = _per_key(s, components)
    value = np.multiply(c3, s, out=np.empty(np.broadcast_shapes(c3.shape, s.shape)))  # an array even for one query
    # Horner's rule, ((c3·s + c2)·s + c1)·s + c0, in place
    value += c2
    value *= s
    value += c1
    value *= s
    value += c0
    stepnext = out_types[:-1] == _STEPNEXT
    if stepnext.any():
        # jumps to the next key's value just after the first key
        value = np.where(_per_key(stepnext[k], components) & (s > 0), v[k + 1], value)
    # exactly on the last key (or past it, after clipping): the last key's value
    at_end = q >= t[-1]
    if at_end.any():
        value[at_end] = v[-1]
    return value


def _span_window(q, t) -> tuple[int, int]:
    """The first and last span ``(k0, k1)`` that queries ``q`` (clipped to [t[0], t[-1]]) fall in,
    for keys ``t (n,)``, n >= 2 (every span when a query is NaN)."""
    n = t.shape[0]
    lo, hi = (q.min(), q.max()) if q.size else (t[0], t[0])
    if not lo <= hi:  # NaN
        return 0, n - 2
    first, last = np.searchsorted(t, [lo, hi], side="right") - 1
    return int(min(max(first, 0), n - 2)), int(min(max(last, 0), n - 2))


def evaluate_curve(query, times, values, in_slope, out_slope, in_types="auto", out_types="auto",
                   pre_infinity="constant", post_infinity="constant"):
    """Evaluate an animCurve at every query time at once.

    ``query``: any shape (frames, or a driver's values). ``times``: ``(n,)`` key times;
    ``values``, ``in_slope``, ``out_slope``: ``(n,)`` keys (slopes from :func:`compute_slopes`),
    or ``(n, C)`` for C curves sharing the times and tangent types. ``in_types``/``out_types``:
    as for :func:`compute_slopes` (step/stepnext/linear spans are decided by them). Returns
    float64 of ``query``'s shape (then C for several curves); a curve without keys evaluates
    to 0, a single key to its value.
    """
    q = np.asarray(query, dtype=np.float64)
    t = np.asarray(times, dtype=np.float64)
    v = np.asarray(values, dtype=np.float64)
    n = t.shape[0]
    components = v.shape[1:]
    if n == 0:
        return np.zeros(q.shape + components)
    if n == 1:
        return np.full(q.shape + components, v[0])
    kin, kout = _codes(in_types, n), _codes(out_types, n)
    in_slope = np.asarray(in_slope, dtype=np.float64)
    out_slope = np.asarray(out_slope, dtype=np.float64)
    pre, post = infinity_code(pre_infinity), infinity_code(post_infinity)
    t0, t1 = t[0], t[-1]
    if t1 <= t0:
        return np.full(q.shape + components, v[-1])

    mapped, cycles = _wrap(q, t0, t1, pre, post)
    inside = np.clip(mapped, t0, t1)
    value = _evaluate_inside(inside, t, v, in_slope, out_slope, kout, kin)
    if pre == 4 or post == 4:
        # cycleRelative: each cycle is offset by the curve's total change
        use = ((cycles < 0) & (pre == 4)) | ((cycles > 0) & (post == 4))
        value = np.where(_per_key(use, components), value + _per_key(cycles, components) * (v[-1] - v[0]), value)
    if pre == 1:
        value = np.where(_per_key(q < t0, components), v[0] - _per_key(t0 - q, components) * in_slope[0], value)
    if post == 1:
        value = np.where(_per_key(q > t1, components), v[-1] + _per_key(q - t1, components) * out_slope[-1], value)
    return value


@dataclass(frozen=True)
class AnimCurve:
    """A keyed curve with its slopes computed once; ``curve(query)`` evaluates it. Values ``(n, C)``:
    C curves sharing their key times and tangent types, evaluated together (``(..., C)``).

    >>> c = AnimCurve.from_keys([0, 1, 2], [0, 1, 3], "spline")
    >>> float(c.in_slope[1])
    1.5
    """

    times: np.ndarray
    values: np.ndarray
    in_types: np.ndarray
    out_types: np.ndarray
    in_slope: np.ndarray
    out_slope: np.ndarray
    pre_infinity: int = 0
    post_infinity: int = 0

    @classmethod
    def from_keys(cls, times, values, tangent="auto", *, in_tangent=None, out_tangent=None,
                  in_fixed=None, out_fixed=None, pre_infinity="constant", post_infinity="constant"):
        """Keys ``(n,)``; ``tangent`` sets both sides unless ``in_tangent``/``out_tangent`` do.
        Keys are sorted by time (stable), as Maya keeps them. Arrays are kept as given where they
        need no change (so the components of a clip channel share one array of key times), and
        the in-slopes serve as out-slopes where they are equal."""
        t = np.asarray(times, dtype=np.float64).reshape(-1)
        v = np.asarray(values, dtype=np.float64)
        v = v.reshape(-1) if v.ndim <= 1 else v
        if t.shape[:1] != v.shape[:1]:
            raise ValueError(f"{t.shape[0]} key times but {v.shape[0]} key values")
        n = t.shape[0]
        kin = _codes(tangent if in_tangent is None else in_tangent, n)
        kout = _codes(tangent if out_tangent is None else out_tangent, n)
        fi = None if in_fixed is None else np.asarray(in_fixed, dtype=np.float64)
        fo = None if out_fixed is None else np.asarray(out_fixed, dtype=np.float64)
        if np.any(t[1:] < t[:-1]):
            order = np.argsort(t, kind="stable")
            fi = None if fi is None else fi[order]
            fo = None if fo is None else fo[order]
            t, v, kin, kout = t[order], v[order], kin[order], kout[order]
        sin, sout = compute_slopes(t, v, kin, kout, fi, fo)
        if np.array_equal(sin, sout):
            sout = sin
        return cls(t, v, kin, kout, sin, sout, infinity_code(pre_infinity), infinity_code(post_infinity))

    def __call__(self, query) -> np.ndarray:
        return evaluate_curve(query, self.times, self.values, self.in_slope, self.out_slope,
                              self.in_types, self.out_types, self.pre_infinity, self.post_infinity)
