"""ikSplineSolver (thesis 3.3.7, figure 17; rigging-math §3 "Spline IK"): joints along a curve.

Used by ``ikHandle`` with ``solver = ikSplineSolver`` (see :mod:`autorig.graph.nodes.ik`
for the node and its wiring). Inputs read here: ``inCurve`` (a world-space nurbsCurve,
e.g. ``curveShape.worldSpace``), ``offset``, ``stretch``, ``restArcLength``, ``roll``,
``twist``, and the advanced twist controls ``dTwistControlEnable``, ``dWorldUpType``,
``dWorldUpAxis``, ``dWorldUpVector(End)``, ``dWorldUpMatrix(End)``.

The solve:

1. The curve is taken into the start joint's parent space (NURBS are affine invariant), so
   the chain lands exactly on the world curve whatever the parent's transform.
2. Root at ``C(u₀)``, ``u₀ = u_min + offset·(u_max − u_min)``. For each bone, ``u_{k+1}`` is
   the first parameter after ``u_k`` with chord ``|C(u_{k+1}) − C(u_k)| = L_k`` (rest length,
   times ``1 + stretch·(arcLength/restArcLength − 1)``). Past the curve's end the curve is
   extended straight along its end tangent, so the chain keeps its lengths and runs
   straight on. For an animated non-rational curve (the common case) the curve is a
   polynomial on each span, so the squared chord from a joint is a polynomial in the step
   whose coefficients are a few dot products of the span's Taylor coefficients there: each
   bone is Newton on those ``(F,)`` numbers for all frames at once, from the polynomial's
   series root to third order; frames whose bone ends past the span go on from the next
   span's start (or the straight extension, where the squared chord is a quadratic solved in closed
   form), and any frame that does not converge or lands before the previous joint gets
   the general solve: the first crossing bracketed by walking a sample grid of the curve,
   then safeguarded Newton (bisection when a step leaves the bracket).
   The curve is evaluated from per-span power-basis coefficients built once per chunk from
   ``autorig.math.nurbs.basis_functions``.
   Bone lengths come out within ~1e-9 of the (scaled) rest lengths.
3. Orientation: each joint's bone axis (the direction of its child's rest translate) is
   turned onto its bone with the least rotation from the chain's reference pose carried
   down the chain (parallel transport, no flips). With advanced twist, the joint's
   ``dWorldUpAxis`` is turned toward the world up instead; for the Start/End types the up
   is interpolated *by angle about the bone* from the start up to the end up by the
   joint's normalized arc position (0 at the root, 1 at the end joint) [U: Maya's exact
   interpolation is not documented]. An up axis along a joint's rest bone axis cannot turn
   toward the up: that joint's ``frame_from_axes`` fallback perpendicular to the bone is aimed
   at the up in its place, with a plus sign for every ``dWorldUpAxis`` (a closest type's sign
   would be decided by rounding there: the transported frame's up axis lies along the bone).
   Then ``roll + twist·fraction`` turns each joint about its bone.
   A zero-length rest bone (a joint on its parent's position: its bone is zero in the solve
   too) has no direction of its own: its joint takes the previous bone's, its bone axis being
   the previous bone's direction in its rest frame, so the joint follows its parent's frame
   and twists (or, with advanced twist, aims its up) about that axis. Zero-length bones at
   the start of the chain have no previous bone: their joints keep their rest orientations
   (no twist, no up).

Constant rest data on an animated power-basis curve (every rig's case) run in components
over frames (1-D numpy arrays, quaternions as four of them); anything else (animated rest
data, rational or periodic curves, a single pose) takes the general batched path, with the
same results.
"""

from __future__ import annotations

import functools

import numpy as np

from autorig.errors import GraphError
from autorig.graph.data import NurbsCurveData
from autorig.graph.nodes.constraints import _scalar_enum
from autorig.math import (cross, dot, euler_to_quat, frame_from_axes, norm, normalize, nurbs, orthonormalize,
                          quat_between, quat_conjugate, quat_from_matrix, quat_multiply, quat_rotate, quat_to_matrix,
                          transform_points, transform_vectors)
from autorig.math.components import (components_cross, components_dot, euler_from_entries, orthonormal_apply,
                                     vector_components)

__all__ = ["PowerBasisCurve", "component_grid", "chord_parameters", "spline_joint_positions", "solve_spline_ik",
           "interpolate_up_by_angle"]

_EPS = 1e-12
_X_AXIS = np.array([1.0, 0.0, 0.0])
_GENERAL_SAMPLES = 32          # grid samples per span of the general solve for the frames the fast one leaves
_SQRT2 = float(np.sqrt(2.0))


def _f(x) -> np.ndarray:
    return np.asarray(x, dtype=np.float64)


class PowerBasisCurve:
    """A non-rational NURBS curve as per-span degree-p polynomials, for fast evaluation.

    On span ``s`` with breaks ``[b_s, b_{s+1}]`` and ``t = (u − b_s)/h_s``,
    ``C(u) = Σ_j c_{s,j} t^j``. The conversion matrix (basis values → power coefficients)
    comes from ``nurbs.basis_functions`` sampled at ``p+1`` points inside each span (exact:
    each basis function is one degree-p polynomial on a span); applying it to the control
    points of every frame is one matrix product. Coefficients are stored span-major,
    ``planes[j] (S·F, 3)`` with row ``s·F + f`` (``(S, 3)`` for a constant curve), so an
    evaluation is a few contiguous row gathers and a Horner loop. Beyond ``u_max`` the curve
    continues straight along its end derivative (before ``u_min`` along its start one).
    """

    def __init__(self, cvs, knots, degree: int):
        p = int(degree)
        breaks, h, m, cv_ranges = _span_conversion(_f(knots).tobytes(), p)
        self.breaks = breaks
        self.lo, self.hi = float(breaks[0]), float(breaks[-1])
        self.h = h
        self.degree = p
        cvs = _f(cvs)
        self.lead = cvs.shape[:-2]
        self.frames = cvs.shape[0] if cvs.ndim == 3 else 0
        n_spans = len(h)
        rows = self.frames or 1
        # the control points as (n_cv, 3·F) rows, row i = CV i's x, y, z over frames: each span
        # involves p+1 consecutive CVs, so its coefficients are one (p+1, p+1) @ (p+1, 3·F)
        # product (measured: faster than per-axis scaled row sums, with or without OpenBLAS threads)
        x = np.ascontiguousarray(np.moveaxis(cvs.reshape((rows,) + cvs.shape[-2:]), 0, -1))  # (n_cv, 3, F)
        x = x.reshape(cvs.shape[-2], 3 * rows)
        self.cplanes = [np.empty((3, n_spans * rows)) for _ in range(p + 1)]     # row s·F + f, component-major
        for si, (lo, hi) in enumerate(cv_ranges):
            block = m[si][:, lo:hi] @ x[lo:hi]
            for j in range(p + 1):
                self.cplanes[j][:, si * rows:(si + 1) * rows] = block[j].reshape(3, rows)
        self._planes = None

    @property
    def planes(self):
        """The coefficients point-major, ``planes[j] (S·F, 3)`` (built on first use)."""
        if self._planes is None:
            self._planes = [np.ascontiguousarray(pl.T) for pl in self.cplanes]
        return self._planes

    # the ends, for the straight extensions: component-major ``(3, F)`` (``(3, 1)`` for a
    # constant curve), and point-major ``(F, 3)`` (``(3,)``), on first use
    @functools.cached_property
    def _end_c(self):
        return self._ends_c(len(self.h) - 1, 1.0)

    @functools.cached_property
    def _start_c(self):
        return self._ends_c(0, 0.0)

    @functools.cached_property
    def _end(self):
        return self._point_major(self._end_c)

    @functools.cached_property
    def _start(self):
        return self._point_major(self._start_c)

    end_point = property(lambda self: self._end[0])
    end_deriv = property(lambda self: self._end[1])
    start_point = property(lambda self: self._start[0])
    start_deriv = property(lambda self: self._start[1])

    def _ends_c(self, span: int, t: float):
        """Point and derivative ``(3, F)`` each (``(3, 1)`` for a constant curve) at ``t`` = 0 or 1
        of ``span``."""
        rows = self.frames or 1
        c = [pl[:, span * rows:(span + 1) * rows] for pl in self.cplanes]    # (3, F) each
        if t == 0.0:
            pt, dp = c[0], (c[1] if self.degree >= 1 else 0.0 * c[0])
        else:
            pt = sum(c)
            dp = sum(j * c[j] for j in range(1, self.degree + 1)) if self.degree >= 1 else 0.0 * c[0]
        return np.ascontiguousarray(pt), np.ascontiguousarray(dp) / self.h[span]

    def _point_major(self, ends):
        """:meth:`_ends_c`'s point and derivative as ``(F, 3)`` (``(3,)`` for a constant curve)."""
        pt, dp = (np.ascontiguousarray(a.T) for a in ends)
        return (pt, dp) if self.frames else (pt[0], dp[0])

    def select_frames(self, idx) -> "PowerBasisCurve":
        """This animated curve on frames ``idx (n,)`` only."""
        out = object.__new__(PowerBasisCurve)
        ends = ("_end", "_start", "_end_c", "_start_c")
        out.__dict__.update((k, v) for k, v in self.__dict__.items() if k not in ends)
        rows = (np.arange(len(self.h))[:, None] * self.frames + idx[None, :]).ravel()
        out.cplanes = [np.take(pl, rows, axis=1) for pl in self.cplanes]
        out.frames, out.lead, out._planes = len(idx), (len(idx),), None
        return out

    def _poly(self, u, idx):
        """Point and derivative at ``u`` inside the domain; ``idx`` selects frames of an animated curve."""
        n_spans = len(self.h)
        s = np.clip(np.searchsorted(self.breaks, u, side="right") - 1, 0, n_spans - 1)
        t = (u - self.breaks[s]) / self.h[s]
        p = self.degree
        if self.frames:
            frames = np.arange(self.frames) if idx is None else idx
            rows = s * self.frames + frames
        else:
            rows = s
        planes = [np.take(pl, rows, axis=0) for pl in self.planes]
        tt = t[..., None]
        pt = planes[p]
        dp = p * planes[p]
        for j in range(p - 1, -1, -1):
            pt = pt * tt + planes[j]
            if j:
                dp = dp * tt + j * planes[j]
        return pt, dp / self.h[s][..., None]

    def evaluate(self, u, idx=None):
        """``(C(u), C'(u))`` ``(..., 3)`` each, with the straight extensions outside the domain.

        ``idx (k,)``: frames of an animated curve to evaluate, ``u (k,)`` one parameter each.
        """
        u = _f(u)
        pt, dp = self._poly(np.clip(u, self.lo, self.hi), idx)
        return _extend(self, u, pt, dp, idx)

    def evaluate_c(self, u, idx):
        """As :meth:`evaluate` for ``u (k,)``, component-major: ``(C (3, k), C' (3, k))``."""
        uc = np.clip(u, self.lo, self.hi)
        n_spans = len(self.h)
        s = np.clip(np.searchsorted(self.breaks, uc, side="right") - 1, 0, n_spans - 1)
        inv_h = 1.0 / self.h[s]
        t = (uc - self.breaks[s]) * inv_h
        rows = s * self.frames + idx if self.frames else s
        p = self.degree
        c = [np.take(pl, rows, axis=1) for pl in self.cplanes]               # (3, k) each
        pt = c[p]
        dp = p * c[p]
        for j in range(p - 1, -1, -1):
            pt = pt * t + c[j]
            if j:
                dp = dp * t + j * c[j]
        dp = dp * inv_h
        return _extend_c(self, u, pt, dp, idx)

    def arc_length(self, pieces: int = 2, points: int = 8) -> np.ndarray:
        """Length ``(...)`` of the curve over its domain: ``points``-point Gauss–Legendre on
        ``pieces`` equal pieces of every span, on the derivative polynomials. The defaults are
        the quadrature of ``autorig.math.nurbs`` (what curveInfo.arcLength reports), so a
        stretch ratio matches a curveInfo network, at a fraction of the cost."""
        wts, vander = _gauss_table(pieces, points, self.degree)
        rows = self.frames or 1
        p = self.degree
        c = self.cplanes                                                     # (3, S·F) each
        # dC/dt = Σ_j (j+1)·c_{j+1} t^j, so |dC/dt|² = Σ_m e_m t^m with
        # e_m = Σ_{i+j=m} (i+1)(j+1)·c_{i+1}·c_{j+1}: its coefficients for every span and frame
        coeffs = np.empty((2 * p - 1, c[0].shape[1]))
        written = set()
        for i in range(p):
            for j in range(i, p):
                factor = (i + 1) * (j + 1) * (1.0 if i == j else 2.0)
                if i + j not in written:                # e_m's first term: written in place
                    written.add(i + j)
                    np.einsum("ij,ij->j", c[i + 1], c[j + 1], out=coeffs[i + j])
                    if factor != 1.0:
                        coeffs[i + j] *= factor
                else:
                    dij = np.einsum("ij,ij->j", c[i + 1], c[j + 1])
                    dij *= factor
                    coeffs[i + j] += dij
        # dC/du = (dC/dt)/h and du = h·dt: a span's length is ∫|dC/dt| dt over [0, 1];
        # |dC/dt|² at every quadrature point is one (Q, 2p−1) @ (2p−1, S·F) product (its
        # output row-major: faster than the transposed product); rounding can take it just
        # below 0 only where the speed vanishes (a scan is cheaper than clamping every node)
        s2 = vander.T @ coeffs
        if s2.min() < 0.0:
            np.maximum(s2, 0.0, out=s2)
        np.sqrt(s2, out=s2)
        total = (wts @ s2).reshape(len(self.h), rows).sum(axis=0)
        return total if self.frames else total[0]

    def grid(self, per_span: int):
        """Parameters ``(G,)`` (``per_span`` per span, both ends included) and points, sample-major:
        ``(G, F, 3)`` for an animated curve, ``(G, 3)`` for a constant one (one matrix product)."""
        t = np.linspace(0.0, 1.0, per_span + 1)[:-1]
        u = np.concatenate([(self.breaks[:-1, None] + t[None, :] * self.h[:, None]).ravel(), self.breaks[-1:]])
        n_spans = len(self.h)
        rows = self.frames or 1
        planes = [pl.reshape(n_spans, rows, 3) for pl in self.planes]
        pts = np.empty((len(u), rows, 3))
        for si in range(n_spans):
            for k, tk in enumerate(t):                                        # Horner per sample
                acc = planes[self.degree][si].copy()
                for j in range(self.degree - 1, -1, -1):
                    acc *= tk
                    acc += planes[j][si]
                pts[si * per_span + k] = acc
        last = planes[0][-1].copy()
        for j in range(1, self.degree + 1):
            last += planes[j][-1]                                             # t = 1 on the last span
        pts[-1] = last
        return u, pts if self.frames else pts[:, 0, :]


