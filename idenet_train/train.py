"""Multi-task training of IDE-Net: AdamW, linear warm-up then cosine decay, gradient clip, seeded.

Every batch is rotated by a fresh random angle per pair (orientation invariance) and mirrored with
probability one half (handedness), and, for the invariance loss on the types, rotated and mirrored a
second time; the preprocessing scales are fitted on the training split and stored in the model config.

The training split holds every co-present pair. Each epoch draws every positive and not-sure pair plus
``negatives_per_positive`` times as many negatives, half of them *hard* (the two cars come within
``hard_distance_m`` of each other), so the network meets the near misses users' recordings are full of;
the resulting prior is corrected afterwards by calibration on every validation pair.

The run directory holds ``metrics.jsonl`` (one line per epoch, rewritten whole and atomically after each
epoch, so a run stopped at any moment leaves whole lines, each epoch once), ``best.pt`` (best validation
every-pair F1 + when IoU@0.6 accuracy, type names set, the when head's offset and the whether calibration
fitted on validation) and ``last.pt`` (for ``resume``).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
import torch

from idenet_infer.files import atomic_write
from idenet_train.batching import bucketed_batches, lengths_of, make_batch
from idenet_train.checkpoint import Checkpoint, load_checkpoint, save_checkpoint
from idenet_train.dataset import balanced_index
from idenet_train.evaluate import (
    calibrated_whether,
    evaluate,
    fit_what_temperature,
    fit_when_offset,
    fit_whether_calibration,
    fit_whether_threshold,
    name_types,
    predict,
)
from idenet_train.labels import NOT_SURE
from idenet_train.losses import LossWeights, total_loss
from idenet_train.model import PRESETS, IDENet, ModelConfig

#: The small preset's loss weights. With the paper's uncertainty weight (0.007, 33x below the prior's)
#: the uniform type output is a stationary point that a few CPU epochs do not leave (the paper trains 250);
#: with uncertainty = prior the two terms are exactly minus the mutual information between step and type.
#: The rotation weight then has to exceed the gain of a confident but orientation-dependent type (kinematic
#: types are invariant by construction and skip it). The trajectory loss of normalised positions is about
#: 1e-4: at weight 1 its gradient still moves the what head, and stays far below the when loss's on p_when.
SMALL_WEIGHTS = LossWeights(traj=1.0, uncertainty=0.233, rotation=1.0)
#: What a run folder holds: ``idenet train`` refuses to start a new run over them (``--resume`` continues it).
RUN_FILES = ("best.pt", "last.pt", "metrics.jsonl")


@dataclass
class TrainConfig:
    """Optimisation and data handling; the architecture is ``model``."""

    model: ModelConfig = field(default_factory=lambda: replace(PRESETS["small"]))
    weights: LossWeights = field(default_factory=lambda: replace(SMALL_WEIGHTS))
    epochs: int = 12
    batch_size: int = 64
    lr: float = 3e-3
    warmup_ratio: float = 0.03
    weight_decay: float = 1e-4
    clip: float = 10.0
    seed: int = 0
    max_len: int | None = 100  # training crop in steps (containing the labelled window); None = whole pairs
    random_rotation: bool = True  # orientation invariance (off only for the ablation)
    mirror: bool = False  # also reflect half of the pairs (y to -y): invariance to handedness
    # Negatives per positive drawn afresh each epoch from the training pairs (None: every pair every epoch) ...
    negatives_per_positive: float | None = None
    # ... of which this share are hard: the cars come within hard_distance_m of each other.
    hard_share: float = 0.5
    hard_distance_m: float = 15.0
    # Train only the what-types and the trajectory predictor on top of ``init``'s frozen interaction encoder
    # and whether/when heads (whose figures, calibration and threshold then stay exactly the init's); the
    # what head is the preset's kind. There is nothing to select on: the last epoch is the run's result.
    types_only: bool = False
    threads: int = 1  # intra-op threads: on the shared 2-core box, 2 threads ran 10x slower under contention

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> TrainConfig:
        d = dict(d)
        return cls(model=ModelConfig(**d.pop("model")), weights=LossWeights(**d.pop("weights")), **d)


TRAIN_PRESETS: dict[str, Callable[[], TrainConfig]] = {
    "small": lambda: TrainConfig(mirror=True, negatives_per_positive=1.5, max_len=320, epochs=10),
    # The paper's hyper-parameter appendix (meant for a GPU; runs on CPU, slowly).
    "paper": lambda: TrainConfig(
        model=replace(PRESETS["paper"]),
        weights=LossWeights(),
        epochs=250,
        lr=3e-6,
        warmup_ratio=0.01,
        weight_decay=1e-7,
        max_len=None,
    ),
}


def preset(name: str) -> TrainConfig:
    if name not in TRAIN_PRESETS:
        raise ValueError(f"unknown config {name!r}; choose one of {', '.join(TRAIN_PRESETS)}")
    return TRAIN_PRESETS[name]()


def fit_normalization(samples, cfg: ModelConfig) -> ModelConfig:
    """Scales of the preprocessing fitted on ``samples`` (whole training pairs), as the paper's appendix.

    pos_scale = sqrt(E[(x^2 + y^2) / 2]) after coordinate invariance (the variance of either coordinate
    after a uniform random rotation); vel_scale likewise for velocities. For the zscore ablation the
    per-axis mean and std of the positions are stored instead.
    """
    lengths = lengths_of(samples)
    pos = samples.features[:, :, 0:2].astype(np.float64)  # [S,2,2]
    if cfg.coordinate_invariance:
        origin = samples.features[samples.offsets[:-1], :, 0:2].mean(axis=1)  # [N,2]
        pos = pos - np.repeat(origin, lengths, axis=0)[:, None, :]
    vel = samples.features[:, :, 2:4].astype(np.float64)
    flat = pos.reshape(-1, 2)
    return replace(
        cfg,
        pos_scale=float(np.sqrt((flat**2).sum(axis=1).mean() / 2)),
        vel_scale=float(np.sqrt((vel.reshape(-1, 2) ** 2).sum(axis=1).mean() / 2)),
        pos_mean=flat.mean(axis=0).tolist(),
        pos_std=flat.std(axis=0).tolist(),
    )


def lr_factor(step: int, total: int, warmup_ratio: float) -> float:
    """Linear warm-up over the first ``warmup_ratio`` of the steps, then cosine decay to zero."""
    warmup = max(1, round(total * warmup_ratio))
    if step < warmup:
        return (step + 1) / warmup
    return 0.5 * (1 + math.cos(math.pi * (step - warmup) / max(1, total - warmup)))


def validation_score(metrics: dict) -> float:
    """The model-selection criterion: every-pair F1 + when IoU@0.6 accuracy over every positive where the
    validation set has every pair, else whether acc + when IoU@0.6 acc (a missing metric counts 0)."""
    every = metrics.get("every_pair") or {}
    if every.get("f1") is not None:
        return every["f1"] + (every.get("when_iou_acc") or 0.0)
    return (metrics.get("whether_acc") or 0.0) + (metrics.get("when_iou_acc") or 0.0)


def min_distances(samples) -> np.ndarray:
    """Per pair, the closest the two cars come (m)."""
    gap = np.linalg.norm(samples.features[:, 0, 0:2] - samples.features[:, 1, 0:2], axis=-1)
    return np.minimum.reduceat(gap, samples.offsets[:-1]) if len(gap) else np.zeros(0)


def epoch_pairs(samples, cfg: TrainConfig, rng: np.random.Generator, distances: np.ndarray) -> np.ndarray:
    """The pairs of one epoch: every positive and not-sure pair, and ``negatives_per_positive`` times as many
    negatives (all of them where there are fewer), ``hard_share`` of them hard (see the module docstring)."""
    if cfg.negatives_per_positive is None:
        return np.arange(len(samples))
    keep = np.flatnonzero(samples.whether != 0)
    negatives = np.flatnonzero(samples.whether == 0)
    wanted = min(len(negatives), round(cfg.negatives_per_positive * int((samples.whether == 1).sum())))
    hard = negatives[distances[negatives] <= cfg.hard_distance_m]
    n_hard = min(len(hard), round(wanted * cfg.hard_share))
    chosen = rng.choice(hard, size=n_hard, replace=False)
    rest = np.setdiff1d(negatives, chosen, assume_unique=True)
    chosen = np.concatenate([chosen, rng.choice(rest, size=min(len(rest), wanted - n_hard), replace=False)])
    return np.sort(np.concatenate([keep, chosen]))


def naming_pairs(samples, seed: int = 0, limit: int = 6000):
    """The training pairs the types are named on: the paper's balanced subset, at most ``limit`` pairs
    (seeded); every positive pair's window steps are what the signatures average over."""
    index = balanced_index(samples, seed)
    if len(index) > limit:
        index = np.sort(np.random.default_rng(seed).choice(index, size=limit, replace=False))
    return samples.subset(index)


