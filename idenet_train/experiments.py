"""The paper's experiments under a small CPU budget, written as one section of a Markdown report.

1. ST-Block comparison: {lstm, transformer, mixed} x {Single, Transfer, Finetune} x scenarios;
2. preprocessing ablation (zscore, no random rotation, no coordinate invariance): on FT (the first
   scenario where the cache has no FT; the paper's figures are FT's) for the three settings with the
   mixed block, and on all scenarios for the three blocks;
3. multi-task ablation (whether only, when only, whether+when, all) on all scenarios, with best epoch;
4. type shares train vs test and the confident-step share of the full mixed model on all scenarios;
5. input ablation: the base model without each of its inputs beyond the paper's (``model.EXTRA_INPUTS``)
   and with none of them, mixed block on all scenarios.

Budget: every run trains ``epochs`` epochs on at most ``max_train`` randomly chosen training pairs
(seeded), selects its epoch on at most ``max_val`` validation pairs, and is tested on the test split
(or a seeded subsample of ``max_test`` pairs of it). Single = train/test on one scenario; Transfer = train
on the other scenarios (so the cache needs two at least); Finetune = the Transfer model trained further on
the scenario.
"""

from __future__ import annotations

import json
import re
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from idenet_infer.files import atomic_write, write_results_section
from idenet_infer.layout import DataError, short_name
from idenet_train.cache import load_split
from idenet_train.dataset import Samples
from idenet_train.evaluate import NAMING_RULE, evaluate, named_shares
from idenet_train.losses import LossWeights
from idenet_train.model import EXTRA_INPUTS
from idenet_train.train import TrainConfig, preset, train

VARIANTS = ("lstm", "transformer", "mixed")
SETTINGS = ("Single", "Transfer", "Finetune")
PAPER_SCENARIOS = ("FT", "GL", "MA", "SR", "EP")

# Paper Table "ST-B comparison": (when, whether) per variant, setting, scenario.
PAPER_ST_BLOCK = {
    "lstm": {
        "Single": [(0.818, 0.926), (0.914, 0.923), (0.783, 0.862), (0.500, 0.891), (0.904, 0.889)],
        "Transfer": [(0.491, 0.798), (0.599, 0.724), (0.635, 0.793), (0.615, 0.864), (0.735, 0.865)],
        "Finetune": [(0.837, 0.912), (0.937, 0.924), (0.815, 0.871), (0.750, 0.923), (0.923, 0.944)],
    },
    "transformer": {
        "Single": [(0.740, 0.877), (0.862, 0.884), (0.727, 0.839), (0.147, 0.897), (0.333, 0.846)],
        "Transfer": [(0.433, 0.777), (0.528, 0.718), (0.535, 0.760), (0.473, 0.884), (0.612, 0.841)],
        "Finetune": [(0.751, 0.882), (0.883, 0.901), (0.741, 0.876), (0.559, 0.910), (0.778, 0.923)],
    },
    "mixed": {
        "Single": [(0.848, 0.911), (0.918, 0.922), (0.839, 0.859), (0.706, 0.936), (0.907, 0.892)],
        "Transfer": [(0.542, 0.812), (0.681, 0.692), (0.634, 0.802), (0.637, 0.879), (0.653, 0.833)],
        "Finetune": [(0.878, 0.909), (0.946, 0.929), (0.853, 0.869), (0.882, 0.949), (0.930, 0.944)],
    },
}
ABLATIONS = ("zscore", "no_rotation", "no_ci")
ABLATION_TITLES = {"zscore": "Zero Norm", "no_rotation": "No Rotation", "no_ci": "No Local Scale", "ours": "Ours"}
# Paper appendix tables: (when, whether) for zscore, no rotation, no CI, ours.
PAPER_ABLATION_FT_MIXED = {
    "Single": [(0.841, 0.901), (0.847, 0.885), (0.837, 0.895), (0.848, 0.911)],
    "Transfer": [(0.242, 0.781), (0.253, 0.835), (0.546, 0.805), (0.542, 0.812)],
    "Finetune": [(0.852, 0.901), (0.833, 0.877), (0.847, 0.892), (0.878, 0.909)],
}
PAPER_ABLATION_ALL = {
    "lstm": [(0.835, 0.886), (0.851, 0.889), (0.858, 0.887), (0.878, 0.891)],
    "transformer": [(0.800, 0.879), (0.785, 0.871), (0.799, 0.872), (0.812, 0.887)],
    "mixed": [(0.856, 0.898), (0.865, 0.895), (0.878, 0.885), (0.882, 0.910)],
}
TASKS = {  # multi-task ablation: loss weights kept on (paper defaults), the rest set to zero
    "whether only": ("whether",),
    "when only": ("when",),
    "whether+when": ("whether", "when"),
}
PAPER_TASKS = {
    "whether only": (0.893, None, 264),
    "when only": (0.181, 0.843, 279),
    "whether+when": (0.898, 0.867, 263),
    "all": (0.909, 0.878, 291),
}
#: Input ablation: the extra inputs each run turns off (a run is skipped when the base has none of them on).
INPUT_ABLATIONS = {
    "without window": ("window_features",),
    "without path (and window)": ("path_features", "window_features"),
    "without ahead": ("ahead_features",),
    "without relative": ("relative_features",),
    "the paper's inputs": tuple(EXTRA_INPUTS),
}
PAPER_TYPE_SHARES = {"train": (0.469, 0.208, 0.322), "test": (0.452, 0.229, 0.322)}


