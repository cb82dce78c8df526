"""Train RejectorNet or RecogNet, export it to TorchScript and write its model card.

    python -m suitcap.cnn.data generate --out DATA                       # studio captures
    python -m suitcap.cnn.quaddata generate --data DATA --out QUADS      # candidate-quad samples
    python -m suitcap.cnn.quaddata synthetic --out QUADS/synthetic-train.npz
    python -m suitcap.cnn.train_quadnets rejector --quads QUADS --out models/quadnets [--steps N]
    python -m suitcap.cnn.train_quadnets recognet --quads QUADS --out models/quadnets [--steps N]
    python -m suitcap.cnn.train_quadnets ensemble --members A/recognet.pt B/recognet.pt --quads QUADS --out DIR
    python -m suitcap.cnn.train_quadnets recognet --teacher DIR/recognet.pt --quads QUADS --out OUT   # distil
    python -m suitcap.cnn.train_quadnets recognet --init WORK/recognet-last.pt --quads QUADS --out OUT  # fine-tune

Seeded (numpy + torch), ``--threads`` CPU threads (or CUDA when available and ``--device cuda``).
Checkpoints go to ``--work`` (``--resume`` continues from the last one); the result is
``OUT/<net>.pt`` (TorchScript, suitcap.cnn.quadnets), ``OUT/<net>.json`` (SHA-256, signature,
data, options, metrics) and ``OUT/MODEL_CARD-<net>.md``.

Augmentation (B.2): RejectorNet — the four 90° rotations (labels follow), intensity (contrast,
brightness, gamma), Gaussian blur, noise and a smooth elastic warp pinned at the four corners
of the square (so a positive stays positive); displaced-corner negatives come from the data.
RecogNet — much harsher: a random homography (corner error up to ~5 % of the side), small
rotations, elastic warps, blur, noise and exposure changes, on real upright positives and the
synthetic squares.

Distillation (``--teacher``, RecogNet only): the loss is ``(1 - w)`` times the label loss plus ``w``
times the teacher's (an ensemble's) soft targets on the same augmented batch, a temperature-``T``
Kullback-Leibler divergence scaled by ``T²`` (Hinton et al. 2015), so one network learns what the
ensemble reads at one network's cost.
"""

from __future__ import annotations

import argparse
import hashlib
import io
import json
import math
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import torch
from torch import nn

from . import quadnets as qn

NETS = ("rejector", "recognet")


def load_split(quads: Path, split: str) -> dict:
    z = np.load(Path(quads) / f"quads-{split}.npz")
    return {k: z[k] for k in ("pixels", "label", "code", "source")} | {"meta": json.loads(str(z["meta"]))}


# ----------------------------------------------------------------------------- augmentation

_A, _B = qn.MARGIN - 0.5, qn.MARGIN - 0.5 + qn.INNER
_CORNERS = np.array([[_A, _A], [_B, _A], [_B, _B], [_A, _B]], np.float32)
_YY, _XX = np.mgrid[0 : qn.SIZE, 0 : qn.SIZE].astype(np.float32)


def _pinned_weight() -> np.ndarray:
    d = np.min(np.stack([np.hypot(_XX - x, _YY - y) for x, y in _CORNERS]), axis=0)
    return np.clip(d / 16.0, 0, 1).astype(np.float32)


_PIN = _pinned_weight()


