"""RejectorNet and RecogNet: the quad classifiers (paper §3.2, appendix A.2), their TorchScript
export and the reference implementation of the `cnn` quad-classifier plugin's decision rule.

Both networks read the run-time candidate generator's rectified 104×104 images (a 64×64 white
square with a 20 px margin showing its neighbours; ``suitcap._core.candidate_quads``).

**RejectorNet** answers, for each of the four orientations of a candidate, "is this a valid
white square whose code is upright when candidate corner o is put at the top-left, with all
four corners in place and the code legible?". The four orientations of a candidate are exact
90° rotations of one another (orientation o = ``np.rot90(orientation 0, o)``), so instead of
running a binary classifier four times (the paper) it reads orientation 0 once and outputs
four logits, logit o for orientation o — the same decision at a quarter of the cost, trained
with all four rotations as augmentation (docs/cnn.md measures it). The paper's bottleneck was
exactly this network on too many candidates.

**RecogNet** reads the two characters of an upright square: two 25-way heads.

Both take grey values in [0, 1] and normalise each image themselves (zero mean, unit
standard deviation), so exposure does not matter to the caller, and start by averaging 2×2
pixels: in 4000×2160 frames the inner square is 18–30 px wide, so the 64 px rectified square
is already a 2–3× upsampling and 52×52 loses nothing.

Signatures (v1; also in each file's ``suitcap.json`` extra file, checked by the plugin):

```
rejector:  forward(x: float32 [N, 1, 104, 104] orientation-0 images) -> float32 [N, 4] logits
recognet:  forward(x: float32 [N, 1, 104, 104] upright images)      -> float32 [N, 2, 25] logits
```
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

ALPHABET = "1234567ABCDEFGJKLMPQRTUVY"
SIZE, INNER, MARGIN = 104, 64, 20
REJECTOR_FORMAT, RECOGNET_FORMAT, VERSION = "suitcap.rejector", "suitcap.recognet", 1


class _Normalise(nn.Module):
    """Per-image zero mean / unit std, then 2×2 average pooling (104 → 52)."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = nn.functional.avg_pool2d(x, 2)
        m = x.mean(dim=(2, 3), keepdim=True)
        s = x.std(dim=(2, 3), keepdim=True)
        return (x - m) / (s + 0.02)


def _block(cin: int, cout: int) -> list[nn.Module]:
    return [
        nn.Conv2d(cin, cout, 3, padding=1, bias=False),
        nn.BatchNorm2d(cout),
        nn.ReLU(inplace=True),
        nn.MaxPool2d(2),
    ]


class RejectorNet(nn.Module):
    """52² → 26² → 13² → 6² conv blocks, then 4 upright logits. ~2 M MAC per candidate."""

    def __init__(self, channels=(12, 24, 32), hidden=48):
        super().__init__()
        c1, c2, c3 = channels
        self.channels, self.hidden = tuple(channels), hidden
        self.pre = _Normalise()
        self.features = nn.Sequential(*_block(1, c1), *_block(c1, c2), *_block(c2, c3))
        self.head = nn.Sequential(nn.Flatten(), nn.Linear(c3 * 36, hidden), nn.ReLU(inplace=True), nn.Linear(hidden, 4))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.features(self.pre(x)))


class RecogNet(nn.Module):
    """The central 80² of the upright image (the square and 8 px around it) averaged to 40², three
    conv blocks (40² → 20² → 10² → 5²), one more 3×3 conv at 5², then two 25-way heads (first,
    second character). ~15 M multiply-adds per square.

    Trained to read upright codes and to be unsure (uniform output) on anything else — a square
    turned by 90°, 180° or 270°, or an invalid candidate — so a wrong orientation from RejectorNet
    gets a low code confidence and is rejected instead of mislabeling four corners.
    """

    def __init__(self, channels=(32, 64, 96, 128), hidden=256, dropout=0.2, n_classes=25):
        super().__init__()
        c1, c2, c3, c4 = channels
        self.channels, self.hidden, self.n_classes = tuple(channels), hidden, n_classes
        self.crop = 12  # pixels cut off each side of the 104² input
        self.pre = _Normalise()
        tail = [nn.Conv2d(c3, c4, 3, padding=1, bias=False), nn.BatchNorm2d(c4), nn.ReLU(inplace=True)]
        self.features = nn.Sequential(*_block(1, c1), *_block(c1, c2), *_block(c2, c3), *tail)
        self.trunk = nn.Sequential(
            nn.Flatten(), nn.Dropout(dropout), nn.Linear(c4 * 25, hidden), nn.ReLU(inplace=True), nn.Dropout(dropout)
        )
        self.heads = nn.Linear(hidden, 2 * n_classes)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = x[:, :, self.crop : x.shape[2] - self.crop, self.crop : x.shape[3] - self.crop]
        return self.heads(self.trunk(self.features(self.pre(x)))).view(-1, 2, self.n_classes)


