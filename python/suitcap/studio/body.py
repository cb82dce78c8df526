"""The studio's actor body: the free parametric model ``anny`` (PyPI, Apache-2.0).

What the studio needs from anny, in one place:

* the template topology: triangles ``faces`` (M, 3) over mesh vertices and the
  same triangles ``faces_uv`` (M, 3) over UV vertices (the UV map has split
  seams, so one mesh vertex can own several UV vertices); ``uv_to_vertex``;
* skinning weights (9 influences per vertex over 104 bones) and bone labels;
* rest meshes for a phenotype (six parameters in [0, 1]) in the *studio world*:
  millimetres, Z up, feet on the floor ``z = 0``, facing -Y, centred on the
  origin in X/Y.

anny itself works in metres, Z up, facing -Y, origin near the pelvis.  The
studio world is ``p_studio = 1000 * p_anny + offset`` with
``offset = (0, 0, -1000 * min_z(rest mesh of that phenotype))``: a pure
translation, so directions and rotations are the same in both frames.

The first ``anny.Anny()`` in a fresh environment builds a ~800 MB cache
(``ANNY_CACHE_DIR``, default ``~/.cache/anny``) in about a minute; later
constructions take about a second.
"""

from __future__ import annotations

import functools
import os
from dataclasses import dataclass

import numpy as np

PHENOTYPE_KEYS = ("gender", "age", "muscle", "weight", "height", "proportions")


def check_phenotype(ph: dict, where: str = "phenotype") -> dict:
    """Validated copy of a phenotype dict: known keys, finite values in [0, 1]; missing keys are 0.5."""
    if not isinstance(ph, dict):
        raise ValueError(f"{where}: expected a mapping of {', '.join(PHENOTYPE_KEYS)}, got {type(ph).__name__}")
    out = {}
    for k, val in ph.items():
        if k not in PHENOTYPE_KEYS:
            raise ValueError(f"{where}.{k}: unknown phenotype parameter (known: {', '.join(PHENOTYPE_KEYS)})")
        try:
            x = float(val)
        except (TypeError, ValueError):
            raise ValueError(f"{where}.{k}: expected a number in [0, 1], got {val!r}") from None
        if not np.isfinite(x) or x < 0.0 or x > 1.0:
            raise ValueError(f"{where}.{k}: must be in [0, 1], got {val!r}")
        out[k] = x
    for k in PHENOTYPE_KEYS:
        out.setdefault(k, 0.5)
    return out


@functools.lru_cache(maxsize=1)
def load_model():
    """The process-wide anny model (float64, CPU).  Slow the very first time (cache build)."""
    import warnings

    os.environ.setdefault("WARP_LOG_LEVEL", "error")
    import torch  # noqa: F401  (anny needs it)

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        import anny

        model = anny.Anny()
    return model.to(dtype=__import__("torch").float64)


@dataclass
class Template:
    """Topology and skinning data of the anny template (phenotype-independent)."""

    faces: np.ndarray  # (M, 3) int64, mesh vertex indices, counter-clockwise seen from outside
    faces_uv: np.ndarray  # (M, 3) int64, UV vertex indices
    uv: np.ndarray  # (K, 2) anny's own texture coordinates
    uv_to_vertex: np.ndarray  # (K,) mesh vertex of each UV vertex
    weights: np.ndarray  # (N, 9) skinning weights
    weight_bones: np.ndarray  # (N, 9) bone indices
    bone_labels: list
    bone_parents: list

    @property
    def num_vertices(self) -> int:
        return len(self.weights)

    def dense_weights(self) -> np.ndarray:
        """(N, B) skinning weight matrix."""
        n = self.num_vertices
        W = np.zeros((n, len(self.bone_labels)))
        for k in range(self.weights.shape[1]):
            np.add.at(W, (np.arange(n), self.weight_bones[:, k]), self.weights[:, k])
        return W

    def bone_group_weight(self, pred) -> np.ndarray:
        """(N,) summed skinning weight of the bones whose label satisfies ``pred``."""
        cols = [i for i, lab in enumerate(self.bone_labels) if pred(lab)]
        return self.dense_weights()[:, cols].sum(axis=1)


@functools.lru_cache(maxsize=1)
def template() -> Template:
    m = load_model()
    faces = m.faces.cpu().numpy().astype(np.int64)
    fuv = m.face_texture_coordinate_indices.cpu().numpy().astype(np.int64)
    uv = m.texture_coordinates.cpu().numpy().astype(np.float64)
    uv2v = np.full(len(uv), -1, np.int64)
    uv2v[fuv.ravel()] = faces.ravel()
    return Template(
        faces=faces,
        faces_uv=fuv,
        uv=uv,
        uv_to_vertex=uv2v,
        weights=m.vertex_bone_weights.cpu().numpy().astype(np.float64),
        weight_bones=m.vertex_bone_indices.cpu().numpy().astype(np.int64),
        bone_labels=list(m.bone_labels),
        bone_parents=[int(p) for p in m.bone_parents],
    )


def phenotype_tensors(ph: dict):
    import torch

    ph = check_phenotype(ph)
    return {k: torch.tensor([v], dtype=torch.float64) for k, v in ph.items()}


@functools.lru_cache(maxsize=16)
def _rest(ph_items: tuple):
    import torch

    m = load_model()
    with torch.no_grad():
        out = m(phenotype_kwargs=phenotype_tensors(dict(ph_items)))
    v = out["vertices"][0].cpu().numpy() * 1000.0
    offset = np.array([0.0, 0.0, -v[:, 2].min()])
    bones = out["bone_poses"][0].cpu().numpy().copy()
    bones[:, :3, 3] = bones[:, :3, 3] * 1000.0 + offset
    return v + offset, offset, bones


def rest_mesh(ph: dict) -> tuple[np.ndarray, np.ndarray]:
    """Rest (A-pose) vertices of a phenotype in the studio world (mm), and the anny->studio offset (mm)."""
    ph = check_phenotype(ph)
    v, off, _ = _rest(tuple(sorted(ph.items())))
    return v.copy(), off.copy()


def rest_bone_poses(ph: dict) -> np.ndarray:
    """(B, 4, 4) rest bone poses in the studio world (mm)."""
    ph = check_phenotype(ph)
    return _rest(tuple(sorted(ph.items())))[2].copy()


def vertex_normals(verts: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals; ``verts`` (N, 3) or (B, N, 3)."""
    v = np.asarray(verts, dtype=np.float64)
    a = v[..., faces[:, 0], :]
    fn = np.cross(v[..., faces[:, 1], :] - a, v[..., faces[:, 2], :] - a)
    n = np.zeros_like(v)
    for k in range(3):
        if v.ndim == 2:
            np.add.at(n, faces[:, k], fn)
        else:
            for b in range(v.shape[0]):
                np.add.at(n[b], faces[:, k], fn[b])
    return n / np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-12)
