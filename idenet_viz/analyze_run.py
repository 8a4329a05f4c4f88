"""``idenet analyze`` without the command line: checkpoint + label cache in, the analysis figures out.

The test split gives the distance/speed and t-SNE figures; both splits give the type shares, patterns,
the per-type motion and the order of the types (:mod:`idenet_train.type_analysis`), the train split on a
seeded subsample of pairs because running the model over every training pair on a CPU would take longer
than all the rest together. The numbers behind the figures and the paper's claims checked one by one are
written to ``type_analysis.json`` beside them.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np

from idenet_infer.files import atomic_write
from idenet_infer.layout import short_name
from idenet_viz import analysis

METRICS_LOG = "metrics.jsonl"
REPORT = "type_analysis.json"
REPORT_MD = "type_analysis.md"
#: t-SNE embeds ``--max-tsne`` steps drawn from the windows of pairs holding this many times as many, so that
#: the points come from many pairs rather than a few whole windows (which t-SNE draws as strands).
TSNE_POOL = 10
#: Rows of the per-type table: (label, profile key, statistic or None for a share, format).
PROFILE_ROWS = (
    ("share of window steps", "step_share", None, "{:.3f}"),
    ("share of interacting pairs it appears in", "pair_share", None, "{:.3f}"),
    ("distance (m), mean / median", "distance_m", ("mean", "median"), "{:.1f}"),
    ("relative speed (m/s), mean / median", "rel_speed_mps", ("mean", "median"), "{:.2f}"),
    ("slower car's speed (m/s), mean / median", "slow_speed_mps", ("mean", "median"), "{:.2f}"),
    ("faster car's speed (m/s), mean / median", "fast_speed_mps", ("mean", "median"), "{:.2f}"),
    ("speed gap (m/s), mean", "speed_gap_mps", ("mean",), "{:.2f}"),
    ("slower car's acceleration (m/s²), mean", "slow_accel_mps2", ("mean",), "{:+.2f}"),
    ("faster car's acceleration (m/s²), mean", "fast_accel_mps2", ("mean",), "{:+.2f}"),
    ("one waits or brakes while the other proceeds (share of steps)", "yield_like", None, "{:.3f}"),
    ("the slower car decelerates more (share of steps)", "slow_decelerates", None, "{:.3f}"),
    ("both brake (share of steps)", "both_brake", None, "{:.3f}"),
    ("conflict point ahead of both cars (share of steps)", "point_ahead", None, "{:.3f}"),
    ("time to the point (s), first / second car, median", ("ttp_first_s", "ttp_second_s"), ("median",), "{:.2f}"),
)
FIGURES = {
    "distance_speed": "analysis_distance_speed.png",
    "motion": "analysis_type_motion.png",
    "order": "analysis_type_order.png",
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


def _scenarios(ckpt, cache: Path) -> list[str]:
    """The checkpoint's training scenarios that the cache holds (every cached one when it names none)."""
    from idenet_train.cache import resolve_scenarios

    trained_on = ckpt.data.get("scenarios") or None
    cached = set(resolve_scenarios(cache, None))
    scenarios = [s for s in trained_on if s in cached] if trained_on else sorted(cached)
    if not scenarios:
        raise ValueError(f"none of the checkpoint's scenarios ({', '.join(trained_on)}) is in {cache}")
    return scenarios


