"""CornerdetNet training data from studio captures (paper appendix B.1, B.2).

Labels (B.1). A 20×20 window at any integer position is a positive iff a corner lies in
its centre 8×8 pixels; its target offset is the corner's position in that 8×8 cell,
normalised to [0, 1]². Training the fully convolutional network on a patch of
(8n + 12)² pixels at a random integer position evaluates exactly n² such windows (one per
output cell), so sampling patch positions at stride 1 covers every window of B.1.

Which truth points are corners (documented in docs/cnn.md):

* positive: corners with state ``visible`` and every ``ignore_xy`` point — those are real
  X-junctions (uncoded suit junctions, background checkerboards); the suit pipeline drops
  them at the quad stage and the scorer counts them neither as TP nor FP, so a corner
  detector should find them;
* ignored (no loss): cells holding an ``ambiguous`` corner (grazing or partly occluded:
  neither a clean positive nor a safe negative), and cells holding a ``hidden`` corner that
  projects within ``BORDER_IGNORE_PX`` of the image border (a real junction the truth calls
  hidden only because of the 3 px margin);
* ignored as well: unlabelled X-junctions (``unlabelled_xjunctions``): next to seams the
  printed pattern forms X-junctions that the truth lists nowhere (their squares are not
  'full'); they look exactly like corners, so they are neither positives nor negatives;
* negative: every other cell (occluded / back-facing corners included: their pixel shows
  some other surface).

Augmentation (B.2): random rotation (any angle: X-junctions are rotation invariant), scale
and shear (geometric deformation), contrast, brightness, gamma, Gaussian blur and noise.

Splits: by capture, named ``train-<seed>``, ``val-<seed>``, ``test-<seed>`` by
``python -m suitcap.cnn.data generate``: disjoint actors (seeds), the test captures use a
motion (yoga) and glyph styles (``heldout``) that no training capture uses.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

CELL = 8  # paper A.1: one corner at most per 8×8 cell
MARGIN = 6  # paper A.1: 6 px margin on each side of a cell
WINDOW = CELL + 2 * MARGIN  # 20: the network's input crop / receptive field
BORDER_IGNORE_PX = 4.0  # hidden corners this close to the image border are ignored, not negatives

# The default dataset (generate): tiny-preset studio captures, 8 of the 16 ring cameras, 3 frames.
TRAIN_MOTIONS = ("calisthenics", "walk", "gymnastics", "roll")
DEFAULT_TRAIN_CAPTURES = 8


def train_split(n: int) -> list[tuple[int, str, str]]:
    """The first n training captures: seeds 1001, 1002, ... (new actors), the four training motions in turn."""
    if not 1 <= n <= 999:
        raise ValueError(f"--train: between 1 and 999 training captures, got {n}")
    return [(1001 + k, TRAIN_MOTIONS[k % 4], "train") for k in range(n)]


DEFAULT_VAL_CAPTURES = 2


def val_split(n: int) -> list[tuple[int, str, str]]:
    """The first n validation captures: seeds 2001 (calisthenics) and 2002 (roll), then 2003, 2004, ... in the
    training motions in turn (new actors, the training styles: the test's motion and styles stay unseen)."""
    if not 1 <= n <= 999:
        raise ValueError(f"--val: between 1 and 999 validation captures, got {n}")
    first = [(2001, "calisthenics", "train"), (2002, "roll", "train")]
    return (first + [(2001 + k, TRAIN_MOTIONS[k % 4], "train") for k in range(2, n)])[:n]


DEFAULT_SPLITS = {
    "train": train_split(DEFAULT_TRAIN_CAPTURES),
    "val": val_split(DEFAULT_VAL_CAPTURES),
    "test": [(3001, "yoga", "heldout"), (3002, "yoga", "heldout"), (3003, "yoga", "heldout")],
}
DEFAULT_OVERRIDES = {"keep_cameras": 8, "frames": 3}


@dataclass
class ImageSample:
    """One studio image with its corner targets (pixel-centre convention, (0, 0) = top-left pixel)."""

    capture: str
    camera: str
    frame: int
    image: np.ndarray  # (H, W) float32 in [0, 1]
    pos: np.ndarray  # (N, 2) positives: visible corners + ignore_xy junctions
    ign: np.ndarray  # (M, 2) points whose cell gets no loss
    truth: dict  # the truth image JSON, for scoring with suitcap.eval


def read_grey(path) -> np.ndarray:
    """An 8- or 16-bit grey image file as float32 in [0, 1]."""
    img = cv2.imread(os.fspath(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise ValueError(f"{path}: cannot read the image")
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    scale = 65535.0 if img.dtype == np.uint16 else 255.0
    return img.astype(np.float32) / scale


def truth_targets(truth: dict) -> tuple[np.ndarray, np.ndarray]:
    """(positives (N, 2), ignored (M, 2)) of one truth image JSON, as in the module docstring."""
    w, h = truth["width"], truth["height"]
    pos, ign = [], []
    for c in truth["corners"]:
        state = c.get("state", "visible" if c.get("visible") else "hidden")
        x, y = c["xy"]
        if state == "visible":
            pos.append((x, y))
        elif state == "ambiguous":
            ign.append((x, y))
        else:
            d = min(x + 0.5, y + 0.5, w - 0.5 - x, h - 0.5 - y)
            if -BORDER_IGNORE_PX <= d <= BORDER_IGNORE_PX:
                ign.append((x, y))
    pos.extend(tuple(p) for p in truth.get("ignore_xy", []))
    return np.array(pos, np.float64).reshape(-1, 2), np.array(ign, np.float64).reshape(-1, 2)


XJ_RESPONSE_MIN = 0.5  # xjunction_response above which an unlabelled point counts as an X-junction
XJ_RING_PX = 5.0  # radius of the xjunction_response ring


def xjunction_response(img: np.ndarray, pts: np.ndarray, r: float = XJ_RING_PX) -> np.ndarray:
    """ChESS-style X-junction response (Bennett & Lasenby 2014) at pts (N, 2), normalised to ~[-1, 1].

    16 samples on a ring of radius r: the sum response (quarter turns differ) minus the diff
    response (opposite samples differ: edges, L and T junctions), over 8 × the ring's grey range.
    Measured on studio truth corners: median 0.73, 5th percentile 0.3.
    """
    pts = np.asarray(pts, np.float64).reshape(-1, 2)
    if len(pts) == 0:
        return np.zeros(0)
    a = np.arange(16) * 2 * np.pi / 16
    ring = pts[:, None, :] + r * np.stack([np.cos(a), np.sin(a)], -1)[None]
    m = cv2.remap(
        img,
        ring[..., 0].astype(np.float32),
        ring[..., 1].astype(np.float32),
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_REPLICATE,
    ).astype(np.float64)
    ssum = np.abs((m[:, 0:4] + m[:, 8:12]) - (m[:, 4:8] + m[:, 12:16])).sum(1)
    sdiff = np.abs(m[:, 0:8] - m[:, 8:16]).sum(1)
    return (ssum - sdiff) / (8 * (m.max(1) - m.min(1) + 1e-3))


def unlabelled_xjunctions(img: np.ndarray, known: np.ndarray, radius: float = 3.0) -> np.ndarray:
    """X-junctions visible in img that no truth point explains (N, 2).

    The studio's truth lists a grid point as a corner or an ignore_xy junction only if its four
    squares are 'full' (2 mm clear of the panel outline); next to a seam the printed pattern
    still forms perfect X-junctions there. Those would be contradictory negatives: Shi-Tomasi
    maxima refined by cornerSubPix with xjunction_response >= XJ_RESPONSE_MIN and no truth point
    within radius are returned, and their cells get no loss.
    """
    u8 = np.clip(img * 255 + 0.5, 0, 255).astype(np.uint8)
    p = cv2.goodFeaturesToTrack(u8, 5000, 0.02, 4, blockSize=5)
    if p is None:
        return np.zeros((0, 2))
    p = (
        cv2.cornerSubPix(
            u8, p.astype(np.float32), (4, 4), (-1, -1), (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 0.001)
        )
        .reshape(-1, 2)
        .astype(np.float64)
    )
    p = p[xjunction_response(img, p) >= XJ_RESPONSE_MIN]
    if len(known) and len(p):
        d = np.linalg.norm(p[:, None, :] - np.asarray(known)[None, :, :], axis=2).min(1)
        p = p[d > radius]
    return p


def find_captures(roots) -> list[Path]:
    """Capture folders (with capture.json) among roots and their direct subfolders, sorted."""
    out = []
    for r in roots:
        r = Path(r)
        if (r / "capture.json").is_file():
            out.append(r)
        elif r.is_dir():
            out.extend(sorted(p for p in r.iterdir() if (p / "capture.json").is_file()))
        else:
            raise ValueError(f"{r}: not a capture folder nor a folder of captures")
    return sorted(set(out))


def capture_split(cap: Path) -> str:
    """'train', 'val' or 'test' from the folder name prefix (as generate writes them)."""
    name = Path(cap).name
    for s in ("train", "val", "test"):
        if name.startswith(s + "-"):
            return s
    raise ValueError(f"{cap}: capture folder name must start with train-, val- or test-")


def capture_info(cap: Path) -> dict:
    """seed, motion, styles and actor of a capture (for the model card and the split check)."""
    c = json.loads((Path(cap) / "capture.json").read_text())
    p = c.get("params", {})
    return {
        "name": Path(cap).name,
        "seed": c.get("seed"),
        "motion": p.get("motion"),
        "styles": p.get("styles"),
        "actor": c.get("actor"),
        "images": len(c.get("cameras", [])) * len(c.get("frames", [])),
    }


def check_splits(by_split: dict) -> None:
    """Raise unless train/val/test have disjoint seeds and test's motions and styles are unseen."""
    info = {s: [capture_info(c) for c in caps] for s, caps in by_split.items()}
    seeds = {s: {i["seed"] for i in v} for s, v in info.items()}
    for a in seeds:
        for b in seeds:
            if a < b and seeds[a] & seeds[b]:
                raise ValueError(f"splits {a} and {b} share actor seeds {sorted(seeds[a] & seeds[b])}")
    train_motions = {i["motion"] for i in info.get("train", [])}
    train_styles = {str(i["styles"]) for i in info.get("train", [])}
    for i in info.get("test", []):
        if i["motion"] in train_motions or str(i["styles"]) in train_styles:
            raise ValueError(f"test capture {i['name']}: motion {i['motion']} / styles {i['styles']} seen in training")


def load_capture(cap) -> list[ImageSample]:
    """Every image of a capture with its targets."""
    cap = Path(cap)
    c = json.loads((cap / "capture.json").read_text())
    out = []
    for cam in c["cameras"]:
        for f in c["frames"]:
            img = read_grey(cap / c["image_pattern"].format(camera=cam, frame=f"{f:0{c.get('frame_digits', 6)}d}"))
            truth = json.loads((cap / "truth" / "images" / cam / f"{f:06d}.json").read_text())
            pos, ign = truth_targets(truth)
            seen = [c["xy"] for c in truth["corners"] if c.get("state", "visible") != "hidden"]
            known = np.array(seen + list(truth.get("ignore_xy", [])), np.float64)
            ign = np.vstack([ign, unlabelled_xjunctions(img, known.reshape(-1, 2))])
            out.append(ImageSample(cap.name, cam, int(f), img, pos, ign, truth))
    return out


def cell_targets(pos: np.ndarray, ign: np.ndarray, n_rows: int, n_cols: int):
    """Targets of the n_rows × n_cols cells of a patch of (8 n + 12)² pixels.

    pos / ign are in patch pixel coordinates (pixel centre). Cell (i, j) holds the points with
    x in [6 + 8 j − 0.5, 6 + 8 j + 7.5) (likewise y). Returns label (n_rows, n_cols) float32
    in {0, 1}, mask (n_rows, n_cols) float32 (0 = no loss) and offset (2, n_rows, n_cols)
    float32: (x, y) in the cell normalised to [0, 1].
    """
    label = np.zeros((n_rows, n_cols), np.float32)
    mask = np.ones((n_rows, n_cols), np.float32)
    off = np.zeros((2, n_rows, n_cols), np.float32)
    for pts, is_pos in ((ign, False), (pos, True)):
        if len(pts) == 0:
            continue
        g = (pts - (MARGIN - 0.5)) / CELL
        ij = np.floor(g).astype(np.int64)
        ok = (ij[:, 0] >= 0) & (ij[:, 0] < n_cols) & (ij[:, 1] >= 0) & (ij[:, 1] < n_rows)
        for (cj, ci), fr in zip(ij[ok], (g - ij)[ok], strict=True):
            if is_pos:
                label[ci, cj] = 1.0
                mask[ci, cj] = 1.0
                off[:, ci, cj] = fr
            else:
                mask[ci, cj] = 0.0
    return label, mask, off


class PatchSampler:
    """Random training patches of (8 n + 12)² pixels with augmentation (B.2).

    pos_fraction of the patches are centred near a random positive corner (they are 1–3 %
    of all windows otherwise), the rest anywhere in the image.
    """

    def __init__(self, samples: list[ImageSample], patch_cells: int = 6, augment: bool = True, pos_fraction=0.6):
        self.samples = samples
        self.n = patch_cells
        self.size = CELL * patch_cells + 2 * MARGIN
        self.augment = augment
        self.pos_fraction = pos_fraction

    def batch(self, rng: np.random.Generator, count: int):
        s, n = self.size, self.n
        x = np.empty((count, 1, s, s), np.float32)
        lab = np.empty((count, 1, n, n), np.float32)
        msk = np.empty((count, 1, n, n), np.float32)
        off = np.empty((count, 2, n, n), np.float32)
        for k in range(count):
            x[k, 0], lab[k, 0], msk[k, 0], off[k] = self.patch(rng)
        return x, lab, msk, off

    def patch(self, rng: np.random.Generator):
        smp = self.samples[rng.integers(len(self.samples))]
        h, w = smp.image.shape
        s = self.size
        if len(smp.pos) and rng.random() < self.pos_fraction:
            centre = smp.pos[rng.integers(len(smp.pos))] + rng.uniform(-s / 2, s / 2, 2)
        else:
            centre = rng.uniform((0, 0), (w - 1, h - 1))
        c_patch = (s - 1) / 2.0
        if self.augment and rng.random() < 0.75:
            th = rng.uniform(0, 2 * math.pi)
            sc = math.exp(rng.uniform(math.log(0.8), math.log(1.25)))
            sh = rng.uniform(-0.15, 0.15)
            asp = math.exp(rng.uniform(-0.15, 0.15))
            rot = np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])
            lin = sc * rot @ np.array([[asp, sh], [0.0, 1.0 / asp]])
        else:  # an exact integer crop: test images are never resampled
            lin = np.eye(2)
            centre = np.round(centre - c_patch) + c_patch
        centre = np.clip(centre, 0, (w - 1, h - 1))
        # image = lin @ (patch - c_patch) + centre  (pixel-centre coordinates on both sides)
        m = np.hstack([lin, (centre - lin @ (c_patch, c_patch))[:, None]])
        flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
        # past the image border: replicated pixels, as inference pads the image
        img = cv2.warpAffine(smp.image, m, (s, s), flags=flags, borderMode=cv2.BORDER_REPLICATE)
        inv = np.linalg.inv(lin)

        def to_patch(p):
            return (p - centre) @ inv.T + c_patch if len(p) else p

        pos, ign = to_patch(smp.pos), to_patch(smp.ign)
        if self.augment:
            img = self._photometric(rng, img)
        lab, msk, off = cell_targets(pos, ign, self.n, self.n)
        return img, lab, msk, off

    @staticmethod
    def _photometric(rng, img):
        img = np.clip(img, 0, 1) ** math.exp(rng.uniform(math.log(0.6), math.log(1.6)))  # gamma
        img = (img - 0.5) * rng.uniform(0.5, 1.4) + 0.5 + rng.uniform(-0.2, 0.2)  # contrast, brightness
        if rng.random() < 0.3:
            img = cv2.GaussianBlur(img, (0, 0), rng.uniform(0.3, 1.0))
        img = img + rng.normal(0, rng.uniform(0, 0.02), img.shape).astype(np.float32)
        return np.clip(img, 0, 1).astype(np.float32)


def generate(out: Path, splits: dict | None = None, overrides: dict | None = None, progress=True) -> list[Path]:
    """Render the default dataset: one tiny-preset studio capture per (seed, motion, styles)."""
    from suitcap.studio.studio import generate as studio_generate

    splits = splits or DEFAULT_SPLITS
    done = []
    t0 = time.time()
    jobs = [(s, seed, motion, styles) for s, v in splits.items() for seed, motion, styles in v]
    for k, (split, seed, motion, styles) in enumerate(jobs):
        d = Path(out) / f"{split}-{seed}"
        ov = dict(DEFAULT_OVERRIDES, **(overrides or {}), motion=motion, styles=styles)
        if (d / "capture.json").is_file() and json.loads((d / "capture.json").read_text())["params"][
            "motion"
        ] == motion:
            done.append(d)
            continue
        studio_generate(d, "tiny", seed, ov, force=True, progress=False)
        done.append(d)
        if progress:
            el = time.time() - t0
            print(f"[cnn.data] {k + 1}/{len(jobs)} {d.name} ({motion}, styles {styles}) {el:.0f} s", file=sys.stderr)
    return done


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m suitcap.cnn.data", description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    g = sub.add_parser("generate", help="render the default train/val/test studio captures")
    g.add_argument("--out", required=True, help="folder receiving train-<seed>, val-<seed>, test-<seed>")
    g.add_argument(
        "--train",
        type=int,
        default=DEFAULT_TRAIN_CAPTURES,
        help=f"number of training captures (seeds 1001, 1002, ...; default {DEFAULT_TRAIN_CAPTURES})",
    )
    g.add_argument(
        "--val",
        type=int,
        default=DEFAULT_VAL_CAPTURES,
        help=f"number of validation captures (seeds 2001, 2002, ...; default {DEFAULT_VAL_CAPTURES})",
    )
    g.add_argument("--quiet", action="store_true")
    a = ap.parse_args(argv)
    if a.cmd == "generate":
        try:
            splits = dict(DEFAULT_SPLITS, train=train_split(a.train), val=val_split(a.val))
        except ValueError as e:
            ap.error(str(e))
        caps = generate(Path(a.out), splits, progress=not a.quiet)
        print(f"{len(caps)} captures in {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
