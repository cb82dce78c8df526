"""The actor's complete rest mesh: the suit's quads plus triangles over added vertices (docs/body.md, "Rest mesh:
closing seams"; paper §5.1, last paragraph: "We manually add vertices to close the holes which come from areas of
the suit such as the zipper and the seams ... The result is a quad-dominant mesh").

The studio's suits carry corners only around their coded squares, so the corners' quads are patches 50-185 mm
apart: the gaps cannot be closed without new vertices.  :func:`complete_rest_mesh` adds them automatically on
anny's template surface (a Voronoi-dual remeshing, cf. ACVD, Valette et al. 2008):

1. anny's covered faces are split once at their edge midpoints (a finer graph for the discrete Voronoi cells);
   every corner joins that graph as a node linked to its face's vertices and edge midpoints;
2. added vertices: graph vertices farther than ``min_distance`` x spacing from every seed (the corners and, as
   blockers only, the quads' centres, so that no vertex is added inside a quad), by farthest-point sampling
   (multi-source Dijkstra over the covered faces' edges, ``scipy.sparse.csgraph``);
3. every graph vertex goes to its nearest seed (corners + added vertices; Dijkstra again); every subdivided face
   whose three vertices lie in three different cells gives the dual triangle of those seeds, clockwise seen from
   outside (the actor model's convention; anny's faces are counter-clockwise);
4. the suit's quads are kept: dual triangles over one quad's corners, across a quad's diagonal or along a quad
   edge on the quad's side are dropped; then every dual triangle on a non-manifold edge (more than two triangles,
   or twice in one direction) and every fold-over (normal against anny's there) is dropped;
5. the holes this leaves are triangulated by CGAL (``_core.body_fill_holes``, modules/body/rest_mesh.h), except
   one boundary loop per opening of the covered region (neck, wrists): the loop with the most seeds whose cell
   touches that opening; pieces that carry no suit corner (small closed caps of added vertices) are dropped.

Hand-written here: the midpoint subdivision, the farthest-point loop, the dual extraction and the filters
(numpy); the distances are scipy's Dijkstra, the hole filling CGAL's.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
import scipy.sparse.csgraph as csgraph
import trimesh
from scipy.spatial import cKDTree

from .. import _core

__all__ = ["RestMesh", "complete_rest_mesh", "mesh_topology"]


@dataclass
class RestMesh:
    """The complete rest mesh: the N corners, E added vertices and the triangles besides the quads.

    ``extra_face`` (E,) int64 and ``extra_bary`` (E, 3): where each added vertex sits on anny's template (a face
    and barycentric coordinates: an anny vertex one-hot, or an edge midpoint); ``triangles`` (T, 3) int64 over the
    N + E vertices (ids >= N are the added vertices), clockwise seen from outside like the quads;
    ``vertices_mm`` (N + E, 3) the positions on the given anny rest mesh; ``report`` (see
    :func:`complete_rest_mesh`).
    """

    extra_face: np.ndarray
    extra_bary: np.ndarray
    triangles: np.ndarray
    vertices_mm: np.ndarray
    report: dict = field(default_factory=dict)


def _split_quads(quads: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Each quad along its shorter diagonal, as ActorModel::Triangles() (both halves keep its orientation)."""
    d02 = np.linalg.norm(x[quads[:, 0]] - x[quads[:, 2]], axis=1)
    d13 = np.linalg.norm(x[quads[:, 1]] - x[quads[:, 3]], axis=1)
    s = (d02 <= d13)[:, None]
    return np.concatenate(
        [np.where(s, quads[:, [0, 1, 2]], quads[:, [0, 1, 3]]), np.where(s, quads[:, [0, 2, 3]], quads[:, [1, 2, 3]])]
    )


