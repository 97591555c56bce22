"""Shared fixtures. ``shared``: the ``../shared`` data folder (``$FGNAV_SHARED`` overrides); tests that need it
skip, with the reason, only when the folder is absent."""

from __future__ import annotations

import pytest

from fgnav.datasets import shared_dir


@pytest.fixture(scope="session")
def shared():
    """Path of the shared data folder; skips the test when it is absent."""
    path = shared_dir()
    if not (path / "data").is_dir():
        pytest.skip(f"shared data folder {path}/data is absent (set FGNAV_SHARED)")
    return path
