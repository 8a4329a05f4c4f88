"""The no-learning baselines on pairs with known answers: decisions, windows, the fit, the table, the command."""

from __future__ import annotations

import json

import numpy as np
import pytest
from idenet_cli.main import _register, app
from typer.testing import CliRunner

from idenet_infer.files import write_results_section
from idenet_infer.tracks import tracks_from_columns
from idenet_train.baselines import (
    Decisions,
    StandstillParams,
    as_predictions,
    baseline_table,
    fit_standstill,
    longest_runs,
    rules_no_map,
    standstill,
    window_input,
)
from idenet_train.checkpoint import load_checkpoint
from idenet_train.dataset import Samples, label_recording, save_samples
from idenet_train.evaluate import length_bins, longest_run, predicted_windows, reflect
from idenet_train.labels import NOT_SURE, RULE_NONE, RULE_STOP, LabelConfig
from idenet_train.model import IDENet, ModelConfig
from tests import scenes
from tests.synthetic_samples import make_samples


def _car(x, y, vx, vy) -> np.ndarray:
    """[T,7] raw features of one car (heading along its velocity, +x while standing)."""
    T = len(x)
    speed = np.hypot(vx, vy)
    c = np.where(speed > 0, vx / np.where(speed > 0, speed, 1), 1.0)
    s = np.where(speed > 0, vy / np.where(speed > 0, speed, 1), 0.0)
    return np.stack([x, y, vx, vy, c, s, np.full(T, 1.8)], axis=1)


def _waiting_pair(
    passer_x: float = 8.0, passer_y0: float = -30.0, passer_standing: bool = False, wait_steps: int = 50, off: int = 1
) -> np.ndarray:
    """Car 0 stands at the origin facing +x for ``wait_steps``, then drives off east (``off`` -1: west) at
    5 m/s; car 1 drives north along x = ``passer_x`` at 10 m/s (1 m a step) from ``passer_y0``, or stands at
    (6, 0)."""
    T = 70
    k = np.arange(T, dtype=float)
    moving = k >= wait_steps
    v = np.where(moving, 5.0 * off, 0.0)
    a = _car(np.where(moving, 0.5 * off * (k - wait_steps), 0.0), np.zeros(T), v, np.zeros(T))
    if passer_standing:
        b = _car(np.full(T, 6.0), np.zeros(T), np.zeros(T), np.zeros(T))
    else:
        b = _car(np.full(T, passer_x), passer_y0 + k, np.zeros(T), np.full(T, 10.0))
    return np.stack([a, b], axis=1).astype(np.float32)


def _samples(pairs: list[np.ndarray], whether, start, end, rules, scenario="DR_USA_Intersection_MA") -> Samples:
    n = len(pairs)
    lengths = [len(p) for p in pairs]
    return Samples(
        features=np.concatenate(pairs),
        offsets=np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64),
        whether=np.array(whether, np.int8),
        when_start=np.array(start, np.int32),
        when_end=np.array(end, np.int32),
        rules=np.array(rules, np.int8),
        ttc_whether=np.zeros(n, np.int8),
        ttc_start=np.full(n, -1, np.int32),
        ttc_end=np.full(n, -1, np.int32),
        track_ids=np.array([[str(2 * i), str(2 * i + 1)] for i in range(n)]),
        first_frame=np.ones(n, np.int64),
        scenario=np.full(n, scenario),
        recording=np.full(n, "vehicle_tracks_002"),
    )


@pytest.fixture(scope="module")
def waits() -> Samples:
    """A wait with a passer ahead (positive, stop rule, window 8-32: within 20 m of the 10 m x 4 m box from
    step 8, in it at steps 28-32), a passer behind (negative), a passer ahead during a 1.5 s stop, after
    which the car turns away (negative) and a wait behind a standing car (negative: a queue)."""
    pairs = [
        _waiting_pair(),
        _waiting_pair(passer_x=-8.0),
        _waiting_pair(passer_y0=-15.0, wait_steps=15, off=-1),
        _waiting_pair(passer_standing=True, wait_steps=70),
    ]
    return _samples(
        pairs, [1, 0, 0, 0], [8, -1, -1, -1], [32, -1, -1, -1], [RULE_STOP, RULE_NONE, RULE_NONE, RULE_NONE]
    )


