"""Tests for suitcap.synth (camera models + patch generator)."""

import json
import os
import subprocess
import textwrap

import cv2
import numpy as np
import pytest
from suitcap import cli
from suitcap.synth import patch as P
from suitcap.synth.cameramodel import (
    CameraModel,
    matrix_to_rodrigues,
    read_cameramodel,
    read_rig,
    rodrigues_to_matrix,
)

INTR = [1000.0, 1010.0, 639.5, 479.5, -0.04, 0.01, 0.001, -0.0008, 0.003, 0.01, -0.002, 0.001]
RT = [0.1, -0.2, 0.05, 10.0, -20.0, 1300.0]


def _load(p):
    with open(p) as f:
        return json.load(f)


def _tiny(tmp_path, name, **kw):
    out = tmp_path / name
    args = dict(seed=5, cameras=1, frames=1, width=640, height=480, progress=False)
    args.update(kw)
    P.generate(out, **args)
    return out


# --------------------------------------------------------------------------
# camera model
# --------------------------------------------------------------------------
def test_cameramodel_roundtrip_and_opencv(tmp_path):
    m = CameraModel("LENSMODEL_OPENCV8", INTR, RT, (1280, 960))
    path = tmp_path / "c.cameramodel"
    m.write(path)
    m2 = read_cameramodel(path)
    assert m2.name == "c" and m2.lensmodel == "LENSMODEL_OPENCV8"
    assert np.array_equal(m2.intrinsics, m.intrinsics)
    assert np.array_equal(m2.rt_cam_ref, m.rt_cam_ref)
    assert m2.imagersize == (1280, 960)
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(500, 3)) * 200
    uv = m.project(pts)
    ref, _ = cv2.projectPoints(pts, np.array(RT[:3]), np.array(RT[3:]), m.K, np.array(INTR[4:]))
    assert np.abs(uv - ref[:, 0]).max() < 1e-6
    # rotation helpers agree with OpenCV
    R_cv, _ = cv2.Rodrigues(np.array(RT[:3]))
    assert np.abs(rodrigues_to_matrix(RT[:3]) - R_cv).max() < 1e-12
    assert np.abs(matrix_to_rodrigues(R_cv) - np.array(RT[:3])).max() < 1e-12
    # pinhole
    ph = CameraModel("LENSMODEL_PINHOLE", INTR[:4], RT, (1280, 960))
    ph.write(tmp_path / "p.cameramodel")
    ph2 = read_cameramodel(tmp_path / "p.cameramodel")
    ref, _ = cv2.projectPoints(pts, np.array(RT[:3]), np.array(RT[3:]), ph.K, None)
    assert np.abs(ph2.project(pts) - ref[:, 0]).max() < 1e-6


def test_unproject_inverts_projection():
    m = CameraModel("LENSMODEL_OPENCV8", INTR, RT, (1280, 960))
    X, Y = np.meshgrid(np.linspace(-0.5, 1279.5, 65), np.linspace(-0.5, 959.5, 49))
    uv = np.stack([X.ravel(), Y.ravel()], -1)
    ab = m.unproject_normalized(uv)
    back = m.project_cam(np.concatenate([ab, np.ones((len(ab), 1))], 1))
    assert np.abs(back - uv).max() < 1e-6
    C, d = m.unproject_world(uv)
    assert np.abs(m.project(C + 1000.0 * d) - uv).max() < 1e-6


def _has_system_mrcal():
    try:
        r = subprocess.run(["/usr/bin/python3", "-c", "import mrcal"], capture_output=True, timeout=60)
        return r.returncode == 0
    except (OSError, subprocess.TimeoutExpired):
        return False


