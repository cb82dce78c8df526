"""CornerdetNet (suitcap.cnn): FCN = per-crop evaluation, TorchScript round trip, the shipped model's
accuracy on a freshly rendered held-out scene, and clear errors for bad model files."""

import json
import os

import numpy as np
import pytest
import torch
import yaml
from suitcap.cnn import cornerdet as cd
from suitcap.cnn import data

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..")
SHIPPED = os.path.join(ROOT, "models", "cornerdet", "cornerdet.pt")


@pytest.fixture(scope="module", autouse=True)
def _threads():
    old = torch.get_num_threads()
    torch.set_num_threads(2)
    yield
    torch.set_num_threads(old)


@pytest.fixture(scope="module")
def heldout_capture(tmp_path_factory):
    """A tiny studio scene no model was trained on: new actor seed, yoga, held-out glyph styles."""
    from suitcap.studio.studio import generate

    out = tmp_path_factory.mktemp("cnn") / "heldout"
    generate(out, "tiny", 4242, {"motion": "yoga", "styles": "heldout"}, progress=False)
    return out


def test_fcn_equals_per_crop_evaluation():
    torch.manual_seed(0)
    m = cd.CornerdetNet().eval()
    for p in m.parameters():  # untrained BN statistics would hide nothing, but make it non-trivial
        p.data.normal_(0, 0.5)
    img = torch.rand(1, 1, 8 * 5 + 12, 8 * 7 + 12)
    with torch.no_grad():
        lg, of = m(img)
        crops = torch.stack([img[0, :, 8 * i : 8 * i + 20, 8 * j : 8 * j + 20] for i in range(5) for j in range(7)])
        lg2, of2 = m(crops)
    assert lg.shape == (1, 1, 5, 7) and of.shape == (1, 2, 5, 7)
    assert lg2.shape == (35, 1, 1, 1)
    # float rounding only: the two evaluations sum the same products in other orders
    assert torch.allclose(lg.flatten(), lg2.flatten(), atol=1e-5)
    assert torch.allclose(of.permute(0, 2, 3, 1).reshape(-1, 2), of2[:, :, 0, 0], atol=1e-6)


def test_train_split_takes_the_first_n_training_captures():
    assert data.train_split(data.DEFAULT_TRAIN_CAPTURES) == data.DEFAULT_SPLITS["train"]
    s = data.train_split(6)
    assert [seed for seed, _, _ in s] == list(range(1001, 1007))
    assert [m for _, m, _ in s] == list(data.TRAIN_MOTIONS) + list(data.TRAIN_MOTIONS[:2])
    assert {st for _, _, st in s} == {"train"}
    for bad in (0, -3, 1000):
        with pytest.raises(ValueError, match="training captures"):
            data.train_split(bad)
    with pytest.raises(SystemExit):  # the CLI reports it as a usage error
        data.main(["generate", "--out", "/nonexistent", "--train", "0"])


def test_val_split_keeps_the_first_two_and_adds_new_actors():
    assert data.val_split(data.DEFAULT_VAL_CAPTURES) == data.DEFAULT_SPLITS["val"]
    assert data.val_split(1) == data.DEFAULT_SPLITS["val"][:1]
    s = data.val_split(10)
    assert s[:2] == data.DEFAULT_SPLITS["val"] and [seed for seed, _, _ in s] == list(range(2001, 2011))
    assert {m for _, m, _ in s} == set(data.TRAIN_MOTIONS) and {st for _, _, st in s} == {"train"}
    test = {seed for seed, _, _ in data.DEFAULT_SPLITS["test"]} | {seed for seed, _, _ in data.train_split(999)}
    assert not test & {seed for seed, _, _ in s}
    for bad in (0, 1000):
        with pytest.raises(ValueError, match="validation captures"):
            data.val_split(bad)
    with pytest.raises(SystemExit):
        data.main(["generate", "--out", "/nonexistent", "--val", "0"])


def test_cell_targets_follow_the_pixel_centre_convention():
    # cell (0, 0) holds x, y in [5.5, 13.5) of the patch (6 px margin, pixel centres)
    lab, msk, off = data.cell_targets(np.array([[5.5, 13.4], [21.5, 5.5]]), np.array([[9.0, 29.0]]), 3, 3)
    assert lab[0, 0] == 1 and lab[0, 2] == 1 and lab.sum() == 2
    np.testing.assert_allclose(off[:, 0, 0], [0.0, 7.9 / 8], atol=1e-6)
    assert msk[2, 0] == 0 and msk.sum() == 8


