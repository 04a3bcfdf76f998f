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
from dogma_bench.evaluate.columns import MARKDOWN, columns_for
from dogma_bench.evaluate.predictions import read_predictions
from dogma_bench.evaluate.run import resolve_against, score_prediction_set
from dogma_bench.store.read import open_store
from dogma_bench.protocol import PROTOCOL, PROTOCOL_VERSION, is_current_protocol
from dogma_bench.store.versions import current_version, find_version, version_label
from dogma_bench.untrusted_text import markdown_cell

__all__ = ["BENCHMARK_SMALL_FINGERPRINT", "LeaderboardError", "is_current", "is_current_protocol_entry", "add_entry", "rescore_entries", "load_entries",
           "render_markdown", "predictions_digest"]

# benchmark-small (datasets/benchmark-small.toml, seed 0): its current version, as published in the
# README; entries scored on an older version stay, marked as such (dogma_bench.store.versions)
BENCHMARK_SMALL = current_version("benchmark-small")
BENCHMARK_SMALL_FINGERPRINT = BENCHMARK_SMALL.fingerprint
SPLIT = "test"


class LeaderboardError(DogmaBenchError):
    """A submission the leaderboard refuses."""


def predictions_digest(pred) -> str:
    """sha256 of a prediction set's content (boxes and every dynamic array), not its meta."""
    h = hashlib.sha256()
    cols = ["sequence", "frame", "x", "y", "width", "length", "yaw", "score"]
    h.update(pred.boxes[cols].sort_values(cols[:2], kind="stable").to_csv(index=False).encode())
    for seq in pred.sequences:
        arr = pred.array(f"dynamic/{seq}")
        for t in range(0, arr.shape[0], 25):
            h.update(np.ascontiguousarray(pred.read(f"dynamic/{seq}", slice(t, t + 25))).tobytes())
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


def _fingerprints(required: str | tuple[str, ...]) -> tuple[str, ...]:
    return (required,) if isinstance(required, str) else tuple(required)


def _named(fingerprints: tuple[str, ...]) -> str:
    return " or ".join(f"{f[:12]}…" for f in fingerprints)


def is_current(entry: dict) -> bool:
    """Whether an entry was scored on the current version of the benchmark data set."""
    return entry.get("data_fingerprint") in BENCHMARK_SMALL.fingerprints


def _fingerprints_of(entries: list[dict]) -> list[str]:
    """The current version's builds the entries were scored on (the first published one if none)."""
    used = [f for f in BENCHMARK_SMALL.fingerprints if any(e.get("data_fingerprint") == f for e in entries)]
    return used or [BENCHMARK_SMALL_FINGERPRINT]


def is_current_protocol_entry(entry: dict) -> bool:
    """Whether an entry was scored under the current scoring protocol (:mod:`dogma_bench.protocol`)."""
    return is_current_protocol(entry.get("protocol_version"))


def _comparable(entry: dict) -> bool:
    """Ranked together: the current data set version, scored under the current protocol."""
    return is_current(entry) and is_current_protocol_entry(entry)


def _older_mark(entry: dict) -> str:
    """What makes an entry not comparable: ``*(benchmark-small v1)*``, ``*(protocol 0)*``."""
    marks = [] if is_current(entry) else [version_label(entry.get("data_fingerprint"))]
    if not is_current_protocol_entry(entry):
        version = entry.get("protocol_version")
        marks.append(f"protocol {markdown_cell(version)}" if version is not None else "protocol unknown")
    return f" *({', '.join(marks)})*"


def _markdown_cell(column, entry: dict) -> str:
    """One cell of the board: free text escaped for Markdown, numbers with their interval."""
    value, interval = column.of_entry(entry)
    if column.key == "model":
        return markdown_cell(value) + (" *(baseline)*" if entry.get("baseline") else "")
    if column.is_text:
        return markdown_cell(value) if value not in (None, "") else "–"
    return column.format(value, interval)


def render_markdown(entries: list[dict]) -> str:
    """The leaderboard table (best AP first), deterministic for the same entries. Entries scored on
    an older version of the data set, or under an older scoring protocol, are never ranked with
    the others: they follow in their own table, each marked with what is older."""
    columns = columns_for(MARKDOWN)
    against = sorted({str(e.get("against")) for e in entries if _comparable(e)}) or ["truth"]
    head = ("| # | " + " | ".join(c.title for c in columns) + " |", "|---" * (len(columns) + 1) + "|")
    lines = [
        "# dogma-bench leaderboard",
        "",
        f"Data set: {BENCHMARK_SMALL.label} (`{'` or `'.join(_fingerprints_of(entries))}`), test split; scoring protocol "
        f"{PROTOCOL_VERSION} (`docs/scoring-protocol.md`). Every number is recomputed from the",
        "submitted predictions by `dogma-bench leaderboard add`. Baselines shipped with the toolkit are marked *(baseline)*.",
        "",
        f"Ranked by AP against the {' / '.join(against)} "
        "(the simulator's ground truth: the headline); the *paper protocol* columns score the same predictions",
        f"against the automatic labels, as the paper did. In brackets: {100 * PROTOCOL.bootstrap_level:.0f} % bootstrap "
        "intervals over the test sequences",
        f"({PROTOCOL.bootstrap_resamples} seeded resamples; `docs/scoring-protocol.md`).",
        "",
        *head,
    ]

    def row(i, e, mark=""):
        cells = [_markdown_cell(c, e) + (mark if c.key == "model" else "") for c in columns]
        return f"| {i} | " + " | ".join(cells) + " |"

    current = [e for e in entries if _comparable(e)]
    older = [e for e in entries if not _comparable(e)]
    lines += [row(i, e) for i, e in enumerate(sorted(current, key=_sort_key), start=1)]
    if older:
        lines += ["", "Scored on an older version of the data set, on another data set, or under an older scoring protocol",
                  f"(not comparable with the table above; `dogma-bench leaderboard rescore` on {BENCHMARK_SMALL.label} "
                  "ranks them):", "", *head]
        older.sort(key=lambda e: (-(getattr(find_version(e.get("data_fingerprint")), "version", 0)), *_sort_key(e)))
        lines += [row("-", e, _older_mark(e)) for e in older]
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


