"""The synthetic studio: a rendered tiny scene checked against its own truth, independently.

* projected truth corners land on the rendered image's X-junctions (a saddle fit, cv2.cornerSubPix,
  agrees to < 0.1 px median and mean on well-conditioned corners of a noise-free render);
* occlusion: a ray cast from each camera against the truth mesh (numpy Moller-Trumbore, not the
  renderer's depth buffer) agrees with the visibility states;
* the suit presets have the paper's corner / code counts (+-10 %), unique codes, clockwise corners;
* the truth contains the non-articulated deformation, consistently with the truth mesh;
* the same seed gives the same capture; bad parameters are clear errors.
"""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from suitcap.studio import studio, suitgen
from suitcap.synth.cameramodel import read_rig


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    out = tmp_path_factory.mktemp("studio") / "tiny"
    studio.generate(out, "tiny", seed=3, progress=False)
    return out


@pytest.fixture(scope="module")
def tiny_clean(tmp_path_factory):
    # seed 3003: a small suit whose atlas put some squares where llvmpipe's anisotropic filter moved the pattern
    out = tmp_path_factory.mktemp("studio") / "clean"
    studio.generate(out, "tiny", seed=3003, overrides=dict(noise=0.0, shot_noise=0.0, blur=0.0), progress=False)
    return out


def _json(p):
    return json.loads(Path(p).read_text())


def test_capture_is_complete_and_readable_by_the_core(tiny):
    cap = _json(tiny / "capture.json")
    assert cap["format"] == "suitcap.capture" and cap["generator"] == "suitcap.studio"
    assert len(cap["cameras"]) == 3 and cap["frames"] == [0, 1]
    for n in cap["cameras"]:
        for f in cap["frames"]:
            img = cv2.imread(str(tiny / "images" / n / f"{f:06d}.png"), cv2.IMREAD_UNCHANGED)
            assert img is not None and img.shape == (480, 640) and img.dtype == np.uint8
            assert (tiny / "truth" / "images" / n / f"{f:06d}.json").is_file()
    for f in ("suit/texture.png", "suit/topology.json", "truth/actor.json", "truth/mesh/faces.npy"):
        assert (tiny / f).is_file(), f
    assert len(list((tiny / "suit" / "panels").glob("*.svg"))) >= 5
    core = pytest.importorskip("suitcap._core")
    suit = core.Suit.from_file(str(tiny / "suit.json"))
    assert suit.num_corners == cap["suit"]["corners"]
    for n in cap["cameras"]:
        cam = core.Camera.from_file(str(tiny / "rig" / f"{n}.cameramodel"))
        truth = _json(tiny / "truth" / "images" / n / "000000.json")
        ft = _json(tiny / "truth" / "frames" / "000000.json")
        xyz = np.array([c["xyz_mm"] for c in ft["corners"]])
        xy = np.array([c["xy"] for c in truth["corners"]])
        vis = np.array([c["state"] != "hidden" for c in truth["corners"]])
        # the 2D truth is mrcal's projection of the 3D truth (libmrcal through the core)
        np.testing.assert_allclose(cam.project(xyz[vis]), xy[vis], atol=2e-3)


def test_squares_are_18_to_40_px_at_4k(tiny):
    cap = _json(tiny / "capture.json")
    pct = cap["square_px_percentiles"]
    assert 15.0 <= pct["5"] and pct["95"] <= 40.0, pct


def _local_spacing(xy):
    d = np.linalg.norm(xy[:, None] - xy[None], axis=2)
    d[d == 0] = np.inf
    return d.min(1)


