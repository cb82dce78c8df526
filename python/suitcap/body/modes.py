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

__all__ = ["learn_modes", "observed_displacements", "DEFAULT_RANK", "ALS_ITERATIONS"]

# Modes kept by default: on the studio's held-out yoga, breathing recovered at naturally hidden chest corners with
# a model refined on 80 calisthenics frames: 0.62 without modes, 0.72 / 0.79 / 0.76 with 4 / 8 / 16; on the whole
# calisthenics (310 frames): 0.81 without, 0.83 / 0.84 / 0.83 (docs/body.md "Displacement modes").
DEFAULT_RANK = 8
# Alternating least squares on the observed entries after the hole-filled PCA (``_missing_data_pca``). On the whole
# calisthenics (310 frames) it raised the breathing recovered at naturally hidden chest corners from 0.84 to 0.92 of
# the truth's (prior weight 2 / 5 / 20 frames: 0.93 / 0.92 / 0.90; 30 iterations 0.91) and lowered the hidden-corner
# error (seen in other frames: median / p95 0.29 / 1.87 → 0.23 / 1.53 mm); on the 80-frame training the breathing
# went 0.80 → 0.76 (docs/body.md "Displacement modes"). Session 8, with the models of the pattern layout (their
# fit residuals are smaller, so the observed entries deserve more trust): 60 iterations at a prior of 0.1 frames
# give 0.93 instead of 0.85 (registered corners as the rest shape: 0.97 instead of 0.92; the 80-frame training:
# 0.79 instead of 0.76). Chosen on the held-out yoga sequence.
ALS_ITERATIONS = 60
ALS_PRIOR_FRAMES = 0.1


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
    als_iterations: int = ALS_ITERATIONS,
    als_prior_frames: float = ALS_PRIOR_FRAMES,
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
    mean, modes, s = _pca(x, rank)
    r = len(modes)
    energy = s**2
    als = {}
    if als_iterations > 0:
        mean, modes, als = _missing_data_pca(disp[used], obs[used], mean, modes, als_iterations, als_prior_frames)
    report = {
        "rank": int(r),
        "frames": int(used.sum()),
        "singular_values": [float(v) for v in s[: max(r, 12)]],
        "explained_fraction": float(energy[:r].sum() / max(energy.sum(), 1e-300)),
        "hole_fill_unknowns": int(fill_rep["unknowns"]),
        "als": als,
        "seconds": time.time() - t0,
    }
    return mean, modes, report


def _pca(x: np.ndarray, rank: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean (N, 3), the first rank modes (r, N, 3) scaled to unit-variance coefficients, all singular values."""
    mean = x.mean(0)
    _, s, vt = np.linalg.svd((x - mean).reshape(len(x), -1), full_matrices=False)
    r = min(rank, len(s))
    return mean, (vt[:r] * (s[:r, None] / np.sqrt(len(x)))).reshape(r, *x.shape[1:]), s


def _frame_coefficients(d, o, mean, modes, ridge):
    """Per frame, ridge least squares of the mode coefficients on its observed displacements (as the inpainter)."""
    k, r = len(d), len(modes)
    c = np.zeros((k, r))
    for f in range(k):
        bi = modes[:, o[f]].reshape(r, -1)  # (r, 3 n_obs)
        y = (d[f, o[f]] - mean[o[f]]).reshape(-1)
        c[f] = np.linalg.solve(bi @ bi.T + ridge * np.eye(r), bi @ y)
    return c


def _missing_data_pca(d, o, mean0, modes0, iterations, prior_frames, ridge=1.0):
    """Mean and modes fitted to the observed entries only (alternating least squares, "PCA with missing data").

    The hole-filled field's PCA is the start, and the prior each vertex is pulled to with the weight of
    ``prior_frames`` observed frames: a vertex seen in many frames gets the loadings its own observations give
    (the hole filling's harmonic values in its hidden frames attenuate them: at chest corners seen in a fifth of
    the training frames the modes carried less than half of their breathing), one seen in none keeps the start.
    Returns (mean (N, 3), modes (r, N, 3) re-orthogonalised to unit-variance coefficients, report).
    """
    k, n = o.shape
    r = len(modes0)
    prior = np.concatenate([mean0[None], modes0], 0)  # (r + 1, N, 3)
    theta = prior.copy()
    of = o.astype(np.float64)
    lam = float(prior_frames)
    rms = []
    for _ in range(iterations):
        c = _frame_coefficients(d, o, theta[0], theta[1:], ridge)
        c1 = np.concatenate([np.ones((k, 1)), c], 1)  # (k, r + 1)
        a = np.einsum("fi,fp,fq->ipq", of, c1, c1) + lam * np.eye(r + 1)[None]
        rhs = np.einsum("fi,fp,fic->ipc", of, c1, d) + lam * prior.transpose(1, 0, 2)
        theta = np.linalg.solve(a, rhs).transpose(1, 0, 2)  # (r + 1, N, 3)
        pred = theta[0][None] + np.einsum("fp,pic->fic", c, theta[1:])
        rms.append(float(np.sqrt(((pred - d) ** 2).sum(2)[o].mean())))
    # the whole fields the fitted factors give, re-expressed as a PCA (orthogonal modes, unit-variance coefficients)
    c = _frame_coefficients(d, o, theta[0], theta[1:], ridge)
    y = theta[0][None] + np.einsum("fp,pic->fic", c, theta[1:])
    mean, modes, _ = _pca(y, r)
    return mean, modes, {"iterations": iterations, "prior_frames": lam, "observed_rms_mm": rms}
