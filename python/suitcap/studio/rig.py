"""Camera rigs of the synthetic studio.

World frame of the studio: millimetres, Z up, floor at z = 0, the actor stands near the origin.
Cameras are mrcal-compatible :class:`~suitcap.synth.cameramodel.CameraModel` (``rt_cam_ref`` maps
world to camera, camera x right, y down, z forward; pixel (0, 0) = centre of the top-left pixel).

Public API: :func:`make_ring_rig`, :func:`write_rig`, :func:`zoom_camera`, :func:`look_at_zup`.
"""

from __future__ import annotations

import math
import os

import numpy as np

from ..synth.cameramodel import CameraModel, matrix_to_rodrigues

__all__ = ["DEFAULT_HEIGHTS_MM", "look_at_zup", "make_ring_rig", "write_rig", "zoom_camera"]

# Camera heights cycled around the ring (low / high / middle, so neighbours differ).
DEFAULT_HEIGHTS_MM = (600.0, 1800.0, 1200.0)
# Half of the vertical extent (mm) that the default focal length fits into the image at the ring radius,
# with FIT_MARGIN of the half-height to spare. A 1.8 m person centred at 0.9 m spans +-0.9 m, but the low
# (0.6 m) and high (1.8 m) cameras look at the feet / head of a body that reaches ~0.3 m toward them at an
# angle: with f = 2000 px (+-1.0 m) such feet leave a 2160 px image, with +-1.1 m (f = 1807 px) a 0.35 m
# radius cylinder 1.8 m tall still keeps ~50 px to the border in every camera.
FIT_HALF_EXTENT_MM = 1100.0
FIT_MARGIN = 0.08


