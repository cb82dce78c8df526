"""Rigid / similarity fits between point sets (numpy only, so both the venv and the mrcal helper running on
Debian's /usr/bin/python3 with numpy 1.24 import it)."""

from __future__ import annotations

import numpy as np

__all__ = ["fit_rigid"]


def fit_rigid(src, dst, with_scale: bool = False):
    """Least-squares ``dst ~ s R src + t`` (Kabsch / Umeyama) over the rows of ``src`` and ``dst`` (N, 3).

    Returns ``(R (3, 3), t (3,), s)``; ``s`` is 1 unless ``with_scale``. Needs N >= 3 points not all on one
    line (a ValueError otherwise: the rotation about that line is undetermined).
    """
    src = np.asarray(src, dtype=np.float64).reshape(-1, 3)
    dst = np.asarray(dst, dtype=np.float64).reshape(-1, 3)
    if src.shape != dst.shape or len(src) < 3:
        raise ValueError(f"fit_rigid: need >= 3 matching points, got {len(src)} and {len(dst)}")
    ms, md = src.mean(axis=0), dst.mean(axis=0)
    a, b = src - ms, dst - md
    U, S, Vt = np.linalg.svd(b.T @ a)
    if S[1] < 1e-9 * max(S[0], 1e-300):
        raise ValueError("fit_rigid: the points are collinear; the rotation about their line is undetermined")
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    R = U @ D @ Vt
    s = float(np.trace(np.diag(S) @ D) / np.sum(a * a)) if with_scale else 1.0
    t = md - s * R @ ms
    return R, t, s
