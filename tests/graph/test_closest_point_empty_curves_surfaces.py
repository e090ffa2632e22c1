"""Curves and surfaces on zero queries: empty results shaped like the queries, on every path.

An empty batch (no parameters, no query points, an animated shape of no frames) must come
back as empty arrays of the shapes a non-empty batch has, whichever solver the shape takes:
the constant ruled and bicubic solvers, the general search (rational, periodic, bilinear), and
an animated surface's per-frame search. (Each of these raised numpy's reshape or reduction
errors before.) The mesh's side is in ``test_closest_point_empty.py``.
"""

from __future__ import annotations

import numpy as np
import pytest

from autorig.graph.data import NurbsCurveData, NurbsSurfaceData
from autorig.math import nurbs

rng = np.random.default_rng(0)
CVS = rng.normal(size=(5, 5, 3))
CVS[..., 0] += np.arange(5)[:, None]
CVS[..., 1] += np.arange(5)

SURFACES = {
    "bicubic": NurbsSurfaceData.uniform(CVS, 3, 3),
    "ribbon": NurbsSurfaceData.uniform(CVS[:2], 1, 3),
    "rational": NurbsSurfaceData.uniform(CVS, 3, 3, weights=rng.uniform(0.5, 2, (5, 5))),
    "periodic": NurbsSurfaceData.uniform(np.concatenate([CVS, CVS[:3]]), 3, 3, form_u=2),
    "bilinear": NurbsSurfaceData.uniform(CVS, 1, 1),
    "rational ribbon": NurbsSurfaceData.uniform(CVS[:, :2], 3, 1, weights=rng.uniform(0.5, 2, (5, 2))),
    "animated, 0 frames": NurbsSurfaceData.uniform(np.zeros((0, 5, 5, 3)) + CVS, 3, 3),
    "animated ribbon, 0 frames": NurbsSurfaceData.uniform(np.zeros((0, 2, 5, 3)) + CVS[:2], 1, 3),
}


def test_curve_derivatives_of_no_parameters():
    cv = rng.normal(size=(6, 3))
    d = nurbs.curve_derivatives(cv, nurbs.uniform_maya_knots(6, 3, "open"), 3, np.zeros(0), 2)
    assert d.shape == (3, 0, 3)


def test_closest_point_on_an_animated_curve_of_no_frames():
    u, pos, d = NurbsCurveData.uniform(rng.normal(size=(0, 6, 3)), 3).closest_point(np.zeros(3))
    assert (u.shape, pos.shape, d.shape) == ((0,), (0, 3), (0,))


@pytest.mark.parametrize("name", SURFACES)
@pytest.mark.parametrize("coherent", [False, True])
def test_closest_point_on_a_surface_of_no_queries(name, coherent):
    surface = SURFACES[name]
    q = np.zeros(3) if surface.frames is not None else np.zeros((0, 3))
    r = surface.closest_point_coherent(q) if coherent else surface.closest_point(q)
    assert [a.shape for a in r] == [(0,), (0,), (0, 3), (0,)]


@pytest.mark.parametrize("shape", [(0, 3), (2, 0, 3)])
def test_closest_point_on_surface_of_no_queries_with_partials(shape):
    s = SURFACES["rational"]
    r = nurbs.closest_point_on_surface(s.cvs, s.knots_u, s.knots_v, s.degree_u, s.degree_v, np.zeros(shape),
                                       weights=s.weights, partials=True)
    lead = shape[:-1]
    assert [a.shape for a in r] == [lead, lead, shape, lead, shape, shape]