def test_longest_runs_are_the_sdks_windows_pair_by_pair():
    rng = np.random.default_rng(0)
    lengths = rng.integers(1, 30, 200)
    offsets = np.concatenate([[0], np.cumsum(lengths)])
    active = rng.random(offsets[-1]) < 0.6
    start, end = longest_runs(active, offsets)
    expected = [longest_run(active[offsets[i] : offsets[i + 1]]) for i in range(200)]
    assert list(zip(start.tolist(), end.tolist(), strict=True)) == expected
    # a run never spans two pairs, and ties go to the earliest run
    start, end = longest_runs(np.array([1, 1, 1, 0, 1], bool), np.array([0, 2, 5]))
    assert (start.tolist(), end.tolist()) == ([0, 0], [1, 0])


def test_a_pair_decided_not_interacting_has_no_window():
    d = Decisions(np.array([True, False]), np.array([3, 4]), np.array([9, 9]))
    assert d.windows == [(3, 9), (-1, -1)]


def test_rules_without_a_map_read_the_ttc_rule_and_leave_not_sure_pairs_out():
    s = make_samples(16, seed=0)
    d = rules_no_map(s)
    assert d.decided.tolist() == [i % 2 == 0 and i % 8 != 7 for i in range(16)]
    assert d.windows[0] == (int(s.ttc_start[0]), int(s.ttc_end[0])) == (11, 43)
    assert not d.decided[s.ttc_whether == NOT_SURE].any()


def test_window_input_finds_the_converging_pairs_with_the_graphs_windows():
    s = make_samples(16, seed=0)
    d = window_input(s)
    assert d.decided.tolist() == [i % 2 == 0 for i in range(16)]  # not-sure pair 7 is a parallel one
    assert d.windows[:4] == [(0, 25), (-1, -1), (0, 21), (-1, -1)]  # both start within 20 m of the point


def test_window_input_threshold_is_the_rules_3_seconds():
    for gap, expected in ((2.0, True), (4.0, False)):
        pair = label_recording(tracks_from_columns(scenes.crossing(ttc_gap_s=gap)), [], LabelConfig())
        assert window_input(pair).decided.tolist() == [expected]


def test_window_input_and_standstill_are_mirror_invariant(waits):
    s = make_samples(16, seed=3)
    for samples in (s, waits):
        for method in (window_input, standstill):
            a, b = method(samples), method(reflect(samples))
            assert a.decided.tolist() == b.decided.tolist() and a.windows == b.windows


def test_reflect_negates_y_vy_and_sin_psi_only():
    s = make_samples(4)
    r = reflect(s)
    assert np.array_equal(r.features[..., [1, 3, 5]], -s.features[..., [1, 3, 5]])
    assert np.array_equal(r.features[..., [0, 2, 4, 6]], s.features[..., [0, 2, 4, 6]])
    assert np.array_equal(reflect(r).features, s.features)


def test_standstill_finds_the_wait_with_the_passer_ahead_and_its_window(waits):
    d = standstill(waits, StandstillParams(standing_s=3.0, depth_m=10.0, width_m=4.0))
    assert d.decided.tolist() == [True, False, False, True]  # the queue is a wait for the car ahead ...
    assert d.windows[0] == (8, 32)
    moving = standstill(waits, StandstillParams(standing_s=3.0, depth_m=10.0, width_m=4.0, other_moving=True))
    assert moving.decided.tolist() == [True, False, False, False]  # ... unless the other must move
    assert not window_input(waits).decided.any()  # no interval: the waiting car never arrives
    assert not rules_no_map(waits).decided.any()


def test_standstill_box_and_duration_bound_what_counts(waits):
    assert not standstill(waits, StandstillParams(standing_s=5.0)).decided[0]  # 5.0 s is not longer than 5 s
    assert not standstill(waits, StandstillParams(depth_m=7.0)).decided[0]  # the passer is 8 m ahead
    assert not standstill(waits, StandstillParams(offset_m=9.0)).decided[0]
    assert standstill(waits, StandstillParams(standing_s=1.0)).decided.tolist() == [True, False, True, True]


