"""CornerVerifyNet: a second look at every CornerdetNet detection, with more context (docs/cnn.md "Verifier").

CornerdetNet decides from a 20×20 window (paper A.1). Most of its false positives look like X-junctions in that
window and are told apart only by what is around them: glyph strokes inside a white square, a square's corner
against the background at the suit's silhouette, crossing lines of the backdrop. The verifier reads a 32×32 patch
centred on each detection and keeps it iff sigmoid(logit) ≥ ``verify_threshold``. ``train --keep`` sets a
threshold that keeps a fraction of the validation positives; ``threshold`` chooses it (and CornerdetNet's) on the
validation captures' recall of visible corners and records it in the JSON, as the shipped one was (docs/cnn.md
"Session 19").

    input   x       float32 [N, 1, 32, 32], grey in [0, 1]: image rows cy − 16 … cy + 15, columns cx − 16 … cx + 15,
                    cx = floor(x + 0.5), cy = floor(y + 0.5), edge-replicated outside the image
    output  logits  float32 [N]

Layers: per-patch normalisation (zero mean, unit std), conv 4×4 stride 4 (c1 channels, 32² → 8²), conv 3×3 (c2),
conv 3×3 stride 2 (c3, → 4²), each with BN + ReLU, FC 16·c3 → hidden → 1. The default widths (16, 32, 48) and
hidden 48 cost ~0.3 M multiply-adds per detection; the shipped verifier (session 10) is (24, 48, 64) / 64, ~1.2 M. (A
first version with three full-resolution 3×3 conv + max-pool blocks, 1.2 M multiply-adds, removed 49.4 % instead
of 47.9 % of the test negatives but ran 7× slower: small-channel 3×3 convolutions at full resolution reach a few
GFLOP/s on a CPU.)

The context branch (``train --context K1 K2 K3``, patches from ``collect --patch 64``): the input becomes the 64×64
patch (rows cy − 32 … cy + 31); the layers above read its centre 32², the same three layers (widths K1, K2, K3) read
the whole patch averaged to 32² (half resolution), and the FC layer reads both (16·(c3 + K3) inputs). The signature's
``patch`` (32 or 64) tells the plugin and :func:`load` which input a file takes (docs/cnn.md "Session 18").

Training data (``collect``): the shipped CornerdetNet run on the ``suitcap.cnn.data`` captures; a detection is
positive when the scorer matches it to a visible corner (τ = 1.5 px) or it lies on an X-junction the truth lists
in ``ignore_xy`` (real junctions the quad stage rejects, as CornerdetNet's own labels), ignored near an
``ambiguous`` corner, negative otherwise.

    python -m suitcap.cnn.verifier collect --data /tmp/cnn/data64 --out /tmp/cnn/verify --threshold 0.1
    python -m suitcap.cnn.verifier train --samples /tmp/cnn/verify --out models/cornerdet --steps 6000 \
        --channels 24 48 64 --hidden 64 --keep 0.995
    python -m suitcap.cnn.verifier threshold --data /tmp/cnn/data64 --max-recall-loss 0.0005 --verify-below 1.0 \
        --threshold 0.2 --detector-thresholds 0.05 0.1 0.15 0.2 --write

``cornerdet.detect(model, image, DetectOptions(verify_threshold=t), verifier=load(...))`` and the ``cnn`` corner
plugin's ``verify_threshold`` / ``verifier_model`` options run it.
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
import torch
from torch import nn

from .cornerdet import DetectOptions, LoadedModel, ModelError, export_pinned, load_pinned, sha256_file

PATCH = 32
CONTEXT_PATCH = 64  # the input of a verifier with the context branch (``train --context``)
PATCHES = (PATCH, CONTEXT_PATCH)
JITTER_ROOM = 2  # stored samples have ±2 px of room for the position jitter: (patch + 4)²
FORMAT, VERSION = "suitcap.cornerverify", 1
# the threshold keeps this fraction of the validation positives (train --keep; the shipped verifier: 0.995, chosen
# on val, where the positives it loses are nearly all ignore_xy junctions rather than visible corners: docs/cnn.md)
KEEP_POSITIVES = 0.999


class CornerVerifyNet(nn.Module):
    """See the module docstring. ``context`` (three widths) adds the context branch and makes the input 64×64."""

    def __init__(self, channels=(16, 32, 48), hidden=48, context=None):
        super().__init__()
        c1, c2, c3 = channels
        self.channels, self.hidden = tuple(channels), hidden
        self.context_channels = tuple(context) if context else ()
        self.use_context = bool(context)
        self.patch = CONTEXT_PATCH if context else PATCH

        def conv(a, b, k, stride, pad):
            return [nn.Conv2d(a, b, k, stride=stride, padding=pad, bias=False), nn.BatchNorm2d(b), nn.ReLU()]

        # 32² -(4×4 / 4)-> 8² -(3×3)-> 8² -(3×3 / 2)-> 4², as CornerdetNet's first layer: the full-resolution work
        # in one cheap pass (small-channel 3×3 convolutions at full resolution run at a few GFLOP/s on a CPU)
        self.features = nn.Sequential(*conv(1, c1, 4, 4, 0), *conv(c1, c2, 3, 1, 1), *conv(c2, c3, 3, 2, 1))
        n = c3 * 16
        if context:
            k1, k2, k3 = context  # the same layers on the 64×64 patch averaged to 32×32 (half resolution)
            self.context = nn.Sequential(*conv(1, k1, 4, 4, 0), *conv(k1, k2, 3, 1, 1), *conv(k2, k3, 3, 2, 1))
            n += k3 * 16
        else:
            self.context = nn.Sequential()
        self.head = nn.Sequential(nn.Flatten(), nn.Linear(n, hidden), nn.ReLU(), nn.Linear(hidden, 1))

    @staticmethod
    def _normalised(x: torch.Tensor) -> torch.Tensor:
        m = x.mean(dim=(2, 3), keepdim=True)
        s = x.std(dim=(2, 3), keepdim=True)
        return (x - m) / (s + 0.02)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.use_context:
            # the centre 32² of the 64² patch: rows and columns 16 … 47 (TorchScript wants the numbers)
            f = self.features(self._normalised(x[:, :, 16:48, 16:48])).flatten(1)
            g = self.context(self._normalised(nn.functional.avg_pool2d(x, 2))).flatten(1)
            return self.head(torch.cat([f, g], 1))[:, 0]
        return self.head(self.features(self._normalised(x)))[:, 0]


def patches(image: np.ndarray, xy: np.ndarray, size: int = PATCH) -> np.ndarray:
    """(N, size, size) float32 patches of a grey image (uint8 or float in [0, 1]) centred on the rounded points."""
    img = image.astype(np.float32) / 255.0 if image.dtype == np.uint8 else image.astype(np.float32)
    xy = np.asarray(xy, np.float64).reshape(-1, 2)
    half = size // 2
    pad = half + 2
    big = cv2.copyMakeBorder(img, pad, pad, pad, pad, cv2.BORDER_REPLICATE)
    out = np.empty((len(xy), size, size), np.float32)
    h, w = img.shape
    for k, (x, y) in enumerate(xy):
        cx = min(max(int(math.floor(x + 0.5)), -2), w + 1) + pad
        cy = min(max(int(math.floor(y + 0.5)), -2), h + 1) + pad
        out[k] = big[cy - half : cy - half + size, cx - half : cx - half + size]
    return out


def logits(model, image: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """The verifier's logit for each detection (N,), float32 as the network gives it (one batch, as the plugin)."""
    if len(xy) == 0:
        return np.zeros(0, np.float32)
    with torch.no_grad():
        return model(torch.from_numpy(patches(image, xy, patch_of(model))[:, None])).numpy()


