"""The network's contracts: shapes, masks, symmetries, padding invariance, causality, config checks."""

from __future__ import annotations

import pytest
import torch

from idenet_train.features import kinematic_signature, path_features, preprocess
from idenet_train.labels import LabelConfig
from idenet_train.model import PRESETS, VARIANTS, IDENet, ModelConfig, extra_inputs, piecewise_linear

torch.manual_seed(0)

#: The paper's inputs and the small preset's (its extra inputs: model.EXTRA_INPUTS).
#: The small preset's inputs also with its kinematic what head.
INPUTS = pytest.mark.parametrize(
    "inputs",
    [{}, extra_inputs(PRESETS["small"]), extra_inputs(PRESETS["small"]) | {"types_from_kinematics": True}],
    ids=["paper-inputs", "small-inputs", "small-kinematic-types"],
)


def _model(variant: str = "mixed", **kw) -> IDENet:
    torch.manual_seed(0)
    cfg = ModelConfig(variant=variant, hidden=32, heads=4, blocks=2, pos_scale=20.0, vel_scale=5.0, **kw)
    return IDENet(cfg).eval()


def _raw(B: int, T: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(1)
    raw = torch.randn(B, T, 2, 7, generator=g)
    raw[..., :2] = raw[..., :2] * 10 + 500.0  # recording coordinates far from the origin
    raw[..., 6] = 1.8 + 0.2 * raw[:, :1, :, 6]  # one width per car
    return raw


@INPUTS
@pytest.mark.parametrize("variant", VARIANTS)
def test_outputs_have_documented_shapes_and_padded_steps_have_zero_when(variant, inputs):
    model = _model(variant, **inputs)
    mask = torch.ones(3, 9, dtype=torch.bool)
    mask[1, 6:] = False
    out = model(_raw(3, 9), mask, torch.tensor([0.1, 1.0, 2.0]))
    assert out["p_whether"].shape == (3,)
    assert out["p_when"].shape == (3, 9)
    assert out["p_what"].shape == (3, 9, 3)
    assert out["future"].shape == (3, 9, 2, 5, 2)
    assert torch.allclose(out["p_what"].sum(-1), torch.ones(3, 9), atol=1e-6)
    assert out["p_when"][1, 6:].abs().max().item() == 0.0


@INPUTS
@pytest.mark.parametrize("variant", VARIANTS)
def test_swapping_agents_leaves_pair_outputs_unchanged(variant, inputs):
    model = _model(variant, **inputs)
    raw, mask = _raw(2, 8), torch.ones(2, 8, dtype=torch.bool)
    a = model(raw, mask)
    b = model(raw.flip(2), mask)
    for key in ("p_whether", "p_when", "p_what"):
        assert (a[key] - b[key]).abs().max().item() < 1e-5
    assert (a["future"] - b["future"].flip(2)).abs().max().item() < 1e-5  # per-agent outputs swap


@INPUTS
@pytest.mark.parametrize("variant", VARIANTS)
def test_outputs_do_not_change_when_batched_with_longer_pairs(variant, inputs):
    model = _model(variant, **inputs)
    short = _raw(1, 7)
    alone = model(short, torch.ones(1, 7, dtype=torch.bool))
    batch = torch.cat([torch.cat([short, torch.zeros(1, 13, 2, 7)], 1), _raw(1, 20)])
    mask = torch.ones(2, 20, dtype=torch.bool)
    mask[0, 7:] = False
    padded = model(batch, mask)
    assert (alone["p_whether"][0] - padded["p_whether"][0]).abs().item() < 1e-5
    for key in ("p_when", "p_what", "future"):
        assert (alone[key][0] - padded[key][0, :7]).abs().max().item() < 1e-5


@INPUTS
@pytest.mark.parametrize("variant", VARIANTS)
def test_predictor_is_causal_in_its_input(variant, inputs):
    model = _model(variant, **inputs)
    raw, mask = _raw(1, 12), torch.ones(1, 12, dtype=torch.bool)
    out = model(raw, mask)
    x = out["x"].clone()
    x[:, 8] += 3.0  # change step 8 only
    changed = model.predict(x, mask, out["p_when"], out["p_what"])
    assert (changed[:, :8] - out["future"][:, :8]).abs().max().item() < 1e-6
    assert (changed[:, 8] - out["future"][:, 8]).abs().max().item() > 1e-4


def test_predictor_never_reads_the_future_through_the_path_features():
    model = _model(**extra_inputs(PRESETS["small"]))
    raw, mask = _raw(1, 12), torch.ones(1, 12, dtype=torch.bool)
    later = raw.clone()
    later[:, 8:, :, :2] = raw[:, 8:, :, :2].flip(2)  # from step 8 on the cars swap places: new meeting points
    x, x_later = preprocess(raw, mask, model.cfg), preprocess(later, mask, model.cfg)
    assert (x[:, :8] - x_later[:, :8]).abs().max().item() > 1e-3  # the path features did change before step 8
    p_when, p_what = torch.full((1, 12), 0.5), torch.full((1, 12, 3), 1 / 3)
    before, after = model.predict(x, mask, p_when, p_what), model.predict(x_later, mask, p_when, p_what)
    assert (before[:, :8] - after[:, :8]).abs().max().item() < 1e-6


def _crossing_at_the_origin(T: int = 21) -> torch.Tensor:
    """Car 0 drives east along y = 0 from x = -10, car 1 north along x = 0 from y = -10, both 1 m per step."""
    t = torch.arange(T, dtype=torch.float32)
    raw = torch.zeros(1, T, 2, 7)
    raw[0, :, 0, 0], raw[0, :, 1, 1] = t - 10, t - 10
    raw[..., 6] = 2.0  # widths: the paths meet closer than 2 m
    return raw


def test_path_features_measure_the_way_to_the_conflict_point_and_the_gap_to_the_other_path():
    cfg = ModelConfig(path_features=True, conflict_radius_m=2.0, path_horizon_m=50.0)
    raw = _crossing_at_the_origin()
    raw[0, :, 0, 2], raw[0, :, 1, 3] = 2.0, 2.0  # 1 m per 0.5 s step
    feats = path_features(raw[..., :2], raw[..., 2:4], torch.ones(1, 21, dtype=torch.bool), cfg)[0]  # [T,2,10]
    metres = feats[:, 0, :3] * 50
    # car 0 at x = t - 10 is |t - 10| m from car 1's path; the paths meet (< 2 m) at steps 9, 10, 11
    assert metres[:, 1].tolist() == pytest.approx([abs(t - 10) for t in range(21)])
    assert metres[:10, 0].tolist() == pytest.approx([9 - t for t in range(9)] + [0.0])
    assert metres[10:12, 0].tolist() == [0.0, 0.0]
    assert metres[12:, 0].tolist() == [50.0] * 9  # passed: no conflict ahead, clipped at the horizon
    # first meeting: steps (9, 9), 18 m of summed way; car 0's point is (-1, 0), reached at step 9
    assert metres[:, 2].tolist() == pytest.approx([abs(t - 9) for t in range(21)])
    assert feats[:, 0, 3].tolist() == [0.0] * 9 + [1.0] * 12
    assert (feats[:, 0, 4] * 10).tolist() == pytest.approx([(9 - t) / 2 for t in range(9)] + [0.0] * 12)  # 2 m/s
    assert torch.equal(feats[:, 0, :5], feats[:, 1, 5:])  # the last five are the other car's
    assert torch.allclose(feats[:, 0, :5], feats[:, 1, :5])  # the scene is symmetric


def test_window_features_read_the_ttc_rule_off_the_first_meeting_point():
    cfg = ModelConfig(path_features=True, window_features=True)
    rule = LabelConfig(near_m=5.0)
    raw = _crossing_at_the_origin()
    raw[0, :, 1, 1] -= 2  # car 1 two steps later: points (-1, 0) at step 9 and (0, -1) at step 11
    raw[0, :, 0, 2], raw[0, :, 1, 3] = 2.0, 2.0
    feats = path_features(raw[..., :2], raw[..., 2:4], torch.ones(1, 21, dtype=torch.bool), cfg, rule=rule)[
        0
    ]  # [T,2,12]
    interval, window = feats[:, 0, 10] * 10, feats[:, 0, 11]
    # TTCs (9 - t) / 2 and (11 - t) / 2 s: 1 s apart until car 0 reaches its point at step 9 (then "none")
    assert interval.tolist() == pytest.approx([1.0] * 9 + [10.0] * 12)
    # both within 5 m of their points from step 6 (car 1: 11 - t <= 5); car 0 reaches its point at step 9
    assert window.tolist() == [0.0] * 6 + [1.0] * 4 + [0.0] * 11
    assert torch.equal(feats[:, 0, 10:], feats[:, 1, 10:])  # one value for the pair


def test_window_features_fall_back_to_the_smallest_interval_and_skip_following():
    cfg = ModelConfig(path_features=True, window_features=True)
    raw = _crossing_at_the_origin()
    raw[0, :, 1, 1] -= 2
    raw[0, :, 0, 2] = 2.0
    raw[0, :, 1, 3] = torch.linspace(1.0, 6.0, 21)  # car 1 speeds up: the interval shrinks to step 7, then grows
    mask = torch.ones(1, 21, dtype=torch.bool)
    # never both within 1 m before car 0 arrives; both TTCs within 8 s from step 1 (car 1: 10 m at 1.25 m/s)
    feats = path_features(raw[..., :2], raw[..., 2:4], mask, cfg, rule=LabelConfig(near_m=1.0))[0]
    assert feats[:, 0, 11].tolist() == [0.0] * 1 + [1.0] * 9 + [0.0] * 11
    # and where the TTCs are never both that short either, the window starts at the smallest interval
    feats = path_features(raw[..., :2], raw[..., 2:4], mask, cfg, rule=LabelConfig(near_m=1.0, ttc_negative_s=0.01))[0]
    interval = (raw[0, :9, 0, 0] + 1).abs() / 2 - (raw[0, :9, 1, 1] + 1).abs() / raw[0, :9, 1, 3]
    acute = int(interval.abs().argmin())
    assert acute == 7
    assert feats[:, 0, 11].tolist() == [0.0] * acute + [1.0] * (10 - acute) + [0.0] * 11
    following = torch.zeros(1, 21, 2, 7)
    following[0, :, 0, 0], following[0, :, 1, 0] = torch.arange(21.0), torch.arange(21.0) - 5  # 5 m behind
    following[0, :, :, 2] = 1.0
    feats = path_features(following[..., :2], following[..., 2:4], torch.ones(1, 21, dtype=torch.bool), cfg)[0]
    assert feats[:, :, 11].sum().item() == 0.0  # car 1 is already on car 0's path: no crossing, no window


def test_the_conflict_radius_can_come_from_the_cars_widths():
    raw = _crossing_at_the_origin()
    raw[..., 6] = 1.0  # 1 m wide cars: the paths meet only where both are at the origin (steps 10, 10)
    cfg = ModelConfig(path_features=True, conflict_radius_m=None)
    x = preprocess(raw, torch.ones(1, 21, dtype=torch.bool), cfg)
    to_point = x[0, :, 0, 6 + 2] * 50
    assert to_point.tolist() == pytest.approx([abs(t - 10) for t in range(21)])  # 2 m: abs(t - 9)
    with pytest.raises(ValueError, match="width"):
        path_features(raw[..., :2], raw[..., 2:4], torch.ones(1, 21, dtype=torch.bool), cfg)


def test_path_features_ignore_padded_steps():
    cfg = ModelConfig(path_features=True)
    raw = _crossing_at_the_origin()
    mask = torch.ones(1, 21, dtype=torch.bool)
    mask[0, 8:] = False  # neither car reaches the crossing inside the valid steps
    padded = raw.clone()
    padded[0, 8:] = 0.0
    feats = path_features(padded[..., :2], padded[..., 2:4], mask, cfg)[0, :8]
    assert feats[:, 0, 0].tolist() == [1.0] * 8  # no meeting point ahead
    assert feats[:, 0, 2].tolist() == [1.0] * 8 and feats[:, 0, 3].tolist() == [0.0] * 8  # no first meeting
    assert feats[:, 0, 4].tolist() == [1.0] * 8
    assert feats[0, 0, 1].item() == pytest.approx(109**0.5 / 50)  # nearest valid point of car 1: (0, -3)


def test_preprocessing_centres_on_the_first_positions_and_scales():
    cfg = ModelConfig(pos_scale=2.0, vel_scale=4.0)
    raw = torch.zeros(1, 2, 2, 7)
    raw[0, 0, 0, :2] = torch.tensor([10.0, 0.0])
    raw[0, 0, 1, :2] = torch.tensor([14.0, 0.0])
    raw[0, 1, :, 2] = 8.0
    x = preprocess(raw, torch.ones(1, 2, dtype=torch.bool), cfg)
    assert x[0, 0, :, 0].tolist() == [-1.0, 1.0]  # origin at 12, scaled by 2
    assert x[0, 1, :, 2].tolist() == [2.0, 2.0]
    rotated = preprocess(raw, torch.ones(1, 2, dtype=torch.bool), cfg, torch.tensor([torch.pi / 2]))
    assert rotated[0, 0, 0, 1].item() == pytest.approx(-1.0, abs=1e-6)  # (-1, 0) -> (0, -1)


def test_rotation_of_the_input_is_the_angle_argument():
    model = _model()
    raw, mask = _raw(1, 6), torch.ones(1, 6, dtype=torch.bool)
    x = model.tag(raw, mask, torch.tensor([0.7]))["x"]
    assert torch.allclose(x[..., :2].norm(dim=-1), model.tag(raw, mask)["x"][..., :2].norm(dim=-1), atol=1e-5)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [({"variant": "gru"}, "unknown variant"), ({"hidden": 30, "heads": 4}, "divisible by heads")],
)
def test_invalid_configs_are_rejected_with_a_clear_message(kwargs, message):
    with pytest.raises(ValueError, match=message):
        ModelConfig(**kwargs)


