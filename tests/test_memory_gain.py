"""Intervals of occluded recall and occlusion survival, and the memory gain of a recurrent model."""

import dataclasses
import json

import numpy as np
import pandas as pd
import pytest

from dogma_bench.cli import main
from dogma_bench.errors import DogmaBenchError
from dogma_bench.evaluate import evaluate, read_predictions, write_predictions
from dogma_bench.evaluate.intervals import Resamples
from dogma_bench.evaluate.memory import check_ablated_pair, memory_gain
from dogma_bench.evaluate.run import _survival_interval
from dogma_bench.evaluate.scoring import score_detections
from dogma_bench.leaderboard import add_entry, load_entries, render_markdown, rescore_entries
from dogma_bench.metrics.bootstrap import percentile_interval, resample_weights
from dogma_bench.pipeline import build_store
from dogma_bench.sim import load_recipe
from dogma_bench.store import open_store
from dogma_bench.tracking import occlusion_summary
from dogma_bench.train import train
from dogma_bench.train.config import TrainConfig
from tests.conftest import DATASETS, refused_in_one_line


def _resampled(table: pd.DataFrame, sequences: list[str], weights: np.ndarray) -> pd.DataFrame:
    """The table of one resample written out: each sequence's rows as often as it was drawn."""
    parts = [table[table["sequence"] == s] for s, k in zip(sequences, weights) for _ in range(int(k))]
    return pd.concat(parts, ignore_index=True) if parts else table.iloc[:0]


def test_occluded_recall_interval_is_the_resampled_recall():
    rng = np.random.default_rng(4)
    sequences = [f"s{i}" for i in range(6)]
    truth, pred = [], []
    for i, seq in enumerate(sequences):
        for frame in range(4):
            for k in range(5):
                vis = 0.1 if k < 3 else 0.9  # three hidden boxes, two visible per frame
                box = dict(sequence=seq, frame=frame, x=4.0 * k, y=3.0 * i - 8, width=1.0, length=2.0, yaw=0.0)
                truth.append({**box, "visibility": vis, "cls": "car", "track_id": k})
                if vis > 0.5 or rng.random() < 0.2 + 0.1 * i:  # hidden ones found more often in later sequences
                    pred.append({**box, "score": 0.9})
    truth, pred = pd.DataFrame(truth), pd.DataFrame(pred)
    det = score_detections(pred, truth, sequences=sequences)
    hidden = truth[truth["visibility"] < 0.3]
    found = hidden.merge(pred, on=["sequence", "frame", "x", "y"], how="left")["score"].notna().to_numpy()
    hidden = hidden.assign(found=found)
    assert det["occluded_recall"] == pytest.approx(found.mean())
    weights = resample_weights(len(sequences))
    direct = [_resampled(hidden, sequences, w)["found"].mean() for w in weights]
    np.testing.assert_allclose(det["bootstrap"]["occluded_recall_replicates"], direct, atol=1e-6)
    assert det["occluded_recall_interval"] == pytest.approx(percentile_interval(direct, units=len(sequences)), abs=1e-6)
    assert det["occluded_recall_interval"][0] < det["occluded_recall"] < det["occluded_recall_interval"][1]


def test_occlusion_survival_interval_is_the_resampled_survival():
    sequences = ["a", "b", "c", "d", "e"]  # "e" has no event: it still counts as a resampled unit
    rows = [("a", True, True), ("a", True, False), ("a", False, False), ("b", True, True), ("b", True, True),
            ("c", True, False), ("c", True, False), ("c", True, True), ("d", True, False), ("d", False, False)]
    events = pd.DataFrame(rows, columns=["sequence", "matched_before", "survived"]).assign(frames_lost=1.0)
    tracking = {"occlusion": occlusion_summary(events), "occlusion_events": events.to_dict(orient="list")}
    _survival_interval(tracking, sequences)
    occ = tracking["occlusion"]
    direct = []
    for w in resample_weights(len(sequences)):
        s = occlusion_summary(_resampled(events, sequences, w))["survival"]
        direct.append(np.nan if s is None else s)
    np.testing.assert_allclose(np.array(occ["survival_replicates"], dtype=float), np.round(direct, 6), atol=1e-9)
    assert occ["survival_interval"] == pytest.approx(percentile_interval(direct, units=len(sequences)), abs=1e-6)
    assert occ["survival"] == pytest.approx(4 / 8)