def patch_of(model) -> int:
    """The input size of a verifier: a loaded file's signature ``patch``, or a CornerVerifyNet's."""
    meta = getattr(model, "meta", None)
    return int(meta["patch"]) if meta is not None else int(model.patch)


def _logit(t: float) -> float:
    return math.log(t / (1 - t))


def keep(model, image: np.ndarray, xy: np.ndarray, threshold: float) -> np.ndarray:
    """Detections the verifier keeps: sigmoid(logit) >= threshold, compared as the plugin does (logit >= logit(t))."""
    return logits(model, image, xy).astype(np.float64) >= _logit(threshold)


# ----------------------------------------------------------------------------- files


def signature(patch: int = PATCH) -> dict:
    return {
        "format": FORMAT,
        "version": VERSION,
        "patch": patch,
        "input": f"x float32 [N, 1, {patch}, {patch}] grey in [0, 1], centred on (floor(x + 0.5), floor(y + 0.5))",
        "outputs": ["logits float32 [N]"],
    }


def export(model: CornerVerifyNet, path, extra: dict | None = None) -> str:
    """Script, freeze and save the verifier with its signature; returns the SHA-256."""
    meta = dict(signature(model.patch), channels=list(model.channels), **(extra or {}))
    if model.use_context:
        meta["context_channels"] = list(model.context_channels)
    return export_pinned(model, path, meta)


def load(path, sha256: str | None = None) -> LoadedModel:
    """Load a TorchScript CornerVerifyNet, checking the pinned SHA-256 and the signature; raises ModelError."""
    path = Path(path)
    m, meta = load_pinned(path, sha256, "verifier")
    if meta.get("format") != FORMAT or meta.get("version") != VERSION or meta.get("patch") not in PATCHES:
        raise ModelError(f"{path}: signature {meta}, expected {FORMAT} v{VERSION}, patch 32 or 64")
    with torch.no_grad():
        out = m(torch.zeros(2, 1, meta["patch"], meta["patch"]))
    if not (isinstance(out, torch.Tensor) and tuple(out.shape) == (2,)):
        raise ModelError(f"{path}: output must be logits [N]")
    return LoadedModel(m, meta, sha256_file(path))


# ----------------------------------------------------------------------------- data


