"""The actor model in Python: the ``suitcap.actor-model`` v1 file, linear blend skinning and a per-frame pose fit.

The same model, file format and conventions as the C++ module ``modules/body`` (docs/body.md,
docs/capture-format.md "Actor model"): vertices are the suit's corners (mm), joints carry a name, a parent (-1 for
the root) and a rest position; a pose is a root translation (mm) plus one rotation vector (rad) per joint, about the
joint's rest position in world-aligned rest axes, carried along by the parents; the identity pose maps the rest shape
to itself. ``read_model`` validates exactly what the C++ reader validates, with the same "file: field: message"
errors (raised as :class:`ActorModelError`, a ``ValueError``).

The pose fit here (``fit_pose``: scipy least squares, Huber loss, finite-difference Jacobian) is a reference for tests
and experiments; the pipeline's is the C++ one (``modules/body/pose_fit.h``, the ``lbs`` / ``laplacian`` inpainters).
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "FORMAT",
    "VERSION",
    "WEIGHT_SUM_TOLERANCE",
    "ActorModel",
    "ActorModelError",
    "PoseFit",
    "fit_pose",
    "inverse_skin",
    "read_model",
    "rigid_start_pose",
    "rotvec_to_matrix",
    "skin",
    "skin_jacobian",
    "write_model",
]

FORMAT = "suitcap.actor-model"
VERSION = 1
WEIGHT_SUM_TOLERANCE = 1e-6  # a row of W may deviate from 1 by at most this much


class ActorModelError(ValueError):
    """A malformed actor model; the message names the file and the field."""


@dataclass
class ActorModel:
    rest: np.ndarray  # (N, 3) rest vertices (mm)
    joint_names: list[str]
    parents: list[int]  # -1 for the root
    joints: np.ndarray  # (J, 3) rest joint positions (mm)
    weights: np.ndarray  # (N, J) dense skinning weights, rows sum to 1
    quads: np.ndarray = field(default_factory=lambda: np.zeros((0, 4), np.int64))  # (Q, 4) vertex ids
    triangles: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), np.int64))  # (T, 3) extra faces
    suit: str = ""
    provenance: dict = field(default_factory=dict)
    # optional displacement modes (docs/body.md "Displacement modes"): mean (N, 3) and modes (R, N, 3), or None
    mode_mean: np.ndarray | None = None
    modes: np.ndarray | None = None

    @property
    def num_vertices(self) -> int:
        return int(self.rest.shape[0])

    @property
    def num_joints(self) -> int:
        return len(self.joint_names)

    def order(self) -> list[int]:
        """Joints with every parent before its children (breadth-first from the root)."""
        out = [self.parents.index(-1)]
        for j in out:
            out.extend(c for c, p in enumerate(self.parents) if p == j)
        return out

    def validate(self, source: str = "actor model") -> None:
        _validate(self, source)

    def to_json(self) -> dict:
        w = []
        for row in self.weights:
            nz = np.nonzero(row)[0]
            w.append([[int(j), float(row[j])] for j in nz])
        return {
            "format": FORMAT,
            "version": VERSION,
            "suit": self.suit,
            "num_vertices": self.num_vertices,
            "rest_vertices_mm": self.rest.tolist(),
            "joints": [
                {"name": n, "parent": int(p), "rest_mm": [float(x) for x in r]}
                for n, p, r in zip(self.joint_names, self.parents, self.joints, strict=True)
            ],
            "weights": w,
            "quads": np.asarray(self.quads, dtype=np.int64).tolist(),
            "triangles": np.asarray(self.triangles, dtype=np.int64).tolist(),
            "provenance": self.provenance,
        } | (
            {}
            if self.mode_mean is None
            else {
                "displacement_modes": {
                    "mean_mm": np.asarray(self.mode_mean, float).tolist(),
                    "modes_mm": np.asarray(self.modes, float).reshape(-1, self.num_vertices, 3).tolist(),
                }
            }
        )


def _err(src: str, fld: str, msg: str) -> ActorModelError:
    return ActorModelError(": ".join(x for x in (src, fld, msg) if x))


def _validate(m: ActorModel, src: str) -> None:
    n, nj = m.num_vertices, m.num_joints
    if m.mode_mean is not None:
        if np.shape(m.mode_mean) != (n, 3) or not np.isfinite(m.mode_mean).all():
            raise _err(src, "displacement_modes.mean_mm", f"expected {n} x 3 finite numbers")
        if m.modes is None or np.ndim(m.modes) != 3 or np.shape(m.modes)[1:] != (n, 3):
            raise _err(src, "displacement_modes.modes_mm", f"expected modes of {n} x 3")
        if not np.isfinite(m.modes).all():
            raise _err(src, "displacement_modes.modes_mm", "not finite")
    if m.rest.ndim != 2 or m.rest.shape[1] != 3 or n == 0:
        raise _err(src, "rest_vertices_mm", "expected a non-empty N x 3 array")
    bad = np.nonzero(~np.isfinite(m.rest).all(axis=1))[0]
    if len(bad):
        raise _err(src, f"rest_vertices_mm[{bad[0]}]", "not finite")
    if nj == 0:
        raise _err(src, "joints", "the model has no joints")
    if len(m.parents) != nj or m.joints.shape != (nj, 3):
        raise _err(src, "joints", "names, parents and positions differ in length")
    if len(set(m.joint_names)) != nj:
        raise _err(src, "joints", "duplicate joint names")
    roots = [j for j, p in enumerate(m.parents) if p == -1]
    for j, p in enumerate(m.parents):
        if p != -1 and not 0 <= p < nj:
            raise _err(src, f"joints[{j}].parent", f"parent {p} out of range [-1, {nj})")
        if p == j:
            raise _err(src, f"joints[{j}].parent", "a joint cannot be its own parent")
        if not np.isfinite(m.joints[j]).all():
            raise _err(src, f"joints[{j}].rest_mm", "not finite")
    if not roots:
        raise _err(src, "joints", "no root joint (parent -1)")
    if len(roots) > 1:
        raise _err(src, f"joints[{roots[1]}].parent", f"a second root (joint {roots[0]} is already the root)")
    for j in range(nj):
        k, steps = j, 0
        while k != -1:
            if steps > nj:
                raise _err(src, f"joints[{j}].parent", "the parent chain has a cycle")
            k, steps = m.parents[k], steps + 1
    if m.weights.shape != (n, nj):
        raise _err(src, "weights", f"expected {n} x {nj} weights, got {m.weights.shape[0]} x {m.weights.shape[1]}")
    if not np.isfinite(m.weights).all():
        i = int(np.nonzero(~np.isfinite(m.weights).all(axis=1))[0][0])
        raise _err(src, f"weights[{i}]", "weight not finite")
    neg = np.argwhere(m.weights < 0)
    if len(neg):
        raise _err(src, f"weights[{neg[0][0]}] joint {neg[0][1]}", f"negative weight {m.weights[tuple(neg[0])]:.10g}")
    s = m.weights.sum(axis=1)
    off = np.nonzero(~(np.abs(s - 1.0) <= WEIGHT_SUM_TOLERANCE))[0]
    if len(off):
        i = int(off[0])
        raise _err(src, f"weights[{i}]", f"weights sum to {s[i]:.10g}, expected 1 (within {WEIGHT_SUM_TOLERANCE:g})")
    for name, faces in (("quads", m.quads), ("triangles", m.triangles)):
        faces = np.asarray(faces)
        for q, face in enumerate(faces):
            for k, v in enumerate(face):
                if not 0 <= v < n:
                    raise _err(src, f"{name}[{q}][{k}]", f"vertex {int(v)} out of range [0, {n})")
            if len(set(face.tolist())) != len(face):
                raise _err(src, f"{name}[{q}]", "vertex repeated")


def write_model(path, model: ActorModel) -> None:
    """Validate and write ``model`` atomically (temporary file + rename)."""
    from suitcap.synth.cameramodel import atomic_write_bytes  # noqa: PLC0415

    model.validate(os.fspath(path))
    text = json.dumps(model.to_json(), separators=(",", ":"), allow_nan=False) + "\n"
    d = os.path.dirname(os.fspath(path))
    if d:
        os.makedirs(d, exist_ok=True)
    atomic_write_bytes(os.fspath(path), text.encode())


def _need(obj, key, src, prefix=""):
    if not isinstance(obj, dict) or key not in obj:
        raise _err(src, prefix + key, "missing field")
    return obj[key]


def _num(v, src, fld) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise _err(src, fld, "expected a finite number")
    return float(v)


def _int(v, src, fld) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise _err(src, fld, "expected an integer")
    return v


def _arr(v, src, fld, size=None) -> list:
    if not isinstance(v, list):
        raise _err(src, fld, "expected an array")
    if size is not None and len(v) != size:
        raise _err(src, fld, f"expected {size} entries, got {len(v)}")
    return v


def read_model(path) -> ActorModel:
    """Read and validate an actor-model file (errors name the file and the field)."""
    src = os.fspath(path)
    if not os.path.exists(src):
        raise _err(src, "", "actor model file not found")
    with open(src, encoding="utf-8") as f:
        text = f.read()

    def _reject(c):
        raise ValueError(c)

    try:
        doc = json.loads(text, parse_constant=_reject)
    except ValueError as e:
        raise _err(src, "", f"malformed JSON (NaN and Infinity are not JSON numbers): {e}") from None
    return model_from_json(doc, src)


def model_from_json(doc, src: str = "actor model") -> ActorModel:
    if not isinstance(doc, dict):
        raise _err(src, "", "expected a JSON object")
    if _need(doc, "format", src) != FORMAT:
        raise _err(src, "format", f'expected "{FORMAT}"')
    version = _int(_need(doc, "version", src), src, "version")
    if version != VERSION:
        raise _err(src, "version", f"unsupported version {version} (this build reads {VERSION})")
    n = _int(_need(doc, "num_vertices", src), src, "num_vertices")
    if n <= 0:
        raise _err(src, "num_vertices", "must be positive")
    jr = _arr(_need(doc, "rest_vertices_mm", src), src, "rest_vertices_mm", n)
    rest = np.array(
        [
            [
                _num(x, src, f"rest_vertices_mm[{i}][{k}]")
                for k, x in enumerate(_arr(r, src, f"rest_vertices_mm[{i}]", 3))
            ]
            for i, r in enumerate(jr)
        ],
        dtype=np.float64,
    ).reshape(n, 3)
    jj = _arr(_need(doc, "joints", src), src, "joints")
    names, parents, jpos = [], [], []
    for j, jt in enumerate(jj):
        f = f"joints[{j}]"
        if not isinstance(jt, dict):
            raise _err(src, f, "expected an object")
        name = _need(jt, "name", src, f + ".")
        if not isinstance(name, str):
            raise _err(src, f + ".name", "expected a string")
        names.append(name)
        parents.append(_int(_need(jt, "parent", src, f + "."), src, f + ".parent"))
        r = _arr(_need(jt, "rest_mm", src, f + "."), src, f + ".rest_mm", 3)
        jpos.append([_num(x, src, f"{f}.rest_mm[{k}]") for k, x in enumerate(r)])
    nj = len(names)
    jw = _arr(_need(doc, "weights", src), src, "weights", n)
    w = np.zeros((n, nj))
    for i, row in enumerate(jw):
        seen = set()
        for k, e in enumerate(_arr(row, src, f"weights[{i}]")):
            e = _arr(e, src, f"weights[{i}][{k}]", 2)
            j = _int(e[0], src, f"weights[{i}][{k}][0]")
            if not 0 <= j < nj:
                raise _err(src, f"weights[{i}][{k}][0]", f"joint {j} out of range [0, {nj})")
            if j in seen:
                raise _err(src, f"weights[{i}][{k}][0]", f"joint {j} repeated")
            seen.add(j)
            w[i, j] = _num(e[1], src, f"weights[{i}][{k}][1]")
    faces = {}
    for name, size in (("quads", 4), ("triangles", 3)):
        rows = []
        for q, face in enumerate(_arr(doc.get(name, []), src, name)):
            rows.append(
                [_int(v, src, f"{name}[{q}][{k}]") for k, v in enumerate(_arr(face, src, f"{name}[{q}]", size))]
            )
        faces[name] = np.array(rows, dtype=np.int64).reshape(-1, size)
    suit = doc.get("suit", "")
    if not isinstance(suit, str):
        raise _err(src, "suit", "expected a string")
    prov = doc.get("provenance", {})
    if not isinstance(prov, dict):
        raise _err(src, "provenance", "expected an object")
    mode_mean = modes = None
    if "displacement_modes" in doc:
        dm = doc["displacement_modes"]
        if not isinstance(dm, dict):
            raise _err(src, "displacement_modes", "expected an object")

        def _field(v, f):
            out = np.array(
                [
                    [_num(x, src, f"{f}[{i}][{k}]") for k, x in enumerate(_arr(r, src, f"{f}[{i}]", 3))]
                    for i, r in enumerate(_arr(v, src, f, n))
                ],
                dtype=np.float64,
            )
            return out.reshape(n, 3)

        mode_mean = _field(_need(dm, "mean_mm", src, "displacement_modes."), "displacement_modes.mean_mm")
        jm = _arr(_need(dm, "modes_mm", src, "displacement_modes."), src, "displacement_modes.modes_mm")
        modes = np.array([_field(b, f"displacement_modes.modes_mm[{r}]") for r, b in enumerate(jm)]).reshape(-1, n, 3)
    m = ActorModel(
        rest=rest,
        joint_names=names,
        parents=parents,
        joints=np.array(jpos, dtype=np.float64).reshape(nj, 3),
        weights=w,
        quads=faces["quads"],
        triangles=faces["triangles"],
        suit=suit,
        provenance=prov,
        mode_mean=mode_mean,
        modes=modes,
    )
    m.validate(src)
    return m


# ----------------------------------------------------------------------------------------------- skinning ---


def rotvec_to_matrix(rv: np.ndarray) -> np.ndarray:
    """(..., 3) rotation vectors -> (..., 3, 3) matrices (Rodrigues, stable near 0)."""
    rv = np.asarray(rv, dtype=np.float64)
    t2 = np.sum(rv * rv, axis=-1)[..., None, None]
    k = np.zeros(rv.shape[:-1] + (3, 3))
    k[..., 0, 1], k[..., 0, 2], k[..., 1, 2] = -rv[..., 2], rv[..., 1], -rv[..., 0]
    k = k - np.swapaxes(k, -1, -2)
    small = t2 < 1e-12
    t = np.sqrt(np.where(small, 1.0, t2))
    a = np.where(small, 1 - t2 / 6, np.sin(t) / t)
    b = np.where(small, 0.5 - t2 / 24, (1 - np.cos(t)) / np.where(small, 1.0, t2))
    return np.eye(3) + a * k + b * (k @ k)


def _transforms(model: ActorModel, translation, rotations, world: bool = False):
    """Per joint world rotation (J, 3, 3) and skinning translation (J, 3): A_j(x) = R_j x + c_j.

    With ``world``: also the joints' world positions (J, 3)."""
    rot = rotvec_to_matrix(np.asarray(rotations, dtype=np.float64).reshape(model.num_joints, 3))
    rw = np.zeros((model.num_joints, 3, 3))
    ow = np.zeros((model.num_joints, 3))
    for j in model.order():
        p = model.parents[j]
        if p < 0:
            rw[j] = rot[j]
            ow[j] = model.joints[j] + np.asarray(translation, dtype=np.float64)
        else:
            rw[j] = rw[p] @ rot[j]
            ow[j] = rw[p] @ (model.joints[j] - model.joints[p]) + ow[p]
    c = ow - np.einsum("jab,jb->ja", rw, model.joints)
    return (rw, c, ow) if world else (rw, c)


