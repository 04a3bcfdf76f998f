"""The harness end to end: naive predictions scored, reports written, the leaderboard."""

import dataclasses
import json

import numpy as np
import pandas as pd
import pytest

from dogma_bench.cli import main
from dogma_bench.evaluate import evaluate, write_predictions
from dogma_bench.naive import naive_predict
from dogma_bench.evaluate.scoring import score_detections, score_segmentation
from dogma_bench.leaderboard import LeaderboardError, add_entry, load_entries
from dogma_bench.pipeline import build_store
from dogma_bench.sim import load_recipe
from dogma_bench.store import open_store
from tests.conftest import DATASETS


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    work = tmp_path_factory.mktemp("eval")
    store_path = work / "tiny.zarr"
    recipe = load_recipe(DATASETS / "tiny.toml")  # two test sequences: enough to resample for intervals
    recipe = dataclasses.replace(recipe, splits=dataclasses.replace(recipe.splits, val=0.25, test=0.5))
    build_store(recipe, store_path, sequences=4, workers=1, progress=False)
    store = open_store(store_path)
    boxes, dynamic = naive_predict(store, "test")
    meta = {"model": "naive", "team": "us", "code": "https://example.org/naive", "checkpoint_sha256": "c" * 64,
            "data_fingerprint": store.fingerprint, "split": "test", "hardware": "cpu", "ms_per_frame": 1.5}
    first = write_predictions(work / "naive.zarr", meta, boxes, dynamic)
    shifted = boxes.assign(x=boxes["x"] + 0.3, score=boxes["score"] * 0.9)
    second = write_predictions(work / "shifted.zarr", {**meta, "model": "naive shifted"}, shifted,
                               {k: np.clip(v * 0.8, 0, 1) for k, v in dynamic.items()})
    return work, store_path, first, second


def test_evaluate_two_prediction_sets_side_by_side(setup):
    work, store_path, first, second = setup
    results, against = evaluate([first, second], store_path, split="test", out=work / "report", against="labels")
    assert against == "labels"  # the build labelled the store
    assert set(results) == {"naive", "naive shifted"}
    for r in results.values():
        det = r["detection"]
        assert 0 <= det["ap"] <= 1 and 0 <= r["segmentation"]["auc"] <= 1
        assert {k for k in det["rmse"] if not k.endswith("_interval")} == {"width", "length", "position", "orientation_deg"}
        assert det["by_range"] and "by_class" not in det  # label boxes carry no class or visibility
        assert "paper_protocol" not in r
    assert results["naive"]["segmentation"]["auc"] > 0.6  # filter speed says something about motion
    for name in ("metrics.json", "table.md", "table.csv", "table.tex", "pr.png", "roc.png"):
        assert (work / "report" / name).stat().st_size > 100
    table = (work / "report" / "table.md").read_text()
    assert "naive shifted" in table and "Orientation [deg]" in table and table.startswith("Scored against the labels")
    assert json.loads((work / "report" / "metrics.json").read_text())["against"] == "labels"
    # auto: the truth on a simulated set, the labels beside it as the paper protocol
    truth, used = evaluate([first, second], store_path, split="test", out=work / "auto")
    det = truth["naive"]["detection"]
    assert used == "truth" and det["by_visibility"] and set(det["by_class"]) == {"pedestrian", "cyclist", "car"}
    assert truth["naive"]["paper_protocol"]["ap"] == results["naive"]["detection"]["ap"]
    assert truth["naive"]["paper_protocol"]["auc"] == results["naive"]["segmentation"]["auc"]
    saved = json.loads((work / "auto" / "metrics.json").read_text())
    assert saved["against"] == "truth" and "ground truth" in saved["caption"] and "paper protocol" in saved["caption"]
    interval = saved["models"]["naive"]["detection"]["ap_interval"]
    assert len(interval) == 2 and interval[0] <= interval[1]
    assert "paper protocol" in (work / "auto" / "table.md").read_text()
    assert "paper protocol" in (work / "auto" / "table.tex").read_text()
    csv = pd.read_csv(work / "auto" / "table.csv")
    assert {"ap", "ap_low", "ap_high", "paper_ap", "auc_low"} <= set(csv.columns)
    assert csv.loc[0, "ap"] == pytest.approx(det["ap"]) and csv.loc[0, "ap_low"] == pytest.approx(interval[0])