def detection_labels(truth: dict, xy: np.ndarray, where: str = "<truth image>") -> np.ndarray:
    """Label of each detection (N, 2) against a truth image: 1 matched one-to-one to a visible corner (τ = 1.5 px)
    or on an ``ignore_xy`` junction, -1 near an ``ambiguous`` corner (no label), 0 otherwise."""
    from suitcap.eval import MATCH_PX, _near_any, match_points, parse_truth_image

    t = parse_truth_image(truth, where)
    txy, state = t["txy"], t["state"]
    vis, amb = np.nonzero(state == "visible")[0], np.nonzero(state == "ambiguous")[0]
    di, _, _ = match_points(xy, txy[vis], MATCH_PX)
    y = np.zeros(len(xy), np.int8)
    y[di] = 1
    free = y == 0
    y[free & _near_any(xy, t["ignore_xy"], MATCH_PX)] = 1
    y[free & _near_any(xy, txy[amb], MATCH_PX)] = -1
    return y


def collect(
    data: Path, out: Path, detector_path: Path, progress=True, threshold: float | None = None, patch: int = PATCH
) -> dict:
    """Labelled patches of the shipped detector's detections on every capture of a data folder, one npz per split
    (CornerdetNet at ``threshold``, default ``DetectOptions.threshold``: use the one the config runs). The patches
    are (patch + 4)² (``patch`` 64 serves the context verifier and, centre-cropped, the 32×32 one)."""
    if patch not in PATCHES:
        raise ValueError(f"patch: 32 or 64, got {patch}")
    store = patch + 2 * JITTER_ROOM
    from . import cornerdet as cd
    from . import data as dd

    det_model = cd.load(detector_path)
    opt = cd.DetectOptions() if threshold is None else cd.DetectOptions(threshold=threshold)
    by_split: dict[str, list] = {}
    for cap in dd.find_captures([data]):
        by_split.setdefault(dd.capture_split(cap), []).append(cap)
    dd.check_splits(by_split)
    out.mkdir(parents=True, exist_ok=True)
    counts = {}
    t0 = time.time()
    for split, caps in sorted(by_split.items()):
        pix, lab, src = [], [], []
        for cap in caps:
            for s in dd.load_capture(cap):
                det = cd.detect(det_model, s.image, opt)
                y = detection_labels(s.truth, det[:, :2], str(cap))
                keep = y >= 0
                pix.append(np.clip(patches(s.image, det[keep, :2], store) * 255 + 0.5, 0, 255).astype(np.uint8))
                lab.append(y[keep])
                src += [cap.name] * int(keep.sum())
            if progress:
                n = sum(map(len, lab))
                print(
                    f"[verifier collect] {split} {cap.name}: {n} detections ({time.time() - t0:.0f} s)", file=sys.stderr
                )
        p, y = np.concatenate(pix), np.concatenate(lab)
        tmp = out / f"verify-{split}.tmp.npz"
        np.savez_compressed(
            tmp,
            pixels=p,
            label=y,
            source=np.array(src),
            detector_sha256=sha256_file(detector_path),
            detector_threshold=opt.threshold,
        )
        tmp.replace(out / f"verify-{split}.npz")
        counts[split] = {"detections": int(len(y)), "positive": int(y.sum()), "negative": int((y == 0).sum())}
    return counts


def _load_split(samples: Path, split: str):
    z = np.load(Path(samples) / f"verify-{split}.npz")
    return z["pixels"], z["label"].astype(np.float32)


def batch(rng, pix: np.ndarray, idx: np.ndarray, augment: bool, patch: int = PATCH) -> torch.Tensor:
    """Patches (N, 1, patch, patch), the centres of the stored ones; augmented: ±1 px shift, the 8 rotations / flips
    (an X-junction has no upright), gamma, contrast, brightness, blur, noise."""
    off = (pix.shape[1] - patch) // 2
    if off < JITTER_ROOM:
        raise ValueError(f"stored patches are {pix.shape[1]}², too small for a {patch}² verifier (collect --patch)")
    x = np.empty((len(idx), 1, patch, patch), np.float32)
    for n, i in enumerate(idx):
        dx, dy = rng.integers(-1, 2, 2) if augment else (0, 0)
        p = pix[i, off + dy : off + dy + patch, off + dx : off + dx + patch].astype(np.float32) / 255.0
        if augment:
            p = np.rot90(p, int(rng.integers(4)))
            if rng.random() < 0.5:
                p = p[:, ::-1]
            p = np.ascontiguousarray(p)
            if rng.random() < 0.3:
                p = cv2.GaussianBlur(p, (0, 0), rng.uniform(0.3, 1.0))
            p = np.clip(p, 0, 1) ** math.exp(rng.uniform(-0.4, 0.4))
            p = (p - 0.5) * math.exp(rng.uniform(-0.5, 0.3)) + 0.5 + rng.uniform(-0.15, 0.15)
            p = p + rng.normal(0, rng.uniform(0, 0.02), p.shape)
        x[n, 0] = p
    return torch.from_numpy(x)


