"""Score a pipeline run folder against a synthetic capture's truth.

API: :func:`evaluate(truth_dir, run_dir, c3d="auto") -> dict`; :func:`format_table(result)`.
``truth_dir`` is the capture folder (the one holding ``capture.json`` and ``truth/``).
Metric definitions: docs/capture-format.md ("Evaluation metrics"). The tables follow the
paper's layouts: corners = Table 2, quad classifier = Table 3, codes = Tables 4/7,
reprojection error = Table 8.

Malformed truth or run files raise :class:`EvalError` (a ``ValueError``) naming the file
and the field; the CLI turns it into a message and exit status 1.
"""

from __future__ import annotations

import json
import math
import os
import re

import numpy as np

MATCH_PX = 1.5  # paper: detections within 1.5 px of a truth corner match it (2D match / label / quad tolerance)
MISLOCATED_PX = 3.0  # a wrong label whose own corner is within this of the detection is "mislocated", not a wrong id
WRONG_3D_MM = 10.0  # a 3D point whose id is off by more than this is wrong
LOC_PCTS = (50, 95, 99, 99.9, 99.99)  # paper Table 2 (max / mean / median + these percentiles)
REPROJ_PCTS = (50, 90, 95, 99, 99.9)  # paper Table 8 (+ max)
MM_PCTS = (50, 95, 99)  # 3D / model errors in mm
WRONG_LABELS_SHOWN = 10  # wrong labels printed by format_table (the JSON lists all)
CORNER_STATES = ("visible", "ambiguous", "hidden")
C3D_LABEL = re.compile(r"^C(\d{4,})$")  # suit corner i is labelled C%04d (Suit::CornerName)


class EvalError(ValueError):
    """A truth or run file is malformed; the message names the file and the field."""


# --------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------
def _load_json(path):
    try:
        with open(path, "r", encoding="utf-8") as f:
            return json.load(f)
    except FileNotFoundError:
        raise EvalError(f"{path}: file not found") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise EvalError(f"{path}: cannot read JSON: {e}") from None


def _bad(path, field, expected, got=None):
    tail = "" if got is None else f", got {json.dumps(got)[:80] if _jsonable(got) else type(got).__name__}"
    return EvalError(f"{path}: field '{field}': expected {expected}{tail}")


def _jsonable(v):
    try:
        json.dumps(v)
        return True
    except (TypeError, ValueError):
        return False


def _field(d, key, path, where=""):
    name = f"{where}.{key}" if where else key
    if not isinstance(d, dict):
        raise _bad(path, where or "<top>", "an object", d)
    if key not in d:
        raise EvalError(f"{path}: field '{name}' is missing")
    return d[key]


def _list(v, path, field):
    if not isinstance(v, list):
        raise _bad(path, field, "a list", v)
    return v


def _int(v, path, field):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or float(v) != int(v):
        raise _bad(path, field, "an integer", v)
    return int(v)


def _num(v, path, field, allow_none=False):
    if v is None and allow_none:
        return math.nan
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise _bad(path, field, "a number", v)
    return float(v)


def _vec(v, n, path, field, allow_none=False):
    if v is None and allow_none:
        return [math.nan] * n
    if not isinstance(v, list) or len(v) < n:
        raise _bad(path, field, f"a list of {n} numbers", v)
    return [_num(x, path, f"{field}[{k}]", allow_none) for k, x in enumerate(v[:n])]


def _stats(x, pcts=(50, 95, 99)):
    """n, mean, median, max and p{p} for every p in pcts except 50 (= median)."""
    x = np.asarray(x, dtype=np.float64).ravel()
    keys = [f"p{p:g}" for p in pcts if p != 50]
    if x.size == 0:
        out = {"n": 0, "mean": None, "median": None, "max": None}
        out.update({k: None for k in keys})
        return out
    out = {"n": int(x.size), "mean": float(x.mean()), "median": float(np.median(x)), "max": float(x.max())}
    for k, p in zip(keys, [p for p in pcts if p != 50], strict=True):
        out[k] = float(np.percentile(x, p))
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
# parsing (validates and normalises; errors name the file and the field)
# --------------------------------------------------------------------------
def _corner_state(c, path, where):
    """'visible' | 'ambiguous' | 'hidden' from the optional ``state`` and/or ``visible``."""
    st = c.get("state")
    vis = c.get("visible")
    if vis is not None and not isinstance(vis, bool):
        raise _bad(path, f"{where}.visible", "true or false", vis)
    if st is None:
        if vis is None:
            raise EvalError(f"{path}: field '{where}.visible' is missing (and no 'state')")
        return "visible" if vis else "hidden"
    if st not in CORNER_STATES:
        raise _bad(path, f"{where}.state", " | ".join(f'"{s}"' for s in CORNER_STATES), st)
    if vis is not None and vis != (st == "visible"):
        raise EvalError(f"{path}: field '{where}.visible' is {json.dumps(vis)} but '{where}.state' is \"{st}\"")
    return st


