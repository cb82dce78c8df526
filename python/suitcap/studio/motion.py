"""Motions for the synthetic studio: keyframed joint angles of the `anny` body at a fixed frame rate.

Every motion is a set of keyframes of *joint angles* (degrees, in anatomical per-joint frames, see
``JOINT_FRAMES``) plus a root trajectory, interpolated with a shape-preserving cubic Hermite spline
(PCHIP: C1, no overshoot past the keys, so clamped keys give a motion inside the joint limits).
Motions are periodic (or, for "random", an endless prefix-stable key stream), and are evaluated at
absolute times ``(start + i) / fps``, so long sequences can be generated in chunks.

Conventions (anny's): metres, Z up, the body faces -Y, its left side is +X. In anny's "local-ref"
pose parameterization a bone's delta is a rotation about the bone's head in world-aligned axes of
the reference pose, carried along by the parent bones; a joint's angle vector ``a`` (deg) maps to the
bone's rotation vector by ``rotvec = radians(F @ a)``, ``F`` being the joint frame (mirrored for the
right side), so e.g. a hip flexion is the same positive number on both legs.

The studio world: millimetres, Z up, floor z = 0, the actor stands at the origin facing -Y at rest.
See docs/motions.md for the motions, their keyframes and the joint limits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import torch
from scipy.interpolate import PchipInterpolator

__all__ = [
    "BONE_LABELS",
    "JOINTS",
    "JOINT_LIMITS_DEG",
    "MOTIONS",
    "Motion",
    "MotionSpec",
    "body_vertices_world_mm",
    "bone_limits_rad",
    "joint_angles_deg",
    "list_motions",
    "make_motion",
    "rotvec_to_rotmat",
]

# anny's default rig ("anny"), in model.bone_labels order.
BONE_LABELS: list[str] = (
    ["root", "pelvis.L", "upperleg01.L", "upperleg02.L", "lowerleg01.L", "lowerleg02.L", "foot.L"]
    + ["toe1-1.L", "toe1-2.L"]
    + [f"toe{i}-{j}.L" for i in range(2, 6) for j in range(1, 4)]
    + ["pelvis.R", "upperleg01.R", "upperleg02.R", "lowerleg01.R", "lowerleg02.R", "foot.R"]
    + ["toe1-1.R", "toe1-2.R"]
    + [f"toe{i}-{j}.R" for i in range(2, 6) for j in range(1, 4)]
    + ["spine05", "spine04", "spine03", "spine02", "spine01"]
    + ["clavicle.L", "shoulder01.L", "upperarm01.L", "upperarm02.L", "lowerarm01.L", "lowerarm02.L", "wrist.L"]
    + ["finger1-1.L", "finger1-2.L", "finger1-3.L"]
    + [
        f"{n}.L"
        for i in range(1, 5)
        for n in (f"metacarpal{i}", f"finger{i + 1}-1", f"finger{i + 1}-2", f"finger{i + 1}-3")
    ]
    + ["clavicle.R", "shoulder01.R", "upperarm01.R", "upperarm02.R", "lowerarm01.R", "lowerarm02.R", "wrist.R"]
    + ["finger1-1.R", "finger1-2.R", "finger1-3.R"]
    + [
        f"{n}.R"
        for i in range(1, 5)
        for n in (f"metacarpal{i}", f"finger{i + 1}-1", f"finger{i + 1}-2", f"finger{i + 1}-3")
    ]
    + ["neck01", "neck02", "neck03", "head", "eye.L", "eye.R"]
)
assert len(BONE_LABELS) == 104

# Rest (anny identity-delta, default phenotype) directions of the left limb segments, anny world axes.
_UPPERARM_L = np.array([0.66866, -0.02029, -0.74329])
_FOREARM_L = np.array([0.51062, -0.68421, -0.52070])
_THIGH_L = np.array([0.07896, -0.08020, -0.99365])


def _unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


def _elbow_frame() -> np.ndarray:
    hinge = _unit(np.cross(_UPPERARM_L, _FOREARM_L))  # +angle about it flexes the forearm further
    return np.stack([hinge, _UPPERARM_L, np.cross(hinge, _UPPERARM_L)], axis=1)


_FLIP_XY = np.diag([-1.0, -1.0, 1.0])
_MIRROR = np.diag([1.0, -1.0, -1.0])  # mirror x -> -x acting on rotation vectors (pseudovectors)

# Joint -> (bones with their share of the angle, frame F for the LEFT side / the midline: columns = world axes
# of the joint's local x, y, z; local x is always the main flexion axis).
JOINTS: dict[str, tuple[dict[str, float], np.ndarray]] = {
    # x: flexion (forward bend) +, y: lateral bend to the left +, z: twist to the left +
    "spine": ({"spine05": 0.1, "spine04": 0.25, "spine03": 0.25, "spine02": 0.2, "spine01": 0.2}, np.eye(3)),
    "neck": ({"neck01": 0.35, "neck02": 0.25, "neck03": 0.1, "head": 0.3}, np.eye(3)),
    # x: flexion (thigh forward) +, y: abduction +, z: external rotation +
    "hip": ({"upperleg01": 1.0}, _FLIP_XY),
    # x: flexion (shin backward) +
    "knee": ({"lowerleg01": 1.0}, np.eye(3)),
    # x: dorsiflexion (toes up) +, y: inversion +, z: toes out +
    "ankle": ({"foot": 1.0}, _FLIP_XY),
    # y: elevation (shrug) +, z: retraction +
    "clavicle": ({"clavicle": 1.0}, _FLIP_XY),
    # x: flexion (arm forward/up) +, y: abduction (arm sideways/up) +, z: horizontal extension (arm backward) +
    "shoulder": ({"upperarm01": 1.0}, _FLIP_XY),
    # x: flexion +, about the hinge perpendicular to upper arm and forearm
    "elbow": ({"lowerarm01": 1.0}, _elbow_frame()),
}
_SIDED = ("hip", "knee", "ankle", "clavicle", "shoulder", "elbow")

# Joint limits, degrees, (min, max) for local x, y, z, relative to the rest pose (anny's A-pose: arms abducted
# ~48 deg, elbows flexed ~42 deg, knees ~9 deg). Spine and neck: totals over their bones.
JOINT_LIMITS_DEG: dict[str, tuple[tuple[float, float], tuple[float, float], tuple[float, float]]] = {
    "spine": ((-30.0, 90.0), (-40.0, 40.0), (-45.0, 45.0)),
    "neck": ((-45.0, 60.0), (-40.0, 40.0), (-70.0, 70.0)),
    "hip": ((-30.0, 125.0), (-30.0, 60.0), (-40.0, 75.0)),
    "knee": ((-8.0, 140.0), (-5.0, 5.0), (-10.0, 10.0)),
    "ankle": ((-45.0, 25.0), (-20.0, 20.0), (-20.0, 20.0)),
    "clavicle": ((-5.0, 5.0), (-10.0, 30.0), (-20.0, 20.0)),
    "shoulder": ((-60.0, 175.0), (-45.0, 135.0), (-70.0, 70.0)),
    "elbow": ((-40.0, 100.0), (-5.0, 5.0), (-5.0, 5.0)),
}

_JOINT_NAMES = ["spine", "neck"] + [f"{j}.{s}" for j in _SIDED for s in "LR"]
_ROOT_CH = ["yaw", "pitch", "bank", "spin", "tx", "ty", "tz", "contact"]
_NJ = len(_JOINT_NAMES)
_NCH = 3 * _NJ + len(_ROOT_CH)


def _joint_frame(joint: str) -> np.ndarray:
    base = joint.split(".")[0]
    frame = JOINTS[base][1]
    return _MIRROR @ frame if joint.endswith(".R") else frame


def _joint_bones(joint: str) -> dict[str, float]:
    base, _, side = joint.partition(".")
    return {(f"{b}.{side}" if side else b): w for b, w in JOINTS[base][0].items()}


def _build_bone_tables():
    """Per bone: the matrix local-angles -> rotvec (deg->deg), its inverse, and the limit box (deg, local)."""
    to_rotvec = np.zeros((104, 3, 3))
    to_local = np.zeros((104, 3, 3))
    lo = np.zeros((104, 3))
    hi = np.zeros((104, 3))
    owner = {}
    index = {b: i for i, b in enumerate(BONE_LABELS)}
    for joint in _JOINT_NAMES:
        frame = _joint_frame(joint)
        lim = np.array(JOINT_LIMITS_DEG[joint.split(".")[0]])
        for bone, w in _joint_bones(joint).items():
            i = index[bone]
            to_rotvec[i] = frame
            to_local[i] = frame.T
            lo[i], hi[i] = w * lim[:, 0], w * lim[:, 1]
            owner[bone] = (joint, w)
    return to_rotvec, to_local, lo, hi, owner


_TO_ROTVEC, _TO_LOCAL, _LIM_LO, _LIM_HI, _BONE_OWNER = _build_bone_tables()


def bone_limits_rad() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(to_local (104,3,3), lo (104,3), hi (104,3)): a bone's rotvec r is within limits iff lo <= to_local @ r <= hi
    (radians; un-animated bones have lo = hi = 0)."""
    return _TO_LOCAL.copy(), np.radians(_LIM_LO), np.radians(_LIM_HI)


