"""``idenet-tag``: tag every vehicle pair of a recording with the shipped IDE-Net model.

The command is a thin shell over :mod:`idenet_infer`: check the options (before any slow work,
:mod:`idenet_cli.tag_options`), then
either tag one file (:func:`_tag_recording`: load the model once, load, tag, write, plot, summarise) or
hand a folder to :func:`idenet_infer.dataset_tagging.tag_dataset` (:func:`_tag_folder`), which owns the
parallelism, resume and per-recording failures, so the command only adds the progress bar and summary.
Plotting (:mod:`idenet_viz`, extra ``idenet[viz]``) is imported only when ``--plot`` is given, so the
command works with the SDK alone. The SDK (numpy, onnxruntime) is imported where it is used, so ``--help``
costs typer alone (0.12 s CPU; tests/bench/test_bench_help.py); what the command shows (message lines, the
progress bar on a terminal, the summary table, rich only for the last two) is :mod:`idenet_cli._terminal`.

User mistakes end in one ``error: ...`` line on stderr and exit status 1 (2 for malformed options);
never a traceback.
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from ._terminal import bar as _bar
from ._terminal import say as _say
from ._terminal import summary as _summary
from .tag_options import TagOptions, build_options, check_list, with_reader_options

if TYPE_CHECKING:  # imported where they are used: --help needs none of them (module docstring)
    from idenet_infer import Tagger, TagResults
    from idenet_infer.dataset_tagging import DatasetReport
    from idenet_infer.readers import Cases
    from idenet_infer.tracks import Tracks


HELP = (
    "Tag whether, when and what vehicle pairs of an INTERACTION recording, or of a whole dataset, interact.\n\n"
    "RECORDING is a track file (INTERACTION vehicle_tracks_NNN.csv[.gz] or a case file, highD/inD/rounD/exiD "
    "XX_tracks.csv beside its meta files, Argoverse 2 scenario_<id>.parquet) or a folder (see Folders below). Every "
    "pair of vehicles that share at "
    "least --min-overlap seconds is tagged (or only the --pairs given); pairs that never come near each "
    "other (the model's proximity distance) are reported not interacting without running the network.\n\n"
    "--out writes the events table, one row per pair, as .csv, .json or .parquet: track_id_1, track_id_2, "
    "interacting, p_interacting, start_frame, end_frame, start_timestamp_ms, end_timestamp_ms, pattern "
    "(window fields empty when not interacting; a pattern reads like noticing>yielding or caution>yielding).\n\n"
    "--frames writes one .csv row per pair and frame: track_id_1, track_id_2, frame_id, timestamp_ms, "
    "p_when, one p_<type> column per interaction type of the model, and type (empty outside the window).\n\n"
    "--plot DIR (needs pip install 'idenet[viz]') draws DIR/<id1>-<id2>.png (ids percent-encoded where they hold "
    "more than letters, digits, _ . ~) for each interacting pair, or "
    "for each of the --pairs given: the map, both trajectories coloured by interaction type, and a timeline "
    "of the probabilities with the predicted window (and the rules' window when the map is known). The map "
    "is found when the recording sits in the dataset's layout (recorded_trackfiles/<scenario>/ beside "
    "maps/<scenario>.osm; an Argoverse 2 scenario_<id>.parquet beside its log_map_archive_<id>.json), or "
    "given with --map. --gif adds an animation per pair; it is slow, about 25 s "
    "per pair, so combine it with --pairs.\n\n"
    "Folders: when RECORDING is a folder (the dataset root or any folder of track files, searched "
    "recursively), every recording is tagged into one --out table (.csv, .json, or .parquet with pip install "
    "'idenet[parquet]') with scenario and recording columns in front (and case_id for case files). "
    "--workers N tags N recordings at once "
    "(one process each, one thread per process). --ray ADDRESS runs them on Ray instead (pip install "
    "'idenet[ray]'), with --workers actors: ADDRESS is local (start a local Ray), auto (the cluster of this "
    "node), HEAD_IP:6379 or ray://HEAD_IP:10001. Finished recordings are kept in <out>.parts/, so rerunning "
    "the same command after an interruption resumes; a bad file is reported with its reason and does not "
    "stop the others. --frames, --pairs and --plot are single-file options.\n\n"
    "Without --out a summary is printed on stdout. Progress and messages go to stderr. Exit status 0 on "
    "success, 1 on a bad input file, model, output or option value (in a folder: when any recording "
    "failed), 2 on a malformed command line, 130 when interrupted (a folder run keeps its finished "
    "recordings).\n\n"
    "Examples:\n\n"
    "\b\n"  # click prints the paragraph after this marker as it is, unwrapped
    "  idenet-tag vehicle_tracks_000.csv.gz --out events.csv --frames frames.csv\n"
    "  idenet-tag vehicle_tracks_000.csv --pairs 12-15,3-9\n"
    "  idenet-tag DATA/recorded_trackfiles/DR_USA_Roundabout_FT/vehicle_tracks_000.csv --plot plots/\n"
    "  idenet-tag vehicle_tracks_000.csv --plot plots/ --map DR_USA_Roundabout_FT.osm --pairs 12-15 --gif\n"
    "  idenet-tag DATA/ --out events.parquet --workers 8\n"
    "  idenet-tag DATA/ --out events.csv --ray auto --workers 64\n"
)

DEFAULT_THREADS = 1  # a second thread buys no time on a whole recording and costs CPU (docs/BENCHMARKS.md)


def _tag_recording(tagger: Tagger, path: Path, options: TagOptions) -> TagResults:
    """Load, tag (with a progress bar on stderr) and write the outputs of one recording."""
    from idenet_infer import load_tracks
    from idenet_infer.readers import Cases
    from idenet_infer.tracks import TrackWarning

    with warnings.catch_warnings():  # printed below as warning: lines, once each
        warnings.simplefilter("ignore", TrackWarning)
        tracks = load_tracks(path, agent_types=options.agent_types)
        cases = f", {len(tracks.tracks)} cases" if isinstance(tracks, Cases) else ""
        _say(f"{path}: {len(tracks.ids)} tracks{cases}, {len(tracks)} rows")
        if options.list_what is not None:
            _list(tracks, options)
            return None
        if options.plot is not None and isinstance(tracks, Cases):
            raise ValueError(f"{path}: --plot draws one recording; a case file holds {len(tracks.tracks)} cases")
        if options.plot is not None:  # a bad map (given or found beside the tracks): refused before tagging
            from idenet_infer.layout import map_for
            from idenet_viz.map_layer import load_scenario_map

            if (map_path := options.map_path or map_for(tracks.source)) is not None:
                load_scenario_map(map_path)  # cached: the pictures read it again for free
        return _tag_loaded(tagger, tracks, options)


def _list(tracks: Tracks | Cases, options: TagOptions) -> None:
    """``--list tracks|pairs``: the recording's tracks, or the vehicle pairs ``--pairs`` can name, as CSV."""
    from idenet_infer.errors import escaped
    from idenet_infer.inventory import PAIR_COLUMNS, TRACK_COLUMNS, pair_rows, track_rows
    from idenet_infer.pairs import overlap_frames
    from idenet_infer.readers import Cases
    from idenet_infer.tables import format_cell  # the tables' cells: true/false, not True/False

    parts = list(tracks) if isinstance(tracks, Cases) else [(None, tracks)]
    columns = TRACK_COLUMNS if options.list_what == "tracks" else PAIR_COLUMNS
    prefix = ("case_id",) if isinstance(tracks, Cases) else ()
    lines = [",".join((*prefix, *columns))]
    for case_id, part in parts:
        frames = overlap_frames(options.min_overlap_s, part.frame_interval_ms)
        rows = track_rows(part) if options.list_what == "tracks" else pair_rows(part, frames)
        head = [case_id] if prefix else []
        # ids come from the file: escaped, so a crafted one cannot drive the terminal
        lines += [",".join(escaped(format_cell(v)) for v in head + [r[c] for c in columns]) for r in rows]
    _say("\n".join(lines), err=False)


