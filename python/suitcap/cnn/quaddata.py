"""Training data for RejectorNet and RecogNet (paper appendix B.1, B.2, Fig. 22–23).

Per image of a studio capture (or an annotated image, ``suitcap.cnn.annotations``):

1. the run-time corner detector (the `cnn` plugin with the shipped CornerdetNet, through the
   same C++ code as ``suitcap-run``) finds the corners, and the run-time candidate generator
   (``suitcap._core.candidate_quads``, identical to deployment, as B.1 demands) makes and
   rectifies the candidate quads;
2. each detection is matched to the nearest truth corner (``MATCH_PX``); a candidate is a
   **positive** iff its four corners match the four corners of one code square of the suit
   whose state in the truth is ``visible``, in cyclic order — the orientation that puts the
   code's top-left first is its upright orientation; it is **ignored** (no loss) when it matches
   a code square that is not cleanly visible (grazing, partly occluded) or matches only within
   ``LOOSE_PX``; every other candidate is a **negative** (one square off, a glyph corner, a
   background junction...);
3. extra positives: every visible code square rectified from its truth corners (jittered by
   ~0.3 px), so squares whose corners the detector missed still teach RecogNet;
4. extra negatives (B.2, Fig. 23b): positives with one or two corners displaced by 2.5–8 px,
   re-rectified — a corner the detector put in the wrong place.

Every sample is stored as its orientation-0 rectification (the other orientations are exact
90° rotations) with ``label`` = upright orientation 0..3, −1 negative, −2 ignored, the code as
two alphabet indices (−1 when none), and its source.

RecogNet also trains on **synthetic squares** (as the paper's 214,471 SMPL crops): a code drawn
in a training glyph style (``suitcap.studio.glyphs.render_code``) on a white square between its
black neighbours, imaged at the 4K frames' native 18–30 px, with perspective and corner error,
blur, noise and exposure changes (``synthetic_codes``).
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from . import data as cdata
from .quadnets import ALPHABET, INNER, MARGIN, SIZE

MATCH_PX = 1.0  # a detection within this of a truth corner takes its id
LOOSE_PX = 2.0  # matches within (MATCH_PX, LOOSE_PX] make a candidate 'ignored', not negative
DISPLACED_PER_POSITIVE = 1


def rectify(grey: np.ndarray, quad: np.ndarray) -> np.ndarray:
    """The candidate generator's rectification (modules/quads RectifyQuad), in Python."""
    a = MARGIN - 0.5
    b = a + INNER
    dst = np.float32([[a, a], [b, a], [b, b], [a, b]])
    h = cv2.getPerspectiveTransform(np.float32(quad), dst)
    return cv2.warpPerspective(grey, h, (SIZE, SIZE), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)


def _code_index(code: str) -> list[int]:
    return [ALPHABET.index(c) for c in code]


def _cyclic_orientation(cand_ids, code_ids) -> int:
    """o such that candidate corner (o + k) % 4 is code corner k, or -1."""
    for o in range(4):
        if all(cand_ids[(o + k) % 4] == code_ids[k] for k in range(4)):
            return o
    return -1


class _Sink:
    def __init__(self):
        self.pix, self.label, self.code, self.src = [], [], [], []

    def add(self, img, label, code, src):
        self.pix.append(img)
        self.label.append(label)
        self.code.append(_code_index(code) if code else [-1, -1])
        self.src.append(src)

    def save(self, path: Path, meta: dict):
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp.npz")
        np.savez_compressed(
            tmp,
            pixels=np.array(self.pix, np.uint8).reshape(-1, SIZE, SIZE),
            label=np.array(self.label, np.int8),
            code=np.array(self.code, np.int8).reshape(-1, 2),
            source=np.array(self.src),
            meta=json.dumps(meta),
        )
        tmp.replace(path)