@functools.lru_cache(maxsize=16)
def _gauss_table(pieces: int, points: int, p: int):
    """Gauss–Legendre on ``pieces`` equal pieces of [0, 1]: weights ``(Q,)`` and the powers
    ``t^m`` (m < 2p−1) at the nodes ``(2p−1, Q)``."""
    x, w = np.polynomial.legendre.leggauss(points)
    t = ((np.arange(pieces)[:, None] + 0.5 * (x[None, :] + 1.0)) / pieces).ravel()
    wts = np.tile(w, pieces) / (2.0 * pieces)
    vander = t[None, :] ** np.arange(2 * p - 1)[:, None]
    return wts, vander


@functools.lru_cache(maxsize=64)
def _span_conversion(knot_bytes: bytes, p: int):
    """For Maya-form knots (as bytes) and degree ``p``: span breaks ``(S+1,)``, widths ``(S,)``,
    the basis-to-power conversion ``m (S, p+1, n_cv)`` (``c_{s,j} = Σ_i m[s, j, i]·cv_i``) and
    each span's range of CVs with nonzero weight (knots never animate: once per rig)."""
    knots = np.frombuffer(knot_bytes, dtype=np.float64)
    breaks = nurbs.span_breaks(knots, p)
    h = np.diff(breaks)
    # p+1 samples strictly inside each span: each basis function is one polynomial there
    ts = (np.arange(p + 1) + 0.5) / (p + 1)
    vander_inv = np.linalg.inv(np.vander(ts, p + 1, increasing=True))     # values → coefficients
    us = breaks[:-1, None] + ts[None, :] * h[:, None]                    # (S, p+1)
    basis = nurbs.basis_functions(us, knots, p)                           # (S, p+1, n_cv)
    m = np.einsum("jk,skn->sjn", vander_inv, basis)                       # (S, p+1, n_cv)
    ranges = []
    for si in range(len(h)):
        nz = np.nonzero(np.any(m[si] != 0.0, axis=0))[0]
        ranges.append((int(nz[0]), int(nz[-1]) + 1) if len(nz) else (0, 0))
    for a in (breaks, h, m):
        a.setflags(write=False)
    return breaks, h, m, tuple(ranges)


class _ExactCurve:
    """Rational or periodic curves: evaluated with the NURBS module directly (slower)."""

    def __init__(self, data: NurbsCurveData):
        self.data = data
        self.lo, self.hi = data.domain
        self.lead = data.cvs.shape[:-2]
        d = data.derivatives(np.full(self.lead, self.hi), 1)
        self.end_point, self.end_deriv = d[0], d[1]
        d = data.derivatives(np.full(self.lead, self.lo), 1)
        self.start_point, self.start_deriv = d[0], d[1]

    def evaluate(self, u, idx=None):
        from dataclasses import replace

        u = _f(u)
        data = self.data
        if idx is not None and data.frames is not None:
            data = replace(data, cvs=data.cvs[idx], weights=None if data.weights is None else data.weights[idx])
        d = data.derivatives(np.clip(u, self.lo, self.hi), 1)
        return _extend(self, u, d[0], d[1], idx)

    def evaluate_c(self, u, idx):
        pt, dp = self.evaluate(u, idx if self.data.frames is not None else None)
        return np.ascontiguousarray(pt.T), np.ascontiguousarray(dp.T)

    def grid(self, per_span: int):
        breaks = nurbs.span_breaks(self.data.knots, self.data.degree)
        t = np.linspace(0.0, 1.0, per_span + 1)[:-1]
        u = np.concatenate([(breaks[:-1, None] + t[None, :] * np.diff(breaks)[:, None]).ravel(), breaks[-1:]])
        d = self.data
        w = None if d.weights is None else d.weights[..., None, :]
        pts = nurbs.curve_point(d.cvs[..., None, :, :], d.knots, d.degree, u, w)
        return u, (np.ascontiguousarray(np.swapaxes(pts, 0, 1)) if pts.ndim == 3 else pts)


def _extend(curve, u, pt, dp, idx):
    """Replace points outside the domain by the straight extensions past either end."""
    over = u > curve.hi
    under = u < curve.lo
    if not (np.any(over) or np.any(under)):
        return pt, dp
    sel = (lambda a: a) if idx is None or len(curve.lead) == 0 else (lambda a: a[idx])
    ep, ed, sp, sd = sel(curve.end_point), sel(curve.end_deriv), sel(curve.start_point), sel(curve.start_deriv)
    pt = np.where(over[..., None], ep + (u - curve.hi)[..., None] * ed, pt)
    dp = np.where(over[..., None], ed, dp)
    pt = np.where(under[..., None], sp + (u - curve.lo)[..., None] * sd, pt)
    dp = np.where(under[..., None], sd, dp)
    return pt, dp


def _extend_c(curve, u, pt, dp, idx):
    """Component-major :func:`_extend`: ``pt``, ``dp`` are ``(3, k)``."""
    over = u > curve.hi
    under = u < curve.lo
    if not (over.any() or under.any()):
        return pt, dp
    sel = (lambda a: a) if len(curve.lead) == 0 else (lambda a: a[idx])
    ep, ed, sp, sd = (np.atleast_2d(sel(x)).T if len(curve.lead) else x[:, None]
                      for x in (curve.end_point, curve.end_deriv, curve.start_point, curve.start_deriv))
    pt = np.where(over, ep + (u - curve.hi) * ed, pt)
    dp = np.where(over, ed, dp)
    pt = np.where(under, sp + (u - curve.lo) * sd, pt)
    dp = np.where(under, sd, dp)
    return pt, dp


def component_grid(curve, per_span: int = 8):
    """``(u (G,), points (3, G·F) or (3, G), stride F or 0)``: the curve's sample grid laid out
    for :func:`chord_parameters` (row ``i·F + f`` is sample ``i`` of frame ``f``)."""
    gu, gp = curve.grid(per_span)
    stride = gp.shape[1] if gp.ndim == 3 else 0
    return gu, np.ascontiguousarray(np.moveaxis(gp, -1, 0).reshape(3, -1)), stride


def chord_parameters(curve, u_start, point_start, length, grid=None, *, tol: float = 1e-9,
                     iterations: int = 40):
    """First parameter ``u (...)`` after ``u_start`` with ``|C(u) − point_start| = length``.

    1. Bracket: walk the curve's sample grid (``grid = component_grid(curve)``) forward from
       ``u_start`` until the distance first reaches ``length`` (a window of samples at a
       time; each step only touches frames still walking). Past the last sample the
       bracket reaches out along the straight extension, where ``f > 0`` is certain.
    2. Start by linear interpolation of ``f`` across the bracket, then safeguarded Newton on
       ``f(u) = |C(u) − P| − L``: a step that leaves the bracket bisects instead. Frames drop
       out as they converge (``|f| <= tol·max(L, 1)``; a Newton step from ``|f| <= 1e-5·L``
       is accepted without another evaluation, its point taken from ``C + C'·Δu``).

    Works on component-major ``(3, k)`` rows inside (1-D numpy operations are several times
    faster than reductions over a short last axis). Returns ``(u, C(u))`` with the shape of
    the broadcast inputs.
    """
    u0 = _f(u_start)
    P = _f(point_start)
    L = np.maximum(_f(length), 0.0)
    lead = np.broadcast_shapes(u0.shape, P.shape[:-1], L.shape, curve.lead)
    flat = lead == ()
    shape = (1,) if flat else lead
    u0 = np.broadcast_to(u0, shape).astype(np.float64).copy()
    Pc = np.ascontiguousarray(np.broadcast_to(P, shape + (3,)).T)              # (3, n)
    L = np.ascontiguousarray(np.broadcast_to(L, shape))
    n = shape[0]
    framed = len(curve.lead) > 0
    if grid is None:
        grid = component_grid(curve)
    gu, gc, stride = grid
    G = len(gu)
    # --- 1. bracket by walking the sample grid, a window of samples at a time
    lo = u0.copy()
    f_lo = -L.copy()
    hi = np.empty(n)
    f_hi = np.empty(n)
    i = np.searchsorted(gu, u0, side="right")                                # first sample after u0
    todo = np.arange(n)
    window = 4
    while len(todo):
        inside = i[todo] < G
        if not inside.all():                                                 # beyond the last sample
            past = todo[~inside]
            ed = curve.end_deriv[past] if framed else curve.end_deriv
            ep = curve.end_point[past] if framed else curve.end_point
            speed = np.maximum(norm(ed), 1e-9)
            gap = norm(ep - Pc[:, past].T)
            hi[past] = np.maximum(curve.hi, u0[past]) + (L[past] + gap) / speed + 1e-9
            f_hi[past] = np.nan                                              # unknown: bisect first
            todo = todo[inside]
            if not len(todo):
                break
        ii = i[todo][:, None] + np.arange(window)                            # (k, W)
        valid = ii < G
        iic = np.minimum(ii, G - 1)
        rows = iic * stride + todo[:, None] if stride else iic
        dx = np.take(gc[0], rows) - Pc[0, todo][:, None]
        dy = np.take(gc[1], rows) - Pc[1, todo][:, None]
        dz = np.take(gc[2], rows) - Pc[2, todo][:, None]
        f = np.sqrt(dx * dx + dy * dy + dz * dz) - L[todo][:, None]
        hit = (f >= 0.0) & valid
        any_hit = hit.any(axis=1)
        first = np.argmax(hit, axis=1)
        k_hit = np.nonzero(any_hit)[0]
        fh = first[k_hit]
        t_idx = todo[k_hit]
        hi[t_idx] = gu[iic[k_hit, fh]]
        f_hi[t_idx] = f[k_hit, fh]
        has_prev = fh > 0
        prev_i = np.maximum(fh - 1, 0)
        lo[t_idx] = np.where(has_prev, np.maximum(lo[t_idx], gu[iic[k_hit, prev_i]]), lo[t_idx])
        f_lo[t_idx] = np.where(has_prev, f[k_hit, prev_i], f_lo[t_idx])
        k_miss = np.nonzero(~any_hit)[0]                                     # walk on past the window
        w_idx = todo[k_miss]
        last = np.minimum(window, G - i[w_idx]) - 1
        lo[w_idx] = np.maximum(lo[w_idx], gu[iic[k_miss, last]])
        f_lo[w_idx] = f[k_miss, last]
        i[w_idx] += window
        todo = w_idx
        window *= 2
    # --- 2. interpolated start, then safeguarded Newton inside [lo, hi]
    known = np.isfinite(f_hi)
    denom = np.where(known, f_hi - f_lo, 1.0)
    frac = np.where(known & (denom > 0), -f_lo / np.where(denom > 0, denom, 1.0), 0.5)
    u = np.where(L <= 0.0, u0, lo + frac * (hi - lo))
    out_u = u.copy()
    out_p = np.empty((3, n))
    zero = np.nonzero(L <= 0.0)[0]
    if len(zero):
        out_p[:, zero] = curve.evaluate_c(u0[zero], zero if framed else None)[0]
    idx = np.nonzero(L > 0.0)[0]
    uu, ll, hh, LL = u[idx], lo[idx], hi[idx], L[idx]
    px, py, pz = Pc[0, idx], Pc[1, idx], Pc[2, idx]
    tol_f = tol * np.maximum(LL, 1.0)
    for _ in range(iterations):
        if not len(idx):
            break
        pt, dp = curve.evaluate_c(uu, idx if framed else None)
        rx, ry, rz = pt[0] - px, pt[1] - py, pt[2] - pz
        dist = np.sqrt(rx * rx + ry * ry + rz * rz)
        f = dist - LL
        done = np.abs(f) <= tol_f
        below = f < 0.0
        ll = np.where(below, uu, ll)
        hh = np.where(below, hh, uu)
        fp = (rx * dp[0] + ry * dp[1] + rz * dp[2]) / np.maximum(dist, _EPS)
        newton = uu - f / np.where(np.abs(fp) > _EPS, fp, 1.0)
        ok = (fp > _EPS) & (newton > ll) & (newton < hh)
        nxt = np.where(ok, newton, 0.5 * (ll + hh))
        # Quadratic convergence: once |f| <= 1e4·tol·L (1e-5·L) the Newton step lands within
        # ~tol·L, and C there is C(u) + C'(u)·Δu up to O(Δu²) ≈ tol too: accept it without
        # evaluating the curve once more.
        close = ok & ~done & (np.abs(f) <= 1e4 * tol_f)
        step = np.where(close, nxt - uu, 0.0)
        u_fin = np.where(close, nxt, uu)
        p_fin = pt + step * dp
        finished = done | close | ((hh - ll) <= 1e-15 * np.maximum(np.abs(hh), 1.0))
        if finished.all():
            out_u[idx], out_p[:, idx] = u_fin, p_fin
            idx = idx[:0]
            break
        if finished.any():
            out_u[idx[finished]], out_p[:, idx[finished]] = u_fin[finished], p_fin[:, finished]
            keep = ~finished
            idx, nxt, ll, hh, LL, tol_f = idx[keep], nxt[keep], ll[keep], hh[keep], LL[keep], tol_f[keep]
            px, py, pz = px[keep], py[keep], pz[keep]
        uu = nxt
    if len(idx):                                            # out of iterations: positions at u
        out_u[idx] = uu
        out_p[:, idx] = curve.evaluate_c(uu, idx if framed else None)[0]
    if flat:
        return out_u[0], out_p[:, 0]
    return out_u.reshape(lead), out_p.T.reshape(lead + (3,))


