"""Tests for suitcap.eval: fake run folders built from the truth with known errors."""

import json
import os
import shutil

import numpy as np
import pytest
from suitcap import cli
from suitcap import eval as E

N_FP = 5  # false detections per image (far from everything)
N_WRONG_LAB = 3  # wrong labels per image
DROP_EVERY = 10  # every 10th visible corner is not detected
N_DROP_3D = 5  # points missing per frame
N_WRONG_3D = 3  # points with a wrong id per frame
SIG_PX = 0.3
SIG_MM = 0.5


def _load(p):
    with open(p) as f:
        return json.load(f)


def _dump(p, obj):
    os.makedirs(os.path.dirname(p), exist_ok=True)
    with open(p, "w") as f:
        json.dump(obj, f)


def build_fake_run(cap_dir, run_dir, seed=0):
    """Pipeline-shaped output derived from the truth; returns the expected numbers."""
    rng = np.random.default_rng(seed)
    cap = _load(os.path.join(cap_dir, "capture.json"))
    exp = dict(
        tp=0,
        fn=0,
        fp=0,
        ignored=0,
        visible=0,
        loc=[],
        lab_ok=0,
        lab_wrong=0,
        lab_ids=0,
        q_ok=0,
        q_bad=0,
        fv=0,
        err3=[],
        wrong3=0,
        pts=0,
        n_all=0,
    )
    for f in cap["frames"]:
        for cam in cap["cameras"]:
            t = _load(os.path.join(cap_dir, "truth", "images", cam, f"{f:06d}.json"))
            W, H = t["width"], t["height"]
            vis = [c for c in t["corners"] if c["visible"]]
            exp["visible"] += len(vis)
            corners, labels, det_of = [], [], {}
            for k, c in enumerate(vis):
                if k % DROP_EVERY == 3:
                    exp["fn"] += 1
                    continue
                off = rng.normal(0, SIG_PX, 2)
                off *= min(1.0, 0.9 / np.linalg.norm(off))  # keep < 1.5 px
                det_of[c["id"]] = len(corners)
                corners.append([c["xy"][0] + off[0], c["xy"][1] + off[1], 0.9])
                exp["loc"].append(float(np.linalg.norm(off)))
                labels.append([len(corners) - 1, c["id"]])
            exp["tp"] += len(corners)
            # wrong labels: relabel 3 detections with the id of a far-away corner
            ids = list(det_of)
            for w in range(N_WRONG_LAB):
                li = 5 * w + 1
                labels[li][1] = ids[(li + len(ids) // 2) % len(ids)]
            exp["lab_wrong"] += N_WRONG_LAB
            exp["lab_ok"] += len(labels) - N_WRONG_LAB
            exp["lab_ids"] += len(labels) - N_WRONG_LAB
            # false positives in the image corners (far from the patch)
            for k in range(N_FP):
                corners.append([10.0 + 7 * k, H - 12.0, 0.1])
            exp["fp"] += N_FP
            # one detection on an ignorable (uncoded) X-junction
            if t["ignore_xy"]:
                corners.append([t["ignore_xy"][0][0] + 0.2, t["ignore_xy"][0][1], 0.5])
                exp["ignored"] += 1
            # quads: every square whose 4 corners were detected (labels untouched there
            # does not matter: quads are judged on positions), plus two wrong ones
            quads = []
            for s in t["squares"]:
                exp["fv"] += int(s["fully_visible"])
                if all(i in det_of for i in s["corners"]):
                    quads.append({"code": s["code"], "corners": [det_of[i] for i in s["corners"]], "confidence": 0.99})
            exp["q_ok"] += len(quads)
            exp["q_ok_distinct"] = exp.get("q_ok_distinct", 0) + len(quads)
            q0 = quads[0]
            quads.append(
                {"code": q0["code"], "corners": q0["corners"][1:] + q0["corners"][:1], "confidence": 0.5}
            )  # rotated corner order
            quads.append(
                {"code": quads[1]["code"], "corners": q0["corners"], "confidence": 0.5}
            )  # wrong code for these corners
            exp["q_bad"] += 2
            _dump(
                os.path.join(run_dir, "images", cam, f"{f:06d}.json"),
                {
                    "camera": cam,
                    "frame": f,
                    "width": W,
                    "height": H,
                    "corners": corners,
                    "quads": quads,
                    "labels": labels,
                    "counts": {},
                    "timings_ms": {},
                },
            )
        tf = _load(os.path.join(cap_dir, "truth", "frames", f"{f:06d}.json"))
        n = len(tf["corners"])
        exp["n_all"] += n
        pts, errs = [], []
        drop = {7 + 20 * i for i in range(N_DROP_3D)}
        for k, c in enumerate(tf["corners"]):
            if k in drop:
                continue
            off = rng.normal(0, SIG_MM, 3)
            off *= min(1.0, 3.0 / np.linalg.norm(off))  # keep < 10 mm
            pts.append(
                {
                    "id": c["id"],
                    "xyz_mm": list(np.add(c["xyz_mm"], off)),
                    "mean_reproj_px": 0.2,
                    "cameras": cap["cameras"],
                    "rejected_cameras": [],
                }
            )
            errs.append(float(np.linalg.norm(off)))
        for w in range(N_WRONG_3D):  # a wrong id: the point is 50 mm away from its truth
            k = 3 + 11 * w
            pts[k]["xyz_mm"] = list(np.add(pts[k]["xyz_mm"], [50.0, 0, 0]))
            errs[k] = None
        exp["wrong3"] += N_WRONG_3D
        exp["err3"] += [e for e in errs if e is not None]
        exp["pts"] += len(pts)
        _dump(os.path.join(run_dir, "frames", f"{f:06d}.json"), {"frame": f, "points": pts})
    _dump(os.path.join(run_dir, "summary.json"), {})
    return exp


@pytest.fixture(scope="module")
def fake(clean_capture, tmp_path_factory):
    run = str(tmp_path_factory.mktemp("run") / "run")
    exp = build_fake_run(clean_capture, run)
    return clean_capture, run, exp


def test_corner_metrics(fake):
    cap, run, exp = fake
    r = E.evaluate(cap, run)
    c = r["corners"]
    assert (c["tp"], c["fn"], c["fp"], c["ignored"]) == (exp["tp"], exp["fn"], exp["fp"], exp["ignored"])
    assert c["visible"] == exp["visible"] == exp["tp"] + exp["fn"]
    assert c["recall"] == pytest.approx(exp["tp"] / exp["visible"])
    assert c["precision"] == pytest.approx(exp["tp"] / (exp["tp"] + exp["fp"]))
    loc = np.array(exp["loc"])
    assert c["loc_err_px"]["mean"] == pytest.approx(loc.mean(), abs=1e-9)
    assert c["loc_err_px"]["median"] == pytest.approx(np.median(loc), abs=1e-9)
    assert c["loc_err_px"]["p99"] == pytest.approx(np.percentile(loc, 99), abs=1e-9)
    assert c["loc_err_px"]["mean"] == pytest.approx(SIG_PX * np.sqrt(np.pi / 2), rel=0.15)
    assert r["missing_images"] == [] and r["missing_frames"] == []


def test_label_and_quad_metrics(fake):
    cap, run, exp = fake
    r = E.evaluate(cap, run)
    lab = r["labels"]
    assert (lab["correct"], lab["wrong"]) == (exp["lab_ok"], exp["lab_wrong"])
    assert lab["labeled_fraction"] == pytest.approx(exp["lab_ids"] / exp["visible"])
    q = r["quads"]
    assert (q["correct"], q["wrong"]) == (exp["q_ok"], exp["q_bad"])
    assert q["accepted"] == exp["q_ok"] + exp["q_bad"]
    assert q["recall"] == pytest.approx(exp["q_ok_distinct"] / exp["fv"])


def test_3d_metrics(fake):
    cap, run, exp = fake
    r = E.evaluate(cap, run)
    p = r["points3d"]
    err = np.array(exp["err3"])
    assert p["points"] == exp["pts"]
    assert p["wrong"] == exp["wrong3"] == N_WRONG_3D * len(r["per_frame"])
    assert p["correct"] == len(err) == exp["pts"] - exp["wrong3"]
    assert p["err_mm"]["mean"] == pytest.approx(err.mean(), abs=1e-9)
    assert p["err_mm"]["median"] == pytest.approx(np.median(err), abs=1e-9)
    assert p["err_mm"]["p95"] == pytest.approx(np.percentile(err, 95), abs=1e-9)
    assert p["err_mm"]["max"] == pytest.approx(err.max(), abs=1e-9)
    n_missing = exp["n_all"] - p["correct"]  # dropped + wrong
    assert n_missing == (N_DROP_3D + N_WRONG_3D) * len(r["per_frame"])
    # every corner is visible in >= 2 cameras in this capture
    assert p["coverage_2plus"] == pytest.approx(p["correct"] / exp["n_all"])
    assert p["coverage_all"] == pytest.approx(p["correct"] / exp["n_all"])


def test_missing_run_files(fake, tmp_path):
    cap, run, exp = fake
    run2 = tmp_path / "run2"
    shutil.copytree(run, run2)
    os.unlink(run2 / "images" / "cam01" / "000001.json")
    os.unlink(run2 / "frames" / "000000.json")
    r = E.evaluate(cap, run2)
    assert r["missing_images"] == ["cam01/000001"] and r["missing_frames"] == [0]
    t = _load(os.path.join(cap, "truth", "images", "cam01", "000001.json"))
    nvis = sum(c["visible"] for c in t["corners"])
    base = E.evaluate(cap, run)
    assert r["corners"]["visible"] == base["corners"]["visible"]
    assert r["corners"]["fn"] > base["corners"]["fn"]
    assert r["corners"]["tp"] + r["corners"]["fn"] == base["corners"]["visible"]
    im = [x for x in r["per_image"] if x["camera"] == "cam01" and x["frame"] == 1][0]
    assert im["fn"] == nvis and im["tp"] == 0
    assert r["per_frame"][0]["points"] == 0 and r["per_frame"][0]["coverage_all"] == 0


def test_perfect_run_is_perfect(clean_capture, tmp_path):
    cap = _load(os.path.join(clean_capture, "capture.json"))
    run = tmp_path / "perfect"
    for f in cap["frames"]:
        for cam in cap["cameras"]:
            t = _load(os.path.join(clean_capture, "truth", "images", cam, f"{f:06d}.json"))
            corners = [[*c["xy"], 1.0] for c in t["corners"]]
            _dump(
                str(run / "images" / cam / f"{f:06d}.json"),
                {
                    "corners": corners,
                    "labels": [[i, c["id"]] for i, c in enumerate(t["corners"])],
                    "quads": [{"code": s["code"], "corners": s["corners"], "confidence": 1.0} for s in t["squares"]],
                },
            )
        tf = _load(os.path.join(clean_capture, "truth", "frames", f"{f:06d}.json"))
        _dump(str(run / "frames" / f"{f:06d}.json"), {"frame": f, "points": tf["corners"]})
    r = E.evaluate(clean_capture, run)
    assert r["corners"]["recall"] == r["corners"]["precision"] == 1.0
    assert r["corners"]["loc_err_px"]["max"] == 0.0
    assert r["labels"]["labeled_fraction"] == 1.0 and r["labels"]["wrong"] == 0
    assert r["quads"]["recall"] == 1.0 and r["quads"]["wrong"] == 0
    assert r["points3d"]["coverage_2plus"] == 1.0 and r["points3d"]["err_mm"]["max"] == 0.0


def test_multiview_labels_are_scored_beside_the_images_labels(clean_capture, tmp_path):
    """A frame's ``labels`` (each image's labels after the multi-view check) get their own table; the images'
    labels keep theirs; a frame without them gives none; a malformed one names the file and field."""
    cap = _load(os.path.join(clean_capture, "capture.json"))
    run = tmp_path / "mv"
    n_vis_half, n_images = 0, 0
    for f in cap["frames"]:
        frame_labels = {}
        for cam in cap["cameras"]:
            t = _load(os.path.join(clean_capture, "truth", "images", cam, f"{f:06d}.json"))
            corners = [[*c["xy"], 1.0] for c in t["corners"]]
            labels = [[i, c["id"]] for i, c in enumerate(t["corners"])]
            _dump(str(run / "images" / cam / f"{f:06d}.json"), {"corners": corners, "labels": labels, "quads": []})
            state = [c.get("state", "visible" if c["visible"] else "hidden") for c in t["corners"]]
            vis = [i for i, st in enumerate(state) if st == "visible"]
            half = vis[::2]
            n_vis_half += len(half)
            wrong = [[vis[1], t["corners"][vis[3]]["id"]]]  # another visible corner's id
            frame_labels[cam] = [[i, t["corners"][i]["id"]] for i in half] + wrong
            n_images += 1
        tf = _load(os.path.join(clean_capture, "truth", "frames", f"{f:06d}.json"))
        _dump(str(run / "frames" / f"{f:06d}.json"), {"frame": f, "points": tf["corners"], "labels": frame_labels})
    r = E.evaluate(clean_capture, run)
    assert r["labels"]["labeled_fraction"] == 1.0 and r["labels"]["wrong"] == 0
    mv = r["labels_multiview"]
    assert mv["labeled_ids"] == mv["correct"] == n_vis_half
    assert mv["wrong"] == mv["wrong_id"] == n_images
    assert mv["labeled_fraction"] == pytest.approx(n_vis_half / r["labels"]["visible"])
    assert "Labels after the multi-view check" in E.format_table(r)
    f0 = run / "frames" / f"{cap['frames'][0]:06d}.json"
    d = _load(f0)
    cam0 = cap["cameras"][0]
    d["labels"][cam0] = [[0, "x"]]
    _dump(str(f0), d)
    with pytest.raises(E.EvalError, match=rf"{f0}.*labels.{cam0}\[0\]\[1\]"):
        E.evaluate(clean_capture, run)
    for f in cap["frames"]:
        p = run / "frames" / f"{f:06d}.json"
        d = _load(p)
        del d["labels"]
        _dump(str(p), d)
    assert E.evaluate(clean_capture, run)["labels_multiview"] is None


def test_temporal_results_are_scored_beside_the_frames(clean_capture, tmp_path):
    """``temporal/<f>.json`` (after the temporal propagation) gets its own label and 3D tables; a run without the
    folder gives none; a malformed one names the file and field."""
    cap = _load(os.path.join(clean_capture, "capture.json"))
    run = tmp_path / "temporal"
    n_vis = 0
    for f in cap["frames"]:
        frame_labels = {}
        for cam in cap["cameras"]:
            t = _load(os.path.join(clean_capture, "truth", "images", cam, f"{f:06d}.json"))
            corners = [[*c["xy"], 1.0] for c in t["corners"]]
            _dump(str(run / "images" / cam / f"{f:06d}.json"), {"corners": corners, "labels": [], "quads": []})
            state = [c.get("state", "visible" if c["visible"] else "hidden") for c in t["corners"]]
            vis = [i for i, st in enumerate(state) if st == "visible"]
            n_vis += len(vis)
            frame_labels[cam] = [[i, t["corners"][i]["id"]] for i in vis]
        tf = _load(os.path.join(clean_capture, "truth", "frames", f"{f:06d}.json"))
        _dump(str(run / "frames" / f"{f:06d}.json"), {"frame": f, "points": tf["corners"][:3], "labels": {}})
        _dump(str(run / "temporal" / f"{f:06d}.json"), {"frame": f, "points": tf["corners"], "labels": frame_labels})
    r = E.evaluate(clean_capture, run)
    assert r["labels_multiview"]["labeled_ids"] == 0
    tl, pt = r["labels_temporal"], r["points3d_temporal"]
    assert tl["labeled_ids"] == tl["correct"] == n_vis and tl["wrong"] == 0 and tl["labeled_fraction"] == 1.0
    assert pt["points"] > r["points3d"]["points"] == 3 * len(cap["frames"]) and pt["wrong"] == 0
    assert "Labels after the temporal propagation" in E.format_table(r)
    assert "3D after the temporal propagation" in E.format_table(r)
    f0 = run / "temporal" / f"{cap['frames'][0]:06d}.json"
    d = _load(f0)
    d["labels"] = [1, 2]
    _dump(str(f0), d)
    with pytest.raises(E.EvalError, match=rf"{f0}.*labels"):
        E.evaluate(clean_capture, run)
    import shutil

    shutil.rmtree(run / "temporal")
    r = E.evaluate(clean_capture, run)
    assert r["labels_temporal"] is None and r["points3d_temporal"] is None


def test_match_points_greedy_one_to_one():
    rng = np.random.default_rng(3)
    truth = rng.uniform(0, 4000, size=(10000, 2))
    det = np.concatenate([truth[:9000] + rng.normal(0, 0.3, (9000, 2)), rng.uniform(0, 4000, size=(3000, 2))])
    di, tj, d = E.match_points(det, truth, 1.5)
    assert len(set(di.tolist())) == len(di) and len(set(tj.tolist())) == len(tj)
    assert d.max() <= 1.5 and np.allclose(d, np.linalg.norm(det[di] - truth[tj], axis=1))
    assert len(di) >= 8990
    # candidate pairs == brute force on a dense random set (with negative coordinates)
    a, b = rng.uniform(-50, 50, (800, 2)), rng.uniform(-50, 50, (700, 2))
    i, j, _ = E.candidate_pairs(a, b, 1.5)
    bi, bj = np.nonzero(np.linalg.norm(a[:, None] - b[None], axis=2) <= 1.5)
    assert set(zip(i.tolist(), j.tolist(), strict=True)) == set(zip(bi.tolist(), bj.tolist(), strict=True))
    assert len(bi) > 100
    # tiny case where greedy-by-distance matters: one truth, two candidates
    di, tj, d = E.match_points([[0.0, 1.0], [0.0, 0.2]], [[0.0, 0.0]], 1.5)
    assert di.tolist() == [1] and tj.tolist() == [0] and d[0] == pytest.approx(0.2)


def test_cli_eval_json(fake, tmp_path, capsys):
    cap, run, exp = fake
    out = tmp_path / "sub" / "eval.json"
    assert cli.main(["eval", "--capture", cap, "--run", run, "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "corners" in text and "recall" in text and "3D" in text
    r = _load(out)
    assert r["format"] == "suitcap.eval" and r["corners"]["tp"] == exp["tp"]
    assert not [f for f in os.listdir(out.parent) if f.startswith(".tmp")]


# --------------------------------------------------------------------------
# The scorer on constructed runs whose every number is known
# --------------------------------------------------------------------------
EXTRA_CANDIDATES = 7  # counts.candidates = positive squares + this (rejected candidates)


def _image_truth_paths(cap_dir):
    cap = _load(os.path.join(cap_dir, "capture.json"))
    for f in cap["frames"]:
        for cam in cap["cameras"]:
            yield cam, f, os.path.join(cap_dir, "truth", "images", cam, f"{f:06d}.json")


def write_exact_run(cap_dir, run_dir, shift=(0.0, 0.0), residual_px=0.0):
    """A run that reports every visible corner at truth + shift, labels it, accepts every
    fully visible square in the right orientation and triangulates every corner exactly."""
    cap = _load(os.path.join(cap_dir, "capture.json"))
    for cam, f, tp in _image_truth_paths(cap_dir):
        t = _load(tp)
        vis = [c for c in t["corners"] if c["visible"]]
        det_of = {c["id"]: k for k, c in enumerate(vis)}
        quads = [
            {"code": s["code"], "corners": [det_of[i] for i in s["corners"]], "confidence": 1.0}
            for s in t["squares"]
            if s["fully_visible"]
        ]
        _dump(
            os.path.join(run_dir, "images", cam, f"{f:06d}.json"),
            {
                "camera": cam,
                "frame": f,
                "corners": [[c["xy"][0] + shift[0], c["xy"][1] + shift[1], 1.0] for c in vis],
                "labels": [[k, c["id"]] for k, c in enumerate(vis)],
                "quads": quads,
                "counts": {"candidates": len(quads) + EXTRA_CANDIDATES},
            },
        )
    for f in cap["frames"]:
        tf = _load(os.path.join(cap_dir, "truth", "frames", f"{f:06d}.json"))
        pts = [
            {"id": c["id"], "xyz_mm": c["xyz_mm"], "residuals_px": {cam: residual_px for cam in cap["cameras"]}}
            for c in tf["corners"]
        ]
        _dump(os.path.join(run_dir, "frames", f"{f:06d}.json"), {"frame": f, "points": pts})


def _totals(cap_dir):
    vis = fv = 0
    for _, _, tp in _image_truth_paths(cap_dir):
        t = _load(tp)
        vis += sum(c["visible"] for c in t["corners"])
        fv += sum(s["fully_visible"] for s in t["squares"])
    return vis, fv


def test_exact_run_scores_perfectly_everywhere(clean_capture, tmp_path):
    run = str(tmp_path / "exact")
    write_exact_run(clean_capture, run)
    r = E.evaluate(clean_capture, run)
    vis, fv = _totals(clean_capture)
    n_img = len(r["per_image"])
    c = r["corners"]
    assert (c["tp"], c["fn"], c["fp"], c["ignored"], c["ignored_ambiguous"]) == (vis, 0, 0, 0, 0)
    assert all(c["loc_err_px"][k] == 0.0 for k in ("max", "mean", "median", "p95", "p99", "p99.9", "p99.99"))
    lab = r["labels"]
    assert lab["labeled_fraction"] == 1.0 and lab["wrong"] == 0 and lab["wrong_list"] == []
    cm = r["quads"]["confusion"]
    n = 4 * (fv + EXTRA_CANDIDATES * n_img)
    assert (cm["positives"], cm["tp"], cm["fn"], cm["fp"], cm["ignored"]) == (fv, fv, 0, 0, 0)
    assert (cm["n"], cm["tn"], cm["accuracy"]) == (n, n - fv, 1.0)
    assert r["codes"] == {"geometry_correct": fv, "correct": fv, "accuracy": 1.0}
    assert r["quads"]["recall"] == 1.0 and r["quads"]["wrong"] == 0
    p = r["points3d"]
    assert p["wrong"] == 0 and p["coverage_all"] == 1.0 and p["err_mm"]["max"] == 0.0
    assert p["reproj_px"]["max"] == 0.0 and p["reproj_px"]["n"] == p["points"] * 3  # 3 cameras per point
    assert r["model"] is None  # no trajectories.c3d in this run


def test_shift_by_0p3_px_is_all_tp_with_mean_0p3(clean_capture, tmp_path):
    run = str(tmp_path / "shift03")
    write_exact_run(clean_capture, run, shift=(0.3, 0.0))
    r = E.evaluate(clean_capture, run)
    vis, fv = _totals(clean_capture)
    c = r["corners"]
    assert (c["tp"], c["fn"], c["fp"]) == (vis, 0, 0)
    # every TP distance is |(0.3, 0)| = 0.3 up to the rounding of xy + 0.3 (~1e-13 px)
    for k in ("max", "mean", "median", "p95", "p99", "p99.9", "p99.99"):
        assert c["loc_err_px"][k] == pytest.approx(0.3, abs=1e-9), k
    assert r["labels"]["wrong"] == 0 and r["labels"]["labeled_fraction"] == 1.0
    assert r["quads"]["confusion"]["tp"] == fv and r["codes"]["accuracy"] == 1.0


def test_shift_by_2_px_is_all_fn_and_fp(clean_capture, tmp_path):
    run = str(tmp_path / "shift2")
    write_exact_run(clean_capture, run, shift=(0.0, 2.0))
    r = E.evaluate(clean_capture, run)
    vis, fv = _totals(clean_capture)
    c = r["corners"]
    assert (c["tp"], c["fn"], c["fp"], c["detections"]) == (0, vis, vis, vis)
    assert c["recall"] == 0.0 and c["loc_err_px"]["n"] == 0 and c["loc_err_px"]["mean"] is None
    lab = r["labels"]
    assert lab["correct"] == 0 and lab["wrong"] == vis and lab["labeled_fraction"] == 0.0
    # every wrong label's nearest truth corner is the claimed one, 2 px away
    assert all(w["nearest_id"] == w["claimed_id"] for w in lab["wrong_list"])
    assert all(w["nearest_px"] == pytest.approx(2.0, abs=1e-9) for w in lab["wrong_list"])
    cm = r["quads"]["confusion"]
    assert (cm["positives"], cm["tp"], cm["fn"], cm["fp"]) == (0, 0, 0, fv)  # no fair chance; all accepted are FP
    assert r["codes"]["geometry_correct"] == 0 and r["codes"]["accuracy"] is None


def test_two_swapped_labels_in_one_image(clean_capture, tmp_path):
    run = tmp_path / "swap"
    write_exact_run(clean_capture, str(run))
    p = run / "images" / "cam01" / "000001.json"
    j = _load(p)
    a, b = 4, 9
    ida, idb = j["labels"][a][1], j["labels"][b][1]
    j["labels"][a][1], j["labels"][b][1] = idb, ida
    _dump(str(p), j)
    r = E.evaluate(clean_capture, str(run))
    vis, _ = _totals(clean_capture)
    lab = r["labels"]
    assert (lab["wrong"], lab["correct"], lab["labeled_ids"]) == (2, vis - 2, vis - 2)
    assert lab["wrong_near_invisible_truth"] == 0
    got = sorted((w["corner_index"], w["claimed_id"], w["nearest_id"]) for w in lab["wrong_list"])
    assert got == sorted([(a, idb, ida), (b, ida, idb)])
    assert all(
        (w["camera"], w["frame"], w["nearest_px"], w["nearest_state"]) == ("cam01", 1, 0.0, "visible")
        for w in lab["wrong_list"]
    )
    assert r["corners"]["fp"] == 0 and r["codes"]["accuracy"] == 1.0  # the swap touches labels only
    text = E.format_table(r)
    assert f"cam01/000001 corner {a} claims {idb}, nearest truth {ida} at 0.000 px" in text


def test_3d_errors_and_reprojection_percentiles_as_constructed(clean_capture, tmp_path):
    cap = _load(os.path.join(clean_capture, "capture.json"))
    run = tmp_path / "r3d"
    # 21 points per frame with errors 0.0, 0.1, ..., 2.0 mm (along a random unit direction):
    # over 2 frames the sorted errors are 0,0,0.1,0.1,...,2,2 -> median 1.0, p95 (index 38.95) 1.9
    rng = np.random.default_rng(5)
    res_vals = np.arange(1, 11) / 10.0  # per-camera residuals 0.1..1.0 px, spread over the points
    all_res = []
    for f in cap["frames"]:
        tf = _load(os.path.join(clean_capture, "truth", "frames", f"{f:06d}.json"))
        pts = []
        for k in range(21):
            c = tf["corners"][k]
            d = rng.normal(size=3)
            d /= np.linalg.norm(d)
            res = {cam: float(res_vals[(k + i) % 10]) for i, cam in enumerate(cap["cameras"])}
            all_res += list(res.values())
            pts.append({"id": c["id"], "xyz_mm": list(np.add(c["xyz_mm"], 0.1 * k * d)), "residuals_px": res})
        _dump(str(run / "frames" / f"{f:06d}.json"), {"frame": f, "points": pts})
    e = E.evaluate(clean_capture, str(run))["points3d"]
    assert e["correct"] == 42 and e["wrong"] == 0
    assert e["err_mm"]["median"] == pytest.approx(1.0, abs=1e-9)
    assert e["err_mm"]["p95"] == pytest.approx(1.9, abs=1e-9)
    assert e["err_mm"]["max"] == pytest.approx(2.0, abs=1e-9)
    assert e["err_mm"]["p99"] == pytest.approx(np.percentile(np.repeat(np.arange(21) / 10, 2), 99), abs=1e-9)
    rp = e["reproj_px"]
    assert rp["n"] == 42 * 3 == len(all_res)
    for key, q in (("median", 50), ("p90", 90), ("p95", 95), ("p99", 99), ("p99.9", 99.9)):
        assert rp[key] == pytest.approx(np.percentile(all_res, q), abs=1e-12), key
    assert rp["max"] == 1.0


def _write_c3d(path, labels, xyz, residual):
    """xyz (F, N, 3), residual (F, N) -> C3D with ezc3d's Python writer."""
    import ezc3d

    c = ezc3d.c3d()
    c["parameters"]["POINT"]["RATE"]["value"] = [30]
    c["parameters"]["POINT"]["LABELS"]["value"] = labels
    F, N = residual.shape
    pts = np.ones((4, N, F))
    pts[:3] = np.transpose(xyz, (2, 1, 0))
    c["data"]["points"] = pts
    c["data"]["meta_points"] = {"residuals": residual.T[None].copy(), "camera_masks": np.zeros((7, N, F), bool)}
    os.makedirs(os.path.dirname(path), exist_ok=True)
    c.write(str(path))


def test_c3d_observed_and_filled_errors(clean_capture, tmp_path):
    cap = _load(os.path.join(clean_capture, "capture.json"))
    F = len(cap["frames"])
    truth = [_load(os.path.join(clean_capture, "truth", "frames", f"{f:06d}.json")) for f in cap["frames"]]
    N = len(truth[0]["corners"])
    xyz = np.array([[c["xyz_mm"] for c in t["corners"]] for t in truth], dtype=np.float64)
    residual = np.zeros((F, N))
    obs, fil = [], []
    for f in range(F):
        for i in range(N):
            kind = (i + f) % 3
            if kind == 0:  # observed, error 0.01 * i mm along x
                xyz[f, i, 0] += 0.01 * i
                obs.append(0.01 * i)
            elif kind == 1:  # filled, error 1 + 0.02 * i mm along z
                xyz[f, i, 2] -= 1 + 0.02 * i
                residual[f, i] = 1
                fil.append(1 + 0.02 * i)
            else:  # missing
                xyz[f, i] = np.nan
                residual[f, i] = -1
    # one extra non-corner trajectory (ignored) after the suit corners
    labels = [f"C{i:04d}" for i in range(N)] + ["HEAD"]
    xyz = np.concatenate([xyz, np.zeros((F, 1, 3))], axis=1)
    residual = np.concatenate([residual, np.zeros((F, 1))], axis=1)
    run = tmp_path / "c3drun"
    write_exact_run(clean_capture, str(run))
    _write_c3d(run / "trajectories.c3d", labels, xyz, residual)
    r = E.evaluate(clean_capture, str(run))  # found as RUN/trajectories.c3d
    m = r["model"]
    assert (m["frames"], m["observed"], m["filled"], m["truth_samples"]) == (F, len(obs), len(fil), F * N)
    assert m["present_fraction"] == pytest.approx((len(obs) + len(fil)) / (F * N))
    for key, vals in (("observed_err_mm", obs), ("filled_err_mm", fil)):
        s = m[key]
        assert s["n"] == len(vals)
        # C3D stores float32: errors are exact to ~1e-4 mm at these coordinates (|xyz| < 2000 mm)
        for k, fn in (("median", np.median), ("mean", np.mean), ("max", np.max)):
            assert s[k] == pytest.approx(fn(vals), abs=5e-4), (key, k)
        for q in (95, 99):
            assert s[f"p{q}"] == pytest.approx(np.percentile(vals, q), abs=5e-4), (key, q)
    assert m["filled_hidden_err_mm"]["n"] == 0  # every corner is seen by all 3 cameras here
    # hide corners 0..29 from two of the three cameras: their filled samples become "hidden"
    cap2 = tmp_path / "cap2"
    shutil.copytree(clean_capture, cap2)
    for cam, _, tp in _image_truth_paths(str(cap2)):
        if cam != "cam02":
            t = _load(tp)
            for c in t["corners"][:30]:
                c["visible"] = False
            _dump(tp, t)
    hidden = [1 + 0.02 * i for f in range(F) for i in range(30) if (i + f) % 3 == 1]
    h = E.evaluate(str(cap2), str(run))["model"]["filled_hidden_err_mm"]
    assert h["n"] == len(hidden) and h["max"] == pytest.approx(max(hidden), abs=5e-4)
    assert "Model/hole filling" in E.format_table(r)
    # explicit --c3d / c3d=None
    assert E.evaluate(clean_capture, str(run), c3d=None)["model"] is None
    with pytest.raises(E.EvalError, match="nope.c3d: file not found"):
        E.evaluate(clean_capture, str(run), c3d=str(tmp_path / "nope.c3d"))


def test_c3d_labels2_beyond_255(tmp_path):
    n, F = 300, 2
    xyz = np.arange(F * n * 3, dtype=np.float64).reshape(F, n, 3)
    res = np.zeros((F, n))
    res[1, 299] = 1
    p = tmp_path / "big.c3d"
    _write_c3d(p, [f"C{i:04d}" for i in range(n)], xyz, res)
    ids, got, r = E.read_c3d(str(p))
    assert ids.tolist() == list(range(n))
    np.testing.assert_allclose(got, xyz)
    assert r[1, 299] == 1 and r.sum() == 1


def _square_truth(ids, x0, y0, code, positive=True, state=None, visible=True):
    """Four truth corners of a 10 px square at (x0, y0), clockwise from the top-left."""
    xy = [(x0, y0), (x0 + 10, y0), (x0 + 10, y0 + 10), (x0, y0 + 10)]
    cs = [{"id": i, "xy": list(p), "visible": visible} for i, p in zip(ids, xy, strict=True)]
    sq = {"code": code, "corners": list(ids), "fully_visible": positive}
    if state is not None:
        sq["state"] = state
    return cs, sq


def test_confusion_matrix_on_a_constructed_image():
    layout = [  # name, first id, x0, code, positive (fully visible)
        ("A", 0, 0, "AA", True),  # accepted right, + once rotated (FP) + once again (duplicate FP)
        ("B", 4, 30, "BB", True),  # accepted with the wrong code: TP of the classifier, wrong code
        ("C", 8, 60, "CC", True),  # not accepted: FN
        ("D", 12, 90, "DD", True),  # one corner not detected: not a positive
        ("E", 16, 120, "EE", False),  # not fully visible per the truth: a correct quad is ignored
    ]
    corners, squares, det_of = [], [], {}
    for _, i0, x0, code, pos in layout:
        cs, sq = _square_truth(range(i0, i0 + 4), x0, 0, code, pos)
        corners += cs
        squares.append(sq)
    det = []
    for c in corners:
        if c["id"] != 13:  # D's top-right is missed
            det_of[c["id"]] = len(det)
            det.append([c["xy"][0] + 0.1, c["xy"][1], 1.0])
    det.append([500.0, 500.0, 1.0])  # a false detection
    q = lambda code, ids: {"code": code, "corners": [det_of.get(i, len(det) - 1) for i in ids]}  # noqa: E731
    quads = [
        q("AA", [0, 1, 2, 3]),
        q("AA", [1, 2, 3, 0]),  # rotated: FP
        q("AA", [0, 1, 2, 3]),  # duplicate: FP
        q("XX", [4, 5, 6, 7]),  # right geometry, wrong code: TP, code wrong
        q("DD", [12, 13, 14, 15]),  # a corner is the false detection: FP
        q("EE", [16, 17, 18, 19]),  # right, but E is not fully visible: ignored
        q("BB", [0, 5, 10, 15]),  # nonsense geometry: FP
    ]
    truth = {"camera": "c", "frame": 0, "corners": corners, "squares": squares}
    run = {"corners": det, "quads": quads, "labels": [], "counts": {"candidates": 12}}
    r = E.eval_image(truth, run)
    assert (r["cm_positives"], r["cm_tp"], r["cm_fn"], r["cm_fp"], r["cm_ignored"]) == (3, 2, 1, 4, 1)
    assert (r["cm_n"], r["cm_tn"]) == (48, 48 - 3 - 4 - 1)
    assert (r["code_n"], r["code_correct"]) == (4, 3)  # A, A again, B (code XX: wrong), E
    assert (r["tp"], r["fn"], r["fp"]) == (19, 1, 1)
    del run["counts"]  # an older run file: no TN without counts.candidates
    r = E.eval_image(truth, run)
    assert r["cm_n"] is None and r["cm_tn"] is None and r["cm_tp"] == 2


def test_ambiguous_corners_and_square_states():
    corners = [
        {"id": 0, "xy": [10.0, 10.0], "visible": True, "state": "visible"},
        {"id": 1, "xy": [40.0, 10.0], "visible": False, "state": "ambiguous"},
        {"id": 2, "xy": [70.0, 10.0], "visible": False, "state": "hidden"},
        {"id": 3, "xy": [100.0, 10.0], "visible": False, "state": "ambiguous"},
        {"id": 4, "xy": [130.0, 10.0], "state": "visible"},  # state only
    ]
    squares = [
        {"code": "AA", "corners": [0, 1, 2, 3], "fully_visible": False, "state": "partial"},
        {"code": "BB", "corners": [4, 0, 1, 2], "fully_visible": True, "state": "fully_visible"},
    ]
    truth = {"camera": "c", "frame": 3, "corners": corners, "squares": squares, "ignore_xy": [[200.0, 10.0]]}
    det = [[10.2, 10.0], [40.3, 10.0], [70.1, 10.0], [300.0, 300.0], [130.0, 10.0], [200.1, 10.0], [10.0, 10.9]]
    labels = [[0, 0], [1, 1], [2, 2], [3, 3], [1, 0], [4, 4], [6, 1]]
    r = E.eval_image(truth, {"corners": det, "labels": labels, "quads": []})
    # det 0 -> id 0, det 4 -> id 4: TP; det 1 near ambiguous 1: ignored_ambiguous; det 2 on hidden 2: FP;
    # det 3 far: FP; det 5 on the non-suit X-junction: ignored; det 6 is a second detection of id 0: FP
    assert (r["visible"], r["ambiguous"]) == (2, 2)
    assert (r["tp"], r["fn"], r["fp"], r["ignored"], r["ignored_ambiguous"]) == (2, 0, 3, 1, 1)
    # labels: [0,0] ok, [1,1] ambiguous ok, [2,2] wrong (hidden), [3,3] wrong (far), [1,0] wrong,
    # [4,4] ok, [6,1] wrong (det 6 is 30 px from ambiguous 1)
    assert (r["labels_correct"], r["labels_ambiguous_correct"], r["labels_wrong"]) == (2, 1, 4)
    assert r["labels_wrong_near_invisible_truth"] == 1 and r["labeled_ids"] == 2
    # [3,3]: 200 px from corner 3; [1,0]: 30 px from corner 0; [6,1]: 30 px from corner 1 -> wrong ids
    assert (r["labels_wrong_mislocated"], r["labels_wrong_id"]) == (0, 3)
    r2 = E.eval_image(truth, {"corners": [[12.0, 10.0]], "labels": [[0, 0]], "quads": []})  # 2 px off its corner
    assert (r2["labels_wrong"], r2["labels_wrong_mislocated"], r2["labels_wrong_id"]) == (1, 1, 0)
    assert r2["_wrong_labels"][0]["kind"] == "mislocated"
    wl = {(w["corner_index"], w["claimed_id"]): w for w in r["_wrong_labels"]}
    assert wl[(2, 2)]["nearest_id"] == 2 and wl[(2, 2)]["nearest_state"] == "hidden"
    assert wl[(1, 0)]["nearest_id"] == 1 and wl[(1, 0)]["nearest_px"] == pytest.approx(0.3)
    assert wl[(6, 1)]["nearest_id"] == 0 and wl[(6, 1)]["nearest_px"] == pytest.approx(0.9)
    assert r["fully_visible_squares"] == 1  # only the "fully_visible" square is a positive


def test_a_label_on_a_visible_corner_in_front_of_its_hidden_one_is_a_wrong_id():
    """At an occluding contour the claimed corner can hide right behind a visible corner of another id: a label of
    the hidden id on that detection names the wrong corner, whether or not its own truth is within tau."""
    corners = [
        {"id": 0, "xy": [50.0, 50.0], "state": "visible"},  # in front
        {"id": 1, "xy": [50.6, 50.2], "state": "hidden"},  # behind it, within tau of the detection
        {"id": 2, "xy": [90.0, 50.0], "state": "hidden"},  # behind nothing that is listed
        {"id": 3, "xy": [130.0, 50.0], "state": "visible"},
        {"id": 4, "xy": [132.0, 50.0], "state": "visible"},  # 2 px beside corner 3
    ]
    truth = {"camera": "c", "frame": 0, "corners": corners, "squares": [], "ignore_xy": []}
    det = [[50.1, 50.0], [90.2, 50.0], [130.0, 50.0]]
    r = E.eval_image(truth, {"corners": det, "labels": [[0, 1], [1, 2], [2, 4]], "quads": []})
    assert r["labels_wrong"] == 3
    # [0, 1]: det 0 is corner 0 -> wrong id; [1, 2]: nothing visible there -> hidden; [2, 4]: det 2 is corner 3,
    # 2 px from corner 4 -> wrong id, not mislocated
    assert r["labels_wrong_near_invisible_truth"] == 1
    assert (r["labels_wrong_mislocated"], r["labels_wrong_id"]) == (0, 2)
    kinds = {(w["corner_index"], w["claimed_id"]): w["kind"] for w in r["_wrong_labels"]}
    assert kinds == {(0, 1): "wrong_id", (1, 2): "truth_hidden", (2, 4): "wrong_id"}
    other = {(w["corner_index"], w["claimed_id"]): w["visible_other_id"] for w in r["_wrong_labels"]}
    assert other == {(0, 1): 0, (1, 2): None, (2, 4): 3}


def test_new_truth_fields_are_accepted(clean_capture, tmp_path):
    """state / disp_mm / pose / time_s and a calib/ folder change nothing when consistent."""
    cap2 = tmp_path / "cap2"
    shutil.copytree(clean_capture, cap2)
    (cap2 / "calib").mkdir()
    (cap2 / "calib" / "junk.json").write_text("{not json")
    for _, _, tp in _image_truth_paths(str(cap2)):
        t = _load(tp)
        for c in t["corners"]:
            c["state"] = "visible" if c["visible"] else "hidden"
        for s in t["squares"]:
            s["state"] = "fully_visible" if s["fully_visible"] else "partial"
        _dump(tp, t)
    for fp in (cap2 / "truth" / "frames").iterdir():
        t = _load(fp)
        t["pose"] = {"joints": [[0.0, 0.0, 0.0]]}
        t["time_s"] = t["frame"] / 30
        for c in t["corners"]:
            c["disp_mm"] = [0.1, 0.0, -0.2]
        _dump(str(fp), t)
    run = str(tmp_path / "exact")
    write_exact_run(clean_capture, run)
    a, b = E.evaluate(clean_capture, run), E.evaluate(str(cap2), run)
    for key in ("corners", "labels", "quads", "codes", "points3d"):
        assert a[key] == b[key], key
    assert E.evaluate(str(cap2 / "truth"), run)["corners"] == a["corners"]  # truth/ itself is accepted too


def test_malformed_files_name_the_file_and_field(clean_capture, tmp_path, capsys):
    cap2 = tmp_path / "cap2"
    shutil.copytree(clean_capture, cap2)
    run = tmp_path / "exact"
    write_exact_run(clean_capture, str(run))
    tp = cap2 / "truth" / "images" / "cam00" / "000001.json"
    t = _load(tp)
    del t["corners"][3]["xy"]
    _dump(str(tp), t)
    with pytest.raises(E.EvalError, match=r"cam00/000001\.json: field 'corners\[3\]\.xy' is missing"):
        E.evaluate(str(cap2), str(run))
    t["corners"][3]["xy"] = [1.0, 2.0]
    t["corners"][5]["state"] = "half"
    _dump(str(tp), t)
    with pytest.raises(E.EvalError, match=r"field 'corners\[5\]\.state': expected"):
        E.evaluate(str(cap2), str(run))
    t["corners"][5]["state"] = "hidden"  # but visible: true
    _dump(str(tp), t)
    with pytest.raises(E.EvalError, match=r"'corners\[5\]\.visible' is true but 'corners\[5\]\.state' is \"hidden\""):
        E.evaluate(str(cap2), str(run))
    rp = run / "images" / "cam02" / "000000.json"
    j = _load(rp)
    j["labels"][2] = ["x", 3]
    _dump(str(rp), j)
    with pytest.raises(E.EvalError, match=r"cam02/000000\.json: field 'labels\[2\]\[0\]': expected an integer"):
        E.evaluate(clean_capture, str(run))
    # the CLI turns it into a message and exit status 1
    assert cli.main(["eval", "--truth", clean_capture, "--run", str(run)]) == 1
    err = capsys.readouterr().err
    assert err.startswith("suitcap eval: ") and "labels[2][0]" in err
    (run / "frames" / "000001.json").write_text("{")
    j["labels"][2] = [2, j["labels"][2][1]]
    _dump(str(rp), j)
    with pytest.raises(E.EvalError, match=r"frames/000001\.json: cannot read JSON"):
        E.evaluate(clean_capture, str(run))


def test_cli_truth_and_c3d(clean_capture, tmp_path, capsys):
    run = tmp_path / "exact"
    write_exact_run(clean_capture, str(run))
    cap = _load(os.path.join(clean_capture, "capture.json"))
    truth = [_load(os.path.join(clean_capture, "truth", "frames", f"{f:06d}.json")) for f in cap["frames"]]
    xyz = np.array([[c["xyz_mm"] for c in t["corners"]] for t in truth], dtype=np.float64)
    c3d = tmp_path / "elsewhere" / "model.c3d"
    _write_c3d(c3d, [f"C{i:04d}" for i in range(xyz.shape[1])], xyz, np.zeros(xyz.shape[:2]))
    out = tmp_path / "e.json"
    assert cli.main(["eval", "--truth", clean_capture, "--run", str(run), "--c3d", str(c3d), "--json", str(out)]) == 0
    text = capsys.readouterr().out
    for title in ("Corners (Table 2)", "Quads (Table 3)", "Codes (Tables 4/7)", "Labels", "3D (Table 8)"):
        assert title in text
    assert "Model/hole filling: " + str(c3d) in text
    r = _load(out)
    assert r["model"]["present_fraction"] == 1.0 and r["model"]["observed_err_mm"]["max"] < 1e-3
    assert r["version"] == 2 and r["truth"] == clean_capture
