"""Calibration benchmark: the studio's full rig (16 cameras, 4000x2160, f = 2000 px, OPENCV8 with mild
distortion, as ``suitcap studio --preset bench``) sees a 10x10 / 80 mm board waved through the volume; the
rig is calibrated from the renders and compared with the truth.

    python -m suitcap.calibrate.bench --out DIR [--frames 30] [--seed 0] [--cameras 16] [--lensmodel ...]

Renders into ``DIR/calib`` (reused when ``DIR/calib/calibration.json`` exists with the same parameters),
calibrates into ``DIR/result`` (aligned to the truth's world, validated against ``truth/rig``) and prints
the figures and the time each step took. Minutes on 2 cores; not part of the tests.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m suitcap.calibrate.bench", description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--frames", type=int, default=30, help="board poses (the studio bench preset renders 30)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--cameras", type=int, default=16)
    ap.add_argument("--width", type=int, default=4000)
    ap.add_argument("--height", type=int, default=2160)
    ap.add_argument("--focal", type=float, default=2000.0)
    ap.add_argument("--lensmodel", default="LENSMODEL_OPENCV8")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument(
        "--min-boards",
        type=int,
        default=3,
        help="whole-board views each camera needs (3: with 30 frames some cameras see only 4 unambiguous boards)",
    )
    a = ap.parse_args(argv)

    from ..studio.calibseq import render_calibration
    from ..studio.rig import make_ring_rig
    from . import Board, calibrate, discover_images
    from .detect import detect_corners, write_corners_vnl

    cal = os.path.join(a.out, "calib")
    key = dict(frames=a.frames, seed=a.seed, cameras=a.cameras, width=a.width, height=a.height, focal=a.focal)
    stamp = os.path.join(a.out, "bench-render.json")
    t_render = None
    reuse = False
    if os.path.exists(os.path.join(cal, "calibration.json")) and os.path.exists(stamp):
        with open(stamp, encoding="utf-8") as fh:
            reuse = json.load(fh).get("key") == key
    if not reuse:
        rig = make_ring_rig(a.cameras, 2000.0, width=a.width, height=a.height, focal_px=a.focal, seed=a.seed)
        t = time.perf_counter()
        render_calibration(cal, rig, frames=a.frames, seed=a.seed, progress=True, force=True)
        t_render = time.perf_counter() - t
        os.makedirs(a.out, exist_ok=True)
        with open(stamp, "w", encoding="utf-8") as fh:
            json.dump(dict(key=key, render_s=t_render), fh)
    else:
        with open(stamp, encoding="utf-8") as fh:
            t_render = json.load(fh).get("render_s")
        print(f"[bench] reusing the renders in {cal}", file=sys.stderr)
    with open(os.path.join(cal, "board.json"), encoding="utf-8") as fh:
        b = json.load(fh)
    board = Board(b["inner_cols"], b["inner_rows"], b["square_mm"])
    truth = os.path.join(cal, "truth", "rig")
    # detect once and keep the corners (DIR/corners.vnl) so a re-run solves without detecting again
    corners_file = os.path.join(a.out, "corners.vnl")
    t = time.perf_counter()
    t_det = None
    if not reuse or not os.path.exists(corners_file):
        ims = discover_images(os.path.join(cal, "images"))
        paths = [ims.paths[c][f] for c in ims.cameras for f in ims.frames if f in ims.paths[c]]
        corners, _ = detect_corners(paths, board, "auto", jobs=a.jobs, progress=True)
        write_corners_vnl(corners_file, corners)
        t_det = time.perf_counter() - t
    t = time.perf_counter()
    r = calibrate(
        os.path.join(cal, "images"),
        os.path.join(a.out, "result"),
        board,
        lensmodel=a.lensmodel,
        focal_px=[a.focal],
        align_to=truth,
        truth=truth,
        corners_file=corners_file,
        min_boards=a.min_boards,
        jobs=a.jobs,
        force=True,
    )
    t_cal = time.perf_counter() - t
    s, v, d = r["solve"], r["validation"], r["detection"]
    rms = [c["residual_rms_px"] for c in s["cameras"]]
    print(f"cameras {len(s['cameras'])} at {a.width}x{a.height}, {a.frames} frames, {s['lensmodel']}")
    print(
        f"boards used {s['boards']} of {d['images']} images ({d['skipped']} skipped), "
        f"per camera {min(c['boards'] for c in s['cameras'])}-{max(c['boards'] for c in s['cameras'])}"
    )
    print(
        f"residual RMS {s['residual_rms_px']:.3f} px (per camera {min(rms):.3f}-{max(rms):.3f}), "
        f"outliers {s['outliers']} of {s['corners_detected']} corners"
    )
    print(
        f"max over cameras: focal {v['max_focal_rel_err'] * 100:.4f} %, principal point {v['max_pp_err_px']:.3f} px, "
        f"centre {v['max_centre_err_mm']:.3f} mm, orientation {v['max_rotation_err_deg']:.4f} deg "
        f"(similarity scale {v['similarity_scale']:.6f})"
    )
    unc = [c["uncertainty_median_px"] for c in s["cameras"] if c["uncertainty_median_px"] is not None]
    if unc:
        print(
            f"projection uncertainty (median over the image, at the boards' distance): {min(unc):.3f}-{max(unc):.3f} px"
        )
    tr = f"{t_render:.0f} s" if t_render is not None else "?"
    td = f"{t_det:.0f} s" if t_det is not None else "reused"
    print(
        f"time: render {tr}, detection {td}, calibrate {t_cal:.0f} s ("
        f"solve {s['seconds_solve']:.0f} s, uncertainty {s['seconds_uncertainty']:.0f} s)"
    )
    print(f"report: {os.path.join(a.out, 'result', 'report.md')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
