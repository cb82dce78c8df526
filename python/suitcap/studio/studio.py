"""The synthetic capture studio: ``suitcap studio --preset tiny|demo|bench --seed S --out DIR``.

An anny actor wearing a generated suit, moved by a keyframed motion with
breathing, muscle bulges and soft-tissue jiggle on top of skinning, rendered
from a calibrated virtual rig of mrcal cameras, with exact 2D and 3D truth.
The output folder is a capture the pipeline reads (``suitcap-run``) and the
scorer scores (``suitcap eval``).  Layout and every convention:
docs/capture-format.md ("Studio captures"); design: docs/studio.md.

Public API: :func:`generate`, :data:`PRESETS`, :func:`resolve_params`.
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from concurrent.futures import ThreadPoolExecutor

import cv2
import numpy as np

from ..outdir import prepare_out_dir
from ..synth.cameramodel import atomic_write_bytes
from . import body as bodymod
from . import deform as deformmod
from . import suitgen

VISIBLE_MARGIN_PX = 3.0
FACING_VISIBLE_COS = 0.25  # below: grazing -> "ambiguous"
OCCLUSION_TOL_MM = 15.0  # a surface this much nearer than the corner occludes it
OCCLUDER_NEAR_PX = 3  # an occluder within this many pixels makes the corner "ambiguous"

COMMON = dict(
    suit="auto",  # auto | medium | small
    actor="random",  # random | a phenotype mapping
    motion="calisthenics",
    motion_start_s=2.0,
    fps=30.0,
    styles="train",  # train | heldout | all | comma-separated style names
    cameras=16,
    keep_cameras=None,  # None, or N: only the first N (neighbouring) cameras of the ring are rendered
    radius_mm=2000.0,
    width=4000,
    height=2160,
    focal_px=2000.0,  # 1 px ~ 1 mm at 2 m, as in the paper (the rig default, 1807 px, frames more margin)
    lensmodel="LENSMODEL_OPENCV8",
    distortion=1.0,
    crop=None,  # None, or [w, h]: each camera is cut to a w x h window around the actor's torso
    msaa=4,
    supersample=1.0,
    anisotropy=1.0,  # texture anisotropic filtering; 1 = off (llvmpipe's moves features, docs/studio.md)
    motion_blur=1,  # sub-frame renders per image (1 = none)
    shutter_s=0.002,
    blur=0.6,
    noise=2.0,
    shot_noise=0.02,
    exposure=[0.85, 1.15],
    bayer="none",
    distractors=True,
    deformation=["breathing", "muscle", "jiggle"],
    deformation_scale=1.0,
    calib_frames=0,
    calib_board=dict(inner_cols=10, inner_rows=10, square_mm=80.0),
    tex_per_mm=4.0,
    frames=2,
)

PRESETS = {
    "tiny": dict(COMMON, cameras=16, keep_cameras=3, crop=[640, 480], frames=2, motion_blur=1, calib_frames=0),
    "demo": dict(COMMON, cameras=16, frames=2),
    "bench": dict(COMMON, cameras=16, frames=30, calib_frames=30),
}


class StudioError(ValueError):
    """Bad studio parameters (the message names the parameter)."""


def _log(progress, msg):
    if progress:
        print(f"studio: {msg}", file=sys.stderr, flush=True)


def resolve_params(preset: str, overrides: dict | None = None) -> dict:
    if preset not in PRESETS:
        raise StudioError(f"preset {preset!r}: unknown (known: {', '.join(PRESETS)})")
    p = json.loads(json.dumps(PRESETS[preset]))
    for k, v in (overrides or {}).items():
        if k not in p:
            raise StudioError(f"parameter {k!r}: unknown (known: {', '.join(sorted(p))})")
        p[k] = v
    _check(p)
    return p


def _num(p, k, lo=None, hi=None, integer=False):
    v = p[k]
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise StudioError(f"parameter {k}: expected a number, got {v!r}")
    if not math.isfinite(v) or (integer and int(v) != v):
        raise StudioError(f"parameter {k}: expected {'an integer' if integer else 'a finite number'}, got {v!r}")
    if (lo is not None and v < lo) or (hi is not None and v > hi):
        raise StudioError(f"parameter {k}: must be in [{lo}, {hi}], got {v!r}")
    if integer:
        p[k] = int(v)


def _check(p):
    _num(p, "cameras", 1, 64, True)
    if p["keep_cameras"] is not None:
        _num(p, "keep_cameras", 1, p["cameras"], True)
    _num(p, "frames", 1, 100000, True)
    _num(p, "width", 16, 16384, True)
    _num(p, "height", 16, 16384, True)
    _num(p, "radius_mm", 500, 20000)
    _num(p, "fps", 1, 1000)
    _num(p, "motion_start_s", 0, 1e6)
    _num(p, "msaa", 1, 16, True)
    _num(p, "supersample", 0.5, 4)
    _num(p, "anisotropy", 1, 16)
    _num(p, "motion_blur", 1, 16, True)
    _num(p, "shutter_s", 0, 1)
    _num(p, "blur", 0, 10)
    _num(p, "noise", 0, 50)
    _num(p, "shot_noise", 0, 1)
    _num(p, "distortion", 0, 5)
    _num(p, "deformation_scale", 0, 10)
    _num(p, "calib_frames", 0, 100000, True)
    _num(p, "tex_per_mm", 1, 8)
    if p["focal_px"] is not None:
        _num(p, "focal_px", 10, 1e6)
    if p["suit"] not in ("auto", *suitgen.SUIT_PRESETS):
        raise StudioError(f"parameter suit: {p['suit']!r} unknown (auto, {', '.join(suitgen.SUIT_PRESETS)})")
    if p["bayer"] not in ("none", "RGGB", "BGGR", "GRBG", "GBRG"):
        raise StudioError(f"parameter bayer: {p['bayer']!r} unknown (none, RGGB, BGGR, GRBG, GBRG)")
    e = p["exposure"]
    if not (isinstance(e, list) and len(e) == 2 and all(isinstance(x, (int, float)) for x in e) and 0 < e[0] <= e[1]):
        raise StudioError(f"parameter exposure: expected [min, max] with 0 < min <= max, got {e!r}")
    if p["crop"] is not None:
        c = p["crop"]
        if not (isinstance(c, list) and len(c) == 2 and all(isinstance(x, int) and x >= 16 for x in c)):
            raise StudioError(f"parameter crop: expected [width, height] (integers >= 16) or null, got {c!r}")
        if c[0] > p["width"] or c[1] > p["height"]:
            raise StudioError(f"parameter crop: {c} larger than the {p['width']}x{p['height']} sensor")
    if not isinstance(p["deformation"], list):
        raise StudioError("parameter deformation: expected a list of breathing, muscle, jiggle")
    for d in p["deformation"]:
        if d not in ("breathing", "muscle", "jiggle"):
            raise StudioError(f"parameter deformation: {d!r} unknown (breathing, muscle, jiggle)")
    if p["actor"] != "random":
        try:
            bodymod.check_phenotype(p["actor"], "parameter actor")
        except ValueError as ex:
            raise StudioError(str(ex)) from None
    from . import motion as motionmod

    if p["motion"] not in motionmod.list_motions():
        raise StudioError(f"parameter motion: {p['motion']!r} unknown (known: {', '.join(motionmod.list_motions())})")


def random_actor(seed: int) -> dict:
    """A phenotype drawn from the seed: both sexes, adult ages, a spread of weights and heights."""
    rng = np.random.default_rng([seed, 0xAC7])
    return {
        "gender": float(rng.choice([rng.uniform(0.0, 0.2), rng.uniform(0.8, 1.0)])),
        "age": float(rng.uniform(0.35, 0.75)),
        "muscle": float(rng.uniform(0.3, 0.7)),
        "weight": float(rng.uniform(0.3, 0.7)),
        "height": float(rng.uniform(0.3, 0.7)),
        "proportions": float(rng.uniform(0.4, 0.6)),
    }


def choose_suit_size(rest_v: np.ndarray) -> str:
    """The suit that fits: by body height (small below 1.66 m)."""
    h = float(rest_v[:, 2].max() - rest_v[:, 2].min())
    return "small" if h < 1660.0 else "medium"


def _select_styles(spec: str) -> list[str]:
    from . import glyphs

    if spec in ("train", "heldout"):
        return glyphs.list_styles(spec)
    if spec == "all":
        return glyphs.list_styles()
    names = [s.strip() for s in str(spec).split(",") if s.strip()]
    for n in names:
        glyphs.get_style(n)  # raises with the available names
    if not names:
        raise StudioError("parameter styles: empty")
    return names


_OWNED = ("suit.json", "capture.json", "rig", "images", "truth", "suit", "calib")


def _prepare_out(out_dir: str, force: bool) -> None:
    try:
        prepare_out_dir(out_dir, _OWNED, force, "use --force to replace a studio capture")
    except FileExistsError as e:
        raise StudioError(str(e)) from None


def _write_bytes(path: str, data: bytes) -> None:
    os.makedirs(os.path.dirname(path), exist_ok=True)
    atomic_write_bytes(path, data)


def _write_json(path: str, obj) -> None:
    _write_bytes(path, (json.dumps(obj, separators=(",", ":")) + "\n").encode())


def _write_npy(path: str, arr: np.ndarray) -> None:
    import io

    buf = io.BytesIO()
    np.save(buf, arr)
    _write_bytes(path, buf.getvalue())


def _write_png(path: str, img: np.ndarray, compression: int = 1) -> None:
    ok, buf = cv2.imencode(".png", img, [cv2.IMWRITE_PNG_COMPRESSION, compression])
    if not ok:
        raise RuntimeError(f"PNG encoding failed for {path}")
    _write_bytes(path, buf.tobytes())


def _crop_rig(rig: dict, crop, actor_mid: np.ndarray) -> dict:
    from .rig import zoom_camera

    w, h = crop
    out = {}
    for name, cam in rig.items():
        u, v = cam.project(actor_mid[None])[0]
        x0 = int(np.clip(round(u - w / 2), 0, cam.width - w))
        y0 = int(np.clip(round(v - h / 2), 0, cam.height - h))
        out[name] = zoom_camera(cam, crop=(x0, y0, w, h), name=name)
    return out


def corner_visibility(cam, xyz: np.ndarray, normals: np.ndarray, res) -> tuple[np.ndarray, np.ndarray, dict]:
    """Per corner: image xy, state ("visible" | "ambiguous" | "hidden") and the reasons.

    visible   = in front, facing the camera with cos >= FACING_VISIBLE_COS, inside the image with a
                VISIBLE_MARGIN_PX margin, no surface nearer than OCCLUSION_TOL_MM at the corner's pixel
                nor within OCCLUDER_NEAR_PX pixels of it;
    ambiguous = in front, facing (cos > 0), inside the margin, not occluded at its pixel, but grazing
                (cos < FACING_VISIBLE_COS) or an occluder within OCCLUDER_NEAR_PX pixels;
    hidden    = everything else.
    """
    pc = cam.world_to_cam(xyz)
    z = pc[:, 2]
    xy = cam.project(xyz)
    view = cam.centre[None, :] - xyz
    cosang = np.einsum("ij,ij->i", normals, view) / np.maximum(np.linalg.norm(view, axis=1), 1e-9)
    W, H = cam.width, cam.height
    m = VISIBLE_MARGIN_PX
    inside = (
        (z > 1.0)
        & np.isfinite(xy).all(1)
        & (xy[:, 0] >= m)
        & (xy[:, 0] <= W - 1 - m)
        & (xy[:, 1] >= m)
        & (xy[:, 1] <= H - 1 - m)
    )
    d0 = np.full(len(xyz), np.inf)
    dn = np.full(len(xyz), np.inf)
    idx = np.flatnonzero(inside & (cosang > 0))
    if len(idx):
        d0[idx] = res.depth_at(xy[idx], radius=0)
        dn[idx] = res.depth_at(xy[idx], radius=OCCLUDER_NEAR_PX)
    occluded = d0 < z - OCCLUSION_TOL_MM
    near_occ = dn < z - OCCLUSION_TOL_MM
    base = inside & (cosang > 0) & ~occluded
    visible = base & (cosang >= FACING_VISIBLE_COS) & ~near_occ
    state = np.where(visible, "visible", np.where(base, "ambiguous", "hidden"))
    return xy, state, {"cos": cosang, "inside": inside, "occluded": occluded}


def generate(out_dir, preset: str = "demo", seed: int = 0, overrides: dict | None = None, force=False, progress=True):
    """Render a studio capture into ``out_dir``; returns the capture summary (also capture.json)."""
    from . import glyphs  # noqa: F401  (fail early if fonts are missing)
    from . import motion as motionmod
    from .render import LightRig, Renderer, finish, make_background, motion_blur
    from .rig import make_ring_rig, write_rig

    t_start = time.time()
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise StudioError(f"seed: expected a non-negative integer, got {seed!r}")
    p = resolve_params(preset, overrides)
    out_dir = os.fspath(out_dir)
    _prepare_out(out_dir, force)
    timings = {}

    # --- actor ------------------------------------------------------------
    t0 = time.time()
    _log(progress, "loading the anny body model (the first run builds a ~800 MB cache, ~1 min)")
    model = bodymod.load_model()
    actor = random_actor(seed) if p["actor"] == "random" else bodymod.check_phenotype(p["actor"])
    rest_v, _ = bodymod.rest_mesh(actor)
    rest_bones = bodymod.rest_bone_poses(actor)
    tm = bodymod.template()
    size = choose_suit_size(rest_v) if p["suit"] == "auto" else p["suit"]
    timings["body_s"] = time.time() - t0

    # --- suit ---------------------------------------------------------------
    t0 = time.time()
    styles = _select_styles(p["styles"])
    design = suitgen.design_suit(size, seed=seed)
    design.tex_per_mm = float(p["tex_per_mm"])
    suitgen.layout_atlas(design)
    texture = suitgen.draw_texture(design, styles, seed=seed)
    rmesh = suitgen.render_mesh(design)
    ref_v, _ = bodymod.rest_mesh(design.reference)
    ref_corners = suitgen.corner_points(design, ref_v)
    _write_json(os.path.join(out_dir, "suit.json"), suitgen.suit_json(design, ref_corners))
    _write_json(os.path.join(out_dir, "suit", "topology.json"), suitgen.topology_json(design))
    _write_png(os.path.join(out_dir, "suit", "texture.png"), texture, compression=3)
    for pnl in design.panels:
        _write_bytes(
            os.path.join(out_dir, "suit", "panels", f"{pnl.name}.svg"), suitgen.panel_svg(design, pnl, texture).encode()
        )
    timings["suit_s"] = time.time() - t0
    _log(progress, f"suit {design.name}: {design.num_corners} corners, {len(design.codes)} codes, {len(styles)} styles")

    # --- motion and deformation ---------------------------------------------
    t0 = time.time()
    F = p["frames"]
    fps = float(p["fps"])
    start = int(round(p["motion_start_s"] * fps))
    mot = motionmod.make_motion(p["motion"], F, fps=fps, seed=seed, start=start)
    verts, bones = motionmod.body_vertices_world_mm(model, mot, actor)
    rest_n = bodymod.vertex_normals(rest_v, tm.faces)
    regions = deformmod.make_regions(rest_v, rest_n, rest_bones, actor["gender"])
    dparams = deformmod.DeformParams.from_seed(seed, p["deformation_scale"], tuple(p["deformation"]))
    disp = deformmod.displacements(
        regions, rest_n, mot.rotvec, bones, fps, start / fps, dparams, rest_bones, actor["weight"]
    )
    verts = verts + deformmod.skin_displacements(disp["total"], bones, rest_bones)
    if p["motion_blur"] > 1:
        nxt = motionmod.make_motion(p["motion"], 1, fps=fps, seed=seed, start=start + F)
        vn, bn = motionmod.body_vertices_world_mm(model, nxt, actor)
        dn = deformmod.displacements(
            regions, rest_n, nxt.rotvec, bn, fps, (start + F) / fps, dparams, rest_bones, actor["weight"]
        )
        verts_next = np.concatenate([verts[1:], vn + deformmod.skin_displacements(dn["total"][-1:], bn, rest_bones)])
    corner_xyz = suitgen.corner_points(design, verts)  # (F, C, 3)
    corner_disp = suitgen.corner_points(design, disp["total"])
    ignore_xyz = suitgen.corner_points(design.ignore, verts)
    timings["motion_s"] = time.time() - t0

    # --- rig ----------------------------------------------------------------
    rig = make_ring_rig(
        count=p["cameras"],
        radius_mm=p["radius_mm"],
        width=p["width"],
        height=p["height"],
        focal_px=p["focal_px"],
        lensmodel=p["lensmodel"],
        distortion=p["distortion"],
        seed=seed,
    )
    if p["keep_cameras"] is not None:
        rig = {n: rig[n] for n in sorted(rig)[: p["keep_cameras"]]}
    if p["crop"] is not None:
        torso = suitgen.corner_points(design, verts[:1])[0].mean(0)
        rig = _crop_rig(rig, p["crop"], torso)
    write_rig(rig, os.path.join(out_dir, "rig"))
    names = sorted(rig)
    _write_npy(os.path.join(out_dir, "truth", "mesh", "faces.npy"), tm.faces.astype(np.int32))

    # --- render -------------------------------------------------------------
    t0 = time.time()
    renderer = Renderer(msaa=p["msaa"], anisotropy=p["anisotropy"])
    tex = renderer.texture(texture)
    uv_gl = np.stack([rmesh.uv[:, 0], 1.0 - rmesh.uv[:, 1]], 1)
    lights = LightRig.studio(seed=seed)
    rng = np.random.default_rng([seed, 0x1A6E])
    exposure = {n: float(rng.uniform(*p["exposure"])) for n in names}
    backgrounds = {}
    sq_px = {n: [] for n in names}
    pool = ThreadPoolExecutor(max_workers=2)
    pending = []
    n_img = F * len(names)
    done = 0
    t_render = 0.0
    frame_s = []
    t_frame = time.time()
    for f in range(F):
        vr = verts[f][rmesh.vertex]
        nrm = bodymod.vertex_normals(verts[f], tm.faces)
        cn = suitgen.corner_points(design, nrm[None])[0]
        cn /= np.maximum(np.linalg.norm(cn, axis=1, keepdims=True), 1e-12)
        in_ = suitgen.corner_points(design.ignore, nrm[None])[0] if design.ignore else np.zeros((0, 3))
        frame_truth = {
            "format": "suitcap.studio-frame-truth",
            "version": 1,
            "frame": f,
            "time_s": (start + f) / fps,
            "corners": [
                {
                    "id": i,
                    "xyz_mm": [round(float(x), 4) for x in corner_xyz[f, i]],
                    "disp_mm": [round(float(x), 4) for x in corner_disp[f, i]],
                }
                for i in range(design.num_corners)
            ],
            "breath_signal": float(disp["breath_signal"][f]),
            "pose": {
                "root_translation_mm": mot.root_translation_mm[f].tolist(),
                "root_rotvec": mot.root_rotvec[f].tolist(),
                "joint_rotvec": {
                    lab: [round(float(x), 6) for x in mot.rotvec[f, k]]
                    for k, lab in enumerate(tm.bone_labels)
                    if np.any(mot.rotvec[f, k] != 0)
                },
            },
        }
        _write_json(os.path.join(out_dir, "truth", "frames", f"{f:06d}.json"), frame_truth)
        _write_npy(os.path.join(out_dir, "truth", "mesh", f"{f:06d}.npy"), verts[f].astype(np.float32))
        for n in names:
            cam = rig[n]
            tr = time.time()
            if n not in backgrounds:
                backgrounds[n] = make_background(cam, seed=seed * 1000 + names.index(n), distractors=p["distractors"])
            bg, bg_xj = backgrounds[n]
            if p["motion_blur"] > 1:
                subs = []
                for k in range(p["motion_blur"]):
                    a = (k / (p["motion_blur"] - 1) - 0.5) * p["shutter_s"] * fps
                    va = verts[f] + a * (verts_next[f] - verts[f]) if a >= 0 else verts[f]
                    subs.append(renderer.render(cam, va[rmesh.vertex], rmesh.faces, uv_gl, tex, lights=lights))
                res = motion_blur(subs)
            else:
                res = renderer.render(cam, vr, rmesh.faces, uv_gl, tex, lights=lights, supersample=p["supersample"])
            t_render += time.time() - tr
            xy, state, _ = corner_visibility(cam, corner_xyz[f], cn, res)
            ixy, istate, _ = corner_visibility(cam, ignore_xyz[f], in_, res) if len(in_) else (np.zeros((0, 2)), [], 0)
            ign = [xy_.tolist() for xy_, s in zip(ixy, istate, strict=True) if s != "hidden"]
            # background X-junctions not covered by the actor
            for q in bg_xj:
                xi, yi = int(round(q[0])), int(round(q[1]))
                if 0 <= xi < cam.width and 0 <= yi < cam.height and res.alpha[yi, xi] < 0.01:
                    ign.append([float(q[0]), float(q[1])])
            # ambiguous corners are listed as ignore points too (neither TP nor FP for old scorers)
            squares = []
            for c in design.codes:
                st = [state[i] for i in c["corners"]]
                sstate = "visible" if all(s == "visible" for s in st) else ("hidden" if "hidden" in st else "ambiguous")
                squares.append(
                    {"code": c["code"], "corners": c["corners"], "fully_visible": sstate == "visible", "state": sstate}
                )
                if sstate == "visible":
                    q = xy[c["corners"]]
                    sq_px[n].append(float(np.mean(np.linalg.norm(q - np.roll(q, 1, axis=0), axis=1))))
            img_truth = {
                "format": "suitcap.studio-image-truth",
                "version": 1,
                "camera": n,
                "frame": f,
                "width": cam.width,
                "height": cam.height,
                "corners": [
                    {
                        "id": i,
                        "xy": [round(float(xy[i, 0]), 4), round(float(xy[i, 1]), 4)],
                        "visible": bool(state[i] == "visible"),
                        "state": str(state[i]),
                    }
                    for i in range(design.num_corners)
                ],
                "squares": squares,
                "ignore_xy": ign,
            }
            img_rng = np.random.default_rng([seed, f, names.index(n), 0x5E5])

            def work(res=res, bg=bg, n=n, f=f, img_truth=img_truth, img_rng=img_rng):
                img = finish(
                    res.radiance,
                    res.alpha,
                    bg,
                    exposure=exposure[n],
                    blur_sigma=p["blur"],
                    noise_sigma=p["noise"],
                    shot_noise=p["shot_noise"],
                    bayer=None if p["bayer"] == "none" else p["bayer"],
                    rng=img_rng,
                )
                _write_png(os.path.join(out_dir, "images", n, f"{f:06d}.png"), img)
                _write_json(os.path.join(out_dir, "truth", "images", n, f"{f:06d}.json"), img_truth)

            pending.append(pool.submit(work))
            while len(pending) > 4:
                pending.pop(0).result()
            done += 1
            if n == names[-1]:
                frame_s.append(time.time() - t_frame)
                t_frame = time.time()
            if progress and (done == n_img or done % max(1, len(names) // 2) == 0):
                el = time.time() - t0
                rate = done / max(el, 1e-9)
                _log(progress, f"rendered {done}/{n_img} images, {rate:.2f} img/s, ETA {(n_img - done) / rate:.0f} s")
    for fu in pending:
        fu.result()
    pool.shutdown()
    timings["render_s"] = time.time() - t0
    timings["gl_render_s"] = t_render
    timings["frame_s"] = frame_s  # wall time per frame (all cameras; the first includes per-camera set-up)

    # --- actor truth ------------------------------------------------------
    rest_corners = suitgen.corner_points(design, rest_v)
    breath_field = regions.chest * dparams.chest_mm + regions.belly * dparams.belly_mm
    breath_c = suitgen.corner_points(design, (breath_field[:, None] * rest_n)[None])[0]
    _write_json(
        os.path.join(out_dir, "truth", "actor.json"),
        {
            "format": "suitcap.studio-actor",
            "version": 1,
            "phenotype": actor,
            "suit_size": size,
            "height_mm": float(rest_v[:, 2].max() - rest_v[:, 2].min()),
            "rest_corners_mm": [[round(float(x), 4) for x in c] for c in rest_corners],
            "breath_amplitude_mm": [[round(float(x), 4) for x in c] for c in breath_c],
            "deformation": {k: v for k, v in vars(dparams).items() if k != "extra"},
            "motion": {"name": p["motion"], "start_frame": start, "fps": fps, "frames": F},
        },
    )

    # --- calibration sequence -------------------------------------------------
    if p["calib_frames"] > 0:
        from .calibseq import render_calibration

        t0 = time.time()
        render_calibration(
            os.path.join(out_dir, "calib"),
            rig,
            frames=p["calib_frames"],
            board=p["calib_board"],
            seed=seed,
            progress=progress,
            renderer=renderer,
        )
        timings["calib_s"] = time.time() - t0

    allsq = [x for n in names for x in sq_px[n]]
    timings["total_s"] = time.time() - t_start
    summary = {
        "format": "suitcap.capture",
        "version": 1,
        "generator": "suitcap.studio",
        "preset": preset,
        "seed": seed,
        "params": p,
        "image_pattern": "images/{camera}/{frame}.png",
        "frame_digits": 6,
        "image_format": "png8",
        "bayer": p["bayer"],
        "cameras": names,
        "frames": list(range(F)),
        "width": rig[names[0]].width,
        "height": rig[names[0]].height,
        "fps": fps,
        "suit": {"name": design.name, "size": size, "corners": design.num_corners, "codes": len(design.codes)},
        "actor": actor,
        "styles": styles,
        "exposure": exposure,
        "square_px_median": {n: (float(np.median(v)) if v else None) for n, v in sq_px.items()},
        "square_px_max": {n: (float(np.max(v)) if v else None) for n, v in sq_px.items()},
        "square_px_percentiles": {str(q): float(np.percentile(allsq, q)) for q in (1, 5, 50, 95, 99)} if allsq else {},
        "timings": timings,
        "render_s_per_image": timings["render_s"] / n_img,
    }
    _write_json(os.path.join(out_dir, "capture.json"), summary)
    _log(
        progress,
        f"done: {n_img} images in {timings['render_s']:.1f} s ({timings['render_s'] / n_img:.3f} s/image), "
        f"total {timings['total_s']:.1f} s",
    )
    return summary