def _named(ckpt, names: list[str], train, seed: int, log: Callable[[str], None]) -> list[str]:
    """The checkpoint's type names, or, for a checkpoint saved before training named its types (an
    intermediate epoch's ``best.pt`` holds ``type_0``...), the names the training rule gives it on the
    training pairs it would use (:func:`idenet_train.train.naming_pairs`)."""
    from idenet_train.evaluate import TYPE_NAMES, name_types, predict
    from idenet_train.train import naming_pairs

    if set(names) == set(TYPE_NAMES) or len(names) != len(TYPE_NAMES):
        return names
    naming = naming_pairs(train, seed)
    log(f"{', '.join(names)} are not named yet: naming them on {len(naming)} balanced training pairs")
    named, signature = name_types(naming, predict(ckpt.model, naming))
    log(f"  named {', '.join(named)}; margins {signature.get('margins')}")
    return named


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
    max_train_pairs: int = 8000,
    max_test_pairs: int | None = None,
    seed: int = 0,
    log: Callable[[str], None] = print,
) -> list[Path]:
    """Write the four analysis figures to ``out`` and return their paths (``max_test_pairs`` None: every
    test pair); the training-curves figure is
    skipped (with a message) when no metrics log is found. Bad input raises ``ValueError``,
    ``FileNotFoundError`` or ``idenet_infer.layout.DataError`` with a message naming it."""
    from idenet_train import type_analysis
    from idenet_train.cache import load_split, resolve_cache
    from idenet_train.checkpoint import load_checkpoint
    from idenet_train.evaluate import predict

    ckpt = load_checkpoint(checkpoint)
    cache = resolve_cache(cache)
    log_path = find_metrics_log(checkpoint, run)
    if log_path is not None:
        analysis.read_metrics_log(log_path)  # a bad log found now, before any file is written
    scenarios = _scenarios(ckpt, cache)
    names, label = list(ckpt.type_names), model_label(checkpoint, ckpt)
    rng = np.random.default_rng(seed)
    log(f"loading test and train samples of {len(scenarios)} scenario(s) from {cache}")
    test = load_split(cache, scenarios, "test")
    train = load_split(cache, scenarios, "train")
    names = _named(ckpt, names, train, seed, log)
    if max_test_pairs is not None and len(test) > max_test_pairs:
        test = test.subset(np.sort(rng.choice(len(test), size=max_test_pairs, replace=False)))
    if len(train) > max_train_pairs:
        train = train.subset(np.sort(rng.choice(len(train), size=max_train_pairs, replace=False)))
    reports = {}
    for split, samples in (("train", train), ("test", test)):
        log(f"running the model over {len(samples)} {split} pairs")
        preds = predict(ckpt.model, samples)
        reports[split] = type_analysis.describe_types(samples, preds, names, ckpt.config, ckpt.frame_interval_ms)
        for line in type_analysis.claim_lines(reports[split].summary):
            log(f"  {split}: {line}")
    if len(reports["test"].types.steps) == 0:
        raise ValueError(f"{checkpoint}: the model predicts no interaction window on any test pair")
    out.mkdir(parents=True, exist_ok=True)
    summary = {
        "checkpoint": str(checkpoint),
        "type_names": names,
        "splits": {split: r.summary for split, r in reports.items()},
        "share_gap": type_analysis.share_gap(
            reports["train"].summary["type_shares"], reports["test"].summary["type_shares"]
        ),
    }
    with atomic_write(out / REPORT, "w") as fh:
        fh.write(json.dumps(summary, indent=1, default=float) + "\n")
    with atomic_write(out / REPORT_MD, "w") as fh:
        fh.write(report_markdown(summary))
    log(f"wrote {out / REPORT} and {out / REPORT_MD}")
    test_steps = analysis.steps_from_report(reports["test"])
    train_steps = analysis.steps_from_report(reports["train"])
    title = f"{label} · test recordings ({len(test)} pairs)"
    written = [analysis.plot_distance_speed(test_steps, names, out / FIGURES["distance_speed"], title, seed)]
    log(f"wrote {written[-1]}; t-SNE of up to {max_tsne} steps (this takes a while)")
    tsne_pairs = _tsne_pairs(test, reports["test"], TSNE_POOL * max_tsne, rng)
    tsne_steps = analysis.collect_steps(ckpt.model, tsne_pairs, names, True)
    written.append(analysis.plot_tsne(tsne_steps, names, out / FIGURES["tsne"], label, max_tsne, seed))
    log(f"wrote {written[-1]}")
    types_title = f"{label} · train ({len(train)} pairs) and test ({len(test)} pairs)"
    written.append(analysis.plot_type_distribution(train_steps, test_steps, names, out / FIGURES["types"], types_title))
    written.append(analysis.plot_type_motion(reports, names, out / FIGURES["motion"], types_title))
    written.append(analysis.plot_type_order(reports, names, out / FIGURES["order"], types_title))
    log(f"wrote {', '.join(str(p) for p in written[-3:])}")
    if log_path is None:
        log(f"no {METRICS_LOG} beside {checkpoint}: training curves skipped (pass --run runs/NAME)")
    else:
        records = analysis.read_metrics_log(log_path)
        curves_title = f"{label} · training run {log_path.parent.name} ({len(records)} epochs)"
        written.append(analysis.plot_training_curves(records, out / FIGURES["curves"], curves_title, names))
        log(f"wrote {written[-1]}")
    return written


def _tsne_pairs(samples, report, max_steps: int, rng: np.random.Generator):
    """Randomly chosen pairs with a window, enough of them to hold ``max_steps`` window steps."""
    with_window = np.array([i for i, (s, _) in enumerate(report.types.windows) if s >= 0])
    lengths = np.array([report.types.windows[i][1] - report.types.windows[i][0] + 1 for i in with_window])
    order = rng.permutation(len(with_window))
    enough = int(np.searchsorted(np.cumsum(lengths[order]), max_steps)) + 1
    return samples.subset(np.sort(with_window[order[:enough]]))


