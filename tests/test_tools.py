"""The research scripts under tools/: a user's mistake is one ``error:`` line (exit 1) found before the long
work, nothing half-written; results are labelled by what the checkpoints were trained on; Ctrl-C exits 130.

The expensive steps (training, the heuristic's grid search) are replaced where a test does not need them."""

from __future__ import annotations

import argparse
import importlib
import json
import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from idenet_infer.tracks import tracks_from_columns
from idenet_train.checkpoint import Checkpoint, save_checkpoint
from idenet_train.dataset import Samples, label_recording, save_samples
from idenet_train.labels import LabelConfig
from idenet_train.model import PRESETS, IDENet
from tests import scenes
from tests.synthetic_samples import make_samples

FT, MA, GL = "DR_USA_Roundabout_FT", "DR_USA_Intersection_MA", "DR_USA_Intersection_GL"
NAMES = ["Yielding", "Noticing", "Caution"]
#: What marks a finished run (idenet_train.train.finalized).
FINISHED = {"val": {"every_pair": {"f1": 0.9, "when_iou_acc": 0.95}}, "val_before_offset": {}, "best_epoch": 1}


def _checkpoint(path: Path, scenarios=(FT,), *, finished: bool = True, model: IDENet | None = None, **extra) -> Path:
    metrics = FINISHED if finished else {"val": FINISHED["val"]}
    model = model or IDENet(PRESETS["small"])
    save_checkpoint(path, Checkpoint(model, NAMES, data={"scenarios": list(scenarios)}, metrics=metrics, **extra))
    return path


def _one_line_error(capsys, *words: str) -> str:
    """The captured stderr, checked to be one ``error:`` line holding ``words``, with nothing on stdout."""
    captured = capsys.readouterr()
    assert captured.err.startswith("error: ") and captured.err.count("\n") == 1, captured.err
    assert "Traceback" not in captured.err and captured.out == ""
    for word in words:
        assert word in captured.err, captured.err
    return captured.err


def _cache(root: Path, recordings: dict[str, list[str]], n: int = 8) -> Path:
    """A label cache of ``n`` synthetic pairs per recording (recording index % 10: 0 test, 1 val, else train)."""
    for k, (scenario, names) in enumerate(recordings.items()):
        for j, recording in enumerate(names):
            s = make_samples(n, seed=10 * k + j, min_len=12, max_len=24, scenario=scenario, recording=recording)
            save_samples(s, root / scenario / f"{recording}.npz")
    return root


@pytest.fixture
def cache3(tmp_path) -> Path:
    """Three scenarios, a test, a val and a train recording each."""
    names = ["vehicle_tracks_000", "vehicle_tracks_001", "vehicle_tracks_002"]
    return _cache(tmp_path / "labels", {FT: names, MA: names, GL: names})


# -- the shared Ctrl-C handling --------------------------------------------------------------------------------

TOOLS = [
    "average_weights",
    "calibration_folds",
    "false_waits",
    "graph_nodes",
    "label_changes",
    "label_diff",
    "profile_graph",
    "seed_spread",
    "threshold_bounds",
    "transfer",
    "wait_rates",
]