class RecogEnsemble(nn.Module):
    """Several RecogNets as one: the (weighted) mean of their log-probabilities, per head. The output is a log
    of the normalised (weighted) geometric mean of the members' softmax, so the plugin's softmax of it is that
    mean. A member may be an ensemble itself: with its number of members as its weight, the result is the flat
    ensemble of all of them (the per-head normalisation of its output cancels in the softmax). The signature is
    RecogNet's; the cost is the members' together."""

    def __init__(self, members, weights=None):
        super().__init__()
        if len(members) < 2:
            raise ValueError(f"an ensemble needs at least two members, got {len(members)}")
        w = [1.0] * len(members) if weights is None else [float(v) for v in weights]
        if len(w) != len(members) or not all(v > 0 and math.isfinite(v) for v in w):
            raise ValueError(f"ensemble weights {weights!r}: one positive weight per member")
        self.members = nn.ModuleList(members)
        self.n_members = len(members)
        self.weights = [v / sum(w) for v in w]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out = torch.zeros(0)
        first = True
        for k, m in enumerate(self.members):
            lp = torch.log_softmax(m(x), dim=2) * self.weights[k]
            out = lp if first else out + lp
            first = False
        return out


# ----------------------------------------------------------------------------- export / load


def _meta(fmt: str) -> dict:
    m = {"format": fmt, "version": VERSION, "size": SIZE, "inner": INNER, "margin": MARGIN}
    if fmt == RECOGNET_FORMAT:
        m["alphabet"] = ALPHABET
    return m


def _export(model: nn.Module, path, fmt: str) -> str:
    model = model.eval()
    scripted = torch.jit.freeze(torch.jit.script(model))
    buf = io.BytesIO()
    torch.jit.save(scripted, buf, _extra_files={"suitcap.json": json.dumps(_meta(fmt))})
    data = buf.getvalue()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)
    return hashlib.sha256(data).hexdigest()


def export_rejector(model: RejectorNet, path) -> str:
    """Write TorchScript (frozen, batch norm folded) with its suitcap.json; returns the SHA-256."""
    return _export(model, path, REJECTOR_FORMAT)


def export_recognet(model: RecogNet | RecogEnsemble, path) -> str:
    return _export(model, path, RECOGNET_FORMAT)


def load(path, fmt: str, sha256: str = ""):
    """A TorchScript quad classifier, checked like the plugin does (SHA-256, format, layout)."""
    path = Path(path)
    data = path.read_bytes()
    if sha256 and hashlib.sha256(data).hexdigest() != sha256:
        raise ValueError(f"{path}: SHA-256 {hashlib.sha256(data).hexdigest()} is not the expected {sha256}")
    extra = {"suitcap.json": ""}
    m = torch.jit.load(io.BytesIO(data), map_location="cpu", _extra_files=extra)
    meta = json.loads(extra["suitcap.json"] or "{}")
    if meta.get("format") != fmt or meta.get("version") != VERSION:
        raise ValueError(f"{path}: suitcap.json format {meta.get('format')!r} v{meta.get('version')}, want {fmt} v1")
    for k, v in (("size", SIZE), ("inner", INNER), ("margin", MARGIN)):
        if meta.get(k) != v:
            raise ValueError(f"{path}: suitcap.json {k} = {meta.get(k)!r}, the candidate generator uses {v}")
    return m.eval()


# ----------------------------------------------------------------------------- the decision rule