def train_step(model: IDENet, batch, cfg: TrainConfig, rng: np.random.Generator) -> tuple[torch.Tensor, dict]:
    """Losses of one batch under two random rotations (and mirror images); the second only feeds the
    invariance loss of the types."""
    B = len(batch.index)
    angle = angle2 = mirror = mirror2 = None
    if cfg.random_rotation:
        angle = torch.from_numpy(rng.uniform(0, 2 * np.pi, B).astype(np.float32))
        angle2 = torch.from_numpy(rng.uniform(0, 2 * np.pi, B).astype(np.float32))
    if cfg.mirror:
        mirror = torch.from_numpy((rng.random(B) < 0.5).astype(np.float32))
        mirror2 = torch.from_numpy((rng.random(B) < 0.5).astype(np.float32))
    args = (batch.raw, batch.mask, angle, mirror)
    out = model(*args) if cfg.weights.traj else model.tag(*args)
    # kinematic types are invariant by construction: no second pass to compare them with
    invariance = cfg.weights.rotation and (cfg.random_rotation or cfg.mirror) and not cfg.model.types_from_kinematics
    rotated = model.tag(batch.raw, batch.mask, angle2, mirror2) if invariance else None
    return total_loss(out, rotated, batch.loss_inputs(), cfg.weights)


