"""nurbsCurve / nurbsSurface shapes and their query nodes, against analytic values and
second methods (finite differences, dense polylines, brute-force searches)."""

import numpy as np
import pytest

from autorig.errors import GraphError
from autorig.graph import Graph
from autorig.graph.data import MeshData, NurbsCurveData, NurbsSurfaceData
from autorig.math import nurbs as nb
from autorig.math.triangles import closest_point_on_triangles


def make_curve(g, name, cvs, **attrs):
    g.create_node("nurbsCurve", name)
    for i, p in enumerate(np.asarray(cvs, dtype=float)):
        g.set_attr(f"{name}.controlPoints[{i}]", p)
    for k, v in attrs.items():
        g.set_attr(f"{name}.{k}", v)
    return name


def make_surface(g, name, grid, **attrs):
    """grid (n_u, n_v, 3) → controlPoints in Maya order iu·n_v + iv."""
    grid = np.asarray(grid, dtype=float)
    g.create_node("nurbsSurface", name)
    for iu in range(grid.shape[0]):
        for iv in range(grid.shape[1]):
            g.set_attr(f"{name}.controlPoints[{iu * grid.shape[1] + iv}]", grid[iu, iv])
    g.set_attr(f"{name}.spansV", grid.shape[1] - attrs.get("degreeV", 3))
    for k, v in attrs.items():
        g.set_attr(f"{name}.{k}", v)
    return name


def polyline_length(points):
    return np.linalg.norm(np.diff(points, axis=-2), axis=-1).sum(-1)


WAVY = np.array([[0, 0, 0], [1, 2, 0], [3, -1, 0.5], [4, 3, 1], [6, 0, 0], [7, 1, -1.0]])


# ---------------------------------------------------------------- nurbsCurve

def test_nurbs_curve_shape_outputs():
    g = Graph()
    make_curve(g, "crv", WAVY)
    data = g.get_attr("crv.local")
    assert isinstance(data, NurbsCurveData)
    assert data.knots.tolist() == [0, 0, 0, 1, 2, 3, 3, 3]       # Maya's uniform knots, 6-CV cubic
    assert g.get_attr("crv.spans") == 3
    assert (g.get_attr("crv.minValue"), g.get_attr("crv.maxValue")) == (0.0, 3.0)
    # The ends interpolate the end CVs (clamped knots).
    np.testing.assert_allclose(data.point(np.array([0.0, 3.0])), WAVY[[0, -1]], atol=1e-14)


def test_world_matrix_places_the_curve():
    g = Graph()
    make_curve(g, "crv", WAVY)
    m = np.eye(4)
    m[:3, :3] = [[0, -2, 0], [2, 0, 0], [0, 0, 2]]                  # rotate 90° about z, scale 2
    m[:3, 3] = [1, 2, 3]
    g.set_attr("crv.worldMatrix", m)
    u = np.linspace(0, 3, 11)
    local = g.get_attr("crv.local").point(u)
    world = g.get_attr("crv.worldSpace").point(u)
    np.testing.assert_allclose(world, local @ m[:3, :3].T + m[:3, 3], atol=1e-12)
    g.create_node("curveInfo", "ci")
    g.connect("crv.worldSpace", "ci.inputCurve")
    g.create_node("curveInfo", "ci_local")
    g.connect("crv.local", "ci_local.inputCurve")
    np.testing.assert_allclose(g.get_attr("ci.arcLength"), 2 * g.get_attr("ci_local.arcLength"), rtol=1e-12)


def test_custom_knots_and_degree():
    g = Graph()
    make_curve(g, "crv", WAVY[:5], degree=3, knots=[0, 0, 0, 1, 2, 2, 2])
    data = g.get_attr("crv.local")
    # rigging-math: u = 1 → basis (0, .25, .5, .25, 0)
    np.testing.assert_allclose(data.point(1.0), 0.25 * WAVY[1] + 0.5 * WAVY[2] + 0.25 * WAVY[3], atol=1e-14)
    g.set_attr("crv.degree", 1)
    g.set_attr("crv.knots", [0, 1, 2, 3, 4])
    np.testing.assert_allclose(g.get_attr("crv.local").point(2.5), 0.5 * (WAVY[2] + WAVY[3]), atol=1e-14)


