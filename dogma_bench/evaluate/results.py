"""Typed scoring results: one prediction set's scores and the ``metrics.json`` that holds them.

:class:`SetScores` is what :func:`dogma_bench.evaluate.run.score_prediction_set` makes (its
``to_dict`` is what callers and ``metrics.json`` see); :class:`MetricsFile` is the report's
``metrics.json``. ``from_dict`` validates what it reads: the protocol version, what the scores
are against, and every value a score table shows (each column of
:mod:`dogma_bench.evaluate.columns` must be missing or a number where it is a number), so a
hand-edited or foreign file fails with one line naming the field, not deep inside a table.
"""

from __future__ import annotations

import json
import math
import numbers
from dataclasses import dataclass, field
from pathlib import Path

from dogma_bench.errors import DogmaBenchError
from dogma_bench.evaluate.columns import REPORT, columns_for
from dogma_bench.protocol import PROTOCOL, PROTOCOL_VERSION

__all__ = ["ResultsError", "PaperProtocolScores", "SetScores", "MetricsFile", "read_metrics"]

AGAINST_KINDS = ("truth", "labels")
_OTHER_IOU_KEY = f"ap_iou_{PROTOCOL.other_iou_thresholds[0]:g}"


class ResultsError(DogmaBenchError, ValueError):
    """Scores read from a file that are not what the harness writes."""


def _where(where: str, key: str) -> str:
    return f"{where}: {key}" if where else key


def _number(value, where: str, key: str, optional: bool = True, low: float = -math.inf, high: float = math.inf):
    """``value`` if it is a number in ``[low, high]`` (or ``None`` when ``optional``), else ResultsError."""
    if value is None and optional:
        return None
    if isinstance(value, float) and math.isnan(value):  # a score with nothing to score (JSON's NaN): shown as "-"
        return value
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not (low <= value <= high):
        raise ResultsError(f"{_where(where, key)} is {value!r}, not a number in [{low}, {high}]; "
                           "rescore the predictions with `dogma-bench evaluate`")
    return value


def _interval(value, where: str, key: str):
    if value is None:
        return None
    if not (isinstance(value, (list, tuple)) and len(value) == 2):
        raise ResultsError(f"{_where(where, key)} is {value!r}, not an interval [low, high]")
    return [_number(v, where, key) for v in value]


def _mapping(value, where: str, key: str, optional: bool = False) -> dict | None:
    if value is None and optional:
        return None
    if not isinstance(value, dict):
        raise ResultsError(f"{_where(where, key)} is missing or not an object; rescore the predictions with "
                           "`dogma-bench evaluate`")
    return value