def test_auto_is_the_labels_on_a_recorded_set(setup):
    import shutil

    import zarr

    from dogma_bench.evaluate.run import resolve_against

    work, store_path, _, _ = setup
    recorded = work / "recorded.zarr"
    shutil.copytree(store_path, recorded)
    zarr.open_group(str(recorded), mode="r+").attrs["source"] = "kitti"
    assert resolve_against(open_store(recorded), "test", "auto") == "labels"
    assert resolve_against(open_store(store_path), "test", "auto") == "truth"


def test_evaluate_cli_and_its_refusals(setup, capsys):
    work, store_path, first, _ = setup
    assert main(["evaluate", str(first), "--data", str(store_path), "--out", str(work / "cli-report")]) == 0
    assert "AP" in capsys.readouterr().out
    code = main(["evaluate", str(first), "--data", str(store_path), "--split", "train"])
    err = capsys.readouterr().err
    assert code == 2 and "split" in err and "Traceback" not in err
    unlabelled = work / "unlabelled.zarr"
    import shutil

    import zarr

    shutil.copytree(store_path, unlabelled)
    seq = open_store(unlabelled).split("test")[0]
    zarr.open_group(str(unlabelled / "sequences" / seq / "labels"), mode="r+").attrs["status"] = "none"
    code = main(["evaluate", str(first), "--data", str(unlabelled), "--against", "labels"])
    assert code == 2 and "no labels yet" in capsys.readouterr().err


def test_leaderboard_recomputes_refuses_and_renders(setup, capsys):
    work, store_path, first, second = setup
    store = open_store(store_path)
    board = work / "board"
    with pytest.raises(LeaderboardError, match="not the benchmark"):
        add_entry(first, store_path, board=board)
    entry = add_entry(first, store_path, board=board, baseline=True, date="2026-12-13", required_fingerprint=store.fingerprint)
    scored, _ = evaluate([first], store_path)
    assert entry["metrics"]["ap"] == scored["naive"]["detection"]["ap"]  # recomputed, not reported
    with pytest.raises(LeaderboardError, match="already has"):
        add_entry(first, store_path, board=board, required_fingerprint=store.fingerprint)
    from dogma_bench.leaderboard.board import submit

    assert not (board / "site").exists()  # the entries alone do not render the site
    submit(second, store_path, board=board, date="2026-12-13", required_fingerprint=store.fingerprint)
    assert "naive shifted" in (board / "site" / "index.html").read_text()
    readme = (board / "README.md").read_text()
    assert "naive *(baseline)*" in readme and "naive shifted" in readme
    before = readme
    (board / "README.md").unlink()
    from dogma_bench.leaderboard import render_markdown

    assert render_markdown(load_entries(board)) == before  # deterministic
    assert main(["leaderboard", "show", "--board", str(board)]) == 0
    assert "naive shifted" in capsys.readouterr().out
    # the headline is the truth, with intervals; the labels beside it as the paper protocol
    assert entry["against"] == "truth" and entry["metrics"]["ap"] == scored["naive"]["detection"]["ap"]
    assert entry["metrics"]["paper_protocol"]["ap"] == scored["naive"]["paper_protocol"]["ap"]
    low, high = entry["metrics"]["ap_interval"]
    assert f"{entry['metrics']['ap']:.3f} [{low:.2f}, {high:.2f}]" in before and "paper protocol" in before
    assert len(entry["metrics"]["bootstrap"]["ap"]) == 1000
    # the compare page carries the paired bootstrap of every ordered pair
    import re

    compare = (board / "site" / "compare.html").read_text()
    data = json.loads(re.search(r'id="entries-data">(.*?)</script>', compare, re.S).group(1))
    pair = data["paired"]["0-1"]
    assert 0.0 <= pair["ap"]["probability_b_better"] <= 1.0 and len(pair["ap"]["interval"]) == 2
    back = data["paired"]["1-0"]["ap"]
    assert back["difference"] == pytest.approx(-pair["ap"]["difference"], abs=1e-6)
    assert "paper protocol" in (board / "site" / "index.html").read_text()


