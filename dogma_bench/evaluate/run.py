"""``evaluate``: validate prediction sets against a store's split and score each of them."""

from __future__ import annotations

import multiprocessing
import os
import shutil
import subprocess
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import pandas as pd

from dogma_bench.atomic import temporary_beside
from dogma_bench.errors import DogmaBenchError
from dogma_bench.evaluate.care import has_care, where_annotated
from dogma_bench.evaluate.intervals import REPLICATE_DIGITS, Resamples, survival_replicates
from dogma_bench.evaluate.memory import AblationError, check_ablated_pair, is_ablated, memory_gain
from dogma_bench.evaluate.predictions import PredictionSet, as_float32, block_frames, read_predictions, validate_predictions
from dogma_bench.evaluate.results import PaperProtocolScores, SetScores
from dogma_bench.evaluate.scoring import SegmentationScores, score_detections, segmentation_labels
from dogma_bench.numbers import finite_or_none
from dogma_bench.outputs import check_target
from dogma_bench.protocol import DEFAULT_TRACK_MIN_SCORE, PROTOCOL
from dogma_bench.store.bulk import bulk_reads
from dogma_bench.store.read import Store, open_store
from dogma_bench.tracking import TrackerParams, tracking_scores

__all__ = ["evaluate", "score_prediction_set", "scoring_workers", "reference_tables", "resolve_against", "has_truth", "all_labelled", "AGAINST",
           "check_report_folder", "tracked_files", "check_out_outside_inputs", "result_labels"]

AGAINST = ("auto", "labels", "truth")
_OTHER_IOU_KEY = f"ap_iou_{PROTOCOL.other_iou_thresholds[0]:g}"


def all_labelled(store: Store, seqs: list[str]) -> bool:
    """Every one of ``seqs`` has label boxes and label cells."""
    return all(store.is_labelled(s) for s in seqs)


def has_truth(store: Store) -> bool:
    """The store's truth is the world's (simulated sets), not a recording's annotations."""
    return store.attrs.get("source", "simulation") == "simulation"


def resolve_against(store: Store, split: str, against: str) -> str:
    """``auto``: the truth where the store has it (simulated sets), else the labels (recorded sets)."""
    if against not in AGAINST:
        raise DogmaBenchError(f"--against {against!r}: choose one of {', '.join(AGAINST)}")
    seqs = store.split(split)
    if against == "auto":
        return "truth" if has_truth(store) or not all_labelled(store, seqs) else "labels"
    if against == "labels" and not all_labelled(store, seqs):
        raise DogmaBenchError(f"the {split} split of {store.path!r} has no labels yet; score --against truth, or label the store first")
    return against


def reference_tables(store: Store, split: str, against: str) -> pd.DataFrame:
    """The boxes to score against: truth (with class, visibility, track) or the label boxes.

    Label boxes the labels carried through an occlusion (``occluded``) are scored as hidden truth
    is: where the split has any, the label boxes get a ``visibility`` of 0 there and 1 elsewhere,
    so that they are ignored in AP and box errors and their recall is the occluded recall."""
    frames = [store.truth_boxes(s) if against == "truth" else store.label_boxes(s) for s in store.split(split)]
    table = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()
    if against == "labels" and "occluded" in table.columns:
        occluded = table["occluded"].to_numpy(bool)
        if occluded.any():
            table["visibility"] = np.where(occluded, 0.0, 1.0)
    return table


