"""Tracking metrics computed by the field's libraries: CLEAR MOT and IDF1 by py-motmetrics, HOTA by
TrackEval. This module only builds their inputs (rotated-IoU similarities per frame) and reads
their outputs.

Both take tables ``sequence, frame, track_id, x, y, width, length, yaw`` (predictions may carry
``score``; truth may carry ``visibility``). Hardly visible truth (``visibility < 0.3``, simulator
truth only) is handled as detection scoring handles it (``dogma_bench.evaluate.scoring``): such
truth rows are *dropped* from the truth, and so is every prediction that the greedy per-frame
matching (:func:`dogma_bench.metrics.match`, IoU >= 0.5, descending score) pairs with one of them
in that frame: neither a miss nor a false positive. See :func:`prepare_tracks`.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import pandas as pd
from scipy.optimize import linear_sum_assignment

from dogma_bench.conventions import BOX_COLUMNS, MIN_VISIBILITY
from dogma_bench.metrics import match
from dogma_bench.metrics.iou import rotated_iou

__all__ = ["IGNORE_VISIBILITY", "prepare_tracks", "clear_mot", "hota", "MOT_METRICS", "num_fragmentations",
           "tracking_frames", "mot_events", "MOT_EVENTS_VERSIONS", "hota_sequence", "id_global_assignment"]

IGNORE_VISIBILITY = MIN_VISIBILITY
MOT_METRICS = ["mota", "motp", "idf1", "num_switches", "num_fragmentations", "mostly_tracked", "partially_tracked",
               "mostly_lost", "num_frames", "num_objects", "num_predictions", "num_misses", "num_false_positives",
               "num_unique_objects"]
_TRACK_COLUMNS = ("sequence", "frame", "track_id", *BOX_COLUMNS)


def _check(table: pd.DataFrame, name: str) -> pd.DataFrame:
    if not isinstance(table, pd.DataFrame):
        raise ValueError(f"{name} must be a DataFrame, got {type(table).__name__}")
    missing = [c for c in _TRACK_COLUMNS if c not in table.columns]
    if missing:
        raise ValueError(f"{name} lacks column(s) {', '.join(missing)}")
    dup = table.duplicated(["sequence", "frame", "track_id"])
    if dup.any():
        raise ValueError(f"{name} has a track_id twice in one frame in {int(dup.sum())} rows")
    return table.reset_index(drop=True)


def prepare_tracks(pred_tracks: pd.DataFrame, truth_tracks: pd.DataFrame, ignore_visibility: float = IGNORE_VISIBILITY,
                   iou_threshold: float = 0.5, grid_half_extent: float | None = None) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The predictions and truth that the tracking metrics count.

    Truth whose centre lies outside ``|x|, |y| <= grid_half_extent`` (when given) is dropped,
    as in detection scoring. Truth with ``visibility < ignore_visibility`` (when the column
    exists) is dropped together with the predictions matched to it at ``iou_threshold``.
    """
    pred = _check(pred_tracks, "pred_tracks")
    truth = _check(truth_tracks, "truth_tracks")
    if grid_half_extent is not None:
        truth = truth[(truth["x"].abs() <= grid_half_extent) & (truth["y"].abs() <= grid_half_extent)].reset_index(drop=True)
    if "visibility" not in truth.columns:
        return pred, truth
    hidden = truth["visibility"].to_numpy() < ignore_visibility
    if hidden.any() and len(pred):
        scored = pred if "score" in pred.columns else pred.assign(score=1.0)
        m = match(scored, truth, iou_threshold)
        drop = m["truth_index"].isin(set(np.flatnonzero(hidden))).to_numpy()
        pred = pred[~drop].reset_index(drop=True)
    return pred, truth[~hidden].reset_index(drop=True)


class _Frame(NamedTuple):
    """One frame's boxes as arrays: track ids ``[n]`` and boxes ``[n, 5]`` (BOX_COLUMNS), in table order,
    and their rotated IoU ``[n truth, m predicted]``."""

    frame: int
    truth_ids: np.ndarray
    truth_boxes: np.ndarray
    pred_ids: np.ndarray
    pred_boxes: np.ndarray
    iou: np.ndarray


