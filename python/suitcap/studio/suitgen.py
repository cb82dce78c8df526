"""Suit generation: sewing panels on the anny body, a checkerboard per panel, unique codes.

How a suit is made (docs/studio.md, "Suit"):

1. **Panels.**  anny's UV islands are the starting pieces.  The big body island
   (torso, arms and legs in one piece, with a front/back cut) is split into
   torso, two sleeves and two legs by the skinning weights of the bone groups
   (a face goes to the group with the largest mean weight), the neck, head,
   hands and mouth parts are not covered, the two feet islands are the socks.
   Small stray components are merged into their neighbour.
2. **Flattening.**  Each panel is flattened to the plane in millimetres with
   libigl (LSCM start, then ARAP), so the panel is a true-scale sewing pattern;
   fabric stretch on the body is the remaining ARAP distortion plus the
   actor's difference from the suit's reference body.  The pattern is turned
   so that the body's up direction is +y (the fabric grain runs along the
   body).
3. **Checkerboard.**  Each panel carries a regular grid of ``square_mm``
   squares at a random offset; cell (i, j) is white iff i + j is even.  A cell
   is *full* if it lies inside the panel with a seam allowance; a grid point is
   an X-junction iff its four cells are full; a white cell whose four corners
   are X-junctions is *codable*.  Codes go to codable cells (at most 625).  The
   suit's corners are the X-junctions touching a coded square; other
   X-junctions are listed as ``ignore`` junctions (real X-junctions, no label).
4. **Codes.**  Unique pairs over the alphabet, an upright orientation chosen
   per square (0/90/180/270 degrees); corner order clockwise seen from outside
   the body, starting at the upright code's top-left.
5. Every corner is a fixed point of the fabric: a triangle of the template and
   barycentric coordinates, so it follows any phenotype, pose and
   deformation of the mesh exactly.

Panel-flat coordinates: x right, y up, seen from *outside* the body (the
template's triangles are counter-clockwise from outside, and stay so).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np
import scipy.sparse as sp
import scipy.sparse.csgraph as csgraph

from . import body as bodymod

ALPHABET = "1234567ABCDEFGJKLMPQRTUVY"

# Suit sizes: the reference body the pattern is cut for, and the square size.
SUIT_PRESETS = {
    "medium": dict(
        reference={"gender": 0.5, "age": 0.5, "muscle": 0.5, "weight": 0.5, "height": 0.5, "proportions": 0.5},
        square_mm=24.0,
    ),
    "small": dict(
        reference={"gender": 0.8, "age": 0.5, "muscle": 0.4, "weight": 0.4, "height": 0.36, "proportions": 0.5},
        square_mm=24.0,
    ),
}

# Bone-label predicates of the panel groups (body island).
_ARM = ("upperarm", "lowerarm", "wrist", "finger", "metacarpal")
_LEG = ("upperleg", "lowerleg", "foot", "toe")
PANEL_GROUPS = {
    "sleeve.L": lambda lab: lab.endswith(".L") and lab.startswith(_ARM),
    "sleeve.R": lambda lab: lab.endswith(".R") and lab.startswith(_ARM),
    "leg.L": lambda lab: lab.endswith(".L") and lab.startswith(_LEG),
    "leg.R": lambda lab: lab.endswith(".R") and lab.startswith(_LEG),
    "neck": lambda lab: lab.startswith(("neck", "head", "eye")),
}
UNCOVERED = "skin"  # faces without suit: head, neck, hands, mouth
SEAM_ALLOWANCE_MM = 2.0  # a full cell keeps this distance from the panel edge
# a printed grid point at least this far inside a panel's outline is an X-junction (listed as ignore). 0: every
# printed grid point on the panel. Junctions cut by a seam still read as X-junctions at the studio's square sizes
# and CornerdetNet finds them; with the session-1..17 margin of 3 mm the truth left them out, and the scorer counted
# them as false positives (docs/studio.md "Ignore junctions").
PRINTED_XJ_MARGIN_MM = 0.0
RASTER_PX_PER_MM = 1.0  # panel masks / face-id images for point location


@dataclass
class Panel:
    name: str
    faces: np.ndarray  # template face indices
    uvv: np.ndarray  # UV-vertex indices used (local vertex k = uvv[k])
    local_faces: np.ndarray  # (m, 3) indices into uvv
    flat: np.ndarray = None  # (len(uvv), 2) mm, x right / y up seen from outside
    origin: np.ndarray = None  # grid origin (mm) in flat coordinates
    bbox: np.ndarray = None  # [x0, y0, x1, y1] mm, the pattern's extent (flat, with margin)
    atlas_px: tuple = None  # (col0, row0) of the bbox's top-left in the texture atlas
    cells: tuple = None  # (i0, j0, i1, j1) grid cells covered by bbox
    stretch: dict = field(default_factory=dict)  # flattening distortion statistics


@dataclass
class SuitDesign:
    name: str
    square_mm: float
    reference: dict
    panels: list
    corners: list  # dicts: id, panel, face, bary, flat
    codes: list  # dicts: code, corners, panel, cell, orientation, style
    squares: list  # all quads with 4 suit corners (meshing): dicts corners, white, code or None
    ignore: list  # non-suit X-junctions: dicts panel, face, bary
    tex_per_mm: float = 4.0
    atlas_size: tuple = None  # (W, H) texels
    seed: int = 0
    codable_count: int = 0  # codable white squares before the max_codes limit
    panel_of_face: np.ndarray = None  # (M,) panel index of each template face, -1 = uncovered
    skin_px: tuple = None  # atlas block of the uncovered parts

    @property
    def num_corners(self) -> int:
        return len(self.corners)


# --------------------------------------------------------------------------
# panels
# --------------------------------------------------------------------------
def _cross2(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """z of the cross product of 2-D vectors."""
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def _face_components(faces_uv: np.ndarray, mask: np.ndarray, num_uv: int) -> np.ndarray:
    """Connected components (through shared UV edges) of the faces in ``mask``; -1 elsewhere."""
    idx = np.flatnonzero(mask)
    if len(idx) == 0:
        return np.full(len(faces_uv), -1)
    e = np.concatenate([faces_uv[idx][:, [0, 1]], faces_uv[idx][:, [1, 2]], faces_uv[idx][:, [2, 0]]])
    e = np.sort(e, axis=1)
    owner = np.tile(np.arange(len(idx)), 3)
    key = e[:, 0] * num_uv + e[:, 1]
    order = np.argsort(key, kind="stable")
    ks = key[order]
    same = np.flatnonzero(ks[1:] == ks[:-1])
    a, b = owner[order[same]], owner[order[same + 1]]
    g = sp.coo_matrix((np.ones(len(a)), (a, b)), shape=(len(idx), len(idx)))
    _, lab = csgraph.connected_components(g, directed=False)
    out = np.full(len(faces_uv), -1)
    out[idx] = lab
    return out


def _uv_islands(tm: bodymod.Template) -> np.ndarray:
    return _face_components(tm.faces_uv, np.ones(len(tm.faces_uv), bool), len(tm.uv))


def make_panels(tm: bodymod.Template) -> tuple[list[Panel], np.ndarray]:
    """Split the template into panels; returns the panels and the per-face panel index (-1 = uncovered)."""
    islands = _uv_islands(tm)
    nisl = islands.max() + 1
    # anny's own UV areas identify the islands robustly: the body is by far the largest
    area = np.zeros(nisl)
    u2 = tm.uv[tm.faces_uv]
    a2 = 0.5 * np.abs(_cross2(u2[:, 1] - u2[:, 0], u2[:, 2] - u2[:, 0]))
    np.add.at(area, islands, a2)
    dense = tm.dense_weights()
    groups = {
        n: dense[:, [i for i, lab in enumerate(tm.bone_labels) if p(lab)]].sum(1) for n, p in PANEL_GROUPS.items()
    }
    foot_w = dense[:, [i for i, lab in enumerate(tm.bone_labels) if lab.startswith(("foot", "toe"))]].sum(1)
    body_isl = int(np.argmax(area))
    names = list(PANEL_GROUPS)
    face_label = np.full(len(tm.faces), -1)  # index into names + ["torso", "sock.L", "sock.R"]
    all_names = names + ["torso", "sock.L", "sock.R"]
    G = np.stack([groups[n] for n in names], 1)[tm.faces].mean(1)  # (M, groups)
    fb = islands == body_isl
    lab = np.where(G.max(1) > 0.5, G.argmax(1), len(names))  # else: torso
    face_label[fb] = lab[fb]
    # the feet islands: mostly foot/toe weight, one per side
    for i in range(nisl):
        if i == body_isl:
            continue
        m = islands == i
        fv = np.unique(tm.faces[m])
        if foot_w[fv].mean() > 0.5:
            side = "L" if groups["leg.L"][fv].mean() > groups["leg.R"][fv].mean() else "R"
            face_label[m] = all_names.index(f"sock.{side}")
    # smooth stray bits: components smaller than the label's largest go to the most common neighbour
    for _ in range(3):
        changed = False
        for li in range(len(all_names)):
            comp = _face_components(tm.faces_uv, face_label == li, len(tm.uv))
            if comp.max() < 1:
                continue
            sizes = np.bincount(comp[comp >= 0])
            keep = int(np.argmax(sizes))
            for c in np.flatnonzero(sizes):
                if c == keep:
                    continue
                fs = np.flatnonzero(comp == c)
                nb = _neighbour_labels(tm, fs, face_label)
                nb = nb[nb != li]
                face_label[fs] = np.bincount(nb + 1).argmax() - 1 if len(nb) else -1
                changed = True
        if not changed:
            break
    panel_of_face = np.full(len(tm.faces), -1)
    panels = []
    for li, name in enumerate(all_names):
        if name == "neck":
            continue  # the neck hole
        fs = np.flatnonzero(face_label == li)
        if len(fs) == 0:
            continue
        uvv, inv = np.unique(tm.faces_uv[fs], return_inverse=True)
        panel_of_face[fs] = len(panels)
        panels.append(Panel(name=name, faces=fs, uvv=uvv, local_faces=inv.reshape(-1, 3)))
    return panels, panel_of_face


def _neighbour_labels(tm, fs, face_label):
    """Labels of faces sharing a mesh vertex with faces ``fs``."""
    vs = np.unique(tm.faces[fs])
    touch = np.isin(tm.faces, vs).any(1)
    touch[fs] = False
    return face_label[touch]


# --------------------------------------------------------------------------
# flattening
# --------------------------------------------------------------------------
def flatten_panel(panel: Panel, verts_mm: np.ndarray, tm: bodymod.Template, arap_iters: int = 30) -> None:
    """True-scale 2D pattern of a panel (libigl LSCM, then ARAP), oriented with the body's up = +y."""
    import igl

    V = np.ascontiguousarray(verts_mm[tm.uv_to_vertex[panel.uvv]], dtype=np.float64)
    F = np.ascontiguousarray(panel.local_faces, dtype=np.int64)
    loops = igl.boundary_loop_all(F)
    if not loops:
        raise RuntimeError(f"panel {panel.name}: no boundary (closed surface), cannot flatten")
    loop = max(loops, key=len)
    # LSCM with two far-apart boundary points pinned
    bp = V[loop]
    i0 = 0
    i1 = int(np.argmax(np.linalg.norm(bp - bp[i0], axis=1)))
    b = np.array([loop[i0], loop[i1]], dtype=np.int64)
    d = np.linalg.norm(V[b[1]] - V[b[0]])
    bc = np.array([[0.0, 0.0], [d, 0.0]])
    uv0, _ = igl.lscm(V, F, b, bc)
    data = igl.ARAPData()
    data.max_iter = arap_iters
    pin = b[:1].astype(np.int32)
    igl.arap_precomputation(V, F, 2, pin, data)
    uv = igl.arap_solve(uv0[pin], data, uv0)
    # orientation: counter-clockwise from outside (same as the 3D triangles)
    p = uv[F]
    signed = _cross2(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    if np.sum(signed) < 0:
        uv[:, 0] = -uv[:, 0]
    # turn so that the body's up (+Z) maps to +y: least-squares linear map flat -> 3D
    c2, c3 = uv - uv.mean(0), V - V.mean(0)
    M, *_ = np.linalg.lstsq(c2, c3, rcond=None)  # (2, 3): 3D ~ flat @ M
    up = M[:, 2]  # dz per unit flat x / y
    ang = math.atan2(up[0], up[1])  # rotate so 'up' aligns with +y
    R = np.array([[math.cos(ang), -math.sin(ang)], [math.sin(ang), math.cos(ang)]])
    uv = c2 @ R.T
    panel.flat = uv
    # distortion statistics (singular values of the 3D->flat map per face)
    p = uv[F]
    e2 = np.stack([p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]], 2)
    e3 = np.stack([V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]], 2)
    ok = np.abs(np.linalg.det(e2)) > 1e-9
    J = e3[ok] @ np.linalg.inv(e2[ok])
    s = np.linalg.svd(J, compute_uv=False)
    panel.stretch = {
        "sv_p5": float(np.percentile(s[:, 1], 5)),
        "sv_p95": float(np.percentile(s[:, 0], 95)),
        "area_ratio_median": float(np.median(s[:, 0] * s[:, 1])),
        "flipped_faces": int((_cross2(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]) <= 0).sum()),
    }


