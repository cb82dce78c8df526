"""``suitcap calibrate``: synchronized chessboard images of every camera -> a rig of mrcal models + a report.

Output folder (everything is built in a hidden staging folder inside it and moved in at the end;
``report.json`` last, so its presence means a complete calibration)::

    rig/<camera>.cameramodel     mrcal models in one world frame (mm), what suitcap-run --rig reads; they carry
                                 mrcal's optimization_inputs (mrcal-show-projection-uncertainty works on them)
    corners.vnl                  the detections (mrcal's corners cache: # filename x y level)
    figures/*.png                residual histograms, projection uncertainty per camera, rig top view
    report.md                    the figures and a table per camera
    report.json                  every number of report.md, the inputs and the timings

A non-empty output folder is refused unless ``force`` (which then replaces only the entries above).
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import time

import numpy as np

from ..synth.cameramodel import atomic_write_bytes
from .detect import detect_corners, read_corners_vnl, write_corners_vnl
from .inputs import Board, CalibrationError, discover_images
from .report import write_figures, write_markdown
from .solve import build_observations, resolve_lensmodel, run_mrcal
from .validate import compare_rigs, read_rig_any

__all__ = ["OWNED", "calibrate"]

OWNED = ("rig", "corners.vnl", "figures", "report.md", "report.json")


def _log(msg: str, progress: bool) -> None:
    if progress:
        import sys

        print(f"[calibrate] {msg}", file=sys.stderr, flush=True)


def _prepare_out(out_dir: str, force: bool) -> bool:
    """Returns whether this call created the folder."""
    if os.path.isdir(out_dir):
        used = [f for f in os.listdir(out_dir) if not f.startswith(".calibrate-")]
        if used and not force:
            raise FileExistsError(f"output folder {out_dir} is not empty ({', '.join(sorted(used)[:5])}); use --force")
        return False
    if os.path.exists(out_dir):
        raise CalibrationError(f"output {out_dir} exists and is not a folder")
    os.makedirs(out_dir)
    return True


def calibrate(
    images: str,
    out_dir: str,
    board: Board,
    *,
    cameras: list[str] | None = None,
    detector: str = "auto",
    corners_file: str | None = None,
    lensmodel: str = "LENSMODEL_OPENCV8",
    focal_px: list[float] | None = None,
    min_boards: int = 5,
    outlier_rejection: bool = True,
    board_warp: bool = True,
    uncertainty_distance_mm: float | None = None,
    uncertainty_grid: int = 40,
    align_to: str | None = None,
    world_board_frame: str | None = None,
    truth: str | None = None,
    jobs: int = 2,
    force: bool = False,
    progress: bool = True,
) -> dict:
    """Calibrate a rig (module docstring for the outputs). Returns the report dict.

    ``images``: a folder with one sub-folder per camera, or a ``{camera}``/``{frame}`` pattern
    (:func:`suitcap.calibrate.inputs.discover_images`); ``cameras``: the cameras that must be there;
    ``detector``: auto (mrgingham for square boards, else OpenCV) | mrgingham | opencv; ``corners_file``: reuse
    a corners.vnl instead of detecting; ``lensmodel``: LENSMODEL_OPENCV8 (default), ``splined`` or any mrcal
    model name; ``focal_px``: focal estimate(s) for the seed (default half the image width, a 90° lens);
    ``min_boards``: fewer whole-board detections in a camera is an error; ``uncertainty_distance_mm``: where
    the projection uncertainty is evaluated (default: per camera, the median distance of its boards);
    world frame: camera 0 (mrcal's reference, default), ``align_to`` a rig folder (rigid fit of the camera
    centres: keeps the world of a previous calibration or of the studio's truth) or ``world_board_frame`` (a
    frame id: the board of that frame is the world); ``truth``: a rig folder to validate against
    (:mod:`suitcap.calibrate.validate`), reported in ``validation``.
    """
    t0 = time.perf_counter()
    out_dir = os.fspath(out_dir)
    if align_to and world_board_frame is not None:
        raise CalibrationError("give either --align-to or --world-board-frame, not both")
    ims = discover_images(images, cameras)
    _log(
        f"{len(ims.cameras)} cameras, {len(ims.frames)} frames, {ims.count()} images; board {board.describe()}",
        progress,
    )
    ref_rig = read_rig_any(align_to) if align_to else None
    truth_rig = read_rig_any(truth) if truth else None
    if focal_px is not None and len(focal_px) not in (1, len(ims.cameras)):
        raise CalibrationError(f"--focal: give 1 value or one per camera ({len(ims.cameras)}), got {len(focal_px)}")
    created = _prepare_out(out_dir, force)
    stage = tempfile.mkdtemp(prefix=".calibrate-", dir=out_dir)
    try:
        paths = [ims.paths[c][f] for c in ims.cameras for f in ims.frames if f in ims.paths[c]]
        t_det = time.perf_counter()
        if corners_file:
            found = {os.path.abspath(k): v for k, v in read_corners_vnl(corners_file, board).items()}
            corners = {p: found.get(os.path.abspath(p)) for p in paths}
            if not any(os.path.abspath(p) in found for p in paths):
                raise CalibrationError(
                    f"{corners_file}: none of its file names is one of the images (e.g. {paths[0]}); "
                    "relative names are read from the current folder"
                )
            used_detector = f"corners file {corners_file}"
        else:
            corners, used_detector = detect_corners(paths, board, detector, jobs=jobs, progress=progress)
        t_det = time.perf_counter() - t_det
        write_corners_vnl(os.path.join(stage, "corners.vnl"), corners)
        obs = build_observations(ims, corners, board, min_boards=min_boards)
        skipped = sum(v["skipped"] for v in obs["per_camera"].values())
        _log(
            f"board found in {len(obs['observations'])} of {len(paths)} images ({skipped} skipped); "
            f"{len(obs['frame_ids'])} frames used",
            progress,
        )

        focals = [float(v) for v in focal_px] if focal_px else [ims.imagersize[c][0] / 2.0 for c in ims.cameras]
        lm = resolve_lensmodel(lensmodel, ims.imagersize[ims.cameras[0]], focals[0])
        wbf = None
        if world_board_frame is not None:
            if str(world_board_frame) not in obs["frame_ids"]:
                raise CalibrationError(
                    f"--world-board-frame {world_board_frame}: no camera found the board in that frame "
                    f"(frames with boards: {', '.join(obs['frame_ids'][:10])}...)"
                )
            wbf = obs["frame_ids"].index(str(world_board_frame))
        align = None
        if ref_rig is not None:
            from .validate import _centre

            align = [
                [float(v) for v in _centre(ref_rig[c]["rt_cam_ref"])] if c in ref_rig else None for c in ims.cameras
            ]
        rig_stage = os.path.join(stage, "rig")
        os.makedirs(rig_stage)
        note = f"suitcap calibrate: {len(ims.cameras)} cameras, board {board.describe()}, {lm}"
        summary = run_mrcal(
            obs,
            ims,
            board,
            rig_stage,
            dict(
                lensmodel=lm,
                focal_px=focals,
                outlier_rejection=outlier_rejection,
                board_warp=board_warp,
                regularization=True,
                uncertainty_distance_mm=uncertainty_distance_mm,
                uncertainty_grid=int(uncertainty_grid),
                align_centres=align,
                world_board_frame=wbf,
                note=note,
            ),
            progress=progress,
        )
        if wbf is not None:  # the helper knows mrcal's frame index, not the frame id
            summary["world"] = f"board of frame {world_board_frame}"
        elif align_to:
            summary["world"] = f"aligned to {align_to} (rigid fit of camera centres)"
        with np.load(os.path.join(rig_stage, "solve.npz")) as z:
            npz = {k: z[k] for k in z.files}
        for f in ("solve.npz", "solve.json", "inputs.npz", "options.json"):
            os.unlink(os.path.join(rig_stage, f))
        _check_readable(rig_stage)
        figures = write_figures(os.path.join(stage, "figures"), summary, npz, obs, board)
        report = dict(
            format="suitcap.calibration-report",
            version=1,
            inputs=dict(
                images=os.fspath(images),
                cameras=ims.cameras,
                frames=len(ims.frames),
                board=board.describe(),
                board_params=dict(inner_cols=board.inner_cols, inner_rows=board.inner_rows, square_mm=board.square_mm),
                imagersize={c: list(ims.imagersize[c]) for c in ims.cameras},
                focal_seed_px=focals,
                lensmodel_requested=lensmodel,
                min_boards=min_boards,
                outlier_rejection=outlier_rejection,
                board_warp=board_warp,
                align_to=align_to,
                world_board_frame=world_board_frame,
            ),
            detection=dict(
                detector=used_detector,
                images=len(paths),
                found=int(len(obs["observations"])),
                skipped=skipped,
                per_camera=obs["per_camera"],
                simultaneous_pairs=obs["pairs"],
                frames_used=obs["frame_ids"],
            ),
            solve=summary,
            figures=figures,
            refinement_from_suit=False,
        )
        if truth_rig is not None:
            v = compare_rigs(read_rig_any(rig_stage), truth_rig)
            v["truth"] = os.fspath(truth)
            report["validation"] = v
            _log(
                f"against {truth}: focal {v['max_focal_rel_err'] * 100:.4f} %, principal point "
                f"{v['max_pp_err_px']:.3f} px, centres {v['max_centre_err_mm']:.3f} mm, orientation "
                f"{v['max_rotation_err_deg']:.4f} deg (max over cameras)",
                progress,
            )
        report["seconds"] = dict(detection=t_det, total=time.perf_counter() - t0)
        atomic_write_bytes(os.path.join(stage, "report.md"), write_markdown(report).encode("utf-8"))
        # move into place; report.json last marks completion
        old = os.path.join(out_dir, "report.json")
        if os.path.lexists(old):
            os.unlink(old)
        for name in ("rig", "corners.vnl", "figures", "report.md"):
            dst = os.path.join(out_dir, name)
            if os.path.isdir(dst) and not os.path.islink(dst):
                shutil.rmtree(dst)
            elif os.path.lexists(dst):
                os.unlink(dst)
            os.replace(os.path.join(stage, name), dst)
        report["seconds"]["total"] = time.perf_counter() - t0
        atomic_write_bytes(old, (json.dumps(report, indent=1) + "\n").encode("utf-8"))
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        if created:
            shutil.rmtree(out_dir, ignore_errors=True)
        raise
    shutil.rmtree(stage, ignore_errors=True)
    _log(
        f"wrote {out_dir}/rig ({len(ims.cameras)} cameras), report.md, report.json "
        f"({report['seconds']['total']:.1f} s)",
        progress,
    )
    return report


def _check_readable(rig_dir: str) -> None:
    """Every model must load in suitcap's C++ core (libmrcal), i.e. in suitcap-run."""
    try:
        from .. import _core
    except ImportError:  # the pure-Python tree without the compiled module: nothing to check against
        return
    for f in sorted(os.listdir(rig_dir)):
        if f.endswith(".cameramodel"):
            try:
                _core.Camera.from_file(os.path.join(rig_dir, f))
            except Exception as e:  # noqa: BLE001 - report any parse failure with the file
                raise CalibrationError(f"{f}: the solved model does not load in suitcap's core: {e}") from None
