"""The prediction format: what a model submits to the harness, and its validation.

A prediction set is a Zarr v3 group (spec: ``docs/predictions.md``)::

    zarr.json            attributes: format "dogma-bench-predictions", format_version 1, meta {...}
    boxes/<column>       one 1-D array per column: sequence (codes into the attribute
                         ``sequences``), frame, x, y, width, length, yaw, score; optional
                         track_id (a model's own track ids)
    dynamic/<sequence>   float16 [frame, row, col]: predicted probability that the cell is dynamic

``meta``: model, team, code (an http(s) link), checkpoint_sha256, data_fingerprint, split,
hardware, ms_per_frame. Every problem is reported in one line with counts, as a
:class:`PredictionError` (exit code 2 on the command line).

A prediction set comes from a stranger (``docs/security.md``): it is read only inside its own
folder (no link out of it, no device or FIFO: :func:`dogma_bench.confined.check_confined`), and
every size it states (rows of the box columns, chunk shapes, boxes in one frame) is checked
against the memory budget (:mod:`dogma_bench.limits`) before anything of that size is read.
"""

from __future__ import annotations

import math
import os
import re
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import numpy as np
import pandas as pd
import zarr
from zarr.codecs import ZstdCodec

from dogma_bench import damage
from dogma_bench.atomic import replacing
from dogma_bench.confined import check_confined
from dogma_bench.conventions import DEFAULT_CODE, DEFAULT_TEAM
from dogma_bench.errors import DogmaBenchError
from dogma_bench.limits import check_budget
from dogma_bench.protocol import DEFAULT_TRACK_MIN_SCORE  # the tracker's gate for sets that name none
from dogma_bench.store.format import check_sequence_id
from dogma_bench.store.read import Store

__all__ = ["PredictionError", "PredictionSet", "META_FIELDS", "DEFAULT_TRACK_MIN_SCORE", "check_new_path", "prediction_meta", "write_predictions", "write_prediction_set",
           "read_predictions", "validate_predictions", "block_frames", "DYNAMIC_CHUNK_FRAMES", "as_float32"]

FORMAT_NAME = "dogma-bench-predictions"
FORMAT_VERSION = 1
#: stored box column -> dtype (besides ``sequence``, stored as codes, and the optional ``track_id``)
BOX_DTYPES = {"frame": "int32", "x": "float64", "y": "float64", "width": "float64", "length": "float64", "yaw": "float64", "score": "float64"}
META_FIELDS = {
    "model": str, "team": str, "code": str, "checkpoint_sha256": str, "data_fingerprint": str, "split": str,
    "hardware": str, "ms_per_frame": float,
}
#: optional meta fields and the values they take: ``supervision``, what the model's training
#: targets came from (``labels``: the automatic labels, the paper's protocol; ``truth``: the
#: simulator's truth; ``none``: no training, e.g. the naive reference); ``track_min_score``, the
#: least score of the boxes the harness's tracker follows (the model's operating point, a
#: number in [0, 1]; default :data:`DEFAULT_TRACK_MIN_SCORE`); ``reset_state_every``, the
#: frames after which the model's recurrent state was reset to zero (1: no memory, the memory
#: ablation; absent: never, the state carried through each whole sequence)
OPTIONAL_META_FIELDS = {"supervision": ("labels", "truth", "none"), "track_min_score": float, "reset_state_every": int}
#: the largest ``reset_state_every`` accepted (frames)
MAX_RESET_STATE_EVERY = 10**9
#: the largest ``ms_per_frame`` believed: an hour per frame (a larger one is a typo or a bomb)
MAX_MS_PER_FRAME = 3.6e6
#: dtypes of the ``dynamic`` arrays (docs/predictions.md; the writer stores float16)
DYNAMIC_DTYPES = ("float16", "float32")
#: bytes held per box row while a set is read and validated: the columns (9 × 8), the frame's
#: object column of sequence names, the validation's copies and masks and the duplicate check's hashes
BOX_ROW_BYTES = 512
#: the largest ``zarr.json`` read (its attributes are parsed whole): 64 MiB
MAX_METADATA_BYTES = 64 << 20
#: ``data_fingerprint`` of predictions on a store whose build has not finished (no fingerprint yet)
NO_FINGERPRINT = "0" * 64
#: frames per chunk of the ``dynamic`` arrays :func:`write_predictions` stores (sets chunked
#: otherwise, e.g. one frame per chunk, are read all the same): zarr's own cost per chunk read
#: (~0.5 ms) was most of the time spent reading a set stored one frame per chunk
DYNAMIC_CHUNK_FRAMES = 25
#: frames per block of the dynamic scores read at once: at least this many...
MIN_BLOCK_FRAMES = DYNAMIC_CHUNK_FRAMES
#: ...and as many as fit this budget at :data:`BLOCK_BYTES_PER_CELL` (every call to zarr costs
#: milliseconds of its async machinery, so a few large reads beat many small ones)
BLOCK_BYTES = 64 << 20
#: bytes per cell and frame held while a block is scored: the predicted score as float16 and
#: float32, the DOGMa's m_occ as float32, truth and label cells, masks and positions
BLOCK_BYTES_PER_CELL = 16
#: bytes of a set's dynamic scores (as stored) that validation keeps for the scoring pass
#: to use instead of reading them again; beyond this, scoring reads them a second time
KEEP_DYNAMIC_BYTES = 512 << 20
_SHA = re.compile(r"^[0-9a-f]{64}$")


