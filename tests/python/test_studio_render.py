"""Studio renderer (moderngl/EGL), ring rigs and calibration sequences."""

import json
import os

import cv2
import numpy as np
import pytest
from suitcap.studio.calibseq import render_calibration
from suitcap.studio.render import (
    Renderer,
    RenderResult,
    _undistorted_canvas_coords,
    finish,
    make_background,
    motion_blur,
)
from suitcap.studio.rig import look_at_zup, make_ring_rig, write_rig, zoom_camera
from suitcap.synth.cameramodel import CameraModel, matrix_to_rodrigues, read_rig, rodrigues_to_matrix


@pytest.fixture(scope="module")
def renderer():
    return Renderer(msaa=4)


def _camera(W=1280, H=720, centre=(1500.0, -700.0, 1400.0), target=(0.0, 0.0, 900.0), pinhole=False):
    C = np.asarray(centre, float)
    R = look_at_zup(C, target, 2.0)
    rt = np.concatenate([matrix_to_rodrigues(R), -R @ C])
    if pinhole:
        return CameraModel("LENSMODEL_PINHOLE", [1000, 1001, W / 2 - 0.5 + 7, H / 2 - 0.5 - 5], rt, (W, H), "c")
    intr = [1000, 1001, W / 2 - 0.5 + 7, H / 2 - 0.5 - 5, -0.08, 0.03, 0.001, -0.0007, 0.005, 0.01, 0.002, 0.001]
    return CameraModel("LENSMODEL_OPENCV8", intr, rt, (W, H), "c")


def _checker_quad(origin, ex, ey, n=12, T=64):
    """Quad origin + u ex + v ey (u, v in [0, 1]) textured with an n x n checkerboard, T texels per square."""
    tex = np.kron((np.indices((n, n)).sum(0) % 2).astype(np.uint8), np.ones((T, T), np.uint8)) * 200 + 25
    o, ex, ey = (np.asarray(a, float) for a in (origin, ex, ey))
    verts = np.array([o, o + ex, o + ex + ey, o + ey])
    uv = np.array([[0, 0], [1, 0], [1, 1], [0, 1.0]])
    faces = np.array([[0, 1, 2], [0, 2, 3]])
    # inner corners at texel boundaries: uv = (i/n, j/n)
    ij = np.array([(i, j) for j in range(1, n) for i in range(1, n)], float)
    pts = o + ij[:, :1] / n * ex + ij[:, 1:] / n * ey
    return verts, faces, uv, tex, pts


def _subpix(img, xy):
    g = cv2.GaussianBlur(img.astype(np.float32), (0, 0), 0.8)
    init = (xy + 0.3).astype(np.float32).reshape(-1, 1, 2)
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-4)
    return cv2.cornerSubPix(g, init, (5, 5), (-1, -1), crit).reshape(-1, 2)


# ---------------------------------------------------------------------------------------------------------
# exactness: a texture feature lands at cam.project() of its 3D point
# ---------------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("supersample,pinhole", [(1.0, False), (2.0, False), (1.0, True)])
def test_texture_features_land_at_projection(renderer, supersample, pinhole):
    cam = _camera(pinhole=pinhole)
    S = 600.0
    d = np.array([0.3, 1.0, 0.0]) / np.linalg.norm([0.3, 1.0, 0.0])
    verts, faces, uv, tex, pts = _checker_quad([0, -S / 2, 900 - S / 2], d * S, [0, 0, S])
    res = renderer.render(cam, verts, faces, uv, renderer.texture(tex), shade=1.0, supersample=supersample)
    assert res.radiance.shape == (cam.height, cam.width)
    truth = cam.project(pts)
    d = _subpix(res.radiance, truth) - truth
    err = np.linalg.norm(d, axis=1)
    # a half-pixel convention error would show as a 0.5 px (0.7 px diagonal) bias. Measured (x, y bias; mean;
    # max): trilinear (the default) <= 0.005 px; 0.040-0.062; 0.10-0.15 px. With 16x anisotropic filtering
    # 0.034-0.039 and 0.075-0.086 px: its sharper texture suits cornerSubPix, but see the next test.
    assert np.abs(d.mean(0)).max() < 0.02, d.mean(0)
    assert err.mean() < 0.07, err.mean()
    assert err.max() < 0.2, err.max()


