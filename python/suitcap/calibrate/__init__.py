"""Rig calibration with mrcal: synchronized chessboard images -> one mrcal ``.cameramodel`` per camera in one
world frame, plus a report (docs/calibration.md).

Board detection runs here (mrgingham or OpenCV); the solve runs in Debian's python3-mrcal as a subprocess
(``_mrcal_solve.py``), because python3-mrcal is built for numpy 1.24 and the venv has numpy 2.

Names are imported on first use, so ``suitcap.cli`` (which registers ``suitcap calibrate``) stays light.
"""

import importlib

__all__ = ["Board", "CalibrationError", "calibrate", "compare_rigs", "discover_images", "read_board", "read_rig_any"]

_WHERE = {
    "Board": ".inputs",
    "CalibrationError": ".inputs",
    "discover_images": ".inputs",
    "read_board": ".inputs",
    "calibrate": ".core",
    "compare_rigs": ".validate",
    "read_rig_any": ".validate",
}


def __getattr__(name):
    if name in _WHERE:
        return getattr(importlib.import_module(_WHERE[name], __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
