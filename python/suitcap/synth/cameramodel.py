"""mrcal ``.cameramodel`` text files and numpy projection.

Supported lens models: ``LENSMODEL_PINHOLE`` (fx, fy, cx, cy) and
``LENSMODEL_OPENCV8`` (fx, fy, cx, cy, k1, k2, p1, p2, k3, k4, k5, k6).

Conventions (identical to mrcal):

* extrinsics are ``rt_cam_ref``: Rodrigues rotation r (3) + translation t (3,
  millimetres) mapping world (reference) points into the camera frame:
  ``p_cam = R(r) p_world + t``.
* camera frame: x right, y down, z forward (optical axis).
* pixel (0, 0) is the centre of the top-left pixel.

Projection of ``p = (x, y, z)`` in the camera frame (OPENCV8)::

    a = x/z, b = y/z, r2 = a^2 + b^2
    radial = (1 + k1 r2 + k2 r2^2 + k3 r2^3) / (1 + k4 r2 + k5 r2^2 + k6 r2^3)
    a' = a radial + 2 p1 a b + p2 (r2 + 2 a^2)
    b' = b radial + p1 (r2 + 2 b^2) + 2 p2 a b
    u = fx a' + cx,  v = fy b' + cy
"""

from __future__ import annotations

import ast
import os
import tempfile
from dataclasses import dataclass, field

import numpy as np

LENSMODELS = {"LENSMODEL_PINHOLE": 4, "LENSMODEL_OPENCV8": 12}


# --------------------------------------------------------------------------
# rotations
# --------------------------------------------------------------------------
def rodrigues_to_matrix(r) -> np.ndarray:
    """Rodrigues vector (3,) -> rotation matrix (3,3)."""
    r = np.asarray(r, dtype=np.float64).reshape(3)
    th = float(np.linalg.norm(r))
    if th < 1e-12:
        k = np.array([[0, -r[2], r[1]], [r[2], 0, -r[0]], [-r[1], r[0], 0]])
        return np.eye(3) + k
    k = r / th
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(th) * kx + (1 - np.cos(th)) * (kx @ kx)


def matrix_to_rodrigues(R) -> np.ndarray:
    """Rotation matrix (3,3) -> Rodrigues vector (3,)."""
    R = np.asarray(R, dtype=np.float64)
    c = (np.trace(R) - 1.0) / 2.0
    c = min(1.0, max(-1.0, c))
    th = np.arccos(c)
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if th < 1e-9:
        return w / 2.0
    if np.pi - th < 1e-6:
        # near 180 degrees: axis from the symmetric part
        M = (R + np.eye(3)) / 2.0
        i = int(np.argmax(np.diag(M)))
        axis = M[:, i] / np.sqrt(max(M[i, i], 1e-300))
        return axis / np.linalg.norm(axis) * th
    return w / (2.0 * np.sin(th)) * th


# --------------------------------------------------------------------------
# distortion
# --------------------------------------------------------------------------
def _distort(a, b, d):
    k1, k2, p1, p2, k3, k4, k5, k6 = d
    r2 = a * a + b * b
    num = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    den = 1.0 + r2 * (k4 + r2 * (k5 + r2 * k6))
    rad = num / den
    ad = a * rad + 2.0 * p1 * a * b + p2 * (r2 + 2.0 * a * a)
    bd = b * rad + p1 * (r2 + 2.0 * b * b) + 2.0 * p2 * a * b
    return ad, bd


def _distort_with_jacobian(a, b, d):
    k1, k2, p1, p2, k3, k4, k5, k6 = d
    r2 = a * a + b * b
    num = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    den = 1.0 + r2 * (k4 + r2 * (k5 + r2 * k6))
    dnum = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)
    dden = k4 + r2 * (2.0 * k5 + 3.0 * k6 * r2)
    rad = num / den
    drad = (dnum * den - num * dden) / (den * den)  # d rad / d r2
    drad_a = 2.0 * a * drad
    drad_b = 2.0 * b * drad
    ad = a * rad + 2.0 * p1 * a * b + p2 * (r2 + 2.0 * a * a)
    bd = b * rad + p1 * (r2 + 2.0 * b * b) + 2.0 * p2 * a * b
    j00 = rad + a * drad_a + 2.0 * p1 * b + 6.0 * p2 * a
    j01 = a * drad_b + 2.0 * p1 * a + 2.0 * p2 * b
    j10 = b * drad_a + 2.0 * p1 * a + 2.0 * p2 * b
    j11 = rad + b * drad_b + 6.0 * p1 * b + 2.0 * p2 * a
    return ad, bd, j00, j01, j10, j11


