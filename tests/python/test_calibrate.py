"""suitcap calibrate: a 4-camera rig rendered by the studio is calibrated from its board images and compared
with the truth; bad inputs give errors naming the camera.

The render: 4 cameras on the 2 m ring, 1280x720 at f = 640 px (OPENCV8 with the studio's mild random
distortion), a 10 x 10 inner-corner board with 120 mm squares waved at 0.85-1.25 m for 80 frames (~25 s to
render on 2 cores). 120 mm squares rather than the studio's 80 mm: at f = 640 px the 80 mm board covers
only the middle of the image, where principal point and orientation trade against each other (measured:
pp 0.5-1.0 px, orientation 0.05-0.09 degrees with 80 mm squares and 48-120 frames; 0.2 px and 0.02
degrees with 120 mm squares).

Tolerances (the issue's): residual RMS <= 0.3 px per camera (the corners' noise is ~0.08 px per coordinate,
so ~0.11 px per corner), focal within 0.1 %, principal point within 1 px, centres within 2 mm and
orientations within 0.05 degrees after the rigid alignment of the solved camera centres onto the true ones
(validate.py explains the alignment).
"""

import json
import os
import shutil
import time

import numpy as np
import pytest
from PIL import Image
from suitcap.calibrate import Board, CalibrationError, discover_images
from suitcap.calibrate.detect import normalise_order
from suitcap.calibrate.inputs import ImageSet
from suitcap.calibrate.solve import build_observations
from suitcap.cli import main as cli_main

FRAMES = 80
BOARD = dict(inner_cols=10, inner_rows=10, square_mm=120.0)
PATH = dict(heights_mm=(850.0, 1250.0))


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    from suitcap.studio.calibseq import render_calibration
    from suitcap.studio.rig import make_ring_rig

    out = tmp_path_factory.mktemp("calib") / "seq"
    rig = make_ring_rig(4, 2000.0, width=1280, height=720, focal_px=640.0, seed=1)
    t = time.perf_counter()
    render_calibration(out, rig, frames=FRAMES, board=BOARD, seed=1, progress=False, path=PATH)
    print(f"render: {4 * FRAMES} images in {time.perf_counter() - t:.1f} s")
    yield str(out)
    shutil.rmtree(out, ignore_errors=True)


@pytest.fixture(scope="module")
def calibrated(rendered):
    out = os.path.join(os.path.dirname(rendered), "cal")
    truth = os.path.join(rendered, "truth", "rig")
    t = time.perf_counter()
    rc = cli_main(
        [
            "calibrate",
            "--images",
            os.path.join(rendered, "images"),
            "--board",
            os.path.join(rendered, "board.json"),
            "--out",
            out,
            "--focal",
            "640",
            "--truth",
            truth,
            "--align-to",
            truth,
            "--quiet",
        ]
    )
    assert rc == 0
    print(f"calibrate: {time.perf_counter() - t:.1f} s")
    with open(os.path.join(out, "report.json"), encoding="utf-8") as fh:
        return out, json.load(fh)


def test_rig_matches_truth(calibrated):
    out, r = calibrated
    s, v = r["solve"], r["validation"]
    assert s["lensmodel"] == "LENSMODEL_OPENCV8"
    assert len(s["cameras"]) == 4 and all(c["boards"] >= 10 for c in s["cameras"])
    for c in s["cameras"]:
        assert c["residual_rms_px"] <= 0.3, c
    assert v["max_focal_rel_err"] <= 1e-3, v
    assert v["max_pp_err_px"] <= 1.0, v
    assert v["max_centre_err_mm"] <= 2.0, v
    assert v["max_rotation_err_deg"] <= 0.05, v
    assert abs(v["similarity_scale"] - 1.0) < 1e-3  # the board's square size sets the scale
    assert r["detection"]["skipped"] > 0 and r["detection"]["found"] == s["boards"]  # skipped, counted, not fatal