@dataclass
class TrainResult:
    best: Checkpoint
    best_epoch: int
    history: list[dict]
    seconds: float


def train(
    train_set,
    val_set,
    cfg: TrainConfig,
    out_dir: str | Path,
    resume: bool = False,
    data_info: dict | None = None,
    progress: bool = True,
    init: IDENet | None = None,
    whether_from_when: bool = False,
    full_eval: bool = True,
) -> TrainResult:
    """Train on ``train_set``, select on ``val_set``; ``init`` starts from given weights (fine-tuning).

    ``whether_from_when`` judges the pair decision by the when head (when-only ablation); without
    ``full_eval`` validation skips the type metrics and the types are not named (experiment grids).
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    last_path = out_dir / "last.pt"
    last = load_checkpoint(last_path) if resume and last_path.is_file() else None
    if last is not None:  # its config keeps the scales fitted when the run started
        model = last.model
        if cfg.types_only:
            freeze_for_types(model)
    elif init is not None and cfg.types_only:
        model = types_on_top(init, cfg.model)
    elif init is not None:  # trained afresh from the raw heads: what was fitted after training starts over
        model = IDENet(init.cfg.unfitted())
        model.load_state_dict(init.state_dict())
    elif cfg.types_only:
        raise ValueError("types_only trains on top of a model: pass init")
    else:
        model = IDENet(fit_normalization(train_set, cfg.model))
    cfg = replace(cfg, model=model.cfg)
    if cfg.types_only:  # the frozen heads have nothing to learn
        cfg = replace(cfg, weights=replace(cfg.weights, whether=0.0, when=0.0))
    trained = [p for p in model.parameters() if p.requires_grad]
    optimizer = torch.optim.AdamW(trained, lr=cfg.lr, weight_decay=cfg.weight_decay)
    lengths = lengths_of(train_set)
    distances = min_distances(train_set)
    per_epoch = len(epoch_pairs(train_set, cfg, np.random.default_rng(0), distances))
    steps_per_epoch = math.ceil(per_epoch / cfg.batch_size)
    total = steps_per_epoch * cfg.epochs
    scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, lambda s: lr_factor(s, total, cfg.warmup_ratio))
    history: list[dict] = []
    start_epoch, best_score, best_epoch, elapsed = 0, -1.0, 0, 0.0
    log_path = out_dir / "metrics.jsonl"
    if last is not None:
        state = last.state
        optimizer.load_state_dict(state["optimizer"])
        scheduler.load_state_dict(state["scheduler"])
        rng.bit_generator.state = state["numpy_rng"]
        torch.set_rng_state(state["torch_rng"])
        start_epoch, best_score, best_epoch = state["epoch"], state["best_score"], state["best_epoch"]
        elapsed, history = state["seconds"], state["history"]
    data = data_info or {}
    t0 = time.perf_counter() - elapsed
    for epoch in range(start_epoch, cfg.epochs):
        model.train()
        sums: dict[str, float] = {}
        chosen = epoch_pairs(train_set, cfg, rng, distances)
        batches = [chosen[b] for b in bucketed_batches(lengths[chosen], cfg.batch_size, rng)]
        with _Progress(progress, f"epoch {epoch + 1}/{cfg.epochs}", len(batches)) as bar:
            for n, index in enumerate(batches, 1):
                batch = make_batch(train_set, index, cfg.max_len, rng)
                loss, terms = train_step(model, batch, cfg, rng)
                optimizer.zero_grad(set_to_none=True)
                loss.backward()
                torch.nn.utils.clip_grad_norm_(trained, cfg.clip)
                optimizer.step()
                scheduler.step()
                for name, value in {"loss": float(loss.detach()), **terms}.items():
                    sums[name] = sums.get(name, 0.0) + value
                bar.advance(" ".join(f"{k} {v / n:.3f}" for k, v in sums.items()))
        # types only at the end: selection reads whether and when, and the types' second pass doubles the cost
        val = (
            {}
            if cfg.types_only
            else evaluate(model, val_set, seed=cfg.seed, whether_from_when=whether_from_when, types=False)
        )
        record = {
            "epoch": epoch + 1,
            "seconds": round(time.perf_counter() - t0, 1),
            "lr": scheduler.get_last_lr()[0],
            "train": {k: v / len(batches) for k, v in sums.items()},
            "val": val,
        }
        history.append(record)
        with atomic_write(log_path, "w") as f:  # the whole history: no torn line, no epoch twice on resume
            f.writelines(json.dumps(r) + "\n" for r in history)
        if cfg.types_only or validation_score(val) > best_score:
            best_score, best_epoch = validation_score(val), epoch + 1
            save_checkpoint(out_dir / "best.pt", _checkpoint(model, cfg, data, {"val": val, "epoch": epoch + 1}))
        state = {
            "epoch": epoch + 1,
            "optimizer": optimizer.state_dict(),
            "scheduler": scheduler.state_dict(),
            "numpy_rng": rng.bit_generator.state,
            "torch_rng": torch.get_rng_state(),
            "best_score": best_score,
            "best_epoch": best_epoch,
            "seconds": time.perf_counter() - t0,
            "history": history,
        }
        save_checkpoint(out_dir / "last.pt", _checkpoint(model, cfg, data, {"val": val}, state))
    best = finalize(
        load_checkpoint(out_dir / "best.pt"),
        train_set,
        val_set,
        cfg,
        whether_from_when=whether_from_when,
        full_eval=full_eval,
    )
    best.metrics["best_epoch"] = best_epoch
    best.metrics["train_seconds"] = round(time.perf_counter() - t0, 1)
    save_checkpoint(out_dir / "best.pt", best)
    return TrainResult(best, best_epoch, history, time.perf_counter() - t0)


def data_info(cache: Path, scenarios: list[str], train_set, val_set) -> dict:
    """What a checkpoint records about its data (``train(..., data_info=)``): the cache, scenarios,
    recordings per split and sample counts, so that a run says what it was trained and selected on."""
    return {
        "cache": str(cache),
        "scenarios": scenarios,
        "split_rule": "recording index % 10: 0 test, 1 val, else train (idenet_train.splits)",
        "train_recordings": sorted({f"{s}/{r}" for s, r in zip(train_set.scenario, train_set.recording, strict=True)}),
        "val_recordings": sorted({f"{s}/{r}" for s, r in zip(val_set.scenario, val_set.recording, strict=True)}),
        "n_train": len(train_set),
        "n_val": len(val_set),
        "n_train_labelled": int(np.sum(train_set.whether != NOT_SURE)),
    }


def finalize(
    best: Checkpoint,
    train_set,
    val_set,
    cfg: TrainConfig,
    *,
    whether_from_when: bool = False,
    full_eval: bool = True,
) -> Checkpoint:
    """What follows the last epoch, on the selected checkpoint: the when offset and the whether calibration
    fitted on validation, the validation metrics again, and the type names from training pairs.

    Also run on its own (``idenet train --finalize RUN``) to finish a run stopped after any epoch."""
    fitted: dict = {}
    if not cfg.types_only:  # a types-only run keeps its init's fitted when offset and calibration
        val_preds = predict(best.model, val_set)
        fitted["when_offset"], _ = fit_when_offset(val_set, val_preds, best.config.when_offset)
        if cfg.negatives_per_positive is not None:  # trained off the true base rate: calibrate and pick the cut
            calibration = fit_whether_calibration(val_set, val_preds.whether_logit)
            p = calibrated_whether(val_preds.whether_logit, calibration)
            fitted |= calibration | {"whether_threshold": fit_whether_threshold(val_set, p)}
    positives = np.flatnonzero(val_set.whether == 1)  # every run has a what head whose temperature to fit
    if len(positives) > 600:
        positives = np.sort(np.random.default_rng(cfg.seed).choice(positives, 600, replace=False))
    fitted["what_temperature"] = fit_what_temperature(best.model, val_set.subset(positives))
    best.model.cfg = replace(best.config, **fitted)
    best.metrics["val_before_offset"] = best.metrics["val"]
    best.metrics["val"] = evaluate(
        best.model, val_set, seed=cfg.seed, whether_from_when=whether_from_when, types=full_eval
    )
    if full_eval:
        naming = naming_pairs(train_set, cfg.seed)
        best.type_names, best.metrics["type_signature_train"] = name_types(naming, predict(best.model, naming))
    return best


def finalized(ckpt: Checkpoint) -> bool:
    """Whether :func:`finalize` has run on ``ckpt``: a run writes ``best.pt`` at every improving epoch,
    before the when offset, calibration and type names are fitted, so a stopped run's best is not one."""
    return "val_before_offset" in ckpt.metrics


