"""A picture of one pair's rule reading (``idenet explain --plot``): where the paths meet, the front zones of
the standstills, and each car's TTC per step beside the interval, the thresholds and the label's window."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from idenet_infer.pairs import rows_at
from idenet_infer.tracks import Tracks
from idenet_viz.map_layer import draw_map
from idenet_viz.style import RULE_COLOUR, STOP_LINE_COLOUR, VEHICLE_COLOURS, new_figure, save_figure

#: Metres of map shown around the pair's paths.
MARGIN_M = 12.0
#: TTCs above this are drawn at it (the rule's horizon is 8 s).
TTC_CLIP_S = 15.0


def draw_explanation(fig, explanation, tracks: Tracks, map_path: str | os.PathLike | None = None) -> None:
    """Draw ``explanation`` (an :class:`idenet_train.explain.PairExplanation`) on ``fig``: map and paths on
    top, the TTC timeline below."""
    from matplotlib.patches import Polygon

    e = explanation
    top, bottom = fig.subplots(2, 1, height_ratios=[3, 1.4])
    index = {tid: i for i, tid in enumerate(tracks.ids)}
    frames = e.first_frame + np.arange(e.n_steps)
    rows = rows_at(tracks, np.array([index[t] for t in e.track_ids])[:, None], frames[None, :])  # [2, T]
    x, y = tracks.x[rows], tracks.y[rows]
    handles = draw_map(top, map_path) if map_path is not None else []
    window = e.window
    for k in (0, 1):
        colour = VEHICLE_COLOURS[k]
        top.plot(x[k], y[k], color=colour, lw=1.0, alpha=0.6, label=f"car {e.track_ids[k]}")
        top.plot(x[k, 0], y[k, 0], "o", color=colour, ms=4)
        if window is not None:
            s = slice(window[0], window[1] + 1)
            top.plot(x[k, s], y[k, s], color=colour, lw=3.0, solid_capstyle="round")
    if e.ttc.has_point:
        top.plot(*e.ttc.points.T, "x", color="black", ms=8, mew=2, label="collision point")
    for s in e.stops:
        z = s.zone
        n = np.array([-z.u[1], z.u[0]])
        corners = [z.origin + a * z.u + b * n * z.width / 2 for a, b in ((0, -1), (z.depth, -1), (z.depth, 1), (0, 1))]
        top.add_patch(Polygon(corners, closed=True, fill=True, alpha=0.15, color=STOP_LINE_COLOUR))
        top.plot(*s.stop_position.points.T, color=STOP_LINE_COLOUR, lw=2.5)
    top.update_datalim([(x.min() - MARGIN_M, y.min() - MARGIN_M), (x.max() + MARGIN_M, y.max() + MARGIN_M)])
    top.set_aspect("equal", adjustable="datalim")
    top.autoscale_view()
    top.legend(handles=[*top.get_legend_handles_labels()[0], *handles], loc="best", fontsize=7)
    top.set_xlabel("x (m)")
    top.set_ylabel("y (m)")
    verdict = {1: "positive", 0: "negative", -100: "not sure"}[e.whether]
    top.set_title(f"{Path(e.source).name}: pair {e.track_ids[0]}-{e.track_ids[1]}, rule label {verdict}", fontsize=9)

    steps = np.arange(e.n_steps)
    for k in (0, 1):
        ttc = np.clip(e.ttc.ttc_s[:, k], 0, TTC_CLIP_S)
        bottom.plot(steps, ttc, color=VEHICLE_COLOURS[k], lw=1.0, label=f"TTC car {e.track_ids[k]}")
    interval = np.where(np.isfinite(e.ttc.interval_s), np.clip(e.ttc.interval_s, 0, TTC_CLIP_S), np.nan)
    bottom.plot(steps, interval, color="black", lw=1.5, label="TTC interval")
    for level, style in ((e.config.ttc_positive_s, "--"), (e.config.ttc_negative_s, ":")):
        bottom.axhline(level, color=RULE_COLOUR, ls=style, lw=0.8)
    if window is not None:
        bottom.axvspan(window[0], window[1], color=RULE_COLOUR, alpha=0.2, label="rule window")
    for s in e.stops:
        span = (s.first_frame - e.first_frame, s.last_frame - e.first_frame)
        bottom.axvspan(*span, color=STOP_LINE_COLOUR, alpha=0.1, label=f"car {e.track_ids[s.car]} stands")
    if e.ttc.min_step >= 0:
        bottom.plot(e.ttc.min_step, min(e.ttc.min_interval_s, TTC_CLIP_S), "v", color="black")
    bottom.set_xlim(0, max(e.n_steps - 1, 1))
    bottom.set_ylim(0, TTC_CLIP_S)
    bottom.set_xlabel(f"step ({e.step_ms / 1000:g} s) from frame {e.first_frame}")
    bottom.set_ylabel("s")
    bottom.legend(loc="upper right", fontsize=7, ncols=2)


def plot_explanation(
    explanation, tracks: Tracks, out: str | os.PathLike, map_path: str | os.PathLike | None = None
) -> Path:
    """Write the picture of :func:`draw_explanation` to ``out`` (format from the suffix); returns the path.

    Raises ``ImportError`` with the install hint without matplotlib (or, with a map, without lanelet2).
    """
    fig = new_figure(7.0, 8.0)
    draw_explanation(fig, explanation, tracks, map_path)
    return save_figure(fig, out, dpi=110)