def test_periodic_curve_closes():
    g = Graph()
    ang = np.linspace(0, 2 * np.pi, 8, endpoint=False)
    ring = np.stack([np.cos(ang), np.sin(ang), np.zeros(8)], -1)
    make_curve(g, "crv", ring, form="periodic")
    data = g.get_attr("crv.local")
    assert data.n_cvs == 11 and g.get_attr("crv.spans") == 8
    lo, hi = data.domain
    np.testing.assert_allclose(data.point(lo), data.point(hi), atol=1e-14)
    np.testing.assert_allclose(data.point(hi + 0.25), data.point(lo + 0.25), atol=1e-14)   # wraps


def test_bad_curve_input_raises_graph_errors():
    g = Graph()
    g.create_node("nurbsCurve", "crv")
    with pytest.raises(GraphError, match="control points"):
        g.get_attr("crv.local")
    g.set_attr("crv.controlPoints[0]", (0, 0, 0))
    g.set_attr("crv.controlPoints[2]", (1, 0, 0))
    with pytest.raises(GraphError, match="missing"):
        g.get_attr("crv.local")
    g.set_attr("crv.controlPoints[1]", (1, 1, 0))
    with pytest.raises(GraphError, match="at least 4"):
        g.get_attr("crv.local")
    g.set_attr("crv.degree", 2)
    g.set_attr("crv.knots", [0, 1, 2])
    with pytest.raises(GraphError, match="knots"):
        g.get_attr("crv.local")
    g.create_node("curveInfo", "ci")
    with pytest.raises(GraphError, match="not connected"):
        g.get_attr("ci.arcLength")


# ---------------------------------------------------------------- curveInfo

def test_curve_info_arc_length_controls_and_knots():
    g = Graph()
    make_curve(g, "crv", WAVY)
    g.create_node("curveInfo", "ci")
    g.connect("crv.worldSpace", "ci.inputCurve")
    dense = g.get_attr("crv.local").point(np.linspace(0, 3, 300001))
    np.testing.assert_allclose(g.get_attr("ci.arcLength"), polyline_length(dense), rtol=1e-8)
    np.testing.assert_allclose(g.get_attr("ci.controlPoints[3]"), WAVY[3])
    np.testing.assert_allclose(g.get_attr("ci.controlPoints[5].xValue"), 7.0)
    assert g.get_attr("ci.knots").tolist() == [0, 0, 0, 1, 2, 3, 3, 3]
    # Straight line with unevenly spaced CVs: exactly its length.
    g2 = Graph()
    make_curve(g2, "line", [[0, 0, 0], [0.1, 0, 0], [2.5, 0, 0], [2.6, 0, 0], [5, 0, 0]])
    g2.create_node("curveInfo", "ci")
    g2.connect("line.worldSpace", "ci.inputCurve")
    np.testing.assert_allclose(g2.get_attr("ci.arcLength"), 5.0, rtol=1e-12)


def test_curve_info_animated_batch():
    g = Graph()
    make_curve(g, "crv", WAVY)
    g.create_node("curveInfo", "ci")
    g.connect("crv.worldSpace", "ci.inputCurve")
    frames = 50
    end = WAVY[-1] + np.linspace(0, 5, frames)[:, None] * [1, 0.5, 0]
    out = g.evaluate(["ci.arcLength", "ci.controlPoints[5]"], inputs={"crv.controlPoints[5]": end})
    assert out["ci.arcLength"].shape == (frames,)
    np.testing.assert_allclose(out["ci.controlPoints[5]"], end)
    for f in (0, 17, 49):
        cvs = WAVY.copy()
        cvs[-1] = end[f]
        dense = NurbsCurveData.uniform(cvs).point(np.linspace(0, 3, 200001))
        # animated curves use a coarser table (4 Gauss–Legendre pieces per span)
        np.testing.assert_allclose(out["ci.arcLength"][f], polyline_length(dense), rtol=2e-8)