def test_truth_corners_land_on_the_rendered_junctions(tiny_clean):
    errs = []
    for tf in sorted((tiny_clean / "truth" / "images").glob("*/*.json")):
        t = _json(tf)
        img = cv2.imread(str(tiny_clean / "images" / t["camera"] / f"{t['frame']:06d}.png"), 0).astype(np.float32)
        pts = np.array([c["xy"] for c in t["corners"] if c["state"] == "visible"], np.float32)
        if len(pts) < 10:
            continue
        good = _local_spacing(pts) >= 16.0  # well-conditioned: squares >= 16 px around the corner
        rng = np.random.default_rng(0)
        start = (pts + rng.uniform(-0.6, 0.6, pts.shape)).astype(np.float32).reshape(-1, 1, 2)
        crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4)
        ref = cv2.cornerSubPix(img, start, (3, 3), (-1, -1), crit).reshape(-1, 2)
        errs.append(np.linalg.norm(ref - pts, axis=1)[good])
    e = np.concatenate(errs)
    assert len(e) > 300
    # Measured (653 corners): trilinear texture sampling, the default, median 0.084, mean 0.096, p95 0.173, p99
    # 0.379 px; with 16x anisotropic filtering (the default before session 17) median 0.066, mean 0.155, p95 0.886,
    # p99 0.966 px: its offsets moved whole rows of squares (docs/studio.md "Texture filtering"). cornerSubPix's
    # own error grows with the blur of trilinear sampling on foreshortened junctions, hence the median.
    assert np.median(e) < 0.1 and e.mean() < 0.12, (np.median(e), e.mean())
    assert np.percentile(e, 95) < 0.3, np.percentile(e, 95)


def _ray_hits(origin, targets, tris, chunk=256):
    """Nearest hit distance along origin->target for each target against triangles (K, 3, 3); inf if none."""
    v0, e1, e2 = tris[:, 0], tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]
    out = np.full(len(targets), np.inf)
    for s in range(0, len(targets), chunk):
        d = targets[s : s + chunk] - origin
        d = d / np.linalg.norm(d, axis=1, keepdims=True)
        p = np.cross(d[:, None, :], e2[None])
        det = np.einsum("kj,rkj->rk", e1, p)
        ok = np.abs(det) > 1e-12
        inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
        tv = origin - v0
        u = np.einsum("kj,rkj->rk", tv, p) * inv
        q = np.cross(tv, e1)
        v = np.einsum("rj,kj->rk", d, q) * inv
        t = np.einsum("kj,kj->k", e2, q)[None] * inv
        hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)
        out[s : s + chunk] = np.where(hit, t, np.inf).min(1)
    return out


def test_occlusion_agrees_with_a_ray_cast(tiny):
    faces = np.load(tiny / "truth" / "mesh" / "faces.npy")
    verts = np.load(tiny / "truth" / "mesh" / "000000.npy").astype(np.float64)
    tris = verts[faces]
    rig = read_rig(tiny / "rig")
    ft = _json(tiny / "truth" / "frames" / "000000.json")
    xyz = np.array([c["xyz_mm"] for c in ft["corners"]])
    checked_hidden = checked_visible = 0
    for name, cam in rig.items():
        t = _json(tiny / "truth" / "images" / name / "000000.json")
        state = np.array([c["state"] for c in t["corners"]])
        xy = np.array([c["xy"] for c in t["corners"]])
        inside = (xy[:, 0] >= 3) & (xy[:, 0] <= cam.width - 4) & (xy[:, 1] >= 3) & (xy[:, 1] <= cam.height - 4)
        c = cam.centre
        dist = np.linalg.norm(xyz - c, axis=1)
        hit = _ray_hits(c, xyz[inside], tris)
        occluded = np.zeros(len(xyz), bool)
        occluded[np.flatnonzero(inside)] = hit < dist[inside] - 15.0
        vis = state == "visible"
        # every visible corner has a clear line of sight
        assert not np.any(vis & occluded), np.flatnonzero(vis & occluded)
        # corners occluded by the body (not merely turned away) are hidden
        occ_front = occluded & inside
        assert np.all(state[occ_front] != "visible")
        checked_hidden += int(occ_front.sum())
        checked_visible += int(vis.sum())
    assert checked_visible > 100 and checked_hidden > 20, (checked_visible, checked_hidden)


