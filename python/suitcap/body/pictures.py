"""Pictures a user checks a capture with (paper Fig. 10 and 14, issue 6).

* :func:`draw_observed_mesh`: the raw reconstruction meshed with only its observed quads (every quad whose four
  corners were measured in that frame), next to the completed mesh with the filled faces in another colour, from
  the front and the back;
* :func:`draw_over_images`: the final mesh as a wireframe over the input images of chosen cameras (observed
  corners green, filled ones orange).
"""

from __future__ import annotations

import os

import numpy as np

__all__ = ["draw_observed_mesh", "draw_over_images"]


def _save_png(path: str, img_bgr: np.ndarray) -> None:
    import cv2

    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    ok, buf = cv2.imencode(".png", img_bgr)
    if not ok:
        raise OSError(f"{path}: PNG encoding failed")
    tmp = f"{path}.tmp{os.getpid()}"
    with open(tmp, "wb") as f:
        f.write(buf.tobytes())
    os.replace(tmp, path)


def draw_observed_mesh(model, ids, xyz_observed, xyz_complete, path: str) -> str:
    """Fig. 10 style: observed quads only | completed mesh (filled faces orange); front and back views."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    n = model.num_vertices
    seen = np.zeros(n, dtype=bool)
    seen[np.asarray(ids, dtype=np.int64)] = True
    raw = np.full((n, 3), np.nan)
    raw[np.asarray(ids, dtype=np.int64)] = xyz_observed
    faces = [list(q) for q in model.quads] + [list(t) for t in model.triangles]
    obs_faces = [f for f in model.quads if seen[list(f)].all()]
    fig = plt.figure(figsize=(12, 8), dpi=100)
    light = np.array([0.3, -1.0, 0.6])
    light /= np.linalg.norm(light)

    def shade(polys, base):
        out = []
        for p in polys:
            nrm = np.cross(p[1] - p[0], p[2] - p[0])
            nl = np.linalg.norm(nrm)
            s = 0.35 + 0.65 * abs(float(nrm @ light) / nl) if nl > 0 else 0.5
            out.append(np.clip(np.array(base) * s, 0, 1))
        return out

    xyz = np.asarray(xyz_complete)
    lo, hi = np.nanmin(xyz, 0), np.nanmax(xyz, 0)
    mid, r = (lo + hi) / 2, (hi - lo).max() / 2
    for col, (title, polys, colours) in enumerate(
        [
            ("observed quads", [raw[list(f)] for f in obs_faces], None),
            (
                "completed (filled faces orange)",
                [xyz[f] for f in faces],
                [(0.95, 0.55, 0.15) if not seen[f].all() else (0.6, 0.75, 0.95) for f in faces],
            ),
        ]
    ):
        for row, azim in enumerate((-90, 90)):
            ax = fig.add_subplot(2, 2, 1 + col + 2 * row, projection="3d")
            base = [(0.6, 0.75, 0.95)] * len(polys) if colours is None else colours
            fc = [shade([p], b)[0] for p, b in zip(polys, base, strict=False)]
            ax.add_collection3d(Poly3DCollection(polys, facecolors=fc, edgecolors=(0.1, 0.1, 0.1, 0.3), linewidths=0.2))
            ax.set_xlim(mid[0] - r, mid[0] + r)
            ax.set_ylim(mid[1] - r, mid[1] + r)
            ax.set_zlim(mid[2] - r, mid[2] + r)
            ax.view_init(elev=5, azim=azim)
            ax.set_axis_off()
            ax.set_title(f"{title}, {'front' if row == 0 else 'back'}", fontsize=9)
    fig.tight_layout()
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    tmp = f"{path}.tmp{os.getpid()}.png"
    fig.savefig(tmp)
    plt.close(fig)
    os.replace(tmp, path)
    return path


def draw_over_images(model, xyz, capture: str, frame: int, cameras, out_dir: str) -> list[str]:
    """Fig. 14 style: the mesh's edges projected into the images of ``cameras`` (default: two opposite ones)."""
    import cv2

    from suitcap.synth.cameramodel import read_rig

    rig = read_rig(os.path.join(capture, "rig"))
    names = sorted(rig)
    if not cameras:
        cameras = [names[0], names[len(names) // 2]] if len(names) > 1 else names
    for c in cameras:
        if c not in rig:
            raise ValueError(f"{capture}/rig: camera {c!r} not in the rig ({', '.join(names)})")
    edges = set()
    for f in list(model.quads) + list(model.triangles):
        f = [int(x) for x in f]
        for a, b in zip(f, f[1:] + f[:1], strict=False):
            edges.add((min(a, b), max(a, b)))
    edges = np.array(sorted(edges))
    paths = []
    for c in cameras:
        img_path = os.path.join(capture, "images", c, f"{frame:06d}.png")
        img = cv2.imread(img_path, cv2.IMREAD_GRAYSCALE)
        if img is None:
            raise OSError(f"{img_path}: missing or not an image")
        cam = rig[c]
        uv = cam.project(np.asarray(xyz, dtype=np.float64))
        # hide edges facing away: the camera-side test on the edge midpoint's mesh normal is not available for
        # lines, so every edge is drawn (a wireframe), thin, as in the paper's Fig. 14
        bgr = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
        scale = 4 if max(img.shape) < 1500 else 1
        if scale > 1:
            bgr = cv2.resize(bgr, None, fx=scale, fy=scale, interpolation=cv2.INTER_CUBIC)
        p = np.round((uv + 0.5) * scale - 0.5).astype(np.int64)
        ok = np.isfinite(uv).all(1)
        for a, b in edges:
            if ok[a] and ok[b]:
                cv2.line(bgr, tuple(map(int, p[a])), tuple(map(int, p[b])), (0, 200, 255), 1, cv2.LINE_AA)
        out = os.path.join(out_dir, f"wireframe_{c}_{frame:06d}.png")
        _save_png(out, bgr)
        paths.append(out)
    return paths
