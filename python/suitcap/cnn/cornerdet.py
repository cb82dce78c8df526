"""CornerdetNet (paper §3.1, appendix A.1) as a fully convolutional module, and its post-processing.

The network maps a 20×20 crop (an 8×8 cell plus a 6 px margin on each side) to a corner
logit and the corner's position in the cell, normalised to [0, 1]². Every layer is a valid
(unpadded) convolution and the strides multiply to 8, so run on a larger image it computes
that same function for every 8×8 cell at once:

    input   x        float32 [N, 1, 8 h + 12, 8 w + 12], grey in [0, 1]
    output  logits   float32 [N, 1, h, w]       cell (i, j) <- x[:, :, 8 i : 8 i + 20, 8 j : 8 j + 20]
            offsets  float32 [N, 2, h, w]       (x, y) in [0, 1]², sigmoid already applied

Layers (receptive field / jump in input pixels): conv 4×4 stride 4 (4 / 4) → conv 3×3
(12 / 4) → conv 3×3 stride 2 (20 / 8) → 1×1 → 1×1 head. Its receptive field is exactly the
paper's 20×20 window, so per-crop evaluation and the fully convolutional pass agree to
float rounding (a test checks it).

An image of H×W pixels is padded (edge replication) by MARGIN = 6 px on the top and left and
6 + (−H mod 8) / 6 + (−W mod 8) on the bottom / right; cell (i, j) then covers the image
pixels x ∈ [8 j − 0.5, 8 j + 7.5), y ∈ [8 i − 0.5, 8 i + 7.5) (pixel-centre convention) and a
corner at offset (u, v) is at (8 j − 0.5 + 8 u, 8 i − 0.5 + 8 v).

Post-processing (``detect``), mirrored by the C++ plugin ``cnn`` (plugins/cnn_corners):

1. optional pre-filter (``min_contrast`` > 0, e.g. PREFILTER_CONTRAST): a cell whose 20×20
   window has a grey range (max − min) below it cannot hold a checkerboard corner and is not
   evaluated; the image is cut into tiles of ``tile_cells``² cells and only tiles with a live
   cell go through the network (off by default: on 4K studio frames ~20 % of the cells are
   live but ~60 % of the 16×16-cell tiles, and the tiling costs what it saves);
2. threshold: cells with sigmoid(logit) > ``threshold``;
3. clustering (A.1): of two detections closer than ``cluster_px`` (3 px) the lower logit goes;
4. refinement (A.1): re-crops perturbed around each corner (the corner at 8 fixed positions
   in the cell), the positions predicted by those with a positive logit averaged; then the
   clustering once more (two detections of one corner can converge on it);
5. corners closer than ``border_px`` to the image border are dropped (the window there is
   mostly replicated padding, and the truth calls such corners hidden);
6. optional verifier (``verify_threshold`` > 0, ``detect(..., verifier=)``): CornerVerifyNet
   (``suitcap.cnn.verifier``) reads a 32×32 patch (64×64 with its context branch) around each corner
   scored below ``verify_below`` and keeps it iff sigmoid(logit) ≥ ``verify_threshold``.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from .data import CELL, MARGIN, WINDOW

LAMBDA_C = 200.0  # paper A.1: weight of the localisation loss
MODEL_FORMAT = "suitcap.cornerdet"
MODEL_VERSION = 1
# Refinement re-crops: the rounded corner sits at (a, b) px inside the 8×8 cell: 8 positions, each of a, b in
# {2, 3, 4, 5} twice (a Latin design: both parities in x and y, so the network's position-dependent bias averages
# out). Against the 9 crops at {2, 4, 6}² (one parity) the held-out test's mean error went 0.151 → 0.133 px and
# validation's 0.201 → 0.188 at the same cost; 16 crops at {1, 3, 4, 6}² give 0.123 / 0.181 at ~2× the refinement
# time (docs/cnn.md "Refinement crops").
REFINE_SHIFTS = [(2, 2), (3, 4), (4, 5), (5, 3), (2, 4), (3, 2), (4, 3), (5, 5)]
# Pre-filter threshold that costs no recall: the least grey range of a training positive's window is 0.51.
PREFILTER_CONTRAST = 0.08


class CornerdetNet(nn.Module):
    """CornerdetNet, fully convolutional (see the module docstring for the signature)."""

    def __init__(self, c1: int = 12, c2: int = 16, c3: int = 32, c4: int = 32):
        super().__init__()
        self.channels = (c1, c2, c3, c4)
        # batch norm speeds up training; export folds it into the convolutions (torch.jit.freeze)
        self.conv1 = nn.Sequential(nn.Conv2d(1, c1, 4, stride=4, bias=False), nn.BatchNorm2d(c1), nn.ReLU())
        self.conv2 = nn.Sequential(nn.Conv2d(c1, c2, 3, bias=False), nn.BatchNorm2d(c2), nn.ReLU())
        self.conv3 = nn.Sequential(nn.Conv2d(c2, c3, 3, stride=2, bias=False), nn.BatchNorm2d(c3), nn.ReLU())
        self.conv4 = nn.Sequential(nn.Conv2d(c3, c4, 1, bias=False), nn.BatchNorm2d(c4), nn.ReLU())
        self.head = nn.Conv2d(c4, 3, 1)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        y = self.conv4(self.conv3(self.conv2(self.conv1(x - 0.5))))
        y = self.head(y)
        return y[:, 0:1], torch.sigmoid(y[:, 1:3])


def loss_fn(logits, offsets, label, mask, target_off, lambda_c: float = LAMBDA_C):
    """Paper A.1: CE(p*, p) + λc · p · ‖c − c*‖², averaged over the cells with mask = 1."""
    ce = F.binary_cross_entropy_with_logits(logits, label, reduction="none")
    loc = ((offsets - target_off) ** 2).sum(1, keepdim=True) * label
    n = mask.sum().clamp(min=1.0)
    return ((ce + lambda_c * loc) * mask).sum() / n, (ce * mask).sum() / n, (loc * mask).sum() / n


def cells_of(h: int, w: int) -> tuple[int, int]:
    return -(-h // CELL), -(-w // CELL)


def pad_image(img: torch.Tensor, extra: int = 0) -> torch.Tensor:
    """[1, 1, H, W] → [1, 1, 8 h + 12 + 2 extra, 8 w + 12 + 2 extra], edge-replicated."""
    h, w = img.shape[-2:]
    ch, cw = cells_of(h, w)
    m = MARGIN + extra
    return F.pad(img, (m, m + cw * CELL - w, m, m + ch * CELL - h), mode="replicate")


def cell_contrast(padded: torch.Tensor) -> torch.Tensor:
    """Grey range (max − min) of every cell's 20×20 window of a padded image: [1, 1, h, w]."""
    mx = F.max_pool2d(F.max_pool2d(padded, 4, 4), 5, 2)
    mn = -F.max_pool2d(F.max_pool2d(-padded, 4, 4), 5, 2)
    return mx - mn


