"""Synthetic "patch" capture: a planar or cylindrically bent piece of coded
checkerboard suit seen by a small rig of LENSMODEL_OPENCV8 cameras.

Public API: :func:`generate` (and :func:`make_suit`, :func:`mosaic`).
See docs/capture-format.md for the output layout and all conventions.

World frame: millimetres, origin near the patch centre, X right, Y DOWN,
Z away from the cameras (the cameras sit at negative Z looking toward +Z).
Patch-local frame: (uu, vv) = arc-length coordinates on the surface in mm,
uu along X (bent direction), vv along Y; rest shape
    planar:  (uu, vv, 0)
    bent:    (R sin(uu/R), vv, R (1 - cos(uu/R)))     (axis at x=0, z=R, along Y)
Outward normal (toward the cameras): (sin(uu/R), 0, -cos(uu/R)) / (0, 0, -1).
Per frame the patch moves rigidly: p_world = R_f p_local + t_f.
"""

from __future__ import annotations

import json
import math
import os
import sys
import time

import cv2
import numpy as np
from PIL import Image, ImageDraw, ImageFont

from ..outdir import prepare_out_dir as _prepare_out_dir
from .cameramodel import (
    CameraModel,
    atomic_write_bytes,
    matrix_to_rodrigues,
    rodrigues_to_matrix,
)

ALPHABET = "1234567ABCDEFGJKLMPQRTUVY"
DEFAULT_FONT = "/usr/share/fonts/truetype/dejavu/DejaVuSans-Bold.ttf"
FORMATS = {"png8": ".png", "png16": ".png", "tiff": ".tiff", "pgm": ".pgm"}
BAYER_PATTERNS = ("none", "RGGB", "BGGR", "GRBG", "GBRG")
VISIBLE_MARGIN_PX = 3.0

DEFAULTS = dict(
    cameras=4,
    frames=3,
    width=1280,
    height=960,
    cols=14,
    rows=10,
    square_mm=30.0,
    bend_mm=700.0,
    noise=2.0,
    blur=0.5,
    format="png8",
    bayer="none",
    font=DEFAULT_FONT,
    supersample=3,
)

# reflectances of the suit
REFL_BLACK = 0.05
REFL_WHITE = 0.85
INK_LEVEL = 12  # in the 0..255 texture; maps to ~REFL_BLACK


# ==========================================================================
# suit layout
# ==========================================================================
def is_white(i: int, j: int) -> bool:
    """Square in column i, row j is white iff (i + j) is even."""
    return (i + j) % 2 == 0