@dataclass
class Budget:
    epochs: int = 3
    max_train: int = 1000
    max_val: int = 300
    max_test: int | None = None  # test pairs per run (seeded subsample, the same for every variant)
    seed: int = 0


def _subsample(samples: Samples, n: int, seed: int) -> Samples:
    if len(samples) <= n:
        return samples
    return samples.subset(np.sort(np.random.default_rng(seed).choice(len(samples), n, replace=False)))


def ablated(cfg: TrainConfig, ablation: str) -> TrainConfig:
    if ablation == "zscore":
        return replace(cfg, model=replace(cfg.model, normalization="zscore"))
    if ablation == "no_rotation":
        return replace(cfg, random_rotation=False)
    if ablation == "no_ci":
        return replace(cfg, model=replace(cfg.model, coordinate_invariance=False))
    return cfg


class Runner:
    """Trains and tests one configuration at a time, with the data loaded once."""

    def __init__(self, cache: Path, base: TrainConfig, budget: Budget, work: Path, log: Callable[[str], None]):
        self.base, self.budget, self.work, self.log = base, budget, work, log
        self.scenarios = sorted(p.name for p in cache.iterdir() if p.is_dir() and any(p.glob("*.npz")))
        self.data = {
            s: {split: load_split(cache, [s], split) for split in ("train", "val", "test")} for s in self.scenarios
        }
        self.runs: list[dict] = []

    def split(self, scenarios: list[str], split: str, cap: int | None) -> Samples:
        samples = Samples.concat([self.data[s][split] for s in scenarios])
        return samples if cap is None else _subsample(samples, cap, self.budget.seed)

    def run(
        self,
        name: str,
        cfg: TrainConfig,
        train_on: list[str],
        test_on: list[str],
        init=None,
        whether_from_when: bool = False,
        full: bool = False,
    ) -> dict:
        t0 = time.perf_counter()
        cfg = replace(cfg, epochs=self.budget.epochs, seed=self.budget.seed)
        result = train(
            self.split(train_on, "train", self.budget.max_train),
            self.split(train_on, "val", self.budget.max_val),
            cfg,
            self.work / name,
            progress=False,
            init=init,
            whether_from_when=whether_from_when,
            full_eval=full,
        )
        model = result.best.model
        test_set = self.split(test_on, "test", self.budget.max_test)
        test = evaluate(model, test_set, whether_from_when=whether_from_when, types=full)
        record = {
            "name": name,
            "best_epoch": result.best_epoch,
            "seconds": round(time.perf_counter() - t0, 1),
            "test": test,
            "model": model,
            "type_names": result.best.type_names,
            "whether_threshold": model.cfg.whether_threshold,  # fitted on validation by presets off the base rate
        }
        if full:
            record["train_types"] = evaluate(model, self.split(train_on, "train", self.budget.max_train))
        self.runs.append({k: v for k, v in record.items() if k != "model"})
        self.log(
            f"{name}: whether {_f(test['whether_acc'])} when {_f(test['when_iou_acc'])} "
            f"(epoch {result.best_epoch}, {record['seconds']:.0f} s)"
        )
        return record