@pytest.mark.skipif(not _has_system_mrcal(), reason="system python3-mrcal not available")
def test_cameramodel_matches_mrcal(tmp_path, clean_capture):
    """Our writer + projection == mrcal's reader + projection (< 1e-6 px)."""
    m = CameraModel("LENSMODEL_OPENCV8", INTR, RT, (1280, 960))
    m.write(tmp_path / "c.cameramodel")
    pts = np.random.default_rng(1).normal(size=(300, 3)) * 200
    np.save(tmp_path / "pts.npy", pts)
    np.save(tmp_path / "uv.npy", m.project(pts))
    script = textwrap.dedent(f"""
        import glob, json, os, sys
        import numpy as np, mrcal
        worst = 0.0
        m = mrcal.cameramodel({str(tmp_path / "c.cameramodel")!r})
        P = np.load({str(tmp_path / "pts.npy")!r}); uv = np.load({str(tmp_path / "uv.npy")!r})
        q = mrcal.project(mrcal.transform_point_rt(m.extrinsics_rt_fromref(), P), *m.intrinsics())
        worst = max(worst, float(np.abs(q - uv).max()))
        cap = {clean_capture!r}
        for f in sorted(glob.glob(os.path.join(cap, 'rig', '*.cameramodel'))):
            name = os.path.basename(f)[:-12]
            m = mrcal.cameramodel(f)
            assert m.intrinsics()[0] == 'LENSMODEL_OPENCV8'
            fr = json.load(open(os.path.join(cap, 'truth', 'frames', '000001.json')))
            ti = json.load(open(os.path.join(cap, 'truth', 'images', name, '000001.json')))
            X = np.array([c['xyz_mm'] for c in fr['corners']])
            xy = np.array([c['xy'] for c in ti['corners']])
            q = mrcal.project(mrcal.transform_point_rt(m.extrinsics_rt_fromref(), X), *m.intrinsics())
            worst = max(worst, float(np.abs(q - xy).max()))
        print(worst)
    """)
    r = subprocess.run(["/usr/bin/python3", "-c", script], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert float(r.stdout.strip()) < 1e-6


# --------------------------------------------------------------------------
# suit file and truth
# --------------------------------------------------------------------------
def test_suit_definition(clean_capture):
    s = _load(os.path.join(clean_capture, "suit.json"))
    assert s["format"] == "suitcap.suit" and s["version"] == 1
    assert s["alphabet"] == "1234567ABCDEFGJKLMPQRTUVY"
    n = s["num_corners"]
    assert sorted(c["id"] for c in s["corners"]) == list(range(n))
    codes = [c["code"] for c in s["codes"]]
    assert len(set(codes)) == len(codes) == 48
    assert all(len(c) == 2 and all(ch in s["alphabet"] for ch in c) for c in codes)
    used = {i for c in s["codes"] for i in c["corners"]}
    assert used == set(range(n))
    rest = {c["id"]: np.array(c["rest_mm"]) for c in s["corners"]}
    sq = s["square_size_mm"]
    for c in s["codes"]:
        q = np.array([rest[i] for i in c["corners"]])
        assert len(set(c["corners"])) == 4
        # a square of side ~square_size (chords on the bent surface)
        e = np.linalg.norm(q - np.roll(q, 1, axis=0), axis=1)
        assert np.allclose(e, sq, rtol=2e-3)
        # clockwise seen from outside (the viewer is at -Z looking +Z, image y down = +Y):
        # in (x, y) with y down, clockwise == positive shoelace area
        x, y = q[:, 0], q[:, 1]
        area = 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)
        assert area > 0
    # adjacency == white squares sharing a corner
    exp = set()
    for i, a in enumerate(s["codes"]):
        for j, b in enumerate(s["codes"]):
            if i < j and set(a["corners"]) & set(b["corners"]):
                exp.add((i, j))
    assert {tuple(p) for p in s["adjacent"]} == exp and exp
    # all four orientations occur
    starts = set()
    for c in s["codes"]:
        q = np.array([rest[i] for i in c["corners"]])
        tl = q[0] - q.mean(0)
        starts.add((tl[0] > 0, tl[1] > 0))
    assert len(starts) == 4


