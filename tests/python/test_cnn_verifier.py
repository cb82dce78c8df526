"""CornerVerifyNet (suitcap.cnn.verifier): patches, TorchScript files and their errors, training on tiny data.
The shipped verifier on a held-out scene and the C++ plugin's agreement are in test_cnn_cornerdet.py."""

import json
import math

import numpy as np
import pytest
import torch
from suitcap.cnn import cornerdet as cd
from suitcap.cnn import verifier as vf


def test_patches_are_centred_on_the_rounded_point_and_edge_replicated():
    rng = np.random.default_rng(0)
    img = rng.random((40, 50)).astype(np.float32)
    p = vf.patches(img, [[20.4, 10.6], [0.2, 39.0], [-5.0, 60.0]])
    assert p.shape == (3, 32, 32)
    # (20.4, 10.6) rounds to column 20, row 11: patch rows 11 - 16 ... 11 + 15, columns 4 ... 35
    big = np.pad(img, 20, mode="edge")
    np.testing.assert_array_equal(p[0], big[11 - 16 + 20 : 11 + 16 + 20, 20 - 16 + 20 : 20 + 16 + 20])
    np.testing.assert_array_equal(p[1], big[39 - 16 + 20 : 39 + 16 + 20, 0 - 16 + 20 : 0 + 16 + 20])
    # far outside: the centre is clamped to 2 px beyond the border
    np.testing.assert_array_equal(p[2], big[41 - 16 + 20 : 41 + 16 + 20, -2 - 16 + 20 : -2 + 16 + 20])
    u8 = (img * 255).astype(np.uint8)
    np.testing.assert_allclose(
        vf.patches(u8, [[20.4, 10.6]])[0], np.pad(u8, 20, mode="edge")[15:47, 24:56] / 255.0, atol=1e-7
    )


def test_export_round_trip_and_bad_files(tmp_path):
    torch.manual_seed(0)
    m = vf.CornerVerifyNet().eval()
    sha = vf.export(m, tmp_path / "v.pt", {"threshold": 0.1})
    v = vf.load(tmp_path / "v.pt", sha256=sha)
    assert v.meta["format"] == "suitcap.cornerverify" and v.meta["patch"] == 32 and v.meta["threshold"] == 0.1
    x = torch.rand(5, 1, 32, 32)
    with torch.no_grad():
        torch.testing.assert_close(m(x), v(x), atol=1e-5, rtol=1e-5)
    with pytest.raises(cd.ModelError, match="not found"):
        vf.load(tmp_path / "missing.pt")
    (tmp_path / "junk.pt").write_bytes(b"junk")
    with pytest.raises(cd.ModelError, match="not a TorchScript model"):
        vf.load(tmp_path / "junk.pt")
    with pytest.raises(cd.ModelError, match="does not match the pinned"):
        vf.load(tmp_path / "v.pt", sha256="1" * 64)
    plain = tmp_path / "plain.pt"
    torch.jit.save(torch.jit.script(vf.CornerVerifyNet().eval()), str(plain))
    with pytest.raises(cd.ModelError, match="signature"):
        vf.load(plain)
    wrong = tmp_path / "wrong.pt"  # the signature of a verifier, the outputs of something else
    torch.jit.save(
        torch.jit.script(torch.nn.Conv2d(1, 1, 3)),
        str(wrong),
        _extra_files={"suitcap.json": json.dumps(vf.signature())},
    )
    with pytest.raises(cd.ModelError, match="output"):
        vf.load(wrong)
    other = tmp_path / "cornerdet.pt"  # a CornerdetNet is not a verifier
    cd.export(cd.CornerdetNet().eval(), other)
    with pytest.raises(cd.ModelError, match="signature"):
        vf.load(other)


def test_context_verifier_reads_64_px_patches(tmp_path):
    """With the context branch the input is the 64×64 patch: the signature says so, load and logits follow it, and
    the centre branch reads the same 32×32 pixels as the plain verifier."""
    torch.manual_seed(3)
    m = vf.CornerVerifyNet((8, 12, 16), 24, context=(8, 8, 8)).eval()
    assert m.patch == 64
    sha = vf.export(m, tmp_path / "c.pt", {"threshold": 0.3})
    v = vf.load(tmp_path / "c.pt", sha256=sha)
    assert v.meta["patch"] == 64 and v.meta["context_channels"] == [8, 8, 8] and "[N, 1, 64, 64]" in v.meta["input"]
    img = np.random.default_rng(3).random((80, 90)).astype(np.float32)
    xy = np.array([[40.3, 30.7], [2.0, 77.0]])
    with torch.no_grad():
        ref = m(torch.from_numpy(vf.patches(img, xy, 64)[:, None])).numpy()
    np.testing.assert_allclose(vf.logits(v, img, xy), ref, atol=1e-5)
    np.testing.assert_allclose(vf.logits(m, img, xy), ref, atol=1e-5)  # the module itself: its own patch size
    # the centre of the 64² patch is the 32² patch
    np.testing.assert_array_equal(vf.patches(img, xy, 64)[:, 16:48, 16:48], vf.patches(img, xy, 32))
    # the context branch reads the margin outside the centre 32²: changing it changes the output
    x = torch.from_numpy(vf.patches(img, xy, 64)[:, None])
    y = x.clone()
    y[:, :, :8] = 1.0
    with torch.no_grad():
        assert not torch.allclose(m(x), m(y))
    with pytest.raises(cd.ModelError, match="patch 32 or 64"):
        bad = tmp_path / "bad.pt"
        torch.jit.save(
            torch.jit.script(vf.CornerVerifyNet().eval()),
            str(bad),
            _extra_files={"suitcap.json": json.dumps(dict(vf.signature(), patch=48))},
        )
        vf.load(bad)