def test_leaderboard_rescore_recomputes_existing_entries(setup, capsys):
    work, store_path, first, second = setup
    store = open_store(store_path)
    board = work / "board-rescore"
    entry = add_entry(first, store_path, board=board, date="2026-12-13", required_fingerprint=store.fingerprint)
    path = next((board / "entries").glob("*.json"))
    stale = json.loads(path.read_text())
    stale["metrics"] = {"ap": 0.5, "auc": 0.5, "rmse": {"width": 1, "length": 1, "position": 1, "orientation_deg": 1}}
    stale["against"] = "labels"
    path.write_text(json.dumps(stale))
    from dogma_bench.leaderboard import rescore_entries

    (updated,) = rescore_entries([first], store_path, board=board, required_fingerprint=store.fingerprint)
    assert updated["metrics"] == json.loads(json.dumps(entry["metrics"])) and updated["against"] == "truth"
    assert updated["date"] == "2026-12-13" and updated["ms_per_frame"] == entry["ms_per_frame"]
    with pytest.raises(LeaderboardError, match="not the prediction set of any entry"):
        rescore_entries([second], store_path, board=board, required_fingerprint=store.fingerprint)


def _synthetic():
    """A fixed synthetic prediction set: 3 frames, known matches, misses and false positives."""
    truth = pd.DataFrame({
        "sequence": ["s"] * 5, "frame": [0, 0, 1, 1, 2], "track_id": [1, 2, 1, 2, 1],
        "cls": ["car", "pedestrian", "car", "pedestrian", "car"],
        "x": [5.0, -3.0, 5.5, -3.0, 6.0], "y": [2.0, 1.0, 2.0, 1.2, 2.0],
        "width": [1.8, 0.6, 1.8, 0.6, 1.8], "length": [4.4, 0.5, 4.4, 0.5, 4.4], "yaw": [0.0, 1.0, 0.05, 1.0, 0.1],
        "visibility": [1.0, 0.8, 0.9, 0.2, 1.0],
    })
    pred = pd.DataFrame({
        "sequence": ["s"] * 6, "frame": [0, 0, 1, 1, 2, 2],
        "x": [5.1, -3.05, 5.4, 8.0, 6.3, -3.0], "y": [2.1, 1.0, 2.0, -4.0, 2.0, 1.3],
        "width": [1.7, 0.55, 1.9, 1.0, 1.6, 0.6], "length": [4.0, 0.5, 4.6, 2.0, 4.0, 0.5],
        "yaw": [0.02, 0.9, 0.0, 0.0, 3.2, 1.0], "score": [0.9, 0.6, 0.8, 0.7, 0.5, 0.4],
    })
    return pred, truth


def test_score_regression_pinned():
    # Pinned to many digits so that no refactor moves a score silently. Each change of these
    # numbers must be explained here:
    # - first version of the harness.
    pred, truth = _synthetic()
    det = score_detections(pred, truth)
    rng = np.random.default_rng(7)
    labels = rng.integers(0, 3, (4, 16, 16)).astype(np.uint8)
    scores = np.clip((labels == 2) * 0.3 + rng.random(labels.shape) * 0.7, 0, 1).astype(np.float32)
    seg = score_segmentation([(scores[:2], labels[:2]), (scores[2:], labels[2:])])
    got = {"ap": det["ap"], "width": det["rmse"]["width"], "length": det["rmse"]["length"],
           "position": det["rmse"]["position"], "orientation": det["rmse"]["orientation_deg"], "auc": seg["auc"],
           "matched": det["matched_pairs"], "ignored": det["ignored_truth_boxes"]}
    expected = PINNED
    assert got["matched"] == expected["matched"] and got["ignored"] == expected["ignored"]
    for key in ("ap", "width", "length", "position", "orientation", "auc"):
        assert got[key] == pytest.approx(expected[key], abs=1e-9), key