def scores(model, pix: np.ndarray) -> np.ndarray:
    """sigmoid(logit) of stored samples (centre crops, no augmentation)."""
    model.eval()
    s = []
    with torch.no_grad():
        for a in range(0, len(pix), 2048):
            idx = np.arange(a, min(a + 2048, len(pix)))
            s.append(torch.sigmoid(model(batch(None, pix, idx, False, model.patch))).numpy())
    return np.concatenate(s) if s else np.zeros(0, np.float32)


def keep_threshold(positive_scores: np.ndarray, keep: float) -> float:
    """The threshold (on the scores' own scale: sigmoids or logits) that keeps the fraction ``keep`` of positives."""
    return float(np.quantile(positive_scores, 1 - keep, method="lower"))


def kept(s: np.ndarray, y: np.ndarray, threshold: float) -> dict:
    """What a threshold keeps of samples scored ``s`` with labels ``y`` (1 = positive)."""
    pos = y > 0
    keep = s >= threshold
    return {
        "positives": int(pos.sum()),
        "negatives": int((~pos).sum()),
        "positives_kept": float(keep[pos].mean()),
        "negatives_removed": float(1 - keep[~pos].mean()),
    }


def train(
    samples: Path,
    out: Path,
    work: Path,
    steps: int,
    seed: int,
    batch_size: int,
    lr: float,
    threads: int,
    progress=True,
    channels=(16, 32, 48),
    hidden: int = 48,
    keep: float = KEEP_POSITIVES,
    context=None,
) -> dict:
    if not 0.5 <= keep < 1.0:
        raise ValueError(f"keep: a fraction of the validation positives in [0.5, 1), got {keep}")
    torch.manual_seed(seed)
    torch.set_num_threads(threads)
    rng = np.random.default_rng(seed)
    tr_p, tr_y = _load_split(samples, "train")
    va_p, va_y = _load_split(samples, "val")
    model = CornerVerifyNet(tuple(channels), hidden, tuple(context) if context else None)
    opt = torch.optim.AdamW(model.parameters(), lr=lr, weight_decay=1e-4)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=lr, total_steps=steps, pct_start=0.1)
    bce = nn.BCEWithLogitsLoss()
    work.mkdir(parents=True, exist_ok=True)
    losses = []
    t0 = time.time()
    for step in range(steps):
        model.train()
        idx = rng.integers(0, len(tr_y), batch_size)
        loss = bce(model(batch(rng, tr_p, idx, True, model.patch)), torch.from_numpy(tr_y[idx]))
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
        losses.append(float(loss.detach()))
        if progress and ((step + 1) % 100 == 0 or step + 1 == steps):
            rate = (step + 1) / max(time.time() - t0, 1e-9)
            print(
                f"[verifier train] step {step + 1}/{steps} loss {np.mean(losses[-100:]):.4f} {rate:.1f} it/s "
                f"ETA {(steps - step - 1) / rate:.0f} s",
                file=sys.stderr,
                flush=True,
            )
        if (step + 1) % 1000 == 0:
            torch.save({"model": model.state_dict(), "step": step + 1}, work / "verifier-last.pt")
    seconds = time.time() - t0
    model.eval()
    threshold = keep_threshold(scores(model, va_p)[va_y > 0], keep)
    metrics = {}
    for split in ("val", "test"):
        if (Path(samples) / f"verify-{split}.npz").is_file():
            p, y = _load_split(samples, split)
            metrics[split] = kept(scores(model, p), y, threshold)
    sha = export(model, out / "cornerverify.pt", {"threshold": threshold})
    info = {
        "format": "suitcap.model",
        "version": 1,
        "network": "CornerVerifyNet",
        "file": "cornerverify.pt",
        "sha256": sha,
        "parameters": int(sum(p.numel() for p in model.parameters())),
        "channels": list(model.channels),
        "context_channels": list(model.context_channels),
        "hidden": model.hidden,
        "signature": signature(model.patch),
        "threshold": threshold,
        "threshold_rule": f"keeps {keep:.1%} of the validation positives",
        "steps": steps,
        "batch": batch_size,
        "lr": lr,
        "seed": seed,
        "threads": threads,
        "seconds": round(seconds, 1),
        "loss_first": float(np.mean(losses[:50])),
        "loss_last": float(np.mean(losses[-50:])),
        "data": {"samples": str(samples), "train": {"detections": int(len(tr_y)), "positive": int(tr_y.sum())}},
        "metrics": metrics,
        "command": "python -m suitcap.cnn.verifier " + " ".join(sys.argv[1:]),
    }
    tmp = out / "cornerverify.json.tmp"
    tmp.write_text(json.dumps(info, indent=1))
    tmp.replace(out / "cornerverify.json")
    tmp = out / "MODEL_CARD-cornerverify.md.tmp"
    tmp.write_text(model_card(info))
    tmp.replace(out / "MODEL_CARD-cornerverify.md")
    return info