def test_animated_control_points_assemble_per_frame():
    """Some control points animated (one given as a strided view), the others constant, then
    every one animated: the shape's cvs (read back through curveInfo) are each frame's points."""
    g = Graph()
    make_curve(g, "crv", WAVY)
    g.create_node("curveInfo", "ci")
    g.connect("crv.local", "ci.inputCurve")
    plugs = [f"ci.controlPoints[{i}]" for i in range(len(WAVY))]
    rng = np.random.default_rng(5)
    frames = 40
    wide = rng.normal(size=(frames, 6))
    inputs = {f"crv.controlPoints[{i}]": WAVY[i] + rng.normal(size=(frames, 3)) for i in (0, 2, 3)}
    inputs["crv.controlPoints[1]"] = wide[:, ::2]                       # not contiguous
    out = g.evaluate(plugs, inputs)
    for i in range(len(WAVY)):
        expected = np.broadcast_to(inputs.get(f"crv.controlPoints[{i}]", WAVY[i]), (frames, 3))
        np.testing.assert_array_equal(np.broadcast_to(out[plugs[i]], (frames, 3)), expected)
    everything = {f"crv.controlPoints[{i}]": WAVY[i] + rng.normal(size=(frames, 3)) for i in range(len(WAVY))}
    out = g.evaluate(plugs, everything)
    for i in range(len(WAVY)):
        np.testing.assert_array_equal(out[plugs[i]], everything[f"crv.controlPoints[{i}]"])


# ---------------------------------------------------------------- pointOnCurveInfo

def quarter_circle_graph():
    g = Graph()
    make_curve(g, "arc", [[1, 0, 0], [1, 1, 0], [0, 1, 0]], degree=2, knots=[0, 0, 1, 1],
               weights=[1, np.sqrt(0.5), 1])
    g.create_node("pointOnCurveInfo", "poci")
    g.connect("arc.worldSpace", "poci.inputCurve")
    return g


def test_point_on_curve_info_on_an_exact_circle():
    g = quarter_circle_graph()
    u = np.linspace(0, 1, 9)
    out = g.evaluate(["poci.position", "poci.normalizedNormal", "poci.normalizedTangent",
                      "poci.curvatureRadius", "poci.curvatureCenter", "poci.tangent"],
                     inputs={"poci.parameter": u})
    pos = out["poci.position"]
    np.testing.assert_allclose(np.linalg.norm(pos, axis=-1), 1.0, atol=1e-14)
    np.testing.assert_allclose(out["poci.normalizedNormal"], -pos, atol=1e-12)   # toward the centre
    np.testing.assert_allclose(out["poci.curvatureRadius"], 1.0, atol=1e-12)
    np.testing.assert_allclose(out["poci.curvatureCenter"], 0.0, atol=1e-12)
    ccw = np.stack([-pos[:, 1], pos[:, 0], np.zeros(9)], -1)                      # counter-clockwise
    np.testing.assert_allclose(out["poci.normalizedTangent"], ccw, atol=1e-12)
    curve = g.get_attr("arc.worldSpace")
    h = 1e-6
    inner = u[1:-1]
    fd = (curve.point(inner + h) - curve.point(inner - h)) / (2 * h)
    np.testing.assert_allclose(out["poci.tangent"][1:-1], fd, atol=1e-7)


