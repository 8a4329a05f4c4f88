"""``idenet export``: checkpoint -> checked, parity-tested ONNX file (and optionally its int8 twin).

Nothing is written unless the graph passes ``onnx.checker`` and onnxruntime matches torch within
:data:`idenet_export.parity.TOLERANCE` on every probability; files are written atomically.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import onnxruntime as ort

from idenet_infer.errors import IdenetError
from idenet_infer.layout import TRACKS, find_root
from idenet_infer.tagger import Tagger
from idenet_infer.tracks import load_tracks
from idenet_train.checkpoint import load_checkpoint

from .onnx_export import TagGraph, to_onnx, write_atomic
from .parity import ParityReport, check_parity, parity_batches
from .quantize import Agreement, agreement, quantize_int8

#: One recording per roundabout/intersection kind: real pairs for parity and the int8 agreement.
AGREEMENT_RECORDINGS = (
    "DR_USA_Roundabout_FT/vehicle_tracks_000.csv.gz",
    "DR_USA_Intersection_MA/vehicle_tracks_000.csv.gz",
    "DR_USA_Roundabout_SR/vehicle_tracks_000.csv.gz",
)


class ExportError(IdenetError, RuntimeError):
    """The export produced a graph that fails its own checks; nothing was written (a RuntimeError too,
    as before)."""


@dataclass(frozen=True)
class ExportReport:
    out: Path
    parity: ParityReport
    int8_out: Path | None = None
    int8_agreement: Agreement | None = None


def real_recordings(root: Path | None) -> list[Path]:
    """The parity recordings under the dataset root (:func:`idenet_infer.layout.find_root`), where it is."""
    if root is None:
        return []
    return [p for r in AGREEMENT_RECORDINGS if (p := root / TRACKS / r).is_file()]


def int8_path(out: Path) -> Path:
    """``models/idenet.onnx`` -> ``models/idenet.int8.onnx``."""
    return out.with_name(f"{out.stem}.int8{out.suffix or '.onnx'}")


def export_checkpoint(
    checkpoint: str | os.PathLike,
    out: str | os.PathLike,
    *,
    int8: bool = False,
    recordings: Sequence[Path] | None = None,
    log: Callable[[str], None] = lambda _msg: None,
) -> ExportReport:
    """Export, check parity (random pairs and, when available, real ones), write; with ``int8`` also
    write the quantised model beside it and measure its agreement with fp32 on the real pairs."""
    out = Path(out)
    ckpt = load_checkpoint(checkpoint)
    model = to_onnx(ckpt)
    log(f"exported {model.graph.name or 'graph'}: opset {model.opset_import[0].version}, IR {model.ir_version}")
    recordings = list(recordings) if recordings is not None else real_recordings(find_root())
    real = load_tracks(recordings[0]) if recordings else None
    if real is None:
        log("no INTERACTION recording found (IDENET_DATA): parity on random pairs only")
    session = ort.InferenceSession(model.SerializeToString(), providers=["CPUExecutionProvider"])
    parity = check_parity(TagGraph(ckpt.model), session, parity_batches(real))
    log(str(parity))
    if not parity.ok:
        raise ExportError(f"onnxruntime disagrees with torch: {parity}")
    write_atomic(model, out)
    log(f"wrote {out} ({out.stat().st_size / 1e6:.1f} MB)")
    if not int8:
        return ExportReport(out, parity)
    q_out = int8_path(out)
    write_atomic(quantize_int8(model), q_out)
    log(f"wrote {q_out} ({q_out.stat().st_size / 1e6:.1f} MB)")
    if not recordings:
        log("no INTERACTION recording found: int8 agreement not measured")
        return ExportReport(out, parity, q_out)
    fp32, q8 = Tagger(out, threads=2), Tagger(q_out, threads=2)
    tracks = [load_tracks(p) for p in recordings]
    agree = agreement([fp32.tag(t) for t in tracks], [q8.tag(t) for t in tracks])
    log(str(agree))
    return ExportReport(out, parity, q_out, agree)
