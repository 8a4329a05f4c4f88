"""``idenet-tag``: tag every vehicle pair of a recording with the shipped IDE-Net model.

The command is a thin shell over :mod:`idenet_infer`: check the options (before any slow work), load
the model once, then for each input recording load, tag, write and summarise. Inputs come from
:func:`_recordings` and each recording goes through :func:`_tag_recording`, so tagging a folder or
adding per-recording outputs (plots) extends those two places rather than the command.

User mistakes end in one ``error: ...`` line on stderr and exit status 1 (2 for malformed options);
never a traceback.
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from cli.tag_output import check_writable, write_tables
from idenet_infer import EVENT_COLUMNS, ModelError, Tagger, TagResults, TrackFileError, frame_columns, load_tracks

HELP = (
    "Tag whether, when and what vehicle pairs of an INTERACTION recording interact.\n\n"
    "RECORDING is a track file (vehicle_tracks_NNN.csv or .csv.gz). Every pair of vehicles that share at "
    "least --min-overlap seconds is tagged (or only the --pairs given); pairs that never come near each "
    "other (the model's proximity distance) are reported not interacting without running the network.\n\n"
    "--out writes the events table, one row per pair, as .csv or .json: track_id_1, track_id_2, "
    "interacting, p_interacting, start_frame, end_frame, start_timestamp_ms, end_timestamp_ms, pattern "
    "(window fields empty when not interacting; a pattern reads like noticing>yielding>caution).\n\n"
    "--frames writes one .csv row per pair and frame: track_id_1, track_id_2, frame_id, timestamp_ms, "
    "p_when, one p_<type> column per interaction type of the model, and type (empty outside the window).\n\n"
    "Without --out a summary is printed on stdout. Progress and messages go to stderr. Exit status 0 on "
    "success, 1 on a bad input file or model, 2 on malformed options.\n\n"
    "Examples:\n\n"
    "idenet-tag vehicle_tracks_000.csv.gz --out events.csv --frames frames.csv\n\n"
    "idenet-tag vehicle_tracks_000.csv --pairs 12-15,3-9\n"
)

stdout = Console(highlight=False, soft_wrap=True)  # resolves sys.stdout at print time (test runners swap it)
stderr = Console(stderr=True, highlight=False, soft_wrap=True)
TOP_EVENTS = 10
DEFAULT_THREADS = min(4, os.cpu_count() or 1)


@dataclass(frozen=True)
class TagOptions:
    recording: Path
    out: Path | None
    frames: Path | None
    model: Path | None
    threads: int
    pairs: list[tuple[str, str]] | None
    min_overlap_s: float


def parse_pairs(text: str) -> list[tuple[str, str]]:
    """``"12-15,3-9"`` -> ``[("12", "15"), ("3", "9")]``; raises ``ValueError`` naming the bad item."""
    pairs = []
    for item in text.split(","):
        a, sep, b = item.strip().partition("-")
        if not sep or not a.strip() or not b.strip() or "-" in b:
            raise ValueError(f"--pairs: {item.strip()!r} is not TRACK_ID-TRACK_ID (e.g. 12-15,3-9)")
        if a.strip() == b.strip():
            raise ValueError(f"--pairs: {item.strip()!r} pairs a track with itself")
        pairs.append((a.strip(), b.strip()))
    return pairs


def _options(
    recording: Path, out: Path | None, frames: Path | None, model: Path | None, threads: int, pairs: str | None,
    min_overlap: float,
) -> TagOptions:
    """Validate everything that can be checked without reading the recording."""
    if not recording.exists():
        raise ValueError(f"{recording}: no such file")
    if recording.is_dir():
        raise ValueError(f"{recording}: is a folder; give one track file (vehicle_tracks_NNN.csv)")
    if threads < 1:
        raise ValueError(f"--threads must be at least 1, got {threads}")
    if not min_overlap >= 0:  # also rejects NaN
        raise ValueError(f"--min-overlap must be a number of seconds >= 0, got {min_overlap}")
    if out is not None:
        check_writable(out, "--out")
    if frames is not None:
        check_writable(frames, "--frames", (".csv",))
    if out is not None and frames is not None and out.resolve() == frames.resolve():
        raise ValueError("--out and --frames name the same file")
    return TagOptions(recording, out, frames, model, threads, parse_pairs(pairs) if pairs else None, min_overlap)


def _recordings(options: TagOptions) -> list[Path]:
    """The track files to tag: one file today (a folder of recordings would expand here)."""
    return [options.recording]


def _tag_recording(tagger: Tagger, path: Path, options: TagOptions) -> TagResults:
    """Load, tag (with a progress bar on stderr) and write the outputs of one recording."""
    tracks = load_tracks(path)
    stderr.print(f"{path}: {len(tracks.ids)} tracks, {len(tracks)} rows", markup=False)
    with Progress(
        TextColumn("tagging"), BarColumn(), MofNCompleteColumn(), TextColumn("pairs"), TimeElapsedColumn(),
        console=stderr, transient=True, disable=not stderr.is_terminal,
    ) as bar:
        task = bar.add_task("tag", total=None)
        results = tagger.tag(
            tracks, options.pairs, min_overlap_s=options.min_overlap_s,
            progress=lambda done, total: bar.update(task, completed=done, total=total),
        )
    pruned = sum(p.pruned for p in results)
    stderr.print(
        f"tagged {len(results)} pairs: {len(results.interacting)} interacting; {pruned} never within "
        f"{tagger.info.proximity_m:g} m (not run through the network)"
    )
    tables = []
    if options.out is not None:
        tables.append((options.out, results.to_rows(), EVENT_COLUMNS))
    if options.frames is not None:
        tables.append((options.frames, results.frame_rows(), frame_columns(results.type_names)))
    write_tables(tables)
    for path_out, rows, _ in tables:
        stderr.print(f"wrote {path_out} ({len(rows)} rows)", markup=False)
    return results


def _summary(results: TagResults) -> None:
    """The readable stdout report: counts, then the most confident interacting pairs."""
    interacting = results.interacting
    stdout.print(
        f"{results.source}: {len(results)} pairs, {len(interacting)} interacting (model {results.model_version})",
        markup=False,
    )
    if not interacting:
        return
    table = Table(title=f"top {min(TOP_EVENTS, len(interacting))} events by p_interacting")
    for name in ("pair", "p", "frames", "seconds", "pattern"):
        table.add_column(name)
    for p in interacting[:TOP_EVENTS]:
        w = p.window
        frames = f"{w.start_frame}-{w.end_frame}" if w else "-"
        seconds = f"{w.start_timestamp_ms / 1000:.1f}-{w.end_timestamp_ms / 1000:.1f}" if w else "-"
        table.add_row(f"{p.track_id_1}-{p.track_id_2}", f"{p.p_interacting:.2f}", frames, seconds, p.pattern or "-")
    stdout.print(table)


app = typer.Typer(add_completion=False, pretty_exceptions_enable=False)


@app.command(help=HELP)
def tag(
    recording: Annotated[Path, typer.Argument(help="Track file: vehicle_tracks_NNN.csv or .csv.gz.")],
    out: Annotated[Path | None, typer.Option("--out", "-o", help="Events table, .csv or .json.")] = None,
    frames: Annotated[Path | None, typer.Option("--frames", help="Per-frame table, .csv.")] = None,
    model: Annotated[
        Path | None, typer.Option("--model", help="ONNX model file (default: the model shipped in idenet_infer).")
    ] = None,
    threads: Annotated[int, typer.Option("--threads", help="CPU threads for the network.")] = DEFAULT_THREADS,
    pairs: Annotated[
        str | None, typer.Option("--pairs", help="Only these pairs: ID1-ID2[,ID1-ID2...], e.g. 12-15,3-9.")
    ] = None,
    min_overlap: Annotated[
        float, typer.Option("--min-overlap", metavar="SECONDS", help="Shortest common time of a tagged pair.")
    ] = 1.0,
) -> None:
    try:
        options = _options(recording, out, frames, model, threads, pairs, min_overlap)
        tagger = Tagger(options.model, threads=options.threads)
        for path in _recordings(options):
            results = _tag_recording(tagger, path, options)
            if options.out is None:
                _summary(results)
    except (TrackFileError, ModelError, ValueError, KeyError, OSError) as err:
        message = err.args[0] if isinstance(err, KeyError) and err.args else err
        stderr.print(f"error: {message}", markup=False)
        raise typer.Exit(1) from None


def main() -> None:
    """Console entry point: click's usage errors also become one ``error:`` line (exit 2)."""
    try:
        code = app(standalone_mode=False)
    except typer.Abort:
        stderr.print("aborted")
        code = 130
    except typer.TyperException as err:  # typer's base of click's usage errors
        stderr.print(f"error: {err.format_message()}", markup=False)
        code = err.exit_code
    sys.exit(code or 0)


if __name__ == "__main__":  # python -m cli.tag, for running from a checkout
    main()