def test_point_on_curve_info_percentage_and_straight_line():
    g = Graph()
    make_curve(g, "crv", WAVY[:5])
    g.create_node("pointOnCurveInfo", "poci")
    g.connect("crv.worldSpace", "poci.inputCurve")
    g.set_attr("poci.turnOnPercentage", True)
    g.set_attr("poci.parameter", 0.5)                      # half of 0..2 → u = 1
    np.testing.assert_allclose(g.get_attr("poci.position"), 0.25 * WAVY[1] + 0.5 * WAVY[2] + 0.25 * WAVY[3])
    g2 = Graph()
    make_curve(g2, "line", [[0, 0, 0], [1, 1, 0], [2, 2, 0], [3, 3, 0]])
    g2.create_node("pointOnCurveInfo", "poci")
    g2.connect("line.worldSpace", "poci.inputCurve")
    g2.set_attr("poci.parameter", 0.3)
    np.testing.assert_allclose(g2.get_attr("poci.normal"), 0.0, atol=1e-12)
    assert g2.get_attr("poci.curvatureRadius") == 0.0
    np.testing.assert_allclose(g2.get_attr("poci.normalizedTangent"), np.array([1, 1, 0]) / np.sqrt(2))


def test_zero_length_curve_gives_no_nan():
    g = Graph()
    make_curve(g, "dot", [[1, 2, 3]] * 4)
    g.create_node("pointOnCurveInfo", "poci")
    g.connect("dot.worldSpace", "poci.inputCurve")
    g.create_node("curveInfo", "ci")
    g.connect("dot.worldSpace", "ci.inputCurve")
    out = g.evaluate(["poci.position", "poci.normalizedTangent", "poci.normalizedNormal",
                      "poci.curvatureCenter", "poci.curvatureRadius", "ci.arcLength"],
                     inputs={"poci.parameter": np.linspace(0, 1, 5)})
    for v in out.values():
        assert np.isfinite(v).all()
    np.testing.assert_allclose(out["poci.position"], np.tile([1, 2, 3.0], (5, 1)))
    assert np.all(out["ci.arcLength"] < 1e-12)


# ---------------------------------------------------------------- surfaces

def ribbon_grid():
    x = np.linspace(0, 5, 6)
    spine = np.stack([x, np.sin(x), 0.3 * x ** 1.5], -1)
    return np.stack([spine - [0, 0, 0.5], spine + [0, 0, 0.5]])     # (2, 6, 3): degree 1 × 3


def test_nurbs_surface_and_point_on_surface_info():
    g = Graph()
    grid = ribbon_grid()
    make_surface(g, "rib", grid, degreeU=1, degreeV=3)
    surf = g.get_attr("rib.local")
    assert isinstance(surf, NurbsSurfaceData) and surf.cvs.shape == (2, 6, 3)
    g.create_node("pointOnSurfaceInfo", "posi")
    g.connect("rib.worldSpace", "posi.inputSurface")
    rng = np.random.default_rng(1)
    u, v = rng.uniform(0.01, 0.99, 20), rng.uniform(0.01, 2.99, 20)
    out = g.evaluate(["posi.position", "posi.tangentU", "posi.tangentV", "posi.normalizedNormal",
                      "posi.normal", "posi.normalizedTangentV"],
                     inputs={"posi.parameterU": u, "posi.parameterV": v})
    # Independent evaluation: degree-1 interpolation between the two row curves.
    row0, row1 = NurbsCurveData.uniform(grid[0]), NurbsCurveData.uniform(grid[1])
    expect = (1 - u)[:, None] * row0.point(v) + u[:, None] * row1.point(v)
    np.testing.assert_allclose(out["posi.position"], expect, atol=1e-12)
    np.testing.assert_allclose(out["posi.tangentU"], row1.point(v) - row0.point(v), atol=1e-12)
    h = 1e-6
    fd_v = (surf.point(u, v + h) - surf.point(u, v - h)) / (2 * h)
    np.testing.assert_allclose(out["posi.tangentV"], fd_v, atol=1e-6)
    n = np.cross(out["posi.tangentU"], fd_v)
    np.testing.assert_allclose(out["posi.normalizedNormal"], n / np.linalg.norm(n, axis=-1, keepdims=True),
                               atol=1e-7)
    np.testing.assert_allclose(np.linalg.norm(out["posi.normalizedTangentV"], axis=-1), 1.0)
    g.set_attr("posi.turnOnPercentage", True)
    g.set_attr("posi.parameterU", 0.5)
    g.set_attr("posi.parameterV", 0.5)
    np.testing.assert_allclose(g.get_attr("posi.position"), 0.5 * (row0.point(1.5) + row1.point(1.5)), atol=1e-12)