def run_type_check(
    checkpoint: Path,
    cache: Path,
    max_pairs: int = 3000,
    noise_m: float = 0.1,
    seed: int = 0,
    log: Callable[[str], None] = print,
    scenarios: list[str] | None = None,
) -> dict:
    """Whether the types are stable and robust (:mod:`idenet_train.type_analysis`): the names given on the
    train, val and test recordings separately (each on the balanced pairs training names them on,
    :func:`idenet_train.train.naming_pairs`) with their margins, and whether they are the checkpoint's;
    per-frame agreement on ``max_pairs`` test pairs (a seeded subsample) under a mirror image, a rotation and
    ``noise_m`` of position noise; the train/test type-share gap over every pair of both splits (the issue's
    measure: a subsample of 8,000 pairs per split moved the previous shipped model's gap from 0.023 to 0.035).

    ``scenarios`` (default: the checkpoint's training scenarios) picks the recordings; a scenario the model
    never saw (a transfer run's held-out one) checks whether its names carry to a new map."""
    from idenet_train import type_analysis
    from idenet_train.cache import load_split, resolve_cache, resolve_scenarios
    from idenet_train.checkpoint import load_checkpoint
    from idenet_train.evaluate import predict
    from idenet_train.train import naming_pairs

    ckpt = load_checkpoint(checkpoint)
    cache = resolve_cache(cache)
    scenarios = resolve_scenarios(cache, scenarios) if scenarios else _scenarios(ckpt, cache)
    rng = np.random.default_rng(seed)
    every = {split: load_split(cache, scenarios, split) for split in ("train", "val", "test")}
    naming = {split: naming_pairs(s, seed) for split, s in every.items()}  # training's limit, 6,000 pairs
    log("naming the types on " + ", ".join(f"{len(s)} balanced {split} pairs" for split, s in naming.items()))
    names = type_analysis.names_by_split(ckpt.model, naming)
    # drawn for every split in turn, though only test's is used, so that the seeded test subsample stays the
    # one that the reports written before the shares read every pair used
    sub = {
        split: s.subset(np.sort(rng.choice(len(s), size=max_pairs, replace=False))) if len(s) > max_pairs else s
        for split, s in every.items()
    }
    log(f"robustness on {len(sub['test'])} test pairs (four passes of the model)")
    robust = type_analysis.robustness(ckpt.model, sub["test"], seed, noise_m)
    positives = sub["test"].subset(np.flatnonzero(sub["test"].whether == 1))
    log(f"trajectory error with and without per-step types on {len(positives)} interacting test pairs")
    trajectory = type_analysis.trajectory_gain(ckpt.model, positives)
    type_names = list(ckpt.type_names)
    if type_names[0].startswith("type_"):  # an intermediate epoch's checkpoint: training's rule on train
        type_names = names["splits"]["train"]["names"]
    shares, by_scenario = {}, {}
    for split in ("train", "test"):
        log(f"type shares on every {split} pair ({len(every[split]):,})")
        preds = predict(ckpt.model, every[split], progress=_every_tenth(log))  # minutes on every train pair
        wt = type_analysis.window_types(preds, type_names, ckpt.config.whether_threshold)
        shares[split] = dict(zip(type_names, wt.shares().tolist(), strict=True))
        by_scenario[split] = type_analysis.shares_by_scenario(wt, every[split].scenario)
    both = [s for s in by_scenario["train"] if s in by_scenario["test"]]
    return {
        "checkpoint": str(checkpoint),
        "scenarios": scenarios,
        "checkpoint_type_names": list(ckpt.type_names),
        "type_names": type_names,
        "names": names,
        "names_are_the_checkpoints": all(e["names"] == list(ckpt.type_names) for e in names["splits"].values()),
        "robustness": robust,
        "trajectory": trajectory,
        "type_shares": shares,
        "share_pairs": {split: len(every[split]) for split in ("train", "test")},
        "share_gap": type_analysis.share_gap(shares["train"], shares["test"]),
        "type_shares_by_scenario": by_scenario,
        "share_gap_by_scenario": {
            s: type_analysis.share_gap(by_scenario["train"][s], by_scenario["test"][s]) for s in both
        },
    }


