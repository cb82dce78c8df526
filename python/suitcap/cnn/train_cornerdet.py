"""Train CornerdetNet on studio captures, export it to TorchScript and write its model card.

    python -m suitcap.cnn.data generate --out DATA          # train-*/val-*/test-* studio captures
    python -m suitcap.cnn.train_cornerdet --data DATA --out models/cornerdet [--steps 6000] [--seed 0]

Seeded (numpy + torch), single process, ``--threads`` CPU threads. Writes checkpoints to
``--work`` (default build/cnn/cornerdet; ``--resume`` continues from the last one), then
``OUT/cornerdet.pt`` (TorchScript, see suitcap.cnn.cornerdet), ``OUT/model.json`` (SHA-256,
signature, data, options, metrics) and ``OUT/MODEL_CARD.md``. Test metrics are the scorer's
corner metrics (suitcap.eval.eval_image) of ``detect`` on every test image.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np
import torch

from suitcap.eval import MATCH_PX, eval_image, match_points

from . import cornerdet as cd
from . import data


def _fp_xjunctions(truth: dict, image: np.ndarray, det: np.ndarray, tol: float = MATCH_PX) -> int:
    """False positives (as the scorer counts them) that sit on an X-junction the truth does not list.

    A detection is a scorer FP if it is unmatched and not within tol of an ambiguous corner or an
    ignore_xy point; of those, count the ones with data.xjunction_response >= XJ_RESPONSE_MIN
    (seam-side junctions, see data.unlabelled_xjunctions).
    """
    txy = np.array([c["xy"] for c in truth["corners"]], np.float64).reshape(-1, 2)
    state = np.array([c.get("state", "visible" if c.get("visible") else "hidden") for c in truth["corners"]])
    di, _, _ = match_points(det[:, :2], txy[state == "visible"], tol)
    refs = np.vstack([txy[state == "ambiguous"], np.array(truth.get("ignore_xy", []), np.float64).reshape(-1, 2)])
    un = np.setdiff1d(np.arange(len(det)), di)
    if len(refs) and len(un):
        near = np.linalg.norm(det[un, None, :2] - refs[None], axis=2).min(1) <= tol
        un = un[~near]
    return int((data.xjunction_response(image, det[un, :2]) >= data.XJ_RESPONSE_MIN).sum())


def score(model, samples, opt: cd.DetectOptions | None = None, verifier=None) -> dict:
    """The scorer's corner metrics (Table 2) of detect() summed over samples, plus seconds per image.

    Also fp_xjunction (FPs on X-junctions the truth omits, see _fp_xjunctions) and
    precision_xj = tp / (tp + fp - fp_xjunction), a diagnostic next to the scorer's precision.
    """
    tot = {"tp": 0, "fn": 0, "fp": 0, "ignored": 0, "ignored_ambiguous": 0, "visible": 0, "fp_xjunction": 0}
    errs, secs = [], 0.0
    for s in samples:
        t0 = time.perf_counter()
        det = cd.detect(model, s.image, opt, verifier)
        secs += time.perf_counter() - t0
        r = eval_image(s.truth, {"corners": det.tolist()})
        r["fp_xjunction"] = _fp_xjunctions(s.truth, s.image, det)
        for k in tot:
            tot[k] += r[k]
        errs.append(r["_loc_err"])
    e = np.concatenate(errs) if errs else np.zeros(0)
    out = dict(tot)
    out["images"] = len(samples)
    out["recall"] = tot["tp"] / max(1, tot["tp"] + tot["fn"])
    out["precision"] = tot["tp"] / max(1, tot["tp"] + tot["fp"])
    out["precision_xj"] = tot["tp"] / max(1, tot["tp"] + tot["fp"] - tot["fp_xjunction"])
    if len(e):
        out["loc_err_px"] = {
            "mean": float(e.mean()),
            "median": float(np.median(e)),
            "p95": float(np.percentile(e, 95)),
            "p99": float(np.percentile(e, 99)),
            "max": float(e.max()),
        }
    out["s_per_image"] = secs / max(1, len(samples))
    return out


def cell_metrics(model, batch) -> dict:
    """Cell-level loss and confusion (the paper's Table 1 layout) on a fixed validation batch."""
    x, lab, msk, off = (torch.from_numpy(a) for a in batch)
    with torch.no_grad():
        lg, of = model(x)
        loss, ce, loc = cd.loss_fn(lg, of, lab, msk, off)
    m = msk > 0
    pred = (lg > 0)[m]
    t = lab[m] > 0.5
    n = int(m.sum())
    pe = ((of - off).norm(dim=1, keepdim=True) * cd.CELL)[(lab > 0.5) & m]
    return {
        "loss": float(loss),
        "ce": float(ce),
        "n": n,
        "tp": int((pred & t).sum()),
        "fp": int((pred & ~t).sum()),
        "fn": int((~pred & t).sum()),
        "tn": int((~pred & ~t).sum()),
        "cell_loc_px_mean": float(pe.mean()) if len(pe) else None,
    }


def _fmt(m: dict) -> str:
    le = m.get("loc_err_px", {})
    return (
        f"recall {m['recall']:.4f} precision {m['precision']:.4f} (w/o unlisted X-junctions {m['precision_xj']:.4f}) "
        f"loc mean {le.get('mean', float('nan')):.3f} "
        f"p99 {le.get('p99', float('nan')):.3f} px ({m['tp']} tp, {m['fn']} fn, {m['fp']} fp, "
        f"{m['images']} images, {m['s_per_image']:.3f} s/image)"
    )


def model_card(info: dict) -> str:
    t, v = info["metrics"]["test"], info["metrics"]["val"]
    tl = t.get("loc_err_px", {})
    lines = [
        "# CornerdetNet (suitcap `cnn` corner detector)",
        "",
        f"`cornerdet.pt`: TorchScript, {info['bytes']} bytes, SHA-256 `{info['sha256']}`,"
        f" {info['parameters']} parameters, channels {info['channels']}.",
        "",
        "Signature (also in the file's `suitcap.json` extra file): input "
        + info["signature"]["input"]
        + "; outputs "
        + "; ".join(info["signature"]["outputs"])
        + ". Cell (i, j) sees input rows/cols [8i, 8i+20) × [8j, 8j+20);"
        " an image is edge-padded by 6 px (see `suitcap.cnn.cornerdet` and docs/cnn.md).",
        "",
        "## Training",
        "",
        f"- command: `{info['command']}`",
        f"- seed {info['seed']}, {info['steps']} steps of {info['batch']} patches of {info['patch_px']}² px"
        f" ({info['patch_cells']}² cells), Adam lr {info['lr']} cosine, λc = {cd.LAMBDA_C}",
        f"- wall time {info['train_seconds']:.0f} s on {info['threads']} CPU threads",
        "- data: studio `tiny` preset captures (640×480 crops of 4000×2160 cameras, squares 16–29 px),"
        " 8 ring cameras × 3 frames each; labels and augmentation as in docs/cnn.md",
        "",
        "| split | captures (seed: motion, styles) | images |",
        "|---|---|---|",
    ]
    for s in ("train", "val", "test"):
        caps = info["data"][s]
        lines.append(
            f"| {s} | " + ", ".join(f"{c['seed']}: {c['motion']}, {c['styles']}" for c in caps) + f" | "
            f"{sum(c['images'] for c in caps)} |"
        )
    lines += [
        "",
        "Held out from training: the test actors (seeds), the motion `yoga` and the glyph styles `heldout`.",
        "",
        "## Metrics (the scorer's corner table, τ = 1.5 px, detect() with the default options)",
        "",
        "| split | recall | precision | precision w/o unlisted X-junctions | loc mean | median | p95 | p99 | max"
        " | tp | fn | fp | fp on unlisted X-junctions |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, m in (("val", v), ("test", t)):
        le = m.get("loc_err_px", {})
        lines.append(
            f"| {name} | {m['recall']:.4f} | {m['precision']:.4f} | {m['precision_xj']:.4f}"
            f" | {le.get('mean', 0):.3f} | {le.get('median', 0):.3f}"
            f" | {le.get('p95', 0):.3f} | {le.get('p99', 0):.3f} | {le.get('max', 0):.3f} | {m['tp']} | {m['fn']}"
            f" | {m['fp']} | {m['fp_xjunction']} |"
        )
    lines += [
        "",
        f"Test localisation: mean {tl.get('mean', 0):.3f} px, p99 {tl.get('p99', 0):.3f} px.",
        "",
        "'Unlisted X-junctions': scorer FPs whose ChESS-style X-junction response is >= 0.5 — checkerboard"
        " junctions next to seams that the studio truth lists neither as corners nor in ignore_xy (see docs/cnn.md).",
        "Detection options: " + ", ".join(f"{k}={val}" for k, val in info["detect_options"].items()) + ".",
        "",
        "Cell-level validation confusion (fixed un-augmented patches): " + json.dumps(info["metrics"]["val_cells"]),
        "",
    ]
    return "\n".join(lines)


def parse_annotation_args(values) -> dict[str, list[str]]:
    """--annotations SPLIT=PATH values -> {split: [paths]}."""
    out: dict[str, list[str]] = {}
    for v in values:
        split, sep, path = v.partition("=")
        if not sep or split not in ("train", "val", "test") or not path:
            raise SystemExit(f"--annotations {v!r}: expected SPLIT=PATH with SPLIT train, val or test")
        out.setdefault(split, []).append(path)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m suitcap.cnn.train_cornerdet", description=__doc__.split("\n")[0])
    ap.add_argument("--data", nargs="+", required=True, help="capture folders or folders of train-/val-/test- captures")
    ap.add_argument("--out", default="models/cornerdet", help="folder for cornerdet.pt, model.json, MODEL_CARD.md")
    ap.add_argument("--work", default="build/cnn/cornerdet", help="checkpoint folder")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--steps", type=int, default=6000)
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--patch-cells", type=int, default=6)
    ap.add_argument("--lr", type=float, default=3e-3)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--checkpoint-every", type=int, default=500)
    ap.add_argument("--resume", action="store_true", help="continue from WORK/last.pt")
    ap.add_argument("--channels", type=int, nargs=4, default=[12, 16, 32, 32])
    ap.add_argument("--init", help="start from this checkpoint's weights (fine-tuning: new optimizer, schedule)")
    ap.add_argument(
        "--annotations",
        action="append",
        default=[],
        metavar="SPLIT=PATH",
        help="also human-annotated images (docs/annotation-format.md: a suitcap.annotation file or a folder of "
        "them) in split train, val or test; repeatable",
    )
    a = ap.parse_args(argv)

    torch.set_num_threads(a.threads)
    torch.manual_seed(a.seed)
    rng = np.random.default_rng(a.seed)
    caps = data.find_captures(a.data)
    by_split = {"train": [], "val": [], "test": []}
    for c in caps:
        by_split[data.capture_split(c)].append(c)
    if not by_split["train"]:
        raise SystemExit("no train- captures found in --data")
    data.check_splits(by_split)
    t0 = time.time()
    samples = {s: [x for c in v for x in data.load_capture(c)] for s, v in by_split.items()}
    for split, paths in parse_annotation_args(a.annotations).items():
        from .annotations import load_annotated_images

        samples[split] += load_annotated_images(paths)
    print(
        "[cornerdet] images: "
        + ", ".join(f"{s} {len(v)}" for s, v in samples.items())
        + f" ({time.time() - t0:.0f} s)",
        file=sys.stderr,
    )
    train = data.PatchSampler(samples["train"], a.patch_cells, augment=True)
    val_src = samples["val"] or samples["train"]
    val_batch = data.PatchSampler(val_src, a.patch_cells, augment=False).batch(np.random.default_rng(12345), 512)

    model = cd.CornerdetNet(*a.channels)
    optim = torch.optim.Adam(model.parameters(), lr=a.lr)
    sched = torch.optim.lr_scheduler.LambdaLR(
        optim, lambda k: min(1.0, (k + 1) / 200) * 0.5 * (1 + math.cos(math.pi * min(k, a.steps) / a.steps))
    )
    if a.init:
        model.load_state_dict(torch.load(a.init, weights_only=False)["model"])
    work = Path(a.work)
    work.mkdir(parents=True, exist_ok=True)
    step, train_s = 0, 0.0
    if a.resume and (work / "last.pt").is_file():
        ck = torch.load(work / "last.pt", weights_only=False)
        model.load_state_dict(ck["model"])
        optim.load_state_dict(ck["optim"])
        sched.load_state_dict(ck["sched"])
        step, train_s, rng = ck["step"], ck["train_s"], ck["rng"]
        torch.set_rng_state(ck["torch_rng"])
        print(f"[cornerdet] resumed at step {step}", file=sys.stderr)

    from tqdm import tqdm

    bar = tqdm(total=a.steps, initial=step, desc="[cornerdet]", unit="step", mininterval=2.0, dynamic_ncols=True)
    t_start = time.time() - train_s
    ema = None
    while step < a.steps:
        model.train()
        x, lab, msk, off = (torch.from_numpy(v) for v in train.batch(rng, a.batch))
        lg, of = model(x)
        loss, ce, loc = cd.loss_fn(lg, of, lab, msk, off)
        optim.zero_grad()
        loss.backward()
        optim.step()
        sched.step()
        step += 1
        ema = float(loss) if ema is None else 0.98 * ema + 0.02 * float(loss)
        bar.update(1)
        if step % 50 == 0:
            bar.set_postfix(loss=f"{ema:.4f}", lr=f"{sched.get_last_lr()[0]:.1e}")
        if step % a.checkpoint_every == 0 or step == a.steps:
            model.eval()
            vm = cell_metrics(model, val_batch)
            bar.write(
                f"[cornerdet] step {step}: val loss {vm['loss']:.4f} tp {vm['tp']} fp {vm['fp']} fn {vm['fn']} "
                f"cell loc {vm['cell_loc_px_mean']:.3f} px"
            )
            ck = {
                "model": model.state_dict(),
                "optim": optim.state_dict(),
                "sched": sched.state_dict(),
                "step": step,
                "train_s": time.time() - t_start,
                "rng": rng,
                "torch_rng": torch.get_rng_state(),
                "args": vars(a),
            }
            torch.save(ck, work / f"step{step:06d}.pt")
            torch.save(ck, work / "last.pt")
    bar.close()
    train_s = time.time() - t_start
    model.eval()

    out = Path(a.out)
    pt = out / "cornerdet.pt"
    cd.export(model, pt, {"seed": a.seed, "steps": a.steps})
    loaded = cd.load(pt)
    opt = cd.DetectOptions()
    metrics = {"val_cells": cell_metrics(model, val_batch)}
    for s in ("val", "test"):
        metrics[s] = score(loaded, samples[s], opt)
        print(f"[cornerdet] {s}: {_fmt(metrics[s])}", file=sys.stderr)
    info = {
        "format": "suitcap.model",
        "version": 1,
        "network": "CornerdetNet",
        "file": pt.name,
        "sha256": cd.sha256_file(pt),
        "bytes": pt.stat().st_size,
        "parameters": sum(p.numel() for p in model.parameters()),
        "channels": list(a.channels),
        "signature": cd.signature(),
        "command": "python -m suitcap.cnn.train_cornerdet " + " ".join(argv if argv is not None else sys.argv[1:]),
        "seed": a.seed,
        "steps": a.steps,
        "batch": a.batch,
        "patch_cells": a.patch_cells,
        "patch_px": data.CELL * a.patch_cells + 2 * data.MARGIN,
        "lr": a.lr,
        "threads": a.threads,
        "train_seconds": train_s,
        "data": {s: [data.capture_info(c) for c in v] for s, v in by_split.items()},
        "detect_options": cd.options_dict(opt),
        "metrics": metrics,
    }
    (out / "model.json").write_text(json.dumps(info, indent=1, default=str) + "\n")
    (out / "MODEL_CARD.md").write_text(model_card(info))
    print(f"[cornerdet] wrote {pt} ({info['bytes']} bytes, sha256 {info['sha256'][:16]}...)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