# AP by hand: visible truth 4 (the pedestrian of frame 1 has visibility 0.2: ignored); by score
# TP TP FP TP TP FP -> envelope precisions 1, 1, 0.8, 0.8 at recalls 1/4 .. 1 -> AP 0.9.
# Operating point: best F1 at score 0.5 (P 0.8, R 1); width errors 0.1, 0.05, 0.1, 0.2 -> RMSE 0.125.
# AUC: binned (10 000 bins); the exact value is 0.8416531285.
PINNED = {"ap": 0.9, "width": 0.125, "length": 0.30000000000000016, "position": 0.17499999999999982,
          "orientation": 3.465086179597096, "auc": 0.8416449236121367, "matched": 4, "ignored": 1}


def test_no_predictions_scores_zero_without_crashing():
    pred, truth = _synthetic()
    det = score_detections(pred.iloc[0:0], truth)
    assert det["ap"] == 0.0 and det["matched_pairs"] == 0 and det["rmse"]["width"] is None


def test_occlusion_timeline_plot(tmp_path):
    from dogma_bench.evaluate.report import _occlusion_timeline

    events = {"sequence": ["seq-00000", "seq-00001"], "track_id": [3, 4], "first_hidden_frame": [10, 5],
              "hidden_frames": [4, 6], "matched_before": [True, False], "last_match_before": [8, None],
              "first_match_after": [15, None], "survived": [True, False], "frames_lost": [6, None]}
    results = {"a": {"tracking": {"occlusion_events": events}}, "b": {"tracking": {"occlusion_events": None}}}
    path = _occlusion_timeline(results, "truth", tmp_path / "occlusion.png")
    assert path is not None and path.stat().st_size > 1000
    assert _occlusion_timeline({"b": {"tracking": None}}, "labels", tmp_path / "none.png") is None


def test_intervals_iou_03_and_distance_view():
    pred, truth = _synthetic()
    # three sequences: the synthetic frames, once as they are and twice shifted (other errors)
    preds = [pred.assign(sequence=f"s{k}", x=pred["x"] + 0.05 * k) for k in range(3)]
    truths = [truth.assign(sequence=f"s{k}") for k in range(3)]
    det = score_detections(pd.concat(preds, ignore_index=True), pd.concat(truths, ignore_index=True),
                           sequences=["s0", "s1", "s2", "s3"])
    assert det["bootstrap"]["sequences"] == 4 and len(det["bootstrap"]["ap_replicates"]) == 1000
    low, high = det["ap_interval"]
    assert 0.0 <= low <= high <= 1.0
    assert set(det["rmse"]) >= {"width_interval", "length_interval", "position_interval", "orientation_deg_interval"}
    assert det["ap_iou_0.3"] >= det["ap"] and len(det["ap_iou_0.3_interval"]) == 2
    assert det["by_class"]["car"]["ap_iou_0.3"] >= det["by_class"]["car"]["ap"]
    nd = det["distance"]
    assert set(nd["ap"]) == {"0.5", "1", "2", "4"} and nd["ap"]["4"] >= nd["ap"]["0.5"]
    assert nd["map"] == pytest.approx(np.mean(list(nd["ap"].values())))
    assert 0 <= nd["ate"] < 2 and 0 <= nd["ase"] <= 1
    # one sequence: no interval (nothing to resample)
    single = score_detections(pred, truth)
    assert "ap_interval" not in single and "bootstrap" not in single


def test_console_table_fits_80_columns_with_every_number_whole(setup, capsys, monkeypatch):
    from dogma_bench.evaluate.report import format_value

    work, store_path, first, second = setup
    monkeypatch.setenv("COLUMNS", "80")
    assert main(["evaluate", str(first), str(second), "--data", str(store_path), "--out", str(work / "narrow")]) == 0
    out = capsys.readouterr().out
    table = [line for line in out.splitlines() if line[:1] in "┏┃┡│└┌├"]
    assert table and "…" not in out and max(len(line) for line in table) <= 80
    saved = json.loads((work / "narrow" / "metrics.json").read_text())["models"]
    for name, r in saved.items():
        det, seg = r["detection"], r["segmentation"]
        assert name in out
        assert format_value(det["ap"], det.get("ap_interval")) in out
        assert format_value(seg["auc"], seg.get("auc_interval")) in out
    assert "every column:" in out and "table.md" in out


