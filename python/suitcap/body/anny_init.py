"""The *initial* actor model from the free parametric body ``anny`` (paper §5.1 "Initialization", issue 6).

The paper registers the suit's corners to STAR; suitcap uses anny (the studio's body,
:mod:`suitcap.studio.body`). Every suit corner is a fixed fabric point of the anny template: a triangle and
barycentric coordinates (``suit.json`` corners' ``face`` / ``bary``). Given a phenotype:

* rest vertices Ṽ⁰: the corners on anny's rest (A-pose) mesh of that phenotype, in the studio world (mm, Z up,
  feet on the floor): exactly the truth's ``rest_corners_mm`` for the actor's own phenotype;
* weights W⁰: anny's per-vertex bone weights (104 bones, 9 influences) interpolated barycentrically, then summed
  into 16 joints (:data:`JOINTS_16`: head and neck go to the chest, toes to the feet, fingers and palms to the
  hands, the lower spine to the pelvis, the shoulder helper bones to the upper arms);
* joints J⁰: the rest positions of anny's bone heads (the first bone of each group unless named);
* quads: every full square of ``suit/topology.json``.

:func:`model_from_anny` takes the corners' ``face`` / ``bary`` from a studio suit and a given phenotype (tests,
experiments); :func:`model_from_corners` takes them from a registration to measured points
(:mod:`suitcap.body.register`, phenotype unknown), which also closes the rest mesh with added vertices.
"""

from __future__ import annotations

import json
import os

import numpy as np

from .model import ActorModel, write_model

__all__ = [
    "JOINTS_16",
    "JOINTS_16_THREE_SPINE",
    "JOINTS_18_TWIST",
    "JOINT_SETS",
    "bone_groups",
    "model_from_anny",
    "model_from_corners",
]

# (joint, parent, bone whose head is the joint's rest position, bones or bone-name patterns merged into it).
# A pattern "finger*.L" matches every anny bone with that prefix and side.
#
# JOINTS_16 (the default): pelvis (with the lower spine), chest (upper spine, neck, head), clavicles, shoulders,
# elbows, wrists (with the hand), hips, knees, ankles (with the toes). The clavicles matter: the studio's motions
# (and people) raise the shoulders, which a chest joint cannot represent; on studio truth this set fits 2.5x
# better than JOINTS_16_THREE_SPINE (docs/body.md "16 joints from anny").
JOINTS_16 = [
    ("pelvis", None, "root", ["root", "pelvis.L", "pelvis.R", "spine05", "spine04", "spine03"]),
    ("chest", "pelvis", "spine02", ["spine02", "spine01", "neck*", "head", "eye*"]),
    ("clavicle.L", "chest", "clavicle.L", ["clavicle.L"]),
    ("upperarm.L", "clavicle.L", "upperarm01.L", ["shoulder01.L", "upperarm01.L", "upperarm02.L"]),
    ("lowerarm.L", "upperarm.L", "lowerarm01.L", ["lowerarm01.L", "lowerarm02.L"]),
    ("hand.L", "lowerarm.L", "wrist.L", ["wrist.L", "finger*.L", "metacarpal*.L"]),
    ("clavicle.R", "chest", "clavicle.R", ["clavicle.R"]),
    ("upperarm.R", "clavicle.R", "upperarm01.R", ["shoulder01.R", "upperarm01.R", "upperarm02.R"]),
    ("lowerarm.R", "upperarm.R", "lowerarm01.R", ["lowerarm01.R", "lowerarm02.R"]),
    ("hand.R", "lowerarm.R", "wrist.R", ["wrist.R", "finger*.R", "metacarpal*.R"]),
    ("upperleg.L", "pelvis", "upperleg01.L", ["upperleg01.L", "upperleg02.L"]),
    ("lowerleg.L", "upperleg.L", "lowerleg01.L", ["lowerleg01.L", "lowerleg02.L"]),
    ("foot.L", "lowerleg.L", "foot.L", ["foot.L", "toe*.L"]),
    ("upperleg.R", "pelvis", "upperleg01.R", ["upperleg01.R", "upperleg02.R"]),
    ("lowerleg.R", "upperleg.R", "lowerleg01.R", ["lowerleg01.R", "lowerleg02.R"]),
    ("foot.R", "lowerleg.R", "foot.R", ["foot.R", "toe*.R"]),
]

