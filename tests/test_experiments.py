"""The experiments command end to end on a tiny synthetic cache with one epoch per run."""

from __future__ import annotations

import json

from idenet_train.dataset import save_samples
from idenet_train.experiments import Budget, run_experiments
from idenet_train.model import ModelConfig
from idenet_train.train import TrainConfig
from tests.synthetic_samples import make_samples


def test_experiments_write_every_table_with_paper_numbers_into_their_own_section(tmp_path):
    cache = tmp_path / "labels"
    for scenario, seed in (("DR_USA_Roundabout_FT", 0), ("DR_USA_Intersection_MA", 10)):
        for k, recording in enumerate(("vehicle_tracks_000", "vehicle_tracks_001", "vehicle_tracks_002")):
            save_samples(
                make_samples(8, seed=seed + k, min_len=10, max_len=16, scenario=scenario, recording=recording),
                cache / scenario / f"{recording}.npz",
            )
    model = ModelConfig(hidden=8, heads=2, blocks=1, relative_features=True, path_features=True, window_features=True)
    base = TrainConfig(model=model, batch_size=8, max_len=None)
    out = tmp_path / "RESULTS.md"
    out.write_text("## A section of another command\n\nkeep me\n")
    results = run_experiments(
        cache,
        out,
        Budget(epochs=1, max_train=8, max_val=4),
        "idenet experiments (test)",
        tmp_path / "work",
        log=lambda _: None,
        base=base,
    )
    text = out.read_text()
    assert text.startswith("## A section of another command\n\nkeep me\n\n<!-- experiments:begin -->\n# IDE-Net")
    for heading in (
        "## 1. ST-Block comparison",
        "## 2. Preprocessing ablation",
        "## 3. Multi-task ablation",
        "## 4. Types",
        "## 5. Input ablation",
    ):
        assert heading in text
    assert "0.878 / 0.909" in text  # the paper's mixed Finetune FT cell
    assert "| mixed | Finetune |" in text
    # the base has no ahead features, so that input ablation is skipped
    assert list(results["inputs"]) == [
        "all",
        "without window",
        "without path (and window)",
        "without relative",
        "the paper's inputs",
    ]
    assert "| the paper's inputs |" in text and "relative, path, window features" in text
    # 3 blocks x 2 scenarios x 3 settings + 9 FT ablations + 12 all-scenario runs + 3 task + 4 input ablations
    assert len(results["runs"]) == 18 + 9 + 12 + 3 + 4
    assert json.loads(out.with_suffix(".json").read_text())["budget"]["epochs"] == 1
    # what the report says of its runs is recorded with them: this base trains at the paper's balance, so
    # every run decides at 0.5; the ablation ran on FT; the types were named by today's rule
    from idenet_train.evaluate import NAMING_RULE

    assert {run["whether_threshold"] for run in results["runs"]} == {0.5}
    assert results["whether_rule"] == "p_whether > 0.5" and "whether = p_whether > 0.5," in text
    assert results["ablation_scenario"] == "DR_USA_Roundabout_FT" and results["naming_rule"] == NAMING_RULE
    assert "tested on the whole test split. Model:" in text


def test_the_decision_rule_names_fitted_thresholds_with_their_range():
    from idenet_train.experiments import whether_rule

    assert whether_rule([0.5, 0.5]) == "p_whether > 0.5"
    assert whether_rule([0.3, 0.28, 0.45]).endswith("fitted on its validation pairs (0.28-0.45)")


def test_the_committed_report_opens_with_what_render_makes_of_its_json():
    """docs/RESULTS.md's experiments section (the hand-written and other commands' sections follow it) is
    the render of docs/RESULTS.json."""
    from pathlib import Path

    from idenet_train.experiments import render

    docs = Path(__file__).resolve().parents[1] / "docs"
    generated = render(json.loads((docs / "RESULTS.json").read_text()))
    assert generated.startswith("# IDE-Net experiments") and "## 5. Input ablation" in generated
    report = (docs / "RESULTS.md").read_text()
    assert report.startswith(f"<!-- experiments:begin -->\n{generated.rstrip()}\n<!-- experiments:end -->\n")
    assert "## Baselines on every pair" in report  # the sections a rerun of `idenet experiments` keeps


