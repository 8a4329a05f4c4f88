"""``idenet explain RECORDING --pair A-B [--map MAP] [--plot FILE]``: each rule's reading of one pair.

Bad input (missing or unreadable recording, unknown pair, unreadable map, matplotlib missing for
``--plot``) ends with one ``error:`` line naming what is wrong and exit status 1, never a traceback.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer


def register(app: typer.Typer) -> None:
    app.command("explain")(explain)


def explain(
    recording: Annotated[Path, typer.Argument(help="A track file (vehicle_tracks_NNN.csv[.gz]).")],
    pair: Annotated[str, typer.Option("--pair", help="The two track ids, A-B.")],
    map_file: Annotated[
        Path | None,
        typer.Option(
            "--map",
            help="Lanelet2 .osm map for the stop rule, or an Argoverse 2 .json (no stop lines) for the picture "
            "(default: found in the dataset's layout).",
        ),
    ] = None,
    plot: Annotated[
        Path | None, typer.Option("--plot", help="Also draw the reading to this image (viz extra).")
    ] = None,
) -> None:
    """Each rule's reading of one pair: collision point, TTC interval, standstills and front-zone passes, the
    verdicts, the window, and which choice of docs/LABELS.md decided the label.

    Example:

    \b
      idenet explain DATA/recorded_trackfiles/DR_USA_Intersection_MA/vehicle_tracks_000.csv.gz --pair 63-65
    """
    from idenet_infer.errors import printable
    from idenet_infer.layout import map_for
    from idenet_infer.tracks import TrackFileError, load_tracks
    from idenet_train.explain import PairError, explain_pair
    from idenet_train.maps import MapError, load_map

    from ._exit import fail
    from ._options import check_writable, parse_pairs

    try:
        if len(parse_pairs(pair, option="--pair")) != 1:
            raise ValueError(f"--pair {pair!r}: give one pair of track ids as A-B, e.g. --pair 12-15")
        if plot is not None:  # before the work: the extra is there and the picture can be written
            from idenet_viz.style import image_path

            if plot.is_dir():  # idenet-tag's --plot takes a folder; this one names the picture
                raise ValueError(f"--plot {plot}: is a folder; give the picture's file name (pair.png)")
            try:
                picture = image_path(plot)
            except ValueError as err:
                raise ValueError(f"--plot {err}") from None
            check_writable(picture, "--plot", (picture.suffix.lower(),), make_folder=True)
        tracks = load_tracks(recording)
        ids = parse_pairs(pair, {str(i) for i in tracks.ids}, option="--pair")[0]  # an id may hold a "-"
        map_path = map_file if map_file is not None else map_for(recording)
        zones = load_map(map_path).stop_zones if map_path is not None else ()
        if map_file is not None:  # one given by hand may be another scenario's, whose stop lines would speak
            from idenet_viz.map_layer import wrong_map_warning

            warning = wrong_map_warning(map_file, tracks.x, tracks.y)
            if warning is not None:
                typer.echo(printable(f"warning: {warning}"), err=True)  # a path may hold control characters
        explanation = explain_pair(tracks, ids, zones)
        if plot is not None:
            from idenet_viz.explain_plot import plot_explanation

            plot = plot_explanation(explanation, tracks, plot, map_path)  # the file written (.png added)
    except (PairError, TrackFileError, MapError, ValueError, ImportError, OSError) as err:
        fail(str(err))
    if map_path is None:
        typer.echo("map: none found (pass --map): only the TTC rule can speak")
    else:
        typer.echo(f"map: {map_path} ({len(zones)} stop positions)")
    typer.echo("\n".join(explanation.lines()))
    if plot is not None:
        typer.echo(f"wrote {plot}")
