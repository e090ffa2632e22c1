"""Placing helper transforms and zeroing groups at a rest world matrix (``BuildContext.place``,
``rigging.transform``): the graph's world matrix afterwards is the one asked for, whatever the
node's rotate order and whoever its parent is (a deform joint, a control, the world)."""

import numpy as np
import pytest

from autorig.components.base import BuildContext
from autorig.components.rigging import transform
from autorig.math import ROTATION_ORDERS, euler_to_matrix
from component_rigs import ARM_SKELETON, rig_from


def _context():
    rig = rig_from(ARM_SKELETON + "components: []\n")
    return BuildContext(rig.spec, rig.graph, rig.rest)


def _world(angles_deg, position) -> np.ndarray:
    """A rest world matrix (4, 4): a rotation by angles about three axes (not a single-axis one,
    so that every rotate order decomposes it into different channels) and a position."""
    m = np.eye(4)
    m[:3, :3] = euler_to_matrix(np.deg2rad(np.asarray(angles_deg, float)), "zxy")
    m[:3, 3] = position
    return m


WORLD = _world((35.0, -50.0, 70.0), (0.3, 1.2, -0.4))


@pytest.mark.parametrize("order", ROTATION_ORDERS)
def test_place_honours_the_nodes_rotate_order(order):
    ctx = _context()
    grp = ctx.node("transform", "probe")
    ctx.follow(grp, "lowerarm")
    ctx.graph.set_attr(f"{grp}.rotateOrder", order)
    ctx.place(grp, WORLD)
    np.testing.assert_allclose(ctx.world_matrix(grp), WORLD, atol=1e-12)
    # the channels are the order's own Euler angles: rebuilding the local matrix in the order
    rotate = np.deg2rad(np.asarray(ctx.graph.get_attr(f"{grp}.rotate")))
    np.testing.assert_allclose(ctx.graph.get_attr(f"{grp}.matrix")[:3, :3], euler_to_matrix(rotate, order),
                               atol=1e-12)


@pytest.mark.parametrize("parent", [None, "lowerarm", "helper"])
def test_a_helper_transform_sits_at_its_rest_world(parent):
    ctx = _context()
    if parent == "helper":                               # under another helper (not a deform joint)
        transform(ctx, "helper", _world((10.0, 20.0, 30.0), (1.0, 0.0, 0.0)), parent="hand")
    node = transform(ctx, "probe", WORLD, parent=parent)
    np.testing.assert_allclose(ctx.world_matrix(node), WORLD, atol=1e-12)
    np.testing.assert_array_equal(ctx.graph.get_attr(f"{node}.scale"), [1.0, 1.0, 1.0])  # exactly: rigid
    assert ctx.graph.source(f"{node}.parentMatrix") == (None if parent is None else f"{parent}.worldMatrix")


def test_the_rest_pose_a_component_reads_is_read_only():
    """A component that wrote into a rest world matrix would move the joint for every component
    after it; the arrays handed out refuse the write instead."""
    ctx = _context()
    before = np.array(ctx.rest_world("lowerarm"))
    twist = ctx.add_joint("lowerarm_twist", "lowerarm", WORLD)
    for joint in ("lowerarm", twist):
        with pytest.raises(ValueError, match="read-only"):
            ctx.rest_world(joint)[0, 3] = 99.0
    with pytest.raises(ValueError, match="read-only"):
        ctx.rest.world[0, 0, 3] = 99.0
    np.testing.assert_array_equal(ctx.rest_world("lowerarm"), before)
    np.testing.assert_array_equal(ctx.rest_world(twist), WORLD)
