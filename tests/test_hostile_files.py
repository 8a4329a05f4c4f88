"""Model and checkpoint files built to hurt: each is refused with an error naming the file, and none
makes the tools read a file it did not choose, print raw control characters, or run code.

The files are crafted here with ``onnx`` and ``torch`` (the train extra); the SDK under test uses neither.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from idenet_infer import DEFAULT_MODEL, ModelError, Tagger
from idenet_infer.model_info import PREFIX
from tests import scenes
from tests.test_cli_tag import assert_one_line_error, invoke

onnx = pytest.importorskip("onnx", reason="crafting model files needs onnx (pip install 'idenet[train]')")
from onnx import TensorProto, helper  # noqa: E402


def with_metadata(tmp_path: Path, name: str, **changes: str | None) -> Path:
    """The shipped model with some ``idenet.*`` metadata values replaced (None: removed)."""
    model = onnx.load(str(DEFAULT_MODEL))
    props = {p.key: p.value for p in model.metadata_props}
    for key, value in changes.items():
        props.pop(PREFIX + key) if value is None else props.__setitem__(PREFIX + key, value)
    del model.metadata_props[:]
    for key, value in props.items():
        model.metadata_props.add(key=key, value=value)
    path = tmp_path / name
    onnx.save(model, str(path))
    return path


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        (
            {"thresholds": '{"whether": "high", "when": 0.5}'},
            'idenet.thresholds.whether must be a number from 0 to 1, got "high"',
        ),
        ({"thresholds": "[0.5, 0.5]"}, "idenet.thresholds must be a JSON object"),
        ({"thresholds": '{"when": 0.5}'}, "idenet.thresholds.whether must be a number from 0 to 1, got null"),
        ({"type_names": '"caution"'}, "idenet.type_names must be a list of names"),
        ({"type_names": '["a", "a", "b"]'}, "idenet.type_names must be distinct names"),
        ({"type_names": '["when", "b", "c"]'}, "idenet.type_names must be distinct names"),
        ({"type_names": '["Yielding", "yielding", "c"]'}, "must be distinct names (in any case)"),  # one colour
        ({"type_names": '["none", "b", "c"]'}, "none of them 'when' or 'none'"),  # drawn as no interaction
        ({"type_names": '["a", "b"]'}, "metadata names 2 types, the graph's p_what has 3"),
        ({"frame_interval_ms": "100.5"}, "idenet.frame_interval_ms must be whole ms, got 100.5"),
        ({"frame_interval_ms": '"100ms"'}, "idenet.frame_interval_ms must be a number from 1 to 60000"),
        ({"proximity_m": "NaN"}, "idenet.proximity_m must be a number from 0 to 1e+06, got NaN"),
        ({"features": '{"x": 1}'}, "idenet.features must be a list of names"),
        ({"model_version": "[1, 2]"}, "idenet.model_version must be a JSON string"),
        ({"metrics": "{not json"}, "idenet.metrics is not JSON"),
        ({"format": None}, "not an IDE-Net model (metadata idenet.format missing)"),
    ],
)
def test_malformed_model_metadata_is_an_error_naming_the_file_and_key(tmp_path, changes, message):
    path = with_metadata(tmp_path, "bad.onnx", **changes)
    with pytest.raises(ModelError) as err:
        Tagger(path)
    assert str(err.value).startswith(f"{path}: ") and message in str(err.value)
    rec = scenes.write_csv(scenes.crossing(1.0), tmp_path / "rec.csv")
    assert_one_line_error(invoke(rec, "--model", path), f"{path}: ", message)


def test_model_supplied_strings_are_printed_escaped(tmp_path):
    evil = json.dumps("v1\x1b[2J\nerror: forged line\x07")
    path = with_metadata(tmp_path, "evil.onnx", model_version=evil)
    rec = scenes.write_csv(scenes.crossing(1.0), tmp_path / "rec.csv")
    result = invoke(rec, "--model", path)
    assert result.exit_code == 0
    assert "\x1b" not in result.stdout and "\x07" not in result.stdout
    assert "(model v1\\x1b[2J\\nerror: forged line\\x07)" in result.stdout
    assert not any(line.startswith("error: forged") for line in result.stdout.splitlines())


def _external_model(tmp_path: Path, location: str) -> Path:
    """The shipped model with its first initializer moved to an external file at ``location``."""
    model = onnx.load(str(DEFAULT_MODEL))
    tensor = model.graph.initializer[0]
    tensor.ClearField("raw_data")
    tensor.ClearField("float_data")
    tensor.data_location = TensorProto.EXTERNAL
    tensor.external_data.add(key="location", value=location)
    path = tmp_path / "models" / "external.onnx"
    path.parent.mkdir(exist_ok=True)
    onnx.save(model, str(path))
    return path


@pytest.mark.parametrize("location", ["../../../../../../etc/passwd", "weights.bin", "link.bin"])
def test_a_model_with_external_data_is_refused_before_onnxruntime_reads_anything(tmp_path, location):
    path = _external_model(tmp_path, location)
    (path.parent / "weights.bin").write_bytes(np.zeros(4096, np.float32).tobytes())
    (path.parent / "link.bin").symlink_to("/etc/passwd")
    with pytest.raises(ModelError, match=f"{path}: the model keeps tensor data in external files"):
        Tagger(path)


def test_onnxruntime_itself_refuses_external_data_outside_the_model_folder(tmp_path):
    """The pyproject floor (onnxruntime>=1.24.1) is a release with this check; the SDK refuses earlier."""
    import onnxruntime as ort

    path = _external_model(tmp_path, "../../../../../../etc/passwd")
    with pytest.raises(Exception, match="External data path escapes model directory"):
        ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])


def _wrong_when_model(path: Path) -> Path:
    """A graph with the right inputs and metadata whose p_when is [B] instead of [B, T]."""
    raw = helper.make_tensor_value_info("raw", TensorProto.FLOAT, ["batch", "time", 2, 7])
    mask = helper.make_tensor_value_info("mask", TensorProto.BOOL, ["batch", "time"])
    outs = [helper.make_tensor_value_info(n, TensorProto.FLOAT, None) for n in ("p_whether", "p_when", "p_what")]
    three = helper.make_tensor("three", TensorProto.INT64, [1], [3])
    axes = helper.make_tensor("axes", TensorProto.INT64, [1], [2])
    nodes = [
        helper.make_node("Cast", ["mask"], ["m"], to=TensorProto.FLOAT),
        helper.make_node("ReduceMax", ["m"], ["p_whether"], axes=[1], keepdims=0),
        helper.make_node("Identity", ["p_whether"], ["p_when"]),  # wrong: [B]
        helper.make_node("Unsqueeze", ["m", "axes"], ["m3"]),
        helper.make_node("Shape", ["m"], ["bt"]),
        helper.make_node("Concat", ["bt", "three"], ["btc"], axis=0),
        helper.make_node("Expand", ["m3", "btc"], ["p_what"]),
    ]
    graph = helper.make_graph(nodes, "wrong_when", [raw, mask], outs, initializer=[three, axes])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)])
    model.ir_version = 8
    shipped = onnx.load(str(DEFAULT_MODEL))
    for prop in shipped.metadata_props:
        model.metadata_props.add(key=prop.key, value=prop.value)
    onnx.save(model, str(path))
    return path


def test_a_model_whose_p_when_has_the_wrong_shape_is_an_error_naming_it(tmp_path):
    path = _wrong_when_model(tmp_path / "wrong.onnx")
    rec = scenes.write_csv(scenes.crossing(1.0), tmp_path / "rec.csv")
    frames = tmp_path / "frames.csv"
    result = invoke(rec, "--model", path, "--frames", frames, "--pairs", "1-2")
    assert_one_line_error(result, f"{path}: output p_when has shape (1,), expected (1, 136)")
    assert not frames.exists()


class _RunsCode:
    """A pickle that would create a file when unpickled by torch.load(weights_only=False)."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (Path.write_text, (self.marker, "code ran"))


