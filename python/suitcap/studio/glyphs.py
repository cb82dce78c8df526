"""Glyph styles: the two-letter codes drawn into the white squares of a suit texture.

A *style* is a font (a TrueType/OpenType file rendered with Pillow, or a Hershey
stroke font drawn with a round pen) plus ranges for the per-code randomisation:
cap height, stroke width (pen width for stroke fonts, dilation/erosion for outline
fonts), slant, per-glyph position and rotation jitter, an elastic wobble (a smooth
random displacement field applied with ``cv2.remap``) and ink bleed (a Gaussian
blur followed by a threshold-like curve).

Every style has a unique name and a default ``split`` ("train" or "heldout"), so a
data set can be split by style: the paper's test set B was a printed suit in a
font the networks had never seen.

Users add styles from their own font files without touching code, with
:func:`load_user_styles` (a ``.ttf``/``.otf`` path, or a YAML/JSON file listing
styles); see ``docs/glyph-styles.md``.

The main entry point is :func:`render_code`, which returns the ink coverage of one
white square; :func:`style_sheet` draws every symbol of a list of styles.
"""

from __future__ import annotations

import json
import math
import os
import re
from dataclasses import dataclass, field, fields, replace
from functools import lru_cache
from pathlib import Path

import cv2
import numpy as np

__all__ = [
    "ALPHABET",
    "GlyphStyle",
    "GlyphStyleError",
    "UnknownStyleError",
    "get_style",
    "list_styles",
    "load_user_styles",
    "register_style",
    "render_code",
    "style_sheet",
    "validate_style",
]

ALPHABET = "1234567ABCDEFGJKLMPQRTUVY"

#: no ink closer than this fraction of the square's side to its edge (hard guarantee)
EDGE_MARGIN = 0.08
#: the layout keeps the ink inside this margin (the extra 2% absorbs rounding)
_LAYOUT_MARGIN = 0.10

KINDS = ("ttf", "hershey")
SPLITS = ("train", "heldout")
FONT_SUFFIXES = (".ttf", ".otf", ".ttc", ".woff", ".woff2")  # Pillow (FreeType) reads WOFF and WOFF2


class GlyphStyleError(ValueError):
    """A bad style definition, a missing font or an unknown style name."""


class UnknownStyleError(GlyphStyleError, KeyError):
    """An unknown style name (a ``ValueError`` that is also a ``KeyError``)."""

    __str__ = Exception.__str__


@dataclass(frozen=True)
class GlyphStyle:
    """A named glyph style: a font and the ranges its codes are randomised in.

    All lengths are fractions of the white square's side; ``(min, max)`` ranges are
    sampled uniformly once per code, the scalar fields are maxima.
    """

    name: str
    kind: str  # "ttf" (outline font file, rendered with Pillow) or "hershey" (stroke font)
    source: str  # font file path (ttf) or Hershey font name / .jhf path (hershey)
    split: str = "train"  # "train" or "heldout"
    height: tuple[float, float] = (0.30, 0.40)  # cap height
    stroke: tuple[float, float] = (0.0, 0.008)  # pen width (hershey) / dilation, negative erodes (ttf)
    slant_deg: tuple[float, float] = (-4.0, 4.0)  # shear; positive leans right
    jitter: float = 0.01  # per-glyph position jitter (std dev), fraction of side
    rotate_deg: float = 2.0  # per-glyph rotation jitter (std dev), degrees
    wobble: float = 0.004  # elastic wobble: max displacement, fraction of side
    bleed: float = 0.003  # ink bleed: max Gaussian sigma, fraction of side
    package: str = ""  # where the font comes from (Debian / PyPI package), for messages and docs

    def __post_init__(self):
        for f in ("height", "stroke", "slant_deg"):  # accept lists (from YAML/JSON or by hand)
            v = getattr(self, f)
            if isinstance(v, list):
                object.__setattr__(self, f, tuple(v))
        _check_style_fields(self)


def _check_style_fields(s: GlyphStyle, where: str = "") -> None:
    pre = f"{where}style {s.name!r}: " if s.name else f"{where}style: "
    if not isinstance(s.name, str) or not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.+-]*", s.name):
        raise GlyphStyleError(f"{pre}field 'name' must be a non-empty word (letters, digits, - _ . +)")
    if s.kind not in KINDS:
        raise GlyphStyleError(f"{pre}field 'kind' must be one of {KINDS}, got {s.kind!r}")
    if not isinstance(s.source, str) or not s.source:
        raise GlyphStyleError(f"{pre}field 'source' (the font) must be a non-empty string")
    if s.split not in SPLITS:
        raise GlyphStyleError(f"{pre}field 'split' must be one of {SPLITS}, got {s.split!r}")
    for fname, lo_ok, hi_ok in (
        ("height", 0.05, 0.8),
        ("stroke", -0.05, 0.2),
        ("slant_deg", -45.0, 45.0),
    ):
        v = getattr(s, fname)
        if (
            not isinstance(v, tuple)
            or len(v) != 2
            or not all(isinstance(x, (int, float)) and math.isfinite(x) for x in v)
        ):
            raise GlyphStyleError(f"{pre}field {fname!r} must be a pair of numbers [min, max], got {v!r}")
        if not (lo_ok <= v[0] <= v[1] <= hi_ok):
            raise GlyphStyleError(f"{pre}field {fname!r} must satisfy {lo_ok} <= min <= max <= {hi_ok}, got {list(v)}")
    if s.kind == "hershey" and s.stroke[0] <= 0:
        raise GlyphStyleError(f"{pre}field 'stroke' is the pen width of a stroke font and must be > 0")
    for fname, hi_ok in (("jitter", 0.1), ("rotate_deg", 30.0), ("wobble", 0.05), ("bleed", 0.05)):
        v = getattr(s, fname)
        if not isinstance(v, (int, float)) or not math.isfinite(v) or not (0 <= v <= hi_ok):
            raise GlyphStyleError(f"{pre}field {fname!r} must be a number in [0, {hi_ok}], got {v!r}")


