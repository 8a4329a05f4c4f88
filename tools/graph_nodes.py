"""How many nodes an exported graph runs: as exported, and after onnxruntime's optimisation in the SDK's
session (``idenet_infer.tagger``: all optimisations, the CPU provider), subgraphs (the path features' block
loop) included, with the most frequent operators.

Run from the repository root::

    python tools/graph_nodes.py idenet_infer/model/idenet.onnx /tmp/before.onnx

At batch 1 the network's cost is mostly per node (about 1 us each on the 2-core VM), so the count is the
first thing a graph rewrite moves (docs/BENCHMARKS.md). Nothing is written but a temporary file.
"""

from __future__ import annotations

import argparse
import collections
import sys
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tools._cli import interruptible

if TYPE_CHECKING:
    import onnx


def op_types(graph: onnx.GraphProto) -> list[str]:
    """Every node's op type in ``graph`` (an ``onnx.GraphProto``), the nodes of its subgraphs included."""
    import onnx

    ops = []
    for node in graph.node:
        ops.append(node.op_type)
        ops += [op for a in node.attribute if a.type == onnx.AttributeProto.GRAPH for op in op_types(a.g)]
    return ops


def optimised(path: Path) -> onnx.GraphProto:
    """The graph as the SDK's session runs it, after onnxruntime's optimisations."""
    import onnx
    import onnxruntime as ort

    with tempfile.TemporaryDirectory() as folder:
        opts = ort.SessionOptions()
        opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        opts.optimized_model_filepath = str(Path(folder) / "optimised.onnx")
        opts.log_severity_level = 3  # its warning that the file holds hardware-specific nodes: known
        ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
        return onnx.load(opts.optimized_model_filepath).graph


def report(path: Path, top: int = 6) -> str:
    """One line: the counts of ``path`` as exported and optimised, and its ``top`` operators after."""
    import onnx

    exported, after = op_types(onnx.load(path).graph), op_types(optimised(path))
    common = ", ".join(f"{op} {n}" for op, n in collections.Counter(after).most_common(top))
    return f"{path}: {len(exported)} nodes as exported, {len(after)} after onnxruntime's optimisation ({common})"


@interruptible()
def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("graphs", type=Path, nargs="+", help="ONNX files")
    args = parser.parse_args(argv)
    for path in args.graphs:
        if not path.is_file():
            print(f"error: {path}: no such file", file=sys.stderr)
            return 1
    for path in args.graphs:
        try:
            print(report(path))
        except Exception as err:  # onnx's and onnxruntime's own exception types for a file that is no graph
            reason = (str(err).strip().splitlines() or [type(err).__name__])[0]
            print(f"error: {path}: not a readable ONNX graph ({reason[:200]})", file=sys.stderr)
            return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
