"""``idenet analyze`` without the command line: checkpoint + label cache in, the analysis figures out.

The test split gives the distance/speed, t-SNE and test-share figures; the train split is used for its
type shares and patterns only, on a seeded subsample of pairs because running the model over every
training pair on a CPU would take longer than all the rest together.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from idenet_viz import analysis

METRICS_LOG = "metrics.jsonl"
FIGURES = {
    "distance_speed": "analysis_distance_speed.png",
    "tsne": "analysis_tsne_what_features.png",
    "types": "analysis_type_shares_patterns.png",
    "curves": "analysis_training_curves.png",
}


def find_metrics_log(checkpoint: Path, run: Path | None) -> Path | None:
    """``RUN/metrics.jsonl`` when ``--run`` is given (a log file itself also works), else the log beside the
    checkpoint (``runs/NAME/best.pt`` sits next to its ``metrics.jsonl``); None when there is none."""
    if run is not None:
        path = run if run.suffix == ".jsonl" else run / METRICS_LOG
        if not path.is_file():
            raise FileNotFoundError(f"{path}: no metrics log (pass --run with a training run folder)")
        return path
    beside = checkpoint.parent / METRICS_LOG
    return beside if beside.is_file() else None


def _every_tenth(log: Callable[[str], None]) -> Callable[[int, int], None]:
    """A progress callback that logs at every further 10 % of the pairs."""
    reported = [0]

    def report(done: int, total: int) -> None:
        tenth = 10 * done // max(1, total)
        if tenth > reported[0]:
            reported[0] = tenth
            log(f"  {done}/{total} pairs")

    return report


def model_label(checkpoint: Path, ckpt) -> str:
    """``idenet.pt (mixed, H 64)``: the file and the architecture, for figure titles."""
    cfg = ckpt.config
    return f"{checkpoint.name} ({cfg.variant}, H {cfg.hidden})"


def run_analysis(
    checkpoint: Path,
    cache: Path,
    out: Path,
    run: Path | None = None,
    max_tsne: int = 3000,
    max_train_pairs: int = 3000,
    max_test_pairs: int | None = None,
    seed: int = 0,
    log: Callable[[str], None] = print,
) -> list[Path]:
    """Write the four analysis figures to ``out`` and return their paths (``max_test_pairs`` None: every
    test pair); the training-curves figure is
    skipped (with a message) when no metrics log is found. Bad input raises ``ValueError``,
    ``FileNotFoundError`` or ``idenet_train.data_root.DataError`` with a message naming it."""
    from idenet_train.cache import load_split, resolve_cache, resolve_scenarios
    from idenet_train.checkpoint import load_checkpoint

    ckpt = load_checkpoint(checkpoint)
    cache = resolve_cache(cache)
    log_path = find_metrics_log(checkpoint, run)
    trained_on = ckpt.data.get("scenarios") or None
    cached = set(resolve_scenarios(cache, None))
    scenarios = [s for s in trained_on if s in cached] if trained_on else sorted(cached)
    if not scenarios:
        raise ValueError(f"none of the checkpoint's scenarios ({', '.join(trained_on)}) is in {cache}")
    names, label = list(ckpt.type_names), model_label(checkpoint, ckpt)
    rng = np.random.default_rng(seed)
    log(f"loading test and train samples of {len(scenarios)} scenario(s) from {cache}")
    test = load_split(cache, scenarios, "test")
    train = load_split(cache, scenarios, "train")
    if max_test_pairs is not None and len(test) > max_test_pairs:
        test = test.subset(np.sort(rng.choice(len(test), size=max_test_pairs, replace=False)))
    if len(train) > max_train_pairs:
        train = train.subset(np.sort(rng.choice(len(train), size=max_train_pairs, replace=False)))
    log(f"running the model over {len(test)} test pairs")
    test_steps = analysis.collect_steps(ckpt.model, test, names, with_features=True, progress=_every_tenth(log))
    log(f"running the model over {len(train)} train pairs (seeded subsample)")
    train_steps = analysis.collect_steps(ckpt.model, train, names, with_features=False, progress=_every_tenth(log))
    if len(test_steps.type_index) == 0:
        raise ValueError(f"{checkpoint}: the model predicts no interaction window on any test pair")
    out.mkdir(parents=True, exist_ok=True)
    title = f"{label} · test recordings ({len(test)} pairs)"
    written = [analysis.plot_distance_speed(test_steps, names, out / FIGURES["distance_speed"], title, seed)]
    log(f"wrote {written[-1]}; t-SNE of up to {max_tsne} steps (this takes a while)")
    written.append(analysis.plot_tsne(test_steps, names, out / FIGURES["tsne"], label, max_tsne, seed))
    log(f"wrote {written[-1]}")
    types_title = f"{label} · train ({len(train)} pairs) and test ({len(test)} pairs)"
    written.append(analysis.plot_type_distribution(train_steps, test_steps, names, out / FIGURES["types"], types_title))
    log(f"wrote {written[-1]}")
    if log_path is None:
        log(f"no {METRICS_LOG} beside {checkpoint}: training curves skipped (pass --run runs/NAME)")
    else:
        records = analysis.read_metrics_log(log_path)
        curves_title = f"{label} · training run {log_path.parent.name} ({len(records)} epochs)"
        written.append(analysis.plot_training_curves(records, out / FIGURES["curves"], curves_title, names))
        log(f"wrote {written[-1]}")
    return written