def test_fit_picks_the_best_f1_on_training_pairs(waits):
    grid = {"standing_s": (1.0, 3.0), "depth_m": (7.0, 10.0), "width_m": (4.0,), "other_moving": (False, True)}
    params, rows = fit_standstill(waits, grid=grid)
    assert (params.standing_s, params.depth_m, params.other_moving) == (3.0, 10.0, True)
    assert len(rows) == 8
    best = max(rows, key=lambda r: r["f1"])
    assert (best["f1"], best["when_iou_acc"]) == (1.0, 1.0)
    assert min(r["f1"] for r in rows) == 0.0  # a 7 m box never sees the passer


@pytest.mark.parametrize(
    ("grid", "message"),
    [({"depth": (1.0,)}, "unknown standstill parameter(s) depth"), (None, "no samples to fit")],
)
def test_fit_refuses_bad_input_in_one_line(waits, grid, message):
    samples = waits if grid else waits.subset(np.zeros(0, np.int64))
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        fit_standstill(samples, grid=grid)


def test_hard_predictions_give_back_the_windows():
    s = make_samples(16, seed=1)
    d = window_input(s)
    preds = as_predictions(s, d)
    assert predicted_windows(preds) == d.windows
    assert (preds.p_whether > 0.5).tolist() == d.decided.tolist()


def test_length_bins_count_and_score_labelled_pairs():
    s = make_samples(16, seed=0, min_len=20, max_len=60)
    lengths = np.diff(s.offsets)
    decided = s.whether == 1
    decided[0] = not decided[0]
    bins = length_bins(s, decided, edges=(0, 40))
    labelled = s.whether != NOT_SURE
    assert bins["<40"]["n"] + bins["40+"]["n"] == labelled.sum() == 14
    wrong_bin = "<40" if lengths[0] < 40 else "40+"
    assert bins[wrong_bin]["whether_acc"] == pytest.approx(1 - 1 / bins[wrong_bin]["n"])


def test_baseline_table_scores_every_method_with_the_same_metrics(waits):
    s = Samples.concat([make_samples(16, seed=0), waits])
    model = IDENet(ModelConfig(hidden=16, heads=2, blocks=1))
    table = baseline_table(s, model, StandstillParams(standing_s=3.0, depth_m=10.0, width_m=4.0, other_moving=True))
    methods = table["methods"]
    assert list(methods) == ["rules_no_map", "window_input", "standstill", "network"]
    # the TTC rule finds the 8 converging positives, not the wait: 8 of 9 positives
    assert methods["rules_no_map"]["every_pair"]["recall"] == pytest.approx(8 / 9)
    assert methods["rules_no_map"]["every_pair"]["sources"]["stop"]["recall"] == 0.0
    assert methods["standstill"]["every_pair"]["f1"] == 1.0
    assert methods["standstill"]["every_pair"]["sources"]["stop"] == {
        "n_positive": 1,
        "recall": 1.0,
        "when_iou_acc": 1.0,
    }
    assert methods["standstill"]["balanced"]["whether_acc"] == 1.0
    extras = table["network"]
    assert 0.0 <= extras["mirror"]["decision_agreement"] <= 1.0 and extras["calibration"]["ece"] is not None
    assert set(methods["network"]["every_pair"]["length_bins"]) == {"<50", "50-200", "200-400", "400+"}


def test_results_section_is_replaced_and_the_rest_kept(tmp_path):
    path = tmp_path / "RESULTS.md"
    path.write_text("# Results\n\nby hand\n")
    write_results_section(path, "transfer", "first")
    write_results_section(path, "transfer", "second")
    text = path.read_text()
    assert text == "# Results\n\nby hand\n\n<!-- transfer:begin -->\nsecond\n<!-- transfer:end -->\n"


@pytest.fixture(scope="module")
def cache(tmp_path_factory, waits):
    root = tmp_path_factory.mktemp("labels")
    for scenario, seed in (("DR_USA_Roundabout_FT", 0), ("DR_USA_Intersection_MA", 10)):
        for k, recording in enumerate(("vehicle_tracks_000", "vehicle_tracks_001", "vehicle_tracks_002")):
            s = make_samples(8, seed=seed + k, min_len=12, max_len=24, scenario=scenario, recording=recording)
            extra = waits.subset(np.arange(len(waits)))
            extra.scenario[:], extra.recording[:] = scenario, recording
            save_samples(Samples.concat([s, extra]), root / scenario / f"{recording}.npz")
    return root


def _cli(*args):
    _register()
    return CliRunner().invoke(app, list(args))