def undistort_normalized(ad, bd, d, iterations=20, tol=1e-15):
    """Invert the OPENCV8 distortion: (a', b') -> (a, b) by Newton iteration."""
    ad = np.asarray(ad, dtype=np.float64)
    bd = np.asarray(bd, dtype=np.float64)
    a = ad.copy()
    b = bd.copy()
    for _ in range(iterations):
        fa, fb, j00, j01, j10, j11 = _distort_with_jacobian(a, b, d)
        ra = fa - ad
        rb = fb - bd
        det = j00 * j11 - j01 * j10
        da = (j11 * ra - j01 * rb) / det
        db = (j00 * rb - j10 * ra) / det
        a -= da
        b -= db
        if float(np.max(np.abs(da), initial=0.0)) < tol and float(np.max(np.abs(db), initial=0.0)) < tol:
            break
    return a, b


# --------------------------------------------------------------------------
# the camera model
# --------------------------------------------------------------------------
@dataclass
class CameraModel:
    lensmodel: str
    intrinsics: np.ndarray
    rt_cam_ref: np.ndarray
    imagersize: tuple
    name: str = ""
    extra: dict = field(default_factory=dict)

    def __post_init__(self):
        if self.lensmodel not in LENSMODELS:
            raise ValueError(f"unsupported lensmodel {self.lensmodel!r}")
        self.intrinsics = np.asarray(self.intrinsics, dtype=np.float64).reshape(-1)
        if self.intrinsics.size != LENSMODELS[self.lensmodel]:
            raise ValueError(
                f"{self.lensmodel} needs {LENSMODELS[self.lensmodel]} intrinsics, got {self.intrinsics.size}"
            )
        self.rt_cam_ref = np.asarray(self.rt_cam_ref, dtype=np.float64).reshape(6)
        self.imagersize = (int(self.imagersize[0]), int(self.imagersize[1]))

    # --- basic properties ------------------------------------------------
    @property
    def width(self) -> int:
        return self.imagersize[0]

    @property
    def height(self) -> int:
        return self.imagersize[1]

    @property
    def R(self) -> np.ndarray:
        """Rotation world -> camera."""
        return rodrigues_to_matrix(self.rt_cam_ref[:3])

    @property
    def t(self) -> np.ndarray:
        return self.rt_cam_ref[3:].copy()

    @property
    def centre(self) -> np.ndarray:
        """Camera centre in world coordinates (mm)."""
        return -self.R.T @ self.t

    @property
    def distortion(self) -> np.ndarray:
        if self.lensmodel == "LENSMODEL_PINHOLE":
            return np.zeros(8)
        return self.intrinsics[4:12]

    @property
    def K(self) -> np.ndarray:
        fx, fy, cx, cy = self.intrinsics[:4]
        return np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]])

    # --- projection ------------------------------------------------------
    def world_to_cam(self, p_world) -> np.ndarray:
        p = np.asarray(p_world, dtype=np.float64)
        return p @ self.R.T + self.t

    def project_cam(self, p_cam) -> np.ndarray:
        """Project camera-frame points (...,3) to pixels (...,2)."""
        p = np.asarray(p_cam, dtype=np.float64)
        a = p[..., 0] / p[..., 2]
        b = p[..., 1] / p[..., 2]
        fx, fy, cx, cy = self.intrinsics[:4]
        if self.lensmodel == "LENSMODEL_OPENCV8":
            a, b = _distort(a, b, self.intrinsics[4:12])
        return np.stack([fx * a + cx, fy * b + cy], axis=-1)

    def project(self, p_world) -> np.ndarray:
        """Project world points (...,3) to pixels (...,2)."""
        return self.project_cam(self.world_to_cam(p_world))

    def unproject_normalized(self, uv) -> np.ndarray:
        """Pixels (...,2) -> normalized camera coordinates (a, b) (...,2), z = 1."""
        uv = np.asarray(uv, dtype=np.float64)
        fx, fy, cx, cy = self.intrinsics[:4]
        ad = (uv[..., 0] - cx) / fx
        bd = (uv[..., 1] - cy) / fy
        if self.lensmodel == "LENSMODEL_OPENCV8":
            ad, bd = undistort_normalized(ad, bd, self.intrinsics[4:12])
        return np.stack([ad, bd], axis=-1)

    def unproject_world(self, uv):
        """Pixels -> (origin (3,), unit ray directions (...,3)) in world coordinates."""
        ab = self.unproject_normalized(uv)
        d = np.concatenate([ab, np.ones(ab.shape[:-1] + (1,))], axis=-1)
        d /= np.linalg.norm(d, axis=-1, keepdims=True)
        return self.centre, d @ self.R  # R^T d

    # --- io --------------------------------------------------------------
    def to_text(self) -> str:
        return format_cameramodel(self.lensmodel, self.intrinsics, self.rt_cam_ref, self.imagersize)

    def write(self, path) -> None:
        write_cameramodel(path, self.lensmodel, self.intrinsics, self.rt_cam_ref, self.imagersize)