def block_frames(cells_per_frame: int) -> int:
    """Frames per block of the streamed reads (validation and segmentation share it, so that the
    blocks validation keeps are the ones scoring asks for): :data:`BLOCK_BYTES` at
    :data:`BLOCK_BYTES_PER_CELL`, at least :data:`MIN_BLOCK_FRAMES`, in whole chunks of
    :data:`DYNAMIC_CHUNK_FRAMES` (no chunk read twice). For 192 × 192 cells 100."""
    fit = BLOCK_BYTES // max(1, BLOCK_BYTES_PER_CELL * cells_per_frame)
    return max(MIN_BLOCK_FRAMES, fit // DYNAMIC_CHUNK_FRAMES * DYNAMIC_CHUNK_FRAMES)
_ZSTD = ZstdCodec(level=3)
#: every float16 bit pattern's float32 value (numpy's own conversion): a table look-up converts ~2x faster than astype
_FLOAT16_TO_32 = np.arange(1 << 16, dtype=np.uint16).view(np.float16).astype(np.float32)


#: float16 bit patterns of 1.0 and of -0.0: the scores in [0, 1] are the patterns up to the first, and the second
_FLOAT16_ONE, _FLOAT16_NEGATIVE_ZERO = 0x3C00, 0x8000


def as_float32(values: np.ndarray) -> np.ndarray:
    """``values`` as float32 (float16 by a table of every bit pattern's value: the same values as ``astype``)."""
    if values.dtype == np.float16:
        return np.take(_FLOAT16_TO_32, values.view(np.uint16))
    return values.astype(np.float32, copy=False)


def _in_unit_interval(values: np.ndarray) -> bool:
    """Every value is a number in [0, 1] (no NaN or inf). float16 is tested on its bit patterns
    (an integer maximum, without converting the block: converting was most of validation's time)."""
    if values.dtype == np.float16:
        bits = values.view(np.uint16)
        if values.size == 0 or bits.max() <= _FLOAT16_ONE:
            return True
        return bool(np.all((bits <= _FLOAT16_ONE) | (bits == _FLOAT16_NEGATIVE_ZERO)))
    low, high = values.min(initial=0.0), values.max(initial=0.0)  # NaN propagates and fails the test
    return bool(0 <= low and high <= 1)


class PredictionError(DogmaBenchError, ValueError):
    """A prediction set is malformed or does not fit the data set it claims to be for."""


@dataclass
class PredictionSet:
    """A loaded prediction set: its meta block, boxes (with a ``sequence`` column) and the
    per-cell dynamic scores (read lazily per sequence)."""

    path: str
    meta: dict
    boxes: pd.DataFrame
    group: zarr.Group
    #: nodes opened so far by :meth:`array` (opening one parses its ``zarr.json``; a set is not written while scored)
    _nodes: dict = field(default_factory=dict, repr=False, compare=False)
    #: ``(sequence, start, stop) -> block`` of dynamic scores as stored, read (and checked) by
    #: :func:`validate_predictions` with ``keep_dynamic``; :meth:`dynamic` hands each out once
    _kept: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def sequences(self) -> list[str]:
        return sorted(self.group["dynamic"].keys()) if "dynamic" in self.group else []

    def array(self, name: str) -> zarr.Array:
        """``boxes/<column>`` or ``dynamic/<sequence>``; a broken ``zarr.json`` is a :class:`~dogma_bench.damage.DamagedFileError`."""
        if name not in self._nodes:
            group, key = name.split("/", 1)
            self._nodes[name] = damage.node(damage.node(self.group, group, *self._blame()), key, *self._blame())
        return self._nodes[name]

    def read(self, name: str, selection=Ellipsis) -> np.ndarray:
        """Values of :meth:`array` ``name``; a damaged chunk is a :class:`~dogma_bench.damage.DamagedFileError` naming its file."""
        return damage.read(self.array(name), selection, *self._blame())

    def _blame(self) -> tuple[str, str]:
        return f"prediction set {self.path!r}", "write the prediction set again (dogma-bench predict)"

    def dynamic(self, seq: str, frames=slice(None)) -> np.ndarray:
        """Predicted scores ``[t, rows, cols]`` float32 of ``frames`` (a slice) of sequence ``seq``;
        a block validation kept is handed out (once) instead of read again."""
        return as_float32(self._stored(seq, frames))

    def dynamic_cells(self, seq: str, frames: slice, positions: list[np.ndarray]) -> list[np.ndarray]:
        """The predicted scores (float32) at each of ``positions`` (flat indices into the block
        ``[t, rows, cols]`` of ``frames``), as :meth:`dynamic`'s values there: only those cells are
        converted from float16."""
        flat = self._stored(seq, frames).ravel()
        return [as_float32(flat[at]) for at in positions]

    def _stored(self, seq: str, frames) -> np.ndarray:
        kept = self._kept.pop((seq, frames.start, frames.stop), None) if isinstance(frames, slice) else None
        return np.asarray(kept if kept is not None else self.read(f"dynamic/{check_sequence_id(seq)}", frames))


def check_meta(meta) -> dict:
    """Validate the ``meta`` block; returns it with ``ms_per_frame`` as a float."""
    if not isinstance(meta, dict):
        raise PredictionError(f"meta must be a table of fields, got {type(meta).__name__}")
    missing = [k for k in META_FIELDS if k not in meta]
    if missing:
        raise PredictionError(f"meta is missing {', '.join(missing)}; every prediction set states {', '.join(META_FIELDS)}")
    extra = sorted(set(meta) - set(META_FIELDS) - set(OPTIONAL_META_FIELDS))
    if extra:
        raise PredictionError(f"meta has unknown fields {', '.join(extra)}; allowed: "
                              f"{', '.join([*META_FIELDS, *OPTIONAL_META_FIELDS])}")
    out = dict(meta)
    for key, values in OPTIONAL_META_FIELDS.items():
        if key not in meta:
            continue
        value = meta[key]
        if values is float:
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0.0 <= value <= 1.0:
                raise PredictionError(f"meta.{key} must be a number in [0, 1], got {value!r}")
            out[key] = float(value)
        elif values is int:
            if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= MAX_RESET_STATE_EVERY:
                raise PredictionError(f"meta.{key} must be a whole number of frames from 1 to {MAX_RESET_STATE_EVERY}, "
                                      f"got {value!r:.80}")
        elif value not in values:
            raise PredictionError(f"meta.{key} must be one of {', '.join(values)}, got {value!r}")
    for key, kind in META_FIELDS.items():
        value = meta[key]
        if kind is float:
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
                raise PredictionError(f"meta.{key} must be a non-negative number, got {value!r}")
            if key == "ms_per_frame" and value > MAX_MS_PER_FRAME:
                raise PredictionError(f"meta.ms_per_frame is {value!r}, more than {MAX_MS_PER_FRAME:.0f} ms (an hour) "
                                      "per frame; state the measured inference time in milliseconds")
            out[key] = float(value)
        elif not isinstance(value, str) or not value.strip():
            raise PredictionError(f"meta.{key} must be a non-empty string, got {value!r}")
        elif len(value) > 500:
            raise PredictionError(f"meta.{key} is longer than 500 characters")
    if not re.match(r"^https?://", meta["code"]):
        raise PredictionError(f"meta.code must be an http(s) link, got {meta['code']!r}")
    for key in ("checkpoint_sha256", "data_fingerprint"):
        if not _SHA.match(meta[key]):
            raise PredictionError(f"meta.{key} must be 64 lowercase hex digits (a sha256), got {meta[key]!r}")
    return out


def write_predictions(path: str | Path, meta: dict, boxes: pd.DataFrame, dynamic: dict[str, np.ndarray]) -> str:
    """Write a prediction set. ``boxes`` has ``sequence, frame, x, y, width, length, yaw,
    score`` (and optionally ``track_id``); ``dynamic`` maps sequence id to float ``[T, rows, cols]``
    in [0, 1]. The meta block is validated; the content is checked against a data set by
    :func:`validate_predictions`."""
    meta = check_meta(meta)
    path = str(path)
    target = Path(path)
    if "://" not in path and target.exists() and (not target.is_dir() or any(target.iterdir())):
        raise PredictionError(f"{path!r} already exists; write predictions to a new path")
    root = zarr.open_group(path, mode="w")
    root.attrs.update({"format": FORMAT_NAME, "format_version": FORMAT_VERSION, "meta": meta})
    missing = [c for c in ["sequence", *BOX_DTYPES] if c not in boxes.columns]
    if missing:
        raise PredictionError(f"boxes are missing columns {', '.join(missing)}")
    seqs = sorted(set(map(str, boxes["sequence"])) | set(dynamic))
    group = root.require_group("boxes")
    codes = pd.Categorical(boxes["sequence"].astype(str), categories=seqs).codes.astype(np.int32)
    columns = {"sequence": codes, **{c: np.asarray(boxes[c], dtype=d) for c, d in BOX_DTYPES.items()}}
    if "track_id" in boxes.columns:
        columns["track_id"] = np.asarray(boxes["track_id"], dtype=np.int64)
    for name, values in columns.items():
        group.create_array(name, data=values, chunks=(max(1, len(values)),), compressors=_ZSTD, dimension_names=["row"])
    group.attrs.update({"columns": list(columns), "sequences": seqs})
    dyn = root.require_group("dynamic")
    for seq, values in dynamic.items():
        values = np.asarray(values, dtype=np.float16)
        chunk = (max(1, min(DYNAMIC_CHUNK_FRAMES, values.shape[0])), *values.shape[1:])
        dyn.create_array(check_sequence_id(seq), data=values, chunks=chunk, compressors=_ZSTD,
                         dimension_names=["frame", "row", "col"])
    return path


def prediction_meta(model: str, checkpoint_sha256: str, store: Store, split: str, ms_per_frame: float, hardware: str,
                    team: str = DEFAULT_TEAM, code: str = DEFAULT_CODE, supervision: str | None = None,
                    track_min_score: float | None = None, reset_state_every: int | None = None) -> dict:
    """The meta block of a prediction set made on ``split`` of ``store`` (``docs/predictions.md``).

    ``data_fingerprint`` is the store's, or :data:`NO_FINGERPRINT` for a store still being built
    (such predictions are refused when scored: the data set is not fixed yet).
    """
    meta = {"model": model, "team": team, "code": code, "checkpoint_sha256": checkpoint_sha256,
            "data_fingerprint": store.fingerprint or NO_FINGERPRINT, "split": split, "hardware": hardware,
            "ms_per_frame": float(ms_per_frame)}
    if supervision is not None:
        meta["supervision"] = supervision
    if track_min_score is not None:
        meta["track_min_score"] = float(track_min_score)
    if reset_state_every is not None:
        meta["reset_state_every"] = int(reset_state_every)
    return meta


def check_new_path(path: str | Path) -> None:
    """Refuse an output path that exists (a prediction set is never written over by accident)."""
    if Path(path).exists():
        raise PredictionError(f"{str(path)!r} already exists; write predictions to a new path, or pass --overwrite to replace it")


def write_prediction_set(path: str | Path, meta: dict, boxes: pd.DataFrame, dynamic: dict[str, np.ndarray],
                         overwrite: bool = False) -> Path:
    """Write a prediction set at the local ``path`` atomically: built beside it by
    :func:`write_predictions`, renamed into place once complete, so no reader ever sees half of
    one. An existing ``path`` is refused unless ``overwrite``; a failed write leaves it as it was."""
    path = Path(path)
    if not overwrite:
        check_new_path(path)
    check_meta(meta)  # before anything is written
    with replacing(path) as tmp:
        write_predictions(tmp, meta, boxes, dynamic)
    return path


def _check_metadata_sizes(folder: str, what: str) -> None:
    """Refuse a ``zarr.json`` anywhere in ``folder`` larger than :data:`MAX_METADATA_BYTES` (each is
    parsed whole when its node is opened)."""
    if "://" in folder:
        return
    level = [folder]
    while level:  # os.walk's tree (links to folders listed, not entered), listed by os.scandir: no stat per file
        deeper = []
        for top in level:
            try:
                with os.scandir(top) as listing:
                    entries = list(listing)
            except OSError:
                continue
            for entry in entries:
                if entry.is_dir(follow_symlinks=False):
                    deeper.append(entry.path)
                elif entry.name == "zarr.json" and not entry.is_dir():
                    _check_metadata_size(Path(entry.path), what)
        level = deeper


def _check_metadata_size(meta: Path, what: str) -> None:
    size = meta.stat().st_size
    if size > MAX_METADATA_BYTES:
        raise PredictionError(f"{what}: {meta} is {size} bytes, more than the {MAX_METADATA_BYTES >> 20} MiB "
                              "a prediction set's metadata may hold; write the prediction set again (dogma-bench predict)")


def _check_array_size(arr: zarr.Array, what: str) -> None:
    """Refuse an array whose stated shape, or one stored chunk (shard) of it, exceeds the memory budget."""
    item = arr.dtype.itemsize
    chunk = arr.shards or arr.chunks
    check_budget(math.prod(arr.shape) * item, f"{what}: an array of shape {tuple(arr.shape)}",
                 "write the prediction set again (dogma-bench predict)")
    check_budget(math.prod(chunk) * item, f"{what}: chunks of shape {tuple(chunk)}",
                 f"write the prediction set again (dogma-bench predict), which stores {DYNAMIC_CHUNK_FRAMES} frames per chunk")


@contextmanager
def _naming(path: str) -> Iterator[None]:
    """Prefix a :class:`PredictionError` that does not name the prediction set with its path."""
    try:
        yield
    except PredictionError as err:
        if path in str(err):
            raise
        raise PredictionError(f"prediction set {path!r}: {err}") from None


def read_predictions(path: str | Path) -> PredictionSet:
    """Open a prediction set; a missing or foreign path, bad meta or bad columns are refused,
    each message naming the set.

    The folder is checked first: a link out of it or a special file is refused
    (:func:`~dogma_bench.confined.check_confined`), and so is a column or chunk whose stated
    size exceeds the memory budget, before it is read."""
    with _naming(str(path)):
        return _read(str(path))


def _read(path: str) -> PredictionSet:
    if "://" not in path and not Path(path).exists():
        raise PredictionError(f"prediction set {path!r} does not exist")
    if "://" not in path and not Path(path).is_dir():
        raise PredictionError(f"prediction set {path!r} is a file, not a folder; a prediction set is a Zarr folder "
                              "(dogma-bench predict writes one)")
    check_confined(path, f"prediction set {path!r}")
    _check_metadata_sizes(path, f"prediction set {path!r}")
    try:
        root = zarr.open_group(path, mode="r")
        attrs = dict(root.attrs)
    except Exception as err:  # noqa: BLE001 - anything unreadable
        raise PredictionError(f"{path!r} is not a readable prediction set ({type(err).__name__})") from None
    if attrs.get("format") != FORMAT_NAME:
        raise PredictionError(f"{path!r} is not a dogma-bench prediction set (no '{FORMAT_NAME}' attributes)")
    if attrs.get("format_version") != FORMAT_VERSION:
        raise PredictionError(f"{path!r} has prediction format version {attrs.get('format_version')!r}; this toolkit reads {FORMAT_VERSION}")
    meta = check_meta(attrs.get("meta"))
    if "boxes" not in root or "dynamic" not in root:
        raise PredictionError(f"{path!r} lacks the 'boxes' or 'dynamic' group")
    blame = (f"prediction set {path!r}", "write the prediction set again (dogma-bench predict)")
    group = damage.node(root, "boxes", *blame)
    dynamic = damage.node(root, "dynamic", *blame)
    if not isinstance(group, zarr.Group) or not isinstance(dynamic, zarr.Group):
        raise PredictionError(f"{path!r}: 'boxes' and 'dynamic' must be groups (folders of arrays); write the prediction "
                              "set again (dogma-bench predict)")
    gattrs = dict(group.attrs)
    seqs = gattrs.get("sequences")
    if not isinstance(seqs, list) or not all(isinstance(s, str) for s in seqs):
        raise PredictionError("boxes: the 'sequences' attribute must list the sequence ids")
    arrays = {}
    for col, dtype in {"sequence": "int32", **BOX_DTYPES}.items():
        try:
            arr = damage.node(group, col, *blame)
        except KeyError:
            raise PredictionError(f"boxes: column '{col}' is missing") from None
        if not isinstance(arr, zarr.Array):
            raise PredictionError(f"boxes: column '{col}' is a group, not an array")
        if arr.ndim != 1:
            raise PredictionError(f"boxes: column '{col}' must be 1-D, has shape {arr.shape}")
        if arr.dtype.kind != np.dtype(dtype).kind:
            raise PredictionError(f"boxes: column '{col}' has dtype {arr.dtype}, expected {dtype}")
        arrays[col] = arr
    try:
        track = damage.node(group, "track_id", *blame)
    except KeyError:
        track = None
    if track is not None:
        if not isinstance(track, zarr.Array):
            raise PredictionError("boxes: column 'track_id' is a group, not an array")
        if track.ndim != 1:
            raise PredictionError(f"boxes: column 'track_id' must be 1-D, has shape {track.shape}")
        if track.dtype.kind not in "iu":
            raise PredictionError(f"boxes: column 'track_id' has dtype {track.dtype}, expected int64")
        arrays["track_id"] = track
    # every size from the metadata before any column is read
    lengths = {c: a.shape[0] for c, a in arrays.items()}
    if len(set(lengths.values())) > 1:
        raise PredictionError(f"boxes: columns have different lengths {lengths}")
    rows = lengths["sequence"]
    check_budget(rows * BOX_ROW_BYTES, f"prediction set {path!r}: {rows} boxes", "keep fewer boxes (a higher score threshold)")
    for col, arr in arrays.items():
        _check_array_size(arr, f"prediction set {path!r}, boxes/{col}")
    data = {col: damage.read(arr, Ellipsis, *blame) for col, arr in arrays.items()}
    codes = data.pop("sequence")
    if len(codes) and (codes.min() < 0 or codes.max() >= len(seqs)):
        raise PredictionError(f"boxes: {int(((codes < 0) | (codes >= len(seqs))).sum())} rows name no listed sequence")
    boxes = pd.DataFrame(data)
    boxes.insert(0, "sequence", np.asarray(seqs, dtype=object)[codes] if len(codes) else np.array([], dtype=object))
    for seq in list(dynamic.keys()):
        check_sequence_id(seq)
    return PredictionSet(path, meta, boxes, root)


def _count(mask) -> int:
    return int(np.count_nonzero(mask))


def validate_predictions(pred: PredictionSet, store: Store, split: str, keep_dynamic: bool = False) -> None:
    """Check a prediction set against the data set and split it is for. One message per problem,
    naming the set. ``keep_dynamic``: keep the blocks of dynamic scores read for the check (up to
    :data:`KEEP_DYNAMIC_BYTES`) for :meth:`PredictionSet.dynamic`, so that scoring reads them once."""
    with _naming(pred.path):
        _validate(pred, store, split, keep_dynamic)


def _validate(pred: PredictionSet, store: Store, split: str, keep_dynamic: bool = False) -> None:
    meta = pred.meta
    if store.fingerprint is None:
        raise PredictionError(f"the data set {store.path!r} has no fingerprint (its build did not finish)")
    if meta["data_fingerprint"] != store.fingerprint:
        raise PredictionError(
            f"meta.data_fingerprint {meta['data_fingerprint'][:12]}… is not that of {store.path!r} ({store.fingerprint[:12]}…): "
            f"the predictions were made on another data set: score them with --data set to that store, or predict again "
            f"with --data {store.path}"
        )
    if meta["split"] != split:
        raise PredictionError(f"meta.split is {meta['split']!r} but the {split!r} split is being scored: score with "
                              f"--split {meta['split']}, or predict with --split {split}")
    expected = store.split(split)
    have = pred.sequences
    missing = sorted(set(expected) - set(have))
    extra = sorted(set(have) - set(expected))
    if missing:
        raise PredictionError(f"{len(missing)} sequence(s) of the {split} split have no dynamic scores: {', '.join(missing[:5])}; "
                              f"predict the whole split (--split {split}) on this data set")
    if extra:
        raise PredictionError(f"{len(extra)} sequence(s) are not in the {split} split: {', '.join(extra[:5])}")
    grid = store.grid
    block, kept_bytes = block_frames(grid.rows * grid.cols), 0
    pred._kept.clear()
    for seq in expected:
        arr = pred.array(f"dynamic/{seq}")
        frames = store.frames(seq)
        if not isinstance(arr, zarr.Array):
            raise PredictionError(f"dynamic/{seq} is a group, not an array; write the prediction set again (dogma-bench predict)")
        if arr.dtype.name not in DYNAMIC_DTYPES:
            raise PredictionError(f"dynamic/{seq} has dtype {arr.dtype}; the format stores float16 (or float32) "
                                  "probabilities: write it with write_prediction_set (dogma-bench predict)")
        if arr.ndim != 3:
            raise PredictionError(f"dynamic/{seq} has shape {tuple(arr.shape)}; expected [frame, row, col]")
        if tuple(arr.shape[1:]) != grid.shape:
            raise PredictionError(f"dynamic/{seq} has cells {tuple(arr.shape[1:])}, the data set's grid is {grid.shape}: "
                                  f"predict again on this data set (--data {store.path})")
        if arr.shape[0] != frames:
            word = "missing" if arr.shape[0] < frames else "too many"
            raise PredictionError(f"{abs(frames - arr.shape[0])} frames of sequence {seq} {word} in dynamic/{seq} (expected {frames})")
        _check_array_size(arr, f"prediction set {pred.path!r}, dynamic/{seq}")
        for t in range(0, frames, block):
            values = np.asarray(pred.read(f"dynamic/{seq}", slice(t, t + block)))
            if not _in_unit_interval(values):
                # float32 holds every float16 exactly; numpy's float16 reductions are ~10x slower than float32's
                wide, last = as_float32(values), min(t + block, frames) - 1
                if not np.isfinite(wide).all():
                    raise PredictionError(f"dynamic/{seq} has {_count(~np.isfinite(wide))} NaN or inf cells (frames {t}..{last})")
                raise PredictionError(f"dynamic/{seq} has {_count((wide < 0) | (wide > 1))} scores outside [0, 1] (frames {t}..{last})")
            if keep_dynamic and kept_bytes + values.nbytes <= KEEP_DYNAMIC_BYTES:
                pred._kept[(seq, t, t + block)] = values
                kept_bytes += values.nbytes
    b = pred.boxes
    unknown = sorted(set(b["sequence"]) - set(expected))
    if unknown:
        raise PredictionError(f"{_count(b['sequence'].isin(unknown))} boxes name sequences outside the {split} split: {', '.join(unknown[:5])}")
    values = b[["x", "y", "width", "length", "yaw", "score"]].to_numpy(dtype=np.float64)
    bad = ~np.isfinite(values).all(axis=1)
    if bad.any():
        raise PredictionError(f"{_count(bad)} boxes have NaN or inf values")
    if (b["width"] < 0).any() or (b["length"] < 0).any():
        raise PredictionError(f"{_count((b['width'] < 0) | (b['length'] < 0))} boxes have negative width or length")
    if ((b["score"] < 0) | (b["score"] > 1)).any():
        raise PredictionError(f"{_count((b['score'] < 0) | (b['score'] > 1))} boxes have scores outside [0, 1]")
    frames = b["sequence"].map({s: store.frames(s) for s in expected})
    outside = (b["frame"] < 0) | (b["frame"] >= frames)
    if outside.any():
        raise PredictionError(f"{_count(outside)} boxes have frame numbers outside their sequence")
    dup = b.duplicated(["sequence", "frame", "x", "y", "width", "length", "yaw"])
    if dup.any():
        raise PredictionError(f"{_count(dup)} boxes are duplicates of another box in the same frame")
    if "track_id" in b.columns:
        twice = b.duplicated(["sequence", "frame", "track_id"])
        if twice.any():
            first = b[twice].iloc[0]
            raise PredictionError(f"{_count(twice)} boxes repeat a track_id already given in their frame (e.g. track "
                                  f"{int(first['track_id'])} in sequence {first['sequence']} frame {int(first['frame'])}); "
                                  "a track has one box per frame")
    from dogma_bench.tracking.tracker import check_boxes_per_frame

    check_boxes_per_frame(b, f"prediction set {pred.path!r}")