def _by_frame(table: pd.DataFrame, rows: np.ndarray, last: int):
    """The ``rows`` of ``table`` split by frame ``0..last``: ``(ids, boxes)`` per frame, table order kept."""
    frames = table["frame"].to_numpy(np.int64)[rows]
    order = rows[np.argsort(frames, kind="stable")]
    ids = table["track_id"].to_numpy(np.int64)[order]
    boxes = table[list(BOX_COLUMNS)].to_numpy(np.float64)[order]
    bounds = np.searchsorted(np.sort(frames, kind="stable"), np.arange(last + 2), side="left")
    return [(ids[a:b], boxes[a:b]) for a, b in zip(bounds[:-1], bounds[1:])]


def _frames(pred: pd.DataFrame, truth: pd.DataFrame) -> list[tuple[str, list[_Frame]]]:
    """Per sequence: ``(name, [_Frame, ...])`` over every frame in range.

    Arrays, not per-frame DataFrames: slicing a DataFrame per frame cost ~20x the metrics themselves.
    A list, so that CLEAR MOT and HOTA of the same tracks share the IoUs (see :func:`tracking_frames`).
    """
    return list(_frame_iter(pred, truth))


def _frame_iter(pred: pd.DataFrame, truth: pd.DataFrame):
    t_seq, p_seq = truth["sequence"].astype(str).to_numpy(), pred["sequence"].astype(str).to_numpy()
    t_frame, p_frame = truth["frame"].to_numpy(np.int64), pred["frame"].to_numpy(np.int64)
    for seq in sorted(set(t_seq) | set(p_seq)):
        t_rows, p_rows = np.flatnonzero(t_seq == seq), np.flatnonzero(p_seq == seq)
        last = int(max(t_frame[t_rows].max() if len(t_rows) else 0, p_frame[p_rows].max() if len(p_rows) else 0))
        t_split, p_split = _by_frame(truth, t_rows, last), _by_frame(pred, p_rows, last)
        yield seq, [_Frame(f, *t_split[f], *p_split[f], rotated_iou(t_split[f][1], p_split[f][1])) for f in range(last + 1)]


def tracking_frames(pred_tracks: pd.DataFrame, truth_tracks: pd.DataFrame, **prepare) -> list[tuple[str, list[_Frame]]]:
    """The per-sequence, per-frame input of :func:`clear_mot` and :func:`hota` (``frames=``) after
    :func:`prepare_tracks` (keyword arguments go to it): built once, for both metrics of the same tracks."""
    return _frames(*prepare_tracks(pred_tracks, truth_tracks, **prepare))


def clear_mot(pred_tracks: pd.DataFrame | None, truth_tracks: pd.DataFrame | None, iou_threshold: float = 0.5,
              frames: list[tuple[str, list[_Frame]]] | None = None, **prepare) -> dict:
    """CLEAR MOT (MOTA, MOTP), IDF1 and track counts, computed by py-motmetrics.

    One ``motmetrics.MOTAccumulator`` per sequence; in each frame the distance of a truth box and a
    predicted box is ``1 − rotated IoU``, and ``NaN`` (no match possible) where the IoU is below
    ``iou_threshold``; the sequences are combined by ``metrics.compute_many(...,
    generate_overall=True)`` (the "OVERALL" row: accumulators merged, ids kept apart).

    Returns ``mota, motp, idf1, id_switches, fragmentations, mostly_tracked, partially_tracked,
    mostly_lost, num_frames, num_objects, num_predictions, misses, false_positives,
    truth_tracks`` and ``per_sequence`` (mota, idf1, id_switches). ``motp`` is reported as the
    **mean IoU of the matched pairs**, i.e. ``1 −`` motmetrics' ``motp`` (a mean distance);
    ``motp_distance`` is motmetrics' own figure. Keyword arguments go to :func:`prepare_tracks`;
    ``frames``, when given, is :func:`tracking_frames` of the tables (prepared with ``iou_threshold``),
    which are then not read.
    """
    import motmetrics as mm

    if frames is None:
        frames = tracking_frames(pred_tracks, truth_tracks, iou_threshold=iou_threshold, **prepare)
    accs, names = [], []
    for seq, seq_frames in frames:
        dists = []
        for frame in seq_frames:
            dist = 1.0 - frame.iou
            dist[dist > 1.0 - iou_threshold] = np.nan
            dists.append(dist)
        if getattr(mm, "__version__", None) in MOT_EVENTS_VERSIONS:
            acc = mot_events(seq_frames, dists)
        else:
            acc = mm.MOTAccumulator(auto_id=False)
            for frame, dist in zip(seq_frames, dists):
                acc.update(frame.truth_ids, frame.pred_ids, dist, frameid=frame.frame)
        accs.append(acc)
        names.append(seq)
    if not accs:
        raise ValueError("no truth and no predictions to score")
    host = mm.metrics.create()
    # the same count as motmetrics' own num_fragmentations, whose per-object pandas loop was half of compute_many;
    # motmetrics still sums the sequences' counts for OVERALL (its num_fragmentations_m)
    host.register(num_fragmentations, deps=["obj_frequencies"], name="num_fragmentations")
    host.register(id_global_assignment)  # the same matrices as motmetrics' own; its pandas group-bys were a third of compute_many
    summary = host.compute_many(accs, metrics=MOT_METRICS, names=names, generate_overall=True)
    o = summary.loc["OVERALL"]
    motp_distance = float(o["motp"])
    return {
        "mota": float(o["mota"]), "motp": 1.0 - motp_distance if np.isfinite(motp_distance) else None,
        "motp_distance": motp_distance if np.isfinite(motp_distance) else None,
        "idf1": float(o["idf1"]), "id_switches": int(o["num_switches"]), "fragmentations": int(o["num_fragmentations"]),
        "mostly_tracked": int(o["mostly_tracked"]), "partially_tracked": int(o["partially_tracked"]),
        "mostly_lost": int(o["mostly_lost"]), "num_frames": int(o["num_frames"]), "num_objects": int(o["num_objects"]),
        "num_predictions": int(o["num_predictions"]), "misses": int(o["num_misses"]),
        "false_positives": int(o["num_false_positives"]), "truth_tracks": int(o["num_unique_objects"]),
        "iou_threshold": iou_threshold, "library": f"motmetrics {getattr(mm, '__version__', '?')}",
        "per_sequence": {n: {"mota": float(summary.loc[n, "mota"]), "idf1": float(summary.loc[n, "idf1"]),
                             "id_switches": int(summary.loc[n, "num_switches"])} for n in names},
    }


