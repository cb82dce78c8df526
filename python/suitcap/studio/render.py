"""Rasterising textured meshes into mrcal cameras (moderngl on EGL / Mesa llvmpipe).

Public API: :class:`Renderer` (``render``, ``texture``), :class:`RenderResult`, :class:`LightRig`,
:func:`finish`, :func:`motion_blur`, :func:`make_background`, :func:`vertex_normals`.

Conventions (docs/capture-format.md): millimetres; pixel (0, 0) is the *centre* of the top-left pixel,
x right, y down; camera frame x right, y down, z forward; extrinsics ``p_cam = R p_world + t``.

How an image is made
--------------------
1. The mesh is rasterised by OpenGL into a *pinhole* canvas with the camera's fx, fy, on a canvas that
   covers the undistorted footprint of the whole distorted image (``supersample`` scales it). The
   projection matrix maps canvas pixel centres to OpenGL's window-pixel centres (which sit at +0.5),
   so a camera-frame point lands exactly at ``fx x/z + cx_canvas``; there is no half-pixel shift.
   Anti-aliasing: ``msaa`` samples per pixel (the standard sample pattern, centred on the pixel).
   Texture lookups are perspective-correct and trilinear (mipmapped). Anisotropic filtering is off by
   default (``anisotropy=1``): llvmpipe's anisotropic path displaces texture features in large textures
   (a suit atlas of 7680 x 5696 texels: X-junctions drawn up to ~1 px from their projection, depending on
   where they sit in the atlas), see :class:`Renderer`.
2. A resolve pass averages the samples (premultiplied radiance, coverage) and takes the minimum camera
   z over the covered samples.
3. ``cv2.remap`` carries the canvas into the distorted image through the camera's own unprojection
   (``CameraModel.unproject_normalized``): final pixel (u, v) reads the canvas at
   ``fx a + cx_canvas, fy b + cy_canvas`` with ``(a, b) = unproject_normalized(u, v)``. The maps are
   computed once per camera and cached.

So a texture feature at ``uv`` on a triangle appears at ``cam.project(p)`` where ``p`` is the 3D point
with that ``uv`` (the barycentric interpolation on the triangle); tests/python/test_studio_render.py
checks this to a few hundredths of a pixel.

Texture coordinates follow OpenGL: ``uv = (0, 0)`` is the *bottom-left* corner of the texture image,
``v = 1`` its top edge. For a numpy image ``img`` (row 0 = top row) the centre of pixel
``img[y, x]`` has ``uv = ((x + 0.5) / W, 1 - (y + 0.5) / H)``.

Shading is Lambert, per vertex (the lights are soft and far compared to a triangle): ``shade =
ambient + sum_k w_k |n . l_k|`` (two-sided, so a surface lit from either side is lit). The default
:meth:`LightRig.studio` is 32 soft boxes on two rings around the volume, as in the paper.

A single EGL context is created lazily per process and reused by every :class:`Renderer`.
"""

from __future__ import annotations

import math
import os
import sys
from dataclasses import dataclass

import cv2
import numpy as np

from ..synth.cameramodel import CameraModel, _distort_with_jacobian
from ..synth.patch import ALPHABET, BAYER_PATTERNS, DEFAULT_FONT, mosaic

__all__ = [
    "LightRig",
    "RenderResult",
    "Renderer",
    "TextureHandle",
    "finish",
    "get_context",
    "make_background",
    "motion_blur",
    "vertex_normals",
]

NEAR_MM = 100.0
FAR_MM = 20000.0
_EMPTY_Z = 1e30  # "no surface" marker in the float attachments

# --------------------------------------------------------------------------
# the one OpenGL context
# --------------------------------------------------------------------------
_CTX = None


def get_context():
    """The process-wide moderngl context (EGL, headless), created on first use."""
    global _CTX
    if _CTX is None:
        _preload_llvm_users()
        import moderngl  # noqa: PLC0415  (only the renderer needs it)

        try:
            _CTX = moderngl.create_standalone_context(backend="egl")
        except Exception as e:  # noqa: BLE001
            raise RuntimeError(
                "could not create a headless OpenGL context (moderngl, EGL). On Debian install "
                "libgl1-mesa-dri libegl1 libegl-mesa0 libgles2 libgbm1"
            ) from e
    return _CTX


def _preload_llvm_users() -> None:
    """Import triton (torch's compiler, which anny pulls in) before Mesa loads its LLVM.

    triton's native module carries its own LLVM; imported *after* llvmpipe's libLLVM is in the process it
    segfaults at import (measured: Mesa 22.3.6 / LLVM 15, the triton wheel beside torch 2.15). In the other
    order both work. The import costs ~0.2 s and happens only where triton is installed.
    """
    import importlib.util  # noqa: PLC0415

    if "triton" in sys.modules:
        return
    try:
        if importlib.util.find_spec("triton") is None:
            return
        import triton  # noqa: F401, PLC0415
    except Exception:  # noqa: BLE001  (a broken triton must not stop the renderer)
        pass


_VS = """
#version 330
uniform vec4 proj;      // clip.x = proj.x*x + proj.y*z, clip.y = proj.z*y + proj.w*z
uniform vec2 depth_ab;  // clip.z = depth_ab.x*z + depth_ab.y, clip.w = z
in vec3 in_pos;         // camera frame, mm
in vec2 in_uv;
in float in_shade;
out vec2 v_uv;
out float v_shade;
out float v_z;
void main() {
    float z = in_pos.z;
    gl_Position = vec4(proj.x * in_pos.x + proj.y * z, proj.z * in_pos.y + proj.w * z,
                       depth_ab.x * z + depth_ab.y, z);
    v_uv = in_uv;
    v_shade = in_shade;
    v_z = z;
}
"""

_FS = """
#version 330
uniform sampler2D tex;
in vec2 v_uv;
in float v_shade;
in float v_z;
layout(location = 0) out vec2 out_rz;   // radiance, camera z
void main() {
    out_rz = vec2(texture(tex, v_uv).r * v_shade, v_z);
}
"""

_RESOLVE_VS = """
#version 330
void main() {
    vec2 p = vec2(float((gl_VertexID << 1) & 2), float(gl_VertexID & 2));
    gl_Position = vec4(p * 2.0 - 1.0, 0.0, 1.0);
}
"""

