"""Checkpoints: the weights and everything needed to rebuild and use the model.

``model.pt`` is a plain dict (loadable with ``torch.load(path, weights_only=True)``)::

    format "dogma-bench-checkpoint", format_version 1,
    model (registry name or package.module:Class), config {preset, in_channels, options},
    channels [store channel names fed to the model], anchors {shapes, orientations_deg},
    grid {rows, cols, resolution}, data_fingerprint, train {...}, state_dict {...},
    and optionally decode {score_threshold, nms_iou, max_candidates, vote}: the decoding tuned
    for this model on the val split (``dogma-bench tune-decode --write``), which prediction uses
    unless told otherwise, and tracking {min_score}: the model's operating point on val (the
    score of best F1), which prediction writes into the meta block for the tracker

A ``config.json`` with the same fields less the weights is written beside it for people.

A checkpoint is a stranger's file (docs/security.md): its fields are checked before anything is
built from them (:mod:`dogma_bench.models.checkpoint_check`), the model it names is looked up only
among the built-in, registered and installed models (a ``package.module:Class`` path in the file
is never imported unless the user typed the same name), and the model's weights are estimated on
torch's ``meta`` device and held to the memory budget (:func:`dogma_bench.limits.check_budget`)
before the model is allocated.
"""

from __future__ import annotations

import hashlib
import json
import pickle
import zipfile
from pathlib import Path

import torch

from dogma_bench.anchors import Anchors
from dogma_bench.atomic import replacing
from dogma_bench.limits import ResourceLimitError, check_budget
from dogma_bench.models.checkpoint_check import check_checkpoint_fields, state_dict_bytes
from dogma_bench.models.interface import GridModel, ModelError
from dogma_bench.models.registry import build_model, is_installed_model, model_class
from dogma_bench.untrusted_text import one_line

__all__ = ["CHECKPOINT_FORMAT", "save_checkpoint", "set_checkpoint_decode", "load_checkpoint", "checkpoint_config", "file_sha256", "average_checkpoints"]

CHECKPOINT_FORMAT = "dogma-bench-checkpoint"
CHECKPOINT_VERSION = 1


