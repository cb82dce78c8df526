"""2D-stage benchmark on a 4000 x 2160 studio frame (``scripts/bench``).

Times, side by side in one process on the same image: OpenCV's raw Harris
response (the reference cost of any classic detector), each corner-detector
plugin alone, and the whole 2D stage (corners + candidate quads + quad
classifier + labels) per detector. Prints medians over repeats, candidate
counts and the process's peak memory. Numbers are noisy on a shared machine:
compare the ratios within one run.
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import sys
import tempfile
import time
from pathlib import Path

import cv2

import suitcap


def _median_time(fn, repeats):
    times = []
    out = None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--width", type=int, default=4000)
    ap.add_argument("--height", type=int, default=2160)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--config", default="configs/classic-shitomasi.yaml", help="relative to the working directory")
    ap.add_argument("--json", help="also write the figures here")
    a = ap.parse_args(argv)

    from suitcap.synth.patch import generate

    core = suitcap.core()
    with tempfile.TemporaryDirectory() as tmp:
        cap = Path(tmp) / "cap"
        generate(cap, seed=11, cameras=1, frames=1, width=a.width, height=a.height, progress=False)
        img = cv2.imread(str(cap / "images" / "cam00" / "000000.png"), cv2.IMREAD_GRAYSCALE)
        suit = core.Suit.from_file(str(cap / "suit.json"))
    print(f"image {img.shape[1]}x{img.shape[0]}, repeats {a.repeats}, OpenCV-Python {cv2.__version__}")
    cv2.setNumThreads(1)
    t_ref, _ = _median_time(lambda: cv2.cornerHarris(img, 5, 3, 0.04), a.repeats)
    rows = [("opencv cornerHarris response (reference)", t_ref, None)]
    figures = {"image": [img.shape[1], img.shape[0]], "reference_harris_s": t_ref, "detectors": {}}
    for det in ["harris", "shitomasi"]:
        p = core.Pipeline(
            a.config, [f"corner_detector.plugin={det}", "run.threads=1"], plugin_path=suitcap.plugin_dirs()
        )
        t_det, corners = _median_time(lambda p=p: p.detect_corners(img), a.repeats)
        t_all, r = _median_time(lambda p=p: p.process_image(img, suit), max(1, a.repeats // 2))
        rows.append((f"{det}: corners", t_det, len(corners)))
        rows.append(
            (f"{det}: whole 2D stage ({r['num_candidates']} candidates, {len(r['labels'])} labels)", t_all, None)
        )
        figures["detectors"][det] = {
            "corners_s": t_det,
            "corners": len(corners),
            "stage_2d_s": t_all,
            "candidates": r["num_candidates"],
            "labels": len(r["labels"]),
            "timings_ms": r["timings_ms"],
        }
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    figures["peak_rss_mb"] = peak_mb
    print(f"{'what':72s} {'median s':>9s} {'x ref':>7s}")
    for name, t, n in rows:
        extra = f"  ({n} corners)" if n is not None else ""
        print(f"{name:72s} {t:9.3f} {t / t_ref:7.2f}{extra}")
    print(f"peak memory {peak_mb:.0f} MB")
    if a.json:
        Path(a.json).write_text(json.dumps(figures, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