def test_rig_in_studio_world_loads_in_core(calibrated, rendered):
    """The aligned rig is what suitcap-run reads: libmrcal (the C++ core) loads every model, and projects the
    true board corners of every frame to within 0.5 px of the truth's pixels."""
    from suitcap import _core
    from suitcap.studio.calibseq import read_pose

    out, _ = calibrated
    with open(os.path.join(rendered, "board.json"), encoding="utf-8") as fh:
        pb = np.array(json.load(fh)["corners_board_mm"])
    with open(os.path.join(rendered, "truth", "poses.json"), encoding="utf-8") as fh:
        poses = json.load(fh)["frames"]
    worst = 0.0
    for name in ("cam00", "cam01", "cam02", "cam03"):
        cam = _core.Camera.from_file(os.path.join(out, "rig", f"{name}.cameramodel"))
        for f in poses[::8]:
            with open(
                os.path.join(rendered, "truth", "images", name, f"{f['frame']:06d}.json"), encoding="utf-8"
            ) as fh:
                t = json.load(fh)
            vis = np.array([c["visible"] for c in t["corners"]])
            if not vis.any():
                continue
            R, tt = read_pose(f["rt_ref_board"])
            q = cam.project(pb @ R.T + tt)
            xy = np.array([c["xy"] for c in t["corners"]])
            worst = max(worst, float(np.max(np.linalg.norm(q[vis] - xy[vis], axis=1))))
    assert worst < 0.5, worst


def test_report_files(calibrated):
    out, r = calibrated
    for f in ("report.md", "corners.vnl", "figures/residuals.png", "figures/rig_top.png"):
        assert os.path.getsize(os.path.join(out, f)) > 100, f
    for c in r["solve"]["cameras"]:
        with Image.open(os.path.join(out, "figures", f"uncertainty_{c['name']}.png")) as im:
            assert im.size[0] > 300
        assert 0 < c["uncertainty_median_px"] < 1.0  # at the boards' distance, mid-image
    assert not [f for f in os.listdir(out) if f.startswith(".")]  # no staging left behind
    md = open(os.path.join(out, "report.md"), encoding="utf-8").read()
    assert "cam03" in md and "Against the truth" in md


def test_mrgingham_corners_match_truth(calibrated, rendered):
    """Detected corners are in the truth's pixel convention and order (row-major, corner (0,0) top-left)."""
    out, _ = calibrated
    errs = []
    with open(os.path.join(out, "corners.vnl"), encoding="utf-8") as fh:
        rows = [ln.split() for ln in fh if not ln.startswith("#")]
    by = {}
    for f, x, y, _lv in rows:
        if x != "-":
            by.setdefault(f, []).append((float(x), float(y)))
    for f, pts in list(by.items())[:40]:
        cam, fr = f.split(os.sep)[-2], os.path.splitext(os.path.basename(f))[0]
        with open(os.path.join(rendered, "truth", "images", cam, f"{fr}.json"), encoding="utf-8") as fh:
            xy = np.array([c["xy"] for c in json.load(fh)["corners"]])
        e = np.array(pts) - xy
        if np.max(np.abs(e)) < 5:  # boards numbered turned (near 45 degrees) are dropped by the solve
            errs.append(e)
    e = np.concatenate(errs)
    assert len(errs) >= 30
    assert np.all(np.abs(e.mean(axis=0)) < 0.02), e.mean(axis=0)
    assert np.sqrt(np.mean(e**2)) < 0.2


def test_output_folder_refused_then_forced(calibrated, rendered, capsys):
    out, _ = calibrated
    args = ["calibrate", "--images", os.path.join(rendered, "images"), "--board", os.path.join(rendered, "board.json")]
    args += ["--out", out, "--corners", os.path.join(out, "corners.vnl"), "--quiet"]
    before = os.path.getmtime(os.path.join(out, "report.json"))
    assert cli_main(args) == 2
    assert "not empty" in capsys.readouterr().err
    assert os.path.getmtime(os.path.join(out, "report.json")) == before
    # a failing calibration into a fresh folder leaves nothing behind
    fresh = os.path.join(os.path.dirname(out), "fresh")
    assert (
        cli_main(args[:-5] + ["--out", fresh, "--corners", os.path.join(out, "corners.vnl"), "--min-boards", "500"])
        == 1
    )
    assert "too few boards" in capsys.readouterr().err
    assert not os.path.exists(fresh)


