"""Scores of actor models and hole filling against a studio capture's truth (``suitcap body eval``; issue 6 targets).

On a held-out test sequence (truth corners seen by ≥ ``min_cameras`` cameras are the observations; optionally a
chest region hidden in every frame):

* **model fit error** per model: every frame's pose fitted with the model fixed (C++ ``FitPose``), RMS of the point
  residuals over all observations (the paper's 13.5 → 7.1 mm);
* **hidden corners** per model and inpainter (``lbs``, ``laplacian``): the filled corners vs the truth, median /
  p95 / RMS (mm), all of them and split into corners the sequence shows in other frames and corners it never
  shows;
* **breathing** at hidden chest corners: the truth's and the filled positions, both unposed with the fitted poses
  (the articulated fit absorbs part of the breathing: the chest and clavicles move with it, so the same unposing
  is applied to both), projected on the corner's breathing direction and regressed on the truth breathing signal
  b(t); the recovered amplitude over the truth's (1.0 = perfect). ``breathing_region``: a chest region hidden in
  every frame (``hide_chest_mm``), over all frames; ``breathing_hidden``: chest corners the cameras miss in ≥ 5
  frames, over the frames they are hidden in.
"""

from __future__ import annotations

import json
import os

import numpy as np

from .model import inverse_skin, read_model
from .register import SequencePoints, load_truth_points

__all__ = ["evaluate"]


def _truth(capture: str, frames):
    tf = os.path.join(capture, "truth", "frames")
    names = sorted(n for n in os.listdir(tf) if n.endswith(".json"))
    xyz, disp, breath, fr = [], [], [], []
    for n in names:
        f_no = int(n[:-5])
        if frames is not None and f_no not in frames:
            continue
        with open(os.path.join(tf, n), encoding="utf-8") as f:
            d = json.load(f)
        xyz.append([c["xyz_mm"] for c in d["corners"]])
        disp.append([c["disp_mm"] for c in d["corners"]])
        breath.append(float(d.get("breath_signal", 0.0)))
        fr.append(f_no)
    with open(os.path.join(capture, "truth", "actor.json"), encoding="utf-8") as f:
        actor = json.load(f)
    return fr, np.array(xyz), np.array(disp), np.array(breath), np.array(actor["breath_amplitude_mm"], float)


def _stats(e: np.ndarray) -> dict:
    if not len(e):
        return {"count": 0}
    return {
        "count": int(len(e)),
        "median_mm": float(np.median(e)),
        "p95_mm": float(np.percentile(e, 95)),
        "rms_mm": float(np.sqrt(np.mean(e**2))),
        "max_mm": float(e.max()),
    }