def look_at_zup(centre, target, roll_deg: float = 0.0) -> np.ndarray:
    """Rotation world -> camera (rows = camera x, y, z axes in world) of a camera at ``centre`` looking at
    ``target`` with world +Z up in the image (camera y points down), then rolled by ``roll_deg`` about
    the optical axis."""
    c = np.asarray(centre, dtype=np.float64)
    z = np.asarray(target, dtype=np.float64) - c
    nz = np.linalg.norm(z)
    if nz == 0:
        raise ValueError("look_at_zup: target equals the camera centre")
    z /= nz
    x = np.cross(z, [0.0, 0.0, 1.0])
    if np.linalg.norm(x) < 1e-9:  # looking straight up or down
        x = np.cross(z, [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    if roll_deg:
        cr, sr = math.cos(math.radians(roll_deg)), math.sin(math.radians(roll_deg))
        R = np.array([[cr, -sr, 0.0], [sr, cr, 0.0], [0.0, 0.0, 1.0]]) @ R
    return R


def _random_distortion(rng, scale: float) -> list[float]:
    """Mild OPENCV8 coefficients (k1, k2, p1, p2, k3, k4, k5, k6), all scaled by ``scale``."""
    d = np.array(
        [
            rng.uniform(-0.06, 0.02),  # k1 (mostly barrel)
            rng.uniform(-0.02, 0.02),  # k2
            rng.uniform(-5e-4, 5e-4),  # p1
            rng.uniform(-5e-4, 5e-4),  # p2
            rng.uniform(-0.004, 0.004),  # k3
            rng.uniform(-0.01, 0.01),  # k4
            rng.uniform(-0.003, 0.003),  # k5
            rng.uniform(-0.001, 0.001),  # k6
        ]
    )
    return list(d * scale)


def _distortion_ok(cam: CameraModel) -> bool:
    """The lens map is invertible over the image: unprojecting the border and re-projecting round-trips, and
    the undistorted border is monotonic along each edge."""
    W, H = cam.width, cam.height
    xs = np.linspace(-0.5, W - 0.5, 64)
    ys = np.linspace(-0.5, H - 0.5, 36)
    border = np.concatenate(
        [
            np.stack([xs, np.full_like(xs, -0.5)], -1),
            np.stack([xs, np.full_like(xs, H - 0.5)], -1),
            np.stack([np.full_like(ys, -0.5), ys], -1),
            np.stack([np.full_like(ys, W - 0.5), ys], -1),
        ]
    )
    ab = cam.unproject_normalized(border)
    if not np.all(np.isfinite(ab)):
        return False
    back = cam.project_cam(np.concatenate([ab, np.ones((len(ab), 1))], axis=1))
    if np.max(np.abs(back - border)) > 1e-6:
        return False
    top = ab[:64, 0]
    left = ab[128:164, 1]
    return bool(np.all(np.diff(top) > 0) and np.all(np.diff(left) > 0))


def make_ring_rig(
    count: int = 16,
    radius_mm: float = 2000.0,
    heights_mm=None,
    width: int = 4000,
    height: int = 2160,
    focal_px: float | None = None,
    lensmodel: str = "LENSMODEL_OPENCV8",
    distortion: float = 1.0,
    aim_mm=(0.0, 0.0, 900.0),
    seed: int = 0,
    names=None,
) -> dict[str, CameraModel]:
    """A ring of ``count`` cameras around the Z axis, looking at ``aim_mm``.

    * centres at ``radius_mm`` (+-2 % jitter), azimuths evenly spread (+-2 degrees jitter), heights
      ``heights_mm`` (a number, or a sequence cycled around the ring; default 600 / 1800 / 1200 mm,
      +-20 mm jitter);
    * aimed at ``aim_mm`` +-40 mm, rolled by +-1.5 degrees;
    * ``focal_px`` default: the vertical half-extent FIT_HALF_EXTENT_MM (1.1 m) at the ring radius fills the
      image half-height less FIT_MARGIN (8 %): f = (1 - 0.08) (H / 2) radius / 1100 mm, i.e. 1807 px for
      2160 px at 2 m (1 px ~ 1.1 mm at 2 m; see FIT_HALF_EXTENT_MM for why not 2000 px);
      fy = fx (1 +- 0.1 %), principal point within +-0.5 % of the image centre;
    * ``lensmodel`` LENSMODEL_OPENCV8 with mild random distortion scaled by ``distortion`` (0: none), or
      LENSMODEL_PINHOLE.

    Deterministic from ``seed``. Names ``cam00``, ``cam01``, ... unless ``names`` is given.
    Returns ``{name: CameraModel}`` in ring order.
    """
    count = int(count)
    if count < 1:
        raise ValueError(f"make_ring_rig: count must be >= 1, got {count}")
    if not (np.isfinite(radius_mm) and radius_mm > 0):
        raise ValueError(f"make_ring_rig: radius_mm must be > 0, got {radius_mm}")
    if int(width) < 2 or int(height) < 2:
        raise ValueError(f"make_ring_rig: image size must be at least 2x2, got {width}x{height}")
    if lensmodel not in ("LENSMODEL_OPENCV8", "LENSMODEL_PINHOLE"):
        raise ValueError(f"make_ring_rig: lensmodel must be LENSMODEL_OPENCV8 or LENSMODEL_PINHOLE, got {lensmodel!r}")
    if not (np.isfinite(distortion) and distortion >= 0):
        raise ValueError(f"make_ring_rig: distortion must be >= 0, got {distortion}")
    if focal_px is not None and not (np.isfinite(focal_px) and focal_px > 0):
        raise ValueError(f"make_ring_rig: focal_px must be > 0, got {focal_px}")
    aim = np.asarray(aim_mm, dtype=np.float64).reshape(-1)
    if aim.size != 3 or not np.all(np.isfinite(aim)):
        raise ValueError(f"make_ring_rig: aim_mm must be 3 finite numbers, got {aim_mm}")
    if heights_mm is None:
        heights_mm = DEFAULT_HEIGHTS_MM
    heights = np.atleast_1d(np.asarray(heights_mm, dtype=np.float64))
    if heights.size == 0 or not np.all(np.isfinite(heights)):
        raise ValueError("make_ring_rig: heights_mm must be finite numbers")
    heights = np.resize(heights, count)
    if names is None:
        names = [f"cam{i:02d}" for i in range(count)]
    names = [str(n) for n in names]
    if len(names) != count or len(set(names)) != count or any(not n or "/" in n for n in names):
        raise ValueError("make_ring_rig: names must be count distinct non-empty file stems")
    W, H = int(width), int(height)
    if focal_px is None:
        focal_px = (1.0 - FIT_MARGIN) * (H / 2.0) * radius_mm / FIT_HALF_EXTENT_MM

    rng = np.random.default_rng([int(seed), 0x816])
    rig = {}
    for i in range(count):
        az = 2 * math.pi * i / count + math.radians(rng.uniform(-2.0, 2.0)) * (count > 1)
        r = radius_mm * rng.uniform(0.98, 1.02)
        C = np.array([r * math.cos(az), r * math.sin(az), heights[i] + rng.uniform(-20.0, 20.0)])
        if np.linalg.norm(C[:2] - aim[:2]) < 1e-6 and abs(C[2] - aim[2]) < 1e-6:
            raise ValueError("make_ring_rig: a camera sits on the aim point")
        target = aim + rng.uniform(-40.0, 40.0, size=3)
        R = look_at_zup(C, target, rng.uniform(-1.5, 1.5))
        fx = focal_px * rng.uniform(0.995, 1.005)
        fy = fx * rng.uniform(0.999, 1.001)
        cx = (W - 1) / 2.0 + rng.uniform(-0.005, 0.005) * W
        cy = (H - 1) / 2.0 + rng.uniform(-0.005, 0.005) * H
        rt = np.concatenate([matrix_to_rodrigues(R), -R @ C])
        if lensmodel == "LENSMODEL_PINHOLE":
            cam = CameraModel(lensmodel, [fx, fy, cx, cy], rt, (W, H), name=names[i])
        else:
            d = _random_distortion(rng, distortion)
            for _ in range(20):  # shrink the distortion until the lens map is invertible over the image
                cam = CameraModel(lensmodel, [fx, fy, cx, cy] + d, rt, (W, H), name=names[i])
                if _distortion_ok(cam):
                    break
                d = [v * 0.5 for v in d]
            else:
                raise ValueError("make_ring_rig: could not make an invertible distortion")
        rig[names[i]] = cam
    return rig


def write_rig(rig: dict[str, CameraModel], directory) -> list[str]:
    """Write ``<directory>/<name>.cameramodel`` for every camera (each file atomically). Returns the paths."""
    directory = os.fspath(directory)
    os.makedirs(directory, exist_ok=True)
    paths = []
    for name, cam in rig.items():
        if not name or "/" in name or name.startswith("."):
            raise ValueError(f"write_rig: bad camera name {name!r}")
        p = os.path.join(directory, f"{name}.cameramodel")
        cam.write(p)
        paths.append(p)
    return paths


def zoom_camera(
    cam: CameraModel,
    crop=None,
    *,
    aim_mm=None,
    factor: float = 1.0,
    size=None,
    name: str | None = None,
) -> CameraModel:
    """A close-up camera derived from ``cam``, for small test images.

    * ``crop=(x0, y0, w, h)`` (integers): the sub-window of ``cam``'s image; the new camera is the same lens
      and pose with ``cx -= x0, cy -= y0`` and image size ``(w, h)``, so its image is exactly that crop.
    * otherwise: same centre and lens, re-aimed at ``aim_mm`` (default: unchanged orientation), focal
      length multiplied by ``factor`` and image size ``size=(w, h)`` (default: ``cam``'s), principal point
      at the image centre. The distortion coefficients are kept (in normalized coordinates; with a longer
      focal length the image covers their small-radius part, i.e. nearly none).
    """
    W, H = cam.width, cam.height
    intr = cam.intrinsics.copy()
    if crop is not None:
        if aim_mm is not None or factor != 1.0 or size is not None:
            raise ValueError("zoom_camera: crop excludes aim_mm / factor / size")
        x0, y0, w, h = (int(v) for v in crop)
        if w < 1 or h < 1 or x0 < 0 or y0 < 0 or x0 + w > W or y0 + h > H:
            raise ValueError(f"zoom_camera: crop {crop} outside the {W}x{H} image")
        intr[2] -= x0
        intr[3] -= y0
        return CameraModel(cam.lensmodel, intr, cam.rt_cam_ref.copy(), (w, h), name=name or cam.name)
    if not (np.isfinite(factor) and factor > 0):
        raise ValueError(f"zoom_camera: factor must be > 0, got {factor}")
    w, h = (W, H) if size is None else (int(size[0]), int(size[1]))
    if w < 2 or h < 2:
        raise ValueError(f"zoom_camera: size must be at least 2x2, got {size}")
    rt = cam.rt_cam_ref.copy()
    if aim_mm is not None:
        R = look_at_zup(cam.centre, aim_mm)
        rt = np.concatenate([matrix_to_rodrigues(R), -R @ cam.centre])
    intr[0] *= factor
    intr[1] *= factor
    intr[2] = (w - 1) / 2.0
    intr[3] = (h - 1) / 2.0
    return CameraModel(cam.lensmodel, intr, rt, (w, h), name=name or cam.name)