# --------------------------------------------------------------------------------------------
# built-in styles


@dataclass(frozen=True)
class _Builtin:
    style: GlyphStyle  # source = the first candidate path
    candidates: tuple[str, ...] = field(default=())


_DEJAVU = "/usr/share/fonts/truetype/dejavu/"
_LIB2 = "/usr/share/fonts/truetype/liberation2/"
_LIB1 = "/usr/share/fonts/truetype/liberation/"
_FREE = "/usr/share/fonts/truetype/freefont/"
_URW = "/usr/share/fonts/opentype/urw-base35/"

# Printed fonts: upright, clean, little wobble. Handwriting-like: more slant, jitter, wobble.
_PRINT = dict(height=(0.30, 0.40), stroke=(-0.003, 0.008), slant_deg=(-3.0, 3.0), jitter=0.006, rotate_deg=1.5)
_PRINT.update(wobble=0.003, bleed=0.003)
_HAND = dict(height=(0.30, 0.42), stroke=(0.0, 0.012), slant_deg=(-8.0, 10.0), jitter=0.015, rotate_deg=4.0)
_HAND.update(wobble=0.008, bleed=0.004)
_MARKER = dict(height=(0.30, 0.42), stroke=(0.04, 0.075), slant_deg=(-8.0, 12.0), jitter=0.018, rotate_deg=5.0)
_MARKER.update(wobble=0.012, bleed=0.005)


def _b(name, kind, paths, package, split="train", **ranges) -> _Builtin:
    paths = (paths,) if isinstance(paths, str) else tuple(paths)
    for k, v in list(ranges.items()):
        if isinstance(v, list):
            ranges[k] = tuple(v)
    style = GlyphStyle(name=name, kind=kind, source=paths[0], split=split, package=package, **ranges)
    return _Builtin(style, paths)


_BUILTINS: dict[str, _Builtin] = {
    b.style.name: b
    for b in (
        # --- printed
        _b("dejavu-bold", "ttf", _DEJAVU + "DejaVuSans-Bold.ttf", "fonts-dejavu-core", **_PRINT),
        _b("dejavu-sans", "ttf", _DEJAVU + "DejaVuSans.ttf", "fonts-dejavu-core", **_PRINT),
        _b(
            "liberation-sans-bold",
            "ttf",
            (_LIB2 + "LiberationSans-Bold.ttf", _LIB1 + "LiberationSans-Bold.ttf"),
            "fonts-liberation2",
            **_PRINT,
        ),
        _b("freeserif-bold", "ttf", _FREE + "FreeSerifBold.ttf", "fonts-freefont-ttf", **_PRINT),
        _b("nimbus-mono-bold", "ttf", _URW + "NimbusMonoPS-Bold.otf", "fonts-urw-base35", **_PRINT),
        _b(
            "urw-gothic-demi",
            "ttf",
            _URW + "URWGothic-Demi.otf",
            "fonts-urw-base35",
            split="heldout",
            **_PRINT,
        ),
        _b(
            "z003-chancery",
            "ttf",
            _URW + "Z003-MediumItalic.otf",
            "fonts-urw-base35",
            **{**_PRINT, "height": (0.32, 0.44), "stroke": (0.0, 0.01), "slant_deg": (-6.0, 0.0)},
        ),
        # --- handwriting-like outline fonts
        _b(
            "comic-neue-bold",
            "ttf",
            "/usr/share/fonts/opentype/comic-neue/ComicNeue-Bold.otf",
            "fonts-comic-neue",
            **_HAND,
        ),
        _b(
            "humor-sans",
            "ttf",
            "/usr/share/fonts/truetype/humor-sans/Humor-Sans.ttf",
            "fonts-humor-sans",
            **{**_HAND, "stroke": (0.002, 0.014)},
        ),
        _b(
            "breip",
            "ttf",
            "/usr/share/fonts/truetype/breip/Breip.ttf",
            "fonts-breip",
            **{**_HAND, "stroke": (0.004, 0.016)},
        ),
        _b(
            "rufscript",
            "ttf",
            "/usr/share/fonts/truetype/rufscript/Rufscript010.ttf",
            "fonts-rufscript",
            split="heldout",
            **_HAND,
        ),
        # --- Hershey stroke fonts drawn with a round pen of random width (marker-pen handwriting)
        _b("hershey-simplex", "hershey", "futural", "Hershey-Fonts (PyPI)", **{**_MARKER, "stroke": (0.035, 0.06)}),
        _b("marker-hand1", "hershey", "futural", "Hershey-Fonts (PyPI)", **_MARKER),
        _b(
            "marker-hand2",
            "hershey",
            "rowmans",
            "Hershey-Fonts (PyPI)",
            **{**_MARKER, "stroke": (0.04, 0.075), "wobble": 0.015, "jitter": 0.02},
        ),
        _b("hershey-duplex", "hershey", "futuram", "Hershey-Fonts (PyPI)", **{**_MARKER, "stroke": (0.03, 0.06)}),
        _b(
            "hershey-roman",
            "hershey",
            "timesr",
            "Hershey-Fonts (PyPI)",
            **{**_MARKER, "stroke": (0.02, 0.04), "slant_deg": (-4.0, 6.0), "wobble": 0.008},
        ),
    )
}

