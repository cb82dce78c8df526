"""suitcap.cnn.adapt: the shipped RecogNet ensemble rebuilt as trainable members (exactly), a few fine-tuning steps on
squares of one style end in a loadable reader that differs from the base and is reused on a rerun, and bad suits,
styles and model files fail with the file and field named and nothing written."""

import json
import os

import numpy as np
import pytest
import torch
from suitcap.cnn import adapt, quaddata, quadnets

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..")
SHIPPED = os.path.join(ROOT, "models", "quadnets", "recognet.pt")


pytestmark = pytest.mark.usefixtures("torch_two_threads")


def _squares(n, style="rufscript", seed=3):
    pix, codes = quaddata.synthetic_codes(n, seed=seed, styles=[style], progress=False)
    return pix, codes


def test_the_shipped_ensemble_rebuilds_exactly():
    members, model = adapt.rebuild(SHIPPED)
    assert len(members) == 3 and isinstance(model, quadnets.RecogEnsemble)
    frozen = quadnets.load(SHIPPED, quadnets.RECOGNET_FORMAT)
    pix, codes = _squares(64)
    x = torch.from_numpy(pix.astype(np.float32) / 255.0)[:, None]
    with torch.no_grad():
        a = torch.log_softmax(frozen(x), 2)
        b = torch.log_softmax(model(x), 2)
    assert float((a - b).abs().max()) < 1e-4
    # the members are trainable RecogNets (gradients reach every weight)
    members[0].train()
    members[0](x[:4]).sum().backward()
    assert all(p.grad is not None for p in members[0].parameters())


def test_a_few_steps_adapt_and_a_rerun_reuses_the_members(tmp_path, capfd):
    out, work = tmp_path / "out", tmp_path / "work"
    kw = dict(n=48, steps=3, batch=8, workers=1, threads=2)
    info = adapt.adapt(["rufscript"], out, work, SHIPPED, **kw)
    m = quadnets.load(out / "recognet.pt", quadnets.RECOGNET_FORMAT, info["sha256"])
    rec = json.loads((out / "recognet.json").read_text())
    assert rec["sha256"] == info["sha256"] and rec["styles"] == ["rufscript"] and rec["members"] == 3
    assert all(loss is not None and np.isfinite(loss["last"]) for loss in rec["losses"])
    assert "rufscript" in (out / "MODEL_CARD.md").read_text()
    pix, _ = _squares(16, seed=9)
    x = torch.from_numpy(pix.astype(np.float32) / 255.0)[:, None]
    base = quadnets.load(SHIPPED, quadnets.RECOGNET_FORMAT)
    with torch.no_grad():
        assert float((torch.log_softmax(m(x), 2) - torch.log_softmax(base(x), 2)).abs().max()) > 1e-4
    capfd.readouterr()
    info2 = adapt.adapt(["rufscript"], tmp_path / "out2", work, SHIPPED, **kw)
    assert capfd.readouterr().err.count("reusing") == 3
    # the same weights (the file's bytes differ: TorchScript names classes by a per-process counter)
    m2 = quadnets.load(tmp_path / "out2" / "recognet.pt", quadnets.RECOGNET_FORMAT, info2["sha256"])
    with torch.no_grad():
        assert torch.equal(m2(x), m(x))


def test_suit_styles_and_their_errors(tmp_path):
    good = tmp_path / "suit.json"
    good.write_text(json.dumps({"codes": [{"code": "AB", "style": "rufscript"}, {"code": "CD", "style": "breip"},
                                          {"code": "EF", "style": "rufscript"}]}))  # fmt: skip
    assert adapt.suit_styles(good) == ["rufscript", "breip"]
    cases = {
        "nostyle.json": (json.dumps({"codes": [{"code": "AB"}]}), "codes[0]"),
        "nocodes.json": (json.dumps({"name": "x"}), "'codes'"),
        "broken.json": ('{"codes": [', "cannot read"),
        "badstyle.json": (json.dumps({"codes": [{"code": "AB", "style": 3}]}), "codes[0].style"),
    }
    for name, (text, field) in cases.items():
        p = tmp_path / name
        p.write_text(text)
        with pytest.raises(adapt.AdaptError) as e:
            adapt.suit_styles(p)
        assert name in str(e.value) and field in str(e.value)
    with pytest.raises(adapt.AdaptError, match="no-such-style"):
        adapt.check_styles(["rufscript", "no-such-style"])


def test_the_command_fails_cleanly_on_bad_input(tmp_path, capsys):
    out = tmp_path / "out"
    assert adapt.main(["--style", "no-such-style", "--out", str(out)]) == 2
    assert "no-such-style" in capsys.readouterr().err
    notmodel = tmp_path / "bad.pt"
    notmodel.write_bytes(b"not a model")
    assert adapt.main(["--style", "rufscript", "--recognet", str(notmodel), "--out", str(out)]) == 2
    assert "bad.pt" in capsys.readouterr().err
    assert adapt.main(["--style", "rufscript", "--recognet", SHIPPED, "--recognet-sha256", "0" * 64,
                       "--out", str(out)]) == 2  # fmt: skip
    assert "SHA-256" in capsys.readouterr().err
    assert not out.exists()
