"""Re-score the shipped baselines and the leaderboard with this toolkit's harness, in one command.

    .venv/bin/python docs/tools/rescore.py --data benchmark-small.zarr --work /tmp/rescore

1. predicts the test split with the naive reference and every shipped checkpoint into WORK/,
   and each recurrent checkpoint again with its state reset before every frame
   (WORK/<name>-reset.zarr, ``predict --reset-state-every 1``: the memory ablation); a set is
   reused when it is already a prediction set of this checkpoint for this store's fingerprint;
2. a shipped checkpoint whose entry was scored on an older published version of the data set keeps
   that entry as ``<model>-v<version>`` (listed apart, marked older); one whose entry holds other
   predictions (it was retrained), another
   checkpoint (re-tuned), or no memory gain (or another reset set) for a recurrent model gets a
   new entry (``leaderboard add --baseline``, with ``--ablated`` for a recurrent model);
   ``dogma-bench leaderboard rescore`` on all of them: the entries with the same prediction
   content get fresh metrics and memory gains (model, team, date, timing kept);
   ``leaderboard/README.md`` and the site regenerate (``--no-board``: this step left out, for a
   store that is not the benchmark, e.g. to try the tool on small data);
3. ``dogma-bench evaluate`` of them side by side (each reset set ``--ablated``) into WORK/report/;
4. rewrites the score tables of ``README.md`` and ``baselines/*/MODEL_CARD.md`` (between their
   ``<!-- scores:begin -->`` / ``<!-- scores:end -->`` marks) from WORK/report/metrics.json, a
   recurrent model's card with its memory gain.

Run it after any change of the harness or of the data set (a relabelled store gets a new
fingerprint: the predictions are made again, their content, and so the entries they belong to,
stay the same).
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
# this interpreter on this checkout's package (run from ROOT, `-m` puts it first on the path)
CLI = [sys.executable, "-m", "dogma_bench"]
NAMES = {"naive-velocity": "naive velocity clustering (no learning)", "cnn": "`cnn` (Hoermann 2018)",
         "convlstm": "`convlstm` (Engel 2018)", "convlstm-truth": "`convlstm`, trained on the truth",
         "convlstm-paper-loss": "`convlstm`, the paper's loss"}
SHIPPED = ("cnn", "convlstm", "convlstm-truth", "convlstm-paper-loss")


def _run(args: list[str]) -> None:
    print("$ dogma-bench " + " ".join(args), flush=True)
    subprocess.run(CLI + args, check=True, cwd=ROOT)


def _current(path: Path, fingerprint: str, checkpoint: Path | None, reset: int | None = None,
             model: str | None = None) -> bool:
    """``path`` holds predictions on this store, by this checkpoint as it is now (when given),
    with the state reset every ``reset`` frames (None: carried), under the model name ``model``
    (when given: the report and the tables tell the shipped models apart by it)."""
    from dogma_bench.evaluate import read_predictions
    from dogma_bench.models.checkpoint import file_sha256

    try:
        meta = read_predictions(path).meta
    except Exception:  # noqa: BLE001 - anything unreadable is made again
        return False
    return (meta["data_fingerprint"] == fingerprint and meta.get("reset_state_every") == reset
            and (model is None or meta.get("model") == model)
            and (checkpoint is None or meta["checkpoint_sha256"] == file_sha256(checkpoint)))


def is_recurrent(checkpoint: Path) -> bool:
    """The checkpoint's model carries a state from frame to frame (it has a memory gain)."""
    from dogma_bench.models.checkpoint import checkpoint_config
    from dogma_bench.models.registry import model_class

    return bool(getattr(model_class(checkpoint_config(checkpoint)["model"]), "recurrent", False))


def shipped_checkpoints(root: Path = ROOT) -> dict[str, Path]:
    """``{name: model.pt}`` of the shipped baselines that ``root`` holds."""
    paths = {name: root / "baselines" / name / "model.pt" for name in SHIPPED}
    return {name: path for name, path in paths.items() if path.is_file()}


