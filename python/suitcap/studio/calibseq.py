"""Calibration sequences: a rigid chessboard waved through the studio volume, seen by a rig of cameras,
with the board poses as truth.

Public API: :func:`render_calibration`, :func:`board_geometry`, :func:`board_path`.

Output folder (all files written atomically; ``calibration.json`` last, so its presence means complete)::

    board.json                               the board: inner corners, square size, corner coordinates
    images/<cam>/<frame:06d>.png             8-bit grey images
    truth/rig/<cam>.cameramodel              the cameras that made the images
    truth/poses.json                         per frame rt_ref_board: p_ref = R(r) p_board + t (mm)
    truth/images/<cam>/<frame:06d>.json      per image: every corner's projection xy and visibility
    calibration.json                         generator, seed, parameters, cameras, frames

Board frame: x along the rows of corners (columns increase), y down the columns, z into the board; the
printed face is the z = 0 plane and faces -z (a camera looking along +z sees x right, y down). Corner
(i, j) (column i, row j) is at (i square, j square, 0); ``corners_board_mm`` lists them row-major
(index j * inner_cols + i). A white border of ``border_squares`` (>= 1) squares surrounds the chessboard;
the back and the edges of the board are plain grey.

Visibility of a corner (as in docs/capture-format.md): in front of the camera, the printed face facing the
camera, and the projection inside the image with a 3 px margin.
"""

from __future__ import annotations

import json
import math
import os
import time

import cv2
import numpy as np

from ..outdir import prepare_out_dir
from ..synth.cameramodel import CameraModel, atomic_write_bytes, matrix_to_rodrigues, rodrigues_to_matrix
from .render import LightRig, Renderer, finish, make_background

__all__ = ["DEFAULT_BOARD", "board_geometry", "board_path", "render_calibration"]

DEFAULT_BOARD = dict(inner_cols=10, inner_rows=10, square_mm=80.0)
VISIBLE_MARGIN_PX = 3.0
BOARD_THICKNESS_MM = 8.0
BACK_LEVEL = 140  # grey of the back and edges (uint8 texture)
_OWNED = ("board.json", "calibration.json", "images", "truth")


def _write_json(path, obj) -> None:
    atomic_write_bytes(path, (json.dumps(obj, indent=1) + "\n").encode("utf-8"))


def board_geometry(inner_cols: int, inner_rows: int, square_mm: float, border_squares: float = 1.0, texels: int = 128):
    """Mesh and texture of the board.

    Returns a dict with ``corners`` (inner_cols * inner_rows, 3) board mm (row-major), ``verts`` (N, 3),
    ``faces``, ``uv`` (OpenGL convention, v up) and ``texture`` (uint8, ``texels`` per square, exact texel
    boundaries at the square edges), and the paper outline ``extent_mm`` (x0, y0, x1, y1).
    """
    ic, ir, sq = int(inner_cols), int(inner_rows), float(square_mm)
    if ic < 2 or ir < 2:
        raise ValueError(f"board: inner_cols and inner_rows must be >= 2, got {ic} x {ir}")
    if not (np.isfinite(sq) and sq > 0):
        raise ValueError(f"board: square_mm must be > 0, got {square_mm}")
    if not border_squares >= 1.0:
        raise ValueError("board: border_squares must be >= 1 (detectors need a white quiet zone)")
    T = int(texels)
    bpx = int(round(border_squares * T))
    ncol, nrow = ic + 1, ir + 1  # chessboard squares
    wb, hb = ncol * T + 2 * bpx, nrow * T + 2 * bpx
    grey_w = 2 * T
    tex = np.full((hb, wb + grey_w), 255, np.uint8)
    tex[:, wb:] = BACK_LEVEL
    for j in range(nrow):
        for i in range(ncol):
            if (i + j) % 2 == 0:  # the top-left square is black
                tex[bpx + j * T : bpx + (j + 1) * T, bpx + i * T : bpx + (i + 1) * T] = 20
    Wt, Ht = tex.shape[1], tex.shape[0]
    # paper outline in board mm: chessboard squares span [-sq, ic * sq] in x
    b_mm = bpx / T * sq
    x0, y0 = -sq - b_mm, -sq - b_mm
    x1, y1 = ic * sq + b_mm, ir * sq + b_mm

    def uv_of(x, y):  # board mm on the printed face -> texture uv (v up)
        X = (x - x0) / sq * T  # texel column boundary
        Y = (y - y0) / sq * T
        return [X / Wt, 1.0 - Y / Ht]

    g = [(wb + grey_w / 2) / Wt, 0.5]  # middle of the grey strip
    th = BOARD_THICKNESS_MM
    c = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
    verts, uvs, faces = [], [], []

    def quad(pts, uvq):
        k = len(verts)
        verts.extend(pts)
        uvs.extend(uvq)
        faces.extend([[k, k + 1, k + 2], [k, k + 2, k + 3]])

    quad([[x, y, 0.0] for x, y in c], [uv_of(x, y) for x, y in c])  # printed face
    quad([[x, y, th] for x, y in c[::-1]], [g] * 4)  # back
    for a in range(4):  # edges
        p, q = c[a], c[(a + 1) % 4]
        quad([[p[0], p[1], 0.0], [q[0], q[1], 0.0], [q[0], q[1], th], [p[0], p[1], th]], [g] * 4)
    jj, ii = np.meshgrid(np.arange(ir), np.arange(ic), indexing="ij")
    corners = np.stack([ii.ravel() * sq, jj.ravel() * sq, np.zeros(ii.size)], axis=-1)
    return dict(
        corners=corners,
        verts=np.array(verts, float),
        faces=np.array(faces, np.int32),
        uv=np.array(uvs, float),
        texture=tex,
        extent_mm=(x0, y0, x1, y1),
    )


