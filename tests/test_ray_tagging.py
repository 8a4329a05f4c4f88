"""Ray mode: the same events table as tagging each file alone, from actors on a local Ray."""

from __future__ import annotations

from pathlib import Path

import pytest

pytest.importorskip("ray", reason="Ray mode needs the ray extra: pip install 'idenet[ray]'")

from idenet_infer.dataset_tagging import read_events, tag_dataset
from tests import scenes
from tests.dataset_helpers import by_pair, tagged_alone, untrained_model, write_dataset


def test_ray_mode_gives_exactly_the_rows_of_tagging_each_file_alone_and_reports_bad_files(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
):
    import idenet_infer.dataset_tagging as dt

    model = untrained_model(tmp_path / "idenet.onnx")
    root = tmp_path / "interaction"
    files = write_dataset(root)
    bad = root / "recorded_trackfiles" / "SCN_Beta" / "vehicle_tracks_009.csv"
    scenes.write_csv({"track_id": ["1"], "frame_id": [1]}, bad)
    out = tmp_path / "events.parquet"

    monkeypatch.setattr(dt, "usable_cores", lambda: 1)  # a local Ray is capped to this machine's cores too
    report = tag_dataset(root, out, workers=2, model=model, ray_address="local")

    assert report.notes == ("--workers 2 is more than the 1 usable cores: using 1",)
    assert len(report.done) == 5 and report.rows == 75
    assert [f.recording.path for f in report.failed] == [bad]
    assert "missing column(s) timestamp_ms" in report.failed[0].reason
    assert by_pair(read_events(out)) == by_pair(tagged_alone(model, files))


def test_an_address_nothing_listens_at_fails_in_seconds_without_asking_ray(monkeypatch: pytest.MonkeyPatch):
    import socket

    import idenet_infer.ray as backend

    def never(*args, **kwargs):
        raise AssertionError("ray.init retries an unreachable head for minutes, a warning every few seconds")

    monkeypatch.setattr(backend.ray, "init", never)
    with socket.socket() as probe:  # a port that was free a moment ago: nothing listens there now
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    for address in (f"127.0.0.1:{port}", f"ray://127.0.0.1:{port}"):
        with pytest.raises(ConnectionError, match=rf"Ray at {address}: nothing answers on 127.0.0.1:{port} \("):
            backend.connect(address, 1)
    backend.check_reachable("auto")  # Ray's own forms: judged by Ray, quickly


def _listener(reply: bytes | None):
    """A server on a free local port that reads a client's greeting and answers ``reply`` (None: never)."""
    import socket
    import threading

    server = socket.create_server(("127.0.0.1", 0))

    def serve() -> None:
        with server:
            conn, _ = server.accept()
            with conn:
                conn.recv(64)
                if reply is not None:
                    conn.sendall(reply)
                    conn.recv(64)  # until the client hangs up
                else:
                    conn.recv(64)

    threading.Thread(target=serve, daemon=True).start()
    return f"127.0.0.1:{server.getsockname()[1]}"


@pytest.mark.parametrize(
    ("reply", "passes"),
    [
        (bytes([0, 0, 0, 4, 0, 0, 0, 0, 0]), True),  # a gRPC server's SETTINGS frame: a Ray head lets Ray on
        (b"HTTP/1.1 400 Bad Request\r\n\r\n", False),  # the dashboard's port, a web server
        (None, False),  # accepts and never answers
    ],
)
def test_an_address_that_answers_but_not_as_a_ray_head_fails_in_seconds(reply, passes):
    import idenet_infer.ray as backend

    address = _listener(reply)
    if passes:
        backend.check_reachable(address, timeout_s=2.0)
        return
    with pytest.raises(ConnectionError, match=rf"Ray at {address}: {address} answers, but not as a Ray head"):
        backend.check_reachable(address, timeout_s=0.5)


def test_a_cluster_that_cannot_be_reached_fails_before_the_run_makes_its_parts_folder(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
):
    import idenet_infer.ray as backend

    def unreachable(address: str, workers: int) -> bool:
        raise ConnectionError(f"Failed to connect to Ray cluster at {address}")

    monkeypatch.setattr(backend, "connect", unreachable)
    root = tmp_path / "interaction"
    write_dataset(root)
    out = tmp_path / "events.csv"
    with pytest.raises(ConnectionError, match=r"10\.255\.255\.1:6379"):
        tag_dataset(root, out, model=untrained_model(tmp_path / "idenet.onnx"), ray_address="10.255.255.1:6379")
    assert not out.exists() and not (tmp_path / "events.csv.parts").exists()
    tag_dataset(root, out, model=untrained_model(tmp_path / "idenet.onnx"))  # tagged without Ray
    rerun = tag_dataset(root, out, model=untrained_model(tmp_path / "idenet.onnx"), ray_address="10.255.255.1:6379")
    assert len(rerun.skipped) == 5 and rerun.rows == 75  # nothing left to tag: no cluster needed to re-merge
