"""``python -m benchmarks.memory_ablation CHECKPOINT STORE [--frames N]``: how much a recurrent
model's heads depend on its memory, on the val split.

Each val sequence runs online (state carried), then with the state reset before every frame,
then online with every ConvLSTM's output replaced by zeros (forward hooks; the cells' own state
still runs). Printed per ablation: the mean and the largest absolute change of the ``iou`` head,
and the mean over frames of the largest change per frame. A model whose heads move by a few
hundredths under both is a CNN in practice (issue 27).
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import torch

from dogma_bench.models import load_checkpoint
from dogma_bench.models.blocks import ConvLSTMCell
from dogma_bench.models.predict import online_frames
from dogma_bench.store import open_store


def _iou(model, config, store, seq, frames, reset=None) -> np.ndarray:
    return np.stack([f["iou"] for _, f, _ in online_frames(model, config, store, seq, 10, frames, reset)])


def ablation(checkpoint: str, data: str, frames: int | None = None) -> dict:
    model, config = load_checkpoint(checkpoint)
    store = open_store(data)
    changes: dict[str, list[np.ndarray]] = {"reset_every_frame": [], "lstm_output_zeroed": []}
    for seq in store.split("val"):
        online = _iou(model, config, store, seq, frames)
        changes["reset_every_frame"].append(np.abs(_iou(model, config, store, seq, frames, 1) - online))
        hooks = [m.register_forward_hook(lambda _m, _i, out: (torch.zeros_like(out[0]), out[1]))
                 for m in model.modules() if isinstance(m, ConvLSTMCell)]
        try:
            changes["lstm_output_zeroed"].append(np.abs(_iou(model, config, store, seq, frames) - online))
        finally:
            for h in hooks:
                h.remove()
    out = {}
    for name, parts in changes.items():
        d = np.concatenate(parts)
        out[name] = {"mean_abs": float(d.mean()), "max_abs": float(d.max()),
                     "mean_frame_max": float(d.reshape(d.shape[0], -1).max(axis=1).mean())}
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("checkpoint")
    parser.add_argument("store")
    parser.add_argument("--frames", type=int, default=None, help="first frames of each val sequence (default: all)")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    print(json.dumps(ablation(args.checkpoint, args.store, args.frames), indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