def _left_jacobian(r: np.ndarray) -> np.ndarray:
    """(J, 3) rotation vectors -> (J, 3, 3) left Jacobians of SO(3): exp(r + d) ~ exp(J_l d) exp(r)."""
    t2 = np.sum(r * r, axis=-1)[:, None, None]
    k = np.zeros(r.shape[:-1] + (3, 3))
    k[..., 0, 1], k[..., 0, 2], k[..., 1, 2] = -r[..., 2], r[..., 1], -r[..., 0]
    k = k - np.swapaxes(k, -1, -2)
    small = t2 < 1e-10
    ts = np.where(small, 1.0, t2)
    t = np.sqrt(ts)
    a = np.where(small, 0.5 - t2 / 24, (1 - np.cos(t)) / ts)
    b = np.where(small, 1.0 / 6 - t2 / 120, (t - np.sin(t)) / (ts * t))
    return np.eye(3) + a * k + b * (k @ k)


def skin_jacobian(model: ActorModel, translation, rotations, vertices) -> np.ndarray:
    """d D_i(ṽ_i) / d(t, θ): (len(vertices), 3, 3 + 3J), columns [t | θ_0 | θ_1 | ...] (as in the C++ fit:
    d/dθ_b = -Σ_{j below b} w_ij [q_ij - o_b]_x R_parent(b) J_l(θ_b), q_ij = A_j ṽ_i)."""
    vertices = np.asarray(vertices)
    rot = np.asarray(rotations, dtype=np.float64).reshape(model.num_joints, 3)
    rw, c, ow = _transforms(model, translation, rot, world=True)
    w = model.weights[vertices]  # (P, J)
    q = np.einsum("jab,pb->pja", rw, model.rest[vertices]) + c[None]  # (P, J, 3)
    nj = model.num_joints
    below = np.zeros((nj, nj))  # below[b, j] = 1 if j is b or descends from b
    for j in range(nj):
        k = j
        while k != -1:
            below[k, j] = 1.0
            k = model.parents[k]
    jl = _left_jacobian(rot)
    out = np.zeros((len(vertices), 3, 3 + 3 * nj))
    out[:, :, :3] = w.sum(axis=1)[:, None, None] * np.eye(3)
    for b in range(nj):
        wb = w * below[b][None]  # (P, J)
        sb = np.einsum("pj,pja->pa", wb, q) - wb.sum(axis=1)[:, None] * ow[b]
        par = model.parents[b]
        mb = (np.eye(3) if par < 0 else rw[par]) @ jl[b]  # (3, 3)
        # -[s]_x M: column c is -(s x M[:, c]).
        out[:, :, 3 + 3 * b : 6 + 3 * b] = -np.swapaxes(np.cross(sb[:, None, :], mb.T[None, :, :]), 1, 2)
    return out


