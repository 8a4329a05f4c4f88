"""The paper's analysis figures: distance/speed space with KDE, t-SNE of the what-features, type shares and
patterns, and training curves.

Each figure is drawn from plain arrays (so tests need no trained model); :func:`collect_steps` gets those
arrays from a model and a sample table. A step "has a type" when it lies inside the pair's predicted
window (the longest run of ``p_when > 0.5``, as :mod:`idenet_train.evaluate` defines it), so the shares
here are the ones the evaluation reports.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from idenet_viz.style import (
    new_figure,
    require_matplotlib,
    save_figure,
    type_colour,
    type_colours,
    type_initial,
    type_label,
)

#: Points drawn in the scatter; more only slows rendering and hides the densities under ink.
MAX_SCATTER = 20_000
#: Points per type that the KDE is fitted on (its cost grows with points x grid cells).
MAX_KDE = 2_000
#: Patterns listed in the pattern chart; the rest are summed into "other".
TOP_PATTERNS = 8
#: Train/test bars of the pattern chart and the share legend: neutral, so no split looks like a type.
SPLIT_COLOUR = "#8a8a8a"
#: Entries of a validation record that are counts, not curves.
NOT_CURVES = frozenset({"n_labelled", "n_positive", "window_steps"})


@dataclass(frozen=True)
class StepTypes:
    """The in-window steps of one split and the pairs' type patterns."""

    distance: np.ndarray  # [M] metres between the two vehicles
    rel_speed: np.ndarray  # [M] norm of the relative velocity, m/s
    type_index: np.ndarray  # [M] most probable type (output index)
    features: np.ndarray | None  # [M, H] per-step pair features before the what head
    patterns: tuple[str, ...]  # per pair with a window, e.g. "N-Y-C"

    def shares(self, n_types: int) -> np.ndarray:
        """Share of each type among the in-window steps (zeros when there are none)."""
        counts = np.bincount(self.type_index, minlength=n_types).astype(np.float64)
        return counts / max(1.0, counts.sum())


def canonical_order(type_names: Sequence[str]) -> list[int]:
    """Output indices in the paper's order (Noticing, Yielding, Caution), other names after, by name."""
    known = ("noticing", "yielding", "caution")
    rank = {n: i for i, n in enumerate(known)}
    return sorted(range(len(type_names)), key=lambda c: (rank.get(type_names[c].lower(), len(known)), type_names[c]))


def pattern_code(type_sequence: Sequence[int], type_names: Sequence[str]) -> str:
    """``N-Y-C`` from per-step type indices: order of appearance, consecutive repeats merged."""
    codes: list[str] = []
    for c in type_sequence:
        code = type_initial(type_names[c])
        if not codes or codes[-1] != code:
            codes.append(code)
    return "-".join(codes)


def collect_steps(
    model,
    samples,
    type_names: Sequence[str],
    with_features: bool,
    batch_size: int = 64,
    progress: Callable[[int, int], None] | None = None,
) -> StepTypes:
    """Run the model over whole pairs and keep what the figures need of the in-window steps;
    ``progress(done, total)`` is called after every batch with counts of pairs."""
    import torch

    from idenet_train.batching import lengths_of, make_batch, sequential_batches
    from idenet_train.evaluate import longest_run

    model.eval()
    lengths = lengths_of(samples)
    parts: dict[str, list[np.ndarray]] = {"step": [], "type": [], "features": []}
    patterns = []
    done = 0
    with torch.no_grad():
        for index in sequential_batches(lengths, batch_size):
            batch = make_batch(samples, index)
            out = model.tag(batch.raw, batch.mask)
            when, what = out["p_when"].numpy(), out["p_what"].numpy()
            h = what_features(out).numpy()
            for b, i in enumerate(index):
                start, end = longest_run(when[b, : lengths[i]] > 0.5)
                if start < 0:
                    continue
                top = what[b, start : end + 1].argmax(axis=1)
                parts["step"].append(samples.offsets[i] + np.arange(start, end + 1))
                parts["type"].append(top)
                if with_features:
                    parts["features"].append(h[b, start : end + 1])
                patterns.append(pattern_code(top, type_names))
            if progress is not None:
                done += len(index)
                progress(done, len(lengths))
    steps = np.concatenate(parts["step"]) if parts["step"] else np.zeros(0, dtype=np.int64)
    f = samples.features[steps]
    return StepTypes(
        distance=np.linalg.norm(f[:, 0, 0:2] - f[:, 1, 0:2], axis=-1),
        rel_speed=np.linalg.norm(f[:, 0, 2:4] - f[:, 1, 2:4], axis=-1),
        type_index=np.concatenate(parts["type"]) if parts["type"] else np.zeros(0, dtype=np.int64),
        features=np.concatenate(parts["features"]) if with_features and parts["features"] else None,
        patterns=tuple(patterns),
    )


