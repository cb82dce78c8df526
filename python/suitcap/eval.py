"""Score a pipeline run folder against a synthetic capture's truth.

API: :func:`evaluate(capture_dir, run_dir) -> dict`; :func:`format_table(result)`.
Metric definitions: docs/capture-format.md ("Evaluation metrics").
"""

from __future__ import annotations

import json
import os

import numpy as np

MATCH_PX = 1.5  # 2D match / label / quad tolerance (pixels)
WRONG_3D_MM = 10.0  # a 3D point whose id is off by more than this is wrong


# --------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------
def _load_json(path):
    with open(path, "r", encoding="utf-8") as f:
        return json.load(f)


def _stats(x, pcts=(50, 95, 99)):
    x = np.asarray(x, dtype=np.float64)
    if x.size == 0:
        out = {"n": 0, "mean": None, "median": None, "max": None}
        for p in pcts:
            if p != 50:
                out[f"p{p}"] = None
        return out
    out = {"n": int(x.size), "mean": float(x.mean()), "median": float(np.median(x)), "max": float(x.max())}
    for p in pcts:
        if p != 50:
            out[f"p{p}"] = float(np.percentile(x, p))
    return out


def _ratio(a, b):
    return float(a) / float(b) if b else None


def candidate_pairs(det, truth, tol=MATCH_PX):
    """All (det_idx, truth_idx, dist) with dist <= tol, via a uniform grid of cell
    size tol (each detection looks at the 3x3 neighbouring cells): O((N+M) log M)
    time and memory proportional to the number of candidates, never N*M."""
    det = np.asarray(det, dtype=np.float64).reshape(-1, 2)
    truth = np.asarray(truth, dtype=np.float64).reshape(-1, 2)
    e = np.zeros(0, dtype=np.int64)
    if len(det) == 0 or len(truth) == 0:
        return e, e.copy(), np.zeros(0)
    okd = np.nonzero(np.isfinite(det).all(1))[0]
    okt = np.nonzero(np.isfinite(truth).all(1))[0]
    if len(okd) == 0 or len(okt) == 0:
        return e, e.copy(), np.zeros(0)
    cd = np.floor(det[okd] / tol).astype(np.int64)
    ct = np.floor(truth[okt] / tol).astype(np.int64)
    lo = np.minimum(cd.min(0), ct.min(0)) - 1
    hi = np.maximum(cd.max(0), ct.max(0)) + 1
    ny = int(hi[1] - lo[1] + 1)
    key = lambda c: (c[:, 0] - lo[0]) * ny + (c[:, 1] - lo[1])  # noqa: E731
    kt = key(ct)
    order = np.argsort(kt, kind="stable")
    skt = kt[order]
    ii, jj = [], []
    for ox in (-1, 0, 1):
        for oy in (-1, 0, 1):
            k = key(cd + np.array([ox, oy]))
            a = np.searchsorted(skt, k, "left")
            b = np.searchsorted(skt, k, "right")
            cnt = b - a
            sel = np.nonzero(cnt > 0)[0]
            if len(sel) == 0:
                continue
            c = cnt[sel]
            tot = int(c.sum())
            within = np.arange(tot) - np.repeat(np.cumsum(c) - c, c)
            ii.append(np.repeat(sel, c))
            jj.append(order[np.repeat(a[sel], c) + within])
    if not ii:
        return e, e.copy(), np.zeros(0)
    ii = okd[np.concatenate(ii)]
    jj = okt[np.concatenate(jj)]
    dd = np.linalg.norm(det[ii] - truth[jj], axis=1)
    keep = dd <= tol
    return ii[keep], jj[keep], dd[keep]


def match_points(det, truth, tol=MATCH_PX):
    """One-to-one greedy matching of det (N,2) to truth (M,2) within tol.

    All pairs closer than tol are sorted by distance (ties: detection index,
    then truth index) and accepted greedily, each detection and each truth
    point used at most once. Returns (det_idx, truth_idx, dist) of the matches.
    """
    ii, jj, dd = candidate_pairs(det, truth, tol)
    order = np.lexsort((jj, ii, dd))
    used_d, used_t = set(), set()
    mi, mj, md = [], [], []
    for k in order:
        a, b = int(ii[k]), int(jj[k])
        if a not in used_d and b not in used_t:
            used_d.add(a)
            used_t.add(b)
            mi.append(a)
            mj.append(b)
            md.append(float(dd[k]))
    return np.array(mi, dtype=np.int64), np.array(mj, dtype=np.int64), np.array(md)


