"""Closest point on a ruled NURBS surface: the global minimum as a 1-D problem (pure numpy).

A polynomial surface of degree 1 with 2 CVs in one direction (the ribbon: two rows of CVs) is
``S(u, v) = (1 − t)·A(v) + t·B(v)`` with ``t`` the linear direction's parameter scaled to
[0, 1] and ``A``, ``B`` the two rows' curves. For fixed v the closest t is the clamped linear
projection ``clamp((q − A)·D / D·D, 0, 1)`` (``D = B − A``), so the squared distance
``F(v) = min_t |S(t, v) − q|²`` is a function of v alone: Newton's method runs on it in 1-D
(by the envelope theorem F'/2 = S_v·r with r = S − q; F''/2 is the Schur complement
``c − b²/a`` of the 2-D Hessian [[a, b], [b, c]] where t is interior, ``c`` where it is held).

Global minimum (certificates, no sampling): the v-domain is cut into cells (each span into
8); the strip over a cell lies within ``ρ`` of the segment between A and B at the cell's
middle (Bézier hulls), which gives every cell a lower bound ``|q − mid segment| − ρ`` on its
distance: cells whose bound comes no nearer than the result cannot hold a closer point.

1. The remaining ("near") cells form one run of cells around the result inside one C¹ piece
   of the curves, on which F is convex: F''/2 >= 0 from Bézier bounds on |S_v|², S_vv, |D|²,
   D_v and D·S_v with |r| bounded on the cell (a per-cell reach, then a sharper per-query
   floor). A converged local minimum is then the only minimum of that run, hence global.
   Before any solve, the nearest mid segment's distance (an upper bound) gives such a run for
   most queries by the reach alone: Newton kept inside it needs no certificate after it
   (:meth:`RuledClosest.cell_search_all`); the others get Newton from the nearest cell's middle.
2. Otherwise every near cell gets Newton kept inside it: its minimum is exact where F is
   convex on it, and F >= F(v*) − |m|·h² (m the floor of F''/2, h the width) rules out a
   non-convex one whose bound stays above the best; on 4 and 16 times finer cells if need be.

Queries neither settles (F nearly flat at its minimum: a query near the centre of curvature)
get the general 2-D search of :mod:`autorig.math.nurbs` (its result kept where closer).

A voxel grid (:class:`_Voxels`, built once per surface for the first batch big enough to pay
for it within itself, ``_GRID_QUERIES``: more than a bake's chunk, so bakes take the cell search;
the surface's share of the work, :class:`_RuledShape`, is cached by content) does
the certificate's work ahead of the queries: for each voxel, the run of cells that can hold
the closest point of any query in it and whether F is convex there for all of them. A query in
such a settled voxel gets bracketed Newton inside that run from the voxel's first-order model
of the answer (:meth:`RuledClosest.settle`: about two evaluations, no bounds per query). A
voxel no run settles may still have a few candidate intervals (:meth:`_Voxels._candidates`:
its near cells each convex or monotone for all its queries); its queries get the same Newton
in each, the nearest kept. The others take the path above.
"""

from __future__ import annotations

from functools import lru_cache
from math import comb

import numpy as np

from autorig.math.components import components_dot
from autorig.math.nurbs import _prepare, _sample_params, _span_polys
from autorig.math.nurbs_search import SurfaceSearch, _bezier_rows, on_surface_tolerance2

__all__ = ["ruled_direction", "RuledClosest", "solve_ruled"]

_EPS = 1e-300
# The batch size that builds and takes a surface's voxel grid (see _RuledShape.voxels): the
# grid's build must pay for itself within the batch. Measured (CPU, 10k-16k queries): on the
# bench ribbon the build takes 60-75 ms and saves 0.6-0.7 µs per query near the surface,
# 0.85-0.9 in a box around it (break-even 88k-110k queries); on the U-shaped trough 54 ms for
# 0.6-0.9 µs (61k-88k); on the 14-span ribbon 208 ms for 1.3-1.5 µs (141k-159k); only where the
# cell search often needs finer cells (a ribbon with a C⁰ kink: 30 ms, 2.6-7 µs) sooner. A bake
# evaluates its clip in chunks of at most 16,384 frames, so bakes take the cell search.
_GRID_QUERIES = 1 << 17
_CANDIDATES = 4            # a voxel with more candidate intervals is left to the cell search (see _Voxels._candidates)
_ONE_HOT_COLUMNS = 32       # evaluation as one product up to this many span coefficients (see RuledClosest.evaluate)
_BLOCK = 1 << 15            # entries of a (queries, cells) block that stays in cache (see RuledClosest._mid_distance)


def ruled_direction(cvs_shape, degree_u: int, degree_v: int, weights, periodic_u: bool,
                    periodic_v: bool) -> int | None:
    """The linear direction (0 = u, 1 = v) of a surface this module solves, or None: a
    constant (``cvs_shape`` (n_u, n_v, 3)), polynomial, non-periodic surface of degree 1 with
    exactly 2 CVs in that direction. (For an animated surface, one frame's shape
    ``cvs_shape[1:]`` tells whether :func:`autorig.math.nurbs_closest_frames.solve_ruled_frames`
    applies: it bounds the cells once for all frames, widened by the CVs' motion.)"""
    if len(cvs_shape) != 3 or weights is not None or periodic_u or periodic_v:
        return None
    n_u, n_v = cvs_shape[-3], cvs_shape[-2]
    if degree_u == 1 and n_u == 2:
        return 0
    if degree_v == 1 and n_v == 2:
        return 1
    return None


def _floor(points):
    """(…,) lower bound on |x| over the convex hull of ``points`` (…, k, 3): the smallest
    projection on their mean direction (0 when the hull may hold the origin)."""
    mean = points.mean(axis=-2)
    unit = mean / np.maximum(np.sqrt(np.einsum("...d,...d->...", mean, mean)), _EPS)[..., None]
    return np.maximum(np.einsum("...kd,...d->...k", points, unit).min(axis=-1), 0.0)


def _max_norm(points):
    """(…,) the largest |x| over ``points`` (…, k, 3) (0 for k = 0)."""
    if points.shape[-2] == 0:
        return np.zeros(points.shape[:-2])
    return np.sqrt(np.einsum("...kd,...kd->...k", points, points).max(axis=-1))


def _product_weights(p: int, q: int) -> np.ndarray:
    """(p+1, q+1, p+q+1) W with (Σ_i a_i B_i^p)(Σ_j b_j B_j^q) = Σ_k (Σ_ij W_ijk a_i b_j) B_k^(p+q)."""
    w = np.zeros((p + 1, q + 1, p + q + 1))
    for i in range(p + 1):
        for j in range(q + 1):
            w[i, j, i + j] = comb(p, i) * comb(q, j) / comb(p + q, i + j)
    return w


def _net_dots(x, y):
    """(…, i·j) the dot products x_i·y_j of two nets x (…, i, 3), y (…, j, 3), flattened (the
    Bernstein product's input: ``_net_dots(x, y) @ W.reshape(-1, k)`` for W of
    :func:`_product_weights`; two 2-operand products, ~4x faster than one 3-operand einsum)."""
    return (x @ np.swapaxes(y, -1, -2)).reshape(x.shape[:-2] + (-1,))