def test_capture_layout_and_truth(clean_capture):
    cap = _load(os.path.join(clean_capture, "capture.json"))
    assert cap["image_pattern"] == "images/{camera}/{frame}.png"
    assert cap["cameras"] == ["cam00", "cam01", "cam02"] and cap["frames"] == [0, 1]
    rig = read_rig(os.path.join(clean_capture, "rig"))
    assert list(rig) == cap["cameras"]
    suit = _load(os.path.join(clean_capture, "suit.json"))
    for f in cap["frames"]:
        fr = _load(os.path.join(clean_capture, "truth", "frames", f"{f:06d}.json"))
        X = np.array([c["xyz_mm"] for c in fr["corners"]])
        assert [c["id"] for c in fr["corners"]] == list(range(suit["num_corners"]))
        assert np.linalg.norm(X.mean(0)) < 150  # near the world origin
        for name, cam in rig.items():
            img = cv2.imread(os.path.join(clean_capture, "images", name, f"{f:06d}.png"), cv2.IMREAD_UNCHANGED)
            assert img.dtype == np.uint8 and img.shape == (960, 1280)
            t = _load(os.path.join(clean_capture, "truth", "images", name, f"{f:06d}.json"))
            assert (t["camera"], t["frame"], t["width"], t["height"]) == (name, f, 1280, 960)
            xy = np.array([c["xy"] for c in t["corners"]])
            assert np.abs(xy - cam.project(X)).max() < 1e-9
            assert all(c["visible"] for c in t["corners"])  # each camera sees the whole patch
            assert all(s["fully_visible"] for s in t["squares"])
            assert [s["code"] for s in t["squares"]] == [c["code"] for c in suit["codes"]]
            # square sizes like the real suit in 4K frames: ~18-32 px
            e = [np.linalg.norm(xy[s["corners"][k]] - xy[s["corners"][k - 1]]) for s in t["squares"] for k in range(4)]
            assert 18 <= np.median(e) <= 30 and max(e) <= 32
            # the two X-junctions not used by any code are listed to be ignored
            assert len(t["ignore_xy"]) == 2


def test_visibility_rules():
    cam = CameraModel("LENSMODEL_PINHOLE", [500, 500, 99.5, 99.5], [0, 0, 0, 0, 0, 0], (200, 200))
    xyz = np.array([[0, 0, 1000.0], [0, 0, 1000.0], [0, 0, -1000.0], [197.0, 0, 1000.0], [193.0, 0, 1000.0]])
    nrm = np.array([[0, 0, -1.0], [0, 0, 1.0], [0, 0, 1.0], [0, 0, -1.0], [0, 0, -1.0]])
    uv = cam.project(xyz)
    vis = P._visible(cam, xyz, nrm, uv, cam.centre, 200, 200)
    # front-facing; back-facing; behind the camera; u = 198 > 199-3; u = 196 ok
    assert vis.tolist() == [True, False, False, False, True]


# --------------------------------------------------------------------------
# rendering accuracy
# --------------------------------------------------------------------------
def _symmetry_centre(img, q0, radius=2.5):
    """Point-symmetry centre of an X-junction (unbiased on box-filtered edges)."""
    r = np.arange(-radius, radius + 1e-9, 0.5)
    dx, dy = np.meshgrid(r, r)
    m = (dx**2 + dy**2 <= radius**2) & ((dy > 0) | ((dy == 0) & (dx > 0)))
    dx, dy = dx[m], dy[m]
    out = []
    for q in q0:
        c, half = np.array(q, float), 0.6
        for st in (0.05, 0.01):
            o = np.arange(-half, half + 1e-9, st)
            ox, oy = np.meshgrid(o, o)
            cx, cy = c[0] + ox.reshape(-1, 1), c[1] + oy.reshape(-1, 1)
            mx = np.concatenate([cx + dx, cx - dx], 1).astype(np.float32)
            my = np.concatenate([cy + dy, cy - dy], 1).astype(np.float32)
            v = cv2.remap(img, mx, my, cv2.INTER_CUBIC)
            k = int(np.argmin(((v[:, : len(dx)] - v[:, len(dx) :]) ** 2).sum(1)))
            c, half = np.array([cx[k, 0], cy[k, 0]]), 2 * st
        out.append(c)
    return np.array(out)


