"""Shared fixtures for the Python tests (generator + scorer)."""

import os
import sys

import pytest

_PY = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "python")
try:  # installed (pip install -e .) or on PYTHONPATH
    import suitcap  # noqa: F401
except ImportError:
    sys.path.insert(0, os.path.abspath(_PY))


@pytest.fixture(scope="session")
def clean_capture(tmp_path_factory):
    """Default geometry, 3 cameras x 2 frames, no noise and no blur."""
    from suitcap.synth.patch import generate

    out = tmp_path_factory.mktemp("cap") / "clean"
    generate(out, seed=0, cameras=3, frames=2, noise=0.0, blur=0.0, progress=False)
    return str(out)


@pytest.fixture
def user_styles():
    """font_pool registers process-wide user styles: restore the registry so later studio renders are unchanged."""
    from suitcap.studio import glyphs

    saved = dict(glyphs._USER)
    yield
    glyphs._USER.clear()
    glyphs._USER.update(saved)


@pytest.fixture(scope="module")
def torch_two_threads():
    """torch at 2 threads for a test module (the CI machine's cores), restored after it."""
    import torch

    old = torch.get_num_threads()
    torch.set_num_threads(2)
    yield
    torch.set_num_threads(old)