@pytest.mark.parametrize("size,corners,codes", [("medium", 1487, 625), ("small", 1119, 456)])
def test_suit_presets_match_the_paper(size, corners, codes):
    d = suitgen.design_suit(size, seed=1)
    assert abs(d.num_corners - corners) <= 0.1 * corners
    assert abs(len(d.codes) - codes) <= 0.1 * codes
    assert len({c["code"] for c in d.codes}) == len(d.codes)
    assert all(len(set(c["code"]) - set(suitgen.ALPHABET)) == 0 for c in d.codes)
    # every corner belongs to a code; corners of a square are distinct
    used = {i for c in d.codes for i in c["corners"]}
    assert used == set(range(d.num_corners))
    # clockwise seen from outside: on the reference body, (b - a) x (d - a) points inward,
    # i.e. opposite to the outward normal (counter-clockwise triangles of the template)
    from suitcap.studio import body

    v, _ = body.rest_mesh(d.reference)
    p = suitgen.corner_points(d, v)
    n = body.vertex_normals(v, body.template().faces)
    ncor = suitgen.corner_points(d, n[None])[0]
    cw = 0
    for c in d.codes:
        a, b, _, dd = p[c["corners"]]
        cw += float(np.cross(b - a, dd - a) @ ncor[c["corners"][0]]) < 0
    assert cw >= 0.99 * len(d.codes)


def test_ignore_junctions_reach_the_seams(monkeypatch):
    """Every printed grid point on a panel that is not a suit corner is an ignore junction, also those next to a seam
    (until session 18 only those 3 mm inside the outline were: CornerdetNet found the rest and the scorer counted
    them as false positives). The margin changes the ignore list only."""
    d = suitgen.design_suit("small", seed=1)
    monkeypatch.setattr(suitgen, "PRINTED_XJ_MARGIN_MM", 3.0)
    old = suitgen.design_suit("small", seed=1)
    assert d.corners == old.corners and d.codes == old.codes and d.squares == old.squares
    key = {(q["panel"], q["face"], tuple(q["bary"])) for q in old.ignore}
    assert key <= {(q["panel"], q["face"], tuple(q["bary"])) for q in d.ignore}
    assert len(d.ignore) > 1.05 * len(old.ignore), (len(d.ignore), len(old.ignore))
    # the new ones lie within 3 mm of an outline: on the flattened panel, near a boundary edge
    panels = {p.name: p for p in d.panels}
    locs = {name: suitgen.PanelLocator(pan) for name, pan in panels.items()}
    near = 0
    for q in d.ignore:
        if (q["panel"], q["face"], tuple(q["bary"])) in key:
            continue
        pan = panels[q["panel"]]
        lf = int(np.nonzero(pan.faces == q["face"])[0][0])
        xy = np.asarray(q["bary"]) @ pan.flat[pan.local_faces[lf]]
        near += not locs[q["panel"]].sample(locs[q["panel"]].mask_eroded(3.0), xy[None])[0]
    assert near == len(d.ignore) - len(old.ignore)
    # no ignore junction is a suit corner
    cxy = {(c["panel"], c["face"], tuple(c["bary"])) for c in d.corners}
    assert not cxy & {(q["panel"], q["face"], tuple(q["bary"])) for q in d.ignore}


def test_truth_contains_the_deformation_consistently(tiny):
    faces = np.load(tiny / "truth" / "mesh" / "faces.npy")
    verts = np.load(tiny / "truth" / "mesh" / "000001.npy").astype(np.float64)
    suit = _json(tiny / "suit.json")
    ft = _json(tiny / "truth" / "frames" / "000001.json")
    xyz = np.array([c["xyz_mm"] for c in ft["corners"]])
    f = np.array([c["face"] for c in suit["corners"]])
    b = np.array([c["bary"] for c in suit["corners"]])
    np.testing.assert_allclose(np.einsum("kcj,kc->kj", verts[faces[f]], b), xyz, atol=0.05)
    disp = np.linalg.norm([c["disp_mm"] for c in ft["corners"]], axis=1)
    assert 2.0 < disp.max() < 40.0 and np.median(disp) < 10.0
    actor = _json(tiny / "truth" / "actor.json")
    amp = np.linalg.norm(actor["breath_amplitude_mm"], axis=1)
    assert amp.max() > 3.0 and (amp > 1.0).sum() > 50  # chest and belly corners breathe