def _near_any(pts, ref, tol):
    """Boolean mask: pts (N,2) within tol of any ref (M,2)."""
    out = np.zeros(len(np.asarray(pts).reshape(-1, 2)), bool)
    ii, _, _ = candidate_pairs(pts, ref, tol)
    out[ii] = True
    return out


# --------------------------------------------------------------------------
# per image
# --------------------------------------------------------------------------
def eval_image(truth: dict, run: dict | None, tol=MATCH_PX) -> dict:
    ids = np.array([c["id"] for c in truth["corners"]], dtype=np.int64)
    nid = int(ids.max()) + 1 if len(ids) else 0
    txy = np.full((nid, 2), np.nan)
    tvis = np.zeros(nid, bool)
    for c in truth["corners"]:
        txy[c["id"]] = c["xy"]
        tvis[c["id"]] = bool(c["visible"])
    vis_ids = np.nonzero(tvis)[0]
    n_vis = int(len(vis_ids))
    squares_by_code = {s["code"]: s for s in truth["squares"]}
    n_fv = sum(1 for s in truth["squares"] if s["fully_visible"])
    res = {
        "camera": truth["camera"],
        "frame": truth["frame"],
        "missing": run is None,
        "visible": n_vis,
        "fully_visible_squares": n_fv,
    }
    if run is None:
        run = {"corners": [], "quads": [], "labels": []}

    det = np.array([c[:2] for c in run.get("corners", [])], dtype=np.float64).reshape(-1, 2)
    # ---- corners ----
    di, tj, dist = match_points(det, txy[vis_ids], tol)
    matched = np.zeros(len(det), bool)
    matched[di] = True
    ignore_xy = np.array(truth.get("ignore_xy", []), dtype=np.float64).reshape(-1, 2)
    ignored = (~matched) & _near_any(det, ignore_xy, tol)
    tp = int(len(di))
    res.update(
        {
            "detections": int(len(det)),
            "tp": tp,
            "fn": n_vis - tp,
            "fp": int(len(det) - tp - ignored.sum()),
            "ignored": int(ignored.sum()),
            "_loc_err": dist,
        }
    )
    # ---- labels ----
    n_correct, n_wrong, n_wrong_invis = 0, 0, 0
    correct_ids = set()
    for lab in run.get("labels", []):
        ci, cid = int(lab[0]), int(lab[1])
        ok = False
        near = False
        if 0 <= ci < len(det) and 0 <= cid < nid and np.isfinite(txy[cid, 0]):
            near = bool(np.linalg.norm(det[ci] - txy[cid]) <= tol)
            ok = near and bool(tvis[cid])
        if ok:
            n_correct += 1
            correct_ids.add(cid)
        else:
            n_wrong += 1
            if near:
                n_wrong_invis += 1
    res.update(
        {
            "labels": len(run.get("labels", [])),
            "labels_correct": n_correct,
            "labels_wrong": n_wrong,
            "labels_wrong_near_invisible_truth": n_wrong_invis,
            "labeled_ids": len(correct_ids & set(vis_ids.tolist())),
        }
    )
    # ---- quads ----
    q_ok, q_bad = 0, 0
    codes_ok = set()
    for q in run.get("quads", []):
        sq = squares_by_code.get(q.get("code"))
        ok = False
        idx = [int(v) for v in q.get("corners", [])]
        if sq is not None and len(idx) == 4 and all(0 <= v < len(det) for v in idx):
            tq = txy[np.array(sq["corners"])]
            ok = bool(np.all(np.linalg.norm(det[idx] - tq, axis=1) <= tol))
        if ok:
            q_ok += 1
            codes_ok.add(q["code"])
        else:
            q_bad += 1
    res.update(
        {"quads": q_ok + q_bad, "quads_correct": q_ok, "quads_wrong": q_bad, "quads_distinct_correct": len(codes_ok)}
    )
    return res