def joint_angles_deg(rotvec: np.ndarray) -> np.ndarray:
    """(F,104,3) rotvecs (rad) -> (F,104,3) local joint angles of each bone (deg, see JOINTS)."""
    return np.degrees(np.einsum("bij,fbj->fbi", _TO_LOCAL, rotvec))


# ----------------------------------------------------------------------------------------------- keyframe helpers


def _align_rotvec(a, b) -> np.ndarray:
    a, b = _unit(a), _unit(b)
    c = np.cross(a, b)
    s = np.linalg.norm(c)
    if s < 1e-9:
        return np.zeros(3)
    return c / s * math.atan2(s, float(a @ b))


def arm_to(direction) -> tuple[float, float, float]:
    """Left-shoulder angles (deg) that point the upper arm along `direction` (anny axes: +x out to the left, -y
    forward, +z up) by the smallest rotation from the rest; use the same angles for the right arm (mirrored)."""
    r = _align_rotvec(_UPPERARM_L, direction)
    return tuple(np.degrees(_FLIP_XY.T @ r))


def leg_to(direction) -> tuple[float, float, float]:
    """Left-hip angles (deg) that point the thigh along `direction` (same axes as arm_to)."""
    r = _align_rotvec(_THIGH_L, direction)
    return tuple(np.degrees(_FLIP_XY.T @ r))


def _pose(**kw) -> dict:
    """A keyframe pose. Joint keys: 'spine', 'neck', '<joint>_L', '<joint>_R' or '<joint>' (both sides, same
    anatomical angles) -> (x, y, z) or a scalar x; root keys: yaw, pitch, bank, spin (deg), tx, ty, tz (mm),
    contact (0..1)."""
    out = {}
    for k, v in kw.items():
        if k in _ROOT_CH:
            out[k] = float(v)
            continue
        vec = (float(v), 0.0, 0.0) if np.isscalar(v) else tuple(float(x) for x in v)
        if k in ("spine", "neck"):
            out[k] = vec
        elif k.endswith(("_L", "_R")):
            out[k[:-2] + "." + k[-1]] = vec
        else:
            out[k + ".L"] = vec
            out[k + ".R"] = vec
    return out