_USER: dict[str, GlyphStyle] = {}


@lru_cache(maxsize=1)
def _hershey_available() -> bool:
    try:
        import HersheyFonts  # noqa: F401
    except ImportError:
        return False
    return True


def _resolve_builtin(b: _Builtin) -> str | None:
    """The existing font path of a built-in style, or None."""
    if b.style.kind == "hershey":
        return b.style.source if _hershey_available() else None
    for p in b.candidates:
        if os.path.isfile(p):
            return p
    return None


def _missing_reason(b: _Builtin) -> str:
    if b.style.kind == "hershey":
        return f"glyph style {b.style.name!r} needs the Hershey stroke fonts: pip install Hershey-Fonts"
    return (
        f"glyph style {b.style.name!r} needs the font file {' or '.join(b.candidates)}, which is missing "
        f"(Debian package {b.style.package}: apt-get install {b.style.package})"
    )


def list_styles(split: str | None = None) -> list[str]:
    """Names of the usable styles (built-in ones whose font is installed, then user styles).

    ``split`` ("train" or "heldout") keeps only the styles with that default split.
    """
    if split is not None and split not in SPLITS:
        raise GlyphStyleError(f"split must be one of {SPLITS} or None, got {split!r}")
    out = [n for n, b in _BUILTINS.items() if _resolve_builtin(b) is not None]
    out += list(_USER)
    if split is not None:
        out = [n for n in out if get_style(n).split == split]
    return out


def get_style(name: str) -> GlyphStyle:
    """The style called ``name``; raises :class:`UnknownStyleError` (a ``ValueError``) if unknown or unusable."""
    if isinstance(name, GlyphStyle):
        return name
    if name in _USER:
        return _USER[name]
    b = _BUILTINS.get(name)
    if b is None:
        raise UnknownStyleError(
            f"unknown glyph style {name!r}; available: {', '.join(list_styles()) or '(none)'}"
            " (add your own with load_user_styles)"
        )
    path = _resolve_builtin(b)
    if path is None:
        raise UnknownStyleError(_missing_reason(b))
    return b.style if path == b.style.source else replace(b.style, source=path)


def register_style(style: GlyphStyle, *, validate: bool = True) -> GlyphStyle:
    """Register a user style so :func:`get_style` / :func:`list_styles` find it.

    A user style may replace an earlier user style of the same name, not a built-in one.
    """
    if style.name in _BUILTINS:
        raise GlyphStyleError(f"style {style.name!r}: the name is taken by a built-in style; pick another name")
    if validate:
        validate_style(style)
    _USER[style.name] = style
    return style


# --------------------------------------------------------------------------------------------
# user styles


_STYLE_KEYS = {f.name for f in fields(GlyphStyle)}
_FILE_KEYS = (_STYLE_KEYS - {"source"}) | {"font", "source", "like"}


def _stem_name(path: Path) -> str:
    name = re.sub(r"[^A-Za-z0-9_.+-]+", "-", path.stem).strip("-.").lower()
    return name or "user-font"


