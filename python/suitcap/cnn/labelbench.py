"""Wrong labels over many labeled corners: the issue's "zero wrong labels through the whole 2D
pipeline over >= 100,000 labeled corners" on held-out studio captures.

    python -m suitcap.cnn.labelbench --out DIR [--captures 8] [--frames 8] [--config configs/cnn.yaml]

Renders ``--captures`` tiny-preset studio captures (640×480 crops of 4000×2160 cameras, all 16
ring cameras, ``--frames`` frames each) of new actors (seeds 5001, 5002, ...) in the held-out
glyph styles, cycling through the motions, runs the whole pipeline (``suitcap-run``'s code, the
given config) on each and scores it with ``suitcap eval``. Resumable: a capture whose
``eval.json`` exists is not redone, unless its run was made with another config (its ``summary.json``
``config_hash`` is not the given config's): then it is run and scored again. ``--rescore`` scores
the runs in DIR again without running anything (after a change of the scorer). Prints per capture
and in total: visible corners, labeled 2D corners, wrong labels, the labeled fraction of visible
corners, and the 3D points; with the config's
``multiview.enabled``, the same for the labels after the multi-view check (the frames' ``labels``), and with
``temporal.enabled`` after the temporal propagation (``temporal/<f>.json``, with its 3D points).
Wrong labels are split as ``suitcap eval`` splits them: wrong ids (the claimed corner is not there),
right ids where the truth calls the corner hidden, and mislocated ones (the claimed corner 1.5-3 px
from the detection). Writes DIR/labelbench.json. ``--list-wrong`` lists the last stage's wrong ids and the
stage that gave each; ``--unlabeled`` counts where the visible corners the last stage left unlabeled are
(not detected, a point but not this camera, one camera only, a whole square no camera labeled and why, ...),
also by the size of the squares in the image (``--size-bands``: the bands' lower edges in px).
"""

from __future__ import annotations

import argparse
import functools
import json
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np

MOTIONS = ("yoga", "calisthenics", "walk", "gymnastics", "roll")
# the label counts summed per stage (after the multi-view check, after the temporal propagation)
STAGE_KEYS = ("labels", "labeled_ids", "wrong", "wrong_id", "wrong_near_invisible_truth", "wrong_mislocated")


def _run_config_hash(run: Path) -> str | None:
    """The config hash a pipeline run in ``run`` records (its summary.json), None when it has none."""
    try:
        return json.loads((run / "summary.json").read_text()).get("config_hash")
    except (OSError, ValueError, AttributeError):
        return None