@dataclass
class ClassifyOptions:
    min_upright: float = 0.5  # rejector probability of the best orientation
    max_other: float = 0.5  # ... and of the other orientations (the perpendicular ones with half_turn) below this
    min_code_confidence: float = 0.9  # the weaker head's softmax probability
    # RecogNet decides between the rejector's orientation and its half turn (the rejector's
    # likeliest mistake): it reads both, keeps the surer read, and the other read must be unsure.
    half_turn: bool = True
    max_flipped: float = 0.5  # RecogNet confidence of the other half turn must stay below this
    # also return the valid squares whose read failed, with code "" (the labeling stage may label them)
    report_unread: bool = False
    batch: int = 512


def _run(model, x: np.ndarray, batch: int) -> np.ndarray:
    outs = []
    with torch.inference_mode():
        for s in range(0, len(x), batch):
            t = torch.from_numpy(np.ascontiguousarray(x[s : s + batch], np.float32) / 255.0)[:, None]
            outs.append(model(t).numpy())
    return np.concatenate(outs) if outs else np.zeros((0,), np.float32)


def _read(recognet, images: np.ndarray, batch: int):
    """(characters (n, 2), confidence (n,) = the weaker head's softmax probability)."""
    logits = _run(recognet, images, batch).astype(np.float64)
    e = np.exp(logits - logits.max(axis=2, keepdims=True))
    prob = e / e.sum(axis=2, keepdims=True)
    return prob.argmax(axis=2), prob.max(axis=2).min(axis=1)


def classify(pixels: np.ndarray, rejector, recognet, options: ClassifyOptions | None = None):
    """The `cnn` quad classifier plugin's rule on (N, 4, S, S) uint8 candidates (orientation 0 is read).

    1. RejectorNet on orientation 0 -> p[i, o] = sigmoid(logit o); o* = argmax (first on ties).
    2. Read on iff p[o*] >= min_upright and every other orientation's p < max_other — with
       half_turn, only the two perpendicular ones (o* ± 1) count: the half turn o* + 2 is
       RecogNet's to decide.
    3. RecogNet reads orientation o* (and, with half_turn, o* + 2 as well): characters = argmax per
       head, confidence = the weaker head's probability. With half_turn the surer of the two reads
       wins (o* on ties) and the other must have confidence < max_flipped.
    4. Kept iff the confidence >= min_code_confidence; result confidence = p[o*] * confidence.
    5. With report_unread, the squares of step 2 whose read failed step 3 or 4 are returned as
       (candidate, o*, "", p[o*]).

    Returns [(candidate, orientation, code, confidence)] in candidate order, as the plugin does.
    """
    o = options or ClassifyOptions()
    pixels = np.asarray(pixels)
    if len(pixels) == 0:
        return []
    p = 1.0 / (1.0 + np.exp(-_run(rejector, pixels[:, 0], o.batch).astype(np.float64)))
    best = np.argmax(p, axis=1)
    pb = p[np.arange(len(p)), best]
    excluded = np.eye(4, dtype=bool)[best]
    if o.half_turn:
        excluded |= np.eye(4, dtype=bool)[(best + 2) % 4]
    other = np.where(excluded, -1.0, p).max(axis=1)
    ok = np.flatnonzero((pb >= o.min_upright) & (other < o.max_other))
    if len(ok) == 0:
        return []
    ch, conf = _read(recognet, np.stack([np.rot90(pixels[i, 0], best[i]) for i in ok]), o.batch)
    orient = best[ok].copy()
    if o.half_turn:
        ch2, conf2 = _read(recognet, np.stack([np.rot90(pixels[i, 0], best[i] + 2) for i in ok]), o.batch)
        flip = conf2 > conf
        flipped_conf = np.where(flip, conf, conf2)
        ch = np.where(flip[:, None], ch2, ch)
        conf = np.where(flip, conf2, conf)
        orient = np.where(flip, (orient + 2) % 4, orient)
        keep = (conf >= o.min_code_confidence) & (flipped_conf < o.max_flipped)
    else:
        keep = conf >= o.min_code_confidence
    out = []
    for k, i in enumerate(ok):
        if keep[k]:
            out.append((int(i), int(orient[k]), ALPHABET[ch[k, 0]] + ALPHABET[ch[k, 1]], float(pb[i] * conf[k])))
        elif o.report_unread:
            out.append((int(i), int(best[i]), "", float(pb[i])))
    return out
