"""RejectorNet / RecogNet (suitcap.cnn.quadnets): orientation conventions of the training data,
training falls the loss on tiny data, TorchScript round trip, the Python decision rule, and the
shipped models on a freshly rendered held-out scene through the C++ pipeline."""

import hashlib
import json
import os

import numpy as np
import pytest
import torch
from suitcap.cnn import quaddata, quadnets, train_quadnets

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..")
SHIPPED = os.path.join(ROOT, "models", "quadnets")


@pytest.fixture(scope="module", autouse=True)
def _threads():
    old = torch.get_num_threads()
    torch.set_num_threads(2)
    yield
    torch.set_num_threads(old)


@pytest.fixture(scope="module")
def train_capture(tmp_path_factory):
    """A tiny studio scene in the training styles (2 cameras, 1 frame)."""
    from suitcap.studio.studio import generate

    out = tmp_path_factory.mktemp("quads") / "train-7001"
    generate(out, "tiny", 7001, {"frames": 1, "keep_cameras": 2}, progress=False)
    return out


@pytest.fixture(scope="module")
def quad_samples(train_capture, tmp_path_factory):
    """quads-train/val.npz of the capture through the run-time detector and candidate generator."""
    import cv2
    import suitcap

    core = suitcap.core()
    pipe = core.Pipeline(os.path.join(ROOT, "configs", "cnn.yaml"), [], list(suitcap.plugin_dirs()))
    cap = json.loads((train_capture / "capture.json").read_text())
    sink = quaddata._Sink()
    rng = np.random.default_rng(0)
    counts = []
    for cam in cap["cameras"]:
        for f in cap["frames"]:
            grey = cv2.imread(str(train_capture / "images" / cam / f"{f:06d}.png"), cv2.IMREAD_GRAYSCALE)
            truth = json.loads((train_capture / "truth" / "images" / cam / f"{f:06d}.json").read_text())
            corners = np.array(pipe.detect_corners(grey), np.float64).reshape(-1, 3)
            counts.append(quaddata.image_samples(grey, truth, corners, rng, sink, f"{cam}/{f}"))
    out = tmp_path_factory.mktemp("quadnpz")
    for split in ("train", "val"):
        sink.save(out / f"quads-{split}.npz", {"split": split, "captures": [], "counts": counts[0]})
    return out, sink, counts


def test_labels_are_upright_and_codes_match_the_suit(train_capture, quad_samples):
    """A positive's label o: rotating its orientation-0 image o times puts the code upright; truth
    positives rectified from the truth corners agree pixel for pixel with the generator's."""
    _, sink, counts = quad_samples
    assert all(c["positive"] > 10 and c["negative"] > 0 for c in counts), counts
    lab = np.array(sink.label)
    pix = np.array(sink.pix)
    src = np.array(sink.src)
    # same square, two sources: a candidate positive and its truth-corner rectification
    cand = np.flatnonzero((lab >= 0) & ~np.char.endswith(src, ":truth") & ~np.char.endswith(src, ":displaced"))
    truth = np.flatnonzero((lab >= 0) & np.char.endswith(src, ":truth"))
    codes = np.array(sink.code)
    matched = 0
    for i in cand[:40]:
        same = truth[(codes[truth] == codes[i]).all(1)]
        if len(same) == 0:
            continue
        a = np.rot90(pix[i], lab[i]).astype(float)[24:80, 24:80]  # inside the white square
        b = np.rot90(pix[same[0]], lab[same[0]]).astype(float)[24:80, 24:80]
        # corner error ≤ 1 px on a 20-30 px square: the upright images agree closely, rotated ones do not
        err = np.abs(a - b).mean()
        assert err < 12, (i, err)
        assert min(np.abs(np.rot90(a, k) - b).mean() for k in (1, 2, 3)) > 1.5 * err, i
        matched += 1
    assert matched >= 10