def run(
    out: Path,
    captures: int,
    frames: int,
    config: Path,
    seed0: int = 5001,
    progress=True,
    render_only=False,
    rescore=False,
) -> dict:
    import suitcap
    from suitcap import eval as ev
    from suitcap.studio.studio import generate
    from suitcap.synth.cameramodel import atomic_write_bytes

    core = suitcap.core()
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    t0 = time.time()
    # the runs already in OUT count only when made with this config
    want = None if rescore or render_only else core.Pipeline(str(config), [], list(suitcap.plugin_dirs())).config_hash
    for k in range(captures):
        seed = seed0 + k
        cap = out / f"cap-{seed}"
        res = cap / "eval.json"
        redo = rescore or not res.is_file()
        if rescore:
            if not (cap / "run" / "frames").is_dir():
                raise SystemExit(f"labelbench: --rescore: {cap / 'run'} holds no pipeline run")
        elif not redo and want is not None and (made := _run_config_hash(cap / "run")) != want:
            # its eval.json is replaced (atomically) once the new run is scored
            redo = True
            if progress:
                print(
                    f"[labelbench] {cap.name}: its run was made with config {made}, not {want}: run again",
                    file=sys.stderr,
                )
        if redo:
            params = {"keep_cameras": 16, "frames": frames, "motion": MOTIONS[k % len(MOTIONS)], "styles": "heldout"}
            if not (cap / "capture" / "capture.json").is_file():
                generate(cap / "capture", "tiny", seed, params, force=True, progress=False)
            if render_only:
                if progress:
                    print(f"[labelbench] rendered {k + 1}/{captures} ({time.time() - t0:.0f} s)", file=sys.stderr)
                continue
            if not rescore:
                images = str(cap / "capture" / "images" / "{camera}" / "{frame}.png")
                core.run_capture(
                    str(config), str(cap / "capture" / "rig"), str(cap / "capture" / "suit.json"), images,
                    str(cap / "run"), [], list(suitcap.plugin_dirs()), False, True, True,
                )  # fmt: skip
            r = ev.evaluate(cap / "capture", cap / "run", c3d=None)
            rec = {"points3d": r["points3d"], "seed": seed}
            for key in ("labels", "labels_multiview", "labels_temporal"):
                st = r.get(key)
                rec[key] = None if st is None else dict(st, wrong_list=st["wrong_list"][:200], wrong_ids=_wrong_ids(st))
            rec["points3d_temporal"] = r.get("points3d_temporal")
            atomic_write_bytes(res, json.dumps(rec).encode())
        r = json.loads(res.read_text())
        lab, p3 = r["labels"], r["points3d"]
        row = {
            "seed": seed,
            "visible": lab["visible"],
            "labels": lab["labels"],
            "labeled_ids": lab["labeled_ids"],
            "wrong": lab["wrong"],
            "wrong_near_invisible_truth": lab["wrong_near_invisible_truth"],
            "wrong_mislocated": lab.get("wrong_mislocated", 0),
            "wrong_id": lab.get("wrong_id", lab["wrong"] - lab["wrong_near_invisible_truth"]),
            "labeled_fraction": lab["labeled_fraction"],
            "points": p3["points"],
            "points_wrong": p3["wrong"],
            "wrong_list": lab["wrong_list"][:20],
        }
        for stage in ("multiview", "temporal"):
            st = r.get(f"labels_{stage}")
            if st is not None:
                row[stage] = {k: st[k] for k in STAGE_KEYS + ("labeled_fraction",)}
                row[stage]["wrong_list"] = st["wrong_list"][:20]
        if r.get("points3d_temporal") is not None:
            row["temporal"]["points"] = r["points3d_temporal"]["points"]
            row["temporal"]["points_wrong"] = r["points3d_temporal"]["wrong"]
        row["wrong_id_origins"] = wrong_id_origins(r)
        rows.append(row)
        if progress:
            el = time.time() - t0
            print(
                f"[labelbench] {k + 1}/{captures} seed {seed}: {row['labels']} labels, {row['wrong']} wrong "
                f"({row['wrong_id']} wrong ids), "
                f"labeled {row['labeled_fraction']:.3f}"
                + _stage_progress(row, "multiview", "after the multi-view check")
                + _stage_progress(row, "temporal", "after the temporal propagation")
                + f"; {el:.0f} s, ETA {el / (k + 1) * (captures - k - 1):.0f} s",
                file=sys.stderr,
                flush=True,
            )
    tot = {
        key: sum(r[key] for r in rows)
        for key in (
            "visible",
            "labels",
            "labeled_ids",
            "wrong",
            "wrong_id",
            "wrong_near_invisible_truth",
            "wrong_mislocated",
            "points",
            "points_wrong",
        )  # fmt: skip
    }
    tot["labeled_fraction_mean"] = sum(r["labeled_fraction"] for r in rows) / max(len(rows), 1)
    for stage in ("multiview", "temporal"):
        st_rows = [r[stage] for r in rows if stage in r]
        if st_rows and len(st_rows) == len(rows):
            keys = STAGE_KEYS + (("points", "points_wrong") if stage == "temporal" else ())
            tot[stage] = {k: sum(r.get(k, 0) for r in st_rows) for k in keys}
    summary = {"config": str(config), "frames": frames, "captures": rows, "total": tot}
    atomic_write_bytes(out / "labelbench.json", json.dumps(summary, indent=1).encode())
    return summary


