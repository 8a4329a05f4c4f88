"""int8 dynamic quantisation and how far its decisions move from fp32.

Raw probability differences say little about whether int8 is usable, so the agreement is measured on
what users read: the interacting decision, the window, and the per-frame type, on real pairs.

Dynamic quantisation picks activation ranges per call, over the whole batch, so an int8 model's output
for a pair depends slightly on which pairs share its batch (fp32 outputs do not).
"""

from __future__ import annotations

import json
import logging
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import onnx
from onnxruntime.quantization import QuantType, quantize_dynamic

from idenet_infer.model_info import PREFIX
from idenet_infer.results import TagResults

from .onnx_export import IR_VERSION

#: What the int8 twin's model version adds to the fp32 model's.
INT8_SUFFIX = "-int8"


def quantize_int8(model: onnx.ModelProto) -> onnx.ModelProto:
    """Dynamic int8 quantisation of the weights (activations quantised at run time), metadata kept but for
    the quantisation and the model version, which gains ``-int8``: results (events JSON, folder runs,
    picture titles) name the model that tagged them, and the int8 twin's decisions differ from fp32's."""
    with tempfile.TemporaryDirectory() as tmp:
        src, dst = Path(tmp) / "fp32.onnx", Path(tmp) / "int8.onnx"
        onnx.save(model, src)
        # quantize_dynamic logs advice to run its pre-processing (shape inference) on the root logger;
        # this graph is already shape-annotated by the exporter, so the advice is noise here.
        root = logging.getLogger()
        level = root.level
        root.setLevel(logging.ERROR)
        try:
            quantize_dynamic(src, dst, weight_type=QuantType.QInt8)
        finally:
            root.setLevel(level)
        quantized = onnx.load(dst)
    quantized.ir_version = IR_VERSION
    del quantized.metadata_props[:]
    for prop in model.metadata_props:
        value = prop.value
        if prop.key == PREFIX + "quantization":
            value = json.dumps("dynamic-int8")
        elif prop.key == PREFIX + "model_version":
            value = json.dumps(json.loads(prop.value) + INT8_SUFFIX)
        quantized.metadata_props.add(key=prop.key, value=value)
    quantized.producer_name, quantized.doc_string = model.producer_name, model.doc_string
    onnx.checker.check_model(quantized)
    return quantized


@dataclass(frozen=True)
class Agreement:
    """int8 against fp32 on the same pairs (pairs pruned by proximity excluded: neither ran)."""

    pairs: int
    whether: float  # fraction of pairs with the same interacting decision
    window_pairs: int  # pairs where either model has a window
    window_iou: float  # mean IoU of the windows over those pairs (0 where only one has a window)
    type_frames: int  # frames inside both windows
    types: float  # fraction of those frames with the same type

    def __str__(self) -> str:
        return (
            f"int8 vs fp32 on {self.pairs} real pairs: interacting decision agrees on {self.whether:.1%}; "
            f"window IoU {self.window_iou:.3f} over {self.window_pairs} pairs with a window; "
            f"per-frame type agrees on {self.types:.1%} of {self.type_frames} frames"
        )


def agreement(reference: list[TagResults], other: list[TagResults]) -> Agreement:
    """Compare two taggings of the same recordings and pairs, decision by decision."""
    same, ious, type_same, type_frames, n = 0, [], 0, 0, 0
    for ref_rec, oth_rec in zip(reference, other, strict=True):
        for a, b in zip(ref_rec, oth_rec, strict=True):
            if a.pruned:
                continue
            n += 1
            same += a.interacting == b.interacting
            if a.window is None and b.window is None:
                continue
            if a.window is None or b.window is None:
                ious.append(0.0)
                continue
            ious.append(a.window.iou(b.window))
            both = [(s, t) for s, t in zip(a.types, b.types, strict=True) if s is not None and t is not None]
            type_frames += len(both)
            type_same += sum(s == t for s, t in both)
    return Agreement(
        pairs=n,
        whether=same / n if n else float("nan"),
        window_pairs=len(ious),
        window_iou=float(np.mean(ious)) if ious else float("nan"),
        type_frames=type_frames,
        types=type_same / type_frames if type_frames else float("nan"),
    )