def _tag_loaded(tagger: Tagger, tracks: Tracks | Cases, options: TagOptions) -> TagResults:
    from idenet_infer.errors import escaped

    from ._options import parse_pairs
    from .tag_output import write_tables

    wanted = None
    if options.pairs is not None:  # split each item where it names two of the recording's ids (every case's)
        wanted = parse_pairs(options.pairs, {str(i) for i in tracks.ids}, allow_self=True)
    with _bar("tagging", "pairs") as bar:
        task = bar.add_task("tag", total=None)
        results = tagger.tag(
            tracks,
            wanted,
            min_overlap_s=options.min_overlap_s,
            progress=lambda done, total: bar.update(task, completed=done, total=total),
        )
    pruned = sum(p.pruned for p in results)
    for message in results.warnings:
        _say(f"warning: {message}")
    for id1, id2, reason in results.skipped:
        _say(f"skipped pair {escaped(id1)}-{escaped(id2)}: {reason}")
    _say(
        f"tagged {len(results)} pairs: {len(results.interacting)} interacting; {pruned} never within "
        f"{tagger.info.proximity_m:g} m (not run through the network)"
    )
    tables = []
    if options.out is not None:
        tables.append((options.out, results.to_rows(), results.event_columns))
    if options.frames is not None:  # the pairs stand for their frame rows: written column by column
        tables.append((options.frames, results.pairs, results.frame_columns))
    for (path_out, _, _), count in zip(tables, write_tables(tables), strict=True):
        _say(f"wrote {path_out} ({count} rows)")
    if options.plot is not None:
        _plot(tracks, results, options)
    return results


