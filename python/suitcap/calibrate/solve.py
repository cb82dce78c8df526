"""Board observations -> the joint mrcal solve (run by Debian's /usr/bin/python3 in ``_mrcal_solve.py``).

:func:`build_observations` checks that the rig can be solved (every camera sees enough boards, and the
cameras are connected by boards seen at once) and lays the detections out as mrcal wants them;
:func:`run_mrcal` runs the helper and returns its summary.
"""

from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys
from collections import deque

import numpy as np

from .detect import normalise_order
from .inputs import Board, CalibrationError, ImageSet

__all__ = ["LENSMODELS", "build_observations", "resolve_lensmodel", "run_mrcal"]

MRCAL_PYTHON = "/usr/bin/python3"
HELPER = os.path.join(os.path.dirname(os.path.abspath(__file__)), "_mrcal_solve.py")
# A square board looks the same turned by 90 degrees (any board by 180): its corner order comes from the
# image (rows left to right, see detect.py), so a board rolled near 45 degrees in one view may be numbered
# turned against another camera's view of the same board, which breaks the joint solve. Views whose row
# direction is more than this off the image's x axis are skipped as ambiguous (15 degrees from the flip).
MAX_ROLL_DEG = 30.0
LENSMODELS = ("LENSMODEL_OPENCV8", "LENSMODEL_OPENCV4", "LENSMODEL_OPENCV5", "LENSMODEL_STEREOGRAPHIC", "splined")


def resolve_lensmodel(name: str, imagersize: tuple[int, int], focal_px: float) -> str:
    """``splined`` -> ``LENSMODEL_SPLINED_STEREOGRAPHIC_order=3_Nx=16_Ny=<by aspect>_fov_x_deg=<lens + 10%>``
    (the field of view from the focal estimate and the image width); other names pass through if mrcal's
    syntax (``LENSMODEL_...``)."""
    if name == "splined":
        w, h = imagersize
        fov = 2.0 * math.degrees(math.atan((w / 2.0) / focal_px)) * 1.1
        ny = max(4, int(round(16 * h / w)))
        return f"LENSMODEL_SPLINED_STEREOGRAPHIC_order=3_Nx=16_Ny={ny}_fov_x_deg={int(math.ceil(fov))}"
    if not re.fullmatch(r"LENSMODEL_[A-Z0-9_=.]+", name):
        raise CalibrationError(f"--lensmodel {name!r}: expected one of {', '.join(LENSMODELS)} or an mrcal model name")
    return name


def _components(ncam: int, edges: set[tuple[int, int]]) -> list[list[int]]:
    adj: dict[int, set[int]] = {i: set() for i in range(ncam)}
    for a, b in edges:
        adj[a].add(b)
        adj[b].add(a)
    seen, comps = set(), []
    for s in range(ncam):
        if s in seen:
            continue
        comp, q = [], deque([s])
        seen.add(s)
        while q:
            u = q.popleft()
            comp.append(u)
            for v in adj[u] - seen:
                seen.add(v)
                q.append(v)
        comps.append(sorted(comp))
    return comps


def board_roll_deg(c: np.ndarray) -> float:
    """In-image angle (degrees, 0..180) between the board's row direction (corner (0, j) -> (cols-1, j)) and
    the image +x axis, for an (rows, cols, >=2) grid."""
    d = np.mean(c[:, -1, :2] - c[:, 0, :2], axis=0)
    return abs(float(np.degrees(np.arctan2(d[1], d[0]))))


