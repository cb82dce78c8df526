"""``suitcap body``: labeled 3D points → actor model → complete meshes (paper §5, issue 6; docs/body.md).

Stages, each an idempotent step whose inputs and outputs are files in one folder ``OUT``:

=================  ==========================================================================================
``init``           registration to anny (:mod:`.register`), seams closed (:mod:`.rest_mesh`) → ``actor-initial.json``
``refine``         L_A refinement (C++ ``modules/body/refine.h``) on the training frames → ``actor.json``
``fill``           hole filling with the ``laplacian`` (or ``lbs``) inpainter plugin → ``meshes/{frame:06d}.ply``
                   (same topology every frame), ``trajectories.c3d`` (every corner; residual 0 = observed,
                   1 = filled), ``pictures/`` (Fig. 10 / 14 style), ``body.json`` (counts, timings)
=================  ==========================================================================================

Every file is written atomically (temporary file + rename), so an interrupted run leaves the previous good
result or none; a stage whose output exists is skipped unless ``--overwrite``.
"""

from __future__ import annotations

import json
import os
import sys
import time

import numpy as np

from .model import model_from_json, read_model, write_model
from .register import (
    RegisterOptions,
    RegistrationError,
    SequencePoints,
    _load_topology,
    load_run_points,
    load_truth_points,
    register,
)

__all__ = [
    "BodyError",
    "RegistrationError",
    "fill",
    "fit_error",
    "init_model",
    "load_points",
    "read_ply_faces",
    "refine_model",
    "write_ply",
]


class BodyError(ValueError):
    """Bad input to a body stage; the message names the file and field."""


def _log(msg: str, quiet: bool = False) -> None:
    if not quiet:
        print(msg, file=sys.stderr, flush=True)


def _atomic_write(path: str, data: bytes) -> None:
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    tmp = f"{path}.tmp{os.getpid()}"
    with open(tmp, "wb") as f:
        f.write(data)
    os.replace(tmp, path)


def _atomic_json(path: str, obj) -> None:
    _atomic_write(path, (json.dumps(obj, indent=1) + "\n").encode())


def write_ply(path: str, xyz: np.ndarray, faces: list, observed: np.ndarray | None = None) -> None:
    """Binary little-endian PLY of a polygon mesh (quads and triangles), with a per-vertex ``observed`` flag.

    Hand-written (a header and two packed arrays): trimesh stores triangles only, and no PLY library is among the
    pinned dependencies."""
    n = len(xyz)
    obs = np.ones(n, np.uint8) if observed is None else np.asarray(observed, np.uint8)
    head = (
        "ply\nformat binary_little_endian 1.0\ncomment suitcap body mesh (mm)\n"
        f"element vertex {n}\nproperty float x\nproperty float y\nproperty float z\nproperty uchar observed\n"
        f"element face {len(faces)}\nproperty list uchar int vertex_indices\nend_header\n"
    ).encode()
    v = np.zeros(n, dtype=[("xyz", "<f4", 3), ("o", "u1")])
    v["xyz"] = np.nan_to_num(xyz, nan=0.0)
    v["o"] = obs
    parts = [head, v.tobytes()]
    for f in faces:
        parts.append(np.uint8(len(f)).tobytes() + np.asarray(f, "<i4").tobytes())
    _atomic_write(path, b"".join(parts))


def read_ply_faces(path: str) -> tuple[np.ndarray, list]:
    """Vertices and faces of a PLY written by :func:`write_ply` (for tests and the viewer)."""
    with open(path, "rb") as f:
        data = f.read()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    head = data[:end].decode().splitlines()
    nv = int(next(h for h in head if h.startswith("element vertex")).split()[-1])
    nf = int(next(h for h in head if h.startswith("element face")).split()[-1])
    v = np.frombuffer(data, dtype=[("xyz", "<f4", 3), ("o", "u1")], count=nv, offset=end)
    off = end + v.nbytes
    faces = []
    for _ in range(nf):
        k = data[off]
        faces.append(list(np.frombuffer(data, "<i4", count=k, offset=off + 1)))
        off += 1 + 4 * k
    return np.array(v["xyz"], dtype=np.float64), faces


def load_points(run=None, truth=None, min_cameras: int = 2, noise_mm: float = 0.0, frames=None) -> SequencePoints:
    if (run is None) == (truth is None):
        raise BodyError("points: give exactly one of --run (a suitcap-run folder) or --truth-points (a capture)")
    if run is not None:
        return load_run_points(run, frames)
    return load_truth_points(truth, min_cameras=min_cameras, noise_mm=noise_mm, frames=frames)


def _topology(path: str) -> dict:
    return _load_topology(path)  # the same checks as the registration's (file and field named)