def skin(model: ActorModel, translation, rotations, rest: np.ndarray | None = None, vertices=None) -> np.ndarray:
    """World positions of the rest points (default: the model's rest vertices) under the pose; (N, 3)."""
    rw, c = _transforms(model, translation, rotations)
    w = model.weights if vertices is None else model.weights[vertices]
    r = model.rest if rest is None else np.asarray(rest, dtype=np.float64)
    if vertices is not None and rest is None:
        r = r[vertices]
    m = np.einsum("nj,jab->nab", w, rw)
    b = w @ c
    return np.einsum("nab,nb->na", m, r) + b


def inverse_skin(model: ActorModel, translation, rotations, vertices, world: np.ndarray) -> np.ndarray:
    """Rest-frame positions D_i^-1(x) of world points (one per id in ``vertices``)."""
    rw, c = _transforms(model, translation, rotations)
    w = model.weights[np.asarray(vertices)]
    m = np.einsum("nj,jab->nab", w, rw)
    b = w @ c
    return np.linalg.solve(m, (np.asarray(world, dtype=np.float64) - b)[..., None])[..., 0]


@dataclass
class PoseFit:
    translation: np.ndarray  # (3,) mm
    rotations: np.ndarray  # (J, 3) rad
    rms_mm: float  # RMS distance to the points after the fit
    initial_rms_mm: float


