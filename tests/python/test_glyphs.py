"""Glyph styles of the synthetic studio: every style draws every symbol, inside the margin, reproducibly."""

import json
import math
import shutil
import subprocess
from dataclasses import replace

import numpy as np
import pytest
from suitcap.studio import glyphs

ALPHABET = glyphs.ALPHABET
DEJAVU = "/usr/share/fonts/truetype/dejavu/DejaVuSans-Bold.ttf"
DEJAVU_SERIF = "/usr/share/fonts/truetype/dejavu/DejaVuSerif.ttf"
SIZE = 64


def _codes():
    """All 25 symbols, each once on the left and once on the right of a code."""
    return [ALPHABET[i] + ALPHABET[(i + 7) % len(ALPHABET)] for i in range(len(ALPHABET))]


@pytest.fixture(autouse=True)
def _no_user_styles_leak():
    before = dict(glyphs._USER)
    yield
    glyphs._USER.clear()
    glyphs._USER.update(before)


def test_alphabet_and_builtin_styles():
    assert ALPHABET == "1234567ABCDEFGJKLMPQRTUVY" and len(set(ALPHABET)) == 25
    names = glyphs.list_styles()
    assert len(names) >= 8, names
    assert len(set(names)) == len(names)
    kinds = {glyphs.get_style(n).kind for n in names}
    assert kinds == ({"ttf", "hershey"} if glyphs._hershey_available() else {"ttf"}), kinds
    held = glyphs.list_styles("heldout")
    train = glyphs.list_styles("train")
    assert held and train and set(held).isdisjoint(train) and set(held) | set(train) == set(names)
    for n in names:
        s = glyphs.get_style(n)
        assert s.name == n and s.split in ("train", "heldout")
        assert s.height[0] <= s.height[1] and s.slant_deg[0] <= s.slant_deg[1]


@pytest.mark.parametrize("name", glyphs.list_styles())
def test_style_draws_every_symbol_inside_margin(name):
    glyphs.validate_style(name)  # font loads, all 25 glyphs present and distinct
    style = glyphs.get_style(name)
    rng = np.random.default_rng(1)
    m = math.ceil(glyphs.EDGE_MARGIN * SIZE)
    band = math.ceil(0.095 * SIZE)
    for code in _codes():
        ink = glyphs.render_code(code, style, SIZE, rng)
        assert ink.shape == (SIZE, SIZE) and ink.dtype == np.float32
        assert 0.0 <= ink.min() and ink.max() <= 1.0
        # both characters are there: ink in the left and in the right half
        assert ink[:, : SIZE // 2].sum() > 8 and ink[:, SIZE // 2 :].sum() > 8, (name, code)
        # nothing within 8% of the edge; the layout itself stays clear of the band up to ~9.5% (no clipping)
        assert ink[:m].max() == 0 and ink[-m:].max() == 0 and ink[:, :m].max() == 0 and ink[:, -m:].max() == 0
        inner = ink[band:-band, band:-band].sum()
        assert ink.sum() - inner <= 1e-3 * inner + 0.5, (name, code)


def test_symbols_are_distinct_glyphs():
    # a clean render of every symbol, per style: no two alike and none empty
    for name in glyphs.list_styles():
        imgs = [glyphs._canonical(glyphs.get_style(name), ch) for ch in ALPHABET]
        assert all(a.sum() > 10 for a in imgs), name
        for i in range(len(imgs)):
            for j in range(i + 1, len(imgs)):
                assert np.abs(imgs[i] - imgs[j]).mean() > 0.01, (name, ALPHABET[i], ALPHABET[j])


def test_deterministic_and_seed_dependent():
    for name in ("dejavu-bold", "marker-hand1"):
        if name not in glyphs.list_styles():
            continue
        a = glyphs.render_code("QR", name, 96, np.random.default_rng(7))
        b = glyphs.render_code("QR", name, 96, np.random.default_rng(7))
        c = glyphs.render_code("QR", name, 96, np.random.default_rng(8))
        assert np.array_equal(a, b)
        assert np.abs(a - c).mean() > 1e-3
    # the rng advances: consecutive codes from one generator differ
    rng = np.random.default_rng(0)
    x, y = (glyphs.render_code("1A", "dejavu-bold", 64, rng) for _ in range(2))
    assert not np.array_equal(x, y)


def test_randomisation_ranges_are_used():
    base = glyphs.get_style("dejavu-bold")
    calm = replace(base, jitter=0.0, rotate_deg=0.0, wobble=0.0, bleed=0.0, slant_deg=(0.0, 0.0), stroke=(0.0, 0.0))
    small = glyphs.render_code("7G", replace(calm, height=(0.2, 0.2)), 96, np.random.default_rng(0))
    big = glyphs.render_code("7G", replace(calm, height=(0.36, 0.36)), 96, np.random.default_rng(0))

    def ink_height(a):
        r = np.nonzero(a.max(axis=1) > 0.5)[0]
        return r.max() - r.min()

    assert ink_height(big) > 1.5 * ink_height(small)
    thick = glyphs.render_code("7G", replace(calm, stroke=(0.02, 0.02)), 96, np.random.default_rng(0))
    assert thick.sum() > 1.2 * glyphs.render_code("7G", calm, 96, np.random.default_rng(0)).sum()


def test_render_code_errors():
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="symbols"):
        glyphs.render_code("1O", "dejavu-bold", 64, rng)
    with pytest.raises(ValueError, match="size_px"):
        glyphs.render_code("1A", "dejavu-bold", 4, rng)


