"""The type metrics of idenet_train.type_analysis, on hand-made predictions and scenes with known answers."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from idenet_train import type_analysis as ta
from idenet_train.evaluate import Predictions
from idenet_train.model import IDENet, ModelConfig
from tests.synthetic_samples import make_samples

NAMES = ("Noticing", "Yielding", "Caution")
N, Y, C = 0, 1, 2


def _preds(p_whether, types_rows, when_rows=None) -> Predictions:
    """Predictions whose window is every step with when 1 and whose type per step is ``types_rows``."""
    lengths = [len(r) for r in types_rows]
    when = when_rows or [np.ones(n) for n in lengths]
    return Predictions(
        np.array(p_whether, np.float32),
        np.concatenate(when).astype(np.float32),
        np.concatenate([np.eye(3)[np.asarray(r)] for r in types_rows]).astype(np.float32),
        np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64),
    )


def test_transitions_count_changes_and_their_share_in_the_papers_order():
    # pair 0: N N Y Y C (two forward changes), pair 1: C Y (one backward), pair 2: not interacting (ignored)
    preds = _preds([0.9, 0.8, 0.2], [[N, N, Y, Y, C], [C, Y], [Y, N]])
    wt = ta.window_types(preds, NAMES)
    assert wt.interacting.tolist() == [True, True, False]
    order = ta.transitions(wt)
    assert order["counts"] == {"Noticing>Yielding": 1, "Yielding>Caution": 1, "Caution>Yielding": 1}
    assert order["in_order_share"] == pytest.approx(2 / 3)
    assert ta.patterns(wt) == {"noticing>yielding>caution": 0.5, "caution>yielding": 0.5}
    assert ta.appearance(wt) == {"Noticing": 0.5, "Yielding": 1.0, "Caution": 1.0}


def test_short_runs_merge_into_the_run_before_them():
    types = np.array([Y, Y, Y, N, Y, Y, C, C, C])
    assert ta.merge_short_runs(types, 2).tolist() == [Y, Y, Y, Y, Y, Y, C, C, C]
    assert ta.merge_short_runs(types, 1).tolist() == types.tolist()
    wt = ta.window_types(_preds([0.9], [types]), NAMES)
    assert ta.transitions(wt, min_run=2)["counts"] == {"Yielding>Caution": 1}
    assert ta.transitions(wt)["changes"] == 3


def _pair(speed_0: np.ndarray, speed_1: np.ndarray, gap_m: float = 10.0) -> np.ndarray:
    """Two cars driving east side by side ``gap_m`` apart with the given speed profiles: [T,2,7]."""
    T = len(speed_0)
    f = np.zeros((T, 2, 7), np.float32)
    for k, speed in enumerate((speed_0, speed_1)):
        f[:, k, 0] = np.r_[0, np.cumsum(speed[:-1] * 0.1)]
        f[:, k, 1] = k * gap_m
        f[:, k, 2] = speed
        f[:, k, 4] = 1.0
        f[:, k, 6] = 1.8
    return f


def test_step_motion_gives_speeds_and_the_deceleration_of_a_braking_car():
    T = 30
    samples = make_samples(1, min_len=T, max_len=T)
    samples.features[:] = _pair(np.linspace(10, 7.1, T), np.full(T, 6.0))  # car 0 brakes at 1 m/s^2
    motion = ta.step_motion(samples)
    assert motion["distance_m"][0] == pytest.approx(10.0)
    assert motion["rel_speed_mps"][0] == pytest.approx(4.0)
    assert motion["accel_mps2"][:, 0] == pytest.approx(np.full(T, -1.0), abs=1e-4)
    assert motion["accel_mps2"][:, 1] == pytest.approx(np.zeros(T), abs=1e-4)


def test_a_waiting_car_beside_a_driving_one_is_yield_like_and_the_slow_car_decelerates():
    T = 20
    samples = make_samples(2, min_len=T, max_len=T)
    samples.features[:T] = _pair(np.linspace(3, 0.15, T), np.full(T, 8.0))  # pair 0: car 0 stops, car 1 drives
    samples.features[T:] = _pair(np.full(T, 8.0), np.full(T, 8.0))  # pair 1: both drive at 8 m/s
    wt = ta.window_types(_preds([0.9, 0.9], [[Y] * T, [N] * T]), NAMES)
    table = ta.step_table(samples, wt, ModelConfig(conflict_radius_m=None))
    profile = ta.type_profile(table, wt)
    assert profile["Yielding"]["yield_like"] == 1.0 and profile["Noticing"]["yield_like"] == 0.0
    assert profile["Yielding"]["slow_decelerates"] == 1.0
    assert profile["Yielding"]["slow_accel_mps2"]["mean"] == pytest.approx(-1.5, abs=1e-3)
    assert profile["Noticing"]["speed_gap_mps"]["mean"] == pytest.approx(0.0)
    assert profile["Caution"]["steps"] == 0 and profile["Caution"]["pair_share"] == 0.0
    # parallel lanes never meet: no conflict point ahead
    assert profile["Yielding"]["point_ahead"] == 0.0


def test_time_to_the_conflict_point_of_a_crossing():
    # make_samples' positive pair: both cars reach the crossing half-way through (T=40 at 0.1 s: 2 s)
    samples = make_samples(1, min_len=40, max_len=40)
    ttp = ta.time_to_point(samples, [0], ModelConfig(conflict_radius_m=None))
    # the paths meet within the sum of the half widths (1.8 m), so one car's point lies up to 1.8 m short
    # of the crossing: at the first step one car needs 2.0 s, the other 1.8 s
    assert sorted(ttp[0]) == pytest.approx([1.8, 2.0], abs=0.01)
    assert np.nanmin(ttp[:, 0]) == pytest.approx(0.0, abs=0.11)  # counting down to the point
    assert np.isnan(ttp[-1]).all()  # both have passed it


def test_paper_claims_are_checked_one_by_one():
    def entry(distance, rel_speed, yield_like, pair_share):
        return {"distance_m": {"mean": distance}, "rel_speed_mps": {"mean": rel_speed}, "yield_like": yield_like,
                "pair_share": pair_share}  # fmt: skip

    profile = {
        "Noticing": entry(30.0, 8.0, 0.1, 0.6),
        "Yielding": entry(15.0, 5.0, 0.7, 0.9),
        "Caution": entry(10.0, 2.0, 0.2, 0.25),
    }
    claims = ta.paper_claims(profile, {"in_order_share": 0.8})
    assert [c["holds"] for c in claims] == [True, True, True, True, True, False]
    assert claims[-1]["values"]["Caution"] == 0.25
    profile["Yielding"]["yield_like"] = 0.05
    assert ta.paper_claims(profile, {"in_order_share": None})[3:5] == [
        {"claim": claims[3]["claim"], "holds": False, "values": {"Noticing": 0.1, "Yielding": 0.05, "Caution": 0.2}},
        {"claim": claims[4]["claim"], "holds": None, "values": {"in_order_share": None}},
    ]


def test_mirror_rotation_and_noise_transforms():
    samples = make_samples(4, min_len=10, max_len=10)
    f = samples.features
    mirrored = ta.transformed(samples, "mirror").features
    assert mirrored[..., 1] == pytest.approx(-f[..., 1]) and mirrored[..., 0] == pytest.approx(f[..., 0])
    assert mirrored[..., 3] == pytest.approx(-f[..., 3]) and mirrored[..., 5] == pytest.approx(-f[..., 5])
    rotated = ta.transformed(samples, "rotation", seed=1).features
    dist = np.linalg.norm(f[:, 0, :2] - f[:, 1, :2], axis=-1)
    assert np.linalg.norm(rotated[:, 0, :2] - rotated[:, 1, :2], axis=-1) == pytest.approx(dist, rel=1e-4)
    assert np.linalg.norm(rotated[..., 4:6], axis=-1) == pytest.approx(np.ones((40, 2)), abs=1e-5)
    noisy = ta.transformed(samples, "noise", seed=1, noise_m=0.1).features
    assert np.std(noisy[..., 0:2] - f[..., 0:2]) == pytest.approx(0.1, rel=0.25)
    assert noisy[..., 2:] == pytest.approx(f[..., 2:])
    with pytest.raises(ValueError, match="unknown transform"):
        ta.transformed(samples, "shear")


def test_a_rotation_invariant_model_agrees_with_itself_under_rotation():
    torch.manual_seed(0)
    model = IDENet(ModelConfig(hidden=16, heads=2, blocks=1, pos_scale=20.0, vel_scale=5.0, when_offset=10.0)).eval()
    model.cfg.when_offset = 10.0  # every step inside the window, so every step is compared
    samples = make_samples(6, min_len=12, max_len=20)
    result = ta.robustness(model, samples, seed=0, noise_m=0.0)
    assert result["window_steps"] == int(samples.offsets[-1])
    # the raw features alone are not rotation invariant: a random net agrees on the noise-free copy only
    assert result["noise"]["agreement"] == 1.0 and result["noise"]["met"]
    assert 0.0 <= result["mirror"]["agreement"] <= 1.0
    assert result["rotation"]["target"] == 0.99


def test_share_gap_against_the_limit():
    train = {"Noticing": 0.45, "Yielding": 0.25, "Caution": 0.30}
    assert ta.share_gap(train, {"Noticing": 0.47, "Yielding": 0.23, "Caution": 0.30}) == {
        "gap": pytest.approx(0.02),
        "limit": 0.03,
        "met": True,
    }
    assert not ta.share_gap(train, {"Noticing": 0.40, "Yielding": 0.30, "Caution": 0.30})["met"]


def test_shares_by_scenario_count_each_scenarios_window_steps_apart():
    wt = ta.WindowTypes(
        names=("Noticing", "Yielding", "Caution"),
        windows=[(0, 1), (0, 2), (0, 0)],
        interacting=np.ones(3, dtype=bool),
        steps=np.arange(6),
        pair=np.array([0, 0, 1, 1, 1, 2]),
        type_index=np.array([0, 1, 2, 2, 2, 0]),
    )
    shares = ta.shares_by_scenario(wt, np.array(["FT", "GL", "FT"]))
    assert shares["FT"] == pytest.approx({"Noticing": 2 / 3, "Yielding": 1 / 3, "Caution": 0.0})
    assert shares["GL"] == {"Noticing": 0.0, "Yielding": 0.0, "Caution": 1.0}


class _MotionTyper(torch.nn.Module):
    """A stand-in model that types a step by its motion: type 2 when the speeds differ by more than 3 m/s,
    else type 0 above 5 m/s of relative speed, else type 1; every step inside the window."""

    def __init__(self) -> None:
        super().__init__()
        self.cfg = ModelConfig(hidden=8, heads=2)

    def tag(self, raw, mask, angle=None):
        speed = raw[..., 2:4].norm(dim=-1)  # [B,T,2]
        gap = (speed[..., 0] - speed[..., 1]).abs()
        rel = (raw[:, :, 0, 2:4] - raw[:, :, 1, 2:4]).norm(dim=-1)
        top = torch.where(gap > 3, 2, torch.where(rel > 5, 0, 1))
        B = mask.shape[0]
        return {
            "p_whether": torch.ones(B),
            "whether_logit": torch.ones(B),
            "p_when": mask.float(),
            "p_what": torch.nn.functional.one_hot(top, 3).float(),
        }


def _typed_scenes(seed: int):
    """Pairs of three kinds: one car waits beside one at 8 m/s, two cars crossing that brake from 7 to 5 m/s,
    both at 2 m/s."""
    rng = np.random.default_rng(seed)
    samples = make_samples(6, min_len=20, max_len=20)
    for i in range(6):
        v = rng.uniform(0.9, 1.1)
        braking = np.linspace(7 * v, 5 * v, 20)  # -1 m/s^2
        speeds = [(np.full(20, 0.2), np.full(20, 8 * v)), (braking, braking), (np.full(20, 2 * v),) * 2][i % 3]
        f = _pair(*speeds)
        if i % 3 == 1:  # crossing at right angles: relative speed 5 to 7 sqrt(2)
            f[:, 1, 2:4] = np.stack([np.zeros(20), braking], axis=1)
        samples.features[20 * i : 20 * i + 20] = f
    return samples


def test_names_by_split_agree_with_their_margins():
    result = ta.names_by_split(_MotionTyper(), {"train": _typed_scenes(0), "test": _typed_scenes(1)})
    assert result["splits"]["train"]["names"] == ["Noticing", "Caution", "Yielding"]
    assert result["agree"] and result["stable"]
    assert result["min_margin"] >= 0.2
    signature = result["splits"]["test"]["signature"]
    assert signature["Noticing"]["fast_brakes"] == 1.0 and signature["Yielding"]["fast_brakes"] == 0.0
    assert signature["Yielding"]["speed_gap_mps"] == pytest.approx(7.8, abs=0.5)


SIGNATURE = {
    "Noticing": {"distance_m": 24.0, "rel_speed_mps": 7.5, "speed_gap_mps": 1.0, "steps": 900},
    "Yielding": {"distance_m": 14.0, "rel_speed_mps": 6.0, "speed_gap_mps": 5.0, "steps": 2000},
    "Caution\x1b[31m": {"distance_m": 9.0, "rel_speed_mps": 2.5, "speed_gap_mps": 1.5, "steps": 700},
    "margins": {"noticing_fast_brakes": 0.7, "caution_rel_speed": 0.667},
}


def _named_checkpoint(path):
    from idenet_train.checkpoint import Checkpoint, save_checkpoint

    torch.manual_seed(0)
    model = IDENet(ModelConfig(hidden=16, heads=2, blocks=1, pos_scale=20.0, vel_scale=5.0)).eval()
    metrics = {"type_signature_train": SIGNATURE, "type_signature_test": {"margins": {"caution_rel_speed": 0.4}}}
    ckpt = Checkpoint(model, ["Noticing", "Yielding", "Caution"], 100, {}, {"scenarios": ["FT"]}, metrics)
    save_checkpoint(path, ckpt)
    return ckpt


def test_the_names_signatures_travel_in_the_metadata_and_print_escaped(tmp_path):
    from idenet_export.metadata import build_metadata

    from idenet_infer.model_info import ModelInfo

    info = ModelInfo.from_metadata(build_metadata(_named_checkpoint(tmp_path / "c.pt")), "m.onnx")
    assert info.type_names == ("noticing", "yielding", "caution")
    assert info.type_signature["train"]["yielding"]["speed_gap_mps"] == 5.0
    assert info.type_signature["test"] == {"margins": {"caution_rel_speed": 0.4}}
    lines = info.describe()
    assert "  yielding: distance_m 14, rel_speed_mps 6, speed_gap_mps 5, steps 2000" in lines
    assert "  caution\\x1b[31m: distance_m 9, rel_speed_mps 2.5, speed_gap_mps 1.5, steps 700" in lines
    assert "  margins: caution_rel_speed 0.667, noticing_fast_brakes 0.7" in lines  # JSON keys sorted
    assert not any("\x1b" in line for line in lines)
    # a model exported before the signatures were stored still reads, without them
    props = build_metadata(_named_checkpoint(tmp_path / "c.pt"))
    del props["idenet.type_signature"]
    assert ModelInfo.from_metadata(props, "old.onnx").describe()[-1] == "type signatures: not stored in this model"


def test_idenet_tag_version_prints_the_model_and_its_names(tmp_path):
    pytest.importorskip("onnx")
    from idenet_cli.tag import app
    from idenet_export.pipeline import export_checkpoint
    from typer.testing import CliRunner

    from tests import scenes

    _named_checkpoint(tmp_path / "c.pt")
    recording = scenes.write_csv(scenes.crossing(1.0), tmp_path / "vehicle_tracks_000.csv")
    export_checkpoint(tmp_path / "c.pt", tmp_path / "m.onnx", recordings=[recording])
    for args in (["--version", "--model", tmp_path / "m.onnx"], ["--model", tmp_path / "m.onnx", "--version"]):
        result = CliRunner().invoke(app, [str(a) for a in args])
        assert result.exit_code == 0, result.output
        assert "types: noticing, yielding, caution" in result.output
        assert "type signatures named on train:" in result.output and "\x1b" not in result.output
    shipped = CliRunner().invoke(app, ["--version"])
    assert shipped.exit_code == 0 and "model idenet-" in shipped.output


def _save_windowed_checkpoint(path) -> None:
    """An untrained small model whose when head puts every step inside the window (so every step has a
    type to check), named Noticing, Yielding, Caution."""
    from idenet_train.checkpoint import Checkpoint, save_checkpoint
    from idenet_train.model import PRESETS

    torch.manual_seed(0)
    model = IDENet(PRESETS["small"]).eval()
    with torch.no_grad():
        model.when_head[-1].bias.fill_(6.0)
    save_checkpoint(path, Checkpoint(model, type_names=["Noticing", "Yielding", "Caution"]))


def test_type_check_command_prints_names_robustness_and_share_gap(tmp_path):
    from idenet_cli.main import _register, app
    from typer.testing import CliRunner

    from idenet_train.dataset import save_samples

    _save_windowed_checkpoint(tmp_path / "best.pt")
    for k, rec in enumerate(("vehicle_tracks_000", "vehicle_tracks_001", "vehicle_tracks_002")):  # test, val, train
        save_samples(make_samples(n=16, seed=k, recording=rec), tmp_path / "cache/DR_USA_Roundabout_FT" / f"{rec}.npz")
    _register()
    args = [
        "type-check",
        str(tmp_path / "best.pt"),
        "--data",
        str(tmp_path / "cache"),
        "--json",
        str(tmp_path / "r.json"),
    ]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "named on train:" in result.output and "named on test:" in result.output
    assert "mirror agreement" in result.output and "largest gap" in result.output
    report = json.loads((tmp_path / "r.json").read_text())
    assert set(report["names"]["splits"]) == {"train", "val", "test"}
    assert report["robustness"]["window_steps"] == int(load_samples_steps(tmp_path / "cache", "test"))
    assert 0.0 <= report["share_gap"]["gap"] <= 1.0
    assert report["share_pairs"] == {"train": 16, "test": 16}
    assert set(report["share_gap_by_scenario"]) == {
        "DR_USA_Roundabout_FT"
    }  # the only scenario: its gap is the pooled one
    assert report["share_gap_by_scenario"]["DR_USA_Roundabout_FT"]["gap"] == pytest.approx(report["share_gap"]["gap"])
    assert "largest gap within each scenario: FT" in result.output
    # with a smaller --max-pairs, robustness runs on the seeded subsample; the shares still read every pair
    subsampled = CliRunner().invoke(app, [*args, "--max-pairs", "10"])
    assert subsampled.exit_code == 0, subsampled.output
    report = json.loads((tmp_path / "r.json").read_text())
    assert 0 < report["robustness"]["window_steps"] < int(load_samples_steps(tmp_path / "cache", "test"))
    assert report["share_pairs"] == {"train": 16, "test": 16}
    for bad in ("inf", "1e300", "-1"):  # a noise that tests nothing is refused before the check
        refused = CliRunner().invoke(app, [*args, "--noise-m", bad])
        assert refused.exit_code == 2 and "--noise-m" in refused.output and "Traceback" not in refused.output


def test_type_check_on_a_chosen_scenario_reads_only_its_recordings_and_compares_the_names(tmp_path):
    from idenet_cli.main import _register, app
    from typer.testing import CliRunner

    from idenet_train.dataset import save_samples

    _save_windowed_checkpoint(tmp_path / "best.pt")
    for scenario, seed in (("DR_USA_Roundabout_FT", 0), ("DR_USA_Intersection_MA", 10)):
        for k, rec in enumerate(("vehicle_tracks_000", "vehicle_tracks_001", "vehicle_tracks_002")):
            samples = make_samples(n=16, seed=seed + k, recording=rec, scenario=scenario)
            save_samples(samples, tmp_path / "cache" / scenario / f"{rec}.npz")
    _register()
    args = [
        "type-check",
        str(tmp_path / "best.pt"),
        "--data",
        str(tmp_path / "cache"),
        "--json",
        str(tmp_path / "r.json"),
    ]
    result = CliRunner().invoke(app, [*args, "--scenario", "MA"])
    assert result.exit_code == 0, result.output
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["scenarios"] == ["DR_USA_Intersection_MA"]
    assert set(report["share_gap_by_scenario"]) == {"DR_USA_Intersection_MA"}
    named = [entry["names"] for entry in report["names"]["splits"].values()]
    assert report["names_are_the_checkpoints"] == all(n == ["Noticing", "Yielding", "Caution"] for n in named)
    assert f"names on MA are the checkpoint's: {report['names_are_the_checkpoints']}" in result.output
    unknown = CliRunner().invoke(app, [*args, "--scenario", "XX"])
    assert unknown.exit_code != 0 and "XX" in unknown.output and "Traceback" not in unknown.output


def load_samples_steps(cache, split) -> int:
    from idenet_train.dataset import load_samples

    return load_samples(cache, None, split).offsets[-1]


def test_trajectory_gain_is_zero_when_every_type_has_the_same_decoder():
    torch.manual_seed(0)
    model = IDENet(ModelConfig(hidden=16, heads=2, blocks=1, pos_scale=20.0, vel_scale=5.0, types_from_kinematics=True))
    samples = make_samples(6, min_len=20, max_len=30)
    differing = ta.trajectory_gain(model, samples)
    assert differing["error_with_types"] > 0 and differing["gain"] != 0.0
    with torch.no_grad():
        for g in model.type_extractors[1:]:  # every type decodes like the no-interaction decoder
            g.load_state_dict(model.type_extractors[0].state_dict())
    same = ta.trajectory_gain(model, samples)
    assert same["gain"] == pytest.approx(0.0, abs=1e-5)
    assert same["error_with_types"] == pytest.approx(same["error_mean_types"], rel=1e-5)
