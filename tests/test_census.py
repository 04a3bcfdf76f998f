import json

import numpy as np
import pandas as pd
import pytest

from dogma_bench.cli import main
from dogma_bench.labels.census import CENSUS_COLUMNS, occlusion_census, split_census, track_gaps
from dogma_bench.pipeline import build_store
from dogma_bench.store import open_store
from tests.conftest import DATASETS

HALF = 10.0  # m, half the grid's width in the hand-made tables


def _track(seq: str, tid: int, pattern: str, first: int = 0) -> pd.DataFrame:
    """One truth track from a pattern: '-' visible in the grid, '#' hidden in the grid, '.' outside."""
    rows = []
    for k, ch in enumerate(pattern):
        x = 15.0 if ch == "." else 2.0
        rows.append((seq, first + k, tid, x, -3.0, 0.1 if ch == "#" else 0.9))
    return pd.DataFrame(rows, columns=["sequence", "frame", "track_id", "x", "y", "visibility"])


def test_track_gaps_need_visible_in_grid_frames_on_both_sides():
    def gaps(pattern):
        t = _track("s", 0, pattern)
        inside = t["x"].abs().to_numpy() <= HALF
        return track_gaps(t["frame"].to_numpy(), inside, t["visibility"].to_numpy() < 0.3)

    assert gaps("--##---#-") == [(2, 2), (7, 1)]
    assert gaps("###--") == []  # hidden from the track's start: nothing seen before
    assert gaps("--###") == []  # hidden to its end
    assert gaps("-.##-") == []  # left the grid before hiding
    assert gaps("-##.-") == []  # left the grid while hidden
    assert gaps("-" + "#" * 25 + "-") == [(1, 25)]
    # a missing frame breaks the run: the frames around a hole are not "just before/after"
    t = _track("s", 0, "--##--")
    t = t[t["frame"] != 2]
    inside = np.ones(len(t), bool)
    assert track_gaps(t["frame"].to_numpy(), inside, t["visibility"].to_numpy() < 0.3) == []


def test_census_counts_by_bin_and_sequence():
    truth = pd.concat([
        _track("a", 0, "-#-" + "-" * 5 + "###-"),           # gaps of 1 and 3
        _track("a", 1, "-" + "#" * 8 + "-" + "#" * 20 + "-"),  # 8 and 20
        _track("a", 2, "...--"),                            # 3 outside frames not counted
        _track("b", 7, "##-----##"),                       # hidden at both ends: no gap
    ], ignore_index=True)
    c = occlusion_census(truth, HALF, sequences=["a", "b", "c"])
    assert list(c.sequences.columns) == CENSUS_COLUMNS
    a, b, empty = (c.sequences.iloc[i] for i in range(3))
    assert a["box_frames"] == 12 + 31 + 2 and a["hidden"] == 4 + 28
    assert (a["gaps"], a["gaps_1-2"], a["gaps_3-7"], a["gaps_8-19"], a["gaps_>=20"], a["gaps_>=8"]) == (4, 1, 1, 1, 1, 2)
    assert a["longest_gap"] == 20
    assert b["box_frames"] == 9 and b["hidden"] == 4 and b["gaps"] == 0
    assert empty["box_frames"] == 0 and empty["gaps"] == 0 and empty["hidden_share"] == 0.0
    t = c.totals()
    assert t["sequences"] == 3 and t["box_frames"] == 54 and t["hidden"] == 36
    assert t["hidden_share"] == pytest.approx(36 / 54)
    assert t["gaps"] == {"all": 4, "1-2": 1, "3-7": 1, "8-19": 1, ">=20": 1, ">=8": 2}
    assert t["per_sequence_mean"][">=8"] == pytest.approx(2 / 3) and t["per_sequence_min"][">=8"] == 0
    assert t["longest_gap"] == 20
    assert sorted(c.gaps["frames"]) == [1, 3, 8, 20]
    assert c.gaps.query("frames == 20")["first_frame"].item() == 10
    json.dumps(t)  # JSON-ready


def test_census_hidden_means_below_min_visibility():
    t = _track("a", 0, "-#-")
    t.loc[1, "visibility"] = 0.3  # exactly the threshold: visible
    assert occlusion_census(t, HALF).hidden == 0
    assert occlusion_census(t, HALF, min_visibility=0.31).hidden == 1


def test_census_refuses_truth_without_visibility():
    with pytest.raises(ValueError, match="visibility"):
        occlusion_census(_track("a", 0, "-").drop(columns="visibility"), HALF)


@pytest.fixture(scope="module")
def tiny_store(tmp_path_factory):
    out = tmp_path_factory.mktemp("census") / "tiny.zarr"
    build_store(DATASETS / "tiny.toml", out, sequences=2, workers=1, progress=False)
    return out


def test_split_census_of_a_built_store_matches_its_truth(tiny_store):
    store = open_store(tiny_store)
    truth = pd.concat([store.truth_boxes(s) for s in store.split("train")], ignore_index=True)
    direct = occlusion_census(truth, store.grid.width / 2, sequences=store.split("train"))
    c = split_census(store, "train")
    pd.testing.assert_frame_equal(c.sequences, direct.sequences)
    inside = (truth["x"].abs() <= store.grid.width / 2) & (truth["y"].abs() <= store.grid.width / 2)
    assert c.box_frames == int(inside.sum()) > 0
    assert c.hidden == int((inside & (truth["visibility"] < 0.3)).sum())


def test_info_prints_the_census_per_split(tiny_store, capsys):
    assert main(["info", str(tiny_store)]) == 0
    out = capsys.readouterr().out
    assert "occlusion census" in out
    store = open_store(tiny_store)
    for split in store.splits:
        t = split_census(store, split).totals()
        assert f"{t['box_frames']}" in out and split in out