def model_card(info: dict) -> str:
    rows = "\n".join(
        f"| {k} | {m['positives']} | {m['negatives']} | {m['positives_kept']:.4f} | {m['negatives_removed']:.3f} |"
        for k, m in info["metrics"].items()
    )
    p = info.get("signature", {}).get("patch", PATCH)
    cc = info.get("context_channels") or []
    ctx = f"; context branch (the {p}² patch at half resolution) {cc}" if cc else ""
    chosen, at = "", "the threshold"
    tt = info.get("trained_threshold")
    if tt is not None:
        at = f"the training rule's threshold {tt['threshold']:.4f} ({tt['rule']})"
        c = info.get("threshold_choice") or {}
        lines = [
            f"| {sp} | {r['off']['recall']:.4f} / {r['off']['precision']:.4f} | {r['on']['recall']:.4f} / "
            f"{r['on']['precision']:.4f} | {r['on']['tp']} / {r['on']['fn']} / {r['on']['fp']} | "
            f"{c['kept'][sp]['positives_kept']:.4f} | {c['kept'][sp]['negatives_removed']:.3f} |"
            for sp, r in c.get("rows", {}).items()
        ]
        chosen = (
            f"\n  (command: `{c.get('command', '')}`, on the val-/test- captures of `python -m suitcap.cnn.data "
            f"generate` in `{c.get('data', '')}`; "
            f"the training rule gave {tt['threshold']:.4f})\n\n"
            f"The scorer at the threshold, CornerdetNet at {c.get('detector_threshold')} "
            "(visible corners at 1.5 px):\n\n"
            "| split | recall / precision, verifier off | recall / precision | TP / FN / FP | positives kept "
            "| negatives removed |\n|---|---|---|---|---|---|\n" + "\n".join(lines)
        )
    return f"""# CornerVerifyNet (suitcap `cnn` corner detector, `verify_threshold`)

Signature: `float32 [N, 1, {p}, {p}]` grey patches in [0, 1] centred on (floor(x + 0.5), floor(y + 0.5)) of each
CornerdetNet detection -> `float32 [N]` logits (suitcap.cnn.verifier; docs/cnn.md "Verifier").

- file `{info["file"]}`, SHA-256 `{info["sha256"]}`, {info["parameters"]} parameters, convolution widths
  {info.get("channels", [16, 32, 48])}{ctx}, hidden layer {info.get("hidden", 48)}
- command: `{info["command"]}`
- seed {info["seed"]}, {info["steps"]} steps of {info["batch"]}, AdamW one-cycle lr {info["lr"]}, {info["threads"]} CPU
  thread(s), {info["seconds"]:.0f} s; loss {info["loss_first"]:.4f} -> {info["loss_last"]:.4f}
- data: the shipped CornerdetNet's detections on the `suitcap.cnn.data` captures ({info["data"]["train"]["detections"]}
  training detections, {info["data"]["train"]["positive"]} positive); validation val-*, test test-* (new actors, the
  motion `yoga` and the glyph styles `heldout`, as for CornerdetNet)
- threshold {info["threshold"]:.4f}: {info["threshold_rule"]}{chosen}

Detections kept at {at} (positives: matched to a visible corner or an `ignore_xy` junction):

| split | positives | negatives | positives kept | negatives removed |
|---|---|---|---|---|
{rows}
"""


def _detections(det_model, ver, samples, threshold: float):
    """CornerdetNet's detections (without the verifier) at ``threshold`` and the verifier's logit of each."""
    from . import cornerdet as cd

    dets = [cd.detect(det_model, s.image, cd.DetectOptions(threshold=threshold)) for s in samples]
    lgs = [logits(ver, s.image, d[:, :2]).astype(np.float64) for s, d in zip(samples, dets, strict=True)]
    return dets, lgs


def _score_rule(samples, dets, lgs, lt: float | None, verify_below: float) -> dict:
    """The scorer's totals when the verifier (logit threshold ``lt``; None = off) looks at the detections scored
    below ``verify_below``, as ``cornerdet.detect`` and the plugin do."""
    from suitcap.eval import eval_image

    tot = {"tp": 0, "fn": 0, "fp": 0}
    errs = []
    for s, d, lg in zip(samples, dets, lgs, strict=True):
        if lt is not None:
            d = d[(d[:, 2] >= verify_below) | (lg >= lt)]
        r = eval_image(s.truth, {"corners": d.tolist()})
        for k in tot:
            tot[k] += r[k]
        errs.append(r["_loc_err"])
    e = np.concatenate(errs) if errs else np.zeros(0)
    return {
        "verify_threshold": None if lt is None else float(1 / (1 + math.exp(-lt))),
        **tot,
        "recall": tot["tp"] / max(1, tot["tp"] + tot["fn"]),
        "precision": tot["tp"] / max(1, tot["tp"] + tot["fp"]),
        "loc_mean": float(e.mean()) if len(e) else float("nan"),
        "loc_p99": float(np.percentile(e, 99)) if len(e) else float("nan"),
    }


def _models_and_splits(data: Path, detector_path: Path, verifier_path: Path, required) -> tuple:
    """CornerdetNet, the verifier, and the val / test captures of a data folder (each split in ``required`` must
    have one)."""
    from . import cornerdet as cd
    from . import data as dd

    det_model, ver = cd.load(detector_path), load(verifier_path)
    caps = dd.find_captures([data])
    by_split = {sp: [c for c in caps if dd.capture_split(c) == sp] for sp in ("val", "test")}
    for sp in required:
        if not by_split[sp]:
            raise ValueError(f"{data}: no {sp}- captures (python -m suitcap.cnn.data generate)")
    return det_model, ver, by_split