def run_experiments(
    cache: Path,
    out: Path,
    budget: Budget,
    command: str,
    work: Path,
    log: Callable[[str], None] = print,
    base: TrainConfig | None = None,
) -> dict:
    """Run everything, write the raw numbers beside ``out`` as JSON, then the report into its section of
    ``out`` (between ``<!-- experiments:begin -->`` and ``<!-- experiments:end -->``; the rest of the file
    is kept, and a file without those markers gets the section appended).

    ``base`` is the configuration every run starts from (default: the ``small`` preset).
    """
    t0 = time.perf_counter()
    base = base or preset("small")
    runner = Runner(cache, base, budget, work, log)
    S = runner.scenarios
    if len(S) < 2:  # Transfer would train on the scenario it tests
        raise DataError(f"{cache}: experiments test transfer to an unseen scenario; label at least two scenarios")
    grid: dict = {v: {s: {} for s in S} for v in VARIANTS}
    for variant in VARIANTS:
        cfg = replace(base, model=replace(base.model, variant=variant))
        for s in S:
            others = [o for o in S if o != s]
            grid[variant][s]["Single"] = runner.run(f"{variant}-single-{short_name(s)}", cfg, [s], [s])["test"]
            transfer = runner.run(f"{variant}-transfer-{short_name(s)}", cfg, others, [s])
            grid[variant][s]["Transfer"] = transfer["test"]
            grid[variant][s]["Finetune"] = runner.run(
                f"{variant}-finetune-{short_name(s)}", cfg, [s], [s], init=transfer["model"]
            )["test"]
    ft = next((s for s in S if short_name(s) == "FT"), S[0])  # the paper's ablation scenario, where cached
    mixed = replace(base, model=replace(base.model, variant="mixed"))
    ablation_ft: dict = {setting: {"ours": grid["mixed"][ft][setting]} for setting in SETTINGS}
    others = [o for o in S if o != ft]
    for ab in ABLATIONS:
        cfg = ablated(mixed, ab)
        ablation_ft["Single"][ab] = runner.run(f"ft-single-{ab}", cfg, [ft], [ft])["test"]
        transfer = runner.run(f"ft-transfer-{ab}", cfg, others, [ft])
        ablation_ft["Transfer"][ab] = transfer["test"]
        ablation_ft["Finetune"][ab] = runner.run(f"ft-finetune-{ab}", cfg, [ft], [ft], init=transfer["model"])["test"]
    ablation_all: dict = {v: {} for v in VARIANTS}
    full_run = None
    for variant in VARIANTS:
        cfg = replace(base, model=replace(base.model, variant=variant))
        for ab in (*ABLATIONS, "ours"):
            record = runner.run(f"all-{variant}-{ab}", ablated(cfg, ab), S, S, full=(variant, ab) == ("mixed", "ours"))
            ablation_all[variant][ab] = record["test"]
            if (variant, ab) == ("mixed", "ours"):
                full_run = record
    tasks: dict = {"all": {**full_run["test"], "best_epoch": full_run["best_epoch"]}}
    for task, kept in TASKS.items():
        weights = LossWeights(**{k: (v if k in kept else 0.0) for k, v in LossWeights().to_dict().items()})
        record = runner.run(
            f"all-tasks-{task.replace(' ', '_').replace('+', '_')}",
            replace(mixed, weights=weights),
            S,
            S,
            whether_from_when=task == "when only",
        )
        tasks[task] = {**record["test"], "best_epoch": record["best_epoch"]}
    inputs: dict = {"all": {**full_run["test"], "best_epoch": full_run["best_epoch"]}}
    for name, flags in INPUT_ABLATIONS.items():
        if not any(getattr(mixed.model, f) for f in flags):
            continue
        cfg = replace(mixed, model=replace(mixed.model, **dict.fromkeys(flags, False)))
        record = runner.run(f"all-inputs-{'_'.join(re.findall(r'[a-z]+', name))}", cfg, S, S)
        inputs[name] = {**record["test"], "best_epoch": record["best_epoch"]}
    types = {
        "names": full_run["type_names"],
        "train": named_shares(full_run["train_types"], full_run["type_names"]),
        "test": named_shares(full_run["test"], full_run["type_names"]),
        "confident_share": full_run["test"]["confident_share"],
        "rotation_agreement": full_run["test"]["rotation_agreement"],
    }
    results = {
        "command": command,
        "budget": asdict(budget),
        "base_config": base.to_dict(),
        "scenarios": S,
        "wall_seconds": round(time.perf_counter() - t0, 1),
        "grid": grid,
        "ablation_scenario": ft,
        "ablation_ft": ablation_ft,
        "whether_rule": whether_rule([run["whether_threshold"] for run in runner.runs]),
        "naming_rule": NAMING_RULE,
        "ablation_all": ablation_all,
        "tasks": tasks,
        "inputs": inputs,
        "types": types,
        "runs": runner.runs,
        "counts": {s: {k: len(v) for k, v in runner.data[s].items()} for s in S},
    }
    with atomic_write(out.with_suffix(".json"), "w") as fh:  # first: the numbers survive a report that fails
        fh.write(json.dumps(results, indent=1, default=float) + "\n")
    write_results_section(out, "experiments", render(results))
    return results


