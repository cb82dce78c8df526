"""The `cnn` quad classifier plugin (plugins/cnn_quads) against the decision rule written out here in numpy
(steps 1-4 of docs/cnn.md) and against suitcap.cnn.quadnets.classify, with hand-weighted TorchScript models whose
every decision is known in advance, and with the real RejectorNet / RecogNet architectures at random weights."""

import json
import os

import numpy as np
import pytest
import torch
from torch import nn

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..")
CONFIG = os.path.join(ROOT, "configs", "classic-shitomasi.yaml")
ALPHABET = "1234567ABCDEFGJKLMPQRTUVY"
S = 104
META = {"version": 1, "size": 104, "inner": 64, "margin": 20}

try:
    from suitcap.cnn import quadnets
except ImportError:  # the reference module is not there yet: the test's own export
    quadnets = None


# ----------------------------------------------------------------------------- hand-weighted models
# RejectorNet: evidence for orientation o = the mean grey m of the 16x16 corner patch that orientation o puts at the
# top-left (orientation 0: TL, 1: TR, 2: BR, 3: BL of image (i, 0)), logit = 40 (m - 0.5).
# RecogNet: head h reads the mean m_h of a 24x24 patch of the inner square (h = 0 left, 1 right), logit of class a =
# -8 (24 m_h - a)^2: grey byte round(255 c / 24) reads as character c with probability > 0.99.


class FourLogitRejector(nn.Module):
    """suitcap.cnn.quadnets' signature: image (i, 0) -> [N, 4] logits, one per orientation."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        a = x[:, 0, 0:16, 0:16].mean(dim=[1, 2])
        b = x[:, 0, 0:16, 88:104].mean(dim=[1, 2])
        c = x[:, 0, 88:104, 88:104].mean(dim=[1, 2])
        d = x[:, 0, 88:104, 0:16].mean(dim=[1, 2])
        return (torch.stack([a, b, c, d], 1) - 0.5) * 40.0


class PerImageRejector(nn.Module):
    """The per-image signature: every image (i, o) -> one logit, [N]."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return (x[:, 0, 0:16, 0:16].mean(dim=[1, 2]) - 0.5) * 40.0


class RegionRecognet(nn.Module):
    def forward(self, x: torch.Tensor) -> torch.Tensor:
        m0 = x[:, 0, 40:64, 24:48].mean(dim=[1, 2])
        m1 = x[:, 0, 40:64, 56:80].mean(dim=[1, 2])
        m = torch.stack([m0, m1], 1) * 24.0
        g = torch.arange(25, dtype=torch.float32)
        return -8.0 * (m.unsqueeze(2) - g) ** 2


def export(model: nn.Module, path, fmt: str) -> str:
    """Through quadnets' exporter when there is one, else the same steps (script, freeze, suitcap.json)."""
    if quadnets is not None:
        return (quadnets.export_rejector if fmt == "suitcap.rejector" else quadnets.export_recognet)(model, path)
    meta = {"format": fmt, **META}
    if fmt == "suitcap.recognet":
        meta["alphabet"] = ALPHABET
    frozen = torch.jit.freeze(torch.jit.script(model.eval()))
    torch.jit.save(frozen, str(path), _extra_files={"suitcap.json": json.dumps(meta)})
    return ""


def code_byte(c: int) -> int:
    return int(round(255 * c / 24))


# (upright orientation, TL/TR/BR/BL patch grey of the upright image, the two code patches' grey) -> expected result
DESIGNS = [
    (0, (255, 0, 0, 0), code_byte(0), code_byte(7), "1A"),
    (1, (255, 0, 0, 0), code_byte(24), code_byte(3), "Y4"),
    (2, (255, 255, 0, 0), code_byte(1), code_byte(2), None),  # two upright orientations
    (3, (100, 0, 0, 0), code_byte(1), code_byte(2), None),  # weak: p ~ 0.013 < min_upright
    (3, (230, 0, 0, 0), code_byte(10), code_byte(11), "DE"),
    (0, (0, 0, 0, 0), code_byte(5), code_byte(5), None),  # nothing upright
    (1, (255, 0, 0, 0), code_byte(5), code_byte(5) + 5, None),  # second character between '6' and '7'
    (2, (255, 0, 120, 0), code_byte(17), code_byte(21), "MT"),  # other orientation p ~ 0.23 < max_other
    (3, (255, 0, 0, 0), code_byte(5) + 5, code_byte(20), None),  # first character unsure
]


def designed_batch(designs, rng):
    """(N, 4, 104, 104) uint8 as candidate_quads lays it out: orientation o = np.rot90(orientation 0, o)."""
    out = np.empty((len(designs), 4, S, S), np.uint8)
    for i, (up, corners, c0, c1, _) in enumerate(designs):
        img = rng.integers(0, 256, (S, S), dtype=np.uint8)
        for (r, c), g in zip(((0, 0), (0, 88), (88, 88), (88, 0)), corners, strict=True):
            img[r : r + 16, c : c + 16] = g
        img[40:64, 24:48] = c0
        img[40:64, 56:80] = c1
        r0 = np.rot90(img, -up)  # orientation `up` is the designed upright image
        for o in range(4):
            out[i, o] = np.rot90(r0, o)
    return out


