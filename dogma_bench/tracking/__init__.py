"""Tracking: a baseline tracker for any model's detections and the field's tracking metrics.

``track_boxes`` links per-frame boxes into tracks (or keeps a model's own track ids);
``tracking_scores`` tracks and scores in one call: CLEAR MOT / IDF1 (py-motmetrics), HOTA
(TrackEval), occlusion survival and size spread along tracks. See ``docs/tracking.md``.
"""

from __future__ import annotations

import pandas as pd

from dogma_bench.numbers import finite_or_none

from .metrics import IGNORE_VISIBILITY, clear_mot, hota, prepare_tracks, tracking_frames
from .occlusion import occlusion_summary, occlusion_survival, size_spread
from .tracker import TrackerParams, track_boxes

__all__ = ["TrackerParams", "track_boxes", "clear_mot", "hota", "prepare_tracks", "occlusion_survival",
           "occlusion_summary", "size_spread", "tracking_scores"]


def tracking_scores(pred_boxes: pd.DataFrame, truth: pd.DataFrame, params: TrackerParams = TrackerParams(),
                    dt: float = 0.1, iou_threshold: float = 0.5, grid_half_extent: float | None = None) -> dict:
    """Track ``pred_boxes`` (or use their own ``track_id``, see :class:`TrackerParams`) and score
    the tracks against ``truth`` (simulator truth or label boxes: ``sequence, frame, track_id``,
    box columns, optional ``visibility``).

    Returns a JSON-serialisable dict (NaN as None): ``clear_mot``, ``hota`` (see
    :mod:`dogma_bench.tracking.metrics`), ``occlusion`` (:func:`occlusion_summary`; None without a
    visibility column, i.e. against labels), ``size_spread``, ``tracker`` (the parameters, or
    ``"given ids"``) and ``tracked_boxes``.
    """
    given = "track_id" in pred_boxes.columns and params.use_given_ids
    tracks = track_boxes(pred_boxes, params, dt=dt)
    if "sequence" not in tracks.columns:
        tracks = tracks.assign(sequence="")
    prep = {"grid_half_extent": grid_half_extent}
    # hota prepares at prepare_tracks' own threshold; the same frames (and IoUs) serve both when it is this one
    mot_frames = tracking_frames(tracks, truth, iou_threshold=iou_threshold, **prep)
    hota_frames = mot_frames if iou_threshold == 0.5 else tracking_frames(tracks, truth, **prep)
    out = {
        "tracker": "given ids" if given else {k: getattr(params, k) for k in params.__dataclass_fields__},
        "tracked_boxes": int(len(tracks)), "predicted_boxes": int(len(pred_boxes)),
        "clear_mot": clear_mot(None, None, iou_threshold=iou_threshold, frames=mot_frames),
        "hota": hota(None, None, frames=hota_frames),
        "occlusion": None,
        "size_spread": size_spread(tracks, truth, iou_threshold=iou_threshold),
    }
    if "visibility" in truth.columns:
        events = occlusion_survival(tracks, truth, iou_threshold=iou_threshold, hidden_visibility=IGNORE_VISIBILITY)
        out["occlusion"] = occlusion_summary(events)
        # one row per event, for the per-track timeline of the report
        out["occlusion_events"] = events.to_dict(orient="list")
    return finite_or_none(out)
