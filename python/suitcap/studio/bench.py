"""Studio render benchmark (``scripts/bench studio``): seconds per 4000 x 2160 image and per 16-camera frame.

Renders a capture of the chosen preset (default ``demo``: 16 cameras at 4000 x 2160) with a few frames,
everything included (skinning, deformation, rendering, visibility, truth JSON, image noise and PNG writing),
and prints: the whole generation per image, the steady state per frame and per image (frames after the
first, which also pays the one-off per-camera set-up: lens remap tables and background plates), and the
OpenGL share. The goal in the studio issue: <= 0.5 s per 4K image.
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
import tempfile
from pathlib import Path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="demo")
    ap.add_argument("--frames", type=int, default=3)
    ap.add_argument("--cameras", type=int, default=None)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", help="also write the figures here")
    a = ap.parse_args(argv)
    from .studio import generate

    over = {"frames": a.frames}
    if a.cameras:
        over["cameras"] = a.cameras
    with tempfile.TemporaryDirectory() as tmp:
        s = generate(Path(tmp) / "cap", a.preset, seed=a.seed, overrides=over, progress=True)
    t = s["timings"]
    ncam = len(s["cameras"])
    fs = t["frame_s"]
    steady = fs[1:] if len(fs) > 1 else fs
    per_frame = sum(steady) / len(steady)
    fig = {
        "preset": a.preset,
        "image": [s["width"], s["height"]],
        "cameras": ncam,
        "frames": len(fs),
        "generation_s_per_image": t["total_s"] / (ncam * len(fs)),
        "render_loop_s_per_image": s["render_s_per_image"],
        "steady_s_per_frame": per_frame,
        "steady_s_per_image": per_frame / ncam,
        "first_frame_s": fs[0],
        "gl_share": t["gl_render_s"] / max(t["render_s"], 1e-9),
        "setup_s": {k: t[k] for k in ("body_s", "suit_s", "motion_s")},
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    }
    print(f"studio bench: preset {a.preset}, {ncam} cameras x {len(fs)} frames at {s['width']}x{s['height']}")
    print(f"  steady state: {fig['steady_s_per_image']:.3f} s per image, {per_frame:.2f} s per {ncam}-camera frame")
    print(f"  first frame (incl. per-camera set-up): {fs[0]:.2f} s")
    print(f"  whole generation incl. body/suit/motion set-up: {fig['generation_s_per_image']:.3f} s per image")
    print(f"  OpenGL rendering share of the render loop: {100 * fig['gl_share']:.0f} %")
    print(f"  peak memory {fig['peak_rss_mb']:.0f} MB")
    if a.json:
        Path(a.json).write_text(json.dumps(fig, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
