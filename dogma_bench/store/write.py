"""Writing a store: the root (created once, checked on every resume) and one sequence group.

Every sequence group is written by exactly one task and carries its completion marker
(``complete = true`` in its attributes) written last, after its digest; a group without it is
half-written and is rebuilt from scratch.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
import zarr
from zarr.codecs import ZstdCodec

from dogma_bench import __version__
from dogma_bench.conventions import CHANNELS
from dogma_bench.geometry import rasterize_boxes
from dogma_bench.grid import GridSpec
from dogma_bench.store.fingerprint import ArrayHasher, array_digest, fingerprint_header, sequence_digest
from dogma_bench.store.format import (
    CLASS_NAMES,
    FORMAT_NAME,
    FORMAT_VERSION,
    LABEL_BOX_COLUMNS,
    SEQUENCES,
    TRUTH_BOX_COLUMNS,
    StoreError,
    check_sequence_id,
)
from dogma_bench.store.read import root_attrs
from dogma_bench.store.tables import write_table

__all__ = ["FRAMES_PER_CHUNK", "FrameArray", "SequenceResult", "ensure_writable", "float16_frame", "mark_complete", "object_counts", "prepare_store", "store_header", "update_root_attrs",
           "write_sequence"]

_ZSTD = ZstdCodec(level=3)
#: frames per chunk of the per-frame arrays (the DOGMa one channel at a time): a one-second chunk.
#: zarr spends ~0.5 ms on every chunk it reads whatever its size, so one frame per chunk made
#: scoring's reads of a split's m_occ and cells mostly overhead (and decompressed all 7 DOGMa
#: channels to use one); a training window of 8-16 frames reads 1-3 chunk rows. Measured in
#: benchmarks/README.md (issue 29's fifth round).
FRAMES_PER_CHUNK = 10
# the per-frame arrays: level 1 compresses a DOGMa frame 1.6-1.8x faster than level 3 for 0-2 %
# more bytes (float16 velocities and variances are noise to any level; docs/store-format.md)
_FRAME_ZSTD = ZstdCodec(level=1)


#: values per torch conversion call: below torch's grain size (32 768 values) a conversion runs in
#: the calling thread, so no OpenMP pool wakes up (its threads then spin after every frame, taking
#: the CPU of the build's other worker process)
_F16_PIECE = 1 << 15


def float16_frame(values: np.ndarray) -> np.ndarray:
    """``values`` as float16, rounded to nearest even as NumPy's ``astype`` does, bit for bit.

    Through torch because NumPy converts float32 to float16 one value at a time (22 ms for one
    paper-scale frame of 5.7·10⁶ values, a fifth of writing it), where torch uses the CPU's
    F16C conversion instructions (2 ms); both are IEEE round-to-nearest-even, overflow to inf and
    subnormals included (tested against NumPy). Converted in pieces of ``_F16_PIECE`` values in
    this thread."""
    import torch  # lazily: the store's readers and the CLI's start-up need no torch

    array = np.ascontiguousarray(values, dtype=np.float32)
    out = np.empty(array.shape, np.float16)
    src, dst = torch.from_numpy(array.reshape(-1)), torch.from_numpy(out.reshape(-1))
    for start in range(0, src.shape[0], _F16_PIECE):
        dst[start : start + _F16_PIECE].copy_(src[start : start + _F16_PIECE])
    return out


def store_header(recipe: dict, grid: GridSpec, dt: float, seed: int, sequences: list[str], splits: dict,
                 filter_params: dict, sensor_model: dict, source: str = "simulation") -> dict:
    """Root attributes of a new store (the fingerprint is added when it is complete).

    ``recipe``, ``filter_params`` and ``sensor_model`` are what made the data, as plain JSON
    (:func:`dogma_bench.pipeline.sequence.definition` gives them for a recipe).
    """
    return {
        "format": FORMAT_NAME,
        "format_version": FORMAT_VERSION,
        "grid": grid.to_dict(),
        "channels": list(CHANNELS),
        "dt": float(dt),
        "recipe": recipe,
        "seed": int(seed),
        "sequences": list(sequences),
        "splits": {k: list(v) for k, v in splits.items()},
        "filter_params": filter_params,
        "sensor_model": sensor_model,
        "toolkit_version": __version__,
        "source": source,
        "fingerprint": None,
    }


class FrameArray:
    """An array written one frame at a time, hashed as it goes, stored :data:`FRAMES_PER_CHUNK`
    frames to a chunk (with ``per_channel``, one channel of them: ``[frames, 1, rows, cols]``).

    Frames are gathered into blocks of about ``block_bytes`` (whole chunks) and stored one block
    per call, so the store's per-call overhead (an event-loop round trip per write) is paid once
    per block. :meth:`entry` stores what is pending; the array is complete once it has been called.
    The digest is of the values alone (:mod:`dogma_bench.store.fingerprint`): any chunking of the
    same frames gives the same digest, and stores written one frame per chunk read the same."""

    def __init__(self, group: zarr.Group, path: str, shape: tuple[int, ...], dtype: str, dims: list[str], attrs: dict | None = None,
                 block_bytes: int = 8 << 20, per_channel: bool = False):
        parent, _, name = path.rpartition("/")
        target = group.require_group(parent) if parent else group
        chunk_frames = max(1, min(shape[0], FRAMES_PER_CHUNK))
        chunks = (chunk_frames, 1, *shape[2:]) if per_channel else (chunk_frames, *shape[1:])
        self.array = target.create_array(
            name, shape=shape, chunks=chunks, dtype=dtype, compressors=_FRAME_ZSTD, fill_value=0,
            dimension_names=dims, attributes=attrs or {}, overwrite=True,
        )
        self.path = path
        self.dtype = np.dtype(dtype)
        self.hasher = ArrayHasher()
        self.next = 0
        frame_bytes = max(1, int(np.prod(shape[1:], dtype=np.int64)) * self.dtype.itemsize)
        block = max(chunk_frames, block_bytes // frame_bytes // chunk_frames * chunk_frames)  # whole chunks per call
        self._block = np.empty((max(1, min(shape[0], block)), *shape[1:]), self.dtype)
        self._start = 0  # the first frame held in the block

    def write(self, frame: int, values: np.ndarray) -> None:
        if frame != self.next:
            raise RuntimeError(f"{self.path}: frames must be written in order (got {frame}, expected {self.next})")
        values = np.asarray(values, dtype=self.dtype)
        self._block[frame - self._start] = values
        self.hasher.update(values)
        self.next += 1
        if self.next - self._start == len(self._block):
            self.flush()

    def write_fill(self, frame: int) -> None:
        """Frame ``frame`` is all fill value (0). A chunk all of fill value is never stored
        (zarr's ``write_empty_chunks`` is off), so reading it gives zeros."""
        self.write(frame, np.zeros(self.array.shape[1:], self.dtype))

    def flush(self) -> None:
        """Store the frames gathered so far (one call). Called when the block is full (it ends on
        a chunk boundary) and by :meth:`entry` (the array's last frames)."""
        if self.next > self._start:
            self.array[self._start : self.next] = self._block[: self.next - self._start]
        self._start = self.next

    def entry(self) -> tuple[str, tuple[int, ...], str]:
        self.flush()
        return (str(self.dtype), tuple(self.array.shape), self.hasher.hexdigest())


@dataclass
class SequenceResult:
    """What a sequence task reports back to the build."""

    sequence: str
    frames: int
    digest: str
    objects: dict
    seconds: dict = field(default_factory=dict)
    #: ``{path: (dtype, shape, digest)}`` of the arrays written that stay as written (the labels'
    #: empty placeholders are left out: the labeller rewrites them), for a digest restamped in the
    #: same process
    entries: dict = field(default_factory=dict, repr=False)


def _truth_boxes_by_frame(truth: pd.DataFrame) -> dict[int, np.ndarray]:
    """``{frame: boxes [n, 5] (x, y, width, length, yaw)}`` in row order."""
    frames = truth["frame"].to_numpy()
    values = truth[["x", "y", "width", "length", "yaw"]].to_numpy(np.float64)
    order = np.argsort(frames, kind="stable")
    present, starts = np.unique(frames[order], return_index=True)
    return {int(f): values[idx] for f, idx in zip(present, np.split(order, starts[1:]))}


def _truth_cells_frame(boxes: np.ndarray | None, grid: GridSpec) -> np.ndarray:
    mask = np.zeros(grid.shape, dtype=bool)
    if boxes is not None:
        rasterize_boxes(mask, grid, boxes)
    return mask


def object_counts(truth: pd.DataFrame) -> dict:
    """Per class: distinct tracks and boxes (track-frames)."""
    out = {}
    for cls in CLASS_NAMES:
        rows = truth[truth["cls"] == cls]
        out[cls] = {"tracks": int(rows["track_id"].nunique()), "boxes": int(len(rows))}
    return out


def write_sequence(root: zarr.Group, seq_id: str, sim, grid: GridSpec, states, seconds: dict | None = None,
                   seed: int | None = None, complete: bool = True, masses: np.ndarray | None = None) -> SequenceResult:
    """Write one sequence group from a simulation (or recording) and its DOGMa states.

    ``sim`` is a :class:`dogma_bench.sim.SimSequence` or a recording with the same ``frames``,
    ``dt``, ``ego_poses`` and ``truth``; ``states`` yields ``(frame, state)`` with state float32
    ``[7, rows, cols]``. The labels are left empty (status ``none``). A group of the same id is
    replaced. With ``complete`` the completion marker is written last (:func:`mark_complete`);
    without it the caller adds to the group (the labels) and marks it complete itself.
    ``masses``: float16 ``[frames, 2, rows, cols]`` that receives each frame's stored ``m_occ,
    m_free`` (the values written), so that the labelling need not read them back.
    """
    check_sequence_id(seq_id)
    seconds = dict(seconds or {})
    parent = root.require_group(SEQUENCES)
    if seq_id in parent:
        del parent[seq_id]
    group = parent.create_group(seq_id)
    group.attrs.update({"seed": seed, "frames": sim.frames, "complete": False})
    group.require_group("truth")
    group.require_group("labels")
    T = sim.frames
    dogma = FrameArray(group, "dogma", (T, len(CHANNELS), grid.rows, grid.cols), "float16",
                       ["frame", "channel", "row", "col"], {"channels": list(CHANNELS), "units": "masses 1; velocities m/s; variances m^2/s^2"},
                       per_channel=True)
    truth_cells = FrameArray(group, "truth/cells", (T, grid.rows, grid.cols), "uint8", ["frame", "row", "col"],
                             {"meaning": "1 where a road user's box covers the cell centre"})
    label_cells = FrameArray(group, "labels/cells", (T, grid.rows, grid.cols), "uint8", ["frame", "row", "col"],
                             {"values": {"0": "free/unknown", "1": "static", "2": "dynamic"}})
    group["labels"].attrs["status"] = "none"  # filled in by the label generation
    truth_by_frame = _truth_boxes_by_frame(sim.truth)
    filter_s = write_s = 0.0
    t0 = time.perf_counter()
    for t, state in states:
        t1 = time.perf_counter()
        filter_s += t1 - t0
        stored = float16_frame(state)
        dogma.write(t, stored)
        if masses is not None:
            masses[t] = stored[:2]
        truth_cells.write(t, _truth_cells_frame(truth_by_frame.get(t), grid))
        label_cells.write_fill(t)
        t0 = time.perf_counter()
        write_s += t0 - t1
    t1 = time.perf_counter()
    entries = {a.path: a.entry() for a in (dogma, truth_cells, label_cells)}
    poses = np.asarray(sim.ego_poses, dtype=np.float64)
    group.create_array("ego_pose", data=poses, chunks=poses.shape, compressors=_ZSTD, dimension_names=["frame", "pose"],
                       attributes={"columns": ["x", "y", "yaw"], "units": "m, m, rad (world frame)"}, overwrite=True)
    entries["ego_pose"] = (str(poses.dtype), poses.shape, array_digest(poses))
    for path, df, columns in (("truth/boxes", sim.truth, TRUTH_BOX_COLUMNS),
                              ("labels/boxes", pd.DataFrame(columns=list(LABEL_BOX_COLUMNS)), LABEL_BOX_COLUMNS)):
        for col, values in write_table(group, path, df, columns).items():
            entries[f"{path}/{col}"] = (str(values.dtype), values.shape, array_digest(values))
    digest = sequence_digest(entries)
    seconds["dogma"] = seconds.get("dogma", 0.0) + filter_s  # sensor model and filter
    seconds["write"] = write_s + time.perf_counter() - t1
    as_written = {k: v for k, v in entries.items() if not k.startswith("labels/")}
    result = SequenceResult(seq_id, T, digest, object_counts(sim.truth), seconds, as_written)
    group.attrs["digest"] = digest
    return mark_complete(group, result) if complete else result


def mark_complete(group: zarr.Group, result: SequenceResult) -> SequenceResult:
    """Stamp a sequence group's digest, object counts and timings, then its completion marker (last)."""
    group.attrs.update({"digest": result.digest, "objects": result.objects,
                        "seconds": {k: round(v, 3) for k, v in result.seconds.items()}})
    group.attrs["complete"] = True  # the completion marker, last
    return result


def ensure_writable(out: str) -> None:
    """Raise StoreError if ``out`` cannot be written as a store (e.g. a plain file)."""
    if isinstance(out, str) and "://" not in out:
        path = Path(out)
        if path.exists() and not path.is_dir():
            raise StoreError(f"--out {out!r} is a file, not a store folder; choose a new path such as data.zarr")


def _is_empty_dir(path: str) -> bool:
    p = Path(path)
    return p.is_dir() and not any(p.iterdir())


def prepare_store(out: str, header: dict) -> zarr.Group:
    """Create the store, or check that an existing one was built from the same definition."""
    ensure_writable(out)
    local = "://" not in out
    existing = root_attrs(out)
    if existing is None:
        if local and Path(out).exists() and not _is_empty_dir(out):
            raise StoreError(f"--out {out!r} exists and is not a dogma-bench store; it was left untouched: choose a new path, "
                             "or pass --overwrite to replace it")
        if not local:
            try:
                listed = zarr.open_group(out, mode="r")
                if list(listed.keys()) or dict(listed.attrs):
                    raise StoreError(f"--out {out!r} holds other data; it was left untouched: choose a new path")
            except StoreError:
                raise
            except Exception:  # noqa: BLE001 - nothing there yet
                pass
        root = zarr.open_group(out, mode="w")
        root.attrs.update(header)
        root.require_group(SEQUENCES)
        return root
    ours, theirs = fingerprint_header(header), fingerprint_header(existing)
    if ours != theirs:
        differing = sorted(k for k in ours if ours[k] != theirs.get(k))
        raise StoreError(
            f"--out {out!r} holds a store built from a different definition (differs in: {', '.join(differing)}); "
            "it was left untouched: rebuild with the same recipe, --seed and --sequences to resume it, choose a new path, "
            "or pass --overwrite to replace it"
        )
    return zarr.open_group(out, mode="r+")


def update_root_attrs(path: str, updates: dict) -> None:
    """Add or replace root attributes of an existing store (e.g. the fitted anchors); the driver alone writes the root."""
    zarr.open_group(path, mode="r+").attrs.update(updates)