# ---------------------------------------------------------------- real prediction sets of a tiny convlstm

@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    """A tiny store (two test sequences), a one-step convlstm, its predictions online and reset every frame."""
    work = tmp_path_factory.mktemp("gain")
    store = work / "tiny.zarr"
    recipe = load_recipe(DATASETS / "tiny.toml")
    recipe = dataclasses.replace(recipe, splits=dataclasses.replace(recipe.splits, val=0.25, test=0.5))
    build_store(recipe, store, sequences=4, workers=1, progress=False)
    train(TrainConfig(model="convlstm", window=2, max_steps=1, val_windows=0), str(store), work / "run")
    sets = {}
    for name, extra in (("online", []), ("reset", ["--reset-state-every", "1"]), ("reset3", ["--reset-state-every", "3"])):
        sets[name] = work / f"{name}.zarr"
        assert main(["predict", "--checkpoint", str(work / "run" / "model.pt"), "--data", str(store), "--split", "test",
                     "--out", str(sets[name]), "--threads", "1", *extra]) == 0
    return work, store, sets


@pytest.mark.slow
def test_memory_gain_of_a_real_pair(pair, capsys):
    work, store, sets = pair
    results, _ = evaluate([sets["online"]], store, out=work / "report", ablated=[sets["reset"]])
    assert list(results) == ["convlstm", "convlstm (reset every frame)"]
    alone, _ = evaluate([sets["online"], sets["reset"]], store)  # each scored by itself
    online, reset = alone.values()
    gain = results["convlstm"]["memory_gain"]
    assert gain["ablated"] == "convlstm (reset every frame)" and gain["reset_state_every"] == 1
    for key, value in (("ap", lambda r: r["detection"]["ap"]), ("auc", lambda r: r["segmentation"]["auc"]),
                       ("occluded_recall", lambda r: r["detection"]["occluded_recall"])):
        assert gain[key]["online"] == value(online) and gain[key]["reset"] == value(reset)
        if value(online) is None:  # no hidden truth in these sequences: nothing to gain, and no number made up
            assert value(reset) is None and gain[key]["gain"] is None
        else:
            assert gain[key]["gain"] == pytest.approx(value(online) - value(reset))
    # the paired interval: the difference of the two sets' replicates on the same resamples
    diff = np.subtract(online["segmentation"]["bootstrap"]["auc_replicates"], reset["segmentation"]["bootstrap"]["auc_replicates"])
    assert gain["auc"]["gain"] != 0  # the state changes the dynamic scores
    assert gain["auc"]["gain_interval"] == pytest.approx(percentile_interval(diff, units=2))
    assert gain["auc"]["probability_positive"] == pytest.approx(np.mean(diff > 0) + 0.5 * np.mean(diff == 0))
    saved = json.loads((work / "report" / "metrics.json").read_text())["models"]
    assert saved["convlstm"]["memory_gain"]["auc"]["gain"] == pytest.approx(gain["auc"]["gain"])
    assert "Memory gain AP" in (work / "report" / "table.md").read_text()
    capsys.readouterr()
    assert main(["evaluate", str(sets["online"]), "--ablated", str(sets["reset"]), "--data", str(store),
                 "--out", str(work / "cli")]) == 0
    assert "Memory gain" in capsys.readouterr().out