@bulk_reads()  # also when called alone (leaderboard add): its reads are the same thousands of chunks
def score_prediction_set(pred: PredictionSet, store: Store, split: str, against: str, reference: pd.DataFrame | None = None,
                         paper_reference: pd.DataFrame | None = None, cells: ReferenceCells | None = None) -> dict:
    """Every score of one prediction set against ``against``; against the truth on a labelled
    split with label boxes, also the paper protocol (detection and segmentation against the
    labels) as ``paper_protocol``. ``reference``, ``paper_reference`` and ``cells`` are what
    depends on the store alone (read here when not given; :func:`evaluate` shares them)."""
    validate_predictions(pred, store, split, keep_dynamic=True)  # the blocks it reads are scored below, not read again
    sequences = store.split(split)
    half = store.grid.width / 2
    reference = reference_tables(store, split, against) if reference is None else reference
    boxes = pred.boxes
    care = against == "truth" and has_care(store, sequences)
    if care:  # recorded drives: only where truth was annotated (dogma_bench/evaluate/care.py)
        boxes, reference = where_annotated(boxes, store, sequences), where_annotated(reference, store, sequences)
    labels = None
    if against == "truth" and all_labelled(store, sequences):
        labels = reference_tables(store, split, "labels") if paper_reference is None else paper_reference
    # the paper protocol needs label boxes to score against (a labelled recorded drive may have none)
    paper = labels is not None and len(labels) > 0
    segmentation = _segmentation(pred, store, split, [against, "labels"] if paper else [against], care, cells)
    detection = score_detections(boxes, reference, grid_half_extent=half, sequences=sequences)
    # tracks from the predicted boxes (the model's own track ids where it gives them) against the same reference
    # the tracker follows boxes from the model's stated operating point (meta.track_min_score)
    params = TrackerParams(min_score=pred.meta.get("track_min_score", DEFAULT_TRACK_MIN_SCORE))
    tracking = tracking_scores(boxes, reference, params=params, dt=store.dt, grid_half_extent=half)
    _survival_interval(tracking, sequences)
    paper_scores = None
    if paper:
        det, seg = score_detections(pred.boxes, labels, grid_half_extent=half, sequences=sequences), segmentation["labels"]
        paper_scores = PaperProtocolScores(
            ap=det["ap"], ap_interval=det.get("ap_interval"), ap_other_iou=det.get(_OTHER_IOU_KEY), auc=seg["auc"],
            auc_interval=seg.get("auc_interval"), rmse=det["rmse"], truth_boxes=det["truth_boxes"],
            matched_pairs=det["matched_pairs"])
    return SetScores(meta=pred.meta, against=against, split=split, detection=detection,
                     segmentation=segmentation[against], tracking=tracking, paper_protocol=paper_scores).to_dict()


def _survival_interval(tracking: dict, sequences: list[str]) -> None:
    """Occlusion survival's bootstrap interval (and its replicates, for the memory gain's paired
    comparison) beside it in ``tracking["occlusion"]``, on the resamples of the other intervals."""
    occlusion, events = tracking.get("occlusion"), tracking.get("occlusion_events")
    resamples = Resamples(sequences)
    if not occlusion or not events or occlusion.get("survival") is None or not resamples.usable:
        return
    replicates = survival_replicates(events, resamples)
    occlusion["survival_interval"] = resamples.interval(replicates)
    occlusion["survival_replicates"] = finite_or_none(np.round(replicates, REPLICATE_DIGITS).tolist())


class ReferenceCells:
    """The cells each block of a split is scored on, per kind ("truth", "labels"): the flat
    positions of the static and dynamic cells and their labels (1 static, 2 dynamic).

    They depend on the store alone, so :func:`evaluate` reads them once for every prediction set
    (the store's reads were most of a set's segmentation time); kept in memory up to
    :attr:`KEEP_BYTES`, read again per set beyond that.
    """

    KEEP_BYTES = 512 * 2**20

    def __init__(self, store: Store, split: str, kinds: list[str], care: bool = False) -> None:
        self.store, self.split, self.kinds, self.care = store, split, list(kinds), care
        self._kept: list | None = None

    def _read(self):
        store = self.store
        block = block_frames(store.grid.rows * store.grid.cols)
        for seq in store.split(self.split):
            for t in range(0, store.frames(seq), block):
                sl = slice(t, t + block)
                # m_occ as stored, to float32 by the table (the same values, ~3x faster than astype)
                m_occ = as_float32(np.asarray(store.read(seq, "dogma", (sl, 0)))) if "truth" in self.kinds else None
                truth = store.truth_cells(seq, sl) if "truth" in self.kinds else None
                labels = store.label_cells(seq, sl) if "labels" in self.kinds else None
                annotated = store.truth_care(seq, sl) if self.care else None
                per_kind = {}
                for kind in self.kinds:
                    cells = segmentation_labels(kind, labels, truth, m_occ)
                    if annotated is not None and kind == "truth":
                        cells[~annotated] = 0
                    flat = cells.ravel()
                    where = np.flatnonzero(flat).astype(np.int32 if flat.size < 2**31 else np.int64)
                    per_kind[kind] = (where, flat[where])
                yield seq, sl, per_kind

    def blocks(self):
        """``(sequence, frame slice, {kind: (flat positions, labels)})`` per block, in split order."""
        if self._kept is not None:
            yield from self._kept
            return
        kept, size = [], 0
        for block in self._read():
            size += sum(w.nbytes + v.nbytes for w, v in block[2].values())
            kept = kept if kept is not None and size <= self.KEEP_BYTES else None
            if kept is not None:
                kept.append(block)
            yield block
        self._kept = kept