def _fmt(x) -> str:
    return repr(float(x))


def format_cameramodel(lensmodel, intrinsics, rt_cam_ref, imagersize) -> str:
    intr = ", ".join(_fmt(x) for x in np.asarray(intrinsics).reshape(-1))
    ext = ", ".join(_fmt(x) for x in np.asarray(rt_cam_ref).reshape(-1))
    if lensmodel == "LENSMODEL_OPENCV8":
        comment = "# intrinsics are fx,fy,cx,cy,distortion0,distortion1,...."
    else:
        comment = "# intrinsics are fx,fy,cx,cy"
    return (
        "{\n"
        f"    'lensmodel':  '{lensmodel}',\n"
        f"    {comment}\n"
        f"    'intrinsics': [ {intr} ],\n"
        "    # extrinsics are rt_cam_ref: 3 Rodrigues rotation + 3 translation (mm);"
        " p_cam = R(r) p_world + t\n"
        f"    'extrinsics': [ {ext} ],\n"
        f"    'imagersize': [ {int(imagersize[0])}, {int(imagersize[1])} ],\n"
        "}\n"
    )


def atomic_write_bytes(path, data: bytes) -> None:
    """Write to a temp file in the same directory, then os.replace()."""
    path = os.fspath(path)
    d = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(prefix=".tmp-", dir=d)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def write_cameramodel(path, lensmodel, intrinsics, rt_cam_ref, imagersize) -> None:
    text = format_cameramodel(lensmodel, intrinsics, rt_cam_ref, imagersize)
    atomic_write_bytes(path, text.encode("utf-8"))


def parse_cameramodel(text: str, name: str = "") -> CameraModel:
    d = ast.literal_eval(text)  # python literal; comments are ignored by the parser
    if not isinstance(d, dict):
        raise ValueError("cameramodel: not a dict")
    lens = d["lensmodel"]
    extra = {k: v for k, v in d.items() if k not in ("lensmodel", "intrinsics", "extrinsics", "imagersize")}
    return CameraModel(
        lensmodel=lens,
        intrinsics=d["intrinsics"],
        rt_cam_ref=d.get("extrinsics", [0.0] * 6),
        imagersize=d["imagersize"],
        name=name,
        extra=extra,
    )


def read_cameramodel(path) -> CameraModel:
    path = os.fspath(path)
    with open(path, "r", encoding="utf-8") as f:
        text = f.read()
    name = os.path.splitext(os.path.basename(path))[0]
    return parse_cameramodel(text, name=name)


def read_rig(rig_dir) -> dict:
    """All ``*.cameramodel`` in a folder, as {name: CameraModel}, sorted by name."""
    names = sorted(f[: -len(".cameramodel")] for f in os.listdir(rig_dir) if f.endswith(".cameramodel"))
    return {n: read_cameramodel(os.path.join(rig_dir, n + ".cameramodel")) for n in names}
