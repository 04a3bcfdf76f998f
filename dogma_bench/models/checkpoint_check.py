"""The fields of a checkpoint read from a stranger's file, checked before anything is built from them.

A ``model.pt`` loads with ``torch.load(weights_only=True)``, so unpickling runs no code, but every
field it holds is still untrusted: the model name (resolved by :mod:`dogma_bench.models.checkpoint`
only among installed models), the constructor's config, the channels, grid, anchors, decoding and
tracking blocks, and the weights. :func:`check_checkpoint_fields` refuses a malformed one with one
:class:`~dogma_bench.models.interface.ModelError` naming the file and the field.
"""

from __future__ import annotations

import re
from dataclasses import fields
from typing import Any

import torch

from dogma_bench.choices import MEMORY_LAYOUTS
from dogma_bench.conventions import CHANNELS
from dogma_bench.grid import PRESETS
from dogma_bench.limits import check_budget
from dogma_bench.models.interface import HEADS, ModelError
from dogma_bench.numbers import is_int, is_number
from dogma_bench.targets import DecodeParams

__all__ = ["MAX_GRID_CELLS_PER_SIDE", "check_checkpoint_fields", "check_decode_block", "state_dict_bytes"]

#: the largest grid side a checkpoint may state (cells); the paper's grid has 901
MAX_GRID_CELLS_PER_SIDE = 100_000
#: the longest model name or option key accepted from a file
_MAX_NAME = 200
#: the most option values in a list, and options in a config
_MAX_ITEMS = 64
# the training targets a run can come from (train.data.SUPERVISIONS; models/ sits above train/)
_SUPERVISIONS = ("labels", "truth")
# the recurrent-training fields of a run's record (train.config.TrainConfig), each a check and what it must be
_BPTT_MODES = ("windows", "stateful")
_WITHHOLD_REGIONS = ("frame", "square")
_RUN_FIELDS = {
    "bptt": (lambda v: v in _BPTT_MODES, f"one of {', '.join(_BPTT_MODES)}"),
    "withhold_region": (lambda v: v in _WITHHOLD_REGIONS, f"one of {', '.join(_WITHHOLD_REGIONS)}"),
    "memory": (lambda v: v is None or v in MEMORY_LAYOUTS, f"null or one of {', '.join(MEMORY_LAYOUTS)}"),
    "burn_in": (lambda v: is_int(v) and v >= 0, "a number of frames >= 0"),
    "window": (lambda v: is_int(v) and v >= 1, "a number of frames >= 1"),
    "window_max": (lambda v: v is None or is_int(v) and v >= 1, "null or a number of frames >= 1"),
    "window_curriculum_steps": (lambda v: is_int(v) and v >= 0, "a number of steps >= 0"),
    "withhold_rate": (lambda v: is_number(v) and 0 <= v <= 1, "a number in [0, 1]"),
    "withhold_frames": (lambda v: is_int(v) and v >= 1, "a number of frames >= 1"),
    "truth_horizon": (lambda v: is_int(v) and v >= 0, "a number of frames >= 0"),
    "hidden_weight": (lambda v: is_number(v) and v >= 0, "a finite number >= 0"),
    "val_ap_every": (lambda v: is_int(v) and v >= 0, "a number of steps >= 0"),
}
_KEY = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_FINGERPRINT = re.compile(r"^[0-9a-f]{64}$")


def _fail(where: str, field: str, problem: str) -> ModelError:
    return ModelError(f"{where}: field {field!r} {problem}; save the checkpoint again with dogma-bench train "
                      "(or dogma_bench.models.save_checkpoint)")




def _is_json_scalar(value: Any) -> bool:
    return value is None or isinstance(value, (bool, str)) and len(str(value)) <= _MAX_NAME or is_number(value)


def _check_name(where: str, name: Any) -> None:
    if not isinstance(name, str) or not name.strip() or len(name) > _MAX_NAME or any(ord(c) < 32 for c in name):
        raise _fail(where, "model", f"is {name!r:.80}, not a model name (a string of at most {_MAX_NAME} printable characters)")