def test_evaluate_baselines_without_a_checkpoint_prints_and_writes_the_table(cache, tmp_path):
    out, md = tmp_path / "b.json", tmp_path / "RESULTS.md"
    result = _cli("evaluate", "--baselines", "--data", str(cache), "--json", str(out), "--refit", "--results", str(md))
    assert result.exit_code == 0, result.output
    table = json.loads(out.read_text())["baselines"]
    assert table["methods"]["standstill"]["every_pair"]["sources"]["stop"]["recall"] == 1.0
    assert table["standstill_fit"]["scenarios"] == ["DR_USA_Intersection_MA", "DR_USA_Roundabout_FT"]
    assert "| standstill heuristic + window input |" in result.output
    assert "<!-- baselines-test:begin -->" in md.read_text()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["evaluate", "--data", "{cache}"], "give a checkpoint, or --baselines"),
        (["evaluate", "x.pt", "--data", "{cache}", "--refit"], "--refit and --results go with --baselines"),
        (["evaluate", "--baselines", "--data", "{cache}", "--scenario", "XX"], "scenario 'XX' is not in"),
        (["evaluate", "missing.pt", "--baselines", "--data", "{cache}"], "no such checkpoint"),
    ],
)
def test_evaluate_mistakes_give_one_line_errors(cache, args, message):
    result = _cli(*[a.format(cache=cache) for a in args])
    assert result.exit_code == 1  # bad input (cli/_exit.py)
    assert message in result.output and "Traceback" not in result.output


def test_transfer_tool_trains_on_four_and_scores_the_fifth(cache, tmp_path):
    from tools.transfer import main

    md = tmp_path / "RESULTS.md"
    code = main(
        [
            "--data",
            str(cache),
            "--heldout",
            "MA",
            "--out",
            str(tmp_path / "runs"),
            "--epochs",
            "1",
            "--finetune-epochs",
            "1",
            "--finetune-lr",
            "5e-4",
            "--finetune-seed",
            "3",
            "--recordings",
            "1",
            "--results",
            str(md),
            "--section",
            "two-stage",
            "--title",
            "Two stages",
        ]
    )
    assert code == 0
    # the shipped recipe's two stages: the fine-tune starts from the first stage's best checkpoint
    stage1 = tmp_path / "runs" / "MA" / "stage1" / "best.pt"
    stage2 = load_checkpoint(tmp_path / "runs" / "MA" / "best.pt")
    assert stage2.data["init"] == str(stage1)
    assert stage2.train_config["lr"] == 5e-4 and stage2.train_config["seed"] == 3
    run = json.loads((tmp_path / "runs" / "MA" / "transfer.json").read_text())
    assert run["recipe"] == {"init": str(stage1), "epochs": 1, "lr": 5e-4, "seed": 3}
    assert run["trained_on"] == ["DR_USA_Roundabout_FT"] and run["heldout"] == "DR_USA_Intersection_MA"
    assert run["standstill_fit"]["scenarios"] == ["DR_USA_Roundabout_FT"]
    assert set(run["methods"]) == {"rules_no_map", "window_input", "standstill", "network"}
    text = md.read_text()
    assert "<!-- two-stage:begin -->\n## Two stages\n" in text and "held out MA, trained on FT" in text
    assert main(["--data", str(cache), "--heldout", "XX"]) == 1
    assert main(["--data", str(cache), "--heldout", "MA", "--finetune-epochs", "-1"]) == 1


def test_transfer_tool_fine_tunes_again_from_the_kept_first_stage_when_the_second_was_stopped(cache, tmp_path):
    from idenet_train.checkpoint import save_checkpoint
    from tools.transfer import main

    runs = tmp_path / "runs"
    args = ["--data", str(cache), "--heldout", "MA", "--out", str(runs), "--epochs", "1", "--finetune-epochs", "1"]
    assert main([*args, "--recordings", "1"]) == 0
    stage1, best = runs / "MA" / "stage1" / "best.pt", runs / "MA" / "best.pt"
    first = stage1.stat().st_mtime_ns
    stopped = load_checkpoint(best)
    stopped.metrics = {"val": stopped.metrics["val"], "epoch": 1}  # as written after an epoch, before finalize
    save_checkpoint(best, stopped)
    assert main([*args, "--recordings", "1"]) == 0
    assert stage1.stat().st_mtime_ns == first  # the finished first stage is kept
    again = load_checkpoint(best)
    assert "val_before_offset" in again.metrics and again.data["init"] == str(stage1)


