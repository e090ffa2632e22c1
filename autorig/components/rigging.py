"""Recipes the limb, twist and spine components share: helper joints, constraints, IK handles, poles.

Each function creates the nodes a rigger would create by hand in Maya and wires
them as Maya's commands do (``orientConstraint -mo``, ``ikHandle -sol ikRPsolver``,
``poleVectorConstraint``), so a component reads as the thesis's recipe:

- :func:`helper_joint` / :func:`helper_chain`: joints that are *not* deform joints
  (IK, FK and non-twisting chains), at given rest frames, orientation frozen into
  jointOrient;
- :func:`orient_constraint`, :func:`point_constraint`, :func:`aim_constraint`:
  constraints with "maintain offset" computed from the rest pose;
- :func:`ik_handle`: an ``ikHandle`` on a chain, its rest data set as constants;
- :func:`pole_vector_constraint`, :func:`default_pole_position`;
- :func:`global_scale`: the plug holding the rig's global scale (for stretch maths).
"""

from __future__ import annotations

import numpy as np

from autorig.components.base import BuildContext, make_joint
from autorig.errors import SpecError
from autorig.graph.nodes.constraints import blend_rotations, rotation_offset
from autorig.math import (
    affine_inverse, cross, euler_to_matrix, normalize, quat_from_matrix, quat_to_matrix, translation_matrix,
)

_AXES = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}


def axis_vector(axis: str) -> np.ndarray:
    """``"x"`` → (1, 0, 0) etc."""
    return np.asarray(_AXES[axis], dtype=np.float64)


# --------------------------------------------------------------------------- helper joints


def helper_joint(ctx: BuildContext, name: str, parent: str | None, world: np.ndarray,
                 rotate_order: str = "xyz") -> str:
    """A joint that is no deform joint, under ``parent`` (any transform or joint, or None for the
    world) at rest world matrix ``world`` (4, 4); rotate zero, orientation in jointOrient."""
    parent_world = np.eye(4) if parent is None else ctx.rest_world(parent)
    return make_joint(ctx.graph, name, parent, affine_inverse(parent_world) @ np.asarray(world, float),
                      rotate_order)


def helper_chain(ctx: BuildContext, prefix: str, joints: list[str], parent: str | None) -> list[str]:
    """A copy of the deform chain ``joints`` at its rest frames (``{prefix}_1``, ``{prefix}_2``, …),
    each joint with the rotate order of the joint it copies; the first under ``parent``."""
    out: list[str] = []
    for k, joint in enumerate(joints, start=1):
        order = ctx.graph.get_attr(f"{joint}.rotateOrder")
        out.append(helper_joint(ctx, f"{prefix}_{k}", out[-1] if out else parent, ctx.rest_world(joint),
                                _order_name(order)))
    return out


def _order_name(order) -> str:
    from autorig.math import ROTATION_ORDERS

    return order if isinstance(order, str) else ROTATION_ORDERS[int(order)]


def transform(ctx: BuildContext, name: str, world: np.ndarray, parent: str | None = None) -> str:
    """A helper transform under ``parent`` (or the world), placed at ``world`` (4, 4) at rest (under
    the parent's rest world: a deform joint's is the spec's, :meth:`BuildContext.rest_world`)."""
    node = ctx.node("transform", name)
    if parent is not None:
        ctx.graph.parent(node, parent)
    ctx.place(node, np.asarray(world, float), None if parent is None else ctx.rest_world(parent))
    return node


# --------------------------------------------------------------------------- constraints


def _constrained(ctx: BuildContext, con: str, node: str, rotation: bool, translation: bool) -> None:
    """Connect the constrained node's side of a constraint (what Maya's commands connect)."""
    ctx.connect(f"{node}.parentInverseMatrix", f"{con}.constraintParentInverseMatrix")
    is_joint = ctx.graph.node_type(node) == "joint"
    if rotation:
        ctx.connect(f"{node}.rotateOrder", f"{con}.constraintRotateOrder")
        if is_joint:
            ctx.connect(f"{node}.jointOrient", f"{con}.constraintJointOrient")
    if translation and not is_joint:
        ctx.connect(f"{node}.rotatePivot", f"{con}.constraintRotatePivot")
        ctx.connect(f"{node}.rotatePivotTranslate", f"{con}.constraintRotateTranslate")