def test_torchscript_export_round_trip(tmp_path):
    torch.manual_seed(1)
    m = cd.CornerdetNet().eval()
    sha = cd.export(m, tmp_path / "m.pt")
    loaded = cd.load(tmp_path / "m.pt", sha256=sha)
    assert loaded.sha256 == sha and loaded.meta["format"] == "suitcap.cornerdet" and loaded.meta["cell"] == 8
    x = torch.rand(2, 1, 36, 44)
    with torch.no_grad():
        a, b = m(x), loaded(x)
    assert b[0].shape == (2, 1, 3, 4) and b[1].shape == (2, 2, 3, 4)
    assert torch.allclose(a[0], b[0], atol=1e-5) and torch.allclose(a[1], b[1], atol=1e-6)


def test_bad_model_files_give_clear_errors(tmp_path):
    with pytest.raises(cd.ModelError, match="not found"):
        cd.load(tmp_path / "missing.pt")
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a model at all")
    with pytest.raises(cd.ModelError, match="not a TorchScript model"):
        cd.load(junk)
    good = tmp_path / "good.pt"
    cd.export(cd.CornerdetNet().eval(), good)
    with pytest.raises(cd.ModelError, match="does not match the pinned"):
        cd.load(good, sha256="0" * 64)
    plain = tmp_path / "plain.pt"  # a TorchScript model without the suitcap.json signature
    torch.jit.save(torch.jit.script(cd.CornerdetNet().eval()), str(plain))
    with pytest.raises(cd.ModelError, match="signature"):
        cd.load(plain)
    wrong = tmp_path / "wrong.pt"  # right metadata, wrong outputs
    torch.jit.save(
        torch.jit.script(torch.nn.Conv2d(1, 3, 20, 8)),
        str(wrong),
        _extra_files={"suitcap.json": json.dumps(cd.signature())},
    )
    with pytest.raises(cd.ModelError, match="outputs"):
        cd.load(wrong)


def test_shipped_model_is_pinned():
    meta = json.load(open(os.path.join(ROOT, "models", "cornerdet", "model.json")))
    assert cd.sha256_file(SHIPPED) == meta["sha256"]
    assert os.path.getsize(SHIPPED) < 1 << 20


def test_prefilter_costs_nothing_and_tiles_equal_the_full_fcn(heldout_capture):
    model = cd.load(SHIPPED)
    img = data.read_grey(heldout_capture / "images" / "cam01" / "000000.png")
    full = cd.detect(model, img, cd.DetectOptions(min_contrast=0))
    tiled = cd.detect(model, img, cd.DetectOptions(min_contrast=cd.PREFILTER_CONTRAST))
    assert len(full) == len(tiled) and len(full) > 50
    np.testing.assert_allclose(full, tiled, atol=1e-4)


def test_shipped_model_on_heldout_studio_scene(heldout_capture):
    from suitcap.cnn.train_cornerdet import score

    model = cd.load(SHIPPED)
    m = score(model, data.load_capture(heldout_capture))
    # Measured with the shipped model (session 10; seed 4242, yoga, held-out styles, 3 cameras x 2 frames, 766
    # visible corners): recall 0.997, precision 0.678 (0.691 without FPs on X-junctions the truth omits),
    # localisation mean 0.097 px, p99 0.809 px. Bounds sit a little below: a retrained model or another torch build
    # may move single detections (each corner is 0.13 % of recall here). The session-7 model gave recall 0.983,
    # precision 0.551, mean 0.118, p99 0.650 px: this one trades this scene's p99 (its 8th-largest error) for
    # recall and the mean, so the p99 bound went from 0.8 to 0.85 px while the others were raised (on the 72 test
    # images its p99 is lower: 0.934 against 0.950 px; docs/cnn.md).
    # Session 17, the studio's trilinear texture sampling (the same model, the scene re-rendered without the
    # anisotropic filter's offsets, docs/studio.md "Texture filtering"): recall 0.9974, precision 0.698 (0.711),
    # localisation mean 0.100 px, p99 0.500 px. The precision and p99 bounds rose to 0.66 / 0.70 and 0.6 px.
    # Session 18, the seam junctions in the truth's ignore_xy (docs/studio.md "Ignore junctions"; the same images):
    # precision 0.710 (0.721); the bounds rose to 0.68 / 0.71.
    assert m["visible"] > 500
    assert m["recall"] >= 0.99, m
    assert m["precision"] >= 0.68, m
    assert m["precision_xj"] >= 0.71, m
    assert m["loc_err_px"]["mean"] <= 0.12, m
    assert m["loc_err_px"]["p99"] <= 0.6, m


