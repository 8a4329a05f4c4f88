"""Resampling a recording to the model's frame interval.

The network was trained on 100 ms frames (the interval travels in the model file); its time features,
the TTC geometry and the pair lengths all count frames, so another frame rate must be resampled, never
fed as it is. Every track is sampled on one grid of the model's interval that starts at the recording's
first timestamp: at an integer multiple (20 Hz, 50 Hz) the grid falls on every k-th input sample and the
values are those samples exactly (decimation); otherwise (25 Hz, 30 Hz, a recording sampled every other
frame) positions, velocities, heading (unwrapped) and sizes are interpolated linearly between the two
neighbouring samples. A track too short to hold one grid point is dropped.

Results come back in the input's own clock: timestamps are the grid's (on the input's timestamps), and
frame ids are the input's (the nearest input frame of each grid point), through
:meth:`~idenet_infer.tracks.Tracks.input_frames`.
"""

from __future__ import annotations

import warnings
from dataclasses import replace

import numpy as np

from idenet_infer.tracks import Tracks, TrackWarning


def to_interval(tracks: Tracks, interval_ms: float) -> Tracks:
    """``tracks`` on a grid of ``interval_ms`` (unchanged when already there); adds a warning saying so.

    Args:
        tracks: a recording at any fixed frame interval.
        interval_ms: the model's frame interval (``ModelInfo.frame_interval_ms``).

    Returns:
        :class:`Tracks` at ``interval_ms`` whose :meth:`~Tracks.input_frames` give the input's frame ids.
    """
    source_ms = tracks.frame_interval_ms
    if source_ms == interval_ms or len(tracks) == 0:
        return tracks
    t0 = int(tracks.timestamp_ms.min())
    kept, columns = [], {name: [] for name in ("x", "y", "vx", "vy", "psi_rad", "length", "width")}
    frames, lengths = [], []
    for k, (begin, end) in enumerate(tracks.segments.tolist()):
        ts = tracks.timestamp_ms[begin:end]
        first = -(-(int(ts[0]) - t0) // interval_ms)  # ceil
        last = (int(ts[-1]) - t0) // interval_ms
        if last < first:
            continue
        grid = np.arange(first, last + 1, dtype=np.int64)
        at = t0 + grid * interval_ms
        for name in columns:
            values = getattr(tracks, name)[begin:end]
            if name == "psi_rad":
                values = np.unwrap(values)
            columns[name].append(np.interp(at, ts, values))
        kept.append(k)
        frames.append(grid)
        lengths.append(len(grid))
    if not kept:
        return replace(
            tracks, warnings=(*tracks.warnings, f"{tracks.source}: no track spans one {interval_ms} ms frame")
        )
    n = np.asarray(lengths, dtype=np.int64)
    ends = np.cumsum(n)
    frame_id = np.concatenate(frames)
    psi = np.concatenate(columns["psi_rad"])
    first_rows = tracks.segments[kept, 0]
    exact = interval_ms % source_ms == 0
    how = f"1 frame in {interval_ms // source_ms:g} kept" if exact else "interpolated"
    note = (
        f"{tracks.source}: frames are {source_ms:.4g} ms apart; the model reads {interval_ms} ms frames: "
        f"resampled ({how})"
    )
    warnings.warn(note, TrackWarning, stacklevel=3)
    # input frame of grid frame k: through the timestamps, t = t0 + k * interval on the input's frame clock
    ts_offset = tracks.timestamp_ms[0] - tracks.frame_id[0] * source_ms  # the input's Tracks frame 0
    return replace(
        tracks,
        track_id=np.repeat(tracks.track_id[first_rows], n),
        frame_id=frame_id,
        timestamp_ms=t0 + frame_id * interval_ms,
        agent_type=np.repeat(tracks.agent_type[first_rows], n),
        x=np.concatenate(columns["x"]),
        y=np.concatenate(columns["y"]),
        vx=np.concatenate(columns["vx"]),
        vy=np.concatenate(columns["vy"]),
        psi_rad=np.arctan2(np.sin(psi), np.cos(psi)),
        length=np.concatenate(columns["length"]),
        width=np.concatenate(columns["width"]),
        frame_interval_ms=interval_ms,
        ids=tuple(tracks.ids[k] for k in kept),
        segments=np.stack([ends - n, ends], axis=1),
        warnings=(*tracks.warnings, note),
        frame_origin=tracks.frame_origin + tracks.frame_step * (t0 - ts_offset) / source_ms,
        frame_step=tracks.frame_step * interval_ms / source_ms,
        input_frame_interval_ms=source_ms / tracks.frame_step,
    )