# ----------------------------------------------------------------------------- the rule, written out again


def reference(
    pixels,
    rejector,
    recognet,
    min_upright=0.5,
    max_other=0.5,
    min_code_confidence=0.9,
    half_turn=False,
    max_flipped=0.5,
    report_unread=False,
):
    """Steps 1-5 in numpy (the networks in torch); either RejectorNet signature ([N, 4] or [N] logits)."""
    n = len(pixels)
    if n == 0:
        return []
    x = torch.from_numpy(pixels.astype(np.float32) / np.float32(255))
    with torch.inference_mode():
        out = rejector(x[:, 0:1])
        if out.dim() == 1:  # per image: all 4N images
            out = rejector(x.reshape(4 * n, 1, S, S)).reshape(n, 4)
    p = 1.0 / (1.0 + np.exp(-out.numpy().astype(np.float64)))
    accepted = []
    for i in range(n):
        best = int(np.argmax(p[i]))  # first index on ties
        second = max(p[i, o] for o in range(4) if o != best and not (half_turn and o == (best + 2) % 4))
        if p[i, best] >= min_upright and second < max_other:
            accepted.append((i, best))
    if not accepted:
        return []

    def read(orients):
        with torch.inference_mode():
            up = torch.stack([x[i, o] for i, o in orients])[:, None]
            logits = recognet(up).numpy().astype(np.float64)
        e = np.exp(logits - logits.max(axis=2, keepdims=True))
        prob = e / e.sum(axis=2, keepdims=True)
        out = []
        for k in range(len(orients)):
            c = prob[k].argmax(axis=1)
            out.append((ALPHABET[c[0]] + ALPHABET[c[1]], min(prob[k, 0, c[0]], prob[k, 1, c[1]])))
        return out

    reads = read(accepted)
    turned = read([(i, (o + 2) % 4) for i, o in accepted]) if half_turn else None
    results = []
    for k, (i, o) in enumerate(accepted):
        code, conf = reads[k]
        o_out = o
        if half_turn:
            flipped = turned[k][1]
            if turned[k][1] > conf:
                flipped, (code, conf), o_out = conf, turned[k], (o + 2) % 4
            if not flipped < max_flipped:
                if report_unread:
                    results.append((i, o, "", float(p[i, o])))
                continue
        if conf >= min_code_confidence:
            results.append((i, o_out, code, float(p[i, o] * conf)))
        elif report_unread:
            results.append((i, o, "", float(p[i, o])))
    return results


def assert_same(got, want):
    assert [r[:3] for r in got] == [r[:3] for r in want]
    np.testing.assert_allclose([r[3] for r in got], [r[3] for r in want], atol=1e-4)


# ----------------------------------------------------------------------------- the plugin


def _plugin_dirs():
    """Plugin folders holding the built `cnn` quad classifier: $SUITCAP_CNN_PLUGIN_DIR, the installed ones, the
    dev builds."""
    import suitcap

    dirs = list(suitcap.plugin_dirs())
    dirs += [os.path.join(ROOT, "build", b, "lib", "suitcap", "plugins") for b in ("py", "cnnq-dev", "cnn-dev")]
    if os.environ.get("SUITCAP_CNN_PLUGIN_DIR"):
        dirs.insert(0, os.environ["SUITCAP_CNN_PLUGIN_DIR"])
    return [d for d in dirs if os.path.isfile(os.path.join(d, "suitcap_cnn_quads.suitcap-plugin.json"))]


@pytest.fixture(scope="module")
def core():
    import suitcap

    try:
        c = suitcap.core()
    except ImportError:
        pytest.skip("suitcap._core is not built")
    if not _plugin_dirs():
        pytest.skip("the cnn quad classifier is not built (it needs the torch wheel at build time)")
    return c


def pipeline(core, rejector, recognet, **options):
    import suitcap

    over = [
        "quad_classifier.plugin=cnn",
        f"quad_classifier.rejector_model={rejector}",
        f"quad_classifier.recognet_model={recognet}",
    ] + [f"quad_classifier.{k}={str(v).lower()}" for k, v in ({"half_turn": False} | options).items()]
    return core.Pipeline(CONFIG, over, _plugin_dirs()[:1] + list(suitcap.plugin_dirs()))


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    d = tmp_path_factory.mktemp("quadnets")
    export(FourLogitRejector(), d / "rejector4.pt", "suitcap.rejector")
    export(PerImageRejector(), d / "rejector1.pt", "suitcap.rejector")
    export(RegionRecognet(), d / "recognet.pt", "suitcap.recognet")
    return d