def _check_config(where: str, config: Any, channels: list[str]) -> None:
    if not isinstance(config, dict) or not {"preset", "in_channels", "options"} <= set(config):
        raise _fail(where, "config", "is not a {preset, in_channels, options} table")
    preset = config["preset"]
    if preset not in PRESETS:
        raise _fail(where, "config.preset", f"is {preset!r:.80}, not one of {', '.join(PRESETS)}")
    in_channels = config["in_channels"]
    if not is_int(in_channels) or in_channels != len(channels):
        raise _fail(where, "config.in_channels", f"is {in_channels!r:.80}; it must be the number of channels the "
                    f"checkpoint names ({len(channels)})")
    options = config["options"]
    if not isinstance(options, dict) or len(options) > _MAX_ITEMS:
        raise _fail(where, "config.options", f"is not a table of at most {_MAX_ITEMS} options")
    for key, value in options.items():
        if not isinstance(key, str) or not _KEY.match(key) or len(key) > _MAX_NAME or key in ("preset", "in_channels"):
            raise _fail(where, "config.options", f"has the key {key!r:.80}, not an option name (preset and in_channels "
                        "are fields of config, not options)")
        items = value if isinstance(value, list) else [value]
        if len(items) > _MAX_ITEMS or not all(_is_json_scalar(v) for v in items):
            raise _fail(where, f"config.options.{key}", "is not a JSON number, string, boolean, null, "
                        f"or a list of at most {_MAX_ITEMS} of them")


def _check_channels(where: str, channels: Any) -> list[str]:
    if (not isinstance(channels, list) or not channels or len(channels) > len(CHANNELS)
            or not all(isinstance(c, str) and c in CHANNELS for c in channels) or len(set(channels)) != len(channels)):
        raise _fail(where, "channels", f"is {channels!r:.120}, not a list of distinct DOGMa channels "
                    f"({', '.join(CHANNELS)})")
    return channels


def _check_grid(where: str, grid: Any) -> None:
    if not isinstance(grid, dict) or not {"rows", "cols", "resolution"} <= set(grid):
        raise _fail(where, "grid", "is not a {rows, cols, resolution} table")
    for key in ("rows", "cols"):
        value = grid[key]
        if not is_int(value) or not 1 <= value <= MAX_GRID_CELLS_PER_SIDE:
            raise _fail(where, f"grid.{key}", f"is {value!r:.80}, not a number of cells in [1, {MAX_GRID_CELLS_PER_SIDE}]")
    resolution = grid["resolution"]
    if not is_number(resolution) or not 0 < resolution <= 100:
        raise _fail(where, "grid.resolution", f"is {resolution!r:.80}, not a cell size in metres in (0, 100]")


def _check_anchors(where: str, anchors: Any) -> None:
    shapes_n, orientations_n = HEADS["dw"], HEADS["dori"]
    if not isinstance(anchors, dict) or not {"shapes", "orientations_deg"} <= set(anchors):
        raise _fail(where, "anchors", "is not a {shapes, orientations_deg} table")
    shapes, orientations = anchors["shapes"], anchors["orientations_deg"]
    if (not isinstance(shapes, list) or len(shapes) != shapes_n
            or not all(isinstance(s, list) and len(s) == 2 and all(is_number(v) and v > 0 for v in s) for s in shapes)):
        raise _fail(where, "anchors.shapes", f"is not {shapes_n} pairs of positive (width, length) in metres")
    if not isinstance(orientations, list) or len(orientations) != orientations_n or not all(map(is_number, orientations)):
        raise _fail(where, "anchors.orientations_deg", f"is not {orientations_n} finite angles in degrees")


