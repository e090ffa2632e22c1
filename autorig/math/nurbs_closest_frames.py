"""Closest point on an animated ruled NURBS surface (a skinned ribbon): one 1-D solve per frame.

Each query has its own frame's CVs (N, 2, n, 3). The closest linear parameter is in closed form
and the curved one comes from 1-D Newton, as in :mod:`autorig.math.nurbs_closest` (constant
surfaces), each query on its own frame (:class:`RuledFrames`). A result is settled when it is on
the surface (the general search's on-surface certificate), or when Newton converged to a local
minimum that the certificate of the constant module, on cell bounds common to all frames
(:class:`_FrameCells`), proves global: every frame's CVs lie in a box per CV, so each cell's
bounds are those of the boxes' middles widened by what moving the CVs within their boxes can
change. A cell no moving CV reaches keeps the constant surface's exact bounds, so queries
there are settled by an O(1) check per query (the cells beyond a window ruled out wholesale
by a per-cell distance, a few window cells checked per query); near the moving CVs the bounds
widen with their motion, so the queries those leave open are checked once more on every cell,
each moving cell the common bounds do not rule out with the exact bounds of the query's own
frame (its Bézier net from that frame's CVs), and those still open on cells 4 times finer.
The queries left after that go to :class:`autorig.math.nurbs_search.SurfaceSearch`, from the
same guess (its result kept where closer).
"""

from __future__ import annotations

from math import comb

import numpy as np

from autorig.math.components import components_dot
from autorig.math.nurbs import _prepare, _sample_params, _span_polys, basis_functions
from autorig.math.nurbs_closest import _Cells, _keep_closer_general, _product_weights
from autorig.math.nurbs_search import _bezier_rows, on_surface_tolerance2

__all__ = ["RuledFrames", "solve_ruled_frames"]


