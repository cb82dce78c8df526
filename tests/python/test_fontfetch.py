"""The wider font pool's fetcher (suitcap.studio.fontfetch): pinned packages, checked hashes, whole folders, no
second download; and that a fetched WOFF font becomes a pool style. Runs offline: the "registry" is a folder."""

import base64
import hashlib
import io
import os
import tarfile

import numpy as np
import pytest
from fontTools.ttLib import TTFont
from suitcap.cnn import quaddata
from suitcap.studio import fontfetch, glyphs

DEJAVU = "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf"


def _woff(tmp_path):
    if not os.path.isfile(DEJAVU):
        pytest.skip("fonts-dejavu-core not installed (scripts/setup installs it)")
    f = TTFont(DEJAVU)
    f.flavor = "woff"
    buf = io.BytesIO()
    f.save(buf)
    return buf.getvalue()


def _package(fid, files):
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w:gz") as tf:
        for name, data in files.items():
            ti = tarfile.TarInfo(f"package/{name}")
            ti.size = len(data)
            tf.addfile(ti, io.BytesIO(data))
    data = buf.getvalue()
    return data, "sha512-" + base64.b64encode(hashlib.sha512(data).digest()).decode()


@pytest.fixture
def registry(tmp_path):
    """A file:// registry with two families (one with weights 300 / 500 only) and their lock."""
    woff = _woff(tmp_path)
    reg = tmp_path / "registry"
    rows = []
    for fid, weights in (("sansy", (400, 700, 900)), ("lighty", (300, 500))):
        files = {f"files/{fid}-latin-{w}-normal.woff": woff for w in weights}
        files |= {f"files/{fid}-latin-400-italic.woff": woff, f"files/{fid}-cyrillic-400-normal.woff": woff}
        files |= {"LICENSE": b"OFL-1.1", "metadata.json": b"{}"}
        data, integ = _package(fid, files)
        d = reg / "@fontsource" / fid / "-"
        d.mkdir(parents=True)
        (d / f"{fid}-1.0.0.tgz").write_bytes(data)
        rows.append(f"{fid}\t1.0.0\t{integ}\n")
    lock = tmp_path / "lock.tsv"
    lock.write_text(fontfetch.LOCK_HEADER + "".join(rows))
    return f"file://{reg}", lock


def test_fetch_keeps_latin_upright_400_700_and_skips_a_second_time(registry, tmp_path):
    url, lock = registry
    out = tmp_path / "fonts"
    dirs = fontfetch.fetch(out, lock, progress=False, registry=url)
    assert [d.name for d in dirs] == ["sansy", "lighty"]
    assert sorted(p.name for p in (out / "sansy").iterdir()) == [
        ".complete", "LICENSE", "metadata.json", "sansy-latin-400-normal.woff", "sansy-latin-700-normal.woff",
    ]  # fmt: skip
    # the nearest weights where a family has neither 400 nor 700
    assert sorted(p.name for p in (out / "lighty").glob("*.woff")) == [
        "lighty-latin-300-normal.woff", "lighty-latin-500-normal.woff",
    ]  # fmt: skip
    stamp = (out / "sansy" / "sansy-latin-400-normal.woff").stat().st_mtime_ns
    # a second run downloads nothing: with the registry gone it still succeeds
    assert len(fontfetch.fetch(out, lock, progress=False, registry="file:///nonexistent")) == 2
    assert (out / "sansy" / "sansy-latin-400-normal.woff").stat().st_mtime_ns == stamp
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no temporary folder left


def test_fetch_refuses_a_tampered_package_and_writes_nothing(registry, tmp_path):
    url, lock = registry
    rows = lock.read_text().splitlines(keepends=True)
    bad = rows[1].split("\t")
    bad[2] = "sha512-" + base64.b64encode(b"\0" * 64).decode() + "\n"
    lock.write_text("".join([rows[0], "\t".join(bad), rows[2]]))
    out = tmp_path / "fonts"
    with pytest.raises(fontfetch.FontFetchError, match=r"(?s)1 of 2 .*sansy 1\.0\.0: .*SHA-512 does not match"):
        fontfetch.fetch(out, lock, progress=False, registry=url)
    assert sorted(p.name for p in out.iterdir()) == ["lighty"]  # the good family only, and whole


@pytest.mark.parametrize(
    "text, match",
    [("", "no fonts listed"), ("sansy\t1.0.0\n", r"lock.tsv:1: expected"), ("a\tb\tmd5-x\n", r"lock.tsv:1: expected")],
)
def test_a_malformed_lock_names_file_and_line(tmp_path, text, match):
    lock = tmp_path / "lock.tsv"
    lock.write_text(text)
    with pytest.raises(fontfetch.FontFetchError, match=match):
        fontfetch.read_lock(lock)
    assert fontfetch.main(["fetch", "--out", str(tmp_path / "f"), "--lock", str(lock)]) == 1


def test_the_shipped_lock_pins_every_family_once_and_leaves_out_the_heldout_ones():
    rows = fontfetch.read_lock()
    ids = [r[0] for r in rows]
    assert len(ids) == len(set(ids)) >= 250
    assert not [i for i in ids if any(h.lower() in i.replace("-", "") for h in ("urwgothic", "rufscript"))]


def test_a_fetched_woff_font_becomes_a_pool_style(registry, tmp_path, user_styles):
    url, lock = registry
    out = tmp_path / "fonts"
    fontfetch.fetch(out, lock, progress=False, registry=url)
    names = quaddata.font_pool([out], progress=False)
    assert "pool-sansy-latin-400-normal" in names and len(names) == 4
    ink = glyphs.render_code("QR", glyphs.get_style("pool-sansy-latin-400-normal"), 96, np.random.default_rng(0))
    assert ink.shape == (96, 96) and ink.max() > 0.9