def _segmentation(pred: PredictionSet, store: Store, split: str, kinds: list[str], care: bool = False,
                  cells: ReferenceCells | None = None) -> dict[str, dict]:
    """The segmentation scores against each of ``kinds`` ("truth", "labels") in one pass over the
    predicted scores (each block read once); with ``care``, truth cells outside the annotated
    region are left out of the truth's scores. ``cells``: the split's :class:`ReferenceCells`
    for these kinds, shared between prediction sets."""
    if cells is None or cells.kinds != kinds or cells.care != care:
        cells = ReferenceCells(store, split, kinds, care)
    scores = {kind: SegmentationScores() for kind in kinds}
    for seq, sl, per_kind in cells.blocks():
        values = pred.dynamic_cells(seq, sl, [per_kind[kind][0] for kind in kinds])
        for kind, dynamic in zip(kinds, values):
            scores[kind].update(seq, dynamic, per_kind[kind][1])
    return {kind: acc.result(store.split(split)) for kind, acc in scores.items()}


def tracked_files(folder: str | Path) -> list[str]:
    """Files under ``folder`` that git tracks (none when it does not exist, is in no git work
    tree, or git is not installed)."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    try:
        done = subprocess.run(["git", "-C", str(folder), "ls-files", "--", "."], capture_output=True, text=True,
                              timeout=30, check=False)
    except (OSError, subprocess.SubprocessError):
        return []
    return done.stdout.splitlines() if done.returncode == 0 else []


def check_report_folder(out: str | Path, overwrite: bool = False) -> None:
    """Refuse a report folder that is not empty unless ``overwrite`` (:mod:`dogma_bench.outputs`);
    a folder holding files tracked by git is named as such, since a report would rewrite them."""
    tracked = tracked_files(out) if not overwrite else []
    if tracked:
        raise DogmaBenchError(
            f"--out {str(out)!r} holds {len(tracked)} file(s) tracked by git (e.g. {tracked[0]}); a report would "
            "overwrite them: choose another folder (folders named report/ are ignored by git), or pass --overwrite")
    check_target(out, overwrite, kind="folder")


def write_report(results: dict, out: Path, against: str) -> dict[str, Path]:
    """:func:`dogma_bench.evaluate.report.write_report`, imported when a report is written: its
    matplotlib takes ~0.5 s to import, which scoring without a report need not pay."""
    from dogma_bench.evaluate.report import write_report as write

    return write(results, out, against)


def _write_report_atomically(results: dict, out: Path, against: str) -> None:
    """The report written in a folder beside ``out``, then moved in file by file (each move atomic):
    a failed write leaves ``out`` as it was, and files in ``out`` that are not the report's stay."""
    tmp = temporary_beside(out)  # stale temporaries of killed runs go too
    try:
        write_report(results, tmp, against)
        out.mkdir(parents=True, exist_ok=True)
        for item in sorted(tmp.iterdir()):
            target = out / item.name
            if target.is_dir() and not target.is_symlink():
                shutil.rmtree(target)
            os.replace(item, target)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _local(path: str | Path) -> Path | None:
    return None if "://" in str(path) else Path(os.path.realpath(path))


def check_out_outside_inputs(out: str | Path, inputs: list[str | Path]) -> None:
    """Refuse a report folder ``out`` that is one of ``inputs`` (the store, the prediction sets)
    or lies inside one: the report would be written into the data it scores."""
    target = _local(out)
    if target is None:
        return
    for item in inputs:
        source = _local(item)
        if source is not None and (target == source or source in target.parents):
            raise DogmaBenchError(f"--out {str(out)!r} is inside the input {str(item)!r}; a report is never written into "
                                  "the data it scores: choose a folder outside it (e.g. --out report)")


