"""Checkpoints: the weights plus everything needed to rebuild, name and describe the model.

A checkpoint is self-describing so that evaluation, export and the model card never need the training
command line: the model config (with the fitted normalisation scales), the type names in output order,
the frame interval, what data it was trained on and its metrics.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import torch

from idenet_infer.errors import IdenetError
from idenet_infer.files import atomic_write
from idenet_train.model import IDENet, ModelConfig

FORMAT_VERSION = 2  # 2: raw features gained the width (idenet_infer.pairs.FEATURES)


class CheckpointError(IdenetError):
    """A file that is not an IDE-Net checkpoint (or one that would need code to load); names the file."""


@dataclass
class Checkpoint:
    model: IDENet
    type_names: list[str]  # one per output index of the *what* head
    frame_interval_ms: int = 100
    train_config: dict = field(default_factory=dict)
    data: dict = field(default_factory=dict)  # scenarios, recordings per split, sample counts
    metrics: dict = field(default_factory=dict)  # validation/test metrics
    state: dict = field(default_factory=dict)  # optimizer/scheduler/epoch, for --resume

    @property
    def config(self) -> ModelConfig:
        return self.model.cfg

    @property
    def scenarios(self) -> list[str]:
        """The scenarios it was trained on (``data["scenarios"]``; empty where it records none)."""
        return [str(s) for s in self.data.get("scenarios") or []]

    def trained_on(self, scenarios: list[str]) -> bool:
        """Whether it was trained on exactly ``scenarios``, in any order."""
        return sorted(self.scenarios) == sorted(scenarios)

    def started_from(self, init: str | os.PathLike | None) -> bool:
        """Whether its run started from the checkpoint ``init`` (None: from scratch), as ``data["init"]``
        records it; paths compare resolved, so a relative and an absolute path name the same start."""
        recorded = self.data.get("init")
        if recorded is None or init is None:
            return recorded is None and init is None
        return Path(recorded).resolve() == Path(init).resolve()


def save_checkpoint(path: str | os.PathLike, ckpt: Checkpoint) -> None:
    """Write atomically (temp file then rename) so an interrupted run never leaves a broken checkpoint."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {
        "format_version": FORMAT_VERSION,
        "model_config": ckpt.model.cfg.to_dict(),
        "model_state": ckpt.model.state_dict(),
        "type_names": list(ckpt.type_names),
        "frame_interval_ms": ckpt.frame_interval_ms,
        "train_config": ckpt.train_config,
        "data": ckpt.data,
        "metrics": ckpt.metrics,
        "state": ckpt.state,
    }
    with atomic_write(path) as fh:
        torch.save(payload, fh)


def load_checkpoint(path: str | os.PathLike) -> Checkpoint:
    """Rebuild the model (in eval mode) and its description; raises ``ValueError`` for a non-checkpoint."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint")
    try:  # weights_only: plain containers and tensors only, so a crafted pickle cannot run code
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # torch raises many types for a foreign file (UnpicklingError for a crafted one)
        raise CheckpointError(f"{path}: not an IDE-Net checkpoint ({type(err).__name__})") from None
    if not isinstance(payload, dict) or "format_version" not in payload:
        raise CheckpointError(f"{path}: not an IDE-Net checkpoint (format version {FORMAT_VERSION} expected)")
    if payload["format_version"] != FORMAT_VERSION:
        found = payload["format_version"]
        newer = isinstance(found, int) and found > FORMAT_VERSION
        raise CheckpointError(
            f"{path}: an IDE-Net checkpoint of format version {found!r}, this idenet reads {FORMAT_VERSION}"
            + (" (a newer idenet wrote it)" if newer else "")
        )
    try:  # the right version with the wrong contents: a missing key, a foreign config, mismatched weights
        model = IDENet(ModelConfig(**payload["model_config"]))
        model.load_state_dict(payload["model_state"])
        model.eval()
        if len(payload["type_names"]) != model.cfg.n_types:  # each name labels one of the what head's outputs
            raise ValueError(f"{len(payload['type_names'])} type names for {model.cfg.n_types} types")
        return Checkpoint(
            model=model,
            type_names=payload["type_names"],
            frame_interval_ms=payload["frame_interval_ms"],
            train_config=payload["train_config"],
            data=payload["data"],
            metrics=payload["metrics"],
            state=payload["state"],
        )
    except (KeyError, TypeError, ValueError, RuntimeError) as err:
        reason = str(err).strip().splitlines()[0][:200] if str(err).strip() else type(err).__name__
        raise CheckpointError(f"{path}: a damaged IDE-Net checkpoint ({type(err).__name__}: {reason})") from None
