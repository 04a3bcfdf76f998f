"""Val AP of a run's saved checkpoints, written into its history as ``val_ap`` rows.

    .venv/bin/python docs/tools/val_curve.py --data benchmark-small.zarr --history RUN/history.jsonl \
        CHECKPOINT [CHECKPOINT ...]

For runs whose in-training val AP (``--val-ap-every``) was measured with other decoding than
today's :func:`dogma_bench.train.validate.validation_ap` (issue 15's runs: those rows decoded at
the 0.1 score threshold, which hid models whose scores were still low). Each checkpoint is
scored with ``validation_ap`` on the val split; the history's old ``val_ap`` rows are replaced
by these, each marked ``"measured": "from the step's checkpoint, after the run"``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def main(argv=None) -> int:
    import torch

    from dogma_bench.models.checkpoint import load_checkpoint
    from dogma_bench.store import open_store
    from dogma_bench.train.validate import validation_ap

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoints", nargs="+", type=Path)
    parser.add_argument("--data", required=True)
    parser.add_argument("--history", required=True, type=Path, help="the run's history.jsonl, rewritten in place")
    parser.add_argument("--frames", type=int, default=30)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    store = open_store(args.data)
    points = []
    for path in args.checkpoints:
        model, config = load_checkpoint(path)
        step = int(config["train"]["steps"])
        ap = validation_ap(model, config, store, args.frames)
        print(f"{path}: step {step}: {ap}", flush=True)
        points.append({"step": step, "val_ap": ap, "measured": "from the step's checkpoint, after the run"})
    rows = [json.loads(line) for line in args.history.read_text().splitlines() if line.strip()]
    rows = [r for r in rows if "val_ap" not in r] + sorted(points, key=lambda r: r["step"])
    args.history.write_text("".join(json.dumps(r) + "\n" for r in rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
