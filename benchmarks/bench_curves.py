"""Curves, surfaces, motionPath and skinCluster nodes: time per 1,000 frames over a 10,000-frame batch.

Each row evaluates a small network through ``Graph.evaluate`` (default chunking), in CPU
microseconds per 1,000 frames. Target (issue 3): each node under 5 ms per 10,000 frames, i.e.
under 500 µs per 1,000 frames.

Two rows per network, both the best of a few runs:

- "first evaluation" is the first evaluation of a freshly built graph with the
  library's process-wide content caches emptied: what a bake, which evaluates its clip once,
  pays. Whatever a node builds lazily for a constant input (a curve's arc-length table, a
  ribbon's voxel grid, a mesh's triangle grid) is in it;
- "warm" is a repeated evaluation of the same graph, those caches built: what an
  interactive tool or a second clip on the same rig pays.

Rows whose name says "animated curve" rebuild the curve (and its arc-length table) every
frame; the others animate only the query.

OpenBLAS is limited to one thread (set before numpy loads): on this 2-core machine,
shared with other processes, a threaded (10000, 4) @ (4, 48) product took 22 ms
instead of 0.17 ms. The CLI should do the same (see the curves engineer's report).
"""

from __future__ import annotations

import gc
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import time

import autorig.cli  # noqa: F401  (before numpy: the CLI's process settings, as run_all applies them;
#   run alone without them, first evaluations pay page faults that a bake does not)
import numpy as np

from autorig.graph import Graph
from autorig.graph.data import MeshData
from caches import clear_process_caches

FRAMES = 10_000
UNIT = "µs/1000 frames"
NODE_TARGET_US = 500   # issue 3: each node under 5 ms per 10,000 frames


def target(nodes: int = 1) -> str:
    """The row's target: 500 µs per 1,000 frames for each node of the kind it measures (a row
    timing 5 motionPaths has 5 times one node's budget)."""
    if nodes == 1:
        return f"< {NODE_TARGET_US} µs/1000 frames (5 ms per 10,000)"
    return f"< {nodes * NODE_TARGET_US:,} µs/1000 frames ({nodes} nodes × 5 ms per 10,000)"
CVS = np.array([[0, 0, 0], [1, 0.5, 0], [2, -0.5, 0.3], [3, 0.4, 0], [4, 0, 0], [5, 1, 0], [6, 0, 0.0]])


def _curve(g, name="crv"):
    g.create_node("nurbsCurve", name)
    for i, p in enumerate(CVS):
        g.set_attr(f"{name}.controlPoints[{i}]", p)
    return name


def _ribbon(g, name="rib"):
    g.create_node("nurbsSurface", name)
    for iu, dz in enumerate((-0.5, 0.5)):
        for iv, p in enumerate(CVS):
            g.set_attr(f"{name}.controlPoints[{iu * len(CVS) + iv}]", p + [0, 0, dz])
    g.set_attr(f"{name}.degreeU", 1)
    g.set_attr(f"{name}.spansV", len(CVS) - 3)
    return name


def _time(g, plugs, inputs, repeats=7) -> tuple[float, float]:
    """(CPU, wall) µs per 1000 frames, best of ``repeats``. CPU time (this process only)
    is the headline figure: the benchmark machine is shared, and wall time there
    mostly measures the other processes."""
    g.evaluate(plugs, inputs)  # warm-up (lazy constant caches, imports)
    cpu = wall = np.inf
    for _ in range(repeats):
        c0, t0 = time.process_time(), time.perf_counter()
        g.evaluate(plugs, inputs)
        cpu = min(cpu, time.process_time() - c0)
        wall = min(wall, time.perf_counter() - t0)
    scale = 1000 * 1e6 / FRAMES
    return cpu * scale, wall * scale


