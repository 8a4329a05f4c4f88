"""``idenet-tag``'s options: one :class:`TagOptions`, and every check that can run before anything is read
or tagged (paths writable, single-file against folder options, the plotting extra), so that a mistake
costs one ``error:`` line, not minutes of tagging. The checks raise ``ValueError``; the command turns it
into the line and exit 1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

from ._options import parse_pairs


@dataclass(frozen=True, kw_only=True)
class TagOptions:
    """The command line of one ``idenet-tag`` run, validated by :func:`build_options` before anything is read."""

    recording: Path
    out: Path | None
    frames: Path | None
    model: Path | None
    threads: int
    pairs: str | None  # as given (ID1-ID2,...): split once the recording's ids are known (an id may hold a "-")
    min_overlap_s: float
    plot: Path | None
    map_path: Path | None
    gif: bool
    workers: int
    ray: str | None
    agent_types: tuple[str, ...] = ()
    list_what: str | None = None


#: Suffixes ``--plot`` refuses for a new folder: whoever gives one expects a single picture file (the
#: formats matplotlib writes, and GIF; listed here so that checking the options imports no matplotlib).
PICTURE_SUFFIXES = frozenset({
    ".avif", ".eps", ".gif", ".jpeg", ".jpg", ".pdf", ".pgf", ".png", ".ps", ".raw", ".rgba", ".svg", ".svgz",
    ".tif", ".tiff", ".webp",
})  # fmt: skip


def build_options(
    recording: Path,
    out: Path | None,
    frames: Path | None,
    model: Path | None,
    threads: int,
    pairs: str | None,
    min_overlap: float,
    plot: Path | None = None,
    map_path: Path | None = None,
    gif: bool = False,
    workers: int = 1,
    ray: str | None = None,
) -> TagOptions:
    """Validate everything that can be checked without reading the recording (or tagging a folder)."""
    from idenet_infer.tagger import MAX_THREADS

    from ._options import check_not_input

    if not recording.exists():
        raise ValueError(f"{recording}: no such file")
    if not 1 <= threads <= MAX_THREADS:
        raise ValueError(f"--threads must be from 1 to {MAX_THREADS}, got {threads}")
    if not 0 <= min_overlap < math.inf:  # also rejects NaN
        raise ValueError(f"--min-overlap must be a finite number of seconds >= 0, got {min_overlap}")
    if pairs is not None and not pairs.strip():
        raise ValueError("--pairs is empty; give ID1-ID2[,ID1-ID2...] (e.g. 12-15,3-9), or drop it to tag every pair")
    options = TagOptions(
        recording=recording,
        out=out,
        frames=frames,
        model=model,
        threads=threads,
        pairs=pairs or None,
        min_overlap_s=min_overlap,
        plot=plot,
        map_path=map_path,
        gif=gif,
        workers=workers,
        ray=ray,
    )
    if recording.is_dir():
        _check_folder(options)
    else:
        _check_file(options)
        for path, option in ((out, "--out"), (frames, "--frames")):
            if path is not None:
                check_not_input(path, option, [recording, model, map_path])
    if pairs:
        parse_pairs(pairs, allow_self=True)  # malformed items: refused now, after the checks above
    return options


def check_list(recording: Path, list_what: str | None) -> None:
    """``--list``'s value and its recording, before the other options: a folder would otherwise be told
    that tagging it needs ``--out``, and then that ``--list`` takes no ``--out``."""
    if list_what is not None and list_what not in ("tracks", "pairs"):
        raise ValueError(f"--list must be tracks or pairs, got {list_what!r}")
    if list_what is not None and recording.is_dir():
        raise ValueError(f"--list prints one track file's tracks or pairs; {recording} is a folder")


def with_reader_options(options: TagOptions, agent_types: str | None, list_what: str | None) -> TagOptions:
    """``--agent-types`` and ``--list`` (after :func:`check_list`), checked before any reading."""
    if list_what is not None and (options.out or options.frames or options.plot):
        raise ValueError("--list prints one recording's tracks or pairs; drop --out, --frames and --plot")
    types = tuple(t.strip() for t in (agent_types or "").split(",") if t.strip())
    if agent_types is not None and not types:
        raise ValueError("--agent-types needs agent type names, e.g. passenger_car,lorry")
    return replace(options, agent_types=types, list_what=list_what)


def _check_file(options: TagOptions) -> None:
    """The single-file outputs are writable and the plotting extra is there, so no tagging is wasted."""
    from ._options import check_can_write_in, check_writable, why_not_a_folder

    out, frames, plot, map_path = options.out, options.frames, options.plot, options.map_path
    if options.workers != 1 or options.ray is not None:
        raise ValueError("--workers and --ray tag a folder of recordings; give a folder, or drop them")
    if out is not None:
        check_writable(out, "--out", (".csv", ".json", ".parquet"))
    if frames is not None:
        check_writable(frames, "--frames", (".csv",))
    if out is not None and frames is not None and out.resolve() == frames.resolve():
        raise ValueError("--out and --frames name the same file")
    if plot is None:
        if map_path is not None or options.gif:
            raise ValueError("--map and --gif belong to --plot DIR; add --plot")
        return
    if plot.exists() and not plot.is_dir():
        raise ValueError(f"--plot {plot}: is a file, not a folder")
    if not plot.exists() and plot.suffix.lower() in PICTURE_SUFFIXES:  # a new folder named like a picture
        raise ValueError(f"--plot {plot}: names a folder for one picture per pair; give it no {plot.suffix} suffix")
    if not plot.parent.is_dir():
        raise ValueError(f"--plot {plot}: {why_not_a_folder(plot.parent)}")
    check_can_write_in(plot if plot.exists() else plot.parent, "--plot", plot)
    if map_path is not None and not map_path.is_file():
        raise ValueError(f"--map {map_path}: no such map file")
    try:
        from idenet_viz.style import require_matplotlib

        require_matplotlib()
    except ImportError as err:  # the message is the install hint
        raise ValueError(str(err)) from None


def _check_folder(options: TagOptions) -> None:
    """A folder goes to ``tag_dataset``, which writes one events table and nothing per recording."""
    from ._options import check_not_input, check_writable

    folder, out, workers, ray = options.recording, options.out, options.workers, options.ray
    if out is None:
        raise ValueError(f"{folder}: is a folder; tagging a folder needs --out events.csv (or .parquet)")
    single_file = {
        "--frames": options.frames is not None,
        "--pairs": options.pairs is not None,
        "--plot": options.plot is not None,
        "--map": options.map_path is not None,
        "--gif": options.gif,
    }
    refused = [name for name, given in single_file.items() if given]
    if refused:
        raise ValueError(f"{', '.join(refused)}: single-file options; give one track file, not the folder {folder}")
    check_writable(out, "--out", (".csv", ".json", ".parquet"))
    if workers < 1:
        raise ValueError(f"--workers must be at least 1, got {workers}")
    if options.model is not None:
        check_not_input(out, "--out", [options.model])
    if ray is not None and (not ray.strip() or ray.startswith("-")):
        raise ValueError(f"--ray needs an ADDRESS (local, auto, HEAD_IP:6379 or ray://HEAD_IP:10001), got {ray!r}")
