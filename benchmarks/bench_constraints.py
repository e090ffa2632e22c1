"""Constraint and IK node throughput: microseconds per 1,000 frames over a 10,000-frame batch.

Each case builds one node with animated inputs set directly on it (no upstream nodes), then
times ``Graph.evaluate`` of its output over 10,000 frames in one chunk (best CPU time of
several fresh graphs). Most cases animate *every* input (parent matrices, pivots, weights:
the worst case); the "typical" rows animate only what a rig animates.
Targets (issue 3): every node under 5 ms per 10,000 frames (500 µs per 1,000);
spline IK with 10 joints under 20 ms (2,000 µs per 1,000).

Run: ``.venv/bin/python benchmarks/bench_constraints.py``
"""

from __future__ import annotations

import gc
import time

import autorig.cli  # noqa: F401  (before numpy: the CLI's process settings, as run_all applies them;
#   run alone without them, first evaluations pay page faults that a bake does not)
import numpy as np

from autorig.graph import Graph
from autorig.graph.data import MeshData, NurbsCurveData, NurbsSurfaceData
from caches import clear_process_caches

FRAMES = 10_000


def _rng():
    return np.random.default_rng(0)


def _matrices(rng, n):
    from scipy.spatial.transform import Rotation

    m = np.zeros((n, 4, 4))
    m[:, :3, :3] = Rotation.random(n, random_state=rng).as_matrix()
    m[:, :3, 3] = rng.normal(size=(n, 3))
    m[:, 3, 3] = 1.0
    return m


def _translate_targets(g, node, rng, n=2):
    for i in range(n):
        g.set_attr(f"{node}.target[{i}].targetTranslate", rng.normal(size=(FRAMES, 3)))
        g.set_attr(f"{node}.target[{i}].targetParentMatrix", _matrices(rng, FRAMES))


def case_point(g, rng):
    g.create_node("pointConstraint", "k")
    _translate_targets(g, "k", rng)
    g.set_attr("k.constraintParentInverseMatrix", _matrices(rng, FRAMES))
    return "k.constraintTranslate"


def _orient(interp):
    def case(g, rng):
        g.create_node("orientConstraint", "k")
        for i in range(2):
            g.set_attr(f"k.target[{i}].targetRotate", rng.uniform(-180, 180, (FRAMES, 3)))
            g.set_attr(f"k.target[{i}].targetParentMatrix", _matrices(rng, FRAMES))
            g.set_attr(f"k.target[{i}].targetWeight", rng.uniform(0, 1, FRAMES))
        g.set_attr("k.interpType", interp)
        g.set_attr("k.constraintParentInverseMatrix", _matrices(rng, FRAMES))
        g.set_attr("k.constraintJointOrient", (10.0, 20.0, 30.0))
        return "k.constraintRotate"
    return case


def case_orient_typical(g, rng):
    """IK/FK blend (thesis 4.4): two animated target rotates, everything else constant."""
    g.create_node("orientConstraint", "k")
    for i in range(2):
        g.set_attr(f"k.target[{i}].targetRotate", rng.uniform(-180, 180, (FRAMES, 3)))
    g.set_attr("k.target[1].targetWeight", rng.uniform(0, 1, FRAMES))
    g.set_attr("k.interpType", "shortest")
    g.set_attr("k.constraintJointOrient", (10.0, 20.0, 30.0))
    return "k.constraintRotate"


def case_rp_typical(g, rng):
    """An arm: animated goal translation only (constant parent, pole and rest data)."""
    _chain(g, [(0, 0, 0), (3, 0, 0), (3, 0, 0)], "ikRPsolver")
    m = np.tile(np.eye(4), (FRAMES, 1, 1))
    m[:, :3, 3] = rng.normal(size=(FRAMES, 3)) * 4.0
    g.set_attr("k.handleMatrix", m)
    g.set_attr("k.poleVector", (0.0, 0.0, -5.0))
    return [f"k.outRotate[{i}]" for i in range(2)]


def _parent(n):
    def case(g, rng):
        g.create_node("parentConstraint", "k")
        for i in range(n):
            g.set_attr(f"k.target[{i}].targetTranslate", rng.normal(size=(FRAMES, 3)))
            g.set_attr(f"k.target[{i}].targetRotate", rng.uniform(-180, 180, (FRAMES, 3)))
            g.set_attr(f"k.target[{i}].targetParentMatrix", _matrices(rng, FRAMES))
            g.set_attr(f"k.target[{i}].targetOffsetTranslate", (1.0, 0.0, 0.0))
        g.set_attr("k.constraintParentInverseMatrix", _matrices(rng, FRAMES))
        return ["k.constraintTranslate", "k.constraintRotate"]
    return case