def test_closest_point_on_surface_node_on_a_plane_and_ribbon():
    g = Graph()
    plane = np.array([[[0, 0, 0], [0, 4, 0]], [[2, 0, 0], [2, 4, 0.0]]])   # u along x (0..2), v along y
    make_surface(g, "pl", plane, degreeU=1, degreeV=1)
    g.create_node("closestPointOnSurface", "cps")
    g.connect("pl.worldSpace", "cps.inputSurface")
    q = np.array([[0.5, 1, 3], [1.5, 3, -2], [3, 5, 1], [-1, 2, 0]])
    out = g.evaluate(["cps.position", "cps.parameterU", "cps.parameterV"], inputs={"cps.inPosition": q})
    expect = np.stack([np.clip(q[:, 0], 0, 2), np.clip(q[:, 1], 0, 4), np.zeros(4)], -1)
    np.testing.assert_allclose(out["cps.position"], expect, atol=1e-12)
    np.testing.assert_allclose(out["cps.parameterU"], expect[:, 0] / 2, atol=1e-12)
    np.testing.assert_allclose(out["cps.parameterV"], expect[:, 1] / 4, atol=1e-12)
    # Curved ribbon: the result is no farther than any point of a dense grid.
    g2 = Graph()
    make_surface(g2, "rib", ribbon_grid(), degreeU=1, degreeV=3)
    g2.create_node("closestPointOnSurface", "cps")
    g2.connect("rib.worldSpace", "cps.inputSurface")
    rng = np.random.default_rng(3)
    q = rng.uniform([-1, -2, -1], [6, 2, 4], size=(64, 3))
    out = g2.evaluate(["cps.position"], inputs={"cps.inPosition": q})["cps.position"]
    surf = g2.get_attr("rib.local")
    gu, gv = np.meshgrid(np.linspace(0, 1, 101), np.linspace(0, 3, 901), indexing="ij")
    dense = surf.point(gu.ravel(), gv.ravel())
    brute = np.sqrt(((q[:, None] - dense[None]) ** 2).sum(-1)).min(1)
    got = np.linalg.norm(out - q, axis=-1)
    assert (got <= brute + 1e-9).all() and np.allclose(got, brute, atol=5e-3)


# ---------------------------------------------------------------- closestPointOnMesh

def grid_mesh(n=6, size=2.0):
    """A flat n×n vertex grid in the xy plane (z = 0), uvs = xy / size, 2 triangles per cell."""
    xs = np.linspace(0, size, n)
    x, y = np.meshgrid(xs, xs, indexing="ij")
    verts = np.stack([x.ravel(), y.ravel(), np.zeros(n * n)], -1)
    faces = []
    for i in range(n - 1):
        for j in range(n - 1):
            a, b, c, d = i * n + j, (i + 1) * n + j, (i + 1) * n + j + 1, i * n + j + 1
            faces += [[a, b, c], [a, c, d]]
    return MeshData(verts, np.array(faces), uvs=verts[:, :2] / size)


def mesh_graph(mesh):
    g = Graph()
    g.create_node("closestPointOnMesh", "cpm")
    g.set_attr("cpm.inMesh", mesh)
    return g