@pytest.mark.slow
def test_bad_ablated_pairs_are_refused(pair, capsys, tmp_path):
    work, store, sets = pair
    pred = read_predictions(sets["reset"])
    other = write_predictions(tmp_path / "other.zarr", {**pred.meta, "checkpoint_sha256": "d" * 64}, pred.boxes,
                              {s: pred.dynamic(s) for s in pred.sequences})
    foreign = write_predictions(tmp_path / "foreign.zarr", {**pred.meta, "data_fingerprint": "e" * 64}, pred.boxes,
                                {s: pred.dynamic(s) for s in pred.sequences})
    base = ["evaluate", str(sets["online"]), "--data", str(store), "--out", str(tmp_path / "r")]
    refused_in_one_line(capsys, [*base, "--ablated", str(other)], "no online twin", "checkpoint")
    refused_in_one_line(capsys, [*base, "--ablated", str(sets["reset3"])], "--reset-state-every 3",
                        "--reset-state-every 1")
    refused_in_one_line(capsys, [*base, "--ablated", str(sets["online"])], "given twice")
    refused_in_one_line(capsys, [*base, "--ablated", str(foreign)], "another data set", "data_fingerprint")
    # `--ablated A B`: B lands among the prediction sets, beside its online twin
    refused_in_one_line(capsys, [*base, str(sets["reset"]), "--ablated", str(other)], "beside its online twin",
                        "--ablated A --ablated B")
    online, reset = read_predictions(sets["online"]).meta, pred.meta
    with pytest.raises(DogmaBenchError, match="another checkpoint"):
        check_ablated_pair(online, {**reset, "checkpoint_sha256": "d" * 64}, "a", "b")
    with pytest.raises(DogmaBenchError, match="online set 'a' was predicted with --reset-state-every 1"):
        check_ablated_pair(reset, reset, "a", "b")
    board = tmp_path / "board"
    fp = open_store(store).fingerprint
    refused_in_one_line(capsys, ["leaderboard", "add", str(sets["online"]), "--data", str(store), "--board", str(board),
                                 "--dry-run", "--ablated", str(sets["reset3"])], "--reset-state-every 3")
    with pytest.raises(DogmaBenchError, match="another data set"):
        add_entry(sets["online"], store, board=board, required_fingerprint=fp, ablated=foreign)
    assert not (board / "entries").exists()


@pytest.mark.slow
def test_leaderboard_entry_carries_the_memory_gain(pair, tmp_path):
    work, store, sets = pair
    fp = open_store(store).fingerprint
    board = tmp_path / "board"
    entry = add_entry(sets["online"], store, board=board, date="2026-12-20", required_fingerprint=fp, ablated=sets["reset"])
    scored, _ = evaluate([sets["online"]], store, ablated=[sets["reset"]])
    expected = {k: v for k, v in scored["convlstm"]["memory_gain"].items() if k != "ablated"}
    assert json.loads(json.dumps(entry["metrics"]["memory_gain"])) == json.loads(json.dumps(expected))
    (saved,) = load_entries(board)  # round trip through the file, validated
    assert saved["metrics"]["memory_gain"] == json.loads(json.dumps(expected))
    assert saved["ablated_predictions_sha256"] and saved["ablated_predictions_sha256"] != saved["predictions_sha256"]
    readme = render_markdown([saved])
    assert "Memory gain AP" in readme and "Memory gain occl. recall" in readme
    from dogma_bench.leaderboard.board import publish_site

    publish_site(board)
    page = next((board / "site" / "entries").glob("*.html")).read_text()
    assert "<h2>Memory gain</h2>" in page and "reset every frame" in page
    # rescoring an entry with a gain needs its twin, and renews the gain
    with pytest.raises(DogmaBenchError, match="give its ablated prediction set too"):
        rescore_entries([sets["online"]], store, board=board, required_fingerprint=fp)
    with pytest.raises(DogmaBenchError, match="whose own prediction set is not given"):
        rescore_entries([sets["reset"]], store, board=board, required_fingerprint=fp)
    path = next((board / "entries").glob("*.json"))
    stale = json.loads(path.read_text())
    stale["metrics"]["memory_gain"]["ap"]["gain"] = 0.5
    path.write_text(json.dumps(stale))
    (renewed,) = rescore_entries([sets["online"], sets["reset"]], store, board=board, required_fingerprint=fp)
    assert renewed["metrics"]["memory_gain"] == json.loads(json.dumps(expected))
    bad = {**stale, "metrics": {**stale["metrics"], "memory_gain": {"ap": {"gain": "big"}}}}
    path.write_text(json.dumps(bad))
    with pytest.raises(DogmaBenchError, match="metrics.memory_gain.ap.gain"):
        load_entries(board)