def orient_constraint(ctx: BuildContext, node: str, targets: list[str], *, name: str,
                      weights: list | None = None, interp: str = "shortest", connect: bool = True) -> str:
    """orientConstraint -mo of ``node`` to ``targets`` (thesis 3.3.5).

    ``weights``: per target a number or a plug driving ``targetWeight`` (default 1 each).
    The offset is ``inv(R_blend) @ R_node`` at rest, so nothing moves when the constraint is
    made; with targets and node sharing their rest orientation (IK/FK/result chains, twist
    joints) it is the identity. Returns the constraint node.
    """
    con = ctx.node("orientConstraint", name)
    weights = [1.0] * len(targets) if weights is None else list(weights)
    rest_q, rest_w = [], []
    for i, (target, w) in enumerate(zip(targets, weights)):
        ctx.connect(f"{target}.worldMatrix", f"{con}.target[{i}].targetParentMatrix")
        _set_or_connect(ctx, w, f"{con}.target[{i}].targetWeight")
        rest_q.append(quat_from_matrix(ctx.rest_world(target)))
        rest_w.append(float(ctx.graph.get_attr(w)) if isinstance(w, str) else float(w))
    ctx.set(f"{con}.interpType", interp)
    _constrained(ctx, con, node, rotation=True, translation=False)
    total = sum(rest_w)
    wn = np.asarray(rest_w) / total if total > 0 else np.full(len(rest_w), 1.0 / len(rest_w))
    blended = quat_to_matrix(blend_rotations(np.stack(rest_q), wn, interp))
    offset = rotation_offset(blended, ctx.rest_world(node))
    if np.any(np.abs(offset) > 1e-12):
        ctx.set(f"{con}.offset", np.rad2deg(offset))
    ctx.set(f"{con}.restRotate", ctx.graph.get_attr(f"{node}.rotate"))
    if connect:
        ctx.connect(f"{con}.constraintRotate", f"{node}.rotate")
    return con


def point_constraint(ctx: BuildContext, node: str, target: str, *, name: str) -> str:
    """pointConstraint of ``node``'s position to ``target``'s origin (no offset: it snaps there)."""
    con = ctx.node("pointConstraint", name)
    ctx.connect(f"{target}.worldMatrix", f"{con}.target[0].targetParentMatrix")
    _constrained(ctx, con, node, rotation=False, translation=True)
    ctx.connect(f"{con}.constraintTranslate", f"{node}.translate")
    return con


def aim_constraint(ctx: BuildContext, node: str, target: str, *, name: str, aim=(1.0, 0.0, 0.0),
                   up=(0.0, 1.0, 0.0), world_up_type: str = "object", world_up_object: str | None = None,
                   world_up_vector=(0.0, 1.0, 0.0), maintain_offset: bool = True) -> str:
    """aimConstraint of ``node`` (its ``aim`` axis at ``target``'s origin, ``up`` toward the world up;
    thesis 3.3.1), with "maintain offset" so the rest pose is kept exactly. Returns the node."""
    from autorig.graph.nodes.constraints import WORLD_UP_TYPES, aim_rotation, world_up_vector as up_of

    con = ctx.node("aimConstraint", name)
    ctx.connect(f"{target}.worldMatrix", f"{con}.target[0].targetParentMatrix")
    _constrained(ctx, con, node, rotation=True, translation=True)
    ctx.connect(f"{node}.translate", f"{con}.constraintTranslate")
    ctx.set(f"{con}.aimVector", aim)
    ctx.set(f"{con}.upVector", up)
    ctx.set(f"{con}.worldUpType", world_up_type)
    ctx.set(f"{con}.worldUpVector", world_up_vector)
    if world_up_object is not None:
        ctx.connect(f"{world_up_object}.worldMatrix", f"{con}.worldUpMatrix")
    if maintain_offset:
        pivot = ctx.rest_world(node)[:3, 3]
        goal = ctx.rest_world(target)[:3, 3]
        up_matrix = ctx.world_matrix(world_up_object) if world_up_object is not None else np.eye(4)
        up_dir = up_of(WORLD_UP_TYPES.index(world_up_type), pivot, np.asarray(world_up_vector, float), up_matrix)
        r_aim = aim_rotation(goal - pivot, up_dir, aim, up)
        offset = rotation_offset(r_aim, ctx.rest_world(node))
        if np.any(np.abs(offset) > 1e-12):
            ctx.set(f"{con}.offset", np.rad2deg(offset))
    ctx.connect(f"{con}.constraintRotate", f"{node}.rotate")
    return con


