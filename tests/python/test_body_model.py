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


def test_cpp_pose_fits_agree_with_the_python_reference(tiny, models):
    """C++ FitPose (points grouped by joints in one Ceres block, robustified Huber residuals) against the Python
    reference (per-point IRLS Levenberg–Marquardt): the same minimum, on the truth corners of both frames."""
    from suitcap import _core

    m = models["16"]
    text = json.dumps(m.to_json())
    cap = _json(tiny / "capture.json")
    frames, fits = [], []
    for f in cap["frames"]:
        truth = _json(tiny / "truth" / "frames" / f"{f:06d}.json")
        x = np.array([c["xyz_mm"] for c in truth["corners"]])
        sub = np.random.default_rng(f).permutation(len(x))[: int(0.7 * len(x))]
        frames.append((sub.astype(np.int64), x[sub]))
        fits.append(body.fit_pose(m, sub, x[sub]))
    # no prior (the reference has none); chunks of one frame: each starts rigid, as the reference does (the arms
    # are raised ~90 degrees: far from the rigid start)
    poses, rms = _core.body_fit_poses(text, frames, pose_prior=0.0, chunk_frames=1)
    for k, fit in enumerate(fits):
        ids, x = frames[k]
        assert abs(rms[k] - fit.rms_mm) < 0.02, (k, rms[k], fit.rms_mm)
        v_cpp = body.skin(m, poses[k, 0], poses[k, 1:])[ids]
        v_py = body.skin(m, fit.translation, fit.rotations)[ids]
        cost_cpp = body.model._huber_cost(np.sum((v_cpp - x) ** 2, axis=1), 5.0)
        cost_py = body.model._huber_cost(np.sum((v_py - x) ** 2, axis=1), 5.0)
        assert cost_cpp <= cost_py * 1.001, (k, cost_cpp, cost_py)
        # at the observed corners the two fits agree (unobserved ones may differ along directions no point sees)
        d = np.linalg.norm(v_cpp - v_py, axis=1)
        print(
            f"frame {k}: cost C++ {cost_cpp:.1f} / Python {cost_py:.1f}; observed corners differ p99 "
            f"{np.percentile(d, 99):.3f} mm"
        )
        assert np.percentile(d, 99) < 0.3


def test_hole_fill_binding_keeps_observations_and_fills_a_harmonic_field(models):
    """_core.body_hole_fill (the laplacian inpainter's solver alone): observed entries come back bit for bit; a
    field constant in space and linear in time has zero energy, so the hidden entries are recovered exactly."""
    from suitcap import _core

    m = models["16"]
    text = json.dumps(m.to_json())
    k, n = 30, m.num_vertices
    rng = np.random.default_rng(3)
    t = np.arange(k)[:, None, None]
    field = np.broadcast_to(np.array([1.0, -2.0, 0.5]) + 0.1 * t * np.array([0.3, 0.2, -0.1]), (k, n, 3)).copy()
    obs = rng.random((k, n)) < 0.5
    noisy = field + np.where(obs[..., None], 0.0, rng.normal(0, 50, field.shape))  # hidden entries are ignored
    filled, rep = _core.body_hole_fill(text, noisy, obs, {"solver": "pcg", "threads": 2, "pcg_tolerance": 1e-9})
    assert rep["pcg_windows"] == 1 and rep["unknowns"] == int((~obs).sum())
    np.testing.assert_array_equal(filled[obs], noisy[obs])
    np.testing.assert_allclose(filled[~obs], field[~obs], atol=1e-4)
    direct, _ = _core.body_hole_fill(text, noisy, obs, {"solver": "direct"})
    np.testing.assert_allclose(direct, filled, atol=1e-4)
    # the default tolerance (1e-6 on the relative residual) stops within a hundredth of a millimetre
    default, _ = _core.body_hole_fill(text, noisy, obs, {"threads": 2})
    np.testing.assert_allclose(default, field, atol=0.01)
    with pytest.raises(Exception, match="displacements"):
        _core.body_hole_fill(text, noisy[:, :-1], obs)
    with pytest.raises(Exception, match="unknown option 'wt'"):
        _core.body_hole_fill(text, noisy, obs, {"wt": 1})