def _curve_model(data: NurbsCurveData):
    if data.weights is None and not data.periodic:
        return PowerBasisCurve(data.cvs, data.knots, data.degree)
    return _ExactCurve(data)


def spline_joint_positions(data: NurbsCurveData, lengths, offset=0.0, samples_per_span: int = 8, model=None):
    """Joint positions ``(..., J, 3)`` and parameters ``(..., J)`` along ``data`` for bone
    ``lengths (..., J−1)`` (chord lengths), starting at ``offset`` (0..1 of the parameter range).
    ``model``: ``data``'s evaluator if already built."""
    curve = _curve_model(data) if model is None else model
    lengths = _f(lengths)
    grid = component_grid(curve, samples_per_span)
    lead = np.broadcast_shapes(curve.lead, lengths.shape[:-1], np.shape(offset))
    u = np.broadcast_to(curve.lo + _f(offset) * (curve.hi - curve.lo), lead)
    framed = len(curve.lead) > 0
    if lead == ():
        p, _ = curve.evaluate(u[None])
        p = p[0]
    else:
        p, _ = curve.evaluate(u.reshape(-1), np.arange(lead[0]) if framed else None)
    us, ps = [u], [p]
    for k in range(lengths.shape[-1]):
        u, p = chord_parameters(curve, u, p, lengths[..., k], grid)
        us.append(u)
        ps.append(p)
    return (np.stack([np.broadcast_to(x, lead + (3,)) for x in ps], axis=-2),
            np.stack([np.broadcast_to(x, lead) for x in us], axis=-1))


def interpolate_up_by_angle(start_up, end_up, axis, fraction):
    """Up ``(..., 3)`` turned from ``start_up`` toward ``end_up`` about unit ``axis`` by ``fraction``.

    Both ups are projected ⟂ ``axis`` first; the turn is ``fraction`` of the signed angle
    between the projections (short way, in (−π, π]). Degenerate projections return zeros
    (the caller falls back).
    """
    axis = _f(axis)
    s = _f(start_up)
    e = _f(end_up)
    s = normalize(s - dot(s, axis)[..., None] * axis)
    e = normalize(e - dot(e, axis)[..., None] * axis)
    s_ok = np.any(s != 0.0, axis=-1, keepdims=True)
    e_ok = np.any(e != 0.0, axis=-1, keepdims=True)
    s = np.where(s_ok, s, e)
    e = np.where(e_ok, e, s)
    phi = np.arctan2(dot(axis, cross(s, e)), dot(s, e))
    ang = _f(fraction) * phi
    return np.cos(ang)[..., None] * s + np.sin(ang)[..., None] * cross(axis, s)


def _scatter(dst, rows, src):
    """``dst[:, rows] = src`` for ``(3, ·)`` arrays, row by row (2-D fancy assignment is
    several times slower)."""
    for i in range(len(dst)):
        dst[i][rows] = src[i]


class _SpanWalk:
    """Where each frame's joint sits on an animated :class:`PowerBasisCurve`: span ``s (F,)``
    and local parameter ``t (F,)`` (``u = base_s + t·width_s``), with that span's power
    coefficients ``coef[j] (3, F)`` (updated by :meth:`settle` for the frames that change span).
    Spans −1 and ``S`` are the straight extensions before the start and past the end, as
    linear spans as wide as the first / last span (``t ≤ 1`` / ``t ≥ 0``)."""

    def __init__(self, curve: PowerBasisCurve, u):
        self.curve = curve
        self.S = len(curve.h)
        h = curve.h
        self.base = np.concatenate([[curve.lo - h[0]], curve.breaks[:-1], [curve.hi]])   # at s + 1
        self.width = np.concatenate([h[:1], h, h[-1:]])
        self.frames = np.arange(curve.frames)
        self.s, self.t = self._span(u)
        self.coef = self.coefficients(self.s, self.frames)

    def _span(self, u):
        """Span and local parameter of parameters ``u (n,)``."""
        c = self.curve
        s = np.searchsorted(c.breaks, u, side="right") - 1
        np.minimum(np.maximum(s, 0, out=s), self.S - 1, out=s)
        s[u < c.lo] = -1
        s[u > c.hi] = self.S
        return s, (u - self.base[s + 1]) / self.width[s + 1]

    def place(self, idx, u):
        """Put frames ``idx (n,)`` at parameters ``u (n,)``."""
        s, t = self._span(u)
        self.settle(idx, s, t, self.coefficients(s, idx))

    def settle(self, idx, s, t, coef):
        """Frames ``idx (n,)`` now on spans ``s (n,)`` at ``t (n,)``, with those spans'
        coefficients ``coef`` (as :meth:`coefficients` gives them)."""
        self.s[idx], self.t[idx] = s, t
        for dst, src in zip(self.coef, coef):
            _scatter(dst, idx, src)

    def parameter(self, s, t):
        return self.base[s + 1] + t * self.width[s + 1]

    def coefficients(self, spans, frames):
        """Power coefficients ``[c_0 … c_p]``, ``(3, n)`` each, of spans ``spans (n,)`` on
        frames ``frames (n,)``."""
        c = self.curve
        if len(spans) and (spans >= self.S).all():   # all past the end (a chain running straight on): one line
            d = np.take(c._end_c[1], frames, axis=1)
            d *= c.h[-1]
            return [np.take(c._end_c[0], frames, axis=1), d] + [np.zeros(d.shape) for _ in c.cplanes[2:]]
        rows = np.minimum(np.maximum(spans, 0), self.S - 1)     # (np.clip's wrapper costs more than the work)
        rows *= c.frames
        rows += frames
        out = [np.take(pl, rows, axis=1) for pl in c.cplanes]
        for ext, ends, width, back in ((spans >= self.S, "_end_c", c.h[-1], 0.0),
                                       (spans < 0, "_start_c", c.h[0], 1.0)):
            if ext.any():                          # the line point + deriv·(u − end), t over the span's width
                k = np.nonzero(ext)[0]
                point, deriv = getattr(c, ends)
                d = np.take(deriv, frames[k], axis=1) * width
                _scatter(out[0], k, np.take(point, frames[k], axis=1) - back * d)
                _scatter(out[1], k, d)
                for o in out[2:]:
                    _scatter(o, k, np.zeros((3, len(k))))
        return out


def _taylor(coef, t, count=None):
    """Taylor coefficients ``[C, C', C''/2!, …, C⁽ᵖ⁾/p!]`` at ``t (n,)`` in ``t`` units, ``(3, n)``
    each, of the polynomial ``Σ coef[j] tʲ`` (repeated synthetic division); ``count``: only the
    first ``count`` of them (each division round finishes one; ``1``: the point, by Horner)."""
    p = len(coef) - 1
    b = list(coef)
    tmp = np.empty_like(coef[0])
    for k in range(p if count is None else min(count, p)):
        for j in range(p - 1, k - 1, -1):
            if k == 0:                             # fresh arrays: later rounds work in place
                b[j] = np.multiply(b[j + 1], t)
                b[j] += coef[j]
            else:
                np.multiply(b[j + 1], t, out=tmp)
                b[j] += tmp
    return b


def _square_coefficients(w):
    """Coefficients ``E_n (n,)`` of ``|Σᵢ w_i xⁱ|²`` for vectors ``w_i (3, n)`` (None: zero)."""
    p = len(w) - 1
    E = [None] * (2 * p + 1)
    for i in range(p + 1):
        if w[i] is None:
            continue
        for j in range(i, p + 1):
            if w[j] is None:
                continue
            d = np.einsum("ij,ij->j", w[i], w[j])
            if i != j:
                d *= 2.0
            if E[i + j] is None:
                E[i + j] = d
            else:
                E[i + j] += d
    return E


def _value_slope(E, x):
    """``Σ E_n xⁿ`` and its derivative at ``x`` (Horner; None coefficients are zero), new
    arrays (never one of ``E``: callers may work on them in place)."""
    n = len(E) - 1
    while E[n] is None:
        n -= 1
    if n == 0:
        return E[0] + np.zeros_like(x), np.zeros_like(x)
    v = E[n] * x                                    # a new array: Horner works in place from here
    if E[n - 1] is not None:
        v += E[n - 1]
    if n == 1:
        return v, E[1] + np.zeros_like(x)
    d = E[n] * x                                    # the slope's first two steps: E_n·x + (E_n·x + E_{n−1})
    d += v
    v *= x
    if E[n - 2] is not None:
        v += E[n - 2]
    for m in range(n - 3, -1, -1):
        d *= x
        d += v
        v *= x
        if E[m] is not None:
            v += E[m]
    return v, d


def _value(E, x):
    """``Σ E_n xⁿ`` (Horner; None coefficients are zero), a new array."""
    n = len(E) - 1
    while E[n] is None:
        n -= 1
    if n == 0:
        return E[0] + np.zeros_like(x)
    v = E[n] * x                                    # a new array: Horner works in place from here
    if E[n - 1] is not None:
        v += E[n - 1]
    for m in range(n - 2, -1, -1):
        v *= x
        if E[m] is not None:
            v += E[m]
    return v


def _rows(L, k):
    """``L[k]`` for a per-frame ``L (n,)``; a scalar ``L`` as it is."""
    return L[k] if np.ndim(L) else L