#: What a types-only run leaves as it found it: the interaction encoder and the whether and when heads.
FROZEN_FOR_TYPES = ("interaction.", "whether_head.", "when_head.")


def types_on_top(init: IDENet, preset_model: ModelConfig) -> IDENet:
    """``init`` with a fresh what head of ``preset_model``'s kind, everything but the what head, the causal
    encoder and the predictor frozen (:data:`FROZEN_FOR_TYPES`)."""
    kinds = {flag: getattr(preset_model, flag) for flag in ("types_from_motion", "types_from_kinematics")}
    model = IDENet(replace(init.cfg, **kinds, what_temperature=1.0))  # the fresh head's temperature is fitted anew
    kept = {k: v for k, v in init.state_dict().items() if not k.startswith("what_head.")}
    missing, unexpected = model.load_state_dict(kept, strict=False)
    if unexpected or any(not k.startswith("what_head.") for k in missing):
        raise ValueError(f"init does not fit the preset's model: missing {missing}, unexpected {unexpected}")
    return freeze_for_types(model)


def freeze_for_types(model: IDENet) -> IDENet:
    """Stop the gradients of the parts named in :data:`FROZEN_FOR_TYPES`."""
    for name, param in model.named_parameters():
        param.requires_grad_(not name.startswith(FROZEN_FOR_TYPES))
    return model


def _checkpoint(model: IDENet, cfg: TrainConfig, data: dict, metrics: dict, state: dict | None = None) -> Checkpoint:
    names = [f"type_{c}" for c in range(model.cfg.n_types)]  # named from the signature after training
    return Checkpoint(model, names, train_config=cfg.to_dict(), data=data, metrics=metrics, state=state or {})


class _Progress:
    """A rich progress bar with the running mean losses, or nothing (tests, experiments)."""

    def __init__(self, enabled: bool, title: str, total: int) -> None:
        self.enabled, self.title, self.total = enabled, title, total

    def __enter__(self) -> _Progress:
        if self.enabled:
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

            self.bar = Progress(
                TextColumn("{task.description}"),
                BarColumn(),
                MofNCompleteColumn(),
                TimeRemainingColumn(),
                TextColumn("{task.fields[losses]}"),
                transient=False,
            )
            self.bar.__enter__()
            self.task = self.bar.add_task(self.title, total=self.total, losses="")
        return self

    def advance(self, losses: str) -> None:
        if self.enabled:
            self.bar.update(self.task, advance=1, losses=losses)

    def __exit__(self, *exc) -> None:
        if self.enabled:
            self.bar.__exit__(*exc)
