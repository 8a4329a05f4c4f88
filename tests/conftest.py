"""Shared fixtures: where the real INTERACTION recordings are, skipping cleanly when they are absent."""

from __future__ import annotations

from pathlib import Path

import pytest

from idenet_infer.layout import find_root

NO_DATA = "INTERACTION data not found: set IDENET_DATA or place it at ../shared/interaction"


@pytest.fixture(scope="session")
def data_root() -> Path:
    """The dataset root in the official layout; skips the test with the reason when it is absent."""
    root = find_root()
    if root is None:
        pytest.skip(NO_DATA)
    return root