def sweep(
    data: Path,
    detector_path: Path,
    verifier_path: Path,
    thresholds=(0.1, 0.2, 0.3),
    keeps=(0.999, 0.998, 0.995),
    verify_below: float = DetectOptions.verify_below,
    progress=True,
    verify_thresholds=(),
) -> list[dict]:
    """The scorer's corner table (recall, precision, localisation) on the val and test captures of a data folder
    for each CornerdetNet threshold × verifier threshold; a verifier threshold keeps a fraction of the validation
    detections labelled positive (``detection_labels``) at that CornerdetNet threshold, as ``train --keep`` does,
    or is one of ``verify_thresholds`` (sigmoid values, rows with ``keep`` None). The positives include the
    ``ignore_xy`` junctions, whose loss costs no recall: fixed thresholds compare verifiers at the same recall."""
    for t in verify_thresholds:
        if not 0.0 < t < 1.0:
            raise ValueError(f"verify_thresholds: sigmoid values in (0, 1), got {t}")
    from . import data as dd

    det_model, ver, by_split = _models_and_splits(data, detector_path, verifier_path, ("val",))
    rows = []
    vts: dict[float, dict] = {}
    t0 = time.time()
    for split in ("val", "test"):
        samples = [x for c in by_split[split] for x in dd.load_capture(c)]
        for thr in thresholds:
            dets, lgs = _detections(det_model, ver, samples, thr)
            if split == "val":
                y = np.concatenate([detection_labels(s.truth, d[:, :2]) for s, d in zip(samples, dets, strict=True)])
                pos = np.concatenate(lgs)[y == 1]
                vts[thr] = {k: keep_threshold(pos, k) for k in keeps}
            rules = [(None, None)] + [(k, vts[thr][k]) for k in keeps]
            rules += [(None, _logit(t)) for t in verify_thresholds]
            for keep, lt in rules:
                row = _score_rule(samples, dets, lgs, lt, verify_below)
                rows.append({"split": split, "threshold": thr, "keep": keep, **row})
            if progress:
                print(f"[verifier sweep] {split} threshold {thr}: {time.time() - t0:.0f} s", file=sys.stderr)
    return rows


def choose_threshold(
    data: Path,
    detector_path: Path,
    verifier_path: Path,
    max_recall_loss: float,
    threshold: float = DetectOptions.threshold,
    verify_below: float = DetectOptions.verify_below,
    step: float = 0.01,
    progress=True,
    detector_thresholds=None,
) -> dict:
    """The verifier threshold, and with ``detector_thresholds`` CornerdetNet's too, chosen on the visible corners'
    recall. The floor is the val captures' recall of CornerdetNet alone at ``threshold`` less ``max_recall_loss``.
    For each CornerdetNet threshold (``detector_thresholds``, default ``threshold`` alone) the verifier threshold is
    the largest multiple of ``step`` such that it and every smaller one keep val recall at or above the floor; of
    those pairs the one with the highest val precision wins (then the higher recall). A lower CornerdetNet threshold
    finds more corners and leaves the verifier more recall to spend. Unlike ``train --keep``, which counts every
    positive, a lost ``ignore_xy`` junction costs nothing here: it is no visible corner. Returns the rule, the val and
    test rows at the chosen pair (verifier off and on, as :func:`sweep` gives them), what it keeps of each split's
    detections, and every pair scanned."""
    if not 0.0 <= max_recall_loss < 1.0:
        raise ValueError(f"max_recall_loss: a recall fraction in [0, 1), got {max_recall_loss}")
    if not 0.0 < step < 0.5:
        raise ValueError(f"step: a sigmoid step in (0, 0.5), got {step}")
    taus = sorted({float(threshold)} | {float(x) for x in (detector_thresholds or ())})
    for x in taus:
        if not 0.0 < x < 1.0:
            raise ValueError(f"detector_thresholds: CornerdetNet thresholds in (0, 1), got {x}")
    from . import data as dd

    det_model, ver, by_split = _models_and_splits(data, detector_path, verifier_path, ("val", "test"))
    t0 = time.time()
    samples = {sp: [x for c in by_split[sp] for x in dd.load_capture(c)] for sp in ("val", "test")}
    val = {tau: _detections(det_model, ver, samples["val"], tau) for tau in taus}
    reference = _score_rule(samples["val"], *val[threshold], None, verify_below)
    floor = reference["recall"] - max_recall_loss
    best, scanned = None, []
    for tau in taus:
        for k in range(1, int(math.floor((1.0 - 1e-9) / step)) + 1):
            t = round(k * step, 10)
            row = _score_rule(samples["val"], *val[tau], _logit(t), verify_below)
            scanned.append(
                {
                    "detector_threshold": tau,
                    "verify_threshold": t,
                    "recall": row["recall"],
                    "precision": row["precision"],
                }
            )
            if progress:
                print(
                    f"[verifier threshold] CornerdetNet {tau} verifier {t:.3f}: val recall {row['recall']:.4f} "
                    f"precision {row['precision']:.4f} ({time.time() - t0:.0f} s)",
                    file=sys.stderr,
                )
            if row["recall"] < floor:
                break
            if best is None or (row["precision"], row["recall"]) > (best[2]["precision"], best[2]["recall"]):
                best = (tau, t, row)
    if best is None:
        raise ValueError(
            f"no verifier threshold down to {step} keeps val recall within {max_recall_loss} of {reference}"
        )
    tau, t = best[0], best[1]
    loaded = {
        "val": (samples["val"], *val[tau]),
        "test": (samples["test"], *_detections(det_model, ver, samples["test"], tau)),
    }
    rows = {
        "val": {"off": _score_rule(*loaded["val"], None, verify_below), "on": best[2]},  # the scan scored "on"
        "test": {
            "off": _score_rule(*loaded["test"], None, verify_below),
            "on": _score_rule(*loaded["test"], _logit(t), verify_below),
        },
    }
    kept_by = {}
    for sp, (smp, ds, ls) in loaded.items():
        y = np.concatenate([detection_labels(s.truth, d[:, :2]) for s, d in zip(smp, ds, strict=True)])
        conf = np.concatenate([d[:, 2] for d in ds])
        m = (y >= 0) & (conf < verify_below)  # the detections the verifier looks at
        kept_by[sp] = kept(np.concatenate(ls)[m], y[m], _logit(t))
    which = f"CornerdetNet at {tau} (of {', '.join(str(x) for x in taus)}) and " if len(taus) > 1 else ""
    return {
        "threshold": t,
        "rule": f"{which}the largest multiple of {step} keeping val recall within {max_recall_loss:.2%} of "
        f"CornerdetNet's alone at {threshold}"
        + (", the highest val precision" if len(taus) > 1 else "")
        + f" (verified below {verify_below})",
        "detector_threshold": tau,
        "reference_threshold": threshold,
        "reference_recall": reference["recall"],
        "detector_thresholds": taus,
        "verify_below": verify_below,
        "max_recall_loss": max_recall_loss,
        "step": step,
        "data": str(data),
        "detector_sha256": sha256_file(detector_path),
        "rows": rows,
        "kept": kept_by,
        "scanned": scanned,
        "seconds": round(time.time() - t0, 1),
    }