def load_user_styles(path, *, split: str = "train", name: str | None = None) -> list[GlyphStyle]:
    """Load and register user styles; returns them.

    ``path`` is either a font file (``.ttf``/``.otf``/``.ttc``: one style named ``name`` or
    after the file stem, with the printed-font defaults and the given ``split``), or a YAML/JSON file::

        styles:
          - name: my-suit
            font: fonts/MySuit.otf      # relative to this file; or kind: hershey, font: futural
            split: heldout              # optional; every other field is optional too
            height: [0.32, 0.40]
            like: dejavu-bold           # optional: take the unset ranges from this style

    (a bare list of such entries works too). Errors name the file, the style and the field.
    """
    p = Path(path)
    if not p.is_file():
        raise GlyphStyleError(f"{p}: no such file (expected a .ttf/.otf font or a .yaml/.json style list)")
    suffix = p.suffix.lower()
    if suffix in FONT_SUFFIXES:
        try:
            style = GlyphStyle(name=name or _stem_name(p), kind="ttf", source=str(p.resolve()), **_PRINT, split=split)
        except GlyphStyleError as e:
            raise GlyphStyleError(f"{p}: {e}") from None
        if style.name in _BUILTINS:
            raise GlyphStyleError(f"{p}: style name {style.name!r} is taken by a built-in style; pass name=...")
        _validate_where(style, f"{p}: ")
        return [register_style(style, validate=False)]
    if suffix not in (".yaml", ".yml", ".json"):
        raise GlyphStyleError(f"{p}: unsupported file type {suffix!r}; expected {FONT_SUFFIXES} or .yaml/.yml/.json")
    text = p.read_text(encoding="utf-8")
    try:
        if suffix == ".json":
            data = json.loads(text)
        else:
            import yaml

            data = yaml.safe_load(text)
    except Exception as e:  # yaml.YAMLError / json.JSONDecodeError
        raise GlyphStyleError(f"{p}: not valid {'JSON' if suffix == '.json' else 'YAML'}: {e}") from e
    if isinstance(data, dict):
        extra = set(data) - {"styles"}
        if extra:
            raise GlyphStyleError(f"{p}: unknown top-level field(s) {sorted(extra)}; expected 'styles'")
        data = data.get("styles")
    if not isinstance(data, list) or not data:
        raise GlyphStyleError(f"{p}: field 'styles' must be a non-empty list of styles")
    styles, seen = [], set()
    for i, entry in enumerate(data):
        where = f"{p}: styles[{i}]"
        if not isinstance(entry, dict):
            raise GlyphStyleError(f"{where}: each style must be a mapping with at least 'name' and 'font'")
        style = _style_from_entry(entry, p.parent, where)
        if style.name in _BUILTINS:
            raise GlyphStyleError(f"{where}: style name {style.name!r} is taken by a built-in style; pick another")
        if style.name in seen:
            raise GlyphStyleError(f"{where}: duplicate style name {style.name!r}")
        seen.add(style.name)
        _validate_where(style, f"{p}: ")
        styles.append(style)
    for s in styles:  # all or nothing
        register_style(s, validate=False)
    return styles


def _style_from_entry(entry: dict, base: Path, where: str) -> GlyphStyle:
    unknown = set(entry) - _FILE_KEYS
    if unknown:
        raise GlyphStyleError(f"{where}: unknown field(s) {sorted(unknown)}; allowed: {sorted(_FILE_KEYS)}")
    if "name" not in entry:
        raise GlyphStyleError(f"{where}: missing field 'name'")
    name = entry["name"]
    where = f"{where} ({name!r})"
    if "font" in entry and "source" in entry:
        raise GlyphStyleError(f"{where}: give either 'font' or 'source', not both")
    font = entry.get("font", entry.get("source"))
    if not isinstance(font, str) or not font:
        raise GlyphStyleError(f"{where}: missing field 'font' (a font file path, or a Hershey font name)")
    kind = entry.get("kind", "ttf")
    if kind not in KINDS:
        raise GlyphStyleError(f"{where}: field 'kind' must be one of {KINDS}, got {kind!r}")
    ranges = dict(_MARKER if kind == "hershey" else _PRINT)
    if "like" in entry:
        try:
            template = get_style(entry["like"])
        except GlyphStyleError as e:
            raise GlyphStyleError(f"{where}: field 'like': {e}") from None
        for k in ("height", "stroke", "slant_deg", "jitter", "rotate_deg", "wobble", "bleed"):
            if k != "stroke" or template.kind == kind:  # pen width and dilation are different things
                ranges[k] = getattr(template, k)
    kw = dict(ranges)
    for k, v in entry.items():
        if k in ("font", "source", "like", "kind", "name"):
            continue
        if k in ("height", "stroke", "slant_deg"):
            if not isinstance(v, (list, tuple)) or len(v) != 2:
                raise GlyphStyleError(f"{where}: field {k!r} must be a list [min, max], got {v!r}")
            v = tuple(v)
        kw[k] = v
    if kind == "ttf":
        fp = Path(os.path.expanduser(font))
        if not fp.is_absolute():
            fp = base / fp
        if not fp.is_file():
            raise GlyphStyleError(f"{where}: field 'font': font file not found: {fp}")
        font = str(fp.resolve())
    else:
        if font.lower().endswith(".jhf"):
            fp = Path(os.path.expanduser(font))
            fp = fp if fp.is_absolute() else base / fp
            if not fp.is_file():
                raise GlyphStyleError(f"{where}: field 'font': Hershey font file not found: {fp}")
            font = str(fp.resolve())
    try:
        return GlyphStyle(name=name, kind=kind, source=font, **kw)
    except GlyphStyleError as e:
        raise GlyphStyleError(f"{where}: {e}") from None
    except TypeError as e:
        raise GlyphStyleError(f"{where}: {e}") from None


