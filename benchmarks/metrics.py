"""Scoring metrics on a synthetic 1000-frame test set, each against a baseline in the same run.

(a) Rotated IoU + greedy matching: 1000 frames of the small grid (38.4 m square), about 30 truth
    and 100 predicted boxes per frame (noisy detections of the truth plus false positives,
    seeded). ``match`` (one compiled pass over all frames) against a plain shapely loop doing
    the same: polygons per frame, IoU of every (prediction, truth) pair by
    ``intersection().area``, greedy matching in Python. The loop is timed on a subset of frames
    and scaled to 1000 (printed as such); shapely 2's vectorised array functions on the same
    subset are shown beside it. Target (issue): >= 50x the loop.
(b) Segmentation AUC: 1000 frames of 192 x 192 cells (labels mostly free, some static, few
    dynamic; float32 scores), streamed frame by frame into ``StreamingAUC(bins=10000)``, against
    ``sklearn.metrics.roc_auc_score`` on all the scored cells at once. Target: the same value to 1e-3.
(c) ``average_precision`` + ``box_rmse`` (best-F1 operating point) on the set of (a).
    Target: well under 10 s.
(d) nuScenes-style distance AP (0.5, 1, 2, 4 m and their mean) and the true-positive errors
    ATE/ASE/AOE at 2 m (``distance_scores``) on the set of (a), against the nuScenes devkit's own
    ``accumulate`` + ``calc_ap`` + ``calc_tp`` on the same boxes (its class ``barrier``, headings
    modulo pi; the devkit's box objects are built beforehand and timed apart). Targets: equal to
    1e-6, >= 50x faster. Skipped (with a note) where the devkit is not installed.

One core: the process is pinned to its first CPU while it measures (every path here is serial).
"""

from __future__ import annotations

import time

import numpy as np
import pandas as pd
import shapely
from shapely import affinity

from benchmarks._util import on_one_core
from dogma_bench.metrics import StreamingAUC, average_precision, box_rmse, match, rotated_iou, segmentation_auc
from dogma_bench.metrics.distance_ap import distance_scores

FRAMES = 1000
HALF_EXTENT = 19.2  # the small grid: 192 cells of 0.2 m
GRID = 192
BINS = 10_000
BOX = ["x", "y", "width", "length", "yaw"]
SIZES = np.array([[0.6, 0.6], [0.7, 1.8], [1.9, 4.5]])  # pedestrian, cyclist, car (width, length)


def synthetic_detections(frames: int = FRAMES, seed: int = 0) -> tuple[pd.DataFrame, pd.DataFrame]:
    """About 30 truth boxes per frame and about 100 predictions: ~85 % of the truth found (a few
    twice), with position/size/heading noise and high scores, plus false positives, low scores."""
    rng = np.random.default_rng(seed)
    truth, pred = [], []
    for f in range(frames):
        n = int(rng.integers(25, 36))
        kind = rng.choice(3, n, p=[0.6, 0.2, 0.2])
        wl = SIZES[kind] * rng.uniform(0.85, 1.15, (n, 2))
        t = np.column_stack([rng.uniform(-HALF_EXTENT, HALF_EXTENT, (n, 2)), wl, rng.uniform(-np.pi, np.pi, n)])
        truth.append((f, t))
        found = t[rng.random(n) < 0.85]
        found = np.vstack([found, found[rng.random(len(found)) < 0.1]])  # duplicates
        scale = 0.04 * (found[:, 2:3] + found[:, 3:4])  # position noise grows with the object
        noise = np.column_stack([scale * rng.normal(0, 1, (len(found), 2)),
                                 found[:, 2:4] * rng.normal(0, 0.06, (len(found), 2)),
                                 rng.normal(0, 0.08, len(found))])
        noisy = found + noise
        noisy[:, 2:4] = np.abs(noisy[:, 2:4])
        m = int(rng.integers(90, 111)) - len(noisy)
        fk = rng.choice(3, m)
        fp = np.column_stack([rng.uniform(-HALF_EXTENT, HALF_EXTENT, (m, 2)),
                              SIZES[fk] * rng.uniform(0.7, 1.3, (m, 2)), rng.uniform(-np.pi, np.pi, m)])
        scores = np.concatenate([rng.beta(5, 2, len(noisy)), rng.beta(1.5, 5, m)])
        pred.append((f, np.vstack([noisy, fp]), scores))
    def seq(f):  # ten sequences of 100 frames
        return f"seq{f // 100:02d}"

    truth_df = pd.DataFrame(np.vstack([t for _, t in truth]), columns=BOX)
    truth_df.insert(0, "frame", np.concatenate([np.full(len(t), f % 100) for f, t in truth]))
    truth_df.insert(0, "sequence", np.concatenate([[seq(f)] * len(t) for f, t in truth]))
    pred_df = pd.DataFrame(np.vstack([b for _, b, _ in pred]), columns=BOX)
    pred_df.insert(0, "frame", np.concatenate([np.full(len(b), f % 100) for f, b, _ in pred]))
    pred_df.insert(0, "sequence", np.concatenate([[seq(f)] * len(b) for f, b, _ in pred]))
    pred_df["score"] = np.concatenate([s for _, _, s in pred])
    return pred_df, truth_df


