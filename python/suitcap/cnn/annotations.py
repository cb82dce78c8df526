"""Human annotations of real images for CNN training: the ``suitcap.annotation`` format and importers.

The CNNs (CornerdetNet, RejectorNet, RecogNet) train from the studio's exact truth and from
images annotated by hand (paper §4, appendix B.1: every suit corner clicked with sub-pixel
accuracy, then the white code squares connected into quads, clockwise from the upright code's
top-left, with their two-letter code). This module holds

* the format, ``suitcap.annotation`` v1, one JSON per image (docs/annotation-format.md):
  ``read`` / ``write`` (atomic) / ``validate``, with errors naming the file and the field;
* ``from_layout`` / ``to_layout``: the authors' published quad layout (``verts``, ``indices``,
  ``codes``), whose axis, vertex-order and pixel-centre conventions are options;
* ``from_studio`` / ``export_studio``: the studio's truth as annotations, so a real and a
  synthetic image go through the same training code;
* ``corner_targets`` / ``load_annotated_images``: the trainers' view, the same
  ``suitcap.cnn.data.ImageSample`` objects as ``data.load_capture``, with a truth dict in the
  studio's truth image format for the scorer (``suitcap.eval.eval_image``) and
  ``suitcap.cnn.quaddata.image_samples``.

Pixels: (0, 0) is the centre of the top-left pixel, x right, y down (docs/conventions.md).

Command line: ``python -m suitcap.cnn.annotations check | import-layout | export-studio |
to-layout`` (``--help`` for each).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import sys
import tempfile
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from ..synth.cameramodel import atomic_write_bytes
from . import data

FORMAT = "suitcap.annotation"
VERSION = 1
# The suits' alphabet (suitcap.studio.suitgen.ALPHABET; not imported: the studio pulls in torch).
DEFAULT_ALPHABET = "1234567ABCDEFGJKLMPQRTUVY"
# The image covers [-0.5, W - 0.5] x [-0.5, H - 0.5]; a point may lie this far beyond that edge
# (a click on the border pixel, or a 0.5 px pixel-centre convention mismatch of an import).
EDGE_TOLERANCE_PX = 0.5
CORNER_STATES = ("visible", "ambiguous")
ORDERS = ("auto", "clockwise", "counterclockwise")

_TOP_KEYS = ("format", "version", "image", "width", "height", "suit", "corners", "quads", "ignore")
_TOP_KEYS += ("annotator", "notes", "origin")
_CORNER_KEYS = ("xy", "id", "state")
_QUAD_KEYS = ("corners", "code")


class AnnotationError(ValueError):
    """A malformed annotation or layout: the message names the file and the field."""


def _err(where, fld: str, msg: str) -> AnnotationError:
    return AnnotationError(f"{where}: {fld}: {msg}")


@dataclass
class Annotation:
    """One annotated image (pixel-centre convention, y down).

    ``quads[m]`` indexes ``corners`` clockwise (y down) from the top-left of the upright code
    ``codes[m]`` (the paper's i_q = 1..4, suit.json's ``codes[].corners`` order).
    """

    image_path: Path  # absolute (the JSON stores it relative to the JSON file)
    width: int
    height: int
    corners: np.ndarray  # (N, 2) float64
    ids: np.ndarray  # (N,) int64 suit corner ids, -1 = unknown
    ambiguous: np.ndarray  # (N,) bool: state "ambiguous" (no loss) instead of "visible"
    quads: np.ndarray  # (M, 4) int64 indices into corners
    codes: list[str]  # (M,) two-letter codes
    ignore: np.ndarray  # (K, 2) float64 real X-junctions that are not suit corners
    suit_path: Path | None = None  # absolute path of the suit.json, if known
    annotator: str = ""
    notes: str = ""
    origin: dict | None = None  # free-form provenance, e.g. {"capture", "camera", "frame"}
    path: Path | None = None  # the JSON file this was read from

    @property
    def state(self) -> np.ndarray:
        """(N,) str: "visible" | "ambiguous"."""
        return np.where(self.ambiguous, "ambiguous", "visible")


# ----------------------------------------------------------------------------- field checks


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_num(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _point(v, where, fld: str) -> tuple[float, float]:
    if not isinstance(v, (list, tuple)) or len(v) != 2 or not all(_is_num(c) for c in v):
        raise _err(where, fld, f"expected [x, y] (two numbers), got {json.dumps(v)}")
    x, y = float(v[0]), float(v[1])
    if not (math.isfinite(x) and math.isfinite(y)):
        raise _err(where, fld, f"coordinates must be finite, got [{x}, {y}]")
    return x, y


def _in_image(x: float, y: float, w: int, h: int, where, fld: str, how: str = "") -> None:
    t = EDGE_TOLERANCE_PX
    if not (-0.5 - t <= x <= w - 0.5 + t and -0.5 - t <= y <= h - 0.5 + t):
        raise _err(
            where,
            fld,
            f"[{x:g}, {y:g}]{how} lies outside the {w}x{h} image "
            f"(allowed {-0.5 - t:g} <= x <= {w - 0.5 + t:g}, {-0.5 - t:g} <= y <= {h - 0.5 + t:g}: "
            f"pixel centres, {t:g} px beyond the image edge)",
        )


def _list(v, where, fld: str) -> list:
    if not isinstance(v, list):
        raise _err(where, fld, f"expected a list, got {json.dumps(v)[:60]}")
    return v


def _quad_turns(p: np.ndarray) -> tuple[np.ndarray, float]:
    """Cross products of consecutive edges (> 0: a clockwise turn with y down) and the shoelace area."""
    e = np.roll(p, -1, axis=0) - p
    en = np.roll(e, -1, axis=0)
    cross = e[:, 0] * en[:, 1] - e[:, 1] * en[:, 0]
    q = np.roll(p, -1, axis=0)
    area = 0.5 * float(np.sum(p[:, 0] * q[:, 1] - q[:, 0] * p[:, 1]))
    return cross, area


def _quad_orientation(p: np.ndarray) -> str:
    """Convex and clockwise with y down: "cw"; convex counter-clockwise: "ccw"; else "bad"."""
    cross, _ = _quad_turns(p)
    if np.all(cross > 0):
        return "cw"
    if np.all(cross < 0):
        return "ccw"
    return "bad"


def _quad_geometry_error(p: np.ndarray) -> str | None:
    cross, area = _quad_turns(p)
    o = _quad_orientation(p)
    if o == "cw":
        return None
    if o == "ccw":
        return (
            f"counter-clockwise (signed area {area:.1f} px^2 with y down); corners must run clockwise "
            "from the code's top-left"
        )
    if np.any(cross == 0):
        return "degenerate (three corners on a line or two at the same point)"
    return "not convex (or self-intersecting)"


def _check_code(code, alphabet: str | None, where, fld: str) -> str:
    if not isinstance(code, str) or len(code) != 2:
        raise _err(where, fld, f"expected a code of exactly two characters, got {json.dumps(code)}")
    if alphabet is not None:
        bad = [c for c in code if c not in alphabet]
        if bad:
            raise _err(where, fld, f"code {code!r}: character {bad[0]!r} is not in the suit alphabet {alphabet!r}")
    return code


@dataclass
class _Suit:
    path: Path
    alphabet: str
    num_corners: int
    code_corners: dict = field(default_factory=dict)  # code -> [4 ids]


_SUIT_CACHE: dict = {}


def _load_suit(path: Path, where, fld: str = "suit") -> _Suit:
    path = Path(path)
    if not path.is_file():
        raise _err(where, fld, f"suit file {path} does not exist")
    key = (os.path.abspath(path), path.stat().st_mtime_ns)
    if key in _SUIT_CACHE:
        return _SUIT_CACHE[key]
    try:
        s = json.loads(path.read_text())
        alphabet = s["alphabet"]
        num = int(s["num_corners"])
        cc = {c["code"]: [int(i) for i in c["corners"]] for c in s["codes"]}
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise _err(where, fld, f"cannot read the suit file {path}: {e}") from None
    suit = _Suit(path, str(alphabet), num, cc)
    _SUIT_CACHE[key] = suit
    return suit


def _image_size(path: Path, where, fld: str = "image") -> tuple[int, int]:
    """(width, height) of an image file; errors name it."""
    if not Path(path).is_file():
        raise _err(where, fld, f"image file {path} does not exist")
    img = cv2.imread(os.fspath(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise _err(where, fld, f"cannot read the image file {path}")
    return int(img.shape[1]), int(img.shape[0])


# ----------------------------------------------------------------------------- dict <-> Annotation


def _from_dict(
    d, where, base: Path, *, alphabet: str | None, suit: Path | None, check_image: bool, path: Path | None = None
) -> Annotation:
    """Validate a parsed annotation JSON and build the Annotation (paths relative to ``base``)."""
    if not isinstance(d, dict):
        raise AnnotationError(f"{where}: expected a JSON object at the top level")
    for k in d:
        if k not in _TOP_KEYS:
            raise _err(where, k, f"unknown field (known: {', '.join(_TOP_KEYS)})")
    for k in ("format", "version", "image", "width", "height", "corners"):
        if k not in d:
            raise _err(where, k, "missing")
    if d["format"] != FORMAT:
        raise _err(where, "format", f"expected {json.dumps(FORMAT)}, got {json.dumps(d['format'])}")
    if not _is_int(d["version"]) or d["version"] != VERSION:
        raise _err(where, "version", f"expected {VERSION}, got {json.dumps(d['version'])}")
    if not isinstance(d["image"], str) or not d["image"]:
        raise _err(where, "image", f"expected a path (string), got {json.dumps(d['image'])}")
    w, h = d["width"], d["height"]
    for k, v in (("width", w), ("height", h)):
        if not _is_int(v) or v <= 0:
            raise _err(where, k, f"expected a positive integer, got {json.dumps(v)}")
    for k in ("annotator", "notes"):
        if k in d and not isinstance(d[k], str):
            raise _err(where, k, f"expected a string, got {json.dumps(d[k])}")
    if d.get("origin") is not None and not isinstance(d["origin"], dict):
        raise _err(where, "origin", f"expected an object, got {json.dumps(d['origin'])}")
    suit_path = None
    if d.get("suit") is not None:
        if not isinstance(d["suit"], str) or not d["suit"]:
            raise _err(where, "suit", f"expected a path (string) or null, got {json.dumps(d['suit'])}")
        suit_path = Path(os.path.normpath(base / d["suit"]))
    s = None
    if suit is not None:
        s = _load_suit(Path(suit), where, "suit (given)")
    elif suit_path is not None:
        s = _load_suit(suit_path, where)
    if s is not None:
        alphabet = s.alphabet

    corners = _list(d["corners"], where, "corners")
    n = len(corners)
    xy = np.zeros((n, 2), np.float64)
    ids = np.full(n, -1, np.int64)
    amb = np.zeros(n, bool)
    seen_id: dict[int, int] = {}
    for k, c in enumerate(corners):
        f = f"corners[{k}]"
        if not isinstance(c, dict):
            raise _err(where, f, f'expected an object {{"xy": [x, y], "id": ..., "state": ...}}, got {json.dumps(c)}')
        for key in c:
            if key not in _CORNER_KEYS:
                raise _err(where, f"{f}.{key}", f"unknown field (known: {', '.join(_CORNER_KEYS)})")
        if "xy" not in c:
            raise _err(where, f"{f}.xy", "missing")
        xy[k] = _point(c["xy"], where, f"{f}.xy")
        _in_image(*xy[k], w, h, where, f"{f}.xy")
        cid = c.get("id")
        if cid is not None:
            if not _is_int(cid) or cid < 0:
                raise _err(where, f"{f}.id", f"expected a suit corner id (integer >= 0) or null, got {json.dumps(cid)}")
            if s is not None and cid >= s.num_corners:
                raise _err(where, f"{f}.id", f"id {cid} out of range ({s.num_corners} corners in {s.path})")
            if cid in seen_id:
                raise _err(where, f"{f}.id", f"id {cid} is also corners[{seen_id[cid]}]")
            seen_id[cid] = k
            ids[k] = cid
        st = c.get("state", "visible")
        if st not in CORNER_STATES:
            raise _err(where, f"{f}.state", f'expected "visible" or "ambiguous", got {json.dumps(st)}')
        amb[k] = st == "ambiguous"

    quads = _list(d.get("quads", []), where, "quads")
    qa = np.zeros((len(quads), 4), np.int64)
    codes: list[str] = []
    seen_code: dict[str, int] = {}
    for m, q in enumerate(quads):
        f = f"quads[{m}]"
        if not isinstance(q, dict):
            raise _err(
                where, f, f'expected an object {{"corners": [i0, i1, i2, i3], "code": "2L"}}, got {json.dumps(q)}'
            )
        for key in q:
            if key not in _QUAD_KEYS:
                raise _err(where, f"{f}.{key}", f"unknown field (known: {', '.join(_QUAD_KEYS)})")
        for key in _QUAD_KEYS:
            if key not in q:
                raise _err(where, f"{f}.{key}", "missing")
        qc = q["corners"]
        if not isinstance(qc, list) or len(qc) != 4:
            raise _err(where, f"{f}.corners", f"expected 4 corner indices, got {json.dumps(qc)}")
        for i, v in enumerate(qc):
            if not _is_int(v):
                raise _err(where, f"{f}.corners[{i}]", f"expected an integer index, got {json.dumps(v)}")
            if not 0 <= v < n:
                raise _err(where, f"{f}.corners[{i}]", f"index {v} out of range ({n} corners)")
        dup = [v for v, cnt in Counter(qc).items() if cnt > 1]
        if dup:
            raise _err(where, f"{f}.corners", f"corner index {dup[0]} appears more than once in {qc}")
        qa[m] = qc
        code = _check_code(q["code"], alphabet, where, f"{f}.code")
        if code in seen_code:
            raise _err(
                where, f"{f}.code", f"code {code!r} is also quads[{seen_code[code]}] (codes are unique in a suit)"
            )
        seen_code[code] = m
        codes.append(code)
        g = _quad_geometry_error(xy[qa[m]])
        if g:
            raise _err(where, f, f"corners {qc}: {g}")
        if s is not None:
            if code not in s.code_corners:
                raise _err(where, f"{f}.code", f"code {code!r} is not in the suit {s.path}")
            qids = [int(ids[i]) for i in qc]
            if -1 not in qids and qids != s.code_corners[code]:
                raise _err(
                    where,
                    f,
                    f"corner ids {qids} do not match code {code!r}'s corners {s.code_corners[code]} in {s.path} "
                    "(clockwise from the code's top-left)",
                )

    ignore = _list(d.get("ignore", []), where, "ignore")
    ig = np.zeros((len(ignore), 2), np.float64)
    for k, v in enumerate(ignore):
        ig[k] = _point(v, where, f"ignore[{k}]")
        _in_image(*ig[k], w, h, where, f"ignore[{k}]")

    image_path = Path(os.path.normpath(base / d["image"]))
    if check_image:
        iw, ih = _image_size(image_path, where)
        if (iw, ih) != (w, h):
            raise _err(where, "width/height", f"{w}x{h}, but the image file {image_path} is {iw}x{ih}")
    return Annotation(
        image_path=image_path,
        width=int(w),
        height=int(h),
        corners=xy,
        ids=ids,
        ambiguous=amb,
        quads=qa,
        codes=codes,
        ignore=ig,
        suit_path=suit_path,
        annotator=d.get("annotator", ""),
        notes=d.get("notes", ""),
        origin=d.get("origin"),
        path=path,
    )


def _rel(p: Path, base: Path) -> str:
    return Path(os.path.relpath(os.path.abspath(p), os.path.abspath(base))).as_posix()


def to_dict(ann: Annotation, base: Path) -> dict:
    """The JSON object of an annotation whose file lies in folder ``base`` (paths made relative)."""
    d: dict = {
        "format": FORMAT,
        "version": VERSION,
        "image": _rel(ann.image_path, base),
        "width": int(ann.width),
        "height": int(ann.height),
    }
    if ann.suit_path is not None:
        d["suit"] = _rel(ann.suit_path, base)
    corners = np.asarray(ann.corners, np.float64).reshape(-1, 2)
    ids = np.asarray(ann.ids, np.int64).reshape(-1)
    amb = np.asarray(ann.ambiguous, bool).reshape(-1)
    if not (len(corners) == len(ids) == len(amb)):
        raise AnnotationError(
            f"{ann.path or '<annotation>'}: corners, ids and ambiguous differ in length "
            f"({len(corners)}, {len(ids)}, {len(amb)})"
        )
    d["corners"] = [
        {"xy": [float(x), float(y)], "id": None if i < 0 else int(i), "state": "ambiguous" if a else "visible"}
        for (x, y), i, a in zip(corners.tolist(), ids.tolist(), amb.tolist(), strict=True)
    ]
    quads = np.asarray(ann.quads, np.int64).reshape(-1, 4)
    if len(quads) != len(ann.codes):
        raise AnnotationError(f"{ann.path or '<annotation>'}: {len(quads)} quads but {len(ann.codes)} codes")
    d["quads"] = [{"corners": [int(v) for v in q], "code": c} for q, c in zip(quads.tolist(), ann.codes, strict=True)]
    d["ignore"] = [[float(x), float(y)] for x, y in np.asarray(ann.ignore, np.float64).reshape(-1, 2).tolist()]
    if ann.annotator:
        d["annotator"] = ann.annotator
    if ann.notes:
        d["notes"] = ann.notes
    if ann.origin is not None:
        d["origin"] = ann.origin
    return d


def _dumps(d: dict) -> str:
    """JSON with one corner / quad / point per line (diff- and hand-editing friendly)."""
    lines = []
    for k, v in d.items():
        if isinstance(v, list) and v:
            items = ",\n".join("  " + json.dumps(x) for x in v)
            lines.append(f" {json.dumps(k)}: [\n{items}\n ]")
        else:
            lines.append(f" {json.dumps(k)}: {json.dumps(v)}")
    return "{\n" + ",\n".join(lines) + "\n}\n"


def read(path, *, alphabet: str | None = DEFAULT_ALPHABET, suit=None, check_image: bool = True) -> Annotation:
    """Read and validate one annotation JSON.

    alphabet: code characters allowed (None: any); replaced by the suit's alphabet when the file
    names a suit or ``suit`` (a suit.json path, overriding the file's) is given — then corner ids
    must be < num_corners, codes must be the suit's, and a quad whose four ids are known must
    list exactly that code's corners. check_image: the image must exist, be readable and have
    the annotated width and height.
    """
    path = Path(path)
    try:
        d = json.loads(path.read_text())
    except OSError as e:
        raise AnnotationError(f"{path}: cannot read: {e.strerror or e}") from None
    except ValueError as e:
        raise AnnotationError(f"{path}: not valid JSON: {e}") from None
    return _from_dict(d, path, path.parent, alphabet=alphabet, suit=suit, check_image=check_image, path=path)


def validate(ann: Annotation, *, alphabet: str | None = DEFAULT_ALPHABET, suit=None, check_image=False, where=None):
    """Raise AnnotationError unless ``ann`` would be read back as is (the checks of ``read``)."""
    base = Path(ann.path).parent if ann.path is not None else Path.cwd()
    where = where or ann.path or "<annotation>"
    _from_dict(to_dict(ann, base), where, base, alphabet=alphabet, suit=suit, check_image=check_image)


def write(ann: Annotation, path, *, alphabet: str | None = DEFAULT_ALPHABET, check_image: bool = False) -> None:
    """Validate and write atomically (temp file in the same folder + os.replace)."""
    path = Path(path)
    d = to_dict(ann, path.parent)
    _from_dict(d, path, path.parent, alphabet=alphabet, suit=None, check_image=check_image)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(path, _dumps(d).encode("utf-8"))


def _write_json(path: Path, obj: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(path, (json.dumps(obj, indent=1) + "\n").encode("utf-8"))


# ----------------------------------------------------------------------------- the authors' layout


def from_layout(
    layout_path,
    image_path,
    *,
    order: str = "auto",
    y_up: bool = False,
    offset: float = 0.0,
    alphabet: str | None = DEFAULT_ALPHABET,
    suit=None,
    report: dict | None = None,
) -> Annotation:
    """The authors' quad layout JSON (``verts`` [[x, y]...], ``indices`` [[4 vertex indices]...],
    ``codes`` [one string per quad], optional ``flags``) as an Annotation of ``image_path``.

    Their conventions are not documented, so they are options, applied in this order:
    ``offset`` (px) is added to x and y in the layout's own axes (−0.5 converts a pixel-corner
    origin, where the top-left pixel's centre is (0.5, 0.5), to ours); ``y_up`` flips
    y ← (H − 1) − y; then each quad's turning direction is measured (shoelace area, y down):
    order="clockwise" requires every quad clockwise, "counterclockwise" reverses every quad
    keeping its first vertex first ([v0, v3, v2, v1]), "auto" reverses only the
    counter-clockwise ones (the first vertex is kept as the code's top-left). Codes are
    upper-cased (the authors' reader does the same). Every vertex becomes a visible corner with
    id −1. What was done is stored in ``notes`` and, if given, the ``report`` dict.
    Errors name the layout file and its field (``verts[3]``, ``indices[12]``, ``codes[5]``).
    """
    if order not in ORDERS:
        raise ValueError(f"order must be one of {', '.join(ORDERS)}, got {order!r}")
    layout_path, image_path = Path(layout_path), Path(image_path)
    where = layout_path
    try:
        d = json.loads(layout_path.read_text())
    except OSError as e:
        raise AnnotationError(f"{where}: cannot read: {e.strerror or e}") from None
    except ValueError as e:
        raise AnnotationError(f"{where}: not valid JSON: {e}") from None
    if not isinstance(d, dict):
        raise AnnotationError(f"{where}: expected a JSON object at the top level")
    for k in ("verts", "indices", "codes"):
        if k not in d:
            raise _err(where, k, "missing")
    verts = _list(d["verts"], where, "verts")
    indices = _list(d["indices"], where, "indices")
    codes_in = _list(d["codes"], where, "codes")
    if len(codes_in) != len(indices):
        raise _err(where, "codes", f"{len(codes_in)} codes for {len(indices)} quads in 'indices'")
    flags = d.get("flags")
    if flags is not None:
        flags = _list(flags, where, "flags")
        if flags and len(flags) != len(indices):
            raise _err(where, "flags", f"{len(flags)} flags for {len(indices)} quads in 'indices'")
    s = _load_suit(Path(suit), where, "suit (given)") if suit is not None else None
    if s is not None:
        alphabet = s.alphabet
    w, h = _image_size(image_path, where, "image (given)")

    how = f" (after offset {offset:g}{', y flipped' if y_up else ''})"
    xy = np.zeros((len(verts), 2), np.float64)
    for k, v in enumerate(verts):
        x, y = _point(v, where, f"verts[{k}]")
        x, y = x + offset, y + offset
        if y_up:
            y = (h - 1) - y
        _in_image(x, y, w, h, where, f"verts[{k}]", how)
        xy[k] = x, y

    quads = np.zeros((len(indices), 4), np.int64)
    reversed_quads: list[int] = []
    upper = 0
    codes: list[str] = []
    seen: dict[str, int] = {}
    for m, q in enumerate(indices):
        f = f"indices[{m}]"
        if not isinstance(q, list) or len(q) != 4 or not all(_is_int(v) for v in q):
            raise _err(where, f, f"expected 4 vertex indices, got {json.dumps(q)}")
        for v in q:
            if not 0 <= v < len(verts):
                raise _err(where, f, f"vertex index {v} out of range ({len(verts)} verts)")
        if len(set(q)) != 4:
            raise _err(where, f, f"a vertex appears more than once in {q}")
        c = codes_in[m]
        if isinstance(c, str) and c != c.upper():
            upper += 1
            c = c.upper()
        codes.append(_check_code(c, alphabet, where, f"codes[{m}]"))
        if s is not None and c not in s.code_corners:
            raise _err(where, f"codes[{m}]", f"code {c!r} is not in the suit {s.path}")
        if c in seen:
            raise _err(where, f"codes[{m}]", f"code {c!r} is also codes[{seen[c]}] (codes are unique in a suit)")
        seen[c] = m
        o = _quad_orientation(xy[q])
        if o == "bad":
            raise _err(where, f, f"vertices {q}: {_quad_geometry_error(xy[q])}{how}")
        if (o == "ccw" and order == "clockwise") or (o == "cw" and order == "counterclockwise"):
            turn = "counter-clockwise" if o == "ccw" else "clockwise"
            raise _err(where, f, f"vertices {q} run {turn} (y down){how}, but order={order!r}")
        if o == "ccw":
            q = [q[0], q[3], q[2], q[1]]
            reversed_quads.append(m)
        quads[m] = q

    rep = {
        "layout": str(layout_path),
        "image": str(image_path),
        "verts": len(verts),
        "quads": len(indices),
        "order": order,
        "y_up": bool(y_up),
        "offset": float(offset),
        "reversed": reversed_quads,
        "codes_uppercased": upper,
        "flags": dict(Counter(map(str, flags or []))),
    }
    if report is not None:
        report.update(rep)
    note = (
        f"imported from {layout_path.name} (suitcap.cnn.annotations.from_layout): offset {offset:g} px, "
        f"y_up {bool(y_up)}, order {order}; {len(reversed_quads)} of {len(indices)} quads were counter-clockwise "
        f"and reversed keeping their first vertex"
    )
    if reversed_quads:
        note += f" (indices {reversed_quads})"
    if upper:
        note += f"; {upper} codes upper-cased"
    if rep["flags"]:
        note += f"; layout flags (not imported): {rep['flags']}"
    ann = Annotation(
        image_path=Path(os.path.abspath(image_path)),
        width=w,
        height=h,
        corners=xy,
        ids=np.full(len(xy), -1, np.int64),
        ambiguous=np.zeros(len(xy), bool),
        quads=quads,
        codes=codes,
        ignore=np.zeros((0, 2)),
        suit_path=Path(os.path.abspath(suit)) if suit is not None else None,
        notes=note,
        origin={"layout": str(layout_path)},
    )
    validate(ann, alphabet=alphabet, where=layout_path)  # the layout checks above cover it; belt and braces
    return ann


def to_layout(ann: Annotation, *, y_up: bool = False, offset: float = 0.0) -> dict:
    """The authors' layout of an annotation (the inverse of ``from_layout`` with the same options).

    Only what the layout holds survives: vertices, quads and codes (ids, states and ignore
    points are dropped); quads are written clockwise from the code's top-left.
    """
    xy = np.asarray(ann.corners, np.float64).reshape(-1, 2).copy()
    if y_up:
        xy[:, 1] = (ann.height - 1) - xy[:, 1]
    xy -= offset
    return {
        "verts": xy.tolist(),
        "indices": np.asarray(ann.quads, np.int64).reshape(-1, 4).tolist(),
        "codes": list(ann.codes),
    }


# ----------------------------------------------------------------------------- the studio's truth


def _capture_json(cap: Path) -> dict:
    p = cap / "capture.json"
    try:
        return json.loads(p.read_text())
    except OSError as e:
        raise AnnotationError(f"{p}: cannot read (not a complete capture folder?): {e.strerror or e}") from None
    except ValueError as e:
        raise AnnotationError(f"{p}: not valid JSON: {e}") from None


def _corner_state(c: dict) -> str:
    return c.get("state") or ("visible" if c.get("visible") else "hidden")


def _square_state(s: dict) -> str:
    return s.get("state") or ("visible" if s.get("fully_visible") else "hidden")


def from_studio(capture_dir, camera: str, frame: int, *, _cap: dict | None = None) -> Annotation:
    """One image of a studio (or patch) capture as an Annotation.

    Corners: the truth's ``visible`` and ``ambiguous`` corners with their ids (hidden ones are
    not annotated); quads: the squares whose state is ``visible`` (all four corners visible;
    ``ambiguous`` and ``hidden`` squares are dropped); ignore: ``ignore_xy``.
    """
    cap = Path(capture_dir)
    c = _cap if _cap is not None else _capture_json(cap)
    digits = c.get("frame_digits", 6)
    image = cap / c["image_pattern"].format(camera=camera, frame=f"{int(frame):0{digits}d}")
    tpath = cap / "truth" / "images" / camera / f"{int(frame):06d}.json"
    try:
        t = json.loads(tpath.read_text())
    except OSError as e:
        raise AnnotationError(f"{tpath}: cannot read: {e.strerror or e}") from None
    index: dict[int, int] = {}
    xy, ids, amb = [], [], []
    for tc in t["corners"]:
        st = _corner_state(tc)
        if st not in CORNER_STATES:
            continue
        index[int(tc["id"])] = len(xy)
        xy.append(tc["xy"])
        ids.append(int(tc["id"]))
        amb.append(st == "ambiguous")
    quads, codes = [], []
    for m, s in enumerate(t["squares"]):
        if _square_state(s) != "visible" or not s.get("code"):
            continue
        if not all(int(i) in index for i in s["corners"]):
            raise _err(tpath, f"squares[{m}]", "a visible square has a corner that is not visible")
        quads.append([index[int(i)] for i in s["corners"]])
        codes.append(s["code"])
    suit = cap / "suit.json"
    return Annotation(
        image_path=Path(os.path.abspath(image)),
        width=int(t["width"]),
        height=int(t["height"]),
        corners=np.array(xy, np.float64).reshape(-1, 2),
        ids=np.array(ids, np.int64),
        ambiguous=np.array(amb, bool),
        quads=np.array(quads, np.int64).reshape(-1, 4),
        codes=codes,
        ignore=np.array(t.get("ignore_xy", []), np.float64).reshape(-1, 2),
        suit_path=Path(os.path.abspath(suit)) if suit.is_file() else None,
        annotator=c.get("generator", "suitcap.studio"),
        notes=f"exported from the studio truth {tpath.relative_to(cap).as_posix()} (suitcap.cnn.annotations)",
        origin={"capture": cap.name, "camera": camera, "frame": int(frame), "seed": c.get("seed")},
    )


def export_studio(capture_dir, out_dir, *, force: bool = False) -> list[Path]:
    """One annotation per image of a capture: ``out_dir/<camera>/<frame:06d>.json``.

    Images and suit are referenced by relative paths, so the annotation folder and the capture
    can be moved together. The whole export is written into a temporary sibling folder first and
    moved into place at the end, so a failure leaves no half-written output. A non-empty
    ``out_dir`` is refused unless ``force`` (then only the camera folders it writes are replaced).
    """
    cap, out = Path(capture_dir), Path(out_dir)
    c = _capture_json(cap)
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"output {out} exists and is not a folder")
    if out.is_dir() and any(out.iterdir()) and not force:
        raise FileExistsError(f"output folder {out} is not empty (use --force)")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-", dir=out.parent))
    written = []
    try:
        for cam in c["cameras"]:
            for f in c["frames"]:
                ann = from_studio(cap, cam, f, _cap=c)
                rel = Path(cam) / f"{int(f):06d}.json"
                # paths relative to the final location (tmp is a sibling of out: the same strings)
                d = to_dict(ann, out / cam)
                _from_dict(d, out / rel, out / cam, alphabet=None, suit=None, check_image=False)
                (tmp / cam).mkdir(exist_ok=True)
                atomic_write_bytes(tmp / rel, _dumps(d).encode("utf-8"))
                written.append(out / rel)
        if out.is_dir() and not any(out.iterdir()):
            out.rmdir()
        if not out.exists():
            os.replace(tmp, out)
        else:
            for cam in c["cameras"]:
                if (out / cam).is_dir() and not (out / cam).is_symlink():
                    shutil.rmtree(out / cam)
                elif (out / cam).exists():
                    (out / cam).unlink()
                os.replace(tmp / cam, out / cam)
            shutil.rmtree(tmp)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return written


# ----------------------------------------------------------------------------- for the trainers


def corner_targets(ann: Annotation) -> tuple[np.ndarray, np.ndarray]:
    """(positives (N, 2), ignored (M, 2)) as ``data.truth_targets``: visible corners + ignore points
    are positives (real X-junctions), ambiguous corners get no loss."""
    xy = np.asarray(ann.corners, np.float64).reshape(-1, 2)
    amb = np.asarray(ann.ambiguous, bool)
    pos = np.vstack([xy[~amb], np.asarray(ann.ignore, np.float64).reshape(-1, 2)])
    return pos, xy[amb].reshape(-1, 2)


def truth_ids(ann: Annotation) -> np.ndarray:
    """(N,) int64 ids for a truth dict: known ids, unknown ones (−1) numbered by their corner index
    (offset past the largest known id when some ids are known, so that no two corners share one)."""
    ids = np.asarray(ann.ids, np.int64).copy()
    known = ids >= 0
    base = int(ids[known].max()) + 1 if known.any() else 0
    ids[~known] = base + np.flatnonzero(~known)
    return ids


def to_truth(ann: Annotation) -> dict:
    """The annotation as a studio truth image dict (docs/capture-format.md), for ``suitcap.eval``
    and ``suitcap.cnn.quaddata``: corners (id, xy, state, visible), squares (code, corner ids,
    state visible), ignore_xy."""
    ids = truth_ids(ann)
    st = ann.state
    origin = ann.origin or {}
    corners = [
        {"id": int(i), "xy": [float(x), float(y)], "visible": bool(s == "visible"), "state": str(s)}
        for i, (x, y), s in zip(ids.tolist(), np.asarray(ann.corners).tolist(), st, strict=True)
    ]
    squares = [
        {"code": c, "corners": [int(ids[i]) for i in q], "fully_visible": True, "state": "visible"}
        for q, c in zip(np.asarray(ann.quads).tolist(), ann.codes, strict=True)
    ]
    return {
        "format": "suitcap.studio-image-truth",
        "version": 1,
        "camera": origin.get("camera", ann.path.stem if ann.path else ""),
        "frame": int(origin.get("frame", 0)),
        "width": int(ann.width),
        "height": int(ann.height),
        "corners": corners,
        "squares": squares,
        "ignore_xy": np.asarray(ann.ignore, np.float64).reshape(-1, 2).tolist(),
        "annotation": str(ann.path) if ann.path else None,
    }


def annotation_files(paths) -> list[Path]:
    """JSON files among paths: files as given, folders searched recursively (sorted)."""
    out = []
    for p in paths:
        p = Path(p)
        if p.is_dir():
            out.extend(sorted(p.rglob("*.json")))
        else:
            out.append(p)
    return out


def load_annotated_images(paths, *, find_unlabelled: bool = False, alphabet=DEFAULT_ALPHABET) -> list:
    """``data.ImageSample`` objects (as ``data.load_capture`` builds) from annotation files/folders.

    capture / camera / frame come from the annotation's ``origin`` when given, else the JSON's
    folder name, file stem and 0. pos / ign are ``corner_targets``; with ``find_unlabelled``
    the X-junctions no annotated point explains (``data.unlabelled_xjunctions``) get no loss
    too, as ``load_capture`` does for the studio (off by default: a human annotation lists every
    X-junction as a corner or an ignore point).
    """
    out = []
    for p in annotation_files(paths):
        ann = read(p, alphabet=alphabet, check_image=False)
        if not ann.image_path.is_file():
            raise _err(p, "image", f"image file {ann.image_path} does not exist")
        img = data.read_grey(ann.image_path)
        if img.shape != (ann.height, ann.width):
            raise _err(
                p, "width/height", f"{ann.width}x{ann.height}, but {ann.image_path} is {img.shape[1]}x{img.shape[0]}"
            )
        pos, ign = corner_targets(ann)
        if find_unlabelled:
            known = np.vstack([ann.corners, ann.ignore]).reshape(-1, 2)
            ign = np.vstack([ign, data.unlabelled_xjunctions(img, known)])
        o = ann.origin or {}
        out.append(
            data.ImageSample(
                str(o.get("capture", p.parent.name)),
                str(o.get("camera", p.stem)),
                int(o.get("frame", 0)),
                img,
                pos,
                ign,
                to_truth(ann),
            )
        )
    return out


# ----------------------------------------------------------------------------- command line


def _summary(ann: Annotation) -> str:
    n = len(ann.corners)
    na = int(np.sum(ann.ambiguous))
    nid = int(np.sum(ann.ids >= 0))
    return (
        f"{n} corners ({n - na} visible, {na} ambiguous, {nid} with ids), {len(ann.quads)} quads, "
        f"{len(ann.ignore)} ignore points, {ann.width}x{ann.height}"
    )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m suitcap.cnn.annotations", description="suitcap.annotation files (docs/annotation-format.md)"
    )
    sub = ap.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("check", help="validate annotation files (or folders of them), print counts")
    c.add_argument("files", nargs="+", metavar="FILE")
    c.add_argument("--no-image", action="store_true", help="do not open the images")
    c.add_argument("--suit", help="suit.json to check ids and codes against (default: the file's 'suit')")
    i = sub.add_parser("import-layout", help="the authors' layout JSON (verts, indices, codes) -> annotation")
    i.add_argument("--layout", required=True)
    i.add_argument("--image", required=True)
    i.add_argument("--out", required=True)
    i.add_argument("--order", choices=ORDERS, default="auto", help="vertex order within a layout quad")
    i.add_argument("--y-up", action="store_true", help="the layout's y axis points up")
    i.add_argument("--offset", type=float, default=0.0, help="px added to the layout's x and y (before --y-up)")
    i.add_argument("--suit", help="suit.json the codes belong to (stored in the annotation)")
    i.add_argument("--annotator", default="")
    e = sub.add_parser("export-studio", help="a studio capture's truth -> one annotation per image")
    e.add_argument("--capture", required=True)
    e.add_argument("--out", required=True)
    e.add_argument("--force", action="store_true", help="replace the camera folders in a non-empty --out")
    t = sub.add_parser("to-layout", help="annotation -> the authors' layout JSON")
    t.add_argument("file", metavar="A.json")
    t.add_argument("--out", required=True)
    t.add_argument("--y-up", action="store_true")
    t.add_argument("--offset", type=float, default=0.0, help="px subtracted from x and y (after --y-up)")
    a = ap.parse_args(argv)
    try:
        if a.cmd == "check":
            bad = 0
            files = annotation_files(a.files)
            if not files:
                raise AnnotationError(f"no annotation files in {' '.join(a.files)}")
            for f in files:
                try:
                    ann = read(f, suit=a.suit, check_image=not a.no_image)
                    print(f"{f}: {_summary(ann)}")
                except (AnnotationError, OSError) as err:
                    print(f"error: {err}", file=sys.stderr)
                    bad += 1
            if bad:
                print(f"{bad} of {len(files)} files are invalid", file=sys.stderr)
            return 1 if bad else 0
        if a.cmd == "import-layout":
            rep: dict = {}
            ann = from_layout(a.layout, a.image, order=a.order, y_up=a.y_up, offset=a.offset, suit=a.suit, report=rep)
            ann.annotator = a.annotator
            write(ann, a.out)
            print(
                f"{a.out}: {_summary(ann)}; reversed {len(rep['reversed'])} counter-clockwise quads"
                + (f" {rep['reversed']}" if rep["reversed"] else "")
                + (f"; {rep['codes_uppercased']} codes upper-cased" if rep["codes_uppercased"] else "")
            )
            return 0
        if a.cmd == "export-studio":
            files = export_studio(a.capture, a.out, force=a.force)
            print(f"{a.out}: {len(files)} annotations")
            return 0
        if a.cmd == "to-layout":
            ann = read(a.file, check_image=False)
            lay = to_layout(ann, y_up=a.y_up, offset=a.offset)
            _write_json(Path(a.out), lay)
            print(f"{a.out}: {len(lay['verts'])} verts, {len(lay['indices'])} quads")
            return 0
    except (AnnotationError, FileExistsError, OSError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    return 2


if __name__ == "__main__":
    sys.exit(main())
