"""The store: build throughput and where the time goes, size on disk, read and loader speed.

- build: ``datasets/small.toml`` sequences built in this process (1 worker) and on 2 local Dask
  worker processes, frames per second, and the time per stage (simulate / DOGMa / write);
- size per frame and compression ratio against the raw arrays (float16 DOGMa + uint8 cells);
- reading one sequence's DOGMa from the store against reading the same raw array from ``.npy``;
- the torch loader (``DogmaWindows``, 2 worker processes, windows of 8 frames) against what one
  training step consumes. Until the models issue lands, the step is that of a small real
  encoder-decoder CNN (conv 7->32->64 stride 2, deconv back, 120 output channels) on the same
  windows, forward and backward with Adam; the ratio is frames delivered / frames consumed per s.
"""

from __future__ import annotations

import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import DataLoader

from dogma_bench.pipeline import build_store
from dogma_bench.store import open_store
from dogma_bench.store.check import store_info
from dogma_bench.store.torch_dataset import DogmaWindows, collate_windows

DATASETS = Path(__file__).resolve().parents[1] / "datasets"


def _proxy_net() -> torch.nn.Module:
    return torch.nn.Sequential(
        torch.nn.Conv2d(7, 32, 3, padding=1), torch.nn.ReLU(),
        torch.nn.Conv2d(32, 64, 3, stride=2, padding=1), torch.nn.ReLU(),
        torch.nn.ConvTranspose2d(64, 32, 4, stride=2, padding=1), torch.nn.ReLU(),
        torch.nn.Conv2d(32, 153, 1),  # 1 static + 120 iou + 10 + 10 + 12 offsets
    )


def run(quick: bool = False, full: bool = False) -> dict:
    work = Path(tempfile.mkdtemp(prefix="dogma-bench-store-"))
    try:
        n = 1 if quick else 2
        serial = build_store(DATASETS / "small.toml", work / "serial.zarr", sequences=n, workers=1, progress=False)
        parallel = build_store(DATASETS / "small.toml", work / "parallel.zarr", sequences=2 * n, workers=2, progress=False)
        result = {
            "build_serial_frames_per_s": round(serial.frames / serial.seconds, 2),
            "build_2_workers_frames_per_s": round(parallel.frames / parallel.seconds, 2),
            "stage_seconds_per_frame": {k: round(v / serial.frames, 4) for k, v in serial.stage_seconds.items()},
        }
        info = store_info(open_store(work / "serial.zarr"))
        result["bytes_per_frame"] = int(info.size_bytes / info.frames)
        result["compression_ratio"] = round(info.raw_bytes / info.size_bytes, 2)
        store = open_store(work / "serial.zarr")
        seq = store.sequences[0]
        data = store.group(seq)["dogma"][...]
        np.save(work / "raw.npy", data)
        zarr_s = npy_s = np.inf
        for _ in range(3):  # best of three, both from the page cache
            t0 = time.perf_counter()
            store.group(seq)["dogma"][...]
            zarr_s = min(zarr_s, time.perf_counter() - t0)
            t0 = time.perf_counter()
            np.load(work / "raw.npy")
            npy_s = min(npy_s, time.perf_counter() - t0)
        result["read_frames_per_s"] = round(data.shape[0] / zarr_s, 1)
        result["read_npy_frames_per_s"] = round(data.shape[0] / npy_s, 1)

        ds = DogmaWindows(str(work / "serial.zarr"), split="train", window=8, stride=1)
        loader = DataLoader(ds, batch_size=1, num_workers=2, shuffle=True, collate_fn=collate_windows,
                            generator=torch.Generator().manual_seed(0))
        t0 = time.perf_counter()
        frames = 0
        for i, batch in enumerate(loader):
            frames += batch["x"].shape[0] * batch["x"].shape[1]
            if i >= (20 if quick else 80):
                break
        load_fps = frames / (time.perf_counter() - t0)
        net = _proxy_net()
        opt = torch.optim.Adam(net.parameters(), lr=1e-4)
        x = batch["x"][0]  # [8, 7, rows, cols]: one window as a batch of frames
        for _ in range(2):
            net(x).square().mean().backward()
        steps = 3 if quick else 10
        t0 = time.perf_counter()
        for _ in range(steps):
            opt.zero_grad()
            net(x).square().mean().backward()
            opt.step()
        step_s = (time.perf_counter() - t0) / steps
        consume_fps = x.shape[0] / step_s
        result.update({
            "loader_frames_per_s_2_workers": round(load_fps, 1),
            "proxy_training_step_s": round(step_s, 3),
            "training_consumes_frames_per_s": round(consume_fps, 1),
            "loader_over_training": round(load_fps / consume_fps, 1),
            "torch_threads": torch.get_num_threads(),
        })
        print(f"build ({n} sequence(s) of datasets/small.toml): {result['build_serial_frames_per_s']} frames/s in one process, "
              f"{result['build_2_workers_frames_per_s']} frames/s on 2 Dask workers")
        print("  seconds per frame by stage:", result["stage_seconds_per_frame"])
        print(f"store: {result['bytes_per_frame'] / 1024:.1f} KiB per frame, {result['compression_ratio']}x smaller than raw")
        print(f"read one sequence: {result['read_frames_per_s']} frames/s from the store vs {result['read_npy_frames_per_s']} from .npy")
        print(f"loader: {result['loader_frames_per_s_2_workers']} frames/s (2 workers) vs a training step consuming "
              f"{result['training_consumes_frames_per_s']} frames/s: {result['loader_over_training']}x (target >= 10x)")
        return result
    finally:
        shutil.rmtree(work, ignore_errors=True)