def result_labels(paths: list[str], models: list[str]) -> list[str]:
    """One distinct label per prediction set: its model name, and where several sets share one,
    the name with the shortest tail of each set's path that tells them apart
    (``m (a/pred.zarr)``, ``m (b/pred.zarr)``, ``m (c.zarr)``). The same set given twice is refused."""
    real = [os.path.realpath(p) if "://" not in p else p for p in paths]
    seen: dict[str, str] = {}
    for path, key in zip(paths, real):
        if key in seen:
            raise DogmaBenchError(f"the prediction set {path!r} is given twice (also as {seen[key]!r}); name each set once")
        seen[key] = path
    labels = list(models)
    for model in set(models):
        group = [i for i, m in enumerate(models) if m == model]
        if len(group) < 2:
            continue
        parts = {i: Path(real[i]).parts for i in group}
        for i in group:
            for depth in range(1, len(parts[i]) + 1):
                tail = parts[i][-depth:]
                if all(parts[j][-depth:] != tail for j in group if j != i):
                    break
            labels[i] = f"{model} ({'/'.join(tail)})"
    used: set[str] = set()
    for i, label in enumerate(labels):  # a model named like another set's label, e.g. "m (a/pred.zarr)"
        unique, n = label, 1
        while unique in used:
            n += 1
            unique = f"{label} #{n}"
        labels[i] = unique
        used.add(unique)
    return labels


def _refuse_ablated_given_as_online(sets: list[PredictionSet], labels: list[str]) -> None:
    """With ``--ablated`` in use, a prediction set reset before every frame beside its checkpoint's
    online set is the ``--ablated A B`` slip (the option takes one set, B became a prediction set)."""
    for i, s in enumerate(sets):
        if not is_ablated(s.meta):
            continue
        sha = s.meta.get("checkpoint_sha256")
        online = [k for k, t in enumerate(sets) if k != i and t.meta.get("checkpoint_sha256") == sha
                  and t.meta.get("reset_state_every") is None]
        if online:
            raise AblationError(f"the prediction set {labels[i]!r} was predicted with --reset-state-every 1 and is given "
                                f"beside its online twin {labels[online[0]]!r}, not with --ablated: --ablated takes one "
                                "set, so repeat it for each (`--ablated A --ablated B`)")


def _twins(sets: list[PredictionSet], labels: list[str], ablated: list[PredictionSet],
           ablated_paths: list[str]) -> dict[int, int]:
    """``{index of an ablated set: index of its online set}``: each ablated set's twin is the one
    prediction set of its checkpoint (:func:`~dogma_bench.evaluate.memory.check_ablated_pair`)."""
    twins: dict[int, int] = {}
    if ablated:
        _refuse_ablated_given_as_online(sets, labels)
    for j, (pred, path) in enumerate(zip(ablated, ablated_paths)):
        sha = pred.meta.get("checkpoint_sha256")
        same = [i for i, s in enumerate(sets) if s.meta.get("checkpoint_sha256") == sha]
        if not same:
            raise AblationError(f"the ablated set {path!r} (checkpoint {str(sha)[:12]}…) has no online twin: no prediction "
                                "set given is of its checkpoint; give the set that checkpoint predicted with its state "
                                "carried beside it (`dogma-bench evaluate ONLINE --ablated RESET`)")
        online = [i for i in same if sets[i].meta.get("reset_state_every") is None] or same
        if len(online) > 1:
            raise AblationError(f"the ablated set {path!r} has {len(online)} online twins of its checkpoint "
                                f"({', '.join(labels[i] for i in online)}); score one of them with it at a time")
        check_ablated_pair(sets[online[0]].meta, pred.meta, labels[online[0]], path)
        if online[0] in twins.values():
            raise AblationError(f"{labels[online[0]]!r} is given two ablated twins; give one --ablated set per model")
        twins[j] = online[0]
    return twins


#: what the forked scoring processes score: set by :func:`_score_sets` just before they start
_FORKED: tuple | None = None


def _score_forked(i: int) -> dict:
    sets, args = _FORKED
    return score_prediction_set(sets[i], *args)


def _check_workers(workers: int | None) -> None:
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise DogmaBenchError(f"--workers {workers!r}: give a whole number of processes, at least 1")


def scoring_workers(jobs: int, workers: int | None = None) -> int:
    """Processes :func:`evaluate` scores ``jobs`` prediction sets with: ``workers``, or one per CPU
    this process may use; never more than the sets, and 1 where processes cannot be forked."""
    _check_workers(workers)
    if "fork" not in multiprocessing.get_all_start_methods():
        return 1
    available = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return max(1, min(jobs, workers if workers is not None else available))


