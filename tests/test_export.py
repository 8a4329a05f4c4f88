"""``idenet export``: a checked opset-17 graph with its metadata, onnxruntime/torch parity, and int8.

Small random-weight checkpoints keep these fast; the last tests check the shipped model against the
shipped checkpoint.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="export needs torch (pip install 'idenet[train]')")
onnx = pytest.importorskip("onnx", reason="export needs onnx (pip install 'idenet[train]')")

import idenet_export.pipeline  # noqa: E402
import onnxruntime as ort  # noqa: E402
import typer  # noqa: E402
from idenet_cli import export_cmd  # noqa: E402
from idenet_export.metadata import weights_digest  # noqa: E402
from idenet_export.onnx_export import IR_VERSION, OPSET, TagGraph, to_onnx  # noqa: E402
from idenet_export.parity import BATCH_SIZES, LENGTHS, TOLERANCE, ParityReport, random_batch  # noqa: E402
from idenet_export.pipeline import ExportError, export_checkpoint, real_recordings  # noqa: E402
from idenet_export.quantize import agreement  # noqa: E402
from typer.testing import CliRunner  # noqa: E402

from idenet_infer import DEFAULT_MODEL, ModelInfo, Tagger  # noqa: E402
from idenet_train.checkpoint import Checkpoint, load_checkpoint, save_checkpoint  # noqa: E402
from idenet_train.model import PRESETS, IDENet, ModelConfig, extra_inputs  # noqa: E402
from tests import scenes  # noqa: E402
from tests.dataset_helpers import combine  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
TYPES = ["noticing", "yielding", "caution"]
RANDOM_CASES = len(BATCH_SIZES) * len(LENGTHS)


def tiny_checkpoint(path: Path, variant: str = "mixed", dropout: float = 0.01, **inputs: bool) -> Path:
    torch.manual_seed(0)
    cfg = ModelConfig(
        variant=variant, hidden=16, heads=2, blocks=1, dropout=dropout, pos_scale=20.0, vel_scale=5.0, **inputs
    )
    metrics = {"test": {"whether_acc": 0.9}}
    ckpt = Checkpoint(IDENet(cfg).eval(), TYPES, 100, {"epochs": 3}, {"scenarios": ["FT"]}, metrics)
    save_checkpoint(path, ckpt)
    return path


@pytest.fixture(scope="module")
def scene_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    columns = combine(scenes.crossing(1.0), scenes.stop_and_pass(), scenes.following(), scenes.merging())
    return scenes.write_csv(columns, tmp_path_factory.mktemp("scene") / "vehicle_tracks_000.csv")


@pytest.fixture(scope="module")
def exported(tmp_path_factory: pytest.TempPathFactory, scene_file: Path) -> tuple[Path, Path]:
    folder = tmp_path_factory.mktemp("export")
    ckpt = tiny_checkpoint(folder / "tiny.pt")
    export_checkpoint(ckpt, folder / "tiny.onnx", recordings=[scene_file])
    return ckpt, folder / "tiny.onnx"


def test_export_is_a_checked_opset_17_graph_with_dynamic_batch_and_time(exported: tuple[Path, Path]) -> None:
    _, out = exported
    model = onnx.load(out)
    onnx.checker.check_model(model, full_check=True)
    assert model.ir_version == IR_VERSION == 8
    assert [(o.domain, o.version) for o in model.opset_import] == [("", OPSET)] and OPSET == 17
    dims = {i.name: [d.dim_param or d.dim_value for d in i.type.tensor_type.shape.dim] for i in model.graph.input}
    assert dims == {"raw": ["batch", "time", 2, 7], "mask": ["batch", "time"]}
    assert [o.name for o in model.graph.output] == ["p_whether", "p_when", "p_what"]


def test_graph_holds_the_heads_but_not_the_trajectory_predictor(exported: tuple[Path, Path]) -> None:
    ckpt_path, out = exported
    model = load_checkpoint(ckpt_path).model
    weights = sum(int(np.prod(t.dims)) for t in onnx.load(out).graph.initializer)
    tag_part = sum(p.numel() for n, p in model.named_parameters() if not n.startswith(("history", "type_ex", "future")))
    assert weights < tag_part * 1.05 < sum(p.numel() for p in model.parameters())


def test_the_temporal_lstm_is_one_bidirectional_node_over_each_sequences_valid_length(
    exported: tuple[Path, Path],
) -> None:
    """Its two directions export as one ONNX LSTM with ``sequence_lens`` (no reversal gathers around a
    second forward LSTM); parity at every export, on valid steps, shows it computes what torch does."""
    lstms = [n for n in onnx.load(exported[1]).graph.node if n.op_type == "LSTM"]
    assert len(lstms) == 1
    attributes = {a.name: onnx.helper.get_attribute_value(a) for a in lstms[0].attribute}
    assert attributes["direction"] == b"bidirectional" and attributes["hidden_size"] == 8
    assert len(lstms[0].input) >= 5 and lstms[0].input[4]  # sequence_lens: each agent's valid steps
    assert [n.op_type for n in onnx.load(DEFAULT_MODEL).graph.node].count("LSTM") == 1  # the shipped graph too


def test_the_graph_branches_nowhere(exported: tuple[Path, Path]) -> None:
    """A squeeze of an axis whose size the export cannot know becomes an If with a subgraph per call (three
    in the path features' block loop, two in the heads); indexing the axis instead exports as one Gather."""
    from tools.graph_nodes import op_types  # subgraphs included

    assert op_types(onnx.load(exported[1]).graph).count("If") == 0
    shipped = op_types(onnx.load(DEFAULT_MODEL).graph)
    assert (shipped.count("If"), shipped.count("Loop")) == (0, 1)  # the loop over blocks of the pair's steps


def test_metadata_carries_what_inference_needs(exported: tuple[Path, Path]) -> None:
    _, out = exported
    props = {p.key: p.value for p in onnx.load(out).metadata_props}
    info = ModelInfo.from_metadata(props, str(out))
    assert info.type_names == tuple(TYPES) and info.frame_interval_ms == 100
    assert info.features == ("x", "y", "vx", "vy", "cos_psi", "sin_psi", "width")
    assert info.model_config["pos_scale"] == 20.0 and info.model_config["vel_scale"] == 5.0
    assert info.train_data == {"scenarios": ["FT"]} and info.metrics == {"test": {"whether_acc": 0.9}}
    assert info.train_config == {"epochs": 3} and info.quantization == "none"
    assert info.proximity_m == 60.0 and info.model_version.startswith("idenet-mixed-h16-")
    assert json.loads(props["idenet.inputs"])["raw"]["shape"] == ["batch", "time", 2, 7]


#: The shipped kind of model: the small preset's inputs, kinematic types and an isotonic calibration.
SHIPPED_KIND = extra_inputs(PRESETS["small"]) | {
    "types_from_kinematics": True,
    "whether_knots": [0.0, 0.3, 1.0],
    "whether_values": [0.01, 0.6, 0.9],
}


@pytest.mark.parametrize(
    "inputs", [{}, extra_inputs(PRESETS["small"]), SHIPPED_KIND], ids=["paper-inputs", "small-inputs", "shipped-kind"]
)
@pytest.mark.parametrize("variant", ["mixed", "lstm", "transformer"])
def test_onnxruntime_matches_torch_for_every_variant(
    variant: str, inputs: dict, tmp_path: Path, scene_file: Path
) -> None:
    # dropout 0.5: a graph traced in training mode would be far off (and random)
    ckpt = tiny_checkpoint(tmp_path / "m.pt", variant, dropout=0.5, **inputs)
    report = export_checkpoint(ckpt, tmp_path / "m.onnx", recordings=[scene_file])
    assert report.parity.ok and report.parity.cases > RANDOM_CASES  # random batches plus the scene's pairs
    assert max(report.parity.max_abs_diff.values()) <= TOLERANCE
    # and independently of the export's own check, on a batch it never saw
    graph = TagGraph(load_checkpoint(ckpt).model).eval()
    session = ort.InferenceSession(str(tmp_path / "m.onnx"), providers=["CPUExecutionProvider"])
    for batch, length in ((1, 7), (5, 123)):
        raw, mask = random_batch(np.random.default_rng(batch), batch, length)
        with torch.no_grad():
            expected = [t.numpy() for t in graph(torch.from_numpy(raw), torch.from_numpy(mask))]
        got = session.run(None, {"raw": raw, "mask": mask})
        np.testing.assert_allclose(got[0], expected[0], atol=TOLERANCE)
        np.testing.assert_allclose(got[1][mask], expected[1][mask], atol=TOLERANCE)
        np.testing.assert_allclose(got[2][mask], expected[2][mask], atol=TOLERANCE)


def test_parity_on_real_pairs_when_the_data_is_there(tmp_path: Path, data_root: Path) -> None:
    recordings = real_recordings(data_root)
    assert recordings, "no agreement recording under the data root"
    report = export_checkpoint(tiny_checkpoint(tmp_path / "m.pt"), tmp_path / "m.onnx", recordings=recordings[:1])
    assert report.parity.ok and report.parity.cases == RANDOM_CASES + 1 + 48 // 8  # 48 real pairs: 1 alone, 8 per batch


def test_export_writes_nothing_when_parity_fails(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "idenet.onnx"
    out.write_bytes(b"previous model")
    bad = ParityReport({"p_whether": 0.0, "p_when": 3e-3, "p_what": 0.0}, 1)
    monkeypatch.setattr(idenet_export.pipeline, "check_parity", lambda *_: bad)
    with pytest.raises(ExportError, match=r"p_when 3\.0e-03"):
        export_checkpoint(tiny_checkpoint(tmp_path / "m.pt"), out, recordings=[])
    assert out.read_bytes() == b"previous model"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["idenet.onnx", "m.pt"]


def test_a_checkpoint_with_nan_weights_fails_parity_and_writes_nothing(tmp_path: Path) -> None:
    path = tiny_checkpoint(tmp_path / "m.pt")
    ckpt = load_checkpoint(path)
    with torch.no_grad():
        next(ckpt.model.parameters()).fill_(float("nan"))  # what --lr inf used to train
    save_checkpoint(path, ckpt)
    with pytest.raises(ExportError, match="inf"):
        export_checkpoint(path, tmp_path / "nan.onnx", recordings=[])
    assert not (tmp_path / "nan.onnx").exists()


def test_int8_export_is_quantised_loads_in_the_sdk_and_reports_agreement(tmp_path: Path, scene_file: Path) -> None:
    ckpt = tiny_checkpoint(tmp_path / "m.pt")
    report = export_checkpoint(ckpt, tmp_path / "m.onnx", int8=True, recordings=[scene_file])
    assert report.int8_out == tmp_path / "m.int8.onnx"
    ops = {n.op_type for n in onnx.load(report.int8_out).graph.node}
    assert {"DynamicQuantizeLinear", "MatMulInteger"} & ops or "DynamicQuantizeLSTM" in ops
    tagger = Tagger(report.int8_out)
    assert tagger.info.quantization == "dynamic-int8" and tagger.type_names == tuple(TYPES)
    fp32 = Tagger(tmp_path / "m.onnx").info.model_version
    assert tagger.info.model_version == fp32 + "-int8"  # results say which of the two tagged them
    agree = report.int8_agreement
    assert agree is not None and agree.pairs > 0
    assert 0.0 <= agree.whether <= 1.0


def test_a_one_step_batch_runs_and_gives_what_the_same_pair_padded_gives(exported: tuple[Path, Path]) -> None:
    """The first arc length is a pad, not a slice of the (empty) step axis, so T = 1 runs; the SDK still pads
    to two steps for older model files."""
    tagger = Tagger(exported[1])
    raw, _ = random_batch(np.random.default_rng(3), 3, 1)
    alone = tagger.run(raw, np.ones((3, 1), dtype=bool))
    padded = tagger.run(np.repeat(raw, 2, axis=1), np.array([[True, False]] * 3))
    assert alone[0].shape == (3,) and alone[1].shape == (3, 1)
    for one, two in zip(alone, padded, strict=True):
        np.testing.assert_allclose(one, two[:, :1] if one.ndim > 1 else two, atol=1e-6)


def test_agreement_of_a_tagging_with_itself_is_perfect(exported: tuple[Path, Path], scene_file: Path) -> None:
    results = Tagger(exported[1]).tag(scene_file)
    same = agreement([results], [results])
    assert same.pairs == sum(not p.pruned for p in results)
    assert same.whether == 1.0
    assert same.window_pairs == 0 or same.window_iou == 1.0
    assert same.type_frames == 0 or same.types == 1.0


def test_export_command_writes_the_model_and_reports_errors_in_one_line(tmp_path: Path) -> None:
    app = typer.Typer()
    export_cmd.register(app)
    app.command("noop")(lambda: None)  # two commands, so "export" is addressed by name as in `idenet`
    runner = CliRunner()
    ckpt = tiny_checkpoint(tmp_path / "m.pt")
    ok = runner.invoke(app, ["export", str(ckpt), "--out", str(tmp_path / "m.onnx")])
    assert ok.exit_code == 0, ok.stderr
    assert "parity over" in ok.stderr and Tagger(tmp_path / "m.onnx").type_names == tuple(TYPES)
    bad = tmp_path / "bad.pt"
    bad.write_text("not a checkpoint")
    failed = runner.invoke(app, ["export", str(bad), "--out", str(tmp_path / "x.onnx")])
    assert failed.exit_code == 1
    assert failed.stderr.strip().splitlines() == [f"error: {bad}: not an IDE-Net checkpoint (UnpicklingError)"]
    assert not (tmp_path / "x.onnx").exists()


@pytest.mark.parametrize(
    ("out", "message"),
    [("m.txt", "the file name must end in .onnx"), ("nowhere/m.onnx", "does not exist")],
)
def test_export_refuses_an_output_it_cannot_write_before_exporting(tmp_path: Path, out: str, message: str) -> None:
    app = typer.Typer()
    export_cmd.register(app)
    app.command("noop")(lambda: None)
    ckpt = tiny_checkpoint(tmp_path / "m.pt")
    result = CliRunner().invoke(app, ["export", str(ckpt), "--out", str(tmp_path / out)])
    assert result.exit_code == 1
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: --out") and message in lines[0], lines
    assert "parity" not in result.stderr  # refused before the export ran
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.pt"]


def test_shipped_model_is_the_export_of_the_shipped_checkpoint() -> None:
    ckpt = load_checkpoint(REPO / "models" / "idenet.pt")
    tagger = Tagger(DEFAULT_MODEL)
    assert tagger.info.model_version.endswith(weights_digest(ckpt.model))
    assert tagger.type_names == tuple(t.lower() for t in ckpt.type_names)
    assert (REPO / "models" / "idenet.onnx").resolve() == DEFAULT_MODEL
    raw, mask = random_batch(np.random.default_rng(0), 4, 100)
    with torch.no_grad():
        expected = [t.numpy() for t in TagGraph(ckpt.model).eval()(torch.from_numpy(raw), torch.from_numpy(mask))]
    got = tagger.run(raw, mask)
    assert max(float(np.abs(g[mask] - e[mask]).max()) for g, e in zip(got[1:], expected[1:], strict=True)) <= TOLERANCE
    assert float(np.abs(got[0] - expected[0]).max()) <= TOLERANCE


def test_export_through_a_symlink_updates_its_target(tmp_path: Path) -> None:
    target = tmp_path / "package" / "idenet.onnx"
    target.parent.mkdir()
    target.write_bytes(b"old")
    link = tmp_path / "idenet.onnx"
    link.symlink_to(target)
    export_checkpoint(tiny_checkpoint(tmp_path / "m.pt"), link, recordings=[])
    assert link.is_symlink() and Tagger(link).type_names == tuple(TYPES)


def test_type_names_are_exported_lower_case_and_must_be_unique(tmp_path: Path) -> None:
    torch.manual_seed(0)
    model = IDENet(ModelConfig(hidden=16, heads=2, blocks=1)).eval()
    proto = to_onnx(Checkpoint(model, ["Yielding", "Caution", "Noticing"]))
    props = {p.key: p.value for p in proto.metadata_props}
    assert json.loads(props["idenet.type_names"]) == ["yielding", "caution", "noticing"]
    with pytest.raises(ValueError, match="do not name its 3 types uniquely"):
        to_onnx(Checkpoint(model, ["Yielding", "yielding", "Noticing"]))


def test_to_onnx_traces_in_eval_mode_even_from_a_training_model() -> None:
    torch.manual_seed(0)
    model = IDENet(ModelConfig(hidden=16, heads=2, blocks=1, dropout=0.5)).train()
    proto = to_onnx(Checkpoint(model, TYPES))
    assert not any(n.op_type == "Dropout" for n in proto.graph.node)
    assert model.training  # the caller's model is left as it was


def test_export_refuses_a_checkpoint_whose_model_the_sdk_would_refuse(tmp_path: Path, scene_file: Path) -> None:
    ckpt = load_checkpoint(tiny_checkpoint(tmp_path / "tiny.pt"))
    bad = replace(ckpt, model=IDENet(replace(ckpt.config, whether_threshold=1.5)).eval())
    save_checkpoint(tmp_path / "bad.pt", bad)
    with pytest.raises(
        ValueError, match=r"would export a model the SDK refuses: .*thresholds\.whether must be a number"
    ):
        export_checkpoint(tmp_path / "bad.pt", tmp_path / "bad.onnx", recordings=[scene_file])
    assert not (tmp_path / "bad.onnx").exists()


def test_export_int8_refuses_a_twin_that_would_overwrite_the_checkpoint(tmp_path: Path) -> None:
    ckpt = tiny_checkpoint(tmp_path / "m.int8.onnx")  # a checkpoint named like the twin of m.onnx
    before = ckpt.read_bytes()
    app = typer.Typer()
    export_cmd.register(app)
    app.command("noop")(lambda: None)
    result = CliRunner().invoke(app, ["export", str(ckpt), "--out", str(tmp_path / "m.onnx"), "--int8"])
    assert result.exit_code == 1 and "--int8's twin" in result.stderr and "is the input" in result.stderr
    assert ckpt.read_bytes() == before and not (tmp_path / "m.onnx").exists()