def _merge(*poses: dict) -> dict:
    out = {}
    for p in poses:
        out.update(p)
    return out


def _vector(pose: dict) -> np.ndarray:
    v = np.zeros(_NCH)
    for k, val in pose.items():
        if k in _ROOT_CH:
            v[3 * _NJ + _ROOT_CH.index(k)] = val
        else:
            j = _JOINT_NAMES.index(k)
            v[3 * j : 3 * j + 3] = val
    v[3 * _NJ + _ROOT_CH.index("contact")] = pose.get("contact", 1.0)
    return v


def _clamp_channels(v: np.ndarray) -> np.ndarray:
    v = v.copy()
    for j, name in enumerate(_JOINT_NAMES):
        lim = np.array(JOINT_LIMITS_DEG[name.split(".")[0]])
        v[..., 3 * j : 3 * j + 3] = np.clip(v[..., 3 * j : 3 * j + 3], lim[:, 0], lim[:, 1])
    c = 3 * _NJ + _ROOT_CH.index("contact")
    v[..., c] = np.clip(v[..., c], 0.0, 1.0)
    return v


class _Timeline:
    """Keyframes (t, pose) -> per-channel periodic PCHIP; the last key closes the loop (= the first pose + drift)."""

    def __init__(self, keys: list[tuple[float, dict]], drift: dict | None = None):
        times = np.array([t for t, _ in keys], float)
        assert np.all(np.diff(times) > 0), "key times must increase"
        self.t0, self.period = times[0], times[-1] - times[0]
        values = np.stack([_vector(p) for _, p in keys])
        self.drift = np.zeros(_NCH)
        for k, d in (drift or {}).items():
            self.drift[3 * _NJ + _ROOT_CH.index(k)] = d
        self.times, self.values = times, values

    def spline(self, values: np.ndarray) -> PchipInterpolator:
        t, T = self.times, self.period
        ext_t = np.concatenate([t[:-1] - T, t[:-1], t + T])
        ext_v = np.concatenate([values[:-1] - self.drift, values[:-1], values + self.drift])
        return PchipInterpolator(ext_t, ext_v, axis=0)

    def evaluate(self, t: np.ndarray, values: np.ndarray | None = None) -> np.ndarray:
        values = self.values if values is None else values
        s = self.spline(values)
        cycles = np.floor((t - self.t0) / self.period)
        local = t - cycles * self.period
        return s(local) + cycles[:, None] * self.drift


# ----------------------------------------------------------------------------------------------- common poses

NEUTRAL = _pose(shoulder=(0, -36, 0), elbow=-25)  # arms hanging by the sides, elbows almost straight
ARMS_UP = _pose(shoulder=(0, 125, 0), clavicle=(0, 15, 0), elbow=-35)  # arms overhead
ARMS_OUT = _pose(shoulder=(0, 40, 0), elbow=-35)  # arms horizontal to the sides
ARMS_FORWARD = _pose(shoulder=arm_to((0.05, -1, 0)), elbow=-35)  # arms horizontal to the front


def _rest_keys():
    k = []
    for t, s in [(0, 0), (1.5, 1), (3.0, 0), (4.5, -1), (6.0, 0)]:
        a = 1.5 * s
        k.append(
            (
                t,
                _pose(
                    spine=(0.5 * a, a, 0.3 * a),
                    neck=(-a, -0.5 * a, a),
                    shoulder_L=(0.8 * a, 0.8 * a, 0),
                    shoulder_R=(-0.8 * a, -0.8 * a, 0),
                    hip_L=(0, 0.6 * a, 0),
                    hip_R=(0, -0.6 * a, 0),
                ),
            )
        )
    return k, None


class _KeyTrack(list):
    """Keyframes ``[(t, pose), ...]`` starting at (0, first); ``add(dt, pose)`` appends one ``dt`` later."""

    def __init__(self, first: dict):
        super().__init__([(0.0, first)])
        self.t = 0.0

    def add(self, dt: float, pose: dict) -> None:
        self.t += dt
        self.append((self.t, pose))