def what_features(out: dict):
    """The per-step features the what head reads: with ``types_from_kinematics`` the kinematic signature
    (:func:`idenet_train.features.kinematic_signature`), with ``types_from_motion`` the causal motion encoder
    pooled over the agents (mean and max), else the interaction encoder's pair features."""
    import torch

    if "kinematics" in out:
        return out["kinematics"]
    if "history" in out:
        y = out["history"]  # [B,T,2,H]
        return torch.cat([y.mean(dim=2), y.amax(dim=2)], dim=-1)
    return out["features"]


def _subsample(n: int, limit: int, rng: np.random.Generator) -> np.ndarray:
    return np.arange(n) if n <= limit else np.sort(rng.choice(n, size=limit, replace=False))


def _type_legend(fig, type_names: Sequence[str], types: np.ndarray) -> None:
    """Legend of the types present in ``types`` (paper order) with their numbers of steps, below the
    axes so that it never hides points."""
    from matplotlib.lines import Line2D

    palette = type_colours(type_names)

    handles = [
        Line2D(
            [],
            [],
            ls="",
            marker="o",
            color=palette[type_names[c]],
            label=f"{type_label(type_names[c])} ({int((types == c).sum()):,})",
        )
        for c in canonical_order(type_names)
        if (types == c).any()
    ]
    fig.legend(handles=handles, loc="outside lower center", ncols=len(handles), fontsize=9, frameon=False)


def plot_distance_speed(
    steps: StepTypes, type_names: Sequence[str], path: str | os.PathLike, title: str, seed: int = 0
) -> Path:
    """Scatter of in-window steps in (relative distance, relative speed) coloured by type, and beside it
    each type's Gaussian KDE as the regions holding 25/50/75 % of its steps."""
    require_matplotlib()
    palette = type_colours(type_names)
    from scipy.stats import gaussian_kde

    if len(steps.type_index) == 0:
        raise ValueError("no in-window steps: the model predicts no interaction window on these samples")
    rng = np.random.default_rng(seed)
    xy = np.stack([steps.distance, steps.rel_speed])
    lo, hi = np.percentile(xy, 0.5, axis=1), np.percentile(xy, 99.5, axis=1)
    lo = np.minimum(lo, 0.0)
    fig = new_figure(12, 5.2)
    ax_pts, ax_kde = fig.subplots(1, 2, sharex=True, sharey=True)
    show = _subsample(len(steps.type_index), MAX_SCATTER, rng)
    counts = np.bincount(steps.type_index, minlength=len(type_names))
    show = show[np.argsort(-counts[steps.type_index[show]], kind="stable")]  # rare types drawn on top
    colours = np.array([palette[type_names[c]] for c in steps.type_index[show]])
    ax_pts.scatter(xy[0, show], xy[1, show], c=colours, s=3, alpha=0.35, linewidths=0, rasterized=True)
    gx, gy = np.meshgrid(np.linspace(lo[0], hi[0], 120), np.linspace(lo[1], hi[1], 120))
    present = [c for c in canonical_order(type_names) if (steps.type_index == c).sum() >= 3]
    for c in present:
        pts = xy[:, steps.type_index == c]
        pts = pts[:, _subsample(pts.shape[1], MAX_KDE, rng)]
        try:
            kde = gaussian_kde(pts)
        except np.linalg.LinAlgError:  # degenerate (e.g. all steps at one speed): nothing to estimate
            continue
        density = kde(np.stack([gx.ravel(), gy.ravel()])).reshape(gx.shape)
        levels = np.unique(np.quantile(kde(pts), [0.25, 0.5, 0.75]))
        colour = palette[type_names[c]]
        if len(levels) >= 2:
            ax_kde.contourf(gx, gy, density, levels=[*levels, np.inf], colors=[colour], alpha=0.18)
            ax_kde.contour(gx, gy, density, levels=levels, colors=[colour], linewidths=1.2)
        peak = np.unravel_index(np.argmax(density), density.shape)
        ax_kde.plot(gx[peak], gy[peak], "x", color=colour, ms=9, mew=2)
    _type_legend(fig, type_names, steps.type_index)
    ax_pts.set_title("in-window steps, coloured by type", fontsize=10)
    ax_kde.set_title("Gaussian KDE per type: 25/50/75 % regions, × = peak", fontsize=10)
    for ax in (ax_pts, ax_kde):
        ax.set_xlabel("relative distance (m)")
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.grid(alpha=0.3)
    ax_pts.set_ylabel("relative speed (m/s)")
    fig.suptitle(title, fontsize=11)
    return _save(fig, path)


