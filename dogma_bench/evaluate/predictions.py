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
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import zarr
from zarr.codecs import ZstdCodec

from dogma_bench import damage
from dogma_bench.atomic import replacing
from dogma_bench.conventions import DEFAULT_CODE, DEFAULT_TEAM
from dogma_bench.errors import DogmaBenchError
from dogma_bench.protocol import DEFAULT_TRACK_MIN_SCORE  # the tracker's gate for sets that name none
from dogma_bench.store.format import check_sequence_id
from dogma_bench.store.read import Store

__all__ = ["PredictionError", "PredictionSet", "META_FIELDS", "DEFAULT_TRACK_MIN_SCORE", "check_new_path", "prediction_meta", "write_predictions", "write_prediction_set",
           "read_predictions", "validate_predictions"]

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
#: number in [0, 1]; default :data:`DEFAULT_TRACK_MIN_SCORE`)
OPTIONAL_META_FIELDS = {"supervision": ("labels", "truth", "none"), "track_min_score": float}
#: ``data_fingerprint`` of predictions on a store whose build has not finished (no fingerprint yet)
NO_FINGERPRINT = "0" * 64
_SHA = re.compile(r"^[0-9a-f]{64}$")
_ZSTD = ZstdCodec(level=3)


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

    @property
    def sequences(self) -> list[str]:
        return sorted(self.group["dynamic"].keys()) if "dynamic" in self.group else []

    def array(self, name: str) -> zarr.Array:
        """``boxes/<column>`` or ``dynamic/<sequence>``; a broken ``zarr.json`` is a :class:`~dogma_bench.damage.DamagedFileError`."""
        group, key = name.split("/", 1)
        return damage.node(damage.node(self.group, group, *self._blame()), key, *self._blame())

    def read(self, name: str, selection=Ellipsis) -> np.ndarray:
        """Values of :meth:`array` ``name``; a damaged chunk is a :class:`~dogma_bench.damage.DamagedFileError` naming its file."""
        return damage.read(self.array(name), selection, *self._blame())

    def _blame(self) -> tuple[str, str]:
        return f"prediction set {self.path!r}", "write the prediction set again (dogma-bench predict)"

    def dynamic(self, seq: str, frames=slice(None)) -> np.ndarray:
        return np.asarray(self.read(f"dynamic/{check_sequence_id(seq)}", frames), dtype=np.float32)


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
        elif value not in values:
            raise PredictionError(f"meta.{key} must be one of {', '.join(values)}, got {value!r}")
    for key, kind in META_FIELDS.items():
        value = meta[key]
        if kind is float:
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
                raise PredictionError(f"meta.{key} must be a non-negative number, got {value!r}")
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
        dyn.create_array(check_sequence_id(seq), data=values, chunks=(1, *values.shape[1:]), compressors=_ZSTD,
                         dimension_names=["frame", "row", "col"])
    return path


def prediction_meta(model: str, checkpoint_sha256: str, store: Store, split: str, ms_per_frame: float, hardware: str,
                    team: str = DEFAULT_TEAM, code: str = DEFAULT_CODE, supervision: str | None = None,
                    track_min_score: float | None = None) -> dict:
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


def read_predictions(path: str | Path) -> PredictionSet:
    """Open a prediction set; a missing or foreign path, bad meta or bad columns are refused."""
    path = str(path)
    if "://" not in path and not Path(path).exists():
        raise PredictionError(f"prediction set {path!r} does not exist")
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
    gattrs = dict(group.attrs)
    seqs = gattrs.get("sequences")
    if not isinstance(seqs, list) or not all(isinstance(s, str) for s in seqs):
        raise PredictionError("boxes: the 'sequences' attribute must list the sequence ids")
    data = {}
    for col, dtype in {"sequence": "int32", **BOX_DTYPES}.items():
        try:
            arr = damage.node(group, col, *blame)
        except KeyError:
            raise PredictionError(f"boxes: column '{col}' is missing") from None
        if arr.ndim != 1:
            raise PredictionError(f"boxes: column '{col}' must be 1-D, has shape {arr.shape}")
        if arr.dtype.kind != np.dtype(dtype).kind:
            raise PredictionError(f"boxes: column '{col}' has dtype {arr.dtype}, expected {dtype}")
        data[col] = damage.read(arr, Ellipsis, *blame)
    try:
        track = damage.node(group, "track_id", *blame)
    except KeyError:
        track = None
    if track is not None:
        if track.dtype.kind not in "iu":
            raise PredictionError(f"boxes: column 'track_id' has dtype {track.dtype}, expected int64")
        data["track_id"] = damage.read(track, Ellipsis, *blame)
    lengths = {c: len(v) for c, v in data.items()}
    if len(set(lengths.values())) > 1:
        raise PredictionError(f"boxes: columns have different lengths {lengths}")
    codes = data.pop("sequence")
    if len(codes) and (codes.min() < 0 or codes.max() >= len(seqs)):
        raise PredictionError(f"boxes: {int(((codes < 0) | (codes >= len(seqs))).sum())} rows name no listed sequence")
    boxes = pd.DataFrame(data)
    boxes.insert(0, "sequence", np.asarray(seqs, dtype=object)[codes] if len(codes) else np.array([], dtype=object))
    for seq in list(root["dynamic"].keys()):
        check_sequence_id(seq)
    return PredictionSet(path, meta, boxes, root)


def _count(mask) -> int:
    return int(np.count_nonzero(mask))


def validate_predictions(pred: PredictionSet, store: Store, split: str) -> None:
    """Check a prediction set against the data set and split it is for. One message per problem."""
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
    for seq in expected:
        arr = pred.array(f"dynamic/{seq}")
        frames = store.frames(seq)
        if arr.dtype.kind != "f":
            raise PredictionError(f"dynamic/{seq} has dtype {arr.dtype}; expected float16 or float32 probabilities")
        if tuple(arr.shape[1:]) != grid.shape:
            raise PredictionError(f"dynamic/{seq} has cells {tuple(arr.shape[1:])}, the data set's grid is {grid.shape}: "
                                  f"predict again on this data set (--data {store.path})")
        if arr.shape[0] != frames:
            word = "missing" if arr.shape[0] < frames else "too many"
            raise PredictionError(f"{abs(frames - arr.shape[0])} frames of sequence {seq} {word} in dynamic/{seq} (expected {frames})")
        for t in range(0, frames, 25):
            block = pred.read(f"dynamic/{seq}", slice(t, t + 25)).astype(np.float32)
            if not np.isfinite(block).all():
                raise PredictionError(f"dynamic/{seq} has {_count(~np.isfinite(block))} NaN or inf cells (frames {t}..{t + 24})")
            if block.min() < 0 or block.max() > 1:
                raise PredictionError(f"dynamic/{seq} has {_count((block < 0) | (block > 1))} scores outside [0, 1] (frames {t}..{t + 24})")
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