def case_scale(g, rng):
    g.create_node("scaleConstraint", "k")
    for i in range(2):
        g.set_attr(f"k.target[{i}].targetScale", rng.uniform(0.5, 2, (FRAMES, 3)))
        g.set_attr(f"k.target[{i}].targetParentMatrix", _matrices(rng, FRAMES))
    return "k.constraintScale"


def case_aim(g, rng):
    g.create_node("aimConstraint", "k")
    _translate_targets(g, "k", rng, 1)
    g.set_attr("k.constraintTranslate", rng.normal(size=(FRAMES, 3)))
    g.set_attr("k.worldUpType", "object")
    g.set_attr("k.worldUpMatrix", _matrices(rng, FRAMES))
    g.set_attr("k.constraintParentInverseMatrix", _matrices(rng, FRAMES))
    return "k.constraintRotate"


def case_pole(g, rng):
    g.create_node("poleVectorConstraint", "k")
    _translate_targets(g, "k", rng, 1)
    g.set_attr("k.pivotSpace", _matrices(rng, FRAMES))
    return "k.constraintTranslate"


def case_normal(g, rng):
    gx, gy = np.meshgrid(np.linspace(0, 4, 5), np.linspace(0, 4, 5), indexing="ij")
    surf = NurbsSurfaceData.uniform(np.stack([gx, gy, rng.normal(size=(5, 5)) * 0.3], -1), 3, 3)
    g.create_node("normalConstraint", "k")
    g.set_attr("k.target[0].targetGeometry", surf)
    g.set_attr("k.constraintTranslate", np.c_[rng.uniform(0, 4, (FRAMES, 2)), np.ones(FRAMES)])
    return "k.constraintRotate"


def case_normal_smooth(g, rng):
    """As :func:`case_normal`, but the constrained object moves smoothly over the surface, as animation does
    (the queries of consecutive frames are close, which the warm-started closest-point search uses)."""
    gx, gy = np.meshgrid(np.linspace(0, 4, 5), np.linspace(0, 4, 5), indexing="ij")
    surf = NurbsSurfaceData.uniform(np.stack([gx, gy, rng.normal(size=(5, 5)) * 0.3], -1), 3, 3)
    g.create_node("normalConstraint", "k")
    g.set_attr("k.target[0].targetGeometry", surf)
    t = np.arange(FRAMES) / 30.0
    g.set_attr("k.constraintTranslate", np.c_[2 + 1.8 * np.sin(0.7 * t), 2 + 1.8 * np.sin(1.1 * t + 1.0),
                                              1 + 0.2 * np.sin(0.3 * t)])
    return "k.constraintRotate"


def case_point_on_poly(g, rng):
    v = np.array([[0, 0, 0], [2, 0, 0], [2, 2, 0], [0, 2, 0.0]])
    f = np.array([[0, 1, 2], [0, 2, 3]])
    moving = v[None] + rng.normal(size=(FRAMES, 1, 3))
    g.create_node("pointOnPolyConstraint", "k")
    g.set_attr("k.target[0].targetMesh", MeshData(moving, f, v[:, :2] / 2))
    g.set_attr("k.target[0].targetU", 0.3)
    g.set_attr("k.target[0].targetV", 0.6)
    return ["k.constraintTranslate", "k.constraintRotate"]


def _chain(g, translates, solver):
    g.create_node("ikHandle", "k")
    g.set_attr("k.solver", solver)
    for i, t in enumerate(translates):
        g.set_attr(f"k.joint[{i}].jointTranslate", t)
        g.set_attr(f"k.joint[{i}].jointOrient", (5.0 * i, 10.0, 0.0))
    g.set_attr("k.joint[1].jointPreferredAngle", (0.0, -20.0, 0.0))


def _planar(solver):
    def case(g, rng):
        _chain(g, [(0, 0, 0), (3, 0, 0), (3, 0, 0)], solver)
        m = _matrices(rng, FRAMES)
        m[:, :3, 3] *= 4.0
        g.set_attr("k.handleMatrix", m)
        g.set_attr("k.poleVector", rng.normal(size=(FRAMES, 3)))
        g.set_attr("k.startJointParentMatrix", _matrices(rng, FRAMES))
        return [f"k.outRotate[{i}]" for i in range(2)]
    return case


