"""The metadata an exported model carries: everything the SDK needs to feed it and read its outputs.

Keys and their decoding live in :mod:`idenet_infer.model_info` (the SDK side of the contract); this
module fills them from a checkpoint.
"""

from __future__ import annotations

import hashlib
import json

import torch

from idenet_infer.model_info import METADATA_FORMAT, METADATA_KEYS, OPTIONAL_KEYS, PREFIX, ModelError, ModelInfo
from idenet_infer.pairs import FEATURES
from idenet_train.checkpoint import Checkpoint

#: The window's threshold on p_when: the when head is trained with binary cross-entropy and its offset fitted
#: on validation for this cut. The whether threshold is the model's own (ModelConfig.whether_threshold, fitted
#: on validation for the best every-pair F1 of the calibrated probability).
WHEN_THRESHOLD = 0.5
#: Pairs whose closest approach exceeds this are reported not interacting without running the network.
#: The stop rule only fires inside a stopped car's 10 m front zone, but the TTC rule has no distance
#: bound: cars whose times to a common point differ by < 3 s can be far apart at speed. Over the whole
#: label cache (13,876 rule-positive pairs of all recordings, `idenet label`), the farthest closest
#: approach of a positive pair is 45.9 m (of a not-sure pair 55.4 m); 60 m keeps all of them with a margin.
#: Measured with: s = load_samples("cache/labels"); d = |pos_1 - pos_2| per step;
#: np.minimum.reduceat(d, s.offsets[:-1])[s.whether == 1].max().
PROXIMITY_M = 60.0

INPUTS = {
    "raw": {
        "shape": ["batch", "time", 2, len(FEATURES)],
        "dtype": "float32",
        "features": list(FEATURES),
        "units": "recording coordinates: metres, m/s, cos/sin of the heading; normalised inside the graph",
    },
    "mask": {"shape": ["batch", "time"], "dtype": "bool", "meaning": "valid steps; padding at the end only"},
}
OUTPUTS = {
    "p_whether": {"shape": ["batch"], "meaning": "probability that the pair interacts"},
    "p_when": {"shape": ["batch", "time"], "meaning": "probability that the step is inside the interaction"},
    "p_what": {"shape": ["batch", "time", "type"], "meaning": "softmax over type_names per step"},
}


def weights_digest(model: torch.nn.Module) -> str:
    """A short hash of the weights, so two exports of the same checkpoint carry the same version."""
    h = hashlib.sha256()
    for name, tensor in sorted(model.state_dict().items()):
        h.update(name.encode())
        h.update(tensor.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()[:12]


def type_signature(ckpt: Checkpoint) -> dict:
    """The motion signatures the type names were given from, by split: training's naming
    (``metrics["type_signature_train"]``) and any ``type_signature_val``/``_test`` a check stored, with the
    type names lower-cased as in ``type_names``; empty for a checkpoint that was never named."""
    out = {}
    for split in ("train", "val", "test"):
        signature = ckpt.metrics.get(f"type_signature_{split}")
        if isinstance(signature, dict) and signature:
            out[split] = {(k if k == "margins" else k.strip().lower()): v for k, v in signature.items()}
    return out


def build_metadata(ckpt: Checkpoint, quantization: str = "none") -> dict[str, str]:
    """``metadata_props`` for an export of ``ckpt``: every key of the SDK contract, JSON-encoded."""
    cfg = ckpt.config
    # Lower case: the names become column names (p_noticing) and patterns (noticing>yielding).
    type_names = [name.strip().lower() for name in ckpt.type_names]
    if len(type_names) != cfg.n_types or len(set(type_names)) != len(type_names) or not all(type_names):
        raise ValueError(f"checkpoint type names {ckpt.type_names} do not name its {cfg.n_types} types uniquely")
    values = {
        "format": METADATA_FORMAT,
        "model_version": f"idenet-{cfg.variant}-h{cfg.hidden}-{weights_digest(ckpt.model)}",
        "features": list(FEATURES),
        "inputs": INPUTS,
        "outputs": OUTPUTS,
        "frame_interval_ms": ckpt.frame_interval_ms,
        "type_names": type_names,
        "thresholds": {"whether": cfg.whether_threshold, "when": WHEN_THRESHOLD},
        "proximity_m": PROXIMITY_M,
        "model_config": cfg.to_dict(),
        "train_config": ckpt.train_config,
        "train_data": ckpt.data,
        "metrics": ckpt.metrics,
        "quantization": quantization,
        "type_signature": type_signature(ckpt),
    }
    assert set(values) == set(METADATA_KEYS) | set(OPTIONAL_KEYS), "metadata out of step with idenet_infer.model_info"
    props = {PREFIX + k: json.dumps(v, sort_keys=True, default=str) for k, v in values.items()}
    try:  # what the SDK would refuse on loading (a threshold of 1.5, a type named "when") is refused now
        ModelInfo.from_metadata(props, "the export")
    except ModelError as err:
        raise ValueError(f"the checkpoint would export a model the SDK refuses: {err}") from None
    return props