def _rot(axis, ang):
    c, s = math.cos(ang), math.sin(ang)
    if axis == "x":
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]], float)
    if axis == "y":
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]], float)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]], float)


def board_path(
    frames: int, board_centre_mm, seed: int = 0, radius_mm: float = 450.0, heights_mm=(800.0, 1500.0), turns=1.5
):
    """Smooth board poses for ``frames`` frames: the board centre wanders within ``radius_mm`` of the Z axis
    and between ``heights_mm``; the board, held upright (its y axis down), turns ``turns`` times about Z so
    every camera of a ring sees its face, and tilts by up to +-40 degrees (and +-25 about its vertical).
    Returns a list of (R (3, 3), t (3,)) with p_ref = R p_board + t."""
    rng = np.random.default_rng([int(seed), 0xCA1])
    ph = rng.uniform(0, 2 * np.pi, size=8)
    psi0 = rng.uniform(0, 2 * np.pi)
    z_lo, z_hi = float(heights_mm[0]), float(heights_mm[1])
    out = []
    for k in range(frames):
        tau = k / max(1, frames)
        cxy = radius_mm * np.array(
            [
                0.7 * math.sin(2 * np.pi * 1.3 * tau + ph[0]) + 0.3 * math.sin(2 * np.pi * 3.1 * tau + ph[1]),
                0.7 * math.sin(2 * np.pi * 0.9 * tau + ph[2]) + 0.3 * math.sin(2 * np.pi * 2.7 * tau + ph[3]),
            ]
        )
        z = 0.5 * (z_lo + z_hi) + 0.5 * (z_hi - z_lo) * math.sin(2 * np.pi * 1.7 * tau + ph[4])
        psi = psi0 + 2 * np.pi * turns * tau
        # upright board facing direction f = (cos psi, sin psi, 0): z_b = -f, y_b = -Z, x_b = y_b x z_b
        R0 = np.array([[-math.sin(psi), 0.0, -math.cos(psi)], [math.cos(psi), 0.0, -math.sin(psi)], [0.0, -1.0, 0.0]])
        tilt = math.radians(40.0) * math.sin(2 * np.pi * 2.3 * tau + ph[5])
        swing = math.radians(25.0) * math.sin(2 * np.pi * 1.9 * tau + ph[6])
        roll = math.radians(15.0) * math.sin(2 * np.pi * 1.1 * tau + ph[7])
        R = R0 @ _rot("x", tilt) @ _rot("y", swing) @ _rot("z", roll)
        centre = np.array([cxy[0], cxy[1], z])
        t = centre - R @ np.asarray(board_centre_mm, float)
        out.append((R, t))
    return out