def test_console_table_goes_vertical_for_long_names():
    import io

    from rich.console import Console

    from dogma_bench.evaluate.console import print_scores

    r = {"detection": {"ap": 0.2617, "ap_interval": [0.2112, 0.3101], "ap_iou_0.3": 0.4}, "segmentation": {"auc": 0.9},
         "tracking": {"hota": {"hota": 0.25}}}
    names = ["a-model-with-a-very-long-descriptive-name-v2", "another-model-with-a-long-name-and-more"]
    buf = io.StringIO()
    print_scores(Console(file=buf, width=80), {n: r for n in names}, "truth", "report/table.md")
    out = buf.getvalue()
    assert "0.262 [0.21, 0.31]" in out and all(n in out for n in names) and "…" not in out
    assert max(len(line) for line in out.splitlines()) <= 80


def test_tracker_follows_the_stated_operating_point(setup, tmp_path):
    """meta.track_min_score gates the boxes the tracker follows; without it the default 0.5."""
    from dogma_bench.evaluate import read_predictions
    from dogma_bench.evaluate.predictions import DEFAULT_TRACK_MIN_SCORE
    from dogma_bench.evaluate.run import score_prediction_set

    work, store_path, first, _ = setup
    store = open_store(store_path)
    pred = read_predictions(first)
    default = score_prediction_set(pred, store, "test", "truth")["tracking"]
    assert default["tracker"]["min_score"] == DEFAULT_TRACK_MIN_SCORE
    gated = write_predictions(tmp_path / "gated.zarr", {**pred.meta, "track_min_score": 0.99}, pred.boxes,
                              {s: pred.dynamic(s) for s in pred.sequences})
    strict = score_prediction_set(read_predictions(gated), store, "test", "truth")["tracking"]
    assert strict["tracker"]["min_score"] == 0.99
    kept = int((pred.boxes["score"] >= 0.99).sum())
    assert strict["tracked_boxes"] <= kept < default["tracked_boxes"] or kept == 0 == strict["tracked_boxes"]


@pytest.mark.parametrize("split", ["val", "test"])
def test_caption_names_the_split_the_intervals_resample(split):
    from dogma_bench.evaluate.report import caption

    boot = {"level": 0.95, "sequences": 10, "resamples": 1000, "seed": 0}
    text = caption({"m": {"split": split, "detection": {"bootstrap": boot}}}, "truth")
    assert f"over the 10 {split} sequences (1000 resamples, seed 0)" in text


def test_sets_scored_in_worker_processes_score_as_in_one(setup, tmp_path, capsys):
    from dogma_bench.errors import DogmaBenchError
    from dogma_bench.evaluate.run import scoring_workers

    work, store_path, first, second = setup
    alone, _ = evaluate([first, second], store_path, workers=1)
    forked, _ = evaluate([first, second], store_path, workers=2)
    assert list(forked) == list(alone)
    assert json.dumps(forked, sort_keys=True) == json.dumps(alone, sort_keys=True)
    assert scoring_workers(5, 2) == 2 and scoring_workers(1, 4) == 1
    with pytest.raises(DogmaBenchError, match="--workers 0"):
        evaluate([first], store_path, workers=0)
    # a set that fails in a worker is refused with its own message, as when scored alone
    broken = tmp_path / "broken.zarr"
    import shutil

    shutil.copytree(second, broken)
    seq = open_store(store_path).split("test")[0]
    chunk = next(p for p in (broken / "dynamic" / seq / "c").rglob("*") if p.is_file())
    chunk.write_bytes(b"not a zstd frame")
    capsys.readouterr()
    assert main(["evaluate", str(first), str(broken), "--data", str(store_path), "--out", str(tmp_path / "r"),
                 "--workers", "2"]) != 0
    err = capsys.readouterr().err
    assert str(chunk) in err or "broken.zarr" in err
    assert "Traceback" not in err and not (tmp_path / "r" / "metrics.json").exists()