def test_transfer_tool_first_stage_alone_reuses_the_kept_heuristic_fit_and_summarises_the_held_out_scenarios(
    cache, tmp_path
):
    from tools.transfer import main

    runs, md = tmp_path / "runs", tmp_path / "RESULTS.md"
    args = ["--data", str(cache), "--out", str(runs), "--epochs", "1", "--finetune-epochs", "0"]
    args += ["--recordings", "1", "--results", str(md)]
    assert main([*args, "--heldout", "MA"]) == 0
    assert not (runs / "MA" / "stage1").exists()  # --finetune-epochs 0: the first stage alone, into OUT/X
    kept = runs / "MA" / "standstill.json"
    record = json.loads(kept.read_text())
    assert record["fit"]["scenarios"] == ["DR_USA_Roundabout_FT"]
    record["params"]["standing_s"] = 99.0  # a kept fit is read, not refitted
    kept.write_text(json.dumps(record))
    assert main([*args, "--heldout", "MA", "--heldout", "FT"]) == 0
    assert json.loads((runs / "MA" / "transfer.json").read_text())["standstill_params"]["standing_s"] == 99.0
    assert json.loads((runs / "FT" / "standstill.json").read_text())["fit"]["scenarios"] == ["DR_USA_Intersection_MA"]
    text = md.read_text()
    assert "| held out | rules without a map (TTC rule) |" in text
    rows = [line for line in text.splitlines() if line.startswith(("| MA |", "| FT |", "| mean of", "| pooled |"))]
    assert len(rows) == 4 and all(line.count("|") == 7 for line in rows)
    cell = [float(r.split(" | ")[4]) for r in rows[:3]]
    assert cell[2] == pytest.approx((cell[0] + cell[1]) / 2, abs=1e-3)
    # the pooled row scores every held-out pair once: F1 from the runs' summed counts
    ma, ft = (
        json.loads((runs / x / "transfer.json").read_text())["methods"]["network"]["every_pair"] for x in ("MA", "FT")
    )
    tp, fp, fn = (ma[k] + ft[k] for k in ("tp", "fp", "fn"))
    assert rows[-1].split(" | ")[4] == f"{2 * tp / (2 * tp + fp + fn):.3f}"
    # ... while its inputs are the same: another training recording (a larger subset, new labels) refits
    record["inputs"]["files"].append("DR_USA_Roundabout_FT/vehicle_tracks_099.npz:1")
    kept.write_text(json.dumps(record))
    assert main([*args, "--heldout", "MA"]) == 0
    assert json.loads(kept.read_text())["params"]["standing_s"] != 99.0


def test_calibration_folds_tool_calibrates_each_recording_by_a_fit_without_it():
    from tools.calibration_folds import cross_fitted, fit, main, score

    rng = np.random.default_rng(0)

    def part(n: int, slope: float) -> tuple[np.ndarray, np.ndarray]:
        logit = rng.normal(0, 2, n)
        return logit, (rng.uniform(0, 1, n) < 1 / (1 + np.exp(-(slope * logit - 1)))).astype(np.int64)

    calibrate = fit([part(40000, 2.0)])
    (logit, labels), (logit_other, labels_other) = part(40000, 2.0), part(40000, 0.7)
    same, other = score(calibrate(logit), labels, 100), score(calibrate(logit_other), labels_other, 100)
    assert same["largest_gap"] < 0.03 and not same["bins_off"]  # the truth the map was fitted on
    assert other["largest_gap"] > 0.1 and other["bins_off"]  # recordings whose rates differ
    # two recordings of different truths: each calibrated by the other's fit is off, in-sample is not
    a, b = part(20000, 2.0), part(20000, 0.7)
    both = (np.r_[a[0], b[0]], np.r_[a[1], b[1]])
    recording = np.repeat(["a", "b"], 20000)
    crossed = cross_fitted(both, recording, None, 200)
    np.testing.assert_allclose(crossed[20000:], fit([a])(b[0]))
    assert score(crossed, both[1], 100)["largest_gap"] > 0.1
    assert score(fit([both])(both[0]), both[1], 100)["largest_gap"] < 0.05
    assert score(np.full(10, 0.5), np.ones(10, np.int64), 100)["largest_gap"] is None  # no bin large enough
    assert main(["--data", "nowhere"]) == 1
    assert main(["--isotonic-bins", "-1"]) == 1
    assert main(["--train-every", "0"]) == 1