def make_suit(
    cols: int, rows: int, square_mm: float, bend_mm: float, rng, name: str | None = None
) -> tuple[dict, dict]:
    """Build the suit definition (JSON-able dict) and internal layout info.

    Squares: column i in [0, cols), row j in [0, rows); the outer ring
    (i in {0, cols-1} or j in {0, rows-1}) is uncoded. Grid points (gx, gy)
    with gx in [0, cols], gy in [0, rows]; X-junctions are 1..cols-1 x 1..rows-1.
    """
    if cols < 4 or rows < 4:
        raise ValueError("cols and rows must be >= 4 (outer ring + interior)")
    coded = [(i, j) for j in range(1, rows - 1) for i in range(1, cols - 1) if is_white(i, j)]
    if len(coded) > len(ALPHABET) ** 2:
        raise ValueError(f"{len(coded)} coded squares > {len(ALPHABET) ** 2} possible codes")
    if not coded:
        raise ValueError("no coded squares")
    used = set()
    for i, j in coded:
        used.update([(i, j), (i + 1, j), (i + 1, j + 1), (i, j + 1)])
    grid_pts = sorted(used, key=lambda p: (p[1], p[0]))
    gid = {p: k for k, p in enumerate(grid_pts)}
    xj_all = [(gx, gy) for gy in range(1, rows) for gx in range(1, cols)]
    extra_xj = [p for p in xj_all if p not in gid]

    codes_idx = rng.choice(len(ALPHABET) ** 2, size=len(coded), replace=False)
    orient = rng.integers(0, 4, size=len(coded))
    codes = []
    for n, (i, j) in enumerate(coded):
        k = int(codes_idx[n])
        code = ALPHABET[k // len(ALPHABET)] + ALPHABET[k % len(ALPHABET)]
        ring = [gid[(i, j)], gid[(i + 1, j)], gid[(i + 1, j + 1)], gid[(i, j + 1)]]
        r = int(orient[n])  # glyphs rotated by r*90 degrees clockwise
        codes.append({"code": code, "corners": ring[r:] + ring[:r]})
    corner_codes: dict[int, list[int]] = {}
    for n, c in enumerate(codes):
        for cid in c["corners"]:
            corner_codes.setdefault(cid, []).append(n)
    adjacent = set()
    for lst in corner_codes.values():
        for a in lst:
            for b in lst:
                if a < b:
                    adjacent.add((a, b))
    rest = grid_to_local(np.array(grid_pts, dtype=np.float64), cols, rows, square_mm, bend_mm)
    suit = {
        "format": "suitcap.suit",
        "version": 1,
        "name": name or f"patch-{cols}x{rows}",
        "alphabet": ALPHABET,
        "square_size_mm": float(square_mm),
        "num_corners": len(grid_pts),
        "corners": [{"id": k, "rest_mm": [float(x) for x in rest[k]]} for k in range(len(grid_pts))],
        "codes": codes,
        "adjacent": [list(p) for p in sorted(adjacent)],
    }
    layout = {
        "coded_squares": coded,
        "orientation": [int(o) for o in orient],
        "grid_pts": np.array(grid_pts, dtype=np.float64),
        "extra_xj": np.array(extra_xj, dtype=np.float64).reshape(-1, 2),
    }
    return suit, layout


def grid_to_uv(g, cols, rows, square_mm):
    g = np.asarray(g, dtype=np.float64)
    return np.stack([(g[..., 0] - cols / 2.0) * square_mm, (g[..., 1] - rows / 2.0) * square_mm], axis=-1)


def surface_local(uu, vv, bend_mm):
    """Arc-length coords (mm) -> local 3D points and outward normals."""
    uu = np.asarray(uu, dtype=np.float64)
    vv = np.asarray(vv, dtype=np.float64)
    if bend_mm and bend_mm > 0:
        th = uu / bend_mm
        p = np.stack([bend_mm * np.sin(th), vv, bend_mm * (1.0 - np.cos(th))], axis=-1)
        n = np.stack([np.sin(th), np.zeros_like(th), -np.cos(th)], axis=-1)
    else:
        p = np.stack([uu, vv, np.zeros_like(uu)], axis=-1)
        n = np.broadcast_to(np.array([0.0, 0.0, -1.0]), p.shape).copy()
    return p, n


def grid_to_local(g, cols, rows, square_mm, bend_mm):
    uv = grid_to_uv(g, cols, rows, square_mm)
    return surface_local(uv[..., 0], uv[..., 1], bend_mm)[0]


def intersect_surface(C_l, d_l, bend_mm):
    """Rays C_l + lam d_l (local frame) vs the surface.

    Returns (hit mask, uu, vv, normal_local (N,3)) for the nearest front hit.
    """
    dx, dy, dz = d_l[:, 0], d_l[:, 1], d_l[:, 2]
    if bend_mm and bend_mm > 0:
        R = bend_mm
        qx = C_l[0]
        qz = C_l[2] - R
        A = dx * dx + dz * dz
        B = 2.0 * (qx * dx + qz * dz)
        Cc = qx * qx + qz * qz - R * R
        disc = B * B - 4.0 * A * Cc
        ok = disc > 0
        sq = np.sqrt(np.where(ok, disc, 0.0))
        with np.errstate(divide="ignore", invalid="ignore"):
            lam = (-B - sq) / (2.0 * A)
        ok &= lam > 0
        x = qx + lam * dx
        zr = qz + lam * dz
        th = np.arctan2(x, -zr)
        uu = R * th
        vv = C_l[1] + lam * dy
        ok &= np.abs(th) < np.pi / 2
        nrm = np.stack([np.sin(th), np.zeros_like(th), -np.cos(th)], axis=-1)
    else:
        with np.errstate(divide="ignore", invalid="ignore"):
            lam = -C_l[2] / dz
        ok = np.isfinite(lam) & (lam > 0)
        uu = C_l[0] + lam * dx
        vv = C_l[1] + lam * dy
        nrm = np.broadcast_to(np.array([0.0, 0.0, -1.0]), d_l.shape)
    return ok, uu, vv, nrm


# ==========================================================================
# texture
# ==========================================================================
def _render_code_tile(code, T, font_path, rng, font_cache):
    """One white square (T x T, 'L', 255 background) with the code, upright."""
    hfrac = rng.uniform(0.55, 0.65)
    h_t = hfrac * T
    fsize = max(8, int(round(h_t / 0.729 * 1.6)))  # render larger, then resize down
    key = (font_path, fsize)
    font = font_cache.get(key)
    if font is None:
        font = ImageFont.truetype(font_path, fsize)
        font_cache[key] = font
    left, top, right, bottom = font.getbbox(code)
    canvas = Image.new("L", (right - left + 8, bottom - top + 8), 0)
    ImageDraw.Draw(canvas).text((4 - left, 4 - top), code, font=font, fill=255)
    bbox = canvas.getbbox()
    glyph = canvas.crop(bbox)
    gw, gh = glyph.size
    out_h = h_t
    out_w = gw * (out_h / gh)
    max_w = 0.82 * T
    if out_w > max_w:  # squeeze horizontally to fit the square
        out_w = max_w
    out_w = int(round(out_w))
    out_h = int(round(out_h))
    glyph = glyph.resize((out_w, out_h), Image.Resampling.LANCZOS)
    ang = rng.uniform(-3.0, 3.0)
    glyph = glyph.rotate(ang, resample=Image.Resampling.BICUBIC, expand=True)
    gw, gh = glyph.size
    tile = Image.new("L", (T, T), 255)
    jx = rng.uniform(-0.04, 0.04) * T
    jy = rng.uniform(-0.04, 0.04) * T
    x0 = int(round((T - gw) / 2 + jx))
    y0 = int(round((T - gh) / 2 + jy))
    margin = int(0.05 * T)
    x0 = min(max(x0, margin), max(margin, T - margin - gw))
    y0 = min(max(y0, margin), max(margin, T - margin - gh))
    ink = Image.new("L", glyph.size, INK_LEVEL)
    tile.paste(ink, (x0, y0), glyph)
    return tile


def render_texture(suit, layout, cols, rows, T, font_path, rng) -> np.ndarray:
    """Suit texture, float32 reflectance, shape (rows*T, cols*T); texel (k+0.5)/T = grid coord."""
    img = Image.new("L", (cols * T, rows * T), 255)
    dr = ImageDraw.Draw(img)
    for j in range(rows):
        for i in range(cols):
            if not is_white(i, j):
                dr.rectangle([i * T, j * T, (i + 1) * T - 1, (j + 1) * T - 1], fill=0)
    font_cache: dict = {}
    rot = {
        0: None,
        1: Image.Transpose.ROTATE_270,
        2: Image.Transpose.ROTATE_180,
        3: Image.Transpose.ROTATE_90,
    }  # k*90 degrees clockwise
    for n, (i, j) in enumerate(layout["coded_squares"]):
        tile = _render_code_tile(suit["codes"][n]["code"], T, font_path, rng, font_cache)
        k = layout["orientation"][n]
        if rot[k] is not None:
            tile = tile.transpose(rot[k])
        img.paste(tile, (i * T, j * T))
    a = np.asarray(img, dtype=np.float32) / 255.0
    return (REFL_BLACK + (REFL_WHITE - REFL_BLACK) * a).astype(np.float32)


# ==========================================================================
# rig and motion
# ==========================================================================
def look_at(C, target, roll_deg=0.0):
    z = np.asarray(target, float) - np.asarray(C, float)
    z /= np.linalg.norm(z)
    x = np.cross(np.array([0.0, 1.0, 0.0]), z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])  # rows: camera axes in world -> R_cam_world
    if roll_deg:
        c, s = math.cos(math.radians(roll_deg)), math.sin(math.radians(roll_deg))
        Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
        R = Rz @ R
    return R