class _Cells:
    """The v-cells between ``breaks`` (C+1,) and bounds of the strip over each, (C,) arrays,
    from the cells' Bézier nets ``nets`` (C, p+1, 6) (A's then B's coordinates). ``kinks``:
    the breaks where the curves are only C⁰ (F' may jump there, so convexity does not carry
    across them); ``piece`` (C,) numbers each cell's C¹ piece."""

    def __init__(self, nets, breaks, p, kinks):
        self.breaks = breaks
        self.mids = 0.5 * (breaks[:-1] + breaks[1:])
        self.piece = np.searchsorted(kinks, breaks[:-1], side="right")
        self.mid_values = None              # A, A', A'', D, D', D'' at the mids (18, C), on first use
        h = np.diff(breaks)
        pa, pb = nets[..., :3], nets[..., 3:]
        mid = np.array([comb(p, i) for i in range(p + 1)], dtype=np.float64) / 2.0 ** p
        self.a_mid = np.einsum("i,cid->cd", mid, pa)                           # (C, 3)
        self.b_mid = np.einsum("i,cid->cd", mid, pb)
        # every strip point (1−t)A(v) + tB(v) lies within ρ of (1−t)A_mid + tB_mid
        self.rho = np.maximum(_max_norm(pa - self.a_mid[..., None, :]), _max_norm(pb - self.b_mid[..., None, :]))
        hh = h[:, None, None]
        da, db = p * np.diff(pa, axis=-2) / hh, p * np.diff(pb, axis=-2) / hh   # S_v nets (C, p, 3)
        dd = pb - pa
        self.alpha = _floor(dd) ** 2                                           # |D|² from below
        self.sigma = _floor(np.concatenate([da, db], axis=-2)) ** 2            # |S_v|² from below
        # S_vv nets (C, p−1, 3) of A'' and B'' (none for p = 1: S_vv = 0 on a span)
        self.a2, self.b2 = (p - 1) * np.diff(da, axis=-2) / hh, (p - 1) * np.diff(db, axis=-2) / hh
        self.m_vv = _max_norm(np.concatenate([self.a2, self.b2], axis=-2))
        self.a1, self.b1 = da, db                                              # S_v nets of A' and B'
        self.m_v = _max_norm(np.concatenate([da, db], axis=-2))                # |S_v| from above
        self.m_dv = _max_norm(db - da)                                        # |D_v| from above
        w = _product_weights(p, p - 1).reshape(-1, 2 * p)                     # D·S_v = (1−t)D·A' + tD·B'
        self.beta = np.maximum(np.abs(_net_dots(dd, da) @ w).max(axis=-1), np.abs(_net_dots(dd, db) @ w).max(axis=-1))
        self.collapsed = _max_norm(dd) == 0.0                                  # A = B on the whole cell
        self.reach = self._convex_reach()

    def _convex_reach(self):
        """(C,) R*: F is convex on the cell for every query whose residual stays below R* on it.

        With |r| <= R: F''/2 = c − b²/a >= σ − M_vv·R − (β + M_Dv·R)²/α (c = |S_v|² + S_vv·r,
        b = D·S_v + D_v·r, a = |D|² >= α), decreasing in R; R* is its root (−1: never convex).
        A collapsed cell (D = 0: b = 0, t free) needs only c > 0."""
        alpha = np.where(self.collapsed, 1.0, self.alpha)
        beta = np.where(self.collapsed, 0.0, self.beta)
        m_dv = np.where(self.collapsed, 0.0, self.m_dv)
        ok = (alpha > 1e-150) | self.collapsed          # |D| bounded away from 0 (or D = 0 throughout)
        safe = np.where(ok, alpha, 1.0)
        c0 = self.sigma - beta * beta / safe
        b2 = self.m_vv + 2.0 * beta * m_dv / safe
        a2 = m_dv * m_dv / safe
        root = np.sqrt(b2 * b2 + 4.0 * a2 * np.maximum(c0, 0.0))
        with np.errstate(divide="ignore"):
            reach = np.where(b2 + root > 0.0, 2.0 * c0 / np.where(b2 + root > 0.0, b2 + root, 1.0), np.inf)
        return np.where(ok & (c0 > 0.0), reach, -1.0)