def test_unknown_style_error_lists_available():
    with pytest.raises(ValueError, match="no-such-style") as e:
        glyphs.get_style("no-such-style")
    assert "dejavu-bold" in str(e.value)
    assert isinstance(e.value, KeyError)


def test_missing_builtin_font_is_skipped_and_explained(monkeypatch):
    b = glyphs._BUILTINS["dejavu-bold"]
    fake = glyphs._Builtin(replace(b.style, source="/nonexistent/DejaVuSans-Bold.ttf"), ("/nonexistent/x.ttf",))
    monkeypatch.setitem(glyphs._BUILTINS, "dejavu-bold", fake)
    assert "dejavu-bold" not in glyphs.list_styles()
    with pytest.raises(ValueError, match=r"fonts-dejavu-core") as e:
        glyphs.get_style("dejavu-bold")
    assert "/nonexistent/x.ttf" in str(e.value)


def test_user_style_from_font_file(tmp_path):
    font = tmp_path / "My Suit Font.ttf"
    shutil.copy(DEJAVU_SERIF, font)
    (style,) = glyphs.load_user_styles(font)
    assert style.name == "my-suit-font" and style.kind == "ttf" and style.split == "train"
    assert glyphs.get_style("my-suit-font") == style
    assert "my-suit-font" in glyphs.list_styles("train")
    ink = glyphs.render_code("PQ", "my-suit-font", 64, np.random.default_rng(0))
    assert ink.sum() > 20


def test_user_styles_from_yaml_and_json(tmp_path):
    (tmp_path / "fonts").mkdir()
    shutil.copy(DEJAVU, tmp_path / "fonts" / "suit.ttf")
    y = tmp_path / "styles.yaml"
    y.write_text(
        "styles:\n"
        "  - name: my-print\n"
        "    font: fonts/suit.ttf\n"
        "    split: heldout\n"
        "    height: [0.3, 0.35]\n"
        "    wobble: 0.0\n"
        "  - name: my-marker\n"
        "    kind: hershey\n"
        "    font: futural\n"
        "    like: marker-hand1\n"
        "    stroke: [0.05, 0.06]\n"
    )
    styles = glyphs.load_user_styles(y)
    assert [s.name for s in styles] == ["my-print", "my-marker"]
    p = glyphs.get_style("my-print")
    assert p.split == "heldout" and p.height == (0.3, 0.35) and p.wobble == 0.0
    assert p.source == str((tmp_path / "fonts" / "suit.ttf").resolve())
    m = glyphs.get_style("my-marker")
    assert m.kind == "hershey" and m.stroke == (0.05, 0.06)
    assert m.rotate_deg == glyphs.get_style("marker-hand1").rotate_deg
    assert "my-print" in glyphs.list_styles("heldout")
    for name in ("my-print", "my-marker"):
        assert glyphs.render_code("UV", name, 64, np.random.default_rng(0)).sum() > 20
    j = tmp_path / "styles.json"
    j.write_text(json.dumps([{"name": "my-json", "font": DEJAVU, "rotate_deg": 1}]))
    assert glyphs.load_user_styles(j)[0].rotate_deg == 1


def _err(tmp_path, text, suffix=".yaml"):
    f = tmp_path / ("bad" + suffix)
    f.write_text(text)
    with pytest.raises(ValueError) as e:
        glyphs.load_user_styles(f)
    return str(e.value), f