def make_motions(nframes, rng):
    out = []
    for _ in range(nframes):
        rv = rng.normal(size=3)
        rv = rv / np.linalg.norm(rv) * math.radians(rng.uniform(0.5, 4.0))
        t = np.array([rng.uniform(-40, 40), rng.uniform(-30, 30), rng.uniform(-40, 40)])
        out.append((rodrigues_to_matrix(rv), t, rv))
    return out


def patch_outline_local(cols, rows, square_mm, bend_mm, n=40):
    hw, hh = cols * square_mm / 2.0, rows * square_mm / 2.0
    s = np.linspace(-1, 1, n)
    uu = np.concatenate([s * hw, np.full(n, hw), -s * hw, np.full(n, -hw)])
    vv = np.concatenate([np.full(n, -hh), s * hh, np.full(n, hh), -s * hh])
    return surface_local(uu, vv, bend_mm)[0]


def make_rig(ncams, width, height, square_mm, motions, outline_l, rng):
    cams = []
    azs = np.linspace(-35, 35, ncams) if ncams > 1 else np.zeros(1)
    for c in range(ncams):
        az = math.radians(azs[c] + rng.uniform(-3, 3))
        D = rng.uniform(1200, 1500)
        hgt = rng.uniform(-150, 150)
        C = np.array([D * math.sin(az), hgt, -D * math.cos(az)])
        target = np.array([rng.uniform(-20, 20), rng.uniform(-20, 20), rng.uniform(0, 40)])
        R = look_at(C, target, rng.uniform(-2, 2))
        dist = np.linalg.norm(target - C)
        sq_px = rng.uniform(21.0, 27.0)
        f = sq_px * dist / square_mm
        fy_rel = 1.0 + rng.uniform(-0.002, 0.002)
        cx = (width - 1) / 2.0 + rng.uniform(-12, 12)
        cy = (height - 1) / 2.0 + rng.uniform(-12, 12)
        dist_c = [
            rng.uniform(-0.05, 0.05),
            rng.uniform(-0.02, 0.02),
            rng.uniform(-0.001, 0.001),
            rng.uniform(-0.001, 0.001),
            rng.uniform(-0.005, 0.005),
            rng.uniform(-0.02, 0.02),
            rng.uniform(-0.003, 0.003),
            rng.uniform(-0.003, 0.003),
        ]
        t = -R @ C
        rt = np.concatenate([matrix_to_rodrigues(R), t])
        for _ in range(30):  # shrink the focal length until the patch fits
            cam = CameraModel(
                "LENSMODEL_OPENCV8", [f, f * fy_rel, cx, cy] + dist_c, rt, (width, height), name=f"cam{c:02d}"
            )
            ok = True
            for Rf, tf, _ in motions:
                uv = cam.project(outline_l @ Rf.T + tf)
                m = 20.0
                if (
                    uv[:, 0].min() < m
                    or uv[:, 1].min() < m
                    or uv[:, 0].max() > width - 1 - m
                    or uv[:, 1].max() > height - 1 - m
                ):
                    ok = False
                    break
            if ok:
                break
            f *= 0.9
        else:
            raise ValueError("could not fit the patch into the image; use a larger image")
        cams.append(cam)
    return cams


