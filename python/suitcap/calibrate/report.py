"""The calibration report: figures (matplotlib, Agg) and ``report.md`` (``report.json`` is written by
:mod:`suitcap.calibrate.core`).

* ``figures/residuals.png``: per camera, the histogram of the inlier residuals' x and y components (px)
  with a Gaussian of the same RMS (the paper's Fig. 13b);
* ``figures/uncertainty_<camera>.png``: mrcal's worst-direction projection uncertainty (1-sigma, px) over
  the image, at the capture-volume distance, with the detected corners;
* ``figures/rig_top.png``: top view of the rig in the world frame (camera centres and optical axes) with the
  board centres of every used observation.
"""

from __future__ import annotations

import math
import os

import numpy as np

from ..synth.cameramodel import rodrigues_to_matrix

__all__ = ["write_figures", "write_markdown"]


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _grid(n):
    cols = min(4, n)
    return cols, int(math.ceil(n / cols))


def write_figures(fig_dir: str, summary: dict, npz: dict, obs: dict, board) -> dict:
    """Write the figures; returns ``{key: path relative to the report}``."""
    plt = _plt()
    os.makedirs(fig_dir, exist_ok=True)
    names = [c["name"] for c in summary["cameras"]]
    res, inl, ifc = npz["residuals"], npz["inlier"], npz["indices_frame_camera"]
    out = {}

    cols, rows = _grid(len(names))
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 2.6 * rows), squeeze=False)
    lim = max(0.3, float(np.percentile(np.abs(res[inl]), 99.5)) * 1.2) if inl.any() else 1.0
    bins = np.linspace(-lim, lim, 41)
    for k, n in enumerate(names):
        ax = axes[k // cols][k % cols]
        sel = ifc[:, 1] == k
        r = res[sel][inl[sel]]
        ax.hist(r[:, 0], bins=bins, alpha=0.6, label="x", color="tab:blue")
        ax.hist(r[:, 1], bins=bins, alpha=0.6, label="y", color="tab:orange")
        if len(r):
            s = float(np.sqrt(np.mean(r**2)))
            xs = np.linspace(-lim, lim, 200)
            g = len(r) * (bins[1] - bins[0]) / (s * math.sqrt(2 * math.pi)) * np.exp(-0.5 * (xs / s) ** 2)
            ax.plot(xs, g, "k-", lw=0.8)
        c = summary["cameras"][k]
        rms = c["residual_rms_px"]
        ax.set_title(f"{n}: RMS {rms:.3f} px, {c['boards']} boards" if rms is not None else n, fontsize=8)
        ax.tick_params(labelsize=7)
    for k in range(len(names), rows * cols):
        axes[k // cols][k % cols].axis("off")
    axes[0][0].legend(fontsize=7)
    fig.suptitle(f"residuals (px), {summary['lensmodel']}", fontsize=9)
    fig.tight_layout()
    p = os.path.join(fig_dir, "residuals.png")
    fig.savefig(p, dpi=110)
    plt.close(fig)
    out["residuals"] = os.path.join("figures", "residuals.png")

    det = obs["observations"]
    for k, n in enumerate(names):
        u = npz[f"uncertainty_{k}"]
        c = summary["cameras"][k]
        if c["uncertainty_median_px"] is None:  # mrcal could not factor JtJ: nothing to draw
            continue
        w, h = c["imagersize"]
        fig, ax = plt.subplots(figsize=(7.0, 7.0 * h / w + 0.8))
        vmax = max(1.0, float(np.nanpercentile(u, 50)) * 4)
        im = ax.imshow(
            u, extent=(-0.5, w - 0.5, h - 0.5, -0.5), cmap="viridis", vmin=0, vmax=vmax, interpolation="bilinear"
        )
        yy, xx = np.meshgrid(np.linspace(0, h - 1, u.shape[0]), np.linspace(0, w - 1, u.shape[1]), indexing="ij")
        cs = ax.contour(xx, yy, u, levels=[0.1, 0.2, 0.5, 1.0, 2.0], colors="w", linewidths=0.7)
        ax.clabel(cs, fontsize=7, fmt="%.1f")
        sel = ifc[:, 1] == k
        pts = det[sel][..., :2].reshape(-1, 2)
        ax.plot(pts[:, 0], pts[:, 1], ",", color="r", alpha=0.5)
        ax.set_xlim(-0.5, w - 0.5)
        ax.set_ylim(h - 0.5, -0.5)
        fig.colorbar(im, ax=ax, fraction=0.03, label="px (1σ, worst direction)")
        ax.set_title(
            f"{n}: projection uncertainty at {c['uncertainty_distance_mm']:.0f} mm "
            f"(median {c['uncertainty_median_px']:.3f} px); red: corners used",
            fontsize=8,
        )
        fig.tight_layout()
        p = os.path.join(fig_dir, f"uncertainty_{n}.png")
        fig.savefig(p, dpi=100)
        plt.close(fig)
        out[f"uncertainty_{n}"] = os.path.join("figures", f"uncertainty_{n}.png")

    fig, ax = plt.subplots(figsize=(6.5, 6.5))
    rt = npz["rt_cam_world"]
    fr = npz["frames_rt_toworld"]
    cb = np.array([(board.inner_cols - 1) / 2 * board.square_mm, (board.inner_rows - 1) / 2 * board.square_mm, 0])
    used = sorted(set(ifc[:, 0].tolist()))
    bc = np.array([rodrigues_to_matrix(fr[i][:3]) @ cb + fr[i][3:] for i in used]).reshape(-1, 3)
    ax.plot(bc[:, 0], bc[:, 1], ".", color="0.5", ms=3, label="board centres")
    span = max(1.0, float(np.ptp(np.array([-rodrigues_to_matrix(r[:3]).T @ r[3:] for r in rt])[:, :2])))
    for k, n in enumerate(names):
        R = rodrigues_to_matrix(rt[k][:3])
        C = -R.T @ rt[k][3:]
        z = R[2] * 0.12 * span
        ax.plot(C[0], C[1], "o", color="tab:red", ms=5)
        ax.arrow(C[0], C[1], z[0], z[1], head_width=0.02 * span, color="tab:red", lw=0.8)
        ax.annotate(f"{n}\nz={C[2]:.0f}", (C[0], C[1]), fontsize=6, xytext=(3, 3), textcoords="offset points")
    ax.set_aspect("equal")
    ax.set_xlabel("world x (mm)")
    ax.set_ylabel("world y (mm)")
    ax.set_title(f"rig top view ({summary['world']}); arrows: optical axes", fontsize=9)
    ax.legend(fontsize=7, loc="lower right")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    p = os.path.join(fig_dir, "rig_top.png")
    fig.savefig(p, dpi=110)
    plt.close(fig)
    out["rig_top"] = os.path.join("figures", "rig_top.png")
    return out


def _unc(c) -> str:
    if c["uncertainty_median_px"] is None:
        return "n/a"
    return f"{c['uncertainty_median_px']:.3f} / {c['uncertainty_max_px']:.2f}"


def write_markdown(report: dict) -> str:
    """report.md text from the report dict."""
    s = report["solve"]
    L = [
        "# Rig calibration report",
        "",
        f"- images: `{report['inputs']['images']}`; board: {report['inputs']['board']}; "
        f"detector: {report['detection']['detector']}",
        f"- lens model: `{s['lensmodel']}`; world frame: {s['world']}",
        f"- boards used: {s['boards']} observations in {s['frames']} frames; images skipped (board not found): "
        f"{report['detection']['skipped']} of {report['detection']['images']}",
        f"- residual RMS (inliers, per corner): {s['residual_rms_px']:.3f} px; per coordinate "
        f"{s['residual_rms_xy_px']:.3f} px; outliers rejected: {s['outliers']} of {s['corners_detected']} corners",
        f"- time: detection {report['seconds']['detection']:.1f} s, solve {s['seconds_solve']:.1f} s, "
        f"uncertainty {s['seconds_uncertainty']:.1f} s, total {report['seconds']['total']:.1f} s",
        "",
        "| camera | images | boards | RMS px | max px | outliers | f x, y (px) | cx, cy (px) | "
        "uncert. median / max px @ mm |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for c in s["cameras"]:
        d = report["detection"]["per_camera"][c["name"]]
        i = c["intrinsics"]
        L.append(
            f"| {c['name']} | {d['images']} | {c['boards']} | {c['residual_rms_px']:.3f} | {c['residual_max_px']:.2f} "
            f"| {c['corners_outliers']} | {i[0]:.2f}, {i[1]:.2f} | {i[2]:.2f}, {i[3]:.2f} | "
            f"{_unc(c)} @ {c['uncertainty_distance_mm']:.0f} |"
        )
    v = report.get("validation")
    if v:
        L += [
            "",
            f"## Against the truth ({v['truth']})",
            "",
            f"Alignment: {v['alignment']}; similarity scale {v['similarity_scale']:.6f}.",
            "",
            "| camera | focal rel. err | pp err px | centre err mm | rotation err ° |",
            "|---|---|---|---|---|",
        ]
        for c in v["cameras"]:
            L.append(
                f"| {c['name']} | {c['focal_rel_err'] * 100:.4f} % | {c['pp_err_px']:.3f} | {c['centre_err_mm']:.3f} "
                f"| {c['rotation_err_deg']:.4f} |"
            )
        L.append(
            f"| **max** | {v['max_focal_rel_err'] * 100:.4f} % | {v['max_pp_err_px']:.3f} "
            f"| {v['max_centre_err_mm']:.3f} "
            f"| {v['max_rotation_err_deg']:.4f} |"
        )
    L += [
        "",
        "## Figures",
        "",
        f"![residuals]({report['figures']['residuals']})",
        "",
        f"![rig top view]({report['figures']['rig_top']})",
        "",
    ]
    for c in s["cameras"]:
        if "uncertainty_" + c["name"] in report["figures"]:
            L.append(f"![uncertainty {c['name']}]({report['figures']['uncertainty_' + c['name']]})")
    return "\n".join(L) + "\n"