def test_missing_data_pca_recovers_rarely_seen_vertices():
    """The alternating least squares of learn_modes on the observed entries only: a start whose loadings at
    rarely seen vertices are attenuated (what the harmonic hole filling gives them) is corrected from the few
    frames those vertices are seen in, and vertices never seen keep the start."""
    from suitcap.body.modes import _frame_coefficients, _missing_data_pca

    rng = np.random.default_rng(3)
    k, n, r = 200, 60, 2
    mean = rng.normal(0, 1, (n, 3))
    modes = rng.normal(0, 1, (r, n, 3))
    c = rng.normal(0, 1, (k, r))
    d = mean[None] + np.einsum("fp,pic->fic", c, modes) + rng.normal(0, 0.05, (k, n, 3))
    obs = rng.random((k, n)) < 0.9
    rare, never = np.arange(5), np.arange(5, 8)
    obs[:, rare] = rng.random((k, len(rare))) < 0.08  # ~16 frames each
    obs[:, never] = False
    start = modes.copy()
    start[:, rare] *= 0.4
    start[:, never] *= 0.4
    m2, b2, rep = _missing_data_pca(d, obs, mean, start, iterations=10, prior_frames=5.0)
    assert rep["observed_rms_mm"][-1] < 1.2 * 0.05 * np.sqrt(3)  # the observed entries fit to their noise

    def hidden_error(mu, b):
        cf = _frame_coefficients(d, obs, mu, b, 1.0)
        y = mu[None] + np.einsum("fp,pic->fic", cf, b)
        truth = mean[None] + np.einsum("fp,pic->fic", c, modes)
        h = ~obs[:, rare]
        return np.sqrt(((y[:, rare] - truth[:, rare]) ** 2).sum(2)[h].mean())

    before, after = hidden_error(mean, start), hidden_error(m2, b2)
    print(f"rarely seen vertices, hidden frames: RMS {before:.3f} -> {after:.3f}")
    assert after < 0.4 * before, (before, after)  # measured 1.49 -> 0.45 (the prior of 5 frames keeps a bias)
    # a vertex no frame shows keeps what the start gives it (the modes are re-expressed, the field is the same)
    y0 = mean[None] + np.einsum("fp,pic->fic", _frame_coefficients(d, obs, mean, start, 1.0), start)
    y1 = m2[None] + np.einsum("fp,pic->fic", _frame_coefficients(d, obs, m2, b2, 1.0), b2)
    assert np.abs(y1[:, never] - y0[:, never]).max() < 0.35 * np.abs(y0[:, never]).max()


def test_displacement_modes_are_learned_and_round_trip(tmp_path, models):
    """learn_modes (pose fits, unposing, hole filling, SVD) finds a displacement pattern planted in a synthetic
    sequence, and the model file keeps the modes (Python writer, C++ reader, Python reader)."""
    from suitcap import _core
    from suitcap.body.model import model_from_json
    from suitcap.body.modes import learn_modes
    from suitcap.body.register import SequencePoints

    m = models["16"]
    rng = np.random.default_rng(8)
    n, k = m.num_vertices, 24
    centre = m.rest.mean(0)
    planted = m.rest - centre
    planted /= np.linalg.norm(planted, axis=1, keepdims=True)  # 1 mm outward from the centroid
    amp = 3.0 * np.sin(np.arange(k) / k * 4 * np.pi)
    ids, xyz = [], []
    for f in range(k):
        t = rng.normal(0, 20, 3)
        r = rng.normal(0, 0.05, (m.num_joints, 3))
        world = body.skin(m, t, r, rest=m.rest + amp[f] * planted)
        keep = np.sort(rng.permutation(n)[: int(0.7 * n)])
        ids.append(keep)
        xyz.append(world[keep])
    seq = SequencePoints(list(range(k)), ids, xyz, "synthetic")
    mean, modes, rep = learn_modes(m, seq, rank=3)
    assert modes.shape == (3, n, 3) and mean.shape == (n, 3)
    # What the pose fit leaves of the pattern (it absorbs the part joint motion can explain): a fully observed
    # frame at 3 mm, fitted and unposed as learn_modes does. Its direction is the first mode's.
    world = body.skin(m, np.zeros(3), np.zeros((m.num_joints, 3)), rest=m.rest + 3.0 * planted)
    text = json.dumps(m.to_json())
    pose, _ = _core.body_fit_poses(text, [(np.arange(n, dtype=np.int64), world)])
    left = body.inverse_skin(m, pose[0, 0], pose[0, 1:], np.arange(n), world) - m.rest
    cos = abs(modes[0].ravel() @ left.ravel()) / np.linalg.norm(modes[0]) / np.linalg.norm(left)
    print(
        f"first mode vs the pattern left after the pose fit: cos {cos:.3f}; explained {rep['explained_fraction']:.3f}"
    )
    assert cos > 0.95, cos
    assert rep["explained_fraction"] > 0.9
    m2 = model_from_json(m.to_json())
    m2.mode_mean, m2.modes = mean, modes
    path = tmp_path / "actor-modes.json"
    body.write_model(path, m2)
    back = body.read_model(path)
    np.testing.assert_array_equal(back.modes, modes)
    np.testing.assert_array_equal(back.mode_mean, mean)
    # the C++ reader accepts it (a pose fit through the binding parses the whole file)
    _core.body_fit_poses(path.read_text(), [(ids[0].astype(np.int64), xyz[0])])
    bad = json.loads(path.read_text())
    bad["displacement_modes"]["modes_mm"][0] = bad["displacement_modes"]["modes_mm"][0][:-1]
    with pytest.raises(body.ActorModelError, match=r"displacement_modes.modes_mm\[0\]: expected"):
        model_from_json(bad, "actor.json")