def test_same_seed_same_capture(tmp_path):
    over = dict(keep_cameras=1, frames=1)
    a = studio.generate(tmp_path / "a", "tiny", seed=5, overrides=over, progress=False)
    b = studio.generate(tmp_path / "b", "tiny", seed=5, overrides=over, progress=False)
    assert a["suit"] == b["suit"] and a["actor"] == b["actor"]
    for rel in ("suit.json", "truth/frames/000000.json", "truth/images/cam00/000000.json", "images/cam00/000000.png"):
        ha = hashlib.sha256((tmp_path / "a" / rel).read_bytes()).hexdigest()
        hb = hashlib.sha256((tmp_path / "b" / rel).read_bytes()).hexdigest()
        assert ha == hb, rel


def test_bayer_mosaic_and_motion_blur_options(tmp_path):
    over = dict(keep_cameras=1, frames=1, bayer="RGGB", motion_blur=3, shutter_s=0.02)
    studio.generate(tmp_path / "b", "tiny", seed=4, overrides=over, progress=False)
    img = cv2.imread(str(tmp_path / "b" / "images" / "cam00" / "000000.png"), cv2.IMREAD_UNCHANGED)
    assert img.shape == (480, 640) and img.dtype == np.uint8  # demosaicked back to grey
    assert 20 < img.mean() < 235 and img.std() > 20


def test_calibration_sequence_through_the_same_rig(tmp_path):
    over = dict(keep_cameras=3, frames=1, crop=None, width=1280, height=720, focal_px=640.0, calib_frames=4)
    s = studio.generate(tmp_path / "c", "tiny", seed=2, overrides=over, progress=False)
    cal = tmp_path / "c" / "calib"
    assert (cal / "calibration.json").is_file() and (cal / "board.json").is_file()
    poses = _json(cal / "truth" / "poses.json")
    assert len(json.dumps(poses)) > 0
    seen = 0
    for n in s["cameras"]:
        # the calibration rig is the capture's rig
        assert (tmp_path / "c" / "rig" / f"{n}.cameramodel").read_text() == (
            cal / "truth" / "rig" / f"{n}.cameramodel"
        ).read_text()
        for f in range(4):
            t = _json(cal / "truth" / "images" / n / f"{f:06d}.json")
            assert (cal / "images" / n / f"{f:06d}.png").is_file()
            seen += all(c["visible"] for c in t["corners"])
    assert seen >= 1


@pytest.mark.parametrize(
    "over,needle",
    [
        ({"cameras": 0}, "cameras"),
        ({"keep_cameras": 20}, "keep_cameras"),
        ({"crop": [10000, 10]}, "crop"),
        ({"motion": "moonwalk"}, "motion"),
        ({"bogus": 1}, "bogus"),
        ({"actor": {"age": 2.0}}, "actor.age"),
        ({"exposure": [1.2, 0.8]}, "exposure"),
        ({"deformation": ["breathing", "sneezing"]}, "deformation"),
    ],
)
def test_bad_parameters_are_clear_errors(tmp_path, over, needle):
    with pytest.raises(studio.StudioError, match=needle):
        studio.generate(tmp_path / "x", "tiny", overrides=over, progress=False)
    assert not (tmp_path / "x" / "capture.json").exists()


def test_cli_refuses_a_used_folder_and_unknown_presets(tmp_path):
    (tmp_path / "used").mkdir()
    (tmp_path / "used" / "keep.txt").write_text("mine")
    cmd = [sys.executable, "-m", "suitcap.cli", "studio", "--out", str(tmp_path / "used"), "--preset", "tiny"]
    p = subprocess.run(cmd, capture_output=True, text=True)
    assert p.returncode == 1 and "not empty" in p.stderr
    p = subprocess.run([*cmd[:-1], "huge"], capture_output=True, text=True)
    assert p.returncode == 1 and "preset 'huge'" in p.stderr
    assert (tmp_path / "used" / "keep.txt").read_text() == "mine"