def _chord_tol(L, tol):
    """Newton's closeness on the chord for bone lengths ``L`` (see :func:`_newton_chord`)."""
    return 1e4 * tol * np.maximum(L, 1.0)


def _unit_clip(x):
    """``x`` clipped to ``[0, 1]`` (np.clip's wrapper costs more than the work)."""
    return np.minimum(np.maximum(x, 0.0), 1.0)


@functools.lru_cache(maxsize=None)
def _bernstein_matrix(n: int) -> np.ndarray:
    """``(n+1, n+1)``: Bernstein coefficients on ``[0, 1]`` of a degree-``n`` polynomial from its
    power coefficients, ``b_i = Σ_{k≤i} C(i, k)/C(n, k) a_k``."""
    from math import comb

    return np.array([[comb(i, k) / comb(n, k) if k <= i else 0.0 for k in range(n + 1)] for i in range(n + 1)])


def _short_before(E, L, x, closed: bool = False):
    """Whether ``|chord(δ)|² = Σ E_n δⁿ`` stays below ``L²`` for every ``δ`` in ``[0, x)``
    (``closed``: in ``[0, x]``), proven frame by frame (``(n,)`` bool): the Bernstein
    coefficients of ``Σ E_n xⁿ sⁿ`` on ``s ∈ [0, 1]`` bound it, so all of them below ``L²``
    (but the last, its value at ``x``, ~L² at a root, unless ``closed``) leave no crossing
    there. False where that does not prove it (or ``x`` is not finite)."""
    n = len(E) - 1
    while E[n] is None:
        n -= 1
    ks = [k for k in range(1, n + 1) if E[k] is not None]
    A = np.empty((len(ks), len(x)))
    xk = x
    for k in range(1, n + 1):
        if k > 1:
            xk = xk * x
        if E[k] is not None:
            np.multiply(E[k], xk, out=A[ks.index(k)])
    # column 0 (E_0's) of the conversion is all ones; rows before the first nonzero E_k are E_0
    stop = n + 1 if closed else n
    first = 0 if E[0] is not None else min(ks[0], stop - 1)
    B = _bernstein_matrix(n)[first:stop, ks] @ A
    top = B.max(axis=0)
    if E[0] is not None:
        top += E[0]
        return top < L * L
    L2 = L * L
    return (top < L2) & (L2 > 0.0) if np.ndim(L2) or L2 <= 0.0 else top < L2


def _short_before_cubic(b2, E, L, x, closed: bool = False):
    """:func:`_short_before` for the chord ``Σ_{m≥1} b_m δᵐ`` of a cubic from a joint (``b_m``
    its Taylor coefficients there, of which the test reads ``b2 = b₂ (3, n)``; ``E`` the
    chord²'s), cheaper: the chord's Bézier points on ``[0, x]`` are ``0``, ``b₁x/3``,
    ``(2b₁x + b₂x²)/3`` and ``c(x)``, and a ball holding the first three strictly (the last,
    at a root, on its sphere) holds ``c`` on ``[0, x)``: ``E₂x² < 9L²`` and
    ``4E₂x² + 2E₃x³ + |b₂|²x⁴ < 9L²`` (``closed``: and ``|c(x)| < L``, on ``[0, x]``)."""
    L9 = 9.0 * (L * L)
    x2 = x * x
    v = np.einsum("ij,ij->j", b2, b2)
    v *= x
    v += E[3]
    v += E[3]
    v *= x
    v *= x2                                       # |b₂|²x⁴ + 2E₃x³
    q = E[2] * x2
    v += 4.0 * q
    ok = (v < L9) & (q < L9) & (L9 > 0.0)
    if closed:
        ok &= _value(E, x) < L * L
    return ok


#: The largest last Newton step (in the span's parameter) after which a frame is done: a
#: regular crossing's is ~tol_f / |C′|, far below; a grazing one's can be 1e-4 or more.
_DONE_STEP = 1e-5


def _newton_chord(E, L, tol_f, x, iterations: int, x_max=None, full_steps: int = 2):
    """Newton on ``|chord(x)| = L`` with ``|chord(x)|² = Σ E_n xⁿ`` (``E_n (n,)``, None for
    zero; ``L``, ``tol_f`` scalars or ``(n,)``), from ``x (n,)``: ``full_steps`` steps on every
    frame (closeness is first read at the last of them), then only on the frames left. A frame
    is done one step after ``|chord − L| <= tol_f`` with a step below ``_DONE_STEP`` (from
    there the step lands within ~tol_f²; where the chord only grazes L, |chord − L| is small
    while the root is still a long step away, and such a frame goes on stepping).
    ``x_max (n,)``: after the full steps, frames still iterating past it with the chord there
    still short stop, not done (their root lies past the span: the caller goes on in the next
    one). Returns ``(x, done (n,) bool)``."""
    n = len(x)
    out = done = None
    idx = None                                       # frames still iterating (None: all)
    for it in range(iterations):
        v, d = _value_slope(E, x)
        sq = np.sqrt(v)
        f = sq - L
        last_full = it + 1 >= full_steps             # before it every frame steps on anyway
        if last_full:
            near = np.abs(f) <= tol_f
        f *= sq
        f /= d
        f += f
        x = x - f                                    # f / f′ with f′ = Q′ / (2√Q)
        if not last_full:
            continue
        near &= np.abs(f) <= _DONE_STEP
        if near.all():
            if idx is None:
                return x, near
            out[idx] = x
            done[idx] = True
            return out, done
        go_on = ~near                                # go on with the frames left only
        beyond = go_on & (x > x_max) if x_max is not None else None
        if beyond is not None and beyond.any():
            j = np.nonzero(beyond)[0]
            Lj = _rows(L, j)
            go_on[j[_value([None if e is None else e[j] for e in E], x_max[j]) < Lj * Lj]] = False
        k = np.nonzero(go_on)[0]
        if idx is None:
            out, done = x, near.copy()
            idx = k
        else:                                        # the frames leaving: done, or stopped past x_max
            fin = np.nonzero(~go_on)[0]
            out[idx[fin]] = x[fin]
            done[idx[fin]] = near[fin]
            idx = idx[k]
        x = x[k]
        E = [None if e is None else e[k] for e in E]
        L = _rows(L, k)
        tol_f = _rows(tol_f, k)
        if x_max is not None:
            x_max = x_max[k]
        if not len(k):
            break
    if idx is None:
        return x, np.zeros(n, dtype=bool)
    out[idx] = x
    return out, done


def _chord_chain(curve: PowerBasisCurve, u0, lengths, tol: float = 1e-9, iterations: int = 10):
    """Joint points along an animated power-basis ``curve`` for bone chord ``lengths`` (list
    of ``()`` or ``(F,)``), from ``u0 (F,)``; all frames at once. Returns a list of ``(3, F)``.

    Within a span the curve is a polynomial, so with the span's Taylor coefficients ``a_m``
    at the previous joint the chord is ``|Σ a_m δᵐ|`` exactly and its square a polynomial
    in ``δ`` whose coefficients are a few dot products: Newton then runs on ``(F,)`` numbers
    (:func:`_newton_chord`), from the series root to third order (:func:`_series_root`).
    A root past the span's end (on the polynomial's continuation) means the
    joint lies in a later span if the chord at the span's end is still short: those frames
    go on from the next span's start, whose chord ``|C(τ) − P|`` is again a polynomial, the
    continuation's root giving the start (and past the last span, the straight extension).
    A root is kept only where :func:`_short_before` proves the chord short up to it (and a
    frame goes on to the next span only where it proves the chord short to the span's end).
    Frames that do not converge, land before the previous joint, have the chord reach the
    bone length before the span's end with the root after it, or fail that proof, are
    re-solved by :func:`chord_parameters`, whose grid walk (``_GENERAL_SAMPLES`` per span)
    finds the first crossing.
    """
    F = curve.frames
    u = np.broadcast_to(_f(u0), (F,)).astype(np.float64)
    walk = _SpanWalk(curve, u)
    b = _taylor(walk.coef, walk.t)
    points = [b[0]]
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        for bone, L in enumerate(lengths):
            L = np.maximum(_f(L), 0.0)
            P = b[0]
            if L.ndim == 0 and L == 0.0:                 # a zero-length bone: the joint stays
                points.append(P)
                continue
            s_prev, t_prev = walk.s.copy(), walk.t.copy()
            wrong = _advance(walk, b, L, tol, iterations)
            if len(wrong):                              # the general solve, on those frames alone
                sub = curve.select_frames(wrong)        # (its grid walk finer: a fold within a span)
                fu, _ = chord_parameters(sub, walk.parameter(s_prev[wrong], t_prev[wrong]),
                                         np.take(P, wrong, axis=1).T, _rows(L, wrong),
                                         component_grid(sub, _GENERAL_SAMPLES))
                walk.place(wrong, fu)
            b = _taylor(walk.coef, walk.t, 1 if bone == len(lengths) - 1 else None)   # last: the point alone
            points.append(b[0])
    return points


def _advance(walk: _SpanWalk, b, L, tol, iterations):
    """Move every frame of ``walk`` from its joint (Taylor coefficients ``b`` there) to the
    next at chord ``L`` (see :func:`_chord_chain`). Returns the frames left for the general
    solve (an index array)."""
    E = _square_coefficients([None] + b[1:])
    d0 = _series_root(E, L)
    x_end = 1.0 - walk.t                            # to the span's end (none on the straight extension)
    beyond = walk.s == walk.S
    if beyond.any():
        x_end[beyond] = np.inf
    cubic = len(b) == 4
    b2 = b[2] if cubic else None                    # what the cubic's proofs read
    # frames whose series root lies past the span's end with the chord proven short up to
    # it go on in the next span at once, from that root (the in-span solve would only find
    # the continuation's root there): worth splitting the frames when they are many
    ahead = np.nonzero(d0 > x_end)[0]
    onward = ahead[:0]
    if 4 * len(ahead) >= len(d0):
        onward = ahead[_short_to(b2, [None if e is None else e[ahead] for e in E], _rows(L, ahead), x_end[ahead],
                                 ahead, cubic)]
    if len(onward):
        keep = np.ones(len(d0), dtype=bool)
        keep[onward] = False
        stay = np.nonzero(keep)[0]
        Es = [None if e is None else e[stay] for e in E]
        Ls, xs_end, b2 = _rows(L, stay), x_end[stay], np.take(b2, stay, axis=1) if cubic else None
        x, done = _newton_chord(Es, Ls, _chord_tol(Ls, tol), d0[stay], iterations, xs_end)
        walk.t[stay] += x                           # the frames not ok are placed below
    else:
        stay, Es, Ls, xs_end = None, E, L, x_end
        x, done = _newton_chord(E, L, _chord_tol(L, tol), d0, iterations, x_end)
        walk.t += x                                 # the frames not ok are placed below
    past = x > xs_end
    found = done & ~past & ((x > 0.0) | (Ls <= 0.0))
    first = _short_before_cubic(b2, Es, Ls, x) if cubic else _short_before(Es, Ls, x)
    ok = found & first                                # and no crossing before it: the first one
    failed, cross = [], [(onward, d0[onward] - x_end[onward])]
    if not ok.all():
        # the others: the joint lies past the span if the chord stays short up to its end (a
        # root found in the span that is not proven the first, or one found past the end with
        # the chord reaching the length within the span: left for the general solve)
        k = np.nonzero(~ok)[0]
        short = ~found[k] & _short_to(b2, [None if e is None else e[k] for e in Es], _rows(Ls, k),
                                      xs_end[k], k, cubic)
        idx = k if stay is None else stay[k]
        failed.append(idx[~short])
        cross.append((idx[short], (x - xs_end)[k[short]]))
    idx = np.concatenate([c[0] for c in cross])
    if len(idx):
        failed.append(_cross_spans(walk, np.take(b[0], idx, axis=1), idx, _rows(L, idx),
                                   np.concatenate([c[1] for c in cross]), tol, iterations))
    return np.concatenate(failed) if failed else np.zeros(0, dtype=np.intp)


def _short_to(b2, E, L, x, idx, cubic: bool):
    """Whether the chord from a joint stays below ``L`` on all of ``[0, x]`` (closed), for
    frames ``idx`` (``E``, ``L``, ``x`` already theirs; ``b2 (3, n)``: the Taylor coefficient
    ``b₂`` at the joints ``idx`` indexes, read on a cubic): :func:`_short_before_cubic` on a
    cubic, else :func:`_short_before`."""
    if cubic:
        return _short_before_cubic(np.take(b2, idx, axis=1), E, L, x, True)
    return _short_before(E, L, x, closed=True)