# ==========================================================================
# background
# ==========================================================================
def _rand_colour(rng, lo=0.1, hi=0.9, sat=0.5):
    g = rng.uniform(lo, hi)
    c = g + rng.uniform(-sat, sat, size=3) * g
    return tuple(int(255 * min(1, max(0, v))) for v in c)


def make_background(width, height, rng, font_path, avoid_bbox):
    """Seeded cluttered colour backdrop, float32 RGB in [0,1], shape (H, W, 3)."""
    S = 2
    W2, H2 = width * S, height * S
    c0 = np.array(_rand_colour(rng, 0.35, 0.6, 0.3), np.float32) / 255
    c1 = np.array(_rand_colour(rng, 0.2, 0.5, 0.3), np.float32) / 255
    ang = rng.uniform(0, 2 * np.pi)
    xx = np.arange(width, dtype=np.float32)[None, :] / width
    yy = np.arange(height, dtype=np.float32)[:, None] / height
    s = np.cos(ang) * xx + np.sin(ang) * yy
    s = (s - s.min()) / max(1e-6, float(s.max() - s.min()))
    base = c0[None, None, :] * (1 - s[..., None]) + c1[None, None, :] * s[..., None]
    base = cv2.resize((base * 255).astype(np.uint8), (W2, H2), interpolation=cv2.INTER_LINEAR)
    img = Image.fromarray(base, "RGB")
    dr = ImageDraw.Draw(img)
    for _ in range(int(rng.integers(25, 40))):
        kind = int(rng.integers(0, 4))
        cx, cy = rng.uniform(0, W2), rng.uniform(0, H2)
        sz = rng.uniform(20, 300) * S
        col = _rand_colour(rng)
        if kind == 0:
            dr.rectangle([cx, cy, cx + sz * rng.uniform(0.2, 1), cy + sz * rng.uniform(0.2, 1)], fill=col)
        elif kind == 1:
            dr.ellipse([cx, cy, cx + sz * rng.uniform(0.2, 1), cy + sz * rng.uniform(0.2, 1)], fill=col)
        elif kind == 2:
            npts = int(rng.integers(3, 7))
            pts = [(cx + rng.uniform(-sz, sz), cy + rng.uniform(-sz, sz)) for _ in range(npts)]
            dr.polygon(pts, fill=col)
        else:
            dr.line(
                [cx, cy, cx + rng.uniform(-sz, sz), cy + rng.uniform(-sz, sz)], fill=col, width=int(rng.integers(2, 12))
            )
    words = [
        "EXIT",
        "STUDIO 4",
        "NO ENTRY",
        "2L",
        "KA",
        "QUIET PLEASE",
        "7F",
        "LOADING DOCK",
        "MIND THE CABLES",
        "B3",
        "FIRE EXTINGUISHER",
        "CAM 12",
    ]
    for _ in range(int(rng.integers(4, 8))):
        fsz = int(rng.integers(14, 60)) * S
        font = ImageFont.truetype(font_path, fsz)
        txt = words[int(rng.integers(0, len(words)))]
        dr.text(
            (rng.uniform(0, W2 * 0.9), rng.uniform(0, H2 * 0.95)), txt, fill=_rand_colour(rng, 0.0, 1.0, 0.4), font=font
        )
    arr = cv2.resize(np.asarray(img), (width, height), interpolation=cv2.INTER_AREA)
    arr = arr.astype(np.float32) * np.float32(1.0 / 255.0)
    _draw_distractor_board(arr, rng, avoid_bbox)
    return arr