_RESOLVE_FS = """
#version 330
uniform sampler2DMS ms;
uniform int samples;
layout(location = 0) out vec2 out_ra;   // premultiplied radiance, coverage
layout(location = 1) out float out_z;   // min camera z over covered samples
void main() {
    ivec2 p = ivec2(gl_FragCoord.xy);
    float rad = 0.0;
    float cov = 0.0;
    float zmin = 1e30;
    for (int s = 0; s < samples; ++s) {
        vec2 c = texelFetch(ms, p, s).rg;
        if (c.g < 1e29) {
            rad += c.r;
            cov += 1.0;
            zmin = min(zmin, c.g);
        }
    }
    out_ra = vec2(rad, cov) / float(samples);
    out_z = zmin;
}
"""


# --------------------------------------------------------------------------
# data types
# --------------------------------------------------------------------------
@dataclass
class TextureHandle:
    """A texture uploaded to the context (see :meth:`Renderer.texture`)."""

    tex: object
    size: tuple  # (width, height) texels
    key: object = None


@dataclass
class RenderResult:
    """One rendered camera image.

    ``radiance`` is *premultiplied* by coverage (the mesh over black): composite with
    ``radiance + (1 - alpha) * background`` (:func:`finish` does). ``depth_mm`` is the camera z (along
    the optical axis) of the nearest surface among the samples of the canvas pixels that a final pixel
    interpolates from, ``inf`` where nothing was hit.
    """

    radiance: np.ndarray  # float32 (H, W)
    alpha: np.ndarray  # float32 (H, W) coverage in [0, 1]
    depth_mm: np.ndarray  # float32 (H, W)

    def depth_at(self, xy, radius: int = 1, reduce: str = "min") -> np.ndarray:
        """Depth near pixel positions ``xy`` (K, 2): min (or max over the finite values, ``reduce="max"``)
        of ``depth_mm`` over the (2 radius + 1)^2 window around the nearest pixel. inf where all empty."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        H, W = self.depth_mm.shape
        out = np.full(len(xy), np.inf, dtype=np.float32)
        for k, (x, y) in enumerate(xy):
            if not (np.isfinite(x) and np.isfinite(y)):
                continue
            xi, yi = int(round(x)), int(round(y))
            x0, x1 = max(0, xi - radius), min(W, xi + radius + 1)
            y0, y1 = max(0, yi - radius), min(H, yi + radius + 1)
            if x0 >= x1 or y0 >= y1:
                continue
            win = self.depth_mm[y0:y1, x0:x1]
            fin = win[np.isfinite(win)]
            if fin.size:
                out[k] = fin.min() if reduce == "min" else fin.max()
        return out


@dataclass
class LightRig:
    """Point lights (soft boxes) plus ambient; Lambert, two-sided (``|n . l|``)."""

    positions_mm: np.ndarray  # (K, 3) world
    weights: np.ndarray  # (K,)
    ambient: float = 0.35

    @classmethod
    def studio(
        cls,
        count: int = 32,
        radius_mm: float = 3200.0,
        heights_mm=(700.0, 2600.0),
        ambient: float = 0.35,
        mean_level: float = 1.0,
        centre_mm=(0.0, 0.0, 900.0),
        seed: int = 0,
    ) -> LightRig:
        """``count`` soft boxes on rings at ``heights_mm`` around the Z axis, weights normalised so that the
        mean shade of horizontal normals at ``centre_mm`` is ``mean_level`` (a standing body then gets
        ~0.65-1.03, median 0.96: mild shading)."""
        if count < 1:
            raise ValueError("LightRig.studio: count must be >= 1")
        rng = np.random.default_rng(seed)
        heights = np.resize(np.asarray(heights_mm, dtype=np.float64), count)
        az = (np.arange(count) + 0.5 * (np.arange(count) % len(np.atleast_1d(heights_mm)))) * (2 * np.pi / count)
        az = az + rng.uniform(-0.05, 0.05, size=count)
        r = radius_mm * rng.uniform(0.97, 1.03, size=count)
        pos = np.stack([r * np.cos(az), r * np.sin(az), heights], axis=-1)
        w = rng.uniform(0.9, 1.1, size=count)
        rig = cls(pos, w, ambient)
        # normalise with horizontal normals (most of a standing body faces sideways)
        th = np.linspace(0, 2 * np.pi, 72, endpoint=False)
        nrm = np.stack([np.cos(th), np.sin(th), np.zeros_like(th)], axis=-1)
        pts = np.broadcast_to(np.asarray(centre_mm, float), nrm.shape)
        direct = rig.shade(pts, nrm) - ambient
        rig.weights = w * (mean_level - ambient) / max(1e-9, float(direct.mean()))
        return rig

    def shade(self, points_mm, normals) -> np.ndarray:
        """Per-point shade (N,) = ambient + sum_k w_k |n . l_k| (unit normals)."""
        p = np.asarray(points_mm, dtype=np.float64).reshape(-1, 3)
        n = np.asarray(normals, dtype=np.float64).reshape(-1, 3)
        lp = np.asarray(self.positions_mm, dtype=np.float64).reshape(-1, 3)
        w = np.asarray(self.weights, dtype=np.float64).reshape(-1)
        d = lp[:, None, :] - p[None, :, :]  # (K, N, 3)
        nd = np.einsum("knc,nc->kn", d, n)
        ln = np.sqrt(np.einsum("knc,knc->kn", d, d))
        return float(self.ambient) + w @ (np.abs(nd) / np.maximum(ln, 1e-9))


def vertex_normals(verts, faces) -> np.ndarray:
    """Area-weighted unit vertex normals (N, 3) of a triangle mesh."""
    v = np.asarray(verts, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])  # |fn| = 2 area
    n = np.zeros_like(v)
    for c in range(3):
        for k in range(3):
            n[:, c] += np.bincount(f[:, k], weights=fn[:, c], minlength=len(v))
    ln = np.linalg.norm(n, axis=1, keepdims=True)
    return n / np.where(ln > 0, ln, 1.0)


# --------------------------------------------------------------------------
# per-camera geometry (canvas + distortion maps)
# --------------------------------------------------------------------------
@dataclass
class _CamGeom:
    lo_size: tuple  # canvas (W, H) at 1x
    hi_size: tuple  # canvas (W, H) rendered (supersampled)
    proj: tuple  # (fx, fy, cx, cy) of the rendered canvas
    map1: np.ndarray = None  # fixed-point maps for bilinear remap (canvas lo)
    map2: np.ndarray = None
    ss_int: int = 1  # integer supersampling factor, 0 if not an integer
    offset: tuple = (0, 0)  # canvas-lo pixel i covers pinhole u = offset[0] + i


def _cam_key(cam: CameraModel, supersample: float):
    return (cam.lensmodel, cam.intrinsics.tobytes(), cam.imagersize, float(supersample))


def _undistorted_canvas_coords(cam: CameraModel, step: int = 8):
    """Canvas-independent pinhole pixel coordinates (fx a + cx, fy b + cy) of every final pixel, as two float64
    (H, W) arrays; (a, b) = the camera's unprojection: ``unproject_normalized`` on a grid every ``step``
    pixels, bicubic interpolation as the starting point, then one Newton step per pixel on the exact lens
    model (the start is good to ~0.1 px, so one step leaves ~1e-8 px)."""
    W, H = cam.width, cam.height
    fx, fy, cx, cy = cam.intrinsics[:4]
    xs = np.arange(W, dtype=np.float64)
    ys = np.arange(H, dtype=np.float64)
    if cam.lensmodel == "LENSMODEL_PINHOLE" or not np.any(cam.distortion):
        return np.broadcast_to(xs[None, :], (H, W)).copy(), np.broadcast_to(ys[:, None], (H, W)).copy()
    s = step
    pad = 2
    nx = -(-W // s) + 2 * pad
    ny = -(-H // s) + 2 * pad
    # coarse sample k sits at pixel (k - pad) * s + (s - 1) / 2, so that cv2.resize by s lands on pixels
    gx = (np.arange(nx) - pad) * s + (s - 1) / 2.0
    gy = (np.arange(ny) - pad) * s + (s - 1) / 2.0
    X, Y = np.meshgrid(gx, gy)
    ab = cam.unproject_normalized(np.stack([X, Y], axis=-1))
    coarse = np.stack([fx * ab[..., 0] + cx, fy * ab[..., 1] + cy], axis=-1)
    # interpolate the offset from identity (smooth) in float32
    off = (coarse - np.stack([X, Y], axis=-1)).astype(np.float32)
    fine = cv2.resize(off, (nx * s, ny * s), interpolation=cv2.INTER_CUBIC)[
        pad * s : pad * s + H, pad * s : pad * s + W
    ]
    d = cam.intrinsics[4:12]
    ad = ((xs - cx) / fx)[None, :]
    mx = np.empty((H, W))
    my = np.empty((H, W))
    for r0 in range(0, H, 128):  # row blocks keep the temporaries in cache
        r1 = min(H, r0 + 128)
        bd = ((ys[r0:r1] - cy) / fy)[:, None]
        a = ad + fine[r0:r1, :, 0] / fx
        b = bd + fine[r0:r1, :, 1] / fy
        fa, fb, j00, j01, j10, j11 = _distort_with_jacobian(a, b, d)
        ra, rb = fa - ad, fb - bd
        det = j00 * j11 - j01 * j10
        a -= (j11 * ra - j01 * rb) / det
        b -= (j00 * rb - j10 * ra) / det
        mx[r0:r1] = fx * a + cx
        my[r0:r1] = fy * b + cy
    return mx, my


def _make_geom(cam: CameraModel, supersample: float, max_size: int) -> _CamGeom:
    if not supersample >= 1.0:
        raise ValueError(f"supersample must be >= 1, got {supersample}")
    fx, fy, cx, cy = cam.intrinsics[:4]
    ux, uy = _undistorted_canvas_coords(cam)
    if not (np.all(np.isfinite(ux)) and np.all(np.isfinite(uy))):
        raise ValueError(f"camera {cam.name!r}: distortion cannot be inverted over the whole image")
    margin = 3
    ox = math.floor(float(ux.min())) - margin
    oy = math.floor(float(uy.min())) - margin
    Wl = math.ceil(float(ux.max())) + margin - ox + 1
    Hl = math.ceil(float(uy.max())) + margin - oy + 1
    Wh = int(round(Wl * supersample))
    Hh = int(round(Hl * supersample))
    if max(Wh, Hh) > max_size:
        raise ValueError(
            f"camera {cam.name!r}: canvas {Wh}x{Hh} exceeds the GL limit {max_size} (lower supersample "
            "or the distortion)"
        )
    sx, sy = Wh / Wl, Hh / Hl
    # canvas-lo pixel i covers pinhole u = ox + i; hi pixel centre x_hi = sx (x_lo + 0.5) - 0.5
    proj = (fx * sx, fy * sy, sx * (cx - ox + 0.5) - 0.5, sy * (cy - oy + 0.5) - 0.5)
    mx = (ux - ox).astype(np.float32)
    my = (uy - oy).astype(np.float32)
    map1, map2 = cv2.convertMaps(mx, my, cv2.CV_16SC2)
    ss_int = int(round(supersample)) if abs(supersample - round(supersample)) < 1e-9 else 0
    return _CamGeom((Wl, Hl), (Wh, Hh), proj, map1, map2, ss_int, (ox, oy))


# --------------------------------------------------------------------------
# the renderer
# --------------------------------------------------------------------------
class Renderer:
    """Renders textured triangle meshes into :class:`CameraModel` images (see the module docstring)."""

    def __init__(
        self,
        msaa: int = 4,
        near_mm: float = NEAR_MM,
        far_mm: float = FAR_MM,
        cache_cameras: int = 32,
        anisotropy: float | None = 1.0,
    ):
        """``msaa``: samples per pixel (clamped to the context's maximum); ``anisotropy``: texture anisotropic
        filtering (default 1 = off, plain trilinear; None: the context's maximum, 16 on llvmpipe). On llvmpipe
        anisotropic filtering moves texture features in large textures: in the studio's suit atlas the
        rendered X-junctions sat up to ~1 px from their projection, by an amount that depends on where the
        square lies in the atlas (tests/python/test_studio_render.py, docs/studio.md "Texture filtering").
        Trilinear sampling is exact and ~1.5x faster; grazing surfaces come out blurrier along their short
        axis (``supersample`` 2 sharpens them again at ~1.6x the draw time). ``cache_cameras``: how many
        cameras' distortion maps to keep (~50 MB each at 4000 x 2160)."""
        ctx = get_context()
        self.ctx = ctx
        msaa = int(msaa)
        if msaa < 1:
            raise ValueError("msaa must be >= 1")
        self.msaa = min(msaa, int(ctx.max_samples)) if msaa > 1 else 1
        if not 0 < near_mm < far_mm:
            raise ValueError("need 0 < near_mm < far_mm")
        self.near, self.far = float(near_mm), float(far_mm)
        self._prog = ctx.program(vertex_shader=_VS, fragment_shader=_FS)
        self._resolve = ctx.program(vertex_shader=_RESOLVE_VS, fragment_shader=_RESOLVE_FS)
        self._resolve_vao = ctx.vertex_array(self._resolve, [])
        self._geoms: dict = {}
        self._cache_cameras = int(cache_cameras)
        self._textures: dict = {}
        self._fb_size = (0, 0)
        self._vbo = None
        self._ibo = None
        self.max_size = int(ctx.info["GL_MAX_TEXTURE_SIZE"])
        self.anisotropy = float(ctx.max_anisotropy) if anisotropy is None else max(1.0, float(anisotropy))

    # --- resources -----------------------------------------------------
    def texture(self, image, key=None) -> TextureHandle:
        """Upload a grey texture once (mipmapped, trilinear, ``self.anisotropy``, clamped at the edges).

        ``image``: (H, W) uint8 (0..255) or float32 in [0, 1] (stored as 16-bit float). Row 0 of the
        array is the TOP of the texture, i.e. ``v = 1`` (OpenGL convention, see the module docstring).
        With ``key``, a texture uploaded before under the same key is returned without re-uploading.
        """
        if key is not None and key in self._textures:
            return self._textures[key]
        img = np.asarray(image)
        if img.ndim != 2:
            raise ValueError(f"texture must be a 2-D grey image, got shape {img.shape}")
        H, W = img.shape
        if max(H, W) > self.max_size:
            raise ValueError(f"texture {W}x{H} exceeds GL_MAX_TEXTURE_SIZE {self.max_size}")
        flipped = np.ascontiguousarray(img[::-1])
        if img.dtype == np.uint8:
            tex = self.ctx.texture((W, H), 1, flipped.tobytes(), dtype="f1")
        else:
            tex = self.ctx.texture((W, H), 1, flipped.astype(np.float16).tobytes(), dtype="f2")
        import moderngl  # noqa: PLC0415

        tex.repeat_x = False
        tex.repeat_y = False
        tex.build_mipmaps()
        tex.filter = (moderngl.LINEAR_MIPMAP_LINEAR, moderngl.LINEAR)
        tex.anisotropy = self.anisotropy
        h = TextureHandle(tex, (W, H), key)
        if key is not None:
            self._textures[key] = h
        return h

    def release_texture(self, handle: TextureHandle) -> None:
        if handle.key is not None:
            self._textures.pop(handle.key, None)
        handle.tex.release()

    def _geom(self, cam: CameraModel, supersample: float) -> _CamGeom:
        k = _cam_key(cam, supersample)
        g = self._geoms.get(k)
        if g is None:
            g = _make_geom(cam, supersample, self.max_size)
            if len(self._geoms) >= self._cache_cameras:
                self._geoms.pop(next(iter(self._geoms)))
            self._geoms[k] = g
        return g

    def _framebuffers(self, size):
        """Grow-only framebuffers; a render uses the (0, 0, w, h) corner."""
        W, H = size
        if W <= self._fb_size[0] and H <= self._fb_size[1]:
            return
        W, H = max(W, self._fb_size[0]), max(H, self._fb_size[1])
        if self._fb_size != (0, 0):
            for o in (self._ms_fbo, self._ms_col, self._ms_depth, self._rs_fbo, self._rs_ra, self._rs_z):
                o.release()
        ctx = self.ctx
        samples = self.msaa if self.msaa > 1 else 0
        self._ms_col = ctx.texture((W, H), 2, samples=samples, dtype="f4")
        self._ms_depth = ctx.depth_renderbuffer((W, H), samples=samples)
        self._ms_fbo = ctx.framebuffer(color_attachments=[self._ms_col], depth_attachment=self._ms_depth)
        self._rs_ra = ctx.texture((W, H), 2, dtype="f4")
        self._rs_z = ctx.texture((W, H), 1, dtype="f4")
        self._rs_fbo = ctx.framebuffer(color_attachments=[self._rs_ra, self._rs_z])
        self._fb_size = (W, H)
        if samples == 0:
            # without MSAA the "resolve" reads a plain texture: use a sampler2D variant
            self._resolve = ctx.program(
                vertex_shader=_RESOLVE_VS,
                fragment_shader=_RESOLVE_FS.replace("sampler2DMS", "sampler2D").replace(
                    "texelFetch(ms, p, s)", "texelFetch(ms, p, 0)"
                ),
            )
            self._resolve_vao = ctx.vertex_array(self._resolve, [])

    # --- rendering -----------------------------------------------------
    def render(
        self,
        cam: CameraModel,
        verts_mm,
        faces,
        uv,
        texture: TextureHandle,
        normals=None,
        lights: LightRig | None = None,
        supersample: float = 1.0,
        shade=None,
    ) -> RenderResult:
        """Render the mesh (world mm ``verts_mm`` (N, 3), ``faces`` (M, 3), ``uv`` (N, 2), OpenGL-style
        v-up texture coordinates) with ``texture`` into ``cam``.

        ``lights=None`` uses :meth:`LightRig.studio`; ``normals=None`` computes area-weighted vertex
        normals; ``shade`` (N,) overrides the lighting with given per-vertex factors (1 = unlit texture).
        Back faces are drawn (no culling); the depth test keeps the nearest surface.
        """
        import moderngl  # noqa: PLC0415

        verts = np.asarray(verts_mm, dtype=np.float64).reshape(-1, 3)
        faces = np.asarray(faces)
        uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
        if faces.ndim != 2 or faces.shape[1] != 3:
            raise ValueError(f"faces must be (M, 3), got {faces.shape}")
        if len(uv) != len(verts):
            raise ValueError(f"uv has {len(uv)} rows, verts {len(verts)}")
        if faces.size and (faces.min() < 0 or faces.max() >= len(verts)):
            raise ValueError("faces index outside verts")
        if shade is None:
            if lights is None:
                lights = _default_lights()
            if normals is None:
                normals = vertex_normals(verts, faces)
            shade = lights.shade(verts, normals)
        shade = np.broadcast_to(np.asarray(shade, dtype=np.float64), (len(verts),))

        g = self._geom(cam, supersample)
        self._framebuffers(g.hi_size)
        Wh, Hh = g.hi_size
        fx, fy, cx, cy = g.proj
        p_cam = cam.world_to_cam(verts)
        W, H = cam.width, cam.height
        empty = RenderResult(
            np.zeros((H, W), np.float32), np.zeros((H, W), np.float32), np.full((H, W), np.inf, np.float32)
        )
        if faces.size == 0:
            return empty
        used = np.zeros(len(verts), dtype=bool)
        used[faces.reshape(-1)] = True
        zu = p_cam[used, 2]
        if np.all(zu <= self.near) or np.min(zu) >= self.far:
            return empty
        s = g.ss_int
        if np.min(zu) > self.near * 1.001 and s:
            # only the canvas box the mesh covers is cleared, resolved and read back (canvas-lo pixels,
            # 2 px margin for the anti-aliased rim)
            xl = (fx * p_cam[used, 0] / zu + cx + 0.5) / s - 0.5
            yl = (fy * p_cam[used, 1] / zu + cy + 0.5) / s - 0.5
            Wl, Hl = g.lo_size
            lx0, lx1 = max(0, math.floor(xl.min()) - 2), min(Wl, math.ceil(xl.max()) + 3)
            ly0, ly1 = max(0, math.floor(yl.min()) - 2), min(Hl, math.ceil(yl.max()) + 3)
            if lx0 >= lx1 or ly0 >= ly1:
                return empty
        else:  # the mesh crosses the near plane (or non-integer supersampling): the whole canvas
            lx0, ly0, lx1, ly1 = 0, 0, g.lo_size[0], g.lo_size[1]
            s = 0
        box = (lx0 * s, ly0 * s, (lx1 - lx0) * s, (ly1 - ly0) * s) if s else (0, 0, Wh, Hh)

        data = np.empty((len(verts), 6), dtype=np.float32)
        data[:, :3] = p_cam
        data[:, 3:5] = uv
        data[:, 5] = shade
        idx = np.ascontiguousarray(faces, dtype=np.int32)
        ctx = self.ctx
        vbo = ctx.buffer(data.tobytes())
        ibo = ctx.buffer(idx.tobytes())
        vao = ctx.vertex_array(self._prog, [(vbo, "3f 2f 1f", "in_pos", "in_uv", "in_shade")], ibo)
        try:
            # GL window pixel centres are at +0.5: x_ndc = 2 (x + 0.5) / W - 1 for canvas pixel x
            self._prog["proj"].value = (2 * fx / Wh, 2 * (cx + 0.5) / Wh - 1, 2 * fy / Hh, 2 * (cy + 0.5) / Hh - 1)
            n, f = self.near, self.far
            self._prog["depth_ab"].value = ((f + n) / (f - n), -2 * f * n / (f - n))
            self._prog["tex"].value = 0
            texture.tex.use(location=0)
            vp = (0, 0, Wh, Hh)
            fbo = self._ms_fbo
            fbo.viewport = vp
            fbo.scissor = box
            fbo.use()
            fbo.clear(0.0, _EMPTY_Z, 0.0, 0.0, depth=1.0, viewport=box)
            ctx.enable(moderngl.DEPTH_TEST)
            ctx.disable(moderngl.CULL_FACE | moderngl.BLEND)
            vao.render(moderngl.TRIANGLES)
            # resolve the samples of the box
            ctx.disable(moderngl.DEPTH_TEST)
            self._rs_fbo.viewport = vp
            self._rs_fbo.scissor = box
            self._rs_fbo.use()
            self._ms_col.use(location=1)
            self._resolve["ms"].value = 1
            self._resolve["samples"].value = max(1, self.msaa if self.msaa > 1 else 1)
            self._resolve_vao.render(moderngl.TRIANGLES, vertices=3)
            ra = np.empty((box[3], box[2], 2), dtype=np.float32)
            zz = np.empty((box[3], box[2]), dtype=np.float32)
            self._rs_fbo.read_into(ra, viewport=box, components=2, attachment=0, dtype="f4")
            self._rs_fbo.read_into(zz, viewport=box, components=1, attachment=1, dtype="f4")
            fbo.scissor = None
            self._rs_fbo.scissor = None
        finally:
            vao.release()
            vbo.release()
            ibo.release()
        return self._distort(g, cam, ra, zz, (lx0, ly0, lx1, ly1), s, empty)

    def _distort(self, g: _CamGeom, cam, ra, zz, lbox, s, out: RenderResult) -> RenderResult:
        """Canvas box (canvas-lo pixels ``lbox``; the arrays are at ``s`` x, or the whole hi canvas when
        ``s == 0``) -> the final distorted image, written into ``out``."""
        lx0, ly0, lx1, ly1 = lbox
        Wl, Hl = g.lo_size
        if s > 1:
            h, w = ly1 - ly0, lx1 - lx0
            ra = cv2.resize(ra, (w, h), interpolation=cv2.INTER_AREA)
            zz = zz.reshape(h, s, w, s).min(axis=(1, 3))
        elif s == 0 and g.hi_size != g.lo_size:
            ra = cv2.resize(ra, (Wl, Hl), interpolation=cv2.INTER_AREA)
            zz = cv2.erode(zz, np.ones((3, 3), np.uint8))  # keep the nearest surface through the decimation
            zz = cv2.resize(zz, (Wl, Hl), interpolation=cv2.INTER_NEAREST)
        # final pixels whose lookups can reach the box: the image of the box border through the lens
        if (lx0, ly0, lx1, ly1) == (0, 0, Wl, Hl):
            fx0, fy0, fx1, fy1 = 0, 0, cam.width, cam.height
        else:
            fx0, fy0, fx1, fy1 = _final_box(g, cam, lbox)
            if fx0 >= fx1 or fy0 >= fy1:
                return out
        m1 = g.map1[fy0:fy1, fx0:fx1]
        m2 = g.map2[fy0:fy1, fx0:fx1]
        if lx0 or ly0:
            m1 = m1 - np.array([lx0, ly0], dtype=np.int16)
        res = cv2.remap(ra, m1, m2, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        # depth: min over the 2x2 canvas pixels the bilinear lookup reads, taken at the integer part of the map
        zmin = cv2.erode(
            zz, np.ones((2, 2), np.uint8), anchor=(0, 0), borderType=cv2.BORDER_CONSTANT, borderValue=_EMPTY_Z
        )
        dep = cv2.remap(zmin, m1, None, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=_EMPTY_Z)
        dep[dep >= 1e29] = np.inf
        out.radiance[fy0:fy1, fx0:fx1] = res[..., 0]
        out.alpha[fy0:fy1, fx0:fx1] = np.clip(res[..., 1], 0.0, 1.0)
        out.depth_mm[fy0:fy1, fx0:fx1] = dep
        return out


def _final_box(g: _CamGeom, cam: CameraModel, lbox):
    """Bounding box (x0, y0, x1, y1), exclusive ends, of the final pixels that read canvas-lo box ``lbox``."""
    lx0, ly0, lx1, ly1 = lbox
    n = 48
    tx = np.linspace(lx0 - 1.0, lx1, n)
    ty = np.linspace(ly0 - 1.0, ly1, n)
    pts = np.concatenate(
        [
            np.stack([tx, np.full(n, ly0 - 1.0)], -1),
            np.stack([tx, np.full(n, float(ly1))], -1),
            np.stack([np.full(n, lx0 - 1.0), ty], -1),
            np.stack([np.full(n, float(lx1)), ty], -1),
        ]
    )
    fx, fy, cx, cy = cam.intrinsics[:4]
    a = (pts[:, 0] + g.offset[0] - cx) / fx
    b = (pts[:, 1] + g.offset[1] - cy) / fy
    uvf = cam.project_cam(np.stack([a, b, np.ones_like(a)], -1))
    x0 = max(0, math.floor(uvf[:, 0].min()) - 3)
    y0 = max(0, math.floor(uvf[:, 1].min()) - 3)
    x1 = min(cam.width, math.ceil(uvf[:, 0].max()) + 4)
    y1 = min(cam.height, math.ceil(uvf[:, 1].max()) + 4)
    return x0, y0, x1, y1


_DEFAULT_LIGHTS = None


def _default_lights() -> LightRig:
    global _DEFAULT_LIGHTS
    if _DEFAULT_LIGHTS is None:
        _DEFAULT_LIGHTS = LightRig.studio()
    return _DEFAULT_LIGHTS


# --------------------------------------------------------------------------
# post-processing
# --------------------------------------------------------------------------
def motion_blur(results: list[RenderResult]) -> RenderResult:
    """Average of sub-frame renders (shutter integration): mean radiance and coverage, nearest depth."""
    if not results:
        raise ValueError("motion_blur: no sub-frames")
    rad = np.mean([r.radiance for r in results], axis=0).astype(np.float32)
    alpha = np.mean([r.alpha for r in results], axis=0).astype(np.float32)
    depth = np.min([r.depth_mm for r in results], axis=0).astype(np.float32)
    return RenderResult(rad, alpha, depth)


_BAYER_TO_CV = {  # docs/capture-format.md: RGGB is OpenCV's BayerBG, etc.
    "RGGB": cv2.COLOR_BayerBG2GRAY,
    "BGGR": cv2.COLOR_BayerRG2GRAY,
    "GRBG": cv2.COLOR_BayerGB2GRAY,
    "GBRG": cv2.COLOR_BayerGR2GRAY,
}


def finish(
    radiance,
    alpha,
    background,
    *,
    exposure: float = 1.0,
    blur_sigma: float = 0.5,
    noise_sigma: float = 2.0,
    shot_noise: float = 0.02,
    bayer: str | None = None,
    demosaic: bool = True,
    white_balance=(0.8, 1.0, 0.9),
    rng=None,
) -> np.ndarray:
    """Camera image from a render: composite over ``background`` ((H, W) grey or (H, W, 3) RGB, linear
    [0, 1]), multiply by ``exposure``, defocus Gaussian blur (``blur_sigma`` px), optional Bayer mosaic
    (``bayer`` in RGGB/BGGR/GRBG/GBRG, with per-channel ``white_balance`` gains before the mosaic),
    sensor noise (Gaussian ``noise_sigma`` grey levels plus shot noise of variance ``shot_noise`` x
    level), quantisation to uint8. With ``bayer`` and ``demosaic`` the mosaic is converted back to grey
    by OpenCV (so demosaicing artefacts appear); with ``demosaic=False`` the raw mosaic is returned.
    Returns uint8 (H, W).
    """
    rng = np.random.default_rng() if rng is None else rng
    rad = np.asarray(radiance, dtype=np.float32)
    a = np.asarray(alpha, dtype=np.float32)
    bg = np.asarray(background, dtype=np.float32)
    if bg.shape[:2] != rad.shape:
        raise ValueError(f"background {bg.shape} does not match the render {rad.shape}")
    if bayer not in (None, "none") and bayer not in BAYER_PATTERNS:
        raise ValueError(f"bayer must be one of {BAYER_PATTERNS}")
    if bg.ndim == 3:
        img = rad[..., None] + (1.0 - a)[..., None] * bg
    else:
        img = rad + (1.0 - a) * bg
    img = img * np.float32(exposure * 255.0)
    if blur_sigma and blur_sigma > 0:
        img = cv2.GaussianBlur(img, (0, 0), float(blur_sigma))
    if bayer not in (None, "none"):
        if img.ndim == 2:
            img = np.repeat(img[..., None], 3, axis=2)
        img = img * np.asarray(white_balance, np.float32)[None, None, :]
        img = np.ascontiguousarray(mosaic(img, bayer))
    elif img.ndim == 3:
        img = img @ np.array([0.299, 0.587, 0.114], np.float32)
    var = np.float32(noise_sigma**2) + np.float32(shot_noise) * np.maximum(img, 0)
    if noise_sigma > 0 or shot_noise > 0:
        img = img + np.sqrt(var) * rng.standard_normal(img.shape, dtype=np.float32)
    out = np.clip(np.rint(img), 0, 255).astype(np.uint8)
    if bayer not in (None, "none") and demosaic:
        out = cv2.cvtColor(out, _BAYER_TO_CV[bayer])
    return out


# --------------------------------------------------------------------------
# background plates
# --------------------------------------------------------------------------
STUDIO_WALL_RADIUS_MM = 4500.0
STUDIO_WALL_HEIGHT_MM = 3500.0


def _studio_shell(cam: CameraModel, rng, scale: int = 8) -> np.ndarray:
    """Floor (z = 0) and a cylindrical wall around the Z axis seen by ``cam``: grey float32 (H, W)."""
    W, H = cam.width, cam.height
    w, h = -(-W // scale), -(-H // scale)
    xs = (np.arange(w) + 0.5) * scale - 0.5
    ys = (np.arange(h) + 0.5) * scale - 0.5
    X, Y = np.meshgrid(xs, ys)
    C, d = cam.unproject_world(np.stack([X, Y], axis=-1))
    dx, dy, dz = d[..., 0], d[..., 1], d[..., 2]
    Rw = STUDIO_WALL_RADIUS_MM * rng.uniform(0.9, 1.1)
    # wall: |C_xy + t d_xy| = Rw
    A = dx * dx + dy * dy
    B = 2 * (C[0] * dx + C[1] * dy)
    Cc = C[0] ** 2 + C[1] ** 2 - Rw * Rw
    with np.errstate(invalid="ignore", divide="ignore"):
        t_wall = (-B + np.sqrt(np.maximum(B * B - 4 * A * Cc, 0))) / (2 * A)
        t_floor = np.where(dz < 0, -C[2] / dz, np.inf)
    floor = t_floor < t_wall
    p = C + np.where(floor, t_floor, t_wall)[..., None] * d
    wall_az = np.arctan2(p[..., 1], p[..., 0])
    f_lvl, w_lvl = rng.uniform(0.25, 0.4), rng.uniform(0.45, 0.65)
    r_floor = np.hypot(p[..., 0], p[..., 1])
    img = np.where(
        floor,
        f_lvl * (1.0 - 0.25 * r_floor / Rw) + 0.03 * np.sin(p[..., 0] / 700.0) * np.cos(p[..., 1] / 900.0),
        w_lvl * (0.8 + 0.2 * np.clip(p[..., 2] / STUDIO_WALL_HEIGHT_MM, 0, 1.5))
        + 0.05 * np.sin(3 * wall_az + rng.uniform(0, 6.3)),
    )
    img = np.where(p[..., 2] > STUDIO_WALL_HEIGHT_MM, 0.15 + 0.0 * img, img)  # dark ceiling / rigging
    img = cv2.resize(img.astype(np.float32), (W, H), interpolation=cv2.INTER_LINEAR)
    return img


def _draw_board(arr, rng, centre, sq, nx, ny, ang, shear, persp, lo=0.08, hi=0.9, ss=4):
    """Anti-aliased uncoded checkerboard (nx x ny squares plus a white margin of sq/2) printed in place on
    the grey float image ``arr`` under a mild homography. Returns the image positions of its inner
    X-junctions that fall inside the image, and the outline of the paper (4, 2)."""
    from PIL import Image, ImageDraw  # noqa: PLC0415

    H, W = arr.shape[:2]
    A = np.array([[math.cos(ang), -math.sin(ang)], [math.sin(ang), math.cos(ang)]]) * sq
    A = A @ np.array([[1.0, shear[0]], [0.0, shear[1]]])
    Hm = np.eye(3)
    Hm[:2, :2] = A
    Hm[:2, 2] = centre
    Hm[2, :2] = persp

    def to_img(bx, by):  # board coords (squares, origin at the top-left square corner) -> pixels
        q = np.stack([np.asarray(bx, float) - nx / 2.0, np.asarray(by, float) - ny / 2.0, np.ones(np.size(bx))], -1)
        q = q @ Hm.T
        return q[:, :2] / q[:, 2:3]

    outline = to_img([-0.5, nx + 0.5, nx + 0.5, -0.5], [-0.5, -0.5, ny + 0.5, ny + 0.5])
    x0 = max(0, math.floor(outline[:, 0].min()) - 1)
    y0 = max(0, math.floor(outline[:, 1].min()) - 1)
    x1 = min(W, math.ceil(outline[:, 0].max()) + 2)
    y1 = min(H, math.ceil(outline[:, 1].max()) + 2)
    if x1 <= x0 or y1 <= y0:
        return np.zeros((0, 2)), outline
    w, h = x1 - x0, y1 - y0

    def poly(p):  # image pixels -> supersampled local canvas (pixel-area convention)
        return [tuple(v) for v in ((p - [x0, y0]) + 0.5) * ss]

    cover = Image.new("L", (w * ss, h * ss), 0)
    ImageDraw.Draw(cover).polygon(poly(outline), fill=255)
    ink = Image.new("L", (w * ss, h * ss), 0)
    di = ImageDraw.Draw(ink)
    for j in range(ny):
        for i in range(nx):
            if (i + j) % 2 == 0:
                di.polygon(poly(to_img([i, i + 1, i + 1, i], [j, j, j + 1, j + 1])), fill=255)
    cov = cv2.resize(np.asarray(cover, np.float32) / 255.0, (w, h), interpolation=cv2.INTER_AREA)
    dark = cv2.resize(np.asarray(ink, np.float32) / 255.0, (w, h), interpolation=cv2.INTER_AREA)
    paper = cov * hi - dark * (hi - lo)
    reg = arr[y0:y1, x0:x1]
    reg[...] = reg * (1.0 - cov) + paper
    gx, gy = np.meshgrid(np.arange(1, nx), np.arange(1, ny))
    xy = to_img(gx.ravel(), gy.ravel())
    ok = (xy[:, 0] >= 0) & (xy[:, 0] <= W - 1) & (xy[:, 1] >= 0) & (xy[:, 1] <= H - 1)
    return xy[ok], outline


def make_background(cam: CameraModel, seed: int = 0, distractors: bool = True, colour: bool = False, font=None):
    """A clean plate of the studio seen by ``cam``: floor and wall shading, clutter shapes, printed text
    (words and code-like letter pairs from the suit alphabet) and, with ``distractors``, hard corner-like
    structures: printed uncoded checkerboards of various sizes, L/T junctions and crosses.

    Deterministic from ``seed`` (and the camera's size and pose). Returns ``(image, xjunctions_xy)``:
    float32 (H, W) grey (``colour=True``: (H, W, 3) RGB) linear in [0, 1], and the (K, 2) pixel positions
    of the checkerboard X-junctions drawn (a detector's hits there are known false positives).
    """
    from PIL import Image, ImageDraw, ImageFont  # noqa: PLC0415

    font = font or DEFAULT_FONT
    if not os.path.isfile(font):
        raise FileNotFoundError(f"font not found: {font}")
    rng = np.random.default_rng([int(seed), 0x57D0])
    W, H = cam.width, cam.height
    sc = max(W, H) / 1280.0
    shell = cv2.convertScaleAbs(_studio_shell(cam, rng), alpha=255.0)  # uint8, saturating
    tint = rng.uniform(0.85, 1.15, size=3) if colour else np.ones(3)
    if colour:
        base = np.stack([cv2.convertScaleAbs(shell, alpha=float(t)) for t in tint], axis=-1)
        img = Image.fromarray(base, "RGB")
    else:
        img = Image.fromarray(shell, "L").convert("RGB")
    dr = ImageDraw.Draw(img)

    def col(lo=0.05, hi=0.95):
        g = rng.uniform(lo, hi)
        c = g * (1 + (rng.uniform(-0.4, 0.4, size=3) if colour else np.zeros(3)))
        return tuple(int(255 * min(1, max(0, v))) for v in c)

    for _ in range(int(rng.integers(30, 50))):  # clutter
        kind = int(rng.integers(0, 4))
        cx, cy = rng.uniform(0, W), rng.uniform(0, H)
        sz = rng.uniform(15, 200) * sc
        if kind == 0:
            dr.rectangle([cx, cy, cx + sz * rng.uniform(0.2, 1), cy + sz * rng.uniform(0.2, 1)], fill=col())
        elif kind == 1:
            dr.ellipse([cx, cy, cx + sz * rng.uniform(0.2, 1), cy + sz * rng.uniform(0.2, 1)], fill=col())
        elif kind == 2:
            pts = [(cx + rng.uniform(-sz, sz), cy + rng.uniform(-sz, sz)) for _ in range(int(rng.integers(3, 7)))]
            dr.polygon(pts, fill=col())
        else:
            dr.line(
                [cx, cy, cx + rng.uniform(-sz, sz) * 2, cy + rng.uniform(-sz, sz) * 2],
                fill=col(),
                width=max(1, int(rng.integers(2, 12) * sc / 2)),
            )
    words = ["EXIT", "STUDIO 4", "NO ENTRY", "QUIET PLEASE", "LOADING DOCK", "MIND THE CABLES", "CAM 12", "TAKE 3"]
    fonts: dict = {}

    def get_font(px):
        px = max(6, int(px))
        if px not in fonts:
            fonts[px] = ImageFont.truetype(font, px)
        return fonts[px]

    for _ in range(int(rng.integers(6, 12))):  # text
        txt = words[int(rng.integers(0, len(words)))] if rng.random() < 0.4 else _code_pair(rng)
        f = get_font(rng.uniform(10, 50) * sc)
        dr.text((rng.uniform(0, W * 0.95), rng.uniform(0, H * 0.95)), txt, fill=col(0.0, 1.0), font=f)
    if distractors:  # junction-like line structures
        for _ in range(int(rng.integers(8, 16))):
            cx, cy = rng.uniform(0, W), rng.uniform(0, H)
            L = rng.uniform(10, 60) * sc
            wdt = max(1, int(rng.uniform(1, 6) * sc / 2))
            a = rng.uniform(0, np.pi)
            u = np.array([math.cos(a), math.sin(a)]) * L
            v = np.array([-math.sin(a), math.cos(a)]) * L * rng.uniform(0.6, 1.0)
            c = np.array([cx, cy])
            kind = int(rng.integers(0, 3))
            fill = col(0.0, 0.3) if rng.random() < 0.5 else col(0.7, 1.0)
            if kind == 0:  # L
                dr.line([tuple(c + u), tuple(c), tuple(c + v)], fill=fill, width=wdt)
            elif kind == 1:  # T
                dr.line([tuple(c - u), tuple(c + u)], fill=fill, width=wdt)
                dr.line([tuple(c), tuple(c + v)], fill=fill, width=wdt)
            else:  # cross
                dr.line([tuple(c - u), tuple(c + u)], fill=fill, width=wdt)
                dr.line([tuple(c - v), tuple(c + v)], fill=fill, width=wdt)
    if colour:
        arr = np.asarray(img, dtype=np.float32) * np.float32(1.0 / 255.0)
    else:
        arr = np.asarray(img.convert("L"), dtype=np.float32) * np.float32(1.0 / 255.0)
    xj = [np.zeros((0, 2))]
    if distractors:
        for _ in range(int(rng.integers(2, 5))):  # printed uncoded checkerboards
            nx, ny = int(rng.integers(4, 9)), int(rng.integers(3, 7))
            sq = rng.uniform(8, 40) * sc
            centre = np.array([rng.uniform(0.05, 0.95) * W, rng.uniform(0.05, 0.95) * H])
            shear = (rng.uniform(-0.2, 0.2), rng.uniform(0.6, 1.0))
            persp = rng.uniform(-0.01, 0.01, size=2)  # per square
            ang = math.radians(rng.uniform(-40, 40))
            if colour:
                plane = arr.mean(axis=2)
                before = plane.copy()
                pts, outline = _draw_board(plane, rng, centre, sq, nx, ny, ang, shear, persp)
                arr += (plane - before)[..., None]
            else:
                pts, outline = _draw_board(arr, rng, centre, sq, nx, ny, ang, shear, persp)
            # a board printed over an earlier one hides its junctions
            ol = outline.astype(np.float32).reshape(-1, 1, 2)
            xj = [q[[cv2.pointPolygonTest(ol, (float(a), float(b)), True) < -2.0 for a, b in q]] for q in xj]
            xj.append(pts)
    np.clip(arr, 0.0, 1.0, out=arr)
    return arr, np.concatenate(xj).astype(np.float64).reshape(-1, 2)


def _code_pair(rng) -> str:
    return ALPHABET[int(rng.integers(0, len(ALPHABET)))] + ALPHABET[int(rng.integers(0, len(ALPHABET)))]