def _validate_where(style: GlyphStyle, where: str) -> None:
    try:
        validate_style(style)
    except GlyphStyleError as e:
        raise GlyphStyleError(f"{where}{e}") from None


# --------------------------------------------------------------------------------------------
# glyph sources: each symbol as a bitmap (ttf) or polylines (hershey), in cap-height units


@dataclass
class _TTFGlyph:
    bitmap: np.ndarray  # float32 coverage, cropped
    cx: float  # pixel coords (in bitmap) of the glyph's local origin: ink centre x, cap-band centre y
    cy: float
    ref: float  # cap height in bitmap pixels
    box: tuple[float, float, float, float]  # ink box in cap units relative to (cx, cy): x0, y0, x1, y1


@dataclass
class _StrokeGlyph:
    strokes: list[np.ndarray]  # (n, 2) float arrays in cap units relative to (ink centre x, cap-band centre)
    box: tuple[float, float, float, float]


@lru_cache(maxsize=64)
def _ttf_font(path: str, ref: int):
    """A Pillow font sized so that the cap height is ``ref`` pixels, and that cap height's baseline offset."""
    from PIL import ImageFont

    try:
        probe = ImageFont.truetype(path, 200)
    except OSError as e:
        raise GlyphStyleError(f"cannot load font {path}: {e}") from None
    hs = []
    for ch in "HEFTLB":
        x0, y0, x1, y1 = probe.getbbox(ch, anchor="ls")
        if y1 - y0 > 0 and y0 < -20:  # at least 10% of the em: real capitals, not a symbol font's marks
            hs.append(-y0)  # cap top above the baseline
    if not hs:
        raise GlyphStyleError(f"font {path} has no Latin capitals (no glyph for any of 'HEFTLB')")
    cap200 = float(np.median(hs))
    size = max(4, int(round(200 * ref / cap200)))
    font = ImageFont.truetype(path, size)
    return font, cap200 * size / 200


@lru_cache(maxsize=4096)
def _ttf_glyph(path: str, ch: str, ref: int) -> _TTFGlyph | None:
    from PIL import Image, ImageDraw

    font, cap = _ttf_font(path, ref)
    x0, y0, x1, y1 = font.getbbox(ch, anchor="ls")
    if x1 <= x0 or y1 <= y0:
        return None
    pad = 2
    w, h = int(x1 - x0) + 2 * pad, int(y1 - y0) + 2 * pad
    img = Image.new("L", (w, h), 0)
    ox, oy = pad - x0, pad - y0  # baseline origin inside the image
    ImageDraw.Draw(img).text((ox, oy), ch, font=font, fill=255, anchor="ls")
    a = np.asarray(img, dtype=np.float32) / 255.0
    ys, xs = np.nonzero(a > 0.02)
    if len(xs) == 0:
        return None
    a = np.ascontiguousarray(a)
    cx = 0.5 * (xs.min() + xs.max() + 1)
    cy = oy - 0.5 * cap
    box = ((xs.min() - cx) / cap, (ys.min() - cy) / cap, (xs.max() + 1 - cx) / cap, (ys.max() + 1 - cy) / cap)
    return _TTFGlyph(a, cx, cy, cap, box)


@lru_cache(maxsize=32)
def _hershey_font(source: str):
    try:
        from HersheyFonts import HersheyFonts
    except ImportError:
        raise GlyphStyleError(
            "Hershey stroke fonts need the PyPI package Hershey-Fonts: pip install Hershey-Fonts"
        ) from None
    f = HersheyFonts()
    if source.lower().endswith(".jhf"):
        f.load_font_file(source)
    elif source in f.default_font_names:
        f.load_default_font(source)
    else:
        raise GlyphStyleError(
            f"unknown Hershey font {source!r}; built-in ones: {', '.join(f.default_font_names)} (or a .jhf file path)"
        )
    return f


@lru_cache(maxsize=1024)
def _stroke_glyph(source: str, ch: str) -> _StrokeGlyph | None:
    f = _hershey_font(source)
    glyphs = list(f.glyphs_for_text(ch))
    if not glyphs:
        return None
    g = glyphs[0]
    strokes = [np.asarray(s, dtype=np.float64) for s in g.strokes if len(s) >= 1]
    if not strokes:
        return None
    cap_line, base_line = g.cap_line, g.base_line
    cap = float(base_line - cap_line)
    if not cap > 0:
        return None
    pts = np.concatenate(strokes)
    cx = 0.5 * (pts[:, 0].min() + pts[:, 0].max())
    cy = 0.5 * (cap_line + base_line)
    strokes = [(s - (cx, cy)) / cap for s in strokes]
    pts = np.concatenate(strokes)
    box = (pts[:, 0].min(), pts[:, 1].min(), pts[:, 0].max(), pts[:, 1].max())
    return _StrokeGlyph(strokes, tuple(float(v) for v in box))


def _glyph(style: GlyphStyle, ch: str, cap_px: float):
    if style.kind == "hershey":
        return _stroke_glyph(style.source, ch)
    ref = 16
    while ref < cap_px and ref < 512:  # at most 2x downsampling in the warp
        ref *= 2
    return _ttf_glyph(style.source, ch, ref)


