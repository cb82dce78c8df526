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


def image_samples(grey8, truth: dict, corners: np.ndarray, rng: np.random.Generator, sink: _Sink, src: str):
    """Steps 1–4 for one image; returns per-image counts."""
    from suitcap import _core

    tids = np.array([c["id"] for c in truth["corners"] if c["state"] != "hidden"], np.int64)
    txy = np.array([c["xy"] for c in truth["corners"] if c["state"] != "hidden"], np.float64).reshape(-1, 2)
    visible_xy = {c["id"]: np.array(c["xy"]) for c in truth["corners"] if c["state"] == "visible"}
    squares = {frozenset(s["corners"]): s for s in truth["squares"] if s.get("code")}
    counts = {"candidates": 0, "positive": 0, "negative": 0, "ignored": 0, "truth_positive": 0, "displaced": 0}
    quads, pixels, _ = _core.candidate_quads(grey8, [tuple(c[:2]) for c in corners])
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
    docs/annotation-format.md) in their splits."""
    import suitcap
    from suitcap import _core

    # the run-time corner detector of the config (its quad classifier is not used here)
    pipe = _core.Pipeline(str(config), ["corner_detector.threads=2"], list(suitcap.plugin_dirs()))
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
                    n = image_samples(grey8, truth, corners, rng, sink, f"{cap.name}/{cam}/{f}")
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
                n = image_samples(grey8, ann.to_truth(a), corners, rng, sink, f"annotation:{f}")
                for k, v in n.items():
                    tot[k] = tot.get(k, 0) + v
                ann_files.append(str(f))
        meta = {"split": split, "captures": [cdata.capture_info(c) for c in split_caps], "counts": tot}
        meta["annotations"] = ann_files
        sink.save(Path(out) / f"quads-{split}.npz", meta)
        summary[split] = tot
    return summary


# ----------------------------------------------------------------------------- synthetic codes


def synthetic_code(rng: np.random.Generator, styles: list[str]):
    """One synthetic upright rectified square (uint8 104×104) and its code."""
    from suitcap.studio import glyphs

    code = ALPHABET[rng.integers(len(ALPHABET))] + ALPHABET[rng.integers(len(ALPHABET))]
    style = styles[rng.integers(len(styles))]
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
    img = cv2.warpPerspective(blurred, h, (out_size, out_size), flags=cv2.INTER_AREA, borderMode=cv2.BORDER_REPLICATE)
    img = img + rng.normal(0, rng.uniform(0.005, 0.03), img.shape)
    img8 = np.clip(img * 255 + 0.5, 0, 255).astype(np.uint8)
    # the detector's corner error: up to ~0.6 px
    seen = img_quad + rng.normal(0, rng.uniform(0.05, 0.35), (4, 2))
    return rectify(img8, seen), code


def synthetic_codes(n: int, seed: int, styles: list[str] | None = None, progress=True):
    """n synthetic (pixels (n, 104, 104) uint8 upright, codes (n, 2) int8) in training styles."""
    from suitcap.studio import glyphs

    styles = styles or glyphs.list_styles("train")
    rng = np.random.default_rng(seed)
    pix = np.empty((n, SIZE, SIZE), np.uint8)
    codes = np.empty((n, 2), np.int8)
    t0 = time.time()
    for i in range(n):
        pix[i], code = synthetic_code(rng, styles)
        codes[i] = _code_index(code)
        if progress and (i + 1) % 5000 == 0:
            el = time.time() - t0
            print(
                f"[cnn.quaddata] synthetic {i + 1}/{n}, {el:.0f} s, ETA {el / (i + 1) * (n - i - 1):.0f} s",
                file=sys.stderr,
            )
    return pix, codes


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
    s = sub.add_parser("synthetic", help="synthetic upright code squares in the training glyph styles")
    s.add_argument("--n", type=int, default=40000)
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--out", required=True, help="npz file")
    a = ap.parse_args(argv)
    if a.cmd == "generate":
        from .train_cornerdet import parse_annotation_args

        if a.data is None and not a.annotations:
            ap.error("generate: give --data and/or --annotations")
        ann = parse_annotation_args(a.annotations)
        print(json.dumps(generate(Path(a.data) if a.data else None, Path(a.out), annotations=ann), indent=1))
    else:
        pix, codes = synthetic_codes(a.n, a.seed)
        out = Path(a.out)
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = out.with_name(out.name + ".tmp.npz")
        np.savez_compressed(tmp, pixels=pix, code=codes)
        tmp.replace(out)
        print(f"{a.n} synthetic squares -> {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