def plot_tsne(
    steps: StepTypes,
    type_names: Sequence[str],
    path: str | os.PathLike,
    title: str,
    max_points: int = 3000,
    seed: int = 0,
) -> Path:
    """t-SNE of the per-step features before the what head, coloured by the predicted type."""
    require_matplotlib()
    palette = type_colours(type_names)
    from sklearn.manifold import TSNE
    from threadpoolctl import threadpool_limits

    if steps.features is None or len(steps.features) < 10:
        raise ValueError("t-SNE needs the per-step features of at least 10 in-window steps")
    rng = np.random.default_rng(seed)
    pick = _subsample(len(steps.features), max_points, rng)
    perplexity = float(min(30.0, (len(pick) - 1) / 3))
    # One thread: on small machines OpenMP's spinning threads made t-SNE several times slower, not faster.
    with threadpool_limits(limits=1):
        tsne = TSNE(n_components=2, perplexity=perplexity, init="pca", random_state=seed)
        embedded = tsne.fit_transform(steps.features[pick].astype(np.float64))
    types = steps.type_index[pick]
    fig = new_figure(6.8, 6.2)
    ax = fig.subplots()
    for c in canonical_order(type_names):
        sel = types == c
        ax.scatter(embedded[sel, 0], embedded[sel, 1], s=5, alpha=0.6, linewidths=0, color=palette[type_names[c]])
    _type_legend(fig, type_names, types)
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title(f"{title}\n{len(pick):,} in-window steps, features before the what head", fontsize=10)
    return _save(fig, path)


def _pattern_shares(patterns: Sequence[str]) -> dict[str, float]:
    names, counts = np.unique(np.asarray(patterns, dtype=str), return_counts=True)
    return {str(n): c / max(1, counts.sum()) for n, c in zip(names, counts, strict=True)}


def plot_type_distribution(
    train: StepTypes, test: StepTypes, type_names: Sequence[str], path: str | os.PathLike, title: str
) -> Path:
    """Left: each type's share of in-window steps on train and test. Right: the share of pairs showing
    each type pattern (N-Y-C, Y-C, ...), train and test side by side."""
    require_matplotlib()
    palette = type_colours(type_names)
    from matplotlib.patches import Patch

    C = len(type_names)
    order = canonical_order(type_names)
    fig = new_figure(12, 4.8)
    ax_types, ax_pat = fig.subplots(1, 2, width_ratios=[1, 1.6])
    width = 0.38
    legend = []
    for k, (split, steps, hatch) in enumerate((("train", train, ""), ("test", test, "//"))):
        shares = steps.shares(C)[order]
        x = np.arange(C) + (k - 0.5) * width
        colours = [palette[type_names[c]] for c in order]
        bars = ax_types.bar(x, shares, width, color=colours, hatch=hatch, edgecolor="white")
        ax_types.bar_label(bars, fmt="%.2f", fontsize=8, padding=2)
        label = f"{split} ({len(steps.type_index):,} steps)"
        legend.append(Patch(facecolor=SPLIT_COLOUR, edgecolor="white", hatch=hatch, label=label))
    ax_types.set_xticks(np.arange(C), [type_label(type_names[c]) for c in order])
    ax_types.set_ylim(0, 1)
    ax_types.set_ylabel("share of in-window steps")
    ax_types.set_title("type shares", fontsize=10)
    ax_types.legend(handles=legend, fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.13), ncols=2, frameon=False)
    tr, te = _pattern_shares(train.patterns), _pattern_shares(test.patterns)
    ranked = sorted(set(tr) | set(te), key=lambda p: -(tr.get(p, 0) + te.get(p, 0)))
    shown = ranked[:TOP_PATTERNS]
    rows = [*shown, *(["other"] if len(ranked) > TOP_PATTERNS else [])]

    def value(shares: dict[str, float], row: str) -> float:
        return sum(v for p, v in shares.items() if p not in shown) if row == "other" else shares.get(row, 0.0)

    y = np.arange(len(rows))
    for k, (split, shares, hatch) in enumerate((("train", tr, ""), ("test", te, "//"))):
        n = len(train.patterns if split == "train" else test.patterns)
        values = [value(shares, r) for r in rows]
        label = f"{split} ({n:,} pairs)"
        bars = ax_pat.barh(
            y + (k - 0.5) * width, values, width, color=SPLIT_COLOUR, hatch=hatch, edgecolor="white", label=label
        )
        ax_pat.bar_label(bars, fmt="%.2f", fontsize=7, padding=2)
    ax_pat.set_yticks(y, rows)
    ax_pat.invert_yaxis()
    ax_pat.set_xlabel("share of pairs with a window")
    ax_pat.set_xlim(0, max([*tr.values(), *te.values(), 0.1]) * 1.18)
    ax_pat.set_title("type patterns in order of appearance", fontsize=10)
    ax_pat.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.13), ncols=2, frameon=False)
    fig.suptitle(title, fontsize=11)
    return _save(fig, path)