#: About how long one pair's GIF takes on the 2-core VM (the help says so), and from how many pairs a run
#: with --gif says how long it will take before it starts.
GIF_SECONDS, GIF_NOTE_PAIRS = 25, 5


def _plot(tracks: Tracks, results: TagResults, options: TagOptions) -> None:
    """Draw the interacting pairs (or every pair the user named), one call per pair for the progress bar.

    Rule windows need the map's stop lines, so they are computed only when a map is known; without one
    the timeline shows the model's window alone rather than a rule window that ignores stop lines.
    """
    from idenet_infer.layout import map_for
    from idenet_viz import plot_pair_results
    from idenet_viz.rule_windows import rule_windows

    chosen = list(results) if options.pairs is not None else results.interacting
    map_path = options.map_path or map_for(tracks.source)
    windows = None
    if map_path is not None and chosen:
        from idenet_viz.map_layer import wrong_map_warning

        warning = wrong_map_warning(map_path, tracks.x, tracks.y)
        if warning is not None:
            _say(f"warning: {warning}")
        windows = rule_windows(tracks, [(p.track_id_1, p.track_id_2) for p in chosen], map_path)
    if options.gif and len(chosen) > GIF_NOTE_PAIRS:  # 232 interacting pairs of MA 000 would take 70 minutes
        minutes = len(chosen) * GIF_SECONDS / 60
        _say(
            f"note: --gif draws about {GIF_SECONDS} s per pair: {len(chosen)} pairs take about {minutes:.0f} min "
            "(--pairs draws only those named)"
        )
    options.plot.mkdir(exist_ok=True)  # also when no pair interacts: the folder asked for exists
    written: list[Path] = []
    with _bar("plotting", "pairs") as bar:
        for result in bar.track(chosen, description="plot"):
            written += plot_pair_results(
                tracks,
                [result],
                options.plot,
                map_path=map_path,
                gif=options.gif,
                rule_windows=windows,
                model_name=results.model_version,
                interacting_only=options.pairs is None,
            )
    where = f"map {map_path}" if map_path is not None else "no map"
    _say(f"wrote {len(written)} pictures of {len(chosen)} pairs to {options.plot} ({where})")


def _tag_folder(options: TagOptions) -> DatasetReport:
    """Tag every recording under the folder into ``--out`` with one progress bar, then say what happened."""
    from idenet_infer.dataset_tagging import tag_dataset

    with _bar("tagging", "recordings, {task.fields[pairs]} pairs") as bar:
        task = bar.add_task("tag", total=None, pairs=0)
        report = tag_dataset(
            options.recording,
            options.out,
            workers=options.workers,
            model=options.model,
            min_overlap_s=options.min_overlap_s,
            ray_address=options.ray,
            agent_types=options.agent_types,
            progress=lambda u: bar.update(task, completed=u.finished, total=u.total, pairs=u.pairs),
        )
    _say(
        f"{len(report.done)} recordings tagged, {len(report.skipped)} skipped (already in {report.parts_dir}), "
        f"{len(report.failed)} failed"
    )
    for note in report.notes:
        _say(f"note: {note}")
    for _, message in report.warnings:
        _say(f"warning: {message}")
    for failure in report.failed:
        _say(f"failed {failure.recording.scenario}/{failure.recording.name}: {failure.reason}")
    _say(f"wrote {report.out} ({report.rows} rows)")
    return report


def _version(ctx: typer.Context, value: bool) -> None:
    """``--version``: printed by whichever of it and ``--model`` is processed last (both are eager)."""
    if value:
        ctx.meta["idenet.version"] = True
        if "model" in ctx.params:
            _print_version(ctx.params["model"])


def _model_option(ctx: typer.Context, value: Path | None) -> Path | None:
    if ctx.meta.get("idenet.version"):
        _print_version(value)
    return value


def _print_version(model: Path | None) -> None:
    """The package version, then the model's version, type names and the signatures they came from."""
    from importlib.metadata import PackageNotFoundError, version

    from idenet_infer import Tagger
    from idenet_infer.errors import EXIT_BAD_INPUT

    from ._exit import USER_ERRORS

    try:
        package = version("idenet")
    except PackageNotFoundError:
        package = "(not installed)"
    _say(f"idenet-tag {package}", err=False)
    try:
        lines = Tagger(model, threads=1).info.describe()  # model-supplied strings come back escaped
    except USER_ERRORS as err:
        _say(f"error: {err}")
        raise typer.Exit(EXIT_BAD_INPUT) from None
    _say("\n".join(lines), err=False)
    raise typer.Exit(0)


