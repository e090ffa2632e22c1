"""Graph evaluation benchmarks (issue: foundation).

- a chain of 1,000 utility nodes over 10,000 frames, against the same arithmetic in plain numpy;
- 200 joints in a hierarchy with 200 utility/expression nodes between them;
- the fixed cost of one evaluate call (10 frames) of that hierarchy;
- 50 stretchy joints (animated scale with segment scale compensation): every inverse world matrix;
- single-pose edits (set the head, read the tail) per second;
- peak memory, and whether it grows with the number of frames beyond the chunk size.
"""

from __future__ import annotations

import time
import tracemalloc

import numpy as np

from autorig.graph import Graph


def chain_graph(n: int = 1000) -> Graph:
    g = Graph()
    prev = None
    for i in range(n):
        kind = "addDoubleLinear" if i % 2 == 0 else "multDoubleLinear"
        name = g.create_node(kind, f"n{i}")
        g.set_attr(f"{name}.input2", 1.0001 if kind == "multDoubleLinear" else 0.001)
        if prev is not None:
            g.connect(f"{prev}.output", f"{name}.input1")
        prev = name
    return g


def chain_numpy(x: np.ndarray, n: int = 1000) -> np.ndarray:
    for i in range(n):
        x = x + 0.001 if i % 2 == 0 else x * 1.0001
    return x


def hierarchy_graph(n: int = 200) -> Graph:
    g = Graph()
    g.create_node("transform", "ctl")
    prev = None
    for i in range(n):
        j = g.create_node("joint", f"j{i}")
        g.set_attr(f"{j}.translateX", 0.1)
        if prev:
            g.parent(j, prev)
        md = g.create_node("multDoubleLinear", f"md{i}")
        g.connect("ctl.translateX", f"{md}.input1")
        g.set_attr(f"{md}.input2", 0.5 + i * 0.01)
        g.connect(f"{md}.output", f"{j}.rotateZ")
        prev = j
    return g


def stretch_chain_graph(n: int = 50) -> Graph:
    """A chain of ``n`` joints, each with its own scale and segment scale compensation (a stretchy
    spine): every world matrix is a rotation times its joint's scale, every inverse proven so."""
    g = Graph()
    prev = None
    for i in range(n):
        j = g.create_node("joint", f"s{i}")
        g.set_attr(f"{j}.translateX", 0.1)
        g.set_attr(f"{j}.jointOrient", (0.0, 0.0, 2.0 * i))
        if prev:
            g.parent(j, prev)
        prev = j
    return g


def _timed(fn, repeat: int = 3) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def _peak_mb(fn) -> float:
    tracemalloc.start()
    fn()
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return peak / 1e6


def run() -> list[dict]:
    rows = []
    frames = 10_000
    x = np.linspace(0.0, 1.0, frames)
    g = chain_graph()
    result = g.evaluate(["n999.output"], inputs={"n0.input1": x})["n999.output"]
    np.testing.assert_allclose(result, chain_numpy(x), rtol=1e-12)
    t_graph = _timed(lambda: g.evaluate(["n999.output"], inputs={"n0.input1": x}))
    t_numpy = _timed(lambda: chain_numpy(x))
    rows.append({"benchmark": "1,000-node chain, 10,000 frames", "value": t_graph, "unit": "s",
                 "target": "< 0.5 s"})
    rows.append({"benchmark": "chain: graph time / plain numpy time", "value": t_graph / t_numpy, "unit": "x",
                 "target": "< 5x"})
    rows.append({"benchmark": "chain: frames per second", "value": frames / t_graph, "unit": "frames/s",
                 "target": ""})
    peak_10k = _peak_mb(lambda: g.evaluate(["n999.output"], inputs={"n0.input1": x}))
    x100 = np.linspace(0.0, 1.0, 100_000)
    peak_100k = _peak_mb(lambda: g.evaluate(["n999.output"], inputs={"n0.input1": x100}))
    rows.append({"benchmark": "chain: peak memory, 10,000 frames", "value": peak_10k, "unit": "MB",
                 "target": "< 300 MB"})
    rows.append({"benchmark": "chain: peak memory, 100,000 frames (output buffer 0.8 MB)", "value": peak_100k,
                 "unit": "MB", "target": "flat beyond the chunk size"})

    h = hierarchy_graph()
    ctl = np.linspace(-1.0, 1.0, frames)
    t_h = _timed(lambda: h.evaluate(["j199.worldMatrix"], inputs={"ctl.translateX": ctl}))
    rows.append({"benchmark": "200 joints + 200 utility nodes, 10,000 frames", "value": frames / t_h,
                 "unit": "frames/s", "target": ""})
    rows.append({"benchmark": "200 joints: peak memory, 10,000 frames",
                 "value": _peak_mb(lambda: h.evaluate(["j199.worldMatrix"], inputs={"ctl.translateX": ctl})),
                 "unit": "MB", "target": "< 300 MB"})

    few = np.linspace(-1.0, 1.0, 10)
    t_few = _timed(lambda: h.evaluate(["j199.worldMatrix"], inputs={"ctl.translateX": few}), repeat=7)
    rows.append({"benchmark": "200 joints + 200 utility nodes: one 10-frame evaluate (fixed cost per call)",
                 "value": t_few * 1e3, "unit": "ms", "target": ""})

    s = stretch_chain_graph()
    rng = np.random.default_rng(0)
    stretch = {f"s{i}.{attr}": rng.uniform(0.8, 1.25, (frames, 3)) for i in range(0, 50, 2)
               for attr in ("scale", "rotate")}
    inverse_plugs = [f"s{i}.worldInverseMatrix" for i in range(50)]
    t_s = _timed(lambda: s.evaluate(inverse_plugs, inputs=stretch))
    rows.append({"benchmark": "50 stretchy joints (animated scale, ssc): every worldInverseMatrix, 10,000 frames",
                 "value": frames / t_s, "unit": "frames/s", "target": ""})

    edits = 200
    def single_pose():
        for i in range(edits):
            g.set_attr("n0.input1", float(i))
            g.get_attr("n999.output")
    rows.append({"benchmark": "single-pose edit on the 1,000-node chain (set head, read tail)",
                 "value": edits / _timed(single_pose, repeat=1), "unit": "edits/s", "target": ""})
    def joint_edit():
        for i in range(edits):
            h.set_attr("ctl.translateX", i * 0.01)
            h.get_attr("j199.worldMatrix")
    rows.append({"benchmark": "single-pose edit on the 200-joint hierarchy", "value": edits / _timed(joint_edit, 1),
                 "unit": "edits/s", "target": ""})
    return rows


if __name__ == "__main__":
    for row in run():
        print(f"{row['benchmark']:<70} {row['value']:>12.4g} {row['unit']:<9} {row['target']}")
