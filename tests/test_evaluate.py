"""The harness end to end: naive predictions scored, reports written, the leaderboard."""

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
from dogma_bench.store import open_store
from tests.conftest import DATASETS


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    work = tmp_path_factory.mktemp("eval")
    store_path = work / "tiny.zarr"
    build_store(DATASETS / "tiny.toml", store_path, sequences=4, workers=1, progress=False)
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
    results, against = evaluate([first, second], store_path, split="test", out=work / "report")
    assert against == "labels"  # the build labelled the store
    assert set(results) == {"naive", "naive shifted"}
    for r in results.values():
        det = r["detection"]
        assert 0 <= det["ap"] <= 1 and 0 <= r["segmentation"]["auc"] <= 1
        assert set(det["rmse"]) == {"width", "length", "position", "orientation_deg"}
        assert det["by_range"] and "by_class" not in det  # label boxes carry no class or visibility
    assert results["naive"]["segmentation"]["auc"] > 0.6  # filter speed says something about motion
    for name in ("metrics.json", "table.md", "table.csv", "table.tex", "pr.png", "roc.png"):
        assert (work / "report" / name).stat().st_size > 100
    table = (work / "report" / "table.md").read_text()
    assert "naive shifted" in table and "Orientation [deg]" in table
    assert json.loads((work / "report" / "metrics.json").read_text())["against"] == "labels"
    truth, used = evaluate([first], store_path, split="test", against="truth")
    det = truth["naive"]["detection"]
    assert used == "truth" and det["by_visibility"] and set(det["by_class"]) == {"pedestrian", "cyclist", "car"}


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
