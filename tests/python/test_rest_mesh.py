"""The complete rest mesh (suitcap.body.rest_mesh.complete_rest_mesh) on a seeded tiny studio suit.

The studio's suits carry corners only around their coded squares, so on the tiny suit (seed 3) the corners'
quads are patches 50-185 mm apart; complete_rest_mesh adds vertices on anny's surface between them.  On the true
fabric points (suit.json's face/bary) and the true phenotype the result must be one oriented 2-manifold
component covering the suit, open only at the suit's ends at the skin (the neck and the two wrists: the socks
close the feet), a sphere with three holes (Euler characteristic -1), with every quad kept.  The checks below
are independent of the module's own report (which is checked against them).
"""

from __future__ import annotations

import json
from collections import Counter

import numpy as np
import pytest

core = pytest.importorskip("suitcap._core")
if not hasattr(core, "body_fill_holes"):
    pytest.skip("suitcap._core built without body_fill_holes", allow_module_level=True)
from suitcap.body.rest_mesh import complete_rest_mesh  # noqa: E402


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    from suitcap.studio import studio

    out = tmp_path_factory.mktemp("rest_mesh") / "tiny"
    studio.generate(out, "tiny", 3, {"frames": 2, "keep_cameras": 2}, progress=False)
    return out


@pytest.fixture(scope="module")
def case(tiny):
    from suitcap.studio import body as bodymod
    from suitcap.studio import suitgen

    tm = bodymod.template()
    actor = json.loads((tiny / "truth" / "actor.json").read_text())
    anny, _ = bodymod.rest_mesh(actor["phenotype"])
    covered = suitgen.make_panels(tm)[1] >= 0
    suit = json.loads((tiny / "suit.json").read_text())
    face = np.array([c["face"] for c in suit["corners"]])
    bary = np.array([c["bary"] for c in suit["corners"]])
    quads = np.array([q["corners"] for q in json.loads((tiny / "suit" / "topology.json").read_text())["quads"]])
    mesh = complete_rest_mesh(face, bary, quads, anny, tm.faces, covered)
    return {
        "mesh": mesh,
        "quads": quads,
        "anny": anny,
        "faces": tm.faces,
        "covered": covered,
        "rest": np.array(actor["rest_corners_mm"]),
        "n": len(face),
    }


def _all_triangles(case):
    x, q = case["mesh"].vertices_mm, case["quads"]
    d02, d13 = np.linalg.norm(x[q[:, 0]] - x[q[:, 2]], axis=1), np.linalg.norm(x[q[:, 1]] - x[q[:, 3]], axis=1)
    s = (d02 <= d13)[:, None]
    halves = [np.where(s, q[:, [0, 1, 2]], q[:, [0, 1, 3]]), np.where(s, q[:, [0, 2, 3]], q[:, [1, 2, 3]])]
    return np.concatenate(halves + [case["mesh"].triangles])