def _square_positive(s, path, where):
    """A square counts as a positive (for recall / the confusion matrix) iff it is fully visible:
    ``state == "fully_visible"`` where a state is given (``"visible"`` accepted too), and the
    ``fully_visible`` flag where given."""
    fv = s.get("fully_visible")
    if fv is not None and not isinstance(fv, bool):
        raise _bad(path, f"{where}.fully_visible", "true or false", fv)
    st = s.get("state")
    if st is not None and not isinstance(st, str):
        raise _bad(path, f"{where}.state", "a string", st)
    if st is None and fv is None:
        raise EvalError(f"{path}: field '{where}.fully_visible' is missing (and no 'state')")
    ok_state = st is None or st in ("fully_visible", "visible")
    return bool(ok_state and (fv is None or fv))


def parse_truth_image(t, path="<truth image>"):
    """Normalised 2D truth: dict with txy (nid,2), state (nid,) str array, squares, ignore_xy."""
    corners = _list(_field(t, "corners", path), path, "corners")
    ids, xys, states = [], [], []
    for k, c in enumerate(corners):
        w = f"corners[{k}]"
        cid = _int(_field(c, "id", path, w), path, f"{w}.id")
        if cid < 0:
            raise _bad(path, f"{w}.id", "a non-negative integer", cid)
        ids.append(cid)
        xys.append(_vec(_field(c, "xy", path, w), 2, path, f"{w}.xy", allow_none=True))
        states.append(_corner_state(c, path, w))
    nid = max(ids) + 1 if ids else 0
    txy = np.full((nid, 2), np.nan)
    state = np.full(nid, "absent", dtype=object)
    for cid, xy, st in zip(ids, xys, states, strict=True):
        txy[cid] = xy
        state[cid] = st
    squares = []
    for k, s in enumerate(_list(_field(t, "squares", path), path, "squares")):
        w = f"squares[{k}]"
        code = _field(s, "code", path, w)
        sc = _list(_field(s, "corners", path, w), path, f"{w}.corners")
        if len(sc) != 4:
            raise _bad(path, f"{w}.corners", "4 corner ids", sc)
        sc = [_int(v, path, f"{w}.corners[{i}]") for i, v in enumerate(sc)]
        if any(not (0 <= v < nid) or state[v] == "absent" for v in sc):
            raise _bad(path, f"{w}.corners", "ids listed in 'corners'", sc)
        squares.append({"code": code, "corners": sc, "positive": _square_positive(s, path, w)})
    ign = t.get("ignore_xy", [])
    ign = [_vec(v, 2, path, f"ignore_xy[{k}]") for k, v in enumerate(_list(ign, path, "ignore_xy"))]
    return {
        "camera": t.get("camera"),
        "frame": t.get("frame"),
        "txy": txy,
        "state": state,
        "squares": squares,
        "ignore_xy": np.array(ign, dtype=np.float64).reshape(-1, 2),
    }


def parse_run_image(r, path="<run image>"):
    """Normalised run image: det (N,2), quads [(code, [4 ints] or None)], labels [(ci, cid)], candidates."""
    corners = _list(r.get("corners", []), path, "corners")
    det = np.array([_vec(c, 2, path, f"corners[{k}]") for k, c in enumerate(corners)], dtype=np.float64).reshape(-1, 2)
    quads = []
    for k, q in enumerate(_list(r.get("quads", []), path, "quads")):
        w = f"quads[{k}]"
        code = _field(q, "code", path, w)
        qc = _list(_field(q, "corners", path, w), path, f"{w}.corners")
        idx = [_int(v, path, f"{w}.corners[{i}]") for i, v in enumerate(qc)]
        quads.append((code, idx if len(idx) == 4 and all(0 <= v < len(det) for v in idx) else None))
    labels = []
    for k, lab in enumerate(_list(r.get("labels", []), path, "labels")):
        if not isinstance(lab, list) or len(lab) < 2:
            raise _bad(path, f"labels[{k}]", "[corner_index, corner_id]", lab)
        labels.append((_int(lab[0], path, f"labels[{k}][0]"), _int(lab[1], path, f"labels[{k}][1]")))
    counts = r.get("counts", {})
    cand = counts.get("candidates") if isinstance(counts, dict) else None
    if cand is not None:
        cand = _int(cand, path, "counts.candidates")
    return {"det": det, "quads": quads, "labels": labels, "candidates": cand}