def _set_or_connect(ctx: BuildContext, value, plug: str) -> None:
    if isinstance(value, str):
        ctx.connect(value, plug)
    else:
        ctx.set(plug, float(value))


# --------------------------------------------------------------------------- IK


def ik_handle(ctx: BuildContext, name: str, chain: list[str], *, solver: str, goal: str,
              preferred_angle=None, rest_parent: np.ndarray | None = None, connect: bool = True) -> str:
    """An ikHandle solving ``chain`` (joint nodes, root first) toward ``goal`` (a node whose
    worldMatrix is the handle's matrix). The chain's rest data are set as constants
    (rigging: the handle must not read the joints it drives). ``preferred_angle`` (3,)
    degrees goes on the middle joint. Connects ``outRotate[k] → chain[k].rotate``."""
    ik = ctx.node("ikHandle", name)
    ctx.set(f"{ik}.solver", solver)
    ctx.connect(f"{chain[0]}.parentMatrix", f"{ik}.startJointParentMatrix")
    if rest_parent is None:
        rest_parent = np.asarray(ctx.graph.get_attr(f"{chain[0]}.parentMatrix"))
    ctx.set(f"{ik}.restStartJointParentMatrix", rest_parent)
    for k, joint in enumerate(chain):
        ctx.set(f"{ik}.joint[{k}].jointTranslate", ctx.graph.get_attr(f"{joint}.translate"))
        ctx.set(f"{ik}.joint[{k}].jointOrient", ctx.graph.get_attr(f"{joint}.jointOrient"))
        ctx.set(f"{ik}.joint[{k}].jointRotateOrder", ctx.graph.get_attr(f"{joint}.rotateOrder"))
        if preferred_angle is not None and k == 1:
            ctx.set(f"{ik}.joint[{k}].jointPreferredAngle", preferred_angle)
    ctx.connect(f"{goal}.worldMatrix", f"{ik}.handleMatrix")
    if connect:
        for k, joint in enumerate(chain[:-1]):
            ctx.connect(f"{ik}.outRotate[{k}]", f"{joint}.rotate")
    return ik


def pole_vector_constraint(ctx: BuildContext, ik: str, start_joint: str, pole: str, *, name: str) -> str:
    """poleVectorConstraint: ``ik.poleVector`` = pole position − start joint (in world)."""
    con = ctx.node("poleVectorConstraint", name)
    ctx.connect(f"{pole}.worldMatrix", f"{con}.target[0].targetParentMatrix")
    ctx.connect(f"{start_joint}.parentMatrix", f"{con}.pivotSpace")
    ctx.connect(f"{start_joint}.translate", f"{con}.constraintRotatePivot")
    ctx.connect(f"{con}.constraintTranslate", f"{ik}.poleVector")
    return con