def test_vertices_and_shapes(case):
    m, n = case["mesh"], case["n"]
    e = m.report["added_vertices"]
    assert m.extra_face.shape == (e,) and m.extra_bary.shape == (e, 3) and m.vertices_mm.shape == (n + e, 3)
    assert m.triangles.shape == (m.report["triangles"], 3)
    assert m.triangles.min() >= 0 and m.triangles.max() < n + e
    # the corners are the truth's rest corners (fabric points on the true phenotype)
    np.testing.assert_allclose(m.vertices_mm[:n], case["rest"], atol=1e-3)
    # the added vertices sit where extra_face/extra_bary say, on covered faces (to 1e-9 mm: a coordinate near 0 differs
    # by rounding, 1.7e-15 against 1.8e-16, with the summation order of einsum on some CPUs)
    anny, faces = case["anny"], case["faces"]
    bary_xyz = np.einsum("ek,ekc->ec", m.extra_bary, anny[faces[m.extra_face]])
    np.testing.assert_allclose(bary_xyz, m.vertices_mm[n:], rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(m.extra_bary.sum(1), 1)
    assert case["covered"][m.extra_face].all()
    # ... and away from the corners: >= 0.7 spacing along the surface; Euclidean, measured (seed 3): 99 % of
    # them >= 0.63 spacing, the minimum 0.45 (where the surface folds: the shoulders' creases)
    from scipy.spatial import cKDTree

    h = m.report["spacing_mm"]
    dist, _ = cKDTree(m.vertices_mm[:n]).query(m.vertices_mm[n:])
    assert dist.min() > 0.35 * h and np.quantile(dist, 0.01) > 0.55 * h
    # measured (seed 3): 1466 corners, 1210 quads, spacing 24.1 mm, 1465 added vertices
    assert 1200 < e < 1700
    assert m.report["quads"] == len(case["quads"])


def test_one_oriented_manifold_with_the_suit_openings(case):
    m = case["mesh"]
    x = m.vertices_mm
    tris = _all_triangles(case)
    directed = Counter((int(t[k]), int(t[(k + 1) % 3])) for t in tris for k in range(3))
    assert max(directed.values()) == 1  # every edge at most once per direction
    undirected = Counter(tuple(sorted(e)) for e in directed.elements())
    assert max(undirected.values()) <= 2
    # one component
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    used = np.unique(tris)
    a = sp.coo_matrix((np.ones(len(directed)), tuple(np.array(list(directed)).T)), shape=(len(x), len(x)))
    _, comp = connected_components(a, directed=False)
    assert len(np.unique(comp[used])) == 1 == m.report["components"]
    assert len(used) == len(x)  # every vertex in a triangle
    # open loops: the neck and the two wrists, nothing else (boundary half-edges traced independently)
    import igl

    loops = igl.boundary_loop_all(np.ascontiguousarray(tris))
    assert len(loops) == 3 == len(m.report["open_loops"])
    centres = sorted((x[lp].mean(0) for lp in loops), key=lambda c: c[0])
    lengths = sorted(np.linalg.norm(x[lp] - x[np.roll(lp, 1)], axis=1).sum() for lp in loops)
    right, neck, left = centres
    assert abs(neck[0]) < 30 and neck[2] > 1350  # the neck: on the midline, at the top
    assert right[0] < -400 and left[0] > 400 and abs(right[2] - left[2]) < 20  # the wrists, symmetric
    assert 100 < lengths[0] <= lengths[1] < 200 and 400 < lengths[2] < 650  # wrists ~145 mm, neck ~506 mm
    assert {lp["opening"] for lp in m.report["open_loops"]} == {"0", "1", "2"}
    # a sphere with three holes
    edges = len(undirected)
    assert len(used) - edges + len(tris) == 2 - 3 == m.report["euler"]
    assert m.report["non_manifold_edges"] == m.report["non_manifold_vertices"] == 0


def test_quads_kept_and_triangles_sane(case):
    m, q = case["mesh"], case["quads"]
    x, t = m.vertices_mm, m.triangles
    h = m.report["spacing_mm"]
    # no extra triangle on a quad: none over three of a quad's corners, none along a quad's diagonal, none on
    # a quad edge in the quad's own direction (with the manifold check: every quad is a face of the mesh)
    qsets = [set(map(int, r)) for r in q]
    qdirected = {(int(r[k]), int(r[(k + 1) % 4])) for r in q for k in range(4)}
    diagonals = {frozenset((int(r[0]), int(r[2]))) for r in q} | {frozenset((int(r[1]), int(r[3]))) for r in q}
    by_vertex = {}
    for i, s in enumerate(qsets):
        for v in s:
            by_vertex.setdefault(v, []).append(i)
    for tri in t.tolist():
        assert not any(len(qsets[i] & set(tri)) >= 3 for v in tri for i in by_vertex.get(v, []))
        for k in range(3):
            assert (tri[k], tri[(k + 1) % 3]) not in qdirected
            assert frozenset((tri[k], tri[(k + 1) % 3])) not in diagonals
    # no edge longer than 2.5 spacing (measured max 37 mm = 1.55 spacing)
    e = np.linalg.norm(x[t] - x[np.roll(t, 1, axis=1)], axis=2)
    assert e.max() < 2.5 * h
    # no fold-over: each triangle's normal within 90 degrees of anny's normal there (anny's area-weighted vertex
    # normals averaged within one spacing of the centroid); triangles are clockwise seen from outside
    anny, faces, cov = case["anny"], case["faces"], case["covered"]
    fn = np.cross(anny[faces[:, 1]] - anny[faces[:, 0]], anny[faces[:, 2]] - anny[faces[:, 0]])
    vn = np.zeros_like(anny)
    for k in range(3):
        np.add.at(vn, faces[cov][:, k], fn[cov])
    cv = np.unique(faces[cov])
    from scipy.spatial import cKDTree

    tree = cKDTree(anny[cv])
    cen = x[t].mean(1)
    ref = np.array([vn[cv[ids]].sum(0) for ids in tree.query_ball_point(cen, h)])
    tn = -np.cross(x[t[:, 1]] - x[t[:, 0]], x[t[:, 2]] - x[t[:, 0]])
    agree = np.einsum("ij,ij->i", tn, ref) > 0
    # measured (seed 3): 13 of 3380 disagree, all at the toes (z < 25 mm: anny's toes are finer than the squares,
    # the sock's triangles bridge them); none elsewhere
    assert agree[cen[:, 2] > 40].all()
    assert (~agree).sum() < 20
    # the surface covers the covered region: its area is close to the covered faces' area (a hole or an overlap
    # would show; measured ratio 0.96: the dual's edges cut the body's curvature and the openings' rims)
    tris = _all_triangles(case)
    area = 0.5 * np.linalg.norm(np.cross(x[tris[:, 1]] - x[tris[:, 0]], x[tris[:, 2]] - x[tris[:, 0]]), axis=1).sum()
    cov_area = 0.5 * np.linalg.norm(fn[cov], axis=1).sum()
    assert 0.9 < area / cov_area < 1.0


def test_speed(case):
    # a few seconds for a 1500-corner suit (measured 1.6 s)
    assert case["mesh"].report["timings_s"]["total"] < 10


def test_bad_input(case):
    anny, faces, cov = case["anny"], case["faces"], case["covered"]
    face, bary = np.zeros(4, int), np.full((4, 3), 1 / 3)
    with pytest.raises(ValueError, match="corner_bary"):
        complete_rest_mesh(face, bary[:3], [[0, 1, 2, 3]], anny, faces, cov)
    with pytest.raises(ValueError, match="quads"):
        complete_rest_mesh(face, bary, [[0, 1, 2, 9]], anny, faces, cov)
    with pytest.raises(ValueError, match="covered"):
        complete_rest_mesh(face, bary, [[0, 1, 2, 3]], anny, faces, cov[:-1])
    with pytest.raises(ValueError, match="corner_face"):
        complete_rest_mesh(face + len(faces), bary, [[0, 1, 2, 3]], anny, faces, cov)
    # the C++ hole filling validates its input
    with pytest.raises(core.Error, match="out of range"):
        core.body_fill_holes(np.zeros((3, 3)), [[0, 1, 5]], [-1, -1, -1])
    with pytest.raises(core.Error, match="oriented manifold"):
        core.body_fill_holes(np.zeros((3, 3)), [[0, 1, 2], [0, 1, 2]], [-1, -1, -1])