def _wrong_ids(stage: dict) -> list:
    """The wrong-id entries of a stage's ``wrong_list`` (all of them; ``suitcap eval``'s ``kind``)."""
    return [w for w in stage["wrong_list"] if w.get("kind") == "wrong_id"]


def wrong_id_origins(rec: dict) -> list:
    """The wrong ids of a capture's last stage (temporal, else the multi-view check, else the images'), each with
    ``from``: the stage that first gave that label (``image``, ``multiview`` or ``temporal``)."""
    stages = [s for s in ("labels", "labels_multiview", "labels_temporal") if rec.get(s) is not None]

    def ids(stage):
        st = rec[stage]
        return st["wrong_ids"] if "wrong_ids" in st else _wrong_ids(st)

    key = lambda w: (w["camera"], w["frame"], w["corner_index"], w["claimed_id"])  # noqa: E731
    seen = [{key(w) for w in ids(s)} for s in stages]
    names = {"labels": "image", "labels_multiview": "multiview", "labels_temporal": "temporal"}
    out = []
    for w in ids(stages[-1]):
        first = next(k for k, s in enumerate(seen) if key(w) in s)
        out.append(dict(w, **{"from": names[stages[first]]}))
    return out


# Where a visible corner of a camera is, after the last stage: the first of these that applies (UNLABELED_TITLES).
UNLABELED = (
    "labeled",
    "not_detected",
    "labeled_as_another",
    "point",
    "other_camera",
    "whole_square",
    "no_whole_square",
)
# ... and for "whole_square", the best case over the cameras that see one of its code squares whole
WHOLE_SQUARE = ("unsure_right", "labeled_quad_dropped", "unsure_wrong", "unread", "no_valid_quad", "corner_undetected")
UNLABELED_TITLES = {
    "labeled": "labeled with its id",
    "not_detected": "not detected",
    "labeled_as_another": "its detection labeled as another id",
    "point": "its id has a point, this camera not labeled",
    "other_camera": "labeled in another camera, no point",
    "whole_square": "a code square of it seen whole in some camera, no camera labeled it",
    "no_whole_square": "no camera labeled it, none sees a code square of it whole",
    "unsure_right": "one camera's unsure read, right",
    "labeled_quad_dropped": "a quad that labeled, its labels dropped",
    "unsure_wrong": "an unsure read, wrong",
    "unread": "a valid square, unread",
    "no_valid_quad": "no valid quad",
    "corner_undetected": "a corner of the square not detected",
}


# Bands of a corner's square size in the image (px): the longest side of the code squares through it, from the truth.
# ``--size-bands`` sets others (the lower edges, from 0).
SIZE_BANDS = (0.0, 16.0, 20.0, 25.0, 30.0, 40.0)


@functools.lru_cache(maxsize=8)
def size_band_names(bands=SIZE_BANDS) -> tuple:
    """The names of the bands with these lower edges (a tuple): "0-16", ..., ">= 40"; made once per tuple, as
    :func:`_size_band` asks for them at every corner."""
    return tuple(f"{lo:g}-{hi:g}" for lo, hi in zip(bands[:-1], bands[1:], strict=True)) + (f">= {bands[-1]:g}",)


def parse_size_bands(text: str) -> tuple:
    """``--size-bands``: comma-separated lower edges in px, from 0 and increasing ("0,16,20,25")."""
    try:
        bands = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise ValueError(f"--size-bands {text!r}: comma-separated numbers (px), e.g. 0,16,20,25,30,40") from None
    rising = all(b > a for a, b in zip(bands[:-1], bands[1:], strict=True))
    if len(bands) < 2 or bands[0] != 0 or not all(np.isfinite(bands)) or not rising:
        raise ValueError(f"--size-bands {text!r}: at least two increasing edges, the first 0")
    return bands