def test_closest_point_on_mesh_plane():
    mesh = grid_mesh()
    g = mesh_graph(mesh)
    q = np.array([[0.3, 0.7, 1.0], [1.9, 0.1, -3.0], [5.0, 1.0, 0.5]])
    out = g.evaluate(["cpm.position", "cpm.normal", "cpm.parameterU", "cpm.parameterV",
                      "cpm.closestFaceIndex", "cpm.closestVertexIndex"], inputs={"cpm.inPosition": q})
    expect = np.stack([np.clip(q[:, 0], 0, 2), np.clip(q[:, 1], 0, 2), np.zeros(3)], -1)
    np.testing.assert_allclose(out["cpm.position"], expect, atol=1e-12)
    np.testing.assert_allclose(out["cpm.normal"], np.tile([0, 0, 1.0], (3, 1)), atol=1e-12)
    np.testing.assert_allclose(out["cpm.parameterU"], expect[:, 0] / 2, atol=1e-12)
    np.testing.assert_allclose(out["cpm.parameterV"], expect[:, 1] / 2, atol=1e-12)
    # The face found contains the point, and the vertex is the nearest grid vertex on it.
    for k in range(3):
        tri = mesh.vertices[mesh.faces[out["cpm.closestFaceIndex"][k]]]
        assert np.min(np.linalg.norm(tri - expect[k], axis=-1)) < 0.5
        v = mesh.vertices[out["cpm.closestVertexIndex"][k]]
        assert np.linalg.norm(v - expect[k]) <= np.min(np.linalg.norm(tri - expect[k], axis=-1)) + 1e-12


def sphere_mesh():
    import trimesh
    m = trimesh.creation.icosphere(subdivisions=2, radius=1.5)
    return MeshData(np.asarray(m.vertices), np.asarray(m.faces))


def test_closest_point_on_mesh_matches_brute_force_on_a_sphere():
    mesh = sphere_mesh()
    rng = np.random.default_rng(0)
    q = rng.normal(size=(300, 3)) * rng.uniform(0.1, 4, (300, 1))
    r = mesh.closest_point(q)
    tri = mesh.vertices[mesh.faces]
    p, _ = closest_point_on_triangles(q[:, None], tri[None, :, 0], tri[None, :, 1], tri[None, :, 2])
    brute = np.linalg.norm(p - q[:, None], axis=-1).min(1)
    np.testing.assert_allclose(np.linalg.norm(r["position"] - q, axis=-1), brute, atol=1e-12)
    # Interpolated normals of a sphere point roughly outward.
    assert np.all(np.sum(r["normal"] * normalize_rows(r["position"]), -1) > 0.95)