def _calisthenics_keys():
    keys = _KeyTrack(NEUTRAL)
    add = keys.add
    # 1. lateral arm raises, 2 reps (2.4 s each)
    for _ in range(2):
        add(1.2, ARMS_UP)
        add(1.2, NEUTRAL)
    # 2. arm circles (arms out to the sides, forward circles of ~30 deg), 3 circles of 1.6 s
    add(1.0, ARMS_OUT)
    for _ in range(3):
        for dx, dy in ((30, 0), (0, 30), (-30, 0), (0, -30)):
            add(0.4, _merge(ARMS_OUT, _pose(shoulder=(dx, 40 + dy, 0))))
    add(0.4, ARMS_OUT)
    add(1.0, NEUTRAL)
    # 3. squats with the arms forward, 3 reps of 2.4 s
    squat = _merge(ARMS_FORWARD, _pose(spine=25, hip=(95, 8, 10), knee=105, ankle=28))
    for _ in range(3):
        add(1.2, squat)
        add(1.2, _merge(ARMS_FORWARD, _pose(spine=0)))
    add(1.0, NEUTRAL)
    # 4. lunges, left then right, 2 of each (2.6 s each)
    hands_hips = _pose(shoulder=(-10, -15, 25), elbow=75)
    for _ in range(2):
        for front, back in (("L", "R"), ("R", "L")):
            lunge = _merge(
                hands_hips,
                {
                    f"hip.{front}": (80, 5, 0),
                    f"knee.{front}": (85, 0, 0),
                    f"ankle.{front}": (5, 0, 0),
                    f"hip.{back}": (-3, 5, 0),
                    f"knee.{back}": (92, 0, 0),
                    f"ankle.{back}": (-30, 0, 0),
                },
            )
            add(1.3, lunge)
            add(1.3, _merge(hands_hips, _pose(spine=0)))
    add(1.0, NEUTRAL)
    # 5. torso twists with arms out, 2 reps (3 s each)
    out_bent = _merge(ARMS_OUT, _pose(elbow=-20))
    for _ in range(2):
        add(1.0, _merge(out_bent, _pose(spine=(0, 0, 40), neck=(0, 0, 15))))
        add(1.0, out_bent)
        add(1.0, _merge(out_bent, _pose(spine=(0, 0, -40), neck=(0, 0, -15))))
    add(1.0, out_bent)
    add(1.0, NEUTRAL)
    # 6. side bends, the opposite arm overhead, 2 reps (3.6 s each)
    for _ in range(2):
        add(
            1.2,
            _merge(NEUTRAL, _pose(spine=(0, -32, 0), neck=(0, -10, 0), shoulder_L=(0, 120, 0), clavicle_L=(0, 12, 0))),
        )
        add(0.6, NEUTRAL)
        add(
            1.2,
            _merge(NEUTRAL, _pose(spine=(0, 32, 0), neck=(0, 10, 0), shoulder_R=(0, 120, 0), clavicle_R=(0, 12, 0))),
        )
        add(0.6, NEUTRAL)
    # 7. alternating knee raises, 3 of each (1.2 s each)
    arms_bent = _pose(shoulder=(20, -30, 0), elbow=60)
    for _ in range(3):
        for side in "LR":
            add(
                0.6,
                _merge(
                    arms_bent, {f"hip.{side}": (95, 0, 0), f"knee.{side}": (100, 0, 0), f"ankle.{side}": (-15, 0, 0)}
                ),
            )
            add(0.6, arms_bent)
    add(0.8, NEUTRAL)
    # 8. jumping jacks, 4 of 1.4 s (hop of ~6 cm, floor contact released in the air)
    for _ in range(4):
        add(0.35, _merge(_pose(shoulder=(0, 40, 0), elbow=-30, hip=(0, 8, 0), tz=60, contact=0.0)))
        add(0.35, _merge(ARMS_UP, _pose(hip=(0, 14, 8), tz=0, contact=1.0)))
        add(0.35, _merge(_pose(shoulder=(0, 40, 0), elbow=-30, hip=(0, 8, 0), tz=60, contact=0.0)))
        add(0.35, _merge(NEUTRAL, _pose(tz=0, contact=1.0)))
    add(1.5, NEUTRAL)
    keys[-1] = (keys[-1][0], keys[0][1])
    return keys, None


def _yoga_keys():
    mountain = NEUTRAL
    prayer = _pose(shoulder=(20, -25, -35), elbow=95)
    tree_L = _merge(  # standing on the left leg, right foot against the left thigh, arms overhead
        ARMS_UP,
        _pose(hip_R=(40, 50, 72), knee_R=135, ankle_R=(-20, 10, 0), hip_L=(0, -3, 0)),
    )
    tree_R = _merge(ARMS_UP, _pose(hip_L=(40, 50, 72), knee_L=135, ankle_L=(-20, 10, 0), hip_R=(0, -3, 0)))
    warrior2 = _merge(  # wide stance, left knee bent out to the side, arms out, looking left
        ARMS_OUT,
        _pose(
            shoulder=(0, 40, 0),
            elbow=-38,
            hip_L=(40, 40, 60),
            knee_L=65,
            ankle_L=(15, 0, 0),
            hip_R=(0, 42, -5),
            knee_R=-5,
            ankle_R=(10, -10, 0),
            neck=(0, 0, 60),
        ),
    )
    warrior1 = _merge(  # lunge forward on the left leg, arms overhead
        ARMS_UP,
        _pose(pitch=17, hip_L=(70, 8, 0), knee_L=58, ankle_L=(5, 0, 0), hip_R=(-30, 8, -10), knee_R=0),
        _pose(ankle_R=(20, 0, 0), neck=(-15, 0, 0), spine=(-21, 0, 0)),
    )
    fold = _merge(  # standing forward fold
        _pose(pitch=90, spine=55, neck=15, hip=(90, 0, 0), knee=-5, shoulder=arm_to((0.15, -0.6, 0.8)), elbow=-35),
    )
    ddog = _merge(  # downward dog: hips high, hands and feet on the floor
        _pose(pitch=120, ty=-250, tz=-200, spine=(5, 0, 0), neck=(-10, 0, 0), hip=(98, 4, 0), knee=-5),
        _pose(ankle=(20, 0, 0), shoulder=arm_to((0.2, -0.4, 0.9)), clavicle=(0, 15, 0), elbow=-40),
    )
    keys = [
        (0.0, mountain),
        (1.5, mountain),
        (3.0, prayer),
        (4.5, prayer),
        (7.0, tree_L),
        (10.0, tree_L),
        (12.0, prayer),
        (14.5, tree_R),
        (17.5, tree_R),
        (19.5, mountain),
        (22.5, warrior1),
        (25.5, warrior1),
        (28.0, warrior2),
        (31.0, warrior2),
        (33.5, mountain),
        (35.5, fold),
        (37.0, fold),
        (39.5, ddog),
        (43.0, ddog),
        (45.5, fold),
        (47.5, mountain),
        (49.0, mountain),
    ]
    return keys, None