# Three spine joints instead, the clavicles merged into the chest.
JOINTS_16_THREE_SPINE = [
    ("pelvis", None, "root", ["root", "pelvis.L", "pelvis.R"]),
    ("spine_lower", "pelvis", "spine05", ["spine05", "spine04"]),
    ("spine_upper", "spine_lower", "spine03", ["spine03", "spine02"]),
    ("chest", "spine_upper", "spine01", ["spine01", "neck*", "head", "eye*", "clavicle.L", "clavicle.R"]),
    ("upperarm.L", "chest", "upperarm01.L", ["shoulder01.L", "upperarm01.L", "upperarm02.L"]),
    ("lowerarm.L", "upperarm.L", "lowerarm01.L", ["lowerarm01.L", "lowerarm02.L"]),
    ("hand.L", "lowerarm.L", "wrist.L", ["wrist.L", "finger*.L", "metacarpal*.L"]),
    ("upperarm.R", "chest", "upperarm01.R", ["shoulder01.R", "upperarm01.R", "upperarm02.R"]),
    ("lowerarm.R", "upperarm.R", "lowerarm01.R", ["lowerarm01.R", "lowerarm02.R"]),
    ("hand.R", "lowerarm.R", "wrist.R", ["wrist.R", "finger*.R", "metacarpal*.R"]),
    ("upperleg.L", "pelvis", "upperleg01.L", ["upperleg01.L", "upperleg02.L"]),
    ("lowerleg.L", "upperleg.L", "lowerleg01.L", ["lowerleg01.L", "lowerleg02.L"]),
    ("foot.L", "lowerleg.L", "foot.L", ["foot.L", "toe*.L"]),
    ("upperleg.R", "pelvis", "upperleg01.R", ["upperleg01.R", "upperleg02.R"]),
    ("lowerleg.R", "upperleg.R", "lowerleg01.R", ["lowerleg01.R", "lowerleg02.R"]),
    ("foot.R", "lowerleg.R", "foot.R", ["foot.R", "toe*.R"]),
]


def _with_forearm_twist(joints):
    out = []
    for name, parent, head, bones in joints:
        side = name[-1]
        if name.startswith("lowerarm"):
            out.append((name, parent, head, [f"lowerarm01.{side}"]))
            out.append((f"forearm.{side}", name, f"lowerarm02.{side}", [f"lowerarm02.{side}"]))
        elif name.startswith("hand"):
            out.append((name, f"forearm.{side}", head, bones))
        else:
            out.append((name, parent, head, bones))
    return out


# JOINTS_16 plus a forearm twist joint per arm (anny's lowerarm02): 18 joints. anny twists the forearm over two
# bones; with one, the twist of the yoga poses is left to the displacements and the hidden side of a sleeve does
# not interpolate well (docs/body.md "Measured on studio sequences": sleeve p95 21 -> 11 mm on the left arm).
JOINTS_18_TWIST = _with_forearm_twist(JOINTS_16)

# The joint sets by name (``suitcap body init --joints``).
JOINT_SETS = {"16": JOINTS_16, "16-three-spine": JOINTS_16_THREE_SPINE, "18-twist": JOINTS_18_TWIST}


def _matches(pattern: str, bone: str) -> bool:
    if "*" not in pattern:
        return pattern == bone
    head, tail = pattern.split("*", 1)
    return bone.startswith(head) and bone.endswith(tail)


def bone_groups(bone_labels: list[str], joints=JOINTS_16) -> np.ndarray:
    """(B,) joint index of every anny bone; every bone must fall in exactly one group."""
    owner = np.full(len(bone_labels), -1, dtype=np.int64)
    for j, (name, _, _, pats) in enumerate(joints):
        for b, lab in enumerate(bone_labels):
            if any(_matches(p, lab) for p in pats):
                if owner[b] >= 0:
                    raise ValueError(f"anny bone {lab!r} is in joints {joints[owner[b]][0]!r} and {name!r}")
                owner[b] = j
    missing = [bone_labels[b] for b in np.nonzero(owner < 0)[0]]
    if missing:
        raise ValueError(f"anny bones in no joint group: {', '.join(missing)}")
    return owner