def normalize_rows(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def test_closest_point_on_mesh_input_matrix_rigid_and_nonuniform():
    mesh = sphere_mesh()
    rng = np.random.default_rng(1)
    q = rng.normal(size=(40, 3)) * 3
    for scale in ((1.0, 1.0, 1.0), (2.0, 2.0, 2.0), (1.0, 3.0, 0.5)):
        m = np.eye(4)
        c, s = np.cos(0.7), np.sin(0.7)
        m[:3, :3] = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ np.diag(scale)
        m[:3, 3] = [0.5, -1, 2]
        g = mesh_graph(mesh)
        g.set_attr("cpm.inputMatrix", m)
        out = g.evaluate(["cpm.position", "cpm.normal"], inputs={"cpm.inPosition": q})
        world = MeshData(mesh.vertices @ m[:3, :3].T + m[:3, 3], mesh.faces)
        tri = world.vertices[world.faces]
        p, _ = closest_point_on_triangles(q[:, None], tri[None, :, 0], tri[None, :, 1], tri[None, :, 2])
        brute = np.linalg.norm(p - q[:, None], axis=-1).min(1)
        np.testing.assert_allclose(np.linalg.norm(out["cpm.position"] - q, axis=-1), brute, atol=1e-9)
        np.testing.assert_allclose(np.linalg.norm(out["cpm.normal"], axis=-1), 1.0)


def test_closest_point_on_animated_mesh():
    base = grid_mesh()
    lift = np.linspace(0, 3, 7)
    verts = base.vertices[None] + lift[:, None, None] * [0, 0, 1]
    mesh = MeshData(verts, base.faces, base.uvs)
    g = mesh_graph(mesh)
    g.set_attr("cpm.inPosition", (0.5, 0.5, 10.0))
    out = g.get_attr("cpm.position")
    np.testing.assert_allclose(out, np.stack([np.full(7, 0.5), np.full(7, 0.5), lift], -1), atol=1e-12)


def test_collapsed_surface_gives_no_nan():
    g = Graph()
    make_surface(g, "pt", np.zeros((2, 4, 3)) + [1.0, 2.0, 3.0], degreeU=1, degreeV=3)
    g.create_node("pointOnSurfaceInfo", "posi")
    g.connect("pt.worldSpace", "posi.inputSurface")
    g.create_node("closestPointOnSurface", "cps")
    g.connect("pt.worldSpace", "cps.inputSurface")
    out = g.evaluate(["posi.position", "posi.normalizedNormal", "posi.normalizedTangentU", "cps.position",
                      "cps.parameterU", "cps.parameterV"],
                     inputs={"posi.parameterV": np.linspace(0, 1, 4), "cps.inPosition": np.eye(3)[[0, 1, 2, 0]]})
    for v in out.values():
        assert np.isfinite(v).all()
    np.testing.assert_allclose(out["cps.position"], np.tile([1, 2, 3.0], (4, 1)), atol=1e-12)


def test_graph_with_curves_round_trips_through_json():
    g = Graph()
    make_curve(g, "crv", WAVY)
    g.create_node("motionPath", "mp")
    g.connect("crv.worldSpace", "mp.geometryPath")
    g.set_attr("mp.follow", True)
    g.set_attr("mp.fractionMode", True)
    g.set_attr("mp.uValue", 0.4)
    g.create_node("closestPointOnMesh", "cpm")
    g.set_attr("cpm.inMesh", grid_mesh())
    g.connect("mp.allCoordinates", "cpm.inPosition")
    g2 = Graph.from_json(g.to_json())
    for plug in ("mp.allCoordinates", "mp.rotate", "cpm.position", "cpm.parameterU"):
        np.testing.assert_allclose(g2.get_attr(plug), g.get_attr(plug), atol=1e-12)


def test_closest_point_coherent_equals_the_global_search_on_a_moving_ribbon():
    """Frame-coherent warm starts (a joint riding a skinned ribbon) give the global result."""
    from autorig.graph.data import NurbsSurfaceData

    rng = np.random.default_rng(31)
    x = np.linspace(0, 6, 7)
    spine = np.stack([x, 0.5 * np.sin(x), np.zeros(7)], -1)
    cvs = np.stack([spine - [0, 0, 0.5], spine + [0, 0, 0.5]])
    F = 300
    t = np.linspace(0, 2 * np.pi, F)
    bend = np.stack([np.zeros(F), np.sin(t), 0.5 * np.cos(t)], -1)[:, None, None, :] * (x / 6)[:, None] ** 2
    surf = NurbsSurfaceData.uniform(cvs + bend, 1, 3)
    v = 2.0 + 1.5 * np.sin(3 * t)                                  # sliding along the ribbon
    q = surf.point(0.5, v) + 0.05 * np.stack([np.cos(5 * t), np.sin(7 * t), np.cos(3 * t)], -1)
    q[::37] += rng.normal(scale=1.0, size=q[::37].shape)          # a few frames jump far away
    u_c, v_c, pos_c, d_c = surf.closest_point_coherent(q)
    u_g, v_g, pos_g, d_g = surf.closest_point(q)
    np.testing.assert_allclose(d_c, d_g, atol=1e-9)
    np.testing.assert_allclose(pos_c, pos_g, atol=1e-6)
    # and both are true minima against a dense brute force per frame
    gu, gv = np.meshgrid(np.linspace(0, 1, 21), np.linspace(0, 4, 801), indexing="ij")
    dense = nb.surface_point(surf.cvs[:, None], surf.knots_u, surf.knots_v, 1, 3, gu.ravel(), gv.ravel())  # (F, K, 3)
    brute = np.linalg.norm(dense - q[:, None], axis=-1).min(1)
    assert np.all(d_c <= brute + 1e-9)


# ---------------------------------------------------------------- speed pass: animated fraction mode

def _wiggly_curve_graph(frames, rng):
    g = Graph()
    cvs = np.c_[np.arange(7.0), np.zeros(7), np.zeros(7)]
    make_curve(g, "crv", cvs)
    moving = cvs[5] + rng.normal(scale=0.5, size=(frames, 3))
    return g, cvs, moving


def test_motion_path_fraction_mode_on_animated_curve_matches_single_poses():
    """fractionMode on an animated curve (one batched arc-length table, per-frame span
    polynomials) puts each frame where the single-pose evaluation of that frame's curve
    does (dense constant-curve table), and at the asked fraction of the arc length."""
    rng = np.random.default_rng(5)
    g, cvs, moving = _wiggly_curve_graph(200, rng)
    g.create_node("motionPath", "mp")
    g.connect("crv.worldSpace", "mp.geometryPath")
    g.set_attr("mp.fractionMode", True)
    g.set_attr("mp.follow", True)
    fraction = rng.uniform(0, 1, 200)
    out = g.evaluate(["mp.allCoordinates", "mp.rotate"], {"crv.controlPoints[5]": moving, "mp.uValue": fraction})
    for f in (0, 17, 99, 199):
        g.set_attr("crv.controlPoints[5]", moving[f])
        g.set_attr("mp.uValue", fraction[f])
        np.testing.assert_allclose(out["mp.allCoordinates"][f], g.get_attr("mp.allCoordinates"), atol=1e-7)
        np.testing.assert_allclose(out["mp.rotate"][f], g.get_attr("mp.rotate"), atol=1e-5)
        frame_cvs = cvs.copy()
        frame_cvs[5] = moving[f]
        curve = NurbsCurveData.uniform(frame_cvs)
        uu = np.linspace(0, 4, 200001)
        pts = curve.point(uu)
        seg = np.r_[0, np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=-1))]
        at = pts[np.searchsorted(seg, fraction[f] * seg[-1])]          # brute force: walk the polyline
        np.testing.assert_allclose(out["mp.allCoordinates"][f], at, atol=1e-4)


