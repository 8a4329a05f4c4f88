"""What an IDE-Net ONNX file says about itself, read from its ``metadata_props``.

The export writes everything inference needs into the model file (feature order, frame interval, type
names in output order, decision thresholds, the proximity pruning distance) so that the SDK holds no copy
of it: swapping the model file swaps all of it together. Every value is stored as JSON under a key
``idenet.<name>``; :data:`METADATA_KEYS` is the contract between ``export/`` and this reader.
"""

from __future__ import annotations

import json
import re
from collections.abc import Mapping
from dataclasses import dataclass, field

from idenet_infer.errors import IdenetError, escaped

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
#: Keys a model may lack (older exports): read as empty when absent. ``type_signature``: the per-type motion
#: signatures the type names were given from, by split (``idenet_train.evaluate.name_types``).
OPTIONAL_KEYS = ("type_signature",)
INPUT_NAMES = ("raw", "mask")
OUTPUT_NAMES = ("p_whether", "p_when", "p_what")


class ModelError(IdenetError):
    """A file that is not a usable IDE-Net ONNX model; the message names the file and the reason."""


@dataclass(frozen=True)
class ModelInfo:
    """The decoded metadata of one model file.

    Attributes:
        source: the model file's path, used in messages.
        model_version: the export's name for the weights (``idenet-<variant>-h<hidden>-<digest>``,
            ``-int8`` added for the int8 twin).
        features: the per-agent raw input features, in input order (must equal ``pairs.FEATURES``).
        frame_interval_ms: the frame interval the network was trained at (ms, 1 to 60,000); other
            recordings at another interval are resampled to it.
        type_names: one per index of the ``p_what`` output's last axis ``[C]``: distinct names of letters,
            digits and ``_`` (the ``p_<type>`` columns).
        whether_threshold: ``p_whether`` above it (0 to 1): the pair interacts.
        when_threshold: ``p_when`` above it (0 to 1): the step is inside the interaction window.
        proximity_m: closest approach above it (m): not interacting without running the network.
        quantization: ``"none"`` or ``"dynamic-int8"``.
        model_config: the network's configuration (``ModelConfig.to_dict()``).
        train_config: the training run's settings (``TrainConfig.to_dict()``).
        train_data: the data it was trained on: scenarios, recordings per split, sample counts.
        metrics: the checkpoint's validation and test metrics.
        type_signature: split -> type name -> motion signature, plus ``"margins"``: where the type names
            came from; empty when the model stores none.

    Example:
        >>> info = Tagger().info  # doctest: +SKIP
        >>> info.type_names, info.whether_threshold, info.frame_interval_ms  # doctest: +SKIP
    """

    source: str
    model_version: str
    features: tuple[str, ...]
    frame_interval_ms: int
    type_names: tuple[str, ...]
    whether_threshold: float
    when_threshold: float
    proximity_m: float
    quantization: str
    model_config: dict
    train_config: dict
    train_data: dict
    metrics: dict
    type_signature: dict = field(default_factory=dict)

    @classmethod
    def from_metadata(cls, props: Mapping[str, str], source: str) -> ModelInfo:
        """Decode ``metadata_props``; raises :class:`ModelError` naming the file and what is missing or malformed."""
        values = {}
        for key in METADATA_KEYS:
            text = props.get(PREFIX + key)
            if text is None:
                raise ModelError(f"{source}: not an IDE-Net model (metadata {PREFIX}{key} missing)")
            try:
                values[key] = json.loads(text)
            except (json.JSONDecodeError, RecursionError):
                raise ModelError(f"{source}: metadata {PREFIX}{key} is not JSON") from None
        for key in OPTIONAL_KEYS:
            text = props.get(PREFIX + key)
            try:
                values[key] = {} if text is None else json.loads(text)
            except (json.JSONDecodeError, RecursionError):
                raise ModelError(f"{source}: metadata {PREFIX}{key} is not JSON") from None
        if values["format"] != METADATA_FORMAT:
            raise ModelError(
                f"{source}: model metadata format {escaped(values['format'])}, "
                f"this idenet_infer reads {METADATA_FORMAT}"
            )
        field = _Field(source, values)
        thresholds = field.get("thresholds", dict)
        type_names = field.names("type_names")
        folded = [name.lower() for name in type_names]  # p_Yielding and p_yielding would be drawn as one type
        if len(type_names) < 1 or len(set(folded)) != len(type_names) or {"when", "none"} & set(folded):
            raise ModelError(
                f"{source}: metadata {PREFIX}type_names must be distinct names (in any case), none of them "
                f"'when' or 'none', got {escaped(type_names)}"
            )
        interval = field.number("frame_interval_ms", values["frame_interval_ms"], 1, 60_000)
        if interval != int(interval):  # frames, steps and timestamps are whole ms
            raise ModelError(f"{source}: metadata {PREFIX}frame_interval_ms must be whole ms, got {interval}")
        return cls(
            source=source,
            model_version=field.get("model_version", str),
            features=tuple(field.names("features")),
            frame_interval_ms=int(interval),
            type_names=tuple(type_names),
            whether_threshold=field.number("thresholds.whether", thresholds.get("whether"), 0.0, 1.0),
            when_threshold=field.number("thresholds.when", thresholds.get("when"), 0.0, 1.0),
            proximity_m=field.number("proximity_m", values["proximity_m"], 0.0, 1e6),
            quantization=field.get("quantization", str),
            model_config=field.get("model_config", dict),
            train_config=field.get("train_config", dict),
            train_data=field.get("train_data", dict),
            metrics=field.get("metrics", dict),
            type_signature=values["type_signature"] if isinstance(values["type_signature"], dict) else {},
        )

    def describe(self) -> list[str]:
        """Lines that say which model this is and where its type names came from (``idenet-tag --version``).

        Every string read from the model file is escaped (:func:`idenet_infer.errors.escaped`): a model is data, and its
        metadata must not be able to move the cursor or recolour a terminal.
        """
        lines = [
            f"model {escaped(self.model_version)} ({escaped(self.source)}, quantization {escaped(self.quantization)})",
            f"types: {', '.join(escaped(n) for n in self.type_names)}",
        ]
        if not self.type_signature:
            return [*lines, "type signatures: not stored in this model"]
        for split, signature in self.type_signature.items():
            if not isinstance(signature, dict):
                continue
            lines.append(f"type signatures named on {escaped(split)}:")
            for name, values in signature.items():
                if name != "margins" and isinstance(values, dict):
                    text = ", ".join(f"{escaped(k)} {_number(v)}" for k, v in values.items())
                    lines.append(f"  {escaped(name)}: {text}")
            margins = signature.get("margins")
            if isinstance(margins, dict):
                lines.append("  margins: " + ", ".join(f"{escaped(k)} {_number(v)}" for k, v in margins.items()))
        return lines


