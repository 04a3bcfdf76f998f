"""Leaderboard entries: recomputed from the predictions (never from reported numbers).

``leaderboard/entries/<slug>.json`` holds one entry; ``leaderboard/README.md`` (here) and the static
site ``leaderboard/site/`` (:mod:`dogma_bench.leaderboard.site`) are generated from all of them. An entry is accepted only for the benchmark
data set (its published fingerprint) and its test split, and only once per model and team and per prediction content.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import re
from pathlib import Path

import numpy as np

from dogma_bench.atomic import write_text_atomic
from dogma_bench.errors import DogmaBenchError
from dogma_bench.numbers import format_number
from dogma_bench.evaluate.predictions import read_predictions
from dogma_bench.evaluate.run import resolve_against, score_prediction_set
from dogma_bench.store.read import open_store

__all__ = ["BENCHMARK_SMALL_FINGERPRINT", "LeaderboardError", "add_entry", "load_entries", "render_markdown", "predictions_digest"]

# benchmark-small (datasets/benchmark-small.toml, seed 0), as published in the README
BENCHMARK_SMALL_FINGERPRINT = "1f146c66026255ae59223438ea443a3dc1f56281aeb6ffe18fcfdd2573bbbead"
SPLIT = "test"


class LeaderboardError(DogmaBenchError):
    """A submission the leaderboard refuses."""


def predictions_digest(pred) -> str:
    """sha256 of a prediction set's content (boxes and every dynamic array), not its meta."""
    h = hashlib.sha256()
    cols = ["sequence", "frame", "x", "y", "width", "length", "yaw", "score"]
    h.update(pred.boxes[cols].sort_values(cols[:2], kind="stable").to_csv(index=False).encode())
    for seq in pred.sequences:
        arr = pred.group["dynamic"][seq]
        for t in range(0, arr.shape[0], 25):
            h.update(np.ascontiguousarray(arr[t : t + 25]).tobytes())
    return h.hexdigest()


def _slug(text: str) -> str:
    return re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-")[:60] or "entry"


def _thin(xs: list, ys: list, n: int = 200) -> dict:
    if len(xs) <= n:
        return {"x": [round(float(v), 5) for v in xs], "y": [round(float(v), 5) for v in ys]}
    idx = np.unique(np.linspace(0, len(xs) - 1, n).round().astype(int))
    return {"x": [round(float(xs[i]), 5) for i in idx], "y": [round(float(ys[i]), 5) for i in idx]}


def load_entries(board: str | Path) -> list[dict]:
    folder = Path(board) / "entries"
    if not folder.is_dir():
        return []
    entries = []
    for f in sorted(folder.glob("*.json")):
        try:
            entries.append(json.loads(f.read_text()))
        except json.JSONDecodeError as err:
            raise LeaderboardError(f"leaderboard entry {f} is not valid JSON ({err}); fix or remove it") from None
    return entries


def _sort_key(e: dict):
    return (-e["metrics"]["ap"], -e["metrics"]["auc"], e["model"])