class RuledFrames:
    """Closest points of N queries ``q`` (N, 3), each on its own frame's ruled surface (an
    animated ribbon: skinned CVs, one set per frame): ``cv`` (N, 2, n, 3) with the linear
    direction second; ``knots`` and ``degree`` the curved direction's Maya knots and degree.

    A lean solve: 1-D Newton on F(v) with the closed-form t (as :class:`RuledClosest`), each
    row's span polynomials (its own frame's p+1 CVs against the span's basis polynomials) made
    once and kept while v stays on that span, every evaluation Horner on them. Results within
    ``on_surface2`` (squared) of their query are global minima up to roundoff (the on-surface
    certificate of the general search); with ``local`` Newton also reports the converged
    local minima off the surface, for :class:`_FrameCells` to certify.
    """

    def __init__(self, cv, q, knots, degree: int, on_surface2: float):
        self.cv = np.ascontiguousarray(cv)                                     # (N, 2, n, 3)
        n = cv.shape[-2]
        self.qt = np.ascontiguousarray(q.T)                                    # (3, N)
        self.p, self.on_surface2 = int(degree), on_surface2
        self.knots, self.kv = knots, _prepare(knots, degree)
        sp = _span_polys(self.kv)
        self.breaks, self.inv_h, self.first = sp.breaks, sp.inv_h, sp.first
        # each span's basis polynomials, spans last: (p+1 powers · p+1 CVs, S), so a row's
        # span is one column gather
        self.table = np.ascontiguousarray(sp.coeff.reshape(len(sp.inv_h), -1).T)
        # flat offsets of a span's CVs (CV j, A's then B's x, y, z) in one frame's CVs
        j, side, d = np.meshgrid(np.arange(self.p + 1), np.arange(2), np.arange(3), indexing="ij")
        self.offsets = ((side * n + j) * 3 + d).reshape(self.p + 1, 6)
        self.frame_size = 6 * n

    def span_of(self, v):
        """(m,) the span holding each v (the last one at the domain's end)."""
        span = np.searchsorted(self.breaks, v, side="right") - 1
        return np.minimum(np.maximum(span, 0), len(self.inv_h) - 1)

    def coefficients(self, rows, span):
        """(p+1 powers, 6, m): the power coefficients, in the span's local parameter, of A's
        then B's coordinates on span ``span`` (m,) of the frames of ``rows`` (None: every row,
        in order): the span's p+1 CVs (:meth:`_span_cvs`) against its basis polynomials."""
        p = self.p
        coef = np.take(self.table, span, axis=1).reshape(p + 1, p + 1, -1)    # (power, CV, m)
        return np.einsum("kjm,jcm->kcm", coef, self._span_cvs(rows, span))

    def _span_cvs(self, rows, span):
        """(p+1 CVs, 6, m) the CVs of span ``span`` (m,) (A's then B's coordinates) of the frames
        of ``rows`` (None: every row, in order): gathered (contiguous in a frame, cheaper than a
        slice per span present)."""
        start = (np.arange(len(span)) if rows is None else rows) * self.frame_size + self.first[span] * 3
        return np.take(self.cv, self.offsets[:, :, None] + start)

    def evaluate(self, rows, v, order: int, at=None):
        """A, D = B − A and their v-derivatives up to ``order`` at v (m,) on the frames of
        ``rows`` (None: every row, in order): (order+1, 3, m) each, each v on its own span.
        Horner on :meth:`coefficients` given ``at`` = (spans, coefficients) of the v; else (or
        with coefficients None) the span's basis functions and their derivatives at v (Horner on
        its basis polynomials) times its CVs: cheaper once, without the coefficients to keep."""
        span, coef = (self.span_of(v), None) if at is None else at
        inv_h = self.inv_h[span]
        x = (v - self.breaks[span]) * inv_h
        if coef is None:
            p = self.p
            basis = self._horner(np.take(self.table, span, axis=1).reshape(p + 1, p + 1, -1), x, order, inv_h)
            vals = np.einsum("rjm,jcm->rcm", basis, self._span_cvs(rows, span))
        else:
            vals = self._horner(coef, x, order, inv_h)
        a = vals[:, :3]
        return a, vals[:, 3:] - a

    def _horner(self, coef, x, order: int, inv_h):
        """(order+1, k, m) the polynomials of power coefficients ``coef`` (p+1 powers, k, m) in
        the local parameter x (m,) and their derivatives up to ``order`` in v (x's scale
        ``inv_h`` (m,))."""
        p = self.p
        vals = np.zeros((order + 1,) + coef.shape[1:])                          # Horner, with derivatives
        vals[0] = coef[p]
        for k in range(p - 1, -1, -1):
            for r in range(min(order, p - k), 0, -1):
                vals[r] *= x
                vals[r] += r * vals[r - 1] if r > 1 else vals[0]
            vals[0] *= x
            vals[0] += coef[k]
        scale = inv_h
        for r in range(1, order + 1):
            vals[r] *= scale
            scale = scale * inv_h
        return vals

    def newton(self, v0, rows=None, iterations: int = 8, local: bool = False, warm: bool = False):
        """1-D Newton from v0 (m,) for queries ``rows`` (None: all, in order): (t (m,) in
        [0, 1], v (m,), pos (m, 3), F = dist² (m,), on (m,) bool: F <= on_surface2, S_t (m, 3)
        = D, S_v (m, 3)); rows not ``on`` hold their last iterate (not a minimum). No line
        search: a step that goes astray only leaves its row off the surface, for the general
        search; so does a row where F is not convex or whose quadratic model's minimum
        F − g²/h stays above a quarter of F (one headed for a zero of F has a model minimum
        near 0; this one is bound for a minimum off the surface). A step below
        1e-6 of the domain is taken on the second-order Taylor expansion at hand (as in
        RuledClosest).

        ``local``: rows bound off the surface keep stepping, and ``on`` says "converged to a
        local minimum" instead (on the surface, or a step below 1e-6 of the domain where
        F'' > 0, a step held at a domain end included: F' points out of the domain there),
        for :meth:`_FrameCells.certify` to prove global.

        ``warm``: starts where most rows end after one evaluation (a Taylor step at most): the
        first evaluation then comes straight from the basis functions, and the span coefficients
        are made only for the rows that step on."""
        v = np.clip(np.asarray(v0, dtype=np.float64), self.kv.lo, self.kv.hi)
        m = len(v)
        taylor = 1e-6 * (self.kv.hi - self.kv.lo)
        out = np.zeros((13, m))                     # t, v, F, on, pos (3), S_t (3), S_v (3)
        active = None                               # the rows still stepping (None: all)
        span = self.span_of(v)
        # the span coefficients, kept for the rows' spans (refreshed where v leaves one; None: not made yet)
        coef = None if warm else self.coefficients(rows, span)

        def put(k, t, v, f, flag, pos, s_t, s_v):   # the final state of the active rows k
            at = k if active is None else active[k]
            out[0, at], out[1, at], out[2, at], out[3, at] = t, v, f, flag
            out[4:7, at], out[7:10, at], out[10:13, at] = pos, s_t, s_v

        for it in range(iterations + 1):
            sub = rows if active is None else active if rows is None else rows[active]
            qt = self.qt if sub is None else self.qt[:, sub]
            (a, a1, a2), (d, d1, d2) = self.evaluate(sub, v, 2, (span, coef))
            w = qt - a
            dd = components_dot(d, d)
            live = dd > 1e-300
            pointlike = not live.all()              # some rulings are points (D = 0): t held at 0 there
            if pointlike:
                dd = np.where(live, dd, 1.0)
            t = np.clip(components_dot(w, d) / dd, 0.0, 1.0)
            if pointlike:
                t[~live] = 0.0
            r = t * d - w                                                      # S − q
            sv = a1 + t * d1
            f = components_dot(r, r)
            hit = f <= self.on_surface2
            # (each row's state is stored once, where it stops)
            if it == iterations or hit.all():
                put(slice(None), t, v, f, hit, r + qt, d, sv)
                break
            if 2 * np.count_nonzero(hit) > len(hit):   # most on the surface (warm starts): step only the others
                k = np.flatnonzero(hit)
                put(k, t[k], v[k], f[k], True, (r + qt)[:, k], d[:, k], sv[:, k])
                k = np.flatnonzero(~hit)
                active = k if active is None else active[k]
                v, span, t, live, dd, f, qt = v[k], span[k], t[k], live[k], dd[k], f[k], qt[:, k]
                coef = None if coef is None else coef[:, :, k]
                r, sv, d, d1, a2, d2 = r[:, k], sv[:, k], d[:, k], d1[:, k], a2[:, k], d2[:, k]
                hit = np.zeros(len(k), dtype=bool)
            # the Newton step on F(v) for every row (those on the surface are not updated)
            svv = a2 + t * d2
            svsv = components_dot(sv, sv)
            inner = (t > 0.0) & (t < 1.0)                                       # t free: it moves with v
            if pointlike:
                inner &= live
            b = np.where(inner, components_dot(d, sv) + components_dot(d1, r), 0.0)
            h = svsv + components_dot(svv, r) - b * b / dd
            curved = h > 0.0
            g = components_dot(sv, r)
            step = g / np.where(curved, h, 1.0)
            stalled = ~curved if local else ~curved | (f - g * step > 0.25 * f)
            new_v = np.clip(v - step, self.kv.lo, self.kv.hi)
            small = curved & (np.abs(new_v - v) <= taylor) & ~hit
            n_small = np.count_nonzero(small)
            if n_small:                 # converged: the point there from the expansion at hand
                # (every row at once where those are most of all rows, no gathers: the others'
                # states are stored after this, or where they stop)
                whole = active is None and 2 * n_small > len(small)
                k = slice(None) if whole else np.flatnonzero(small)
                dv = new_v[k] - v[k]
                tk, dk, d1k, svk, svvk = t[k], d[:, k], d1[:, k], sv[:, k], svv[:, k]
                dt = np.clip(tk - b[k] * dv / dd[k], 0.0, 1.0) - tk
                res = r[:, k] + dk * dt + svk * dv + 0.5 * svvk * dv * dv + d1k * dt * dv
                fs = components_dot(res, res)
                put(k, tk + dt, new_v[k], fs, True if local else fs <= self.on_surface2, res + qt[:, k],
                    dk + d1k * dv, svk + svvk * dv + d1k * dt)
            stop = np.flatnonzero((hit | stalled) & ~small)
            if len(stop):
                put(stop, t[stop], v[stop], f[stop], hit[stop], (r + qt)[:, stop], d[:, stop], sv[:, stop])
            going = np.flatnonzero(~(hit | small | stalled))
            if not len(going):
                break
            active = going if active is None else active[going]
            v = new_v[going]
            sub = active if rows is None else rows[active]
            if coef is None:
                span = self.span_of(v)
                coef = self.coefficients(sub, span)
                continue
            span, coef = span[going], coef[:, :, going]
            left = np.flatnonzero(self.span_of(v) != span)
            if len(left):
                span[left] = self.span_of(v[left])
                coef[:, :, left] = self.coefficients(sub[left], span[left])
        return out[0], out[1], out[4:7].T, out[2], out[3] > 0.0, out[7:10].T, out[10:13].T

    def sample_start(self, per_span: int, rows=None):
        """(m,) for queries ``rows`` (None: all, in order): the v of the nearest of
        ``per_span`` samples per span (each sample's closest t in closed form) on its own frame,
        moved to the lowest point of the parabola through its squared distance and its two
        neighbours' (where it has two: Newton then starts closer, a step sooner done)."""
        vs = _sample_params(self.knots, self.p, per_span)                      # (K,)
        basis = basis_functions(vs, self.knots, self.p)                        # (K, n)
        cv = self.cv if rows is None else self.cv[rows]                        # (m, 2, n, 3)
        n = basis.shape[1]
        columns = np.transpose(cv, (2, 1, 3, 0)).reshape(n, -1)                # (n, 2·3·m): rows last
        pts = (basis @ columns).reshape(len(vs), 2, 3, -1)
        a, d = pts[:, 0], pts[:, 1] - pts[:, 0]                                # (K, 3, m)
        w = (self.qt if rows is None else self.qt[:, rows]) - a
        dd = np.einsum("kdm,kdm->km", d, d)
        wd = np.einsum("kdm,kdm->km", w, d)
        t = np.clip(wd / np.maximum(dd, 1e-300), 0.0, 1.0)
        wd *= 2.0
        wd -= t * dd
        wd *= t                                     # |w − tD|² = |w|² − t(2w·D − t|D|²)
        dist2 = np.einsum("kdm,kdm->km", w, w) - wd                            # (K, m)
        near = np.argmin(dist2, axis=0)
        k = np.clip(near, 1, len(vs) - 2)
        m = dist2.shape[1]
        at = k * m + np.arange(m)                   # each row's sample k, flat
        f0, f1, f2 = (np.take(dist2, at + j * m) for j in (-1, 0, 1))
        v0, v1, v2 = vs[k - 1], vs[k], vs[k + 1]
        d0, d2 = v0 - v1, v2 - v1
        g0, g2 = f0 - f1, f2 - f1                   # >= 0 where the middle one is the nearest
        den = g0 * d2 - g2 * d0
        inner = (near == k) & (den > 0.0)
        vertex = v1 + 0.5 * (g0 * d2 * d2 - g2 * d0 * d0) / np.where(inner, den, 1.0)
        return np.where(inner, np.clip(vertex, v0, v2), vs[near])