@pytest.mark.parametrize("tool", TOOLS)
def test_every_tool_turns_ctrl_c_into_one_line_and_exit_130(tool, monkeypatch, capsys):
    main = importlib.import_module(f"tools.{tool}").main

    def interrupt(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(argparse.ArgumentParser, "parse_args", interrupt)
    assert main() == 130
    err = capsys.readouterr().err
    assert err.startswith("interrupted: ") and err.count("\n") == 1 and "Traceback" not in err


# -- graph_nodes ------------------------------------------------------------------------------------------------


def test_graph_nodes_counts_the_loop_body_and_what_onnxruntime_leaves(capsys):
    import onnx

    from idenet_infer import DEFAULT_MODEL
    from tools.graph_nodes import main, op_types

    top = onnx.load(DEFAULT_MODEL).graph
    loop = next(n for n in top.node if n.op_type == "Loop")
    body = onnx.helper.get_attribute_value(next(a for a in loop.attribute if a.name == "body"))
    assert len(op_types(top)) == len(top.node) + len(body.node) > len(top.node)
    assert main([str(DEFAULT_MODEL)]) == 0
    line = capsys.readouterr().out.strip()
    exported, after = (int(w) for w in re.findall(r"(\d+) (?:nodes as exported|after)", line))
    assert exported == len(op_types(top)) and 0 < after < exported  # the optimiser folds constants away


def test_graph_nodes_refuses_a_file_that_is_no_graph_in_one_line(tmp_path, capsys):
    from tools.graph_nodes import main

    (tmp_path / "junk.onnx").write_text("not a graph")
    assert main([str(tmp_path / "junk.onnx")]) == 1
    _one_line_error(capsys, "junk.onnx: not a readable ONNX graph")
    assert main([str(tmp_path / "missing.onnx")]) == 1
    _one_line_error(capsys, "missing.onnx: no such file")


# -- profile_graph ----------------------------------------------------------------------------------------------


def _shares(out: str, title: str) -> dict[str, float]:
    """The rows of one of the tool's markdown tables: name -> share (%)."""
    block = out.split(f"| {title} | share |")[1].split("\n\n")[0]
    rows = [line.split(" | ") for line in block.splitlines()[2:] if line.startswith("| ")]
    return {row[0].removeprefix("| "): float(row[1].rstrip("%")) for row in rows}


def test_profile_graph_splits_the_shipped_graphs_kernel_time_into_shares_that_add_up(tmp_path, capsys):
    from tools.profile_graph import LOOP_BODY, main

    path = tmp_path / "crossing.csv"
    scenes.write_csv(scenes.crossing(1.0), path)
    assert main([str(path), "--passes", "1", "--top", "1000"]) == 0
    out = capsys.readouterr().out
    assert out.startswith(f"{path} with ") and "CPU-s per pass" in out
    kernels, runs = (float(v) for v in re.search(r"kernel time ([\d.]+) s of ([\d.]+) s in onnxruntime", out).groups())
    assert 0 < kernels <= runs  # the loop's body counted once: twice would pass the runs' own time
    for title in ("operator", "module"):
        shares = _shares(out, title)
        assert sum(shares.values()) == pytest.approx(100.0, abs=0.05 * len(shares))  # each row rounded to 0.1 %
    operators, modules = _shares(out, "operator"), _shares(out, "module")
    # the loop node keeps its own overhead, less than its body's kernels (counted with it, under its module)
    assert operators["LSTM"] > 0 and 0 < operators["Loop"] < modules[LOOP_BODY] - operators["Loop"]
    assert modules[LOOP_BODY] > 0 and modules["interaction/blocks.0/temporal"] > 0


def test_profile_graph_refuses_a_missing_recording_and_bad_counts_in_one_line(tmp_path, capsys):
    from tools.profile_graph import main

    assert main([str(tmp_path / "missing.csv")]) == 1
    _one_line_error(capsys, "missing.csv")
    assert main([str(tmp_path / "missing.csv"), "--passes", "0"]) == 1
    _one_line_error(capsys, "--passes and --top must be at least 1")


def test_a_nodes_module_is_read_from_its_name():
    from tools.profile_graph import GRAPH_LEVEL, LOOP_BODY, module_of

    assert module_of("/interaction/blocks.0/spatial/layer/mlp/mlp.0/MatMul", set()) == "interaction/blocks.0/spatial"
    assert module_of("/interaction/embed/MatMul", set()) == "interaction/embed"
    assert module_of("/what_head/conv2/Conv", set()) == "what_head"
    assert module_of("/Concat_8", set()) == module_of("Gelu_token_1", set()) == GRAPH_LEVEL
    assert module_of("/Gather_29/GatherSliceToSplitFusion", set()) == GRAPH_LEVEL  # fused by onnxruntime
    assert module_of("/Sub_3", {"/Sub_3"}) == LOOP_BODY


# -- false_waits ------------------------------------------------------------------------------------------------


def _recording(root: Path, suffix: str, recording: str = "vehicle_tracks_001") -> Samples:
    """:func:`scenes.stop_and_pass` plus four cars that stop at car 1's spot once it has gone, written under
    ``root`` in the official layout (without a map) as ``recording + suffix``; its samples, as labelled."""
    scene = scenes.stop_and_pass(wait_s=5.0)
    for k in range(4):
        start = 1 + (15 + 10 * k) * scenes.HZ
        knots_v = [6.0, 6.0, 0.0, 0.0, 6.0]
        other = scenes._track(str(3 + k), start, (0.0, scene["y"][0]), np.pi / 2, [0, 1, 3, 5, 7], knots_v, 10.0)
        scene = {key: np.concatenate([scene[key], other[key]]) for key in scene}
    path = root / "recorded_trackfiles" / FT / f"{recording}{suffix}"
    path.parent.mkdir(parents=True, exist_ok=True)
    scenes.write_csv(scene, path)
    return label_recording(tracks_from_columns(scene), [], LabelConfig(), scenario=FT, recording=recording)


@pytest.mark.parametrize("suffix", [".csv", ".csv.gz"])
def test_false_waits_reads_the_recording_uncompressed_or_gzipped(tmp_path, suffix):
    from tools.false_waits import longest_standstills, readings, recording_file

    samples = _recording(tmp_path, suffix)
    assert recording_file(tmp_path, FT, "vehicle_tracks_001").name == f"vehicle_tracks_001{suffix}"
    pair = samples.subset(np.flatnonzero((samples.track_ids == ["1", "2"]).all(axis=1)))
    rule = LabelConfig()
    read = readings(pair, longest_standstills(pair, rule.stop_positive_s, rule.stop_speed_mps), tmp_path, rule)
    assert read["spot_rate"][0] == 1.0  # the four followers stop at its spot
    assert read["stops_ahead"][0] == 0.0  # ... first in their queues, none farther ahead


def test_stacking_recalls_the_waits_of_a_recording_by_what_the_other_recordings_teach():
    pytest.importorskip("sklearn")
    from types import SimpleNamespace

    from tools.false_waits import stacked_calls

    rng = np.random.default_rng(0)
    n = 400  # four recordings whose waits are negative exactly where the traffic stops ahead (share 1)
    share = rng.integers(0, 2, n).astype(float)
    whether = np.where(share > 0.5, 0, 1).astype(np.int8)
    samples = SimpleNamespace(
        whether=whether, scenario=np.full(n, "FT"), recording=np.repeat(["r0", "r1", "r2", "r3"], n // 4)
    )
    p_whether = np.full(n, 0.9, np.float32)  # the model calls every wait
    calls = stacked_calls(samples, p_whether, p_whether > 0.5, share, use_share=True)
    assert (calls == (whether == 1)).all()  # each recording's calls fitted on the other three
    control = stacked_calls(samples, p_whether, p_whether > 0.5, share, use_share=False)
    assert control.all() or not control.any()  # p_whether alone cannot tell them apart
    share[:5] = np.nan  # no share: the model's call stands
    assert stacked_calls(samples, p_whether, p_whether > 0.5, share, use_share=True)[:5].all()


def test_false_waits_without_scikit_learn_is_one_line_before_the_work(monkeypatch, capsys):
    import sys

    import tools.false_waits

    monkeypatch.setitem(sys.modules, "sklearn", None)  # as without the viz extra
    monkeypatch.setattr(tools.false_waits, "resolve_cache", lambda *a: pytest.fail("read before the check"))
    assert tools.false_waits.main([]) == 1
    _one_line_error(capsys, "needs scikit-learn: pip install '.[train,viz]'")


def test_the_others_stop_ahead_share_counts_first_stops_in_the_lane_ahead_against_those_at_the_spot():
    from tools.false_waits import stops_ahead_share

    north = np.pi / 2  # a car standing at the origin heading north (+y)
    stops = {
        "x": np.array([0.5, -0.5, 0.0, 0.0, 0.0, 8.0, 0.0]),
        "y": np.array([10.0, 20.0, 25.0, 1.0, 15.0, 10.0, 40.0]),
        "psi": np.array([north, north, north, north, -north, north, north]),
        "id": np.array(["3", "4", "5", "6", "7", "8", "9"]),
    }  # 3 ahead in the lane, 1 at the spot; against the heading, another lane, beyond 26 m: not counted
    assert stops_ahead_share(stops, 0.0, 0.0, 0.0, 1.0, own="1") == pytest.approx(0.75)
    assert np.isnan(stops_ahead_share(stops, 0.0, 0.0, 0.0, 1.0, own="3"))  # its own stop left out: 3 too few
    assert np.isnan(stops_ahead_share(stops, 0.0, 0.0, 1.0, 0.0, own="1"))  # heading east: none in its lane


@pytest.fixture
def waits_cache(tmp_path) -> tuple[Path, Path, Path]:
    """An INTERACTION root with one uncompressed validation recording, its label cache and a checkpoint."""
    root = tmp_path / "root"
    samples = _recording(root, ".csv")
    cache = tmp_path / "labels"
    save_samples(samples, cache / FT / "vehicle_tracks_001.npz")
    return root, cache, _checkpoint(tmp_path / "model.pt")


def test_false_waits_tabulates_an_uncompressed_root(waits_cache, capsys):
    from tools.false_waits import main

    root, cache, checkpoint = waits_cache
    args = ["--checkpoint", str(checkpoint), "--data", str(cache), "--root", str(root), "--split", "val"]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert out.startswith("val: FT;") and "| false positives |" in out and "every-pair F1" in out
    assert re.search(r"\n\d+ of the model's \d+ false positives are such waits\n", out)


def test_false_waits_refuses_a_wrong_root_naming_it_before_the_model_runs(waits_cache, tmp_path, capsys, monkeypatch):
    import idenet_train.baselines
    from tools.false_waits import main

    def no_network(*args, **kwargs):
        raise AssertionError("the model ran before the root was checked")

    monkeypatch.setattr(idenet_train.baselines, "network", no_network)
    _, cache, checkpoint = waits_cache
    args = ["--checkpoint", str(checkpoint), "--data", str(cache), "--split", "val"]
    assert main([*args, "--root", str(tmp_path / "nowhere")]) == 1
    err = _one_line_error(capsys, "--root", "nowhere")
    assert "--data" not in err
    other = tmp_path / "other"  # a root, but not the one the cache was labelled from
    (other / "recorded_trackfiles" / FT).mkdir(parents=True)
    assert main([*args, "--root", str(other)]) == 1
    _one_line_error(capsys, "--root", f"{FT}/vehicle_tracks_001.csv or .csv.gz")


@pytest.mark.realdata
def test_false_waits_finds_the_shared_recordings(data_root):
    from idenet_infer.layout import recording_name, recordings, scenarios
    from tools.false_waits import recording_file

    scenario = scenarios(data_root)[0]
    first = recordings(data_root, scenario)[0]
    assert recording_file(data_root, scenario, recording_name(first)) == first


# -- seed_spread ------------------------------------------------------------------------------------------------


def _network_row() -> dict:
    every = {
        "precision": 0.8,
        "recall": 0.9,
        "f1": 0.847,
        "scenarios": {FT: {"f1": 0.5}, GL: {"f1": None}},  # GL without positives: no F1
        "sources": {"stop": {"recall": 0.75}},
        "when_iou_acc": 0.95,
        "calibration": {"ece": 0.012},
    }
    return {"every_pair": every, "balanced": {"whether_acc": 0.97, "when_iou_acc": 0.95}}


@pytest.fixture
def seed_run(tmp_path) -> tuple[Path, Path, Path]:
    test, type_check = tmp_path / "test.json", tmp_path / "type_check.json"
    test.write_text(json.dumps({"baselines": {"methods": {"network": _network_row()}}}))
    type_check.write_text(json.dumps({"names": {"agree": True}, "share_gap": {"gap": 0.031}}))
    return _checkpoint(tmp_path / "best.pt"), test, type_check


def test_seed_spread_tabulates_a_finished_run_without_a_note(seed_run, capsys):
    from tools.seed_spread import main

    checkpoint, test, type_check = seed_run
    assert main(["--run", f"s1={checkpoint}:{test}:{type_check}"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 3  # head, rule, the run: no note
    assert lines[2].startswith("| s1 | 0.900 / 0.950 | 0.800 | 0.900 | **0.847** | n/a / 0.500 |")


def test_seed_spread_flags_a_run_that_is_not_finalized(seed_run, tmp_path, capsys):
    from tools.seed_spread import main

    _, test, _ = seed_run
    stopped = _checkpoint(tmp_path / "stopped.pt", finished=False)
    assert main(["--run", f"s2={stopped}:{test}"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[2].startswith("| s2 |") and out[-1].startswith(f"not finalized: s2 ({stopped})")
    assert "stale" in out[-1]


@pytest.mark.parametrize(
    ("place", "content", "words"),
    [
        ("test", {"checkpoint": "x.pt", "test": {}}, ["has no baselines", "--baselines"]),
        ("test", {"baselines": {"methods": {"standstill": {}}}}, ["has no baselines.methods.network"]),
        ("test", "not json {", ["not a JSON file"]),
        ("test", [1, 2], ["not a JSON object"]),
        ("type_check", {"baselines": {}}, ["has no names", "idenet type-check"]),
        ("checkpoint", "not a checkpoint", ["not an IDE-Net checkpoint"]),
    ],
)
def test_seed_spread_names_the_file_and_what_it_lacks(seed_run, tmp_path, capsys, place, content, words):
    from tools.seed_spread import main

    files = dict(zip(("checkpoint", "test", "type_check"), seed_run, strict=True))
    bad = tmp_path / f"bad_{place}{files[place].suffix}"
    bad.write_text(content if isinstance(content, str) else json.dumps(content))
    files[place] = bad
    assert main(["--run", "s1=" + ":".join(map(str, files.values()))]) == 1
    _one_line_error(capsys, "--run s1", str(bad), *words)


def test_seed_spread_refuses_a_checkpoint_without_validation_figures(seed_run, tmp_path, capsys):
    from tools.seed_spread import main

    _, test, _ = seed_run
    bare = tmp_path / "bare.pt"
    save_checkpoint(bare, Checkpoint(IDENet(PRESETS["small"]), NAMES))
    assert main(["--run", f"s1={bare}:{test}"]) == 1
    _one_line_error(capsys, str(bare), "has no val")


# -- transfer ---------------------------------------------------------------------------------------------------


@pytest.fixture
def no_work(monkeypatch):
    """Any training, subset cache or heuristic fit fails the test: the mistake must be found before."""
    import tools.transfer

    def work(*args, **kwargs):
        raise AssertionError("work began before the mistake was found")

    for name in ("train_run", "standstill_fit", "subset_cache"):
        monkeypatch.setattr(tools.transfer, name, work)


@pytest.mark.parametrize(
    ("extra", "words"),
    [
        (["--results", "{tmp}"], ["--results", "is a folder"]),
        (["--results", "{tmp}/missing/RESULTS.md"], ["--results", "does not exist"]),
        (["--results", "{tmp}/RESULTS.txt"], ["--results", ".md"]),
        (["--finetune-lr", "nan"], ["--finetune-lr nan"]),
        (["--finetune-lr", "inf"], ["--finetune-lr inf"]),
        (["--finetune-lr", "0"], ["--finetune-lr 0"]),
        (["--recordings", "0"], ["--recordings 0", "1 or more"]),
        (["--recordings", "-1"], ["--recordings -1", "1 or more"]),
        (["--epochs", "0"], ["--epochs 0"]),
        (["--checkpoint", "MA={tmp}/junk.pt"], ["--checkpoint MA=", "not an IDE-Net checkpoint"]),
        (["--checkpoint", "MA={tmp}/all.pt"], ["trained on", "the held-out MA among them"]),
        (["--checkpoint", "MA={tmp}/stopped.pt"], ["not finalized", "--finalize"]),
        (["--split", "val", "--heldout", "GL"], ["no val recordings of GL"]),
    ],
)
def test_transfer_refuses_a_mistake_before_any_work(cache3, tmp_path, capsys, no_work, extra, words):
    from tools.transfer import main

    (tmp_path / "junk.pt").write_text("not a checkpoint")
    _checkpoint(tmp_path / "all.pt", [GL, MA, FT])
    _checkpoint(tmp_path / "stopped.pt", [GL, FT], finished=False)
    for f in cache3.glob(f"{GL}/*_001.npz"):  # GL without validation recordings
        f.unlink()
    out = tmp_path / "runs"
    args = ["--data", str(cache3), "--heldout", "MA", "--out", str(out)]
    assert main([*args, *(a.format(tmp=tmp_path) for a in extra)]) == 1
    _one_line_error(capsys, *words)
    assert not out.exists()  # nothing written


def test_transfer_refuses_a_cache_with_no_other_scenario_to_train_on(tmp_path, capsys, no_work):
    from tools.transfer import main

    cache = _cache(tmp_path / "labels", {FT: ["vehicle_tracks_000", "vehicle_tracks_001", "vehicle_tracks_002"]})
    assert main(["--data", str(cache), "--heldout", "FT", "--out", str(tmp_path / "runs")]) == 1
    _one_line_error(capsys, "--heldout FT", "no other scenario to train on")


@pytest.mark.parametrize("stage", ["best.pt", "stage1/best.pt", "stage1/last.pt"])
def test_transfer_refuses_a_kept_run_trained_on_other_scenarios(cache3, tmp_path, capsys, no_work, stage):
    from tools.transfer import main

    kept = _checkpoint(tmp_path / "runs" / "MA" / stage, [FT], finished=False)  # not on GL and FT, MA's others
    if stage.endswith("best.pt"):
        kept = _checkpoint(kept, [FT])
    assert main(["--data", str(cache3), "--heldout", "MA", "--out", str(tmp_path / "runs")]) == 1
    _one_line_error(capsys, str(kept.parent if stage.endswith("last.pt") else kept), "trained on FT, not on GL, FT")


@pytest.mark.parametrize(
    ("files", "words"),
    [
        ({"metrics.jsonl": b"{}\n"}, ["a run stopped before its last.pt (metrics.jsonl)", "remove it"]),
        ({"last.pt": b"not a checkpoint"}, ["last.pt: not an IDE-Net checkpoint", "remove it"]),
    ],
)
def test_transfer_refuses_a_stopped_stage_it_cannot_resume_before_any_work(
    cache3, tmp_path, capsys, no_work, files, words
):
    from tools.transfer import main

    stage = tmp_path / "runs" / "MA" / "stage1"
    stage.mkdir(parents=True)
    for name, content in files.items():
        (stage / name).write_bytes(content)
    assert main(["--data", str(cache3), "--heldout", "MA", "--out", str(tmp_path / "runs")]) == 1
    _one_line_error(capsys, *words)


def test_transfer_reports_the_scenarios_the_scored_checkpoint_was_trained_on(cache3, tmp_path, capsys, monkeypatch):
    import tools.transfer
    from idenet_train.baselines import StandstillParams
    from tools.transfer import main

    def no_training(*args, **kwargs):
        raise AssertionError("a given checkpoint is not trained again")

    monkeypatch.setattr(tools.transfer, "train_run", no_training)
    fitted_on = []
    fit = {"scenarios": [FT], "recordings": 1, "n_pairs": 8, "f1": 0.5}
    monkeypatch.setattr(
        tools.transfer,
        "standstill_fit",
        lambda cache, scenarios, run: fitted_on.append(scenarios) or (StandstillParams(), fit),
    )
    given = _checkpoint(tmp_path / "ft.pt", [FT])  # trained on FT alone, though GL is in the cache too
    md = tmp_path / "RESULTS.md"
    args = ["--data", str(cache3), "--heldout", "MA", "--out", str(tmp_path / "runs"), "--results", str(md)]
    assert main([*args, "--checkpoint", f"MA={given}"]) == 0
    run = json.loads((tmp_path / "runs" / "MA" / "transfer.json").read_text())
    assert run["trained_on"] == [FT] and run["checkpoint"] == str(given)
    assert fitted_on == [[FT]]  # the heuristic learns from what the network learnt from, not from GL too
    assert "**held out MA, trained on FT**" in md.read_text()


def test_transfer_resumes_a_stopped_stage_and_refuses_one_on_other_scenarios(tmp_path, monkeypatch):
    import subprocess

    import tools.transfer
    from idenet_train.cache import DataError

    calls = []
    monkeypatch.setattr(subprocess, "call", lambda argv, env: calls.append(argv) or 0)
    run = tmp_path / "MA"
    tools.transfer.train_run(tmp_path, [GL, FT], run, "small", None)  # nothing there yet: a new run
    _checkpoint(run / "last.pt", [FT, GL], finished=False)  # stopped in its third epoch, say
    tools.transfer.train_run(tmp_path, [GL, FT], run, "small", None)
    assert "--resume" not in calls[0] and "--config" in calls[0]
    assert "--resume" in calls[1] and "--config" not in calls[1]  # the run keeps its own preset
    with pytest.raises(DataError, match="a stopped run trained on FT, GL, not on GL, MA"):
        tools.transfer.train_run(tmp_path, [GL, MA], run, "small", None)
    with pytest.raises(DataError, match=r"a stopped run started from scratch, not from .*stage1/best\.pt"):
        tools.transfer.train_run(tmp_path, [GL, FT], run, "small", None, init=run / "stage1" / "best.pt")
    assert len(calls) == 2


def test_transfer_interrupted_exits_130_saying_what_is_kept(cache3, tmp_path, capsys, monkeypatch):
    import tools.transfer
    from tools.transfer import main

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(tools.transfer, "train_run", interrupted)
    md = tmp_path / "RESULTS.md"
    args = ["--data", str(cache3), "--heldout", "MA", "--out", str(tmp_path / "runs"), "--results", str(md)]
    assert main(args) == 130
    err = capsys.readouterr().err.splitlines()
    assert err[-1].startswith("interrupted: ") and "kept" in err[-1] and "Traceback" not in "\n".join(err)
    assert not md.exists()


# -- average_weights --------------------------------------------------------------------------------------------


@pytest.fixture
def two(tmp_path) -> list[Path]:
    return [_checkpoint(tmp_path / f"{i}.pt") for i in range(2)]


@pytest.mark.parametrize(
    ("out", "words"),
    [
        ("folder", ["is a folder"]),
        ("file.txt/best.pt", ["is a file, not a folder"]),
        ("0.pt", ["is the input"]),
        ("soup.bin", [".pt"]),
    ],
)
def test_average_weights_checks_out_before_reading_the_checkpoints(two, tmp_path, capsys, monkeypatch, out, words):
    import tools.average_weights
    from tools.average_weights import main

    (tmp_path / "folder").mkdir()
    (tmp_path / "file.txt").write_text("a file")
    before = (tmp_path / "0.pt").read_bytes()

    def not_yet(path):
        raise AssertionError("a checkpoint was read before --out was checked")

    monkeypatch.setattr(tools.average_weights, "load_checkpoint", not_yet)
    assert main([*map(str, two), "--out", str(tmp_path / out)]) == 1
    _one_line_error(capsys, "--out", *words)
    assert (tmp_path / "0.pt").read_bytes() == before


@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"pos_scale": 3.0}, "model config pos_scale"),
        ({"normalization": "zscore"}, "model config normalization"),
        ({"dropout": 0.2}, "model config dropout"),
        ({"frame_interval_ms": 50}, "frame_interval_ms 50"),
    ],
)
def test_average_weights_refuses_checkpoints_of_another_configuration_naming_the_field(
    two, tmp_path, capsys, change, field
):
    from tools.average_weights import main

    cfg = {k: v for k, v in change.items() if k != "frame_interval_ms"}
    model = IDENet(replace(PRESETS["small"], **cfg))
    other = _checkpoint(tmp_path / "other.pt", model=model, frame_interval_ms=change.get("frame_interval_ms", 100))
    assert main([str(two[0]), str(other), "--out", str(tmp_path / "soup.pt")]) == 1
    _one_line_error(capsys, str(other), field, "not averaged")
    assert not (tmp_path / "soup.pt").exists()


def test_average_weights_averages_checkpoints_differing_only_in_what_finalize_refits(two, tmp_path):
    from idenet_train.checkpoint import load_checkpoint
    from tools.average_weights import main

    refit = {"whether_threshold": 0.3, "when_offset": 0.5, "what_temperature": 40.0, "whether_scale": 2.0}
    other = _checkpoint(tmp_path / "other.pt", model=IDENet(replace(PRESETS["small"], **refit)))
    assert main([str(two[0]), str(other), "--out", str(tmp_path / "soup" / "best.pt")]) == 0
    assert load_checkpoint(tmp_path / "soup" / "best.pt").config.whether_threshold == 0.5  # the first's, refit later


# -- calibration_folds ------------------------------------------------------------------------------------------


def test_calibration_folds_refuses_a_non_checkpoint_before_loading_the_data(tmp_path, capsys, monkeypatch):
    import tools.calibration_folds
    from tools.calibration_folds import main

    def not_yet(*args, **kwargs):
        raise AssertionError("the data loaded before the checkpoint was checked")

    monkeypatch.setattr(tools.calibration_folds, "load_split", not_yet)
    junk = tmp_path / "junk.pt"
    junk.write_text("not a checkpoint")
    assert main(["--checkpoint", str(junk), "--data", str(tmp_path)]) == 1
    _one_line_error(capsys, str(junk), "not an IDE-Net checkpoint")
    assert main(["--checkpoint", str(tmp_path / "missing.pt"), "--data", str(tmp_path)]) == 1
    _one_line_error(capsys, "missing.pt", "no such checkpoint")


@pytest.mark.filterwarnings("ignore:overflow encountered in exp:RuntimeWarning")  # a random model's logits
def test_calibration_folds_with_one_validation_recording_fits_no_row_on_zero_others(tmp_path, capsys):
    from tools.calibration_folds import cross_fitted, fit, main

    rng = np.random.default_rng(0)
    val = (rng.normal(0, 2, 400), (rng.uniform(0, 1, 400) < 0.4).astype(np.int64))
    extra = (rng.normal(0, 2, 400), (rng.uniform(0, 1, 400) < 0.4).astype(np.int64))
    alone = np.full(400, "FT/vehicle_tracks_001")
    assert cross_fitted(val, alone, None, 200) is None  # no others to fit on
    np.testing.assert_allclose(cross_fitted(val, alone, [extra], 200), fit([extra], 200)(val[0]))  # extra alone

    cache = _cache(tmp_path / "labels", {FT: ["vehicle_tracks_001", "vehicle_tracks_002"]}, n=24)
    checkpoint = _checkpoint(tmp_path / "model.pt")
    assert (
        main(["--checkpoint", str(checkpoint), "--data", str(cache), "--isotonic-bins", "0", "--train-every", "1"]) == 0
    )
    rows = {line.split(" | ")[0][2:]: line for line in capsys.readouterr().out.splitlines()[2:]}
    assert rows["the other validation recordings"].endswith(
        "| n/a | n/a | one validation recording: no others to fit on |"
    )
    assert "n/a" not in rows["the other validation recordings + training recordings (every 1)"]


# -- wait_rates -------------------------------------------------------------------------------------------------


def test_wait_rates_prints_no_partial_table_on_a_data_error(tmp_path, capsys):
    from tools.wait_rates import main

    cache = _cache(tmp_path / "labels", {FT: ["vehicle_tracks_000"], MA: ["vehicle_tracks_002"]})  # MA: no test
    assert main(["--data", str(cache), "--split", "test"]) == 1
    _one_line_error(capsys, "no test samples for MA")  # and no table head on stdout


def test_wait_rates_labels_a_model_by_the_scenarios_it_was_trained_on(tmp_path, capsys):
    from tools.wait_rates import main, trained_label

    assert trained_label(FT, [MA, GL], [FT, MA, GL]) == "trained without it (on MA, GL)"
    assert trained_label(FT, [FT, MA], [FT, MA, GL]) == "trained with it (on FT, MA)"
    assert trained_label(FT, [FT, MA, GL], [FT, MA, GL]) == "trained on all"
    assert trained_label(FT, [], [FT]) == "trained on unrecorded scenarios"

    test = ["vehicle_tracks_000"]
    cache = _cache(tmp_path / "labels", {FT: test, MA: test, GL: test})
    saw_ft = _checkpoint(tmp_path / "ft.pt", [FT, MA])  # given for FT, but trained on it
    assert main(["--data", str(cache), "--checkpoint", f"FT={saw_ft}"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("| scenario | split |")
    model_rows = [line for line in out if "trained" in line]
    assert len(model_rows) == 1 and model_rows[0].startswith("| FT | test |")
    assert "| trained with it (on FT, MA) |" in model_rows[0]  # not "without it"
