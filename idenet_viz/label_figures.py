"""The figures of docs/LABELS.md that show the rule labels themselves (labels v2, issue 11):

* ``front_zone_offsets.png``: where other cars cross a waiting car's heading, per scenario (the data that
  sizes the front zone's depth), with the old 10 m and the new 20 m depth;
* ``front_zones_real_stops.png``: front zones of real waits in GL ``vehicle_tracks_000`` on the map, with
  the places where the other cars crossed the waiting cars' heading during the waits;
* ``no_start_<scenario>_<recording>_<A>-<B>.png``: ``idenet explain --plot`` of two TTC positives without
  the paper's ``l_start`` (one car through its point before both are within 20 m).

Rerun: ``python -m idenet_viz.label_figures --data ../shared/interaction --out docs/figures`` (about a
minute on 2 cores; needs the train and viz extras).
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import numpy as np

from idenet_viz.analysis import _save  # one way to write a figure (dpi, parent folders)
from idenet_viz.style import STOP_LINE_COLOUR, VEHICLE_COLOURS, new_figure

#: 2 m bins from 3 m behind the stop position to 60 m beyond it.
BINS_M = np.arange(-3.0, 61.0, 2.0)


def plot_zone_offsets(
    offsets: dict[str, np.ndarray], out: str | os.PathLike, depth_m: float, old_depth_m: float
) -> Path:
    """Histogram per scenario of :func:`idenet_train.zone_offsets.scenario_offsets`, with both depths marked."""
    from idenet_infer.layout import short_name

    names = list(offsets)
    fig = new_figure(7.0, 1.6 * len(names) + 0.6)
    axes = np.atleast_1d(fig.subplots(len(names), 1, sharex=True))
    for ax, name in zip(axes, names, strict=True):
        values = offsets[name]
        ax.hist(values, bins=BINS_M, color="#7f7f7f")
        ax.axvline(old_depth_m, color=STOP_LINE_COLOUR, ls=":", lw=1.2, label=f"old depth {old_depth_m:g} m")
        ax.axvline(depth_m, color=STOP_LINE_COLOUR, lw=1.5, label=f"depth {depth_m:g} m")
        inside = np.mean((values >= 0) & (values <= depth_m)) if len(values) else 0.0
        old = np.mean((values >= 0) & (values <= old_depth_m)) if len(values) else 0.0
        ax.set_title(
            f"{short_name(name)}: {len(values)} crossings; within {old_depth_m:g} m {old:.0%}, within "
            f"{depth_m:g} m {inside:.0%}",
            fontsize=8,
            loc="left",
        )
        ax.set_ylabel("crossings")
    axes[0].legend(fontsize=7, loc="upper right")
    axes[-1].set_xlabel("where another car crosses the waiting car's heading: m beyond the stop position")
    return _save(fig, out)


def plot_front_zones(tracks, stop_zones, map_path, out: str | os.PathLike, depth_m: float, old_depth_m: float) -> Path:
    """Front zones (old depth dashed, new depth filled) of every wait longer than the stop rule's 3 s in
    ``tracks``, on the map, with the points where other cars crossed each waiting car's heading."""
    from matplotlib.patches import Polygon

    from idenet_infer.pairs import rows_at
    from idenet_train.labels import LabelConfig
    from idenet_train.maps import front_zone
    from idenet_train.zone_offsets import event_offsets, waits
    from idenet_viz.map_layer import draw_map

    config = LabelConfig()
    fig = new_figure(8.0, 6.5)
    ax = fig.subplots()
    handles = draw_map(ax, map_path)
    corners_all = []
    events = waits(tracks, stop_zones, config)
    for ev in events:
        r = rows_at(tracks, np.int64(ev.track), np.int64(ev.first_frame))
        for depth, style in ((depth_m, {"alpha": 0.12, "fill": True}), (old_depth_m, {"fill": False, "ls": "--"})):
            z = front_zone(tracks.x[r], tracks.y[r], tracks.psi_rad[r], ev.ahead_m, depth, config.front_zone_width_m)
            n = np.array([-z.u[1], z.u[0]]) * z.width / 2
            corners = np.array([z.origin - n, z.origin + z.depth * z.u - n, z.origin + z.depth * z.u + n, z.origin + n])
            corners_all.append(corners)
            ax.add_patch(Polygon(corners, closed=True, color=STOP_LINE_COLOUR, lw=0.8, **style))
        ax.plot(tracks.x[r], tracks.y[r], "s", color=VEHICLE_COLOURS[1], ms=3)
        # where the others crossed this car's heading during the wait
        one = event_offsets(tracks, ev)
        u = np.array([np.cos(tracks.psi_rad[r]), np.sin(tracks.psi_rad[r])])
        origin = np.array([tracks.x[r], tracks.y[r]]) + ev.ahead_m * u
        pts = origin[None] + one[:, None] * u[None]
        ax.plot(pts[:, 0], pts[:, 1], ".", color=VEHICLE_COLOURS[0], ms=3)
    if corners_all:
        c = np.concatenate(corners_all)
        ax.update_datalim([c.min(axis=0) - 15, c.max(axis=0) + 15])
    ax.set_aspect("equal", adjustable="datalim")
    ax.autoscale_view()
    ax.set_title(
        f"{Path(tracks.source).parent.name} {Path(tracks.source).name}: front zones of {len(events)} waits > 3 s "
        f"({depth_m:g} m filled, {old_depth_m:g} m dashed)\norange: other cars crossing a waiting car's heading "
        "during its wait; squares: the waiting cars",
        fontsize=8,
    )
    ax.legend(handles=handles, fontsize=7, loc="lower right")
    return _save(fig, out)


