"""Candidate vehicle pairs of a recording and their raw joint features.

A sample of IDE-Net is two vehicles over the frames where both exist. This module finds those pairs
(vectorised over all tracks at once) and gathers their per-frame raw features in the recording's own
coordinates. Everything that normalises those features (coordinate invariance, rotation, scale) lives
inside the model graph, so training and inference cannot drift apart.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from idenet_infer.tracks import Tracks

#: Raw per-agent, per-frame features the network reads, in this order (width in metres: the TTC rule's
#: paths meet closer than the sum of the two half widths).
FEATURES = ("x", "y", "vx", "vy", "cos_psi", "sin_psi", "width")
#: A car's width where the track file has none (the pedestrian files, or a user's table without the column).
DEFAULT_WIDTH_M = 1.8


@dataclass(frozen=True)
class Pairs:
    """Co-present vehicle pairs: track indices (into ``Tracks.ids``) and their common frame range."""

    a: np.ndarray  # int64 [N]
    b: np.ndarray  # int64 [N]
    first_frame: np.ndarray  # int64 [N]
    n_frames: np.ndarray  # int64 [N]

    def __len__(self) -> int:
        return len(self.a)

    def subset(self, keep: np.ndarray) -> Pairs:
        return Pairs(self.a[keep], self.b[keep], self.first_frame[keep], self.n_frames[keep])


def track_frame_ranges(tracks: Tracks) -> tuple[np.ndarray, np.ndarray]:
    """First and last frame of every track."""
    return tracks.frame_id[tracks.segments[:, 0]], tracks.frame_id[tracks.segments[:, 1] - 1]


def co_present_pairs(tracks: Tracks, min_overlap_frames: int = 10) -> Pairs:
    """Every vehicle pair (a < b in track order) sharing at least ``min_overlap_frames`` frames."""
    first, last = track_frame_ranges(tracks)
    vehicles = np.flatnonzero(tracks.is_vehicle)
    f, l_ = first[vehicles], last[vehicles]
    start = np.maximum(f[:, None], f[None, :])
    stop = np.minimum(l_[:, None], l_[None, :])
    n = stop - start + 1
    ia, ib = np.nonzero(np.triu(n >= max(1, min_overlap_frames), k=1))
    return Pairs(vehicles[ia], vehicles[ib], start[ia, ib].astype(np.int64), n[ia, ib].astype(np.int64))


def pairs_by_ids(tracks: Tracks, wanted: list[tuple[str, str]], min_overlap_frames: int = 1) -> Pairs:
    """The pairs named by track id; raises ``KeyError``/``ValueError`` naming an unknown or disjoint pair."""
    position = {tid: i for i, tid in enumerate(tracks.ids)}
    first, last = track_frame_ranges(tracks)
    a, b, f0, nf = [], [], [], []
    for id1, id2 in wanted:
        for tid in (id1, id2):
            if tid not in position:
                raise KeyError(f"track {tid} is not in {tracks.source}")
        i, j = position[id1], position[id2]
        start, stop = max(first[i], first[j]), min(last[i], last[j])
        if stop - start + 1 < min_overlap_frames:
            raise ValueError(f"tracks {id1} and {id2} share fewer than {min_overlap_frames} frames")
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


def agent_features(tracks: Tracks, rows: np.ndarray) -> np.ndarray:
    """Raw features (:data:`FEATURES`) of the given rows, float32 ``[..., len(FEATURES)]``."""
    psi, width = tracks.psi_rad[rows], car_widths(tracks)[rows]
    cols = (tracks.x[rows], tracks.y[rows], tracks.vx[rows], tracks.vy[rows], np.cos(psi), np.sin(psi), width)
    return np.stack(cols, axis=-1).astype(np.float32)


def padded_batch(tracks: Tracks, pairs: Pairs, length: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Raw features ``[N, T, 2, F]`` and validity mask ``[N, T]`` of the pairs, padded at the end.

    Padding repeats each pair's last frame (and is masked out), so that padded values stay in range.
    """
    T = int(length if length is not None else pairs.n_frames.max(initial=1))
    step = np.minimum(np.arange(T)[None, :], pairs.n_frames[:, None] - 1)
    frame = pairs.first_frame[:, None] + step
    rows = np.stack([rows_at(tracks, pairs.a[:, None], frame), rows_at(tracks, pairs.b[:, None], frame)], -1)
    mask = np.arange(T)[None, :] < pairs.n_frames[:, None]
    return agent_features(tracks, rows), mask


def min_distance(tracks: Tracks, pairs: Pairs) -> np.ndarray:
    """Closest approach (m) of each pair over its common frames; vectorised over all pairs."""
    out = np.empty(len(pairs))
    pair_of_step = np.repeat(np.arange(len(pairs)), pairs.n_frames)
    step = np.arange(len(pair_of_step)) - np.repeat(np.cumsum(pairs.n_frames) - pairs.n_frames, pairs.n_frames)
    frame = pairs.first_frame[pair_of_step] + step
    ra = rows_at(tracks, pairs.a[pair_of_step], frame)
    rb = rows_at(tracks, pairs.b[pair_of_step], frame)
    d = np.hypot(tracks.x[ra] - tracks.x[rb], tracks.y[ra] - tracks.y[rb])
    out.fill(np.inf)
    np.minimum.at(out, pair_of_step, d)
    return out