def image_samples(grey8, truth: dict, corners: np.ndarray, rng: np.random.Generator, sink: _Sink, src: str, options=()):
    """Steps 1–4 for one image; returns per-image counts. ``options``: ``candidate_quads`` options as
    (name, value) strings (``generate`` and ``suitcap compare`` pass their config's; none: the generator's defaults)."""
    from suitcap import _core

    tids = np.array([c["id"] for c in truth["corners"] if c["state"] != "hidden"], np.int64)
    txy = np.array([c["xy"] for c in truth["corners"] if c["state"] != "hidden"], np.float64).reshape(-1, 2)
    visible_xy = {c["id"]: np.array(c["xy"]) for c in truth["corners"] if c["state"] == "visible"}
    squares = {frozenset(s["corners"]): s for s in truth["squares"] if s.get("code")}
    counts = {"candidates": 0, "positive": 0, "negative": 0, "ignored": 0, "truth_positive": 0, "displaced": 0}
    quads, pixels, _ = _core.candidate_quads(grey8, [tuple(c[:2]) for c in corners], list(options))
    counts["candidates"] = len(quads)
    det_id = np.full(len(corners), -1, np.int64)
    det_err = np.full(len(corners), np.inf)
    if len(txy) and len(corners):
        d = np.linalg.norm(corners[:, None, :2] - txy[None], axis=2)
        j = d.argmin(axis=1)
        det_id, det_err = tids[j], d[np.arange(len(corners)), j]
    for qi, q in enumerate(quads):
        ids = [int(det_id[c]) if det_err[c] <= LOOSE_PX else -1 for c in q]
        sq = squares.get(frozenset(ids)) if -1 not in ids else None
        o = _cyclic_orientation(ids, sq["corners"]) if sq is not None else -1
        if o < 0:
            sink.add(pixels[qi, 0], -1, "", src)
            counts["negative"] += 1
        elif sq["state"] != "visible" or max(det_err[c] for c in q) > MATCH_PX:
            sink.add(pixels[qi, 0], -2, sq["code"], src)
            counts["ignored"] += 1
        else:
            sink.add(pixels[qi, 0], o, sq["code"], src)
            counts["positive"] += 1
    grey_f = grey8
    for s in truth["squares"]:
        if s["state"] != "visible" or not s.get("code") or not all(c in visible_xy for c in s["corners"]):
            continue
        quad = np.array([visible_xy[c] for c in s["corners"]]) + rng.normal(0, 0.3, (4, 2))
        k = int(rng.integers(4))  # store at a random rotation: orientation-0 corner = code corner k
        quad = np.roll(quad, -k, axis=0)
        sink.add(rectify(grey_f, quad), (4 - k) % 4, s["code"], src + ":truth")
        counts["truth_positive"] += 1
        for _ in range(DISPLACED_PER_POSITIVE):
            bad = quad.copy()
            n = 1 if rng.random() < 0.7 else 2
            for c in rng.choice(4, n, replace=False):
                ang = rng.uniform(0, 2 * math.pi)
                bad[c] += rng.uniform(2.5, 8.0) * np.array([math.cos(ang), math.sin(ang)])
            sink.add(rectify(grey_f, bad), -1, "", src + ":displaced")
            counts["displaced"] += 1
    return counts


