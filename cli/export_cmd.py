"""``idenet export``: a checkpoint to the ONNX model the SDK and ``idenet-tag`` run."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ._exit import user_errors


def export(
    checkpoint: Annotated[Path, typer.Argument(help="IDE-Net checkpoint (.pt) written by training.")],
    out: Annotated[Path, typer.Option("--out", "-o", help="Where to write the ONNX model.")] = Path(
        "models/idenet.onnx"
    ),
    int8: Annotated[
        bool,
        typer.Option(
            "--int8",
            help="Also write <out>.int8.onnx (dynamic quantisation) and report its agreement with fp32 on real "
            "pairs. For experiments: on the shipped model it is no faster than fp32 (docs/BENCHMARKS.md), so it "
            "is not shipped.",
        ),
    ] = False,
) -> None:
    """Export the whether/when/what part of a checkpoint to ONNX, checked against torch before writing.

    Example:

    \b
      idenet export models/idenet.pt --out idenet_infer/model/idenet.onnx
    """
    from idenet_export.pipeline import export_checkpoint, int8_path

    from ._options import check_not_input, check_writable

    with user_errors():  # ExportError is an IdenetError
        check_writable(out, "--out", (".onnx",))  # before the export and its parity check
        check_not_input(out, "--out", [checkpoint])
        if int8:  # the twin is written too: the same checks, or a failure after the fp32 file is written
            check_writable(int8_path(out), "--int8's twin", (".onnx",))
            check_not_input(int8_path(out), "--int8's twin", [checkpoint])
        export_checkpoint(checkpoint, out, int8=int8, log=lambda msg: typer.echo(msg, err=True))


def register(app: typer.Typer) -> None:
    app.command("export")(export)
