"""Registration of the suit's corners to anny (paper §5.1 "Initialization", issue 6): the initial actor model from
*measured* labeled 3D points, with the actor's phenotype unknown.

What the fitter knows: the labeled 3D points of a sequence (a run folder's ``frames/*.json``, or the studio's truth
thinned to what cameras see), and the suit definition: which **panel** (torso, sleeve.L, ...) every corner belongs
to, and which body part each panel covers (``suitgen.make_panels`` on the anny template: the same predicate the suit
is cut with). It does *not* use the studio's per-corner ``face`` / ``bary`` (where the corner truly sits on the
body), the actor's phenotype or the truth poses.

1. **Rest-like frame** ``f_init``: among the frames with at least ``min_fraction`` of the best frame's corner count,
   the one whose per-panel centroids fit anny's mean-phenotype A-pose best after a rigid (Kabsch) alignment. A
   sequence where no frame fits within ``max_rest_rms_mm`` is an error (no rest-like frame).
2. **Initial correspondences** (the paper's 10–20 hand-picked ones): per panel, the centroids of the observed
   points in three slabs along the panel's long axis ↔ the same slabs of the panel's region of anny's surface
   (21 pairs for the 7 panels).
3. **Non-rigid ICP** on ``f_init`` (torch, anny differentiable): anny's six phenotype parameters, the root
   rotation and translation, and the rotations of the 15 non-root joint bones minimise a pseudo-Huber loss of
   the distance from each labeled point to its correspondence on anny's posed mesh, the correspondence being the
   closest point on the faces of the point's panel (libigl ``point_mesh_squared_distance``; barycentric), updated
   every ``icp_update`` steps.
4. **Corners unseen in f_init**: later frames with the most unregistered corners are fitted with the phenotype
   fixed (pose only, the registered corners as correspondences), and their newly seen corners are projected to the
   closest point of their panel as before. Corners seen in no frame are placed from the sewing pattern (their grid
   position in the panel, mapped by an affine fit to the nearest registered corners of the panel), projected onto
   their panel's rest surface, and counted (``unobserved``).
5. **Pattern layout** (:func:`layout_panels`): each panel's corners re-placed as an as-rigid-as-possible image of
   the panel's flat grid, pulled (robustly) towards the registered points and kept on the rest surface, so that
   corners that slid along the surface in steps 3-4 no longer fold their quads. The rest mesh is built on this
   layout (``Registration.layout_faces`` / ``layout_bary``); the model's corners stay where they were registered
   (options: those of the folded quads take their laid-out place with ``layout_fix_folds``, all of them with
   ``layout_rest_shape``).
6. The initial model (``model_from_registration``): Ṽ⁰ = the registered points on anny's rest mesh of the fitted
   phenotype, W⁰ = anny's weights interpolated barycentrically and merged into 16 joints, J⁰ = anny's bone heads.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass, field

import numpy as np

from .anny_init import JOINTS_16, model_from_corners

__all__ = [
    "RegistrationError",
    "Registration",
    "SequencePoints",
    "bad_quads",
    "choose_rest_frame",
    "layout_panels",
    "load_run_points",
    "load_truth_points",
    "model_from_registration",
    "register",
]


class RegistrationError(ValueError):
    """The sequence or suit cannot be registered (the message says why and names the file or frame)."""


@dataclass
class SequencePoints:
    """Labeled 3D points of a sequence: per frame, corner ids and world points (mm)."""

    frames: list[int]
    ids: list[np.ndarray]  # per frame (P,) int64
    xyz: list[np.ndarray]  # per frame (P, 3) float64
    source: str = ""

    def __len__(self) -> int:
        return len(self.frames)

    def counts(self) -> np.ndarray:
        return np.array([len(i) for i in self.ids])


def load_run_points(run_dir, frames=None) -> SequencePoints:
    """The labeled points of a ``suitcap-run`` folder: ``temporal/{frame:06d}.json`` (after the temporal label
    propagation) where the run has one for every frame, else ``frames/{frame:06d}.json``."""
    d = os.path.join(os.fspath(run_dir), "frames")
    if not os.path.isdir(d):
        raise RegistrationError(f"{d}: no frames folder (not a suitcap-run output)")
    names = sorted(n for n in os.listdir(d) if n.endswith(".json"))
    t = os.path.join(os.fspath(run_dir), "temporal")
    if names and os.path.isdir(t) and sorted(n for n in os.listdir(t) if n.endswith(".json")) == names:
        d = t
    out = SequencePoints([], [], [], source=os.fspath(run_dir))
    for n in names:
        path = os.path.join(d, n)
        try:
            with open(path, encoding="utf-8") as f:
                doc = json.load(f)
            f_no = int(doc["frame"])
            pts = doc["points"]
            ids = np.array([int(p["id"]) for p in pts], dtype=np.int64)
            xyz = np.array([p["xyz_mm"] for p in pts], dtype=np.float64).reshape(-1, 3)
        except (OSError, ValueError, KeyError, TypeError) as e:
            raise RegistrationError(f"{path}: not a suitcap frame file ({type(e).__name__}: {e})") from None
        if not np.isfinite(xyz).all():
            raise RegistrationError(f"{path}: points: non-finite xyz_mm")
        if frames is not None and f_no not in frames:
            continue
        out.frames.append(f_no)
        out.ids.append(ids)
        out.xyz.append(xyz)
    if not out.frames:
        raise RegistrationError(f"{d}: no frame files")
    return out


def load_truth_points(capture_dir, min_cameras: int = 2, noise_mm: float = 0.0, seed: int = 0, frames=None):
    """The studio's truth corners seen (state ``visible``) by at least ``min_cameras`` cameras, plus optional
    Gaussian noise: a stand-in for the pipeline's labeled points on long sequences that are too slow to render."""
    cap = os.fspath(capture_dir)
    tf = os.path.join(cap, "truth", "frames")
    ti = os.path.join(cap, "truth", "images")
    if not os.path.isdir(tf):
        raise RegistrationError(f"{tf}: no truth frames (not a studio capture)")
    cams = sorted(os.listdir(ti)) if os.path.isdir(ti) else []
    rng = np.random.default_rng(seed)
    out = SequencePoints([], [], [], source=cap)
    for n in sorted(os.listdir(tf)):
        if not n.endswith(".json"):
            continue
        f_no = int(n[:-5])
        if frames is not None and f_no not in frames:
            continue
        with open(os.path.join(tf, n), encoding="utf-8") as f:
            doc = json.load(f)
        xyz = np.array([c["xyz_mm"] for c in doc["corners"]], dtype=np.float64)
        seen = np.zeros(len(xyz), dtype=np.int64)
        for c in cams:
            p = os.path.join(ti, c, n)
            if not os.path.exists(p):
                continue
            with open(p, encoding="utf-8") as f:
                im = json.load(f)
            for k in im["corners"]:
                if k.get("state", "visible" if k.get("visible") else "hidden") == "visible":
                    seen[k["id"]] += 1
        ids = np.flatnonzero(seen >= min_cameras) if cams else np.arange(len(xyz))
        x = xyz[ids] + (rng.normal(0.0, noise_mm, (len(ids), 3)) if noise_mm > 0 else 0.0)
        out.frames.append(f_no)
        out.ids.append(ids.astype(np.int64))
        out.xyz.append(x)
    if not out.frames:
        raise RegistrationError(f"{tf}: no truth frame files")
    return out