def predict(data: str, work: Path, jobs: int = 2, shipped: dict[str, Path] | None = None) -> dict[str, Path]:
    """The prediction sets, made ``jobs`` at a time (one torch thread each): ``{name: path}``, a
    recurrent checkpoint's reset-every-frame set as ``<name>-reset``."""
    import shutil
    from concurrent.futures import ThreadPoolExecutor

    from dogma_bench.store import open_store

    shipped = shipped_checkpoints() if shipped is None else shipped
    fingerprint = open_store(data).fingerprint
    work.mkdir(parents=True, exist_ok=True)
    plan = {"naive-velocity": (work / "naive.zarr", None, None)}
    for name, checkpoint in shipped.items():
        plan[name] = (work / f"{name}.zarr", checkpoint, None)
        if is_recurrent(checkpoint):
            plan[f"{name}-reset"] = (work / f"{name}-reset.zarr", checkpoint, 1)
    todo = []
    for name, (path, checkpoint, reset) in plan.items():
        if _current(path, fingerprint, checkpoint, reset, None if checkpoint is None else name.removesuffix("-reset")):
            print(f"reusing {path}")
            continue
        shutil.rmtree(path, ignore_errors=True)
        if checkpoint is None:
            todo.append(["predict-naive", "--data", data, "--out", str(path)])
        else:
            todo.append(["predict", "--checkpoint", str(checkpoint), "--data", data, "--split", "test", "--out", str(path),
                         "--threads", "1", "--name", name.removesuffix("-reset"),
                         *(["--reset-state-every", str(reset)] if reset else [])])
    with ThreadPoolExecutor(jobs) as pool:
        list(pool.map(_run, todo))
    return {name: path for name, (path, _, _) in plan.items()}


def _cell(value, interval=None, digits=3, unit="") -> str:
    from dogma_bench.evaluate.report import format_value

    text = format_value(value, interval, digits)
    return "–" if text == "-" else text + unit