def _cnn_plugin_dirs():
    """Plugin folders holding the built `cnn` plugin: the installed ones, the dev build, $SUITCAP_CNN_PLUGIN_DIR."""
    import suitcap

    dirs = list(suitcap.plugin_dirs())
    dirs += [os.path.join(ROOT, "build", b, "lib", "suitcap", "plugins") for b in ("py", "cnn-dev")]
    if os.environ.get("SUITCAP_CNN_PLUGIN_DIR"):
        dirs.insert(0, os.environ["SUITCAP_CNN_PLUGIN_DIR"])
    return [d for d in dirs if os.path.isfile(os.path.join(d, "suitcap_cnn.suitcap-plugin.json"))]


VERIFIER = os.path.join(ROOT, "models", "cornerdet", "cornerverify.pt")


def _core_and_cnn_plugin_dirs():
    """(suitcap's core module, the folders holding the built `cnn` plugin); skips when either is not built."""
    import suitcap

    try:
        core = suitcap.core()
    except ImportError:
        pytest.skip("suitcap._core is not built")
    dirs = _cnn_plugin_dirs()
    if not dirs:
        pytest.skip("the cnn plugin is not built (it needs the torch wheel at build time)")
    return core, dirs


@pytest.mark.parametrize("verify,optimize", [(False, True), (True, True), (True, False)])
def test_cpp_plugin_matches_python(heldout_capture, verify, optimize):
    """The libtorch plugin `cnn` and suitcap.cnn.cornerdet.detect agree to 1e-4 px on a studio image, without and
    with the shipped verifier, with the graphs through optimize_for_inference (the default) and as saved."""
    import suitcap
    from suitcap.cnn import verifier as vf

    core, dirs = _core_and_cnn_plugin_dirs()
    meta = json.load(open(os.path.join(ROOT, "models", "cornerdet", "model.json")))
    vmeta = json.load(open(os.path.join(ROOT, "models", "cornerdet", "cornerverify.json")))
    cfg = os.path.join(ROOT, "configs", "cnn.yaml")
    thr = vmeta["threshold"] if verify else 0.0
    block = yaml.safe_load(open(cfg))["corner_detector"]
    below, cthr = block["verify_below"], block["threshold"]
    over = [
        f"corner_detector.model={os.path.abspath(SHIPPED)}",
        f"corner_detector.sha256={meta['sha256']}",
        f"corner_detector.verify_threshold={thr!r}",
        f"corner_detector.verifier_model={os.path.abspath(VERIFIER)}",
        f"corner_detector.verifier_sha256={vmeta['sha256']}",
        f"corner_detector.optimize={str(optimize).lower()}",
    ]
    pipe = core.Pipeline(cfg, over, dirs[:1] + list(suitcap.plugin_dirs()))
    model = cd.load(SHIPPED)
    ver = vf.load(VERIFIER, vmeta["sha256"])
    for cam in ("cam00", "cam01"):
        path = heldout_capture / "images" / cam / "000000.png"
        img8 = __import__("cv2").imread(str(path), 0)
        cpp = np.array(pipe.detect_corners(img8), np.float64).reshape(-1, 3)
        py = cd.detect(model, img8, cd.DetectOptions(threshold=cthr, verify_threshold=thr, verify_below=below), ver)
        assert len(cpp) == len(py) > 50
        np.testing.assert_allclose(cpp[:, :2], py[:, :2], atol=1e-4)
        np.testing.assert_allclose(cpp[:, 2], py[:, 2], atol=1e-4)