# --------------------------------------------------------------------------
# per image
# --------------------------------------------------------------------------
def _score_labels(T: dict, det: np.ndarray, labels, tol) -> dict:
    """The labels table of one image (capture-format.md, "Labels")."""
    txy, state = T["txy"], T["state"]
    nid = len(txy)
    n_correct, n_wrong, n_wrong_invis, n_amb_ok, n_misloc = 0, 0, 0, 0, 0
    correct_ids = set()
    wrong_list = []
    finite = np.nonzero(np.isfinite(txy).all(1))[0]
    vis_ids = finite[state[finite] == "visible"]
    for ci, cid in labels:
        near = False
        if 0 <= ci < len(det) and 0 <= cid < nid and np.isfinite(txy[cid]).all():
            near = bool(np.linalg.norm(det[ci] - txy[cid]) <= tol)
        if near and state[cid] == "visible":
            n_correct += 1
            correct_ids.add(cid)
            continue
        if near and state[cid] == "ambiguous":
            n_amb_ok += 1
            continue
        n_wrong += 1
        # A detection within tol of a visible corner of another id is that corner: the label names the wrong
        # one, even where the claimed corner hides right behind it (an occluding contour).
        other_id, other_px = None, None
        if 0 <= ci < len(det) and len(vis_ids):
            dv = np.linalg.norm(txy[vis_ids] - det[ci], axis=1)
            dv[vis_ids == cid] = np.inf
            k = int(np.argmin(dv))
            if dv[k] <= tol:
                other_id, other_px = int(vis_ids[k]), float(dv[k])
        kind = "wrong_id"
        if other_id is None:
            if near:
                kind = "truth_hidden"
            elif 0 <= ci < len(det) and 0 <= cid < nid and np.isfinite(txy[cid]).all():
                if np.linalg.norm(det[ci] - txy[cid]) <= MISLOCATED_PX:
                    kind = "mislocated"
        n_wrong_invis += kind == "truth_hidden"
        n_misloc += kind == "mislocated"
        w = {"camera": T["camera"], "frame": T["frame"], "corner_index": ci, "claimed_id": cid, "kind": kind}
        w.update({"visible_other_id": other_id, "visible_other_px": other_px})
        if 0 <= ci < len(det) and len(finite):
            d = np.linalg.norm(txy[finite] - det[ci], axis=1)
            k = int(np.argmin(d))
            w.update({"nearest_id": int(finite[k]), "nearest_px": float(d[k]), "nearest_state": str(state[finite[k]])})
        else:
            w.update({"nearest_id": None, "nearest_px": None, "nearest_state": None})
        wrong_list.append(w)
    return {
        "labels": len(labels),
        "labels_correct": n_correct,
        "labels_wrong": n_wrong,
        "labels_wrong_near_invisible_truth": n_wrong_invis,
        # the claimed corner is 1.5-3 px from the detection (localisation, folds), not another corner's id
        "labels_wrong_mislocated": n_misloc,
        # the rest: the label names a suit corner that is not there, or the detection is a visible corner of
        # another id (in front of the claimed one, or beside it)
        "labels_wrong_id": n_wrong - n_wrong_invis - n_misloc,
        "labels_ambiguous_correct": n_amb_ok,
        "labeled_ids": len(correct_ids),
        "_wrong_labels": wrong_list,
    }


def eval_image(
    truth: dict,
    run: dict | None,
    tol=MATCH_PX,
    truth_path="<truth image>",
    run_path="<run image>",
    multiview_labels=None,
    temporal_labels=None,
) -> dict:
    """One image's tables; ``multiview_labels`` (the frame's labels for this image after the multi-view check)
    and ``temporal_labels`` (after the temporal propagation) are scored as well, under ``_multiview`` and
    ``_temporal``."""
    T = parse_truth_image(truth, truth_path)
    txy, state = T["txy"], T["state"]
    vis_ids = np.nonzero(state == "visible")[0]
    amb_ids = np.nonzero(state == "ambiguous")[0]
    n_vis = int(len(vis_ids))
    n_fv = sum(1 for s in T["squares"] if s["positive"])
    res = {
        "camera": T["camera"],
        "frame": T["frame"],
        "missing": run is None,
        "visible": n_vis,
        "ambiguous": int(len(amb_ids)),
        "fully_visible_squares": n_fv,
    }
    R = parse_run_image(run if run is not None else {}, run_path)
    det = R["det"]
    # ---- corners (Table 2) ----
    di, tj, dist = match_points(det, txy[vis_ids], tol)
    matched = np.zeros(len(det), bool)
    matched[di] = True
    near_amb = _near_any(det, txy[amb_ids], tol)
    ign_amb = (~matched) & near_amb
    ignored = (~matched) & (~near_amb) & _near_any(det, T["ignore_xy"], tol)
    tp = int(len(di))
    res.update(
        {
            "detections": int(len(det)),
            "tp": tp,
            "fn": n_vis - tp,
            "fp": int(len(det) - tp - ignored.sum() - ign_amb.sum()),
            "ignored": int(ignored.sum()),
            "ignored_ambiguous": int(ign_amb.sum()),
            "_loc_err": dist,
            "_vis_ids": vis_ids,
        }
    )
    matched_ids = set(vis_ids[tj].tolist())
    # ---- labels ----
    res.update(_score_labels(T, det, R["labels"], tol))
    if multiview_labels is not None:
        res["_multiview"] = _score_labels(T, det, multiview_labels, tol)
    if temporal_labels is not None:
        res["_temporal"] = _score_labels(T, det, temporal_labels, tol)
    # ---- quads: code-level correctness (unchanged definition) ----
    squares_by_code = {s["code"]: s for s in T["squares"]}
    q_ok, q_bad = 0, 0
    codes_ok = set()
    for code, idx in R["quads"]:
        sq = squares_by_code.get(code)
        ok = False
        if sq is not None and idx is not None:
            ok = bool(np.all(np.linalg.norm(det[idx] - txy[sq["corners"]], axis=1) <= tol))
        if ok:
            q_ok += 1
            codes_ok.add(code)
        else:
            q_bad += 1
    res.update(
        {"quads": q_ok + q_bad, "quads_correct": q_ok, "quads_wrong": q_bad, "quads_distinct_correct": len(codes_ok)}
    )
    # ---- quad classifier confusion matrix (Table 3) and code accuracy (Tables 4/7) ----
    res.update(_confusion(T, R, matched_ids, tol))
    return res


