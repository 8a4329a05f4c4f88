"""Where an exported graph spends its time on a recording: onnxruntime's profiler over the exact batches
``idenet-tag`` runs (one thread, the SDK's own session options), kernel time by operator, by the model
code's module and by node, and the share of the path features' block loop, the graph's only O(T^2) work.

Run from the repository root::

    python tools/profile_graph.py \
        ../shared/interaction/recorded_trackfiles/DR_USA_Roundabout_FT/vehicle_tracks_000.csv.gz

The loop's subgraph nodes are counted as themselves and the loop node keeps only its own overhead (both
under the loop's module), so the shares add up to the kernel time of the whole graph. One pass tags the
recording (and records its batches), a pass whose events are dropped warms the session up, then
``--passes`` profiled passes run the batches again; their CPU seconds include the profiler's own cost.
Nothing is written but a temporary file.
"""

from __future__ import annotations

import argparse
import bisect
import collections
import json
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tools._cli import interruptible

#: A node whose name holds no module path is counted under this: the preprocessing, pooling and outputs,
#: and nodes onnxruntime fused out of a module's (a GELU of the MLP's pieces is named ``Gelu_token_1``).
GRAPH_LEVEL = "(no module: preprocessing, pooling, outputs, fused nodes)"
LOOP_BODY = "(the path features' block loop and its overhead: O(T^2))"


@dataclass(frozen=True)
class Profile:
    """Kernel microseconds per pass by node, each node's operator and module, the CPU seconds per pass, the
    microseconds of onnxruntime's runs per pass (the kernels' time cannot exceed them), the batches and the
    steps of each pair that ran."""

    node_us: dict[str, float]
    op: dict[str, str]
    module: dict[str, str]
    cpu_s: float
    run_us: float
    batches: int
    steps: np.ndarray

    def total(self, by: dict[str, str]) -> dict[str, float]:
        """Microseconds per pass summed by ``by`` (``self.op`` or ``self.module``), largest first."""
        sums: dict[str, float] = collections.defaultdict(float)
        for node, us in self.node_us.items():
            sums[by[node]] += us
        return dict(sorted(sums.items(), key=lambda kv: -kv[1]))


def module_of(node: str, body: set[str]) -> str:
    """The model code's module a node comes from, read from its name: the top module
    (``/what_head/conv2/Conv`` -> ``what_head``), for the encoder its part (``interaction/embed``) or block
    part (``interaction/blocks.0/spatial``)."""
    if node in body:
        return LOOP_BODY
    parts = [p for p in node.split("/") if p][:-1]  # the last part is the node's own name
    if not node.startswith("/") or not parts or not parts[0][0].islower():  # "/Gather_29/...Fusion": no module
        return GRAPH_LEVEL
    depth = 1 if parts[0] != "interaction" else 3 if len(parts) > 1 and parts[1].startswith("blocks") else 2
    return "/".join(parts[:depth])