#: The first naming rule, which a results file that records none used (docs/RESULTS.json, 2026-12-14); with
#: it, such a file still renders as what it is.
OLD_NAMING_RULE = (
    "Yielding: smallest mean distance; Caution: smallest mean relative speed of the rest; Noticing: the remaining one"
)


def whether_rule(thresholds: list[float]) -> str:
    """How the report's runs decided "interacting": at 0.5, or at thresholds fitted on validation (a preset
    that trains off the true base rate, as ``small``, fits one per run)."""
    if all(t == 0.5 for t in thresholds):
        return "p_whether > 0.5"
    fitted = f"{min(thresholds):.2f}-{max(thresholds):.2f}"
    return f"p_whether above each run's threshold, fitted on its validation pairs ({fitted})"


def _f(x: float | None) -> str:
    return "-" if x is None else f"{x:.3f}"


def _pair(m: dict) -> str:
    return f"{_f(m.get('when_iou_acc'))} / {_f(m.get('whether_acc'))}"


def _paper_pair(p: tuple[float | None, float | None] | None) -> str:
    return "n/a" if p is None else f"{_f(p[0])} / {_f(p[1])}"


def _extra_inputs(model: dict) -> str:
    """The small preset's inputs beyond the paper's, as the report names them."""
    extra = [name for key, name in EXTRA_INPUTS.items() if model.get(key)]
    return f"; {', '.join(extra)} features" if extra else ""


def render(r: dict) -> str:
    """The report: header with command/budget/wall time, then the five tables with the paper's numbers."""
    parts = (_header, _st_block_table, _preprocessing_tables, _multitask_table, _types_table, _inputs_table)
    return "\n".join(line for part in parts for line in part(r)) + "\n"


def _header(r: dict) -> list[str]:
    b, m = r["budget"], r["base_config"]["model"]
    tested = "the whole test split" if b["max_test"] is None else f"at most {b['max_test']} test pairs"
    return [
        "# IDE-Net experiments: our reproduction beside the paper",
        "",
        f"Command: `{r['command']}`",
        "",
        f"Budget: every run trains {b['epochs']} epochs on at most {b['max_train']} randomly chosen training pairs "
        f"(seed {b['seed']}), keeps its best epoch by validation (whether acc + when IoU@0.6 acc) on at most "
        f"{b['max_val']} validation pairs, and is tested on "
        f"{tested}{'' if b['max_test'] is None else ' (seeded subsample, the same for every block)'}. "
        "Model: the `small` preset "
        f"(hidden {m['hidden']}, {m['heads']} heads, {m['blocks']} ST-Block{_extra_inputs(m)}), "
        f"lr {r['base_config']['lr']}, "
        f"batch {r['base_config']['batch_size']}, training crops of {r['base_config']['max_len']} steps; "
        "one thread per run on the shared 2-core CPU box. "
        f"The paper trains 250 epochs on all pairs with hidden 384 and 2 blocks. {len(r['runs'])} runs, wall time "
        f"{r['wall_seconds'] / 60:.1f} min.",
        "",
        "Split by recording (index % 10: 0 test, 1 validation, else train). Pairs per split: "
        + "; ".join(f"{short_name(s)} {c['train']}/{c['val']}/{c['test']}" for s, c in r["counts"].items())
        + " (train/val/test).",
        "",
        "Cells are **when IoU@0.6 acc / whether acc** (predicted window = longest run of steps with "
        f"p_when > 0.5; whether = {r.get('whether_rule', 'p_whether > 0.5')}, on labelled pairs). Paper values "
        "beside ours.",
        "",
    ]


def _st_block_table(r: dict) -> list[str]:
    S = r["scenarios"]
    lines = [
        "## 1. ST-Block comparison",
        "",
        "| Block | Setting | " + " | ".join(f"{short_name(s)} ours | {short_name(s)} paper" for s in S) + " |",
        "|---|---|" + "---|---|" * len(S),
    ]
    for v in VARIANTS:
        for setting in SETTINGS:
            cells = []
            for s in S:
                k = PAPER_SCENARIOS.index(short_name(s)) if short_name(s) in PAPER_SCENARIOS else None
                paper = PAPER_ST_BLOCK[v][setting][k] if k is not None else None
                cells += [_pair(r["grid"][v][s][setting]), _paper_pair(paper)]
            lines.append(f"| {v} | {setting} | " + " | ".join(cells) + " |")
    return lines