def _confusion(T, R, matched_ids, tol):
    """See docs/capture-format.md "Evaluation metrics" (Quad classifier) for the definition."""
    txy, det, squares = T["txy"], R["det"], T["squares"]
    positive = [s["positive"] and all(c in matched_ids for c in s["corners"]) for s in squares]
    by_first = {}
    for si, s in enumerate(squares):
        by_first.setdefault(s["corners"][0], []).append(si)
    tp_sq = set()
    fp, ign, code_n, code_ok = 0, 0, 0, 0
    for code, idx in R["quads"]:
        hit = None
        if idx is not None:
            d0 = np.linalg.norm(txy - det[idx[0]], axis=1)
            for cid in np.nonzero(d0 <= tol)[0].tolist():
                for si in by_first.get(cid, []):
                    if np.all(np.linalg.norm(det[idx] - txy[squares[si]["corners"]], axis=1) <= tol):
                        hit = si
                        break
                if hit is not None:
                    break
        if hit is None:
            fp += 1  # not a truth square in this corner order (wrong geometry or rotation)
            continue
        code_n += 1
        code_ok += int(code == squares[hit]["code"])
        if not positive[hit]:
            ign += 1  # a correct quad the classifier had no fair chance on: neither TP nor FP
        elif hit in tp_sq:
            fp += 1  # a second acceptance of the same square
        else:
            tp_sq.add(hit)
    n_pos = sum(positive)
    tp = len(tp_sq)
    n = 4 * R["candidates"] if R["candidates"] is not None else None
    tn = max(0, n - n_pos - fp - ign) if n is not None else None
    return {
        "cm_positives": n_pos,
        "cm_tp": tp,
        "cm_fn": n_pos - tp,
        "cm_fp": fp,
        "cm_tn": tn,
        "cm_ignored": ign,
        "cm_n": n,
        "code_n": code_n,
        "code_correct": code_ok,
    }


# --------------------------------------------------------------------------
# per frame 3D
# --------------------------------------------------------------------------
def _truth_frame_xyz(tf, path):
    out = {}
    for k, c in enumerate(_list(_field(tf, "corners", path), path, "corners")):
        w = f"corners[{k}]"
        cid = _int(_field(c, "id", path, w), path, f"{w}.id")
        out[cid] = np.array(_vec(_field(c, "xyz_mm", path, w), 3, path, f"{w}.xyz_mm"))
    return out


def eval_frame(
    truth_frame: dict, run_frame: dict | None, vis_count: np.ndarray, truth_path="<truth frame>", run_path="<run frame>"
) -> dict:
    txyz = _truth_frame_xyz(truth_frame, truth_path)
    n_all = len(txyz)
    pts = _list(run_frame.get("points", []), run_path, "points") if run_frame else []
    errs, wrong, unknown, reproj = [], 0, 0, []
    correct_ids = set()
    for k, p in enumerate(pts):
        w = f"points[{k}]"
        pid = _int(_field(p, "id", run_path, w), run_path, f"{w}.id")
        xyz = np.array(_vec(_field(p, "xyz_mm", run_path, w), 3, run_path, f"{w}.xyz_mm"))
        rp = p.get("residuals_px")
        if isinstance(rp, dict):
            rv = [_num(v, run_path, f"{w}.residuals_px.{cam}") for cam, v in rp.items()]
        elif isinstance(rp, list):
            rv = [_num(v, run_path, f"{w}.residuals_px[{i}]") for i, v in enumerate(rp)]
        elif rp is not None:
            raise _bad(run_path, f"{w}.residuals_px", "{camera: px}", rp)
        else:
            rv = []
        reproj += [v for v in rv if math.isfinite(v)]
        if pid not in txyz:
            unknown += 1
            wrong += 1
            continue
        e = float(np.linalg.norm(xyz - txyz[pid]))
        if not e <= WRONG_3D_MM:
            wrong += 1
        else:
            errs.append(e)
            correct_ids.add(pid)
    ids2 = {i for i in txyz if i < len(vis_count) and vis_count[i] >= 2}
    return {
        "frame": truth_frame.get("frame"),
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
        "_reproj": reproj,
        "_n_all": n_all,
        "_n_cov_all": len(correct_ids),
    }


# --------------------------------------------------------------------------
# later stages: the C3D (fitted model / hole filling)
# --------------------------------------------------------------------------
def read_c3d(path):
    """(ids (N,) int or -1 for a non-corner label, xyz (F,N,3), residual (F,N)) from a C3D file.

    Labels ``C0000``.. name suit corners; POINT:LABELS2, LABELS3, ... (labels beyond 255) are appended
    to POINT:LABELS. Residual 0 = observed, > 0 = inpainted / filled, < 0 or NaN xyz = missing.
    """
    try:
        import ezc3d
    except ImportError as e:
        raise EvalError(f"{path}: reading C3D needs the python package ezc3d ({e})") from None
    if not os.path.isfile(path):
        raise EvalError(f"{path}: file not found")
    try:
        c = ezc3d.c3d(os.fspath(path))
    except Exception as e:  # ezc3d raises plain RuntimeError / ValueError
        raise EvalError(f"{path}: cannot read C3D: {e}") from None
    P = c["parameters"].get("POINT", {})
    labels = list(P.get("LABELS", {}).get("value", []))
    k = 2
    while f"LABELS{k}" in P:  # the C3D convention for > 255 points: LABELS2, LABELS3, ...
        labels += list(P[f"LABELS{k}"]["value"])
        k += 1
    pts = np.asarray(c["data"]["points"], dtype=np.float64)  # 4 x N x F
    if pts.ndim != 3 or pts.shape[0] < 3:
        raise EvalError(f"{path}: field 'data.points': expected 4 x N x F, got shape {pts.shape}")
    n = pts.shape[1]
    if len(labels) < n:
        raise EvalError(f"{path}: field 'POINT:LABELS(+LABELS2..)': {len(labels)} labels for {n} points")
    ids = np.full(n, -1, np.int64)
    for k, lab in enumerate(labels[:n]):
        m = C3D_LABEL.match(str(lab).strip())
        if m:
            ids[k] = int(m.group(1))
    res = c["data"].get("meta_points", {}).get("residuals")
    res = np.zeros((pts.shape[2], n)) if res is None else np.asarray(res, dtype=np.float64).reshape(n, -1).T
    return ids, np.transpose(pts[:3], (2, 1, 0)), res