def _gymnastics_keys():
    keys = _KeyTrack(NEUTRAL)
    add = keys.add
    # big arm swings in the sagittal plane, 2 reps (2 s each)
    up_front = _pose(shoulder=(170, -10, 0), clavicle=(0, 15, 0), elbow=-38)
    back = _pose(shoulder=(-55, -35, 0), elbow=-38, spine=(-8, 0, 0))
    for _ in range(2):
        add(1.0, up_front)
        add(1.0, back)
    add(1.0, NEUTRAL)
    # front leg kicks, 2 of each leg (1.4 s each), arms out for balance
    for _ in range(2):
        for side in "LR":
            add(
                0.7,
                _merge(ARMS_OUT, {f"hip.{side}": (95, 0, 0), f"knee.{side}": (-5, 0, 0), f"ankle.{side}": (-25, 0, 0)}),
            )
            add(0.7, ARMS_OUT)
    add(0.8, NEUTRAL)
    # cartwheel to the +x side and back (1.8 s each): bank 0 -> 360 deg, arms up in a V, legs straddled
    star = _pose(shoulder=(0, 112, 0), clavicle=(0, 15, 0), elbow=-40, hip=(0, 38, 0), knee=-5)
    add(0.8, _merge(star, _pose(bank=0, tx=0)))
    for b, x in ((90, 350), (180, 750), (270, 1150), (360, 1500)):
        add(0.45, _merge(star, _pose(bank=b, tx=x)))
    add(0.6, _merge(NEUTRAL, _pose(bank=360, tx=1500)))
    add(0.8, _merge(star, _pose(bank=360, tx=1500)))
    for b, x in ((270, 1150), (180, 750), (90, 350), (0, 0)):
        add(0.45, _merge(star, _pose(bank=b, tx=x)))
    add(0.8, NEUTRAL)
    # handstand: kick up forward over 1.4 s, hold 1.5 s, come back down
    up = _pose(shoulder=(0, 130, 0), clavicle=(0, 20, 0), elbow=-40, neck=(-25, 0, 0))
    add(0.7, _merge(up, _pose(spine=10)))
    add(0.7, _merge(up, _pose(pitch=80, ty=-350, hip_L=(70, 0, 0), hip_R=(-25, 0, 0), knee=-5)))
    add(0.8, _merge(up, _pose(pitch=180, ty=-450, spine=(-8, 0, 0), hip=(0, 0, 0), knee=-5, ankle=(-35, 0, 0))))
    add(1.5, _merge(up, _pose(pitch=180, ty=-450, spine=(-8, 0, 0), hip=(0, 0, 0), knee=-5, ankle=(-35, 0, 0))))
    add(0.8, _merge(up, _pose(pitch=80, ty=-350, hip_L=(70, 0, 0), hip_R=(-25, 0, 0), knee=-5)))
    add(0.8, _merge(up, _pose(spine=10)))
    add(1.0, NEUTRAL)
    keys[-1] = (keys[-1][0], keys[0][1])
    return keys, None


def _roll_keys():
    # lying on the back, arms overhead, legs together; 2 full log rolls to +x (1.6 s per turn), pause, back
    lying = _pose(pitch=-90, tz=-760, shoulder=(0, 128, 0), clavicle=(0, 15, 0), elbow=-40, hip=(0, -3, 0), knee=-3)
    radius = 135.0  # mm of sideways travel per radian of roll
    keys = []
    t = 0.0
    keys.append((t, lying))
    t += 1.2
    keys.append((t, lying))
    for s in range(1, 9):
        t += 0.4
        keys.append((t, _merge(lying, _pose(spin=45 * s, tx=radius * math.radians(45 * s)))))
    t += 1.2
    keys.append((t, _merge(lying, _pose(spin=360, tx=radius * 2 * math.pi, neck=(20, 0, 0), hip=(15, 0, 0)))))
    t += 1.0
    keys.append((t, _merge(lying, _pose(spin=360, tx=radius * 2 * math.pi))))
    for s in range(7, -1, -1):
        t += 0.4
        keys.append((t, _merge(lying, _pose(spin=45 * s, tx=radius * math.radians(45 * s)))))
    t += 1.0
    keys.append((t, lying))
    return keys, None


# Walk: a closed "stadium" path (two 3 m straights along -y and +y, 0.5 m radius-ish smooth U-turns), 7 gait
# cycles per loop; the gait phase is tied to the distance walked so the stance feet hardly slide.
_WALK_SPEED = 1050.0  # mm/s
_WALK_STRAIGHT = 3000.0
_WALK_TURN = 1700.0  # path length of a U-turn (mm)
_WALK_CYCLES = 7
# (phase, hip flex, knee flex, ankle dorsiflexion) of the left leg; the right leg is half a cycle later.
_GAIT = [
    (0.00, 24.0, 2.0, 0.0),
    (0.12, 20.0, 14.0, -6.0),
    (0.30, 6.0, 6.0, 5.0),
    (0.48, -12.0, 6.0, 10.0),
    (0.60, -14.0, 35.0, -15.0),
    (0.72, 8.0, 60.0, -8.0),
    (0.86, 26.0, 30.0, 2.0),
    (1.00, 24.0, 2.0, 0.0),
]


