"""The initial actor model from anny (suitcap.body) on a tiny studio capture, and the actor-model file.

* built with the capture's TRUE phenotype, the model skins (identity pose) to the truth's rest corners;
* 16 joints, every anny bone in one group, weights non-negative and summing to one, the suit's quads;
* the Python file reader/writer round-trips exactly and rejects malformed files naming the field;
* fitting the pose per frame to the truth 3D corners leaves an articulated-only residual that we measure and
  bound: it cannot be zero (the truth has breathing, muscle and jiggle displacements and anny's full 104-bone
  skeleton with its own weights, the model 16 joints).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

body = pytest.importorskip("suitcap.body")


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    from suitcap.studio import studio

    out = tmp_path_factory.mktemp("body") / "tiny"
    studio.generate(out, "tiny", 3, {"frames": 2, "keep_cameras": 2}, progress=False)
    return out


def _json(p):
    return json.loads(Path(p).read_text())


@pytest.fixture(scope="module")
def actor(tiny):
    return _json(tiny / "truth" / "actor.json")


@pytest.fixture(scope="module")
def models(tiny, actor):
    return {
        name: body.model_from_anny(tiny / "suit.json", actor["phenotype"], joints=joints)
        for name, joints in (("16", body.JOINTS_16), ("three_spine", body.JOINTS_16_THREE_SPINE))
    }


def test_true_phenotype_skins_to_the_rest_corners(models, actor):
    rest = np.array(actor["rest_corners_mm"])
    for m in models.values():
        v = body.skin(m, np.zeros(3), np.zeros((m.num_joints, 3)))
        # truth/actor.json rounds to 1e-4 mm
        np.testing.assert_allclose(v, rest, atol=2e-4)
        np.testing.assert_allclose(m.rest, rest, atol=2e-4)


def test_model_structure(tiny, models):
    suit = _json(tiny / "suit.json")
    topo = _json(tiny / "suit" / "topology.json")
    for m in models.values():
        assert m.num_joints == 16 and m.num_vertices == suit["num_corners"]
        assert m.parents.count(-1) == 1
        assert (m.weights >= 0).all()
        np.testing.assert_allclose(m.weights.sum(axis=1), 1.0, atol=1e-12)
        assert len(m.quads) == len(topo["quads"])
        # no head, neck, toes or palms of their own
        assert not any(n.startswith(("head", "neck", "toe", "finger", "metacarpal")) for n in m.joint_names)
    from suitcap.studio import body as bodymod

    labels = bodymod.template().bone_labels
    for joints in (body.JOINTS_16, body.JOINTS_16_THREE_SPINE):
        owner = body.bone_groups(labels, joints)
        assert (owner >= 0).all() and len(set(owner.tolist())) == 16
    # sleeve corners near the elbow are shared between upper and lower arm
    m = models["16"]
    ua, la = m.joint_names.index("upperarm.L"), m.joint_names.index("lowerarm.L")
    assert ((m.weights[:, ua] > 0.2) & (m.weights[:, la] > 0.2)).sum() > 5


def test_file_round_trip_and_errors(tmp_path, models):
    m = models["16"]
    path = tmp_path / "actor.json"
    body.write_model(path, m)
    r = body.read_model(path)
    assert np.array_equal(r.rest, m.rest) and np.array_equal(r.weights, m.weights)
    assert np.array_equal(r.joints, m.joints) and r.joint_names == m.joint_names and r.parents == m.parents
    assert np.array_equal(r.quads, m.quads)
    assert r.provenance["builder"] == "suitcap.body.model_from_anny"
    doc = _json(path)
    assert doc["format"] == "suitcap.actor-model" and doc["version"] == 1

    def bad(edit, message):
        d = json.loads(json.dumps(doc))
        edit(d)
        p = tmp_path / "bad.json"
        p.write_text(json.dumps(d))
        with pytest.raises(body.ActorModelError, match=message):
            body.read_model(p)

    bad(lambda d: d.update(version=2), "bad.json: version: unsupported version 2")
    bad(lambda d: d["rest_vertices_mm"].pop(), "rest_vertices_mm: expected")
    bad(lambda d: d["weights"][3].append([0, 0.5]), r"weights\[3\]")
    bad(lambda d: d["weights"].__setitem__(5, [[1, 0.9]]), r"weights\[5\]: weights sum to 0.9")
    bad(lambda d: d["weights"].__setitem__(5, [[1, 1.5], [2, -0.5]]), r"weights\[5\] joint 2: negative weight")
    bad(lambda d: d["joints"][2].update(parent=5) or d["joints"][5].update(parent=2), "cycle")
    bad(lambda d: d["quads"][0].__setitem__(1, 99999), r"quads\[0\]\[1\]: vertex 99999 out of range")
    bad(lambda d: d["rest_vertices_mm"][0].__setitem__(0, None), r"rest_vertices_mm\[0\]\[0\]: expected a finite")
    text = path.read_text().replace(str(doc["rest_vertices_mm"][0][0]), "NaN", 1)
    (tmp_path / "nan.json").write_text(text)
    with pytest.raises(body.ActorModelError, match="NaN and Infinity are not JSON"):
        body.read_model(tmp_path / "nan.json")
    with pytest.raises(body.ActorModelError, match="actor model file not found"):
        body.read_model(tmp_path / "missing.json")


def test_inverse_skinning_inverts_skinning(models):
    m = models["16"]
    rng = np.random.default_rng(1)
    t, r = rng.normal(0, 100, 3), rng.normal(0, 0.3, (16, 3))
    rest = m.rest + rng.normal(0, 5, m.rest.shape)
    x = body.skin(m, t, r, rest=rest)
    np.testing.assert_allclose(body.inverse_skin(m, t, r, np.arange(m.num_vertices), x), rest, atol=1e-9)


# Measured on this capture (seed 3, calisthenics frames 60-61, arms raised ~90 degrees with the clavicles up):
# JOINTS_16 3.9 / 3.8 mm RMS; JOINTS_16_THREE_SPINE (clavicles merged into the chest) 10.0 / 9.2 mm.
FIT_RMS_BOUND_MM = {"16": 5.0, "three_spine": 12.0}


def test_pose_fit_to_the_truth_corners(tiny, models):
    cap = _json(tiny / "capture.json")
    for name, m in models.items():
        for f in cap["frames"]:
            truth = _json(tiny / "truth" / "frames" / f"{f:06d}.json")
            x = np.array([c["xyz_mm"] for c in truth["corners"]])
            ids = np.arange(len(x))
            fit = body.fit_pose(m, ids, x)
            assert fit.initial_rms_mm > 50  # the rigid start is far from the raised arms
            assert 1.0 < fit.rms_mm < FIT_RMS_BOUND_MM[name], (name, f, fit.rms_mm)
            # 60 % of the corners (a partial view) give nearly the same fit on all of them
            sub = np.random.default_rng(f).permutation(len(x))[: int(0.6 * len(x))]
            part = body.fit_pose(m, sub, x[sub])
            all_err = np.sqrt(np.mean(np.sum((body.skin(m, part.translation, part.rotations) - x) ** 2, axis=1)))
            assert all_err < fit.rms_mm + 1.0, (name, f, all_err, fit.rms_mm)


def test_joint_sets_cover_every_anny_bone_once():
    from suitcap.studio import body as bodymod

    labels = bodymod.template().bone_labels
    for name, joints in body.JOINT_SETS.items():
        owner = body.bone_groups(labels, joints)  # raises for a bone in two groups or in none
        assert (owner >= 0).all(), name
        names = [j[0] for j in joints]
        assert all(j[1] is None or j[1] in names for j in joints), name
    twist = {j[0]: j for j in body.JOINTS_18_TWIST}
    assert len(twist) == 18
    for side in "LR":
        assert twist[f"forearm.{side}"][1] == f"lowerarm.{side}"
        assert twist[f"hand.{side}"][1] == f"forearm.{side}"
        assert twist[f"lowerarm.{side}"][3] == [f"lowerarm01.{side}"]