def rigid_start_pose(model: ActorModel, vertices, points) -> tuple[np.ndarray, np.ndarray]:
    """Kabsch alignment of the rest vertices to the points as the root's rotation and translation."""
    vertices = np.asarray(vertices)
    p = np.asarray(points, dtype=np.float64)
    r0 = model.rest[vertices]
    cr, cx = r0.mean(0), p.mean(0)
    h = (r0 - cr).T @ (p - cx)
    u, _, vt = np.linalg.svd(h)
    d = np.diag([1.0, 1.0, np.sign(np.linalg.det(vt.T @ u.T))])
    r = vt.T @ d @ u.T
    from scipy.spatial.transform import Rotation  # noqa: PLC0415

    root = model.parents.index(-1)
    rot = np.zeros((model.num_joints, 3))
    rot[root] = Rotation.from_matrix(r).as_rotvec()
    j0 = model.joints[root]
    return cx - r @ cr - j0 + r @ j0, rot


def _huber_cost(d2: np.ndarray, a: float) -> float:
    """Σ ρ(s) over squared point distances s (Ceres' HuberLoss: s for s <= a², 2a√s − a² beyond)."""
    return float(np.sum(np.where(d2 <= a * a, d2, 2 * a * np.sqrt(d2) - a * a)))


def fit_pose(
    model: ActorModel, vertices, points, start=None, huber_mm: float = 5.0, max_iterations: int = 100
) -> PoseFit:
    """Pose fit minimising Σ ρ(‖D_i(ṽ_i) − x_i‖²), ρ Huber of scale ``huber_mm`` on each point's distance (as the
    C++ fit), by Levenberg–Marquardt on the iteratively reweighted normal equations (51 x 51 for 16 joints).

    ``start``: (translation, rotations) or None for :func:`rigid_start_pose`."""
    vertices = np.asarray(vertices)
    points = np.asarray(points, dtype=np.float64)
    t0, r0 = start if start is not None else rigid_start_pose(model, vertices, points)
    x = np.concatenate([np.asarray(t0, float), np.asarray(r0, float).ravel()])

    def residuals(x):
        return skin(model, x[:3], x[3:], vertices=vertices) - points  # (P, 3)

    r = residuals(x)
    initial_rms = float(np.sqrt(np.mean(np.sum(r * r, axis=1))))
    cost = _huber_cost(np.sum(r * r, axis=1), huber_mm)
    lam = 1e-3
    for _ in range(max_iterations):
        d = np.sqrt(np.sum(r * r, axis=1))
        wgt = np.where(d <= huber_mm, 1.0, huber_mm / np.maximum(d, 1e-300))  # ρ'(s) per point
        jac = skin_jacobian(model, x[:3], x[3:], vertices)  # (P, 3, npar)
        jw = jac * np.sqrt(wgt)[:, None, None]
        a = np.einsum("pci,pcj->ij", jw, jw)
        g = np.einsum("pci,pc->i", jac * wgt[:, None, None], r)
        improved = False
        while lam < 1e12:
            step = np.linalg.solve(a + lam * np.diag(np.maximum(np.diag(a), 1e-9)), -g)
            xn = x + step
            rn = residuals(xn)
            cn = _huber_cost(np.sum(rn * rn, axis=1), huber_mm)
            if cn < cost:
                converged = cost - cn <= 1e-10 * cost or np.linalg.norm(step) <= 1e-10 * (np.linalg.norm(x) + 1e-10)
                x, r, cost, lam, improved = xn, rn, cn, max(lam / 3, 1e-9), True
                break
            lam *= 4
        if not improved or converged:
            break
    rms = float(np.sqrt(np.mean(np.sum(r * r, axis=1))))
    return PoseFit(x[:3].copy(), x[3:].reshape(-1, 3).copy(), rms, initial_rms)
