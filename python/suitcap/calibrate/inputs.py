"""Calibration inputs: the board, and the synchronized images of every camera.

Images are given either as a folder with one sub-folder per camera (``DIR/<camera>/<frame>.<ext>``; the
file stem is the frame id) or as a pattern with ``{camera}`` and ``{frame}`` (``'cap/{camera}/{frame}.png'``,
as ``suitcap-run --images``). Images with the same frame id are simultaneous. Frame ids sort naturally
(``2`` before ``10``).
"""

from __future__ import annotations

import glob
import json
import os
import re
from dataclasses import dataclass, field

from PIL import Image

__all__ = ["Board", "CalibrationError", "ImageSet", "discover_images", "read_board"]

IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp", ".pgm", ".ppm")


class CalibrationError(ValueError):
    """Bad calibration input or an under-determined rig; the message says which camera and what to do."""


@dataclass(frozen=True)
class Board:
    """A chessboard: ``inner_cols`` x ``inner_rows`` inner corners, ``square_mm`` apart.

    Corner (i, j) (column i, row j) is at (i square_mm, j square_mm, 0) in the board frame; observations
    are row-major (index j * inner_cols + i), the order mrgingham and mrcal use.
    """

    inner_cols: int
    inner_rows: int
    square_mm: float

    def __post_init__(self):
        if int(self.inner_cols) < 2 or int(self.inner_rows) < 2:
            raise CalibrationError(f"board: need >= 2 x 2 inner corners, got {self.inner_cols} x {self.inner_rows}")
        if not (float(self.square_mm) > 0):
            raise CalibrationError(f"board: square_mm must be > 0, got {self.square_mm}")

    @property
    def corners(self) -> int:
        return int(self.inner_cols) * int(self.inner_rows)

    def describe(self) -> str:
        return f"{self.inner_cols}x{self.inner_rows} inner corners, {self.square_mm:g} mm squares"


def read_board(path) -> Board:
    """A board from a JSON file with ``inner_cols``, ``inner_rows``, ``square_mm`` (the studio's board.json)."""
    try:
        with open(path, encoding="utf-8") as fh:
            d = json.load(fh)
    except (OSError, json.JSONDecodeError) as e:
        raise CalibrationError(f"{path}: cannot read the board file: {e}") from None
    for k in ("inner_cols", "inner_rows", "square_mm"):
        if k not in d:
            raise CalibrationError(f"{path}: missing field {k!r} (expected inner_cols, inner_rows, square_mm)")
    try:
        return Board(int(d["inner_cols"]), int(d["inner_rows"]), float(d["square_mm"]))
    except (TypeError, ValueError) as e:
        raise CalibrationError(f"{path}: bad board field: {e}") from None


def _natural_key(s: str):
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", s)]


@dataclass
class ImageSet:
    """``paths[camera][frame] -> file``, cameras in the given (or sorted) order, frames naturally sorted,
    and each camera's image size (width, height)."""

    cameras: list[str]
    frames: list[str]
    paths: dict[str, dict[str, str]]
    imagersize: dict[str, tuple[int, int]] = field(default_factory=dict)

    def count(self) -> int:
        return sum(len(v) for v in self.paths.values())


def _scan_folder(root: str) -> dict[str, dict[str, str]]:
    out = {}
    for cam in sorted(os.listdir(root)):
        d = os.path.join(root, cam)
        if not os.path.isdir(d) or cam.startswith("."):
            continue
        files = {}
        for f in sorted(os.listdir(d)):
            stem, ext = os.path.splitext(f)
            if ext.lower() in IMAGE_EXTENSIONS and not f.startswith("."):
                if stem in files:
                    raise CalibrationError(f"{d}: two images for frame {stem!r} ({os.path.basename(files[stem])}, {f})")
                files[stem] = os.path.join(d, f)
        out[cam] = files
    return out


def _scan_pattern(pattern: str) -> dict[str, dict[str, str]]:
    if "{camera}" not in pattern or "{frame}" not in pattern:
        raise CalibrationError(
            f"--images {pattern!r}: not a folder, and not a pattern with {{camera}} and {{frame}} "
            "(expected DIR with DIR/<camera>/<frame>.png, or e.g. 'cap/{camera}/{frame}.png')"
        )
    g = pattern.replace("{camera}", "*").replace("{frame}", "*")
    parts = re.split(r"(\{camera\}|\{frame\})", pattern)
    rx, seen = "", set()
    for t in parts:
        if t in ("{camera}", "{frame}"):
            key = t[1:-1]
            rx += f"(?P={key})" if key in seen else f"(?P<{key}>[^/]+?)"
            seen.add(key)
        else:
            rx += re.escape(t)
    rx = re.compile("^" + rx + "$")
    out: dict[str, dict[str, str]] = {}
    for p in sorted(glob.glob(g)):
        m = rx.match(p)
        if m:
            out.setdefault(m.group("camera"), {})[m.group("frame")] = p
    return out


def discover_images(images: str, cameras: list[str] | None = None, check_sizes: bool = True) -> ImageSet:
    """Find the images of every camera (module docstring). ``cameras``: the cameras that must be there (in
    that order); others found are ignored. Errors name the camera: a camera without images, images of
    different sizes within one camera, unreadable images."""
    if os.path.isdir(images):
        paths = _scan_folder(images)
        where = f"folder {images}"
    else:
        paths = _scan_pattern(images)
        where = f"pattern {images!r}"
    if cameras:
        missing = [c for c in cameras if not paths.get(c)]
        if missing:
            raise CalibrationError(
                f"{where}: no images for camera(s) {', '.join(missing)} "
                f"(found: {', '.join(sorted(c for c in paths if paths[c])) or 'none'}); "
                "capture board images with every camera of the rig"
            )
        paths = {c: paths[c] for c in cameras}
    empty = [c for c, v in paths.items() if not v]
    if empty:
        raise CalibrationError(
            f"{where}: camera folder(s) {', '.join(empty)} hold no images ({'/'.join(IMAGE_EXTENSIONS)}); "
            "capture board images with that camera or leave it out with --cameras"
        )
    if len(paths) < 1:
        raise CalibrationError(f"{where}: no cameras found (expected DIR/<camera>/<frame>.png)")
    cams = list(paths)
    frames = sorted({f for v in paths.values() for f in v}, key=_natural_key)
    s = ImageSet(cams, frames, paths)
    if check_sizes:
        for c in cams:
            sizes: dict[tuple[int, int], str] = {}
            for f in sorted(paths[c], key=_natural_key):
                p = paths[c][f]
                try:
                    with Image.open(p) as im:
                        sz = (int(im.size[0]), int(im.size[1]))
                except OSError as e:
                    raise CalibrationError(f"camera {c}: cannot read image {p}: {e}") from None
                sizes.setdefault(sz, p)
            if len(sizes) > 1:
                desc = "; ".join(f"{w}x{h} (e.g. {p})" for (w, h), p in sizes.items())
                raise CalibrationError(
                    f"camera {c}: images of different sizes within one camera: {desc}; one camera has one "
                    "imager size: re-export its images at one resolution"
                )
            s.imagersize[c] = next(iter(sizes))
    return s
