"""Per-pair pictures and animations of IDE-Net's tags, in the style of the paper's example figures.

A picture shows the map, both trajectories, the two vehicles as oriented rectangles at 8 uniformly
sampled frames around the predicted window and the line between them coloured by the interaction type at
that frame; beneath it a timeline of ``p_when``, the stacked type probabilities and the predicted (and rule) window. The
animation shows the same scene frame by frame with the same colours, which is what the paper's user
study showed people. Everything is drawn on pyplot-free figures, so it runs headless.
"""

from __future__ import annotations

import math
import os
import tempfile
import urllib.parse
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from idenet_infer.files import atomic_write
from idenet_infer.layout import map_for
from idenet_infer.layout import recording_name as recording_file_name
from idenet_infer.pairs import rows_at
from idenet_infer.results import PairResult, TagResults
from idenet_infer.tracks import Tracks
from idenet_viz.map_layer import draw_map
from idenet_viz.style import (
    NONE_COLOUR,
    RULE_COLOUR,
    VEHICLE_COLOURS,
    new_figure,
    require_matplotlib,
    save_figure,
    type_colours,
    type_label,
)

#: Frames shown as vehicle snapshots in a picture (the paper samples 8).
N_SNAPSHOTS = 8
#: Metres of map shown around the pair's trajectories.
MARGIN_M = 12.0
#: An animation holds at most this many frames (longer pairs skip frames but play in real time).
MAX_GIF_FRAMES = 60
#: Used where a track file has no vehicle size (pedestrian-format files).
DEFAULT_SIZE_M = (4.5, 1.8)

#: Per pair ``(track_id_1, track_id_2)``: the rule labels' window ``(start_frame, end_frame)``, or None
#: where the rules give the pair no window. Pairs missing from the mapping have no rule labels.
RuleWindows = Mapping[tuple[str, str], tuple[int, int] | None]


@dataclass(frozen=True)
class PairScene:
    """The pair's geometry over its frames: ``[2, T]`` arrays per vehicle, sizes per vehicle."""

    x: np.ndarray
    y: np.ndarray
    psi: np.ndarray
    length: np.ndarray  # [2]
    width: np.ndarray  # [2]

    @classmethod
    def from_tracks(cls, tracks: Tracks, result: PairResult) -> PairScene:
        """Gather both vehicles' rows at the result's frames; ``KeyError`` names an unknown track."""
        index = {tid: i for i, tid in enumerate(tracks.ids)}
        for tid in (result.track_id_1, result.track_id_2):
            if tid not in index:
                raise KeyError(f"track {tid} is not in {tracks.source}")
        track = np.array([index[result.track_id_1], index[result.track_id_2]])
        rows = rows_at(tracks, track[:, None], tracks.frames_of(result.frames)[None, :])  # results: input ids
        size = []
        for values, default in ((tracks.length, DEFAULT_SIZE_M[0]), (tracks.width, DEFAULT_SIZE_M[1])):
            v = np.nanmedian(values[rows], axis=1) if np.isfinite(values[rows]).any() else np.full(2, np.nan)
            size.append(np.where(np.isfinite(v), v, default))
        return cls(tracks.x[rows], tracks.y[rows], tracks.psi_rad[rows], size[0], size[1])

    def corners(self, vehicle: int, step: int) -> np.ndarray:
        """The vehicle's footprint at ``step`` as a [4, 2] polygon."""
        c, s = math.cos(self.psi[vehicle, step]), math.sin(self.psi[vehicle, step])
        hl, hw = self.length[vehicle] / 2, self.width[vehicle] / 2
        local = np.array([[hl, hw], [-hl, hw], [-hl, -hw], [hl, -hw]])
        rot = np.array([[c, -s], [s, c]])
        return local @ rot.T + [self.x[vehicle, step], self.y[vehicle, step]]


def snapshot_steps(result: PairResult, k: int = N_SNAPSHOTS) -> np.ndarray:
    """``k`` uniformly spaced steps, first and last included (fewer for short pairs), over the predicted
    window widened by its own length on each side (by ``k`` steps at least, so that a short window still
    gets ``k`` distinct snapshots), or over the whole pair where it has no window or the widened window
    covers it. A long pair (a parked car and one circling it) would otherwise show the vehicles where
    nothing happens, and its window between two snapshots."""
    inside = np.flatnonzero([t is not None for t in result.types])
    first, last = 0, len(result.frames) - 1
    if len(inside):
        pad = max(int(inside[-1] - inside[0]) + 1, k)
        first, last = max(first, int(inside[0]) - pad), min(last, int(inside[-1]) + pad)
    return np.unique(np.linspace(first, last, k).round().astype(np.int64))


