"""Leaderboard entries: recomputed from the predictions (never from reported numbers).

``leaderboard/entries/<slug>.json`` holds one entry; ``leaderboard/README.md`` (here) and the static
site ``leaderboard/site/`` (:mod:`dogma_bench.leaderboard.site`) are generated from all of them. An entry is accepted only for the benchmark
data set (its published fingerprint, recomputed from the store's content: :mod:`.verify`) and its test split, and only
once per entry file name (``<slug(team)>--<slug(model)>``: "Dogma Bench" and "dogma-bench" are one team) and per
prediction content. Every write to a board happens under its lock (:mod:`.lock`), each file replaced atomically.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import os
from pathlib import Path
from typing import Callable

import numpy as np

from dogma_bench.atomic import replacing, write_text_atomic
from dogma_bench.confined import check_confined
from dogma_bench.errors import DogmaBenchError
from dogma_bench.evaluate.columns import MARKDOWN, columns_for
from dogma_bench.evaluate.memory import check_ablated_pair, is_ablated, memory_gain
from dogma_bench.evaluate.predictions import read_predictions
from dogma_bench.evaluate.run import resolve_against, score_prediction_set
from dogma_bench.leaderboard.lock import board_lock, check_board_folder, remove_stale_temporaries
from dogma_bench.leaderboard.validate import MAX_ENTRY_BYTES, EntryError, check_entry, check_names, entry_key, slug
from dogma_bench.leaderboard.verify import check_split_digests, content_fingerprint
from dogma_bench.protocol import PROTOCOL, PROTOCOL_VERSION, is_current_protocol
from dogma_bench.store.read import Store, open_store
from dogma_bench.store.versions import current_version, find_version, version_label
from dogma_bench.untrusted_text import markdown_cell

__all__ = ["BENCHMARK_SMALL_FINGERPRINT", "LeaderboardError", "is_current", "is_current_protocol_entry", "is_comparable",
           "older_version_first", "add_entry", "rescore_entries", "load_entries", "render_markdown", "predictions_digest"]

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


_slug = slug  # the site names its pages like the entries' files


def _thin(xs: list, ys: list, n: int = 200) -> dict:
    if len(xs) <= n:
        return {"x": [round(float(v), 5) for v in xs], "y": [round(float(v), 5) for v in ys]}
    idx = np.unique(np.linspace(0, len(xs) - 1, n).round().astype(int))
    return {"x": [round(float(xs[i]), 5) for i in idx], "y": [round(float(ys[i]), 5) for i in idx]}


def _read_entry(path: Path) -> dict:
    """One entry file, checked: a plain file of sensible size holding a valid entry."""
    try:
        size = os.stat(path).st_size
        if size > MAX_ENTRY_BYTES:
            raise EntryError(f"leaderboard entry {str(path)!r} has {size} bytes, more than an entry's "
                             f"{MAX_ENTRY_BYTES >> 20} MiB; fix or remove the file")
        text = path.read_text(encoding="utf-8")
    except OSError as err:
        raise EntryError(f"cannot read the leaderboard entry {str(path)!r} ({err.strerror}); fix its permissions") from None
    except UnicodeDecodeError:
        raise EntryError(f"leaderboard entry {str(path)!r} is not UTF-8 text; fix or remove the file") from None
    try:
        data = json.loads(text)
    except (json.JSONDecodeError, RecursionError) as err:
        raise EntryError(f"leaderboard entry {str(path)!r} is not valid JSON ({str(err)[:80]}); fix or remove it") from None
    return check_entry(data, path)


def _board_files(board: str | Path) -> list[tuple[Path, dict]]:
    """Every entry of ``board`` with its file, in file-name order; a malformed one is an error naming its file."""
    check_board_folder(board)
    folder = Path(board) / "entries"
    if not folder.is_dir():
        return []
    check_confined(folder, f"the leaderboard's entries folder {str(folder)!r}")
    return [(f, _read_entry(f)) for f in sorted(folder.glob("*.json"))]


def load_entries(board: str | Path) -> list[dict]:
    """The entries of the board folder ``board`` (none where it has no ``entries/``), each validated.

    A board that is a file, an entry that is a link out of ``entries/``, not a plain file, not JSON,
    or lacks a field the leaderboard reads is a :class:`~dogma_bench.errors.DogmaBenchError` naming the file.
    """
    return [entry for _, entry in _board_files(board)]


def _sort_key(e: dict):
    ap, auc = e["metrics"].get("ap"), e["metrics"].get("auc")  # a missing value ranks last
    return (-(ap if ap is not None else -float("inf")), -(auc if auc is not None else -float("inf")), e["model"])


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


def is_comparable(entry: dict) -> bool:
    """Ranked together: the current data set version, scored under the current protocol."""
    return is_current(entry) and is_current_protocol_entry(entry)


def older_version_first(entry: dict) -> int:
    """Sort key of the entries that are not comparable: the newest data set version first (0: unknown)."""
    return -(getattr(find_version(entry.get("data_fingerprint")), "version", 0))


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
    against = sorted({str(e.get("against")) for e in entries if is_comparable(e)}) or ["truth"]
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

    current = [e for e in entries if is_comparable(e)]
    older = [e for e in entries if not is_comparable(e)]
    lines += [row(i, e) for i, e in enumerate(sorted(current, key=_sort_key), start=1)]
    if older:
        lines += ["", "Scored on an older version of the data set, on another data set, or under an older scoring protocol",
                  f"(not comparable with the table above; `dogma-bench leaderboard rescore` on {BENCHMARK_SMALL.label} "
                  "ranks them):", "", *head]
        older.sort(key=lambda e: (older_version_first(e), *_sort_key(e)))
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
        keep["occlusion_survival_interval"] = tracking["occlusion"].get("survival_interval")
    return keep


def _scored(result: dict) -> dict:
    """The parts of an entry that come from scoring: what it was scored against, metrics, curves."""
    det, seg = result["detection"], result["segmentation"]
    keep = ("ap", "ap_interval", "ap_iou_0.3", "ap_iou_0.3_interval", "rmse", "occluded_recall", "occluded_recall_interval",
            "by_class", "by_range", "by_visibility", "tracks", "truth_boxes", "predicted_boxes", "distance")
    gain = result.get("memory_gain")
    boot_det, boot_seg = det.get("bootstrap") or {}, seg.get("bootstrap") or {}
    scored = {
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
    if gain:  # online minus the ablated twin (dogma_bench/evaluate/memory.py), where that was submitted
        scored["metrics"]["memory_gain"] = {k: v for k, v in gain.items() if k != "ablated"}
    return scored


# ---------------------------------------------------------------- checks of a submission

def _verified_store(data: str | Path, required: tuple[str, ...], dry_run: bool) -> tuple[Store, str | None, list[str]]:
    """The store, its fingerprint recomputed from its content, and what differs from what it states.

    Outside a dry run a store that is not the benchmark is refused: a stated fingerprint that is
    not the content's, a content fingerprint that is not a published one, or (read last, the only
    slow check) a scored sequence whose data is not its recorded digest's.
    """
    store = open_store(data)
    fingerprint, problems = content_fingerprint(store)
    how = ("build it with `dogma-bench build benchmark-small --out benchmark-small.zarr` and predict on it "
           "(`leaderboard add --dry-run` checks a submission on any data set)")
    if not dry_run:
        if problems:
            raise LeaderboardError(f"the data set {str(data)!r} is not the benchmark: {problems[0]}; {how}")
        if fingerprint not in required:
            raise LeaderboardError(f"the data set {str(data)!r} is not the benchmark (fingerprint {str(fingerprint)[:12]}…, "
                                   f"expected {_named(required)}): {how}")
    if fingerprint is not None:
        problems += check_split_digests(store, SPLIT)
        if problems and not dry_run:
            raise LeaderboardError(f"the data set {str(data)!r} is not the benchmark as published: {problems[0]}")
    return store, fingerprint, problems


def _refuse_duplicate(existing: list[tuple[Path, dict]], team: str, model: str, digest: str) -> None:
    """Refuse an entry whose file name (:func:`~dogma_bench.leaderboard.validate.entry_key`) or
    prediction content is already on the board."""
    key = entry_key(team, model)
    for path, e in existing:
        if key in (entry_key(e["team"], e["model"]), path.stem):
            same = "" if (e["team"], e["model"]) == (team, model) else (
                f", the same entry as {model!r} by {team!r} (names are compared as the entry's file name, "
                f"{key}.json: lower case, every run of other characters one '-')")
            raise LeaderboardError(f"the leaderboard already has {e['model']!r} by {e['team']!r} ({path}){same}; "
                                   "give a new model name")
        if e.get("predictions_sha256") == digest:
            raise LeaderboardError(f"these predictions are already on the leaderboard as {e['model']!r} ({path})")


# ---------------------------------------------------------------- writing the board

def _write_failed(board: Path, err: OSError, what: str) -> LeaderboardError:
    where = err.filename or board
    return LeaderboardError(f"cannot write the leaderboard {str(board)!r} ({err.strerror or err} on {str(where)!r}); "
                            f"{what}: free disk space or fix the permissions and run the command again")


def _create_entry_file(board: Path, key: str, entry: dict) -> Path:
    """``board/entries/<key>.json``, created exclusively (never replacing a file) and complete when it appears."""
    folder = board / "entries"
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{key}.json"
    tmp = folder / f".{path.name}.{os.getpid()}.tmp"  # the name atomic.replacing() gives its temporaries
    try:
        tmp.write_text(json.dumps(entry, indent=2, sort_keys=True) + "\n", encoding="utf-8")
        os.link(tmp, path)  # unlike a rename, fails where the name exists
    except FileExistsError:
        raise LeaderboardError(f"the leaderboard already has an entry file {str(path)!r}; give a new model name") from None
    finally:
        tmp.unlink(missing_ok=True)
    return path


def _write_board(board: Path, publish: Callable[[Path], None] | None) -> None:
    """``board/README.md`` from every entry, replaced only once ``publish(board)`` (the site) has succeeded."""
    with replacing(board / "README.md") as tmp:
        tmp.write_text(render_markdown(load_entries(board)), encoding="utf-8")
        if publish is not None:
            publish(board)


def rescore_entries(predictions: list[str | Path], data: str | Path, board: str | Path = "leaderboard",
                    required_fingerprint: str | tuple[str, ...] = BENCHMARK_SMALL.fingerprints,
                    publish: Callable[[Path], None] | None = None) -> list[dict]:
    """Recompute the scores of entries already on the board from their prediction sets (found by
    content digest), keeping everything else (model, team, date, timing); regenerate the table
    (:func:`dogma_bench.leaderboard.board.rescore` also rebuilds the site, as ``publish``).

    For a change of the scoring harness: the entries' numbers come from the harness of this toolkit.
    An entry that carries a memory gain needs its ablated set among ``predictions`` too (found by
    its content, ``ablated_predictions_sha256``; refused otherwise), and its gain is rescored.
    The store's content is verified as for :func:`add_entry`. Every set is scored before any file
    is written; under the board's lock, each entry is then replaced atomically, and if a write
    fails the entries already replaced get their old text back.
    """
    board = Path(board)
    check_board_folder(board)
    store, fingerprint, _ = _verified_store(data, _fingerprints(required_fingerprint), dry_run=False)
    with board_lock(board):
        remove_stale_temporaries(board)
        entries = _board_files(board)
        given = [(str(path), pred, predictions_digest(pred)) for path, pred in ((p, read_predictions(p)) for p in predictions)]
        known = {e.get("predictions_sha256") for _, e in entries} | {e.get("ablated_predictions_sha256") for _, e in entries}
        for path, _, digest in given:
            if digest not in known:
                raise LeaderboardError(f"{path!r} is not the prediction set of any entry on {board}/ (content sha256 "
                                       f"{digest[:12]}…); add it with `dogma-bench leaderboard add`")
        against = resolve_against(store, SPLIT, "auto")
        updated: list[tuple[Path, dict]] = []
        for file, entry in entries:
            # an entry's own set: by content (where its ablated twin has the same content, the one that is not ablated)
            own = sorted((g for g in given if g[2] == entry.get("predictions_sha256")), key=lambda g: is_ablated(g[1].meta))
            if not own:
                continue
            path, pred, _ = own[0]
            twin = _ablated_of(entry, given, path)
            entry = {**entry, **_scored(_score(pred, path, store, against, twin))}
            entry["data_fingerprint"] = fingerprint
            if "supervision" in pred.meta:  # entries from before the field: what the predictions say
                entry.setdefault("supervision", pred.meta["supervision"])
            updated.append((file, entry))
        used = {e.get(k) for _, e in updated for k in ("predictions_sha256", "ablated_predictions_sha256")}
        for path, _, digest in given:
            if digest not in used:
                raise LeaderboardError(f"{path!r} is the ablated set of an entry on {board}/ whose own prediction set is not "
                                       "given; give both to rescore the entry and its memory gain")
        order = [g[2] for g in given]  # the entries in the order their sets were given
        updated.sort(key=lambda u: order.index(u[1]["predictions_sha256"]))
        before = {file: file.read_text(encoding="utf-8") for file, _ in updated}
        written: list[Path] = []
        try:
            for file, entry in updated:
                write_text_atomic(file, json.dumps(entry, indent=2, sort_keys=True) + "\n")
                written.append(file)
            _write_board(board, publish)
        except BaseException as err:
            for file in written:
                write_text_atomic(file, before[file])
            if isinstance(err, OSError):
                raise _write_failed(board, err, "no entry was rescored") from None
            raise
    return [entry for _, entry in updated]


def _ablated_of(entry: dict, given: list, path: str):
    """``(path, set)`` of the ablated twin among ``given`` of an entry that carries a memory gain
    (None for an entry without one); an entry with a gain whose twin is not given is refused,
    since its gain would stay a number of another harness."""
    sha = entry.get("ablated_predictions_sha256")
    if not sha:
        return None
    twin = [(p, pred) for p, pred, digest in given if digest == sha and is_ablated(pred.meta)]
    if not twin:
        raise LeaderboardError(f"the entry of {path!r} carries a memory gain: give its ablated prediction set too (content "
                               f"sha256 {sha[:12]}…, predicted with --reset-state-every 1), so that the gain is rescored")
    return twin[0]


def _score(pred, path: str, store: Store, against: str, twin=None) -> dict:
    """The scores of ``pred``; with ``twin`` (``(path, set)`` of its ablated twin, checked to be
    one), its ``memory_gain`` too."""
    result = score_prediction_set(pred, store, SPLIT, against)
    if twin is not None:
        check_ablated_pair(pred.meta, twin[1].meta, path, twin[0])
        result["memory_gain"] = memory_gain(result, score_prediction_set(twin[1], store, SPLIT, against))
    return result


def add_entry(predictions: str | Path, data: str | Path, board: str | Path = "leaderboard", baseline: bool = False,
              date: str | None = None, required_fingerprint: str | tuple[str, ...] = BENCHMARK_SMALL.fingerprints,
              dry_run: bool = False, publish: Callable[[Path], None] | None = None,
              ablated: str | Path | None = None) -> dict:
    """Score ``predictions`` on the benchmark's test split, add the entry and regenerate the table.

    ``ablated``: the same checkpoint's predictions with its state reset before every frame
    (``dogma-bench predict --reset-state-every 1``; the pair is checked, then the ablated set is
    validated and scored like the entry's own): the entry carries the memory gain
    (``metrics.memory_gain``) and the ablated set's content digest (``ablated_predictions_sha256``).

    The store's content is verified first (:mod:`.verify`: the fingerprint recomputed from its
    header and digests, the test sequences re-hashed). Team and model must be one line, with a slug
    that no entry on the board has. The entry's file is created exclusively under the board's
    lock, held from the duplicate check to the last write; ``publish(board)`` (the site, from
    :func:`dogma_bench.leaderboard.board.submit`) runs under it too, before ``README.md`` is
    replaced, and if it fails the entry is withdrawn and the table left as it was.

    ``dry_run`` makes every check and computes the entry on any data set, writing nothing: the
    data set's recomputed fingerprint is reported in the entry's ``data_fingerprint`` and what the
    store's content contradicts in ``data_problems``, rather than enforced.
    """
    board = Path(board)
    required = _fingerprints(required_fingerprint)
    check_board_folder(board)
    store, fingerprint, problems = _verified_store(data, required, dry_run)
    pred = read_predictions(predictions)
    if pred.meta["split"] != SPLIT:
        raise LeaderboardError(f"leaderboard entries are scored on the {SPLIT} split; these predictions are for {pred.meta['split']!r}")
    team, model = pred.meta["team"], pred.meta["model"]
    check_names(team, model)
    digest = predictions_digest(pred)
    twin = None
    if ablated is not None:
        twin = (str(ablated), read_predictions(ablated))
        check_ablated_pair(pred.meta, twin[1].meta, str(predictions), twin[0])  # early, before minutes of scoring
    _refuse_duplicate(_board_files(board), team, model, digest)  # early, before minutes of scoring
    against = resolve_against(store, SPLIT, "auto")
    result = _score(pred, str(predictions), store, against, twin)
    entry = {
        **{k: pred.meta[k] for k in ("model", "team", "code", "checkpoint_sha256", "hardware", "ms_per_frame")},
        **({"supervision": pred.meta["supervision"]} if "supervision" in pred.meta else {}),
        "date": date or _dt.date.today().isoformat(),
        "data_fingerprint": fingerprint if fingerprint is not None else store.fingerprint,
        "split": SPLIT,
        "baseline": bool(baseline),
        "predictions_sha256": digest,
        **({"ablated_predictions_sha256": predictions_digest(twin[1])} if twin else {}),
        **_scored(result),
    }
    if dry_run:
        return {**entry, "data_problems": problems}
    with board_lock(board):
        remove_stale_temporaries(board)
        _refuse_duplicate(_board_files(board), team, model, digest)  # again: another add may have won the lock first
        path = None
        try:
            path = _create_entry_file(board, entry_key(team, model), entry)
            _write_board(board, publish)
        except BaseException as err:
            if path is not None:
                path.unlink(missing_ok=True)
            if isinstance(err, OSError):
                raise _write_failed(board, err, "nothing was added") from None
            raise
    return entry