class _FrameCells:
    """Cells of the curved direction (each span cut into 8; a linear span whole) with bounds
    that hold on every frame at once, and the certificate they give (see :meth:`certify`).

    ``cv`` (N, 2, n, 3) the frames' CVs (linear direction first). Every frame's CV k lies
    within δ_k of the reference ``ref`` (the middle of its box over the frames), so every
    Bézier point of a cell lies within e = Σ_k |M_ik| δ_k of the reference's (M the Bézier
    rows): the bounds of :class:`autorig.math.nurbs_closest._Cells` on the reference nets,
    each widened by what such moves can change (ρ by e, the floors of |D| and |S_v| down,
    the ceilings of |S_vv|, |D_v| and |D·S_v| up, the reach from those). CVs that do not
    move (δ = 0) leave their cells' bounds exact; only the cells a moving CV reaches widen.
    ``window``: how many cells either side of a result's cell are checked per query; the
    cells beyond are ruled out wholesale from :attr:`beyond` (0: no windowed check, only
    :meth:`_certify_exact`, as on the finer cells that retry what the exact bounds leave).
    ``pieces``: the cells per span; ``box`` = (lo, hi) (2, n, 3) each: the CVs' box over the
    frames when at hand (the finer cells take their coarser ones').
    """

    def __init__(self, cv, q, knots, kv, p: int, window: int = 3, pieces: int = 8, box=None):
        self.q, self.window = q, window
        self.finer, self.source = None, (cv, knots, kv)          # the finer cells, built on first use
        self.pieces = pieces = pieces if p > 1 else 1
        breaks = _sample_params(knots, p, pieces)
        m = _bezier_rows(kv, pieces)                                           # (C(p+1), n)
        c = len(breaks) - 1
        self.box = lo, hi = (cv.min(axis=0), cv.max(axis=0)) if box is None else box     # (2, n, 3) each
        ref = 0.5 * (lo + hi)
        moved = 0.5 * np.sqrt(np.einsum("snd,snd->sn", hi - lo, hi - lo))      # (2, n): δ
        nets = (m @ np.concatenate([ref[0], ref[1]], axis=-1)).reshape(c, p + 1, 6)
        inner = breaks[1:-1]
        k = np.asarray(knots, dtype=np.float64)
        kinks = inner[np.count_nonzero(k[None, :] == inner[:, None], axis=1) >= p] if len(inner) else inner
        self.cells = cells = _Cells(nets, breaks, p, kinks)
        rows = m.reshape(c, p + 1, -1)
        # the cells some moving CV reaches: their common bounds widen, so the queries those
        # leave open get the exact bounds of their own frame (:meth:`_certify_exact`)
        self.moving = np.flatnonzero((np.abs(rows) @ (moved[0] + moved[1])).max(axis=1) > 0.0)
        if len(self.moving):
            _widen(cells, nets, m, moved, np.diff(breaks), p)
            first = _span_polys(kv).first[np.arange(c) // pieces]                  # each cell's span's first CV
            support = np.take_along_axis(rows, (first[:, None] + np.arange(p + 1))[:, None, :], axis=2)
            self.support = np.ascontiguousarray(np.moveaxis(support, 0, -1))           # (p+1 points, p+1 CVs, C)
            self.cv_flat, self.first, self.frame_size = cv.reshape(-1), first, 6 * cv.shape[-2]
            j, side, d = np.meshgrid(np.arange(p + 1), np.arange(2), np.arange(3), indexing="ij")
            self.offsets = ((side * cv.shape[-2] + j) * 3 + d).reshape(p + 1, 6)
            self.p = p
            self.mid_weights = np.array([comb(p, i) for i in range(p + 1)], dtype=np.float64) / 2.0 ** p
        # Roundoff allowance on distances (as in RuledClosest): 1e-12 of the coordinate scale.
        extent = max(float(hi.max()), -float(lo.min()))                        # max |CV coordinate|
        scale = np.sqrt(float(np.einsum("nd,nd->n", q, q).max(initial=0.0)) + 3.0 * extent ** 2)
        self.pad = 1e-12 * scale + 1e-12
        d_mid = cells.b_mid - cells.a_mid                                      # (C, 3)
        dd = np.einsum("cd,cd->c", d_mid, d_mid)
        # per cell: A_mid, D_mid = B_mid − A_mid, 1/|D_mid|², ρ, reach, piece (one gather per cell asked)
        self.table = np.concatenate([cells.a_mid.T, d_mid.T, 1.0 / np.maximum(dd, 1e-300)[None], cells.rho[None],
                                     cells.reach[None], cells.piece[None]])   # (10, C)
        # beyond[c]: a lower bound on the distance from cell c's strip to any cell more than
        # ``window`` cells away (their mid segments' distance less both ρ): a query whose
        # result lies in cell c at distance d has those cells at d' >= beyond[c] − d.
        self.beyond = None
        if window:
            gap = _segment_distance(cells.a_mid[:, None], d_mid[:, None], cells.a_mid[None], d_mid[None])
            gap -= cells.rho[:, None] + cells.rho[None] + self.pad
            idx = np.arange(c)
            far = np.abs(idx[:, None] - idx[None]) > window
            self.beyond = np.where(far, gap, np.inf).min(axis=1, initial=np.inf)

    def cell_of(self, v):
        """(m,) the cell holding each v (the right one on a break)."""
        b = self.cells.breaks
        return np.minimum(np.maximum(np.searchsorted(b, v, side="right") - 1, 0), len(b) - 2)

    def certify(self, rows, v, f):
        """(m,) bool: the converged local minima (v, F = dist²) of queries ``rows`` (None:
        all) are global.

        With the result in cell c* at distance d: every cell beyond the window lies at least
        ``beyond[c*] − d`` from the query, no nearer than d when d <= beyond[c*]/2. In the
        window, a cell is near when its lower bound |q − mid segment| − ρ comes below d;
        the near cells must be one run holding c* inside one C¹ piece, each with its
        residual bound |q − mid segment| + ρ below its reach (F convex there): F is then
        convex on the run, so the local minimum is its only one, and every other cell is
        no nearer (as in RuledClosest.certify, on the frames' common bounds). The queries
        this leaves open, when some CV moves, get :meth:`_certify_exact` (each moving cell on
        its own frame), and those still open the same on cells 4 times finer (:attr:`finer`)."""
        cells, pad = self.cells, self.pad
        home = self.cell_of(v)
        d_up = np.sqrt(f) * (1.0 + 1e-12) + pad                                # d, rounded up
        ok = 2.0 * d_up <= self.beyond[home]
        k = np.flatnonzero(ok)                          # (the others are open already)
        if len(k) < len(ok):
            home, d_up = home[k], d_up[k]
        qt = np.ascontiguousarray((self.q[k] if rows is None else self.q[rows[k]]).T)      # (3, m)
        good = np.ones(len(k), dtype=bool)
        last = len(cells.rho) - 1
        piece = cells.piece[home]
        for side in (-1, 1):
            gap = np.zeros(len(k), dtype=bool)          # a cell not near was passed on this side
            for j in range(0 if side < 0 else 1, self.window + 1):
                cell = home + side * j
                inside = (cell >= 0) & (cell <= last)
                at = np.take(self.table, np.clip(cell, 0, last), axis=1)          # (10, m)
                low = self._mid_distance(qt, at)
                rho = at[7]
                near = inside & ((low < d_up + rho) | (j == 0))
                convex = low * (1.0 + 1e-12) + pad + rho < at[8]
                good &= ~near | (convex & (at[9] == piece) & ~gap)
                gap |= ~near
        ok[k] = good
        if len(self.moving) and not ok.all():       # the moving cells' bounds, exact on each query's own frame
            k = np.flatnonzero(~ok)
            d_up = np.sqrt(f[k]) * (1.0 + 1e-12) + pad
            rows_k = k if rows is None else rows[k]
            ok[k] = good = self._certify_exact(rows_k, self.cell_of(v[k]), d_up)
            if self.p > 1 and not good.all():          # the rest on cells 4 times finer
                if self.finer is None:
                    cv, knots, kv = self.source
                    self.finer = _FrameCells(cv, self.q, knots, kv, self.p, window=0, pieces=4 * self.pieces,
                                             box=self.box)
                j = np.flatnonzero(~good)
                ok[k[j]] = self.finer._certify_exact(rows_k[j], self.finer.cell_of(v[k[j]]), d_up[j])
        return ok

    def _certify_exact(self, rows, home, d_up):
        """(m,) bool: :meth:`certify` for queries ``rows`` (m,) whose result lies in cell
        ``home`` (m,) at a distance below ``d_up`` (m,), on every cell at once, each moving
        cell with the bounds of the query's own frame (its Bézier net from the frame's CVs,
        :meth:`_frame_nets`) where the common ones do not rule it out already."""
        cells, pad = self.cells, self.pad
        qt = self.q[rows].T[:, :, None]                                        # (3, m, 1)
        low = self._mid_distance(qt, self.table[:, None, :])                   # (m, C)
        rho = np.broadcast_to(cells.rho, low.shape).copy()
        reach = np.broadcast_to(cells.reach, low.shape).copy()
        c = low.shape[1]
        is_home = np.arange(c) == home[:, None]
        mov = self.moving
        i, j = np.nonzero((low[:, mov] - rho[:, mov] < d_up[:, None]) | is_home[:, mov])
        j = mov[j]
        if len(i):
            nets = self._frame_nets(rows[i], j)                                         # (K, p+1, 6)
            low_k, rho_k = self._net_distance(qt[:, i, 0], nets)
            low[i, j], rho[i, j] = low_k, rho_k
            k = np.flatnonzero((low_k - rho_k < d_up[i]) | is_home[i, j])             # near on the exact bounds
            # (each cell in its own parameter, width 1: F's convexity, hence the reach, does not
            # depend on the parameter's scale)
            reach[i[k], j[k]] = _ReachBounds(np.take(np.moveaxis(nets, 0, -1), k, axis=-1), self.p).reach
        near = (low - rho < d_up[:, None]) | is_home
        convex = low * (1.0 + 1e-12) + pad + rho < reach
        # the near cells: one run holding home, in one C¹ piece, F convex on each
        first = np.argmax(near, axis=1)
        last = c - 1 - np.argmax(near[:, ::-1], axis=1)
        run = np.count_nonzero(near, axis=1) == last - first + 1
        piece = cells.piece
        return run & (piece[first] == piece[last]) & np.all(convex | ~near, axis=1)

    def _frame_nets(self, rows, cell):
        """(K, p+1, 6) the Bézier nets (A's then B's coordinates) of cells ``cell`` (K,) on
        the frames of queries ``rows`` (K,), from each frame's own CVs (a view of (p+1, 6, K)
        memory: rows last, for the component arithmetic of :meth:`_net_distance` and
        :class:`_ReachBounds`)."""
        start = rows * self.frame_size + self.first[cell] * 3
        pts = np.take(self.cv_flat, self.offsets[:, :, None] + start)                  # (CV, 6, K)
        return np.moveaxis(np.einsum("ijk,jdk->idk", np.take(self.support, cell, axis=2), pts), -1, 0)

    def _net_distance(self, qt, nets):
        """(|q − mid segment|, ρ) (K,) each for queries qt (3, K) and nets (K, p+1, 6), the
        mid segment and ρ as :class:`_Cells` has them (its rows' points at the cell's middle;
        every net point within ρ of its row's)."""
        nets = np.moveaxis(nets, 0, -1)                                                 # (p+1, 6, K)
        mid = np.einsum("i,idk->dk", self.mid_weights, nets)                            # (6, K)
        sq = nets - mid
        sq *= sq                                                                        # squared offsets
        rho = np.sqrt(np.maximum(sq[:, 0] + sq[:, 1] + sq[:, 2], sq[:, 3] + sq[:, 4] + sq[:, 5]).max(axis=0))
        at = np.empty((7, len(rho)))
        at[:3] = mid[:3]
        d = np.subtract(mid[3:], mid[:3], out=at[3:6])
        at[6] = 1.0 / np.maximum(components_dot(d, d), 1e-300)
        return self._mid_distance(qt, at), rho

    @staticmethod
    def _mid_distance(qt, at):
        """(m,) |q − mid segment| for queries qt (3, m) and their cells' rows ``at`` of
        :attr:`table` (10, m)."""
        wx, wy, wz = qt[0] - at[0], qt[1] - at[1], qt[2] - at[2]
        dx, dy, dz = at[3], at[4], at[5]
        t = np.clip((wx * dx + wy * dy + wz * dz) * at[6], 0.0, 1.0)
        wx -= t * dx
        wy -= t * dy
        wz -= t * dz
        return np.sqrt(wx * wx + wy * wy + wz * wz)


class _ReachBounds:
    """The bounds of cells of width 1 with Bézier nets ``nets`` (p+1, 6, K) (A's then B's
    coordinates, cells last) that :meth:`autorig.math.nurbs_closest._Cells._convex_reach` reads,
    and its ``reach`` (K,) from them: only what :meth:`_FrameCells._certify_exact` needs of a
    :class:`_Cells` (the same bounds: floors of |D| and |S_v|, ceilings of |S_vv|, |D_v| and
    |D·S_v|, the last from the Bernstein product of the D and S_v nets), in components."""

    _convex_reach = _Cells._convex_reach

    def __init__(self, nets, p: int):
        a, b = nets[:, :3], nets[:, 3:]                                           # (p+1, 3, K)
        dd = b - a
        da, db = p * np.diff(a, axis=0), p * np.diff(b, axis=0)                   # S_v nets (p, 3, K)
        self.alpha = _component_floor(dd) ** 2
        self.sigma = _component_floor(np.concatenate([da, db])) ** 2
        bend = (p - 1) * np.concatenate([np.diff(da, axis=0), np.diff(db, axis=0)])     # S_vv nets
        self.m_vv = _component_max_norm(bend)
        self.m_dv = _component_max_norm(db - da)
        # D·S_v = (1−t)D·A' + tD·B', each a Bernstein product (weights W of degrees p and p−1)
        w = _product_weights(p, p - 1).reshape(-1, 2 * p).T                     # (2p, (p+1)·p)
        self.beta = np.zeros(dd.shape[-1])
        for s in (da, db):
            dots = components_dot(dd.swapaxes(0, 1)[:, :, None], s.swapaxes(0, 1)[:, None])    # (p+1, p, K)
            np.maximum(self.beta, np.abs(w @ dots.reshape(-1, dd.shape[-1])).max(axis=0), out=self.beta)
        self.collapsed = _component_max_norm(dd) == 0.0                               # A = B on the whole cell
        self.reach = self._convex_reach()


def _component_floor(points):
    """(K,) lower bound on |x| over the convex hull of ``points`` (k, 3, K) (as
    :func:`autorig.math.nurbs_closest._floor`, points first, coordinates, then cells)."""
    mean = points.sum(axis=0) / len(points)
    unit = mean / np.maximum(np.sqrt(components_dot(mean, mean)), 1e-300)
    return np.maximum(components_dot(points.swapaxes(0, 1), unit[:, None]).min(axis=0), 0.0)


def _component_max_norm(points):
    """(K,) the largest |x| over ``points`` (k, 3, K) (0 for k = 0)."""
    if not len(points):
        return np.zeros(points.shape[-1])
    xyz = points.swapaxes(0, 1)
    return np.sqrt(components_dot(xyz, xyz).max(axis=0))


def _widen(cells, nets, m, moved, h, p: int) -> None:
    """Widen ``cells`` (a :class:`_Cells` of the reference ``nets`` (C, p+1, 6)) to hold for
    every frame whose CV k of row A (B) lies within ``moved[0, k]`` (``moved[1, k]``) of the
    reference's; ``m`` (C(p+1), n) the Bézier rows, ``h`` (C,) the cells' widths. The nets of
    the points and of their v-derivatives are linear in the CVs, so each of their points moves
    by at most Σ_k |row_k| δ_k; each bound then moves by the most such changes can move it.
    (The fields only RuledClosest's curvature floor reads, ``a2``/``b2``, stay the reference's.)"""
    c = len(h)
    rows = np.abs(m).reshape(c, p + 1, -1)                                    # (C, p+1, n)
    step = np.diff(m.reshape(c, p + 1, -1), axis=1)                            # (C, p, n)
    e_a, e_b = rows @ moved[0], rows @ moved[1]                                # (C, p+1)
    e_da = p * (np.abs(step) @ moved[0]) / h[:, None]                          # (C, p)
    e_db = p * (np.abs(step) @ moved[1]) / h[:, None]
    e_dd = (e_a + e_b).max(axis=1)                                             # D = B − A
    e_sv = np.maximum(e_da.max(axis=1, initial=0.0), e_db.max(axis=1, initial=0.0))
    e_dv = (e_da + e_db).max(axis=1, initial=0.0)
    if p > 1:
        bend = np.abs(np.diff(step, axis=1))                                  # (C, p−1, n)
        e_vv = p * (p - 1) * np.maximum((bend @ moved[0]).max(axis=1), (bend @ moved[1]).max(axis=1)) / h ** 2
    else:
        e_vv = np.zeros(c)
    pa, pb = nets[..., :3], nets[..., 3:]
    hh = h[:, None, None]
    da, db = p * np.diff(pa, axis=-2) / hh, p * np.diff(pb, axis=-2) / hh
    max_sv = np.maximum(np.sqrt(np.einsum("cid,cid->ci", da, da)).max(axis=1, initial=0.0),
                        np.sqrt(np.einsum("cid,cid->ci", db, db)).max(axis=1, initial=0.0))
    dd = pb - pa
    max_dd = np.sqrt(np.einsum("cid,cid->ci", dd, dd)).max(axis=1)
    cells.rho = cells.rho + np.maximum(e_a.max(axis=1), e_b.max(axis=1))
    cells.alpha = np.maximum(np.sqrt(cells.alpha) - e_dd, 0.0) ** 2
    cells.sigma = np.maximum(np.sqrt(cells.sigma) - e_sv, 0.0) ** 2
    cells.m_vv = cells.m_vv + e_vv
    cells.m_dv = cells.m_dv + e_dv
    # (dd + x)·(s + y) − dd·s = x·s + dd·y + x·y, and the product's weights sum to 1
    cells.beta = cells.beta + e_dd * max_sv + max_dd * e_sv + e_dd * e_sv
    cells.collapsed = cells.collapsed & (e_dd == 0.0)
    cells.reach = cells._convex_reach()


def _segment_distance(p0, u, q0, w):
    """(…,) distance between segments p0 + s·u and q0 + t·w (s, t in [0, 1]), arrays (…, 3)
    broadcasting: the least of the interior critical point (where it lies inside) and the
    four endpoint-to-segment distances (the minimum of a convex quadratic on a square is one
    of them)."""
    def to_segment(x, a, d):
        dd = np.einsum("...d,...d->...", d, d)
        t = np.clip(np.einsum("...d,...d->...", x - a, d) / np.maximum(dd, 1e-300), 0.0, 1.0)
        r = x - a - t[..., None] * d
        return np.sqrt(np.einsum("...d,...d->...", r, r))

    r0 = p0 - q0
    uu, ww, uw = (np.einsum("...d,...d->...", a, b) for a, b in ((u, u), (w, w), (u, w)))
    ur, wr = np.einsum("...d,...d->...", u, r0), np.einsum("...d,...d->...", w, r0)
    det = uu * ww - uw * uw
    live = det > 1e-12 * uu * ww
    safe = np.where(live, det, 1.0)
    s, t = (uw * wr - ww * ur) / safe, (uu * wr - uw * ur) / safe
    inside = live & (s >= 0.0) & (s <= 1.0) & (t >= 0.0) & (t <= 1.0)
    r = r0 + s[..., None] * u - t[..., None] * w
    best = np.where(inside, np.sqrt(np.einsum("...d,...d->...", r, r)), np.inf)
    for d in (to_segment(p0, q0, w), to_segment(p0 + u, q0, w), to_segment(q0, p0, u), to_segment(q0 + w, p0, u)):
        best = np.minimum(best, d)
    return best


def solve_ruled_frames(cv, q, knots_u, knots_v, degree_u: int, degree_v: int, direction: int,
                       samples_per_span: int, iterations: int, guess=None):
    """Closest points of queries q (N, 3), each on its own frame of an animated ruled surface
    ``cv`` (N, n_u, n_v, 3) (``direction`` from :func:`ruled_direction` of one frame's shape):
    (u, v, pos (N, 3), dist² (N,), partials (2, N, 3) = S_u, S_v). :class:`RuledFrames`
    from the guess (u0, v0) (N,) each (then, for those it leaves, from the nearest sample),
    or from the nearest sample, settles the queries it brings onto the surface and the
    local minima :class:`_FrameCells` certifies global; the others get the general search
    of :class:`autorig.math.nurbs_search.SurfaceSearch` from the same guess (or its global
    search), its result kept where closer (:func:`autorig.math.nurbs_closest._keep_closer_general`)."""
    if direction == 1:                       # make the linear direction the first
        rows_cv, knots_t, knots, degree = np.swapaxes(cv, -3, -2), knots_v, knots_u, degree_u
    else:
        rows_cv, knots_t, knots, degree = cv, knots_u, knots_v, degree_v
    on_surface2 = on_surface_tolerance2(cv)           # the general search's, from all frames
    frames = RuledFrames(rows_cv, q, knots, degree, on_surface2)

    # Newton to a local minimum on each query's own frame; those on the surface, or certified
    # global by the frames' common cell bounds (built only when some query needs them), are settled.
    cells = []

    def certify(rows, v, f):                 # (m,) bool: the converged local minima of ``rows`` are global
        if not cells:
            cells.append(_FrameCells(frames.cv, q, knots, frames.kv, frames.p))
        return cells[0].certify(rows, v, f)

    def settle(rows, out):                   # (m,) bool: the results ``out`` of ``rows`` settled
        on = out[3] <= on_surface2
        check = np.flatnonzero(out[4] & ~on)
        if len(check):
            on[check] = certify(rows[check], out[1][check], out[3][check])
        return on

    n = len(q)
    start = frames.sample_start(samples_per_span) if guess is None else guess[1 - direction]
    t, w, pos, f, conv, s_t, s_w = frames.newton(start, local=True, warm=guess is not None)
    on = f <= on_surface2
    check = np.flatnonzero(conv & ~on)
    # Without a guess, the certificate for every 32nd query first: when few of those settle
    # (queries well off the surface), every query goes to the general search straight away
    # (Newton's results dropped: the certificate would mostly fail on the others too).
    if guess is None and n >= 512:
        probe = check[check % 32 == 0]
        if len(probe):
            on[probe] = certify(probe, w[probe], f[probe])
        if 8 * np.count_nonzero(on[::32]) < len(on[::32]):
            t, w, f, on, check = np.zeros(n), np.zeros(n), np.full(n, np.inf), np.zeros(n, dtype=bool), check[:0]
            pos, s_t, s_w = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3))
        else:
            check = check[check % 32 != 0]
    if len(check):
        on[check] = certify(check, w[check], f[check])
    if guess is not None and not on.all():
        again = np.flatnonzero(~on)              # a guess that led astray: once more from the samples
        retry = frames.newton(frames.sample_start(samples_per_span, again), again, local=True)
        ok = settle(again, retry)
        hit = again[ok]
        for whole, part in zip((t, w, pos, f, on, s_t, s_w), retry[:4] + (ok,) + retry[5:]):
            whole[hit] = part[ok]
    kt = _prepare(knots_t, 1)
    lin, s_t = kt.lo + t * (kt.hi - kt.lo), s_t / (kt.hi - kt.lo)
    u, v = (lin, w) if direction == 0 else (w, lin)
    part = np.stack([s_t, s_w]) if direction == 0 else np.stack([s_w, s_t])
    _keep_closer_general((u, v, pos, f, part), np.flatnonzero(~on), cv, q, knots_u, knots_v, degree_u, degree_v,
                         samples_per_span, iterations, guess)
    return u, v, pos, f, part
