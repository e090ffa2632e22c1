"""Several animCurves sharing key times evaluated as one (values (n, C)): each component exactly as
its own curve, for every tangent type, mixed types, stepnext, and every infinity."""

import numpy as np
import pytest

from autorig.math import AnimCurve, compute_slopes, evaluate_curve
from autorig.math.keys import TANGENT_TYPES

TIMES = np.array([0.0, 1.0, 2.5, 3.0, 5.0, 5.0 + 1e-9, 8.0])


def values(rng):
    v = rng.normal(size=(len(TIMES), 3))
    v[3, 1] = v[2, 1] + 0.01  # a near-flat pair (clamped), and an extreme on another component
    v[4, 2] = v[3, 2]
    return v


QUERY = np.linspace(-12.0, 20.0, 401)


@pytest.mark.parametrize("kind", sorted(TANGENT_TYPES))
def test_components_evaluate_as_their_own_curves(kind):
    v = values(np.random.default_rng(1))
    together = AnimCurve.from_keys(TIMES, v, kind)(QUERY)
    assert together.shape == (len(QUERY), 3)
    for c in range(3):
        np.testing.assert_array_equal(together[:, c], AnimCurve.from_keys(TIMES, v[:, c], kind)(QUERY))


@pytest.mark.parametrize("pre,post", [("constant", "linear"), ("cycle", "cycleRelative"), ("oscillate", "cycle"),
                                      ("cycleRelative", "oscillate"), ("linear", "constant")])
def test_components_and_infinities(pre, post):
    v = values(np.random.default_rng(2))
    kin = ["spline", "linear", "step", "auto", "stepnext", "clamped", "plateau"]
    kout = ["linear", "stepnext", "flat", "spline", "plateau", "auto", "step"]
    together = AnimCurve.from_keys(TIMES, v, in_tangent=kin, out_tangent=kout, pre_infinity=pre,
                                   post_infinity=post)(QUERY)
    for c in range(3):
        alone = AnimCurve.from_keys(TIMES, v[:, c], in_tangent=kin, out_tangent=kout, pre_infinity=pre,
                                    post_infinity=post)
        np.testing.assert_array_equal(together[:, c], alone(QUERY))


def test_one_tangent_type_for_every_key_gives_that_types_slopes():
    """Slopes of a key depend on its own type only: in a curve that mixes types, the keys of one
    type have the slopes a curve of only that type gives them (the per-type fast path and the
    mixed selection agree)."""
    v = values(np.random.default_rng(3))[:, 0]
    mixed = ["auto", "spline", "clamped", "plateau", "linear", "flat", "auto"]
    got_in, got_out = compute_slopes(TIMES, v, mixed, mixed)
    for kind in set(mixed):
        want_in, want_out = compute_slopes(TIMES, v, kind, kind)
        at = [i for i, k in enumerate(mixed) if k == kind]
        np.testing.assert_array_equal(got_in[at], want_in[at])
        np.testing.assert_array_equal(got_out[at], want_out[at])


def test_single_and_empty_component_curves():
    one = AnimCurve.from_keys([2.0], [[1.0, -2.0, 3.0]], "auto")
    np.testing.assert_array_equal(one(np.array([0.0, 5.0])), [[1.0, -2.0, 3.0]] * 2)
    empty = np.zeros((0, 2))
    assert evaluate_curve(np.zeros(4), np.zeros(0), empty, empty, empty).shape == (4, 2)
    # a scalar query of a component curve: one value per component
    c = AnimCurve.from_keys([0.0, 2.0], [[0.0, 10.0], [2.0, 30.0]], "linear")
    np.testing.assert_allclose(c(1.0), [1.0, 20.0])
