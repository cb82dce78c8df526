"""Fetch a pinned set of open fonts (Google Fonts, OFL / Apache) for the RecogNet font pool.

The fonts come from the npm registry, where Fontsource publishes every Google Fonts family as a package
``@fontsource/<id>`` with WOFF files per subset and weight. The lock file (``font-pool.lock.tsv`` beside this
module) pins each family's package version and its tarball's SHA-512, so two machines fetch the same bytes;
``lock`` writes it from a list of family ids, ``fetch`` downloads and checks what it pins.

For each family ``fetch`` keeps the Latin subset's upright (``normal``) WOFF files of weights 400 and 700 (the
nearest weights where a family lacks one), its ``LICENSE`` and ``metadata.json``, in ``OUT/<id>/``. A family
already complete there is skipped, so a second run costs nothing and an interrupted one resumes. Each family is
written into a temporary folder and renamed into place: a family folder is either whole or absent.

    python -m suitcap.studio.fontfetch fetch --out build/fonts
    python -m suitcap.studio.fontfetch lock --ids IDS.txt        # maintainers: re-pin the list

The pool is read by ``python -m suitcap.cnn.quaddata synthetic --font-pool /usr/share/fonts --font-pool build/fonts``.
The held-out glyph styles' families are not in the list (see docs/glyph-styles.md, "The wider font pool").
"""

from __future__ import annotations

import argparse
import base64
import hashlib
import io
import json
import os
import shutil
import sys
import tarfile
import tempfile
import time
import urllib.error
import urllib.request
from pathlib import Path

LOCK = Path(__file__).with_name("font-pool.lock.tsv")
REGISTRY = os.environ.get("SUITCAP_NPM_REGISTRY", "https://registry.npmjs.org")  # a mirror, or file:// in tests
WEIGHTS = (400, 700)
DONE = ".complete"  # written last into a family's folder
LOCK_HEADER = "# id\tversion\tsha512 (npm integrity)\n"


class FontFetchError(RuntimeError):
    pass


def read_lock(path: Path = LOCK) -> list[tuple[str, str, str]]:
    """The lock's rows (id, version, integrity); an error names the file and line of a malformed one."""
    rows = []
    try:
        text = Path(path).read_text()
    except OSError as e:
        raise FontFetchError(f"{path}: cannot read the font lock: {e}") from None
    for n, line in enumerate(text.splitlines(), 1):
        if not line.strip() or line.startswith("#"):
            continue
        parts = line.split("\t")
        if len(parts) != 3 or not parts[2].startswith("sha512-") or not parts[0]:
            raise FontFetchError(f"{path}:{n}: expected 'id<TAB>version<TAB>sha512-...', got {line!r}")
        rows.append((parts[0], parts[1], parts[2]))
    if not rows:
        raise FontFetchError(f"{path}: no fonts listed")
    return rows


def _get(url: str, tries: int = 3) -> bytes:
    for k in range(tries):
        try:
            with urllib.request.urlopen(url, timeout=60) as r:
                return r.read()
        except (urllib.error.URLError, TimeoutError, ConnectionError) as e:
            if k + 1 == tries or (isinstance(e, urllib.error.HTTPError) and e.code == 404):
                raise FontFetchError(f"{url}: {e}") from None
            time.sleep(1 + 2 * k)
    raise AssertionError("unreachable")


def _tarball_url(fid: str, version: str, registry: str | None = None) -> str:
    return f"{registry or REGISTRY}/@fontsource/{fid}/-/{fid}-{version}.tgz"


def _check_integrity(data: bytes, integrity: str, what: str) -> None:
    want = base64.b64decode(integrity.removeprefix("sha512-"))
    if hashlib.sha512(data).digest() != want:
        raise FontFetchError(f"{what}: SHA-512 does not match the lock's {integrity[:24]}...")


def _pick_files(names: list[str], fid: str) -> list[str]:
    """The Latin, upright WOFF files to keep: weights 400 and 700, or the nearest ones a family has."""
    have = {}
    prefix = f"{fid}-latin-"
    for n in names:
        base = n.rsplit("/", 1)[-1]
        if not (base.startswith(prefix) and base.endswith("-normal.woff")):
            continue
        w = base[len(prefix) : -len("-normal.woff")]
        if w.isdigit():
            have[int(w)] = n
    if not have:
        return []
    picked = {min(have, key=lambda h: (abs(h - w), h)) for w in WEIGHTS}
    return [have[w] for w in sorted(picked)]