def profile(recording: Path, model: Path, passes: int) -> Profile:
    """Tag ``recording`` once with ``model``, keeping its batches, then profile ``passes`` runs of them
    after one warm-up run whose events are dropped (the first calls grow the memory arena)."""
    from idenet_infer import Tagger
    from idenet_infer.tagger import _read_model, _session

    tagger = Tagger(model, threads=1)
    batches: list[dict] = []
    run = tagger.run

    def keep(raw, mask):
        batches.append({"raw": raw, "mask": mask})
        return run(raw, mask)

    tagger.run = keep  # the tag's own batches: pruning, length buckets and padding as idenet-tag runs them
    tagger.tag(recording)
    with tempfile.TemporaryDirectory() as folder:
        session = _session(_read_model(model), model, 1, profile_prefix=str(Path(folder) / "profile"))
        for feeds in batches:
            session.run(None, feeds)
        cpu = time.process_time()
        for _ in range(passes):
            for feeds in batches:
                session.run(None, feeds)
        cpu = (time.process_time() - cpu) / passes
        events = json.loads(Path(session.end_profiling()).read_text())
    runs = [e for e in events if e.get("name") == "model_run"]
    warm = runs[len(batches) - 1]["ts"] + runs[len(batches) - 1]["dur"] if batches else 0
    kernels = [  # (node, event) of every kernel run after the warm-up
        (e["name"].removesuffix("_kernel_time"), e)
        for e in events
        if e.get("cat") == "Node" and e["name"].endswith("_kernel_time") and e["ts"] >= warm
    ]
    op = {node: e.get("args", {}).get("op_name", "?") for node, e in kernels}
    # a subgraph's nodes run inside their loop's kernel span: found by time, not by their names, which
    # onnxruntime may change inside the loop; the loop's own time holds theirs, so it keeps the rest
    loops = sorted((e["ts"], e["ts"] + e["dur"], node) for node, e in kernels if op[node] == "Loop")
    starts = [start for start, _, _ in loops]
    node_us: dict[str, float] = collections.defaultdict(float)
    body: set[str] = set()
    for node, event in kernels:
        node_us[node] += event["dur"] / passes
        k = bisect.bisect_right(starts, event["ts"]) - 1
        if op[node] != "Loop" and k >= 0 and event["ts"] < loops[k][1]:
            body.add(node)
            node_us[loops[k][2]] -= event["dur"] / passes
    steps = np.concatenate([f["mask"].sum(axis=1) for f in batches]) if batches else np.zeros(0, np.int64)
    module = {n: LOOP_BODY if op[n] == "Loop" else module_of(n, body) for n in node_us}
    run_us = sum(e["dur"] for e in runs[len(batches) :]) / passes
    return Profile(dict(node_us), op, module, cpu, run_us, len(batches), steps)


def table(title: str, rows: dict[str, float], total: float, top: int, label: dict[str, str] | None = None) -> str:
    """A markdown table of the ``top`` rows: share of ``total``, ms per pass, name (and ``label``)."""
    lines = [f"| {title} | share | ms per pass |", "|---|---|---|"]
    for name, us in list(rows.items())[:top]:
        shown = f"{name} ({label[name]})" if label else name
        lines.append(f"| {shown} | {us / total:.1%} | {us / 1000:.1f} |")
    return "\n".join(lines)


@interruptible()
def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("recording", type=Path, help="a track file idenet-tag reads")
    parser.add_argument("--model", type=Path, default=None, help="ONNX model (default: the shipped one)")
    parser.add_argument("--passes", type=int, default=3, help="profiled passes over the batches (default 3)")
    parser.add_argument("--top", type=int, default=15, help="rows of each table (default 15)")
    args = parser.parse_args(argv)
    from idenet_infer import DEFAULT_MODEL, IdenetError

    model = args.model or DEFAULT_MODEL
    if args.passes < 1 or args.top < 1:
        print("error: --passes and --top must be at least 1", file=sys.stderr)
        return 1
    try:
        found = profile(args.recording, model, args.passes)
    except (IdenetError, OSError) as err:  # a missing or bad recording or model: one line
        print(f"error: {err}", file=sys.stderr)
        return 1
    total = sum(found.node_us.values())
    if not total:
        print(f"error: {args.recording}: no pair ran the network, nothing to profile", file=sys.stderr)
        return 1
    nodes = dict(sorted(found.node_us.items(), key=lambda kv: -kv[1]))
    print(
        f"{args.recording} with {model}: {len(found.steps):,} pairs in {found.batches} batches (median "
        f"{np.median(found.steps):g} steps, the longest {found.steps.max()}); {found.cpu_s:.3f} CPU-s per pass "
        f"(profiled), kernel time {total / 1e6:.3f} s of {found.run_us / 1e6:.3f} s in onnxruntime's runs "
        f"({len(nodes)} nodes); the block loop "
        f"{found.total(found.module).get(LOOP_BODY, 0.0) / total:.1%}"
    )
    for title, rows, label in (
        ("operator", found.total(found.op), None),
        ("module", found.total(found.module), None),
        ("node", nodes, found.op),
    ):
        print()
        print(table(title, rows, total, args.top, label))
    return 0


if __name__ == "__main__":
    sys.exit(main())