def generate(
    data_root: Path | None,
    out: Path,
    progress: bool = True,
    annotations: dict | None = None,
    config: Path = Path("configs/cnn.yaml"),
) -> dict:
    """quads-<split>.npz for every split of a ``suitcap.cnn.data`` dataset folder, plus the
    human-annotated images of ``annotations`` ({split: [annotation files or folders]},
    docs/annotation-format.md) in their splits. The corners are ``config``'s corner detector's and the
    candidates its ``candidate_quads`` options' (appendix B.1: the generator used at run time)."""
    import suitcap
    from suitcap import _core
    from suitcap.compare import config_candidate_options

    # the run-time corner detector of the config (its quad classifier is not used here)
    pipe = _core.Pipeline(str(config), ["corner_detector.threads=2"], list(suitcap.plugin_dirs()))
    options = config_candidate_options(config)
    caps = cdata.find_captures([data_root]) if data_root is not None else []
    by_split: dict[str, list[Path]] = {}
    for c in caps:
        by_split.setdefault(cdata.capture_split(c), []).append(c)
    cdata.check_splits(by_split)
    for split in annotations or {}:
        by_split.setdefault(split, [])
    summary = {}
    t0 = time.time()
    n_img_total = sum(cdata.capture_info(c)["images"] for c in caps)
    done = 0
    for split, split_caps in by_split.items():
        sink = _Sink()
        tot: dict[str, int] = {}
        rng = np.random.default_rng({"train": 0, "val": 1, "test": 2}.get(split, 3))
        for cap in split_caps:
            c = json.loads((cap / "capture.json").read_text())
            for cam in c["cameras"]:
                for f in c["frames"]:
                    img_path = cap / c["image_pattern"].format(camera=cam, frame=f"{f:0{c.get('frame_digits', 6)}d}")
                    grey8 = cv2.imread(str(img_path), cv2.IMREAD_GRAYSCALE)
                    if grey8 is None:
                        raise ValueError(f"{img_path}: cannot read the image")
                    truth = json.loads((cap / "truth" / "images" / cam / f"{f:06d}.json").read_text())
                    corners = np.array(pipe.detect_corners(grey8), np.float64).reshape(-1, 3)
                    n = image_samples(grey8, truth, corners, rng, sink, f"{cap.name}/{cam}/{f}", options)
                    for k, v in n.items():
                        tot[k] = tot.get(k, 0) + v
                    done += 1
            if progress and done:
                el = time.time() - t0
                print(
                    f"[cnn.quaddata] {done}/{n_img_total} images, {el:.0f} s, "
                    f"ETA {el / done * (n_img_total - done):.0f} s "
                    f"({cap.name}: {tot})",
                    file=sys.stderr,
                )
        ann_files = []
        if annotations and annotations.get(split):
            from . import annotations as ann

            for f in ann.annotation_files(annotations[split]):
                a = ann.read(f)
                grey8 = cv2.imread(str(a.image_path), cv2.IMREAD_GRAYSCALE)
                if grey8 is None:
                    raise ValueError(f"{a.image_path}: cannot read the image (annotation {f})")
                corners = np.array(pipe.detect_corners(grey8), np.float64).reshape(-1, 3)
                n = image_samples(grey8, ann.to_truth(a), corners, rng, sink, f"annotation:{f}", options)
                for k, v in n.items():
                    tot[k] = tot.get(k, 0) + v
                ann_files.append(str(f))
        meta = {"split": split, "captures": [cdata.capture_info(c) for c in split_caps], "counts": tot}
        meta["annotations"] = ann_files
        meta["config"] = str(config)
        meta["candidate_quads"] = dict(options)
        sink.save(Path(out) / f"quads-{split}.npz", meta)
        summary[split] = tot
    return summary


# ----------------------------------------------------------------------------- synthetic codes


# `quaddata synthetic --shape-aug`: glyph randomisation beyond any built-in style's ranges, so that one font gives
# many letter shapes (held-out fonts differ from the training ones in stroke width, slant and proportions, and
# RecogNet's misreads on them are shape confusions: 3 -> 2, G -> 4, B -> 6).
SHAPE_AUG = dict(slant_deg=(-14.0, 14.0), jitter=0.022, rotate_deg=6.0, wobble=0.03, bleed=0.007)
SHAPE_AUG_STROKE = {"ttf": (-0.008, 0.03), "hershey": (0.02, 0.09)}
MOTION_BLUR_P = 0.35  # with --shape-aug: share of squares with a linear motion blur of 1-5 px


def shape_augmented(style):
    """``style`` (a GlyphStyle) with the wider :data:`SHAPE_AUG` ranges (never narrower than its own)."""
    import dataclasses

    lo, hi = SHAPE_AUG_STROKE[style.kind]
    return dataclasses.replace(
        style,
        stroke=(min(style.stroke[0], lo) if style.kind == "ttf" else lo, max(style.stroke[1], hi)),
        slant_deg=(
            min(style.slant_deg[0], SHAPE_AUG["slant_deg"][0]),
            max(style.slant_deg[1], SHAPE_AUG["slant_deg"][1]),
        ),
        jitter=max(style.jitter, SHAPE_AUG["jitter"]),
        rotate_deg=max(style.rotate_deg, SHAPE_AUG["rotate_deg"]),
        wobble=max(style.wobble, SHAPE_AUG["wobble"]),
        bleed=max(style.bleed, SHAPE_AUG["bleed"]),
    )


def _motion_kernel(length: float, angle: float) -> np.ndarray:
    """A normalised line kernel of ``length`` px (anti-aliased: drawn 8× larger and averaged down)."""
    k = int(math.ceil(length)) | 1
    big = np.zeros((8 * k, 8 * k), np.float32)
    c, d = 4.0 * k, 4.0 * length * np.array([math.cos(angle), math.sin(angle)])
    cv2.line(big, (int(c - d[0]), int(c - d[1])), (int(c + d[0]), int(c + d[1])), 1.0, 8)
    small = cv2.resize(big, (k, k), interpolation=cv2.INTER_AREA)
    return small / small.sum()