#: py-motmetrics releases whose ``MOTAccumulator.update`` :func:`mot_events` was checked against
#: (tests/test_tracking_metrics.py); with any other, clear_mot calls ``update`` per frame
MOT_EVENTS_VERSIONS = ("1.4.0",)


def mot_events(frames: list[_Frame], dists: list[np.ndarray]) -> pd.DataFrame:
    """The event table that ``motmetrics.MOTAccumulator(auto_id=False)`` builds from
    ``update(frame.truth_ids, frame.pred_ids, dist, frameid=frame.frame)`` per frame (default
    ``max_switch_time``), the same events in the same order, built by its
    ``new_event_dataframe_with_data``: ``update``'s per-event appends and ``setdiff1d`` were
    ~40% of the tracking metrics. The assignment is motmetrics' own ``linear_sum_assignment``.
    """
    import motmetrics as mm
    from motmetrics.lap import linear_sum_assignment

    nan = np.nan
    frame_ids, event_ids, types, o_col, h_col, d_col = [], [], [], [], [], []
    paired, result_pair, last_match, hyp_history = {}, {}, {}, {}  # update's m, res_m, last_match, hypHistory
    for frame, dist in zip(frames, dists):
        oids, hids = frame.truth_ids.tolist(), frame.pred_ids.tolist()
        no, nh = len(oids), len(hids)
        dist = np.array(dist, dtype=float).reshape(no, nh)
        finite = np.isfinite(dist)
        vi, vj = np.nonzero(finite)
        f_types = ["RAW"]
        f_o, f_h, f_d = [nan], [nan], [nan]
        f_types += ["RAW"] * len(vi)
        f_o += [oids[i] for i in vi.tolist()]
        f_h += [hids[j] for j in vj.tolist()]
        f_d += dist[vi, vj].tolist()
        lone_o = np.flatnonzero(~finite.any(axis=1)).tolist()
        lone_h = np.flatnonzero(~finite.any(axis=0)).tolist()
        f_types += ["RAW"] * (len(lone_o) + len(lone_h))
        f_o += [oids[i] for i in lone_o] + [nan] * len(lone_h)
        f_h += [nan] * len(lone_o) + [hids[j] for j in lone_h]
        f_d += [nan] * (len(lone_o) + len(lone_h))
        o_done, h_done = [False] * no, [False] * nh
        fid = frame.frame
        matched = []  # (type, i, j) of the frame's match events, in update's order
        if no and nh:
            for i, o in enumerate(oids):
                if o not in paired:
                    continue
                h_prev = paired[o]
                j = next((j for j in range(nh) if not h_done[j] and hids[j] == h_prev), None)
                if j is None or not finite[i, j]:
                    continue
                o_done[i] = h_done[j] = True
                matched.append(("MATCH", i, j))
                last_match[o] = fid
                hyp_history[hids[j]] = fid
            cost = dist.copy()
            cost[np.array(o_done, bool), :] = nan
            cost[:, np.array(h_done, bool)] = nan
            rids, cids = linear_sum_assignment(cost)
            for i, j in zip(rids, cids):
                if not np.isfinite(cost[i, j]):
                    continue
                o, h = oids[i], hids[j]
                switch = o in paired and paired[o] != h
                if switch and h not in hyp_history:
                    matched.append(("ASCEND", i, j))
                if h in result_pair and result_pair[h] != o:
                    if o not in last_match:
                        matched.append(("MIGRATE", i, j))
                    matched.append(("TRANSFER", i, j))
                hyp_history[h] = fid
                last_match[o] = fid
                matched.append(("SWITCH" if switch else "MATCH", i, j))
                o_done[i] = h_done[j] = True
                paired[o] = h
                result_pair[h] = o
        for kind, i, j in matched:
            f_types.append(kind)
            f_o.append(oids[i])
            f_h.append(hids[j])
            f_d.append(float(dist[i, j]))
        missed = [o for o, done in zip(oids, o_done) if not done]
        false = [h for h, done in zip(hids, h_done) if not done]
        f_types += ["MISS"] * len(missed) + ["FP"] * len(false)
        f_o += missed + [nan] * len(false)
        f_h += [nan] * len(missed) + false
        f_d += [nan] * (len(missed) + len(false))
        frame_ids += [fid] * len(f_types)
        event_ids += range(len(f_types))
        types += f_types
        o_col += f_o
        h_col += f_h
        d_col += f_d
    return mm.MOTAccumulator.new_event_dataframe_with_data(
        {"FrameId": frame_ids, "Event": event_ids}, {"Type": types, "OId": o_col, "HId": h_col, "D": d_col})


