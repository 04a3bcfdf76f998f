"""The scoring protocol: every threshold, seed and rule a score depends on, in one versioned object.

A score is only comparable with another scored under the same protocol. ``metrics.json``, each
leaderboard entry and the site carry :attr:`ScoringProtocol.version`; the leaderboard marks
entries scored under an older one, and ``dogma-bench leaderboard rescore`` renews them. What each
field means: ``docs/scoring-protocol.md``.

Any change of a field is a new protocol: raise ``version`` and add its digest to
:data:`PUBLISHED_DIGESTS` (a test compares the two, so a number cannot change unnoticed).

This module sits in the shared layer (docs/architecture.md) so that ``metrics/``, ``tracking/``,
``evaluate/`` and ``leaderboard/`` read the same object without importing each other.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict, dataclass

from dogma_bench.conventions import MIN_VISIBILITY

__all__ = ["ScoringProtocol", "PROTOCOL", "PROTOCOL_VERSION", "PUBLISHED_DIGESTS", "DEFAULT_TRACK_MIN_SCORE",
           "is_current_protocol"]


@dataclass(frozen=True)
class ScoringProtocol:
    """The benchmark's scoring rules (distances in metres, shares in [0, 1]).

    Attributes:
        version: raised with every change of any other field.
        headline_iou: the rotated IoU of the headline AP, the operating point and the box errors.
        iou_thresholds: every IoU at which AP is reported (the headline's included).
        min_visibility: truth boxes less visible than this are ignored in AP and box errors
            (neither true nor false positives; :data:`dogma_bench.conventions.MIN_VISIBILITY`).
        visibility_bins: ``[low, high)`` bins of the recall-by-visibility breakdown.
        range_rings: ``[low, high)`` rings (m from the ego) of the by-range breakdown.
        grid_edge: which truth is scored: ``"centre"``, a box whose centre lies inside the grid
            (``|x|, |y| <= half the grid's width``), however much of it sticks out.
        occupied_mass: against the truth, a cell is scored for segmentation where ``m_occ`` is
            above this (dynamic where a road user covers it, static elsewhere).
        auc_bins: score bins of the streaming ROC-AUC.
        distance_thresholds: centre distances (m) of the nuScenes-style AP.
        tp_distance: the distance (m) the true-positive errors ATE / ASE / AOE are taken at.
        bootstrap_resamples, bootstrap_seed, bootstrap_level: the intervals' resamples of the
            test sequences, the seed of their draws, and their coverage.
        track_min_score: the tracker's score gate for prediction sets that state none
            (``meta.track_min_score``).
    """

    version: int = 1
    headline_iou: float = 0.5
    iou_thresholds: tuple[float, ...] = (0.3, 0.5)  # 0.3 measures detection, 0.5 also sub-cell regression
    min_visibility: float = MIN_VISIBILITY
    visibility_bins: tuple[tuple[float, float], ...] = ((0.0, MIN_VISIBILITY), (MIN_VISIBILITY, 0.7), (0.7, 1.01))
    range_rings: tuple[tuple[float, float], ...] = ((0.0, 10.0), (10.0, 20.0), (20.0, 40.0), (40.0, math.inf))
    grid_edge: str = "centre"
    occupied_mass: float = 0.5
    auc_bins: int = 10_000
    distance_thresholds: tuple[float, ...] = (0.5, 1.0, 2.0, 4.0)  # the nuScenes thresholds
    tp_distance: float = 2.0
    bootstrap_resamples: int = 1000
    bootstrap_seed: int = 0
    bootstrap_level: float = 0.95
    track_min_score: float = 0.5

    def __post_init__(self) -> None:
        if self.headline_iou not in self.iou_thresholds:
            raise ValueError(f"headline_iou {self.headline_iou} is not among iou_thresholds {self.iou_thresholds}")
        if self.tp_distance not in self.distance_thresholds:
            raise ValueError(f"tp_distance {self.tp_distance} is not among distance_thresholds {self.distance_thresholds}")
        if self.grid_edge != "centre":
            raise ValueError(f"grid_edge {self.grid_edge!r}: only 'centre' is defined")

    @property
    def other_iou_thresholds(self) -> tuple[float, ...]:
        """The IoUs of the AP reported beside the headline (``ap_iou_<t>`` in the results)."""
        return tuple(t for t in self.iou_thresholds if t != self.headline_iou)

    def inside_grid(self, x, y, half_extent: float):
        """The :attr:`grid_edge` rule: which truth centres ``x, y`` (m, arrays) are scored."""
        return (abs(x) <= half_extent) & (abs(y) <= half_extent)

    def to_dict(self) -> dict:
        """Every field as JSON (``inf`` as the string ``"inf"``, tuples as lists)."""
        def plain(value):
            if isinstance(value, (tuple, list)):
                return [plain(v) for v in value]
            if isinstance(value, float) and math.isinf(value):
                return "inf"
            return value
        return {k: plain(v) for k, v in asdict(self).items()}

    def digest(self) -> str:
        """sha256 of :meth:`to_dict` (keys sorted): equal digests, equal rules."""
        return hashlib.sha256(json.dumps(self.to_dict(), sort_keys=True).encode()).hexdigest()


PROTOCOL = ScoringProtocol()
PROTOCOL_VERSION = PROTOCOL.version
#: version -> digest of every protocol published; entries scored under an earlier one are marked older
PUBLISHED_DIGESTS = {1: "555810de87caa9d1236333d989929e94bdeaf963203519606eb31d695f3b3636"}
#: the tracker's score gate for prediction sets that name none
DEFAULT_TRACK_MIN_SCORE = PROTOCOL.track_min_score


def is_current_protocol(version) -> bool:
    """Whether ``version`` (from a file: any value) is the current protocol's."""
    return isinstance(version, int) and not isinstance(version, bool) and version == PROTOCOL_VERSION
