"""Re-score the shipped baselines and the leaderboard with this toolkit's harness, in one command.

    .venv/bin/python docs/tools/rescore.py --data benchmark-small.zarr --work /tmp/rescore

1. predicts the test split with the naive reference and every shipped checkpoint into WORK/
   (reused when WORK/<name>.zarr is already a prediction set for this store's fingerprint);
2. a shipped checkpoint whose entry holds other predictions (it was retrained) or another
   checkpoint (re-tuned) gets a new entry
   (``leaderboard add --baseline``); ``dogma-bench leaderboard rescore`` on all of them: the
   entries with the same prediction content get fresh metrics (model, team, date, timing kept);
   ``leaderboard/README.md`` and the site regenerate;
3. ``dogma-bench evaluate`` of the three side by side into WORK/report/;
4. rewrites the score tables of ``README.md`` and ``baselines/*/MODEL_CARD.md`` (between their
   ``<!-- scores:begin -->`` / ``<!-- scores:end -->`` marks) from WORK/report/metrics.json.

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
CLI = [str(Path(sys.executable).parent / "dogma-bench")]  # the console script of this environment
NAMES = {"naive-velocity": "naive velocity clustering (no learning)", "cnn": "`cnn` (Hoermann 2018)",
         "convlstm": "`convlstm` (Engel 2018)", "convlstm-truth": "`convlstm`, trained on the truth",
         "convlstm-paper-loss": "`convlstm`, the paper's loss"}
SHIPPED = ("cnn", "convlstm", "convlstm-truth", "convlstm-paper-loss")


def _run(args: list[str]) -> None:
    print("$ dogma-bench " + " ".join(args), flush=True)
    subprocess.run(CLI + args, check=True, cwd=ROOT)


def _current(path: Path, fingerprint: str, checkpoint: Path | None) -> bool:
    """``path`` holds predictions on this store, by this checkpoint as it is now (when given)."""
    from dogma_bench.evaluate import read_predictions
    from dogma_bench.models.checkpoint import file_sha256

    try:
        meta = read_predictions(path).meta
    except Exception:  # noqa: BLE001 - anything unreadable is made again
        return False
    return meta["data_fingerprint"] == fingerprint and (checkpoint is None or meta["checkpoint_sha256"] == file_sha256(checkpoint))


def predict(data: str, work: Path, jobs: int = 2) -> dict[str, Path]:
    """The prediction sets, made ``jobs`` at a time (one torch thread each)."""
    import shutil
    from concurrent.futures import ThreadPoolExecutor

    from dogma_bench.store import open_store

    fingerprint = open_store(data).fingerprint
    work.mkdir(parents=True, exist_ok=True)
    paths = {"naive-velocity": work / "naive.zarr", **{name: work / f"{name}.zarr" for name in SHIPPED}}
    todo = []
    for name, path in paths.items():
        if _current(path, fingerprint, None if name == "naive-velocity" else ROOT / "baselines" / name / "model.pt"):
            print(f"reusing {path}")
            continue
        shutil.rmtree(path, ignore_errors=True)
        if name == "naive-velocity":
            todo.append(["predict-naive", "--data", data, "--out", str(path)])
        else:
            todo.append(["predict", "--checkpoint", str(ROOT / "baselines" / name / "model.pt"), "--data", data,
                         "--split", "test", "--out", str(path), "--threads", "1", "--name", name])
    with ThreadPoolExecutor(jobs) as pool:
        list(pool.map(_run, todo))
    return paths


def _cell(value, interval=None, digits=3, unit="") -> str:
    from dogma_bench.evaluate.report import format_value

    text = format_value(value, interval, digits)
    return "–" if text == "-" else text + unit


def readme_table(models: dict) -> str:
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
    return "\n".join(lines) + "\n\n" + class_table(d) + "\n\n" + memory_line(r)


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
    print(f"rewrote the score table of {path.relative_to(ROOT)}")


def _entry_of(board: str, model: str) -> Path | None:
    for path in sorted((Path(board) / "entries").glob("*.json")):
        entry = json.loads(path.read_text())
        if entry.get("model") == model and entry.get("baseline"):
            return path
    return None


def renew_baselines(paths: dict[str, Path], board: str) -> None:
    """Remove the entry of a shipped model whose predictions are no longer its predictions (the
    checkpoint was retrained, or the data set was built on another CPU family, whose DOGMa differs
    in the last bits): it is added again from the new ones."""
    from dogma_bench.evaluate import read_predictions
    from dogma_bench.leaderboard.entries import predictions_digest

    for name in ("naive-velocity", *SHIPPED):
        entry = _entry_of(board, name)
        if not entry:
            continue
        held, pred = json.loads(entry.read_text()), read_predictions(paths[name])
        if held.get("predictions_sha256") != predictions_digest(pred):
            print(f"{name}: retrained, its entry {entry.name} is replaced")
            entry.unlink()
        elif held.get("checkpoint_sha256") != pred.meta["checkpoint_sha256"]:
            print(f"{name}: its checkpoint changed (e.g. decoding or tracker gate tuned), its entry {entry.name} is replaced")
            entry.unlink()


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", required=True, help="the benchmark-small store")
    parser.add_argument("--work", required=True, type=Path, help="folder for the prediction sets and the report")
    parser.add_argument("--board", default=str(ROOT / "leaderboard"), help="leaderboard folder")
    parser.add_argument("--tables-only", action="store_true", help="only step 4, from an existing WORK/report/")
    args = parser.parse_args(argv)
    report = args.work / "report"
    if not args.tables_only:
        paths = predict(args.data, args.work)
        renew_baselines(paths, args.board)
        for name in ("naive-velocity", *SHIPPED):
            if not _entry_of(args.board, name):
                _run(["leaderboard", "add", str(paths[name]), "--data", args.data, "--board", args.board, "--baseline"])
        _run(["leaderboard", "rescore", *map(str, paths.values()), "--data", args.data, "--board", args.board])
        _run(["evaluate", *map(str, paths.values()), "--data", args.data, "--split", "test", "--out", str(report), "--overwrite"])
    models = json.loads((report / "metrics.json").read_text())["models"]
    replace_marked(ROOT / "README.md", readme_table(models))
    for name in SHIPPED:
        replace_marked(ROOT / "baselines" / name / "MODEL_CARD.md", card_table(models[name]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