def test_rendered_corners_coincide_with_truth(clean_capture):
    cs_all, sym_all, sym_bias = [], [], []
    for name in ("cam00", "cam01", "cam02"):
        img = cv2.imread(os.path.join(clean_capture, "images", name, "000000.png"), 0)
        img = img.astype(np.float32)
        t = _load(os.path.join(clean_capture, "truth", "images", name, "000000.json"))
        xy = np.array([c["xy"] for c in t["corners"] if c["visible"]], np.float32)
        crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 100, 1e-5)
        ref = cv2.cornerSubPix(img, xy.reshape(-1, 1, 2).copy(), (3, 3), (-1, -1), crit)
        cs_all.append(np.linalg.norm(ref.reshape(-1, 2) - xy, axis=1))
        s = _symmetry_centre(img, xy.astype(np.float64))
        sym_all.append(np.linalg.norm(s - xy, axis=1))
        sym_bias.append((s - xy).mean(0))
    cs = np.concatenate(cs_all)
    sym = np.concatenate(sym_all)
    # cornerSubPix has a ~0.08 px pixel-locking floor on sharp (box-filtered) edges
    assert np.median(cs) < 0.12, np.median(cs)
    assert np.median(sym) < 0.07 and np.percentile(sym, 95) < 0.12, (np.median(sym), sym.max())
    assert np.abs(np.array(sym_bias)).max() < 0.03


def _glyph(code, font_path=P.DEFAULT_FONT):
    from PIL import Image, ImageDraw, ImageFont

    font = ImageFont.truetype(font_path, 120)
    left, top, right, bottom = font.getbbox(code)
    im = Image.new("L", (right - left + 10, bottom - top + 10), 0)
    ImageDraw.Draw(im).text((5 - left, 5 - top), code, font=font, fill=255)
    return np.asarray(im.crop(im.getbbox()), np.float32)


def test_code_orientation_matches_corner_order(clean_capture):
    """Rectifying a square with its corners [TL,TR,BR,BL] gives the upright code."""
    suit = _load(os.path.join(clean_capture, "suit.json"))
    img = cv2.imread(os.path.join(clean_capture, "images", "cam01", "000001.png"), 0)
    t = _load(os.path.join(clean_capture, "truth", "images", "cam01", "000001.json"))
    xy = np.array([c["xy"] for c in t["corners"]])
    S = 64
    dst = np.array([[0, 0], [S, 0], [S, S], [0, S]], np.float32) - 0.5
    good, margins = 0, []
    for c in suit["codes"]:
        Hm = cv2.getPerspectiveTransform(xy[c["corners"]].astype(np.float32), dst)
        patch = cv2.warpPerspective(img, Hm, (S, S), flags=cv2.INTER_LINEAR).astype(np.float32)
        patch = 255.0 - cv2.GaussianBlur(patch, (0, 0), 1.0)  # ink bright
        g = _glyph(c["code"])
        scores = []
        for k in range(4):
            best = -1.0
            for hf in (0.5, 0.56, 0.62, 0.68):
                h = int(hf * S)
                for wmax in (0.74, 0.82, 0.9):
                    w = int(min(g.shape[1] * h / g.shape[0], wmax * S))
                    tm = cv2.resize(g, (w, h), interpolation=cv2.INTER_AREA)
                    tm = cv2.GaussianBlur(np.ascontiguousarray(np.rot90(tm, -k)), (0, 0), 1.0)
                    r = cv2.matchTemplate(patch, tm, cv2.TM_CCOEFF_NORMED)
                    best = max(best, float(r.max()))
            scores.append(best)
        good += int(np.argmax(scores) == 0 and scores[0] > 0.6)
        margins.append(scores[0] - max(scores[1:]))
    assert good == len(suit["codes"]), (good, min(margins))


# --------------------------------------------------------------------------
# formats, determinism, CLI
# --------------------------------------------------------------------------
def test_mosaic_pattern():
    rgb = np.zeros((4, 4, 3), np.float32)
    rgb[..., 0], rgb[..., 1], rgb[..., 2] = 1, 2, 3
    for pat, tile in {
        "RGGB": [[1, 2], [2, 3]],
        "BGGR": [[3, 2], [2, 1]],
        "GRBG": [[2, 1], [3, 2]],
        "GBRG": [[2, 3], [1, 2]],
    }.items():
        m = P.mosaic(rgb, pat)
        assert m.shape == (4, 4) and np.array_equal(m, np.tile(np.array(tile, np.float32), (2, 2)))


