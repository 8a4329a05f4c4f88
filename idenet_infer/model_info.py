"""What an IDE-Net ONNX file says about itself, read from its ``metadata_props``.

The export writes everything inference needs into the model file (feature order, frame interval, type
names in output order, decision thresholds, the proximity pruning distance) so that the SDK holds no copy
of it: swapping the model file swaps all of it together. Every value is stored as JSON under a key
``idenet.<name>``; :data:`METADATA_KEYS` is the contract between ``export/`` and this reader.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass

#: Metadata format; bumped when a key changes meaning, so an old SDK refuses a model it would misread.
METADATA_FORMAT = 1
PREFIX = "idenet."
METADATA_KEYS = (
    "format",
    "model_version",
    "features",
    "inputs",
    "outputs",
    "frame_interval_ms",
    "type_names",
    "thresholds",
    "proximity_m",
    "model_config",
    "train_config",
    "train_data",
    "metrics",
    "quantization",
)
INPUT_NAMES = ("raw", "mask")
OUTPUT_NAMES = ("p_whether", "p_when", "p_what")


class ModelError(ValueError):
    """A file that is not a usable IDE-Net ONNX model; the message names the file and the reason."""


@dataclass(frozen=True)
class ModelInfo:
    """The decoded metadata of one model file."""

    source: str
    model_version: str
    features: tuple[str, ...]  # per-agent raw input features, in input order
    frame_interval_ms: int  # the frame interval the network was trained at
    type_names: tuple[str, ...]  # one per index of the p_what output
    whether_threshold: float  # p_whether above it: the pair interacts
    when_threshold: float  # p_when above it: the step is inside the interaction window
    proximity_m: float  # closest approach above it: not interacting without running the network
    quantization: str  # "none" or "dynamic-int8"
    model_config: dict
    train_config: dict
    train_data: dict
    metrics: dict

    @classmethod
    def from_metadata(cls, props: Mapping[str, str], source: str) -> ModelInfo:
        """Decode ``metadata_props``; raises :class:`ModelError` naming what is missing or malformed."""
        values = {}
        for key in METADATA_KEYS:
            text = props.get(PREFIX + key)
            if text is None:
                raise ModelError(f"{source}: not an IDE-Net model (metadata {PREFIX}{key} missing)")
            try:
                values[key] = json.loads(text)
            except json.JSONDecodeError:
                raise ModelError(f"{source}: metadata {PREFIX}{key} is not JSON") from None
        if values["format"] != METADATA_FORMAT:
            raise ModelError(
                f"{source}: model metadata format {values['format']}, this idenet_infer reads {METADATA_FORMAT}"
            )
        return cls(
            source=source,
            model_version=str(values["model_version"]),
            features=tuple(values["features"]),
            frame_interval_ms=int(values["frame_interval_ms"]),
            type_names=tuple(values["type_names"]),
            whether_threshold=float(values["thresholds"]["whether"]),
            when_threshold=float(values["thresholds"]["when"]),
            proximity_m=float(values["proximity_m"]),
            quantization=str(values["quantization"]),
            model_config=values["model_config"],
            train_config=values["train_config"],
            train_data=values["train_data"],
            metrics=values["metrics"],
        )
