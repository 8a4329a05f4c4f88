"""Where the traffic a waiting car waits for passes: the measurement that sizes the front zone (docs/LABELS.md,
"The front zone, sized from the data").

For every standstill at a stop position longer than ``stop_positive_s`` (the stop rule's waits, found by
:func:`idenet_train.labels.stop_events`), every other vehicle moving during it is followed, and each time
it crosses the waiting car's heading ray its offset along the heading is recorded, in metres beyond the
stop position (the front zone's origin; offsets below -3 m, behind the waiting car's front, are dropped).
The near mode of these offsets is the road the waiting car must cross; its end sizes the zone's depth.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from idenet_infer.layout import map_path, scenario_recordings
from idenet_infer.pairs import rows_at
from idenet_infer.tracks import Tracks, load_tracks
from idenet_train.labels import LabelConfig, StopEvent, stop_events
from idenet_train.maps import StopZone, load_map

#: Crossings this far behind the stop position (m) are cars behind or beside the waiting one, not passers.
BEHIND_M = -3.0


def event_offsets(tracks: Tracks, event: StopEvent) -> np.ndarray:
    """Offsets (m beyond the stop position, along the waiting car's heading) at which the other vehicles
    cross the heading ray of the car standing in ``event`` while it stands; float [K]."""
    seg = tracks.track_of_row
    vehicle = tracks.is_vehicle[seg]
    r = rows_at(tracks, np.int64(event.track), np.int64(event.first_frame))
    u = np.array([np.cos(tracks.psi_rad[r]), np.sin(tracks.psi_rad[r])])
    origin = np.array([tracks.x[r], tracks.y[r]]) + event.ahead_m * u
    frames = (tracks.frame_id >= event.first_frame) & (tracks.frame_id <= event.last_frame)
    rows = np.flatnonzero(frames & vehicle & (seg != event.track))
    dx, dy = tracks.x[rows] - origin[0], tracks.y[rows] - origin[1]
    along, side = dx * u[0] + dy * u[1], -dx * u[1] + dy * u[0]
    # consecutive rows of one track on either side of the ray
    k = np.flatnonzero((seg[rows[1:]] == seg[rows[:-1]]) & (np.sign(side[1:]) != np.sign(side[:-1])))
    w = side[k] / (side[k] - side[k + 1])
    offset = along[k] + w * (along[k + 1] - along[k])
    return offset[offset > BEHIND_M]


def waits(tracks: Tracks, stop_zones: Sequence[StopZone], config: LabelConfig | None = None) -> list[StopEvent]:
    """The standstills at stop positions longer than ``config.stop_positive_s`` (the stop rule's waits)."""
    config = config or LabelConfig()
    events = stop_events(tracks, stop_zones, config)
    return [ev for ev in events if ev.duration_s(tracks.frame_interval_ms) > config.stop_positive_s]


def crossing_offsets(tracks: Tracks, stop_zones: Sequence[StopZone], config: LabelConfig | None = None) -> np.ndarray:
    """:func:`event_offsets` of every wait (:func:`waits`) of the recording, together; float [K]."""
    parts = [event_offsets(tracks, ev) for ev in waits(tracks, stop_zones, config)]
    return np.concatenate(parts) if parts else np.zeros(0)


def scenario_offsets(
    data: str | Path | None = None,
    scenario_names: Sequence[str] | None = None,
    config: LabelConfig | None = None,
    on_recording: Callable[[str, Path], None] | None = None,
) -> dict[str, np.ndarray]:
    """:func:`crossing_offsets` over every recording of each scenario with stop positions in its map."""
    root, files = scenario_recordings(data, scenario_names)
    out = {}
    for name, paths in files.items():
        mp = map_path(root, name)
        zones = load_map(mp).stop_zones if mp is not None else ()
        if not zones:
            continue
        parts = []
        for path in paths:
            if on_recording is not None:
                on_recording(name, path)
            parts.append(crossing_offsets(load_tracks(path), zones, config))
        out[name] = np.concatenate(parts)
    return out
