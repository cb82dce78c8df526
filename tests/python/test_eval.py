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