#: Panels of the motion figure: (key of ``type_analysis.step_table``, axis label).
MOTION_PANELS = (
    ("distance_m", "distance between the cars (m)"),
    ("rel_speed_mps", "relative speed (m/s)"),
    ("slow_speed_mps", "slower car's speed (m/s)"),
    ("fast_speed_mps", "faster car's speed (m/s)"),
    ("slow_accel_mps2", "slower car's acceleration (m/s²)"),
    ("fast_accel_mps2", "faster car's acceleration (m/s²)"),
    ("ttp_first_s", "first car's time to the conflict point (s)"),
)
#: Shares of window steps drawn as bars in the motion figure's last panel.
MOTION_SHARES = (("yield_like", "one waits/brakes,\nother proceeds"), ("slow_decelerates", "slower car\ndecelerates"))
#: The paper's share of pairs in which each type appears (its user-study table, model row).
PAPER_APPEARANCE = {"noticing": 0.60, "yielding": 0.90, "caution": 0.50}


def steps_from_report(report, with_features: np.ndarray | None = None) -> StepTypes:
    """The :class:`StepTypes` of a ``type_analysis.TypeReport`` (patterns over its interacting pairs)."""
    wt = report.types
    return StepTypes(
        distance=report.table["distance_m"],
        rel_speed=report.table["rel_speed_mps"],
        type_index=wt.type_index,
        features=with_features,
        patterns=tuple(pattern_code(types, wt.names) for _, types in wt.sequences()),
    )


