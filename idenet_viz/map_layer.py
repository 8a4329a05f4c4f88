"""The map under a pair picture (Lanelet2, or Argoverse 2): lane boundaries and stop lines, read with
``idenet_train.maps``.

Maps are cached per file because one recording's pairs all share a map and parsing an ``.osm`` costs far
more than drawing it.
"""

from __future__ import annotations

import os
from functools import lru_cache
from pathlib import Path

from idenet_viz.style import LANE_COLOUR, ROAD_BORDER_COLOUR, STOP_LINE_COLOUR

MAP_HINT = "drawing a Lanelet2 map needs lanelet2: pip install 'idenet[viz]'"
#: Line-string types drawn as the road's edge (heavier) rather than as a lane marking.
BORDER_KINDS = frozenset({"curbstone", "road_border", "guard_rail", "fence", "wall"})


def load_scenario_map(path: str | os.PathLike):  # -> idenet_train.maps.ScenarioMap
    """The map's stop lines and lane boundaries (cached per file); ``ImportError`` with the install hint
    for a Lanelet2 map without lanelet2 (an Argoverse 2 archive is JSON)."""
    return _load(str(Path(path)))


@lru_cache(maxsize=8)
def _load(path: str):
    from idenet_train.maps import is_argoverse2_map, load_map

    if not is_argoverse2_map(path):  # an Argoverse 2 map is JSON: no lanelet2 needed
        try:
            import lanelet2  # noqa: F401  (load_map needs it; fail here with the install hint)
        except ImportError:
            raise ImportError(MAP_HINT) from None
    return load_map(path)


#: A position farther than about this (m) from every lane boundary of a map lies off it (lanes are 3-4 m
#: wide; the grid of :func:`off_map_share` counts 4-6 m as near).
MAP_NEAR_M = 4.0
_CELL_M = MAP_NEAR_M / 2
#: Above this share of positions off the map, the map is taken for another scenario's. On the five
#: scenarios' vehicle_tracks_000 the own map leaves 0.000-0.014 off and each of the other four 0.137-0.720.
WRONG_MAP_SHARE = 0.10
#: The same for an Argoverse 2 archive, which is cropped around its scenario so that tracks run off its
#: edges: the real scenario's own archive leaves 0.088 off, another place's archive all of them.
WRONG_AV2_MAP_SHARE = 0.50


def wrong_map_share(map_path: str | os.PathLike) -> float:
    """The share of positions off ``map_path`` above which it is taken for another scenario's map."""
    from idenet_train.maps import is_argoverse2_map

    return WRONG_AV2_MAP_SHARE if is_argoverse2_map(map_path) else WRONG_MAP_SHARE


def wrong_map_warning(map_path: str | os.PathLike, x, y) -> str | None:
    """The warning for a map off whose lanes more of the positions ``x``, ``y`` lie than
    :func:`wrong_map_share` allows (another scenario's map), else None: what ``idenet-tag --plot`` and
    ``idenet explain`` print before that map's stop lines decide a rule window."""
    off = off_map_share(map_path, x, y)
    if off <= wrong_map_share(map_path):
        return None
    return f"{off:.0%} of the positions lie off the lanes of {map_path}: is it this recording's map?"


def off_map_share(map_path: str | os.PathLike, x, y) -> float:
    """The share of positions ``x``, ``y`` (m, the tracks' frame) farther than about :data:`MAP_NEAR_M`
    from every lane boundary of the map: near 0 on the recording's own map, large on another scenario's
    (the INTERACTION maps share one local frame, so their extents overlap; nothing else would say so, and
    that map's stop lines would silently decide the rule windows drawn)."""
    import numpy as np

    lines = [b.points for b in load_scenario_map(map_path).lane_boundaries if len(b.points)]
    if not lines or not len(x):
        return 0.0
    dense = []
    for line in lines:  # vertices of a straight boundary may lie far apart: points every metre along it
        steps = np.linalg.norm(np.diff(line, axis=0), axis=1)
        s = np.concatenate([[0.0], np.cumsum(steps)])
        at = np.linspace(0.0, s[-1], max(2, int(s[-1]) + 2))
        dense.append(np.stack([np.interp(at, s, line[:, 0]), np.interp(at, s, line[:, 1])], axis=1))
    cells = np.unique(np.floor(np.concatenate(dense) / _CELL_M).astype(np.int64), axis=0)
    near = {(int(i + di), int(j + dj)) for i, j in cells for di in (-2, -1, 0, 1, 2) for dj in (-2, -1, 0, 1, 2)}
    ci, cj = (np.floor(np.asarray(v, dtype=np.float64) / _CELL_M).astype(np.int64) for v in (x, y))
    off = [(i, j) not in near for i, j in zip(ci.tolist(), cj.tolist(), strict=True)]
    return float(np.mean(off))


def draw_map(ax, map_path: str | os.PathLike) -> list:
    """Draw the map's lane boundaries and stop lines on ``ax``; returns legend handles for what was drawn.

    Raises ``FileNotFoundError`` for a missing file and ``ImportError`` (with the install hint) for a
    Lanelet2 map without lanelet2.
    """
    from matplotlib.collections import LineCollection
    from matplotlib.lines import Line2D

    scenario_map = load_scenario_map(map_path)
    borders = [b.points for b in scenario_map.lane_boundaries if b.kind in BORDER_KINDS]
    virtual = [b.points for b in scenario_map.lane_boundaries if b.kind == "virtual"]
    lanes = [b.points for b in scenario_map.lane_boundaries if b.kind not in BORDER_KINDS | {"virtual"}]
    stops = [z.points for z in scenario_map.stop_zones]
    styles = (
        (virtual, {"colors": LANE_COLOUR, "linewidths": 0.5, "linestyles": ":", "zorder": 1}),
        (lanes, {"colors": LANE_COLOUR, "linewidths": 0.8, "zorder": 1}),
        (borders, {"colors": ROAD_BORDER_COLOUR, "linewidths": 1.2, "zorder": 1}),
        (stops, {"colors": STOP_LINE_COLOUR, "linewidths": 2.0, "zorder": 2}),
    )
    for lines, style in styles:  # autolim off: the pair, not the whole map, sets the view
        ax.add_collection(LineCollection(lines, **style), autolim=False)
    handles = [Line2D([], [], color=LANE_COLOUR, lw=0.8, label="lane boundary")]
    if stops:
        handles.append(Line2D([], [], color=STOP_LINE_COLOUR, lw=2.0, label="stop line"))
    return handles