def _polygon(x, y, width, length, yaw):
    rect = shapely.box(-length / 2, -width / 2, length / 2, width / 2)
    return affinity.translate(affinity.rotate(rect, yaw, origin=(0, 0), use_radians=True), x, y)


def shapely_loop_match(pred: pd.DataFrame, truth: pd.DataFrame, threshold: float = 0.5) -> dict:
    """The baseline: per frame, shapely polygons, every pair's IoU, greedy matching in Python.
    Returns {prediction row label: truth row label} for the matched predictions."""
    out = {}
    truth_groups = {key: g for key, g in truth.groupby(["sequence", "frame"], sort=False)}
    for key, p in pred.groupby(["sequence", "frame"], sort=False):
        t = truth_groups.get(key)
        if t is None:
            continue
        pp = [_polygon(*row) for row in p[BOX].itertuples(index=False)]
        tp = [_polygon(*row) for row in t[BOX].itertuples(index=False)]
        iou = [[0.0] * len(tp) for _ in pp]
        for i, a in enumerate(pp):
            for j, b in enumerate(tp):
                inter = a.intersection(b).area
                iou[i][j] = inter / (a.area + b.area - inter)
        used = set()
        order = sorted(range(len(pp)), key=lambda i: -p["score"].iloc[i])
        for i in order:
            best, best_iou = -1, -1.0
            for j in range(len(tp)):
                if j not in used and iou[i][j] >= threshold and iou[i][j] > best_iou:
                    best, best_iou = j, iou[i][j]
            if best >= 0:
                used.add(best)
                out[p.index[i]] = t.index[best]
    return out


def shapely_vectorised_iou(pred: pd.DataFrame, truth: pd.DataFrame) -> None:
    """IoU matrices per frame with shapely 2's array functions (no matching): a stronger baseline."""
    truth_groups = {key: g for key, g in truth.groupby(["sequence", "frame"], sort=False)}
    for key, p in pred.groupby(["sequence", "frame"], sort=False):
        t = truth_groups[key]
        pp = np.array([_polygon(*row) for row in p[BOX].itertuples(index=False)])
        tp = np.array([_polygon(*row) for row in t[BOX].itertuples(index=False)])
        inter = shapely.area(shapely.intersection(pp[:, None], tp[None, :]))
        _ = inter / (shapely.area(pp)[:, None] + shapely.area(tp)[None, :] - inter)


