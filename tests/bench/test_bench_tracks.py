"""Reading a 30,000-row recording (MA vehicle_tracks_000: 30,472 rows) must take well under a second.

Run with ``pytest tests/bench/test_bench_tracks.py --benchmark-enable``; without the data it skips.
"""

from __future__ import annotations

import pytest

from idenet_infer.tracks import load_tracks


@pytest.mark.realdata
def test_bench_read_one_recording(benchmark, data_root):
    path = data_root / "recorded_trackfiles" / "DR_USA_Intersection_MA" / "vehicle_tracks_000.csv.gz"
    tracks = benchmark.pedantic(load_tracks, args=(path,), rounds=10, iterations=1)
    assert len(tracks) == 30472
    if benchmark.stats is not None:
        assert benchmark.stats.stats.median < 1.0