def _load(obj, what: str) -> dict:
    if isinstance(obj, dict):
        return obj
    with open(os.fspath(obj), encoding="utf-8") as f:
        return json.load(f)


def model_from_anny(suit, phenotype: dict, topology=None, joints=JOINTS_16, out=None) -> ActorModel:
    """The initial actor model of a suit (``suit.json`` path or dict) on anny with ``phenotype``.

    ``topology``: ``suit/topology.json`` (path or dict; default: next to a ``suit.json`` path). Writes the model to
    ``out`` (atomically) when given. Raises ValueError for a suit without the studio's per-corner ``face`` / ``bary``
    or a topology of another suit.
    """

    suit_d = _load(suit, "suit")
    if topology is None:
        if isinstance(suit, dict):
            raise ValueError("topology: required when the suit is given as a dict")
        topology = os.path.join(os.path.dirname(os.fspath(suit)), "suit", "topology.json")
    topo = _load(topology, "topology")
    n = int(suit_d["num_corners"])
    if int(topo.get("num_corners", -1)) != n:
        raise ValueError(f"topology: {topo.get('num_corners')} corners, the suit has {n}")
    faces = np.zeros(n, dtype=np.int64)
    bary = np.zeros((n, 3))
    seen = np.zeros(n, dtype=bool)
    for k, c in enumerate(suit_d["corners"]):
        if "face" not in c or "bary" not in c:
            raise ValueError(f"suit: corners[{k}]: no face/bary (not a studio suit: register the corners first)")
        faces[c["id"]], bary[c["id"]] = int(c["face"]), c["bary"]
        seen[c["id"]] = True
    if not seen.all():
        raise ValueError(f"suit: corners: {int((~seen).sum())} of {n} corner ids missing")

    return model_from_corners(
        faces,
        bary,
        phenotype,
        topo,
        suit_name=str(suit_d.get("name", "")),
        joints=joints,
        out=out,
        provenance={"builder": "suitcap.body.model_from_anny"},
    )


def model_from_corners(
    faces,
    bary,
    phenotype: dict,
    topology: dict,
    suit_name: str = "",
    joints=JOINTS_16,
    out=None,
    provenance: dict | None = None,
) -> ActorModel:
    """The actor model of corners sitting at anny template triangles ``faces`` (N,) with barycentric coordinates
    ``bary`` (N, 3), on anny's rest mesh of ``phenotype`` (module docstring); quads from ``topology``."""
    from suitcap.studio import body as bodymod  # noqa: PLC0415  (torch + anny: imported on use)

    faces = np.asarray(faces, dtype=np.int64)
    bary = np.asarray(bary, dtype=np.float64)
    tm = bodymod.template()
    rest_v, _ = bodymod.rest_mesh(phenotype)
    bones = bodymod.rest_bone_poses(phenotype)
    tri = tm.faces[faces]  # (n, 3) anny vertex ids
    rest = np.einsum("nkc,nk->nc", rest_v[tri], bary)

    owner = bone_groups(tm.bone_labels, joints)
    group = np.zeros((len(tm.bone_labels), len(joints)))
    group[np.arange(len(owner)), owner] = 1.0
    wv = tm.dense_weights() @ group  # (anny vertices, J)
    w = np.einsum("nkj,nk->nj", wv[tri], bary)
    w[w < 1e-9] = 0.0
    w /= w.sum(axis=1, keepdims=True)

    names = [j[0] for j in joints]
    index = {b: i for i, b in enumerate(tm.bone_labels)}
    jpos = np.array([bones[index[j[2]], :3, 3] for j in joints])
    parents = [-1 if j[1] is None else names.index(j[1]) for j in joints]
    quads = np.array([q["corners"] for q in topology["quads"]], dtype=np.int64).reshape(-1, 4)
    model = ActorModel(
        rest=rest,
        joint_names=names,
        parents=parents,
        joints=jpos,
        weights=w,
        quads=quads,
        suit=suit_name,
        provenance={
            **(provenance or {}),
            "phenotype": {k: float(v) for k, v in bodymod.check_phenotype(phenotype).items()},
            "joint_bones": {j[0]: j[3] for j in joints},
        },
    )
    model.validate("model_from_corners")
    if out is not None:
        write_model(out, model)
    return model
