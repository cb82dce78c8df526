"""The pattern layout of the registration (suitcap.body.register.layout_panels, step 5) on a surface with a known
answer: a printed square grid wrapped on a cylinder (a developable surface, so the grid's true image is an exact
isometry), whose "registered" corners have slid along the surface as the closest-point projection lets them: pairs
of neighbours swapped (their quads fold), noise, and corners no frame showed placed 60 mm off.
"""

from __future__ import annotations

import numpy as np
import pytest

igl = pytest.importorskip("igl")
from suitcap.body.register import RegisterOptions, _bary, bad_quads, layout_panels  # noqa: E402

RADIUS_MM = 70.0
SQUARE_MM = 24.0
NI, NJ = 12, 10  # grid points around and along


class _Cylinder:
    """Stands in for anny: ``faces`` (counter-clockwise seen from outside) and one panel holding them all."""

    def __init__(self, segments: int = 120, rows: int = 40, height_mm: float = 300.0):
        th = np.linspace(0, 2 * np.pi, segments, endpoint=False)
        z = np.linspace(-30.0, height_mm, rows)
        tt, zz = np.meshgrid(th, z, indexing="ij")
        self.rest = np.stack([RADIUS_MM * np.cos(tt), RADIUS_MM * np.sin(tt), zz], -1).reshape(-1, 3)
        f = []
        for a in range(segments):
            for b in range(rows - 1):
                v00, v01 = a * rows + b, a * rows + b + 1
                v10, v11 = ((a + 1) % segments) * rows + b, ((a + 1) % segments) * rows + b + 1
                f += [[v00, v10, v11], [v00, v11, v01]]
        self.faces = np.array(f, dtype=np.int64)

    def panel_faces(self, panel_index: int) -> np.ndarray:
        return np.arange(len(self.faces))


def _grid_point(g):
    th = g[:, 0] * SQUARE_MM / RADIUS_MM
    return np.stack([RADIUS_MM * np.cos(th), RADIUS_MM * np.sin(th), g[:, 1] * SQUARE_MM], 1)


@pytest.fixture
def scene():
    rng = np.random.default_rng(6)
    cyl = _Cylinder()
    gi, gj = np.meshgrid(np.arange(NI), np.arange(NJ), indexing="ij")
    grid = np.stack([gi.ravel(), gj.ravel()], 1).astype(float)
    cid = {(int(a), int(b)): k for k, (a, b) in enumerate(grid)}
    # clockwise seen from outside: up, right, down (the grid's x around, y up is counter-clockwise from outside)
    quads = np.array(
        [[cid[i, j], cid[i, j + 1], cid[i + 1, j + 1], cid[i + 1, j]] for i in range(NI - 1) for j in range(NJ - 1)]
    )
    topo = {"corner_grid": grid.tolist(), "quads": [{"corners": q.tolist()} for q in quads]}
    truth = _grid_point(grid)
    # the registration's output: truth slid along the surface by noise, 4 swapped neighbour pairs, 6 unseen
    # corners laid out 60 mm off
    y = truth + rng.normal(0, 1.5, truth.shape)
    for i, j in ((3, 3), (7, 5), (5, 8), (9, 2)):
        a, b = cid[i, j], cid[i + 1, j]
        y[[a, b]] = y[[b, a]]
    seen = np.ones(len(grid), dtype=bool)
    unseen = rng.choice(len(grid), 6, replace=False)
    seen[unseen] = False
    y[unseen] += np.array([0.0, 0.0, 60.0])
    _, idx, c = igl.point_mesh_squared_distance(y, cyl.rest, cyl.faces)
    faces = np.asarray(idx, dtype=np.int64)
    tri = cyl.rest[cyl.faces[faces]]
    bary = _bary(np.asarray(c), tri[:, 0], tri[:, 1], tri[:, 2])
    return cyl, topo, quads, truth, faces, bary, seen, unseen


def _positions(cyl, faces, bary):
    return np.einsum("nk,nkc->nc", bary, cyl.rest[cyl.faces[faces]])


def _normals(x):
    n = x.copy()
    n[:, 2] = 0
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def test_layout_unfolds_slid_corners_and_recovers_the_grid(scene):
    cyl, topo, quads, truth, faces, bary, seen, unseen = scene
    x0 = _positions(cyl, faces, bary)
    before = bad_quads(x0, quads, _normals(x0))
    assert before.sum() >= 8, before.sum()  # each swap folds its neighbours' quads
    err0 = np.linalg.norm(x0 - truth, axis=1)
    rep = layout_panels(cyl, cyl.rest, topo, np.zeros(len(faces), np.int64), faces, bary, seen, RegisterOptions())
    x1 = _positions(cyl, faces, bary)
    err1 = np.linalg.norm(x1 - truth, axis=1)
    print(
        f"layout: bad quads {before.sum()} -> {rep['bad_quads_after']}; error to the grid median "
        f"{np.median(err0):.1f} -> {np.median(err1):.1f} mm, max {err0.max():.1f} -> {err1.max():.1f} mm"
    )
    assert rep["bad_quads_before"] == before.sum()
    assert rep["bad_quads_after"] == 0 == bad_quads(x1, quads, _normals(x1)).sum()
    # on the surface (the projection keeps them there) and near their true grid points; the 8 swapped corners
    # (24 mm off) and the unseen ones (60 mm off) come back
    assert np.abs(np.linalg.norm(x1[:, :2], axis=1) - RADIUS_MM).max() < 0.5
    assert np.median(err1) < 2.5, np.median(err1)
    assert err1.max() < 6.0, err1.max()
    assert err1[unseen].max() < 6.0, err1[unseen]


def test_layout_keeps_a_clean_registration(scene):
    cyl, topo, quads, truth, _, _, _, _ = scene
    _, idx, c = igl.point_mesh_squared_distance(truth, cyl.rest, cyl.faces)
    faces = np.asarray(idx, dtype=np.int64)
    tri = cyl.rest[cyl.faces[faces]]
    bary = _bary(np.asarray(c), tri[:, 0], tri[:, 1], tri[:, 2])
    seen = np.ones(len(faces), dtype=bool)
    rep = layout_panels(cyl, cyl.rest, topo, np.zeros(len(faces), np.int64), faces, bary, seen, RegisterOptions())
    moved = np.linalg.norm(_positions(cyl, faces, bary) - truth, axis=1)
    print(f"clean registration: moved median {np.median(moved):.2f} mm, max {moved.max():.2f} mm")
    assert rep["bad_quads_before"] == rep["bad_quads_after"] == 0
    # a flat pattern springs against a curved surface: the free edge of the panel stretches a little (measured
    # 2.8 mm at the edge, 1/9 of a square, on this 70 mm radius); inside it stays put
    assert np.median(moved) < 1.0, np.median(moved)
    assert moved.max() < 3.5, moved.max()