app = typer.Typer(add_completion=False, pretty_exceptions_enable=False, rich_markup_mode=None)


@app.command(help=HELP)
def tag(
    recording: Annotated[
        Path, typer.Argument(help="Track file (vehicle_tracks_NNN.csv or .csv.gz), or a folder of them.")
    ],
    out: Annotated[
        Path | None, typer.Option("--out", "-o", help="Events table: .csv, .json or .parquet (parquet extra).")
    ] = None,
    frames: Annotated[Path | None, typer.Option("--frames", help="Per-frame table, .csv.")] = None,
    model: Annotated[
        Path | None,
        typer.Option(
            "--model",
            help="ONNX model file (default: the model shipped in idenet_infer).",
            is_eager=True,
            callback=_model_option,
        ),
    ] = None,
    threads: Annotated[
        int, typer.Option("--threads", help="CPU threads for the network (one file; a folder uses --workers).")
    ] = DEFAULT_THREADS,
    pairs: Annotated[
        str | None, typer.Option("--pairs", help="Only these pairs: ID1-ID2[,ID1-ID2...], e.g. 12-15,3-9.")
    ] = None,
    min_overlap: Annotated[
        float, typer.Option("--min-overlap", metavar="SECONDS", help="Shortest common time of a tagged pair.")
    ] = 1.0,  # idenet_infer.pairs.MIN_OVERLAP_S, not imported so that --help stays light (pinned by a test)
    plot: Annotated[
        Path | None,
        typer.Option("--plot", metavar="DIR", help="Draw DIR/<id1>-<id2>.png per interacting (or --pairs) pair."),
    ] = None,
    map_path: Annotated[
        Path | None,
        typer.Option(
            "--map",
            metavar="MAP",
            help="Lanelet2 .osm or Argoverse 2 .json map for --plot (default: found in the dataset's layout).",
        ),
    ] = None,
    gif: Annotated[
        bool,
        typer.Option(
            "--gif", help=f"With --plot, also an animated DIR/<id1>-<id2>.gif (slow: ~{GIF_SECONDS} s per pair)."
        ),
    ] = False,
    workers: Annotated[
        int, typer.Option("--workers", help="A folder: recordings tagged at once (processes, or Ray actors).")
    ] = 1,
    ray: Annotated[
        str | None,
        typer.Option(
            "--ray",
            metavar="ADDRESS",
            help="A folder: tag on Ray (idenet[ray]); ADDRESS local (start one here), auto, HOST:PORT, ray://...",
        ),
    ] = None,
    agent_types: Annotated[
        str | None,
        typer.Option(
            "--agent-types", metavar="TYPES", help="More agent types to pair as vehicles, e.g. passenger_car."
        ),
    ] = None,
    list_what: Annotated[
        str | None,
        typer.Option(
            "--list", metavar="tracks|pairs", help="Print the tracks, or the pairs --pairs can name; no tagging."
        ),
    ] = None,
    version: Annotated[
        bool,
        typer.Option(
            "--version",
            is_eager=True,
            callback=_version,
            help="Print the version, the model, its type names and the signatures they were named from; exit.",
        ),
    ] = False,
) -> None:
    from idenet_infer import Tagger
    from idenet_infer.errors import EXIT_BAD_INPUT

    from ._exit import USER_ERRORS

    try:
        check_list(recording, list_what)
        options = build_options(
            recording, out, frames, model, threads, pairs, min_overlap, plot, map_path, gif, workers, ray
        )
        options = with_reader_options(options, agent_types, list_what)
        if options.recording.is_dir():
            report = _tag_folder(options)
            if not report.ok:
                total = len(report.done) + len(report.skipped) + len(report.failed)
                _say(
                    f"error: {len(report.failed)} of {total} recordings failed (reasons above); "
                    "rerun the same command to retry them"
                )
                raise typer.Exit(EXIT_BAD_INPUT)
            return
        results = _tag_recording(Tagger(options.model, threads=options.threads), options.recording, options)
        if results is not None and options.out is None:
            _summary(results)
    except (*USER_ERRORS, KeyError, ImportError) as err:  # KeyError: idenet_viz names an unknown track
        message = err.args[0] if isinstance(err, KeyError) and err.args else err
        _say(f"error: {message}")
        raise typer.Exit(EXIT_BAD_INPUT) from None


def main() -> None:
    """Console entry point: exit codes of the one table (:func:`idenet_cli._exit.run`)."""
    from ._exit import run

    run(app)


if __name__ == "__main__":  # python -m idenet_cli.tag
    main()