def test_whether_calibration_with_no_isotonic_bins_is_platt_scaling_alone():
    from types import SimpleNamespace

    from idenet_train.evaluate import calibrated_whether, fit_whether_calibration
    from tools.calibration_folds import fit

    rng = np.random.default_rng(1)
    logit = rng.normal(0, 2, 20000)
    labels = SimpleNamespace(whether=(rng.uniform(0, 1, 20000) < 1 / (1 + np.exp(-(0.5 * logit + 1)))).astype(int))
    platt = fit_whether_calibration(labels, logit, isotonic_bins=0)
    assert platt["whether_knots"] == [] and platt["whether_values"] == []
    assert platt["whether_scale"] == pytest.approx(0.5, abs=0.05) and platt["whether_bias"] == pytest.approx(1, abs=0.1)
    coarse, fine = (fit_whether_calibration(labels, logit, bins) for bins in (2000, 200))
    assert len(coarse["whether_knots"]) == 12 and len(fine["whether_knots"]) == 102  # 10 and 100 bins, ends 0 and 1
    np.testing.assert_allclose(fit([(logit, labels.whether)], 0)(logit), calibrated_whether(logit, platt))


def test_transfer_summary_leaves_out_an_f1_that_does_not_exist():
    from tools.transfer import summary_markdown

    def table(heldout: str, counts: dict[str, tuple[int, int, int]]) -> dict:
        def f1(tp: int, fp: int, fn: int) -> float | None:
            return 2 * tp / (2 * tp + fp + fn) if tp + fp + fn else None

        return {
            "heldout": heldout,
            "methods": {
                m: {"every_pair": dict(zip(("tp", "fp", "fn"), c, strict=True), f1=f1(*c))} for m, c in counts.items()
            },
        }

    tables = [
        table("DR_USA_Roundabout_FT", {"rules_no_map": (5, 0, 5), "network": (9, 1, 1)}),
        table("DR_USA_Intersection_MA", {"rules_no_map": (0, 0, 0), "network": (0, 2, 0)}),  # no positive
    ]
    rows = {line.split(" | ")[0][2:]: line.split(" | ")[1:] for line in summary_markdown(tables).splitlines()[2:]}
    assert rows["FT"] == ["0.667", "0.900", "+0.233 |"]
    assert rows["MA"] == ["n/a", "0.000", "n/a |"]
    assert rows["mean of the scenarios"] == ["0.667", "0.450", "-0.217 |"]  # the rule's mean has FT alone
    assert rows["pooled"] == ["0.667", f"{18 / 22:.3f}", f"{18 / 22 - 2 / 3:+.3f} |"]  # network: 9 tp, 3 fp, 1 fn


def test_wait_rates_tool_counts_the_flagged_waits_and_a_models_calls_on_them(waits):
    from tools.wait_rates import wait_row
    from tools.wait_rates import waits as flagged_waits

    flagged = flagged_waits(waits)
    # the wait with a passer ahead and the queue behind a standing car are waits; the passer behind and
    # the 1.5 s stop are not
    assert flagged.tolist() == [True, False, False, True]
    row = wait_row(waits, flagged, decided=np.array([True, True, True, False]))
    assert row == {"waits": 2, "positive_share": 0.5, "recall": 1.0, "negatives_called": 0.0}
    assert wait_row(waits, flagged, decided=np.ones(4, bool))["negatives_called"] == 1.0
    # a not-sure pair is no labelled wait; without waits there is no share
    unsure = waits.subset(np.arange(4))
    unsure.whether[3] = NOT_SURE
    assert wait_row(unsure, flagged) == {"waits": 1, "positive_share": 1.0}
    assert wait_row(waits, np.zeros(4, bool))["positive_share"] is None


def test_wait_rates_tool_refuses_a_missing_cache_in_one_line(tmp_path, capsys):
    from tools.wait_rates import main

    assert main(["--data", str(tmp_path / "nowhere")]) == 1
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1


