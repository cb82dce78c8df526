#!/usr/bin/python3
"""The mrcal solve of ``suitcap calibrate``, run as a subprocess by Debian's /usr/bin/python3.

Debian's python3-mrcal is built against numpy 1.24 and cannot be imported into suitcap's numpy-2 venv, so
:mod:`suitcap.calibrate.solve` writes the board observations to an ``.npz`` plus an options JSON and runs
this script. It imports only mrcal, numpy, numpysane and the numpy-only :mod:`_align` next to it (never the
suitcap package).

Usage: ``/usr/bin/python3 _mrcal_solve.py INPUTS.npz OPTIONS.json OUTDIR``

INPUTS.npz
    observations (Nobs, H, W, 3) x, y, weight (weight < 0: corner not detected); indices_frame_camera
    (Nobs, 2) int32, sorted by frame then camera, frames 0..Nframes-1 without gaps; imagersizes (Ncam, 2).
OPTIONS.json
    names, lensmodel, focal_px (list), square_mm, board_cols, board_rows, outlier_rejection, board_warp,
    regularization, uncertainty_distance_mm (null: per camera, the median distance of its board
    observations), uncertainty_grid (points across), align_centres (Ncam x 3 with null rows, or null),
    world_board_frame (int or null), note.
OUTDIR (must exist)
    ``<name>.cameramodel`` (mrcal, with optimization_inputs so mrcal-show-projection-uncertainty works),
    ``solve.npz`` (residuals, weights, poses, uncertainty grids) and ``solve.json`` (figures), written last.

The solve follows mrcal-calibrate-cameras (which refuses more than 10 cameras, hence this script):
seed_stereographic; LENSMODEL_STEREOGRAPHIC geometry, then geometry + core; the target lens model with
outlier rejection; finally the board warp (``calobject_warp``). mrcal's reference frame is camera 0; the
extrinsics written are then moved into the world frame chosen by the options (a rigid fit of the camera
centres to ``align_centres``, or the board of frame ``world_board_frame``).
"""

import json
import os
import re
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _align import fit_rigid  # noqa: E402


def log(msg):
    print(f"[calibrate] {msg}", file=sys.stderr, flush=True)


class SolveError(Exception):
    pass


def expand_intrinsics(lensmodel, intrinsics_data, rng):
    import mrcal

    nnew = mrcal.lensmodel_num_params(lensmodel) - intrinsics_data.shape[-1]
    new = (rng.random((len(intrinsics_data), nnew)) - 0.5) * 2e-6
    m = re.search("OPENCV([0-9]+)", lensmodel)
    if m and int(m.group(1)) >= 8:
        # keep the rational (denominator) coefficients k4..k6 near 0 so the radial scale is never ~0/0
        # (mrcal-calibrate-cameras intends the same; its 2.2 code indexes cameras instead of columns)
        new[:, 5:8] *= 1e-3
    return np.concatenate([intrinsics_data, new], axis=-1)


def solve(inp, opt):
    import mrcal

    obs = np.array(inp["observations"], dtype=np.float64)
    obs_in = obs.copy()
    ifc = np.array(inp["indices_frame_camera"], dtype=np.int32)
    imagersizes = np.array(inp["imagersizes"], dtype=np.int32)
    names = opt["names"]
    ncam = len(names)
    lensmodel = opt["lensmodel"]
    spacing = float(opt["square_mm"])
    ifcc = np.concatenate([ifc, ifc[:, 1:2] - 1], axis=-1).astype(np.int32)
    focal = opt["focal_px"]
    t0 = time.perf_counter()

    log(f"seeding {ncam} cameras from {len(obs)} board observations (mrcal.seed_stereographic)")
    intrinsics, extrinsics, frames = mrcal.seed_stereographic(
        imagersizes=imagersizes,
        focal_estimate=focal if len(focal) > 1 else focal[0],
        indices_frame_camera=ifc,
        observations=obs,
        object_spacing=spacing,
    )
    common = dict(
        points=None,
        observations_board=obs,
        indices_frame_camintrinsics_camextrinsics=ifcc,
        observations_point=None,
        indices_point_camintrinsics_camextrinsics=None,
        imagersizes=imagersizes,
        calibration_object_spacing=spacing,
        do_optimize_frames=True,
        do_optimize_extrinsics=True,
        verbose=False,
    )
    for core in (False, True):
        st = mrcal.optimize(
            intrinsics,
            extrinsics,
            frames,
            lensmodel="LENSMODEL_STEREOGRAPHIC",
            calobject_warp=None,
            do_optimize_intrinsics_core=core,
            do_optimize_intrinsics_distortions=False,
            do_optimize_calobject_warp=False,
            do_apply_outlier_rejection=False,
            do_apply_regularization=False,
            **common,
        )
        log(
            f"LENSMODEL_STEREOGRAPHIC {'geometry + core' if core else 'geometry'}: "
            f"RMS {st['rms_reproj_error__pixels']:.3f} px"
        )

    rng = np.random.default_rng(0)
    intrinsics = expand_intrinsics(lensmodel, intrinsics, rng)
    splined = lensmodel.startswith("LENSMODEL_SPLINED_STEREOGRAPHIC")
    inputs = dict(
        intrinsics=intrinsics,
        extrinsics_rt_fromref=extrinsics,
        frames_rt_toref=frames,
        lensmodel=lensmodel,
        calobject_warp=None,
        # a splined model's core is redundant with its spline: keep the stereographic core (as mrcal does)
        do_optimize_intrinsics_core=not splined,
        do_optimize_intrinsics_distortions=True,
        do_optimize_calobject_warp=False,
        do_apply_outlier_rejection=bool(opt["outlier_rejection"]),
        do_apply_regularization=True,
        **common,
    )
    st = mrcal.optimize(**inputs)
    log(f"{lensmodel}: RMS {st['rms_reproj_error__pixels']:.3f} px, {st['Noutliers']} outliers")
    if opt["board_warp"]:
        inputs["calobject_warp"] = np.zeros(2)
        inputs["do_optimize_calobject_warp"] = True
    if not opt["regularization"]:
        inputs["do_apply_regularization"] = False
    st = mrcal.optimize(**inputs)
    log(
        f"final: RMS {st['rms_reproj_error__pixels']:.3f} px, {st['Noutliers']} outliers "
        f"({time.perf_counter() - t0:.1f} s)"
    )
    return inputs, st, obs_in


