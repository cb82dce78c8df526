"""RecogNet adapted to one suit's glyph styles: the shipped reader fine-tuned on synthetic squares drawn in them.

    python -m suitcap.cnn.adapt --suit CAPTURE/suit.json --out OUT [--quads QUADS] [--steps 1500] [--n 60000]

A suit made by ``suitcap.studio.suitgen`` records the glyph style of every code (``codes[*].style``), and a printed
suit's font is known when it is designed, so the reader need not meet the suit's letters for the first time in the
capture. This command draws ``--n`` synthetic squares (``quaddata.synthetic_codes``) in the suit's styles (or in
``--style`` names), rebuilds the members of a frozen RecogNet or ensemble (``--recognet``; the shipped one by
default) as trainable RecogNets, fine-tunes each for ``--steps`` steps (AdamW, linear decay, batch norm kept at its
folded statistics) on those squares with RecogNet's training augmentation, and writes OUT/recognet.pt (the same
TorchScript format and ensemble weighting as the input), OUT/recognet.json and OUT/MODEL_CARD.md. With ``--quads`` (a
``quaddata generate`` folder) a share of each batch (``1 - --synthetic-fraction``) is the studio's rectified training
squares, whose invalid candidates also serve as reject samples, and the base and the adapted reader are scored on its
val / test squares. Each finished member is kept in ``--work``, so a rerun after an interruption goes on from there.

Use the result with ``quad_classifier.recognet_model: OUT/recognet.pt`` and its ``recognet_sha256`` (printed). It
reads the suit it was adapted to; the figures against unseen styles are the shipped reader's (docs/cnn.md).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch
from torch import nn

from . import quadnets as qn
from . import train_quadnets as tq

#: the largest |difference| of log-probabilities allowed between a frozen file and its rebuilt members
REBUILD_TOLERANCE = 1e-4


class AdaptError(ValueError):
    """A bad suit file, style name, model file or option."""


def suit_styles(path: Path) -> list[str]:
    """The glyph styles of a suit file's codes (``codes[*].style``), most used first."""
    path = Path(path)
    try:
        suit = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise AdaptError(f"{path}: cannot read the suit file ({type(e).__name__}: {e})") from None
    codes = suit.get("codes") if isinstance(suit, dict) else None
    if not isinstance(codes, list) or not codes:
        raise AdaptError(f"{path}: field 'codes' is missing or empty")
    count: dict[str, int] = {}
    for k, c in enumerate(codes):
        s = c.get("style") if isinstance(c, dict) else None
        if s is None:
            raise AdaptError(f"{path}: codes[{k}] has no 'style' (name the suit's styles with --style)")
        if not isinstance(s, str) or not s:
            raise AdaptError(f"{path}: codes[{k}].style {s!r} is not a style name")
        count[s] = count.get(s, 0) + 1
    return sorted(count, key=lambda s: (-count[s], s))


def check_styles(styles: list[str]) -> list[str]:
    from suitcap.studio import glyphs

    known = set(glyphs.list_styles())
    bad = [s for s in styles if s not in known]
    if bad:
        raise AdaptError(f"unknown glyph style(s) {', '.join(bad)}; known: {', '.join(sorted(known))}")
    return list(dict.fromkeys(styles))


def _frozen_layers(model) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """(weight, bias) of every convolution and linear layer of a frozen TorchScript graph, in graph order."""
    out = []
    for n in model.graph.nodes():
        if n.kind() in ("aten::conv2d", "aten::linear"):
            ins = list(n.inputs())
            ws = [i.node() for i in ins[1:3]]
            if any(w.kind() != "prim::Constant" for w in ws):
                raise AdaptError("the RecogNet file is not frozen (its layers' weights are not constants)")
            out.append(tuple(w.t("value").detach().clone() for w in ws))
    return out