def _slope(y: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Least-squares slope of every column of y (K, C) on b (K,)."""
    bc = b - b.mean()
    return (bc @ (y - y.mean(0))) / max(float(bc @ bc), 1e-12)


# options only the laplacian inpainter has (the rest are the pose fit's, shared by both)
_LAPLACIAN_ONLY = {"w_temporal", "window", "overlap", "spatial", "solver", "max_displacement_mm", "modes", "mode_ridge"}


def evaluate(
    capture: str,
    models: dict,
    frames=None,
    min_cameras: int = 2,
    hide_chest_mm: float = 0.0,
    quiet: bool = False,
    options: dict | None = None,
) -> dict:
    """Scores (module docstring); ``options``: inpainter options (the laplacian-only ones skip ``lbs``)."""
    from .run import fill, fit_error

    fr, xyz, disp, breath, amp = _truth(capture, frames)
    pts = load_truth_points(capture, min_cameras=min_cameras, frames=set(fr))
    n = xyz.shape[1]
    amp_norm = np.linalg.norm(amp, axis=1)
    chest = np.zeros(n, dtype=bool)
    hidden_region = np.zeros(n, dtype=bool)
    if amp_norm.max() > 0:
        chest = amp_norm > 0.5 * amp_norm.max()
    if hide_chest_mm > 0 and chest.any():
        # the region around the chest corner of largest breathing, in the first frame
        c0 = int(np.argmax(amp_norm))
        hidden_region = np.linalg.norm(xyz[0] - xyz[0, c0], axis=1) < hide_chest_mm
        pts = SequencePoints(
            pts.frames,
            [i[~hidden_region[i]] for i in pts.ids],
            [x[~hidden_region[i]] for i, x in zip(pts.ids, pts.xyz, strict=False)],
            pts.source,
        )
    observed = np.zeros((len(fr), n), dtype=bool)
    for k, ids in enumerate(pts.ids):
        observed[k, ids] = True
    out = {
        "capture": os.path.abspath(capture),
        "frames": len(fr),
        "corners": n,
        "observed_fraction": float(observed.mean()),
        "hidden_region_corners": int(hidden_region.sum()),
        "chest_corners": int(chest.sum()),
        "inpainter_options": dict(options or {}),
        "models": {},
    }
    import tempfile

    tmp = tempfile.mkdtemp(prefix="suitcap-body-eval-")
    for name, path in models.items():
        model = read_model(path)
        fe = fit_error(path, pts)
        res = {"fit_error_mm": fe["rms_mm"], "fit_error_frame_median_mm": fe["per_frame_median_mm"]}
        for inp in ("lbs", "laplacian"):
            opts = {k: v for k, v in (options or {}).items() if inp == "laplacian" or k not in _LAPLACIAN_ONLY}
            _, filled, state = fill(path, pts, tmp, inp, options=opts, quiet=True, write_meshes=False)
            filled, state = filled[:, :n], state[:, :n]  # the suit's corners (added mesh vertices have no truth)
            hid = ~observed
            err = np.linalg.norm(filled[hid] - xyz[hid], axis=1)
            # hidden samples of corners the sequence shows in other frames (what hole filling interpolates) and of
            # corners it never shows (only the model knows them: soles, inner thighs, far sides)
            sometimes = np.broadcast_to(observed.any(0), observed.shape)[hid]
            r = {
                "hidden": _stats(err),
                "hidden_seen_in_other_frames": _stats(err[sometimes]),
                "hidden_never_seen": _stats(err[~sometimes]),
                "all_hidden_corners_filled": bool(np.isfinite(filled[hid]).all()),
            }
            poses = fe["poses"]
            # (a) the chest region hidden in every frame (--hide-chest-mm): amplitude over all frames;
            # (b) chest corners the cameras miss in some frames: amplitude over the frames they are hidden in.
            for key, ids, frames_of in (
                ("breathing_region", np.flatnonzero(hidden_region & chest), None),
                ("breathing_hidden", np.flatnonzero(chest & ~hidden_region & ((~observed).sum(0) >= 5)), ~observed),
            ):
                if not len(ids) or len(fr) < 3:
                    continue
                rec = np.stack(
                    [
                        inverse_skin(model, poses[k, 0], poses[k, 1:], ids, filled[k, ids]) - model.rest[ids]
                        for k in range(len(fr))
                    ]
                )
                u = amp[ids] / np.maximum(amp_norm[ids, None], 1e-12)
                y_rec = np.einsum("kic,ic->ki", rec, u)
                # the truth's world positions unposed the same way: what is left of the breathing after the
                # fitted articulated motion (which absorbs part of it: the chest and clavicles move with it)
                tru = np.stack(
                    [
                        inverse_skin(model, poses[k, 0], poses[k, 1:], ids, xyz[k, ids]) - model.rest[ids]
                        for k in range(len(fr))
                    ]
                )
                y_true = np.einsum("kic,ic->ki", tru, u)
                y_rest = np.einsum("kic,ic->ki", disp[:, ids], u)
                s_rec, s_true, s_rest = [], [], []
                for c in range(len(ids)):
                    ks = np.arange(len(fr)) if frames_of is None else np.flatnonzero(frames_of[:, ids[c]])
                    if np.ptp(breath[ks]) < 0.3:  # too little breathing in those frames to measure a slope
                        continue
                    s_rec.append(_slope(y_rec[ks, c : c + 1], breath[ks])[0])
                    s_true.append(_slope(y_true[ks, c : c + 1], breath[ks])[0])
                    s_rest.append(_slope(y_rest[ks, c : c + 1], breath[ks])[0])
                if s_true:
                    r[key] = {
                        "corners": len(s_true),
                        "truth_amplitude_mm": float(np.mean(s_true)),
                        "truth_rest_frame_amplitude_mm": float(np.mean(s_rest)),
                        "recovered_amplitude_mm": float(np.mean(s_rec)),
                        "ratio": float(np.sum(s_rec) / max(np.sum(s_true), 1e-12)),
                    }
            res[inp] = r
        out["models"][name] = res
        if not quiet:
            print(
                f"body eval: {name}: fit error {res['fit_error_mm']:.2f} mm; hidden corners lbs median "
                f"{res['lbs']['hidden'].get('median_mm', float('nan')):.2f} / laplacian "
                f"{res['laplacian']['hidden'].get('median_mm', float('nan')):.2f} mm",
                flush=True,
            )
    import shutil

    shutil.rmtree(tmp, ignore_errors=True)
    return out