def synthetic_code(rng: np.random.Generator, styles: list[str], shape_aug: bool = False):
    """One synthetic upright rectified square (uint8 104×104) and its code. ``shape_aug`` widens the glyph
    style's randomisation (:func:`shape_augmented`) and adds motion blur to some squares."""
    from suitcap.studio import glyphs

    code = ALPHABET[rng.integers(len(ALPHABET))] + ALPHABET[rng.integers(len(ALPHABET))]
    style = styles[rng.integers(len(styles))]
    if shape_aug:
        style = shape_augmented(glyphs.get_style(style))
    native = rng.uniform(16, 32)  # inner-square side in the image (px)
    scale = 4  # draw at 4× the native resolution, then image it
    side = int(round(native * scale))
    ink = glyphs.render_code(code, style, side, rng)
    # a 3×3 neighbourhood: black edge neighbours, white diagonal ones, code in the centre
    big = np.ones((3 * side, 3 * side), np.float32)
    for i, j in ((0, 1), (1, 0), (1, 2), (2, 1)):
        big[i * side : (i + 1) * side, j * side : (j + 1) * side] = 0.0
    if rng.random() < 0.5:  # other codes' ink in the white diagonal neighbours, partly
        for i, j in ((0, 0), (0, 2), (2, 0), (2, 2)):
            other = ALPHABET[rng.integers(25)] + ALPHABET[rng.integers(25)]
            big[i * side : (i + 1) * side, j * side : (j + 1) * side] -= glyphs.render_code(other, style, side, rng)
    big[side : 2 * side, side : 2 * side] -= ink
    white, black = rng.uniform(0.55, 0.95), rng.uniform(0.03, 0.25)
    big = black + (white - black) * np.clip(big, 0, 1)
    # image: a random perspective view of the centre square at `native` px, plus blur
    c = np.array([[side, side], [2 * side, side], [2 * side, 2 * side], [side, 2 * side]], np.float64)
    out_size = int(math.ceil(native * 3 + 8))
    centre = out_size / 2
    ang = rng.uniform(-0.6, 0.6)
    rot = np.array([[math.cos(ang), -math.sin(ang)], [math.sin(ang), math.cos(ang)]])
    aff = rot @ np.array([[math.exp(rng.uniform(-0.3, 0.3)), rng.uniform(-0.3, 0.3)], [0, 1.0]])
    img_quad = (c - 1.5 * side) / scale @ aff.T + centre + rng.normal(0, native * 0.05, (4, 2))
    h = cv2.getPerspectiveTransform(np.float32(c), np.float32(img_quad))
    sig = scale * rng.uniform(0.35, 1.1)
    blurred = cv2.GaussianBlur(big, (0, 0), sig)
    if shape_aug and rng.random() < MOTION_BLUR_P:
        blurred = cv2.filter2D(blurred, -1, _motion_kernel(scale * rng.uniform(1, 5), rng.uniform(0, math.pi)))
    img = cv2.warpPerspective(blurred, h, (out_size, out_size), flags=cv2.INTER_AREA, borderMode=cv2.BORDER_REPLICATE)
    img = img + rng.normal(0, rng.uniform(0.005, 0.03), img.shape)
    img8 = np.clip(img * 255 + 0.5, 0, 255).astype(np.uint8)
    # the detector's corner error: up to ~0.6 px
    seen = img_quad + rng.normal(0, rng.uniform(0.05, 0.35), (4, 2))
    return rectify(img8, seen), code


# Font-pool exclusions (regular expressions on the font file's path): the held-out styles' font families are
# added from the built-in table at run time; these are their clones, and fonts whose "letters" are symbols,
# mathematics or decorations, or whose strokes vanish at 18-30 px.
POOL_EXCLUDE = (
    r"TeXGyreAdventor",  # a clone of URW Gothic (held out)
    r"/lyx/(?!cmr10)",  # TeX math and symbol fonts
    r"StandardSymbols|D050000L|DejaVuMath|Dingbat|Symbol",
    r"/dustin/(?!Dustismo|dustismo|Domestic_Manners|It_wasn_t_me)",  # decorative display faces
    r"/f500/|Blankenburg",  # display / blackletter
    r"Hairline|Thin|ExtraLight",  # strokes below a pixel at the 4K frames' size
)
POOL_DIRS = ("/usr/share/fonts",)