def eval_c3d(path, frames, truth_xyz, vis_count) -> dict:
    """Observed / filled sample errors vs truth. C3D frame k is the capture's k-th frame.

    truth_xyz: per capture frame {id: xyz}; vis_count: per frame array of cameras seeing each id.
    """
    ids, xyz, res = read_c3d(path)
    nf = xyz.shape[0]
    if nf > len(frames):
        raise EvalError(f"{path}: field 'POINT:FRAMES': {nf} frames, the capture has {len(frames)}")
    ntid = max([max(t, default=-1) for t in truth_xyz[:nf]] + [int(ids.max(initial=-1))]) + 1
    txyz = np.full((nf, ntid, 3), np.nan)  # truth per (frame, id); NaN = not a suit corner
    seen2 = np.zeros((nf, ntid), bool)  # visible in >= 2 cameras
    for k in range(nf):
        for cid, v in truth_xyz[k].items():
            txyz[k, cid] = v
        vc = vis_count[k][:ntid]
        seen2[k, : len(vc)] = vc >= 2
    n_truth = sum(len(t) for t in truth_xyz[:nf])
    present = np.isfinite(xyz).all(2) & np.isfinite(res) & (res >= 0)  # (F, N)
    known = ids >= 0
    col = np.where(known, ids, 0)
    has_truth = known[None, :] & np.isfinite(txyz[:, col, 0])
    unknown = int((present & ~has_truth).sum())
    ok = present & has_truth
    err = np.linalg.norm(xyz - txyz[:, col], axis=2)
    is_obs = ok & (res == 0)
    is_fil = ok & (res > 0)
    obs, fil = err[is_obs], err[is_fil]
    fil_hidden = err[is_fil & ~seen2[:, col]]
    n_obs, n_fil = int(is_obs.sum()), int(is_fil.sum())
    return {
        "path": os.fspath(path),
        "frames": nf,
        "truth_samples": n_truth,
        "observed": n_obs,
        "filled": n_fil,
        "unknown_samples": unknown,
        "present_fraction": _ratio(n_obs + n_fil, n_truth),
        "observed_fraction": _ratio(n_obs, n_truth),
        "observed_err_mm": _stats(obs, MM_PCTS),
        "filled_err_mm": _stats(fil, MM_PCTS),
        "filled_hidden_err_mm": _stats(fil_hidden, MM_PCTS),
    }


# --------------------------------------------------------------------------
# whole capture
# --------------------------------------------------------------------------
def _capture_layout(capture_dir):
    """(cameras, frames) from capture.json, falling back on the truth/ folders."""
    cj = os.path.join(capture_dir, "capture.json")
    cap = _load_json(cj) if os.path.isfile(cj) else {}
    if not isinstance(cap, dict):
        raise _bad(cj, "<top>", "an object", cap)
    tdir = os.path.join(capture_dir, "truth")
    if not os.path.isdir(tdir):
        raise EvalError(f"{capture_dir}: no truth/ folder (pass the capture folder as --truth)")
    if "cameras" in cap:
        cams = [str(c) for c in _list(cap["cameras"], cj, "cameras")]
    else:
        cams = sorted(d for d in os.listdir(os.path.join(tdir, "images")) if not d.startswith("."))
    if "frames" in cap:
        frames = [_int(f, cj, f"frames[{k}]") for k, f in enumerate(_list(cap["frames"], cj, "frames"))]
    else:
        frames = sorted(
            int(n[:-5]) for n in os.listdir(os.path.join(tdir, "frames")) if n.endswith(".json") and n[:-5].isdigit()
        )
    return cams, frames


def _resolve_truth_dir(d):
    """Accept the capture folder or its truth/ subfolder."""
    d = os.fspath(d)
    if os.path.basename(os.path.normpath(d)) == "truth" and not os.path.isdir(os.path.join(d, "truth")):
        return os.path.dirname(os.path.normpath(d))
    return d


def _sum_labels(per_image: list, vis: int) -> dict:
    S = lambda key: int(sum(x[key] for x in per_image))  # noqa: E731
    return {
        "visible": vis,
        "labels": S("labels"),
        "correct": S("labels_correct"),
        "wrong": S("labels_wrong"),
        "wrong_near_invisible_truth": S("labels_wrong_near_invisible_truth"),
        "wrong_mislocated": S("labels_wrong_mislocated"),
        "wrong_id": S("labels_wrong_id"),
        "labels_ambiguous_correct": S("labels_ambiguous_correct"),
        "labeled_ids": S("labeled_ids"),
        "labeled_fraction": _ratio(S("labeled_ids"), vis),
        "wrong_list": [w for x in per_image for w in x["_wrong_labels"]],
    }