def test_rectify_equals_the_candidate_generator(train_capture):
    import cv2
    import suitcap

    core = suitcap.core()
    grey = cv2.imread(str(train_capture / "images" / "cam00" / "000000.png"), cv2.IMREAD_GRAYSCALE)
    truth = json.loads((train_capture / "truth" / "images" / "cam00" / "000000.json").read_text())
    xy = np.array([c["xy"] for c in truth["corners"] if c["state"] == "visible"])
    quads, pixels, _ = core.candidate_quads(grey, [tuple(p) for p in xy])
    assert len(quads) > 10
    for k in range(0, len(quads), max(1, len(quads) // 10)):
        r = quaddata.rectify(grey, xy[list(quads[k])])
        d = np.abs(r.astype(int) - pixels[k, 0])  # same points; interpolation rounding only
        assert d.max() <= 8 and d.mean() < 0.5, (d.max(), d.mean())  # OpenCV 4.6 (C++) vs the wheel
        for o in range(4):  # the plugin reads orientation 0 only: the others are exact rotations
            np.testing.assert_array_equal(np.rot90(pixels[k, 0], o), pixels[k, o])


@pytest.mark.parametrize("net", ["rejector", "recognet"])
def test_training_lowers_the_loss(net, quad_samples, tmp_path):
    quads, _, _ = quad_samples
    steps = 60 if net == "rejector" else 150
    info = train_quadnets.train(
        net, quads, tmp_path / "out", tmp_path / "work", steps=steps, seed=0, batch=32, lr=3e-3, threads=2,
        resume=False, synthetic=None, augment=net == "rejector",
    )  # fmt: skip
    # (RecogNet's harsh augmentation makes its first hundred steps slow; without it the fall is clear. A quarter
    # of its samples have the uniform target, whose loss cannot fall below 2 ln 25: the floor is ~1.6 of 6.4.)
    assert info["loss_last"] < 0.8 * info["loss_first"], info
    assert (tmp_path / "out" / f"{net}.pt").is_file() and (tmp_path / "work" / f"{net}-last.pt").is_file()
    fmt = quadnets.REJECTOR_FORMAT if net == "rejector" else quadnets.RECOGNET_FORMAT
    m = quadnets.load(tmp_path / "out" / f"{net}.pt", fmt, info["sha256"])
    out = m(torch.zeros(3, 1, 104, 104))
    assert tuple(out.shape) == ((3, 4) if net == "rejector" else (3, 2, 25))
    # resuming at the end changes nothing and trains no further step
    again = train_quadnets.train(
        net, quads, tmp_path / "out2", tmp_path / "work", steps=steps, seed=0, batch=32, lr=3e-3, threads=2,
        resume=True, synthetic=None, augment=net == "rejector",
    )  # fmt: skip
    assert again["metrics"]["val"] == info["metrics"]["val"]


def test_mixed_and_substituted_squares_are_made_from_two_squares_as_negatives(quad_samples, tmp_path):
    """--mixed-fraction: RejectorNet negatives made of the top of one white square and the bottom of another;
    --substituted-fraction: a square with a corner cut off by another's."""
    S, M, N = quadnets.SIZE, quadnets.MARGIN, quadnets.INNER
    upper, lower = np.full((S, S), 200, np.uint8), np.full((S, S), 90, np.uint8)
    rng = np.random.default_rng(3)
    tilt = np.tan(np.radians(12.0)) * S / 2 + 6.0  # the line's tilt and the seam
    for _ in range(20):
        m = train_quadnets.mixed_square(rng, upper, lower)
        assert m.shape == (S, S) and m.dtype == np.uint8
        assert (m[: int(M + 0.15 * N - tilt)] == 200).all()  # above the lowest line: the upper square
        assert (m[int(np.ceil(M + 0.65 * N + tilt)) :] == 90).all()  # below the highest: the lower one
        first_below = (m != 200).argmax(axis=0)  # per column: the line's crossing (then the seam, then the lower)
        assert all((m[r:, c] != 200).all() for c, r in enumerate(first_below))
    # --substituted-fraction: one corner of the square cut off by an occluder whose own corner stands in for it
    corners = [(M, M), (M, M + N - 1), (M + N - 1, M + N - 1), (M + N - 1, M)]  # (row, col) inside each corner
    for _ in range(20):
        m = train_quadnets.substituted_square(rng, upper, lower)
        c = S // 2
        assert (m[c - 6 : c + 6, c - 6 : c + 6] == 200).all()  # the square's middle stays the square's
        assert any(m[r, col] < 200 for r, col in corners)  # a corner is the occluder's
        assert m.max() <= 200
    _, sink, _ = quad_samples
    d = {"pixels": np.array(sink.pix, np.uint8), "label": np.array(sink.label, np.int8)}
    d["positives"] = np.flatnonzero(d["label"] >= 0)
    x, y = train_quadnets.rejector_batch(rng, d, d["positives"][:16], True, mixed=1.0)
    assert tuple(x.shape) == (16, 1, S, S) and float(y.abs().sum()) == 0.0  # all negatives
    x, y = train_quadnets.rejector_batch(rng, d, d["positives"][:16], True, mixed=0.5, substituted=0.5)
    assert float(y.abs().sum()) == 0.0
    x, y = train_quadnets.rejector_batch(rng, d, d["positives"][:16], False)
    assert float(y.sum()) == 16  # without: the positives' upright targets
    quads, _, _ = quad_samples
    kw = dict(steps=1, seed=0, batch=4, lr=1e-3, threads=1, resume=False, synthetic=None)
    with pytest.raises(ValueError, match="mixed-fraction"):
        train_quadnets.train("recognet", quads, tmp_path / "o", tmp_path / "w", mixed=0.1, **kw)
    with pytest.raises(ValueError, match="mixed-fraction"):
        train_quadnets.train("rejector", quads, tmp_path / "o", tmp_path / "w", mixed=1.0, **kw)
    with pytest.raises(ValueError, match="leave no positives"):
        train_quadnets.train("rejector", quads, tmp_path / "o", tmp_path / "w", mixed=0.5, substituted=0.5, **kw)
    with pytest.raises(ValueError, match="substituted-fraction"):
        train_quadnets.train("recognet", quads, tmp_path / "o", tmp_path / "w", substituted=0.1, **kw)
    info = train_quadnets.train("rejector", quads, tmp_path / "o", tmp_path / "w", mixed=0.3, substituted=0.2, **kw)
    assert info["data"]["mixed_fraction"] == 0.3 and info["data"]["substituted_fraction"] == 0.2


def test_recognet_ensemble_is_the_geometric_mean_of_its_members(quad_samples, tmp_path):
    quads, _, _ = quad_samples
    members = []
    for seed in (0, 1, 2):
        d = tmp_path / f"m{seed}"
        train_quadnets.train(
            "recognet", quads, d, tmp_path / f"w{seed}", steps=3, seed=seed, batch=8, lr=3e-3, threads=2,
            resume=False, synthetic=None, augment=False,
        )  # fmt: skip
        members.append(d / "recognet.pt")
    out = tmp_path / "ens"
    info = train_quadnets.ensemble(members[:2], quads, out)
    m = quadnets.load(out / "recognet.pt", quadnets.RECOGNET_FORMAT, info["sha256"])
    a, b = (quadnets.load(p, quadnets.RECOGNET_FORMAT) for p in members[:2])
    x = torch.rand(6, 1, 104, 104)
    with torch.no_grad():
        got = torch.softmax(m(x), 2)
        g = torch.sqrt(torch.softmax(a(x), 2) * torch.softmax(b(x), 2))
    torch.testing.assert_close(got, g / g.sum(2, keepdim=True), atol=1e-5, rtol=1e-4)
    assert tuple(got.shape) == (6, 2, 25)
    assert info["ensemble"] and len(info["members"]) == 2 and "val" in info["metrics"]
    assert info["parameters"] == 2 * info["members"][0]["parameters"]
    card = train_quadnets.model_card(out)
    assert "an ensemble of 2 RecogNets" in card and "### member 2" in card and info["sha256"] in card
    # An ensemble as a member weighs as many members as it has: the flat ensemble of the three.
    info3 = train_quadnets.ensemble([out / "recognet.pt", members[2]], quads, tmp_path / "ens3")
    m3 = quadnets.load(tmp_path / "ens3" / "recognet.pt", quadnets.RECOGNET_FORMAT, info3["sha256"])
    c = quadnets.load(members[2], quadnets.RECOGNET_FORMAT)
    with torch.no_grad():
        got3 = torch.softmax(m3(x), 2)
        g3 = (torch.softmax(a(x), 2) * torch.softmax(b(x), 2) * torch.softmax(c(x), 2)) ** (1 / 3)
    torch.testing.assert_close(got3, g3 / g3.sum(2, keepdim=True), atol=1e-5, rtol=1e-4)
    assert len(info3["members"]) == 3 and [p["weight"] for p in info3["parts"]] == [2, 1]
    card3 = train_quadnets.model_card(tmp_path / "ens3")
    assert "an ensemble of 3 RecogNets" in card3 and f"`{info['sha256']}` (weight 2)" in card3
    # a member needs its training record; weights are positive, one per member
    (tmp_path / "m1" / "recognet.json").unlink()
    with pytest.raises(FileNotFoundError, match="training record"):
        train_quadnets.ensemble(members, None, tmp_path / "bad")
    assert not (tmp_path / "bad").exists()
    with pytest.raises(ValueError, match="at least two"):
        quadnets.RecogEnsemble([a])
    with pytest.raises(ValueError, match="one positive weight"):
        quadnets.RecogEnsemble([a, b], [1.0, 0.0])


def test_distillation_loss_is_zero_only_at_the_teachers_distribution():
    g = torch.Generator().manual_seed(0)
    t = torch.randn(5, 2, 25, generator=g) * 3
    for temp in (1.0, 2.0, 4.0):
        assert float(train_quadnets.distillation_loss(t, t, temp)) == pytest.approx(0.0, abs=1e-5)
        # logits shifted per head give the same softmax: still zero
        assert float(train_quadnets.distillation_loss(t + torch.randn(5, 2, 1, generator=g), t, temp)) < 1e-4
    s = torch.randn(5, 2, 25, generator=g, requires_grad=True)
    loss = train_quadnets.distillation_loss(s, t, 2.0)
    assert float(loss) > 0.1
    loss.backward()
    # one small step against the gradient lowers it
    with torch.no_grad():
        assert float(train_quadnets.distillation_loss(s - 0.05 * s.grad, t, 2.0)) < float(loss)
    # ... and equals T² · mean over samples of the per-head KL divergences, summed over the two heads
    kl = torch.nn.functional.kl_div(
        torch.log_softmax(s.detach() / 2, 2), torch.log_softmax(t / 2, 2), log_target=True, reduction="none"
    ).sum(2)
    assert float(loss) == pytest.approx(float(kl.sum(1).mean() * 4), rel=1e-5)


def test_recognet_distils_a_teacher_and_records_it(quad_samples, tmp_path):
    """A student trained with --teacher moves towards the teacher's reads: after a few steps its outputs are
    closer to the teacher's than those of the same network trained on the labels alone."""
    quads, _, _ = quad_samples
    tdir = tmp_path / "teacher"
    train_quadnets.train(
        "recognet", quads, tdir, tmp_path / "wt", steps=60, seed=3, batch=16, lr=3e-3, threads=2,
        resume=False, synthetic=None, augment=False,
    )  # fmt: skip
    teacher = quadnets.load(tdir / "recognet.pt", quadnets.RECOGNET_FORMAT)
    runs = {}
    for w in (0.0, 1.0):
        d = tmp_path / f"student{w}"
        runs[w] = train_quadnets.train(
            "recognet", quads, d, tmp_path / f"ws{w}", steps=40, seed=0, batch=16, lr=3e-3, threads=2,
            resume=False, synthetic=None, augment=False, teacher=tdir / "recognet.pt", distill=w, temperature=2.0,
        )  # fmt: skip
        runs[w]["model"] = quadnets.load(d / "recognet.pt", quadnets.RECOGNET_FORMAT, runs[w]["sha256"])
    pix, _ = train_quadnets.upright(train_quadnets.load_split(quads, "val"))
    x = torch.from_numpy(pix[:64].astype(np.float32) / 255)[:, None]
    with torch.no_grad():
        t = teacher(x)
        gap = {w: float(train_quadnets.distillation_loss(r["model"](x), t, 1.0)) for w, r in runs.items()}
    assert gap[1.0] < 0.7 * gap[0.0], gap
    rec = runs[1.0]["distillation"]
    assert rec["weight"] == 1.0 and rec["temperature"] == 2.0 and rec["file"] == str(tdir / "recognet.pt")
    assert rec["sha256"] == json.loads((tdir / "recognet.json").read_text())["sha256"]
    assert "distilled from a RecogNet" in train_quadnets.model_card(tmp_path / "student1.0")
    # the teacher is checked before anything is trained or written
    (tdir / "recognet.pt").write_bytes((tdir / "recognet.pt").read_bytes() + b"x")
    with pytest.raises(ValueError, match="SHA-256"):
        train_quadnets.train(
            "recognet", quads, tmp_path / "bad", tmp_path / "wb", steps=2, seed=0, batch=8, lr=3e-3, threads=2,
            resume=False, synthetic=None, teacher=tdir / "recognet.pt",
        )  # fmt: skip
    with pytest.raises(ValueError, match="distils a RecogNet"):
        train_quadnets.train(
            "rejector", quads, tmp_path / "bad", tmp_path / "wb", steps=2, seed=0, batch=8, lr=3e-3, threads=2,
            resume=False, synthetic=None, teacher=tdir / "recognet.pt",
        )  # fmt: skip
    assert not (tmp_path / "bad").exists() and not (tmp_path / "wb").exists()


def test_recognet_fine_tunes_from_a_checkpoint_and_records_it(quad_samples, tmp_path):
    """--init starts from an earlier run's checkpoint: the fine-tuning's first loss is near the earlier run's
    last, well below a fresh network's under the same settings; the record and the model card name the
    checkpoint; files that are no RecogNet checkpoint are refused before anything is written."""
    quads, _, _ = quad_samples
    kw = dict(seed=3, batch=16, lr=3e-3, threads=2, resume=False, synthetic=None, augment=False)
    first = train_quadnets.train("recognet", quads, tmp_path / "a", tmp_path / "wa", steps=80, **kw)
    ckpt = tmp_path / "wa" / "recognet-last.pt"
    tuned = train_quadnets.train(
        "recognet", quads, tmp_path / "b", tmp_path / "wb", steps=20, **(kw | {"lr": 1e-4}), init=ckpt
    )
    fresh = train_quadnets.train("recognet", quads, tmp_path / "c", tmp_path / "wc", steps=20, **(kw | {"lr": 1e-4}))
    fell = first["loss_first"] - first["loss_last"]
    assert fell > 0.3, first
    assert tuned["loss_first"] < fresh["loss_first"] - 0.5 * fell, (first, tuned, fresh)
    assert tuned["init"]["file"] == str(ckpt) and tuned["init"]["steps"] == 80
    assert tuned["init"]["sha256"] == hashlib.sha256(ckpt.read_bytes()).hexdigest()
    assert "fine-tuned from the checkpoint" in train_quadnets.model_card(tmp_path / "b")
    bad = tmp_path / "bad"
    with pytest.raises(ValueError, match="no 'model' state dict"):  # an exported (frozen) network
        train_quadnets.train("recognet", quads, bad, bad, steps=2, **kw, init=tmp_path / "a" / "recognet.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="not a training checkpoint"):
        train_quadnets.train("recognet", quads, bad, bad, steps=2, **kw, init=tmp_path / "junk.pt")
    with pytest.raises(ValueError, match="fine-tunes a RecogNet"):
        train_quadnets.train("rejector", quads, bad, bad, steps=2, **kw, init=ckpt)
    rej = train_quadnets.train("rejector", quads, tmp_path / "r", tmp_path / "wr", steps=2, **kw)
    assert rej["net"] == "rejector"
    with pytest.raises(ValueError, match="do not fit a default recognet"):
        train_quadnets.train("recognet", quads, bad, bad, steps=2, **kw, init=tmp_path / "wr" / "rejector-last.pt")
    assert not bad.exists()


def test_load_refuses_wrong_files(tmp_path):
    p = tmp_path / "r.pt"
    sha = quadnets.export_rejector(quadnets.RejectorNet(), p)
    with pytest.raises(ValueError, match="SHA-256"):
        quadnets.load(p, quadnets.REJECTOR_FORMAT, "0" * 64)
    with pytest.raises(ValueError, match="format"):
        quadnets.load(p, quadnets.RECOGNET_FORMAT, sha)
    assert quadnets.load(p, quadnets.REJECTOR_FORMAT, sha) is not None


class _Fixed(torch.nn.Module):
    """Outputs a fixed row per input image, chosen by the image's first pixel value."""

    def __init__(self, table):
        super().__init__()
        self.table = torch.tensor(table, dtype=torch.float32)

    def forward(self, x):
        return self.table[(x[:, 0, 0, 0] * 255).round().long()]


def test_classify_rule():
    n = 6
    pix = np.zeros((n, 4, 104, 104), np.uint8)
    for i in range(n):
        pix[i, :, 0, 0] = i  # row i of the tables below
    # candidate: 0 upright at 2; 1 ambiguous (two orientations high); 2 rejected; 3 upright at 0 but code
    # unsure; 4 upright at 3; 5 just below min_upright
    rej = [[-9, -9, 5, -9], [4, 4, -9, -9], [-9, -9, -9, -9], [5, -9, -9, -9], [-9, -9, -9, 5], [-0.01, -9, -9, -9]]
    rej += [[0, 0, 0, 0]] * (256 - n)
    rec = np.full((256, 2, 25), -10.0, np.float32)
    rec[:, 0, 3] = rec[:, 1, 8] = 10.0  # "4B"
    rec[3, 1, :] = 0.0  # unsure second character
    # the upright image is np.rot90 of orientation 0: its (0, 0) pixel may move; all four corners hold i
    for i in range(n):
        pix[i, :, 0, -1] = pix[i, :, -1, 0] = pix[i, :, -1, -1] = i
    v1 = quadnets.ClassifyOptions(half_turn=False)
    out = quadnets.classify(pix, _Fixed(rej), _Fixed(rec.tolist()), v1)
    assert [(c, o, code) for c, o, code, _ in out] == [(0, 2, "4B"), (4, 3, "4B")]
    assert abs(out[0][3] - 1 / (1 + np.exp(-5)) * (np.exp(10) / (np.exp(10) + 24 * np.exp(-10)))) < 1e-9
    assert quadnets.classify(pix[:0], _Fixed(rej), _Fixed(rec.tolist()), v1) == []


def test_classify_rule_half_turn():
    """RecogNet decides between o* and o* + 2; a confident read both ways is rejected."""
    n = 4
    pix = np.zeros((n, 4, 104, 104), np.uint8)
    for i in range(n):  # corner values TL, TR, BR, BL = i + 64 k: after rot90 by o, pixel (0, 0) = i + 64 o
        pix[i, 0, 0, 0], pix[i, 0, 0, -1], pix[i, 0, -1, -1], pix[i, 0, -1, 0] = i, 64 + i, 128 + i, 192 + i
    rej = np.full((256, 4), -9.0)
    rej[0, 0] = rej[1, 0] = rej[2, 1] = 5  # rejector: 0 upright at 0, 1 at 0, 2 at 1
    rej[3, 0], rej[3, 2] = 5, 4  # 3: upright at 0 and (nearly as sure) at 2
    rec = np.zeros((256, 2, 25))  # unsure everywhere ...
    sure = {0: "4B", 64 * 2 + 1: "7C", 64 * 1 + 2: "AA", 64 * 3 + 2: "MT", 3: "12"}  # ... but these rows
    for row, code in sure.items():
        for h in range(2):
            rec[row, h, quadnets.ALPHABET.index(code[h])] = 20.0
    out = quadnets.classify(pix, _Fixed(rej.tolist()), _Fixed(rec.tolist()))
    # 0 as the rejector says; 1 turned by RecogNet; 2 confident both ways: rejected; 3 read despite the
    # rejector's half-turn doubt (that would reject it without half_turn)
    assert [(c, o, code) for c, o, code, _ in out] == [(0, 0, "4B"), (1, 2, "7C"), (3, 0, "12")]
    v1 = quadnets.classify(pix, _Fixed(rej.tolist()), _Fixed(rec.tolist()), quadnets.ClassifyOptions(half_turn=False))
    assert [(c, o, code) for c, o, code, _ in v1] == [(0, 0, "4B"), (2, 1, "AA")]


# ----------------------------------------------------------------------------- the shipped models


def _config_classify_options():
    """quadnets.ClassifyOptions as configs/cnn.yaml sets the plugin."""
    import dataclasses

    import yaml

    cfg = yaml.safe_load(open(os.path.join(ROOT, "configs", "cnn.yaml")))["quad_classifier"]
    names = {f.name for f in dataclasses.fields(quadnets.ClassifyOptions)}
    return quadnets.ClassifyOptions(**{k: v for k, v in cfg.items() if k in names})


def _shipped(overrides=()):
    if not os.path.isfile(os.path.join(SHIPPED, "rejector.pt")):
        pytest.skip("no shipped quad classifier models")
    import suitcap

    core = suitcap.core()
    try:
        pipe = core.Pipeline(os.path.join(ROOT, "configs", "cnn.yaml"), list(overrides), list(suitcap.plugin_dirs()))
    except RuntimeError as e:  # built without torch
        pytest.skip(f"the cnn plugins are not built: {e}")
    return core, pipe


@pytest.fixture(scope="module")
def heldout_capture(tmp_path_factory):
    """A tiny studio scene no model was trained on: new actor, yoga, held-out glyph styles."""
    from suitcap.studio.studio import generate

    out = tmp_path_factory.mktemp("quads-heldout") / "heldout"
    generate(out, "tiny", 4243, {"motion": "yoga", "styles": "heldout", "keep_cameras": 4}, progress=False)
    return out


def _images(cap):
    import cv2

    c = json.loads((cap / "capture.json").read_text())
    for cam in c["cameras"]:
        for f in c["frames"]:
            grey = cv2.imread(str(cap / "images" / cam / f"{f:06d}.png"), cv2.IMREAD_GRAYSCALE)
            truth = json.loads((cap / "truth" / "images" / cam / f"{f:06d}.json").read_text())
            yield cam, f, grey, truth


@pytest.mark.parametrize("optimize", [True, False])
def test_shipped_models_cpp_equals_python(heldout_capture, optimize):
    """The plugin on real candidates equals quadnets.classify with the shipped files (1e-4), with the graphs
    through optimize_for_inference (the default) and as saved."""
    core, pipe = _shipped([f"quad_classifier.optimize={str(optimize).lower()}"])
    rej = quadnets.load(os.path.join(SHIPPED, "rejector.pt"), quadnets.REJECTOR_FORMAT)
    rec = quadnets.load(os.path.join(SHIPPED, "recognet.pt"), quadnets.RECOGNET_FORMAT)
    n = 0
    for _, _, grey, _ in _images(heldout_capture):
        corners = pipe.detect_corners(grey)
        _, pixels, _ = core.candidate_quads(grey, [c[:2] for c in corners])
        got = pipe.classify_quads(pixels)
        want = quadnets.classify(pixels, rej, rec, _config_classify_options())
        assert [g[:3] for g in got] == [w[:3] for w in want]
        assert all(abs(g[3] - w[3]) < 1e-4 for g, w in zip(got, want, strict=True))
        n += len(got)
    assert n > 50


# Bounds measured on this scene with the shipped models and configs/cnn.yaml (docs/cnn.md, "Labeling by
# topology"); not loosened later. Before the topology labeling: 0.324 labeled (419 / 1292), 0 wrong.
# Session 9 (RecogNet v2, labeling.max_skew 0.25): measured 0.786 (1015 / 1292); the bound rose from 0.75.
# Session 10 (the corner models trained on 64 captures, threshold 0.2, the wider verifier): measured 0.796
# (1029 / 1292), 0 wrong ids; the labeled-fraction bound rose from 0.77. The scorer's wrong count went from 1 to 4
# and its bound from 1 to 4: all four are one suit corner (id 985) labeled with its right id in four images, placed
# 1.51-1.75 px from the truth (1.5 px is the scorer's match radius; twice the truth calls it ambiguous). The
# session-9 wrong label was another corner 2.1 px off at a fold. Over labelbench's 1024 images the same models
# lower the scorer's wrong count from 271 to 251 (docs/cnn.md "Session 10").
# Session 11 (RecogNet on the 64 training captures' squares): measured 0.791 (1022 / 1292), 4 scorer's wrong and
# 0 wrong ids. The bound stays; over labelbench the labeled fraction rose (0.758 -> 0.762) and the
# wrong ids fell (48 -> 41) (docs/cnn.md "Session 11").
# Session 12 (labeling.complete_tolerance 0.08, square completion): measured 0.801 (1035 / 1292), 4 scorer's wrong
# (the same four) and 0 wrong ids; the labeled-fraction bound rose from 0.78.
# Session 13 (labeling.min_symmetry 0; the candidate generator's lone-square fix changes nothing here): measured
# 0.798 (1031 / 1292), the same 4 scorer's wrong and 0 wrong ids. The bound stays; over labelbench the scorer's
# wrong labels fell from 267 to 187 and the wrong ids from 41 to 25 (docs/cnn.md "Session 13").
# Session 14 (RecogNet: an ensemble of session 11's network and one trained on shape-augmented synthetic squares):
# measured 0.805 (1040 / 1292), the same 4 scorer's wrong and 0 wrong ids; the labeled-fraction bound rose from 0.79.
# Session 17 re-rendered the scene with the studio's trilinear texture sampling (docs/studio.md "Texture
# filtering"): 0.820 (1059 / 1292) labeled, 1 scorer's wrong label (mislocated, right id), 0 wrong ids. Before:
# 0.805 (session 14; 0.798 in session 13) and 4 scorer's wrong. The bounds rose from 0.80 to 0.81 and fell from 4
# to 2 wrong labels.
# Session 19 (CornerdetNet at 0.05, the verifier at 0.55 on every corner, configs/cnn.yaml): 0.820 (1059 / 1292), 1
# scorer's wrong, 0 wrong ids, as before (0.822 with the verifier at 0.25, CornerdetNet at 0.2). The bounds stay.
# Session 25 (three RecogNets, labeling.solo_confidence 0.9): 0.824 (1065 / 1292), 0 wrong ids; the bounds stay.
# Session 26 (wider candidate_quads filters in configs/cnn.yaml): 0.834 (1078 / 1292), 0 wrong; the bound rose from
# 0.81 to 0.82.
HELDOUT_MIN_LABELED_FRACTION = 0.82
HELDOUT_MAX_WRONG_IDS = 0  # labels naming a suit corner that is not there: measured 0
HELDOUT_MAX_WRONG_LABELS = 2  # the scorer's count, mislocated ones included


def test_shipped_models_label_a_heldout_scene(heldout_capture):
    """The whole 2D stage (cnn corners, candidates, RejectorNet, RecogNet, labels through the suit's
    topology) on unseen styles, actor and motion: no wrong id, and the labeled fraction of visible
    corners is at least the measured bound."""
    from suitcap.eval import eval_image

    core, pipe = _shipped()
    suit = core.Suit.from_file(str(heldout_capture / "suit.json"))
    vis = labeled = wrong = wrong_ids = 0
    sources = set()
    for _, _, grey, truth in _images(heldout_capture):
        r = pipe.process_image(grey, suit)
        run = {"corners": [[float(x), float(y)] for x, y, _ in r["corners"]]}
        run["labels"] = [[int(ci), int(cid)] for ci, cid in r["labels"]]
        m = eval_image(truth, run)
        vis += m["visible"]
        labeled += m["labeled_ids"]
        wrong += m["labels_wrong"]
        wrong_ids += m["labels_wrong_id"]
        sources |= {q["source"] for q in r["quads"]}
    assert wrong_ids <= HELDOUT_MAX_WRONG_IDS
    assert wrong <= HELDOUT_MAX_WRONG_LABELS
    assert labeled / vis >= HELDOUT_MIN_LABELED_FRACTION, (labeled, vis)
    assert sources == {"read", "confirmed", "inferred"}  # every path of the labeling stage is exercised


# Session 16 (the multi-view label check, configs/cnn.yaml `multiview`): on this 4-camera scene the checked labels
# reach 0.834 (1078 / 1292) against the images' 0.805, with the same 4 scorer's wrong labels and 0 wrong ids.
# Session 17 (trilinear studio renders; `overrule`): 0.859 (1110 / 1292) against 0.820, 1 scorer's wrong, 0 wrong
# ids; the bound rose from 0.83 to 0.85. Session 19 (CornerdetNet at 0.05, the verifier at 0.55 on every corner):
# 0.859 (1110 / 1292), 1 scorer's wrong, 0 wrong ids, as before. Session 22 (`min_neighbours` 1, `read_across`):
# 0.870 (1124 / 1292), 1 scorer's wrong, 0 wrong ids; the bound rose from 0.85 to 0.86. Session 25 (three RecogNets,
# labeling.solo_confidence 0.9): 0.872 (1126 / 1292), 0 wrong ids, no wrong 3D point; the bound stays. Session 26
# (wider candidate_quads filters): 0.882 (1139 / 1292), 0 wrong, 321 points, none wrong; the bound rose to 0.87.
HELDOUT_MIN_MULTIVIEW_FRACTION = 0.87
# Session 22 (`read_across`): on this 4-camera scene the squares read across cameras label only corners that the
# check labels anyway (1110 / 1292 with and without it at `min_neighbours` 2, 1 scorer's wrong, 0 wrong ids);
# labelbench's 16 cameras gain 0.8 points (docs/cnn.md "Reading across cameras"). The bound: no loss.
HELDOUT_MIN_READ_ACROSS_GAIN = 0
# Session 31 (`complete_rounds` 3, `complete_tolerance` 0.08 on top of configs/cnn.yaml): on this 4-camera scene
# square completion in 3D adds 4 points and labels 2 more visible corners (1139 -> 1141 of 1292, 0 wrong, 321 -> 325
# points, none wrong); labelbench's 16 cameras gain more (docs/cnn.md "Session 31"). The bound: one corner more.
HELDOUT_MIN_COMPLETION_GAIN = 1


def _run_heldout(cap, run, overrides):
    """The whole pipeline (configs/cnn.yaml with `overrides`) on the held-out scene into `run`: the scorer's
    result and the frame results."""
    import suitcap
    from suitcap import eval as ev

    core, _ = _shipped()
    images = str(cap / "images" / "{camera}" / "{frame}.png")
    core.run_capture(
        os.path.join(ROOT, "configs", "cnn.yaml"), str(cap / "rig"), str(cap / "suit.json"), images, str(run),
        overrides, list(suitcap.plugin_dirs()), False, True, True,
    )  # fmt: skip
    frames = [json.loads(p.read_text()) for p in sorted((run / "frames").glob("*.json"))]
    return ev.evaluate(cap, run, c3d=None), frames


def test_multiview_check_labels_more_of_a_heldout_capture(heldout_capture, tmp_path):
    """The whole pipeline (suitcap-run's code, configs/cnn.yaml) on the held-out scene: the frames' checked labels
    name more visible corners than the images' own labels, still with no wrong id, and the 3D points stay right."""
    run = tmp_path / "run"
    r, frames = _run_heldout(heldout_capture, run, [])
    summary = json.loads((run / "summary.json").read_text())
    assert summary["counts"]["multiview_added"] > 0
    assert set(frames[0]["multiview"]) >= {"added", "dropped_rejected", "dropped_far", "dropped_occluded"}
    per_image, mv = r["labels"], r["labels_multiview"]
    assert per_image["wrong_id"] <= HELDOUT_MAX_WRONG_IDS and mv["wrong_id"] <= HELDOUT_MAX_WRONG_IDS
    assert mv["wrong"] <= HELDOUT_MAX_WRONG_LABELS
    assert mv["labeled_fraction"] >= HELDOUT_MIN_MULTIVIEW_FRACTION, mv
    assert mv["labeled_fraction"] >= per_image["labeled_fraction"] + 0.02, (mv, per_image)
    assert r["points3d"]["wrong"] == 0 and r["points3d"]["points"] > 200


def test_reading_across_cameras_labels_more_of_a_heldout_capture(heldout_capture, tmp_path):
    """configs/cnn.yaml's `multiview.read_across` on the held-out scene: squares read unsure in one camera and read
    the same on the same square in another, confirmed by the frame's points, label at least the visible corners of
    the same run without it (on 4 cameras nothing more; labelbench's 16 gain), with no wrong id and no wrong 3D
    point; the path runs, and the image results keep the unsure squares."""
    results = {}
    for flag in ("false", "true"):
        # read_unread (on in configs/cnn.yaml since session 25) needs read_across
        overrides = [f"multiview.read_across={flag}", "temporal.enabled=false"]
        overrides += ["multiview.read_unread=false"] if flag == "false" else []
        results[flag], frames = _run_heldout(heldout_capture, tmp_path / f"run-{flag}", overrides)
        read = [sum(f["multiview"][k] for f in frames) for k in ("read_codes", "read_labels")]
        assert (min(read) > 0) == (flag == "true"), read
    image = json.loads(next((tmp_path / "run-true" / "images").glob("*/*.json")).read_text())
    assert image["unsure_quads"] and {"code", "corners", "confidence"} <= set(image["unsure_quads"][0])
    off, on = results["false"]["labels_multiview"], results["true"]["labels_multiview"]
    assert on["wrong_id"] <= HELDOUT_MAX_WRONG_IDS and on["wrong"] <= HELDOUT_MAX_WRONG_LABELS, on
    assert on["labeled_ids"] >= off["labeled_ids"] + HELDOUT_MIN_READ_ACROSS_GAIN, (on, off)
    assert results["true"]["points3d"]["wrong"] == 0
    assert results["true"]["points3d"]["points"] >= results["false"]["points3d"]["points"]


def test_square_completion_in_3d_labels_more_of_a_heldout_capture(heldout_capture, tmp_path):
    """Square completion in 3D (`multiview.complete_rounds` 3, `complete_tolerance` 0.08; session 31) on top of
    configs/cnn.yaml on the held-out scene: squares with three triangulated corners give their fourth a point from
    two or more cameras, and the frames' checked labels name more visible corners than the same run without it,
    with no wrong id and no wrong 3D point."""
    results, completed = {}, {}
    for rounds in ("0", "3"):
        # off in configs/cnn.yaml: on labelbench +0.21 points, the same wrong ids, but 2.2 % of the added labels wrong
        overrides = [
            "temporal.enabled=false",
            f"multiview.complete_rounds={rounds}",
            "multiview.complete_tolerance=0.08",
        ]
        results[rounds], frames = _run_heldout(heldout_capture, tmp_path / f"run-{rounds}", overrides)
        completed[rounds] = [sum(f["multiview"][k] for f in frames) for k in ("completed_points", "completed_labels")]
    assert completed["0"] == [0, 0] and min(completed["3"]) > 0, completed
    off, on = results["0"]["labels_multiview"], results["3"]["labels_multiview"]
    assert on["wrong_id"] <= HELDOUT_MAX_WRONG_IDS and on["wrong"] <= HELDOUT_MAX_WRONG_LABELS, on
    assert on["labeled_ids"] >= off["labeled_ids"] + HELDOUT_MIN_COMPLETION_GAIN, (on, off)
    assert results["3"]["points3d"]["wrong"] == 0
    assert results["3"]["points3d"]["points"] > results["0"]["points3d"]["points"]


def test_temporal_propagation_carries_labels_between_the_frames_of_a_heldout_capture(heldout_capture, tmp_path):
    """configs/cnn.yaml's temporal stage on the held-out scene (two frames, each the other's source): the
    temporal results name at least the corners the frames' checked labels name, with no wrong id and no wrong 3D
    point, and a second run gives the same labels and points (each frame reads its neighbours' frame results,
    never their temporal ones)."""
    import suitcap
    from suitcap import eval as ev

    core, _ = _shipped()
    cap = heldout_capture
    images = str(cap / "images" / "{camera}" / "{frame}.png")
    runs = []
    for k in range(2):
        run = tmp_path / f"run{k}"
        core.run_capture(
            os.path.join(ROOT, "configs", "cnn.yaml"), str(cap / "rig"), str(cap / "suit.json"), images, str(run),
            [], list(suitcap.plugin_dirs()), False, True, True,
        )  # fmt: skip
        runs.append(run)
    summary = json.loads((runs[0] / "summary.json").read_text())
    assert summary["outputs"]["temporal"] == "temporal/{frame:06d}.json"
    assert summary["counts"]["temporal_labels"] >= summary["counts"]["multiview_labels"]
    frames = sorted(p.name for p in (runs[0] / "frames").glob("*.json"))
    assert sorted(p.name for p in (runs[0] / "temporal").glob("*.json")) == frames == ["000000.json", "000001.json"]
    for name, sources in zip(frames, ([1], [0]), strict=True):
        t = json.loads((runs[0] / "temporal" / name).read_text())
        assert t["format"] == "suitcap.temporal-result" and t["temporal"]["sources"] == sources
        assert set(t["temporal"]) >= {
            "predicted",
            "proposed",
            "points_added",
            "labels_added",
            "check_added",
            "seen_added",
        }
        again = json.loads((runs[1] / "temporal" / name).read_text())
        assert again["labels"] == t["labels"] and again["points"] == t["points"]
    r = ev.evaluate(cap, runs[0], c3d=None)
    mv, tl = r["labels_multiview"], r["labels_temporal"]
    assert tl["wrong_id"] <= HELDOUT_MAX_WRONG_IDS and tl["wrong"] <= HELDOUT_MAX_WRONG_LABELS, tl
    # session 21: 1116 of 1292 visible corners against the checked labels' 1110, 0 wrong ids, 1 scorer's wrong;
    # session 22 (`min_neighbours` 1): 1131 against 1124
    assert tl["labeled_ids"] >= mv["labeled_ids"] + 3, (tl, mv)
    assert r["points3d_temporal"]["wrong"] == 0
    assert r["points3d_temporal"]["points"] >= r["points3d"]["points"]


def test_losses_account_for_every_visible_corner(heldout_capture):
    """suitcap.cnn.losses puts each visible corner in exactly one class, and its labeled class is the
    scorer's labeled fraction."""
    from suitcap.cnn import losses
    from suitcap.eval import eval_image

    _shipped()
    res = losses.run(os.path.join(ROOT, "configs", "cnn.yaml"), [heldout_capture], every=1, progress=False)
    assert sum(res["counts"].values()) == res["visible"] > 200
    core, pipe = _shipped()
    suit = core.Suit.from_file(str(heldout_capture / "suit.json"))
    labeled = 0
    for _, _, grey, truth in _images(heldout_capture):
        r = pipe.process_image(grey, suit)
        run = {"corners": [[float(x), float(y)] for x, y, _ in r["corners"]]}
        run["labels"] = [[int(ci), int(cid)] for ci, cid in r["labels"]]
        labeled += eval_image(truth, run)["labeled_ids"]
    assert res["counts"]["labeled"] == labeled
    assert res["counts"]["not_detected"] < 0.05 * res["visible"]


def test_candidate_labels_follow_the_config_options(heldout_capture):
    """compare and losses label the candidates of their config's candidate_quads options; candidates made
    with other options than the labeling's are an error, not silently mislabeled."""
    from suitcap import compare

    core, pipe = _shipped()
    loose = [("min_contrast", "0"), ("check_corners", "false")]
    for image in _images(heldout_capture):  # an image where the looser options make more candidates
        _, _, grey, truth = image
        corners = np.array(pipe.detect_corners(grey), np.float64).reshape(-1, 3)
        xy = [tuple(c[:2]) for c in corners]
        _, px_loose, _ = core.candidate_quads(grey, xy, loose)
        _, px_default, _ = core.candidate_quads(grey, xy)
        if len(px_loose) > len(px_default):
            break
    else:
        pytest.fail("the looser candidate_quads options made no more candidates in any image")
    labels, codes = compare.label_candidates(grey, truth, corners, px_loose, loose)
    assert len(labels) == len(codes) == len(px_loose) and (labels >= 0).any()
    with pytest.raises(compare.CompareError, match="candidate_quads options"):
        compare.label_candidates(grey, truth, corners, px_loose)


def test_annotated_images_give_the_same_quad_samples(train_capture, tmp_path):
    """The human-annotation path (suitcap.annotation files) feeds quaddata like the studio truth does."""
    from suitcap.cnn import annotations

    files = annotations.export_studio(train_capture, tmp_path / "ann")
    assert len(files) == 2
    from_ann = quaddata.generate(None, tmp_path / "q", progress=False, annotations={"train": [str(tmp_path / "ann")]})
    z = np.load(tmp_path / "q" / "quads-train.npz")
    assert len(json.loads(str(z["meta"]))["annotations"]) == 2
    cnt = from_ann["train"]
    assert cnt["positive"] > 20 and cnt["negative"] > 0
    # the same images through the studio path: the same candidates, the same labels
    import cv2
    import suitcap

    pipe = suitcap.core().Pipeline(os.path.join(ROOT, "configs", "cnn.yaml"), [], list(suitcap.plugin_dirs()))
    # generate makes its candidates with the config's candidate_quads options, and records them
    from suitcap import compare

    options = compare.config_candidate_options(os.path.join(ROOT, "configs", "cnn.yaml"))
    assert options and json.loads(str(z["meta"]))["candidate_quads"] == dict(options)
    want = {"candidates": 0, "positive": 0, "negative": 0, "ignored": 0}
    cap = json.loads((train_capture / "capture.json").read_text())
    for cam in cap["cameras"]:
        grey = cv2.imread(str(train_capture / "images" / cam / "000000.png"), cv2.IMREAD_GRAYSCALE)
        truth = json.loads((train_capture / "truth" / "images" / cam / "000000.json").read_text())
        corners = np.array(pipe.detect_corners(grey), np.float64).reshape(-1, 3)
        n = quaddata.image_samples(grey, truth, corners, np.random.default_rng(0), quaddata._Sink(), cam, options)
        for k in want:
            want[k] += n[k]
    # an annotation lists only the clean (visible) code squares: a candidate on an ambiguous square is a
    # negative there, 'ignored' in the studio truth
    assert cnt["candidates"] == want["candidates"] and cnt["positive"] == want["positive"]
    assert cnt["negative"] + cnt["ignored"] == want["negative"] + want["ignored"]
