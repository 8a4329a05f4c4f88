"""Candidate vehicle pairs of a recording and their raw joint features.

A sample of IDE-Net is two vehicles over the frames where both exist. This module finds those pairs
(vectorised over all tracks at once) and gathers their per-frame raw features in the recording's own
coordinates. Everything that normalises those features (coordinate invariance, rotation, scale) lives
inside the model graph, so training and inference cannot drift apart.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from idenet_infer.errors import IdenetError
from idenet_infer.tracks import Tracks

#: Raw per-agent, per-frame features the network reads, in this order (width in metres: the TTC rule's
#: paths meet closer than the sum of the two half widths).
FEATURES = ("x", "y", "vx", "vy", "cos_psi", "sin_psi", "width")
#: A car's width where the track file has none (the pedestrian files, or a user's table without the column).
DEFAULT_WIDTH_M = 1.8
#: The shortest common time (s) of a pair: what a training sample is (``LabelConfig.min_overlap_s``), and so
#: what tagging pairs every co-present pair by default (``idenet-tag --min-overlap``, pinned by a test).
MIN_OVERLAP_S = 1.0


def overlap_frames(seconds: float, frame_interval_ms: float) -> int:
    """The least common frames of a pair that shares ``seconds``: rounded half up (Python's ``round``
    rounds halves to even, so 0.25 s of 100 ms frames needed 2 and 0.35 s 4), a float's last bit forgiven,
    at least 1; more than any recording holds stays inside int64."""
    frames = min(seconds * 1000 / frame_interval_ms, 2.0**62)
    return max(1, math.floor(frames + 0.5 + 1e-9))


@dataclass(frozen=True)
class Pairs:
    """Co-present vehicle pairs: track indices (into ``Tracks.ids``) and their common frame range.

    Attributes:
        a: int64 ``[N]``, the first track of each pair, an index into ``Tracks.ids`` and ``Tracks.segments``.
        b: int64 ``[N]``, the second track.
        first_frame: int64 ``[N]``, the first common frame, in the numbering of ``Tracks.frame_id``.
        n_frames: int64 ``[N]``, the number of common frames (consecutive from ``first_frame``).

    Example:
        >>> pairs = co_present_pairs(tracks)  # doctest: +SKIP
        >>> [(tracks.ids[i], tracks.ids[j]) for i, j in zip(pairs.a, pairs.b)]  # doctest: +SKIP
    """

    a: np.ndarray
    b: np.ndarray
    first_frame: np.ndarray
    n_frames: np.ndarray

    def __len__(self) -> int:
        return len(self.a)

    def subset(self, keep: np.ndarray) -> Pairs:
        """The pairs selected by ``keep`` (an index array, a boolean mask ``[N]`` or a slice), as :class:`Pairs`."""
        return Pairs(self.a[keep], self.b[keep], self.first_frame[keep], self.n_frames[keep])


def track_frame_ranges(tracks: Tracks) -> tuple[np.ndarray, np.ndarray]:
    """First and last frame of every track."""
    return tracks.frame_id[tracks.segments[:, 0]], tracks.frame_id[tracks.segments[:, 1] - 1]


def check_pairs(tracks: Tracks, pairs: Pairs, resampled_from: float | None = None) -> None:
    """``IdenetError`` unless ``pairs`` index ``tracks``: two different tracks each, inside the frames both
    cover. A :class:`Pairs` holds indices and frame numbers, so it fits only the tracks it was made from:
    ``resampled_from`` (the input's frame interval, when tagging resampled it) refuses it outright."""
    if resampled_from is not None:
        raise IdenetError(
            f"{tracks.source}: a Pairs object indexes the tracks it was made from, and these were resampled "
            f"from {resampled_from:g} ms to {tracks.frame_interval_ms} ms frames; name the pairs by their ids"
        )
    n = len(tracks.ids)
    fields = (pairs.a, pairs.b, pairs.first_frame, pairs.n_frames)
    if len({len(f) for f in fields}) > 1 or not all(np.issubdtype(np.asarray(f).dtype, np.integer) for f in fields):
        raise IdenetError(f"{tracks.source}: a Pairs object needs integer arrays of one length")
    first, last = track_frame_ranges(tracks)
    inside = (pairs.a >= 0) & (pairs.a < n) & (pairs.b >= 0) & (pairs.b < n) & (pairs.a != pairs.b)
    if inside.all() and len(pairs):
        a, b, end = pairs.a, pairs.b, pairs.first_frame + pairs.n_frames - 1
        inside &= (pairs.n_frames >= 1) & (pairs.first_frame >= np.maximum(first[a], first[b]))
        inside &= end <= np.minimum(last[a], last[b])
    if not inside.all():
        k = int(np.argmin(inside))
        raise IdenetError(
            f"{tracks.source}: pair {k} of the Pairs object (tracks {pairs.a[k]} and {pairs.b[k]}, frames "
            f"{pairs.first_frame[k]} +{pairs.n_frames[k]}) is not two of its {n} tracks over frames both cover"
        )


def co_present_pairs(tracks: Tracks, min_overlap_frames: int = 10) -> Pairs:
    """Every vehicle pair of a recording that shares enough frames: what the network tags by default.

    Args:
        tracks: the recording.
        min_overlap_frames: the least common frames of a pair (at least 1).

    Returns:
        :class:`Pairs` (track indices of both tracks, a < b in track order, first common frame, frame count).

    Example:
        >>> pairs = co_present_pairs(load_tracks("vehicle_tracks_000.csv.gz"), 10)  # doctest: +SKIP
    """
    first, last = track_frame_ranges(tracks)
    vehicles = np.flatnonzero(tracks.is_vehicle)
    least = max(1, min_overlap_frames)
    # by first frame, each track's partners are the later-starting ones that start early enough to share
    # `least` frames with it: one searchsorted, so time and memory follow the pairs, not tracks squared
    order = np.argsort(first[vehicles], kind="stable")
    f, l_ = first[vehicles][order], last[vehicles][order]
    reach = np.searchsorted(f, l_ - least + 1, side="right")  # partners of position p: p < q < reach[p]
    counts = np.maximum(reach - np.arange(1, len(f) + 1), 0)
    p = np.repeat(np.arange(len(f)), counts)
    q = p + 1 + np.arange(int(counts.sum())) - np.repeat(np.cumsum(counts) - counts, counts)
    n = np.minimum(l_[p], l_[q]) - f[q] + 1  # f[q] >= f[p]: the later start begins the common frames
    keep = n >= least
    a, b = order[p[keep]], order[q[keep]]
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    rank = np.lexsort((hi, lo))  # in track order, a < b: as the upper triangle of all pairs reads
    return Pairs(
        vehicles[lo[rank]], vehicles[hi[rank]], f[q[keep]][rank].astype(np.int64), n[keep][rank].astype(np.int64)
    )


def pairs_by_ids(tracks: Tracks, wanted: list[tuple[str, str]], min_overlap_frames: int = 1) -> Pairs:
    """The pairs named by track id, in the order given.

    Args:
        tracks: the recording.
        wanted: ``(track_id_1, track_id_2)`` tuples, as ``tracks.ids`` holds them (strings from a file;
            integers from a table with integer ids; :meth:`Tagger.tag` converts between the two).
        min_overlap_frames: the least common frames a named pair must share.

    Returns:
        :class:`Pairs`, one per tuple.

    Raises:
        IdenetError: a track id is not in the recording, or the two tracks share too few frames.

    Example:
        >>> pairs = pairs_by_ids(tracks, [("12", "15"), ("3", "9")])  # doctest: +SKIP
    """
    position = {tid: i for i, tid in enumerate(tracks.ids)}
    first, last = track_frame_ranges(tracks)
    a, b, f0, nf = [], [], [], []
    for id1, id2 in wanted:
        for tid in (id1, id2):
            if tid not in position:
                raise IdenetError(f"track {tid} is not in {tracks.source}")
        i, j = position[id1], position[id2]
        start, stop = max(first[i], first[j]), min(last[i], last[j])
        if stop - start + 1 < min_overlap_frames:
            raise IdenetError(f"tracks {id1} and {id2} share fewer than {min_overlap_frames} frames")
        a.append(i), b.append(j), f0.append(start), nf.append(stop - start + 1)
    as_int = lambda v: np.asarray(v, dtype=np.int64)  # noqa: E731
    return Pairs(as_int(a), as_int(b), as_int(f0), as_int(nf))


def rows_at(tracks: Tracks, track: np.ndarray, frame: np.ndarray) -> np.ndarray:
    """Row index of ``track`` at ``frame`` (arrays broadcast); frames must lie inside the track."""
    begin = tracks.segments[track, 0]
    return begin + (frame - tracks.frame_id[begin])


def car_widths(tracks: Tracks) -> np.ndarray:
    """Width (m) at every row, :data:`DEFAULT_WIDTH_M` where the file has none."""
    return np.where(np.isfinite(tracks.width), tracks.width, DEFAULT_WIDTH_M)


def agent_features(tracks: Tracks, rows: np.ndarray, origin: np.ndarray | None = None) -> np.ndarray:
    """Raw features (:data:`FEATURES`) of the given rows, float32 ``[..., len(FEATURES)]``.

    ``origin`` (float64 ``[..., 2]``, broadcast against ``rows``) is subtracted from x and y in float64
    before the cast: UTM-sized coordinates (4e6 m) keep only 0.25-0.5 m in float32, positions within a
    kilometre of the origin keep 0.06 mm, so a result must not depend on where the recording's origin lies.
    """
    psi, width = tracks.psi_rad[rows], car_widths(tracks)[rows]
    x, y = tracks.x[rows], tracks.y[rows]
    if origin is not None:
        x, y = x - origin[..., 0], y - origin[..., 1]
    cols = (x, y, tracks.vx[rows], tracks.vy[rows], np.cos(psi), np.sin(psi), width)
    return np.stack(cols, axis=-1).astype(np.float32)


#: Pair origins lie on a grid of this pitch (m): relative positions keep the 0-1 km range of INTERACTION's
#: own map frames, where the graph was trained and checked against torch (positions within centimetres
#: of 0 put the export's torch/onnxruntime parity off by 1e-2), and a shift by whole kilometres (UTM
#: coordinates, 4e6 m) leaves the network's input bit for bit the same.
ORIGIN_GRID_M = 1000.0


def pair_origins(tracks: Tracks, pairs: Pairs) -> np.ndarray:
    """Per pair, the first car's position at the pair's first frame snapped down to
    :data:`ORIGIN_GRID_M`, float64 ``[N, 2]``."""
    rows = rows_at(tracks, pairs.a, pairs.first_frame)
    position = np.stack([tracks.x[rows], tracks.y[rows]], axis=-1)
    return np.floor(position / ORIGIN_GRID_M) * ORIGIN_GRID_M


def padded_batch(tracks: Tracks, pairs: Pairs, length: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Raw features ``[N, T, 2, F]`` and validity mask ``[N, T]`` of the pairs, padded at the end.

    Positions are relative to each pair's origin (:func:`pair_origins`, subtracted in float64); the graph
    is translation-invariant, so this changes only the rounding. Padding repeats each pair's last frame
    (and is masked out), so that padded values stay in range.
    """
    T = int(length if length is not None else pairs.n_frames.max(initial=1))
    step = np.minimum(np.arange(T)[None, :], pairs.n_frames[:, None] - 1)
    frame = pairs.first_frame[:, None] + step
    rows = np.stack([rows_at(tracks, pairs.a[:, None], frame), rows_at(tracks, pairs.b[:, None], frame)], -1)
    mask = np.arange(T)[None, :] < pairs.n_frames[:, None]
    origin = pair_origins(tracks, pairs)[:, None, None, :]  # [N, 1, 1, 2] against rows [N, T, 2]
    return agent_features(tracks, rows, origin), mask


#: Pair-frames held at once by :func:`min_distance`: about 60 B each, so ~120 MB whatever the recording.
MAX_CHUNK_PAIR_FRAMES = 2_000_000


def min_distance(tracks: Tracks, pairs: Pairs) -> np.ndarray:
    """Closest approach (m) of each pair over its common frames.

    Vectorised over chunks of pairs of at most :data:`MAX_CHUNK_PAIR_FRAMES` pair-frames (a longer pair
    alone), so memory stays bounded however many pairs a recording has (1,000 cars for 30 s: 150 million
    pair-frames).
    """
    out = np.full(len(pairs), np.inf)
    ends = np.cumsum(pairs.n_frames)
    start = 0
    while start < len(pairs):
        base = ends[start - 1] if start else 0
        stop = max(start + 1, int(np.searchsorted(ends, base + MAX_CHUNK_PAIR_FRAMES, side="right")))
        out[start:stop] = _min_distance(tracks, pairs.subset(slice(start, stop)))
        start = stop
    return out


def _min_distance(tracks: Tracks, pairs: Pairs) -> np.ndarray:
    pair_of_step = np.repeat(np.arange(len(pairs)), pairs.n_frames)
    step = np.arange(len(pair_of_step)) - np.repeat(np.cumsum(pairs.n_frames) - pairs.n_frames, pairs.n_frames)
    frame = pairs.first_frame[pair_of_step] + step
    ra = rows_at(tracks, pairs.a[pair_of_step], frame)
    rb = rows_at(tracks, pairs.b[pair_of_step], frame)
    d = np.hypot(tracks.x[ra] - tracks.x[rb], tracks.y[ra] - tracks.y[rb])
    return np.minimum.reduceat(d, np.cumsum(pairs.n_frames) - pairs.n_frames)  # every pair has >= 1 frame