@pytest.mark.parametrize("tilt_deg", [0.0, 45.0, 65.0])
def test_features_of_a_large_atlas_land_at_projection(tilt_deg):
    """A checkerboard inside a texture the size of a suit atlas, where llvmpipe's 16x anisotropic filtering
    drew its X-junctions up to ~0.85 px off (p95 0.54-0.85 px at (624, 2112), exact at (4000, 4000)): the
    default renderer (trilinear) must draw them where they project, as on a small texture."""
    W, H, c0, r0 = 7680, 5696, 624, 2112  # the atlas of `suitcap studio --seed 3003` (a small suit)
    cam = _camera(W=640, H=480, centre=(1000.0, 0.0, 900.0), target=(0.0, 0.0, 900.0), pinhole=True)
    a = np.radians(tilt_deg)
    ex, ey = np.array([np.sin(a), np.cos(a), 0.0]) * 400.0, np.array([0.0, 0.0, 400.0])
    verts, faces, uv, tex, pts = _checker_quad(np.array([0.0, 0.0, 900.0]) - (ex + ey) / 2, ex, ey, n=16, T=96)
    atlas = np.full((H, W), 25, np.uint8)
    atlas[H - r0 - tex.shape[0] : H - r0, c0 : c0 + tex.shape[1]] = tex
    uv_atlas = np.stack([(c0 + uv[:, 0] * tex.shape[1]) / W, (r0 + uv[:, 1] * tex.shape[0]) / H], 1)
    rend = Renderer(msaa=4)
    assert rend.anisotropy == 1.0
    res = rend.render(cam, verts, faces, uv_atlas, rend.texture(atlas), shade=1.0)
    truth = cam.project(pts)
    truth = truth[(truth[:, 0] > 20) & (truth[:, 0] < 620) & (truth[:, 1] > 20) & (truth[:, 1] < 460)]
    assert len(truth) > 100
    err = np.linalg.norm(_subpix(res.radiance, truth) - truth, axis=1)
    # measured with anisotropy 1: mean 0.048-0.050, p95 0.073-0.087 px at all three tilts
    assert err.mean() < 0.06, err.mean()
    assert np.percentile(err, 95) < 0.12, np.percentile(err, 95)


def test_distortion_map_matches_unprojection():
    cam = _camera()
    ux, uy = _undistorted_canvas_coords(cam)
    rng = np.random.default_rng(1)
    xy = np.stack([rng.integers(0, cam.width, 500), rng.integers(0, cam.height, 500)], -1)
    ab = cam.unproject_normalized(xy.astype(float))
    fx, fy, cx, cy = cam.intrinsics[:4]
    exact = np.stack([fx * ab[:, 0] + cx, fy * ab[:, 1] + cy], -1)
    # the lens map is exact (cv2.remap then quantises it to 1/32 px)
    got = np.stack([ux[xy[:, 1], xy[:, 0]], uy[xy[:, 1], xy[:, 0]]], -1)
    assert np.abs(got - exact).max() < 1e-6


def test_crop_camera_renders_the_crop(renderer):
    cam = _camera()
    S = 600.0
    verts, faces, uv, tex, _ = _checker_quad([0, -S / 2, 900 - S / 2], [0, S, 0], [0, 0, S])
    th = renderer.texture(tex)
    full = renderer.render(cam, verts, faces, uv, th, shade=1.0)
    crop = (500, 200, 240, 160)
    sub = zoom_camera(cam, crop=crop)
    part = renderer.render(sub, verts, faces, uv, th, shade=1.0)
    x0, y0, w, h = crop
    assert part.radiance.shape == (h, w)
    assert np.abs(part.radiance - full.radiance[y0 : y0 + h, x0 : x0 + w]).max() < 0.02
    close = zoom_camera(cam, aim_mm=(0, 0, 900), factor=4.0, size=(320, 240))
    assert close.width == 320 and np.allclose(close.project([[0, 0, 900.0]]), [[159.5, 119.5]], atol=1e-6)