@pytest.mark.parametrize("context", [False, True])
def test_cpp_plugin_runs_either_verifier_size_as_python(heldout_capture, tmp_path, context):
    """A 32×32 and a 64×64 (context) verifier, exported here with random weights: the plugin pads the frame for the
    patch its signature names and keeps the same corners as cornerdet.detect (threshold: the median logit)."""
    import cv2
    import suitcap
    from suitcap.cnn import verifier as vf

    torch.manual_seed(5)
    net = vf.CornerVerifyNet((8, 12, 16), 16, context=(8, 8, 8) if context else None).eval()
    path = tmp_path / "v.pt"
    sha = vf.export(net, path)
    ver = vf.load(path, sha)
    model = cd.load(SHIPPED)
    img8 = cv2.imread(str(heldout_capture / "images" / "cam00" / "000000.png"), 0)
    raw = cd.detect(model, img8, cd.DetectOptions(threshold=0.2))
    lg = vf.logits(ver, img8, raw[:, :2])
    thr = float(1 / (1 + np.exp(-np.median(lg))))
    py = cd.detect(model, img8, cd.DetectOptions(threshold=0.2, verify_threshold=thr, verify_below=1.0), ver)
    assert len(raw) // 3 < len(py) < len(raw)
    core, dirs = _core_and_cnn_plugin_dirs()
    meta = json.load(open(os.path.join(ROOT, "models", "cornerdet", "model.json")))
    over = [
        f"corner_detector.model={os.path.abspath(SHIPPED)}",
        f"corner_detector.sha256={meta['sha256']}",
        f"corner_detector.verify_threshold={thr!r}",
        f"corner_detector.verifier_model={path}",
        f"corner_detector.verifier_sha256={sha}",
        "corner_detector.verify_below=1.0",
        "corner_detector.threshold=0.2",
    ]
    pipe = core.Pipeline(os.path.join(ROOT, "configs", "cnn.yaml"), over, dirs[:1] + list(suitcap.plugin_dirs()))
    cpp = np.array(pipe.detect_corners(img8), np.float64).reshape(-1, 3)
    assert len(cpp) == len(py)
    np.testing.assert_allclose(cpp, py, atol=1e-4)


def test_cpp_plugin_verifier_errors(tmp_path):
    """Bad verifier options and files: errors naming the option and the file."""
    import suitcap

    core, dirs = _core_and_cnn_plugin_dirs()
    cfg = os.path.join(ROOT, "configs", "cnn.yaml")
    pdirs = dirs[:1] + list(suitcap.plugin_dirs())
    with pytest.raises(Exception, match="verify_threshold"):
        core.Pipeline(cfg, ["corner_detector.verify_threshold=1.5"], pdirs)
    missing = str(tmp_path / "nope.pt")
    with pytest.raises(Exception, match="verifier_model '.*nope.pt': file not found"):
        core.Pipeline(cfg, [f"corner_detector.verifier_model={missing}", "corner_detector.verifier_sha256="], pdirs)
    with pytest.raises(Exception, match="does not match the pinned"):
        pinned = [f"corner_detector.verifier_model={VERIFIER}", "corner_detector.verifier_sha256=" + "0" * 64]
        core.Pipeline(cfg, pinned, pdirs)
    with pytest.raises(Exception, match="expected suitcap.cornerverify"):  # a CornerdetNet given as the verifier
        core.Pipeline(cfg, [f"corner_detector.verifier_model={SHIPPED}", "corner_detector.verifier_sha256="], pdirs)


def test_shipped_verifier_on_heldout_studio_scene(heldout_capture):
    """The shipped CornerVerifyNet at its threshold removes false positives at a small cost in recall."""
    from suitcap.cnn import verifier as vf
    from suitcap.cnn.train_cornerdet import score

    vmeta = json.load(open(os.path.join(ROOT, "models", "cornerdet", "cornerverify.json")))
    model, ver = cd.load(SHIPPED), vf.load(VERIFIER, vmeta["sha256"])
    samples = data.load_capture(heldout_capture)
    off = score(model, samples)
    choice = vmeta["threshold_choice"]
    opt = cd.DetectOptions(
        threshold=choice["detector_threshold"], verify_threshold=vmeta["threshold"], verify_below=choice["verify_below"]
    )
    on = score(model, samples, opt, ver)
    print(
        f"recall {off['recall']:.4f} -> {on['recall']:.4f}, precision {off['precision']:.4f} -> {on['precision']:.4f}"
    )
    # Measured (session 10; seed 4242, 766 visible corners): recall 0.9974 -> 0.9974, precision 0.6779 -> 0.8894
    # (session 7's models: 0.9830 -> 0.9830, 0.7500 -> 0.8606). Bounds a little looser: another torch build may move
    # single detections (one corner is 0.13 % of recall here). Session 17 (trilinear studio renders): 0.9974 ->
    # 0.9974, 0.6977 -> 0.9063; the bound rose from 0.86 to 0.88. Session 18 (the seam junctions in ignore_xy,
    # docs/studio.md "Ignore junctions"): 0.9974 -> 0.9974, 0.7100 -> 0.9205 (66 false positives); the bound is 0.90.
    # Session 19 (CornerdetNet at 0.05 and the verifier at 0.55 on every corner, chosen on ten val captures:
    # docs/cnn.md "Session 19"): 0.9974 -> 0.9948 (2 of the 766 corners), 0.7100 -> 0.9832 (13 false positives);
    # the precision bound rose from 0.90 to 0.97 (0.9420 with the verifier at 0.25, CornerdetNet at 0.2).
    assert on["recall"] >= off["recall"] - 0.003, (off, on)
    assert on["precision"] >= off["precision"] + 0.15, (off, on)
    assert on["precision"] >= 0.97, on
    assert on["loc_err_px"]["p99"] <= off["loc_err_px"]["p99"] + 0.05, (off, on)


