"""Lanelet2 maps of the INTERACTION scenarios: stop lines (for the stop-sign labelling rule) and lane
boundaries (for plots).

The dataset's ``.osm`` maps store lat/lon around (0, 0); projecting them with
``UtmProjector(Origin(0, 0))`` gives exactly the metric frame of the track files, so map and tracks can be
compared without any offset (``tests/test_maps.py`` checks this on real data).

Front zone (the paper's "front zone" of a vehicle stopped at a stop sign is not defined geometrically; this
is our definition). A vehicle standing still counts as *stopped at a stop line* when the ray from its centre
along its heading meets a stop-line segment within ``reach`` metres. Its front zone is the rectangle that
starts where that ray meets the line and extends ``depth`` metres further along the heading, ``width``
metres wide, centred on the ray::

        depth (10 m)
      <------------>
      +------------+   ^
      |   front    |   | width (4 m)
    ==|== zone     |   v          == stop line
      +------------+
    [car]->

It is the stretch of road directly ahead of the stopped car that it must cross first, i.e. the area that
a waiting car lets clear. Using the car's own heading (instead of the line's normal) keeps the zone in the
car's lane even where one long stop line spans several approach lanes, as in GL and MA.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np


@dataclass(frozen=True)
class StopZone:
    """One stop line (a polyline, ``points`` [K, 2] in metres); front zones are built from it per stop."""

    id: int
    points: np.ndarray

    @property
    def segments(self) -> np.ndarray:
        """[K-1, 2, 2] consecutive point pairs."""
        return np.stack([self.points[:-1], self.points[1:]], axis=1)


@dataclass(frozen=True)
class Polyline:
    """A lane boundary of the map: its line-string id, its ``type`` tag (e.g. ``line_thin``) and points."""

    id: int
    kind: str
    points: np.ndarray


@dataclass(frozen=True)
class ScenarioMap:
    """What the labeller and the plots need of a map."""

    source: str
    stop_zones: tuple[StopZone, ...]
    lane_boundaries: tuple[Polyline, ...]


@dataclass(frozen=True)
class FrontZone:
    """Rectangle ``origin + a*u + b*n`` with ``0 <= a <= depth`` and ``|b| <= width / 2`` (``n`` ⟂ ``u``)."""

    origin: np.ndarray  # [2]
    u: np.ndarray  # [2] unit heading of the stopped car
    depth: float
    width: float

    def _local(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        dx, dy = x - self.origin[0], y - self.origin[1]
        return dx * self.u[0] + dy * self.u[1], -dx * self.u[1] + dy * self.u[0]

    def contains(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Whether each point lies inside the zone (vectorised)."""
        a, b = self._local(x, y)
        return (a >= 0) & (a <= self.depth) & (np.abs(b) <= self.width / 2)

    def distance(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Euclidean distance of each point to the zone (0 inside)."""
        a, b = self._local(x, y)
        da = np.maximum(np.maximum(-a, a - self.depth), 0.0)
        db = np.maximum(np.abs(b) - self.width / 2, 0.0)
        return np.hypot(da, db)


def distance_to_stop_line(
    zones: tuple[StopZone, ...] | list[StopZone], x: np.ndarray, y: np.ndarray, psi: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """For each pose, the distance along its heading to the nearest stop-line crossing, and that line's
    index in ``zones`` (``inf`` and -1 where the heading ray meets no stop line). Vectorised over poses and
    segments."""
    n = len(x)
    best = np.full(n, np.inf)
    which = np.full(n, -1, dtype=np.int64)
    if not zones or n == 0:
        return best, which
    seg = np.concatenate([z.segments for z in zones])  # [M, 2, 2]
    owner = np.concatenate([np.full(len(z.segments), i) for i, z in enumerate(zones)])
    ux, uy = np.cos(psi)[:, None], np.sin(psi)[:, None]
    px, py = seg[None, :, 0, 0], seg[None, :, 0, 1]
    ex, ey = seg[None, :, 1, 0] - px, seg[None, :, 1, 1] - py
    wx, wy = px - x[:, None], py - y[:, None]
    # Solve (x, y) + t*u = p + s*e  ->  t = cross(w, e) / cross(u, e),  s = cross(w, u) / cross(u, e)
    den = ux * ey - uy * ex
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (wx * ey - wy * ex) / den
        s = (wx * uy - wy * ux) / den
    hit = (np.abs(den) > 1e-9) & (t >= 0) & (s >= 0) & (s <= 1)
    t = np.where(hit, t, np.inf)
    j = np.argmin(t, axis=1)
    best = t[np.arange(n), j]
    which = np.where(np.isfinite(best), owner[j], -1)
    return best, which


def front_zone(x: float, y: float, psi: float, ahead_m: float, depth: float, width: float) -> FrontZone:
    """The front zone of a car at (x, y) heading ``psi`` whose heading ray meets its stop line ``ahead_m``
    metres ahead (see the module docstring)."""
    u = np.array([np.cos(psi), np.sin(psi)])
    return FrontZone(origin=np.array([x, y]) + ahead_m * u, u=u, depth=depth, width=width)


def load_map(path: str | os.PathLike) -> ScenarioMap:
    """Load a scenario's ``.osm`` map in the tracks' metric frame; stop lines are the ``stop_line`` line
    strings plus the stop lines of ``all_way_stop`` regulatory elements, each once."""
    import lanelet2  # a train extra: imported here so that the labelling rules import without it
    from lanelet2.projection import UtmProjector

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such map file")
    lmap = lanelet2.io.load(str(path), UtmProjector(lanelet2.io.Origin(0, 0)))

    def tag(obj: object, key: str) -> str:
        attrs = obj.attributes  # type: ignore[attr-defined]
        return str(attrs[key]) if key in attrs else ""

    def points(ls: object) -> np.ndarray:
        return np.array([(p.x, p.y) for p in ls], dtype=np.float64)  # type: ignore[attr-defined]

    lines = {ls.id: ls for ls in lmap.lineStringLayer if tag(ls, "type") == "stop_line"}
    for reg in lmap.regulatoryElementLayer:
        if tag(reg, "subtype") == "all_way_stop":
            for ls in reg.stopLines():
                lines.setdefault(ls.id, ls)
    stops = tuple(StopZone(id=int(i), points=points(ls)) for i, ls in sorted(lines.items()) if len(ls) >= 2)

    bounds: dict[int, Polyline] = {}
    for ll in lmap.laneletLayer:
        for ls in (ll.leftBound, ll.rightBound):
            if ls.id not in bounds:
                bounds[ls.id] = Polyline(id=int(ls.id), kind=tag(ls, "type"), points=points(ls))
    boundaries = tuple(bounds[i] for i in sorted(bounds))
    return ScenarioMap(source=str(path), stop_zones=stops, lane_boundaries=boundaries)