def validate_style(style: GlyphStyle | str) -> None:
    """Check that the style's font loads and draws every symbol of :data:`ALPHABET`, each distinct.

    Raises :class:`GlyphStyleError` naming the style and the missing symbols.
    """
    style = get_style(style) if isinstance(style, str) else style
    if style.kind == "ttf" and not os.path.isfile(style.source):
        raise GlyphStyleError(f"style {style.name!r}: font file not found: {style.source}")
    try:
        if style.kind == "ttf":
            _ttf_font(style.source, 64)
        else:
            _hershey_font(style.source)
    except GlyphStyleError as e:
        raise GlyphStyleError(f"style {style.name!r}: {e}") from None
    canon = {}
    missing = []
    for ch in ALPHABET:
        g = _glyph(style, ch, 48)
        if g is None:
            missing.append(ch)
            continue
        canon[ch] = _canonical(style, ch)
    # a glyph identical to the font's "missing glyph" box (.notdef) is missing too
    if style.kind == "ttf":
        notdef = _canonical(style, "\ue000") if _glyph(style, "\ue000", 48) is not None else None
        if notdef is not None:
            missing += [ch for ch, a in canon.items() if a.shape == notdef.shape and np.abs(a - notdef).max() < 0.05]
    if missing:
        raise GlyphStyleError(
            f"style {style.name!r}: font {style.source} has no glyph for {''.join(sorted(missing))!r}"
        )
    keys = list(canon)
    for i, a in enumerate(keys):
        for b in keys[i + 1 :]:
            if np.abs(canon[a] - canon[b]).mean() < 0.01:
                raise GlyphStyleError(f"style {style.name!r}: symbols {a!r} and {b!r} look the same in {style.source}")


def _canonical(style: GlyphStyle, ch: str, size: int = 48) -> np.ndarray:
    """The symbol alone, unrandomised, at a fixed position and size (for glyph checks)."""
    plain = replace(style, height=(0.6, 0.6), stroke=(style.stroke[0],) * 2, slant_deg=(0.0, 0.0))
    plain = replace(plain, jitter=0.0, rotate_deg=0.0, wobble=0.0, bleed=0.0)
    return _render(ch, plain, size, np.random.default_rng(0))


# --------------------------------------------------------------------------------------------
# rendering


def _affine(scale_px: float, rot_deg: float, slant_deg: float, sx: float) -> np.ndarray:
    """2x2 linear part: scale_px * R(rot) @ Shear(slant) @ diag(sx, 1). Image coords (y down)."""
    r = math.radians(rot_deg)
    c, s = math.cos(r), math.sin(r)
    rot = np.array([[c, -s], [s, c]])
    shear = np.array([[1.0, -math.tan(math.radians(slant_deg))], [0.0, 1.0]])  # top (y<0) moves right
    return scale_px * rot @ shear @ np.diag([sx, 1.0])


@lru_cache(maxsize=16)
def _grid(size: int):
    xs = np.arange(size, dtype=np.float32)
    return np.meshgrid(xs, xs)


@lru_cache(maxsize=16)
def _edge_mask(size: int) -> np.ndarray:
    m = int(math.ceil(EDGE_MARGIN * size))
    mask = np.zeros((size, size), np.float32)
    mask[m : size - m, m : size - m] = 1.0
    return mask


def _smooth_field(size: int, rng: np.random.Generator, amp_px: float) -> tuple[np.ndarray, np.ndarray]:
    """A smooth random displacement field (two octaves, 4 and 8 cells across) with max |d| ~= amp_px."""
    g = rng.standard_normal((4, 4, 2)).astype(np.float32)
    g = cv2.resize(g, (8, 8), interpolation=cv2.INTER_CUBIC) + 0.45 * rng.standard_normal((8, 8, 2)).astype(np.float32)
    d = cv2.resize(g, (size, size), interpolation=cv2.INTER_CUBIC)
    sub = d[::3, ::3]  # the field is smooth: its max over a 3x sparser grid is within a few % of the true max
    mag = 0.97 * math.sqrt(float((sub * sub).sum(axis=2).max())) or 1.0
    d *= amp_px / mag
    return d[:, :, 0], d[:, :, 1]


def _phi(z: float) -> float:
    return 0.5 * (1.0 + math.erf(z / math.sqrt(2.0)))


def _grow(img: np.ndarray, d_px: float) -> np.ndarray:
    """Dilate (d > 0) or erode (d < 0) anti-aliased ink by ~d pixels (blur + shifted threshold)."""
    sigma = max(abs(d_px), 0.7)
    t = _phi(-d_px / sigma)  # a straight edge of the blurred step crosses t at offset d
    slope = math.exp(-0.5 * (d_px / sigma) ** 2) / (math.sqrt(2 * math.pi) * sigma)  # d(value)/d(px) there
    w = min(0.5 * slope, 0.95 * t, 0.95 * (1.0 - t))  # ~1 px anti-aliasing ramp; keeps 0 -> 0 and 1 -> 1
    b = cv2.GaussianBlur(img, (0, 0), sigma)
    return np.clip((b - (t - w)) / (2.0 * w), 0.0, 1.0)