def _size_band(side: float, bands=SIZE_BANDS) -> str:
    """The :func:`size_band_names` entry of a longest side ("20-25", ">= 40"); "-" where no code square of it is
    projected."""
    if not side > 0:
        return "-"
    return size_band_names(bands)[int(np.searchsorted(bands, side, side="right")) - 1]


def _longest_sides(truth: dict) -> dict:
    """Corner id -> the longest side (px) of the truth's code squares through it whose four corners are projected."""
    txy = truth["txy"]
    out = {}
    for sq in truth["squares"]:
        c = sq["corners"]
        if len(c) != 4 or not all(0 <= i < len(txy) and np.isfinite(txy[i]).all() for i in c):
            continue
        side = max(float(np.linalg.norm(txy[c[i]] - txy[c[(i + 1) % 4]])) for i in range(4))
        for i in c:
            out[i] = max(out.get(i, 0.0), side)
    return out


def _square_case(square: dict, near: dict, run: dict) -> str:
    """What one camera made of a code square it sees whole (a WHOLE_SQUARE case): ``near`` maps the visible corner
    ids to their nearest detections, ``run`` is the parsed image result with its ``unsure`` quads."""
    ks = [near.get(c) for c in square["corners"]]
    if None in ks:
        return "corner_undetected"
    ds = set(ks)
    if any(idx is not None and set(idx) == ds for _, idx in run["quads"]):
        return "labeled_quad_dropped"
    for q in run["unsure"]:
        if set(q.get("corners", [])) == ds:
            if not q.get("code"):
                return "unread"
            return "unsure_right" if q["code"] == square["code"] else "unsure_wrong"
    return "no_valid_quad"


def unlabeled(capture: Path, run: Path, tol: float | None = None, bands=SIZE_BANDS) -> dict:
    """Every camera-visible corner of a capture's run, counted once in the first UNLABELED bucket that applies to it
    after the run's last stage (``temporal/`` if there, else the frames' labels of the multi-view check, else the
    images' own; points from the same), and the "whole_square" ones again by WHOLE_SQUARE. A label counts as the
    scorer counts it: its detection within ``tol`` (the scorer's 1.5 px) of the corner. ``by_size`` holds the same
    UNLABELED counts per band of the corner's square size in that camera (``bands``: the lower edges,
    :func:`_size_band`)."""
    from suitcap import eval as ev

    tol = ev.MATCH_PX if tol is None else tol
    cap = json.loads((capture / "capture.json").read_text())
    counts = dict.fromkeys(UNLABELED, 0) | dict.fromkeys(WHOLE_SQUARE, 0)
    by_size: dict = {}
    rank = {k: i for i, k in enumerate(WHOLE_SQUARE)}
    for f in cap["frames"]:
        stage, pts = None, set()
        for folder in ("temporal", "frames"):
            p = run / folder / f"{f:06d}.json"
            if p.is_file():
                j = json.loads(p.read_text())
                if "labels" in j:
                    stage, pts = j["labels"], {int(q["id"]) for q in j.get("points", [])}
                    break
        T, det, labs, near, right, n_right = {}, {}, {}, {}, {}, Counter()
        for cam in cap["cameras"]:
            tp = capture / "truth" / "images" / cam / f"{f:06d}.json"
            rp = run / "images" / cam / f"{f:06d}.json"
            T[cam] = ev.parse_truth_image(json.loads(tp.read_text()), str(tp))
            rj = json.loads(rp.read_text())
            R = ev.parse_run_image(rj, str(rp))
            R["unsure"] = rj.get("unsure_quads", [])
            det[cam] = R
            labs[cam] = [(int(a), int(b)) for a, b in (stage.get(cam, []) if stage is not None else R["labels"])]
            # the nearest detection within tol of each visible corner
            txy, st = T[cam]["txy"], T[cam]["state"]
            m = {}
            if len(R["det"]):
                for cid in np.nonzero(st == "visible")[0]:
                    d = np.linalg.norm(R["det"] - txy[cid], axis=1)
                    if d.min() <= tol:
                        m[int(cid)] = int(np.argmin(d))
            near[cam] = m
            d = R["det"]
            right[cam] = {
                b for a, b in labs[cam]
                if 0 <= a < len(d) and 0 <= b < len(txy) and st[b] == "visible" and np.linalg.norm(d[a] - txy[b]) <= tol
            }  # fmt: skip
            n_right.update(right[cam])
        best_square = {}  # corner id -> best WHOLE_SQUARE case over the cameras
        for cam in cap["cameras"]:
            for s in T[cam]["squares"]:
                if not s["positive"]:
                    continue
                case = _square_case(s, near[cam], det[cam])
                for c in s["corners"]:
                    if c not in best_square or rank[case] < rank[best_square[c]]:
                        best_square[c] = case
        for cam in cap["cameras"]:
            labeled_det = {a for a, _ in labs[cam]}
            sides = _longest_sides(T[cam])
            for cid in np.nonzero(T[cam]["state"] == "visible")[0]:
                cid = int(cid)
                if cid in right[cam]:
                    b = "labeled"
                elif cid not in near[cam]:
                    b = "not_detected"
                elif near[cam][cid] in labeled_det:
                    b = "labeled_as_another"
                elif cid in pts:
                    b = "point"
                elif n_right[cid] > 0:
                    b = "other_camera"
                elif cid in best_square:
                    b = "whole_square"
                    counts[best_square[cid]] += 1
                else:
                    b = "no_whole_square"
                counts[b] += 1
                band = by_size.setdefault(_size_band(sides.get(cid, 0.0), bands), dict.fromkeys(UNLABELED, 0))
                band[b] += 1
    counts["visible"] = sum(counts[k] for k in UNLABELED)
    counts["by_size"] = by_size
    return counts