def write_threshold(verifier_path: Path, choice: dict) -> Path:
    """Record ``choice`` (:func:`choose_threshold`) as the threshold of the verifier's JSON beside it (the training
    rule's threshold stays as ``trained_threshold``) and rewrite its model card; both atomically."""
    verifier_path = Path(verifier_path)
    jp = verifier_path.with_suffix(".json")
    try:
        info = json.loads(jp.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise ValueError(f"{jp}: cannot read the verifier's JSON: {e}") from e
    sha = sha256_file(verifier_path)
    if info.get("sha256") != sha:
        raise ValueError(f"{jp}: sha256 {info.get('sha256')} is not the SHA-256 of {verifier_path} ({sha})")
    info.setdefault("trained_threshold", {"threshold": info["threshold"], "rule": info["threshold_rule"]})
    info["threshold"], info["threshold_rule"] = choice["threshold"], choice["rule"]
    info["threshold_choice"] = {k: v for k, v in choice.items() if k not in ("threshold", "rule")}
    info["threshold_choice"]["command"] = "python -m suitcap.cnn.verifier " + " ".join(sys.argv[1:])
    for name, text in ((jp, json.dumps(info, indent=1)), (jp.parent / f"MODEL_CARD-{jp.stem}.md", model_card(info))):
        tmp = name.with_name(name.name + ".tmp")
        tmp.write_text(text)
        tmp.replace(name)
    return jp


def sweep_table(rows: list[dict]) -> str:
    lines = [
        "| split | CornerdetNet threshold | verifier keeps (of val positives) | verify_threshold | recall | precision "
        "| tp | fn | fp | loc mean / p99 px |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        keep = f"{r['keep']:.3f}" if r["keep"] is not None else ("off" if r["verify_threshold"] is None else "fixed")
        vt = "" if r["verify_threshold"] is None else f"{r['verify_threshold']:.4f}"
        lines.append(
            f"| {r['split']} | {r['threshold']} | {keep} | {vt} | {r['recall']:.4f} | {r['precision']:.4f} | {r['tp']} "
            f"| {r['fn']} | {r['fp']} | {r['loc_mean']:.3f} / {r['loc_p99']:.3f} |"
        )
    return "\n".join(lines)


def _scoring_args(p: argparse.ArgumentParser) -> None:
    """The options ``sweep`` and ``threshold`` share: the captures, both networks, the gate and the threads."""
    p.add_argument("--data", type=Path, required=True, help="folder of val-/test- captures (suitcap.cnn.data)")
    p.add_argument("--detector", type=Path, default=Path("models/cornerdet/cornerdet.pt"))
    p.add_argument("--verifier", type=Path, default=Path("models/cornerdet/cornerverify.pt"))
    p.add_argument("--verify-below", type=float, default=DetectOptions.verify_below, help="surer corners skip it")
    p.add_argument("--threads", type=int, default=2)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m suitcap.cnn.verifier", description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("collect", help="labelled detection patches from suitcap.cnn.data captures")
    c.add_argument("--data", type=Path, required=True)
    c.add_argument("--out", type=Path, required=True)
    c.add_argument("--detector", type=Path, default=Path("models/cornerdet/cornerdet.pt"), help="CornerdetNet file")
    c.add_argument("--threshold", type=float, help="CornerdetNet's detection threshold (default: DetectOptions')")
    c.add_argument("--threads", type=int, default=2)
    c.add_argument("--patch", type=int, default=PATCH, choices=PATCHES, help="patch size (64: the context verifier)")
    t = sub.add_parser("train", help="train, choose the threshold on val, export cornerverify.pt + cornerverify.json")
    t.add_argument("--samples", type=Path, required=True)
    t.add_argument("--out", type=Path, required=True)
    t.add_argument("--work", type=Path, default=Path("build/cnn/verifier"))
    t.add_argument("--steps", type=int, default=3000)
    t.add_argument("--batch", type=int, default=256)
    t.add_argument("--lr", type=float, default=3e-3)
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--threads", type=int, default=2)
    t.add_argument("--channels", type=int, nargs=3, default=[16, 32, 48], help="the three convolutions' widths")
    t.add_argument("--hidden", type=int, default=48, help="the hidden fully connected layer's width")
    t.add_argument(
        "--context",
        type=int,
        nargs=3,
        help="the context branch's three widths: the input becomes the 64×64 patch (collect --patch 64)",
    )
    t.add_argument(
        "--keep",
        type=float,
        default=KEEP_POSITIVES,
        help=f"the threshold keeps this fraction of the validation positives (default {KEEP_POSITIVES})",
    )
    w = sub.add_parser("sweep", help="the corner table for CornerdetNet thresholds × verifier keep fractions")
    _scoring_args(w)
    w.add_argument("--thresholds", type=float, nargs="+", default=[0.1, 0.2, 0.3])
    w.add_argument("--keep", type=float, nargs="+", default=[0.999, 0.998, 0.995])
    w.add_argument(
        "--verify-thresholds",
        type=float,
        nargs="+",
        default=[],
        help="fixed verifier thresholds (sigmoid) too: verifiers compared at the same recall",
    )
    h = sub.add_parser(
        "threshold", help="choose the verifier threshold on the val captures' recall; --write records it"
    )
    _scoring_args(h)
    h.add_argument(
        "--max-recall-loss",
        type=float,
        required=True,
        help="the val recall (a fraction) the verifier may cost against no verifier, e.g. 0.0005",
    )
    h.add_argument(
        "--threshold",
        type=float,
        default=DetectOptions.threshold,
        help="CornerdetNet's threshold: its recall alone is what the verifier may cost --max-recall-loss of",
    )
    h.add_argument(
        "--detector-thresholds",
        type=float,
        nargs="+",
        help="CornerdetNet thresholds to choose from too (the pair with the highest val precision wins)",
    )
    h.add_argument("--step", type=float, default=0.01, help="the grid of verifier thresholds (sigmoid)")
    h.add_argument("--write", action="store_true", help="record it in the verifier's JSON and model card")
    a = ap.parse_args(argv)
    try:
        if a.cmd == "sweep":
            torch.set_num_threads(a.threads)
            rows = sweep(
                a.data,
                a.detector,
                a.verifier,
                a.thresholds,
                a.keep,
                a.verify_below,
                verify_thresholds=a.verify_thresholds,
            )
            print(sweep_table(rows))
        elif a.cmd == "threshold":
            torch.set_num_threads(a.threads)
            kw = {"verify_below": a.verify_below, "step": a.step, "detector_thresholds": a.detector_thresholds}
            choice = choose_threshold(a.data, a.detector, a.verifier, a.max_recall_loss, a.threshold, **kw)
            if a.write:
                print(f"wrote {write_threshold(a.verifier, choice)}", file=sys.stderr)
            keys = ("threshold", "detector_threshold", "rule", "rows", "kept")
            print(json.dumps({k: choice[k] for k in keys}, indent=1))
        elif a.cmd == "collect":
            torch.set_num_threads(a.threads)
            print(json.dumps(collect(a.data, a.out, a.detector, threshold=a.threshold, patch=a.patch)))
        else:
            info = train(
                a.samples,
                a.out,
                a.work,
                a.steps,
                a.seed,
                a.batch,
                a.lr,
                a.threads,
                channels=a.channels,
                hidden=a.hidden,
                keep=a.keep,
                context=a.context,
            )
            print(json.dumps({k: info[k] for k in ("sha256", "threshold", "metrics", "seconds")}))
    except (ModelError, FileNotFoundError, ValueError) as e:
        print(f"suitcap.cnn.verifier: error: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