def file_sha256(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _atomic_save(obj, path: Path) -> None:
    with replacing(path) as tmp:
        torch.save(obj, tmp)


def save_checkpoint(path: str | Path, model: GridModel, *, channels: list[str], anchors: Anchors, grid: dict,
                    data_fingerprint: str | None, train: dict | None = None, config_json: bool = True) -> Path:
    """Write ``model.pt``-style weights + config to ``path`` (atomically) and, with ``config_json``,
    ``config.json`` beside it."""
    model = getattr(model, "module", model)  # unwrap DistributedDataParallel
    path = Path(path)
    meta = {
        "format": CHECKPOINT_FORMAT, "format_version": CHECKPOINT_VERSION, "model": model.name,
        "config": model.config(), "channels": list(channels), "anchors": anchors.to_dict(), "grid": dict(grid),
        "data_fingerprint": data_fingerprint, "train": dict(train or {}),
    }
    _atomic_save({**meta, "state_dict": {k: v.detach().cpu() for k, v in model.state_dict().items()}}, path)
    if config_json:
        (path.parent / "config.json").write_text(json.dumps(meta, indent=2) + "\n")
    return path


def set_checkpoint_decode(path: str | Path, decode: dict, track_min_score: float | None = None) -> Path:
    """Store decoding parameters (``DecodeParams.to_dict()``) and, when given, the least score
    the tracker follows (the operating point, in [0, 1]) in a checkpoint, in place and
    atomically, with its ``config.json`` beside it rewritten to match."""
    path = Path(path)
    data = checkpoint_config(path)
    data["decode"] = dict(decode)
    if track_min_score is not None:
        if not 0.0 <= float(track_min_score) <= 1.0:
            raise ModelError(f"track_min_score must be in [0, 1], got {track_min_score!r}")
        data["tracking"] = {"min_score": float(track_min_score)}
    _atomic_save(data, path)
    (path.parent / "config.json").write_text(json.dumps({k: v for k, v in data.items() if k != "state_dict"}, indent=2) + "\n")
    return path


def checkpoint_config(path: str | Path) -> dict:
    """The checkpoint's dict (weights included), validated; bad files raise :class:`ModelError`."""
    path = Path(path)
    if not path.is_file():
        raise ModelError(f"checkpoint {str(path)!r} does not exist; give the model.pt of a training run")
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except (pickle.UnpicklingError, zipfile.BadZipFile, RuntimeError, EOFError, OSError, ValueError) as err:
        first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise ModelError(f"checkpoint {str(path)!r} is not a readable torch checkpoint ({first[:200]})") from None
    if not isinstance(data, dict) or data.get("format") != CHECKPOINT_FORMAT:
        raise ModelError(f"checkpoint {str(path)!r} is not a dogma-bench checkpoint (no format field "
                         f"{CHECKPOINT_FORMAT!r}); save it with dogma_bench.models.save_checkpoint")
    if data.get("format_version", 0) > CHECKPOINT_VERSION:
        raise ModelError(f"checkpoint {str(path)!r} has format version {data['format_version']}; upgrade dogma-bench")
    missing = [k for k in ("model", "config", "channels", "anchors", "grid", "state_dict") if k not in data]
    if missing:
        raise ModelError(f"checkpoint {str(path)!r} is missing {', '.join(missing)}")
    check_checkpoint_fields(data, f"checkpoint {str(path)!r}")
    return data


def _checkpoint_model_class(name: str, path: Path, trust_model: str | None) -> type:
    """The class of the model a checkpoint names: an installed one, or a ``package.module:Class``
    the user typed (``trust_model``); a path only the file names is never imported."""
    if not is_installed_model(name) and name != trust_model:
        if ":" in name:
            raise ModelError(f"checkpoint {str(path)!r} names model {name!r}, which is not built in or an installed "
                             f"plugin; install its package's entry point or pass --model {name} if you trust it")
        raise ModelError(f"checkpoint {str(path)!r} names model {name!r}, which is not built in or an installed plugin; "
                         "install the package that provides it (dogma-bench models lists what is installed)")
    return model_class(name)


def _weights_bytes(cls: type, name: str, cfg: dict, state: dict) -> int:
    """The bytes of the model's parameters and buffers, from a build on the ``meta`` device (no
    memory); where a plugin cannot be built there, the bytes of the checkpoint's own weights."""
    try:
        with torch.random.fork_rng(devices=[]), torch.device("meta"):
            shadow = build_model(cls, name, cfg["preset"], cfg["in_channels"], cfg["options"])
        return sum(t.numel() * t.element_size() for t in [*shadow.parameters(), *shadow.buffers()])
    except ModelError:
        raise
    except Exception:  # noqa: BLE001 - a plugin that needs real tensors to be built
        return state_dict_bytes(state)


def load_checkpoint(path: str | Path, map_location: str | torch.device = "cpu",
                    trust_model: str | None = None) -> tuple[GridModel, dict]:
    """The trained model (in eval mode) and its config (the checkpoint less the weights).

    The model is resolved among the built-in, registered and installed models only; a checkpoint
    naming ``package.module:Class`` loads only when ``trust_model`` is that same name (the user
    typed it, e.g. ``predict --model``), since resolving it imports the module.
    """
    path = Path(path)
    data = checkpoint_config(path)
    cfg, name, where = data["config"], data["model"], f"checkpoint {str(path)!r}"
    cls = _checkpoint_model_class(name, path, trust_model)
    try:
        nbytes = _weights_bytes(cls, name, cfg, data["state_dict"])
        check_budget(nbytes, f"{where}: model {name!r} with preset {cfg['preset']!r}, in_channels {cfg['in_channels']} "
                     f"and options {cfg['options']}", "the checkpoint's config does not describe a model of a sane size")
        model = build_model(cls, name, cfg["preset"], cfg["in_channels"], cfg["options"])
    except ResourceLimitError:
        raise
    except ModelError as err:
        raise ModelError(f"{where}: {err}") from None
    except (RuntimeError, OverflowError, MemoryError) as err:  # sizes beyond what the allocator takes
        raise ModelError(f"{where}: model {name!r} cannot be built from its config {cfg} "
                         f"({type(err).__name__}: {one_line(err, 160)})") from None
    try:
        model.load_state_dict(data["state_dict"])
    except RuntimeError as err:
        lines = [l.strip() for l in str(err).splitlines() if l.strip()]
        raise ModelError(f"{where} does not fit model {name!r}: {' '.join(lines[1:3])[:300]}") from None
    model.to(map_location).eval()
    return model, {k: v for k, v in data.items() if k != "state_dict"}


def _check_same_weights(state: dict, first: dict, path, first_path) -> None:
    """Refuse weights whose names, shapes or dtypes differ from the first checkpoint's."""
    def differs(what: str, name: str) -> ModelError:
        return ModelError(f"checkpoint {str(path)!r} differs from {str(first_path)!r} in the {what} of weight {name!r}; "
                          "average checkpoints of one run")

    for name in sorted(set(state) ^ set(first)):
        raise differs("presence", name)
    for name, value in first.items():
        if state[name].shape != value.shape:
            raise differs("shape", name)
        if state[name].dtype != value.dtype:
            raise differs("dtype", name)


def average_checkpoints(paths: list[str | Path], out: str | Path) -> Path:
    """Write the uniform average of the weights of several checkpoints of one run to ``out``.

    Averaging the checkpoints along the end of a training run ("checkpoint averaging", as in
    Vaswani et al. 2017; Izmailov et al. 2018 for the SGD view) smooths the noise of the last
    steps. The checkpoints must hold the same model, config, channels, anchors and data; the
    result records the steps that were averaged.
    """
    if len(paths) < 1:
        raise ModelError("give at least one checkpoint to average")
    datas = [checkpoint_config(p) for p in paths]
    first = datas[0]
    for p, d in zip(paths[1:], datas[1:]):
        for key in ("model", "config", "channels", "anchors", "grid", "data_fingerprint"):
            if d.get(key) != first.get(key):
                raise ModelError(f"checkpoint {str(p)!r} differs from {str(paths[0])!r} in {key}; average checkpoints of one run")
    for p, d in zip(paths[1:], datas[1:]):
        _check_same_weights(d["state_dict"], first["state_dict"], p, paths[0])
    state = {}
    for name, value in first["state_dict"].items():
        if value.is_floating_point():
            state[name] = sum(d["state_dict"][name].double() for d in datas).div(len(datas)).to(value.dtype)
        else:
            state[name] = value
    steps = [d.get("train", {}).get("steps") for d in datas]
    train = {**first.get("train", {}), "averaged_steps": steps, "steps": max(s for s in steps if s is not None) if any(
        s is not None for s in steps) else None}
    out = Path(out)
    meta = {k: v for k, v in first.items() if k != "state_dict"}
    meta["train"] = train
    out.parent.mkdir(parents=True, exist_ok=True)  # only now: a refused input leaves nothing behind
    _atomic_save({**meta, "state_dict": state}, out)
    (out.parent / "config.json").write_text(json.dumps(meta, indent=2) + "\n")
    return out