def _sum_points(per_frame: list) -> dict:
    """The 3D tables summed over frames (eval_frame's results)."""
    S = lambda key: int(sum(x[key] for x in per_frame))  # noqa: E731
    err3 = np.array([e for x in per_frame for e in x["_err"]])
    reproj = np.array([e for x in per_frame for e in x["_reproj"]])
    v2, c2 = S("visible_2plus"), S("covered_2plus")
    return {
        "points": S("points"),
        "correct": S("correct"),
        "wrong": S("wrong"),
        "unknown_id": S("unknown_id"),
        "err_mm": _stats(err3, MM_PCTS),
        "reproj_px": _stats(reproj, REPROJ_PCTS),
        "visible_2plus": v2,
        "covered_2plus": c2,
        "coverage_2plus": _ratio(c2, v2),
        "coverage_all": _ratio(S("_n_cov_all"), S("_n_all")),
    }


def parse_frame_labels(r: dict, path="<run frame>"):
    """A run frame's ``labels`` (each image's labels after the multi-view check): {camera: [(ci, cid)]}, or
    None when the frame has none (the check was off)."""
    if not isinstance(r, dict) or "labels" not in r:
        return None
    lab = r["labels"]
    if not isinstance(lab, dict):
        raise _bad(path, "labels", "{camera: [[corner_index, corner_id], ...]}", lab)
    out = {}
    for cam, ls in lab.items():
        out[cam] = []
        for k, x in enumerate(_list(ls, path, f"labels.{cam}")):
            if not isinstance(x, list) or len(x) != 2:
                raise _bad(path, f"labels.{cam}[{k}]", "[corner_index, corner_id]", x)
            out[cam].append((_int(x[0], path, f"labels.{cam}[{k}][0]"), _int(x[1], path, f"labels.{cam}[{k}][1]")))
    return out


def evaluate(truth_dir, run_dir, tol=MATCH_PX, c3d="auto") -> dict:
    """Score run_dir against the capture (truth) folder.

    c3d: "auto" = run_dir/trajectories.c3d if present; None = skip; else a path that must exist.
    """
    capture_dir = _resolve_truth_dir(truth_dir)
    run_dir = os.fspath(run_dir)
    cams, frames = _capture_layout(capture_dir)
    per_image, per_frame, per_frame_temporal, truth_xyz, vis_counts = [], [], [], [], []
    for f in frames:
        vis_count = np.zeros(0, np.int64)
        frp = os.path.join(run_dir, "frames", f"{f:06d}.json")
        run_frame = _load_json(frp) if os.path.isfile(frp) else None
        mv_labels = parse_frame_labels(run_frame, frp) if run_frame is not None else None
        tmp = os.path.join(run_dir, "temporal", f"{f:06d}.json")
        run_temporal = _load_json(tmp) if os.path.isfile(tmp) else None
        tmp_labels = parse_frame_labels(run_temporal, tmp) if run_temporal is not None else None
        for cam in cams:
            tp = os.path.join(capture_dir, "truth", "images", cam, f"{f:06d}.json")
            t = _load_json(tp)
            rp = os.path.join(run_dir, "images", cam, f"{f:06d}.json")
            r = _load_json(rp) if os.path.isfile(rp) else None
            mv = None if mv_labels is None else mv_labels.get(cam, [])
            tl = None if tmp_labels is None else tmp_labels.get(cam, [])
            im = eval_image(t, r, tol, truth_path=tp, run_path=rp, multiview_labels=mv, temporal_labels=tl)
            per_image.append(im)
            vis = im["_vis_ids"]
            n = max(len(vis_count), int(vis.max()) + 1 if len(vis) else 0)
            v = np.zeros(n, np.int64)
            v[vis] = 1
            vis_count = np.pad(vis_count, (0, n - len(vis_count))) + v
        tpath = os.path.join(capture_dir, "truth", "frames", f"{f:06d}.json")
        tf = _load_json(tpath)
        per_frame.append(eval_frame(tf, run_frame, vis_count, tpath, frp))
        if run_temporal is not None:
            per_frame_temporal.append(eval_frame(tf, run_temporal, vis_count, tpath, tmp))
        truth_xyz.append(_truth_frame_xyz(tf, tpath))
        vis_counts.append(vis_count)

    if c3d == "auto":
        auto = os.path.join(run_dir, "trajectories.c3d")
        c3d = auto if os.path.isfile(auto) else None
    model = eval_c3d(os.fspath(c3d), frames, truth_xyz, vis_counts) if c3d is not None else None

    S = lambda key, lst: int(sum(x[key] for x in lst))  # noqa: E731
    loc = np.concatenate([x["_loc_err"] for x in per_image]) if per_image else np.zeros(0)
    tp, fn, fp = S("tp", per_image), S("fn", per_image), S("fp", per_image)
    vis = S("visible", per_image)
    corners = {
        "visible": vis,
        "ambiguous": S("ambiguous", per_image),
        "detections": S("detections", per_image),
        "tp": tp,
        "fn": fn,
        "fp": fp,
        "ignored": S("ignored", per_image),
        "ignored_ambiguous": S("ignored_ambiguous", per_image),
        "recall": _ratio(tp, tp + fn),
        "precision": _ratio(tp, tp + fp),
        "loc_err_px": _stats(loc, LOC_PCTS),
    }
    labels = _sum_labels(per_image, vis)
    mv_images = [x["_multiview"] for x in per_image if "_multiview" in x]
    labels_multiview = _sum_labels(mv_images, vis) if mv_images else None
    tmp_images = [x["_temporal"] for x in per_image if "_temporal" in x]
    labels_temporal = _sum_labels(tmp_images, vis) if tmp_images else None
    nfv = S("fully_visible_squares", per_image)
    have_n = all(x["cm_n"] is not None for x in per_image)
    cm_n = S("cm_n", per_image) if have_n else None
    cm = {k: S(f"cm_{k}", per_image) for k in ("positives", "tp", "fn", "fp", "ignored")}
    cm["tn"] = S("cm_tn", per_image) if have_n else None
    cm["n"] = cm_n
    cm["accuracy"] = _ratio(cm["tp"] + cm["tn"], cm_n) if have_n else None
    cm["recall"] = _ratio(cm["tp"], cm["positives"])
    cm["precision"] = _ratio(cm["tp"], cm["tp"] + cm["fp"])
    quads = {
        "accepted": S("quads", per_image),
        "correct": S("quads_correct", per_image),
        "wrong": S("quads_wrong", per_image),
        "fully_visible_squares": nfv,
        "distinct_correct": S("quads_distinct_correct", per_image),
        "recall": _ratio(S("quads_distinct_correct", per_image), nfv),
        "confusion": cm,
    }
    codes = {
        "geometry_correct": S("code_n", per_image),
        "correct": S("code_correct", per_image),
        "accuracy": _ratio(S("code_correct", per_image), S("code_n", per_image)),
    }
    points = _sum_points(per_frame)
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
        y["err_mm"] = _stats(x["_err"], MM_PCTS)
        pfr.append(y)
    return {
        "format": "suitcap.eval",
        "version": 2,
        "capture": capture_dir,
        "truth": capture_dir,
        "run": run_dir,
        "match_px": tol,
        "wrong_3d_mm": WRONG_3D_MM,
        "missing_images": [f"{x['camera']}/{x['frame']:06d}" for x in per_image if x["missing"]],
        "missing_frames": [x["frame"] for x in per_frame if x["missing"]],
        "corners": corners,
        "labels": labels,
        "labels_multiview": labels_multiview,
        "labels_temporal": labels_temporal,
        "quads": quads,
        "codes": codes,
        "points3d": points,
        "points3d_temporal": _sum_points(per_frame_temporal) if per_frame_temporal else None,
        "model": model,
        "per_image": pim,
        "per_frame": pfr,
    }