def _time_first(build, repeats=5) -> float:
    """CPU µs per 1000 frames of the first evaluation of a freshly built graph, process-wide
    caches emptied after building it (what one bake pays); best of ``repeats``."""
    best = np.inf
    for _ in range(repeats):
        g, plugs, inputs = build()
        clear_process_caches()
        gc.collect()
        c0 = time.process_time()
        g.evaluate(plugs, inputs)
        best = min(best, time.process_time() - c0)
    return best * 1000 * 1e6 / FRAMES


def _ribbon_data():
    """The ribbon of :func:`_ribbon` as surface data, from a graph of its own: the rows' queries
    are made from it, so nothing of the timed graph is evaluated before the timer."""
    g = Graph()
    _ribbon(g)
    return g.get_attr("rib.local")


def _rng():
    return np.random.default_rng(0)


def _animated_end():
    return CVS[-1] + _rng().normal(scale=0.5, size=(FRAMES, 3))


def cases():
    rng = _rng()
    u = rng.uniform(0, 4, FRAMES)
    f = rng.uniform(0, 1, FRAMES)

    def curve_info():
        g = Graph()
        _curve(g)
        g.create_node("curveInfo", "ci")
        g.connect("crv.worldSpace", "ci.inputCurve")
        return g, ["ci.arcLength"], {"crv.controlPoints[6]": _animated_end()}

    def poci(animated):
        def build():
            g = Graph()
            _curve(g)
            g.create_node("pointOnCurveInfo", "p")
            g.connect("crv.worldSpace", "p.inputCurve")
            inputs = {"p.parameter": u}
            if animated:
                inputs["crv.controlPoints[6]"] = _animated_end()
            return g, ["p.position", "p.normalizedTangent", "p.normalizedNormal"], inputs
        return build

    def motion(fraction, animated):
        def build():
            g = Graph()
            _curve(g)
            g.create_node("motionPath", "mp")
            g.connect("crv.worldSpace", "mp.geometryPath")
            g.set_attr("mp.follow", True)
            g.set_attr("mp.frontAxis", "x")
            g.set_attr("mp.upAxis", "y")
            g.set_attr("mp.fractionMode", fraction)
            inputs = {"mp.uValue": f if fraction else u}
            if animated:
                inputs["crv.controlPoints[6]"] = _animated_end()
            return g, ["mp.allCoordinates", "mp.rotate"], inputs
        return build

    def motion_every_cv():
        """fractionMode on a curve whose every CV moves (a skinned spine): no span is still."""
        g, plugs, inputs = motion(True, False)()
        wobble = _rng().normal(scale=0.3, size=(FRAMES, len(CVS), 3))
        inputs.update({f"crv.controlPoints[{i}]": CVS[i] + wobble[:, i] for i in range(len(CVS))})
        return g, plugs, inputs

    def spine_paths():
        """The ribbon spine's case (specs/biped.yaml): 5 motionPaths in fractionMode at fixed
        fractions on one animated curve (they share its arc-length table)."""
        g = Graph()
        _curve(g)
        plugs = []
        for i, frac in enumerate(np.linspace(0.0, 1.0, 5)):
            g.create_node("motionPath", f"mp{i}")
            g.connect("crv.worldSpace", f"mp{i}.geometryPath")
            g.set_attr(f"mp{i}.follow", True)
            g.set_attr(f"mp{i}.frontAxis", "x")
            g.set_attr(f"mp{i}.upAxis", "y")
            g.set_attr(f"mp{i}.fractionMode", True)
            g.set_attr(f"mp{i}.uValue", frac)
            plugs += [f"mp{i}.allCoordinates", f"mp{i}.rotate"]
        return g, plugs, {"crv.controlPoints[6]": _animated_end()}

    def posi():
        g = Graph()
        _ribbon(g)
        g.create_node("pointOnSurfaceInfo", "p")
        g.connect("rib.worldSpace", "p.inputSurface")
        g.set_attr("p.parameterU", 0.5)
        return g, ["p.position", "p.normalizedNormal", "p.tangentV"], {"p.parameterV": u}

    def cpos(near):
        def build():
            g = Graph()
            _ribbon(g)
            g.create_node("closestPointOnSurface", "c")
            g.connect("rib.worldSpace", "c.inputSurface")
            if near:   # joints riding the ribbon (normalConstraint use): on it, plus noise
                surf = _ribbon_data()
                q = surf.point(rng.uniform(0, 1, FRAMES), rng.uniform(0, 4, FRAMES))
                q = q + rng.normal(scale=0.05, size=q.shape)
            else:      # anywhere in a box around it, many projecting onto its edges
                q = np.stack([rng.uniform(0, 6, FRAMES), rng.uniform(-1, 1, FRAMES),
                              rng.uniform(-1, 1, FRAMES)], -1)
            return g, ["c.position", "c.parameterU", "c.parameterV"], {"c.inPosition": q}
        return build

    def cpos_animated():
        """The thesis's ribbon case: a skinned (moving) ribbon, joints riding on it."""
        g = Graph()
        _ribbon(g)
        g.create_node("closestPointOnSurface", "c")
        g.connect("rib.worldSpace", "c.inputSurface")
        surf = _ribbon_data()
        bend = rng.normal(scale=0.2, size=(FRAMES, 3))
        q = surf.point(rng.uniform(0, 1, FRAMES), rng.uniform(0, 4, FRAMES)) + rng.normal(scale=0.05,
                                                                                          size=(FRAMES, 3))
        inputs = {"c.inPosition": q, "rib.controlPoints[6]": CVS[6] + [0, 0, -0.5] + bend,
                  "rib.controlPoints[13]": CVS[6] + [0, 0, 0.5] + bend}
        return g, ["c.position", "c.parameterU", "c.parameterV"], inputs

    def cpos_rider():
        """The ribbon spine's case: a skinned (moving) ribbon and a joint riding its centre
        line (on the surface, sliding smoothly): frame-coherent warm starts apply."""
        g = Graph()
        _ribbon(g)
        g.create_node("closestPointOnSurface", "c")
        g.connect("rib.worldSpace", "c.inputSurface")
        t = np.linspace(0, 20 * np.pi, FRAMES)
        bend = 0.3 * np.stack([np.zeros(FRAMES), np.sin(t), np.cos(0.7 * t)], -1)
        surf = _ribbon_data()
        ends = {"rib.controlPoints[6]": CVS[6] + [0, 0, -0.5] + bend, "rib.controlPoints[13]": CVS[6] + [0, 0, 0.5] + bend}
        from autorig.graph.data import NurbsSurfaceData
        cvs = np.broadcast_to(surf.cvs, (FRAMES,) + surf.cvs.shape).copy()
        cvs[:, 0, 6] = ends["rib.controlPoints[6]"]
        cvs[:, 1, 6] = ends["rib.controlPoints[13]"]
        moving = NurbsSurfaceData(cvs, surf.knots_u, surf.knots_v, surf.degree_u, surf.degree_v)
        q = moving.point(0.5, 2.0 + 1.5 * np.sin(0.3 * t))
        return g, ["c.position", "c.parameterU", "c.parameterV"], {"c.inPosition": q, **ends}

    def cpom():
        import trimesh
        sphere = trimesh.creation.icosphere(subdivisions=3)       # 1,280 triangles
        g = Graph()
        g.create_node("closestPointOnMesh", "c")
        g.set_attr("c.inMesh", MeshData(np.asarray(sphere.vertices), np.asarray(sphere.faces)))
        # Queries near the surface, as when pinning to skin (a point deep inside a closed
        # mesh is equidistant from everything and costs a test of every triangle).
        d = rng.normal(size=(FRAMES, 3))
        q = d / np.linalg.norm(d, axis=-1, keepdims=True) * rng.uniform(0.8, 1.2, (FRAMES, 1))
        return g, ["c.position", "c.normal", "c.closestFaceIndex"], {"c.inPosition": q}

    def skin():
        g = Graph()
        _curve(g, "orig")
        g.create_node("skinCluster", "skin")
        g.connect("orig.local", "skin.input[0].inputGeometry")
        for j in range(3):
            g.create_node("joint", f"j{j}")
            g.set_attr(f"j{j}.translate", (3.0 * j, 0, 0))
            g.connect(f"j{j}.worldMatrix", f"skin.matrix[{j}]")
            m = np.eye(4)
            m[0, 3] = -3.0 * j
            g.set_attr(f"skin.bindPreMatrix[{j}]", m)
        for p in range(len(CVS)):
            w = np.maximum(0, 1 - np.abs(CVS[p, 0] - 3.0 * np.arange(3)) / 3.0)
            g.set_attr(f"skin.weightList[{p}]", w)
        g.create_node("nurbsCurve", "crv")
        g.connect("skin.outputGeometry[0]", "crv.create")
        g.create_node("pointOnCurveInfo", "p")
        g.connect("crv.worldSpace", "p.inputCurve")
        g.set_attr("p.parameter", 2.5)
        inputs = {"j2.translateY": rng.normal(size=FRAMES), "j1.rotateZ": rng.uniform(-45, 45, FRAMES)}
        return g, ["p.position"], inputs

    return {
        "nurbsCurve + curveInfo.arcLength (animated curve)": curve_info,
        "pointOnCurveInfo (constant curve)": poci(False),
        "pointOnCurveInfo (animated curve)": poci(True),
        "motionPath follow, fractionMode off (constant curve)": motion(False, False),
        "motionPath follow, fractionMode on (constant curve)": motion(True, False),
        "motionPath follow, fractionMode off (animated curve)": motion(False, True),
        "motionPath follow, fractionMode on (animated curve)": motion(True, True),
        "5 motionPaths fractionMode on, one animated curve (ribbon spine)": spine_paths,
        "motionPath follow, fractionMode on (every CV animated)": motion_every_cv,
        "pointOnSurfaceInfo (ribbon 2x7)": posi,
        "closestPointOnSurface (ribbon 2x7, queries near it)": cpos(True),
        "closestPointOnSurface (ribbon 2x7, queries in a box)": cpos(False),
        "closestPointOnSurface (animated ribbon 2x7, queries near it)": cpos_animated,
        "closestPointOnSurface (animated ribbon 2x7, rider sliding on it)": cpos_rider,
        "closestPointOnMesh (icosphere, 1280 tris, queries near surface)": cpom,
        "3 joints + skinCluster on 7 CVs + pointOnCurveInfo (animated joints)": skin,
    }


# Rows that time several nodes of the kind they measure, and how many (the others time one).
# The networks' supporting nodes are not counted: the shape node a query reads, the joints
# driving a skinCluster. Each row is held to its measured nodes' budget, supporters included.
NODES = {"5 motionPaths fractionMode on, one animated curve (ribbon spine)": 5}


def run() -> list[dict]:
    networks = cases()
    if not set(NODES) <= set(networks):
        raise KeyError(f"NODES names rows that do not exist: {sorted(set(NODES) - set(networks))}")
    rows = []
    for name, build in networks.items():
        first = _time_first(build)
        g, plugs, inputs = build()
        warm, wall = _time(g, plugs, inputs)
        goal = target(NODES.get(name, 1))
        rows.append({"benchmark": f"{name}: first evaluation", "value": round(first, 1), "unit": UNIT,
                     "target": goal})
        rows.append({"benchmark": f"{name}: warm", "value": round(warm, 1), "unit": UNIT,
                     "target": goal, "wall_us": round(wall, 1)})
    return rows


if __name__ == "__main__":
    for row in run():
        print(f"{row['benchmark']:<85} {row['value']:>9.1f} {row['unit']}  target {row['target']}")
