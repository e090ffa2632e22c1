"""Closest point on a constant polynomial NURBS surface of degree >= 2 both ways (pure numpy).

The bicubic patch case of :func:`autorig.math.nurbs.closest_point_on_surface`: certified
global minima of ``f(u, v) = |S(u, v) − q|²`` for all queries at once, without the general
search's sampling and restarts.

Evaluation: S is one polynomial per patch (pair of spans); its power coefficients in the
patch's local parameters come once from the span polynomials (:func:`nurbs._span_polys`), and
with them the coefficients of S and its partials up to order 2 on the monomials t_u^k t_v^l.
The queries are kept grouped by patch, so each patch's queries are one contiguous slice, and
an evaluation is the monomials of their local parameters and one matrix product per patch.

Start (no evaluation): the nearest of a coarse grid of samples (the centres of each span cut
in 3 both ways; all squared distances as one matrix product). Newton takes its first step on
that sample's known partials and then about three evaluations: it keeps the parameters in the
domain (a coordinate held on a bound takes a 1-D step in the other), halves steps that would
increase f, and takes a converged step (below 1e-6 of the domain) on the second-order Taylor
expansion at hand; the queries still iterating are regrouped by patch where a step leaves one.

Certificate (global minimum, no sampling), per box of query space rather than per query:
the queries are binned into a grid (edge half a certificate cell's size) and each grid
cell's queries bounded by their own axis-aligned box. For a box b let d_b be the largest
distance found for its queries. A certificate cell (each span cut in 2) whose Bézier
bounding box stays farther than d_b from the box holds no point closer than any of its
queries' results; nor does one on which a component of the gradient of f keeps one sign
(f falls toward a side that is not a domain edge: no minimum in it). The other cells span a
rectangle R_b of cells. The gradient and the Hessian of f,
``[[|S_u|² + S_uu·r, S_u·S_v + S_uv·r], [·, |S_v|² + S_vv·r]]`` with r = S − q, are affine in
q, so a sign or a positive definiteness that holds at every corner of the box holds for
every query inside. Where the Hessian is positive definite on R_b, f is strictly convex
there and a converged result (a constrained stationary point in R_b) is its only minimum,
hence the global one: every global minimizer lies in a cell not ruled out (so a query's
result must lie in R_b, and a box with no cell left certifies nothing). The tests are
exact Bernstein bounds of these polynomials in the cell's parameters (coefficients affine
in q), the convexity test on cells halved both ways where the whole cell does not settle it
(up to 4 times). Boxes left open are retried at half the edge, then each query as its own
box. A query on the surface (distance within roundoff) is its own certificate. The work
grows with the boxes the queries occupy (few for a smooth motion), not with their number.

Queries left open (near a centre of curvature, a fold, a collapsed edge: f not provably
convex there) get the general search of :class:`autorig.math.nurbs_search.SurfaceSearch`, whose
result is kept where closer. A surface with a crease (an interior knot of multiplicity >= the
degree: only C⁰ there) gets that search for every query: f can have a kink minimum on the
crease, where the gradient test (which drops a cell whose f falls toward a side that is not a
domain edge) would lose both neighbouring cells, and convexity on R_b says nothing across it.
"""

from __future__ import annotations

from functools import lru_cache
from math import comb, perm

import numpy as np

from autorig.math.components import components_dot
from autorig.math.nurbs import _prepare, _sample_params, _span_of, _span_polys
from autorig.math.nurbs_closest import _keep_closer_general, _product_weights
from autorig.math.nurbs_search import _bezier_cell_rows, _elevation, on_surface_tolerance2

__all__ = ["patch_solvable", "PatchClosest", "solve_patch"]

_EPS = 1e-300
_BOXES_PER_AXIS = 64

# Rows of an evaluation (18, n): S and its partials, three coordinates each (in this order, so
# that S, S_v, S_vv and S_u, S_uv are each one block of the evaluation's u-pass).
_S, _SV, _SVV, _SU, _SUV, _SUU = (slice(3 * i, 3 * i + 3) for i in range(6))
# A result's rows (9, n): S, S_u, S_v; the rows of an evaluation they come from.
_OUT_S, _OUT_SU, _OUT_SV = slice(0, 3), slice(3, 6), slice(6, 9)
_FIRST = np.r_[0:3, 9:12, 3:6]


def patch_solvable(cvs_shape, degree_u: int, degree_v: int, weights, periodic_u: bool, periodic_v: bool) -> bool:
    """Whether :func:`solve_patch` takes a surface: constant (``cvs_shape`` (n_u, n_v, 3)),
    polynomial, open both ways, of degree >= 2 in both directions."""
    return (len(cvs_shape) == 3 and cvs_shape[-1] == 3 and weights is None and not (periodic_u or periodic_v)
            and degree_u >= 2 and degree_v >= 2)


@lru_cache(maxsize=16)
def _split(m: int) -> np.ndarray:
    """(2, m+1, m+1) the Bernstein coefficients of the halves [0, ½] and [½, 1] of a degree-m
    polynomial from its own (de Casteljau at ½; shared, read only)."""
    out = np.zeros((2, m + 1, m + 1))
    for i in range(m + 1):
        for j in range(i + 1):
            out[0, i, j] = comb(i, j) / 2.0 ** i
        for j in range(i, m + 1):
            out[1, i, j] = comb(m - i, j - i) / 2.0 ** (m - i)
    out.setflags(write=False)
    return out


def _product(a, b):
    """Bernstein coefficients of the dot product of two vector polynomials given by theirs,
    a (C, i, j, 3) and b (C, k, l, 3): (C, i+k−1, j+l−1)."""
    (c, i, j, _), (k, l) = a.shape, b.shape[1:3]
    pairs = a.reshape(c, i * j, 3) @ np.swapaxes(b.reshape(c, k * l, 3), 1, 2)      # (C, ij, kl): a_ij·b_kl
    return (pairs.reshape(c, -1) @ _product_matrix(i - 1, j - 1, k - 1, l - 1)).reshape(c, i + k - 1, j + l - 1)