def main(argv):
    if len(argv) != 4:
        print(__doc__, file=sys.stderr)
        return 2
    import mrcal
    import numpysane as nps  # noqa: F401  (mrcal needs it; fail here with a clear import error)

    inp = dict(np.load(argv[1]))
    with open(argv[2], encoding="utf-8") as fh:
        opt = json.load(fh)
    outdir = argv[3]
    names = opt["names"]
    ncam = len(names)
    H, W = int(opt["board_rows"]), int(opt["board_cols"])
    t_start = time.perf_counter()
    try:
        inputs, st, obs_in = solve(inp, opt)
    except SolveError as e:
        print(f"error: {e}", file=sys.stderr)
        return 3
    t_solve = time.perf_counter() - t_start

    obs = inputs["observations_board"]
    ifc = inputs["indices_frame_camintrinsics_camextrinsics"][:, :2]
    nobs = len(obs)
    x = st["x"]
    resid = x[: nobs * H * W * 2].reshape(nobs, H, W, 2)
    detected = obs_in[..., 2] > 0
    inlier = obs[..., 2] > 0
    rt_cam_ref = np.zeros((ncam, 6))
    rt_cam_ref[1:] = inputs["extrinsics_rt_fromref"]

    # the world frame
    rt_ref_world = np.zeros(6)
    world = "camera:" + names[0]
    alignment = None
    if opt.get("align_centres") is not None:
        ref = opt["align_centres"]
        centres_ref = np.array([mrcal.invert_rt(rt)[3:] for rt in rt_cam_ref])
        have = [i for i in range(ncam) if ref[i] is not None]
        if len(have) < 3:
            print(
                f"error: --align-to: only {len(have)} of the cameras are in the reference rig; need >= 3",
                file=sys.stderr,
            )
            return 3
        R, t, _ = fit_rigid(centres_ref[have], np.array([ref[i] for i in have]))
        Rs, _, s = fit_rigid(centres_ref[have], np.array([ref[i] for i in have]), with_scale=True)
        rt_world_ref = np.concatenate([mrcal.r_from_R(R), t])
        rt_ref_world = mrcal.invert_rt(rt_world_ref)
        res = centres_ref[have] @ R.T + t - np.array([ref[i] for i in have])
        alignment = dict(
            cameras=[names[i] for i in have], rms_mm=float(np.sqrt(np.mean(np.sum(res**2, -1)))), similarity_scale=s
        )
        world = "aligned"
    elif opt.get("world_board_frame") is not None:
        k = int(opt["world_board_frame"])
        rt_ref_world = inputs["frames_rt_toref"][k].copy()  # board frame k -> ref
        world = f"board:{k}"
    rt_cam_world = np.array([mrcal.compose_rt(rt, rt_ref_world) for rt in rt_cam_ref])

    # uncertainty of projection at the capture-volume distance
    models = []
    for i in range(ncam):
        m = mrcal.cameramodel(optimization_inputs=inputs, icam_intrinsics=i)
        m.extrinsics_rt_fromref(rt_cam_world[i])
        models.append(m)
    frames_ref = inputs["frames_rt_toref"]
    centre_b = np.array(
        [(W - 1) / 2 * inputs["calibration_object_spacing"], (H - 1) / 2 * inputs["calibration_object_spacing"], 0.0]
    )
    dists = np.zeros(ncam)
    for i in range(ncam):
        sel = ifc[:, 1] == i
        pr = mrcal.transform_point_rt(frames_ref[ifc[sel, 0]], centre_b)
        pc = mrcal.transform_point_rt(rt_cam_ref[i], pr)
        dists[i] = float(np.median(np.linalg.norm(pc, axis=-1)))
    nx = int(opt["uncertainty_grid"])
    unc = []
    unc_dist = []
    unc_failed = False
    # mrcal 2.2's projection_uncertainty() re-evaluates the Jacobian and refactors J^T J on every call, though
    # every camera's model carries the same optimization_inputs: evaluate it once for all cameras.
    callback, memo = mrcal.optimizer_callback, {}

    def optimizer_callback_once(*args, **kw):
        key = tuple(sorted((k, v) for k, v in kw.items() if k.startswith("no_")))
        if args or key not in memo:
            return memo.setdefault(key, callback(*args, **kw)) if not args else callback(*args, **kw)
        return memo[key]

    mrcal.optimizer_callback = optimizer_callback_once
    t_unc = time.perf_counter()
    for i in range(ncam):
        w, h = inputs["imagersizes"][i]
        ny = max(2, int(round(nx * h / w)))
        qx = np.linspace(0, w - 1, nx)
        qy = np.linspace(0, h - 1, ny)
        q = np.stack(np.meshgrid(qx, qy), axis=-1)
        d = opt["uncertainty_distance_mm"] or dists[i]
        v = mrcal.unproject(q, *models[i].intrinsics(), normalize=True)
        s = np.full(q.shape[:-1], np.nan)
        if not unc_failed:
            try:
                s = mrcal.projection_uncertainty(v * d, models[i], what="worstdirection-stdev")
            except Exception as e:  # noqa: BLE001 - mrcal raises bare Exceptions (e.g. a singular JtJ)
                log(f"WARNING: no projection uncertainty ({e}): the solve is poorly constrained")
                unc_failed = True
        unc.append(np.asarray(s, dtype=np.float64))
        unc_dist.append(float(d))
        if np.isfinite(s).any():  # NaN where a grid pixel does not unproject (outside the lens' valid region)
            log(
                f"{names[i]}: projection uncertainty at {d:.0f} mm: median {np.nanmedian(s):.3f} px, "
                f"max {np.nanmax(s):.3f} px"
            )
    mrcal.optimizer_callback = callback
    t_unc = time.perf_counter() - t_unc

    note = opt.get("note") or "suitcap calibrate"
    for i, n in enumerate(names):
        tmp = os.path.join(outdir, f".{n}.cameramodel.tmp")
        models[i].write(tmp, note=note)
        os.replace(tmp, os.path.join(outdir, f"{n}.cameramodel"))

    per_cam = []
    for i, n in enumerate(names):
        sel = ifc[:, 1] == i
        r = resid[sel][inlier[sel]]
        per_cam.append(
            dict(
                name=n,
                boards=int(sel.sum()),
                corners_detected=int(detected[sel].sum()),
                corners_outliers=int((detected[sel] & ~inlier[sel]).sum()),
                residual_rms_px=float(np.sqrt(np.mean(np.sum(r**2, -1)))) if len(r) else None,
                residual_rms_xy_px=float(np.sqrt(np.mean(r**2))) if len(r) else None,
                residual_max_px=float(np.max(np.linalg.norm(r, axis=-1))) if len(r) else None,
                lensmodel=models[i].intrinsics()[0],
                imagersize=[int(v) for v in inputs["imagersizes"][i]],
                intrinsics=[float(v) for v in models[i].intrinsics()[1]],
                rt_cam_world=[float(v) for v in rt_cam_world[i]],
                uncertainty_distance_mm=unc_dist[i],
                uncertainty_median_px=float(np.nanmedian(unc[i])) if np.isfinite(unc[i]).any() else None,
                uncertainty_max_px=float(np.nanmax(unc[i])) if np.isfinite(unc[i]).any() else None,
            )
        )
    r_all = resid[inlier]
    summary = dict(
        lensmodel=inputs["lensmodel"],
        cameras=per_cam,
        boards=int(nobs),
        frames=int(len(inputs["frames_rt_toref"])),
        corners_detected=int(detected.sum()),
        outliers=int(st["Noutliers"]),
        rms_px_mrcal=float(st["rms_reproj_error__pixels"]),
        residual_rms_px=float(np.sqrt(np.mean(np.sum(r_all**2, -1)))),
        residual_rms_xy_px=float(np.sqrt(np.mean(r_all**2))),
        calobject_warp_mm=[float(v) for v in inputs["calobject_warp"]]
        if inputs["calobject_warp"] is not None
        else None,
        world=world,
        rt_ref_world=[float(v) for v in rt_ref_world],
        alignment=alignment,
        seconds_solve=t_solve,
        seconds_uncertainty=t_unc,
        mrcal_version=getattr(mrcal, "__version__", "2.2"),
    )
    np.savez(
        os.path.join(outdir, "solve.npz"),
        residuals=resid,
        detected=detected,
        inlier=inlier,
        indices_frame_camera=ifc,
        rt_cam_world=rt_cam_world,
        frames_rt_toworld=np.array([mrcal.compose_rt(mrcal.invert_rt(rt_ref_world), f) for f in frames_ref]),
        **{f"uncertainty_{i}": u for i, u in enumerate(unc)},
    )
    tmp = os.path.join(outdir, ".solve.json.tmp")
    with open(tmp, "w", encoding="utf-8") as fh:
        json.dump(summary, fh, indent=1)
    os.replace(tmp, os.path.join(outdir, "solve.json"))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
