"""End to end on a studio capture: ``suitcap studio`` (CLI) renders the tiny preset, ``suitcap-run`` (the real
binary and plugins) processes it, ``suitcap eval`` (CLI) scores it.

Bounds are from measured runs of the classic Shi-Tomasi + Tesseract config (seed 3: corner recall 0.979,
localisation mean 0.12 px, correct 3D points with a median error of 0.07 mm). The Tesseract baseline misreads
many handwriting-style codes (about half its labels are wrong on this scene); that is what the CNN issue is
for, so this test bounds the detector and the geometry, not the labels.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from test_pipeline_cli import run_capture


@pytest.fixture(scope="module")
def scored(tmp_path_factory):
    base = tmp_path_factory.mktemp("studio-e2e")
    cap, run, js = base / "capture", base / "run", base / "eval.json"
    p = subprocess.run(
        [
            sys.executable,
            "-m",
            "suitcap.cli",
            "studio",
            "--preset",
            "tiny",
            "--seed",
            "3",
            "--out",
            str(cap),
            "--quiet",
        ],
        capture_output=True,
        text=True,
    )
    assert p.returncode == 0, p.stderr
    run_capture(cap, run)
    p = subprocess.run(
        [sys.executable, "-m", "suitcap.cli", "eval", "--truth", str(cap), "--run", str(run), "--json", str(js)],
        capture_output=True,
        text=True,
    )
    assert p.returncode == 0, p.stderr
    assert "Corners (Table 2)" in p.stdout and "3D (Table 8)" in p.stdout
    return json.loads(js.read_text())


def test_corners_are_found_and_localised(scored):
    c = scored["corners"]
    assert c["recall"] >= 0.95, c
    assert c["loc_err_px"]["mean"] <= 0.2 and c["loc_err_px"]["median"] <= 0.12, c["loc_err_px"]


def test_correct_3d_points_are_sub_millimetre(scored):
    d = scored["points3d"]
    assert d["correct"] >= 10, d
    assert d["err_mm"]["median"] <= 0.5, d["err_mm"]