@pytest.mark.slow
def test_rescore_tool_writes_the_memory_gain_into_a_card(pair, tmp_path):
    import importlib.util
    import shutil

    from tests.conftest import ROOT

    work, store, _ = pair
    spec = importlib.util.spec_from_file_location("rescore_tool", ROOT / "docs" / "tools" / "rescore.py")
    tool = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tool)
    root = tmp_path / "checkout"
    (root / "baselines" / "convlstm").mkdir(parents=True)
    shutil.copy(work / "run" / "model.pt", root / "baselines" / "convlstm" / "model.pt")
    marks = "<!-- scores:begin -->\nold\n<!-- scores:end -->\n"
    (root / "baselines" / "convlstm" / "MODEL_CARD.md").write_text("# card\n\n" + marks)
    (root / "README.md").write_text("# readme\n\n" + marks)
    assert tool.main(["--data", str(store), "--work", str(tmp_path / "work"), "--root", str(root), "--no-board"]) == 0
    assert (tmp_path / "work" / "convlstm-reset.zarr").is_dir()
    assert read_predictions(tmp_path / "work" / "convlstm-reset.zarr").meta["reset_state_every"] == 1
    card = (root / "baselines" / "convlstm" / "MODEL_CARD.md").read_text()
    models = json.loads((tmp_path / "work" / "report" / "metrics.json").read_text())["models"]
    gain = models["convlstm"]["memory_gain"]
    assert "Memory gain (truth; online minus" in card and "old" not in card
    assert tool.memory_gain_line(models["convlstm"]) in card and f"{gain['auc']['online']:.3f} online" in card
    readme = (root / "README.md").read_text()
    assert "reset every frame" not in readme and "`convlstm` (Engel 2018)" in readme
    # a set is reused only under the name the tables know it by (a set predicted by hand without
    # --name carries the architecture's name and would mislabel the report)
    fingerprint, checkpoint = open_store(store).fingerprint, root / "baselines" / "convlstm" / "model.pt"
    online = tmp_path / "work" / "convlstm.zarr"
    assert tool._current(online, fingerprint, checkpoint, None, "convlstm")
    assert not tool._current(online, fingerprint, checkpoint, None, "convlstm-truth")


def test_rescore_tool_keeps_an_entry_of_an_older_data_set_version(tmp_path):
    import importlib.util

    from dogma_bench.leaderboard import load_entries
    from dogma_bench.store.versions import VERSIONS, current_version
    from tests.conftest import ROOT

    spec = importlib.util.spec_from_file_location("rescore_tool", ROOT / "docs" / "tools" / "rescore.py")
    tool = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tool)
    entries = tmp_path / "board" / "entries"
    entries.mkdir(parents=True)
    held = json.loads((ROOT / "leaderboard" / "entries" / "dogma-bench--cnn-v2.json").read_text())
    held["model"] = "cnn"  # as it stood before the current version was published
    entry = entries / "dogma-bench--cnn.json"
    entry.write_text(json.dumps(held))
    older = next(v for v in VERSIONS if held["data_fingerprint"] in v.fingerprints)
    assert older.version < current_version("benchmark-small").version
    kept = tool.keep_as_older_version(entry, held)
    assert kept == entries / f"dogma-bench--cnn-v{older.version}.json" and not entry.exists()
    (loaded,) = load_entries(tmp_path / "board")
    assert loaded["model"] == f"cnn-v{older.version}" and loaded["metrics"] == held["metrics"]
    # an entry on the current version, or on no published version, stays where it is
    for fingerprint in (current_version("benchmark-small").fingerprint, "0" * 64):
        entry.write_text(json.dumps({**held, "data_fingerprint": fingerprint}))
        assert tool.keep_as_older_version(entry, {**held, "data_fingerprint": fingerprint}) is None and entry.exists()