def type_check_lines(result: dict) -> list[str]:
    """The report of :func:`run_type_check` as printable lines."""
    mark = {True: "met", False: "NOT met", None: "n/a"}
    names = result["names"]
    lines = [f"checkpoint type names: {', '.join(result['checkpoint_type_names'])}"]
    for split, entry in names["splits"].items():
        margins = entry["signature"].get("margins", {})
        text = ", ".join(f"{k} {_share(v)}" for k, v in margins.items())
        lines.append(f"  named on {split}: {', '.join(entry['names'])} (margins {text})")
    lines.append(
        f"names agree across splits: {names['agree']}; smallest margin {_share(names['min_margin'])} "
        f"(>= {names['margin_limit']:.2f}): {mark[names['stable']]}"
    )
    where = ", ".join(map(short_name, result["scenarios"]))
    lines.append(f"names on {where} are the checkpoint's: {result['names_are_the_checkpoints']}")
    robust = result["robustness"]
    for kind in ("mirror", "rotation", "noise"):
        entry = robust[kind]
        lines.append(
            f"{kind:>8} agreement {_share(entry['agreement'])} over {robust['window_steps']:,} window steps "
            f"(>= {entry['target']:.2f}): {mark[entry['met']]}"
        )
    traj = result["trajectory"]
    lines.append(
        f"trajectory error with per-step types {traj['error_with_types']:.3g}, with their mean "
        f"{traj['error_mean_types']:.3g}: the types remove {_share(traj['gain'])} of it"
    )
    gap = result["share_gap"]
    shares = "; ".join(
        f"{split} " + ", ".join(f"{n} {v:.3f}" for n, v in values.items())
        for split, values in result["type_shares"].items()
    )
    pairs = ", ".join(f"{n:,} {split}" for split, n in result["share_pairs"].items())
    lines.append(f"type shares over every pair ({pairs}): {shares}")
    lines.append(f"  largest gap {gap['gap']:.3f} (<= {gap['limit']:.2f}): {mark[gap['met']]}")
    per_scenario = ", ".join(f"{short_name(s)} {g['gap']:.3f}" for s, g in result["share_gap_by_scenario"].items())
    lines.append(f"  largest gap within each scenario: {per_scenario}")
    return lines


def _share(value: float | None) -> str:
    return "-" if value is None else f"{value:.3f}"


def report_markdown(summary: dict) -> str:
    """The numbers of ``type_analysis.json`` as Markdown tables: per type and split, the paper's claims
    with their verdicts, the type changes and the commonest patterns."""
    from idenet_train.type_analysis import ORDER

    splits = list(summary["splits"])
    names = [n for n in ORDER if n in summary["type_names"]] or summary["type_names"]
    out = [f"Checkpoint `{summary['checkpoint']}`; " + "; ".join(
        f"{split}: {s['pairs']:,} pairs, {s['window_pairs']:,} with a window, {s['interacting_pairs']:,} "
        f"interacting, {s['window_steps']:,} window steps" for split, s in summary["splits"].items()
    ) + ".", ""]  # fmt: skip
    out += ["| per type | " + " | ".join(f"{n} {split}" for n in names for split in splits) + " |"]
    out += ["|---|" + "---:|" * (len(names) * len(splits))]
    for label, key, stats, fmt in PROFILE_ROWS:
        cells = []
        for name in names:
            for split in splits:
                entry = summary["splits"][split]["profile"][name]
                values = [entry[k] for k in key] if isinstance(key, tuple) else [entry[key]]
                parts = []
                for v in values:
                    got = [v.get(stat) for stat in stats] if stats else [v]
                    parts += ["-" if g is None else fmt.format(g) for g in got]
                cells.append(" / ".join(parts))
        out.append(f"| {label} | " + " | ".join(cells) + " |")
    verdict = {True: "holds", False: "**fails**", None: "n/a"}
    out += ["", "| paper's claim | " + " | ".join(splits) + " |", "|---|" + "---|" * len(splits)]
    for k, claim in enumerate(summary["splits"][splits[0]]["claims"]):
        cells = []
        for split in splits:
            c = summary["splits"][split]["claims"][k]
            values = ", ".join(f"{n} {'-' if v is None else f'{v:.3g}'}" for n, v in c["values"].items())
            cells.append(f"{verdict[c['holds']]}: {values}")
        out.append(f"| {claim['claim']} | " + " | ".join(cells) + " |")
    out += ["", "| type changes | " + " | ".join(splits) + " |", "|---|" + "---:|" * len(splits)]
    for key, label in (("transitions", "every change"), ("transitions_merged", "runs under 0.5 s merged")):
        cells = []
        for split in splits:
            t = summary["splits"][split][key]
            share = "-" if t["in_order_share"] is None else f"{t['in_order_share']:.3f}"
            counts = ", ".join(f"{k.replace('>', '→')} {v}" for k, v in t["counts"].items())
            cells.append(f"{t['changes']:,} changes, in N→Y→C order {share} ({counts})")
        out.append(f"| {label} | " + " | ".join(cells) + " |")
    out += [
        "",
        "| pattern (share of interacting pairs) | " + " | ".join(splits) + " |",
        "|---|" + "---:|" * len(splits),
    ]
    top = list(summary["splits"][splits[-1]]["patterns"])[:8]
    for pattern in top:
        cells = [f"{summary['splits'][split]['patterns'].get(pattern, 0.0):.3f}" for split in splits]
        out.append(f"| `{pattern}` | " + " | ".join(cells) + " |")
    gap = summary["share_gap"]
    out += ["", f"Largest train/test gap of the type shares: {gap['gap']:.3f} (limit {gap['limit']})."]
    return "\n".join(out) + "\n"