def test_verifier_sweep_agrees_with_the_scorer(heldout_capture, tmp_path):
    """`verifier sweep`: its verifier-off row is score()'s table, and the verifier rows only ever drop detections."""
    from suitcap.cnn import verifier as vf
    from suitcap.cnn.train_cornerdet import score

    for name in ("val-4242", "test-4242"):  # the one held-out scene as both splits
        (tmp_path / name).symlink_to(heldout_capture, target_is_directory=True)
    rows = vf.sweep(tmp_path, SHIPPED, VERIFIER, thresholds=(0.3,), keeps=(0.99,), progress=False)
    assert [(r["split"], r["keep"]) for r in rows] == [("val", None), ("val", 0.99), ("test", None), ("test", 0.99)]
    off, on = rows[0], rows[1]
    ref = score(cd.load(SHIPPED), data.load_capture(heldout_capture), cd.DetectOptions(threshold=0.3))
    assert (off["tp"], off["fn"], off["fp"]) == (ref["tp"], ref["fn"], ref["fp"])
    assert abs(off["loc_mean"] - ref["loc_err_px"]["mean"]) < 1e-9
    assert on["tp"] <= off["tp"] and on["fp"] < off["fp"], (off, on)
    assert on["tp"] + on["fn"] == off["tp"] + off["fn"]
    assert 0.0 < on["verify_threshold"] < 1.0
    assert rows[2:] == [dict(r, split="test") for r in rows[:2]]  # the same images give the same rows
    assert "| val | 0.3 | 0.990 |" in vf.sweep_table(rows)
    # a fixed verifier threshold: the keep row's own gives its counts; a higher one drops more, a lower one fewer
    t = on["verify_threshold"]
    fixed = vf.sweep(
        tmp_path, SHIPPED, VERIFIER, thresholds=(0.3,), keeps=(), progress=False, verify_thresholds=(t, 0.05, 0.6)
    )
    assert [(r["split"], r["keep"]) for r in fixed] == [("val", None)] * 4 + [("test", None)] * 4
    same, low, high = fixed[1:4]
    assert (same["tp"], same["fn"], same["fp"]) == (on["tp"], on["fn"], on["fp"])
    assert abs(same["verify_threshold"] - t) < 1e-9 and high["verify_threshold"] == pytest.approx(0.6)
    assert low["fp"] >= same["fp"] >= high["fp"] and low["tp"] >= same["tp"] >= high["tp"]
    assert high["fp"] < low["fp"]
    assert "| val | 0.3 | fixed | 0.6000 |" in vf.sweep_table(fixed)
    with pytest.raises(ValueError, match="verify_thresholds"):
        vf.sweep(tmp_path, SHIPPED, VERIFIER, thresholds=(0.3,), keeps=(), progress=False, verify_thresholds=(1.0,))


