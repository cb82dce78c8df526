"""2D-stage benchmark on a 4000 x 2160 studio frame (``scripts/bench``).

::

    python -m suitcap.bench [--scene studio|patch] [--seed S] [--camera CAM] [--repeats 5]
                            [--threads 1,2] [--base-config configs/cnn.yaml] [--unoptimized] [--json PATH]

The image: by default one frame of a ``demo``-preset studio capture (an anny actor in the suit,
4000 x 2160, squares 16–29 px; 2 cameras rendered, the one seeing the most corners used),
rendered once and cached under ``--cache-dir`` (``build/bench/studio-<seed>``; the first render
of a session costs ~40 s of set-up); ``--scene patch`` uses the older analytic patch scene
(``--width`` / ``--height``).

Timed side by side in one process on that image, round robin (every variant once per repeat, so
load from other jobs hits them alike), medians over ``--repeats``, all with ``run.threads=1``:
OpenCV's raw Harris response (reference), each corner-detector plugin alone (cnn, harris,
shitomasi), and the whole 2D stage (corners + candidate quads + quad classifier + labels,
``Pipeline.process_image``) of the pipelines cnn+cnn (skipped with a note while the ``cnn`` quad
classifier is not installed) and shitomasi+tesseract. A plugin with a ``threads`` option runs
once per ``--threads`` value. The configs are derived from ``--base-config`` as in
``suitcap compare`` (each plugin with its shipped block). Reported: per-stage timings
(``timings_ms``), candidates, labels (scored against the truth), ratios to the shitomasi
detector, and the peak memory of each pipeline measured in a child process of its own (one
image through ``process_image``: ``ru_maxrss`` at the end, and above the child's own baseline
of Python + numpy + OpenCV + ``_core`` + the image). Numbers are noisy on a shared machine:
compare within one run.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

STUDIO_PRESET = "demo"
STUDIO_OVERRIDES = {"frames": 1, "keep_cameras": 2}
DETECTORS = ("cnn", "harris", "shitomasi")
PIPELINES = (("cnn", "cnn"), ("shitomasi", "tesseract"))
RATIO_TO = "shitomasi"  # the ratio column divides by this detector's time (threads 1)

# The memory probe: a fresh interpreter that imports only what a pipeline needs, reads the image,
# notes its own peak RSS, runs one image through the pipeline and notes the peak again. The peak is
# VmHWM (the high-water mark of this process image's memory), not ru_maxrss: Linux carries the
# parent's RSS at fork over into an exec'd child's ru_maxrss (and so into RUSAGE_CHILDREN), which
# would report the whole bench process (measured: every probe read the parent's 642 MB).
_CHILD = r"""
import json, resource, sys
def hwm_kb():
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1])
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
spec = json.loads(sys.argv[1])
import cv2
from suitcap import _core
img = cv2.imread(spec["image"], cv2.IMREAD_GRAYSCALE)
suit = _core.Suit.from_file(spec["suit"])
base = hwm_kb()
p = _core.Pipeline(spec["config"], spec["overrides"], spec["plugin_dirs"])
r = p.process_image(img, suit)
peak = hwm_kb()
print(json.dumps({"base_kb": base, "peak_kb": peak, "labels": len(r["labels"])}))
"""


def _median(xs):
    return statistics.median(xs) if xs else None


# --------------------------------------------------------------------------
# the image
# --------------------------------------------------------------------------
def studio_capture(cache_dir, seed: int, progress=True) -> Path:
    """The cached studio capture for ``seed`` (rendered when absent or made with other parameters)."""
    cap = Path(cache_dir) / f"studio-{seed}"
    cj = cap / "capture.json"
    if cj.is_file():
        c = json.loads(cj.read_text())
        p = c.get("params", {})
        if (
            c.get("preset") == STUDIO_PRESET
            and c.get("seed") == seed
            and all(p.get(k) == v for k, v in STUDIO_OVERRIDES.items())
        ):
            return cap
    from suitcap.studio import studio

    if progress:
        print(f"bench: rendering the studio frame into {cap} (cached for later runs)", file=sys.stderr)
    studio.generate(cap, STUDIO_PRESET, seed, dict(STUDIO_OVERRIDES), force=True, progress=progress)
    return cap


def _best_camera(cap: Path) -> str:
    """The camera whose truth has the most visible corners (frame 0)."""
    c = json.loads((cap / "capture.json").read_text())
    best, n_best = None, -1
    for cam in c["cameras"]:
        t = json.loads((cap / "truth" / "images" / cam / f"{c['frames'][0]:06d}.json").read_text())
        n = sum(1 for x in t["corners"] if x.get("state", "visible" if x.get("visible") else "hidden") == "visible")
        if n > n_best:
            best, n_best = cam, n
    return best


def _image_of(cap: Path, camera: str | None):
    c = json.loads((cap / "capture.json").read_text())
    cam = camera or _best_camera(cap)
    if cam not in c["cameras"]:
        raise SystemExit(f"bench: --camera {cam}: not in the capture (cameras: {', '.join(c['cameras'])})")
    f = c["frames"][0]
    img_path = cap / c.get("image_pattern", "images/{camera}/{frame}.png").format(
        camera=cam, frame=f"{f:0{c.get('frame_digits', 6)}d}"
    )
    truth = json.loads((cap / "truth" / "images" / cam / f"{f:06d}.json").read_text())
    return img_path, truth, cam


# --------------------------------------------------------------------------
# variants
# --------------------------------------------------------------------------
def _has_threads(avail_opts, stage, plugin) -> bool:
    return "threads" in avail_opts.get((stage, plugin), ())


def _variants(configs, avail_opts, threads, notes, unoptimized=False):
    """[(kind, name, threads or None, config record, overrides)] for every detector and pipeline; with
    ``unoptimized``, the cnn plugins once more with ``optimize: false`` (the graphs as saved)."""
    out = []
    for d in DETECTORS:
        if ("corner_detector", d) not in avail_opts:
            notes.append(f"detector {d}: plugin not installed, skipped")
            continue
        rec = configs.make(f"det-{d}", corner_detector=d)
        ts = threads if _has_threads(avail_opts, "corner_detector", d) else [None]
        for t in ts:
            ov = ["run.threads=1"] + ([f"corner_detector.threads={t}"] if t is not None else [])
            out.append(("detector", d, t, rec, ov))
            if unoptimized and "optimize" in avail_opts[("corner_detector", d)]:
                out.append(("detector", f"{d} unoptimized", t, rec, ov + ["corner_detector.optimize=false"]))
    for d, c in PIPELINES:
        name = f"{d}+{c}"
        miss = [f"{s} {p}" for s, p in (("corner_detector", d), ("quad_classifier", c)) if (s, p) not in avail_opts]
        if miss:
            notes.append(f"pipeline {name}: {', '.join(miss)} not installed, skipped")
            continue
        rec = configs.make(f"pipe-{d}+{c}", corner_detector=d, quad_classifier=c)
        with_t = [s for s, p in (("corner_detector", d), ("quad_classifier", c)) if _has_threads(avail_opts, s, p)]
        for t in threads if with_t else [None]:
            ov = ["run.threads=1"] + ([f"{s}.threads={t}" for s in with_t] if t is not None else [])
            out.append(("pipeline", name, t, rec, ov))
            opt = [s for s, p in (("corner_detector", d), ("quad_classifier", c)) if "optimize" in avail_opts[(s, p)]]
            if unoptimized and opt:
                out.append(("pipeline", f"{name} unoptimized", t, rec, ov + [f"{s}.optimize=false" for s in opt]))
    return out


def _memory(variant, img_path, suit_path, dirs):
    """Peak RSS of one image through the pipeline, in a child process of its own."""
    from suitcap import _core

    _, _, _, rec, ov = variant
    spec = {"image": str(img_path), "suit": str(suit_path), "config": rec["path"], "overrides": ov}
    spec["plugin_dirs"] = dirs
    env = dict(os.environ)
    pkg_parent = str(Path(_core.__file__).resolve().parent.parent)  # the suitcap holding this _core
    env["PYTHONPATH"] = os.pathsep.join([pkg_parent, *filter(None, [env.get("PYTHONPATH")])])
    r = subprocess.run(
        [sys.executable, "-c", _CHILD, json.dumps(spec)], capture_output=True, text=True, env=env, check=False
    )
    if r.returncode != 0:
        return {"error": (r.stderr.strip().splitlines() or ["?"])[-1]}
    m = json.loads(r.stdout.strip().splitlines()[-1])
    return {"peak_rss_mb": m["peak_kb"] / 1024, "over_base_mb": (m["peak_kb"] - m["base_kb"]) / 1024}


def _score_labels(truth, r):
    from suitcap import eval as E

    run = {
        "corners": np.asarray(r["corners"])[:, :2].tolist(),
        "quads": [{"code": q["code"], "corners": list(q["corners"])} for q in r["quads"]],
        "labels": [list(x) for x in r["labels"]],
    }
    ev = E.eval_image(truth, run)
    return {"labels_correct": ev["labels_correct"], "labels_wrong": ev["labels_wrong"]}


# --------------------------------------------------------------------------
# main
# --------------------------------------------------------------------------
def _parse_threads(s: str) -> list[int]:
    try:
        out = [int(x) for x in s.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {s!r}") from None
    if not out or any(t < 1 for t in out):
        raise argparse.ArgumentTypeError(f"expected positive integers, got {s!r}")
    return out


def main(argv=None) -> int:
    from suitcap import _core

    from .compare import CompareError, Configs, _plugin_dirs

    ap = argparse.ArgumentParser(prog="python -m suitcap.bench", description=__doc__.splitlines()[0])
    ap.add_argument("--scene", choices=("studio", "patch"), default="studio")
    ap.add_argument("--seed", type=int, default=1, help="studio / patch seed")
    ap.add_argument("--camera", help="studio camera to time (default: the one seeing the most corners)")
    ap.add_argument("--cache-dir", default="build/bench", help="where the studio capture is cached")
    ap.add_argument("--width", type=int, default=4000, help="patch scene only")
    ap.add_argument("--height", type=int, default=2160, help="patch scene only")
    ap.add_argument("--repeats", type=int, default=5, help="timed runs of every detector")
    ap.add_argument(
        "--stage-repeats", type=int, help="timed runs of every whole 2D stage (default: half the repeats, rounded up)"
    )
    ap.add_argument("--threads", type=_parse_threads, default=[1, 2], help="plugin 'threads' values (default 1,2)")
    ap.add_argument("--base-config", default="configs/cnn.yaml", help="config the variants derive from")
    ap.add_argument("--no-memory", action="store_true", help="skip the per-pipeline memory probes")
    ap.add_argument(
        "--unoptimized",
        action="store_true",
        help="also time the cnn plugins with optimize: false (no optimize_for_inference), side by side",
    )
    ap.add_argument("--json", help="also write the figures here")
    a = ap.parse_args(argv)
    stage_repeats = a.stage_repeats or max(1, (a.repeats + 1) // 2)

    with tempfile.TemporaryDirectory(prefix="suitcap-bench-") as tmp:
        try:
            configs = Configs(a.base_config, tmp)
        except CompareError as e:
            print(f"bench: {e}", file=sys.stderr)
            return 2
        if a.scene == "studio":
            cap = studio_capture(a.cache_dir, a.seed)
            img_path, truth, cam = _image_of(cap, a.camera)
            scene = {"scene": "studio", "capture": str(cap), "camera": cam, "preset": STUDIO_PRESET, "seed": a.seed}
        else:
            from suitcap.synth.patch import generate

            cap = Path(tmp) / "cap"
            generate(cap, seed=a.seed, cameras=1, frames=1, width=a.width, height=a.height, progress=False)
            img_path, truth, cam = _image_of(cap, "cam00")
            scene = {"scene": "patch", "seed": a.seed}
        img = cv2.imread(str(img_path), cv2.IMREAD_GRAYSCALE)
        suit_path = cap / "suit.json"
        suit = _core.Suit.from_file(str(suit_path))
        dirs = _plugin_dirs(configs.plugin_path)
        avail_opts = {(m["stage"], m["name"]): [o["name"] for o in m["options"]] for m in _core.list_plugins(dirs)}
        notes: list[str] = []
        variants, pipes = [], []
        for v in _variants(configs, avail_opts, a.threads, notes, a.unoptimized):
            try:
                pipes.append(_core.Pipeline(v[3]["path"], v[4], dirs))
                variants.append(v)
            except _core.Error as e:  # e.g. a plugin whose model files are missing
                thr = "" if v[2] is None else f" (threads {v[2]})"
                notes.append(f"{v[0]} {v[1]}{thr}: skipped: {str(e).replace(v[3]['path'], v[3]['shown_as'])}")
        print(
            f"image {img.shape[1]}x{img.shape[0]} ({scene['scene']}{', ' + cam if a.scene == 'studio' else ''}), "
            f"repeats {a.repeats} (2D stage {stage_repeats}), OpenCV-Python {cv2.__version__}"
        )
        for n in notes:
            print(f"note: {n}")

        cv2.setNumThreads(1)
        times: list[list[float]] = [[] for _ in variants]
        t_ref = []
        last = [None] * len(variants)
        stage_ms: list[list[dict]] = [[] for _ in variants]  # timings_ms of every timed process_image
        for r in range(max(a.repeats, stage_repeats) + 1):  # round 0: warm-up, untimed
            if r <= a.repeats:
                t0 = time.perf_counter()
                cv2.cornerHarris(img, 5, 3, 0.04)
                if r:
                    t_ref.append(time.perf_counter() - t0)
            for i, (kind, _, _, _, _) in enumerate(variants):
                if r > (a.repeats if kind == "detector" else stage_repeats):
                    continue
                p = pipes[i]
                t0 = time.perf_counter()
                out = p.detect_corners(img) if kind == "detector" else p.process_image(img, suit)
                dt = time.perf_counter() - t0
                if r:
                    times[i].append(dt)
                    if kind == "pipeline":
                        stage_ms[i].append(dict(out["timings_ms"]))
                last[i] = out

        rows = []
        for i, (kind, name, t, rec, _) in enumerate(variants):
            row = {"kind": kind, "name": name, "threads": t, "median_s": _median(times[i]), "times_s": times[i]}
            row["sources"] = rec["sources"]
            if kind == "detector":
                row["corners"] = len(last[i])
            else:
                out = last[i]
                row.update(
                    {
                        "corners": len(out["corners"]),
                        "candidates": int(out["num_candidates"]),
                        "quads": len(out["quads"]),
                        "labels": len(out["labels"]),
                        # per stage, the median over the timed runs (each its own median)
                        "timings_ms": {k: _median([m[k] for m in stage_ms[i]]) for k in out["timings_ms"]},
                        "timings_ms_runs": stage_ms[i],
                    }
                )
                row.update(_score_labels(truth, out))
            rows.append(row)
        ref_rows = [r for r in rows if r["kind"] == "detector" and r["name"] == RATIO_TO]
        t_base = ref_rows[0]["median_s"] if ref_rows else None
        for row in rows:
            row["x_shitomasi"] = row["median_s"] / t_base if t_base else None
        if not a.no_memory:
            for i, v in enumerate(variants):
                if v[0] == "pipeline":
                    rows[i]["memory"] = _memory(v, img_path, suit_path, dirs)

    peak_self = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    t_ref_m = _median(t_ref)
    print(_format(rows, t_ref_m, t_base))
    print(f"bench process peak memory {peak_self:.0f} MB (all variants together)")
    figures = {
        "format": "suitcap.bench",
        "version": 2,
        "image": [img.shape[1], img.shape[0]],
        **scene,
        "repeats": a.repeats,
        "stage_repeats": stage_repeats,
        "reference_harris_s": t_ref_m,
        "notes": notes,
        "variants": rows,
        "bench_peak_rss_mb": peak_self,
    }
    if a.json:
        from .eval import write_json_atomic

        write_json_atomic(a.json, figures)
    return 0


def _format(rows, t_ref, t_base) -> str:
    def f(v, fmt):
        return "-" if v is None else fmt.format(v)

    head = (
        f"{'what':38s} {'thr':>3s} {'median s':>9s} {'x shito':>7s} {'corners':>7s} {'cand':>6s} "
        f"{'labels (wrong)':>14s} {'corners/quads/classify/label ms':>32s} {'peak MB (+pipe)':>16s}"
    )
    lines = [head, "-" * len(head)]
    lines.append(
        f"{'opencv cornerHarris (reference)':38s} {'-':>3s} {f(t_ref, '{:9.3f}')} "
        f"{f(t_ref / t_base if t_ref and t_base else None, '{:7.2f}')}"
    )
    for r in rows:
        what = f"{r['name']}: {'corners' if r['kind'] == 'detector' else 'whole 2D stage'}"
        tm = r.get("timings_ms")
        stages = " / ".join(f"{tm[k]:.0f}" for k in ("corners", "quads", "classify", "label")) if tm else "-"
        lab = f"{r['labels']} ({r['labels_wrong']})" if "labels" in r else "-"
        mem = r.get("memory")
        if mem is None:
            mems = "-"
        elif "error" in mem:
            mems = "error"
        else:
            mems = f"{mem['peak_rss_mb']:.0f} (+{mem['over_base_mb']:.0f})"
        lines.append(
            f"{what:38s} {f(r['threads'], '{:>3d}'):>3s} {f(r['median_s'], '{:9.3f}'):>9s} "
            f"{f(r['x_shitomasi'], '{:7.2f}'):>7s} {r['corners']:>7d} {f(r.get('candidates'), '{:>6d}'):>6s} "
            f"{lab:>14s} {stages:>32s} {mems:>16s}"
        )
    for r in rows:
        if isinstance(r.get("memory"), dict) and "error" in r["memory"]:
            lines.append(f"memory probe of {r['name']} failed: {r['memory']['error']}")
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