def plot_type_motion(reports: dict, type_names: Sequence[str], path: str | os.PathLike, title: str) -> Path:
    """Per type, box plots (median, quartiles, 5-95 % whiskers) of the motion of its window steps, one
    box per split (``reports``: split name -> ``TypeReport``), and the shares of yield-like steps and of
    steps whose slower car decelerates."""
    require_matplotlib()
    palette = type_colours(type_names)
    order = canonical_order(type_names)
    splits = list(reports)
    fig = new_figure(14, 7.2)
    axes = fig.subplots(2, 4).ravel()
    width = 0.8 / len(splits)
    for ax, (key, label) in zip(axes, MOTION_PANELS, strict=False):
        for k, split in enumerate(splits):
            report = reports[split]
            values = report.table[key]
            ahead = report.table["point_ahead"] > 0 if key.startswith("ttp_") else np.ones(len(values), bool)
            data = [values[(report.types.type_index == c) & ahead & np.isfinite(values)] for c in order]
            x = np.arange(len(order)) + (k - (len(splits) - 1) / 2) * width
            keep = [i for i, d in enumerate(data) if len(d)]
            if not keep:
                continue
            box = ax.boxplot(
                [data[i] for i in keep], positions=x[keep], widths=width * 0.9, whis=(5, 95), showfliers=False,
                patch_artist=True, medianprops={"color": "black"},
            )  # fmt: skip
            for patch, i in zip(box["boxes"], keep, strict=True):
                patch.set_facecolor(palette[type_names[order[i]]])
                patch.set_alpha(0.85 if k == 0 else 0.45)
                patch.set_hatch("" if k == 0 else "//")
        ax.set_xticks(np.arange(len(order)), [type_label(type_names[c]) for c in order], fontsize=8)
        ax.set_title(label, fontsize=9)
        ax.grid(alpha=0.3, axis="y")
        ax.tick_params(labelsize=7)
    ax = axes[len(MOTION_PANELS)]
    bar_w = 0.8 / (len(splits) * len(MOTION_SHARES))
    for j, (key, _) in enumerate(MOTION_SHARES):
        for k, split in enumerate(splits):
            report = reports[split]
            shares = [
                float(report.table[key][report.types.type_index == c].mean()) if (report.types.type_index == c).any()
                else 0.0
                for c in order
            ]  # fmt: skip
            slot = j * len(splits) + k
            x = np.arange(len(order)) + (slot - (len(splits) * len(MOTION_SHARES) - 1) / 2) * bar_w
            bars = ax.bar(
                x, shares, bar_w * 0.95, color=[palette[type_names[c]] for c in order],
                alpha=0.85 if k == 0 else 0.45, hatch=("" if k == 0 else "//") + ("" if j == 0 else ".."),
                edgecolor="white",
            )  # fmt: skip
            ax.bar_label(bars, fmt="%.2f", fontsize=6, padding=1)
    ax.set_xticks(np.arange(len(order)), [type_label(type_names[c]) for c in order], fontsize=8)
    ax.set_ylim(0, 1.1)
    ax.set_title(
        "share of steps; bars plain: one waits or brakes\nwhile the other proceeds; dotted: the slower car decelerates",
        fontsize=8,
    )
    ax.tick_params(labelsize=7)
    legend = ", ".join(
        f"{split} {'solid' if k == 0 else 'hatched'} ({len(reports[split].types.steps):,} steps)"
        for k, split in enumerate(splits)
    )
    fig.suptitle(f"{title}\n{legend}; boxes: quartiles and median, whiskers 5-95 %", fontsize=10)
    return _save(fig, path)


def plot_type_order(reports: dict, type_names: Sequence[str], path: str | os.PathLike, title: str) -> Path:
    """Left, per split: the type changes inside the windows of interacting pairs as a from/to matrix of
    shares of all changes (forward in the paper's order N -> Y -> C above the diagonal). Right: the share
    of interacting pairs in which each type appears, per split, beside the paper's."""
    require_matplotlib()
    palette = type_colours(type_names)
    order = canonical_order(type_names)
    splits = list(reports)
    fig = new_figure(4.2 * len(splits) + 5, 4.6)
    axes = fig.subplots(1, len(splits) + 1, width_ratios=[1] * len(splits) + [1.3])
    labels = [type_label(type_names[c]) for c in order]
    for ax, split in zip(axes, splits, strict=False):
        counts = reports[split].summary["transitions"]["counts"]
        total = max(1, sum(counts.values()))
        matrix = np.array([[counts.get(f"{type_names[a]}>{type_names[b]}", 0) / total for b in order] for a in order])
        ax.imshow(matrix, cmap="Greys", vmin=0, vmax=max(0.5, matrix.max()))
        for (i, j), v in np.ndenumerate(matrix):
            if i != j:
                ax.text(j, i, f"{v:.2f}", ha="center", va="center", color="white" if v > 0.3 else "black", fontsize=9)
        ax.set_xticks(range(len(order)), labels, fontsize=8)
        ax.set_yticks(range(len(order)), labels, fontsize=8)
        ax.set_xlabel("to", fontsize=8)
        ax.set_ylabel("from", fontsize=8)
        share = reports[split].summary["transitions"]["in_order_share"]
        in_order = "-" if share is None else f"{share:.2f}"
        ax.set_title(f"{split}: {total:,} type changes\nin the order N→Y→C: {in_order}", fontsize=9)
    ax = axes[-1]
    width = 0.8 / (len(splits) + 1)
    for k, split in enumerate([*splits, "paper"]):
        if split == "paper":
            values = [PAPER_APPEARANCE.get(type_names[c].lower(), 0.0) for c in order]
        else:
            appear = {n: v for n, v in zip(type_names, [reports[split].summary["profile"][n]["pair_share"] or 0.0
                                                        for n in type_names], strict=True)}  # fmt: skip
            values = [appear[type_names[c]] for c in order]
        x = np.arange(len(order)) + (k - len(splits) / 2) * width
        colours = [palette[type_names[c]] for c in order] if split != "paper" else SPLIT_COLOUR
        bars = ax.bar(x, values, width * 0.95, color=colours, alpha=0.85 if k == 0 else 0.5,
                      hatch=["", "//", ".."][min(k, 2)], edgecolor="white", label=split)  # fmt: skip
        ax.bar_label(bars, fmt="%.2f", fontsize=7, padding=1)
    ax.axhline(0.3, color="black", lw=0.8, ls=":")
    ax.set_xticks(np.arange(len(order)), labels, fontsize=8)
    ax.set_ylim(0, 1.1)
    ax.set_title("share of interacting pairs each type appears in\n(solid/hatched: " + " / ".join(splits)
                 + ", dotted grey: paper; line: 0.3)", fontsize=9)  # fmt: skip
    fig.suptitle(title, fontsize=10)
    return _save(fig, path)