def test_a_crafted_checkpoint_is_refused_without_running_its_code(tmp_path):
    torch = pytest.importorskip("torch")
    from idenet_train.checkpoint import CheckpointError, load_checkpoint

    marker = tmp_path / "pwned.txt"
    evil = tmp_path / "evil.pt"
    torch.save({"format_version": 2, "payload": _RunsCode(marker)}, evil)
    assert not marker.exists()
    with pytest.raises(CheckpointError, match=f"{evil}: not an IDE-Net checkpoint \\(UnpicklingError\\)"):
        load_checkpoint(evil)
    assert not marker.exists()


def test_the_shipped_checkpoint_loads_with_weights_only():
    pytest.importorskip("torch")
    from idenet_train.checkpoint import load_checkpoint

    ckpt = load_checkpoint(Path(__file__).resolve().parents[1] / "models" / "idenet.pt")
    assert ckpt.type_names == ["Yielding", "Noticing", "Caution"] and ckpt.frame_interval_ms == 100


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"format_version": 99}, "an IDE-Net checkpoint of format version 99, this idenet reads 2 (a newer idenet"),
        (
            {"type_names": ["Noticing", "Yielding"]},
            "a damaged IDE-Net checkpoint (ValueError: 2 type names for 3 types)",
        ),
    ],
)
def test_a_checkpoint_of_another_version_or_with_the_wrong_type_count_is_refused_saying_so(tmp_path, change, message):
    torch = pytest.importorskip("torch")
    from idenet_train.checkpoint import CheckpointError, load_checkpoint

    shipped = Path(__file__).resolve().parents[1] / "models" / "idenet.pt"
    payload = torch.load(shipped, map_location="cpu", weights_only=True)
    bad = tmp_path / "bad.pt"
    torch.save({**payload, **change}, bad)
    with pytest.raises(CheckpointError, match=re.escape(message)):
        load_checkpoint(bad)