def check_decode_block(where: str, decode: Any) -> None:
    """A checkpoint's ``decode`` table: :class:`~dogma_bench.targets.DecodeParams` fields of the right
    types, in range, and an NMS candidate count whose IoU matrix fits the memory budget."""
    known = {f.name for f in fields(DecodeParams)}
    if not isinstance(decode, dict) or not set(decode) <= known:
        raise _fail(where, "decode", f"is not a table of {', '.join(sorted(known))}")
    for key in ("score_threshold", "nms_iou"):
        if key in decode and not is_number(decode[key]):
            raise _fail(where, f"decode.{key}", f"is {decode[key]!r:.80}, not a number")
    candidates = decode.get("max_candidates")
    if candidates is not None and not is_int(candidates):
        raise _fail(where, "decode.max_candidates", f"is {candidates!r:.80}, not an integer or null")
    if "vote" in decode and not isinstance(decode["vote"], bool):
        raise _fail(where, "decode.vote", f"is {decode['vote']!r:.80}, not true or false")
    try:
        DecodeParams(**decode)
    except ValueError as err:
        raise _fail(where, "decode", f"is out of range ({err})") from None
    if candidates is not None:
        # the rotated NMS builds a candidates x candidates float64 IoU matrix per frame
        check_budget(8.0 * candidates * candidates, f"{where}: decode.max_candidates = {candidates} (its NMS matrix)",
                     "lower max_candidates (400 is the default)")


def _check_train(where: str, train: Any) -> None:
    if not isinstance(train, dict):
        raise _fail(where, "train", "is not a table")
    steps = train.get("steps")
    if steps is not None and not (is_int(steps) and steps >= 0):
        raise _fail(where, "train.steps", f"is {steps!r:.80}, not a number of steps")
    run = train.get("config")
    if run is None:
        return
    if not isinstance(run, dict):
        raise _fail(where, "train.config", "is not a table")
    # a record only: nothing reads a model or a path from it, but its values are shown and copied
    if "model" in run and not isinstance(run["model"], str):
        raise _fail(where, "train.config.model", "is not a string")
    if run.get("supervision", "labels") not in _SUPERVISIONS:
        raise _fail(where, "train.config.supervision", f"is {run['supervision']!r:.80}, not one of "
                    f"{', '.join(_SUPERVISIONS)}")
    for key, (ok, what) in _RUN_FIELDS.items():
        if key in run and not ok(run[key]):
            raise _fail(where, f"train.config.{key}", f"is {run[key]!r:.80}, not {what}")


def state_dict_bytes(state: dict) -> int:
    """The bytes of a state dict's tensors."""
    return sum(t.numel() * t.element_size() for t in state.values())


def check_checkpoint_fields(data: dict, where: str) -> None:
    """Refuse a checkpoint dict (``where`` names its file: ``"checkpoint 'run/model.pt'"``) whose model
    name, config, channels, grid, anchors, data fingerprint, weights or optional decode / tracking /
    train blocks are malformed, with one :class:`ModelError` naming the field."""
    version = data.get("format_version")
    if not is_int(version) or version < 1:
        raise _fail(where, "format_version", f"is {version!r:.80}, not a version number")
    _check_name(where, data["model"])
    channels = _check_channels(where, data["channels"])
    _check_config(where, data["config"], channels)
    _check_grid(where, data["grid"])
    _check_anchors(where, data["anchors"])
    fingerprint = data.get("data_fingerprint")
    if fingerprint is not None and not (isinstance(fingerprint, str) and _FINGERPRINT.match(fingerprint)):
        raise _fail(where, "data_fingerprint", f"is {fingerprint!r:.80}, not null or 64 hexadecimal digits")
    state = data["state_dict"]
    if (not isinstance(state, dict) or not state
            or not all(isinstance(k, str) and isinstance(v, torch.Tensor) for k, v in state.items())):
        raise _fail(where, "state_dict", "is not a table of named tensors")
    if "decode" in data:
        check_decode_block(where, data["decode"])
    if "tracking" in data:
        tracking = data["tracking"]
        score = tracking.get("min_score") if isinstance(tracking, dict) else None
        if not (isinstance(tracking, dict) and set(tracking) <= {"min_score"} and is_number(score) and 0 <= score <= 1):
            raise _fail(where, "tracking", "is not a {min_score} table with min_score in [0, 1]")
    if "train" in data:
        _check_train(where, data["train"])