def _edge_keys(tris: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Directed (a * n + b) and undirected (min * n + max) keys of the triangles' edges, (T, 3) each."""
    a, b = tris, np.roll(tris, -1, axis=1)
    return a * n + b, np.minimum(a, b) * n + np.maximum(a, b)


def _bad_edges(tris: np.ndarray, n: int) -> np.ndarray:
    """Undirected keys of the non-manifold edges: in more than two triangles, or twice in one direction."""
    d, u = _edge_keys(tris, n)
    du, dc = np.unique(d, return_counts=True)
    uu, uc = np.unique(u, return_counts=True)
    twice = du[dc > 1]
    return np.union1d(uu[uc > 2], np.minimum(twice // n, twice % n) * n + np.maximum(twice // n, twice % n))


def mesh_topology(tris: np.ndarray, x: np.ndarray) -> dict:
    """Checks of a triangle mesh (ids into ``x``): used vertices, edges, faces, Euler characteristic,
    components, non-manifold edges, non-manifold vertices (more than one fan) and the boundary loops (vertex
    lists in the direction of their triangles' edges, longest first, with lengths in mm)."""
    tris = np.asarray(tris, dtype=np.int64)
    n = len(x)
    used = np.unique(tris)
    d, u = _edge_keys(tris, n)
    edges = np.unique(u)
    adj = sp.coo_matrix((np.ones(tris.size), (tris.ravel(), np.roll(tris, -1, axis=1).ravel())), shape=(n, n))
    ncomp, comp = csgraph.connected_components(adj, directed=False)
    components = len(np.unique(comp[used]))
    # boundary half-edges: a -> b with no b -> a
    dset = set(d.ravel().tolist())
    a_all, b_all = tris.ravel(), np.roll(tris, -1, axis=1).ravel()
    bnd = [(a, b) for a, b in zip(a_all.tolist(), b_all.tolist(), strict=True) if b * n + a not in dset]
    # non-manifold vertices: the faces around v form more than one fan (edge-connected through v)
    inc: dict[int, list[int]] = {}
    for f, t in enumerate(tris.tolist()):
        for v in t:
            inc.setdefault(v, []).append(f)
    nm_vertices = []
    for v, fs in inc.items():
        parent = {f: f for f in fs}

        def find(f, parent=parent):
            while parent[f] != f:
                parent[f] = parent[parent[f]]
                f = parent[f]
            return f

        by_edge: dict[int, int] = {}
        for f in fs:
            for w in tris[f].tolist():
                if w == v:
                    continue
                if w in by_edge:
                    parent[find(f)] = find(by_edge[w])
                else:
                    by_edge[w] = f
        if len({find(f) for f in fs}) > 1:
            nm_vertices.append(v)
    # loops: follow a -> b; at a vertex with several outgoing boundary half-edges take them in turn
    out: dict[int, list[int]] = {}
    for a, b in bnd:
        out.setdefault(a, []).append(b)
    loops = []
    for a0 in list(out):
        while out.get(a0):
            loop, a = [a0], out[a0].pop()
            while a != a0 and out.get(a):
                loop.append(a)
                a = out[a].pop()
            loops.append(loop)
    lengths = [float(np.linalg.norm(x[lp] - x[np.roll(lp, -1)], axis=1).sum()) for lp in loops]
    order = np.argsort(lengths)[::-1]
    return {
        "vertices": int(len(used)),
        "edges": int(len(edges)),
        "faces": int(len(tris)),
        "euler": int(len(used) - len(edges) + len(tris)),
        "components": int(components),
        "non_manifold_edges": int(len(_bad_edges(tris, n))),
        "non_manifold_vertices": nm_vertices,
        "loops": [loops[i] for i in order],
        "loop_lengths_mm": [lengths[i] for i in order],
    }


def complete_rest_mesh(
    corner_face,
    corner_bary,
    quads,
    anny_rest,
    anny_faces,
    covered,
    spacing_mm: float | None = None,
    *,
    min_distance: float = 0.7,
    max_normal_angle_deg: float = 75.0,
    max_hole_perimeter: float = 20.0,
    opening_names: list[str] | None = None,
    max_rounds: int = 8,
    subdivide: float = 4.0,
) -> RestMesh:
    """The complete, quad-dominant rest mesh (see the module's docstring).

    ``corner_face`` (N,) anny faces and ``corner_bary`` (N, 3) of the suit's corners (the registration's, or
    suit.json's ``face``/``bary``); ``quads`` (Q, 4) corner ids clockwise seen from outside; ``anny_rest`` (V, 3)
    mm and ``anny_faces`` (F, 3) (counter-clockwise from outside) anny's rest mesh of the phenotype; ``covered``
    (F,) bool, the faces the suit covers (``suitgen.make_panels(template)[1] >= 0``).  ``spacing_mm``: the target
    edge length (default the median quad edge).  Options: ``min_distance`` (x spacing: the farthest-point
    sampling stops when every covered point is this close to a seed), ``max_normal_angle_deg`` (a dual triangle
    whose normal is farther than this from anny's is a fold-over and dropped), ``max_hole_perimeter`` (x spacing:
    longer holes stay open), ``opening_names`` (a name per boundary loop of the covered region, in the order of
    :func:`covered_openings`; default: loop ids).

    The report: ``spacing_mm``, ``added_vertices``, ``triangles``, ``quads``, ``dual_triangles`` (before the
    filters), ``dropped`` (counts per filter), ``holes_filled``, ``holes_failed``, ``hole_triangles``,
    ``components``, ``euler``, ``non_manifold_edges``, ``non_manifold_vertices``, ``fold_overs`` (triangles of the
    result farther than ``max_normal_angle_deg`` from anny's normal), ``max_edge_mm``, ``open_loops`` (longest
    first: ``length_mm``, ``vertices`` (ids), ``centre_mm``, ``opening`` (the covered region's opening it is, or
    None)), ``openings`` (the covered region's boundary loops: ``name``, ``length_mm``, ``centre_mm``) and
    ``timings_s``.
    """
    t_start = time.perf_counter()
    timings = {}
    cf = np.asarray(corner_face, dtype=np.int64)
    cb = np.asarray(corner_bary, dtype=np.float64)
    quads = np.asarray(quads, dtype=np.int64)
    av = np.asarray(anny_rest, dtype=np.float64)
    af = np.asarray(anny_faces, dtype=np.int64)
    cov = np.asarray(covered, dtype=bool)
    n = len(cf)
    if cb.shape != (n, 3) or cf.ndim != 1:
        raise ValueError(f"corner_face (N,) and corner_bary (N, 3) expected, got {cf.shape} and {cb.shape}")
    if av.ndim != 2 or av.shape[1] != 3 or af.ndim != 2 or af.shape[1] != 3 or cov.shape != (len(af),):
        raise ValueError("anny_rest (V, 3), anny_faces (F, 3) and covered (F,) expected")
    if n == 0 or cf.min() < 0 or cf.max() >= len(af):
        raise ValueError("corner_face: out of range (or no corners)")
    if quads.ndim != 2 or quads.shape[1] != 4 or len(quads) == 0 or quads.min() < 0 or quads.max() >= n:
        raise ValueError("quads: expected a (Q, 4) array of corner ids")
    if not cov.any():
        raise ValueError("covered: no face is covered")
    corners = np.einsum("nk,nkc->nc", cb, av[af[cf]])
    if spacing_mm is None:
        spacing_mm = float(np.median(np.linalg.norm(corners[quads] - corners[np.roll(quads, 1, axis=1)], axis=2)))
    h = float(spacing_mm)
    if not h > 0:
        raise ValueError("spacing_mm must be > 0")

    # 1. The covered faces subdivided until every edge is at most spacing / subdivide (trimesh: each long edge
    # split at its midpoint, no T-junctions; anny's triangles reach 50 mm at the hips, too coarse a graph).
    fid = np.flatnonzero(cov)
    xs, fs, fs_row = trimesh.remesh.subdivide_to_size(
        av, af[fid], max_edge=h / subdivide, max_iter=20, return_index=True
    )
    fs = np.asarray(fs, dtype=np.int64)
    fs_parent = fid[fs_row]  # counter-clockwise like anny's
    ms = len(xs)
    # graph: the subdivided edges + each corner (node ms + i) linked to the vertices of its face's pieces
    ek = np.unique(_edge_keys(fs, ms)[1])
    ge = np.stack([ek // ms, ek % ms], 1)
    pk = np.unique(np.repeat(fs_parent, 3) * ms + fs.ravel())
    pairs = np.stack([pk // ms, pk % ms], 1)  # (anny face, sub-vertex), sorted
    lo, hi = np.searchsorted(pairs[:, 0], cf), np.searchsorted(pairs[:, 0], cf, side="right")
    cnt = hi - lo
    cn = np.repeat(np.arange(ms, ms + n), cnt)
    ct = pairs[np.repeat(lo, cnt) + (np.arange(cnt.sum()) - np.repeat(np.cumsum(cnt) - cnt, cnt)), 1]
    # a corner on an uncovered face: linked to that face's anny vertices
    out = cnt == 0
    cn = np.concatenate([cn, np.repeat(np.flatnonzero(out) + ms, 3)])
    ct = np.concatenate([ct, af[cf[out]].ravel()])
    ge = np.concatenate([ge, np.stack([cn, ct], 1)])
    xg = np.concatenate([xs, corners])
    w = np.linalg.norm(xg[ge[:, 0]] - xg[ge[:, 1]], axis=1) + 1e-9
    ng = ms + n
    g = sp.coo_matrix((w, (ge[:, 0], ge[:, 1])), shape=(ng, ng)).tocsr()
    g = (g + g.T).tocsr()
    in_graph = np.zeros(ng, dtype=bool)
    in_graph[fs.ravel()] = True
    in_graph[ms:] = True
    timings["graph"] = time.perf_counter() - t_start

    # 2. Farthest-point sampling, in batches (hand-written over scipy's Dijkstra): per round, the points farther
    # than max(r, dmax / 2) from every seed, farthest first, each accepted if no point accepted in this round is
    # within r of it (Euclidean: a lower bound of the surface distance, so accepted points are >= r apart on the
    # surface too); then one multi-source Dijkstra, limited to dmax, updates the distances.
    t = time.perf_counter()
    used = np.flatnonzero(in_graph[:ms])
    _, ci = cKDTree(xs[used]).query(corners[quads].mean(axis=1))
    blockers = np.unique(used[ci])
    seeds = np.arange(ms, ms + n)
    d = csgraph.dijkstra(g, directed=False, indices=np.concatenate([seeds, blockers]), min_only=True)
    d[~in_graph] = -1.0
    d[ms:] = -1.0
    r = min_distance * h
    added = []
    n_rounds = 0
    while True:
        dmax = float(d.max())
        if dmax <= r:
            break
        cand = np.flatnonzero(d > max(r, 0.5 * dmax))
        cand = cand[np.argsort(-d[cand], kind="stable")]
        near = cKDTree(xs[cand]).query_ball_point(xs[cand], r)
        blocked = np.zeros(len(cand), dtype=bool)
        batch = []
        for k in range(len(cand)):
            if not blocked[k]:
                batch.append(cand[k])
                blocked[near[k]] = True
        added += batch
        n_rounds += 1
        np.minimum(d, csgraph.dijkstra(g, directed=False, indices=batch, limit=dmax, min_only=True), out=d)
    added = np.array(added, dtype=np.int64)
    timings["sampling"] = time.perf_counter() - t

    # 3. Voronoi cells and their dual.
    t = time.perf_counter()
    seeds = np.concatenate([seeds, added])
    _, _, src = csgraph.dijkstra(g, directed=False, indices=seeds, min_only=True, return_predecessors=True)
    label_of_node = np.full(ng, -1, dtype=np.int64)
    label_of_node[seeds] = np.arange(len(seeds))
    label = np.where(src >= 0, label_of_node[np.maximum(src, 0)], -1)
    x = np.concatenate([corners, xs[added]])  # the N + E vertices
    lf = label[fs]
    three = (lf[:, 0] != lf[:, 1]) & (lf[:, 1] != lf[:, 2]) & (lf[:, 0] != lf[:, 2]) & (lf >= 0).all(1)
    dual = lf[three][:, [0, 2, 1]]  # clockwise seen from outside
    dual_parent = fs_parent[three]
    # duplicates (the same three seeds, any order) once
    sd = np.sort(dual, axis=1)
    _, keep = np.unique((sd[:, 0] * len(seeds) + sd[:, 1]) * len(seeds) + sd[:, 2], return_index=True)
    keep = np.sort(keep)
    dual, dual_parent = dual[keep], dual_parent[keep]
    n_dual = len(dual)
    timings["dual"] = time.perf_counter() - t

    # 4. Keep the quads.
    t = time.perf_counter()
    nx = len(x)
    qd = (quads * nx + np.roll(quads, -1, axis=1)).ravel()  # the quads' directed edges
    qdiag = np.concatenate(
        [
            np.minimum(quads[:, 0], quads[:, 2]) * nx + np.maximum(quads[:, 0], quads[:, 2]),
            np.minimum(quads[:, 1], quads[:, 3]) * nx + np.maximum(quads[:, 1], quads[:, 3]),
        ]
    )
    qkey = np.sort(quads, axis=1)
    # a dual triangle over one quad's corners: its three ids are three of the quad's four
    inquad = np.zeros(len(dual), dtype=bool)
    sd = np.sort(dual, axis=1)
    for drop in range(4):
        k3 = np.delete(qkey, drop, axis=1)
        kk = (k3[:, 0] * nx + k3[:, 1]) * nx + k3[:, 2]
        inquad |= np.isin((sd[:, 0] * nx + sd[:, 1]) * nx + sd[:, 2], kk)
    dd, du = _edge_keys(dual, nx)
    across = np.isin(du, qdiag).any(axis=1) & ~inquad
    along = np.isin(dd, qd).any(axis=1) & ~inquad & ~across
    # fold-overs: against anny's normal smoothed over the triangle's three Voronoi cells (the suit's scale:
    # a sock bridges the toes, whose own normals turn within one square)
    fsn = np.cross(xs[fs[:, 1]] - xs[fs[:, 0]], xs[fs[:, 2]] - xs[fs[:, 0]])  # area-weighted, outwards
    cell_n = np.zeros((len(seeds), 3))
    for k in range(3):
        ok = lf[:, k] >= 0
        np.add.at(cell_n, lf[ok, k], fsn[ok])
    cos_max = np.cos(np.radians(max_normal_angle_deg))

    def folded(tt):  # clockwise seen from outside: the right-hand normal points inwards
        tn = np.cross(x[tt[:, 1]] - x[tt[:, 0]], x[tt[:, 2]] - x[tt[:, 0]])
        ref = cell_n[tt].sum(axis=1)
        return -np.einsum("ij,ij->i", tn, ref) < cos_max * np.linalg.norm(tn, axis=1) * np.linalg.norm(ref, axis=1)

    fold = folded(dual)
    sel = ~(inquad | across | along | fold)
    tri = dual[sel]
    quad_tris = _split_quads(quads, x)
    n_nonmanifold = 0
    while True:  # drop every dual triangle on a non-manifold edge (the quads' triangles stay)
        bad = _bad_edges(np.concatenate([quad_tris, tri]), nx)
        if len(bad) == 0:
            break
        hit = np.isin(_edge_keys(tri, nx)[1], bad).any(axis=1)
        if not hit.any():
            raise ValueError("quads: not an oriented manifold (an edge in more than two quads or twice in one way)")
        n_nonmanifold += int(hit.sum())
        tri = tri[~hit]
    timings["filters"] = time.perf_counter() - t

    # 5. Fill the holes but the openings.
    t = time.perf_counter()
    openings = covered_openings(af, cov)
    opening_of_vertex = np.full(nx, -1, dtype=np.int64)
    open_info = []
    for k, lp in enumerate(openings):
        lab = label[lp]
        opening_of_vertex[lab[lab >= 0]] = k
        name = opening_names[k] if opening_names is not None else str(k)
        open_info.append(
            {
                "name": name,
                "length_mm": float(np.linalg.norm(av[lp] - av[np.roll(lp, -1)], axis=1).sum()),
                "centre_mm": av[lp].mean(axis=0).round(1).tolist(),
            }
        )
    # Rounds: fill; where a filling failed (a loop pinched at a non-manifold vertex) or folds over, drop the
    # extra triangles around the non-manifold vertices and the folded ones, and fill again.
    holes = {"filled": 0, "failed": 0, "triangles": 0, "rounds": 0, "cleared": 0}
    for rnd in range(max_rounds):
        fill, frep = _core.body_fill_holes(
            x, np.concatenate([quad_tris, tri]), opening_of_vertex, max_hole_perimeter * h
        )
        fill = np.asarray(fill, dtype=np.int64).reshape(-1, 3)
        tri = np.concatenate([tri, fill])
        holes["filled"] += int(frep["holes_filled"])
        holes["triangles"] += len(fill)
        holes["failed"] = int(frep["holes_failed"])
        holes["rounds"] = rnd + 1
        nm = mesh_topology(np.concatenate([quad_tris, tri]), x)["non_manifold_vertices"]
        bad = folded(tri) | np.isin(tri, nm).any(axis=1)
        if not bad.any() or rnd == max_rounds - 1:
            break
        holes["cleared"] += int(bad.sum())
        tri = tri[~bad]
    fill_count = holes["triangles"]
    # pieces with no suit corner (a closed cap of added vertices the dual and a hole filling left apart from the
    # body, 4-6 vertices) go: the body is the components that carry corners
    with_quads = np.concatenate([quad_tris, tri])
    adj = sp.coo_matrix(
        (np.ones(with_quads.size), (with_quads.ravel(), np.roll(with_quads, -1, axis=1).ravel())), shape=(nx, nx)
    )
    _, comp = csgraph.connected_components(adj, directed=False)
    stray = ~np.isin(comp[tri], comp[:n]).any(axis=1)
    stray_components = int(len(np.unique(comp[tri[stray][:, 0]]))) if stray.any() else 0
    tri = tri[~stray]
    # added vertices left in no triangle (their dual triangles dropped, the hole filled over them) go
    unused = np.setdiff1d(np.arange(n, nx), np.concatenate([quad_tris.ravel(), tri.ravel()]))
    if len(unused):
        keep_v = np.ones(nx, dtype=bool)
        keep_v[unused] = False
        remap = np.cumsum(keep_v) - 1
        x, tri, quad_tris = x[keep_v], remap[tri], remap[quad_tris]
        opening_of_vertex = opening_of_vertex[keep_v]
        cell_n = cell_n[keep_v]
        added = added[keep_v[n:]]
        nx = len(x)
    timings["holes"] = time.perf_counter() - t

    # Checks of the result.
    t = time.perf_counter()
    allt = np.concatenate([quad_tris, tri])
    topo = mesh_topology(allt, x)
    fold_tris = tri[folded(tri)]
    el = np.linalg.norm(x[tri] - x[np.roll(tri, -1, axis=1)], axis=2)
    open_loops = []
    for lp, length in zip(topo["loops"], topo["loop_lengths_mm"], strict=True):
        ks = opening_of_vertex[lp]
        ks = ks[ks >= 0]
        k = int(np.bincount(ks).argmax()) if len(ks) else None
        open_loops.append(
            {
                "length_mm": length,
                "vertices": [int(v) for v in lp],
                "centre_mm": x[lp].mean(axis=0).round(1).tolist(),
                "opening": open_info[k]["name"] if k is not None else None,
            }
        )
    timings["checks"] = time.perf_counter() - t
    timings["total"] = time.perf_counter() - t_start

    # where the added vertices sit on the template: a face of anny holding the sub-vertex, by projection
    holder = np.full(ms, -1, dtype=np.int64)
    holder[fs.ravel()] = np.repeat(fs_parent, 3)
    extra_face = holder[added]
    extra_bary = trimesh.triangles.points_to_barycentric(av[af[extra_face]], xs[added])
    extra_bary = np.clip(extra_bary, 0, None)
    extra_bary /= extra_bary.sum(axis=1, keepdims=True)

    report = {
        "spacing_mm": h,
        "added_vertices": int(len(added)),
        "unused_dropped": int(len(unused)),
        "sampling_rounds": n_rounds,
        "triangles": int(len(tri)),
        "quads": int(len(quads)),
        "dual_triangles": int(n_dual),
        "dropped": {
            "in_quad": int(inquad.sum()),
            "across_quad_diagonal": int(across.sum()),
            "along_quad_edge": int(along.sum()),
            "fold_over": int((fold & ~(inquad | across | along)).sum()),
            "non_manifold": n_nonmanifold,
        },
        "holes_filled": holes["filled"],
        "holes_failed": holes["failed"],
        "hole_triangles": fill_count,
        "hole_rounds": holes["rounds"],
        "cleared_triangles": holes["cleared"],
        "stray_components_dropped": stray_components,
        "components": topo["components"],
        "euler": topo["euler"],
        "non_manifold_edges": topo["non_manifold_edges"],
        "non_manifold_vertices": len(topo["non_manifold_vertices"]),
        "fold_overs": len(fold_tris),
        "fold_over_centres_mm": x[fold_tris].mean(axis=1).round(1).tolist(),
        "max_edge_mm": float(el.max()) if len(el) else 0.0,
        "open_loops": open_loops,
        "openings": open_info,
        "timings_s": timings,
    }
    return RestMesh(extra_face=extra_face, extra_bary=extra_bary, triangles=tri, vertices_mm=x, report=report)


def covered_openings(anny_faces, covered) -> list[np.ndarray]:
    """The boundary loops of the covered faces (anny vertex ids; libigl), longest (most vertices) first."""
    import igl

    loops = igl.boundary_loop_all(np.ascontiguousarray(np.asarray(anny_faces, dtype=np.int64)[covered]))
    return sorted((np.asarray(lp, dtype=np.int64) for lp in loops), key=len, reverse=True)