def test_motion_paths_and_curve_info_on_one_animated_curve_share_its_table(monkeypatch):
    """Several motionPaths in fractionMode reading one animated curve build its arc-length
    table once per evaluation chunk (the cached table on the curve data), and their
    results equal those of each path evaluated alone."""
    rng = np.random.default_rng(9)
    g, _, moving = _wiggly_curve_graph(300, rng)
    for i, f in enumerate((0.2, 0.5, 0.8)):
        g.create_node("motionPath", f"mp{i}")
        g.connect("crv.worldSpace", f"mp{i}.geometryPath")
        g.set_attr(f"mp{i}.fractionMode", True)
        g.set_attr(f"mp{i}.uValue", f)
    g.create_node("curveInfo", "ci")
    g.connect("crv.worldSpace", "ci.inputCurve")
    plugs = [f"mp{i}.allCoordinates" for i in range(3)] + ["ci.arcLength"]
    calls = []
    real = nb.FramedArcLength                   # the animated curve's span-by-span table
    monkeypatch.setattr(nb, "FramedArcLength", lambda *a, **k: calls.append(1) or real(*a, **k))
    out = g.evaluate(plugs, {"crv.controlPoints[5]": moving}, chunk_size=100)
    assert len(calls) == 3                                              # one table per chunk
    for i in range(3):
        alone = g.evaluate([f"mp{i}.allCoordinates"], {"crv.controlPoints[5]": moving})
        np.testing.assert_array_equal(out[f"mp{i}.allCoordinates"], alone[f"mp{i}.allCoordinates"])
    assert out["mp1.allCoordinates"].shape == (300, 3) and out["ci.arcLength"].shape == (300,)
