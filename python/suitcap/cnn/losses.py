"""Where the visible corners of a capture are lost on the way to a label.

    python -m suitcap.cnn.losses --config configs/cnn.yaml --every 4 CAPTURE [CAPTURE ...]

Runs the 2D stage (``Pipeline.process_image``, the config's plugins) on every ``--every``-th image of
each studio capture and puts each visible truth corner in exactly one class, in this order:

* ``labeled``: a detection within 1.5 px carries its id;
* ``not_detected``: no detection within 1.5 px;
* ``no_full_square``: none of the code squares it belongs to is fully visible in the truth (silhouettes,
  grazing views, occlusion), so no quad can contain it;
* ``no_valid_candidate``: a square of it is visible but no run-time candidate is that square (a corner
  of it was missed, or the candidate criteria dropped it);
* ``classifier``: a valid candidate exists but the quad classifier returned none of them;
* ``labeling``: the classifier returned a valid candidate (read or unread) but the labeling stage
  left the corner unlabeled.

Prints the counts and fractions; ``--json`` writes them too.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import Counter
from pathlib import Path

import numpy as np

CLASSES = ("labeled", "not_detected", "no_full_square", "no_valid_candidate", "classifier", "labeling")
MATCH_PX = 1.5


def image_losses(core, pipe, suit, grey, truth: dict, options=()) -> Counter:
    """The classes of the visible corners of one image (see the module docstring). ``options``: the
    config's ``candidate_quads`` options as (name, value) strings."""
    from suitcap import compare

    t = compare._labeling_truth(truth)
    vis = {c["id"]: np.asarray(c["xy"], float) for c in t["corners"] if c["state"] == "visible"}
    r = pipe.process_image(grey, suit)
    det = np.array([c[:2] for c in r["corners"]], float).reshape(-1, 2)
    ids = np.array(list(vis), int)
    xy = np.array([vis[i] for i in ids], float).reshape(-1, 2)
    match = {}  # detection -> visible truth id within MATCH_PX
    if len(ids) and len(det):
        d = np.linalg.norm(det[:, None] - xy[None], axis=2)
        for i in np.flatnonzero(d.min(1) <= MATCH_PX):
            match[int(i)] = int(ids[d[i].argmin()])
    labeled = {cid for ci, cid in r["labels"] if match.get(int(ci)) == cid}
    cands, pixels, _ = core.candidate_quads(grey, [tuple(p) for p in det], list(options))
    labels, _codes = compare.label_candidates(grey, truth, det, pixels, options) if len(det) else (np.zeros(0, int), [])
    returned = {int(q[0]) for q in pipe.classify_quads(pixels)} if len(pixels) else set()
    in_valid, in_returned = set(), set()
    for k, q in enumerate(cands):
        if labels[k] >= 0:
            got = {match[d] for d in q if d in match}
            in_valid |= got
            if k in returned:
                in_returned |= got
    full = {cid for s in t["squares"] if s["state"] == "visible" for cid in s["corners"]}
    detected = set(match.values())
    out = Counter()
    for cid in vis:
        if cid in labeled:
            out["labeled"] += 1
        elif cid not in detected:
            out["not_detected"] += 1
        elif cid not in full:
            out["no_full_square"] += 1
        elif cid not in in_valid:
            out["no_valid_candidate"] += 1
        elif cid not in in_returned:
            out["classifier"] += 1
        else:
            out["labeling"] += 1
    return out


def run(config: Path, captures: list[Path], every: int = 4, progress=True) -> dict:
    import cv2

    import suitcap
    from suitcap import compare

    core = suitcap.core()
    pipe = core.Pipeline(str(config), [], list(suitcap.plugin_dirs()))
    options = compare.config_candidate_options(config)
    total = Counter()
    for cap in captures:
        suit = core.Suit.from_file(str(Path(cap) / "suit.json"))
        images = compare.capture_images(cap)[:: max(1, every)]
        for k, im in enumerate(images):
            grey = cv2.imread(im["image"], cv2.IMREAD_GRAYSCALE)
            if grey is None:
                raise SystemExit(f"{im['image']}: cannot read the image")
            total += image_losses(core, pipe, suit, grey, json.loads(Path(im["truth"]).read_text()), options)
            if progress and (k + 1) % 16 == 0:
                print(f"[losses] {cap}: {k + 1}/{len(images)} images", file=sys.stderr, flush=True)
    n = sum(total.values())
    return {
        "visible": n,
        "counts": {c: total[c] for c in CLASSES},
        "fractions": {c: total[c] / max(n, 1) for c in CLASSES},
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m suitcap.cnn.losses", description=__doc__.split("\n")[0])
    ap.add_argument("captures", nargs="+", type=Path, help="studio capture folders")
    ap.add_argument("--config", type=Path, default=Path("configs/cnn.yaml"))
    ap.add_argument("--every", type=int, default=4, help="every n-th image (frame-major)")
    ap.add_argument("--json", type=Path, help="also write the result here")
    a = ap.parse_args(argv)
    res = run(a.config, a.captures, a.every)
    print(f"{res['visible']} visible corners")
    for c in CLASSES:
        print(f"  {c:20s} {res['counts'][c]:7d}  {res['fractions'][c]:.3f}")
    if a.json:
        from suitcap.synth.cameramodel import atomic_write_bytes

        atomic_write_bytes(a.json, json.dumps(res, indent=1).encode())
    return 0


if __name__ == "__main__":
    sys.exit(main())
