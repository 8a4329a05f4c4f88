"""Training on a tiny synthetic set: the loss falls, runs are reproducible, checkpoints round-trip, resume."""

from __future__ import annotations

import copy
import json
from dataclasses import replace

import numpy as np
import pytest
import torch

from idenet_train.batching import bucketed_batches, crop_start, make_batch
from idenet_train.checkpoint import load_checkpoint
from idenet_train.evaluate import fit_when_offset, predict
from idenet_train.model import PRESETS, ModelConfig, extra_inputs
from idenet_train.train import TrainConfig, fit_normalization, lr_factor, preset, train
from tests.synthetic_samples import make_samples

TINY = TrainConfig(model=ModelConfig(hidden=16, heads=2, blocks=1), epochs=2, batch_size=8, lr=5e-3, max_len=30)


@pytest.fixture(scope="module")
def data():
    return make_samples(24, seed=0), make_samples(8, seed=1, recording="vehicle_tracks_001")


@pytest.fixture(scope="module")
def two_epochs(data, tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    return out, train(*data, TINY, out, progress=False)


def test_two_epochs_lower_the_training_loss(two_epochs):
    _, result = two_epochs
    first, second = (h["train"]["loss"] for h in result.history)
    assert second < first


def test_run_folder_has_log_best_and_last_checkpoints(two_epochs):
    out, result = two_epochs
    lines = (out / "metrics.jsonl").read_text().splitlines()
    assert len(lines) == 2
    assert (out / "last.pt").is_file()
    assert sorted(result.best.type_names) == ["Caution", "Noticing", "Yielding"]


def test_best_checkpoint_carries_the_when_offset_fitted_on_validation(two_epochs, data):
    _, result = two_epochs
    val = data[1]
    offset, acc = fit_when_offset(val, predict(result.best.model, val), result.best.config.when_offset)
    assert offset == pytest.approx(result.best.config.when_offset)  # already at the best cut: refitting keeps it
    assert result.best.metrics["val"]["when_iou_acc"] == pytest.approx(acc)
    assert acc >= result.best.metrics["val_before_offset"]["when_iou_acc"]


def test_checkpoint_round_trip_gives_identical_outputs(two_epochs, data):
    out, result = two_epochs
    loaded = load_checkpoint(out / "best.pt")
    assert loaded.type_names == result.best.type_names
    assert loaded.config == result.best.config
    batch = make_batch(data[1], np.arange(4))
    a, b = result.best.model.tag(batch.raw, batch.mask), loaded.model.tag(batch.raw, batch.mask)
    assert torch.equal(a["p_what"], b["p_what"])
    assert loaded.train_config["epochs"] == 2


def test_the_small_presets_inputs_train_and_round_trip(data, tmp_path):
    cfg = replace(TINY, model=replace(TINY.model, **extra_inputs(PRESETS["small"])))
    result = train(*data, cfg, tmp_path, progress=False)
    first, second = (h["train"]["loss"] for h in result.history)
    assert second < first
    loaded = load_checkpoint(tmp_path / "best.pt")
    assert extra_inputs(loaded.config) == extra_inputs(PRESETS["small"])
    assert loaded.config.input_size == result.best.config.input_size
    batch = make_batch(data[1], np.arange(4))
    a, b = result.best.model.tag(batch.raw, batch.mask), loaded.model.tag(batch.raw, batch.mask)
    assert torch.equal(a["p_when"], b["p_when"])


def test_same_seed_gives_the_same_weights(data, tmp_path, two_epochs):
    _, first = two_epochs
    again = train(*data, TINY, tmp_path, progress=False)
    for (name, p), q in zip(first.best.model.state_dict().items(), again.best.model.state_dict().values(), strict=True):
        assert torch.equal(p, q), name


def test_resume_after_an_interruption_reaches_the_same_weights(data, tmp_path, two_epochs, monkeypatch):
    import idenet_train.train as train_module

    real_evaluate, calls = train_module.evaluate, []

    def interrupt_in_epoch_two(*args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real_evaluate(*args, **kwargs)

    monkeypatch.setattr(train_module, "evaluate", interrupt_in_epoch_two)
    with pytest.raises(KeyboardInterrupt):
        train(*data, TINY, tmp_path, progress=False)
    monkeypatch.setattr(train_module, "evaluate", real_evaluate)
    resumed = train(*data, TINY, tmp_path, resume=True, progress=False)
    assert [h["epoch"] for h in resumed.history] == [1, 2]
    full = load_checkpoint(two_epochs[0] / "last.pt").model.state_dict()
    after = load_checkpoint(tmp_path / "last.pt").model.state_dict()
    assert all(torch.equal(full[k], after[k]) for k in full)


def test_a_run_stopped_after_its_log_line_logs_each_epoch_once_when_resumed(data, tmp_path, monkeypatch):
    import idenet_train.train as train_module

    real_save, saves = train_module.save_checkpoint, []

    def stop_before_last_of_epoch_two(path, ckpt):
        saves.append(path.name)
        if saves.count("last.pt") == 2:  # epoch 2's log line is written, its last.pt is not
            raise KeyboardInterrupt
        real_save(path, ckpt)

    monkeypatch.setattr(train_module, "save_checkpoint", stop_before_last_of_epoch_two)
    with pytest.raises(KeyboardInterrupt):
        train(*data, TINY, tmp_path, progress=False)
    log = tmp_path / "metrics.jsonl"
    assert [json.loads(line)["epoch"] for line in log.read_text().splitlines()] == [1, 2]
    monkeypatch.setattr(train_module, "save_checkpoint", real_save)
    train(*data, TINY, tmp_path, resume=True, progress=False)  # epoch 2 again, from epoch 1's last.pt
    assert [json.loads(line)["epoch"] for line in log.read_text().splitlines()] == [1, 2]
    assert not list(tmp_path.glob(".*.tmp"))


def test_resume_keeps_the_scales_fitted_when_the_run_started(data, tmp_path):
    one_epoch = TrainConfig(**{**TINY.__dict__, "epochs": 1})
    first = train(*data, one_epoch, tmp_path, progress=False).best.config
    other_train_set = make_samples(24, seed=7)
    resumed = train(other_train_set, data[1], TINY, tmp_path, resume=True, progress=False).best.config
    assert fit_normalization(other_train_set, TINY.model).pos_scale != pytest.approx(first.pos_scale)
    assert (resumed.pos_scale, resumed.vel_scale) == (first.pos_scale, first.vel_scale)


def test_scales_are_fitted_after_coordinate_invariance(data):
    cfg = fit_normalization(data[0], ModelConfig())
    pos = data[0].features[:, :, :2]
    assert cfg.pos_scale < np.sqrt((pos.reshape(-1, 2) ** 2).sum(1).mean() / 2) / 10  # far smaller than raw
    vel = data[0].features[:, :, 2:4].reshape(-1, 2)
    assert cfg.vel_scale == pytest.approx(np.sqrt((vel**2).sum(1).mean() / 2), rel=1e-5)


def test_crop_keeps_the_labelled_window_inside():
    rng = np.random.default_rng(0)
    for _ in range(50):
        s = crop_start(200, 50, 120, 140, rng)
        assert s <= 120 and s + 50 > 140
    assert crop_start(30, 50, 5, 9, rng) == 0


def test_cropped_batch_shifts_the_window(data):
    batch = make_batch(data[0], np.array([0, 2]), max_len=10, rng=np.random.default_rng(0))
    assert batch.raw.shape[1] == 10
    for b, i in enumerate([0, 2]):
        assert batch.when_start[b].item() == data[0].when_start[i] - batch.start[b]


def test_bucketed_batches_cover_every_sample_once():
    lengths = np.random.default_rng(0).integers(5, 100, 100)
    batches = bucketed_batches(lengths, 8, np.random.default_rng(1))
    assert sorted(np.concatenate(batches).tolist()) == list(range(100))


def test_learning_rate_warms_up_then_decays_to_zero():
    assert lr_factor(0, 100, 0.1) == pytest.approx(0.1)
    assert lr_factor(9, 100, 0.1) == pytest.approx(1.0)
    assert lr_factor(99, 100, 0.1) < 0.01


def test_paper_preset_matches_the_appendix():
    cfg = preset("paper")
    assert (cfg.model.hidden, cfg.model.heads, cfg.model.blocks, cfg.lr, cfg.epochs) == (384, 16, 2, 3e-6, 250)
    assert (cfg.weight_decay, cfg.model.dropout, cfg.warmup_ratio, cfg.clip) == (1e-7, 0.01, 0.01, 10.0)


def test_unknown_preset_is_rejected():
    with pytest.raises(ValueError, match="unknown config"):
        preset("huge")


def test_fine_tuning_starts_from_the_weights_and_refits_the_calibration(data, two_epochs, tmp_path):
    _, result = two_epochs
    start = copy.deepcopy(result.best.model)
    start.cfg.whether_bias, start.cfg.when_offset = -3.0, 2.0  # as a finalized model carries them
    start.cfg.whether_knots, start.cfg.whether_values, start.cfg.what_temperature = [0.0, 1.0], [0.1, 0.9], 70.0
    one = replace(TINY, epochs=1, lr=1e-9)  # no step of note: the weights stay the start's
    tuned = train(*data, one, tmp_path, init=start, progress=False).best
    assert tuned.config.pos_scale == start.cfg.pos_scale
    before, after = start.state_dict(), tuned.model.state_dict()
    assert max((before[k] - after[k]).abs().max().item() for k in before) < 1e-5
    assert tuned.config.when_offset != 2.0 and tuned.config.whether_bias == 0.0  # refitted from the raw heads
    assert tuned.config.whether_knots == [] and tuned.config.what_temperature == 1.0  # nothing fitted kept


def test_types_only_trains_a_fresh_kinematic_what_head_and_leaves_whether_and_when_as_they_were(data, tmp_path):
    base = replace(TINY, model=replace(TINY.model, **extra_inputs(PRESETS["small"])))
    start = train(*data, base, tmp_path / "base", progress=False).best.model
    start.cfg.what_temperature = 70.0  # as fitted to a sharp what head; the fresh head gets its own
    cfg = replace(base, epochs=1, types_only=True, model=replace(base.model, types_from_kinematics=True))
    result = train(*data, cfg, tmp_path / "types", init=start, progress=False).best
    model = result.model
    assert model.cfg.types_from_kinematics and model.cfg.when_offset == start.cfg.when_offset
    assert model.cfg.what_temperature == 1.0  # fitted to the fresh head: no float32 rounding to hide
    batch = make_batch(data[1], np.arange(6))
    a, b = start.tag(batch.raw, batch.mask), model.tag(batch.raw, batch.mask)
    assert torch.equal(a["p_whether"], b["p_whether"]) and torch.equal(a["p_when"], b["p_when"])
    assert not torch.allclose(a["p_what"], b["p_what"])
    assert sorted(result.type_names) == ["Caution", "Noticing", "Yielding"]
    with pytest.raises(ValueError, match="pass init"):
        train(*data, cfg, tmp_path / "none", progress=False)