@dataclass
class DetectOptions:
    threshold: float = 0.2  # sigmoid(logit) above which a cell holds a corner (chosen on val with the verifier on)
    cluster_px: float = 3.0  # paper A.1: drop the weaker of two corners closer than this
    refine: bool = True  # paper A.1: perturbed re-crop refinement
    # pre-filter: windows with a smaller grey range are skipped; 0 = off (the default: at 4K it saves no time)
    min_contrast: float = 0.0
    tile_cells: int = 16  # pre-filter granularity: tiles of tile_cells² cells
    border_px: float = 3.0  # drop corners closer than this to the image border
    verify_threshold: float = 0.0  # CornerVerifyNet (suitcap.cnn.verifier): keep iff sigmoid(logit) >= this; 0 = off
    verify_below: float = 0.95  # only corners scored below this are verified (the surer ones are nearly all true)


def fcn(model, img: torch.Tensor, opt: DetectOptions) -> tuple[torch.Tensor, torch.Tensor]:
    """Logits [h, w] and offsets [2, h, w] for every cell of an image [H, W] (pre-filtered)."""
    padded = pad_image(img[None, None])
    ch, cw = cells_of(*img.shape)
    if opt.min_contrast <= 0:
        lg, of = model(padded)
        return lg[0, 0], of[0]
    live = cell_contrast(padded)[0, 0] >= opt.min_contrast
    t = opt.tile_cells
    th, tw = -(-ch // t), -(-cw // t)
    live_t = F.pad(live[None, None].float(), (0, tw * t - cw, 0, th * t - ch))
    live_t = F.max_pool2d(live_t, t, t)[0, 0] > 0
    logits = torch.full((th * t, tw * t), -30.0)
    offsets = torch.zeros((2, th * t, tw * t))
    idx = torch.nonzero(live_t).tolist()
    if idx:
        # tiles at the right / bottom edge may run past the padded image: pad it to whole tiles
        big = F.pad(
            padded,
            (0, tw * t * CELL + 12 - padded.shape[-1], 0, th * t * CELL + 12 - padded.shape[-2]),
            mode="replicate",
        )
        s = t * CELL
        crops = torch.stack([big[0, :, i * s : i * s + s + 12, j * s : j * s + s + 12] for i, j in idx])
        lg, of = model(crops)
        for k, (i, j) in enumerate(idx):
            logits[i * t : i * t + t, j * t : j * t + t] = lg[k, 0]
            offsets[:, i * t : i * t + t, j * t : j * t + t] = of[k]
    logits = logits[:ch, :cw]
    logits[~live] = -30.0
    return logits, offsets[:, :ch, :cw]


def cluster(xy: np.ndarray, score: np.ndarray, radius: float) -> np.ndarray:
    """Indices kept by the paper's clustering: strongest first, drop any closer than radius to a kept one."""
    order = np.argsort(-score, kind="stable")
    kept: list[int] = []
    grid: dict[tuple[int, int], list[int]] = {}
    cs = max(radius, 1.0)
    for k in order:
        gx, gy = int(math.floor(xy[k, 0] / cs)), int(math.floor(xy[k, 1] / cs))
        ok = True
        for dy in (-1, 0, 1):
            for dx in (-1, 0, 1):
                for q in grid.get((gx + dx, gy + dy), ()):
                    if np.hypot(*(xy[q] - xy[k])) < radius:
                        ok = False
        if ok:
            kept.append(int(k))
            grid.setdefault((gx, gy), []).append(int(k))
    return np.array(sorted(kept), np.int64)


def refine(model, img: torch.Tensor, xy: np.ndarray) -> np.ndarray:
    """Paper A.1 perturbed re-crops: average the positions predicted by the crops that see a corner."""
    if len(xy) == 0:
        return xy
    extra = 16
    h, w = img.shape
    padded = pad_image(img[None, None], extra)[0, 0]
    crops, origin = [], []
    for x, y in xy:
        rx, ry = int(round(x)), int(round(y))
        for a, b in REFINE_SHIFTS:
            x0, y0 = rx - MARGIN - a, ry - MARGIN - b  # image coordinates of the crop's top-left pixel
            x0 = min(max(x0, -MARGIN - extra), w + extra - WINDOW)
            y0 = min(max(y0, -MARGIN - extra), h + extra - WINDOW)
            crops.append(
                padded[
                    y0 + MARGIN + extra : y0 + MARGIN + extra + WINDOW,
                    x0 + MARGIN + extra : x0 + MARGIN + extra + WINDOW,
                ]
            )
            origin.append((x0 + MARGIN - 0.5, y0 + MARGIN - 0.5))
    lg, of = model(torch.stack(crops)[:, None])
    lg = lg[:, 0, 0, 0].numpy().reshape(len(xy), -1)
    pos = of[:, :, 0, 0].numpy() * CELL + np.array(origin)
    pos = pos.reshape(len(xy), -1, 2)
    use = lg > 0
    out = xy.copy()
    for k in range(len(xy)):
        if use[k].any():
            out[k] = pos[k][use[k]].mean(0)
    return out


@torch.no_grad()
def detect(model, image: np.ndarray, opt: DetectOptions | None = None, verifier=None) -> np.ndarray:
    """Corners of a grey image (H, W) float in [0, 1] (or uint8): (N, 3) array of x, y, score. With a verifier
    (``suitcap.cnn.verifier.load``) and ``opt.verify_threshold`` > 0, only the corners it keeps."""
    opt = opt or DetectOptions()
    if image.dtype == np.uint8:
        image = image.astype(np.float32) / 255.0
    img = torch.from_numpy(np.ascontiguousarray(image, dtype=np.float32))
    logits, offsets = fcn(model, img, opt)
    thr = math.log(opt.threshold / (1 - opt.threshold))
    ii, jj = torch.nonzero(logits > thr, as_tuple=True)
    xy = torch.stack([jj * CELL - 0.5 + CELL * offsets[0, ii, jj], ii * CELL - 0.5 + CELL * offsets[1, ii, jj]], 1)
    xy = xy.double().numpy().reshape(-1, 2)
    lg = logits[ii, jj].double().numpy()
    keep = cluster(xy, lg, opt.cluster_px)
    xy, lg = xy[keep], lg[keep]
    if opt.refine:
        # two cells' detections of one corner more than cluster_px apart can converge on it
        xy = refine(model, img, xy)
        keep = cluster(xy, lg, opt.cluster_px)
        xy, lg = xy[keep], lg[keep]
    h, w = image.shape
    b = opt.border_px
    inside = (xy[:, 0] >= b) & (xy[:, 1] >= b) & (xy[:, 0] <= w - 1 - b) & (xy[:, 1] <= h - 1 - b)
    score = 1.0 / (1.0 + np.exp(-lg))
    out = np.hstack([xy, score[:, None]])[inside]
    if verifier is not None and opt.verify_threshold > 0 and len(out):
        from .verifier import keep

        check = out[:, 2] < opt.verify_below
        ok = np.ones(len(out), dtype=bool)
        ok[check] = keep(verifier, image, out[check, :2], opt.verify_threshold)
        out = out[ok]
    return out


# --------------------------------------------------------------------------
# TorchScript model files
# --------------------------------------------------------------------------
class ModelError(ValueError):
    """A model file that is missing, corrupt, pinned to another hash, or has the wrong signature."""


def sha256_file(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def signature() -> dict:
    return {
        "format": MODEL_FORMAT,
        "version": MODEL_VERSION,
        "input": "x float32 [N, 1, 8h+12, 8w+12] grey in [0, 1]",
        "outputs": ["logits float32 [N, 1, h, w]", "offsets float32 [N, 2, h, w] in [0, 1] (x, y in the 8x8 cell)"],
        "cell": CELL,
        "margin": MARGIN,
        "window": WINDOW,
    }


def export(model: CornerdetNet, path, extra: dict | None = None) -> str:
    """Script, freeze and save the model with its signature as extra file 'suitcap.json'; returns the SHA-256."""
    return export_pinned(model, path, dict(signature(), channels=list(model.channels), **(extra or {})))


def export_pinned(model: nn.Module, path, meta: dict) -> str:
    """Script and freeze ``model`` (eval mode) and save it atomically with ``meta`` as the extra file
    'suitcap.json'; returns the file's SHA-256."""
    model = model.eval()
    ts = torch.jit.freeze(torch.jit.script(model))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    torch.jit.save(ts, str(tmp), _extra_files={"suitcap.json": json.dumps(meta)})
    tmp.replace(path)
    return sha256_file(path)


def load_pinned(path, sha256: str | None = None, what: str = "model") -> tuple:
    """(TorchScript module, its suitcap.json signature) of a model file, its SHA-256 checked when pinned; raises
    ModelError naming the file (``what``: "model", "verifier" ... in the not-found message)."""
    path = Path(path)
    if not path.is_file():
        raise ModelError(f"{path}: {what} file not found")
    if sha256 and sha256_file(path) != sha256.lower():
        raise ModelError(f"{path}: SHA-256 {sha256_file(path)} does not match the pinned {sha256}")
    files = {"suitcap.json": ""}
    try:
        m = torch.jit.load(str(path), map_location="cpu", _extra_files=files)
    except Exception as e:  # torch raises RuntimeError / ValueError variants for corrupt archives
        raise ModelError(f"{path}: not a TorchScript model ({str(e).splitlines()[0]})") from e
    try:
        meta = json.loads(files["suitcap.json"])
    except json.JSONDecodeError as e:
        raise ModelError(f"{path}: no suitcap.json signature in the model file") from e
    return m, meta


def load(path, sha256: str | None = None):
    """Load a TorchScript CornerdetNet, checking the pinned SHA-256 and the signature; raises ModelError."""
    path = Path(path)
    m, meta = load_pinned(path, sha256)
    if meta.get("format") != MODEL_FORMAT or meta.get("version") != MODEL_VERSION:
        raise ModelError(f"{path}: format {meta.get('format')} v{meta.get('version')}, expected {MODEL_FORMAT} v1")
    with torch.no_grad():
        out = m(torch.zeros(1, 1, WINDOW + CELL, WINDOW))
    if not (
        isinstance(out, tuple)
        and len(out) == 2
        and tuple(out[0].shape) == (1, 1, 2, 1)
        and tuple(out[1].shape) == (1, 2, 2, 1)
    ):
        raise ModelError(f"{path}: outputs must be (logits [N,1,h,w], offsets [N,2,h,w])")
    return LoadedModel(m, meta, sha256_file(path))


class LoadedModel:
    """A loaded TorchScript CornerdetNet: callable like the module, with its metadata and hash."""

    def __init__(self, module, meta: dict, sha256: str):
        self.module, self.meta, self.sha256 = module, meta, sha256

    def __call__(self, x):
        return self.module(x)


def options_dict(opt: DetectOptions) -> dict:
    return asdict(opt)


def _bench(argv=None) -> int:
    """python -m suitcap.cnn.cornerdet IMAGE... : time detect() (pre-filter on / off) on each image."""
    import argparse
    import time

    from .data import read_grey

    ap = argparse.ArgumentParser(prog="python -m suitcap.cnn.cornerdet", description=_bench.__doc__)
    ap.add_argument("images", nargs="+")
    ap.add_argument(
        "--model", default=str(Path(__file__).resolve().parents[3] / "models" / "cornerdet" / "cornerdet.pt")
    )
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args(argv)
    torch.set_num_threads(a.threads)
    model = load(a.model)
    for path in a.images:
        img = read_grey(path)
        live = cell_contrast(pad_image(torch.from_numpy(img)[None, None]))[0, 0] >= PREFILTER_CONTRAST
        for name, opt in (
            ("pre-filter", DetectOptions(min_contrast=PREFILTER_CONTRAST)),
            ("no pre-filter", DetectOptions()),
        ):
            detect(model, img, opt)
            t0 = time.perf_counter()
            for _ in range(a.repeat):
                det = detect(model, img, opt)
            dt = (time.perf_counter() - t0) / a.repeat
            print(
                f"{path} {img.shape[1]}x{img.shape[0]} {name}: {dt:.3f} s, {len(det)} corners, "
                f"live cells {float(live.float().mean()):.3f}"
            )
    return 0


if __name__ == "__main__":
    import sys

    sys.exit(_bench())