# --------------------------------------------------------------------------------------------------------------
# anny, differentiable


def _bary(p, a, b, c):
    """Barycentric coordinates of points p (P, 3) in triangles (a, b, c) (each (P, 3)), of their plane projection."""
    v0, v1, v2 = b - a, c - a, p - a
    d00 = (v0 * v0).sum(1)
    d01 = (v0 * v1).sum(1)
    d11 = (v1 * v1).sum(1)
    d20 = (v2 * v0).sum(1)
    d21 = (v2 * v1).sum(1)
    den = np.where(np.abs(d00 * d11 - d01 * d01) < 1e-18, 1e-18, d00 * d11 - d01 * d01)
    v = (d11 * d20 - d01 * d21) / den
    w = (d00 * d21 - d01 * d20) / den
    out = np.stack([1.0 - v - w, v, w], 1)
    out = np.clip(out, 0.0, 1.0)  # the closest point lies in the triangle: only rounding leaves it
    return out / out.sum(1, keepdims=True)


class _Anny:
    """anny posed in the studio world, differentiable in its phenotype, root transform and joint-bone rotations."""

    def __init__(self, joints=JOINTS_16):
        import torch

        from suitcap.studio import body as bodymod
        from suitcap.studio import suitgen

        self.torch = torch
        self.model = bodymod.load_model()
        self.tm = bodymod.template()
        self.labels = list(self.tm.bone_labels)
        # the posed bones: each joint's own bone (the root's rotation is the global one)
        self.bones = [self.labels.index(j[2]) for j in joints if j[1] is not None]
        _, self.panel_of_face = suitgen.make_panels(self.tm)
        self.faces = self.tm.faces

    def panel_faces(self, panel_index: int) -> np.ndarray:
        return np.flatnonzero(self.panel_of_face == panel_index)

    def params(self, phenotype=None):
        t = self.torch
        ph = phenotype or {}
        from suitcap.studio.body import PHENOTYPE_KEYS

        x = np.clip([ph.get(k, 0.5) for k in PHENOTYPE_KEYS], 1e-3, 1 - 1e-3)
        logit = t.tensor(np.log(x / (1 - x)), dtype=t.float64)
        return {
            "phenotype_logit": logit.requires_grad_(True),
            "root_rotvec": t.zeros(3, dtype=t.float64, requires_grad=True),
            "translation": t.zeros(3, dtype=t.float64, requires_grad=True),
            "bone_rotvec": t.zeros(len(self.bones), 3, dtype=t.float64, requires_grad=True),
        }

    def phenotype(self, p) -> dict:
        from suitcap.studio.body import PHENOTYPE_KEYS

        v = self.torch.sigmoid(p["phenotype_logit"]).detach().numpy()
        return {k: float(x) for k, x in zip(PHENOTYPE_KEYS, v, strict=False)}

    def _rot(self, rv):
        t = self.torch
        th = t.sqrt((rv * rv).sum(-1, keepdim=True) + 1e-24)[..., None]
        k = rv / th[..., 0]
        K = t.zeros(rv.shape[:-1] + (3, 3), dtype=rv.dtype)
        K[..., 0, 1], K[..., 0, 2], K[..., 1, 2] = -k[..., 2], k[..., 1], -k[..., 0]
        K = K - K.transpose(-1, -2)
        eye = t.eye(3, dtype=rv.dtype).expand(K.shape)
        return eye + t.sin(th) * K + (1 - t.cos(th)) * (K @ K)

    def _forward(self, p, posed: bool):
        """anny's output for p's phenotype, its joint bones posed (or all at rest)."""
        t = self.torch
        from suitcap.studio.body import PHENOTYPE_KEYS

        ph = t.sigmoid(p["phenotype_logit"])
        kw = {k: ph[i : i + 1] for i, k in enumerate(PHENOTYPE_KEYS)}
        pose = t.eye(4, dtype=t.float64).repeat(1, len(self.labels), 1, 1)
        if posed:
            pose[0, self.bones, :3, :3] = self._rot(p["bone_rotvec"])
        return self.model(pose_parameters=pose, phenotype_kwargs=kw)

    def vertices(self, p, posed: bool = True):
        """(V, 3) mm in the studio world: posed by p, or the fitted phenotype's rest mesh (feet on the floor)."""
        t = self.torch
        out = self._forward(p, posed)
        v = out["vertices"][0]
        if not posed:
            return 1000.0 * (v - t.stack([t.zeros((), dtype=v.dtype), t.zeros((), dtype=v.dtype), v[:, 2].min()]))
        head = out["bone_poses"][0, 0, :3, 3]
        r = self._rot(p["root_rotvec"])
        return 1000.0 * ((v - head) @ r.T + head) + p["translation"]

    def rest_root_and_lift(self, p) -> tuple[np.ndarray, float]:
        """The root joint (anny metres) and the lift that puts the feet on the floor (mm) of p's rest mesh."""
        with self.torch.no_grad():
            out = self._forward(p, posed=False)
        return out["bone_poses"][0, 0, :3, 3].numpy(), -1000.0 * float(out["vertices"][0, :, 2].min())