def _member(layers) -> qn.RecogNet:
    """A RecogNet carrying one frozen member's weights: the convolutions' folded biases go to the batch norms'
    shifts, whose statistics are set to the identity (eval mode: y = x + b)."""
    convs, (fc_w, fc_b), (hd_w, hd_b) = layers[:4], layers[4], layers[5]
    channels = tuple(int(w.shape[0]) for w, _ in convs)
    net = qn.RecogNet(channels=channels, hidden=int(fc_w.shape[0]), n_classes=int(hd_w.shape[0]) // 2)
    conv_mods = [m for m in net.features if isinstance(m, nn.Conv2d)]
    bn_mods = [m for m in net.features if isinstance(m, nn.BatchNorm2d)]
    lin = [m for m in net.trunk if isinstance(m, nn.Linear)]
    if len(conv_mods) != 4 or len(bn_mods) != 4 or len(lin) != 1:
        raise AdaptError("quadnets.RecogNet's layout changed: adapt.py cannot rebuild its members")
    with torch.no_grad():
        for (w, b), c, bn in zip(convs, conv_mods, bn_mods, strict=True):
            if c.weight.shape != w.shape:
                raise AdaptError(f"a frozen convolution of shape {tuple(w.shape)} does not fit {tuple(c.weight.shape)}")
            c.weight.copy_(w)
            bn.weight.fill_(1.0)
            bn.bias.copy_(b)
            bn.running_mean.zero_()
            bn.running_var.fill_(1.0 - bn.eps)
        if lin[0].weight.shape != fc_w.shape or net.heads.weight.shape != hd_w.shape:
            raise AdaptError("the frozen linear layers do not fit a RecogNet of their channel counts")
        lin[0].weight.copy_(fc_w)
        lin[0].bias.copy_(fc_b)
        net.heads.weight.copy_(hd_w)
        net.heads.bias.copy_(hd_b)
    return net.eval()


def rebuild(path: Path, sha256: str = "") -> tuple[list[qn.RecogNet], nn.Module]:
    """The members of a frozen RecogNet or (flat or nested) ensemble file as trainable RecogNets, and the module
    that combines them as the file does (a RecogNet, or a :class:`quadnets.RecogEnsemble` of equal weights, which
    is what a nested ensemble flattens to). Checked: the rebuilt module's log-probabilities match the file's on a
    fixed batch within REBUILD_TOLERANCE, or AdaptError."""
    path = Path(path)
    try:
        frozen = qn.load(path, qn.RECOGNET_FORMAT, sha256)
    except (OSError, RuntimeError, ValueError) as e:
        raise AdaptError(f"--recognet {path}: {e}") from None
    layers = _frozen_layers(frozen)
    if not layers or len(layers) % 6:
        raise AdaptError(f"--recognet {path}: {len(layers)} conv / linear layers, not 6 per RecogNet member")
    members = [_member(layers[i : i + 6]) for i in range(0, len(layers), 6)]
    model = members[0] if len(members) == 1 else qn.RecogEnsemble(members).eval()
    g = torch.Generator().manual_seed(0)
    x = torch.rand(16, 1, qn.SIZE, qn.SIZE, generator=g)
    x[8:] = (x[8:] > 0.5).float() * 0.8 + 0.1  # high-contrast inputs too
    with torch.no_grad():
        want = torch.log_softmax(frozen(x), 2)
        got = torch.log_softmax(model(x), 2)
    err = float((want - got).abs().max())
    if not err <= REBUILD_TOLERANCE:
        raise AdaptError(
            f"--recognet {path}: its {len(members)} rebuilt members differ from the file by {err:.2e} "
            "(an ensemble with unequal weights, or not a RecogNet)"
        )
    return members, model


def shipped_recognet() -> Path:
    """The installed models/quadnets/recognet.pt (``<prefix>/lib/suitcap/models``), else the source tree's."""
    import sysconfig

    installed = Path(sysconfig.get_paths()["data"]) / "lib" / "suitcap" / "models" / "recognet.pt"
    if installed.is_file():
        return installed
    return Path(__file__).resolve().parents[3] / "models" / "quadnets" / "recognet.pt"


def _train_mode(net: qn.RecogNet) -> None:
    """Dropout on, batch norm at its (folded) statistics."""
    net.train()
    for m in net.modules():
        if isinstance(m, nn.BatchNorm2d):
            m.eval()


def fine_tune(
    net: qn.RecogNet,
    syn_pix: np.ndarray,
    syn_codes: np.ndarray,
    rng: np.random.Generator,
    steps: int,
    lr: float,
    batch: int,
    real: tuple[np.ndarray, np.ndarray] | None = None,
    synthetic_fraction: float = 0.5,
    negatives: np.ndarray | None = None,
    label: str = "",
) -> list[float]:
    """Fine-tune one member in place; returns the per-step losses."""
    opt = torch.optim.AdamW(net.parameters(), lr=lr, weight_decay=1e-4)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda s: 1.0 - s / steps)
    losses: list[float] = []
    t0 = time.time()
    for step in range(steps):
        _train_mode(net)
        ns = batch if real is None else int(rng.binomial(batch, synthetic_fraction))
        x, y = tq.recognet_batch(rng, syn_pix, syn_codes, rng.choice(len(syn_codes), ns), True, negatives)
        if ns < batch:
            xr, yr = tq.recognet_batch(rng, real[0], real[1], rng.choice(len(real[1]), batch - ns), True, negatives)
            x, y = torch.cat([x, xr]), torch.cat([y, yr])
        loss = tq.recognet_loss(net(x), y)
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
        losses.append(float(loss.detach()))
        if (step + 1) % 100 == 0 or step + 1 == steps:
            el = time.time() - t0
            rate = (step + 1) / max(el, 1e-9)
            print(
                f"[cnn.adapt] {label} step {step + 1}/{steps} loss {np.mean(losses[-100:]):.4f} "
                f"{rate:.2f} it/s ETA {(steps - step - 1) / rate:.0f} s",
                file=sys.stderr,
                flush=True,
            )
    net.eval()
    return losses