# --------------------------------------------------------------------------
# per frame 3D
# --------------------------------------------------------------------------
def eval_frame(truth_frame: dict, run_frame: dict | None, vis_count: np.ndarray) -> dict:
    txyz = {c["id"]: np.asarray(c["xyz_mm"], float) for c in truth_frame["corners"]}
    n_all = len(txyz)
    pts = run_frame.get("points", []) if run_frame else []
    errs, wrong, unknown = [], 0, 0
    correct_ids = set()
    for p in pts:
        pid = int(p["id"])
        if pid not in txyz:
            unknown += 1
            wrong += 1
            continue
        e = float(np.linalg.norm(np.asarray(p["xyz_mm"], float) - txyz[pid]))
        if e > WRONG_3D_MM:
            wrong += 1
        else:
            errs.append(e)
            correct_ids.add(pid)
    ids2 = {i for i in txyz if vis_count[i] >= 2}
    return {
        "frame": truth_frame["frame"],
        "missing": run_frame is None,
        "points": len(pts),
        "correct": len(errs),
        "wrong": wrong,
        "unknown_id": unknown,
        "visible_2plus": len(ids2),
        "covered_2plus": len(ids2 & correct_ids),
        "coverage_2plus": _ratio(len(ids2 & correct_ids), len(ids2)),
        "coverage_all": _ratio(len(correct_ids), n_all),
        "_err": errs,
        "_n_all": n_all,
        "_n_cov_all": len(correct_ids),
    }


# --------------------------------------------------------------------------
# whole capture
# --------------------------------------------------------------------------
def evaluate(capture_dir, run_dir, tol=MATCH_PX) -> dict:
    capture_dir = os.fspath(capture_dir)
    run_dir = os.fspath(run_dir)
    cap = _load_json(os.path.join(capture_dir, "capture.json"))
    cams, frames = cap["cameras"], cap["frames"]
    per_image, per_frame = [], []
    for f in frames:
        vis_count = None
        for cam in cams:
            t = _load_json(os.path.join(capture_dir, "truth", "images", cam, f"{f:06d}.json"))
            rp = os.path.join(run_dir, "images", cam, f"{f:06d}.json")
            r = _load_json(rp) if os.path.isfile(rp) else None
            per_image.append(eval_image(t, r, tol))
            v = np.zeros(max(c["id"] for c in t["corners"]) + 1, np.int64)
            for c in t["corners"]:
                v[c["id"]] += bool(c["visible"])
            vis_count = v if vis_count is None else vis_count + v
        tf = _load_json(os.path.join(capture_dir, "truth", "frames", f"{f:06d}.json"))
        rp = os.path.join(run_dir, "frames", f"{f:06d}.json")
        per_frame.append(eval_frame(tf, _load_json(rp) if os.path.isfile(rp) else None, vis_count))

    S = lambda key, lst: int(sum(x[key] for x in lst))  # noqa: E731
    loc = np.concatenate([x["_loc_err"] for x in per_image]) if per_image else np.zeros(0)
    tp, fn, fp = S("tp", per_image), S("fn", per_image), S("fp", per_image)
    vis = S("visible", per_image)
    corners = {
        "visible": vis,
        "detections": S("detections", per_image),
        "tp": tp,
        "fn": fn,
        "fp": fp,
        "ignored": S("ignored", per_image),
        "recall": _ratio(tp, tp + fn),
        "precision": _ratio(tp, tp + fp),
        "loc_err_px": _stats(loc, (50, 99)),
    }
    labels = {
        "visible": vis,
        "labels": S("labels", per_image),
        "correct": S("labels_correct", per_image),
        "wrong": S("labels_wrong", per_image),
        "wrong_near_invisible_truth": S("labels_wrong_near_invisible_truth", per_image),
        "labeled_ids": S("labeled_ids", per_image),
        "labeled_fraction": _ratio(S("labeled_ids", per_image), vis),
    }
    nfv = S("fully_visible_squares", per_image)
    quads = {
        "accepted": S("quads", per_image),
        "correct": S("quads_correct", per_image),
        "wrong": S("quads_wrong", per_image),
        "fully_visible_squares": nfv,
        "distinct_correct": S("quads_distinct_correct", per_image),
        "recall": _ratio(S("quads_distinct_correct", per_image), nfv),
    }
    err3 = np.array([e for x in per_frame for e in x["_err"]])
    v2 = S("visible_2plus", per_frame)
    c2 = S("covered_2plus", per_frame)
    nall = S("_n_all", per_frame)
    call = S("_n_cov_all", per_frame)
    points = {
        "points": S("points", per_frame),
        "correct": S("correct", per_frame),
        "wrong": S("wrong", per_frame),
        "unknown_id": S("unknown_id", per_frame),
        "err_mm": _stats(err3, (50, 95)),
        "visible_2plus": v2,
        "covered_2plus": c2,
        "coverage_2plus": _ratio(c2, v2),
        "coverage_all": _ratio(call, nall),
    }
    clean = lambda d: {k: v for k, v in d.items() if not k.startswith("_")}  # noqa: E731
    pim = []
    for x in per_image:
        y = clean(x)
        y["recall"] = _ratio(x["tp"], x["tp"] + x["fn"])
        y["precision"] = _ratio(x["tp"], x["tp"] + x["fp"])
        y["loc_err_px_median"] = float(np.median(x["_loc_err"])) if len(x["_loc_err"]) else None
        pim.append(y)
    pfr = []
    for x in per_frame:
        y = clean(x)
        y["err_mm"] = _stats(x["_err"], (50, 95))
        pfr.append(y)
    return {
        "format": "suitcap.eval",
        "version": 1,
        "capture": capture_dir,
        "run": run_dir,
        "match_px": tol,
        "wrong_3d_mm": WRONG_3D_MM,
        "missing_images": [f"{x['camera']}/{x['frame']:06d}" for x in per_image if x["missing"]],
        "missing_frames": [x["frame"] for x in per_frame if x["missing"]],
        "corners": corners,
        "labels": labels,
        "quads": quads,
        "points3d": points,
        "per_image": pim,
        "per_frame": pfr,
    }