def _kabsch(src: np.ndarray, dst: np.ndarray, w=None):
    """R, t minimising Σ w ‖R src + t − dst‖² (rows are points)."""
    w = np.ones(len(src)) if w is None else np.asarray(w, float)
    cs = (w[:, None] * src).sum(0) / w.sum()
    cd = (w[:, None] * dst).sum(0) / w.sum()
    h = ((src - cs) * w[:, None]).T @ (dst - cd)
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(vt.T @ u.T))
    r = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    return r, cd - r @ cs


def _rotvec(r: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(r).as_rotvec()


# --------------------------------------------------------------------------------------------------------------


@dataclass
class Registration:
    """Where every suit corner sits on anny, for the fitted phenotype."""

    phenotype: dict
    faces: np.ndarray  # (N,) anny template triangle of each corner
    bary: np.ndarray  # (N, 3) barycentric coordinates in it
    source_frame: np.ndarray  # (N,) frame whose point registered the corner, -1 = seen in no frame (interpolated)
    f_init: int
    report: dict = field(default_factory=dict)
    # the pattern layout's placement (step 5), what the rest mesh is built on; None = faces / bary
    layout_faces: np.ndarray | None = None
    layout_bary: np.ndarray | None = None


@dataclass
class RegisterOptions:
    min_fraction: float = 0.9  # rest-like frame candidates: ≥ this × the best frame's corner count
    max_rest_rms_mm: float = 150.0  # no candidate's panel centroids fit the A-pose this well → error
    min_points: int = 200  # fewer labeled points in f_init → error
    icp_steps: int = 120  # Adam steps of the non-rigid ICP on f_init
    icp_update: int = 15  # closest-point correspondences recomputed every this many steps
    huber_mm: float = 10.0  # pseudo-Huber scale of the point distances
    pose_prior: float = 1.0  # mm² per rad² on the joint-bone rotations
    extra_frames: int = 12  # later frames fitted to register corners unseen in f_init
    extra_steps: int = 40
    lr: float = 0.03
    # the ICP on f_init must end within this RMS (mm), else the registration is an error: measured 3.9 mm on the
    # studio's rest-like frames, 38 mm on a frame the cameras saw only half of (a failed fit: a garbage model)
    max_icp_rms_mm: float = 20.0
    # an extra frame is used only if its pose fit (the registered corners) ends within this RMS (mm); measured
    # 6.9-23 mm on the 8 s calisthenics run, 100-250 mm on squats and lunges fitted from the rest pose
    max_extra_rms_mm: float = 30.0
    # step 5, the pattern layout (ARAP of each panel's flat grid against the registered corners): the data weight
    # (per grid unit of the spring network; 0 = off), the neighbourhood (grid units), the Cauchy scale of the
    # data residuals (x the panel's square) and the iterations. Measured on the whole calisthenics (310 frames):
    # 60 of the 1201 quads folded or distorted -> 1 at weight 0.2 (the prototype: 12 at 1.0, 21 at 3.0)
    layout_weight: float = 0.2
    layout_radius: float = 2.5
    layout_sigma: float = 1.0
    layout_iterations: int = 30
    # the model's rest shape from the laid-out corners too, not only the rest mesh's connectivity. Measured on the
    # whole calisthenics: held-out fit error 2.54 -> 1.07 mm, but breathing at naturally hidden chest corners
    # 0.92 -> 0.83 of the truth's and, on the 10-frame test sequence, hidden corners 4.4 -> 6.3 mm (docs/body.md)
    layout_rest_shape: bool = False
    # only the corners of the quads registration folded take their laid-out place in the model (ignored with
    # layout_rest_shape). Measured on the whole calisthenics (with the modes' 60 refits): held-out fit 2.54 ->
    # 0.80 mm, all hidden corners p95 11.3 -> 5.0 mm, the refined rest shape's folded quads 45 -> 10; breathing at
    # naturally hidden chest corners 0.97 -> 0.93. Off: on scripts/demo's 2 frames it moves observed corners up to
    # 180 mm, refinement then treats them as mislabels and its fit ends 4.28 mm off instead of 0.08 (docs/body.md)
    layout_fix_folds: bool = False


def _panel_slabs(points: np.ndarray, axis: np.ndarray, centre: np.ndarray, edges: np.ndarray):
    s = (points - centre) @ axis
    out = []
    for a, b in zip(edges[:-1], edges[1:], strict=False):
        m = (s >= a) & (s < b)
        out.append(points[m].mean(0) if m.sum() >= 3 else None)
    return out


def choose_rest_frame(seq: SequencePoints, corner_panel: np.ndarray, anny: _Anny, opt: RegisterOptions):
    """f_init (index into seq) and a report: the rest-like frame with the most corners (module docstring, step 1)."""
    counts = seq.counts()
    best = counts.max()
    rest = anny.vertices(anny.params(), posed=False).detach().numpy()
    npan = int(corner_panel.max()) + 1
    ref = []
    for pi in range(npan):
        fs = anny.panel_faces(pi)
        ref.append(rest[np.unique(anny.faces[fs])].mean(0) if len(fs) else None)
    cands = np.flatnonzero(counts >= opt.min_fraction * best)
    scores = []
    for k in cands:
        src, dst, w = [], [], []
        for pi in range(npan):
            m = corner_panel[seq.ids[k]] == pi
            if m.sum() >= 10 and ref[pi] is not None:
                src.append(ref[pi])
                dst.append(seq.xyz[k][m].mean(0))
                w.append(m.sum())
        if len(src) < 3:
            scores.append(np.inf)
            continue
        src, dst = np.array(src), np.array(dst)
        r, t = _kabsch(src, dst, w)
        scores.append(float(np.sqrt(np.average(((src @ r.T + t - dst) ** 2).sum(1), weights=w))))
    scores = np.array(scores)
    if not len(scores) or not np.isfinite(scores).any() or scores.min() > opt.max_rest_rms_mm:
        raise RegistrationError(
            f"{seq.source}: no rest-like frame: the best of {len(cands)} candidate frames fits the A-pose's panel "
            f"centroids to {scores.min() if len(scores) else float('nan'):.0f} mm RMS (limit {opt.max_rest_rms_mm:.0f})"
        )
    k = int(cands[int(np.argmin(scores))])
    return k, {
        "frame": int(seq.frames[k]),
        "points": int(counts[k]),
        "panel_centroid_rms_mm": float(scores.min()),
        "candidates": int(len(cands)),
    }


def _closest_on_panels(anny: _Anny, verts: np.ndarray, pts: np.ndarray, panel: np.ndarray):
    """Closest point on the faces of each point's panel: (face, bary, distance)."""
    import igl

    face = np.zeros(len(pts), dtype=np.int64)
    bary = np.zeros((len(pts), 3))
    dist = np.zeros(len(pts))
    for pi in np.unique(panel):
        m = np.flatnonzero(panel == pi)
        fs = anny.panel_faces(int(pi))
        F = np.ascontiguousarray(anny.faces[fs], dtype=np.int64)
        d2, idx, c = igl.point_mesh_squared_distance(np.ascontiguousarray(pts[m]), np.ascontiguousarray(verts), F)
        fi = fs[np.asarray(idx).astype(np.int64)]
        tri = verts[anny.faces[fi]]
        face[m] = fi
        bary[m] = _bary(np.asarray(c), tri[:, 0], tri[:, 1], tri[:, 2])
        dist[m] = np.sqrt(np.maximum(np.asarray(d2), 0))
    return face, bary, dist


def _fit(anny: _Anny, p: dict, pts, face, bary, steps, opt, free_phenotype: bool, refresh=None, progress=None):
    """Adam on the pseudo-Huber point loss; ``refresh(verts) -> (face, bary)`` renews correspondences."""
    t = anny.torch
    names = ["root_rotvec", "translation", "bone_rotvec"] + (["phenotype_logit"] if free_phenotype else [])
    groups = [{"params": [p[n]], "lr": (opt.lr * 30 if n == "translation" else opt.lr)} for n in names]
    adam = t.optim.Adam(groups)
    x = t.as_tensor(pts)
    c2 = opt.huber_mm**2
    loss_v = rms = float("nan")
    for s in range(steps):
        if refresh is not None and s % opt.icp_update == 0:
            with t.no_grad():
                v = anny.vertices(p).numpy()
            face, bary = refresh(v)
        tri = t.as_tensor(anny.faces[face])
        b = t.as_tensor(bary)
        adam.zero_grad()
        v = anny.vertices(p)
        y = (v[tri] * b[..., None]).sum(1)
        d2 = ((y - x) ** 2).sum(1)
        loss = (t.sqrt(d2 + c2) - opt.huber_mm).mean() + opt.pose_prior * (p["bone_rotvec"] ** 2).sum() / len(pts)
        loss.backward()
        adam.step()
        loss_v = float(loss.detach())
        rms = float(t.sqrt(d2.detach().mean()))
        if progress is not None and (s % 20 == 0 or s == steps - 1):
            progress(s, steps, rms)
    return face, bary, rms, loss_v


def register(seq: SequencePoints, topology, opt: RegisterOptions | None = None, joints=JOINTS_16, progress=None):
    """Register every suit corner of ``topology`` (``suit/topology.json`` path or dict) to anny (module docstring)."""
    opt = opt or RegisterOptions()
    t0 = time.time()
    topo = _load_topology(topology)
    n = int(topo["num_corners"])
    panel_names = list(dict.fromkeys(topo["corner_panel"]))
    for k, ids in enumerate(seq.ids):
        if len(ids) and (ids.min() < 0 or ids.max() >= n):
            raise RegistrationError(
                f"{seq.source}: frame {seq.frames[k]}: corner id {int(ids.max())} is not a corner of the suit "
                f"({n} corners): the suit definition does not match the points"
            )
    anny = _Anny(joints)
    # the suit's panels in the order suitgen.make_panels gives them on the template
    from suitcap.studio import suitgen

    tm_panels, _ = suitgen.make_panels(anny.tm)
    order = [p.name for p in tm_panels]
    missing = [p for p in panel_names if p not in order]
    if missing:
        raise RegistrationError(
            f"topology: corner_panel: panels {missing} are not body parts of anny's suit panels ({', '.join(order)})"
        )
    corner_panel = np.array([order.index(p) for p in topo["corner_panel"]], dtype=np.int64)

    def log(msg):
        if progress is not None:
            progress(msg)

    if not len(seq) or seq.counts().max() < opt.min_points:
        best = int(seq.counts().max()) if len(seq) else 0
        raise RegistrationError(
            f"{seq.source}: at most {best} labeled points in a frame, at least {opt.min_points} needed to register "
            "the suit"
        )
    k0, rest_report = choose_rest_frame(seq, corner_panel, anny, opt)
    ids0, x0 = seq.ids[k0], seq.xyz[k0]
    if len(ids0) < opt.min_points:
        raise RegistrationError(
            f"{seq.source}: frame {seq.frames[k0]}: {len(ids0)} labeled points, at least {opt.min_points} needed to "
            "register the suit"
        )
    log(
        f"register: rest-like frame {seq.frames[k0]} ({len(ids0)} points, panel centroids "
        f"{rest_report['panel_centroid_rms_mm']:.0f} mm from the A-pose)"
    )

    # initial correspondences (step 2): panel centroids, then three slabs per panel along its long axis
    p = anny.params()
    with anny.torch.no_grad():
        rest = anny.vertices(p, posed=False).numpy()
    pan0 = corner_panel[ids0]
    r, tr = np.eye(3), np.zeros(3)
    pairs = 0
    for use_slabs in (False, True):
        src, dst, w = [], [], []
        for pi in range(len(order)):
            fs = anny.panel_faces(pi)
            m = pan0 == pi
            if not len(fs) or m.sum() < 10:
                continue
            pv = rest[np.unique(anny.faces[fs])]
            c = pv.mean(0)
            if not use_slabs:
                src.append(c)
                dst.append(x0[m].mean(0))
                w.append(m.sum())
                continue
            axis = np.linalg.svd(pv - c, full_matrices=False)[2][0]
            s_a = (pv - c) @ axis
            edges = np.quantile(s_a, [0.0, 1 / 3, 2 / 3, 1.0])
            edges[0] -= 1e3
            edges[-1] += 1e3
            # the measured points in the same slabs, after the centroid alignment (rest frame)
            xr = (x0[m] - tr) @ r
            for a_c, x_c in zip(_panel_slabs(pv, axis, c, edges), _panel_slabs(xr, axis, c, edges), strict=False):
                if a_c is not None and x_c is not None:
                    src.append(a_c)
                    dst.append(r @ x_c + tr)
                    w.append(1.0)
        src, dst = np.array(src), np.array(dst)
        r, tr = _kabsch(src, dst, w)
        pairs = len(src)
    # posed = 1000 (R (v − h) + h) + t (v in anny metres) reproduces r·rest + tr for R = r, rest = 1000 v + L e_z
    head, lift = anny.rest_root_and_lift(p)
    hm = 1000.0 * head
    with anny.torch.no_grad():
        p["root_rotvec"][:] = anny.torch.as_tensor(_rotvec(r))
        p["translation"][:] = anny.torch.as_tensor(tr + r @ np.array([0.0, 0.0, lift]) + r @ hm - hm)
    log(f"register: rigid start from {pairs} panel-slab correspondences")
    # panel-restricted non-rigid ICP (step 3)

    def refresh(v):
        f, b, _ = _closest_on_panels(anny, v, x0, pan0)
        return f, b

    def prog(s, steps, rms):
        log(
            f"register: ICP on frame {seq.frames[k0]}: step {s + 1}/{steps}, RMS {rms:.1f} mm "
            f"({time.time() - t0:.0f} s)"
        )

    face0, bary0, rms0, _ = _fit(anny, p, x0, None, None, opt.icp_steps, opt, True, refresh, prog)
    with anny.torch.no_grad():
        v = anny.vertices(p).numpy()
    face0, bary0, dist0 = _closest_on_panels(anny, v, x0, pan0)
    phen = anny.phenotype(p)
    icp_rms = float(np.sqrt((dist0**2).mean()))
    log(
        f"register: frame {seq.frames[k0]}: RMS {icp_rms:.2f} mm, phenotype "
        + ", ".join(f"{k} {x:.2f}" for k, x in phen.items())
    )
    if not icp_rms <= opt.max_icp_rms_mm:
        raise RegistrationError(
            f"{seq.source}: registration failed: the fit of anny to the rest-like frame {seq.frames[k0]} "
            f"({len(ids0)} points) ends {icp_rms:.1f} mm RMS from them (limit {opt.max_icp_rms_mm:.0f} mm): the frame "
            "is not rest-like enough or the cameras see too little of the body (give a sequence with an A-pose "
            "the cameras see whole)"
        )

    faces = np.full(n, -1, dtype=np.int64)
    bary = np.zeros((n, 3))
    src_frame = np.full(n, -1, dtype=np.int64)
    faces[ids0], bary[ids0], src_frame[ids0] = face0, bary0, seq.frames[k0]

    # step 4: later frames reveal more corners; a frame whose pose the fit cannot reach from f_init's (a squat
    # seen from a rest pose) is skipped, not used to place corners
    extra = []
    tried = np.zeros(len(seq), dtype=bool)
    accepted = 0
    for _ in range(3 * opt.extra_frames):
        if accepted >= opt.extra_frames:
            break
        reg = faces >= 0
        gain = np.array([0 if tried[j] else int((~reg[ids]).sum()) for j, ids in enumerate(seq.ids)])
        k = int(np.argmax(gain))
        if gain[k] < 5:
            break
        tried[k] = True
        ids, x = seq.ids[k], seq.xyz[k]
        known = reg[ids]
        pk = {kk: vv.detach().clone().requires_grad_(True) for kk, vv in p.items()}
        _, _, rms_k, _ = _fit(anny, pk, x[known], faces[ids[known]], bary[ids[known]], opt.extra_steps, opt, False)
        if not rms_k <= opt.max_extra_rms_mm:
            extra.append({"frame": int(seq.frames[k]), "skipped": True, "pose_rms_mm": rms_k})
            log(f"register: frame {seq.frames[k]}: skipped (pose RMS {rms_k:.1f} mm > {opt.max_extra_rms_mm:.0f})")
            continue
        with anny.torch.no_grad():
            v = anny.vertices(pk).numpy()
        new = ~known
        f, b, d = _closest_on_panels(anny, v, x[new], corner_panel[ids[new]])
        faces[ids[new]], bary[ids[new]], src_frame[ids[new]] = f, b, seq.frames[k]
        accepted += 1
        extra.append(
            {
                "frame": int(seq.frames[k]),
                "new_corners": int(new.sum()),
                "pose_rms_mm": rms_k,
                "new_rms_mm": float(np.sqrt((d**2).mean())),
            }
        )
        log(f"register: frame {seq.frames[k]}: +{int(new.sum())} corners (pose RMS {rms_k:.1f} mm)")

    # corners seen nowhere: neighbours' mean rest position, projected onto the panel (rest mesh)
    with anny.torch.no_grad():
        rest = anny.vertices(p, posed=False).numpy()
    unseen = np.flatnonzero(faces < 0)
    blind = [order[pi] for pi in np.unique(corner_panel) if (faces[corner_panel == pi] >= 0).sum() < 3]
    if blind:
        log(
            f"register: warning: panels {', '.join(blind)} were seen in (almost) no frame: their corners are "
            "laid out from the pattern over the panel's region of anny and the model is unreliable there "
            "(record a sequence that shows them)"
        )
    if len(unseen):
        _interpolate_unseen(anny, rest, topo, corner_panel, faces, bary)
    layout = {}
    lay_faces, lay_bary = faces.copy(), bary.copy()
    if opt.layout_weight > 0 and "corner_grid" not in topo:
        log("register: warning: the topology has no corner_grid: no pattern layout, the rest mesh may not close")
    elif opt.layout_weight > 0:
        layout = layout_panels(anny, rest, topo, corner_panel, lay_faces, lay_bary, src_frame >= 0, opt)
        log(
            f"register: pattern layout: {layout['bad_quads_before']} -> {layout['bad_quads_after']} folded or "
            f"distorted quads, corners moved median {layout['moved_median_mm']:.1f} mm, max "
            f"{layout['moved_max_mm']:.1f} mm"
        )
    rep = {
        "rest_frame": rest_report,
        "icp_rms_mm": float(np.sqrt((dist0**2).mean())),
        "icp_points": int(len(ids0)),
        "extra_frames": extra,
        "unobserved_corners": int(len(unseen)),
        "unregistered_panels": blind,
        "layout": layout,
        "phenotype": phen,
        "seconds": time.time() - t0,
    }
    if opt.layout_rest_shape:
        faces, bary = lay_faces, lay_bary
    elif layout and opt.layout_fix_folds:
        # only the corners of the quads registration folded take their laid-out place
        bc = np.asarray(layout["bad_corners"], dtype=np.int64)
        faces[bc], bary[bc] = lay_faces[bc], lay_bary[bc]
    return Registration(phen, faces, bary, src_frame, int(seq.frames[k0]), rep, lay_faces, lay_bary)


def _interpolate_unseen(anny, rest, topo, corner_panel, faces, bary, neighbours: int = 12):
    """Corners seen in no frame: placed from the suit's sewing pattern. Each corner's grid position in its panel
    (``corner_grid``) is mapped to the rest surface by an affine fit (grid → mm) to the ``neighbours`` nearest
    registered corners of the same panel in the grid, then projected onto the panel's faces of the rest mesh. (A
    panel is a true-scale flattened pattern, so near the registered corners the map is close to an isometry; this
    extrapolates the panel's shape where iterated neighbour averaging would shrink it.)"""
    known = faces >= 0
    pos = np.zeros((len(faces), 3))
    tri = rest[anny.faces[faces[known]]]
    pos[known] = (tri * bary[known][..., None]).sum(1)
    grid = np.asarray(topo.get("corner_grid", np.zeros((len(faces), 2))), dtype=np.float64).reshape(-1, 2)
    todo = np.flatnonzero(~known)
    # the grid step in mm: the median edge of the quads whose corners are registered
    step = []
    for q in topo["quads"]:
        c = q["corners"]
        if known[c].all():
            step += [np.linalg.norm(pos[c[k]] - pos[c[(k + 1) % 4]]) for k in range(4)]
    step = float(np.median(step)) if step else 30.0
    for pi in np.unique(corner_panel[todo]):
        members = np.flatnonzero(corner_panel == pi)
        same = members[known[members]]
        unk = members[~known[members]]
        if len(same) >= 3:
            for i in unk:
                d = np.linalg.norm(grid[same] - grid[i], axis=1)
                nb = same[np.argsort(d)[:neighbours]]
                a = np.c_[grid[nb], np.ones(len(nb))]
                coef, *_ = np.linalg.lstsq(a, pos[nb], rcond=None)
                pos[i] = np.r_[grid[i], 1.0] @ coef
        else:
            # a panel (almost) never seen: its pattern laid out over the panel's region of the template, principal
            # axes to principal axes (the result is reported as unreliable: ``unregistered_panels``)
            pv = rest[np.unique(anny.faces[anny.panel_faces(int(pi))])]
            c = pv.mean(0)
            axes = np.linalg.svd(pv - c, full_matrices=False)[2][:2]
            g = grid[members] - grid[members].mean(0)
            gax = np.linalg.svd(g, full_matrices=False)[2] if len(g) >= 2 else np.eye(2)
            uv = g @ gax.T * step
            pos[unk] = c + uv[~known[members]] @ axes
    f, b, _ = _closest_on_panels(anny, rest, pos[todo], corner_panel[todo])
    faces[todo], bary[todo] = f, b


def bad_quads(x: np.ndarray, quads: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """Quads (Q, 4, clockwise seen from outside) folded or distorted at corner positions ``x`` (N, 3), given the
    surface's outward normal at each corner: the quad's normal more than 60° from its corners' (or flipped), or an
    edge longer than 2x or shorter than 0.3x the median edge (the criteria docs/body.md reports)."""
    qn = np.cross(x[quads[:, 2]] - x[quads[:, 0]], x[quads[:, 3]] - x[quads[:, 1]])  # right-hand: inwards
    ref = normals[quads].sum(axis=1)
    cos = -np.einsum("ij,ij->i", qn, ref) / (np.linalg.norm(qn, axis=1) * np.linalg.norm(ref, axis=1) + 1e-12)
    e = np.linalg.norm(x[quads] - x[np.roll(quads, -1, axis=1)], axis=2)
    med = np.median(e)
    return (cos < 0.5) | (e.max(axis=1) > 2 * med) | (e.min(axis=1) < 0.3 * med)


def layout_panels(anny, rest, topo, corner_panel, faces, bary, seen, opt: RegisterOptions) -> dict:
    """Step 5: the registered corners re-placed as a near-isometric image of their panel's flat pattern (in place).

    A corner projected independently to its closest point (steps 3, 4) can slide along the surface: where the body
    model and the actor differ, neighbours swap or bunch and their quads fold (60 of 1201 on the whole
    calisthenics), and the rest mesh cannot close there. The suit is a printed grid, so each panel's corners are
    laid out by as-rigid-as-possible deformation (Sorkine & Alexa 2007) of the panel's grid (``corner_grid`` x the
    panel's square, the median registered chord per grid unit): springs between corners up to
    ``layout_radius`` grid units apart (weight 1/d²), each corner's local rotation a 3x2 orthonormal frame turned
    to the surface's outer side, a Cauchy-robust pull (``layout_weight``, scale ``layout_sigma`` squares) to the
    registered point of every corner some frame showed (the interpolated ones have none), and every iteration
    ends with a projection onto the panel's faces of the rest mesh (libigl). Hand-written (numpy, scipy.sparse):
    libigl's ARAP takes only hard constraints and triangle meshes. Returns a report."""
    import igl
    import scipy.sparse as sp
    import scipy.sparse.linalg as spl
    from scipy.spatial import cKDTree

    af = np.asarray(anny.faces, dtype=np.int64)
    fn = np.cross(rest[af[:, 1]] - rest[af[:, 0]], rest[af[:, 2]] - rest[af[:, 0]])  # anny: ccw, outwards
    fn /= np.linalg.norm(fn, axis=1, keepdims=True) + 1e-12
    grid = np.asarray(topo["corner_grid"], dtype=np.float64).reshape(-1, 2)
    quads = np.array([q["corners"] for q in topo["quads"]], dtype=np.int64).reshape(-1, 4)
    x0 = np.einsum("nk,nkc->nc", bary, rest[af[faces]])
    bad0 = bad_quads(x0, quads, fn[faces])
    before = int(bad0.sum())
    for pi in np.unique(corner_panel):
        m = np.flatnonzero(corner_panel == pi)
        pairs = cKDTree(grid[m]).query_pairs(opt.layout_radius, output_type="ndarray")
        if len(m) < 3 or len(pairs) == 0:
            continue
        i, j = pairs[:, 0], pairs[:, 1]
        dg = np.linalg.norm(grid[m][i] - grid[m][j], axis=1)
        y = x0[m]
        # the panel's square: the median chord per grid unit over every spring (a curved panel's chords set it)
        step = float(np.median(np.linalg.norm(y[i] - y[j], axis=1) / dg))
        p2 = grid[m] * step
        w = 1.0 / dg**2
        n = len(m)
        wm = sp.coo_matrix((np.r_[w, w], (np.r_[i, j], np.r_[j, i])), shape=(n, n)).tocsr()
        lap = sp.diags(np.asarray(wm.sum(axis=1)).ravel()) - wm
        fs = anny.panel_faces(int(pi))
        pf = np.ascontiguousarray(af[fs])
        c0 = np.where(seen[m], opt.layout_weight, 0.0)
        x, fi = y.copy(), faces[m].copy()
        dp = p2[i] - p2[j]
        for _ in range(opt.layout_iterations):
            c = c0 / (1.0 + (np.linalg.norm(x - y, axis=1) / (opt.layout_sigma * step)) ** 2)
            a = np.zeros((n, 3, 2))
            outer = w[:, None, None] * (x[i] - x[j])[:, :, None] * dp[:, None, :]
            np.add.at(a, i, outer)
            np.add.at(a, j, outer)
            u, _, vt = np.linalg.svd(a, full_matrices=False)
            rot = u @ vt
            flip = np.einsum("nc,nc->n", np.cross(rot[:, :, 0], rot[:, :, 1]), fn[fi]) < 0
            u[flip, :, 1] *= -1  # the grid's x right, y up is counter-clockwise seen from outside
            rot = u @ vt
            rhs = c[:, None] * y
            t = 0.5 * w[:, None] * np.einsum("nab,nb->na", rot[i] + rot[j], dp)
            np.add.at(rhs, i, t)
            np.add.at(rhs, j, -t)
            x = spl.spsolve((lap + sp.diags(c + 1e-9)).tocsc(), rhs)
            _, idx, x = igl.point_mesh_squared_distance(np.ascontiguousarray(x), rest, pf)
            fi = fs[np.asarray(idx, dtype=np.int64)]
        tri = rest[af[fi]]
        faces[m], bary[m] = fi, _bary(np.asarray(x), tri[:, 0], tri[:, 1], tri[:, 2])
    x1 = np.einsum("nk,nkc->nc", bary, rest[af[faces]])
    moved = np.linalg.norm(x1 - x0, axis=1)
    return {
        "bad_quads_before": before,
        "bad_corners": np.unique(quads[bad0]).tolist(),
        "bad_quads_after": int(bad_quads(x1, quads, fn[faces]).sum()),
        "moved_median_mm": float(np.median(moved)),
        "moved_max_mm": float(moved.max()),
    }


def _load_topology(topology) -> dict:
    if isinstance(topology, dict):
        doc, path = topology, "topology"
    else:
        path = os.fspath(topology)
        try:
            with open(path, encoding="utf-8") as f:
                doc = json.load(f)
        except (OSError, ValueError) as e:
            raise RegistrationError(f"{path}: cannot read the suit topology ({e})") from None
    for k in ("num_corners", "quads", "corner_panel"):
        if k not in doc:
            raise RegistrationError(f"{path}: {k}: missing (not a suitcap.suit-topology file)")
    if len(doc["corner_panel"]) != int(doc["num_corners"]):
        raise RegistrationError(
            f"{path}: corner_panel: {len(doc['corner_panel'])} entries, expected num_corners = {doc['num_corners']}"
        )
    grid = doc.get("corner_grid")
    try:
        grid_ok = grid is None or np.asarray(grid, dtype=np.float64).shape == (int(doc["num_corners"]), 2)
    except (TypeError, ValueError):
        grid_ok = False
    if not grid_ok:
        raise RegistrationError(f"{path}: corner_grid: expected [i, j] for each of the {doc['num_corners']} corners")
    return doc


def model_from_registration(reg: Registration, topology, suit_name: str = "", joints=JOINTS_16, out=None):
    """The initial actor model (Ṽ⁰, W⁰, J⁰) from a registration (module docstring, step 6)."""
    topo = _load_topology(topology)
    return model_from_corners(
        reg.faces,
        reg.bary,
        reg.phenotype,
        topo,
        suit_name=suit_name,
        joints=joints,
        out=out,
        provenance={"builder": "suitcap.body.register", "f_init": reg.f_init, "registration": reg.report},
    )