def _score_splits(quads: Path | None) -> dict:
    """The upright val / test squares of a quads folder (read once, scored for the base and the adapted reader)."""
    if quads is None:
        return {}
    return {
        split: tq.upright(tq.load_split(quads, split))
        for split in ("val", "test")
        if (Path(quads) / f"quads-{split}.npz").is_file()
    }


def _metrics(model, splits: dict) -> dict:
    return {split: tq.recognet_metrics(model, pix, codes) for split, (pix, codes) in splits.items()}


def adapt(
    styles: list[str],
    out: Path,
    work: Path,
    recognet: Path,
    recognet_sha256: str = "",
    n: int = 60000,
    steps: int = 1500,
    lr: float = 5e-4,
    batch: int = 128,
    seed: int = 0,
    threads: int = 2,
    quads: Path | None = None,
    synthetic_fraction: float = 0.5,
    workers: int = 2,
    suit: Path | None = None,
) -> dict:
    """Fine-tune every member of ``recognet`` on squares in ``styles``; write OUT/recognet.pt, .json, MODEL_CARD.md."""
    from . import quaddata

    styles = check_styles(styles)
    if n < 1 or steps < 1 or batch < 1 or not lr > 0:
        raise AdaptError(f"--n {n}, --steps {steps}, --batch {batch} and --lr {lr} must be positive")
    if not 0.0 < synthetic_fraction <= 1.0:
        raise AdaptError(f"--synthetic-fraction {synthetic_fraction} must lie in (0, 1]")
    if quads is not None and not (Path(quads) / "quads-train.npz").is_file():
        raise AdaptError(f"--quads {quads}: no quads-train.npz in it (quaddata generate makes it)")
    torch.manual_seed(seed)
    torch.set_num_threads(threads)
    members, model = rebuild(recognet, recognet_sha256)
    base_sha = hashlib.sha256(Path(recognet).read_bytes()).hexdigest()
    t_start = time.time()
    print(f"[cnn.adapt] {len(members)} member(s) of {recognet}; {n} squares in {', '.join(styles)}", file=sys.stderr)
    syn_pix, syn_codes = quaddata.synthetic_codes(n, seed=seed + 1, styles=styles, workers=workers)
    # reject samples (uniform targets): squares turned by 90/180/270 degrees, and the studio's invalid candidates
    real, negatives = None, np.empty((0, qn.SIZE, qn.SIZE), np.uint8)
    if quads is not None:
        tr = tq.load_split(quads, "train")
        real = tq.upright(tr)
        negatives = tr["pixels"][tr["label"] == -1]
        del tr
    splits = _score_splits(quads)
    base_metrics = _metrics(model, splits)
    work = Path(work)
    work.mkdir(parents=True, exist_ok=True)
    # a finished member is reused only by a rerun of the same job (base file, styles, data, schedule)
    job = {
        "base": base_sha, "styles": styles, "n": n, "steps": steps, "lr": lr, "batch": batch, "seed": seed,
        "quads": str(quads) if quads is not None else None, "synthetic_fraction": synthetic_fraction,
    }  # fmt: skip
    job_hash = hashlib.sha256(json.dumps(job, sort_keys=True).encode()).hexdigest()[:16]
    losses = []
    for k, net in enumerate(members):
        ck = work / f"adapt-{job_hash}-member{k}.pt"
        if ck.is_file():
            net.load_state_dict(torch.load(ck, map_location="cpu", weights_only=True))
            net.eval()
            print(f"[cnn.adapt] member {k + 1}/{len(members)}: reusing {ck}", file=sys.stderr)
            losses.append(None)
            continue
        rng = np.random.default_rng([seed, k])
        ls = fine_tune(
            net, syn_pix, syn_codes, rng, steps, lr, batch, real, synthetic_fraction, negatives,
            label=f"member {k + 1}/{len(members)}",
        )  # fmt: skip
        tmp = ck.with_name(ck.name + ".tmp")
        torch.save(net.state_dict(), tmp)
        os.replace(tmp, ck)
        losses.append(
            {"first": float(np.mean(ls[: min(50, len(ls))])), "last": float(np.mean(ls[-min(50, len(ls)) :]))}
        )
    model.eval()
    metrics = _metrics(model, splits)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    sha = qn.export_recognet(model, out / "recognet.pt")
    info = {
        "net": "recognet",
        "adapted": True,
        "ensemble": len(members) > 1,
        "base": {"file": str(recognet), "sha256": base_sha, "metrics": base_metrics},
        "suit": str(suit) if suit is not None else None,
        "styles": styles,
        "job": job,
        "members": len(members),
        "parameters": int(sum(p.numel() for p in model.parameters())),
        "losses": losses,
        "seconds": round(time.time() - t_start, 1),
        "metrics": metrics,
        "command": "python -m suitcap.cnn.adapt " + " ".join(sys.argv[1:]),
        "sha256": sha,
        "file": "recognet.pt",
    }
    tq.write_record(out / "recognet.json", info)
    _card(out, info)
    return info