def num_fragmentations(df, obj_frequencies: pd.Series) -> int:
    """motmetrics' ``num_fragmentations`` in array operations: per object (of ``obj_frequencies``'
    index), the switches from a non-MISS event to a MISS event between its first and last
    non-MISS event, over motmetrics' event table ``df.noraw`` (events in frame order).

    Args:
        df: motmetrics' ``DataFrameMap`` of one accumulator (``noraw``: Type, OId, ... per event).
        obj_frequencies: events per object id (motmetrics' metric of that name).
    """
    events = df.noraw
    oid = events["OId"].to_numpy()
    counted = np.isin(oid, obj_frequencies.index.to_numpy())
    codes, _ = pd.factorize(oid[counted])
    miss = (events["Type"].to_numpy() == "MISS")[counted]
    order = np.argsort(codes, kind="stable")  # each object's events together, in event order
    codes, miss = codes[order], miss[order]
    position = np.arange(len(codes))
    last_seen = np.full(codes.max() + 1 if len(codes) else 0, -1, np.int64)
    np.maximum.at(last_seen, codes[~miss], position[~miss])
    same = codes[1:] == codes[:-1]
    onset = same & ~miss[:-1] & miss[1:]  # a MISS right after a non-MISS of the same object...
    return int(np.count_nonzero(onset & (position[1:] < last_seen[codes[1:]])))  # ...before its last non-MISS


