"""Output folders of the generators (patch scene, studio, calibration sequences).

A generator owns a fixed set of names in its output folder. It refuses a non-empty folder unless
``force``; with ``force`` it removes only the names it owns (never anything else a user keeps there).
"""

from __future__ import annotations

import os
import shutil


def prepare_out_dir(out_dir, owned, force: bool = False, hint: str = "use --force") -> str:
    """Make ``out_dir`` ready for a generator that writes ``owned``; returns the path as a string."""
    out_dir = os.fspath(out_dir)
    if os.path.isdir(out_dir) and os.listdir(out_dir):
        if not force:
            raise FileExistsError(f"output directory {out_dir!r} is not empty ({hint})")
        for name in owned:
            p = os.path.join(out_dir, name)
            if os.path.isdir(p) and not os.path.islink(p):
                shutil.rmtree(p)
            elif os.path.lexists(p):
                os.unlink(p)
    os.makedirs(out_dir, exist_ok=True)
    return out_dir