def _corner_visibility(cam: CameraModel, pts_w, normal_w, uv):
    pc = cam.world_to_cam(pts_w)
    facing = (cam.centre[None, :] - pts_w) @ normal_w > 0
    m = VISIBLE_MARGIN_PX
    W, H = cam.width, cam.height
    with np.errstate(invalid="ignore"):
        inside = (uv[:, 0] >= m) & (uv[:, 0] <= W - 1 - m) & (uv[:, 1] >= m) & (uv[:, 1] <= H - 1 - m)
    return (pc[:, 2] > 0) & facing & inside & np.all(np.isfinite(uv), axis=1)


def render_calibration(
    out_dir,
    rig: dict[str, CameraModel],
    frames: int = 60,
    board: dict | None = None,
    seed: int = 0,
    progress: bool = True,
    *,
    border_squares: float = 1.0,
    noise_sigma: float = 2.0,
    blur_sigma: float = 0.5,
    bayer: str | None = None,
    distractors: bool = True,
    msaa: int = 4,
    supersample: float = 1.0,
    force: bool = False,
    renderer: Renderer | None = None,
    lights: LightRig | None = None,
    path: dict | None = None,
) -> dict:
    """Render a calibration sequence into ``out_dir`` (layout in the module docstring).

    ``board``: ``inner_cols``, ``inner_rows``, ``square_mm`` (default 10 x 10 inner corners, 80 mm);
    ``path``: keyword arguments of :func:`board_path` (radius_mm, heights_mm, turns). Each camera gets a
    seeded clean plate (:func:`make_background`) and an exposure in [0.9, 1.1]; images go through
    :func:`finish` (blur, optional Bayer mosaic + demosaic, noise). Deterministic from ``seed``.
    Returns a summary dict (cameras, frames, images, per-frame count of cameras seeing every corner, seconds).
    """
    t_start = time.perf_counter()
    out_dir = os.fspath(out_dir)
    if not rig:
        raise ValueError("render_calibration: empty rig")
    frames = int(frames)
    if frames < 1:
        raise ValueError("render_calibration: frames must be >= 1")
    b = dict(DEFAULT_BOARD)
    b.update(board or {})
    unknown = set(b) - set(DEFAULT_BOARD)
    if unknown:
        raise ValueError(f"render_calibration: unknown board keys {sorted(unknown)}")
    ic, ir, sq = int(b["inner_cols"]), int(b["inner_rows"]), float(b["square_mm"])
    geo = board_geometry(ic, ir, sq, border_squares)
    names = sorted(rig)
    prepare_out_dir(out_dir, _OWNED, force, "use force=True")

    board_json = {
        "format": "suitcap.calibration-board",
        "version": 1,
        "inner_cols": ic,
        "inner_rows": ir,
        "square_mm": sq,
        "border_squares": float(border_squares),
        "thickness_mm": BOARD_THICKNESS_MM,
        "corners_board_mm": [[float(v) for v in p] for p in geo["corners"]],
    }
    _write_json(os.path.join(out_dir, "board.json"), board_json)
    os.makedirs(os.path.join(out_dir, "truth", "rig"), exist_ok=True)
    for n in names:
        rig[n].write(os.path.join(out_dir, "truth", "rig", f"{n}.cameramodel"))

    centre_b = geo["corners"].mean(axis=0)
    poses = board_path(frames, centre_b, seed=seed, **(path or {}))
    _write_json(
        os.path.join(out_dir, "truth", "poses.json"),
        {
            "format": "suitcap.calibration-poses",
            "version": 1,
            "convention": "rt_ref_board: Rodrigues r + translation t (mm), p_ref = R(r) p_board + t",
            "frames": [
                {"frame": k, "rt_ref_board": [float(v) for v in np.concatenate([matrix_to_rodrigues(R), t])]}
                for k, (R, t) in enumerate(poses)
            ],
        },
    )

    rend = renderer or Renderer(msaa=msaa)
    tex = rend.texture(geo["texture"])
    lights = lights or LightRig.studio(seed=seed)
    ss = np.random.SeedSequence([int(seed), 0xB0A4D])
    r_img = np.random.default_rng(ss)
    exposure = {n: float(r_img.uniform(0.9, 1.1)) for n in names}
    plates = {}
    for k, n in enumerate(names):
        plates[n] = make_background(
            rig[n], seed=int(seed) * 1000 + k, distractors=distractors, colour=bayer is not None
        )[0]
        os.makedirs(os.path.join(out_dir, "images", n), exist_ok=True)
        os.makedirs(os.path.join(out_dir, "truth", "images", n), exist_ok=True)

    from tqdm import tqdm  # noqa: PLC0415

    bar = tqdm(total=frames * len(names), desc="[calibseq]", unit="img", disable=not progress, mininterval=1.0)
    seen = []
    try:
        for f, (R, t) in enumerate(poses):
            # rotate the board and its normals in numpy; render in world coordinates
            verts_w = geo["verts"] @ R.T + t
            corners_w = geo["corners"] @ R.T + t
            normal_w = -R[:, 2]  # the printed face looks along -z_board
            nseen = 0
            for n in names:
                cam = rig[n]
                res = rend.render(cam, verts_w, geo["faces"], geo["uv"], tex, lights=lights, supersample=supersample)
                img = finish(
                    res.radiance,
                    res.alpha,
                    plates[n],
                    exposure=exposure[n],
                    blur_sigma=blur_sigma,
                    noise_sigma=noise_sigma,
                    bayer=bayer,
                    rng=r_img,
                )
                ok, buf = cv2.imencode(".png", img, [cv2.IMWRITE_PNG_COMPRESSION, 3])
                if not ok:
                    raise RuntimeError("could not encode PNG")
                atomic_write_bytes(os.path.join(out_dir, "images", n, f"{f:06d}.png"), buf.tobytes())
                uv = cam.project(corners_w)
                vis = _corner_visibility(cam, corners_w, normal_w, uv)
                nseen += bool(vis.all())
                _write_json(
                    os.path.join(out_dir, "truth", "images", n, f"{f:06d}.json"),
                    {
                        "camera": n,
                        "frame": f,
                        "width": cam.width,
                        "height": cam.height,
                        "board_fully_visible": bool(vis.all()),
                        "corners": [
                            {"id": i, "xy": [float(uv[i, 0]), float(uv[i, 1])], "visible": bool(vis[i])}
                            for i in range(len(uv))
                        ],
                    },
                )
                bar.update(1)
            seen.append(nseen)
            bar.set_postfix(frame=f, cams_seeing=nseen)
    finally:
        bar.close()

    elapsed = time.perf_counter() - t_start
    params = dict(
        frames=frames,
        board=dict(inner_cols=ic, inner_rows=ir, square_mm=sq),
        border_squares=float(border_squares),
        noise_sigma=float(noise_sigma),
        blur_sigma=float(blur_sigma),
        bayer=bayer or "none",
        distractors=bool(distractors),
        msaa=int(rend.msaa),
        supersample=float(supersample),
        path=dict(path or {}),
    )
    _write_json(
        os.path.join(out_dir, "calibration.json"),
        {
            "format": "suitcap.calibration",
            "version": 1,
            "generator": "suitcap.studio.calibseq",
            "seed": int(seed),
            "params": params,
            "image_pattern": "images/{camera}/{frame}.png",
            "frame_digits": 6,
            "cameras": names,
            "frames": list(range(frames)),
            "imagersize": {n: [rig[n].width, rig[n].height] for n in names},
            "exposure": exposure,
            "units": "mm",
            "pixel_convention": "(0,0) is the centre of the top-left pixel; x right, y down",
            "world_frame": "Z up, floor z = 0, capture volume around the origin",
            "cameras_seeing_whole_board": seen,
            "generation_seconds": round(elapsed, 3),
        },
    )
    return {
        "out_dir": out_dir,
        "cameras": names,
        "frames": list(range(frames)),
        "images": frames * len(names),
        "cameras_seeing_whole_board": seen,
        "seconds": elapsed,
    }


def read_pose(rt) -> tuple[np.ndarray, np.ndarray]:
    """rt_ref_board (6,) -> (R, t)."""
    rt = np.asarray(rt, dtype=np.float64).reshape(6)
    return rodrigues_to_matrix(rt[:3]), rt[3:].copy()
