"""Lanelet2 maps of the INTERACTION scenarios: stop lines (for the stop-sign labelling rule) and lane
boundaries (for plots); and Argoverse 2 vector maps (``log_map_archive_<id>.json``), which hold lanes but
no stop lines, so on them the stop rule labels nothing.

The dataset's ``.osm`` maps store lat/lon around (0, 0); projecting them with
``UtmProjector(Origin(0, 0))`` gives exactly the metric frame of the track files, so map and tracks can be
compared without any offset (``tests/test_maps.py`` checks this on real data).

Front zone (the paper's "front zone" of a vehicle stopped at a stop sign is not defined geometrically; this
is our definition). A vehicle standing still counts as *stopped at a stop line* when the ray from its centre
along its heading meets a stop-line segment within ``reach`` metres. Its front zone is the rectangle that
starts where that ray meets the line and extends ``depth`` metres further along the heading, ``width``
metres wide, centred on the ray::

        depth (20 m)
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

from idenet_infer.errors import IdenetError

#: Traffic-sign subtypes that oblige a car to stop (the paper's "stop sign"): the US MUTCD stop sign of the
#: INTERACTION maps and the German Zeichen 206. Any other sign whose subtype or ``sign_type`` names "stop"
#: counts too, so a user's map in another convention is read as well.
STOP_SIGNS = frozenset({"usR1-1", "de206"})
#: Yield signs (US R1-2, German Zeichen 205): read only with ``load_map(yield_signs=True)`` (docs/LABELS.md).
YIELD_SIGNS = frozenset({"usR1-2", "de205"})

#: Where a stop position came from: a ``stop_line`` line string, the reference line of a regulatory element
#: with a stop (or yield) sign, or, where such an element has no reference line, the end of its yielding
#: lanelets.
STOP_SOURCES = ("stop_line", "sign_ref_line", "yield_lanelet_end")


class MapError(IdenetError):
    """A map file that cannot be read as a Lanelet2 map; the message names the file."""


@dataclass(frozen=True)
class StopZone:
    """One stop position (a polyline, ``points`` [K, 2] in metres) and its source (:data:`STOP_SOURCES`);
    front zones are built from it per stop."""

    id: int
    points: np.ndarray
    source: str = "stop_line"

    @property
    def segments(self) -> np.ndarray:
        """[K-1, 2, 2] consecutive point pairs."""
        return np.stack([self.points[:-1], self.points[1:]], axis=1)


@dataclass(frozen=True)
class Polyline:
    """A lane boundary of the map and its points: a Lanelet2 line string's id and ``type`` tag (e.g.
    ``line_thin``), or an Argoverse 2 lane segment's or drivable area's id and its marking (both sides of a
    lane share its id)."""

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


def _sign_kind(sign: object, yield_signs: bool) -> str | None:
    """``"stop"``, ``"yield"`` (only when ``yield_signs``) or None for a traffic-sign line string."""
    attrs = sign.attributes  # type: ignore[attr-defined]
    names = {str(attrs[k]) for k in ("subtype", "sign_type") if k in attrs}
    if names & STOP_SIGNS or any("stop" in n.lower() for n in names):
        return "stop"
    if yield_signs and (names & YIELD_SIGNS or any("yield" in n.lower() for n in names)):
        return "yield"
    return None


def load_map(path: str | os.PathLike, *, yield_signs: bool = False) -> ScenarioMap:
    """Load a scenario's ``.osm`` map in the tracks' metric frame with every stop position, each once:

    * ``stop_line`` line strings;
    * the reference lines (``ref_line``) of every regulatory element that refers to a stop sign
      (:data:`STOP_SIGNS`; ``all_way_stop`` and ``right_of_way`` alike: FT's stop signs stop cars at virtual
      or pedestrian-marking lines, not at ``stop_line`` ways), and with ``yield_signs`` also of yield signs;
    * where such an element has no reference line, the end of each of its yielding lanelets.

    A ``.json`` file is read as an Argoverse 2 vector map (:func:`load_argoverse2_map`) instead.

    Raises :class:`MapError` (naming the file) for a file Lanelet2 cannot parse, ``FileNotFoundError`` for a
    missing one. A map without stop positions is valid: the stop rule then labels nothing.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such map file")
    if is_argoverse2_map(path):
        return load_argoverse2_map(path)
    import lanelet2  # a train extra: imported here so that the labelling rules import without it
    from lanelet2.projection import UtmProjector

    try:
        lmap = lanelet2.io.load(str(path), UtmProjector(lanelet2.io.Origin(0, 0)))
    except RuntimeError as err:
        reason = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise MapError(f"{path}: not a readable Lanelet2 map ({reason})") from None

    def tag(obj: object, key: str) -> str:
        attrs = obj.attributes  # type: ignore[attr-defined]
        return str(attrs[key]) if key in attrs else ""

    def points(ls: object) -> np.ndarray:
        return np.array([(p.x, p.y) for p in ls], dtype=np.float64)  # type: ignore[attr-defined]

    found: dict[int, tuple[str, np.ndarray]] = {}
    for ls in lmap.lineStringLayer:
        if tag(ls, "type") == "stop_line":
            found[int(ls.id)] = ("stop_line", points(ls))
    for reg in lmap.regulatoryElementLayer:
        params = reg.parameters
        signs = [s for s in (params["refers"] if "refers" in params else []) if hasattr(s, "attributes")]  # noqa: SIM401 (no .get)
        if not any(_sign_kind(s, yield_signs) for s in signs):
            continue
        ref_lines = list(params["ref_line"]) if "ref_line" in params else []
        for ls in ref_lines:
            found.setdefault(int(ls.id), ("sign_ref_line", points(ls)))
        if not ref_lines:
            for ll in params["yield"] if "yield" in params else []:  # noqa: SIM401 (no .get)
                end = np.array([points(ll.leftBound)[-1], points(ll.rightBound)[-1]])
                found.setdefault(-int(ll.id), ("yield_lanelet_end", end))
    stops = tuple(StopZone(id=i, points=pts, source=src) for i, (src, pts) in sorted(found.items()) if len(pts) >= 2)

    bounds: dict[int, Polyline] = {}
    for ll in lmap.laneletLayer:
        for ls in (ll.leftBound, ll.rightBound):
            if ls.id not in bounds:
                bounds[ls.id] = Polyline(id=int(ls.id), kind=tag(ls, "type"), points=points(ls))
    boundaries = tuple(bounds[i] for i in sorted(bounds))
    return ScenarioMap(source=str(path), stop_zones=stops, lane_boundaries=boundaries)