def _number(value: object) -> str:
    if isinstance(value, bool) or not isinstance(value, int | float):
        return escaped(value)
    return f"{value:.3g}" if isinstance(value, float) else str(value)


class _Field:
    """Typed access to decoded metadata values; every mismatch is a :class:`ModelError` naming file and key."""

    def __init__(self, source: str, values: dict) -> None:
        self.source, self.values = source, values

    def _bad(self, key: str, want: str, value: object) -> ModelError:
        return ModelError(
            f"{self.source}: metadata {PREFIX}{key} must be {want}, got {escaped(json.dumps(value))[:80]}"
        )

    def get(self, key: str, kind: type) -> object:
        value = self.values[key]
        if not isinstance(value, kind):
            raise self._bad(key, f"a JSON {'object' if kind is dict else 'string'}", value)
        return value

    def names(self, key: str) -> list[str]:
        value = self.values[key]
        if not isinstance(value, list) or not all(isinstance(v, str) and _NAME.fullmatch(v) for v in value):
            raise self._bad(key, "a list of names (letters, digits, _)", value)
        return value

    def number(self, key: str, value: object, low: float, high: float) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float) or not low <= value <= high:
            raise self._bad(key, f"a number from {low:g} to {high:g}", value)
        return float(value)


def check_no_external_data(model: bytes, source: str) -> None:
    """Refuse an ONNX file whose tensors keep their data in other files (``data_location = EXTERNAL``).

    The shipped and exported models hold all their weights inline; a tensor that points elsewhere can
    only make onnxruntime read a file the user did not choose (``../../etc/passwd``, a symlink), so the
    SDK never loads one. A small reader of the protobuf wire format walks the graph (initializers,
    node attributes, subgraphs, functions) without needing the ``onnx`` package.
    """
    try:
        found = _external_tensor(model, _MODEL)
    except (IndexError, ValueError):
        raise ModelError(f"{source}: not a readable ONNX model (malformed protobuf)") from None
    if found:
        raise ModelError(
            f"{source}: the model keeps tensor data in external files; the SDK loads self-contained models only"
        )


# Protobuf message layouts, as {field number: layout of the embedded message} (onnx.proto3 field numbers).
_TENSOR: dict = {}
_SPARSE = {1: _TENSOR, 2: _TENSOR}
_GRAPH: dict = {}
_ATTRIBUTE = {5: _TENSOR, 6: _GRAPH, 10: _TENSOR, 11: _GRAPH, 22: _SPARSE, 23: _SPARSE}
_NODE = {5: _ATTRIBUTE}
_GRAPH.update({1: _NODE, 5: _TENSOR, 15: _SPARSE})
_FUNCTION = {7: _NODE}
_MODEL = {7: _GRAPH, 25: _FUNCTION}
_TENSOR_DATA_LOCATION = 14
_NAME = re.compile(r"[A-Za-z0-9_]{1,64}")


def _varint(data: bytes, i: int) -> tuple[int, int]:
    value = shift = 0
    while True:
        byte = data[i]
        i += 1
        value |= (byte & 0x7F) << shift
        if byte < 0x80:
            return value, i
        shift += 7
        if shift > 63:
            raise ValueError("varint too long")


def _external_tensor(data: bytes | memoryview, layout: dict, depth: int = 0) -> bool:
    """Whether the message ``data`` (of ``layout``) holds a tensor with external data, at any depth."""
    if depth > 64:
        raise ValueError("nested too deep")
    data = memoryview(data)
    i = 0
    while i < len(data):
        key, i = _varint(data, i)
        number, wire = key >> 3, key & 7
        if wire == 0:
            value, i = _varint(data, i)
            if layout is _TENSOR and number == _TENSOR_DATA_LOCATION and value == 1:
                return True
        elif wire == 1:
            i += 8
        elif wire == 5:
            i += 4
        elif wire == 2:
            size, i = _varint(data, i)
            if i + size > len(data):
                raise ValueError("truncated field")
            inner = layout.get(number)
            if inner is not None and _external_tensor(data[i : i + size], inner, depth + 1):
                return True
            i += size
        else:
            raise ValueError(f"wire type {wire}")
    return False
