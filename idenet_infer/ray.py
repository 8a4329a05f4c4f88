"""Tagging a dataset's recordings on Ray: the same job as the worker pool, on a cluster.

Optional extra ``idenet[ray]``; nothing in the core SDK imports this module. It is the executor behind
``tag_dataset(..., ray_address=...)``: resume, failure reporting and the merged events table stay in
:mod:`idenet_infer.dataset_tagging` on the driver, so Ray mode writes exactly what folder mode writes.

Recordings go to a pool of actors, each holding one 1-thread :class:`~idenet_infer.tagger.Tagger`
(the model is loaded once per actor, not once per recording) and reserving one CPU, so Ray spreads
``workers`` actors (at most one per CPU of the cluster) over its nodes. Rows come back to the driver
(a recording's events are a few hundred KB), so workers read the track files but never the output.
Every worker node needs ``idenet`` installed (it brings the shipped model) and the track files at the
same path as on the driver (shared storage); a custom ``model`` path must be readable there too.
"""

from __future__ import annotations

import contextlib
import os
import socket
from collections.abc import Iterator
from pathlib import Path

import ray
from ray.util import ActorPool

from idenet_infer.recordings import Outcome, Recording, tag_recording
from idenet_infer.tagger import Tagger


@ray.remote(num_cpus=1)
class TaggerActor:
    """One model session, kept for all the recordings this actor is given."""

    def __init__(self, model: str | None) -> None:
        self._tagger = Tagger(model, threads=1)

    def tag(self, path: str, min_overlap_s: float, agent_types: tuple[str, ...] = ()) -> tuple[str, Outcome]:
        """The outcome with the path it belongs to: results come back in completion order."""
        return path, tag_recording(self._tagger, Path(path), min_overlap_s, agent_types)


#: Seconds a cluster's ``HOST:PORT`` may take to accept a connection (and to answer it) before it counts
#: as unreachable.
CONNECT_TIMEOUT_S = 5.0
#: The HTTP/2 client preface and an empty SETTINGS frame. A Ray head's GCS and its client server are gRPC
#: servers, which answer with a SETTINGS frame of their own (HTTP/2's server preface, RFC 9113 3.4);
#: anything else listening there (Ray's dashboard on 8265, a web server) does not.
HTTP2_PREFACE = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n" + bytes([0, 0, 0, 4, 0, 0, 0, 0, 0])
#: The frame type of SETTINGS, the fourth byte of a frame's 9-byte header.
SETTINGS_FRAME = 4


def check_reachable(address: str, timeout_s: float = CONNECT_TIMEOUT_S) -> None:
    """``ConnectionError`` naming ``address`` when nothing accepts a connection at its host and port, or
    what does is no gRPC server, so no Ray head.

    Ray itself retries such an address for minutes, printing a C++ warning line every few seconds; a TCP
    connect and the HTTP/2 greeting answer in at most twice ``timeout_s``. ``local`` and ``auto`` (and any
    form that is not ``[ray://]HOST:PORT``) are left to Ray, which judges them quickly.
    """
    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if address in ("local", "auto") or not sep or not port.isdigit():
        return
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s) as sock:
            sock.sendall(HTTP2_PREFACE)
            header = _read_upto(sock, 9)
    except OSError as err:
        reason = "timed out" if isinstance(err, TimeoutError) else (err.strerror or str(err))
        raise ConnectionError(
            f"Ray at {address}: nothing answers on {host}:{port} ({reason}); is the head running?"
        ) from None
    if len(header) < 9 or header[3] != SETTINGS_FRAME:
        raise ConnectionError(
            f"Ray at {address}: {host}:{port} answers, but not as a Ray head (no gRPC there); give the address "
            "`ray start --head` printed (its port 6379 by default, 10001 for ray://), not the dashboard's"
        )


def _read_upto(sock: socket.socket, n: int) -> bytes:
    """Up to ``n`` bytes, fewer when the peer closes or stops answering within the socket's timeout."""
    data = b""
    try:
        while len(data) < n and (chunk := sock.recv(n - len(data))):
            data += chunk
    except TimeoutError:
        pass
    return data


def connect(address: str, workers: int) -> bool:
    """Join the cluster at ``address`` or, for ``"local"``, start a local Ray with ``workers`` CPUs.

    Returns whether this call started Ray (and so should shut it down); an already running Ray
    (e.g. a notebook that called ``ray.init`` itself) is used as it is. An address nothing answers at
    fails in seconds (:func:`check_reachable`).
    """
    if ray.is_initialized():
        return False
    check_reachable(address)
    if address == "local":
        ray.init(num_cpus=workers, include_dashboard=False, logging_level="ERROR")
    else:
        ray.init(address=address, logging_level="ERROR")
    return True


@contextlib.contextmanager
def session(address: str, workers: int) -> Iterator[None]:
    """Ray joined (or started) for a whole fresh run, so that a cluster that cannot be reached fails before
    the run makes its parts folder; shut down afterwards when this call started it (:func:`tag_recordings`
    inside uses the running Ray as it is)."""
    started = connect(address, workers)
    try:
        yield
    finally:
        if started:
            ray.shutdown()


def tag_recordings(
    recordings: list[Recording],
    *,
    model: str | os.PathLike | None,
    min_overlap_s: float,
    workers: int,
    address: str,
    agent_types: tuple[str, ...] = (),
) -> Iterator[tuple[Recording, Outcome]]:
    """Outcomes as recordings finish, in any order, from ``workers`` actors on the Ray at ``address``."""
    started = connect(address, workers)
    try:
        model_arg = str(Path(model).resolve()) if model is not None else None
        # actors beyond the cluster's CPUs would never start, and the recordings given to them never finish
        cpus = int(ray.cluster_resources().get("CPU", 1))
        actors = [TaggerActor.remote(model_arg) for _ in range(max(1, min(workers, cpus, len(recordings))))]
        by_path = {str(rec.path): rec for rec in recordings}
        pool = ActorPool(actors)
        tasks = pool.map_unordered(lambda actor, p: actor.tag.remote(p, min_overlap_s, agent_types), list(by_path))
        for path, outcome in tasks:
            yield by_path[path], outcome
    finally:
        if started:
            ray.shutdown()
