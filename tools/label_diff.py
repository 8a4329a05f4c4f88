"""Compare the rule labels of two checkouts of this project on the shared recordings, pair by pair.

Run from the repository root: ``python tools/label_diff.py OLD_CHECKOUT [--data ROOT] [--json OUT]``, where
OLD_CHECKOUT is a ``git worktree`` of an earlier commit (e.g. ``git worktree add /tmp/v1 5298a8e``). Each
checkout labels every co-present vehicle pair of every recording in its own process (``label_pairs`` with
its own defaults and map reader); the pairs are matched by (scenario, recording, track ids) and the
transitions of the combined label are counted per scenario. For the TTC positives (in both) whose new
window has no paper ``l_start`` (``start_kind`` 2 or 3, labels v2), the old and new TTC window lengths are
compared. This is how docs/DATA.md's "what labels v2 moved" table was made.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from tools._cli import interruptible

_DUMP = r"""
import json, sys
from pathlib import Path
import numpy as np
from idenet_infer.tracks import load_tracks
from idenet_train.labels import LabelConfig, label_pairs
from idenet_train.maps import load_map
root = Path(sys.argv[1])
out = {}
for scen_dir in sorted((root / "recorded_trackfiles").iterdir()):
    osm = root / "maps" / f"{scen_dir.name}.osm"
    if not osm.is_file():
        continue
    zones = load_map(osm).stop_zones
    for f in sorted(scen_dir.glob("vehicle_tracks_*.csv*")):
        t = load_tracks(f)
        r = label_pairs(t, zones, LabelConfig())
        ids = np.array(t.ids, dtype=str)
        for i in range(len(r.pairs)):
            key = f"{scen_dir.name}|{f.name.split('.')[0]}|{ids[r.pairs.a[i]]}|{ids[r.pairs.b[i]]}"
            kind = -1 if getattr(r.ttc, "start_kind", None) is None else int(r.ttc.start_kind[i])
            out[key] = [int(r.combined.whether[i]), int(r.combined.start[i]), int(r.combined.end[i]),
                        int(r.ttc.whether[i]), int(r.ttc.start[i]), int(r.ttc.end[i]), kind]
json.dump(out, sys.stdout)
"""


def dump(checkout: Path, data: Path) -> dict[str, list[int]]:
    """Every pair's combined label and window as labelled by ``checkout``'s code."""
    proc = subprocess.run(
        [sys.executable, "-c", _DUMP, str(data)],
        cwd=checkout,
        capture_output=True,
        text=True,
        check=True,
        env={"PYTHONPATH": str(checkout), "PATH": "/usr/bin:/bin"},
    )
    return json.loads(proc.stdout)


@interruptible("--json was not written")
def main() -> int | None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("old", type=Path)
    parser.add_argument("--data", type=Path, default=Path("../shared/interaction"))
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    old, new = dump(args.old.resolve(), args.data.resolve()), dump(Path.cwd(), args.data.resolve())
    name = {1: "+", 0: "-", -100: "?"}
    table: dict[str, Counter] = {}
    for key, (w_new, *_) in new.items():
        w_old = old.get(key, [0])[0]
        table.setdefault(key.split("|")[0], Counter())[f"{name[w_old]}>{name[w_new]}"] += 1
    for scen, counts in table.items():
        print(scen, dict(sorted(counts.items())))
    windows: dict[str, dict[str, list[int]]] = {}
    for key, rec in new.items():
        if len(rec) < 7 or rec[3] != 1 or rec[6] < 2 or key not in old or old[key][3] != 1:
            continue
        w = windows.setdefault(key.split("|")[0], {"old": [], "new": []})
        w["old"].append(old[key][5] - old[key][4] + 1)
        w["new"].append(rec[5] - rec[4] + 1)
    summary = {}
    for scen, w in windows.items():
        o, n = np.array(w["old"]), np.array(w["new"])
        summary[scen] = {
            "pairs": len(o),
            "old_median": float(np.median(o)),
            "new_median": float(np.median(n)),
            "old_quartiles": np.percentile(o, [25, 75]).tolist(),
            "new_quartiles": np.percentile(n, [25, 75]).tolist(),
            "changed": int(np.sum(o != n)),
        }
        print(scen, "no-start TTC windows (steps), old -> new:", summary[scen])
    if args.json:
        payload = {"transitions": {s: dict(c) for s, c in table.items()}, "no_start_windows": summary}
        args.json.write_text(json.dumps(payload, indent=2) + "\n")


if __name__ == "__main__":
    raise SystemExit(main())
