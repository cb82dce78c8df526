"""Chessboard corner detection for calibration: mrgingham for square boards, OpenCV otherwise.

Every detector returns ``{path: (inner_rows, inner_cols, 3) array of x, y, level}`` for the images where
the whole board was found (``None`` for the others). Pixel convention (mrcal's and the studio's): (0, 0) is
the centre of the top-left pixel. Corners are row-major in the board's order: corner (i, j) = column i,
row j, with the board's +x running right and +y down in the image (a board seen from its printed side).

* ``mrgingham`` (Debian package, ``/usr/bin/mrgingham``): square boards only (``--gridn``); ``level`` is
  the pyramid level the corner was refined at (mrcal weighs it 1/2^level).
* ``opencv``: ``cv2.findChessboardCornersSB`` (exhaustive + accuracy flags) for any inner_cols x inner_rows;
  OpenCV's corner order is normalised to the convention above (level 0).

A square or symmetric board has no printed orientation: the order is read from the image (rows left to
right, top row first), so the cameras must be roughly upright and the board rolled by less than 45 degrees
in the images. ``write_corners_vnl`` / ``read_corners_vnl`` use mrgingham's and mrcal's
``# filename x y level`` format (``filename - - -`` for images without a board).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor

import cv2
import numpy as np

from ..synth.cameramodel import atomic_write_bytes
from .inputs import Board, CalibrationError

__all__ = ["DETECTORS", "detect_corners", "normalise_order", "read_corners_vnl", "write_corners_vnl"]

DETECTORS = ("auto", "mrgingham", "opencv")
MRGINGHAM = "/usr/bin/mrgingham"
_BATCH = 200  # image paths per mrgingham call (keeps the command line short)


class _Progress:
    def __init__(self, total: int, what: str, enabled: bool):
        self.total, self.what, self.enabled = total, what, enabled
        self.done, self.found, self.t0, self.last = 0, 0, time.perf_counter(), 0.0

    def step(self, found: bool):
        self.done += 1
        self.found += bool(found)
        now = time.perf_counter()
        if self.enabled and (now - self.last > 5.0 or self.done == self.total):
            self.last = now
            print(
                f"[calibrate] {self.what}: {self.done}/{self.total} images, board found in {self.found} "
                f"({now - self.t0:.0f} s)",
                file=sys.stderr,
                flush=True,
            )


def _run_mrgingham(paths: list[str], board: Board, jobs: int, progress: bool) -> dict:
    exe = shutil.which("mrgingham") or MRGINGHAM
    if not os.path.exists(exe):
        raise CalibrationError("mrgingham is not installed (Debian package mrgingham; scripts/setup installs it)")
    n = board.inner_cols
    pts: dict[str, list] = {p: [] for p in paths}
    prog = _Progress(len(paths), "mrgingham", progress)
    for k in range(0, len(paths), _BATCH):
        batch = paths[k : k + _BATCH]
        # mrgingham takes globs: escape glob characters so every path matches only itself
        args = [exe, "--jobs", str(max(1, jobs)), "--gridn", str(n)] + [_glob_escape(p) for p in batch]
        proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        current, seen = None, set()
        for line in proc.stdout:
            if line.startswith("#") or not line.strip():
                continue
            f, x, y, *rest = line.split()
            if f != current and current is not None and current not in seen:
                seen.add(current)
                prog.step(bool(pts.get(current)))
            current = f
            if x == "-":
                continue
            lv = rest[0] if rest else "0"
            pts.setdefault(f, []).append((float(x), float(y), -1.0 if lv == "-" else float(lv)))
        if current is not None and current not in seen:
            prog.step(bool(pts.get(current)))
        err = proc.stderr.read()
        if proc.wait() != 0:
            raise CalibrationError(f"mrgingham failed (exit {proc.returncode}): {err.strip()[-500:]}")
    out = {}
    for p in paths:
        v = pts.get(p) or []
        out[p] = (
            np.array(v, np.float64).reshape(board.inner_rows, board.inner_cols, 3) if len(v) == board.corners else None
        )
    return out


def _glob_escape(p: str) -> str:
    import glob

    return glob.escape(p)


def normalise_order(c: np.ndarray, rows: int, cols: int) -> np.ndarray:
    """Reorder an (rows * cols, 2) grid of corners into the board convention: among the grid's symmetries
    (4, or 8 for a square board), the order seen from the printed side (x right-handed with y, i.e.
    det[d_i, d_j] > 0 in image coordinates) whose row direction points most to the right."""
    g = np.asarray(c, np.float64).reshape(rows, cols, 2)
    cands = [g, g[:, ::-1], g[::-1, :], g[::-1, ::-1]]
    if rows == cols:
        cands += [x.transpose(1, 0, 2) for x in cands]
    best, best_score = None, -np.inf
    for x in cands:
        di = np.mean(x[:, -1] - x[:, 0], axis=0)
        dj = np.mean(x[-1, :] - x[0, :], axis=0)
        if di[0] * dj[1] - di[1] * dj[0] <= 0:
            continue
        score = di[0] / (np.linalg.norm(di) + 1e-12)
        if score > best_score:
            best, best_score = x, score
    return best.reshape(rows * cols, 2)


def _opencv_one(path: str, board: Board):
    img = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise CalibrationError(f"cannot read image {path}")
    flags = cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY | cv2.CALIB_CB_NORMALIZE_IMAGE
    ok, c = cv2.findChessboardCornersSB(img, (board.inner_cols, board.inner_rows), flags=flags)
    if not ok or c is None or len(c) != board.corners:
        return None
    xy = normalise_order(c.reshape(-1, 2), board.inner_rows, board.inner_cols)
    out = np.zeros((board.inner_rows, board.inner_cols, 3))
    out[..., :2] = xy.reshape(board.inner_rows, board.inner_cols, 2)
    return out


def _run_opencv(paths: list[str], board: Board, jobs: int, progress: bool) -> dict:
    prog = _Progress(len(paths), "opencv findChessboardCornersSB", progress)
    out = {}
    with ThreadPoolExecutor(max_workers=max(1, jobs)) as ex:
        for p, r in zip(paths, ex.map(lambda q: _opencv_one(q, board), paths), strict=True):
            out[p] = r
            prog.step(r is not None)
    return out


def detect_corners(paths: list[str], board: Board, detector: str = "auto", jobs: int = 2, progress: bool = True):
    """Detect the board in every image (module docstring). Returns ``(corners, detector used)``."""
    if detector not in DETECTORS:
        raise CalibrationError(f"detector must be one of {', '.join(DETECTORS)}, got {detector!r}")
    if detector == "auto":
        detector = "mrgingham" if board.inner_cols == board.inner_rows else "opencv"
    if detector == "mrgingham":
        if board.inner_cols != board.inner_rows:
            raise CalibrationError(
                f"mrgingham finds square boards only (N x N inner corners); the board is {board.describe()}: "
                "use --detector opencv"
            )
        return _run_mrgingham(paths, board, jobs, progress), detector
    return _run_opencv(paths, board, jobs, progress), detector


def write_corners_vnl(path, corners: dict) -> None:
    """mrcal's corners cache (``# filename x y level``), atomically."""
    lines = ["# filename x y level"]
    for p, c in corners.items():
        if c is None:
            lines.append(f"{p} - - -")
            continue
        for x, y, lv in c.reshape(-1, 3):
            lines.append(f"{p} {float(x)!r} {float(y)!r} {'-' if lv < 0 else int(lv)}")
    atomic_write_bytes(path, ("\n".join(lines) + "\n").encode("utf-8"))


def read_corners_vnl(path, board: Board) -> dict:
    """Read a corners cache; an image with a different number of corners than the board is an error."""
    pts: dict[str, list] = {}
    try:
        fh = open(path, encoding="utf-8")
    except OSError as e:
        raise CalibrationError(f"{path}: cannot read the corners file: {e}") from None
    with fh:
        for ln, line in enumerate(fh, 1):
            if line.startswith("#") or not line.strip():
                continue
            f = line.split()
            if len(f) < 3:
                raise CalibrationError(f"{path}:{ln}: expected 'filename x y [level]'")
            lst = pts.setdefault(f[0], [])
            if f[1] == "-":
                continue
            lv = f[3] if len(f) > 3 else "0"
            lst.append((float(f[1]), float(f[2]), -1.0 if lv == "-" else float(lv)))
    out = {}
    for p, v in pts.items():
        if not v:
            out[p] = None
        elif len(v) != board.corners:
            raise CalibrationError(f"{path}: {p} has {len(v)} corners, the board ({board.describe()}) {board.corners}")
        else:
            out[p] = np.array(v).reshape(board.inner_rows, board.inner_cols, 3)
    return out
