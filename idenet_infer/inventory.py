"""What a recording holds before tagging: its tracks, its co-present vehicle pairs, and which requested
pairs can be tagged (each one that cannot with its reason), so one bad pair never stops the others."""

from __future__ import annotations

from collections.abc import Iterable

from idenet_infer.errors import IdenetError
from idenet_infer.pairs import Pairs, co_present_pairs, pairs_by_ids, track_frame_ranges
from idenet_infer.tracks import Tracks

TRACK_COLUMNS = ("track_id", "agent_type", "vehicle", "first_frame", "last_frame", "n_frames")
PAIR_COLUMNS = ("track_id_1", "track_id_2", "first_frame", "last_frame", "n_frames")


def track_rows(tracks: Tracks) -> list[dict]:
    """One row per track (:data:`TRACK_COLUMNS`), frames in the input's own ids."""
    first, last = track_frame_ranges(tracks)
    kinds = tracks.agent_type[tracks.segments[:, 0]]
    vehicle = tracks.is_vehicle
    return [
        {
            "track_id": tid,
            "agent_type": str(kinds[i]),
            "vehicle": bool(vehicle[i]),
            "first_frame": int(tracks.input_frames(first[i])),
            "last_frame": int(tracks.input_frames(last[i])),
            "n_frames": int(last[i] - first[i] + 1),
        }
        for i, tid in enumerate(tracks.ids)
    ]


def pair_rows(tracks: Tracks, min_overlap_frames: int) -> list[dict]:
    """One row per co-present vehicle pair (:data:`PAIR_COLUMNS`): the pairs ``--pairs`` can name."""
    pairs = co_present_pairs(tracks, min_overlap_frames)
    last = pairs.first_frame + pairs.n_frames - 1
    return [
        {
            "track_id_1": tracks.ids[int(pairs.a[i])],
            "track_id_2": tracks.ids[int(pairs.b[i])],
            "first_frame": int(tracks.input_frames(pairs.first_frame[i])),
            "last_frame": int(tracks.input_frames(last[i])),
            "n_frames": int(pairs.n_frames[i]),
        }
        for i in range(len(pairs))
    ]


def _key(tracks: Tracks) -> dict[str, object]:
    """The ids by their text, so ``"45"`` (a command line), ``45`` and ``45.0`` all name track 45."""
    return {str(i): i for i in tracks.ids}


def _normal(value: object) -> str:
    if isinstance(value, float) and value.is_integer():
        return str(int(value))
    return str(value).strip()


def usable_pairs(
    tracks: Tracks, wanted: Iterable[tuple[object, object]], min_frames: int, min_overlap_s: float
) -> tuple[Pairs, list[tuple[object, object, str]]]:
    """The requested pairs that can be tagged, and ``(id1, id2, reason)`` for each that cannot (an
    unknown track, a track paired with itself, too few common frames, or a pair named before in either
    order: one row per pair).

    Raises :class:`~idenet_infer.errors.IdenetError` when no pair can be tagged, with every pair's reason
    (the first five): a user who named several learns at once what is wrong with each.
    """
    if isinstance(wanted, (str, bytes)):  # "12-15" would iterate as the characters "1", "2", ...
        raise IdenetError(f"pairs is text ({wanted!r}); give (track_id_1, track_id_2) tuples, e.g. [(12, 15)]")
    by_text = _key(tracks)
    position = {tid: i for i, tid in enumerate(tracks.ids)}
    first, last = track_frame_ranges(tracks)
    good: list[tuple[object, object]] = []
    bad: list[tuple[object, object, str]] = []
    named: set[tuple[int, int]] = set()  # a pair is tagged once, whichever order it is named in
    for item in wanted:
        a, b = _two_ids(item)
        ids = [by_text.get(_normal(v), v) for v in (a, b)]
        unknown = [v for v, i in zip((a, b), ids, strict=True) if i not in position]
        if unknown:
            reason = f"track {unknown[0]} is not in {tracks.source}"
            bad.append((a, b, reason))
            continue
        i, j = position[ids[0]], position[ids[1]]
        if i == j or (min(i, j), max(i, j)) in named:
            reason = f"pairs track {a} with itself" if i == j else f"pair {a}-{b} is named before"
            bad.append((a, b, reason))
            continue
        named.add((min(i, j), max(i, j)))
        shared = int(min(last[i], last[j]) - max(first[i], first[j]) + 1)
        if shared < min_frames:
            reason = (
                f"tracks {a} and {b} share {max(shared, 0)} frames, fewer than the {min_frames} of "
                f"--min-overlap {min_overlap_s:g} s"
            )
            bad.append((a, b, reason))
            continue
        good.append((ids[0], ids[1]))
    if not good:
        reasons = [reason for _, _, reason in bad]
        if len(reasons) > 1:
            more = f"; and {len(reasons) - 5} more" if len(reasons) > 5 else ""
            raise IdenetError(f"none of the {len(reasons)} pairs can be tagged: {'; '.join(reasons[:5])}{more}")
        raise IdenetError(reasons[0] if reasons else "no pairs given")
    return pairs_by_ids(tracks, good, min_frames), bad


def _two_ids(item: object) -> tuple[object, object]:
    """``item`` as the two ids of a pair: a two-item sequence that is not text (a lone ``("12", "15")``
    given as ``pairs`` iterates as the pairs "12" and "15", which would read as tracks 1-2 and 1-5)."""
    if not isinstance(item, (str, bytes)):
        try:
            a, b = item  # type: ignore[misc]
            return a, b
        except (TypeError, ValueError):
            pass
    raise IdenetError(f"pairs: each item is a (track_id_1, track_id_2) pair, got {item!r}; one pair is [(a, b)]")


__all__ = ["PAIR_COLUMNS", "TRACK_COLUMNS", "pair_rows", "track_rows", "usable_pairs"]