def init_model(
    points: SequencePoints,
    topology_path: str,
    out: str,
    suit_name: str = "",
    quiet=False,
    options: RegisterOptions | None = None,
    joints: str = "16",
):
    """Registration + the completed rest mesh → the initial model file ``out``; returns (model, report).

    The model's vertices 0 .. N−1 are the suit's corners; vertices N .. N+E−1 are added on anny's surface where the
    suit has no corners (seams, the zipper, the panels' uncoded margins), so that the rest mesh is closed
    (:func:`.rest_mesh.complete_rest_mesh`). ``joints``: a name of ``anny_init.JOINT_SETS``."""
    from suitcap.studio import body as bodymod
    from suitcap.studio import suitgen

    from .anny_init import JOINT_SETS, model_from_corners
    from .rest_mesh import complete_rest_mesh

    if joints not in JOINT_SETS:
        raise BodyError(f"joints: unknown joint set {joints!r} (known: {', '.join(JOINT_SETS)})")
    jset = JOINT_SETS[joints]
    topo = _topology(topology_path)
    reg = register(points, topo, options, joints=jset, progress=None if quiet else (lambda m: _log(m)))
    tm = bodymod.template()
    rest_v, _ = bodymod.rest_mesh(reg.phenotype)
    _, panel_of_face = suitgen.make_panels(tm)
    quads = np.array([q["corners"] for q in topo["quads"]], dtype=np.int64).reshape(-1, 4)
    # the connectivity from the pattern layout (untangled), the corners' positions as registered
    lay_f = reg.faces if reg.layout_faces is None else reg.layout_faces
    lay_b = reg.bary if reg.layout_bary is None else reg.layout_bary
    mesh = complete_rest_mesh(lay_f, lay_b, quads, rest_v, tm.faces, panel_of_face >= 0)
    n = len(reg.faces)
    model = model_from_corners(
        np.concatenate([reg.faces, mesh.extra_face]),
        np.concatenate([reg.bary, mesh.extra_bary]),
        reg.phenotype,
        topo,
        suit_name=suit_name,
        joints=jset,
        provenance={
            "builder": "suitcap.body.register",
            "f_init": reg.f_init,
            "registration": reg.report,
            "corner_vertices": n,
            "rest_mesh": mesh.report,
        },
    )
    model.triangles = np.asarray(mesh.triangles, dtype=np.int64).reshape(-1, 3)
    model.validate("initial model")
    write_model(out, model)
    _log(
        f"body init: {out}: {n} corners + {model.num_vertices - n} added vertices, {len(model.quads)} quads + "
        f"{len(model.triangles)} triangles; phenotype " + ", ".join(f"{k} {v:.2f}" for k, v in reg.phenotype.items()),
        quiet,
    )
    return model, {
        "registration": reg.report,
        "rest_mesh": mesh.report,
        "corner_vertices": n,
        "added_vertices": int(model.num_vertices - n),
    }


def _provenance(model_path: str) -> dict:
    with open(model_path, encoding="utf-8") as f:
        return json.load(f).get("provenance", {})


def corner_count(model) -> int:
    """How many of the model's vertices are suit corners (the rest were added to close the rest mesh)."""
    p = model.provenance
    return int(p.get("corner_vertices", p.get("initial", {}).get("corner_vertices", model.num_vertices)))


def _frames_arg(points: SequencePoints):
    return [(np.asarray(i, np.int64), np.asarray(x, np.float64)) for i, x in zip(points.ids, points.xyz, strict=False)]


LAMBDA_G = 1000.0  # paper λ_g (mm)
LAMBDA_J = 1.0  # paper λ_J (mm)


def refine_model(
    model_path: str,
    points: SequencePoints,
    out: str,
    options: dict | None = None,
    quiet=False,
    paper_weights: bool = False,
    modes: int | None = None,
    modes_iterations: int | None = None,
):
    """L_A refinement of ``model_path`` on ``points`` → ``out``; returns the report. ``modes``: displacement modes
    learned from ``points`` with the refined model and stored in it (``suitcap.body.modes``; None: the default
    rank, 0: none); ``modes_iterations``: their missing-data refits (None: ``modes.ALS_ITERATIONS``, 0: the
    hole-filled PCA alone).

    The paper's eq. 6 averages L_f over all ΣP points while λ_g = 1000 and λ_J = 1 are absolute, so used literally
    the regularisers outweigh the fit (a joint moved 10 mm costs 100 mm², as much as every point being 10 mm
    off) and the joints cannot move (docs/body.md "Refinement": measured 20.5 → 20.5 mm joint error, held-out
    fit 3.55 mm vs 1.21 mm). suitcap's default divides both λ by ΣP, i.e. sums L_f as the paper's figures
    suggest; ``paper_weights`` uses them literally."""
    from suitcap import _core

    options = dict(options or {})
    if not paper_weights:
        total = max(1, int(points.counts().sum()))
        options.setdefault("lambda_g", LAMBDA_G / total)
        options.setdefault("lambda_j", LAMBDA_J / total)

    with open(model_path, encoding="utf-8") as f:
        text = f.read()
    t0 = time.time()

    def progress(r):
        if not quiet:
            _log(
                f"body refine: round {r.get('round', 0) + 0}: L_A {r.get('loss', float('nan')):.4g}, fit RMS "
                f"{r.get('rms_mm', float('nan')):.2f} mm ({time.time() - t0:.0f} s)"
            )

    refined, report = _core.body_refine(text, _frames_arg(points), options, progress)
    model = model_from_json(json.loads(refined), "refined model")
    if "corner_vertices" in _provenance(model_path):
        model.provenance["corner_vertices"] = _provenance(model_path)["corner_vertices"]
    from .modes import ALS_ITERATIONS, DEFAULT_RANK, learn_modes

    rank = DEFAULT_RANK if modes is None else int(modes)
    modes_rep = None
    if rank > 0:
        model.mode_mean, model.modes, modes_rep = learn_modes(
            model,
            points,
            rank,
            threads=int(options.get("num_threads", 2)),
            als_iterations=ALS_ITERATIONS if modes_iterations is None else int(modes_iterations),
        )
        model.provenance["displacement_modes"] = modes_rep
        _log(
            f"body refine: {modes_rep['rank']} displacement modes from {modes_rep['frames']} frames "
            f"({100 * modes_rep['explained_fraction']:.0f} % of the displacements' variance, "
            f"{modes_rep['seconds']:.0f} s)",
            quiet,
        )
    write_model(out, model)
    rep = {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in report.items() if k != "poses"}
    if modes_rep is not None:
        rep["displacement_modes"] = modes_rep
    rep["seconds"] = time.time() - t0
    rep["frames"] = len(points)
    return rep


