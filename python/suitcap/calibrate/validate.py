"""Compare a calibrated rig with a known one (the studio's ``truth/rig``).

mrcal solves in camera 0's frame; the truth is in the studio world. The two are aligned by the rigid
transform (rotation + translation, no scale: the board fixes the scale) that best maps the solved camera
centres onto the true ones (Kabsch over all cameras), so no single camera's error is declared zero; the
orientation errors are measured after that alignment. The best similarity scale is reported too (a scale
error points at a wrong square size). Intrinsics are compared directly (they do not depend on the frame).
"""

from __future__ import annotations

import math
import os

import numpy as np

from ..synth.cameramodel import rodrigues_to_matrix
from ._align import fit_rigid
from .inputs import CalibrationError

__all__ = ["compare_rigs", "read_rig_any"]


def read_rig_any(rig_dir) -> dict:
    """``{name: dict(lensmodel, intrinsics, rt_cam_ref, imagersize)}`` for every ``*.cameramodel`` in a
    folder; reads any mrcal model (splined ones and files carrying optimization_inputs included)."""
    import ast

    rig_dir = os.fspath(rig_dir)
    if not os.path.isdir(rig_dir):
        raise CalibrationError(f"{rig_dir}: not a folder of .cameramodel files")
    out = {}
    for f in sorted(os.listdir(rig_dir)):
        if not f.endswith(".cameramodel"):
            continue
        p = os.path.join(rig_dir, f)
        try:
            with open(p, encoding="utf-8") as fh:
                d = ast.literal_eval(fh.read())
            out[f[: -len(".cameramodel")]] = dict(
                lensmodel=d["lensmodel"],
                intrinsics=np.asarray(d["intrinsics"], np.float64),
                rt_cam_ref=np.asarray(d.get("extrinsics", [0.0] * 6), np.float64),
                imagersize=tuple(int(v) for v in d["imagersize"]),
            )
        except (OSError, ValueError, SyntaxError, KeyError) as e:
            raise CalibrationError(f"{p}: not a readable mrcal .cameramodel: {e}") from None
    if not out:
        raise CalibrationError(f"{rig_dir}: no .cameramodel files")
    return out


def _centre(rt):
    R = rodrigues_to_matrix(rt[:3])
    return -R.T @ rt[3:]


def compare_rigs(solved: dict, truth: dict) -> dict:
    """Per-camera errors of ``solved`` against ``truth`` (both from :func:`read_rig_any`) after the rigid
    alignment of the module docstring: focal (relative, fx and fy), principal point (px), centre (mm),
    orientation (degrees). Returns a dict with ``cameras`` (list) and the maxima."""
    names = [n for n in solved if n in truth]
    missing = sorted(set(truth) - set(solved))
    if len(names) < 3:
        raise CalibrationError(f"compare: need >= 3 cameras in both rigs, have {len(names)} ({', '.join(names)})")
    cs = np.array([_centre(solved[n]["rt_cam_ref"]) for n in names])
    ct = np.array([_centre(truth[n]["rt_cam_ref"]) for n in names])
    R, t, _ = fit_rigid(cs, ct)
    _, _, scale = fit_rigid(cs, ct, with_scale=True)
    rows = []
    for k, n in enumerate(names):
        s, g = solved[n], truth[n]
        Rs = rodrigues_to_matrix(s["rt_cam_ref"][:3]) @ R.T  # world(truth) -> cam, through the alignment
        Rg = rodrigues_to_matrix(g["rt_cam_ref"][:3])
        dR = Rs @ Rg.T
        ang = math.degrees(math.acos(max(-1.0, min(1.0, (np.trace(dR) - 1.0) / 2.0))))
        fs, fg = s["intrinsics"][:2], g["intrinsics"][:2]
        rows.append(
            dict(
                name=n,
                focal_rel_err=float(np.max(np.abs(fs / fg - 1.0))),
                fx_err_px=float(fs[0] - fg[0]),
                fy_err_px=float(fs[1] - fg[1]),
                pp_err_px=float(np.linalg.norm(s["intrinsics"][2:4] - g["intrinsics"][2:4])),
                centre_err_mm=float(np.linalg.norm(R @ cs[k] + t - ct[k])),
                rotation_err_deg=ang,
                same_lensmodel=s["lensmodel"] == g["lensmodel"],
            )
        )

    def mx(key):
        return max(r[key] for r in rows)

    return dict(
        alignment="rigid fit of the solved camera centres onto the true ones (Kabsch, all cameras)",
        similarity_scale=scale,
        cameras=rows,
        missing_in_solved=missing,
        max_focal_rel_err=mx("focal_rel_err"),
        max_pp_err_px=mx("pp_err_px"),
        max_centre_err_mm=mx("centre_err_mm"),
        max_rotation_err_deg=mx("rotation_err_deg"),
    )