def _protocol_version(value, where: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ResultsError(f"{_where(where, 'protocol_version')} is {value!r}, not a protocol version (a whole number "
                           f">= 1; this toolkit scores under protocol {PROTOCOL_VERSION}): rescore the predictions")
    return value


@dataclass(frozen=True)
class PaperProtocolScores:
    """The paper's protocol beside a truth headline: detection and segmentation against the labels.

    ``ap_other_iou`` is AP at the protocol's other IoU (``ap_iou_0.3`` in the dict).
    """

    ap: float
    auc: float
    truth_boxes: int
    matched_pairs: int
    rmse: dict
    ap_interval: list | None = None
    auc_interval: list | None = None
    ap_other_iou: float | None = None
    against: str = "labels"

    def to_dict(self) -> dict:
        return {"against": self.against, "ap": self.ap, "ap_interval": self.ap_interval, _OTHER_IOU_KEY: self.ap_other_iou,
                "auc": self.auc, "auc_interval": self.auc_interval, "rmse": self.rmse, "truth_boxes": self.truth_boxes,
                "matched_pairs": self.matched_pairs}

    @classmethod
    def from_dict(cls, data, where: str = "paper_protocol") -> PaperProtocolScores:
        data = _mapping(data, where, "paper_protocol")
        return cls(ap=_number(data.get("ap"), where, "ap", False, 0, 1), auc=_number(data.get("auc"), where, "auc", False, 0, 1),
                   truth_boxes=int(_number(data.get("truth_boxes"), where, "truth_boxes", False, 0)),
                   matched_pairs=int(_number(data.get("matched_pairs"), where, "matched_pairs", False, 0)),
                   rmse=_mapping(data.get("rmse"), where, "rmse"),
                   ap_interval=_interval(data.get("ap_interval"), where, "ap_interval"),
                   auc_interval=_interval(data.get("auc_interval"), where, "auc_interval"),
                   ap_other_iou=_number(data.get(_OTHER_IOU_KEY), where, _OTHER_IOU_KEY, True, 0, 1),
                   against=str(data.get("against", "labels")))


@dataclass(frozen=True)
class SetScores:
    """Every score of one prediction set (one value of ``metrics.json``'s ``models``).

    ``detection``, ``segmentation`` and ``tracking`` keep the nested form the scoring functions
    give (:func:`~dogma_bench.evaluate.scoring.score_detections`, ``docs/scoring.md``); what the
    tables read from them is checked on :meth:`from_dict`. ``memory_gain``: the set's scores
    minus those of its ablated twin (:func:`dogma_bench.evaluate.memory.memory_gain`), where
    that was scored beside it.
    """

    meta: dict
    against: str
    split: str
    detection: dict
    segmentation: dict
    tracking: dict | None = None
    paper_protocol: PaperProtocolScores | None = None
    protocol_version: int = PROTOCOL_VERSION
    memory_gain: dict | None = None

    def to_dict(self) -> dict:
        out = {"protocol_version": self.protocol_version, "meta": self.meta, "against": self.against, "split": self.split,
               "detection": self.detection, "segmentation": self.segmentation, "tracking": self.tracking}
        if self.paper_protocol is not None:
            out["paper_protocol"] = self.paper_protocol.to_dict()
        if self.memory_gain is not None:
            out["memory_gain"] = self.memory_gain
        return out

    @classmethod
    def from_dict(cls, data, where: str = "") -> SetScores:
        data = _mapping(data, where, "scores")
        against = data.get("against")
        if against not in AGAINST_KINDS:
            raise ResultsError(f"{_where(where, 'against')} is {against!r}, not one of {', '.join(AGAINST_KINDS)}")
        detection = _mapping(data.get("detection"), where, "detection")
        _number(detection.get("ap"), where, "detection.ap", False, 0, 1)
        segmentation = _mapping(data.get("segmentation"), where, "segmentation")
        _number(segmentation.get("auc"), where, "segmentation.auc", False, 0, 1)
        paper = data.get("paper_protocol")
        scores = cls(meta=_mapping(data.get("meta"), where, "meta"), against=against, split=str(data.get("split")),
                     detection=detection, segmentation=segmentation,
                     tracking=_mapping(data.get("tracking"), where, "tracking", optional=True),
                     paper_protocol=PaperProtocolScores.from_dict(paper, _where(where, "paper_protocol")) if paper else None,
                     protocol_version=_protocol_version(data.get("protocol_version"), where),
                     memory_gain=_mapping(data.get("memory_gain"), where, "memory_gain", optional=True))
        as_dict = scores.to_dict()
        for c in columns_for(REPORT):  # every number a table shows
            if c.key == "model" or c.is_text:
                continue
            value, interval = c.of_result(as_dict)
            _number(value, where, ".".join(c.result))
            if c.result_interval:
                _interval(interval, where, ".".join(c.result_interval))
        return scores


@dataclass(frozen=True)
class MetricsFile:
    """A report's ``metrics.json``: the protocol, what was scored against, the caption, and per set its scores."""

    against: str
    caption: str
    models: dict[str, SetScores] = field(default_factory=dict)
    protocol: dict = field(default_factory=PROTOCOL.to_dict)

    @property
    def protocol_version(self) -> int:
        return self.protocol["version"]

    def to_dict(self) -> dict:
        return {"protocol_version": self.protocol_version, "protocol": self.protocol, "against": self.against,
                "caption": self.caption, "models": {name: s.to_dict() for name, s in self.models.items()}}

    @classmethod
    def from_dict(cls, data, where: str = "metrics.json") -> MetricsFile:
        data = _mapping(data, where, "the file")
        protocol = _mapping(data.get("protocol"), where, "protocol")
        version = _protocol_version(data.get("protocol_version"), where)
        if protocol.get("version") != version:
            raise ResultsError(f"{where}: protocol_version {version} differs from protocol.version "
                               f"{protocol.get('version')!r}; rescore the predictions with `dogma-bench evaluate`")
        models = _mapping(data.get("models"), where, "models")
        return cls(against=str(data.get("against")), caption=str(data.get("caption", "")), protocol=protocol,
                   models={str(name): SetScores.from_dict(s, f"{where}: models.{name}") for name, s in models.items()})


def read_metrics(path: str | Path) -> MetricsFile:
    """A report's ``metrics.json``, validated (:class:`ResultsError` naming the file and the field)."""
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except OSError as err:
        raise ResultsError(f"cannot read {str(path)!r} ({err.strerror or err}); give the metrics.json of a report") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ResultsError(f"{str(path)!r} is not JSON ({err}); give the metrics.json that `dogma-bench evaluate` wrote") from None
    return MetricsFile.from_dict(data, where=str(path))