def read_metrics_log(path: str | os.PathLike) -> list[dict]:
    """The per-epoch records of a training run's ``metrics.jsonl``, each a JSON object with some numeric
    train or val entry to draw; ``ValueError`` names a bad line (read before any figure is drawn)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no metrics log")
    records = []
    for n, line in enumerate(path.read_text().splitlines(), 1):
        if line.strip():
            try:
                record = json.loads(line)
            except json.JSONDecodeError:
                raise ValueError(f"{path}, line {n}: not JSON") from None
            if not isinstance(record, dict):
                raise ValueError(f"{path}, line {n}: not a JSON object of one epoch's metrics")
            records.append(record)
    if not records:
        raise ValueError(f"{path}: the metrics log is empty")
    if not _curves(records, ()):
        raise ValueError(f"{path}: the metrics log has no numeric train or val entries")
    return records


def _curves(records: Sequence[dict], type_names: Sequence[str]) -> dict[str, dict[str, tuple[list, list]]]:
    """Panel title -> series label -> (epochs, values), from the train losses and validation metrics."""
    panels: dict[str, dict[str, tuple[list, list]]] = {}

    def add(panel: str, label: str, epoch: int, value: object) -> None:
        if isinstance(value, int | float) and np.isfinite(value):
            xs, ys = panels.setdefault(panel, {}).setdefault(label, ([], []))
            xs.append(epoch)
            ys.append(float(value))

    def entries(record: dict, split: str) -> dict:  # a log written by something else may hold anything
        value = record.get(split)
        return value if isinstance(value, dict) else {}

    for n, r in enumerate(records, 1):
        epoch = r.get("epoch")
        epoch = int(epoch) if isinstance(epoch, int | float) and np.isfinite(epoch) else n
        for key, value in entries(r, "train").items():
            add(f"train {key}", "train", epoch, value)
        for key, value in entries(r, "val").items():
            if key == "type_shares" and isinstance(value, list):
                for c, share in enumerate(value):
                    add("val type shares", type_names[c] if c < len(type_names) else f"type_{c}", epoch, share)
            elif key not in NOT_CURVES:
                add(f"val {key}", "val", epoch, value)
    return panels


def plot_training_curves(
    records: Sequence[dict], path: str | os.PathLike, title: str, type_names: Sequence[str] = ()
) -> Path:
    """One small panel per training loss and validation metric, against the epoch."""
    require_matplotlib()
    from matplotlib.ticker import MaxNLocator

    panels = _curves(records, type_names)
    palette = type_colours(type_names)
    if not panels:
        raise ValueError("the metrics log has no numeric train or val entries")
    ncols = 4
    nrows = -(-len(panels) // ncols)
    fig = new_figure(13, 2.5 * nrows + 0.6)
    axes = np.atleast_1d(fig.subplots(nrows, ncols, squeeze=False)).ravel()
    for ax, (name, series) in zip(axes, panels.items(), strict=False):
        for label, (xs, ys) in series.items():
            if name == "val type shares":
                colour = palette.get(label, type_colour(label))
            else:
                colour = "#1f4e79" if label == "train" else "#c55a11"
            ax.plot(xs, ys, marker="o", ms=2.5, lw=1.3, color=colour, label=type_label(label))
        if name == "val type shares":
            ax.legend(fontsize=7, loc="best")
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("epoch", fontsize=8)
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
    for ax in axes[len(panels) :]:
        ax.set_visible(False)
    fig.suptitle(title, fontsize=11)
    return _save(fig, path)


def _save(fig, path: str | os.PathLike) -> Path:
    """Save ``fig`` to ``path`` at the analysis figures' resolution; returns the file written."""
    return save_figure(fig, path, dpi=110)