def is_argoverse2_map(path: str | os.PathLike) -> bool:
    """Whether ``path`` names an Argoverse 2 vector map (``.json``) rather than a Lanelet2 one."""
    return Path(path).suffix.lower() == ".json"


#: Argoverse 2 lane marking types that are no painted line (drawn as virtual boundaries).
AV2_UNMARKED = frozenset({"NONE", "UNKNOWN"})


def load_argoverse2_map(path: str | os.PathLike) -> ScenarioMap:
    """An Argoverse 2 ``log_map_archive_<id>.json`` in its scenario's city frame (the tracks' own): each
    lane segment's left and right boundaries (kind: the marking type in lower case, ``virtual`` where
    unmarked) and each drivable area's outline (``road_border``). The format holds no stop lines or signs,
    so ``stop_zones`` is empty. Raises :class:`MapError` naming the file for anything else."""
    import json

    path = Path(path)
    try:
        archive = json.loads(path.read_bytes())
        bounds: list[Polyline] = []
        for lane in archive["lane_segments"].values():
            for side in ("left", "right"):
                mark = str(lane[f"{side}_lane_mark_type"]).upper()  # a null mark reads "NONE": unmarked
                kind = "virtual" if mark in AV2_UNMARKED else mark.lower()
                bounds.append(Polyline(int(lane["id"]), kind, _av2_points(lane[f"{side}_lane_boundary"])))
        for area in archive["drivable_areas"].values():
            outline = _av2_points(area["area_boundary"])
            bounds.append(Polyline(int(area["id"]), "road_border", np.concatenate([outline, outline[:1]])))
    # JSON that is no archive: bad syntax, a missing key, a value of the wrong type, a number beyond float or
    # nesting beyond Python's stack
    except (ValueError, TypeError, KeyError, AttributeError, OverflowError, RecursionError) as err:
        reason = f"missing {err}" if isinstance(err, KeyError) else (str(err).splitlines() or [type(err).__name__])[0]
        raise MapError(f"{path}: not an Argoverse 2 map archive ({reason[:120]})") from None
    return ScenarioMap(source=str(path), stop_zones=(), lane_boundaries=tuple(bounds))


def _av2_points(line: list) -> np.ndarray:
    """[K, 2] metres of an archive's polyline (``[{"x":, "y":, "z":}, ...]``); ``ValueError`` for a point
    that is not finite (JSON allows NaN and Infinity) or a polyline without points."""
    points = np.array([(float(p["x"]), float(p["y"])) for p in line], dtype=np.float64).reshape(-1, 2)
    if not len(points):
        raise ValueError("a polyline without points")
    if not np.isfinite(points).all():
        raise ValueError("a point that is not finite")
    return points


def stop_sources(stop_zones: tuple[StopZone, ...] | list[StopZone]) -> dict[str, int]:
    """How many stop positions each source (:data:`STOP_SOURCES`) gave."""
    return {src: sum(z.source == src for z in stop_zones) for src in STOP_SOURCES}