def test_seed_spread_tool_tabulates_each_runs_validation_and_test_figures(tmp_path, capsys):
    from idenet_train.checkpoint import Checkpoint, save_checkpoint
    from idenet_train.model import PRESETS, IDENet
    from tools.seed_spread import main

    val = {"every_pair": {"f1": 0.871, "when_iou_acc": 0.943}}
    save_checkpoint(tmp_path / "best.pt", Checkpoint(IDENet(PRESETS["small"]), ["a", "b", "c"], metrics={"val": val}))
    scenarios = {f"DR_USA_{k}": {"f1": f} for k, f in (("Roundabout_SR", 0.5), ("Intersection_GL", 0.9))}
    every = {
        "precision": 0.8,
        "recall": 0.9,
        "f1": 0.847,
        "scenarios": scenarios,
        "sources": {"stop": {"recall": 0.75}},
        "when_iou_acc": 0.95,
        "calibration": {"ece": 0.012},
    }
    network = {"every_pair": every, "balanced": {"whether_acc": 0.97, "when_iou_acc": 0.95}}
    (tmp_path / "test.json").write_text(json.dumps({"baselines": {"methods": {"network": network}}}))
    (tmp_path / "tc.json").write_text(json.dumps({"names": {"agree": True}, "share_gap": {"gap": 0.031}}))
    run = f"s1={tmp_path / 'best.pt'}:{tmp_path / 'test.json'}:{tmp_path / 'tc.json'}"
    assert main(["--run", run]) == 0
    line = capsys.readouterr().out.splitlines()[2]
    assert line == (
        "| s1 | 0.871 / 0.943 | 0.800 | 0.900 | **0.847** | 0.900 / 0.500 | 0.750 | 0.950 | 0.970 / 0.950 | 0.012 "
        "| True / 0.031 |"
    )  # scenarios in the tables' order, GL before SR
    assert main(["--run", f"s1={tmp_path / 'missing.pt'}:{tmp_path / 'test.json'}"]) == 1


def _recording_with_followers(tmp_path, followers_stop: bool) -> Samples:
    """:func:`scenes.stop_and_pass` plus four cars on car 1's lane that, once it has gone, stop at its spot
    (or drive through), written as an INTERACTION recording without a map; its samples, as labelled."""
    scene = scenes.stop_and_pass(wait_s=5.0)
    knots_v = [6.0, 6.0, 0.0, 0.0, 6.0] if followers_stop else [6.0] * 5
    for k in range(4):
        start = 1 + (15 + 10 * k) * scenes.HZ  # after car 1's standstill (which ends at 8.2 s), one by one
        other = scenes._track(str(3 + k), start, (0.0, scene["y"][0]), np.pi / 2, [0, 1, 3, 5, 7], knots_v, 10.0)
        scene = {key: np.concatenate([scene[key], other[key]]) for key in scene}
    path = tmp_path / "recorded_trackfiles" / "DR_USA_Roundabout_FT" / "vehicle_tracks_000.csv.gz"
    path.parent.mkdir(parents=True, exist_ok=True)
    scenes.write_csv(scene, path)
    tracks = tracks_from_columns(scene)
    return label_recording(tracks, [], LabelConfig(), scenario=path.parent.name, recording="vehicle_tracks_000")


@pytest.mark.parametrize("followers_stop, rate", [(True, 1.0), (False, 0.0)])
def test_false_waits_tool_reads_the_spots_stop_rate_from_the_recording(tmp_path, followers_stop, rate):
    from tools.false_waits import longest_standstills, readings

    samples = _recording_with_followers(tmp_path, followers_stop)
    pair = samples.subset(np.flatnonzero((samples.track_ids == ["1", "2"]).all(axis=1)))
    rule = LabelConfig()
    standstill = longest_standstills(pair, rule.stop_positive_s, rule.stop_speed_mps)
    agent, first, end = standstill[0]
    # car 1's 5 s wait, plus the braking and pulling away below the stop speed (0.15 s each side)
    assert agent == 0 and (end - first) * 0.1 == pytest.approx(5.3)
    read = readings(pair, standstill, tmp_path, rule)
    assert read["spot_rate"][0] == rate  # the four followers pass its spot, heading north
    assert np.isinf(read["line_m"][0])  # no map: no stop line ahead
    assert read["queued"][0] == 0.0  # nobody stands ahead of it


