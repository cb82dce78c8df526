"""``suitcap calibrate`` (registered in :data:`suitcap.cli.COMMANDS`)."""

from __future__ import annotations

import argparse
import sys

__all__ = ["add_arguments", "run"]

HELP = "calibrate a rig with mrcal from synchronized chessboard images (docs/calibration.md)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--images",
        required=True,
        help="a folder with one sub-folder of images per camera, or a pattern with "
        "{camera} and {frame} ('cap/{camera}/{frame}.png'); equal frame ids are simultaneous",
    )
    p.add_argument("--out", required=True, help="output folder: rig/*.cameramodel, report.md, report.json, figures/")
    g = p.add_argument_group("board (give --board, or --square-mm with --inner-cols/--inner-rows)")
    g.add_argument("--board", help="board JSON with inner_cols, inner_rows, square_mm (e.g. the studio's board.json)")
    g.add_argument("--inner-cols", type=int, default=10, help="inner corners along a row (default 10)")
    g.add_argument("--inner-rows", type=int, default=10, help="inner corners along a column (default 10)")
    g.add_argument("--square-mm", type=float, help="square size in mm (sets the rig's scale)")
    p.add_argument("--cameras", help="comma-separated cameras that must be there (default: every sub-folder)")
    p.add_argument(
        "--detector",
        default="auto",
        choices=["auto", "mrgingham", "opencv"],
        help="auto: mrgingham for square boards, OpenCV findChessboardCornersSB otherwise",
    )
    p.add_argument("--corners", help="reuse a corners.vnl (# filename x y level) instead of detecting")
    p.add_argument(
        "--lensmodel",
        default="LENSMODEL_OPENCV8",
        help="LENSMODEL_OPENCV8 (default), 'splined' (LENSMODEL_SPLINED_STEREOGRAPHIC sized to the lens) "
        "or any mrcal lens model name",
    )
    p.add_argument("--focal", help="focal length seed in px, one value or one per camera (default: width / 2)")
    p.add_argument("--min-boards", type=int, default=5, help="whole-board detections each camera needs (default 5)")
    p.add_argument("--no-outlier-rejection", action="store_true", help="keep every detected corner")
    p.add_argument("--flat-board", action="store_true", help="do not solve for the board's warp (calobject_warp)")
    p.add_argument(
        "--uncertainty-distance-mm",
        type=float,
        help="distance for the projection uncertainty (default: per camera, the median board distance)",
    )
    w = p.add_mutually_exclusive_group()
    w.add_argument("--align-to", metavar="RIG", help="put the rig in this rig's world (rigid fit of camera centres)")
    w.add_argument("--world-board-frame", metavar="FRAME", help="the board of this frame id is the world frame")
    p.add_argument("--truth", metavar="RIG", help="validate against this rig (the studio's truth/rig); in the report")
    p.add_argument("--jobs", type=int, default=2, help="detector threads (default 2)")
    p.add_argument("--force", action="store_true", help="replace a previous calibration in a non-empty --out")
    p.add_argument("--quiet", action="store_true", help="no progress lines")


def run(a: argparse.Namespace) -> int:
    from . import Board, CalibrationError, calibrate, read_board

    try:
        if a.board:
            board = read_board(a.board)
        elif a.square_mm is not None:
            board = Board(a.inner_cols, a.inner_rows, a.square_mm)
        else:
            raise CalibrationError(
                "give the board: --board board.json, or --square-mm (with --inner-cols/--inner-rows)"
            )
        focal = None
        if a.focal:
            try:
                focal = [float(v) for v in a.focal.split(",")]
            except ValueError:
                raise CalibrationError(f"--focal {a.focal!r}: expected a number or comma-separated numbers") from None
        r = calibrate(
            a.images,
            a.out,
            board,
            cameras=[c.strip() for c in a.cameras.split(",") if c.strip()] if a.cameras else None,
            detector=a.detector,
            corners_file=a.corners,
            lensmodel=a.lensmodel,
            focal_px=focal,
            min_boards=a.min_boards,
            outlier_rejection=not a.no_outlier_rejection,
            board_warp=not a.flat_board,
            uncertainty_distance_mm=a.uncertainty_distance_mm,
            align_to=a.align_to,
            world_board_frame=a.world_board_frame,
            truth=a.truth,
            jobs=a.jobs,
            force=a.force,
            progress=not a.quiet,
        )
    except FileExistsError as e:
        print(f"suitcap calibrate: {e}", file=sys.stderr)
        return 2
    except CalibrationError as e:
        print(f"suitcap calibrate: {e}", file=sys.stderr)
        return 1
    s = r["solve"]
    print(
        f"wrote {a.out}/rig: {len(s['cameras'])} cameras, {s['lensmodel']}, {s['boards']} boards, "
        f"residual RMS {s['residual_rms_px']:.3f} px ({r['detection']['skipped']} images without a board skipped)"
    )
    v = r.get("validation")
    if v:
        print(
            f"against {v['truth']}: focal {v['max_focal_rel_err'] * 100:.4f} %, "
            f"principal point {v['max_pp_err_px']:.3f} px, "
            f"centres {v['max_centre_err_mm']:.3f} mm, orientation {v['max_rotation_err_deg']:.4f} deg (max)"
        )
    return 0
