"""The synthetic squares' font pool (suitcap.cnn.quaddata.font_pool, `quaddata synthetic --font-pool`): which
fonts of a folder become training styles, and that the seeded squares do not depend on the number of workers."""

import os
import shutil

import numpy as np
import pytest
from suitcap.cnn import quaddata
from suitcap.studio import glyphs

DEJAVU = "/usr/share/fonts/truetype/dejavu"
URW = "/usr/share/fonts/opentype/urw-base35"


@pytest.fixture
def font_dir(tmp_path):
    want = {
        "sans/DejaVuSans.ttf": f"{DEJAVU}/DejaVuSans.ttf",
        "serif/DejaVuSerif-Bold.ttf": f"{DEJAVU}/DejaVuSerif-Bold.ttf",
        # the held-out style urw-gothic-demi's family, in another weight: left out
        "urw/URWGothic-Book.otf": f"{URW}/URWGothic-Book.otf",
        # symbols, not letters: left out by POOL_EXCLUDE
        "urw/StandardSymbolsPS.otf": f"{URW}/StandardSymbolsPS.otf",
    }
    missing = [s for s in want.values() if not os.path.isfile(s)]
    if missing:
        pytest.skip(f"fonts not installed (scripts/setup installs them): {missing}")
    for dst, src in want.items():
        (tmp_path / dst).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(src, tmp_path / dst)
    (tmp_path / "sans" / "Broken.ttf").write_bytes(b"not a font at all")  # unusable: skipped, no crash
    return tmp_path


def test_font_pool_keeps_usable_fonts_and_leaves_out_heldout_families(font_dir, user_styles):
    names = quaddata.font_pool([font_dir], progress=False)
    assert names == ["pool-dejavusans", "pool-dejavuserif-bold"]
    for n in names:
        s = glyphs.get_style(n)
        assert s.split == "train" and s.kind == "ttf" and str(font_dir) in s.source
    assert "URWGothic" in quaddata._heldout_families() and "Rufscript" in quaddata._heldout_families()


def test_synthetic_squares_are_the_same_for_any_number_of_workers(font_dir, user_styles, monkeypatch):
    pool = quaddata.font_pool([font_dir], progress=False)
    monkeypatch.setattr(quaddata, "SYNTHETIC_CHUNK", 4)
    kw = dict(pool=pool, pool_fraction=0.5, pool_dirs=[str(font_dir)], progress=False)
    p1, c1 = quaddata.synthetic_codes(10, 3, **kw)
    p2, c2 = quaddata.synthetic_codes(10, 3, workers=2, **kw)
    np.testing.assert_array_equal(p1, p2)
    np.testing.assert_array_equal(c1, c2)
    assert p1.shape == (10, quaddata.SIZE, quaddata.SIZE) and c1.min() >= 0 and c1.max() < len(quaddata.ALPHABET)
    p3, _ = quaddata.synthetic_codes(10, 4, **kw)
    assert np.abs(p3.astype(int) - p1).mean() > 5  # another seed, other squares


def test_shape_augmentation_widens_every_style_and_stays_valid():
    for name in glyphs.list_styles("train"):
        s = glyphs.get_style(name)
        a = quaddata.shape_augmented(s)  # GlyphStyle checks its own ranges on construction
        assert a.name == s.name and a.source == s.source and a.split == s.split
        assert a.stroke[0] <= s.stroke[0] or s.kind == "hershey"
        assert a.stroke[1] >= s.stroke[1] and a.wobble >= s.wobble and a.jitter >= s.jitter
        assert a.slant_deg[0] <= s.slant_deg[0] and a.slant_deg[1] >= s.slant_deg[1]
        assert a.kind != "hershey" or a.stroke[0] > 0  # a stroke font needs a pen


def test_shape_augmented_squares_are_seeded_and_differ_from_plain_ones():
    p1, c1 = quaddata.synthetic_codes(6, 5, progress=False, shape_aug=True)
    p2, c2 = quaddata.synthetic_codes(6, 5, progress=False, shape_aug=True)
    np.testing.assert_array_equal(p1, p2)
    np.testing.assert_array_equal(c1, c2)
    p0, _ = quaddata.synthetic_codes(6, 5, progress=False)
    assert np.abs(p0.astype(int) - p1).mean() > 3
    # the code square stays lighter than its black edge neighbours
    inner = p1[:, 30:74, 30:74].mean(axis=(1, 2))
    edge = p1[:, 40:64, 2:10].mean(axis=(1, 2))
    assert (inner > edge + 40).all()
    k = quaddata._motion_kernel(3.4, 0.7)
    assert k.shape[0] % 2 == 1 and abs(k.sum() - 1) < 1e-5 and (k >= 0).all()