def add_unlabeled(a: dict | None, b: dict) -> dict:
    """The sum of two :func:`unlabeled` counts (``a`` None: a copy of ``b``)."""
    a = a or {}
    sizes = {band: Counter(c) for band, c in a.get("by_size", {}).items()}
    for band, c in b["by_size"].items():
        sizes.setdefault(band, Counter()).update(c)
    out = {k: a.get(k, 0) + v for k, v in b.items() if k != "by_size"}
    out["by_size"] = {band: dict(c) for band, c in sizes.items()}
    return out


def format_unlabeled(c: dict, bands=SIZE_BANDS) -> str:
    """The buckets of :func:`unlabeled` as a table: corners and share of the visible corners; the size bands in the
    order of ``bands`` (those :func:`unlabeled` counted with)."""
    n = max(c["visible"], 1)
    lines = [f"{c['visible']} camera-visible corners, after the last stage:"]
    for k in UNLABELED:
        lines.append(f"  {UNLABELED_TITLES[k]:70s} {c[k]:8d} {100 * c[k] / n:6.2f} %")
        if k == "whole_square":
            for w in WHOLE_SQUARE:
                lines.append(f"    {UNLABELED_TITLES[w]:68s} {c[w]:8d} {100 * c[w] / n:6.2f} %")
    sizes = c.get("by_size") or {}
    if sizes:
        order = (*size_band_names(bands), "-")
        cols = [k for k in UNLABELED if k != "labeled_as_another"]
        lines.append("by the longest side of its code squares in that camera (px): share of the visible corners, then")
        lines.append("each bucket's share of the band's corners")
        lines.append(f"  {'side':>8s} {'share':>7s} " + " ".join(f"{k[:14]:>14s}" for k in cols))
        for band in (b for b in order if b in sizes):
            m = max(sum(sizes[band].values()), 1)
            row = " ".join(f"{sizes[band][k] / m:14.3f}" for k in cols)
            lines.append(f"  {band:>8s} {sum(sizes[band].values()) / n:7.3f} {row}")
    return "\n".join(lines)


