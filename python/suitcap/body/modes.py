"""Displacement modes of an actor (docs/body.md "Displacement modes"): a low-rank prior for the non-articulated
displacements, learned from the training sequence the model was refined on.

The refined model explains the articulated motion; what is left of every training frame's labeled points, unposed
(ΔṼ = D⁻¹(x) − Ṽ, as the ``laplacian`` inpainter computes it), is breathing, muscle bulges, soft tissue and the
model's own error. Those fields are hole-filled over the training sequence (the same spatio-temporal Laplacian,
``_core.body_hole_fill``), and their mean and first ``rank`` principal components (SVD over frames) are stored in
the model, each mode scaled so that a training frame's coefficients have unit variance. The inpainter fits a
frame's coefficients to its observed displacements (ridge least squares), predicts the whole field from them and
hole-fills only the rest: a hidden corner then follows the modes its visible neighbours excite (a breathing chest
keeps breathing under an arm) instead of the harmonic interpolation alone, which has no maxima inside a hole.
"""

from __future__ import annotations

import json
import time

import numpy as np

from .model import ActorModel, inverse_skin
from .register import SequencePoints

__all__ = ["learn_modes", "observed_displacements", "DEFAULT_RANK"]

# Modes kept by default: on the studio's held-out yoga, breathing recovered at naturally hidden chest corners with
# a model refined on 80 calisthenics frames: 0.62 without modes, 0.72 / 0.79 / 0.76 with 4 / 8 / 16; on the whole
# calisthenics (310 frames): 0.81 without, 0.83 / 0.84 / 0.83 (docs/body.md "Displacement modes").
DEFAULT_RANK = 8


def observed_displacements(
    model: ActorModel, model_text: str, points: SequencePoints, threads: int = 2, max_displacement_mm: float = 80.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """What the ``laplacian`` inpainter hole-fills: every frame's pose fitted (``_core.body_fit_poses``), its points
    unposed, ΔṼ = D⁻¹(x) − Ṽ, those displaced more than ``max_displacement_mm`` dropped. (disp (K, N, 3), observed
    (K, N), frames with any observation (K,))."""
    from suitcap import _core

    frames = [(np.asarray(i, np.int64), np.asarray(x, float)) for i, x in zip(points.ids, points.xyz, strict=True)]
    poses, _ = _core.body_fit_poses(model_text, frames, threads=threads)
    k, n = len(frames), model.num_vertices
    disp, obs = np.zeros((k, n, 3)), np.zeros((k, n), bool)
    used = np.zeros(k, bool)
    for f, (ids, xyz) in enumerate(frames):
        if not len(ids) or not np.isfinite(poses[f]).all():
            continue
        d = inverse_skin(model, poses[f, 0], poses[f, 1:], ids, xyz) - model.rest[ids]
        ok = np.linalg.norm(d, axis=1) <= max_displacement_mm
        disp[f, ids[ok]], obs[f, ids[ok]] = d[ok], True
        used[f] = ok.any()
    return disp, obs, used


def learn_modes(
    model: ActorModel,
    points: SequencePoints,
    rank: int = DEFAULT_RANK,
    threads: int = 2,
    max_displacement_mm: float = 80.0,
) -> tuple[np.ndarray, np.ndarray, dict]:
    """(mean (N, 3), modes (rank, N, 3), report) from a training sequence's labeled points."""
    from suitcap import _core

    if rank < 1:
        raise ValueError(f"displacement modes: rank must be >= 1, got {rank}")
    t0 = time.time()
    # the model without modes (the fits and the fill do not use them)
    text = json.dumps({k: v for k, v in model.to_json().items() if k != "displacement_modes"})
    disp, obs, used = observed_displacements(model, text, points, threads, max_displacement_mm)
    if used.sum() < 2:
        raise ValueError(f"{points.source}: displacement modes need at least 2 frames with labeled points")
    filled, fill_rep = _core.body_hole_fill(text, disp, obs, {"threads": threads})
    x = filled[used]
    mean = x.mean(0)
    n = model.num_vertices
    _, s, vt = np.linalg.svd((x - mean).reshape(len(x), -1), full_matrices=False)
    r = min(rank, len(s))
    modes = (vt[:r] * (s[:r, None] / np.sqrt(len(x)))).reshape(r, n, 3)
    energy = s**2
    report = {
        "rank": int(r),
        "frames": int(used.sum()),
        "singular_values": [float(v) for v in s[: max(r, 12)]],
        "explained_fraction": float(energy[:r].sum() / max(energy.sum(), 1e-300)),
        "hole_fill_unknowns": int(fill_rep["unknowns"]),
        "seconds": time.time() - t0,
    }
    return mean, modes, report