def fit_error(model_path: str, points: SequencePoints) -> dict:
    """Per-frame pose fits with the model fixed: RMS of the point residuals (the paper's model fit error)."""
    from suitcap import _core

    with open(model_path, encoding="utf-8") as f:
        text = f.read()
    poses, rms = _core.body_fit_poses(text, _frames_arg(points))
    ok = np.isfinite(rms)
    counts = points.counts()
    total = float(np.sqrt(np.sum(rms[ok] ** 2 * counts[ok]) / max(1, counts[ok].sum())))
    return {
        "rms_mm": total,
        "per_frame_median_mm": float(np.median(rms[ok])) if ok.any() else float("nan"),
        "frames": int(ok.sum()),
        "poses": poses,
    }


# The sequence stage alone: the image stages are named (a config must name every stage) but never run.
_BODY_CONFIG = """corner_detector: {plugin: harris}
quad_classifier: {plugin: tesseract}
triangulator: {plugin: dlt}
inpainter: {plugin: none}
"""


def _pipeline(model_path: str, inpainter: str, options: dict):
    import tempfile

    import suitcap
    from suitcap import _core

    overrides = [f"inpainter.plugin={inpainter}", f"inpainter.model={os.path.abspath(model_path)}"]
    overrides += [f"inpainter.{k}={v}" for k, v in options.items()]
    with tempfile.TemporaryDirectory(prefix="suitcap-body-") as d:
        cfg = os.path.join(d, "body.yaml")
        with open(cfg, "w", encoding="utf-8") as f:
            f.write(_BODY_CONFIG)
        return _core.Pipeline(cfg, overrides, list(suitcap.plugin_dirs()))


def fill(
    model_path: str,
    points: SequencePoints,
    out: str,
    inpainter: str = "laplacian",
    fps: float = 30.0,
    options: dict | None = None,
    quiet=False,
    write_meshes: bool = True,
) -> dict:
    """Complete every frame: meshes, C3D and the summary in ``out`` (module docstring)."""
    model = read_model(model_path)
    t0 = time.time()
    pipe = _pipeline(model_path, inpainter, dict(options or {}))
    corners = corner_count(model)
    # every model vertex (the inpainter returns the first num_vertices): the corners first, then the added ones
    xyz, state = pipe.inpaint(list(points.frames), model.num_vertices, _frames_arg(points))
    xyz, state = np.asarray(xyz), np.asarray(state)
    t_fill = time.time() - t0
    faces = [list(map(int, q)) for q in model.quads] + [list(map(int, t)) for t in model.triangles]
    if write_meshes:
        for k, f_no in enumerate(points.frames):
            write_ply(os.path.join(out, "meshes", f"{f_no:06d}.ply"), xyz[k], faces, state[k] == 1)
    from suitcap import _core

    _core.write_c3d(
        os.path.join(out, "trajectories.c3d"),
        np.ascontiguousarray(xyz[:, :corners]),
        np.ascontiguousarray(state[:, :corners]).astype(np.int8),
        float(fps),
    )
    obs = int((state[:, :corners] == 1).sum())
    filled = int((state[:, :corners] == 2).sum())
    rep = {
        "inpainter": inpainter,
        "frames": len(points),
        "vertices": model.num_vertices,
        "corners": corners,
        "observed": obs,
        "filled": filled,
        "missing": int((state == 0).sum()),
        "added_vertices_filled": int((state[:, corners:] == 2).sum()),
        "seconds": time.time() - t0,
        "inpaint_seconds": t_fill,
    }
    _log(
        f"body fill ({inpainter}): {len(points)} frames, {obs} observed + {filled} filled corners, {t_fill:.1f} s",
        quiet,
    )
    return rep, xyz, state