def _score_sets(sets: list[PredictionSet], store: Store, split: str, against: str, reference: pd.DataFrame,
                paper: pd.DataFrame | None, cells: ReferenceCells, workers: int | None) -> list[dict]:
    """:func:`score_prediction_set` of every set, in order. With more than one worker the sets are
    scored in forked processes (each set's scoring is independent: the same numbers either way),
    after the split's reference cells are read here once for all of them. A set whose scoring
    fails in a worker is scored again here, so that its error is raised as it would be alone."""
    global _FORKED
    args = (store, split, against, reference, paper, cells)
    n = scoring_workers(len(sets), workers)
    if n < 2:
        return [score_prediction_set(pred, *args) for pred in sets]
    for _ in cells.blocks():  # read before the fork: the workers share them
        pass
    _FORKED = (sets, args)
    try:
        with ProcessPoolExecutor(max_workers=n, mp_context=multiprocessing.get_context("fork")) as pool:
            futures = [pool.submit(_score_forked, i) for i in range(len(sets))]
            done = []
            for future in futures:
                try:
                    done.append(future.result())
                except Exception:  # noqa: BLE001 - scored again below, where the error is raised as itself
                    done.append(None)
    finally:
        _FORKED = None
    return [r if r is not None else score_prediction_set(pred, *args) for r, pred in zip(done, sets)]


@bulk_reads()  # the store's and the sets' reads: hundreds to thousands of small chunks (dogma_bench/store/bulk.py)
def evaluate(predictions: list[str | Path], data: str | Path, split: str = "test", out: str | Path | None = None,
             against: str = "auto", overwrite: bool = False, overwrite_tracked: bool = False,
             ablated: list[str | Path] = (), workers: int | None = None) -> tuple[dict[str, dict], str]:
    """Score every prediction set on ``split`` of the store ``data``; write the report to ``out``.

    A folder ``out`` that is not empty (files tracked by git included) is refused before any
    scoring unless ``overwrite`` (``overwrite_tracked`` is its former name); the report's files
    then replace their namesakes. ``ablated``: prediction sets made with ``--reset-state-every
    1``, each the twin of the one prediction set of its checkpoint (anything else refused,
    :mod:`dogma_bench.evaluate.memory`); each is scored as a row of its own, ``<twin> (reset every
    frame)``, and its twin's scores gain ``memory_gain``. ``workers``: processes scoring the sets
    side by side (default: one per CPU this process may use, at most one per set; 1: this process
    alone); the scores do not depend on it. Returns ``({model name: metrics}, against)``.
    """
    overwrite = overwrite or overwrite_tracked
    ablated = [str(p) for p in ablated]
    _check_workers(workers)  # a bad number refused before anything is read
    if out is not None:
        check_out_outside_inputs(out, [data, *predictions, *ablated])
        check_report_folder(out, overwrite)
    store = open_store(data, keep_open=True)  # nothing writes it while it is scored
    if not store.split(split):
        raise DogmaBenchError(f"the {split} split of {str(data)!r} has no sequences: nothing to score; choose another "
                              f"split with --split ({', '.join(k for k, v in store.splits.items() if v) or 'none has any'})"
                              ", or build the store with more sequences")
    against = resolve_against(store, split, against)
    sets = [read_predictions(path) for path in predictions]
    resets = [read_predictions(path) for path in ablated]
    result_labels([str(p) for p in [*predictions, *ablated]], [s.meta["model"] for s in [*sets, *resets]])  # none twice
    labels = result_labels([str(p) for p in predictions], [s.meta["model"] for s in sets])
    twins = _twins(sets, labels, resets, ablated)  # refused before minutes of scoring
    reference = reference_tables(store, split, against)
    paper = reference_tables(store, split, "labels") if against == "truth" and all_labelled(store, store.split(split)) else None
    seqs = store.split(split)
    care = against == "truth" and has_care(store, seqs)
    kinds = [against, "labels"] if paper is not None and len(paper) > 0 else [against]
    cells = ReferenceCells(store, split, kinds, care)
    scored = _score_sets([*sets, *resets], store, split, against, reference, paper, cells, workers)
    results: dict[str, dict] = {}
    for i, label in enumerate(labels):
        results[label] = scored[i]
        for j in (j for j, twin in twins.items() if twin == i):
            name = f"{label} (reset every frame)"
            while name in labels or name in results:
                name += "'"
            results[name] = scored[len(sets) + j]
            results[label]["memory_gain"] = {"ablated": name, **memory_gain(results[label], results[name])}
    if out is not None:
        _write_report_atomically(results, Path(out), against)
    return results, against
