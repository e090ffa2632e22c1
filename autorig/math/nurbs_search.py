"""Closest points on NURBS surfaces: the cell bounds and the general search (pure numpy).

The parameter domain of a surface splits into cells: each span cut into ``samples_per_span``
pieces along a curved direction, whole along a linear one. Each cell lies in the convex hull
of its Bézier control points (:func:`_bezier_rows`, :func:`_bezier_cell_rows`), which bounds the
distance from a query to any point of the cell. :class:`SurfaceSearch` is the search every
surface can take (rational, periodic, animated): Newton from a parameter grid, then restarts in
every cell whose bound comes nearer than the result. The faster paths for the shapes rigs use
(:mod:`autorig.math.nurbs_closest` for ribbons, :mod:`autorig.math.nurbs_closest_frames` for
animated ones, :mod:`autorig.math.nurbs_closest_patch` for bicubic patches) hand it the queries
they cannot settle. :func:`autorig.math.nurbs.closest_point_on_surface` chooses among them.

Conventions are :mod:`autorig.math.nurbs`'s (Maya-form knots, CVs ``(..., n_u, n_v, d)``).
"""

from __future__ import annotations

from functools import lru_cache
from math import comb

import numpy as np

from autorig.math.nurbs import (_EPS, _derivative_coeffs, _homogeneous, _Knots, _prepare, _sample_params, _span_of,
                                _span_polys, basis_functions, clamp_parameter, surface_derivatives, surface_point)


@lru_cache(maxsize=256)
def _bezier_rows(kn: _Knots, pieces: int) -> np.ndarray:
    """Linear map from all control points to the Bézier control points of every span cut
    into ``pieces`` equal cells: (S·pieces·(p+1), n_cv); row ``c·(p+1) + i`` gives Bézier
    point i of cell c (cells in parameter order).

    On a span the curve is Σ_k a_k t^k with a_k = Σ_j coeff[s, k, j] P_{first+j}; on the cell
    t = t0 + h·τ its power coefficients are a'_m = Σ_{k≥m} C(k,m) t0^(k−m) h^m a_k, and the
    Bernstein (Bézier) ones b_i = Σ_{m≤i} C(i,m)/C(p,m) a'_m. A cell lies in the convex hull
    of its Bézier points, which hugs the curve ever closer as cells shrink.
    """
    sp = _span_polys(kn)
    p = sp.degree
    to_bernstein = np.array([[comb(i, k) / comb(p, k) if k <= i else 0.0 for k in range(p + 1)]
                             for i in range(p + 1)])
    h = 1.0 / pieces
    rows = np.zeros((len(sp.inv_h), pieces, p + 1, kn.n_cv))
    for c in range(pieces):
        t0 = c * h
        shift = np.array([[comb(k, m) * t0 ** (k - m) * h ** m if k >= m else 0.0 for k in range(p + 1)]
                          for m in range(p + 1)])
        for s in range(len(sp.inv_h)):
            rows[s, c, :, sp.first[s]:sp.first[s] + p + 1] = to_bernstein @ shift @ sp.coeff[s]
    return rows.reshape(-1, kn.n_cv)


@lru_cache(maxsize=256)
def _bezier_cell_rows(ku: _Knots, pieces_u: int, kv: _Knots, pieces_v: int) -> np.ndarray:
    """Linear map from a surface's control points (flattened ``cv[u][v]``) to the Bézier
    control points of each of its cells: (C·Q, n_u·n_v) with C cells (u-major) of
    Q = (p_u+1)(p_v+1) points each (the tensor product of :func:`_bezier_rows`)."""
    ru, rv = _bezier_rows(ku, pieces_u), _bezier_rows(kv, pieces_v)
    pu, pv = ku.degree + 1, kv.degree + 1
    cu, cv = ru.shape[0] // pu, rv.shape[0] // pv
    m = np.einsum("ai,bj->abij", ru, rv).reshape(cu, pu, cv, pv, ku.n_cv * kv.n_cv)
    return np.ascontiguousarray(np.transpose(m, (0, 2, 1, 3, 4))).reshape(cu * cv * pu * pv, -1)


@lru_cache(maxsize=16)
def _bernstein_to_power(p: int) -> np.ndarray:
    """(p+1, p+1) M with B_i^p(t) = Σ_k M[k, i] t^k: M[k, i] = C(p, i) C(p − i, k − i) (−1)^(k−i)."""
    return np.array([[comb(p, i) * comb(p - i, k - i) * (-1.0) ** (k - i) if k >= i else 0.0
                      for i in range(p + 1)] for k in range(p + 1)])


@lru_cache(maxsize=64)
def _elevation(p: int, q: int) -> np.ndarray:
    """(q+1, p+1) degree elevation of Bernstein coefficients from degree p to q ≥ p:
    e_i = Σ_j C(p, j) C(q − p, i − j) / C(q, i) · c_j (the same polynomial)."""
    return np.array([[comb(p, j) * comb(q - p, i - j) / comb(q, i) if 0 <= i - j <= q - p else 0.0
                      for j in range(p + 1)] for i in range(q + 1)])


@lru_cache(maxsize=64)
def _bezier_pieces(p: int, split: int) -> np.ndarray:
    """(split, p+1, p+1) T with T[k] @ B the Bézier points of piece k (t in [k/split,
    (k+1)/split]) of the degree-p Bézier curve with points B: point i of the piece on [a, b]
    is the blossom f(a^(p−i), b^i), de Casteljau's steps at a (p − i times), then at b."""
    out = np.empty((split, p + 1, p + 1))
    for k in range(split):
        a, b = k / split, (k + 1) / split
        for i in range(p + 1):
            pts = np.eye(p + 1)
            for t in [a] * (p - i) + [b] * i:
                pts = (1.0 - t) * pts[:-1] + t * pts[1:]
            out[k, i] = pts[0]
    return out


def _cell_pieces(degree: int, samples_per_span: int) -> int:
    """Cells per span for the closest-point bounds: a linear span is flat along itself."""
    return 1 if degree == 1 else max(1, int(samples_per_span))


def on_surface_tolerance2(cvs) -> float:
    """Squared distance below which a closest point is its query up to roundoff, for a surface
    with control points ``cvs`` (..., d) (all frames of an animated one): (1e-11 · max|cv|)².

    A result that near its query (a rider on the surface) is the global minimum as it stands:
    the closest-point searches take no further step and no bound for it. 1e-11 of the
    coordinate scale is far above the roundoff of evaluating a point (~1e-16 of it) and far
    below any distance that matters. Zero for a surface whose CVs are all zero (then only exact
    hits count; thresholds are compared with <=). max and −min instead of |cv|: no temporary
    the size of an animated surface's CVs."""
    cvs = np.asarray(cvs)
    return (1e-11 * max(float(cvs.max(initial=0.0)), -float(cvs.min(initial=0.0)))) ** 2


#: The rounds of Newton's line search (see :meth:`SurfaceSearch.newton`), made once: (Newton
#: candidate or descent (K,) bool, step factors (K,)) — the full step, the expansions of a
#: crawling row, half the step, then the mixed round and the short descent steps.
_LINE_SEARCH = ((np.ones(1, dtype=bool), np.ones(1)), (np.ones(2, dtype=bool), np.array([2.0, 4.0])),
                (np.ones(1, dtype=bool), np.array([0.5])),
                (np.arange(10) < 5, 2.0 ** np.r_[-2:-7:-1, 2:-3:-1]),
                (np.zeros(20, dtype=bool), 2.0 ** np.arange(-3, -23, -1)))


