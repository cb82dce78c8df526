"""suitcap: labeled 4D points from multi-camera images of a checkerboard suit.

The compiled core (``suitcap._core``: cameras through libmrcal, suits, the
stage plugins and the per-image / per-frame pipeline) is imported lazily, so
the pure-Python parts (the synthetic studio, the scorer) work without it.
"""

from __future__ import annotations

import os
import sysconfig
from pathlib import Path

__version__ = "0.1.0"

__all__ = ["__version__", "core", "plugin_dirs"]


def plugin_dirs() -> list[str]:
    """Plugin directories for the compiled core, in search order.

    ``$SUITCAP_PLUGIN_PATH`` is read by the C++ loader itself; this adds the
    directory ``pip install`` puts the plugins in (``<prefix>/lib/suitcap/plugins``).
    """
    out = []
    data = Path(sysconfig.get_paths()["data"]) / "lib" / "suitcap" / "plugins"
    if data.is_dir():
        out.append(str(data))
    return out


def core():
    """The compiled ``suitcap._core`` module (raises ImportError if not built)."""
    from . import _core  # noqa: PLC0415

    return _core


def suitcap_run_binary() -> str:
    """Path of the installed ``suitcap-run`` binary."""
    scripts = Path(sysconfig.get_paths()["scripts"]) / "suitcap-run"
    if scripts.exists():
        return str(scripts)
    return os.environ.get("SUITCAP_RUN", "suitcap-run")