# --------------------------------------------------------------------------
# point location in a flattened panel
# --------------------------------------------------------------------------
class PanelLocator:
    """Rasterised face-id image of a flattened panel for fast point -> (face, barycentric) queries."""

    def __init__(self, panel: Panel, px_per_mm: float = RASTER_PX_PER_MM, pad_mm: float = 4.0):
        self.panel = panel
        self.s = px_per_mm
        lo = panel.flat.min(0) - pad_mm
        hi = panel.flat.max(0) + pad_mm
        self.lo = lo
        w, h = (np.ceil((hi - lo) * px_per_mm).astype(int) + 1).tolist()
        self.ids = np.full((h, w), -1, np.int32)
        pts = self._to_px(panel.flat)
        # fill each face with its id; 16x sub-pixel precision
        for k, tri in enumerate(panel.local_faces):
            q = np.round(pts[tri] * 16).astype(np.int32)
            cv2.fillConvexPoly(self.ids, q, int(k), lineType=cv2.LINE_8, shift=4)
        self.inside = self.ids >= 0
        # faces sharing a vertex (thin faces may own no raster pixel)
        nv = len(panel.flat)
        fv = sp.coo_matrix(
            (
                np.ones(panel.local_faces.size),
                (np.repeat(np.arange(len(panel.local_faces)), 3), panel.local_faces.ravel()),
            ),
            shape=(len(panel.local_faces), nv),
        ).tocsr()
        self.face_adj = (fv @ fv.T).tocsr()

    def _to_px(self, xy):
        return (np.asarray(xy) - self.lo) * self.s

    def mask_eroded(self, margin_mm: float) -> np.ndarray:
        """The panel mask shrunk by margin_mm (at least one raster pixel); margin_mm <= 0: the mask itself."""
        if margin_mm <= 0:
            return self.inside
        r = max(1, int(round(margin_mm * self.s)))
        k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
        return cv2.erode(self.inside.astype(np.uint8), k).astype(bool)

    def sample(self, mask: np.ndarray, xy: np.ndarray) -> np.ndarray:
        p = np.round(self._to_px(xy)).astype(int)
        h, w = mask.shape
        ok = (p[..., 0] >= 0) & (p[..., 0] < w) & (p[..., 1] >= 0) & (p[..., 1] < h)
        out = np.zeros(p.shape[:-1], bool)
        out[ok] = mask[p[ok][:, 1], p[ok][:, 0]]
        return out

    def locate(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(local face index, barycentric (3,)) for each point; face -1 if outside."""
        xy = np.atleast_2d(xy)
        P = self._to_px(xy)
        faces = np.full(len(xy), -1)
        bary = np.zeros((len(xy), 3))
        h, w = self.ids.shape
        for n, (x, y) in enumerate(P):
            ix, iy = int(round(x)), int(round(y))
            cand = self.ids[max(iy - 2, 0) : min(iy + 3, h), max(ix - 2, 0) : min(ix + 3, w)].ravel()
            best, bb = -1, None
            cand = np.unique(cand[cand >= 0])
            if len(cand):
                cand = np.unique(self.face_adj[cand].indices)
            for fk in cand:
                b = _bary(self.panel.flat[self.panel.local_faces[fk]], xy[n])
                if best < 0 or b.min() > bb.min():
                    best, bb = fk, b
                if b.min() >= -1e-9:
                    break
            if best >= 0 and bb.min() >= -1e-6:
                faces[n], bary[n] = best, np.clip(bb, 0, None) / np.clip(bb, 0, None).sum()
        return faces, bary


def _bary(tri: np.ndarray, p: np.ndarray) -> np.ndarray:
    a, b, c = tri
    v0, v1, v2 = b - a, c - a, p - a
    den = v0[0] * v1[1] - v1[0] * v0[1]
    l1 = (v2[0] * v1[1] - v1[0] * v2[1]) / den
    l2 = (v0[0] * v2[1] - v2[0] * v0[1]) / den
    return np.array([1.0 - l1 - l2, l1, l2])


# --------------------------------------------------------------------------
# the suit
# --------------------------------------------------------------------------
def design_suit(
    size: str = "medium",
    seed: int = 0,
    square_mm: float | None = None,
    max_codes: int = len(ALPHABET) ** 2,
    styles: list | None = None,
    name: str | None = None,
) -> SuitDesign:
    """Lay out a suit (no texture yet): panels, grid, corners, codes."""
    if size not in SUIT_PRESETS:
        raise ValueError(f"suit size {size!r}: unknown (known: {', '.join(SUIT_PRESETS)})")
    preset = SUIT_PRESETS[size]
    s = float(square_mm if square_mm is not None else preset["square_mm"])
    if not np.isfinite(s) or s < 10.0 or s > 100.0:
        raise ValueError(f"square_mm: must be in [10, 100] mm, got {square_mm!r}")
    rng = np.random.default_rng(seed)
    tm = bodymod.template()
    ref_v, _ = bodymod.rest_mesh(preset["reference"])
    panels, panel_of_face = make_panels(tm)
    corners, codes, squares, ignore = [], [], [], []
    codable_all = []  # (panel index, i, j)
    per_panel = []
    for pi, panel in enumerate(panels):
        flatten_panel(panel, ref_v, tm)
        panel.origin = rng.uniform(0, s, size=2) + panel.flat.min(0)
        loc = PanelLocator(panel)
        full_mask = loc.mask_eroded(SEAM_ALLOWANCE_MM)
        lo = panel.flat.min(0)
        hi = panel.flat.max(0)
        i0, j0 = np.floor((lo - panel.origin) / s).astype(int) - 1
        i1, j1 = np.ceil((hi - panel.origin) / s).astype(int) + 1
        ii, jj = np.meshgrid(np.arange(i0, i1), np.arange(j0, j1), indexing="ij")
        # sample each cell at a 5x5 lattice including its edges
        t = np.linspace(0, 1, 5)
        tx, ty = np.meshgrid(t, t, indexing="ij")
        pts = panel.origin + s * np.stack(
            [ii[..., None, None] + tx[None, None], jj[..., None, None] + ty[None, None]], -1
        )  # (ni, nj, 5, 5, 2)
        full = loc.sample(full_mask, pts.reshape(-1, 2)).reshape(pts.shape[:-1]).all(axis=(2, 3))
        cells_full = {(int(a), int(b)) for a, b in zip(ii[full], jj[full], strict=True)}
        xj = set()
        for i, j in cells_full:
            for gx, gy in ((i, j), (i + 1, j), (i, j + 1), (i + 1, j + 1)):
                if all(c in cells_full for c in ((gx - 1, gy - 1), (gx, gy - 1), (gx - 1, gy), (gx, gy))):
                    xj.add((gx, gy))
        codable = [
            (i, j)
            for (i, j) in sorted(cells_full)
            if (i + j) % 2 == 0 and all(p in xj for p in ((i, j), (i + 1, j), (i + 1, j + 1), (i, j + 1)))
        ]
        codable_all += [(pi, i, j) for i, j in codable]
        # every printed four-square junction at least PRINTED_XJ_MARGIN_MM inside the outline (near a seam
        # the cut pattern still forms X-junctions that are not suit corners; the truth lists them as ignore)
        gxs, gys = np.meshgrid(np.arange(i0, i1 + 1), np.arange(j0, j1 + 1), indexing="ij")
        gpts = panel.origin + s * np.stack([gxs.ravel(), gys.ravel()], 1)
        inner = loc.sample(loc.mask_eroded(PRINTED_XJ_MARGIN_MM), gpts)
        printed = {(int(a), int(b)) for a, b in zip(gxs.ravel()[inner], gys.ravel()[inner], strict=True)}
        per_panel.append(dict(loc=loc, cells_full=cells_full, xj=xj, printed=printed | xj))
    num_codable = len(codable_all)
    if len(codable_all) > max_codes:
        # keep max_codes codable squares: drop random ones, but only where a neighbour code keeps the corners
        order = rng.permutation(len(codable_all))
        codable_all = [codable_all[k] for k in sorted(order[:max_codes])]
    code_ids = rng.choice(len(ALPHABET) ** 2, size=len(codable_all), replace=False)
    orient = rng.integers(0, 4, size=len(codable_all))
    corner_key = {}  # (panel, gx, gy) -> corner id

    def corner_id(pi, gx, gy):
        k = (pi, gx, gy)
        if k not in corner_key:
            corner_key[k] = len(corner_key)
        return corner_key[k]

    for n, (pi, i, j) in enumerate(codable_all):
        # grid order counter-clockwise from outside in flat (x right, y up): the clockwise ring seen from
        # outside, starting top-left, is (i, j+1) -> (i+1, j+1) -> (i+1, j) -> (i, j)
        ring = [corner_id(pi, i, j + 1), corner_id(pi, i + 1, j + 1), corner_id(pi, i + 1, j), corner_id(pi, i, j)]
        r = int(orient[n])  # glyphs turned r * 90 degrees clockwise (seen from outside)
        k = int(code_ids[n])
        codes.append(
            {
                "code": ALPHABET[k // len(ALPHABET)] + ALPHABET[k % len(ALPHABET)],
                "corners": ring[r:] + ring[:r],
                "panel": panels[pi].name,
                "cell": [i, j],
                "orientation": r,
            }
        )
    # corner ids: renumber by (panel, row from the top, column) for readable ids
    keys = sorted(corner_key, key=lambda k: (k[0], -k[2], k[1]))
    renum = {corner_key[k]: n for n, k in enumerate(keys)}
    for c in codes:
        c["corners"] = [renum[x] for x in c["corners"]]
    id_of = {k: renum[corner_key[k]] for k in keys}
    flat_xy = np.array([panels[k[0]].origin + s * np.array(k[1:]) for k in keys])
    for n, k in enumerate(keys):
        pi = k[0]
        fk, b = per_panel[pi]["loc"].locate(flat_xy[n])
        if fk[0] < 0:
            raise RuntimeError(f"corner {n} (panel {panels[pi].name}) could not be located on the mesh")
        corners.append(
            {
                "id": n,
                "panel": panels[pi].name,
                "grid": [int(k[1]), int(k[2])],
                "face": int(panels[pi].faces[fk[0]]),
                "bary": b[0].tolist(),
                "flat": flat_xy[n].tolist(),
            }
        )
    # quads for meshing: every full cell whose 4 grid points are suit corners
    code_of_cell = {(panels.index(next(p for p in panels if p.name == c["panel"])), *c["cell"]): c for c in codes}
    for pi, pp in enumerate(per_panel):
        for i, j in sorted(pp["cells_full"]):
            ring_k = [(pi, i, j + 1), (pi, i + 1, j + 1), (pi, i + 1, j), (pi, i, j)]
            if all(k in id_of for k in ring_k):
                c = code_of_cell.get((pi, i, j))
                squares.append(
                    {
                        "corners": c["corners"] if c else [id_of[k] for k in ring_k],
                        "white": (i + j) % 2 == 0,
                        "code": c["code"] if c else None,
                    }
                )
        for gx, gy in sorted(pp["printed"]):
            if (pi, gx, gy) not in id_of:
                fk, b = pp["loc"].locate(panels[pi].origin + s * np.array([gx, gy]))
                if fk[0] >= 0:
                    ignore.append(
                        {"panel": panels[pi].name, "face": int(panels[pi].faces[fk[0]]), "bary": b[0].tolist()}
                    )
    return SuitDesign(
        name=name or f"anny-{size}-s{seed}",
        square_mm=s,
        reference=dict(preset["reference"]),
        panels=panels,
        corners=corners,
        codes=codes,
        squares=squares,
        ignore=ignore,
        seed=seed,
        codable_count=num_codable,
        panel_of_face=panel_of_face,
    )


# --------------------------------------------------------------------------
# texture atlas, render mesh, printable panels
# --------------------------------------------------------------------------
REFL_BLACK = 0.05  # fabric reflectances (0..1)
REFL_WHITE = 0.85
REFL_INK = 0.07
REFL_SKIN = 0.45
ATLAS_MARGIN_MM = 6.0  # pattern printed beyond each panel's outline (hidden; keeps mipmaps clean)
ATLAS_GAP_PX = 16
SKIN_BLOCK_PX = 64


def layout_atlas(design: SuitDesign, max_width: int = 8192) -> None:
    """Place each panel's pattern rectangle in the texture atlas (shelf packing).

    A panel's rectangle starts and ends on grid lines, so texel edges coincide
    with square edges (``square_mm * tex_per_mm`` must be an integer).
    """
    s, tpm = design.square_mm, design.tex_per_mm
    cell_px = s * tpm
    if abs(cell_px - round(cell_px)) > 1e-9:
        raise ValueError(f"square_mm * tex_per_mm must be an integer number of texels, got {cell_px}")
    rects = []
    for p in design.panels:
        lo = p.flat.min(0) - ATLAS_MARGIN_MM
        hi = p.flat.max(0) + ATLAS_MARGIN_MM
        i0 = int(math.floor((lo[0] - p.origin[0]) / s))
        j0 = int(math.floor((lo[1] - p.origin[1]) / s))
        i1 = int(math.ceil((hi[0] - p.origin[0]) / s))
        j1 = int(math.ceil((hi[1] - p.origin[1]) / s))
        p.bbox = np.array([p.origin[0] + i0 * s, p.origin[1] + j0 * s, p.origin[0] + i1 * s, p.origin[1] + j1 * s])
        p.cells = (i0, j0, i1, j1)
        rects.append((int(round((i1 - i0) * cell_px)), int(round((j1 - j0) * cell_px))))
    order = sorted(range(len(rects)), key=lambda k: -rects[k][1])
    x = y = shelf_h = 0
    width = 0
    for k in order:
        w, h = rects[k]
        if x + w > max_width:
            x, y, shelf_h = 0, y + shelf_h + ATLAS_GAP_PX, 0
        design.panels[k].atlas_px = (x, y)
        x += w + ATLAS_GAP_PX
        shelf_h = max(shelf_h, h)
        width = max(width, x)
    skin_y = y + shelf_h + ATLAS_GAP_PX
    design.skin_px = (0, skin_y)
    H = skin_y + SKIN_BLOCK_PX
    W = max(width, SKIN_BLOCK_PX)
    W, H = int(math.ceil(W / 64) * 64), int(math.ceil(H / 64) * 64)
    if W > 16384 or H > 16384:
        raise ValueError(f"texture atlas {W}x{H} exceeds 16384 texels; lower tex_per_mm ({tpm})")
    design.atlas_size = (W, H)


def flat_to_atlas(design: SuitDesign, panel: Panel, xy: np.ndarray) -> np.ndarray:
    """Atlas texel coordinates (col, row; continuous, texel (0, 0) covers [0, 1) x [0, 1), rows downward)."""
    tpm = design.tex_per_mm
    c0, r0 = panel.atlas_px
    xy = np.asarray(xy, dtype=np.float64)
    return np.stack([c0 + (xy[..., 0] - panel.bbox[0]) * tpm, r0 + (panel.bbox[3] - xy[..., 1]) * tpm], -1)


def draw_texture(design: SuitDesign, styles: list[str], seed: int = 0, progress=None) -> np.ndarray:
    """The suit's texture atlas: uint8 reflectance x 255, rows downward.  Assigns a style to every code."""
    from . import glyphs

    if design.atlas_size is None:
        layout_atlas(design)
    W, H = design.atlas_size
    tex = np.zeros((H, W), np.uint8)
    cell = int(round(design.square_mm * design.tex_per_mm))
    white, black = int(round(REFL_WHITE * 255)), int(round(REFL_BLACK * 255))
    rng = np.random.default_rng(seed)
    for p in design.panels:
        i0, j0, i1, j1 = p.cells
        ci = np.repeat(np.arange(i0, i1), cell)
        cj = np.repeat(np.arange(j1 - 1, j0 - 1, -1), cell)  # rows go down = flat y decreasing
        pat = np.where((ci[None, :] + cj[:, None]) % 2 == 0, white, black).astype(np.uint8)
        c0, r0 = p.atlas_px
        tex[r0 : r0 + pat.shape[0], c0 : c0 + pat.shape[1]] = pat
    sx, sy = design.skin_px
    tex[sy : sy + SKIN_BLOCK_PX, sx : sx + SKIN_BLOCK_PX] = int(round(REFL_SKIN * 255))
    by_name = {p.name: p for p in design.panels}
    if not styles:
        raise ValueError("no glyph styles given")
    for n, c in enumerate(design.codes):
        style = styles[int(rng.integers(len(styles)))]
        c["style"] = style
        ink = glyphs.render_code(c["code"], style, cell, rng)
        ink = np.rot90(ink, k=-int(c["orientation"]))  # turned clockwise, seen from outside
        p = by_name[c["panel"]]
        i, j = c["cell"]
        col = p.atlas_px[0] + (i - p.cells[0]) * cell
        row = p.atlas_px[1] + (p.cells[3] - 1 - j) * cell
        blk = tex[row : row + cell, col : col + cell].astype(np.float32) / 255.0
        blk = blk * (1.0 - ink) + REFL_INK * ink
        tex[row : row + cell, col : col + cell] = np.clip(np.round(blk * 255.0), 0, 255).astype(np.uint8)
        if progress is not None:
            progress(n + 1, len(design.codes))
    return tex


@dataclass
class RenderMesh:
    """The suit-wearing body as rendered: vertices split along panel and UV seams."""

    vertex: np.ndarray  # (R,) template mesh vertex of each render vertex
    uv: np.ndarray  # (R, 2) atlas coordinates in [0, 1], u right, v DOWN (row / H)
    faces: np.ndarray  # (M, 3) render-vertex indices (same order as the template faces)


def render_mesh(design: SuitDesign) -> RenderMesh:
    tm = bodymod.template()
    if design.atlas_size is None:
        layout_atlas(design)
    W, H = design.atlas_size
    panel_of_face = design.panel_of_face
    keys = np.stack([tm.faces_uv.ravel(), np.repeat(panel_of_face, 3)], 1)
    uniq, inv = np.unique(keys, axis=0, return_inverse=True)
    inv = inv.ravel()
    uv = np.zeros((len(uniq), 2))
    sx, sy = design.skin_px
    uv[:] = [(sx + SKIN_BLOCK_PX / 2) / W, (sy + SKIN_BLOCK_PX / 2) / H]
    for pi, p in enumerate(design.panels):
        sel = np.flatnonzero(uniq[:, 1] == pi)
        # the UV vertex's local index in the panel
        loc = np.searchsorted(p.uvv, uniq[sel, 0])
        colrow = flat_to_atlas(design, p, p.flat[loc])
        uv[sel, 0] = colrow[:, 0] / W
        uv[sel, 1] = colrow[:, 1] / H
    return RenderMesh(vertex=tm.uv_to_vertex[uniq[:, 0]], uv=uv, faces=inv.reshape(-1, 3))


def panel_svg(design: SuitDesign, panel: Panel, texture: np.ndarray) -> str:
    """A true-scale printable pattern of one panel: the printed pattern clipped to the panel, cut line, label."""
    import base64

    import igl

    loops = igl.boundary_loop_all(panel.local_faces)
    x0, y0, x1, y1 = panel.bbox
    w, h = x1 - x0, y1 - y0
    m = 15.0  # page margin (mm)
    c0, r0 = panel.atlas_px
    tpm = design.tex_per_mm
    crop = texture[r0 : r0 + int(round(h * tpm)), c0 : c0 + int(round(w * tpm))]
    ok, png = cv2.imencode(".png", crop)
    if not ok:
        raise RuntimeError("PNG encoding failed")
    b64 = base64.b64encode(png.tobytes()).decode("ascii")

    def pts(loop):
        q = panel.flat[loop]
        return " ".join(f"{x - x0 + m:.2f},{y1 - y + m:.2f}" for x, y in q)

    paths = "\n".join(f'    <polygon points="{pts(lp)}"/>' for lp in loops)
    outline = max(loops, key=len)
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<svg xmlns="http://www.w3.org/2000/svg" xmlns:xlink="http://www.w3.org/1999/xlink"
     width="{w + 2 * m:.2f}mm" height="{h + 2 * m:.2f}mm" viewBox="0 0 {w + 2 * m:.2f} {h + 2 * m:.2f}">
  <title>suitcap panel {panel.name} of suit {design.name}: print at 100% (units are millimetres)</title>
  <defs><clipPath id="panel" clip-rule="evenodd">
{paths}
  </clipPath></defs>
  <image x="{m:.2f}" y="{m:.2f}" width="{w:.2f}" height="{h:.2f}" preserveAspectRatio="none"
         image-rendering="pixelated" clip-path="url(#panel)" xlink:href="data:image/png;base64,{b64}"/>
  <polygon points="{pts(outline)}" fill="none" stroke="#d00" stroke-width="0.3" stroke-dasharray="3 2"/>
  <text x="{m:.2f}" y="{m * 0.6:.2f}" font-family="sans-serif" font-size="6">{panel.name} - {design.name} -
    squares {design.square_mm:g} mm - red dashes: sewing line (add seam allowance)</text>
</svg>
"""


def suit_json(design: SuitDesign, rest_mm: np.ndarray) -> dict:
    """The pipeline's suit definition (format suitcap.suit v1; docs/capture-format.md), with studio extras."""
    corner_codes: dict[int, list[int]] = {}
    for n, c in enumerate(design.codes):
        for cid in c["corners"]:
            corner_codes.setdefault(cid, []).append(n)
    adjacent = sorted({(a, b) for lst in corner_codes.values() for a in lst for b in lst if a < b})
    return {
        "format": "suitcap.suit",
        "version": 1,
        "name": design.name,
        "alphabet": ALPHABET,
        "square_size_mm": design.square_mm,
        "num_corners": design.num_corners,
        "corners": [
            {
                "id": c["id"],
                "rest_mm": [round(float(x), 4) for x in rest_mm[c["id"]]],
                "panel": c["panel"],
                "face": c["face"],
                "bary": [round(float(x), 9) for x in c["bary"]],
            }
            for c in design.corners
        ],
        "codes": [
            {"code": c["code"], "corners": c["corners"], "panel": c["panel"], "style": c.get("style")}
            for c in design.codes
        ],
        "adjacent": [list(p) for p in adjacent],
        "generator": "suitcap.studio",
        "reference_phenotype": design.reference,
        "panels": [p.name for p in design.panels],
    }


def topology_json(design: SuitDesign) -> dict:
    """Quad topology for meshing: every full square bounded by four suit corners."""
    return {
        "format": "suitcap.suit-topology",
        "version": 1,
        "suit": design.name,
        "num_corners": design.num_corners,
        "quads": [
            {"corners": q["corners"], "white": q["white"], **({"code": q["code"]} if q["code"] else {})}
            for q in design.squares
        ],
        "corner_panel": [c["panel"] for c in design.corners],
        "corner_grid": [c["grid"] for c in design.corners],
    }


def corner_points(design_or_list, verts: np.ndarray, tm=None) -> np.ndarray:
    """3D positions of fabric points (dicts with face, bary) on a mesh ``verts`` (N, 3) or (B, N, 3)."""
    tm = tm or bodymod.template()
    items = design_or_list.corners if isinstance(design_or_list, SuitDesign) else design_or_list
    if len(items) == 0:
        return np.zeros((*verts.shape[:-2], 0, 3))
    f = tm.faces[np.array([c["face"] for c in items])]
    b = np.array([c["bary"] for c in items])
    return np.einsum("...kcj,kc->...kj", verts[..., f, :], b)