def test_keep_compares_logits_as_the_plugin():
    torch.manual_seed(1)
    v = vf.CornerVerifyNet().eval()
    img = np.random.default_rng(1).random((64, 64)).astype(np.float32)
    xy = np.array([[10.0, 10.0], [30.0, 40.0], [50.0, 20.0]])
    lg = vf.logits(v, img, xy)
    for t in (0.2, 0.5, 0.8):
        np.testing.assert_array_equal(vf.keep(v, img, xy, t), lg >= math.log(t / (1 - t)))
    assert vf.keep(v, img, np.zeros((0, 2)), 0.5).shape == (0,)


def _junction(rng, kind: str, size: int = 36) -> np.ndarray:
    """A size² patch: an X-junction (positive) or an edge / a stroke (negative), random angle and contrast."""
    yy, xx = np.mgrid[0:size, 0:size] - (size / 2 - 0.5) + rng.normal(0, 0.5, 2)[:, None, None]
    a = rng.uniform(0, np.pi)
    u = np.cos(a) * xx + np.sin(a) * yy
    v = -np.sin(a) * xx + np.cos(a) * yy
    if kind == "x":
        img = (u * v > 0).astype(np.float32)
    elif kind == "edge":
        img = (u > 0).astype(np.float32)
    else:
        img = (np.abs(u) < 2).astype(np.float32)
    lo, hi = rng.uniform(0.05, 0.3), rng.uniform(0.7, 0.95)
    img = lo + (hi - lo) * img + rng.normal(0, 0.02, img.shape)
    return np.clip(img * 255, 0, 255).astype(np.uint8)


def _tiny_samples(tmp_path, size: int = 36):
    rng = np.random.default_rng(2)
    for split, n in (("train", 300), ("val", 100), ("test", 100)):
        kinds = rng.choice(["x", "edge", "stroke"], n, p=[0.5, 0.25, 0.25])
        pix = np.stack([_junction(rng, k, size) for k in kinds])
        np.savez(
            tmp_path / f"verify-{split}.npz",
            pixels=pix,
            label=(kinds == "x").astype(np.int8),
            source=np.array(["synthetic"] * n),
        )


def _train_tiny(tmp_path, steps, size: int = 36, **kw):
    """Tiny samples (size²) written to tmp_path, then vf.train on them (1 thread, batch 32); its info."""
    _tiny_samples(tmp_path, size)
    return vf.train(tmp_path, tmp_path / "out", tmp_path / "work", steps, 0, 32, 3e-3, 1, progress=False, **kw)


def test_training_lowers_the_loss_on_tiny_data(tmp_path):
    info = _train_tiny(tmp_path, 80)
    print(f"loss {info['loss_first']:.3f} -> {info['loss_last']:.3f}; test {info['metrics']['test']}")
    assert info["loss_last"] < 0.5 * info["loss_first"]
    assert info["metrics"]["val"]["positives_kept"] >= 0.99  # the threshold's rule on val
    assert info["metrics"]["test"]["negatives_removed"] > 0.8
    v = vf.load(tmp_path / "out" / "cornerverify.pt", sha256=info["sha256"])
    assert abs(v.meta["threshold"] - info["threshold"]) < 1e-12
    assert json.loads((tmp_path / "out" / "cornerverify.json").read_text())["sha256"] == info["sha256"]


def test_training_the_context_verifier_on_tiny_data(tmp_path):
    """--context trains the 64×64 verifier on (64 + 4)² samples; 36² samples are too small for it."""
    info = _train_tiny(tmp_path, 80, size=68, context=(8, 8, 8))
    assert info["loss_last"] < 0.6 * info["loss_first"], info
    assert info["signature"]["patch"] == 64 and info["context_channels"] == [8, 8, 8]
    assert info["metrics"]["test"]["negatives_removed"] > 0.7, info["metrics"]
    v = vf.load(tmp_path / "out" / "cornerverify.pt", sha256=info["sha256"])
    assert v.meta["patch"] == 64
    assert "context branch" in (tmp_path / "out" / "MODEL_CARD-cornerverify.md").read_text()
    _tiny_samples(tmp_path, 36)
    with pytest.raises(ValueError, match="too small"):
        vf.train(tmp_path, tmp_path / "o2", tmp_path / "w2", 1, 0, 8, 1e-3, 1, progress=False, context=(8, 8, 8))


def test_training_takes_the_widths_and_the_keep_rule(tmp_path):
    """--channels / --hidden size the network (recorded in the json); --keep sets the validation keep fraction."""
    info = _train_tiny(tmp_path, 40, channels=(8, 12, 16), hidden=24, keep=0.9)
    saved = json.loads((tmp_path / "out" / "cornerverify.json").read_text())
    assert saved["channels"] == [8, 12, 16] and saved["hidden"] == 24
    assert saved["parameters"] == sum(p.numel() for p in vf.CornerVerifyNet((8, 12, 16), 24).parameters())
    assert saved["threshold_rule"] == "keeps 90.0% of the validation positives"
    # 50 validation positives: the rule keeps all but the lowest-scored 10 %
    assert 0.88 <= info["metrics"]["val"]["positives_kept"] <= 0.94, info["metrics"]["val"]
    for bad in (1.0, 0.2):
        with pytest.raises(ValueError, match="keep"):
            vf.train(tmp_path, tmp_path / "o2", tmp_path / "w2", 1, 0, 8, 1e-3, 1, progress=False, keep=bad)