def _stage_progress(row: dict, stage: str, title: str) -> str:
    m = row.get(stage)
    if m is None:
        return ""
    return (
        f"; {title} {m['labels']} labels, {m['wrong']} wrong ({m['wrong_id']} wrong ids), "
        f"labeled {m['labeled_fraction']:.3f}"
    )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m suitcap.cnn.labelbench", description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--captures", type=int, default=8)
    ap.add_argument("--frames", type=int, default=8)
    ap.add_argument("--config", type=Path, default=Path("configs/cnn.yaml"), help="relative to the working directory")
    ap.add_argument("--seed", type=int, default=5001, help="first actor seed")
    ap.add_argument("--render-only", action="store_true", help="only render the captures (for a later run)")
    ap.add_argument(
        "--rescore", action="store_true", help="score the runs already in OUT again (a scorer change); runs nothing"
    )
    ap.add_argument(
        "--list-wrong", action="store_true", help="list the last stage's wrong ids and the stage that gave each"
    )
    ap.add_argument(
        "--unlabeled",
        action="store_true",
        help="count where the visible corners the last stage did not label are (not detected, no point, ...)",
    )
    ap.add_argument(
        "--size-bands",
        default=",".join(f"{b:g}" for b in SIZE_BANDS),
        help="with --unlabeled: the lower edges (px) of the bands of the squares' longest side (default %(default)s)",
    )
    a = ap.parse_args(argv)
    try:
        bands = parse_size_bands(a.size_bands)
    except ValueError as e:
        ap.error(str(e))
    s = run(a.out, a.captures, a.frames, a.config, a.seed, render_only=a.render_only, rescore=a.rescore)
    if a.render_only:
        return 0
    t = s["total"]
    print(
        f"{len(s['captures'])} captures: {t['labels']} labeled 2D corners, {t['wrong']} wrong labels (wrong ids "
        f"{t['wrong_id']}, truth hidden there {t['wrong_near_invisible_truth']}, mislocated 1.5-3 px "
        f"{t['wrong_mislocated']}), "
        f"labeled fraction of visible corners {t['labeled_ids'] / max(t['visible'], 1):.4f} (per capture mean "
        f"{t['labeled_fraction_mean']:.4f}); 3D points {t['points']}, wrong {t['points_wrong']}"
    )
    for stage, title in (("multiview", "after the multi-view check"), ("temporal", "after the temporal propagation")):
        m = t.get(stage)
        if m:
            print(
                f"{title}: {m['labels']} labeled 2D corners, {m['wrong']} wrong labels (wrong ids "
                f"{m['wrong_id']}, truth hidden there {m['wrong_near_invisible_truth']}, mislocated 1.5-3 px "
                f"{m['wrong_mislocated']}), labeled fraction of visible corners "
                f"{m['labeled_ids'] / max(t['visible'], 1):.4f}"
                + (f"; 3D points {m['points']}, wrong {m['points_wrong']}" if "points" in m else "")
            )
    if a.list_wrong:
        for row in s["captures"]:
            for w in row["wrong_id_origins"]:
                print(
                    f"wrong id: seed {row['seed']} {w['camera']}/{w['frame']:06d} detection {w['corner_index']} "
                    f"claims {w['claimed_id']}, nearest truth {w['nearest_id']} ({w['nearest_state']}) at "
                    f"{'-' if w['nearest_px'] is None else format(w['nearest_px'], '.2f')} px"
                    + (
                        ""
                        if w.get("visible_other_id") is None
                        else f", on visible corner {w['visible_other_id']} ({w['visible_other_px']:.2f} px)"
                    )
                    + f"; from the {w['from']} stage"
                )
    if a.unlabeled:
        tot = None
        for row in s["captures"]:
            cap = a.out / f"cap-{row['seed']}"
            tot = add_unlabeled(tot, unlabeled(cap / "capture", cap / "run", bands=bands))
        if tot is not None:
            print(format_unlabeled(tot, bands))
    return 0


if __name__ == "__main__":
    sys.exit(main())