def _walk_path():
    loop = 2 * (_WALK_STRAIGHT + _WALK_TURN)
    s = np.linspace(0.0, loop, 4001)
    seg = np.mod(s, _WALK_STRAIGHT + _WALK_TURN)
    u = np.clip((seg - _WALK_STRAIGHT) / _WALK_TURN, 0.0, 1.0)
    smooth = u**3 * (u * (u * 6 - 15) + 10)  # smootherstep: curvature starts and ends at 0
    heading = np.pi * (np.floor(s / (_WALK_STRAIGHT + _WALK_TURN)) + smooth)
    heading[-1] = 2 * np.pi
    # yaw = heading; direction of travel = Rz(yaw) (0, -1, 0) = (sin, -cos)
    dx, dy = np.sin(heading), -np.cos(heading)
    ds = np.diff(s)
    x = np.concatenate([[0.0], np.cumsum(0.5 * (dx[1:] + dx[:-1]) * ds)])
    y = np.concatenate([[0.0], np.cumsum(0.5 * (dy[1:] + dy[:-1]) * ds)])
    x -= s / loop * x[-1]
    y -= s / loop * y[-1]
    x -= 0.5 * (x.max() + x.min())
    y -= y[0] - _WALK_STRAIGHT / 2
    return loop, s, x, y, heading


def _walk_evaluate(t: np.ndarray, rng: np.random.Generator | None) -> np.ndarray:
    loop, s_grid, x, y, heading = _walk_path()
    speed = _WALK_SPEED * (1.0 + (0.06 * rng.standard_normal() if rng else 0.0))
    amp = 1.0 + (0.08 * rng.standard_normal(3) if rng else np.zeros(3))
    dist = speed * t
    sl = np.mod(dist, loop)
    out = np.zeros((len(t), _NCH))
    out[:, 3 * _NJ + _ROOT_CH.index("tx")] = np.interp(sl, s_grid, x)
    out[:, 3 * _NJ + _ROOT_CH.index("ty")] = np.interp(sl, s_grid, y)
    out[:, 3 * _NJ + _ROOT_CH.index("yaw")] = np.degrees(
        np.interp(sl, s_grid, heading) + 2 * np.pi * np.floor(dist / loop)
    )
    out[:, 3 * _NJ + _ROOT_CH.index("contact")] = 1.0
    g = np.array(_GAIT)
    ph = np.concatenate([g[:-1, 0] - 1, g[:-1, 0], g[:, 0] + 1])
    val = np.concatenate([g[:-1, 1:], g[:-1, 1:], g[:, 1:]]) * amp
    gait = PchipInterpolator(ph, val, axis=0)
    phase = np.mod(dist / (loop / _WALK_CYCLES), 1.0)
    arm = PchipInterpolator(ph, np.concatenate([g[:-1, 1], g[:-1, 1], g[:, 1]]), axis=0)

    def setj(name, col, v):
        j = _JOINT_NAMES.index(name)
        out[:, 3 * j + col] = v

    for side, off in (("L", 0.0), ("R", 0.5)):
        p = np.mod(phase + off, 1.0)
        hk = gait(p)
        setj(f"hip.{side}", 0, hk[:, 0])
        setj(f"hip.{side}", 1, 2.0)
        setj(f"knee.{side}", 0, hk[:, 1])
        setj(f"ankle.{side}", 0, hk[:, 2])
        # the arm swings with the opposite leg
        sw = arm(np.mod(p + 0.5, 1.0)) - 6.0
        setj(f"shoulder.{side}", 0, 0.7 * sw)
        setj(f"shoulder.{side}", 1, -36.0)
        setj(f"elbow.{side}", 0, -15.0 + 0.4 * (sw + 20))
    ang = 2 * np.pi * phase
    setj("spine", 2, 5.0 * np.cos(ang))  # thorax counter-rotation
    setj("spine", 0, 4.0)
    setj("spine", 1, 1.5 * np.sin(ang))
    setj("neck", 2, -4.0 * np.cos(ang))
    return out