def id_global_assignment(df, ana=None) -> dict:
    """motmetrics' ``id_global_assignment`` (the IDF1 assignment) from its event table in array
    operations: the same false-positive and false-negative matrices (objects and hypotheses in
    sorted id order, counts of the frames each appears in and of the frames each pair is within
    the distance threshold), assigned by motmetrics' own ``linear_sum_assignment``.

    Args:
        df: motmetrics' ``DataFrameMap`` of one accumulator (``raw``: the RAW events, indexed by
            FrameId and Event, with OId, HId and D).
        ana: unused (motmetrics passes its analysis options).
    """
    from motmetrics.lap import linear_sum_assignment as mm_assignment

    del ana
    raw = df.raw
    frame = raw.index.get_level_values("FrameId").to_numpy(np.int64)
    oid, hid = raw["OId"].to_numpy(np.float64), raw["HId"].to_numpy(np.float64)
    d = raw["D"].to_numpy(np.float64)
    has_o, has_h = ~np.isnan(oid), ~np.isnan(hid)
    o_ids, o_code = np.unique(oid[has_o], return_inverse=True)
    h_ids, h_code = np.unique(hid[has_h], return_inverse=True)
    no, nh = len(o_ids), len(h_ids)
    span = int(frame.max() - frame.min() + 1) if len(frame) else 1

    def frames_per_id(codes: np.ndarray, frames: np.ndarray, n: int) -> np.ndarray:
        seen = np.unique(codes.astype(np.int64) * span + (frames - (frame.min() if len(frame) else 0)))
        return np.bincount(seen // span, minlength=n).astype(np.float64)

    ocs, hcs = frames_per_id(o_code, frame[has_o], no), frames_per_id(h_code, frame[has_h], nh)
    o_full, h_full = np.full(len(raw), -1, np.int64), np.full(len(raw), -1, np.int64)
    o_full[has_o], h_full[has_h] = o_code, h_code
    pair = has_o & has_h & ~np.isnan(d)
    tps = np.bincount(o_full[pair] * nh + h_full[pair], minlength=no * nh).reshape(no, nh).astype(np.float64)
    fpmatrix = np.full((no + nh, no + nh), 0.0)
    fnmatrix = np.full((no + nh, no + nh), 0.0)
    fpmatrix[no:, :nh] = np.nan
    fnmatrix[:no, nh:] = np.nan
    fnmatrix[:no, :nh] = ocs[:, np.newaxis]
    fnmatrix[np.arange(no), nh + np.arange(no)] = ocs
    fpmatrix[:no, :nh] = hcs[np.newaxis, :]
    fpmatrix[no + np.arange(nh), np.arange(nh)] = hcs
    fpmatrix[:no, :nh] -= tps
    fnmatrix[:no, :nh] -= tps
    costs = fpmatrix + fnmatrix
    rids, cids = mm_assignment(costs)
    return {"fpmatrix": fpmatrix, "fnmatrix": fnmatrix, "rids": rids, "cids": cids, "costs": costs,
            "min_cost": costs[rids, cids].sum()}


def hota_data(pred: pd.DataFrame | None, truth: pd.DataFrame | None,
              frames: list[tuple[str, list[_Frame]]] | None = None) -> dict[str, dict]:
    """TrackEval's per-sequence input dicts (ids remapped to ``0..n-1`` per sequence); ``frames``:
    see :func:`hota`."""
    out = {}
    for seq, seq_frames in (_frames(pred, truth) if frames is None else frames):
        t_all = np.concatenate([f.truth_ids for f in seq_frames]) if seq_frames else np.zeros(0, np.int64)
        p_all = np.concatenate([f.pred_ids for f in seq_frames]) if seq_frames else np.zeros(0, np.int64)
        t_ids, p_ids = np.unique(t_all), np.unique(p_all)
        data = {"gt_ids": [], "tracker_ids": [], "similarity_scores": [], "num_timesteps": len(seq_frames),
                "num_gt_dets": int(len(t_all)), "num_tracker_dets": int(len(p_all)),
                "num_gt_ids": int(len(t_ids)), "num_tracker_ids": int(len(p_ids)), "seq": seq}
        for frame in seq_frames:
            data["gt_ids"].append(np.searchsorted(t_ids, frame.truth_ids))
            data["tracker_ids"].append(np.searchsorted(p_ids, frame.pred_ids))
            data["similarity_scores"].append(frame.iou)
        out[seq] = data
    return out


def hota_sequence(metric, data: dict) -> dict:
    """TrackEval's ``metric.eval_sequence(data)`` (``metric`` a ``trackeval.metrics.HOTA``) with
    the same numbers bit for bit, its loop over the 19 alphas per frame done as array operations
    over all alphas at once: that loop was ~70 % of the tracking metrics' time. Every sum is
    taken in TrackEval's order (a cumulative sum in place of its left-to-right ``sum``), so the
    results are equal, not just close (tests/test_tracking_metrics.py compares them on random
    sequences)."""
    if data["num_tracker_dets"] == 0 or data["num_gt_dets"] == 0:
        return metric.eval_sequence(data)  # its early answers
    alphas = np.asarray(metric.array_labels)
    eps = np.finfo("float").eps
    res = {f: np.zeros(len(alphas), dtype=float) for f in metric.float_array_fields + metric.integer_array_fields}
    res.update({f: 0 for f in metric.float_fields})
    potential = np.zeros((data["num_gt_ids"], data["num_tracker_ids"]))
    gt_count = np.zeros((data["num_gt_ids"], 1))
    tracker_count = np.zeros((1, data["num_tracker_ids"]))
    for gt_ids, tracker_ids, similarity in zip(data["gt_ids"], data["tracker_ids"], data["similarity_scores"]):
        denom = similarity.sum(0)[np.newaxis, :] + similarity.sum(1)[:, np.newaxis] - similarity
        sim_iou = np.zeros_like(similarity)
        mask = denom > 0 + eps
        sim_iou[mask] = similarity[mask] / denom[mask]
        potential[gt_ids[:, np.newaxis], tracker_ids[np.newaxis, :]] += sim_iou
        gt_count[gt_ids] += 1
        tracker_count[0, tracker_ids] += 1
    alignment = potential / (gt_count + tracker_count - potential)
    matches = np.zeros((len(alphas), *potential.shape))
    thresholds = (alphas - eps)[:, np.newaxis]
    for gt_ids, tracker_ids, similarity in zip(data["gt_ids"], data["tracker_ids"], data["similarity_scores"]):
        if len(gt_ids) == 0:
            res["HOTA_FP"] += len(tracker_ids)
            continue
        if len(tracker_ids) == 0:
            res["HOTA_FN"] += len(gt_ids)
            continue
        rows, cols = linear_sum_assignment(-(alignment[gt_ids[:, np.newaxis], tracker_ids[np.newaxis, :]] * similarity))
        sims = similarity[rows, cols]
        matched = sims[np.newaxis, :] >= thresholds  # [alpha, pair]
        n = matched.sum(axis=1)
        res["HOTA_TP"] += n
        res["HOTA_FN"] += len(gt_ids) - n
        res["HOTA_FP"] += len(tracker_ids) - n
        # TrackEval adds sum(matched similarities) where n > 0; adding the zeros of the others changes nothing
        res["LocA"] += np.cumsum(np.where(matched, sims, 0.0), axis=1)[:, -1]
        a, k = np.nonzero(matched)
        matches[a, gt_ids[rows[k]], tracker_ids[cols[k]]] += 1
    for a in range(len(alphas)):
        count = matches[a]
        ass_a = count / np.maximum(1, gt_count + tracker_count - count)
        res["AssA"][a] = np.sum(count * ass_a) / np.maximum(1, res["HOTA_TP"][a])
        ass_re = count / np.maximum(1, gt_count)
        res["AssRe"][a] = np.sum(count * ass_re) / np.maximum(1, res["HOTA_TP"][a])
        ass_pr = count / np.maximum(1, tracker_count)
        res["AssPr"][a] = np.sum(count * ass_pr) / np.maximum(1, res["HOTA_TP"][a])
    res["LocA"] = np.maximum(1e-10, res["LocA"]) / np.maximum(1e-10, res["HOTA_TP"])
    return metric._compute_final_fields(res)


def hota(pred_tracks: pd.DataFrame | None, truth_tracks: pd.DataFrame | None,
         frames: list[tuple[str, list[_Frame]]] | None = None, **prepare) -> dict:
    """HOTA, DetA, AssA, LocA (means over the 19 localisation thresholds alpha = 0.05 … 0.95) and
    their curves over alpha, computed by TrackEval's ``HOTA`` metric.

    Similarity is the rotated IoU. Each sequence is evaluated by ``HOTA().eval_sequence`` on a
    data dict built here, and the sequences combined by ``HOTA().combine_sequences``. Keyword
    arguments go to :func:`prepare_tracks`; ``frames``, when given, is :func:`tracking_frames` of
    the tables (prepared likewise), which are then not read.
    """
    import trackeval
    from trackeval.metrics import HOTA

    if frames is None:
        frames = tracking_frames(pred_tracks, truth_tracks, **prepare)
    metric = HOTA()
    per_seq = {seq: hota_sequence(metric, d) for seq, d in hota_data(None, None, frames).items()}
    if not per_seq:
        raise ValueError("no truth and no predictions to score")
    res = metric.combine_sequences(per_seq)
    return {
        "hota": float(np.mean(res["HOTA"])), "deta": float(np.mean(res["DetA"])), "assa": float(np.mean(res["AssA"])),
        "loca": float(np.mean(res["LocA"])), "hota_0": float(res["HOTA(0)"]),
        "alpha": [float(a) for a in metric.array_labels],
        "HOTA_alpha": [float(v) for v in res["HOTA"]], "DetA_alpha": [float(v) for v in res["DetA"]],
        "AssA_alpha": [float(v) for v in res["AssA"]], "LocA_alpha": [float(v) for v in res["LocA"]],
        "library": f"trackeval {getattr(trackeval, '__version__', '1.3.0')}",
        "per_sequence": {s: float(np.mean(r["HOTA"])) for s, r in per_seq.items()},
    }