# --------------------------------------------------------------------------
# printing
# --------------------------------------------------------------------------
def _f(v, fmt="{:.3f}"):
    return "-" if v is None else fmt.format(v)


def _pct(a, n):
    return "-" if a is None or not n else f"{100.0 * a / n:.3f}%"


def format_table(r: dict) -> str:
    c, lab, q, p = r["corners"], r["labels"], r["quads"], r["points3d"]
    le, e3 = c["loc_err_px"], p["err_mm"]
    cm = q.get("confusion", {})
    codes = r.get("codes", {})
    rp = p.get("reproj_px", _stats([], REPROJ_PCTS))
    lines = [
        f"suitcap eval  truth={r['capture']}  run={r['run']}",
        f"images {len(r['per_image'])}  missing {len(r['missing_images'])}   "
        f"frames {len(r['per_frame'])}  missing {len(r['missing_frames'])}   tolerance {r['match_px']:g} px",
        "",
        "Corners (Table 2): detected corners vs visible truth corners, one-to-one within the tolerance",
        f"  TP {c['tp']:>7}  FN {c['fn']:>7}  FP {c['fp']:>7}   ignored: non-suit {c['ignored']}, "
        f"ambiguous {c.get('ignored_ambiguous', 0)}   recall {_f(c['recall'])}  precision {_f(c['precision'])}",
        "  loc err px     max     mean   median |     95%      99%    99.9%   99.99%",
        f"  {'':<10}{_f(le['max'], '{:>7.4f}')}  {_f(le['mean'], '{:>7.4f}')}  {_f(le['median'], '{:>7.4f}')}"
        f" |  {_f(le.get('p95'), '{:>6.4f}')}   {_f(le.get('p99'), '{:>6.4f}')}   "
        f"{_f(le.get('p99.9'), '{:>6.4f}')}   {_f(le.get('p99.99'), '{:>6.4f}')}",
        "",
        f"Quads (Table 3): classifier decisions, n = 4 orientations x candidates = {_f(cm.get('n'), '{}')}",
        f"  {'':<17}{'actual true':>16}{'actual false':>22}",
        f"  {'predicted true':<17}{cm.get('tp', 0):>8} {_pct(cm.get('tp'), cm.get('n')):>8}"
        f"{cm.get('fp', 0):>12} {_pct(cm.get('fp'), cm.get('n')):>8}",
        f"  {'predicted false':<17}{cm.get('fn', 0):>8} {_pct(cm.get('fn'), cm.get('n')):>8}"
        f"{_f(cm.get('tn'), '{}'):>12} {_pct(cm.get('tn'), cm.get('n')):>8}",
        f"  accuracy {_pct(None if cm.get('accuracy') is None else cm['accuracy'], 1)}  recall {_f(cm.get('recall'))}"
        f"  precision {_f(cm.get('precision'))}  ignored (correct quad, square not fully visible) "
        f"{cm.get('ignored', 0)}",
        f"  accepted {q['accepted']}  correct (code+geometry) {q['correct']}  wrong {q['wrong']}  "
        f"recall {_f(q['recall'])} of {q['fully_visible_squares']} fully visible",
        f"Codes (Tables 4/7): accuracy {_pct(codes.get('correct'), codes.get('geometry_correct'))} "
        f"({codes.get('correct', 0)} of {codes.get('geometry_correct', 0)} geometry-correct quads)",
        "",
        f"Labels: correct {lab['correct']}  wrong {lab['wrong']} (wrong id {lab.get('wrong_id', '-')}, "
        f"truth hidden there {lab.get('wrong_near_invisible_truth', '-')}, mislocated 1.5-{MISLOCATED_PX:g} px "
        f"{lab.get('wrong_mislocated', '-')})  ambiguous-ok {lab.get('labels_ambiguous_correct', 0)}"
        f"  labeled {_f(lab['labeled_fraction'])} of {lab['visible']} visible",
    ]
    mv = r.get("labels_multiview")
    if mv:
        lines.append(
            f"Labels after the multi-view check: correct {mv['correct']}  wrong {mv['wrong']} (wrong id "
            f"{mv['wrong_id']}, truth hidden there {mv['wrong_near_invisible_truth']}, mislocated "
            f"{mv['wrong_mislocated']})  ambiguous-ok {mv['labels_ambiguous_correct']}  labeled "
            f"{_f(mv['labeled_fraction'])} of {mv['visible']} visible"
        )
    tl = r.get("labels_temporal")
    if tl:
        lines.append(
            f"Labels after the temporal propagation: correct {tl['correct']}  wrong {tl['wrong']} (wrong id "
            f"{tl['wrong_id']}, truth hidden there {tl['wrong_near_invisible_truth']}, mislocated "
            f"{tl['wrong_mislocated']})  ambiguous-ok {tl['labels_ambiguous_correct']}  labeled "
            f"{_f(tl['labeled_fraction'])} of {tl['visible']} visible"
        )
    wl = lab.get("wrong_list", [])
    for w in wl[:WRONG_LABELS_SHOWN]:
        lines.append(
            f"  wrong: {w['camera']}/{w['frame']:06d} corner {w['corner_index']} claims {w['claimed_id']}, "
            f"nearest truth {_f(w['nearest_id'], '{}')} at {_f(w['nearest_px'])} px ({w.get('kind', '-')})"
        )
    if len(wl) > WRONG_LABELS_SHOWN:
        lines.append(f"  ... {len(wl) - WRONG_LABELS_SHOWN} more in the JSON (labels.wrong_list)")
    lines += [
        "",
        f"3D (Table 8): points {p['points']}  correct {p['correct']}  wrong(>{WRONG_3D_MM:g}mm) {p['wrong']}  "
        f"coverage(>=2 views) {_f(p['coverage_2plus'])}  all {_f(p['coverage_all'])}",
        f"  err mm     mean {_f(e3['mean'])}  median {_f(e3['median'])}  p95 {_f(e3['p95'])}  "
        f"p99 {_f(e3.get('p99'))}  max {_f(e3['max'])}",
        f"  reproj px (n={rp['n']})  50% {_f(rp['median'], '{:.4f}')}  90% {_f(rp['p90'], '{:.4f}')}  "
        f"95% {_f(rp['p95'], '{:.4f}')}  99% {_f(rp['p99'], '{:.4f}')}  99.9% {_f(rp['p99.9'], '{:.4f}')}  "
        f"max {_f(rp['max'], '{:.4f}')}",
    ]
    pt = r.get("points3d_temporal")
    if pt:
        lines.append(
            f"3D after the temporal propagation: points {pt['points']}  correct {pt['correct']}  "
            f"wrong(>{WRONG_3D_MM:g}mm) {pt['wrong']}  coverage(>=2 views) {_f(pt['coverage_2plus'])}"
        )
    m = r.get("model")
    lines += ["", "Model/hole filling: " + ("no C3D" if m is None else m["path"])]
    if m is not None:
        lines.append(
            f"  present {_f(m['present_fraction'])} of {m['truth_samples']} truth samples "
            f"(observed {m['observed']}, filled {m['filled']}) in {m['frames']} frames"
        )
        for name, key in (("observed", "observed_err_mm"), ("filled", "filled_err_mm")):
            s = m[key]
            lines.append(
                f"  {name:<9} err mm (n={s['n']})  mean {_f(s['mean'])}  median {_f(s['median'])}  "
                f"p95 {_f(s['p95'])}  p99 {_f(s['p99'])}  max {_f(s['max'])}"
            )
    return "\n".join(lines)


def write_json_atomic(path, obj) -> None:
    from .synth.cameramodel import atomic_write_bytes

    d = os.path.dirname(os.path.abspath(path))
    os.makedirs(d, exist_ok=True)
    atomic_write_bytes(path, (json.dumps(obj, indent=1) + "\n").encode("utf-8"))