def bend_direction(ctx: BuildContext, chain: list[str], preferred_angle=None, pole_position=None) -> np.ndarray:
    """Unit direction (3,) from the root–end line toward the middle joint, at rest (the side a
    limb bends to). A straight chain takes it from its reference pose (the middle joint
    rotated by ``preferred_angle``, degrees), else from ``pole_position`` (3,)."""
    a, b, c = (ctx.rest_world(j) for j in chain)
    end = c[:3, 3]
    if preferred_angle is not None:
        local_end = affine_inverse(b) @ c
        bent = b.copy()
        bent[:3, :3] = b[:3, :3] @ euler_to_matrix(np.deg2rad(np.asarray(preferred_angle, float)), "xyz")
        end = (bent @ local_end)[:3, 3]
    line = normalize(end - a[:3, 3])
    offset = b[:3, 3] - a[:3, 3]
    perp = offset - np.dot(offset, line) * line
    if np.linalg.norm(perp) < 1e-9 * max(np.linalg.norm(offset), 1e-12) and pole_position is not None:
        offset = np.asarray(pole_position, float) - a[:3, 3]
        perp = offset - np.dot(offset, line) * line
    if np.linalg.norm(perp) < 1e-9 * max(np.linalg.norm(offset), 1e-12):
        raise SpecError(f"the chain {chain} is straight: give a pole position or a preferred angle")
    return perp / np.linalg.norm(perp)


def reference_angle(ctx: BuildContext, chain: list[str], preferred_angle, pole_position) -> np.ndarray | None:
    """The middle joint's preferred angle (3,) degrees for the IK solver: the spec's, else for a
    straight chain a 1° bend away from the pole (so the elbow or knee points at it), else None.

    A straight reference pose tells the solver no bend side; without one the solved chain
    may turn 180° about its axis from its rest orientation."""
    if preferred_angle is not None:
        return np.asarray(preferred_angle, float)
    a, b, c = (ctx.rest_world(j)[:3, 3] for j in chain)
    line = normalize(c - a)
    perp = (b - a) - np.dot(b - a, line) * line
    if np.linalg.norm(perp) > 1e-9 * np.linalg.norm(b - a):
        return None
    toward = np.asarray(pole_position, float) - a
    toward = normalize(toward - np.dot(toward, line) * line)
    axis_local = ctx.rest_world(chain[1])[:3, :3].T @ cross(line, toward)
    from autorig.math import matrix_to_euler, quat_from_axis_angle, quat_to_matrix as q2m

    order = ctx.rest.rotate_order_names[ctx.rest.index(chain[1])] if chain[1] in ctx.rest.names else "xyz"
    return np.rad2deg(matrix_to_euler(q2m(quat_from_axis_angle(axis_local, np.deg2rad(-1.0))), order))


def default_pole_position(ctx: BuildContext, chain: list[str], pole, preferred_angle=None) -> np.ndarray:
    """World position (3,) of a limb's pole control: the spec's ``pole.position``, else the middle
    joint pushed out along the bend direction by ``pole.distance`` (default the chain length)."""
    if pole.position is not None:
        return np.asarray(pole.position, float)
    a, b, c = (ctx.rest_world(j)[:3, 3] for j in chain)
    length = np.linalg.norm(b - a) + np.linalg.norm(c - b)
    distance = pole.distance if pole.distance is not None else length
    return b + bend_direction(ctx, chain, preferred_angle) * distance


def chain_length(ctx: BuildContext, chain: list[str]) -> float:
    """Sum of the rest bone lengths (local translates, so global scale never enters)."""
    return float(sum(np.linalg.norm(ctx.graph.get_attr(f"{j}.translate")) for j in chain[1:]))


# --------------------------------------------------------------------------- global scale


def global_scale(ctx: BuildContext, name: str) -> str | None:
    """A plug holding the rig's global scale (the root control's world scale), or None when the rig
    has no root control. Stretch maths divide world lengths by it, so scaling the whole
    character never stretches anything."""
    if ctx.world is None:
        return None
    node = f"{name}_globalScale"
    if not ctx.graph.exists(node):
        ctx.node("decomposeMatrix", node)
        ctx.connect(f"{ctx.world}.worldMatrix", f"{node}.inputMatrix")
    return f"{node}.outputScaleX"


def frame_at(position, rotation=None) -> np.ndarray:
    """(4, 4) matrix at ``position`` (3,) with ``rotation`` (3, 3) (default identity)."""
    m = translation_matrix(np.asarray(position, float))
    if rotation is not None:
        m[:3, :3] = rotation
    return m