def _preprocessing_tables(r: dict) -> list[str]:
    cols = (*ABLATIONS, "ours")
    head = "| " + " | ".join(ABLATION_TITLES[c] for c in cols) + " |"
    on = short_name(r.get("ablation_scenario", "FT"))
    paper_on = "paper" if on == "FT" else "paper, which ablated FT only"
    lines = ["", "## 2. Preprocessing ablation", "", f"On {on}, mixed block (ours / {paper_on}):", ""]
    lines += ["| Setting " + head, "|---|" + "---|" * len(cols)]
    for setting in SETTINGS:
        row = r["ablation_ft"][setting]
        paper = PAPER_ABLATION_FT_MIXED[setting] if on == "FT" else [None] * len(cols)  # the paper ablated FT only
        cells = [f"{_pair(row[c])} ({_paper_pair(paper[i])})" for i, c in enumerate(cols)]
        lines.append(f"| {setting} | " + " | ".join(cells) + " |")
    lines += ["", "On all scenarios (ours / paper):", "", "| Block " + head, "|---|" + "---|" * len(cols)]
    for v in VARIANTS:
        row = r["ablation_all"][v]
        cells = [f"{_pair(row[c])} ({_paper_pair(PAPER_ABLATION_ALL[v][i])})" for i, c in enumerate(cols)]
        lines.append(f"| {v} | " + " | ".join(cells) + " |")
    return lines


def _multitask_table(r: dict) -> list[str]:
    epochs = r["budget"]["epochs"]
    lines = [
        "",
        "## 3. Multi-task ablation (all scenarios, mixed)",
        "",
        "With *when* only, a pair counts as interacting when its predicted window exists (as in the paper).",
        "",
        "| Tasks | Whether acc | When acc | Best epoch | Paper whether / when / best epoch (of ~300) |",
        "|---|---|---|---|---|",
    ]
    for task in (*TASKS, "all"):
        t, p = r["tasks"][task], PAPER_TASKS[task]
        when = "-" if task == "whether only" else _f(t["when_iou_acc"])
        lines.append(
            f"| {task} | {_f(t['whether_acc'])} | {when} | {t['best_epoch']} of {epochs} | "
            f"{_f(p[0])} / {_f(p[1])} / {p[2]} |"
        )
    return lines


def _types_table(r: dict) -> list[str]:
    ty = r["types"]
    names = list(ty["train"])
    paper = dict(zip(("Noticing", "Yielding", "Caution"), zip(*PAPER_TYPE_SHARES.values(), strict=True), strict=True))
    return [
        "",
        "## 4. Types: shares over predicted-window steps and confidence (all scenarios, mixed)",
        "",
        f"Types are named by their signature on the training pairs ({r.get('naming_rule', OLD_NAMING_RULE)}).",
        "",
        "| | " + " | ".join(names) + " |",
        "|---|" + "---|" * len(names),
        "| Train | " + " | ".join(_f(ty["train"][n]) for n in names) + " |",
        "| Test | " + " | ".join(_f(ty["test"][n]) for n in names) + " |",
        "| Paper train / test | "
        + " | ".join(f"{paper[n][0]:.3f} / {paper[n][1]:.3f}" if n in paper else "n/a" for n in names)
        + " |",
        "",
        f"Window steps with top type probability > 0.9: {_f(ty['confident_share'])} (paper: > 0.995). "
        f"Per-step type agreement under two random rotations: {_f(ty['rotation_agreement'])}.",
    ]


def _inputs_table(r: dict) -> list[str]:
    epochs = r["budget"]["epochs"]
    lines = [
        "",
        "## 5. Input ablation (all scenarios, mixed)",
        "",
        f"The base model's inputs beyond the paper's{_extra_inputs(r['base_config']['model']) or ': none'}; "
        "each row turns some off.",
        "",
        "| Inputs | Whether acc | When acc | Best epoch |",
        "|---|---|---|---|",
    ]
    for name, t in r["inputs"].items():
        lines.append(f"| {name} | {_f(t['whether_acc'])} | {_f(t['when_iou_acc'])} | {t['best_epoch']} of {epochs} |")
    return lines
