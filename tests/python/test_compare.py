"""suitcap compare (paper Tables 6 and 7 + end-to-end labels) on a freshly rendered tiny studio scene,
and the 2D-stage benchmark's patch-scene path."""

import json
import os

import pytest
from suitcap import compare

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..")
BASE = os.path.join(ROOT, "configs", "cnn.yaml")


def _installed(stage, name):
    return name in compare.available_plugins().get(stage, [])


HAVE_CNN = _installed("corner_detector", "cnn")
DETECTORS = ["harris", "shitomasi"] + (["cnn"] if HAVE_CNN else [])


@pytest.fixture(scope="module")
def capture(tmp_path_factory):
    """One 640x480 image: new actor seed, yoga, held-out glyph styles (no model trained on it)."""
    from suitcap.studio.studio import generate

    out = tmp_path_factory.mktemp("compare") / "cap"
    generate(out, "tiny", 5101, {"frames": 1, "keep_cameras": 1, "motion": "yoga", "styles": "heldout"}, progress=False)
    return out


@pytest.fixture(scope="module")
def result(capture, tmp_path_factory):
    out = tmp_path_factory.mktemp("compare") / "out"
    argv = ["--captures", str(capture), "--out", str(out), "--base-config", BASE, "--quiet"]
    argv += ["--detectors", ",".join(DETECTORS), "--classifiers", "tesseract", "--pipelines", "shitomasi+tesseract"]
    assert compare.main(argv) == 0
    return out, json.loads((out / "compare.json").read_text())


def _truth(capture):
    return json.loads((capture / "truth" / "images" / "cam00" / "000000.json").read_text())


def test_outputs_exist(result):
    out, r = result
    assert r["format"] == "suitcap.compare" and r["images"] == 1
    md = (out / "compare.md").read_text()
    assert "Table 6" in md and "Table 7" in md and "End-to-end" in md
    assert sorted(os.listdir(out)) == ["compare.json", "compare.md"]  # atomic writes leave no temp files
    assert set(r["corners"]) == set(DETECTORS)


def test_corner_table_is_consistent_with_the_truth(result, capture):
    _, r = result
    n_vis = sum(1 for c in _truth(capture)["corners"] if c["state"] == "visible")
    for d, c in r["corners"].items():
        assert c["tp"] + c["fn"] == n_vis, d
        assert c["tp"] + c["fp"] + c["ignored"] + c["ignored_ambiguous"] == c["detections"], d
        assert c["recall"] == pytest.approx(c["tp"] / n_vis)
        assert c["loc_err_px"]["n"] == c["tp"] and c["loc_err_px"]["max"] <= 1.5
        assert c["per_capture"]["cap"]["tp"] == c["tp"]  # one capture: its row is the total


def test_classifier_table_is_consistent(result, capture):
    _, r = result
    t = r["classifiers"]["per_classifier"]["tesseract"]
    assert t["correct"] + t["wrong"] + t["rejected"] == t["valid"]
    assert t["wrong"] == t["wrong_code"] + t["wrong_orientation"]
    assert t["valid"] + t["invalid"] + t["ignored"] == t["candidates"]
    assert t["correct"] + t["wrong"] + t["false_accepts"] + t["accepted_ignored"] == t["accepted"]
    assert t["accuracy"] == pytest.approx(t["correct"] / t["valid"])
    # each visible code square is at most one valid candidate (a candidate is a set of 4 corners, NMS'd)
    n_sq = sum(1 for s in _truth(capture)["squares"] if s["state"] == "visible" and s.get("code"))
    assert 0 < t["valid"] <= n_sq
    # measured on this scene: 147 candidates, ~100 valid; Tesseract reads few held-out styles (paper: 19-62 %)
    assert t["candidates"] > 50 and t["valid"] > 30


def test_end_to_end_labels_are_consistent(result, capture):
    _, r = result
    p = r["pipelines"]["shitomasi+tesseract"]
    assert p["labels_correct"] + p["labels_wrong"] + p["labels_ambiguous_correct"] == p["labels"]
    assert p["labeled_ids"] <= p["labels_correct"] and p["labeled_ids"] <= p["visible"]
    assert p["labeled_fraction"] == pytest.approx(p["labeled_ids"] / p["visible"])
    # the pipeline's detector is the Table 6 shitomasi run (same config block, same image)
    assert p["corners"]["tp"] == r["corners"]["shitomasi"]["tp"]
    assert set(p["timings_ms_mean"]) == {"corners", "quads", "classify", "label"}


@pytest.mark.skipif(not HAVE_CNN, reason="the cnn corner plugin is not installed")
def test_cnn_detector_against_harris(result):
    # Measured on this scene (seed 5101, 126 visible corners): cnn recall 0.976 / precision 0.78,
    # harris 0.992 / 0.31 (seed 5102: 0.992 / 0.76 vs 0.983 / 0.29). The recalls differ by 1-2
    # corners either way, so only precision is asserted as a comparison (with a 1.5x margin);
    # recall only against a floor.
    _, r = result
    cnn, harris = r["corners"]["cnn"], r["corners"]["harris"]
    assert cnn["precision"] > 1.5 * harris["precision"]
    assert cnn["recall"] >= 0.95 and harris["recall"] >= 0.95
    assert cnn["loc_err_px"]["mean"] < 0.3


def test_unknown_detector_is_a_clean_error(capture, tmp_path, capsys):
    rc = compare.main(
        ["--captures", str(capture), "--out", str(tmp_path / "x"), "--base-config", BASE, "--detectors", "nosuchdet"]
    )
    err = capsys.readouterr().err
    assert rc == 2
    assert "--detectors" in err and "nosuchdet" in err and "harris" in err  # names the option, plugin, choices
    assert not (tmp_path / "x").exists()


def test_bad_inputs_exit_2(capture, tmp_path, capsys):
    base = ["--out", str(tmp_path / "o"), "--base-config", BASE, "--quiet"]
    assert compare.main(["--captures", str(tmp_path / "missing"), *base]) == 2
    assert "missing" in capsys.readouterr().err
    assert compare.main(["--captures", str(capture), *base, "--classifiers", "nosuchcls"]) == 2
    assert "nosuchcls" in capsys.readouterr().err
    assert compare.main(["--captures", str(capture), *base, "--pipelines", "shitomasi"]) == 2
    assert "DETECTOR+CLASSIFIER" in capsys.readouterr().err
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "keep.txt").write_text("x")
    assert compare.main(["--captures", str(capture), "--out", str(tmp_path / "full"), "--base-config", BASE]) == 2
    assert "--force" in capsys.readouterr().err


def test_bench_patch_scene_runs(tmp_path):
    from suitcap import bench

    js = tmp_path / "bench.json"
    argv = ["--scene", "patch", "--width", "640", "--height", "480", "--repeats", "1", "--threads", "1"]
    assert bench.main([*argv, "--base-config", BASE, "--json", str(js)]) == 0
    r = json.loads(js.read_text())
    assert r["scene"] == "patch" and r["image"] == [640, 480]
    names = {(v["kind"], v["name"]) for v in r["variants"]}
    assert ("detector", "shitomasi") in names and ("pipeline", "shitomasi+tesseract") in names
    st = next(v for v in r["variants"] if v["name"] == "shitomasi+tesseract")
    assert st["candidates"] > 0 and st["labels"] >= st["labels_wrong"]
    assert 0 < st["memory"]["over_base_mb"] < st["memory"]["peak_rss_mb"]
