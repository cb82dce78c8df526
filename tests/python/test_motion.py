"""Motions of the synthetic studio (python/suitcap/studio/motion.py): shapes, limits, smoothness, chunking, floor."""

import numpy as np
import pytest

anny = pytest.importorskip("anny")

from suitcap.studio import motion as M  # noqa: E402

PHENO = {"gender": 0.5, "age": 0.5, "muscle": 0.5, "weight": 0.5, "height": 0.5, "proportions": 0.5}
NAMES = ["calisthenics", "walk", "yoga", "gymnastics", "roll", "random", "rest"]


@pytest.fixture(scope="module")
def model():
    return anny.Anny()


def _geodesic(r):
    """Angles (rad) between consecutive rotation matrices (F, 3, 3)."""
    rel = np.einsum("fji,fjk->fik", r[:-1], r[1:])
    return np.arccos(np.clip((np.trace(rel, axis1=1, axis2=2) - 1) / 2, -1, 1))


def test_list_and_unknown():
    assert set(M.list_motions()) == set(NAMES)
    assert set(M.MOTIONS) == set(NAMES)
    with pytest.raises(ValueError, match="calisthenics"):
        M.make_motion("backflip", 10)


@pytest.mark.parametrize("name", NAMES)
def test_shapes_limits_smoothness(name):
    F = 600 if name != "calisthenics" else 1800
    m = M.make_motion(name, F, seed=1)
    assert m.rotvec.shape == (F, 104, 3) and m.root_translation_mm.shape == (F, 3) and m.root_rotvec.shape == (F, 3)
    assert m.bone_labels == M.BONE_LABELS and m.fps == 30.0 and m.frames == F
    for a in (m.rotvec, m.root_translation_mm, m.root_rotvec, m.floor_contact):
        assert np.all(np.isfinite(a))
    assert np.all(m.rotvec[:, 0] == 0)
    to_local, lo, hi = M.bone_limits_rad()
    local = np.einsum("bij,fbj->fbi", to_local, m.rotvec)
    assert np.all(local >= lo - 1e-9) and np.all(local <= hi + 1e-9)
    # C1: bounded per-frame change (velocity) and second difference (acceleration) of every joint angle
    d1 = np.abs(np.diff(local, axis=0))
    d2 = np.abs(np.diff(local, 2, axis=0))
    assert d1.max() < np.radians(15.0), np.degrees(d1.max())  # < 450 deg/s
    assert d2.max() < np.radians(5.0), np.degrees(d2.max())  # < 4500 deg/s^2
    rot = m.root_rotmat()
    g = _geodesic(rot)
    assert g.max() < np.radians(12.0)
    # translations: velocity < 4 m/s, second difference < 40 mm/frame^2
    dt = np.diff(m.root_translation_mm, axis=0)
    assert np.linalg.norm(dt, axis=1).max() < 4000 / 30
    assert np.abs(np.diff(m.root_translation_mm, 2, axis=0)).max() < 40.0


@pytest.mark.parametrize("name", NAMES)
def test_chunks_and_seeds(name):
    full = M.make_motion(name, 40, seed=2)
    part = M.make_motion(name, 25, seed=2, start=15)
    np.testing.assert_allclose(part.rotvec, full.rotvec[15:], atol=1e-9)
    np.testing.assert_allclose(part.root_translation_mm, full.root_translation_mm[15:], atol=1e-6)
    np.testing.assert_allclose(M.rotvec_to_rotmat(part.root_rotvec), full.root_rotmat()[15:], atol=1e-9)
    again = M.make_motion(name, 40, seed=2)
    np.testing.assert_array_equal(again.rotvec, full.rotvec)
    other = M.make_motion(name, 40, seed=3)
    assert not np.allclose(other.rotvec, full.rotvec)


def test_chunk_example():
    a = M.make_motion("yoga", 10, start=5)
    b = M.make_motion("yoga", 15)
    np.testing.assert_allclose(a.rotvec, b.rotvec[5:15])


def test_pose_tensors(model):
    m = M.make_motion("calisthenics", 4)
    p = m.pose_tensors(model)
    assert tuple(p.shape) == (4, 104, 4, 4)
    assert np.allclose(p[:, 0].numpy(), np.eye(4))
    p2 = m.pose_tensors(model, frames=slice(1, 3))
    assert tuple(p2.shape) == (2, 104, 4, 4)


@pytest.mark.parametrize("name", NAMES)
def test_floor(model, name):
    cycle = M.MOTIONS[name].cycle_s or 20.0
    F = int(cycle * 30)
    m = M.make_motion(name, F)
    frames = np.linspace(0, F - 1, 40).astype(int)
    v, poses = M.body_vertices_world_mm(model, m, PHENO, frames=frames)
    assert v.shape == (40, 13718, 3) and poses.shape == (40, 104, 4, 4)
    zmin = v[..., 2].min(axis=1)
    assert zmin.min() >= -20.0, (name, zmin.min())
    assert np.all(np.isfinite(v))


def test_rest_stands_centred(model):
    m = M.make_motion("rest", 3)
    v, _ = M.body_vertices_world_mm(model, m, PHENO)
    assert np.all(np.abs(v[..., 2].min(axis=1)) < 15.0)
    centre = 0.5 * (v.min(axis=1) + v.max(axis=1))
    assert np.all(np.abs(centre[:, :2]) < 200.0)


def test_walk_forward_and_stance(model):
    m = M.make_motion("walk", 120)
    d = m.root_translation_mm[-1] - m.root_translation_mm[0]
    forward = M.rotvec_to_rotmat(m.root_rotvec[0]) @ np.array([0.0, -1.0, 0.0])
    assert d @ forward > 500.0
    v, _ = M.body_vertices_world_mm(model, m, PHENO, frames=np.arange(0, 120, 4))
    zmin = v[..., 2].min(axis=1)
    assert np.all(zmin >= -20.0) and np.all(zmin <= 30.0)