def _two_cars(T: int = 40) -> tuple[torch.Tensor, torch.Tensor]:
    """Car 0 drives east at 10 m/s; car 1 drives north towards car 0's path, braking at 2 m/s^2 from 8 m/s."""
    t = torch.arange(T, dtype=torch.float32) * 0.1
    raw = torch.zeros(1, T, 2, 7)
    raw[0, :, 0, 0], raw[0, :, 0, 2], raw[0, :, 0, 4] = 10 * t, 10.0, 1.0
    speed1 = 8 - 2 * t
    raw[0, :, 1, 0], raw[0, :, 1, 1] = 30.0, -40 + 8 * t - t**2
    raw[0, :, 1, 3], raw[0, :, 1, 5] = speed1, 1.0
    raw[..., 6] = 1.8
    return raw, torch.ones(1, T, dtype=torch.bool)


def test_kinematic_signature_reads_speeds_accelerations_and_closing_speed_slower_car_first():
    raw, mask = _two_cars()
    sig = kinematic_signature(raw[..., 0:2], raw[..., 2:4], mask)[0]  # [T, 6]
    step = 10  # t = 1 s: car 1 at 6 m/s is the slower
    assert sig[step, 0].item() == pytest.approx(0.6) and sig[step, 1].item() == pytest.approx(1.0)
    assert sig[step, 2].item() == pytest.approx(-2 / 3, abs=1e-4) and sig[step, 3].item() == pytest.approx(0.0)
    assert sig[step, 4].item() == pytest.approx((10**2 + 6**2) ** 0.5 / 10, abs=1e-5)
    rel = raw[0, step, 1, :2] - raw[0, step, 0, :2]
    closing = -(rel @ (raw[0, step, 1, 2:4] - raw[0, step, 0, 2:4])) / rel.norm()
    assert sig[step, 5].item() == pytest.approx(closing.item() / 10, abs=1e-5)
    assert sig[0, 2].item() == pytest.approx(-2 / 3, abs=1e-4)  # one-sided at the pair's first step