def test_an_out_that_cannot_take_the_report_is_refused_before_any_run(tmp_path):
    from idenet_cli.main import _register, app
    from typer.testing import CliRunner

    cache = tmp_path / "labels"
    save_samples(make_samples(4, seed=0, scenario="DR_USA_Roundabout_FT"), cache / "DR_USA_Roundabout_FT" / "a.npz")
    binary = tmp_path / "report.md"
    binary.write_bytes(b"\xff\xfe\x00 not text")
    _register()
    for out, message in ((tmp_path, "is a folder"), (binary, "not a UTF-8 text file")):
        args = ["experiments", "--data", str(cache), "--out", str(out), "--work", str(tmp_path / "work")]
        result = CliRunner().invoke(app, args)
        assert result.exit_code == 1 and message in result.output and "Traceback" not in result.output
        assert not (tmp_path / "work").exists()


def _refused_before_any_run(tmp_path, recordings: tuple[str, ...], message: str) -> None:
    """``run_experiments`` on a cache of FT's ``recordings`` raises ``message`` and writes nothing."""
    import pytest

    from idenet_infer.layout import DataError

    cache = tmp_path / "labels"
    for k, recording in enumerate(recordings):
        save_samples(
            make_samples(8, seed=k, min_len=10, max_len=16, scenario="DR_USA_Roundabout_FT", recording=recording),
            cache / "DR_USA_Roundabout_FT" / f"{recording}.npz",
        )
    with pytest.raises(DataError, match=message):
        run_experiments(cache, tmp_path / "R.md", Budget(epochs=1, max_train=8, max_val=4), "t", tmp_path / "w", print)
    assert not (tmp_path / "w").exists() and not (tmp_path / "R.md").exists()


def test_a_cache_without_test_recordings_is_refused_before_any_run(tmp_path):
    _refused_before_any_run(tmp_path, ("vehicle_tracks_001", "vehicle_tracks_002"), "no test samples for FT")


def test_the_report_says_how_its_own_runs_decided_named_and_tested():
    """What a report's text claims comes from its results file: the threshold and naming rules it ran
    under, the scenario it ablated, whether its test split was subsampled."""
    from pathlib import Path

    from idenet_train.evaluate import NAMING_RULE
    from idenet_train.experiments import render

    old = json.loads((Path(__file__).resolve().parents[1] / "docs" / "RESULTS.json").read_text())
    assert "p_whether > 0.5" in render(old) and "Yielding: smallest mean distance" in render(old)  # as it ran
    new = dict(old, budget=dict(old["budget"], max_test=None), ablation_scenario="DR_USA_Intersection_MA")
    new.update(whether_rule="p_whether above each run's threshold", naming_rule=NAMING_RULE)
    text = render(new)
    assert "tested on the whole test split. Model:" in text and "seeded subsample" not in text
    assert "whether = p_whether above each run's threshold, on labelled pairs" in text
    assert f"({NAMING_RULE})" in text
    assert "On MA, mixed block (ours / paper, which ablated FT only):" in text
    ablation = text.split("## 2. Preprocessing ablation")[1].split("On all scenarios")[0]
    assert ablation.count("(n/a)") == 3 * 4  # no paper figures beside another scenario's


def test_a_cache_of_one_scenario_is_refused_before_any_run(tmp_path):  # its Transfer would train on itself
    recordings = ("vehicle_tracks_000", "vehicle_tracks_001", "vehicle_tracks_002")
    _refused_before_any_run(tmp_path, recordings, "label at least two scenarios")
