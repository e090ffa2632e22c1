"""The bundled specs load and compile, reproduce their rest pose, and scale globally without
stretching anything (every component at once)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from autorig.pipeline import compile_spec
from component_rigs import column_scales, worlds

SPECS = sorted((Path(__file__).resolve().parents[2] / "specs").glob("*.yaml"))


@pytest.fixture(scope="module", params=[p.name for p in SPECS])
def bundled(request):
    return compile_spec(SPECS[[p.name for p in SPECS].index(request.param)])


def test_there_are_at_least_three_bundled_specs():
    assert {"biped.yaml", "tentacle.yaml", "critter.yaml"} <= {p.name for p in SPECS}


def test_bundled_spec_compiles_at_rest(bundled):
    w = worlds(bundled, bundled.deform_joints)
    for joint in bundled.deform_joints:
        np.testing.assert_allclose(w[joint][0], bundled.rest.world[bundled.rest.index(joint)], atol=1e-9)


def test_helper_transforms_placed_rigidly_have_unit_scale_exactly(bundled):
    # The bundled specs place every helper transform with a rigid frame: each scale must be
    # exactly 1 (1 ± ulp from the decomposition would make the graph treat it as scaled).
    g = bundled.graph
    scales = {n: np.asarray(g.get_attr(f"{n}.scale")) for n in g.nodes("transform")}
    assert scales
    near = {n: s for n, s in scales.items() if np.all(np.abs(s - 1.0) < 1e-9)}
    assert len(near) == len(scales), sorted(set(scales) - set(near))[:5]
    assert all(np.array_equal(s, np.ones(3)) for s in near.values()), \
        [(n, s.tolist()) for n, s in near.items() if not np.array_equal(s, np.ones(3))][:5]


def _animated_inputs(rig, n, rng):
    """Random values for every translate/rotate channel and a few attributes, n frames."""
    inputs = {}
    for name, ch in sorted(rig.channels.items()):
        attr = name.rsplit(".", 1)[1]
        if attr == "rotate":
            inputs[ch.plug] = rng.uniform(-25, 25, (n, 3))
        elif attr == "translate":
            inputs[ch.plug] = rng.uniform(-0.04, 0.04, (n, 3))
        elif attr in ("softness",):
            inputs[ch.plug] = rng.uniform(8.0, 10.0, n)
        elif attr in ("stretchy", "ik_fk_blend"):
            inputs[ch.plug] = rng.uniform(0.0, 1.0, n)
    return inputs


def test_global_scale_scales_positions_and_never_stretches(bundled):
    rig = bundled
    n = 12
    inputs = _animated_inputs(rig, n, np.random.default_rng(5))
    scale_plug = next(ch.plug for name, ch in rig.channels.items() if name.endswith(".global_scale"))
    translate_plug = next(ch.plug for name, ch in rig.channels.items() if name.endswith(".root.translate"))
    inputs[translate_plug] = np.zeros((n, 3))   # scale about the origin
    plugs = [f"{j}.worldMatrix" for j in rig.deform_joints] + [f"{j}.scale" for j in rig.deform_joints]
    one = rig.graph.evaluate(plugs, inputs=dict(inputs, **{scale_plug: np.ones(n)}))
    factor = 2.5
    big = rig.graph.evaluate(plugs, inputs=dict(inputs, **{scale_plug: np.full(n, factor)}))
    # 1e-7: a two-bone solve near full extension takes sin α from cos α ≈ 1, which turns the
    # rounding of cos α (1e-16) into ~1e-8 of the bone length; a stretch bug would be millimetres
    for joint in rig.deform_joints:
        a, b = np.asarray(one[f"{joint}.worldMatrix"]), np.asarray(big[f"{joint}.worldMatrix"])
        np.testing.assert_allclose(b[:, :3, 3], factor * a[:, :3, 3], atol=1e-7, err_msg=joint)
        np.testing.assert_allclose(b[:, :3, :3], factor * a[:, :3, :3], atol=1e-7, err_msg=joint)
        np.testing.assert_allclose(np.asarray(big[f"{joint}.scale"]), np.asarray(one[f"{joint}.scale"]),
                                   atol=1e-12, err_msg=joint)
        np.testing.assert_allclose(column_scales(b), factor * column_scales(a), atol=1e-7, err_msg=joint)