def _elastic(rng, img: np.ndarray, amp: float, pinned: bool) -> np.ndarray:
    """Smooth random displacement (a 4×4 control grid, bicubic), zero at the corners when pinned."""
    f = [
        cv2.resize(rng.normal(0, amp, (4, 4)).astype(np.float32), (qn.SIZE, qn.SIZE), interpolation=cv2.INTER_CUBIC)
        for _ in range(2)
    ]
    if pinned:
        f = [g * _PIN for g in f]
    return cv2.remap(img, _XX + f[0], _YY + f[1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)


def _photometric(rng, img: np.ndarray, strength: float) -> np.ndarray:
    x = img.astype(np.float32) / 255.0
    if rng.random() < 0.5:
        x = cv2.GaussianBlur(x, (0, 0), rng.uniform(0.3, 1.0 + 1.5 * strength))
    x = np.clip(x, 0, 1) ** math.exp(rng.uniform(-0.4, 0.4) * (1 + strength))
    x = (x - 0.5) * math.exp(rng.uniform(-0.5, 0.3) * (1 + strength)) + 0.5 + rng.uniform(-0.15, 0.15)
    x = x + rng.normal(0, rng.uniform(0, 0.02 + 0.03 * strength), x.shape)
    return np.clip(x, 0, 1).astype(np.float32)


def _homography_jitter(rng, img: np.ndarray, frac: float) -> np.ndarray:
    src = _CORNERS
    dst = src + rng.normal(0, frac * qn.INNER, (4, 2)).astype(np.float32)
    ang = rng.uniform(-0.15, 0.15)
    c = qn.SIZE / 2 - 0.5
    rot = np.array([[math.cos(ang), -math.sin(ang)], [math.sin(ang), math.cos(ang)]], np.float32)
    dst = (dst - c) @ rot.T * math.exp(rng.uniform(-0.08, 0.08)) + c
    h = cv2.getPerspectiveTransform(src, dst.astype(np.float32))
    return cv2.warpPerspective(img, h, (qn.SIZE, qn.SIZE), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)


SYNTHETIC_FRACTION = 0.3  # RejectorNet samples drawn from the synthetic squares (positives) when given


def _dark_seam(rng, img: np.ndarray, dist: np.ndarray, max_width: float) -> np.ndarray:
    """``img`` (float) darkened along an occluding contour, ``dist`` its signed distance in px: a seam of 0 to
    ``max_width`` px (none under 0.3), 50-100 % dark at the contour (the occluder's shading); as bytes."""
    width = rng.uniform(0.0, max_width)
    if width > 0.3:
        seam = np.clip(1.0 - np.abs(dist) / width, 0.0, 1.0)
        img = img * (1.0 - seam * rng.uniform(0.5, 1.0))
    return np.clip(img, 0, 255).astype(np.uint8)


def mixed_square(rng, upper: np.ndarray, lower: np.ndarray) -> np.ndarray:
    """A mixed quad (a negative): two upright white squares' rectifications joined along a line across the square,
    the upper one's above it, the lower one's below, as the rectification of a candidate whose two top corners lie
    on an occluding surface and whose two bottom corners on the surface behind it (its white square partly hidden):
    both white inside, every corner a true X-junction, the code cut. The line crosses at 15-65 % of the side, tilted
    by up to 12 degrees, the lower part shifted by up to 6 px along it, with a dark seam of 0-6 px (the occluder's
    shading at its contour)."""
    ys = qn.MARGIN + rng.uniform(0.15, 0.65) * qn.INNER
    slope = math.tan(math.radians(rng.uniform(-12.0, 12.0)))
    line = ys + slope * (_XX - qn.SIZE / 2)
    shift = np.float32([[1, 0, rng.uniform(-6.0, 6.0)], [0, 1, 0]])
    low = cv2.warpAffine(lower, shift, (qn.SIZE, qn.SIZE), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    return _dark_seam(rng, np.where(_YY < line, upper, low).astype(np.float32), _YY - line, 6.0)


def substituted_square(rng, square: np.ndarray, occluder: np.ndarray) -> np.ndarray:
    """A corner substitution (a negative): the rectification of a candidate one of whose corners is hidden behind an
    occluding surface, the occluder's own junction next to it standing in. ``square``'s content is warped as the
    rectification from the stand-in (its true corner 8-14 px, 3-5 image px, away from where the candidate puts it);
    beyond a line across that corner (the contour, between the corner and the square's centre, covering the true
    corner) lies ``occluder``, shifted so that its own corner of that kind sits on the candidate's corner, with a dark
    seam of 0-4 px. Every corner is an X-junction of the right polarity; one corner of the white square is cut off."""
    k = int(rng.integers(4))
    corner = _CORNERS[k]
    centre = np.float32([qn.SIZE / 2 - 0.5, qn.SIZE / 2 - 0.5])
    ang = rng.uniform(0, 2 * math.pi)
    delta = rng.uniform(8.0, 14.0) * np.float32([math.cos(ang), math.sin(ang)])
    dst = _CORNERS.copy()
    dst[k] = corner - delta  # where the true corner shows in the candidate's rectification
    h = cv2.getPerspectiveTransform(_CORNERS, dst.astype(np.float32))
    warped = cv2.warpPerspective(square, h, (qn.SIZE, qn.SIZE), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    shift = np.float32([[1, 0, rng.uniform(-1.0, 1.0)], [0, 1, rng.uniform(-1.0, 1.0)]])
    occ = cv2.warpAffine(occluder, shift, (qn.SIZE, qn.SIZE), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    # the contour: normal about the direction from the centre to the corner, far enough in to cover both corners
    out_dir = (corner - centre) / np.linalg.norm(corner - centre)
    turn = math.radians(rng.uniform(-35.0, 35.0))
    nrm = np.float32([[math.cos(turn), -math.sin(turn)], [math.sin(turn), math.cos(turn)]]) @ out_dir
    cover = min(float(nrm @ (corner - centre)), float(nrm @ (dst[k] - centre))) - rng.uniform(4.0, 16.0)
    side = (_XX - centre[0]) * nrm[0] + (_YY - centre[1]) * nrm[1] - cover  # > 0: the occluder
    return _dark_seam(rng, np.where(side > 0, occ, warped).astype(np.float32), side, 4.0)


def rejector_batch(
    rng, d: dict, idx: np.ndarray, augment: bool, synthetic=None, mixed: float = 0.0, substituted: float = 0.0
):
    """Images and 4-way upright targets; with synthetic given, SYNTHETIC_FRACTION of the samples are
    synthetic upright squares (many more glyph shapes for the orientation decision); ``mixed`` of them are
    :func:`mixed_square` negatives and ``substituted`` of them :func:`substituted_square` negatives, made from two
    of the split's positives (``d["positives"]``)."""
    x = np.empty((len(idx), 1, qn.SIZE, qn.SIZE), np.float32)
    y = np.zeros((len(idx), 4), np.float32)
    pos = d.get("positives")
    for n, i in enumerate(idx):
        u = rng.random() if (mixed > 0 or substituted > 0) and pos is not None and len(pos) > 1 else 1.0
        if u < mixed + substituted:
            ja, jb = rng.choice(pos, 2, replace=False)
            a, b = (np.rot90(d["pixels"][j], int(d["label"][j])) for j in (ja, jb))
            img, lab = (mixed_square(rng, a, b) if u < mixed else substituted_square(rng, a, b)), -1
        elif synthetic is not None and rng.random() < SYNTHETIC_FRACTION:
            img, lab = synthetic[rng.integers(len(synthetic))], 0
        else:
            img, lab = d["pixels"][i], int(d["label"][i])
        k = int(rng.integers(4)) if augment else 0
        img = np.rot90(img, k)
        if augment:
            img = np.ascontiguousarray(img)
            if rng.random() < 0.5:
                img = _elastic(rng, img, rng.uniform(0.5, 3.0), pinned=True)
            x[n, 0] = _photometric(rng, img, 0.0)
        else:
            x[n, 0] = img.astype(np.float32) / 255.0
        if lab >= 0:
            y[n, (lab - k) % 4] = 1.0
    return torch.from_numpy(x), torch.from_numpy(y)


REJECT_FRACTION = 0.25  # RecogNet samples that must give an unsure (uniform) read


def recognet_batch(rng, pix: np.ndarray, codes: np.ndarray, idx: np.ndarray, augment: bool, negatives=None):
    """Images and codes (N, 2); code -1 marks a 'reject' sample (target: the uniform distribution):
    with negatives given, REJECT_FRACTION of the samples are an upright square turned by 90°, 180°
    (most often: RejectorNet's likeliest mistake) or 270°, or an invalid candidate."""
    x = np.empty((len(idx), 1, qn.SIZE, qn.SIZE), np.float32)
    y = codes[idx].astype(np.int64)
    for n, i in enumerate(idx):
        img = pix[i]
        if negatives is not None and rng.random() < REJECT_FRACTION:
            y[n] = -1
            if rng.random() < 0.5 or len(negatives) == 0:
                img = np.rot90(img, 2 if rng.random() < 0.6 else int(rng.choice([1, 3])))
            else:
                img = np.rot90(negatives[rng.integers(len(negatives))], int(rng.integers(4)))
        if augment:
            img = np.ascontiguousarray(img)
            if rng.random() < 0.8:
                img = _homography_jitter(rng, img, rng.uniform(0.0, 0.03))
            if rng.random() < 0.4:
                img = _elastic(rng, img, rng.uniform(0.5, 3.0), pinned=False)
            x[n, 0] = _photometric(rng, img, 0.5)
        else:
            x[n, 0] = img.astype(np.float32) / 255.0
    return torch.from_numpy(x), torch.from_numpy(y)


def recognet_loss(logits: torch.Tensor, y: torch.Tensor, smoothing: float = 0.05) -> torch.Tensor:
    """Cross-entropy of both heads against the code (label-smoothed), or the uniform distribution
    for reject samples (y = -1)."""
    logp = torch.log_softmax(logits, dim=2)  # (N, 2, A)
    a = logits.shape[2]
    target = torch.full_like(logp, 1.0 / a)
    ok = y >= 0
    onehot = torch.nn.functional.one_hot(y.clamp(min=0), a).to(logp.dtype)
    target = torch.where(ok[..., None], onehot * (1 - smoothing) + smoothing / a, target)
    return -(target * logp).sum(2).mean() * 2


def distillation_loss(logits: torch.Tensor, teacher: torch.Tensor, temperature: float = 2.0) -> torch.Tensor:
    """KL(teacher || student) of both heads' softmax at ``temperature``, times temperature² (so its gradient
    keeps the label loss's scale), summed over the heads and averaged over the batch like recognet_loss."""
    t = float(temperature)
    pt = torch.softmax(teacher / t, dim=2)
    kl = (pt * (torch.log_softmax(teacher / t, dim=2) - torch.log_softmax(logits / t, dim=2))).sum(2)
    return kl.mean() * 2 * t * t


def _load_recorded(path: Path):
    """A RecogNet file and its training record ``<file>.json`` beside it: (model, record), SHA-256 checked."""
    rec = Path(path).with_suffix(".json")
    if not rec.is_file():
        raise FileNotFoundError(f"{path}: no training record {rec} beside it")
    info = json.loads(rec.read_text())
    if info.get("net") != "recognet":
        raise ValueError(f"{rec}: net {info.get('net')!r}, want a RecogNet or an ensemble of them")
    return qn.load(path, qn.RECOGNET_FORMAT, info.get("sha256", "")), info


def load_init(path: Path, net: str):
    """The weights of a training checkpoint (``--init``: fine-tuning starts from them with a new optimizer and
    schedule): ``<net>-last.pt`` of an earlier run's ``--work`` folder. The exported files cannot serve: they
    are frozen, with batch norm folded into the convolutions. Returns (state dict, a record of it)."""
    path = Path(path)
    if net != "recognet":
        raise ValueError(f"--init fine-tunes a RecogNet, not a {net}")
    data = path.read_bytes()
    try:
        ck = torch.load(io.BytesIO(data), map_location="cpu", weights_only=False)
    except Exception as e:  # noqa: BLE001 - torch raises many kinds for a file that is no checkpoint
        raise ValueError(f"--init {path}: not a training checkpoint ({type(e).__name__}: {e})") from None
    if not isinstance(ck, dict) or not isinstance(ck.get("model"), dict):
        raise ValueError(f"--init {path}: no 'model' state dict (give the <net>-last.pt of a --work folder)")
    return ck["model"], {"file": str(path), "sha256": hashlib.sha256(data).hexdigest(), "steps": ck.get("step")}


def load_teacher(path: Path):
    """A RecogNet or ensemble file with its training record ``<file>.json`` beside it (SHA-256 checked):
    (the model, a summary of the record for the student's)."""
    path = Path(path)
    model, info = _load_recorded(path)
    summary = {
        "file": str(path),
        "sha256": info.get("sha256"),
        "ensemble": bool(info.get("ensemble")),
        "members": [m.get("sha256") for m in info.get("members", [])],
        "metrics": info.get("metrics", {}),
    }
    return model, summary


def upright(d: dict):
    """Upright images and codes of the positives of a split."""
    keep = np.flatnonzero(d["label"] >= 0)
    pix = np.stack([np.rot90(d["pixels"][i], int(d["label"][i])) for i in keep]) if len(keep) else d["pixels"][:0]
    return np.ascontiguousarray(pix), d["code"][keep]


# ----------------------------------------------------------------------------- metrics


def rejector_metrics(model, d: dict, min_upright=0.5, max_other=0.5) -> dict:
    """Candidate-level decisions of the plugin's rule (quadnets.classify step 2) on a split."""
    keep = d["label"] != -2
    lab = d["label"][keep].astype(int)
    model.eval()
    p = 1 / (1 + np.exp(-qn._run(model, d["pixels"][keep], 512).astype(np.float64)))
    best = p.argmax(1)
    pb = p[np.arange(len(p)), best]
    other = np.where(np.eye(4, dtype=bool)[best], -1, p).max(1)
    acc = (pb >= min_upright) & (other < max_other)
    pos = lab >= 0
    return {
        "positives": int(pos.sum()),
        "negatives": int((~pos).sum()),
        "tp": int((acc & pos & (best == lab)).sum()),
        "wrong_orientation": int((acc & pos & (best != lab)).sum()),
        "fp": int((acc & ~pos).sum()),
        "recall": float((acc & pos & (best == lab)).sum() / max(pos.sum(), 1)),
        "fp_rate": float((acc & ~pos).sum() / max((~pos).sum(), 1)),
    }


def recognet_metrics(model, pix: np.ndarray, codes: np.ndarray, min_conf=0.9) -> dict:
    """Reading accuracy on upright squares, and how often a square turned by 180° / 90° is still
    read with confidence >= min_conf (it should not be)."""
    model.eval()
    ch, conf = qn._read(model, pix, 512)
    right = (ch == codes).all(1)
    acc = conf >= min_conf
    _, conf180 = qn._read(model, np.rot90(pix, 2, axes=(1, 2)), 512)
    _, conf90 = qn._read(model, np.rot90(pix, 1, axes=(1, 2)), 512)
    return {
        "accepted_turned_180": int((conf180 >= min_conf).sum()),
        "accepted_turned_90": int((conf90 >= min_conf).sum()),
        "n": len(codes),
        "accuracy": float(right.mean()) if len(codes) else 0.0,
        "accepted": int(acc.sum()),
        "accepted_wrong": int((acc & ~right).sum()),
        "accepted_accuracy": float(right[acc].mean()) if acc.any() else 0.0,
    }


def classifier_metrics(rejector, recognet, d: dict, options: qn.ClassifyOptions | None = None) -> dict:
    """Both networks through the plugin's rule (quadnets.classify) on the run-time candidates of a
    split (not the extra truth / displaced samples): per valid quad correct / wrong / rejected,
    and invalid candidates accepted."""
    cand = np.flatnonzero(~np.char.endswith(d["source"], ":truth") & ~np.char.endswith(d["source"], ":displaced"))
    cand = cand[d["label"][cand] != -2]
    pix = np.repeat(d["pixels"][cand][:, None], 4, axis=1)  # classify reads orientation 0 only
    res = {i: (o, code) for i, o, code, _ in qn.classify(pix, rejector, recognet, options)}
    lab = d["label"][cand]
    codes = ["".join(qn.ALPHABET[c] for c in d["code"][k]) if d["code"][k][0] >= 0 else "" for k in cand]
    out = {"valid": int((lab >= 0).sum()), "invalid": int((lab < 0).sum())}
    out |= {"correct": 0, "wrong_code": 0, "wrong_orientation": 0, "rejected": 0, "false_accepts": 0}
    for k in range(len(cand)):
        r = res.get(k)
        if lab[k] < 0:
            out["false_accepts"] += r is not None
        elif r is None:
            out["rejected"] += 1
        elif r[0] != lab[k]:
            out["wrong_orientation"] += 1
        elif r[1] != codes[k]:
            out["wrong_code"] += 1
        else:
            out["correct"] += 1
    out["accuracy"] = out["correct"] / max(out["valid"], 1)
    return out


# ----------------------------------------------------------------------------- training


def train(
    net: str,
    quads: Path,
    out: Path,
    work: Path,
    steps: int,
    seed: int,
    batch: int,
    lr: float,
    threads: int,
    resume: bool,
    synthetic: Path | None,
    device: str = "cpu",
    augment: bool = True,
    real_fraction: float | None = None,
    teacher: Path | None = None,
    distill: float = 0.7,
    temperature: float = 2.0,
    init: Path | None = None,
    mixed: float = 0.0,
    substituted: float = 0.0,
) -> dict:
    if teacher is not None and net != "recognet":
        raise ValueError(f"--teacher distils a RecogNet, not a {net}")
    for name, v in (("--mixed-fraction", mixed), ("--substituted-fraction", substituted)):
        if v and net != "rejector":
            raise ValueError(f"{name} makes RejectorNet negatives, not {net} samples")
        if not 0.0 <= v < 1.0:
            raise ValueError(f"{name} {v} must lie in [0, 1)")
    if mixed + substituted >= 1.0:
        raise ValueError(f"--mixed-fraction {mixed} and --substituted-fraction {substituted} leave no positives")
    if not 0.0 <= distill <= 1.0 or not temperature > 0:
        raise ValueError(f"distillation weight {distill} must be in [0, 1] and temperature {temperature} > 0")
    # the teacher is read (and its SHA-256 checked) before any data or training
    teacher_model, teacher_info = load_teacher(teacher) if teacher is not None else (None, None)
    init_state, init_info = load_init(init, net) if init is not None else (None, None)
    torch.manual_seed(seed)
    torch.set_num_threads(threads)
    rng = np.random.default_rng(seed)
    tr, va = load_split(quads, "train"), load_split(quads, "val")
    te = load_split(quads, "test") if (Path(quads) / "quads-test.npz").is_file() else None
    draw_p = None  # RecogNet: uniform over real + synthetic squares, or real ones with probability real_fraction
    if net == "rejector":
        model = qn.RejectorNet()
        train_idx = np.flatnonzero(tr["label"] != -2)
        tr["positives"] = np.flatnonzero(tr["label"] >= 0)
        syn_pix = np.load(synthetic)["pixels"] if synthetic is not None else None
    else:
        model = qn.RecogNet()
        pix, codes = upright(tr)
        n_real = len(codes)
        if synthetic is not None:
            z = np.load(synthetic)
            pix, codes = np.concatenate([pix, z["pixels"]]), np.concatenate([codes, z["code"]])
        train_idx = np.arange(len(codes))
        if real_fraction is not None and 0 < n_real < len(codes):
            draw_p = np.where(train_idx < n_real, real_fraction / n_real, (1 - real_fraction) / (len(codes) - n_real))
        va_pix, va_codes = upright(va)
        negatives = tr["pixels"][tr["label"] == -1]
    if init_state is not None:
        try:
            model.load_state_dict(init_state)
        except RuntimeError as e:
            raise ValueError(f"--init {init}: its weights do not fit a default {net}: {e}") from None
    model.to(device)
    opt = torch.optim.AdamW(model.parameters(), lr=lr, weight_decay=1e-4)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=lr, total_steps=steps, pct_start=0.1)
    work.mkdir(parents=True, exist_ok=True)
    ckpt = work / f"{net}-last.pt"
    start, t_prev = 0, 0.0
    if resume and ckpt.is_file():
        s = torch.load(ckpt, weights_only=False)
        model.load_state_dict(s["model"])
        opt.load_state_dict(s["opt"])
        sched.load_state_dict(s["sched"])
        rng = s["rng"]
        start, t_prev = s["step"], s["seconds"]
        torch.set_rng_state(s["torch_rng"])
        print(f"[train {net}] resumed at step {start}", file=sys.stderr)
    bce = nn.BCEWithLogitsLoss()
    t0 = time.time() - t_prev
    losses = []
    for step in range(start, steps):
        model.train()
        idx = rng.choice(train_idx, batch) if draw_p is None else rng.choice(train_idx, batch, p=draw_p)
        if net == "rejector":
            x, y = rejector_batch(rng, tr, idx, augment, syn_pix, mixed, substituted)
            loss = bce(model(x.to(device)), y.to(device))
        else:
            x, y = recognet_batch(rng, pix, codes, idx, augment, negatives)
            logits = model(x.to(device))
            loss = recognet_loss(logits, y.to(device))
            if teacher_model is not None:
                with torch.no_grad():
                    soft = teacher_model(x).to(device)
                loss = (1 - distill) * loss + distill * distillation_loss(logits, soft, temperature)
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
        losses.append(float(loss.detach()))
        if (step + 1) % 100 == 0 or step + 1 == steps:
            el = time.time() - t0
            rate = (step + 1 - start) / max(el - t_prev, 1e-9)
            msg = (
                f"[train {net}] step {step + 1}/{steps} loss {np.mean(losses[-100:]):.4f} "
                f"{rate:.1f} it/s ETA {(steps - step - 1) / rate:.0f} s"
            )
            if (step + 1) % 1000 == 0 or step + 1 == steps:
                model.cpu()
                m = rejector_metrics(model, va) if net == "rejector" else recognet_metrics(model, va_pix, va_codes)
                model.to(device)
                msg += f" val {m}"
                torch.save(
                    {
                        "model": model.state_dict(),
                        "opt": opt.state_dict(),
                        "sched": sched.state_dict(),
                        "rng": rng,
                        "step": step + 1,
                        "seconds": el,
                        "torch_rng": torch.get_rng_state(),
                    },
                    ckpt,
                )
            print(msg, file=sys.stderr, flush=True)
    seconds = time.time() - t0
    model.cpu().eval()
    info = {
        "net": net,
        "steps": steps,
        "batch": batch,
        "lr": lr,
        "seed": seed,
        "threads": threads,
        "seconds": round(seconds, 1),
        "loss_first": float(np.mean(losses[: max(1, min(50, len(losses) // 5))])) if losses else None,
        "loss_last": float(np.mean(losses[-max(1, min(50, len(losses) // 5)) :])) if losses else None,
        "channels": list(model.channels),
        "hidden": model.hidden,
        "parameters": int(sum(p.numel() for p in model.parameters())),
        "data": {"quads": str(quads), "train": tr["meta"], "val": va["meta"]},
        "command": "python -m suitcap.cnn.train_quadnets " + " ".join(sys.argv[1:]),
    }
    if init_info is not None:
        info["init"] = init_info
    if net == "rejector":
        info["metrics"] = {"val": rejector_metrics(model, va)} | ({"test": rejector_metrics(model, te)} if te else {})
        if syn_pix is not None:
            info["data"]["synthetic"] = int(len(syn_pix))
            info["data"]["synthetic_fraction"] = SYNTHETIC_FRACTION
        info["data"]["mixed_fraction"] = mixed
        info["data"]["substituted_fraction"] = substituted
        sha = qn.export_rejector(model, out / "rejector.pt")
    else:
        info["data"]["real_positives"] = int(n_real)
        info["data"]["synthetic"] = int(len(codes) - n_real)
        info["data"]["real_fraction"] = real_fraction
        if teacher_info is not None:
            info["distillation"] = teacher_info | {"weight": distill, "temperature": temperature}
        if synthetic is not None and "meta" in z.files:
            sm = json.loads(str(z["meta"]))
            info["data"]["synthetic_pool"] = {
                "fonts": len(sm.get("pool", [])),
                "fraction": sm.get("pool_fraction", 0.0),
                "shape_aug": bool(sm.get("shape_aug", False)),
                "command": sm.get("command", ""),
            }
        tp, tc = upright(te) if te else (None, None)
        info["metrics"] = {"val": recognet_metrics(model, va_pix, va_codes)} | (
            {"test": recognet_metrics(model, tp, tc)} if te else {}
        )
        sha = qn.export_recognet(model, out / "recognet.pt")
    info["sha256"] = sha
    info["file"] = f"{net}.pt"
    write_record(out / f"{net}.json", info)
    return info


def write_record(path: Path, info: dict) -> None:
    """A model's JSON record, written atomically (a temporary file beside it, then renamed)."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(info, indent=1))
    tmp.replace(path)


def ensemble(members: list[Path], quads: Path | None, out: Path) -> dict:
    """OUT/recognet.pt: the RecogNets ``members`` (TorchScript files, each with its training record
    ``<file>.json`` beside it) as one :class:`quadnets.RecogEnsemble`, and OUT/recognet.json with the
    members' records and the ensemble's metrics on the val / test squares of ``quads``. A member may be an
    ensemble (a shipped one, whose members' files are gone): it weighs as many members as it has, so the result
    is the flat ensemble of all of them, and its members' records are listed. The members are read before
    anything is written, so OUT may hold one of them."""
    infos, models, weights, parts = [], [], [], []
    for m in members:
        model, info = _load_recorded(Path(m))
        models.append(model)
        if info.get("ensemble"):
            if not info.get("members"):
                raise ValueError(f"{Path(m).with_suffix('.json')}: an ensemble record without its members")
            infos.extend(info["members"])
            weights.append(len(info["members"]))
        else:
            infos.append(info)
            weights.append(1)
        parts.append({"file": str(m), "sha256": info.get("sha256"), "weight": weights[-1]})
    model = qn.RecogEnsemble(models, weights).eval()
    metrics = {}
    if quads is not None:
        for split in ("val", "test"):
            if (Path(quads) / f"quads-{split}.npz").is_file():
                pix, codes = upright(load_split(quads, split))
                metrics[split] = recognet_metrics(model, pix, codes)
    out.mkdir(parents=True, exist_ok=True)
    sha = qn.export_recognet(model, out / "recognet.pt")
    info = {
        "net": "recognet",
        "ensemble": True,
        "members": infos,
        "parts": parts,
        "parameters": int(sum(i["parameters"] for i in infos)),
        "quads": str(quads) if quads is not None else None,
        "metrics": metrics,
        "command": "python -m suitcap.cnn.train_quadnets " + " ".join(sys.argv[1:]),
        "sha256": sha,
        "file": "recognet.pt",
    }
    write_record(out / "recognet.json", info)
    return info


# ----------------------------------------------------------------------------- model card


def _row(split: str, m: dict, keys) -> str:
    return f"| {split} | " + " | ".join(f"{m[k]:.5f}" if isinstance(m[k], float) else str(m[k]) for k in keys) + " |"


def _synthetic_text(d: dict) -> str:
    if not d.get("synthetic"):
        return ""
    text = f"; {d['synthetic']} synthetic squares in the training glyph styles"
    pool = d.get("synthetic_pool") or {}
    if pool.get("fonts"):
        text += (
            f", {100 * pool['fraction']:.0f} % of them in one of {pool['fonts']} fonts of the font pool "
            "(`quaddata synthetic --font-pool`, the folders of the command below; the held-out styles' families "
            "left out)"
        )
    if pool.get("shape_aug"):
        text += ", all with the wider glyph randomisation and the motion blur of `quaddata synthetic --shape-aug`"
    if d.get("real_fraction") is not None:
        text += f"; studio squares drawn with probability {d['real_fraction']}"
    if pool.get("command"):
        text += f"\n- synthetic squares made by `{pool['command']}`"
    return text


def _capture_names(captures: list) -> str:
    """The captures' names; a long list as its first and last name and the count."""
    names = [c["name"] for c in captures]
    if len(names) <= 8:
        return ", ".join(names)
    return f"{names[0]} … {names[-1]} ({len(names)} captures)"


def _distillation_lines(i: dict) -> list[str]:
    t = i.get("distillation")
    if not t:
        return []
    kind = f"an ensemble of {len(t['members'])} RecogNets" if t.get("ensemble") else "a RecogNet"
    test = t.get("metrics", {}).get("test", {}).get("accuracy")
    return [
        f"- distilled from {kind} (SHA-256 `{t['sha256']}`"
        + (f", test accuracy {test:.4f}" if test is not None else "")
        + f"): loss = {1 - t['weight']:.2f} x label loss + {t['weight']:.2f} x its soft targets at temperature "
        f"{t['temperature']} (`--teacher`)"
    ]


def _init_lines(i: dict) -> list[str]:
    t = i.get("init")
    if not t:
        return []
    return [
        f"- fine-tuned from the checkpoint `{t['file']}` after {t.get('steps')} steps (SHA-256 `{t['sha256']}`): "
        "its weights, a new optimizer and schedule (`--init`)"
    ]


def _training_lines(i: dict) -> list[str]:
    """The model card's lines on how one network was trained (from its training record)."""
    d = i["data"]
    return [
        f"- SHA-256 `{i['sha256']}`, {i['parameters']} parameters, channels {i['channels']}, hidden {i['hidden']}",
        f"- command: `{i['command']}`",
        f"- seed {i['seed']}, {i['steps']} steps of {i['batch']}, AdamW one-cycle lr {i['lr']}, "
        f"{i['threads']} CPU thread(s), wall time {i['seconds']:.0f} s; loss {i['loss_first']:.4f} -> "
        f"{i['loss_last']:.4f}",
        "- data: candidate quads of the studio captures "
        + _capture_names(d["train"]["captures"])
        + f" (counts {d['train']['counts']})"
        + _synthetic_text(d),
        *_distillation_lines(i),
        *_init_lines(i),
        "- validation: " + _capture_names(d["val"]["captures"]),
        "- held out from training: the test actors, the motion `yoga` and the glyph styles `heldout` "
        "(urw-gothic-demi, rufscript)",
        "",
    ]


def model_card(out: Path) -> str:
    """MODEL_CARD.md of the quad classifiers from OUT/rejector.json and OUT/recognet.json."""
    lines = ["# RejectorNet and RecogNet (suitcap `cnn` quad classifier)", ""]
    lines += [
        "Signatures (also in each file's `suitcap.json` extra file): rejector `float32 [N, 1, 104, 104]` "
        "orientation-0 rectified candidates, grey in [0, 1] -> `float32 [N, 4]` upright logits (logit o: "
        "candidate corner o is the code's top-left); recognet `float32 [N, 1, 104, 104]` upright squares -> "
        "`float32 [N, 2, 25]` character logits over the alphabet `1234567ABCDEFGJKLMPQRTUVY`. "
        "See suitcap.cnn.quadnets and docs/cnn.md.",
        "",
    ]
    for net in NETS:
        f = Path(out) / f"{net}.json"
        if not f.is_file():
            continue
        i = json.loads(f.read_text())
        lines += [f"## {net}.pt", ""]
        if i.get("ensemble"):
            lines += [
                f"- SHA-256 `{i['sha256']}`, an ensemble of {len(i['members'])} RecogNets "
                f"({i['parameters']} parameters together): the mean of the members' log-probabilities per head",
                f"- command: `{i['command']}`",
            ]
            if any(p.get("weight", 1) != 1 for p in i.get("parts", [])):
                lines += [
                    "- built from "
                    + " and ".join(f"`{p['sha256']}` (weight {p['weight']})" for p in i["parts"])
                    + ": an ensemble weighs as many members as it has, so this is the flat mean over all members",
                ]
            lines += [""]
            for k, m in enumerate(i["members"]):
                lines += [f"### member {k + 1}", ""] + _training_lines(m)
        else:
            lines += _training_lines(i)
        if net == "rejector":
            keys = ["positives", "negatives", "tp", "wrong_orientation", "fp", "recall", "fp_rate"]
            lines += ["Candidate-level decisions (min_upright 0.5, max_other 0.5):", ""]
        else:
            keys = ["n", "accuracy", "accepted", "accepted_wrong", "accepted_accuracy"]
            lines += ["Upright valid squares (accepted: weaker head >= 0.9):", ""]
        lines += ["| split | " + " | ".join(keys) + " |", "|---" * (len(keys) + 1) + "|"]
        lines += [_row(s, m, keys) for s, m in i["metrics"].items()]
        lines += [""]
    text = "\n".join(lines)
    tmp = Path(out) / "MODEL_CARD.md.tmp"
    tmp.write_text(text)
    tmp.replace(Path(out) / "MODEL_CARD.md")
    return text


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m suitcap.cnn.train_quadnets", description=__doc__.split("\n")[0])
    ap.add_argument(
        "net",
        choices=(*NETS, "ensemble", "card"),
        help="the network to train; ensemble: OUT/recognet.pt from the RecogNets --members; "
        "card: write OUT/MODEL_CARD.md",
    )
    ap.add_argument(
        "--members", type=Path, nargs="+", help="ensemble: RecogNet (or ensemble) files, each with its .json beside it"
    )
    ap.add_argument("--quads", type=Path, help="folder with quads-train/val/test.npz (quaddata)")
    ap.add_argument("--synthetic", type=Path, help="synthetic squares npz (RecogNet)")
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--work", type=Path, default=Path("build/cnn/quadnets"))
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument(
        "--mixed-fraction",
        type=float,
        default=0.0,
        help="RejectorNet: share of the samples that are mixed quads made from two positives (mixed_square), "
        "negatives (default 0)",
    )
    ap.add_argument(
        "--substituted-fraction",
        type=float,
        default=0.0,
        help="RejectorNet: share of the samples that are corner substitutions at an occluding contour made from two "
        "positives (substituted_square), negatives (default 0)",
    )
    ap.add_argument("--batch", type=int, default=128)
    ap.add_argument("--lr", type=float, default=3e-3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--resume", action="store_true")
    ap.add_argument(
        "--teacher",
        type=Path,
        help="RecogNet: distil this RecogNet or ensemble (its .json beside it) into the network trained",
    )
    ap.add_argument(
        "--init",
        type=Path,
        help="RecogNet: start from the weights of this training checkpoint (an earlier --work folder's "
        "recognet-last.pt): fine-tuning, with a new optimizer and schedule",
    )
    ap.add_argument("--distill", type=float, default=0.7, help="with --teacher: weight of the teacher's soft targets")
    ap.add_argument("--temperature", type=float, default=2.0, help="with --teacher: softmax temperature")
    ap.add_argument(
        "--real-fraction",
        type=float,
        help="RecogNet: draw the studio's squares with this probability, the synthetic ones otherwise "
        "(default: uniformly over both)",
    )
    a = ap.parse_args(argv)
    if a.net == "card":
        print(model_card(a.out))
        return 0
    if a.net == "ensemble":
        if not a.members or len(a.members) < 2:
            ap.error("ensemble: give at least two --members")
        try:
            info = ensemble(a.members, a.quads, a.out)
        except (OSError, ValueError) as e:
            print(f"train_quadnets ensemble: {e}", file=sys.stderr)
            return 2
        print(json.dumps(info["metrics"], indent=1))
        print(f"{a.out / info['file']}  sha256 {info['sha256']}")
        return 0
    if a.quads is None:
        ap.error("--quads is required to train")
    try:
        info = train(
            a.net, a.quads, a.out, a.work, a.steps, a.seed, a.batch, a.lr, a.threads, a.resume, a.synthetic, a.device,
            real_fraction=a.real_fraction, teacher=a.teacher, distill=a.distill, temperature=a.temperature,
            init=a.init, mixed=a.mixed_fraction, substituted=a.substituted_fraction,
        )  # fmt: skip
    except (OSError, ValueError) as e:
        print(f"train_quadnets {a.net}: {e}", file=sys.stderr)
        return 2
    print(json.dumps(info["metrics"], indent=1))
    print(f"{a.out / info['file']}  sha256 {info['sha256']}  ({info['seconds']:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