def _f(v, fmt="{:.3f}"):
    return "-" if v is None else fmt.format(v)


def format_table(r: dict) -> str:
    c, lab, q, p = r["corners"], r["labels"], r["quads"], r["points3d"]
    le, e3 = c["loc_err_px"], p["err_mm"]
    lines = [
        f"suitcap eval  capture={r['capture']}  run={r['run']}",
        f"{'images':<9} {len(r['per_image'])}  missing {len(r['missing_images'])}   "
        f"frames {len(r['per_frame'])}  missing {len(r['missing_frames'])}",
        f"{'corners':<9} TP {c['tp']:>6}  FN {c['fn']:>6}  FP {c['fp']:>6}  ign {c['ignored']:>4}  "
        f"recall {_f(c['recall'])}  precision {_f(c['precision'])}",
        f"{'':<9} loc err px  mean {_f(le['mean'])}  median {_f(le['median'])}  "
        f"p99 {_f(le['p99'])}  max {_f(le['max'])}",
        f"{'labels':<9} correct {lab['correct']:>6}  wrong {lab['wrong']:>6}  "
        f"labeled {_f(lab['labeled_fraction'])} of {lab['visible']} visible",
        f"{'quads':<9} accepted {q['accepted']:>5}  correct {q['correct']:>5}  wrong {q['wrong']:>5}  "
        f"recall {_f(q['recall'])} of {q['fully_visible_squares']} fully visible",
        f"{'3D':<9} points {p['points']:>5}  correct {p['correct']:>5}  wrong(>{WRONG_3D_MM:g}mm) "
        f"{p['wrong']:>4}  coverage(>=2 views) {_f(p['coverage_2plus'])}  all {_f(p['coverage_all'])}",
        f"{'':<9} err mm  mean {_f(e3['mean'])}  median {_f(e3['median'])}  p95 {_f(e3['p95'])}  max {_f(e3['max'])}",
    ]
    return "\n".join(lines)


def write_json_atomic(path, obj) -> None:
    from .synth.cameramodel import atomic_write_bytes

    d = os.path.dirname(os.path.abspath(path))
    os.makedirs(d, exist_ok=True)
    atomic_write_bytes(path, (json.dumps(obj, indent=1) + "\n").encode("utf-8"))