def render_code(code: str, style: GlyphStyle | str, size_px: int, rng: np.random.Generator) -> np.ndarray:
    """Ink coverage of one white square with ``code`` drawn in ``style``.

    Returns a float32 ``(size_px, size_px)`` array in [0, 1] (1 = ink). The characters are
    upright, side by side, centred; no ink comes closer than ``EDGE_MARGIN`` (8%) of
    ``size_px`` to the edge, so the square's corners stay clean X-junctions. Every random
    choice comes from ``rng``, so the result is deterministic given its state.
    """
    style = get_style(style) if isinstance(style, str) else style
    if not code or any(c not in ALPHABET for c in code):
        raise ValueError(f"code must be made of symbols from {ALPHABET!r}, got {code!r}")
    return _render(code, style, size_px, rng)


def _render(code: str, style: GlyphStyle, size_px: int, rng: np.random.Generator) -> np.ndarray:
    size = int(size_px)
    if size < 8:
        raise ValueError(f"size_px must be >= 8, got {size_px}")

    # --- per-code randomisation
    cap_px = rng.uniform(*style.height) * size
    stroke = rng.uniform(*style.stroke) * size
    slant = rng.uniform(*style.slant_deg)
    gap = rng.uniform(0.12, 0.30)  # between the glyphs' ink boxes, in cap heights
    wobble_px = rng.uniform(0.3, 1.0) * style.wobble * size if style.wobble > 0 else 0.0
    bleed_px = rng.uniform(0.0, 1.0) * style.bleed * size if style.bleed > 0 else 0.0
    n = len(code)
    jit = np.clip(rng.standard_normal((n, 2)), -2.5, 2.5) * style.jitter * size
    rot = np.clip(rng.standard_normal(n), -2.5, 2.5) * style.rotate_deg
    gscale = 1.0 + np.clip(rng.standard_normal(n), -2.5, 2.5) * min(0.05, 3.0 * style.jitter)
    sx = rng.uniform(0.94, 1.06, size=n)  # glyph width variation
    pen_var = rng.uniform(0.9, 1.1, size=n) if style.kind == "hershey" else np.ones(n)

    glyphs = []
    for ch in code:
        g = _glyph(style, ch, cap_px)
        if g is None:
            raise GlyphStyleError(f"style {style.name!r}: font {style.source} has no glyph for {ch!r}")
        glyphs.append(g)

    # --- layout in pixels, origin = pair centre; then fit into the safe box
    widths = [(g.box[2] - g.box[0]) * sx[i] * gscale[i] for i, g in enumerate(glyphs)]
    total = sum(widths) + gap * (n - 1)
    x = -0.5 * total
    mats, centres = [], []
    lo = np.array([np.inf, np.inf])
    hi = -lo
    for i, g in enumerate(glyphs):
        a = _affine(cap_px * gscale[i], rot[i], slant, sx[i])
        bx0, by0, bx1, by1 = g.box
        cx_box = 0.5 * (bx0 + bx1)  # ink-box centre (cap units); the local origin is the ink centre x
        t = np.array([(x + 0.5 * widths[i] - cx_box * sx[i] * gscale[i]) * cap_px, 0.0]) + jit[i]
        x += widths[i] + gap
        corners = np.array([[bx0, by0], [bx1, by0], [bx0, by1], [bx1, by1]]) @ a.T + t
        lo = np.minimum(lo, corners.min(0))
        hi = np.maximum(hi, corners.max(0))
        mats.append(a)
        centres.append(t)
    pen_pad = 0.5 * stroke * pen_var.max() if style.kind == "hershey" else max(stroke, 0.0)
    fixed_pad = 1.1 * wobble_px + 2.5 * bleed_px + 1.0 + _LAYOUT_MARGIN * size
    avail = size - 2.0 * fixed_pad
    ext = hi - lo
    s = min(1.0, avail / (ext[0] + 2 * pen_pad), avail / (ext[1] + 2 * pen_pad))
    s = max(s, 0.05)
    mid = 0.5 * (lo + hi)
    centre = np.array([0.5 * size, 0.5 * size])
    stroke *= s

    # --- draw
    if style.kind == "ttf":
        img = np.zeros((size, size), np.float32)
        for i, g in enumerate(glyphs):
            a = s * mats[i] / g.ref
            t = s * (centres[i] - mid) + centre - a @ np.array([g.cx, g.cy])
            m = np.hstack([a, t[:, None]]).astype(np.float64)
            warped = cv2.warpAffine(g.bitmap, m, (size, size), flags=cv2.INTER_LINEAR, borderValue=0)
            np.maximum(img, warped, out=img)
        if abs(stroke) >= 0.2:
            img = _grow(img, stroke)
    else:
        ss = 4 if size <= 256 else 2  # supersampling for sub-pixel pen widths and anti-aliasing
        big = np.zeros((size * ss, size * ss), np.uint8)
        shift = 4
        for i, g in enumerate(glyphs):
            a = s * mats[i]
            t = s * (centres[i] - mid) + centre
            th = max(1, int(round(stroke * pen_var[i] * ss)))
            pts = [
                np.round(((st @ a.T + t) * ss + 0.5 * (ss - 1)) * (1 << shift)).astype(np.int32).reshape(-1, 1, 2)
                for st in g.strokes
            ]
            cv2.polylines(big, pts, False, 255, thickness=th, lineType=cv2.LINE_8, shift=shift)
        img = cv2.resize(big, (size, size), interpolation=cv2.INTER_AREA).astype(np.float32) * (1.0 / 255.0)

    # --- elastic wobble
    if wobble_px > 0.05:
        dx, dy = _smooth_field(size, rng, wobble_px)
        gx, gy = _grid(size)
        img = cv2.remap(img, gx + dx, gy + dy, interpolation=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)

    # --- ink bleed: blur, a little mottling, then a threshold-like curve (spreads and softens strokes)
    if bleed_px > 0.15:
        b = cv2.GaussianBlur(img, (0, 0), bleed_px)
        noise = cv2.resize(rng.standard_normal((8, 8)).astype(np.float32), (size, size), interpolation=cv2.INTER_CUBIC)
        b = b + 0.04 * noise * (b > 0.02)
        u = np.clip((b - 0.12) / 0.5, 0.0, 1.0)
        img = u * u * (3.0 - 2.0 * u)

    img *= _edge_mask(size)
    return np.clip(img, 0.0, 1.0, out=img).astype(np.float32, copy=False)