def _card(out: Path, i: dict) -> None:
    keys = ["n", "accuracy", "accepted", "accepted_wrong", "accepted_accuracy"]
    lines = [
        "# RecogNet adapted to a suit's glyph styles (suitcap.cnn.adapt)",
        "",
        f"- SHA-256 `{i['sha256']}`; {i['members']} member(s), {i['parameters']} parameters",
        f"- from `{i['base']['file']}` (`{i['base']['sha256']}`), each member fine-tuned {i['job']['steps']} steps "
        f"(batch {i['job']['batch']}, lr {i['job']['lr']}, seed {i['job']['seed']})",
        f"- styles: {', '.join(i['styles'])}" + (f" (from `{i['suit']}`)" if i["suit"] else ""),
        f"- data: {i['job']['n']} synthetic squares in those styles"
        + (
            f", and the studio squares of `{i['job']['quads']}` in "
            f"{1 - i['job']['synthetic_fraction']:.0%} of each batch"
            if i["job"]["quads"]
            else ""
        ),
        f"- {i['seconds']:.0f} s; command: `{i['command']}`",
        "",
        "It reads the suit it was adapted to: the figures against glyph styles never seen are the base reader's.",
        "",
    ]
    if i["metrics"]:
        lines += ["Upright valid squares of the quads folder (accepted: weaker head >= 0.9):", ""]
        lines += ["| split | reader | " + " | ".join(keys) + " |", "|---" * (len(keys) + 2) + "|"]
        for split in i["metrics"]:
            for who, m in (("base", i["base"]["metrics"].get(split)), ("adapted", i["metrics"][split])):
                if m:
                    lines.append(tq._row(split, m, keys).replace(f"| {split} |", f"| {split} | {who} |", 1))
        lines.append("")
    tmp = Path(out) / "MODEL_CARD.md.tmp"
    tmp.write_text("\n".join(lines))
    tmp.replace(Path(out) / "MODEL_CARD.md")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m suitcap.cnn.adapt", description=__doc__.split("\n")[0])
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--suit", type=Path, help="suit file: its codes' glyph styles (codes[*].style)")
    src.add_argument("--style", action="append", help="a glyph style name (repeatable)")
    ap.add_argument("--out", type=Path, required=True, help="folder receiving recognet.pt, .json, MODEL_CARD.md")
    ap.add_argument("--work", type=Path, help="finished members (default OUT/work)")
    ap.add_argument("--recognet", type=Path, help="the RecogNet or ensemble to adapt (default: the shipped one)")
    ap.add_argument("--recognet-sha256", default="", help="check --recognet's SHA-256 first")
    ap.add_argument("--quads", type=Path, help="quaddata folder: studio squares mixed in, and val / test scores")
    ap.add_argument("--synthetic-fraction", type=float, default=0.5, help="with --quads: share of synthetic squares")
    ap.add_argument("--n", type=int, default=60000, help="synthetic squares")
    ap.add_argument("--steps", type=int, default=1500, help="per member")
    ap.add_argument("--lr", type=float, default=5e-4)
    ap.add_argument("--batch", type=int, default=128)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--workers", type=int, default=2, help="processes drawing the synthetic squares")
    a = ap.parse_args(argv)
    try:
        styles = suit_styles(a.suit) if a.suit is not None else a.style
        recognet = a.recognet or shipped_recognet()
        info = adapt(
            styles, a.out, a.work or a.out / "work", recognet, a.recognet_sha256, a.n, a.steps, a.lr, a.batch,
            a.seed, a.threads, a.quads, a.synthetic_fraction if a.quads is not None else 1.0, a.workers, a.suit,
        )  # fmt: skip
    except (AdaptError, FileNotFoundError) as e:
        print(f"suitcap.cnn.adapt: error: {e}", file=sys.stderr)
        return 2
    print(f"{a.out / 'recognet.pt'}  sha256 {info['sha256']}")
    for split, m in info["metrics"].items():
        b = info["base"]["metrics"][split]
        print(f"{split}: accuracy {b['accuracy']:.4f} -> {m['accuracy']:.4f}, accepted at 0.9 {b['accepted']} "
              f"({b['accepted_wrong']} wrong) -> {m['accepted']} ({m['accepted_wrong']} wrong)")  # fmt: skip
    print("config: quad_classifier.recognet_model: <that path>, recognet_sha256: <that sha>")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
