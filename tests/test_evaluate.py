"""Evaluation metrics on hand-made predictions, type naming by signature, and the commands' errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from idenet_cli.main import _register, app
from typer.testing import CliRunner

from idenet_train.batching import make_batch
from idenet_train.checkpoint import load_checkpoint
from idenet_train.dataset import save_samples
from idenet_train.evaluate import (
    Predictions,
    fit_when_offset,
    longest_run,
    name_types,
    type_metrics,
    whether_when_metrics,
)
from tests.synthetic_samples import make_samples


def test_longest_run_picks_the_longest_block_above_threshold():
    assert longest_run(np.array([1, 1, 0, 1, 1, 1, 0], bool)) == (3, 5)
    assert longest_run(np.zeros(4, bool)) == (-1, -1)


def test_predict_reports_its_progress_after_every_batch_up_to_every_pair():
    from idenet_train.evaluate import evaluate, predict
    from idenet_train.model import PRESETS, IDENet

    samples = make_samples(10, seed=1, min_len=8, max_len=14)
    model = IDENet(PRESETS["small"])
    seen: list[tuple[int, int]] = []
    predict(model, samples, batch_size=4, progress=lambda done, total: seen.append((done, total)))
    assert seen == [(4, 10), (8, 10), (10, 10)]
    seen.clear()  # evaluate's passes: the plain one and the rotated one for the types
    evaluate(model, samples, batch_size=4, progress=lambda done, total: seen.append((done, total)))
    assert seen == [(4, 10), (8, 10), (10, 10)] * 2


def test_iou_of_inclusive_windows():
    from idenet_infer.results import Window, window_iou

    assert window_iou((0, 9), (5, 14)) == pytest.approx(5 / 15)
    assert window_iou((2, 3), (2, 3)) == 1.0
    assert window_iou((-1, -1), (2, 3)) == 0.0
    assert window_iou((0, 3), (5, 9)) == 0.0  # apart
    assert Window(10, 19, 1000, 1900).iou(Window(15, 24, 1500, 2400)) == pytest.approx(5 / 15)
    assert Window(-20, -11, -2000, -1100).iou(Window(-15, -6, -1500, -600)) == pytest.approx(5 / 15)  # any frame ids


def _preds(p_whether, p_when_rows, p_what_rows):
    lengths = [len(r) for r in p_when_rows]
    return Predictions(
        np.array(p_whether, np.float32),
        np.concatenate(p_when_rows).astype(np.float32),
        np.concatenate(p_what_rows).astype(np.float32),
        np.concatenate([[0], np.cumsum(lengths)]),
    )


def test_whether_and_when_accuracy_on_a_hand_made_case():
    samples = make_samples(3, seed=0, min_len=10, max_len=10)
    samples.whether[:] = [1, 0, -100]
    samples.when_start[:] = [2, -1, -1]
    samples.when_end[:] = [6, -1, -1]
    what = [np.full((10, 3), 1 / 3)] * 3
    when = [
        np.r_[np.zeros(2), np.ones(4), np.zeros(4)],  # window 2..5: IoU 4/5 = 0.8 > 0.6
        np.zeros(10),
        np.ones(10),
    ]
    m = whether_when_metrics(samples, _preds([0.9, 0.7, 0.1], when, what))
    assert m["whether_acc"] == 0.5  # the not-sure pair is not counted
    assert m["when_iou_acc"] == 1.0
    assert m["when_mean_iou"] == pytest.approx(0.8)
    m = whether_when_metrics(samples, _preds([0.9, 0.7, 0.1], when, what), whether_from_when=True)
    assert m["whether_acc"] == 1.0  # pair 1 has no predicted window


def test_when_offset_moves_the_cut_to_where_windows_score_best_on_validation():
    samples = make_samples(2, seed=0, min_len=10, max_len=10)
    samples.whether[:] = [1, 1]
    samples.when_start[:] = [2, 3]
    samples.when_end[:] = [7, 6]
    what = [np.full((10, 3), 1 / 3)] * 2
    # under-confident: inside both windows p_when is 0.3-0.4, so nothing passes 0.5
    when = [
        np.r_[np.full(2, 0.1), np.full(6, 0.35), np.full(2, 0.1)],
        np.r_[np.full(3, 0.1), np.full(4, 0.4), np.full(3, 0.1)],
    ]
    preds = _preds([0.9, 0.9], when, what)
    assert whether_when_metrics(samples, preds)["when_iou_acc"] == 0.0
    offset, acc = fit_when_offset(samples, preds)
    assert acc == 1.0
    cut = 0.3  # of the cuts 0.15..0.3 that catch both windows, the nearest to 0.5
    assert offset == pytest.approx(-np.log(cut / (1 - cut)))
    shifted = 1 / (1 + np.exp(-(np.log(preds.p_when / (1 - preds.p_when)) + offset)))
    assert (
        whether_when_metrics(samples, Predictions(preds.p_whether, shifted, preds.p_what, preds.offsets))[
            "when_iou_acc"
        ]
        == 1.0
    )
    assert fit_when_offset(samples, _preds([0.9, 0.9], [w * 2 for w in when], what), 0.4)[0] == pytest.approx(0.4)


def test_type_metrics_count_only_window_steps():
    when = [np.r_[np.ones(2), np.zeros(2)]]
    what = [np.array([[0.95, 0.03, 0.02], [0.2, 0.7, 0.1], [0, 0, 1], [0, 0, 1]])]
    preds = _preds([0.9], when, what)
    flipped = _preds([0.9], when, [what[0][:, [1, 0, 2]]])
    m = type_metrics(preds, flipped)
    assert m["window_steps"] == 2
    assert m["type_shares"] == [0.5, 0.5, 0.0]
    assert m["confident_share"] == 0.5
    assert m["rotation_agreement"] == 0.0


def test_types_are_named_by_braking_then_relative_speed_with_their_margins():
    samples = make_samples(3, seed=0, min_len=6, max_len=6)
    f = samples.features
    f[:] = 0
    # car 1 at distance d with velocity (vx, 0), car 0 at rest or moving; in pair 0 car 1 brakes at 2 m/s^2
    for i, (dist, v0, v1) in enumerate([(20.0, 0.0, 8.0), (5.0, 2.0, 2.0), (30.0, -3.0, 4.0)]):
        f[6 * i : 6 * i + 6, 1, 0] = dist
        f[6 * i : 6 * i + 6, 0, 2] = v0
        f[6 * i : 6 * i + 6, 1, 2] = v1 - (2.0 * 0.1 * np.arange(6) if i == 0 else 0.0)
    when = [np.ones(6)] * 3
    what = [np.tile(np.eye(3)[c], (6, 1)) for c in (2, 0, 1)]  # pair 0 -> type 2, pair 1 -> 0, pair 2 -> 1
    names, signature = name_types(samples, _preds([1, 1, 1], when, what))
    # type 2 (pair 0): the faster car brakes -> Noticing; of the rest, type 0 has relative speed 0 (Caution)
    # and type 1 relative speed 7 (Yielding)
    assert names == ["Caution", "Yielding", "Noticing"]
    assert signature["Noticing"]["fast_brakes"] == 1.0 and signature["Caution"]["fast_brakes"] == 0.0
    assert signature["Yielding"]["rel_speed_mps"] == pytest.approx(7.0)
    assert signature["margins"] == {"noticing_fast_brakes": 1.0, "caution_rel_speed": pytest.approx(1.0)}


def test_step_accelerations_are_central_differences_inside_each_pair():
    from idenet_train.evaluate import step_accelerations

    samples = make_samples(2, seed=0, min_len=12, max_len=12)
    samples.features[:, :, 2:4] = 0
    samples.features[:12, 0, 2] = 10 - 1.5 * 0.1 * np.arange(12)  # pair 0, car 0: -1.5 m/s^2
    samples.features[12:, 1, 3] = 3.0 + 0.1 * np.arange(12)  # pair 1, car 1: +1 m/s^2
    speed = np.linalg.norm(samples.features[:, :, 2:4], axis=-1)
    accel = step_accelerations(speed, samples.offsets)
    assert accel[:12, 0] == pytest.approx(np.full(12, -1.5), abs=1e-5)  # one-sided at both ends as inside
    assert accel[12:, 1] == pytest.approx(np.full(12, 1.0), abs=1e-5)  # the jump between pairs never enters
    assert np.abs(accel[:12, 1]).max() == 0.0


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    root = tmp_path_factory.mktemp("labels")
    for scenario, seed in (("DR_USA_Roundabout_FT", 0), ("DR_USA_Intersection_MA", 10)):
        for k, recording in enumerate(("vehicle_tracks_000", "vehicle_tracks_001", "vehicle_tracks_002")):
            n = 16 if recording.endswith("2") else 8
            save_samples(
                make_samples(n, seed=seed + k, min_len=12, max_len=24, scenario=scenario, recording=recording),
                root / scenario / f"{recording}.npz",
            )
    return root


def _cli(*args):
    _register()
    return CliRunner().invoke(app, list(args))


def test_train_then_evaluate_commands_write_checkpoint_and_json(cache, tmp_path):
    out = tmp_path / "run"
    result = _cli("train", "--data", str(cache), "--scenario", "FT", "--out", str(out), "--epochs", "1")
    assert result.exit_code == 0, result.output
    result = _cli("evaluate", str(out / "best.pt"), "--data", str(cache), "--json", str(tmp_path / "m.json"))
    assert result.exit_code == 0, result.output
    metrics = json.loads((tmp_path / "m.json").read_text())
    assert set(metrics["test"]["type_shares_named"]) == {"Noticing", "Yielding", "Caution"}
    assert 0.0 <= metrics["test"]["whether_acc"] <= 1.0
    assert metrics["when_offset"] == load_checkpoint(out / "best.pt").config.when_offset
    assert "longest run of p_when > 0.5" in result.output
    types = tmp_path / "types"
    args = ("train", "--data", str(cache), "--scenario", "FT", "--init", str(out / "best.pt"), "--types-only")
    result = _cli(*args, "--epochs", "1", "--out", str(types))
    assert result.exit_code == 0, result.output
    before, after = load_checkpoint(out / "best.pt"), load_checkpoint(types / "best.pt")
    assert after.config.whether_bias == before.config.whether_bias  # the init's calibration, untouched
    assert after.data["init"] == str(out / "best.pt")


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["train", "--data", "nowhere", "--out", "x"], "no such label cache"),
        (["train", "--data", "{cache}", "--scenario", "XX", "--out", "x"], "scenario 'XX' is not in"),
        (["train", "--data", "{cache}", "--config", "huge", "--out", "x"], "unknown config"),
        (["train", "--data", "{cache}", "--types-only", "--out", "x"], "--types-only trains on top of a model"),
        (["train", "--data", "{cache}", "--init", "missing.pt", "--out", "x"], "--init: missing.pt does not exist"),
        (["train", "--data", "{cache}", "--without", "map", "--out", "x"], "--without: unknown input 'map'"),
        (["train", "--data", "{cache}", "--without", "stop", "--init", "m.pt", "--out", "x"], "--init keeps its"),
        (["train", "--data", "{cache}", "--without", "stop", "--resume", "--out", "x"], "--resume keeps its"),
        (["train", "--data", "{cache}", "--hidden", "30", "--out", "x"], "hidden (30) must be divisible by heads"),
        (["train", "--data", "{cache}", "--hidden", "64", "--init", "m.pt", "--out", "x"], "keeps its checkpoint's"),
        (["evaluate", "missing.pt", "--data", "{cache}"], "no such checkpoint"),
        (["evaluate", "missing.pt", "--split", "dev"], "--split must be"),
    ],
)
def test_user_mistakes_give_one_line_errors(cache, args, message):
    result = _cli(*[a.format(cache=cache) for a in args])
    assert result.exit_code == 1  # bad input or option value (README, Exit codes)
    assert message in result.output
    assert "Traceback" not in result.output


@pytest.mark.parametrize(
    ("held", "advice"),
    [
        ("last.pt", "already holds a training run (last.pt): continue it with --resume, or train elsewhere"),
        ("best.pt", "holds a run stopped before its last.pt (best.pt): remove it, or train elsewhere"),
        ("metrics.jsonl", "holds a run stopped before its last.pt (metrics.jsonl): remove it, or train elsewhere"),
    ],
)
def test_train_into_a_folder_holding_a_run_is_refused_and_leaves_it_alone(cache, tmp_path, held, advice):
    out = tmp_path / "run"
    out.mkdir()
    (out / held).write_bytes(b"hours of training")
    result = _cli("train", "--data", str(cache), "--scenario", "FT", "--out", str(out), "--epochs", "1")
    assert result.exit_code == 1
    assert f"--out {out} {advice}" in result.output
    assert "Traceback" not in result.output
    assert [p.name for p in out.iterdir()] == [held] and (out / held).read_bytes() == b"hours of training"


def test_resume_and_finalize_pass_the_refusal_and_resume_keeps_the_runs_own_start(cache, tmp_path):
    out, base = tmp_path / "run", ("train", "--data", str(cache), "--scenario", "FT", "--out", str(tmp_path / "run"))
    assert _cli(*base, "--epochs", "1").exit_code == 0
    result = _cli(*base, "--epochs", "2", "--resume")
    assert result.exit_code == 0, result.output
    assert [json.loads(line)["epoch"] for line in (out / "metrics.jsonl").read_text().splitlines()] == [1, 2]
    assert _cli(*base, "--finalize").exit_code == 0
    result = _cli(*base, "--epochs", "3", "--resume", "--init", str(out / "best.pt"))
    assert result.exit_code == 1
    assert f"--resume continues the run in {out}, started from scratch, not --init {out / 'best.pt'}" in result.output
    (out / "best.pt").unlink()
    result = _cli(*base, "--epochs", "3", "--resume")
    assert result.exit_code == 1 and f"--resume: {out / 'best.pt'} does not exist" in result.output
    assert "Traceback" not in result.output


def test_resume_and_finalize_keep_the_runs_own_settings_and_refuse_others(cache, tmp_path):
    out = tmp_path / "run"
    base = ("train", "--data", str(cache), "--out", str(out))
    assert _cli(*base, "--scenario", "FT", "--epochs", "1", "--seed", "3").exit_code == 0
    for flags, message in [
        (["--scenario", "MA"], "--scenario MA: the run in the folder was trained on FT"),
        (["--seed", "4"], "--seed 4: the run in the folder was trained with 3"),
        (["--lr", "0.1"], "--lr 0.1: the run in the folder was trained with 0.003"),
        (["--config", "paper"], "--config sets a new run's preset; a resumed or finalized run keeps its own"),
    ]:
        for mode in ("--resume", "--finalize"):
            result = _cli(*base, mode, *flags)
            assert result.exit_code == 1 and message in result.output, (mode, flags, result.output)
    result = _cli(*base, "--resume", "--epochs", "2")  # no --scenario: the run's FT, not every cached one
    assert result.exit_code == 0, result.output
    ckpt = load_checkpoint(out / "last.pt")
    assert ckpt.scenarios == ["DR_USA_Roundabout_FT"] and ckpt.train_config["seed"] == 3
    assert ckpt.train_config["epochs"] == 2


def test_train_without_an_input_trains_a_model_that_does_not_read_it(cache, tmp_path):
    out = tmp_path / "no-path"
    result = _cli(
        "train", "--data", str(cache), "--scenario", "FT", "--out", str(out), "--epochs", "1", "--without", "path"
    )
    assert result.exit_code == 0, result.output
    cfg = load_checkpoint(out / "best.pt").config
    assert not cfg.path_features and not cfg.window_features  # the window reads the path: both go
    assert cfg.stop_features and cfg.relative_features  # the rest of the preset stays


def test_train_with_another_width_trains_a_model_of_that_width_with_the_same_inputs(cache, tmp_path):
    out = tmp_path / "h16"
    args = ("--scenario", "FT", "--out", str(out), "--epochs", "1", "--hidden", "16")
    result = _cli("train", "--data", str(cache), *args)
    assert result.exit_code == 0, result.output
    model = load_checkpoint(out / "best.pt").model
    assert model.cfg.hidden == 16 and model.cfg.heads == 4
    assert model.cfg.stop_features and model.cfg.path_features  # the preset's inputs stay


def test_a_dataset_root_is_refused_with_what_to_run(tmp_path):
    (tmp_path / "recorded_trackfiles").mkdir()
    result = _cli("train", "--data", str(tmp_path), "--out", "x")
    assert result.exit_code == 1
    assert "run `idenet label" in result.output


def test_the_isotonic_map_puts_every_bin_on_its_positive_rate_where_platt_cannot():
    from idenet_train.evaluate import calibration_error, fit_isotonic

    rng = np.random.default_rng(0)
    p = rng.uniform(0, 1, 20000)
    truth = np.where(p < 0.5, 0.5 * p, 0.25 + 1.5 * (p - 0.5))  # a kink no sigmoid of p follows
    samples = make_samples(len(p))
    samples.whether[:] = (rng.uniform(0, 1, len(p)) < truth).astype(samples.whether.dtype)
    knots, values = fit_isotonic(samples, p)
    assert knots[0] == 0.0 and knots[-1] == 1.0 and np.all(np.diff(values) > 0)  # strictly increasing
    mapped = np.interp(p, knots, values)
    before = calibration_error(samples.whether, p)["bins"]
    after = calibration_error(samples.whether, mapped)["bins"]
    assert max(abs(q - rate) for q, rate, _ in before) > 0.1
    assert max(abs(q - rate) for q, rate, _ in after) < 0.03


def test_the_type_temperature_is_one_for_a_soft_head_and_rises_for_a_sharp_one_without_changing_a_type():
    import torch

    from idenet_train.evaluate import fit_what_temperature
    from idenet_train.model import IDENet, ModelConfig

    torch.manual_seed(0)
    model = IDENet(ModelConfig(hidden=16, heads=2, blocks=1, pos_scale=20.0, vel_scale=5.0, types_from_kinematics=True))
    samples = make_samples(8, seed=3, min_len=30, max_len=40)
    speeds = samples.features[:, :, 2:4]
    speeds += np.random.default_rng(0).normal(0, 1.0, speeds.shape).astype(np.float32)  # jittery, as recorded
    assert fit_what_temperature(model, samples) == 1.0
    with torch.no_grad():  # 1,000 times sharper, as training to confident types makes it
        model.what_head.conv1.weight.mul_(1e3**0.5)
        model.what_head.out.weight.mul_(1e3**0.5)
    sharp = fit_what_temperature(model, samples)
    assert sharp > 1.0
    batch = make_batch(samples, np.arange(8))
    before = model.tag(batch.raw, batch.mask)["p_what"].argmax(-1)
    model.cfg.what_temperature = sharp
    assert torch.equal(model.tag(batch.raw, batch.mask)["p_what"].argmax(-1), before)


@pytest.fixture(scope="module")
def checkpoint(cache, tmp_path_factory):
    """A one-epoch checkpoint trained on the cache (the commands below need a real one)."""
    out = tmp_path_factory.mktemp("ckpt") / "run"
    result = _cli("train", "--data", str(cache), "--scenario", "FT", "--out", str(out), "--epochs", "1")
    assert result.exit_code == 0, result.output
    return out / "best.pt"


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["evaluate", "{ckpt}", "--data", "{cache}", "--json", "{tmp}"], "is a folder, not a file"),
        (["evaluate", "{ckpt}", "--data", "{cache}", "--json", "{tmp}/m.txt"], "must end in .json"),
        (["evaluate", "{ckpt}", "--data", "{cache}", "--json", "{ckpt}"], "must end in .json"),
        (["evaluate", "--baselines", "--data", "{cache}", "--results", "{tmp}/binary.md"], "not a UTF-8 text file"),
        (["evaluate", "--baselines", "--data", "{cache}", "--results", "{tmp}/no/R.md"], "does not exist"),
        (["type-check", "{ckpt}", "--data", "{cache}", "--json", "{tmp}"], "is a folder, not a file"),
        (["train", "--data", "{cache}", "--out", "{tmp}/afile", "--epochs", "1"], "is a file, not a folder"),
        (
            ["train", "--data", "{cache}", "--out", "{tmp}/r", "--epochs", "1", "--lr", "inf"],
            "must be a positive finite",
        ),
        (
            ["train", "--data", "{cache}", "--out", "{tmp}/r", "--epochs", "1", "--lr", "0"],
            "--lr 0.0: the learning rate",
        ),
        (
            ["train", "--data", "{cache}", "--out", "{tmp}/junk", "--epochs", "1", "--resume"],
            "not an IDE-Net checkpoint",
        ),
        (["experiments", "--data", "{cache}", "--out", "{tmp}/no/R.md"], "folder {tmp}/no does not exist"),
        (["experiments", "--data", "{cache}", "--out", "{tmp}/afile/R.md"], "{tmp}/afile is a file, not a folder"),
        (
            ["experiments", "--data", "{cache}", "--out", "{tmp}/Q.md"],
            "the numbers beside --out: {tmp}/Q.json: is a folder",
        ),
        (["experiments", "--data", "{cache}", "--out", "{tmp}/R.json"], "must end in .md"),
        (["experiments", "--data", "{cache}", "--out", "{tmp}/R.md", "--work", "{tmp}/afile"], "is a file, not a"),
        (["export", "{tmp}/same.onnx", "--out", "{tmp}/same.onnx"], "is the input"),
        (["label", "--data", "{tmp}/root", "--out", "{tmp}/root"], "is a dataset root"),
    ],
)
def test_an_output_that_cannot_be_written_or_names_an_input_is_refused_before_the_work(
    cache, checkpoint, tmp_path, args, message
):
    (tmp_path / "binary.md").write_bytes(b"\xff\xfe not text")
    (tmp_path / "afile").write_text("x")
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "last.pt").write_text("hi")
    (tmp_path / "Q.json").mkdir()  # where experiments would write its numbers
    (tmp_path / "same.onnx").write_bytes(checkpoint.read_bytes())
    (tmp_path / "root" / "recorded_trackfiles").mkdir(parents=True)
    before = {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()}
    result = _cli(*[a.format(cache=cache, ckpt=checkpoint, tmp=tmp_path) for a in args])
    assert result.exit_code == 1, result.output
    assert message.format(tmp=tmp_path) in result.output and "Traceback" not in result.output
    assert {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()} == before  # nothing written


@pytest.mark.parametrize(
    "args",
    [
        ["label", "--data", "{tmp}/root", "--out", "{locked}/labels"],
        ["train", "--data", "{cache}", "--out", "{locked}/run", "--epochs", "1"],
        ["analyze", "{ckpt}", "--data", "{cache}", "--out", "{locked}/figures"],
        ["experiments", "--data", "{cache}", "--out", "{tmp}/R.md", "--work", "{locked}/work"],
    ],
)
def test_an_output_folder_in_a_folder_that_cannot_be_written_is_refused_before_the_work(
    cache, checkpoint, tmp_path, monkeypatch, args
):
    import os

    locked = tmp_path / "locked"
    locked.mkdir()
    (tmp_path / "root" / "recorded_trackfiles").mkdir(parents=True)
    real = os.access  # a chmod would not do: root writes anywhere
    monkeypatch.setattr(
        os, "access", lambda path, mode: not (Path(path) == locked and mode & os.W_OK) and real(path, mode)
    )
    result = _cli(*[a.format(cache=cache, ckpt=checkpoint, tmp=tmp_path, locked=locked) for a in args])
    assert result.exit_code == 1, result.output
    assert f"folder {locked} is not writable" in result.output and "Traceback" not in result.output
    assert list(locked.iterdir()) == [] and not (tmp_path / "R.md").exists()


@pytest.mark.parametrize("damage", ["no type names", "foreign config", "other width"])
def test_a_damaged_checkpoint_is_one_error_line_naming_it(checkpoint, cache, tmp_path, damage):
    import torch

    payload = torch.load(checkpoint, weights_only=True)
    if damage == "no type names":
        del payload["type_names"]
    elif damage == "foreign config":
        payload["model_config"] = dict(payload["model_config"], bogus=1)
    else:
        payload["model_config"] = dict(payload["model_config"], hidden=64)
    bad = tmp_path / "bad.pt"
    torch.save(payload, bad)
    for args in (["evaluate", str(bad), "--data", str(cache)], ["export", str(bad), "--out", str(tmp_path / "m.onnx")]):
        result = _cli(*args)
        assert result.exit_code == 1 and f"{bad}: a damaged IDE-Net checkpoint" in result.output, result.output
        assert "Traceback" not in result.output


def test_evaluate_scores_a_cache_of_test_recordings_alone(cache, tmp_path):
    import shutil

    model = tmp_path / "run"
    assert _cli("train", "--data", str(cache), "--scenario", "FT", "--out", str(model), "--epochs", "1").exit_code == 0
    only_test = tmp_path / "test_only"
    for path in cache.glob("*/vehicle_tracks_000.npz"):  # index % 10 == 0: test
        (only_test / path.parent.name).mkdir(parents=True)
        shutil.copy(path, only_test / path.parent.name / path.name)
    result = _cli("evaluate", str(model / "best.pt"), "--data", str(only_test))
    assert result.exit_code == 0, result.output  # it was refused: no train samples
    assert "type shares over window steps (test):" in result.output