def _heldout_families() -> list[str]:
    """Family prefixes of the held-out built-in styles' fonts ("URWGothic-Demi.otf" -> "URWGothic")."""
    from suitcap.studio import glyphs

    out = []
    for name in glyphs.list_styles("heldout"):
        st = glyphs.get_style(name)
        if st.kind == "ttf":
            out.append(re.split(r"[-_0-9]", Path(st.source).stem)[0] or Path(st.source).stem)
    return out


def font_pool(dirs=POOL_DIRS, exclude=POOL_EXCLUDE, progress=True) -> list[str]:
    """Register every usable outline font under ``dirs`` as a training glyph style ``pool-<stem>`` and
    return their names (sorted, so a pool is the same on two machines with the same fonts).

    The fonts of the held-out built-in styles (their whole family, e.g. every URW Gothic weight), the
    ``exclude`` patterns and fonts that fail :func:`glyphs.validate_style` (a symbol of the alphabet
    missing or two alike) are left out. Pool styles take the handwriting-like randomisation ranges
    (slant, jitter, wobble), the more aggressive of the built-in ones.
    """
    from suitcap.studio import glyphs

    fams = _heldout_families()
    pat = re.compile("|".join(list(exclude) + [re.escape(f) for f in fams])) if (exclude or fams) else None
    files = sorted(
        {str(f) for d in dirs for f in Path(d).rglob("*") if f.suffix.lower() in glyphs.FONT_SUFFIXES and f.is_file()}
    )
    names, skipped = [], 0
    for f in files:
        if pat is not None and pat.search(f):
            continue
        name = "pool-" + glyphs._stem_name(Path(f))
        if name in names:
            name += "-" + glyphs._stem_name(Path(f).parent)
        try:
            style = glyphs.GlyphStyle(
                name=name,
                kind="ttf",
                source=f,
                split="train",
                package=f"font pool: {Path(f).parent.name}",
                **glyphs._HAND,
            )
            glyphs.register_style(style, validate=True)
        except (glyphs.GlyphStyleError, OSError) as e:
            skipped += 1
            if progress:
                print(f"[cnn.quaddata] font pool: skipped {f}: {e}", file=sys.stderr)
            continue
        names.append(name)
    if progress:
        print(f"[cnn.quaddata] font pool: {len(names)} fonts ({skipped} unusable) under {', '.join(map(str, dirs))}; "
              f"held-out families left out: {', '.join(fams)}", file=sys.stderr)  # fmt: skip
    return names


SYNTHETIC_CHUNK = 2500  # squares per seeded chunk: the same squares for any number of workers


def _synthetic_chunk(args):
    seed, chunk, n, styles, pool, pool_fraction, pool_dirs, shape_aug = args
    from suitcap.studio import glyphs

    if pool:
        have = set(glyphs.list_styles())
        if not all(p in have for p in pool):  # a fresh worker process: register the pool again
            font_pool(pool_dirs, progress=False)
    families: dict[str, list[str]] = {}  # pool fonts by folder: each family (not each weight) equally likely
    for name in pool:
        families.setdefault(glyphs.get_style(name).package, []).append(name)
    fam = sorted(families)
    rng = np.random.default_rng([seed, chunk])
    pix = np.empty((n, SIZE, SIZE), np.uint8)
    codes = np.empty((n, 2), np.int8)
    for i in range(n):
        use = families[fam[rng.integers(len(fam))]] if pool and rng.random() < pool_fraction else styles
        pix[i], code = synthetic_code(rng, use, shape_aug)
        codes[i] = _code_index(code)
    return pix, codes


def synthetic_codes(
    n: int,
    seed: int,
    styles: list[str] | None = None,
    progress=True,
    pool: list[str] | None = None,
    pool_fraction: float = 0.5,
    workers: int = 1,
    pool_dirs=POOL_DIRS,
    shape_aug: bool = False,
):
    """n synthetic (pixels (n, 104, 104) uint8 upright, codes (n, 2) int8) in training styles; with
    ``pool`` (style names from :func:`font_pool`), ``pool_fraction`` of them in a pool font instead;
    ``shape_aug``: see :func:`synthetic_code`.
    Made in seeded chunks of SYNTHETIC_CHUNK, so ``workers`` processes give the same squares as one."""
    from suitcap.studio import glyphs

    styles = styles or glyphs.list_styles("train")
    styles = [s for s in styles if not s.startswith("pool-")]
    chunks = [(seed, k, min(SYNTHETIC_CHUNK, n - s), styles, pool or [], pool_fraction, tuple(pool_dirs), shape_aug)
              for k, s in enumerate(range(0, n, SYNTHETIC_CHUNK))]  # fmt: skip
    pix = np.empty((n, SIZE, SIZE), np.uint8)
    codes = np.empty((n, 2), np.int8)
    t0 = time.time()
    if workers > 1:
        import multiprocessing as mp

        with mp.get_context("spawn").Pool(workers) as p:
            _collect(p.imap(_synthetic_chunk, chunks), chunks, pix, codes, t0, n, progress)
    else:
        _collect(map(_synthetic_chunk, chunks), chunks, pix, codes, t0, n, progress)
    return pix, codes