@lru_cache(maxsize=32)
def _product_matrix(pa: int, qa: int, pb: int, qb: int) -> np.ndarray:
    """((pa+1)(qa+1)(pb+1)(qb+1), (pa+pb+1)(qa+qb+1)): the products a_ij b_kl of two tensor
    Bernstein polynomials of degrees (pa, qa) and (pb, qb) onto their product's coefficients."""
    w = np.einsum("ikm,jln->ijklmn", _product_weights(pa, pb), _product_weights(qa, qb))
    w = w.reshape((pa + 1) * (qa + 1) * (pb + 1) * (qb + 1), -1)
    w.setflags(write=False)                     # (shared, read only)
    return w


def _raise(x, shape):
    """Bernstein coefficients x (C, i, j, 3) raised to the degrees of ``shape`` (i', j')."""
    x = np.matmul(_elevation(x.shape[1] - 1, shape[0] - 1), x.reshape(len(x), x.shape[1], -1))
    return np.matmul(_elevation(x.shape[2] // 3 - 1, shape[1] - 1), x.reshape(len(x), shape[0], -1, 3))


def _affine(forms):
    """Coefficients affine in q, (C, i, j, 4) each (constant, then the factors of −q), stacked
    for :func:`_at_points`: (constant (m, C), factors of q (C, m, 3)), m = Σ i·j."""
    flat = np.concatenate([f.reshape(len(f), -1, 4) for f in forms], axis=1)
    return np.ascontiguousarray(flat[..., 0].T), np.ascontiguousarray(-flat[..., 1:])


def _at_points(affine, q, cells):
    """(m, P) the coefficients ``affine`` (from :func:`_affine`; a constant None: none) at
    points q (P, 3) for cells (P,) given cell by cell (non-decreasing): one matrix product per
    cell, then the constants of all pairs' cells added at once (one gather, not one strided add
    per cell). Coefficient-major, so that the bounds over a cell's coefficients reduce along the
    long, contiguous axis."""
    const, gain = affine
    qt = np.ascontiguousarray(q.T)
    out = np.empty((gain.shape[1], len(q)))
    ends = np.searchsorted(cells, np.arange(len(gain) + 1)).tolist()
    for c in range(len(gain)):
        a, b = ends[c], ends[c + 1]
        if a < b:
            np.matmul(gain[c], qt[:, a:b], out=out[:, a:b])
    if const is not None:
        out += np.take(const, cells, axis=1)
    return out


class PatchClosest:
    """Closest-point search on one surface (see the module docstring).

    ``cv`` (n_u, n_v, 3), Maya knots and degrees (>= 2 each)."""

    #: cells per span and direction: the start samples, the certificate's
    START_PIECES, CERT_PIECES = 3, 2
    #: halvings of a certificate cell where the corner test does not settle it whole (only the
    #: pairs still open are halved again, so a deeper level costs little next to a box level,
    #: whose fixed cost is about a millisecond)
    DEPTH = 4
    #: box edges tried (half a certificate cell's extent, then halved), before each query's own
    BOX_LEVELS = 2

    def __init__(self, cv, knots_u, knots_v, degree_u: int, degree_v: int, iterations: int = 30):
        self.cv, self.knots_u, self.knots_v = cv, knots_u, knots_v
        self.pu, self.pv, self.iterations = int(degree_u), int(degree_v), iterations
        ku, kv = _prepare(knots_u, self.pu), _prepare(knots_v, self.pv)
        su, sv = _span_polys(ku), _span_polys(kv)
        self.bu, self.bv, self.ihu, self.ihv = su.breaks, sv.breaks, su.inv_h, sv.inv_h
        self.ulo, self.uhi, self.vlo, self.vhi = ku.lo, ku.hi, kv.lo, kv.hi
        self.n_v = len(sv.inv_h)
        self.n_patch = len(su.inv_h) * self.n_v
        self.monomial_rows = self._monomial_rows(su, sv)
        # each patch's parameter rectangle, patch by patch (u-major): (patches,) each
        self.patch_u0, self.patch_v0 = np.repeat(self.bu[:-1], self.n_v), np.tile(self.bv[:-1], len(su.inv_h))
        self.patch_u1, self.patch_v1 = np.repeat(self.bu[1:], self.n_v), np.tile(self.bv[1:], len(su.inv_h))
        self.patch_hu, self.patch_hv = np.repeat(self.ihu, self.n_v), np.tile(self.ihv, len(su.inv_h))
        self.cv_scale = float(np.abs(cv).max(initial=0.0))
        self.on_surface2 = on_surface_tolerance2(cv)
        self.creased = _creased(knots_u, self.pu) or _creased(knots_v, self.pv)    # (certifies nothing then)
        self._start_samples()
        self._certificate_cells(ku, kv)

    def _monomial_rows(self, su, sv):
        """(patches, 18, (p_u+1)(p_v+1)): per patch the rows of S and its partials (the order of
        ``_S`` …, global parameters) as combinations of the monomials t_u^k t_v^l of its local
        parameters (k-major): an evaluation is one matrix product against those monomials."""
        pu, pv = self.pu, self.pv
        iu = su.first[:, None] + np.arange(pu + 1)
        iv = sv.first[:, None] + np.arange(pv + 1)
        block = self.cv[iu[:, None, :, None], iv[None, :, None, :]]              # (Su, Sv, p_u+1, p_v+1, 3)
        coef = np.einsum("ska,tlb,stabd->stdkl", su.coeff, sv.coeff, block)     # power coefficients
        h_u, h_v = su.inv_h[:, None, None, None, None], sv.inv_h[None, :, None, None, None]   # local → global
        rows = np.zeros(coef.shape[:2] + (6, 3, pu + 1, pv + 1))
        for i, (a, b) in enumerate(((0, 0), (0, 1), (0, 2), (1, 0), (1, 1), (2, 0))):   # (the rows' order)
            # ∂^a/∂t_u^a ∂^b/∂t_v^b t_u^k t_v^l = k!/(k−a)! · l!/(l−b)! · t_u^(k−a) t_v^(l−b)
            fu = np.array([float(perm(k, a)) for k in range(a, pu + 1)])[:, None]
            fv = np.array([float(perm(l, b)) for l in range(b, pv + 1)])
            rows[:, :, i, :, :pu + 1 - a, :pv + 1 - b] = coef[..., a:, b:] * (fu * fv) * (h_u ** a * h_v ** b)
        return rows.reshape(self.n_patch, 18, (pu + 1) * (pv + 1))

    def _start_samples(self):
        """The start's samples: the centres of each span cut into ``START_PIECES`` both ways,
        their parameters (K,) each, evaluations (18, K) and the rows (K, 5) that give their
        squared distances to queries as one matrix product (:meth:`_nearest_sample`)."""
        bu = _sample_params(self.knots_u, self.pu, self.START_PIECES)
        bv = _sample_params(self.knots_v, self.pv, self.START_PIECES)
        uc, vc = 0.5 * (bu[:-1] + bu[1:]), 0.5 * (bv[:-1] + bv[1:])
        self.sample_u, self.sample_v = np.repeat(uc, len(vc)), np.tile(vc, len(uc))
        self.sample_e = self.evaluate(self.sample_u, self.sample_v)
        s = self.sample_e[_S]
        # |S_k − q|² = |S_k|² − 2 S_k·q + |q|²: against the rows (q, 1, |q|²) of the queries
        self.sample_rows = np.concatenate([-2.0 * s.T, components_dot(s, s)[:, None], np.ones((len(uc) * len(vc), 1))],
                                          axis=1)
        k = len(self.sample_u)
        self.sample_bits = max(int(k - 1).bit_length(), 1)

    def _certificate_cells(self, ku, kv):
        """The certificate's cells (u-major): their index in u and v, the bounding boxes of their
        Bézier nets, and the Hessian entries' Bernstein coefficients, affine in q: (C, i, j, 4)
        each for H_uu, H_vv, H_uv, the last axis (constant, −q_x, −q_y, −q_z factors)."""
        pu, pv, pieces = self.pu, self.pv, self.CERT_PIECES
        bu = _sample_params(self.knots_u, pu, pieces)
        bv = _sample_params(self.knots_v, pv, pieces)
        self.cert_bu, self.cert_bv = bu, bv
        nu, nv = len(bu) - 1, len(bv) - 1
        self.cert_iu, self.cert_iv = np.divmod(np.arange(nu * nv), nv)
        m = _bezier_cell_rows(ku, pieces, kv, pieces)
        nets = (m @ self.cv.reshape(-1, 3)).reshape(-1, pu + 1, pv + 1, 3)       # (C, p_u+1, p_v+1, 3)
        self.cert_lo, self.cert_hi = nets.min(axis=(1, 2)), nets.max(axis=(1, 2))   # (C, 3)
        # the first box edge: half a cell's mean extent
        self.box_edge = 0.5 * float(np.mean(np.max(self.cert_hi - self.cert_lo, axis=1))) + 1e-300
        # partials' nets in the cell's own parameters (a positive rescaling keeps definiteness)
        n_u, n_v = pu * np.diff(nets, axis=1), pv * np.diff(nets, axis=2)
        n_uu, n_vv = (pu - 1) * np.diff(n_u, axis=1), (pv - 1) * np.diff(n_v, axis=2)
        n_uv = pv * np.diff(n_u, axis=2)
        self.forms = []
        for first, second, third in ((n_u, n_u, n_uu), (n_v, n_v, n_vv), (n_u, n_v, n_uv)):
            const = _product(first, second)                                      # S_a·S_b
            const += _product(third, nets)                                      # + S_ab·S
            form = np.empty(const.shape + (4,))
            form[..., 0] = const
            form[..., 1:] = _raise(third, const.shape[1:])                      # − S_ab·q
            self.forms.append(form)
        self.hessian = _affine(self.forms)
        self.splits = [(_split(f.shape[1] - 1), _split(f.shape[2] - 1)) for f in self.forms]
        # the gradient's components S_u·(S − q), S_v·(S − q), likewise (C, i, j, 4) each
        slopes = []
        for first in (n_u, n_v):
            const = _product(first, nets)
            form = np.empty(const.shape + (4,))
            form[..., 0] = const
            form[..., 1:] = _raise(first, const.shape[1:])
            slopes.append(form)
        self.slopes, self.slope_u_size = _affine(slopes), slopes[0].shape[1] * slopes[0].shape[2]
        self.slope_spread = (None, np.abs(self.slopes[1]))                      # (their bounds over a box)
        # the domain edges each cell touches: low u, high u, low v, high v
        self.cert_edges = (self.cert_iu == 0, self.cert_iu == nu - 1, self.cert_iv == 0, self.cert_iv == nv - 1)

    # ---- evaluation
    def _patch_of(self, u, v):
        """(n,) patch index of clamped parameters and their local parameters (n,) each."""
        iu, iv = _span_of(u, self.bu), _span_of(v, self.bv)
        tu = (u - self.bu[iu]) * self.ihu[iu]
        tv = (v - self.bv[iv]) * self.ihv[iv]
        return iu * self.n_v + iv, iu, iv, tu, tv

    def evaluate(self, u, v):
        """(18, n) S, S_v, S_vv, S_u, S_uv, S_uu (coordinate rows; see ``_S`` …) at clamped
        (u, v) (n,): patch by patch, each patch's parameters one slice where they come grouped
        by patch, else gathered."""
        patch, iu, iv, tu, tv = self._patch_of(u, v)
        out = np.empty((18, len(u)))
        if self.n_patch == 1:
            self._evaluate_patch(0, tu, tv, out)
            return out
        if len(u) < 2 or bool(np.all(patch[1:] >= patch[:-1])):
            ends = np.searchsorted(patch, np.arange(self.n_patch + 1))
            for p in np.flatnonzero(np.diff(ends)):
                at = slice(ends[p], ends[p + 1])
                self._evaluate_patch(p, tu[at], tv[at], out[:, at])
            return out
        for p in np.flatnonzero(np.bincount(patch, minlength=self.n_patch)):
            sel = np.flatnonzero(patch == p)
            part = np.empty((18, len(sel)))
            self._evaluate_patch(p, tu[sel], tv[sel], part)
            out[:, sel] = part
        return out

    def _evaluate_grouped(self, u, v, ends):
        """:meth:`evaluate` for parameters (n,) grouped by patch, patch p's at ``ends[p]:ends[p+1]``
        (:meth:`_group`): the local parameters and their monomials for all patches at once (the
        patches' origins and scales repeated over their slices), then one matrix product per patch."""
        counts = np.diff(ends)
        tu = (u - np.repeat(self.patch_u0, counts)) * np.repeat(self.patch_hu, counts)
        tv = (v - np.repeat(self.patch_v0, counts)) * np.repeat(self.patch_hv, counts)
        monomials = self._monomials(tu, tv)
        out = np.empty((18, len(u)))
        for p in np.flatnonzero(counts):
            at = slice(ends[p], ends[p + 1])
            np.matmul(self.monomial_rows[p], monomials[:, at], out=out[:, at])
        return out

    def _monomials(self, tu, tv):
        """((p_u+1)(p_v+1), n) the monomials t_u^k t_v^l (k-major) of local parameters tu, tv (n,)."""
        n = len(tu)
        pw_u, pw_v = np.empty((self.pu + 1, 1, n)), np.empty((1, self.pv + 1, n))
        for pw, t, deg in ((pw_u[:, 0], tu, self.pu), (pw_v[0], tv, self.pv)):
            pw[0] = 1.0
            pw[1] = t
            for k in range(2, deg + 1):
                np.multiply(pw[k - 1], t, out=pw[k])
        return (pw_u * pw_v).reshape(-1, n)

    def _evaluate_patch(self, p, tu, tv, out):
        """Fill ``out`` (18, n) for local parameters tu, tv (n,) of patch ``p``: the monomials
        t_u^k t_v^l, then one matrix product (:meth:`_monomial_rows`)."""
        np.matmul(self.monomial_rows[p], self._monomials(tu, tv), out=out)

    def _group(self, u, v, ends=None):
        """Grouping by patch for :meth:`_evaluate_grouped`: ``(None, ends)`` where parameters
        (u, v) (n,) already grouped as ``ends`` each lie in their slice's patch (on its
        boundary counts), else (permutation (n,) that groups them, its ends (patches + 1,))."""
        if ends is not None:
            for p in np.flatnonzero(np.diff(ends)):
                uu, vv = u[ends[p]:ends[p + 1]], v[ends[p]:ends[p + 1]]
                if (uu.min() < self.patch_u0[p] or uu.max() > self.patch_u1[p]
                        or vv.min() < self.patch_v0[p] or vv.max() > self.patch_v1[p]):
                    break
            else:
                return None, ends
        if self.n_patch == 1:
            return np.arange(len(u)), np.array([0, len(u)])
        patch = _span_of(u, self.bu) * self.n_v + _span_of(v, self.bv)
        order = np.argsort(patch.astype(np.int16) if self.n_patch < 2 ** 15 else patch, kind="stable")
        return order, np.searchsorted(patch[order], np.arange(self.n_patch + 1))

    # ---- Newton
    def _step(self, e, r, u, v):
        """The projected Newton step (du, dv) (n,) at (u, v) from an evaluation ``e`` (18, n)
        there and the residual r = S − q (3, n), and whether it is a Newton step (``curved``:
        the Hessian positive definite, else a gradient step). A coordinate on a domain bound
        whose descent points out is held: a 1-D step in the other."""
        n = len(u)
        # S_v·r, S_vv·r, S_u·r, S_uv·r, S_uu·r
        g_v, c, g_u, b, a = np.einsum("kdn,dn->kn", e[3:18].reshape(5, 3, n), r)
        su, sv = e[_SU], e[_SV]
        m_uu, m_vv = np.einsum("dn,dn->n", su, su), np.einsum("dn,dn->n", sv, sv)
        a += m_uu
        b += np.einsum("dn,dn->n", su, sv)
        c += m_vv
        ac = a * c
        det = ac - b * b
        curved = (det > 1e-14 * np.abs(ac)) & (a > 0.0)
        if np.all(curved):                      # (the common case: Newton steps only)
            det = 1.0 / det
            du, dv = (c * g_u - b * g_v) * det, (a * g_v - b * g_u) * det
        else:
            g_uu, g_vv = np.maximum(m_uu, _EPS), np.maximum(m_vv, _EPS)
            det = np.where(curved, det, 1.0)
            du = np.where(curved, (c * g_u - b * g_v) / det, g_u / g_uu)
            dv = np.where(curved, (a * g_v - b * g_u) / det, g_v / g_vv)
        if u.min() > self.ulo and u.max() < self.uhi and v.min() > self.vlo and v.max() < self.vhi:
            return du, dv, curved               # (nothing on a bound)
        hold_u = ((u <= self.ulo) & (g_u > 0.0)) | ((u >= self.uhi) & (g_u < 0.0))
        hold_v = ((v <= self.vlo) & (g_v > 0.0)) | ((v >= self.vhi) & (g_v < 0.0))
        if np.any(hold_u | hold_v):
            g_uu, g_vv = np.maximum(m_uu, _EPS), np.maximum(m_vv, _EPS)
            pos_a, pos_c = a > 0.0, c > 0.0
            dv = np.where(hold_u, g_v / np.where(pos_c, c, g_vv), dv)
            du = np.where(hold_v, g_u / np.where(pos_a, a, g_uu), du)
            du[hold_u], dv[hold_v] = 0.0, 0.0
            curved = np.where(hold_u, pos_c | hold_v, np.where(hold_v, pos_a, curved))
        return du, dv, curved

    @staticmethod
    def _expand(e, du, dv):
        """S, S_u, S_v (9, n) at a step (du, dv) (n,) from an evaluation ``e`` (18, n) on its
        second-order Taylor expansion (errors ~step³ and ~step²)."""
        out = np.empty((9, len(du)))
        su, sv, suu, suv, svv = e[_SU], e[_SV], e[_SUU], e[_SUV], e[_SVV]
        np.add(su, suu * du + suv * dv, out=out[_OUT_SU])
        np.add(sv, suv * du + svv * dv, out=out[_OUT_SV])
        np.add(e[_S], 0.5 * ((su + out[_OUT_SU]) * du + (sv + out[_OUT_SV]) * dv), out=out[_OUT_S])
        return out

    def _clamp(self, u, v):
        return np.minimum(np.maximum(u, self.ulo), self.uhi), np.minimum(np.maximum(v, self.vlo), self.vhi)

    def newton(self, q, u, v, e=None):
        """Projected 2-D Newton on f from (u, v) (n,) for queries ``q`` (3, n), ``e`` (18, n) the
        evaluation there if known (the start's samples). Returns (u, v, S, S_u, S_v at the
        result (9, n), f = dist² (n,), converged (n,) bool).

        The working rows (still iterating) are kept grouped by patch for the evaluations,
        regrouped where a step leaves its patch; ``at`` maps them to the queries."""
        tol_u, tol_v = 1e-9 * (self.uhi - self.ulo), 1e-9 * (self.vhi - self.vlo)
        taylor_u, taylor_v = 1e-6 * (self.uhi - self.ulo), 1e-6 * (self.vhi - self.vlo)
        n = len(u)
        if not n:
            return np.zeros(0), np.zeros(0), np.zeros((9, 0)), np.zeros(0), np.zeros(0, dtype=bool)
        u, v = self._clamp(u, v)
        at, ends = np.arange(n), None
        if e is None:
            order, ends = self._group(u, v)
            at, q, u, v = order, np.take(q, order, axis=1), u[order], v[order]
            e = self._evaluate_grouped(u, v, ends)
        r = e[_S] - q
        f = np.einsum("dn,dn->n", r, r)
        pieces = []                             # the results, piece by piece (a gather puts them in order)

        def finish(rows, uu, vv, ee, ff, converged=True):   # working rows ``rows`` are done
            pieces.append((at[rows], uu, vv, ee, ff, np.full(len(uu), converged)))

        def keep(rows, *arrays):                # the working rows ``rows`` only (in order: grouping kept)
            return [np.take(x, rows, axis=-1) for x in arrays]

        on = f <= self.on_surface2
        if np.any(on):
            k = np.flatnonzero(on)
            finish(k, u[k], v[k], e[_FIRST[:, None], k], f[k])
            rows = np.flatnonzero(~on)
            ends = None if ends is None else np.searchsorted(rows, ends)
            at, u, v, f, q, e, r = keep(rows, at, u, v, f, q, e, r)
        for _ in range(self.iterations):
            if not len(at):
                break
            du, dv, curved = self._step(e, r, u, v)
            cu, cv_ = self._clamp(u - du, v - dv)
            small = curved & (np.abs(du) <= taylor_u) & (np.abs(dv) <= taylor_v)
            if np.any(small):
                # converged: the step on the second-order expansion at hand (error ~step³)
                k = np.flatnonzero(small)
                every = len(k) == len(at)
                ek, qk = (e, q) if every else (np.take(e, k, axis=1), np.take(q, k, axis=1))
                new = self._expand(ek, cu[k] - u[k], cv_[k] - v[k])
                rk = new[_OUT_S] - qk
                fk = np.einsum("dn,dn->n", rk, rk)
                take = fk <= f[k] + 1e-13 * (1.0 + f[k])
                if np.all(take):
                    finish(k, cu[k], cv_[k], new, fk)
                else:
                    finish(k[take], cu[k[take]], cv_[k[take]], new[:, take], fk[take])
                    stay = k[~take]
                    finish(stay, u[stay], v[stay], ek[_FIRST][:, ~take], f[stay])
                if every:
                    break
                rows = np.flatnonzero(~small)
                ends = None if ends is None else np.searchsorted(rows, ends)
                at, u, v, f, q, du, dv, cu, cv_ = keep(rows, at, u, v, f, q, du, dv, cu, cv_)
                if not len(at):
                    break
            order, ends = self._group(cu, cv_, ends)
            if order is not None:
                at, u, v, f, q, du, dv, cu, cv_ = keep(order, at, u, v, f, q, du, dv, cu, cv_)
            # line search: the full step, halved where it does not lower f
            ne = self._evaluate_grouped(cu, cv_, ends)
            nr = ne[_S] - q
            nf = np.einsum("dn,dn->n", nr, nr)
            worse = np.flatnonzero(nf > f + 1e-13 * (1.0 + f))
            for _halving in range(40):
                if not len(worse):
                    break
                du[worse] *= 0.5
                dv[worse] *= 0.5
                hu, hv = self._clamp(u[worse] - du[worse], v[worse] - dv[worse])
                he = self.evaluate(hu, hv)
                hr = he[_S] - q[:, worse]
                hf = np.einsum("dn,dn->n", hr, hr)
                ok = hf <= f[worse] + 1e-13 * (1.0 + f[worse])
                got = worse[ok]
                cu[got], cv_[got], ne[:, got], nr[:, got], nf[got] = hu[ok], hv[ok], he[:, ok], hr[:, ok], hf[ok]
                worse = worse[~ok]
            # no lower f along a descent step: a minimum within roundoff (it stays where it is)
            if len(worse):
                cu[worse], cv_[worse], nf[worse] = u[worse], v[worse], f[worse]
                ne[:, worse] = self.evaluate(u[worse], v[worse])
            done = ((np.abs(cu - u) <= tol_u) & (np.abs(cv_ - v) <= tol_v)) | (nf <= self.on_surface2)
            done[worse] = True
            if np.any(done):
                k = np.flatnonzero(done)
                finish(k, cu[k], cv_[k], ne[_FIRST[:, None], k], nf[k])
                rows = np.flatnonzero(~done)
                ends = np.searchsorted(rows, ends)
                at, u, v, f, q, e, r = keep(rows, at, cu, cv_, nf, q, ne, nr)
            else:
                u, v, e, r, f = cu, cv_, ne, nr, nf
        else:
            if len(at):                          # out of iterations: not converged
                finish(np.arange(len(at)), u, v, e[_FIRST], f, converged=False)
        return self._in_order(pieces, n)

    @staticmethod
    def _in_order(pieces, n):
        """Newton's results (u, v, S/S_u/S_v (9, n), f, converged) in the queries' order from its
        pieces (query indices, then those five for them)."""
        if len(pieces) == 1:
            idx, *parts = pieces[0]
        else:
            idx = np.concatenate([p[0] for p in pieces])
            parts = [np.concatenate([p[i] for p in pieces], axis=-1) for i in range(1, 6)]
        inv = np.empty(n, dtype=np.intp)
        inv[idx] = np.arange(n)
        return tuple(np.take(x, inv, axis=-1) for x in parts)

    # ---- start
    def start(self, q):
        """The start of Newton for queries ``q`` (3, n): the nearest sample's parameters (u, v)
        (n,) each and its evaluation (18, n)."""
        best = self._nearest_sample(q)
        return self.sample_u[best], self.sample_v[best], np.take(self.sample_e, best, axis=1)

    def _nearest_sample(self, q):
        """(n,) the start sample nearest each query of ``q`` (3, n): the squared distances to
        every sample as one matrix product, query chunk by chunk, and their minimum with the
        sample's index in the lowest bits of each (a non-negative double's bits order as an
        int64 does), so distances that agree to ~1e-14 tie and the last sample of a tie wins
        (a distance within roundoff of zero may come out negative: that only reorders such
        near-ties)."""
        n, k = q.shape[1], len(self.sample_u)
        bits = self.sample_bits
        tag = (k - 1 - np.arange(k, dtype=np.int64))[:, None]          # (the last of ties wins)
        keep = np.int64(~((1 << bits) - 1))                             # (the bits above the tag)
        best = np.empty(n, dtype=np.int64)
        chunk = max(1, (1 << 21) // k)
        for lo in range(0, n, chunk):
            part = q[:, lo:lo + chunk]
            rows = np.empty((5, part.shape[1]))
            rows[:3] = part
            rows[3] = 1.0
            np.einsum("dn,dn->n", part, part, out=rows[4])
            key = (self.sample_rows @ rows).view(np.int64)              # (K, chunk) |S_k − q|²
            key &= keep
            key |= tag
            best[lo:lo + chunk] = key.min(axis=0)
        best &= (1 << bits) - 1
        return (k - 1) - best

    # ---- certificate
    def certify(self, q, u, v, f, converged):
        """(n,) bool: the results (u, v, f = dist²) of queries ``q`` (3, n) are global minima
        (module docstring: per box of query space; the queries of boxes the test leaves open
        go into boxes of half the edge, up to ``BOX_LEVELS`` times). On a creased surface only
        the queries on it (:func:`_creased`)."""
        ok = f <= self.on_surface2
        check = np.flatnonzero(converged & ~ok) if not self.creased else np.zeros(0, dtype=np.intp)
        edge = self.box_edge
        for level in range(self.BOX_LEVELS + 1):
            if not len(check):
                break
            # (the last level: each query its own box of no size, the sharpest test)
            every = len(check) == len(f)
            good = self._certify_boxes(q if every else np.take(q, check, axis=1), u if every else u[check],
                                       v if every else v[check], np.sqrt(f if every else f[check]),
                                       edge if level < self.BOX_LEVELS else None)
            ok[check[good]] = True
            check = check[~good]
            edge *= 0.5
        return ok

    def _certify_boxes(self, q, u, v, dist, edge):
        """(n,) bool: the box test for queries q (3, n) whose results (u, v) (n,) each lie
        ``dist`` (n,) away, in boxes of ``edge`` (None: each query its own box, its only
        corner). A query passes when its box does and its result lies in the box's rectangle
        of cells (a box with no cell left passes nothing)."""
        if edge is None:
            corners = q.T
            box, at = np.arange(len(corners)), np.arange(len(corners))[:, None]
            pad = 1e-12 * (1.0 + np.abs(corners))
            lo, hi = corners - pad, corners + pad
        else:
            box, corners, at, lo, hi = self._boxes(q, edge)
        far = np.zeros(len(lo))
        np.maximum.at(far, box, dist)                                            # d_b
        # cells whose Bézier box comes within d_b of the query box may hold a closer point
        gap = np.maximum(np.maximum(self.cert_lo[None] - hi[:, None], lo[:, None] - self.cert_hi[None]), 0.0)
        lb = np.sqrt(np.einsum("bcd,bcd->bc", gap, gap))                         # (B, C)
        near = lb <= (far * (1.0 + 1e-12) + 1e-12 * (1.0 + self.cv_scale))[:, None]
        near &= ~self._no_minimum(near, lo, hi)
        iu, iv = self.cert_iu, self.cert_iv
        big = len(iu)
        u0 = np.where(near, iu, big).min(axis=1)
        u1 = np.where(near, iu, -1).max(axis=1)
        v0 = np.where(near, iv, big).min(axis=1)
        v1 = np.where(near, iv, -1).max(axis=1)
        inside = (iu >= u0[:, None]) & (iu <= u1[:, None]) & (iv >= v0[:, None]) & (iv <= v1[:, None])
        # every corner of the box, against every cell of its rectangle
        need = np.zeros((len(corners), big), dtype=bool)
        rows, cells = np.nonzero(inside)
        need[at[rows], cells[:, None]] = True
        pc, pv_ = np.nonzero(need.T)                                             # cell by cell
        positive = np.zeros_like(need)
        positive[pv_, pc] = self._convex(corners[pv_], pc)
        box_ok = ~(inside & ~positive[at].all(axis=1)).any(axis=1) & near.any(axis=1)
        last_u, last_v = len(self.cert_bu) - 2, len(self.cert_bv) - 2
        u0, v0 = np.minimum(u0, last_u)[box], np.minimum(v0, last_v)[box]
        u1, v1 = np.maximum(u1, 0)[box], np.maximum(v1, 0)[box]
        held = ((u >= self.cert_bu[u0]) & (u <= self.cert_bu[u1 + 1])
                & (v >= self.cert_bv[v0]) & (v <= self.cert_bv[v1 + 1]))
        return box_ok[box] & held

    def _no_minimum(self, near, lo, hi):
        """(B, C) bool for the (box, cell) pairs ``near`` marks: the cell holds no minimum of f
        for any query in the box (bounds lo, hi (B, 3)). A gradient component whose Bernstein
        coefficients keep one sign over the box keeps it over the cell for every query inside,
        so f falls toward one side of the cell, which no point of it resists unless that side is
        a domain edge. The coefficients are affine in q: over a box each lies within its value at
        the centre ± |its factors of q| · the half extent (exact bounds, a corner attains them)."""
        cells, rows = np.nonzero(near.T)                                         # cell by cell
        out = np.zeros_like(near)
        if not len(rows):
            return out
        centre = _at_points(self.slopes, 0.5 * (lo + hi)[rows], cells)           # (coefficients, pairs)
        spread = _at_points(self.slope_spread, 0.5 * (hi - lo)[rows], cells)
        low, top = centre - spread, centre + spread
        falls = np.zeros(len(rows), dtype=bool)
        for k, at in enumerate((slice(0, self.slope_u_size), slice(self.slope_u_size, None))):
            least, most = low[at].min(axis=0), top[at].max(axis=0)
            margin = 1e-12 * np.maximum(most, -least)
            # g > 0: f falls toward the low side, unless that is a domain edge; g < 0: the high side
            falls |= (least > margin) & ~self.cert_edges[2 * k][cells]
            falls |= (most < -margin) & ~self.cert_edges[2 * k + 1][cells]
        out[rows, cells] = falls
        return out

    @staticmethod
    def _boxes(q, edge):
        """Bin queries q (3, n) into the cells of a grid of ``edge`` and bound each cell's
        queries by their own axis-aligned box: (box (n,) index, the boxes' corners (V, 3), each
        box's corners' rows (B, k), its lower and upper bounds (B, 3) each, roundoff allowed).
        Along an axis where all queries agree the boxes have no thickness (k = 4 or fewer)."""
        lo = q.min(axis=1)
        extent = q.max(axis=1) - lo
        thick = extent > 0.0
        # at most _BOXES_PER_AXIS grid cells along an axis (queries spread far, a surface of no size)
        edge = np.where(thick, np.maximum(edge, extent / _BOXES_PER_AXIS), 1.0)
        count = np.where(thick, np.floor(extent / edge) + 1, 1).astype(np.int64)
        key = np.zeros(q.shape[1], dtype=np.int64)
        for d in range(3):           # axis by axis: (n,) temporaries stay small
            if thick[d]:
                key *= count[d]
                key += np.minimum((q[d] - lo[d]) * (1.0 / edge[d]), count[d] - 1.0).astype(np.int64)
        total = int(np.prod(count))
        if total <= 8 * len(key):                 # occupied grid cells by counting (no sort)
            occupied = np.bincount(key, minlength=total) > 0
            n_box = int(np.count_nonzero(occupied))
            box = (np.cumsum(occupied) - 1)[key]
        else:
            _, box = np.unique(key, return_inverse=True)
            box = box.reshape(-1)
            n_box = int(box.max()) + 1
        b_lo, b_hi = np.full((n_box, 3), np.inf), np.full((n_box, 3), -np.inf)
        for d in range(3):
            np.minimum.at(b_lo[:, d], box, q[d])
            np.maximum.at(b_hi[:, d], box, q[d])
        pick = np.array([[c[i] if thick[i] else 0 for i in range(3)]
                         for c in np.ndindex(*(2 if x else 1 for x in thick))], dtype=bool)   # (k, 3)
        corners = np.where(pick[None], b_hi[:, None], b_lo[:, None]).reshape(-1, 3)
        pad = 1e-12 * (1.0 + np.abs(b_lo))
        return box, corners, np.arange(len(corners)).reshape(n_box, -1), b_lo - pad, b_hi + pad

    def _convex(self, q, cells):
        """(P,) bool for (query point q (P, 3), certificate cell) pairs (cell by cell: ``cells``
        non-decreasing): the Hessian of f is
        positive definite on the whole cell, from the Bernstein coefficients of its entries,
        the cell halved both ways (up to ``DEPTH`` times) where they do not settle it."""
        coef = _at_points(self.hessian, q, cells)                               # (m, P)
        grids, at = [], 0
        for form in self.forms:                                                  # H_uu, H_vv, H_uv (i, j, P)
            i, j = form.shape[1:3]
            grids.append(coef[at:at + i * j].reshape(i, j, -1))
            at += i * j
        root = np.arange(len(q))
        fail = np.zeros(len(q), dtype=bool)
        for depth in range(self.DEPTH + 1):
            g_uu, g_vv, g_uv = grids
            low_uu, low_vv = g_uu.min(axis=(0, 1)), g_vv.min(axis=(0, 1))
            top_uv = np.maximum(g_uv.max(axis=(0, 1)), -g_uv.min(axis=(0, 1)))
            # (where both lows are positive, as ``good`` needs, the largest coefficient is the largest in size)
            scale = g_uu.max(axis=(0, 1)) * g_vv.max(axis=(0, 1)) + top_uv * top_uv
            good = (low_uu > 0.0) & (low_vv > 0.0) & (low_uu * low_vv > top_uv * top_uv + 1e-12 * scale)
            open_ = np.flatnonzero(~good)
            if not len(open_):
                break
            if depth == self.DEPTH:
                fail[root[open_]] = True
                break
            root = np.tile(root[open_], 4)
            grids = [self._quarter(g[:, :, open_], split) for g, split in zip(grids, self.splits)]
        return ~fail

    @staticmethod
    def _quarter(g, split):
        """Bernstein coefficients (i, j, P) → those of the four quarters (i, j, 4P), quarter k
        of pair p at k·P + p."""
        su, sv = split
        i, j, n = g.shape
        halves = (su.reshape(2 * i, i) @ g.reshape(i, j * n)).reshape(2, 1, i, j, n)     # (s, ·, a, c, p)
        quarters = np.matmul(sv[None, :, None], halves)                                  # (s, t, a, b, p)
        return quarters.transpose(2, 3, 0, 1, 4).reshape(i, j, 4 * n)

    # ---- search
    def search(self, q, u0=None, v0=None):
        """Certified closest points of queries ``q`` (n, 3), Newton from (u0, v0) (n,) each or
        from :meth:`start`: (u, v, S, S_u, S_v there (9, n), f = dist² (n,), certified (n,)
        bool)."""
        qt = np.ascontiguousarray(q.T)
        if u0 is None:
            u, v, e, f, conv = self.newton(qt, *self.start(qt))
        else:
            u, v, e, f, conv = self.newton(qt, np.asarray(u0, dtype=np.float64), np.asarray(v0, dtype=np.float64))
        return u, v, e, f, self.certify(qt, u, v, f, conv)


def _creased(knots, degree: int) -> bool:
    """Whether an interior knot has multiplicity >= ``degree`` (Maya ``knots``): the surface is
    only C⁰ across it, so f can have a kink minimum there, which neither the gradient test
    (it sees a cell's own slope only) nor the convexity test (it holds cell by cell) accounts for."""
    k = np.asarray(knots, dtype=np.float64)
    inner = _span_polys(_prepare(knots, degree)).breaks[1:-1]
    return bool(np.any(np.count_nonzero(k[None, :] == inner[:, None], axis=1) >= degree))


def solve_patch(cv, q, knots_u, knots_v, degree_u: int, degree_v: int, samples_per_span: int, iterations: int,
                guess=None):
    """Closest points of queries q (N, 3) on a surface :func:`patch_solvable` accepts (``cv``
    (n_u, n_v, 3)): (u, v, pos (N, 3), dist² (N,), partials (2, N, 3) = S_u, S_v). ``guess`` =
    (u0, v0) (N,) each or None: Newton from there, and the queries it leaves uncertified from
    the start (kept where closer). The queries the certificate leaves open get the general
    search of :class:`autorig.math.nurbs_search.SurfaceSearch` (its result kept where closer);
    ``iterations`` bounds the Newton steps of both. A surface with a crease (an interior knot
    of multiplicity >= the degree, either way) gets the general search for every query, from
    the guess if given, exactly as a surface this path does not take."""
    if _creased(knots_u, degree_u) or _creased(knots_v, degree_v):   # (before building what it would not use)
        n = len(q)
        out = (np.zeros(n), np.zeros(n), np.zeros((n, 3)), np.full(n, np.inf), np.zeros((2, n, 3)))
        _keep_closer_general(out, np.arange(n), cv, q, knots_u, knots_v, degree_u, degree_v, samples_per_span,
                             iterations, guess)
        return out
    search = PatchClosest(cv, knots_u, knots_v, degree_u, degree_v, iterations)
    if guess is None:
        u, v, e, f, ok = search.search(q)
    else:
        u, v, e, f, ok = search.search(q, guess[0], guess[1])
        redo = np.flatnonzero(~ok)
        if len(redo):
            su, sv, se, sf, sok = search.search(q[redo])
            pick = (sf < f[redo]) | sok
            at = redo[pick]
            u[at], v[at], e[:, at], f[at], ok[at] = su[pick], sv[pick], se[:, pick], sf[pick], sok[pick]
    pos = np.ascontiguousarray(e[_OUT_S].T)
    part = np.stack([e[_OUT_SU].T, e[_OUT_SV].T])
    _keep_closer_general((u, v, pos, f, part), np.flatnonzero(~ok), cv, q, knots_u, knots_v, degree_u, degree_v,
                         samples_per_span, iterations)
    return u, v, pos, f, part
