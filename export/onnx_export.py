"""Checkpoint -> one ONNX graph: the encoder with the whether/when/what heads (no trajectory predictor).

The graph takes raw recording coordinates and a mask (the preprocessing is inside the model) and has
dynamic batch and time axes. Opset 17 is the first with LayerNormalization as one op, and the oldest
onnxruntime we support (1.17, see pyproject) runs opsets up to 20; the IR version is pinned to 8 (the
one that goes with opset 17) because newer onnx packages write IR versions that onnxruntime 1.17 rejects.
"""

from __future__ import annotations

import io
import os
import warnings
from pathlib import Path

import onnx
import torch
from torch import Tensor, nn

from idenet_infer.files import atomic_write
from idenet_infer.model_info import INPUT_NAMES, OUTPUT_NAMES
from idenet_infer.pairs import FEATURES
from idenet_train.checkpoint import Checkpoint
from idenet_train.model import IDENet

from .metadata import build_metadata

OPSET = 17
IR_VERSION = 8


class TagGraph(nn.Module):
    """The exported part of IDE-Net: ``(raw, mask) -> (p_whether, p_when, p_what)``."""

    def __init__(self, model: IDENet) -> None:
        super().__init__()
        self.model = model

    def forward(self, raw: Tensor, mask: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        out = self.model.tag(raw, mask)
        return out["p_whether"], out["p_when"], out["p_what"]


def to_onnx(ckpt: Checkpoint, quantization: str = "none") -> onnx.ModelProto:
    """The checked ONNX model of ``ckpt`` with its metadata; nothing is written."""
    # export() restores the wrapper's training flag recursively afterwards, and traces in whatever mode
    # the wrapper is in: eval() on the wrapper itself, or dropout is baked into the graph.
    was_training = ckpt.model.training
    graph = TagGraph(ckpt.model).eval()
    raw = torch.zeros(2, 16, 2, len(FEATURES))
    mask = torch.ones(2, 16, dtype=torch.bool)
    buffer = io.BytesIO()
    with torch.no_grad(), warnings.catch_warnings():
        # Known and harmless: the tracer notes the fixed head split of attention and the LSTM initial
        # state (zeros, sized from the input at run time); parity at several batch sizes checks both.
        warnings.simplefilter("ignore", torch.jit.TracerWarning)
        warnings.filterwarnings("ignore", message="Exporting a model to ONNX with a batch_size other than 1")
        # The pad of the first arc length exports its pads through a reversing slice, which the exporter's
        # constant folding leaves to onnxruntime (which folds it when it loads the graph).
        warnings.filterwarnings("ignore", message="Constant folding - Only steps=1 can be constant folded")
        # The TorchScript exporter is deprecated in favour of torch.export, but it is the one whose LSTM
        # export with dynamic batch/time axes this project has verified (parity at every export).
        warnings.simplefilter("ignore", DeprecationWarning)
        torch.onnx.export(
            graph,
            (raw, mask),
            buffer,
            input_names=list(INPUT_NAMES),
            output_names=list(OUTPUT_NAMES),
            dynamic_axes={
                "raw": {0: "batch", 1: "time"},
                "mask": {0: "batch", 1: "time"},
                "p_whether": {0: "batch"},
                "p_when": {0: "batch", 1: "time"},
                "p_what": {0: "batch", 1: "time"},
            },
            opset_version=OPSET,
            do_constant_folding=True,
            dynamo=False,
        )
    ckpt.model.train(was_training)
    model = onnx.load_from_string(buffer.getvalue())
    model.ir_version = IR_VERSION
    set_metadata(model, build_metadata(ckpt, quantization))
    onnx.checker.check_model(model, full_check=True)
    return model


def set_metadata(model: onnx.ModelProto, props: dict[str, str]) -> None:
    """Replace the model's ``metadata_props`` with ``props`` (plus a readable doc string)."""
    del model.metadata_props[:]
    for key, value in props.items():
        model.metadata_props.add(key=key, value=value)
    model.producer_name = "idenet-export"
    model.doc_string = "IDE-Net whether/when/what tagger; metadata keys idenet.* describe inputs and outputs"


def write_atomic(model: onnx.ModelProto, out: str | os.PathLike) -> Path:
    """Serialise ``model`` to ``out`` via a temporary file in the same folder, so a failure never leaves
    a half-written model where the SDK would load it. A symlink (``models/idenet.onnx``) is written
    through, not replaced."""
    out = Path(os.path.realpath(out))
    out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_write(out) as fh:
        fh.write(model.SerializeToString())
    return out