def _series_root(E, L):
    """Start ``δ (n,)`` for the chord ``√(Σ E_n δⁿ) = L`` from a joint (``E_0 = E_1 = 0``):
    with ``δ₀ = L/√E₂`` and ``δ = δ₀x``, ``x√(1 + βx + γx² + εx³ + …) = 1`` for ``β = E₃δ₀/E₂``,
    ``γ = E₄δ₀²/E₂``, ``ε = E₅δ₀³/E₂``; its series root to third order is
    ``x ≈ 1 − β(1/2 − β(5/8 − β)) − γ(1/2 − 3β/2) − ε/2`` (clipped to [0.5, 1.5]; the third
    order terms take the chord's error at the start from ~1e-3 to ~3e-4 of L on a strongly
    curved chain, so fewer frames need a third Newton step)."""
    inv = 1.0 / E[2]
    d0 = L * np.sqrt(inv)
    if len(E) <= 3:                                 # a line: exact
        return d0
    r = d0 * inv
    beta = E[3] * r
    y = 0.625 - beta
    y *= beta
    np.subtract(0.5, y, out=y)
    y *= beta
    if len(E) > 4:
        g = beta * -1.5
        g += 0.5
        g *= E[4] * d0
        g *= r
        y += g
    if len(E) > 5:
        e = E[5] * (d0 * d0)
        e *= r
        e *= 0.5
        y += e
    np.subtract(1.0, y, out=y)
    d0 *= np.minimum(np.maximum(y, 0.5, out=y), 1.5, out=y)
    return d0


def _cross_spans(walk: _SpanWalk, P, idx, L, over, tol, iterations):
    """Frames ``idx (n,)`` whose next joint lies past their span: go on span by span from
    point ``P (3, n)``; ``over (n,)``: how far past the span's end (its ``t`` units) the
    polynomial's continuation reached the length, the start in the next span. Returns the
    frames that failed (left for the caller to place)."""
    S = walk.S
    s = walk.s[idx]
    failed = []
    while len(idx):
        over = over * (walk.width[s + 1] / walk.width[s + 2])
        s = s + 1
        coef = walk.coefficients(s, idx)
        w = [coef[0] - P] + coef[1:]
        line = s >= S                               # the straight extension: chord² a quadratic
        if line.all():
            w[2:] = [None] * (len(w) - 2)
        E = _square_coefficients(w)
        if line.all():
            x, done = _line_root(E, L)
        elif not line.any():
            x, done = _newton_chord(E, L, _chord_tol(L, tol), _unit_clip(over), iterations, np.ones(len(idx)))
        else:                                       # the line's root on its frames, Newton on the others
            x, done = np.empty(len(idx)), np.empty(len(idx), dtype=bool)
            k = np.nonzero(line)[0]
            x[k], done[k] = _line_root([e[k] for e in E[:3]], _rows(L, k))
            k = np.nonzero(~line)[0]
            Lk = _rows(L, k)
            x[k], done[k] = _newton_chord([e[k] for e in E], Lk, _chord_tol(Lk, tol), _unit_clip(over[k]),
                                          iterations, np.ones(len(k)))
        past = (x > 1.0) & ~line
        ok = done & ~past & (x >= 0.0)
        if not line.all():                          # the first crossing in the span (a line's is)
            ok &= line | _short_from_point(w, E, L, x)
        if ok.all():
            walk.settle(idx, s, x, coef)
        else:
            k = np.nonzero(ok)[0]
            walk.settle(idx[k], s[k], x[k], [np.take(c, k, axis=1) for c in coef])
        failed.append(idx[~ok & ~past])
        if not past.any():
            break
        k = np.nonzero(past)[0]
        short = _short_from_point([None if c is None else np.take(c, k, axis=1) for c in w],
                                  [None if e is None else e[k] for e in E], _rows(L, k), np.ones(len(k)), True)
        failed.append(idx[k[~short]])
        k = k[short]
        idx, s, P, over = idx[k], s[k], np.take(P, k, axis=1), x[k] - 1.0
        L = _rows(L, k)
    return np.concatenate(failed) if failed else np.zeros(0, dtype=np.intp)


def _short_from_point(w, E, L, x, closed: bool = False):
    """:func:`_short_before` for the chord ``|Σ w_m τᵐ|`` from a point to a span (``w_m (3, n)``,
    ``E`` the chord²'s coefficients); on a cubic span first the cheaper hull test: the chord's
    Bézier points on ``[0, x]`` are ``w₀``, ``p₁ = w₀ + w₁x/3``, ``p₂ = p₁ + (w₁ + w₂x)·x/3`` and
    ``c(x)``, and a ball holding the first three strictly (the last, at a root, on its sphere)
    holds ``c`` on ``[0, x)`` (``closed``: and ``|c(x)| < L``, on ``[0, x]``). The frames it
    leaves unproven get the Bernstein bound."""
    if len(w) != 4 or w[2] is None:
        return _short_before(E, L, x, closed)
    h = x / 3.0
    p1 = w[1] * h
    p1 += w[0]
    p2 = w[2] * x
    p2 += w[1]
    p2 *= h
    p2 += p1
    L2 = L * L
    ok = (E[0] < L2) & (np.einsum("ij,ij->j", p1, p1) < L2) & (np.einsum("ij,ij->j", p2, p2) < L2)
    if closed:
        ok &= _value(E, x) < L2
    if not ok.all():
        k = np.nonzero(~ok)[0]
        ok[k] = _short_before([None if e is None else e[k] for e in E], _rows(L, k), x[k], closed)
    return ok