def render_markdown(entries: list[dict]) -> str:
    """The leaderboard table (best AP first), deterministic for the same entries."""
    lines = [
        "# dogma-bench leaderboard",
        "",
        f"Data set: benchmark-small (`{BENCHMARK_SMALL_FINGERPRINT}`), test split. Every number is recomputed from the",
        "submitted predictions by `dogma-bench leaderboard add`. Baselines shipped with the toolkit are marked *(baseline)*.",
        "",
        "| # | Model | Team | Date | AP | AUC | Width [m] | Length [m] | Position [m] | Orientation [deg] | Occluded recall | HOTA | IDF1 | MOTA | ms/frame | Hardware | Scored against |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for i, e in enumerate(sorted(entries, key=_sort_key), start=1):
        m, r = e["metrics"], e["metrics"]["rmse"]
        name = e["model"].replace("|", "/") + (" *(baseline)*" if e.get("baseline") else "")
        lines.append(
            f"| {i} | {name} | {e['team'].replace('|', '/')} | {e['date']} | {format_number(m['ap'], 4)} | {format_number(m['auc'], 4)} | "
            f"{format_number(r['width'], 3)} | {format_number(r['length'], 3)} | {format_number(r['position'], 3)} | {format_number(r['orientation_deg'], 1)} | "
            f"{format_number(m.get('occluded_recall'), 3)} | {format_number(_track(e, 'hota'), 3)} | {format_number(_track(e, 'idf1'), 3)} | "
            f"{format_number(_track(e, 'mota'), 3)} | {format_number(e['ms_per_frame'], 1)} | {e['hardware'].replace('|', '/')} | {e['against']} |"
        )
    return "\n".join(lines) + "\n"


def _tracking_summary(tracking: dict | None) -> dict | None:
    """The tracking figures an entry keeps (dogma_bench.tracking): HOTA and its parts, CLEAR-MOT, IDF1."""
    if not tracking:
        return None
    mot, hota = tracking["clear_mot"], tracking["hota"]
    keep = {"hota": hota.get("hota"), "deta": hota.get("deta"), "assa": hota.get("assa"), "mota": mot.get("mota"),
            "motp": mot.get("motp"), "idf1": mot.get("idf1"), "id_switches": mot.get("id_switches"),
            "fragmentations": mot.get("fragmentations")}
    if tracking.get("occlusion"):
        keep["occlusion_survival"] = tracking["occlusion"].get("survival")
    return keep


def _track(e: dict, key: str):
    return (e["metrics"].get("tracking") or {}).get(key)


def add_entry(predictions: str | Path, data: str | Path, board: str | Path = "leaderboard", baseline: bool = False,
              date: str | None = None, required_fingerprint: str = BENCHMARK_SMALL_FINGERPRINT,
              dry_run: bool = False) -> dict:
    """Score ``predictions`` on the benchmark's test split, add the entry and regenerate the table.

    The site is built from the entries by :func:`dogma_bench.leaderboard.board.submit`, which calls this.
    ``dry_run`` makes every check and computes the entry on any data set, writing nothing: the data
    set's fingerprint is then reported in the entry's ``data_fingerprint`` rather than enforced.
    """
    store = open_store(data)
    if store.fingerprint != required_fingerprint and not dry_run:
        raise LeaderboardError(
            f"the data set {str(data)!r} is not the benchmark (fingerprint {str(store.fingerprint)[:12]}…, "
            f"expected {required_fingerprint[:12]}…): build it with `dogma-bench build benchmark-small --out "
            "benchmark-small.zarr` and predict on it (`leaderboard add --dry-run` checks a submission on any data set)"
        )
    pred = read_predictions(predictions)
    if pred.meta["split"] != SPLIT:
        raise LeaderboardError(f"leaderboard entries are scored on the {SPLIT} split; these predictions are for {pred.meta['split']!r}")
    digest = predictions_digest(pred)
    entries = load_entries(board)
    for e in entries:
        if e["model"] == pred.meta["model"] and e["team"] == pred.meta["team"]:
            raise LeaderboardError(f"the leaderboard already has {e['model']!r} by {e['team']!r}; give a new model name")
        if e.get("predictions_sha256") == digest:
            raise LeaderboardError(f"these predictions are already on the leaderboard as {e['model']!r}")
    against = resolve_against(store, SPLIT, "auto")
    result = score_prediction_set(pred, store, SPLIT, against)
    det, seg = result["detection"], result["segmentation"]
    entry = {
        **{k: pred.meta[k] for k in ("model", "team", "code", "checkpoint_sha256", "hardware", "ms_per_frame")},
        "date": date or _dt.date.today().isoformat(),
        "data_fingerprint": store.fingerprint,
        "split": SPLIT,
        "against": against,
        "baseline": bool(baseline),
        "predictions_sha256": digest,
        "metrics": {
            "ap": det["ap"], "auc": seg["auc"], "rmse": det["rmse"], "occluded_recall": det.get("occluded_recall"),
            "by_class": det.get("by_class"), "by_range": det.get("by_range"), "by_visibility": det.get("by_visibility"),
            "tracks": det.get("tracks"), "truth_boxes": det["truth_boxes"], "predicted_boxes": det["predicted_boxes"],
            "tracking": _tracking_summary(result.get("tracking")),
        },
        "curves": {
            "pr": _thin(det["pr_curve"]["recall"], det["pr_curve"]["precision"]),
            "roc": _thin(seg["roc_curve"]["fpr"], seg["roc_curve"]["tpr"]),
        },
    }
    if dry_run:
        return entry
    folder = Path(board) / "entries"
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{_slug(entry['team'])}--{_slug(entry['model'])}.json"
    write_text_atomic(path, json.dumps(entry, indent=2, sort_keys=True) + "\n")
    write_text_atomic(Path(board) / "README.md", render_markdown(load_entries(board)))
    return entry
