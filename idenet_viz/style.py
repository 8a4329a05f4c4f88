"""One look for every figure: type colours keyed by type *name*, vehicle colours, and the lazy import.

Colours are looked up by name (not output index) so that a type keeps its colour across pictures,
analysis figures and models whose heads order the types differently. The paper's names get the paper's
colours (Noticing purple, Yielding green, Caution blue); any other name gets a stable colour from a
palette that avoids those and the vehicle colours: by its number for the unnamed ``type_N`` of a model
before type naming (so they never share a colour), else by a hash of the name.
"""

from __future__ import annotations

import os
import re
import zlib
from collections.abc import Sequence
from pathlib import Path
from types import ModuleType

INSTALL_HINT = "plotting needs the viz extra: pip install 'idenet[viz]'"

#: The paper's colours for its three learned patterns.
KNOWN_TYPE_COLOURS = {"noticing": "#7b3fa0", "yielding": "#2ca02c", "caution": "#1f77b4"}
#: For type names the paper does not use; chosen by a hash of the name, so stable across runs.
EXTRA_TYPE_COLOURS = ("#d4a017", "#17becf", "#8c564b", "#bcbd22", "#e377c2", "#393b79")
NONE_COLOUR = "#9a9a9a"  # steps outside the interaction window
NONE_NAME = "none"
VEHICLE_COLOURS = ("#e66100", "#404040")  # vehicle 1 orange, vehicle 2 near-black
RULE_COLOUR = "#555555"
STOP_LINE_COLOUR = "#d62728"
LANE_COLOUR = "#b0b0b0"
ROAD_BORDER_COLOUR = "#606060"


def type_colour(name: str) -> str:
    """The colour of an interaction type, by name (case-insensitive); grey for ``none``."""
    key = name.strip().lower()
    if key == NONE_NAME:
        return NONE_COLOUR
    if key in KNOWN_TYPE_COLOURS:
        return KNOWN_TYPE_COLOURS[key]
    numbered = re.search(r"(\d+)$", key)  # "type_0", "type_1", ...: distinct colours by number
    slot = int(numbered.group(1)) if numbered else zlib.crc32(key.encode())
    return EXTRA_TYPE_COLOURS[slot % len(EXTRA_TYPE_COLOURS)]


def type_colours(names: Sequence[str]) -> dict[str, str]:
    """Each of a model's type names to its colour, distinct within the model: the paper's names keep the
    paper's colours; any other name takes its own :func:`type_colour` slot, or the next free one where a
    name before it holds that slot (two hashed names may share a slot, and one picture must not show two
    types in one colour). Only a model with more than six names outside the paper's repeats a colour."""
    colours: dict[str, str] = {}
    taken: set[str] = set()
    for name in names:
        colour = type_colour(name)
        if colour in EXTRA_TYPE_COLOURS:
            start = EXTRA_TYPE_COLOURS.index(colour)
            free = [EXTRA_TYPE_COLOURS[(start + k) % len(EXTRA_TYPE_COLOURS)] for k in range(len(EXTRA_TYPE_COLOURS))]
            colour = next((c for c in free if c not in taken), colour)
        colours[name] = colour
        taken.add(colour)
    return colours


def type_label(name: str) -> str:
    """How a type name is written in legends and tick labels."""
    return name.strip().replace("_", " ").capitalize()


def type_initial(name: str) -> str:
    """The abbreviation used in patterns such as ``N-Y-C``; ``T0``, ``T1``... for unnamed ``type_N``."""
    numbered = re.search(r"(\d+)$", name.strip())
    return f"T{numbered.group(1)}" if numbered else (name.strip()[:1].upper() or "?")


def require_matplotlib() -> ModuleType:
    """Import matplotlib for headless rendering, or fail saying exactly what to install.

    Figures are drawn on :class:`matplotlib.figure.Figure` objects (never pyplot), so no GUI backend is
    touched and this works on servers without a display.
    """
    try:
        import matplotlib
        import matplotlib.figure
    except ImportError:
        raise ImportError(INSTALL_HINT) from None
    return matplotlib


def new_figure(width: float, height: float, dpi: int = 100):  # -> matplotlib.figure.Figure
    """A pyplot-free figure (renders with Agg when saved)."""
    require_matplotlib()
    from matplotlib.figure import Figure

    return Figure(figsize=(width, height), dpi=dpi, layout="constrained")


def image_path(path: str | os.PathLike) -> Path:
    """The file a picture asked for as ``path`` is written to: a name without a suffix gets ``.png``
    (matplotlib's own default); ``ValueError`` names a suffix matplotlib cannot write. Cheap, so commands
    check it before their work."""
    require_matplotlib()
    from matplotlib.backend_bases import FigureCanvasBase

    path = Path(path)
    if not path.suffix:
        path = path.with_name(path.name + ".png")
    if path.suffix[1:].lower() not in FigureCanvasBase.get_supported_filetypes():
        raise ValueError(f"{path}: matplotlib cannot write {path.suffix} images; give .png, .pdf or .svg")
    return path


def save_figure(fig, path: str | os.PathLike, dpi: float | None = None) -> Path:
    """Write ``fig`` to :func:`image_path` of ``path`` atomically (a reader never meets half a picture),
    making missing folders; returns the file written."""
    from idenet_infer.files import atomic_write

    path = image_path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_write(path) as fh:
        fig.savefig(fh, format=path.suffix[1:].lower(), dpi=dpi if dpi is not None else "figure")
    return path
