"""The one place that decides which recordings are train, validation and test data.

Splits go by recording file, never by pair: pairs of one recording share the same vehicles, the same
minutes of traffic and often the same interaction seen from both sides, so a pair-level split would let
the test set peek at training scenes. The rule reads the recording's index ``NNN`` in
``vehicle_tracks_NNN``: ``NNN % 10 == 0`` is test, ``NNN % 10 == 1`` is validation, the rest is training.
It is deterministic (no seed, no file listing order), and since every scenario has recordings 000 and 001
(even EP with 6 and SR with 8), every scenario contributes a test and a validation file; about 80 % of the
recordings train.
"""

from __future__ import annotations

import re

_INDEX = re.compile(r"(\d+)(?:\.csv(?:\.gz)?|\.npz)?$")


def recording_index(recording_name: str) -> int:
    """The ``NNN`` of ``vehicle_tracks_NNN`` (also accepted with a ``.csv``, ``.csv.gz`` or ``.npz`` suffix)."""
    match = _INDEX.search(recording_name)
    if match is None:
        raise ValueError(f"{recording_name!r} does not end in a recording number like vehicle_tracks_007")
    return int(match.group(1))


def split_of(recording_name: str) -> str:
    """``"test"``, ``"val"`` or ``"train"`` for a recording name such as ``vehicle_tracks_010``."""
    rest = recording_index(recording_name) % 10
    return "test" if rest == 0 else "val" if rest == 1 else "train"
