"""Labelling one full recording (FT vehicle_tracks_000: 151 tracks, 1222 co-present pairs) must take <= 5 s.

Run with ``pytest tests/bench --benchmark-enable``; without the data it skips.
"""

from __future__ import annotations

import pytest

from idenet_infer.tracks import load_tracks
from idenet_train.dataset import label_recording
from idenet_train.labels import LabelConfig
from idenet_train.maps import load_map


@pytest.mark.realdata
@pytest.mark.parametrize("scenario", ["DR_USA_Roundabout_FT", "DR_USA_Intersection_MA"])
def test_bench_label_one_recording(benchmark, data_root, scenario):
    tracks = load_tracks(data_root / "recorded_trackfiles" / scenario / "vehicle_tracks_000.csv.gz")
    zones = load_map(data_root / "maps" / f"{scenario}.osm").stop_zones
    samples = benchmark.pedantic(label_recording, args=(tracks, zones, LabelConfig()), rounds=5, iterations=1)
    assert len(samples) > 1000
    if benchmark.stats is not None:
        assert benchmark.stats.stats.max <= 5.0