def step_colours(result: PairResult) -> list[str]:
    """Per frame: the colour of its type, grey outside the window."""
    palette = type_colours(result.type_names)
    return [NONE_COLOUR if t is None else palette[t] for t in result.types]


def recording_name(source: str) -> str:
    """``scenario/vehicle_tracks_000`` from a track file path (the recording name alone without a folder)."""
    path = Path(source)
    stem = recording_file_name(path)
    return f"{path.parent.name}/{stem}" if path.parent.name else stem


def _layout(fig):
    """Map on top, then the three timeline rows sharing the frame axis."""
    grid = fig.add_gridspec(4, 1, height_ratios=[5.0, 1.0, 1.0, 0.55])
    ax_map = fig.add_subplot(grid[0])
    ax_when = fig.add_subplot(grid[1])
    ax_types = fig.add_subplot(grid[2], sharex=ax_when)
    ax_win = fig.add_subplot(grid[3], sharex=ax_when)
    return ax_map, ax_when, ax_types, ax_win


def _draw_map_axes(ax, scene: PairScene, result: PairResult, map_path: Path | None) -> list:
    """Map, both full trajectories and the view limits; returns the legend handles."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    handles = draw_map(ax, map_path) if map_path is not None else []
    for v, tid in enumerate((result.track_id_1, result.track_id_2)):
        ax.plot(scene.x[v], scene.y[v], color=VEHICLE_COLOURS[v], lw=1.2, alpha=0.8, zorder=3)
        ax.plot(scene.x[v, 0], scene.y[v, 0], "o", color=VEHICLE_COLOURS[v], ms=4, zorder=3)
        handles.append(Patch(facecolor=VEHICLE_COLOURS[v], alpha=0.6, label=f"track {tid}"))
    palette = type_colours(result.type_names)
    handles.extend(Line2D([], [], color=palette[t], lw=2.5, label=type_label(t)) for t in result.type_names)
    handles.append(Line2D([], [], color=NONE_COLOUR, lw=1.0, ls="--", label="no interaction"))
    # The view is the trajectories plus a margin, widened to the axes' shape at equal scale; the map's
    # collections do not take part (they would zoom out to the whole scenario).
    lo, hi = (scene.x.min() - MARGIN_M, scene.y.min() - MARGIN_M), (scene.x.max() + MARGIN_M, scene.y.max() + MARGIN_M)
    ax.update_datalim([lo, hi])
    ax.margins(0)
    ax.set_aspect("equal", adjustable="datalim")
    ax.autoscale_view()
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    return handles


def _connector_style(colour: str) -> dict:
    """Dashed grey outside the window, solid in the type's colour inside (every key set: the animation
    restyles one line)."""
    return (
        {"color": colour, "lw": 1.0, "ls": "--"} if colour == NONE_COLOUR else {"color": colour, "lw": 2.5, "ls": "-"}
    )


def _draw_snapshots(ax, scene: PairScene, colours: list[str], steps: np.ndarray) -> None:
    """The vehicles at the sampled steps, fading in with time, and the line between them."""
    from matplotlib.patches import Polygon

    for k, step in enumerate(steps):
        alpha = 0.35 + 0.6 * k / max(1, len(steps) - 1)
        for v in range(2):
            ax.add_patch(
                Polygon(
                    scene.corners(v, step),
                    closed=True,
                    facecolor=VEHICLE_COLOURS[v],
                    edgecolor="black",
                    lw=0.5,
                    alpha=alpha,
                    zorder=4,
                )
            )
        ax.plot(scene.x[:, step], scene.y[:, step], zorder=5, solid_capstyle="round", **_connector_style(colours[step]))


def _draw_timeline(axes, result: PairResult, rule: tuple[int, int] | None, has_rule: bool, marks: np.ndarray) -> None:
    """``p_when``, the stacked type probabilities and the window bars, against the frame number."""
    ax_when, ax_types, ax_win = axes
    frames = np.asarray(result.frames)
    window = result.window
    ax_when.plot(frames, result.p_when, color="black", lw=1.2)
    ax_when.set_ylim(-0.02, 1.05)
    ax_when.set_ylabel("p_when", fontsize=9)
    ax_when.plot(frames[marks], np.full(len(marks), 1.0), "v", color="#444444", ms=4, clip_on=False)
    probs = np.nan_to_num(np.asarray(result.p_types, dtype=float))
    inside = np.array([t is not None for t in result.types])
    colours = list(type_colours(result.type_names).values())
    ax_types.stackplot(frames, probs.T, colors=colours, alpha=0.3, lw=0)
    ax_types.stackplot(frames, np.where(inside, probs.T, np.nan), colors=colours, lw=0)
    ax_types.set_ylim(0, 1)
    ax_types.set_ylabel("p_type", fontsize=9)
    if window is not None:
        for ax in (ax_when, ax_types):
            ax.axvline(window.start_frame, color="black", lw=0.8, ls=":")
            ax.axvline(window.end_frame, color="black", lw=0.8, ls=":")
    per_frame = step_colours(result)
    step = float(np.median(np.diff(frames))) if len(frames) > 1 else 1.0  # input frames per step: 2.5 at 25 Hz
    ax_win.broken_barh(
        [(f - step / 2, step) for f in frames[inside]],
        (1.1, 0.8),
        facecolors=[c for c, i in zip(per_frame, inside, strict=True) if i],
    )
    if rule is not None:
        ax_win.broken_barh([(rule[0] - step / 2, rule[1] - rule[0] + step)], (0.1, 0.8), facecolors=RULE_COLOUR)
    if window is None:
        ax_win.text(frames.mean(), 1.5, "no predicted window", ha="center", va="center", fontsize=8)
    if has_rule and rule is None:
        ax_win.text(frames.mean(), 0.5, "rules: no window", ha="center", va="center", fontsize=8)
    ax_win.set_ylim(0, 2)
    ax_win.set_yticks([0.5, 1.5] if has_rule else [1.5], ["rules", "IDE-Net"] if has_rule else ["IDE-Net"], fontsize=8)
    ax_win.set_xlim(frames[0] - step / 2, frames[-1] + step / 2)
    ax_win.set_xlabel("frame")
    for ax in (ax_when, ax_types):
        ax.tick_params(labelbottom=False)


def _title(fig, result: PairResult, recording: str, model_name: str) -> None:
    pattern = result.pattern.replace(">", " → ") if result.pattern else "no pattern"
    fig.suptitle(
        f"Pair {result.track_id_1} – {result.track_id_2}   ·   {recording}   ·   model {model_name}\n"
        f"p_interacting = {result.p_interacting:.2f}   ·   {pattern}",
        fontsize=10,
    )


def _pair_figure(
    tracks: Tracks,
    result: PairResult,
    map_path: Path | None,
    rule_windows: RuleWindows | None,
    model_name: str,
    dpi: int,
):
    """The figure shared by the picture and the animation, without the per-frame vehicle drawing."""
    scene = PairScene.from_tracks(tracks, result)
    fig = new_figure(8.5, 9.5, dpi=dpi)
    ax_map, *timeline = _layout(fig)
    _draw_map_axes(ax_map, scene, result, map_path)
    key = (result.track_id_1, result.track_id_2)
    has_rule = rule_windows is not None and key in rule_windows
    rule = rule_windows.get(key) if has_rule else None
    marks = snapshot_steps(result)
    _draw_timeline(timeline, result, rule, has_rule, marks)
    _title(fig, result, recording_name(tracks.source), model_name)
    return fig, scene, ax_map, timeline


def plot_pair(
    tracks: Tracks,
    result: PairResult,
    path: str | os.PathLike,
    map_path: str | os.PathLike | None = None,
    rule_windows: RuleWindows | None = None,
    model_name: str = "IDE-Net",
    dpi: int = 110,
) -> Path:
    """Write the picture of one pair to ``path`` (PNG) and return it."""
    require_matplotlib()
    fig, scene, ax_map, _ = _pair_figure(
        tracks, result, None if map_path is None else Path(map_path), rule_windows, model_name, dpi
    )
    _draw_snapshots(ax_map, scene, step_colours(result), snapshot_steps(result))
    return save_figure(fig, path)


def animate_pair(
    tracks: Tracks,
    result: PairResult,
    path: str | os.PathLike,
    map_path: str | os.PathLike | None = None,
    rule_windows: RuleWindows | None = None,
    model_name: str = "IDE-Net",
    dpi: int = 70,
    max_frames: int | None = None,
) -> Path:
    """Write an animated GIF of one pair over time (Pillow writer: no external binaries) and return it.

    Pairs longer than ``max_frames`` (default :data:`MAX_GIF_FRAMES`) skip frames evenly and still play in
    real time.
    """
    require_matplotlib()
    from matplotlib.animation import PillowWriter
    from matplotlib.patches import Polygon

    fig, scene, ax_map, timeline = _pair_figure(
        tracks, result, None if map_path is None else Path(map_path), rule_windows, model_name, dpi
    )
    colours = step_colours(result)
    boxes = [
        ax_map.add_patch(
            Polygon(scene.corners(v, 0), closed=True, facecolor=VEHICLE_COLOURS[v], edgecolor="black", lw=0.6, zorder=4)
        )
        for v in range(2)
    ]
    (link,) = ax_map.plot(scene.x[:, 0], scene.y[:, 0], zorder=5)
    cursors = [ax.axvline(result.frames[0], color="#d62728", lw=1.0) for ax in timeline]
    skip = max(1, math.ceil(len(result.frames) / (max_frames or MAX_GIF_FRAMES)))
    # the result's steps, not the input's frames: 100 ms apart however often the recording samples
    step_ms = float(np.median(np.diff(result.timestamps_ms))) if len(result.frames) > 1 else tracks.frame_interval_ms
    frame_ms = step_ms * skip
    path = Path(path)
    writer = PillowWriter(fps=1000.0 / frame_ms)
    with tempfile.TemporaryDirectory() as staging:  # Pillow writes by file name: staged, then written atomically
        staged = Path(staging) / "pair.gif"
        with writer.saving(fig, str(staged), dpi):
            for step in range(0, len(result.frames), skip):
                for v, box in enumerate(boxes):
                    box.set_xy(scene.corners(v, step))
                link.set_data(scene.x[:, step], scene.y[:, step])
                link.set(**_connector_style(colours[step]))
                for cursor in cursors:
                    cursor.set_xdata([result.frames[step]] * 2)
                writer.grab_frame()
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_write(path) as fh:
            fh.write(staged.read_bytes())
    return path


def picture_stem(id1: object, id2: object) -> str:
    """``<id1>-<id2>``, each id percent-encoded where it is not a letter, digit, ``_``, ``.`` or ``~``: one
    file name per pair (pairs a-b|c and a|b-c, or ids a/b and a_b, would otherwise share one), safe in any
    folder; plain ids such as ``12`` stay as they are."""
    return "-".join(urllib.parse.quote(str(i), safe="").replace("-", "%2D") for i in (id1, id2))


def plot_pair_results(
    tracks: Tracks,
    results: TagResults | Iterable[PairResult],
    out_dir: str | os.PathLike,
    map_path: str | os.PathLike | None = None,
    gif: bool = False,
    rule_windows: RuleWindows | None = None,
    model_name: str | None = None,
    interacting_only: bool = True,
) -> list[Path]:
    """Write ``out_dir/<track_id_1>-<track_id_2>.png`` (and ``.gif`` with ``gif``) for each pair; return
    the written paths.

    ``map_path`` None looks for the map beside a recording in the dataset's layout; no map means plain
    axes. ``interacting_only`` skips pairs the model calls not interacting (pass False when the user named
    the pairs). ``model_name`` defaults to the results' model version.
    """
    require_matplotlib()
    if map_path is None:
        map_path = map_for(tracks.source)
    elif not Path(map_path).is_file():
        raise FileNotFoundError(f"{map_path}: no such map file")
    if model_name is None:
        model_name = results.model_version if isinstance(results, TagResults) else "IDE-Net"
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for result in results:
        if interacting_only and not result.interacting:
            continue
        stem = picture_stem(result.track_id_1, result.track_id_2)
        written.append(plot_pair(tracks, result, out / f"{stem}.png", map_path, rule_windows, model_name))
        if gif:
            written.append(animate_pair(tracks, result, out / f"{stem}.gif", map_path, rule_windows, model_name))
    return written