def _draw_distractor_board(arr, rng, avoid_bbox):
    """Small uncoded checkerboard (hard corner-like clutter), anti-aliased, in place."""
    H, W = arr.shape[:2]
    nx, ny = int(rng.integers(5, 8)), int(rng.integers(4, 6))
    sq = rng.uniform(16, 26)
    bw, bh = (nx + 1) * sq, (ny + 1) * sq  # incl. white margin of sq/2
    ax0, ay0, ax1, ay1 = avoid_bbox
    for _ in range(200):
        ox = rng.uniform(0.6 * bw, W - 0.6 * bw)
        oy = rng.uniform(0.6 * bh, H - 0.6 * bh)
        r = 0.75 * math.hypot(bw, bh)
        if ox + r < ax0 - 10 or ox - r > ax1 + 10 or oy + r < ay0 - 10 or oy - r > ay1 + 10:
            break
    else:
        return
    ang = math.radians(rng.uniform(-25, 25))
    # board coords (bx, by) in squares, origin at the board centre; a mild projective warp
    A = np.array([[math.cos(ang), -math.sin(ang)], [math.sin(ang), math.cos(ang)]]) * sq
    A = A @ np.array([[1.0, rng.uniform(-0.15, 0.15)], [0.0, rng.uniform(0.8, 1.0)]])
    Hm = np.eye(3)
    Hm[:2, :2] = A
    Hm[:2, 2] = [ox, oy]
    Hm[2, :2] = rng.uniform(-0.004, 0.004, size=2)
    Hinv = np.linalg.inv(Hm)
    r = int(0.8 * math.hypot(bw, bh)) + 4
    x0, x1 = max(0, int(ox) - r), min(W, int(ox) + r)
    y0, y1 = max(0, int(oy) - r), min(H, int(oy) + r)
    ss = 4
    off = (np.arange(ss) + 0.5) / ss - 0.5
    xs = (np.arange(x0, x1)[:, None] + off[None, :]).reshape(-1)
    ys = (np.arange(y0, y1)[:, None] + off[None, :]).reshape(-1)
    X, Y = np.meshgrid(xs, ys)
    den = Hinv[2, 0] * X + Hinv[2, 1] * Y + Hinv[2, 2]
    bx = (Hinv[0, 0] * X + Hinv[0, 1] * Y + Hinv[0, 2]) / den + nx / 2.0
    by = (Hinv[1, 0] * X + Hinv[1, 1] * Y + Hinv[1, 2]) / den + ny / 2.0
    inside_m = (bx > -0.5) & (bx < nx + 0.5) & (by > -0.5) & (by < ny + 0.5)
    inside_b = (bx > 0) & (bx < nx) & (by > 0) & (by < ny)
    val = np.where(((np.floor(bx) + np.floor(by)) % 2) == 0, 0.08, 0.9)
    val = np.where(inside_b, val, 0.9)
    h, w = y1 - y0, x1 - x0
    cover = inside_m.reshape(h, ss, w, ss).mean(axis=(1, 3)).astype(np.float32)
    v = np.where(inside_m, val, 0.0).reshape(h, ss, w, ss).mean(axis=(1, 3)).astype(np.float32)
    reg = arr[y0:y1, x0:x1]
    reg[...] = reg * (1 - cover[..., None]) + v[..., None]


# ==========================================================================
# rendering
# ==========================================================================
def mosaic(rgb: np.ndarray, pattern: str) -> np.ndarray:
    """RGB (H,W,3) -> single-channel Bayer mosaic; pattern names the 2x2 tile
    read row-major starting at pixel (0,0), e.g. RGGB: (0,0)=R (0,1)=G (1,0)=G (1,1)=B."""
    idx = {"R": 0, "G": 1, "B": 2}
    if pattern not in BAYER_PATTERNS or pattern == "none":
        raise ValueError(f"bad bayer pattern {pattern!r}")
    out = np.empty(rgb.shape[:2], dtype=rgb.dtype)
    for k, ch in enumerate(pattern):
        dy, dx = divmod(k, 2)
        out[dy::2, dx::2] = rgb[dy::2, dx::2, idx[ch]]
    return out


class _CameraRenderer:
    """Per-camera cached ray grid over the union bbox of the patch."""

    def __init__(self, cam, bbox, ss):
        self.cam = cam
        self.ss = ss
        x0, y0, x1, y1 = bbox
        self.bbox = bbox
        off = (np.arange(ss) + 0.5) / ss - 0.5
        xs = (np.arange(x0, x1 + 1)[:, None] + off[None, :]).reshape(-1)
        ys = (np.arange(y0, y1 + 1)[:, None] + off[None, :]).reshape(-1)
        X, Y = np.meshgrid(xs, ys)
        self.shape = X.shape
        uv = np.stack([X.reshape(-1), Y.reshape(-1)], axis=-1)
        self.C, self.d = cam.unproject_world(uv)