def _scored(result: dict) -> dict:
    """The parts of an entry that come from scoring: what it was scored against, metrics, curves."""
    det, seg = result["detection"], result["segmentation"]
    keep = ("ap", "ap_interval", "ap_iou_0.3", "ap_iou_0.3_interval", "rmse", "occluded_recall", "by_class", "by_range",
            "by_visibility", "tracks", "truth_boxes", "predicted_boxes", "distance")
    boot_det, boot_seg = det.get("bootstrap") or {}, seg.get("bootstrap") or {}
    return {
        "against": result["against"],
        "protocol_version": result["protocol_version"],
        "metrics": {
            **{k: det.get(k) for k in keep}, "auc": seg["auc"], "auc_interval": seg.get("auc_interval"),
            "tracking": _tracking_summary(result.get("tracking")),
            "paper_protocol": result.get("paper_protocol"),
            # the replicates on the fixed resamples: the compare page's paired bootstrap
            "bootstrap": ({**{k: v for k, v in boot_det.items() if k != "ap_replicates"},
                           "ap": boot_det.get("ap_replicates"), "auc": boot_seg.get("auc_replicates")}
                          if boot_det else None),
        },
        "curves": {
            "pr": _thin(det["pr_curve"]["recall"], det["pr_curve"]["precision"]),
            "roc": _thin(seg["roc_curve"]["fpr"], seg["roc_curve"]["tpr"]),
        },
    }


def _write_board(board: str | Path) -> None:
    """``board/README.md`` from every entry (the site: :mod:`dogma_bench.leaderboard.board`)."""
    write_text_atomic(Path(board) / "README.md", render_markdown(load_entries(board)))


def rescore_entries(predictions: list[str | Path], data: str | Path, board: str | Path = "leaderboard",
                    required_fingerprint: str | tuple[str, ...] = BENCHMARK_SMALL.fingerprints) -> list[dict]:
    """Recompute the scores of entries already on the board from their prediction sets (found by
    content digest), keeping everything else (model, team, date, timing); regenerate the table
    (:func:`dogma_bench.leaderboard.board.rescore` also rebuilds the site).

    For a change of the scoring harness: the entries' numbers come from the harness of this toolkit.
    """
    store = open_store(data)
    required = _fingerprints(required_fingerprint)
    if store.fingerprint not in required:
        raise LeaderboardError(f"the data set {str(data)!r} is not the benchmark (fingerprint {str(store.fingerprint)[:12]}…, "
                               f"expected {_named(required)})")
    folder = Path(board) / "entries"
    files = {json.loads(f.read_text()).get("predictions_sha256"): f for f in sorted(folder.glob("*.json"))} if folder.is_dir() else {}
    updated = []
    for path in predictions:
        pred = read_predictions(path)
        digest = predictions_digest(pred)
        if digest not in files:
            raise LeaderboardError(f"{str(path)!r} is not the prediction set of any entry on {board}/ (content sha256 "
                                   f"{digest[:12]}…); add it with `dogma-bench leaderboard add`")
        entry = json.loads(files[digest].read_text())
        entry.update(_scored(score_prediction_set(pred, store, SPLIT, resolve_against(store, SPLIT, "auto"))))
        entry["data_fingerprint"] = store.fingerprint
        if "supervision" in pred.meta:  # entries from before the field: what the predictions say
            entry.setdefault("supervision", pred.meta["supervision"])
        write_text_atomic(files[digest], json.dumps(entry, indent=2, sort_keys=True) + "\n")
        updated.append(entry)
    _write_board(board)
    return updated


def add_entry(predictions: str | Path, data: str | Path, board: str | Path = "leaderboard", baseline: bool = False,
              date: str | None = None, required_fingerprint: str | tuple[str, ...] = BENCHMARK_SMALL.fingerprints,
              dry_run: bool = False) -> dict:
    """Score ``predictions`` on the benchmark's test split, add the entry and regenerate the table.

    The site is built from the entries by :func:`dogma_bench.leaderboard.board.submit`, which calls this.
    ``dry_run`` makes every check and computes the entry on any data set, writing nothing: the data
    set's fingerprint is then reported in the entry's ``data_fingerprint`` rather than enforced.
    """
    store = open_store(data)
    if store.fingerprint not in _fingerprints(required_fingerprint) and not dry_run:
        raise LeaderboardError(
            f"the data set {str(data)!r} is not the benchmark (fingerprint {str(store.fingerprint)[:12]}…, "
            f"expected {_named(_fingerprints(required_fingerprint))}): build it with `dogma-bench build benchmark-small --out "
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
    entry = {
        **{k: pred.meta[k] for k in ("model", "team", "code", "checkpoint_sha256", "hardware", "ms_per_frame")},
        **({"supervision": pred.meta["supervision"]} if "supervision" in pred.meta else {}),
        "date": date or _dt.date.today().isoformat(),
        "data_fingerprint": store.fingerprint,
        "split": SPLIT,
        "baseline": bool(baseline),
        "predictions_sha256": digest,
        **_scored(result),
    }
    if dry_run:
        return entry
    folder = Path(board) / "entries"
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{_slug(entry['team'])}--{_slug(entry['model'])}.json"
    write_text_atomic(path, json.dumps(entry, indent=2, sort_keys=True) + "\n")
    _write_board(board)
    return entry