def build_observations(
    images: ImageSet, corners: dict, board: Board, min_boards: int = 5, max_roll_deg: float = MAX_ROLL_DEG
):
    """Lay out the detections for mrcal and check the rig is solvable.

    Returns a dict: ``observations`` (Nobs, rows, cols, 3: x, y, weight = 1/2^level or -1),
    ``indices_frame_camera`` (Nobs, 2), ``frame_ids`` (mrcal frame index -> frame id), ``per_camera``
    counts (images, boards found, skipped) and ``pairs`` (boards seen by each camera pair at once).
    Raises :class:`CalibrationError` naming the camera and what to capture more of when a camera sees
    fewer than ``min_boards`` boards, when no camera pair sees a board at once, or when the cameras fall
    into groups that never see the board together (the rig is not connected)."""
    cams = images.cameras
    ncam = len(cams)
    per_cam = {}
    corners = dict(corners)
    for c in cams:
        n_img = len(images.paths[c])
        n_amb = 0
        for p in images.paths[c].values():
            g = corners.get(p)
            if g is None:
                continue
            g = np.array(g, np.float64)
            g[..., :2] = normalise_order(g[..., :2].reshape(-1, 2), board.inner_rows, board.inner_cols).reshape(
                board.inner_rows, board.inner_cols, 2
            )
            if board_roll_deg(g) > max_roll_deg:
                corners[p] = None
                n_amb += 1
            else:
                corners[p] = g
        n_ok = sum(corners.get(p) is not None for p in images.paths[c].values())
        per_cam[c] = dict(images=n_img, boards=n_ok, skipped=n_img - n_ok, ambiguous_orientation=n_amb)
    few = [c for c in cams if per_cam[c]["boards"] < min_boards]
    if few:
        desc = ", ".join(f"{c} ({per_cam[c]['boards']} of {per_cam[c]['images']} images)" for c in few)
        raise CalibrationError(
            f"too few boards: the whole board ({board.describe()}) was found in fewer than {min_boards} images "
            f"of camera(s) {desc}; capture more frames with the entire board inside that camera's view, "
            "at several distances and tilts (or lower --min-boards)"
        )
    obs, idx, frame_ids = [], [], []
    edges: dict[tuple[int, int], int] = {}
    for f in images.frames:
        here = [i for i, c in enumerate(cams) if corners.get(images.paths[c].get(f)) is not None]
        if not here:
            continue
        k = len(frame_ids)
        frame_ids.append(f)
        for i in here:
            c = np.array(corners[images.paths[cams[i]][f]], np.float64)
            o = c.copy()
            lv = c[..., 2]
            o[..., 2] = np.where(lv < 0, -1.0, 0.5 ** np.maximum(lv, 0))
            obs.append(o)
            idx.append((k, i))
        for a in range(len(here)):
            for b in range(a + 1, len(here)):
                key = (here[a], here[b])
                edges[key] = edges.get(key, 0) + 1
    if ncam > 1:
        comps = _components(ncam, set(edges))
        if len(comps) > 1:
            groups = "; ".join("{" + ", ".join(cams[i] for i in g) + "}" for g in comps)
            main = comps[0]
            other = next(g for g in comps if 0 not in g)
            best_a = max(main, key=lambda i: per_cam[cams[i]]["boards"])
            best_b = max(other, key=lambda i: per_cam[cams[i]]["boards"])
            raise CalibrationError(
                f"rig not connected: the cameras fall into groups that never see the whole board at the same "
                f"time: {groups}; camera(s) {', '.join(cams[i] for i in other)} cannot be placed relative to "
                f"{cams[0]}. Capture frames where the board is seen at once by a camera of each group "
                f"(e.g. {cams[best_a]} and {cams[best_b]}: hold it where both views overlap)"
            )
    return dict(
        observations=np.array(obs, np.float64).reshape(-1, board.inner_rows, board.inner_cols, 3),
        indices_frame_camera=np.array(idx, np.int32).reshape(-1, 2),
        frame_ids=frame_ids,
        per_camera=per_cam,
        pairs={f"{cams[a]}-{cams[b]}": n for (a, b), n in sorted(edges.items())},
    )


def run_mrcal(obs: dict, images: ImageSet, board: Board, workdir: str, options: dict, progress: bool = True) -> dict:
    """Run ``_mrcal_solve.py`` on Debian's python3 with the observations; models and ``solve.npz`` land in
    ``workdir``. ``options``: see the helper's docstring. Returns the helper's ``solve.json``."""
    if not os.path.exists(MRCAL_PYTHON):
        raise CalibrationError(f"{MRCAL_PYTHON} not found: the mrcal solve needs Debian's python3-mrcal")
    inp = os.path.join(workdir, "inputs.npz")
    np.savez(
        inp,
        observations=obs["observations"],
        indices_frame_camera=obs["indices_frame_camera"],
        imagersizes=np.array([images.imagersize[c] for c in images.cameras], np.int32),
    )
    opt = dict(options)
    opt.update(
        names=list(images.cameras),
        square_mm=float(board.square_mm),
        board_cols=int(board.inner_cols),
        board_rows=int(board.inner_rows),
    )
    opt_path = os.path.join(workdir, "options.json")
    with open(opt_path, "w", encoding="utf-8") as fh:
        json.dump(opt, fh, indent=1)
    env = dict(os.environ)
    for k in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV"):  # Debian's python must not see the venv
        env.pop(k, None)
    proc = subprocess.Popen(
        [MRCAL_PYTHON, HELPER, inp, opt_path, workdir],
        stderr=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
        env=env,
    )
    tail = deque(maxlen=30)
    for line in proc.stderr:
        tail.append(line.rstrip())
        if progress and line.startswith("[calibrate]"):
            print(line.rstrip(), file=sys.stderr, flush=True)
    out = proc.stdout.read()
    if proc.wait() != 0:
        msg = "\n".join(tail)
        if "No module named 'mrcal'" in msg:
            raise CalibrationError(f"{MRCAL_PYTHON} cannot import mrcal: install Debian's python3-mrcal")
        raise CalibrationError(f"the mrcal solve failed (exit {proc.returncode}):\n{msg}\n{out[-2000:]}")
    with open(os.path.join(workdir, "solve.json"), encoding="utf-8") as fh:
        return json.load(fh)