def test_formats_and_bayer(tmp_path):
    out16 = _tiny(tmp_path, "p16", format="png16", noise=0)
    a16 = cv2.imread(str(out16 / "images/cam00/000000.png"), cv2.IMREAD_UNCHANGED)
    out8 = _tiny(tmp_path, "p8", noise=0)
    a8 = cv2.imread(str(out8 / "images/cam00/000000.png"), cv2.IMREAD_UNCHANGED)
    assert a16.dtype == np.uint16 and a8.dtype == np.uint8 and a16.shape == a8.shape == (480, 640)
    assert np.abs(a16.astype(np.float64) / 257.0 - a8).max() <= 0.51
    outp = _tiny(tmp_path, "pgm", format="pgm")
    assert (outp / "images/cam00/000000.pgm").read_bytes()[:2] == b"P5"
    assert _load(outp / "capture.json")["image_pattern"] == "images/{camera}/{frame}.pgm"
    outt = _tiny(tmp_path, "tif", format="tiff")
    at = cv2.imread(str(outt / "images/cam00/000000.tiff"), cv2.IMREAD_UNCHANGED)
    assert at.dtype == np.uint16 and at.shape == (480, 640)
    outb = _tiny(tmp_path, "bay", bayer="RGGB", noise=0)
    ab = cv2.imread(str(outb / "images/cam00/000000.png"), cv2.IMREAD_UNCHANGED)
    assert ab.ndim == 2 and ab.dtype == np.uint8
    # the suit is grey: inside the patch the mosaic equals the grey render exactly;
    # the backdrop is coloured, so there the R/B sites differ from the grey render
    grey = cv2.imread(str(out8 / "images/cam00/000000.png"), cv2.IMREAD_UNCHANGED)
    t = _load(outb / "truth/images/cam00/000000.json")
    xy = np.array([c["xy"] for c in t["corners"]])
    x0, y0 = xy.min(0).astype(int) + 3
    x1, y1 = xy.max(0).astype(int) - 3
    diff = np.abs(ab.astype(int) - grey.astype(int))
    assert diff[y0:y1, x0:x1].max() <= 1
    assert np.percentile(diff[:60, :][0::2, 0::2], 90) > 5  # R sites of the backdrop


def test_determinism(tmp_path):
    a = _tiny(tmp_path, "a", seed=11)
    b = _tiny(tmp_path, "b", seed=11)
    c = _tiny(tmp_path, "c", seed=12)
    for rel in ("suit.json", "rig/cam00.cameramodel", "truth/images/cam00/000000.json", "images/cam00/000000.png"):
        assert (a / rel).read_bytes() == (b / rel).read_bytes(), rel
    assert (a / "suit.json").read_bytes() != (c / "suit.json").read_bytes()


def test_cli_synth_and_overwrite(tmp_path, capsys):
    out = tmp_path / "cli"
    argv = [
        "synth",
        "patch",
        "--out",
        str(out),
        "--seed",
        "2",
        "--cameras",
        "2",
        "--frames",
        "1",
        "--width",
        "640",
        "--height",
        "480",
        "--bend-mm",
        "0",
        "--quiet",
    ]
    assert cli.main(argv) == 0
    names = sorted(os.listdir(out))
    assert names == ["capture.json", "images", "rig", "suit.json", "truth"]
    assert sorted(os.listdir(out / "images")) == ["cam00", "cam01"]
    assert not [f for _, _, fs in os.walk(out) for f in fs if f.startswith(".tmp")]
    before = (out / "suit.json").read_bytes()
    assert cli.main(argv) == 2  # non-empty output folder, no --force
    assert (out / "suit.json").read_bytes() == before  # untouched
    (out / "images" / "cam00" / "stale.png").write_bytes(b"x")
    (out / "notes.txt").write_text("keep me")
    assert cli.main(argv[:5] + ["3"] + argv[6:] + ["--force"]) == 0
    assert (out / "suit.json").read_bytes() != before
    assert not (out / "images" / "cam00" / "stale.png").exists()
    assert (out / "notes.txt").read_text() == "keep me"
    cap = _load(out / "capture.json")
    assert cap["seed"] == 3 and cap["params"]["bend_mm"] == 0.0
    # planar patch: all corners coplanar
    X = np.array([c["xyz_mm"] for c in _load(out / "truth/frames/000000.json")["corners"]])
    sv = np.linalg.svd(X - X.mean(0), compute_uv=False)
    assert sv[2] < 1e-6 * sv[0]
    with pytest.raises(SystemExit):
        cli.main(["synth", "patch"])  # --out is required