def readme_table(models: dict) -> str:
    models = {n: r for n, r in models.items() if not (r.get("meta") or {}).get("reset_state_every")}  # no ablation rows
    best = max(models, key=lambda n: models[n]["detection"]["ap"])
    models = {n: models[n] for n in sorted(models, key=lambda n: (list(NAMES).index(n) if n in NAMES else len(NAMES), n))}
    lines = ["| model | AP | AUC | AP@IoU0.3 | width / length / position RMSE | orient. RMSE | mAP (centre dist.) | "
             "HOTA | AP (labels, paper protocol) | AUC (labels, paper protocol) |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for name, r in models.items():
        d, s, p = r["detection"], r["segmentation"], r.get("paper_protocol") or {}
        rm = d["rmse"]
        ap = _cell(d["ap"], d.get("ap_interval"))
        lines.append(
            f"| {NAMES.get(name, name)} | {'**' + ap + '**' if name == best else ap} | {_cell(s['auc'], s.get('auc_interval'))} | "
            f"{_cell(d.get('ap_iou_0.3'))} | {_cell(rm['width'], digits=2)} / {_cell(rm['length'], digits=2)} / "
            f"{_cell(rm['position'], digits=2)} m | {_cell(rm['orientation_deg'], digits=1)}° | "
            f"{_cell((d.get('distance') or {}).get('map'))} | {_cell(((r.get('tracking') or {}).get('hota') or {}).get('hota'))} | "
            f"{_cell(p.get('ap'), p.get('ap_interval'))} | {_cell(p.get('auc'), p.get('auc_interval'))} |")
    return "\n".join(lines)


def card_table(r: dict) -> str:
    d, s, p = r["detection"], r["segmentation"], r.get("paper_protocol") or {}
    trk = r.get("tracking") or {}
    mot, hota = trk.get("clear_mot") or {}, trk.get("hota") or {}
    rm, prm = d["rmse"], p.get("rmse") or {}
    lines = ["| against | AP | AP@IoU0.3 | AUC | width RMSE | length RMSE | position RMSE | orient. RMSE | "
             "mAP (centre dist.) | ATE / ASE / AOE | occluded recall | MOTA | IDF1 | HOTA |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    nd = d.get("distance") or {}
    lines.append(
        f"| truth (headline) | {_cell(d['ap'], d.get('ap_interval'))} | {_cell(d.get('ap_iou_0.3'), d.get('ap_iou_0.3_interval'))} | "
        f"{_cell(s['auc'], s.get('auc_interval'))} | {_cell(rm['width'], rm.get('width_interval'), unit=' m')} | "
        f"{_cell(rm['length'], rm.get('length_interval'), unit=' m')} | {_cell(rm['position'], rm.get('position_interval'), unit=' m')} | "
        f"{_cell(rm['orientation_deg'], rm.get('orientation_deg_interval'), 1, '°')} | {_cell(nd.get('map'))} | "
        f"{_cell(nd.get('ate'), unit=' m')} / {_cell(nd.get('ase'))} / {_cell(nd.get('aoe_deg'), digits=1, unit='°')} | "
        f"{_cell(d.get('occluded_recall'))} | {_cell(mot.get('mota'))} | {_cell(mot.get('idf1'))} | {_cell(hota.get('hota'))} |")
    if p:
        lines.append(
            f"| labels (paper protocol) | {_cell(p['ap'], p.get('ap_interval'))} | {_cell(p.get('ap_iou_0.3'))} | "
            f"{_cell(p['auc'], p.get('auc_interval'))} | {_cell(prm.get('width'), prm.get('width_interval'), unit=' m')} | "
            f"{_cell(prm.get('length'), prm.get('length_interval'), unit=' m')} | "
            f"{_cell(prm.get('position'), prm.get('position_interval'), unit=' m')} | "
            f"{_cell(prm.get('orientation_deg'), prm.get('orientation_deg_interval'), 1, '°')} | – | – | – | – | – | – |")
    gain = memory_gain_line(r)
    return "\n".join(lines) + "\n\n" + class_table(d) + "\n\n" + memory_line(r) + (f"\n\n{gain}" if gain else "")


def memory_gain_line(r: dict) -> str:
    """The memory gain (online minus the state reset before every frame), where it was scored."""
    gain = r.get("memory_gain")
    if not gain:
        return ""
    parts = []
    for key, title in (("ap", "AP"), ("occluded_recall", "occluded recall"), ("occlusion_survival", "occlusion survival"),
                       ("auc", "AUC")):
        b = gain.get(key) or {}
        share = b.get("probability_positive")
        parts.append(f"{title} {_cell(b.get('gain'), b.get('gain_interval'))} ({_cell(b.get('online'))} online, "
                     f"{_cell(b.get('reset'))} reset" + (f"; online higher in {100 * share:.0f} % of the resamples"
                                                        if share is not None else "") + ")")
    return ("Memory gain (truth; online minus the same checkpoint with its state reset before every frame, "
            "`predict --reset-state-every 1`; paired 95 % bootstrap over the test sequences): " + ", ".join(parts) + ".")


def class_table(d: dict) -> str:
    """Per class against the truth at IoU 0.5: AP, recall, size bias and RMSE, orientation RMSE."""
    lines = ["| class (truth) | truth boxes | AP | recall | width / length bias | width / length RMSE | orient. RMSE |",
             "|---|---|---|---|---|---|---|"]
    for cls, e in (d.get("by_class") or {}).items():
        rm, bias = e.get("rmse") or {}, e.get("bias") or {}
        lines.append(f"| {cls} | {e['truth_boxes']} | {_cell(e.get('ap'))} | {_cell(e.get('recall'))} | "
                     f"{_cell(bias.get('width'), digits=2)} / {_cell(bias.get('length'), digits=2)} m | "
                     f"{_cell(rm.get('width'), digits=2)} / {_cell(rm.get('length'), digits=2)} m | "
                     f"{_cell(rm.get('orientation_deg'), digits=1)}° |")
    return "\n".join(lines)


def memory_line(r: dict) -> str:
    """Occlusion survival and size spread of the tracks (the harness's tracker, gated at the
    model's operating point), and the inference time."""
    trk = r.get("tracking") or {}
    occ, spread = trk.get("occlusion") or {}, trk.get("size_spread") or {}
    tracker = trk.get("tracker")  # the parameters, or "given ids" for a model's own track ids
    gate = tracker.get("min_score") if isinstance(tracker, dict) else None
    meta = r.get("meta") or {}
    return (f"Memory at work (truth, IoU 0.5; tracker gate score ≥ {_cell(gate, digits=3)}): occlusion survival "
            f"{_cell(occ.get('survival'))} ({occ.get('survived', 0)} of {occ.get('events_matched_before', 0)} occlusion "
            f"events found before the occlusion kept their id; {occ.get('events', 0)} events in all; re-found "
            f"{_cell(occ.get('refound'), digits=2)}, mean frames lost {_cell(occ.get('mean_frames_lost'), digits=1)}). "
            f"Size spread along matched tracks (std of width / length): {_cell(spread.get('width_std'))} / "
            f"{_cell(spread.get('length_std'))} m over {spread.get('tracks', 0)} tracks. Inference: "
            f"{meta.get('ms_per_frame', float('nan')):.0f} ms per frame (forward + decoding, {meta.get('hardware', '?')}).")


def replace_marked(path: Path, table: str) -> None:
    text = path.read_text()
    pattern = re.compile(r"(<!-- scores:begin -->\n).*?(<!-- scores:end -->)", re.S)
    if not pattern.search(text):
        raise SystemExit(f"{path}: no <!-- scores:begin --> / <!-- scores:end --> marks")
    path.write_text(pattern.sub(lambda m: m.group(1) + table + "\n" + m.group(2), text))
    print(f"rewrote the score table of {path}")


def _entry_of(board: str, model: str) -> Path | None:
    for path in sorted((Path(board) / "entries").glob("*.json")):
        entry = json.loads(path.read_text())
        if entry.get("model") == model and entry.get("baseline"):
            return path
    return None


def keep_as_older_version(entry: Path, held: dict) -> Path | None:
    """An entry scored on an older published version of the data set is kept on the board under
    the name ``<model>-v<version>`` (listed apart, marked older) rather than dropped when the
    model is scored on the current version: ``leaderboard/entries/<team>--<model>-v<N>.json``.
    None (and nothing moved) where the entry's data set is not an older published version."""
    from dogma_bench.leaderboard.validate import entry_key
    from dogma_bench.store.versions import current_version, find_version

    version = find_version(held.get("data_fingerprint"))
    if version is None or version.version >= current_version(version.name).version:
        return None
    older = {**held, "model": f"{held['model']}-v{version.version}"}
    target = entry.with_name(entry_key(older["team"], older["model"]) + ".json")
    if target.exists():  # kept before: the current entry alone is renewed
        entry.unlink()
        return target
    target.write_text(json.dumps(older, indent=2), encoding="utf-8")
    entry.unlink()
    return target


def renew_baselines(paths: dict[str, Path], board: str) -> None:
    """Remove the entry of a shipped model whose predictions are no longer its predictions (the
    checkpoint was retrained, or the data set was built on another CPU family, whose DOGMa differs
    in the last bits), or whose memory gain is missing or of other reset predictions: it is added
    again from the new ones."""
    from dogma_bench.evaluate import read_predictions
    from dogma_bench.leaderboard.entries import predictions_digest

    for name in (n for n in paths if not n.endswith("-reset")):
        entry = _entry_of(board, name)
        if not entry:
            continue
        held, pred = json.loads(entry.read_text()), read_predictions(paths[name])
        reset = paths.get(f"{name}-reset")
        if held.get("data_fingerprint") != pred.meta["data_fingerprint"] and (kept := keep_as_older_version(entry, held)):
            print(f"{name}: its entry {entry.name} was scored on an older version of the data set; kept as {kept.name}")
        elif held.get("predictions_sha256") != predictions_digest(pred):
            why = ("the same checkpoint predicted other bits (torch's CPU kernels differ between CPUs)"
                   if held.get("checkpoint_sha256") == pred.meta["checkpoint_sha256"] else "retrained")
            print(f"{name}: {why}; its entry {entry.name} is replaced")
            entry.unlink()
        elif held.get("checkpoint_sha256") != pred.meta["checkpoint_sha256"]:
            print(f"{name}: its checkpoint changed (e.g. decoding or tracker gate tuned), its entry {entry.name} is replaced")
            entry.unlink()
        elif reset is not None and held.get("ablated_predictions_sha256") != predictions_digest(read_predictions(reset)):
            print(f"{name}: its entry {entry.name} has no memory gain of these reset predictions; it is replaced")
            entry.unlink()


def _ablated_args(paths: dict[str, Path], name: str) -> list[str]:
    reset = paths.get(f"{name}-reset")
    return ["--ablated", str(reset)] if reset is not None else []


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", required=True, help="the benchmark-small store")
    parser.add_argument("--work", required=True, type=Path, help="folder for the prediction sets and the report")
    parser.add_argument("--board", default=str(ROOT / "leaderboard"), help="leaderboard folder")
    parser.add_argument("--root", default=ROOT, type=Path,
                        help="the checkout whose baselines/*/model.pt are predicted and whose README.md and model cards "
                             "are rewritten (default: this one)")
    parser.add_argument("--no-board", action="store_true", help="leave the leaderboard out (step 2): for a store that is "
                                                                "not the benchmark")
    parser.add_argument("--tables-only", action="store_true", help="only step 4, from an existing WORK/report/")
    args = parser.parse_args(argv)
    report = args.work / "report"
    shipped = shipped_checkpoints(args.root)
    if not args.tables_only:
        paths = predict(args.data, args.work, shipped=shipped)
        online = [n for n in paths if not n.endswith("-reset")]
        if not args.no_board:
            renew_baselines(paths, args.board)
            for name in online:
                if not _entry_of(args.board, name):
                    _run(["leaderboard", "add", str(paths[name]), "--data", args.data, "--board", args.board, "--baseline",
                          *_ablated_args(paths, name)])
            _run(["leaderboard", "rescore", *map(str, paths.values()), "--data", args.data, "--board", args.board])
        _run(["evaluate", *[str(paths[n]) for n in online], *[a for n in online for a in _ablated_args(paths, n)],
              "--data", args.data, "--split", "test", "--out", str(report), "--overwrite"])
    models = json.loads((report / "metrics.json").read_text())["models"]
    replace_marked(args.root / "README.md", readme_table(models))
    for name in shipped:
        replace_marked(args.root / "baselines" / name / "MODEL_CARD.md", card_table(models[name]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