def _line_root(E, L):
    """The larger root ``x (n,)`` of ``E₀ + E₁x + E₂x² = L²`` (a chord from a point to a
    line, ``E_n (n,)``), in the cancellation-free form, and whether it is valid (a line
    with a direction, the point closer than ``L``: then the root is positive)."""
    b = 0.5 * E[1]
    c = E[0] - L * L
    root = np.sqrt(np.maximum(b * b - E[2] * c, 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        x = np.where(b >= 0.0, -c / (b + root), (root - b) / E[2])
    return x, (E[2] > 0.0) & (c < 0.0) & np.isfinite(x)


def _join3(c):
    out = np.empty(np.shape(c[0]) + (3,))
    out[..., 0], out[..., 1], out[..., 2] = c
    return out


# --------------------------------------------------------------------------- quaternion components
# The orientation pass works on quaternion components ``(x, y, z, w)``, each ``()`` or ``(F,)``:
# numpy's loops over a last axis of 4 are several times slower than over frames.

def _mul(a, b):
    """``a·b``, or None when a constant factor is 0 (constant rest quaternions are often
    sparse: identity orientations, single-axis orients); a constant 1 costs nothing.
    Constants are Python / numpy floats (``isinstance(x, float)``: a cheap test, this runs
    a few thousand times per solve)."""
    if isinstance(a, float):
        if a == 0.0:
            return None
        if a == 1.0:
            return b
    if isinstance(b, float):
        if b == 0.0:
            return None
        if b == 1.0:
            return a
    return a * b


def _ps(plus, minus=()):
    """``Σ a·b`` over ``plus`` pairs minus ``Σ a·b`` over ``minus`` pairs (zeros skipped)."""
    total = None
    for sign, pairs in ((1.0, plus), (-1.0, minus)):
        for a, b in pairs:
            v = _mul(a, b)
            if v is None:
                continue
            if total is None:
                total = v if sign > 0 else -v
            else:
                total = total + v if sign > 0 else total - v
    return 0.0 if total is None else total


def _qc(q):
    """Components of ``q (..., 4)`` (floats for a constant quaternion)."""
    q = _f(q)
    if q.ndim == 1:
        return tuple(float(c) for c in q)
    return q[..., 0], q[..., 1], q[..., 2], q[..., 3]


def _qmul(a, b):
    """Hamilton product ``a ⊗ b`` on components (``b`` applied first)."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    kinds = [isinstance(c, float) for c in (ax, ay, az, aw, bx, by, bz, bw)]
    if all(kinds) or not any(kinds):
        # All animated: no zeros to skip. All constant (rest data; a first evaluation builds a
        # few hundred): plain float arithmetic, a few times faster than skipping. Adding a zero
        # term changes no nonzero partial sum, so every nonzero component has the skipping sum's
        # bits; only a zero component's sign can differ, which nothing reading these constants
        # sees (the skipping tests compare with 0.0, lru keys hash ±0 alike, matrix products
        # accumulate from +0).
        return (aw * bx + ax * bw + ay * bz - az * by, aw * by + ay * bw + az * bx - ax * bz,
                aw * bz + az * bw + ax * by - ay * bx, aw * bw - ax * bx - ay * by - az * bz)
    return (_ps(((aw, bx), (ax, bw), (ay, bz)), ((az, by),)),
            _ps(((aw, by), (ay, bw), (az, bx)), ((ax, bz),)),
            _ps(((aw, bz), (az, bw), (ax, by)), ((ay, bx),)),
            _ps(((aw, bw),), ((ax, bx), (ay, by), (az, bz))))


@functools.lru_cache(maxsize=1024)
def _sandwich(left, right) -> tuple:
    """The constant 4×4 matrix ``A`` (rows of floats) with ``left ⊗ q ⊗ right = A @ q``
    (components x, y, z, w) for constant quaternions given as tuples of floats."""
    cols = [_qmul(left, _qmul(tuple(float(c) for c in e), right)) for e in np.eye(4)]
    return tuple(tuple(float(cols[j][i]) for j in range(4)) for i in range(4))


@functools.lru_cache(maxsize=1024)
def _sandwich_matrix(left, right, scale: float = 1.0) -> np.ndarray:
    """:func:`_sandwich` as a ``(4, 4)`` array times ``scale``: applied to quaternions stored as
    rows of a ``(4, F)`` array it is one matrix product (several times faster than the
    sixteen component products)."""
    m = np.array(_sandwich(left, right)) * scale
    m.setflags(write=False)
    return m


_IDENTITY_Q = (0.0, 0.0, 0.0, 1.0)


def _qconj(q):
    return (-q[0], -q[1], -q[2], q[3])


def _qrot(q, v):
    """``q`` applied to vector components ``v``: ``v + w·t + q⃗ × t`` with ``t = 2 q⃗ × v``."""
    x, y, z, w = q
    t = (2.0 * _ps(((y, v[2]),), ((z, v[1]),)), 2.0 * _ps(((z, v[0]),), ((x, v[2]),)),
         2.0 * _ps(((x, v[1]),), ((y, v[0]),)))
    return (v[0] + _ps(((w, t[0]), (y, t[2])), ((z, t[1]),)),
            v[1] + _ps(((w, t[1]), (z, t[0])), ((x, t[2]),)),
            v[2] + _ps(((w, t[2]), (x, t[1])), ((y, t[0]),)))


def _qrot_inv(q, v):
    """``q*`` applied to ``v`` (the inverse rotation): :func:`_qrot` of ``(−q⃗, w)`` without
    forming the negated components (negation is exact: the same numbers)."""
    x, y, z, w = q
    if not any(isinstance(c, float) for c in (x, y, z, w, *v)):         # all animated: no zeros to skip
        t0, t1, t2 = 2.0 * (z * v[1] - y * v[2]), 2.0 * (x * v[2] - z * v[0]), 2.0 * (y * v[0] - x * v[1])
        return (v[0] + w * t0 + z * t1 - y * t2, v[1] + w * t1 + x * t2 - z * t0, v[2] + w * t2 + y * t0 - x * t1)
    t = (2.0 * _ps(((z, v[1]),), ((y, v[2]),)), 2.0 * _ps(((x, v[2]),), ((z, v[0]),)),
         2.0 * _ps(((y, v[0]),), ((x, v[1]),)))
    return (v[0] + _ps(((w, t[0]), (z, t[1])), ((y, t[2]),)),
            v[1] + _ps(((w, t[1]), (x, t[2])), ((z, t[0]),)),
            v[2] + _ps(((w, t[2]), (y, t[0])), ((x, t[1]),)))


def _qbetween(a, b):
    """:func:`autorig.math.quat_between` of unit vector components ``a`` onto ``b``, as the
    rows ``(4, …)`` of one array (x, y, z, w)."""
    cx = _ps(((a[1], b[2]),), ((a[2], b[1]),))
    cy = _ps(((a[2], b[0]),), ((a[0], b[2]),))
    cz = _ps(((a[0], b[1]),), ((a[1], b[0]),))
    cw = 1.0 + _ps(((a[0], b[0]), (a[1], b[1]), (a[2], b[2])))
    n = np.sqrt(np.maximum(2.0 * cw, 0.0))    # |a × b|² + (1 + a·b)² = 2(1 + a·b) for unit a, b
    if np.all(n > 1e-9):
        inv = 1.0 / n
        out = np.empty((4,) + np.broadcast_shapes(*(np.shape(c) for c in (*a, *b))))
        for row, c in zip(out, (cx, cy, cz, cw)):
            np.multiply(c, inv, out=row)
        return out
    q = quat_between(_join3(np.broadcast_arrays(*a)), _join3(np.broadcast_arrays(*b)))   # opposite: 180° flips
    return np.ascontiguousarray(np.moveaxis(q, -1, 0))


def _qentry(q, prescaled: bool = False):
    """``entry(r, c)`` of the rotation matrix of unit ``q`` (products of unit quaternions: no
    normalization), each product computed once, on first use. ``prescaled``: ``q`` is √2 times
    the unit quaternion, so each product ``2·a·b`` is one multiplication."""
    x, y, z, w = q
    comps = {"x": x, "y": y, "z": z, "w": w}
    cache = {}

    def p(name):
        v = cache.get(name)
        if v is None:
            a, b = name
            v = cache[name] = comps[a] * comps[b] if prescaled else comps[a] * (comps[b] * 2.0)
        return v

    table = {(0, 0): lambda: 1.0 - (p("yy") + p("zz")), (0, 1): lambda: p("xy") - p("wz"),
             (0, 2): lambda: p("xz") + p("wy"), (1, 0): lambda: p("xy") + p("wz"),
             (1, 1): lambda: 1.0 - (p("xx") + p("zz")), (1, 2): lambda: p("yz") - p("wx"),
             (2, 0): lambda: p("xz") - p("wy"), (2, 1): lambda: p("yz") + p("wx"),
             (2, 2): lambda: 1.0 - (p("xx") + p("yy"))}
    return lambda r, c: table[(r, c)]()


def _unit_c(v):
    """Normalized components and a mask of the vectors longer than 1e-12 (zero stays zero)."""
    n = np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    ok = n > 1e-12
    if not np.ndim(n):
        inv = 1.0 / n if ok else 0.0
    elif ok.all():                                   # the common case: no masking passes
        inv = 1.0 / n
    else:
        inv = np.where(ok, 1.0 / np.where(ok, n, 1.0), 0.0)
    return (v[0] * inv, v[1] * inv, v[2] * inv), ok


def _perp_c(v, axis):
    """``v`` without its part along unit ``axis`` (components)."""
    a = components_dot(v, axis)
    return (v[0] - a * axis[0], v[1] - a * axis[1], v[2] - a * axis[2])


def _matrix_c(q):
    """Rotation matrix of quaternion components as rows of components ``m[r][c]``."""
    e = _qentry(q)
    return [[e(r, c) for c in range(3)] for r in range(3)]


def _advanced_frames(inp, transported, dirs, pts, fraction, pim, ref, right=None):
    """:func:`_advanced_twist` on components: each joint's orientation ``m[r][c]`` (rows of
    ``(F,)`` components) re-aimed so its ``dWorldUpAxis`` turns toward the world up; ``None``
    for the relative type (the transported frames stay). ``transported()``: the transported
    orientations (quaternion components per joint), asked for only where read (the
    "closest" up axis, frames without an up ⟂ the bone). ``right[k]``: a constant quaternion
    (tuple of floats) applied on the right of joint k's result (its roll/twist), folded into
    the up's turn about the bone where the up is interpolated (but for "closest"), else into
    the constant local frame (the product cached by ``ref``)."""
    wut = int(_scalar_enum(inp["dWorldUpType"]))
    if wut == 7:
        return None
    pim = _f(pim)
    lin = pim[..., :3, :3]

    def local_dir(v):
        return tuple(_ps(((lin[..., r, 0], v[0]), (lin[..., r, 1], v[1]), (lin[..., r, 2], v[2])))
                     for r in range(3))

    def local_point(m):
        p = (m[..., 0, 3], m[..., 1, 3], m[..., 2, 3])
        d = local_dir(p)
        return tuple(d[r] + pim[..., r, 3] for r in range(3))

    def world_dir(m, v):
        return orthonormal_apply(m, v)

    m0, m1 = _f(inp["dWorldUpMatrix"]), _f(inp["dWorldUpMatrixEnd"])
    v0, v1 = vector_components(inp["dWorldUpVector"]), vector_components(inp["dWorldUpVectorEnd"])
    start_const = end_const = None
    start_pt = end_pt = None
    if wut == 0:
        start_const = local_dir((0.0, 1.0, 0.0))
    elif wut in (1, 2):
        start_pt = local_point(m0)
        end_pt = local_point(m1) if wut == 2 else None
    elif wut in (3, 4):
        start_const = local_dir(world_dir(m0, v0))
        end_const = local_dir(world_dir(m1, v1)) if wut == 4 else None
    elif wut in (5, 6):
        start_const = local_dir(v0)
        end_const = local_dir(v1) if wut == 6 else None
    axis_index, sign = _UP_AXES[int(_scalar_enum(inp["dWorldUpAxis"]))]
    out = []
    for k, d in enumerate(dirs):
        if not ref.has_axis[k]:                      # no bone axis: the transported (rest) frame stays
            cur = _qentry(transported()[k])
            out.append([[cur(r, c) for c in range(3)] for r in range(3)])
            continue
        if start_pt is not None:
            s = tuple(start_pt[i] - pts[k][i] for i in range(3))
            e = tuple(end_pt[i] - pts[k][i] for i in range(3)) if end_pt is not None else None
        else:
            s, e = start_const, end_const
        # closest: the sign that turns least from the transported frame (none for an up axis
        # along the bone: its fallback axis is aimed at the up unsigned, as in the general path)
        closest = sign == 0.0 and not ref.up_along_bone(k, axis_index)
        tw = None if right is None else right[k]
        fold = False                                 # tw folded into the up's turn (below)
        if e is None:                                # one up for the whole chain: its part ⟂ the bone
            up, up_ok = _unit_c(_perp_c(s, d))
        else:                                        # interpolate_up_by_angle
            su, s_ok = _unit_c(_perp_c(s, d))
            if not np.all(s_ok):                     # no start up ⟂ the bone: the end's (then no turn)
                eu, _ = _unit_c(_perp_c(e, d))
                su = tuple(np.where(s_ok, su[i], eu[i]) for i in range(3))
            ds = components_cross(d, su)
            # the turn from su to the end up's part ⟂ the bone, from the end up's coordinates
            # in (su, d × su): neither projecting nor normalizing it (atan2 ignores the factor)
            ec, es = components_dot(su, e), components_dot(ds, e)
            phi = np.arctan2(es, ec)
            e_ok = ec * ec + es * es > 1e-24         # |end up ⟂ bone| > 1e-12, else no turn
            if not np.all(e_ok):
                phi = np.where(e_ok, phi, 0.0)
            # cos and sin of the turn from tan of its half: one transcendental call instead of
            # two, ~10× cheaper here (exact but for rounding at any angle: tan stays finite)
            half = (0.5 * fraction[k]) * phi
            # a constant twist tw about the local bone axis on the right (W @ localᵀ @ T(tw) =
            # W @ R_x(2h) @ localᵀ, the local frame's first column being the bone axis) turns
            # the world up about d by its angle 2h: added to the turn, no matrix product for it
            # (not for closest, whose sign is read from the untwisted up)
            fold = tw is not None and not closest
            if fold:
                half += ref.twist_half(k, tw)
            tau = np.tan(half)
            t2 = tau * tau
            inv = 1.0 / (1.0 + t2)
            ca, sa = (1.0 - t2) * inv, (2.0 * tau) * inv
            up = tuple(ca * su[i] + sa * ds[i] for i in range(3))
            up_ok = (up[0] != 0.0) | (up[1] != 0.0) | (up[2] != 0.0)
        cur = None                                   # the transported frame's entries, on demand
        if closest:
            cur = _qentry(transported()[k])
            sgn = np.where(components_dot((cur(0, axis_index), cur(1, axis_index), cur(2, axis_index)), up) < 0.0, -1.0, 1.0)
        # world frame [d, up, d × up]: up already is a unit vector ⟂ d where up_ok (both
        # branches above build it so); elsewhere the transported frame is kept below
        # O = W @ localᵀ (@ right), K constant (None: the identity); W's columns are d, ±up, ±d × up
        K = ref.up_frame_times(k, axis_index, sign, None if fold else tw)
        new = _world_frame(d, up, sgn if closest else None)
        if K is not None:
            new = _times_const(new, K)
        if not np.all(up_ok):
            cur = cur or _qentry(transported()[k])
            keep = [[cur(r, c) for c in range(3)] for r in range(3)]
            if tw is not None:
                keep = _mm(keep, _const_rows(ref.twist_matrix(tw)))
            new = [[np.where(up_ok, new[r][c], keep[r][c]) for c in range(3)] for r in range(3)]
        out.append(new)
    return out


def _world_frame(d, up, sgn=None) -> np.ndarray:
    """The frame ``[d, up, d × up]`` ``(3, 3, F)`` (``m[r, c]``) from component vectors ``d``, ``up``
    (``(F,)`` each), written in place; ``sgn (F,)``: flips columns 1 and 2 where −1."""
    W = np.empty((3, 3) + np.broadcast_shapes(*(np.shape(c) for c in d + up)))
    for r in range(3):
        W[r, 0] = d[r]
        if sgn is None:
            W[r, 1] = up[r]
        else:
            np.multiply(up[r], sgn, out=W[r, 1])
    for r, (a, b) in enumerate(((1, 2), (2, 0), (0, 1))):     # (d × up)_r = d_a·up_b − d_b·up_a
        col = W[r, 2]
        np.multiply(d[a], W[b, 1], out=col)
        col -= d[b] * W[a, 1]
    return W


def _mm(a, b):
    """Product of two 3×3 matrices given as rows of components (constant zeros skipped)."""
    return [[_ps(((a[r][0], b[0][c]), (a[r][1], b[1][c]), (a[r][2], b[2][c]))) for c in range(3)] for r in range(3)]


def _times_const(m, K) -> np.ndarray:
    """``M @ K`` for a 3×3 matrix ``M`` of ``(F,)`` components ``m[r][c]`` (nested lists or a
    ``(3, 3, F)`` array) and a constant ``K (3, 3)``: a ``(3, 3, F)`` array, from one matrix
    product (several times faster than the 27 component products)."""
    if not isinstance(m, np.ndarray):
        rows = m
        m = np.empty((3, 3) + np.broadcast_shapes(*(np.shape(c) for row in rows for c in row)))
        for r in range(3):
            for c in range(3):
                m[r, c] = rows[r][c]
    return np.matmul(np.asarray(K).T, m)          # row r: Kᵀ @ M[r]


def _transpose_product_entries(B, C):
    """``entry(r, c)`` of ``Bᵀ C`` for 3×3 matrices of components ``m[r][c]`` (``(3, 3, F)``
    arrays or nested lists, constant entries allowed). Two arrays: each entry is one einsum
    over the 3 rows (one pass instead of three products and two sums); a constant ``B``
    (nested floats) times an array ``C``: one tensordot for all entries."""
    if isinstance(C, np.ndarray):
        if isinstance(B, np.ndarray):
            return lambda r, c: np.einsum("if,if->f", B[:, r], C[:, c])
        if all(isinstance(x, float) for row in B for x in row):
            D = np.tensordot(np.array(B), C, axes=(0, 0))                  # (3, 3, F): row r = Σ_i B[i][r]·C[i]
            return lambda r, c: D[r, c]
    return lambda r, c: _ps(((B[0][r], C[0][c]), (B[1][r], C[1][c]), (B[2][r], C[2][c])))


def _const_rows(m):
    return [[float(m[r, c]) for c in range(3)] for r in range(3)]


def _bone_axes(ref_ori, ref_bones):
    """Each joint's bone axis in its own rest frame, ``(..., J−1, 3)`` unit vectors, and whether
    it has one, ``(..., J−1)`` bool, from the reference orientations ``(..., J, 3, 3)`` and rest
    bones ``(..., J−1, 3)``: the direction of the child's rest translate; a zero-length bone
    has none of its own and takes the previous bone's (that bone's direction in this joint's
    rest frame); zero-length bones at the start of the chain have none (zeros)."""
    axes = normalize(transform_vectors(np.swapaxes(ref_ori[..., :-1, :, :], -1, -2), ref_bones))
    has = np.any(axes != 0.0, axis=-1)
    if np.all(has):
        return axes, has
    for k in range(1, axes.shape[-2]):
        inherit = ~has[..., k] & has[..., k - 1]
        if np.any(inherit):
            carried = transform_vectors(np.swapaxes(ref_ori[..., k, :, :], -1, -2),
                                        transform_vectors(ref_ori[..., k - 1, :, :], axes[..., k - 1, :]))
            axes[..., k, :] = np.where(inherit[..., None], carried, axes[..., k, :])
            has[..., k] |= inherit
    return axes, has


class _SplineReference:
    """Constant rest data of a spline chain, computed once per chain: reference orientations
    ``q_ref`` (J, 4), each bone's local axis ``local_bones`` (J−1, 3) and whether it has one
    ``has_axis`` (see :func:`_bone_axes`), the rest steps ``r``
    (``q_ref[0]``, then ``q_ref[k−1]* ⊗ q_ref[k]``) and the bone axes through them ``w`` (in
    the parent joint's frame), joints' normalized arc positions ``fraction`` (J−1,), and the
    conjugated jointOrient / rotateAxis quaternions (None where zero)."""

    def __init__(self, chain):
        from autorig.graph.nodes.ik import reference_pose

        ref_pos, ref_ori = reference_pose(chain)
        self.ref_pos, self.ref_ori = ref_pos, ref_ori
        self.ref_bones = ref_pos[1:] - ref_pos[:-1]
        self.q_ref = quat_from_matrix(ref_ori)
        self.local_bones, self.has_axis = _bone_axes(ref_ori, self.ref_bones)
        q = self.q_ref                                                        # (all joints at once)
        steps = np.concatenate([q[:1], quat_multiply(quat_conjugate(q[:-2]), q[1:-1])])
        self.r = [tuple(float(c) for c in q) for q in steps]                 # rest step of joint k
        self._up_frames = {}
        axes = np.where(np.any(self.local_bones != 0.0, axis=-1, keepdims=True), self.local_bones, _X_AXIS)
        # leading zero-length bones: X (the bone is zero in the solve too: no bend)
        self.w = [tuple(float(c) for c in v) for v in quat_rotate(steps, axes)]
        rest_len = chain.lengths()
        cum = np.concatenate([[0.0], np.cumsum(rest_len)])
        total = cum[-1]
        self.fraction = (cum / total if total > _EPS else np.linspace(0.0, 1.0, chain.count))[:-1]
        J1 = chain.count - 1
        self.jo = [None if not np.any(chain.joint_orient[k]) else
                   quat_conjugate(euler_to_quat(chain.joint_orient[k], "xyz")) for k in range(J1)]
        self.ra = [None if not np.any(chain.rotate_axis[k]) else
                   quat_conjugate(euler_to_quat(chain.rotate_axis[k], "xyz")) for k in range(J1)]
        # advanced twist's local rotation Bᵀ C takes JO and RAᵀ as matrices (None where zero)
        self.jo_matrix = [None if q is None else quat_to_matrix(q).T for q in self.jo]
        self.jo_rows = [_const_rows(np.eye(3) if m is None else m) for m in self.jo_matrix]
        self.ra_matrix = [None if q is None else quat_to_matrix(q) for q in self.ra]
        # products of rest data and constant roll / twist inputs, keyed by those inputs
        self._constants = {}

    def _constant(self, key, build):
        """``build()`` kept under ``key`` (the constant inputs it depends on; bounded)."""
        value = self._constants.get(key)
        if value is None:
            if len(self._constants) >= 512:
                self._constants.clear()
            value = self._constants[key] = build()
        return value

    def twists(self, roll: float, twist: float) -> list:
        """Each joint's turn about its bone's local axis by ``roll + twist·fraction`` (radians),
        as quaternion components (tuples of floats); None for all when both are zero, and for
        the joints without a bone axis (they keep their rest orientations)."""
        def build():
            if roll == 0.0 and twist == 0.0:
                return [None] * len(self.fraction)
            half = 0.5 * (roll + twist * self.fraction)
            return [tuple(float(c) for c in (*(axis * np.sin(h)), np.cos(h))) if has else None
                    for axis, h, has in zip(self.local_bones, half, self.has_axis)]
        return self._constant(("twists", roll, twist), build)

    def twist_matrix(self, tw: tuple) -> np.ndarray:
        """Rotation matrix ``(3, 3)`` of constant quaternion components ``tw``."""
        return self._constant(("matrix", tw), lambda: quat_to_matrix(np.array(tw)))

    def local_sandwich(self, k: int, t_prev, t_k):
        """:func:`_local_sandwich` for constant twists (tuples of floats or None), cached."""
        return self._constant(("sandwich", k, t_prev, t_k), lambda: _local_sandwich(self, k, t_prev, t_k))

    def up_frame_times(self, k: int, axis_index: int, sign: float, tw):
        """``local_up_frame(k, …)ᵀ`` times the rotation of constant twist ``tw`` (None: none), ``(3, 3)``;
        None where that product is the identity up to rounding (entries within 4ε of it: a rest
        bone along +X with the +Y up axis, whose frame is built from rounded rest data): no
        product to apply (the frame's entries move by ~1e-15 at most)."""
        def build():
            local_t = self.local_up_frame(k, axis_index, sign).T
            m = local_t if tw is None else local_t @ self.twist_matrix(tw)
            return False if np.abs(m - np.eye(3)).max() <= 4.0 * np.finfo(np.float64).eps else m
        m = self._constant(("up", k, axis_index, sign, tw), build)
        return None if m is False else m

    def twist_half(self, k: int, tw: tuple) -> float:
        """Half the angle of joint ``k``'s constant twist ``tw`` (components of a turn about its
        local bone axis, as :meth:`twists` builds them), radians."""
        def build():
            return float(np.arctan2(np.dot(tw[:3], self.local_bones[k]), tw[3]))
        return self._constant(("half", k, tw), build)

    def local_up_frame(self, k: int, axis_index: int, sign: float) -> np.ndarray:
        """Joint ``k``'s constant local frame for advanced twist ``(3, 3)``: ``[bone axis, up
        axis ⟂ it, their cross]`` (the up axis ``axis_index`` with ``sign``, +1 for "closest";
        a bone along the up axis takes frame_from_axes' fallback). Cached per chain."""
        return self._local_up(k, axis_index, sign)[0]

    def up_along_bone(self, k: int, axis_index: int) -> bool:
        """Whether joint ``k``'s up axis ``axis_index`` lies along its bone axis (its part ⟂ the
        bone within 1e-9): the fallback axis is aimed at the up instead, unsigned (module doc)."""
        return self._local_up(k, axis_index, 1.0)[1]

    def _local_up(self, k: int, axis_index: int, sign: float):
        """:meth:`local_up_frame` and :meth:`up_along_bone`, cached per chain."""
        key = (k, axis_index, sign)
        entry = self._up_frames.get(key)
        if entry is None:
            lb = self.local_bones[k]
            ax = np.zeros(3)
            ax[axis_index] = 1.0 if sign == 0.0 else sign
            ax_l = ax - np.dot(ax, lb) * lb
            along = not (np.linalg.norm(ax_l) > 1e-9)
            if not along:
                ax_l = ax_l / np.linalg.norm(ax_l)
            else:
                ax_l = frame_from_axes(lb, np.zeros(3))[:, 1]
            entry = self._up_frames[key] = (frame_from_axes(lb, ax_l), along)
        return entry


def _local_sandwich(ref: _SplineReference, k: int, t_prev, t_k):
    """Joint ``k``'s local rotation without advanced twist is ``L ⊗ q_k ⊗ R`` (see
    :func:`_solve_framed`) with ``L = JO* ⊗ t_{k−1}*`` (None when both are identity) and
    ``R = r_k ⊗ t_k ⊗ RA*``, twists ``t`` as quaternion components or None. Returns
    ``(L, R, A)``: ``A (4, 4)`` is √2·(q ↦ L ⊗ q ⊗ R) when both are constant and L is not
    None, else None."""
    left = _qc(ref.jo[k]) if ref.jo[k] is not None else None
    if t_prev is not None:
        left = _qconj(t_prev) if left is None else _qmul(left, _qconj(t_prev))
    right = ref.r[k]
    if t_k is not None:
        right = _qmul(right, t_k)
    if ref.ra[k] is not None:
        right = _qmul(right, _qc(ref.ra[k]))
    if left is not None and all(isinstance(c, float) for c in left + right):
        # left ⊗ q ⊗ right is linear in q: one constant 4×4 product instead of two ⊗
        # √2 folded into the constant matrix: the entries' products 2·a·b are single products
        return left, right, _sandwich_matrix(tuple(float(c) for c in left), tuple(float(c) for c in right), _SQRT2)
    return left, right, None


def _spline_reference(chain):
    from autorig.graph.nodes.ik import cached_for_rest

    return cached_for_rest(chain, "spline", _SplineReference)


def _bone_units(pts):
    """Each bone's unit direction (components ``(F,)``, zero where the bone has zero length)
    and the mask of those zero-length frames (None where there are none), from joint points
    ``pts`` (list of ``(3, F)``)."""
    units = []
    for k in range(len(pts) - 1):
        b = tuple(pts[k + 1][i] - pts[k][i] for i in range(3))
        ln = np.sqrt(b[0] * b[0] + b[1] * b[1] + b[2] * b[2])
        ok = ln > 1e-12
        if np.all(ok):
            inv = 1.0 / ln
            units.append(((b[0] * inv, b[1] * inv, b[2] * inv), None))
        else:
            inv = np.where(ok, 1.0 / np.where(ok, ln, 1.0), 0.0)
            units.append((tuple(b[i] * inv for i in range(3)), ~ok))
    return units


def _transport(ref: "_SplineReference", units, F: int, last: bool):
    """Parallel transport down the chain (see :func:`_solve_framed`): each joint's world
    orientation ``o_k`` (quaternion components ``(F,)``), its unit bone direction ``d_k`` (a
    zero-length bone's: its transported axis) and the bends ``q_k`` (rows ``(4, F)``), from the
    bones' :func:`_bone_units`. ``last``: also the last joint's orientation (else only its
    bend)."""
    quats, dirs, bends = [], [], []
    prev = None
    n_bones = len(units)
    for k, (d, zero) in enumerate(units):
        w = ref.w[k]
        d_local = d if prev is None else _qrot_inv(prev, d)
        if zero is not None:                                # a zero bone keeps the transported axis
            d_local = tuple(np.where(zero, w[i], d_local[i]) for i in range(3))
            pre_d = w if prev is None else _qrot(prev, w)
            d = tuple(np.where(zero, pre_d[i], d[i]) for i in range(3))
        bend = _qbetween(w, d_local)
        dirs.append(d)
        bends.append(bend)
        if k == n_bones - 1 and not last:                 # the last orientation has no use
            break
        step = _sandwich_matrix(_IDENTITY_Q, ref.r[k]) @ bend          # bend ⊗ r_k
        o = tuple(step) if prev is None else _qmul(prev, step)
        o = tuple(c if np.shape(c) == (F,) else np.broadcast_to(c, (F,)) for c in o)
        quats.append(o)
        prev = o
    return quats, dirs, bends


def _solve_framed(chain, inp, model: PowerBasisCurve, lengths, scale, pim):
    """:func:`solve_spline_ik` for constant rest data on an animated power-basis curve, in
    components over frames (the common case; same results as the general path).
    ``lengths``: the bones' chord lengths, ``(J−1,)``, or ``(F, J−1)`` with animated stretch."""
    ref = _spline_reference(chain)
    F = model.frames
    J = chain.count
    offset = _f(inp["offset"])
    u0 = np.broadcast_to(model.lo + offset * (model.hi - model.lo), (F,))
    # one length per bone: a scalar, or a contiguous (F,) row when stretch animates it
    bones = np.ascontiguousarray(np.moveaxis(lengths, -1, 0))
    pts = _chord_chain(model, u0, list(bones))
    units = _bone_units(pts)
    # parallel transport (module doc, step 3): o_k = between(pre_d, d_k) ⊗ pre with
    # pre = o_{k−1} ⊗ r_k (r_k = q_ref[k−1]* ⊗ q_ref[k], the rest step) and pre_d the bone's
    # local axis through pre. In joint k−1's frame that is o_k = o_{k−1} ⊗ q_k ⊗ r_k with
    # q_k = between(w_k, o_{k−1}* d_k), w_k = r_k applied to the local axis (a constant): the
    # local rotation needs no product with o_{k−1}.
    advanced = bool(np.asarray(inp["dTwistControlEnable"]).reshape(-1)[0])
    if advanced:
        # advanced twist aims each joint from its bone and up alone: the transported frames
        # are read only where that frame is undefined or for the "closest" up axis, so they
        # are computed on first use (unless a zero-length bone needs them for its direction)
        transport = functools.cache(lambda: _transport(ref, units, F, True))
        dirs = transport()[1] if any(zero is not None for _, zero in units) else [d for d, _ in units]
    else:
        bends = _transport(ref, units, F, False)[2]
    roll = _f(inp["roll"])
    twist = _f(inp["twist"])
    twists = [None] * (J - 1)
    if roll.ndim == 0 and twist.ndim == 0:
        twists = ref.twists(float(roll), float(twist))
    elif np.any(roll != 0.0) or np.any(twist != 0.0):
        # turning about the bone in world = turning about the bone's local axis on the right
        for k in range(J - 1):
            if not ref.has_axis[k]:                     # no bone axis: the rest orientation stays
                continue
            half = 0.5 * (roll + twist * ref.fraction[k])
            sn = np.sin(half)
            axis = ref.local_bones[k]
            tw = (float(axis[0]) * sn, float(axis[1]) * sn, float(axis[2]) * sn, np.cos(half))
            twists[k] = tuple(float(c) for c in tw) if np.ndim(half) == 0 else tw
    mats = None
    if advanced:                           # (a zero-length bone's direction: its transported axis)
        constant = [tw is not None and all(isinstance(c, float) for c in tw) for tw in twists]
        right = [tw if c else None for tw, c in zip(twists, constant)]
        mats = _advanced_frames(inp, lambda: transport()[0], dirs, pts, ref.fraction, pim, ref, right)
        if mats is not None:
            for k in range(J - 1):
                if twists[k] is not None and not constant[k]:
                    mats[k] = _mm(mats[k], _matrix_c(twists[k]))
    if advanced and mats is None:          # the relative up type: the transported frames stay
        bends = transport()[2]
    rot = np.empty((J - 1, F, 3))          # joint-major: each joint's outRotate is contiguous
    for k in range(J - 1):
        order = int(chain.rotate_order[k])
        if mats is None:
            # local rotation JO* ⊗ (o_{k−1} ⊗ t_{k−1})* ⊗ o_k ⊗ t_k ⊗ RA* = L ⊗ q_k ⊗ R with
            # L = JO* ⊗ t_{k−1}*, R = r_k ⊗ t_k ⊗ RA* (constants unless roll/twist are animated)
            t_prev = twists[k - 1] if k else None
            constant = all(t is None or all(isinstance(c, float) for c in t) for t in (t_prev, twists[k]))
            left, right, A = ref.local_sandwich(k, t_prev, twists[k]) if constant \
                else _local_sandwich(ref, k, t_prev, twists[k])
            if A is not None:
                euler_from_entries(_qentry(A @ bends[k], prescaled=True), order, (F,), out=rot[k])
                continue
            local = _qmul(bends[k], right)
            if left is not None:
                local = _qmul(left, local)
            euler_from_entries(_qentry(local), order, (F,), out=rot[k])
            continue
        # local rotation JOᵀ O_{k−1}ᵀ O_k RAᵀ = Bᵀ C with B = O_{k−1} JO, C = O_k RAᵀ
        jo = ref.jo_matrix[k]
        B = ref.jo_rows[k] if k == 0 else (mats[k - 1] if jo is None else _times_const(mats[k - 1], jo))
        C = mats[k] if ref.ra_matrix[k] is None else _times_const(mats[k], ref.ra_matrix[k])
        euler_from_entries(_transpose_product_entries(B, C), order, (F,), out=rot[k])
    return np.moveaxis(rot, 0, 1), scale, _join3(pts[0])


_UP_AXES = {0: (1, 1.0), 1: (1, -1.0), 2: (1, 0.0), 3: (2, 1.0), 4: (2, -1.0), 5: (2, 0.0),
            6: (0, 1.0), 7: (0, -1.0), 8: (0, 0.0)}


def solve_spline_ik(chain, inp, pim):
    """Spline IK for :class:`autorig.graph.nodes.ik.Chain` ``chain`` →
    ``(rotates (..., J−1, 3), scale (...), root (..., 3))``; ``root`` is the root joint's
    translate on the curve (Maya's rootOnCurve), in the start parent's space.

    ``inp``: the ikHandle's inputs; ``pim (..., 4, 4)``: inverse of the start joint's parent
    world matrix (the solve runs in that space).
    """
    from autorig.graph.nodes.ik import constant_rest, reference_pose, rotates_from_quats

    data = inp["inCurve"]
    if data is None:
        raise GraphError(f"{inp.node}.inCurve is not connected: ikSplineSolver needs a curve")
    if not isinstance(data, NurbsCurveData):
        raise GraphError(f"{inp.node}.inCurve expects a nurbsCurve, got {type(data).__name__}")
    local_curve = data.transformed(pim)
    model = _curve_model(local_curve)
    J = chain.count
    lengths = chain.lengths()
    stretch = _f(inp["stretch"])
    scale = np.ones(())
    if np.any(stretch != 0.0):
        arc = model.arc_length() if isinstance(model, PowerBasisCurve) else local_curve.arc_length
        rest = _f(inp["restArcLength"])
        rest = np.where(rest > _EPS, rest, np.sum(lengths, axis=-1))
        ratio = np.where(rest > _EPS, arc / np.where(rest > _EPS, rest, 1.0), 1.0)
        scale = 1.0 + stretch * (ratio - 1.0)
        lengths = lengths * scale[..., None]
    if isinstance(model, PowerBasisCurve) and model.frames and constant_rest(chain) \
            and all(np.ndim(inp[name]) <= 1 for name in ("offset", "roll", "twist")) and lengths.ndim <= 2:
        return _solve_framed(chain, inp, model, lengths, scale, pim)
    positions, _ = spline_joint_positions(local_curve, lengths, inp["offset"], model=model)   # (..., J, 3)
    bones = positions[..., 1:, :] - positions[..., :-1, :]                        # (..., J−1, 3)
    if np.any(lengths <= 0.0):                     # a zero-length bone has no direction (not rounding's)
        bones = np.where(lengths[..., None] > 0.0, bones, 0.0)
    ref_pos, ref_ori = reference_pose(chain)
    ref_bones = ref_pos[..., 1:, :] - ref_pos[..., :-1, :]
    lead = np.broadcast_shapes(bones.shape[:-2], ref_ori.shape[:-3])
    # parallel transport: carry the reference frames down the chain with least rotations
    # (in quaternions: one conversion to matrices at the end instead of one per joint)
    q_ref = quat_from_matrix(ref_ori)                                             # (..., J, 4)
    local_bones, has_axis = _bone_axes(ref_ori, ref_bones)
    frames, dirs = [], []
    prev = None
    for k in range(J - 1):
        d = normalize(bones[..., k, :])
        if prev is None:
            pre = np.broadcast_to(q_ref[..., 0, :], lead + (4,))
        else:
            pre = quat_multiply(prev, quat_multiply(quat_conjugate(q_ref[..., k - 1, :]), q_ref[..., k, :]))
        pre_d = quat_rotate(pre, local_bones[..., k, :])
        d = np.where(np.any(d != 0.0, axis=-1, keepdims=True), d, pre_d)   # zero: the transported axis
        # least rotation onto the bone (reversed bone: 180° about a perpendicular; no axis: none)
        o = quat_multiply(quat_between(pre_d, d), pre)
        frames.append(o)
        dirs.append(d)
        prev = o
    quats = np.stack(frames, axis=-2)                                             # (..., J−1, 4)
    dirs = np.stack(dirs, axis=-2)
    # normalized arc position of each joint: the chords equal the (uniformly scaled) rest
    # lengths, so the rest lengths give it (a constant, not a per-frame array)
    rest_len = chain.lengths()
    cum = np.concatenate([np.zeros(rest_len.shape[:-1] + (1,)), np.cumsum(rest_len, axis=-1)], axis=-1)
    total = cum[..., -1:]
    fraction = np.where(total > _EPS, cum / np.where(total > _EPS, total, 1.0),
                        np.linspace(0.0, 1.0, J))[..., :-1]                       # joints 0..J−2
    if bool(np.asarray(inp["dTwistControlEnable"]).reshape(-1)[0]):
        ori = _advanced_twist(inp, quat_to_matrix(quats), dirs, positions, fraction, pim, local_bones, has_axis)
        quats = quat_from_matrix(ori)
    roll = _f(inp["roll"])
    twist = _f(inp["twist"])
    if np.any(roll != 0.0) or np.any(twist != 0.0):
        # turning about the bone in world = turning about the bone's local axis on the right
        # (joints without a bone axis keep their rest orientations)
        angle = np.where(has_axis, roll[..., None] + twist[..., None] * fraction, 0.0)
        half = 0.5 * angle
        q_twist = np.concatenate([local_bones * np.sin(half)[..., None], np.cos(half)[..., None]], axis=-1)
        quats = quat_multiply(quats, q_twist)
    return rotates_from_quats(chain, quats), scale, positions[..., 0, :]


def _advanced_twist(inp, ori, dirs, positions, fraction, pim, local_bones, has_axis):
    """Re-aim each joint's ``dWorldUpAxis`` toward the (interpolated) world up (see module doc);
    ``local_bones``, ``has_axis``: :func:`_bone_axes` (joints without an axis keep ``ori``)."""
    wut = int(_scalar_enum(inp["dWorldUpType"]))
    if wut == 7:  # relative: the transported frames already are relative to the start
        return ori
    lin = _f(pim)[..., :3, :3]
    m0 = _f(inp["dWorldUpMatrix"])
    m1 = _f(inp["dWorldUpMatrixEnd"])
    v0 = _f(inp["dWorldUpVector"])
    v1 = _f(inp["dWorldUpVectorEnd"])
    joints = positions[..., :-1, :]                                               # (..., J−1, 3)
    pm_inv = _f(pim)

    def local_point(m):
        p = m[..., :3, 3]
        return transform_points(pm_inv, p)

    def local_dir(v):
        return transform_vectors(lin, v)

    start = end = None
    if wut == 0:
        start = local_dir(np.array([0.0, 1.0, 0.0]))[..., None, :]
    elif wut in (1, 2):
        start = local_point(m0)[..., None, :] - joints
        end = (local_point(m1)[..., None, :] - joints) if wut == 2 else None
    elif wut in (3, 4):
        start = local_dir(transform_vectors(orthonormalize(m0), v0))[..., None, :]
        end = local_dir(transform_vectors(orthonormalize(m1), v1))[..., None, :] if wut == 4 else None
    elif wut in (5, 6):
        start = local_dir(v0)[..., None, :]
        end = local_dir(v1)[..., None, :] if wut == 6 else None
    if end is None:  # one up for the whole chain: just its part ⟂ each bone
        up = normalize(start - dot(start, dirs)[..., None] * dirs)
    else:
        up = interpolate_up_by_angle(start, end, dirs, fraction)
    up_ok = np.any(up != 0.0, axis=-1, keepdims=True) & has_axis[..., None]
    all_ok = bool(np.all(up_ok))
    axis_index, sign = _UP_AXES[int(_scalar_enum(inp["dWorldUpAxis"]))]
    out = []
    J1 = ori.shape[-3]
    for k in range(J1):
        o = ori[..., k, :, :]
        # local frame of the joint: bone axis and the chosen up axis ⟂ it
        local_bone = local_bones[..., k, :]
        ax = np.zeros(3)
        ax[axis_index] = 1.0
        u_up = up[..., k, :]
        if sign == 0.0:  # closest: the sign that turns least from the transported frame
            cur = o[..., :, axis_index]
            sgn = np.where(dot(cur, u_up) < 0.0, -1.0, 1.0)[..., None]
        else:
            sgn = sign
        ax_local = ax * sgn
        ax_local = ax_local - dot(ax_local, local_bone)[..., None] * local_bone
        ax_ok = norm(ax_local)[..., None] > 1e-9      # else along the bone: the fallback, unsigned
        ax_local = np.where(ax_ok, normalize(ax_local), frame_from_axes(local_bone, np.zeros(3))[..., :, 1])
        d = dirs[..., k, :]
        world_frame = frame_from_axes(d, u_up)               # [d, up⟂, d × up⟂]
        local_frame = frame_from_axes(local_bone, ax_local)  # constant unless "closest"
        o_new = world_frame @ np.swapaxes(local_frame, -1, -2)
        out.append(o_new if all_ok else np.where(up_ok[..., k, :, None], o_new, o))
    return np.stack(out, axis=-3)