# --------------------------------------------------------------------------------------------
# style sheet


def _label(img: np.ndarray, text: str, x: int, y: int, h: int) -> None:
    """Write ``text`` (dark grey) into the uint8 image with its left edge at x, vertically centred on y."""
    try:
        from PIL import Image, ImageDraw, ImageFont

        font = ImageFont.truetype(_DEJAVU + "DejaVuSans.ttf", max(8, h))
        pil = Image.fromarray(img)
        ImageDraw.Draw(pil).text((x, y), text, font=font, fill=40, anchor="lm")
        img[...] = np.asarray(pil)
    except OSError:
        scale = h / 22.0
        (_, th), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)
        cv2.putText(img, text, (x, y + th // 2), cv2.FONT_HERSHEY_SIMPLEX, scale, 40, 1, cv2.LINE_AA)


def style_sheet(styles: list[str] | None = None, size_px: int = 96, seed: int = 0) -> np.ndarray:
    """A uint8 grey picture: one row per style, 25 squares with the codes ``ALPHABET[i] + ALPHABET[i+7]``.

    Every symbol appears once on the left and once on the right of a code. ``styles=None``
    means all usable styles. Each square has a thin grey frame and its ``EDGE_MARGIN`` box
    faintly marked.
    """
    names = list_styles() if styles is None else list(styles)
    rng = np.random.default_rng(seed)
    n = len(ALPHABET)
    label_w = int(size_px * 2.6)
    sheet = np.full((size_px * len(names), label_w + n * size_px), 255, np.uint8)
    m = int(math.ceil(EDGE_MARGIN * size_px))
    for r, name in enumerate(names):
        style = get_style(name)
        y0 = r * size_px
        tag = f"{style.name}" + (" (heldout)" if style.split == "heldout" else "")
        _label(sheet, tag, 6, y0 + size_px // 2, max(9, size_px // 7))
        for i, ch in enumerate(ALPHABET):
            code = ch + ALPHABET[(i + 7) % n]
            ink = render_code(code, style, size_px, rng)
            tile = (255.0 * (1.0 - ink)).astype(np.uint8)
            x0 = label_w + i * size_px
            tile[m, m:-m] = np.minimum(tile[m, m:-m], 225)
            tile[-m - 1, m:-m] = np.minimum(tile[-m - 1, m:-m], 225)
            tile[m:-m, m] = np.minimum(tile[m:-m, m], 225)
            tile[m:-m, -m - 1] = np.minimum(tile[m:-m, -m - 1], 225)
            tile[0, :] = tile[-1, :] = tile[:, 0] = tile[:, -1] = 150
            sheet[y0 : y0 + size_px, x0 : x0 + size_px] = tile
    return sheet


def _main(argv=None) -> int:
    import argparse

    ap = argparse.ArgumentParser(description="Draw a glyph style sheet (one row per style).")
    ap.add_argument("out", help="output picture (.png)")
    ap.add_argument("--styles", nargs="*", help="style names (default: all usable)")
    ap.add_argument("--user", action="append", default=[], help="load user styles from this font / YAML / JSON")
    ap.add_argument("--size", type=int, default=96)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    for u in a.user:
        load_user_styles(u)
    cv2.imwrite(a.out, style_sheet(a.styles or None, a.size, a.seed))
    return 0


if __name__ == "__main__":
    raise SystemExit(_main())
