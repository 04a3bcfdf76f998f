"""What a leaderboard entry and a submission's names must be, checked before anything is rendered.

Entries arrive as files in pull requests, so every entry read from a board is checked here: the
fields the table and the site read must be there with the right types (a metric that is a string
would be printed as it is), and the file must be a plain file of sensible size. Team and model
names name the entry's file (``<slug(team)>--<slug(model)>.json``), so they must be one line,
short, and have a slug.
"""

from __future__ import annotations

import re
import unicodedata
from pathlib import Path

from dogma_bench.errors import DogmaBenchError
from dogma_bench.numbers import is_number

__all__ = ["EntryError", "MAX_ENTRY_BYTES", "MAX_NAME_CHARS", "slug", "entry_key", "check_names", "check_entry"]

#: an entry is about 55 kB (curves and bootstrap replicates); anything far larger is not one
MAX_ENTRY_BYTES = 16 << 20
MAX_NAME_CHARS = 100
_SLUG_CHARS = 60


class EntryError(DogmaBenchError):
    """A leaderboard entry file, or a submission's team or model name, that the board cannot take."""


def slug(text: str) -> str:
    """File-name form of a name: lower case, each run of other characters one ``-``, at most 60 characters
    (``"entry"`` for a name with no letter or digit, which :func:`check_names` refuses in submissions)."""
    return re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-")[:_SLUG_CHARS] or "entry"


def entry_key(team: str, model: str) -> str:
    """The name of an entry's file without ``.json``: two entries with the same key are the same entry."""
    return f"{slug(str(team))}--{slug(str(model))}"


def _hidden_characters(text: str) -> list[str]:
    """Control, format (bidirectional overrides, zero-width) and line/paragraph separator characters."""
    return sorted({f"U+{ord(c):04X}" for c in text if unicodedata.category(c) in ("Cc", "Cf", "Zl", "Zp")})


def check_names(team: object, model: object) -> None:
    """Refuse a team or model name that is not a string of one line, at most :data:`MAX_NAME_CHARS`
    characters, with at least one letter or digit (``a-z``, ``0-9``) for its slug."""
    for what, value in (("team", team), ("model", model)):
        if not isinstance(value, str):
            raise EntryError(f"the {what} name must be text, got {type(value).__name__}; set meta.{what} in the prediction set")
        hidden = _hidden_characters(value)
        if hidden:
            raise EntryError(f"the {what} name {value[:60]!r} holds control or invisible characters "
                             f"({', '.join(hidden[:5])}); give a one-line name (predict again with another --{what})")
        if len(value) > MAX_NAME_CHARS:
            raise EntryError(f"the {what} name {value[:40]!r}… has {len(value)} characters, more than {MAX_NAME_CHARS}; "
                             f"give a shorter one (predict again with another --{what})")
        if not re.search(r"[a-z0-9]", value.lower()):
            raise EntryError(f"the {what} name {value!r} has no letter or digit (a-z, 0-9) to name its entry's file; "
                             f"give one that has (predict again with another --{what})")


def _fail(path: Path, problem: str) -> EntryError:
    return EntryError(f"leaderboard entry {str(path)!r}: {problem}; fix or remove the file")


def _number_or_none(path: Path, where: str, value) -> None:
    if value is not None and not is_number(value):
        raise _fail(path, f"{where} must be a finite number or null, got {value!r:.60}")


def _interval(path: Path, where: str, value) -> None:
    if value is None:
        return
    if not isinstance(value, list) or len(value) != 2:
        raise _fail(path, f"{where} must be a list of two numbers or null, got {value!r:.60}")
    for v in value:
        _number_or_none(path, where, v)


def _table(path: Path, where: str, value, optional: bool = True) -> dict:
    if value is None and optional:
        return {}
    if not isinstance(value, dict):
        raise _fail(path, f"{where} must be a table (JSON object), got {type(value).__name__}")
    return value


_TEXT = ("model", "team", "date", "hardware", "against")
_OPTIONAL_TEXT = ("code", "checkpoint_sha256", "supervision", "split", "predictions_sha256", "ablated_predictions_sha256",
                  "data_fingerprint")
_GAIN_METRICS = ("ap", "occluded_recall", "occlusion_survival", "auc")
_RMSE = ("width", "length", "position", "orientation_deg")


def check_entry(entry: object, path: str | Path) -> dict:
    """``entry`` (read from ``path``) if it has every field the leaderboard reads, with the right type."""
    path = Path(path)
    if not isinstance(entry, dict):
        raise _fail(path, f"it must hold a JSON object, got {type(entry).__name__}")
    missing = [k for k in (*_TEXT, "metrics", "ms_per_frame") if k not in entry]
    if missing:
        raise _fail(path, f"it lacks {', '.join(missing)}")
    for key in _TEXT:
        if not isinstance(entry[key], str):
            raise _fail(path, f"{key} must be text, got {type(entry[key]).__name__}")
    for key in _OPTIONAL_TEXT:
        if entry.get(key) is not None and not isinstance(entry[key], str):
            raise _fail(path, f"{key} must be text, got {type(entry[key]).__name__}")
    if "baseline" in entry and not isinstance(entry["baseline"], bool):
        raise _fail(path, f"baseline must be true or false, got {entry['baseline']!r:.60}")
    if not is_number(entry["ms_per_frame"]) or entry["ms_per_frame"] < 0:
        raise _fail(path, f"ms_per_frame must be a non-negative number, got {entry['ms_per_frame']!r:.60}")
    metrics = _table(path, "metrics", entry["metrics"], optional=False)
    for key in ("ap", "auc"):
        if key not in metrics:
            raise _fail(path, f"metrics lacks {key}")
    for key in ("ap", "auc", "ap_iou_0.3", "occluded_recall"):
        _number_or_none(path, f"metrics.{key}", metrics.get(key))
        _interval(path, f"metrics.{key}_interval", metrics.get(f"{key}_interval"))
    rmse = _table(path, "metrics.rmse", metrics.get("rmse"), optional=False)
    for key in _RMSE:
        if key not in rmse:
            raise _fail(path, f"metrics.rmse lacks {key}")
        _number_or_none(path, f"metrics.rmse.{key}", rmse[key])
        _interval(path, f"metrics.rmse.{key}_interval", rmse.get(f"{key}_interval"))
    _number_or_none(path, "metrics.distance.map", _table(path, "metrics.distance", metrics.get("distance")).get("map"))
    tracking = _table(path, "metrics.tracking", metrics.get("tracking"))
    for key in ("hota", "idf1", "mota", "occlusion_survival"):
        _number_or_none(path, f"metrics.tracking.{key}", tracking.get(key))
    _interval(path, "metrics.tracking.occlusion_survival_interval", tracking.get("occlusion_survival_interval"))
    gain = _table(path, "metrics.memory_gain", metrics.get("memory_gain"))
    for key in _GAIN_METRICS if gain else ():
        block = _table(path, f"metrics.memory_gain.{key}", gain.get(key))
        for part in ("online", "reset", "gain", "probability_positive"):
            _number_or_none(path, f"metrics.memory_gain.{key}.{part}", block.get(part))
        _interval(path, f"metrics.memory_gain.{key}.gain_interval", block.get("gain_interval"))
    paper = _table(path, "metrics.paper_protocol", metrics.get("paper_protocol"))
    for key in ("ap", "auc"):
        _number_or_none(path, f"metrics.paper_protocol.{key}", paper.get(key))
        _interval(path, f"metrics.paper_protocol.{key}_interval", paper.get(f"{key}_interval"))
    _table(path, "curves", entry.get("curves"))
    return entry
