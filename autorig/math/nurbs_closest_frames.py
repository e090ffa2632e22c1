"""Closest point on an animated ruled NURBS surface (a skinned ribbon): one 1-D solve per frame.

Each query has its own frame's CVs (N, 2, n, 3). The closest linear parameter is in closed form
and the curved one comes from 1-D Newton, as in :mod:`autorig.math.nurbs_closest` (constant
surfaces), but with nothing precomputed per cell: per-frame cell bounds would cost more than the
general search they would save. Only queries brought onto the surface are settled here (the
general search's on-surface certificate); the others go to
:class:`autorig.math.nurbs._SurfaceQueries`, from the same guess.
"""

from __future__ import annotations

import numpy as np

from autorig.math.components import components_dot
from autorig.math.nurbs import _prepare, _sample_params, _span_polys, _SurfaceQueries, basis_functions

__all__ = ["RuledFrames", "solve_ruled_frames"]


class RuledFrames:
    """Closest points of N queries ``q`` (N, 3), each on its own frame's ruled surface (an
    animated ribbon: skinned CVs, one set per frame): ``cv`` (N, 2, n, 3) with the linear
    direction second; ``knots`` and ``degree`` the curved direction's Maya knots and degree.

    A lean solve for queries on the surface (a joint riding the ribbon): 1-D Newton on F(v)
    with the closed-form t (as :class:`RuledClosest`), every evaluation the p+1 CVs of each
    row's span of its own frame against that span's basis polynomials (Horner), nothing
    per cell. It accepts only results within ``on_surface2`` (squared) of their query: those
    are global minima up to roundoff (the on-surface certificate of the general search);
    the others are left to the caller (the general search).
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

    def evaluate(self, rows, v, order: int):
        """A, D = B − A and their v-derivatives up to ``order`` at v (m,) on the frames of
        ``rows`` (None: every row, in order): (order+1, 3, m) each, each v on its own span
        (its p+1 CVs gathered: contiguous in a frame, cheaper than a slice per span present)."""
        p = self.p
        span = np.searchsorted(self.breaks, v, side="right") - 1
        span = np.minimum(np.maximum(span, 0), len(self.inv_h) - 1)
        inv_h = self.inv_h[span]
        x = (v - self.breaks[span]) * inv_h
        coef = np.take(self.table, span, axis=1).reshape(p + 1, p + 1, -1)    # (power, CV, m)
        basis = np.zeros((order + 1, p + 1, len(v)))                          # Horner, with derivatives
        basis[0] = coef[p]
        for k in range(p - 1, -1, -1):
            for r in range(min(order, p - k), 0, -1):
                basis[r] *= x
                basis[r] += r * basis[r - 1]
            basis[0] *= x
            basis[0] += coef[k]
        for r in range(1, order + 1):
            basis[r] *= inv_h ** r
        start = (np.arange(len(v)) if rows is None else rows) * self.frame_size + self.first[span] * 3
        pts = np.take(self.cv, self.offsets[:, :, None] + start)                # (p+1, 6, m)
        vals = np.einsum("kjm,jcm->kcm", basis, pts)                           # (order+1, 6, m)
        a = vals[:, :3]
        return a, vals[:, 3:] - a

    def newton(self, v0, rows=None, iterations: int = 8):
        """1-D Newton from v0 (m,) for queries ``rows`` (None: all, in order): (t (m,) in
        [0, 1], v (m,), pos (m, 3), F = dist² (m,), on (m,) bool: F <= on_surface2, S_t (m, 3)
        = D, S_v (m, 3)); rows not ``on`` hold their last iterate (not a minimum). No line
        search: a step that goes astray only leaves its row off the surface, for the general
        search; so does a row where F is not convex or whose quadratic model's minimum
        F − g²/h stays above a quarter of F (one headed for a zero of F has a model minimum
        near 0; this one is bound for a minimum off the surface). A step below
        1e-6 of the domain is taken on the second-order Taylor expansion at hand (as in
        RuledClosest)."""
        v = np.clip(np.asarray(v0, dtype=np.float64), self.kv.lo, self.kv.hi)
        m = len(v)
        taylor = 1e-6 * (self.kv.hi - self.kv.lo)
        out = np.zeros((13, m))                     # t, v, F, on, pos (3), S_t (3), S_v (3)
        active = None                               # the rows still stepping (None: all)
        for _ in range(iterations + 1):
            at = slice(None) if active is None else active
            sub = rows if active is None else active if rows is None else rows[active]
            qt = self.qt if sub is None else self.qt[:, sub]
            (a, a1, a2), (d, d1, d2) = self.evaluate(sub, v, 2)
            w = qt - a
            dd = components_dot(d, d)
            live = dd > 1e-300
            dd = np.where(live, dd, 1.0)
            t = np.clip(components_dot(w, d) / dd, 0.0, 1.0)
            t[~live] = 0.0
            r = t * d - w                                                      # S − q
            sv = a1 + t * d1
            f = components_dot(r, r)
            hit = f <= self.on_surface2
            state = out[:, at]
            state[0], state[1], state[2], state[3] = t, v, f, hit
            state[4:7], state[7:10], state[10:13] = r + qt, d, sv
            if hit.all():
                out[:, at] = state
                break
            # the Newton step on F(v) for every row (those on the surface are not updated)
            svv = a2 + t * d2
            svsv = components_dot(sv, sv)
            b = np.where(live & (t > 0.0) & (t < 1.0), components_dot(d, sv) + components_dot(d1, r), 0.0)
            h = svsv + components_dot(svv, r) - b * b / dd
            curved = h > 0.0
            g = components_dot(sv, r)
            step = g / np.where(curved, h, 1.0)
            stalled = ~curved | (f - g * step > 0.25 * f)
            new_v = np.clip(v - step, self.kv.lo, self.kv.hi)
            small = curved & (np.abs(step) <= taylor) & ~hit
            if np.any(small):           # converged: the point there from the expansion at hand
                dv = new_v - v
                dt = np.clip(t - b * dv / dd, 0.0, 1.0) - t
                res = r + d * dt + sv * dv + 0.5 * svv * dv * dv + d1 * dt * dv
                fs = components_dot(res, res)
                taylor_state = np.concatenate([(t + dt)[None], new_v[None], fs[None], (fs <= self.on_surface2)[None],
                                               res + qt, d + d1 * dv, sv + svv * dv + d1 * dt])
                np.copyto(state, taylor_state, where=small)
            out[:, at] = state
            going = np.flatnonzero(~(hit | small | stalled))
            if not len(going):
                break
            active = going if active is None else active[going]
            v = new_v[going]
        return out[0], out[1], out[4:7].T, out[2], out[3] > 0.0, out[7:10].T, out[10:13].T

    def sample_start(self, per_span: int, rows=None):
        """(m,) for queries ``rows`` (None: all, in order): the v of the nearest of
        ``per_span`` samples per span (each sample's closest t in closed form) on its own frame."""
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
        return vs[np.argmin(np.einsum("kdm,kdm->km", w, w) - wd, axis=0)]


def solve_ruled_frames(cv, q, knots_u, knots_v, degree_u: int, degree_v: int, direction: int,
                       samples_per_span: int, iterations: int, guess=None):
    """Closest points of queries q (N, 3), each on its own frame of an animated ruled surface
    ``cv`` (N, n_u, n_v, 3) (``direction`` from :func:`ruled_direction` of one frame's shape):
    (u, v, pos (N, 3), dist² (N,), partials (2, N, 3) = S_u, S_v). :class:`RuledFrames`
    from the guess (u0, v0) (N,) each (then, for those it leaves, from the nearest sample),
    or from the nearest sample, settles the queries on the surface; the others get the
    general search of :class:`autorig.math.nurbs._SurfaceQueries` from the same guess (or
    its global search), exactly as without this path."""
    if direction == 1:                       # make the linear direction the first
        rows_cv, knots_t, knots, degree = np.swapaxes(cv, -3, -2), knots_v, knots_u, degree_u
    else:
        rows_cv, knots_t, knots, degree = cv, knots_u, knots_v, degree_v
    # the general search's on-surface bound (1e-11 of the coordinate scale), from all frames
    on_surface2 = (1e-11 * max(float(cv.max(initial=0.0)), -float(cv.min(initial=0.0))) + 1e-300) ** 2
    frames = RuledFrames(rows_cv, q, knots, degree, on_surface2)

    def start(rows):                         # the curved parameter's starts for ``rows`` (None: all)
        if guess is None:
            return frames.sample_start(samples_per_span, rows)
        return guess[1 - direction] if rows is None else guess[1 - direction][rows]

    # A probe of every 32nd query first: when it finds few on the surface (queries off it), the
    # others go to the general search straight away (the lean solve would not settle them).
    # (When it finds them, every query is solved: no gathers and scatters around the probe.)
    n = len(q)
    probe = np.arange(0, n, 32) if n >= 512 else None
    solved = None if probe is None else frames.newton(start(probe), probe)
    if solved is None or np.count_nonzero(solved[4]) >= len(probe) / 8:
        t, w, pos, f, on, s_t, s_w = frames.newton(start(None))
    else:
        t, w, pos, f, on, s_t, s_w = (_spread(x, probe, n) for x in solved)
        on = on > 0.0
    if guess is not None and np.count_nonzero(on) >= n / 8 and not on.all():
        again = np.flatnonzero(~on)              # a guess that led astray: once more from the samples
        retry = frames.newton(frames.sample_start(samples_per_span, again), again)
        hit = again[retry[4]]
        for whole, part in zip((t, w, pos, f, on, s_t, s_w), retry):
            whole[hit] = part[retry[4]]
    kt = _prepare(knots_t, 1)
    lin, s_t = kt.lo + t * (kt.hi - kt.lo), s_t / (kt.hi - kt.lo)
    u, v = (lin, w) if direction == 0 else (w, lin)
    part = np.stack([s_t, s_w]) if direction == 0 else np.stack([s_w, s_t])
    open_rows = np.flatnonzero(~on)
    if len(open_rows):
        every = len(open_rows) == len(q)                                       # (no copies then)
        pick = (lambda x: x) if every else (lambda x: x[open_rows])            # noqa: E731
        general = _SurfaceQueries(pick(cv), None, pick(q), knots_u, knots_v, degree_u, degree_v, False,
                                  False, samples_per_span, iterations)
        if guess is None:
            gu, gv, gpos, gf, gpart = general.full_search(np.arange(len(open_rows)))
        else:
            gu, gv, gpos, gf, gpart, _ = general.warm_search(pick(guess[0]), pick(guess[1]))
        u[open_rows], v[open_rows], pos[open_rows], f[open_rows] = gu, gv, gpos, gf
        part[:, open_rows] = gpart
    return u, v, pos, f, part


def _spread(x, rows, n: int) -> np.ndarray:
    """(n, …) zeros holding ``x`` (m, …) at ``rows`` (bools as 0.0 / 1.0)."""
    out = np.zeros((n,) + x.shape[1:])
    out[rows] = x
    return out
