"""Shared fixtures: where the real INTERACTION recordings are, skipping cleanly when they are absent."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
NO_DATA = "INTERACTION data not found: set IDENET_DATA or place it at ../shared/interaction"


def find_data_root() -> Path | None:
    """IDENET_DATA if set, else ``../shared/interaction`` beside the repository; None when neither exists."""
    env = os.environ.get("IDENET_DATA")
    candidate = Path(env) if env else REPO.parent / "shared" / "interaction"
    return candidate if (candidate / "recorded_trackfiles").is_dir() else None


@pytest.fixture(scope="session")
def data_root() -> Path:
    """The dataset root in the official layout; skips the test with the reason when it is absent."""
    root = find_data_root()
    if root is None:
        pytest.skip(NO_DATA)
    return root