def no_start_pairs(tracks, stop_zones, count: int = 1) -> list[tuple[str, str]]:
    """TTC positives labelled by the TTC rule without the paper's ``l_start`` whose window length is
    nearest the median of such windows in the recording (representative ones), ``count`` of them."""
    from idenet_train.labels import RULE_TTC, START_SOON, LabelConfig, label_pairs

    rules = label_pairs(tracks, stop_zones, LabelConfig())
    ttc = rules.ttc
    pick = np.flatnonzero((ttc.start_kind == START_SOON) & (rules.rules == RULE_TTC))
    if not len(pick):
        return []
    length = ttc.end[pick] - ttc.start[pick] + 1
    order = pick[np.argsort(np.abs(length - np.median(length)), kind="stable")][:count]
    ids = tracks.ids
    return [(ids[rules.pairs.a[i]], ids[rules.pairs.b[i]]) for i in order]


def main(argv: list[str] | None = None) -> None:
    from idenet_infer.layout import map_path, recording_name, recordings, resolve_root, short_name
    from idenet_infer.tracks import load_tracks
    from idenet_train.explain import explain_pair
    from idenet_train.labels import LabelConfig
    from idenet_train.maps import load_map
    from idenet_train.zone_offsets import scenario_offsets
    from idenet_viz.explain_plot import plot_explanation

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=None)
    parser.add_argument("--out", type=Path, default=Path("docs/figures"))
    args = parser.parse_args(argv)
    root = resolve_root(args.data)
    depth, old = LabelConfig().front_zone_depth_m, 10.0

    offsets = scenario_offsets(root)
    print(plot_zone_offsets(offsets, args.out / "front_zone_offsets.png", depth, old))
    for name, v in offsets.items():
        q = np.percentile(v, [10, 25, 50, 75, 90]) if len(v) else []
        print(f"  {short_name(name)}: {len(v)} crossings, percentiles 10/25/50/75/90 {np.round(q, 1).tolist()} m")

    def first(scenario: str) -> Path:  # .csv or .csv.gz, as the dataset's layout holds it
        found = [p for p in recordings(root, scenario) if recording_name(p) == "vehicle_tracks_000"]
        if not found:
            raise SystemExit(f"error: {root}: no {scenario} vehicle_tracks_000 recording")
        return found[0]

    gl = "DR_USA_Intersection_GL"
    tracks = load_tracks(first(gl))
    gl_map = map_path(root, gl)
    print(
        plot_front_zones(
            tracks, load_map(gl_map).stop_zones, gl_map, args.out / "front_zones_real_stops.png", depth, old
        )
    )

    for scenario in ("DR_USA_Intersection_MA", "DR_USA_Roundabout_FT"):
        path = first(scenario)
        tracks = load_tracks(path)
        mp = map_path(root, scenario)
        zones = load_map(mp).stop_zones if mp is not None else ()
        for a, b in no_start_pairs(tracks, zones):
            out = args.out / f"no_start_{short_name(scenario)}_000_{a}-{b}.png"
            print(
                plot_explanation(explain_pair(tracks, (a, b), zones), tracks, out, mp),
                f"(idenet explain {path} --pair {a}-{b})",
            )


if __name__ == "__main__":
    main()
