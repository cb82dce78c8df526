"""End to end: the studio renders a capture, ``suitcap-run`` (the real binary
with the real plugins: OpenCV corners, libtesseract, Ceres) processes it, and
``suitcap eval`` scores it against the exact truth.

Bounds come from measured runs (docs/results.md): the Shi-Tomasi config labels
~87% of the corners seen by >= 2 cameras with 0 wrong 3D labels and a median
3D error of ~0.3 mm. The issue asks >= 80% and 0 wrong.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import suitcap
from suitcap.eval import evaluate
from suitcap.synth.patch import generate

ROOT = Path(__file__).resolve().parents[2]
CONFIGS = ROOT / "configs"


def suitcap_run(*args, check=True):
    exe = shutil.which("suitcap-run") or suitcap.suitcap_run_binary()
    proc = subprocess.run([exe, *map(str, args)], capture_output=True, text=True)
    if check and proc.returncode != 0:
        raise AssertionError(f"suitcap-run failed ({proc.returncode}):\n{proc.stderr}")
    return proc


def run_capture(cap: Path, out: Path, *extra, config="classic-shitomasi.yaml", check=True):
    ext = json.loads((cap / "capture.json").read_text())["image_pattern"]
    return suitcap_run(
        "--config",
        CONFIGS / config,
        "--rig",
        cap / "rig",
        "--suit",
        cap / "suit.json",
        "--images",
        cap / ext,
        "--out",
        out,
        "--quiet",
        *extra,
        check=check,
    )


@pytest.fixture(scope="module")
def capture(tmp_path_factory):
    out = tmp_path_factory.mktemp("e2e") / "capture"
    generate(out, seed=0, progress=False)  # the embedded default (scripts/demo)
    return out


def assert_good_run(cap, out, min_coverage=0.80, median_mm=0.6, p95_mm=2.0):
    ev = evaluate(str(cap), str(out))
    p = ev["points3d"]
    assert p["wrong"] == 0, ev["points3d"]
    assert p["unknown_id"] == 0
    assert p["coverage_2plus"] >= min_coverage, p
    assert p["err_mm"]["median"] < median_mm, p["err_mm"]
    assert p["err_mm"]["p95"] < p95_mm, p["err_mm"]
    return ev


def test_list_plugins_shows_the_classic_stages():
    out = suitcap_run("--list-plugins").stdout
    for name in ["harris", "shitomasi", "tesseract", "ransac", "dlt", "none"]:
        assert f"  {name} " in out, out
    for stage in ["corner_detector:", "quad_classifier:", "triangulator:", "inpainter:"]:
        assert stage in out


@pytest.mark.parametrize("detector", ["shitomasi", "harris"])
def test_classic_pipeline_on_default_capture(capture, tmp_path, detector):
    # Comparing detectors = changing one config line (here through --set).
    out = tmp_path / "run"
    run_capture(capture, out, "--set", f"corner_detector.plugin={detector}")
    summary = json.loads((out / "summary.json").read_text())
    assert summary["plugins"]["corner_detector"] == detector
    assert summary["images"] == 12 and summary["frames"] == 3
    ev = assert_good_run(capture, out)
    assert ev["corners"]["recall"] >= 0.99
    # Overlays of the first frame are written for a person to look at.
    assert (out / "overlays" / "cam00" / "000000.png").stat().st_size > 10_000


def test_c3d_holds_the_frame_points(capture, tmp_path):
    import ezc3d

    out = tmp_path / "run"
    run_capture(capture, out, "--set", "run.overlays=none")
    c = ezc3d.c3d(str(out / "trajectories.c3d"))
    labels = c["parameters"]["POINT"]["LABELS"]["value"]
    suit = json.loads((capture / "suit.json").read_text())
    assert labels == [f"C{i:04d}" for i in range(suit["num_corners"])]
    assert c["parameters"]["POINT"]["RATE"]["value"][0] == 30
    pts = c["data"]["points"]  # 4 x N x frames
    for f in range(3):
        frame = json.loads((out / "frames" / f"{f:06d}.json").read_text())
        seen = set()
        for p in frame["points"]:
            np.testing.assert_allclose(pts[:3, p["id"], f], p["xyz_mm"], atol=1e-3)
            seen.add(p["id"])
        missing = [i for i in range(suit["num_corners"]) if i not in seen]
        assert np.isnan(pts[0, missing, f]).all()


@pytest.mark.parametrize(
    "fmt,bayer",
    [("png16", "none"), ("tiff", "none"), ("pgm", "none"), ("png8", "RGGB"), ("png8", "GBRG")],
)
def test_image_formats_and_bayer_raw(tmp_path, fmt, bayer):
    cap = tmp_path / "cap"
    generate(cap, seed=3, cameras=3, frames=1, format=fmt, bayer=bayer, progress=False)
    out = tmp_path / "run"
    run_capture(cap, out, "--set", f"image.bayer={bayer}", "--set", "run.overlays=none")
    # Bayer demosaicing costs some sharpness: a looser coverage bound.
    assert_good_run(cap, out, min_coverage=0.70 if bayer != "none" else 0.80, p95_mm=3.0)


def test_bayer_pattern_must_match(tmp_path):
    # A raw frame read as the wrong mosaic still decodes, but colour-mixed
    # checkerboards lose contrast; a colour image given as raw is refused.
    cap = tmp_path / "cap"
    generate(cap, seed=4, cameras=2, frames=1, progress=False)
    img = cap / "images" / "cam00" / "000000.png"
    import cv2

    grey = cv2.imread(str(img), cv2.IMREAD_GRAYSCALE)
    cv2.imwrite(str(img), cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR))
    proc = run_capture(cap, tmp_path / "run", "--set", "image.bayer=RGGB", check=False)
    assert proc.returncode == 1
    assert "cam00/000000.png: image.bayer: Bayer demosaic requested but the image has 3 channels" in proc.stderr


def test_resume_and_no_silent_clobbering(capture, tmp_path):
    out = tmp_path / "run"
    run_capture(capture, out, "--set", "run.overlays=none")
    first = (out / "frames" / "000001.json").read_text()
    proc = run_capture(capture, out, check=False)
    assert proc.returncode == 1 and "--resume" in proc.stderr
    assert (out / "frames" / "000001.json").read_text() == first
    proc = run_capture(capture, out, "--resume", "--set", "run.overlays=none")
    assert "12 images (12 reused)" in proc.stdout
    assert json.loads((out / "frames" / "000001.json").read_text())["points"] == json.loads(first)["points"]


@pytest.fixture()
def small_capture(tmp_path):
    cap = tmp_path / "cap"
    generate(cap, seed=5, cameras=2, frames=1, progress=False)
    return cap


def _fails(proc, *needles):
    assert proc.returncode == 1, (proc.returncode, proc.stderr)
    for n in needles:
        assert n in proc.stderr, proc.stderr


def test_bad_config_names_file_block_and_key(small_capture, tmp_path):
    cfg = tmp_path / "bad.yaml"
    cfg.write_text((CONFIGS / "classic-shitomasi.yaml").read_text().replace("plugin: shitomasi", "plugin: sift"))
    out = tmp_path / "o1"
    # An absolute config path replaces the configs/ folder in run_capture.
    proc = run_capture(small_capture, out, config=cfg, check=False)
    _fails(
        proc, "bad.yaml: corner_detector: no corner_detector plugin named 'sift'", "available: ", "harris, shitomasi"
    )
    assert not out.exists()
    _fails(
        run_capture(small_capture, tmp_path / "o2", "--set", "quad_classifier.min_confidence=high", check=False),
        "quad_classifier: plugin 'tesseract' (quad_classifier): option 'min_confidence': expected a finite number",
    )
    _fails(
        run_capture(small_capture, tmp_path / "o3", "--set", "candidate_quads.max_edge=3", check=False),
        "candidate_quads: option 'max_edge': unknown option",
    )
    cfg.write_text("corner_detector: [oops\n")
    proc = run_capture(small_capture, tmp_path / "o4", config=cfg, check=False)
    _fails(proc, "bad.yaml: malformed YAML")


def test_bad_capture_files_name_the_file(small_capture, tmp_path):
    cam = small_capture / "rig" / "cam01.cameramodel"
    text = cam.read_text()
    cam.write_text(text.replace("'intrinsics': [", "'intrinsics': [ nan,", 1).replace("nan, ", "nan, ", 1))
    _fails(run_capture(small_capture, tmp_path / "o1", check=False), "cam01.cameramodel")
    cam.write_text(text)
    (small_capture / "suit.json").write_text('{"format": "suitcap.suit", "version": 1}')
    _fails(run_capture(small_capture, tmp_path / "o2", check=False), "suit.json: alphabet: missing field")
    _fails(
        suitcap_run(
            "--config",
            CONFIGS / "classic-shitomasi.yaml",
            "--rig",
            tmp_path / "norig",
            "--suit",
            small_capture / "suit.json",
            "--images",
            "a/{camera}/{frame}.png",
            "--out",
            tmp_path / "o3",
            check=False,
        ),
        "norig: rig directory not found",
    )


def test_corrupt_image_leaves_no_complete_looking_run(small_capture, tmp_path):
    (small_capture / "images" / "cam01" / "000000.png").write_bytes(b"\x89PNG\r\n\x1a\n garbage")
    out = tmp_path / "run"
    _fails(run_capture(small_capture, out, check=False), "cam01/000000.png: cannot decode image")
    assert not (out / "summary.json").exists()
    assert not list(out.rglob("*.tmp.*"))


def test_usage_errors_exit_2(tmp_path):
    assert suitcap_run("--config", "x.yaml", check=False).returncode == 2
    assert suitcap_run("--bogus-flag", check=False).returncode == 2


def test_python_core_matches_the_files(capture):
    core = suitcap.core()
    from suitcap.synth import cameramodel

    cam = core.Camera.from_file(str(capture / "rig" / "cam02.cameramodel"))
    truth = json.loads((capture / "truth" / "frames" / "000000.json").read_text())
    xyz = np.array([c["xyz_mm"] for c in truth["corners"]])
    img_truth = json.loads((capture / "truth" / "images" / "cam02" / "000000.json").read_text())
    expected = np.array([c["xy"] for c in img_truth["corners"]])
    # libmrcal (C++) vs the studio's numpy projection: same convention.
    np.testing.assert_allclose(cam.project(xyz), expected, atol=1e-6)
    # The centre and the rays come back as numpy vectors: each pixel's ray from the centre passes its point.
    centre = np.asarray(cam.center_in_world())
    rot = cv2.Rodrigues(np.array(cam.rt_cam_from_world[:3]))[0]
    k = int(np.argmax(np.isfinite(expected).all(1)))
    ray = rot.T @ np.asarray(cam.unproject(*expected[k]))
    to_point = xyz[k] - centre
    np.testing.assert_allclose(ray / np.linalg.norm(ray), to_point / np.linalg.norm(to_point), atol=1e-6)
    assert cameramodel is not None
    suit = core.Suit.from_file(str(capture / "suit.json"))
    sj = json.loads((capture / "suit.json").read_text())
    for c in sj["codes"][:10]:
        assert [suit.label(c["code"], i) for i in range(4)] == c["corners"]
    with pytest.raises(core.Error, match="corner index"):
        suit.label(sj["codes"][0]["code"], 4)


def test_python_pipeline_processes_an_image(capture):
    core = suitcap.core()
    import cv2

    p = core.Pipeline(str(CONFIGS / "classic-shitomasi.yaml"), plugin_path=suitcap.plugin_dirs())
    suit = core.Suit.from_file(str(capture / "suit.json"))
    img = cv2.imread(str(capture / "images" / "cam00" / "000000.png"), cv2.IMREAD_GRAYSCALE)
    r = p.process_image(img, suit)
    assert r["corners"].shape[1] == 3 and len(r["corners"]) > 100
    truth = {c["id"]: c["xy"] for c in json.loads((capture / "truth/images/cam00/000000.json").read_text())["corners"]}
    assert len(r["labels"]) > 60
    for det, cid in r["labels"]:
        assert np.hypot(*(r["corners"][det, :2] - truth[cid])) < 1.5
    # The per-frame stage from Python: truth observations of all cameras.
    rig = sorted(p.name[: -len(".cameramodel")] for p in (capture / "rig").iterdir())
    obs = []
    for k, name in enumerate(rig):
        t = json.loads((capture / "truth/images" / name / "000000.json").read_text())
        obs += [(c["id"], k, c["xy"][0], c["xy"][1]) for c in t["corners"] if c["visible"]]
    pts = p.triangulate(str(capture / "rig"), obs)
    xyz = {c["id"]: c["xyz_mm"] for c in json.loads((capture / "truth/frames/000000.json").read_text())["corners"]}
    assert len(pts) > 100
    # Exact 2D truth: only the float rounding of the JSON remains.
    assert max(np.linalg.norm(np.subtract(q["xyz_mm"], xyz[q["id"]])) for q in pts) < 1e-3
    with pytest.raises(core.Error, match="2-D uint8"):
        p.process_image(np.zeros((4, 4, 3), np.uint8), suit)


if __name__ == "__main__":
    sys.exit(pytest.main([__file__, "-q"]))