@pytest.mark.parametrize("rejector", ["rejector4.pt", "rejector1.pt"])
def test_designed_decisions(core, models, rejector):
    rng = np.random.default_rng(5)
    designs = DESIGNS * 3
    px = designed_batch(designs, rng)
    want = [(i, d[0], d[4]) for i, d in enumerate(designs) if d[4] is not None]
    assert 0 < len(want) < len(designs)
    rej, rec = torch.jit.load(str(models / rejector)), torch.jit.load(str(models / "recognet.pt"))
    ref = reference(px, rej, rec)
    assert [r[:3] for r in ref] == want  # the design holds
    got = pipeline(core, models / rejector, models / "recognet.pt", batch=5).classify_quads(px)
    assert_same(got, ref)
    assert all(0.99 < r[3] <= 1.0 for r in got)
    if quadnets is not None and rejector == "rejector4.pt":
        assert_same(got, quadnets.classify(px, rej, rec, quadnets.ClassifyOptions(half_turn=False)))


def test_thresholds_match_the_reference(core, models):
    rng = np.random.default_rng(6)
    px = designed_batch(DESIGNS, rng)
    rej, rec = torch.jit.load(str(models / "rejector4.pt")), torch.jit.load(str(models / "recognet.pt"))
    for opts in (
        {"max_other": 0.1},
        {"min_upright": 0.0, "min_code_confidence": 0.0},
        {"min_upright": 0.99, "max_other": 1.0, "min_code_confidence": 0.5},
        {"min_code_confidence": 0.95, "report_unread": True},
        {"min_code_confidence": 0.95, "report_unread": True, "half_turn": True, "max_flipped": 0.3},
    ):
        got = pipeline(core, models / "rejector4.pt", models / "recognet.pt", **opts).classify_quads(px)
        assert_same(got, reference(px, rej, rec, **opts))
        if opts.get("report_unread"):  # the valid squares whose read failed come back with an empty code
            unread = [r for r in got if r[2] == ""]
            assert unread
            want = quadnets.classify(px, rej, rec, quadnets.ClassifyOptions(**({"half_turn": False} | opts)))
            assert_same(got, want)


def test_empty_batch(core, models):
    pipe = pipeline(core, models / "rejector4.pt", models / "recognet.pt")
    assert pipe.classify_quads(np.zeros((0, 4, S, S), np.uint8)) == []


def test_errors_name_the_file_and_field(core, models, tmp_path):
    with pytest.raises(RuntimeError, match="rejector_model '.*ghost.pt': file not found"):
        pipeline(core, tmp_path / "ghost.pt", models / "recognet.pt")
    with pytest.raises(RuntimeError, match="recognet_model '.*rejector4.pt': suitcap.json field 'format'"):
        pipeline(core, models / "rejector4.pt", models / "rejector4.pt")
    with pytest.raises(RuntimeError, match="'min_upright': must be in"):
        pipeline(core, models / "rejector4.pt", models / "recognet.pt", min_upright=2)


@pytest.mark.skipif(quadnets is None, reason="suitcap.cnn.quadnets is not there yet")
def test_real_architectures_random_weights_match_quadnets(core, tmp_path):
    """RejectorNet / RecogNet as suitcap.cnn.quadnets defines them, random weights and batch-norm statistics:
    with the thresholds open every candidate reaches RecogNet, so every code path and float is compared."""
    torch.manual_seed(0)
    nets = {"rejector": quadnets.RejectorNet(), "recognet": quadnets.RecogNet()}
    for net in nets.values():  # default init gives near-constant outputs; make them depend on the image
        for prm in net.parameters():
            prm.data.normal_(0, 0.3)
        for m in net.modules():
            if isinstance(m, nn.BatchNorm2d):
                m.running_mean.normal_(0, 0.2)
                m.running_var.uniform_(0.5, 2)
    quadnets.export_rejector(nets["rejector"], tmp_path / "rej.pt")
    quadnets.export_recognet(nets["recognet"], tmp_path / "rec.pt")
    rej, rec = torch.jit.load(str(tmp_path / "rej.pt")), torch.jit.load(str(tmp_path / "rec.pt"))
    rng = np.random.default_rng(7)
    # blocky random images (8x8 px blocks) plus noise: structure the convolutions respond to
    blocks = rng.integers(0, 256, (40, 13, 13)).repeat(8, axis=1).repeat(8, axis=2)
    r0 = np.clip(blocks + rng.normal(0, 10, blocks.shape), 0, 255).astype(np.uint8)
    px = np.stack([np.stack([np.rot90(r, o) for o in range(4)]) for r in r0])
    for half_turn in (False, True):
        opts = {"min_upright": 0.0, "max_other": 1.0, "min_code_confidence": 0.0, "half_turn": half_turn}
        opts |= {"max_flipped": 1.0}
        got = pipeline(core, tmp_path / "rej.pt", tmp_path / "rec.pt", batch=16, **opts).classify_quads(px)
        want = quadnets.classify(px, rej, rec, quadnets.ClassifyOptions(batch=16, **opts))
        assert len(got) == len(want) == 40
        assert_same(got, want)
        assert_same(got, reference(px, rej, rec, **opts))
        if half_turn:  # random weights: some reads are surer half-turned
            assert any(
                g[1] != w[1] for g, w in zip(got, reference(px, rej, rec, **(opts | {"half_turn": False})), strict=True)
            )
    # Not a constant network: codes and confidences vary (orientations do not at random weights; the designed
    # models above cover them).
    assert len({r[2] for r in got}) > 3 and np.ptp([r[3] for r in got]) > 0.1