# ---------------------------------------------------------------------------------------------------------
# depth buffer
# ---------------------------------------------------------------------------------------------------------
def test_depth_occlusion(renderer):
    cam = _camera(pinhole=False, centre=(2000.0, 0.0, 900.0))
    n, T = 8, 16
    tex = np.full((n * T, n * T), 180, np.uint8)
    # back quad in the plane x = 0, front quad at x = 400 covering its left half (as seen from +X)
    back = np.array([[0, -400, 500], [0, 400, 500], [0, 400, 1300], [0, -400, 1300.0]])
    front = np.array([[400, -500, 600], [400, -50, 600], [400, -50, 1200], [400, -500, 1200.0]])
    verts = np.concatenate([back, front])
    faces = np.array([[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7]])
    uv = np.tile([[0, 0], [1, 0], [1, 1], [0, 1.0]], (2, 1))
    res = renderer.render(cam, verts, faces, uv, renderer.texture(tex), shade=1.0)
    assert isinstance(res, RenderResult)
    # points of the back quad: hidden (y < -50, as the front quad spans y in [-500, -50]) and visible ones
    hidden = np.array([[0, -300, 800], [0, -150, 1000], [0, -300, 1100.0]])
    shown = np.array([[0, 200, 800], [0, 300, 1000], [0, 150, 1100.0]])
    for pts, occluded in ((hidden, True), (shown, False)):
        z = cam.world_to_cam(pts)[:, 2]
        d = res.depth_at(cam.project(pts))
        if occluded:
            assert np.all(z > d + 300), (z, d)  # the front quad is 400 mm nearer
        else:
            assert np.all(np.abs(z - d) < 10), (z, d)  # 3x3 window on a plane seen at ~2 m: a few mm
    assert np.isinf(res.depth_mm[0, 0]) and res.alpha[0, 0] == 0
    c = cam.project([[0, 200, 900.0]])[0].round().astype(int)
    assert res.alpha[c[1], c[0]] == pytest.approx(1.0)


# ---------------------------------------------------------------------------------------------------------
# rig
# ---------------------------------------------------------------------------------------------------------
def test_ring_rig_geometry_and_io(tmp_path):
    rig = make_ring_rig(seed=3)
    assert list(rig) == [f"cam{i:02d}" for i in range(16)]
    # a 1.8 m person (a 0.35 m radius cylinder) at the origin fits in every image
    th = np.linspace(0, 2 * np.pi, 24)
    body = np.array([[350 * np.cos(a), 350 * np.sin(a), z] for a in th for z in (0.0, 1800.0)])
    for cam in rig.values():
        r = np.linalg.norm(cam.centre[:2])
        assert 1960 <= r <= 2040
        xy = cam.project(body)
        assert xy.min() > 0 and np.all(xy.max(0) < [cam.width - 1, cam.height - 1])
        assert 1780 < cam.intrinsics[0] < 1830
    write_rig(rig, tmp_path / "rig")
    back = read_rig(tmp_path / "rig")
    assert list(back) == list(rig)
    assert np.allclose(back["cam05"].intrinsics, rig["cam05"].intrinsics)
    flat = make_ring_rig(count=2, distortion=0.0, width=640, height=360)
    assert not np.any(flat["cam00"].distortion)


@pytest.mark.parametrize(
    "kwargs,msg",
    [
        (dict(count=0), "count"),
        (dict(radius_mm=-1.0), "radius"),
        (dict(width=1), "image size"),
        (dict(lensmodel="LENSMODEL_CAHVOR"), "lensmodel"),
        (dict(distortion=-0.5), "distortion"),
        (dict(focal_px=0.0), "focal"),
        (dict(aim_mm=(0, 0)), "aim"),
        (dict(count=2, names=["a", "a"]), "names"),
    ],
)
def test_ring_rig_validation(kwargs, msg):
    with pytest.raises(ValueError, match=msg):
        make_ring_rig(**kwargs)


def test_zoom_validation():
    cam = make_ring_rig(count=1, width=640, height=360)["cam00"]
    with pytest.raises(ValueError, match="outside"):
        zoom_camera(cam, crop=(600, 0, 100, 100))
    with pytest.raises(ValueError, match="factor"):
        zoom_camera(cam, factor=0.0)