def _lights(rng):
    dirs = [(-0.3, -0.5, -1.0), (0.6, -0.2, -1.0), (0.0, 0.4, -1.0)]
    out = []
    for dvec, w in zip(dirs, (0.25, 0.2, 0.15), strict=False):
        v = np.array(dvec) + rng.uniform(-0.15, 0.15, size=3)
        out.append((v / np.linalg.norm(v), w * rng.uniform(0.85, 1.15)))
    return 0.45, out


def render_patch(rend, motion, tex, cols, rows, bend_mm, square_mm, lights):
    """Suit radiance sum over hit subsamples and hit counts per bbox pixel."""
    Rf, tf, _ = motion
    C_l = Rf.T @ (rend.C - tf)
    d_l = rend.d @ Rf
    ok, uu, vv, nrm = intersect_surface(C_l, d_l, bend_mm)
    hw, hh = cols * square_mm / 2.0, rows * square_mm / 2.0
    ok &= (np.abs(uu) <= hw) & (np.abs(vv) <= hh)
    T = tex.shape[1] / cols
    mx = (uu / square_mm + cols / 2.0) * T - 0.5
    my = (vv / square_mm + rows / 2.0) * T - 0.5
    mx = np.where(ok, mx, -10.0).astype(np.float32).reshape(rend.shape)
    my = np.where(ok, my, -10.0).astype(np.float32).reshape(rend.shape)
    refl = cv2.remap(tex, mx, my, interpolation=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    n_w = nrm @ Rf.T
    amb, ls = lights
    shade = np.full(n_w.shape[0], amb)
    for ldir, w in ls:
        shade += w * np.maximum(0.0, n_w @ ldir)
    val = refl * shade.reshape(rend.shape).astype(np.float32)
    okr = ok.reshape(rend.shape)
    val = np.where(okr, val, 0.0)
    ss = rend.ss
    h, w = rend.shape[0] // ss, rend.shape[1] // ss
    vsum = val.reshape(h, ss, w, ss).sum(axis=(1, 3))
    nhit = okr.reshape(h, ss, w, ss).sum(axis=(1, 3))
    return vsum.astype(np.float32), nhit.astype(np.float32)


def _encode(img_f: np.ndarray, fmt: str, rng, noise: float) -> tuple[bytes, str]:
    """img_f: float image in 0..255 grey-level units (single channel)."""
    if noise > 0:
        img_f = img_f + rng.normal(0.0, noise, size=img_f.shape).astype(np.float32)
    if fmt in ("png16", "tiff"):
        a = np.clip(np.rint(img_f * 257.0), 0, 65535).astype(np.uint16)
    else:
        a = np.clip(np.rint(img_f), 0, 255).astype(np.uint8)
    ext = FORMATS[fmt]
    params = [cv2.IMWRITE_PNG_COMPRESSION, 3] if ext == ".png" else []
    ok, buf = cv2.imencode(ext, a, params)
    if not ok:
        raise RuntimeError(f"could not encode {fmt}")
    return buf.tobytes(), ext


# ==========================================================================
# output helpers
# ==========================================================================
def _write_json(path, obj):
    atomic_write_bytes(path, (json.dumps(obj, indent=1) + "\n").encode("utf-8"))


_OWNED = ("suit.json", "capture.json", "rig", "images", "truth")


def prepare_out_dir(out_dir, force=False):
    return _prepare_out_dir(out_dir, _OWNED, force, "use --force")


class _Progress:
    def __init__(self, total, enabled, stream=None):
        self.total, self.enabled = total, enabled
        self.stream = stream or sys.stderr
        self.t0 = time.perf_counter()
        self.n = 0

    def step(self, what):
        self.n += 1
        if not self.enabled:
            return
        el = time.perf_counter() - self.t0
        rate = self.n / el if el > 0 else 0.0
        eta = (self.total - self.n) / rate if rate > 0 else 0.0
        print(
            f"[synth patch] {self.n}/{self.total} {what}  {rate:.2f} img/s  elapsed {el:.1f}s  ETA {eta:.1f}s",
            file=self.stream,
            flush=True,
        )


# ==========================================================================
# main entry
# ==========================================================================
def generate(out_dir, seed=0, force=False, progress=True, **params) -> dict:
    """Generate a synthetic patch capture into out_dir. Returns a summary dict."""
    unknown = set(params) - set(DEFAULTS)
    if unknown:
        raise TypeError(f"unknown parameters: {sorted(unknown)}")
    p = dict(DEFAULTS)
    p.update({k: v for k, v in params.items() if v is not None})
    if p["format"] not in FORMATS:
        raise ValueError(f"format must be one of {sorted(FORMATS)}")
    if p["bayer"] not in BAYER_PATTERNS:
        raise ValueError(f"bayer must be one of {BAYER_PATTERNS}")
    ncam, nfr = int(p["cameras"]), int(p["frames"])
    W, H = int(p["width"]), int(p["height"])
    cols, rows = int(p["cols"]), int(p["rows"])
    sqmm, bend = float(p["square_mm"]), float(p["bend_mm"])
    ss = int(p["supersample"])
    if ncam < 1 or nfr < 1:
        raise ValueError("need at least one camera and one frame")
    if bend > 0 and cols * sqmm / bend >= math.pi * 0.9:
        raise ValueError("bend radius too small for the patch width")
    if not os.path.isfile(p["font"]):
        raise FileNotFoundError(f"font not found: {p['font']}")

    t_start = time.perf_counter()
    prepare_out_dir(out_dir, force)
    ss_seed = np.random.SeedSequence(int(seed))
    r_suit, r_tex, r_motion, r_rig, r_bg, r_img, r_light = [np.random.default_rng(s) for s in ss_seed.spawn(7)]

    suit, layout = make_suit(cols, rows, sqmm, bend, r_suit)
    motions = make_motions(nfr, r_motion)
    outline_l = patch_outline_local(cols, rows, sqmm, bend)
    cams = make_rig(ncam, W, H, sqmm, motions, outline_l, r_rig)
    lights = _lights(r_light)
    cam_names = [c.name for c in cams]

    # ---- geometry truth ----
    corners_l, normals_l = surface_local(*grid_to_uv(layout["grid_pts"], cols, rows, sqmm).T, bend)
    xj_l, xj_n = surface_local(*grid_to_uv(layout["extra_xj"], cols, rows, sqmm).T, bend)
    frames_xyz = [corners_l @ Rf.T + tf for Rf, tf, _ in motions]
    frames_nrm = [normals_l @ Rf.T for Rf, tf, _ in motions]

    # ---- per-camera union bbox, square size ----
    bboxes, sq_px = [], []
    for cam in cams:
        pts = np.concatenate([cam.project(outline_l @ Rf.T + tf) for Rf, tf, _ in motions])
        x0 = max(0, int(math.floor(pts[:, 0].min())) - 3)
        y0 = max(0, int(math.floor(pts[:, 1].min())) - 3)
        x1 = min(W - 1, int(math.ceil(pts[:, 0].max())) + 3)
        y1 = min(H - 1, int(math.ceil(pts[:, 1].max())) + 3)
        bboxes.append((x0, y0, x1, y1))
        e = []
        for xyz in frames_xyz:
            uv = cam.project(xyz)
            for c in suit["codes"]:
                q = uv[c["corners"]]
                e.extend(np.linalg.norm(q - np.roll(q, 1, axis=0), axis=1))
        sq_px.append((float(np.median(e)), float(np.max(e))))

    # ---- texture (high-res) and per-camera prefiltered levels ----
    max_sq = max(m for _, m in sq_px)
    T_hi = int(max(48, math.ceil(8 * max_sq)))
    tex_hi = render_texture(suit, layout, cols, rows, T_hi, p["font"], r_tex)
    tex_cache: dict[int, np.ndarray] = {}

    def tex_for(sq_med):
        Tc = int(math.ceil(ss * sq_med * 1.5))
        if Tc >= T_hi:
            return tex_hi
        if Tc not in tex_cache:
            tex_cache[Tc] = cv2.resize(tex_hi, (cols * Tc, rows * Tc), interpolation=cv2.INTER_AREA)
        return tex_cache[Tc]

    # ---- write static files ----
    out_dir = os.fspath(out_dir)
    for sub in ("rig", "images", "truth/frames", "truth/images"):
        os.makedirs(os.path.join(out_dir, sub), exist_ok=True)
    _write_json(os.path.join(out_dir, "suit.json"), suit)
    for cam in cams:
        cam.write(os.path.join(out_dir, "rig", cam.name + ".cameramodel"))
    for f, xyz in enumerate(frames_xyz):
        _write_json(
            os.path.join(out_dir, "truth", "frames", f"{f:06d}.json"),
            {
                "frame": f,
                "corners": [{"id": k, "xyz_mm": [float(v) for v in xyz[k]]} for k in range(len(xyz))],
            },
        )

    colour = p["bayer"] != "none"
    prog = _Progress(ncam * nfr, progress)
    exposures = {}
    ext = FORMATS[p["format"]]
    for ci, cam in enumerate(cams):
        os.makedirs(os.path.join(out_dir, "images", cam.name), exist_ok=True)
        os.makedirs(os.path.join(out_dir, "truth", "images", cam.name), exist_ok=True)
        bg = make_background(W, H, r_bg, p["font"], bboxes[ci])
        if not colour:
            bg = (bg @ np.array([0.299, 0.587, 0.114], np.float32))[..., None]
        exposure = float(r_img.uniform(0.9, 1.1))
        exposures[cam.name] = exposure
        rend = _CameraRenderer(cam, bboxes[ci], ss)
        tex = tex_for(sq_px[ci][0])
        x0, y0, x1, y1 = bboxes[ci]
        Cw = cam.centre
        for f in range(nfr):
            vsum, nhit = render_patch(rend, motions[f], tex, cols, rows, bend, sqmm, lights)
            img = bg.copy()
            reg = img[y0 : y1 + 1, x0 : x1 + 1]
            n2 = float(ss * ss)
            reg[...] = (vsum[..., None] + (n2 - nhit[..., None]) * reg) / n2
            img *= exposure * 255.0
            if p["blur"] and p["blur"] > 0:
                img = cv2.GaussianBlur(img, (0, 0), float(p["blur"]))
                if img.ndim == 2:
                    img = img[..., None]
            if colour:
                plane = mosaic(img, p["bayer"])
            else:
                plane = img[..., 0]
            data, _ = _encode(plane, p["format"], r_img, float(p["noise"]))
            atomic_write_bytes(os.path.join(out_dir, "images", cam.name, f"{f:06d}{ext}"), data)

            # ---- 2D truth ----
            xyz = frames_xyz[f]
            uv = cam.project(xyz)
            vis = _visible(cam, xyz, frames_nrm[f], uv, Cw, W, H)
            xj_w = xj_l @ motions[f][0].T + motions[f][1]
            xj_uv = cam.project(xj_w)
            xj_vis = _visible(cam, xj_w, xj_n @ motions[f][0].T, xj_uv, Cw, W, H)
            truth = {
                "camera": cam.name,
                "frame": f,
                "width": W,
                "height": H,
                "corners": [
                    {"id": k, "xy": [float(uv[k, 0]), float(uv[k, 1])], "visible": bool(vis[k])} for k in range(len(uv))
                ],
                "squares": [
                    {
                        "code": c["code"],
                        "corners": list(c["corners"]),
                        "fully_visible": bool(all(vis[i] for i in c["corners"])),
                    }
                    for c in suit["codes"]
                ],
                "ignore_xy": [[float(a), float(b)] for (a, b), v in zip(xj_uv, xj_vis, strict=False) if v],
            }
            _write_json(os.path.join(out_dir, "truth", "images", cam.name, f"{f:06d}.json"), truth)
            prog.step(f"{cam.name}/{f:06d}")

    elapsed = time.perf_counter() - t_start
    params_out = dict(p)
    capture = {
        "format": "suitcap.capture",
        "version": 1,
        "generator": "suitcap.synth.patch",
        "seed": int(seed),
        "params": params_out,
        "image_pattern": f"images/{{camera}}/{{frame}}{ext}",
        "frame_digits": 6,
        "image_format": p["format"],
        "bayer": p["bayer"],
        "cameras": cam_names,
        "frames": list(range(nfr)),
        "width": W,
        "height": H,
        "units": "mm",
        "pixel_convention": "(0,0) is the centre of the top-left pixel; x right, y down",
        "world_frame": "X right, Y down, Z away from the cameras; patch centred near the origin",
        "motions": [
            {"frame": f, "r": [float(v) for v in m[2]], "t_mm": [float(v) for v in m[1]]} for f, m in enumerate(motions)
        ],
        "exposure": exposures,
        "square_px_median": {c.name: sq_px[i][0] for i, c in enumerate(cams)},
        "square_px_max": {c.name: sq_px[i][1] for i, c in enumerate(cams)},
        "texture_texels_per_square": T_hi,
        "generation_seconds": round(elapsed, 3),
    }
    _write_json(os.path.join(out_dir, "capture.json"), capture)
    return {
        "out_dir": out_dir,
        "cameras": cam_names,
        "frames": list(range(nfr)),
        "images": ncam * nfr,
        "num_corners": suit["num_corners"],
        "num_codes": len(suit["codes"]),
        "square_px_median": capture["square_px_median"],
        "seconds": elapsed,
    }


def _visible(cam, xyz, nrm, uv, Cw, W, H):
    pc = cam.world_to_cam(xyz)
    m = VISIBLE_MARGIN_PX
    facing = np.einsum("ij,ij->i", nrm, Cw[None, :] - xyz) > 0
    inside = (uv[:, 0] >= m) & (uv[:, 0] <= W - 1 - m) & (uv[:, 1] >= m) & (uv[:, 1] <= H - 1 - m)
    return (pc[:, 2] > 0) & facing & inside