def _random_evaluate(t: np.ndarray, seed: int) -> np.ndarray:
    """Random keyframes every 0.5-1.0 s (an endless, prefix-stable stream drawn from `seed`)."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, 0x5C17]))
    end = float(t.max()) + 3.0
    times, vals = [-2.0], []
    lim = np.zeros((_NCH, 2))
    for j, name in enumerate(_JOINT_NAMES):
        lo_hi = np.array(JOINT_LIMITS_DEG[name.split(".")[0]])
        base = name.split(".")[0]
        if base in ("hip", "ankle"):  # keep the legs in a standing-ish range
            lo_hi = lo_hi * np.array([[0.6, 0.6], [0.5, 0.5], [0.5, 0.5]])
        if base == "knee":
            lo_hi = np.array([[-8.0, 90.0], [0.0, 0.0], [0.0, 0.0]])
        if base == "spine":
            lo_hi = lo_hi * np.array([[0.4, 0.6], [0.7, 0.7], [0.8, 0.8]])
        lim[3 * j : 3 * j + 3] = lo_hi
    lim[3 * _NJ + _ROOT_CH.index("contact")] = (1.0, 1.0)
    yaw = 0.0
    while True:
        u = rng.uniform(size=_NCH)
        v = lim[:, 0] + u * (lim[:, 1] - lim[:, 0])
        if vals:  # half way from the previous key to a uniform draw: still inside the limits, smaller steps
            v = 0.5 * (v + vals[-1])
        yaw += rng.uniform(-40.0, 40.0)
        v[3 * _NJ + _ROOT_CH.index("yaw")] = yaw
        vals.append(v)
        if times[-1] > end:
            break
        times.append(times[-1] + rng.uniform(0.5, 1.0))
    return PchipInterpolator(np.array(times), np.stack(vals), axis=0)(t)


def _keyed_evaluate(keys_fn: Callable, t: np.ndarray, rng: np.random.Generator | None) -> np.ndarray:
    keys, drift = keys_fn()
    tl = _Timeline(keys, drift)
    values = tl.values
    if rng is not None:  # vary each key's joint amplitudes (+-8 %) and the timing (smooth time warp)
        scale = 1.0 + 0.08 * rng.standard_normal((len(keys), 1))
        scale[-1] = scale[0]
        values = values.copy()
        values[:, : 3 * _NJ] *= scale
        periods = tl.period / np.array([1.0, 2.0, 3.0])
        amps = 0.04 * periods / (2 * np.pi) * rng.uniform(0.3, 1.0, 3)  # |d warp / dt| <= 0.12
        phases = rng.uniform(0, 2 * np.pi, 3)
        t = t + (amps[None] * np.sin(2 * np.pi * t[:, None] / periods[None] + phases[None])).sum(1)
    return tl.evaluate(t, _clamp_channels(values))


# ----------------------------------------------------------------------------------------------- public API


@dataclass(frozen=True)
class MotionSpec:
    name: str
    description: str
    cycle_s: float | None  # duration of one cycle (None: aperiodic)
    evaluate: Callable[[np.ndarray, int], np.ndarray] = field(repr=False)  # (times s, seed) -> (F, channels)


def _stable_hash(name: str) -> int:
    return sum((i + 1) * ord(c) for i, c in enumerate(name)) & 0xFFFF


def _keyed_spec(name, description, keys_fn):
    keys, _ = keys_fn()
    cycle = keys[-1][0] - keys[0][0]

    def evaluate(t, seed):
        rng = None if seed == 0 else np.random.default_rng(np.random.SeedSequence([seed, _stable_hash(name)]))
        return _keyed_evaluate(keys_fn, t, rng)

    return MotionSpec(name, description, cycle, evaluate)


def _walk_spec():
    def evaluate(t, seed):
        rng = None if seed == 0 else np.random.default_rng(np.random.SeedSequence([seed, _stable_hash("walk")]))
        return _walk_evaluate(t, rng)

    loop = 2 * (_WALK_STRAIGHT + _WALK_TURN)
    return MotionSpec("walk", "walking around a 3 m stadium loop, 7 gait cycles per loop", loop / _WALK_SPEED, evaluate)


MOTIONS: dict[str, MotionSpec] = {
    "rest": _keyed_spec("rest", "near-static A-pose with a slight sway (registration)", _rest_keys),
    "calisthenics": _keyed_spec("calisthenics", "warm-up: arm raises/circles, squats, lunges, ...", _calisthenics_keys),
    "walk": _walk_spec(),
    "yoga": _keyed_spec("yoga", "held yoga poses (tree, warriors, fold, downward dog)", _yoga_keys),
    "gymnastics": _keyed_spec("gymnastics", "arm swings, leg kicks, cartwheels, handstand", _gymnastics_keys),
    "roll": _keyed_spec("roll", "lying on the back and log-rolling sideways and back", _roll_keys),
    "random": MotionSpec(
        "random", "smooth random poses within the joint limits", None, lambda t, seed: _random_evaluate(t, seed)
    ),
}


def list_motions() -> list[str]:
    return list(MOTIONS)


def rotvec_to_rotmat(rv: np.ndarray) -> np.ndarray:
    """(..., 3) rotation vectors -> (..., 3, 3) rotation matrices (Rodrigues)."""
    rv = np.asarray(rv, float)
    theta = np.linalg.norm(rv, axis=-1)[..., None, None]
    k = np.zeros(rv.shape[:-1] + (3, 3))
    k[..., 0, 1], k[..., 0, 2], k[..., 1, 2] = -rv[..., 2], rv[..., 1], -rv[..., 0]
    k = k - np.swapaxes(k, -1, -2)
    small = theta < 1e-8
    th = np.where(small, 1.0, theta)
    a = np.where(small, 1.0, np.sin(th) / th)
    b = np.where(small, 0.5, (1 - np.cos(th)) / th**2)
    return np.eye(3) + a * k + b * (k @ k)


def _rotmat_to_rotvec(r: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation  # noqa: PLC0415

    return Rotation.from_matrix(r.reshape(-1, 3, 3)).as_rotvec().reshape(r.shape[:-2] + (3,))


def _axis_rot(axis: int, deg: np.ndarray) -> np.ndarray:
    rv = np.zeros(np.shape(deg) + (3,))
    rv[..., axis] = np.radians(deg)
    return rotvec_to_rotmat(rv)


@dataclass
class Motion:
    name: str
    fps: float
    frames: int
    rotvec: np.ndarray  # (F, 104, 3) anny "local-ref" rotation vectors (rad), 0 = rest
    root_translation_mm: np.ndarray  # (F, 3) studio translation of the body (0 = standing at the origin)
    root_rotvec: np.ndarray  # (F, 3) studio orientation of the body about the root joint
    bone_labels: list[str]
    floor_contact: np.ndarray | None = None  # (F,) 0..1: weight of snapping the lowest point onto the floor
    start: int = 0

    def __post_init__(self):
        if self.floor_contact is None:
            self.floor_contact = np.zeros(self.frames)

    @property
    def times(self) -> np.ndarray:
        return (self.start + np.arange(self.frames)) / self.fps

    def root_rotmat(self) -> np.ndarray:
        return rotvec_to_rotmat(self.root_rotvec)

    def joint_angles_deg(self) -> np.ndarray:
        return joint_angles_deg(self.rotvec)

    def pose_tensors(self, model=None, frames: slice | None = None, dtype=torch.float32) -> torch.Tensor:
        """(B, 104, 4, 4) anny delta transforms (bones only; the root stays identity)."""
        rv = self.rotvec if frames is None else self.rotvec[frames]
        if model is not None:
            labels = list(model.bone_labels)
            if labels != self.bone_labels:
                raise ValueError("model bone labels differ from the motion's")
        h = np.zeros(rv.shape[:2] + (4, 4))
        h[..., :3, :3] = rotvec_to_rotmat(rv)
        h[..., 3, 3] = 1.0
        h[:, 0, :3, :3] = np.eye(3)
        device = getattr(getattr(model, "template_vertices", None), "device", None)
        return torch.as_tensor(h, dtype=dtype, device=device)


def make_motion(name: str, frames: int, fps: float = 30.0, seed: int = 0, start: int = 0) -> Motion:
    """Frames start .. start + frames - 1 of motion `name` at `fps` (time of frame i: i / fps)."""
    if name not in MOTIONS:
        raise ValueError(f"unknown motion {name!r}; known motions: {', '.join(MOTIONS)}")
    if frames < 0:
        raise ValueError("frames must be >= 0")
    t = (start + np.arange(frames)) / float(fps)
    if frames == 0:
        ch = np.zeros((0, _NCH))
    else:
        ch = _clamp_channels(MOTIONS[name].evaluate(t, int(seed)))
    angles = ch[:, : 3 * _NJ].reshape(-1, _NJ, 3)
    rotvec = np.zeros((frames, 104, 3))
    index = {b: i for i, b in enumerate(BONE_LABELS)}
    for j, joint in enumerate(_JOINT_NAMES):
        frame = _joint_frame(joint)
        r = np.radians(angles[:, j] @ frame.T)
        for bone, w in _joint_bones(joint).items():
            rotvec[:, index[bone]] = w * r
    root = ch[:, 3 * _NJ :]
    c = {k: root[:, i] for i, k in enumerate(_ROOT_CH)}
    rot = _axis_rot(2, c["yaw"]) @ _axis_rot(0, c["pitch"]) @ _axis_rot(1, c["bank"]) @ _axis_rot(2, c["spin"])
    root_rotvec = _rotmat_to_rotvec(rot) if frames else np.zeros((0, 3))
    return Motion(
        name=name,
        fps=float(fps),
        frames=int(frames),
        rotvec=rotvec,
        root_translation_mm=np.stack([c["tx"], c["ty"], c["tz"]], axis=-1),
        root_rotvec=root_rotvec,
        bone_labels=list(BONE_LABELS),
        floor_contact=np.clip(c["contact"], 0.0, 1.0),
        start=int(start),
    )


_GROUND_CACHE: dict = {}
_SOFTMIN_MM = 1.0


def _model_dtype(model):
    tv = getattr(model, "template_vertices", None)
    return (tv.dtype, tv.device) if tv is not None else (torch.float64, None)


def ground_offset_mm(model, phenotype: dict) -> float:
    """-min z (mm) of the phenotype's rest (zero-pose) mesh: the lift that puts its feet on the floor."""
    key = (id(model), tuple(sorted((k, float(v)) for k, v in phenotype.items())))
    if key not in _GROUND_CACHE:
        dtype, device = _model_dtype(model)
        eye = torch.eye(4, dtype=dtype, device=device).expand(1, len(model.bone_labels), 4, 4)
        with torch.no_grad():
            v = model(pose_parameters=eye, phenotype_kwargs=dict(phenotype))["vertices"]
        _GROUND_CACHE[key] = -1000.0 * float(v[0, :, 2].min())
    return _GROUND_CACHE[key]