# ---------------------------------------------------------------------------------------------------------
# post-processing and plates
# ---------------------------------------------------------------------------------------------------------
def test_finish_background_and_motion_blur():
    cam = make_ring_rig(count=1, width=640, height=360, seed=2)["cam00"]
    bg, xj = make_background(cam, seed=5)
    bg2, xj2 = make_background(cam, seed=5)
    assert bg.shape == (360, 640) and bg.dtype == np.float32 and np.array_equal(bg, bg2)
    assert np.array_equal(xj, xj2) and xj.shape[1] == 2 and len(xj) > 0
    colour, _ = make_background(cam, seed=5, colour=True)
    assert colour.shape == (360, 640, 3)
    rad = np.zeros((360, 640), np.float32)
    alpha = np.zeros_like(rad)
    rad[100:200, 100:300] = 0.8
    alpha[100:200, 100:300] = 1.0
    rng = np.random.default_rng(0)
    img = finish(rad, alpha, bg, noise_sigma=0.0, shot_noise=0.0, blur_sigma=0.0, rng=rng)
    assert img.dtype == np.uint8 and img.shape == (360, 640)
    assert abs(int(img[150, 200]) - 204) <= 1
    assert np.array_equal(img[0:50, 400:], np.clip(np.rint(bg[0:50, 400:] * 255), 0, 255).astype(np.uint8))
    for pat in ("RGGB", "GBRG"):
        b = finish(rad, alpha, colour, bayer=pat, rng=rng)
        assert b.shape == (360, 640) and b.dtype == np.uint8
        raw = finish(rad, alpha, colour, bayer=pat, demosaic=False, rng=rng)
        assert raw.shape == (360, 640)
    with pytest.raises(ValueError):
        finish(rad, alpha, bg, bayer="XYZW")
    r1 = RenderResult(rad, alpha, np.full_like(rad, np.inf))
    r2 = RenderResult(np.zeros_like(rad), np.zeros_like(rad), np.full_like(rad, 100.0))
    mb = motion_blur([r1, r2])
    assert mb.alpha[150, 200] == pytest.approx(0.5) and mb.depth_mm[0, 0] == 100.0


# ---------------------------------------------------------------------------------------------------------
# calibration sequence
# ---------------------------------------------------------------------------------------------------------
def _grid_match(found, truth, cols, rows):
    """Smallest mean error over the orderings a detector may report for a chessboard."""
    f = found.reshape(rows, cols, 2)
    cands = [f, f[::-1, ::-1], f[::-1], f[:, ::-1]]
    if rows == cols:
        cands += [c.transpose(1, 0, 2) for c in cands]
    errs = [np.linalg.norm(c.reshape(-1, 2) - truth, axis=1) for c in cands]
    return min(errs, key=lambda e: e.mean())


def test_calibration_sequence_small(tmp_path, renderer):
    rig = make_ring_rig(count=3, width=1280, height=720, seed=1)
    out = tmp_path / "calib"
    board = dict(inner_cols=9, inner_rows=6, square_mm=80.0)
    s = render_calibration(out, rig, frames=4, board=board, seed=2, progress=False, renderer=renderer)
    assert s["images"] == 12
    b = json.loads((out / "board.json").read_text())
    assert b["format"] == "suitcap.calibration-board" and b["version"] == 1
    assert len(b["corners_board_mm"]) == 54 and b["corners_board_mm"][1] == [80.0, 0.0, 0.0]
    poses = json.loads((out / "truth" / "poses.json").read_text())["frames"]
    assert len(poses) == 4 and len(poses[0]["rt_ref_board"]) == 6
    cal = json.loads((out / "calibration.json").read_text())
    assert cal["cameras"] == sorted(rig) and cal["seed"] == 2
    assert sorted(read_rig(out / "truth" / "rig")) == sorted(rig)
    checked = 0
    for name in sorted(rig):
        for f in range(4):
            truth = json.loads((out / "truth" / "images" / name / f"{f:06d}.json").read_text())
            assert len(truth["corners"]) == 54
            # truth xy is the projection of the posed board corners
            r = np.asarray(poses[f]["rt_ref_board"])
            P = np.asarray(b["corners_board_mm"]) @ rodrigues_to_matrix(r[:3]).T + r[3:]
            xy = np.array([c["xy"] for c in truth["corners"]])
            assert np.allclose(rig[name].project(P), xy, atol=1e-6)
            img = cv2.imread(os.fspath(out / "images" / name / f"{f:06d}.png"), cv2.IMREAD_UNCHANGED)
            assert img.shape == (720, 1280) and img.dtype == np.uint8
            if not truth["board_fully_visible"] or checked >= 2:
                continue
            ok, found = cv2.findChessboardCornersSB(img, (9, 6), flags=cv2.CALIB_CB_EXHAUSTIVE)
            assert ok, f"{name}/{f}: OpenCV did not find the board"
            # findChessboardCornersSB alone is off by 0.1-0.3 px on these noisy 26 px squares; refined with
            # cornerSubPix the detections agree with the truth to ~0.04 px (a convention error would be 0.5)
            assert _grid_match(found.reshape(-1, 2), xy, 9, 6).mean() < 0.4
            crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-3)
            refined = cv2.cornerSubPix(cv2.GaussianBlur(img, (0, 0), 1.0), found, (4, 4), (-1, -1), crit)
            err = _grid_match(refined.reshape(-1, 2), xy, 9, 6)
            assert err.mean() < 0.1, (name, f, err.mean())
            checked += 1
    assert checked >= 1, "no camera saw the whole board"