def fetch_one(fid: str, version: str, integrity: str, out: Path, registry: str | None = None) -> Path:
    """Download one family into ``out/fid`` (atomically; skipped when already complete)."""
    dest = out / fid
    if (dest / DONE).is_file() and (dest / DONE).read_text().strip() == f"{version} {integrity}":
        return dest
    url = _tarball_url(fid, version, registry)
    data = _get(url)
    _check_integrity(data, integrity, url)
    with tarfile.open(fileobj=io.BytesIO(data), mode="r:gz") as tf:
        names = tf.getnames()
        keep = _pick_files(names, fid)
        if not keep:
            raise FontFetchError(f"{url}: no Latin upright WOFF file in the package")
        extra = [n for n in ("package/LICENSE", "package/metadata.json") if n in names]
        tmp = Path(tempfile.mkdtemp(prefix=f".{fid}.", dir=out))
        try:
            for n in keep + extra:
                member = tf.getmember(n)
                if not member.isfile():
                    raise FontFetchError(f"{url}: {n} is not a plain file")
                (tmp / n.rsplit("/", 1)[-1]).write_bytes(tf.extractfile(member).read())
            (tmp / DONE).write_text(f"{version} {integrity}\n")
            if dest.exists():
                shutil.rmtree(dest)
            os.replace(tmp, dest)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
    return dest


def fetch(out: Path, lock: Path = LOCK, progress: bool = True, registry: str | None = None) -> list[Path]:
    """Fetch every family of ``lock`` into ``out``; returns the family folders. Raises naming every failure."""
    from tqdm import tqdm

    rows = read_lock(lock)
    out.mkdir(parents=True, exist_ok=True)
    done, failed = [], []
    for fid, version, integrity in tqdm(rows, desc="fonts", unit="family", disable=not progress):
        try:
            done.append(fetch_one(fid, version, integrity, out, registry))
        except (FontFetchError, OSError, tarfile.TarError) as e:
            failed.append(f"{fid} {version}: {e}")
    if failed:
        raise FontFetchError(f"{len(failed)} of {len(rows)} font families failed ({lock}):\n  " + "\n  ".join(failed))
    return done


def write_lock(ids: list[str], lock: Path = LOCK, progress: bool = True) -> tuple[int, list[str]]:
    """Pin the latest published version of each id; ids with no package are reported and left out."""
    from tqdm import tqdm

    rows, missing = [], []
    for fid in tqdm(ids, desc="lock", unit="family", disable=not progress):
        try:
            d = json.loads(_get(f"{REGISTRY}/@fontsource/{fid}/latest"))
        except FontFetchError:
            missing.append(fid)
            continue
        rows.append(f"{fid}\t{d['version']}\t{d['dist']['integrity']}\n")
    tmp = Path(str(lock) + ".tmp")
    tmp.write_text(LOCK_HEADER + "".join(rows))
    tmp.replace(lock)
    return len(rows), missing


def _read_ids(path: Path) -> list[str]:
    ids = []
    for line in Path(path).read_text().splitlines():
        line = line.split("#", 1)[0]
        ids += line.split()
    return list(dict.fromkeys(ids))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m suitcap.studio.fontfetch", description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    f = sub.add_parser("fetch", help="download the families the lock pins (idempotent)")
    f.add_argument("--out", type=Path, default=Path("build/fonts"), help="folder of the fonts (default build/fonts)")
    f.add_argument("--lock", type=Path, default=LOCK)
    k = sub.add_parser("lock", help="pin the latest version of each family id in IDS (maintainers)")
    k.add_argument("--ids", type=Path, required=True, help="text file of Fontsource ids ('#' starts a comment)")
    k.add_argument("--lock", type=Path, default=LOCK)
    a = ap.parse_args(argv)
    try:
        if a.cmd == "fetch":
            dirs = fetch(a.out, a.lock)
            print(f"fontfetch: {len(dirs)} font families in {a.out}", file=sys.stderr)
        else:
            n, missing = write_lock(_read_ids(a.ids), a.lock)
            print(f"fontfetch: pinned {n} families in {a.lock}", file=sys.stderr)
            if missing:
                print(f"fontfetch: no package for {len(missing)}: {' '.join(missing)}", file=sys.stderr)
    except (FontFetchError, OSError) as e:
        print(f"fontfetch: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