def test_verifier_threshold_is_chosen_on_visible_recall_and_recorded(heldout_capture, tmp_path):
    """`verifier threshold`: the largest grid threshold within the recall budget (the next one costs more), the
    sweep's numbers at it, and --write records it beside a verifier without touching the network file."""
    import shutil

    from suitcap.cnn import verifier as vf

    for name in ("val-4242", "test-4242"):
        (tmp_path / name).symlink_to(heldout_capture, target_is_directory=True)
    budget = 0.002
    c = vf.choose_threshold(tmp_path, SHIPPED, VERIFIER, budget, threshold=0.3, step=0.1, progress=False)
    off, on = c["rows"]["val"]["off"], c["rows"]["val"]["on"]
    assert on["recall"] >= off["recall"] - budget and on["fp"] < off["fp"], c
    grid = [s["verify_threshold"] for s in c["scanned"]]
    assert grid[: grid.index(c["threshold"]) + 1] == pytest.approx(
        [0.1 * k for k in range(1, len(grid) + 1)][: grid.index(c["threshold"]) + 1]
    )
    assert all(s["recall"] >= off["recall"] - budget for s in c["scanned"] if s["verify_threshold"] <= c["threshold"])
    if c["threshold"] < 0.85:  # the scan stopped at the first threshold over the budget
        assert c["scanned"][-1]["recall"] < off["recall"] - budget, c["scanned"]
    fixed = vf.sweep(
        tmp_path, SHIPPED, VERIFIER, thresholds=(0.3,), keeps=(), progress=False, verify_thresholds=(c["threshold"],)
    )
    assert {k: fixed[1][k] for k in ("tp", "fn", "fp")} == {k: on[k] for k in ("tp", "fn", "fp")}
    assert c["rows"]["test"] == c["rows"]["val"]  # the same images
    assert 0 < c["kept"]["val"]["negatives_removed"] < 1 and c["kept"]["val"]["positives_kept"] > 0.9
    with pytest.raises(ValueError, match="max_recall_loss"):
        vf.choose_threshold(tmp_path, SHIPPED, VERIFIER, -0.1, progress=False)
    with pytest.raises(ValueError, match="detector_thresholds"):
        vf.choose_threshold(tmp_path, SHIPPED, VERIFIER, budget, progress=False, detector_thresholds=(1.5,))

    # CornerdetNet's threshold chosen too: the floor stays CornerdetNet's recall alone at 0.3, and the pair with the
    # highest val precision among those every smaller verifier threshold keeps above it wins
    j = vf.choose_threshold(
        tmp_path, SHIPPED, VERIFIER, budget, threshold=0.3, step=0.1, progress=False, detector_thresholds=(0.15,)
    )
    assert j["detector_thresholds"] == [0.15, 0.3] and j["reference_recall"] == off["recall"]
    ok = []
    for tau in (0.15, 0.3):
        rows = [r for r in j["scanned"] if r["detector_threshold"] == tau]
        for r in rows:
            if r["recall"] < off["recall"] - budget:
                break
            ok.append(r)
    assert ok and max((r["precision"], r["recall"]) for r in ok) == (
        j["rows"]["val"]["on"]["precision"],
        j["rows"]["val"]["on"]["recall"],
    )
    assert (j["detector_threshold"], j["threshold"]) in {(r["detector_threshold"], r["verify_threshold"]) for r in ok}
    assert j["rows"]["val"]["on"]["precision"] >= on["precision"]

    # --write: the JSON keeps the training rule's threshold and gets the new one; the card shows both
    d = tmp_path / "models"
    d.mkdir()
    for n in ("cornerverify.pt", "cornerverify.json"):
        shutil.copy(os.path.join(ROOT, "models", "cornerdet", n), d / n)
    before = json.loads((d / "cornerverify.json").read_text())
    pt = (d / "cornerverify.pt").read_bytes()
    vf.write_threshold(d / "cornerverify.pt", c)
    after = json.loads((d / "cornerverify.json").read_text())
    assert after["threshold"] == c["threshold"] and after["sha256"] == before["sha256"]
    assert after["trained_threshold"] == before.get(
        "trained_threshold", {"threshold": before["threshold"], "rule": before["threshold_rule"]}
    )
    assert (d / "cornerverify.pt").read_bytes() == pt
    card = (d / "MODEL_CARD-cornerverify.md").read_text()
    assert f"threshold {c['threshold']:.4f}" in card and "training rule's threshold" in card
    assert not list(d.glob("*.tmp"))
    vf.write_threshold(d / "cornerverify.pt", c)  # again: the training rule's threshold is not overwritten
    assert json.loads((d / "cornerverify.json").read_text())["trained_threshold"] == after["trained_threshold"]
    (d / "cornerverify.pt").write_bytes(pt[:-1] + bytes([pt[-1] ^ 1]))
    with pytest.raises(ValueError, match="is not the SHA-256"):
        vf.write_threshold(d / "cornerverify.pt", c)


def test_cnn_config_runs_the_verifier_at_its_recorded_threshold():
    """configs/cnn.yaml's verify_threshold is the one models/cornerdet/cornerverify.json records."""
    cfg = yaml.safe_load(open(os.path.join(ROOT, "configs", "cnn.yaml")))["corner_detector"]
    vmeta = json.load(open(os.path.join(ROOT, "models", "cornerdet", "cornerverify.json")))
    assert cfg["verify_threshold"] == vmeta["threshold"]
    assert cfg["verify_below"] == vmeta["threshold_choice"]["verify_below"]
    assert cfg["threshold"] == vmeta["threshold_choice"]["detector_threshold"]
    assert cfg["verifier_sha256"] == vmeta["sha256"]
