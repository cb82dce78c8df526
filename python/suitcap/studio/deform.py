"""Non-articulated deformation of the actor, on top of skinning, with known amplitudes.

This is what suitcap exists to capture (the paper's breathing, muscle and
flesh motion), so the studio's truth contains it explicitly.  Everything is a
displacement field on the *rest* mesh (studio rest frame, mm), added before
linear blend skinning, exactly like the paper's ΔṼ (eq. 8):

    v_posed = LBS(v_rest + d_breath + d_muscle + d_jiggle)

Components (each documented with its amplitude in docs/studio.md):

* **breathing** — chest and belly move along the rest normal,
  ``d = (A_chest w_chest(v) b(t) + A_belly w_belly(v) b(t - lag)) n(v)`` with
  ``b(t) = (1 - cos(2 pi t / T)) / 2`` in [0, 1]; T, amplitudes and phase from
  the seed.  The regions are smooth bumps from the skinning weights of the
  upper / lower spine, restricted to the front (the back moves a third as much).
* **muscle bulges** — biceps, quadriceps and calves swell radially (along the
  normal) in proportion to the flexion of the next joint (elbow, knee, ankle):
  ``d = A_m w_m(v) clip(angle / angle_max, 0, 1) n(v)``, with a bump along the
  bone so the bulge peaks mid-segment.
* **soft-tissue jiggle** — belly, buttocks, thighs, upper-arm backs and chest
  follow a damped spring driven by the acceleration of their anchor bone
  (``x'' = -w^2 x - 2 zeta w x' - a_local``, in the bone's frame, integrated over the
  sequence from rest), displacement ``d = g_soft w_j(v) R_bone_rest x``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import body as bodymod


@dataclass
class DeformParams:
    breathing_period_s: float = 4.0
    chest_mm: float = 6.0
    belly_mm: float = 9.0
    belly_lag_s: float = 0.35
    biceps_mm: float = 7.0
    quads_mm: float = 5.0
    calf_mm: float = 4.0
    jiggle_hz: float = 4.0
    jiggle_damping: float = 0.25
    jiggle_gain: float = 1.0  # scaled by 0.5 + the phenotype's weight
    jiggle_max_mm: float = 20.0
    enabled: tuple = ("breathing", "muscle", "jiggle")
    extra: dict = field(default_factory=dict)

    @classmethod
    def from_seed(cls, seed: int, scale: float = 1.0, enabled=("breathing", "muscle", "jiggle")) -> DeformParams:
        rng = np.random.default_rng([seed, 0xDEF0])
        if not np.isfinite(scale) or scale < 0:
            raise ValueError(f"deformation scale must be >= 0, got {scale!r}")
        for e in enabled:
            if e not in ("breathing", "muscle", "jiggle"):
                raise ValueError(f"deformation {e!r}: unknown (known: breathing, muscle, jiggle)")
        return cls(
            breathing_period_s=float(rng.uniform(3.2, 4.8)),
            chest_mm=scale * float(rng.uniform(4.5, 7.5)),
            belly_mm=scale * float(rng.uniform(7.0, 11.0)),
            belly_lag_s=float(rng.uniform(0.2, 0.5)),
            biceps_mm=scale * float(rng.uniform(5.0, 8.0)),
            quads_mm=scale * float(rng.uniform(3.5, 6.0)),
            calf_mm=scale * float(rng.uniform(3.0, 5.0)),
            jiggle_hz=float(rng.uniform(3.0, 5.0)),
            jiggle_damping=float(rng.uniform(0.15, 0.35)),
            jiggle_gain=scale,
            enabled=tuple(enabled),
        )


def _normalise(w):
    m = float(np.max(w)) if len(w) else 0.0
    return w / m if m > 0 else w


def _bone(tm, label):
    return tm.bone_labels.index(label)


def _bump_along(rest_v, head, tail):
    """sin^2 bump along the segment head->tail (1 at the middle, 0 at the ends and beyond)."""
    d = tail - head
    t = np.clip(((rest_v - head) @ d) / max(float(d @ d), 1e-9), 0.0, 1.0)
    return np.sin(np.pi * t) ** 2


@dataclass
class Regions:
    """Per-vertex weights (N,) of the deformation regions of one actor (rest frame)."""

    chest: np.ndarray
    belly: np.ndarray
    muscles: dict  # name -> (weights, driving bone label, max angle rad, amplitude key)
    jiggle: dict  # name -> (weights, anchor bone label)


def make_regions(rest_v: np.ndarray, rest_n: np.ndarray, rest_bones: np.ndarray, gender: float) -> Regions:
    tm = bodymod.template()
    W = tm.dense_weights()

    def w(*labels):
        return W[:, [_bone(tm, lab) for lab in labels]].sum(1)

    front = np.clip((-rest_n[:, 1] + 0.2) / 0.8, 0.0, 1.0)  # the body faces -Y
    back = np.clip((rest_n[:, 1] + 0.2) / 0.8, 0.0, 1.0)
    chest = _normalise(w("spine02", "spine01") * (front + 0.33 * back))
    belly = _normalise(w("spine04", "spine03", "spine05") * (front + 0.1 * back))

    def head_of(label):
        return rest_bones[_bone(tm, label), :3, 3]

    muscles = {}
    jiggle = {}
    for s in ("L", "R"):
        up, lo = f"upperarm01.{s}", f"lowerarm01.{s}"
        muscles[f"biceps.{s}"] = (
            _normalise(w(up, f"upperarm02.{s}") * _bump_along(rest_v, head_of(up), head_of(lo))),
            lo,
            np.radians(140.0),
            "biceps_mm",
        )
        th, kn, an = f"upperleg01.{s}", f"lowerleg01.{s}", f"foot.{s}"
        muscles[f"quads.{s}"] = (
            _normalise(w(th, f"upperleg02.{s}") * _bump_along(rest_v, head_of(th), head_of(kn))),
            kn,
            np.radians(140.0),
            "quads_mm",
        )
        muscles[f"calf.{s}"] = (
            _normalise(w(kn, f"lowerleg02.{s}") * _bump_along(rest_v, head_of(kn), head_of(an)) * (0.3 + back)),
            an,
            np.radians(45.0),
            "calf_mm",
        )
        jiggle[f"thigh.{s}"] = (
            _normalise(w(th, f"upperleg02.{s}") * _bump_along(rest_v, head_of(th), head_of(kn))),
            th,
        )
        jiggle[f"arm.{s}"] = (
            _normalise(w(up, f"upperarm02.{s}") * _bump_along(rest_v, head_of(up), head_of(lo)) * (0.2 + back)),
            up,
        )
        jiggle[f"buttock.{s}"] = (_normalise(w(f"pelvis.{s}", th) * back * (rest_v[:, 2] > head_of(kn)[2])), "root")
    jiggle["belly"] = (_normalise(w("spine04", "spine05") * front), "spine04")
    jiggle["chest"] = (_normalise(w("spine02") * front) * (0.3 + 0.7 * gender), "spine02")
    return Regions(chest=chest, belly=belly, muscles=muscles, jiggle=jiggle)


def breathing_signal(t: np.ndarray, period_s: float) -> np.ndarray:
    return 0.5 - 0.5 * np.cos(2.0 * np.pi * np.asarray(t) / period_s)


def displacements(
    regions: Regions,
    rest_n: np.ndarray,
    rotvec: np.ndarray,
    bone_world: np.ndarray,
    fps: float,
    t0_s: float,
    params: DeformParams,
    rest_bones: np.ndarray,
    phenotype_weight: float = 0.5,
) -> dict:
    """Rest-frame displacement fields per frame.

    rotvec: (F, B, 3) local joint rotations (for the flexion angles);
    bone_world: (F, B, 4, 4) bone poses in the studio world (mm), for the jiggle accelerations;
    rest_bones: (B, 4, 4) rest bone poses (studio rest frame, mm).
    Returns {"total": (F, N, 3), "breathing": (F, N, 3), "muscle": ..., "jiggle": ..., "breath_signal": (F,)}.
    """
    tm = bodymod.template()
    F = rotvec.shape[0]
    N = len(rest_n)
    t = t0_s + np.arange(F) / fps
    out = {k: np.zeros((F, N, 3)) for k in ("breathing", "muscle", "jiggle")}
    b = breathing_signal(t, params.breathing_period_s)
    bl = breathing_signal(t - params.belly_lag_s, params.breathing_period_s)
    out["breath_signal"] = b
    if "breathing" in params.enabled:
        amp = (
            params.chest_mm * regions.chest[None, :] * b[:, None]
            + params.belly_mm * regions.belly[None, :] * bl[:, None]
        )
        out["breathing"] = amp[..., None] * rest_n[None]
    if "muscle" in params.enabled:
        for wv, drv, amax, key in regions.muscles.values():
            ang = np.linalg.norm(rotvec[:, _bone(tm, drv)], axis=-1)
            act = np.clip(ang / amax, 0.0, 1.0)
            out["muscle"] += (getattr(params, key) * act[:, None] * wv[None, :])[..., None] * rest_n[None]
    if "jiggle" in params.enabled and F >= 3:
        dt = 1.0 / fps
        omega = 2.0 * np.pi * params.jiggle_hz
        zeta = params.jiggle_damping
        gain = params.jiggle_gain * (0.5 + phenotype_weight)
        sub = 8
        for wv, anchor in regions.jiggle.values():
            k = _bone(tm, anchor)
            p = bone_world[:, k, :3, 3] / 1000.0  # m
            R = bone_world[:, k, :3, :3]
            acc = np.zeros_like(p)
            acc[1:-1] = (p[2:] - 2 * p[1:-1] + p[:-2]) / dt**2
            acc[0], acc[-1] = acc[1], acc[-2]
            a_loc = np.einsum("fji,fj->fi", R, acc)  # R^T a
            x = np.zeros(3)
            v = np.zeros(3)
            xs = np.zeros((F, 3))
            h = dt / sub
            for f in range(F):
                for _ in range(sub):
                    v += h * (-(omega**2) * x - 2 * zeta * omega * v - a_loc[f])
                    x += h * v
                xs[f] = x
            xs_mm = np.clip(xs * 1000.0 * gain, -params.jiggle_max_mm, params.jiggle_max_mm)
            # bone-local -> rest frame through the bone's rest orientation (LBS then gives R_world x)
            d_rest = xs_mm @ rest_bones[k, :3, :3].T
            out["jiggle"] += wv[None, :, None] * d_rest[:, None, :]
    out["total"] = out["breathing"] + out["muscle"] + out["jiggle"]
    return out


def skin_displacements(disp_rest: np.ndarray, bone_world: np.ndarray, rest_bones: np.ndarray) -> np.ndarray:
    """Posed displacement sum_k w_k R_k d for rest displacements (F, N, 3); R_k = R_world R_rest^T."""
    tm = bodymod.template()
    Rrel = np.einsum("fbij,bkj->fbik", bone_world[:, :, :3, :3], rest_bones[:, :3, :3])  # (F, B, 3, 3)
    out = np.zeros_like(disp_rest)
    for c in range(tm.weights.shape[1]):
        Rk = Rrel[:, tm.weight_bones[:, c]]  # (F, N, 3, 3)
        out += tm.weights[None, :, c, None] * np.einsum("fnij,fnj->fni", Rk, disp_rest)
    return out