def _collect(it, chunks, pix, codes, t0, n, progress) -> None:
    done = 0
    for (_, k, m, *_), (p, c) in zip(chunks, it, strict=True):
        pix[k * SYNTHETIC_CHUNK : k * SYNTHETIC_CHUNK + m] = p
        codes[k * SYNTHETIC_CHUNK : k * SYNTHETIC_CHUNK + m] = c
        done += m
        if progress:
            el = time.time() - t0
            print(
                f"[cnn.quaddata] synthetic {done}/{n}, {el:.0f} s, ETA {el / done * (n - done):.0f} s",
                file=sys.stderr,
                flush=True,
            )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m suitcap.cnn.quaddata", description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    g = sub.add_parser("generate", help="candidate-quad samples of every split of a cnn.data dataset")
    g.add_argument("--data", help="folder of train-/val-/test- captures (python -m suitcap.cnn.data)")
    g.add_argument(
        "--annotations",
        action="append",
        default=[],
        metavar="SPLIT=PATH",
        help="human-annotated images (suitcap.annotation files or folders) for split train/val/test; repeatable",
    )
    g.add_argument("--out", required=True, help="folder receiving quads-<split>.npz")
    g.add_argument(
        "--config",
        type=Path,
        default=Path("configs/cnn.yaml"),
        help="pipeline config whose corner detector and candidate_quads options make the candidates "
        "(default configs/cnn.yaml)",
    )
    s = sub.add_parser("synthetic", help="synthetic upright code squares in the training glyph styles")
    s.add_argument("--n", type=int, default=40000)
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--out", required=True, help="npz file")
    s.add_argument(
        "--font-pool",
        action="append",
        default=[],
        metavar="DIR",
        help="also draw squares in every usable font under DIR (repeatable; the held-out styles' families and "
        "symbol / display fonts are left out, see POOL_EXCLUDE)",
    )
    s.add_argument("--pool-fraction", type=float, default=0.5, help="share of squares in a pool font (default 0.5)")
    s.add_argument("--workers", type=int, default=1, help="processes (the squares do not depend on it)")
    s.add_argument(
        "--shape-aug",
        action="store_true",
        help="wider glyph randomisation (stroke, slant, wobble, jitter; SHAPE_AUG) and motion blur on some squares",
    )
    a = ap.parse_args(argv)
    if a.cmd == "generate":
        from .train_cornerdet import parse_annotation_args

        if a.data is None and not a.annotations:
            ap.error("generate: give --data and/or --annotations")
        ann = parse_annotation_args(a.annotations)
        print(
            json.dumps(
                generate(Path(a.data) if a.data else None, Path(a.out), annotations=ann, config=a.config), indent=1
            )
        )
    else:
        if not 0.0 <= a.pool_fraction <= 1.0:
            ap.error(f"--pool-fraction must lie in [0, 1], got {a.pool_fraction}")
        pool = font_pool(a.font_pool) if a.font_pool else None
        if a.font_pool and not pool:
            ap.error(f"--font-pool {' '.join(a.font_pool)}: no usable font found")
        pix, codes = synthetic_codes(
            a.n,
            a.seed,
            pool=pool,
            pool_fraction=a.pool_fraction,
            workers=a.workers,
            pool_dirs=a.font_pool or POOL_DIRS,
            shape_aug=a.shape_aug,
        )
        out = Path(a.out)
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = out.with_name(out.name + ".tmp.npz")
        info = {"n": a.n, "seed": a.seed, "pool_fraction": a.pool_fraction if pool else 0.0, "pool": pool or []}
        info["shape_aug"] = a.shape_aug
        info["command"] = "python -m suitcap.cnn.quaddata " + " ".join(sys.argv[1:] if argv is None else argv)
        np.savez_compressed(tmp, pixels=pix, code=codes, meta=json.dumps(info))
        tmp.replace(out)
        print(f"{a.n} synthetic squares -> {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
