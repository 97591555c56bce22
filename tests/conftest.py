"""Shared fixtures. ``data``: the folder of the real drives shipped with the package (``data/`` of the repository,
``fgnav/data`` when installed; ``$FGNAV_DATA`` overrides). The drives are part of the repository, so no test skips
for want of them."""

from __future__ import annotations

import pytest

from fgnav.datasets import data_dir


@pytest.fixture(scope="session")
def data():
    """Path of the data folder (holds ``rtklib_car/`` and ``nagoya_urban/``)."""
    return data_dir()
