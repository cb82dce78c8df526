"""labelbench: its list of wrong ids, each traced to the stage that first gave it; where the unlabeled corners are."""

import json

import pytest
from suitcap.cnn import labelbench


def _w(camera, frame, det, cid, kind="wrong_id"):
    return {"camera": camera, "frame": frame, "corner_index": det, "claimed_id": cid, "kind": kind}


def test_wrong_ids_are_traced_to_the_stage_that_gave_them():
    image = [_w("c0", 0, 1, 10), _w("c0", 0, 2, 11), _w("c1", 0, 5, 12, "truth_hidden")]
    multiview = [_w("c0", 0, 1, 10), _w("c1", 1, 3, 13)]  # the check dropped (c0, 0, 2, 11)
    temporal = [_w("c0", 0, 1, 10), _w("c1", 1, 3, 13), _w("c2", 1, 4, 14), _w("c1", 0, 5, 12, "truth_hidden")]
    rec = {
        "labels": {"wrong_list": image},
        "labels_multiview": {"wrong_list": multiview},
        "labels_temporal": {"wrong_list": temporal, "wrong_ids": [w for w in temporal if w["kind"] == "wrong_id"]},
    }
    got = [(w["claimed_id"], w["from"]) for w in labelbench.wrong_id_origins(rec)]
    assert got == [(10, "image"), (13, "multiview"), (14, "temporal")]
    # without the temporal stage the check's list is the last one
    rec["labels_temporal"] = None
    got = [(w["claimed_id"], w["from"]) for w in labelbench.wrong_id_origins(rec)]
    assert got == [(10, "image"), (13, "multiview")]


def _truth(cam, corners, squares):
    return {
        "camera": cam,
        "frame": 0,
        "width": 100,
        "height": 100,
        "corners": [{"id": i, "xy": xy, "state": st} for i, (xy, st) in enumerate(corners)],
        "squares": [{"code": c, "corners": ids, "fully_visible": True, "state": "visible"} for c, ids in squares],
        "ignore_xy": [],
    }


def test_unlabeled_puts_every_visible_corner_in_one_bucket(tmp_path):
    """Two cameras, one frame, two code squares: AB (ids 0-3) labeled in c0 with points, CD (ids 4-7) read unsure
    in c0 only; c1 misses id 7, labels id 4's detection as id 0 wrongly, and sees id 8 (no whole square)."""
    xy = [[10, 10], [30, 10], [30, 30], [10, 30], [50, 10], [70, 10], [70, 30], [50, 30], [90, 90]]
    corners = [(p, "visible") for p in xy]
    squares = [("AB", [0, 1, 2, 3]), ("CD", [4, 5, 6, 7])]
    cap, run = tmp_path / "capture", tmp_path / "run"
    (cap / "truth" / "images").mkdir(parents=True)
    (cap / "capture.json").write_text(json.dumps({"cameras": ["c0", "c1"], "frames": [0]}))
    dets = {"c0": xy[:8], "c1": xy[:7] + [xy[8]]}  # c1: no detection of id 7
    unsure = {"c0": [{"code": "CD", "corners": [4, 5, 6, 7], "confidence": 0.6}], "c1": []}
    for cam in ("c0", "c1"):
        sq = squares if cam == "c0" else squares[:1]  # c1 sees CD in part only
        (cap / "truth" / "images" / cam).mkdir()
        (cap / "truth" / "images" / cam / "000000.json").write_text(json.dumps(_truth(cam, corners, sq)))
        (run / "images" / cam).mkdir(parents=True)
        img = {"corners": [[x + 0.3, y, 1.0] for x, y in dets[cam]], "labels": [], "quads": [],
               "unsure_quads": unsure[cam]}  # fmt: skip
        (run / "images" / cam / "000000.json").write_text(json.dumps(img))
    (run / "temporal").mkdir()
    labels = {"c0": [[0, 0], [1, 1], [2, 2], [3, 3]], "c1": [[4, 0]]}
    points = [{"id": i, "xyz_mm": [0, 0, 0]} for i in range(4)]
    (run / "temporal" / "000000.json").write_text(json.dumps({"labels": labels, "points": points}))
    c = labelbench.unlabeled(cap, run)
    assert c["visible"] == 18
    assert c["labeled"] == 4  # c0's AB
    assert c["not_detected"] == 2  # id 7 in c1, id 8 in c0
    assert c["labeled_as_another"] == 1  # id 4 in c1
    assert c["point"] == 4  # AB in c1
    assert c["whole_square"] == 4 + 2  # CD in c0, ids 5 and 6 in c1: c0's unsure read of CD is right
    assert c["unsure_right"] == 6 and c["no_valid_quad"] == 0
    assert c["no_whole_square"] == 1  # id 8 in c1
    assert sum(c[k] for k in labelbench.UNLABELED) == c["visible"]
    # by square size: AB and CD have 20 px sides; id 8, and CD's corners in c1 (where it is not in the truth), none
    by = c["by_size"]
    assert set(by) == {"20-25", "-"}
    assert sum(by["20-25"].values()) == 8 + 4 and by["20-25"]["labeled"] == 4 and by["20-25"]["point"] == 4
    assert sum(by["-"].values()) == 6 and by["-"]["no_whole_square"] == 1
    two = labelbench.add_unlabeled(labelbench.add_unlabeled(None, c), c)
    assert two["visible"] == 36 and two["by_size"]["20-25"]["labeled"] == 8 and c["by_size"]["20-25"]["labeled"] == 4
    table = labelbench.format_unlabeled(two)
    assert "20-25" in table and "by the longest side" in table
    # other bands (--size-bands): the same corners, split at 18 and 21 px
    bands = labelbench.parse_size_bands("0,18,21")
    fine = labelbench.unlabeled(cap, run, bands=bands)
    assert set(fine["by_size"]) == {"18-21", "-"} and fine["by_size"]["18-21"] == by["20-25"]
    assert "18-21" in labelbench.format_unlabeled(fine, bands)
    assert labelbench.size_band_names(bands) == ("0-18", "18-21", ">= 21")
    for bad in ("", "0", "5,10", "0,20,20", "0,x", "0,nan"):
        with pytest.raises(ValueError, match="--size-bands"):
            labelbench.parse_size_bands(bad)


def test_a_run_made_with_another_config_is_redone(tmp_path):
    """Resuming reuses a capture's scored run only when the run was made with the config asked for now."""
    import os

    import yaml

    root = os.path.join(os.path.dirname(__file__), "..", "..")
    base = os.path.join(root, "configs", "classic-shitomasi.yaml")
    other = tmp_path / "other.yaml"
    cfg = yaml.safe_load(open(base))
    cfg["labeling"] = dict(cfg.get("labeling") or {}, max_skew=0.3)
    other.write_text(yaml.safe_dump(cfg))
    out = tmp_path / "lb"
    kw = {"captures": 1, "frames": 1, "progress": False}
    first = labelbench.run(out, config=base, **kw)
    res, summary = out / "cap-5001" / "eval.json", out / "cap-5001" / "run" / "summary.json"
    made = json.loads(summary.read_text())["config_hash"]
    stamp = res.stat().st_mtime_ns
    again = labelbench.run(out, config=base, **kw)
    assert res.stat().st_mtime_ns == stamp, "the same config reuses the scored run"
    assert again["total"] == first["total"]
    labelbench.run(out, config=other, **kw)
    assert res.stat().st_mtime_ns != stamp, "another config runs the capture again"
    assert json.loads(summary.read_text())["config_hash"] not in (None, made)