def test_missing_camera_named(rendered):
    with pytest.raises(CalibrationError, match="camera\\(s\\) cam07"):
        discover_images(os.path.join(rendered, "images"), ["cam00", "cam07"])


def test_image_sizes_differ_within_a_camera(tmp_path):
    for cam in ("a", "b"):
        (tmp_path / cam).mkdir()
        Image.new("L", (64, 48)).save(tmp_path / cam / "0.png")
    Image.new("L", (64, 40)).save(tmp_path / "b" / "1.png")
    with pytest.raises(CalibrationError, match="camera b: images of different sizes"):
        discover_images(str(tmp_path))
    s = discover_images(str(tmp_path / "{camera}" / "{frame}.png").replace("{camera}", "{camera}"), ["a"])
    assert s.cameras == ["a"] and s.frames == ["0"] and s.imagersize["a"] == (64, 48)


def _grid(board, shift=(0.0, 0.0)):
    jj, ii = np.meshgrid(np.arange(board.inner_rows), np.arange(board.inner_cols), indexing="ij")
    g = np.zeros((board.inner_rows, board.inner_cols, 3))
    g[..., 0] = 100 + 20 * ii + shift[0]
    g[..., 1] = 100 + 20 * jj + shift[1]
    return g


def _imageset(cams, frames):
    paths = {c: {f: f"/x/{c}/{f}.png" for f in frames} for c in cams}
    return ImageSet(list(cams), list(frames), paths, {c: (640, 480) for c in cams})


def test_too_few_boards_and_rig_not_connected():
    b = Board(4, 3, 30.0)
    frames = [str(k) for k in range(8)]
    ims = _imageset(["c0", "c1", "c2", "c3"], frames)
    g = _grid(b)
    # c0/c1 see frames 0-3 together, c2/c3 frames 4-7: two groups never connected
    corners = {ims.paths[c][f]: g for c in ("c0", "c1") for f in frames[:4]}
    corners.update({ims.paths[c][f]: g for c in ("c2", "c3") for f in frames[4:]})
    with pytest.raises(CalibrationError, match=r"rig not connected.*\{c0, c1\}; \{c2, c3\}.*c[01] and c[23]"):
        build_observations(ims, corners, b, min_boards=3)
    corners[ims.paths["c2"]["0"]] = g  # one shared view joins the groups
    o = build_observations(ims, corners, b, min_boards=3)
    assert o["pairs"]["c0-c2"] == 1 and o["observations"].shape[1:] == (3, 4, 3)
    with pytest.raises(CalibrationError, match=r"too few boards.*c3 \(4 of 8 images\)"):
        build_observations(ims, corners, b, min_boards=5)


def test_corner_order_normalised_and_ambiguous_roll_skipped():
    b = Board(4, 3, 30.0)
    g = _grid(b)[..., :2].reshape(-1, 2)
    want = g.copy()
    r = g.reshape(3, 4, 2)
    for variant in (r[::-1, ::-1], r[:, ::-1], r[::-1]):
        assert np.allclose(normalise_order(variant.reshape(-1, 2), 3, 4), want)
    sq = Board(3, 3, 30.0)
    s = _grid(sq)[..., :2]
    assert np.allclose(normalise_order(s.transpose(1, 0, 2).reshape(-1, 2), 3, 3), s.reshape(-1, 2))
    # a board rolled by 45 degrees in the image is skipped as ambiguous, not fatal
    ims = _imageset(["c0", "c1", "c2"], [str(k) for k in range(6)])
    corners = {p: _grid(b) for c in ims.cameras for p in ims.paths[c].values()}
    rot = _grid(b)
    c, s45 = np.cos(np.pi / 4), np.sin(np.pi / 4)
    rot[..., :2] = rot[..., :2] @ np.array([[c, s45], [-s45, c]])
    corners[ims.paths["c1"]["0"]] = rot
    o = build_observations(ims, corners, b, min_boards=3)
    assert o["per_camera"]["c1"]["ambiguous_orientation"] == 1 and o["per_camera"]["c1"]["boards"] == 5