@pytest.mark.parametrize(
    "text, needles",
    [
        ("styles: [\n  name: x\n", ["not valid YAML"]),
        ("styles:\n  - name: a\n    font: /no/such/font.ttf\n", ["'font'", "/no/such/font.ttf", "not found"]),
        ("styles:\n  - font: " + DEJAVU + "\n", ["missing field 'name'", "styles[0]"]),
        ("styles:\n  - name: a\n", ["missing field 'font'"]),
        ("styles:\n  - name: a\n    font: " + DEJAVU + "\n    heigth: [0.3, 0.4]\n", ["heigth", "unknown field"]),
        ("styles:\n  - name: a\n    font: " + DEJAVU + "\n    height: 0.3\n", ["'height'", "[min, max]"]),
        ("styles:\n  - name: a\n    font: " + DEJAVU + "\n    height: [0.5, 0.3]\n", ["'height'", "min <= max"]),
        ("styles:\n  - name: a\n    font: " + DEJAVU + "\n    split: test\n", ["'split'", "heldout"]),
        ("styles:\n  - name: a\n    font: " + DEJAVU + "\n    kind: bitmap\n", ["'kind'"]),
        ("styles:\n  - name: a\n    kind: hershey\n    font: nosuchhershey\n", ["nosuchhershey", "futural"]),
        ("styles:\n  - name: dejavu-bold\n    font: " + DEJAVU + "\n", ["built-in"]),
        ("styles:\n  - name: a\n    font: " + DEJAVU + "\n    like: nope\n", ["'like'", "nope"]),
        ("fonts: []\n", ["top-level", "fonts"]),
        ("styles: []\n", ["non-empty list"]),
    ],
)
def test_bad_style_files(tmp_path, text, needles):
    msg, f = _err(tmp_path, text)
    assert str(f) in msg
    for n in needles:
        assert n in msg, (n, msg)


def test_bad_files(tmp_path):
    msg, f = _err(tmp_path, "{not json", suffix=".json")
    assert str(f) in msg and "JSON" in msg
    with pytest.raises(ValueError, match="no such file"):
        glyphs.load_user_styles(tmp_path / "missing.otf")
    bogus = tmp_path / "broken.ttf"
    bogus.write_bytes(b"this is not a font")
    with pytest.raises(ValueError, match="broken.ttf"):
        glyphs.load_user_styles(bogus)
    (tmp_path / "x.txt").write_text("hi")
    with pytest.raises(ValueError, match="unsupported"):
        glyphs.load_user_styles(tmp_path / "x.txt")
    # a symbol font (no real Latin capitals) is refused, naming the offending symbols
    sym = "/usr/share/fonts/truetype/lyx/cmex10.ttf"
    if shutil.os.path.exists(sym):
        with pytest.raises(ValueError, match="no glyph for|look the same|no Latin capitals"):
            glyphs.load_user_styles(sym)
    assert "broken" not in glyphs.list_styles()


def test_style_sheet():
    names = glyphs.list_styles()[:3]
    sheet = glyphs.style_sheet(names, size_px=48, seed=0)
    assert sheet.dtype == np.uint8 and sheet.ndim == 2
    assert sheet.shape[0] == 48 * len(names) and sheet.shape[1] >= 25 * 48
    assert np.array_equal(sheet, glyphs.style_sheet(names, size_px=48, seed=0))
    assert (sheet < 128).mean() > 0.02


def test_speed():
    import time

    rng = np.random.default_rng(0)
    for name in ("dejavu-bold", "marker-hand1"):
        glyphs.render_code("1A", name, 128, rng)  # warm the glyph cache
        t = time.perf_counter()
        for _ in range(50):
            glyphs.render_code("1A", name, 128, rng)
        assert (time.perf_counter() - t) / 50 < 0.02, name  # ~1 ms typical; generous for loaded CI machines


@pytest.mark.skipif(shutil.which("tesseract") is None, reason="tesseract CLI not installed")
def test_tesseract_reads_clean_printed_codes(tmp_path):
    """Real OCR: large, unrandomised printed codes (5 rows of 5 squares) read back as the codes drawn."""
    import difflib

    import cv2

    codes = _codes()
    for name in ("liberation-sans-bold", "dejavu-sans", "freeserif-bold"):
        if name not in glyphs.list_styles():
            continue
        s = glyphs.get_style(name)
        clean = replace(s, height=(0.38, 0.38), slant_deg=(0, 0), stroke=(0, 0), jitter=0, rotate_deg=0)
        clean = replace(clean, wobble=0, bleed=0)
        rng = np.random.default_rng(0)
        tiles = [(255 * (1 - glyphs.render_code(c, clean, 96, rng))).astype(np.uint8) for c in codes]
        f = tmp_path / f"{name}.png"
        cv2.imwrite(str(f), np.vstack([np.hstack(tiles[i : i + 5]) for i in range(0, 25, 5)]))
        out = subprocess.run(
            ["tesseract", str(f), "-", "--psm", "6", "-c", "tessedit_char_whitelist=" + ALPHABET],
            capture_output=True,
            text=True,
            timeout=60,
        ).stdout
        got, want = "".join(out.split()), "".join(codes)
        assert difflib.SequenceMatcher(None, got, want).ratio() >= 0.9, (name, got, want)