def test_false_waits_tool_refuses_a_missing_cache_in_one_line(tmp_path, capsys):
    from tools.false_waits import main

    assert main(["--data", str(tmp_path / "nowhere")]) == 1
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1


def test_average_weights_tool_writes_the_mean_of_the_weights_and_refuses_what_cannot_be_averaged(tmp_path, capsys):
    from dataclasses import replace

    import torch

    from idenet_train.checkpoint import Checkpoint, load_checkpoint, save_checkpoint
    from idenet_train.model import PRESETS, IDENet
    from idenet_train.train import finalized
    from tools.average_weights import main

    names = ["Yielding", "Noticing", "Caution"]
    models = [IDENet(PRESETS["small"]) for _ in range(2)]  # two random starts: different weights
    paths = [tmp_path / f"{i}.pt" for i in range(2)]
    finished = {"val": {"f1": 0.9}, "val_before_offset": {"f1": 0.89}, "best_epoch": 4, "train_seconds": 60.0}
    for model, path in zip(models, paths, strict=True):
        save_checkpoint(path, Checkpoint(model, names, data={"scenarios": ["FT"]}, metrics=finished))
    assert main([*map(str, paths), "--out", str(tmp_path / "soup" / "best.pt")]) == 0
    soup = load_checkpoint(tmp_path / "soup" / "best.pt")
    key = "whether_head.0.weight"
    want = (models[0].state_dict()[key] + models[1].state_dict()[key]) / 2
    torch.testing.assert_close(soup.model.state_dict()[key], want, rtol=0, atol=1e-7)
    assert soup.type_names == names and soup.data["init"] == f"{paths[0]} + {paths[1]}"
    assert soup.metrics == {"val": {"f1": 0.9}} and not finalized(soup)  # stale until idenet train --finalize

    save_checkpoint(tmp_path / "other.pt", Checkpoint(models[1], ["Noticing", "Yielding", "Caution"]))
    wide = IDENet(replace(PRESETS["small"], hidden=16))
    save_checkpoint(tmp_path / "wide.pt", Checkpoint(wide, names))
    capsys.readouterr()
    for other, message in (("other.pt", "not averaged"), ("wide.pt", "another architecture"), ("no.pt", "no such")):
        assert main([str(paths[0]), str(tmp_path / other), "--out", str(tmp_path / "x.pt")]) == 1
        err = capsys.readouterr().err
        assert err.startswith("error: ") and message in err and err.count("\n") == 1
    assert not (tmp_path / "x.pt").exists()


def test_a_car_still_standing_when_the_pair_ends_does_not_stand_again_at_0_m() -> None:
    from tools.false_waits import next_standstill_m

    x = np.r_[np.zeros(20), np.arange(1.0, 21.0), np.full(15, 20.0), np.arange(21.0, 26.0)]  # stand, drive, stand
    standing = np.r_[np.ones(20, bool), np.zeros(20, bool), np.ones(15, bool), np.zeros(5, bool)]
    y = np.zeros_like(x)
    assert next_standstill_m(x, y, standing, 10) == 19.0  # from the first moving step (x = 1) to x = 20
    assert next_standstill_m(x, y, standing, 20) == 19.0
    assert next_standstill_m(x, y, standing, 45) == np.inf  # no standstill after the last one
    assert next_standstill_m(x, y, np.ones(60, bool), 10) == np.inf  # never moves again


def test_thresholds_per_group_are_each_groups_best_and_none_without_one() -> None:
    from tools.threshold_bounds import best_cut, f1, group_cuts, grouped_decisions

    whether = np.array([1, 0, 1, 0, 0, 0], np.int8)
    p = np.array([0.9, 0.35, 0.45, 0.2, 0.955, 0.1])
    groups = np.array(["a", "a", "a", "a", "b", "b"])  # b has no positive
    cuts = group_cuts(whether, p, groups)
    assert cuts["a"] == 0.35 and cuts["b"] == np.inf  # the lowest cut that calls both positives only; b: none
    assert f1(whether[groups == "b"], p[groups == "b"] > 0.96) == 0.0  # undefined F1 scores 0, no error
    decided = grouped_decisions(p, groups, cuts)
    assert decided.tolist() == [True, False, True, False, False, False]
    assert grouped_decisions(p, groups, {"a": 0.35}).tolist()[4:] == [False, False]  # no cut: nothing called
    assert best_cut(whether, p) == 0.35