def _spline(n_joints, stretch=False, advanced=False):
    def case(g, rng):
        _chain(g, [(0, 0, 0)] + [(1.0, 0, 0)] * (n_joints - 1), "ikSplineSolver")
        n_cv = 6
        base = np.stack([np.linspace(0, n_joints + 2, n_cv), np.zeros(n_cv), np.zeros(n_cv)], -1)
        cvs = base + rng.normal(size=(FRAMES, n_cv, 3)) * 0.5
        cvs[:, 0] = 0.0
        g.set_attr("k.inCurve", NurbsCurveData.uniform(cvs, 3))
        g.set_attr("k.twist", 45.0)
        if stretch:
            g.set_attr("k.stretch", 1.0)
        if advanced:
            g.set_attr("k.dTwistControlEnable", True)
            g.set_attr("k.dWorldUpType", "objectRotationUpStartEnd")
            g.set_attr("k.dWorldUpMatrix", _matrices(rng, FRAMES))
            g.set_attr("k.dWorldUpMatrixEnd", _matrices(rng, FRAMES))
        return [f"k.outRotate[{i}]" for i in range(n_joints - 1)]
    return case


CASES = [
    ("pointConstraint (2 targets)", case_point, 5.0),
    ("orientConstraint (2 targets, average)", _orient("average"), 5.0),
    ("orientConstraint (2 targets, noFlip)", _orient("noFlip"), 5.0),
    ("orientConstraint (2 targets, shortest)", _orient("shortest"), 5.0),
    ("orientConstraint (typical: 2 animated target rotates)", case_orient_typical, 5.0),
    ("parentConstraint (1 target)", _parent(1), 5.0),
    ("parentConstraint (2 targets)", _parent(2), 5.0),
    ("scaleConstraint (2 targets)", case_scale, 5.0),
    ("aimConstraint (object up)", case_aim, 5.0),
    ("poleVectorConstraint", case_pole, 5.0),
    ("normalConstraint (NURBS surface, smooth motion)", case_normal_smooth, 5.0),
    ("normalConstraint (NURBS surface, random queries: worst case)", case_normal, 5.0),
    ("pointOnPolyConstraint (animated mesh)", case_point_on_poly, 5.0),
    ("ikHandle ikRPsolver (2 bones)", _planar("ikRPsolver"), 5.0),
    ("ikHandle ikSCsolver (2 bones)", _planar("ikSCsolver"), 5.0),
    ("ikHandle ikRPsolver (typical: animated goal only)", case_rp_typical, 5.0),
    ("ikHandle ikSplineSolver (10 joints)", _spline(10), 20.0),
    ("ikHandle ikSplineSolver (10 joints, stretch)", _spline(10, stretch=True), 20.0),
    ("ikHandle ikSplineSolver (10 joints, advanced twist)", _spline(10, advanced=True), 20.0),
]


def _time(case, repeats=7) -> float:
    """Best CPU time of the first evaluation of a freshly built graph (nothing cached: the
    library's process-wide caches are emptied after the build, :func:`caches.clear_process_caches`).

    CPU time of this process (``time.process_time``), not wall time: the machine is shared
    and numpy runs these kernels on one thread, so CPU time is the stable figure. The
    previous repeat's graph is collected before timing (graphs hold reference cycles), so
    every repeat starts from the same heap; the first touch of fresh heap pages (page
    faults) still varies between repeats, which the best of several absorbs.
    """
    best = float("inf")
    for _ in range(repeats):
        g = Graph()
        plugs = case(g, _rng())
        plugs = [plugs] if isinstance(plugs, str) else plugs
        clear_process_caches()
        gc.collect()
        t0 = time.process_time()
        g.evaluate(plugs, chunk_size=FRAMES)
        best = min(best, time.process_time() - t0)
    return best


def run() -> list[dict]:
    rows = []
    for name, case, target_ms in CASES:
        seconds = _time(case)
        rows.append({
            "benchmark": f"{name}: µs per 1,000 frames",
            "value": round(seconds * 1e6 / (FRAMES / 1000), 1),
            "unit": "µs/1000 frames",
            "target": f"< {target_ms * 100:.0f} µs/1000 frames ({target_ms:g} ms per 10,000)",
        })
    return rows


if __name__ == "__main__":
    for row in run():
        print(f"{row['benchmark']:<75} {row['value']:>10.1f} {row['unit']}   target {row['target']}")
