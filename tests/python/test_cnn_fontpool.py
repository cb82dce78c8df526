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
def user_styles():
    """font_pool registers process-wide user styles: restore the registry so later studio renders are unchanged."""
    saved = dict(glyphs._USER)
    yield
    glyphs._USER.clear()
    glyphs._USER.update(saved)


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