def synthetic_segmentation(frames: int, seed: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """``[frames, 192, 192]`` float32 scores and uint8 labels: 85 % free, 12 % static, 3 % dynamic."""
    rng = np.random.default_rng(seed)
    shape = (frames, GRID, GRID)
    labels = rng.choice(np.array([0, 1, 2], dtype=np.uint8), size=shape, p=[0.85, 0.12, 0.03])
    scores = rng.random(shape, dtype=np.float32)
    dyn, sta = labels == 2, labels == 1
    scores[dyn] = rng.beta(5, 2, int(dyn.sum())).astype(np.float32)
    scores[sta] = rng.beta(1.5, 5, int(sta.sum())).astype(np.float32)
    return scores, labels


def run(quick: bool = False) -> dict:
    """One core: the process is pinned to its first CPU while it measures."""
    return on_one_core(_measure, quick)


def _best_of(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def _measure(quick: bool) -> dict:
    from sklearn.metrics import roc_auc_score

    repeats = 3 if quick else 7
    pred, truth = synthetic_detections(FRAMES)
    match(pred.iloc[:50], truth.iloc[:50])  # compile (numba caches to disk) and warm up
    rotated_iou(pred[BOX].to_numpy()[:5], truth[BOX].to_numpy()[:5])

    # (a) rotated IoU + matching
    match_s = _best_of(lambda: match(pred, truth), repeats)
    groups_p = {k: g[BOX].to_numpy() for k, g in pred.groupby(["sequence", "frame"], sort=False)}
    groups_t = {k: g[BOX].to_numpy() for k, g in truth.groupby(["sequence", "frame"], sort=False)}
    iou_only_s = _best_of(lambda: [rotated_iou(groups_p[k], groups_t[k]) for k in groups_p], repeats)
    subset_frames = 10 if quick else 40
    keys = list(groups_p)[:subset_frames]
    key_index = pd.MultiIndex.from_tuples(keys)
    p_sub = pred[pd.MultiIndex.from_frame(pred[["sequence", "frame"]]).isin(key_index)]
    t_sub = truth[pd.MultiIndex.from_frame(truth[["sequence", "frame"]]).isin(key_index)]
    t0 = time.perf_counter()
    ref = shapely_loop_match(p_sub, t_sub)
    loop_s = (time.perf_counter() - t0) * FRAMES / subset_frames
    t0 = time.perf_counter()
    shapely_vectorised_iou(p_sub, t_sub)
    vec_s = (time.perf_counter() - t0) * FRAMES / subset_frames
    ours = match(p_sub, t_sub)
    ours_pairs = dict(zip(ours.index[ours["matched"]], ours.loc[ours["matched"], "truth_index"]))
    agree = ours_pairs == ref
    matched = match(pred, truth)

    # (b) streaming AUC
    seg_frames = 200 if quick else FRAMES
    scores, labels = synthetic_segmentation(seg_frames)
    stream = StreamingAUC(bins=BINS)
    t0 = time.perf_counter()
    for frame_scores, frame_labels in zip(scores, labels):
        stream.update(frame_scores, frame_labels)
    streamed = stream.compute()
    stream_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    sel = labels > 0
    sk = float(roc_auc_score(labels[sel] == 2, scores[sel]))
    sklearn_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    exact = segmentation_auc(scores, labels)
    exact_s = time.perf_counter() - t0
    scored_cells = int(sel.sum())

    # (c) AP + box errors
    t0 = time.perf_counter()
    ap = average_precision(pred, truth)
    errors = box_rmse(pred, truth)
    ap_rmse_s = time.perf_counter() - t0

    # (d) distance AP + true-positive errors, ours and the devkit's
    distance_scores(pred.iloc[:200], truth.iloc[:60])  # compile the matcher
    distance_s = _best_of(lambda: distance_scores(pred, truth), repeats)
    ours_nd = distance_scores(pred, truth)
    devkit = _devkit(pred, truth, ours_nd, 100 if quick else FRAMES)

    n_pairs = sum(len(groups_p[k]) * len(groups_t[k]) for k in groups_p)
    result = {
        "frames": FRAMES,
        "truth_boxes": len(truth),
        "predicted_boxes": len(pred),
        "pairs": int(n_pairs),
        "match_s": round(match_s, 4),
        "rotated_iou_per_frame_calls_s": round(iou_only_s, 4),
        "shapely_loop_s_scaled": round(loop_s, 2),
        "shapely_loop_measured_frames": subset_frames,
        "shapely_vectorised_iou_s_scaled": round(vec_s, 2),
        "speedup_vs_shapely_loop": round(loop_s / match_s, 1),
        "speedup_vs_shapely_vectorised_iou_only": round(vec_s / match_s, 1),
        "matches_agree_with_shapely_loop": bool(agree),
        "matched_predictions": int(matched["matched"].sum()),
        "auc_frames": seg_frames,
        "auc_cells": int(labels.size),
        "auc_scored_cells": scored_cells,
        "auc_streaming": streamed,
        "auc_sklearn": sk,
        "auc_exact": exact,
        "auc_abs_diff": abs(streamed - sk),
        "auc_exact_abs_diff": abs(exact - sk),
        "auc_streaming_s": round(stream_s, 3),
        "auc_sklearn_s": round(sklearn_s, 3),
        "auc_exact_s": round(exact_s, 3),
        "auc_bins": BINS,
        "auc_streaming_bytes": stream.nbytes,
        "auc_sklearn_input_bytes": int(scored_cells * (scores.itemsize + 1)),
        "ap": round(ap, 6),
        "box_rmse": {k: (round(v, 6) if isinstance(v, float) else v) for k, v in errors.items()},
        "ap_plus_box_rmse_s": round(ap_rmse_s, 3),
        "distance_scores_s": round(distance_s, 4),
        "distance_scores": {k: v for k, v in ours_nd.items() if k not in ("distances",)},
        "devkit": devkit,
        "target": ">= 50x the shapely loop; streaming AUC = sklearn to 1e-3; AP + box_rmse well under 10 s; "
                  "distance AP / TP errors = devkit to 1e-6 and >= 50x faster",
    }
    print(f"(a) rotated IoU + greedy matching, {FRAMES} frames, {len(truth)} truth / {len(pred)} predicted boxes "
          f"({n_pairs / 1e6:.2f} M pairs), one core")
    print(f"  match (all frames, one compiled pass):   {1e3 * match_s:9.1f} ms (median of {repeats})")
    print(f"  rotated_iou, one call per frame:         {1e3 * iou_only_s:9.1f} ms (IoU matrices only)")
    print(f"  shapely loop (IoU per pair + greedy):    {loop_s:9.2f} s  "
          f"(measured on {subset_frames} frames, x{FRAMES // subset_frames})")
    print(f"  shapely 2 vectorised IoU (no matching):  {vec_s:9.2f} s  (same subset, scaled)")
    print(f"  speed-up vs the loop: {loop_s / match_s:.0f}x (target >= 50x); vs vectorised shapely IoU: "
          f"{vec_s / match_s:.0f}x; matches agree with the loop: {agree}")
    print(f"(b) segmentation AUC, {seg_frames} frames of {GRID}x{GRID} cells ({scored_cells} scored of {labels.size})")
    print(f"  StreamingAUC({BINS} bins), per frame:    {stream_s:7.3f} s, AUC {streamed:.6f}, "
          f"memory {stream.nbytes / 1024:.0f} KiB of counts")
    print(f"  sklearn roc_auc_score (all at once):     {sklearn_s:7.3f} s, AUC {sk:.6f}, "
          f"input {result['auc_sklearn_input_bytes'] / 2**20:.0f} MiB held")
    print(f"  segmentation_auc exact (all at once):    {exact_s:7.3f} s, AUC {exact:.6f}")
    print(f"  |streaming - sklearn| = {abs(streamed - sk):.2e} (target <= 1e-3); "
          f"|exact - sklearn| = {abs(exact - sk):.1e}")
    print(f"(c) average_precision + box_rmse on the set of (a): {ap_rmse_s:.3f} s (target well under 10 s)")
    print(f"  AP {ap:.4f}; RMSE width {errors['width']:.3f} m, length {errors['length']:.3f} m, position "
          f"{errors['position']:.3f} m, orientation {errors['orientation_deg']:.2f} deg over {errors['n']} pairs "
          f"at score >= {errors['score_threshold']:.3f}")
    print(f"(d) distance AP (0.5/1/2/4 m) + ATE/ASE/AOE at 2 m on the set of (a): {1e3 * distance_s:.1f} ms "
          f"(median of {repeats}); mAP {ours_nd['map']:.4f}, ATE {ours_nd['ate']:.3f} m, ASE {ours_nd['ase']:.3f}, "
          f"AOE {ours_nd['aoe']:.4f} rad")
    if devkit.get("available"):
        print(f"  nuScenes devkit {devkit['version']} accumulate + calc_ap + calc_tp on {devkit['frames']} frames: "
              f"{devkit['devkit_s']:.2f} s{' (scaled x' + str(FRAMES // devkit['frames']) + ')' if devkit['frames'] < FRAMES else ''}"
              f" (+ {devkit['devkit_boxes_s']:.1f} s to build its box objects); "
              f"ours {devkit['speedup']:.0f}x faster; max |ours - devkit| = {devkit['max_abs_diff']:.1e} (target <= 1e-6)")
    else:
        print(f"  nuScenes devkit: {devkit['note']}")
    return result


def _devkit(pred: pd.DataFrame, truth: pd.DataFrame, ours: dict, frames: int) -> dict:
    """The devkit on the first ``frames`` frames of the set (its time scaled to all of them), and
    the largest difference from ours on those frames."""
    from benchmarks import nuscenes_devkit

    if not nuscenes_devkit.available():
        return {"available": False, "note": "not installed (bash setup.sh --install-only installs it)"}
    from importlib.metadata import version

    if frames < FRAMES:
        keep_p = (pred["sequence"].str[3:].astype(int) * 100 + pred["frame"]) < frames
        keep_t = (truth["sequence"].str[3:].astype(int) * 100 + truth["frame"]) < frames
        pred, truth = pred[keep_p], truth[keep_t]
        ours = distance_scores(pred, truth)
    t0 = time.perf_counter()
    pb, tb = nuscenes_devkit.eval_boxes(pred, True), nuscenes_devkit.eval_boxes(truth, False)
    boxes_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    ref = nuscenes_devkit.devkit_scores(pb, tb)
    devkit_s = (time.perf_counter() - t0) * FRAMES / frames
    diffs = [abs(ours["ap"][k] - v) for k, v in ref["ap"].items()] + [abs(ours[k] - ref[k]) for k in ("ate", "ase", "aoe")]
    ours_s = _best_of(lambda: distance_scores(pred, truth), 3) * FRAMES / frames
    return {"available": True, "version": version("nuscenes-devkit"), "frames": frames,
            "devkit_s": round(devkit_s, 2), "devkit_boxes_s": round(boxes_s * FRAMES / frames, 2),
            "ours_s": round(ours_s, 4), "speedup": round(devkit_s / ours_s, 1), "max_abs_diff": float(max(diffs)),
            "devkit_scores": ref}