def test_kinematic_types_ignore_rotation_mirror_image_translation_and_the_order_of_the_cars():
    model = _model(types_from_kinematics=True)
    raw, mask = _two_cars()
    base = model.tag(raw, mask)["p_what"]
    moved = raw.clone()
    moved[..., 0:2] += torch.tensor([1000.0, -500.0])
    mirrored = torch.tensor([0.0, 1.0])  # y -> -y, with vy and sin(psi)
    for angle, mirror, scene in ((torch.tensor([2.0]), None, raw), (None, mirrored[1:], raw), (None, None, moved)):
        out = model.tag(scene, mask, angle, mirror)["p_what"]
        assert (out - base).abs().max().item() < 1e-5
    assert (model.tag(raw.flip(2), mask)["p_what"] - base).abs().max().item() < 1e-5
    flipped = raw.clone()
    flipped[..., [1, 3, 5]] *= -1  # the mirror image in the recording's own coordinates
    assert (model.tag(flipped, mask)["p_what"] - base).abs().max().item() < 1e-5


def test_kinematic_types_never_read_positions_beyond_the_direction_between_the_cars():
    model = _model(types_from_kinematics=True)
    raw, mask = _two_cars()
    farther = raw.clone()
    farther[..., 1, 0] += 200.0  # car 1 200 m further east: every velocity the same, the direction nearly
    assert (model.tag(farther, mask)["p_what"] - model.tag(raw, mask)["p_what"]).abs().max().item() < 0.02


def test_piecewise_linear_is_numpys_interp_and_constant_outside_the_knots():
    import numpy as np

    knots, values = [0.0, 0.2, 0.5, 1.0], [0.01, 0.1, 0.7, 0.99]
    x = torch.linspace(-0.5, 1.5, 101)
    got = piecewise_linear(x, torch.tensor(knots), torch.tensor(values))
    assert np.allclose(got.numpy(), np.interp(x.numpy(), knots, values), atol=1e-6)


def test_the_isotonic_map_is_part_of_p_whether_and_a_model_without_one_keeps_platt():
    model = _model(**extra_inputs(PRESETS["small"]))
    raw, mask = _raw(4, 12), torch.ones(4, 12, dtype=torch.bool)
    platt = model.tag(raw, mask)["p_whether"]
    model.cfg.whether_knots, model.cfg.whether_values = [0.0, 1.0], [0.2, 0.4]
    assert torch.allclose(model.tag(raw, mask)["p_whether"], 0.2 + 0.2 * platt, atol=1e-6)