def body_vertices_world_mm(model, motion: Motion, phenotype: dict, frames=None, batch: int = 64):
    """Posed vertices (B, N, 3) and bone poses (B, 104, 4, 4) in the studio world (mm, Z up, floor z = 0).

    anny is run batched with the motion's bone deltas; the body is then rotated by root_rotvec about the root joint,
    lifted by the phenotype's ground offset (feet on the floor at rest) and moved by root_translation_mm. Where
    floor_contact > 0 the body is additionally shifted vertically by floor_contact * (-soft-min z), i.e. its lowest
    point is put on the floor (contacts: feet, hands, the back when lying), so the contacts hold for any phenotype.
    """
    idx = np.arange(motion.frames)[frames if frames is not None else slice(None)]
    idx = np.atleast_1d(idx)
    dtype, device = _model_dtype(model)
    ground = ground_offset_mm(model, phenotype)
    verts, poses = [], []
    for b0 in range(0, len(idx), batch):
        sel = idx[b0 : b0 + batch]
        deltas = motion.pose_tensors(model, frames=sel, dtype=dtype)
        with torch.no_grad():
            out = model(pose_parameters=deltas, phenotype_kwargs=dict(phenotype))
        v = out["vertices"].detach().cpu().numpy()
        w = out["bone_poses"].detach().cpu().numpy()
        rot = rotvec_to_rotmat(motion.root_rotvec[sel])
        head = w[:, :1, :3, 3]  # the root joint (anny puts it at the origin)
        v = 1000.0 * (np.einsum("bij,bnj->bni", rot, v - head) + head)
        wp = w.copy()
        wp[..., :3, :3] = np.einsum("bij,bkjl->bkil", rot, w[..., :3, :3])
        wp[..., :3, 3] = 1000.0 * (np.einsum("bij,bkj->bki", rot, w[..., :3, 3] - head) + head)
        shift = motion.root_translation_mm[sel] + np.array([0.0, 0.0, ground])
        z = v[..., 2] + shift[:, 2:3]
        zmin = z.min(axis=1)
        soft = zmin - _SOFTMIN_MM * np.log(np.exp(-(z - zmin[:, None]) / _SOFTMIN_MM).sum(axis=1))
        shift[:, 2] -= motion.floor_contact[sel] * soft
        v += shift[:, None, :]
        wp[..., :3, 3] += shift[:, None, :]
        verts.append(v)
        poses.append(wp)
    if not verts:
        n = model.template_vertices.shape[0] if hasattr(model, "template_vertices") else 0
        return np.zeros((0, n, 3)), np.zeros((0, 104, 4, 4))
    return np.concatenate(verts), np.concatenate(poses)
