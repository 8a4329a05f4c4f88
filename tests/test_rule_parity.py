"""STYLE P2: the TTC rule exists twice, pinned to itself here.

* ``idenet_train/labels.py`` (numpy): the label, on each car's recorded path resampled every 0.5 m;
* ``idenet_train/features.py`` ``path_features(..., window_features)`` (torch, inside the ONNX graph): the
  model's window input, on the pair's raw 10 Hz positions.

On the ``tests/scenes.py`` crossings (gaps 0.5, 1, 2, 2.9 s) and the labels-v2 scenes (no-start window,
merge, driveway merge, cut-in, following) the graph's window lies within one step of the rule's at both
ends and its smallest TTC interval within one frame (0.1 s) of the rule's.

Known boundary cases (asserted below with their numbers, so a change shows up):

* The graph's interval reads up to one frame high on the constant-speed crossings (0.6 s for the rule's
  0.5 s): its collision point is the first recorded position within the radius, up to one step (0.8 m at
  8 m/s) beyond the rule's first 0.5 m sample. At a 2.9 s gap the rule's own sampling reads 2.875 s and the
  graph 3.0 s (0.125 s apart, the one case beyond a frame), on the threshold that a 3 s cut would call not
  sure. The window input does not threshold, so the window itself still agrees within a step.
* The graph's window ends one step earlier (step 73 against 74) wherever the rule's end is the step at
  which the first car reaches a point just past the graph's (the same discretisation).
* A slow driveway merge (car 2 at 3 m/s, its point 1.5 m along its path): the graph's window ends at step
  4, the rule's at 6, and the graph's interval is 0.10 s above the rule's 0.79 s. At 0.3 m per step, the
  0.5 m resampling moves car 2's point by more than one step.
"""

from __future__ import annotations

from functools import partial

import numpy as np
import pytest
import scenes

from idenet_infer.tracks import tracks_from_columns
from idenet_train.dataset import label_recording
from idenet_train.explain import explain_pair
from idenet_train.labels import NEGATIVE, POSITIVE, LabelConfig

torch = pytest.importorskip("torch", reason="the graph's window input is torch (pip install 'idenet[train]')")
from idenet_train.features import path_features  # noqa: E402
from idenet_train.model import ModelConfig  # noqa: E402

CONFIG = ModelConfig(path_features=True, window_features=True, conflict_radius_m=None)
FRAME_S = 0.1
#: The graph's interval is more than one frame from the rule's here (the next test gives the numbers).
INTERVAL_OFF_BY_MORE = {"crossing 2.9 s"}


def both_readings(columns):
    """(rule: verdict, window, smallest interval) and (graph: window, smallest interval) for a one-pair scene."""
    tracks = tracks_from_columns(columns)
    samples = label_recording(tracks, [], LabelConfig(), scenario="S", recording="r")
    rule = explain_pair(tracks, tuple(samples.track_ids[0]))
    raw = torch.from_numpy(samples.features[samples.offsets[0] : samples.offsets[1]]).double()[None]
    mask = torch.ones(raw.shape[:2], dtype=torch.bool)
    out = path_features(raw[..., 0:2], raw[..., 2:4], mask, CONFIG, raw[:, 0, :, 6])[0, :, 0]  # [T, 12]
    interval, inside = out[:, -2].numpy() * CONFIG.path_horizon_s, np.flatnonzero(out[:, -1].numpy() > 0.5)
    graph_window = (int(inside[0]), int(inside[-1])) if len(inside) else None
    return (rule.ttc.labels, rule.ttc.min_interval_s), (graph_window, float(interval.min()))


SCENES = {
    "crossing 0.5 s": partial(scenes.crossing, 0.5),
    "crossing 1 s": partial(scenes.crossing, 1.0),
    "crossing 2 s": partial(scenes.crossing, 2.0),
    "crossing 2.9 s": partial(scenes.crossing, 2.9),
    "no-start crossing": partial(scenes.crossing, 2.5, speed=10.0),
    "merging": partial(scenes.merging, 1.0),
    "cut-in": partial(scenes.cut_in, 1.0),
}


@pytest.mark.parametrize("name", SCENES)
def test_graph_window_within_one_step_and_interval_within_one_frame_of_the_rule(name):
    (labels, rule_interval), (graph_window, graph_interval) = both_readings(SCENES[name]())
    assert labels.whether[0] == POSITIVE
    assert graph_window is not None
    assert abs(graph_window[0] - labels.start[0]) <= 1 and abs(graph_window[1] - labels.end[0]) <= 1
    if name not in INTERVAL_OFF_BY_MORE:
        assert abs(graph_interval - rule_interval) <= FRAME_S + 1e-6


@pytest.mark.parametrize(
    ("name", "rule_window", "graph_window", "rule_interval", "graph_interval"),
    [
        ("crossing 0.5 s", (54, 74), (54, 73), 0.5, 0.6),
        # the graph reads the interval threshold itself; both windows start where both TTCs are within 8 s
        ("crossing 2.9 s", (23, 74), (23, 73), 2.875, 3.0),
    ],
)
def test_known_boundary_cases_of_the_crossings(name, rule_window, graph_window, rule_interval, graph_interval):
    (labels, rule_i), (graph_w, graph_i) = both_readings(SCENES[name]())
    assert ((int(labels.start[0]), int(labels.end[0])), graph_w) == (rule_window, graph_window)
    assert (rule_i, graph_i) == (pytest.approx(rule_interval, abs=1e-3), pytest.approx(graph_interval, abs=1e-3))


def test_known_boundary_case_a_slow_driveway_merge_ends_two_steps_earlier_in_the_graph():
    (labels, rule_i), (graph_w, graph_i) = both_readings(scenes.driveway_merge(1.0))
    assert (int(labels.whether[0]), int(labels.start[0]), int(labels.end[0])) == (POSITIVE, 0, 6)
    assert graph_w == (0, 4)
    assert rule_i == pytest.approx(0.786, abs=1e-3) and graph_i - rule_i == pytest.approx(0.10, abs=0.01)


@pytest.mark.parametrize("make", [partial(scenes.following, 2.0), scenes.far_apart])
def test_where_the_rule_has_no_collision_point_the_graph_has_no_window(make):
    (labels, rule_i), (graph_w, graph_i) = both_readings(make())
    assert (int(labels.whether[0]), rule_i, graph_w) == (NEGATIVE, float("inf"), None)
    assert graph_i == pytest.approx(CONFIG.path_horizon_s)  # "none" is the clipped horizon