class SurfaceSearch:
    """Closest-point search state of one batch of queries against one surface.

    Rows are flattened queries (N); a constant surface has ``cv`` (n_u, n_v, d), an
    animated one (N, n_u, n_v, d). The parameter domain splits into cells (each span cut
    into ``samples_per_span`` pieces along a curved direction, whole along a linear one);
    each cell lies in the convex hull of its Bézier control points, so ``lower_bounds``
    gives, per query and cell, a distance no point of the cell beats, and
    :meth:`doubtful_cells` decides which cells may still hold a closer point than a result.
    A constant polynomial open surface is also evaluated from its cells' power-basis
    polynomials (:meth:`evaluate`), which is cheaper than the B-spline basis; any polynomial
    surface with rows last (:meth:`_contract`). A result within roundoff of its query (see
    ``on_surface2``) is the global minimum as it stands: it takes no step and no bound.
    """

    def __init__(self, cv, w, q, knots_u, knots_v, degree_u, degree_v, periodic_u, periodic_v,
                 samples_per_span, iterations):
        self.cv, self.w, self.q = cv, w, q
        self.knots_u, self.knots_v, self.degree_u, self.degree_v = knots_u, knots_v, degree_u, degree_v
        self.periodic_u, self.periodic_v = periodic_u, periodic_v
        self.samples_per_span, self.iterations = samples_per_span, iterations
        self.ku, self.kv = _prepare(knots_u, degree_u), _prepare(knots_v, degree_v)
        self.pieces_u = _cell_pieces(self.degree_u, samples_per_span)
        self.pieces_v = _cell_pieces(self.degree_v, samples_per_span)
        # Cell breaks (span breaks cut into equal pieces): the patches of the bounds.
        self.bu = _sample_params(knots_u, degree_u, self.pieces_u)
        self.bv = _sample_params(knots_v, degree_v, self.pieces_v)
        (self.ulo, self.uhi), (self.vlo, self.vhi) = (self.ku.lo, self.ku.hi), (self.kv.lo, self.kv.hi)
        self._boxes = None
        self._piece_nets = None         # Bézier nets of the cells' pieces, made per cell (see _doubtful_pieces)
        self.grid_partials = None       # a constant polynomial surface's sample partials (see grid)
        self._columns = self._poly_columns = None    # gather layouts, made on first use
        # Squared distance below which a result is the query itself up to roundoff: the
        # global minimum, with no bound to check.
        self.on_surface2 = on_surface_tolerance2(cv)

    # ---- evaluation
    def _cell_polynomials(self):
        """Power-basis coefficients of every cell, (C, p_u+1, p_v+1, d): S = Σ a_kl τ_u^k τ_v^l
        on the cell with local parameters τ ∈ [0, 1]² (from the Bézier nets, once). Only for
        a constant, polynomial, open surface (see :meth:`evaluate`); None otherwise."""
        if getattr(self, "_polys", False) is False:
            self._polys = None
            if self.cv.ndim == 3 and self.w is None and not (self.periodic_u or self.periodic_v):
                m = _bezier_cell_rows(self.ku, self.pieces_u, self.kv, self.pieces_v)
                pu, pv, d = self.degree_u, self.degree_v, self.cv.shape[-1]
                nets = (m @ self.cv.reshape(-1, d)).reshape(-1, pu + 1, pv + 1, d)
                self._polys = np.einsum("ki,lj,cijd->ckld", _bernstein_to_power(pu), _bernstein_to_power(pv), nets)
        return self._polys

    # The partials a Newton step needs, (k, l) = ∂^(k+l)S/∂u^k∂v^l with k + l <= 2.
    _ORDERS = ((0, 0), (1, 0), (0, 1), (2, 0), (1, 1), (0, 2))

    @staticmethod
    def _contract(wu, wv, values, degree_u, degree_v):
        """Σ_ij wu[k, i] wv[l, j] values[ij] for every (k, l) of ``_ORDERS``: (3, 3, n, d) like
        ``surface_derivatives`` (the orders above 2 in total, and above a degree, are zero).

        ``wu`` (3, p_u+1, n), ``wv`` (3, p_v+1, n) per-row weights (basis functions or powers
        and their derivatives), ``values`` (d, (p_u+1)(p_v+1), n): rows last, so each step is
        one contiguous elementwise product (no batch of tiny matrix products)."""
        d, q, n = values.shape
        orders = [(k, l_) for k, l_ in SurfaceSearch._ORDERS if k <= degree_u and l_ <= degree_v]
        weights = np.empty((len(orders), degree_u + 1, degree_v + 1, n))
        for m, (k, l_) in enumerate(orders):
            np.multiply(wu[k, :, None], wv[l_, None, :], out=weights[m])
        weights = weights.reshape(len(orders), q, n)
        sd = np.zeros((3, 3, n, d))
        ks, ls = np.array(orders).T
        for c in range(d):
            sd[ks, ls, :, c] = np.einsum("kqn,qn->kn", weights, values[c])
        return sd

    def _evaluate_cells(self, polys, uu, vv):
        """S and its partials up to order 2 from the cells' power-basis polynomials (constant
        surfaces): each row's cell coefficients against the powers of its local parameters."""
        pu, pv = polys.shape[1] - 1, polys.shape[2] - 1
        nv = len(self.bv) - 1

        def locate(x, breaks, degree):
            cell = _span_of(x, breaks)
            inv_h = 1.0 / (breaks[cell + 1] - breaks[cell])
            t = (x - breaks[cell]) * inv_h
            powers = np.zeros((3, degree + 1, len(x)))           # d^k/dx^k of (1, t, t², …)
            powers[0, 0] = 1.0
            for k in range(1, degree + 1):
                powers[0, k] = powers[0, k - 1] * t
                powers[1, k] = k * powers[0, k - 1] * inv_h
                if k > 1:
                    powers[2, k] = k * (k - 1) * powers[0, k - 2] * inv_h * inv_h
            return cell, powers

        cu, pw_u = locate(uu, self.bu, pu)
        cv, pw_v = locate(vv, self.bv, pv)
        if self._poly_columns is None:                                          # (d, Q, C), once
            self._poly_columns = np.ascontiguousarray(polys.reshape(len(polys), -1, polys.shape[-1]).T)
        values = np.take(self._poly_columns, cu * nv + cv, axis=2)               # (d, Q, n)
        return self._contract(pw_u, pw_v, values, pu, pv)

    @staticmethod
    def _basis_rows_last(x, kn: _Knots):
        """The p+1 non-zero basis functions at clamped ``x`` (n,) and their first two
        derivatives, rows last: (first CV (n,), N (3, p+1, n)). Every span's polynomials in one
        (S·3·(p+1), p+1) @ (p+1, n) product, then each row's span picked."""
        sp = _span_polys(kn)
        p, n_span, n = kn.degree, len(sp.inv_h), len(x)
        s = _span_of(x, sp.breaks)
        inv_h = sp.inv_h[s]
        t = (x - sp.breaks[s]) * inv_h
        powers = np.empty((p + 1, n))
        powers[0] = 1.0
        for k in range(1, p + 1):
            powers[k] = powers[k - 1] * t
        table = np.moveaxis(_derivative_coeffs(sp, 2), 2, -1).reshape(n_span, 3 * (p + 1), p + 1)
        every = table.reshape(-1, p + 1) @ powers                                # (S·3·(p+1), n)
        flat = np.swapaxes(every.reshape(n_span, 3 * (p + 1), n), 0, 1).reshape(3 * (p + 1), n_span * n)
        basis = np.take(flat, s * n + np.arange(n), axis=1).reshape(3, p + 1, n)
        basis[1] *= inv_h
        basis[2] *= inv_h * inv_h
        return sp.first[s], basis

    def _evaluate_local(self, idx, uu, vv):
        """S and its partials up to order 2 of a polynomial surface from the B-spline basis:
        the (p_u+1)(p_v+1) CVs of each row's span (an animated surface's own frame)."""
        ku, kv = self.ku, self.kv
        fu, nu_ = self._basis_rows_last(uu, ku)                                # (n,), (3, p_u+1, n)
        fv, nv_ = self._basis_rows_last(vv, kv)
        pu, pv = ku.degree, kv.degree
        flat = ((fu[:, None, None] + np.arange(pu + 1)[:, None]) * kv.n_cv
                + (fv[:, None, None] + np.arange(pv + 1))).reshape(len(uu), -1)  # (n, Q) CV index
        if self.cv.ndim == 4:                                                   # this row's frame
            flat += (idx * (ku.n_cv * kv.n_cv))[:, None]
        values = np.take(self._cv_columns(), flat.T, axis=1)                    # (d, Q, n)
        return self._contract(nu_, nv_, values, pu, pv)

    def _cv_columns(self):
        """The CVs as (d, rows·n_u·n_v), coordinates first (for gathers with rows last)."""
        if self._columns is None:
            d = self.cv.shape[-1]
            self._columns = np.ascontiguousarray(self.cv.reshape(-1, d).T)
        return self._columns

    def evaluate(self, idx, uu, vv):
        """(sd (3, 3, n, d) partials up to order 2, r = S − q (n, d), |r|² (n,)) at (uu, vv) for rows ``idx``."""
        uu, vv = np.asarray(uu, dtype=np.float64), np.asarray(vv, dtype=np.float64)
        polys = self._cell_polynomials()
        if polys is not None:
            sd = self._evaluate_cells(polys, uu, vv)
        elif self.w is None:
            sd = self._evaluate_local(idx, uu, vv)
        else:
            c = self.cv if self.cv.ndim == 3 else self.cv[idx]
            ww = self.w if self.w.ndim == 2 else self.w[idx]
            sd = surface_derivatives(c, self.knots_u, self.knots_v, self.degree_u, self.degree_v, uu, vv, 2, ww,
                                     self.periodic_u, self.periodic_v)
        r = sd[0, 0] - self.q[idx]
        return sd, r, np.einsum("...i,...i->...", r, r)

    # ---- the sample grid
    def grid(self, idx):
        """Sample parameters (K,) and the squared distance of queries ``idx`` to every sample (n, K)."""
        us = _sample_params(self.knots_u, self.degree_u, self.samples_per_span)
        vs = _sample_params(self.knots_v, self.degree_v, self.samples_per_span)
        gu, gv = (x.ravel() for x in np.meshgrid(us, vs, indexing="ij"))
        q = self.q[idx]
        if self.cv.ndim == 3:
            if self.w is None:   # the samples' partials too (once): the first Newton step starts from them
                if self.grid_partials is None:
                    self.grid_partials = self.evaluate(np.zeros(len(gu), dtype=np.intp), gu, gv)[0]
                samples = self.grid_partials[0, 0]
            else:
                samples = surface_point(self.cv, self.knots_u, self.knots_v, self.degree_u, self.degree_v, gu, gv,
                                        self.w)
            return gu, gv, (np.einsum("kd,kd->k", samples, samples) - 2.0 * (q @ samples.T)
                            + np.einsum("nd,nd->n", q, q)[:, None])
        if self.w is not None:
            w = self.w if self.w.ndim == 2 else self.w[idx]
            samples = surface_point(self.cv[idx][:, None], self.knots_u, self.knots_v, self.degree_u, self.degree_v,
                                    gu, gv, w[:, None])
            diff = samples - q[:, None, :]
            return gu, gv, np.einsum("nkd,nkd->nk", diff, diff)
        # An animated polynomial surface: every row's samples from its own frame's CVs, one
        # (n, n_cv) @ (n_cv, K) product per coordinate, rows first (no per-row gather).
        tensor = (basis_functions(gu, self.knots_u, self.degree_u)[:, :, None]
                  * basis_functions(gv, self.knots_v, self.degree_v)[:, None, :]).reshape(len(gu), -1)
        columns = self._cv_columns().reshape(q.shape[-1], len(self.cv), -1)            # (d, N, n_cv)
        everyone = len(idx) == len(self.cv) and bool(np.all(idx == np.arange(len(idx))))
        d2 = np.zeros((len(idx), len(gu)))
        for c in range(q.shape[-1]):
            diff = (columns[c] if everyone else columns[c][idx]) @ tensor.T                 # (n, K)
            diff -= q[:, c:c + 1]
            d2 += diff * diff
        return gu, gv, d2

    # ---- patch bounds
    def boxes(self, idx):
        """Bézier-cell bounding boxes: (lo, hi) each (d, C) for a constant surface, else
        (d, n, C) for rows ``idx`` (C = cells_u·cells_v). Cached for the last ``idx``."""
        if self._boxes is None or (self.cv.ndim == 4 and self._boxes[0] is not idx):
            m = _bezier_cell_rows(self.ku, self.pieces_u, self.kv, self.pieces_v)    # (C·Q, n_u·n_v)
            cv = self.cv if self.cv.ndim == 3 else self.cv[idx]
            w = self.w if (self.w is None or self.w.ndim == 2) else self.w[idx]
            pts = cv if w is None else _homogeneous(cv, w)
            q = (self.degree_u + 1) * (self.degree_v + 1)
            d = pts.shape[-1]
            if pts.ndim == 3:
                nets = (m @ pts.reshape(-1, d)).reshape(-1, q, d)                     # (C, Q, d)
            else:   # one (C·Q, n) @ (n, N·d) product for every row, not N small ones
                n_rows = len(pts)
                flat = np.moveaxis(pts.reshape(n_rows, -1, d), 0, 1).reshape(m.shape[1], -1)
                nets = (m @ flat).reshape(-1, q, n_rows, d)                           # (C, Q, N, d)
            if self.w is not None:
                nets = nets[..., :-1] / nets[..., -1:]
            lo, hi = nets.min(axis=1), nets.max(axis=1)                             # (C, [N,] d)
            # coordinate planes first, (d, C) or (d, N, C): the bounds run per coordinate
            self._boxes = (idx, np.ascontiguousarray(lo.T), np.ascontiguousarray(hi.T),   # .T: (C,[n,]d) → (d,[n,]C)
                           nets)
        return self._boxes[1:3]

    def _axis_bounds(self, idx, axis) -> np.ndarray:
        """(n, C) lower bound on each cell's distance along unit ``axis`` (n, d) from the query:
        ``axis·q − max_i axis·B_i`` over the cell's Bézier points B_i (the cell lies in the
        half-space axis·x ≤ max_i axis·B_i). With the axis along the residual of a found
        point this is tight where boxes are not: cells below the tangent plane of a point
        under the query."""
        nets = self._boxes[3]
        if nets.ndim == 3:                                                       # (C, Q, d)
            c, qn, d = nets.shape
            reach = (axis @ nets.reshape(-1, d).T).reshape(len(idx), c, qn).max(axis=-1)
        else:                                                                    # (C, Q, n, d)
            reach = np.einsum("cqnd,nd->ncq", nets, axis).max(axis=-1)
        return np.einsum("nd,nd->n", axis, self.q[idx])[:, None] - reach

    def lower_bounds(self, idx, pos=None) -> np.ndarray:
        """(n, C) lower bounds on the distance from each query to each cell: the distance to
        the cell's box (0 inside it) and, given a surface point ``pos`` (n, d) per query, the
        half-space bound along the direction from it to the query; the larger of the two."""
        lo, hi = self.boxes(idx)
        q = self.q[idx]
        out = np.zeros((len(idx), lo.shape[-1]))
        for k in range(q.shape[-1]):          # per coordinate: (n, C) planes, no (n, C, d) temporaries
            lk, hk = lo[k], hi[k]
            qk = q[:, k:k + 1]
            gap = np.maximum(lk - qk, 0.0)
            gap += np.maximum(qk - hk, 0.0)
            out += gap * gap
        out = np.sqrt(out, out=out)
        if pos is not None:
            r = self.q[idx] - pos
            length = np.sqrt(np.einsum("nd,nd->n", r, r))
            off = length > 1e-300
            if np.any(off):
                axis = np.where(off[:, None], r / np.where(off, length, 1.0)[:, None], 0.0)
                out = np.maximum(out, np.where(off[:, None], self._axis_bounds(idx, axis), 0.0))
        return out

    def own_patches(self, u, v) -> np.ndarray:
        """(n, P) bool: the patches whose closed parameter rectangle holds (u, v)."""
        in_u = (u[:, None] >= self.bu[None, :-1]) & (u[:, None] <= self.bu[None, 1:])
        in_v = (v[:, None] >= self.bv[None, :-1]) & (v[:, None] <= self.bv[None, 1:])
        return (in_u[:, :, None] & in_v[:, None, :]).reshape(len(u), -1)

    def could_be_closer(self, idx, u, v, pos, dist, converged=None) -> np.ndarray:
        """(n, P) bool: patches that may hold a point closer than a result from any start (a
        guess's; see :meth:`doubtful_cells` with ``own_cells``; ``converged`` (n,) marks
        results Newton converged to)."""
        return self.doubtful_cells(idx, u, v, pos, dist, converged, own_cells=True)[1]

    def _creases(self):
        """(crease_u (cells_u + 1,), crease_v (cells_v + 1,)) bool over the cell boundaries of
        each direction: where a minimum of f can sit with a non-zero gradient. The domain's ends
        (an open direction's; a periodic one has none) and the span breaks where the surface is
        only C0 (knot multiplicity >= degree: every break of a linear direction): its first
        derivatives jump there, so f can have a kink minimum on the break, and being convex on
        the cells either side does not make it convex across."""
        out = []
        for breaks, kn, periodic in ((self.bu, self.ku, self.periodic_u), (self.bv, self.kv, self.periodic_v)):
            crease = np.count_nonzero(breaks[:, None] == kn.full[None, :], axis=1) >= kn.degree
            crease[0] = crease[-1] = not periodic
            out.append(crease)
        return out

    def _cell_edges(self):
        """(C,) bools per cell: whether its u-low, u-high, v-low, v-high side lies on a crease
        (:meth:`_creases`: a domain edge or a C0 span break)."""
        nv = len(self.bv) - 1
        iu, iv = np.divmod(np.arange((len(self.bu) - 1) * nv), nv)
        crease_u, crease_v = self._creases()
        return crease_u[iu], crease_u[iu + 1], crease_v[iv], crease_v[iv + 1]

    def _pair_nets(self, rows, cells):
        """Bézier nets for (query row, cell) pairs: (nets (m, Q, d), at (P,)) with pair k's
        net ``nets[at[k]]``: the C cells' nets of a constant surface (computed once), or one
        gathered net per pair of an animated one."""
        nets = self._boxes[3]
        if nets.ndim == 3:
            return nets, cells
        return nets[cells, :, rows], np.arange(len(rows))

    def _field_forms(self, nets, names):
        """Centred forms of the fields ``names`` among S_u, S_v, S_uu, S_uv, S_vv ("u", "v",
        "uu", "uv", "vv"; "metric" for bounds on S_u·S_u, S_v·S_v, S_u·S_v) over cells with
        Bézier nets ``nets`` (m, Q, d), in each cell's own parameters (τ ∈ [0, 1]²; a positive
        rescaling of u or v changes no sign and no definiteness). Computed once per field.

        A form of field V is (k (m, Q), e (m, Q, d), a (m, d), rad (m,)): with a = the mean
        of V's Bézier net D_i (raised to the degree of S, so both share the Bernstein basis)
        and s0 = the mean of the net B_i, V·(S − q) = a·(S − q) + (V − a)·(s0 − q)
        + (V − a)·(S − s0); the first two terms are one Bernstein polynomial with coefficients
        k_i − e_i·q − a·q (k_i = a·B_i + e_i·s0, e_i = D_i − a), the last is at most
        rad = max|e_i|·max|B_i − s0| in size (second order in the cell size)."""
        cache = getattr(self, "_forms", None)
        if cache is None or cache[0] is not nets:
            cache = self._forms = (nets, {})
        forms = cache[1]
        pu, pv = self.degree_u, self.degree_v
        m, qn, d = nets.shape
        g = nets.reshape(m, pu + 1, pv + 1, d)
        def raise_first(x, p):      # degree elevation along axis 1 of (m, i, j, d) to degree p
            return (_elevation(x.shape[1] - 1, p) @ x.reshape(m, x.shape[1], -1)).reshape(m, p + 1, *x.shape[2:])

        raise_u = lambda x: raise_first(x, pu)  # noqa: E731
        raise_v = lambda x: np.swapaxes(raise_first(np.swapaxes(x, 1, 2), pv), 1, 2)  # noqa: E731
        du = lambda: pu * (g[:, 1:] - g[:, :-1])  # noqa: E731
        dv = lambda: pv * (g[:, :, 1:] - g[:, :, :-1])  # noqa: E731
        field_of = {
            "u": lambda: raise_u(du()),
            "v": lambda: raise_v(dv()),
            "uv": lambda: raise_u(raise_v(pv * np.diff(du(), axis=2))),
            "uu": lambda: raise_u((pu - 1) * np.diff(du(), axis=1)) if pu > 1 else np.zeros_like(g),
            "vv": lambda: raise_v((pv - 1) * np.diff(dv(), axis=2)) if pv > 1 else np.zeros_like(g),
        }
        for name in names:
            if name in forms:
                continue
            if name == "metric":
                # |S_u|, |S_v| from below (hull along the mean direction), S_u·S_v (centred form)
                fu, fv = self._field_forms(nets, ("u", "v"))["u"], forms["v"]
                (eu, au), (ev, av) = (fu[1], fu[2]), (fv[1], fv[2])

                def floor(e, a):
                    unit = a / np.maximum(np.sqrt(np.einsum("md,md->m", a, a)), 1e-300)[:, None]
                    return np.maximum(np.einsum("mqd,md->mq", e + a[:, None], unit).min(axis=1), 0.0)

                ra, rb = (np.sqrt(np.einsum("mqd,mqd->mq", x, x).max(axis=1)) for x in (eu, ev))
                ab = np.einsum("md,md->m", au, av)
                ca, cb = np.einsum("mqd,md->mq", ev, au), np.einsum("mqd,md->mq", eu, av)
                forms[name] = (floor(eu, au) ** 2, floor(ev, av) ** 2,
                               ab + ca.min(axis=1) + cb.min(axis=1) - ra * rb,
                               ab + ca.max(axis=1) + cb.max(axis=1) + ra * rb)
                continue
            if "s0" not in forms:
                s0 = np.einsum("mqd->md", nets) / qn        # the mean (einsum: a faster sum here)
                spread = nets - s0[:, None]
                forms["s0"] = (s0, np.sqrt(np.einsum("mqd,mqd->mq", spread, spread).max(axis=1)))
            s0, rad_s = forms["s0"]
            field = field_of[name]().reshape(m, qn, d)
            mean = np.einsum("mqd->md", field) / qn
            e = field - mean[:, None]
            k = np.einsum("md,mqd->mq", mean, nets) + np.einsum("mqd,md->mq", e, s0)
            forms[name] = (k, e, mean, np.sqrt(np.einsum("mqd,mqd->mq", e, e).max(axis=1)) * rad_s)
        return forms

    @staticmethod
    def _extrema(k, e, at, x):
        """min_i, max_i and max_i |·| of c_i = k[a, i] − e[a, i]·x for pairs (a = at (P,), x (P, d)),
        k (m, Q), e (m, Q, d). With few distinct a (a constant surface's cells) the pairs go
        cell by cell through one small matrix product each, not through a (P, Q, d) gather."""
        n = len(at)
        if len(k) >= n:                                                          # one net per pair
            c = k[at] - np.einsum("pqd,pd->pq", e[at], x)
            return c.min(axis=1), c.max(axis=1), np.abs(c).max(axis=1)
        lo, hi = np.empty(n), np.empty(n)
        in_order = n < 2 or bool(np.all(at[1:] >= at[:-1]))                    # pairs come cell by cell
        order = None if in_order else np.argsort(at, kind="stable")
        sorted_at = at if in_order else at[order]
        starts = np.flatnonzero(np.r_[True, sorted_at[1:] != sorted_at[:-1]])
        xt = np.ascontiguousarray((x if in_order else x[order]).T)               # (d, P) in cell order
        for a, b in zip(starts, np.r_[starts[1:], n]):
            cell = sorted_at[a]
            c = k[cell][:, None] - e[cell] @ xt[:, a:b]                          # (Q, n_c): reduce over rows
            lo[a:b], hi[a:b] = c.min(axis=0), c.max(axis=0)
        if not in_order:
            out_lo, out_hi = np.empty(n), np.empty(n)
            out_lo[order], out_hi[order] = lo, hi
            lo, hi = out_lo, out_hi
        return lo, hi, np.maximum(hi, -lo)

    @classmethod
    def _form_range(cls, form, at, q):
        """(lo, hi, margin) (P,) bounds of V·(S − q) over the cells ``at`` of a centred form,
        for queries q (P, d); ``margin`` is a roundoff allowance."""
        k, e, a, rad = form
        c_lo, c_hi, c_big = cls._extrema(k, e, at, q)
        aq = np.einsum("pd,pd->p", a[at], q)
        return c_lo - aq - rad[at], c_hi - aq + rad[at], 1e-12 * (c_big + np.abs(aq) + rad[at])

    def _no_minimum_in_cell(self, rows, cells, q) -> np.ndarray:
        """(P,) bool for (query row, cell) pairs: the cell holds no point where ½|S − q|² can be
        minimal over the domain. There the gradient (S_u·(S − q), S_v·(S − q)) vanishes or
        points out of a domain edge; a gradient component whose sign holds over the whole cell
        (:meth:`_form_range`), on a side without a domain edge, rules the cell out.
        Polynomial surfaces only (the caller skips rational ones)."""
        nets, at = self._pair_nets(rows, cells)
        forms = self._field_forms(nets, ("u", "v"))
        lo_u, hi_u, lo_v, hi_v = (e[cells] for e in self._cell_edges())
        out = np.zeros(len(rows), dtype=bool)
        for name, low_edge, high_edge in (("u", lo_u, hi_u), ("v", lo_v, hi_v)):
            lo, hi, margin = self._form_range(forms[name], at, q)
            # g > 0 throughout: f falls toward lower u, which no point of the cell resists
            # unless the cell lies on the domain's low-u edge (and likewise g < 0).
            out |= ((lo > margin) & ~low_edge) | ((hi < -margin) & ~high_edge)
        return out

    def _hessian_positive(self, rows, cells, q) -> np.ndarray:
        """(P,) bool for (query row, cell) pairs: the Hessian of f = ½|S − q|²,
        [[S_u·S_u + S_uu·r, S_u·S_v + S_uv·r], [·, S_v·S_v + S_vv·r]] with r = S − q, is
        positive definite at every point of the cell: both diagonal lower bounds positive and
        their product above the largest |H_uv|² (bounds from :meth:`_field_forms`)."""
        nets, at = self._pair_nets(rows, cells)
        forms = self._field_forms(nets, ("metric", "uu", "vv", "uv"))
        floor_u, floor_v, uv_lo, uv_hi = forms["metric"]
        luu, _, mu = self._form_range(forms["uu"], at, q)
        lvv, _, mv = self._form_range(forms["vv"], at, q)
        luv, huv, _ = self._form_range(forms["uv"], at, q)
        h_uu = floor_u[at] + luu - mu
        h_vv = floor_v[at] + lvv - mv
        h_uv = np.maximum(np.abs(uv_lo[at] + luv), np.abs(uv_hi[at] + huv))
        return (h_uu > 0) & (h_vv > 0) & (h_uu * h_vv > h_uv * h_uv * (1.0 + 1e-9))

    def _convex_around_result(self, idx, u, v, rows, cells) -> np.ndarray:
        """(P,) bool for (query row, cell) pairs: the cell touches the result's cell (the cell
        holding (u, v)) and f = ½|S − q|² is strictly convex on the parameter rectangle
        spanned by both (its Hessian positive definite on each of its cells: 2, or 4 for a
        diagonal neighbour). A converged result is then the only minimum there, so the cell
        holds no closer point."""
        nv = len(self.bv) - 1
        ou, ov = _span_of(u[rows], self.bu), _span_of(v[rows], self.bv)
        cu, cv_ = np.divmod(cells, nv)
        crease_u, crease_v = self._creases()          # (f is convex across no crease)
        near = ((np.abs(cu - ou) <= 1) & (np.abs(cv_ - ov) <= 1) & ~((cu != ou) & crease_u[np.maximum(cu, ou)])
                & ~((cv_ != ov) & crease_v[np.maximum(cv_, ov)]))
        out = np.zeros(len(rows), dtype=bool)
        if not np.any(near):
            return out
        rows, ou, ov, cu, cv_ = rows[near], ou[near], ov[near], cu[near], cv_[near]
        block = [(ou, ov), (cu, cv_), (ou, cv_), (cu, ov)]                       # the rectangle's cells
        n = len(idx)
        key = np.unique(np.concatenate([(a * nv + b) * n + rows for a, b in block]))   # cell-major
        kc, kr = np.divmod(key, n)
        positive = self._hessian_positive(kr, kc, self.q[idx[kr]])
        ok = np.ones(len(rows), dtype=bool)
        for a, b in block:
            ok &= positive[np.searchsorted(key, (a * nv + b) * n + rows)]
        out[near] = ok
        return out

    def _box_bounds(self, idx, limit) -> np.ndarray:
        """(n, C) box lower bounds (:meth:`lower_bounds` without ``pos``) where they can come
        below ``limit`` (n,), +inf elsewhere. A constant surface's cells are first screened by
        the sphere around each box (|q − centre| − half-diagonal: one matrix product for all
        pairs) and only the pairs it leaves get the box distance."""
        lo, hi = self.boxes(idx)
        if lo.ndim != 2:
            return self.lower_bounds(idx)
        centre = 0.5 * (lo + hi)                                                 # (d, C)
        radius = 0.5 * np.sqrt(np.einsum("dc,dc->c", hi - lo, hi - lo))
        q = self.q[idx]
        qq, cc = np.einsum("nd,nd->n", q, q)[:, None], np.einsum("dc,dc->c", centre, centre)
        d2 = (qq - 2.0 * (q @ centre)) + cc
        reach = np.maximum(limit[:, None] + radius, 0.0)
        # |q|² − 2q·c + |c|² cancels far from the origin: allow for its roundoff
        rows, cells = np.nonzero(d2 < reach * reach + 1e-12 * (qq + cc))
        gap2 = np.zeros(len(rows))
        for k in range(q.shape[-1]):
            qk = q[rows, k]
            gap = np.maximum(np.maximum(lo[k, cells] - qk, qk - hi[k, cells]), 0.0)
            gap2 += gap * gap
        lb = np.full((len(idx), lo.shape[-1]), np.inf)
        lb[rows, cells] = np.sqrt(gap2)
        return lb

    def doubtful_cells(self, idx, u, v, pos, dist, converged=None, own_cells=False):
        """Cells that may hold a point closer than ``dist`` (n,) to queries ``idx``, given the
        result (u, v, pos) so far: (lb (n, C) lower bounds, doubt (n, C) bool).

        A cascade, cheapest first, each test on the pairs the previous ones left: the cell's
        box must come nearer than ``dist``; so must the half-space bound along the residual;
        and (polynomial surfaces) the cell must be able to hold a minimum at all
        (:meth:`_no_minimum_in_cell`) and, for a result Newton converged to (``converged``
        (n,) bool), must not lie where f is provably convex around it
        (:meth:`_convex_around_result`). The result's own cells are in doubt where f is not
        provably convex on them (another minimum could hide there); on rational surfaces (no
        minimum tests) never, and on animated ones (per-pair forms) only with ``own_cells``:
        a guess's result may be any local minimum of its cell, the full search's comes from
        the nearest sample and restarts in every other doubtful cell."""
        slack = 1e-10 * (1.0 + dist)
        limit = dist - slack
        own = self.own_patches(u, v)
        lb = self._box_bounds(idx, limit)
        doubt = (lb < limit[:, None]) & ~own
        lb[own & np.isinf(lb)] = 0.0
        # The minimum tests use cell forms computed once for a constant polynomial surface;
        # per pair for an animated one they would cost more than the Newton restarts they save.
        minimum_tests = self.w is None and self._boxes[3].ndim == 3
        if minimum_tests or (own_cells and self.w is None):
            # The result's own cells may hide another, closer minimum too, unless f is
            # strictly convex there (then a converged result is the only minimum in them).
            cells, rows = np.nonzero((own & (dist > slack)[:, None]).T)
            if converged is not None:
                sure = converged[rows]
                sure[sure] = self._hessian_positive(rows[sure], cells[sure], self.q[idx[rows[sure]]])
                rows, cells = rows[~sure], cells[~sure]
            own_doubt = np.zeros_like(own)
            own_doubt[rows, cells] = True
        else:
            own_doubt = own & False
        cells, rows = np.nonzero(doubt.T)                                        # cell by cell
        if not len(rows):
            return lb, doubt | own_doubt
        q = self.q[idx]
        keep = np.ones(len(rows), dtype=bool)
        if pos is not None:
            r = q - pos
            length = np.sqrt(np.einsum("nd,nd->n", r, r))
            axis = r / np.maximum(length, 1e-300)[:, None]
            axis[length <= 1e-300] = 0.0
            nets, at = self._pair_nets(rows, cells)
            ax = axis[rows]
            reach = self._extrema(np.zeros(nets.shape[:2]), -nets, at, ax)[1]    # max_i axis·B_i
            half = np.einsum("pd,pd->p", ax, q[rows]) - reach
            lb[rows, cells] = np.maximum(lb[rows, cells], half)
            keep = half < limit[rows]
        if minimum_tests:
            rows, cells = rows[keep], cells[keep]
            keep = ~self._no_minimum_in_cell(rows, cells, q[rows])
            if converged is not None:
                test = np.flatnonzero(keep & converged[rows])
                if len(test):
                    keep[test[self._convex_around_result(idx, u, v, rows[test], cells[test])]] = False
        doubt[:] = False
        doubt[rows[keep], cells[keep]] = True
        return lb, doubt | own_doubt

    # ---- Newton
    def newton(self, idx, u, v, first=None, cell=None):
        """Projected 2-D Newton from (u, v) (n,) for queries ``idx``: (u, v, pos, dist², converged,
        partials (2, n, d): S_u and S_v at the result).

        ``cell`` = (u_lo, u_hi, v_lo, v_hi), each (n,), keeps every row's parameters inside its
        rectangle (the minimum over one cell) instead of the domain. Rows may repeat a query."""
        knots_u, knots_v, degree_u, degree_v = self.knots_u, self.knots_v, self.degree_u, self.degree_v
        ulo, uhi, vlo, vhi = self.ulo, self.uhi, self.vlo, self.vhi
        if cell is None:
            wrap_u, wrap_v = self.periodic_u, self.periodic_v
            # (np.minimum/np.maximum: np.clip costs several times more on small arrays)
            clamp_u = ((lambda x, at: clamp_parameter(x, knots_u, degree_u, True)) if wrap_u  # noqa: E731
                       else (lambda x, at: np.minimum(np.maximum(x, ulo), uhi)))
            clamp_v = ((lambda x, at: clamp_parameter(x, knots_v, degree_v, True)) if wrap_v  # noqa: E731
                       else (lambda x, at: np.minimum(np.maximum(x, vlo), vhi)))
            at_lo_u = lambda x, at: x <= ulo  # noqa: E731
            at_hi_u = lambda x, at: x >= uhi  # noqa: E731
            at_lo_v = lambda x, at: x <= vlo  # noqa: E731
            at_hi_v = lambda x, at: x >= vhi  # noqa: E731
        else:
            c_ulo, c_uhi, c_vlo, c_vhi = cell
            # A cell's high sides just inside it: on a span break the surface is evaluated from
            # the span above, whose derivatives differ from this cell's at a crease.
            c_uhi = np.where(c_uhi < uhi, np.nextafter(c_uhi, -np.inf), c_uhi)
            c_vhi = np.where(c_vhi < vhi, np.nextafter(c_vhi, -np.inf), c_vhi)
            wrap_u = wrap_v = False
            clamp_u = lambda x, at: np.minimum(np.maximum(x, c_ulo[at]), c_uhi[at])  # noqa: E731
            clamp_v = lambda x, at: np.minimum(np.maximum(x, c_vlo[at]), c_vhi[at])  # noqa: E731
            at_lo_u = lambda x, at: x <= c_ulo[at]  # noqa: E731
            at_hi_u = lambda x, at: x >= c_uhi[at]  # noqa: E731
            at_lo_v = lambda x, at: x <= c_vlo[at]  # noqa: E731
            at_hi_v = lambda x, at: x >= c_vhi[at]  # noqa: E731
        dot = lambda a, b: np.einsum("nd,nd->n", a, b)  # noqa: E731
        everyone = np.arange(len(idx))
        u = np.array(clamp_u(np.asarray(u, dtype=np.float64), everyone), dtype=np.float64)
        v = np.array(clamp_v(np.asarray(v, dtype=np.float64), everyone), dtype=np.float64)
        sd, r, dist2 = self.evaluate(idx, u, v) if first is None else first
        pos = sd[0, 0].copy()
        partials = np.stack([sd[1, 0], sd[0, 1]])                              # (2, n, d): S_u, S_v
        # A point within roundoff of the query (a rider on the surface) is the global
        # minimum already: it needs no step.
        converged = dist2 <= self.on_surface2
        active = np.flatnonzero(~converged)
        if len(active) < len(idx):
            sd, r = sd[:, :, active], r[active]
        tol_u, tol_v = 1e-7 * (uhi - ulo), 1e-7 * (vhi - vlo)
        last = np.full(len(idx), np.inf)       # each row's last step taken, in units of the tolerance
        for iteration in range(self.iterations):
            if not len(active):
                break
            ua, va = u[active], v[active]
            su, sv = sd[1, 0], sd[0, 1]
            g_u, g_v = dot(su, r), dot(sv, r)
            suu, svv, s_uv = dot(su, su), dot(sv, sv), dot(su, sv)
            a = suu + dot(sd[2, 0], r)
            b = s_uv + dot(sd[1, 1], r)
            c = svv + dot(sd[0, 2], r)
            det = a * c - b * b
            newton = (det > _EPS) & (a > 0)
            dets = np.where(newton, det, 1.0)
            scale_u, scale_v = np.maximum(suu, _EPS), np.maximum(svv, _EPS)
            du = np.where(newton, (c * g_u - b * g_v) / dets, g_u / scale_u)
            dv = np.where(newton, (a * g_v - b * g_u) / dets, g_v / scale_v)
            curved = newton
            if not newton.all():
                # Not positive definite: the Gauss-Newton step (the metric's inverse on the
                # gradient: a descent step that follows a valley where S_u and S_v are nearly
                # parallel, which the scaled steepest descent crawls along), that one only where
                # the metric is singular too (S_u ∥ S_v, or 0 on a pole).
                metric = suu * svv - s_uv * s_uv
                gauss = ~newton & (metric > 1e-12 * suu * svv) & (metric > _EPS)
                if gauss.any():
                    mets = np.where(gauss, metric, 1.0)
                    du = np.where(gauss, (svv * g_u - s_uv * g_v) / mets, du)
                    dv = np.where(gauss, (suu * g_v - s_uv * g_u) / mets, dv)
                # No tangent at all along one direction (S_u = 0: rows that coincide; S_v = 0 on
                # a pole): Newton along the other alone, by its own curvature (the scaled descent
                # step ignores the curvature term S_vv·r and crawls toward a far query's foot),
                # and no step along the first (it moves no point; its gradient is roundoff).
                lone_v = ~newton & ~gauss & (suu <= _EPS) & (c > _EPS)
                lone_u = ~newton & ~gauss & (svv <= _EPS) & (a > _EPS) & ~lone_v
                if (lone_u | lone_v).any():
                    du = np.where(lone_u, g_u / np.where(lone_u, a, 1.0), np.where(lone_v, 0.0, du))
                    dv = np.where(lone_v, g_v / np.where(lone_v, c, 1.0), np.where(lone_u, 0.0, dv))
                    curved = newton | lone_u | lone_v
            hold_u = ~wrap_u & ((at_lo_u(ua, active) & (g_u > 0)) | (at_hi_u(ua, active) & (g_u < 0)))
            hold_v = ~wrap_v & ((at_lo_v(va, active) & (g_v > 0)) | (at_hi_v(va, active) & (g_v < 0)))
            if (hold_u | hold_v).any():
                dv = np.where(hold_u, np.where(c > _EPS, g_v / np.where(c > _EPS, c, 1.0), g_v / scale_v), dv)
                du = np.where(hold_v, np.where(a > _EPS, g_u / np.where(a > _EPS, a, 1.0), g_u / scale_u), du)
                du, dv = np.where(hold_u, 0.0, du), np.where(hold_v, 0.0, dv)
                curved = np.where(hold_u, (c > _EPS) | hold_v, np.where(hold_v, a > _EPS, curved))
            # Converged: a Newton step below 1e-6 of the domain leaves the parameter off by
            # ~(1e-6)² (quadratic convergence). Such a step is taken on the second-order Taylor
            # expansion at hand (error ~step³ ≤ 1e-18 of the domain) instead of a new evaluation.
            small = np.flatnonzero(curved & (np.abs(du) <= 10.0 * tol_u) & (np.abs(dv) <= 10.0 * tol_v))
            trying = np.arange(len(active))
            if len(small):
                whole = len(small) == len(active)               # the usual last iteration
                pick = (lambda x: x) if whole else (lambda x: x[small])  # noqa: E731
                at = pick(active)
                cu = clamp_u(u[at] - pick(du), at)
                cv_ = clamp_v(v[at] - pick(dv), at)
                # the step actually taken (the wrap of a periodic direction changes no point)
                eu = (-pick(du) if wrap_u else cu - u[at])[:, None]
                ev = (-pick(dv) if wrap_v else cv_ - v[at])[:, None]
                s_uv = pick(sd[1, 1])
                s_u0, s_v0 = pick(sd[1, 0]), pick(sd[0, 1])
                s_u = s_u0 + pick(sd[2, 0]) * eu + s_uv * ev
                s_v = s_v0 + s_uv * eu + pick(sd[0, 2]) * ev
                step = 0.5 * (s_u0 + s_u) * eu + 0.5 * (s_v0 + s_v) * ev
                res = pick(r) + step
                d2 = dot(res, res)
                take = d2 <= dist2[at] + 1e-13 * (1.0 + dist2[at])            # roundoff slack
                p_new = pick(sd[0, 0]) + step
                if not take.all():
                    at, small = at[take], small[take]
                    cu, cv_, p_new, d2, s_u, s_v = (x[take] for x in (cu, cv_, p_new, d2, s_u, s_v))
                u[at], v[at], pos[at], dist2[at] = cu, cv_, p_new, d2
                partials[0, at], partials[1, at] = s_u, s_v
                converged[at] = True
                still = np.ones(len(active), dtype=bool)
                still[small] = False
                rest = np.flatnonzero(still)             # the rows still stepping
                if not len(rest):
                    break
                active, sd, r = active[rest], sd[:, :, rest], r[rest]
                du, dv, g_u, g_v, scale_u, scale_v, hold_u, hold_v = (
                    x[rest] for x in (du, dv, g_u, g_v, scale_u, scale_v, hold_u, hold_v))
                trying = np.arange(len(active))
            new_sd, new_r = sd, r
            # Line search: the full step first; where it does not improve, half of it; then in
            # one evaluation (every such row's candidates at once) Newton steps of 1/4 … 1/64
            # and projected steepest-descent steps of ×4 … ×1/4 (indefinite or misleading
            # curvature, or a flat valley where the descent step is short), then shorter descent
            # steps down to 2^-22; a row takes the best improving candidate of the first round
            # that has one. A row crawling (from the fourth iteration on, its Newton step less
            # than 30% shorter than its last: the curvature falls along the way) tries twice
            # and four times its step too.
            size = np.maximum(np.abs(du) / tol_u, np.abs(dv) / tol_v)
            crawl = (size > 0.7 * last[active]) & (iteration >= 3)
            rounds = _LINE_SEARCH if crawl.any() else _LINE_SEARCH[:1] + _LINE_SEARCH[2:]
            for newton_try, factor in rounds:
                expand = factor[0] > 1.0
                rows = np.flatnonzero(crawl) if expand else trying
                if not len(rows):
                    continue
                if newton_try.all():
                    step_u, step_v = du[rows] * factor[:, None], dv[rows] * factor[:, None]        # (K, m)
                else:       # the projected steepest descent, scaled by |S_u|², |S_v|²
                    grad_u = np.where(hold_u[rows], 0.0, g_u[rows] / scale_u[rows])
                    grad_v = np.where(hold_v[rows], 0.0, g_v[rows] / scale_v[rows])
                    step_u = np.where(newton_try[:, None], du[rows], grad_u) * factor[:, None]
                    step_v = np.where(newton_try[:, None], dv[rows], grad_v) * factor[:, None]
                at = active[rows]
                every = np.tile(at, len(factor))
                cu = clamp_u(np.tile(u[at], len(factor)) - step_u.ravel(), every)
                cv_ = clamp_v(np.tile(v[at], len(factor)) - step_v.ravel(), every)
                c_sd, c_r, c_d2 = self.evaluate(idx[every], cu, cv_)
                # roundoff slack; an expansion must beat the full step already taken
                bar = dist2[at] if expand else dist2[at] + 1e-13 * (1.0 + dist2[at])
                better = (c_d2 < np.tile(bar, len(factor)) if expand
                          else c_d2 <= np.tile(bar, len(factor))).reshape(len(factor), -1)
                if factor[0] == 1.0 and better.all():  # the usual case: every full step improved
                    u[at], v[at], dist2[at], pos[at] = cu, cv_, c_d2, c_sd[0, 0]
                    partials[0, at], partials[1, at] = c_sd[1, 0], c_sd[0, 1]
                    new_sd, new_r = c_sd, c_r
                    trying = trying[:0]
                    continue
                if new_sd is sd:
                    new_sd, new_r = sd.copy(), r.copy()
                took = better.any(axis=0)
                first = np.argmin(np.where(better, c_d2.reshape(better.shape), np.inf), axis=0)[took]   # best
                pick = first * len(at) + np.flatnonzero(took)            # its candidate (tries-major)
                ok = rows[took]
                du[ok], dv[ok] = step_u[first, took], step_v[first, took]
                u[active[ok]], v[active[ok]] = cu[pick], cv_[pick]
                dist2[active[ok]] = c_d2[pick]
                pos[active[ok]] = c_sd[0, 0][pick]
                partials[0, active[ok]], partials[1, active[ok]] = c_sd[1, 0][pick], c_sd[0, 1][pick]
                new_sd[:, :, ok] = c_sd[:, :, pick]
                new_r[ok] = c_r[pick]
                if not expand:
                    trying = trying[~took]
                crawl[trying] = False              # expansions only for rows whose full step improved
            last[active] = np.maximum(np.abs(du) / tol_u, np.abs(dv) / tol_v)
            moved = (np.abs(du) > tol_u) | (np.abs(dv) > tol_v)
            moved[trying] = False
            # a point reaching the query (distance ~0) is done: no further step can improve it
            moved &= dist2[active] > self.on_surface2
            converged[active[~moved]] = True
            active, sd, r = active[moved], new_sd[:, :, moved], new_r[moved]
        return u, v, pos, dist2, converged, partials

    # ---- searches
    def full_search(self, idx):
        """Global search for queries ``idx``: (u, v, pos, dist², partials (2, n, d)).

        Newton from the nearest grid sample; then, in one batch, for every cell that may hold a
        closer point (:meth:`doubtful_cells`: its bounds come nearer than the result and it may
        hold a minimum at all), Newton again from that cell's nearest sample, a solve kept
        inside each of the (at most two) most doubtful cells, the result's own cells included
        when f is not provably convex there, and (a polynomial surface) inside the nearest
        pieces of every cell in doubt (:meth:`_doubtful_pieces`): a cell can hold several basins
        of f; the closest result is kept (see :meth:`full_search_off`, which also says when a
        second batch follows). An animated surface's cells get the minimum tests of
        :meth:`doubtful_cells` only for the in-cell solves and pieces.
        """
        gu, gv, d2 = self.grid(idx)
        best = np.argmin(d2, axis=-1)
        first = None
        if self.grid_partials is not None:      # a constant surface: its samples' partials
            sd = self.grid_partials[:, :, best]
            r = sd[0, 0] - self.q[idx]
            first = sd, r, np.einsum("nd,nd->n", r, r)
        u, v, pos, dist2, converged, partials = self.newton(idx, gu[best], gv[best], first=first)
        nu, nv = len(self.bu) - 1, len(self.bv) - 1
        # Results on the surface (distance ~0) are global minima: only the others need bounds.
        off = np.flatnonzero(dist2 > self.on_surface2)
        if nu * nv == 1 or not len(off):
            return u, v, pos, dist2, partials
        if len(off) < len(idx):
            sub = self.full_search_off(idx[off], u[off], v[off], pos[off], dist2[off], converged[off],
                                       partials[:, off], gu, gv, d2[off])
            for out, part in zip((u, v, pos, dist2), sub):
                out[off] = part
            partials[:, off] = sub[4]
            return u, v, pos, dist2, partials
        return self.full_search_off(idx, u, v, pos, dist2, converged, partials, gu, gv, d2)

    def full_search_off(self, idx, u, v, pos, dist2, converged, partials, gu, gv, d2):
        """The restarts of :meth:`full_search` for results (u, v, pos, dist², converged,
        partials) of queries ``idx`` off the surface, from the sample grid (gu, gv (K,),
        squared distances d2 (n, K)); the arrays are updated in place and returned.

        One batched Newton solve over (query, start) pairs, each query keeping its best: a
        restart from the nearest sample of every cell in doubt but the result's own
        (:meth:`doubtful_cells`; the result only gets closer, so no cell left out could beat it
        later), a solve kept inside each of the two most doubtful cells (from its centre: a
        start in a cell can slide into another basin) and (a polynomial surface) inside the
        nearest pieces of every cell in doubt (:meth:`_doubtful_pieces`: a cell can hold several
        basins of f). A query whose result this solve moved (by more than roundoff) gets a
        second one around its new result: inside the most doubtful cell not yet solved in, and
        inside the pieces in doubt now. Which solves a query gets follows from its own results
        and bounds alone, not from how many other queries share the call; those results can
        still differ by roundoff with the batch (numpy's reductions), which can tip a choice."""
        nv = len(self.bv) - 1
        lb, candidates = self.doubtful_cells(idx, u, v, pos, np.sqrt(dist2), converged)  # (n, C)
        own = self.own_patches(u, v)
        below = self._below(candidates, lb, dist2)
        inside = candidates
        if self.w is None and self.cv.ndim == 4:
            # An animated surface's cells had no minimum tests (per-pair forms cost more than
            # the restarts they save); the pairs in doubt get them for the in-cell solves, so
            # those go to cells that can hold a closer minimum (a cell ruled out against this
            # result holds no point closer than any later, closer one).
            rows, cells = np.nonzero(below)
            if len(rows):
                drop = self._no_minimum_in_cell(rows, cells, self.q[idx[rows]])
                test = np.flatnonzero(~drop & converged[rows])
                drop[test] = self._convex_around_result(idx, u, v, rows[test], cells[test])
                inside = candidates.copy()
                inside[rows[drop], cells[drop]] = False
        # restarts from samples of the result's own cells would only find it again; the
        # in-cell solves look into them too when they are in doubt
        r_rows, r_cells = np.nonzero(below & ~own)
        member = ((gu[None, :] >= self.bu[:-1, None, None]) & (gu[None, :] <= self.bu[1:, None, None])
                  & (gv[None, :] >= self.bv[None, :-1, None]) & (gv[None, :] <= self.bv[None, 1:, None]))
        start = np.argmin(np.where(member.reshape(len(member) * nv, -1)[r_cells], d2[r_rows], np.inf), axis=1)
        result = (u, v, pos, dist2, converged, partials)
        unsolved = below & inside                      # cells no solve has been kept inside yet
        before = dist2.copy()
        everyone = np.ones(len(idx), dtype=bool)
        self._keep_best(idx, [(r_rows, gu[start], gv[start], None)]
                        + self._inside_solves(idx, everyone, unsolved, 2, lb, inside, result), result)
        dist = np.sqrt(before)
        moved = np.sqrt(dist2) < dist - 1e-10 * (1.0 + dist)        # beyond roundoff (the bounds' slack)
        if moved.any():
            unsolved &= moved[:, None] & self._below(inside, lb, dist2)
            self._keep_best(idx, self._inside_solves(idx, moved, unsolved, 1, lb, inside, result), result)
        return u, v, pos, dist2, partials

    @staticmethod
    def _below(candidates, lb, dist2):
        """(n, C) bool: the candidate cells whose bound ``lb`` comes nearer than the results' (by
        more than their roundoff slack)."""
        dist = np.sqrt(dist2)
        return candidates & (lb < (dist - 1e-10 * (1.0 + dist))[:, None])

    def _inside_solves(self, idx, queries, unsolved, cells_each, lb, inside, result):
        """Solves kept inside cells and pieces for the queries ``queries`` (n,) bool, as the
        result (u, v, pos, dist², converged, partials) stands: inside each query's
        ``cells_each`` cells of least bound ``lb`` (n, C) among ``unsolved`` (n, C) bool (the
        first of equals; the cells taken are removed from it), from the cell's centre, and (a
        polynomial surface) inside the nearest pieces of its cells in doubt among ``inside``
        (:meth:`_doubtful_pieces`). A list of solves as :meth:`_keep_best` takes them."""
        u, v, pos, dist2, converged, _ = result
        solves = []
        for _ in range(cells_each):
            rows = np.flatnonzero(unsolved.any(axis=1))
            cells = np.argmin(np.where(unsolved[rows], lb[rows], np.inf), axis=1)
            unsolved[rows, cells] = False
            cu, cv_ = np.divmod(cells, len(self.bv) - 1)
            rect = (self.bu[cu], self.bu[cu + 1], self.bv[cv_], self.bv[cv_ + 1])
            solves.append((rows, 0.5 * (rect[0] + rect[1]), 0.5 * (rect[2] + rect[3]), rect))
        if self.w is None:
            # a result on an interior crease gets its own cells' pieces too
            crease_u, crease_v = self._creases()
            kink = np.isin(u, self.bu[1:-1][crease_u[1:-1]]) | np.isin(v, self.bv[1:-1][crease_v[1:-1]])
            p_rows, p_cells = np.nonzero(queries[:, None] & (self._below(inside, lb, dist2)
                                                             | (self.own_patches(u, v) & kink[:, None])))
            at, rect = self._doubtful_pieces(idx, p_rows, p_cells, u, v, pos, dist2, kink | ~converged)
            solves.append((at, 0.5 * (rect[0] + rect[1]), 0.5 * (rect[2] + rect[3]), rect))
        return solves

    def _keep_best(self, idx, solves, result):
        """Run the solves ``solves`` — each (query rows (m,), starts u0, v0 (m,), and None (the
        whole domain) or a rectangle (u_lo, u_hi, v_lo, v_hi) each (m,) to stay inside) — as one
        Newton batch, and keep each query's best where it beats the query's own result (u, v,
        pos, dist², converged, partials), updated in place; of equal results the earlier
        solve's. A minimum over a rectangle counts as not converged (it may sit on a side).

        On an open surface the domain is one more rectangle, so every solve shares one batch:
        its iterations and their fixed cost are paid once. A periodic direction wraps instead of
        stopping at the domain's ends, so there the free solves and those kept inside
        rectangles go in two batches."""
        u, v, pos, dist2, converged, partials = result
        solves = [s for s in solves if len(s[0])]
        if not solves:
            return
        rows = np.concatenate([s[0] for s in solves])
        free = np.concatenate([np.full(len(s[0]), s[3] is None) for s in solves])
        u0, v0 = (np.concatenate([s[k] for s in solves]) for k in (1, 2))
        if (self.periodic_u or self.periodic_v) and free.any() and not free.all():
            cell = tuple(np.concatenate([s[3][k] for s in solves if s[3] is not None]) for k in range(4))
            apart = np.flatnonzero(free), np.flatnonzero(~free)
            outs = [self.newton(idx[rows[a]], u0[a], v0[a], cell=c) for a, c in zip(apart, (None, cell))]
            back = np.argsort(np.concatenate(apart))                 # the solves' own order again
            cu, cv_, cpos, cd2, cconv = (np.concatenate([o[k] for o in outs])[back] for k in range(5))
            cpart = np.concatenate([o[5] for o in outs], axis=1)[:, back]
        else:
            def rect(s):
                m = len(s[0])
                return s[3] if s[3] is not None else (np.full(m, self.ulo), np.full(m, self.uhi),
                                                      np.full(m, self.vlo), np.full(m, self.vhi))
            cell = None if free.all() else tuple(np.concatenate(x) for x in zip(*map(rect, solves)))
            cu, cv_, cpos, cd2, cconv, cpart = self.newton(idx[rows], u0, v0, cell=cell)
        cconv &= free
        order = np.lexsort((cd2, rows))                 # stable: of equals, the earlier solve's
        order = order[np.r_[True, rows[order][1:] != rows[order][:-1]]]
        order = order[cd2[order] < dist2[rows[order]]]
        take = rows[order]
        u[take], v[take], pos[take], dist2[take] = cu[order], cv_[order], cpos[order], cd2[order]
        converged[take], partials[:, take] = cconv[order], cpart[:, order]

    def _piece_nets_of(self, nets, split):
        """Bézier nets of the split × split pieces of cells with nets ``nets`` (m, Q, d):
        (Q, m, split², d), points first (the bounds reduce over them: elementwise over whole
        planes), pieces u-major (:func:`_bezier_pieces` along u, then along v)."""
        pu, pv = self.degree_u + 1, self.degree_v + 1
        m, d = len(nets), nets.shape[-1]
        tu = _bezier_pieces(self.degree_u, split).reshape(split * pu, pu)         # (k·a, i)
        tv = _bezier_pieces(self.degree_v, split).reshape(split * pv, pv)         # (l·b, j)
        along_u = tu @ np.moveaxis(nets.reshape(m, pu, pv, d), 1, 0).reshape(pu, -1)   # (k·a, m·j·d)
        along_u = np.moveaxis(along_u.reshape(split * pu, m, pv, d), 2, 0).reshape(pv, -1)
        both = (tv @ along_u).reshape(split, pv, split, pu, m, d)                 # (l, b, k, a, m, d)
        return np.transpose(both, (3, 1, 4, 2, 0, 5)).reshape(pu * pv, m, split * split, d)

    def _doubtful_pieces(self, idx, rows, cells, u, v, pos, dist2, own_too, split=4, keep=4):
        """Pieces to solve in for (query row, cell) pairs ``rows``, ``cells`` of a polynomial
        surface: (rows (m,), (u_lo, u_hi, v_lo, v_hi) each (m,)).

        Each cell splits into split × split pieces (the Bézier sub-nets of its net: once per
        cell of a constant surface, per pair of an animated one); a piece is bounded by its
        box and by the half-space along the residual q − pos (as :meth:`lower_bounds`), and
        kept where the bound comes nearer than the result (u, v, pos, dist² per row): at most
        ``keep`` per query, nearest bound first, besides the piece holding the result. That one
        is kept only where ``own_too`` (n,) bool is True (a result on a crease, or one Newton did
        not converge to: it may have crawled toward a crease and stopped short); elsewhere Newton
        there would only find the result again."""
        if not len(rows):
            return rows, (np.empty(0),) * 4
        nets = self._boxes[3]                                                    # (C, Q, [N,] d)
        n_cells, n_pts, d = nets.shape[0], nets.shape[1], nets.shape[-1]
        k2 = split * split
        if nets.ndim == 4:                                                       # an animated surface
            sub = self._piece_nets_of(self._pair_nets(rows, cells)[0], split)
        else:
            if self._piece_nets is None:       # (Q, C, k2, d) and which cells are filled in
                self._piece_nets = np.empty((n_pts, n_cells, k2, d)), np.zeros(n_cells, dtype=bool)
            piece_nets, made = self._piece_nets
            new = np.unique(cells[~made[cells]])            # only the cells asked for, each once
            if len(new):
                piece_nets[:, new], made[new] = self._piece_nets_of(nets[new], split), True
            sub = piece_nets[:, cells]
        sub = sub.reshape(n_pts, -1, d)                                          # (Q, m·k2, d)
        rows_k, cells_k = np.repeat(rows, k2), np.repeat(cells, k2)
        q = self.q[idx[rows_k]]
        gap = np.maximum(np.maximum(sub.min(axis=0) - q, q - sub.max(axis=0)), 0.0)
        bound = np.sqrt(np.einsum("md,md->m", gap, gap))
        r = q - pos[rows_k]
        axis = r / np.maximum(np.sqrt(np.einsum("md,md->m", r, r)), 1e-300)[:, None]
        bound = np.maximum(bound, np.einsum("md,md->m", axis, q) - np.einsum("qmd,md->qm", sub, axis).max(axis=0))
        # the pieces' rectangles: fractions of their cells (exact at the cells' sides)
        frac = np.arange(split + 1) / split
        ju, jv = np.divmod(np.tile(np.arange(k2), len(rows)), split)
        cu, cv_ = np.divmod(cells_k, len(self.bv) - 1)
        side = lambda b, c, f: (1.0 - f) * b[c] + f * b[c + 1]  # noqa: E731
        rect = (side(self.bu, cu, frac[ju]), side(self.bu, cu, frac[ju + 1]),
                side(self.bv, cv_, frac[jv]), side(self.bv, cv_, frac[jv + 1]))
        ur, vr = u[rows_k], v[rows_k]
        holds = (ur >= rect[0]) & (ur <= rect[1]) & (vr >= rect[2]) & (vr <= rect[3])
        dist = np.sqrt(dist2[rows_k])
        doubt = bound < dist - 1e-10 * (1.0 + dist)
        order = np.flatnonzero(doubt & ~holds)
        order = order[np.lexsort((bound[order], rows_k[order]))]
        ranked = rows_k[order]
        order = order[np.arange(len(order)) - np.searchsorted(ranked, ranked) < keep]
        order = np.concatenate([order, np.flatnonzero(doubt & holds & own_too[rows_k])])
        return rows_k[order], tuple(x[order] for x in rect)

    def warm_search(self, u0, v0):
        """Newton from a guess for every query; the full search only where the guess's result
        did not converge or some other patch's box comes nearer than it (so the result is
        never farther than the full search's). Returns (u, v, pos, dist², partials (2, n, d),
        n_fallback)."""
        everyone = np.arange(len(self.q))
        u, v, pos, dist2, converged, partials = self.newton(everyone, u0, v0)
        dist = np.sqrt(dist2)
        # A query on the surface (distance ~0: a rider on the ribbon) needs no bound.
        check = np.flatnonzero(converged & (dist2 > self.on_surface2))
        doubt = ~converged
        if len(check):
            doubt[check] = self.could_be_closer(check, u[check], v[check], pos[check], dist[check],
                                                np.ones(len(check), dtype=bool)).any(axis=1)
        redo = np.flatnonzero(doubt)
        if len(redo):
            fu, fv, fpos, fd2, fpart = self.full_search(redo)
            better = fd2 < dist2[redo]
            take = redo[better]
            u[take], v[take], pos[take], dist2[take] = fu[better], fv[better], fpos[better], fd2[better]
            partials[:, take] = fpart[:, better]
        return u, v, pos, dist2, partials, len(redo)