class _Voxels:
    """A grid of cubic voxels over a ruled surface's bounding box grown by 15 % of its diagonal
    (about ``budget`` voxels), and for each voxel the run of cells (the coarse ones ``times``
    finer) that holds the closest point of every query in it, where F is convex over that run
    for all of them, or else a few candidate intervals (:meth:`_candidates`). (Measured on the
    biped's ribbon: 8,192 voxels over cells 4 times finer settle ~99 % of queries near it by a
    run and the rest by candidates, ~63 % of those in a box around it by a run and ~23 % by
    candidates, built in ~100 ms.)

    Every query in a voxel (centre m, half diagonal δ) is within ``d_c + δ`` of cell c's mid
    ruling (d_c = |m − mid segment|: a ruling of the surface), so within ``min_c d_c + δ`` of
    the surface, and no nearer than ``d_c − δ − ρ_c`` to the strip over cell c: the cells where
    that lower bound comes below the upper one may hold the closest point. Their run
    [first, last] (with the cells between) is settled when it lies in one C¹ piece and F is
    convex on each of its cells for every query in the voxel: the residual bound
    ``d_c + δ + ρ_c`` stays below the cell's reach (:meth:`_Cells._convex_reach`), or the
    curvature floor of :meth:`RuledClosest._curvature_floor` at m, less what moving the query
    by δ can take off its κ (``M_vv·δ``), is positive. Newton kept inside the run
    (:meth:`RuledClosest.settle`) then ends at the global minimum.

    ``lo``/``hi`` (V,) the runs' v-intervals (NaN where the voxel is not settled); Newton's
    start ``start + slope·q`` (V,), (V, 3): the first-order model of the closest v about the
    centre (see :meth:`_first_order`). (Views of ``runs`` (V+1, 8), whose last row is the
    outside's: NaN; its last two columns are the runs' first and last spans, as
    :meth:`_RuledShape.interval_spans` gives them, 0 where not settled.)"""

    def __init__(self, shape: "_RuledShape", budget: int = 8192, times: int = 4):
        lo, hi, scale = shape.lo, shape.hi, shape.scale
        margin = 0.15 * float(np.sqrt(np.sum((hi - lo) ** 2))) + 1e-9 * (scale + 1.0)
        self.origin = lo - margin
        extent = hi - lo + 2.0 * margin
        self.size = float(np.prod(extent) / budget) ** (1.0 / 3.0)
        self.dims = np.maximum(np.ceil(extent / self.size), 1).astype(np.int64)
        axes = [self.origin[k] + (np.arange(self.dims[k]) + 0.5) * self.size for k in range(3)]
        m = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)               # (V, 3) centres
        search = RuledClosest(shape.cv, m, shape.knots_t, shape.knots, shape.p)
        cells = search.cells if times == 1 or shape.p == 1 else search.finer(times)
        # (a query on a voxel's face may round into its neighbour: a little slack)
        half = 0.5 * np.sqrt(3.0) * self.size * (1.0 + 1e-9) + 1e-12 * (scale + 1.0)
        everyone = np.arange(len(m))
        low = search._mid_distance(everyone, cells)                                      # (V, C) d_c >= low
        upper = low.min(axis=1) + search.pad + half
        gap = low - half
        gap -= cells.rho
        near = gap < upper[:, None]
        del gap
        c = low.shape[1]
        first = np.argmax(near, axis=1)
        last = c - 1 - np.argmax(near[:, ::-1], axis=1)
        settled = cells.piece[first] == cells.piece[last]
        # The run's cells convex by the reach pass; the rest get the curvature floor, from the
        # run's ends inwards (the farthest cells fail first), only while the voxel is still settled.
        for j in range(int((last - first).max(initial=-1)) // 2 + 1):
            for end in (first + j, last - j):
                k = np.flatnonzero(settled & (first + j <= last - j))
                kc = end[k]
                settled[k[~self._convex(search, cells, k, kc, low[k, kc] + half, half)]] = False
        # one row per voxel, [lo, hi, start, slope], and a last one (NaN: not settled) that the
        # index −1 of a query outside the grid picks
        self.runs = np.full((len(m) + 1, 8), np.nan)
        self.lo, self.hi, self.start, self.slope = (self.runs[:-1, 0], self.runs[:-1, 1], self.runs[:-1, 2],
                                                    self.runs[:-1, 3:6])
        self.lo[settled], self.hi[settled] = cells.breaks[first[settled]], cells.breaks[last[settled] + 1]
        self.runs[:, 6:] = 0.0
        self.runs[:-1, 6][settled], self.runs[:-1, 7][settled] = shape.interval_spans(self.lo[settled],
                                                                                        self.hi[settled])
        k = np.flatnonzero(settled)
        self.start[k], self.slope[k] = self._first_order(search, k, cells.mids[np.argmin(low[k], axis=1)],
                                                         self.lo[k], self.hi[k])
        self._candidates(search, cells, near, low, half, settled)

    @staticmethod
    def _convex(search: "RuledClosest", cells: _Cells, voxels, c, bound, half):
        """(P,) bool: F is convex on cells ``c`` (P,) for every query in voxels ``voxels`` (P,)
        (their centres are ``search``'s queries; ``half`` their half diagonal), ``bound`` (P,)
        bounding the queries' distances to the cells' mid segments (+ pad): the residual bound
        ``bound + pad + ρ`` stays below the cell's reach (:meth:`_Cells._convex_reach`), or else
        the curvature floor at the centre, less what moving the query by ``half`` takes off its
        κ (M_vv·half), is positive."""
        convex = bound * (1.0 + 1e-12) + search.pad + cells.rho[c] < cells.reach[c]
        need = np.flatnonzero(~convex)
        if len(need):
            floor = search._curvature_floor(cells, voxels[need], c[need], bound[need])
            convex[need] = floor - cells.m_vv[c[need]] * half * (1.0 + 1e-9) > 0.0
        return convex

    @staticmethod
    def _first_order(search: "RuledClosest", k, v0, lo, hi):
        """(start (n,), slope (n, 3)): start + slope·q is the first-order model of the closest v
        in [lo, hi] (n,) each (F convex there) about the centres of voxels ``k`` (n,) (the queries
        of ``search``: all centres), from Newton's v0 (n,): v* there, and
        dv*/dq = (S_v − (b/a)·S_t) / (F''/2) (the implicit function theorem on the 2-D
        stationarity; b = 0 where t is held), none at the domain's ends."""
        if not len(k):
            return np.empty(0), np.empty((0, 3))
        v = search.settle(k, v0, lo, hi)[1]
        st = search._state(k, v)
        h = st[search._H]
        free = (h > 0.0) & (v > search.vlo) & (v < search.vhi)
        slope = (st[search._SV] - st[search._B] / st[search._DD] * st[search._D]) / np.where(free, h, 1.0)
        slope[:, ~free] = 0.0
        return v - np.einsum("dk,kd->k", slope, search.q[k]), slope.T

    def _candidates(self, search: "RuledClosest", cells: _Cells, near, low, half, settled):
        """The voxels that one run does not settle, but whose near cells (``near`` (V, C); ``low``
        (V, C) the mid distances' lower bounds) are each convex for every query in the voxel (as
        for a run) or monotone: F'/2 = S_v·(S − q) keeps one sign over the cell for all t and all
        those queries (a Bernstein bound at the centre, widened by |S_v|·(ρ + δ), see
        :meth:`RuledClosest._slope_ranges`). The global
        minimum then lies on a maximal run of convex near cells in one C¹ piece (F's minimum
        over its closed interval) or at a break where a near cell where F rises starts a
        stretch of near cells (after none, or after one where F falls), or ends one after a cell
        where F falls: those intervals (a point: lo = hi) are the voxel's candidates (at most
        ``_CANDIDATES``), each solved by Newton kept inside it, the nearest kept.

        Sets ``candidates`` (K, 8) [lo, hi, start, slope, first span, last span] grouped by
        voxel, and ``candidate_first``/``candidate_count`` (V+1,) (the last entry the outside's: none)."""
        n_vox = len(settled)
        u = np.flatnonzero(~settled)
        g_lo, g_hi = search._slope_ranges(cells, u, half)                      # (U, C)
        is_near = near[u]
        rises = is_near & (g_lo > 0.0)
        falls = is_near & (g_hi < 0.0) & ~rises
        k, c = np.nonzero(is_near & ~rises & ~falls)                          # the others: convex?
        conv = np.zeros_like(is_near)
        conv[k, c] = self._convex(search, cells, u[k], c, low[u[k], c] + half, half)
        kind = np.zeros(is_near.shape, dtype=np.int8)                 # 0 far, 1 convex, 2 rises, 3 falls, 4 unknown
        kind[is_near] = 4
        kind[conv], kind[rises], kind[falls] = 1, 2, 3
        ok = ~np.any(kind == 4, axis=1)
        kind, vox = kind[ok], u[ok]
        same = cells.piece[1:] == cells.piece[:-1]                   # (C−1,) cell c+1 continues cell c's piece

        def before(x):                  # x of the previous cell in the same piece (False for the first)
            out = np.zeros_like(x)
            out[:, 1:] = x[:, :-1] & same
            return out

        def after(x):
            out = np.zeros_like(x)
            out[:, :-1] = x[:, 1:] & same
            return out

        conv, rises, falls, is_near = kind == 1, kind == 2, kind == 3, kind > 0
        found = []                                                   # (rows, lo, hi) of each kind
        r0, c0 = np.nonzero(conv & ~before(conv))                    # convex runs: (row-major: in pairs)
        r1, c1 = np.nonzero(conv & ~after(conv))
        found.append((r0, cells.breaks[c0], cells.breaks[c1 + 1]))
        r, c = np.nonzero(rises & (~before(is_near) | before(falls)))
        found.append((r, cells.breaks[c], cells.breaks[c]))
        r, c = np.nonzero(falls & ~after(is_near))
        found.append((r, cells.breaks[c + 1], cells.breaks[c + 1]))
        which = np.concatenate([vox[f[0]] for f in found])
        lo = np.concatenate([f[1] for f in found])
        hi = np.concatenate([f[2] for f in found])
        count = np.bincount(which, minlength=n_vox + 1)
        keep = count[which] <= _CANDIDATES
        order = np.lexsort((lo, which))
        order = order[keep[order]]
        which, lo, hi = which[order], lo[order], hi[order]
        self.candidate_count = np.where(count <= _CANDIDATES, count, 0)
        self.candidate_first = np.concatenate([[0], np.cumsum(self.candidate_count)[:-1]])
        self.candidates = np.zeros((len(which), 8))
        self.candidates[:, 0], self.candidates[:, 1], self.candidates[:, 2] = lo, hi, lo
        self.candidates[:, 6], self.candidates[:, 7] = search.shape.interval_spans(lo, hi)
        interval = np.flatnonzero(hi > lo)
        self.candidates[interval, 2], self.candidates[interval, 3:6] = self._first_order(
            search, which[interval], 0.5 * (lo[interval] + hi[interval]), lo[interval], hi[interval])

    def locate(self, q):
        """(N,) the voxel of each query q (N, 3) in the grid's flat order, −1 outside it."""
        ijk = np.floor((q - self.origin) / self.size)
        inside = np.all((ijk >= 0) & (ijk < self.dims), axis=1)
        ijk = ijk.astype(np.int64)
        flat = (ijk[:, 0] * self.dims[1] + ijk[:, 1]) * self.dims[2] + ijk[:, 2]
        return np.where(inside, flat, -1)


class _RuledShape:
    """What every search on one ruled surface shares, whatever its queries (built once per
    surface, see :func:`_ruled_shape`): the curves' span coefficients, the C⁰ breaks, the
    cells of the bounds (4 and 16 times finer ones on first use) and the voxel grid
    (:class:`_Voxels`, on first use). Arguments as :class:`RuledClosest`'s."""

    def __init__(self, cv, knots_t, knots, degree: int):
        self.kv = _prepare(knots, degree)
        kt = _prepare(knots_t, 1)
        self.tlo, self.tspan = kt.lo, kt.hi - kt.lo
        self.vlo, self.vhi = self.kv.lo, self.kv.hi
        self.p = int(degree)
        pts = np.concatenate([cv[..., 0, :, :], cv[..., 1, :, :]], axis=-1)     # (n, 6)
        n_cv = pts.shape[-2]
        # Power coefficients of A and B on every span: (6, S, p+1).
        sp = _span_polys(self.kv)
        self.span_breaks, self.inv_h, self.n_span = sp.breaks, sp.inv_h, len(sp.inv_h)
        to_power = np.zeros((self.n_span, self.p + 1, n_cv))
        for k in range(self.n_span):
            to_power[k, :, sp.first[k]:sp.first[k] + self.p + 1] = sp.coeff[k]
        planes = np.ascontiguousarray(pts.T)                                   # (6, n)
        self.table = (planes @ to_power.reshape(-1, n_cv).T).reshape(6, -1, self.p + 1)
        self.derived = self._derived_table() if self.n_span * (self.p + 1) <= _ONE_HOT_COLUMNS else None
        self.scale = float(np.abs(cv).max(initial=0.0))
        self.on_surface2 = on_surface_tolerance2(cv)
        # The curves are only C⁰ at a knot of multiplicity >= p (every break of a polyline).
        k = np.asarray(knots, dtype=np.float64)
        inner = self.span_breaks[1:-1]
        self.kinks = inner[np.count_nonzero(k[None, :] == inner[:, None], axis=1) >= self.p]
        self.knots, self.planes = np.array(knots, dtype=np.float64), planes
        self.lo, self.hi = cv.reshape(-1, 3).min(axis=0), cv.reshape(-1, 3).max(axis=0)
        self.cv, self.knots_t = np.array(cv, dtype=np.float64), np.array(knots_t, dtype=np.float64)
        # The cells of the bounds: each span cut into 8 (a linear span is flat: whole); for the
        # queries those leave open, 4 and 16 times finer ones (built on first use).
        self.cells = self._level(8 if self.p > 1 else 1)
        self._finer = {}
        self._voxels = None

    def _derived_table(self):
        """(18, S·(p+1)) the power coefficients in each span's local x of A, A', A'', D, D', D''
        (rows, 3 each; derivatives in v), span after span (columns): their values at v are this
        times the column of x's powers in v's span (see :meth:`RuledClosest.evaluate`)."""
        p, inv_h = self.p, self.inv_h[:, None]
        val = self.table.copy()                                                  # (6, S, p+1): A, B
        val[3:] -= val[:3]                                                       # A, D
        k = np.arange(1, p + 1, dtype=np.float64)
        d1 = np.zeros_like(val)
        d1[..., :p] = val[..., 1:] * k * inv_h
        d2 = np.zeros_like(val)
        d2[..., :p] = d1[..., 1:] * k * inv_h
        return np.concatenate([val[:3], d1[:3], d2[:3], val[3:], d1[3:], d2[3:]]).reshape(18, -1)

    def interval_spans(self, lo, hi):
        """(first, last) (n,) int each: the spans of intervals [lo, hi] (n,) each, from the inside
        at their ends (an end on a break belongs to the span inside the interval)."""
        return tuple(np.clip(np.searchsorted(self.span_breaks, x, side=side) - 1, 0, self.n_span - 1)
                     for x, side in ((lo, "right"), (hi, "left")))

    def finer(self, times: int) -> _Cells | None:
        """The cells ``times`` finer than :attr:`cells` (None for a polyline: it has no finer)."""
        if self.p == 1:
            return None
        if times not in self._finer:
            self._finer[times] = self._level(8 * times)
        return self._finer[times]

    def _level(self, pieces: int) -> _Cells:
        """The cells of each span cut into ``pieces``, with their bounds."""
        breaks = _sample_params(self.knots, self.p, pieces)
        m = _bezier_rows(self.kv, pieces)                                      # (C(p+1), n)
        nets = np.moveaxis((self.planes @ m.T).reshape(6, len(breaks) - 1, self.p + 1), 0, -1)
        return _Cells(nets, breaks, self.p, self.kinks)

    def voxels(self, queries: int) -> _Voxels | None:
        """The voxel grid for a batch of at least ``_GRID_QUERIES`` queries (it pays for itself
        within such a batch; built for the first one, then kept); None for a smaller
        batch, whether or not the grid exists. The grid's route and the cell search's agree only
        to the Newton tolerance, so which one a query takes depends on its own batch alone,
        never on what the process solved before (the same inputs give the same bits)."""
        if queries < _GRID_QUERIES:
            return None
        if self._voxels is None:
            self._voxels = _Voxels(self)
        return self._voxels


@lru_cache(maxsize=32)
def _ruled_shape_cached(cv_bytes: bytes, n: int, kt_bytes: bytes, k_bytes: bytes, degree: int) -> _RuledShape:
    cv = np.frombuffer(cv_bytes, dtype=np.float64).reshape(2, n, 3)
    return _RuledShape(cv, np.frombuffer(kt_bytes, dtype=np.float64), np.frombuffer(k_bytes, dtype=np.float64),
                       degree)


def _ruled_shape(cv, knots_t, knots, degree: int) -> _RuledShape:
    """The :class:`_RuledShape` of a surface, cached by its content (CVs, knots, degree): a
    constant surface evaluated chunk after chunk, or graph after graph, builds it once."""
    def raw(x):
        return np.ascontiguousarray(x, dtype=np.float64).tobytes()
    return _ruled_shape_cached(raw(cv), np.shape(cv)[-2], raw(knots_t), raw(knots), int(degree))


class RuledClosest:
    """Closest-point search of N queries ``q`` (N, 3) on one ruled surface.

    ``cv`` (2, n, 3) with the linear direction first; ``knots_t``/``knots`` and ``degree`` the linear and curved directions'
    Maya knots, the curved one's degree. Parameters: t in the linear direction's domain,
    v in the curved one's. The surface's share (:class:`_RuledShape`) comes from a cache.
    """

    def __init__(self, cv, q, knots_t, knots, degree: int, iterations: int = 30):
        self.shape = shape = _ruled_shape(cv, knots_t, knots, degree)
        self.q = q
        self.qt = np.ascontiguousarray(q.T)                                    # (3, N)
        self.iterations = iterations
        self.kv, self.tlo, self.tspan, self.vlo, self.vhi, self.p = (
            shape.kv, shape.tlo, shape.tspan, shape.vlo, shape.vhi, shape.p)
        self.span_breaks, self.inv_h, self.n_span, self.table = shape.span_breaks, shape.inv_h, shape.n_span, shape.table
        self.on_surface2, self.kinks, self.cells = shape.on_surface2, shape.kinks, shape.cells
        # Roundoff of |q|² − 2q·m + |m|² (m in the CVs' hull), and what it adds to a distance
        # bound from above: |q − m| <= low + pad for the lower bound ``low`` of _mid_distance.
        scale2 = float(np.einsum("nd,nd->n", q, q).max(initial=0.0)) + 3.0 * shape.scale ** 2
        self.slack2 = 1e-12 * scale2
        self.pad = np.sqrt(2.0 * self.slack2) + 1e-12
        self._mids = None

    def finer(self, times: int) -> _Cells | None:
        """The cells ``times`` finer than :attr:`cells` (None for a polyline: it has no finer)."""
        return self.shape.finer(times)

    # ---- evaluation
    def evaluate(self, v, at=None, spans=None):
        """A, A', A'', D, D', D'' (each (3, n)) at clamped v (n,): with few spans one product of
        :attr:`_RuledShape.derived` and x's powers (zero outside v's span), else Horner on each
        parameter's span coefficients; or, given ``at`` = (level, cells (n,)) and v those
        cells' middles, gathered from the values there (computed once per level). ``spans`` =
        (first, last) (n,) each: the spans to take v's from (on a break, the side of an interval
        ending there: the derivatives jump at a C⁰ one)."""
        if at is not None:
            level, cells = at
            if level.mid_values is None:
                level.mid_values = np.concatenate(self.evaluate(level.mids))           # (18, C)
            return tuple(np.take(level.mid_values, cells, axis=1).reshape(6, 3, -1))
        span = np.searchsorted(self.span_breaks, v, side="right") - 1
        np.clip(span, 0, self.n_span - 1, out=span)
        if spans is not None:
            span = np.minimum(np.maximum(span, spans[0]), spans[1])
        inv_h = self.inv_h[span]
        x = (v - self.span_breaks[span]) * inv_h
        derived = self.shape.derived
        if derived is not None:         # few spans: x's powers in their span's column block, one product
            n = len(v)
            powers = np.zeros((derived.shape[1], n))
            flat = powers.reshape(-1)
            at = span * ((self.p + 1) * n) + np.arange(n)
            flat[at] = 1.0
            xk = x
            for k in range(1, self.p + 1):
                flat[at + k * n] = xk
                if k < self.p:
                    xk = xk * x
            return tuple((derived @ powers).reshape(6, 3, n))
        coef = np.take(self.table, span, axis=1)                               # (6, n, p+1)
        val = coef[:, :, self.p].copy()
        d1 = np.zeros_like(val)
        d2 = np.zeros_like(val)
        for k in range(self.p - 1, -1, -1):
            d2 = d2 * x + d1
            d1 = d1 * x + val
            val = val * x + coef[:, :, k]
        d1 *= inv_h
        d2 *= 2.0 * inv_h * inv_h
        a, a1, a2 = val[:3], d1[:3], d2[:3]
        return a, a1, a2, val[3:] - a, d1[3:] - a1, d2[3:] - a2

    # Rows of a Newton state (K, n): one array, so that keeping some rows is one gather.
    _V, _T, _F, _DD, _B, _G, _H, _SVSV = range(8)
    _R, _D, _D1, _SV, _SVV = (slice(8 + 3 * i, 11 + 3 * i) for i in range(5))
    _ROWS = 23

    def _state(self, rows, v, at=None, qt=None, spans=None):
        """What a Newton step needs at v (n,), as (K, n) rows (see ``_V`` …): t the closest
        linear parameter in [0, 1], F = |r|², r = S − q, g = F'/2, h = F''/2 (where t is interior
        the Schur complement c − b²/a, c = |S_v|² + S_vv·r, b = D·S_v + D_v·r, a = |D|²; else c),
        and the partials D = S_t, D_v, S_v, S_vv. ``qt`` (3, n): the queries ``rows`` (their
        columns of :attr:`qt`) when the caller has them at hand; ``spans`` as :meth:`evaluate`'s."""
        a, a1, a2, d, d1, d2 = self.evaluate(v, at, spans)
        out = np.empty((self._ROWS, len(v)))
        out[self._V] = v
        w = (np.take(self.qt, rows, axis=1) if qt is None else qt) - a
        dd = components_dot(d, d)
        live = dd > 1e-300
        dd_safe = np.where(live, dd, 1.0)
        t = np.clip(components_dot(w, d) / dd_safe, 0.0, 1.0)
        t[~live] = 0.0
        r = out[self._R]
        np.subtract(t * d, w, out=r)                                           # S − q
        sv, svv = out[self._SV], out[self._SVV]
        np.add(a1, t * d1, out=sv)
        np.add(a2, t * d2, out=svv)
        out[self._D], out[self._D1] = d, d1
        svsv = components_dot(sv, sv)
        b = np.where(live & (t > 0.0) & (t < 1.0), components_dot(d, sv) + components_dot(d1, r), 0.0)
        out[self._T], out[self._DD], out[self._B], out[self._SVSV] = t, dd_safe, b, svsv
        out[self._G] = components_dot(sv, r)
        out[self._H] = svsv + components_dot(svv, r) - b * b / dd_safe
        out[self._F] = components_dot(r, r)
        return out

    # ---- Newton
    def newton(self, rows, v0, bounds=None, at=None):
        """1-D Newton on F from v0 (n,) for query rows ``rows`` (rows may repeat), v kept in the
        domain or, given ``bounds`` = (lo, hi) (n,) each, in each row's interval; ``at`` =
        (level, cells (n,)) says v0 are those cells' middles (their values are at hand).

        Returns (t (n,) in [0, 1], v (n,), pos (n, 3), F = dist² (n,), converged (n,) bool,
        S_t (n, 3) = D, S_v (n, 3)): steps that would increase F are halved; a step below
        1e-6 of the domain is taken on the second-order Taylor expansion at hand (a point and
        partials off by ~step³ and ~step²)."""
        span = self.vhi - self.vlo
        tol, taylor = 1e-9 * span, 1e-6 * span
        lo, hi = (self.vlo, self.vhi) if bounds is None else bounds

        def clip(x, at):                # x within rows ``at``'s interval
            return np.clip(x, lo, hi) if bounds is None else np.clip(x, lo[at], hi[at])

        V, T, F, DD, B, G, H, SVSV = self._V, self._T, self._F, self._DD, self._B, self._G, self._H, self._SVSV
        R, D, D1, SV, SVV = self._R, self._D, self._D1, self._SV, self._SVV
        s = self._state(rows, clip(np.asarray(v0, dtype=np.float64), slice(None)), at)
        out = s.copy()                                                         # (K, n) final states
        converged = s[F] <= self.on_surface2
        active = np.flatnonzero(~converged)
        if len(active) < len(rows):
            s = np.take(s, active, axis=1)
        for _ in range(self.iterations):
            if not len(active):
                break
            g, h = s[G], s[H]
            curved = h > 0.0
            step = np.where(curved, g / np.where(curved, h, 1.0), g / np.maximum(s[SVSV], 1e-300))
            small = curved & (np.abs(step) <= taylor)
            if np.any(small):
                k = np.flatnonzero(small)
                sk = s if len(k) == len(active) else np.take(s, k, axis=1)
                dv = clip(sk[V] - step[k], active[k]) - sk[V]
                dt = np.clip(sk[T] - sk[B] * dv / sk[DD], 0.0, 1.0) - sk[T]
                d, d1, sv, svv = sk[D], sk[D1], sk[SV], sk[SVV]
                res = sk[R] + d * dt + sv * dv + 0.5 * svv * dv * dv + d1 * dt * dv
                f = components_dot(res, res)
                take = f <= sk[F] + 1e-13 * (1.0 + sk[F])
                new = sk[:, take]
                new[V] += dv[take]
                new[T] += dt[take]
                new[F] = f[take]
                new[R] = res[:, take]
                new[D] = (d + d1 * dv)[:, take]
                new[SV] = (sv + svv * dv + d1 * dt)[:, take]
                out[:, active[k[take]]] = new
                out[:, active[k[~take]]] = sk[:, ~take]                  # (converged where they are)
                converged[active[k]] = True
                if len(k) == len(active):
                    active = active[:0]
                    break
                keep = np.flatnonzero(~small)
                active, s, step = active[keep], np.take(s, keep, axis=1), step[keep]
            # line search: the full step, halved where it does not lower F
            trying = np.arange(len(active))
            new = None
            for _halving in range(40):
                cand = clip(s[V, trying] - step[trying], active[trying])
                c = self._state(rows[active[trying]], cand)
                better = c[F] <= s[F, trying] + 1e-13 * (1.0 + s[F, trying])
                if new is None and better.all():
                    new, trying = c, trying[:0]
                    break
                if new is None:
                    new = s.copy()
                new[:, trying[better]] = c[:, better]
                trying = trying[~better]
                if not len(trying):
                    break
                step[trying] *= 0.5
            done = (np.abs(new[V] - s[V]) <= tol) | (new[F] <= self.on_surface2)
            done[trying] = True                                  # no lower F along the step: stuck
            if np.any(done):
                out[:, active[done]] = new[:, done]
                converged[active[done]] = True
                keep = np.flatnonzero(~done)
                active, s = active[keep], np.take(new, keep, axis=1)
            else:
                s = new
        if len(active):
            out[:, active] = s
        pos = out[R] + np.take(self.qt, rows, axis=1)
        return out[T], out[V], pos.T, out[F], converged, out[D].T, out[SV].T

    def settle(self, rows, v0, lo, hi, spans=None, at=None):
        """Newton for queries ``rows`` whose F is convex on their intervals [lo, hi] (n,) each,
        which hold their global minima (a settled voxel's run): from v0 (n,), every step kept
        inside the bracket [lo, hi] that F' narrows (a step that leaves it goes to the bracket's
        end where F' was not seen yet, else halfway there), so no line search; a step below
        1e-6 of the domain (1e-7 within 1e-5 of the coordinate scale from the surface) is taken on
        the second-order Taylor expansion as in :meth:`newton`. Until half the rows are done
        the done ones wait where they are (evaluated again: cheaper than copying the others
        out). ``spans``: [lo, hi]'s first and last spans if at hand (see
        :meth:`_RuledShape.interval_spans`); ``at`` = (level, cells (n,)): v0 are those cells'
        middles, inside [lo, hi] (their values are at hand, as in :meth:`newton`). Returns as
        :meth:`newton` (``converged`` False where 30 steps did not do)."""
        span = self.vhi - self.vlo
        # (next to the surface the Taylor step's t, linear in dv, errs by ~dv² relative to a
        # distance near 0: there only steps below 1e-7 of the domain)
        tol, taylor, taylor_on = 1e-9 * span, 1e-6 * span, 1e-7 * span
        near2 = self.on_surface2 * 1e12
        n = len(rows)
        out = None                                  # (t, v, F, r, D, S_v) of every row, once some settle
        converged = np.zeros(n, dtype=bool)
        active = np.arange(n)
        q_all = qt = np.take(self.qt, rows, axis=1)
        lo, hi = np.array(lo, dtype=np.float64), np.array(hi, dtype=np.float64)
        v = np.clip(v0, lo, hi)
        # the spans of [lo, hi]: at its ends F' is the one-sided derivative from inside
        if spans is None:
            spans = self.shape.interval_spans(lo, hi)
        spans_all = spans
        lo_seen = np.zeros(n, dtype=bool)            # whether lo / hi are points F' was seen at
        hi_seen = np.zeros(n, dtype=bool)
        last_it = self.iterations - 1
        for it in range(self.iterations):
            s = self._state(None, v, at if it == 0 else None, qt=qt, spans=spans)
            g, h = s[self._G], s[self._H]
            # the bracket: F' > 0 puts the minimum left of v, F' < 0 right of it
            right, left = g > 0.0, g < 0.0
            np.copyto(hi, v, where=right)
            lo_seen |= left
            np.copyto(lo, v, where=left)
            hi_seen |= right
            cand = v - g / np.where(h > 0.0, h, np.inf)
            # (a stationary point: no step; also where Newton's step rounds to nothing, e.g. F
            # quadratic on a polyline's span, when v itself just became the bracket's end)
            flat = (g == 0.0) | ((cand == v) & (h > 0.0))
            inside = (cand > lo) & (cand < hi) & (h > 0.0)
            if not inside.all():        # out of the bracket: onto an end F' was not seen at, else halfway
                end = np.where(right, lo, hi)
                seen = np.where(right, lo_seen, hi_seen)
                cand = np.where(inside, cand, np.where(seen, 0.5 * (v + end), end))
            if flat.any():
                cand = np.where(flat, v, cand)
                inside |= flat
            dv = cand - v
            on = s[self._F] <= self.on_surface2
            small = np.abs(dv) <= np.where(inside, np.where(s[self._F] > near2, taylor, taylor_on), tol)
            small |= on
            if len(active) == n and 2 * np.count_nonzero(small) < n and it < last_it:    # few settle yet: wait
                v = np.where(small, v, cand) if small.any() else cand     # where they are (no copies)
                continue
            if on.any():
                dv = np.where(on, 0.0, dv)
            every = small.all()
            if out is None and len(active) == n:     # every row's result from here (the rest redone)
                out = list(self._taylor(s, np.where(small, dv, 0.0) if not every else dv))
            else:
                if out is None:
                    out = [np.empty(n), np.empty(n), np.empty(n), np.empty((3, n)), np.empty((3, n)),
                           np.empty((3, n))]
                k = slice(None) if every else np.flatnonzero(small)
                self._scatter(out, active[k], self._taylor(s if every else np.take(s, k, axis=1), dv[k]))
            if len(active) == n:
                converged |= small
            else:
                converged[active[small]] = True
            if every:
                active = active[:0]
                break
            keep = np.flatnonzero(~small)
            active, v, lo, hi, lo_seen, hi_seen, qt = (
                active[keep], cand[keep], lo[keep], hi[keep], lo_seen[keep], hi_seen[keep], np.take(qt, keep, axis=1))
            spans = (spans[0][keep], spans[1][keep])
        if len(active):                          # (not converged: the last point as it is)
            last = self._taylor(self._state(None, v, qt=qt, spans=spans), np.zeros(len(active)))
            if out is None:
                out = list(last)
            else:
                self._scatter(out, active, last)
        # a result on a C⁰ break where its interval ends: the partials of the span after it, as
        # everywhere else (the bracket wanted the one-sided derivative from inside)
        # (v's span is past the interval's last one: v at or after that span's end, before the domain's)
        moved = np.flatnonzero((out[1] >= self.span_breaks[spans_all[1] + 1]) & (out[1] < self.span_breaks[-1]))
        if len(moved):
            self._scatter(out, moved, self._taylor(self._state(rows[moved], out[1][moved]), np.zeros(len(moved))))
        t, v, f, res, d, sv = out
        pos = res + q_all
        return t, v, pos.T, f, converged, d.T, sv.T

    @staticmethod
    def _scatter(out, at, part):
        """Put the results ``part`` (t, v, F, r, D, S_v) of rows ``at`` into ``out`` (all rows)."""
        for x, y in zip(out, part):
            x[..., at] = y

    def _taylor(self, s, dv):
        """The state ``s`` (K, n) moved by dv (n,) on its second-order Taylor expansion (t
        following as its closed form's linearization, clamped): (t, v, F, r, D, S_v); rows where
        that does not lower F stay where they are."""
        T, B, DD, F = s[self._T], s[self._B], s[self._DD], s[self._F]
        r, d, d1, sv, svv = s[self._R], s[self._D], s[self._D1], s[self._SV], s[self._SVV]
        dt = np.clip(T - B * dv / DD, 0.0, 1.0) - T
        res = r + d * dt + sv * dv + 0.5 * svv * dv * dv + d1 * (dt * dv)
        f = components_dot(res, res)
        stay = f > F + 1e-13 * (1.0 + F)
        if stay.any():
            dv, dt = np.where(stay, 0.0, dv), np.where(stay, 0.0, dt)
            res, f = np.where(stay, r, res), np.where(stay, F, f)
        return T + dt, s[self._V] + dv, f, res, d + d1 * dv, sv + svv * dv + d1 * dt

    # ---- the certificate
    def _mid_distance(self, rows, level=None):
        """(n, C) lower bounds on the distance from queries ``rows`` to the mid segment of each
        cell of ``level`` (default: the coarse cells), roundoff allowed for. Cached for all rows
        on the coarse cells (the start and the certificate both ask). (In blocks of rows whose
        (rows, C) temporaries stay in cache.)"""
        everyone = level is None and len(rows) == len(self.q)
        if everyone and self._mids is not None:
            return self._mids
        level = self.cells if level is None else level
        q = self.q[rows]
        am, bm = level.a_mid, level.b_mid                                      # (C, 3)
        dm = bm - am
        aa, adm, dd = (np.einsum("cd,cd->c", x, y) for x, y in ((am, am), (am, dm), (dm, dm)))
        dd_safe = np.maximum(dd, 1e-300)
        out = np.empty((len(q), len(am)))
        block = max(1, _BLOCK // max(len(am), 1))
        for first in range(0, len(q), block):
            qb = q[first:first + block]
            wd = qb @ dm.T
            wd -= adm                                                          # (q − A)·D, (b, C)
            d2 = out[first:first + block]
            np.matmul(qb, am.T, out=d2)                                        # |q − A|² (below)
            d2 *= -2.0
            d2 += np.einsum("nd,nd->n", qb, qb)[:, None]
            d2 += aa
            t = wd / dd_safe
            np.clip(t, 0.0, 1.0, out=t)
            # |w − tD|² = |w|² − t(2 w·D − t|D|²), less the cancellation's roundoff (all in place)
            wd *= 2.0
            np.subtract(wd, t * dd, out=wd)
            wd *= t
            d2 -= wd
            d2 -= self.slack2
            np.sqrt(np.maximum(d2, 0.0, out=d2), out=d2)
        if everyone:
            self._mids = out
        return out

    def _curvature_floor(self, level, rows, cells, low):
        """(P,) lower bound on F''/2 over the cell for (query row, cell) pairs (−inf where |D| may
        vanish), sharper than the reach: S_vv·r >= κ − M_vv·ρ in c, with r = (S − M(t)) +
        (M(t) − q), M(t) the mid segment and |S − M(t)| <= ρ; κ the least Bernstein coefficient
        (in t, over the S_vv net i) of [(1−t)A''_i + tB''_i]·[(1−t)(A_mid − q) + t(B_mid − q)],
        exact in q. ``low`` (P,) is the lower bound on |q − mid segment|."""
        cl = level
        q = self.q[rows]
        ea, eb = cl.a_mid[cells] - q, cl.b_mid[cells] - q                       # (P, 3)
        a2, b2 = cl.a2[cells], cl.b2[cells]                                     # (P, p−1, 3)
        if a2.shape[1]:
            kappa = np.minimum(np.minimum(np.einsum("pid,pd->pi", a2, ea), np.einsum("pid,pd->pi", b2, eb)),
                               0.5 * (np.einsum("pid,pd->pi", a2, eb) + np.einsum("pid,pd->pi", b2, ea))).min(axis=1)
        else:
            kappa = np.zeros(len(rows))
        rho = cl.rho[cells]
        big_r = low * (1.0 + 1e-12) + self.pad + rho                         # |r| on the cell, from above
        curv = cl.sigma[cells] + kappa - cl.m_vv[cells] * rho
        collapsed = cl.collapsed[cells]
        alpha = cl.alpha[cells]
        ok = (alpha > 1e-150) | collapsed
        bmax = np.where(collapsed, 0.0, cl.beta[cells] + cl.m_dv[cells] * big_r)
        schur = bmax * bmax / np.where(ok & ~collapsed, alpha, 1.0)
        floor = curv - schur * (1.0 + 1e-9) - 1e-12 * (1.0 + np.abs(curv))    # roundoff allowance
        return np.where(ok, floor, -np.inf)

    def _slope_ranges(self, level, rows, half):
        """(n, C), (n, C) bounds on F'/2 = S_v·(S − q) over each cell of ``level``, for every t in
        [0, 1] and every query within ``half`` of the queries m of ``rows``: S_v·(M(t) − m) (M(t)
        the mid segment) is a Bernstein polynomial in (t, v) whose coefficients (over the S_v net
        i) are A'_i·(A_mid − m), B'_i·(B_mid − m) and [A'_i·(B_mid − m) + B'_i·(A_mid − m)]/2 (affine
        in m: one product per cell); the rest is within |S_v|·(ρ + half) (|S − M(t)| <= ρ), the
        roundoff (~1e-16·|S_v|·|m|) within |S_v|·pad. (A loop over cells: one product over all
        cells at once measured slower, memory-bound.)"""
        qt = np.take(self.qt, rows, axis=1)
        a1, b1, am, bm = level.a1, level.b1, level.a_mid[:, None, :], level.b_mid[:, None, :]
        const = np.concatenate([np.sum(a1 * am, -1), np.sum(b1 * bm, -1),
                                0.5 * (np.sum(a1 * bm, -1) + np.sum(b1 * am, -1))], axis=1)    # (C, 3p)
        nets = np.concatenate([a1, b1, 0.5 * (a1 + b1)], axis=1)                                 # (C, 3p, 3)
        slack = level.m_v * (level.rho + half + self.pad) * (1.0 + 1e-9)
        lo, hi = np.empty((len(slack), len(rows))), np.empty((len(slack), len(rows)))
        for c in range(len(slack)):
            coef = const[c][:, None] - nets[c] @ qt                                               # (3p, n)
            lo[c], hi[c] = coef.min(axis=0) - slack[c], coef.max(axis=0) + slack[c]
        return lo.T, hi.T

    @staticmethod
    def _cell_of(level, v):
        """(n,) the cell of ``level`` holding each v (the right one on a break)."""
        b = level.breaks
        return np.minimum(np.maximum(np.searchsorted(b, v, side="right") - 1, 0), len(b) - 2)

    def certify(self, rows, v, f, converged, low=None):
        """(n,) bool: the results (v, F = dist²) of queries ``rows`` are global minima (see the
        module docstring); on-surface results (F ~ 0) always are. ``low`` (n, C): the rows' mid
        distances' bounds (:meth:`_mid_distance`) if at hand."""
        ok = f <= self.on_surface2
        check = np.flatnonzero(converged & ~ok)
        if not len(check):
            return ok
        r = rows[check]
        if low is None:
            low = self._mid_distance(rows) if len(rows) == len(self.q) else self._mid_distance(r)
        if len(check) < len(low):
            low = low[check]
        rho, reach = self.cells.rho, self.cells.reach                         # (C,)
        dist = np.sqrt(f[check])
        # near: the cell's lower bound |q − mid| − ρ comes below the result; convex: the
        # residual bound |q − mid| + ρ (+ roundoff) stays below the cell's reach
        near = low < (dist * (1.0 + 1e-12) + 1e-12)[:, None] + rho
        near[np.arange(len(check)), self._cell_of(self.cells, v[check])] = True
        bad = low * (1.0 + 1e-12) >= reach - rho - self.pad                    # (residual bound >= reach)
        bad &= near
        if np.any(bad):
            k, c = np.nonzero(bad)
            sure = self._curvature_floor(self.cells, r[k], c, low[k, c]) > 0.0
            bad[k[sure], c[sure]] = False
        good = ~bad.any(axis=1)
        # the near cells must be one run of cells (it holds the result's) inside one C¹ piece
        c = near.shape[1]
        first = np.argmax(near, axis=1)
        last = c - 1 - np.argmax(near[:, ::-1], axis=1)
        piece = self.cells.piece
        good &= (np.count_nonzero(near, axis=1) == last - first + 1) & (piece[first] == piece[last])
        ok[check] = good
        return ok

    # ---- searches
    def global_search(self, rows):
        """The global minimum for queries ``rows``: (t, v, pos, F, certified, S_t, S_v) as
        :meth:`newton`. A query in a settled voxel (:class:`_Voxels`) gets Newton kept inside
        its voxel's run of cells, from the voxel's start; one in a voxel with candidates gets it
        inside each candidate (the nearest kept), in the same :meth:`settle`; the others (and any
        that does not converge) :meth:`cell_search_all`."""
        vox = self.shape.voxels(len(rows))
        if vox is None:
            return self.cell_search_all(rows)
        q = self.q[rows]
        where = vox.locate(q)
        run = vox.runs[where]                                                  # (n, 8), NaN: not settled
        open_ = np.isnan(run[:, 0])
        at = pair = np.empty(0, dtype=np.int64)
        if open_.any():              # (settle takes them too, held at one point: one evaluation, no copies)
            run[open_] = (self.vlo, self.vlo, self.vlo, 0.0, 0.0, 0.0, 0.0, 0.0)
            at, pair, first, which = self._candidate_pairs(vox, np.flatnonzero(open_), where)
        n = len(rows)
        if len(pair):                # (and one row per candidate of an open row's voxel)
            cand = vox.candidates[which]
            run = np.concatenate([run, cand])
            q = np.concatenate([q, q[at][pair]])
            rows = np.concatenate([rows, rows[at][pair]])
        start = run[:, 2] + np.einsum("nd,nd->n", run[:, 3:6], q)
        spans = run[:, 6].astype(np.int64), run[:, 7].astype(np.int64)
        out = self.settle(rows, start, run[:, 0], run[:, 1], spans)
        if len(pair):
            sub = [x[n:] for x in out]
            out = [x[:n] for x in out]
            best = np.lexsort((sub[3], pair))[first]                          # each row's nearest pair
            for x, y in zip(out, sub):
                x[at] = y[best]
            out[4][at] = np.logical_and.reduceat(sub[4], first)
        left = open_
        left[at] = False                                                       # (open, without candidates)
        hard = np.flatnonzero(left | ~out[4])
        if len(hard):
            for x, y in zip(out, self.cell_search_all(rows[hard])):
                x[hard] = y
        return tuple(out)

    @staticmethod
    def _candidate_pairs(vox, open_rows, where):
        """The rows of ``open_rows`` whose voxels (of ``where``, all rows) have candidates (see
        :meth:`_Voxels._candidates`): (at (m,) those rows, pair (P,) each pair's index in ``at``,
        first (m,) each row's first pair, which (P,) each pair's row of ``vox.candidates``)."""
        count = vox.candidate_count[where[open_rows]]
        some = count > 0
        at, count = open_rows[some], count[some]
        pair = np.repeat(np.arange(len(at)), count)
        first = np.cumsum(count) - count
        which = vox.candidate_first[where[at]][pair] + np.arange(len(pair)) - first[pair]
        return at, pair, first, which

    def cell_search_all(self, rows):
        """The global minimum for queries ``rows`` without the voxel grid: where the coarse cells
        that may hold it (:meth:`_convex_runs`) form a run on which F is convex, Newton kept
        inside that run (:meth:`settle`, no certificate after it); elsewhere (and where that
        does not converge) Newton from the middle of the cell whose mid segment comes nearest,
        then the certificate and the cell searches. Returns as :meth:`global_search`."""
        low = self._mid_distance(rows)
        best = np.argmin(low, axis=1)
        first, last, run = self._convex_runs(rows, low)
        k = np.flatnonzero(run)
        if len(k) == len(rows):
            out = list(self.settle(rows, self.cells.mids[best], self.cells.breaks[first],
                                   self.cells.breaks[last + 1], at=(self.cells, best)))
        elif not len(k):
            return self._descend_and_certify(rows, best, low)
        else:
            out = [np.empty(len(rows)), np.empty(len(rows)), np.empty((len(rows), 3)), np.empty(len(rows)),
                   np.zeros(len(rows), dtype=bool), np.empty((len(rows), 3)), np.empty((len(rows), 3))]
            for x, y in zip(out, self.settle(rows[k], self.cells.mids[best[k]], self.cells.breaks[first[k]],
                                             self.cells.breaks[last[k] + 1], at=(self.cells, best[k]))):
                x[k] = y
        rest = np.flatnonzero(~out[4])                 # (not in a convex run, or not converged)
        if len(rest):
            for x, y in zip(out, self._descend_and_certify(rows[rest], best[rest], low[rest])):
                x[rest] = y
        return tuple(out)

    def _convex_runs(self, rows, low):
        """The runs of coarse cells that hold the closest points of queries ``rows``, given their
        mid distances' lower bounds ``low`` (n, C) (:meth:`_mid_distance`): (first, last (n,)
        the runs' cells, convex (n,) bool). Every cell whose bound ``low − ρ`` comes below the
        nearest mid segment's distance (a ruling of the surface: an upper bound, + pad) may hold
        the closest point; ``convex`` where those cells, with the ones between, lie in one C¹
        piece and F is convex on each for the query by the residual bound (the reach test of
        :meth:`certify`; the curvature floor, ~0.3 µs per cell, is left to the certificate, on
        its sharper set of cells), so that the minimum of F over the run is global."""
        cells = self.cells
        upper = low.min(axis=1) + self.pad
        near = low - cells.rho < upper[:, None]
        c = near.shape[1]
        first = np.argmax(near, axis=1)
        last = c - 1 - np.argmax(near[:, ::-1], axis=1)
        convex = cells.piece[first] == cells.piece[last]
        k = np.flatnonzero(convex)
        if len(k):
            length = last[k] - first[k] + 1
            start = np.cumsum(length) - length
            pair = np.repeat(np.arange(len(k)), length)                          # (P,) into k
            cell = first[k][pair] + np.arange(len(pair)) - start[pair]
            ok = low[k[pair], cell] * (1.0 + 1e-12) + self.pad + cells.rho[cell] < cells.reach[cell]
            convex[k] = np.logical_and.reduceat(ok, start)
        return first, last, convex

    def _descend_and_certify(self, rows, best, low):
        """Newton from the middles of cells ``best`` (n,) for queries ``rows``, then the
        certificate (``low`` (n, C) their mid distances' bounds) and, for what it leaves open,
        the cell searches, coarse to fine. Returns as :meth:`global_search`."""
        out = self.newton(rows, self.cells.mids[best], at=(self.cells, best))
        out = list(out[:4]) + [self.certify(rows, out[1], out[3], out[4], low)] + list(out[5:])
        for times in (1, 4, 16):                       # the cell searches, coarse to fine
            redo = np.flatnonzero(~out[4])
            level = self.cells if times == 1 else self.finer(times)
            if not len(redo) or level is None:
                break
            sub = self.cell_search(level, rows[redo], out[1][redo], out[3][redo])
            better = sub[3] < out[3][redo]
            for k in (0, 1, 2, 3, 5, 6):
                out[k][redo[better]] = sub[k][better]
            out[4][redo] = sub[4]
        return tuple(out)

    def cell_search(self, level, rows, v, f):
        """For queries ``rows`` whose result (v, F = dist² ``f``) the certificate left open: the
        minimum over every cell of ``level`` that may hold a closer point, each by Newton kept
        inside the cell (:meth:`settle`'s bracket: it ends where F' changes sign from − to +, or
        at an end F' points out of). A cell's minimum is exact where F is convex on it; elsewhere
        F >= F(v*) − |m|·h² on the cell (v* that point, m < 0 the floor of F''/2,
        h its width), which rules it out when that stays above the best. Returns (t, v, pos, F,
        certified, S_t, S_v) for ``rows``, the best of the cells (``certified`` where every
        cell is settled)."""
        low = self._mid_distance(rows, level)
        near = low < (np.sqrt(f) * (1.0 + 1e-12) + 1e-12)[:, None] + level.rho
        near[np.arange(len(rows)), self._cell_of(level, v)] = True              # the result's own
        k, c = np.nonzero(near)                                                 # row by row
        lo, hi = level.breaks[c], level.breaks[c + 1]
        t, v, pos, fc, conv, s_t, s_v = self.settle(rows[k], level.mids[c], lo, hi)
        floor = self._curvature_floor(level, rows[k], c, low[k, c])
        lower = np.where(floor > 0.0, fc, fc - np.maximum(-floor, 0.0) * (hi - lo) ** 2)
        lower[~conv] = -np.inf
        order = np.lexsort((fc, k))                                             # each row's best first
        starts = np.flatnonzero(np.r_[True, k[order][1:] != k[order][:-1]])
        best = order[starts]                                                    # (n,) pair per row
        settled = (floor > 0.0) & conv | (lower >= fc[best][k] * (1.0 - 1e-12))
        certified = np.logical_and.reduceat(settled[order], starts)
        return t[best], v[best], pos[best], fc[best], certified, s_t[best], s_v[best]

    def warm_search(self, rows, v0):
        """Newton from guesses v0 (n,); the rows it does not certify get :meth:`global_search`
        (kept where closer). Returns as :meth:`global_search`."""
        out = list(self.newton(rows, v0))
        certified = self.certify(rows, out[1], out[3], out[4])
        redo = np.flatnonzero(~certified)
        if len(redo):
            sub = self.global_search(rows[redo])
            better = sub[3] < out[3][redo]
            pick = better | sub[4]                     # a certified global result always wins
            for k, x in zip((0, 1, 2, 3, 5, 6), sub[:4] + sub[5:]):
                out[k][redo[pick]] = x[pick]
            certified[redo] = sub[4]
        return tuple(out[:4]) + (certified,) + tuple(out[5:])


def solve_ruled(cv, q, knots_u, knots_v, degree_u: int, degree_v: int, direction: int, samples_per_span: int,
                iterations: int, guess=None):
    """Closest points of queries q (N, 3) on a ruled surface (``direction`` from
    :func:`ruled_direction`; ``cv`` (n_u, n_v, 3)): (u, v, pos (N, 3),
    dist² (N,), partials (2, N, 3) = S_u, S_v). ``guess`` = (u0, v0) (N,) each or None.
    The queries the 1-D certificate leaves open get the general search of
    :class:`autorig.math.nurbs_search.SurfaceSearch` (its result kept where closer)."""
    if direction == 1:                       # make the linear direction the first
        rows_cv = np.swapaxes(cv, -3, -2)
        knots_t, knots, degree = knots_v, knots_u, degree_u
    else:
        rows_cv, knots_t, knots, degree = cv, knots_u, knots_v, degree_v
    search = RuledClosest(rows_cv, q, knots_t, knots, degree)
    everyone = np.arange(len(q))
    if guess is None:
        t, w, pos, f, certified, s_t, s_w = search.global_search(everyone)
    else:
        t, w, pos, f, certified, s_t, s_w = search.warm_search(everyone, guess[1 - direction])
    lin = search.tlo + t * search.tspan
    s_t = s_t / search.tspan
    u, v = (lin, w) if direction == 0 else (w, lin)
    part = np.stack([s_t, s_w]) if direction == 0 else np.stack([s_w, s_t])
    _keep_closer_general((u, v, pos, f, part), np.flatnonzero(~certified), cv, q, knots_u, knots_v, degree_u,
                         degree_v, samples_per_span, iterations)
    return u, v, pos, f, part


def _keep_closer_general(result, rows, cv, q, knots_u, knots_v, degree_u: int, degree_v: int,
                         samples_per_span: int, iterations: int, guess=None):
    """The general search of :class:`autorig.math.nurbs_search.SurfaceSearch` (polynomial, open)
    for the queries ``rows`` of q (N, 3), its result kept where closer: ``result`` = (u, v,
    pos (N, 3), dist² (N,), partials (2, N, 3)), updated in place. ``cv`` (n_u, n_v, 3), or
    (N, n_u, n_v, 3) one frame per query. ``guess`` = (u0, v0) (N,) each: its warm search from
    there, else its global search."""
    if not len(rows):
        return
    u, v, pos, f, part = result
    every = len(rows) == len(q)                                                # (no copies then)
    pick = (lambda x: x) if every else (lambda x: x[rows])                     # noqa: E731
    general = SurfaceSearch(pick(cv) if cv.ndim == 4 else cv, None, pick(q), knots_u, knots_v, degree_u,
                              degree_v, False, False, samples_per_span, iterations)
    if guess is None:
        gu, gv, gpos, gf, gpart = general.full_search(np.arange(len(rows)))
    else:
        gu, gv, gpos, gf, gpart, _ = general.warm_search(pick(guess[0]), pick(guess[1]))
    better = gf < f[rows]
    take = rows[better]
    u[take], v[take], pos[take], f[take] = gu[better], gv[better], gpos[better], gf[better]
    part[:, take] = gpart[:, better]
