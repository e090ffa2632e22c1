"""Session-4 fast paths of the constraints, against independent constructions.

scaleConstraint runs on per-axis component arrays (no stacked (F, n, 4, 4) copies); the
affine and rotation-factor kernels copy the rows a product reads once; the vertex normals
around a UV pin sum face normals with one tensor product. Each must give what the plain
formulas give, for random, animated and degenerate input (zero weights, zero-scale parents).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from autorig.graph import Graph
from autorig.math import components as MC
from autorig.math import orthonormalize

F = 40


def affine(rng, n=F, zero_scale_at=()):
    """Random affine matrices (n, 4, 4): rotation × non-uniform scale + shear, translation."""
    m = np.zeros((n, 4, 4))
    m[:, :3, :3] = Rotation.random(n, random_state=rng).as_matrix() * rng.uniform(0.3, 3.0, (n, 1, 3))
    m[:, :3, :3] += rng.normal(size=(n, 3, 3)) * 0.3
    m[:, :3, 3] = rng.normal(size=(n, 3))
    m[:, 3, 3] = 1.0
    for k in zero_scale_at:
        m[k, :3, :3] = 0.0
    return m


def scale_reference(pms, scales, weights, cpim, offset, rest):
    """The documented formula, one frame at a time: Σ wᵢ·|columns of Pᵢ|·sᵢ / Σ wᵢ (negative weights
    count as 0), times the row lengths of cpim and the offset; rest where the weights sum to 0."""
    out = []
    for f in range(len(weights)):
        w = np.maximum(weights[f], 0.0)
        if w.sum() <= 1e-12:
            out.append(rest)
            continue
        s = sum(wi * np.linalg.norm(pm[f, :3, :3], axis=0) * sc[f] for wi, pm, sc in zip(w / w.sum(), pms, scales))
        out.append(s * np.linalg.norm(cpim[f, :3, :3], axis=1) * offset)
    return np.array(out)


@pytest.mark.parametrize("n_targets", [1, 3])
def test_scale_constraint_equals_the_formula_frame_by_frame(n_targets):
    rng = np.random.default_rng(21)
    g = Graph()
    g.create_node("scaleConstraint", "sc")
    pms, scales, weights = [], [], rng.uniform(-0.2, 1.0, (F, n_targets))
    weights[:3] = 0.0                                   # every weight 0: the rest scale
    weights[3:5, 1:] = 0.0                              # one target alone
    for i in range(n_targets):
        pms.append(affine(rng, zero_scale_at=(7,)))
        scales.append(rng.uniform(0.5, 2.0, (F, 3)))
        g.set_attr(f"sc.target[{i}].targetParentMatrix", pms[i])
        g.set_attr(f"sc.target[{i}].targetScale", scales[i])
        g.set_attr(f"sc.target[{i}].targetWeight", weights[:, i])
    cpim = affine(rng)
    g.set_attr("sc.constraintParentInverseMatrix", cpim)
    g.set_attr("sc.offset", (1.5, 0.5, 2.0))
    g.set_attr("sc.restScale", (3.0, 4.0, 5.0))
    got = g.evaluate(["sc.constraintScale"], chunk_size=F)["sc.constraintScale"]
    expect = scale_reference(pms, scales, weights, cpim, np.array([1.5, 0.5, 2.0]), np.array([3.0, 4.0, 5.0]))
    np.testing.assert_allclose(got, expect, rtol=1e-13, atol=1e-13)
    assert np.all(np.isfinite(got))


def test_scale_constraint_constants_stay_constant_and_animated_weights_animate():
    g = Graph()
    g.create_node("scaleConstraint", "sc")
    pm = np.diag([2.0, 3.0, 0.5, 1.0])
    g.set_attr("sc.target[0].targetParentMatrix", pm)
    g.set_attr("sc.target[0].targetScale", (1.0, 2.0, 4.0))
    g.set_attr("sc.target[1].targetScale", (3.0, 3.0, 3.0))
    value = g.get_attr("sc.constraintScale")
    np.testing.assert_allclose(value, [0.5 * (2 + 3), 0.5 * (6 + 3), 0.5 * (2 + 3)])
    w = np.linspace(0.0, 1.0, 5)
    out = g.evaluate(["sc.constraintScale"], inputs={"sc.target[1].targetWeight": w})["sc.constraintScale"]
    assert out.shape == (5, 3)
    expect = (np.array([2.0, 6.0, 2.0]) + w[:, None] * 3.0) / (1.0 + w[:, None])
    np.testing.assert_allclose(out, expect, atol=1e-14)


def test_affine_components_and_orthonormal_components_equal_the_packed_matrices():
    rng = np.random.default_rng(22)
    m = affine(rng)
    lin, shift = MC.affine_components(m)
    np.testing.assert_array_equal(MC.matrix_from_components(lin), m[:, :3, :3])
    np.testing.assert_array_equal(np.stack(shift, -1), m[:, :3, 3])
    assert all(x.flags.c_contiguous for row in lin for x in row)
    m[5, :3, 0] = 0.0                                   # zero X column: the general function's fallback
    m[9, :3, 1] = 2.0 * m[9, :3, 0]                     # Y along X
    got = MC.matrix_from_components(MC.orthonormal_components(m))
    np.testing.assert_allclose(got, orthonormalize(m), atol=1e-14)
    assert np.all(np.isfinite(got))
    np.testing.assert_allclose(MC.matrix_from_components(MC.orthonormal_components(m[0]), ()), orthonormalize(m[0]),
                               atol=1e-14)
