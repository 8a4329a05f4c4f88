"""Tiny maps written by the tests: Lanelet2 maps in the dataset's convention (lat/lon around (0, 0), projected
with ``UtmProjector(Origin(0, 0))`` to the tracks' metres), and Argoverse 2 map archives (JSON in the
tracks' own frame): what :func:`idenet_train.maps.load_map` reads."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np


def _latlon(x: float, y: float) -> tuple[float, float]:
    import lanelet2
    from lanelet2.projection import UtmProjector

    gps = UtmProjector(lanelet2.io.Origin(0, 0)).reverse(lanelet2.core.BasicPoint3d(x, y, 0.0))
    return gps.lat, gps.lon


class OsmWriter:
    """Collects nodes, ways and relations and writes them as one ``.osm`` file."""

    def __init__(self) -> None:
        self.lines: list[str] = []
        self.next_id = 1000

    def _id(self) -> int:
        self.next_id += 1
        return self.next_id

    def way(self, points: np.ndarray, **tags: str) -> int:
        refs = []
        for x, y in np.asarray(points, dtype=float):
            node = self._id()
            lat, lon = _latlon(x, y)
            self.lines.append(f'<node id="{node}" visible="true" version="1" lat="{lat:.12f}" lon="{lon:.12f}"/>')
            refs.append(node)
        way = self._id()
        body = "".join(f'<nd ref="{r}"/>' for r in refs) + "".join(f'<tag k="{k}" v="{v}"/>' for k, v in tags.items())
        self.lines.append(f'<way id="{way}" visible="true" version="1">{body}</way>')
        return way

    def relation(self, members: list[tuple[str, int, str]], **tags: str) -> int:
        rel = self._id()
        body = "".join(f'<member type="{t}" ref="{r}" role="{role}"/>' for t, r, role in members)
        body += "".join(f'<tag k="{k}" v="{v}"/>' for k, v in tags.items())
        self.lines.append(f'<relation id="{rel}" visible="true" version="1">{body}</relation>')
        return rel

    def lanelet(self, left: np.ndarray, right: np.ndarray) -> int:
        lw = self.way(left, type="line_thin", subtype="solid")
        rw = self.way(right, type="line_thin", subtype="solid")
        return self.relation(
            [("way", lw, "left"), ("way", rw, "right")], type="lanelet", subtype="road", location="urban", one_way="yes"
        )

    def write(self, path: Path) -> Path:
        path.write_text(
            "<?xml version='1.0' encoding='UTF-8'?>\n<osm version='0.6'>\n" + "\n".join(self.lines) + "\n</osm>\n"
        )
        return path


def right_of_way_stop_sign(path: Path, sign: str = "usR1-1", ref_line: str = "virtual") -> Path:
    """The crossing of tests/scenes.py's stop scenes: a northbound minor road (x in [-2, 2]) that yields to
    an eastbound main road (y in [-2, 2]), controlled by a ``right_of_way`` element whose traffic sign is
    ``sign`` and whose reference line, of type ``ref_line``, is :data:`scenes.STOP_LINE` (y = -5). No
    ``stop_line`` way: the FT convention."""
    osm = OsmWriter()
    minor = osm.lanelet(np.array([[-2.0, -40.0], [-2.0, -5.0]]), np.array([[2.0, -40.0], [2.0, -5.0]]))
    main = osm.lanelet(np.array([[-40.0, 2.0], [40.0, 2.0]]), np.array([[-40.0, -2.0], [40.0, -2.0]]))
    stop_at = osm.way(np.array([[-2.0, -5.0], [2.0, -5.0]]), type=ref_line)
    sign_way = osm.way(np.array([[3.0, -6.0], [3.5, -6.0]]), type="traffic_sign", subtype=sign)
    osm.relation(
        [
            ("way", stop_at, "ref_line"),
            ("way", sign_way, "refers"),
            ("relation", main, "right_of_way"),
            ("relation", minor, "yield"),
        ],
        type="regulatory_element",
        subtype="right_of_way",
    )
    return osm.write(path)


def argoverse2_archive(
    path: Path, lanes: list[tuple[np.ndarray, np.ndarray, str | None, str | None]], areas: list[np.ndarray]
) -> Path:
    """An Argoverse 2 ``log_map_archive_*.json``: one lane segment per ``(left, right, left_mark, right_mark)``
    ([K, 2] boundaries in metres, marking types such as ``SOLID_WHITE`` or ``NONE``) and one drivable area
    per open outline ([K, 2]); what the format holds beyond that is left out."""

    def line(points: np.ndarray) -> list[dict]:
        return [{"x": float(x), "y": float(y), "z": 0.0} for x, y in points]

    segments = {
        str(100 + i): {
            "id": 100 + i,
            "left_lane_boundary": line(left),
            "right_lane_boundary": line(right),
            "left_lane_mark_type": left_mark,
            "right_lane_mark_type": right_mark,
            "lane_type": "VEHICLE",
            "is_intersection": False,
        }
        for i, (left, right, left_mark, right_mark) in enumerate(lanes)
    }
    drivable = {str(900 + i): {"id": 900 + i, "area_boundary": line(a)} for i, a in enumerate(areas)}
    archive = {"lane_segments": segments, "drivable_areas": drivable, "pedestrian_crossings": {}}
    path.write_text(json.dumps(archive))
    return path
